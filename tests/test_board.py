"""The KiCad project: ERC/DRC clean, R_ref agrees with the pad physics, the fab package reads back."""

from __future__ import annotations

import csv
import json
import re
import shutil
import struct

import pdfplumber
import pytest
from conftest import require_tool
from typer.testing import CliRunner

from vitac_hw.board import gerber, kicad
from vitac_hw.board.netlist import parse_netlist
from vitac_hw.cli.app import app
from vitac_hw.pad import physics


@pytest.fixture(scope="module")
def project() -> kicad.Project:
    require_tool("kicad-cli")
    return kicad.find_project()


@pytest.fixture(scope="module")
def netlist(project, tmp_path_factory):
    return parse_netlist(kicad.export_netlist(project, tmp_path_factory.mktemp("n") / "b.net").read_text())


@pytest.fixture(scope="module")
def package(project, tmp_path_factory):
    """`vitac-hw board export --out DIR --json`, run once for all the export tests."""
    out = tmp_path_factory.mktemp("fab")
    result = CliRunner().invoke(app, ["board", "export", "--out", str(out), "--json"])
    assert result.exit_code == 0, result.output
    return out, json.loads(result.stdout)


def test_one_project_with_schematic_and_board_beside_it(project):
    assert project.sch.stem == project.pcb.stem == project.pro.stem
    tables = (project.pro.parent / "sym-lib-table").read_text() + (project.pro.parent / "fp-lib-table").read_text()
    assert tables.count("${KIPRJMOD}/lib/") == 2  # self-contained: no global libraries


def test_erc_and_drc_with_parity_are_clean(project):
    assert kicad.erc(project) == []
    assert kicad.drc(project) == []


def test_drc_reports_a_deleted_track(project, tmp_path):
    for f in project.pro.parent.iterdir():
        if f.is_file():
            shutil.copy(f, tmp_path / f.name)
    shutil.copytree(project.pro.parent / "lib", tmp_path / "lib")
    pcb = tmp_path / project.pcb.name
    text = pcb.read_text()
    first = re.search(r"\n\t\(segment\n.*?\n\t\)", text, re.S)
    pcb.write_text(text[: first.start()] + text[first.end() :])
    found = kicad.drc(kicad.find_project(tmp_path))
    assert any(v.check == "unconnected" for v in found) or any(v.type == "track_dangling" for v in found)
    result = CliRunner().invoke(app, ["board", "check", "--project-dir", str(tmp_path), "--json"])
    assert result.exit_code == 1 and json.loads(result.stdout)["ok"] is False


def _ohms(text: str) -> float:
    m = re.fullmatch(r"(\d+(?:\.\d+)?)([kKM]?)", text)
    return float(m.group(1)) * {"": 1, "k": 1e3, "K": 1e3, "M": 1e6}[m.group(2)]


def test_r_ref_in_the_schematic_is_the_one_the_pad_physics_uses(netlist):
    # R_ref is the resistor between the mux common line (the ADC net) and ground.
    com_net = next(name for name, nodes in netlist.nets.items() if any(n.function == "COM" for n in nodes))
    pulls = [n.ref for n in netlist.nets[com_net] if n.ref.startswith("R")]
    assert len(pulls) == 1
    assert "GND" in {netlist.net_of(pulls[0], "1"), netlist.net_of(pulls[0], "2")}
    assert _ohms(netlist.values[pulls[0]]) == physics.R_REF_OHM


def test_package_has_every_file(package):
    out, result = package
    names = [p.rsplit("/", 1)[-1] for p in result["files"]]
    for suffix in ("F_Cu.gtl", "B_Cu.gbl", "Edge_Cuts.gm1", "F_Silkscreen.gto", "F_Mask.gts", "-PTH.drl",
                   "-NPTH.drl", "-pos.csv", "-bom.csv", ".pdf", "-top.png", "-bottom.png"):
        assert any(n.endswith(suffix) for n in names), suffix
    assert all((out / p).exists() for p in result["files"])


def test_edge_cuts_measure_45_5_by_48_4_mm(package):
    out, result = package
    edge = next(out.rglob("*Edge_Cuts.gm1"))
    # Independent read of the raw coordinates (format 4.6, mm) besides the package's own reader.
    coords = [(int(x) / 1e6, int(y) / 1e6) for x, y in re.findall(r"X(-?\d+)Y(-?\d+)D0[12]\*", edge.read_text())]
    xs, ys = zip(*coords, strict=True)
    assert max(xs) - min(xs) == pytest.approx(45.5, abs=0.1)
    assert max(ys) - min(ys) == pytest.approx(48.4, abs=0.1)
    assert result["outline_mm"] == pytest.approx([45.5, 48.4], abs=0.1)
    assert result["problems"] == []


def test_copper_layers_draw_and_drill_file_holds_the_holes(package, netlist):
    out, result = package
    layers = gerber.read_gerber_dir(out / "gerbers")
    top, bottom = layers["Copper,L1,Top"], layers["Copper,L2,Bot"]
    smd_pads = sum(1 for nodes in netlist.nets.values() for n in nodes if not n.ref.startswith("A"))
    assert top.flashes + top.draws > smd_pads and bottom.draws > 0
    pth = next(out.rglob("*-PTH.drl")).read_text()
    npth = next(out.rglob("*-NPTH.drl")).read_text()
    hits = len(re.findall(r"^X-?[\d.]+Y-?[\d.]+$", pth, re.M))
    assert hits >= 30  # the Nano socket's 30 pins plus vias
    assert len(re.findall(r"^X-?[\d.]+Y-?[\d.]+$", npth, re.M)) == 4  # mounting holes


def test_bom_cost_and_lines_come_from_the_schematic(package, netlist):
    out, result = package
    expected = sum(float(f["UnitCost"]) * int(f.get("BOMQty") or 1) for f in netlist.fields.values())
    assert result["bom_cost_usd"] == pytest.approx(expected, abs=0.01)
    assert 0 < result["bom_cost_usd"] < 20  # the paper: about $20 for pad plus board
    rows = next(out.rglob("*-bom.csv")).read_text().splitlines()
    assert rows[0].startswith("References,Qty,Manufacturer,MPN")
    assert "FH12-16S-0.5SH(55)" in "".join(rows) and "SN74HC595DR" in "".join(rows)
    with open(next(out.rglob("*-pos.csv"))) as fh:
        placed = {row["Ref"] for row in csv.DictReader(fh)}
    assert placed == set(netlist.values)  # every schematic part, and no mounting holes


def test_pdf_and_renders_are_real(package):
    out, _ = package
    with pdfplumber.open(next(out.rglob("*.pdf"))) as pdf:
        text = "".join(page.extract_text() or "" for page in pdf.pages)
    assert "74HC595" in text and "CD74HC4067" in text
    for png in out.glob("*.png"):
        head = png.read_bytes()[:24]
        assert head[:8] == b"\x89PNG\r\n\x1a\n"
        width, height = struct.unpack(">II", head[16:24])
        assert width > 1000 and height > 700


def test_gerber_reader_measures_a_known_rectangle(tmp_path):
    g = tmp_path / "r.gm1"
    g.write_text("%TF.FileFunction,Profile,NP*%\n%FSLAX46Y46*%\n%MOMM*%\n%ADD10C,0.100000*%\nD10*\n"
                 "X1000000Y2000000D02*\nX11000000D01*\nY22000000D01*\nX1000000D01*\nY2000000D01*\nM02*\n")
    layer = gerber.read_gerber(g)
    assert (layer.width, layer.height, layer.draws) == (10.0, 20.0, 4)
