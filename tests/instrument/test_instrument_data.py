"""The hw/ data: BOM (complete rows, the total), the trade-study CSVs (the paper's rows)."""

from __future__ import annotations

import math
import shutil
from pathlib import Path

import pytest

from horizon_nav.instrument import bom
from horizon_nav.instrument import tradestudy as ts
from horizon_nav.instrument.paths import HW_ENV, HwDataError, hw_dir

ROOT = Path(__file__).resolve().parents[2]


def test_hw_dir_is_the_checkout_and_env_overrides(
    monkeypatch: pytest.MonkeyPatch, tmp_path: Path
) -> None:
    assert hw_dir() == ROOT / "hw"
    copy = tmp_path / "hw"
    shutil.copytree(ROOT / "hw", copy)
    monkeypatch.setenv(HW_ENV, str(copy))
    assert hw_dir() == copy
    monkeypatch.setenv(HW_ENV, str(tmp_path / "nowhere"))
    with pytest.raises(HwDataError, match=r"bom\.csv"):
        hw_dir()


def test_bom_complete_and_total_matches() -> None:
    b = bom.load()
    bom.validate(b)
    assert len(b.lines) >= 20
    for line in b.lines:
        assert line.part and line.manufacturer and line.mpn and line.source
        assert line.quantity >= 1 and line.unit_cost_usd > 0
    assert b.stated_total_usd == pytest.approx(
        math.fsum(x.quantity * x.unit_cost_usd for x in b.lines), abs=0.005
    )
    mpns = {x.mpn for x in b.lines}
    for must in ("CM4104032", "SC0261", "HF12.5HA-1B", "ICM-42688-P"):
        assert must in mpns


def test_bom_errors_and_write_total(tmp_path: Path) -> None:
    src = (ROOT / "hw" / "bom.csv").read_text(encoding="utf-8")
    p = tmp_path / "bom.csv"
    lines = src.splitlines()
    lines[-1] = lines[-1].replace(lines[-1].split(",")[4], "1.00", 1)
    p.write_text("\n".join(lines) + "\n", encoding="utf-8")
    with pytest.raises(HwDataError, match="--write-total"):
        bom.validate(bom.load(p))
    fixed = bom.write_total(p)
    bom.validate(fixed)
    assert fixed.total_usd == bom.load().total_usd
    assert p.read_text(encoding="utf-8").splitlines()[:-1] == src.splitlines()[:-1]
    bad = src.replace("CM4104032", "", 1)
    p.write_text(bad, encoding="utf-8")
    with pytest.raises(HwDataError, match="mpn is empty"):
        bom.load(p)


def test_tradestudy_has_the_papers_rows() -> None:
    cams = {c.sensor.name: c for c in ts.load_cameras()}
    assert (cams["rpi_hq"].sensor.pixel_um, cams["rpi_hq"].cost_usd) == (1.55, 50.0)
    assert cams["rpi_hq"].resolution_mp == 12.3 and cams["rpi_hq"].interface == "CSI-2"
    assert (cams["ids_ui3180cp"].sensor.pixel_um, cams["ids_ui3180cp"].cost_usd) == (4.88, 1200)
    assert (cams["ximea_mq013mg_e2"].sensor.pixel_um, cams["ximea_mq013mg_e2"].cost_usd) == (
        3.45,
        150,
    )
    assert all(c.paper_table == "3" for c in cams.values())
    lenses = {r.lens.name: r.lens for r in ts.load_lenses()}
    assert sorted((x.focal_mm, x.f_number) for x in lenses.values()) == [(12.5, 1.6), (35.0, 1.6)]
    boards = {b.name: b for b in ts.load_compute()}
    assert set(boards) == {"jetson_nano", "rpi_cm4", "pc104", "spacecube_mini_z"}
    cm4 = boards["rpi_cm4"]
    assert (cm4.power_w_min, cm4.power_w_max, cm4.cost_usd_min, cm4.cost_usd_max) == (3, 7, 35, 80)
    assert boards["jetson_nano"].cost_usd_max == 250 and boards["pc104"].power_w_max == 47
    assert boards["spacecube_mini_z"].cost_usd_max is None  # unpublished
    assert ts.rank_compute(list(boards.values()))[0].name == "rpi_cm4"  # the paper's pick


def test_csv_headers_carry_units() -> None:
    for name in ("cameras", "lenses", "compute"):
        header = (ROOT / "hw" / "tradestudy" / f"{name}.csv").read_text().splitlines()[0]
        assert any(u in header for u in ("_um", "_mm", "_w_", "_usd"))


def test_unknown_names_list_the_known_ones() -> None:
    with pytest.raises(HwDataError, match=r"known: rpi_hq \(HQ Camera"):
        ts.find_sensor("imx999")
    with pytest.raises(HwDataError, match="fujinon_hf35ha_1b"):
        ts.find_lens("50mm")
    assert ts.find_lens("Fujinon HF35HA-1B").focal_mm == 35.0  # by model name too
