"""The order map round-trips: a simulated press at a finger location lights the unit the map FILE predicts.

The prediction reads only order-map.csv (unit centres in the finger frame, pitch from the JSON); the
press goes through the contact model and the simulated pad's ADC readout.
"""

from __future__ import annotations

import csv
import json

import numpy as np
import pytest

from vitac_hw.fab.order_map import write_order_map
from vitac_hw.pad.contact import round_tip_forces
from vitac_hw.pad.design import DESIGN_DIR, design_from_dict, load_design
from vitac_hw.pad.geometry import pad_geometry
from vitac_hw.pad.physics import PadModel

MIRRORED_8x8 = {"name": "mirrored-8x8", "rows": 8, "cols": 8, "pitch_mm": 3.5,
                "mounting": {"row_axis": "-y", "col_axis": "-x", "center_mm": [40.0, 5.0]}}


def _designs():
    return [load_design(DESIGN_DIR / "vitac-16x16.toml"), load_design(DESIGN_DIR / "vitac-12x32.toml"),
            design_from_dict(MIRRORED_8x8)]


def _read_map(folder):
    doc = json.loads((folder / "order-map.json").read_text())
    with (folder / "order-map.csv").open() as f:
        units = [{k: float(v) if k.endswith("_mm") else v for k, v in row.items()} for row in csv.DictReader(f)]
    return doc, units


def _predict(units, pitch, xy):
    """The unit whose cell (centre +- pitch/2 in x and y) contains the point, from the map file alone."""
    hits = [u for u in units if abs(u["x_mm"] - xy[0]) < pitch / 2 and abs(u["y_mm"] - xy[1]) < pitch / 2]
    return (int(hits[0]["row"]), int(hits[0]["col"])) if len(hits) == 1 else None


@pytest.mark.parametrize("design", _designs(), ids=lambda d: d.name)
def test_press_lights_the_unit_the_map_predicts(tmp_path, design):
    write_order_map(design, tmp_path)
    doc, units = _read_map(tmp_path)
    assert len(units) == design.rows * design.cols == doc["rows"] * doc["cols"]
    pitch = doc["pitch_mm"]
    xs, ys = np.array([u["x_mm"] for u in units]), np.array([u["y_mm"] for u in units])
    geo = pad_geometry(design)
    pad = PadModel.from_seed(7, design.rows, design.cols, dead_lines=False)
    rng = np.random.default_rng(3)
    idle = pad.read(np.zeros((design.rows, design.cols)), 0.0, "precise").astype(float)
    checked = 0
    for k in range(12):
        # a random finger location inside the active area, away from cell edges by a quarter pitch
        u = units[int(rng.integers(len(units)))]
        xy = (u["x_mm"] + rng.uniform(-0.25, 0.25) * pitch, u["y_mm"] + rng.uniform(-0.25, 0.25) * pitch)
        assert xs.min() - pitch < xy[0] < xs.max() + pitch and ys.min() - pitch < xy[1] < ys.max() + pitch
        expect = _predict(units, pitch, xy)
        forces = round_tip_forces(geo.face_coords(np.array(xy)), 0.2 * pitch, 2.0, design.rows, design.cols, pitch)
        frame = pad.read(forces, 1.0 + k, "precise").astype(float) - idle
        pad.read(np.zeros_like(forces), 1.5 + k, "precise")       # release between presses
        lit = np.unravel_index(int(np.argmax(frame)), frame.shape)
        assert (int(lit[0]), int(lit[1])) == expect, f"press at {xy} lit {lit}, map says {expect}"
        checked += 1
    assert checked == 12


def test_map_marks_unit_zero_and_pin_one_per_connector(tmp_path):
    d = load_design(DESIGN_DIR / "vitac-12x32.toml")
    write_order_map(d, tmp_path)
    doc, units = _read_map(tmp_path)
    by_rc = {(int(u["row"]), int(u["col"])): u for u in units}
    assert int(by_rc[(0, 0)]["index"]) == 0 and int(by_rc[(11, 31)]["index"]) == 12 * 32 - 1
    cons = {c["name"]: c for c in doc["connectors"]}
    assert sorted(cons) == ["C1", "C2", "R1", "R2"]
    # Threads reach their pins without crossing: pin 1 sits nearer the thread on the lowest-numbered pad pin
    # (per the unit table's row_pin/col_pin) than the thread on the highest one.
    for c in doc["connectors"]:
        board = [u for u in units if int(u["board"]) == c["board"]]
        key = "row" if c["kind"] == "rows" else "col"
        axis = "x_mm" if c["kind"] == "rows" else "y_mm"
        pin_of = {int(u[key]): int(u[f"{key}_pin"]) for u in board}
        lo, hi = min(pin_of, key=pin_of.get), max(pin_of, key=pin_of.get)
        near = np.mean([u[axis] for u in board if int(u[key]) == lo])
        far = np.mean([u[axis] for u in board if int(u[key]) == hi])
        pin1 = c["pin1_x_mm"] if c["kind"] == "rows" else c["pin1_y_mm"]
        assert abs(pin1 - near) < abs(pin1 - far), c["name"]
        assert c["pin1_line"] == (f"{key} {lo}" if pin_of[lo] == 1 else "not connected")
    # two boards: every unit belongs to exactly one, and each board's frame is at most 16 x 16
    for b in (1, 2):
        mine = [u for u in units if int(u["board"]) == b]
        assert len(mine) == 12 * 16
        assert max(int(u["board_col"]) for u in mine) == 15
