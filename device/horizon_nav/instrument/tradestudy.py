"""The paper's hardware trade study (its Tables 3-7) as data: ``hw/tradestudy/*.csv``.

``cameras.csv`` (Table 3), ``lenses.csv`` (Table 4), ``compute.csv`` (Tables 5-7 and the
SpaceCube Mini-Z table printed after Table 7). The paper's values are kept as printed; columns
the calculator needs beyond them (sensor geometry, QE, noise, lens transmission) say where they
come from in ``geometry_source`` / ``notes``. Units are in the column names.
"""

from __future__ import annotations

import csv
import math
from dataclasses import dataclass
from pathlib import Path
from typing import Final

from horizon_nav.instrument.optics import Lens, Optics, Sensor
from horizon_nav.instrument.paths import HwDataError, hw_dir

DEFAULT_SENSOR: Final = "rpi_hq"
DEFAULT_LENS: Final = "fujinon_hf12.5ha_1b"

CAMERA_COLUMNS: Final = (
    "name",
    "manufacturer",
    "model",
    "paper_table",
    "sensor_type",
    "resolution_mp",
    "interface",
    "pixel_um",
    "cost_usd",
    "width_px",
    "height_px",
    "mono",
    "qe",
    "read_noise_e",
    "dark_e_per_s",
    "geometry_source",
    "notes",
)
LENS_COLUMNS: Final = (
    "name",
    "manufacturer",
    "model",
    "paper_table",
    "focal_mm",
    "f_number",
    "mount",
    "image_format_in",
    "image_circle_mm",
    "transmission",
    "notes",
)
COMPUTE_COLUMNS: Final = (
    "name",
    "paper_table",
    "cpu",
    "ram",
    "ram_gb_max",
    "gpu",
    "storage",
    "power_w_min",
    "power_w_max",
    "cost_usd_min",
    "cost_usd_max",
    "camera_interface",
    "notes",
)


def read_table(path: Path, columns: tuple[str, ...]) -> list[dict[str, str]]:
    """Rows of a CSV whose header must be exactly ``columns``."""
    if not path.is_file():
        raise HwDataError(f"{path} not found; the trade-study data live in hw/tradestudy/")
    with path.open(newline="", encoding="utf-8") as fh:
        reader = csv.DictReader(fh)
        header = tuple(reader.fieldnames or ())
        if header != columns:
            raise HwDataError(f"{path}: header {list(header)} != expected {list(columns)}")
        rows = [dict(r) for r in reader]
    names = [r["name"] for r in rows]
    if len(set(names)) != len(names) or not all(names):
        raise HwDataError(f"{path}: names must be unique and non-empty, got {names}")
    return rows


def _num(row: dict[str, str], key: str, path: str) -> float:
    try:
        value = float(row[key])
    except ValueError:
        raise HwDataError(f"{path}: {row['name']}: {key}={row[key]!r} is not a number") from None
    if not math.isfinite(value):
        raise HwDataError(f"{path}: {row['name']}: {key} must be finite")
    return value


def _opt(row: dict[str, str], key: str, path: str) -> float | None:
    return None if row[key].strip() == "" else _num(row, key, path)


@dataclass(frozen=True)
class CameraRow:
    sensor: Sensor
    manufacturer: str
    model: str
    paper_table: str
    resolution_mp: float
    interface: str
    cost_usd: float
    mono: bool
    notes: str


@dataclass(frozen=True)
class LensRow:
    lens: Lens
    manufacturer: str
    model: str
    paper_table: str
    mount: str
    notes: str


@dataclass(frozen=True)
class ComputeRow:
    name: str
    paper_table: str
    cpu: str
    ram: str
    ram_gb_max: float
    gpu: str
    storage: str
    power_w_min: float
    power_w_max: float
    cost_usd_min: float | None
    cost_usd_max: float | None
    camera_interface: str
    notes: str


def load_cameras(root: Path | None = None) -> list[CameraRow]:
    path = (root or hw_dir()) / "tradestudy" / "cameras.csv"
    out = []
    for r in read_table(path, CAMERA_COLUMNS):
        p = str(path)
        sensor = Sensor(
            name=r["name"],
            width_px=int(_num(r, "width_px", p)),
            height_px=int(_num(r, "height_px", p)),
            pixel_um=_num(r, "pixel_um", p),
            qe=_num(r, "qe", p),
            read_noise_e=_num(r, "read_noise_e", p),
            dark_e_per_s=_num(r, "dark_e_per_s", p),
            model=r["model"],
        )
        mono = r["mono"].strip().lower()
        if mono not in ("true", "false"):
            raise HwDataError(f"{p}: {r['name']}: mono must be true or false")
        out.append(
            CameraRow(
                sensor=sensor,
                manufacturer=r["manufacturer"],
                model=r["model"],
                paper_table=r["paper_table"],
                resolution_mp=_num(r, "resolution_mp", p),
                interface=r["interface"],
                cost_usd=_num(r, "cost_usd", p),
                mono=mono == "true",
                notes=r["notes"],
            )
        )
    return out


def load_lenses(root: Path | None = None) -> list[LensRow]:
    path = (root or hw_dir()) / "tradestudy" / "lenses.csv"
    out = []
    for r in read_table(path, LENS_COLUMNS):
        p = str(path)
        lens = Lens(
            name=r["name"],
            focal_mm=_num(r, "focal_mm", p),
            f_number=_num(r, "f_number", p),
            transmission=_num(r, "transmission", p),
            image_circle_mm=_num(r, "image_circle_mm", p),
            model=r["model"],
        )
        out.append(
            LensRow(
                lens=lens,
                manufacturer=r["manufacturer"],
                model=r["model"],
                paper_table=r["paper_table"],
                mount=r["mount"],
                notes=r["notes"],
            )
        )
    return out


def load_compute(root: Path | None = None) -> list[ComputeRow]:
    path = (root or hw_dir()) / "tradestudy" / "compute.csv"
    p = str(path)
    return [
        ComputeRow(
            name=r["name"],
            paper_table=r["paper_table"],
            cpu=r["cpu"],
            ram=r["ram"],
            ram_gb_max=_num(r, "ram_gb_max", p),
            gpu=r["gpu"],
            storage=r["storage"],
            power_w_min=_num(r, "power_w_min", p),
            power_w_max=_num(r, "power_w_max", p),
            cost_usd_min=_opt(r, "cost_usd_min", p),
            cost_usd_max=_opt(r, "cost_usd_max", p),
            camera_interface=r["camera_interface"],
            notes=r["notes"],
        )
        for r in read_table(path, COMPUTE_COLUMNS)
    ]


def _pick(kind: str, name: str, known: dict[str, str]) -> str:
    """Resolve ``name`` (a CSV name or a model, case-insensitive) or list the known names."""
    key = name.strip().lower()
    for n, model in known.items():
        if key in (n.lower(), model.lower()):
            return n
    listing = ", ".join(f"{n} ({m})" for n, m in known.items())
    raise HwDataError(f"unknown {kind} {name!r}; known: {listing}")


def find_sensor(name: str = DEFAULT_SENSOR, root: Path | None = None) -> Sensor:
    rows = {c.sensor.name: c for c in load_cameras(root)}
    return rows[_pick("sensor", name, {n: c.model for n, c in rows.items()})].sensor


def find_lens(name: str = DEFAULT_LENS, root: Path | None = None) -> Lens:
    rows = {r.lens.name: r for r in load_lenses(root)}
    return rows[_pick("lens", name, {n: r.model for n, r in rows.items()})].lens


def default_optics(root: Path | None = None) -> Optics:
    """The paper's pick: the Raspberry Pi HQ camera behind the Fujinon HF12.5HA-1B."""
    return Optics(find_sensor(DEFAULT_SENSOR, root), find_lens(DEFAULT_LENS, root))


def rank_compute(rows: list[ComputeRow], *, min_ram_gb: float = 2.0) -> list[ComputeRow]:
    """The boards that can hold a DEM window (``ram_gb_max >= min_ram_gb``; the batch's GLD100
    window takes about 0.5 GB resident) and have a published cost, by peak power then cost: the
    paper's criteria for a handheld prototype. The others follow in CSV order."""
    fit = [r for r in rows if r.ram_gb_max >= min_ram_gb and r.cost_usd_max is not None]
    fit.sort(key=lambda r: (r.power_w_max, r.cost_usd_max or 0.0))
    return fit + [r for r in rows if r not in fit]
