"""The fab package: Gerbers, Excellon drill, pick-and-place, BOM, schematic PDF, renders.

Everything comes from ``kicad-cli`` on the committed project; afterwards the Gerbers are
read back (layer attributes, drawing counts, the Edge.Cuts extents) so a broken export
fails here rather than at the fab.
"""

from __future__ import annotations

from collections.abc import Callable
from pathlib import Path

from vitac_hw.board import bom, gerber, kicad
from vitac_hw.errors import UserError

GERBER_LAYERS = "F.Cu,B.Cu,F.Paste,B.Paste,F.Silkscreen,B.Silkscreen,F.Mask,B.Mask,Edge.Cuts"
OUTLINE_MM = (45.5, 48.4)
OUTLINE_TOL_MM = 0.1


def _checked(proc, out: Path, what: str) -> Path:
    if not out.exists() or (out.is_dir() and not any(out.iterdir())):
        msg = (proc.stderr or proc.stdout or "").strip().splitlines()
        raise UserError(f"kicad-cli could not export {what}: {msg[-1] if msg else proc.returncode}")
    return out


def check_gerbers(directory: Path) -> dict:
    """Read the Gerbers back: copper layers draw something, Edge.Cuts measures 45.5 x 48.4 mm."""
    layers = gerber.read_gerber_dir(directory)
    profile = next((g for f, g in layers.items() if f.startswith("Profile")), None)
    if profile is None:
        raise UserError(f"no Edge.Cuts (Profile) Gerber in {directory}")
    copper = {f: g.draws + g.flashes for f, g in layers.items() if f.startswith("Copper")}
    problems = [f"{f} is empty" for f, n in copper.items() if n == 0]
    if len(copper) != 2:
        problems.append(f"expected 2 copper layers, found {len(copper)}")
    w, h = round(profile.width, 3), round(profile.height, 3)
    if abs(w - OUTLINE_MM[0]) > OUTLINE_TOL_MM or abs(h - OUTLINE_MM[1]) > OUTLINE_TOL_MM:
        problems.append(f"outline is {w} x {h} mm, expected {OUTLINE_MM[0]} x {OUTLINE_MM[1]}")
    return {"outline_mm": [w, h], "copper_operations": copper, "layers": sorted(layers), "problems": problems}


def export(out_dir: Path, project: kicad.Project | None = None,
           progress: Callable[[str], None] = lambda step: None) -> dict:
    """Write the fab package into ``out_dir``; returns the file list, the BOM cost and the read-back checks."""
    project = project or kicad.find_project()
    out_dir = Path(out_dir)
    gerber_dir = out_dir / "gerbers"
    try:
        gerber_dir.mkdir(parents=True, exist_ok=True)
    except OSError as exc:
        raise UserError(f"cannot create the output folder {out_dir}: {exc.strerror}") from exc
    name = project.name
    pcb, sch = str(project.pcb), str(project.sch)
    steps: list[tuple[str, Callable[[], Path]]] = [
        ("gerbers", lambda: _checked(kicad.run("pcb", "export", "gerbers", "--layers", GERBER_LAYERS,
                                               "-o", f"{gerber_dir}/", pcb), gerber_dir, "Gerbers")),
        ("drill", lambda: _checked(kicad.run("pcb", "export", "drill", "--format", "excellon",
                                             "--excellon-separate-th", "-o", f"{gerber_dir}/", pcb),
                                   gerber_dir, "drill files")),
        ("pick and place", lambda: _checked(kicad.run("pcb", "export", "pos", "--format", "csv", "--units", "mm",
                                                      "--side", "both", "--use-drill-file-origin",
                                                      "-o", str(out_dir / f"{name}-pos.csv"),
                                                      pcb), out_dir / f"{name}-pos.csv", "the placement file")),
        ("schematic pdf", lambda: _checked(kicad.run("sch", "export", "pdf", "-o", str(out_dir / f"{name}.pdf"),
                                                     sch), out_dir / f"{name}.pdf", "the schematic PDF")),
        ("render top", lambda: _render(project, out_dir / f"{name}-top.png", "top")),
        ("render bottom", lambda: _render(project, out_dir / f"{name}-bottom.png", "bottom")),
    ]
    for label, step in steps:
        progress(label)
        step()
    progress("bom")
    lines = bom.build_bom(project)
    bom.write_bom_csv(lines, out_dir / f"{name}-bom.csv")
    progress("check gerbers")
    checks = check_gerbers(gerber_dir)
    files = sorted(str(p) for p in out_dir.rglob("*") if p.is_file())
    drills = [f for f in files if f.endswith(".drl")]
    return {"files": files, "bom_cost_usd": bom.total_cost(lines), "bom_lines": len(lines),
            "drill_files": drills, **checks}


def _render(project: kicad.Project, out: Path, side: str) -> Path:
    proc = kicad.run("pcb", "render", "--side", side, "--width", "1600", "--height", "1200", "--quality", "basic",
                     "-o", str(out), str(project.pcb))
    return _checked(proc, out, f"the {side} render")
