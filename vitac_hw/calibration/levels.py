"""Each characterized unit's level, narrowed with the equilibration presses.

Why: a film does not repeat exactly press to press (about 3 % in conductance), so the level
of a unit's curve, the mean of its few fitting presses, is itself uncertain by 3 % / sqrt(presses),
and that uncertainty is a force error on every later reading of the unit. The block tip of
the equilibration pass covers each characterized unit in about ten more presses, each a fresh
draw of the film's scatter, at a force the gauge and the tip's footprint give. Their mean
residual against the unit's own curve measures the curve's level error a second time.

Block and unit presses differ in ways common to every unit (the block presses hold no
preload, so the film has crept less; a real tip's pressure is not exactly uniform), so each
block load's mean residual over the characterized units is removed first: what is left is
each unit's own level error, with the scatter of its block presses. The two measurements are
combined by their variances, both measured: the fit's from the spread of its press intercepts,
the blocks' from the spread of the block presses. A block pass that carries no information
(a noisy tip, a unit barely covered) gets a weight near zero.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

MIN_PRESSES = 3   # block presses a unit needs before its level is moved
MIN_UNITS = 3     # characterized units needed to tell the common block offset from each unit's


@dataclass(frozen=True)
class BlockSample:
    """One block-press reading of a characterized unit against the unit's own fitted curve."""

    unit: tuple[int, int]
    press: int
    load: float          # the block load (N): its context (creep, tip) is shared by every unit
    residual: float      # ln response minus the unit's curve at the unit's share of the load
    force_n: float       # the unit's share of the load


def level_shifts(samples: list[BlockSample], fit_level_var: float) -> dict[tuple[int, int], tuple[float, int]]:
    """Shift (ln) to add to each unit's curve, and the block presses it rests on.

    ``fit_level_var`` is the variance of a unit's fitted level (ln², press scatter² / presses).
    Units with too few block presses, or a pass with too few units, get no shift.
    """
    units = sorted({s.unit for s in samples})
    if len(units) < MIN_UNITS or not np.isfinite(fit_level_var) or fit_level_var <= 0:
        return {}
    by_unit_load: dict[tuple[tuple[int, int], float], list[float]] = {}
    by_unit_press: dict[tuple[int, int], dict[int, list[BlockSample]]] = {u: {} for u in units}
    for s in samples:
        by_unit_load.setdefault((s.unit, s.load), []).append(s.residual)
        by_unit_press[s.unit].setdefault(s.press, []).append(s)
    offset: dict[float, list[float]] = {}
    for (_, load), residuals in by_unit_load.items():
        offset.setdefault(load, []).append(float(np.mean(residuals)))
    common = {load: float(np.mean(v)) for load, v in offset.items()}
    # within a press the loads share one draw of the scatter; the heaviest is the least noisy
    press_means = {u: [float(np.average([s.residual - common[s.load] for s in v], weights=[s.force_n**2 for s in v]))
                       for v in presses.values()] for u, presses in by_unit_press.items()}
    spreads = [np.var(m, ddof=1) for m in press_means.values() if len(m) >= 2]
    if not spreads:
        return {}
    press_var = float(np.mean(spreads))
    out = {}
    for u, means in press_means.items():
        if len(means) < MIN_PRESSES:
            continue
        block_var = press_var / len(means)
        weight = fit_level_var / (fit_level_var + block_var)
        out[u] = (weight * float(np.mean(means)), len(means))
    return out
