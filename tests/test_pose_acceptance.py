"""The issue's acceptance run: 20 seeded simulated grasps of the hex key with the default pad and filter."""

from vitac_hw.pose.evaluate import benchmark
from vitac_hw.pose.field import distance_field
from vitac_hw.pose.filter import FilterConfig
from vitac_hw.pose.objects import hex_key


def test_twenty_grasps_meet_the_acceptance_figures(tmp_path, monkeypatch):
    monkeypatch.setenv("VITAC_HW_CACHE", str(tmp_path))
    key = hex_key()
    summary, _ = benchmark(key, distance_field(key.mesh), sequences=20, seed=0, config=FilterConfig())
    two, one = summary["two_fingers"], summary["one_finger"]
    assert two["add_s_mm_median"] <= 3.0
    assert two["rot_sym_deg_median"] <= 5.0
    assert one["truth_covered_fraction"] >= 0.8
