"""Simulated grasps: the counts the tracker sees must follow from the object's true geometry and the pad."""

import numpy as np
import pytest

from vitac_hw.pad.physics import PadParams
from vitac_hw.points import GripperModel, active_points
from vitac_hw.pose.objects import hex_key
from vitac_hw.pose.sequences import PHASES, SequenceSpec, simulate


@pytest.fixture(scope="module")
def key():
    return hex_key()


def _contacts(seq, step, finger):
    grip = GripperModel()
    pose = grip.finger_poses(step.ee_pose, step.opening_mm)[finger]
    return active_points(grip.pad, pose, step.counts[finger] - seq.baseline[finger], seq.spec.threshold_counts)[0]


def test_phases_and_who_touches(key):
    seq = simulate(key, SequenceSpec(seed=4, steps=(4, 3, 3, 2)))
    assert [s.phase for s in seq.steps] == [p for p, n in zip(PHASES, (4, 3, 3, 2), strict=True) for _ in range(n)]
    for s in seq.steps:
        n0, n1 = len(_contacts(seq, s, 0)), len(_contacts(seq, s, 1))
        if s.phase == "one_finger":
            assert n1 <= 1 and n0 >= 10        # finger 1 stands off (a noise spike at most)
        else:
            assert n0 >= 10 and n1 >= 10


def test_contacts_lie_on_the_true_flats_of_the_key(key):
    seq = simulate(key, SequenceSpec(seed=7, steps=(2, 3, 3, 2)))
    r = (key.mesh.bounds[1, 2] - key.mesh.bounds[0, 2]) / 2      # half the size across flats
    for s in seq.steps[2:]:
        inv = np.linalg.inv(s.truth)
        for finger in (0, 1):
            c = _contacts(seq, s, finger) @ inv[:3, :3].T + inv[:3, 3]
            # In the key's frame the pressed units sit on a flat (|z| = across flats / 2) and over the L.
            assert np.median(np.abs(np.abs(c[:, 2]) - r)) < 0.3
            inside_l = ((np.abs(c[:, 1]) < 3.5) & (c[:, 0] > -3.5)) | ((np.abs(c[:, 0]) < 3.5) & (c[:, 1] > -3.5))
            assert inside_l.mean() > 0.9


def test_dead_lines_read_nothing(key):
    seed = next(s for s in range(50) if PadParams.from_seed(2 * s, dead_lines=True).dead_rows)
    seq = simulate(key, SequenceSpec(seed=seed, steps=(1, 3, 1, 1), dead_lines=True))
    dead = PadParams.from_seed(2 * seed, dead_lines=True).dead_rows
    for s in seq.steps:
        assert (s.counts[0][dead] - seq.baseline[0][dead] <= seq.spec.threshold_counts).all()


def test_seeded_and_parametric(key):
    a = simulate(key, SequenceSpec(seed=3, steps=(2, 2, 2, 2)))
    b = simulate(key, SequenceSpec(seed=3, steps=(2, 2, 2, 2)))
    c = simulate(key, SequenceSpec(seed=5, steps=(2, 2, 2, 2)))
    assert all(np.array_equal(x.counts, y.counts) for x, y in zip(a.steps, b.steps, strict=True))
    assert not np.array_equal(a.steps[-1].counts, c.steps[-1].counts)
    # A stronger grip presses more units.
    soft = simulate(key, SequenceSpec(seed=3, steps=(1, 3, 1, 1), grip_force_n=1.0))
    hard = simulate(key, SequenceSpec(seed=3, steps=(1, 3, 1, 1), grip_force_n=8.0))
    assert len(_contacts(hard, hard.steps[3], 0)) > len(_contacts(soft, soft.steps[3], 0))
