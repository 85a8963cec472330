"""Imada DS2 force gauges: ``D`` requests one reading, e.g. ``+4.285N`` (unit, then mode flags)."""

from __future__ import annotations

from vitac_hw.gauges.base import Gauge, parse_reading


class ImadaDS2(Gauge):
    """The DS2 has no remote unit or zero command in this dialect: set newtons and tare on the gauge."""

    model = "Imada DS2"
    terminator = b"\r"
    default_baud = 19200

    def setup(self) -> None:
        """Nothing to configure remotely; the first read checks the line works."""

    def read(self) -> float:
        return parse_reading(self._ask("D"))

    def zero(self) -> None:
        """Tare by hand on the gauge; a host-side tare would hide a drifting load cell."""
