"""Pinhole camera with Brown–Conrady distortion (OpenCV's 5-term model).

Conventions:

- Camera frame ``cam`` is OpenCV's: x right, y down, z along the boresight.
- Pixel coordinates use OpenCV's pixel-centre convention: the centre of the top-left pixel is
  ``(0, 0)``, so the image spans ``[-0.5, width_px - 0.5] x [-0.5, height_px - 0.5]`` and its
  centre is ``((width_px - 1) / 2, (height_px - 1) / 2)``.
- Intrinsics follow GIANT's naming in the source paper: ``fx_px`` is kx, ``fy_px`` is ky and
  ``skew_px`` is alpha (``K[0, 1]``)::

      K = [[fx_px, skew_px, cx_px],
           [0,     fy_px,   cy_px],
           [0,     0,       1    ]]

- Normalised coordinates are ``(x, y) = (X / Z, Y / Z)``. Distortion acts on them (OpenCV)::

      r2 = x² + y²
      xd = x (1 + k1 r2 + k2 r2² + k3 r2³) + 2 p1 x y + p2 (r2 + 2 x²)
      yd = y (1 + k1 r2 + k2 r2² + k3 r2³) + p1 (r2 + 2 y²) + 2 p2 x y
      u = fx_px xd + skew_px yd + cx_px,   v = fy_px yd + cy_px

Arrays of points have shape ``(..., 2)`` or ``(..., 3)`` (typically ``(N, 2)`` / ``(N, 3)``);
results keep the leading shape. Angles are radians.

Calibration files: a versioned JSON file (``save`` / ``load``), and for reading only, OpenCV
``FileStorage`` files (YAML, XML or JSON) as written by OpenCV's calibration sample.
"""

from __future__ import annotations

import json
import math
from dataclasses import dataclass, field, replace
from pathlib import Path
from typing import Any, Final

import numpy as np
from numpy.typing import ArrayLike, NDArray

F64 = NDArray[np.float64]
BoolArray = NDArray[np.bool_]

CALIBRATION_FORMAT: Final = "horizon-nav-camera"
"""Value of the ``format`` key of a Horizon Nav camera calibration JSON file."""

CALIBRATION_VERSION: Final = 1
"""Current (and only supported) ``version`` of the calibration JSON file."""

UNDISTORT_TOL: Final = 1e-12
"""Default Newton step tolerance of `Distortion.undistort`, normalised units (about 1e-12 rad)."""

UNDISTORT_MAX_ITERATIONS: Final = 50
"""Default iteration cap of `Distortion.undistort`."""

_DISTORTION_KEYS: Final = ("k1", "k2", "p1", "p2", "k3")
_INTRINSIC_KEYS: Final = ("width_px", "height_px", "fx_px", "fy_px", "cx_px", "cy_px")
_OPENCV_SUFFIXES: Final = frozenset({".yml", ".yaml", ".xml", ".gz"})


class CameraModelError(ValueError):
    """A camera model, its inputs or its calibration file are invalid."""


# --------------------------------------------------------------------------------------------
# Helpers


def _finite_float(value: object, name: str) -> float:
    if isinstance(value, bool) or not isinstance(value, (int, float, np.integer, np.floating)):
        raise CameraModelError(
            f"{name} must be a real number, got {value!r} ({type(value).__name__})"
        )
    out = float(value)
    if not math.isfinite(out):
        raise CameraModelError(f"{name} must be finite, got {out!r}; check the calibration values")
    return out


def _positive_int(value: object, name: str) -> int:
    if isinstance(value, bool):
        raise CameraModelError(f"{name} must be a positive integer, got {value!r}")
    if not isinstance(value, (int, np.integer)):
        raise CameraModelError(
            f"{name} must be a positive integer number of pixels, got {value!r} "
            f"({type(value).__name__}); pass the image size in whole pixels"
        )
    out = int(value)
    if out <= 0:
        raise CameraModelError(
            f"{name} must be a positive integer number of pixels, got {out}; "
            "pass the size of the image the calibration refers to"
        )
    return int(out)


def _as_points(points: ArrayLike, dim: int, name: str) -> F64:
    try:
        arr = np.asarray(points, dtype=np.float64)
    except (TypeError, ValueError) as exc:
        raise CameraModelError(
            f"{name} must be a numeric array of shape (N, {dim}): {exc}"
        ) from None
    if arr.ndim == 0 or arr.shape[-1] != dim:
        raise CameraModelError(
            f"{name} must have shape (N, {dim}) (or (..., {dim})), got shape {arr.shape}; "
            f"for a single point pass shape (1, {dim})"
        )
    return arr


def _format_indices(mask: BoolArray, limit: int = 10) -> str:
    idx = np.argwhere(mask)
    items = [str(int(i[0])) if len(i) == 1 else str(tuple(int(j) for j in i)) for i in idx[:limit]]
    more = f" and {len(idx) - limit} more" if len(idx) > limit else ""
    return "[" + ", ".join(items) + "]" + more


# --------------------------------------------------------------------------------------------
# Distortion


@dataclass(frozen=True)
class Distortion:
    """Brown–Conrady lens distortion, OpenCV's 5-term model (k1, k2, p1, p2, k3).

    ``k1, k2, k3`` are radial, ``p1, p2`` tangential (decentring) coefficients; all dimensionless
    and acting on normalised coordinates. The default is no distortion.
    """

    k1: float = 0.0
    k2: float = 0.0
    p1: float = 0.0
    p2: float = 0.0
    k3: float = 0.0

    def __post_init__(self) -> None:
        for key in _DISTORTION_KEYS:
            object.__setattr__(self, key, _finite_float(getattr(self, key), f"Distortion.{key}"))

    @classmethod
    def from_opencv(cls, coeffs: ArrayLike) -> Distortion:
        """From an OpenCV distortion vector (k1, k2, p1, p2[, k3[, k4, ...]]).

        ``coeffs``: 4, 5, 8, 12 or 14 values in any shape. Terms beyond k3 (rational, thin-prism,
        tilt) are not modelled and must be zero.
        """
        arr = np.asarray(coeffs, dtype=np.float64).ravel()
        if arr.size not in (4, 5, 8, 12, 14):
            raise CameraModelError(
                f"OpenCV distortion vector must have 4, 5, 8, 12 or 14 elements, got {arr.size}"
            )
        if arr.size > 5 and np.any(arr[5:] != 0.0):
            raise CameraModelError(
                "distortion terms beyond k3 (rational k4-k6, thin prism s1-s4, tilt) are not "
                f"supported, got {arr[5:].tolist()}; recalibrate with the 5-term model "
                "(no CALIB_RATIONAL_MODEL / THIN_PRISM / TILTED flags)"
            )
        k = np.zeros(5)
        k[: min(arr.size, 5)] = arr[:5]
        return cls(k1=k[0], k2=k[1], p1=k[2], p2=k[3], k3=k[4])

    def as_opencv(self) -> F64:
        """(5,) float64: the coefficients in OpenCV order (k1, k2, p1, p2, k3)."""
        return np.array([self.k1, self.k2, self.p1, self.p2, self.k3], dtype=np.float64)

    @property
    def is_zero(self) -> bool:
        """True when every coefficient is exactly zero (distortion is the identity)."""
        return (
            self.k1 == 0.0
            and self.k2 == 0.0
            and self.p1 == 0.0
            and self.p2 == 0.0
            and (self.k3 == 0.0)
        )

    def _terms(self, x: F64, y: F64) -> tuple[F64, F64, F64, F64, F64]:
        """Distorted coordinates plus radial factor and Jacobian pieces, for ``x, y`` arrays."""
        r2 = x * x + y * y
        radial = 1.0 + r2 * (self.k1 + r2 * (self.k2 + r2 * self.k3))
        # d(radial)/d(r2)
        d_radial = self.k1 + r2 * (2.0 * self.k2 + 3.0 * r2 * self.k3)
        xy = x * y
        xd = x * radial + 2.0 * self.p1 * xy + self.p2 * (r2 + 2.0 * x * x)
        yd = y * radial + self.p1 * (r2 + 2.0 * y * y) + 2.0 * self.p2 * xy
        return xd, yd, r2, radial, d_radial

    def _jacobian_parts(
        self, x: F64, y: F64, radial: F64, d_radial: F64
    ) -> tuple[F64, F64, F64, F64]:
        """Entries (j11, j12, j21, j22) of d(xd, yd)/d(x, y)."""
        j11 = radial + 2.0 * x * x * d_radial + 2.0 * self.p1 * y + 6.0 * self.p2 * x
        j12 = 2.0 * x * y * d_radial + 2.0 * self.p1 * x + 2.0 * self.p2 * y
        j22 = radial + 2.0 * y * y * d_radial + 6.0 * self.p1 * y + 2.0 * self.p2 * x
        return j11, j12, j12, j22

    def distort(self, xy_norm: ArrayLike) -> F64:
        """Apply the distortion to normalised coordinates.

        ``xy_norm``: (N, 2) float64, undistorted normalised coordinates (X/Z, Y/Z).
        Returns (N, 2) float64, distorted normalised coordinates.
        """
        xy = _as_points(xy_norm, 2, "xy_norm")
        if self.is_zero:
            return xy.copy()
        xd, yd, _, _, _ = self._terms(xy[..., 0], xy[..., 1])
        return np.stack((xd, yd), axis=-1)

    def jacobian(self, xy_norm: ArrayLike) -> F64:
        """Jacobian of `distort`: (N, 2) normalised -> (N, 2, 2) ``d(xd, yd) / d(x, y)``."""
        xy = _as_points(xy_norm, 2, "xy_norm")
        x, y = xy[..., 0], xy[..., 1]
        _, _, _, radial, d_radial = self._terms(x, y)
        j11, j12, j21, j22 = self._jacobian_parts(x, y, radial, d_radial)
        return np.stack((np.stack((j11, j12), axis=-1), np.stack((j21, j22), axis=-1)), axis=-2)

    def is_locally_invertible(self, xy_norm: ArrayLike) -> BoolArray:
        """(N,) bool: the model is on its physical branch at these undistorted points.

        True where the radial factor and the Jacobian determinant are positive (as at the
        optical axis); False past the fold where a polynomial model turns back on itself, and
        for non-finite input.
        """
        xy = _as_points(xy_norm, 2, "xy_norm")
        x, y = xy[..., 0], xy[..., 1]
        _, _, _, radial, d_radial = self._terms(x, y)
        j11, j12, j21, j22 = self._jacobian_parts(x, y, radial, d_radial)
        with np.errstate(invalid="ignore"):
            ok: BoolArray = (radial > 0.0) & (j11 * j22 - j12 * j21 > 0.0)
        return ok

    def undistort(
        self,
        xy_dist: ArrayLike,
        *,
        tol: float = UNDISTORT_TOL,
        max_iterations: int = UNDISTORT_MAX_ITERATIONS,
    ) -> F64:
        """Invert the distortion by Newton's method with the analytic 2x2 Jacobian.

        ``xy_dist``: (N, 2) float64, distorted normalised coordinates.
        Returns (N, 2) float64, undistorted normalised coordinates. Rows with non-finite input
        come back as NaN.

        Each point iterates until its Newton step is at most ``tol * (1 + |x|)`` (normalised
        units; quadratic convergence leaves the result near machine precision), then must reproduce
        its input to ``tol * (1 + |xd|)`` on the physical branch of the model (see
        `is_locally_invertible`). Raises `CameraModelError` naming the points that fail.
        """
        target = _as_points(xy_dist, 2, "xy_dist")
        if not (tol > 0.0 and math.isfinite(tol)):
            raise CameraModelError(f"tol must be a positive finite number, got {tol!r}")
        if max_iterations < 1:
            raise CameraModelError(f"max_iterations must be at least 1, got {max_iterations}")
        finite: BoolArray = np.all(np.isfinite(target), axis=-1)
        if self.is_zero:
            return np.where(finite[..., None], target, np.nan)

        lead = target.shape[:-1]
        goal = np.where(finite[..., None], target, 0.0).reshape(-1, 2)
        xy_flat = goal.copy()  # first guess: the distorted point itself
        active = finite.reshape(-1).copy()
        singular_flat = np.zeros_like(active)
        for _ in range(max_iterations):
            idx = np.flatnonzero(active)
            if idx.size == 0:
                break
            x, y = xy_flat[idx, 0], xy_flat[idx, 1]
            xd, yd, _, radial, d_radial = self._terms(x, y)
            j11, j12, j21, j22 = self._jacobian_parts(x, y, radial, d_radial)
            res_x = xd - goal[idx, 0]
            res_y = yd - goal[idx, 1]
            with np.errstate(divide="ignore", invalid="ignore", over="ignore"):
                det = j11 * j22 - j12 * j21
                step_x = (j22 * res_x - j12 * res_y) / det
                step_y = (j11 * res_y - j21 * res_x) / det
                new_x, new_y = x - step_x, y - step_y
                step = np.maximum(np.abs(step_x), np.abs(step_y))
                bad = ~(np.isfinite(step) & np.isfinite(new_x) & np.isfinite(new_y))
                done = step <= tol * (1.0 + np.maximum(np.abs(new_x), np.abs(new_y)))
            ok = idx[~bad]
            xy_flat[ok, 0] = new_x[~bad]
            xy_flat[ok, 1] = new_y[~bad]
            singular_flat[idx[bad]] = True
            active[idx[bad | done]] = False

        with np.errstate(invalid="ignore", over="ignore"):
            residual = np.max(np.abs(self.distort(xy_flat) - goal), axis=-1)
            accurate = residual <= tol * (1.0 + np.max(np.abs(goal), axis=-1))
        branch = self.is_locally_invertible(xy_flat)
        not_converged: BoolArray = active.reshape(lead)
        singular: BoolArray = singular_flat.reshape(lead)
        off_branch = (finite & ~not_converged & ~singular) & ~(accurate & branch).reshape(lead)
        xy: F64 = xy_flat.reshape(target.shape)
        failed = not_converged | singular | off_branch
        if failed.any():
            n_fail = int(failed.sum())
            first_xy = target[tuple(np.argwhere(failed)[0])]
            reasons = []
            if not_converged.any():
                reasons.append(
                    f"{int(not_converged.sum())} not converged in {max_iterations} steps"
                )
            if singular.any():
                reasons.append(f"{int(singular.sum())} hit a singular Jacobian")
            if off_branch.any():
                reasons.append(
                    f"{int(off_branch.sum())} converged past the fold of the model "
                    "(radial factor or Jacobian determinant not positive) or inaccurately"
                )
            raise CameraModelError(
                f"undistortion failed for {n_fail} of {finite.size} points "
                f"({'; '.join(reasons)}); point indices {_format_indices(failed)}, first at "
                f"distorted normalised ({first_xy[0]:.6g}, {first_xy[1]:.6g}). The distortion "
                f"{self} has no physical inverse there: check the calibration "
                "coefficients, or keep points inside the calibrated field of view"
            )
        return np.where(finite[..., None], xy, np.nan)


# --------------------------------------------------------------------------------------------
# Camera model


@dataclass(frozen=True)
class CameraModel:
    """Intrinsics of a pinhole camera with Brown–Conrady distortion.

    ``width_px, height_px``: image size in pixels. ``fx_px, fy_px``: focal lengths in pixels
    (GIANT kx, ky). ``cx_px, cy_px``: principal point, pixel-centre convention. ``skew_px``:
    ``K[0, 1]`` (GIANT alpha). ``distortion``: lens distortion on normalised coordinates.
    """

    width_px: int
    height_px: int
    fx_px: float
    fy_px: float
    cx_px: float
    cy_px: float
    skew_px: float = 0.0
    distortion: Distortion = field(default_factory=Distortion)

    def __post_init__(self) -> None:
        object.__setattr__(self, "width_px", _positive_int(self.width_px, "width_px"))
        object.__setattr__(self, "height_px", _positive_int(self.height_px, "height_px"))
        for key in ("fx_px", "fy_px", "cx_px", "cy_px", "skew_px"):
            object.__setattr__(self, key, _finite_float(getattr(self, key), key))
        for key in ("fx_px", "fy_px"):
            if getattr(self, key) <= 0.0:
                raise CameraModelError(
                    f"{key} must be a positive focal length in pixels, got {getattr(self, key)}; "
                    "a mirrored image axis belongs in the camera rotation, not in K"
                )
        if not isinstance(self.distortion, Distortion):
            raise CameraModelError(
                f"distortion must be a Distortion, got {type(self.distortion).__name__}; "
                "use Distortion.from_opencv(coeffs) for an OpenCV vector"
            )

    # ---- constructors ---------------------------------------------------------------------

    @classmethod
    def from_fov(
        cls,
        *,
        width_px: int,
        height_px: int,
        hfov_rad: float,
        distortion: Distortion | None = None,
    ) -> CameraModel:
        """Square pixels, principal point at the image centre, full horizontal FOV ``hfov_rad``.

        The FOV is measured between the left and right image edges (``width_px`` apart).
        """
        width = _positive_int(width_px, "width_px")
        height = _positive_int(height_px, "height_px")
        hfov = _finite_float(hfov_rad, "hfov_rad")
        if not 0.0 < hfov < math.pi:
            raise CameraModelError(
                f"hfov_rad must be in (0, pi) for a pinhole camera, got {hfov!r} rad "
                f"({math.degrees(hfov):.6g} deg); pass radians, e.g. math.radians(30.0)"
            )
        f_px = 0.5 * width / math.tan(0.5 * hfov)
        return cls(
            width_px=width,
            height_px=height,
            fx_px=f_px,
            fy_px=f_px,
            cx_px=0.5 * (width - 1),
            cy_px=0.5 * (height - 1),
            distortion=Distortion() if distortion is None else distortion,
        )

    @classmethod
    def from_focal_length(
        cls,
        *,
        focal_length_m: float,
        pixel_pitch_m: float,
        width_px: int,
        height_px: int,
        pixel_pitch_y_m: float | None = None,
        cx_px: float | None = None,
        cy_px: float | None = None,
        distortion: Distortion | None = None,
    ) -> CameraModel:
        """From lens focal length and sensor pixel pitch (metres): ``fx_px = f / pitch``.

        ``pixel_pitch_y_m`` defaults to ``pixel_pitch_m`` (square pixels); the principal point
        defaults to the image centre ``((w - 1) / 2, (h - 1) / 2)``.
        """
        f_m = _finite_float(focal_length_m, "focal_length_m")
        pitch_x = _finite_float(pixel_pitch_m, "pixel_pitch_m")
        pitch_y = (
            pitch_x
            if pixel_pitch_y_m is None
            else _finite_float(pixel_pitch_y_m, "pixel_pitch_y_m")
        )
        for name, value in (
            ("focal_length_m", f_m),
            ("pixel_pitch_m", pitch_x),
            ("pixel_pitch_y_m", pitch_y),
        ):
            if value <= 0.0:
                raise CameraModelError(
                    f"{name} must be positive (metres), got {value!r}; e.g. 12.5e-3 and 1.55e-6"
                )
        width = _positive_int(width_px, "width_px")
        height = _positive_int(height_px, "height_px")
        return cls(
            width_px=width,
            height_px=height,
            fx_px=f_m / pitch_x,
            fy_px=f_m / pitch_y,
            cx_px=0.5 * (width - 1) if cx_px is None else cx_px,
            cy_px=0.5 * (height - 1) if cy_px is None else cy_px,
            distortion=Distortion() if distortion is None else distortion,
        )

    # ---- derived quantities ---------------------------------------------------------------

    @property
    def K(self) -> F64:
        """(3, 3) float64 camera matrix in pixels, with skew at ``K[0, 1]``."""
        return np.array(
            [
                [self.fx_px, self.skew_px, self.cx_px],
                [0.0, self.fy_px, self.cy_px],
                [0.0, 0.0, 1.0],
            ],
            dtype=np.float64,
        )

    @property
    def dist_coeffs(self) -> F64:
        """(5,) float64 OpenCV distortion vector (k1, k2, p1, p2, k3)."""
        return self.distortion.as_opencv()

    @property
    def hfov_rad(self) -> float:
        """Full horizontal FOV (rad): angle between the rays to the left and right image edges
        on the principal row, pinhole only (distortion ignored)."""
        return math.atan((self.cx_px + 0.5) / self.fx_px) + math.atan(
            (self.width_px - 0.5 - self.cx_px) / self.fx_px
        )

    @property
    def vfov_rad(self) -> float:
        """Full vertical FOV (rad): angular extent about the camera x axis between the top and
        bottom image edges, pinhole only (distortion ignored)."""
        return math.atan((self.cy_px + 0.5) / self.fy_px) + math.atan(
            (self.height_px - 0.5 - self.cy_px) / self.fy_px
        )

    # ---- variants -------------------------------------------------------------------------

    def with_distortion(self, distortion: Distortion) -> CameraModel:
        """The same intrinsics with another distortion."""
        return replace(self, distortion=distortion)

    def resized(self, *, width_px: int, height_px: int) -> CameraModel:
        """The model of this camera's image resized to ``width_px x height_px``.

        Matches ``cv2.resize``: a pixel coordinate maps as ``u' = (u + 0.5) sx - 0.5`` with
        ``sx = width_px / self.width_px`` (and likewise in y). Distortion is unchanged.
        """
        width = _positive_int(width_px, "width_px")
        height = _positive_int(height_px, "height_px")
        sx = width / self.width_px
        sy = height / self.height_px
        return replace(
            self,
            width_px=width,
            height_px=height,
            fx_px=self.fx_px * sx,
            fy_px=self.fy_px * sy,
            cx_px=(self.cx_px + 0.5) * sx - 0.5,
            cy_px=(self.cy_px + 0.5) * sy - 0.5,
            skew_px=self.skew_px * sx,
        )

    def scaled(self, factor: float) -> CameraModel:
        """The model for the image resized by ``factor`` (0.5 for 2x2 binning).

        Both ``width_px * factor`` and ``height_px * factor`` must be whole numbers; otherwise use
        `resized` with the actual output size.
        """
        s = _finite_float(factor, "factor")
        if s <= 0.0:
            raise CameraModelError(f"scale factor must be positive, got {s!r}")
        w, h = self.width_px * s, self.height_px * s
        if abs(w - round(w)) > 1e-9 * max(1.0, w) or abs(h - round(h)) > 1e-9 * max(1.0, h):
            raise CameraModelError(
                f"scaling {self.width_px}x{self.height_px} px by {s!r} gives a non-integer size "
                f"{w:.6g}x{h:.6g}; use resized(width_px=..., height_px=...) with the real size"
            )
        return self.resized(width_px=round(w), height_px=round(h))

    # ---- normalised <-> pixel -------------------------------------------------------------

    def distort(self, xy_norm: ArrayLike) -> F64:
        """Undistorted -> distorted normalised coordinates, (N, 2) -> (N, 2) float64."""
        return self.distortion.distort(xy_norm)

    def undistort(
        self,
        xy_dist: ArrayLike,
        *,
        tol: float = UNDISTORT_TOL,
        max_iterations: int = UNDISTORT_MAX_ITERATIONS,
    ) -> F64:
        """Distorted -> undistorted normalised coordinates, (N, 2) -> (N, 2) float64.

        Newton iteration; see `Distortion.undistort`. Raises `CameraModelError` on failure.
        """
        return self.distortion.undistort(xy_dist, tol=tol, max_iterations=max_iterations)

    def normalized_to_pixel(self, xy_norm: ArrayLike) -> F64:
        """Undistorted normalised (N, 2) -> pixel (N, 2) float64: distortion, then K."""
        xd = self.distortion.distort(xy_norm)
        u = self.fx_px * xd[..., 0] + self.skew_px * xd[..., 1] + self.cx_px
        v = self.fy_px * xd[..., 1] + self.cy_px
        return np.stack((u, v), axis=-1)

    def pixel_to_normalized(
        self,
        uv_px: ArrayLike,
        *,
        tol: float = UNDISTORT_TOL,
        max_iterations: int = UNDISTORT_MAX_ITERATIONS,
    ) -> F64:
        """Pixel (N, 2) -> undistorted normalised (N, 2) float64: K inverse, then undistortion.

        Non-finite rows give NaN; raises `CameraModelError` if undistortion fails.
        """
        uv = _as_points(uv_px, 2, "uv_px")
        yd = (uv[..., 1] - self.cy_px) / self.fy_px
        xd = (uv[..., 0] - self.cx_px - self.skew_px * yd) / self.fx_px
        return self.distortion.undistort(
            np.stack((xd, yd), axis=-1), tol=tol, max_iterations=max_iterations
        )

    # ---- 3-D <-> pixel --------------------------------------------------------------------

    def project(self, points_cam: ArrayLike) -> F64:
        """Project points in the camera frame to pixels.

        ``points_cam``: (N, 3) float64, any length unit (metres by convention).
        Returns (N, 2) float64 pixels; rows with ``z <= 0`` (or non-finite input) are NaN.
        Points are not clipped to the image: use `in_image` or `project_with_mask`.
        """
        p = _as_points(points_cam, 3, "points_cam")
        z = p[..., 2]
        front = z > 0.0
        z_safe = np.where(front, z, 1.0)
        xy = p[..., :2] / z_safe[..., None]
        xy = np.where(front[..., None], xy, np.nan)
        return self.normalized_to_pixel(xy)

    def project_with_mask(
        self, points_cam: ArrayLike, *, margin_px: float = 0.0
    ) -> tuple[F64, BoolArray]:
        """`project` plus a (N,) bool mask of points that are really seen.

        The mask requires ``z > 0``, the distortion model on its physical branch at the point
        (`Distortion.is_locally_invertible`; a polynomial model can fold points far outside the
        field of view back into the image), and the pixel inside the image (`in_image`).
        """
        p = _as_points(points_cam, 3, "points_cam")
        uv = self.project(p)
        z = p[..., 2]
        with np.errstate(invalid="ignore", divide="ignore"):
            xy = p[..., :2] / np.where(z > 0.0, z, np.nan)[..., None]
        mask = self.distortion.is_locally_invertible(xy) & self.in_image(uv, margin_px=margin_px)
        return uv, mask

    def in_image(self, uv_px: ArrayLike, *, margin_px: float = 0.0) -> BoolArray:
        """(N,) bool: pixel (N, 2) lies inside the image, ``margin_px`` in from the edges.

        The image spans ``[-0.5, width_px - 0.5] x [-0.5, height_px - 0.5]`` (pixel-centre
        convention). NaN rows are outside.
        """
        uv = _as_points(uv_px, 2, "uv_px")
        m = _finite_float(margin_px, "margin_px")
        u, v = uv[..., 0], uv[..., 1]
        lo = -0.5 + m
        with np.errstate(invalid="ignore"):
            inside: BoolArray = (
                (u >= lo)
                & (u <= self.width_px - 0.5 - m)
                & (v >= lo)
                & (v <= self.height_px - 0.5 - m)
            )
        return inside

    def unproject(
        self,
        uv_px: ArrayLike,
        *,
        tol: float = UNDISTORT_TOL,
        max_iterations: int = UNDISTORT_MAX_ITERATIONS,
    ) -> F64:
        """Pixels (N, 2) -> (N, 3) float64 unit rays in the camera frame (z > 0).

        Non-finite rows give NaN; raises `CameraModelError` if undistortion fails.
        """
        xy = self.pixel_to_normalized(uv_px, tol=tol, max_iterations=max_iterations)
        rays = np.concatenate((xy, np.ones_like(xy[..., :1])), axis=-1)
        out: F64 = rays / np.linalg.norm(rays, axis=-1, keepdims=True)
        return out

    # ---- serialisation --------------------------------------------------------------------

    def to_dict(self) -> dict[str, Any]:
        """A JSON-ready dict: ``{"format": "horizon-nav-camera", "version": 1, ...}``."""
        return {
            "format": CALIBRATION_FORMAT,
            "version": CALIBRATION_VERSION,
            "width_px": self.width_px,
            "height_px": self.height_px,
            "fx_px": self.fx_px,
            "fy_px": self.fy_px,
            "cx_px": self.cx_px,
            "cy_px": self.cy_px,
            "skew_px": self.skew_px,
            "distortion": {key: getattr(self.distortion, key) for key in _DISTORTION_KEYS},
        }

    @classmethod
    def from_dict(cls, data: object, *, source: str = "calibration") -> CameraModel:
        """Inverse of `to_dict`. Checks format, version, keys and values.

        ``skew_px`` and ``distortion`` (and each distortion coefficient) are optional and
        default to zero; unknown keys are errors, so a misspelt key is not silently ignored.
        """
        if not isinstance(data, dict):
            raise CameraModelError(f"{source}: expected a JSON object, got {type(data).__name__}")
        fmt = data.get("format")
        if fmt != CALIBRATION_FORMAT:
            raise CameraModelError(
                f"{source}: 'format' is {fmt!r}, expected {CALIBRATION_FORMAT!r}; this is not a "
                "Horizon Nav camera calibration file"
            )
        version = data.get("version")
        if isinstance(version, bool) or version != CALIBRATION_VERSION:
            raise CameraModelError(
                f"{source}: unsupported calibration file version {version!r}; this build reads "
                f"version {CALIBRATION_VERSION}: convert the file or update horizon_nav"
            )
        missing = [key for key in _INTRINSIC_KEYS if key not in data]
        if missing:
            raise CameraModelError(f"{source}: missing required key(s) {missing}")
        allowed = {"format", "version", "skew_px", "distortion", *_INTRINSIC_KEYS}
        unknown = sorted(set(data) - allowed)
        if unknown:
            raise CameraModelError(
                f"{source}: unknown key(s) {unknown}; allowed keys are {sorted(allowed)}"
            )
        dist_data = data.get("distortion", {})
        if not isinstance(dist_data, dict):
            raise CameraModelError(
                f"{source}: 'distortion' must be an object with keys {list(_DISTORTION_KEYS)}"
            )
        unknown_d = sorted(set(dist_data) - set(_DISTORTION_KEYS))
        if unknown_d:
            raise CameraModelError(
                f"{source}: unknown distortion key(s) {unknown_d}; allowed {list(_DISTORTION_KEYS)}"
            )
        try:
            distortion = Distortion(**{key: dist_data.get(key, 0.0) for key in _DISTORTION_KEYS})
            return cls(
                width_px=data["width_px"],
                height_px=data["height_px"],
                fx_px=data["fx_px"],
                fy_px=data["fy_px"],
                cx_px=data["cx_px"],
                cy_px=data["cy_px"],
                skew_px=data.get("skew_px", 0.0),
                distortion=distortion,
            )
        except CameraModelError as exc:
            raise CameraModelError(f"{source}: {exc}") from None

    def save(self, path: str | Path) -> None:
        """Write a version-1 calibration JSON file (see `to_dict`)."""
        Path(path).write_text(json.dumps(self.to_dict(), indent=2) + "\n", encoding="utf-8")

    @classmethod
    def load(cls, path: str | Path) -> CameraModel:
        """Read a calibration file: Horizon Nav JSON, or an OpenCV FileStorage file.

        OpenCV files (``.yml``, ``.yaml``, ``.xml``, or JSON without a ``format`` key) need the
        keys ``camera_matrix``, ``distortion_coefficients``, ``image_width`` and
        ``image_height``, as written by OpenCV's calibration sample.
        """
        p = Path(path)
        if not p.is_file():
            raise CameraModelError(
                f"calibration file {str(p)!r} does not exist or is not a file; check the path"
            )
        if p.suffix.lower() in _OPENCV_SUFFIXES:
            return _load_opencv(p)
        try:
            text = p.read_text(encoding="utf-8")
        except (OSError, UnicodeDecodeError) as exc:
            raise CameraModelError(f"cannot read calibration file {str(p)!r}: {exc}") from None
        stripped = text.lstrip()
        if stripped.startswith(("%YAML", "<?xml")):
            return _load_opencv(p)
        try:
            data = json.loads(text)
        except json.JSONDecodeError as exc:
            raise CameraModelError(
                f"calibration file {str(p)!r} is not valid JSON ({exc}); re-export it with "
                "CameraModel.save or fix the file"
            ) from None
        if isinstance(data, dict) and "format" not in data and "camera_matrix" in data:
            return _load_opencv(p)
        return cls.from_dict(data, source=f"calibration file {str(p)!r}")


def _load_opencv(path: Path) -> CameraModel:
    """Read an OpenCV FileStorage calibration (camera_matrix, distortion_coefficients, size)."""
    import cv2  # local: only file loading needs OpenCV

    src = f"OpenCV calibration file {str(path)!r}"
    try:
        fs = cv2.FileStorage(str(path), cv2.FILE_STORAGE_READ)
    except (cv2.error, SystemError) as exc:  # cv2 5.x raises SystemError on some bad files
        raise CameraModelError(f"{src} could not be parsed: {exc}") from None
    try:
        if not fs.isOpened():
            raise CameraModelError(f"{src} could not be opened as FileStorage (YAML/XML/JSON)")

        def node(key: str) -> Any:
            n = fs.getNode(key)
            if n.empty() or n.isNone():
                raise CameraModelError(
                    f"{src} has no {key!r}; expected camera_matrix, distortion_coefficients, "
                    "image_width and image_height (OpenCV calibration sample output)"
                )
            return n

        def matrix(key: str) -> F64:
            mat = node(key).mat()
            if mat is None:
                raise CameraModelError(f"{src}: {key!r} is not a matrix")
            return np.asarray(mat, dtype=np.float64)

        def size(key: str) -> int:
            value = float(node(key).real())
            if not value.is_integer():
                raise CameraModelError(f"{src}: {key!r} must be an integer, got {value}")
            return int(value)

        K = matrix("camera_matrix")
        dist = matrix("distortion_coefficients")
        width = size("image_width")
        height = size("image_height")
    finally:
        fs.release()

    if K.shape != (3, 3):
        raise CameraModelError(f"{src}: camera_matrix must be 3x3, got shape {K.shape}")
    if (
        not np.all(np.isfinite(K))
        or K[1, 0] != 0.0
        or K[2, 0] != 0.0
        or K[2, 1] != 0.0
        or (K[2, 2] != 1.0)
    ):
        raise CameraModelError(
            f"{src}: camera_matrix must be upper triangular with K[2, 2] = 1, got {K.tolist()}"
        )
    try:
        distortion = Distortion.from_opencv(dist)
        return CameraModel(
            width_px=width,
            height_px=height,
            fx_px=float(K[0, 0]),
            fy_px=float(K[1, 1]),
            cx_px=float(K[0, 2]),
            cy_px=float(K[1, 2]),
            skew_px=float(K[0, 1]),
            distortion=distortion,
        )
    except CameraModelError as exc:
        raise CameraModelError(f"{src}: {exc}") from None


# --------------------------------------------------------------------------------------------
# Presets


def raspberry_pi_hq_12mm5() -> CameraModel:
    """Raspberry Pi HQ camera (Sony IMX477, 4056 x 3040, 1.55 µm pixels) with the Fujinon
    HF12.5HA-1B 12.5 mm lens; nominal, no distortion. ``fx_px = 12.5e-3 / 1.55e-6`` ≈ 8065,
    about 28.2° x 21.4° FOV. Use `CameraModel.scaled` for binned modes (0.5 -> 2028 x 1520)."""
    return CameraModel.from_focal_length(
        focal_length_m=12.5e-3, pixel_pitch_m=1.55e-6, width_px=4056, height_px=3040
    )


def paper_camera() -> CameraModel:
    """The source paper's simulated camera: 1024 x 1024 px, 30° horizontal FOV, no distortion."""
    return CameraModel.from_fov(width_px=1024, height_px=1024, hfov_rad=math.radians(30.0))
