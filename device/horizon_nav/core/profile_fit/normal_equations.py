"""The fit's Gauss–Newton normal equations over (east, north) on the ground, and the attitude's
small rotation when it is refined within a prior."""

from __future__ import annotations

from typing import TYPE_CHECKING

import numpy as np
from numpy.typing import NDArray

from horizon_nav.core.dem.terrain import Terrain
from horizon_nav.core.profile_fit.cost import point_irls_weights
from horizon_nav.core.profile_fit.ground import ground_tangent_basis
from horizon_nav.core.profile_fit.residuals import ProfileResiduals

if TYPE_CHECKING:
    from horizon_nav.core.profile_fit.fit import ProfileFitOptions

F64 = NDArray[np.float64]


def normal_equations(
    terrain: Terrain,
    res: ProfileResiduals,
    threshold_px: float,
    o: ProfileFitOptions,
    secant: tuple[F64, F64, NDArray[np.bool_]] | None = None,
    R_given: F64 | None = None,
) -> tuple[F64, F64, F64]:
    """Gauss–Newton information H (2, 2) m^-2, gradient g (2,) and the ground basis (3, 2);
    with an attitude prior (`ProfileFitOptions.attitude_information`), H (5, 5) and g (5,) over
    (east, north, omega) with the prior's information added (omega: the small rotation from
    ``R_given``, camera axes, rad): its inverse is the joint covariance, whose (2, 2) block is
    the position's marginal with the attitude estimated.

    ``secant`` (dr, dx, ok) of the last accepted step: the Jacobian is corrected (Broyden
    rank-one) to reproduce the residual change that step produced. The analytic Jacobian is
    first-order exact, but in the long, shallow valleys of near horizons its error along the
    valley makes plain Gauss–Newton crawl; the secant condition restores the step length.
    """
    Jh, w, B = design(terrain, res, threshold_px, o)
    if secant is not None and secant[1].size == Jh.shape[1]:
        dr, dx, both = secant
        dx_pos = dx[:2]
        nx = float(dx_pos @ dx_pos)
        if nx > 0.0:  # correct the position columns only (metres and radians do not mix)
            Jh = Jh.copy()
            Jh[:, :2] += np.where(both[:, None], np.outer(dr - Jh @ dx, dx_pos) / nx, 0.0)
    H: F64 = (Jh * w[:, None]).T @ Jh
    g: F64 = (Jh * w[:, None]).T @ res.r_px
    info_att = o.attitude_information()
    if H.shape[0] == 5 and info_att is not None:
        omega = attitude_offset(res, R_given)
        H[2:, 2:] += info_att
        g[2:] += info_att @ omega
    return H, g, B


def attitude_offset(res: ProfileResiduals, R_given: F64 | None) -> F64:
    """The rotation vector (rad, camera axes) from the given attitude to the residuals' one."""
    if R_given is None or res.R_cam_from_body is None:
        return np.zeros(3)
    from scipy.spatial.transform import Rotation

    out: F64 = np.asarray(
        Rotation.from_matrix(res.R_cam_from_body @ R_given.T).as_rotvec(), dtype=np.float64
    )
    return out


def design(
    terrain: Terrain, res: ProfileResiduals, threshold_px: float, o: ProfileFitOptions
) -> tuple[F64, F64, F64]:
    """The design matrix (N, 2 or 5: east, north on the ground, then the attitude's rotation
    when refined), the weights (N,) px^-2 and the ground basis (3, 2)."""
    B = ground_tangent_basis(terrain, res.p_body)
    w = point_irls_weights(res, threshold_px) / o.pixel_sigma_px**2
    A = res.J @ B
    if o.refines_attitude and res.J_rot is not None:
        A = np.concatenate((A, res.J_rot), axis=1)
    return A, w, B
