"""Iterative closest point (ICP) data association: the paper's baseline.

Each round projects the model points with the current pose, matches every observed point to
its nearest projected model point (``scipy.spatial.cKDTree``; several observed points may share
one model point), drops matches beyond `IcpOptions.max_distance_px`, and re-solves the pose
from the matches with pixel information ``1 / sigma_px^2``. It stops when the association
repeats or a round moves the pose by less than the step tolerances. No acceptance checks: ICP
takes every solve (that is what makes it sensitive to the initial pose).
"""

from __future__ import annotations

import math

import numpy as np
from numpy.typing import ArrayLike

from horizon_nav.core.associate import _common
from horizon_nav.core.associate.options import IcpOptions, SolverName
from horizon_nav.core.associate.result import (
    AssociationIteration,
    AssociationResult,
    AssociationWeights,
)
from horizon_nav.core.camera import CameraModel
from horizon_nav.core.pnp import PnPResult, Pose


def associate_icp(
    camera: CameraModel,
    uv_px: ArrayLike,
    model_points_body_m: ArrayLike,
    *,
    prior: Pose,
    R_cam_from_body: ArrayLike | None = None,
    solver: SolverName = "tdlt",
    options: IcpOptions | None = None,
) -> AssociationResult:
    """ICP association and pose (see module docstring).

    ``uv_px`` (N, 2) observed pixels, ``model_points_body_m`` (M, 3) body-frame model points,
    ``prior`` the starting pose (``R_cam_from_body`` (3, 3), when given, replaces its
    attitude), ``solver`` ``"tdlt"`` / ``"epnp"`` / ``"sqpnp"``, ``options`` `IcpOptions`.
    Returns an `AssociationResult` (method ``"icp-<solver>"``; ``converged`` when a stopping
    test was met within ``max_iterations``). Bad point inputs and solver failures are failed
    results with a reason; malformed arguments raise ``ValueError``.
    """
    from scipy.spatial import cKDTree

    opts = IcpOptions() if options is None else options
    solver = _common.check_solver(solver)
    method = f"icp-{solver}"
    uv, X = _common.as_arrays(uv_px, model_points_body_m)
    problem = _common.input_problem(uv, X, solver)
    if problem is not None:
        return AssociationResult.failure(method=method, reason=problem)
    pose = _common.start_pose(prior, R_cam_from_body)
    n, m = uv.shape[0], X.shape[0]
    need = _common.MIN_POINTS[solver]
    info_scale = 1.0 / opts.pixel_sigma_px**2
    history: list[AssociationIteration] = []
    last: PnPResult | None = None
    weights: AssociationWeights | None = None
    prev_match: tuple[bytes, bytes] | None = None
    converged = False
    for k in range(opts.max_iterations):
        uv_m, valid = _common.project_model(camera, pose, X)
        idx = np.flatnonzero(valid)
        if idx.size == 0:
            where = "the prior pose" if k == 0 else f"round {k}"
            return AssociationResult.failure(
                method=method,
                iterations=tuple(history),
                solve=last,
                weights=weights,
                reason=f"all {m} model points behind the camera at {where}",
            )
        dist, j = cKDTree(uv_m[idx]).query(uv)
        keep = np.asarray(dist, dtype=np.float64) <= opts.max_distance_px
        rows = np.flatnonzero(keep).astype(np.int64)
        cols = idx[np.asarray(j)[keep]].astype(np.int64)
        ones = np.ones(rows.size)
        slack_r = np.where(keep, 0.0, 1.0)
        slack_c = np.ones(m)
        slack_c[cols] = 0.0
        weights = AssociationWeights((n, m), rows, cols, ones, slack_r, slack_c)
        if rows.size < need:
            return AssociationResult.failure(
                method=method,
                iterations=tuple(history),
                solve=last,
                weights=weights,
                reason=f"round {k}: {rows.size} matches within {opts.max_distance_px:g} px "
                f"< {need} (the minimum for {solver})",
            )
        match = (rows.tobytes(), cols.tobytes())
        if match == prev_match:
            converged = True
            break
        prev_match = match
        d_before = _common.weighted_distance_px2(camera, pose, X, uv, rows, cols, ones)
        res = _common.weighted_solve(
            camera,
            X,
            uv,
            rows,
            cols,
            ones,
            info_scale_px2=info_scale,
            current=pose,
            solver=solver,
            options=opts.solver,
        )
        if not res.ok or res.pose is None:
            return AssociationResult.failure(
                method=method,
                iterations=tuple(history),
                solve=res,
                weights=weights,
                reason=f"solver failed at round {k}: {res.reason}",
            )
        step = _common.pose_step(pose, res.pose)
        step_rot = float(np.linalg.norm(step[:3]))
        step_m = float(np.linalg.norm(step[3:]))
        pose = res.pose
        last = res
        d_after = _common.weighted_distance_px2(camera, pose, X, uv, rows, cols, ones)
        history.append(
            AssociationIteration(
                index=k,
                mu=math.nan,
                kernel_radius_px=math.inf,
                n_pairs=int(rows.size),
                n_effective=float(rows.size),
                sinkhorn_iterations=0,
                sinkhorn_change=math.nan,
                sinkhorn_converged=False,
                accepted=True,
                rejected_by=None,
                rejection=None,
                mahalanobis_sq=math.nan,
                chi2_threshold=math.nan,
                weighted_distance_before_px2=d_before,
                weighted_distance_after_px2=d_after,
                step_rotation_rad=step_rot,
                step_translation_m=step_m,
                solver_method=res.method,
                pose=pose,
            )
        )
        if step_m <= opts.step_tol_m and step_rot <= opts.step_tol_rad:
            converged = True
            break
    if last is None or last.pose is None:  # pragma: no cover - max_iterations >= 1
        return AssociationResult.failure(method=method, reason="no round ran")
    return AssociationResult(
        ok=True,
        reason=None,
        method=method,
        pose=last.pose,
        solve=last,
        iterations=tuple(history),
        weights=weights,
        converged=converged,
    )
