"""The IMU recorder keeps a window of samples and counts read errors."""

from __future__ import annotations

import numpy as np

from horizon_nav.appliance.hal.base import HalError, SelfTestResult
from horizon_nav.appliance.imu_recorder import ImuRecorder
from horizon_nav.core.imu.samples import ImuSamples

MS = 1_000_000


class ScriptedImu:
    """Hands out prepared chunks (None, samples or an exception) one read at a time."""

    name = "scripted"
    rate_hz = 200.0

    def __init__(self, script: list[object]) -> None:
        self.script = list(script)

    def read(self) -> ImuSamples | None:
        item = self.script.pop(0) if self.script else None
        if isinstance(item, Exception):
            raise item
        return item  # type: ignore[return-value]

    def self_test(self) -> SelfTestResult:
        return SelfTestResult(True, {})

    def close(self) -> None:
        pass


def chunk(t0_ms: int, n: int) -> ImuSamples:
    t = (t0_ms + 5 * np.arange(n)) * MS
    return ImuSamples(t.astype(np.int64), np.full((n, 3), 0.01), np.tile([0, 0, 1.62], (n, 1)))


def test_window_spans_chunks_drops_repeats_and_old_samples() -> None:
    imu = ScriptedImu([chunk(0, 10), None, chunk(45, 10), HalError("bus NACK"), chunk(95, 4)])
    rec = ImuRecorder(imu, keep_s=0.05)
    for _ in range(5):
        rec.poll_once()
    w = rec.window(0, 200 * MS)
    assert w is not None
    assert np.all(np.diff(w.t_ns) > 0)  # the repeated 45 ms sample was dropped
    assert w.t_ns[-1] == 110 * MS
    assert w.t_ns[0] == 50 * MS  # the first chunk ended before keep_s: gone
    h = rec.health()
    assert h.read_errors == 1 and h.last_error == "bus NACK" and h.latest_t_ns == 110 * MS
    assert rec.window(500 * MS, 600 * MS) is None


def test_the_thread_drains_the_imu() -> None:
    imu = ScriptedImu([chunk(0, 5), chunk(25, 5)])
    rec = ImuRecorder(imu, poll_s=0.005).start()
    import time

    time.sleep(0.1)
    rec.stop()
    w = rec.window(0, 10**12)
    assert w is not None and len(w) == 10
