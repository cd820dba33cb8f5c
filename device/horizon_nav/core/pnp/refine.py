"""Weighted 6-DOF pose refinement: Levenberg–Marquardt on the pixel reprojection error.

This is how observation weights enter 6-DOF solving: OpenCV's EPnP / SQPnP take none, so their
solution (or a prior pose) is the start of this refinement, which minimises
``sum_i r_i^T W_i r_i`` with ``r_i`` the predicted minus observed pixel (full camera model,
distortion included) and ``W_i`` the pixel information: scalar (N,) or 2x2 (N, 2, 2), px^-2. A
zero weight removes an observation.

Parameters: ``p_cam -> exp([omega]x) p_cam + delta`` (attitude about the camera centre, camera
displacement; ``R' = exp([omega]x) R``, ``t' = exp([omega]x) t + delta``), which keeps rotation
and position decoupled when the body points are far from the body origin. Analytic Jacobian
``d r / d(omega, delta) = d(uv)/d(p_cam) [-[p_cam]x | I]``, vectorised over points; Marquardt
damping ``(H + lambda diag H) step = -g``; a step that increases the cost or puts a point
behind the camera is rejected and the damping raised.
"""

from __future__ import annotations

import math
from dataclasses import dataclass, field

import numpy as np
from numpy.typing import ArrayLike, NDArray

from horizon_nav.core.camera import CameraModel
from horizon_nav.core.pnp._inputs import (
    as_correspondences,
    information_matrices,
    project_with_jacobian,
)
from horizon_nav.core.pnp.covariance import CovarianceOptions, pose_jacobian
from horizon_nav.core.pnp.pose import Pose
from horizon_nav.core.pnp.result import GateOptions, PnPResult, _evaluate

F64 = NDArray[np.float64]

REFINE_MIN_POINTS = 3


@dataclass(frozen=True)
class RefineOptions:
    """Options of `refine_pose`.

    ``max_iterations`` (default 50): LM iterations (accepted or rejected steps); not converged
    by then is a failed result. ``step_tol_rad`` (default 1e-11 rad) and ``step_tol_m``
    (default 1e-7 m): converged when an accepted step is below both, or below
    ``step_tol_sigma`` (default 1e-4) standard deviations of the solution. ``initial_damping``
    (default 1e-6): Marquardt lambda at the start. ``gates``, ``covariance``: see
    `GateOptions`, `CovarianceOptions`.
    """

    max_iterations: int = 50
    step_tol_rad: float = 1e-11
    step_tol_m: float = 1e-7
    initial_damping: float = 1e-6
    step_tol_sigma: float = 1e-4
    gates: GateOptions = field(default_factory=GateOptions)
    covariance: CovarianceOptions = field(default_factory=CovarianceOptions)

    def __post_init__(self) -> None:
        if self.max_iterations < 1:
            raise ValueError(f"max_iterations must be >= 1, got {self.max_iterations}")
        for name in ("step_tol_rad", "step_tol_m", "initial_damping", "step_tol_sigma"):
            v = getattr(self, name)
            if not (v > 0.0 and math.isfinite(v)):
                raise ValueError(f"{name} must be a positive finite number, got {v}")


def _apply(pose: Pose, step: F64) -> Pose:
    return pose.perturbed(omega_cam_rad=step[:3], dt_m=step[3:])


def refine_pose(
    camera: CameraModel,
    points_body_m: ArrayLike,
    uv_px: ArrayLike,
    initial: Pose,
    *,
    weights: ArrayLike | None = None,
    options: RefineOptions | None = None,
    method: str = "refine",
) -> PnPResult:
    """Weighted LM refinement of a 6-DOF pose on the pixel error (see module docstring).

    ``points_body_m`` (N, 3) m, ``uv_px`` (N, 2) observed pixels, ``initial`` the start pose,
    ``weights`` None (1 px^-2) / (N,) / (N, 2, 2) pixel information (px^-2). Returns a
    `PnPResult` with a 6x6 covariance. ``ValueError`` on bad inputs or fewer than 3 points.
    """
    opts = RefineOptions() if options is None else options
    X, uv = as_correspondences(points_body_m, uv_px, min_points=REFINE_MIN_POINTS, method=method)
    info = information_matrices(weights, X.shape[0])
    return _refine(camera, X, uv, info, initial, opts, method=method)


def _refine(
    camera: CameraModel,
    X: F64,
    uv: F64,
    info: F64,
    initial: Pose,
    opts: RefineOptions,
    *,
    method: str,
) -> PnPResult:
    n = X.shape[0]

    def cost_of(pose: Pose) -> tuple[float, F64, F64, F64]:
        p_cam = pose.to_cam(X)
        if not np.all(p_cam[:, 2] > 0.0):
            return math.inf, p_cam, np.empty(0), np.empty(0)
        uv_pred, J, _ = project_with_jacobian(camera, p_cam)
        r = uv_pred - uv
        c = float(np.einsum("ni,nij,nj->", r, info, r))
        return (c if math.isfinite(c) else math.inf), p_cam, r, J

    pose = initial
    cost, p_cam, r, J = cost_of(pose)
    if not math.isfinite(cost):
        n_behind = int(np.count_nonzero(~(p_cam[:, 2] > 0.0)))
        return PnPResult.failure(
            method=method, n_points=n, candidate_pose=initial,
            reason=f"points behind camera: {n_behind} of {n} in the initial pose",
        )  # fmt: skip
    lam = opts.initial_damping
    converged = False
    iterations = 0
    while iterations < opts.max_iterations:
        iterations += 1
        Jp = pose_jacobian(J, p_cam)
        H = np.einsum("nip,nij,njq->pq", Jp, info, Jp)
        g = np.einsum("nip,nij,nj->p", Jp, info, r)
        d = np.diag(H).copy()
        d = np.where(d > 0.0, d, 1.0)
        try:
            step = np.linalg.solve(H + lam * np.diag(d), -g)
        except np.linalg.LinAlgError:
            lam *= 10.0
            continue
        # Small: below the absolute tolerances, or below step_tol_sigma standard deviations
        # of the solution (sqrt(step^T H step)): on near-degenerate geometry (distant, nearly
        # coplanar points) LM can creep along a flat valley in metre-sized steps that are
        # statistically nothing.
        small = (
            float(np.linalg.norm(step[:3])) <= opts.step_tol_rad
            and float(np.linalg.norm(step[3:])) <= opts.step_tol_m
        ) or math.sqrt(max(float(step @ H @ step), 0.0)) <= opts.step_tol_sigma
        trial = _apply(pose, step) if np.all(np.isfinite(step)) else None
        if trial is None:
            lam *= 10.0
            continue
        c_new, p_new, r_new, J_new = cost_of(trial)
        if c_new <= cost:
            pose, cost, p_cam, r, J = trial, c_new, p_new, r_new, J_new
            lam = max(lam / 10.0, 1e-12)
            if small:
                converged = True
                break
        else:
            if small:  # no further decrease possible at this precision
                converged = True
                break
            lam *= 10.0
            if lam > 1e16:
                break
    if not converged:
        return PnPResult.failure(
            method=method, n_points=n, iterations=iterations, candidate_pose=pose,
            reason=f"not converged in {iterations} LM iterations",
        )  # fmt: skip
    return _evaluate(
        camera, X, uv, info, pose, dof=6, method=method, iterations=iterations,
        gates=opts.gates, covariance=opts.covariance, notes=(),
    )  # fmt: skip
