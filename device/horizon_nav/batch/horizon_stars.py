"""Stars at the horizon: how often the long exposure at the horizon pointing gives a star
attitude, and how good it is. A Monte Carlo over lunar views.

Each run draws, from ``numpy.random.default_rng([seed, index])`` in this order:

1. **Site and heading** as the batch analysis (`batch.scenario.try_site_view`): uniform in
   ``--region``, 1.7 m above the DEM, a level boresight at a uniform azimuth (the paper's
   camera: 1024 x 1024 px, 30 deg field).
2. **Time**: uniform over one synodic month from 2027-01-01, drawn again until the Sun stands
   ``--sun-elevation LO HI`` deg above the site's horizontal (the lunar day); the Sun and
   the stars come from that one UTC (`sim.render_horizon.sun_direction_body`,
   `core.stars.frames.R_body_from_icrs`). A view with the Sun within ``--sun-margin-deg`` of
   the field is not taken (the Sun's own stray light is not modelled): it counts as a failure
   ``sun_in_field``.
3. **The prior**: the gyro-propagated attitude as the device makes it
   (`batch.attitude_chain.draw_attitude_chain`: star image, a 40-70 deg pitch and up to
   +-60 deg turn over 3 s, the ``--imu`` profile's simulated gyro, bias from the still window);
   its error is the chain's own draw and its covariance `core.attitude_prior.
   slew_attitude_prior` (the MEMS part sky-calibrated, as shipped: about 60-100 arcsec 1-sigma
   per axis; ``--uncalibrated``: 400-2000 arcsec).
4. **The long exposure** (`sim.render_glare.render_long_exposure`): ``--exposure-s`` asked,
   auto-exposure shortening it until the sky 2 deg above the skyline is at most half the full
   well; the veiling glare and PSF wing of `GlareOptions` (``--veiling-glare``,
   ``--wing-fraction``); Hipparcos stars to magnitude 8.5 drawn above the skyline.
5. **The solve** (`core.stars.prior_match.solve_prior_attitude`), timed, searching above the
   render's own skyline (the short exposure's extraction is good to ~0.1 px, well inside the
   solver's 8 px margin), with the sensor's saturation level and gain.

The terrain is shaded with ``--reflectance`` (lunar-Lambert, as the horizon images, or
``lommel_seeliger``).

Recorded: success or the failure's kind and reason, stars detected / used, the attitude error
about each camera axis (arcsec; ``R_true = exp([e]x) R_est``) and the reported sigma, NEES.

Examples::

    uv run python -m horizon_nav.batch.horizon_stars \\
        --dem ../shared/data/moon/gld100_taurus_serenitatis_18N30N_24E36E.tif \\
        --runs 100 --seed 1 --json horizon_stars.json
    # a better lens (a quarter of the glare), the Sun low:
    uv run python -m horizon_nav.batch.horizon_stars --dem GLD100.tif --runs 50 \\
        --veiling-glare 0.005 --wing-fraction 0.0025 --sun-elevation 2 15
"""

from __future__ import annotations

import argparse
import json
import math
import sys
import time
from dataclasses import asdict, dataclass, replace
from pathlib import Path
from typing import Any, Literal

import numpy as np
from numpy.typing import NDArray

from horizon_nav.batch.attitude_chain import ChainOptions, draw_attitude_chain
from horizon_nav.batch.run_one import region_terrains
from horizon_nav.batch.scenario import SITE_ATTEMPTS, SiteView, try_site_view
from horizon_nav.core.attitude_prior import ARCSEC
from horizon_nav.core.camera import CameraModel, paper_camera
from horizon_nav.core.dem.terrain import Terrain
from horizon_nav.core.stars.frames import R_body_from_icrs
from horizon_nav.core.stars.prior_match import (
    CatalogStars,
    PriorMatchOptions,
    PriorStarAttitude,
    solve_prior_attitude,
)
from horizon_nav.sim.imu import PROFILES
from horizon_nav.sim.render_glare import GlareOptions, LongExposure, render_long_exposure
from horizon_nav.sim.render_horizon import HorizonRenderOptions, sun_direction_body
from horizon_nav.sim.star_catalog import StarCatalog, load_hipparcos

F64 = NDArray[np.float64]
START_NS = 1_798_761_600_000_000_000  # 2027-01-01T00:00:00 UTC
SYNODIC_MONTH_S = 29.530589 * 86400.0
TIME_ATTEMPTS = 200
CHI2_3DOF_P9973 = 14.156  # chi-square, 3 dof, 99.73 % (the 3-sigma of one axis)
DEFAULT_REGION = (25.1, 25.9, 30.1, 30.9)  # the paper's batch area (25-26 N 30-31 E), inset


@dataclass(frozen=True)
class HorizonStarsConfig:
    """The Monte Carlo's set-up (module doc; what ``config`` in the JSON holds)."""

    dem: str
    runs: int
    seed: int = 1
    region: tuple[float, float, float, float] = DEFAULT_REGION
    sun_elevation_deg: tuple[float, float] = (5.0, 60.0)
    sun_margin_deg: float = 5.0
    imu: str = "mems"
    calibrated: bool = True
    exposure_s: float = 1.0
    veiling_glare: float = GlareOptions.veiling_glare_index
    wing_fraction: float = GlareOptions.wing_fraction
    reflectance: Literal["lunar_lambert", "lommel_seeliger"] = "lunar_lambert"
    max_range_m: float = 150_000.0

    def __post_init__(self) -> None:
        if self.runs < 1:
            raise ValueError(f"--runs must be >= 1, got {self.runs}")
        lo, hi = self.sun_elevation_deg
        if not -5.0 <= lo <= hi <= 90.0:
            raise ValueError(f"--sun-elevation LO HI must be -5 <= LO <= HI <= 90, got {lo} {hi}")
        if self.imu not in PROFILES:
            raise ValueError(f"--imu must be one of {sorted(PROFILES)}, got {self.imu!r}")
        if self.sun_margin_deg < 0.0:
            raise ValueError(f"--sun-margin-deg must be >= 0, got {self.sun_margin_deg}")

    def glare(self) -> GlareOptions:
        return GlareOptions(
            veiling_glare_index=self.veiling_glare, wing_fraction=self.wing_fraction
        )


def draw_time(
    rng: np.random.Generator, p_body: F64, elevation_deg: tuple[float, float]
) -> tuple[int, F64, float] | None:
    """(UTC ns, Sun direction body, its elevation deg): a uniform time in one synodic month with
    the Sun ``elevation_deg`` above the site's horizontal (None after `TIME_ATTEMPTS`)."""
    up = p_body / np.linalg.norm(p_body)
    for _ in range(TIME_ATTEMPTS):
        t = START_NS + int(rng.uniform(0.0, SYNODIC_MONTH_S) * 1e9)
        sun = sun_direction_body(t, "moon")
        el = math.degrees(math.asin(float(np.clip(up @ sun, -1.0, 1.0))))
        if elevation_deg[0] <= el <= elevation_deg[1]:
            return t, sun, el
    return None


def sun_near_field(sun_cam: F64, camera: CameraModel, margin_deg: float) -> bool:
    """Is the Sun (camera-frame unit vector) inside the field widened by ``margin_deg``?"""
    if sun_cam[2] <= 0.0:
        return False
    ax = abs(math.atan2(float(sun_cam[0]), float(sun_cam[2])))
    ay = abs(math.atan2(float(sun_cam[1]), float(sun_cam[2])))
    m = math.radians(margin_deg)
    return ax <= 0.5 * camera.hfov_rad + m and ay <= 0.5 * camera.vfov_rad + m


def _site(
    terrain: Terrain, rng: np.random.Generator, config: HorizonStarsConfig, camera: CameraModel
) -> SiteView | None:
    for _ in range(SITE_ATTEMPTS):
        view = try_site_view(terrain, rng, config.region, 1.7, camera, 256)
        if view is not None:
            return view
    return None


def _rotvec(R: F64) -> F64:
    from scipy.spatial.transform import Rotation

    out: F64 = np.asarray(Rotation.from_matrix(R).as_rotvec(), dtype=np.float64)
    return out


def _solver_options(base: HorizonRenderOptions) -> PriorMatchOptions:
    """The solver told the sensor's saturation (the full well in DN) and gain."""
    sat = min(base.full_well_e / base.gain_e_per_dn + base.bias_dn, 65535.0)
    o = PriorMatchOptions()
    return replace(
        o,
        centroids=replace(o.centroids, saturation_dn=math.floor(sat)),
        gain_e_per_dn=base.gain_e_per_dn,
    )


def run_view(
    index: int,
    terrain: Terrain,
    catalog: StarCatalog,
    config: HorizonStarsConfig,
    camera: CameraModel,
) -> dict[str, Any]:
    """One run (module doc) as a JSON record: ``ok``, ``failure`` / ``reason`` or the errors."""
    rng = np.random.default_rng([config.seed, index])
    rec: dict[str, Any] = {"index": index, "ok": False}
    view = _site(terrain, rng, config, camera)
    if view is None:
        return {**rec, "failure": "no_site", "reason": "no site with a horizon in view"}
    rec.update(lat_deg=view.lat_deg, lon_deg=view.lon_deg, azimuth_deg=view.azimuth_deg)
    when = draw_time(rng, view.p_body, config.sun_elevation_deg)
    if when is None:
        return {**rec, "failure": "no_time", "reason": "no time with the Sun that high"}
    t_ns, sun, sun_el = when
    sun_cam = view.R @ sun
    rec.update(
        t_ns=t_ns,
        sun_elevation_deg=sun_el,
        sun_off_boresight_deg=math.degrees(math.acos(float(np.clip(sun_cam[2], -1, 1)))),
    )
    chain = draw_attitude_chain(
        view.R, view.p_body, rng, ChainOptions(imu=config.imu, calibrated=config.calibrated), camera
    )
    if isinstance(chain, str):
        return {**rec, "failure": "no_prior", "reason": chain}
    rec.update(
        prior_error_arcsec=(chain.omega_rad / ARCSEC).tolist(),
        prior_sigma_arcsec=(chain.prior.sigma_rad / ARCSEC).tolist(),
    )
    if sun_near_field(sun_cam, camera, config.sun_margin_deg):
        return {
            **rec,
            "failure": "sun_in_field",
            "reason": f"the Sun is within {config.sun_margin_deg:g} deg of the field",
        }
    return _render_and_solve(
        rec,
        rng,
        view,
        t_ns,
        sun,
        chain.R_given,
        chain.prior.covariance_rad2,
        terrain,
        catalog,
        config,
        camera,
    )


def _render_and_solve(
    rec: dict[str, Any],
    rng: np.random.Generator,
    view: SiteView,
    t_ns: int,
    sun: F64,
    R_prior_body: F64,
    P_prior: F64,
    terrain: Terrain,
    catalog: StarCatalog,
    config: HorizonStarsConfig,
    camera: CameraModel,
) -> dict[str, Any]:
    R_body_icrs = R_body_from_icrs(t_ns, "moon")
    v_icrs = catalog.unit_vectors_icrs(t_ns)
    R_true = view.R @ R_body_icrs
    base = HorizonRenderOptions(reflectance=config.reflectance)
    exposure = LongExposure(exposure_s=config.exposure_s, glare=config.glare())
    t0 = time.perf_counter()
    img = render_long_exposure(
        terrain,
        camera=camera,
        p_cam_body=view.p_body,
        R_cam_from_body=view.R,
        sun_dir_body=sun,
        stars_cam=v_icrs @ R_true.T,
        stars_mag=catalog.mag,
        rng=rng,
        exposure=exposure,
        base=base,
    )
    rec["render_s"] = time.perf_counter() - t0
    sky_rows = np.where(np.isfinite(img.skyline_v_px), img.skyline_v_px, 0.0)
    rec.update(
        exposure_s=img.exposure_s,
        stars_drawn=int(img.stars_mag.size),
        sky_fraction=float(np.sum(np.clip(sky_rows, 0, camera.height_px)))
        / (camera.width_px * camera.height_px),
        sky_saturated_fraction=img.sky_saturated_fraction,
        glare_e_median=float(np.median(img.glare_e)),
    )
    cat = CatalogStars(v_icrs, catalog.mag, catalog.hip)
    t0 = time.perf_counter()
    res = solve_prior_attitude(
        img.image_dn,
        camera,
        cat,
        R_prior_body @ R_body_icrs,
        P_prior,
        skyline_v_px=img.skyline_v_px,
        options=_solver_options(base),
    )
    rec["solve_s"] = time.perf_counter() - t0
    rec.update(n_detected=res.n_detected, n_plausible=res.n_plausible, n_used=res.n_used)
    if not isinstance(res, PriorStarAttitude):
        return {**rec, "failure": res.failure.value, "reason": res.reason}
    err = _rotvec(R_true @ res.R_cam_from_icrs.T)
    nees = float(err @ np.linalg.solve(res.covariance_rad2, err))
    return {
        **rec,
        "ok": True,
        "error_arcsec": (err / ARCSEC).tolist(),
        "sigma_arcsec": (res.sigma_rad / ARCSEC).tolist(),
        "nees": nees,
        "residual_rms_arcsec": res.residual_rms_arcsec,
    }


def _pct(v: F64, q: float) -> float | None:
    return float(np.percentile(v, q)) if v.size else None


def summarise(records: list[dict[str, Any]]) -> dict[str, Any]:
    """Fraction with an attitude, failures by kind, error per axis (median / 95 % / max of the
    absolute error), beyond 3 sigma (per axis and by NEES), solve time."""
    n = len(records)
    ok = [r for r in records if r["ok"]]
    fails: dict[str, int] = {}
    for r in records:
        if not r["ok"]:
            fails[r["failure"]] = fails.get(r["failure"], 0) + 1
    solved = [r for r in records if "solve_s" in r]
    out: dict[str, Any] = {
        "runs": n,
        "with_attitude": len(ok),
        "fraction_with_attitude": len(ok) / n if n else None,
        "rendered": len(solved),
        "fraction_of_rendered_with_attitude": len(ok) / len(solved) if solved else None,
        "failures": dict(sorted(fails.items(), key=lambda kv: -kv[1])),
    }
    e = np.abs(np.array([r["error_arcsec"] for r in ok], dtype=np.float64).reshape(-1, 3))
    s = np.array([r["sigma_arcsec"] for r in ok], dtype=np.float64).reshape(-1, 3)
    nees = np.array([r["nees"] for r in ok], dtype=np.float64)
    axes = ("x_pitch", "y_pan", "z_roll")
    out["error_arcsec"] = {
        a: {
            "median": _pct(e[:, k], 50),
            "p95": _pct(e[:, k], 95),
            "max": _pct(e[:, k], 100),
            "median_sigma": _pct(s[:, k], 50),
            "beyond_3_sigma": float(np.mean(e[:, k] > 3.0 * s[:, k])) if len(ok) else None,
        }
        for k, a in enumerate(axes)
    }
    out["mean_nees"] = float(nees.mean()) if nees.size else None
    out["nees_beyond_3_sigma"] = float(np.mean(nees > CHI2_3DOF_P9973)) if nees.size else None
    used = np.array([r["n_used"] for r in ok], dtype=np.float64)
    out["stars_used"] = {"median": _pct(used, 50), "min": _pct(used, 0)}
    ts = np.array([r["solve_s"] for r in solved], dtype=np.float64)
    tr = np.array([r["render_s"] for r in solved], dtype=np.float64)
    out["solve_s"] = {"median": _pct(ts, 50), "p95": _pct(ts, 95), "max": _pct(ts, 100)}
    out["render_s_median"] = _pct(tr, 50)
    return out


def run_horizon_stars(
    config: HorizonStarsConfig, *, cache: Path | None = None, progress: bool = True
) -> dict[str, Any]:
    """The Monte Carlo: ``{"config", "prior", "summary", "records"}``."""
    from tqdm import tqdm

    terrain, _ = region_terrains(config.dem, None, config.region, config.max_range_m)
    catalog = load_hipparcos(cache).brighter_than(LongExposure().star_limit_mag + 0.5)
    camera = paper_camera()
    records = []
    for i in tqdm(
        range(config.runs), desc="horizon stars", unit="view", disable=not progress or None
    ):
        records.append(run_view(i, terrain, catalog, config, camera))
    cfg = asdict(config)
    cfg.update(region=list(config.region), sun_elevation_deg=list(config.sun_elevation_deg))
    return {
        "config": cfg,
        "prior": f"gyro-propagated: batch.attitude_chain ({config.imu} profile, "
        f"{'sky-calibrated' if config.calibrated else 'uncalibrated'}), "
        "covariance core.attitude_prior.slew_attitude_prior, error drawn by the chain",
        "skyline": "the render's own (sub-pixel truth)",
        "summary": summarise(records),
        "records": records,
    }


def _fmt(x: float | None, spec: str = ".2f") -> str:
    return "n/a" if x is None else format(x, spec)


def summary_text(out: dict[str, Any]) -> str:
    """The summary as a few readable lines."""
    s, c = out["summary"], out["config"]
    lines = [
        f"horizon stars: {s['runs']} lunar views on {Path(c['dem']).name}, region {c['region']}, "
        f"Sun {c['sun_elevation_deg'][0]:g}-{c['sun_elevation_deg'][1]:g} deg up, "
        f"glare veil {c['veiling_glare']:.2%} + wing {c['wing_fraction']:.2%}, prior {c['imu']}",
        f"  with an attitude  {s['with_attitude']}/{s['runs']} "
        f"({_fmt(s['fraction_with_attitude'], '.1%')}); of the views rendered "
        f"{_fmt(s['fraction_of_rendered_with_attitude'], '.1%')}",
        "  failures          "
        + (", ".join(f"{k} {v}" for k, v in s["failures"].items()) or "none"),
        f"  stars used        median {_fmt(s['stars_used']['median'], '.0f')}, "
        f"min {_fmt(s['stars_used']['min'], '.0f')}",
    ]
    for a, e in s["error_arcsec"].items():
        lines.append(
            f'  error {a:<8}    median {_fmt(e["median"])}", p95 {_fmt(e["p95"])}", max '
            f'{_fmt(e["max"])}" (median sigma {_fmt(e["median_sigma"])}"; beyond 3 sigma '
            f"{_fmt(e['beyond_3_sigma'], '.1%')})"
        )
    t = s["solve_s"]
    ms = {k: None if t[k] is None else 1e3 * t[k] for k in ("median", "p95", "max")}
    lines += [
        f"  NEES              mean {_fmt(s['mean_nees'])} (3 dof: 3), beyond the 3-sigma "
        f"chi-square {_fmt(s['nees_beyond_3_sigma'], '.1%')}",
        f"  time per solve    median {_fmt(ms['median'], '.0f')} ms, p95 {_fmt(ms['p95'], '.0f')} "
        f"ms, max {_fmt(ms['max'], '.0f')} ms (render median "
        f"{_fmt(s['render_s_median'], '.1f')} s)",
    ]
    return "\n".join(lines)


def build_parser() -> argparse.ArgumentParser:
    doc = __doc__ or ""
    ap = argparse.ArgumentParser(
        prog="python -m horizon_nav.batch.horizon_stars",
        description=doc.split("\n\n")[0],
        epilog="examples:\n" + doc.split("Examples::\n\n")[1].replace("\\\\", "\\"),
        formatter_class=argparse.RawDescriptionHelpFormatter,
    )
    ap.add_argument("--dem", required=True, help="lunar DEM (GeoTIFF / PDS), e.g. GLD100")
    ap.add_argument("--runs", type=int, default=100, help="views (default 100)")
    ap.add_argument("--seed", type=int, default=1)
    ap.add_argument(
        "--region",
        nargs=4,
        type=float,
        default=DEFAULT_REGION,
        metavar=("LATMIN", "LATMAX", "LONMIN", "LONMAX"),
    )
    ap.add_argument(
        "--sun-elevation",
        nargs=2,
        type=float,
        default=(5.0, 60.0),
        metavar=("LO", "HI"),
        help="the Sun's elevation range, deg (5 60)",
    )
    ap.add_argument(
        "--sun-margin-deg",
        type=float,
        default=5.0,
        help="a Sun this close to the field: no exposure (5)",
    )
    ap.add_argument("--imu", default="mems", choices=sorted(PROFILES))
    ap.add_argument(
        "--uncalibrated", action="store_true", help="the IMU without its sky calibration"
    )
    ap.add_argument("--exposure-s", type=float, default=1.0, help="asked for (auto-exposure)")
    ap.add_argument("--veiling-glare", type=float, default=GlareOptions.veiling_glare_index)
    ap.add_argument("--wing-fraction", type=float, default=GlareOptions.wing_fraction)
    ap.add_argument(
        "--reflectance", default="lunar_lambert", choices=("lunar_lambert", "lommel_seeliger")
    )
    ap.add_argument("--cache", type=Path, default=None, help="Hipparcos cache directory")
    ap.add_argument("--json", type=Path, default=None, help="write config, summary, records")
    ap.add_argument("--no-progress", action="store_true", help="no progress bar")
    return ap


def main(argv: list[str] | None = None) -> int:
    a = build_parser().parse_args(argv)
    try:
        config = HorizonStarsConfig(
            dem=a.dem,
            runs=a.runs,
            seed=a.seed,
            region=tuple(a.region),
            sun_elevation_deg=tuple(a.sun_elevation),
            sun_margin_deg=a.sun_margin_deg,
            imu=a.imu,
            calibrated=not a.uncalibrated,
            exposure_s=a.exposure_s,
            veiling_glare=a.veiling_glare,
            wing_fraction=a.wing_fraction,
            reflectance=a.reflectance,
        )
        config.glare()
    except ValueError as exc:
        print(f"error: {exc}", file=sys.stderr)
        return 2
    from horizon_nav.commands.terrain_source import cache_dir

    out = run_horizon_stars(config, cache=a.cache or cache_dir(), progress=not a.no_progress)
    if a.json is not None:
        a.json.write_text(json.dumps(out, indent=1))
    print(summary_text(out))
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
