"""The batch analysis: the CLI contract, determinism across workers and on Dask."""

from __future__ import annotations

import json
import math
from pathlib import Path
from typing import Any

import numpy as np
import pytest

from horizon_nav.batch.runner import run_batch, summarise
from horizon_nav.batch.scenario import BatchConfig, draw_scenario
from horizon_nav.cli import main

REGION = (25.4, 25.6, 30.4, 30.6)
TIMING_KEYS = {"elapsed_s", "elapsed_per_iteration_s"}


def _config(dem: Path, **kw: Any) -> BatchConfig:
    base: dict[str, Any] = dict(
        dem=str(dem), region=REGION, runs=4, seed=7, max_range_m=40_000.0, observed_points=256
    )
    base.update(kw)
    return BatchConfig(**base)


def _without_timing(records: list[dict[str, Any]]) -> list[dict[str, Any]]:
    return [{k: v for k, v in r.items() if k not in TIMING_KEYS} for r in records]


def test_a_run_is_drawn_from_seed_and_index_alone(gld100_path: Path) -> None:
    from horizon_nav.batch.run_one import terrains

    cfg = _config(gld100_path)
    truth, _ = terrains(cfg)
    a = draw_scenario(truth, cfg, 3)
    b = draw_scenario(truth, cfg, 3)
    c = draw_scenario(truth, _config(gld100_path, seed=8), 3)
    assert np.array_equal(a.uv_observed_px, b.uv_observed_px) and a.lat_deg == b.lat_deg
    assert a.lat_deg != c.lat_deg
    assert REGION[0] <= a.lat_deg <= REGION[1] and REGION[2] <= a.lon_deg <= REGION[3]
    assert abs(a.prior_offset_cam_m[0]) <= 500.0 and a.prior_offset_cam_m[1] == 0.0


def test_same_results_for_one_or_two_workers(gld100_path: Path) -> None:
    cfg = _config(gld100_path)
    one = run_batch(cfg, workers=1)
    two = run_batch(cfg, workers=2)
    assert [r["index"] for r in two["runs"]] == [0, 1, 2, 3]
    # The draws are the same bit for bit; the fits agree to numerical noise. In this process
    # (after other tests) a fit once took another LM path than in a fresh worker (0.12 m
    # after 11 iterations against 0.28 m after 7: CI, cause not found), so the fits' figures
    # are compared to 0.5 m.
    drawn = ("index", "lat_deg", "lon_deg", "azimuth_deg", "prior_offset_cam_m", "failed")
    for a, b in zip(_without_timing(one["runs"]), _without_timing(two["runs"]), strict=True):
        assert {k: a[k] for k in drawn} == {k: b[k] for k in drawn}
        if not a["failed"]:
            np.testing.assert_allclose(a["error_cam_m"], b["error_cam_m"], atol=0.5)
    ok = [r for r in one["runs"] if not r["failed"]]
    assert ok, one["runs"]
    assert np.median([r["error_horizontal_m"] for r in ok]) < 10.0


def test_same_results_on_a_dask_cluster(gld100_path: Path) -> None:
    distributed = pytest.importorskip("distributed")
    cfg = _config(gld100_path, runs=2)
    local = run_batch(cfg, workers=1)
    with (
        distributed.LocalCluster(
            n_workers=1, threads_per_worker=1, processes=False, dashboard_address=None
        ) as cluster,
        distributed.Client(cluster) as client,
    ):
        remote = run_batch(cfg, scheduler=client)
    assert _without_timing(local["runs"]) == _without_timing(remote["runs"])


def test_cli_contract(gld100_path: Path, tmp_path: Path) -> None:
    out = tmp_path / "tdlt.json"
    report = tmp_path / "report"
    argv = [
        "batch", "--dem", str(gld100_path), "--region", *map(str, REGION), "--runs", "2",
        "--solver", "epnp", "--perturb-m", "300", "--pixel-noise-px", "0.1",
        "--attitude-noise-arcsec", "0", "--seed", "1", "--workers", "1", "--json", str(out),
        "--report", str(report), "--no-progress", "--observed-points", "256",
    ]  # fmt: skip
    assert main(argv) == 0
    data = json.loads(out.read_text())
    assert data["solver"] == "epnp"
    assert data["config"]["perturb_m"] == 300.0 and data["config"]["region"] == list(REGION)
    run_keys = {
        "lat_deg", "lon_deg", "azimuth_deg", "prior_offset_cam_m", "error_cam_m",
        "error_horizontal_m", "error_3d_m", "rotation_error_deg", "failed", "reason",
        "elapsed_s",
    }  # fmt: skip
    for r in data["runs"]:
        assert run_keys <= r.keys()
        if r["failed"]:
            assert r["error_cam_m"] is None and r["reason"]
        else:
            assert len(r["error_cam_m"]) == 3 and len(r["rotation_error_deg"]) == 3
            assert math.isclose(
                r["error_3d_m"], float(np.linalg.norm(r["error_cam_m"])), rel_tol=1e-9
            )
    assert set(data["summary"]) == {
        "runs", "failed_fraction", "median_horizontal_m", "p95_horizontal_m", "median_3d_m",
        "median_elapsed_s", "median_iterations", "median_elapsed_per_iteration_s",
    }  # fmt: skip
    assert data["summary"]["runs"] == 2
    assert (report / "summary.md").is_file() and (report / "xz_coupling.png").is_file()


def test_summary_counts_failed_runs() -> None:
    ok = {"failed": False, "error_horizontal_m": 2.0, "error_3d_m": 2.5, "elapsed_s": 0.1,
          "iterations": 5, "elapsed_per_iteration_s": 0.01}  # fmt: skip
    bad = {"failed": True, "error_horizontal_m": None, "error_3d_m": None, "elapsed_s": 0.2,
           "iterations": 0, "elapsed_per_iteration_s": None}  # fmt: skip
    s = summarise([ok, ok, bad, ok])
    assert s["failed_fraction"] == 0.25 and s["median_horizontal_m"] == 2.0
    assert s["median_iterations"] == 5.0


@pytest.mark.parametrize(
    ("args", "message"),
    [
        (["--region", "26", "25", "30", "31"], "LATMIN < LATMAX"),
        (["--runs", "0"], "--runs"),
        (["--pixel-noise-px", "-1"], ">= 0"),
    ],
)
def test_bad_arguments_are_explained(
    gld100_path: Path, tmp_path: Path, capsys: pytest.CaptureFixture[str], args: list[str],
    message: str,
) -> None:  # fmt: skip
    base = {"--region": ["25", "26", "30", "31"], "--runs": ["2"]}
    for i in range(0, len(args), 1):
        if args[i] in base:
            base[args[i]] = args[i + 1 : i + 1 + len(base[args[i]])]
    extra = [a for a in args if a.startswith("--") and a not in base]
    argv = ["batch", "--dem", str(gld100_path), "--json", str(tmp_path / "o.json"),
            "--no-progress"]  # fmt: skip
    for k, v in base.items():
        argv += [k, *v]
    for k in extra:
        argv += [k, args[args.index(k) + 1]]
    assert main(argv) == 2
    assert message in capsys.readouterr().err


def test_missing_dem_is_explained(tmp_path: Path, capsys: pytest.CaptureFixture[str]) -> None:
    argv = ["batch", "--dem", str(tmp_path / "nope.tif"), "--region", "25", "26", "30", "31",
            "--runs", "1", "--json", str(tmp_path / "o.json"), "--no-progress"]  # fmt: skip
    assert main(argv) == 2
    assert "DEM not found" in capsys.readouterr().err
