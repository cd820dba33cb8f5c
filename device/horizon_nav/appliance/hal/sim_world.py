"""The simulated world the sim backends share: terrain, observer, Sun, stars, camera, and the
device's attitude over time, driven by a simulated user.

Truth: the user stands ``height_above_ground_m`` (1.7 m) above the DEM at (lat, lon) and holds
the device still, pointing at the sky (``start_azimuth_deg``, ``start_elevation_deg``: the star
image). `SimWorld.slew_to` schedules a smooth rotation (a `sim.imu.SlewTrajectory`: one
rotation about a fixed axis, ``s(t) = (1 - cos(pi t / T)) / 2`` of the angle, zero rate at both
ends) from wherever the device points when it starts to a new pointing, by default the horizon
at an azimuth (boresight at the horizon's elevation there, from
`core.horizon.predict.horizon_profile`, so it sits mid-image). Slews follow each other; between
them the device is still. The camera (`camera_sim`) renders what it sees at its attitude at
mid-exposure and the IMU (`imu_sim`) samples the rate of that same history, so the gyro
integrated from the star image to the horizon image gives the true ``R_imu0_from_imu1``.

Time is UTC ns (``t_ns``) from the world's `Clock` (`clock_sim.SimClock` for a laptop run):
the history is a function of time, so whatever order the backends are called in, they agree.
Slews cannot be scheduled in the past (samples the IMU already delivered would change).

The gyro reads the device's rotation relative to the body frame; the body's own rotation
(Moon 2.66e-6 rad/s, 0.5" over a 10 s slew; Earth 7.29e-5 rad/s) is added only with
``SimWorldOptions.gyro_senses_body_rotation`` (off, as in `sim.scenario`, so
`core.imu.integrate_gyro` with its defaults recovers the slew exactly). The accelerometer reads
``+g`` along the local (radial) up, hand accelerations neglected.
"""

from __future__ import annotations

import logging
import math
import threading
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import numpy as np
from numpy.typing import ArrayLike, NDArray

from horizon_nav.appliance.hal.base import Clock
from horizon_nav.core.camera import CameraModel, paper_camera
from horizon_nav.core.dem.terrain import Terrain
from horizon_nav.core.frames import (
    R_cam_from_enu,
    azimuth_elevation_enu,
    body_to_geodetic,
    quat_from_matrix,
)
from horizon_nav.core.horizon.predict import (
    HorizonOptions,
    Observer,
    horizon_profile,
    observer_above_ground,
)
from horizon_nav.core.pnp import so3_exp
from horizon_nav.core.stars.frames import R_body_from_icrs
from horizon_nav.sim.imu import R_IMU_FROM_CAM_NOMINAL, SlewTrajectory
from horizon_nav.sim.render_horizon import sun_direction_body
from horizon_nav.sim.star_catalog import StarCatalog, load_hipparcos

log = logging.getLogger(__name__)
F64 = NDArray[np.float64]

GRAVITY_M_S2 = {"moon": 1.62, "earth": 9.80665}
BODY_RATE_RAD_S = {"moon": 2.6617e-6, "earth": 7.2921159e-5}  # about the body frame's z axis
# The IMU mounting of sim.scenario: IMU x along the boresight, y left, z up in the image.
R_IMU_FROM_CAM_DEFAULT = tuple(
    (float(r[0]), float(r[1]), float(r[2])) for r in R_IMU_FROM_CAM_NOMINAL
)


@dataclass(frozen=True)
class SimWorldOptions:
    """The simulated user and world.

    ``height_above_ground_m`` (1.7): eye height above the DEM. ``start_azimuth_deg`` (0),
    ``start_elevation_deg`` (60), ``start_roll_deg`` (0): the pointing at the sky before any
    slew (azimuth clockwise from north, elevation above the radial horizontal plane, roll as in
    `core.frames.R_cam_from_enu`). ``R_imu_from_cam``: the IMU mounting (3 x 3, rows; default
    that of `sim.scenario`). ``sun_update_s`` (60): the Sun direction is recomputed when the
    time moves this far from the last computation (it moves 0.5 deg/h across the lunar sky).
    ``horizon_step_deg`` (0.25): azimuth step of the cached 360 deg horizon used to decide
    whether a view holds any terrain. ``gyro_senses_body_rotation`` (False): add the body's
    rotation to the gyro rates (see the module docstring). ``mount_error_rad``: the unit's
    mounting error (camera axes): the IMU turns with ``R_imu_from_cam @ exp([mu]x)``, while
    the device is told ``R_imu_from_cam`` (or what its calibration measured).
    """

    height_above_ground_m: float = 1.7
    start_azimuth_deg: float = 0.0
    start_elevation_deg: float = 60.0
    start_roll_deg: float = 0.0
    R_imu_from_cam: tuple[tuple[float, float, float], ...] = R_IMU_FROM_CAM_DEFAULT
    sun_update_s: float = 60.0
    horizon_step_deg: float = 0.25
    gyro_senses_body_rotation: bool = False
    mount_error_rad: tuple[float, float, float] = (0.0, 0.0, 0.0)

    def __post_init__(self) -> None:
        if not (math.isfinite(self.height_above_ground_m) and self.height_above_ground_m >= 0):
            raise ValueError(
                f"height_above_ground_m must be finite and >= 0, got {self.height_above_ground_m}"
            )
        R = np.asarray(self.R_imu_from_cam, dtype=np.float64)
        if R.shape != (3, 3) or not np.allclose(R @ R.T, np.eye(3), atol=1e-9):
            raise ValueError("R_imu_from_cam must be a 3 x 3 rotation matrix (rows)")
        if np.linalg.det(R) < 0:
            raise ValueError("R_imu_from_cam must be a proper rotation (det +1), not a mirror")
        if not 0.01 <= self.horizon_step_deg <= 5.0:
            raise ValueError(f"horizon_step_deg must be in [0.01, 5], got {self.horizon_step_deg}")
        if not self.sun_update_s > 0:
            raise ValueError(f"sun_update_s must be > 0, got {self.sun_update_s}")


@dataclass(frozen=True)
class SlewPlan:
    """A scheduled slew: from ``start_ns`` for ``duration_s``, turning ``angle_rad`` about
    ``axis_imu0`` (unit, IMU frame at the start) to ``R_cam_from_body_end``; the target's
    boresight ``azimuth_rad`` and ``elevation_rad`` (ENU, radial up)."""

    start_ns: int
    duration_s: float
    azimuth_rad: float
    elevation_rad: float
    angle_rad: float
    axis_imu0: F64
    R_cam_from_body_end: F64
    trajectory: SlewTrajectory = field(repr=False)
    R_imu_from_body_start: F64 = field(repr=False)

    @property
    def end_ns(self) -> int:
        return self.start_ns + round(self.duration_s * 1e9)


@dataclass(frozen=True)
class WorldTruth:
    """The truth at ``t_ns``: the camera's position ``p_body_m`` (3,) and geodetic
    ``lat_deg``/``lon_deg``/``height_m`` (above the reference surface), ``R_cam_from_body``
    (3, 3), its quaternion ``q_cam_from_body`` (scalar-first Hamilton, w >= 0), the boresight's
    ``azimuth_deg``/``elevation_deg`` and whether a slew is under way (``moving``)."""

    t_ns: int
    lat_deg: float
    lon_deg: float
    height_m: float
    p_body_m: F64
    R_cam_from_body: F64
    q_cam_from_body: F64
    azimuth_deg: float
    elevation_deg: float
    moving: bool

    def to_json(self) -> dict[str, Any]:
        return {
            "t_ns": self.t_ns,
            "lat_deg": self.lat_deg,
            "lon_deg": self.lon_deg,
            "height_m": self.height_m,
            "p_body_m": self.p_body_m.tolist(),
            "R_cam_from_body": self.R_cam_from_body.tolist(),
            "q_cam_from_body": self.q_cam_from_body.tolist(),
            "azimuth_deg": self.azimuth_deg,
            "elevation_deg": self.elevation_deg,
            "moving": self.moving,
        }


def _so3_log(R: F64) -> F64:
    from scipy.spatial.transform import Rotation

    out: F64 = np.asarray(Rotation.from_matrix(R).as_rotvec(), dtype=np.float64)
    return out


class SimWorld:
    """The truth the sim backends share (see the module docstring).

    ``terrain``: the DEM stack (e.g. `core.dem.load_site_terrain` around the site); ``lat_deg``,
    ``lon_deg``: the site (geodetic on Earth, planetocentric on the Moon); ``clock``: where
    every backend gets its time; ``camera``: the camera model (default the paper's 1024 x 1024,
    30 deg; a small one with the same FOV keeps tests fast); ``catalog``: the Hipparcos stars
    (default `sim.star_catalog.load_hipparcos` from ``cache_dir``, on first use).
    """

    def __init__(
        self,
        terrain: Terrain,
        *,
        lat_deg: float,
        lon_deg: float,
        clock: Clock,
        camera: CameraModel | None = None,
        options: SimWorldOptions = SimWorldOptions(),
        catalog: StarCatalog | None = None,
        cache_dir: Path | None = None,
    ) -> None:
        self.terrain = terrain
        self.clock = clock
        self.camera = paper_camera() if camera is None else camera
        self.options = options
        self.body = terrain.body.name.lower()
        self.lat_deg = float(lat_deg)
        self.lon_deg = float(lon_deg)
        self.observer: Observer = observer_above_ground(
            terrain,
            math.radians(lat_deg),
            math.radians(lon_deg),
            height_above_ground_m=options.height_above_ground_m,
        )
        # The true mounting (physics); the nominal one is what an uncalibrated device assumes.
        self.R_imu_from_cam_nominal: F64 = np.asarray(options.R_imu_from_cam, dtype=np.float64)
        self.R_imu_from_cam: F64 = self.R_imu_from_cam_nominal @ so3_exp(
            np.asarray(options.mount_error_rad, dtype=np.float64)
        )
        self.gravity_m_s2 = GRAVITY_M_S2.get(self.body, 1.62)
        self._catalog = catalog
        self._cache_dir = cache_dir
        self._lock = threading.Lock()
        self._slews: list[SlewPlan] = []
        self._R_cam0 = self.R_cam_from_body_pointing(
            math.radians(options.start_azimuth_deg),
            math.radians(options.start_elevation_deg),
            roll_rad=math.radians(options.start_roll_deg),
        )
        self._sun: tuple[int, F64] | None = None
        self._horizon_table: F64 | None = None

    # ---- the sky ---------------------------------------------------------------------------

    @property
    def catalog(self) -> StarCatalog:
        """The Hipparcos catalogue (loaded on first use)."""
        if self._catalog is None:
            self._catalog = load_hipparcos(self._cache_dir)
        return self._catalog

    def sun_dir_body(self, t_ns: int) -> F64:
        """(3,) unit vector towards the Sun, body frame, at ``t_ns`` (ephemeris, recomputed
        every ``sun_update_s``)."""
        with self._lock:
            cached = self._sun
        if cached is not None and abs(t_ns - cached[0]) <= self.options.sun_update_s * 1e9:
            return cached[1].copy()
        sun = sun_direction_body(int(t_ns), self.body)
        with self._lock:
            self._sun = (int(t_ns), sun)
        return sun.copy()

    def sun_azimuth_elevation_rad(self, t_ns: int) -> tuple[float, float]:
        """The Sun's (azimuth, elevation) at the observer (ENU, radial up), radians."""
        az, el = azimuth_elevation_enu(self.observer.R_enu_from_body @ self.sun_dir_body(t_ns))
        return float(az) % (2.0 * math.pi), float(el)

    def R_body_from_icrs(self, t_ns: int) -> F64:
        """(3, 3) the body frame from ICRS at ``t_ns`` (`core.stars.frames.R_body_from_icrs`)."""
        return R_body_from_icrs(int(t_ns), self.body)

    # ---- the horizon -----------------------------------------------------------------------

    def horizon_elevation_rad(self, azimuth_rad: float) -> float:
        """The horizon's elevation (rad, radial up) at one azimuth, by the sweep; 0 where the
        DEM holds no horizon there (logged)."""
        prof = horizon_profile(
            self.terrain, self.observer, np.array([float(azimuth_rad)]), HorizonOptions()
        )
        if not prof.ok[0]:
            log.warning(
                "no horizon found at azimuth %.2f deg (DEM coverage ends?); using elevation 0",
                math.degrees(azimuth_rad),
            )
            return 0.0
        return float(prof.elevation_rad[0])

    def max_horizon_elevation_rad(self, azimuth_rad: ArrayLike) -> F64:
        """An upper bound of the horizon's elevation (rad) at each azimuth (any shape): the
        larger of the two cached 360 deg samples around it (``horizon_step_deg`` apart), plus
        their difference, so a crest between samples is not missed by much."""
        table = self._table()
        n = table.size
        step = 2.0 * math.pi / n
        x = np.mod(np.asarray(azimuth_rad, dtype=np.float64), 2.0 * math.pi) / step
        i0 = np.floor(x).astype(np.int64) % n
        i1 = (i0 + 1) % n
        a, b = table[i0], table[i1]
        out: F64 = np.maximum(a, b) + np.abs(a - b)
        return out

    def _table(self) -> F64:
        with self._lock:
            table = self._horizon_table
        if table is None:
            n = max(8, round(360.0 / self.options.horizon_step_deg))
            az = np.arange(n) * (2.0 * math.pi / n)
            prof = horizon_profile(self.terrain, self.observer, az, HorizonOptions())
            # Where the DEM holds no horizon, assume a generous one (render the terrain path).
            table = np.where(prof.ok, prof.elevation_rad, math.radians(5.0))
            with self._lock:
                self._horizon_table = table
        return table

    # ---- attitude --------------------------------------------------------------------------

    def R_cam_from_body_pointing(
        self, azimuth_rad: float, elevation_rad: float, *, roll_rad: float = 0.0
    ) -> F64:
        """(3, 3) the camera attitude with its boresight at (azimuth, elevation) at the
        observer (ENU, radial up) and ``roll_rad`` about it."""
        out: F64 = R_cam_from_enu(azimuth_rad, elevation_rad, roll_rad) @ (
            self.observer.R_enu_from_body
        )
        return out

    @property
    def slews(self) -> tuple[SlewPlan, ...]:
        with self._lock:
            return tuple(self._slews)

    def slew_to(
        self,
        azimuth_rad: float,
        elevation_rad: float | None = None,
        *,
        start_ns: int | None = None,
        duration_s: float = 6.0,
        roll_rad: float = 0.0,
    ) -> SlewPlan:
        """Schedule the user's smooth rotation to boresight (azimuth, elevation), radians
        (ENU, radial up); ``elevation_rad`` None aims at the horizon at that azimuth.

        ``start_ns`` (default: the clock's now) must not be in the past nor before the end of
        the last scheduled slew; ``duration_s`` > 0. Returns the plan (its ``end_ns`` is when
        the device is still again)."""
        if not (math.isfinite(duration_s) and duration_s > 0.0):
            raise ValueError(f"duration_s must be finite and > 0, got {duration_s!r}")
        now = self.clock.now_ns()
        t0 = now if start_ns is None else int(start_ns)
        if t0 < now:
            raise ValueError(
                f"slew_to(start_ns={t0}) is {(now - t0) * 1e-9:.3f} s in the past (the clock "
                f"reads {now}): the IMU may have delivered those samples already; start it now "
                "or later"
            )
        az = float(azimuth_rad)
        el = self.horizon_elevation_rad(az) if elevation_rad is None else float(elevation_rad)
        R_end = self.R_cam_from_body_pointing(az, el, roll_rad=roll_rad)
        with self._lock:
            if self._slews and t0 < self._slews[-1].end_ns:
                last = self._slews[-1]
                raise ValueError(
                    f"a slew is scheduled until {last.end_ns} ns; start this one at or after "
                    f"it (start_ns >= {last.end_ns}), or wait for it to end"
                )
            R_start = self._slews[-1].R_cam_from_body_end if self._slews else self._R_cam0
            R_imu0 = self.R_imu_from_cam @ R_start
            R_imu1 = self.R_imu_from_cam @ R_end
            phi = _so3_log(R_imu0 @ R_imu1.T)  # R_imu0_from_imu1
            angle = float(np.linalg.norm(phi))
            axis = phi / angle if angle > 1e-12 else np.array([0.0, 0.0, 1.0])
            trajectory = SlewTrajectory(
                axis1=(float(axis[0]), float(axis[1]), float(axis[2])),
                angle1_rad=angle,
                axis2=(0.0, 0.0, 1.0),
                angle2_rad=0.0,
                duration_s=float(duration_s),
                start_s=0.0,
            )
            plan = SlewPlan(
                start_ns=t0,
                duration_s=float(duration_s),
                azimuth_rad=az,
                elevation_rad=el,
                angle_rad=angle,
                axis_imu0=axis,
                R_cam_from_body_end=R_end,
                trajectory=trajectory,
                R_imu_from_body_start=R_imu0,
            )
            self._slews.append(plan)
        log.info(
            "sim user: slew of %.1f deg to azimuth %.1f deg, elevation %.2f deg from %d ns over "
            "%.1f s",
            math.degrees(angle),
            math.degrees(az),
            math.degrees(el),
            t0,
            duration_s,
        )
        return plan

    def _locate(self, t_ns: NDArray[np.int64]) -> tuple[NDArray[np.int64], tuple[SlewPlan, ...]]:
        """Per time, the index of the last slew started at or before it (-1: none)."""
        slews = self.slews
        starts = np.array([s.start_ns for s in slews], dtype=np.int64)
        idx = np.searchsorted(starts, t_ns, side="right").astype(np.int64) - 1
        return idx, slews

    def R_imu_from_body_many(self, t_ns: ArrayLike) -> F64:
        """(N, 3, 3) the IMU attitude at the times ``t_ns`` (N,) int64 UTC ns."""
        t = np.atleast_1d(np.asarray(t_ns, dtype=np.int64))
        idx, slews = self._locate(t)
        out = np.empty((t.size, 3, 3))
        out[:] = self.R_imu_from_cam @ self._R_cam0
        for k in np.unique(idx[idx >= 0]):
            s = slews[int(k)]
            m = idx == k
            tau = (t[m] - s.start_ns) * 1e-9
            R_imu0_from_imu = s.trajectory.R_imu0_from_imu_many(tau)
            out[m] = np.einsum("nji,jk->nik", R_imu0_from_imu, s.R_imu_from_body_start)
        return out

    def R_cam_from_body(self, t_ns: int) -> F64:
        """(3, 3) the camera attitude at ``t_ns``."""
        out: F64 = self.R_imu_from_cam.T @ self.R_imu_from_body_many(np.array([t_ns]))[0]
        return out

    def omega_imu_rad_s(self, t_ns: ArrayLike) -> F64:
        """(N, 3) rad/s the true gyro rates (the IMU frame's rotation rate, IMU axes) at the
        times ``t_ns`` (N,) int64 UTC ns."""
        t = np.atleast_1d(np.asarray(t_ns, dtype=np.int64))
        idx, slews = self._locate(t)
        w = np.zeros((t.size, 3))
        for k in np.unique(idx[idx >= 0]):
            s = slews[int(k)]
            m = idx == k
            w[m] = s.trajectory.omega_imu((t[m] - s.start_ns) * 1e-9)
        if self.options.gyro_senses_body_rotation:
            spin_body = np.array([0.0, 0.0, BODY_RATE_RAD_S.get(self.body, 0.0)])
            w += np.einsum("nij,j->ni", self.R_imu_from_body_many(t), spin_body)
        return w

    def specific_force_imu_m_s2(self, t_ns: ArrayLike) -> F64:
        """(N, 3) m/s^2 what the accelerometer reads at rest: ``+g`` along the local up."""
        up_body = self.observer.R_enu_from_body[2]
        out: F64 = np.einsum("nij,j->ni", self.R_imu_from_body_many(t_ns), up_body)
        return out * self.gravity_m_s2

    def is_moving(self, t_ns: int) -> bool:
        """True while a slew is under way at ``t_ns``."""
        return any(s.start_ns <= t_ns < s.end_ns for s in self.slews)

    # ---- truth -----------------------------------------------------------------------------

    def truth(self, t_ns: int) -> WorldTruth:
        """Position and attitude at ``t_ns`` (see `WorldTruth`)."""
        R = self.R_cam_from_body(int(t_ns))
        az, el = azimuth_elevation_enu(self.observer.R_enu_from_body @ R[2])
        lat, lon, h = body_to_geodetic(self.observer.p_body, self.terrain.body)
        return WorldTruth(
            t_ns=int(t_ns),
            lat_deg=math.degrees(float(lat)),
            lon_deg=math.degrees(float(lon)),
            height_m=float(h),
            p_body_m=self.observer.p_body.copy(),
            R_cam_from_body=R,
            q_cam_from_body=quat_from_matrix(R),
            azimuth_deg=math.degrees(float(az)) % 360.0,
            elevation_deg=math.degrees(float(el)),
            moving=self.is_moving(int(t_ns)),
        )

    def truth_json(self, *, star_t_ns: int, horizon_t_ns: int) -> dict[str, Any]:
        """The capture bundle's ``truth.json`` (the fields `sim.scenario` writes, plus the
        truth at both images): for a bundle written from the sim backends."""
        sun = self.sun_dir_body(horizon_t_ns)
        sun_az, sun_el = self.sun_azimuth_elevation_rad(horizon_t_ns)
        star, horizon = self.truth(star_t_ns), self.truth(horizon_t_ns)
        return {
            "lat_deg": self.lat_deg,
            "lon_deg": self.lon_deg,
            "height_m": self.observer.height_m,
            "p_body_m": self.observer.p_body.tolist(),
            "R_cam_from_body_star": star.R_cam_from_body.tolist(),
            "R_cam_from_body_horizon": horizon.R_cam_from_body.tolist(),
            "sun_dir_body": sun.tolist(),
            "sun_elevation_deg": math.degrees(sun_el),
            "sun_azimuth_deg": math.degrees(sun_az),
            "star": star.to_json(),
            "horizon": horizon.to_json(),
            "source": "appliance sim backends",
        }
