"""The predicted fix sigma against the batch Monte Carlo at fixed sites and headings.

A case is (site, heading). Each of its runs is the batch analysis' run (`batch.scenario`'s
set-up: observer 1.7 m above the truth DEM, a level camera at the heading, the horizon
ray-traced at the true pose with Gaussian pixel noise, the attitude perturbed per axis, the
prior ±``perturb_m`` uniform in the camera's x and z) located by the batch's own
`batch.run_one._locate` (the product's `locate_profile`), with the site and heading fixed
instead of drawn. Randomness: ``default_rng([seed, case, run])``.

Per case the Monte Carlo sigma is the RMS horizontal error about the truth over the runs that
gave a fix, leaving out gross outliers (a wrong valley: error > ``OUTLIER_FACTOR`` x the case's
median error; counted). The ratio predicted / Monte Carlo is what BENCHMARKS.md reports.
"""

from __future__ import annotations

import math
import time
from typing import Any

import numpy as np

from horizon_nav.batch.parallel import Progress, map_runs
from horizon_nav.batch.run_one import _locate, region_terrains
from horizon_nav.batch.scenario import ARCSEC, BatchConfig, Scenario
from horizon_nav.core.camera import paper_camera
from horizon_nav.core.dem.errors import DemError
from horizon_nav.core.frames import R_cam_from_enu, R_enu_from_body_radial
from horizon_nav.core.horizon.predict import observer_above_ground, predict_camera_horizon
from horizon_nav.core.locate import LocateFix
from horizon_nav.core.planning import ErrorModel, advise_heading, predict_view
from horizon_nav.core.pnp import so3_exp

OUTLIER_FACTOR = 5.0


def case_config(
    *,
    dem: str,
    cases: list[tuple[float, float, float]],
    runs: int,
    solver: str = "tdlt",
    pixel_noise_px: float = 0.1,
    attitude_noise_arcsec: float = 0.0,
    refine_attitude: bool = False,
    map_dem: str | None = None,
    seed: int = 0,
    perturb_m: float = 500.0,
    max_range_m: float = 150_000.0,
) -> dict[str, Any]:
    """The JSON config of a validation: cases are (lat_deg, lon_deg, azimuth_deg)."""
    if not cases:
        raise ValueError("a validation needs at least one (lat, lon, azimuth) case")
    lats = [c[0] for c in cases]
    lons = [c[1] for c in cases]
    region = (min(lats) - 1e-3, max(lats) + 1e-3, min(lons) - 1e-3, max(lons) + 1e-3)
    batch = BatchConfig(
        dem=dem, region=region, runs=runs, solver=solver,  # type: ignore[arg-type]
        refine_attitude=refine_attitude, perturb_m=perturb_m, pixel_noise_px=pixel_noise_px,
        attitude_noise_arcsec=attitude_noise_arcsec, map_dem=map_dem, seed=seed,
        max_range_m=max_range_m,
    )  # fmt: skip
    return {"batch": batch.to_json(), "cases": [list(map(float, c)) for c in cases]}


def _scenario(truth: Any, config: BatchConfig, case: int, run: int, site: list[float]) -> Scenario:
    """The batch's scenario (`batch.scenario.draw_scenario`) at a fixed site and heading."""
    lat, lon, az = site
    cam = paper_camera()
    rng = np.random.default_rng([config.seed, case, run])
    obs = observer_above_ground(truth, math.radians(lat), math.radians(lon),
                                height_above_ground_m=config.height_above_ground_m)  # fmt: skip
    R = R_cam_from_enu(math.radians(az), 0.0) @ obs.R_enu_from_body
    seen = predict_camera_horizon(truth, p_cam_body=obs.p_body, R_cam_from_body=R, camera=cam,
                                  n_points=config.observed_points, fov_widening=1.0)  # fmt: skip
    uv = seen.image_px[seen.in_image]
    if uv.shape[0] < 16:
        raise DemError(f"case {case}: only {uv.shape[0]} horizon points in the image")
    uv = uv + rng.normal(0.0, config.pixel_noise_px, uv.shape)
    R_given = so3_exp(rng.normal(0.0, config.attitude_noise_arcsec * ARCSEC, 3)) @ R
    ox, oz = rng.uniform(-config.perturb_m, config.perturb_m, 2)
    offset = np.array([ox, 0.0, oz])
    s = config.prior_sigma_m()
    cov_body = R_given.T @ np.diag([s * s, 25.0, s * s]) @ R_given
    return Scenario(
        index=run, lat_deg=lat, lon_deg=lon, azimuth_deg=az, p_true_body=obs.p_body, R_true=R,
        R_given=R_given, uv_observed_px=uv, prior_offset_cam_m=offset,
        prior_body=obs.p_body + R.T @ offset,
        prior_covariance_body_m2=0.5 * (cov_body + cov_body.T),
    )  # fmt: skip


def run_case(cfg: dict[str, Any], index: int) -> dict[str, Any]:
    """Run ``index`` (case ``index // runs``, run ``index % runs``): its east/north error."""
    config = BatchConfig(**{**cfg["batch"], "region": tuple(cfg["batch"]["region"])})
    case, run = divmod(index, config.runs)
    truth, chart = region_terrains(config.dem, config.map_dem, config.region, config.max_range_m)
    rec: dict[str, Any] = {"index": index, "case": case, "run": run, "error_en_m": None,
                           "failed": True, "reason": None}  # fmt: skip
    t0 = time.perf_counter()
    try:
        sc = _scenario(truth, config, case, run, cfg["cases"][case])
        fix = _locate(chart, paper_camera(), sc, config)
    except (ValueError, DemError) as exc:
        rec["reason"] = f"error: {exc}"
        return rec
    rec["elapsed_s"] = time.perf_counter() - t0
    if not isinstance(fix, LocateFix):
        rec["reason"] = fix.reason
        return rec
    e = R_enu_from_body_radial(sc.p_true_body) @ (fix.position_body_m - sc.p_true_body)
    rec.update(error_en_m=[float(e[0]), float(e[1])], failed=False)
    return rec


def model_for(cfg: dict[str, Any], *, dem_error: bool) -> ErrorModel:
    b = cfg["batch"]
    return ErrorModel(
        pixel_sigma_px=b["pixel_noise_px"],
        attitude_sigma_arcsec=b["attitude_noise_arcsec"],
        refine_attitude=bool(b["refine_attitude"]),
        dem_error=dem_error,
        observed_points=b["observed_points"],
    )


def predictions(cfg: dict[str, Any], *, dem_error: bool) -> list[dict[str, float]]:
    """Per case: the advisor's sigma (one 360 deg sweep) and the exact one (the 512 observed
    points the runs see, noise-free). Predicted on the map DEM, as the device would."""
    config = BatchConfig(**{**cfg["batch"], "region": tuple(cfg["batch"]["region"])})
    _truth, chart = region_terrains(config.dem, config.map_dem, config.region, config.max_range_m)
    model = model_for(cfg, dem_error=dem_error)
    cam = paper_camera()
    out = []
    for lat, lon, az in cfg["cases"]:
        adv = advise_heading(chart, lat_deg=lat, lon_deg=lon, camera=cam, model=model,
                             solver=config.solver, azimuths_deg=[az])  # fmt: skip
        obs = observer_above_ground(chart, math.radians(lat), math.radians(lon))
        R = R_cam_from_enu(math.radians(az), 0.0) @ obs.R_enu_from_body
        seen = predict_camera_horizon(chart, p_cam_body=obs.p_body, R_cam_from_body=R,
                                      camera=cam, n_points=config.observed_points,
                                      fov_widening=1.0)  # fmt: skip
        exact = predict_view(chart, camera=cam, p_cam_body=obs.p_body, R_cam_from_body=R,
                             points_body=seen.p_body[seen.profile.ok], solver=config.solver,
                             model=model)  # type: ignore[arg-type]  # fmt: skip
        out.append({"advisor_sigma_m": float(adv.sigma_by_azimuth_m[0]),
                    "exact_sigma_m": exact.sigma_horizontal_m,
                    "pixel_only_sigma_m": exact.sigma_pixel_m})  # fmt: skip
    return out


def summarise_case(records: list[dict[str, Any]]) -> dict[str, Any]:
    ok = [r for r in records if not r["failed"]]
    e = np.array([r["error_en_m"] for r in ok], dtype=np.float64).reshape(-1, 2)
    h = np.hypot(e[:, 0], e[:, 1])
    out: dict[str, Any] = {"runs": len(records), "failed": len(records) - len(ok)}
    if h.size < 3:
        return {**out, "outliers": 0, "mc_sigma_m": None, "mc_sigma_all_m": None,
                "median_error_m": None}  # fmt: skip
    keep = h <= OUTLIER_FACTOR * float(np.median(h))
    return {
        **out,
        "outliers": int(np.count_nonzero(~keep)),
        "mc_sigma_m": float(np.sqrt(np.mean(h[keep] ** 2))),
        "mc_sigma_all_m": float(np.sqrt(np.mean(h**2))),
        "median_error_m": float(np.median(h)),
    }


def validate(
    cfg: dict[str, Any],
    *,
    dem_error: bool,
    workers: int = 1,
    scheduler: Any = None,
    progress: Progress | None = None,
) -> dict[str, Any]:
    """Run every case's Monte Carlo and compare with the predictions: ``{"config", "cases":
    [{lat_deg, lon_deg, azimuth_deg, advisor_sigma_m, exact_sigma_m, mc_sigma_m, ratio, ...}],
    "ratios": {...}}`` (ratio = advisor / Monte Carlo sigma)."""
    runs = int(cfg["batch"]["runs"])
    n = runs * len(cfg["cases"])
    t0 = time.perf_counter()
    records = map_runs(run_case, cfg, n, workers=workers, scheduler=scheduler, progress=progress)
    elapsed = time.perf_counter() - t0
    preds = predictions(cfg, dem_error=dem_error)
    cases = []
    for k, (lat, lon, az) in enumerate(cfg["cases"]):
        s = summarise_case([r for r in records if r["case"] == k])
        mc = s["mc_sigma_m"]
        p = preds[k]
        ratio = p["advisor_sigma_m"] / mc if mc else None
        cases.append({"lat_deg": lat, "lon_deg": lon, "azimuth_deg": az, **p, **s,
                      "ratio": ratio,
                      "ratio_exact": p["exact_sigma_m"] / mc if mc else None})  # fmt: skip
    return {"config": {**cfg, "dem_error": dem_error}, "cases": cases,
            "ratios": ratio_summary([c["ratio"] for c in cases]), "elapsed_s": elapsed,
            "runs": records}  # fmt: skip


def ratio_summary(ratios: list[float | None]) -> dict[str, Any]:
    r = np.array([x for x in ratios if x is not None and math.isfinite(x)], dtype=np.float64)
    if r.size == 0:
        return {"cases": 0}
    worst = np.maximum(r, 1.0 / r)
    return {
        "cases": int(r.size),
        "median": float(np.median(r)),
        "min": float(r.min()),
        "max": float(r.max()),
        "within_1_5x": int(np.count_nonzero(worst <= 1.5)),
        "within_2x": int(np.count_nonzero(worst <= 2.0)),
        "within_3x": int(np.count_nonzero(worst <= 3.0)),
    }


def choose_cases(
    dem: str,
    *,
    region: tuple[float, float, float, float],
    sites: int,
    seed: int,
    model: ErrorModel,
    solver: str = "tdlt",
    quantiles: tuple[float, ...] = (0.0, 0.5, 0.8),
    max_range_m: float = 150_000.0,
    map_dem: str | None = None,
) -> list[tuple[float, float, float]]:
    """Sites uniform in ``region`` (fixed seed) and, at each, the headings at these quantiles
    of the advisor's sigma (0 = the best, 0.5 the median): a spread of good and poor ones."""
    _truth, chart = region_terrains(dem, map_dem, region, max_range_m)
    rng = np.random.default_rng(seed)
    cam = paper_camera()
    out: list[tuple[float, float, float]] = []
    attempts = 0
    while len(out) < sites * len(quantiles) and attempts < 20 * sites:
        attempts += 1
        lat, lon = (
            float(rng.uniform(region[0], region[1])),
            float(rng.uniform(region[2], region[3])),
        )
        try:
            adv = advise_heading(chart, lat_deg=lat, lon_deg=lon, camera=cam, model=model,
                                 solver=solver)  # type: ignore[arg-type]  # fmt: skip
        except DemError:
            continue
        sig = adv.sigma_by_azimuth_m
        idx = np.flatnonzero(np.isfinite(sig))
        if idx.size < 6:
            continue
        order = idx[np.argsort(sig[idx])]
        for q in quantiles:
            k = order[min(round(q * (order.size - 1)), order.size - 1)]
            out.append((round(lat, 5), round(lon, 5), float(adv.azimuths_deg[k])))
    return out
