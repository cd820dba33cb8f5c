"""The speed benchmark: fix compute over many sites, as distributions, beside the goals.

Medians hide the sites that cost a CM4 seconds. Here each case is a batch of fixes (the
horizon-profile fit from a 500 m prior on a horizon ray-traced at the true pose, the map the
truth) at random sites of a region: iterations and milliseconds per fix as median, p95 and
max, and the 512-point sweep at the worst of eight headings at the first sites. The image
stages (star ID, extraction) are timed by `bench_images`.
"""

from __future__ import annotations

import json
import math
import os
import statistics
import time
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import numpy as np
from tqdm import tqdm


@dataclass(frozen=True)
class SpeedCase:
    """One region of one DEM: ``runs`` fixes; ``body`` picks the goals it is held to."""

    label: str
    dem: str  # relative to the data directory
    region: tuple[float, float, float, float]
    runs: int
    body: str  # "moon" | "earth"


GLD100 = "moon/gld100_taurus_serenitatis_18N30N_24E36E.tif"
CASES = (
    SpeedCase("GLD100 Taurus-Serenitatis, wide", GLD100, (19.0, 29.0, 25.0, 35.0), 30, "moon"),
    # The Taurus-Littrow valley: the massifs' near, steep horizons are the slow fits.
    SpeedCase("GLD100 by the Taurus-Littrow massifs", GLD100, (19.9, 20.5, 30.4, 31.2), 20,
              "moon"),
    SpeedCase("Kepler LOLA 47 m", "moon/kepler_lola_47m_ortho.tif",
              (7.95, 8.30, -38.18, -37.84), 20, "moon"),
    SpeedCase("Big Tujunga SRTM 30 m (Earth)", "earth/srtm_bigtujunga30m_utm11.tif",
              (34.27, 34.37, -118.28, -118.02), 20, "earth"),
)  # fmt: skip
# Goals per fix (warm, one core here): the press's whole compute is held to 250 ms (Moon) and
# 400 ms (Earth) at p95; the batch fit to 100 ms median and 300 ms p95.
GOALS = {"moon": (0.100, 0.300), "earth": (None, 0.400)}
# What was measured before this benchmark existed (the speed goals' starting point).
BEFORE = {
    "moon": "unseen lunar DEM: 163 ms per fix, 10.1 ms per iteration",
    "earth": "6.6 s per fix, 122 ms per iteration",
}
SWEEP_GOAL_S = 5e-3
SWEEP_SITES = 4


def _pct(values: list[float], q: float) -> float:
    return float(np.percentile(values, q)) if values else math.nan


def _dist(values: list[float], scale: float = 1.0, fmt: str = "{:.0f}") -> str:
    if not values:
        return "-"
    v = [x * scale for x in values]
    return " / ".join(fmt.format(x) for x in (statistics.median(v), _pct(v, 95), max(v)))


def worst_heading_sweep(dem: Path, sites: list[tuple[float, float]]) -> list[float]:
    """Warm time (s) of a 512-point, 30 deg sweep at eight headings at each site."""
    from horizon_nav.core.dem.site import load_site_terrain
    from horizon_nav.core.horizon.predict import (
        HorizonOptions,
        horizon_profile,
        observer_above_ground,
    )

    out = []
    opts = HorizonOptions(method="sweep")
    for lat, lon in sites:
        terrain = load_site_terrain([dem], lat_deg=lat, lon_deg=lon, radius_m=155_000.0)
        obs = observer_above_ground(terrain, math.radians(lat), math.radians(lon))
        for c in range(0, 360, 45):
            az = np.radians(np.mod(c + np.linspace(-15.0, 15.0, 512), 360.0))
            horizon_profile(terrain, obs, az, opts)  # warm
            best = math.inf
            for _ in range(3):
                t0 = time.perf_counter()
                horizon_profile(terrain, obs, az, opts)
                best = min(best, time.perf_counter() - t0)
            out.append(best)
    return out


def run_case(case: SpeedCase, root: Path, workers: int, seed: int) -> dict[str, Any]:
    """The batch of one case and its sweep timings."""
    from horizon_nav.batch.runner import run_batch
    from horizon_nav.batch.scenario import BatchConfig

    dem = root / case.dem
    if not dem.is_file():
        raise FileNotFoundError(f"{dem} missing: pass --data or set HORIZON_NAV_DATA")
    config = BatchConfig(dem=str(dem), region=case.region, runs=case.runs, seed=seed)
    result = run_batch(config, workers=workers)
    runs = result["runs"]
    sites = [(r["lat_deg"], r["lon_deg"]) for r in runs[:SWEEP_SITES]]
    return {"case": case, "runs": runs, "sweep_s": worst_heading_sweep(dem, sites)}


def _row(res: dict[str, Any]) -> str:
    case: SpeedCase = res["case"]
    runs = res["runs"]
    ok = [r for r in runs if not r["failed"]]
    it = [float(r["iterations"]) for r in runs]
    preds = [float(r["predictions"]) for r in ok if r.get("predictions")]
    ms = [r["elapsed_s"] for r in runs]
    per_pred = [r["elapsed_s"] / r["predictions"] for r in ok if r.get("predictions")]
    goal_med, goal_p95 = GOALS[case.body]
    met = []
    if goal_med is not None:
        met.append(f"median <= {goal_med * 1e3:.0f} ms: "
                   f"{'yes' if statistics.median(ms) <= goal_med else '**no**'}")  # fmt: skip
    met.append(f"p95 <= {goal_p95 * 1e3:.0f} ms: {'yes' if _pct(ms, 95) <= goal_p95 else '**no**'}")
    sweep = res["sweep_s"]
    sw = (f"{statistics.median(sweep) * 1e3:.1f} / {max(sweep) * 1e3:.1f} ms"
          f" ({'yes' if max(sweep) <= SWEEP_GOAL_S else '**no**'})") if sweep else "-"  # fmt: skip
    failed = 1.0 - len(ok) / len(runs)
    return (
        f"| {case.label} | {len(runs)} | {failed:.0%} | {_dist(it)} | {_dist(preds)} | "
        f"{_dist(ms, 1e3)} | {_dist(per_pred, 1e3, '{:.1f}')} | {sw} | {'; '.join(met)} | "
        f"{BEFORE[case.body]} |"
    )


def speed_section(results: list[dict[str, Any]], *, commit: str, machine: str, load: float) -> str:
    """The BENCHMARKS.md section from `run_case` results (``load``: the 1-minute load average
    at the start; above the core count the times are inflated by whatever else ran)."""
    lines = [
        "## Speed: fix compute over many sites",
        "",
        f"- machine: {machine}; commit {commit}; 2 worker processes, one core each (times "
        f"are per fix on one core); load average {load:.1f} at the start",
        "- made by `make bench-speed` (`horizon-nav bench --speed`)",
        "",
        "| case | fixes | failed | iterations median / p95 / max | predictions median / p95 / "
        "max | ms per fix median / p95 / max | ms per prediction median / p95 / max | sweep 512 "
        "pts, 30 deg: median / worst heading (<= 5 ms) | goals | before |",
        "|---|---|---|---|---|---|---|---|---|---|",
        *[_row(r) for r in results],
        "",
        "A fix here is the horizon-profile fit (TDLT) from a prior 500 m off (uniform) on 512 "
        "horizon points ray-traced at the true pose with 0.1 px noise, the map the truth: its "
        "coarse grid, descents and ambiguity check, the part of a press that grows with the "
        "terrain. An iteration is one LM step of a descent (accepted or not); a prediction is "
        "one horizon prediction of any kind (coarse-grid points, LM trials, the ambiguity "
        "check's descents, the covariance): the work, and ms per prediction is a fix's time "
        "over its predictions (Python around the kernels included). The sweep column times "
        f"eight headings at the first {SWEEP_SITES} sites of each case (warm, best of 3). "
        "Goals: the whole press (star ID and extraction add about 45 ms, the Image pipeline "
        "section) p95 <= 250 ms on the Moon and <= 400 ms on Earth; the batch fit <= 100 ms "
        "median and <= 300 ms p95; the sweep <= 5 ms at the worst heading.",
        "",
    ]
    return "\n".join(lines)


def run_speed_section(*, data_dir: Path | None, out: Path, workers: int = 2,
                      seed: int = 7000) -> str:  # fmt: skip
    """Run every case and rewrite the ``speed`` section of ``out``."""
    from horizon_nav.batch.bench import _commit, _data_dir, _machine
    from horizon_nav.batch.bench_batch import replace_section

    root = _data_dir(data_dir)
    missing = sorted({str(root / c.dem) for c in CASES if not (root / c.dem).is_file()})
    if missing:  # say so before minutes of runs, not after
        raise FileNotFoundError(f"{', '.join(missing)} missing: pass --data or set "
                                "HORIZON_NAV_DATA")  # fmt: skip
    load = os.getloadavg()[0]
    results = []
    raw = Path("bench_out")
    raw.mkdir(exist_ok=True)
    for i, case in enumerate(tqdm(CASES, desc="bench speed", unit="case")):
        res = run_case(case, root, workers, seed)
        results.append(res)
        # the runs themselves, for a look at the slow ones (which sites, which phase)
        record = {"case": case.label, "runs": res["runs"], "sweep_s": res["sweep_s"]}
        (raw / f"speed_{i}.json").write_text(json.dumps(record, indent=1))
    text = speed_section(results, commit=_commit(), machine=_machine(), load=load)
    out.write_text(replace_section(out, "speed", text))
    return text
