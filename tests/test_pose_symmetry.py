"""Symmetry: found in meshes whose symmetry is known by construction, declared by the user, used by
the metrics and the filter's clustering."""

import numpy as np
import pytest
import trimesh
from scipy.spatial.transform import Rotation

from vitac_hw.errors import UserError
from vitac_hw.pose.field import build_field
from vitac_hw.pose.filter import FilterConfig, ParticleFilter
from vitac_hw.pose.metrics import symmetric_rotation_error_deg
from vitac_hw.pose.objects import bracket, hex_key, peg, spatula, with_symmetry
from vitac_hw.pose.symmetry import detect_symmetry, parse_symmetry


def _tilted(mesh: trimesh.Trimesh, seed: int) -> tuple[trimesh.Trimesh, np.ndarray]:
    """The mesh in a user's arbitrary file frame, and the rotation of that frame."""
    rot = Rotation.random(random_state=seed).as_matrix()
    m = mesh.copy()
    tf = np.eye(4)
    tf[:3, :3], tf[:3, 3] = rot, [7.0, -3.0, 11.0]
    m.apply_transform(tf)
    return m, rot


@pytest.mark.parametrize("make, order, axis", [
    (lambda: trimesh.creation.cylinder(2.3, 40, sections=6), 6, [0, 0, 1]),          # hexagonal bar
    (lambda: trimesh.creation.box([30.0, 10.0, 10.0]), 4, [1, 0, 0]),                # square bar
    (lambda: spatula().mesh, 2, [1, 0, 0]),                                          # turned over about the handle
    (lambda: peg().mesh, "continuous", [1, 0, 0]),                                   # 48-sided round peg
    (lambda: bracket().mesh, 1, None),                                               # nothing
    (lambda: hex_key().mesh, 1, None),                                               # the L has none as a whole
])
def test_detected_symmetry_matches_the_construction(make, order, axis):
    mesh, rot = _tilted(make(), seed=5)
    sym = detect_symmetry(mesh, build_field(mesh, margin=3.0))
    assert sym.order == order
    if axis is None:
        assert sym.source == "none"
        return
    assert sym.source == "detected"
    # within 0.01 deg: a detected axis a little off the true one would turn a peg's unobservable spin
    # into a tilt the metrics count and the clustering splits
    assert np.degrees(np.arccos(min(1.0, abs((rot.T @ sym.axis) @ axis)))) < 0.01
    assert np.allclose(sym.point, mesh.center_mass, atol=1e-6)


def test_declared_symmetry_parsing():
    mesh = trimesh.creation.box([30.0, 10.0, 10.0])
    s = parse_symmetry("x:4", mesh)
    assert s.order == 4 and s.source == "declared" and np.allclose(s.axis, [1, 0, 0])
    s = parse_symmetry("0,0,2:continuous", mesh)
    assert s.continuous and np.allclose(s.axis, [0, 0, 1])
    assert np.allclose(parse_symmetry("-y:2", mesh).axis, [0, -1, 0])
    assert parse_symmetry("none", mesh).trivial
    rod = trimesh.creation.cylinder(3.0, 50.0, sections=32)                          # its axis is z
    assert abs(parse_symmetry("continuous", rod).axis @ [0, 0, 1]) == pytest.approx(1.0, abs=1e-6)
    for bad in ("x", "q:3", "x:0", "x:2.5", "1,2:3", "0,0,0:2", ":4", "x:many"):
        with pytest.raises(UserError):
            parse_symmetry(bad, mesh)


def _turn(axis, deg) -> np.ndarray:
    m = np.eye(4)
    m[:3, :3] = Rotation.from_rotvec(np.radians(deg) * np.asarray(axis, float)).as_matrix()
    return m


def test_continuous_symmetry_error_is_the_tilt_of_the_axis():
    p = peg()
    truth = _turn([0.2, 0.9, 0.1] / np.linalg.norm([0.2, 0.9, 0.1]), 70.0)
    for spin, tilt in ((77.0, 4.0), (-150.0, 0.0), (12.0, 9.0)):
        est = truth @ _turn([1, 0, 0], spin) @ _turn([0, 0, 1], tilt)             # spin about the axis, then tilt it
        assert symmetric_rotation_error_deg(est, truth, p) == pytest.approx(tilt, abs=1e-4)
    # the same peg declared without symmetry: every spin counts
    plain = with_symmetry(p, parse_symmetry("none", p.mesh))
    assert symmetric_rotation_error_deg(truth @ _turn([1, 0, 0], 77.0), truth, plain) == pytest.approx(77.0)


@pytest.mark.parametrize("spec, turn_deg", [("x:6", 60.0), ("x:continuous", 133.0)])
def test_symmetric_particles_are_one_mode(spec, turn_deg):
    """Two particle clouds a symmetry turn apart: two modes without the symmetry, one with it."""
    bar = trimesh.creation.cylinder(2.3, 40, sections=6)
    bar.apply_transform(_turn([0, 1, 0], 90.0))                                    # axis along x
    field = build_field(bar, margin=2.0)
    sym = parse_symmetry(spec, bar)
    base = _turn([0.3, 0.4, 0.5] / np.linalg.norm([0.3, 0.4, 0.5]), 40.0)
    poses = [base, base @ _turn([1, 0, 0], turn_deg)]
    rng = np.random.default_rng(0)
    clusters = []
    for symmetry in (None, sym):
        pf = ParticleFilter(field, sym.point, FilterConfig(particles=400), seed=0, symmetry=symmetry)
        R = np.concatenate([np.repeat(p[None, :3, :3], 200, axis=0) for p in poses])
        pf.R = Rotation.from_rotvec(rng.normal(0, np.radians(1.0), (400, 3))).as_matrix() @ R
        pf.t = rng.normal(0.0, 0.3, (400, 3))
        clusters.append(pf.modes())
    assert len(clusters[0]) == 2 and min(m.weight for m in clusters[0]) > 0.4
    assert len(clusters[1]) == 1 and clusters[1][0].weight == pytest.approx(1.0)
    assert clusters[1][0].spread_deg < 3.0                                          # aligned before averaging
