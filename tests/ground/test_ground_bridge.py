"""The live bridge: the demo's device on loopback, the bridge recording it, read back."""

from __future__ import annotations

import socket
import threading
import time
from pathlib import Path

import pytest
import zenoh

from horizon_nav.appliance.config import ZenohSection
from horizon_nav.appliance.telemetry import zenoh_config
from horizon_nav.cli import main


def _free_port() -> int:
    with socket.socket() as s:
        s.bind(("127.0.0.1", 0))
        return int(s.getsockname()[1])


@pytest.mark.usefixtures("builtin_cache")
def test_the_bridge_records_a_live_press_and_survives_garbage(tmp_path: Path) -> None:
    import rerun as rr
    import rerun.chunk as rc

    from horizon_nav.ground.bridge import run_bridge

    endpoint = f"tcp/127.0.0.1:{_free_port()}"
    rrd = tmp_path / "live.rrd"
    rec = rr.RecordingStream("test-ground")
    rec.save(str(rrd))
    session = zenoh.open(zenoh_config(ZenohSection(listen=(), connect=(endpoint,))))
    stop = threading.Event()
    result: dict[str, object] = {}

    def bridge_thread() -> None:
        result["bridge"] = run_bridge(session, rec, stop, catch_up=False)

    t = threading.Thread(target=bridge_thread)
    t.start()
    try:
        code = main(["demo", "--out", str(tmp_path / "demo"), "--zenoh-listen", endpoint,
                     "--no-terrain-plots"])  # fmt: skip
        assert code == 0
        # Garbage on a device stream: counted and dropped.
        session.put("horizon_nav/demo/fix", b"\x00\xffnot protobuf",
                    encoding=zenoh.Encoding("application/protobuf;horizon_nav.v1.Fix"))  # fmt: skip
        time.sleep(0.5)
    finally:
        stop.set()
        t.join(timeout=10)
        session.close()
        rec.flush()
        rec.disconnect()  # finish the file (its footer)
    bridge = result["bridge"]
    assert bridge.malformed >= 1 and bridge.received > 5  # type: ignore[attr-defined]
    seen = {str(ch.entity_path) for ch in rc.RrdReader(str(rrd)).stream()}
    for entity in ("/devices/demo/state", "/devices/demo/fix", "/devices/demo/track",
                   "/devices/demo/image/horizon", "/bridge/log"):  # fmt: skip
        assert entity in seen, sorted(seen)
