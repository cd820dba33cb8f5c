"""`PnPResult`, the acceptance gates every solver applies, and `evaluate_pose`.

Every solver ends in `evaluate_pose`: the candidate pose is checked (finite, cheirality,
reprojection RMS, observability) and its covariance computed; a candidate that fails a gate
comes back as ``ok=False`` with ``pose=None``, the ``reason`` and the rejected
``candidate_pose`` (for diagnostics only).
"""

from __future__ import annotations

import math
from dataclasses import dataclass, field

import numpy as np
from numpy.typing import ArrayLike, NDArray

from horizon_nav.core.camera import CameraModel
from horizon_nav.core.pnp import covariance as cov
from horizon_nav.core.pnp._inputs import (
    as_correspondences,
    information_matrices,
    project_with_jacobian,
)
from horizon_nav.core.pnp.pose import Pose

F64 = NDArray[np.float64]


@dataclass(frozen=True)
class GateOptions:
    """Acceptance gates of a PnP solution.

    ``max_rms_px`` (default 2.0 px): largest accepted RMS reprojection error (root mean square
    over the points in front of the camera of the 2-D pixel error length, unweighted).
    ``min_in_front_fraction`` (default 1.0): smallest accepted fraction of points with camera
    depth ``z > min_depth_m``. ``min_depth_m`` (default 0.0 m).
    """

    max_rms_px: float = 2.0
    min_in_front_fraction: float = 1.0
    min_depth_m: float = 0.0

    def __post_init__(self) -> None:
        if not self.max_rms_px > 0.0:
            raise ValueError(f"max_rms_px must be > 0 (inf disables), got {self.max_rms_px}")
        if not 0.0 <= self.min_in_front_fraction <= 1.0:
            raise ValueError(
                f"min_in_front_fraction must be in [0, 1], got {self.min_in_front_fraction}"
            )
        if not math.isfinite(self.min_depth_m) or self.min_depth_m < 0.0:
            raise ValueError(f"min_depth_m must be finite and >= 0, got {self.min_depth_m}")


@dataclass(frozen=True, eq=False)
class PnPResult:
    """Outcome of a PnP solver.

    ``ok``: the pose passed every gate; then ``pose`` is set and ``reason`` is None. Otherwise
    ``pose`` is None and ``reason`` says why (e.g. ``"reprojection rms 3.2 px > gate 2 px"``,
    ``"5 of 40 points behind the camera"``, ``"non-finite pose"``, ``"cv2 error: ..."``).
    ``candidate_pose``: what the solver produced, also when a gate rejected it (None when it
    produced nothing). ``method``: ``"tdlt-lstsq"``, ``"tdlt-svd"``, ``"epnp"``, ``"sqpnp"``,
    ``"epnp+refine"``, ``"refine"``, ``"evaluate"``. ``iterations``: solver iterations (TDLT
    reweightings incl. the first solve, LM iterations; 0 for a closed form).
    ``residuals_px``: (N, 2) predicted minus observed pixels of the candidate (NaN for points
    behind the camera, all NaN without a candidate). ``rms_px``: see `GateOptions.max_rms_px`.
    ``in_front_fraction``: fraction of points in front of the camera.
    ``covariance_cam``: (3, 3) translation (TDLT) or (6, 6) ``[omega, t]`` (6-DOF), see
    `horizon_nav.core.pnp.covariance`; ``covariance_position_body`` / ``_enu``: (3, 3) m^2 of
    the camera position. ``residual_variance``: ``chi2 / (2N - dof)`` (about 1 when the weights
    are the true pixel information), NaN when undefined. ``notes``: non-fatal remarks.
    """

    ok: bool
    reason: str | None
    method: str
    pose: Pose | None
    candidate_pose: Pose | None
    iterations: int
    residuals_px: F64
    rms_px: float
    in_front_fraction: float
    covariance_cam: F64 | None = None
    covariance_position_body: F64 | None = None
    covariance_position_enu: F64 | None = None
    residual_variance: float = float("nan")
    notes: tuple[str, ...] = field(default=())

    @classmethod
    def failure(
        cls,
        *,
        method: str,
        reason: str,
        n_points: int,
        iterations: int = 0,
        candidate_pose: Pose | None = None,
        notes: tuple[str, ...] = (),
    ) -> PnPResult:
        """A failed result with no evaluated candidate."""
        return cls(
            ok=False,
            reason=reason,
            method=method,
            pose=None,
            candidate_pose=candidate_pose,
            iterations=iterations,
            residuals_px=np.full((n_points, 2), np.nan),
            rms_px=float("nan"),
            in_front_fraction=float("nan"),
            notes=notes,
        )


def evaluate_pose(
    camera: CameraModel,
    points_body_m: ArrayLike,
    uv_px: ArrayLike,
    pose: Pose,
    *,
    weights: ArrayLike | None = None,
    dof: int = 6,
    method: str = "evaluate",
    iterations: int = 0,
    gates: GateOptions | None = None,
    covariance: cov.CovarianceOptions | None = None,
    notes: tuple[str, ...] = (),
) -> PnPResult:
    """Gate a pose against correspondences and compute its covariance.

    ``points_body_m`` (N, 3) m, ``uv_px`` (N, 2) observed pixels, ``weights`` None / (N,) /
    (N, 2, 2) pixel information (px^-2). ``dof``: 3 (translation only, rotation known) or 6.
    Returns a `PnPResult` (failed with a reason when a gate rejects the pose).
    """
    if dof not in (3, 6):
        raise ValueError(f"dof must be 3 (translation only) or 6, got {dof}")
    gates = GateOptions() if gates is None else gates
    covariance = cov.CovarianceOptions() if covariance is None else covariance
    X, uv = as_correspondences(points_body_m, uv_px, min_points=1, method=method)
    info = information_matrices(weights, X.shape[0])
    return _evaluate(
        camera, X, uv, info, pose, dof=dof, method=method, iterations=iterations, gates=gates,
        covariance=covariance, notes=notes,
    )  # fmt: skip


def _evaluate(
    camera: CameraModel,
    X: F64,
    uv: F64,
    info: F64,
    pose: Pose,
    *,
    dof: int,
    method: str,
    iterations: int,
    gates: GateOptions,
    covariance: cov.CovarianceOptions,
    notes: tuple[str, ...],
) -> PnPResult:
    n = X.shape[0]
    p_cam = pose.to_cam(X)
    if not np.all(np.isfinite(p_cam)):
        return PnPResult.failure(
            method=method, reason="non-finite", n_points=n, iterations=iterations,
            candidate_pose=pose, notes=notes,
        )  # fmt: skip
    front = p_cam[:, 2] > gates.min_depth_m
    frac = float(front.mean())
    uv_pred, J, _ = project_with_jacobian(camera, np.where(front[:, None], p_cam, np.nan))
    res = uv_pred - uv
    rms = float(np.sqrt(np.mean(np.sum(res[front] ** 2, axis=1)))) if front.any() else math.nan

    def reject(reason: str) -> PnPResult:
        return PnPResult(
            ok=False, reason=reason, method=method, pose=None, candidate_pose=pose,
            iterations=iterations, residuals_px=res, rms_px=rms, in_front_fraction=frac,
            notes=notes,
        )  # fmt: skip

    if frac < gates.min_in_front_fraction or not front.any():
        n_behind = int((~front).sum())
        return reject(
            f"points behind camera: {n_behind} of {n} not in front (z <= "
            f"{gates.min_depth_m:g} m); in-front fraction {frac:.3g} < gate "
            f"{gates.min_in_front_fraction:g}"
        )
    if not math.isfinite(rms) or not np.all(np.isfinite(res[front])):
        return reject("non-finite reprojection")
    if rms > gates.max_rms_px:
        return reject(f"reprojection rms {rms:.3g} px > gate {gates.max_rms_px:g} px")
    Jf, infof, resf = J[front], info[front], res[front]
    chi2 = float(np.einsum("ni,nij,nj->", resf, infof, resf))
    n_obs = 2 * int(np.count_nonzero(np.trace(infof, axis1=1, axis2=2) > 0.0))
    resvar = chi2 / (n_obs - dof) if n_obs > dof else math.nan
    Jp = Jf if dof == 3 else cov.pose_jacobian(Jf, p_cam[front])
    est = cov.estimate(
        pose, cov.information(Jp, infof), dof=dof, chi2=chi2, n_obs=n_obs, options=covariance
    )
    if isinstance(est, str):
        return reject(est)
    return PnPResult(
        ok=True,
        reason=None,
        method=method,
        pose=pose,
        candidate_pose=pose,
        iterations=iterations,
        residuals_px=res,
        rms_px=rms,
        in_front_fraction=frac,
        covariance_cam=est.covariance_cam,
        covariance_position_body=est.covariance_position_body,
        covariance_position_enu=est.covariance_position_enu,
        residual_variance=resvar,
        notes=notes,
    )
