"""The cold-start section of BENCHMARKS.md: what a new install costs before its first fix.

Three figures, each in fresh processes:

1. **Compile**: `horizon-nav warm-up --sim` on an empty numba cache (what ``make setup`` and
   the image's install.sh pay once per install or upgrade), and the same again on the cache
   it left (what every service start pays).
2. **First press after start** is in the device section (its first press against the rest).
3. **A newcomer's first `make demo`**: a fresh clone of this repository with empty caches
   (uv, numba, the built-in terrain), wall time to the fix, the start-up inside it.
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


def run_cold_start_section(*, out: Path, fresh_clone: bool = True) -> str:
    work = Path(tempfile.mkdtemp(prefix="hn-bench-cold-"))
    try:
        cold = _warm_up(work / "numba-cold")
        warm = _warm_up(work / "numba-cold")
        demo = _fresh_clone_demo(work) if fresh_clone else None
    finally:
        shutil.rmtree(work, ignore_errors=True)
    return _format(cold, warm, demo, out)


def _format(cold: dict[str, Any], warm: dict[str, Any], demo: dict[str, Any] | None,
            out: Path) -> str:  # fmt: skip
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
