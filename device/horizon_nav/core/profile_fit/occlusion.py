"""Ground nearer than the map resolves can hide the mapped horizon, never lower it.

A rock, a rim or a rise a few hundred metres away that the map does not hold stands in front
of the far horizon the map predicts: the observed skyline is then *above* the predicted one,
by as much as the near ground's angle, and says nothing about the far terrain behind it. The
other way round is not possible: where the map's terrain stands above the observed skyline,
that terrain would be in view (up to the map's height error, which the error model holds).
On a realistic lunar map (GLD100 with sub-resolution relief, 300 runs) 22 % of presses failed
their residual test; at the true position 10-90 % of their horizon was such near ground, 7-45
px above the predicted skyline, while the rest matched to pixel noise.

So, where the map is known not to be the ground (`FitErrorModel.occlusion`):

* the fit's cost stops growing for a residual beyond its Huber threshold on the observed-above
  side (``r < -threshold``, `cost.huber_rho`): the point costs ``threshold^2 / 2`` and has no
  weight, so hidden stretches do not drag the position off the part of the horizon that is
  the map's;
* before the covariance and the residual test, `set_aside_occluded` takes out the points more
  than ``k`` of their own sigmas (pixel noise and the map's height error) above the predicted
  skyline; the test and the covariance are those of the points left;
* a fix whose horizon is mostly hidden (more than `MAX_OCCLUDED_FRACTION`) is a near-horizon
  fault (`core.integrity.assess`): what is left is a sliver that a wrong place matches too.
"""

from __future__ import annotations

from dataclasses import replace

import numpy as np
from numpy.typing import NDArray

from horizon_nav.core.profile_fit.error_model import PointErrors
from horizon_nav.core.profile_fit.residuals import ProfileResiduals

F64 = NDArray[np.float64]
MAX_OCCLUDED_FRACTION = 0.5


def set_aside_occluded(
    res: ProfileResiduals, pe: PointErrors, pixel_sigma_px: float, k: float
) -> ProfileResiduals:
    """``res`` without the points whose observed skyline lies more than ``k`` sigma (pixel
    noise and the DEM's part, ``pe.omega``) above the predicted one; ``occluded`` marks them."""
    z = res.r_px * np.sqrt(pe.omega)
    occ = res.ok & (z < -k * pixel_sigma_px)
    if not occ.any():
        return replace(res, occluded=occ)
    keep = res.ok & ~occ

    def rows(a: F64 | None) -> F64 | None:
        if a is None:
            return None
        out: F64 = np.where(keep.reshape((-1,) + (1,) * (a.ndim - 1)), a, 0.0)
        return out

    return replace(
        res,
        ok=keep,
        occluded=occ,
        r_px=np.where(keep, res.r_px, 0.0),
        J=np.where(keep[:, None], res.J, 0.0),
        points_body=np.where(keep[:, None], res.points_body, np.nan),
        J_rot=rows(res.J_rot),
        J_height=rows(res.J_height),
    )


def occluded_fraction(res: ProfileResiduals) -> float:
    """The fraction of the predicted points set aside as hidden by near ground (0 when none
    were, or the residuals were never sorted)."""
    if res.occluded is None:
        return 0.0
    n_occ = int(np.count_nonzero(res.occluded))
    total = res.n_ok + n_occ
    return n_occ / total if total else 0.0


def mostly_hidden(res: ProfileResiduals) -> bool:
    """More than `MAX_OCCLUDED_FRACTION` of the horizon set aside: too little left to fix on."""
    return occluded_fraction(res) > MAX_OCCLUDED_FRACTION
