"""Camera pose ``p_cam = R_cam_from_body @ p_body + t_cam_from_body`` and small rotations.

Frames follow ARCHITECTURE.md: ``body`` is the body-fixed frame (metres), ``cam`` is OpenCV's
(x right, y down, z along the boresight). Rotation perturbations are small-angle vectors in the
camera frame, applied on the left: ``R' = exp([omega]x) @ R``.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np
from numpy.typing import ArrayLike, NDArray

from horizon_nav.core.frames import R_enu_from_body_radial

F64 = NDArray[np.float64]

ORTHONORMAL_TOL = 1e-9
"""Largest accepted ``max|R^T R - I|`` (and ``|det R - 1|``) of a `Pose` rotation."""


def skew(v: ArrayLike) -> F64:
    """(..., 3) -> (..., 3, 3) cross-product matrices: ``skew(a) @ b == cross(a, b)``."""
    a = np.asarray(v, dtype=np.float64)
    z = np.zeros_like(a[..., 0])
    x, y, w = a[..., 0], a[..., 1], a[..., 2]
    return np.stack(
        (
            np.stack((z, -w, y), axis=-1),
            np.stack((w, z, -x), axis=-1),
            np.stack((-y, x, z), axis=-1),
        ),
        axis=-2,
    )


def so3_exp(omega_rad: ArrayLike) -> F64:
    """Rotation matrix (3, 3) of the rotation vector ``omega_rad`` (3,) (Rodrigues)."""
    w = np.asarray(omega_rad, dtype=np.float64).reshape(3)
    theta = float(np.linalg.norm(w))
    W = skew(w)
    if theta < 1e-8:
        # Taylor series, exact to float64 precision below 1e-8 rad
        out: F64 = np.eye(3) + W + 0.5 * (W @ W)
        return out
    a = np.sin(theta) / theta
    b = (1.0 - np.cos(theta)) / (theta * theta)
    out = np.eye(3) + a * W + b * (W @ W)
    return out


def so3_exp_batch(omega_rad: ArrayLike) -> F64:
    """Rotation matrices (N, 3, 3) of the rotation vectors ``omega_rad`` (N, 3) (Rodrigues)."""
    w = np.asarray(omega_rad, dtype=np.float64).reshape(-1, 3)
    theta2 = np.einsum("ij,ij->i", w, w)
    theta = np.sqrt(theta2)
    small = theta < 1e-4
    safe = np.where(small, 1.0, theta)
    # Below 1e-4 rad the series to theta^4 is exact to float64 precision.
    a = np.where(small, 1.0 - theta2 / 6.0 + theta2**2 / 120.0, np.sin(safe) / safe)
    b = np.where(small, 0.5 - theta2 / 24.0 + theta2**2 / 720.0,
                 (1.0 - np.cos(safe)) / (safe * safe))  # fmt: skip
    W = skew(w)
    out: F64 = np.eye(3) + a[:, None, None] * W + b[:, None, None] * (W @ W)
    return out


def ordered_product(R: ArrayLike) -> F64:
    """``R[0] @ R[1] @ ... @ R[N-1]`` of a stack (N, 3, 3), by pairwise products (log2 N
    vectorised rounds instead of N Python-level multiplications)."""
    M = np.asarray(R, dtype=np.float64).reshape(-1, 3, 3)
    if M.shape[0] == 0:
        return np.eye(3)
    while M.shape[0] > 1:
        if M.shape[0] % 2:
            M = np.concatenate((M, np.eye(3)[None]), axis=0)
        M = M[0::2] @ M[1::2]
    out: F64 = M[0]
    return out


def _as_rotation(R: ArrayLike, name: str) -> F64:
    arr = np.array(R, dtype=np.float64)
    if arr.shape != (3, 3):
        raise ValueError(f"{name} must have shape (3, 3), got {arr.shape}")
    if not np.all(np.isfinite(arr)):
        raise ValueError(f"{name} must be finite, got {arr.tolist()}")
    err = float(np.max(np.abs(arr.T @ arr - np.eye(3))))
    det = float(np.linalg.det(arr))
    if err > ORTHONORMAL_TOL or abs(det - 1.0) > ORTHONORMAL_TOL:
        raise ValueError(
            f"{name} is not a rotation (max|R^T R - I| = {err:.3g}, det = {det:.12g}); "
            "orthonormalise it (e.g. via frames.matrix_from_quat) before building a Pose"
        )
    return arr


def _as_vector3(v: ArrayLike, name: str) -> F64:
    arr = np.array(v, dtype=np.float64)
    if arr.shape != (3,):
        raise ValueError(f"{name} must have shape (3,), got {arr.shape}")
    if not np.all(np.isfinite(arr)):
        raise ValueError(f"{name} must be finite, got {arr.tolist()}")
    return arr


@dataclass(frozen=True, eq=False)
class Pose:
    """Rigid transform body -> camera: ``p_cam = R_cam_from_body @ p_body + t_cam_from_body``.

    ``R_cam_from_body``: (3, 3) rotation (validated orthonormal to `ORTHONORMAL_TOL`).
    ``t_cam_from_body``: (3,) metres, the body origin in the camera frame.
    Both are stored as read-only copies. Raises ``ValueError`` on bad shapes or non-finite values.
    """

    R_cam_from_body: F64
    t_cam_from_body: F64

    def __post_init__(self) -> None:
        R = _as_rotation(self.R_cam_from_body, "R_cam_from_body")
        t = _as_vector3(self.t_cam_from_body, "t_cam_from_body")
        R.flags.writeable = False
        t.flags.writeable = False
        object.__setattr__(self, "R_cam_from_body", R)
        object.__setattr__(self, "t_cam_from_body", t)

    # ---- constructors ---------------------------------------------------------------------

    @classmethod
    def from_camera_position(cls, p_cam_body_m: ArrayLike, R_cam_from_body: ArrayLike) -> Pose:
        """From the camera position in the body frame (3,) m and the attitude (3, 3)."""
        R = _as_rotation(R_cam_from_body, "R_cam_from_body")
        p = _as_vector3(p_cam_body_m, "p_cam_body_m")
        return cls(R, -R @ p)

    @classmethod
    def from_enu_attitude(cls, p_cam_body_m: ArrayLike, R_cam_from_enu: ArrayLike) -> Pose:
        """From the camera position (3,) m and the attitude relative to the local radial ENU.

        ``R_cam_from_enu`` (3, 3), e.g. `frames.R_cam_from_enu(azimuth, elevation, roll)`; the
        ENU frame is `frames.R_enu_from_body_radial` at the camera position.
        """
        p = _as_vector3(p_cam_body_m, "p_cam_body_m")
        R_ce = _as_rotation(R_cam_from_enu, "R_cam_from_enu")
        return cls.from_camera_position(p, R_ce @ R_enu_from_body_radial(p))

    # ---- derived --------------------------------------------------------------------------

    @property
    def p_cam_body(self) -> F64:
        """(3,) metres: the camera centre in the body frame, ``-R^T t``."""
        out: F64 = -(self.R_cam_from_body.T @ self.t_cam_from_body)
        return out

    @property
    def R_body_from_cam(self) -> F64:
        """(3, 3) inverse rotation."""
        out: F64 = self.R_cam_from_body.T.copy()
        return out

    def R_enu_from_body(self) -> F64:
        """(3, 3) radial ENU at the camera position (`frames.R_enu_from_body_radial`)."""
        out: F64 = R_enu_from_body_radial(self.p_cam_body)
        return out

    def to_cam(self, p_body_m: ArrayLike) -> F64:
        """Body-frame points (N, 3) m -> camera-frame points (N, 3) m."""
        p = np.asarray(p_body_m, dtype=np.float64)
        out: F64 = p @ self.R_cam_from_body.T + self.t_cam_from_body
        return out

    def perturbed(
        self, *, omega_cam_rad: ArrayLike = (0.0, 0.0, 0.0), dt_m: ArrayLike = (0.0, 0.0, 0.0)
    ) -> Pose:
        """``p_cam -> exp([omega]x) p_cam + dt_m``: attitude turned about the camera centre by
        the camera-frame rotation vector ``omega_cam_rad`` (3,) rad (``R' = exp([omega]x) R``),
        then the camera displaced by ``-dt_m`` (3,) m in camera axes. With ``dt_m = 0`` the
        camera position is unchanged."""
        Rw = so3_exp(omega_cam_rad)
        return Pose(
            Rw @ self.R_cam_from_body,
            Rw @ self.t_cam_from_body + np.asarray(dt_m, dtype=np.float64),
        )

    def moved(self, dp_body_m: ArrayLike) -> Pose:
        """The same attitude with the camera centre moved by ``dp_body_m`` (3,) m."""
        return Pose.from_camera_position(
            self.p_cam_body + np.asarray(dp_body_m, dtype=np.float64), self.R_cam_from_body
        )

    def rotation_error_rad(self, other: Pose) -> float:
        """Angle (rad) of ``R_self @ R_other^T``."""
        dR = self.R_cam_from_body @ other.R_cam_from_body.T
        c = float(np.clip(0.5 * (np.trace(dR) - 1.0), -1.0, 1.0))
        # acos is poorly conditioned near 0: use the skew part there
        s = 0.5 * float(
            np.linalg.norm([dR[2, 1] - dR[1, 2], dR[0, 2] - dR[2, 0], dR[1, 0] - dR[0, 1]])
        )
        return float(np.arctan2(s, c))

    def __repr__(self) -> str:
        p = self.p_cam_body
        return f"Pose(p_cam_body=[{p[0]:.6f}, {p[1]:.6f}, {p[2]:.6f}] m)"
