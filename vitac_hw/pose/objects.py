"""Objects the tracker knows: a parametric hex key, a spatula, a peg, or any mesh file trimesh reads.

Each object carries what the metrics need besides the mesh: the axis of its rotational
symmetry (for the hex key, the long arm that the fingers hold) and the order of that
symmetry, so errors can be reported modulo the symmetry the touch cannot see.
"""

from __future__ import annotations

import warnings
from dataclasses import dataclass, field
from pathlib import Path

import numpy as np
import trimesh
from shapely.geometry import Polygon, box

from vitac_hw.errors import UserError


@dataclass(frozen=True)
class ObjectModel:
    """A rigid object in its own frame (mm).

    ``symmetry_order`` turns about ``axis_dir`` through ``axis_point`` map the grasped part onto
    itself (1 = none). ``grasp`` is the nominal in-hand pose: object-to-grasp-frame, where the
    grasp frame has the end-effector's axes (y the closing axis, z toward the fingertips) and its
    origin midway between the pad centres. The simulated grasps start from it.
    """

    name: str
    mesh: trimesh.Trimesh
    axis_point: np.ndarray
    axis_dir: np.ndarray
    symmetry_order: int = 1
    grasp: np.ndarray = field(default_factory=lambda: np.eye(4))

    def surface_points(self, count: int = 2000, seed: int = 0) -> np.ndarray:
        """Evenly spread surface samples for ADD / ADD-S (seeded, so metrics are reproducible)."""
        pts, _ = trimesh.sample.sample_surface(self.mesh, count, seed=seed)
        return np.asarray(pts, float)


def hex_key(across_flats_mm: float = 5.0, long_arm_mm: float = 90.0, short_arm_mm: float = 28.0) -> ObjectModel:
    """An L-shaped hexagonal bar with a mitred bend, watertight by construction.

    Object frame: the two arm axes meet at the origin, the long arm runs along +x, the short arm
    along +y, and the L lies in the xy plane with two flats facing +-z. Arm lengths are overall
    lengths measured to the outside of the bend.
    """
    if min(across_flats_mm, long_arm_mm, short_arm_mm) <= 0 or min(long_arm_mm, short_arm_mm) <= across_flats_mm:
        raise UserError("hex key needs positive sizes with both arms longer than the size across flats")
    r = across_flats_mm / np.sqrt(3.0)             # circumradius of the hexagon
    ang = np.arange(6) * np.pi / 3.0
    a, z = r * np.cos(ang), r * np.sin(ang)       # in-plane offset from the axis, height above the L plane
    x_end = long_arm_mm - r                        # outside of the bend sits at -r on each axis
    y_end = short_arm_mm - r
    ring_long = np.column_stack([np.full(6, x_end), a, z])
    ring_mitre = np.column_stack([a, a, z])
    ring_short = np.column_stack([a, np.full(6, y_end), z])
    vertices = np.vstack([ring_long, ring_mitre, ring_short])
    faces = []
    for k in range(6):
        n = (k + 1) % 6
        for lo, hi in ((0, 6), (6, 12)):
            faces += [[lo + k, lo + n, hi + n], [lo + k, hi + n, hi + k]]
    faces += [[0, k + 1, k] for k in range(1, 5)]            # caps wound opposite to each other
    faces += [[12, 12 + k, 12 + k + 1] for k in range(1, 5)]
    mesh = trimesh.Trimesh(vertices, np.array(faces), process=True)
    if mesh.volume < 0:
        mesh.invert()
    # Held flat between the pads (flats on the pads), long arm across the fingers, the bend on the
    # pad so both arms show: the pad centre sits 8 mm along the long arm and 6 mm along the short one.
    return ObjectModel("hexkey", mesh, np.zeros(3), np.array([1.0, 0.0, 0.0]), 6, _flat_grasp((8.0, 6.0, 0.0)))


def spatula(blade_mm: tuple[float, float] = (40.0, 28.0), handle_mm: tuple[float, float] = (90.0, 10.0),
            thickness_mm: float = 3.0) -> ObjectModel:
    """A flat spatula: a rectangular blade on a narrow handle, as one extruded outline (handle along +x)."""
    outline = box(0.0, -handle_mm[1] / 2, handle_mm[0], handle_mm[1] / 2).union(
        box(handle_mm[0], -blade_mm[1] / 2, handle_mm[0] + blade_mm[0], blade_mm[1] / 2))
    mesh = trimesh.creation.extrude_polygon(Polygon(outline.exterior), thickness_mm)
    mesh.apply_translation([0.0, 0.0, -thickness_mm / 2])
    return ObjectModel("spatula", mesh, np.zeros(3), np.array([1.0, 0.0, 0.0]), 2,
                       _flat_grasp((handle_mm[0] - 5.0, 0.0, 0.0)))


def peg(diameter_mm: float = 10.0, length_mm: float = 50.0) -> ObjectModel:
    """A round peg along +x; symmetric about its axis, so only the axis direction is observable."""
    mesh = trimesh.creation.cylinder(radius=diameter_mm / 2, height=length_mm, sections=48)
    mesh.apply_transform(trimesh.transformations.rotation_matrix(np.pi / 2, [0, 1, 0]))
    return ObjectModel("peg", mesh, np.zeros(3), np.array([1.0, 0.0, 0.0]), 48, _flat_grasp((0.0, 0.0, 0.0)))


BUILTINS = {"hexkey": hex_key, "spatula": spatula, "peg": peg}


# Built-ins whose sizes can be given on the command line, ``name:a,b,...`` in mm, in this order.
SIZED = {"hexkey": ("across_flats", "long_arm", "short_arm"), "peg": ("diameter", "length")}


def load_object(name_or_path: str) -> ObjectModel:
    """A built-in by name (``hexkey:4,80,25`` sets sizes), or a mesh file; bad input raises
    :class:`UserError` with one clear line."""
    name, _, sizes = name_or_path.partition(":")
    if name in BUILTINS and (not sizes or name in SIZED):
        values = _sizes(name, sizes) if sizes else []
        return BUILTINS[name](*values)
    path = Path(name_or_path)
    if not path.suffix:
        raise UserError(f"unknown object {name_or_path!r}: use one of {', '.join(BUILTINS)} or a mesh file path")
    if not path.is_file():
        raise UserError(f"mesh file not found: {path}")
    try:
        loaded = trimesh.load(path, force="mesh")
    except Exception as exc:  # trimesh raises many types for unreadable files
        raise UserError(f"cannot read mesh {path}: {exc}") from exc
    if not isinstance(loaded, trimesh.Trimesh) or len(loaded.faces) == 0 or loaded.area <= 0:
        raise UserError(f"mesh {path} has no triangles")
    if not loaded.is_watertight:
        warnings.warn(f"mesh {path.name} is not watertight: using unsigned distance, no free-space check",
                      stacklevel=2)
    centre = np.asarray(loaded.bounds.mean(axis=0))
    axes = _principal_axes(loaded)
    grasp = np.eye(4)
    grasp[:3, :3] = _FLAT @ axes.T               # longest axis across the fingers, thinnest along the closing axis
    grasp[:3, 3] = -grasp[:3, :3] @ centre
    return ObjectModel(path.stem, loaded, centre, axes[:, 0], 1, grasp)


# Object x -> grasp x (across the fingers), object z -> grasp y (closing axis), object y -> grasp -z.
_FLAT = np.array([[1.0, 0.0, 0.0], [0.0, 0.0, 1.0], [0.0, -1.0, 0.0]])


def _flat_grasp(grasp_point: tuple[float, float, float]) -> np.ndarray:
    """Object-to-grasp pose that lays the object's xy plane between the pads with ``grasp_point`` centred."""
    pose = np.eye(4)
    pose[:3, :3] = _FLAT
    pose[:3, 3] = -_FLAT @ np.asarray(grasp_point, float)
    return pose


def _sizes(name: str, text: str) -> list[float]:
    fields = SIZED[name]
    try:
        values = [float(v) for v in text.split(",")]
    except ValueError:
        values = []
    if not values or len(values) > len(fields) or min(values) <= 0:
        raise UserError(f"{name}:{text}: give up to {len(fields)} positive sizes in mm ({', '.join(fields)})")
    return values


def _principal_axes(mesh: trimesh.Trimesh) -> np.ndarray:
    """Columns: the mesh's longest, middle and thinnest directions (a right-handed frame)."""
    pts = mesh.vertices - mesh.vertices.mean(axis=0)
    _, _, vt = np.linalg.svd(pts, full_matrices=False)
    axes = vt.T
    if np.linalg.det(axes) < 0:
        axes[:, 2] = -axes[:, 2]
    return axes
