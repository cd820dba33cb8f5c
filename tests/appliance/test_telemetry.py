"""Telemetry on loopback: two Zenoh sessions in one process, multicast scouting off."""

from __future__ import annotations

import socket
import time

import pytest
import zenoh

from horizon_nav.appliance.config import ZenohSection
from horizon_nav.appliance.telemetry import Telemetry, zenoh_config
from horizon_nav.msgs.convert import make_header
from horizon_nav.msgs.encoding import decode, encode
from horizon_nav.msgs.keys import Stream
from horizon_nav.msgs.v1 import messages_pb2 as pb

DEVICE = "hn-test"


def _free_port() -> int:
    with socket.socket() as s:
        s.bind(("127.0.0.1", 0))
        return int(s.getsockname()[1])


def _wait(cond, timeout_s: float = 5.0) -> bool:  # type: ignore[no-untyped-def]
    end = time.monotonic() + timeout_s
    while time.monotonic() < end:
        if cond():
            return True
        time.sleep(0.02)
    return False


@pytest.fixture
def link():  # type: ignore[no-untyped-def]
    port = _free_port()
    device = Telemetry(ZenohSection(listen=(f"tcp/127.0.0.1:{port}",)), DEVICE)
    peer = zenoh.open(zenoh_config(ZenohSection(listen=(), connect=(f"tcp/127.0.0.1:{port}",))))
    time.sleep(0.3)  # let the sessions connect
    yield device, peer
    peer.close()
    device.close()


def _state(seq: int, message: str) -> pb.State:
    return pb.State(header=make_header(DEVICE, seq, 1_800_000_000_000_000_000 + seq),
                    state=pb.CAPTURE_STATE_SLEW, message=message, attempt=1,
                    since_t_ns=1_800_000_000_000_000_000)  # fmt: skip


def test_published_state_arrives_typed_and_a_late_joiner_gets_the_latest(link) -> None:  # type: ignore[no-untyped-def]
    device, peer = link
    got: list[pb.State] = []

    def on_state(sample):  # type: ignore[no-untyped-def]
        got.append(decode(sample.payload.to_bytes(), sample.encoding, pb.State))

    sub = peer.declare_subscriber(f"horizon_nav/{DEVICE}/state", on_state)
    time.sleep(0.2)
    device.publish(Stream.STATE, _state(1, "turn left"))
    device.publish(Stream.STATE, _state(2, "hold still"))
    assert _wait(lambda: len(got) == 2), got
    assert [s.message for s in got] == ["turn left", "hold still"]
    sub.undeclare()
    # A late joiner asks the device's queryable for the current state.
    replies = list(peer.get(f"horizon_nav/{DEVICE}/**", timeout=3.0))
    states = [decode(r.ok.payload.to_bytes(), r.ok.encoding, pb.State) for r in replies if r.ok]
    assert [s.message for s in states] == ["hold still"]


def test_commands_are_queued_and_malformed_ones_counted(link) -> None:  # type: ignore[no-untyped-def]
    device, peer = link
    locate = pb.Locate(header=make_header("gui-1", 1, 1_800_000_000_000_000_000),
                       request_id="r1", azimuth_hint_deg=200.0)  # fmt: skip
    payload, enc = encode(locate)
    key = f"horizon_nav/{DEVICE}/cmd/locate"
    peer.put(key, payload, encoding=zenoh.Encoding(enc))
    peer.put(key, b"\x00garbage\xff", encoding=zenoh.Encoding(enc))  # undecodable
    fix_payload, fix_enc = encode(pb.Fix(header=make_header("gui-1", 2, 1), ok=False,
                                         reason="x", failure=pb.FAILURE_KIND_SOLVE))  # fmt: skip
    peer.put(key, fix_payload, encoding=zenoh.Encoding(fix_enc))  # a Fix is not a Locate
    assert _wait(lambda: device.malformed == 2)
    cmd = device.commands.get(timeout=2.0)
    assert cmd.stream is Stream.CMD_LOCATE and cmd.message.request_id == "r1"
    assert device.commands.empty()


def test_a_taken_port_is_a_clear_error() -> None:
    port = _free_port()
    first = Telemetry(ZenohSection(listen=(f"tcp/127.0.0.1:{port}",)), DEVICE)
    try:
        with pytest.raises(OSError, match=r"zenoh\.listen"):
            Telemetry(ZenohSection(listen=(f"tcp/127.0.0.1:{port}",)), DEVICE)
    finally:
        first.close()


def test_slew_guidance_rides_on_the_state_message() -> None:
    import math

    from horizon_nav.appliance.capture import CaptureState, Phase
    from horizon_nav.appliance.capture.model import Guide
    from horizon_nav.appliance.service import state_message

    s = CaptureState(phase=Phase.SLEW, since_ns=5, capture_id="cap-1", attempt=1,
                     message="turn left", target_azimuth_rad=math.radians(350.0))  # fmt: skip
    g = Guide("cap-1", math.radians(-30.0), math.radians(-40.0), too_fast=True)
    msg = state_message(s, make_header(DEVICE, 1, 10), guide=g)
    payload, _enc = encode(msg)  # validates
    back = decode(payload, _enc, pb.State)
    assert back.guidance.delta_azimuth_deg == pytest.approx(-30.0)
    assert back.guidance.too_fast and back.guidance.target_azimuth_deg == pytest.approx(350.0)
    idle = state_message(CaptureState(), make_header(DEVICE, 2, 10), guide=g)
    assert not idle.HasField("guidance")


def _locate_result(integrity: object) -> dict[str, object]:
    """Shaped like core.locate_bundle's result, with its ``integrity`` object."""
    return {"ok": True, "reason": None, "lat_deg": 25.5, "lon_deg": 30.5, "height_m": -1843.0,
            "position_body_m": [1346321.0, 790512.0, 747005.0],
            "covariance_enu_m2": [[4.0, 0.5, 0.0], [0.5, 6.25, 0.0], [0.0, 0.0, 1.0]],
            "stages": {"solve": {"ok": True, "method": "tdlt"}}, "elapsed_s": {"total": 3.0},
            "integrity": integrity}  # fmt: skip


def test_a_fix_carries_its_integrity_and_a_bad_one_does_not_lose_the_fix(
    caplog: pytest.LogCaptureFixture,
) -> None:
    from types import SimpleNamespace

    from horizon_nav.appliance.service import TelemetryPublisher

    sent: list[tuple[Stream, object]] = []
    tel = SimpleNamespace(publish=lambda stream, msg: sent.append((stream, msg)))
    pub = TelemetryPublisher(tel, DEVICE, SimpleNamespace(now_ns=lambda: 10), "moon")  # type: ignore[arg-type]
    good = {"status": "ambiguous", "hpl_m": 812.5, "integrity_risk": 1e-5,
            "test_statistic": 1012.0, "threshold": 1071.75, "dof": 978,
            "reason": "two valleys", "hypotheses": [
                {"lat_deg": 25.5, "lon_deg": 30.5, "cost": 0.5,
                 "covariance_enu_m2": [[4.0, 0.5], [0.5, 6.25]]},
                {"lat_deg": 25.504, "lon_deg": 30.497, "cost": None,
                 "covariance_enu_m2": None}]}  # fmt: skip
    pub("fix", ("b-1", _locate_result(good), 5))
    pub("fix", ("b-2", _locate_result({**good, "status": "fault"}), 5))  # fault on an ok fix
    pub("fix", ("b-3", _locate_result(None), 5))
    fixes = [decode(*encode(m), pb.Fix) for s, m in sent if s is Stream.FIX]
    assert [f.bundle_id for f in fixes] == ["b-1", "b-2", "b-3"]
    g = fixes[0].integrity
    assert g.status == pb.INTEGRITY_STATUS_AMBIGUOUS and g.hpl_m == 812.5
    assert len(g.hypotheses) == 2 and not g.hypotheses[1].HasField("cost")
    assert not fixes[1].HasField("integrity") and not fixes[2].HasField("integrity")
    assert "integrity cannot be sent" in caplog.text and pub.errors == 0
