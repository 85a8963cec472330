"""The common gauge interface (`open_gauge`, in the package, picks the driver from a URL).

URLs: ``mark10:PORT`` (Mark-10 Series 5/7), ``imada:PORT`` (Imada DS2), a bare serial
port (taken as a Mark-10), or ``sim://gauge?...`` (the simulated gauge of a simulated
rig; ``proto=imada`` selects the Imada dialect). ``?baud=N`` sets the baud rate of a
real port.
"""

from __future__ import annotations

import re

import serial

from vitac_hw.errors import UserError

TO_NEWTON = {"n": 1.0, "kn": 1000.0, "kg": 9.80665, "kgf": 9.80665, "g": 0.00980665, "gf": 0.00980665,
             "lb": 4.4482216, "lbf": 4.4482216, "oz": 0.27801385, "ozf": 0.27801385, "k": 9.80665, "l": 4.4482216}
READING_RE = re.compile(r"^\s*([+-]?\s*\d+(?:\.\d*)?|[+-]?\.\d+)\s*([A-Za-z]*)")


class GaugeError(UserError):
    """The gauge did not answer, answered garbage, or reported an error code."""


def parse_reading(text: str, default_unit: str = "n") -> float:
    """Newtons from a gauge reply such as ``4.285 N``, ``+1.250kgf`` or ``-0.52 lbF``.

    A unit suffix is converted; letters after a known unit (Imada mode/judgement flags)
    are ignored. Mark-10 error replies (``*10``...) raise :class:`GaugeError`.
    """
    s = text.strip()
    if s.startswith("*"):
        raise GaugeError(f"gauge reported error {s!r}")
    m = READING_RE.match(s)
    if not m:
        raise GaugeError(f"unreadable gauge reply {s!r}")
    value = float(m.group(1).replace(" ", ""))
    letters = m.group(2).lower()
    for n in range(len(letters), 0, -1):   # longest known unit prefix: "lbf" before "lb" before "l"
        if letters[:n] in TO_NEWTON:
            return value * TO_NEWTON[letters[:n]]
    if letters:
        raise GaugeError(f"unknown unit {m.group(2)!r} in gauge reply {s!r}")
    return value * TO_NEWTON[default_unit]


class Gauge:
    """A force gauge on a serial line: ``read()`` newtons, ``zero()`` the tare, ``close()``."""

    model = "gauge"
    terminator = b"\r"

    def __init__(self, port: serial.SerialBase, url: str) -> None:
        self.port = port
        self.url = url

    def _ask(self, command: str) -> str:
        try:
            self.port.reset_input_buffer()
            self.port.write(command.encode("ascii") + b"\r")
            raw = bytearray()
            while not raw.endswith(self.terminator):   # whole chunks, not pyserial's byte-by-byte read_until
                chunk = self.port.read(max(1, self.port.in_waiting))
                if not chunk:
                    break
                raw += chunk
        except (serial.SerialException, OSError) as exc:
            raise GaugeError(f"gauge {self.url} unplugged or unreadable: {exc}") from None
        if not raw.endswith(self.terminator):
            raise GaugeError(f"gauge {self.url} did not answer {command!r} (check cable, baud rate and mode)")
        return bytes(raw).decode("ascii", errors="replace")

    def _send(self, command: str) -> None:
        try:
            self.port.write(command.encode("ascii") + b"\r")
        except (serial.SerialException, OSError) as exc:
            raise GaugeError(f"gauge {self.url} unplugged or unwritable: {exc}") from None

    def read(self) -> float:
        raise NotImplementedError

    def zero(self) -> None:
        raise NotImplementedError

    def close(self) -> None:
        self.port.close()

    def __enter__(self) -> Gauge:
        return self

    def __exit__(self, *exc: object) -> None:
        self.close()

