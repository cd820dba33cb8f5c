"""A simulated IMU calibration session on the sky (what `core.imu.sky_calibration` solves).

One unit (`sim.imu.ImuUnitErrors`, fixed: the same physical device) and one power-on (one
`ImuErrorProcess` for the whole session: one turn-on bias, its Gauss–Markov drift, the
accelerometer's repeatability, white noise, quantisation). The user stands at a site and
points the device at the planned orientations (`core.imu.sky_session.calibration_plan`,
azimuth / elevation / roll in the local frame), holds it still ``still_s`` at each (the star
image at the middle of the hold) and slews between them: a smooth turn over 3-5 s (the
turn's angle at ``slew_rate_deg_s`` on average) with a wobble about a random axis that is
back to zero at the end (so the rate axis moves during a slew). The device is still relative
to the ground, so in ICRS it turns with the body (the gyros see the Earth's 15 deg/h).

Truth: ``R_imu_from_icrs(t) = B(t) R_body_from_icrs(t)``, with ``B`` the IMU from the body
frame (``B = M_true R_cam_from_body`` at rest), the body's rotation linear over the session
from two `R_body_from_icrs` evaluations. The gyros read the IMU's rotation relative to
inertial space, ``w_rel + B w_body``; the accelerometers ``g B up_body`` (hand accelerations
neglected).

Star attitudes: ``stars="fast"`` draws each one as the truth turned by a Gaussian small
rotation in camera axes with ``star_sigma_arcsec`` (x, y pointing, z roll: about what the
Wahba fit gives on the paper's camera), its covariance stated exactly; ``stars="render"``
renders the field (`render_star_field`, refracted on Earth) and solves it with
`solve_star_attitude` (refraction-corrected on Earth): the real chain.

Faults for the tests: ``moved_images`` (a knock of ``knock_deg`` during those holds, after the
image), ``failed_images`` (no star attitude), ``single_axis`` (every slew about the vertical:
a session that does not span).
"""

from __future__ import annotations

import math
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import numpy as np
from numpy.typing import NDArray

from horizon_nav.core.camera import CameraModel, paper_camera
from horizon_nav.core.frames import R_cam_from_enu, R_enu_from_body
from horizon_nav.core.imu import ImuSamples
from horizon_nav.core.imu.sky_calibration import equivalent_gauge, so3_log
from horizon_nav.core.imu.sky_session import (
    GRAVITY_M_S2,
    PlannedOrientation,
    SkyImage,
    SkySession,
    body_rate_icrs,
    calibration_plan,
)
from horizon_nav.core.pnp import so3_exp, so3_exp_batch
from horizon_nav.sim.imu import (
    PROFILES,
    R_IMU_FROM_CAM_NOMINAL,
    REFERENCE_TEMPERATURE_C,
    ImuErrorProcess,
    ImuUnitErrors,
)

F64 = NDArray[np.float64]
DEG = math.pi / 180.0
ARCSEC = DEG / 3600.0
DEFAULT_START_NS = 1_772_334_000_000_000_000  # 2026-03-01T03:00:00 UTC
SITES = {"moon": (25.5, 30.5, 0.0), "earth": (34.3, -118.2, 700.0)}


@dataclass(frozen=True)
class SessionSimOptions:
    """A simulated session (module docstring). Site defaults: the Moon's Taurus–Serenitatis
    test site, the Earth's Big Tujunga."""

    n_images: int = 10
    imu_profile: str = "mems"
    body: str = "moon"
    lat_deg: float | None = None
    lon_deg: float | None = None
    height_m: float | None = None
    t_start_ns: int = DEFAULT_START_NS
    temperature_c: float = REFERENCE_TEMPERATURE_C
    still_s: float = 2.0
    rate_hz: float = 200.0
    slew_rate_deg_s: float = 30.0
    slew_s_range: tuple[float, float] = (3.0, 5.0)
    wobble_deg: float = 5.0
    stars: str = "fast"
    star_sigma_arcsec: tuple[float, float, float] = (1.5, 1.5, 7.0)
    moved_images: tuple[int, ...] = ()
    knock_deg: float = 1.0
    failed_images: tuple[int, ...] = ()
    single_axis: bool = False
    plan: tuple[PlannedOrientation, ...] | None = None


@dataclass(frozen=True)
class SessionTruth:
    """The planted errors: the unit, its true mounting, this power-on's draws and the true
    camera attitudes; `equivalent` gives them in the calibration's gauge."""

    unit: ImuUnitErrors
    temperature_c: float
    R_imu_from_cam: F64
    turn_on_bias_rad_s: F64
    accel_repeat_m_s2: F64
    R_cam_from_icrs: F64  # (N, 3, 3) at the images

    @property
    def gyro_matrix(self) -> F64:
        dT = self.temperature_c - REFERENCE_TEMPERATURE_C
        out: F64 = self.unit.gyro_matrix + np.diag(self.unit.gyro_scale_tc * dT)
        return out

    @property
    def accel_matrix(self) -> F64:
        dT = self.temperature_c - REFERENCE_TEMPERATURE_C
        out: F64 = self.unit.accel_matrix + np.diag(self.unit.accel_scale_tc * dT)
        return out

    @property
    def accel_bias_unit(self) -> F64:
        """The unit's bias at the session's temperature (what any power-on sees, less its
        repeatability)."""
        dT = self.temperature_c - REFERENCE_TEMPERATURE_C
        out: F64 = self.unit.accel_bias + self.unit.accel_bias_tc * dT
        return out

    @property
    def accel_bias_session(self) -> F64:
        out: F64 = self.accel_bias_unit + self.accel_repeat_m_s2
        return out

    def equivalent(self) -> dict[str, F64]:
        """The truth in the calibration's gauge: ``K`` (symmetric), ``G``, ``A``,
        ``R_imu_from_cam``, ``b_a`` (the unit's) and ``b_a_session``."""
        K, G, A, M = equivalent_gauge(self.gyro_matrix, self.unit.g_sensitivity,
                                      self.accel_matrix, self.R_imu_from_cam)  # fmt: skip
        return {"K": K, "G": G, "A": A, "R_imu_from_cam": M, "b_a": self.accel_bias_unit,
                "b_a_session": self.accel_bias_session}  # fmt: skip

    def to_json(self) -> dict[str, Any]:
        eq = self.equivalent()
        u = self.unit
        return {
            "temperature_c": self.temperature_c,
            "unit": {
                "gyro_matrix": u.gyro_matrix.tolist(),
                "g_sensitivity": u.g_sensitivity.tolist(),
                "gyro_nonlinearity": u.gyro_nonlinearity.tolist(),
                "accel_matrix": u.accel_matrix.tolist(),
                "accel_bias": u.accel_bias.tolist(),
                "mount_error_rad": u.mount_error_rad.tolist(),
            },
            "R_imu_from_cam": self.R_imu_from_cam.tolist(),
            "turn_on_bias_rad_s": self.turn_on_bias_rad_s.tolist(),
            "accel_repeat_m_s2": self.accel_repeat_m_s2.tolist(),
            "equivalent": {k: v.tolist() for k, v in eq.items()},
        }


@dataclass(frozen=True)
class SimulatedSession:
    session: SkySession
    truth: SessionTruth
    star_images: tuple[NDArray[np.uint16], ...] = ()  # rendered fields (stars="render")


def _smooth(x: F64) -> tuple[F64, F64]:
    """s(x) 0 -> 1 over x in [0, 1] (zero rate at both ends) and ds/dx."""
    xc = np.clip(x, 0.0, 1.0)
    return 0.5 - 0.5 * np.cos(math.pi * xc), 0.5 * math.pi * np.sin(math.pi * xc)


@dataclass
class _Segment:
    t0: float
    T: float
    phi: F64  # rotation vector, IMU axes at the segment's start
    wobble: F64
    B0: F64  # IMU from body at the start


def _segment_motion(seg: _Segment, t: F64) -> tuple[F64, F64]:
    """(B(t) (n, 3, 3), w_rel (n, 3) in IMU axes) over a moving segment."""
    s, ds_dx = _smooth((t - seg.t0) / seg.T)
    sd = ds_dx / seg.T
    E1 = so3_exp_batch(np.outer(s, seg.phi))
    g = np.sin(math.pi * s)
    gd = math.pi * np.cos(math.pi * s) * sd
    E2 = so3_exp_batch(np.outer(g, seg.wobble))
    R_start_from_now = E1 @ E2
    B = np.transpose(R_start_from_now, (0, 2, 1)) @ seg.B0
    w = np.einsum("nji,j->ni", E2, seg.phi) * sd[:, None] + np.outer(gd, seg.wobble)
    return B, w


def simulate_calibration_session(
    options: SessionSimOptions = SessionSimOptions(),
    *,
    rng: np.random.Generator,
    unit: ImuUnitErrors | None = None,
    camera: CameraModel | None = None,
    cache_dir: Path | None = None,
) -> SimulatedSession:
    """A session of ``unit`` (None: drawn from ``rng``) as the module docstring says.
    ``camera`` (default the paper's) and ``cache_dir`` (the catalogue and pattern database)
    are for ``stars="render"``."""
    from horizon_nav.core.stars.frames import R_body_from_icrs

    o = options
    if o.imu_profile not in PROFILES:
        raise ValueError(f"imu profile must be one of {sorted(PROFILES)}, got {o.imu_profile!r}")
    if o.body not in GRAVITY_M_S2:
        raise ValueError(f"body must be one of {sorted(GRAVITY_M_S2)}, got {o.body!r}")
    if o.stars not in ("fast", "render"):
        raise ValueError(f"stars must be 'fast' or 'render', got {o.stars!r}")
    model = PROFILES[o.imu_profile]
    if unit is None:
        unit = ImuUnitErrors.draw(model, rng)
    lat0, lon0, h0 = SITES[o.body]
    lat = lat0 if o.lat_deg is None else o.lat_deg
    lon = lon0 if o.lon_deg is None else o.lon_deg
    height = h0 if o.height_m is None else o.height_m
    g = GRAVITY_M_S2[o.body]
    R_enu_body = R_enu_from_body(math.radians(lat), math.radians(lon))
    up_body = R_enu_body[2]
    R_bi0 = R_body_from_icrs(o.t_start_ns, o.body)
    w_icrs = body_rate_icrs(R_bi0, R_body_from_icrs(o.t_start_ns + 60_000_000_000, o.body), 60.0)
    w_body = R_bi0 @ w_icrs

    def R_bi(t_s: float) -> F64:
        out: F64 = R_bi0 @ so3_exp(-w_icrs * t_s)
        return out

    plan = o.plan if o.plan is not None else calibration_plan(o.n_images)
    if o.single_axis:  # every turn about the vertical: does not span
        plan = tuple(PlannedOrientation(p.index, p.azimuth_deg, 50.0, 0.0) for p in plan)
    M_true = unit.R_imu_from_cam(R_IMU_FROM_CAM_NOMINAL)
    R_cb = [R_cam_from_enu(math.radians(p.azimuth_deg), math.radians(p.elevation_deg),
                           math.radians(p.roll_deg)) @ R_enu_body for p in plan]  # fmt: skip
    # The timeline: holds (B constant) and moving segments.
    segments: list[_Segment] = []
    t_img: list[float] = []
    t = 0.5
    B = M_true @ R_cb[0]
    for i in range(len(plan)):
        if i > 0:
            B_next = M_true @ R_cb[i]
            phi = so3_log(B @ B_next.T)
            ang = float(np.linalg.norm(phi)) / DEG
            lo, hi = o.slew_s_range
            T = min(max(ang / o.slew_rate_deg_s, lo), hi)
            wob = rng.normal(0.0, o.wobble_deg * DEG, 3)
            # The wobble returns to zero, so the segment ends exactly at B_next.
            segments.append(_Segment(t, T, phi, wob, B))
            t += T
            B = B_next
        t_img.append(t + 0.5 * o.still_s)
        if i in o.moved_images:
            axis = rng.normal(size=3)
            kappa = axis / np.linalg.norm(axis) * o.knock_deg * DEG
            segments.append(_Segment(t_img[-1] + 0.2, 0.4, kappa, np.zeros(3), B))
            B = so3_exp(kappa).T @ B
        t += o.still_s
    t_end = t + 0.5
    n = math.floor(t_end * o.rate_hz) + 1
    ts = np.arange(n) / o.rate_hz
    Bt = np.empty((n, 3, 3))
    Bt[:] = M_true @ R_cb[0]
    w_rel = np.zeros((n, 3))
    for seg in segments:  # in time order: each one's end holds until the next moves
        Bt[ts > seg.t0 + seg.T] = so3_exp(seg.phi).T @ seg.B0
        m = (ts >= seg.t0) & (ts <= seg.t0 + seg.T)
        Bt[m], w_rel[m] = _segment_motion(seg, ts[m])
    gyro_true = w_rel + Bt @ w_body
    accel_true = g * (Bt @ up_body)
    proc = ImuErrorProcess(model, rate_hz=o.rate_hz, rng=rng, unit=unit,
                           temperature_c=o.temperature_c)  # fmt: skip
    gyro, accel = proc.apply(gyro_true, accel_true)
    t_ns = o.t_start_ns + np.round(ts * 1e9).astype(np.int64)
    samples = ImuSamples.from_arrays(t_ns, gyro, accel)

    # Star attitudes at the images (the device at rest relative to the body: R_cam_from_body).
    truths = []
    images: list[SkyImage] = []
    fields: list[NDArray[np.uint16]] = []
    solver = None
    if o.stars == "render":
        solver = _RenderSolver(camera or paper_camera(), cache_dir, o.body, up_body)
    for i, ti in enumerate(t_img):
        tn = o.t_start_ns + round(ti * 1e9)
        R_true = R_cb[i] @ R_bi(ti)
        truths.append(R_true)
        s0 = o.t_start_ns + round((ti - 0.5 * o.still_s) * 1e9)
        s1 = o.t_start_ns + round((ti + 0.5 * o.still_s) * 1e9)
        if i in o.failed_images:
            images.append(SkyImage(tn, s0, s1, failure="simulated: too few stars (cloud)"))
            continue
        if solver is None:
            sig = np.asarray(o.star_sigma_arcsec, dtype=np.float64) * ARCSEC
            e = rng.normal(0.0, sig)
            images.append(SkyImage(tn, s0, s1, so3_exp(e) @ R_true, np.diag(sig**2)))
        else:
            img, R_meas, cov, why = solver.solve(R_true, tn, R_bi(ti), rng)
            fields.append(img)
            if R_meas is None or cov is None:
                images.append(SkyImage(tn, s0, s1, failure=why))
            else:
                images.append(SkyImage(tn, s0, s1, R_meas, cov))
    truth = SessionTruth(
        unit=unit,
        temperature_c=o.temperature_c,
        R_imu_from_cam=M_true,
        turn_on_bias_rad_s=np.asarray(proc.turn_on_bias_rad_s, dtype=np.float64),
        accel_repeat_m_s2=np.asarray(proc.accel_repeat_m_s2, dtype=np.float64),
        R_cam_from_icrs=np.array(truths),
    )
    session = SkySession(
        images=tuple(images),
        imu=samples,
        body=o.body,
        lat_deg=lat,
        lon_deg=lon,
        height_m=height,
        gravity_m_s2=g,
        R_imu_from_cam_nominal=R_IMU_FROM_CAM_NOMINAL,
        temperature_c=o.temperature_c,
        imu_sensor=f"sim {o.imu_profile}",
        truth=truth.to_json(),
    )
    return SimulatedSession(session, truth, tuple(fields))


class _RenderSolver:
    """Render a star field and solve it with the product's chain (refraction on Earth)."""

    def __init__(
        self, camera: CameraModel, cache_dir: Path | None, body: str, up_body: F64
    ) -> None:
        from horizon_nav.core.stars import load_star_database
        from horizon_nav.sim.star_catalog import load_hipparcos

        self.camera = camera
        self.catalog = load_hipparcos(cache_dir)
        if cache_dir is None:
            raise ValueError("stars='render' needs cache_dir (the star pattern database)")
        self.database = load_star_database(camera, cache_dir)
        self.body = body
        self.up_body = up_body

    def solve(
        self, R_true: F64, t_ns: int, R_bi: F64, rng: np.random.Generator
    ) -> tuple[NDArray[np.uint16], F64 | None, F64 | None, str]:
        from horizon_nav.core.stars import StarAttitude, solve_star_attitude
        from horizon_nav.core.stars.refraction import (
            refracted_directions,
            refraction_corrected_attitude,
        )
        from horizon_nav.sim.render_stars import render_star_field

        apparent = None
        if self.body == "earth":
            up = self.up_body

            def apparent(v: F64) -> F64:
                out: F64 = refracted_directions(v @ R_bi.T, up) @ R_bi
                return out

        field = render_star_field(self.catalog, self.camera, R_true, t_ns=t_ns, rng=rng,
                                  apparent=apparent)  # fmt: skip
        att = solve_star_attitude(field.image, self.camera, self.database)
        if not isinstance(att, StarAttitude):
            return field.image, None, None, att.reason
        R = att.R_cam_from_icrs
        if self.body == "earth":
            R = refraction_corrected_attitude(att, self.camera, R_bi, self.up_body) @ R_bi
        return field.image, R, np.asarray(att.covariance_rad2, dtype=np.float64), ""


def calibration_errors(cal: Any, truth: SessionTruth) -> dict[str, Any]:
    """The calibration against the planted truth in its gauge: gyro matrix errors (ppm, row-
    major, and the normalised errors), the mount error (arcsec, camera axes:
    ``R_true = R_cal exp([e]x)``), accelerometer bias errors (mg: against this power-on's
    bias and against the unit's) and scale errors (ppm)."""
    eq = truth.equivalent()
    dK = (np.asarray(cal.gyro_matrix) - eq["K"]).reshape(9)
    sK = np.sqrt(np.maximum(np.diag(cal.gyro_matrix_covariance), 1e-30))
    e_mount = so3_log(np.asarray(cal.R_imu_from_cam).T @ eq["R_imu_from_cam"])
    s_mount = np.sqrt(np.diag(cal.mount_covariance_rad2))
    dA = (np.asarray(cal.accel_matrix) - eq["A"]).reshape(9)
    db_s = np.asarray(cal.accel_bias_m_s2) - eq["b_a_session"]
    db_u = np.asarray(cal.accel_bias_m_s2) - eq["b_a"]
    sacc = np.sqrt(np.diag(cal.accel_covariance))
    dG = (np.asarray(cal.g_sensitivity) - eq["G"]).reshape(9)
    sG = np.sqrt(np.diag(cal.g_sensitivity_covariance))
    diag = [0, 4, 8]
    off = [1, 2, 3, 5, 6, 7]
    return {
        "gyro_scale_error_ppm": (dK[diag] * 1e6).tolist(),
        "gyro_cross_axis_error_ppm": (dK[off] * 1e6).tolist(),
        "gyro_matrix_error_sigmas": (dK / sK).tolist(),
        "gyro_matrix_error_max_ppm": float(np.abs(dK).max() * 1e6),
        "mount_error_arcsec": (e_mount / ARCSEC).tolist(),
        "mount_error_sigmas": (e_mount / s_mount).tolist(),
        "accel_bias_error_mg": (db_s / 9.80665 * 1e3).tolist(),
        "accel_bias_error_unit_mg": (db_u / 9.80665 * 1e3).tolist(),
        "accel_bias_error_sigmas": (db_u / sacc[9:]).tolist(),
        "accel_matrix_error_ppm": (dA * 1e6).tolist(),
        "accel_matrix_error_sigmas": (dA / sacc[:9]).tolist(),
        "g_sensitivity_error_sigmas": (dG / sG).tolist(),
    }
