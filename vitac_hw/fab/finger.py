"""A parametric fin-ray-style soft finger, printable in TPU, whose contact face is sized from the pad design.

The finger is the fin profile (a tapered front/back beam pair joined by tilted ribs) extruded across the
finger width, with a shallow pocket cut to exactly the pad outline where the design mounts the pad. The
pocket floor is the finger frame's z = 0 plane, so the unit positions of ``vitac_hw.pad.geometry`` are
where the pad actually lies on the print.
"""

from __future__ import annotations

import math
import tomllib
from dataclasses import dataclass
from pathlib import Path

import numpy as np
import trimesh
from shapely import affinity
from shapely.geometry import Point, Polygon, box
from shapely.ops import unary_union

from vitac_hw.fab.layout import outline_box
from vitac_hw.fab.order_map import to_finger_xy
from vitac_hw.pad.design import REPO_ROOT, DesignError, PadDesign

FINGER_DIR = REPO_ROOT / "fabrication" / "fingers"
SHAPE_KEYS = {"base_length_mm", "depth_mm", "tip_thickness_mm", "tip_margin_mm", "side_wall_mm", "wall_mm",
              "rib_count", "rib_thickness_mm", "rib_tilt_deg", "pocket_depth_mm", "mount_hole_diameter_mm"}


@dataclass(frozen=True)
class FingerSpec:
    """The finger data file: shape parameters and TPU print settings."""

    name: str
    shape: dict
    print_settings: dict


@dataclass(frozen=True)
class Finger:
    mesh: trimesh.Trimesh
    profile: Polygon                   # fin profile in (x, z)
    pad_face_xy: tuple[float, float, float, float]   # pocket floor: x0, y0, x1, y1 (finger frame)
    length_mm: float
    width_mm: float
    spec: FingerSpec

    @property
    def mass_g(self) -> float:
        return float(self.mesh.volume) / 1000.0 * float(self.spec.print_settings.get("density_g_cm3", 1.21))


def load_finger_spec(name: str) -> FingerSpec:
    """Read ``fabrication/fingers/<name>.toml`` (the design's ``mounting.finger``)."""
    path = FINGER_DIR / f"{name}.toml"
    if not path.is_file():
        known = ", ".join(sorted(p.stem for p in FINGER_DIR.glob("*.toml")))
        raise DesignError(f"mounting.finger: no finger file {path.name} (known: {known})")
    try:
        data = tomllib.loads(path.read_text(encoding="utf-8"))
    except tomllib.TOMLDecodeError as exc:
        raise DesignError(f"{path.name}: not valid TOML: {exc}") from None
    shape = data.get("shape", {})
    unknown = sorted(set(shape) - SHAPE_KEYS)
    missing = sorted(SHAPE_KEYS - set(shape))
    if unknown or missing:
        raise DesignError(f"{path.name}.shape: unknown {unknown} / missing {missing}")
    for k, v in shape.items():
        if isinstance(v, bool) or not isinstance(v, int | float) or v < 0:
            raise DesignError(f"{path.name}.shape.{k} must be a number >= 0, got {v!r}")
    return FingerSpec(str(data.get("name", name)), shape, dict(data.get("print", {})))


def pad_outline_xy(d: PadDesign) -> tuple[float, float, float, float]:
    """Bounding box (x0, y0, x1, y1) of the pad's film outline on the finger's contact face."""
    corners = to_finger_xy(d, np.array(outline_box(d).exterior.coords))
    (x0, y0), (x1, y1) = corners.min(axis=0), corners.max(axis=0)
    return float(x0), float(y0), float(x1), float(y1)


def _profile(s: dict, length: float, top: float) -> Polygon:
    """Fin profile in (x, z): base block, tapered fin with a uniform wall, tilted ribs, mounting holes."""
    depth, base = s["depth_mm"], s["base_length_mm"]
    fin = Polygon([(0.0, top), (length, top), (length, top - s["tip_thickness_mm"]), (0.0, -depth)])
    outer = unary_union([fin, box(-base, -depth, 0.0, top)])
    void = fin.buffer(-s["wall_mm"], join_style="mitre")
    if s["rib_count"] > 0 and not void.is_empty:
        n = int(s["rib_count"])
        span = depth * 3
        ribs = []
        for i in range(n):
            x = length * (i + 1) / (n + 1) * 0.92
            rib = box(x - s["rib_thickness_mm"] / 2, -span, x + s["rib_thickness_mm"] / 2, span)
            ribs.append(affinity.rotate(rib, s["rib_tilt_deg"], origin=(x, -depth / 2)))
        void = void.difference(unary_union(ribs))
    holes = [Point(-base / 2, z).buffer(s["mount_hole_diameter_mm"] / 2, 32)
             for z in (-depth * 0.3, -depth * 0.7)]
    profile = outer.difference(unary_union([void, *holes]))
    if profile.geom_type != "Polygon" or not profile.is_valid:
        raise DesignError("finger shape: the fin profile fell apart; increase wall_mm or depth_mm")
    return profile


def build_finger(d: PadDesign) -> Finger:
    """The finger for a design: contact face covers the pad outline plus side walls and a tip margin."""
    spec = load_finger_spec(d.mounting.finger)
    s = spec.shape
    x0, y0, x1, y1 = pad_outline_xy(d)
    if x0 < 0:
        raise DesignError(f"mounting.center_mm: the pad outline starts at x = {x0:.2f} mm, behind the finger base; "
                          "move the pad toward the tip")
    length = x1 + s["tip_margin_mm"]
    half_w = max(abs(y0), abs(y1)) + s["side_wall_mm"]
    top = s["pocket_depth_mm"]
    profile = _profile(s, length, top)
    body = trimesh.creation.extrude_polygon(profile, 2 * half_w)
    # profile (x, z) in the polygon plane, extruded along +z: rotate so extrusion runs along -y, then centre.
    rot = trimesh.transformations.rotation_matrix(math.pi / 2, [1, 0, 0])
    body.apply_transform(rot)
    body.apply_translation([0.0, half_w, 0.0])
    if top > 0:
        pocket = trimesh.creation.box(bounds=[[x0, y0, 0.0], [x1, y1, top + 1.0]])
        body = body.difference(pocket)
    if not body.is_watertight:
        raise DesignError("finger shape: the mesh is not watertight; check the finger file")
    return Finger(body, profile, (x0, y0, x1, y1), length, 2 * half_w, spec)


def write_finger(d: PadDesign, out_dir: Path) -> tuple[Finger, list[Path]]:
    """finger.stl (binary, mm) and a finger.png preview (side profile and top view with the pad)."""
    from matplotlib.figure import Figure
    from matplotlib.patches import Rectangle

    f = build_finger(d)
    out_dir.mkdir(parents=True, exist_ok=True)
    stl, png = out_dir / "finger.stl", out_dir / "finger.png"
    f.mesh.export(stl)
    fig = Figure(figsize=(7, 6), dpi=110)
    side, top = fig.subplots(2, 1)
    for poly in [f.profile]:
        xs, zs = poly.exterior.xy
        side.fill(xs, zs, fc="#9ecae1", ec="#08519c", lw=0.8)
        for ring in poly.interiors:
            xs, zs = ring.xy
            side.fill(xs, zs, fc="white", ec="#08519c", lw=0.6)
    x0, y0, x1, y1 = f.pad_face_xy
    base_x = f.spec.shape["base_length_mm"]
    side.plot([x0, x1], [0, 0], color="#d62728", lw=3, label="pad")
    side.set_ylabel("z (mm)")
    side.set_title(f"{f.spec.name} for {d.name}: side profile (print lying on this face)", fontsize=9)
    side.set_xlim(-base_x - 3, f.length_mm + 3)
    side.set_aspect("equal")
    side.legend(fontsize=7, loc="lower right")
    base = f.spec.shape["base_length_mm"]
    top.add_patch(Rectangle((-base, -f.width_mm / 2), f.length_mm + base, f.width_mm, fc="#9ecae1",
                                ec="#08519c"))
    top.add_patch(Rectangle((x0, y0), x1 - x0, y1 - y0, fc="#f6d28b", ec="#b07b1c", label="pad pocket"))
    top.set_xlim(-base - 3, f.length_mm + 3)
    top.set_ylim(-f.width_mm / 2 - 3, f.width_mm / 2 + 3)
    top.set_aspect("equal")
    top.set_xlabel("x (mm) toward the fingertip")
    top.set_ylabel("y (mm)")
    top.set_title("contact face seen from the object (+z)", fontsize=9)
    top.legend(fontsize=7, loc="lower right")
    fig.tight_layout()
    fig.savefig(png)
    return f, [stl, png]
