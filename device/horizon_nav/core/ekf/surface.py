"""The user stands on the ground: "height above the DEM = eye height" as a pseudo-measurement.

h(x) = geodetic height of the position minus the DEM height below it; its gradient is the
local vertical minus the ground slope (`height_gradient`). The noise ``sigma_m`` covers the
DEM's vertical error and how well the eye height is known. Fixes from `locate_profile`
already carry this constraint (its ``surface_sigma_m``): apply it here only to fixes without
it (the 6-DOF solvers with the fusion off, Gaussian test fixes), or it counts twice.
"""

from __future__ import annotations

import math

import numpy as np

from horizon_nav.core.dem.terrain import Terrain
from horizon_nav.core.ekf.filter import EkfInputError, NavigationEkf, UpdateOutcome
from horizon_nav.core.frames import body_to_geodetic
from horizon_nav.core.profile_fit.ground import height_gradient
from horizon_nav.core.raytrace import terrain_heights


def surface_update(
    ekf: NavigationEkf,
    terrain: Terrain,
    *,
    eye_height_m: float = 1.7,
    sigma_m: float = 1.0,
    gate: bool = True,
) -> UpdateOutcome:
    """Apply the constraint at the filter's current time. ``EkfInputError`` where the DEM
    has no height under the estimate."""
    if not sigma_m > 0.0:
        raise EkfInputError(f"surface sigma_m must be > 0, got {sigma_m}")
    s = ekf.state
    p = s.x[:3]
    lat, lon, h = body_to_geodetic(p, terrain.body)
    g, _covered = terrain_heights(terrain, np.atleast_1d(lat), np.atleast_1d(lon))
    ground = float(g[0])
    if not math.isfinite(ground):
        raise EkfInputError(
            f"no DEM height under the estimate ({math.degrees(float(lat)):.5f}, "
            f"{math.degrees(float(lon)):.5f}): the surface constraint needs the site's DEM"
        )
    H = np.zeros((1, 6))
    H[0, :3] = height_gradient(terrain, p)
    innovation = np.array([eye_height_m - (float(h) - ground)])
    return ekf.apply(s.t_ns, innovation, H, np.array([[sigma_m**2]]), kind="surface", gate=gate)
