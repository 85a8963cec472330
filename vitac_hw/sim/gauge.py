"""A simulated force gauge on the rig's load path, speaking the Mark-10 or Imada DS2 protocol.

It reads the rig's indenter force at the rig's current time, so gauge and pad always
agree on what is pressing. Readings have the resolution and a little of the noise of a
real 50 N gauge.
"""

from __future__ import annotations

import numpy as np

from vitac_hw.sim.rig import SimRig

RESOLUTION_N = 0.001
NOISE_N = 0.003
UNITS = {"N": 1.0, "LB": 0.224809, "KG": 0.101972}


class SimGauge:
    """Command-response device: ``receive`` bytes from the host, replies collect in ``out``."""

    def __init__(self, rig: SimRig, proto: str = "mark10", seed: int = 0) -> None:
        if proto not in ("mark10", "imada"):
            raise ValueError(f"gauge proto must be 'mark10' or 'imada', not {proto!r}")
        self.rig = rig
        self.proto = proto
        self.unit = "N"
        self.tare = 0.0
        self.out = bytearray()
        self._line = bytearray()
        self._rng = np.random.default_rng([0x6A, seed])

    def force_n(self) -> float:
        """What the gauge measures now: the true force plus noise, in newtons."""
        t = self.rig.clock.now()
        return self.rig.total_force(t) + float(self._rng.normal(0.0, NOISE_N))

    def _reading(self) -> str:
        value = (self.force_n() - self.tare) * UNITS[self.unit]
        value = round(value / RESOLUTION_N) * RESOLUTION_N
        if self.proto == "imada":
            return f"{value:+.3f}{self.unit}"
        return f"{value:.3f} {self.unit.lower() if self.unit == 'LB' else self.unit}"

    def receive(self, data: bytes) -> None:
        for b in data:
            if b in (0x0D, 0x0A):
                if self._line:
                    self._command(self._line.decode("ascii", errors="replace").strip())
                    self._line.clear()
            else:
                self._line.append(b)

    def _command(self, cmd: str) -> None:
        if self.proto == "imada":
            if cmd == "D":
                self.out += (self._reading() + "\r").encode()
            return
        if cmd in ("?", "?C"):
            self.out += (self._reading() + "\r\n").encode()
        elif cmd == "Z":
            self.tare = self.force_n()
        elif cmd.upper() in UNITS:
            self.unit = cmd.upper()
        else:
            self.out += b"*10\r\n"  # Mark-10: invalid command
