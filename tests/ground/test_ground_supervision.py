"""The ground station's supervision, read back from the .rrd: planted faults (a low battery,
an integrity fault, a device off its plan, a lost link) raise their alarms at the right
times, acknowledgements and clears follow ISA-18.2, commands get their outcomes, the map's
entities sit at the fixes' east/north, and a rotated recording's files each stand alone."""

from __future__ import annotations

import json
import math
from datetime import UTC, datetime
from pathlib import Path
from typing import Any

import numpy as np
import pytest

from horizon_nav.commands.ground import console_command
from horizon_nav.core.bodies import MOON
from horizon_nav.core.frames import geodetic_to_body
from horizon_nav.ground.alarms import load_limits
from horizon_nav.ground.bridge import Bridge
from horizon_nav.ground.traverse import read_traverse
from horizon_nav.msgs import convert
from horizon_nav.msgs.keys import Stream
from horizon_nav.msgs.v1 import messages_pb2 as pb

T0 = 1_800_000_000.0  # the device's clock at the first message, UNIX s
DEV = "rover-1"


def _rows(rrd: Path) -> dict[str, list[dict[str, Any]]]:
    """entity -> rows, each {column or timeline: value} (file order)."""
    import pyarrow as pa
    import rerun.chunk as rc

    def values(col: Any) -> list[Any]:  # timelines as int ns (datetime has only us)
        return list((col.cast(pa.int64()) if pa.types.is_timestamp(col.type) else col).to_pylist())

    out: dict[str, list[dict[str, Any]]] = {}
    for chunk in rc.RrdReader(str(rrd)).stream():
        batch = chunk.to_record_batch()
        cols = {n: values(batch.column(n)) for n in batch.schema.names}
        for i in range(batch.num_rows):
            out.setdefault(str(chunk.entity_path), []).append({n: v[i] for n, v in cols.items()})
    return out


def _texts(rows: list[dict[str, Any]]) -> list[str]:
    return [t for r in rows for t in (r.get("TextLog:text") or [])]


def _unix(ns: int) -> float:
    return ns * 1e-9


def _header(seq: int, t_s: float) -> pb.Header:
    return convert.make_header(DEV, seq, int(t_s * 1e9))


def _fix(seq: int, t_s: float, east_m: float, north_m: float, *, status: str = "ok",
         hpl_m: float | None = 20.0, request_id: str = "") -> pb.Fix:  # fmt: skip
    lat = 25.5 + math.degrees(north_m / MOON.mean_radius_m)
    lon = 30.5 + math.degrees(east_m / (MOON.mean_radius_m * math.cos(math.radians(25.5))))
    p = geodetic_to_body(math.radians(lat), math.radians(lon), -2000.0, MOON)
    ok = status != "fault"
    integrity = {"status": status, "hpl_m": hpl_m, "integrity_risk": 1e-5,
                 "test_statistic": 10.0 if ok else 5e3, "threshold": 100.0, "dof": 90,
                 "reason": None if ok else "the camera moved", "hypotheses": []}  # fmt: skip
    res: dict[str, Any] = {"ok": ok, "reason": None if ok else "integrity: fault",
                           "stages": {"solve": {"ok": ok}}, "integrity": integrity}  # fmt: skip
    if ok:
        res.update(lat_deg=lat, lon_deg=lon, height_m=-2000.0, position_body_m=list(p),
                   covariance_enu_m2=np.diag([9.0, 4.0, 16.0]).tolist())  # fmt: skip
    return convert.fix_from_locate_result(res, header=_header(seq, t_s), t_ns=int(t_s * 1e9),
                                          bundle_id=f"b-{seq}", request_id=request_id)  # fmt: skip


def _health(seq: int, t_s: float, battery: float) -> pb.Health:
    ok = pb.DeviceHealth(status=pb.DEVICE_STATUS_OK)
    return pb.Health(header=_header(seq, t_s), camera=ok, imu=ok, disk_free_bytes=int(20e9),
                     disk_total_bytes=int(32e9), battery=pb.Battery(charge_fraction=battery),
                     cpu_temperature_c=50.0)  # fmt: skip


def _traverse(tmp_path: Path, north_offset_deg: float) -> Path:
    """Two waypoints 2 km apart going east from the site (shifted north by the offset)."""

    def point(name: str, lon: float, dt: float) -> dict[str, Any]:
        when = datetime.fromtimestamp(T0 + dt, UTC).isoformat()
        where = [lon, 25.5 + north_offset_deg]
        return {"type": "Feature", "properties": {"name": name, "time": when},
                "geometry": {"type": "Point", "coordinates": where}}  # fmt: skip

    feats = [point("start", 30.5, 0.0), point("end", 30.54, 3600.0)]
    path = tmp_path / "eva.geojson"
    path.write_text(json.dumps({"type": "FeatureCollection", "body": "moon", "features": feats}))
    return path


def _session(tmp_path: Path, traverse: Path | None) -> tuple[Bridge, list[float], Path]:
    import rerun as rr

    rrd = tmp_path / "sup.rrd"
    rec = rr.RecordingStream("test-supervision")
    rec.save(str(rrd))
    now = [T0 + 0.2]  # the ground hears each message 0.2 s after the device sent it
    tr = None if traverse is None else read_traverse(traverse)
    return Bridge(rec, clock=lambda: now[0], traverse=tr), now, rrd


def _finish(bridge: Bridge) -> None:
    bridge.rec.flush()
    bridge.rec.disconnect()


def test_planted_faults_raise_their_alarms_at_their_times(tmp_path: Path) -> None:
    bridge, now, rrd = _session(tmp_path, _traverse(tmp_path, 0.2))  # the plan is 6 km north
    bridge.log(DEV, Stream.HEALTH, _health(1, T0, battery=0.8))
    bridge.log(DEV, Stream.FIX, _fix(2, T0 + 1, 0.0, 0.0))
    now[0] = T0 + 60.2
    bridge.log(DEV, Stream.HEALTH, _health(3, T0 + 60, battery=0.07))
    now[0] = T0 + 120.2
    bridge.log(DEV, Stream.FIX, _fix(4, T0 + 120, 0.0, 0.0, status="fault"))
    bridge.tick()  # 0 s of silence: the link is fine
    now[0] = T0 + 140.2
    bridge.tick()  # 20 s of silence: link lost
    _finish(bridge)
    rows = _rows(rrd)["/alarms/log"]
    by_text = {t: r for r in rows for t in r["TextLog:text"]}
    texts = list(by_text)
    battery = next(t for t in texts if "battery ALARM" in t)
    integrity = next(t for t in texts if "integrity ALARM" in t)
    path = next(t for t in texts if "path_deviation ALARM" in t)
    link = next(t for t in texts if "link_loss ALARM" in t)
    assert "0.07" in battery and "fault" in integrity and "link_age_s" in link
    assert _unix(by_text[battery]["device_time"]) == pytest.approx(T0 + 60, abs=1e-3)
    assert _unix(by_text[battery]["bridge_time"]) == pytest.approx(T0 + 60.2, abs=1e-3)
    assert _unix(by_text[integrity]["device_time"]) == pytest.approx(T0 + 120, abs=1e-3)
    assert _unix(by_text[path]["device_time"]) == pytest.approx(T0 + 1, abs=1e-3)
    # Link loss on the device's clock as the ground extrapolates it (last message + silence).
    assert _unix(by_text[link]["device_time"]) == pytest.approx(T0 + 140, abs=1e-3)
    assert not any("hpl" in t for t in texts)  # HPL 20 m is within its limits
    table = _rows(rrd)["/alarms/status"][-1]["TextDocument:text"][0]
    for limit in ("battery", "integrity", "path_deviation", "link_loss"):
        assert limit in table
    deviation = [
        r["Scalars:scalars"][0] for r in _rows(rrd)[f"/devices/{DEV}/traverse/path_deviation_m"]
    ]
    assert deviation[0] == pytest.approx(0.2 * math.pi / 180 * MOON.mean_radius_m, rel=1e-3)


def test_acknowledged_alarms_stay_until_they_clear(tmp_path: Path) -> None:
    bridge, now, rrd = _session(tmp_path, None)
    bridge.log(DEV, Stream.HEALTH, _health(1, T0, battery=0.05))
    assert bridge.supervisor.board.active == 1
    assert console_command(bridge, f"ack {DEV} battery", by="flight") == "acknowledged 1 alarm"
    assert bridge.supervisor.board.active == 1  # acknowledged, still active: still shown
    now[0] = T0 + 5.2
    bridge.log(DEV, Stream.HEALTH, _health(2, T0 + 5, battery=0.9))  # charged: it clears
    assert bridge.supervisor.board.active == 0
    bridge.log(DEV, Stream.HEALTH, _health(3, T0 + 10, battery=0.05))
    bridge.log(DEV, Stream.HEALTH, _health(4, T0 + 15, battery=0.9))  # clears unacknowledged
    assert bridge.supervisor.board.active == 1
    assert console_command(bridge, "ack") == "acknowledged 1 alarm"
    assert bridge.supervisor.board.active == 0
    assert console_command(bridge, "acknowledge everything").startswith("unknown command")
    _finish(bridge)
    texts = _texts(_rows(rrd)["/alarms/log"])
    assert any("acknowledged by flight" in t for t in texts)
    assert sum("battery ALARM" in t and "acknowledged" not in t for t in texts) == 2


def test_a_locate_command_gets_its_sender_and_outcome(tmp_path: Path) -> None:
    bridge, now, rrd = _session(tmp_path, None)
    bridge.log(DEV, Stream.HEALTH, _health(1, T0, battery=0.9))
    locate = pb.Locate(header=convert.make_header("gui-7", 3, int(T0 * 1e9)), request_id="r-42",
                       azimuth_hint_deg=120.0)  # fmt: skip
    bridge.log(DEV, Stream.CMD_LOCATE, locate)
    now[0] = T0 + 12.2
    bridge.log(DEV, Stream.FIX, _fix(2, T0 + 12, 0.0, 0.0, request_id="r-42"))
    _finish(bridge)
    rows = _rows(rrd)
    events = _texts(rows["/events"])
    assert any("locate r-42 from gui-7 (toward 120 deg)" in e for e in events)
    assert any("locate r-42 -> fix, sigma 3.6 m (12.0 s)" in e for e in events)
    table = rows["/commands"][-1]["TextDocument:text"][0]
    assert "gui-7" in table and "r-42" in table and "12.0 s" in table
    assert bridge.malformed == 0


def test_the_map_draws_each_fix_at_its_east_and_north(tmp_path: Path) -> None:
    bridge, _now, rrd = _session(tmp_path, None)
    bridge.log(DEV, Stream.FIX, _fix(1, T0, 0.0, 0.0))  # the scene's origin
    bridge.log(DEV, Stream.FIX, _fix(2, T0 + 60, 300.0, 400.0, hpl_m=40.0))
    _finish(bridge)
    rows = _rows(rrd)
    p3 = np.asarray(rows[f"/devices/{DEV}/fix"][-1]["Points3D:positions"][0])
    assert p3[:2] == pytest.approx([300.0, 400.0], abs=0.5)  # ENU metres
    fix = [r for r in rows[f"/map/devices/{DEV}/fix"] if r.get("Points2D:positions")]
    assert np.asarray(fix[-1]["Points2D:positions"][0]) == pytest.approx([p3[0], -p3[1]], abs=1e-3)
    ring = np.asarray(rows[f"/map/devices/{DEV}/hpl"][-1]["LineStrips2D:strips"][0])
    assert np.hypot(ring[:, 0] - p3[0], ring[:, 1] + p3[1]) == pytest.approx(40.0, rel=1e-5)
    one, two = (np.asarray(s) for s in rows[f"/map/devices/{DEV}/sigma"][-1]["LineStrips2D:strips"])
    # cov diag(9, 4): the 1-sigma ellipse spans 3 m east and 2 m north, the 2-sigma twice that
    assert np.ptp(one[:, 0]) == pytest.approx(6.0, rel=1e-3)
    assert np.ptp(one[:, 1]) == pytest.approx(4.0, rel=1e-3)
    assert np.ptp(two[:, 0]) == pytest.approx(12.0, rel=1e-3)


def test_a_rotated_recording_restates_the_scene_in_each_file(gld100_path: Path,
                                                             tmp_path: Path) -> None:  # fmt: skip
    import rerun as rr

    from horizon_nav.core.dem.site import load_site_terrain
    from horizon_nav.ground.sinks import Rotation

    first = tmp_path / "eva.rrd"
    rec = rr.RecordingStream("test-rotation")
    rec.save(str(first))
    bridge = Bridge(rec, terrain_for=lambda lat, lon: load_site_terrain(
        [gld100_path], lat_deg=lat, lon_deg=lon, radius_m=25_000.0))  # fmt: skip
    rotation = Rotation(rec, first, 1e6, [], None)
    bridge.log(DEV, Stream.HEALTH, _health(1, T0, battery=0.05))  # an alarm to carry over
    bridge.log(DEV, Stream.FIX, _fix(2, T0, 0.0, 0.0))  # the terrain: more than 1 MB
    rec.flush()
    rotation.poll(bridge)
    bridge.log(DEV, Stream.FIX, _fix(3, T0 + 60, 10.0, 0.0))
    _finish(bridge)
    assert [f.name for f in rotation.files] == ["eva.rrd", "eva-0001.rrd"]
    second = _rows(rotation.files[1])
    assert "/terrain" in second and "/map/terrain" in second
    assert "battery" in second["/alarms/status"][-1]["TextDocument:text"][0]
    assert f"/map/devices/{DEV}/fix" in second


def test_shipped_limits_name_every_quantity_the_bridge_feeds() -> None:
    fed = {"fix_age_s", "hpl_m", "battery_fraction", "disk_free_gb", "cpu_temperature_c",
           "imu_status", "camera_status", "link_status", "integrity_status", "link_age_s",
           "path_deviation_m", "schedule_deviation_abs_s", "capture_state",
           "battery_monitor_status", "battery_shutting_down", "time_source",
           "time_uncertainty_s", "imu_calibrated"}  # fmt: skip
    assert {lim.quantity for lim in load_limits()} == fed


def test_a_command_on_the_wire_names_its_target_and_its_sender() -> None:
    """Commands carry the sender in their header (a GUI, the ground), the target in the key:
    the bridge takes them as they are, where a device stream must name its own device."""
    from horizon_nav.ground.bridge import _decode
    from horizon_nav.msgs.encoding import encode
    from horizon_nav.msgs.errors import MalformedMessage

    locate = pb.Locate(header=convert.make_header("gui-7", 1, int(T0 * 1e9)), request_id="r-1")
    payload, encoding = encode(locate)
    got = _decode(f"horizon_nav/{DEV}/cmd/locate", payload, encoding)
    assert got.device_id == DEV and got.stream is Stream.CMD_LOCATE
    assert got.message.header.device_id == "gui-7"
    fix = _fix(1, T0, 0.0, 0.0)
    payload, encoding = encode(fix)
    with pytest.raises(MalformedMessage, match="says it is from device"):
        _decode("horizon_nav/other-device/fix", payload, encoding)


@pytest.mark.parametrize(("args", "says"), [
    (["--window-min", "0"], "--window-min 0: give the plots' window in minutes"),
    (["--rotate-mb", "0.5"], "--rotate-mb 0.5: give at least 1 MB per file"),
    (["--traverse", "missing.geojson"], "missing.geojson: not a readable JSON file"),
    (["--limits", "missing.toml"], "missing.toml: cannot read the limits file"),
])  # fmt: skip
def test_bad_ground_options_say_what_to_fix(
    args: list[str], says: str, tmp_path: Path, capsys: pytest.CaptureFixture[str]
) -> None:
    from horizon_nav.cli import main

    code = main(["ground", *args, "--record", str(tmp_path / "x.rrd"), "--duration-s", "1"])
    assert code == 2 and says in capsys.readouterr().err
