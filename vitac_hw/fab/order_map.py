"""The unit order map: which (row, col) of a frame sits where on the finger, and which connector pin
carries each thread.

Written three ways from ``vitac_hw.pad.geometry`` (the positions pose and policy use): a figure seen
from the contact side for the bench, and JSON and CSV for scripts. Frames are row-major, so a unit's
flat index is ``row * cols + col``; on a pad read by two boards each board's frame holds its own
section, and ``board_row``/``board_col`` say where the unit sits in that board's frame.
``row_pin``/``col_pin`` are pad-connector pins, ``row_board_pin``/``col_board_pin`` the board-connector
pins they reach through the cable the JSON's ``cable`` names (``vitac_hw.fab.cable``).
"""

from __future__ import annotations

import csv
import json
from pathlib import Path

import numpy as np
from matplotlib.figure import Figure
from matplotlib.patches import Polygon as PolygonPatch
from matplotlib.patches import Rectangle

from vitac_hw.board.pinmap import PadConnector
from vitac_hw.fab.cable import CABLE
from vitac_hw.fab.layout import Tail, film_polygon, section_boundaries, tails
from vitac_hw.pad.design import AXES, PadDesign
from vitac_hw.pad.geometry import pad_geometry

FRAME_NOTE = ("finger frame: origin at the finger base on its contact face, +x toward the fingertip, +z the "
              "outward normal (toward the object), y = z cross x. Seen from the contact side, +x points right "
              "and +y up.")
CSV_FIELDS = ["row", "col", "index", "x_mm", "y_mm", "board", "board_row", "board_col",
              "row_connector", "row_pin", "row_board_pin", "col_connector", "col_pin", "col_board_pin"]
Connectors = dict[str, PadConnector] | None


def to_finger_xy(d: PadDesign, uv: np.ndarray) -> np.ndarray:
    """Pad face coordinates (u, v) -> finger-frame (x, y): the inverse of ``PadGeometry.face_coords``."""
    uv = np.atleast_2d(np.asarray(uv, float))
    row_dir, col_dir = np.array(AXES[d.mounting.row_axis]), np.array(AXES[d.mounting.col_axis])
    return np.asarray(d.mounting.center_mm) + uv[:, :1] * row_dir + uv[:, 1:2] * col_dir


def _pin1_line(t: Tail) -> str:
    line = t.line_at(1)
    return "not connected" if line is None else f"{t.kind[:-1]} {line}"


def unit_table(d: PadDesign, connectors: Connectors = None) -> list[dict]:
    """One record per unit, row-major like frames."""
    xy = pad_geometry(d).grid_xy()
    t = tails(d, connectors)
    out = []
    for b, (rows, cols) in enumerate(d.sections()):
        rt = next(x for x in t if x.section == b and x.kind == "rows")
        ct = next(x for x in t if x.section == b and x.kind == "cols")
        for r in rows:
            for c in cols:
                out.append({"row": r, "col": c, "index": r * d.cols + c,
                            "x_mm": round(float(xy[r, c, 0]), 4), "y_mm": round(float(xy[r, c, 1]), 4),
                            "board": b + 1, "board_row": r - rows[0], "board_col": c - cols[0],
                            "row_connector": rt.connector, "row_pin": rt.pin_of(r),
                            "row_board_pin": rt.wiring.board_pins[r - rows[0]],
                            "col_connector": ct.connector, "col_pin": ct.pin_of(c),
                            "col_board_pin": ct.wiring.board_pins[c - cols[0]]})
    return sorted(out, key=lambda u: u["index"])


def connector_table(d: PadDesign, connectors: Connectors = None) -> list[dict]:
    """Each connector: its board, which threads it carries on which pins, the board connector and pin each
    thread reaches through the cable, and where its pin 1 is on the finger."""
    out = []
    for t in tails(d, connectors):
        pin1 = to_finger_xy(d, np.array(t.pin1_uv))[0]
        w = t.wiring
        out.append({"name": t.connector, "board": t.section + 1, "kind": t.kind,
                    "role": "driven (74HC595)" if t.kind == "rows" else "sensed (CD74HC4067)",
                    "part": d.connector.part, "pins": d.connector.pins, "pins_used": len(t.lines),
                    "first_line": t.lines[0], "last_line": t.lines[-1], "pin1_line": _pin1_line(t),
                    "board_connector": w.board.ref, "board_connector_name": w.board.name,
                    "wiring": [{"line": line, "board_line": j, "pad_pin": w.pad_pins[j], "board_pin": w.board_pins[j],
                                "board_net": w.board_net(j)} for j, line in enumerate(t.lines)],
                    "pin1_x_mm": round(float(pin1[0]), 3), "pin1_y_mm": round(float(pin1[1]), 3)})
    return out


def order_map(d: PadDesign, connectors: Connectors = None) -> dict:
    """The whole map as a JSON-ready document."""
    return {"schema": 1, "design": d.name, "rows": d.rows, "cols": d.cols, "pitch_mm": d.pitch_mm,
            "boards": d.readout.boards, "frame": FRAME_NOTE, "index": "row-major: index = row * cols + col",
            "cable": {"name": CABLE.name, "description": CABLE.description, "reverses": CABLE.reverses,
                      "rule": CABLE.rule},
            "units": unit_table(d, connectors), "connectors": connector_table(d, connectors)}


def write_order_map(d: PadDesign, out_dir: Path, connectors: Connectors = None) -> list[Path]:
    """order-map.json, order-map.csv and the order-map.png figure; pins wired by ``connectors`` (default: the
    pin map)."""
    out_dir.mkdir(parents=True, exist_ok=True)
    doc = order_map(d, connectors)
    js, cs, png = out_dir / "order-map.json", out_dir / "order-map.csv", out_dir / "order-map.png"
    js.write_text(json.dumps(doc, indent=1) + "\n", encoding="utf-8")
    with cs.open("w", newline="", encoding="utf-8") as f:
        w = csv.DictWriter(f, fieldnames=CSV_FIELDS)
        w.writeheader()
        w.writerows(doc["units"])
    plot_order_map(d, png, doc["units"], doc["connectors"])
    return [js, cs, png]


def plot_order_map(d: PadDesign, path: Path, units: list[dict], cons: list[dict], dpi: int = 130) -> None:
    """The map (``unit_table``, ``connector_table``) as seen from the contact side: cells labelled with their
    index, row and column numbers on the edges, unit (0, 0) highlighted, each connector's pin 1 marked with
    the thread it carries."""
    p = d.pitch_mm
    film = to_finger_xy(d, np.array(film_polygon(d).exterior.coords))
    x0, y0 = film.min(axis=0) - 6
    x1, y1 = film.max(axis=0) + 6
    scale = 7.5 / max(x1 - x0, y1 - y0)
    fig = Figure(figsize=((x1 - x0) * scale + 1.2, (y1 - y0) * scale + 1.0), dpi=dpi)
    ax = fig.subplots()
    ax.add_patch(PolygonPatch(film, closed=True, fc="#f6d28b", ec="#b07b1c", lw=0.8, label="polyimide film"))
    cell_font = max(2.5, min(8.0, p * scale * 72 / 2.3))  # a 3-digit index fits its cell
    for u in units:
        cx, cy = u["x_mm"], u["y_mm"]
        first = u["row"] == 0 and u["col"] == 0
        ax.add_patch(Rectangle((cx - p / 2, cy - p / 2), p, p, fc="#d62728" if first else
                               ("#cfe3f5" if (u["row"] + u["col"]) % 2 else "#e9f2fb"), ec="#6b8fb3", lw=0.3))
        ax.text(cx, cy, str(u["index"]), ha="center", va="center", fontsize=cell_font,
                color="white" if first else "#1a3550")
    xy = pad_geometry(d).grid_xy()
    row_dir, col_dir = np.array(AXES[d.mounting.row_axis]), np.array(AXES[d.mounting.col_axis])
    for r in range(d.rows):
        at = xy[r, 0] - col_dir * 0.9 * p
        ax.text(*at, f"r{r}", ha="center", va="center", fontsize=cell_font, color="#444")
    for c in range(d.cols):
        at = xy[0, c] - row_dir * 0.9 * p
        ax.text(*at, f"c{c}", ha="center", va="center", fontsize=cell_font, color="#444", rotation=90)
    for con in cons:
        ax.plot(con["pin1_x_mm"], con["pin1_y_mm"], marker="^", color="black", ms=5)
        nearest = min(con["wiring"], key=lambda w: w["pad_pin"])   # the used pin nearest pin 1
        at_pin = f"pin 1 = {con['pin1_line']}" if nearest["pad_pin"] == 1 else \
            f"pin 1 n.c., pin {nearest['pad_pin']} = {con['kind'][:-1]} {nearest['line']}"
        ax.annotate(f"{con['name']} {at_pin} (to board {con['board']} {con['board_connector']})",
                    (con["pin1_x_mm"], con["pin1_y_mm"]),
                    textcoords="offset points", xytext=(4, 4), fontsize=6.5)
    ax.annotate("", xy=xy[min(3, d.rows - 1), 0] - col_dir * 2.2 * p, xytext=xy[0, 0] - col_dir * 2.2 * p,
                arrowprops={"arrowstyle": "->", "color": "#d62728"})
    ax.annotate("", xy=xy[0, min(3, d.cols - 1)] - row_dir * 2.2 * p, xytext=xy[0, 0] - row_dir * 2.2 * p,
                arrowprops={"arrowstyle": "->", "color": "#1f77b4"})
    hu, hv = (s / 2 for s in d.outline_mm)
    for axis, at in section_boundaries(d):
        ends = np.array([[at, -hv], [at, hv]] if axis == "u" else [[-hu, at], [hu, at]])
        line = to_finger_xy(d, ends)
        ax.plot(line[:, 0], line[:, 1], "k--", lw=1.0)
        ax.annotate("board 1 | board 2", line.mean(axis=0), fontsize=7, ha="center", va="bottom")
    ax.set_xlim(x0, x1)
    ax.set_ylim(y0, y1)
    ax.set_aspect("equal")
    ax.set_xlabel("x (mm) toward the fingertip")
    ax.set_ylabel("y (mm)")
    ax.set_title(f"{d.name} unit order, seen from the contact side\n"
                 f"cell = frame index (row * {d.cols} + col); red = unit (0, 0); red arrow +row, blue arrow +col",
                 fontsize=8)
    ax.tick_params(labelsize=7)
    fig.tight_layout()
    fig.savefig(path)
