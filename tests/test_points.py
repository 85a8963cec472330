"""Tactile point cloud: checked against geometric facts, not against the code's own constants."""

import numpy as np
import pytest
from scipy.spatial.transform import Rotation

from vitac_hw.errors import UserError
from vitac_hw.pad.design import load_design
from vitac_hw.pad.geometry import pad_geometry
from vitac_hw.points import GripperModel, active_points, tactile_points


def _random_pose(seed: int) -> np.ndarray:
    rng = np.random.default_rng(seed)
    t = np.eye(4)
    t[:3, :3] = Rotation.random(random_state=seed).as_matrix()
    t[:3, 3] = rng.uniform(-300, 300, 3)
    return t


@pytest.mark.parametrize("opening", [0.0, 12.5, 80.0])
def test_fingers_face_each_other_across_the_opening(opening):
    grip = GripperModel()
    ee = _random_pose(3)
    f0, f1 = grip.finger_poses(ee, opening)
    for f in (f0, f1):
        r = f[:3, :3]
        assert np.allclose(r @ r.T, np.eye(3)) and np.isclose(np.linalg.det(r), 1.0)
        assert np.allclose(r[:, 0], ee[:3, 2])          # +x toward fingertip = approach direction
    assert np.allclose(f0[:3, 2], -f1[:3, 2])           # contact normals opposite
    gap = (f1[:3, 3] - f0[:3, 3]) @ f0[:3, 2]           # f1's face seen along f0's normal
    assert np.isclose(gap, opening)
    # Every unit of finger 0 faces its mirror unit on finger 1 at exactly the opening.
    zero = np.zeros((grip.pad.rows, grip.pad.cols))
    p0 = tactile_points(grip.pad, f0, zero)[:, :3]
    p1 = tactile_points(grip.pad, f1, zero)[:, :3]
    d = np.linalg.norm(p0[:, None] - p1[None], axis=2).min(axis=1)
    assert np.allclose(d, opening, atol=1e-9)


def test_tactile_points_keep_unit_spacing_and_values():
    geom = pad_geometry()
    pose = _random_pose(7)
    frame = np.arange(geom.rows * geom.cols, dtype=float).reshape(geom.rows, geom.cols)
    pts = tactile_points(geom, pose, frame)
    assert pts.shape == (geom.rows * geom.cols, 4)
    grid = pts[:, :3].reshape(geom.rows, geom.cols, 3)
    pitch = geom.design.pitch_mm
    assert np.allclose(np.linalg.norm(np.diff(grid, axis=0), axis=2), pitch)
    assert np.allclose(np.linalg.norm(np.diff(grid, axis=1), axis=2), pitch)
    assert np.array_equal(pts[:, 3], frame.ravel())
    # Back in the finger frame, the points lie on the contact face.
    inv = np.linalg.inv(pose)
    local = pts[:, :3] @ inv[:3, :3].T + inv[:3, 3]
    assert np.allclose(local[:, 2], 0.0, atol=1e-9)


def test_active_points_select_pressed_units_with_outward_normals():
    geom = pad_geometry(load_design())
    grip = GripperModel(geom)
    ee = _random_pose(11)
    f0, f1 = grip.finger_poses(ee, 20.0)
    frame = np.zeros((geom.rows, geom.cols))
    frame[3, 4] = 50.0
    frame[10, 12] = 9.0
    pts, normals = active_points(geom, f0, frame, threshold=10.0)
    assert pts.shape == (1, 3) and normals.shape == (1, 3)
    unit = geom.unit_index(3, 4)
    assert np.allclose(pts[0], tactile_points(geom, f0, frame)[unit, :3])
    # The normal points toward the other finger.
    centre1 = tactile_points(geom, f1, frame)[unit, :3]
    assert (centre1 - pts[0]) @ normals[0] > 0
    empty, _ = active_points(geom, f0, frame, threshold=100.0)
    assert empty.shape == (0, 3)


def test_bad_input_is_a_user_error():
    grip = GripperModel()
    with pytest.raises(UserError, match="opening"):
        grip.finger_poses(np.eye(4), -1.0)
    with pytest.raises(UserError, match="4x4"):
        grip.finger_poses(np.eye(3), 10.0)
    with pytest.raises(UserError, match="frame"):
        tactile_points(grip.pad, np.eye(4), np.zeros((8, 8)))
