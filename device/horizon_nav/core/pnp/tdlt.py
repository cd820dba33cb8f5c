"""Translation-only DLT (TDLT): the camera translation for a known attitude.

The appendix of the source paper ("Direct Linear Transform for Translation-Only Solutions"):
with ``K`` and the rotation known, write ``m_i = R_cam_from_body @ X_i`` (the body points in
camera axes). The paper's projection ``p_i ~ K [I | -t_paper] m_i`` has ``t_paper`` the camera
position in camera axes; here ``p_cam = m_i + t`` with ``t = t_cam_from_body = -t_paper``.
Dividing by the third row gives, per observation with ``a_i = u_i - c_x``, ``b_i = v_i - c_y``,
the two equations linear in ``t`` (the paper's rows with the sign of ``t`` flipped)::

    [kx  alpha  -a_i | -(a_i z_i - alpha y_i - kx x_i)] [t; 1] = 0      (m_i = (x_i, y_i, z_i))
    [0   ky     -b_i | -(b_i z_i - ky y_i)           ]

Here the pixels are first undistorted to normalised coordinates ``(x_n, y_n)`` (K = identity,
the same equations: the 2x2 ``[[kx, alpha], [0, ky]]`` and the distortion Jacobian are folded
into the per-observation weight), rows ``[1, 0, -x_n | m_x - x_n m_z]``, ``[0, 1, -y_n |
m_y - y_n m_z]``. 2n equations, 3 unknowns, solved (``TdltOptions.form``) either as the null
vector of the 2n x 4 matrix by SVD (scaled so its 4th component is 1) or as a 2n x 3 linear
least-squares problem. Weighted DLT (paper, after Barone et al.): each pair of rows is
left-multiplied by ``W_i``, here ``S_i D_i`` with ``S_i^T S_i`` the pixel information and
``D_i = d(uv)/d(x_n, y_n)``, so the rows are ``depth_i x`` the whitened pixel error.

Iterative reweighting (``TdltOptions.reweight``, default on): the algebraic residual is the
pixel error times the point's depth ``z_i`` (which depends on ``t``). Each further iteration
re-weights the rows by the pixel-error Jacobian at the current estimate: the rows become
``S_i (r_i + J_i delta)`` with ``r_i`` the pixel residual and ``J_i = d(uv_i)/dt`` (the
algebraic rows divided by ``z_i``, their third column re-evaluated at the predicted pixel), the
unknown re-centred on the current estimate (``t = t_k + delta``), and the same form (SVD null
vector of ``[S J | S r]`` or least squares) solved. The fixed point is ``sum J^T W r = 0``: the
maximum-likelihood (Gauss–Newton on pixel error) solution, for either form. It stops when the
step is at most ``step_tol_m``.

Conditioning: body points are centred on their centroid (in camera axes) and scaled by their
RMS spread before the first solve; steps are scaled by the scene depth.

Minimum: 2 points (4 equations, 3 unknowns). Everything is vectorised over points.
"""

from __future__ import annotations

import math
from dataclasses import dataclass, field
from typing import Literal

import numpy as np
from numpy.typing import ArrayLike, NDArray

from horizon_nav.core.camera import CameraModel, CameraModelError
from horizon_nav.core.pnp._inputs import (
    as_correspondences,
    information_matrices,
    pixel_jacobian_normalized,
    project_with_jacobian,
    whitening,
)
from horizon_nav.core.pnp.covariance import CovarianceOptions
from horizon_nav.core.pnp.pose import Pose, _as_rotation
from horizon_nav.core.pnp.result import GateOptions, PnPResult, _evaluate

F64 = NDArray[np.float64]

TDLT_MIN_POINTS = 2


@dataclass(frozen=True)
class TdltOptions:
    """Options of `solve_tdlt`.

    ``form`` (default ``"lstsq"``): ``"svd"`` (null vector of the homogeneous 2n x 4 system) or
    ``"lstsq"`` (2n x 3 least squares). ``reweight`` (default True): iterate the
    pixel-error-Jacobian reweighting to the maximum-likelihood solution; False returns the
    paper's single weighted DLT solve. ``max_iterations`` (default 30, counting the first
    solve): a reweighting that has not converged by then is a failed result.
    ``step_tol_m`` (default 1e-7 m): convergence when the translation step is at most this.
    ``gates``, ``covariance``: see `GateOptions`, `CovarianceOptions`.
    """

    form: Literal["svd", "lstsq"] = "lstsq"
    reweight: bool = True
    max_iterations: int = 30
    step_tol_m: float = 1e-7
    gates: GateOptions = field(default_factory=GateOptions)
    covariance: CovarianceOptions = field(default_factory=CovarianceOptions)

    def __post_init__(self) -> None:
        if self.form not in ("svd", "lstsq"):
            raise ValueError(f"TdltOptions.form must be 'svd' or 'lstsq', got {self.form!r}")
        if self.max_iterations < 1:
            raise ValueError(f"max_iterations must be >= 1, got {self.max_iterations}")
        if not (self.step_tol_m > 0.0 and math.isfinite(self.step_tol_m)):
            raise ValueError(f"step_tol_m must be a positive finite number, got {self.step_tol_m}")


def _solve_rows(A: F64, b: F64, form: str) -> F64 | None:
    """Solve ``A x + b = 0`` (2n x 3, 2n) as least squares or as the SVD null vector of
    ``[A | b]`` with its 4th component set to 1. None when the system is degenerate."""
    if form == "lstsq":
        x, _, rank, _ = np.linalg.lstsq(A, -b, rcond=None)
        return np.asarray(x, dtype=np.float64) if rank == 3 else None
    M = np.concatenate((A, b[:, None]), axis=1)
    _, s, vt = np.linalg.svd(M, full_matrices=False)
    v = vt[-1]
    if s[2] <= 1e-12 * s[0] or abs(v[3]) < 1e-8:
        return None
    out: F64 = v[:3] / v[3]
    return out


def solve_tdlt(
    camera: CameraModel,
    points_body_m: ArrayLike,
    uv_px: ArrayLike,
    R_cam_from_body: ArrayLike,
    *,
    weights: ArrayLike | None = None,
    options: TdltOptions | None = None,
) -> PnPResult:
    """Camera translation for a known attitude (translation-only DLT, see module docstring).

    ``points_body_m`` (N, 3) m, ``uv_px`` (N, 2) observed pixels (distorted, as imaged),
    ``R_cam_from_body`` (3, 3), ``weights`` None (1 px^-2) / (N,) / (N, 2, 2) pixel information
    (px^-2). Returns a `PnPResult` with ``method`` ``"tdlt-lstsq"`` or ``"tdlt-svd"`` and a 3x3
    translation covariance. Raises ``ValueError`` on bad inputs (shapes, non-finite values,
    fewer than 2 points, pixels the camera model cannot undistort).
    """
    opts = TdltOptions() if options is None else options
    method = f"tdlt-{opts.form}"
    X, uv = as_correspondences(points_body_m, uv_px, min_points=TDLT_MIN_POINTS, method=method)
    R = _as_rotation(R_cam_from_body, "R_cam_from_body")
    info = information_matrices(weights, X.shape[0])
    S = whitening(info)
    n = X.shape[0]
    try:
        xy = camera.pixel_to_normalized(uv)
    except CameraModelError as exc:
        raise ValueError(f"{method}: cannot undistort the observed pixels: {exc}") from None

    # First solve: the paper's weighted DLT, conditioned (centred, scaled) body points.
    m = X @ R.T
    centre = m.mean(axis=0)
    scale = float(np.sqrt(np.mean(np.sum((m - centre) ** 2, axis=1))))
    if not scale > 0.0:
        raise ValueError(f"{method}: all body points coincide; need at least 2 distinct points")
    mc = (m - centre) / scale
    rows = np.zeros((n, 2, 4))
    rows[:, 0, 0] = 1.0
    rows[:, 1, 1] = 1.0
    rows[:, 0, 2] = -xy[:, 0]
    rows[:, 1, 2] = -xy[:, 1]
    rows[:, 0, 3] = mc[:, 0] - xy[:, 0] * mc[:, 2]
    rows[:, 1, 3] = mc[:, 1] - xy[:, 1] * mc[:, 2]
    W = np.einsum("nij,njk->nik", S, pixel_jacobian_normalized(camera, xy))
    Wrows = np.einsum("nij,njk->nik", W, rows).reshape(2 * n, 4)
    sol = _solve_rows(Wrows[:, :3], Wrows[:, 3], opts.form)
    if sol is None:
        return PnPResult.failure(
            method=method, n_points=n, iterations=1,
            reason="degenerate geometry: the DLT system has rank < 3",
        )  # fmt: skip
    t = sol * scale - centre
    iterations = 1
    notes: list[str] = []

    if opts.reweight:
        converged = False
        step_m = math.inf
        while iterations < opts.max_iterations:
            p_cam = m + t
            if not np.all(p_cam[:, 2] > 0.0):
                n_behind = int(np.count_nonzero(~(p_cam[:, 2] > 0.0)))
                return PnPResult.failure(
                    method=method, n_points=n, iterations=iterations,
                    reason=f"points behind camera: {n_behind} of {n} at reweighting iteration "
                    f"{iterations}; the attitude or the correspondences are wrong",
                    candidate_pose=_pose_or_none(R, t),
                )  # fmt: skip
            uv_pred, J, z = project_with_jacobian(camera, p_cam)
            depth = float(np.median(z))
            A = np.einsum("nij,njk->nik", S, J).reshape(2 * n, 3) * depth
            b = np.einsum("nij,nj->ni", S, uv_pred - uv).reshape(2 * n)
            step = _solve_rows(A, b, opts.form)
            if step is None and opts.form == "svd":
                step = _solve_rows(A, b, "lstsq")
                notes.append(f"iteration {iterations + 1}: SVD step ill-posed, used lstsq")
            iterations += 1
            if step is None:
                return PnPResult.failure(
                    method=method, n_points=n, iterations=iterations,
                    reason="degenerate geometry: the reweighted system has rank < 3",
                    candidate_pose=_pose_or_none(R, t),
                )  # fmt: skip
            t = t + step * depth
            step_m = float(np.linalg.norm(step)) * depth
            if not math.isfinite(step_m):
                break
            if step_m <= opts.step_tol_m:
                converged = True
                break
        if not converged:
            return PnPResult.failure(
                method=method, n_points=n, iterations=iterations,
                reason=f"not converged in {iterations} iterations (last step {step_m:.3g} m > "
                f"tol {opts.step_tol_m:g} m)",
                candidate_pose=_pose_or_none(R, t),
            )  # fmt: skip

    if not np.all(np.isfinite(t)):
        return PnPResult.failure(
            method=method, n_points=n, iterations=iterations, reason="non-finite"
        )
    return _evaluate(
        camera, X, uv, info, Pose(R, t), dof=3, method=method, iterations=iterations,
        gates=opts.gates, covariance=opts.covariance, notes=tuple(notes),
    )  # fmt: skip


def _pose_or_none(R: F64, t: F64) -> Pose | None:
    return Pose(R, t) if np.all(np.isfinite(t)) else None
