"""Position from the horizon profile, on the surface (our method; the paper's GNC association
is `horizon_nav.core.associate`).

The observed horizon pixels and the horizon predicted in the same vertical planes are compared
across the curve (`normals`, `residuals`), and the position on the ground that best explains
them is found by a coarse grid over the prior and Levenberg–Marquardt with re-prediction
(`fit`). `horizon_nav.core.locate.locate_profile` turns the fit into a fix with a PnP solver.
"""

from horizon_nav.core.profile_fit.fit import (
    FitIteration,
    ProfileFit,
    ProfileFitOptions,
    fit_position,
)
from horizon_nav.core.profile_fit.normals import curve_normals
from horizon_nav.core.profile_fit.residuals import ProfileResiduals, profile_residuals

__all__ = [
    "FitIteration",
    "ProfileFit",
    "ProfileFitOptions",
    "ProfileResiduals",
    "curve_normals",
    "fit_position",
    "profile_residuals",
]
