"""Shared pieces of the association loops (internal): inputs, projection, weighted solve,
pose steps and the weighted projective distance."""

from __future__ import annotations

import math

import numpy as np
from numpy.typing import ArrayLike, NDArray

from horizon_nav.core.associate.options import SolverName, SolverOptions
from horizon_nav.core.camera import CameraModel
from horizon_nav.core.pnp import (
    PnPResult,
    Pose,
    refine_pose,
    solve_pnp_opencv,
    solve_tdlt,
)

F64 = NDArray[np.float64]
I64 = NDArray[np.int64]
BoolArray = NDArray[np.bool_]

MIN_POINTS: dict[str, int] = {"tdlt": 2, "epnp": 4, "sqpnp": 3}
"""Fewest correspondences each solver accepts (6-DOF refinement needs 3)."""


def check_solver(solver: str) -> SolverName:
    if solver not in MIN_POINTS:
        raise ValueError(f"solver must be 'tdlt', 'epnp' or 'sqpnp', got {solver!r}")
    return solver  # type: ignore[return-value]


def as_arrays(uv_px: ArrayLike, model_points_body_m: ArrayLike) -> tuple[F64, F64]:
    """(N, 2) observed pixels and (M, 3) body points; ``ValueError`` on wrong shapes."""
    uv = np.array(uv_px, dtype=np.float64)
    X = np.array(model_points_body_m, dtype=np.float64)
    if uv.ndim != 2 or uv.shape[1] != 2:
        raise ValueError(f"uv_px must have shape (N, 2), got {uv.shape}")
    if X.ndim != 2 or X.shape[1] != 3:
        raise ValueError(f"model_points_body_m must have shape (M, 3), got {X.shape}")
    return uv, X


def input_problem(uv: F64, X: F64, solver: SolverName) -> str | None:
    """Why these inputs cannot be associated (None when they can)."""
    need = MIN_POINTS[solver]
    for arr, name in ((uv, "uv_px"), (X, "model_points_body_m")):
        bad = ~np.all(np.isfinite(arr), axis=1)
        if bad.any():
            idx = np.flatnonzero(bad)[:10].tolist()
            return (
                f"{name} has {int(bad.sum())} non-finite rows (first indices {idx}); drop them "
                "before associating"
            )
    if uv.shape[0] < need:
        return f"too few observed points: {uv.shape[0]} < {need} (the minimum for {solver})"
    if X.shape[0] < need:
        return f"too few model points: {X.shape[0]} < {need} (the minimum for {solver})"
    return None


def start_pose(prior: Pose, R_cam_from_body: ArrayLike | None) -> Pose:
    """The prior, with its attitude replaced by ``R_cam_from_body`` when given."""
    if R_cam_from_body is None:
        return prior
    return Pose.from_camera_position(prior.p_cam_body, np.asarray(R_cam_from_body))


def project_model(camera: CameraModel, pose: Pose, X: F64) -> tuple[F64, BoolArray]:
    """Projected model points (M, 2) px and (M,) mask of those that project: in front of the
    camera, finite and on the distortion model's physical branch."""
    p = pose.to_cam(X)
    z = p[:, 2]
    front = np.isfinite(z) & (z > 0.0)
    with np.errstate(invalid="ignore", divide="ignore"):
        xy = p[:, :2] / np.where(front, z, np.nan)[:, None]
    uv = camera.normalized_to_pixel(np.where(front[:, None], xy, 0.0))
    valid = front & camera.distortion.is_locally_invertible(np.where(front[:, None], xy, 0.0))
    valid &= np.all(np.isfinite(uv), axis=1)
    uv = np.where(valid[:, None], uv, np.nan)
    return uv, valid


def weighted_distance_px2(
    camera: CameraModel,
    pose: Pose,
    X: F64,
    uv: F64,
    rows: I64,
    cols: I64,
    a: F64,
    normals: F64 | None = None,
) -> float:
    """``sum a_k d_k^2 / sum a_k`` (px^2) over pairs (observed ``rows``, model ``cols``) at
    ``pose``; inf when a paired model point is behind the camera. With ``normals`` (N, 2) of
    the observed curve, ``d_k`` is the distance across the curve only."""
    total = float(np.sum(a))
    if not total > 0.0:
        return math.nan
    p = pose.to_cam(X[cols])
    if not np.all(p[:, 2] > 0.0):
        return math.inf
    d = camera.project(p) - uv[rows]
    if normals is not None:
        dn = np.einsum("ki,ki->k", d, normals[rows])
        val = float(np.sum(a * dn * dn)) / total
    else:
        val = float(np.sum(a * np.einsum("ki,ki->k", d, d))) / total
    return val if math.isfinite(val) else math.inf


def so3_log(R: F64) -> F64:
    """Rotation vector (3,) rad of a rotation matrix (3, 3)."""
    from scipy.spatial.transform import Rotation

    out: F64 = np.asarray(Rotation.from_matrix(R).as_rotvec(), dtype=np.float64)
    return out


def pose_step(reference: Pose, new: Pose) -> F64:
    """``[omega, dp]`` (6,): ``omega`` (rad) the rotation ``R_new R_ref^T`` in camera axes,
    ``dp`` (m) the camera-centre displacement in the reference camera's axes."""
    omega = so3_log(new.R_cam_from_body @ reference.R_cam_from_body.T)
    dp = reference.R_cam_from_body @ (new.p_cam_body - reference.p_cam_body)
    return np.concatenate((omega, dp))


def weighted_solve(
    camera: CameraModel,
    X: F64,
    uv: F64,
    rows: I64,
    cols: I64,
    assoc: F64,
    *,
    info_scale_px2: float,
    current: Pose,
    solver: SolverName,
    options: SolverOptions,
    normals: F64 | None = None,
    tangent_weight: float = 1e-4,
) -> PnPResult:
    """Pose from weighted pairs: pair k is model point ``cols[k]`` observed at ``uv[rows[k]]``
    with pixel information ``assoc[k] * info_scale_px2`` (px^-2).

    ``normals`` (N, 2) of the observed horizon curve: the information becomes
    ``a (n n^T + tangent_weight t t^T)`` with ``n`` the pairs' weighted mean normal, so a model
    point may slide along the observed curve at almost no cost (the samplings of observed and
    predicted horizons never correspond point for point).

    The pairs of each model point j are first merged into one correspondence: ``m_j`` observed
    at the ``assoc``-weighted mean pixel of its pairs, with information ``sum_k assoc[k] *
    info_scale_px2``; the weighted squared pixel error differs from the pairwise sum by a
    constant, so the minimiser and its information matrix are the same, at M instead of K
    correspondences.

    TDLT: `solve_tdlt` with the attitude of ``current``. EPnP / SQPnP: OpenCV on the strongest
    pair of each observed point (weight >= ``options.init_min_weight``), then weighted
    `refine_pose` on all pairs from the better (lower weighted distance) of the OpenCV pose and
    ``current``. Solver errors on degenerate input come back as a failed `PnPResult`.
    """
    # Aggregation: with A fixed, sum_i A_ij |proj(m_j) - p_i|^2 = a_j |proj(m_j) - pbar_j|^2 +
    # const (a_j = sum_i A_ij, pbar_j the A-weighted mean of its observed points), so the
    # solve on one correspondence per model point has the same minimiser and information.
    m = X.shape[0]
    a_j = np.bincount(cols, weights=assoc, minlength=m)
    js = np.flatnonzero(a_j > 0.0)
    pbar = (
        np.stack(
            [np.bincount(cols, weights=assoc * uv[rows, k], minlength=m)[js] for k in (0, 1)],
            axis=1,
        )
        / a_j[js, None]
    )
    Xp, uvp = X[js], pbar
    w: F64 = np.asarray(a_j[js] * info_scale_px2, dtype=np.float64)
    if normals is not None:
        nbar = np.stack(
            [np.bincount(cols, weights=assoc * normals[rows, k], minlength=m)[js] for k in (0, 1)],
            axis=1,
        )
        nbar = np.asarray(nbar, dtype=np.float64)
        nbar = nbar / np.maximum(np.linalg.norm(nbar, axis=1), 1e-300)[:, None]
        tbar = np.stack((-nbar[:, 1], nbar[:, 0]), axis=1)
        nn = np.einsum("ki,kj->kij", nbar, nbar)
        tt = np.einsum("ki,kj->kij", tbar, tbar)
        w = w[:, None, None] * (nn + tangent_weight * tt)
    n = int(js.size)
    try:
        if solver == "tdlt":
            return solve_tdlt(
                camera, Xp, uvp, current.R_cam_from_body, weights=w, options=options.tdlt
            )
        starts = [current]
        best_k = _strongest_pairs(rows, assoc, options.init_min_weight)
        if best_k.size >= MIN_POINTS[solver]:
            init = solve_pnp_opencv(
                camera, Xp[best_k], uvp[best_k], algorithm=solver, options=options.opencv
            )
            cand = init.pose if init.ok else init.candidate_pose
            if cand is not None:
                starts.append(cand)
        costs = [
            weighted_distance_px2(camera, s, X, uv, rows, cols, assoc, normals) for s in starts
        ]
        start = starts[int(np.argmin(np.where(np.isnan(costs), np.inf, costs)))]
        return refine_pose(
            camera, Xp, uvp, start, weights=w, options=options.refine, method=f"{solver}+refine"
        )
    except ValueError as exc:
        return PnPResult.failure(method=solver, reason=f"solver input: {exc}", n_points=n)


def _strongest_pairs(rows: I64, assoc: F64, min_weight: float) -> I64:
    """Index of the largest-weight pair of each row, if that weight is >= ``min_weight``."""
    if rows.size == 0:
        return np.empty(0, dtype=np.int64)
    order = np.lexsort((assoc, rows))
    last = np.r_[rows[order][1:] != rows[order][:-1], True]
    best = order[last]
    out: I64 = best[assoc[best] >= min_weight].astype(np.int64)
    return out
