"""Where every thread, film edge, tail and connector pin of a pad lies, in pad face coordinates.

Pad face coordinates are those of ``vitac_hw.pad.contact``: u along rows, v along columns, mm, origin at
the active-area centre. Driven (row) thread r lies at u_r and runs along v; sensed (column) thread c lies
at v_c and runs along u; unit (r, c) is where they cross. Column threads leave the pad at the row-0 edge
(u-, the finger base for the default mounting), row threads at the col-0 edge (v-). A pad split between
two boards along ``cols`` sends the second section's row threads out of the opposite edge (v+); split
along ``rows``, the second section's column threads leave at u+.

Which pad-connector pin carries which thread comes from ``vitac_hw.fab.cable`` (the board's pin map
through the cable); the connector's pins are laid out so that, running along the tail, threads reach
their pins without crossing: pin 1 is at the end of the bundle nearest the thread it carries.

Why a module of its own: templates, the order map and the instructions must agree on these positions
to the tenth of a millimetre, so they all read them from here.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np
from shapely.geometry import Polygon, box
from shapely.ops import unary_union

from vitac_hw.board.pinmap import PadConnector, load_connectors
from vitac_hw.fab.cable import TailWiring, tail_wiring
from vitac_hw.pad.design import AXES, PadDesign

CONNECTOR_END_MARGIN_MM = 1.0   # film beyond the outermost connector pin at the tail end


@dataclass(frozen=True)
class Tail:
    """One thread bundle leaving the film to a connector; thread ``lines[j]`` is on pad pin ``wiring.pad_pins[j]``."""

    section: int          # 0-based board index
    kind: str             # "rows" (driven) or "cols" (sensed)
    edge: str             # "u-", "u+", "v-" or "v+": the film edge it leaves from
    lines: range          # global thread indices of the bundle, ascending (section line j = lines[j])
    connector: str        # reference printed in the guide: R1, C1, R2, C2 ...
    polygon: Polygon      # trapezoid from the film edge to the connector, in (u, v)
    pin_uv: np.ndarray    # (pins, 2) position of every connector pin at the tail end, pin 1 first
    wiring: TailWiring    # pad pin, board pin and board net of each section line

    def pin_of(self, line: int) -> int:
        """Pad-connector pin of global thread ``line``."""
        return self.wiring.pad_pins[self.lines.index(line)]

    def line_at(self, pin: int) -> int | None:
        """Global thread on pad-connector pin ``pin``, None if the pin is not connected."""
        pads = self.wiring.pad_pins
        return self.lines[pads.index(pin)] if pin in pads else None

    @property
    def pin1_uv(self) -> tuple[float, float]:
        return float(self.pin_uv[0, 0]), float(self.pin_uv[0, 1])


def row_positions(d: PadDesign) -> np.ndarray:
    """u of each driven thread (mm)."""
    return (np.arange(d.rows) - (d.rows - 1) / 2) * d.pitch_mm


def col_positions(d: PadDesign) -> np.ndarray:
    """v of each sensed thread (mm)."""
    return (np.arange(d.cols) - (d.cols - 1) / 2) * d.pitch_mm


def handedness(d: PadDesign) -> int:
    """+1 if (u, v) seen from the contact side is a right-handed view (row axis x col axis = +z), else -1."""
    (ax, ay), (bx, by) = AXES[d.mounting.row_axis], AXES[d.mounting.col_axis]
    return 1 if ax * by - ay * bx > 0 else -1


def active_box(d: PadDesign, grow: float = 0.0) -> Polygon:
    a, b = d.active_size_mm
    return box(-a / 2 - grow, -b / 2 - grow, a / 2 + grow, b / 2 + grow)


def velostat_box(d: PadDesign) -> Polygon:
    return active_box(d, d.templates.velostat_overlap_mm)


def outline_box(d: PadDesign) -> Polygon:
    return active_box(d, d.margin_mm)


def _tail(d: PadDesign, section: int, kind: str, edge: str, lines: range,
          connectors: dict[str, PadConnector]) -> Tail:
    """Trapezoid from the bundle's width at the film edge to the connector's width at the tail end."""
    p = d.pitch_mm
    across = row_positions(d) if kind == "rows" else col_positions(d)
    lo, hi = across[lines[0]] - p / 2, across[lines[-1]] + p / 2
    mid = (lo + hi) / 2
    pins = d.connector.pins
    half_end = (pins - 1) * d.connector.pitch_mm / 2 + CONNECTOR_END_MARGIN_MM
    ou, ov = (s / 2 for s in d.outline_mm)
    sign = -1.0 if edge.endswith("-") else 1.0
    start = sign * (ov if edge[0] == "v" else ou)
    end = start + sign * d.tail_length_mm
    # (along-edge coordinate, out-of-edge coordinate) corners, then mapped to (u, v)
    corners = [(lo, start), (hi, start), (mid + half_end, end), (mid - half_end, end)]
    wiring = tail_wiring(kind, len(lines), pins, connectors)
    # pins run the same way as the threads they carry: pin 1 at the high end if pins count down with lines
    step = -1.0 if wiring.pad_pins[-1] < wiring.pad_pins[0] else 1.0
    pin_across = mid + step * (np.arange(pins) - (pins - 1) / 2) * d.connector.pitch_mm
    pin_out = np.full(pins, end - sign * CONNECTOR_END_MARGIN_MM)
    if edge[0] == "v":      # bundle of row threads: along-edge axis is u
        poly = Polygon(corners)
        pin_uv = np.column_stack([pin_across, pin_out])
    else:                   # bundle of column threads: along-edge axis is v
        poly = Polygon([(b, a) for a, b in corners])
        pin_uv = np.column_stack([pin_out, pin_across])
    name = f"{'R' if kind == 'rows' else 'C'}{section + 1}"
    return Tail(section, kind, edge, lines, name, poly, pin_uv, wiring)


def tails(d: PadDesign, connectors: dict[str, PadConnector] | None = None) -> list[Tail]:
    """Every tail, section by section, rows connector first; pins wired by ``connectors`` (default: the pin map)."""
    out = []
    split = d.readout.split
    connectors = connectors or load_connectors()
    for i, (rows, cols) in enumerate(d.sections()):
        second = i > 0
        row_edge = "v+" if (second and split == "cols") else "v-"
        col_edge = "u+" if (second and split == "rows") else "u-"
        out.append(_tail(d, i, "rows", row_edge, rows, connectors))
        out.append(_tail(d, i, "cols", col_edge, cols, connectors))
    return out


def film_polygon(d: PadDesign) -> Polygon:
    """Polyimide outline: the film rectangle with every tail attached."""
    return unary_union([outline_box(d), *(t.polygon for t in tails(d))])


def adhesive_polygon(d: PadDesign) -> Polygon:
    """468MP adhesive: the film outline shrunk by the inset, so no glue reaches the cut edge."""
    return film_polygon(d).buffer(-d.templates.adhesive_inset_mm, join_style="mitre")


def section_boundaries(d: PadDesign) -> list[tuple[str, float]]:
    """Where a split pad's lines are cut between sections: ("v", v) for a cols split, ("u", u) for rows."""
    out = []
    for rows, cols in d.sections()[1:]:
        if d.readout.split == "cols":
            out.append(("v", float(col_positions(d)[cols[0]] - d.pitch_mm / 2)))
        else:
            out.append(("u", float(row_positions(d)[rows[0]] - d.pitch_mm / 2)))
    return out
