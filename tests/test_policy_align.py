"""Tactile streams onto the policy clock: the documented rules, ages, clock mapping, bad timestamps."""

from __future__ import annotations

import numpy as np
import pytest
from hypothesis import assume, given, settings
from hypothesis import strategies as st

from vitac_hw.errors import UserError
from vitac_hw.policy.align import align, fit_clock, policy_ticks


def _stream(fps: float, seconds: float, start: float, seed: int) -> np.ndarray:
    """Jittered frame times of a board running at about ``fps``."""
    rng = np.random.default_rng(seed)
    steps = (1.0 / fps) * (1 + 0.2 * rng.uniform(-1, 1, int(seconds * fps)))
    return start + np.cumsum(steps)


@pytest.mark.parametrize("fps", [30.0, 164.5, 300.0])
def test_latest_rule_takes_the_newest_frame_at_or_before_each_tick(fps):
    t = _stream(fps, 5.0, 0.37, seed=int(fps))
    values = np.sin(t)[:, None, None] * np.ones((1, 16, 16))
    ticks = policy_ticks([t], 10.0)
    out = align(t, values, ticks, "latest")
    assert out.values.shape == (ticks.size, 16, 16)
    assert np.allclose(np.diff(ticks), 0.1)
    assert (out.age_s >= 0).all() and out.age_s.max() < 1.2 * 1.2 / fps
    # the frame used is the newest one stamped at or before the tick: no later frame qualifies
    assert np.allclose(out.values[:, 0, 0], np.sin(ticks - out.age_s))
    assert np.allclose(t[out.index], ticks - out.age_s)
    assert np.all(t[out.index] <= ticks)
    after = np.minimum(out.index + 1, t.size - 1)
    assert np.all((out.index == t.size - 1) | (t[after] > ticks))


def test_linear_rule_recovers_a_signal_linear_in_time():
    t = _stream(33.0, 4.0, 1.0, seed=1)
    values = 3.0 * t - 2.0
    ticks = policy_ticks([t], 10.0)
    out = align(t, values, ticks, "linear")
    assert np.allclose(out.values, 3.0 * ticks - 2.0)
    latest = align(t, values, ticks, "latest")
    assert np.array_equal(out.age_s, latest.age_s)
    assert np.abs(latest.values - (3.0 * ticks - 2.0)).max() > 0.01


def test_policy_ticks_start_when_every_stream_has_data():
    streams = [_stream(30.0, 3.0, 0.0, 2), _stream(150.0, 2.5, 0.25, 3), _stream(60.0, 3.0, 0.1, 4)]
    ticks = policy_ticks(streams, 10.0)
    for t in streams:
        assert ticks[0] >= t[0] and ticks[-1] <= t[-1]
        align(t, np.zeros(t.size), ticks)  # every tick has data
    assert ticks[0] == max(t[0] for t in streams)


def test_clock_fit_recovers_board_drift_and_offset_from_chunked_arrivals():
    rng = np.random.default_rng(0)
    board = np.arange(600) / 150.0
    rate, offset = 1.003, 1700000000.25
    true_host = offset + rate * board
    chunk_end = np.maximum.accumulate(true_host[np.minimum(np.arange(600) // 4 * 4 + 3, 599)])
    arrival = chunk_end + rng.uniform(0.0005, 0.004, 600)  # USB latency, several frames per chunk
    clock = fit_clock(board, arrival)
    assert clock.drift_ppm == pytest.approx(3000, abs=300)
    assert np.abs(clock(board) - true_host).max() < 0.002
    assert np.abs(arrival - true_host).max() > 0.01  # arrival times alone are much worse


def test_bad_timestamps_get_clear_errors():
    t = np.array([0.0, 0.1, 0.2, 0.15, 0.3])
    with pytest.raises(UserError, match="not strictly increasing at frame 3"):
        align(t, np.zeros(5), np.array([0.2]))
    with pytest.raises(UserError, match="mismatched timestamps: 4 timestamps for 5 frames"):
        align(t[:4], np.zeros(5), np.array([0.2]))
    with pytest.raises(UserError, match="precedes the first frame"):
        align(np.array([1.0, 2.0]), np.zeros(2), np.array([0.5, 1.5]))
    with pytest.raises(UserError, match="do not overlap"):
        policy_ticks([np.array([0.0, 1.0]), np.array([2.0, 3.0])])
    with pytest.raises(UserError, match="unknown alignment rule"):
        align(np.array([0.0, 1.0]), np.zeros(2), np.array([0.5]), rule="nearest")


@settings(max_examples=60, deadline=None)
@given(steps=st.lists(st.floats(1e-3, 0.05), min_size=2, max_size=80), phase=st.floats(0.0, 0.2),
       rate=st.sampled_from([5.0, 10.0, 30.0]))
def test_alignment_rules_hold_for_any_increasing_stream(steps, phase, rate):
    t = 3.0 + np.cumsum(steps)
    values = np.cos(t)
    ticks = t[0] + phase + np.arange(0.0, t[-1] - t[0] - phase, 1.0 / rate)
    assume(ticks.size > 0)
    latest = align(t, values, ticks, "latest")
    linear = align(t, values, ticks, "linear")
    used = t[latest.index]
    assert np.all(used <= ticks) and np.allclose(latest.age_s, ticks - used)
    later = latest.index + 1 < t.size
    assert np.all(t[latest.index[later] + 1] > ticks[later])
    lo = np.minimum(values[latest.index], values[np.minimum(latest.index + 1, t.size - 1)])
    hi = np.maximum(values[latest.index], values[np.minimum(latest.index + 1, t.size - 1)])
    assert np.all((linear.values >= lo - 1e-12) & (linear.values <= hi + 1e-12))
