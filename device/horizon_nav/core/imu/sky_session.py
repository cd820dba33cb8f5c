"""An IMU calibration session on the sky: what was recorded, the pointing plan, the geometry.

A session is one power-on of the device: the user points it at ``N >= 6`` planned sky
orientations (`calibration_plan`), holds it still about 2 s at each while a star image is
taken, and slews 3-5 s between them; the IMU runs throughout. `core.imu.sky_calibration`
solves it.

On disk a session is a directory::

    session.json   the schema below
    imu.csv        the whole session's samples (`core.imu.io` bundle format)
    star_NN.png    optional: the star images (16-bit), solved by ``horizon-nav calibrate-imu``
                   when an image has no stored attitude (``camera`` names the camera file)

``session.json``: ``schema`` (`SESSION_SCHEMA`), ``body`` (``moon`` / ``earth``), ``site``
(``lat_deg``, ``lon_deg``, ``height_m``), ``gravity_m_s2`` (the specific force at rest: the
accelerometer's scale is calibrated against it), ``temperature_c`` (null: not recorded),
``imu_sensor``, ``R_imu_from_cam_nominal`` (3 x 3, the design mounting), ``camera`` (optional
camera file, relative to the directory), ``imu`` (the CSV's name), ``images``: one object per
star image in time order: ``t_ns`` (mid-exposure, UTC ns), ``still_start_ns``/``still_end_ns``
(the window the device was held still), ``R_cam_from_icrs`` (3 x 3) with
``covariance_rad2`` (3 x 3, camera axes) or null, ``image`` (file name or null), ``failure``
(why the star attitude failed, or null); ``truth`` (simulated sessions only: the planted
errors, for comparison; never read by the solver).

Frames: star attitudes are ICRS and gyros sense rotation relative to inertial space, so the
solver works in ICRS throughout. The local vertical at each image comes from the site and the
image time (`session_geometry`: `core.stars.frames.R_body_from_icrs`), as does the body's
rotation the gyros sense while the device stands still (the Earth's 15 deg/h).
"""

from __future__ import annotations

import itertools
import json
import math
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import numpy as np
from numpy.typing import ArrayLike, NDArray

from horizon_nav.core.bodies import body_by_name
from horizon_nav.core.frames import R_enu_from_body
from horizon_nav.core.imu.io import read_imu_csv, write_imu_csv
from horizon_nav.core.imu.samples import ImuDataError, ImuSamples

F64 = NDArray[np.float64]
SESSION_SCHEMA = "horizon-nav imu calibration session 1"
GRAVITY_M_S2 = {"moon": 1.62, "earth": 9.80665}
# The hold at each orientation and the slew between them (the plan's guidance).
HOLD_S = 2.0
SLEW_S = (3.0, 5.0)


class SessionError(ValueError):
    """A session that cannot be read or used (the message says what and what to do)."""


# --------------------------------------------------------------------------------------------
# The plan


@dataclass(frozen=True)
class PlannedOrientation:
    """One planned pointing: ``azimuth_deg`` (clockwise from north), ``elevation_deg`` (above
    the horizon) and ``roll_deg`` (about the boresight, clockwise as the camera sees it: the
    image turns counter-clockwise; `core.frames.R_cam_from_enu`)."""

    index: int
    azimuth_deg: float
    elevation_deg: float
    roll_deg: float

    def pointing(self) -> str:
        """Where to point, in words: "azimuth 335 deg, elevation 40 deg, camera level"."""
        roll = (
            "camera level"
            if abs(self.roll_deg) < 0.5
            else f"rolled {abs(self.roll_deg):.0f} deg "
            + ("clockwise" if self.roll_deg > 0 else "counter-clockwise")
        )
        return f"azimuth {self.azimuth_deg:.0f} deg, elevation {self.elevation_deg:.0f} deg, {roll}"

    def instruction(self) -> str:
        """One line of guidance for the user."""
        return f"image {self.index + 1:2d}: point at {self.pointing()}; hold still {HOLD_S:.0f} s"


_ELEVATIONS_DEG = (40.0, 75.0, 55.0, 30.0, 65.0)
_ROLLS_DEG = (0.0, 60.0, -45.0, 30.0, -60.0, 45.0, -30.0)
_AZIMUTH_STEP_DEG = 110.0


def calibration_plan(
    n_images: int = 10, azimuth_offset_deg: float = 0.0
) -> tuple[PlannedOrientation, ...]:
    """The orientations a session visits, in order (``n_images`` >= 6).

    Consecutive orientations differ in azimuth by 110 deg (a turn about the vertical), in
    elevation between 30 and 75 deg (a tilt about a horizontal axis) and in roll by 45-105 deg
    (a turn about the boresight), so every slew turns about a different axis, every gyro axis
    sees large rotations of both signs and the accelerometer sees gravity from many
    directions. Azimuths spread over the whole circle; elevations stay clear of the horizon
    (stars and no ground in the 30 deg field) and of the zenith.
    """
    if n_images < 6:
        raise SessionError(f"a calibration needs at least 6 orientations, asked for {n_images}")
    return tuple(
        PlannedOrientation(
            index=i,
            azimuth_deg=(i * _AZIMUTH_STEP_DEG + azimuth_offset_deg) % 360.0,
            elevation_deg=_ELEVATIONS_DEG[i % len(_ELEVATIONS_DEG)],
            roll_deg=_ROLLS_DEG[i % len(_ROLLS_DEG)],
        )
        for i in range(n_images)
    )


def _unit(az_deg: float, el_deg: float) -> F64:
    a, e = math.radians(az_deg), math.radians(el_deg)
    return np.array([math.sin(a) * math.cos(e), math.cos(a) * math.cos(e), math.sin(e)])


def sun_safe_offset_deg(
    n_images: int, sun_azimuth_deg: float, sun_elevation_deg: float, step_deg: float = 5.0
) -> float:
    """The plan's azimuth offset that keeps every pointing furthest from the Sun (its glare
    saturates a star image within ~20 deg of the boresight); 0 when the Sun is down."""
    if sun_elevation_deg < -5.0:
        return 0.0
    sun = _unit(sun_azimuth_deg, sun_elevation_deg)
    best, best_sep = 0.0, -1.0
    for off in np.arange(0.0, 360.0, step_deg):
        plan = calibration_plan(n_images, float(off))
        sep = min(math.acos(float(np.clip(_unit(o.azimuth_deg, o.elevation_deg) @ sun, -1, 1)))
                  for o in plan)  # fmt: skip
        if sep > best_sep:
            best, best_sep = float(off), sep
    return best


# --------------------------------------------------------------------------------------------
# The session


def _rotation(value: ArrayLike, name: str) -> F64:
    R = np.asarray(value, dtype=np.float64)
    if R.shape != (3, 3) or not np.all(np.isfinite(R)):
        raise SessionError(f"{name} must be a finite 3 x 3 matrix, got shape {R.shape}")
    if np.abs(R @ R.T - np.eye(3)).max() > 1e-6 or np.linalg.det(R) < 0:
        raise SessionError(f"{name} is not a rotation matrix")
    return R


@dataclass(frozen=True)
class SkyImage:
    """One star image of a session (module docstring: ``images``). ``R_cam_from_icrs`` None
    means no star attitude (``failure`` says why, or the image is still to be solved)."""

    t_ns: int
    still_start_ns: int
    still_end_ns: int
    R_cam_from_icrs: F64 | None = None
    covariance_rad2: F64 | None = None
    failure: str | None = None
    image_file: str | None = None

    def __post_init__(self) -> None:
        if not self.still_start_ns <= self.t_ns <= self.still_end_ns:
            raise SessionError(
                f"image at {self.t_ns} ns lies outside its still window "
                f"{self.still_start_ns}..{self.still_end_ns} ns"
            )
        if (self.R_cam_from_icrs is None) != (self.covariance_rad2 is None):
            raise SessionError("a star attitude needs its covariance (and the other way round)")
        if self.R_cam_from_icrs is not None:
            object.__setattr__(
                self, "R_cam_from_icrs", _rotation(self.R_cam_from_icrs, "R_cam_from_icrs")
            )
            C = np.asarray(self.covariance_rad2, dtype=np.float64)
            if C.shape != (3, 3) or not np.all(np.isfinite(C)):
                raise SessionError("covariance_rad2 must be a finite 3 x 3 matrix")
            C = 0.5 * (C + C.T)
            if np.linalg.eigvalsh(C).min() <= 0.0:
                raise SessionError("a star attitude covariance must be positive definite")
            object.__setattr__(self, "covariance_rad2", C)

    @property
    def ok(self) -> bool:
        return self.R_cam_from_icrs is not None


@dataclass(frozen=True)
class SkySession:
    """A recorded (or simulated) session: the star images in time order and the whole
    power-on's IMU samples, with where and when (module docstring)."""

    images: tuple[SkyImage, ...]
    imu: ImuSamples
    body: str
    lat_deg: float
    lon_deg: float
    height_m: float
    gravity_m_s2: float
    R_imu_from_cam_nominal: F64
    temperature_c: float | None
    imu_sensor: str
    camera_file: str | None = None
    truth: dict[str, Any] | None = field(default=None, compare=False)

    def __post_init__(self) -> None:
        body_by_name(self.body)
        object.__setattr__(
            self,
            "R_imu_from_cam_nominal",
            _rotation(self.R_imu_from_cam_nominal, "R_imu_from_cam_nominal"),
        )
        t = [im.t_ns for im in self.images]
        if any(b <= a for a, b in itertools.pairwise(t)):
            raise SessionError("the session's images are not in time order")
        if not (math.isfinite(self.gravity_m_s2) and self.gravity_m_s2 > 0.0):
            raise SessionError(f"gravity_m_s2 must be > 0, got {self.gravity_m_s2}")


@dataclass(frozen=True)
class SessionGeometry:
    """``up_icrs`` (N, 3): the local vertical (the direction of the specific force at rest) in
    ICRS at each image's time; ``body_rate_icrs_rad_s`` (3,): the body's rotation relative to
    inertial space (ICRS axes) over the session."""

    up_icrs: F64
    body_rate_icrs_rad_s: F64


def _up_body(body: str, lat_deg: float, lon_deg: float) -> F64:
    """The vertical in the body frame: the ellipsoid normal (geodetic up; radial on the Moon)."""
    out: F64 = R_enu_from_body(math.radians(lat_deg), math.radians(lon_deg))[2]
    return out


def body_rate_icrs(R_body_from_icrs_a: F64, R_body_from_icrs_b: F64, dt_s: float) -> F64:
    """The body's angular velocity (3,) rad/s in ICRS axes from its orientation at two
    instants ``dt_s`` apart (``exp([w dt]x) = R_b^T R_a``)."""
    from scipy.spatial.transform import Rotation

    M = np.asarray(R_body_from_icrs_b).T @ np.asarray(R_body_from_icrs_a)
    out: F64 = Rotation.from_matrix(M).as_rotvec() / dt_s
    return out


def session_geometry(session: SkySession) -> SessionGeometry:
    """The vertical at each image (ICRS) and the body's rotation (core.stars.frames)."""
    from horizon_nav.core.stars.frames import R_body_from_icrs

    up_b = _up_body(session.body, session.lat_deg, session.lon_deg)
    ups = []
    for im in session.images:
        ups.append(R_body_from_icrs(im.t_ns, session.body).T @ up_b)
    t0 = session.images[0].t_ns if session.images else int(session.imu.t_ns[0])
    step = 60_000_000_000
    w = body_rate_icrs(
        R_body_from_icrs(t0, session.body), R_body_from_icrs(t0 + step, session.body), 60.0
    )
    return SessionGeometry(np.array(ups, dtype=np.float64).reshape(-1, 3), w)


# --------------------------------------------------------------------------------------------
# Storage


def _image_json(im: SkyImage) -> dict[str, Any]:
    return {
        "t_ns": int(im.t_ns),
        "still_start_ns": int(im.still_start_ns),
        "still_end_ns": int(im.still_end_ns),
        "R_cam_from_icrs": None if im.R_cam_from_icrs is None else im.R_cam_from_icrs.tolist(),
        "covariance_rad2": None if im.covariance_rad2 is None else im.covariance_rad2.tolist(),
        "image": im.image_file,
        "failure": im.failure,
    }


def write_session(directory: Path, session: SkySession) -> Path:
    """Write ``session.json`` and ``imu.csv`` into ``directory`` (created); returns it."""
    d = Path(directory)
    d.mkdir(parents=True, exist_ok=True)
    write_imu_csv(d / "imu.csv", session.imu)
    doc = {
        "schema": SESSION_SCHEMA,
        "body": session.body,
        "site": {
            "lat_deg": session.lat_deg,
            "lon_deg": session.lon_deg,
            "height_m": session.height_m,
        },
        "gravity_m_s2": session.gravity_m_s2,
        "temperature_c": session.temperature_c,
        "imu_sensor": session.imu_sensor,
        "R_imu_from_cam_nominal": session.R_imu_from_cam_nominal.tolist(),
        "camera": session.camera_file,
        "imu": "imu.csv",
        "images": [_image_json(im) for im in session.images],
        "truth": session.truth,
    }
    tmp = d / ".session.json.tmp"
    tmp.write_text(json.dumps(doc, indent=1) + "\n")
    tmp.replace(d / "session.json")
    return d


def read_session(directory: Path) -> SkySession:
    """Read a session directory; every problem is a `SessionError` saying what to do."""
    d = Path(directory)
    path = d / "session.json"
    try:
        doc = json.loads(path.read_text())
    except FileNotFoundError:
        raise SessionError(
            f"{d}: no session.json there; record a session on the device or simulate one "
            "(horizon-nav calibrate-imu --sim --save-session DIR)"
        ) from None
    except (OSError, UnicodeDecodeError, json.JSONDecodeError) as exc:
        raise SessionError(f"{path}: unreadable ({exc})") from None
    if not isinstance(doc, dict) or doc.get("schema") != SESSION_SCHEMA:
        got = doc.get("schema") if isinstance(doc, dict) else None
        raise SessionError(f"{path}: schema {got!r}, expected {SESSION_SCHEMA!r}")
    try:
        imu = read_imu_csv(d / str(doc.get("imu", "imu.csv")))
    except ImuDataError as exc:
        raise SessionError(f"{d}: the session's IMU samples: {exc}") from None
    try:
        images = tuple(
            SkyImage(
                t_ns=int(e["t_ns"]),
                still_start_ns=int(e["still_start_ns"]),
                still_end_ns=int(e["still_end_ns"]),
                R_cam_from_icrs=None
                if e.get("R_cam_from_icrs") is None
                else np.asarray(e["R_cam_from_icrs"], dtype=np.float64),
                covariance_rad2=None
                if e.get("covariance_rad2") is None
                else np.asarray(e["covariance_rad2"], dtype=np.float64),
                failure=e.get("failure"),
                image_file=e.get("image"),
            )
            for e in doc["images"]
        )
        site = doc["site"]
        body = str(doc["body"])
        t = doc.get("temperature_c")
        return SkySession(
            images=images,
            imu=imu,
            body=body,
            lat_deg=float(site["lat_deg"]),
            lon_deg=float(site["lon_deg"]),
            height_m=float(site.get("height_m", 0.0)),
            gravity_m_s2=float(doc.get("gravity_m_s2", GRAVITY_M_S2.get(body, 1.62))),
            R_imu_from_cam_nominal=np.asarray(doc["R_imu_from_cam_nominal"], dtype=np.float64),
            temperature_c=None if t is None else float(t),
            imu_sensor=str(doc.get("imu_sensor", "unknown")),
            camera_file=doc.get("camera"),
            truth=doc.get("truth"),
        )
    except KeyError as exc:
        raise SessionError(f"{path}: missing {exc.args[0]!r}") from None
    except (TypeError, ValueError) as exc:
        raise SessionError(f"{path}: {exc}") from None
