"""The integrity section of BENCHMARKS.md, from `horizon-nav integrity` result files.

    python -m horizon_nav.batch.bench_integrity --region-of SRTM.tif      # a region inside
    python -m horizon_nav.batch.bench_integrity --out BENCHMARKS.md \\
        --results bench_out/integrity_gld100.json ... --reports bench_out/integrity_gld100 ... \\
        --command "make bench-integrity"

The runs take hours, so ``make bench-integrity`` runs them and this only summarises: one row
per result, the figures the runs were drawn with, and each result's Stanford diagram copied to
``docs/integrity/`` (committed, linked from the section).
"""

from __future__ import annotations

import argparse
import shutil
from pathlib import Path
from typing import Any

from horizon_nav.batch.integrity import (
    USABLE,
    after_retry,
    attitude_label,
    by_true_skyline,
    nees2_figures,
)

DOCS = Path("docs/integrity")


def region_of(path: str | Path, *, step: float = 0.02) -> tuple[float, float, float, float]:
    """The largest box (lat min, lat max, lon min, lon max) shrunk from the DEM's lat/lon
    bounds, in steps of ``step`` of its extent per side, whose corners and edge midpoints all
    lie inside the DEM (a projected DEM's bounding box has corners outside its data)."""
    from horizon_nav.core.dem.io import open_dem

    with open_dem(path) as src:
        c = src.coverage
        s, n, w, e = c.lat_south_deg, c.lat_north_deg, c.lon_west_deg, c.lon_east_deg
        f = step
        while f < 0.45:
            la0, la1 = s + f * (n - s), n - f * (n - s)
            lo0, lo1 = w + f * (e - w), e - f * (e - w)
            pts = [
                (la, lo)
                for la in (la0, 0.5 * (la0 + la1), la1)
                for lo in (lo0, 0.5 * (lo0 + lo1), lo1)
            ]
            if all(src.contains(la, lo) for la, lo in pts):
                return (round(la0, 4), round(la1, 4), round(lo0, 4), round(lo1, 4))
            f += step
    raise ValueError(f"{path}: no box inside the DEM's coverage holds its corners")


def _fmt(v: float | None, unit: str = "", digits: int = 3) -> str:
    return "n/a" if v is None else f"{v:.{digits}g}{unit}"


def _pct(v: float) -> str:
    return f"{100 * v:.1f} %"


def _case(d: dict[str, Any]) -> str:
    c = d["config"]
    parts = [Path(c["dem"]).name, c["stage"], c["body"], attitude_label(c)]
    if c.get("map_dem"):
        parts.append(f"map {Path(c['map_dem']).name}")
    if c.get("truth_dem"):
        parts.append(f"truth {Path(c['truth_dem']).name}")
    if c.get("seed"):  # another draw of the same case: a check on what was tuned on seed 0
        parts.append(f"seed {c['seed']}")
    return ", ".join(parts)


def _nees(mean: float | None, lo: float | None, hi: float | None) -> str:
    return "n/a" if mean is None or lo is None or hi is None else f"{mean:.3g} ({lo:.2f}-{hi:.2f})"


def row(d: dict[str, Any]) -> str:
    s, c = d["summary"], d["config"]
    runs = d.get("runs") or []
    nees = " / ".join(_nees(*nees2_figures(runs, st)) for st in (USABLE, ("ok",)))
    final = after_retry(runs) if runs else None
    retried = "-" if not final or not final["retried"] else (
        f"{final['retried']}: {_pct(final['availability'])}, {final['mi_count']} MI")  # fmt: skip
    n = max(s["runs"], 1)
    return (
        f"| {_case(d)} | {c.get('commit', '?')} | {s['runs']} | {_pct(s['availability'])} | "
        f"{s['mi_count']} ({_pct(s['mi_count'] / n)}) | {_pct(s['ambiguous_fraction'])} | "
        f"{_pct(s['fault_fraction'])} | {_pct(s.get('unavailable_fraction', 0.0))} | "
        f"{_fmt(s['median_horizontal_m'], ' m')} | {_fmt(s['p95_horizontal_m'], ' m')} | "
        f"{_fmt(s['median_hpl_m'], ' m')} | {nees} | {retried} | "
        f"{_fmt(s.get('median_elapsed_s'), ' s')} | "
        f"{', '.join(s.get('integrity_sources') or []) or 'n/a'} |"
    )


def _skyline_rows(results: list[dict[str, Any]]) -> list[str]:
    """The first presses split by where the true skyline lay (`integrity.by_true_skyline`),
    for the results whose runs record it."""
    rows = []
    for d in results:
        split = by_true_skyline(d.get("runs") or [])
        if not split:
            continue
        near, far = split.get("near"), split.get("far")
        near_s = "-" if near is None else f"{near['runs']}: {_pct(near['availability'])}"
        far_s = "-" if far is None else (
            f"{far['runs']}: {_pct(far['availability'])}, {far['mi_count']} MI, median "
            f"{_fmt(far['median_horizontal_m'], ' m')}, "
            f"p95 {_fmt(far['p95_horizontal_m'], ' m')}")  # fmt: skip
        rows.append(f"| {_case(d)} | {near_s} | {far_s} |")
    if not rows:
        return []
    return [
        "Where the true skyline lay (first presses). Near: the truth's skyline nearer than "
        "the device's near-horizon rule for the map (2 x its effective resolution): ground the "
        "map does not hold (a rise tens of metres off) hides the mapped horizon, and no fit "
        "can match it. Far: what the map can give.",
        "",
        "| case | near: runs, availability | far: runs, availability, MI, median, p95 |",
        "|---|---|---|",
        *rows,
        "",
    ]


def _figures(results: list[dict[str, Any]]) -> list[str]:
    """The realism figures of the first realistic result (what a default run draws)."""
    real = next((d for d in results if d["config"]["stage"] == "realistic"), None)
    if real is None:
        return []
    c = real["config"]
    t = c.get("truth_terrain") or {}
    cam = c.get("camera_uncertainty") or {}
    acc = c.get("map_vertical_accuracy")
    out = ["Realism (default), as drawn:", ""]
    if t.get("product"):
        out.append(_terrain_line(t))
    if cam:
        out.append(f"- focal length: {cam['focal_sigma_ppm']:.0f} ppm 1-sigma ({cam['source']})")
    out.append(
        "- attitude: the star (or Sun-and-gravity) chain through a 3-5 s slew of 40-70 deg, "
        "simulated IMU of the named profile (batch/attitude_chain.py)"
    )
    out.append("- pixels: sigma uniform in 0.1-0.3 px per run, the fit told it; prior ±500 m")
    opts = c.get("fit_options_set") or []
    dem = "the fit's DEM error: posting x slope / sqrt(12) per point (core/dem/height_error.py)"
    if t.get("relief_sigma_m") is not None:
        dem += f" plus the map's measured {t['relief_sigma_m']:.2g} m (core/dem/roughness.py)"
    elif isinstance(acc, dict):
        dem += f" plus the map's stated {acc['random_sigma_m']:g} m"
    out.append(f"- the fit is given: {', '.join(opts)}; {dem}")
    return [*out, ""]


def _terrain_line(t: dict[str, Any]) -> str:
    """The truth terrain as built: the relief's band, RMS and where its figure comes from."""
    craters = (f"{t['craters']} craters below the resolution (RMS {t['crater_rms_m']:.2g} m)"
               if t.get("craters") else "no craters")  # fmt: skip
    rough = t.get("roughness")
    if rough and "sub-resolution" in str(t.get("truth", "")):
        dev = ", ".join(f"{v:.0f} m at {lag:.0f} m" for lag, v in
                        zip(rough["lags_m"], rough["rms_difference_m"], strict=True))  # fmt: skip
        return (f"- terrain: the DEM plus {t['relief_sigma_m']:.2g} m RMS of relief in waves "
                f"shorter than its {rough['resolution_m']:g} m effective resolution (the "
                f"continuation of the map's own deviogram, {dev}: Hurst {rough['hurst']:.2f}; "
                f"at most {t['product']}'s stated {t['random_sigma_m']:g} m), made at "
                f"{t['fine_posting_m']:.3g} m over the region, {craters}")  # fmt: skip
    return (f"- terrain: the DEM plus {t['random_sigma_m']:g} m RMS fractal relief (Hurst "
            f"{t['hurst']:g}, corner {t['corner_m']:g} m; {t['product']}: "
            f"{t['accuracy_source']}), made at {t['fine_posting_m']:.3g} m over the region, "
            f"{craters}")  # fmt: skip


def _ablations(results: list[dict[str, Any]]) -> list[str]:
    """One table per result that holds an ablation (the first one of each set of runs)."""
    out: list[str] = []
    seen: set[str] = set()
    for d in results:
        ab = d.get("ablation")
        stats = ("runs", "availability", "mi_count", "median_horizontal_m", "nees2_mean")
        key = str([[st["summary"][k] for k in stats] for st in ab]) if ab else ""
        if not ab or key in seen:
            continue
        seen.add(key)
        out += [
            f"Ablation ({_case(d)}; the error sources switched on one after another, the same "
            f"{ab[0]['summary']['runs']} runs):",
            "",
            "| stage | availability | MI | median horizontal | p95 horizontal | median HPL | "
            "NEES mean |",
            "|---|---|---|---|---|---|---|",
        ]
        for st in ab:
            v = st["summary"]
            out.append(
                f"| {st['stage']} | {_pct(v['availability'])} | {v['mi_count']} | "
                f"{_fmt(v['median_horizontal_m'], ' m')} | "
                f"{_fmt(v['p95_horizontal_m'], ' m')} | {_fmt(v['median_hpl_m'], ' m')} | "
                f"{_fmt(v['nees2_mean'])} |"
            )
        out.append("")
    return out


def integrity_section(
    results: list[dict[str, Any]], *, figures: list[Path], commands: list[str], machine: str
) -> str:
    """The section's markdown (the Stanford diagrams already under ``docs/integrity``)."""
    lines = [
        "## Integrity: protection level against the error",
        "",
        f"- machine: {machine}",
        "- made by:",
        "",
        "```sh",
        *commands,
        "```",
        "",
        "| case | commit | runs | availability | MI (error > HPL) | ambiguous | fault | "
        "unavailable | median horizontal | p95 horizontal | median HPL | NEES mean "
        "(95 % bounds): usable / ok only | guided retries: availability after, MI | "
        "time per run | HPL from |",
        "|---|---|---|---|---|---|---|---|---|---|---|---|---|---|---|",
    ]
    lines += [row(d) for d in results]
    lines += ["", *_skyline_rows(results), *_figures(results), *_ablations(results)]
    lines += [
        "Availability: runs with a usable fix (status ok or ambiguous) / runs. MI: a usable "
        "fix whose horizontal error exceeds its HPL. Until the fit reports its own "
        "integrity, HPL = sqrt(largest eigenvalue of the 2x2 covariance) x "
        'sqrt(-2 ln 1e-4) ("covariance-only").',
        "",
    ]
    for fig in figures:
        lines += [f"![{fig.stem}]({fig.as_posix()})", ""]
    return "\n".join(lines) + "\n"


def main(argv: list[str] | None = None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    ap.add_argument("--region-of", type=Path, help="print a region inside this DEM and exit")
    ap.add_argument("--out", type=Path, help="BENCHMARKS.md to rewrite the section of")
    ap.add_argument("--results", nargs="*", type=Path, default=[])
    ap.add_argument(
        "--reports",
        nargs="*",
        type=Path,
        default=[],
        help="the --report directories (their stanford.png is copied to docs)",
    )
    ap.add_argument("--command", action="append", default=[], help="the command, shown")
    a = ap.parse_args(argv)
    if a.region_of is not None:
        print(" ".join(f"{v:g}" for v in region_of(a.region_of)))
        return 0
    if a.out is None or not a.results:
        ap.error("--out and --results are needed (or --region-of)")
    import json

    from horizon_nav.batch.bench import _machine
    from horizon_nav.batch.bench_batch import replace_section

    results = [json.loads(p.read_text()) for p in a.results]
    DOCS.mkdir(parents=True, exist_ok=True)
    figures = []
    for rep in a.reports:
        src = rep / "stanford.png"
        if src.is_file():
            dst = DOCS / f"{rep.name}_stanford.png"
            shutil.copyfile(src, dst)
            figures.append(dst)
    text = integrity_section(
        results, figures=figures, commands=a.command or ["make bench-integrity"], machine=_machine()
    )
    a.out.write_text(replace_section(a.out, "integrity", text))
    print(text)
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
