"""Batch report: figures exist and are PNGs, summary.md holds the right numbers, bad input fails."""

from __future__ import annotations

import re
import subprocess
import sys
from pathlib import Path
from typing import Any

import numpy as np
import pytest

from horizon_nav.batch.report import (
    FIGURES,
    SUMMARY_NAME,
    load_batches,
    render_summary,
    write_report,
)

PNG_SIGNATURE = b"\x89PNG\r\n\x1a\n"
PNG_NAMES = [spec.filename for spec in FIGURES]
LONG_REASON = "association diverged: " + "residual too large after reweighting; " * 6


def make_result(
    solver: str,
    *,
    runs: int = 60,
    seed: int = 0,
    failed_reasons: tuple[str | None, ...] = (),
    rotation: bool = False,
) -> dict[str, Any]:
    """A synthetic batch result: x/z-correlated errors, one big outlier, the given failures."""
    rng = np.random.default_rng(seed)
    cov = np.array([[4.0, 0.0, 3.0], [0.0, 1.0, 0.0], [3.0, 0.0, 25.0]])
    errors = rng.multivariate_normal(np.zeros(3), cov, size=runs)
    errors[0] = [400.0, -3.0, 2500.0]  # one divergent run
    out = []
    for i in range(runs):
        failed = i >= runs - len(failed_reasons)
        e = errors[i]
        run: dict[str, Any] = {
            "lat_deg": float(rng.uniform(18.0, 30.0)),
            "lon_deg": float(rng.uniform(24.0, 36.0)),
            "azimuth_deg": float(rng.uniform(0.0, 360.0)),
            "prior_offset_cam_m": rng.normal(0.0, 200.0, 3).tolist(),
            "error_cam_m": None if failed else e.tolist(),
            "error_horizontal_m": None if failed else float(np.hypot(e[0], e[2])),
            "error_3d_m": None if failed else float(np.linalg.norm(e)),
            "rotation_error_deg": (
                rng.normal(0.0, 0.01, 3).tolist() if rotation and not failed else None
            ),
            "failed": failed,
            "reason": failed_reasons[i - (runs - len(failed_reasons))] if failed else None,
            "elapsed_s": float(rng.uniform(0.2, 1.5)),
            "iterations": int(rng.integers(3, 40)),
        }
        out.append(run)
    return {
        "solver": solver,
        "config": {"dem": "moon/gld100.tif", "runs": runs, "perturb_m": 200.0, "seed": seed},
        "runs": out,
        "summary": {"runs": runs},
    }


def table_row(md: str, name: str) -> list[str]:
    """The cells (after the first) of the markdown table row whose first cell is `name`."""
    for line in md.splitlines():
        cells = [c.strip() for c in line.strip().strip("|").split(" | ")]
        if cells[0] == name:
            return cells[1:]
    raise AssertionError(f"no table row {name!r} in summary.md")


def ok_runs(result: dict[str, Any]) -> list[dict[str, Any]]:
    return [r for r in result["runs"] if not r["failed"]]


def assert_pngs(out: Path, min_bytes: int = 10_000) -> None:
    for name in PNG_NAMES:
        data = (out / name).read_bytes()
        assert data.startswith(PNG_SIGNATURE), name
        assert len(data) > min_bytes, (name, len(data))
    assert not list(out.glob(".*.tmp")), "temporary files left behind"


@pytest.fixture(scope="module")
def three_solvers() -> list[dict[str, Any]]:
    return [
        make_result("tdlt", seed=1, failed_reasons=("too few inliers", "too few inliers", None)),
        make_result("epnp", seed=2, failed_reasons=(LONG_REASON,) * 4, rotation=True),
        make_result("sqpnp", seed=3, rotation=True),
    ]


@pytest.fixture(scope="module")
def report(three_solvers: list[dict[str, Any]], tmp_path_factory: pytest.TempPathFactory) -> Path:
    return write_report(three_solvers, tmp_path_factory.mktemp("report") / "nested" / "out")


def test_writes_every_figure_and_the_summary(report: Path) -> None:
    assert report.name == SUMMARY_NAME
    assert report.parent.is_dir()
    assert_pngs(report.parent)
    md = report.read_text()
    assert md.startswith("# ")
    for name in PNG_NAMES:
        assert f"]({name})" in md


def test_table_has_one_column_per_solver_with_the_right_numbers(
    report: Path, three_solvers: list[dict[str, Any]]
) -> None:
    md = report.read_text()
    assert table_row(md, "statistic") == ["tdlt", "epnp", "sqpnp"]
    assert table_row(md, "runs") == ["60", "60", "60"]
    assert table_row(md, "failed fraction") == [
        f"{3 / 60:.3f} (3/60)",
        f"{4 / 60:.3f} (4/60)",
        f"{0:.3f} (0/60)",
    ]
    expected: dict[str, list[str]] = {
        k: []
        for k in (
            "horizontal error, median (m)",
            "horizontal error, p95 (m)",
            "3-D error, median (m)",
            "elapsed per run, mean (s)",
            "elapsed per run, std (s)",
            "elapsed per run, median (s)",
            "iterations, median",
            "elapsed per iteration, median (s)",
        )
    }
    for result in three_solvers:
        ok, runs = ok_runs(result), result["runs"]
        horiz = [np.hypot(r["error_cam_m"][0], r["error_cam_m"][2]) for r in ok]
        elapsed = [r["elapsed_s"] for r in runs]
        values = (
            np.median(horiz),
            np.percentile(horiz, 95),
            np.median([np.linalg.norm(r["error_cam_m"]) for r in ok]),
            np.mean(elapsed),
            np.std(elapsed, ddof=1),
            np.median(elapsed),
            np.median([r["iterations"] for r in runs]),
            np.median([r["elapsed_s"] / r["iterations"] for r in runs]),
        )
        for key, v in zip(expected, values, strict=True):
            expected[key].append(f"{v:.4g}")
    for key, cells in expected.items():
        assert table_row(md, key) == cells, key
    # the one divergent run per solver is kept here but left out of the covariances
    assert table_row(md, "outliers left out of the covariances") == ["1", "1", "1"]
    # rotation statistics only for the 6-DOF solvers
    assert table_row(md, "rotation error norm, median (deg)")[0] == "n/a"
    assert table_row(md, "rotation error norm, median (deg)")[1] != "n/a"


def test_failure_reasons_are_grouped_counted_and_truncated(report: Path) -> None:
    md = report.read_text()
    section = md.split("## Failure reasons", 1)[1].split("\n## ", 1)[0]
    assert table_row(section, "reason") == ["tdlt", "epnp", "sqpnp"]
    assert table_row(section, "too few inliers") == ["2", "0", "0"]
    assert table_row(section, "(no reason given)") == ["1", "0", "0"]
    long_rows = [line for line in section.splitlines() if line.startswith("| association")]
    assert len(long_rows) == 1
    cut = long_rows[0].split(" | ")[0].removeprefix("| ")
    assert cut.endswith("…")
    assert len(cut) <= 120
    assert long_rows[0].rstrip().endswith("| 0 | 4 | 0 |")


def summary_of(results: Any) -> str:
    """summary.md's text without drawing the figures (fast)."""
    return render_summary(load_batches(results))


def test_config_is_the_union_of_keys() -> None:
    a = make_result("tdlt", runs=8, seed=4)
    b = make_result("epnp", runs=8, seed=5, rotation=True)
    b["config"]["map_dem"] = "moon/ldem_4.img"
    md = summary_of([a, b])
    config = md.split("## Configuration", 1)[1].split("\n## ", 1)[0]
    assert table_row(config, "dem") == ["moon/gld100.tif", "moon/gld100.tif"]
    assert table_row(config, "map_dem") == ["", "moon/ldem_4.img"]
    assert table_row(config, "perturb_m") == ["200", "200"]


@pytest.mark.filterwarnings("error")
def test_single_result_without_rotation(tmp_path: Path) -> None:
    result = make_result("tdlt", runs=25, seed=6, failed_reasons=("no horizon in view",))
    (tmp_path / SUMMARY_NAME).write_text("stale")  # an earlier report is replaced
    (tmp_path / PNG_NAMES[0]).write_bytes(b"stale")
    summary = write_report(result, tmp_path)
    assert_pngs(tmp_path)
    assert sorted(p.name for p in tmp_path.iterdir()) == sorted([*PNG_NAMES, SUMMARY_NAME])
    md = summary.read_text()
    assert table_row(md, "statistic") == ["tdlt"]
    assert table_row(md, "failed fraction") == [f"{1 / 25:.3f} (1/25)"]
    assert table_row(md, "no horizon in view") == ["1"]


@pytest.mark.filterwarnings("error")
def test_zero_successful_runs_still_draws_everything(tmp_path: Path) -> None:
    dead = make_result("epnp", runs=5, seed=7, failed_reasons=("solver raised",) * 5)
    empty = {"solver": "sqpnp", "config": {}, "runs": []}
    good = make_result("tdlt", runs=12, seed=8)
    summary = write_report([dead, empty, good], tmp_path)
    assert_pngs(tmp_path)
    md = summary.read_text()
    assert table_row(md, "failed fraction") == ["1.000 (5/5)", "n/a (0 runs)", "0.000 (0/12)"]
    assert table_row(md, "horizontal error, median (m)")[:2] == ["n/a", "n/a"]
    assert table_row(md, "solver raised") == ["5", "0", "0"]
    # only failures, alone
    alone = tmp_path / "alone"
    write_report(dead, alone)
    assert_pngs(alone)


def test_duplicate_solvers_get_distinct_columns() -> None:
    md = summary_of([make_result("tdlt", runs=6, seed=9), make_result("tdlt", runs=6, seed=10)])
    assert table_row(md, "statistic") == ["tdlt #1", "tdlt #2"]


def test_a_run_without_errors_counts_as_failed() -> None:
    result = make_result("sqpnp", runs=6, seed=13, rotation=True)
    result["runs"][2]["error_cam_m"] = None  # not flagged failed, but nothing to measure
    md = summary_of(result)
    assert table_row(md, "failed fraction") == [f"{1 / 6:.3f} (1/6)"]
    assert table_row(md, "(no error recorded)") == ["1"]


@pytest.mark.parametrize(
    ("bad", "message"),
    [
        ({"runs": []}, "'solver'"),
        ({"solver": "tdlt"}, "'runs'"),
        ({"config": {}}, "'solver', 'runs'"),
        ([{"solver": "tdlt", "runs": []}, {"solver": "epnp"}], "#1 is missing required key"),
        ([], "non-empty"),
        ({"solver": "tdlt", "runs": {}}, "'runs' must be a list"),
        ({"solver": "tdlt", "runs": [1]}, "run 0: expected a dict"),
        ({"solver": "tdlt", "runs": [{"error_cam_m": [1, 2]}]}, "error_cam_m"),
    ],
)
def test_bad_input_raises_value_error(bad: Any, message: str, tmp_path: Path) -> None:
    with pytest.raises(ValueError, match=re.escape(message)):
        write_report(bad, tmp_path / "out")
    assert not (tmp_path / "out").exists()


def test_import_does_not_load_matplotlib() -> None:
    code = "import sys, horizon_nav.batch.report; print('matplotlib' in sys.modules)"
    out = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True, check=True)
    assert out.stdout.strip() == "False"
