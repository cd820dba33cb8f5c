"""The rendered-press integrity check: one press end to end, and the summary's counts."""

from __future__ import annotations

import math

import pytest

from horizon_nav.batch import rendered_integrity as ri
from horizon_nav.batch.bench_headings import CASES


def test_the_summary_counts_misleading_fixes_and_the_nees_tail() -> None:
    recs = [
        {"status": "ok", "error_m": 5.0, "hpl_m": 10.0, "nees2": 1.0},
        {"status": "ambiguous", "error_m": 30.0, "hpl_m": 20.0, "nees2": 12.0},  # beyond its HPL
        {"status": "fault", "error_m": None, "hpl_m": 50.0, "nees2": None},
        {"status": "ok", "error_m": 2.0, "hpl_m": None, "nees2": 0.5},  # no HPL: unbounded
    ]
    s = ri.summarise(recs)
    assert s["usable"] == 3 and math.isclose(s["availability"], 0.75)
    assert s["mi"] == 1 and s["nees2_beyond_99"] == 1
    assert math.isclose(s["max_error_over_hpl"], 1.5)


@pytest.mark.usefixtures("builtin_cache")
def test_one_rendered_press_on_the_demo_terrain_is_scored_against_its_truth() -> None:
    case = CASES[0]
    cfg = {"dem": None, "box": list(case.box), "radius_m": case.radius_m, "seed": 8}
    r = ri.run_one(cfg, 0)  # seed 8 run 0: a usable fix a few metres off
    assert r["status"] in ("ok", "ambiguous"), r["reason"]
    assert r["error_m"] is not None and r["error_m"] < 20.0
    assert r["hpl_m"] is not None and r["error_m"] <= r["hpl_m"]
    assert r["nees2"] is not None and math.isfinite(r["nees2"])
    assert 0.0 <= r["azimuth_deg"] < 360.0


@pytest.mark.usefixtures("builtin_cache")
def test_a_press_that_stopped_in_a_well_across_the_fit_finds_the_truth() -> None:
    """Seed 8 run 50: near ridges 1.3 km off on one side of the view, far ones 25 km on the
    other. The fit stopped in a well 56 m from the truth's (its residuals 0.085 px against
    0.054 at the truth), accepted and ok inside an HPL of 41 m: misleading. The starts along
    the covariance's strong axis (`profile_fit.fit._along_axes`) find the truth's well."""
    case = CASES[0]
    cfg = {"dem": None, "box": list(case.box), "radius_m": case.radius_m, "seed": 8}
    r = ri.run_one(cfg, 50)
    assert r["status"] in ("ok", "ambiguous"), r["reason"]
    assert r["error_m"] is not None and r["error_m"] < 5.0
    assert r["hpl_m"] is not None and r["error_m"] <= r["hpl_m"]
