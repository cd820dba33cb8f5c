"""`horizon-nav field-report` on bundles written directly (tiny images, hand-made result.json,
gnss.json with known offsets), so the statistics are exact: CEP50/CEP95 are numpy's
percentiles of the errors put in, the vertical median likewise; failed, no_truth and
unreadable bundles are listed; the DEM gives range and relief; the CLI's errors say what to do.
"""

from __future__ import annotations

import json
import math
from pathlib import Path

import numpy as np
import pytest

from horizon_nav.cli import main
from horizon_nav.core.bodies import EARTH
from horizon_nav.core.bundle import BundleInfo, Exposure, Prior, write_bundle, write_result
from horizon_nav.core.camera import CameraModel
from horizon_nav.core.frames import (
    R_cam_from_enu,
    R_enu_from_body,
    R_enu_from_body_radial,
    body_to_geodetic,
    geodetic_to_body,
)
from horizon_nav.core.imu import ImuSamples
from horizon_nav.field.analyse import FieldOptions, NoBundles, NoTruth, field_report

T0 = 1_790_000_000_000_000_000
S = 1_000_000_000
# a tiny camera with a 30 deg field of view: the images are never looked at
F = 16.0 / math.tan(math.radians(15.0))
CAM = CameraModel(width_px=32, height_px=24, fx_px=F, fy_px=F, cx_px=15.5, cy_px=11.5)
SITE = (34.29, -118.20, 900.0)


def _p(lat: float, lon: float, h: float) -> np.ndarray:
    return geodetic_to_body(math.radians(lat), math.radians(lon), h, EARTH)


def make_bundle(
    root: Path,
    k: int,
    *,
    truth: tuple[float, float, float] = SITE,
    error_enu_m: tuple[float, float, float] | None = (0.0, 0.0, 0.0),
    gnss: str = "good",
    azimuth_deg: float = 200.0,
    reason: str = "horizon: no horizon in the image",
) -> Path:
    """Bundle k at ``truth``: its fix ``error_enu_m`` off (ENU at the truth, up the ellipsoid
    normal; None: a failed fix; no result.json with ``gnss="unsolved"``-style flags below),
    gnss.json with fixes exactly at the truth (``good``), none (``none``), or quality 0
    (``nofix``)."""
    t_star = T0 + k * 60 * S
    t_h = t_star + 9 * S
    lat, lon, h = truth
    info = BundleInfo(
        bundle_id=f"f-{k:03d}", device_id="field", software_version="0.test",
        created_t_ns=t_h, body="earth", camera=CAM, R_imu_from_cam=np.eye(3),
        star=Exposure("star.png", t_star, 0.2), horizon=Exposure("horizon.png", t_h, 0.01),
        imu_file="imu.csv", imu_sensor="test", prior=Prior(lat, lon, None, 300.0),
    )  # fmt: skip
    img = np.zeros((24, 32), dtype=np.uint16)
    t = t_star - 2 * S + np.arange(20) * S // 2
    imu = ImuSamples.from_arrays(t, np.zeros((20, 3)), np.tile([0.0, 0.0, 9.8], (20, 1)))
    fixes = [{"t_ns": int(ts), "lat_deg": lat, "lon_deg": lon, "height_m": h,
              "quality": 0 if gnss == "nofix" else 1, "hdop": 0.8, "satellites": 10}
             for ts in range(t_star - 3 * S, t_h + 2 * S, S)]  # fmt: skip
    g = None if gnss in ("none",) else {"receiver": "test", "fixes": fixes}
    path = write_bundle(root / f"b{k:03d}", info, star=img, horizon=img, imu=imu, gnss=g)
    if error_enu_m is None:
        write_result(path, {"ok": False, "reason": reason, "lat_deg": None, "lon_deg": None,
                            "height_m": None, "position_body_m": None,
                            "covariance_enu_m2": None, "stages": {}})  # fmt: skip
        return path
    p_truth = _p(lat, lon, h)
    p_fix = p_truth + np.asarray(error_enu_m) @ R_enu_from_body(math.radians(lat),
                                                                 math.radians(lon))  # fmt: skip
    la, lo, hh = body_to_geodetic(p_fix, EARTH)
    R = R_cam_from_enu(math.radians(azimuth_deg), 0.0) @ R_enu_from_body_radial(p_fix)
    u = np.linspace(1.0, 30.0, 12)
    write_result(path, {
        "ok": True, "reason": None, "lat_deg": math.degrees(float(la)),
        "lon_deg": math.degrees(float(lo)), "height_m": float(hh),
        "position_body_m": p_fix.tolist(), "covariance_enu_m2": np.diag([25.0, 25.0, 4.0]).tolist(),
        "stages": {}, "R_cam_from_body": R.tolist(),
        "horizon_points": {"observed_uv_px": np.stack([u, np.full(12, 11.5)], 1).tolist()},
    })  # fmt: skip
    return path


def errors_for(n: int, seed: int = 1) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    rng = np.random.default_rng(seed)
    horizontal = rng.uniform(0.5, 40.0, n)
    bearing = rng.uniform(0, 2 * np.pi, n)
    vertical = rng.normal(3.0, 5.0, n)
    return horizontal, bearing, vertical


def test_statistics_are_the_percentiles_of_the_errors_put_in(tmp_path: Path) -> None:
    hz, bearing, vert = errors_for(20)
    for k in range(20):
        e = (hz[k] * math.sin(bearing[k]), hz[k] * math.cos(bearing[k]), vert[k])
        make_bundle(tmp_path / "day1", k, error_enu_m=e)
    rep = field_report([tmp_path])
    assert rep["counts"] == {"bundles": 20, "readable": 20, "scored": 20, "failed": 0,
                             "no_truth": 0, "unreadable": 0}  # fmt: skip
    got = np.array([f["error_horizontal_m"] for f in rep["fixes"]])
    np.testing.assert_allclose(got, hz, atol=1e-6)  # sorted by time = by k
    np.testing.assert_allclose([f["error_vertical_m"] for f in rep["fixes"]], vert, atol=1e-6)
    assert rep["cep50_m"] == pytest.approx(np.percentile(hz, 50), abs=1e-6)
    assert rep["cep95_m"] == pytest.approx(np.percentile(hz, 95), abs=1e-6)
    assert rep["median_vertical_m"] == pytest.approx(np.median(vert), abs=1e-6)
    assert rep["median_abs_vertical_m"] == pytest.approx(np.median(np.abs(vert)), abs=1e-6)
    f0 = rep["fixes"][0]
    np.testing.assert_allclose(
        f0["error_enu_m"],
        [hz[0] * math.sin(bearing[0]), hz[0] * math.cos(bearing[0]), vert[0]],
        atol=1e-6,
    )
    assert f0["truth"]["n_fixes"] == 14 and f0["truth"]["method"] == "median"
    assert f0["sigma_horizontal_m"] == pytest.approx(math.sqrt(50.0))
    assert f0["nees_horizontal"] == pytest.approx(hz[0] ** 2 / 25.0, rel=1e-3)
    assert f0["range_to_horizon_m"] is None and f0["relief_m"] is None
    assert any("no --dem" in n for n in rep["notes"])
    json.dumps(rep, allow_nan=False)  # strict JSON


def test_up_is_the_ellipsoid_normal_not_the_radial(tmp_path: Path) -> None:
    # 100 m straight up the WGS84 normal at 34 N: along the radial that would be 0.33 m off
    make_bundle(tmp_path, 0, error_enu_m=(0.0, 0.0, 100.0))
    (f,) = field_report([tmp_path])["fixes"]
    assert f["error_horizontal_m"] < 1e-6 and f["error_vertical_m"] == pytest.approx(100.0)


def test_vertical_datum_and_antenna_offsets(tmp_path: Path) -> None:
    make_bundle(tmp_path, 0, error_enu_m=(3.0, 4.0, 35.0))  # a fix on an EGM96 DEM
    o = FieldOptions(dem_geoid_offset_m=-35.0, antenna_above_camera_m=0.5)  # the override
    rep = field_report([tmp_path], options=o)
    (f,) = rep["fixes"]
    assert f["error_horizontal_m"] == pytest.approx(5.0, abs=1e-6)
    assert f["error_vertical_m"] == pytest.approx(0.5, abs=1e-6)
    assert rep["config"]["dem_geoid_offset_source"] == "explicit"
    assert any("--dem-geoid-offset-m -35" in n for n in rep["notes"])
    # by default nothing is added: the DEM loader put the DEM (so the fix) on the ellipsoid
    rep = field_report([tmp_path], options=FieldOptions(antenna_above_camera_m=0.5))
    assert rep["fixes"][0]["error_vertical_m"] == pytest.approx(35.5, abs=1e-6)
    cfg = rep["config"]
    assert cfg["dem_geoid_offset_m"] == 0.0 and cfg["dem_geoid_offset_source"] == "loader"
    assert cfg["dem_vertical_datum"] is None  # no --dem


def test_failed_unsolved_no_truth_and_unreadable_are_listed(tmp_path: Path) -> None:
    for k in range(5):
        make_bundle(tmp_path, k, error_enu_m=(float(k), 0.0, 0.0))
    make_bundle(tmp_path, 5, error_enu_m=None, reason="stars: too few stars (3)")
    unsolved = make_bundle(tmp_path, 6)
    (unsolved / "result.json").unlink()
    make_bundle(tmp_path, 7, gnss="none")
    make_bundle(tmp_path, 8, gnss="nofix", error_enu_m=None)
    broken = make_bundle(tmp_path, 9)
    (broken / "bundle.json").write_text("{")
    (tmp_path / ".b010.partial").mkdir()  # an interrupted write: skipped
    rep = field_report([tmp_path])
    c = rep["counts"]
    assert (c["bundles"], c["readable"], c["scored"]) == (10, 9, 5)
    assert {x["bundle"]: x["reason"] for x in rep["failed"]} == {
        "f-005": "stars: too few stars (3)",
        "f-006": "not solved (no result.json): run horizon-nav locate on it",
        "f-008": "horizon: no horizon in the image",
    }
    no_truth = {x["bundle"]: x["reason"] for x in rep["no_truth"]}
    assert set(no_truth) == {"f-007", "f-008"}
    assert "no gnss.json" in no_truth["f-007"] and "quality >= 1" in no_truth["f-008"]
    assert len(rep["unreadable"]) == 1 and "bundle.json" in rep["unreadable"][0]["reason"]
    assert rep["cep50_m"] == pytest.approx(np.percentile([0, 1, 2, 3, 4], 50))


def test_nearest_truth_takes_the_fix_nearest_the_horizon_image(tmp_path: Path) -> None:
    p = make_bundle(tmp_path, 0)
    g = json.loads((p / "gnss.json").read_text())
    t_h = json.loads((p / "bundle.json").read_text())["horizon"]["t_ns"]
    for f in g["fixes"]:  # the receiver walks north 1 m per second
        f["lat_deg"] += (f["t_ns"] - t_h) / S / 111_000.0
    (p / "gnss.json").write_text(json.dumps(g))
    (f_near,) = field_report([tmp_path], options=FieldOptions(truth_method="nearest"))["fixes"]
    assert f_near["truth"]["dt_s"] == 0.0 and f_near["truth"]["n_fixes"] == 1
    assert f_near["error_horizontal_m"] < 0.01
    (f_med,) = field_report([tmp_path])["fixes"]
    assert f_med["truth"]["spread_m"] > 5.0  # the walk shows in the spread


def test_a_device_clock_off_gnss_time_is_reported(tmp_path: Path) -> None:
    p = make_bundle(tmp_path, 0, error_enu_m=(1.0, 0.0, 0.0))
    g = json.loads((p / "gnss.json").read_text())
    for f in g["fixes"]:
        f["received_t_ns"] = f["t_ns"] + 5 * S + 200_000_000  # 5 s slow + 0.2 s latency
    (p / "gnss.json").write_text(json.dumps(g))
    rep = field_report([tmp_path])
    assert rep["fixes"][0]["truth"]["receive_lag_s"] == pytest.approx(5.2)
    assert any("device clock is off" in n for n in rep["notes"])


def test_no_bundles_and_no_truth_are_errors_that_say_what_to_do(tmp_path: Path) -> None:
    (tmp_path / "empty").mkdir()
    with pytest.raises(NoBundles, match="no capture bundle"):
        field_report([tmp_path / "empty"])
    make_bundle(tmp_path / "old", 0, gnss="none")
    with pytest.raises(NoTruth, match='backend = "nmea"'):
        field_report([tmp_path / "old"])


def test_cli_writes_the_json_and_the_report(tmp_path: Path, capsys: pytest.CaptureFixture[str]
                                            ) -> None:  # fmt: skip
    hz, bearing, vert = errors_for(8, seed=3)
    for k in range(8):
        make_bundle(
            tmp_path / "b",
            k,
            error_enu_m=(hz[k] * math.sin(bearing[k]), hz[k] * math.cos(bearing[k]), vert[k]),
        )
    make_bundle(tmp_path / "b", 8, error_enu_m=None)
    out, rep_dir = tmp_path / "field.json", tmp_path / "report"
    assert main(["field-report", str(tmp_path / "b"), "--json", str(out),
                 "--report", str(rep_dir)]) == 0  # fmt: skip
    rep = json.loads(out.read_text())
    assert rep["cep95_m"] == pytest.approx(np.percentile(hz, 95), abs=1e-6)
    assert len(rep["failed"]) == 1
    for name in ("fixes_map.png", "error_cdf.png", "report.md"):
        assert (rep_dir / name).stat().st_size > 1000 or name == "report.md"
    assert not (rep_dir / "error_vs_range.png").exists()  # needs --dem
    md = (rep_dir / "report.md").read_text()
    assert "CEP95" in md and "No `--dem`" in md and "f-008" in md
    assert "CEP50" in capsys.readouterr().out
    # the errors: nothing there, and bundles without truth
    (tmp_path / "none").mkdir()
    assert main(["field-report", str(tmp_path / "none"), "--json", str(out),
                 "--report", str(rep_dir)]) == 2  # fmt: skip
    assert "no capture bundle" in capsys.readouterr().err
    make_bundle(tmp_path / "old", 0, gnss="none")
    assert main(["field-report", str(tmp_path / "old"), "--json", str(out),
                 "--report", str(rep_dir)]) == 2  # fmt: skip
    assert 'gnss] backend = "nmea"' in capsys.readouterr().err


def test_help_shows_the_json_shape() -> None:
    from horizon_nav.cli import build_parser

    sub = build_parser()._subparsers._group_actions[0].choices["field-report"]  # type: ignore[union-attr]
    text = sub.format_help()
    assert '"cep50_m"' in text and "example" in text and "--dem-geoid-offset-m" in text


def test_with_the_dem_range_and_relief_come_from_the_terrain(
    tmp_path: Path, tujunga_path: Path
) -> None:
    from horizon_nav.core.dem import load_site_terrain
    from horizon_nav.core.horizon.predict import (
        HorizonOptions,
        horizon_profile,
        observer_above_ground,
    )
    from horizon_nav.core.raytrace import terrain_heights

    sites = [(34.29, -118.20), (34.32, -118.15), (34.27, -118.25)]
    for k, (lat, lon) in enumerate(sites):
        make_bundle(tmp_path / "b", k, truth=(lat, lon, 900.0), error_enu_m=(5.0, -2.0, 1.0),
                    azimuth_deg=200.0)  # fmt: skip
    out, rep_dir = tmp_path / "f.json", tmp_path / "rep"
    assert main(["field-report", str(tmp_path / "b"), "--dem", str(tujunga_path),
                 "--json", str(out), "--report", str(rep_dir)]) == 0  # fmt: skip
    rep = json.loads(out.read_text())
    terrain = load_site_terrain([tujunga_path], lat_deg=34.29, lon_deg=-118.2, radius_m=30_000)
    for f, (lat, lon) in zip(rep["fixes"], sites, strict=True):
        assert f["error_horizontal_m"] == pytest.approx(math.hypot(5, 2), abs=1e-6)
        # range: the horizon seen from the truth across the image's 30 deg around azimuth 200
        obs = observer_above_ground(terrain, math.radians(lat), math.radians(lon))
        az = np.radians(np.linspace(186.0, 214.0, 29))
        prof = horizon_profile(terrain, obs, az, HorizonOptions(method="sweep"))
        r = prof.range_m[prof.ok]
        assert r.min() <= f["range_to_horizon_m"] <= r.max()
        assert f["range_to_horizon_m"] == pytest.approx(np.median(r), rel=0.35)
        lo_az, hi_az = f["azimuth_span_deg"]
        assert 184.0 < lo_az < 188.0 and 212.0 < hi_az < 216.0
        # relief: p95 - p5 of the heights within 5 km, sampled independently here
        rng = np.random.default_rng(k)
        rad = 5000.0 * np.sqrt(rng.uniform(0, 1, 4000))
        th = rng.uniform(0, 2 * np.pi, 4000)
        la = math.radians(lat) + rad * np.cos(th) / EARTH.mean_radius_m
        lo = math.radians(lon) + rad * np.sin(th) / (EARTH.mean_radius_m * math.cos(la[0]))
        h, _ = terrain_heights(terrain, la, lo)
        h = h[np.isfinite(h)]
        assert f["relief_m"] == pytest.approx(np.percentile(h, 95) - np.percentile(h, 5), rel=0.1)
        assert f["relief_m"] > 100.0  # the San Gabriel Mountains
    for name in ("fixes_map.png", "error_vs_range.png", "error_vs_relief.png", "error_cdf.png"):
        assert (rep_dir / name).stat().st_size > 1000, name
    assert "DEM `" in (rep_dir / "report.md").read_text()
    # the vertical datum: the loader put SRTM's EGM96 heights on the ellipsoid, nothing added
    cfg = rep["config"]
    assert cfg["dem_geoid_offset_m"] == 0.0 and cfg["dem_geoid_offset_source"] == "loader"
    (vd,) = cfg["dem_vertical_datum"]
    assert vd["vertical_datum"] == "egm96" and "auto" in vd["source"]
    assert -35.0 < vd["geoid_undulation_m"][0] < vd["geoid_undulation_m"][1] < -32.0
    assert "heights in egm96" in (rep_dir / "report.md").read_text()
