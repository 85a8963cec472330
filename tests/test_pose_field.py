"""Distance grid: measured against analytic signed distances, and its disk cache."""

import numpy as np
import pytest
import trimesh

from vitac_hw.pose.field import build_field, distance_field, mesh_key


def _box_sdf(p: np.ndarray, half: np.ndarray) -> np.ndarray:
    q = np.abs(p) - half
    return np.linalg.norm(np.maximum(q, 0.0), axis=1) + np.minimum(q.max(axis=1), 0.0)


@pytest.fixture(scope="module")
def box_field():
    return build_field(trimesh.creation.box(extents=[20.0, 10.0, 6.0]), spacing=0.5, margin=4.0)


def test_box_field_matches_analytic_signed_distance(box_field):
    rng = np.random.default_rng(0)
    p = rng.uniform([-13, -8, -6], [13, 8, 6], (20000, 3))      # inside the grid
    true = _box_sdf(p, np.array([10.0, 5.0, 3.0]))
    err = np.abs(box_field.distance(p) - true)
    assert box_field.signed
    near = np.abs(true) < 2.0
    assert np.median(err[near]) < 0.03
    assert np.percentile(err[near], 99) < 0.15
    assert np.median(err) < 0.06
    # Signs: inside negative, outside positive (away from the surface, where interpolation is exact).
    assert (box_field.distance(p[true < -0.5]) < 0).all() and (box_field.distance(p[true > 0.5]) > 0).all()


def test_sphere_field_and_far_points_read_the_border():
    field = build_field(trimesh.creation.icosphere(subdivisions=4, radius=8.0), spacing=0.5, margin=3.0)
    rng = np.random.default_rng(1)
    p = rng.normal(size=(5000, 3))
    p = p / np.linalg.norm(p, axis=1, keepdims=True) * rng.uniform(0, 10.5, (5000, 1))
    err = np.abs(field.distance(p) - (np.linalg.norm(p, axis=1) - 8.0))
    assert np.median(err) < 0.05                                   # icosphere facets sit ~0.02 mm inside
    far = field.distance(np.array([[500.0, 0.0, 0.0]]))
    assert 2.5 < far[0] < 4.0                                        # the border value: the margin, no crash


def test_open_mesh_gets_an_unsigned_field():
    mesh = trimesh.creation.box(extents=[10.0, 10.0, 10.0])
    mesh.update_faces(np.arange(len(mesh.faces)) >= 2)                # drop one side: no longer watertight
    assert not mesh.is_watertight
    field = build_field(mesh, spacing=0.5, margin=3.0)
    assert not field.signed
    assert field.distance(np.zeros((1, 3)))[0] == pytest.approx(5.0, abs=0.05)   # centre: 5 mm from the walls


def test_cache_roundtrip_and_key(tmp_path, monkeypatch):
    monkeypatch.setenv("VITAC_HW_CACHE", str(tmp_path))
    mesh = trimesh.creation.box(extents=[8.0, 6.0, 4.0])
    first = distance_field(mesh, spacing=0.5, margin=2.0)
    files = list(tmp_path.glob("field-*.npz"))
    assert len(files) == 1
    with np.load(files[0], allow_pickle=False) as z:                 # a plain npz, no pickled objects
        assert z["values"].dtype == np.float32
    again = distance_field(mesh, spacing=0.5, margin=2.0)
    assert np.array_equal(first.values, again.values)
    assert mesh_key(mesh, 0.5, 2.0) != mesh_key(mesh, 0.25, 2.0)
    moved = mesh.copy()
    moved.apply_translation([1.0, 0.0, 0.0])
    assert mesh_key(moved, 0.5, 2.0) != mesh_key(mesh, 0.5, 2.0)
    files[0].write_bytes(b"not a zip")                               # a damaged cache entry is rebuilt
    rebuilt = distance_field(mesh, spacing=0.5, margin=2.0)
    assert np.allclose(rebuilt.values, first.values)


def test_grid_distances_agree_with_the_literal_and_kdtree_likelihoods():
    """Near the surface (where the likelihood lives) all three give the same squared distance."""
    from scipy.spatial import cKDTree
    from scipy.spatial.transform import Rotation

    from vitac_hw.pose.baselines import kdtree_sq_distances, literal_sq_distances
    from vitac_hw.pose.objects import hex_key

    key = hex_key()
    field = build_field(key.mesh)
    rng = np.random.default_rng(2)
    model = key.surface_points(40_000, seed=1)                     # dense: sampling error ~0.05 mm
    R = Rotation.random(6, random_state=3).as_matrix()
    t = rng.uniform(-50, 50, (6, 3))
    # contacts: surface points of particle 0's pose, pushed off the surface by up to 1.5 mm
    surf, face = trimesh.sample.sample_surface(key.mesh, 40, seed=4)
    local = surf + key.mesh.face_normals[face] * rng.uniform(-0.5, 1.5, (40, 1))
    contacts = local @ R[0].T + t[0]
    lit = literal_sq_distances(R[:2], t[:2], model, contacts)
    kd = kdtree_sq_distances(cKDTree(model), R, t, contacts)
    assert np.allclose(lit, kd[:2])                                 # same quantity, two algorithms
    obj_frame = np.einsum("ji,mj->mi", R[0], contacts - t[0])
    grid = field.distance(obj_frame) ** 2
    assert np.median(np.abs(np.sqrt(grid) - np.sqrt(kd[0]))) < 0.1


def test_compiled_kernels_read_the_grid_like_numpy():
    """The numba likelihood, the probes' nearest-node lookup and the particle turn agree with plain numpy."""
    from scipy.spatial.transform import Rotation

    from vitac_hw.pose.baselines import grid_sq_distances_numpy
    from vitac_hw.pose.kernels import as_points, capped_sq_mean, grid_maps, sink_sq_sum, turn_about

    field = build_field(trimesh.creation.box(extents=[20.0, 10.0, 6.0]), spacing=0.5, margin=3.0)
    rng = np.random.default_rng(5)
    R = Rotation.random(50, random_state=6).as_matrix()
    t = rng.normal(0.0, 2.0, (50, 3))
    pts = rng.uniform(-15, 15, (30, 3))                              # some beyond the grid: border values
    a, b = grid_maps(R, t, field.origin, field.spacing)
    ref = grid_sq_distances_numpy(field, R, t, pts)
    assert np.allclose(capped_sq_mean(a, b, as_points(pts), field.values, 9.0), np.minimum(ref, 9.0).mean(axis=1),
                       atol=1e-4)
    # nearest node, written independently: round the object-frame grid coordinates
    local = np.einsum("nji,nmj->nmi", R, pts[None] - t[:, None, :])
    g = np.clip(np.rint((local - field.origin) / field.spacing), 0, np.array(field.values.shape) - 1).astype(int)
    d = field.values[g[..., 0], g[..., 1], g[..., 2]]
    margins, weights = rng.uniform(0, 1, 30), rng.uniform(0, 1, 30)
    expect = (weights * np.maximum(-d - margins, 0.0) ** 2).sum(axis=1)
    assert np.allclose(sink_sq_sum(a, b, as_points(pts), margins, weights, field.values), expect, atol=1e-5)
    # Rodrigues turn about a pivot == scipy's rotation vectors
    rotvec, shift, pivot = rng.normal(0, 0.3, (50, 3)), rng.normal(size=(50, 3)), np.array([1.0, -2.0, 3.0])
    rotvec[0] = 1e-9                                                  # the small-angle branch
    R2, t2 = R.copy(), t.copy()
    turn_about(R2, t2, rotvec, pivot, shift)
    dr = Rotation.from_rotvec(rotvec).as_matrix()
    assert np.allclose(R2, dr @ R, atol=1e-12)
    assert np.allclose(t2, np.einsum("nij,nj->ni", dr, t - pivot) + pivot + shift, atol=1e-9)


def test_tilted_mesh_gets_a_grid_along_its_own_edges(box_field):
    """A box drawn tilted in its file: the grid follows the box (as many nodes as the untilted one) and
    still reads the analytic signed distance, in the file's frame."""
    from scipy.spatial.transform import Rotation

    rot = Rotation.from_euler("xyz", [25.0, -40.0, 70.0], degrees=True).as_matrix()
    tf = np.eye(4)
    tf[:3, :3], tf[:3, 3] = rot, [3.0, -2.0, 5.0]
    tilted = trimesh.creation.box(extents=[20.0, 10.0, 6.0], transform=tf)
    field = build_field(tilted, spacing=0.5, margin=4.0)
    assert field.values.size <= 1.1 * box_field.values.size                     # +- one node per axis
    rng = np.random.default_rng(7)
    local = rng.uniform([-13, -8, -6], [13, 8, 6], (5000, 3))
    true = _box_sdf(local, np.array([10.0, 5.0, 3.0]))
    err = np.abs(field.distance(local @ rot.T + tf[:3, 3]) - true)
    near = np.abs(true) < 2.0
    assert np.median(err[near]) < 0.03 and np.percentile(err[near], 99) < 0.15


def test_a_tilted_peg_reads_the_distances_of_the_upright_one():
    """The 48-sided peg drawn tilted and shifted in its file gets a grid whose nodes fall elsewhere
    on its curved faces: near the surface, where the likelihood lives, it must still read what the
    built-in's grid reads (measured: median 0.002 mm, 99th percentile 0.014 mm; sigma is 0.7 mm), or
    a mesh would track worse than the same built-in shape."""
    from scipy.spatial.transform import Rotation

    from vitac_hw.pose.objects import peg

    upright = peg().mesh
    tf = np.eye(4)
    tf[:3, :3], tf[:3, 3] = Rotation.random(random_state=3).as_matrix(), [12.0, -30.0, 7.0]
    tilted = upright.copy()
    tilted.apply_transform(tf)
    a, b = build_field(upright, margin=3.0), build_field(tilted, margin=3.0)
    assert not np.allclose(b.rotation, np.eye(3))                                # a grid of its own
    pts, face = trimesh.sample.sample_surface(upright, 20000, seed=4)
    pts = pts + upright.face_normals[face] * np.random.default_rng(0).uniform(-1.0, 2.0, (20000, 1))
    diff = np.abs(a.distance(pts) - b.distance(pts @ tf[:3, :3].T + tf[:3, 3]))
    assert np.median(diff) < 0.005 and np.percentile(diff, 99) < 0.05
