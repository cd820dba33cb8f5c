"""Covariance of a PnP solution from the information matrix ``J^T W J``.

``J`` is the analytic Jacobian of the pixel reprojection error (distortion included) and ``W``
the per-observation 2x2 pixel information (inverse covariance, px^-2; see `information_matrices`).
By default the covariance is ``(J^T W J)^-1``: the pixel-noise model the weights state. With
``CovarianceOptions.scale_by_residual_variance`` it is multiplied by the a-posteriori variance
factor ``chi2 / (2N - dof)`` (``chi2 = sum r^T W r``), for weights known only up to scale.

Parameters and the layout of ``covariance_cam``:

* translation-only (TDLT, 3x3): ``t_cam_from_body`` (m), rotation held fixed.
* 6-DOF (6x6): ``[omega, t]`` where the true rotation is ``exp([omega]x) @ R`` (small-angle
  vector in the camera frame, rad) and ``t`` is ``t_cam_from_body`` (m). Internally the solver
  uses the better conditioned ``(omega, delta)`` with ``p_cam -> exp([omega]x) p_cam + delta``
  (attitude about the camera centre, camera displacement); ``t = exp([omega]x) t + delta``.

Camera position ``p = -R^T t``: in the body frame, and in the local radial ENU frame
(`frames.R_enu_from_body_radial` at the camera position), both (3, 3) m^2.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np
from numpy.typing import NDArray

from horizon_nav.core.pnp.pose import Pose, skew

F64 = NDArray[np.float64]

MAX_CONDITION = 1e14
"""Information matrices with a larger condition number count as singular (unobservable)."""


@dataclass(frozen=True)
class CovarianceOptions:
    """How the solution covariance is computed.

    ``scale_by_residual_variance`` (default False): multiply ``(J^T W J)^-1`` by
    ``chi2 / (2N - dof)``; off, the weights are taken as the true pixel information.
    """

    scale_by_residual_variance: bool = False


@dataclass(frozen=True)
class CovarianceEstimate:
    """``covariance_cam`` (3x3 or 6x6, see module docstring), the camera position's
    ``covariance_position_body`` and ``covariance_position_enu`` (3x3, m^2), the information
    matrix's ``condition`` number and the applied ``scale`` (1 unless scaled by residuals)."""

    covariance_cam: F64
    covariance_position_body: F64
    covariance_position_enu: F64
    condition: float
    scale: float


def pose_jacobian(J_pcam: F64, p_cam_m: F64) -> F64:
    """(N, 2, 6) pixel Jacobian w.r.t. ``(omega, delta)``: ``p_cam -> exp(omega) p_cam + delta``."""
    J_w = np.einsum("nij,njk->nik", J_pcam, -skew(p_cam_m))
    out: F64 = np.concatenate((J_w, J_pcam), axis=2)
    return out


def information(J: F64, info: F64) -> F64:
    """``sum_i J_i^T W_i J_i``: (N, 2, P) Jacobian, (N, 2, 2) information -> (P, P)."""
    H: F64 = np.einsum("nip,nij,njq->pq", J, info, J)
    return 0.5 * (H + H.T)


def estimate(
    pose: Pose,
    H: F64,
    *,
    dof: int,
    chi2: float,
    n_obs: int,
    options: CovarianceOptions,
) -> CovarianceEstimate | str:
    """Covariances from the information ``H`` ((3,3) for dof 3, (6,6) for dof 6, in the
    internal parameters), or a reason string when ``H`` is singular.

    The condition number is that of ``H`` with unit diagonal (Jacobi scaling): radians and
    metres, and points tens of kilometres away, put the raw diagonal 10 orders of magnitude
    apart without any parameter being unobservable."""
    d = np.sqrt(np.clip(np.diag(H), 0.0, None))
    if not np.all(d > 0.0):
        return "information matrix singular: a pose parameter has no information at all"
    eig = np.linalg.eigvalsh(H / np.outer(d, d))
    cond = float(eig[-1] / eig[0]) if eig[0] > 0.0 else float("inf")
    if not np.isfinite(cond) or cond > MAX_CONDITION:
        return (
            f"information matrix singular (condition {cond:.3g} > {MAX_CONDITION:.0e}): the "
            "points do not constrain the pose"
        )
    C = np.linalg.inv(H)
    scale = 1.0
    if options.scale_by_residual_variance and n_obs > dof:
        scale = chi2 / (n_obs - dof)
    C = 0.5 * (C + C.T) * scale
    R = pose.R_cam_from_body
    if dof == 3:
        C_cam = C
        C_delta = C
    else:
        T = np.eye(6)
        T[3:, :3] = -skew(pose.t_cam_from_body)
        C_cam = T @ C @ T.T
        C_delta = C[3:, 3:]
    # p = -R^T t (TDLT) / p' = p - R^T delta (6-DOF): the same linear map
    C_body = R.T @ C_delta @ R
    R_enu = pose.R_enu_from_body()
    C_enu = R_enu @ C_body @ R_enu.T
    return CovarianceEstimate(
        covariance_cam=0.5 * (C_cam + C_cam.T),
        covariance_position_body=0.5 * (C_body + C_body.T),
        covariance_position_enu=0.5 * (C_enu + C_enu.T),
        condition=cond,
        scale=scale,
    )
