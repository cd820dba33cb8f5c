"""The Zenoh router killed and restarted in the middle of a press: the capture completes
(telemetry never stops a press), the device reconnects by itself, and a ground station that
comes back with the router catches up on the press from the device's queryable."""

from __future__ import annotations

import json
import socket
import time
from pathlib import Path

import pytest
import zenoh

from horizon_nav.appliance.capture import Phase
from horizon_nav.appliance.capture.model import Press
from horizon_nav.appliance.config import ZenohSection
from horizon_nav.appliance.service import TelemetryPublisher
from horizon_nav.appliance.telemetry import Telemetry, zenoh_config
from horizon_nav.batch.soak import SoakOptions, _replay_runner
from horizon_nav.msgs.encoding import decode_sample


def _port() -> int:
    with socket.socket() as s:
        s.bind(("127.0.0.1", 0))
        return int(s.getsockname()[1])


def _router(endpoint: str) -> zenoh.Session:
    conf = zenoh.Config()
    conf.insert_json5("mode", json.dumps("router"))
    conf.insert_json5("listen/endpoints", json.dumps([endpoint]))
    conf.insert_json5("scouting/multicast/enabled", "false")
    return zenoh.open(conf)


def _catch_up(endpoint: str, deadline_s: float = 15.0) -> dict[str, object]:
    """A ground session through the router: the device's latest messages by stream."""
    ground = zenoh.open(zenoh_config(ZenohSection(mode="client", listen=(),
                                                  connect=(endpoint,))))  # fmt: skip
    got: dict[str, object] = {}
    try:
        end = time.monotonic() + deadline_s
        while time.monotonic() < end and "fix" not in got:
            for reply in ground.get("horizon_nav/soak/**", timeout=1.0):
                if reply.ok is not None:
                    key = str(reply.ok.key_expr)
                    got[key.split("/", 2)[2]] = decode_sample(
                        key, reply.ok.payload.to_bytes(), reply.ok.encoding
                    )
            time.sleep(0.2)
    finally:
        ground.close()
    return got


@pytest.mark.slow
def test_a_router_restart_mid_press_loses_neither_the_capture_nor_the_telemetry(
    recorded_press, tmp_path: Path
) -> None:  # type: ignore[no-untyped-def]
    bundle, setup = recorded_press
    endpoint = f"tcp/127.0.0.1:{_port()}"
    router = _router(endpoint)
    runner, loop, _none = _replay_runner(bundle, setup, tmp_path,
                                         SoakOptions(presses=1, telemetry=False))  # fmt: skip
    telemetry = Telemetry(ZenohSection(mode="peer", listen=(), connect=(endpoint,)), "soak")
    runner.publish = TelemetryPublisher(telemetry, "soak", loop.clock, setup.terrain.body)
    try:
        runner.load_star_database()
        loop.rewind()
        runner.poll([Press()])
        killed = restarted = False
        turns_since_kill = 0
        for _ in range(20_000):
            if runner.state.phase in (Phase.FIX, Phase.FAILED):
                break
            if runner.state.phase is Phase.SLEW and not killed:
                router.close()  # the router dies mid-press: guidance goes nowhere
                killed = True
            turns_since_kill += killed
            if killed and not restarted and turns_since_kill == 25:  # half a second later
                router = _router(endpoint)  # ... and comes back before the fix goes out
                restarted = True
                time.sleep(1.5)  # the device's connect retry (0.2-1 s) finds it
            loop.clock.advance(0.02)
            runner.poll()
        assert killed and restarted, runner.state.message
        assert any(s.phase is Phase.SLEW for s in runner.record.states)
        assert runner.state.phase is Phase.FIX, runner.state.message
        assert runner.record.bundle is not None and Path(runner.record.bundle).is_dir()
        seen = _catch_up(endpoint)
        assert {"state", "fix"} <= set(seen), seen.keys()
        fix = seen["fix"].message  # type: ignore[attr-defined]
        assert fix.ok and fix.bundle_id == runner.record.states[0].capture_id
    finally:
        runner.close()
        telemetry.close()
        router.close()
