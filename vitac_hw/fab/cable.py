"""Which pad-connector pin carries each thread: the board's pin for that line, carried back through the cable.

The board side is one fact in the pin map (``kicad/pinmap.toml`` ``[connectors]``: ``line_pins[k]`` is
the board-connector pin of ROWk / COLk, checked against the schematic by ``vitac-hw board pinmap``).
The cable is the other: the guide specifies a type A FFC (exposed contacts on the same side at both
ends), laid flat from the pad connector to the board connector without a twist, and that joins pad pin n
to board pin n. A type B FFC (contacts on opposite sides) would join n to N+1-n and mirror every line;
the guide's meter step through the cable catches that before the pad is powered.

A section's line j (thread ``section_start + j``) is board line j, so a section with fewer lines than the
board has uses the first ``n`` entries of ``line_pins``; the remaining pins stay unconnected on the pad.
"""

from __future__ import annotations

from dataclasses import dataclass
from pathlib import Path

from vitac_hw.board.pinmap import PINMAP_PATH, PadConnector, load_connectors
from vitac_hw.errors import UserError

BOARD_CONNECTOR = {"rows": "ROWS", "cols": "COLS"}  # tail kind -> pin-map connector


@dataclass(frozen=True)
class Cable:
    """An FFC between two connectors with the same pin count; ``reverses`` says pin n meets pin N+1-n."""

    name: str
    description: str
    reverses: bool

    def other_end(self, pin: int, pins: int) -> int:
        """The pin at the far end of the conductor on ``pin`` (the same rule in both directions)."""
        return pins + 1 - pin if self.reverses else pin

    @property
    def rule(self) -> str:
        return "pad pin n -> board pin N+1-n" if self.reverses else "pad pin n -> board pin n"


CABLE = Cable("type A FFC", "a 0.5 mm pitch FFC with exposed contacts on the same side at both ends (type A), "
              "laid flat without a twist", reverses=False)


@dataclass(frozen=True)
class TailWiring:
    """How one thread bundle reaches the board: index j = the section's line j (= board line j)."""

    board: PadConnector          # the board connector it plugs into (J1 ROWS or J2 COLS)
    pad_pins: tuple[int, ...]    # pad-connector pin of line j
    board_pins: tuple[int, ...]  # board-connector pin of line j (= the pin map's line_pins[j])

    def board_net(self, j: int) -> str:
        return self.board.net(j)


def tail_wiring(kind: str, n_lines: int, pad_connector_pins: int,
                connectors: dict[str, PadConnector] | None = None,
                pinmap_path: Path = PINMAP_PATH, cable: Cable = CABLE) -> TailWiring:
    """The one derivation of the pad's pin order: board pin of each line (pin map) -> cable -> pad pin."""
    board = (connectors or load_connectors(pinmap_path))[BOARD_CONNECTOR[kind]]
    if pad_connector_pins != board.pins:
        raise UserError(f"connector.pins is {pad_connector_pins}, but the board's {board.name} connector "
                        f"{board.ref} has {board.pins}: the {cable.name} joins equal pin counts")
    if n_lines > len(board.line_pins):
        raise UserError(f"a section has {n_lines} {kind}, the board's {board.name} connector maps "
                        f"{len(board.line_pins)} lines")
    board_pins = board.line_pins[:n_lines]
    pad_pins = tuple(cable.other_end(p, board.pins) for p in board_pins)
    return TailWiring(board, pad_pins, board_pins)
