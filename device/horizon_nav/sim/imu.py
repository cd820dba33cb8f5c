"""A simulated IMU and a slew trajectory with an analytic angular rate.

`ImuErrorModel` carries the usual error terms: white rate noise (angle random walk), a turn-on
bias plus a first-order Gauss–Markov bias (bias instability), rate random walk, scale factor,
quantisation; for the accelerometer white noise, bias and quantisation. Two profiles, their
gyro terms from `core.imu.errors` (the table the fix's attitude prior is built from):

* `MEMS_ICM42688`: TDK ICM-42688-P class (datasheet: gyro noise 2.8 mdps/sqrt(Hz), zero-rate
  offset +-0.5 dps, sensitivity error +-0.5 %, 16 bit at +-250 dps; accel 70 ug/sqrt(Hz)); bias
  instability is not in the datasheet, 5 deg/h is typical for the class.
* `TACTICAL_LN200`: Northrop LN-200S class (ARW 0.07 deg/sqrt(h), bias 1 deg/h, scale factor
  100 ppm; accel 50 ug/sqrt(Hz), bias 300 ug).

`SlewTrajectory` turns the device from the star pointing to the horizon by two smooth
rotations about different axes (so the rate axis moves: the integrator's coning error shows);
its rate is analytic, so the integrator is tested against exact truth.

`simulate_imu` draws a whole precomputed trajectory at once; `ImuErrorProcess` applies the same
error terms to samples produced chunk by chunk (an IMU read as a clock advances, the appliance's
``imu_sim`` backend), its state (biases, scale factor, Gauss–Markov and random-walk parts)
carried from one chunk to the next.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np
from numpy.typing import NDArray

from horizon_nav.core.imu import ImuSamples
from horizon_nav.core.imu.errors import MEMS_ICM42688_GYRO, TACTICAL_LN200_GYRO, GyroErrorFigures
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
    accel_bias: float  # m/s^2, 1 sigma
    accel_lsb: float  # m/s^2 per count


def _gyro(f: GyroErrorFigures) -> dict[str, float | str]:
    """The gyro terms of an `ImuErrorModel` from core's figures (one table for both)."""
    return {
        "name": f.name,
        "gyro_noise_density": f.angle_random_walk,
        "gyro_turn_on_bias": f.turn_on_bias_rad_s,
        "gyro_bias_instability": f.bias_instability_rad_s,
        "gyro_bias_tau_s": f.bias_tau_s,
        "gyro_rate_random_walk": f.rate_random_walk,
        "gyro_scale_factor": f.scale_factor,
    }


MEMS_ICM42688 = ImuErrorModel(
    **_gyro(MEMS_ICM42688_GYRO),  # type: ignore[arg-type]
    gyro_lsb=DEG / 131.0,
    accel_noise_density=70e-6 * G0,
    accel_bias=20e-3 * G0,
    accel_lsb=G0 / 16384.0,
)
TACTICAL_LN200 = ImuErrorModel(
    **_gyro(TACTICAL_LN200_GYRO),  # type: ignore[arg-type]
    gyro_lsb=0.0,
    accel_noise_density=50e-6 * G0,
    accel_bias=300e-6 * G0,
    accel_lsb=0.0,
)
PROFILES = {"mems": MEMS_ICM42688, "tactical": TACTICAL_LN200}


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
) -> ImuSamples:
    """Gyro and accelerometer samples from ``t0_ns`` for ``duration_s`` at ``rate_hz``.

    ``up_imu0`` (3,): the local vertical in the IMU frame at the start (the accelerometer reads
    ``+g up`` at rest: hand accelerations are neglected). ``ideal`` leaves out every error.
    ``body_rate_imu0_rad_s``: the body's own rotation relative to inertial space, IMU axes at
    the start (the Earth's 15 deg/h, which a gyro senses on top of the slew); None: none.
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
        sf = 1.0 + rng.normal(0.0, model.gyro_scale_factor, 3)
        bias = rng.normal(0.0, model.gyro_turn_on_bias, 3)
        phi = math.exp(-dt / model.gyro_bias_tau_s)
        from scipy.signal import lfilter

        q = _gauss_markov_drive_sigma(model, phi)
        drive = rng.normal(0.0, q, (n, 3))
        drive[0] = rng.normal(0.0, model.gyro_bias_instability, 3)  # stationary start
        gm = lfilter([1.0], [1.0, -phi], drive, axis=0)  # first-order Gauss-Markov
        rrw = np.cumsum(rng.normal(0.0, model.gyro_rate_random_walk * math.sqrt(dt), (n, 3)), 0)
        white = rng.normal(0.0, model.gyro_noise_density * math.sqrt(rate_hz), (n, 3))
        w = w * sf + bias + gm + rrw + white
        f = f + rng.normal(0.0, model.accel_bias, 3)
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

    The same terms as `simulate_imu` (scale factor, turn-on bias, first-order Gauss–Markov bias
    started from its stationary distribution, rate random walk, white noise, accelerometer bias
    and noise, quantisation), with the per-capture draws made at construction and the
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
        self.scale_factor = 1.0 + rng.normal(0.0, model.gyro_scale_factor, 3)
        self.turn_on_bias_rad_s = rng.normal(0.0, model.gyro_turn_on_bias, 3)
        self.accel_bias_m_s2 = rng.normal(0.0, model.accel_bias, 3)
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
        w = w * self.scale_factor + self.turn_on_bias_rad_s + gm + rrw + white
        f = f + self.accel_bias_m_s2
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
