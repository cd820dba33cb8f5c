"""Where to point when the horizon in view was too near for the map: the farthest horizon.

A fix from a horizon nearer than the map resolves is refused (`core.integrity`'s near-horizon
test), and one whose residuals the map cannot explain mostly comes from near ground the map does
not hold. The next press should face the heading whose horizon is farthest: one 360 degree sweep
at the site (`horizon_profile`, 1 degree steps); for each candidate heading the median range of
the horizon inside a level camera's field of view (the statistic the near-horizon test uses); the
farthest wins. A heading where under half the window has a horizon scores NaN.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np
from numpy.typing import ArrayLike, NDArray

from horizon_nav.core.camera import CameraModel
from horizon_nav.core.dem.terrain import Terrain
from horizon_nav.core.horizon.predict import HorizonOptions, horizon_profile, observer_above_ground

F64 = NDArray[np.float64]
SWEEP_STEP_DEG = 1.0
MIN_WINDOW_FRACTION = 0.5  # of the window's sweep azimuths that must have a horizon
DEFAULT_HORIZON = HorizonOptions()


@dataclass(frozen=True)
class FarView:
    """``azimuth_deg`` the heading with the farthest horizon (None when no heading has one),
    ``median_range_m`` its median horizon range (NaN then), and per candidate
    ``azimuths_deg`` / ``median_range_by_azimuth_m`` (NaN where too little horizon)."""

    azimuth_deg: float | None
    median_range_m: float
    azimuths_deg: F64
    median_range_by_azimuth_m: F64


def farthest_horizon_heading(
    terrain: Terrain,
    *,
    lat_deg: float,
    lon_deg: float,
    camera: CameraModel,
    azimuths_deg: ArrayLike | None = None,
    height_above_ground_m: float = 1.7,
    horizon: HorizonOptions = DEFAULT_HORIZON,
) -> FarView:
    """The heading (of ``azimuths_deg``, default every 10 degrees) whose horizon in a level
    camera's view is farthest from the site (module docstring). Raises `DemOutsideCoverage`
    when the site has no DEM height, ``ValueError`` on an empty candidate list."""
    default = np.arange(36) * 10.0
    given = default if azimuths_deg is None else azimuths_deg
    cand: F64 = np.atleast_1d(np.asarray(given, dtype=np.float64))
    if cand.ndim != 1 or cand.size == 0 or not np.isfinite(cand).all():
        raise ValueError("azimuths_deg must be a non-empty 1-D array of finite degrees")
    obs = observer_above_ground(terrain, math.radians(lat_deg), math.radians(lon_deg),
                                height_above_ground_m=height_above_ground_m)  # fmt: skip
    sweep = np.arange(0.0, 360.0, SWEEP_STEP_DEG)
    prof = horizon_profile(terrain, obs, np.radians(sweep), horizon)
    rng = np.where(prof.ok, prof.range_m, np.nan)
    half = 0.5 * math.degrees(camera.hfov_rad)
    med = np.full(cand.size, np.nan)
    for j, az in enumerate(cand):
        window = rng[np.abs((sweep - az + 180.0) % 360.0 - 180.0) <= half]
        seen = window[np.isfinite(window)]
        if window.size and seen.size >= MIN_WINDOW_FRACTION * window.size:
            med[j] = float(np.median(seen))
    if not np.isfinite(med).any():
        return FarView(None, math.nan, cand, med)
    best = int(np.nanargmax(med))
    return FarView(float(np.mod(cand[best], 360.0)), float(med[best]), cand, med)
