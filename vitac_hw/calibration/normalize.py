"""From ADC counts to unit conductance, and the pad-level corrections built on it.

Why conductance: each unit's reading depends on every other unit on its sense line
(V_ij = Vcc G_ij / (sum_k G_kj + 1/R_ref)), so a count is not a property of the unit.
The exact inverse from one full frame (``conductance_from_voltages``) removes that
cross-talk; everything downstream (fits, gains, newtons) works on the conductance change
from the no-load baseline. The exact inverse needs absolute voltages, so the ADC's own
offset is estimated too, from how unpressed units on a loaded line dim.

Drift compensation is explicit: a baseline is whatever no-load frames the caller hands in.
"""

from __future__ import annotations

import warnings

import numpy as np
from scipy.optimize import minimize_scalar

from vitac_hw.pad.physics import ADC_LEVELS, R_REF_OHM, conductance_from_voltages

MICRO = 1e6            # responses are in microsiemens: log(dG/uS)
FLOOR_BIAS_LSB = 0.5   # the ADC truncates: a noisy mean count sits half an LSB below the input
DEAD_RATIO = 0.1       # a unit answering a known load with < 10 % of the pad's typical response is dead
DEAD_LINE_SHARE = 0.75  # a line with this share of dead units has a broken thread
LOADED_LSB = 6.0       # a unit this far from its line's median is loaded (noise is 1-2 LSB rms)


def voltages(counts: np.ndarray, shift_lsb: float = 0.0) -> np.ndarray:
    """Normalized voltages v = V/Vcc from (mean) counts, undoing truncation and the ADC shift."""
    return (np.asarray(counts, float) + FLOOR_BIAS_LSB - shift_lsb) / ADC_LEVELS


def conductance_us(counts: np.ndarray, shift_lsb: float = 0.0, r_ref: float = R_REF_OHM) -> np.ndarray:
    """Unit conductances (uS) from full frames (..., rows, cols), cross-talk removed."""
    v = np.clip(voltages(counts, shift_lsb), 0.0, None)
    return conductance_from_voltages(v, r_ref) * MICRO


def naive_conductance_us(counts: np.ndarray, shift_lsb: float = 0.0, r_ref: float = R_REF_OHM) -> np.ndarray:
    """The per-unit voltage-divider inversion that ignores the rest of the line (for comparison only)."""
    v = np.clip(voltages(counts, shift_lsb), 0.0, 1.0 - 1e-6)
    return v / (r_ref * (1.0 - v)) * MICRO


def delta_conductance_us(counts: np.ndarray, baseline_counts: np.ndarray, shift_lsb: float = 0.0) -> np.ndarray:
    """Conductance change from the no-load baseline (uS)."""
    return conductance_us(counts, shift_lsb) - conductance_us(baseline_counts, shift_lsb)


def log_response(delta_us: np.ndarray) -> np.ndarray:
    """log(dG/uS), -inf where there is no positive change."""
    d = np.asarray(delta_us, float)
    out = np.full(d.shape, -np.inf)
    np.log(d, out=out, where=d > 0)
    return out


def drift_shift(baseline_counts: np.ndarray, reference_counts: np.ndarray, alive: np.ndarray) -> float:
    """Readout drift (LSB) of a no-load frame against the reference baseline, over live units.

    The pad's leakage does not drift; the readout does, by the same amount on every unit,
    so the median difference is the drift.
    """
    d = np.asarray(baseline_counts, float) - np.asarray(reference_counts, float)
    return float(np.median(d[alive]))


def frame_drift(frames: np.ndarray, baseline_counts: np.ndarray, alive: np.ndarray,
                loaded_lsb: float = LOADED_LSB) -> np.ndarray:
    """Readout drift (LSB) of each frame (n, rows, cols) since ``baseline_counts``, from the frame itself.

    The readout's drift moves every unit by the same amount, and a sense line (column) that
    carries no load reads its baseline plus that drift and nothing else, while a loaded line
    also dims its other units (the shared pull-down). So the drift is the median, over the
    columns whose units all stay within ``loaded_lsb`` of the column's median, of that median.
    A frame with every line loaded gets 0 (the baseline alone is then the reference).
    """
    dev = np.asarray(frames, float) - np.asarray(baseline_counts, float)
    alive = np.asarray(alive, bool)
    median, top, bottom = (np.median, np.max, np.min) if alive.all() else (np.nanmedian, np.nanmax, np.nanmin)
    if not alive.all():
        dev = np.where(alive, dev, np.nan)
    with np.errstate(all="ignore"), warnings.catch_warnings():
        warnings.simplefilter("ignore", RuntimeWarning)      # all-dead columns are NaN, and skipped
        col = median(dev, axis=-2)
        clean = (top(dev, axis=-2) - col < loaded_lsb) & (col - bottom(dev, axis=-2) < loaded_lsb)
        drift = np.nanmedian(np.where(clean, col, np.nan), axis=-1)
    return np.nan_to_num(drift, nan=0.0)


def estimate_adc_shift(pairs: list[tuple[np.ndarray, np.ndarray, np.ndarray, float, float]],
                       max_lsb: float = 8.0) -> float:
    """The ADC's shift (LSB) at the reference baseline, from (baseline, loaded, pressed, drift_b, drift_l) tuples.

    On a sense line carrying a press, the unpressed units dim by exactly the factor
    (1 - sum v_loaded) / (1 - sum v_baseline): their conductance has not changed. That
    holds only for the right absolute voltages, which pins the shift. ``drift_b`` and ``drift_l``
    are the readout drift since the reference baseline when each frame was taken.
    """
    if not pairs:
        return 0.0

    def cost(s: float) -> float:
        total = 0.0
        for base, loaded, pressed, drift_b, drift_l in pairs:
            vb, vl = voltages(base, s + drift_b), voltages(loaded, s + drift_l)
            cols = pressed.any(axis=0)
            factor = (1.0 - vl.sum(axis=0)) / (1.0 - vb.sum(axis=0))
            pred = vb * factor[None, :]
            quiet = ~pressed & cols[None, :] & (base > 0.5)
            total += float(np.sum((vl[quiet] - pred[quiet]) ** 2))
        return total

    return float(minimize_scalar(cost, bounds=(-max_lsb, max_lsb), method="bounded", options={"xatol": 1e-3}).x)


def find_dead(response_ratio: np.ndarray) -> tuple[np.ndarray, list[int], list[int]]:
    """Dead units and broken lines from each unit's best response to a known load, relative to the pad.

    ``response_ratio`` is (rows, cols), NaN for units never loaded. Returns the dead mask
    (units on broken lines included), dead rows, dead columns.
    """
    ratio = np.asarray(response_ratio, float)
    tested = np.isfinite(ratio)
    dead = tested & (ratio < DEAD_RATIO)
    rows = [int(r) for r in range(ratio.shape[0])
            if tested[r].sum() and dead[r].sum() >= DEAD_LINE_SHARE * tested[r].sum()]
    cols = [int(c) for c in range(ratio.shape[1])
            if tested[:, c].sum() and dead[:, c].sum() >= DEAD_LINE_SHARE * tested[:, c].sum()]
    dead[rows, :] = True
    dead[:, cols] = True
    return dead, rows, cols


def block_sums(frame: np.ndarray, block: int = 2) -> np.ndarray:
    """Sum of each block x block group of units: the paper's 8 x 8 consistency map for 16 x 16."""
    r, c = frame.shape[-2:]
    return frame[..., : r - r % block, : c - c % block].reshape(
        *frame.shape[:-2], r // block, block, c // block, block).sum(axis=(-3, -1))


def coefficient_of_variation(values: np.ndarray) -> float:
    v = np.asarray(values, float)
    v = v[np.isfinite(v)]
    return float(np.std(v, ddof=1) / np.mean(v)) if v.size > 1 and np.mean(v) > 0 else float("nan")
