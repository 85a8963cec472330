"""The fused visuo-tactile observation: geometry of tactile points, flags, crop, FPS coverage, bad input."""

from __future__ import annotations

import numpy as np
import pytest
from scipy.spatial import cKDTree
from scipy.spatial.distance import pdist

from vitac_hw.errors import UserError
from vitac_hw.pad.design import load_design
from vitac_hw.pad.geometry import pad_geometry
from vitac_hw.points import GripperModel
from vitac_hw.policy.observation import ObservationBuilder, fuse, tactile_rows, visual_points
from vitac_hw.policy.sampling import Box, farthest_point_sampling, merge_and_crop
from vitac_hw.policy.scene import WORKSPACE, make_scene
from vitac_hw.policy.transforms import Binarize, Pool

OPENING = 42.0


@pytest.fixture(scope="module")
def scene():
    return make_scene(n_views=3, points_per_view=20_000, seed=3)


def _ee_pose(angle: float = 0.7) -> np.ndarray:
    c, s = np.cos(angle), np.sin(angle)
    t = np.eye(4)
    t[:3, :3] = [[c, -s, 0], [s, c, 0], [0, 0, 1]] @ np.diag([1.0, -1.0, -1.0])  # approach pointing down
    t[:3, 3] = (40.0, -25.0, 260.0)
    return t


def _frames(n: int, seed: int = 0) -> list[np.ndarray]:
    rng = np.random.default_rng(seed)
    return [rng.random((16, 16)) for _ in range(n)]


def test_tactile_points_lie_on_the_two_facing_pads():
    geometry = pad_geometry()
    poses = GripperModel(geometry).finger_poses(_ee_pose(), OPENING)
    rows = tactile_rows(_frames(2), poses, geometry)
    assert rows.shape == (512, 4)
    pads = rows[:256, :3], rows[256:, :3]
    approach = _ee_pose()[:3, 2]
    normals = []
    for pts in pads:
        centred = pts - pts.mean(axis=0)
        _, sv, vt = np.linalg.svd(centred)
        assert sv[2] < 1e-9 * sv[0]                       # flat: one plane per finger
        normals.append(vt[2])
        nearest = cKDTree(pts).query(pts, k=2)[0][:, 1]
        assert np.allclose(nearest, load_design().pitch_mm)  # the design's pitch between neighbours
        extent = np.ptp(centred @ vt[:2].T, axis=0)
        assert np.allclose(sorted(extent), [15 * 1.75, 15 * 1.75])
        # units run along the approach axis from the finger base: row axis is the fingertip direction
        along = pts @ approach - _ee_pose()[:3, 3] @ approach
        assert along.min() == pytest.approx(45.0 - 7.5 * 1.75)
    assert abs(normals[0] @ normals[1]) == pytest.approx(1.0)
    gap = abs((pads[0].mean(axis=0) - pads[1].mean(axis=0)) @ normals[0])
    assert gap == pytest.approx(OPENING)


def test_pooled_points_sit_at_block_centres_of_the_full_pad():
    geometry = pad_geometry()
    pose = GripperModel(geometry).finger_poses(_ee_pose(), OPENING)[0]
    frame = _frames(1, seed=5)[0]
    full = tactile_rows([frame], [pose], geometry)
    for k in (2, 4):
        pooled = tactile_rows([frame], [pose], geometry, transforms=[Pool(k)])
        n = 16 // k
        assert pooled.shape == (n * n, 4)
        blocks = full.reshape(n, k, n, k, 4)
        assert np.allclose(pooled.reshape(n, n, 4), blocks.mean(axis=(1, 3)))
        assert pooled[:, 3].sum() * k * k == pytest.approx(frame.sum())
        spacing = cKDTree(pooled[:, :3]).query(pooled[:, :3], k=2)[0][:, 1]
        assert np.allclose(spacing, 1.75 * k)


def test_binarize_after_pooling_flags_pressed_blocks():
    frame = np.zeros((16, 16))
    frame[4:8, 8:12] = 0.9
    pose = np.eye(4)
    rows = tactile_rows([frame], [pose], transforms=[Pool(4), Binarize(0.5)])
    assert set(np.unique(rows[:, 3])) == {0.0, 1.0}
    pressed = rows[rows[:, 3] == 1, :3]
    assert len(pressed) == 1
    unit = pad_geometry().unit_at(tuple(pressed[0, :2]))
    assert unit is not None and 4 <= unit[0] < 8 and 8 <= unit[1] < 12


def test_observation_flags_features_and_shape(scene):
    poses = GripperModel().finger_poses(_ee_pose(), OPENING) + GripperModel().finger_poses(_ee_pose(2.0), 20.0)
    frames = _frames(4, seed=1)
    obs = ObservationBuilder(WORKSPACE)(scene.clouds, scene.extrinsics, frames, poses)
    assert obs.shape == (512 + 4 * 256, 6)
    vis, tac = obs[:512], obs[512:]
    assert (vis[:, 3] == 0).all() and (vis[:, 4] == 1).all() and (vis[:, 5] == 0).all()
    assert (tac[:, 4] == 0).all() and (tac[:, 5] == 1).all()
    assert np.array_equal(tac[:, 3], np.concatenate([f.ravel() for f in frames]))
    assert len(np.unique(vis[:, :3], axis=0)) == 512


def test_crop_keeps_exactly_the_base_frame_points_inside_the_box(scene):
    box = Box((-200.0, -150.0, 10.0), (150.0, 200.0, 120.0))
    kept = merge_and_crop(scene.clouds, scene.extrinsics, box).T
    truth = np.concatenate(scene.base_points)
    inside = np.all((truth >= box.lo) & (truth <= box.hi), axis=1)
    assert 0 < len(kept) == inside.sum() < len(truth)
    d, _ = cKDTree(truth[inside]).query(kept)
    assert d.max() < 1e-2
    obs_xyz = visual_points(scene.clouds, scene.extrinsics, box, n_points=256)
    assert np.all((obs_xyz >= np.array(box.lo) - 1e-3) & (obs_xyz <= np.array(box.hi) + 1e-3))


def test_fps_spreads_points_better_than_uniform_sampling(scene):
    cloud = merge_and_crop(scene.clouds, scene.extrinsics, WORKSPACE).T
    fps = cloud[farthest_point_sampling(cloud, 512, seed=0)]
    uniform = cloud[np.random.default_rng(0).choice(len(cloud), 512, replace=False)]
    assert pdist(fps).min() > 3 * pdist(uniform).min()
    tree_gap = cKDTree(fps).query(cloud)[0].max(), cKDTree(uniform).query(cloud)[0].max()
    assert tree_gap[0] < 0.7 * tree_gap[1]


def test_voxel_thinning_keeps_fps_coverage_close_to_exact_fps(scene):
    cloud = merge_and_crop(scene.clouds, scene.extrinsics, WORKSPACE).T
    exact = cloud[farthest_point_sampling(cloud, 512, seed=0)]
    fast = visual_points(scene.clouds, scene.extrinsics, WORKSPACE, n_points=512, seed=0)
    cover = [cKDTree(p).query(cloud)[0].max() for p in (exact, fast)]
    assert cover[1] < 1.3 * cover[0]


def test_fps_is_deterministic_under_a_seed(scene):
    cloud = merge_and_crop(scene.clouds, scene.extrinsics, WORKSPACE).T
    a, b = farthest_point_sampling(cloud, 64, seed=7), farthest_point_sampling(cloud, 64, seed=7)
    assert np.array_equal(a, b)
    assert not np.array_equal(a, farthest_point_sampling(cloud, 64, seed=8))


def test_small_crop_repeats_points_to_keep_the_shape():
    cloud = np.random.default_rng(0).uniform(-1, 1, (40, 3))
    pts = visual_points([cloud], [np.eye(4)], Box((-2, -2, -2), (2, 2, 2)), n_points=100)
    assert pts.shape == (100, 3)
    assert len(np.unique(pts, axis=0)) == 40


def test_bad_input_gets_clear_errors(scene):
    far = Box((5000.0, 5000.0, 5000.0), (5100.0, 5100.0, 5100.0))
    with pytest.raises(UserError, match="crop is empty"):
        visual_points(scene.clouds, scene.extrinsics, far)
    with pytest.raises(UserError, match="view 1: missing camera extrinsics"):
        visual_points(scene.clouds, [scene.extrinsics[0], None, scene.extrinsics[2]], WORKSPACE)
    with pytest.raises(UserError, match="3 camera views but 2 extrinsics"):
        visual_points(scene.clouds, scene.extrinsics[:2], WORKSPACE)
    with pytest.raises(UserError, match="not a rigid transform"):
        visual_points(scene.clouds[:1], [np.diag([2.0, 1, 1, 1])], WORKSPACE)
    with pytest.raises(UserError, match=r"shape \(8, 8\).*16x16"):
        tactile_rows([np.zeros((8, 8))], [np.eye(4)])
    with pytest.raises(UserError, match="one pose per pad"):
        tactile_rows(_frames(2), [np.eye(4)])
    with pytest.raises(UserError, match="cannot be pooled"):
        tactile_rows(_frames(1), [np.eye(4)], transforms=[Pool(3)])
    with pytest.raises(UserError, match="box is empty"):
        Box((0, 0, 0), (1, -1, 1))
    with pytest.raises(UserError, match=r"\(n, 3\) and tactile points \(k, 4\)"):
        fuse(np.zeros((4, 2)), np.zeros((1, 4)))


def test_thinning_adapts_to_a_small_object_next_to_a_far_outlier():
    rng = np.random.default_rng(4)
    ball = rng.normal(size=(30_000, 3))
    ball = 25.0 * ball / np.linalg.norm(ball, axis=1, keepdims=True)
    cloud = np.vstack([ball, [[900.0, 900.0, 900.0]]])
    pts = visual_points([cloud], [np.eye(4)], Box((-1000, -1000, -1000), (1000, 1000, 1000)), n_points=512)
    assert len(np.unique(pts, axis=0)) == 512
    on_ball = np.linalg.norm(pts, axis=1) < 26
    spacing = cKDTree(pts[on_ball]).query(pts[on_ball], k=2)[0][:, 1]
    assert spacing.min() > 0.3 * np.sqrt(4 * np.pi * 25.0**2 / 512)  # evenly spread over the sphere
