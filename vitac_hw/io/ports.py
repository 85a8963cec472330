"""Device discovery: which reading boards are attached, by USB serial number and INFO reply.

This replaces hand-written udev symlinks: ``vitac-hw ports`` shows every USB serial
adapter a Nano uses (CH340, FT232R, ATmega16U2), and asks each one for INFO so the pad
id stored in its EEPROM tells which finger it is.
"""

from __future__ import annotations

from dataclasses import asdict, dataclass

from serial.tools import list_ports

from vitac_hw.errors import UserError
from vitac_hw.io.stream import DEFAULT_BAUD, query_info

NANO_USB_IDS = {
    (0x1A86, 0x7523): "CH340",
    (0x0403, 0x6001): "FT232R",
    (0x2341, 0x0043): "Arduino (16U2)",
    (0x2341, 0x0001): "Arduino (8U2)",
    (0x0403, 0x6015): "FT231X",
}


@dataclass
class PortEntry:
    device: str
    usb_serial: str | None
    adapter: str
    description: str
    info: dict | None = None
    error: str | None = None

    def as_dict(self) -> dict:
        return asdict(self)


def list_boards(probe: bool = True, baud: int = DEFAULT_BAUD, all_ports: bool = False) -> list[PortEntry]:
    """Attached USB serial adapters that could be a reading board, optionally asked for INFO."""
    out = []
    for p in sorted(list_ports.comports(), key=lambda p: p.device):
        adapter = NANO_USB_IDS.get((p.vid or 0, p.pid or 0))
        if adapter is None and not all_ports:
            continue
        entry = PortEntry(p.device, p.serial_number, adapter or "unknown", p.description or "")
        if probe:
            try:
                entry.info = query_info(p.device, baud).as_dict()
            except UserError as exc:
                entry.error = str(exc)
        out.append(entry)
    return out
