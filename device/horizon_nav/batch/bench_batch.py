"""The batch-analysis section of BENCHMARKS.md, from `horizon-nav batch` result files.

BENCHMARKS.md holds marked sections (``<!-- section: NAME -->`` ... ``<!-- end: NAME -->``):
``horizon-nav bench`` rewrites the kernel timings, ``horizon-nav bench --batch FILE...`` this
table, each leaving the other alone. The batch runs take tens of minutes, so they are run by
``make bench-batch`` and only summarised here.
"""

from __future__ import annotations

import json
import re
from pathlib import Path
from typing import Any

# The paper's Table 2 (100 runs, M3 MacBook Pro, Python) and its batch spreads.
PAPER = {
    "tdlt": {"time_s": 1.04, "failed": 0.0, "spread": "order of 10 m"},
    "epnp": {"time_s": 0.667, "failed": 0.0, "spread": "sigma < 100 m, rotation ~1 deg"},
    "sqpnp": {"time_s": 8.11, "failed": 0.30, "spread": "like EPnP"},
}


def replace_section(path: Path, name: str, body: str) -> str:
    """``path``'s text with section ``name`` replaced by ``body`` (appended if absent)."""
    start, end = f"<!-- section: {name} -->", f"<!-- end: {name} -->"
    block = f"{start}\n{body.rstrip()}\n{end}"
    text = path.read_text() if path.exists() else "# Benchmarks\n"
    pattern = re.compile(re.escape(start) + r".*?" + re.escape(end), re.S)
    if pattern.search(text):
        return pattern.sub(lambda _m: block, text)
    return text.rstrip() + "\n\n" + block + "\n"


def _case(cfg: dict[str, Any]) -> str:
    parts = [Path(cfg["dem"]).name]
    if cfg.get("map_dem"):
        parts.append(f"map {Path(cfg['map_dem']).name}")
    if cfg.get("attitude_noise_arcsec"):
        parts.append(f'{cfg["attitude_noise_arcsec"]:g}" attitude')
    if cfg.get("refine_attitude"):
        parts.append("attitude refined")
    parts.append(f"prior ±{cfg['perturb_m']:g} m {cfg.get('prior_distribution', 'uniform')}")
    return ", ".join(parts)


def _fmt(v: float | None, unit: str = "", scale: float = 1.0, digits: int = 3) -> str:
    return "n/a" if v is None else f"{v * scale:.{digits}g}{unit}"


def _goals(results: list[dict[str, Any]]) -> list[str]:
    """The issue's goals against the matching results (only those present)."""

    def find(solver: str, *, realistic: bool, method: str = "profile") -> dict[str, Any] | None:
        for d in results:
            c = d["config"]
            if (d["solver"], d.get("method", "profile")) != (solver, method):
                continue
            if c.get("refine_attitude"):
                continue
            if bool(c.get("map_dem")) == realistic and c["perturb_m"] == 500.0:
                return d
        return None

    out = ["| goal | measured | met |", "|---|---|---|"]

    def row(goal: str, value: float | None, limit: float, unit: str, scale: float = 1.0) -> None:
        if value is None:
            return
        v = value * scale
        out.append(f"| {goal} | {v:.3g} {unit} | {'yes' if v <= limit else '**no**'} |")

    t = find("tdlt", realistic=False)
    if t:
        row("TDLT median horizontal <= 3 m", t["summary"]["median_horizontal_m"], 3.0, "m")
        row("TDLT p95 horizontal <= 10 m", t["summary"]["p95_horizontal_m"], 10.0, "m")
    for solver in ("tdlt", "epnp", "sqpnp"):
        d = find(solver, realistic=False)
        if d:
            s = d["summary"]
            row(f"{solver}: 0 % failed", s["failed_fraction"], 0.0, "%", 100.0)
            row(f"{solver}: <= 10 ms per iteration", s["median_elapsed_per_iteration_s"], 10.0,
                "ms", 1e3)  # fmt: skip
            row(f"{solver}: <= 100 ms per run (median)", s["median_elapsed_s"], 100.0, "ms", 1e3)
    for solver in ("epnp", "sqpnp"):
        d = find(solver, realistic=False)
        if d:
            row(f"{solver}: p95 horizontal below the paper's sigma < 100 m",
                d["summary"]["p95_horizontal_m"], 100.0, "m")  # fmt: skip
    r = find("tdlt", realistic=True)
    if r:
        row("realistic case median <= 15 m", r["summary"]["median_horizontal_m"], 15.0, "m")
    return out


def batch_section(paths: list[Path], *, commit: str, machine: str, commands: list[str]) -> str:
    rows = []
    results = []
    for p in paths:
        d = json.loads(p.read_text())
        results.append(d)
        s, cfg = d["summary"], d["config"]
        paper = PAPER.get(d["solver"], {})
        rows.append(
            f"| {_case(cfg)} | {d.get('method', 'profile')} | {d['solver']} | "
            f"{cfg.get('commit', 'before 3520ad0')} | {s['runs']} | "
            f"{100 * s['failed_fraction']:.1f} % | {_fmt(s['median_horizontal_m'], ' m')} | "
            f"{_fmt(s['p95_horizontal_m'], ' m')} | {_fmt(s['median_3d_m'], ' m')} | "
            f"{_fmt(s['median_elapsed_s'], ' ms', 1e3)} | {_fmt(s['median_iterations'])} | "
            f"{_fmt(s['median_elapsed_per_iteration_s'], ' ms', 1e3)} | "
            f"{paper.get('spread', '-')}; {100 * paper.get('failed', 0):.0f} % failed; "
            f"{paper.get('time_s', float('nan')):g} s/run |"
        )
    lines = [
        "## Batch analysis (issue 3)",
        "",
        f"- machine: {machine}; commit {commit}; 2 worker processes, one core each "
        "(times are per run on one core)",
        "- made by `make bench-batch`:",
        "",
        "```sh",
        *commands,
        "```",
        "",
        "| case | method | solver | commit | runs | failed | median horizontal | p95 horizontal | "
        "median 3-D | median time per run | median iterations | median time per iteration | "
        "paper |",
        "|---|---|---|---|---|---|---|---|---|---|---|---|---|",
        *rows,
        "",
        *_goals(results),
        "",
        "Figures (the paper's Figs. 8-13 and Table 2) for the three 2,500-run GLD100 batches: "
        "[docs/batch_gld100/summary.md](docs/batch_gld100/summary.md) (`horizon-nav batch "
        "--report`, or `write_report` on the three JSON files).",
        "",
        "Goals (issue 3): TDLT median horizontal <= 3 m and p95 <= 10 m; EPnP and SQPnP at least "
        "as good as the paper's; 0 % failed; <= 10 ms per iteration and <= 100 ms per run on "
        'one core; realistic case (map DEM != truth DEM, 25" attitude noise) median <= 15 m. '
        "An iteration of `profile` is one horizon prediction at the observed pixels' azimuths + "
        "one solve; a run also holds the coarse-start grid (25 predictions of 24 points, more "
        "when it refines) and, when a start ends in a wrong valley, further starts. A failed "
        "run is one whose final solve the gates reject (reprojection RMS > 2 px): the fix is "
        "reported as failed, never as a position. `paper` is the paper's bootstrap (20 "
        "predictions at the current pose, each followed by GNC association and the solver) as "
        "implemented here (`horizon_nav.core.locate` + `associate_gnc`); its time per run was "
        "measured while other work shared the CPU.",
    ]
    return "\n".join(lines)
