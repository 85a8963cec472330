"""The finger STL, loaded back from the file: watertight, and its pad pocket matches the pad outline."""

from __future__ import annotations

import tomllib
from pathlib import Path

import numpy as np
import pytest
import trimesh

from vitac_hw.fab.finger import write_finger
from vitac_hw.pad.design import DESIGN_DIR, DesignError, design_from_dict, load_design

TOL_MM = 0.2
AXIS = {"+x": (0, 1), "-x": (0, -1), "+y": (1, 1), "-y": (1, -1)}


def outline_from_toml(name: str) -> tuple[float, float, float, float]:
    """Pad outline (x0, y0, x1, y1) in the finger frame from the raw TOML numbers."""
    raw = tomllib.loads((DESIGN_DIR / f"{name}.toml").read_text())
    p, m = raw["pitch_mm"], raw["margin_mm"]
    half = {}
    half[AXIS[raw["mounting"]["row_axis"]][0]] = (raw["rows"] * p + 2 * m) / 2
    half[AXIS[raw["mounting"]["col_axis"]][0]] = (raw["cols"] * p + 2 * m) / 2
    cx, cy = raw["mounting"]["center_mm"]
    return cx - half[0], cy - half[1], cx + half[0], cy + half[1]


@pytest.mark.parametrize("name", ["vitac-16x16", "vitac-12x32"])
def test_finger_stl_is_watertight_and_pocket_matches_pad(tmp_path, name):
    _, files = write_finger(load_design(DESIGN_DIR / f"{name}.toml"), tmp_path)
    mesh = trimesh.load(tmp_path / "finger.stl", force="mesh")
    assert mesh.is_watertight and mesh.is_winding_consistent and mesh.volume > 0
    # pocket floor: upward faces at z = 0 (the finger frame's contact plane)
    centers, normals = mesh.triangles_center, mesh.face_normals
    floor = (normals[:, 2] > 0.999) & (np.abs(centers[:, 2]) < 1e-6)
    assert floor.any()
    pts = mesh.triangles[floor].reshape(-1, 3)
    x0, y0, x1, y1 = outline_from_toml(name)
    assert pts[:, 0].min() == pytest.approx(x0, abs=TOL_MM) and pts[:, 0].max() == pytest.approx(x1, abs=TOL_MM)
    assert pts[:, 1].min() == pytest.approx(y0, abs=TOL_MM) and pts[:, 1].max() == pytest.approx(y1, abs=TOL_MM)
    # the pocket is walled in: the contact face rises above the floor on every side of the pad
    rim = (normals[:, 2] > 0.999) & (centers[:, 2] > 0.1)
    rim_pts = mesh.triangles[rim].reshape(-1, 3)
    assert rim_pts[:, 0].min() < x0 and rim_pts[:, 0].max() > x1
    assert rim_pts[:, 1].min() < y0 and rim_pts[:, 1].max() > y1


def test_pad_behind_the_finger_base_is_refused():
    d = design_from_dict({"mounting": {"center_mm": [5.0, 0.0]}})
    with pytest.raises(DesignError, match="mounting.center_mm"):
        write_finger(d, Path("unused"))
