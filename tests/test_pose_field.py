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
