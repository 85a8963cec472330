"""Read a KiCad netlist (``kicad-cli sch export netlist``, kicadsexpr format) into plain data."""

from __future__ import annotations

from dataclasses import dataclass, field
from pathlib import Path

from vitac_hw.board import sexpr
from vitac_hw.errors import UserError


@dataclass(frozen=True)
class Node:
    ref: str
    pin: str
    function: str  # the symbol pin name, e.g. "D11" on the Nano or "SER" on a 74HC595


@dataclass
class Netlist:
    nets: dict[str, list[Node]] = field(default_factory=dict)
    values: dict[str, str] = field(default_factory=dict)  # ref -> value
    fields: dict[str, dict[str, str]] = field(default_factory=dict)  # ref -> {field: text}

    def net_of(self, ref: str, pin: str) -> str | None:
        """Name of the net on (ref, pin number), or None if the pin is on no net."""
        for name, nodes in self.nets.items():
            if any(n.ref == ref and n.pin == pin for n in nodes):
                return name
        return None

    def pin_named(self, ref: str, function: str) -> str | None:
        """Pin number of ``ref`` whose pin name is ``function`` (e.g. the Nano pin named "D11")."""
        for nodes in self.nets.values():
            for n in nodes:
                if n.ref == ref and (n.function == function or n.function.split("/")[0] == function):
                    return n.pin
        return None


def parse_netlist(text: str) -> Netlist:
    try:
        root = sexpr.parse(text)
    except ValueError as exc:
        raise UserError(f"netlist is not a KiCad s-expression: {exc}") from exc
    if not root or root[0] != "export":
        raise UserError("netlist is not a KiCad netlist (expected '(export ...)'; use kicadsexpr format)")
    out = Netlist()
    comps = sexpr.first(root, "components") or []
    for comp in sexpr.children(comps, "comp"):
        ref = sexpr.value(comp, "ref")
        out.values[ref] = sexpr.value(comp, "value")
        flds = sexpr.first(comp, "fields") or []
        out.fields[ref] = {sexpr.value(f, "name"): (f[2] if len(f) > 2 and isinstance(f[2], str) else "")
                           for f in sexpr.children(flds, "field")}
    for net in sexpr.children(sexpr.first(root, "nets") or [], "net"):
        nodes = [Node(sexpr.value(n, "ref"), sexpr.value(n, "pin"), sexpr.value(n, "pinfunction"))
                 for n in sexpr.children(net, "node")]
        out.nets[sexpr.value(net, "name")] = nodes
    return out


def load_netlist(path: Path) -> Netlist:
    try:
        return parse_netlist(Path(path).read_text())
    except OSError as exc:
        raise UserError(f"cannot read netlist {path}: {exc.strerror}") from exc
