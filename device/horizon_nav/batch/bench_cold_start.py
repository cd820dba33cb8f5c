"""The cold-start section of BENCHMARKS.md: what a new install costs before its first fix.

Three figures, each in fresh processes:

1. **Compile**: `horizon-nav warm-up --sim` on an empty numba cache (what ``make setup`` and
   the image's install.sh pay once per install or upgrade), and the same again on the cache
   it left (what every service start pays).
2. **First press after start** is in the device section (its first press against the rest).
3. **A newcomer's first `make demo`**: a fresh clone of this repository with empty caches
   (uv, numba, the built-in terrain), wall time to the fix, the start-up inside it.
4. **The CLI's first kernel calls**: `horizon-nav locate` on one simulated bundle in a fresh
   process against the same press a second time in one process: what each stage pays for
   being first (loading its compiled kernels from the cache, first-touch of the DEM).
"""

from __future__ import annotations

import json
import os
import shutil
import subprocess
import sys
import tempfile
import time
from pathlib import Path
from typing import Any

from horizon_nav.batch.bench import _commit, _machine
from horizon_nav.batch.bench_batch import replace_section

ROOT = Path(__file__).resolve().parents[3]


def _warm_up(cache: Path) -> dict[str, Any]:
    env = {**os.environ, "NUMBA_CACHE_DIR": str(cache)}
    t0 = time.perf_counter()
    done = subprocess.run([sys.executable, "-m", "horizon_nav.cli", "warm-up", "--sim",
                           "--json", "--no-progress"], env=env, check=True,
                          capture_output=True, text=True)  # fmt: skip
    report: dict[str, Any] = json.loads(done.stdout)
    report["process_s"] = time.perf_counter() - t0
    return report


def _fresh_clone_demo(work: Path) -> dict[str, Any]:
    """``make demo`` in a fresh clone with empty caches; its wall time and summary."""
    clone = work / "clone"
    subprocess.run(["git", "clone", "-q", str(ROOT), str(clone)], check=True)
    env = {k: v for k, v in os.environ.items() if not k.startswith(("VIRTUAL_ENV", "UV_"))}
    env |= {"XDG_CACHE_HOME": str(work / "xdg"), "NUMBA_CACHE_DIR": str(work / "numba")}
    env.pop("HORIZON_NAV_CACHE", None)  # the demo's default: under XDG_CACHE_HOME
    t0 = time.perf_counter()
    done = subprocess.run(["make", "demo"], cwd=clone, env=env, capture_output=True, text=True)
    wall = time.perf_counter() - t0
    summary_path = clone / "demo_out" / "summary.json"
    summary = json.loads(summary_path.read_text()) if summary_path.exists() else {}
    return {"exit": done.returncode, "wall_s": wall, "summary": summary,
            "tail": done.stdout[-2000:] + done.stderr[-2000:]}  # fmt: skip


FIRST_LOCATE_SITE = ("moon/gld100_taurus_serenitatis_18N30N_24E36E.tif", 25.5, 30.5, 200.0)
# The stages a press times (`locate_bundle`'s elapsed_s) and the goal for what being first
# may add to them together.
LOCATE_STAGES = ("load", "stars", "imu", "horizon", "solve")
FIRST_CALL_GOAL_S = 0.3

_TWICE = """
import json, sys
from pathlib import Path
from horizon_nav.commands.capture import locate
runs = [locate(bundle_dir=Path(sys.argv[1]), dem=Path(sys.argv[2]), prior_lat_deg=None,
               prior_lon_deg=None, prior_sigma_m=100.0, solver="tdlt", write_result=False)
        for _ in range(1 + int(sys.argv[3]))]
print(json.dumps([r["elapsed_s"] for r in runs[1:]]))
"""
REPEATS = 3  # fresh processes (after the one that builds the star cache) and warm presses


def _stage_minima(runs: list[dict[str, float]]) -> dict[str, float]:
    """Per stage the least of several runs: what the stage costs, not what else ran."""
    return {k: min(r.get(k, 0.0) for r in runs) for k in runs[0]}


def _first_locate(work: Path, data_dir: Path | None) -> dict[str, Any] | None:
    """Stage times of `horizon-nav locate` in a fresh process (the second such process: the
    first also builds the star database cache) and of the same press again in one process;
    None without the shared GLD100 DEM."""
    from horizon_nav.batch.bench import _data_dir

    rel, lat, lon, az = FIRST_LOCATE_SITE
    dem = _data_dir(data_dir) / rel
    if not dem.is_file():
        return None
    bundle = work / "first-locate"
    cli = [sys.executable, "-m", "horizon_nav.cli"]
    subprocess.run([*cli, "simulate", "--dem", str(dem), "--lat", str(lat), "--lon", str(lon),
                    "--azimuth-deg", str(az), "--out", str(bundle)], check=True,
                   capture_output=True)  # fmt: skip
    fresh: list[dict[str, float]] = []
    walls = []
    for i in range(1 + REPEATS):
        t0 = time.perf_counter()
        done = subprocess.run([*cli, "locate", str(bundle), "--dem", str(dem), "--json"],
                              check=True, capture_output=True, text=True)  # fmt: skip
        if i > 0:  # the first process also builds the star database cache
            walls.append(time.perf_counter() - t0)
            fresh.append(json.loads(done.stdout)["elapsed_s"])
    done = subprocess.run([sys.executable, "-c", _TWICE, str(bundle), str(dem), str(REPEATS)],
                          check=True, capture_output=True, text=True)  # fmt: skip
    warm = json.loads(done.stdout.strip().splitlines()[-1])
    return {"fresh": _stage_minima(fresh), "warm": _stage_minima(warm), "wall_s": min(walls)}


def run_cold_start_section(*, out: Path, fresh_clone: bool = True,
                           data_dir: Path | None = None) -> str:  # fmt: skip
    work = Path(tempfile.mkdtemp(prefix="hn-bench-cold-"))
    try:
        cold = _warm_up(work / "numba-cold")
        warm = _warm_up(work / "numba-cold")
        first = _first_locate(work, data_dir)
        demo = _fresh_clone_demo(work) if fresh_clone else None
    finally:
        shutil.rmtree(work, ignore_errors=True)
    return _format(cold, warm, demo, out, first)


def _first_locate_lines(first: dict[str, Any] | None) -> list[str]:
    if first is None:
        return ["The CLI's first kernel calls: not measured (the shared GLD100 DEM is missing: "
                "set HORIZON_NAV_DATA).", ""]  # fmt: skip
    fresh, warm = first["fresh"], first["warm"]
    extra = {k: fresh.get(k, 0.0) - warm.get(k, 0.0) for k in LOCATE_STAGES}
    total = sum(max(v, 0.0) for v in extra.values())  # a stage's noise hides no other's cost
    rel, lat, lon, az = FIRST_LOCATE_SITE
    return [
        f"The CLI's first kernel calls: `horizon-nav locate` on one simulated press ({lat} N "
        f"{lon} E, heading {az:.0f} deg, {Path(rel).name}) in a fresh process "
        f"({first['wall_s']:.1f} s wall, Python's imports included) against the same press "
        f"again in one process, each stage the least of {REPEATS}. Being first costs "
        f"**{total:.2f} s** over the stages (goal <= {FIRST_CALL_GOAL_S} s: "
        f"{'met' if total <= FIRST_CALL_GOAL_S else '**not met**'}).",
        "",
        "| stage | fresh process | second press, same process | being first |",
        "|---|---|---|---|",
        *[_stage_row(k, fresh, warm) for k in LOCATE_STAGES],
        "",
    ]


def _stage_row(stage: str, fresh: dict[str, float], warm: dict[str, float]) -> str:
    f, w = fresh.get(stage, 0.0), warm.get(stage, 0.0)
    return f"| {stage} | {f * 1e3:.0f} ms | {w * 1e3:.0f} ms | {(f - w) * 1e3:+.0f} ms |"


def _format(cold: dict[str, Any], warm: dict[str, Any], demo: dict[str, Any] | None,
            out: Path, first: dict[str, Any] | None = None) -> str:  # fmt: skip
    rows = [f"| {s['name']} | {s['compile_s']:.0f} s | {s['load_s']:.2f} s |"
            for s in cold["steps"]]  # fmt: skip
    lines = [
        "## Cold start: compile, start-up, a newcomer's first demo",
        "",
        f"- machine: {_machine()}; commit {_commit()}",
        "- made by `make bench-cold-start` (`horizon-nav bench --cold-start`)",
        "",
        f"Compiling every kernel on an empty cache (`horizon-nav warm-up --sim`, as `make setup`"
        f" and install.sh run it, kernel groups in parallel processes): **{cold['process_s']:.0f}"
        f" s** wall. Loading them from that cache, as every service start does: "
        f"**{warm['process_s']:.1f} s** (of which {warm['total_s']:.1f} s in the warm-up, the "
        "rest Python's imports). A cache left by other software is discarded first.",
        "",
        "| kernel group | compile (own process, in parallel) | load from the cache |",
        "|---|---|---|",
        *rows,
        "",
        *_first_locate_lines(first),
    ]
    if demo is not None:
        s = demo["summary"]
        ok = demo["exit"] == 0 and s.get("ok")
        lines += [
            "A newcomer's first `make demo` (a fresh clone, empty uv, numba and terrain caches; "
            "uv itself installed): "
            + (f"**{demo['wall_s']:.0f} s** wall, exit 0, the fix {s['error_horizontal_m']:.1f} m "
               f"from the truth; inside it the service's start-up took {s['startup_s']:.1f} s "
               f"(the kernels were compiled by `make setup` before) and the press "
               f"{s['elapsed_s']:.1f} s. Goal: <= 180 s."
               if ok else f"**failed** (exit {demo['exit']}): {demo['tail'][-400:]}"),
            "",
        ]  # fmt: skip
    text = "\n".join(lines)
    out.write_text(replace_section(out, "cold-start", text))
    return text
