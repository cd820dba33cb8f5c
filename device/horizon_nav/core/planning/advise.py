"""Where to point: the heading whose horizon gives the best predicted fix.

One 360 degree horizon sweep at the site (``sweep_points_per_fov`` azimuths per horizontal
FOV), then for every candidate heading the points inside a level camera's FOV go to
`information.predict_fix`, each standing for ``observed_points / points in the window``
observed points. A heading with too few horizon points in the image has an infinite sigma.
Fast enough to run on the device after the star image (BENCHMARKS.md: 36 headings).

Given the Sun (``sun_dir_body``) on a black-sky body, only the crests the Sun lights count
(`illumination.lit_crests`): a shadowed crest does not stand against the sky, and the image's
skyline there is lit ground below it. A heading whose crests are lit in less than
``min_lit_fraction`` of its window gets no fix: on 20 rendered demo-terrain presses the
advisor's headings failed their residual test at lit fractions of 0.83-0.98 and fixed at
0.95-1.0 (the Sun 104-167 deg to the side); facing away from the Sun every crest is lit.
0.97 was chosen on 31 demo sites (all then fixed); `make bench-headings` measures it on
others. The lit test adds about 16 ms per site (1,536 crests) to the advisor.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np
from numpy.typing import ArrayLike, NDArray

from horizon_nav.core.camera import CameraModel
from horizon_nav.core.dem.height_error import terrain_slope
from horizon_nav.core.dem.terrain import Terrain
from horizon_nav.core.frames import R_cam_from_enu
from horizon_nav.core.horizon.predict import HorizonOptions, horizon_profile, observer_above_ground
from horizon_nav.core.planning.illumination import lit_crests
from horizon_nav.core.planning.information import (
    ErrorModel,
    FixPrediction,
    Solver,
    predict_fix,
    site_geometry,
)

F64 = NDArray[np.float64]
DEFAULT_MODEL = ErrorModel()
DEFAULT_HORIZON = HorizonOptions()
MIN_LIT_FRACTION = 0.97


@dataclass(frozen=True)
class HeadingAdvice:
    """The advice at one site.

    ``best_azimuth_deg`` (None when no heading gives a fix) and its ``best_sigma_horizontal_m``
    (inf then); per candidate heading ``azimuths_deg`` (K,), ``sigma_by_azimuth_m`` (K,; inf
    where no fix), ``predictions`` (`FixPrediction` each) and ``median_range_m`` (K,; the
    horizon's median range in the FOV, NaN where none), ``lit_fraction`` (K,; the share of
    the window's crests the Sun lights, 1 where no Sun was given). ``lat_deg``/``lon_deg``
    the site.
    """

    lat_deg: float
    lon_deg: float
    best_azimuth_deg: float | None
    best_sigma_horizontal_m: float
    azimuths_deg: F64
    sigma_by_azimuth_m: F64
    median_range_m: F64
    lit_fraction: F64
    predictions: tuple[FixPrediction, ...]
    solver: Solver

    @property
    def ok(self) -> bool:
        return self.best_azimuth_deg is not None


def advise_heading(
    terrain: Terrain,
    *,
    lat_deg: float,
    lon_deg: float,
    camera: CameraModel,
    model: ErrorModel = DEFAULT_MODEL,
    solver: Solver = "tdlt",
    azimuths_deg: NDArray[np.float64] | list[float] | None = None,
    height_above_ground_m: float = 1.7,
    elevation_deg: float | None = 0.0,
    sweep_points_per_fov: int = 128,
    horizon: HorizonOptions = DEFAULT_HORIZON,
    sun_dir_body: ArrayLike | None = None,
    min_lit_fraction: float = MIN_LIT_FRACTION,
) -> HeadingAdvice:
    """Predicted horizontal sigma for each heading at a site, and the best one.

    ``azimuths_deg``: candidate headings (default 36, every 10 deg from north).
    ``elevation_deg``: the camera's pitch (0: level, as the batch; None: centred on the
    median horizon elevation of each heading). ``sun_dir_body``: the unit vector towards the
    Sun (body frame) at the press, None to leave illumination out (module docstring). Raises
    `DemOutsideCoverage` when the site has no DEM height; ``ValueError`` on bad arguments.
    """
    if sweep_points_per_fov < 16:
        raise ValueError(f"sweep_points_per_fov must be >= 16, got {sweep_points_per_fov}")
    az_deg: F64 = np.atleast_1d(
        np.asarray(np.arange(36) * 10.0 if azimuths_deg is None else azimuths_deg, dtype=np.float64)
    )
    if az_deg.ndim != 1 or az_deg.size == 0 or not np.isfinite(az_deg).all():
        raise ValueError("azimuths_deg must be a non-empty 1-D array of finite degrees")
    obs = observer_above_ground(
        terrain,
        math.radians(lat_deg),
        math.radians(lon_deg),
        height_above_ground_m=height_above_ground_m,
    )
    hfov = camera.hfov_rad
    n_sweep = math.ceil(2.0 * math.pi / hfov * sweep_points_per_fov)
    step = 2.0 * math.pi / n_sweep
    sweep_az: F64 = np.arange(n_sweep, dtype=np.float64) * step
    prof = horizon_profile(terrain, obs, sweep_az, horizon)
    ok = prof.ok
    az_all = prof.azimuth_rad[ok]
    X_all = prof.p_body[ok]
    el_all = prof.elevation_rad[ok]
    rng_all = prof.range_m[ok]
    lit = _lit(terrain, X_all, obs.p_body, sun_dir_body)
    site = site_geometry(terrain, obs.p_body, model)
    slope = (
        terrain_slope(terrain, prof.lat_rad[ok], prof.lon_rad[ok], site.posting_m)
        if model.dem_error
        else np.zeros(az_all.size)
    )
    spacing = hfov / max(model.observed_points - 1, 1)
    half = 0.5 * hfov + 1e-9
    preds: list[FixPrediction] = []
    sigma = np.full(az_deg.size, math.inf)
    med_rng = np.full(az_deg.size, math.nan)
    lit_frac = np.ones(az_deg.size)
    for k, a_deg in enumerate(az_deg):
        a = math.radians(float(a_deg))
        # Window of the FOV; every sweep azimuth counts, the failed ones too (no point there).
        n_window = int(np.count_nonzero(np.abs(_wrap(sweep_az - a)) <= half))
        sel = np.abs(_wrap(az_all - a)) <= half
        if sel.any():
            med_rng[k] = float(np.median(rng_all[sel]))
            lit_frac[k] = float(np.count_nonzero(lit[sel])) / float(np.count_nonzero(sel))
        sel &= lit
        if not sel.any() or lit_frac[k] < min_lit_fraction:
            none = np.empty((0, 3))
            preds.append(predict_fix(site, camera=camera, R_cam_from_body=np.eye(3),
                                     points_body=none, solver=solver, model=model))  # fmt: skip
            continue
        el = 0.0 if elevation_deg is None else math.radians(elevation_deg)
        if elevation_deg is None:
            el = float(np.median(el_all[sel]))
        R = R_cam_from_enu(a, el) @ obs.R_enu_from_body
        pred = predict_fix(
            site,
            camera=camera,
            R_cam_from_body=R,
            points_body=X_all[sel],
            slope=slope[sel],
            point_weight=model.observed_points / max(n_window, 1),
            spacing_rad=spacing,
            solver=solver,
            model=model,
        )
        preds.append(pred)
        sigma[k] = pred.sigma_horizontal_m
    finite = np.isfinite(sigma)
    best = int(np.argmin(np.where(finite, sigma, np.inf))) if finite.any() else None
    return HeadingAdvice(
        lat_deg=float(lat_deg),
        lon_deg=float(lon_deg),
        best_azimuth_deg=None if best is None else float(np.mod(az_deg[best], 360.0)),
        best_sigma_horizontal_m=math.inf if best is None else float(sigma[best]),
        azimuths_deg=az_deg,
        sigma_by_azimuth_m=sigma,
        median_range_m=med_rng,
        lit_fraction=lit_frac,
        predictions=tuple(preds),
        solver=solver,
    )


def _lit(terrain: Terrain, points_body: F64, observer_body: F64, sun_dir_body: ArrayLike | None
         ) -> NDArray[np.bool_]:  # fmt: skip
    """Which sweep crests the camera will see lit (all when illumination is left out)."""
    if sun_dir_body is None or not terrain.body.black_sky:
        return np.ones(points_body.shape[0], dtype=np.bool_)
    return lit_crests(terrain, points_body, sun_dir_body, observer_body=observer_body)


def _wrap(a: F64) -> F64:
    out: F64 = np.mod(a + math.pi, 2.0 * math.pi) - math.pi
    return out
