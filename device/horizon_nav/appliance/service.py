"""The device service: the capture runner, its telemetry and its commands, in one loop.

`TelemetryPublisher` turns what the runner reports (states, frames, fixes, the track) into
`horizon_nav.v1` messages on Zenoh; `serve` runs the loop until stopped, taking button
presses and the ``cmd/locate``, ``cmd/cancel``, ``cmd/set_prior`` and ``cmd/calibrate``
commands (a sky calibration of the IMU: `calibration_desk`), and publishing health every few
seconds. A publication that fails is counted and logged: telemetry never
stops a capture.
"""

from __future__ import annotations

import logging
import math
import shutil
import threading
import time
from typing import Any

import numpy as np

from horizon_nav import __version__
from horizon_nav.appliance.calibration_desk import (
    CalibrationDesk,
    calibrating_state,
    calibration_message,
)
from horizon_nav.appliance.capture import CaptureState, Failure, Phase
from horizon_nav.appliance.capture.model import Cancel, Guide, Press
from horizon_nav.appliance.config import SCHEMA_VERSION, DeviceConfig
from horizon_nav.appliance.forwarders import ImuForwarder, LogForwarder
from horizon_nav.appliance.hal.clock_sim import SimClock
from horizon_nav.appliance.power import PowerGuard
from horizon_nav.appliance.runner import MANUAL_STEP_S, CaptureRunner
from horizon_nav.appliance.sd_notify import Notifier
from horizon_nav.appliance.sky_calibration_job import CalibrationPaths
from horizon_nav.appliance.startup import StartUp
from horizon_nav.appliance.telemetry import Telemetry
from horizon_nav.appliance.time_quality import TimeQuality, TimeSource
from horizon_nav.core.locate_bundle import BundlePrior
from horizon_nav.msgs import convert
from horizon_nav.msgs.errors import MalformedMessage
from horizon_nav.msgs.keys import Stream
from horizon_nav.msgs.v1 import messages_pb2 as pb

log = logging.getLogger(__name__)

PHASE = {
    Phase.WARMING: pb.CAPTURE_STATE_WARMING, Phase.IDLE: pb.CAPTURE_STATE_IDLE,
    Phase.STAR_EXPOSURE: pb.CAPTURE_STATE_STAR_EXPOSURE,
    Phase.STAR_SOLVE: pb.CAPTURE_STATE_STAR_SOLVE, Phase.SLEW: pb.CAPTURE_STATE_SLEW,
    Phase.HORIZON_EXPOSURE: pb.CAPTURE_STATE_HORIZON_EXPOSURE, Phase.SOLVE: pb.CAPTURE_STATE_SOLVE,
    Phase.FIX: pb.CAPTURE_STATE_FIX, Phase.FAILED: pb.CAPTURE_STATE_FAILED,
}  # fmt: skip
FAILURE = {
    None: pb.FAILURE_KIND_NONE, Failure.NO_STARS: pb.FAILURE_KIND_STARS,
    Failure.STAR_ID_FAILED: pb.FAILURE_KIND_STARS, Failure.IMU_DROPOUT: pb.FAILURE_KIND_SLEW,
    Failure.SLEW_TOO_FAST: pb.FAILURE_KIND_SLEW, Failure.NO_HORIZON: pb.FAILURE_KIND_HORIZON,
    Failure.SOLVER_REJECTED: pb.FAILURE_KIND_SOLVE, Failure.TIMEOUT: pb.FAILURE_KIND_TIMEOUT,
    Failure.CANCELLED: pb.FAILURE_KIND_CANCELLED, Failure.CAMERA_ERROR: pb.FAILURE_KIND_CAMERA,
    Failure.STORAGE_ERROR: pb.FAILURE_KIND_STORAGE, Failure.IMU_FAULT: pb.FAILURE_KIND_IMU,
    Failure.INTERNAL_ERROR: pb.FAILURE_KIND_INTERNAL,
}  # fmt: skip


# Typical seconds each phase still takes after it starts (the press-to-fix budget on the
# device: star ID 0.1 s, a slew of 5-10 s, the solve 0.3 s on a Cortex-A72): "time left".
_TYPICAL_S = {Phase.STAR_EXPOSURE: 0.0, Phase.STAR_SOLVE: 0.3, Phase.SLEW: 8.0,
              Phase.HORIZON_EXPOSURE: 0.0, Phase.SOLVE: 1.0}  # fmt: skip
_ORDER = (Phase.STAR_EXPOSURE, Phase.STAR_SOLVE, Phase.SLEW, Phase.HORIZON_EXPOSURE, Phase.SOLVE)


def remaining_s(s: CaptureState, now_ns: int) -> float | None:
    """Seconds until the fix, estimated from the phase (None outside a capture)."""
    if s.phase not in _ORDER:
        return None
    i = _ORDER.index(s.phase)
    left = sum(_TYPICAL_S[p] for p in _ORDER[i:])
    if s.exposure_s is not None and s.phase is Phase.STAR_EXPOSURE:
        left += s.exposure_s + 0.02  # and the horizon's, short
    elif s.exposure_s is not None and s.phase is Phase.HORIZON_EXPOSURE:
        left += s.exposure_s
    elapsed = max(0.0, (now_ns - s.since_ns) * 1e-9)
    return max(left - min(elapsed, _TYPICAL_S[s.phase]), 0.1)


def state_message(s: CaptureState, header: pb.Header, request_id: str = "",
                  guide: Guide | None = None) -> pb.State:  # fmt: skip
    msg = pb.State(header=header, state=PHASE[s.phase], message=s.message, since_t_ns=s.since_ns,
                   attempt=s.attempt, bundle_id=s.capture_id or "", request_id=request_id,
                   failure=FAILURE[s.failure])  # fmt: skip
    if s.phase in (Phase.STAR_EXPOSURE, Phase.HORIZON_EXPOSURE) and s.exposure_s is not None:
        msg.exposure.exposure_s = s.exposure_s
        msg.exposure.gain = s.gain or 1.0
        msg.exposure.start_t_ns = s.since_ns
    if s.stars_matched is not None:
        msg.stars_matched = s.stars_matched
    if s.phase is Phase.WARMING:
        w = s.warm_up
        msg.warm_up.step, msg.warm_up.steps = (0, 1) if w is None else (w.step, w.steps)
        msg.warm_up.what = "starting" if w is None else w.what
        msg.warm_up.press_queued = s.queued_press is not None
    left = remaining_s(s, header.t_ns)
    if left is not None:
        msg.remaining_s = left
    if s.phase is Phase.SLEW and guide is not None and s.target_azimuth_rad is not None:
        msg.guidance.delta_azimuth_deg = math.degrees(guide.delta_azimuth_rad)
        msg.guidance.delta_elevation_deg = math.degrees(guide.delta_elevation_rad)
        msg.guidance.too_fast = guide.too_fast
        msg.guidance.target_azimuth_deg = math.degrees(s.target_azimuth_rad) % 360.0
        msg.guidance.azimuth_deg = math.degrees(guide.azimuth_rad) % 360.0
        msg.guidance.elevation_deg = math.degrees(guide.elevation_rad)
        msg.guidance.roll_deg = math.degrees(guide.roll_rad)
    return msg


class TelemetryPublisher:
    """The runner's ``publish`` callback: (kind, payload) -> a message on its stream."""

    def __init__(self, telemetry: Telemetry | None, device_id: str, clock: Any, body: Any) -> None:
        self.telemetry = telemetry
        self.device_id = device_id
        self.clock = clock
        self.body = body
        self.seq = 0
        self.errors = 0
        self.request_id = ""
        self.fixes_ok = 0
        self.fixes_failed = 0
        self.accepted = 0
        self.rejected = 0
        self.guide: Guide | None = None
        self._last_guide_s = 0.0
        self._state: CaptureState | None = None

    def header(self) -> pb.Header:
        self.seq += 1
        return convert.make_header(self.device_id, self.seq, self.clock.now_ns())

    def __call__(self, kind: str, payload: Any) -> None:
        if self.telemetry is None:
            return
        try:
            stream, msg = self._message(kind, payload)
        except (MalformedMessage, ValueError, KeyError) as exc:
            self.errors += 1
            log.warning("telemetry: cannot publish %s: %s", kind, exc)
            return
        if msg is None:
            return
        try:
            self.telemetry.publish(stream, msg)
        except Exception as exc:  # the link (router gone, session closing): captures go on
            self.errors += 1
            log.warning("telemetry: publishing %s failed: %s", kind, exc)

    def _message(self, kind: str, payload: Any) -> tuple[Stream, Any]:
        if kind == "guide":
            # Guidance rides on the state: republished at most 5 times a second.
            self.guide = payload
            if self._state is None or time.monotonic() - self._last_guide_s < 0.2:
                return Stream.STATE, None
            self._last_guide_s = time.monotonic()
            payload, kind = self._state, "state"
        h = self.header()
        if kind == "calibration":
            return Stream.CALIBRATION, calibration_message(payload, h)
        if kind == "calibrating":
            progress, started_ns = payload
            return Stream.STATE, calibrating_state(progress, started_ns, h)
        if kind == "state":
            self._state = payload
            return Stream.STATE, state_message(payload, h, self.request_id, self.guide)
        if kind in ("image/star", "image/horizon"):
            k = pb.IMAGE_KIND_STAR if kind == "image/star" else pb.IMAGE_KIND_HORIZON
            stream = Stream.IMAGE_STAR if kind == "image/star" else Stream.IMAGE_HORIZON
            capture = (self._state.capture_id or "") if self._state is not None else ""
            return stream, convert.image_from_frame(payload, header=h, kind=k, bundle_id=capture,
                                                    thumbnail_max_px=256)  # fmt: skip
        if kind == "fix":
            bundle_id, result, t_ns = payload
            if result.get("ok"):
                self.fixes_ok += 1
            else:
                self.fixes_failed += 1
            return Stream.FIX, fix_message(result, h, t_ns=t_ns, bundle_id=bundle_id,
                                           request_id=self.request_id)  # fmt: skip
        if kind == "horizon/points":
            bundle_id, t_ns, hp = payload
            return Stream.HORIZON_POINTS, convert.horizon_points_from_arrays(
                hp["observed_uv_px"], header=h, t_ns=t_ns, bundle_id=bundle_id,
                sigma_px=hp.get("sigma_px"), uv_predicted_px=_nan_array(hp.get("predicted_uv_px")),
                residual_px=_nan_array(hp.get("residual_px")),
            )  # fmt: skip
        if kind == "track":
            state, outcome = payload
            if outcome is not None:
                self.accepted += int(outcome.accepted)
                self.rejected += int(not outcome.accepted)
            else:
                self.accepted += 1
            return Stream.TRACK, convert.track_from_filter_state(
                state, header=h, fixes_accepted=self.accepted, fixes_rejected=self.rejected,
                last=outcome, body=self.body,
            )  # fmt: skip
        return Stream.LOG, None


def fix_message(result: dict[str, Any], header: pb.Header, *, t_ns: int, bundle_id: str,
                request_id: str) -> pb.Fix:  # fmt: skip
    """The `Fix` of a locate result (with its ``integrity`` object when there is one). An
    integrity object that cannot be sent (a bug in computing it) is dropped with a warning:
    the fix goes out without it rather than not at all."""

    def build(r: dict[str, Any]) -> pb.Fix:
        return convert.fix_from_locate_result(r, header=header, t_ns=t_ns, bundle_id=bundle_id,
                                              request_id=request_id)  # fmt: skip

    try:
        return build(result)
    except (MalformedMessage, ValueError, KeyError, TypeError) as exc:
        if result.get("integrity") is None:
            raise
        log.warning("telemetry: the fix's integrity cannot be sent (%s); publishing %s without "
                    "it", exc, bundle_id)  # fmt: skip
        return build({k: v for k, v in result.items() if k != "integrity"})


def _nan_array(values: Any) -> Any:
    """JSON lists with None for missing values as float arrays with NaN (None stays None)."""
    return None if values is None else np.array(values, dtype=np.float64)


def health_message(runner: CaptureRunner, pub: TelemetryPublisher, started: float,
                   telemetry: Telemetry | None,
                   power: PowerGuard | None = None) -> pb.Health:  # fmt: skip
    h = pub.header()
    rec = runner.recorder.health()
    du = shutil.disk_usage(runner.store.root)
    msg = pb.Health(header=h, disk_free_bytes=du.free, disk_total_bytes=du.total,
                    uptime_s=time.monotonic() - started)  # fmt: skip
    cam_status, cam_detail = runner.camera_health.status()
    msg.camera.status = _STATUS[cam_status]
    msg.camera.detail = cam_detail
    msg.camera.errors = runner.camera_health.errors
    msg.camera.backend = type(runner.dev.camera).__name__
    msg.imu.status, msg.imu.detail = _imu_status(runner)
    msg.imu.backend = getattr(runner.dev.imu, "name", type(runner.dev.imu).__name__)
    msg.imu.errors = rec.read_errors
    msg.link.status = pb.DEVICE_STATUS_OK if telemetry is not None else pb.DEVICE_STATUS_ABSENT
    g = runner.gnss_status
    if g.backend is not None:
        age_ns = runner.dev.clock.now_ns() - (g.last_fix_received_ns or 0)
        fresh = g.last_fix_received_ns is not None and age_ns < 5_000_000_000
        msg.gnss.backend = g.backend
        msg.gnss.errors = g.errors
        msg.gnss.status = pb.DEVICE_STATUS_OK if fresh else pb.DEVICE_STATUS_DEGRADED
        if not fresh:
            msg.gnss.detail = (g.last_error or "no fix for 5 s: check the antenna's sky view"
                               " and the serial port")  # fmt: skip
    if power is not None:
        _battery(msg, power)
    if runner.dev.time_quality is not None:
        _time(msg, runner.dev.time_quality.read())
    _imu_calibration(msg.imu_calibration, runner)
    c = msg.counters
    c.malformed_received = telemetry.malformed if telemetry else 0
    c.commands_received = telemetry.commands_received if telemetry else 0
    if telemetry is not None:
        msg.link.peers = telemetry.peers()
        msg.link.detail = "no GUI or ground station connected" if not msg.link.peers else ""
    c.messages_published = telemetry.published if telemetry else 0
    c.publish_errors = pub.errors
    c.fixes_ok, c.fixes_failed = pub.fixes_ok, pub.fixes_failed
    c.captures = pub.fixes_ok + pub.fixes_failed
    return msg


def _battery(msg: pb.Health, power: PowerGuard) -> None:
    """The last reading's values (each only when read and plausible) and the monitor's
    health; the shutdown's reason once one is under way."""
    r = power.last
    m = msg.battery_monitor
    m.backend = getattr(power.monitor, "name", type(power.monitor).__name__)
    m.errors = power.errors
    if r is None:
        m.status, m.detail = pb.DEVICE_STATUS_DEGRADED, "no battery reading yet"
        return
    m.status, m.detail = _STATUS[r.status], r.detail
    b = msg.battery
    b.SetInParent()
    if r.charge_fraction is not None:
        b.charge_fraction = r.charge_fraction
    if r.voltage_v is not None:
        b.voltage_v = r.voltage_v
    if r.charging is not None:
        b.charging = r.charging
    if r.external_power is not None:
        b.external_power = r.external_power
    if power.shutdown_reason is not None:
        b.shutdown_reason = power.shutdown_reason


TIME_SOURCE = {TimeSource.UNKNOWN: pb.TIME_SOURCE_UNKNOWN, TimeSource.NONE: pb.TIME_SOURCE_NONE,
               TimeSource.RTC: pb.TIME_SOURCE_RTC, TimeSource.GNSS: pb.TIME_SOURCE_GNSS,
               TimeSource.GNSS_PPS: pb.TIME_SOURCE_GNSS_PPS,
               TimeSource.NETWORK: pb.TIME_SOURCE_NETWORK}  # fmt: skip


def _imu_calibration(out: pb.ImuCalibrationStatus, runner: CaptureRunner) -> None:
    """The calibration the presses use, from the runner's config snapshot (what each bundle
    stores), or calibrated false."""
    from horizon_nav.core.imu.calibration import CalibrationError, calibration_from_config

    out.SetInParent()
    try:
        cal = calibration_from_config(runner.setup.config_snapshot)
    except CalibrationError as exc:  # a bug in building the snapshot: say so, do not stop
        log.warning("health: the IMU calibration in use cannot be read: %s", exc)
        return
    if cal is None:
        return
    s = cal.summary()
    out.calibrated = True
    out.created_utc = cal.created_utc
    out.images = cal.n_images
    out.gyro_matrix_sigma_ppm_max = float(s["gyro_matrix_sigma_ppm_max"])
    out.mount_sigma_arcsec_max = float(max(s["mount_sigma_arcsec"]))
    out.source = runner.setup.imu_calibration_source


def _time(msg: pb.Health, q: TimeQuality) -> None:
    t = msg.time
    t.source = TIME_SOURCE[q.source]
    t.synchronized = q.synchronized
    t.detail = q.detail
    if q.uncertainty_s is not None:
        t.uncertainty_s = q.uncertainty_s


_STATUS = {"ok": pb.DEVICE_STATUS_OK, "degraded": pb.DEVICE_STATUS_DEGRADED,
           "fault": pb.DEVICE_STATUS_FAILED, "unknown": pb.DEVICE_STATUS_OK}  # fmt: skip
IMU_STALE_S = 1.0  # the newest sample older than this (device clock): the IMU is not live


def _imu_status(runner: CaptureRunner) -> tuple[pb.DeviceStatus, str]:
    """FAULT (recorder fault, or no sample for IMU_STALE_S), DEGRADED (reads failed since
    start), OK; and the detail for the screen."""
    rec = runner.recorder.health()
    fault = runner.recorder.fault() or runner.recorder.stall()
    if fault is not None:
        return pb.DEVICE_STATUS_FAILED, f"{fault}: check the IMU (horizon-nav device --self-test)"
    if rec.latest_t_ns is None:
        return pb.DEVICE_STATUS_DEGRADED, "no IMU sample yet"
    age_s = (runner.dev.clock.now_ns() - rec.latest_t_ns) * 1e-9
    if age_s > IMU_STALE_S:
        return pb.DEVICE_STATUS_FAILED, f"the last IMU sample is {age_s:.1f} s old"
    if rec.read_errors:
        return pb.DEVICE_STATUS_DEGRADED, (f"{rec.read_errors} reads failed since start "
                                           f"(last: {rec.last_error})")  # fmt: skip
    test = runner.imu_self_test
    if test is not None and not test.ok:
        return pb.DEVICE_STATUS_DEGRADED, (f"self-test at start failed: {test.reason} "
                                           "(horizon-nav device --self-test)")  # fmt: skip
    return pb.DEVICE_STATUS_OK, ""


def publish_config(telemetry: Telemetry, pub: TelemetryPublisher, config: DeviceConfig) -> None:
    msg = convert.config_from_toml(
        config.to_toml(), header=pub.header(), schema_version=SCHEMA_VERSION,
        software_version=__version__,
    )  # fmt: skip
    telemetry.publish(Stream.CONFIG, msg)


def handle_command(runner: CaptureRunner, pub: TelemetryPublisher, stream: Stream,
                   msg: Any, desk: CalibrationDesk | None = None) -> None:  # fmt: skip
    """A validated command from Zenoh, as an event of the runner (or a new prior, or a
    calibration for ``desk``). While a calibration runs, Cancel stops it and Locate waits."""
    if desk is not None and desk.active and stream in (Stream.CMD_LOCATE, Stream.CMD_CANCEL):
        if stream is Stream.CMD_CANCEL:
            desk.cancel("cancelled")
        else:
            log.warning("locate %s refused: a calibration is running (cancel it first)",
                        msg.request_id)  # fmt: skip
        return
    if stream is Stream.CMD_CALIBRATE:
        if desk is None:
            log.warning("calibrate %s refused: this service cannot calibrate", msg.request_id)
        else:
            desk.start(msg.request_id, msg.images)
    elif stream is Stream.CMD_LOCATE:
        pub.request_id = msg.request_id
        hint = msg.azimuth_hint_deg if msg.HasField("azimuth_hint_deg") else None
        runner.poll([Press(msg.request_id, None if hint is None else math.radians(hint))])
    elif stream is Stream.CMD_CANCEL:
        runner.poll([Cancel(msg.request_id or None)])
    elif stream is Stream.CMD_SET_PRIOR:
        prior = convert.bundle_prior_from_set_prior(msg)
        runner.prior = BundlePrior(prior.lat_deg, prior.lon_deg, prior.sigma_m)
        log.info("prior set to %.6f, %.6f (sigma %.0f m)", prior.lat_deg, prior.lon_deg,
                 prior.sigma_m)  # fmt: skip


def serve(
    runner: CaptureRunner,
    pub: TelemetryPublisher,
    telemetry: Telemetry | None,
    config: DeviceConfig,
    stop: threading.Event,
    *,
    health_every_s: float = 5.0,
    warm_up: bool = True,
    power: PowerGuard | None = None,
) -> None:
    """The loop, until ``stop`` is set. With ``warm_up`` the device first warms up in a
    thread (state WARMING, presses queued; systemd hears READY=1 when it is done). With
    ``power`` the battery is read every few seconds and a low battery ends the loop with a
    clean shutdown (`appliance.power`)."""
    started = time.monotonic()
    last_health = 0.0
    desk = CalibrationDesk(runner, CalibrationPaths.for_config(config.imu.calibration_file,
                                                               config.storage.root))  # fmt: skip
    if telemetry is not None:
        publish_config(telemetry, pub, config)
    notifier = Notifier()  # systemd's READY / WATCHDOG / STATUS; a no-op outside systemd
    startup = StartUp(runner).start() if warm_up else None
    if startup is None:
        notifier.ready(f"serving {config.device.id}")
    pub("state", runner.state)
    imu_fwd = ImuForwarder(runner.recorder, runner.setup.imu_sensor)
    # A manual sim clock (`horizon-nav demo --deterministic`) moves one step per turn once the
    # device is warm, so the press is the same at any machine load.
    clock = getattr(getattr(runner, "dev", None), "clock", None)  # a test's stand-in has none
    manual = clock if isinstance(clock, SimClock) and clock.speed is None else None
    logs = LogForwarder()
    logs.install()
    store = getattr(runner, "store", None)
    if store is not None and store.quarantined:  # an interrupted write at the last power-off
        log.warning("%s", store.quarantine_summary())  # also on Zenoh (log stream)
    if power is not None and telemetry is not None:
        power.on_shutdown = lambda _reason: _publish_health(runner, pub, started, telemetry,
                                                            power)  # fmt: skip
    try:
        while not stop.is_set():
            notifier.watchdog()
            events = []
            if startup is not None:
                events = startup.drain()
                _report_start_up(notifier, startup, runner, config.device.id)
                if startup.done:
                    startup = None
            if manual is not None and startup is None:
                manual.advance(MANUAL_STEP_S)
            _serve_once(runner, pub, telemetry, events, desk)
            if power is not None and _poll_power(power, runner):
                notifier.status(power.shutdown_reason or "powering off")
                stop.set()
            if telemetry is not None:
                _forward(telemetry, pub, imu_fwd, logs)
                if time.monotonic() - last_health >= health_every_s:
                    last_health = time.monotonic()
                    _publish_health(runner, pub, started, telemetry, power)
            stop.wait(0.01)
    finally:
        desk.cancel("the device service stopped")  # the session on disk stays, unsolved
        notifier.stopping()
        notifier.close()
        logs.uninstall()


def _report_start_up(notifier: Notifier, startup: StartUp, runner: CaptureRunner,
                     device_id: str) -> None:  # fmt: skip
    """systemd's STATUS while warming, READY=1 when done."""
    if startup.done:
        notifier.ready(f"serving {device_id}" + (f" (warm-up failed: {startup.error})"
                                                 if startup.error else ""))  # fmt: skip
    elif runner.state.warm_up is not None:
        w = runner.state.warm_up
        notifier.status(f"warming up {w.step}/{w.steps}: {w.what}")


def _serve_once(runner: CaptureRunner, pub: TelemetryPublisher, telemetry: Telemetry | None,
                events: list[Any], desk: CalibrationDesk | None = None) -> None:  # fmt: skip
    """Commands, then one runner turn (or the calibration's, while one runs), behind the
    loop's supervision boundary: whatever escapes fails the press in progress
    (INTERNAL_ERROR) and the loop goes on."""
    try:
        if telemetry is not None:
            while not telemetry.commands.empty():
                cmd = telemetry.commands.get_nowait()
                handle_command(runner, pub, cmd.stream, cmd.message, desk)
        if desk is not None and desk.active:
            desk.poll()
        else:
            runner.poll(events)
    except Exception as exc:  # the boundary: the service outlives any one press
        log.exception("internal error in the device loop")
        runner.fail_internal("the device loop", exc)


def _poll_power(power: PowerGuard, runner: CaptureRunner) -> bool:
    """The battery's turn, behind its own boundary: True once the power-off is requested."""
    try:
        return power.poll(time.monotonic(), runner)
    except Exception:  # the battery never takes the service down
        log.exception("battery: the power guard failed")
        return False


def _publish_health(runner: CaptureRunner, pub: TelemetryPublisher, started: float,
                    telemetry: Telemetry, power: PowerGuard | None = None) -> None:  # fmt: skip
    try:
        telemetry.publish(Stream.HEALTH, health_message(runner, pub, started, telemetry, power))
    except Exception as exc:  # a health report never stops the loop
        pub.errors += 1
        log.warning("health: %s", exc)


def _forward(telemetry: Telemetry, pub: TelemetryPublisher, imu_fwd: ImuForwarder,
             logs: LogForwarder) -> None:  # fmt: skip
    """The IMU batch when one is due, and the queued log records."""
    try:
        now = time.monotonic()
        if imu_fwd.due(now) and (batch := imu_fwd.batch(now, pub.header)) is not None:
            telemetry.publish(Stream.IMU, batch)
        for rec in logs.drain(pub.header):
            telemetry.publish(Stream.LOG, rec)
    except (MalformedMessage, OSError) as exc:
        pub.errors += 1
        log.debug("forwarding: %s", exc)
