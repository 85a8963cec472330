"""Force gauges: one small interface (:class:`Gauge`) and one module per gauge family.

``open_gauge(url)`` picks the driver from the URL, so the calibration session never
cares which gauge is on the bench.
"""

from vitac_hw.gauges.base import Gauge, GaugeError, open_gauge, parse_reading

__all__ = ["Gauge", "GaugeError", "open_gauge", "parse_reading"]
