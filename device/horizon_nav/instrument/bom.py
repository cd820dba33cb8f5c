"""The handheld's bill of materials, ``hw/bom.csv``: load, validate, total.

Columns: ``part, manufacturer, mpn, quantity, unit_cost_usd, source, notes``. Every row but
the last needs a part, manufacturer, MPN (``TBC ...`` while a part is not chosen yet: counted
by `Bom.tbc`), a positive integer quantity, a non-negative cost and a source (distributor).
The last row is ``TOTAL``: its ``unit_cost_usd`` is the sum of quantity x unit cost of the rows
above, checked by `validate` and rewritten by `write_total`. Prices are estimates dated
`PRICE_DATE` (USD, single units unless the notes say otherwise).
"""

from __future__ import annotations

import csv
import io
import math
from dataclasses import dataclass
from pathlib import Path
from typing import Final

from horizon_nav.instrument.paths import HwDataError, hw_dir

COLUMNS: Final = ("part", "manufacturer", "mpn", "quantity", "unit_cost_usd", "source", "notes")
PRICE_DATE: Final = "2026-12"
TOTAL_TOLERANCE_USD: Final = 0.005


@dataclass(frozen=True)
class BomLine:
    part: str
    manufacturer: str
    mpn: str
    quantity: int
    unit_cost_usd: float
    source: str
    notes: str

    @property
    def extended_usd(self) -> float:
        return self.quantity * self.unit_cost_usd


@dataclass(frozen=True)
class Bom:
    lines: tuple[BomLine, ...]
    stated_total_usd: float
    path: Path

    @property
    def total_usd(self) -> float:
        """The computed total (rounded to cents)."""
        return round(math.fsum(x.extended_usd for x in self.lines), 2)

    @property
    def tbc(self) -> list[BomLine]:
        """Lines whose part is not chosen yet (MPN starting with ``TBC``)."""
        return [x for x in self.lines if x.mpn.upper().startswith("TBC")]


def default_path() -> Path:
    return hw_dir() / "bom.csv"


def _line(row: dict[str, str], n: int, path: Path) -> BomLine:
    where = f"{path}: row {n} ({row.get('part') or '?'})"
    for key in ("part", "manufacturer", "mpn", "source"):
        if not (row.get(key) or "").strip():
            raise HwDataError(f"{where}: {key} is empty; every BOM row needs it")
    try:
        qty = int(row["quantity"])
        cost = float(row["unit_cost_usd"])
    except ValueError:
        raise HwDataError(
            f"{where}: quantity {row['quantity']!r} must be an integer and unit_cost_usd "
            f"{row['unit_cost_usd']!r} a number"
        ) from None
    if qty < 1 or not math.isfinite(cost) or cost < 0:
        raise HwDataError(f"{where}: quantity must be >= 1 and unit_cost_usd >= 0")
    return BomLine(
        part=row["part"].strip(),
        manufacturer=row["manufacturer"].strip(),
        mpn=row["mpn"].strip(),
        quantity=qty,
        unit_cost_usd=cost,
        source=row["source"].strip(),
        notes=(row.get("notes") or "").strip(),
    )


def load(path: Path | None = None) -> Bom:
    """Read and check the rows (not the total: `validate`)."""
    p = default_path() if path is None else Path(path)
    if not p.is_file():
        raise HwDataError(f"BOM {p} not found")
    with p.open(newline="", encoding="utf-8") as fh:
        reader = csv.DictReader(fh)
        if tuple(reader.fieldnames or ()) != COLUMNS:
            raise HwDataError(f"{p}: header {reader.fieldnames} != expected {list(COLUMNS)}")
        rows = list(reader)
    if not rows or rows[-1]["part"].strip().upper() != "TOTAL":
        raise HwDataError(
            f"{p}: the last row must be TOTAL (run `horizon-nav hw bom --write-total`)"
        )
    try:
        stated = float(rows[-1]["unit_cost_usd"])
    except ValueError:
        raise HwDataError(f"{p}: the TOTAL row's unit_cost_usd is not a number") from None
    lines = tuple(_line(r, i + 2, p) for i, r in enumerate(rows[:-1]))
    if not lines:
        raise HwDataError(f"{p}: no parts above the TOTAL row")
    return Bom(lines=lines, stated_total_usd=stated, path=p)


def validate(bom: Bom) -> None:
    """Raise `HwDataError` unless the TOTAL row equals the computed total."""
    if abs(bom.stated_total_usd - bom.total_usd) > TOTAL_TOLERANCE_USD:
        raise HwDataError(
            f"{bom.path}: TOTAL row says {bom.stated_total_usd:.2f} USD but the rows sum to "
            f"{bom.total_usd:.2f} USD; run `horizon-nav hw bom --write-total`"
        )


def write_total(path: Path | None = None) -> Bom:
    """Rewrite the TOTAL row with the computed total; the other rows are kept byte for byte."""
    bom = load(path)
    text = bom.path.read_text(encoding="utf-8")
    head, sep, _ = text.rstrip("\n").rpartition("\n")
    buf = io.StringIO()
    csv.writer(buf, lineterminator="\n").writerow(
        [
            "TOTAL",
            "",
            "",
            1,
            f"{bom.total_usd:.2f}",
            "computed",
            "sum of quantity x unit cost of the rows above; "
            "`horizon-nav hw bom --write-total` updates it",
        ]
    )
    bom.path.write_text(head + sep + buf.getvalue(), encoding="utf-8")
    return load(bom.path)
