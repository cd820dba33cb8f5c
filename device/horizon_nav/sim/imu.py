"""A simulated IMU and a slew trajectory with an analytic angular rate.

`ImuErrorModel` carries the part's error terms as its datasheet describes them (one table with
the fix's attitude prior: `core.imu.errors`). Per power-on: white rate noise (angle random
walk), a turn-on bias plus a first-order Gauss–Markov bias (bias instability), rate random walk,
the accelerometer's bias repeatability and noise, quantisation. Per unit (`ImuUnitErrors`, drawn
once for a device and kept: what a calibration can measure): the gyro's scale factor and
cross-axis couplings, scale non-linearity, g-sensitivity and temperature coefficients; the
accelerometer's bias, scale, cross-axis, non-linearity and temperature coefficients; the
camera-to-IMU mounting error. Two profiles:

* `MEMS_ICM42688`: the BOM's TDK ICM-42688-P.
* `TACTICAL_LN200`: Northrop LN-200S class (a named option; not in the BOM).

`SlewTrajectory` turns the device from the star pointing to the horizon by two smooth
rotations about different axes (so the rate axis moves: the integrator's coning error shows);
its rate is analytic, so the integrator is tested against exact truth.

`simulate_imu` draws a whole precomputed trajectory at once; `ImuErrorProcess` applies the same
error terms to samples produced chunk by chunk (an IMU read as a clock advances, the appliance's
``imu_sim`` backend), its state (biases, Gauss–Markov and random-walk parts) carried from one
chunk to the next. Either takes a fixed ``unit`` (a device's own errors) or draws one.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np
from numpy.typing import ArrayLike, NDArray

from horizon_nav.core.imu import ImuSamples
from horizon_nav.core.imu.errors import (
    MEMS_ICM42688_ACCEL,
    MEMS_ICM42688_GYRO,
    TACTICAL_LN200_ACCEL,
    TACTICAL_LN200_GYRO,
    AccelErrorFigures,
    GyroErrorFigures,
)
from horizon_nav.core.pnp import so3_exp

F64 = NDArray[np.float64]
DEG = math.pi / 180.0
G0 = 9.80665


@dataclass(frozen=True)
class ImuErrorModel:
    name: str
    gyro_noise_density: float  # rad/s/sqrt(Hz) (= angle random walk, rad/sqrt(s))
    gyro_turn_on_bias: float  # rad/s, 1 sigma per axis, constant over a capture
    gyro_bias_instability: float  # rad/s, 1 sigma of the Gauss-Markov part
    gyro_bias_tau_s: float  # its correlation time
    gyro_rate_random_walk: float  # rad/s/sqrt(s)
    gyro_scale_factor: float  # 1 sigma, fraction
    gyro_lsb: float  # rad/s per count (0: no quantisation)
    accel_noise_density: float  # m/s^2/sqrt(Hz)
    accel_bias: float  # m/s^2, 1 sigma (the unit's)
    accel_lsb: float  # m/s^2 per count
    # The datasheet's further terms (1 sigma; core.imu.errors). 0: left out.
    gyro_cross_axis: float = 0.0  # each of six couplings
    gyro_nonlinearity: float = 0.0  # scale change at gyro_full_scale
    gyro_full_scale: float = 250.0 * DEG  # rad/s
    gyro_g_sensitivity: float = 0.0  # rad/s per m/s^2, each of nine terms
    gyro_scale_tc: float = 0.0  # per K
    gyro_bias_tc: float = 0.0  # rad/s per K
    accel_repeatability: float = 0.0  # m/s^2, power-on to power-on
    accel_scale_factor: float = 0.0
    accel_cross_axis: float = 0.0
    accel_nonlinearity: float = 0.0  # scale change at accel_full_scale
    accel_full_scale: float = 2.0 * G0  # m/s^2
    accel_bias_tc: float = 0.0  # m/s^2 per K
    accel_scale_tc: float = 0.0  # per K
    mount_sigma: float = 0.0  # rad per axis: camera-to-IMU mounting error

    def without_unit_errors(self) -> ImuErrorModel:
        """This model with every per-unit term (scale, cross-axis, non-linearity,
        g-sensitivity, temperature, accelerometer bias, mount) at zero: noise and biases only."""
        from dataclasses import replace

        return replace(
            self, gyro_scale_factor=0.0, gyro_cross_axis=0.0, gyro_nonlinearity=0.0,
            gyro_g_sensitivity=0.0, gyro_scale_tc=0.0, gyro_bias_tc=0.0, accel_bias=0.0,
            accel_scale_factor=0.0, accel_cross_axis=0.0, accel_nonlinearity=0.0,
            accel_bias_tc=0.0, accel_scale_tc=0.0, mount_sigma=0.0,
        )  # fmt: skip


def model_from_figures(
    g: GyroErrorFigures, a: AccelErrorFigures, *, gyro_lsb: float, accel_lsb: float
) -> ImuErrorModel:
    """An `ImuErrorModel` from core's figures (one table for the sim and the prior)."""
    return ImuErrorModel(
        name=g.name,
        gyro_noise_density=g.angle_random_walk,
        gyro_turn_on_bias=g.turn_on_bias_rad_s,
        gyro_bias_instability=g.bias_instability_rad_s,
        gyro_bias_tau_s=g.bias_tau_s,
        gyro_rate_random_walk=g.rate_random_walk,
        gyro_scale_factor=g.scale_factor,
        gyro_lsb=gyro_lsb,
        accel_noise_density=a.noise_density,
        accel_bias=a.bias_m_s2,
        accel_lsb=accel_lsb,
        gyro_cross_axis=g.misalignment_rad,
        gyro_nonlinearity=g.nonlinearity,
        gyro_full_scale=g.full_scale_rad_s,
        gyro_g_sensitivity=g.g_sensitivity,
        gyro_scale_tc=g.scale_tc_per_k,
        gyro_bias_tc=g.bias_tc_rad_s_per_k,
        accel_repeatability=a.repeatability_m_s2,
        accel_scale_factor=a.scale_factor,
        accel_cross_axis=a.cross_axis,
        accel_nonlinearity=a.nonlinearity,
        accel_full_scale=a.full_scale_m_s2,
        accel_bias_tc=a.bias_tc_m_s2_per_k,
        accel_scale_tc=a.scale_tc_per_k,
        mount_sigma=g.mount_sigma_rad,
    )


MEMS_ICM42688 = model_from_figures(
    MEMS_ICM42688_GYRO, MEMS_ICM42688_ACCEL, gyro_lsb=DEG / 131.0, accel_lsb=G0 / 16384.0
)
TACTICAL_LN200 = model_from_figures(
    TACTICAL_LN200_GYRO, TACTICAL_LN200_ACCEL, gyro_lsb=0.0, accel_lsb=0.0
)
PROFILES = {"mems": MEMS_ICM42688, "tactical": TACTICAL_LN200}
REFERENCE_TEMPERATURE_C = 20.0  # where the temperature coefficients are zero
# The nominal mounting (the drawing's): IMU x along the boresight, y left, z up in the image.
R_IMU_FROM_CAM_NOMINAL: F64 = np.array([[0.0, 0.0, 1.0], [-1.0, 0.0, 0.0], [0.0, -1.0, 0.0]])


def _coupling(rng: np.random.Generator, scale: float, cross: float) -> F64:
    """I + per-axis scale errors on the diagonal + cross-axis couplings off it."""
    out: F64 = np.eye(3) + np.diag(rng.normal(0.0, scale, 3))
    off = ~np.eye(3, dtype=bool)
    out[off] += rng.normal(0.0, cross, 6)
    return out


@dataclass(frozen=True)
class ImuUnitErrors:
    """One unit's own errors, fixed for its life (what a calibration measures; module text).

    ``gyro_matrix`` K (measured = K true, before the bias), ``gyro_nonlinearity`` (3,) the scale
    change at ``gyro_full_scale`` (rad/s), ``g_sensitivity`` (3, 3) rad/s per m/s^2,
    ``gyro_scale_tc`` (3,) per K and ``gyro_bias_tc`` (3,) rad/s per K; ``accel_matrix`` A,
    ``accel_bias`` (3,) m/s^2, ``accel_nonlinearity`` (3,), ``accel_full_scale``,
    ``accel_bias_tc`` (3,) m/s^2 per K, ``accel_scale_tc`` (3,) per K; ``mount_error_rad`` (3,):
    the true mounting is ``R_imu_from_cam_nominal @ exp([mount_error]x)`` (camera axes).
    Temperatures are counted from `REFERENCE_TEMPERATURE_C`.
    """

    gyro_matrix: F64
    gyro_nonlinearity: F64
    gyro_full_scale: float
    g_sensitivity: F64
    gyro_scale_tc: F64
    gyro_bias_tc: F64
    accel_matrix: F64
    accel_bias: F64
    accel_nonlinearity: F64
    accel_full_scale: float
    accel_bias_tc: F64
    accel_scale_tc: F64
    mount_error_rad: F64

    @classmethod
    def draw(cls, model: ImuErrorModel, rng: np.random.Generator) -> ImuUnitErrors:
        """A unit of ``model``'s kind, its errors drawn from the 1-sigma figures."""
        m = model
        return cls(
            gyro_matrix=_coupling(rng, m.gyro_scale_factor, m.gyro_cross_axis),
            gyro_nonlinearity=rng.normal(0.0, m.gyro_nonlinearity, 3),
            gyro_full_scale=m.gyro_full_scale,
            g_sensitivity=rng.normal(0.0, m.gyro_g_sensitivity, (3, 3)),
            gyro_scale_tc=rng.normal(0.0, m.gyro_scale_tc, 3),
            gyro_bias_tc=rng.normal(0.0, m.gyro_bias_tc, 3),
            accel_matrix=_coupling(rng, m.accel_scale_factor, m.accel_cross_axis),
            accel_bias=rng.normal(0.0, m.accel_bias, 3),
            accel_nonlinearity=rng.normal(0.0, m.accel_nonlinearity, 3),
            accel_full_scale=m.accel_full_scale,
            accel_bias_tc=rng.normal(0.0, m.accel_bias_tc, 3),
            accel_scale_tc=rng.normal(0.0, m.accel_scale_tc, 3),
            mount_error_rad=rng.normal(0.0, m.mount_sigma, 3),
        )

    @classmethod
    def for_device(cls, model: ImuErrorModel, seed: int) -> ImuUnitErrors:
        """The unit in the simulated device ``seed`` (the same part in every bundle, session
        and press made with that seed)."""
        return cls.draw(model, np.random.default_rng([int(seed), 1]))

    @classmethod
    def perfect(cls) -> ImuUnitErrors:
        """A unit without any of these errors."""
        z = np.zeros(3)
        return cls(np.eye(3), z, 1.0, np.zeros((3, 3)), z, z, np.eye(3), z, z, 1.0, z, z, z)

    def R_imu_from_cam(self, nominal: ArrayLike) -> F64:
        """The true mounting for the ``nominal`` one."""
        out: F64 = np.asarray(nominal, dtype=np.float64) @ so3_exp(self.mount_error_rad)
        return out

    def measure(
        self, gyro_true: F64, accel_true: F64, temperature_c: float = REFERENCE_TEMPERATURE_C
    ) -> tuple[F64, F64]:
        """(gyro, accel) (N, 3) as this unit reads the true (N, 3) rates and specific forces at
        ``temperature_c``, before the per-power-on terms (gyro bias, noise, quantisation)."""
        dT = float(temperature_c) - REFERENCE_TEMPERATURE_C
        K = self.gyro_matrix + np.diag(self.gyro_scale_tc * dT)
        w = gyro_true @ K.T
        w = w * (1.0 + self.gyro_nonlinearity * np.abs(w) / self.gyro_full_scale)
        w = w + accel_true @ self.g_sensitivity.T + self.gyro_bias_tc * dT
        A = self.accel_matrix + np.diag(self.accel_scale_tc * dT)
        f = accel_true @ A.T
        f = f * (1.0 + self.accel_nonlinearity * np.abs(f) / self.accel_full_scale)
        f = f + self.accel_bias + self.accel_bias_tc * dT
        return w, f


def _smooth(t: F64, T: float) -> tuple[F64, F64]:
    """s(t) from 0 to 1 over [0, T] with zero rate at both ends, and ds/dt."""
    x = np.clip(t / T, 0.0, 1.0)
    s = 0.5 - 0.5 * np.cos(math.pi * x)
    ds = np.where((t >= 0) & (t <= T), 0.5 * math.pi / T * np.sin(math.pi * x), 0.0)
    return s, ds


@dataclass(frozen=True)
class SlewTrajectory:
    """``R_imu0_from_imu(t) = exp(a1 theta1 s(t-t_start)) exp(a2 theta2 s(t-t_start))``.

    ``axis1``/``angle1_rad`` (for example the pitch down from the stars to the horizon) and
    ``axis2``/``angle2_rad`` (a turn in azimuth), unit axes in the IMU frame at the start; both
    over ``duration_s`` starting ``start_s`` after the star image.
    """

    axis1: tuple[float, float, float]
    angle1_rad: float
    axis2: tuple[float, float, float]
    angle2_rad: float
    duration_s: float
    start_s: float = 1.0

    def _parts(self, t_s: F64) -> tuple[F64, F64, F64, F64]:
        a1 = np.asarray(self.axis1, dtype=np.float64)
        a2 = np.asarray(self.axis2, dtype=np.float64)
        s, ds = _smooth(np.asarray(t_s, dtype=np.float64) - self.start_s, self.duration_s)
        return a1 / np.linalg.norm(a1), a2 / np.linalg.norm(a2), s, ds

    def R_imu0_from_imu(self, t_s: float) -> F64:
        a1, a2, s, _ds = self._parts(np.array([t_s]))
        out: F64 = so3_exp(a1 * self.angle1_rad * s[0]) @ so3_exp(a2 * self.angle2_rad * s[0])
        return out

    def R_imu0_from_imu_many(self, t_s: F64) -> F64:
        """(N, 3, 3) at the times ``t_s`` (N,)."""
        a1, a2, s, _ds = self._parts(t_s)
        out: F64 = _exp_many(np.outer(s * self.angle1_rad, a1)) @ _exp_many(
            np.outer(s * self.angle2_rad, a2)
        )
        return out

    def omega_imu(self, t_s: F64) -> F64:
        """(N, 3) rad/s: angular rate of the IMU frame, in the IMU frame (what a gyro reads)."""
        a1, a2, s, ds = self._parts(t_s)
        # R = E1 E2 -> omega_body = E2^T (theta1' a1) + theta2' a2
        E2 = _exp_many(np.outer(s * self.angle2_rad, a2))
        w1 = np.outer(ds * self.angle1_rad, a1)
        out: F64 = np.einsum("nji,nj->ni", E2, w1) + np.outer(ds * self.angle2_rad, a2)
        return out


def _exp_many(w: F64) -> F64:
    """Rodrigues for (N, 3) rotation vectors -> (N, 3, 3)."""
    from horizon_nav.core.pnp import skew

    th = np.linalg.norm(w, axis=1)
    small = th < 1e-8
    ths = np.where(small, 1.0, th)
    a = np.where(small, 1.0, np.sin(ths) / ths)
    b = np.where(small, 0.5, (1.0 - np.cos(ths)) / (ths * ths))
    W = skew(w)
    out: F64 = np.eye(3) + a[:, None, None] * W + b[:, None, None] * (W @ W)
    return out


def simulate_imu(
    trajectory: SlewTrajectory,
    *,
    t0_ns: int,
    duration_s: float,
    rate_hz: float,
    model: ImuErrorModel,
    up_imu0: F64,
    gravity_m_s2: float,
    rng: np.random.Generator,
    ideal: bool = False,
    body_rate_imu0_rad_s: F64 | None = None,
    unit: ImuUnitErrors | None = None,
    temperature_c: float = REFERENCE_TEMPERATURE_C,
) -> ImuSamples:
    """Gyro and accelerometer samples from ``t0_ns`` for ``duration_s`` at ``rate_hz``.

    ``up_imu0`` (3,): the local vertical in the IMU frame at the start (the accelerometer reads
    ``+g up`` at rest: hand accelerations are neglected). ``ideal`` leaves out every error.
    ``body_rate_imu0_rad_s``: the body's own rotation relative to inertial space, IMU axes at
    the start (the Earth's 15 deg/h, which a gyro senses on top of the slew); None: none.
    ``unit``: the device's own errors (None: a unit drawn from ``rng``), read at
    ``temperature_c``. The trajectory is the IMU's: mount errors are the caller's (see
    `ImuUnitErrors.R_imu_from_cam`).
    """
    n = math.floor(duration_s * rate_hz) + 1
    t_s = np.arange(n) / rate_hz
    w = trajectory.omega_imu(t_s)
    up = np.asarray(up_imu0, dtype=np.float64)
    up = up / np.linalg.norm(up)
    R_many = trajectory.R_imu0_from_imu_many(t_s)
    f = np.einsum("nji,j->ni", R_many, up) * gravity_m_s2
    if body_rate_imu0_rad_s is not None:
        w = w + np.einsum("nji,j->ni", R_many, np.asarray(body_rate_imu0_rad_s, np.float64))
    if not ideal:
        dt = 1.0 / rate_hz
        if unit is None:
            unit = ImuUnitErrors.draw(model, rng)
        w, f = unit.measure(w, f, temperature_c)
        bias = rng.normal(0.0, model.gyro_turn_on_bias, 3)
        phi = math.exp(-dt / model.gyro_bias_tau_s)
        from scipy.signal import lfilter

        q = _gauss_markov_drive_sigma(model, phi)
        drive = rng.normal(0.0, q, (n, 3))
        drive[0] = rng.normal(0.0, model.gyro_bias_instability, 3)  # stationary start
        gm = lfilter([1.0], [1.0, -phi], drive, axis=0)  # first-order Gauss-Markov
        rrw = np.cumsum(rng.normal(0.0, model.gyro_rate_random_walk * math.sqrt(dt), (n, 3)), 0)
        white = rng.normal(0.0, model.gyro_noise_density * math.sqrt(rate_hz), (n, 3))
        w = w + bias + gm + rrw + white
        f = f + rng.normal(0.0, model.accel_repeatability, 3)
        f = f + rng.normal(0.0, model.accel_noise_density * math.sqrt(rate_hz), (n, 3))
        w = _quantise(w, model.gyro_lsb)
        f = _quantise(f, model.accel_lsb)
    t_ns = t0_ns + np.round(t_s * 1e9).astype(np.int64)
    return ImuSamples.from_arrays(t_ns, w, f)


def _gauss_markov_drive_sigma(model: ImuErrorModel, phi: float) -> float:
    """Per-step drive sigma (rad/s) of the first-order Gauss–Markov bias with step factor
    ``phi = exp(-dt / tau)``, so that its stationary sigma is ``gyro_bias_instability``."""
    return model.gyro_bias_instability * math.sqrt(1.0 - phi * phi)


def _quantise(x: F64, lsb: float) -> F64:
    """Round to whole counts of ``lsb`` (0: unchanged)."""
    if lsb > 0:
        out: F64 = np.round(x / lsb) * lsb
        return out
    return x


class ImuErrorProcess:
    """`ImuErrorModel` errors applied to true samples delivered in chunks (streaming).

    The same terms as `simulate_imu` (the unit's errors, ``unit`` or drawn from ``rng``, read at
    ``temperature_c``; turn-on bias, first-order Gauss–Markov bias started from its stationary
    distribution, rate random walk, white noise, accelerometer repeatability and noise,
    quantisation), with the per-power-on draws made at construction and the
    time-correlated parts carried across `apply` calls, so any split of a sample stream into
    chunks gives statistically the same errors (not the same random numbers as
    `simulate_imu`). `skip` advances the state over samples that are never delivered (a
    dropout, an overflowed FIFO) in closed form. ``ideal`` leaves out every error.
    All randomness comes from ``rng``.
    """

    def __init__(
        self,
        model: ImuErrorModel,
        *,
        rate_hz: float,
        rng: np.random.Generator,
        ideal: bool = False,
        unit: ImuUnitErrors | None = None,
        temperature_c: float = REFERENCE_TEMPERATURE_C,
    ) -> None:
        if not (math.isfinite(rate_hz) and rate_hz > 0.0):
            raise ValueError(f"rate_hz must be finite and > 0, got {rate_hz!r}")
        self.model = model
        self.rate_hz = float(rate_hz)
        self.ideal = ideal
        self._rng = rng
        dt = 1.0 / self.rate_hz
        self._phi = math.exp(-dt / model.gyro_bias_tau_s)
        self._q = _gauss_markov_drive_sigma(model, self._phi)
        self.unit = ImuUnitErrors.draw(model, rng) if unit is None else unit
        self.temperature_c = float(temperature_c)
        self.turn_on_bias_rad_s = rng.normal(0.0, model.gyro_turn_on_bias, 3)
        self.accel_repeat_m_s2 = rng.normal(0.0, model.accel_repeatability, 3)
        self._gm = rng.normal(0.0, model.gyro_bias_instability, 3)  # stationary start
        self._rrw = np.zeros(3)

    @property
    def gyro_bias_rad_s(self) -> F64:
        """(3,) the gyro's current additive bias (turn-on + Gauss–Markov + random walk), rad/s."""
        out: F64 = self.turn_on_bias_rad_s + self._gm + self._rrw
        return out

    def apply(self, gyro_true_rad_s: F64, accel_true_m_s2: F64) -> tuple[F64, F64]:
        """Measured (gyro rad/s, accel m/s^2), both (N, 3), for the next N true samples at
        ``rate_hz`` (the same shapes in)."""
        w = np.asarray(gyro_true_rad_s, dtype=np.float64).reshape(-1, 3)
        f = np.asarray(accel_true_m_s2, dtype=np.float64).reshape(-1, 3)
        if w.shape != f.shape:
            raise ValueError(f"gyro and accel must both be (N, 3), got {w.shape} and {f.shape}")
        n = w.shape[0]
        if self.ideal or n == 0:
            return w.copy(), f.copy()
        from scipy.signal import lfilter

        m, rng = self.model, self._rng
        dt = 1.0 / self.rate_hz
        drive = rng.normal(0.0, self._q, (n, 3))
        gm, _zf = lfilter([1.0], [1.0, -self._phi], drive, axis=0, zi=self._phi * self._gm[None])
        self._gm = np.asarray(gm[-1], dtype=np.float64).copy()
        steps = rng.normal(0.0, m.gyro_rate_random_walk * math.sqrt(dt), (n, 3))
        rrw = self._rrw + np.cumsum(steps, axis=0)
        self._rrw = rrw[-1].copy()
        white = rng.normal(0.0, m.gyro_noise_density * math.sqrt(self.rate_hz), (n, 3))
        w, f = self.unit.measure(w, f, self.temperature_c)
        w = w + self.turn_on_bias_rad_s + gm + rrw + white
        f = f + self.accel_repeat_m_s2
        f = f + rng.normal(0.0, m.accel_noise_density * math.sqrt(self.rate_hz), (n, 3))
        return _quantise(w, m.gyro_lsb), _quantise(f, m.accel_lsb)

    def skip(self, n_samples: int) -> None:
        """Advance the correlated errors over ``n_samples`` undelivered samples (exactly in
        distribution: the Gauss–Markov part decays by ``phi^n`` plus its accumulated drive, the
        random walk grows by ``sqrt(n dt)``)."""
        n = int(n_samples)
        if n <= 0 or self.ideal:
            return
        m, rng = self.model, self._rng
        decay = self._phi**n
        sigma_gm = m.gyro_bias_instability * math.sqrt(max(1.0 - decay * decay, 0.0))
        self._gm = self._gm * decay + rng.normal(0.0, sigma_gm, 3)
        walk = m.gyro_rate_random_walk * math.sqrt(n / self.rate_hz)
        self._rrw = self._rrw + rng.normal(0.0, walk, 3)
