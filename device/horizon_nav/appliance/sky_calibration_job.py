"""The IMU's sky calibration as the device service runs it (a ``cmd/calibrate`` command, the
GUI's Calibrate screen): one thread records the session with the device's own camera and the
IMU recorder that already drains the IMU, solves its star images and the calibration, stores
it, and hands it to the runner, so every later press uses it.

The user is told each orientation of the plan in turn (``POINT``); on the hardware they
point the camera there and press the button, in simulation the sim user slews. The device
waits for the gyro to say still and takes the star image (``HOLD``), then the next. After the
last one the stars are identified and the calibration solved (``SOLVING``); the result is
``DONE`` (stored, in use) or ``FAILED`` with the reason and what to do. Whatever fails, the
calibration in use stays, and the recorded session stays on disk for
``horizon-nav calibrate-imu --session DIR``.
"""

from __future__ import annotations

import dataclasses
import logging
import math
import shutil
import threading
import time
from collections.abc import Callable
from dataclasses import dataclass
from datetime import UTC, datetime
from enum import StrEnum
from pathlib import Path
from typing import TYPE_CHECKING, Any

import numpy as np

from horizon_nav.appliance.hal.base import HalError
from horizon_nav.appliance.imu_session_recorder import SessionAborted, SessionSite, record_session
from horizon_nav.core.imu.sky_session import (
    PlannedOrientation,
    SessionError,
    SkyImage,
    calibration_plan,
    read_session,
    sun_safe_offset_deg,
)

if TYPE_CHECKING:
    from horizon_nav.appliance.runner import CaptureRunner
    from horizon_nav.core.imu.calibration import ImuCalibration

log = logging.getLogger(__name__)
DEFAULT_IMAGES = 10
CALIBRATION_FILE_NAME = "imu_calibration.json"
SESSIONS_DIR_NAME = "calibration_sessions"


class CalPhase(StrEnum):
    POINT = "point"
    HOLD = "hold"
    SOLVING = "solving"
    DONE = "done"
    FAILED = "failed"


@dataclass(frozen=True)
class TakenImage:
    image: int  # from 1
    ok: bool
    failure: str = ""


@dataclass(frozen=True)
class CalibrationProgress:
    """One snapshot of a calibration: what the screen shows (stream "calibration")."""

    request_id: str
    phase: CalPhase
    images: int
    message: str
    since_ns: int
    image: int = 0  # the orientation being visited (POINT, HOLD), from 1
    target: PlannedOrientation | None = None
    taken: tuple[TakenImage, ...] = ()
    result: dict[str, Any] | None = None  # DONE: the stored calibration's figures

    @property
    def finished(self) -> bool:
        return self.phase in (CalPhase.DONE, CalPhase.FAILED)


@dataclass(frozen=True)
class CalibrationPaths:
    """Where the device keeps its calibration (``imu.calibration_file``, or
    ``imu_calibration.json`` beside the bundle store when the config names none) and its
    recorded sessions (the newest ``keep_sessions``)."""

    calibration_file: Path
    sessions_dir: Path
    keep_sessions: int = 5

    @classmethod
    def for_config(cls, calibration_file: str, storage_root: str) -> CalibrationPaths:
        home = Path(storage_root).parent
        file = Path(calibration_file) if calibration_file else home / CALIBRATION_FILE_NAME
        return cls(file, home / SESSIONS_DIR_NAME)


# (azimuth, elevation, roll) in radians -> returns once the simulated user points there.
SimPointer = Callable[[float, float, float], None]


@dataclass(frozen=True)
class JobOptions:
    images: int = DEFAULT_IMAGES
    point_timeout_s: float = 600.0  # no press for this long at one orientation: give up


class SkyCalibrationJob:
    """One calibration on its own thread. The service calls `press` for a button press
    (the user has pointed), `cancel`, and reads `progress`; nothing here touches Zenoh."""

    def __init__(self, runner: CaptureRunner, paths: CalibrationPaths, *, request_id: str = "",
                 options: JobOptions = JobOptions(),
                 sim_pointer: SimPointer | None = None) -> None:  # fmt: skip
        self.runner = runner
        self.paths = paths
        self.options = options
        self.request_id = request_id
        self.sim_pointer = sim_pointer
        self._pressed = threading.Event()
        self._cancelled: str | None = None
        self._thread: threading.Thread | None = None
        self._taken: list[TakenImage] = []
        self._plan: tuple[PlannedOrientation, ...] = ()
        self._site: SessionSite | None = None
        self.session_dir: Path | None = None
        self.progress = CalibrationProgress(
            request_id, CalPhase.POINT, options.images, "Planning the session", self._now()
        )

    # -- the service's side ----------------------------------------------------------------

    def start(self) -> SkyCalibrationJob:
        """Plan the session (clear of the Sun at the prior) and start recording it; a plan
        that cannot be made ends the job FAILED at once, with the reason."""
        try:
            self._site, sun_az, sun_el = self._site_and_sun()
            n = self.options.images
            self._plan = calibration_plan(n, sun_safe_offset_deg(n, sun_az, sun_el))
        except (SessionError, ValueError) as exc:  # BundleError: a prior outside the map
            self._fail(f"cannot plan the session: {exc}")
            return self
        o = self._plan[0]
        self._set(CalPhase.POINT, f"Image 1 of {n}: get ready to point at {o.pointing()}",
                  image=1, target=o)  # fmt: skip
        self._thread = threading.Thread(target=self._run, name="sky-calibration", daemon=True)
        self._thread.start()
        return self

    def press(self) -> None:
        """The user pressed the button: pointed where told."""
        self._pressed.set()

    def cancel(self, reason: str = "cancelled") -> None:
        self._cancelled = reason
        self._pressed.set()

    @property
    def done(self) -> bool:
        return self.progress.finished

    def join(self, timeout_s: float | None = None) -> None:
        if self._thread is not None:
            self._thread.join(timeout_s)

    # -- the thread ----------------------------------------------------------------------------

    def _now(self) -> int:
        return int(self.runner.dev.clock.now_ns())

    def _set(self, phase: CalPhase, message: str, **kw: Any) -> None:
        self.progress = CalibrationProgress(
            self.request_id, phase, self.options.images, message, self._now(),
            taken=tuple(self._taken), **kw,
        )  # fmt: skip
        log.info("calibration: %s: %s", phase.value, message)

    def _abort(self) -> str | None:
        return self._cancelled

    def _run(self) -> None:
        try:
            self._set(CalPhase.DONE, **self._calibrate())
        except SessionAborted as exc:
            self._fail(f"{exc}: the calibration in use stays; calibrate again when ready")
        except HalError as exc:
            self._fail(f"the device failed during the session ({exc}): check the camera and the "
                       "IMU (horizon-nav device --self-test), then calibrate again")  # fmt: skip
        except (OSError, SessionError) as exc:
            self._fail(f"{exc}; the calibration in use stays")
        except Exception as exc:  # the thread's boundary: the service outlives a bad session
            log.exception("calibration: internal error")
            self._fail(f"software error ({type(exc).__name__}: {exc}); see the log")

    def _fail(self, message: str) -> None:
        if self.session_dir is not None and (self.session_dir / "session.json").exists():
            message += f" (the session is kept in {self.session_dir})"
        self._set(CalPhase.FAILED, message)

    def _calibrate(self) -> dict[str, Any]:
        from horizon_nav.core.imu.session_stars import solve_session_stars
        from horizon_nav.core.imu.sky_calibration import SkyCalibration, calibrate_on_sky

        directory = self._record()
        self._set(CalPhase.SOLVING, "Identifying the stars in the images")
        session = solve_session_stars(read_session(directory), directory,
                                      database=self.runner.star_database(),
                                      progress=self._solving)  # fmt: skip
        self._taken = [dataclasses.replace(t, ok=False, failure=im.failure or "")
                       if t.ok and not im.ok else t
                       for t, im in zip(self._taken, session.images, strict=False)]  # fmt: skip
        if self._cancelled is not None:  # a cancel while solving: nothing is stored
            raise SessionAborted(self._cancelled)
        self._set(CalPhase.SOLVING, "Solving the calibration")
        created = datetime.now(UTC).isoformat(timespec="seconds")
        out = calibrate_on_sky(session, created_utc=created)
        if self._cancelled is not None:
            raise SessionAborted(self._cancelled)
        if not isinstance(out, SkyCalibration):
            left = "; ".join(out.dropped)
            raise SessionError(f"the session was rejected: {out.reason}"
                               + (f" (left out: {left})" if left else ""))  # fmt: skip
        self._store(out.calibration)
        self.runner.use_imu_calibration(out.calibration, str(self.paths.calibration_file))
        s = out.calibration.summary()
        result = {**s, "images_used": len(out.images_used), "stills_used": len(out.stills_used),
                  "calibration_file": str(self.paths.calibration_file),
                  "session_dir": str(directory)}  # fmt: skip
        mount = max(s["mount_sigma_arcsec"])
        return {"message": f"Calibrated from {len(out.images_used)} images: gyro to "
                f"{s['gyro_matrix_sigma_ppm_max']:.0f} ppm, mount to {mount:.0f}\" (1 sigma); "
                "every press uses it", "result": result}  # fmt: skip

    def _solving(self, done: int, todo: int) -> None:
        self._set(CalPhase.SOLVING, f"Identifying the stars: image {done} of {todo}")

    def _record(self) -> Path:
        from horizon_nav.appliance.hal.sim_world import R_IMU_FROM_CAM_DEFAULT

        r = self.runner
        assert self._site is not None, "start() plans the session"
        stamp = datetime.fromtimestamp(self._now() * 1e-9, UTC).strftime("%Y%m%dT%H%M%SZ")
        self.session_dir = _free_dir(self.paths.sessions_dir / stamp)
        return record_session(
            camera=r.dev.camera, imu=r.dev.imu, clock=r.dev.clock,
            camera_model=r.setup.camera_model, plan=self._plan, site=self._site,
            R_imu_from_cam_nominal=np.asarray(R_IMU_FROM_CAM_DEFAULT, dtype=np.float64),
            imu_sensor=r.setup.imu_sensor, out_dir=self.session_dir, point=self._point,
            say=lambda line: log.info("calibration: %s", line.strip()),
            recorder=r.recorder, on_image=self._taken_image, abort=self._abort,
        )  # fmt: skip

    def _site_and_sun(self) -> tuple[SessionSite, float, float]:
        """The site (the prior: gravity's direction needs only the latitude and longitude to
        well within the calibration's accuracy) and the Sun's azimuth and elevation there."""
        from horizon_nav.appliance.retry_guidance import sun_at
        from horizon_nav.core.frames import R_enu_from_body_radial
        from horizon_nav.core.raytrace import terrain_heights

        r = self.runner
        lat, lon = r.prior.lat_deg, r.prior.lon_deg
        g, _ = terrain_heights(r.setup.terrain, np.radians([lat]), np.radians([lon]))
        height = float(g[0]) if math.isfinite(float(g[0])) else 0.0
        p = r.prior_body()
        e, n, u = R_enu_from_body_radial(p) @ sun_at(r.setup.terrain, p, self._now())
        sun_az, sun_el = math.degrees(math.atan2(e, n)) % 360.0, math.degrees(math.asin(u))
        site = SessionSite(body=r.setup.terrain.body.name.lower(), lat_deg=lat, lon_deg=lon,
                           height_m=height)  # fmt: skip
        return site, sun_az, sun_el

    def _point(self, o: PlannedOrientation) -> None:
        """Tell the user where to point; return once they have (the button, or the sim)."""
        n = o.index + 1
        step = f"Image {n} of {self.options.images}"
        if self.sim_pointer is not None:
            self._set(CalPhase.POINT, f"{step}: turning to {o.pointing()}", image=n, target=o)
            self.sim_pointer(math.radians(o.azimuth_deg), math.radians(o.elevation_deg),
                             math.radians(o.roll_deg))  # fmt: skip
        else:
            self._pressed.clear()  # before asking: only a press that answers the question counts
            self._set(CalPhase.POINT, f"{step}: point at {o.pointing()}, hold still and press "
                      "the button", image=n, target=o)  # fmt: skip
            self._wait_for_press(n)
        if self._cancelled is not None:
            raise SessionAborted(self._cancelled)
        self._set(CalPhase.HOLD, f"{step}: hold still while the stars are exposed",
                  image=n, target=o)  # fmt: skip

    def _wait_for_press(self, n: int) -> None:
        """Until the button (or a cancel: checked every 0.2 s, so one that came between
        the question and the wait is seen), at most ``point_timeout_s``."""
        deadline = time.monotonic() + self.options.point_timeout_s
        while not self._pressed.wait(0.2) and self._cancelled is None:
            if time.monotonic() > deadline:
                raise SessionAborted(f"no press within {self.options.point_timeout_s:.0f} s "
                                     f"at image {n}")  # fmt: skip

    def _taken_image(self, o: PlannedOrientation, im: SkyImage) -> None:
        self._taken.append(TakenImage(o.index + 1, im.failure is None, im.failure or ""))

    def _store(self, cal: ImuCalibration) -> None:
        """Write the calibration over the old one (kept as ``*.previous.json``), then prune
        the oldest sessions."""
        path = self.paths.calibration_file
        path.parent.mkdir(parents=True, exist_ok=True)
        if path.exists():
            shutil.copy2(path, path.with_name(path.stem + ".previous.json"))
        cal.save(path)
        sessions = sorted(p for p in self.paths.sessions_dir.iterdir() if p.is_dir())
        for old in sessions[: max(0, len(sessions) - self.paths.keep_sessions)]:
            shutil.rmtree(old, ignore_errors=True)


def _free_dir(path: Path) -> Path:
    """``path``, or ``path-2``, ``path-3``... when it is taken (two sessions in one second)."""
    candidate, k = path, 1
    while candidate.exists():
        k += 1
        candidate = path.with_name(f"{path.name}-{k}")
    return candidate
