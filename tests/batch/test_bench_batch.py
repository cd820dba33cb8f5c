"""BENCHMARKS.md sections: each writer replaces its own section only."""

from __future__ import annotations

import json
from pathlib import Path

from horizon_nav.batch.bench_batch import batch_section, replace_section


def test_sections_replace_only_themselves(tmp_path: Path) -> None:
    path = tmp_path / "B.md"
    path.write_text(replace_section(path, "kernels", "kernel table v1"))
    path.write_text(replace_section(path, "batch", "batch table v1"))
    path.write_text(replace_section(path, "kernels", "kernel table v2"))
    text = path.read_text()
    assert "kernel table v2" in text and "kernel table v1" not in text
    assert "batch table v1" in text
    assert text.index("kernels -->") < text.index("batch -->")
    assert text.count("<!-- section: kernels -->") == 1


def test_batch_section_rows(tmp_path: Path) -> None:
    result = {
        "solver": "tdlt",
        "method": "profile",
        "config": {"dem": "/x/gld100.tif", "map_dem": None, "perturb_m": 500.0,
                   "prior_distribution": "uniform", "attitude_noise_arcsec": 0.0},
        "summary": {"runs": 10, "failed_fraction": 0.1, "median_horizontal_m": 1.234,
                    "p95_horizontal_m": 9.0, "median_3d_m": 1.3, "median_elapsed_s": 0.12,
                    "median_iterations": 7.0, "median_elapsed_per_iteration_s": 0.008},
    }  # fmt: skip
    p = tmp_path / "r.json"
    p.write_text(json.dumps(result))
    text = batch_section([p], commit="abc", machine="m", commands=["make bench-batch"])
    row = next(line for line in text.splitlines() if line.startswith("| gld100.tif"))
    expected = "| tdlt | before 3520ad0 | 10 | 10.0 % | 1.23 m | 9 m | 1.3 m | 120 ms | 7 | 8 ms |"
    assert expected in row
    assert "make bench-batch" in text
