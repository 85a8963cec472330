"""The issue's acceptance run: 20 seeded simulated grasps of the hex key with the default pad and filter."""

from vitac_hw.pose.evaluate import benchmark
from vitac_hw.pose.field import distance_field
from vitac_hw.pose.filter import FilterConfig
from vitac_hw.pose.objects import hex_key
from vitac_hw.pose.sequences import SequenceSpec


def test_twenty_grasps_meet_the_acceptance_figures(tmp_path, monkeypatch):
    monkeypatch.setenv("VITAC_HW_CACHE", str(tmp_path))
    key = hex_key()
    summary, _ = benchmark(key, distance_field(key.mesh), sequences=20, seed=0, config=FilterConfig())
    two, one = summary["two_fingers"], summary["one_finger"]
    assert two["add_s_mm_median"] <= 3.0
    assert two["rot_sym_deg_median"] <= 5.0
    assert one["truth_covered_fraction"] >= 0.8


def test_one_arm_grasp_reports_its_ambiguity(tmp_path, monkeypatch):
    """Bend off the pads: the slide along the arm is unobservable. The filter must spread, not lie."""
    monkeypatch.setenv("VITAC_HW_CACHE", str(tmp_path))
    key = hex_key()
    spec = SequenceSpec(steps=(10, 10, 0, 0), grasp_shift_mm=(-25.0, 0.0))
    summary, _ = benchmark(key, distance_field(key.mesh), sequences=4, seed=100,
                           config=FilterConfig(particles=1500), spec=spec)
    assert summary["one_finger"]["truth_covered_fraction"] >= 0.75
    assert summary["one_finger"]["modes_median"] >= 2
    # Across the arm and in rotation it still locks on; along the arm the error is what the prior allows.
    assert summary["two_fingers"]["add_s_mm_median"] <= 3.0
    assert summary["two_fingers"]["rot_sym_deg_median"] <= 5.0
