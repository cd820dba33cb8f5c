"""The heading-advisor section of BENCHMARKS.md (issue 12): the predicted sigma against the
batch Monte Carlo at fixed sites and headings, the advisor's time on one core, and the time of
a region map made by ``horizon-nav plan``.

    python -m horizon_nav.planner.bench_plan --map bench_out/plan_map.json \\
        --kepler-map bench_out/kepler_118m.tif --workers 2 --out BENCHMARKS.md

The validation's JSON (every case and run) goes to ``--validation-json``; ``--from-json``
rewrites the section from an earlier one without running the Monte Carlo again.
"""

from __future__ import annotations

import argparse
import json
import math
import sys
import time
from pathlib import Path
from typing import Any

import numpy as np

GLD100 = "moon/gld100_taurus_serenitatis_18N30N_24E36E.tif"
KEPLER = "moon/kepler_lola_47m_ortho.tif"
GLD100_REGION = (25.0, 26.0, 30.0, 31.0)
KEPLER_REGION = (7.95, 8.30, -38.18, -37.84)
ADVISOR_GOAL_S = 0.300


def validation_sets(
    sites: int, runs: int, quantiles: tuple[float, ...] = (0.0, 0.5, 0.8)
) -> list[dict[str, Any]]:
    """The cases of the validation: (key, name, DEM, map, solver, noise, DEM term)."""
    base = dict(dem=GLD100, map_dem=None, region=GLD100_REGION, sites=sites, runs=runs,
                pixel=0.1, quantiles=quantiles, dem_error=False)  # fmt: skip
    return [
        {
            **base,
            "key": "exact",
            "name": "tdlt, attitude exact",
            "solver": "tdlt",
            "att": 0.0,
            "refine": False,
        },
        {
            **base,
            "key": "refined",
            "name": 'tdlt, 30" attitude refined (device)',
            "solver": "tdlt",
            "att": 30.0,
            "refine": True,
        },
        {
            **base,
            "key": "held",
            "name": 'tdlt, 25" attitude held',
            "solver": "tdlt",
            "att": 25.0,
            "refine": False,
        },
        {
            **base,
            "key": "epnp",
            "name": "epnp (6-DOF), attitude exact",
            "solver": "epnp",
            "att": 0.0,
            "refine": False,
        },
        {
            **base,
            "key": "dem",
            "name": "tdlt, map 118 m over 47 m truth (DEM term)",
            "dem": KEPLER,
            "map_dem": "KEPLER_MAP",
            "region": KEPLER_REGION,
            "solver": "tdlt",
            "att": 0.0,
            "refine": False,
            "dem_error": True,
            "sites": max(3, sites - 2),
            "runs": max(20, runs // 2),
            "quantiles": (0.0, 0.5),
        },
    ]


def run_validation(
    data: Path,
    *,
    kepler_map: Path | None,
    sites: int,
    runs: int,
    workers: int,
    scheduler: str | None,
    progress: bool,
    seed: int = 12,
    keys: list[str] | None = None,
    quantiles: tuple[float, ...] = (0.0, 0.5, 0.8),
) -> dict[str, Any]:
    from horizon_nav.core.planning import ErrorModel
    from horizon_nav.planner.validate import case_config, choose_cases, validate

    out: list[dict[str, Any]] = []
    for spec in validation_sets(sites, runs, quantiles):
        if keys and spec["key"] not in keys:
            continue
        dem = str(data / spec["dem"])
        map_dem = None
        if spec["map_dem"] == "KEPLER_MAP":
            if kepler_map is None or not kepler_map.is_file() or not Path(dem).is_file():
                print(f"skipped {spec['name']}: no --kepler-map / Kepler DEM", file=sys.stderr)
                continue
            map_dem = str(kepler_map)
        model = ErrorModel(attitude_sigma_arcsec=spec["att"], refine_attitude=spec["refine"],
                           dem_error=spec["dem_error"], pixel_sigma_px=spec["pixel"])  # fmt: skip
        cases = choose_cases(dem, region=spec["region"], sites=spec["sites"], seed=seed,
                             model=model, solver=spec["solver"], quantiles=spec["quantiles"],
                             map_dem=map_dem)  # fmt: skip
        cfg = case_config(dem=dem, cases=cases, runs=spec["runs"], solver=spec["solver"],
                          pixel_noise_px=spec["pixel"], attitude_noise_arcsec=spec["att"],
                          refine_attitude=spec["refine"], map_dem=map_dem, seed=seed)  # fmt: skip
        bar = None
        if progress:
            from tqdm import tqdm

            bar = tqdm(total=spec["runs"] * len(cases), unit="run", desc=spec["name"],
                       file=sys.stderr)  # fmt: skip

        def tick(done: int, bar: Any = bar) -> None:
            if bar is not None:
                bar.n = done
                bar.refresh()

        try:
            res = validate(cfg, dem_error=spec["dem_error"], workers=workers,
                           scheduler=scheduler, progress=tick)  # fmt: skip
        finally:
            if bar is not None:
                bar.close()
        res.pop("runs")
        out.append({"name": spec["name"], "quantiles": list(spec["quantiles"]), **res})
    return {"sets": out, "workers": workers}


def time_advisor(data: Path, repeats: int = 15) -> dict[str, Any]:
    """Median time of `advise_heading` (36 headings, one site) on one core, per solver."""
    from horizon_nav.batch.bench import SITE
    from horizon_nav.core.camera import paper_camera
    from horizon_nav.core.dem.site import load_site_terrain
    from horizon_nav.core.planning import ErrorModel, advise_heading

    terrain = load_site_terrain([data / GLD100], lat_deg=SITE[0], lon_deg=SITE[1],
                                radius_m=151_000.0)  # fmt: skip
    cam = paper_camera()
    out: dict[str, Any] = {"site": list(SITE), "repeats": repeats}
    for solver in ("tdlt", "epnp"):
        advise_heading(terrain, lat_deg=SITE[0], lon_deg=SITE[1], camera=cam, solver=solver)
        t = []
        for _ in range(repeats):
            t0 = time.perf_counter()
            adv = advise_heading(terrain, lat_deg=SITE[0], lon_deg=SITE[1], camera=cam,
                                 model=ErrorModel(), solver=solver)  # fmt: skip
            t.append(time.perf_counter() - t0)
        out[solver] = {"median_s": float(np.median(t)), "min_s": float(min(t)),
                       "max_s": float(max(t)), "best_azimuth_deg": adv.best_azimuth_deg,
                       "best_sigma_m": adv.best_sigma_horizontal_m}  # fmt: skip
    return out


def _g(v: float | None, unit: str = "") -> str:
    if v is None or not math.isfinite(v):
        return "n/a"
    return f"{v:.3g}{unit}"


def plan_section(
    validation: dict[str, Any],
    advisor: dict[str, Any] | None,
    plan_map: dict[str, Any] | None,
    *,
    commit: str,
    machine: str,
    commands: list[str],
) -> str:
    rows, case_rows = [], []
    all_r: list[float] = []
    for s in validation["sets"]:
        r = s["ratios"]
        cases = s["cases"]
        runs = sum(c["runs"] for c in cases)
        failed = sum(c["failed"] for c in cases)
        outl = sum(c["outliers"] for c in cases)
        if s["name"].startswith("tdlt"):  # the product's fix; 6-DOF is a bound (below)
            all_r += [c["ratio"] for c in cases if c["ratio"] is not None]
        if r.get("cases"):
            rows.append(
                f"| {s['name']} | {r['cases']} | {runs // max(len(cases), 1)} | "
                f"{r['median']:.2f} | {r['min']:.2f} .. {r['max']:.2f} | "
                f"{r['within_1_5x']}/{r['cases']} | {r['within_2x']}/{r['cases']} | "
                f"{r['within_3x']}/{r['cases']} | {100 * failed / max(runs, 1):.1f} % | "
                f"{100 * outl / max(runs - failed, 1):.1f} % |"
            )
        for c in cases:
            case_rows.append(
                f"| {s['name']} | {c['lat_deg']:.3f} N {c['lon_deg']:.3f} E | "
                f"{c['azimuth_deg']:.0f} | {_g(c['advisor_sigma_m'], ' m')} | "
                f"{_g(c['exact_sigma_m'], ' m')} | {_g(c['mc_sigma_m'], ' m')} | "
                f"{_g(c['ratio'])} | {c['failed']} / {c['outliers']} |"
            )
    from horizon_nav.planner.validate import ratio_summary

    tot = ratio_summary(all_r)  # type: ignore[arg-type]
    q = sorted({tuple(s.get("quantiles", ())) for s in validation["sets"]})
    quantiles = ", ".join("/".join(f"{v:g}" for v in t) for t in q) or "n/a"
    lines = [
        "## Heading advisor: predicted fix quality (issue 12)",
        "",
        f"- machine: {machine}; commit {commit}; Monte Carlo on {validation['workers']} "
        "worker processes",
        "- made by `make bench-plan`:",
        "",
        "```sh",
        *commands,
        "```",
        "",
        "### Predicted sigma against the batch Monte Carlo (fixed sites and headings)",
        "",
        "| set | cases | runs per case | median ratio | ratio min .. max | within 1.5x | "
        "within 2x | within 3x | runs failed | outliers left out |",
        "|---|---|---|---|---|---|---|---|---|---|",
        *rows,
    ]
    if tot.get("cases"):
        lines += [
            "",
            f"All {tot['cases']} TDLT cases: predicted / Monte Carlo sigma median "
            f"{tot['median']:.2f}, "
            f"within 1.5x in {tot['within_1_5x']} of {tot['cases']}, within 2x in "
            f"{tot['within_2x']} of {tot['cases']}, within 3x in {tot['within_3x']} of "
            f"{tot['cases']}.",
        ]
    lines += [
        "",
        "Ratio = the advisor's sigma (one 360 deg sweep, `advise_heading`) / the Monte Carlo "
        "sigma (RMS horizontal error about the truth of the runs that gave a fix, leaving out "
        "gross outliers: error > 5x the case's median, a wrong valley). Each run is the batch "
        "analysis' run (`horizon-nav batch`'s scenario and `locate_profile`, prior ±500 m) "
        "at the case's site and heading; sites uniform in 25-26 N 30-31 E (fixed seed), at each "
        f"the headings at quantiles {quantiles} of the advisor's sigma (0: the best, 0.5: the "
        "median). A DEM-term set (`--set dem`), when present, traces the truth on the 47 m "
        "Kepler DEM and predicts and locates on its 118 m resampling: the error there is a bias "
        "per case, so its Monte Carlo sigma is the RMS about the truth over the runs. The "
        "6-DOF prediction is the information of a free 6-DOF solve; the product's EPnP runs "
        "on the pairs of the attitude-aware fit and keeps part of the star attitude's "
        "information, so read that prediction as a conservative bound.",
        "",
        "<details><summary>every case</summary>",
        "",
        "| set | site | heading (deg) | advisor sigma | exact sigma (512 observed points) | "
        "Monte Carlo sigma | ratio | failed / outliers |",
        "|---|---|---|---|---|---|---|---|",
        *case_rows,
        "",
        "</details>",
    ]
    if advisor is not None:
        lines += ["", "### Timings", "", "| figure | median | spread (min .. max) | goal | met |",
                  "|---|---|---|---|---|"]  # fmt: skip
        for solver in ("tdlt", "epnp"):
            a = advisor[solver]
            met = "yes" if a["median_s"] <= ADVISOR_GOAL_S else "**no**"
            lines.append(
                f"| `advise_heading`, 36 headings at {advisor['site'][0]} N "
                f"{advisor['site'][1]} E, {solver} (one 360 deg sweep, 1536 azimuths) | "
                f"{1e3 * a['median_s']:.1f} ms | {1e3 * a['min_s']:.1f} .. "
                f"{1e3 * a['max_s']:.1f} ms | <= {1e3 * ADVISOR_GOAL_S:.0f} ms | {met} |"
            )
        if plan_map is not None:
            c = plan_map["config"]
            n = len(plan_map["sites"])
            km_lat = (c["region"][1] - c["region"][0]) * math.pi / 180.0 * 1737.4
            lines.append(
                f"| `horizon-nav plan`: {n} sites ({km_lat:.0f} km square at {c['step_m']:g} m), "
                f"{c['headings']} headings, {c['solver']}, {c['workers']} workers | "
                f"{plan_map['elapsed_s']:.1f} s | terrain load {plan_map['load_s']:.1f} s, "
                f"{1e3 * plan_map['median_site_s']:.0f} ms per site on one core | - | |"
            )
    lines += [
        "",
        "Model (`horizon_nav.core.planning.information`): the information of the normal "
        'residuals (pixel noise 0.1 px per observed point), the attitude (30" per axis) '
        "estimated within its prior or, held, propagated as a bias, and the DEM resolution: a "
        "horizon point's height is off by posting x slope / sqrt(12), imaged through its range, "
        "with the errors of points within one posting of each other taken as one; the same "
        "error under the observer biases the camera height. The advisor times were measured "
        "while other work shared the 2 cores; the device is a Cortex-A72, several times slower.",
    ]
    return "\n".join(lines)


def main(argv: list[str] | None = None) -> int:
    from horizon_nav.batch.bench import _commit, _data_dir, _machine
    from horizon_nav.batch.bench_batch import replace_section

    p = argparse.ArgumentParser(prog="python -m horizon_nav.planner.bench_plan",
                                description=__doc__,
                                formatter_class=argparse.RawDescriptionHelpFormatter)  # fmt: skip
    p.add_argument("--data", type=Path, help="data directory (default $HORIZON_NAV_DATA)")
    p.add_argument("--out", type=Path, default=Path("BENCHMARKS.md"))
    p.add_argument("--map", type=Path, help="a `horizon-nav plan` result: its time is reported")
    p.add_argument("--kepler-map", type=Path, help="the 118 m Kepler map (dem-resample)")
    p.add_argument("--validation-json", type=Path, help="write the validation here")
    p.add_argument(
        "--from-json",
        type=Path,
        nargs="+",
        help="reuse these validations (their sets in order) instead of running",
    )
    p.add_argument(
        "--set",
        action="append",
        choices=["exact", "refined", "held", "epnp", "dem"],
        help="run only these validation sets (default: all)",
    )
    p.add_argument(
        "--quantiles",
        type=float,
        nargs="+",
        default=[0.0, 0.5, 0.8],
        help="headings per site: these quantiles of the advisor's sigma",
    )
    p.add_argument("--sites", type=int, default=5)
    p.add_argument("--runs", type=int, default=100)
    p.add_argument("--workers", type=int, default=2)
    p.add_argument("--scheduler", metavar="ADDR")
    p.add_argument("--no-progress", action="store_true")
    p.add_argument("--command", action="append", default=[], help="command shown in the section")
    p.add_argument(
        "--validate-only",
        action="store_true",
        help="only run the validation into --validation-json (no section)",
    )
    args = p.parse_args(argv)
    data = _data_dir(args.data)
    if not (data / GLD100).is_file():
        raise SystemExit(f"benchmark DEM {data / GLD100} missing; pass --data")
    if args.from_json:
        parts = [json.loads(f.read_text()) for f in args.from_json]
        validation = {"sets": [s for d in parts for s in d["sets"]],
                      "workers": parts[0]["workers"]}  # fmt: skip
    else:
        validation = run_validation(data, kepler_map=args.kepler_map, sites=args.sites,
                                    runs=args.runs, workers=args.workers,
                                    scheduler=args.scheduler, progress=not args.no_progress,
                                    keys=args.set, quantiles=tuple(args.quantiles))  # fmt: skip
        if args.validation_json:
            args.validation_json.parent.mkdir(parents=True, exist_ok=True)
            args.validation_json.write_text(json.dumps(validation, indent=1))
        if args.validate_only:
            return 0
    advisor = time_advisor(data)
    plan_map = json.loads(args.map.read_text()) if args.map else None
    text = plan_section(validation, advisor, plan_map, commit=_commit(), machine=_machine(),
                        commands=args.command or ["make bench-plan"])  # fmt: skip
    args.out.write_text(replace_section(args.out, "plan", text))
    print(text)
    return 0


if __name__ == "__main__":
    sys.exit(main())
