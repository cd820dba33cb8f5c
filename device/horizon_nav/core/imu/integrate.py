"""Attitude through the slew: integrate the gyro from the star image to the horizon image.

Between consecutive samples the rate is taken as the mean of the two (trapezoid) and the
rotation over the interval as the exact exponential of ``rate * dt``; the partial intervals at
both ends use the rate interpolated at the image times. The product, in time order, is
``R_imu0_from_imu1``: it maps a vector in the IMU frame at the horizon image into the IMU frame
at the star image. With the camera mounted by ``R_imu_from_cam``::

    R_cam1_from_body = R_cam_from_imu @ R_imu0_from_imu1.T @ R_imu_from_cam @ R_cam0_from_body

(`propagate_camera_attitude`). A constant gyro bias, when given, is removed first (estimate it
from a still window with `estimate_gyro_bias`). The body frame is treated as inertial over the
slew: the Moon turns 0.00015 deg/s (0.5" per 10 s slew, noted in the result), the Earth 0.004
deg/s (add its rotation on Earth, `body_rate_rad_s`).

Failures (no samples over the interval, a gap longer than ``max_gap_s``, an interval not
covered at one end) are a `SlewFailed` with the reason.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np
from numpy.typing import ArrayLike, NDArray

from horizon_nav.core.imu.samples import ImuSamples, find_gaps
from horizon_nav.core.pnp import ordered_product, so3_exp, so3_exp_batch

F64 = NDArray[np.float64]


@dataclass(frozen=True)
class GyroNoise:
    """Gyro error model for the attitude covariance (per axis, 1 sigma).

    ``angle_random_walk`` rad/sqrt(s) (= rate noise density rad/s/sqrt(Hz));
    ``bias_sigma_rad_s``: uncertainty of the bias left after removal;
    ``rate_random_walk`` rad/s^1.5.
    """

    angle_random_walk: float
    bias_sigma_rad_s: float
    rate_random_walk: float = 0.0

    def angle_variance_rad2(self, duration_s: float) -> float:
        """Attitude error variance per axis after integrating for ``duration_s``."""
        T = max(duration_s, 0.0)
        return (
            self.angle_random_walk**2 * T
            + (self.bias_sigma_rad_s * T) ** 2
            + self.rate_random_walk**2 * T**3 / 3.0
        )


@dataclass(frozen=True)
class SlewOptions:
    """``max_gap_s`` (0.05 s): a longer stretch without samples is a dropout and fails the
    slew; ``bias_rad_s``: gyro bias to remove (3,); ``body_rate_rad_s``: rotation of the body
    frame relative to inertial space, in the IMU frame at the star image (3,; 0 on the Moon's
    scale of a slew); ``noise``: the gyro model for the covariance (None: no covariance)."""

    max_gap_s: float = 0.05
    bias_rad_s: tuple[float, float, float] = (0.0, 0.0, 0.0)
    body_rate_rad_s: tuple[float, float, float] = (0.0, 0.0, 0.0)
    noise: GyroNoise | None = None

    def __post_init__(self) -> None:
        if not self.max_gap_s > 0.0:
            raise ValueError(f"max_gap_s must be > 0, got {self.max_gap_s}")


@dataclass(frozen=True)
class Slew:
    """The attitude change over the slew."""

    R_imu0_from_imu1: F64
    duration_s: float
    samples_used: int
    rotation_deg: float  # total angle turned
    covariance_rad2: F64 | None  # (3, 3) small-angle error of R_imu0_from_imu1, imu0 axes
    notes: tuple[str, ...] = ()
    # How rate errors reach the attitude (first order, imu0 axes): a constant rate error d
    # (rad/s, IMU axes) turns R_imu0_from_imu1 by ``bias_sensitivity @ d`` (= integral of
    # R_imu0_from_imu(t) dt, s); an error matrix D on the measured rate (scale factor on the
    # diagonal, misalignment off it) by ``sum_j rate_sensitivity[j] @ D[:, j]``
    # (rate_sensitivity[j] = integral of R_imu0_from_imu(t) dtheta_j, rad).
    bias_sensitivity: F64 | None = None  # (3, 3)
    rate_sensitivity: F64 | None = None  # (3, 3, 3)

    ok: bool = True
    reason: None = None


@dataclass(frozen=True)
class SlewFailed:
    reason: str
    ok: bool = False


def integrate_gyro(
    samples: ImuSamples, t0_ns: int, t1_ns: int, options: SlewOptions = SlewOptions()
) -> Slew | SlewFailed:
    """``R_imu0_from_imu1`` from ``t0_ns`` (star image) to ``t1_ns`` (horizon image)."""
    if t1_ns < t0_ns:
        return SlewFailed(f"the horizon image ({t1_ns} ns) is older than the star image "
                          f"({t0_ns} ns): check the capture timestamps")  # fmt: skip
    t = samples.t_ns
    if t[0] > t0_ns or t[-1] < t1_ns:
        return SlewFailed(
            f"the IMU samples cover {t[0]}..{t[-1]} ns but the slew runs {t0_ns}..{t1_ns} ns "
            f"(missing {max(0, t[0] - t0_ns) * 1e-9:.3f} s at the start, "
            f"{max(0, t1_ns - t[-1]) * 1e-9:.3f} s at the end): the IMU stopped or started late"
        )
    inside = samples.window(t0_ns, t1_ns)
    bracket = np.flatnonzero((t >= t0_ns) & (t <= t1_ns))
    lo = max(int(bracket[0]) - 1, 0) if bracket.size else int(np.searchsorted(t, t0_ns)) - 1
    hi = min(int(bracket[-1]) + 1, len(t) - 1) if bracket.size else lo + 1
    span = ImuSamples(t[lo : hi + 1], samples.gyro_rad_s[lo : hi + 1],
                      samples.accel_m_s2[lo : hi + 1])  # fmt: skip
    gaps = find_gaps(span, max_gap_s=options.max_gap_s)
    gaps = [g for g in gaps if g.end_ns > t0_ns and g.start_ns < t1_ns]
    if gaps:
        g = gaps[0]
        return SlewFailed(
            f"IMU dropout: no samples for {g.duration_s:.3f} s ({g.start_ns}..{g.end_ns} ns, "
            f"limit {options.max_gap_s:g} s) during the slew; the attitude cannot be carried "
            "across it: repeat the capture (and check the IMU link)"
        )
    bias = np.asarray(options.bias_rad_s, dtype=np.float64)
    body = np.asarray(options.body_rate_rad_s, dtype=np.float64)
    # Nodes: t0, the samples strictly inside, t1; rates interpolated at the ends.
    ts = span.t_ns.astype(np.float64)
    w = span.gyro_rad_s - bias
    t_in = inside.t_ns[(inside.t_ns > t0_ns) & (inside.t_ns < t1_ns)].astype(np.float64)
    nodes = np.concatenate(([float(t0_ns)], t_in, [float(t1_ns)]))
    rates = np.stack([np.interp(nodes, ts, w[:, k]) for k in range(3)], axis=1)
    dt = np.diff(nodes)[:, None] * 1e-9
    steps = 0.5 * (rates[:-1] + rates[1:]) * dt
    E = so3_exp_batch(steps)
    R = ordered_product(E)
    bias_sens, rate_sens = _sensitivities(E, steps, dt[:, 0])
    turned = float(np.linalg.norm(steps, axis=1).sum())
    duration = (t1_ns - t0_ns) * 1e-9
    if np.any(body != 0.0):
        # The body frame turned by body_rate * T: measured rates include it; remove it.
        R = so3_exp(-body * duration) @ R
    cov = None
    if options.noise is not None:
        cov = np.eye(3) * options.noise.angle_variance_rad2(duration)
    notes: tuple[str, ...] = ()
    if abs(duration) > 0 and np.all(body == 0.0):
        notes = (f"body rotation neglected over {duration:.1f} s (Moon: "
                 f"{math.degrees(2.6617e-6 * duration) * 3600:.2f} arcsec)",)  # fmt: skip
    return Slew(
        R_imu0_from_imu1=R,
        duration_s=duration,
        samples_used=int(nodes.size),
        rotation_deg=math.degrees(turned),
        covariance_rad2=cov,
        notes=notes,
        bias_sensitivity=bias_sens,
        rate_sensitivity=rate_sens,
    )


def _sensitivities(E: F64, steps: F64, dt_s: F64) -> tuple[F64, F64]:
    """(Slew.bias_sensitivity, Slew.rate_sensitivity) from the per-interval rotations ``E``
    (K, 3, 3), their rotation vectors ``steps`` (K, 3) and durations ``dt_s`` (K,): the
    orientation over each interval taken as the mean of those at its ends (trapezoid)."""
    k = E.shape[0]
    C = np.empty((k + 1, 3, 3))
    C[0] = np.eye(3)
    for i in range(k):
        C[i + 1] = C[i] @ E[i]
    mid = 0.5 * (C[:-1] + C[1:])
    bias: F64 = np.einsum("kab,k->ab", mid, dt_s)
    rate: F64 = np.einsum("kab,kj->jab", mid, steps)
    return bias, rate


def propagate_camera_attitude(
    R_cam0_from_body: ArrayLike, slew: Slew, R_imu_from_cam: ArrayLike
) -> F64:
    """The camera attitude at the horizon image from the one at the star image."""
    R_ic = np.asarray(R_imu_from_cam, dtype=np.float64)
    out: F64 = R_ic.T @ slew.R_imu0_from_imu1.T @ R_ic @ np.asarray(R_cam0_from_body)
    return out


@dataclass(frozen=True)
class BiasEstimate:
    bias_rad_s: F64  # (3,)
    sigma_rad_s: F64  # (3,) standard error of the mean
    still: bool  # the window looked static (rates and specific force steady)
    reason: str | None


def estimate_gyro_bias(
    samples: ImuSamples, t0_ns: int, t1_ns: int, *, max_rate_std_rad_s: float = 0.01
) -> BiasEstimate:
    """Mean gyro over a window where the device is held still (before the slew).

    ``still`` is False, with a reason, when the rates vary more than ``max_rate_std_rad_s``
    (about 0.6 deg/s) or the window holds fewer than 10 samples: the mean is then not a bias.
    """
    win = samples.window(t0_ns, t1_ns)
    n = len(win)
    if n < 10:
        return BiasEstimate(np.zeros(3), np.full(3, np.inf), False,
                            f"only {n} samples in the still window")  # fmt: skip
    g = win.gyro_rad_s
    std = g.std(axis=0, ddof=1)
    still = bool(np.all(std <= max_rate_std_rad_s))
    reason = (
        None
        if still
        else (
            f"the device moved during the still window (rate std {np.degrees(std.max()):.2f} deg/s)"
        )
    )
    return BiasEstimate(g.mean(axis=0), std / math.sqrt(n), still, reason)
