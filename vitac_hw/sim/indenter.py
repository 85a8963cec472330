"""The simulated bench: a stand that presses flat round gauge tips onto a simulated pad.

It stands in for the lab tech (or a motorized stand) during an unattended calibration
on ``sim://``: the session tells it where to place its tips and what force to ramp to,
and the rig's board and gauge read it as their indenter. Several tips can be mounted at
once (a multi-pin fixture on one load cell, for the cross-talk check); the gauge reads
their sum, each unit feels the share of its tip footprint that falls on it.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np
from shapely.geometry import Point, box

from vitac_hw.pad.contact import round_tip_forces


@dataclass
class Ramp:
    """Force of one tip: linear from ``f0`` at ``t0`` to ``f1`` at ``t1``, then held."""

    t0: float = 0.0
    f0: float = 0.0
    t1: float = 0.0
    f1: float = 0.0

    def at(self, t: float) -> float:
        if t >= self.t1 or self.t1 <= self.t0:
            return self.f1 if t >= self.t0 else self.f0
        return self.f0 + (self.f1 - self.f0) * max(0.0, (t - self.t0) / (self.t1 - self.t0))


def unit_center_uv(row: float, col: float, rows: int, cols: int, pitch_mm: float) -> tuple[float, float]:
    """Face coordinates (mm) of the centre of unit (row, col); fractional indices address block centres."""
    return ((row + 0.5 - rows / 2) * pitch_mm, (col + 0.5 - cols / 2) * pitch_mm)


def tip_footprint(row: float, col: float, radius_mm: float, rows: int, cols: int, pitch_mm: float) -> np.ndarray:
    """Share of a flat tip's force carried by each unit (uniform pressure), conserving the force.

    The contact model samples each cell on a coarse grid, which over- or under-counts a
    tip as small as one cell by up to 30 %; the map is rescaled so that it sums to the
    exact share of the tip's area that lies on the active cells.
    """
    centre = unit_center_uv(row, col, rows, cols, pitch_mm)
    share = round_tip_forces(centre, radius_mm, 1.0, rows, cols, pitch_mm)
    disc = Point(*centre).buffer(radius_mm, quad_segs=64)
    active = box(-rows / 2 * pitch_mm, -cols / 2 * pitch_mm, rows / 2 * pitch_mm, cols / 2 * pitch_mm)
    total = share.sum()
    return share * (disc.intersection(active).area / disc.area / total) if total > 0 else share


class SimStand:
    """A stand over a simulated rig: ``place`` tips, ``ramp_to`` forces, ``release``.

    The stand is the rig's indenter while it exists. Force per unit is linear in the tip
    force for a flat tip (uniform pressure), so each tip's footprint is computed once.
    """

    def __init__(self, rig) -> None:
        self.rig = rig
        d = rig.design
        self.rows, self.cols, self.pitch = d.rows, d.cols, d.pitch_mm
        self._maps: list[np.ndarray] = []
        self._ramps: list[Ramp] = []
        rig.indenter = self

    def place(self, tips: list[tuple[float, float, float]]) -> None:
        """Mount tips given as (row, col, radius_mm) above unit or block centres; they start unloaded."""
        if any(r.f1 > 0 for r in self._ramps):
            raise RuntimeError("release the load before moving the tips")
        self._maps = [tip_footprint(r, c, radius, self.rows, self.cols, self.pitch) for r, c, radius in tips]
        self._ramps = [Ramp() for _ in tips]

    def ramp_to(self, forces: list[float], ramp_s: float) -> None:
        """Ramp every tip linearly from its present force to ``forces`` (N) over ``ramp_s`` seconds."""
        if len(forces) != len(self._ramps):
            raise ValueError(f"{len(self._ramps)} tips mounted, {len(forces)} forces given")
        t = self.rig.clock.now()
        self._ramps = [Ramp(t, r.at(t), t + ramp_s, float(f)) for r, f in zip(self._ramps, forces, strict=True)]

    def release(self, ramp_s: float) -> None:
        self.ramp_to([0.0] * len(self._ramps), ramp_s)

    def forces(self, t: float) -> np.ndarray:
        out = np.zeros((self.rows, self.cols))
        for m, r in zip(self._maps, self._ramps, strict=True):
            f = r.at(t)
            if f > 0:
                out += m * f
        return out

    def total_force(self, t: float) -> float:
        return float(sum(r.at(t) for r in self._ramps))

    def detach(self) -> None:
        """Take the stand off the rig (the pad is left unloaded)."""
        if self.rig.indenter is self:
            self.rig.indenter = None
