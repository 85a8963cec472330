"""The reading board's parts and placement, from the KiCad project, for the BOM and the assembly guide.

Sources, in order: a BOM / position CSV already exported under the KiCad folder (``*bom*.csv``,
``*pos*.csv``), else an export by ``kicad-cli`` from the project's ``.kicad_sch`` / ``.kicad_pcb``. When
neither exists yet, the guide prints a placeholder and fills itself the next time it is built.
"""

from __future__ import annotations

import csv
import re
import shutil
import subprocess
import tomllib
from dataclasses import dataclass
from pathlib import Path

from vitac_hw.pad.design import REPO_ROOT

KICAD_DIR = REPO_ROOT / "kicad"
PRICE_FILE = REPO_ROOT / "fabrication" / "bom" / "board-parts.toml"
KICAD_CLI_TIMEOUT_S = 120


@dataclass(frozen=True)
class BoardPart:
    """One BOM line: identical parts grouped by value and footprint."""

    refs: tuple[str, ...]
    value: str
    footprint: str
    qty: int
    dnp: bool = False
    price: float | None = None      # per part, USD; None when no price rule matches
    note: str = ""


@dataclass(frozen=True)
class Placement:
    ref: str
    value: str
    package: str
    x_mm: float
    y_mm: float
    rot_deg: float
    side: str


@dataclass(frozen=True)
class BoardSources:
    """Where the board BOM and placement came from; ``None`` means not available yet (and why)."""

    bom: Path | None
    pos: Path | None
    note: str


def _first(root: Path, patterns: tuple[str, ...], skip: Path | None) -> Path | None:
    for pattern in patterns:
        for p in sorted(root.rglob(pattern)):
            if p.is_file() and not (skip and skip in p.parents):
                return p
    return None


def _kicad_cli(args: list[str]) -> str | None:
    """Run kicad-cli; return an error message, or None on success."""
    try:
        res = subprocess.run(["kicad-cli", *args], capture_output=True, text=True, timeout=KICAD_CLI_TIMEOUT_S)
    except (OSError, subprocess.TimeoutExpired) as exc:
        return f"kicad-cli failed: {exc}"
    if res.returncode != 0:
        return f"kicad-cli {args[0]} {args[1]} failed: {(res.stderr or res.stdout).strip().splitlines()[-1:]}"
    return None


def locate_board_files(kicad_dir: Path, work_dir: Path) -> BoardSources:
    """Find or export the board BOM and position files; exports go to ``work_dir``."""
    if not kicad_dir.is_dir():
        return BoardSources(None, None, f"no KiCad folder at {kicad_dir}")
    bom = _first(kicad_dir, ("*bom*.csv", "*BOM*.csv"), work_dir)
    pos = _first(kicad_dir, ("*pos*.csv", "*-pos.csv"), work_dir)
    notes = []
    if bom is None or pos is None:
        sch = _first(kicad_dir, ("*.kicad_sch",), work_dir)
        pcb = _first(kicad_dir, ("*.kicad_pcb",), work_dir)
        if shutil.which("kicad-cli") is None:
            notes.append("kicad-cli not installed (scripts/setup.sh installs KiCad 9)")
        else:
            work_dir.mkdir(parents=True, exist_ok=True)
            if bom is None and sch is not None:
                out = work_dir / "board-bom.csv"
                err = _kicad_cli(["sch", "export", "bom", "--group-by", "Value,Footprint", "--ref-range-delimiter",
                                  "", "-o", str(out), str(sch)])
                bom = out if err is None else None
                notes.append(err or f"BOM exported by kicad-cli from {sch.name}")
            if pos is None and pcb is not None:
                out = work_dir / "board-pos.csv"
                err = _kicad_cli(["pcb", "export", "pos", "--format", "csv", "--units", "mm", "--side", "both",
                                  "-o", str(out), str(pcb)])
                pos = out if err is None else None
                notes.append(err or f"placement exported by kicad-cli from {pcb.name}")
        if sch is None and bom is None:
            notes.append(f"no schematic or BOM under {kicad_dir} yet")
    return BoardSources(bom, pos, "; ".join(notes) or "exported files found in the KiCad folder")


def _column(row: dict, *names: str) -> str:
    for n in names:
        if n in row and row[n] is not None:
            return row[n].strip()
    return ""


def read_kicad_bom(path: Path) -> list[BoardPart]:
    """Parse a kicad-cli BOM CSV (columns Refs, Value, Footprint, Qty, DNP; common aliases accepted)."""
    parts = []
    with path.open(newline="", encoding="utf-8-sig") as f:
        for row in csv.DictReader(f):
            refs = tuple(r for r in re.split(r"[,\s]+", _column(row, "Refs", "Reference", "References",
                                                                  "Designator", "Ref")) if r)
            if not refs:
                continue
            qty_text = _column(row, "Qty", "Quantity", "${QUANTITY}")
            qty = int(qty_text) if qty_text.isdigit() else len(refs)
            dnp = _column(row, "DNP", "${DNP}").upper() in {"DNP", "YES", "TRUE", "1", "X"}
            parts.append(BoardPart(refs, _column(row, "Value", "Val"), _column(row, "Footprint", "Package"), qty,
                                   dnp))
    return parts


def read_kicad_pos(path: Path) -> list[Placement]:
    """Parse a kicad-cli position CSV (Ref, Val, Package, PosX, PosY, Rot, Side; mm)."""
    out = []
    with path.open(newline="", encoding="utf-8-sig") as f:
        for row in csv.DictReader(f):
            try:
                out.append(Placement(row["Ref"], row.get("Val", ""), row.get("Package", ""), float(row["PosX"]),
                                     float(row["PosY"]), float(row.get("Rot") or 0.0), row.get("Side", "top")))
            except (KeyError, ValueError):
                continue
    return out


def price_parts(parts: list[BoardPart], price_file: Path = PRICE_FILE) -> tuple[list[BoardPart], dict]:
    """Attach a unit price to each part from the price rules; returns the parts and the price file's extras."""
    rules = tomllib.loads(price_file.read_text(encoding="utf-8"))
    priced = []
    for p in parts:
        key = f"{p.value} {p.footprint}"
        rule = next((r for r in rules.get("part", []) if re.search(r["match"], key, re.IGNORECASE)), None)
        priced.append(BoardPart(p.refs, p.value, p.footprint, p.qty, p.dnp,
                                None if rule is None else float(rule["price"]), "" if rule is None else
                                rule.get("note", "")))
    return priced, {"pcb_price": float(rules.get("pcb_price", 0.0)), "extra": rules.get("extra", {})}


def board_cost(parts: list[BoardPart], pcb_price: float) -> tuple[float, list[str]]:
    """Cost of one board's parts plus its bare PCB, and the references that have no price."""
    total = pcb_price
    unpriced = []
    for p in parts:
        if p.dnp:
            continue
        if p.price is None:
            unpriced += list(p.refs)
        else:
            total += p.price * p.qty
    return round(total, 2), unpriced


_PITCH = re.compile(r"P(\d+(?:\.\d+)?)mm")
_ORDER = [("R", "small passives first, while the board lies flat"), ("C", "small passives first"),
          ("L", "small passives first"), ("D", "LEDs and diodes: check polarity"),
          ("U", "ICs, finest pitch first while there is room for the iron; check pin 1"),
          ("Q", "transistors"), ("J", "FFC connectors: fragile latches, keep flux out of them"),
          ("SW", "switches"), ("A", "the Nano socket headers last: tallest parts")]


def _prefix(ref: str) -> str:
    m = re.match(r"[A-Za-z]+", ref)
    return m.group(0).upper() if m else ref


def solder_order(parts: list[BoardPart]) -> list[tuple[int, BoardPart, str]]:
    """Steps (number, part group, why) in a sensible hand-soldering order: low and fine parts first."""
    rank = {p: i for i, (p, _) in enumerate(_ORDER)}
    why = dict(_ORDER)

    def key(part: BoardPart) -> tuple:
        pre = _prefix(part.refs[0])
        m = _PITCH.search(part.footprint)
        pitch = float(m.group(1)) if m else 99.0
        return (rank.get(pre, len(_ORDER) - 1.5), pitch, part.refs[0])

    ordered = sorted((p for p in parts if not p.dnp), key=key)
    return [(i + 1, p, why.get(_prefix(p.refs[0]), "remaining parts")) for i, p in enumerate(ordered)]


def plot_placement(placements: list[Placement], path: Path) -> None:
    """Top view of where each reference goes (KiCad coordinates, y flipped to match the PCB view)."""
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    fig, ax = plt.subplots(figsize=(6.5, 6), dpi=110)
    for side, color in (("top", "#1f77b4"), ("bottom", "#d62728")):
        pts = [p for p in placements if p.side.lower().startswith(side[:3])]
        if not pts:
            continue
        ax.scatter([p.x_mm for p in pts], [-p.y_mm for p in pts], s=18, color=color, label=side)
        for p in pts:
            ax.annotate(p.ref, (p.x_mm, -p.y_mm), textcoords="offset points", xytext=(3, 3), fontsize=7)
    ax.set_aspect("equal")
    ax.set_xlabel("x (mm)")
    ax.set_ylabel("y (mm, up as in the PCB editor)")
    ax.set_title("Reading board: part placement (from the KiCad position file)", fontsize=9)
    ax.legend(fontsize=7)
    fig.tight_layout()
    fig.savefig(path)
    plt.close(fig)
