"""The calibration record on disk: round trip, and one clear error for every way it can be wrong."""

from __future__ import annotations

import json

import numpy as np
import pytest

from vitac_hw.calibration import Calibration, CalibrationError, validate_pad_name
from vitac_hw.calibration.fit import UnitFit
from vitac_hw.pad.physics import ADC_LEVELS, PadParams


def _calibration_from_truth(params: PadParams) -> Calibration:
    """A record built from a simulated pad's hidden parameters (what a perfect session would find)."""
    from vitac_hw.pad.physics import G_AT_1N, KNEE_SHARPNESS

    shape = (params.rows, params.cols)
    a = np.log(params.gain * G_AT_1N * 1e6)
    fit = UnitFit(3, 4, float(a[3, 4]), float(params.alpha[3, 4]), 0.0, KNEE_SHARPNESS,
                  float(np.log(params.f_sat[3, 4])), 0.01, 0.1, 12.0, 0.999, 0.01, 24, 0)
    return Calibration(
        pad="padR", meta={"date": "2026-01-01", "firmware": "0.1.0"},
        baseline_counts=params.true_voltage(np.zeros(shape)) * ADC_LEVELS - 0.5,
        noise_lsb=np.ones(shape), drift_lsb_per_min=np.zeros(shape), adc_shift_lsb=0.0,
        a=a, b1=params.alpha.copy(), psi=np.log(params.f_sat), b2=0.0, k=KNEE_SHARPNESS,
        f_min=np.full(shape, 0.1), f_max=np.full(shape, 12.0), log_gain=np.zeros(shape),
        dead=~params.alive_mask(), unit_fits=[fit], pad_fit=fit)


def test_round_trip_and_apply_recovers_forces(tmp_path):
    params = PadParams.from_seed(12, dead_lines=True)
    cal = _calibration_from_truth(params)
    path = cal.save(tmp_path / "padR")
    doc = json.loads(path.read_text())
    assert doc["schema_version"] == 1 and doc["pad"] == "padR"
    assert sorted(doc["arrays"]) == sorted(p.stem for p in path.parent.glob("*.npy"))
    back = Calibration.load(path.parent)
    forces = np.zeros((16, 16))
    forces[2:5, 7] = [1.0, 4.0, 8.0]       # three presses on one sense line
    frames = np.stack([params.true_voltage(forces), params.true_voltage(forces * 0.5)]) * ADC_LEVELS - 0.5
    out = back.apply(frames)
    alive = params.alive_mask()
    expect = np.stack([forces, forces * 0.5])
    assert np.allclose(out.force_n[:, alive], expect[:, alive], atol=1e-6)
    assert (out.force_n[:, ~alive] == 0).all() and not out.in_range[:, ~alive].any()
    assert out.normalized.max() <= 1.0 and out.normalized[0, 4, 7] == pytest.approx(8.0 / back.saturation_n)


@pytest.mark.parametrize("name", ["../etc", "a/b", "a\\b", "..", "", ".hidden", "x" * 65, "pad 3", "pad..3"])
def test_bad_pad_names_are_refused(name):
    with pytest.raises(CalibrationError):
        validate_pad_name(name)


def test_good_pad_names_pass():
    for name in ("pad3", "left-index_2", "lab.A"):
        assert validate_pad_name(name) == name


def _saved(tmp_path):
    cal = _calibration_from_truth(PadParams.from_seed(1))
    return cal.save(tmp_path / "padR")


@pytest.mark.parametrize(("damage", "message"), [
    (lambda d, p: p.write_text("{not json"), "not valid JSON"),
    (lambda d, p: p.write_text(json.dumps({**d, "schema_version": 99})), "schema_version 99"),
    (lambda d, p: p.write_text(json.dumps({k: v for k, v in d.items() if k != "shape"})), "malformed"),
    (lambda d, p: p.write_text(json.dumps({**d, "arrays": {**d["arrays"], "a": "../../a.npy"}})), "plain name"),
    (lambda d, p: np.save(p.parent / "psi.npy", np.zeros((8, 8))), r"psi is \(8, 8\)"),
    (lambda d, p: (p.parent / "dead.npy").unlink(), "dead unreadable"),
    (lambda d, p: np.save(p.parent / "b1.npy", np.array([{"x": 1}], dtype=object), allow_pickle=True),
     "b1 unreadable"),
])
def test_damaged_records_fail_with_one_clear_line(tmp_path, damage, message):
    path = _saved(tmp_path)
    damage(json.loads(path.read_text()), path)
    with pytest.raises(CalibrationError, match=message) as err:
        Calibration.load(path)
    assert "\n" not in str(err.value)


def test_missing_record_and_board_mismatch(tmp_path):
    with pytest.raises(CalibrationError, match="vitac-hw calibrate"):
        Calibration.load("nosuchpad", pads_dir=tmp_path)
    cal = Calibration.load(_saved(tmp_path))
    cal.check_board("padR", 16, 16)
    with pytest.raises(CalibrationError, match="pad id 'other'"):
        cal.check_board("other", 16, 16)
    with pytest.raises(CalibrationError, match="8x16"):
        cal.check_board("padR", 8, 16)
    with pytest.raises(CalibrationError, match="frames are 8x8"):
        cal.apply(np.zeros((8, 8)))


def test_apply_on_a_batch_equals_frame_by_frame():
    """Cross-talk removal sums each sense line over driven lines: a batch axis must not join that sum."""
    cal = Calibration.load("pad3")
    frames = np.random.default_rng(0).integers(0, 700, (6, 16, 16))
    batch = cal.apply(frames)
    one_by_one = np.stack([cal.apply(f).force_n for f in frames])
    assert np.allclose(batch.force_n, one_by_one) and batch.force_n.any()
