"""Force calibration of a pad: guided session, fits, normalization, the per-pad record, the report.

``Calibration.load("pad3").apply(frames)`` turns raw frames into newtons and [0, 1].
"""

from vitac_hw.calibration.record import Calibration, CalibrationError, validate_pad_name

__all__ = ["Calibration", "CalibrationError", "validate_pad_name"]
