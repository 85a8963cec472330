"""Mark-10 Series 5 / 7 force gauges: ``?`` reads the display, ``N`` selects newtons, ``Z`` zeroes."""

from __future__ import annotations

from vitac_hw.gauges.base import Gauge, parse_reading


class Mark10(Gauge):
    """Replies end in CR LF (``4.285 N``); errors come back as ``*10``, ``*11``..."""

    model = "Mark-10 Series 5/7"
    terminator = b"\n"
    default_baud = 115200

    def setup(self) -> None:
        self._send("N")

    def read(self) -> float:
        return parse_reading(self._ask("?"))

    def zero(self) -> None:
        self._send("Z")
