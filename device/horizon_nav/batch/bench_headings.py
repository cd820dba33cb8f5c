"""Which way to face, on rendered presses: the heading advisor against the stars' azimuth.

The integrity benchmark renders no image, so it cannot see what light does to a view. Here
each site is pressed twice with the same device, time and prior: facing away from the Sun
(the stars' azimuth, the press with the advisor off) and facing the heading the device
suggests (`appliance.runner`'s rule: `core.planning.far_view.retry_heading` among headings
away from the Sun, far enough for the map, their crests lit). Each press is rendered
(`sim.scenario.simulate_capture`: star image, MEMS slew, horizon image with the Sun's light
and shadows) and located by `locate_bundle`, as `horizon-nav locate` does.

Per site (drawn from (seed, index)): a point in the case's box, a time with the Sun 8-45 deg
up, the BOM's MEMS part sky-calibrated (a simulated 10-image session of that device's unit),
a prior 400 m off. The map is the truth here (labelled so): the realistic map error is the
integrity benchmark's. ``horizon-nav bench --headings`` writes the ``headings`` section.
"""

from __future__ import annotations

import json
import math
import statistics
import tempfile
from collections.abc import Sequence
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import numpy as np
from numpy.typing import NDArray

START_NS = 1_798_761_600_000_000_000  # 2027-01-01
HEADINGS = ("away from the Sun", "advised")
PRIOR_OFFSET_M = 400.0


@dataclass(frozen=True)
class HeadingCase:
    label: str
    dem: str | None  # relative to the data directory; None: the built-in terrain
    box: tuple[float, float, float, float]  # lat min, max, lon min, max (deg)
    radius_m: float


CASES = (
    HeadingCase("demo terrain (built-in, procedural)", None, (25.3, 25.7, 30.3, 30.7), 120e3),
    HeadingCase(
        "GLD100 25-26 N 30-31 E",
        "moon/gld100_taurus_serenitatis_18N30N_24E36E.tif",
        (25.0, 26.0, 30.0, 31.0),
        175e3,
    ),
)
_TERRAIN: dict[str, Any] = {}  # per worker process: the case's terrain, loaded once


def _terrain(cfg: dict[str, Any]) -> Any:
    from horizon_nav.commands.terrain_source import choose_terrain
    from horizon_nav.core.dem.site import load_site_terrain

    key = str(cfg["dem"])
    if key not in _TERRAIN:
        paths = [cfg["dem"]] if cfg["dem"] else list(choose_terrain(None).paths)
        lat = 0.5 * (cfg["box"][0] + cfg["box"][1])
        lon = 0.5 * (cfg["box"][2] + cfg["box"][3])
        _TERRAIN[key] = load_site_terrain(paths, lat_deg=lat, lon_deg=lon,
                                          radius_m=cfg["radius_m"])  # fmt: skip
    return _TERRAIN[key]


def draw_lit_site(cfg: dict[str, Any], index: int) -> tuple[float, float, int, Any, Any, Any]:
    """Site ``index`` drawn from (seed, index): (lat, lon, a UTC ns with the Sun 8-45 deg up,
    the observer, the Sun's body-frame direction, the generator for further draws)."""
    from horizon_nav.core.horizon.predict import observer_above_ground
    from horizon_nav.sim.render_horizon import sun_direction_body
    from horizon_nav.sim.scenario import sunlit_time_ns

    terrain = _terrain(cfg)
    rng = np.random.default_rng([int(cfg["seed"]), index])
    box = cfg["box"]
    lat, lon = float(rng.uniform(box[0], box[1])), float(rng.uniform(box[2], box[3]))
    start = START_NS + int(rng.uniform(0.0, 28.0) * 86400e9)
    t = sunlit_time_ns(terrain, lat, lon, start_ns=start, elevation_deg=(8.0, 45.0))
    obs = observer_above_ground(terrain, math.radians(lat), math.radians(lon))
    sun = sun_direction_body(t, terrain.body.name.lower(), obs.p_body)
    return lat, lon, t, obs, sun, rng


def run_site(cfg: dict[str, Any], index: int) -> dict[str, Any]:
    """Both presses at site ``index`` (module docstring): a record per heading."""
    from horizon_nav.appliance.retry_guidance import headings_away_from_sun
    from horizon_nav.core.camera import paper_camera
    from horizon_nav.core.planning.far_view import retry_heading
    from horizon_nav.core.press_errors import near_horizon_limit_m

    terrain = _terrain(cfg)
    lat, lon, t, obs, sun, _rng = draw_lit_site(cfg, index)
    e = obs.R_enu_from_body @ sun
    sun_az = math.degrees(math.atan2(float(e[0]), float(e[1]))) % 360.0
    advised = retry_heading(
        terrain, lat_deg=lat, lon_deg=lon, camera=paper_camera(),
        min_range_m=near_horizon_limit_m(terrain, lat, lon),
        azimuths_deg=headings_away_from_sun(terrain, obs.p_body, t), sun_dir_body=sun,
    ).azimuth_deg  # fmt: skip
    sun_el = math.degrees(math.asin(float(np.clip(e[2], -1.0, 1.0))))
    site = {"index": index, "lat_deg": lat, "lon_deg": lon, "sun_azimuth_deg": sun_az,
            "sun_elevation_deg": sun_el}  # fmt: skip
    faces = {HEADINGS[0]: (sun_az + 180.0) % 360.0, HEADINGS[1]: advised}
    presses: dict[str, dict[str, Any]] = {}
    device = int(cfg["seed"]) * 1000 + index
    for name, az in faces.items():
        same = next((p for p in presses.values() if az is not None and p["azimuth_deg"] == az),
                    None)  # fmt: skip
        if az is None:
            presses[name] = {"azimuth_deg": None, "status": "unavailable",
                             "reason": "the advisor had no heading"}  # fmt: skip
        else:
            presses[name] = dict(same) if same else _press(terrain, lat, lon, t, az, device)
    return {**site, "presses": presses}


def render_and_locate(terrain: Any, lat: float, lon: float, t_ns: int, az_deg: float,
                      device: int, prior_offset_m: float = PRIOR_OFFSET_M,
                      prior_sigma_m: float = PRIOR_OFFSET_M
                      ) -> tuple[dict[str, Any], NDArray[np.float64]]:  # fmt: skip
    """One press rendered facing ``az_deg`` by device ``device`` (its MEMS part
    sky-calibrated), the prior ``prior_offset_m`` off: (`locate_bundle`'s JSON, the true
    position in the body frame)."""
    from horizon_nav.commands.terrain_source import cache_dir
    from horizon_nav.core.bundle import read_bundle
    from horizon_nav.core.locate_bundle import BundlePrior, locate_bundle
    from horizon_nav.sim.device_calibration import SimCalibrationRequest, sim_device_calibration
    from horizon_nav.sim.scenario import ScenarioOptions, simulate_capture

    cache = cache_dir()
    cal = sim_device_calibration(SimCalibrationRequest(profile="mems", seed=device), cache)
    with tempfile.TemporaryDirectory(prefix="hn-press-") as tmp:
        bundle = Path(tmp) / "bundle"  # the bundle writer refuses an existing directory
        simulate_capture(terrain, lat_deg=lat, lon_deg=lon, out_dir=bundle, cache_dir=cache,
                         options=ScenarioOptions(azimuth_deg=az_deg, t_ns=t_ns, seed=device,
                                                 imu_profile="mems",
                                                 prior_offset_m=prior_offset_m,
                                                 prior_sigma_m=prior_sigma_m),
                         calibration=cal)  # fmt: skip
        b = read_bundle(bundle)
        prior = BundlePrior(b.info.prior.lat_deg, b.info.prior.lon_deg, prior_sigma_m)
        res = locate_bundle(b, terrain, star_cache_dir=cache, prior=prior)
        if b.truth is None:  # simulate_capture always writes it
            raise RuntimeError(f"the simulated bundle {bundle} has no truth.json")
        return res, np.asarray(b.truth["p_body_m"], dtype=np.float64)


def _press(terrain: Any, lat: float, lon: float, t_ns: int, az_deg: float, device: int
           ) -> dict[str, Any]:  # fmt: skip
    """One rendered press facing ``az_deg``, located: its outcome against the truth."""
    from horizon_nav.core.frames import R_enu_from_body_radial

    res, p_true = render_and_locate(terrain, lat, lon, t_ns, az_deg, device)
    E = R_enu_from_body_radial(p_true)
    integ = res.get("integrity") or {}
    out: dict[str, Any] = {"azimuth_deg": az_deg, "status": integ.get("status") or
                           ("ok" if res["ok"] else "unavailable"), "fault": integ.get("fault"),
                           "hpl_m": integ.get("hpl_m"), "reason": res.get("reason"),
                           "error_m": None, "withheld_error_m": None,
                           "elapsed_s": res.get("elapsed_s")}  # fmt: skip
    if res.get("position_body_m") is not None:
        d = E @ (np.asarray(res["position_body_m"]) - p_true)
        out["error_m"] = math.hypot(float(d[0]), float(d[1]))
    hyps = integ.get("hypotheses") or []
    if out["status"] == "fault" and hyps:  # where the refused fix would have been
        out["withheld_error_m"] = _ground_distance_m(terrain, hyps[0], p_true)
    return out


def _ground_distance_m(terrain: Any, hyp: dict[str, Any], p_true: Any) -> float:
    from horizon_nav.core.frames import R_enu_from_body_radial, geodetic_to_body

    p = geodetic_to_body(math.radians(hyp["lat_deg"]), math.radians(hyp["lon_deg"]), 0.0,
                         terrain.body)  # fmt: skip
    d = R_enu_from_body_radial(p_true) @ (np.asarray(p, dtype=np.float64) - p_true)
    return math.hypot(float(d[0]), float(d[1]))


def summarise(records: Sequence[dict[str, Any]], heading: str) -> dict[str, Any]:
    """Availability (ok or ambiguous), faults by kind, error and HPL figures, MI count."""
    presses = [r["presses"][heading] for r in records]
    usable = [p for p in presses if p["status"] in ("ok", "ambiguous")]
    errors = sorted(p["error_m"] for p in usable if p["error_m"] is not None)
    faults: dict[str, int] = {}
    for p in presses:
        if p["status"] == "fault":
            faults[p["fault"] or "?"] = faults.get(p["fault"] or "?", 0) + 1
    withheld = [p["withheld_error_m"] for p in presses if p.get("withheld_error_m") is not None]
    hpl = [p["hpl_m"] for p in usable if p["hpl_m"] is not None]
    return {
        "presses": len(presses),
        "availability": len(usable) / len(presses) if presses else math.nan,
        "faults": faults,
        "withheld_median_m": statistics.median(withheld) if withheld else None,
        "median_m": statistics.median(errors) if errors else None,
        "p90_m": float(np.percentile(errors, 90)) if errors else None,
        "max_m": errors[-1] if errors else None,
        "median_hpl_m": statistics.median(hpl) if hpl else None,
        "mi": sum(
            1
            for p in usable
            if p["error_m"] is not None and p["hpl_m"] is not None and p["error_m"] > p["hpl_m"]
        ),
    }


def _m(v: float | None) -> str:
    return "-" if v is None else (f"{v:.2f} m" if v < 10 else f"{v:.0f} m")


def format_section(results: Sequence[tuple[HeadingCase, list[dict[str, Any]]]], *, seed: int,
                   sites: int, machine: str, commit: str) -> str:  # fmt: skip
    lines = [
        "## Which way to face: the heading advisor on rendered presses",
        "",
        f"- machine: {machine}; commit {commit}",
        f"- made by `make bench-headings` (`horizon-nav bench --headings`): {sites} sites per "
        f"case, seed {seed}; **the map is the truth** (the realistic map is the Integrity "
        "section's)",
        "",
        "| case | heading | presses | available | faults (refused fix, median) | median error "
        "| p90 | max | median HPL | MI |",
        "|---|---|---|---|---|---|---|---|---|---|",
    ]
    for case, records in results:
        for h in HEADINGS:
            s = summarise(records, h)
            kinds = ", ".join(f"{n} {k.replace('_', ' ')}" for k, n in sorted(s["faults"].items()))
            faults = f"{kinds} ({_m(s['withheld_median_m'])})" if kinds else "-"
            lines.append(
                f"| {case.label} | {h} | {s['presses']} | {100 * s['availability']:.1f} % | "
                f"{faults} | {_m(s['median_m'])} | {_m(s['p90_m'])} | {_m(s['max_m'])} | "
                f"{_m(s['median_hpl_m'])} | {s['mi']} |"
            )
    lines += [
        "",
        "Each site is pressed twice with one device, time and prior 400 m off: facing away "
        "from the Sun (the stars' azimuth: the press with `solver.advise_heading=false`) and "
        "facing the device's suggestion (far enough for the map, the Sun behind, at least "
        "97 % of the crests in view lit: `core/planning/illumination`). Rendered star and "
        "horizon images (the Sun 8-45 deg up, its shadows), the BOM's MEMS part "
        "sky-calibrated, `locate_bundle`. Available: status ok or ambiguous; MI: a usable "
        "fix farther from the truth than its HPL.",
    ]
    return "\n".join(lines)


def run_headings_section(*, data_dir: Path | None, out: Path, sites: int = 60,
                         seed: int = 31, workers: int = 2) -> str:  # fmt: skip
    """Run both cases and rewrite the ``headings`` section of ``out`` (raw runs in bench_out)."""
    from tqdm import tqdm

    from horizon_nav.batch.bench import _commit, _data_dir, _machine
    from horizon_nav.batch.bench_batch import replace_section
    from horizon_nav.batch.parallel import map_runs

    root = _data_dir(data_dir)
    missing = [str(root / c.dem) for c in CASES if c.dem and not (root / c.dem).is_file()]
    if missing:
        raise FileNotFoundError(f"{', '.join(missing)} missing: pass --data or set "
                                "HORIZON_NAV_DATA")  # fmt: skip
    raw = Path("bench_out")
    raw.mkdir(exist_ok=True)
    results = []
    for k, case in enumerate(CASES):
        cfg = {"dem": str(root / case.dem) if case.dem else None, "box": case.box,
               "radius_m": case.radius_m, "seed": seed + k}  # fmt: skip
        with tqdm(total=sites, desc=f"headings: {case.label}", unit="site") as bar:
            records = map_runs(run_site, cfg, sites, workers=workers,
                               progress=lambda n: bar.update(n - bar.n))  # fmt: skip
        record = {"case": case.label, "config": cfg, "runs": records}
        (raw / f"headings_{k}.json").write_text(json.dumps(record, indent=1))
        results.append((case, records))
    text = format_section(results, seed=seed, sites=sites, machine=_machine(), commit=_commit())
    out.write_text(replace_section(out, "headings", text))
    return text
