"""``horizon-nav plan``: the JSON contract on a tiny region, the report, and the errors."""

from __future__ import annotations

import json
from pathlib import Path

import pytest

from horizon_nav.cli import main

REGION = ["25.46", "25.50", "30.46", "30.50"]


def test_plan_json_shape_and_report(gld100_path: Path, tmp_path: Path,
                                    capsys: pytest.CaptureFixture[str]) -> None:  # fmt: skip
    out = tmp_path / "plan.json"
    rc = main(["plan", "--dem", str(gld100_path), "--region", *REGION, "--step-m", "600",
               "--headings", "8", "--max-range-m", "40000", "--workers", "1", "--no-progress",
               "--json", str(out), "--report", str(tmp_path / "rep")])  # fmt: skip
    assert rc == 0
    d = json.loads(out.read_text())
    assert d["azimuths_deg"] == [0.0, 45.0, 90.0, 135.0, 180.0, 225.0, 270.0, 315.0]
    rows, cols = len(d["grid"]["lat_deg"]), len(d["grid"]["lon_deg"])
    assert rows * cols == len(d["sites"]) == 6
    for s in d["sites"]:
        assert {"lat_deg", "lon_deg", "best_azimuth_deg", "best_sigma_horizontal_m",
                "sigma_by_azimuth_m"} <= set(s)  # fmt: skip
        assert 25.46 <= s["lat_deg"] <= 25.50 and 30.46 <= s["lon_deg"] <= 30.50
        sig = s["sigma_by_azimuth_m"]
        assert len(sig) == 8
        finite = [v for v in sig if v is not None]
        assert finite and s["best_sigma_horizontal_m"] == min(finite)
        assert s["best_azimuth_deg"] == d["azimuths_deg"][sig.index(min(finite))]
    # row-major from the south-west corner
    assert d["sites"][1]["lon_deg"] > d["sites"][0]["lon_deg"]
    assert d["sites"][cols]["lat_deg"] > d["sites"][0]["lat_deg"]
    for name in ("summary.md", "best_sigma.png", "sigma_by_heading.png", "gain.png"):
        assert (tmp_path / "rep" / name).is_file()
    assert "best heading" in capsys.readouterr().out


def test_plan_errors_say_what_to_do(gld100_path: Path, tmp_path: Path,
                                    capsys: pytest.CaptureFixture[str]) -> None:  # fmt: skip
    base = ["plan", "--dem", str(gld100_path), "--json", str(tmp_path / "o.json"),
            "--no-progress", "--workers", "1"]  # fmt: skip
    assert main([*base, "--region", "40", "41", "30", "31"]) == 2
    err = capsys.readouterr().err
    assert "not inside the DEM" in err and "choose a region" in err
    assert main([*base, "--region", "24", "26", "29", "31", "--step-m", "100"]) == 2
    err = capsys.readouterr().err
    assert "sites" in err and "larger --step-m" in err
    assert main([*base, "--region", "26", "25", "30", "31"]) == 2
    assert "LATMIN < LATMAX" in capsys.readouterr().err
    bad = tmp_path / "corrupt.tif"
    bad.write_bytes(b"not a GeoTIFF at all" * 10)
    assert main(["plan", "--dem", str(bad), "--region", "25", "26", "30", "31", "--json",
                 str(tmp_path / "o.json"), "--no-progress"]) == 2  # fmt: skip
    assert "not a readable DEM" in capsys.readouterr().err
    assert main([*base[:2], str(tmp_path / "missing.tif"), *base[3:], "--region", *REGION]) == 2
    assert "DEM not found" in capsys.readouterr().err
    assert not (tmp_path / "o.json").exists()


def test_plan_help_shows_the_contract(capsys: pytest.CaptureFixture[str]) -> None:
    with pytest.raises(SystemExit):
        main(["plan", "--help"])
    out = capsys.readouterr().out
    assert "best_azimuth_deg" in out and "sigma_by_azimuth_m" in out and "--scheduler" in out
