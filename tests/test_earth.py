"""Earth end to end on real DEMs: rendered day (Sun + gravity) and night (stars through the
atmosphere) captures located on Big Tujunga (SRTM 30 m, UTM), and a day capture on
matplotlib's Jacksboro DEM (3", geographic)."""

from __future__ import annotations

import json
from pathlib import Path

import pytest

from horizon_nav.cli import main

TUJUNGA = "earth/srtm_bigtujunga30m_utm11.tif"


def _simulate_and_locate(dem: Path, tmp: Path, *args: str) -> dict:  # type: ignore[type-arg]
    out = tmp / "capture"
    assert main(["simulate", "--dem", str(dem), "--imu", "tactical", "--out", str(out),
                 "--body", "earth", *args]) == 0  # fmt: skip
    main(["locate", str(out), "--dem", str(dem), "--json", "--body", "earth"])
    result = json.loads((out / "result.json").read_text())
    bundle = json.loads((out / "bundle.json").read_text())
    return {"result": result, "bundle": bundle}


def test_a_day_capture_on_big_tujunga_locates_from_the_sun_and_gravity(
    tmp_path: Path, capsys: pytest.CaptureFixture[str]
) -> None:
    from conftest import require_data

    site = ["--lat", "34.32", "--lon", "-118.15", "--azimuth-deg", "0"]
    got = _simulate_and_locate(require_data(TUJUNGA), tmp_path, *site, "--utc", "2027-01-01T20:00Z")
    r = got["result"]
    assert got["bundle"]["attitude"]["source"] == "sun" and got["bundle"]["body"] == "earth"
    assert r["ok"], r["reason"]
    sun = r["stages"]["sun"]
    assert sun["sigma_arcsec"][2] > 5.0  # about the Sun line: gravity-limited, not the disc's
    # The horizon image faces north, away from the noon Sun: the turn between the two still
    # windows takes the accelerometer's bias out of "up" and the Sun line is fixed better.
    assert sun["gravity_from"].startswith("both still windows")
    assert sun["sigma_arcsec"][2] < 0.8 * sun["one_window_sigma_arcsec"][2]
    capsys.readouterr()
    main(["locate", str(tmp_path / "capture"), "--dem", str(require_data(TUJUNGA)), "--json"])
    err = json.loads(capsys.readouterr().out)["truth_error_m"]
    assert err["horizontal"] < 10.0 and abs(err["vertical"]) < 5.0
    # The user moves on as soon as the horizon image is taken: no second still window, so the
    # first alone, and the stage says why.
    import random
    import shutil

    moved = tmp_path / "moved"
    shutil.copytree(tmp_path / "capture", moved)
    t_hor = got["bundle"]["horizon"]["t_ns"]
    rnd = random.Random(0)
    lines = (moved / "imu.csv").read_text().splitlines()
    out = [lines[0]]
    for ln in lines[1:]:
        f = ln.split(",")
        if int(f[0]) > t_hor:  # 0.2 rad/s of shaking on every gyro axis
            f[1:4] = [f"{float(v) + rnd.gauss(0.0, 0.2):.9e}" for v in f[1:4]]
        out.append(",".join(f))
    (moved / "imu.csv").write_text("\n".join(out) + "\n")
    main(["locate", str(moved), "--dem", str(require_data(TUJUNGA)), "--json"])
    one = json.loads(capsys.readouterr().out)
    assert one["ok"], one["reason"]
    why = one["stages"]["sun"]["gravity_from"]
    assert why.startswith("one window: the device moved at the horizon image"), why
    assert one["stages"]["sun"]["sigma_arcsec"][2] > sun["sigma_arcsec"][2]


def test_a_night_capture_on_big_tujunga_locates_from_refracted_stars(tmp_path: Path) -> None:
    from conftest import require_data

    site = ["--lat", "34.32", "--lon", "-118.15", "--azimuth-deg", "0"]
    got = _simulate_and_locate(require_data(TUJUNGA), tmp_path, *site, "--utc", "2027-01-01T08:00Z")
    r = got["result"]
    assert got["bundle"]["attitude"]["source"] == "stars"
    assert r["ok"], r["reason"]
    assert r["stages"]["stars"]["refraction_corrected"]
    truth = json.loads((tmp_path / "capture" / "truth.json").read_text())
    import math

    import numpy as np

    from horizon_nav.core.frames import R_enu_from_body

    e = R_enu_from_body(math.radians(truth["lat_deg"]), math.radians(truth["lon_deg"])) @ (
        np.asarray(r["position_body_m"]) - np.asarray(truth["p_body_m"])
    )
    assert math.hypot(e[0], e[1]) < 5.0


def test_a_moon_body_on_an_earth_dem_is_refused(
    tmp_path: Path, capsys: pytest.CaptureFixture[str]
) -> None:
    from conftest import require_data

    code = main(["simulate", "--dem", str(require_data(TUJUNGA)), "--lat", "34.32", "--lon",
                 "-118.15", "--azimuth-deg", "0", "--body", "moon", "--out",
                 str(tmp_path / "x")])  # fmt: skip
    assert code == 2 and "is a earth DEM" in capsys.readouterr().err


def test_twilight_has_neither_stars_nor_sun(
    tmp_path: Path, capsys: pytest.CaptureFixture[str]
) -> None:
    from conftest import require_data

    code = main(["simulate", "--dem", str(require_data(TUJUNGA)), "--lat", "34.32", "--lon",
                 "-118.15", "--azimuth-deg", "0", "--attitude", "stars", "--utc",
                 "2027-01-02T01:30Z", "--out", str(tmp_path / "x")])  # fmt: skip
    assert code == 2 and "dark sky" in capsys.readouterr().err


def test_a_day_capture_on_the_jacksboro_dem(jacksboro_path: Path, tmp_path: Path) -> None:
    got = _simulate_and_locate(jacksboro_path, tmp_path, "--lat", "36.59", "--lon", "-84.25",
                               "--azimuth-deg", "350", "--utc", "2027-03-01T17:30Z")  # fmt: skip
    r = got["result"]
    assert r["ok"], r["reason"]
