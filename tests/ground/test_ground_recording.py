"""Capture bundles into a Rerun recording, read back with rerun's own reader."""

from __future__ import annotations

import json
from pathlib import Path
from typing import Any

import pytest

from horizon_nav.cli import main
from horizon_nav.core.bundle import read_bundle, write_result


@pytest.fixture(scope="module")
def solved_bundle(gld100_path: Path, tmp_path_factory: pytest.TempPathFactory) -> Path:
    out = tmp_path_factory.mktemp("ground") / "capture"
    assert main(["simulate", "--dem", str(gld100_path), "--lat", "25.5", "--lon", "30.5",
                 "--azimuth-deg", "282", "--imu", "tactical", "--out", str(out)]) == 0  # fmt: skip
    assert main(["locate", str(out), "--dem", str(gld100_path), "--json"]) in (0, 1)
    return out


def _entities(rrd: Path) -> dict[str, list[str]]:
    import rerun.chunk as rc

    seen: dict[str, list[str]] = {}
    for chunk in rc.RrdReader(str(rrd)).stream():
        batch = chunk.to_record_batch()
        seen.setdefault(str(chunk.entity_path), []).extend(batch.schema.names)
    return seen


def test_from_bundles_writes_terrain_fix_truth_camera_and_points(
    solved_bundle: Path, gld100_path: Path, tmp_path: Path, capsys: pytest.CaptureFixture[str]
) -> None:
    rrd = tmp_path / "ground.rrd"
    code = main(["ground", "--from-bundles", str(solved_bundle), "--dem", str(gld100_path),
                 "--record", str(rrd), "--json"])  # fmt: skip
    assert code == 0, capsys.readouterr().err
    assert rrd.stat().st_size > 10_000
    ents = _entities(rrd)
    assert "Mesh3D:vertex_positions" in ents["/terrain"]
    assert "Points3D:positions" in ents["/devices/sim/truth"]
    assert "EncodedImage:blob" in ents["/devices/sim/camera/image"]
    assert "Image:buffer" in ents["/map/terrain"] and "Transform3D:scale" in ents["/map/terrain"]
    assert "Points2D:positions" in ents["/map/devices/sim/truth"]
    assert "TextDocument:text" in ents["/alarms/status"]
    assert "Pinhole:image_from_camera" in ents["/devices/sim/camera/image"]
    assert "Points2D:positions" in ents["/devices/sim/camera/image/observed"]
    if read_bundle(solved_bundle).result["ok"]:
        assert "Ellipsoids3D:half_sizes" in ents["/devices/sim/fix/ellipsoid"]
        assert "LineStrips2D:strips" in ents["/map/devices/sim/sigma"]
        assert "Points2D:positions" in ents["/devices/sim/camera/image/predicted"]
    out = json.loads(capsys.readouterr().out.strip().splitlines()[-1])
    assert out["bundles"] == 1 and out["broken"] == []


def test_a_failed_fix_and_a_broken_bundle_are_reported_not_fatal(
    solved_bundle: Path, tmp_path: Path, capsys: pytest.CaptureFixture[str]
) -> None:
    import shutil

    root = tmp_path / "captures"
    root.mkdir()
    good = root / "a"
    shutil.copytree(solved_bundle, good)
    write_result(good, {"ok": False, "reason": "solve: test"})
    broken = root / "b"
    shutil.copytree(solved_bundle, broken)
    (broken / "star.png").write_bytes(b"not a png")
    rrd = tmp_path / "g.rrd"
    assert main(["ground", "--from-bundles", str(root), "--record", str(rrd), "--json"]) == 0
    out = json.loads(capsys.readouterr().out.strip().splitlines()[-1])
    assert out["bundles"] == 1 and len(out["broken"]) == 1 and "star.png" in out["broken"][0]
    assert "TextLog:text" in _entities(rrd)["/devices/sim/log"]


def test_nothing_readable_is_a_clear_error(
    tmp_path: Path, capsys: pytest.CaptureFixture[str]
) -> None:
    (tmp_path / "empty").mkdir()
    assert main(["ground", "--from-bundles", str(tmp_path / "empty"), "--record",
                 str(tmp_path / "x.rrd")]) == 2  # fmt: skip
    assert "no readable capture bundle" in capsys.readouterr().err


def test_the_planner_map_is_a_layer_of_the_scene(
    solved_bundle: Path, tmp_path: Path, capsys: pytest.CaptureFixture[str]
) -> None:
    plan = tmp_path / "plan.json"
    sites = [
        {"lat_deg": 25.5, "lon_deg": 30.5, "best_azimuth_deg": 90.0,
         "best_sigma_horizontal_m": 3.0, "sigma_by_azimuth_m": [3.0]},
        {"lat_deg": 25.51, "lon_deg": 30.5, "best_azimuth_deg": None,
         "best_sigma_horizontal_m": None, "sigma_by_azimuth_m": [None]},
    ]  # fmt: skip
    plan.write_text(json.dumps({"sites": sites}))
    rrd = tmp_path / "p.rrd"
    assert main(["ground", "--from-bundles", str(solved_bundle), "--plan", str(plan),
                 "--record", str(rrd), "--json"]) == 0  # fmt: skip
    assert json.loads(capsys.readouterr().out.strip().splitlines()[-1])["plan_sites"] == 2
    ents = _entities(rrd)
    assert "Points3D:positions" in ents["/plan/sites"]
    assert "Arrows3D:vectors" in ents["/plan/best_heading"]
    (tmp_path / "bad.json").write_text("{}")
    assert main(["ground", "--from-bundles", str(solved_bundle), "--plan",
                 str(tmp_path / "bad.json"), "--record", str(rrd)]) == 2  # fmt: skip
    assert "not a `horizon-nav plan` JSON" in capsys.readouterr().err


def _read(rrd: Path) -> dict[str, dict[str, list[Any]]]:
    """entity -> column -> values (every row, in file order)."""
    import rerun.chunk as rc

    out: dict[str, dict[str, list[Any]]] = {}
    for chunk in rc.RrdReader(str(rrd)).stream():
        batch = chunk.to_record_batch()
        cols = out.setdefault(str(chunk.entity_path), {})
        for name in batch.schema.names:
            if ":" in name:
                cols.setdefault(name, []).extend(batch.column(name).to_pylist())
    return out


def test_result_json_integrity_is_logged_with_its_level_hpl_and_circle(
    solved_bundle: Path, tmp_path: Path, capsys: pytest.CaptureFixture[str]
) -> None:
    import shutil

    import numpy as np

    res = read_bundle(solved_bundle).result
    assert res is not None
    root = tmp_path / "captures"
    root.mkdir()
    a, b = root / "a", root / "b"
    shutil.copytree(solved_bundle, a)
    shutil.copytree(solved_bundle, b)
    hyp = {"lat_deg": 25.5, "lon_deg": 30.5, "cost": 0.5, "covariance_enu_m2": None}
    base = {"hpl_m": 640.0, "integrity_risk": 1e-5, "test_statistic": 900.0, "threshold": 1000.0,
            "dof": 950}  # fmt: skip
    if res["ok"]:  # the simulated capture's fix, made ambiguous
        ambiguous = {**base, "status": "ambiguous", "reason": "2 valleys",
                     "hypotheses": [hyp, {**hyp, "lat_deg": 25.51}]}  # fmt: skip
        write_result(a, {**res, "integrity": ambiguous})
    write_result(b, {"ok": False, "reason": "solve: does not fit",
                     "integrity": {**base, "status": "fault", "hpl_m": None,
                                   "test_statistic": 5000.0, "reason": "press again",
                                   "hypotheses": []}})  # fmt: skip
    rrd = tmp_path / "g.rrd"
    assert main(["ground", "--from-bundles", str(root), "--record", str(rrd), "--json"]) == 0
    capsys.readouterr()
    seen = _read(rrd)
    log = seen["/devices/sim/log"]
    texts = [t for row in log["TextLog:text"] for t in row]
    entries = list(zip(texts, [v for row in log["TextLog:level"] for v in row], strict=True))
    assert any(lvl == "ERROR" and "integrity: fault" in t and "press again" in t
               for t, lvl in entries)  # fmt: skip
    if res["ok"]:
        assert any(lvl == "WARN" and "integrity: ambiguous, HPL 640.0 m" in t for t, lvl in entries)
        assert seen["/devices/sim/hpl_m"]["Scalars:scalars"] == [[640.0]]
        ring = np.asarray(seen["/devices/sim/fix/hpl"]["LineStrips3D:strips"][0][0])
        centre = np.asarray(seen["/devices/sim/fix"]["Points3D:positions"][0][0])
        assert np.allclose(np.hypot(*(ring - centre)[:, :2].T), 640.0, rtol=1e-5)
        assert len(seen["/devices/sim/fix/hypotheses"]["Points3D:positions"][0]) == 1
