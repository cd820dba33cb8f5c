"""What the device knows of its own errors at one press, handed to the position fit.

The fit's covariance and its fault test are only as honest as the error model it is given
(`core.profile_fit.error_model`). At a press the device knows three things besides the
attitude chain's covariance (`core.imu.attitude_prior`):

* the map's height error round the prior: `core.dem.roughness.map_height_error` (the relief its
  own deviogram says it lacks, at most the product's stated accuracy; 0 for a procedural map,
  which is the truth by construction), measured within `ROUGHNESS_RADIUS_M`;
* the camera's focal-length uncertainty over the body's temperature span
  (`core.camera_uncertainty`);
* the extraction's pixel sigma (its median over the horizon points), at least
  `MIN_PIXEL_SIGMA_PX`.

The integrity benchmark gives its fits the same three figures (`batch.integrity_run`).
"""

from __future__ import annotations

import dataclasses
from typing import Any

from horizon_nav.core.camera_uncertainty import DEFAULT_CAMERA_UNCERTAINTY
from horizon_nav.core.dem.roughness import MapHeightError, map_height_error
from horizon_nav.core.dem.terrain import Terrain
from horizon_nav.core.profile_fit import ProfileFitOptions
from horizon_nav.core.profile_fit.error_model import NEAR_HORIZON_RESOLUTIONS

ROUGHNESS_RADIUS_M = 10_000.0  # the near field, where a metre of relief moves a horizon most
ROUGHNESS_SAMPLES = 4_000  # enough for the deviogram to 5 %, a few ms
# The fit's pixel sigma is never below the fit's default: extraction reports 0.03 px on clean
# images, but the predicted horizon itself is not that exact (interpolation, the sweep's crest
# search), and told 0.03 px the search never finds a loss it accepts (the demo's press: 9.2 s
# and HPL 114 m, against 0.5 s and 61 m at 0.1 px).
MIN_PIXEL_SIGMA_PX = 0.1


def press_map_error(terrain: Terrain, lat_deg: float, lon_deg: float,
                    dem_product: str | None = None, map_sigma_m: float | None = None
                    ) -> MapHeightError:  # fmt: skip
    """The map's height error round the prior: measured, or as the user states it."""
    if map_sigma_m is None:
        return map_height_error(terrain, lat_deg, lon_deg, radius_m=ROUGHNESS_RADIUS_M,
                                product=dem_product, samples=ROUGHNESS_SAMPLES)  # fmt: skip
    return MapHeightError(map_sigma_m, dem_product, map_sigma_m, None,
                          "stated (solver.map_sigma_m / --map-sigma-m), not measured")  # fmt: skip


def _resolution(m: MapHeightError) -> float | None:
    """The map's effective resolution where it is known not to be the ground, else None."""
    return m.roughness.resolution_m if m.roughness is not None and m.sigma_m > 0 else None


def near_horizon_limit_m(terrain: Terrain, lat_deg: float, lon_deg: float,
                         dem_product: str | None = None, map_sigma_m: float | None = None
                         ) -> float | None:  # fmt: skip
    """The horizon range below which the near-horizon test refuses a fix at this prior
    (`NEAR_HORIZON_RESOLUTIONS` x the map's effective resolution), None where not tested."""
    resolution = _resolution(press_map_error(terrain, lat_deg, lon_deg, dem_product, map_sigma_m))
    return None if resolution is None else NEAR_HORIZON_RESOLUTIONS * resolution


def press_fit_options(
    base: ProfileFitOptions,
    terrain: Terrain,
    *,
    lat_deg: float,
    lon_deg: float,
    body: str,
    pixel_sigma_px: float,
    dem_product: str | None = None,
    map_sigma_m: float | None = None,
) -> tuple[ProfileFitOptions, dict[str, Any]]:
    """``base`` with the press's error figures (module docstring), and what they were (for the
    locate JSON's ``stages.solve.error_model``). ``map_sigma_m``: the map's height error as
    the user states it (a survey-grade DTM), instead of measuring it; 0 says the map is the
    ground (a simulation on its own DEM: the DEM error model is then off altogether)."""
    m = press_map_error(terrain, lat_deg, lon_deg, dem_product, map_sigma_m)
    focal = DEFAULT_CAMERA_UNCERTAINTY.focal_sigma_ppm(body)
    resolution = _resolution(m)
    errors = dataclasses.replace(
        base.errors, dem_error=map_sigma_m != 0.0, dem_vertical_sigma_m=m.sigma_m,
        map_resolution_m=resolution, focal_sigma_ppm=focal,
    )  # fmt: skip
    sigma = max(float(pixel_sigma_px), MIN_PIXEL_SIGMA_PX)
    options = dataclasses.replace(base, pixel_sigma_px=sigma, errors=errors)
    return options, {"map_height": m.to_json(), "map_resolution_m": resolution,
                     "focal_sigma_ppm": focal, "pixel_sigma_px": sigma}  # fmt: skip
