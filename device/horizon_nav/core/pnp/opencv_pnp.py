"""EPnP and SQPnP through OpenCV (``cv2.solvePnP``), gated, optionally refined with weights.

OpenCV is called on undistorted normalised coordinates (``CameraModel.pixel_to_normalized``)
with ``K = I`` and no distortion, and on body points centred on their centroid (lunar
body-frame coordinates are ~1.7e6 m: centring keeps OpenCV's float arithmetic well
conditioned); the translation is moved back afterwards. The flags are ``cv2.SOLVEPNP_EPNP``
and ``cv2.SOLVEPNP_SQPNP`` (same names in OpenCV 4.x and 5.1).

OpenCV takes no observation weights: with ``OpenCvPnPOptions.refine`` (default True) its
solution starts the weighted Levenberg–Marquardt refinement of `refine_pose`, and the gates
and covariance apply to the refined pose. Without refinement the OpenCV pose is gated as is.
OpenCV errors become a failed result with reason ``"cv2 error: ..."``.

Minimum points: EPnP 4, SQPnP 3.
"""

from __future__ import annotations

from dataclasses import dataclass, field
from typing import Literal

import numpy as np
from numpy.typing import ArrayLike, NDArray

from horizon_nav.core.camera import CameraModel, CameraModelError
from horizon_nav.core.pnp._inputs import as_correspondences, information_matrices
from horizon_nav.core.pnp.covariance import CovarianceOptions
from horizon_nav.core.pnp.pose import Pose, so3_exp
from horizon_nav.core.pnp.refine import RefineOptions, _refine
from horizon_nav.core.pnp.result import GateOptions, PnPResult, _evaluate

F64 = NDArray[np.float64]

MIN_POINTS = {"epnp": 4, "sqpnp": 3}


@dataclass(frozen=True)
class OpenCvPnPOptions:
    """Options of `solve_pnp_opencv`.

    ``refine`` (default True): refine OpenCV's pose by weighted LM (`refine_pose`) before
    gating. ``refine_options``: its `RefineOptions` (its gates and covariance are not used:
    ``gates`` and ``covariance`` here apply). ``gates``, ``covariance``: see `GateOptions`,
    `CovarianceOptions`.
    """

    refine: bool = True
    refine_options: RefineOptions = field(default_factory=RefineOptions)
    gates: GateOptions = field(default_factory=GateOptions)
    covariance: CovarianceOptions = field(default_factory=CovarianceOptions)


def solve_pnp_opencv(
    camera: CameraModel,
    points_body_m: ArrayLike,
    uv_px: ArrayLike,
    *,
    algorithm: Literal["epnp", "sqpnp"],
    weights: ArrayLike | None = None,
    options: OpenCvPnPOptions | None = None,
) -> PnPResult:
    """6-DOF pose by OpenCV EPnP or SQPnP (see module docstring).

    ``points_body_m`` (N, 3) m, ``uv_px`` (N, 2) observed pixels, ``weights`` None / (N,) /
    (N, 2, 2) pixel information (px^-2; used by the refinement and the covariance).
    ``method`` of the result: ``"epnp"`` / ``"sqpnp"``, with ``"+refine"`` when refined.
    Raises ``ValueError`` on bad inputs or too few points (EPnP 4, SQPnP 3).
    """
    import cv2  # local: only these solvers need OpenCV

    if algorithm not in MIN_POINTS:
        raise ValueError(f"algorithm must be 'epnp' or 'sqpnp', got {algorithm!r}")
    opts = OpenCvPnPOptions() if options is None else options
    method = algorithm + ("+refine" if opts.refine else "")
    X, uv = as_correspondences(points_body_m, uv_px, min_points=MIN_POINTS[algorithm],
                               method=algorithm)  # fmt: skip
    info = information_matrices(weights, X.shape[0])
    n = X.shape[0]
    try:
        xy = camera.pixel_to_normalized(uv)
    except CameraModelError as exc:
        raise ValueError(f"{algorithm}: cannot undistort the observed pixels: {exc}") from None
    centre = X.mean(axis=0)
    flag = cv2.SOLVEPNP_EPNP if algorithm == "epnp" else cv2.SOLVEPNP_SQPNP
    try:
        out = cv2.solvePnP(
            np.ascontiguousarray(X - centre),
            np.ascontiguousarray(xy),
            np.eye(3),
            None,
            flags=flag,
        )
        ok_cv = bool(out[0])
        rvec = np.asarray(out[1], dtype=np.float64).reshape(-1)
        tvec = np.asarray(out[2], dtype=np.float64).reshape(-1)
    except cv2.error as exc:
        msg = str(exc).strip().splitlines()[-1] if str(exc).strip() else type(exc).__name__
        return PnPResult.failure(method=method, n_points=n, reason=f"cv2 error: {msg}")
    if not ok_cv:
        return PnPResult.failure(method=method, n_points=n, reason="cv2.solvePnP found no pose")
    if (
        rvec.shape != (3,)
        or tvec.shape != (3,)
        or not (np.all(np.isfinite(rvec)) and np.all(np.isfinite(tvec)))
    ):
        return PnPResult.failure(method=method, n_points=n, reason="non-finite")
    R = so3_exp(rvec)  # cv2.Rodrigues convention: rotation vector, angle = norm
    try:
        pose = Pose(R, tvec - R @ centre)
    except ValueError as exc:
        return PnPResult.failure(method=method, n_points=n, reason=f"invalid pose: {exc}")
    if opts.refine:
        ropts = RefineOptions(
            max_iterations=opts.refine_options.max_iterations,
            step_tol_rad=opts.refine_options.step_tol_rad,
            step_tol_m=opts.refine_options.step_tol_m,
            initial_damping=opts.refine_options.initial_damping,
            gates=opts.gates,
            covariance=opts.covariance,
        )
        return _refine(camera, X, uv, info, pose, ropts, method=method)
    return _evaluate(
        camera, X, uv, info, pose, dof=6, method=method, iterations=0, gates=opts.gates,
        covariance=opts.covariance, notes=(),
    )  # fmt: skip


def solve_epnp(
    camera: CameraModel,
    points_body_m: ArrayLike,
    uv_px: ArrayLike,
    *,
    weights: ArrayLike | None = None,
    options: OpenCvPnPOptions | None = None,
) -> PnPResult:
    """`solve_pnp_opencv` with ``algorithm="epnp"``."""
    return solve_pnp_opencv(
        camera, points_body_m, uv_px, algorithm="epnp", weights=weights, options=options
    )


def solve_sqpnp(
    camera: CameraModel,
    points_body_m: ArrayLike,
    uv_px: ArrayLike,
    *,
    weights: ArrayLike | None = None,
    options: OpenCvPnPOptions | None = None,
) -> PnPResult:
    """`solve_pnp_opencv` with ``algorithm="sqpnp"``."""
    return solve_pnp_opencv(
        camera, points_body_m, uv_px, algorithm="sqpnp", weights=weights, options=options
    )
