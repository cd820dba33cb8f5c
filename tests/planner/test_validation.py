"""The predicted sigma against a small batch Monte Carlo at fixed sites and headings on
GLD100 (the full validation is `make bench-plan`, BENCHMARKS.md)."""

from __future__ import annotations

from pathlib import Path

from horizon_nav.planner.validate import case_config, summarise_case, validate

# Two cases the full validation also holds good agreement on: a far horizon and a nearer one.
CASES = [(25.51182, 30.95046, 220.0), (25.14416, 30.94865, 20.0)]


def test_prediction_matches_a_small_monte_carlo(gld100_path: Path) -> None:
    cfg = case_config(dem=str(gld100_path), cases=CASES, runs=30, seed=3, max_range_m=150_000.0)
    res = validate(cfg, dem_error=False, workers=1)
    for c in res["cases"]:
        assert c["failed"] <= 2, c
        # 30 runs: the Monte Carlo sigma itself is known to about +-10 %
        assert 0.6 <= c["ratio"] <= 1.6, c
        assert 0.8 <= c["advisor_sigma_m"] / c["exact_sigma_m"] <= 1.25, c
    assert res["ratios"]["within_1_5x"] == len(CASES)


def test_case_summary_leaves_out_gross_outliers() -> None:
    recs = [{"failed": False, "error_en_m": [0.1 * (i % 3 - 1), 0.1]} for i in range(20)]
    recs += [{"failed": False, "error_en_m": [500.0, 0.0]}, {"failed": True, "error_en_m": None}]
    s = summarise_case(recs)
    assert s["runs"] == 22 and s["failed"] == 1 and s["outliers"] == 1
    assert s["mc_sigma_m"] < 0.2 < s["mc_sigma_all_m"]
