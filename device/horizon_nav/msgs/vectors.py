"""Shared test vectors: ``tests/vectors/<Message>/<case>.json`` and ``.binpb``.

    python -m horizon_nav.msgs.vectors --write   # rewrite the files from `build_vectors`
    python -m horizon_nav.msgs.vectors --check   # compare (the default)

Each case is one message of type ``horizon_nav.v1.<Message>``, written twice:

* ``<case>.binpb``: ``SerializeToString(deterministic=True)`` (fields in number order, packed
  repeated scalars; what prost's ``encode`` writes too);
* ``<case>.json``: the proto3 JSON mapping (``google.protobuf.json_format.MessageToJson``)
  with the .proto field names (``preserving_proto_field_name``), 2-space indent, ASCII, a
  final newline; int64/uint64 as strings, bytes as base64, enums by name, fields at their
  default omitted, non-finite doubles as "NaN" / "Infinity".

pytest (tests/msgs) and the Rust GUI's ``cargo test`` decode both and compare. The values are
literals (images are hand-built PNGs with stored, uncompressed deflate blocks), so the files
never change unless the cases do.
"""

from __future__ import annotations

import argparse
import hashlib
import sys
import zlib
from collections.abc import Sequence
from pathlib import Path

from google.protobuf import json_format
from google.protobuf.message import Message

from horizon_nav.msgs.v1 import messages_pb2 as pb

VECTORS_DIR = Path(__file__).resolve().parents[3] / "tests" / "vectors"

DEVICE = "hn-0001"
T0 = 1_773_000_000_000_000_000  # 2026-03-08T20:00:00Z
MS = 1_000_000
SEC = 1_000_000_000


def to_json(msg: Message) -> str:
    """The vector JSON text of a message (see the module doc)."""
    text = json_format.MessageToJson(msg, preserving_proto_field_name=True, indent=2,
                                     ensure_ascii=True)  # fmt: skip
    return text + "\n"


def to_binpb(msg: Message) -> bytes:
    return msg.SerializeToString(deterministic=True)


def png(rows: Sequence[Sequence[int]], bit_depth: int) -> bytes:
    """A greyscale PNG of ``rows`` (8- or 16-bit), deflate level 0: byte-for-byte stable."""
    h, w = len(rows), len(rows[0])
    nbytes = bit_depth // 8
    raw = b"".join(b"\x00" + b"".join(v.to_bytes(nbytes, "big") for v in row) for row in rows)

    def chunk(tag: bytes, data: bytes) -> bytes:
        crc = zlib.crc32(tag + data).to_bytes(4, "big")
        return len(data).to_bytes(4, "big") + tag + data + crc

    ihdr = w.to_bytes(4, "big") + h.to_bytes(4, "big") + bytes([bit_depth, 0, 0, 0, 0])
    return (b"\x89PNG\r\n\x1a\n" + chunk(b"IHDR", ihdr) + chunk(b"IDAT", zlib.compress(raw, 0))
            + chunk(b"IEND", b""))  # fmt: skip


# The pixels of the image vectors (tests decode the PNGs and compare with these).
HORIZON_PIXELS = [
    [5000, 5100, 5200, 5300],
    [40000, 5200, 5300, 5400],
    [41000, 42000, 43000, 5500],
]
HORIZON_THUMBNAIL_PIXELS = [[20, 21], [200, 230]]
STAR_PIXELS = [[65535]]


def _header(seq: int, t_ns: int, device_id: str = DEVICE) -> pb.Header:
    return pb.Header(device_id=device_id, seq=seq, t_ns=t_ns)


def _covariance_6x6() -> list[float]:
    diag = [4.0, 9.0, 1.0, 0.01, 0.04, 0.0025]
    P = [[0.0] * 6 for _ in range(6)]
    for i, d in enumerate(diag):
        P[i][i] = d
    P[0][1] = P[1][0] = 1.5
    P[0][3] = P[3][0] = 0.05
    P[2][5] = P[5][2] = -0.001
    return [v for row in P for v in row]


def build_vectors() -> dict[str, dict[str, Message]]:
    """Every case: ``{message name: {case name: message}}``."""
    v: dict[str, dict[str, Message]] = {}

    v["State"] = {
        "star_exposure": pb.State(
            header=_header(12, T0 + 2 * SEC), state=pb.CAPTURE_STATE_STAR_EXPOSURE,
            message="Hold still: exposing the stars", since_t_ns=T0 + 1 * SEC,
            exposure=pb.Exposure(exposure_s=0.8, gain=4.0, start_t_ns=T0 + 1 * SEC + 5 * MS),
            remaining_s=9.5, attempt=1, bundle_id="hn-0001-20260308T200001Z",
            request_id="gui-7",
        ),
        "failed_no_horizon": pb.State(
            header=_header(40, T0 + 20 * SEC), state=pb.CAPTURE_STATE_FAILED,
            message="No horizon in the image: aim lower so the skyline crosses the picture, "
            "then press again",
            since_t_ns=T0 + 20 * SEC, stars_matched=23, attempt=2,
            bundle_id="hn-0001-20260308T200001Z", failure=pb.FAILURE_KIND_HORIZON,
        ),
        "idle": pb.State(header=_header(0, 0), state=pb.CAPTURE_STATE_IDLE),
        "warming": pb.State(
            header=_header(3, T0), state=pb.CAPTURE_STATE_WARMING,
            message="starting up: compiled horizon sweep (62 s) (1/12); your press is queued "
            "and starts when ready",
            since_t_ns=T0 - 70 * SEC,
            warm_up=pb.WarmUp(step=1, steps=12, what="compiled horizon sweep (62 s)",
                              press_queued=True),
        ),
        "slew_guidance": pb.State(
            header=_header(25, T0 + 6 * SEC), state=pb.CAPTURE_STATE_SLEW,
            message="slow down: turn left 30 deg, tilt down 40 deg", since_t_ns=T0 + 4 * SEC,
            stars_matched=42, attempt=1, bundle_id="hn-0001-20260308T200001Z",
            guidance=pb.Guidance(delta_azimuth_deg=-30.0, delta_elevation_deg=-40.0,
                                 too_fast=True, target_azimuth_deg=350.0, azimuth_deg=20.0,
                                 elevation_deg=45.5, roll_deg=-3.25),
        ),
    }  # fmt: skip

    v["ImuBatch"] = {
        "typical": pb.ImuBatch(
            header=_header(1000, T0 + 5 * MS), sensor="icm42688",
            t_ns=[T0 + 1 * MS, T0 + 2 * MS, T0 + 3 * MS, T0 + 4 * MS],
            gyro_rad_s=[0.001, -0.002, 0.5, 0.0011, -0.0021, 0.51, 0.0012, -0.0019, 0.52,
                        1e-9, -0.0, 0.53],
            accel_m_s2=[0.01, -0.02, 1.62, 0.011, -0.019, 1.621, 0.012, -0.018, 1.619,
                        0.013, -0.017, 1.618],
        ),
        "empty": pb.ImuBatch(header=_header(1001, T0 + 6 * MS), sensor="imu-sim"),
        "single_sample_extremes": pb.ImuBatch(
            header=_header(2**64 - 1, 2**63 - 1), sensor="depthai-bmi270", t_ns=[2**63 - 1],
            gyro_rad_s=[34.9, -34.9, 5e-324], accel_m_s2=[156.9, -156.9, 1.7976931348623157e308],
        ),
    }  # fmt: skip

    v["Image"] = {
        "horizon_png16_thumbnail": pb.Image(
            header=_header(3, T0 + 8 * SEC), kind=pb.IMAGE_KIND_HORIZON,
            encoding=pb.IMAGE_ENCODING_PNG16, data=png(HORIZON_PIXELS, 16), width_px=4,
            height_px=3, bit_depth=16, t_ns=T0 + 8 * SEC, exposure_s=0.002, gain=1.0,
            saturated_dn=65535, bundle_id="hn-0001-20260308T200001Z",
            thumbnail=pb.Thumbnail(encoding=pb.IMAGE_ENCODING_PNG8,
                                   data=png(HORIZON_THUMBNAIL_PIXELS, 8), width_px=2,
                                   height_px=2),
        ),
        "star_1px_saturated": pb.Image(
            header=_header(2, T0 + 1 * SEC), kind=pb.IMAGE_KIND_STAR,
            encoding=pb.IMAGE_ENCODING_PNG16, data=png(STAR_PIXELS, 16), width_px=1,
            height_px=1, bit_depth=16, t_ns=T0 + 1 * SEC, exposure_s=2.5, gain=16.0,
            saturated_dn=4095 * 16, bundle_id="hn-0001-20260308T200001Z",
        ),
    }  # fmt: skip

    v["HorizonPoints"] = {
        "typical": pb.HorizonPoints(
            header=_header(5, T0 + 9 * SEC), bundle_id="hn-0001-20260308T200001Z",
            t_ns=T0 + 8 * SEC,
            observed_uv_px=[0.0, 612.25, 1.0, 612.5, 2.0, 611.875, 1455.5, 640.125],
            sigma_px=[0.25, 0.25, 0.3, 1.5],
            predicted_uv_px=[0.0, 612.2, 1.0, 612.45, 2.0, 611.9, 1455.5, 640.0],
            residual_px=[0.05, 0.05, -0.025, 0.125],
        ),
        "partial_prediction": pb.HorizonPoints(
            header=_header(6, T0 + 9 * SEC), bundle_id="hn-0001-20260308T200001Z",
            t_ns=T0 + 8 * SEC, observed_uv_px=[10.0, 20.0, 11.0, 20.5],
            predicted_uv_px=[10.0, 19.75, float("nan"), float("nan")],
            residual_px=[0.25, float("nan")],
        ),
        "observed_only": pb.HorizonPoints(
            header=_header(7, T0 + 9 * SEC), bundle_id="b", t_ns=T0 + 8 * SEC,
            observed_uv_px=[-0.5, -0.5],
        ),
    }  # fmt: skip

    v["Fix"] = {
        "ok": pb.Fix(
            header=_header(8, T0 + 11 * SEC), ok=True, t_ns=T0 + 8 * SEC, lat_deg=25.512345678,
            lon_deg=30.487654321, height_m=-1843.25,
            position_body_m=[1346321.125, 790512.5, 747005.75],
            covariance_enu_m2=[4.0, 0.5, 0.0, 0.5, 6.25, 0.0, 0.0, 0.0, 1.0],
            method="tdlt",
            elapsed=[pb.StageElapsed(stage="stars", elapsed_s=0.41),
                     pb.StageElapsed(stage="imu", elapsed_s=0.003),
                     pb.StageElapsed(stage="horizon", elapsed_s=0.12),
                     pb.StageElapsed(stage="solve", elapsed_s=2.5),
                     pb.StageElapsed(stage="total", elapsed_s=3.033)],
            bundle_id="hn-0001-20260308T200001Z", request_id="gui-7", stars_matched=23,
            horizon_points=1456, rms_px=0.31, truth_error=pb.TruthError(horizontal_m=1.75,
                                                                       vertical_m=-0.5,
                truth_position_body_m=[1346320.0, 790511.0, 747006.25]),
            r_cam_from_body=[0.0, 1.0, 0.0, 0.0, 0.0, -1.0, -1.0, 0.0, 0.0],
            camera=pb.PinholeIntrinsics(fx_px=1910.5, fy_px=1911.25, cx_px=511.5, cy_px=383.5,
                                        width_px=1024, height_px=768),
            integrity=pb.Integrity(
                status=pb.INTEGRITY_STATUS_OK, hpl_m=23.4, integrity_risk=1e-5,
                test_statistic=1380.5, threshold=1523.25, dof=1450,
                hypotheses=[pb.Hypothesis(lat_deg=25.512345678, lon_deg=30.487654321,
                                          cost=0.4765625,
                                          covariance_enu_m2=[4.0, 0.5, 0.5, 6.25])],
            ),
        ),
        "ambiguous": pb.Fix(
            header=_header(11, T0 + 31 * SEC), ok=True, t_ns=T0 + 28 * SEC, lat_deg=25.5123,
            lon_deg=30.4876, height_m=-1843.5,
            position_body_m=[1346321.0, 790512.25, 747005.5],
            covariance_enu_m2=[2500.0, -400.0, 0.0, -400.0, 900.0, 0.0, 0.0, 0.0, 16.0],
            method="tdlt", bundle_id="hn-0001-20260308T200021Z", stars_matched=31,
            horizon_points=980, rms_px=0.42,
            integrity=pb.Integrity(
                status=pb.INTEGRITY_STATUS_AMBIGUOUS, hpl_m=812.5, integrity_risk=1e-5,
                test_statistic=1012.0, threshold=1071.75, dof=978,
                reason="two valleys explain the horizon (170 m apart): press again facing "
                "another way",
                hypotheses=[
                    pb.Hypothesis(lat_deg=25.5123, lon_deg=30.4876, cost=0.5078125,
                                  covariance_enu_m2=[2500.0, -400.0, -400.0, 900.0]),
                    pb.Hypothesis(lat_deg=25.51625, lon_deg=30.4921875, cost=0.5234375,
                                  covariance_enu_m2=[3600.0, 250.0, 250.0, 1225.0]),
                ],
            ),
        ),
        "failed_integrity": pb.Fix(
            header=_header(12, T0 + 41 * SEC), ok=False,
            reason="solve: the horizon does not fit (residual test 4210.5 > 1523.25): the "
            "camera may have moved between the images; press again",
            failure=pb.FAILURE_KIND_SOLVE, t_ns=T0 + 38 * SEC,
            bundle_id="hn-0001-20260308T200031Z", stars_matched=23, horizon_points=1456,
            integrity=pb.Integrity(
                status=pb.INTEGRITY_STATUS_FAULT, integrity_risk=1e-5, test_statistic=4210.5,
                threshold=1523.25, dof=1450,
                reason="the residuals fail the test: the camera may have moved between the "
                "images; press again",
            ),
        ),
        "failed_horizon": pb.Fix(
            header=_header(9, T0 + 11 * SEC), ok=False,
            reason="horizon: no horizon edge in 94% of the columns (the image is all sky?)",
            failure=pb.FAILURE_KIND_HORIZON, t_ns=T0 + 8 * SEC,
            elapsed=[pb.StageElapsed(stage="stars", elapsed_s=0.4),
                     pb.StageElapsed(stage="imu", elapsed_s=0.0),
                     pb.StageElapsed(stage="horizon", elapsed_s=0.05),
                     pb.StageElapsed(stage="total", elapsed_s=0.45)],
            bundle_id="hn-0001-20260308T200001Z", stars_matched=19,
        ),
        "ok_minimal": pb.Fix(
            header=_header(10, T0), ok=True, t_ns=T0, lat_deg=-90.0, lon_deg=-180.0,
            height_m=0.0, position_body_m=[0.0, -0.0, -1737400.0],
        ),
    }  # fmt: skip

    v["Track"] = {
        "typical": pb.Track(
            header=_header(11, T0 + 12 * SEC), t_ns=T0 + 8 * SEC,
            position_body_m=[1346321.0, 790512.25, 747005.5],
            velocity_body_m_s=[0.25, -0.5, 0.125], covariance_si=_covariance_6x6(),
            lat_deg=25.5123, lon_deg=30.4876, height_m=-1843.0, fixes_accepted=7,
            fixes_rejected=1, last_nis=2.75, last_gate=16.266236196238129,
            last_accepted=True,
        ),
        "initial_no_gate": pb.Track(
            header=_header(0, T0), t_ns=T0, position_body_m=[1737400.0, 0.0, 0.0],
            velocity_body_m_s=[0.0, 0.0, 0.0],
            covariance_si=[250000.0 if i % 7 == 0 else 0.0 for i in range(36)],
            last_nis=30.5, last_gate=float("inf"), last_accepted=False, last_reset=True,
            last_reason="fix rejected: innovation chi2 30.5 > gate inf; widened the track",
        ),
    }  # fmt: skip

    v["Health"] = {
        "typical": pb.Health(
            header=_header(100, T0 + 500 * SEC),
            camera=pb.DeviceHealth(status=pb.DEVICE_STATUS_OK, backend="picamera2"),
            imu=pb.DeviceHealth(status=pb.DEVICE_STATUS_DEGRADED, backend="icm42688",
                                detail="3 FIFO overflows in the last minute", errors=3),
            disk_free_bytes=48_318_382_080, disk_total_bytes=62_277_025_792,
            link=pb.LinkHealth(status=pb.DEVICE_STATUS_OK, peers=2,
                               detail="peer mode, tcp/192.168.7.2:7447"),
            battery=pb.Battery(charge_fraction=0.82, voltage_v=7.9, charging=False,
                               external_power=False),
            cpu_temperature_c=61.5, uptime_s=500.25,
            counters=pb.Counters(malformed_received=2, commands_received=5,
                                 messages_published=123456, publish_errors=0,
                                 imu_samples_dropped=12, captures=4, fixes_ok=3,
                                 fixes_failed=1),
            gnss=pb.DeviceHealth(status=pb.DEVICE_STATUS_OK, backend="nmea:/dev/ttyAMA0"),
            battery_monitor=pb.DeviceHealth(status=pb.DEVICE_STATUS_OK, backend="max17048"),
            time=pb.TimeQuality(source=pb.TIME_SOURCE_GNSS_PPS, uncertainty_s=2.5e-6,
                                synchronized=True, detail="chrony: PPS, stratum 1, +-2.5e-06 s"),
            imu_calibration=pb.ImuCalibrationStatus(
                calibrated=True, created_utc="2026-03-08T19:40:00+00:00", images=10,
                gyro_matrix_sigma_ppm_max=114.25, mount_sigma_arcsec_max=14.75,
                source="/var/lib/horizon-nav/imu_calibration.json"),
        ),
        "low_battery_shutdown_rtc_time": pb.Health(
            header=_header(220, T0 + 1100 * SEC),
            camera=pb.DeviceHealth(status=pb.DEVICE_STATUS_OK, backend="picamera2"),
            imu=pb.DeviceHealth(status=pb.DEVICE_STATUS_OK, backend="icm42688"),
            link=pb.LinkHealth(status=pb.DEVICE_STATUS_OK, peers=1),
            battery=pb.Battery(charge_fraction=0.0390625, voltage_v=3.4140625, charging=False,
                               external_power=False,
                               shutdown_reason="battery low (3.9 %, below 5 % for 3 readings, "
                               "on battery): shutting down; charge the device"),
            uptime_s=1100.0, counters=pb.Counters(captures=9, fixes_ok=9),
            battery_monitor=pb.DeviceHealth(
                status=pb.DEVICE_STATUS_DEGRADED, backend="max17048", errors=2,
                detail="the charger reports: battery too cold to charge"),
            time=pb.TimeQuality(source=pb.TIME_SOURCE_RTC, uncertainty_s=27.0,
                                detail="set from the RTC at boot, last synchronised 30.0 days "
                                "ago (+-27.0 s at 10 ppm)"),
            imu_calibration=pb.ImuCalibrationStatus(calibrated=False),
        ),
        "no_battery_camera_failed": pb.Health(
            header=_header(1, T0 + 5 * SEC),
            camera=pb.DeviceHealth(status=pb.DEVICE_STATUS_FAILED, backend="picamera2",
                                   detail="no camera on CSI0: check the ribbon cable",
                                   errors=1),
            imu=pb.DeviceHealth(status=pb.DEVICE_STATUS_ABSENT),
            link=pb.LinkHealth(status=pb.DEVICE_STATUS_FAILED, detail="no peers"),
            uptime_s=5.0, counters=pb.Counters(),
            time=pb.TimeQuality(source=pb.TIME_SOURCE_NONE,
                                detail="the clock was never set since power-on (no RTC; no "
                                "GNSS or network time): UTC may be days off"),
        ),
    }  # fmt: skip

    toml = (
        '[device]\nid = "hn-0001"\nbody = "moon"\n\n[camera]\nbackend = "picamera2"\n'
        'star_exposure_s = 0.8\n\n[imu]\nbackend = "icm42688"\nrate_hz = 1000\n'
    )
    v["Config"] = {
        "typical": pb.Config(header=_header(0, T0), toml=toml,
                             sha256=hashlib.sha256(toml.encode()).hexdigest(),
                             schema_version=1, software_version="0.1.0"),
        "empty": pb.Config(header=_header(1, T0), toml="",
                           sha256=hashlib.sha256(b"").hexdigest(), schema_version=1),
    }  # fmt: skip

    v["Log"] = {
        "info": pb.Log(header=_header(17, T0 + 3 * SEC), t_ns=T0 + 3 * SEC - 250_000,
                       level=pb.LOG_LEVEL_INFO, logger="horizon_nav.appliance.capture",
                       message="star attitude: 23 stars matched, 4.1\" rms"),
        "error_multiline_unicode": pb.Log(
            header=_header(18, T0 + 4 * SEC), t_ns=T0 + 4 * SEC, level=pb.LOG_LEVEL_ERROR,
            logger="horizon_nav.appliance.hal.imu_icm42688",
            message="IMU read failed: bus error on /dev/i2c-1 at 0x68\n"
            "Traceback (most recent call last):\n  OSError: [Errno 121] Remote I/O error\n"
            "temperature 41.5 \u00b0C, \u00b11 sample lost \u2014 \u6708",
        ),
    }  # fmt: skip

    v["Locate"] = {
        "with_hint": pb.Locate(header=_header(0, T0, "ground-1"), request_id="ground-1-0001",
                               azimuth_hint_deg=0.0),
        "no_hint": pb.Locate(header=_header(3, T0, "gui"), request_id="gui-7"),
    }  # fmt: skip

    v["Cancel"] = {
        "typical": pb.Cancel(header=_header(4, T0 + SEC, "gui"), request_id="gui-7"),
        "cancel_any": pb.Cancel(header=_header(5, T0 + SEC, "gui")),
    }

    v["Calibrate"] = {
        "default_images": pb.Calibrate(header=_header(8, T0, "gui"), request_id="gui-9"),
        "twelve": pb.Calibrate(header=_header(9, T0, "ground-1"), request_id="ground-1-0002",
                               images=12),
    }  # fmt: skip

    v["Calibration"] = {
        "point": pb.Calibration(
            header=_header(30, T0 + 5 * SEC), request_id="gui-9",
            phase=pb.CALIBRATION_PHASE_POINT, image=3, images=10,
            target=pb.CalibrationTarget(azimuth_deg=220.0, elevation_deg=45.0, roll_deg=-60.0),
            message="Point at azimuth 220 deg, elevation 45 deg, roll -60 deg; then press",
            taken=[pb.CalibrationImage(image=1, ok=True),
                   pb.CalibrationImage(image=2, failure="not held still within 60 s")],
            since_t_ns=T0 + 4 * SEC,
        ),
        "done": pb.Calibration(
            header=_header(31, T0 + 90 * SEC), request_id="gui-9",
            phase=pb.CALIBRATION_PHASE_DONE, images=10,
            message="Calibrated: every press uses it",
            taken=[pb.CalibrationImage(image=i, ok=True) for i in range(1, 11)],
            result=pb.CalibrationResult(
                gyro_scale_ppm=[812.5, -403.0, 1250.0], gyro_matrix_sigma_ppm_max=96.0,
                mount_sigma_arcsec=[12.5, 14.0, 9.5], accel_bias_mg=[3.25, -8.0, 1.5],
                images_used=10, stills_used=10, residual_rms_arcsec=21.0,
                calibration_file="/var/lib/horizon-nav/imu_calibration.json",
                session_dir="/var/lib/horizon-nav/calibration_sessions/20260308T200000Z"),
            since_t_ns=T0 + 88 * SEC,
        ),
        "failed": pb.Calibration(
            header=_header(32, T0 + 40 * SEC), phase=pb.CALIBRATION_PHASE_FAILED, images=6,
            message="cancelled: the previous calibration stays in use",
            since_t_ns=T0 + 40 * SEC,
        ),
    }  # fmt: skip

    v["SetPrior"] = {
        "typical": pb.SetPrior(header=_header(6, T0, "gui"), request_id="gui-8",
                               lat_deg=25.5, lon_deg=30.5, sigma_m=500.0),
        "south_west_wide": pb.SetPrior(header=_header(7, T0, "ground-1"), lat_deg=-89.99,
                                       lon_deg=-179.5, sigma_m=50_000.0),
    }  # fmt: skip
    return v


def expected_files() -> dict[str, bytes]:
    """Every vector file's bytes, by path relative to the vectors directory."""
    files: dict[str, bytes] = {}
    for name, cases in build_vectors().items():
        for case, msg in cases.items():
            files[f"{name}/{case}.json"] = to_json(msg).encode("ascii")
            files[f"{name}/{case}.binpb"] = to_binpb(msg)
    return files


def stored_files(directory: Path) -> dict[str, bytes]:
    return {
        p.relative_to(directory).as_posix(): p.read_bytes()
        for p in sorted(directory.glob("*/*"))
        if p.suffix in (".json", ".binpb")
    }


def check(directory: Path = VECTORS_DIR) -> list[str]:
    """Differences between the stored vectors and `build_vectors` (empty: up to date)."""
    want, have = expected_files(), stored_files(directory)
    problems = [f"missing: {r}" for r in sorted(want.keys() - have.keys())]
    problems += [f"stale: {r}" for r in sorted(have.keys() - want.keys())]
    problems += [f"differs: {r}" for r in sorted(want.keys() & have.keys()) if want[r] != have[r]]
    return problems


def write(directory: Path = VECTORS_DIR) -> list[str]:
    """Write every vector (and delete stale ones); returns what changed."""
    want, have = expected_files(), stored_files(directory)
    changed: list[str] = []
    for rel in sorted(have.keys() - want.keys()):
        (directory / rel).unlink()
        changed.append(f"deleted {rel}")
    for rel, data in want.items():
        if have.get(rel) != data:
            path = directory / rel
            path.parent.mkdir(parents=True, exist_ok=True)
            path.write_bytes(data)
            changed.append(f"wrote {rel}")
    return changed


def main(argv: list[str] | None = None) -> int:
    ap = argparse.ArgumentParser(prog="python -m horizon_nav.msgs.vectors", description=__doc__,
                                 formatter_class=argparse.RawDescriptionHelpFormatter)  # fmt: skip
    mode = ap.add_mutually_exclusive_group()
    mode.add_argument("--write", action="store_true", help="rewrite the vector files")
    mode.add_argument("--check", action="store_true", help="compare them (the default)")
    ap.add_argument("--dir", type=Path, default=VECTORS_DIR, help="default: %(default)s")
    args = ap.parse_args(argv)
    if args.write:
        changed = write(args.dir)
        print("\n".join(changed) if changed else "vectors: up to date")
        return 0
    problems = check(args.dir)
    if problems:
        print(f"vectors in {args.dir} differ from horizon_nav.msgs.vectors:\n"
              + "\n".join(problems)
              + "\nIf the change is intended: python -m horizon_nav.msgs.vectors --write "
              "(and update the Rust tests that read them).", file=sys.stderr)  # fmt: skip
        return 1
    print(f"vectors: {len(expected_files())} files up to date")
    return 0


if __name__ == "__main__":
    sys.exit(main())
