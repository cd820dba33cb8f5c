"""The schema's rules that protobuf itself cannot state, checked on every message received
(`horizon_nav.msgs.encoding.decode`) and on every message the conversions build.

A message that breaks one is a `MalformedMessage` naming the type and the field: a header
missing or with an invalid device id, array lengths that disagree (``ImuBatch.gyro_rad_s``
must hold 3 values per ``t_ns``), non-finite numbers where a value is required, a required
enum left at 0 (a Health ``time`` without its source), an ok `Fix` without a position or
with an integrity FAULT, a `Config` whose hash does not match its text, a command's
``request_id`` over `MAX_REQUEST_ID_CHARS` (the device echoes it in every State and Fix, so
an unbounded one would be repeated in each).

Forward compatibility: unknown fields are kept and unknown (non-zero) enum values accepted,
so a newer sender's messages still pass.
"""

from __future__ import annotations

import hashlib
import math
import tomllib
from collections.abc import Callable, Sequence
from typing import Any

from google.protobuf.message import Message

from horizon_nav.msgs.errors import MalformedMessage
from horizon_nav.msgs.keys import InvalidKey, validate_device_id
from horizon_nav.msgs.v1 import messages_pb2 as pb

MAX_REQUEST_ID_CHARS = 256
CALIBRATION_IMAGES = (6, 20)  # orientations a Calibrate may ask for (0: the device's default)


class _Checker:
    """Collects the type name for error messages."""

    def __init__(self, msg: Message) -> None:
        self.msg = msg
        self.type_name = msg.DESCRIPTOR.full_name

    def fail(self, what: str) -> MalformedMessage:
        return MalformedMessage(f"{self.type_name}: {what}", type_name=self.type_name)

    def require(self, ok: bool, what: str) -> None:
        if not ok:
            raise self.fail(what)

    def finite(self, name: str, value: float, *, low: float = -math.inf,
               high: float = math.inf, low_open: bool = False) -> None:  # fmt: skip
        if not math.isfinite(value):
            raise self.fail(f"{name} must be finite, got {value}")
        if value < low or (low_open and value == low) or value > high:
            lo = "(" if low_open else "["
            raise self.fail(f"{name} = {value} is outside {lo}{low}, {high}]")

    def values(self, name: str, values: Sequence[float], *, allow_nan: bool = False) -> None:
        for i, v in enumerate(values):
            if not math.isfinite(v) and not (allow_nan and math.isnan(v)):
                raise self.fail(f"{name}[{i}] = {v} is not finite")

    def length(self, name: str, values: Sequence[float], allowed: Sequence[int]) -> None:
        if len(values) not in allowed:
            want = " or ".join(str(n) for n in allowed)
            raise self.fail(f"{name} must hold {want} values, got {len(values)}")

    def known_enum(self, name: str, value: int) -> None:
        if value == 0:
            raise self.fail(f"{name} is not set (0: UNSPECIFIED)")


def validate(msg: Message) -> None:
    """Raise `MalformedMessage` if ``msg`` breaks the schema's rules (see the module doc)."""
    if not isinstance(msg, Message):
        raise TypeError(f"validate() takes a protobuf message, got {type(msg).__name__}")
    c = _Checker(msg)
    if "header" in msg.DESCRIPTOR.fields_by_name:
        _header(c, msg)
    check = _CHECKS.get(msg.DESCRIPTOR.full_name)
    if check is not None:
        check(c, msg)


def _header(c: _Checker, msg: Message) -> None:
    c.require(msg.HasField("header"), "no header")
    h = msg.header  # type: ignore[attr-defined]
    try:
        validate_device_id(h.device_id)
    except InvalidKey as e:
        raise c.fail(f"header: {e}") from None
    c.require(h.t_ns >= 0, f"header.t_ns = {h.t_ns} is before 1970")


def _state(c: _Checker, m: pb.State) -> None:
    c.known_enum("state", m.state)
    c.require(m.since_t_ns >= 0, f"since_t_ns = {m.since_t_ns} is before 1970")
    if m.HasField("exposure"):
        c.finite("exposure.exposure_s", m.exposure.exposure_s, low=0.0)
        c.finite("exposure.gain", m.exposure.gain, low=0.0, low_open=True)
    if m.HasField("remaining_s"):
        c.finite("remaining_s", m.remaining_s, low=0.0)
    if m.HasField("warm_up"):
        c.require(m.state == pb.CAPTURE_STATE_WARMING, "warm_up outside state WARMING")
        c.require(m.warm_up.step <= m.warm_up.steps,
                  f"warm_up.step {m.warm_up.step} above steps {m.warm_up.steps}")  # fmt: skip
    if m.HasField("guidance"):
        g = m.guidance
        c.finite("guidance.delta_azimuth_deg", g.delta_azimuth_deg, low=-180.0)
        c.require(g.delta_azimuth_deg <= 180.0, "guidance.delta_azimuth_deg above 180")
        c.finite("guidance.delta_elevation_deg", g.delta_elevation_deg, low=-180.0)
        c.finite("guidance.target_azimuth_deg", g.target_azimuth_deg, low=0.0)
        c.require(g.target_azimuth_deg < 360.0, "guidance.target_azimuth_deg not in [0, 360)")
        c.finite("guidance.azimuth_deg", g.azimuth_deg, low=0.0)
        c.require(g.azimuth_deg < 360.0, "guidance.azimuth_deg not in [0, 360)")
        c.finite("guidance.elevation_deg", g.elevation_deg, low=-90.0)
        c.require(g.elevation_deg <= 90.0, "guidance.elevation_deg above 90")
        c.finite("guidance.roll_deg", g.roll_deg, low=-180.0)
        c.require(g.roll_deg <= 180.0, "guidance.roll_deg above 180")
    if m.state == pb.CAPTURE_STATE_FAILED:
        c.require(m.failure != pb.FAILURE_KIND_NONE, "state FAILED without a failure kind")
    elif m.state in pb.CaptureState.values():
        c.require(m.failure == pb.FAILURE_KIND_NONE,
                  f"failure {_name(pb.FailureKind, m.failure)} in state "
                  f"{_name(pb.CaptureState, m.state)} (only FAILED has one)")  # fmt: skip


def _name(enum: Any, value: int) -> str:
    return str(enum.Name(value)) if value in enum.values() else str(value)


def _imu_batch(c: _Checker, m: pb.ImuBatch) -> None:
    n = len(m.t_ns)
    c.length("gyro_rad_s", m.gyro_rad_s, [3 * n])
    c.length("accel_m_s2", m.accel_m_s2, [3 * n])
    c.values("gyro_rad_s", m.gyro_rad_s)
    c.values("accel_m_s2", m.accel_m_s2)
    t = m.t_ns
    for i in range(1, n):
        if t[i] <= t[i - 1]:
            raise c.fail(f"t_ns not strictly increasing at index {i} ({t[i - 1]} -> {t[i]})")


_BIT_DEPTH = {pb.IMAGE_ENCODING_PNG16: 16, pb.IMAGE_ENCODING_JPEG: 8, pb.IMAGE_ENCODING_PNG8: 8}


def _image(c: _Checker, m: pb.Image) -> None:
    c.known_enum("kind", m.kind)
    c.known_enum("encoding", m.encoding)
    c.require(len(m.data) > 0, "data is empty")
    c.require(m.width_px > 0 and m.height_px > 0,
              f"size {m.width_px} x {m.height_px} px is empty")  # fmt: skip
    want = _BIT_DEPTH.get(m.encoding)
    if want is not None:
        c.require(m.bit_depth == want, f"bit_depth {m.bit_depth} for "
                  f"{pb.ImageEncoding.Name(m.encoding)} (must be {want})")  # fmt: skip
    c.require(m.t_ns >= 0, f"t_ns = {m.t_ns} is before 1970")
    c.finite("exposure_s", m.exposure_s, low=0.0)
    c.finite("gain", m.gain, low=0.0, low_open=True)
    if m.HasField("thumbnail"):
        t = m.thumbnail
        c.known_enum("thumbnail.encoding", t.encoding)
        c.require(t.encoding != pb.IMAGE_ENCODING_PNG16, "thumbnail.encoding PNG16 (8-bit only)")
        c.require(len(t.data) > 0, "thumbnail.data is empty")
        c.require(t.width_px > 0 and t.height_px > 0,
                  f"thumbnail size {t.width_px} x {t.height_px} px is empty")  # fmt: skip


def _horizon_points(c: _Checker, m: pb.HorizonPoints) -> None:
    for name in ("observed_uv_px", "predicted_uv_px"):
        n = len(getattr(m, name))
        c.require(n % 2 == 0, f"{name} holds {n} values (u, v pairs: must be even)")
    n = len(m.observed_uv_px) // 2
    c.length("sigma_px", m.sigma_px, [0, n])
    c.length("residual_px", m.residual_px, [0, n])
    c.values("observed_uv_px", m.observed_uv_px)
    c.values("sigma_px", m.sigma_px)
    c.values("predicted_uv_px", m.predicted_uv_px, allow_nan=True)
    c.values("residual_px", m.residual_px, allow_nan=True)
    for i, s in enumerate(m.sigma_px):
        c.require(s > 0.0, f"sigma_px[{i}] = {s} (must be > 0)")


def _covariance(c: _Checker, name: str, values: Sequence[float], n: int) -> None:
    c.values(name, values)
    scale = max((abs(v) for v in values), default=0.0)
    for i in range(n):
        c.require(values[i * n + i] >= 0.0, f"{name}: variance [{i}, {i}] = "
                  f"{values[i * n + i]} is negative")  # fmt: skip
        for j in range(i + 1, n):
            a, b = values[i * n + j], values[j * n + i]
            c.require(abs(a - b) <= 1e-9 * scale,
                      f"{name} is not symmetric ([{i}, {j}] = {a}, [{j}, {i}] = {b})")  # fmt: skip


def _fix(c: _Checker, m: pb.Fix) -> None:
    c.require(m.t_ns >= 0, f"t_ns = {m.t_ns} is before 1970")
    geodetic = [m.HasField(f) for f in ("lat_deg", "lon_deg", "height_m")]
    if m.ok:
        c.require(all(geodetic), "ok without lat_deg, lon_deg and height_m")
        c.finite("lat_deg", m.lat_deg, low=-90.0, high=90.0)
        c.finite("lon_deg", m.lon_deg, low=-360.0, high=360.0)
        c.finite("height_m", m.height_m)
        c.length("position_body_m", m.position_body_m, [3])
        c.values("position_body_m", m.position_body_m)
        c.length("covariance_enu_m2", m.covariance_enu_m2, [0, 9])
        if m.covariance_enu_m2:
            _covariance(c, "covariance_enu_m2", m.covariance_enu_m2, 3)
        c.require(m.failure == pb.FAILURE_KIND_NONE, "ok with a failure kind")
        c.length("r_cam_from_body", m.r_cam_from_body, [0, 9])
        if m.r_cam_from_body:
            c.values("r_cam_from_body", m.r_cam_from_body)
            R = [m.r_cam_from_body[3 * i : 3 * i + 3] for i in range(3)]
            worst = max(abs(sum(R[i][k] * R[j][k] for k in range(3)) - (i == j))
                        for i in range(3) for j in range(3))  # fmt: skip
            c.require(worst < 1e-6, f"r_cam_from_body is not a rotation (R R^T off by {worst:.1e})")
    else:
        c.require(m.reason != "", "not ok and no reason")
        c.require(m.failure != pb.FAILURE_KIND_NONE, "not ok without a failure kind")
        c.require(not any(geodetic), "not ok but has a position (lat_deg, lon_deg, height_m)")
        c.length("position_body_m", m.position_body_m, [0])
        c.length("covariance_enu_m2", m.covariance_enu_m2, [0])
        c.length("r_cam_from_body", m.r_cam_from_body, [0])
    if m.HasField("camera"):
        k = m.camera
        for name in ("fx_px", "fy_px"):
            c.finite(f"camera.{name}", getattr(k, name), low=1e-9)
        c.finite("camera.cx_px", k.cx_px)
        c.finite("camera.cy_px", k.cy_px)
        c.require(k.width_px > 0 and k.height_px > 0, "camera width_px / height_px is 0")
    for i, e in enumerate(m.elapsed):
        c.require(e.stage != "", f"elapsed[{i}].stage is empty")
        c.finite(f"elapsed[{i}].elapsed_s ({e.stage})", e.elapsed_s, low=0.0)
    if m.HasField("rms_px"):
        c.finite("rms_px", m.rms_px, low=0.0)
    if m.HasField("truth_error"):
        c.finite("truth_error.horizontal_m", m.truth_error.horizontal_m, low=0.0)
        c.finite("truth_error.vertical_m", m.truth_error.vertical_m)
        c.length("truth_error.truth_position_body_m", m.truth_error.truth_position_body_m, [0, 3])
        c.values("truth_error.truth_position_body_m", m.truth_error.truth_position_body_m)
    if m.HasField("integrity"):
        _integrity(c, m.integrity, ok=m.ok)


def _integrity(c: _Checker, g: pb.Integrity, *, ok: bool) -> None:
    """A fault is never an ok fix (and says why); numbers finite where present; hypotheses
    on the globe with 2x2 covariances. A newer, unknown status passes."""
    c.known_enum("integrity.status", g.status)
    if g.status == pb.INTEGRITY_STATUS_FAULT:
        c.require(not ok, "ok with integrity status FAULT")
        c.require(g.reason != "", "integrity status FAULT without a reason")
    if g.HasField("hpl_m"):
        c.finite("integrity.hpl_m", g.hpl_m, low=0.0)
    c.finite("integrity.integrity_risk", g.integrity_risk, low=0.0, high=1.0, low_open=True)
    c.require(g.integrity_risk < 1.0, "integrity.integrity_risk must be < 1")
    for name in ("test_statistic", "threshold"):
        if g.HasField(name):
            c.finite(f"integrity.{name}", getattr(g, name), low=0.0)
    for i, h in enumerate(g.hypotheses):
        p = f"integrity.hypotheses[{i}]"
        c.finite(f"{p}.lat_deg", h.lat_deg, low=-90.0, high=90.0)
        c.finite(f"{p}.lon_deg", h.lon_deg, low=-360.0, high=360.0)
        if h.HasField("cost"):
            c.finite(f"{p}.cost", h.cost)
        c.length(f"{p}.covariance_enu_m2", h.covariance_enu_m2, [0, 4])
        if h.covariance_enu_m2:
            _covariance(c, f"{p}.covariance_enu_m2", h.covariance_enu_m2, 2)


def _track(c: _Checker, m: pb.Track) -> None:
    c.require(m.t_ns >= 0, f"t_ns = {m.t_ns} is before 1970")
    c.length("position_body_m", m.position_body_m, [3])
    c.length("velocity_body_m_s", m.velocity_body_m_s, [3])
    c.length("covariance_si", m.covariance_si, [36])
    c.values("position_body_m", m.position_body_m)
    c.values("velocity_body_m_s", m.velocity_body_m_s)
    _covariance(c, "covariance_si", m.covariance_si, 6)
    geodetic = [m.HasField(f) for f in ("lat_deg", "lon_deg", "height_m")]
    c.require(all(geodetic) or not any(geodetic), "lat_deg, lon_deg, height_m: all or none")
    if all(geodetic):
        c.finite("lat_deg", m.lat_deg, low=-90.0, high=90.0)
        c.finite("lon_deg", m.lon_deg, low=-360.0, high=360.0)
        c.finite("height_m", m.height_m)
    if m.HasField("last_nis"):
        c.finite("last_nis", m.last_nis, low=0.0)
    if m.HasField("last_gate"):
        c.require(m.last_gate > 0.0, f"last_gate = {m.last_gate} (must be > 0; inf: no gate)")


def _health(c: _Checker, m: pb.Health) -> None:
    if m.disk_total_bytes:
        c.require(m.disk_free_bytes <= m.disk_total_bytes,
                  f"disk_free_bytes {m.disk_free_bytes} > disk_total_bytes "
                  f"{m.disk_total_bytes}")  # fmt: skip
    if m.HasField("battery"):
        b = m.battery
        if b.HasField("charge_fraction"):
            c.finite("battery.charge_fraction", b.charge_fraction, low=0.0, high=1.0)
        if b.HasField("voltage_v"):
            c.finite("battery.voltage_v", b.voltage_v, low=0.0)
    if m.HasField("cpu_temperature_c"):
        c.finite("cpu_temperature_c", m.cpu_temperature_c, low=-273.15)
    c.finite("uptime_s", m.uptime_s, low=0.0)
    if m.HasField("time"):
        _time_quality(c, m.time)
    if m.HasField("imu_calibration"):
        k = m.imu_calibration
        c.finite("imu_calibration.gyro_matrix_sigma_ppm_max", k.gyro_matrix_sigma_ppm_max,
                 low=0.0)  # fmt: skip
        c.finite("imu_calibration.mount_sigma_arcsec_max", k.mount_sigma_arcsec_max, low=0.0)
        c.require(k.calibrated or (k.images == 0 and k.created_utc == ""),
                  "imu_calibration: figures without calibrated")  # fmt: skip


def _time_quality(c: _Checker, t: pb.TimeQuality) -> None:
    """A source is set; the bound is finite and >= 0, and absent for a clock never set."""
    c.known_enum("time.source", t.source)
    if t.HasField("uncertainty_s"):
        c.finite("time.uncertainty_s", t.uncertainty_s, low=0.0)
        c.require(
            t.source != pb.TIME_SOURCE_NONE,
            "time.uncertainty_s with source NONE (a clock never set has no bound)",
        )


def _config(c: _Checker, m: pb.Config) -> None:
    c.require(m.schema_version >= 1, f"schema_version {m.schema_version} (from 1)")
    digest = hashlib.sha256(m.toml.encode("utf-8")).hexdigest()
    c.require(m.sha256 == digest,
              f"sha256 {m.sha256!r} does not match the text (its SHA-256 is {digest})")  # fmt: skip
    try:
        tomllib.loads(m.toml)
    except tomllib.TOMLDecodeError as e:
        raise c.fail(f"toml does not parse: {e}") from None


def _log(c: _Checker, m: pb.Log) -> None:
    c.require(m.t_ns >= 0, f"t_ns = {m.t_ns} is before 1970")
    c.known_enum("level", m.level)


def _request_id(c: _Checker, request_id: str) -> None:
    c.require(len(request_id) <= MAX_REQUEST_ID_CHARS,
              f"request_id of {len(request_id)} characters (at most {MAX_REQUEST_ID_CHARS}: "
              "choose a short id)")  # fmt: skip


def _locate(c: _Checker, m: pb.Locate) -> None:
    c.require(m.request_id != "", "request_id is empty (the sender chooses one)")
    _request_id(c, m.request_id)
    if m.HasField("azimuth_hint_deg"):
        c.finite("azimuth_hint_deg", m.azimuth_hint_deg, low=0.0, high=360.0)
        c.require(m.azimuth_hint_deg < 360.0, "azimuth_hint_deg must be < 360")


def _cancel(c: _Checker, m: pb.Cancel) -> None:
    _request_id(c, m.request_id)


def _calibrate(c: _Checker, m: pb.Calibrate) -> None:
    c.require(m.request_id != "", "request_id is empty (the sender chooses one)")
    _request_id(c, m.request_id)
    c.require(m.images == 0 or CALIBRATION_IMAGES[0] <= m.images <= CALIBRATION_IMAGES[1],
              f"images = {m.images}: use {CALIBRATION_IMAGES[0]}-{CALIBRATION_IMAGES[1]} "
              "orientations, or 0 for the device's default")  # fmt: skip


def _calibration(c: _Checker, m: pb.Calibration) -> None:
    c.known_enum("phase", m.phase)
    c.require(m.since_t_ns >= 0, f"since_t_ns = {m.since_t_ns} is before 1970")
    c.require(m.image <= m.images, f"image {m.image} above images {m.images}")
    if m.HasField("target"):
        t = m.target
        c.finite("target.azimuth_deg", t.azimuth_deg, low=0.0, high=360.0)
        c.require(t.azimuth_deg < 360.0, "target.azimuth_deg not in [0, 360)")
        c.finite("target.elevation_deg", t.elevation_deg, low=-90.0, high=90.0)
        c.finite("target.roll_deg", t.roll_deg, low=-180.0, high=180.0)
    for im in m.taken:
        c.require(1 <= im.image <= max(m.images, 1), f"taken image {im.image} outside the plan")
        c.require(im.ok == (im.failure == ""), f"taken image {im.image}: ok and failure disagree")
    if m.HasField("result"):
        c.require(m.phase == pb.CALIBRATION_PHASE_DONE, "result outside phase DONE")
        r = m.result
        for name, values in (("gyro_scale_ppm", r.gyro_scale_ppm),
                             ("mount_sigma_arcsec", r.mount_sigma_arcsec),
                             ("accel_bias_mg", r.accel_bias_mg)):  # fmt: skip
            c.length(f"result.{name}", values, [3])
            c.values(f"result.{name}", values)
        c.finite("result.gyro_matrix_sigma_ppm_max", r.gyro_matrix_sigma_ppm_max, low=0.0)
        c.finite("result.residual_rms_arcsec", r.residual_rms_arcsec, low=0.0)
    elif m.phase == pb.CALIBRATION_PHASE_DONE:
        raise c.fail("phase DONE without a result")


def _set_prior(c: _Checker, m: pb.SetPrior) -> None:
    _request_id(c, m.request_id)
    c.finite("lat_deg", m.lat_deg, low=-90.0, high=90.0)
    c.finite("lon_deg", m.lon_deg, low=-180.0, high=360.0)
    c.require(m.lon_deg < 360.0, "lon_deg must be < 360")
    c.finite("sigma_m", m.sigma_m, low=0.0, low_open=True)


_CHECKS: dict[str, Callable[[_Checker, Any], None]] = {
    "horizon_nav.v1.State": _state,
    "horizon_nav.v1.ImuBatch": _imu_batch,
    "horizon_nav.v1.Image": _image,
    "horizon_nav.v1.HorizonPoints": _horizon_points,
    "horizon_nav.v1.Fix": _fix,
    "horizon_nav.v1.Track": _track,
    "horizon_nav.v1.Health": _health,
    "horizon_nav.v1.Config": _config,
    "horizon_nav.v1.Log": _log,
    "horizon_nav.v1.Locate": _locate,
    "horizon_nav.v1.Cancel": _cancel,
    "horizon_nav.v1.SetPrior": _set_prior,
    "horizon_nav.v1.Calibrate": _calibrate,
    "horizon_nav.v1.Calibration": _calibration,
}
