"""The simulated pad must be as imperfect as a real one (docs/simulator.md): measure each flaw."""

import numpy as np
import pytest

from vitac_hw.pad.contact import round_tip_forces, sphere_forces
from vitac_hw.pad.physics import (
    PadModel,
    PadParams,
    adc_code,
    conductance_from_voltages,
    sense_voltages,
)


def _unit_press(shape, r, c, f):
    forces = np.zeros(shape)
    forces[r, c] = f
    return forces


def _press_cycle(model, r, c, peak, t0, steps=40, dt=0.05):
    """Load to ``peak`` and unload; returns (force, reading) for the loading and unloading halves."""
    up = np.linspace(0.1, peak, steps)
    down = up[::-1]
    out = []
    t = t0
    for branch in (up, down):
        vals = []
        for f in branch:
            vals.append(model.read(_unit_press(model.shape, r, c, f), t, "precise")[r, c])
            t += dt
        out.append(np.array(vals, float))
    model.read(np.zeros(model.shape), t, "precise")  # release: ends the press
    return up, out[0], out[1][::-1], t + 1.0


def test_readout_formula_and_its_exact_inverse():
    rng = np.random.default_rng(0)
    g = rng.uniform(0, 2e-4, (16, 16))
    v = sense_voltages(g, 10_000.0)
    j = 5
    expected = g[3, j] / (g[:, j].sum() + 1 / 10_000.0)
    assert np.isclose(v[3, j], expected)
    assert np.allclose(conductance_from_voltages(v, 10_000.0), g, rtol=1e-10, atol=1e-18)


def test_reading_is_about_linear_in_log_force_then_saturates():
    p = PadParams.from_seed(1, dead_lines=False)
    f = np.geomspace(1, 9, 9)
    v = np.array([p.true_voltage(_unit_press((16, 16), 4, 4, x))[4, 4] for x in f])
    slope, icpt = np.polyfit(np.log(f), v, 1)
    resid = v - (slope * np.log(f) + icpt)
    assert slope > 0 and np.abs(resid).max() < 0.06 * (v.max() - v.min())
    above = [p.true_voltage(_unit_press((16, 16), 4, 4, x))[4, 4] for x in (p.f_sat[4, 4] + 1, 14.0)]
    assert above[1] - above[0] < 0.1 * (v[-1] - v[0])  # flat above the saturation onset


def test_part_to_part_gain_spread_is_about_20_percent():
    spreads = [np.std(np.log(PadParams.from_seed(s).gain)) for s in range(5)]
    assert 0.12 < np.mean(spreads) < 0.25


def test_single_unit_repeatability_is_about_3_percent():
    m = PadModel.from_seed(2, dead_lines=False)
    t, vals = 0.0, []
    for _ in range(30):
        vals.append(m.conductance(_unit_press(m.shape, 6, 6, 4.0), t)[6, 6])
        m.conductance(np.zeros(m.shape), t + 0.01)
        t += 5.0
    rel = np.std(vals) / np.mean(vals)
    assert 0.015 < rel < 0.05


def test_hysteresis_unloading_reads_higher_by_about_10_percent():
    m = PadModel.from_seed(4, dead_lines=False)
    f, load, unload, _ = _press_cycle(m, 3, 3, 8.0, 0.0)
    mid = (f > 2) & (f < 6)
    g_ratio = np.mean(unload[mid] / load[mid])
    assert unload[mid].mean() > load[mid].mean()
    assert 1.02 < g_ratio < 1.2


def test_adc_noise_is_about_one_lsb_in_precise_mode():
    m = PadModel.from_seed(5, dead_lines=False)
    forces = _unit_press(m.shape, 8, 8, 3.0)
    m.read(forces, 0.0, "precise")
    reads = np.array([m.read(forces, 10.0 + 1e-4 * k, "precise")[8, 8] for k in range(300)], float)
    assert 0.6 < reads.std() < 1.6


def test_baseline_drifts_over_minutes():
    m = PadModel.from_seed(6, dead_lines=False)
    zero = np.zeros(m.shape)
    early = np.mean([m.read(zero, t, "precise").mean() for t in np.linspace(0, 5, 20)])
    late = np.mean([m.read(zero, t, "precise").mean() for t in np.linspace(600, 605, 20)])
    assert abs(late - early) > 1.0


def test_creep_under_constant_load():
    m = PadModel.from_seed(7, dead_lines=False)
    forces = _unit_press(m.shape, 2, 9, 5.0)
    g0 = m.conductance(forces, 0.0)[2, 9]
    g1 = m.conductance(forces, 10.0)[2, 9]
    assert 1.01 < g1 / g0 < 1.06


def test_some_seeds_have_a_dead_line_and_it_reads_zero():
    dead = [s for s in range(40) if PadParams.from_seed(s).dead_rows or PadParams.from_seed(s).dead_cols]
    assert 0.15 * 40 < len(dead) < 0.6 * 40
    p = PadParams.from_seed(dead[0])
    v = p.true_voltage(np.full((16, 16), 3.0))
    if p.dead_rows:
        assert np.all(v[p.dead_rows[0]] == 0)
    else:
        assert np.all(v[:, p.dead_cols[0]] == 0)


def test_same_seed_same_pad_other_seed_other_pad():
    a, b, c = PadParams.from_seed(9), PadParams.from_seed(9), PadParams.from_seed(10)
    assert np.array_equal(a.gain, b.gain) and not np.allclose(a.gain, c.gain)


def test_cross_talk_between_units_on_one_sense_line():
    p = PadParams.from_seed(3, dead_lines=False)
    alone = p.true_voltage(_unit_press((16, 16), 2, 7, 4.0))[2, 7]
    both = _unit_press((16, 16), 2, 7, 4.0) + _unit_press((16, 16), 10, 7, 6.0)
    other_col = _unit_press((16, 16), 2, 7, 4.0) + _unit_press((16, 16), 10, 8, 6.0)
    assert p.true_voltage(both)[2, 7] < 0.9 * alone  # shares sense line 7: reading drops
    assert np.isclose(p.true_voltage(other_col)[2, 7], alone)  # other sense line: no effect


def test_round_tip_spreads_force_uniformly_and_conserves_it():
    f = round_tip_forces((0.0, 0.0), 7.5, 11.0, 16, 16, 1.75)
    assert np.isclose(f.sum(), 11.0, rtol=0.03)  # 15 mm tip fits inside the 28 mm active area
    inner = f[6:10, 6:10]
    assert np.allclose(inner, inner.mean(), rtol=1e-6)


def test_sphere_press_is_peaked_and_conserves_force():
    f = sphere_forces((0.0, 0.0), 10.0, 5.0, 16, 16, 1.75)
    assert np.isclose(f.sum(), 5.0)
    assert f[7:9, 7:9].min() > f[6, 6] > 0 and f[2, 2] == 0


def test_adc_code_is_floor_and_clipped():
    assert adc_code(np.array([0.0, 0.5, 1023.9 / 1024, 1.2, -0.1])).tolist() == [0, 512, 1023, 1023, 0]


def test_readout_and_inverse_work_on_batches_of_frames():
    rng = np.random.default_rng(1)
    g = rng.uniform(0, 2e-4, (5, 16, 16))
    v = sense_voltages(g)
    assert np.allclose(v[3], sense_voltages(g[3]))
    assert np.allclose(conductance_from_voltages(v), g, rtol=1e-10, atol=1e-18)


# --- response families ---------------------------------------------------------------------

def _loglog(p: PadParams, r: int, c: int, forces: np.ndarray) -> np.ndarray:
    f = np.zeros((forces.size, p.rows, p.cols))
    f[:, r, c] = forces
    return np.log(p.load_conductance(f)[:, r, c])


def test_curved_family_bends_in_log_log_and_its_shape_varies_per_unit():
    """Below the knee ln G = const + alpha ln F - c ln^2 F: a quadratic fit over 0.2-5 N recovers -c,
    and units differ in c, not only in gain."""
    p = PadParams.from_seed(3, dead_lines=False, law="curved")
    f = np.geomspace(0.2, 5, 30)
    curv = []
    for r, c in [(1, 2), (5, 9), (8, 4), (12, 13), (14, 1)]:
        quad = np.polyfit(np.log(f), _loglog(p, r, c, f), 2)[0]
        assert quad == pytest.approx(-p.curvature[r, c], abs=0.01)
        curv.append(-quad)
    assert 0.005 < np.mean(curv) < 0.06 and np.std(curv) > 0.003
    flat = PadParams.from_seed(3, dead_lines=False)
    assert abs(np.polyfit(np.log(f), _loglog(flat, 1, 2, f), 2)[0]) < 0.005    # the power law does not bend
    assert np.all(np.diff(_loglog(p, 5, 9, np.geomspace(0.05, 20, 200))) >= -1e-12)   # never decreasing


def test_soft_family_halves_its_slope_at_f_sat():
    p = PadParams.from_seed(1, dead_lines=False, law="soft")
    fs = p.f_sat[6, 6]
    x = np.log(np.array([fs * 0.999, fs * 1.001]))
    slope = np.diff(_loglog(p, 6, 6, np.exp(x)))[0] / np.diff(x)[0]
    assert slope == pytest.approx(p.alpha[6, 6] / 2, rel=0.01)
    sharp = np.diff(_loglog(PadParams.from_seed(1, dead_lines=False), 6, 6, np.array([6.0, 7.0])))[0]
    assert np.diff(_loglog(p, 6, 6, np.array([6.0, 7.0])))[0] < sharp      # softer: bends earlier


def _write_table(path, f, g):
    path.write_text("force_n,conductance_s\n" + "".join(f"{a:.6g},{b:.6g}\n" for a, b in zip(f, g, strict=True)))


def test_table_law_follows_the_csv_for_the_nominal_unit(tmp_path):
    """With gain 1, alpha 1 and f_sat 9.5 N a unit's curve goes through the clean table's rows (scaled to
    G(1 N) = 25 uS), smoothly: no slope jump at a row, as a film's curve has none."""
    f = np.geomspace(0.05, 20, 25)
    g = 1e-5 * f**0.7 / (1 + (f / 7.0) ** 4) ** (0.7 / 4)
    table = tmp_path / "film.csv"
    _write_table(table, f, g)
    p = PadParams.from_seed(2, dead_lines=False, law=f"table:{table}")
    p.gain[:], p.alpha[:], p.f_sat[:] = 1.0, 1.0, 9.5
    at_1n = _loglog(p, 4, 4, np.array([1.0]))[0]
    rows = f[(f > 0.2) & (f < 15)]
    on_rows = np.exp(_loglog(p, 4, 4, rows) - at_1n)
    # through every row of the CSV (its ratio to the row nearest 1 N is the table's own)
    k1 = int(np.argmin(np.abs(np.log(f))))
    ratio = on_rows / on_rows[np.searchsorted(rows, f[k1])]
    assert np.allclose(ratio, np.interp(rows, f, g) / g[k1], rtol=1e-4)   # the CSV holds 6 digits
    assert np.exp(at_1n) == pytest.approx(25e-6, rel=1e-9)
    # between rows: inside the bracket of its neighbours, and the log-log slope has no jump at a row
    mid = np.sqrt(rows[:-1] * rows[1:])
    y_mid = _loglog(p, 4, 4, mid)
    y_rows = _loglog(p, 4, 4, rows)
    assert np.all((y_mid > y_rows[:-1]) & (y_mid < y_rows[1:]))
    h = 1e-4
    left = (_loglog(p, 4, 4, rows[1:-1]) - _loglog(p, 4, 4, rows[1:-1] * np.exp(-h))) / h
    right = (_loglog(p, 4, 4, rows[1:-1] * np.exp(h)) - _loglog(p, 4, 4, rows[1:-1])) / h
    assert np.max(np.abs(left - right)) < 0.01


def _onset_by_hand(x: np.ndarray, y: np.ndarray) -> float:
    """Lowest force above 4 N where the log-log slope is below half its 1-4 N chord slope."""
    chord = (np.interp(np.log(4.0), x, y) - np.interp(0.0, x, y)) / np.log(4.0)
    return float(np.exp(x[np.argmax((x > np.log(4.0)) & (np.gradient(y, x) < 0.5 * chord))]))


def test_a_noisy_table_is_the_smooth_film_it_was_measured_on(tmp_path):
    """Rows measured with 0.35 % noise on a film with a sharp knee: the simulated unit's curve keeps the
    film's saturation onset (an interpolant would carry the rows' noise into the slope that defines it)
    and stays within the rows' noise of them."""
    def film(force):
        return 2e-5 * force**1.15 * np.exp(-0.04 * np.log(force) ** 2) / (1 + (force / 8.5) ** 6) ** (1.15 / 6)

    x = np.linspace(np.log(0.5), np.log(19.0), 6000)
    truth = _onset_by_hand(x, np.log(film(np.exp(x))))
    f = np.geomspace(0.1, 20, 32)
    errors, worst_row = [], 0.0
    for k in range(8):
        g = np.maximum.accumulate(film(f) * np.exp(np.random.default_rng(k).normal(0.0, 0.0035, f.size)))
        table = tmp_path / f"film{k}.csv"
        _write_table(table, f, g)
        p = PadParams.from_seed(2, dead_lines=False, law=f"table:{table}")
        p.gain[:], p.alpha[:], p.f_sat[:] = 1.0, 1.0, 9.5
        errors.append(_onset_by_hand(x, _loglog(p, 4, 4, np.exp(x))) - truth)
        on_rows = _loglog(p, 4, 4, f[1:-1]) - _loglog(p, 4, 4, np.array([1.0]))[0]
        worst_row = max(worst_row, float(np.max(np.abs(on_rows - np.log(g[1:-1] / film(1.0))))))
    assert np.mean(np.abs(errors)) < 0.15 and np.max(np.abs(errors)) < 0.25, errors
    assert worst_row < 4 * 0.0035


def test_table_law_through_the_url_and_bad_tables_fail_in_one_line(tmp_path):
    import serial

    import vitac_hw  # noqa: F401  (registers sim://)
    from vitac_hw.sim.rig import find_rig

    f = np.geomspace(0.1, 15, 10)
    table = tmp_path / "ok.csv"
    _write_table(table, f, 2e-5 * f)
    port = serial.serial_for_url(f"sim://tabl?seed=1&law=table:{table}&scene=idle", timeout=0.5)
    port.close()
    assert find_rig("tabl").params.law == "table"
    bad = tmp_path / "bad.csv"
    for text, why in (("force,g\n1,2\n", "header"), ("force_n,conductance_s\n1,2\n2,1\n3,3\n4,4\n5,5\n", "increasing"),
                      ("force_n,conductance_s\n1,1\n2,2\n3,3\n4,4\n", "at least 5 rows"),
                      ("force_n,conductance_s\n1,x\n", "could not convert")):
        bad.write_text(text)
        with pytest.raises(serial.SerialException, match=why) as err:
            serial.serial_for_url(f"sim://tabl2?law=table:{bad}", timeout=0.5)
        assert "\n" not in str(err.value)
    with pytest.raises(serial.SerialException, match="unknown response law"):
        serial.serial_for_url("sim://tabl3?law=cubic", timeout=0.5)


def test_every_law_draws_the_same_gains_onsets_and_dead_lines():
    a, b = PadParams.from_seed(4), PadParams.from_seed(4, law="curved")
    assert np.array_equal(a.gain, b.gain) and np.array_equal(a.f_sat, b.f_sat) and a.dead_rows == b.dead_rows


def test_curved_law_takes_its_mean_curvature_and_the_slope_falls_by_it():
    """``curved:C``: the log-log slope of a unit falls by 2 c per ln N below the knee (d/dx of -c x^2)."""
    from vitac_hw.pad.physics import LawError

    p = PadParams.from_seed(4, dead_lines=False, law="curved:0.06")
    assert np.mean(p.curvature) == pytest.approx(0.06, abs=0.003)
    x = np.log(np.array([1.0, 2.0, 4.0]))
    y = _loglog(p, 3, 3, np.exp(x))
    slopes = np.diff(y) / np.diff(x)   # chords centred at ln 1.41 and ln 2.83
    fall = (slopes[0] - slopes[1]) / (np.log(2.83) - np.log(1.41))
    assert fall == pytest.approx(2 * p.curvature[3, 3], rel=0.1)
    for bad in ("curved:x", "curved:-1", "curved:0.9"):
        with pytest.raises(LawError, match="curvature"):
            PadParams.from_seed(0, law=bad)
