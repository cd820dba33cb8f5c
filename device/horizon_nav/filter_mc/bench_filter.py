"""The navigation-filter section of BENCHMARKS.md, from `horizon-nav filter-mc` results.

The statistics are recomputed from each file's run records (`summarise`), so a section can
show figures added after the runs were made.
"""

from __future__ import annotations

import json
from pathlib import Path
from typing import Any

import numpy as np

from horizon_nav.filter_mc.summary import summarise

PAPER_FILTERED_M = 50.0  # "filtered: position errors of 50 m or better"


def _f(v: float | None, digits: int = 3) -> str:
    return "n/a" if v is None else f"{v:.{digits}g}"


def _run_nees(runs: list[dict[str, Any]]) -> np.ndarray:
    return np.array([np.mean([e["nees"] for e in r["epochs"]]) for r in runs if r.get("epochs")])


def _held(d: dict[str, Any], s: dict[str, Any]) -> str:
    """Held ambiguous fixes and misleading ok fixes; '-' where the fixes carry no integrity
    (Gaussian fixes, or results made before the fixes recorded it)."""
    if d["fixes"] != "pipeline" or not any(
        "integrity" in e for r in d["run_records"] for e in r.get("epochs", [])
    ):
        return "-"
    return f"{100 * s['held_fixes_fraction']:.2f} % / {s['fix_mi']}"


def fixes_label(d: dict[str, Any]) -> str:
    """The fixes column: Gaussian, or pipeline with its set-up (results made before the
    realistic default were the ideal one)."""
    if d["fixes"] != "pipeline":
        return str(d["fixes"])
    c = d.get("config", {})
    if c.get("ideal", "imu" not in c):
        return "pipeline, ideal (map = truth)"
    # runs from before the device fused shared errors have no key: they were independent
    shared = "" if c.get("shared_fix_errors", False) else ", independent fixes"
    return f"pipeline, realistic ({c.get('imu', 'mems')}{shared})"


def _nees_reading(paths: list[Path]) -> str:
    """What the pipeline rows' NEES says, from the figures themselves."""
    words = []
    for p in paths:
        d = json.loads(p.read_text())
        if d["fixes"] != "pipeline":
            continue
        s = summarise(d["run_records"])
        lo, hi = s["nees_bounds"]
        if s["nees_mean"] < lo:
            how = "below its bounds: the filter is conservative (its sigma larger than its errors)"
        elif s["nees_mean"] > hi:
            how = "above its bounds: the filter is optimistic (errors larger than its sigma)"
        else:
            how = "inside its bounds"
        words.append(f"{d['scenario']} ({fixes_label(d)}): mean NEES {s['nees_mean']:.3g}, {how}")
    return ("With pipeline fixes, " + "; ".join(words) + ".") if words else ""


def filter_section(paths: list[Path], *, commit: str, machine: str, commands: list[str]) -> str:
    rows, goals = [], []
    for p in paths:
        d = json.loads(p.read_text())
        runs = d["run_records"]
        s = summarise(runs)
        per_run = _run_nees(runs)
        lo, hi = s["nees_bounds"]
        trimmed = (
            float(np.sort(per_run)[: int(0.95 * per_run.size)].mean()) if per_run.size else None
        )
        times = [e["fix_elapsed_s"] for r in runs for e in r["epochs"] if e["fix_elapsed_s"]]
        fix_time = "-"
        if d["fixes"] == "pipeline" and times:
            fix_time = f"{1e3 * float(np.median(times)):.0f} ms"
        h = s["final_error_horizontal_m"]
        final_h = [float(np.hypot(*r["epochs"][-1]["error_enu_m"][:2])) for r in runs
                   if r.get("epochs")]  # fmt: skip
        p99 = float(np.percentile(final_h, 99)) if final_h else None
        q = d["config"].get("accel_noise_horizontal")
        rows.append(
            f"| {d['scenario']} | {fixes_label(d)} | {_f(q)} | {s['runs_used']} | "
            f"{_f(h['median'])} m | "
            f"{_f(h['p95'])} m | {_f(p99)} m | {_f(s['final_error_3d_m']['median'])} m | "
            f"{_f(s['nees_mean'])} ({lo:.2f}-{hi:.2f}) | {_f(float(np.median(per_run)))} | "
            f"{_f(trimmed)} | {100 * s['nees_epochs_inside_fraction']:.0f} % | "
            f"{_f(s['nis_mean'])} | {100 * s['rejected_fixes_fraction']:.2f} % | "
            f"{100 * s['failed_fixes_fraction']:.2f} % | {s['resets']} | "
            f"{_held(d, s)} | {fix_time} | <= {PAPER_FILTERED_M:g} m |"
        )
        if d["fixes"] == "pipeline":
            ok_h = h["median"] is not None and h["median"] <= 3.0
            ok_n = lo <= s["nees_mean"] <= hi
            case = f"{d['scenario']}, {fixes_label(d)}"
            goals.append(f"| {case}: median horizontal after 60 s <= 3 m | "
                         f"{_f(h['median'])} m | {'yes' if ok_h else '**no**'} |")  # fmt: skip
            goals.append(f"| {case}: mean NEES inside the 95 % bounds | "
                         f"{_f(s['nees_mean'])} | {'yes' if ok_n else '**no**'} |")  # fmt: skip
    lines = [
        "## Navigation filter",
        "",
        f"- machine: {machine}; commit {commit}; 2 worker processes",
        "- made by `make bench-filter`:",
        "",
        "```sh",
        *commands,
        "```",
        "",
        "| scenario | fixes | process noise (m/s^1.5) | runs | final horizontal median | p95 | p99 "
        "| final 3-D median | "
        "mean NEES (95 % bounds) | median run NEES | mean NEES, worst 5 % of runs left out | "
        "epochs with mean NEES inside | mean NIS (3 dof) | fixes rejected | fixes failed | "
        "track resets | fixes held (ambiguous) / ok fixes beyond their HPL | time per fix | "
        "paper |",
        "|---|---|---|---|---|---|---|---|---|---|---|---|---|---|---|---|---|---|---|",
        *rows,
        "",
        "| goal | measured | met |",
        "|---|---|---|",
        *goals,
        "",
        "An image every 2 s for 60 s (31 fixes), GLD100 sites uniform in 25-26 N 30-31 E; the "
        "filter starts 100 m (1 sigma, horizontal) off. NEES is of the 6-dof state after each "
        "update; its 95 % bounds are those of a per-epoch mean over the runs. `pipeline` "
        "fixes run the horizon-profile fit (TDLT, attitude refined within its prior, "
        "ambiguity check on) on the horizon ray-traced at the true pose, with the filter's "
        "prediction as the prior and the fit's covariance as R. **Realistic** (the default, "
        "`filter_mc.realism`, the Integrity section's model): the truth is the DEM plus the "
        "relief it does not hold, the focal length off by a draw per run, 0.1-0.3 px, each "
        "image's attitude from a star image and a 3-5 s slew through the named IMU; "
        '**ideal** (`--ideal`): the map is the truth, 0.1 px, 5" attitude noise. '
        "A fix the fit reports `ambiguous` is held from the filter, as the device holds it "
        "(`core.integrity.filter_takes`); an `ok` fix whose error exceeds its HPL is "
        "misleading information. `gaussian` fixes are truth + N(0, R), R = diag(2, 1, 5 m) in "
        "the camera frame. " + _nees_reading(paths) + " Figures like the paper's Figs. 15-16 "
        "(`--report`): [traverse](docs/filter_mc/traverse/summary.md), "
        "[rotation](docs/filter_mc/rotation/summary.md).",
    ]
    return "\n".join(lines)
