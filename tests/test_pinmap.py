"""The pin map (kicad/pinmap.toml) against the schematic netlist exported by kicad-cli, and mutations of both."""

from __future__ import annotations

import copy
import json
import re
import tomllib

import pytest
from conftest import require_tool
from typer.testing import CliRunner

from vitac_hw.board import kicad, pinmap
from vitac_hw.board.netlist import parse_netlist
from vitac_hw.cli.app import app
from vitac_hw.errors import UserError


@pytest.fixture(scope="module")
def netlist_text(tmp_path_factory) -> str:
    require_tool("kicad-cli")
    out = tmp_path_factory.mktemp("net") / "board.net"
    return kicad.export_netlist(kicad.find_project(), out).read_text()


@pytest.fixture
def pinmap_data() -> dict:
    with open(pinmap.PINMAP_PATH, "rb") as fh:
        return tomllib.load(fh)


def test_schematic_follows_the_pin_map(netlist_text, pinmap_data):
    netlist = parse_netlist(netlist_text)
    assert pinmap.check_netlist(pinmap.parse_pinmap(pinmap_data), netlist) == []
    # Spot-check one path with datasheet facts only: Nano D11 is header pin 14, 74HC595 SER is pin 14.
    data_net = netlist.net_of("A1", "14")
    assert data_net == pinmap_data["signals"]["SR_DATA"]["net"]
    sers = [n for n in netlist.nets[data_net] if n.function == "SER"]
    assert len(sers) == 1 and sers[0].pin == "14"


def test_every_pad_line_reaches_a_driver_or_the_mux(netlist_text):
    netlist = parse_netlist(netlist_text)
    for k in range(16):
        row = {n.function for n in netlist.nets[f"ROW{k}"]}
        assert row & {"QA", "QB", "QC", "QD", "QE", "QF", "QG", "QH"}, f"ROW{k} not driven"
        assert f"I{k}" in {n.function for n in netlist.nets[f"COL{k}"]}, f"COL{k} not on mux channel {k}"


@pytest.mark.parametrize(
    "signal, field, value",
    [("SR_DATA", "nano", "D12"), ("MUX_S0", "net", "MUX_S1"), ("ADC_SENSE", "nano", "A1"),
     ("SR_LATCH", "bit", 3)],
)
def test_a_pin_map_change_not_made_in_the_schematic_fails(netlist_text, pinmap_data, signal, field, value):
    mutated = copy.deepcopy(pinmap_data)
    mutated["signals"][signal][field] = value
    if field == "nano":  # keep the port/bit self-consistent, so only the schematic disagrees
        _, port, bit = pinmap.NANO_PINS[value]
        mutated["signals"][signal].update(port=port, bit=bit)
    problems = pinmap.check_netlist(pinmap.parse_pinmap(mutated), parse_netlist(netlist_text))
    assert any(p.startswith(signal) for p in problems), problems


def test_a_schematic_change_not_made_in_the_pin_map_fails(netlist_text, pinmap_data):
    # Swap the mux select lines S0 and S1 in the netlist (as if the schematic had been rewired).
    swapped = re.sub(r'\(name "MUX_S0"\)', '(name "TMP")', netlist_text)
    swapped = re.sub(r'\(name "MUX_S1"\)', '(name "MUX_S0")', swapped)
    swapped = re.sub(r'\(name "TMP"\)', '(name "MUX_S1")', swapped)
    problems = pinmap.check_netlist(pinmap.parse_pinmap(pinmap_data), parse_netlist(swapped))
    assert any(p.startswith("MUX_S0") for p in problems) and any(p.startswith("MUX_S1") for p in problems)


def test_broken_daisy_chain_is_reported(netlist_text, pinmap_data):
    # Move U2's SER off the chain net (as if its wire were deleted): the chain check must notice.
    broken = netlist_text.replace('(node (ref "U2") (pin "14")', '(node (ref "U9") (pin "14")')
    assert broken != netlist_text
    problems = pinmap.check_netlist(pinmap.parse_pinmap(pinmap_data), parse_netlist(broken))
    assert any("daisy" in p for p in problems), problems


def test_pin_map_self_check_catches_a_wrong_port_bit(pinmap_data):
    mutated = copy.deepcopy(pinmap_data)
    mutated["signals"]["MUX_EN"]["bit"] = 1  # D8 is PB0
    problems = pinmap.self_check(pinmap.parse_pinmap(mutated))
    assert problems == ["MUX_EN: Nano D8 is PB0, the pin map says PB1"]


def test_pin_map_field_errors_name_the_field(pinmap_data):
    del pinmap_data["signals"]["SR_CLOCK"]["net"]
    with pytest.raises(UserError, match=r"signals\.SR_CLOCK\.net"):
        pinmap.parse_pinmap(pinmap_data)


def test_cli_pinmap_bad_file_is_one_line_error(tmp_path):
    bad = tmp_path / "pins.toml"
    bad.write_text("schema = 1\n[signals\n")
    result = CliRunner().invoke(app, ["board", "pinmap", "--pinmap", str(bad)])
    assert isinstance(result.exception, UserError)  # main() prints it as one line and exits 2
    assert "not valid TOML" in str(result.exception)


def test_pad_connectors_follow_the_pin_map(netlist_text, pinmap_data):
    netlist = parse_netlist(netlist_text)
    connectors = pinmap.parse_connectors(pinmap_data)
    assert pinmap.check_connectors(connectors, netlist) == []
    # Every ROW/COL line sits on exactly one pin of its connector, and that pin is the one the map names.
    for con in connectors.values():
        for line, pin in enumerate(con.line_pins):
            on_ref = [n.pin for n in netlist.nets[con.net(line)] if n.ref == con.ref]
            assert on_ref == [str(pin)], (con.name, line, on_ref)


@pytest.mark.parametrize("name, a, b", [("COLS", 0, 1), ("ROWS", 3, 12), ("COLS", 15, 7)])
def test_swapped_connector_pins_in_the_pin_map_fail(netlist_text, pinmap_data, name, a, b):
    mutated = copy.deepcopy(pinmap_data)
    pins = mutated["connectors"][name]["line_pins"]
    pins[a], pins[b] = pins[b], pins[a]
    problems = pinmap.check_connectors(pinmap.parse_connectors(mutated), parse_netlist(netlist_text))
    ref = pinmap_data["connectors"][name]["ref"]
    assert len(problems) == 2 and all(p.startswith(f"{name}: {ref} pin") for p in problems), problems


def test_connector_reversed_in_the_schematic_fails(netlist_text, pinmap_data):
    # Rewire J1 as if it were numbered from its far end: ROWk on pin 16-k.
    def flip(m: re.Match) -> str:
        return f'(node (ref "J1") (pin "{17 - int(m.group(1))}")'

    flipped = re.sub(r'\(node \(ref "J1"\) \(pin "(\d+)"\)', flip, netlist_text)
    assert flipped != netlist_text
    problems = pinmap.check_connectors(pinmap.parse_connectors(pinmap_data), parse_netlist(flipped))
    assert len(problems) == 16 and all(p.startswith("ROWS: J1") for p in problems), problems


@pytest.mark.parametrize(
    "edit, field",
    [(lambda c: c["COLS"].pop("ref"), r"connectors\.COLS\.ref"),
     (lambda c: c["ROWS"].update(line_pins=[1, 2, 2]), r"connectors\.ROWS\.line_pins uses pin 2"),
     (lambda c: c["COLS"].update(line_pins=[0, 17]), r"connectors\.COLS\.line_pins must be pin numbers 1\.\.16"),
     (lambda c: c["ROWS"].update(pins="16"), r"connectors\.ROWS\.pins"),
     (lambda c: c.pop("ROWS"), r"missing \[connectors\.ROWS\]")],
)
def test_connector_field_errors_name_the_field(pinmap_data, edit, field):
    edit(pinmap_data["connectors"])
    with pytest.raises(UserError, match=field):
        pinmap.parse_connectors(pinmap_data)


def test_cli_pinmap_reports_a_mutated_connector_section(tmp_path, netlist_text):
    text = pinmap.PINMAP_PATH.read_text()
    cols = "line_pins = [16, 15, 14, 13, 12, 11, 10, 9, 8, 7, 6, 5, 4, 3, 2, 1]"
    assert cols in text
    mutated = tmp_path / "pins.toml"
    mutated.write_text(text.replace(cols, cols.replace("[16, 15,", "[15, 16,")))
    net = tmp_path / "board.net"
    net.write_text(netlist_text)
    result = CliRunner().invoke(app, ["board", "pinmap", "--pinmap", str(mutated), "--netlist", str(net), "--json"])
    assert result.exit_code == 1
    problems = json.loads(result.stdout)["problems"]
    assert any(p.startswith("COLS: J2 pin 15") for p in problems), problems
