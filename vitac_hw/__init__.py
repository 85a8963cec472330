"""vitac-hw: design kit and calibration toolkit for 3D-ViTac-style piezoresistive tactile pads.

Importing the package registers its pyserial URL handlers (``sim://``, ``replay://``), so
``serial.serial_for_url("sim://pad3?seed=1")`` works anywhere after ``import vitac_hw``.
"""

import serial as _serial

__version__ = "0.1.0"

if "vitac_hw.urls" not in _serial.protocol_handler_packages:
    _serial.protocol_handler_packages.append("vitac_hw.urls")
