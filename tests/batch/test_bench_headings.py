"""The heading benchmark: one real site pressed both ways, and the section's figures."""

from __future__ import annotations

import math
from pathlib import Path

from horizon_nav.batch.bench_headings import (
    CASES,
    HEADINGS,
    format_section,
    run_site,
    summarise,
)


def _press(
    status: str,
    error: float | None,
    hpl: float | None,
    fault: str | None = None,
    withheld: float | None = None,
) -> dict:  # type: ignore[type-arg]
    return {"azimuth_deg": 10.0, "status": status, "fault": fault, "hpl_m": hpl,
            "error_m": error, "withheld_error_m": withheld}  # fmt: skip


def test_the_figures_count_faults_and_misleading_fixes() -> None:
    away0, away1, away2 = (
        _press("ok", 3.0, 50.0),
        _press("fault", None, 99.0, "attitude", 300.0),
        _press("ok", 5.0, 40.0),
    )
    adv0, adv1, adv2 = (
        _press("ok", 2.0, 9.0),
        _press("ambiguous", 20.0, 10.0),
        _press("unavailable", None, None),
    )
    recs = [
        {"presses": {HEADINGS[0]: a, HEADINGS[1]: b}}
        for a, b in ((away0, adv0), (away1, adv1), (away2, adv2))
    ]
    away, advised = summarise(recs, HEADINGS[0]), summarise(recs, HEADINGS[1])
    assert away["availability"] == 2 / 3 and away["faults"] == {"attitude": 1}
    assert away["withheld_median_m"] == 300.0 and away["mi"] == 0
    assert away["median_m"] == 4.0 and away["max_m"] == 5.0 and away["median_hpl_m"] == 45.0
    assert advised["availability"] == 2 / 3 and advised["mi"] == 1  # 20 m beyond its 10 m
    text = format_section([(CASES[0], recs)], seed=1, sites=3, machine="m", commit="c")
    assert "| 1 attitude (300 m) |" in text and "the map is the truth" in text


def test_one_site_is_pressed_both_ways(gld100_path: Path) -> None:
    cfg = {"dem": str(gld100_path), "box": (25.4, 25.6, 30.4, 30.6), "radius_m": 60e3,
           "seed": 5}  # fmt: skip
    rec = run_site(cfg, 0)
    away, advised = rec["presses"][HEADINGS[0]], rec["presses"][HEADINGS[1]]
    off = abs((away["azimuth_deg"] - rec["sun_azimuth_deg"] + 180.0) % 360.0 - 180.0)
    assert math.isclose(off, 180.0, abs_tol=1e-6)
    assert advised["azimuth_deg"] is not None
    for p in (away, advised):
        assert p["status"] in ("ok", "ambiguous", "fault", "unavailable")
        if p["status"] in ("ok", "ambiguous"):
            assert p["error_m"] is not None and p["error_m"] < 500.0
