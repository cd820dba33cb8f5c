"""The live bridge: the demo's device on loopback, the bridge recording it, read back; a link
that drops and comes back; malformed samples."""

from __future__ import annotations

import json
import socket
import threading
import time
from pathlib import Path
from typing import Any

import numpy as np
import pytest
import zenoh

from horizon_nav.appliance.config import ZenohSection
from horizon_nav.appliance.telemetry import Telemetry, zenoh_config
from horizon_nav.cli import main
from horizon_nav.msgs import convert
from horizon_nav.msgs.keys import Stream
from horizon_nav.msgs.v1 import messages_pb2 as pb


def _free_port() -> int:
    with socket.socket() as s:
        s.bind(("127.0.0.1", 0))
        return int(s.getsockname()[1])


def _read(rrd: Path) -> dict[str, dict[str, list[Any]]]:
    """entity -> column -> values (every row, in file order)."""
    import rerun.chunk as rc

    out: dict[str, dict[str, list[Any]]] = {}
    for chunk in rc.RrdReader(str(rrd)).stream():
        batch = chunk.to_record_batch()
        cols = out.setdefault(str(chunk.entity_path), {})
        for name in batch.schema.names:
            if ":" in name:
                cols.setdefault(name, []).extend(batch.column(name).to_pylist())
    return out


def _jpeg_shape(blob: Any) -> tuple[int, ...]:
    import cv2

    img = cv2.imdecode(np.frombuffer(bytes(blob), np.uint8), cv2.IMREAD_UNCHANGED)
    return tuple(img.shape[:2])


def _texts(column: list[Any]) -> list[str]:
    return [t for row in column for t in row]


def _bridge_thread(endpoint: str, rrd: Path, *, poll_s: float = 0.5, also: tuple[str, ...] = (),
                   **kw: Any) -> tuple[Any, ...]:  # fmt: skip
    """(session, finish, bridge): the bridge running in a thread; finish() stops it."""
    import rerun as rr

    from horizon_nav.ground.bridge import Bridge, run_bridge

    rec = rr.RecordingStream("test-ground")
    rec.save(str(rrd))
    session = zenoh.open(zenoh_config(ZenohSection(listen=(), connect=(endpoint, *also))))
    stop = threading.Event()
    bridge = Bridge(rec, **kw)
    t = threading.Thread(target=run_bridge, args=(session, rec, stop),
                         kwargs={"bridge": bridge, "poll_s": poll_s})  # fmt: skip
    t.start()

    def finish() -> Any:
        stop.set()
        t.join(timeout=10)
        session.close()
        rec.flush()
        rec.disconnect()  # finish the file (its footer)
        return bridge

    return session, finish, bridge


def _wait_for(condition: Any, timeout_s: float = 15.0) -> None:
    """Until ``condition()`` (the bridge has heard something): links come up in their time."""
    deadline = time.monotonic() + timeout_s
    while not condition() and time.monotonic() < deadline:
        time.sleep(0.1)


@pytest.mark.usefixtures("builtin_cache")
def test_the_bridge_records_a_live_press_and_survives_garbage(tmp_path: Path) -> None:
    endpoint = f"tcp/127.0.0.1:{_free_port()}"
    rrd = tmp_path / "live.rrd"
    session, finish, _bridge = _bridge_thread(endpoint, rrd)
    try:
        # The press waits for the bridge's subscription: its first state is in the record.
        code = main(["demo", "--out", str(tmp_path / "demo"), "--zenoh-listen", endpoint,
                     "--no-terrain-plots", "--wait-for-viewer-s", "30"])  # fmt: skip
        assert code == 0
        # Garbage on a device stream, and a stream we do not know: counted and dropped.
        session.put("horizon_nav/demo/fix", b"\x00\xffnot protobuf",
                    encoding=zenoh.Encoding("application/protobuf;horizon_nav.v1.Fix"))  # fmt: skip
        session.put("horizon_nav/demo/no_such_stream", b"")
        time.sleep(0.5)
    finally:
        bridge = finish()
    assert bridge.malformed >= 2 and bridge.received > 20
    seen = _read(rrd)
    for entity in ("/devices/demo/log", "/devices/demo/fix", "/devices/demo/fix/ellipsoid",
                   "/devices/demo/track", "/devices/demo/truth", "/devices/demo/camera",
                   "/star_images/demo", "/devices/demo/imu/gyro_dps",
                   "/devices/demo/config", "/devices/demo/health/disk_free_gb",
                   "/bridge/log"):  # fmt: skip
        assert entity in seen, sorted(seen)
    # Values: the fix near the truth (same local frame), the images, the horizon points.
    summary = json.loads((tmp_path / "demo" / "summary.json").read_text())
    fix = np.asarray(seen["/devices/demo/fix"]["Points3D:positions"][-1][0])
    truth = np.asarray(seen["/devices/demo/truth"]["Points3D:positions"][-1][0])
    assert abs(np.hypot(*(fix - truth)[:2]) - summary["error_horizontal_m"]) < 0.5
    image = seen["/devices/demo/camera/image"]
    assert _jpeg_shape(image["EncodedImage:blob"][-1][0]) == (1024, 1024)
    assert image["Pinhole:resolution"][-1] == [[1024.0, 1024.0]]
    result = json.loads((Path(summary["bundle"]) / "result.json").read_text())
    observed = seen["/devices/demo/camera/image/observed"]["Points2D:positions"][-1]
    assert len(observed) == len(result["horizon_points"]["observed_uv_px"])
    assert np.allclose(observed[0], result["horizon_points"]["observed_uv_px"][0], atol=1e-3)
    assert len(seen["/devices/demo/camera/image/predicted"]["Points2D:positions"][-1]) > 500
    texts = " ".join(_texts(seen["/devices/demo/log"]["TextLog:text"]))
    assert "star_exposure" in texts and "fix:" in texts
    assert any("malformed" in t for t in _texts(seen["/bridge/log"]["TextLog:text"]))


def test_a_dropped_link_comes_back_and_catches_up(tmp_path: Path) -> None:
    endpoint = f"tcp/127.0.0.1:{_free_port()}"
    rrd = tmp_path / "reconnect.rrd"
    _session, finish, _bridge = _bridge_thread(endpoint, rrd, poll_s=0.1)

    def device_session(message: str) -> Telemetry:
        tel = Telemetry(ZenohSection(listen=(endpoint,)), "dev-1")
        header = convert.make_header("dev-1", 1, time.time_ns())
        tel.publish(Stream.STATE, pb.State(header=header, state=pb.CAPTURE_STATE_IDLE,
                                           message=message))  # fmt: skip
        return tel

    try:
        tel = device_session("first life")  # published before the bridge connects: cached
        time.sleep(2.0)
        tel.close()
        time.sleep(1.5)  # the bridge notices the link is down
        tel = device_session("second life")
        time.sleep(2.5)  # reconnect (retry <= 1 s) and the catch-up query
        tel.close()
    finally:
        bridge = finish()
    seen = _read(rrd)
    notes = _texts(seen["/bridge/log"]["TextLog:text"])
    assert sum("link up" in n for n in notes) == 2 and any("link down" in n for n in notes)
    states = _texts(seen["/devices/dev-1/log"]["TextLog:text"])
    assert any("first life" in s for s in states) and any("second life" in s for s in states)
    assert bridge.malformed == 0


def test_the_first_position_draws_the_terrain_around_it(gld100_path: Path, tmp_path: Path) -> None:
    import rerun as rr

    from horizon_nav.core.bodies import MOON
    from horizon_nav.core.dem.site import load_site_terrain
    from horizon_nav.core.frames import geodetic_to_body
    from horizon_nav.ground.bridge import Bridge

    asked: list[tuple[float, float]] = []

    def terrain_for(lat: float, lon: float) -> Any:
        asked.append((lat, lon))
        return load_site_terrain([gld100_path], lat_deg=lat, lon_deg=lon, radius_m=25_000.0)

    rrd = tmp_path / "t.rrd"
    rec = rr.RecordingStream("test-terrain")
    rec.save(str(rrd))
    bridge = Bridge(rec, terrain_for=terrain_for)
    p = geodetic_to_body(np.radians(25.5), np.radians(30.5), -2000.0, MOON)
    for seq in (1, 2):
        fix = pb.Fix(header=convert.make_header("dev-1", seq, time.time_ns()), ok=True,
                     t_ns=time.time_ns(), lat_deg=25.5, lon_deg=30.5, height_m=-2000.0,
                     position_body_m=list(p))  # fmt: skip
        bridge.log("dev-1", Stream.FIX, fix)
    rec.flush()
    rec.disconnect()
    assert len(asked) == 1 and np.allclose(asked[0], (25.5, 30.5))  # once, at the first fix
    assert bridge.terrain_triangles > 10_000
    seen = _read(rrd)
    verts = np.asarray(seen["/terrain"]["Mesh3D:vertex_positions"][0])
    assert np.abs(verts[:, :2]).max() > 15_000  # tens of km around the site, in metres ENU
    assert np.allclose(seen["/devices/dev-1/fix"]["Points3D:positions"][0][0], 0.0, atol=1e-6)


def _integrity(status: str, lats: list[float], **kw: Any) -> dict[str, Any]:
    """An ``integrity`` object (Integrity.to_json) with hypotheses at ``lats``, lon 30.5."""
    cov = [[4.0, 0.0], [0.0, 4.0]]
    hyps = [{"lat_deg": lat, "lon_deg": 30.5, "cost": 0.5 + 0.01 * i, "covariance_enu_m2": cov}
            for i, lat in enumerate(lats)]  # fmt: skip
    out = {"status": status, "hpl_m": 23.4, "integrity_risk": 1e-5, "test_statistic": 1380.5,
           "threshold": 1523.25, "dof": 1450, "reason": None, "hypotheses": hyps}  # fmt: skip
    out.update(kw)
    return out


def _fix(seq: int, lat: float, integrity: dict[str, Any] | None, ok: bool = True) -> pb.Fix:
    from horizon_nav.core.bodies import MOON
    from horizon_nav.core.frames import geodetic_to_body

    p = geodetic_to_body(np.radians(lat), np.radians(30.5), -2000.0, MOON)
    res: dict[str, Any] = {"ok": ok, "reason": None if ok else "solve: the horizon does not fit",
                           "stages": {"solve": {"ok": ok}}, "integrity": integrity}  # fmt: skip
    if ok:
        res.update(lat_deg=lat, lon_deg=30.5, height_m=-2000.0, position_body_m=list(p),
                   covariance_enu_m2=(np.eye(3) * 4.0).tolist())  # fmt: skip
    t = 1_773_000_000_000_000_000 + seq * 1_000_000_000
    return convert.fix_from_locate_result(res, header=convert.make_header("dev-1", seq, t),
                                          t_ns=t, bundle_id=f"b-{seq}")  # fmt: skip


def test_each_fix_logs_its_integrity_status_hpl_and_circle(tmp_path: Path) -> None:
    import rerun as rr

    from horizon_nav.ground.bridge import Bridge

    rrd = tmp_path / "integrity.rrd"
    rec = rr.RecordingStream("test-integrity")
    rec.save(str(rrd))
    bridge = Bridge(rec)
    why = "the camera moved between the images: press again"
    ambiguous = _integrity("ambiguous", [25.5, 25.506], hpl_m=812.5, reason="two valleys")
    fault = _integrity("fault", [], hpl_m=None, test_statistic=4e3, reason=why)
    fixes = [
        _fix(1, 25.5, _integrity("ok", [25.5])),
        _fix(2, 25.5, ambiguous),
        _fix(3, 0.0, fault, ok=False),
        _fix(4, 25.5, None),  # an older device: the circle is cleared
    ]
    for f in fixes:
        bridge.log("dev-1", Stream.FIX, f)
    rec.flush()
    rec.disconnect()
    seen = _read(rrd)
    log = seen["/devices/dev-1/log"]
    entries = list(zip(_texts(log["TextLog:text"]), _texts(log["TextLog:level"]), strict=True))
    assert entries == [
        ("fix (b-1); integrity: ok, HPL 23.4 m", "INFO"),
        ("fix (b-2); integrity: ambiguous, HPL 812.5 m, 2 hypotheses: two valleys", "WARN"),
        ("no fix (b-3): solve: the horizon does not fit; integrity: fault, residual test "
         f"4000.0 > 1523.2 (1450 dof): {why}", "ERROR"),
    ]  # fmt: skip
    assert [v for row in seen["/devices/dev-1/hpl_m"]["Scalars:scalars"] for v in row] == [
        23.4, 812.5]  # fmt: skip
    hpl = seen["/devices/dev-1/fix/hpl"]
    rings = [np.asarray(r[0]) for r in hpl["LineStrips3D:strips"] if r]
    centre = np.asarray(seen["/devices/dev-1/fix"]["Points3D:positions"][1][0])
    for ring, radius in zip(rings, (23.4, 812.5), strict=True):
        assert np.allclose(np.hypot(*(ring - centre)[:, :2].T), radius, rtol=1e-5)
        assert np.allclose(ring[:, 2], centre[2]) and np.allclose(ring[0], ring[-1])
    assert _texts(hpl["LineStrips3D:labels"]) == ["HPL 23.4 m (ok)", "HPL 812.5 m (ambiguous)"]
    assert hpl["Clear:is_recursive"] == [[False]]  # by the fix without integrity
    # The ambiguous fix's second hypothesis, 0.006 deg (about 180 m) north of the fix.
    hyp = [np.asarray(r) for r in seen["/devices/dev-1/fix/hypotheses"]["Points3D:positions"] if r]
    assert len(hyp) == 1 and hyp[0].shape == (1, 3)
    assert 170.0 < hyp[0][0][1] - centre[1] < 190.0 and abs(hyp[0][0][0] - centre[0]) < 1.0
    assert bridge.malformed == 0


def _wrong_plan(tmp_path: Path) -> Path:
    """An EVA plan 0.2 deg (6 km) north of the demo's site, for every device."""
    feats = [{"type": "Feature", "geometry": {"type": "Point", "coordinates": [lon, 25.7]},
              "properties": {"name": n, "time": t}}
             for n, lon, t in (("a", 30.5, "2027-01-14T18:00:00Z"),
                               ("b", 30.55, "2027-01-14T19:00:00Z"))]  # fmt: skip
    path = tmp_path / "wrong.geojson"
    path.write_text(json.dumps({"type": "FeatureCollection", "body": "moon", "features": feats}))
    return path


def test_health_raises_battery_monitor_shutdown_time_and_calibration_alarms(tmp_path: Path) -> None:
    import rerun as rr

    from horizon_nav.ground.bridge import Bridge

    rec = rr.RecordingStream("test-power-time")
    rec.save(str(tmp_path / "power.rrd"))
    bridge = Bridge(rec)
    ok = pb.DeviceHealth(status=pb.DEVICE_STATUS_OK)

    def health(seq: int, **kw: Any) -> None:
        bridge.log("dev-1", Stream.HEALTH, pb.Health(
            header=convert.make_header("dev-1", seq, 1_800_000_000_000_000_000 + seq),
            camera=ok, imu=ok, link=pb.LinkHealth(status=pb.DEVICE_STATUS_OK), **kw))  # fmt: skip

    def active() -> dict[str, str]:
        return {r.limit: r.severity.name for r in bridge.supervisor.board.rows()
                if r.device == "dev-1" and not r.cleared}  # fmt: skip

    health(
        0,
        battery=pb.Battery(charge_fraction=0.8),
        battery_monitor=ok,
        time=pb.TimeQuality(source=pb.TIME_SOURCE_GNSS_PPS, uncertainty_s=1e-6),
    )
    assert active() == {}
    health(
        1,
        battery=pb.Battery(charge_fraction=0.04, shutdown_reason="battery low"),
        battery_monitor=pb.DeviceHealth(status=pb.DEVICE_STATUS_FAILED, detail="no gauge"),
        time=pb.TimeQuality(source=pb.TIME_SOURCE_RTC, uncertainty_s=27.0),
    )
    assert active() == {"battery": "ALARM", "battery_shutdown": "ALARM",
                        "battery_monitor": "ALARM", "time_source": "WARN",
                        "time_uncertainty": "ALARM"}  # fmt: skip
    health(2, time=pb.TimeQuality(source=pb.TIME_SOURCE_NONE))  # an older device: no battery
    assert active()["time_source"] == "ALARM"
    assert "imu_calibration" not in active()  # a device that does not say: no alarm
    health(3, imu_calibration=pb.ImuCalibrationStatus(calibrated=False))
    assert active()["imu_calibration"] == "WARN"
    health(4, imu_calibration=pb.ImuCalibrationStatus(calibrated=True, images=10))
    assert "imu_calibration" not in active()
    rec.disconnect()


@pytest.mark.usefixtures("builtin_cache")
def test_a_live_demo_with_planted_faults_raises_their_alarms(tmp_path: Path) -> None:
    from horizon_nav.ground.traverse import read_traverse

    endpoint, rover = (f"tcp/127.0.0.1:{_free_port()}" for _ in range(2))
    rrd = tmp_path / "faults.rrd"
    # A second device, on its own listener: a battery about to die, then an integrity fault.
    tel = Telemetry(ZenohSection(listen=(rover,)), "rover-2")
    _, finish, bridge = _bridge_thread(endpoint, rrd, also=(rover,),
                                       traverse=read_traverse(_wrong_plan(tmp_path)))  # fmt: skip
    t_fault = 1_800_000_000_000_000_000
    try:
        # the manual clock: the same press at any load (a real-time one under load once
        # drew an attitude fault, and the demo's fix is what the path alarm needs)
        assert main(["demo", "--out", str(tmp_path / "demo"), "--zenoh-listen", endpoint,
                     "--no-terrain-plots", "--wait-for-viewer-s", "30",
                     "--deterministic"]) == 0  # fmt: skip
        ok = pb.DeviceHealth(status=pb.DEVICE_STATUS_OK)
        tel.publish(Stream.HEALTH, pb.Health(
            header=convert.make_header("rover-2", 0, t_fault - 10**9), camera=ok, imu=ok,
            battery=pb.Battery(charge_fraction=0.06)))  # fmt: skip
        fault = _fix(1, 0.0, _integrity("fault", [], hpl_m=None, test_statistic=4e3,
                                        reason="the camera moved"), ok=False)  # fmt: skip
        fault.header.CopyFrom(convert.make_header("rover-2", 1, t_fault))
        tel.publish(Stream.FIX, fault)
        _wait_for(lambda: {r.limit for r in bridge.supervisor.board.rows()
                           if r.device == "rover-2"} >= {"battery", "integrity"})  # fmt: skip
    finally:
        finish()
        tel.close()
    seen = _read(rrd)
    alarms = _texts(seen["/alarms/log"]["TextLog:text"])
    assert any(a.startswith("demo path_deviation ALARM") for a in alarms), alarms
    assert any(a.startswith("rover-2 battery ALARM") for a in alarms), alarms
    assert any(a.startswith("rover-2 integrity ALARM") for a in alarms), alarms
    table = seen["/alarms/status"]["TextDocument:text"][-1][0]
    assert "rover-2" in table and "demo" in table
    assert "Points2D:positions" in seen["/map/devices/demo/fix"]
    assert "LineStrips2D:strips" in seen["/map/traverse/all/path"]


def test_a_calibration_logs_each_step_once_and_its_result(tmp_path: Path) -> None:
    """The device repeats the current step every second: the ground's log keeps one line per
    step, and the stored calibration's figures as a document."""
    import rerun as rr

    from horizon_nav.ground.bridge import Bridge

    rrd = tmp_path / "calibration.rrd"
    rec = rr.RecordingStream("test-calibration")
    rec.save(str(rrd))
    bridge = Bridge(rec)
    h = pb.Header(device_id="dev-1", seq=1, t_ns=1_800_000_000_000_000_000)
    step = pb.Calibration(header=h, request_id="g-1", phase=pb.CALIBRATION_PHASE_POINT, image=1,
                          images=6, message="Image 1 of 6: point at azimuth 10 deg")  # fmt: skip
    done = pb.Calibration(header=h, request_id="g-1", phase=pb.CALIBRATION_PHASE_DONE, images=6,
                          message="Calibrated from 6 images")  # fmt: skip
    done.result.gyro_scale_ppm.extend([500.0, -20.0, 3.0])
    done.result.mount_sigma_arcsec.extend([12.0, 14.0, 9.0])
    done.result.accel_bias_mg.extend([1.0, 2.0, 3.0])
    done.result.gyro_matrix_sigma_ppm_max = 140.0
    done.result.calibration_file = "/var/lib/horizon-nav/imu_calibration.json"
    failed = pb.Calibration(header=h, phase=pb.CALIBRATION_PHASE_FAILED, images=10,
                            message="a press is running: wait for its fix")  # fmt: skip
    for m in (step, step, step, done, failed):
        bridge.log("dev-1", Stream.CALIBRATION, m)
    rec.flush()
    rec.disconnect()
    seen = _read(rrd)
    log = seen["/devices/dev-1/log"]
    entries = list(zip(_texts(log["TextLog:text"]), _texts(log["TextLog:level"]), strict=True))
    assert entries == [
        ("calibration point: Image 1 of 6: point at azimuth 10 deg", "INFO"),
        ("calibration done: Calibrated from 6 images", "INFO"),
        ("calibration failed: a press is running: wait for its fix", "WARN"),
    ]
    doc = _texts(seen["/devices/dev-1/imu_calibration"]["TextDocument:text"])[0]
    assert "gyro matrix 1-sigma, worst term: 140 ppm" in doc and "imu_calibration.json" in doc
    assert bridge.malformed == 0
