"""The CLI contract of issue 2, run exactly as written, and its errors."""

from __future__ import annotations

import json
import subprocess
import sys
from pathlib import Path

import pytest

from horizon_nav.cli import main

POINT_KEYS = {"azimuth_deg", "elevation_deg", "range_m", "lat_deg", "lon_deg", "height_m"}


def _run_json(capsys: pytest.CaptureFixture[str], *args: str) -> dict:
    assert main(["horizon", *args, "--json"]) == 0
    out = capsys.readouterr().out
    return json.loads(out)


@pytest.mark.parametrize("method", ["sweep", "bisect"])
def test_contract_on_gld100(
    method: str, gld100_path: Path, capsys: pytest.CaptureFixture[str]
) -> None:
    doc = _run_json(
        capsys,
        "--dem",
        str(gld100_path),
        "--lat",
        "25.5",
        "--lon",
        "30.5",
        "--height-m",
        "1.7",
        "--azimuth-deg",
        "90",
        "--fov-deg",
        "30",
        "--points",
        "64",
        "--method",
        method,
    )
    assert doc["method"] == method and doc["elapsed_s"] > 0
    pts = doc["points"]
    assert len(pts) == 64 and set(pts[0]) >= POINT_KEYS
    az = [p["azimuth_deg"] for p in pts]
    assert az[0] == pytest.approx(75.0) and az[-1] == pytest.approx(105.0)
    assert all(p["elevation_deg"] is not None for p in pts)


def test_contract_matches_the_oracle(
    reference_horizons_path: Path, capsys: pytest.CaptureFixture[str]
) -> None:
    case = json.loads(reference_horizons_path.read_text())["cases"][5]  # Kepler
    dem = reference_horizons_path.parents[1] / case["dem"]
    for ref in case["points"][:3]:
        doc = _run_json(
            capsys,
            "--dem",
            str(dem),
            "--lat",
            str(case["lat_deg"]),
            "--lon",
            str(case["lon_deg"]),
            "--azimuth-deg",
            str(ref["azimuth_deg"]),
            "--points",
            "1",
        )
        p = doc["points"][0]
        assert p["elevation_deg"] == pytest.approx(ref["elevation_deg"], abs=0.01)
        assert p["range_m"] == pytest.approx(ref["range_m"], rel=0.05, abs=60)


@pytest.mark.usefixtures("builtin_cache")
def test_builtin_terrain_and_plot(tmp_path: Path, capsys: pytest.CaptureFixture[str]) -> None:
    plot = tmp_path / "h.png"
    assert (
        main(
            [
                "horizon",
                "--azimuth-deg",
                "0",
                "--fov-deg",
                "360",
                "--points",
                "90",
                "--plot",
                str(plot),
            ]
        )
        == 0
    )
    out = capsys.readouterr().out
    assert "built-in" in out and "elevation" in out
    assert plot.stat().st_size > 10_000


def test_summary_output_without_json(kepler_path: Path, capsys: pytest.CaptureFixture[str]) -> None:
    assert (
        main(
            [
                "horizon",
                "--dem",
                str(kepler_path),
                "--lat",
                "8.12",
                "--lon",
                "-38.01",
                "--azimuth-deg",
                "0",
                "--points",
                "16",
            ]
        )
        == 0
    )
    out = capsys.readouterr().out
    assert "kepler" in out and "points in" in out


@pytest.mark.parametrize(
    ("args", "message"),
    [
        (["--dem", "/no/such.tif", "--lat", "0", "--lon", "0"], "does not exist"),
        (["--lat", "40", "--lon", "30.5", "--dem", "GLD"], "outside"),
        (["--dem", "GLD"], "--lat and --lon are required"),
        (["--dem", "GLD", "--lat", "25.5", "--lon", "30.5", "--points", "0"], "--points"),
    ],
)
def test_errors_are_clear(
    args: list[str], message: str, gld100_path: Path, capsys: pytest.CaptureFixture[str]
) -> None:
    args = [str(gld100_path) if a == "GLD" else a for a in args]
    assert main(["horizon", "--azimuth-deg", "0", *args]) == 2
    err = capsys.readouterr().err
    assert "error:" in err and message in err


def test_console_script_help() -> None:
    out = subprocess.run(
        [sys.executable, "-m", "horizon_nav.cli", "horizon", "--help"],
        capture_output=True,
        text=True,
        check=True,
    ).stdout
    assert "--azimuth-deg" in out and "examples:" in out
