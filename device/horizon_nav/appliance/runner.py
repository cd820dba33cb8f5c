"""The capture runner: executes the state machine's effects on the devices and feeds what
happened back as events.

One loop (`poll`) takes button presses, Zenoh commands and, while slewing, the live attitude
from the gyro; `capture` runs one press to its end (the demo and the tests). Effects run in
the loop's thread: an exposure or a solve blocks it, while the `ImuRecorder` thread keeps
draining the IMU. A GNSS receiver (Earth field tests), when there is one, is read in the loop;
the fixes around each press go into the bundle's gnss.json (the truth for `field-report`).
Every press is stored as a capture bundle before it is solved, so a solve that fails (or a
process that dies) loses nothing: ``horizon-nav locate`` can redo it.
"""

from __future__ import annotations

import dataclasses
import logging
import math
import time
from collections import deque
from collections.abc import Callable
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any, Protocol

import numpy as np
from numpy.typing import NDArray

from horizon_nav import __version__
from horizon_nav.appliance.capture import CaptureOptions, CaptureState, Phase, step
from horizon_nav.appliance.capture.exposure import frame_stats
from horizon_nav.appliance.capture.guidance import boresight_pointing
from horizon_nav.appliance.capture.machine import warming_state
from horizon_nav.appliance.capture.model import (
    ACTIVE,
    Announce,
    BeginSlew,
    Cancel,
    CaptureError,
    Effect,
    Event,
    Expose,
    FrameCaptured,
    Guide,
    ImuDropout,
    ImuFault,
    Indicate,
    InternalError,
    Press,
    SaveBundle,
    SlewUpdate,
    Solve,
    Solved,
    SolveStars,
    StarsSolved,
    StorageError,
    Tick,
)
from horizon_nav.appliance.hal.base import (
    BatteryMonitor,
    Button,
    Camera,
    Clock,
    Frame,
    Gnss,
    GnssFix,
    HalError,
    Imu,
    Indicator,
)
from horizon_nav.appliance.health import CameraHealth
from horizon_nav.appliance.imu_recorder import ImuRecorder
from horizon_nav.appliance.press_calibration import refined_calibration, store_refined
from horizon_nav.appliance.retry_guidance import (
    guide_next_press,
    headings_away_from_sun,
    sun_at,
)
from horizon_nav.appliance.storage import BundleStore
from horizon_nav.appliance.time_quality import TimeQuality
from horizon_nav.appliance.warmup import Progress, WarmUpOptions, WarmUpReport
from horizon_nav.appliance.warmup import warm_up as warm_up_kernels
from horizon_nav.core.bundle import BundleError, BundleInfo, Exposure, Prior, read_bundle
from horizon_nav.core.bundle import write_result as save_result
from horizon_nav.core.camera import CameraModel
from horizon_nav.core.dem.terrain import Terrain
from horizon_nav.core.ekf import EkfInputError, NavigationEkf
from horizon_nav.core.frames import R_enu_from_body_radial, body_to_geodetic, geodetic_to_body
from horizon_nav.core.horizon.predict import HorizonOptions, horizon_profile, observer_at
from horizon_nav.core.imu import SlewFailed, integrate_gyro
from horizon_nav.core.imu.calibration import ImuCalibration
from horizon_nav.core.integrity import filter_takes
from horizon_nav.core.locate_bundle import BundlePrior, locate_bundle, shared_error_from_json
from horizon_nav.core.planning.far_view import retry_heading
from horizon_nav.core.press_errors import near_horizon_limit_m
from horizon_nav.core.raytrace import terrain_heights
from horizon_nav.core.stars import StarAttitude, load_star_database, solve_star_attitude
from horizon_nav.core.stars.frames import R_body_from_icrs
from horizon_nav.core.stars.solve import StarFailure

log = logging.getLogger(__name__)
F64 = NDArray[np.float64]
S = 1_000_000_000
STILL_WINDOW_S = 2.0  # IMU kept before the star exposure (gyro bias)
GNSS_BEFORE_S = 3.0  # GNSS fixes kept from this long before the star exposure
GNSS_AFTER_S = 1.5  # and waited for after the horizon image (a 1 Hz fix, its latency)
GNSS_POLL_S = 0.2  # the receiver buffers; no need to read it every loop turn
GNSS_KEEP = 600  # fixes kept between presses (10 min at 1 Hz)
MANUAL_STEP_S = 0.01  # device time per loop turn on a manual clock
# The press stage each effect belongs to (what an INTERNAL_ERROR message names).
_STAGE = {"Expose": "the exposure", "SolveStars": "the star solve", "BeginSlew": "the slew",
          "Guide": "the slew guidance", "SaveBundle": "storing the capture",
          "Solve": "the position solve", "Announce": "the state report",
          "Indicate": "the indicator"}  # fmt: skip


@dataclass
class Devices:
    camera: Camera
    imu: Imu
    clock: Clock
    button: Button | None = None
    indicator: Indicator | None = None
    gnss: Gnss | None = None  # truth for Earth field tests ([gnss] backend)
    battery: BatteryMonitor | None = None  # [battery] backend
    time_quality: TimeQualitySource | None = None  # the clock's UTC quality (Health, presses)


class TimeQualitySource(Protocol):
    def read(self) -> TimeQuality: ...


@dataclass
class GnssStatus:
    """The receiver as the runner sees it: ``backend`` (None: no receiver), ``fixes``
    received, ``errors`` (reads that raised), ``last_error``, ``last_fix`` and the device
    clock when it arrived (``last_fix_received_ns``)."""

    backend: str | None = None
    fixes: int = 0
    errors: int = 0
    last_error: str | None = None
    last_fix: GnssFix | None = None
    last_fix_received_ns: int | None = None


@dataclass(frozen=True)
class RunnerSetup:
    """What the runner needs besides the devices: the terrain around the site, the camera
    model and mounting, the prior, where stars' databases are cached, the config snapshot
    stored in each bundle; ``sim_user`` (sim mode): called with the target azimuth when the
    slew starts, to move the simulated user; ``truth`` (sim mode): truth.json for a capture
    from (star t_ns, horizon t_ns)."""

    terrain: Terrain
    camera_model: CameraModel
    R_imu_from_cam: F64
    device_id: str
    prior: BundlePrior
    star_cache_dir: Path
    solver: str = "tdlt"
    config_snapshot: dict[str, Any] = field(default_factory=dict)
    imu_sensor: str = "imu"
    sim_user: Callable[[float], None] | None = None
    # sim mode: points the simulated user at (azimuth, elevation, roll), radians, and returns
    # once there (a calibration's orientations)
    sim_point: Callable[[float, float, float], None] | None = None
    truth: Callable[[int, int], dict[str, Any]] | None = None
    options: CaptureOptions = CaptureOptions()
    advise_heading: bool = False  # suggest the best heading from the prior (core.planning)
    # where the IMU calibration in ``config_snapshot`` came from (Health says it): its file,
    # or "simulated sky session"; "" without one
    imu_calibration_source: str = ""
    # each ok press's accepted IMU refinement becomes the next press's calibration (off where
    # the presses replay one recording: it would count one press's data again and again)
    refine_imu_calibration: bool = True


@dataclass
class CaptureRecord:
    """What one press left: the states it went through, the bundle and the result."""

    states: list[CaptureState] = field(default_factory=list)
    state_t_ns: list[int] = field(default_factory=list)  # device clock at each announcement
    bundle: Path | None = None
    result: dict[str, Any] | None = None


Publisher = Callable[
    [str, Any], None
]  # (kind, payload) -> None; see `horizon_nav.appliance.service`


class CaptureRunner:
    def __init__(self, devices: Devices, setup: RunnerSetup, store: BundleStore,
                 *, publish: Publisher | None = None, imu_thread: bool = True) -> None:  # fmt: skip
        """``imu_thread``: drain the IMU in a thread (the device); False: in `poll` and
        while waiting, on the device clock (a manual sim clock: the same press at any load)."""
        self.dev = devices
        self.setup = setup
        self.store = store
        self.publish = publish or (lambda kind, payload: None)
        self.state = CaptureState(since_ns=devices.clock.now_ns())
        self.events: deque[Event] = deque()
        self.frames: dict[str, Frame] = {}
        self.record = CaptureRecord()
        self.prior = setup.prior
        self.ekf = NavigationEkf()
        self.recorder = ImuRecorder(devices.imu, now_ns=devices.clock.monotonic_ns)
        self._imu_inline = not imu_thread
        if imu_thread:
            self.recorder.start()
        self._R_cam0: F64 | None = None
        self._last_tick = 0
        self._db: Any = None
        self._horizon_el: F64 | None = None  # the slew guidance's horizon (warm_up)
        self.camera_health = CameraHealth()
        self.internal_errors = 0  # exceptions caught at the supervision boundary
        self.imu_self_test: Any = None  # the SelfTestResult at service start (None: not run)
        self._advice_cache: dict[tuple[float, float, int], tuple[float, float] | None] = {}
        self._retry_az: float | None = None  # after an ambiguous fix or a near-horizon fault
        self._faced_deg: float | None = None  # the boresight's azimuth at the last slew update
        # (device clock when read, fix): the window is chosen on the device's clock, so a
        # device clock that disagrees with GNSS time (no RTC, no network) still finds the fixes.
        self._gnss_fixes: deque[tuple[int, GnssFix]] = deque(maxlen=GNSS_KEEP)
        self._gnss_next_poll = 0
        self.presses_refused: str | None = None  # why presses are refused (a shutdown)
        self.gnss_status = GnssStatus(
            backend=None if devices.gnss is None
            else str(getattr(devices.gnss, "name", type(devices.gnss).__name__))
        )  # fmt: skip

    # -- set-up ------------------------------------------------------------------------------

    def _horizon_table(self) -> F64:
        """The horizon's elevation every degree of azimuth at the prior (slew guidance)."""
        p = self._prior_position()
        obs = observer_at(self.setup.terrain, p)
        prof = horizon_profile(self.setup.terrain, obs, np.radians(np.arange(360.0)),
                               HorizonOptions(method="sweep"))  # fmt: skip
        out: F64 = np.where(prof.ok, prof.elevation_rad, 0.0)
        return out

    def _prior_position(self) -> F64:
        lat, lon = math.radians(self.prior.lat_deg), math.radians(self.prior.lon_deg)
        g, _ = terrain_heights(self.setup.terrain, np.array([lat]), np.array([lon]))
        if not math.isfinite(float(g[0])):
            raise BundleError(f"the prior {self.prior.lat_deg}, {self.prior.lon_deg} is outside "
                              "the DEM: set solver.prior_lat_deg/lon_deg inside it")  # fmt: skip
        out: F64 = geodetic_to_body(lat, lon, float(g[0]) + 1.7, self.setup.terrain.body)
        return out

    def warm_up(self, progress: Progress | None = None,
                options: WarmUpOptions | None = None) -> WarmUpReport:  # fmt: skip
        """Everything a press needs, now rather than in the first press: every compiled
        kernel (the sim renderer too in sim mode), the star database, the slew guidance's
        horizon at the prior. ``progress(step, steps, what)`` follows it."""
        report = progress or (lambda k, n, what: None)
        opts = options or WarmUpOptions(sim=self.setup.sim_user is not None)
        kernels = warm_up_kernels(opts, progress=lambda k, n, what: report(k, n + 2, what))
        n = len(kernels.steps) + (len(kernels.steps) if kernels.compiled else 0)
        report(n, n + 2, "loading the star database")
        self.load_star_database()
        report(n + 1, n + 2, "predicting the horizon around the prior (slew guidance)")
        self._horizon_el = self._horizon_table()
        report(n + 2, n + 2, "ready")
        return kernels

    def load_star_database(self) -> None:
        self._db = load_star_database(self.setup.camera_model, self.setup.star_cache_dir)

    def star_database(self) -> Any:
        """The star pattern database (loaded now if the warm-up has not)."""
        if self._db is None:
            self.load_star_database()
        return self._db

    def prior_body(self) -> F64:
        """The prior position on the terrain (body frame, eye height above the DEM)."""
        return self._prior_position()

    def start_over(self) -> None:
        """The next press starts as the first did: no heading asked for, the set-up's prior.
        A replay loop presses one recording again and again; it cannot turn where the last
        press's guidance (after an ambiguous fix, say) asks."""
        self._retry_az = None
        self.prior = self.setup.prior

    def use_imu_calibration(self, cal: ImuCalibration, source: str = "") -> None:
        """Every later press uses this sky calibration of the IMU (a new calibration on the
        device): its camera mount, and in the bundle's config snapshot its gyro and
        accelerometer terms, which the solve applies to the samples."""
        snapshot = {**self.setup.config_snapshot, "imu_calibration": cal.to_json()}
        self.setup = dataclasses.replace(self.setup, R_imu_from_cam=cal.R_imu_from_cam,
                                         config_snapshot=snapshot,
                                         imu_calibration_source=source)  # fmt: skip

    def begin_warming(self) -> None:
        """Enter WARMING (the service does, until its start-up thread reports done)."""
        self.state = warming_state(self.dev.clock.now_ns())
        self._run(Announce(self.state))

    def fail_internal(self, stage: str, exc: BaseException) -> None:
        """An exception outside any effect (the loop's boundary): the press in progress
        fails with INTERNAL_ERROR; the events it left queued are dropped with it."""
        self.internal_errors += 1
        self.events.clear()
        if self.state.phase in ACTIVE and self.state.capture_id is not None:
            ev = InternalError(self.state.capture_id, stage, f"{type(exc).__name__}: {exc}")
            self.state, effects = step(self.state, ev, self.dev.clock.now_ns(),
                                       self.setup.options)  # fmt: skip
            for eff in effects:
                self._run(eff)

    # -- shutdown (appliance.power) ------------------------------------------------------------

    def capture_active(self) -> bool:
        return self.state.phase in ACTIVE

    def refuse_presses(self, reason: str) -> None:
        """No new press from now on; the screen and the indicator say why."""
        self.presses_refused = reason
        self._say(reason)

    def stop_capture(self, reason: str) -> None:
        """Stop the press in progress (CANCELLED, with ``reason`` as its message)."""
        if self.capture_active():
            self.handle(Cancel(reason=reason))

    def _say(self, message: str) -> None:
        """The current state with this message, announced, and the error pattern shown."""
        if self.state.phase not in ACTIVE:
            self.state = dataclasses.replace(self.state, message=message)
            self._run(Announce(self.state))
        self._run(Indicate("error"))

    def _warn_time_quality(self) -> None:
        """Log a warning when the clock's UTC is poor: the star-to-body frame turns with it."""
        if self.dev.time_quality is None:
            return
        try:
            q = self.dev.time_quality.read()
        except Exception as exc:  # a warning must never stop a press
            log.warning("time quality: %s", exc)
            return
        if q.poor():
            body = self.setup.terrain.body.name.lower()
            err = q.attitude_error_arcsec(body) if body in ("earth", "moon") else None
            impact = (f"up to {err:.0f} arcsec of attitude about the spin axis" if err is not None
                      else "an attitude error that cannot be bounded")  # fmt: skip
            log.warning("the clock's UTC is poor (%s, %s): %s; give the device GNSS or "
                        "network time", q.source.value, q.detail, impact)  # fmt: skip

    def close(self) -> None:
        self.recorder.stop()
        if self.dev.gnss is not None:
            try:
                self.dev.gnss.close()
            except Exception as exc:  # closing must not hide the caller's error
                log.warning("gnss: close: %s", exc)

    # -- the loop ----------------------------------------------------------------------------

    def handle(self, event: Event) -> None:
        """Step the machine with one event and run its effects (which may queue events). A
        press while presses are refused (a shutdown under way) is dropped and said again."""
        if isinstance(event, Press):
            if self.presses_refused is not None:
                log.warning("press ignored: %s", self.presses_refused)
                self._say(self.presses_refused)
                return
            self._warn_time_quality()
        now = self.dev.clock.now_ns()
        self.state, effects = step(self.state, event, now, self.setup.options)
        for eff in effects:
            self._run(eff)

    def poll(self, extra: list[Event] | None = None) -> None:
        """One loop turn: queued events, the button, the slew, the timeouts."""
        if self._imu_inline:
            self.recorder.poll_once()
        for ev in extra or []:
            self.events.append(ev)
        if self.dev.button is not None:
            try:
                for b in self.dev.button.poll(0.0):
                    self.events.append(Press() if b.kind == "press" else
                                       Cancel() if b.kind == "long_press" else Tick())  # fmt: skip
            except HalError as exc:
                log.warning("button: %s", exc)
        self._poll_gnss()
        self._check_imu()
        if self.state.phase is Phase.SLEW:
            turned = self._slew_update()
            if turned is not None:
                self.events.append(turned)
        now = self.dev.clock.now_ns()
        if now - self._last_tick > S // 2:
            self._last_tick = now
            self.events.append(Tick())
        while self.events:
            self.handle(self.events.popleft())

    def capture(self, *, timeout_s: float = 120.0, press: Press | None = None) -> CaptureRecord:
        """Press and run until the capture ends in FIX or FAILED (or ``timeout_s`` of wall
        time pass). On a manual clock (a sim clock with ``speed`` None) each turn steps the
        device time by ``MANUAL_STEP_S`` instead of sleeping: the press does not depend on
        the machine's load."""
        self.record = CaptureRecord()
        self.poll([press or Press()])
        end = time.monotonic() + timeout_s
        manual = getattr(self.dev.clock, "speed", 1.0) is None
        while self.state.phase not in (Phase.FIX, Phase.FAILED) and time.monotonic() < end:
            if manual:
                self.dev.clock.advance(MANUAL_STEP_S)  # type: ignore[attr-defined]
            else:
                time.sleep(0.01)
            self.poll()
        return self.record

    def _check_imu(self) -> None:
        """A press in progress fails with IMU_FAULT when the recorder reports a fault, and as
        an IMU dropout when the samples stopped coming."""
        if self.state.phase not in ACTIVE or self.state.capture_id is None:
            return
        fault = self.recorder.fault()
        if fault is not None:
            self.events.append(ImuFault(self.state.capture_id, fault))
        elif (stall := self.recorder.stall()) is not None:
            self.events.append(ImuDropout(self.state.capture_id, stall))

    # -- GNSS --------------------------------------------------------------------------------

    def _poll_gnss(self, *, force: bool = False) -> None:
        """Take the fixes the receiver decoded since the last read (it never blocks). Any error
        is logged and counted: GNSS is truth for the field test, never a reason to fail."""
        gnss = self.dev.gnss
        if gnss is None:
            return
        now_mono = self.dev.clock.monotonic_ns()
        if not force and now_mono < self._gnss_next_poll:
            return
        self._gnss_next_poll = now_mono + int(GNSS_POLL_S * S)
        st = self.gnss_status
        try:
            fixes = list(gnss.read())
        except Exception as exc:  # any backend failure: the capture goes on without truth
            st.errors += 1
            message = f"{type(exc).__name__}: {exc}"
            if message != st.last_error:  # once per distinct error, not every poll
                log.warning("gnss %s: %s (captures continue without GNSS truth)",
                            st.backend, message)  # fmt: skip
            st.last_error = message
            return
        if not fixes:
            return
        received = self.dev.clock.now_ns()
        for fix in fixes:
            self._gnss_fixes.append((received, fix))
        st.fixes += len(fixes)
        st.last_fix, st.last_fix_received_ns = fixes[-1], received
        if st.last_error is not None:
            log.info("gnss %s: receiving again", st.backend)
            st.last_error = None

    def _gnss_json(self, t_from_ns: int, t_to_ns: int) -> dict[str, Any] | None:
        """gnss.json for the fixes that arrived within [t_from_ns, t_to_ns] (device clock)."""
        if self.dev.gnss is None:
            return None
        fixes = [{**dataclasses.asdict(f), "received_t_ns": r}
                 for r, f in self._gnss_fixes if t_from_ns <= r <= t_to_ns]  # fmt: skip
        for f in fixes:
            if not math.isfinite(f["hdop"]):
                f["hdop"] = None  # the receiver left it empty
        return {"receiver": self.gnss_status.backend or "gnss", "fixes": fixes}

    # -- effects -----------------------------------------------------------------------------

    def _run(self, eff: Effect) -> None:
        """Run one effect behind the supervision boundary: an exception no stage expected
        fails the press with INTERNAL_ERROR (traceback in the log; what was stored stays
        stored), and the device goes on serving."""
        try:
            self._run_effect(eff)
        except Exception as exc:  # the boundary: anything a stage did not handle
            stage = type(eff).__name__
            log.exception("internal error in %s of %s", stage, self.state.capture_id or "-")
            self.internal_errors += 1
            cid = getattr(eff, "capture_id", None) or self.state.capture_id
            if cid is not None and not isinstance(eff, Announce | Indicate | Guide):
                # Reporting (state, indicator, guidance) failing never fails a capture.
                self.events.append(InternalError(cid, _STAGE.get(stage, stage),
                                                 f"{type(exc).__name__}: {exc}"))  # fmt: skip

    def _run_effect(self, eff: Effect) -> None:
        if isinstance(eff, Announce):
            self.record.states.append(eff.state)
            self.record.state_t_ns.append(self.dev.clock.now_ns())
            self.publish("state", eff.state)
        elif isinstance(eff, Indicate):
            if self.dev.indicator is not None:
                try:
                    self.dev.indicator.show(eff.pattern)
                except HalError as exc:
                    log.warning("indicator: %s", exc)
        elif isinstance(eff, Expose):
            self._expose(eff)
        elif isinstance(eff, SolveStars):
            self._solve_stars(eff.capture_id)
        elif isinstance(eff, BeginSlew):
            if self.setup.sim_user is not None:
                self.setup.sim_user(eff.azimuth_rad)
        elif isinstance(eff, Guide):
            self.publish("guide", eff)
        elif isinstance(eff, SaveBundle):
            self._save(eff.capture_id)
        elif isinstance(eff, Solve):
            self._solve(eff.capture_id)

    def _expose(self, eff: Expose) -> None:
        try:
            frame = self.dev.camera.capture(exposure_s=eff.exposure_s, gain=eff.gain)
            stats = frame_stats(frame.image, saturated_dn=frame.saturated_dn)
        except (HalError, ValueError) as exc:
            self.camera_health.failed(str(exc), self.dev.clock.now_ns())
            self.events.append(CaptureError(eff.capture_id, str(exc)))
            return
        self.camera_health.ok(self.dev.clock.now_ns())
        self.frames[eff.kind] = frame
        self.publish(f"image/{eff.kind}", frame)
        self.events.append(FrameCaptured(eff.capture_id, eff.kind, stats))

    def _solve_stars(self, capture_id: str) -> None:
        frame = self.frames["star"]
        if self._db is None:
            self.load_star_database()
        att = solve_star_attitude(frame.image, self.setup.camera_model, self._db)
        if not isinstance(att, StarAttitude):
            too_few = att.failure in (StarFailure.NO_STARS, StarFailure.TOO_FEW_STARS)
            self.events.append(StarsSolved(capture_id, False, reason=att.reason,
                                           too_few_stars=too_few))  # fmt: skip
            return
        body = self.setup.terrain.body.name.lower()
        self._R_cam0 = att.R_cam_from_icrs @ R_body_from_icrs(frame.t_ns, body).T
        pointing = boresight_pointing(self._R_cam0, R_enu_from_body_radial(self._prior_position()))
        best = self._advice(frame.t_ns)
        self.events.append(StarsSolved(
            capture_id, True, n_matched=att.n_matched, pointing_azimuth_rad=pointing.azimuth_rad,
            suggested_azimuth_rad=None if best is None else math.radians(best[0]),
            suggested_sigma_m=None if best is None else best[1]))  # fmt: skip

    def _advice(self, t_ns: int) -> tuple[float, float] | None:
        """(azimuth deg, sigma m) of the heading with the best predicted fix at the prior,
        among those not facing the Sun (a sunward view shows the slopes' shadowed sides), whose
        crests the Sun lights, and far enough for the map (`core.planning.far_view`, the rule
        the integrity benchmark's ``--heading advised`` measures); cached per prior and hour.
        None when the advisor cannot say (logged)."""
        if self._retry_az is not None:  # the last press asked for another heading
            return (self._retry_az, self.prior.sigma_m)
        if not self.setup.advise_heading:
            return None
        key = (round(self.prior.lat_deg, 4), round(self.prior.lon_deg, 4), t_ns // (3600 * S))
        if key in self._advice_cache:
            return self._advice_cache[key]
        out = None
        try:
            terrain, lat, lon = self.setup.terrain, self.prior.lat_deg, self.prior.lon_deg
            here = self._prior_position()
            candidates = headings_away_from_sun(terrain, here, t_ns)
            stated = (self.setup.config_snapshot.get("solver") or {}).get("map_sigma_m")
            h = retry_heading(terrain, lat_deg=lat, lon_deg=lon, camera=self.setup.camera_model,
                              min_range_m=near_horizon_limit_m(terrain, lat, lon,
                                                               map_sigma_m=stated),
                              azimuths_deg=candidates,
                              sun_dir_body=sun_at(terrain, here, t_ns))  # fmt: skip
            if h.azimuth_deg is not None:
                out = (h.azimuth_deg, h.sigma_horizontal_m)
        except (ValueError, BundleError) as exc:  # DEM coverage, a degenerate site
            log.warning("heading advisor: %s (the guidance keeps the stars' azimuth)", exc)
        self._advice_cache[key] = out
        return out

    def _slew_update(self) -> Event | None:
        cid = self.state.capture_id
        if cid is None or self._R_cam0 is None or "star" not in self.frames:
            return None
        t_star = self.frames["star"].t_ns
        samples = self.recorder.window(t_star - int(2 * STILL_WINDOW_S * S),
                                       self.dev.clock.now_ns())  # fmt: skip
        if samples is None or int(samples.t_ns[-1]) <= t_star:
            return None
        slew = integrate_gyro(samples, t_star, int(samples.t_ns[-1]))
        if isinstance(slew, SlewFailed):
            if "dropout" in slew.reason.lower():
                return ImuDropout(cid, slew.reason)
            return None
        R_ic = self.setup.R_imu_from_cam
        R_now = R_ic.T @ slew.R_imu0_from_imu1.T @ R_ic @ self._R_cam0
        pointing = boresight_pointing(R_now, R_enu_from_body_radial(self._prior_position()))
        self._faced_deg = math.degrees(pointing.azimuth_rad) % 360.0
        rate = float(np.linalg.norm(samples.gyro_rad_s[-1]))
        k = round(math.degrees(pointing.azimuth_rad)) % 360
        if self._horizon_el is None:  # not warmed up (a test, a library user)
            self._horizon_el = self._horizon_table()
        return SlewUpdate(cid, pointing.azimuth_rad, pointing.elevation_rad, rate,
                          horizon_elevation_rad=float(self._horizon_el[k]),
                          roll_rad=pointing.roll_rad)  # fmt: skip

    def _save(self, capture_id: str) -> None:
        star, horizon = self.frames["star"], self.frames["horizon"]
        # The IMU until a little after the horizon image (the recorder lags by one poll).
        deadline = time.monotonic() + 1.0
        while time.monotonic() < deadline:
            if self._imu_inline:
                self.recorder.poll_once()
            h = self.recorder.health()
            if h.latest_t_ns is not None and h.latest_t_ns > horizon.t_ns + S // 10:
                break
            self.dev.clock.sleep(0.02)  # device time: a manual sim clock moves on
        if self.dev.gnss is not None:
            self._wait_gnss_after(horizon.t_ns)
        imu = self.recorder.window(star.t_ns - int(STILL_WINDOW_S * S), horizon.t_ns + S // 5)
        if imu is None:
            self.events.append(StorageError(capture_id, "no IMU samples were recorded"))
            return
        info = BundleInfo(
            bundle_id=capture_id, device_id=self.setup.device_id, software_version=__version__,
            created_t_ns=horizon.t_ns, body=self.setup.terrain.body.name.lower(),
            camera=self.setup.camera_model, R_imu_from_cam=self.setup.R_imu_from_cam,
            star=Exposure("star.png", star.t_ns, star.exposure_s, star.gain),
            horizon=Exposure("horizon.png", horizon.t_ns, horizon.exposure_s, horizon.gain),
            imu_file="imu.csv", imu_sensor=self.setup.imu_sensor,
            prior=Prior(self.prior.lat_deg, self.prior.lon_deg, None, self.prior.sigma_m),
            config=self.setup.config_snapshot,
        )  # fmt: skip
        truth = self.setup.truth(star.t_ns, horizon.t_ns) if self.setup.truth else None
        gnss = self._gnss_json(star.t_ns - int(GNSS_BEFORE_S * S), self.dev.clock.now_ns())
        try:
            self.record.bundle = self.store.save(info, star=star.image, horizon=horizon.image,
                                                 imu=imu, truth=truth, gnss=gnss)  # fmt: skip
        except BundleError as exc:
            self.events.append(StorageError(capture_id, str(exc)))

    def _wait_gnss_after(self, horizon_t_ns: int) -> None:
        """Read the receiver until a fix arrives after the horizon image, for at most
        ``GNSS_AFTER_S`` of device time (a silent receiver costs that once per press)."""
        clock = self.dev.clock
        end = clock.monotonic_ns() + int(GNSS_AFTER_S * S)
        wall_end = time.monotonic() + 2.0 * GNSS_AFTER_S  # a manual sim clock may not move
        while True:
            self._poll_gnss(force=True)
            if self._gnss_fixes:
                received, last = self._gnss_fixes[-1]
                if received > horizon_t_ns and last.t_ns >= horizon_t_ns:
                    return
            if clock.monotonic_ns() >= end or time.monotonic() >= wall_end:
                return
            clock.sleep(0.05)

    def _solve(self, capture_id: str) -> None:
        if self.record.bundle is None:
            return  # the save failed: a StorageError is queued
        t0 = time.perf_counter()
        try:
            bundle = read_bundle(self.record.bundle)
        except BundleError as exc:
            self.events.append(Solved(capture_id, {"ok": False, "reason": f"solve: {exc}"}))
            return
        try:
            result = locate_bundle(
                bundle, self.setup.terrain, star_cache_dir=self.setup.star_cache_dir,
                prior=self.prior, solver=self.setup.solver,  # type: ignore[arg-type]
                timer=time.perf_counter,
            )  # fmt: skip
        except ValueError as exc:
            result = {"ok": False, "reason": f"solve: {exc}"}
        try:
            self._retry_az = guide_next_press(
                result,
                self.setup.terrain,
                self.setup.camera_model,
                bundle.info.horizon.t_ns,
                self._prior_position(),
                self._faced_deg,
            )
        except BundleError as exc:  # the prior outside the DEM: the press's reason says so
            log.warning("no guidance for the next press: %s", exc)
            self._retry_az = None
        result["elapsed_s"] = {**result.get("elapsed_s", {}), "wall": time.perf_counter() - t0}
        if bundle.truth is not None and result.get("ok"):
            result["truth_error_m"] = truth_error(bundle.truth, result)
        try:
            save_result(self.record.bundle, result)
        except BundleError as exc:
            log.warning("%s", exc)
        self.record.result = result
        if result.get("ok"):
            self._filter(bundle.info.horizon.t_ns, result)
            self._keep_refined_calibration(result)
        self.publish("fix", (bundle.info.bundle_id, result, bundle.info.horizon.t_ns))
        if result.get("horizon_points") is not None:
            points = (bundle.info.bundle_id, bundle.info.horizon.t_ns, result["horizon_points"])
            self.publish("horizon/points", points)
        self.events.append(Solved(capture_id, result))

    def _keep_refined_calibration(self, result: dict[str, Any]) -> None:
        """The press's accepted IMU refinement is the next press's calibration
        (`appliance.press_calibration`)."""
        cal = refined_calibration(result) if self.setup.refine_imu_calibration else None
        if cal is None:
            return
        source = self.setup.imu_calibration_source
        self.use_imu_calibration(cal, source)
        problem = store_refined(cal, source)
        if problem:
            log.warning("%s", problem)

    def _filter(self, t_ns: int, result: dict[str, Any]) -> None:
        """The EKF update; the next press starts from the filter's position. An ambiguous fix
        (several places match the horizon) is not one Gaussian measurement: it is held from
        the filter, and the next press searches a prior wide enough for all its hypotheses."""
        integrity = result.get("integrity") or {}
        if not filter_takes(integrity.get("status")):
            log.info("ambiguous fix held from the filter: %s", integrity.get("reason"))
            hpl = float(integrity.get("hpl_m") or 0.0)
            sigma = max(hpl / 2.0, self.prior.sigma_m if self.prior else 0.0, 50.0)
            self.prior = BundlePrior(float(result["lat_deg"]), float(result["lon_deg"]), sigma)
            return
        p = np.asarray(result["position_body_m"], dtype=np.float64)
        C_enu = np.asarray(result["covariance_enu_m2"], dtype=np.float64)
        R = R_enu_from_body_radial(p)
        C = R.T @ C_enu @ R
        try:
            shared = shared_error_from_json(result)
            if not self.ekf.initialized or t_ns < self.ekf.state.t_ns:
                self.ekf.initialize(t_ns, p, 0.5 * (C + C.T), shared=shared)
                outcome = None
            else:
                outcome = self.ekf.update_position(t_ns, p, 0.5 * (C + C.T), shared)
        except (EkfInputError, ValueError) as exc:
            log.warning("filter refused the fix: %s", exc)
            return
        s = self.ekf.state
        lat, lon, _h = body_to_geodetic(s.position_body_m, self.setup.terrain.body)
        sigma = math.sqrt(max(float(np.trace((R @ s.P[:3, :3] @ R.T)[:2, :2])), 1.0))
        self.prior = BundlePrior(math.degrees(float(lat)), math.degrees(float(lon)),
                                 max(sigma * 3.0, 50.0))  # fmt: skip
        self.publish("track", (s, outcome))


def truth_error(truth: dict[str, Any], result: dict[str, Any]) -> dict[str, Any]:
    """Horizontal and vertical error of a fix against the simulated truth (ENU at the truth),
    and the true position (for the ground station's truth marker)."""
    p_true = np.asarray(truth["p_body_m"], dtype=np.float64)
    e = R_enu_from_body_radial(p_true) @ (np.asarray(result["position_body_m"]) - p_true)
    return {"horizontal": float(math.hypot(e[0], e[1])), "vertical": float(e[2]),
            "p_body_m": p_true.tolist()}  # fmt: skip
