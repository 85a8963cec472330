"""Fit and normalization against the pad physics: recover hidden parameters, not restate the code."""

from __future__ import annotations

import numpy as np
import pytest

from vitac_hw.calibration.fit import Press, fit_units, hysteresis, pad_shape
from vitac_hw.calibration.normalize import (
    MICRO,
    block_sums,
    conductance_us,
    estimate_adc_shift,
    find_dead,
    naive_conductance_us,
)
from vitac_hw.pad.physics import ADC_LEVELS, PadParams, sense_voltages

FORCES = np.r_[np.geomspace(0.1, 3, 8), np.linspace(3.5, 12, 16)]


def _presses(params: PadParams, units, rng, noise=0.005, presses=3, scatter=0.03):
    out = []
    for r, c in units:
        f = np.zeros((FORCES.size, params.rows, params.cols))
        f[:, r, c] = FORCES
        g = np.array([params.static_conductance(m)[r, c] for m in f]) - params.g_leak[r, c]
        for _ in range(presses):
            y = np.log(g * MICRO) + rng.normal(0, scatter) + rng.normal(0, noise, FORCES.size)
            out.append(Press(r, c, FORCES.copy(), y))
    return out


@pytest.mark.parametrize("seed", [0, 5, 11])
def test_joint_fit_recovers_each_units_saturation_onset_and_exponent(seed):
    p = PadParams.from_seed(seed, dead_lines=False)
    rng = np.random.default_rng(seed)
    units = [(int(r), int(c)) for r, c in rng.choice(16, size=(6, 2))]
    fits = fit_units(_presses(p, dict.fromkeys(units), rng))
    for u in fits:
        assert abs(u.onset_n - p.f_sat[u.row, u.col]) < 0.5
        assert abs(u.b1 - p.alpha[u.row, u.col]) < 0.03
        assert u.r2 > 0.999
        assert 0 < u.onset_sigma_n < 0.5


def test_fit_shrugs_off_outliers():
    p = PadParams.from_seed(2, dead_lines=False)
    rng = np.random.default_rng(2)
    presses = _presses(p, [(3, 4), (9, 12)], rng)
    for pr in presses:                            # two bumped points per press (+65 %), anywhere
        pr.log_response[rng.choice(FORCES.size, 2, replace=False)] += 0.5
    for u in fit_units(presses):
        assert abs(u.onset_n - p.f_sat[u.row, u.col]) < 0.5
        assert u.n_outliers >= 6


def test_inverse_map_returns_the_force_and_flags_outside_the_range():
    p = PadParams.from_seed(4, dead_lines=False)
    rng = np.random.default_rng(4)
    (u,) = fit_units(_presses(p, [(5, 5)], rng, noise=0.002, scatter=0.0))
    f_true = np.array([0.5, 1.0, 3.0, 6.0, 8.0])
    f, ok = u.force(u.predict(f_true))
    assert np.allclose(f, f_true, rtol=1e-3) and ok.all()
    f, ok = u.force(u.predict(np.array([0.01, 40.0])))
    assert not ok.any()
    lo, hi = u.linear_band()
    assert FORCES[0] <= lo < 1.0 and 5.0 < hi < u.onset_n


def test_hysteresis_measures_the_unloading_excess():
    p = PadParams.from_seed(6, dead_lines=False)
    rng = np.random.default_rng(6)
    (u,) = fit_units(_presses(p, [(8, 8)], rng, noise=0.002, scatter=0.0))
    f = np.array([2.0, 4.0, 6.0])
    assert hysteresis(u, f, u.predict(f) + np.log(1.08)) == pytest.approx(0.08, abs=0.01)
    assert hysteresis(u, f[:1], u.predict(f[:1])) is None
    assert pad_shape([u]).onset_n == pytest.approx(u.onset_n)


def test_exact_inverse_removes_crosstalk_the_naive_divider_keeps():
    p = PadParams.from_seed(7, dead_lines=False)
    forces = np.zeros((16, 16))
    forces[[2, 6, 10, 14], 5] = 5.0        # four presses on one sense line
    forces[3, 9] = 2.0
    g_true = p.static_conductance(forces) * MICRO
    counts = sense_voltages(g_true / MICRO) * ADC_LEVELS - 0.5     # mean counts of a noisy truncating ADC
    comp = conductance_us(counts)
    naive = naive_conductance_us(counts)
    pressed = forces > 0
    assert np.max(np.abs(comp - g_true)[pressed] / g_true[pressed]) < 1e-9
    line = [2, 6, 10, 14]
    assert np.min(np.abs(naive - g_true)[line, 5] / g_true[line, 5]) > 0.5
    batch = conductance_us(np.stack([counts, counts * 0.5]))
    assert np.allclose(batch[0], comp) and np.allclose(batch[1], conductance_us(counts * 0.5))


def test_adc_shift_is_recovered_from_how_a_loaded_line_dims():
    p = PadParams.from_seed(8, dead_lines=False)
    rng = np.random.default_rng(8)
    shift = 1.37
    pairs = []
    for r, c in [(2, 3), (7, 11), (12, 6)]:
        f = np.zeros((16, 16))
        f[r, c] = 11.0
        base = p.true_voltage(np.zeros((16, 16))) * ADC_LEVELS + shift - 0.5 + rng.normal(0, 0.03, (16, 16))
        loaded = p.true_voltage(f) * ADC_LEVELS + shift - 0.5 + rng.normal(0, 0.03, (16, 16))
        pairs.append((base, loaded, f > 0, 0.0, 0.0))
    assert estimate_adc_shift(pairs) == pytest.approx(shift, abs=0.1)


def test_dead_lines_and_units_are_found():
    ratio = np.random.default_rng(1).uniform(0.7, 1.3, (16, 16))
    ratio[4, :] = 0.01                    # broken driven thread
    ratio[:, 9] = 0.0                     # broken sense thread
    ratio[12, 2] = 0.02                   # one dead unit
    ratio[0, 0] = np.nan                  # never tested
    dead, rows, cols = find_dead(ratio)
    assert rows == [4] and cols == [9]
    assert dead[12, 2] and dead.sum() == 16 + 16 - 1 + 1


def test_block_sums_are_the_8x8_consistency_map():
    frame = np.arange(256, dtype=float).reshape(16, 16)
    b = block_sums(frame)
    assert b.shape == (8, 8)
    assert b[0, 0] == 0 + 1 + 16 + 17 and b.sum() == frame.sum()
