"""Objects: the hex key measured back from its mesh; bad object input gives clear errors."""

import numpy as np
import pytest
import trimesh

from vitac_hw.errors import UserError
from vitac_hw.pose.objects import BUILTINS, hex_key, load_object


@pytest.mark.parametrize("af, long_arm, short_arm", [(5.0, 90.0, 28.0), (3.0, 60.0, 20.0)])
def test_hex_key_dimensions_measured_from_the_mesh(af, long_arm, short_arm):
    key = hex_key(af, long_arm, short_arm).mesh
    assert key.is_watertight and key.is_volume
    lo, hi = key.bounds
    assert hi[0] - lo[0] == pytest.approx(long_arm)
    assert hi[1] - lo[1] == pytest.approx(short_arm)
    assert hi[2] - lo[2] == pytest.approx(af)                     # two flats face +-z
    # The end face of the long arm is a regular hexagon with circumradius af / sqrt(3) ...
    end = key.vertices[np.isclose(key.vertices[:, 0], hi[0])][:, 1:]
    assert len(end) == 6
    radii = np.linalg.norm(end - end.mean(axis=0), axis=1)
    assert np.allclose(radii, af / np.sqrt(3))
    # ... and a mitred bar's volume is its section area times its centre-line length.
    r = af / np.sqrt(3)
    assert key.volume == pytest.approx(np.sqrt(3) / 2 * af**2 * (long_arm - r + short_arm - r), rel=1e-9)


def test_builtins_are_closed_solids_with_their_grasp():
    for name in BUILTINS:
        obj = load_object(name)
        assert obj.mesh.is_watertight and obj.mesh.volume > 0
        r = obj.grasp[:3, :3]
        assert np.allclose(r @ r.T, np.eye(3)) and np.isclose(np.linalg.det(r), 1.0)


def test_sizes_on_the_command_line():
    key = load_object("hexkey:4,70,20").mesh
    assert np.allclose(key.bounds[1] - key.bounds[0], [70.0, 20.0, 4.0])
    peg = load_object("peg:8").mesh
    assert np.allclose(peg.bounds[1] - peg.bounds[0], [50.0, 8.0, 8.0], atol=1e-6)
    for bad in ("hexkey:x", "hexkey:1,2,3,4", "hexkey:-2", "spatula:3"):
        with pytest.raises(UserError):
            load_object(bad)


def test_unknown_name_and_bad_files(tmp_path):
    with pytest.raises(UserError, match="unknown object"):
        load_object("teapot")
    with pytest.raises(UserError, match="not found"):
        load_object(str(tmp_path / "missing.stl"))
    empty = tmp_path / "empty.stl"
    empty.write_bytes(b"")
    with pytest.raises(UserError):
        load_object(str(empty))
    junk = tmp_path / "junk.stl"
    junk.write_bytes(b"solid junk\nthis is not an stl\n")
    with pytest.raises(UserError):
        load_object(str(junk))


def test_open_mesh_loads_with_a_warning(tmp_path):
    mesh = trimesh.creation.box(extents=[10.0, 20.0, 5.0])
    mesh.update_faces(np.arange(len(mesh.faces)) >= 2)
    path = tmp_path / "open.stl"
    mesh.export(path)
    with pytest.warns(UserWarning, match="not watertight"):
        obj = load_object(str(path))
    assert obj.name == "open"
    assert abs(obj.axis_dir @ [0.0, 1.0, 0.0]) == pytest.approx(1.0, abs=1e-6)   # longest side is y
