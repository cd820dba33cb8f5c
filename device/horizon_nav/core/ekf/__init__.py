"""Navigation filter over position fixes (ARCHITECTURE.md "Navigation filter").

`NavigationEkf` holds (x, y, z, vx, vy, vz) in the body-fixed frame with a constant-velocity
process (`ConstantVelocity`); fixes are position measurements with their covariance, applied
in Joseph form behind an innovation chi-square gate; `surface_update` adds the "standing on
the DEM" pseudo-measurement. `consistency` holds NEES / NIS and their chi-square bounds. A
fix's error shared with later fixes of the same view (the map's) is fused by split
covariance intersection (`shared_error`).
"""

from horizon_nav.core.ekf.consistency import chi2_mean_bounds, nees, nis
from horizon_nav.core.ekf.filter import EkfInputError, FilterState, NavigationEkf, UpdateOutcome
from horizon_nav.core.ekf.model import ConstantVelocity
from horizon_nav.core.ekf.shared_error import SharedFixError
from horizon_nav.core.ekf.surface import surface_update

__all__ = [
    "ConstantVelocity",
    "EkfInputError",
    "FilterState",
    "NavigationEkf",
    "SharedFixError",
    "UpdateOutcome",
    "chi2_mean_bounds",
    "nees",
    "nis",
    "surface_update",
]
