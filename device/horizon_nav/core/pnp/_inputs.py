"""Input validation, weights and the pixel projection with its analytic Jacobian (internal)."""

from __future__ import annotations

import numpy as np
from numpy.typing import ArrayLike, NDArray

from horizon_nav.core.camera import CameraModel

F64 = NDArray[np.float64]


def as_correspondences(
    points_body_m: ArrayLike, uv_px: ArrayLike, *, min_points: int, method: str
) -> tuple[F64, F64]:
    """Validate (N, 3) body points and (N, 2) pixels; ``ValueError`` with what to fix."""
    try:
        X = np.array(points_body_m, dtype=np.float64)
        uv = np.array(uv_px, dtype=np.float64)
    except (TypeError, ValueError) as exc:
        raise ValueError(f"{method}: points must be numeric arrays: {exc}") from None
    if X.ndim != 2 or X.shape[1] != 3:
        raise ValueError(f"{method}: points_body_m must have shape (N, 3), got {X.shape}")
    if uv.ndim != 2 or uv.shape[1] != 2:
        raise ValueError(f"{method}: uv_px must have shape (N, 2), got {uv.shape}")
    if X.shape[0] != uv.shape[0]:
        raise ValueError(
            f"{method}: {X.shape[0]} body points but {uv.shape[0]} pixels; pass one pixel per point"
        )
    if X.shape[0] < min_points:
        raise ValueError(
            f"{method}: too few points: {X.shape[0]} < {min_points} (the minimum for this solver)"
        )
    for arr, name in ((X, "points_body_m"), (uv, "uv_px")):
        bad = ~np.all(np.isfinite(arr), axis=1)
        if bad.any():
            idx = np.flatnonzero(bad)[:10].tolist()
            raise ValueError(
                f"{method}: {name} has {int(bad.sum())} non-finite rows (first indices {idx}); "
                "drop them (and their partners) before solving"
            )
    return X, uv


def information_matrices(weights: ArrayLike | None, n: int) -> F64:
    """(N, 2, 2) pixel information (inverse covariance, px^-2) from None, (N,) or (N, 2, 2).

    None is unit information (1 px standard deviation per axis). Scalars must be >= 0; matrices
    symmetric positive semi-definite. At least one observation must carry weight.
    """
    if weights is None:
        return np.broadcast_to(np.eye(2), (n, 2, 2)).copy()
    w = np.array(weights, dtype=np.float64)
    if not np.all(np.isfinite(w)):
        raise ValueError("weights must be finite")
    if w.shape == (n,):
        if np.any(w < 0.0):
            raise ValueError("scalar weights (pixel information, px^-2) must be >= 0")
        info: F64 = w[:, None, None] * np.eye(2)
    elif w.shape == (n, 2, 2):
        if not np.allclose(w, np.swapaxes(w, 1, 2), rtol=1e-12, atol=0.0):
            raise ValueError("2x2 weight (information) matrices must be symmetric")
        info = 0.5 * (w + np.swapaxes(w, 1, 2))
        eig = np.linalg.eigvalsh(info)
        scale = np.maximum(np.abs(eig).max(axis=1), np.finfo(float).tiny)
        if np.any(eig[:, 0] < -1e-12 * scale):
            raise ValueError("2x2 weight (information) matrices must be positive semi-definite")
    else:
        raise ValueError(
            f"weights must have shape ({n},) (scalar information) or ({n}, 2, 2) (2x2 "
            f"information matrices, px^-2), got {w.shape}"
        )
    if not np.any(np.trace(info, axis1=1, axis2=2) > 0.0):
        raise ValueError("all weights are zero: at least one observation must carry weight")
    return info


def whitening(info: F64) -> F64:
    """(N, 2, 2) ``S`` with ``S^T S = info`` (symmetric square root; zero weight allowed)."""
    eig, vec = np.linalg.eigh(info)
    root = np.sqrt(np.clip(eig, 0.0, None))
    out: F64 = np.einsum("nij,nj,nkj->nik", vec, root, vec)
    return out


def pixel_jacobian_normalized(camera: CameraModel, xy_norm: F64) -> F64:
    """(N, 2, 2) ``d(uv_px) / d(x, y)`` of undistorted normalised coordinates."""
    K2 = np.array([[camera.fx_px, camera.skew_px], [0.0, camera.fy_px]])
    if camera.distortion.is_zero:
        return np.broadcast_to(K2, (xy_norm.shape[0], 2, 2)).copy()
    out: F64 = np.einsum("ij,njk->nik", K2, camera.distortion.jacobian(xy_norm))
    return out


def project_with_jacobian(camera: CameraModel, p_cam_m: F64) -> tuple[F64, F64, F64]:
    """Pixels (N, 2), ``d(uv)/d(p_cam)`` (N, 2, 3) px/m and depths z (N,) m.

    Rows with ``z <= 0`` give NaN pixels and Jacobians.
    """
    z = p_cam_m[:, 2]
    front = z > 0.0
    zs = np.where(front, z, np.nan)
    xy = p_cam_m[:, :2] / zs[:, None]
    uv = camera.normalized_to_pixel(xy)
    D = pixel_jacobian_normalized(camera, np.where(front[:, None], xy, 0.0))
    n = p_cam_m.shape[0]
    dxy = np.zeros((n, 2, 3))
    dxy[:, 0, 0] = 1.0 / zs
    dxy[:, 1, 1] = 1.0 / zs
    dxy[:, 0, 2] = -xy[:, 0] / zs
    dxy[:, 1, 2] = -xy[:, 1] / zs
    J: F64 = np.einsum("nij,njk->nik", D, dxy)
    return uv, J, z
