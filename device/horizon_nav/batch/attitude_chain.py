"""The attitude chain's error, drawn the way the device makes it: one draw per Monte Carlo run.

Shared by `batch.attitude_mc` (is the attitude prior honest?) and `batch.integrity` (does the
protection level bound the error?). Given the true horizon camera (``R_true``, camera from
body) and the true position, a draw is:

1. **The slew** from the star (or Sun) pointing down to the horizon: a pitch of ``pitch_deg``
   (uniform) and a turn in azimuth of up to ``±turn_deg`` (uniform), over ``slew_s`` seconds
   (uniform in the range; a single value draws nothing), starting 2.5 s after the IMU starts
   (`sim.imu.SlewTrajectory`). A unit is drawn (`ImuUnitErrors.draw`: the datasheet's
   scale, cross-axis, non-linearity, g-sensitivity, temperature and accelerometer errors and
   the camera-to-IMU mount error); its mount sets the true mounting; the first image's true
   camera follows from the horizon camera through the slew. With ``calibrated`` (the
   default: the device as shipped) the unit's sky calibration is drawn from a solved
   session's covariance (`sim.calibration_draw`) and applied as a press applies it.
2. **The first image's attitude.** ``stars``: the true one turned by a draw from a typical
   Wahba covariance (`STAR_SIGMA_ARCSEC`: pointing 5", roll 40"). ``sun`` (Earth by day): the
   Sun put near the first image's boresight; its disc centroid drawn with ``sun_sigma_px``;
   "up" read from the simulated accelerometer over the still window (its bias, drawn from
   the unit's, less what the calibration removed, tilts it, and so does the mount error);
   the attitude and its covariance from `core.sun.sun_gravity_attitude`, with the gravity
   sigma that `core.press_sun` uses (still-window scatter and `residual_accel_bias_m_s2`);
   after the slew (step 4), "up" again from both still windows as the press takes it
   (`core.sun.two_window`, unless ``two_windows`` is off), kept when it fixes the Sun line
   better.
3. **The IMU** (`sim.imu.simulate_imu`, the chosen profile: ``mems`` = the BOM's TDK
   ICM-42688-P, ``tactical`` = LN-200S class) over a 2 s still window, the slew and 0.5 s
   after, read by the drawn unit at ``temperature_c``.
4. **The pipeline's steps**: the gyro bias from the still window (`estimate_gyro_bias`), the
   slew integrated (`integrate_gyro`), the first attitude carried to the horizon image
   (`propagate_camera_attitude`) and the prior the device would claim
   (`core.attitude_prior.slew_attitude_prior`).

Every random number comes from the ``rng`` handed in, in a fixed order, so a run is the same
whichever worker draws it. The Earth's rotation is neither simulated nor removed (the device
removes it as a known body rate; leaving it out of both changes nothing).
"""

from __future__ import annotations

import dataclasses
import math
from dataclasses import dataclass
from pathlib import Path
from typing import Literal

import numpy as np
from numpy.typing import NDArray

from horizon_nav.core.attitude_prior import ARCSEC, AttitudePrior, slew_attitude_prior
from horizon_nav.core.camera import CameraModel
from horizon_nav.core.frames import R_enu_from_body
from horizon_nav.core.imu import (
    BiasEstimate,
    ImuSamples,
    Slew,
    SlewOptions,
    estimate_gyro_bias,
    integrate_gyro,
    propagate_camera_attitude,
)
from horizon_nav.core.imu.calibration import ImuCalibration, residual_accel_bias_m_s2
from horizon_nav.core.imu.errors import ACCEL_PROFILES, GYRO_PROFILES
from horizon_nav.core.pnp import so3_exp
from horizon_nav.core.press_sun import reading_errors
from horizon_nav.core.sun import SunGravityFailed, sun_gravity_attitude
from horizon_nav.core.sun.attitude import gravity_up_cam
from horizon_nav.core.sun.two_window import (
    StillWindow,
    SunObservation,
    TwoWindowGravity,
    still_window_after,
    sun_attitude_two_windows,
)
from horizon_nav.sim.calibration_draw import draw_calibration, template_calibration
from horizon_nav.sim.imu import (
    PROFILES,
    R_IMU_FROM_CAM_NOMINAL,
    ImuUnitErrors,
    SlewTrajectory,
    simulate_imu,
)

F64 = NDArray[np.float64]
STAR_SIGMA_ARCSEC = (5.0, 5.0, 40.0)  # a typical Wahba fit: pointing 5", roll 40"
RATE_HZ = 200.0
STILL_S = 2.0  # the still window before the first image
SLEW_START_S = 2.5
SUN_OFFSET_RAD = 0.15  # the Sun anywhere within ±8.6 deg of the first image's boresight


@dataclass(frozen=True)
class ChainOptions:
    """``imu`` profile (mems | tactical); ``slew_s`` (lo, hi) the slew's duration, uniform
    (lo == hi: fixed, nothing drawn); ``pitch_deg`` the range of the pitch from the first image
    down to the horizon, ``turn_deg`` of the azimuth turn (uniform, either sign; with
    ``min_turn_deg`` its size uniform in [min_turn_deg, turn_deg]: the turn away from the Sun
    the device asks for by day, `core.press_sun.SUN_CLEARANCE_DEG`); ``source``
    the first image's attitude (stars | sun); ``gravity_m_s2`` what the accelerometer reads at
    rest (it names the body: 1.62 the Moon, else the Earth); ``sun_sigma_px`` the Sun disc
    centroid's 1-sigma per axis; ``calibrated``: the unit sky-calibrated (False: the
    uncalibrated datasheet figures); ``temperature_c`` the IMU's at the press (the
    calibration's session was at 20 C); ``cache_dir`` where the template session is cached
    (None: the user cache); ``two_windows``: by day, "up" from both still windows
    (`core.sun.two_window`, as the device does) rather than the first alone."""

    imu: str = "mems"
    slew_s: tuple[float, float] = (3.0, 3.0)
    pitch_deg: tuple[float, float] = (40.0, 70.0)
    turn_deg: float = 60.0
    min_turn_deg: float = 0.0
    source: Literal["stars", "sun"] = "stars"
    gravity_m_s2: float = 1.62
    sun_sigma_px: float = 0.05
    calibrated: bool = True
    temperature_c: float = 20.0
    cache_dir: Path | None = None
    two_windows: bool = True

    @property
    def body(self) -> str:
        return "moon" if self.gravity_m_s2 < 5.0 else "earth"

    def __post_init__(self) -> None:
        if self.imu not in PROFILES:
            raise ValueError(f"imu must be one of {sorted(PROFILES)}, got {self.imu!r}")
        if self.source not in ("stars", "sun"):
            raise ValueError(f"attitude source must be 'stars' or 'sun', got {self.source!r}")
        if not 0.0 <= self.min_turn_deg <= self.turn_deg:
            raise ValueError(f"need 0 <= min_turn_deg <= turn_deg, got {self.min_turn_deg}, "
                             f"{self.turn_deg}")  # fmt: skip
        if not 0.0 < self.slew_s[0] <= self.slew_s[1]:
            raise ValueError(f"slew_s must be 0 < lo <= hi, got {self.slew_s}")


@dataclass(frozen=True)
class ChainDraw:
    """One drawn chain: ``R_given`` the horizon attitude handed to the fit (camera from body);
    ``prior`` the covariance the device claims for it; ``omega_rad`` (3,) the true error
    (``R_true = exp([omega]x) R_given``, horizon camera axes); the slew drawn."""

    R_given: F64
    prior: AttitudePrior
    omega_rad: F64
    slew_s: float
    pitch_deg: float
    turn_deg: float
    source: str

    @property
    def error_arcsec(self) -> float:
        return float(np.linalg.norm(self.omega_rad)) / ARCSEC


@dataclass(frozen=True)
class _Truth:
    traj: SlewTrajectory
    unit: ImuUnitErrors
    R_ic: F64  # true mounting (IMU from camera)
    R_cam0: F64  # true first-image camera from body
    t_star_s: float
    t_hor_s: float


def _draw_truth(R_true: F64, rng: np.random.Generator, o: ChainOptions) -> _Truth:
    """The slew, the unit and the first image's true camera (module doc, step 1)."""
    pitch = math.radians(rng.uniform(*o.pitch_deg))
    if o.min_turn_deg > 0.0:
        turn = math.radians(rng.uniform(o.min_turn_deg, o.turn_deg) * rng.choice((-1.0, 1.0)))
    else:
        turn = math.radians(rng.uniform(-o.turn_deg, o.turn_deg))
    slew_s = o.slew_s[0] if o.slew_s[0] == o.slew_s[1] else float(rng.uniform(*o.slew_s))
    traj = SlewTrajectory(
        axis1=(0.0, 1.0, 0.0),
        angle1_rad=pitch,
        axis2=(0.0, 0.0, 1.0),
        angle2_rad=turn,
        duration_s=slew_s,
        start_s=SLEW_START_S,
    )
    unit = ImuUnitErrors.draw(PROFILES[o.imu], rng)
    R_ic = unit.R_imu_from_cam(R_IMU_FROM_CAM_NOMINAL)
    t_star_s, t_hor_s = STILL_S, SLEW_START_S + slew_s + 0.5
    S = traj.R_imu0_from_imu(t_hor_s) @ traj.R_imu0_from_imu(t_star_s).T
    R_cam0 = R_ic.T @ S @ R_ic @ R_true
    return _Truth(traj=traj, unit=unit, R_ic=R_ic, R_cam0=R_cam0, t_star_s=t_star_s,
                  t_hor_s=t_hor_s)  # fmt: skip


def _simulate(t: _Truth, up_body: F64, rng: np.random.Generator, o: ChainOptions) -> ImuSamples:
    """The IMU's samples as the drawn unit reads them (step 3)."""
    up_imu0 = t.R_ic @ t.R_cam0 @ up_body
    imu = simulate_imu(
        t.traj,
        t0_ns=0,
        duration_s=t.t_hor_s + 0.5,
        rate_hz=RATE_HZ,
        model=PROFILES[o.imu],
        up_imu0=up_imu0,
        gravity_m_s2=o.gravity_m_s2,
        rng=rng,
        unit=t.unit,
        temperature_c=o.temperature_c,
    )
    return imu


def _calibration(t: _Truth, rng: np.random.Generator, o: ChainOptions) -> ImuCalibration | None:
    """The unit's sky calibration as a session would give it (None: uncalibrated)."""
    if not o.calibrated:
        return None
    cache = o.cache_dir
    if cache is None:
        from horizon_nav.commands.terrain_source import cache_dir

        cache = cache_dir()
    return draw_calibration(t.unit, template_calibration(o.imu, o.body, cache), rng)


def _star_start(t: _Truth, rng: np.random.Generator) -> tuple[F64, F64, str]:
    """The first image's star attitude (drawn error) and its covariance."""
    C0 = np.diag(np.square(np.asarray(STAR_SIGMA_ARCSEC) * ARCSEC))
    R_cam0 = so3_exp(rng.multivariate_normal(np.zeros(3), C0)) @ t.R_cam0
    return R_cam0, C0, "drawn star error"


def _sun_start(
    t: _Truth,
    imu: ImuSamples,
    up_body: F64,
    rng: np.random.Generator,
    o: ChainOptions,
    camera: CameraModel,
    cal: ImuCalibration | None,
) -> tuple[F64, F64, str, SunObservation] | str:
    """The first image's Sun-and-gravity attitude from its own still window, as
    `core.locate_bundle` makes it, and what the Sun image gave."""
    off = rng.uniform(-SUN_OFFSET_RAD, SUN_OFFSET_RAD, 2)
    s_cam = np.array([off[0], off[1], 1.0]) / math.sqrt(1.0 + float(off @ off))
    sun_body = t.R_cam0.T @ s_cam
    uv = camera.project(s_cam[None, :])[0] + rng.normal(0.0, o.sun_sigma_px, 2)
    still = imu.t_ns <= int(t.t_star_s * 1e9)
    accel = np.asarray(imu.accel_m_s2)[still]
    R_ic = R_IMU_FROM_CAM_NOMINAL if cal is None else cal.R_imu_from_cam
    try:
        up_cam = gravity_up_cam(accel, R_ic)
    except ValueError as exc:
        return str(exc)
    g = float(np.linalg.norm(accel.mean(axis=0)))
    scatter = float(np.linalg.norm(accel.std(axis=0))) / math.sqrt(len(accel)) / g
    bias = residual_accel_bias_m_s2(ACCEL_PROFILES[o.imu], cal, o.temperature_c)
    sigma_g = math.hypot(scatter, bias / g)
    att = sun_gravity_attitude(
        uv,
        sun_sigma_px=o.sun_sigma_px,
        camera=camera,
        up_cam=up_cam,
        gravity_sigma_rad=sigma_g,
        sun_dir_body=sun_body,
        up_body=up_body,
    )
    if isinstance(att, SunGravityFailed):
        return att.reason
    return (att.R_cam_from_body, att.covariance_rad2, "the Sun-and-gravity covariance",
            SunObservation(uv_px=uv, sigma_px=o.sun_sigma_px, sun_dir_body=sun_body,
                           up_body=up_body))  # fmt: skip


@dataclass(frozen=True)
class FirstAttitude:
    """The first image's attitude as the device has it: ``R_cam0`` (camera from body) with
    ``covariance_rad2`` (camera axes) from ``source``; the truth ``R_cam0_true``; the samples
    the press has (corrected by the calibration, if any) and the calibration."""

    R_cam0: F64
    covariance_rad2: F64
    source: str
    R_cam0_true: F64
    imu: ImuSamples
    calibration: ImuCalibration | None
    sun: SunObservation | None = None
    two_window: TwoWindowGravity | None = None

    @property
    def error_rad(self) -> F64:
        """``R_true = exp([e]x) R``, camera axes."""
        from scipy.spatial.transform import Rotation

        e = Rotation.from_matrix(self.R_cam0_true @ self.R_cam0.T).as_rotvec()
        return np.asarray(e, dtype=np.float64)


def _first_attitude(
    t: _Truth, up: F64, rng: np.random.Generator, o: ChainOptions, camera: CameraModel
) -> FirstAttitude | str:
    """Steps 1-3 of the module doc after the truth: calibration, samples, first attitude."""
    cal = _calibration(t, rng, o)
    if o.source == "stars":
        R_cam0, C0, C0_source = _star_start(t, rng)
        imu = _simulate(t, up, rng, o)
    else:
        imu = _simulate(t, up, rng, o)
    if cal is not None:
        imu = cal.correct(imu)
    obs = None
    if o.source == "sun":
        sun = _sun_start(t, imu, up, rng, o, camera, cal)
        if isinstance(sun, str):
            return f"sun: {sun}"
        R_cam0, C0, C0_source, obs = sun
    return FirstAttitude(R_cam0, C0, C0_source, t.R_cam0, imu, cal, obs)


def _integrate_slew(t: _Truth, first: FirstAttitude) -> tuple[Slew, BiasEstimate] | str:
    """The slew as the device integrates it (module doc, step 4), with the still window's bias."""
    t_star, t_hor = int(t.t_star_s * 1e9), int(t.t_hor_s * 1e9)
    still = estimate_gyro_bias(first.imu, 0, t_star)
    b = still.bias_rad_s if still.still else np.zeros(3)
    slew = integrate_gyro(
        first.imu, t_star, t_hor,
        SlewOptions(bias_rad_s=(float(b[0]), float(b[1]), float(b[2]))),
    )  # fmt: skip
    if not isinstance(slew, Slew):
        return f"imu: {slew.reason}"
    return slew, still


def _prior(t: _Truth, first: FirstAttitude, slew: Slew, still: BiasEstimate, M: F64,
           C0: F64, o: ChainOptions) -> AttitudePrior:  # fmt: skip
    """The horizon attitude's prior the device claims (`slew_attitude_prior`)."""
    cal = first.calibration
    return slew_attitude_prior(
        initial_covariance_rad2=C0,
        initial_source=first.source,
        slew=slew,
        R_cam1_from_cam0=M,
        R_imu_from_cam=R_IMU_FROM_CAM_NOMINAL if cal is None else cal.R_imu_from_cam,
        figures=GYRO_PROFILES[o.imu],
        figures_source=o.imu,
        bias_sigma_rad_s=still.sigma_rad_s if still.still else None,
        bias_age_s=0.5 * t.t_hor_s,
        calibration=cal,
        temperature_c=o.temperature_c,
        gravity_m_s2=o.gravity_m_s2,
    )


def _two_window_first(t: _Truth, first: FirstAttitude, slew: Slew, still: BiasEstimate,
                      o: ChainOptions, camera: CameraModel) -> FirstAttitude:  # fmt: skip
    """By day: the first attitude again with "up" from both still windows, as the device
    makes it (`core.sun.two_window`); the one-window attitude where that is no better."""
    if first.sun is None or not o.two_windows:
        return first
    cal = first.calibration
    R_ic = R_IMU_FROM_CAM_NOMINAL if cal is None else cal.R_imu_from_cam
    M = propagate_camera_attitude(np.eye(3), slew, R_ic)
    imu = first.imu
    w1_mask = still_window_after(imu.t_ns, imu.gyro_rad_s, int(t.t_hor_s * 1e9))
    if isinstance(w1_mask, str):
        return first
    accel = np.asarray(imu.accel_m_s2)
    w0 = StillWindow.from_samples(accel[imu.t_ns <= int(t.t_star_s * 1e9)], R_ic)
    w1 = StillWindow.from_samples(accel[w1_mask], R_ic)
    M_cov = _prior(t, first, slew, still, M, np.zeros((3, 3)), o).covariance_rad2
    errors = reading_errors(
        cal, ACCEL_PROFILES[o.imu], GYRO_PROFILES[o.imu],
        residual_accel_bias_m_s2(ACCEL_PROFILES[o.imu], cal, o.temperature_c),
    )  # fmt: skip
    out = sun_attitude_two_windows(first.sun, camera, w0, w1, M_cam1_from_cam0=M,
                                   M_covariance_rad2=M_cov, errors=errors)  # fmt: skip
    if isinstance(out, SunGravityFailed):
        return first
    att, g = out
    if att.covariance_rad2[2, 2] >= first.covariance_rad2[2, 2]:
        return first
    return dataclasses.replace(first, R_cam0=att.R_cam_from_body,
                               covariance_rad2=att.covariance_rad2,
                               source="the Sun and gravity from two still windows",
                               two_window=g)  # fmt: skip


def draw_first_attitude(
    R_true: F64,
    up_body: F64,
    rng: np.random.Generator,
    options: ChainOptions,
    camera: CameraModel,
) -> FirstAttitude | str:
    """Only the first image's attitude of a chain (the Sun-and-gravity one by day, with both
    still windows unless ``two_windows`` is off): its error against the truth, and the
    covariance the device claims for it."""
    t = _draw_truth(R_true, rng, options)
    first = _first_attitude(t, up_body, rng, options, camera)
    if isinstance(first, str) or first.sun is None:
        return first
    integrated = _integrate_slew(t, first)
    if isinstance(integrated, str):
        return integrated
    return _two_window_first(t, first, *integrated, options, camera)


def draw_attitude_chain(
    R_true: F64,
    p_true_body: F64,
    rng: np.random.Generator,
    options: ChainOptions,
    camera: CameraModel,
    up_body: F64 | None = None,
) -> ChainDraw | str:
    """One chain (module doc), or why the device would have no attitude (a failed slew
    integration, a Sun too near the zenith). ``up_body``: the local vertical (default the
    radial direction; give the ellipsoid normal on Earth)."""
    o = options
    up = p_true_body / np.linalg.norm(p_true_body) if up_body is None else up_body
    t = _draw_truth(R_true, rng, o)
    first = _first_attitude(t, up, rng, o, camera)
    if isinstance(first, str):
        return first
    integrated = _integrate_slew(t, first)
    if isinstance(integrated, str):
        return integrated
    slew, still = integrated
    first = _two_window_first(t, first, slew, still, o, camera)
    cal = first.calibration
    R_ic = R_IMU_FROM_CAM_NOMINAL if cal is None else cal.R_imu_from_cam
    R_given = propagate_camera_attitude(first.R_cam0, slew, R_ic)
    prior = _prior(t, first, slew, still, R_given @ first.R_cam0.T, first.covariance_rad2, o)
    from scipy.spatial.transform import Rotation

    omega = np.asarray(Rotation.from_matrix(R_true @ R_given.T).as_rotvec(), dtype=np.float64)
    return ChainDraw(
        R_given=R_given,
        prior=prior,
        omega_rad=omega,
        slew_s=t.traj.duration_s,
        pitch_deg=math.degrees(t.traj.angle1_rad),
        turn_deg=math.degrees(t.traj.angle2_rad),
        source=o.source,
    )


def geodetic_up(lat_deg: float, lon_deg: float) -> F64:
    """The ellipsoid normal (body frame) at a site: what gravity points along (the deflection
    of the vertical left out)."""
    up: F64 = R_enu_from_body(math.radians(lat_deg), math.radians(lon_deg))[2]
    return up
