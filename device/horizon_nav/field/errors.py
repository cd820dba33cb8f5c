"""A fix's error against the GNSS truth, and the statistics over many.

The error is ``p_fix - p_truth`` in east-north-up at the truth, "up" along the ellipsoid
normal (`core.frames.R_enu_from_body` at the geodetic latitude: WGS84 on the Earth; on the
Moon's sphere it is the radial). Horizontal = |(east, north)|, vertical = up (signed: positive
when the fix is above the truth).

Vertical datum: the pipeline puts the fix on the DEM (1.7 m above it), so its height is in the
datum of the DEM heights it was solved on, while GNSS heights are above the ellipsoid. The DEM
loader converts geoid heights (SRTM's EGM96, `core.dem.geoid`) to ellipsoidal heights, so
``dem_geoid_offset_m`` is 0 by default; it is an explicit override for fixes solved on heights
left in a geoid (the height of that zero above the ellipsoid: about -33.5 m for EGM96 at Big
Tujunga), added to the fix's height. ``antenna_above_camera_m`` is how far the GNSS antenna
sat above the camera; it is taken off the truth's height.

CEP50 / CEP95: the 50th / 95th percentiles of the horizontal errors (numpy's linear
interpolation), over the fixes that succeeded and have truth.
"""

from __future__ import annotations

import math
from dataclasses import dataclass
from typing import Any

import numpy as np
from numpy.typing import NDArray

from horizon_nav.core.bodies import Body
from horizon_nav.core.frames import R_enu_from_body, R_enu_from_body_radial, geodetic_to_body
from horizon_nav.field.truth import GnssTruth

F64 = NDArray[np.float64]


@dataclass(frozen=True)
class FixError:
    """``enu_m`` (3,) at the truth; ``horizontal_m``, ``vertical_m``; ``sigma_horizontal_m``
    the fix's own claim (sqrt of the trace of its horizontal covariance) and ``nees_horizontal``
    (the error normalised by that covariance, 2 dof: 2 on average when the claim is honest),
    None without a covariance."""

    enu_m: F64
    horizontal_m: float
    vertical_m: float
    sigma_horizontal_m: float | None
    nees_horizontal: float | None


def fix_position_body(result: dict[str, Any], body: Body) -> F64:
    """The fix's body-fixed position from result.json (``position_body_m``, else geodetic)."""
    p = result.get("position_body_m")
    if p is not None:
        out: F64 = np.asarray(p, dtype=np.float64).reshape(3)
        return out
    lat, lon, h = result.get("lat_deg"), result.get("lon_deg"), result.get("height_m")
    if lat is None or lon is None or h is None:
        raise ValueError("result.json says ok but has no position (position_body_m or lat/lon)")
    return geodetic_to_body(math.radians(lat), math.radians(lon), float(h), body)


def fix_error(
    result: dict[str, Any],
    truth: GnssTruth,
    body: Body,
    *,
    dem_geoid_offset_m: float = 0.0,
    antenna_above_camera_m: float = 0.0,
) -> FixError:
    """The error of a successful fix (module docstring)."""
    lat, lon = math.radians(truth.lat_deg), math.radians(truth.lon_deg)
    p_truth = geodetic_to_body(lat, lon, truth.height_m - antenna_above_camera_m, body)
    p_fix = fix_position_body(result, body)
    d = p_fix - p_truth
    enu: F64 = R_enu_from_body(lat, lon) @ d
    enu[2] += dem_geoid_offset_m
    sigma = nees = None
    cov = result.get("covariance_enu_m2")
    if cov is not None:
        # the pipeline's covariance is in the radial ENU at the fix (`core.locate`)
        C = np.asarray(cov, dtype=np.float64)[:2, :2]
        e2 = (R_enu_from_body_radial(p_fix) @ d)[:2]
        if np.all(np.isfinite(C)) and np.linalg.det(C) > 0:
            sigma = float(math.sqrt(np.trace(C)))
            nees = float(e2 @ np.linalg.solve(C, e2))
    return FixError(enu_m=enu, horizontal_m=float(math.hypot(enu[0], enu[1])),
                    vertical_m=float(enu[2]), sigma_horizontal_m=sigma,
                    nees_horizontal=nees)  # fmt: skip


def error_statistics(horizontal_m: list[float], vertical_m: list[float]) -> dict[str, Any]:
    """CEP50/CEP95 and the median vertical error (signed and absolute); None when empty."""
    h = np.asarray(horizontal_m, dtype=np.float64)
    v = np.asarray(vertical_m, dtype=np.float64)
    if h.size == 0:
        return {"cep50_m": None, "cep95_m": None, "median_vertical_m": None,
                "median_abs_vertical_m": None, "rms_horizontal_m": None,
                "max_horizontal_m": None}  # fmt: skip
    return {
        "cep50_m": float(np.percentile(h, 50)),
        "cep95_m": float(np.percentile(h, 95)),
        "median_vertical_m": float(np.median(v)),
        "median_abs_vertical_m": float(np.median(np.abs(v))),
        "rms_horizontal_m": float(np.sqrt(np.mean(h**2))),
        "max_horizontal_m": float(h.max()),
    }
