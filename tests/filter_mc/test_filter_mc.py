"""The filter Monte Carlo: scenarios, determinism, the CLI contract, bad input."""

from __future__ import annotations

import json
import math
from pathlib import Path
from typing import Any

import numpy as np
import pytest

from horizon_nav.cli import main
from horizon_nav.filter_mc.config import FilterMcConfig
from horizon_nav.filter_mc.run_one import run_one
from horizon_nav.filter_mc.summary import summarise

REGION = (25.4, 25.6, 30.4, 30.6)
CONTRACT = {"scenario", "runs", "fixes", "final_error_horizontal_m", "final_error_3d_m",
            "nees_mean", "nees_bounds", "rejected_fixes_fraction"}  # fmt: skip


def _config(dem: Path, **kw: Any) -> dict[str, Any]:
    base: dict[str, Any] = dict(
        dem=str(dem), scenario="rotation", runs=1, region=REGION, fixes="gaussian",
        max_range_m=40_000.0, observed_points=256,
    )  # fmt: skip
    base.update(kw)
    return FilterMcConfig(**base).to_json()


def _strip_timing(rec: dict[str, Any]) -> dict[str, Any]:
    return {**rec, "epochs": [{k: v for k, v in e.items() if k != "fix_elapsed_s"}
                              for e in rec["epochs"]]}  # fmt: skip


def test_a_run_is_drawn_from_seed_and_index_and_has_every_epoch(gld100_path: Path) -> None:
    cfg = _config(gld100_path)
    a, b = run_one(cfg, 2), run_one(cfg, 2)
    assert _strip_timing(a) == _strip_timing(b)
    assert run_one(_config(gld100_path, seed=1), 2)["lat_deg"] != a["lat_deg"]
    assert len(a["epochs"]) == 31 and a["epochs"][-1]["t_s"] == 60.0
    assert all(e["status"] in ("accepted", "rejected", "reset") for e in a["epochs"])
    # Gaussian fixes of sigma (2, 1, 5) m: 31 of them bring the error well under the prior's.
    e = a["epochs"][-1]["error_enu_m"]
    assert math.hypot(e[0], e[1]) < 10.0
    assert a["epochs"][-1]["sigma_enu_m"][0] < a["epochs"][0]["sigma_enu_m"][0]


def test_gaussian_fixes_give_a_consistent_filter(gld100_path: Path) -> None:
    """Truth without acceleration, fixes exactly as noisy as they claim: the position NEES
    must not exceed its chi-square bound (the velocity, held still, makes it conservative)."""
    cfg = _config(gld100_path, duration_s=20.0)
    runs = [run_one(cfg, i) for i in range(40)]
    s = summarise(runs)
    assert s["runs_used"] == 40 and s["failed_fixes_fraction"] == 0.0
    pos = np.array([[e["nees_position"] for e in r["epochs"]] for r in runs])
    assert pos.mean() < 3.0 * 1.3  # chi2(3) has mean 3
    assert s["rejected_fixes_fraction"] < 0.02


def test_pipeline_fixes_track_a_short_traverse(gld100_path: Path) -> None:
    """The paper's set-up (--ideal: the map is the truth): metres after four fixes."""
    cfg = _config(gld100_path, scenario="traverse", fixes="pipeline", duration_s=6.0, ideal=True)
    rec = run_one(cfg, 0)
    assert not rec["failed"], rec["reason"]
    assert len(rec["epochs"]) == 4
    assert all(e["fix_elapsed_s"] is not None for e in rec["epochs"])
    e = rec["epochs"][-1]["error_enu_m"]
    assert math.hypot(e[0], e[1]) < 10.0
    assert rec["world"] == {"truth": "the DEM as given (truth = map)"}
    assert "focal_error_ppm" not in rec


def test_realistic_pipeline_fixes_are_the_default_and_bounded(gld100_path: Path) -> None:
    """By default the fixes see a world that is not their map (the DEM plus the relief it
    does not hold), a focal length off by the run's draw, drawn pixel noise and the MEMS
    star-and-slew attitude chain: the run records those draws and what the truth was, each
    fix says its integrity, and the filter's error stays within 3 of its sigmas."""
    cfg = _config(gld100_path, scenario="traverse", fixes="pipeline", duration_s=6.0)
    assert FilterMcConfig.from_json(cfg).ideal is False
    rec = run_one(cfg, 0)
    assert not rec["failed"], rec["reason"]
    assert "relief" in rec["world"]["truth"] and rec["world"]["relief_sigma_m"] > 0.0
    assert rec["focal_error_ppm"] != 0.0 and 0.1 <= rec["pixel_sigma_px"] <= 0.3
    assert all(e["integrity"] in ("ok", "ambiguous", "fault", None) for e in rec["epochs"])
    last = rec["epochs"][-1]
    assert last["status"] != "failed" or last["reason"]
    e, s = last["error_enu_m"], last["sigma_enu_m"]
    assert abs(e[0]) < 3.0 * s[0] and abs(e[1]) < 3.0 * s[1], (e, s)
    assert run_one(cfg, 0)["focal_error_ppm"] == rec["focal_error_ppm"]  # drawn per run
    with pytest.raises(ValueError, match="--imu"):
        FilterMcConfig(**{**FilterMcConfig.from_json(cfg).to_json(), "imu": "fog"})


def test_cli_contract(
    gld100_path: Path, tmp_path: Path, capsys: pytest.CaptureFixture[str]
) -> None:
    out, rep = tmp_path / "mc.json", tmp_path / "rep"
    code = main(["filter-mc", "--dem", str(gld100_path), "--scenario", "traverse", "--runs", "3",
                 "--fixes", "gaussian", "--seed", "4", "--region", *map(str, REGION),
                 "--max-range-m", "40000", "--workers", "1", "--no-progress",
                 "--json", str(out), "--report", str(rep)])  # fmt: skip
    assert code == 0, capsys.readouterr().err
    d = json.loads(out.read_text())
    assert set(d) >= CONTRACT
    assert d["scenario"] == "traverse" and d["runs"] == 3 and d["fixes"] == "gaussian"
    assert set(d["final_error_horizontal_m"]) == {"median", "p95"}
    lo, hi = d["nees_bounds"]
    assert 0 < lo < 6.0 < hi
    assert 0.0 <= d["rejected_fixes_fraction"] <= 1.0
    for name in ("residuals.png", "nees.png", "errors.png", "summary.md"):
        assert (rep / name).stat().st_size > 0
    assert "final horizontal" in capsys.readouterr().out


def test_a_region_outside_the_dem_is_a_clear_error(
    gld100_path: Path, tmp_path: Path, capsys: pytest.CaptureFixture[str]
) -> None:
    out = tmp_path / "mc.json"
    code = main(["filter-mc", "--dem", str(gld100_path), "--scenario", "rotation", "--runs", "2",
                 "--fixes", "gaussian", "--region", "60", "60.1", "30", "30.1", "--workers", "1",
                 "--no-progress", "--json", str(out)])  # fmt: skip
    assert code == 2
    assert "outside" in capsys.readouterr().err and not out.exists()


@pytest.mark.parametrize(
    ("args", "match"),
    [
        (["--runs", "0"], "--runs must be >= 1"),
        (["--scenario", "spiral"], "invalid choice"),
        (["--interval-s", "0"], "interval"),
    ],
)
def test_bad_arguments_are_clear_errors(
    gld100_path: Path, tmp_path: Path, capsys: pytest.CaptureFixture[str], args: list[str],
    match: str,
) -> None:  # fmt: skip
    base = {"--scenario": "rotation", "--runs": "2"}
    argv = ["filter-mc", "--dem", str(gld100_path), "--json", str(tmp_path / "x.json")]
    merged = dict(base)
    for k, v in zip(args[::2], args[1::2], strict=True):
        merged[k] = v
    for k, v in merged.items():
        argv += [k, v]
    try:
        code = main(argv)
    except SystemExit as exc:  # argparse
        code = int(exc.code or 0)
    assert code == 2
    assert match in capsys.readouterr().err
    assert not (tmp_path / "x.json").exists()


def test_bench_section_from_results(gld100_path: Path, tmp_path: Path) -> None:
    from horizon_nav.batch.bench_batch import replace_section
    from horizon_nav.filter_mc.bench_filter import filter_section
    from horizon_nav.filter_mc.summary import result_json

    paths = []
    for scenario in ("traverse", "rotation"):
        cfg = _config(gld100_path, scenario=scenario, duration_s=10.0)
        runs = [run_one(cfg, i) for i in range(3)]
        # Label one as pipeline so the goals table shows (the numbers are Gaussian ones).
        d = result_json({**cfg, "fixes": "pipeline" if scenario == "traverse" else "gaussian"},
                        runs, "test")  # fmt: skip
        p = tmp_path / f"{scenario}.json"
        p.write_text(json.dumps(d))
        paths.append(p)
    text = filter_section(paths, commit="abc", machine="m", commands=["make bench-filter"])
    assert "| traverse | pipeline, realistic (mems) | 0.05 | 3 |" in text
    assert "| rotation | gaussian | 0.05 | 3 |" in text
    assert "traverse, pipeline, realistic (mems): median horizontal after 60 s <= 3 m" in text
    assert "With pipeline fixes, traverse (pipeline, realistic (mems)): mean NEES" in text
    ideal = json.loads(paths[0].read_text())
    ideal["config"]["ideal"] = True
    paths[0].write_text(json.dumps(ideal))
    text = filter_section(paths, commit="abc", machine="m", commands=["make bench-filter"])
    assert "| traverse | pipeline, ideal (map = truth) | 0.05 | 3 |" in text
    bench = tmp_path / "B.md"
    bench.write_text("# Benchmarks\n\n<!-- section: filter -->\nSTALE-TEXT\n<!-- end: filter -->\n")
    new = replace_section(bench, "filter", text)
    assert "STALE-TEXT" not in new and new.count("<!-- section: filter -->") == 1


def test_an_ambiguous_fix_is_held_from_the_filter_an_ok_one_weighed() -> None:
    """The device's rule (`core.integrity.filter_takes`): a fix whose horizon matched in
    several places is not one Gaussian measurement; the filter keeps its state."""
    from horizon_nav.core.ekf import ConstantVelocity, NavigationEkf
    from horizon_nav.filter_mc.run_one import _Fix, _weigh_fix
    from horizon_nav.sim.trajectories import TruthEpoch

    p = np.array([1_700_000.0, 10.0, 20.0])
    ep = TruthEpoch(t_s=2.0, p_body=p, v_body=np.zeros(3), R_cam_from_body=np.eye(3),
                    azimuth_rad=0.0)  # fmt: skip
    ekf = NavigationEkf(ConstantVelocity(0.05, 0.05))
    ekf.initialize(0, p, np.eye(3) * 100.0**2, np.zeros(3), np.eye(3) * 0.25)
    ekf.predict(2_000_000_000)
    before = ekf.state.x.copy()
    wrong = p + np.array([0.0, 300.0, 0.0])
    held = _weigh_fix(
        ekf,
        2_000_000_000,
        ep,
        _Fix(wrong, np.eye(3), None, 0.1, integrity="ambiguous", hpl_m=900.0),
    )
    assert held["status"] == "held" and held["nis"] is None
    assert held["fix_error_horizontal_m"] == pytest.approx(300.0, abs=1.0)
    np.testing.assert_array_equal(ekf.state.x, before)
    ok = _weigh_fix(
        ekf,
        2_000_000_000,
        ep,
        _Fix(p + 1.0, np.eye(3) * 4.0, None, 0.1, integrity="ok", hpl_m=20.0),
    )
    assert ok["status"] == "accepted" and ok["integrity"] == "ok"
    assert not np.array_equal(ekf.state.x, before)
