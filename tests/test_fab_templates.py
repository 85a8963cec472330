"""Template sizes measured back from the generated PDF, DXF and SVG files (not from the drawing code).

Expected sizes are worked out here from the raw numbers in the design TOML files: active area =
lines x pitch, film = active + 2 margins + one tail length per tail edge, and so on.
"""

from __future__ import annotations

import tomllib
import xml.etree.ElementTree as ET
from pathlib import Path

import ezdxf
import numpy as np
import pdfplumber
import pytest

from vitac_hw.fab.templates import write_templates
from vitac_hw.pad.design import DESIGN_DIR, load_design

PT_TO_MM = 25.4 / 72.0
TOL = 0.1
RED, BLUE, BLACK = (1.0, 0.0, 0.0), (0.0, 0.0, 1.0), (0.0, 0.0, 0.0)
DESIGNS = ["vitac-16x16", "vitac-8x8", "vitac-12x32"]
PAGES = ["velostat", "polyimide-contact", "polyimide-finger", "adhesive", "jig"]


def expected(name: str) -> dict:
    """Sizes in mm straight from the TOML numbers, in (along rows, along columns) order."""
    raw = tomllib.loads((DESIGN_DIR / f"{name}.toml").read_text())
    p, m, tail = raw["pitch_mm"], raw["margin_mm"], raw["tail_length_mm"]
    t = raw["templates"]
    a, b = raw["rows"] * p, raw["cols"] * p
    boards = raw.get("readout", {}).get("boards", 1)
    split = raw.get("readout", {}).get("split", "cols")
    # columns leave at the row-0 edge, rows at the col-0 edge; a second section's lines leave opposite
    film = (a + 2 * m + tail * (2 if boards == 2 and split == "rows" else 1),
            b + 2 * m + tail * (2 if boards == 2 and split == "cols" else 1))
    ins = t["adhesive_inset_mm"]
    return {"pitch": p, "rows": raw["rows"], "cols": raw["cols"],
            "velostat": (a + 2 * t["velostat_overlap_mm"], b + 2 * t["velostat_overlap_mm"]),
            "film": film, "adhesive": (film[0] - 2 * ins, film[1] - 2 * ins),
            "jig": (a + 2 * m + 2 * t["jig_border_mm"], b + 2 * m + 2 * t["jig_border_mm"])}


@pytest.fixture(scope="module")
def built(tmp_path_factory) -> dict[str, Path]:
    out = {}
    for name in DESIGNS:
        out[name] = tmp_path_factory.mktemp(name)
        write_templates(load_design(DESIGN_DIR / f"{name}.toml"), out[name])
    return out


def _color(obj) -> tuple:
    """Stroke colour as RGB; PDF grey (one number) becomes three equal channels."""
    c = obj.get("stroking_color")
    if isinstance(c, int | float):
        c = (c,)
    if not isinstance(c, list | tuple) or len(c) not in (1, 3):
        return ()
    return tuple(round(float(v), 3) for v in (c * 3 if len(c) == 1 else c))


def _pdf_objects(page, color) -> list[dict]:
    return [o for o in page.rects + page.lines + page.curves if _color(o) == color]


def _size_mm(o) -> tuple[float, float]:
    return ((o["x1"] - o["x0"]) * PT_TO_MM, (o["bottom"] - o["top"]) * PT_TO_MM)


@pytest.mark.parametrize("name", DESIGNS)
def test_pdf_pages_are_true_scale(built, name):
    exp = expected(name)
    with pdfplumber.open(built[name] / "templates.pdf") as pdf:
        assert len(pdf.pages) == len(PAGES)
        for page, what in zip(pdf.pages, PAGES, strict=True):
            bars = [o for o in _pdf_objects(page, BLACK) if o["object_type"] == "line"
                    and abs(o["bottom"] - o["top"]) < 1e-3]
            assert any(abs(_size_mm(o)[0] - 50.0) < TOL for o in bars), f"{what}: no 50 mm scale bar"
            assert "100 %" in page.extract_text()
            cut = _pdf_objects(page, RED)
            assert len(cut) == 1, f"{what}: expected one cut outline, found {len(cut)}"
            key = "film" if what.startswith("polyimide") else what
            assert _size_mm(cut[0]) == pytest.approx(exp[key], abs=TOL), what


@pytest.mark.parametrize("name", DESIGNS)
def test_pdf_jig_marks_every_thread_at_pitch(built, name):
    exp = expected(name)
    with pdfplumber.open(built[name] / "templates.pdf") as pdf:
        page = pdf.pages[PAGES.index("jig")]
        blue = _pdf_objects(page, BLUE)
        vertical = sorted((o["x0"] + o["x1"]) / 2 * PT_TO_MM for o in blue
                          if o["object_type"] == "line" and abs(o["x1"] - o["x0"]) < 1e-3)
        horizontal = sorted((o["top"] + o["bottom"]) / 2 * PT_TO_MM for o in blue
                            if o["object_type"] == "line" and abs(o["bottom"] - o["top"]) < 1e-3)
        rects = sorted((o for o in blue if o["object_type"] != "line"), key=lambda o: _size_mm(o)[0])
    assert len(vertical) == exp["rows"] and len(horizontal) == exp["cols"]
    assert np.diff(vertical) == pytest.approx(np.full(exp["rows"] - 1, exp["pitch"]), abs=TOL)
    assert np.diff(horizontal) == pytest.approx(np.full(exp["cols"] - 1, exp["pitch"]), abs=TOL)
    velostat = rects[0]
    assert _size_mm(velostat) == pytest.approx(exp["velostat"], abs=TOL)
    cx, cy = (velostat["x0"] + velostat["x1"]) / 2 * PT_TO_MM, (velostat["top"] + velostat["bottom"]) / 2 * PT_TO_MM
    assert np.mean(vertical) == pytest.approx(cx, abs=TOL)      # thread marks centred on the Velostat
    assert np.mean(horizontal) == pytest.approx(cy, abs=TOL)


def _dxf_bbox(points) -> tuple[float, float]:
    pts = np.array(points)[:, :2]
    return tuple(pts.max(axis=0) - pts.min(axis=0))


@pytest.mark.parametrize("name", DESIGNS)
def test_dxf_in_mm_matches_design(built, name):
    exp = expected(name)
    for what in PAGES:
        doc = ezdxf.readfile(built[name] / f"{what}.dxf")
        assert doc.header["$INSUNITS"] == 4            # millimetres
        cut = list(doc.modelspace().query('LWPOLYLINE[layer=="CUT"]'))
        assert len(cut) == 1 and cut[0].closed
        key = "film" if what.startswith("polyimide") else what
        assert _dxf_bbox(cut[0].get_points("xy")) == pytest.approx(exp[key], abs=TOL), what
    doc = ezdxf.readfile(built[name] / "jig.dxf")
    lines = [np.array(e.get_points("xy")) for e in doc.modelspace().query('LWPOLYLINE[layer=="ENGRAVE"]')
             if not e.closed]
    xs = sorted(seg[0, 0] for seg in lines if abs(seg[0, 0] - seg[1, 0]) < 1e-9)
    ys = sorted(seg[0, 1] for seg in lines if abs(seg[0, 1] - seg[1, 1]) < 1e-9)
    assert np.diff(xs) == pytest.approx(np.full(exp["rows"] - 1, exp["pitch"]), abs=TOL)
    assert np.diff(ys) == pytest.approx(np.full(exp["cols"] - 1, exp["pitch"]), abs=TOL)


@pytest.mark.parametrize("name", ["vitac-16x16", "vitac-12x32"])
def test_svg_user_unit_is_a_millimetre(built, name):
    exp = expected(name)
    ns = {"s": "http://www.w3.org/2000/svg"}
    for what in ("velostat", "adhesive"):
        root = ET.parse(built[name] / f"{what}.svg").getroot()
        width_mm = float(root.get("width").removesuffix("mm"))
        view_w = float(root.get("viewBox").split()[2])
        assert root.get("width").endswith("mm") and view_w == pytest.approx(width_mm)
        polys = root.findall("s:g[@id='cut']/s:polygon", ns)
        assert len(polys) == 1
        pts = np.array([[float(v) for v in p.split(",")] for p in polys[0].get("points").split()])
        assert tuple(pts.max(axis=0) - pts.min(axis=0)) == pytest.approx(exp[what], abs=TOL)
