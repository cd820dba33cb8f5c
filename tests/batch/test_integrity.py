"""The integrity benchmark: the CLI contract, determinism, realism against --ideal, the shared
attitude chain (attitude_mc unchanged), and bad inputs."""

from __future__ import annotations

import json
import math
from dataclasses import replace
from pathlib import Path
from typing import Any

import numpy as np
import pytest

from horizon_nav.batch import integrity_run
from horizon_nav.batch.integrity import IntegrityConfig, hpl_from_covariance, summarise
from horizon_nav.cli import main
from horizon_nav.core.camera import paper_camera
from horizon_nav.core.camera_uncertainty import DEFAULT_CAMERA_UNCERTAINTY, with_focal_error
from horizon_nav.core.dem.accuracy import GLD100, SRTM, guess_product, vertical_accuracy
from horizon_nav.core.horizon.predict import predict_camera_horizon
from horizon_nav.core.integrity import Integrity
from horizon_nav.core.locate import LocateFailed, LocateFix
from horizon_nav.core.pnp import Pose
from horizon_nav.core.press_sun import SUN_CLEARANCE_DEG

REGION = (25.4, 25.6, 30.4, 30.6)
SMALL = {"max_range_m": 30_000.0, "observed_points": 128}
TIMING = {"elapsed_s", "fit_s"}
SUMMARY_KEYS = {
    "runs",
    "availability",
    "mi_count",
    "ambiguous_fraction",
    "fault_fraction",
    "median_horizontal_m",
    "p95_horizontal_m",
    "median_hpl_m",
    "nees2_mean",
    "nees2_bounds",
}
RUN_KEYS = {
    "index",
    "lat_deg",
    "lon_deg",
    "azimuth_deg",
    "error_en_m",
    "horizontal_error_m",
    "covariance_en_m2",
    "nees2",
    "status",
    "hpl_m",
    "test_statistic",
    "threshold",
    "n_hypotheses",
    "attitude_error_arcsec",
    "focal_error_ppm",
    "elapsed_s",
    "mi",
    "reason",
}


def _config(dem: Path, **kw: Any) -> IntegrityConfig:
    base: dict[str, Any] = {"dem": str(dem), "region": REGION, "runs": 2, "seed": 5, **SMALL}
    base.update(kw)
    return IntegrityConfig(**base)


def _argv(dem: Path, out: Path, *extra: str) -> list[str]:
    return [
        "integrity",
        "--dem",
        str(dem),
        "--region",
        *map(str, REGION),
        "--json",
        str(out),
        "--workers",
        "1",
        "--no-progress",
        "--max-range-m",
        "30000",
        *extra,
    ]


def test_cli_contract(gld100_path: Path, tmp_path: Path) -> None:
    out = tmp_path / "ideal.json"
    assert main(_argv(gld100_path, out, "--runs", "2", "--ideal", "--seed", "3")) == 0
    data = json.loads(out.read_text())
    assert {"config", "summary", "runs"} <= data.keys()
    assert data["summary"].keys() >= SUMMARY_KEYS
    assert data["config"]["ideal"] and data["config"]["region"] == list(REGION)
    assert data["summary"]["runs"] == 2 and len(data["runs"]) == 2
    lo, hi = data["summary"]["nees2_bounds"]
    assert lo is None or lo < 2.0 < hi
    for r in data["runs"]:
        assert r.keys() >= RUN_KEYS
        if r["status"] == "ok":
            assert r["integrity_source"] in ("covariance-only", "fix") and r["hpl_m"] > 0
            assert len(r["error_en_m"]) == 2 and np.shape(r["covariance_en_m2"]) == (2, 2)
            assert r["mi"] == (r["horizontal_error_m"] > r["hpl_m"])
            assert math.isclose(r["horizontal_error_m"], math.hypot(*r["error_en_m"]))


def test_a_stopped_cli_run_set_resumes_from_its_checkpoint(
    gld100_path: Path, tmp_path: Path, capsys: pytest.CaptureFixture[str]
) -> None:
    """Run 0 stands in the checkpoint (as a stopped run set leaves it): asked for 2 runs, the
    command makes run 1 only, keeps run 0 as it was, and drops the checkpoint once done."""
    from horizon_nav.batch.checkpoint import checkpoint_path

    out = tmp_path / "ideal.json"
    assert main(_argv(gld100_path, out, "--runs", "1", "--ideal", "--seed", "3")) == 0
    first = json.loads(out.read_text())
    cfg = IntegrityConfig.from_json(first["config"]).to_json()
    kept = {**first["runs"][0], "elapsed_s": 1234.5, "world": first["config"]["truth_terrain"]}
    cp = checkpoint_path(out)
    cp.write_text(json.dumps({"checkpoint_of": cfg}) + "\n" + json.dumps(kept) + "\n")
    capsys.readouterr()
    assert main(_argv(gld100_path, out, "--runs", "2", "--ideal", "--seed", "3")) == 0
    assert "resuming: 1 of 2 runs" in capsys.readouterr().err
    runs = json.loads(out.read_text())["runs"]
    assert [r["index"] for r in runs] == [0, 1] and runs[0]["elapsed_s"] == 1234.5
    assert runs[1]["elapsed_s"] != 1234.5 and not cp.exists()


def test_relief_none_says_the_map_is_the_truth(gld100_path: Path, tmp_path: Path) -> None:
    """``--relief none``: every source realistic but the terrain; the set-up says so."""
    out = tmp_path / "map_truth.json"
    assert main(_argv(gld100_path, out, "--runs", "1", "--relief", "none", "--seed", "3")) == 0
    cfg = json.loads(out.read_text())["config"]
    assert cfg["stage"] == "realistic, map = truth" and not cfg["relief"]
    assert cfg["attitude_chain"] and cfg["focal"] and not cfg["ideal"]


def test_a_run_is_drawn_from_seed_and_index_alone(gld100_path: Path) -> None:
    cfg = _config(gld100_path)
    truth, _chart, _ = integrity_run.world(cfg)
    cam = with_focal_error(paper_camera(), 300.0)
    a = integrity_run.draw_view(truth, cfg, 1, cam)
    b = integrity_run.draw_view(truth, cfg, 1, cam)
    c = integrity_run.draw_view(truth, replace(cfg, seed=6), 1, cam)
    assert np.array_equal(a.uv_px, b.uv_px) and a.lat_deg == b.lat_deg
    assert a.lat_deg != c.lat_deg
    # the world is rebuilt the same from the seed (every worker builds its own)
    integrity_run._WORLDS.clear()
    again, _, _ = integrity_run.world(cfg)
    assert np.array_equal(again.layers[0].heights_m, truth.layers[0].heights_m, equal_nan=True)
    # and a whole run (ideal: fast) is the same record twice
    ideal = cfg.as_ideal().to_json()
    r1, r2 = integrity_run.run_one(ideal, 0), integrity_run.run_one(ideal, 0)
    assert {k: v for k, v in r1.items() if k not in TIMING} == {
        k: v for k, v in r2.items() if k not in TIMING
    }


def _relief_rms(truth: Any, chart: Any) -> float:
    """RMS of truth minus map at random points of the region (one realisation)."""
    rng = np.random.default_rng(0)
    la0, la1, lo0, lo1 = REGION
    lat = np.radians(rng.uniform(la0, la1, 4000))
    lon = np.radians(rng.uniform(lo0, lo1, 4000))
    d = truth.layers[0].sample(lat, lon) - chart.layers[0].sample(lat, lon)
    return float(np.sqrt(np.nanmean(d * d)))


def test_realistic_truth_has_the_stated_relief_and_ideal_none(gld100_path: Path) -> None:
    cfg = _config(gld100_path)
    truth, chart, info = integrity_run.world(cfg)
    assert info["product"] == "gld100" and info["random_sigma_m"] == GLD100.random_sigma_m
    # sub-resolution relief: as rough as the map's own deviogram says, below the stated 20 m
    sigma = info["relief_sigma_m"]
    assert (
        0.5 < sigma < GLD100.random_sigma_m and sigma == info["roughness"]["sub_resolution_sigma_m"]
    )
    rms = _relief_rms(truth, chart)
    expected = math.hypot(sigma, info["crater_rms_m"])
    assert 0.75 * expected < rms < 1.25 * expected, (rms, expected)
    assert info["fine_posting_m"] < 0.3 * chart.pixel_size_m and info["craters"] > 0
    # the stress case spreads the stated accuracy into long waves
    broad_truth, _, broad = integrity_run.world(replace(cfg, relief_band="broadband"))
    assert broad["relief_sigma_m"] == GLD100.random_sigma_m
    rms_b = _relief_rms(broad_truth, chart)
    assert 0.75 * GLD100.random_sigma_m < rms_b < 1.25 * GLD100.random_sigma_m, rms_b
    ideal_truth, ideal_chart, _ = integrity_run.world(cfg.as_ideal())
    assert ideal_truth is ideal_chart
    # the same pose sees a different horizon on the realistic truth, none on the ideal one
    view = integrity_run.draw_view(ideal_truth, cfg, 0, paper_camera())

    def horizon(t: Any) -> np.ndarray:
        hz = predict_camera_horizon(
            t,
            p_cam_body=view.p_true_body,
            R_cam_from_body=view.R_true,
            camera=paper_camera(),
            n_points=64,
            fov_widening=1.0,
        )
        return np.asarray(hz.image_px[:, 1])

    dv = horizon(truth) - horizon(chart)
    assert float(np.sqrt(np.nanmean(dv * dv))) > 0.3
    assert np.nanmax(np.abs(horizon(ideal_truth) - horizon(ideal_chart))) == 0.0


def test_the_attitude_chain_is_reproducible_and_its_prior_honest(gld100_path: Path) -> None:
    """The chain the integrity runs draw (a unit per run, its sky calibration or none): the
    same rng gives the same draw, and the prior it claims covers its error (mean NEES of 3
    dof below the chi-square 99 % band's top over the runs: never overconfident) without being
    more than 1.4x too wide (mean NEES above 3 / 1.4^2: the calibrated chain's is about 2.2),
    calibrated or not; the calibration shrinks the error by an order of magnitude."""
    from scipy.stats import chi2

    from horizon_nav.batch.attitude_chain import ChainOptions, draw_attitude_chain
    from horizon_nav.batch.run_one import terrains
    from horizon_nav.batch.scenario import BatchConfig, draw_scenario

    cfg = BatchConfig(dem=str(gld100_path), region=REGION, runs=1, seed=1,
                      max_range_m=40_000.0, observed_points=256, perturb_m=200.0)  # fmt: skip
    truth, _ = terrains(cfg)
    cam = paper_camera()
    sc = draw_scenario(truth, cfg, 0, cam)
    n = 60
    hi = chi2.ppf(0.995, 3 * n) / n
    lo = 3.0 / 1.4**2
    errors = {}
    for calibrated in (True, False):
        o = ChainOptions(calibrated=calibrated)
        a = draw_attitude_chain(
            sc.R_true, sc.p_true_body, np.random.default_rng([1, 0, 99]), o, cam
        )
        b = draw_attitude_chain(
            sc.R_true, sc.p_true_body, np.random.default_rng([1, 0, 99]), o, cam
        )
        assert not isinstance(a, str) and not isinstance(b, str)
        np.testing.assert_array_equal(a.omega_rad, b.omega_rad)
        nees, err = [], []
        for i in range(n):
            ch = draw_attitude_chain(sc.R_true, sc.p_true_body, np.random.default_rng([2, i]), o,
                                     cam)  # fmt: skip
            assert not isinstance(ch, str)
            w = ch.omega_rad
            nees.append(float(w @ np.linalg.solve(ch.prior.covariance_rad2, w)))
            err.append(float(np.linalg.norm(w)))
        assert lo < np.mean(nees) < hi, (calibrated, np.mean(nees), lo, hi)
        errors[calibrated] = float(np.median(err))
    assert errors[True] < errors[False] / 8.0, errors


def _fix(p: np.ndarray, cov_en: np.ndarray, integrity: Integrity | None) -> LocateFix:
    cov3 = np.diag([cov_en[0, 0], cov_en[1, 1], 1.0])
    return LocateFix(
        pose=Pose.from_camera_position(p, np.eye(3)),
        position_body_m=p,
        lat_deg=0.0,
        lon_deg=0.0,
        height_m=0.0,
        covariance_body_m2=cov3,
        covariance_enu_m2=cov3,
        rms_px=0.1,
        steps=(),
        elapsed_s=0.0,
        integrity=integrity,
    )


def test_records_with_and_without_the_fit_integrity() -> None:
    p_true = np.array([1737.4e3, 0.0, 0.0])  # up = x; east = y, north = z
    view = integrity_run.View(0.0, 0.0, 0.0, p_true, np.eye(3), np.zeros((16, 2)))
    cov = np.diag([4.0, 1.0])
    off = np.array([0.0, 10.0, 0.0])  # 10 m east
    r = integrity_run._evaluate({"index": 0}, _fix(p_true + off, cov, None), view, 0.0)
    assert r["status"] == "ok" and r["integrity_source"] == "covariance-only"
    assert math.isclose(r["hpl_m"], 2.0 * math.sqrt(-2.0 * math.log(1e-4)))
    assert r["mi"] and math.isclose(r["nees2"], 100.0 / 4.0)
    integ = Integrity(
        status="ambiguous",
        hpl_m=50.0,
        integrity_risk=1e-4,
        test_statistic=3.0,
        threshold=9.0,
        hypotheses=(),
    )
    r = integrity_run._evaluate({"index": 1}, _fix(p_true + off, cov, integ), view, 0.0)
    assert r["status"] == "ambiguous" and r["hpl_m"] == 50.0 and not r["mi"]
    fault = replace(integ, status="fault")
    r = integrity_run._evaluate(
        {"index": 2}, LocateFailed("residual test", integrity=fault), view, 0.0
    )
    assert r["status"] == "fault"
    r = integrity_run._evaluate({"index": 3}, LocateFailed("gate"), view, 0.0)
    assert r["status"] == "unavailable" and r["reason"] == "gate"
    s = summarise([r, r, {**r, "status": "fault"}])
    assert s["availability"] == 0.0 and math.isclose(s["fault_fraction"], 1 / 3)
    assert hpl_from_covariance(np.diag([9.0, 1.0])) == 3.0 * math.sqrt(-2.0 * math.log(1e-4))


def test_faults_are_tallied_by_kind_and_the_retry_counts() -> None:
    """The summary splits the faults by kind with how far off the refused fixes were; a run
    whose retry gave a fix is available after the retry, and an MI of a retry is an MI."""
    ok = {"status": "ok", "mi": False, "horizontal_error_m": 4.0, "hpl_m": 40.0, "nees2": 1.0,
          "elapsed_s": 1.0, "integrity_source": "fix", "fault": None}  # fmt: skip
    near = {**ok, "status": "fault", "fault": "near_horizon", "horizontal_error_m": None,
            "nees2": None, "hpl_m": None, "withheld_error_m": 600.0}  # fmt: skip
    fixed = {**near, "retry": {**ok, "horizontal_error_m": 8.0}}
    misled = {**near, "withheld_error_m": 200.0, "retry": {**ok, "mi": True}}
    att = {**near, "fault": "attitude", "withheld_error_m": 190.0}
    s = summarise([ok, near, fixed, misled, att])
    assert s["availability"] == 0.2 and s["mi_count"] == 1
    assert s["faults"]["near_horizon"]["count"] == 3
    assert s["faults"]["near_horizon"]["withheld_median_m"] == 600.0
    assert s["faults"]["attitude"] == {"count": 1, "withheld_median_m": 190.0,
                                       "withheld_p90_m": 190.0}  # fmt: skip
    a = s["after_retry"]
    assert a["retried"] == 2 and a["availability"] == 0.6 and a["mi_count"] == 1
    assert a["median_horizontal_m"] == 4.0


def test_the_summary_splits_by_where_the_true_skyline_lay() -> None:
    """Runs whose true skyline was near ground the map does not hold are told apart from the
    rest (what the map can give); runs without the flag (map = truth) are in neither."""
    ok = {"status": "ok", "mi": False, "horizontal_error_m": 4.0, "hpl_m": 40.0, "nees2": 1.0,
          "elapsed_s": 1.0, "integrity_source": "fix", "fault": None}  # fmt: skip
    fault = {**ok, "status": "fault", "fault": "residual", "horizontal_error_m": None,
             "nees2": None, "hpl_m": None}  # fmt: skip
    runs = [{**ok, "true_skyline_near": False}, {**fault, "true_skyline_near": False},
            {**fault, "true_skyline_near": True}, {**ok, "true_skyline_near": None}]  # fmt: skip
    split = summarise(runs)["by_true_skyline"]
    assert split["near"]["runs"] == 1 and split["near"]["availability"] == 0.0
    assert split["far"]["runs"] == 2 and split["far"]["availability"] == 0.5
    assert split["far"]["median_horizontal_m"] == 4.0
    assert summarise([{**ok, "true_skyline_near": None}])["by_true_skyline"] == {}


def test_a_view_records_where_its_true_skyline_lies(gld100_path: Path) -> None:
    """The drawn view's skyline range is the truth's: its horizon points' median distance,
    and the near flag follows the device's near-horizon rule for the map."""
    from horizon_nav.core.camera import paper_camera

    cfg = _config(gld100_path, runs=1, seed=0, region=(25.0, 26.0, 30.0, 31.0))
    truth, _chart, _info = integrity_run.world(cfg)
    view = integrity_run.draw_view(truth, cfg, 0, paper_camera())
    fields = integrity_run._true_skyline(view, cfg)
    assert fields["true_horizon_range_m"] is not None and fields["true_horizon_range_m"] > 10.0
    resolution = integrity_run.map_figures(cfg)[1]
    assert resolution is not None
    limit = integrity_run.NEAR_HORIZON_RESOLUTIONS * resolution
    assert fields["true_skyline_near"] == (fields["true_horizon_range_m"] < limit)
    ideal = integrity_run._true_skyline(view, cfg.as_ideal())
    assert ideal["true_skyline_near"] is None  # map = truth: the map holds every skyline


def test_the_report_draws_and_tables_the_second_presses(tmp_path: Path) -> None:
    """--report with retries: the figures are drawn and summary.md holds the faults by kind
    and the figures after the retry."""
    from horizon_nav.batch.integrity_report import write_report

    ok = {"status": "ok", "mi": False, "horizontal_error_m": 4.0, "hpl_m": 40.0, "nees2": 1.0,
          "elapsed_s": 1.0, "integrity_source": "fix", "fault": None}  # fmt: skip
    near = {**ok, "status": "fault", "fault": "near_horizon", "horizontal_error_m": None,
            "nees2": None, "hpl_m": None, "withheld_error_m": 600.0,
            "retry": {**ok, "horizontal_error_m": 8.0, "hpl_m": 90.0}}  # fmt: skip
    runs = [ok, near, {**ok, "status": "ambiguous", "hpl_m": 300.0}]
    config = {"dem": "gld100.tif", "stage": "realistic", "body": "moon", "attitude": "stars",
              "imu": "mems", "attitude_chain": True, "commit": "x"}  # fmt: skip
    md = write_report({"config": config, "summary": summarise(runs), "runs": runs}, tmp_path)
    text = md.read_text()
    assert "| near_horizon | 1 | 600 m | 600 m |" in text, text
    assert "## After one guided retry (1 runs pressed again)" in text
    assert "| availability | 1 |" in text
    for name in ("stanford.png", "availability.png"):
        assert (tmp_path / name).stat().st_size > 10_000


def test_a_near_horizon_fault_is_pressed_again_facing_the_suggested_heading(
    gld100_path: Path,
) -> None:
    """A realistic run whose first press faulted on a near horizon: the retry faces the
    heading the device suggests from the prior and is a record of its own."""
    cfg = _config(gld100_path, runs=1, seed=0, region=(25.0, 26.0, 30.0, 31.0),
                  max_range_m=150_000.0, observed_points=512, heading="drawn")  # fmt: skip
    rec = integrity_run.run_one(cfg.to_json(), 6)
    assert rec["status"] == "fault" and rec["fault"] in ("near_horizon", "residual"), rec
    assert rec["withheld_error_m"] is not None
    retry = rec["retry"]
    assert retry["azimuth_deg"] != rec["azimuth_deg"] and retry["suggested_range_m"] > 0.0
    assert retry["status"] in ("ok", "ambiguous", "fault", "unavailable")
    assert retry["lat_deg"] == rec["lat_deg"] and "retry" not in retry
    off = replace(cfg, retry=False)
    assert "retry" not in integrity_run.run_one(off.to_json(), 6)
    # With the advisor on the first press faces where the retry would (the same prior, rule).
    adv = integrity_run.run_one(replace(cfg, heading="advised").to_json(), 6)
    assert adv["drawn_azimuth_deg"] == rec["azimuth_deg"]
    assert adv["azimuth_deg"] == retry["azimuth_deg"], (adv["azimuth_deg"], retry["azimuth_deg"])
    off_sun = abs((adv["azimuth_deg"] - adv["sun_azimuth_deg"] + 180.0) % 360.0 - 180.0)
    assert off_sun >= SUN_CLEARANCE_DEG and 8.0 <= adv["sun_elevation_deg"] <= 45.0  # clear of it
    with pytest.raises(ValueError, match="--heading"):
        replace(cfg, heading="north")


def test_accuracy_table_and_camera_uncertainty(tujunga_path: Path) -> None:
    assert guess_product(tujunga_path).product == "srtm" == SRTM.product
    assert guess_product("/x/gld100_tile.tif").random_sigma_m == 20.0
    assert guess_product("/x/unknown.tif", override="cop30").random_sigma_m == 2.4
    with pytest.raises(ValueError, match="--dem-product"):
        guess_product("/x/mystery.tif")
    with pytest.raises(ValueError, match="known"):
        vertical_accuracy("nope")
    cu = DEFAULT_CAMERA_UNCERTAINTY
    draws = [cu.draw_focal_ppm(np.random.default_rng(i), "moon") for i in range(400)]
    assert abs(np.std(draws) - cu.focal_sigma_ppm("moon")) < 0.15 * cu.focal_sigma_ppm("moon")
    cam = with_focal_error(paper_camera(), 1000.0)
    assert math.isclose(cam.fx_px / paper_camera().fx_px, 1.001)


@pytest.mark.parametrize(
    ("extra", "message"),
    [
        (["--runs", "0"], "--runs"),
        (["--runs", "2", "--body", "earth"], "--body earth"),
    ],
)
def test_bad_inputs_exit_2(
    gld100_path: Path,
    tmp_path: Path,
    capsys: pytest.CaptureFixture[str],
    extra: list[str],
    message: str,
) -> None:
    assert main(_argv(gld100_path, tmp_path / "o.json", *extra)) == 2
    assert message in capsys.readouterr().err


def test_region_outside_the_dem_and_missing_file_exit_2(
    gld100_path: Path, tmp_path: Path, capsys: pytest.CaptureFixture[str]
) -> None:
    argv = [
        "integrity",
        "--dem",
        str(gld100_path),
        "--region",
        "40",
        "41",
        "30",
        "31",
        "--runs",
        "2",
        "--json",
        str(tmp_path / "o.json"),
        "--no-progress",
    ]
    assert main(argv) == 2
    assert "not inside" in capsys.readouterr().err
    argv[2] = str(tmp_path / "nope.tif")
    assert main(argv) == 2
    assert "no such file" in capsys.readouterr().err


def test_bench_section_and_region_of(tujunga_path: Path) -> None:
    from horizon_nav.batch.bench_integrity import integrity_section, region_of
    from horizon_nav.core.dem.io import open_dem

    la0, la1, lo0, lo1 = region_of(tujunga_path)
    with open_dem(tujunga_path) as src:
        assert all(src.contains(la, lo) for la in (la0, la1) for lo in (lo0, lo1))
    rec = {
        "status": "ok",
        "horizontal_error_m": 1.0,
        "hpl_m": 3.0,
        "nees2": 1.5,
        "mi": False,
        "elapsed_s": 0.5,
        "integrity_source": "covariance-only",
    }
    cfg = {**_config(tujunga_path, body="earth").to_json(), "commit": "abc"}
    wide = {**rec, "status": "ambiguous", "nees2": 0.1}  # a mixture's covariance: pessimistic
    retried = {**rec, "status": "fault", "nees2": None, "retry": {**rec, "nees2": 2.5}}
    runs = [rec, rec, rec, wide, retried]
    text = integrity_section(
        [{"config": cfg, "summary": summarise(runs), "runs": runs}],
        figures=[Path("docs/integrity/x_stanford.png")],
        commands=["make x"],
        machine="test",
    )
    assert "| 5 | 80.0 % | 0 (0.0 %) |" in text and "x_stanford.png" in text
    # NEES over the usable fixes, then over the unimodal (ok) ones alone; the retry's figures
    assert "| 1.15 (" in text and " / 1.5 (" in text, text
    assert "| 1: 100.0 %, 0 MI |" in text, text
    s = summarise(runs)
    assert s["nees2_mean_ok"] == 1.5 and s["nees2_mean"] == pytest.approx(1.15)


def test_a_fit_on_a_line_of_sight_valley_is_not_ok_inside_a_metre(gld100_path: Path) -> None:
    """Ideal GLD100 run 92 (seed 0): the horizon is far and the fit sits in a narrow well
    133 m down the line of sight from the truth, where the horizon matches the true one to
    0.01 px. It used to be ``ok`` with a 0.4 m sigma and a 1.9 m HPL; the other-valley
    search now also starts along the covariance's weak axis, finds the truth's valley and
    the fix is ambiguous with an HPL that holds the truth. Where the descent stops depends
    on sub-microradian details of the prediction: it may instead stop tens of metres off,
    where the residual test refuses the fix (a fault), which is as safe."""
    cfg = IntegrityConfig(dem=str(gld100_path), region=(25.0, 26.0, 30.0, 31.0), runs=300,
                          seed=0).as_ideal()  # fmt: skip
    r = integrity_run.run_one(cfg.to_json(), 92)
    assert not r["mi"]
    if r["status"] == "fault":
        assert r["withheld_error_m"] > 10.0  # refused where it was wrong
        return
    assert r["horizontal_error_m"] > 50.0  # the narrow well is where the fit stops
    assert r["hpl_m"] >= r["horizontal_error_m"]  # ambiguous, or ok inside a bound that holds


def test_an_other_valley_descent_creeps_into_a_well_narrower_than_its_start(
    gld100_path: Path,
) -> None:
    """Ideal GLD100 run 12 (seed 0): the skyline is 119 m away and the fit first settles 301 m
    off. The other-valley search starts 13 m from the truth, but the truth's well is narrower
    than that: with three rejected trials the descent stalled at its start and the wrong fix
    was ok inside an HPL of 103 m (misleading). With `OTHER_VALLEY_REJECTIONS` it reaches the
    truth's valley. With the sweep's exact crest (micro-radians higher) it stalled again, 1 m
    across a well about 1 m wide, its Gauss-Newton steps 1.8 m long; it creeps in since a
    rejected trial there also halves the step (`profile_fit.fit._lm`'s ``halve_on_reject``)."""
    cfg = IntegrityConfig(dem=str(gld100_path), region=(25.0, 26.0, 30.0, 31.0), runs=300,
                          seed=0).as_ideal()  # fmt: skip
    r = integrity_run.run_one(cfg.to_json(), 12)
    assert not r["mi"]
    assert r["horizontal_error_m"] < 30.0 and r["hpl_m"] >= r["horizontal_error_m"]


def test_a_valley_tens_of_metres_down_the_weak_axis_is_kept(gld100_path: Path) -> None:
    """Ideal GLD100 run 104 (seed 0): the fit sits in a well 0.01 x 1.1 m wide, 23 m down its
    weak axis from the truth's valley, which explains the horizon about as well. With the
    weak-axis starts at 100 and 300 m only it was ``ok`` inside an HPL of 4.8 m; the starts at
    20 and 50 m find the other valley and the fix is ambiguous with an HPL that holds it."""
    cfg = IntegrityConfig(dem=str(gld100_path), region=(25.0, 26.0, 30.0, 31.0), runs=300,
                          seed=0).as_ideal()  # fmt: skip
    r = integrity_run.run_one(cfg.to_json(), 104)
    assert r["horizontal_error_m"] > 10.0  # the well is still where the fit stops
    assert r["status"] != "ok"
    assert not r["mi"] and r["hpl_m"] >= r["horizontal_error_m"]


def test_a_fix_in_a_curved_valley_has_a_covariance_that_holds_its_equal_minima(
    gld100_path: Path,
) -> None:
    """Ideal GLD100 run 108 (seed 0): the fit's covariance is 7 mm across its valley and 28 m
    along it, the truth 10.5 m along and 0.15 m across (21 sigma: NEES 550, while the HPL of
    119 m held). The other-valley search found four minima as good, up to 10 m across it,
    which `keep_hypotheses` judged the same valley by their own wide covariances; the fix's
    covariance now holds them, as it holds kept hypotheses."""
    cfg = IntegrityConfig(dem=str(gld100_path), region=(25.0, 26.0, 30.0, 31.0), runs=300,
                          seed=0).as_ideal()  # fmt: skip
    r = integrity_run.run_one(cfg.to_json(), 108)
    assert r["status"] in ("ok", "ambiguous") and not r["mi"]
    assert r["nees2"] < 13.8, r["nees2"]  # chi-square, 2 dof, 99.9 %


def test_a_press_whose_horizon_near_ground_partly_hides_is_a_bounded_fix(
    gld100_path: Path, monkeypatch: pytest.MonkeyPatch
) -> None:
    """Realistic GLD100 run 38 (seed 0): relief the map does not hold stands in front of a
    stretch of the far horizon, the rest matches the map. With the fit's allowance for that
    (`profile_fit.occlusion`) the press is a fix inside its bound; without it, the same press
    is a residual fault, as it was."""
    from horizon_nav.core.profile_fit.error_model import FitErrorModel

    cfg = IntegrityConfig(dem=str(gld100_path), region=(25.0, 26.0, 30.0, 31.0), runs=300,
                          seed=0, retry=False)  # fmt: skip
    r = integrity_run.run_one(cfg.to_json(), 38)
    assert r["status"] == "ok", r["reason"]
    assert r["horizontal_error_m"] <= r["hpl_m"] and not r["mi"]
    assert 0.0 < r["hidden_fraction"] <= 0.5  # what the fix set aside, and says so
    monkeypatch.setattr(FitErrorModel, "occlusion", property(lambda self: False))
    r = integrity_run.run_one(cfg.to_json(), 38)
    assert r["status"] == "fault" and r["fault"] == "residual", r
