"""`horizon-nav simulate` -> `horizon-nav locate`: the press-to-fix pipeline from images."""

from __future__ import annotations

import json
import shutil
from pathlib import Path

import numpy as np
import pytest

from horizon_nav.cli import main


@pytest.fixture(scope="module")
def capture(gld100_path: Path, tmp_path_factory: pytest.TempPathFactory) -> Path:
    out = tmp_path_factory.mktemp("cap") / "bundle"
    argv = ["simulate", "--dem", str(gld100_path), "--lat", "25.5", "--lon", "30.5",
            "--azimuth-deg", "200", "--imu", "tactical", "--seed", "3",
            "--out", str(out)]  # fmt: skip
    assert main(argv) == 0
    return out


def _locate(
    bundle: Path, dem: Path, capsys: pytest.CaptureFixture[str], *extra: str
) -> tuple[int, dict]:  # type: ignore[type-arg]
    code = main(["locate", str(bundle), "--dem", str(dem), "--prior-sigma-m", "300", "--json",
                 *extra])  # fmt: skip
    return code, json.loads(capsys.readouterr().out)


def test_locates_a_simulated_capture(capture: Path, gld100_path: Path, capsys) -> None:  # type: ignore[no-untyped-def]
    truth = json.loads((capture / "truth.json").read_text())
    assert truth["sun_elevation_deg"] > 3.0 and truth["stars_in_image"] > 20
    assert truth["stars_in_horizon_sky"] > 0  # stars above the skyline must not fool extraction
    code, res = _locate(capture, gld100_path, capsys)
    assert code == 0 and res["ok"], res["reason"]
    assert set(res["stages"]) == {"imu_calibration", "stars", "imu", "attitude_prior", "horizon",
                                  "solve", "imu_refinement"}  # fmt: skip
    assert res["stages"]["imu_calibration"]["applied"]  # the simulated device's sky session
    refined = res["stages"]["imu_refinement"]  # the press refines that session's calibration
    assert refined["accepted"] or "ambiguous" in refined["reason"], refined
    assert res["stages"]["stars"]["matched"] >= 10
    assert res["stages"]["horizon"]["points"] > 500
    assert res["truth_error_m"]["horizontal"] < 10.0, res["truth_error_m"]
    assert {"stars", "imu", "horizon", "solve", "total"} <= set(res["elapsed_s"])
    assert np.asarray(res["covariance_enu_m2"]).shape == (3, 3)
    assert json.loads((capture / "result.json").read_text())["ok"]


def test_a_stated_map_error_replaces_the_measured_one(capture: Path, gld100_path: Path,
                                                     tmp_path: Path, capsys) -> None:  # type: ignore[no-untyped-def]  # fmt: skip
    """--map-sigma-m: the map's height error as the user knows it. 0 (the map is the ground,
    as it is here) turns the DEM error model off: the claim shrinks and the fix stays right."""
    b = tmp_path / "b"
    shutil.copytree(capture, b)
    _, measured = _locate(b, gld100_path, capsys)
    code, ideal = _locate(b, gld100_path, capsys, "--map-sigma-m", "0")
    assert code == 0 and ideal["ok"], ideal["reason"]
    model = ideal["stages"]["solve"]["error_model"]["map_height"]
    assert model["sigma_m"] == 0.0 and "stated" in model["note"]
    assert measured["stages"]["solve"]["error_model"]["map_height"]["sigma_m"] > 1.0
    trace = [float(np.trace(np.asarray(r["covariance_enu_m2"])[:2, :2])) for r in (measured, ideal)]
    assert trace[1] < trace[0]
    assert ideal["truth_error_m"]["horizontal"] < 3.0 * np.sqrt(trace[1]) + 1.0
    assert main(["locate", str(b), "--dem", str(gld100_path), "--map-sigma-m", "-1"]) == 2
    assert "--map-sigma-m must be >= 0" in capsys.readouterr().err


def test_a_starless_image_is_a_clear_failure(capture: Path, gld100_path: Path, tmp_path: Path,
                                             capsys) -> None:  # type: ignore[no-untyped-def]  # fmt: skip
    import cv2

    b = tmp_path / "b"
    shutil.copytree(capture, b)
    cv2.imwrite(str(b / "star.png"), np.full((1024, 1024), 100, np.uint16))
    code, res = _locate(b, gld100_path, capsys)
    assert code == 1 and not res["ok"] and res["reason"].startswith("stars:")
    assert res["stages"]["stars"]["ok"] is False


def test_an_imu_dropout_is_a_clear_failure(capture: Path, gld100_path: Path, tmp_path: Path,
                                           capsys) -> None:  # type: ignore[no-untyped-def]  # fmt: skip
    b = tmp_path / "b"
    shutil.copytree(capture, b)
    lines = (b / "imu.csv").read_text().splitlines()
    keep = lines[:1] + lines[1:1000] + lines[1200:]  # 1 s of samples lost mid-slew
    (b / "imu.csv").write_text("\n".join(keep) + "\n")
    code, res = _locate(b, gld100_path, capsys)
    assert code == 1 and res["reason"].startswith("imu:") and "dropout" in res["reason"]
