"""Where to point after a press refused for its horizon: a farther, informative view.

A fix from a horizon nearer than the map resolves is refused (`core.integrity`'s near-horizon
test), and one whose residuals the map cannot explain mostly comes from near ground the map
does not hold. The next press should face a heading whose horizon is far enough for the map
and shaped enough to fix from: the heading advisor (`advise`) predicts the fix at every
candidate heading from one 360 degree sweep; among the headings whose horizon's median range
(the statistic the near-horizon test uses) is at least ``min_range_m``, the best predicted fix
wins; when none reaches it, the farthest horizon.

The farthest horizon alone was tried first: on realistic GLD100 (150 runs, seed 0) it pointed
at massifs 50-90 km away whose fixes mostly failed their residual test again (27 of 61 second
presses gave a fix); the advisor's pick among far-enough headings gave 46 of 61.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np
from numpy.typing import ArrayLike, NDArray

from horizon_nav.core.camera import CameraModel
from horizon_nav.core.dem.terrain import Terrain
from horizon_nav.core.frames import R_enu_from_body_radial
from horizon_nav.core.planning.advise import advise_heading
from horizon_nav.core.press_sun import SUN_CLEARANCE_DEG

F64 = NDArray[np.float64]


@dataclass(frozen=True)
class RetryHeading:
    """``azimuth_deg`` the heading to face next (None when no heading has a horizon),
    ``median_range_m`` its horizon's median range and ``sigma_horizontal_m`` its predicted fix
    (inf when none), ``far_enough`` whether its range reaches the ``min_range_m`` asked."""

    azimuth_deg: float | None
    median_range_m: float
    sigma_horizontal_m: float
    far_enough: bool


def headings_clear_of_sun(p_body: ArrayLike, sun_dir_body: ArrayLike, step_deg: float = 10.0
                          ) -> F64:  # fmt: skip
    """Candidate azimuths (deg) every ``step_deg`` at ``p_body`` (body frame, m), without
    those within ``180 - SUN_CLEARANCE_DEG`` of the Sun's azimuth while it is up
    (``sun_dir_body``: towards the Sun): no glare in the horizon image, the slopes in view
    lit from the front, and by day the turn that separates the accelerometer's bias."""
    candidates: F64 = np.arange(0.0, 360.0, step_deg)
    p = np.asarray(p_body, dtype=np.float64).reshape(3)
    sun = R_enu_from_body_radial(p) @ np.asarray(sun_dir_body, dtype=np.float64).reshape(3)
    if sun[2] > 0.0:
        sun_az = math.degrees(math.atan2(float(sun[0]), float(sun[1])))
        off = np.abs((candidates - sun_az + 180.0) % 360.0 - 180.0)
        candidates = candidates[off >= SUN_CLEARANCE_DEG]
    return candidates


def retry_heading(
    terrain: Terrain,
    *,
    lat_deg: float,
    lon_deg: float,
    camera: CameraModel,
    min_range_m: float | None = None,
    azimuths_deg: ArrayLike | None = None,
    avoid_azimuth_deg: float | None = None,
    sun_dir_body: ArrayLike | None = None,
) -> RetryHeading:
    """The heading (of ``azimuths_deg``, default every 10 degrees) for the next press at the
    site (module docstring); ``min_range_m`` None accepts any range; ``avoid_azimuth_deg``:
    the heading of the press that was refused, whose view (half a field of view either side)
    is not suggested again; ``sun_dir_body``: towards the Sun at the press (body frame), so
    only views whose crests it lights are suggested (`advise`). Raises `DemOutsideCoverage`
    when the site has no DEM height, ``ValueError`` on bad candidates."""
    given = np.arange(36) * 10.0 if azimuths_deg is None else azimuths_deg
    cand: F64 = np.atleast_1d(np.asarray(given, dtype=np.float64))
    if avoid_azimuth_deg is not None:
        off = np.abs((cand - avoid_azimuth_deg + 180.0) % 360.0 - 180.0)
        away = off >= 0.5 * math.degrees(camera.hfov_rad)
        cand = cand[away] if away.any() else cand  # only that view: better than none
    advice = advise_heading(terrain, lat_deg=lat_deg, lon_deg=lon_deg, camera=camera,
                            azimuths_deg=cand, sun_dir_body=sun_dir_body)  # fmt: skip
    rng = np.nan_to_num(advice.median_range_m, nan=-1.0)
    if not (rng > 0.0).any():
        return RetryHeading(None, math.nan, math.inf, False)
    far = rng >= (0.0 if min_range_m is None else min_range_m)
    sigma = np.where(far, advice.sigma_by_azimuth_m, np.inf)
    # nothing far enough, or no heading with a predicted fix: the farthest horizon
    k = int(np.argmin(sigma)) if np.isfinite(sigma).any() else int(np.argmax(rng))
    return RetryHeading(
        azimuth_deg=float(np.mod(advice.azimuths_deg[k], 360.0)),
        median_range_m=float(rng[k]),
        sigma_horizontal_m=float(advice.sigma_by_azimuth_m[k]),
        far_enough=bool(far[k]),
    )
