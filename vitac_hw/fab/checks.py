"""Expected multimeter and first-light readings, computed from the pad physics model.

Why computed: a meter between a row and a column pin does not read that one unit. Every other unit
forms sneak paths (row -> unit -> column -> unit -> row -> unit -> column), so an unloaded 16 x 16 pad
reads about 1/8 of one unit's resistance. We solve the resistor network of simulated pads
(``vitac_hw.pad.physics.PadParams``) to give the ranges a tech should see.
"""

from __future__ import annotations

import numpy as np

from vitac_hw.fab.layout import tails
from vitac_hw.pad.design import PadDesign
from vitac_hw.pad.physics import ADC_LEVELS, PadParams, adc_code

SEEDS = range(24)
PRESS_N = 1.0
CONTACT_OHM = 2.0       # crimp/adhesive contact at the connector, per end


def _effective(g: np.ndarray) -> np.ndarray:
    """Pseudo-inverse of the Laplacian of the row/column network with unit conductances ``g`` (rows, cols)."""
    r, c = g.shape
    a = np.zeros((r + c, r + c))
    a[:r, r:] = g
    a[r:, :r] = g.T
    lap = np.diag(a.sum(axis=1)) - a
    return np.linalg.pinv(lap)


def _between(lp: np.ndarray, i: int, j: int) -> float:
    return float(lp[i, i] + lp[j, j] - 2 * lp[i, j])


def _band(values: list[float]) -> tuple[float, float]:
    lo, hi = np.percentile(values, [5, 95])
    return float(lo), float(hi)


def resistance_ranges(d: PadDesign, seeds=SEEDS) -> dict:
    """5-95 % ranges (ohm) over simulated pads: one unit alone and what the meter shows on the whole pad."""
    rows, cols = d.sections()[0][0], d.sections()[0][1]
    nr, nc = len(rows), len(cols)
    unit_alone, unit_1n, meter_unloaded, meter_pressed, row_row = [], [], [], [], []
    for s in seeds:
        p = PadParams.from_seed(s, nr, nc, dead_lines=False)
        g0 = p.static_conductance(np.zeros((nr, nc)))
        unit_alone += list((1.0 / g0).ravel())
        lp = _effective(g0)
        meter_unloaded += [_between(lp, i, nr + j) for i in range(nr) for j in range(nc)]
        row_row += [_between(lp, i, i + 1) for i in range(nr - 1)]
        i, j = s % nr, (3 * s) % nc
        f = np.zeros((nr, nc))
        f[i, j] = PRESS_N
        g1 = p.static_conductance(f)
        unit_1n.append(1.0 / g1[i, j])
        meter_pressed.append(_between(_effective(g1), i, nr + j))
    lengths = thread_lengths_mm(d)
    ohm_m = d.thread.ohm_per_m
    return {
        "unit_unloaded_alone_ohm": _band(unit_alone),
        "unit_1n_alone_ohm": _band(unit_1n),
        "meter_row_to_col_unloaded_ohm": _band(meter_unloaded),
        "meter_row_to_col_pressed_1n_ohm": _band(meter_pressed),
        "meter_adjacent_rows_unloaded_ohm": _band(row_row),
        "thread_end_to_end_ohm": (0.8 * min(lengths) / 1000 * ohm_m + CONTACT_OHM,
                                  1.25 * max(lengths) / 1000 * ohm_m + 2 * CONTACT_OHM),
        "short_below_ohm": 2 * (max(lengths) / 1000 * ohm_m + 2 * CONTACT_OHM),
        "section_shape": (nr, nc),
    }


def thread_lengths_mm(d: PadDesign) -> list[float]:
    """Connector pin to the far end of each thread: the tail plus the thread's run across the film."""
    ou, ov = d.outline_mm
    out = []
    for t in tails(d):
        run = ov if t.kind == "rows" else ou
        if d.readout.boards > 1 and t.kind == ("rows" if d.readout.split == "cols" else "cols"):
            run = run / 2
        out.append(d.tail_length_mm + run)
    return out


def first_light_counts(d: PadDesign, seeds=SEEDS) -> dict:
    """ADC counts a healthy section should stream: unloaded, and one unit under a 1 N press."""
    rows, cols = d.sections()[0]
    nr, nc = len(rows), len(cols)
    idle, pressed = [], []
    for s in seeds:
        p = PadParams.from_seed(s, nr, nc, dead_lines=False)
        idle += list(adc_code(p.true_voltage(np.zeros((nr, nc)))).ravel())
        f = np.zeros((nr, nc))
        i, j = s % nr, (5 * s) % nc
        f[i, j] = PRESS_N
        pressed.append(int(adc_code(p.true_voltage(f))[i, j]))
    return {"idle_counts": _band(idle), "pressed_1n_counts": _band(pressed), "full_scale": ADC_LEVELS - 1}


def fmt_ohm(value: float) -> str:
    """Human resistance: 4.2 MOhm, 38 kOhm, 12 Ohm."""
    for scale, unit in ((1e6, "MOhm"), (1e3, "kOhm")):
        if value >= scale:
            return f"{value / scale:.3g} {unit}"
    return f"{value:.3g} Ohm"
