"""Which units a tip loads, and how each unit answered the heaviest block load (dead-unit detection)."""

from __future__ import annotations

import numpy as np

from vitac_hw.calibration.normalize import delta_conductance_us
from vitac_hw.calibration.plan import Point, SessionConfig
from vitac_hw.pad.design import load_design
from vitac_hw.sim.indenter import tip_footprint

FULL_COVER = 0.98        # a unit counts as under the tip when it carries 98 % of a fully covered cell's force


def tip_share(tips: list[list[float]], rows: int, cols: int, pitch: float) -> np.ndarray:
    """Share of the gauge force each unit carries under the mounted tips (sum over tips of unit-force maps)."""
    out = np.zeros((rows, cols))
    for r, c, radius in tips:
        out += tip_footprint(r, c, radius, rows, cols, pitch)
    return out / max(len(tips), 1)


def by_press(points: list[Point]) -> dict[int, list[Point]]:
    out: dict[int, list[Point]] = {}
    for p in points:
        out.setdefault(p.press, []).append(p)
    return out


def block_response_ratio(points: list[Point], rows: int, cols: int, config: SessionConfig,
                         pitch: float | None = None) -> np.ndarray:
    """Each unit's best response to the heaviest block load over the typical covered unit (NaN: never covered)."""
    pitch = pitch or load_design().pitch_mm
    best = np.full((rows, cols), np.nan)
    heaviest = max(config.loads)
    for pts in by_press(points).values():
        base = next(p for p in pts if p.level == -1)
        for p in pts:
            if p.level < 0 or p.target_n != heaviest:
                continue
            share = tip_share(p.tips, rows, cols, pitch)
            covered = share >= FULL_COVER * share.max()
            delta = delta_conductance_us(p.counts, base.counts)
            typical = np.median(delta[covered])
            if typical <= 0:
                continue
            ratio = np.where(covered, delta / typical, np.nan)
            best = np.fmax(best, ratio)
    return best
