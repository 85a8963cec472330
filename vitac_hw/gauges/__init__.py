"""Force gauges: one small interface (:class:`Gauge`) and one module per gauge family.

``open_gauge(url)`` picks the driver from the URL, so the calibration session never
cares which gauge is on the bench. URL forms: ``sim://gauge?rig=PAD[&proto=imada]``,
``mark10:/dev/ttyUSB1[?baud=115200]``, ``imada:/dev/ttyUSB1``, or a bare port (Mark-10).
"""

import urllib.parse

import serial

from vitac_hw.gauges.base import Gauge, GaugeError, parse_reading
from vitac_hw.gauges.imada import ImadaDS2
from vitac_hw.gauges.mark10 import Mark10

__all__ = ["Gauge", "GaugeError", "open_gauge", "parse_reading"]


def open_gauge(url: str, timeout_s: float = 1.0) -> Gauge:
    """Open the gauge named by ``url`` (see the module docstring) and set it to newtons."""
    drivers = {"mark10": Mark10, "imada": ImadaDS2}
    if url.startswith("sim://"):
        query = urllib.parse.parse_qs(urllib.parse.urlsplit(url).query)
        kind, target, baud = query.get("proto", ["mark10"])[-1], url, 115200
    else:
        kind, sep, rest = url.partition(":")
        if not (sep and kind in drivers):
            kind, rest = "mark10", url
        target, _, q = rest.partition("?")
        target = target.removeprefix("//")
        try:
            baud = int(urllib.parse.parse_qs(q).get("baud", [drivers[kind].default_baud])[-1])
        except ValueError:
            raise GaugeError(f"gauge URL {url!r}: baud must be an integer") from None
    if kind not in drivers:
        raise GaugeError(f"unknown gauge protocol {kind!r} in {url!r}; use mark10 or imada")
    try:
        port = serial.serial_for_url(target, baudrate=baud, timeout=timeout_s)
    except (serial.SerialException, OSError, ValueError) as exc:
        raise GaugeError(f"cannot open gauge {url!r}: {exc}") from None
    gauge = drivers[kind](port, url)
    gauge.setup()
    return gauge
