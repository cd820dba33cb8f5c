"""The live bridge: every device's Zenoh streams into Rerun, as they arrive.

Subscribes to ``horizon_nav/*/**``; each sample is decoded by its key (`msgs.decode_sample`;
commands by their stream alone, as their header names the sender); a malformed one is
counted, logged as text and dropped, never fatal. Whenever the link comes up (at start, and
again after it dropped and Zenoh reconnected) it queries the devices' caches, so a bridge that
starts late, or lost the link for a while, shows the current state, fix and track at once.

Every entry is on two timelines: ``device_time`` (the message's header) and ``bridge_time``
(the ground's clock when it arrived), so a live session and its recording read the same.

Entities, per device (``devices/<id>/...``), in the local ENU frame anchored at the first
position seen (as in `recording`):

- ``fix`` (+ ``/ellipsoid``, 3 sigma; ``/hpl``, the protection level's circle, and
  ``/hypotheses`` of an ambiguous fix: `integrity_layer`), ``truth`` (simulated devices),
  ``track`` (the EKF);
- ``camera`` at the capture pose, ``camera/image`` its pinhole and horizon image (JPEG), with
  ``camera/image/observed`` and ``camera/image/predicted`` horizon points; the star image
  under ``star_images/<id>``;
- time series: ``sigma_horizontal_m``, ``hpl_m``, ``ekf_sigma_m``, ``stars_matched``,
  ``residual_rms_px``, ``imu/gyro_dps`` (thinned to ``imu_plot_hz``), ``guidance/*``,
  ``health/*``; ``log`` (states, failures, each fix's integrity at its level, log records)
  and ``config`` as text.

The map (``map/...``: `map_layer`), the alarms, events, commands and the EVA plan
(`supervision`) are drawn from the same messages. The bridge's own counters and link events
are under ``bridge/``.
"""

from __future__ import annotations

import logging
import math
import threading
import time
from collections.abc import Callable
from typing import Any

import numpy as np

from horizon_nav.core.dem.terrain import Terrain
from horizon_nav.ground.alarms import Limit
from horizon_nav.ground.integrity_layer import STATUS_COLOURS, hypotheses_enu, log_integrity
from horizon_nav.ground.map_layer import (
    camera_azimuth_deg,
    device_colour,
    log_fix_on_map,
    log_map_terrain,
    log_track_on_map,
    log_truth_on_map,
)
from horizon_nav.ground.scene import Origin, ellipsoid_axes, log_terrain
from horizon_nav.ground.supervision import Supervisor
from horizon_nav.ground.traverse import Traverse
from horizon_nav.msgs import convert
from horizon_nav.msgs.encoding import Received, decode, decode_sample
from horizon_nav.msgs.errors import MalformedMessage
from horizon_nav.msgs.keys import COMMAND_STREAMS, STREAM_MESSAGE, InvalidKey, Stream, parse_key
from horizon_nav.msgs.v1 import messages_pb2 as pb

log = logging.getLogger(__name__)

TerrainFor = Callable[[float, float], Terrain | None]
"""(lat_deg, lon_deg) -> the terrain around that site, or None (no DEM covers it)."""

LEVELS = {pb.LOG_LEVEL_DEBUG: "DEBUG", pb.LOG_LEVEL_INFO: "INFO", pb.LOG_LEVEL_WARNING: "WARN",
          pb.LOG_LEVEL_ERROR: "ERROR", pb.LOG_LEVEL_CRITICAL: "CRITICAL"}  # fmt: skip
FIX_GREEN, TRUTH_RED, OBSERVED, PREDICTED = (
    [40, 200, 80],
    [230, 60, 60],
    [255, 200, 0],
    [0, 190, 255],
)
TRACK_POINTS_KEPT = 5_000  # per device: 4 h of presses every 3 s
IMU_CHUNK_S = 2.0  # the IMU plot's samples go out in chunks of this much device time
COMMAND_NAMES = {Stream.CMD_LOCATE: "locate", Stream.CMD_CANCEL: "cancel",
                 Stream.CMD_SET_PRIOR: "set_prior", Stream.CMD_CALIBRATE: "calibrate"}  # fmt: skip


def _status(h: Any) -> str | None:
    """A DeviceHealth's status as the limits name it ("ok", "degraded", ...), None unset."""
    if h.status == pb.DEVICE_STATUS_UNSPECIFIED:
        return None
    return str(pb.DeviceStatus.Name(h.status)).removeprefix("DEVICE_STATUS_").lower()


class Bridge:
    """Logs decoded messages to ``rec`` (a `rerun.RecordingStream`). ``terrain_for``: loads
    the DEM around the first fix, drawn once as a static mesh and as the map's hillshade;
    ``plan``: the planner's sites; ``limits``: the alarm limits (None: the shipped ones);
    ``traverse``: the EVA plan; ``clock``: the ground's clock (UNIX s); ``window_s``: the
    plots' sliding window (None: all time)."""

    def __init__(self, rec: Any, *, terrain_for: TerrainFor | None = None,
                 plan: list[dict[str, Any]] | None = None, limits: list[Limit] | None = None,
                 traverse: Traverse | None = None, imu_plot_hz: float = 20.0,
                 clock: Callable[[], float] = time.time,
                 window_s: float | None = 1800.0) -> None:  # fmt: skip
        self.rec = rec
        self._plan = plan
        self.origin: Origin | None = None
        self.malformed = 0
        self.received = 0
        self.terrain_triangles = 0
        self._terrain_for = terrain_for
        self._imu_plot_hz = imu_plot_hz
        self._window_s = window_s
        self._clock = clock
        self._lock = threading.Lock()
        self._track: dict[str, list[Any]] = {}
        self._imu_buf: dict[str, list[tuple[Any, Any, float]]] = {}  # (t, gyro, ground clock)
        self._slow: dict[str, tuple[float, float]] = {}  # entity -> (last value, its time)
        self._calibration_step: dict[str, tuple[int, int, str]] = {}  # device -> last logged
        self._t = 0.0  # the message being drawn: its header time, s
        self._wall = 0.0  # and the ground's clock when it arrived
        self.devices: list[str] = []
        self.supervisor = Supervisor(self._rr, limits=limits, traverse=traverse)
        self._terrain: tuple[Terrain, float, float] | None = None  # and its site's lat, lon

    # -- input ---------------------------------------------------------------------------

    def on_sample(self, sample: Any) -> None:
        key = str(sample.key_expr)
        try:
            got = _decode(key, sample.payload.to_bytes(), sample.encoding)
        except MalformedMessage as exc:
            with self._lock:
                self.malformed += 1
                self.note(f"dropped a malformed sample on {key}: {exc}", "WARN")
            return
        with self._lock:
            self.received += 1
            try:
                self.log(got.device_id, got.stream, got.message)
            except (MalformedMessage, ValueError) as exc:  # a message we cannot draw
                self.malformed += 1
                self.note(f"cannot draw {key}: {type(exc).__name__}: {exc}", "WARN")

    def note(self, text: str, level: str = "INFO") -> None:
        """The bridge's own events, on the ground station's clock ("bridge_time"): the
        devices' clocks ("device_time") may be anywhere (a simulated device runs in 2027)."""
        import rerun as rr

        self.rec.reset_time()
        self.rec.set_time("bridge_time", timestamp=self._clock())
        rr.log("bridge/log", rr.TextLog(text, level=level), recording=self.rec)
        (log.warning if level == "WARN" else log.info)("bridge: %s", text)

    def acknowledge(self, *, device: str | None = None, limit: str | None = None,
                    by: str = "operator") -> int:  # fmt: skip
        """Acknowledge alarms (None: all); returns how many. On the ground's clock."""
        with self._lock:
            self._wall = self._clock()
            self._t = self._wall
            return self.supervisor.acknowledge(self._wall, device=device, limit=limit, by=by)

    def alarm_table(self) -> str:
        """The alarm status table (markdown), as the viewer shows it."""
        with self._lock:
            return self.supervisor.board.table_markdown()

    def tick(self) -> None:
        """What grows with time alone: link and fix ages, per device on its own clock."""
        with self._lock:
            now = self._clock()
            self.flush_imu(older_than_s=1.0)  # a device that stopped sending
            for device in list(self.supervisor.heard):
                self._wall = now
                self._t = self.supervisor.device_clock(device, now)
                self.supervisor.tick_device(device, now)

    def restate(self) -> None:
        """Everything a new recording file needs to stand alone (after a rotation): the
        layout, the terrain and the layers, the alarm and command tables."""
        from horizon_nav.ground.blueprint import ground_blueprint
        from horizon_nav.ground.plan_layer import body_of_position, log_plan

        with self._lock:
            self.rec.send_blueprint(ground_blueprint(self.devices, window_s=self._window_s))
            if self.origin is None:
                return
            if self._terrain is not None:
                terrain, lat, lon = self._terrain
                log_terrain(self.rec, terrain, self.origin, lat_deg=lat, lon_deg=lon)
                log_map_terrain(self.rec, terrain, self.origin)
            if self._plan:
                log_plan(self.rec, self._plan, self.origin, body_of_position(self.origin.p0))
            self._wall = self._clock()
            self._t = self._wall
            self.supervisor.restate(self.origin)

    # -- output --------------------------------------------------------------------------

    def log(self, device: str, stream: Stream, msg: Any) -> None:
        self._t = msg.header.t_ns * 1e-9
        self._wall = self._clock()
        if device not in self.devices:  # a new device: the layout gets its image views
            from horizon_nav.ground.blueprint import ground_blueprint

            self.devices.append(device)
            self.rec.send_blueprint(ground_blueprint(self.devices, window_s=self._window_s))
        if stream in COMMAND_STREAMS:  # the target's clock is not the sender's
            self._t = self.supervisor.device_clock(device, self._wall) if (
                device in self.supervisor.heard) else self._wall  # fmt: skip
            self.supervisor.command(device, COMMAND_NAMES[stream], msg, self._wall)
            return
        self.supervisor.heard_from(device, self._t, self._wall)
        handler = _HANDLERS.get(stream)
        if handler is not None:
            handler(self, f"devices/{device}", msg)

    def _rr(self, entity: str, archetype: Any, *, static: bool = False) -> None:
        import rerun as rr

        self.rec.reset_time()
        self.rec.set_time("device_time", timestamp=self._t)
        self.rec.set_time("bridge_time", timestamp=self._wall)
        rr.log(entity, archetype, recording=self.rec, static=static)

    def _scalar(self, entity: str, value: float) -> None:
        import rerun as rr

        if math.isfinite(value):
            self._rr(entity, rr.Scalars(value))

    def _colour(self, device: str) -> list[int]:
        return device_colour(self.devices.index(device) if device in self.devices else 0)

    def _slow_scalar(self, entity: str, value: float, deadband: float) -> None:
        """A slowly changing health figure: logged when it moved by ``deadband`` or a minute
        has passed (the plot stays continuous). A row per health message would make most of a
        long session's chunks, and the file sink keeps memory per chunk."""
        last = self._slow.get(entity)
        if last is None or abs(value - last[0]) >= deadband or self._t - last[1] >= 60.0:
            self._slow[entity] = (value, self._t)
            self._scalar(entity, value)

    def _enu(self, p_body: Any) -> Any:
        if self.origin is None:
            # The scene's frame, at the first position any device reports (a fix or a track):
            # the terrain and the planner's map are drawn around it, once.
            from horizon_nav.core.frames import body_to_geodetic
            from horizon_nav.ground.plan_layer import body_of_position, log_plan

            p0 = np.asarray(p_body, dtype=np.float64)
            self.origin = Origin(p0)
            body = body_of_position(p0)
            if self._terrain_for is not None:
                lat, lon, _h = body_to_geodetic(p0, body)
                self._draw_terrain(math.degrees(float(lat)), math.degrees(float(lon)))
            if self._plan:
                log_plan(self.rec, self._plan, self.origin, body)
        return self.origin.enu(p_body)

    def _state(self, dev: str, msg: pb.State) -> None:
        import rerun as rr

        name = pb.CaptureState.Name(msg.state).removeprefix("CAPTURE_STATE_").lower()
        level = "WARN" if msg.state == pb.CAPTURE_STATE_FAILED else "INFO"
        if not msg.HasField("guidance"):  # guidance repeats the state 5 times a second
            self._rr(f"{dev}/log", rr.TextLog(f"{name}: {msg.message}", level=level))
            self.supervisor.state(dev.removeprefix("devices/"), name, msg.message,
                                  msg.request_id, self._t, self._wall)  # fmt: skip
        if msg.HasField("stars_matched"):
            self._scalar(f"{dev}/stars_matched", float(msg.stars_matched))
        if msg.HasField("remaining_s"):
            self._scalar(f"{dev}/remaining_s", msg.remaining_s)
        if msg.HasField("guidance"):
            g = msg.guidance
            self._scalar(f"{dev}/guidance/delta_azimuth_deg", g.delta_azimuth_deg)
            self._scalar(f"{dev}/guidance/delta_elevation_deg", g.delta_elevation_deg)

    def _fix(self, dev: str, msg: pb.Fix) -> None:
        import rerun as rr

        device = dev.removeprefix("devices/")
        has = msg.HasField("integrity")
        g = convert.integrity_json_from_message(msg.integrity) if has else None
        self.supervisor.quantity(device, "integrity_status", None if g is None else g["status"],
                                 self._t)  # fmt: skip
        if not msg.ok:
            title = f"no fix ({msg.bundle_id}): {msg.reason}"
            if g is not None:  # a fault: one entry, at its level
                log_integrity(self._rr, dev, g, title=title)
            else:
                self._rr(f"{dev}/log", rr.TextLog(title, level="WARN"))
            self.supervisor.fix(device, ok=False, request_id=msg.request_id,
                                bundle_id=msg.bundle_id, t_s=self._t, wall_s=self._wall,
                                summary=f"no fix: {msg.reason}")  # fmt: skip
            return
        p = self._enu(msg.position_body_m)
        self._integrity(dev, msg, p, g)
        self._rr(f"{dev}/fix", rr.Points3D([p], radii=[2.0], colors=[FIX_GREEN],
                                           labels=[msg.bundle_id]))  # fmt: skip
        cov = None
        if len(msg.covariance_enu_m2) == 9:
            cov = np.asarray(msg.covariance_enu_m2, dtype=np.float64).reshape(3, 3)
            half, q = ellipsoid_axes(cov)
            self._rr(f"{dev}/fix/ellipsoid", rr.Ellipsoids3D(
                centers=[p], half_sizes=[half], quaternions=[q], colors=[FIX_GREEN]))  # fmt: skip
            self._scalar(f"{dev}/sigma_horizontal_m", math.sqrt(max(np.trace(cov[:2, :2]), 0.0)))
        if msg.HasField("rms_px"):
            self._scalar(f"{dev}/fix_rms_px", msg.rms_px)
        self._truth(dev, msg)
        heading = self._camera(dev, msg, p)
        hpl = None if g is None else g.get("hpl_m")
        log_fix_on_map(self._rr, dev, p, cov_enu=cov, label=device, hpl_m=hpl,
                       hpl_colour=STATUS_COLOURS.get(str(g and g["status"])),
                       heading_deg=heading, colour=self._colour(device))  # fmt: skip
        sigma = "" if cov is None else f", sigma {math.sqrt(max(np.trace(cov[:2, :2]), 0.0)):.1f} m"
        self.supervisor.fix(device, ok=True, request_id=msg.request_id, bundle_id=msg.bundle_id,
                            t_s=self._t, wall_s=self._wall, summary=f"fix{sigma}")  # fmt: skip
        assert self.origin is not None
        self.supervisor.deviation(device, self.origin, p, msg.t_ns * 1e-9)

    def _truth(self, dev: str, msg: pb.Fix) -> None:
        import rerun as rr

        if not msg.HasField("truth_error"):
            return
        self._scalar(f"{dev}/truth_error_horizontal_m", msg.truth_error.horizontal_m)
        if len(msg.truth_error.truth_position_body_m) == 3:
            t = self._enu(msg.truth_error.truth_position_body_m)
            self._rr(f"{dev}/truth", rr.Points3D([t], radii=[2.0], colors=[TRUTH_RED]))
            log_truth_on_map(self._rr, dev, t)

    def _camera(self, dev: str, msg: pb.Fix, p: Any) -> float | None:
        """The camera at the fix; returns its azimuth (None when the attitude is unknown)."""
        import rerun as rr

        heading = None
        if len(msg.r_cam_from_body) == 9 and self.origin is not None:
            R_cb = np.asarray(msg.r_cam_from_body, dtype=np.float64).reshape(3, 3)
            self._rr(f"{dev}/camera", rr.Transform3D(translation=p, mat3x3=self.origin.R @ R_cb.T))
            heading = camera_azimuth_deg(R_cb, self.origin)
        if msg.HasField("camera"):
            k = msg.camera
            self._rr(f"{dev}/camera/image", rr.Pinhole(
                focal_length=[k.fx_px, k.fy_px], principal_point=[k.cx_px, k.cy_px],
                width=k.width_px, height=k.height_px, image_plane_distance=50.0))  # fmt: skip
        return heading

    def _integrity(self, dev: str, msg: pb.Fix, p: Any, g: dict[str, Any] | None) -> None:
        """The fix's integrity: status in the log, HPL series and circle, hypotheses."""
        from horizon_nav.ground.plan_layer import body_of_position

        hyps = None
        if g is not None and g["hypotheses"] and self.origin is not None:
            hyps = hypotheses_enu(g, self.origin, body_of_position(self.origin.p0), msg.height_m)
        log_integrity(self._rr, dev, g, title=f"fix ({msg.bundle_id})", centre_enu=p,
                      hypotheses=hyps)  # fmt: skip
        hpl = None if g is None else g.get("hpl_m")
        self.supervisor.quantity(dev.removeprefix("devices/"), "hpl_m", hpl, self._t)

    def _draw_terrain(self, lat_deg: float, lon_deg: float) -> None:
        assert self._terrain_for is not None and self.origin is not None
        try:
            terrain = self._terrain_for(lat_deg, lon_deg)
            if terrain is None:
                self.note(f"no DEM covers {lat_deg:.4f}, {lon_deg:.4f}: no terrain mesh", "WARN")
                return
            self.terrain_triangles = log_terrain(self.rec, terrain, self.origin,
                                                 lat_deg=lat_deg, lon_deg=lon_deg)  # fmt: skip
            log_map_terrain(self.rec, terrain, self.origin)
            self._terrain = (terrain, lat_deg, lon_deg)
        except (OSError, ValueError) as exc:  # a DEM problem never stops the bridge
            self.note(f"terrain mesh skipped: {exc}", "WARN")

    def _track_msg(self, dev: str, msg: pb.Track) -> None:
        import rerun as rr

        state = convert.filter_state_from_track(msg)
        p = self._enu(state.position_body_m)
        pts = self._track.setdefault(dev, [])
        pts.append(p)
        del pts[:-TRACK_POINTS_KEPT]
        self._rr(f"{dev}/track", rr.LineStrips3D([np.asarray(pts)], colors=[[255, 255, 255]]))
        log_track_on_map(self._rr, dev, pts, colour=self._colour(dev.removeprefix("devices/")))
        self._scalar(f"{dev}/ekf_sigma_m", math.sqrt(max(float(np.trace(state.P[:2, :2])), 0.0)))

    def _image(self, dev: str, msg: pb.Image) -> None:

        frame = display_jpeg(convert.array_from_image(msg))
        if msg.kind == pb.IMAGE_KIND_HORIZON:
            self._rr(f"{dev}/camera/image", frame)
        else:  # its own tree, so the camera view shows the horizon image alone
            self._rr(f"star_images/{dev.removeprefix('devices/')}", frame)

    def _points(self, dev: str, msg: pb.HorizonPoints) -> None:
        import rerun as rr

        a = convert.arrays_from_horizon_points(msg)
        obs = a.uv_observed_px.astype(np.float32)
        self._rr(f"{dev}/camera/image/observed", rr.Points2D(obs, radii=[1.0], colors=[OBSERVED]))
        if a.uv_predicted_px is not None:
            pred = a.uv_predicted_px[np.isfinite(a.uv_predicted_px).all(axis=1)]
            pts = rr.Points2D(pred.astype(np.float32), radii=[1.0], colors=[PREDICTED])
            self._rr(f"{dev}/camera/image/predicted", pts)
        if a.residual_px is not None and np.isfinite(a.residual_px).any():
            r = a.residual_px[np.isfinite(a.residual_px)]
            self._scalar(f"{dev}/residual_rms_px", float(np.sqrt(np.mean(r**2))))

    def _imu(self, dev: str, msg: pb.ImuBatch) -> None:
        s = convert.imu_samples_from_batch(msg)
        if len(s) == 0:
            return
        t = np.asarray(s.t_ns) * 1e-9
        # A plot needs no 200 Hz: one sample per 1/imu_plot_hz slot keeps the recording small.
        _slots, keep = np.unique(np.floor(t * self._imu_plot_hz), return_index=True)
        buf = self._imu_buf.setdefault(dev, [])
        buf.append((t[keep], np.degrees(np.asarray(s.gyro_rad_s)[keep]), self._wall))
        # Batches of 10 a second, sent as one column chunk every IMU_CHUNK_S: a chunk per
        # batch would make its framing outweigh its samples in the file.
        if buf[-1][0][-1] - buf[0][0][0] >= IMU_CHUNK_S:
            self._send_imu(dev)

    def _send_imu(self, dev: str) -> None:
        import rerun as rr

        buf = self._imu_buf.pop(dev, [])
        if not buf:
            return
        rr.send_columns(
            f"{dev}/imu/gyro_dps",
            indexes=[rr.TimeColumn("device_time", timestamp=np.concatenate([b[0] for b in buf]))],
            columns=rr.Scalars.columns(scalars=np.concatenate([b[1] for b in buf])),
            recording=self.rec,
        )

    def flush_imu(self, older_than_s: float = 0.0) -> None:
        """Send the IMU samples held back (those last added more than ``older_than_s`` ago)."""
        now = self._clock()
        for dev in [d for d, b in self._imu_buf.items() if now - b[-1][2] >= older_than_s]:
            self._send_imu(dev)

    def _health(self, dev: str, msg: pb.Health) -> None:
        import rerun as rr

        device = dev.removeprefix("devices/")
        disk_gb = msg.disk_free_bytes / 1e9
        self._slow_scalar(f"{dev}/health/disk_free_gb", disk_gb, 0.01)
        self._slow_scalar(f"{dev}/health/malformed_received",
                          float(msg.counters.malformed_received), 0.5)  # fmt: skip
        self._slow_scalar(f"{dev}/health/imu_errors", float(msg.imu.errors), 0.5)
        q = self.supervisor.quantity
        if msg.disk_total_bytes:
            q(device, "disk_free_gb", disk_gb, self._t)
        if msg.HasField("battery") and msg.battery.HasField("charge_fraction"):
            self._slow_scalar(f"{dev}/health/battery_percent",
                              100.0 * msg.battery.charge_fraction, 0.5)  # fmt: skip
            q(device, "battery_fraction", msg.battery.charge_fraction, self._t)
        if msg.HasField("cpu_temperature_c"):
            self._slow_scalar(f"{dev}/health/cpu_temperature_c", msg.cpu_temperature_c, 0.5)
            q(device, "cpu_temperature_c", msg.cpu_temperature_c, self._t)
        for name in ("camera", "imu", "link"):
            q(device, f"{name}_status", _status(getattr(msg, name)), self._t)
        self._power_and_time(device, msg)
        bad = [(n, getattr(msg, n)) for n in ("camera", "imu", "link", "gnss", "battery_monitor")
               if getattr(msg, n).status not in (pb.DEVICE_STATUS_OK,
                                                  pb.DEVICE_STATUS_UNSPECIFIED)]  # fmt: skip
        for name, h in bad:
            self._rr(f"{dev}/log", rr.TextLog(f"health: {name} {_status(h)} {h.detail}".rstrip(),
                                              level="WARN"))  # fmt: skip

    def _power_and_time(self, device: str, msg: pb.Health) -> None:
        """The battery monitor's status, a low-battery shutdown, the time source and its
        uncertainty, and whether the IMU is calibrated, to the alarm limits (each only when
        the device reports it)."""
        q = self.supervisor.quantity
        if msg.HasField("battery_monitor"):
            q(device, "battery_monitor_status", _status(msg.battery_monitor), self._t)
        if msg.HasField("battery"):
            q(device, "battery_shutting_down", "yes" if msg.battery.shutdown_reason else "no",
              self._t)  # fmt: skip
        if msg.HasField("time") and msg.time.source != pb.TIME_SOURCE_UNSPECIFIED:
            source = str(pb.TimeSource.Name(msg.time.source)).removeprefix("TIME_SOURCE_")
            q(device, "time_source", source.lower(), self._t)
            if msg.time.HasField("uncertainty_s"):
                q(device, "time_uncertainty_s", msg.time.uncertainty_s, self._t)
        if msg.HasField("imu_calibration"):
            q(device, "imu_calibrated", "yes" if msg.imu_calibration.calibrated else "no",
              self._t)  # fmt: skip

    def _log_record(self, dev: str, msg: pb.Log) -> None:
        import rerun as rr

        text = f"{msg.logger}: {msg.message}" if msg.logger else msg.message
        self._rr(f"{dev}/log", rr.TextLog(text, level=LEVELS.get(msg.level, "INFO")))

    def _calibration(self, dev: str, msg: pb.Calibration) -> None:
        """A sky calibration's steps in the device's log (once per step: the device repeats
        the current one every second); the stored result as a document."""
        import rerun as rr

        phase = pb.CalibrationPhase.Name(msg.phase).removeprefix("CALIBRATION_PHASE_").lower()
        step = (msg.phase, msg.image, msg.message)
        if self._calibration_step.get(dev) == step:
            return
        self._calibration_step[dev] = step
        level = "WARN" if msg.phase == pb.CALIBRATION_PHASE_FAILED else "INFO"
        self._rr(f"{dev}/log", rr.TextLog(f"calibration {phase}: {msg.message}", level=level))
        if msg.HasField("result"):
            r = msg.result
            lines = [f"gyro scale (ppm): {', '.join(f'{v:+.0f}' for v in r.gyro_scale_ppm)}",
                     f"gyro matrix 1-sigma, worst term: {r.gyro_matrix_sigma_ppm_max:.0f} ppm",
                     "mount 1-sigma (arcsec): "
                     + ", ".join(f"{v:.1f}" for v in r.mount_sigma_arcsec),
                     f"images used: {r.images_used}, still windows: {r.stills_used}",
                     f"stored in {r.calibration_file}"]  # fmt: skip
            self._rr(f"{dev}/imu_calibration", rr.TextDocument("\n".join(lines)))

    def _config(self, dev: str, msg: pb.Config) -> None:
        import rerun as rr

        self._rr(f"{dev}/config", rr.TextDocument(convert.toml_from_config(msg),
                                                  media_type="text/plain"))  # fmt: skip


def display_jpeg(img: Any, percentile: float = 99.5) -> Any:
    """A frame for the viewer: 16-bit scaled to 8 at ``percentile`` (the sky's stars and the
    sunlit ground both show), as JPEG: a press's two 1-Mpx frames are 2 MB raw, about a tenth
    of that compressed."""
    import rerun as rr

    if img.dtype == np.uint16:
        scale = float(np.percentile(img, percentile)) or 1.0
        img = (np.clip(img / scale, 0, 1) * 255).astype(np.uint8)
    return rr.Image(img).compress(jpeg_quality=90)


def _decode(key: str, payload: bytes, encoding: Any) -> Received:
    """A device stream by `decode_sample`; a command by its stream's type only (its header
    names the sender: a GUI or a ground station, not the device in the key)."""
    try:
        device, stream = parse_key(key)
    except InvalidKey as exc:
        raise MalformedMessage(str(exc)) from None
    if stream in COMMAND_STREAMS:
        return Received(device, stream, decode(payload, encoding, STREAM_MESSAGE[stream]))
    return decode_sample(key, payload, encoding)


_HANDLERS: dict[Stream, Callable[[Bridge, str, Any], None]] = {
    Stream.STATE: Bridge._state,
    Stream.FIX: Bridge._fix,
    Stream.TRACK: Bridge._track_msg,
    Stream.IMAGE_STAR: Bridge._image,
    Stream.IMAGE_HORIZON: Bridge._image,
    Stream.HORIZON_POINTS: Bridge._points,
    Stream.IMU: Bridge._imu,
    Stream.HEALTH: Bridge._health,
    Stream.LOG: Bridge._log_record,
    Stream.CONFIG: Bridge._config,
    Stream.CALIBRATION: Bridge._calibration,
}


def _peers(session: Any) -> int:
    try:
        return len(list(session.info.peers_zid())) + len(list(session.info.routers_zid()))
    except Exception:  # a closed session
        return 0


def run_bridge(session: Any, rec: Any, stop: threading.Event, *, catch_up: bool = True,
               poll_s: float = 0.5, bridge: Bridge | None = None,
               on_poll: Callable[[Bridge], None] | None = None, **kw: Any) -> Bridge:  # fmt: skip
    """Subscribe until ``stop``; on every link-up ask the devices' caches (``catch_up``);
    every ``poll_s`` the ages against their limits, then ``on_poll`` (a file rotation).
    ``bridge``: one made by the caller (to acknowledge alarms from another thread), else one
    made of ``kw`` (`Bridge`'s options). Returns the bridge (its counts)."""
    import rerun as rr

    bridge = bridge if bridge is not None else Bridge(rec, **kw)
    sub = session.declare_subscriber("horizon_nav/*/**", bridge.on_sample)
    up = False
    try:
        while not stop.is_set():
            n = _peers(session)
            if n and not up:
                bridge.note(f"link up ({n} peer{'s' if n > 1 else ''})")
                if catch_up:
                    for reply in session.get("horizon_nav/*/**", timeout=2.0):
                        if reply.ok is not None:
                            bridge.on_sample(reply.ok)
            elif up and not n:
                bridge.note("link down: waiting for the device (Zenoh reconnects)", "WARN")
            up = bool(n)
            bridge.tick()
            if on_poll is not None:
                on_poll(bridge)
            with bridge._lock:
                rec.reset_time()
                rec.set_time("bridge_time", timestamp=time.time())
                rr.log("bridge/link_up", rr.Scalars(float(up)), recording=rec)
            stop.wait(poll_s)
    finally:
        sub.undeclare()
        with bridge._lock:
            bridge.flush_imu()
    return bridge
