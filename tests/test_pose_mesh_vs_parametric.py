"""A mesh file tracks as well as the same shape built in: the issue's side-by-side check.

Each built-in shape is written as an STL in an arbitrary (seeded) file frame, the way a lab's
CAD export arrives, with a grasp file beside it that holds the same physical grasp. The mesh
path must find its frame, its grid, its symmetry and its metrics' axis by itself; both are
then tracked on the same seeded grasps. Fewer, shorter grasps and fewer particles than the
documented sweep (docs/pose.md: 40 grasps, 2,000 particles, all phases), so the ratio gets a
small absolute slack here on top of the 1.25x.
"""

import numpy as np
import pytest
from scipy.spatial.transform import Rotation

from vitac_hw.pose.evaluate import benchmark
from vitac_hw.pose.field import distance_field
from vitac_hw.pose.filter import FilterConfig
from vitac_hw.pose.grasp import Grasp, grasp_toml
from vitac_hw.pose.objects import load_object
from vitac_hw.pose.sequences import SequenceSpec

SHAPES = ["hexkey", "hexkey:3,60,20", "spatula", "peg", "bracket"]
SPEC = SequenceSpec(steps=(5, 10, 0, 0))
CONFIG = FilterConfig(particles=800)
SEQUENCES = 4
SLACK = {"add_s_mm_median": 0.25, "rot_sym_deg_median": 0.75, "along_axis_mm_median": 0.5}
# The spatula's handle and the peg run past both ends of the pads: the slide along them is set by the
# prior (3 mm), not by the touch, so four grasps' medians of it scatter by about a millimetre either way.
UNOBSERVED_ALONG_SLACK_MM = 1.5
EXPECTED_SYMMETRY = {"hexkey": 1, "hexkey:3,60,20": 1, "spatula": 2, "peg": "continuous", "bracket": 1}


def _as_user_mesh(obj, folder, seed):
    """Write ``obj`` as an STL in a tilted, shifted frame, with the same grasp in a TOML beside it."""
    tf = np.eye(4)
    tf[:3, :3] = Rotation.random(random_state=seed).as_matrix()
    tf[:3, 3] = np.random.default_rng(seed).uniform(-40.0, 40.0, 3)
    mesh = obj.mesh.copy()
    mesh.apply_transform(tf)
    path = folder / f"part{seed}.stl"
    mesh.export(path)
    path.with_name(f"part{seed}.grasp.toml").write_text(grasp_toml(Grasp(obj.grasp @ np.linalg.inv(tf)), 3.0, 6.0))
    return path, tf


@pytest.fixture(scope="module")
def side_by_side(tmp_path_factory):
    folder = tmp_path_factory.mktemp("meshes")
    out = {}
    with pytest.MonkeyPatch.context() as mp:
        mp.setenv("VITAC_HW_CACHE", str(folder / "cache"))
        for k, name in enumerate(SHAPES):
            built_in = load_object(name)
            path, tf = _as_user_mesh(built_in, folder, k)
            mesh = load_object(str(path))
            runs = [benchmark(o, distance_field(o.mesh), SEQUENCES, 40, CONFIG, SPEC)[0] for o in (built_in, mesh)]
            out[name] = (built_in, mesh, tf, *runs)
    return out


@pytest.mark.parametrize("name", SHAPES)
def test_mesh_tracks_like_the_built_in(side_by_side, name):
    built_in, mesh, tf, par, got = side_by_side[name]
    assert mesh.grasp_source.startswith("file")
    assert mesh.symmetry.order == EXPECTED_SYMMETRY[name]
    if not mesh.symmetry.trivial:                       # found about the built-in's own axis, in the file frame
        assert abs(tf[:3, :3].T @ mesh.symmetry.axis @ built_in.symmetry.axis) == pytest.approx(1.0, abs=1e-3)
    for key, slack in SLACK.items():
        if key == "along_axis_mm_median" and name in ("spatula", "peg"):
            slack = UNOBSERVED_ALONG_SLACK_MM
        assert got["two_fingers"][key] <= 1.25 * par["two_fingers"][key] + slack, (key, got, par)
    assert got["two_fingers"]["add_s_mm_median"] <= 3.0
    assert got["two_fingers"]["rot_sym_deg_median"] <= 5.0
    assert got["one_finger"]["truth_covered_fraction"] >= 0.75


def test_principal_axes_guess_tracks_the_issues_key(tmp_path, monkeypatch):
    """The issue's 4 x 70 x 20 mm key as an STL with no grasp file: the guess alone meets the targets."""
    monkeypatch.setenv("VITAC_HW_CACHE", str(tmp_path / "cache"))
    key = load_object("hexkey:4,70,20")
    path = tmp_path / "key.stl"
    mesh = key.mesh.copy()
    tf = np.eye(4)
    tf[:3, :3] = Rotation.random(random_state=9).as_matrix()
    mesh.apply_transform(tf)
    mesh.export(path)
    obj = load_object(str(path))
    assert obj.grasp_source == "principal-axes guess"
    s, _ = benchmark(obj, distance_field(obj.mesh), SEQUENCES, 60, CONFIG, SPEC)
    assert s["two_fingers"]["add_s_mm_median"] <= 3.0
    assert s["two_fingers"]["rot_sym_deg_median"] <= 5.0
    assert s["two_fingers"]["along_axis_mm_median"] <= 1.0       # the bend is on the pads: no slide along the arm
    assert s["one_finger"]["truth_covered_fraction"] >= 0.75
