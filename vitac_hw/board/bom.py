"""Bill of materials for one board: KiCad's grouped BOM plus quantities and cost per line.

The schematic is the source of every number: each symbol carries MPN, Manufacturer,
UnitCost (USD, approximate single-quantity distributor price) and BOMQty (units of that
MPN per reference: the Nano socket is two 1x15 headers). The Arduino Nano itself is not a
BOM line: the board only carries its socket, as in the paper's "$20 without the Arduino".
"""

from __future__ import annotations

import csv
import io
import tempfile
from dataclasses import dataclass
from pathlib import Path

from vitac_hw.board import kicad
from vitac_hw.errors import UserError

FIELDS = ["Reference", "Value", "Footprint", "Manufacturer", "MPN", "${QUANTITY}", "BOMQty", "UnitCost"]
COLUMNS = ["References", "Qty", "Manufacturer", "MPN", "Value", "Footprint", "Unit cost USD", "Line cost USD"]


@dataclass(frozen=True)
class BomLine:
    references: str
    qty: int
    manufacturer: str
    mpn: str
    value: str
    footprint: str
    unit_cost_usd: float

    @property
    def line_cost_usd(self) -> float:
        return round(self.qty * self.unit_cost_usd, 4)


def parse_kicad_bom(text: str) -> list[BomLine]:
    """Lines of ``kicad-cli sch export bom`` output made with :data:`FIELDS`; missing MPN or cost is an error."""
    lines = []
    for row in csv.DictReader(io.StringIO(text)):
        ref = row["Reference"]
        if not row.get("MPN") or not row.get("UnitCost"):
            raise UserError(f"BOM: {ref} has no MPN or UnitCost field in the schematic")
        try:
            qty = int(row["QUANTITY"]) * int(row.get("BOMQty") or 1)
            cost = float(row["UnitCost"])
        except ValueError as exc:
            raise UserError(f"BOM: {ref} has a non-numeric quantity or cost ({exc})") from exc
        lines.append(BomLine(ref, qty, row["Manufacturer"], row["MPN"], row["Value"],
                             row["Footprint"].split(":")[-1], cost))
    return lines


def build_bom(project: kicad.Project) -> list[BomLine]:
    with tempfile.TemporaryDirectory() as tmp:
        out = Path(tmp) / "bom.csv"
        proc = kicad.run("sch", "export", "bom", "--fields", ",".join(FIELDS), "--group-by", "MPN",
                         "-o", str(out), str(project.sch))
        if not out.exists():
            raise UserError(f"kicad-cli could not export the BOM: {proc.stderr.strip() or proc.returncode}")
        return parse_kicad_bom(out.read_text())


def total_cost(lines: list[BomLine]) -> float:
    return round(sum(line.line_cost_usd for line in lines), 2)


def write_bom_csv(lines: list[BomLine], path: Path) -> Path:
    with open(path, "w", newline="") as fh:
        writer = csv.writer(fh)
        writer.writerow(COLUMNS)
        for ln in lines:
            writer.writerow([ln.references, ln.qty, ln.manufacturer, ln.mpn, ln.value, ln.footprint,
                             f"{ln.unit_cost_usd:.2f}", f"{ln.line_cost_usd:.2f}"])
        writer.writerow(["TOTAL (one board, without the Arduino Nano)", "", "", "", "", "", "",
                         f"{total_cost(lines):.2f}"])
    return path
