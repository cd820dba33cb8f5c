"""An IMU calibration measured on the sky, and its use on every press.

The sky calibration (`core.imu.sky_calibration`) compares the gyro's integrated rotations and
the accelerometer's still readings with star-derived attitudes. What it measured is an
`ImuCalibration`, stored beside the device config as JSON (``imu.calibration_file``) and
copied into every bundle's config snapshot (``imu_calibration``), so a bundle is located with
the calibration it was taken under.

The sensor model the calibration inverts (IMU axes; ``w``, ``f`` the true rate and specific
force)::

    gyro  = K w + G f + b_g + noise        (K: scale on the diagonal, cross-axis off it;
                                            G: g-sensitivity; b_g: the turn-on bias)
    accel = A f + b_a + noise              (A: scale and cross-axis; b_a: the bias)

`ImuCalibration.correct` undoes ``A``, ``b_a``, ``K`` and ``G``; the gyro bias changes at every
power-on and is left to the press's still window. The camera is mounted by
``R_imu_from_cam``; its error is a small rotation ``mu`` in camera axes,
``R_true = R_imu_from_cam @ exp([mu]x)``.

``joint_covariance`` (optional, (33, 33)) holds the whole covariance in the order
`JOINT_LABELS`: vec K (9, row-major), the mount (3, camera axes), vec G (9), vec A (9), b_a
(3); its diagonal blocks are the separate covariances, its off-diagonal blocks what they share
(a sky calibration's gyro matrix and mount are correlated).
"""

from __future__ import annotations

import json
import math
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import numpy as np
from numpy.typing import ArrayLike, NDArray

from horizon_nav.core.imu.errors import OPERATING_SPAN_K, AccelErrorFigures
from horizon_nav.core.imu.samples import ImuSamples

F64 = NDArray[np.float64]
ARCSEC = math.pi / (180.0 * 3600.0)
SCHEMA = "horizon-nav imu calibration 1"
JOINT_LABELS: tuple[str, ...] = (
    *(f"K{i}{j}" for i in range(3) for j in range(3)),
    "mount_x", "mount_y", "mount_z",
    *(f"G{i}{j}" for i in range(3) for j in range(3)),
    *(f"A{i}{j}" for i in range(3) for j in range(3)),
    "b_a_x", "b_a_y", "b_a_z",
)  # fmt: skip


class CalibrationError(ValueError):
    """A calibration that cannot be used (the message says what and what to do)."""


def _matrix(value: ArrayLike, shape: tuple[int, ...], name: str) -> F64:
    a = np.asarray(value, dtype=np.float64)
    if a.shape != shape or not np.all(np.isfinite(a)):
        raise CalibrationError(f"{name} must be a finite array of shape {shape}, got {a.shape}")
    return a


@dataclass(frozen=True)
class ImuCalibration:
    """What a sky calibration measured (module docstring for the model).

    ``gyro_matrix`` K (3, 3) with ``gyro_matrix_covariance`` (9, 9) of its entries, row-major;
    ``g_sensitivity`` G (3, 3) rad/s per m/s^2 with its (9, 9) covariance; ``R_imu_from_cam``
    the measured mounting with ``mount_covariance_rad2`` (3, 3, camera axes); ``accel_matrix``
    A (3, 3) and ``accel_bias_m_s2`` b_a (3,) with ``accel_covariance`` (12, 12) of (vec A,
    b_a); ``temperature_c`` the IMU's temperature during the session (None: not recorded);
    ``n_images`` the star images used, ``residual_rms_arcsec`` the fit's rotation residuals;
    ``body`` where it was made; ``imu_sensor`` the part it belongs to; ``created_utc``;
    ``notes`` what the solve said (weakly observed terms, outliers dropped);
    ``joint_covariance`` (33, 33) or None: the full covariance (module docstring).
    """

    gyro_matrix: F64
    gyro_matrix_covariance: F64
    g_sensitivity: F64
    g_sensitivity_covariance: F64
    R_imu_from_cam: F64
    mount_covariance_rad2: F64
    accel_matrix: F64
    accel_bias_m_s2: F64
    accel_covariance: F64
    temperature_c: float | None
    n_images: int
    residual_rms_arcsec: float
    body: str
    imu_sensor: str
    created_utc: str
    notes: tuple[str, ...] = field(default_factory=tuple)
    joint_covariance: F64 | None = None

    def __post_init__(self) -> None:
        for name, shape in (
            ("gyro_matrix", (3, 3)), ("gyro_matrix_covariance", (9, 9)),
            ("g_sensitivity", (3, 3)), ("g_sensitivity_covariance", (9, 9)),
            ("R_imu_from_cam", (3, 3)), ("mount_covariance_rad2", (3, 3)),
            ("accel_matrix", (3, 3)), ("accel_bias_m_s2", (3,)), ("accel_covariance", (12, 12)),
        ):  # fmt: skip
            object.__setattr__(self, name, _matrix(getattr(self, name), shape, name))
        if self.joint_covariance is not None:
            n = len(JOINT_LABELS)
            object.__setattr__(
                self,
                "joint_covariance",
                _matrix(self.joint_covariance, (n, n), "joint_covariance"),
            )
        R = self.R_imu_from_cam
        if np.abs(R @ R.T - np.eye(3)).max() > 1e-6 or np.linalg.det(R) < 0:
            raise CalibrationError("R_imu_from_cam is not a rotation: recalibrate")
        for name in ("gyro_matrix", "accel_matrix"):
            M = getattr(self, name)
            if np.abs(M - np.eye(3)).max() > 0.1:
                raise CalibrationError(
                    f"{name} differs from identity by more than 10 %: not an IMU of this "
                    "kind, or a corrupt file; run `horizon-nav calibrate-imu` again"
                )

    # -- use ---------------------------------------------------------------------------------

    def correct(self, samples: ImuSamples) -> ImuSamples:
        """The samples with the accelerometer's scale, cross-axis and bias and the gyro's scale,
        cross-axis and g-sensitivity removed (the gyro bias is the still window's job)."""
        f = (np.asarray(samples.accel_m_s2) - self.accel_bias_m_s2) @ np.linalg.inv(
            self.accel_matrix
        ).T
        w = (np.asarray(samples.gyro_rad_s) - f @ self.g_sensitivity.T) @ np.linalg.inv(
            self.gyro_matrix
        ).T
        return ImuSamples(samples.t_ns, w, f)

    def full_covariance(self) -> F64:
        """(33, 33) in the order `JOINT_LABELS`: ``joint_covariance``, or the separate
        covariances on the diagonal (no correlations) when it was not stored."""
        if self.joint_covariance is not None:
            return self.joint_covariance.copy()
        out: F64 = np.zeros((len(JOINT_LABELS),) * 2)
        out[:9, :9] = self.gyro_matrix_covariance
        out[9:12, 9:12] = self.mount_covariance_rad2
        out[12:21, 12:21] = self.g_sensitivity_covariance
        out[21:, 21:] = self.accel_covariance
        return out

    @property
    def mount_sigma_arcsec(self) -> F64:
        out: F64 = np.sqrt(np.maximum(np.diag(self.mount_covariance_rad2), 0.0)) / ARCSEC
        return out

    @property
    def accel_bias_sigma_m_s2(self) -> float:
        """The largest 1-sigma of the calibrated accelerometer bias (m/s^2)."""
        return float(np.sqrt(np.max(np.diag(self.accel_covariance)[9:])))

    def summary(self) -> dict[str, Any]:
        """The figures a user checks: ppm, arcseconds, mg."""
        K = self.gyro_matrix
        sk = np.sqrt(np.maximum(np.diag(self.gyro_matrix_covariance), 0.0)).reshape(3, 3)
        return {
            "gyro_scale_ppm": ((np.diag(K) - 1.0) * 1e6).tolist(),
            "gyro_cross_axis_ppm": [(K[i, j] * 1e6) for i in range(3) for j in range(3) if i != j],
            "gyro_matrix_sigma_ppm_max": float(sk.max() * 1e6),
            "mount_sigma_arcsec": self.mount_sigma_arcsec.tolist(),
            "accel_bias_mg": (self.accel_bias_m_s2 / 9.80665 * 1e3).tolist(),
            "accel_bias_sigma_mg": self.accel_bias_sigma_m_s2 / 9.80665 * 1e3,
            "accel_scale_ppm": ((np.diag(self.accel_matrix) - 1.0) * 1e6).tolist(),
            "n_images": self.n_images,
            "residual_rms_arcsec": self.residual_rms_arcsec,
            "temperature_c": self.temperature_c,
        }

    # -- storage -----------------------------------------------------------------------------

    def to_json(self) -> dict[str, Any]:
        return {
            "schema": SCHEMA,
            "gyro_matrix": self.gyro_matrix.tolist(),
            "gyro_matrix_covariance": self.gyro_matrix_covariance.tolist(),
            "g_sensitivity": self.g_sensitivity.tolist(),
            "g_sensitivity_covariance": self.g_sensitivity_covariance.tolist(),
            "R_imu_from_cam": self.R_imu_from_cam.tolist(),
            "mount_covariance_rad2": self.mount_covariance_rad2.tolist(),
            "accel_matrix": self.accel_matrix.tolist(),
            "accel_bias_m_s2": self.accel_bias_m_s2.tolist(),
            "accel_covariance": self.accel_covariance.tolist(),
            "temperature_c": self.temperature_c,
            "n_images": self.n_images,
            "residual_rms_arcsec": self.residual_rms_arcsec,
            "body": self.body,
            "imu_sensor": self.imu_sensor,
            "created_utc": self.created_utc,
            "notes": list(self.notes),
            "joint_covariance": None
            if self.joint_covariance is None
            else self.joint_covariance.tolist(),
            "summary": self.summary(),
        }

    @classmethod
    def from_json(cls, data: Any, where: str = "the calibration") -> ImuCalibration:
        """Read one back; a missing key, a wrong schema or a bad matrix is a
        `CalibrationError` naming ``where``."""
        if not isinstance(data, dict):
            raise CalibrationError(f"{where}: not a JSON object")
        if data.get("schema") != SCHEMA:
            raise CalibrationError(
                f"{where}: schema {data.get('schema')!r}, expected {SCHEMA!r}; run "
                "`horizon-nav calibrate-imu` again"
            )
        try:
            t = data["temperature_c"]
            return cls(
                gyro_matrix=data["gyro_matrix"],
                gyro_matrix_covariance=data["gyro_matrix_covariance"],
                g_sensitivity=data["g_sensitivity"],
                g_sensitivity_covariance=data["g_sensitivity_covariance"],
                R_imu_from_cam=data["R_imu_from_cam"],
                mount_covariance_rad2=data["mount_covariance_rad2"],
                accel_matrix=data["accel_matrix"],
                accel_bias_m_s2=data["accel_bias_m_s2"],
                accel_covariance=data["accel_covariance"],
                temperature_c=None if t is None else float(t),
                n_images=int(data["n_images"]),
                residual_rms_arcsec=float(data["residual_rms_arcsec"]),
                body=str(data["body"]),
                imu_sensor=str(data["imu_sensor"]),
                created_utc=str(data["created_utc"]),
                notes=tuple(str(n) for n in data.get("notes", ())),
                joint_covariance=data.get("joint_covariance"),
            )
        except KeyError as exc:
            raise CalibrationError(f"{where}: missing {exc.args[0]!r}") from None
        except (TypeError, ValueError) as exc:
            raise CalibrationError(f"{where}: {exc}") from None

    def save(self, path: Path) -> None:
        """Write atomically (a temporary file renamed over ``path``)."""
        tmp = path.with_suffix(path.suffix + ".tmp")
        tmp.write_text(json.dumps(self.to_json(), indent=1) + "\n")
        tmp.replace(path)


def load_calibration(path: Path) -> ImuCalibration:
    """Read a calibration file; every failure is a `CalibrationError` saying what to do."""
    try:
        data = json.loads(Path(path).read_text())
    except FileNotFoundError:
        raise CalibrationError(
            f"{path}: no IMU calibration there; run `horizon-nav calibrate-imu` or clear "
            "imu.calibration_file"
        ) from None
    except (OSError, UnicodeDecodeError, json.JSONDecodeError) as exc:
        raise CalibrationError(
            f"{path}: unreadable ({exc}); run `horizon-nav calibrate-imu` again"
        ) from None
    return ImuCalibration.from_json(data, str(path))


def calibration_from_config(config: dict[str, Any] | None) -> ImuCalibration | None:
    """The calibration a bundle's config snapshot carries (``imu_calibration``), or None."""
    data = (config or {}).get("imu_calibration")
    if data is None:
        return None
    return ImuCalibration.from_json(data, "the bundle's imu_calibration")


def residual_accel_bias_m_s2(
    figures: AccelErrorFigures, cal: ImuCalibration | None, temperature_c: float | None
) -> float:
    """The accelerometer bias left after ``cal`` (1 sigma per axis, m/s^2): the calibration's
    with the part's power-on repeatability and its drift with temperature since the session
    (the whole operating span when either temperature is unknown); without a calibration, the
    datasheet's figure."""
    if cal is None:
        return figures.bias_m_s2
    if temperature_c is None or cal.temperature_c is None:
        dT = OPERATING_SPAN_K
    else:
        dT = abs(temperature_c - cal.temperature_c)
    return math.hypot(
        cal.accel_bias_sigma_m_s2, figures.repeatability_m_s2, figures.bias_tc_m_s2_per_k * dT
    )


def accel_matrix_sigma(cal: ImuCalibration | None, figures: AccelErrorFigures) -> float:
    """The accelerometer's scale and cross-axis error left after ``cal`` (the largest 1-sigma
    of its matrix, a fraction of the reading); without one, the datasheet's larger of the
    two (the scale's temperature drift is not in it: over a press it is common to both still
    windows and turns "up" by less than its own size)."""
    if cal is None:
        return max(figures.scale_factor, figures.cross_axis)
    return float(np.sqrt(np.max(np.diag(cal.accel_covariance)[:9])))
