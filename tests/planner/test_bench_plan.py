"""The BENCHMARKS.md section writer of the heading advisor: only its own section changes."""

from __future__ import annotations

from pathlib import Path

from horizon_nav.batch.bench_batch import replace_section
from horizon_nav.planner.bench_plan import plan_section
from horizon_nav.planner.validate import ratio_summary


def _case(ratio: float) -> dict:  # type: ignore[type-arg]
    return {"lat_deg": 25.5, "lon_deg": 30.5, "azimuth_deg": 90.0, "advisor_sigma_m": ratio,
            "exact_sigma_m": ratio, "mc_sigma_m": 1.0, "ratio": ratio, "runs": 100, "failed": 1,
            "outliers": 2}  # fmt: skip


def test_section_reports_ratios_and_replaces_only_its_own(tmp_path: Path) -> None:
    cases = [_case(r) for r in (0.9, 1.2, 2.5)]
    ratios = ratio_summary([c["ratio"] for c in cases])
    one = {"name": "tdlt, attitude exact", "cases": cases, "ratios": ratios}
    validation = {"workers": 2, "sets": [one]}
    advisor = {"site": [25.5, 30.5], "tdlt": {"median_s": 0.08, "min_s": 0.07, "max_s": 0.1},
               "epnp": {"median_s": 0.4, "min_s": 0.3, "max_s": 0.5}}  # fmt: skip
    plan_map = {"config": {"region": [25.17, 25.83, 30.13, 30.87], "step_m": 500.0,
                           "headings": 36, "solver": "tdlt", "workers": 2},
                "sites": [{}] * 1681, "elapsed_s": 90.0, "load_s": 1.5,
                "median_site_s": 0.09}  # fmt: skip
    text = plan_section(validation, advisor, plan_map, commit="abc", machine="m", commands=["x"])
    assert "within 2x in 2 of 3" in text and "| 2/3 |" in text
    assert "| <= 300 ms | yes |" in text and "| <= 300 ms | **no** |" in text
    assert "1681 sites (20 km square at 500 m)" in text
    bench = tmp_path / "BENCHMARKS.md"
    bench.write_text("# Benchmarks\n\n<!-- section: batch -->\nkeep me\n<!-- end: batch -->\n")
    bench.write_text(replace_section(bench, "plan", text))
    bench.write_text(replace_section(bench, "plan", text.replace("abc", "def")))
    out = bench.read_text()
    assert "keep me" in out and out.count("<!-- section: plan -->") == 1 and "commit def" in out
