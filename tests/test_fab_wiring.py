"""Pad built from the guide + cable + board: every thread lands on its own board net.

The chain is walked from generated FILES to the exported schematic netlist, sharing no code with the
derivation: thread -> pad-connector pin (order-map.csv) -> cable (the rule order-map.json declares) ->
board-connector pin -> net name (``kicad-cli sch export netlist``). Row thread k of a board's section must
land on ROWk and column thread k on COLk; the board connectors are found by their schematic values
ROWS / COLS, not by the pin map.
"""

from __future__ import annotations

import copy
import csv
import json
import re
import tomllib
from pathlib import Path

import pytest
from conftest import require_tool
from typer.testing import CliRunner

from vitac_hw.board import kicad, pinmap
from vitac_hw.board.netlist import Netlist, parse_netlist
from vitac_hw.cli.app import app
from vitac_hw.errors import UserError
from vitac_hw.fab.cable import tail_wiring
from vitac_hw.fab.order_map import write_order_map
from vitac_hw.pad.design import DESIGN_DIR, design_from_dict, load_design


@pytest.fixture(scope="module")
def netlist(tmp_path_factory) -> Netlist:
    require_tool("kicad-cli")
    out = tmp_path_factory.mktemp("net") / "board.net"
    return parse_netlist(kicad.export_netlist(kicad.find_project(), out).read_text())


@pytest.fixture(scope="module")
def guide_16(tmp_path_factory) -> Path:
    """The default design's guide folder, written by the CLI (no board BOM needed for the pad pages)."""
    root = tmp_path_factory.mktemp("guide")
    (root / "kicad").mkdir()
    res = CliRunner().invoke(app, ["fab", "guide", "--out", str(root / "out"), "--kicad", str(root / "kicad"),
                                   "--json"])
    assert res.exit_code == 0, res.output
    return root / "out"


def _board_ref(netlist: Netlist, value: str) -> str:
    refs = [ref for ref, v in netlist.values.items() if v == value]
    assert len(refs) == 1, (value, refs)
    return refs[0]


def misrouted(folder: Path, netlist: Netlist) -> set[tuple[int, str, int]]:
    """(board, kind, global thread) of every thread that does not reach ROW/COL <its line on that board>."""
    doc = json.loads((folder / "order-map.json").read_text())
    cable = doc["cable"]
    with (folder / "order-map.csv").open() as f:
        units = list(csv.DictReader(f))
    pins = 16
    assert all(c["pins"] == pins for c in doc["connectors"])

    def through_cable(pad_pin: int) -> int:
        return pins + 1 - pad_pin if cable["reverses"] else pad_pin

    bad = set()
    for kind, value, prefix in (("row", "ROWS", "ROW"), ("col", "COLS", "COL")):
        ref = _board_ref(netlist, value)
        for u in units:
            net = netlist.net_of(ref, str(through_cable(int(u[f"{kind}_pin"]))))
            if net != f"{prefix}{u[f'board_{kind}']}":
                bad.add((int(u["board"]), kind, int(u[kind])))
    return bad


def test_every_thread_of_the_default_pad_lands_on_its_board_net(guide_16, netlist):
    assert misrouted(guide_16, netlist) == set()
    doc = json.loads((guide_16 / "order-map.json").read_text())
    cols = next(c for c in doc["connectors"] if c["kind"] == "cols")
    assert cols["pin1_line"] == "col 15"   # J2 is numbered from its far end; with a type A cable pin 1 = col 15


def test_the_guide_continuity_table_names_the_right_board_pins(guide_16, netlist):
    """Every "thread | beeps on | board net" cell of the printed meter check, against the schematic."""
    text = (guide_16 / "index.md").read_text()
    cells = re.findall(r"(row|column) (\d+) \| (J\d+) pin (\d+) \| ((?:ROW|COL)\d+)", text)
    assert len(cells) == 32
    for kind, line, ref, pin, net in cells:
        assert netlist.net_of(ref, pin) == net == f"{'ROW' if kind == 'row' else 'COL'}{line}"


@pytest.mark.parametrize("design", ["vitac-8x8", "vitac-12x32"])
def test_smaller_and_split_pads_land_on_their_board_nets(tmp_path, netlist, design):
    d = load_design(DESIGN_DIR / f"{design}.toml")
    write_order_map(d, tmp_path)
    assert misrouted(tmp_path, netlist) == set()


def test_a_mutated_connector_section_misroutes_exactly_the_swapped_threads(tmp_path, netlist):
    with open(pinmap.PINMAP_PATH, "rb") as fh:
        data = tomllib.load(fh)
    mutated = copy.deepcopy(data)
    pins = mutated["connectors"]["COLS"]["line_pins"]
    pins[2], pins[5] = pins[5], pins[2]
    d = load_design(DESIGN_DIR / "vitac-16x16.toml")
    write_order_map(d, tmp_path, connectors=pinmap.parse_connectors(mutated))
    assert misrouted(tmp_path, netlist) == {(1, "col", 2), (1, "col", 5)}


def test_pad_pins_follow_the_board_pins_through_the_cable():
    cons = pinmap.load_connectors()
    w = tail_wiring("cols", 8, 16, cons)        # an 8-line section uses the first 8 entries of the map
    assert w.board_pins == cons["COLS"].line_pins[:8] and w.pad_pins == w.board_pins
    with pytest.raises(UserError, match="connector.pins is 20"):
        tail_wiring("rows", 8, 20, cons)
    with pytest.raises(UserError, match="maps 16 lines"):
        tail_wiring("rows", 17, 16, cons)


def test_a_design_whose_connector_does_not_match_the_board_is_a_one_line_error(tmp_path):
    d = design_from_dict({"name": "wide", "rows": 8, "cols": 8, "connector": {"pins": 20}})
    with pytest.raises(UserError, match="board's COLS connector J2 has 16|board's ROWS connector J1 has 16"):
        write_order_map(d, tmp_path)
