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


def test_any_exception_is_counted_the_thread_survives_and_a_fault_is_reported() -> None:
    """A bug or garbage from a backend (not a HalError) must not end the recorder thread."""
    import time

    bad = ImuSamples(np.array([0, 5 * MS]), np.full((2, 3), np.nan), np.zeros((2, 3)))
    script: list[object] = [ValueError("unpack: buffer too short"), bad,
                            RuntimeError("driver bug"), chunk(0, 5), chunk(25, 5)]  # fmt: skip
    rec = ImuRecorder(ScriptedImu(script), poll_s=0.002).start()
    try:
        deadline = time.monotonic() + 5.0
        while rec.health().samples < 10 and time.monotonic() < deadline:
            time.sleep(0.005)
    finally:
        rec.stop()
    h = rec.health()
    assert h.samples == 10, "the recorder went on reading after three failed reads"
    assert h.read_errors == 3 and h.crashes == 3 and h.consecutive_errors == 0
    assert rec.fault() is None  # recovered


def test_three_failed_reads_in_a_row_are_a_fault_and_a_stall_is_a_dropout() -> None:
    rec = ImuRecorder(ScriptedImu([HalError("bus NACK")] * 3))
    for _ in range(3):
        rec.poll_once()
    fault = rec.fault()
    assert fault is not None and "3 IMU reads failed in a row" in fault and "NACK" in fault
    # Reads that go on bringing nothing, on the device's clock: a stall after stale_s.
    now = [0]
    rec = ImuRecorder(ScriptedImu([chunk(0, 5)]), now_ns=lambda: now[0])
    rec.poll_once()
    for t_ms in (500, 900, 1200):
        now[0] = t_ms * MS
        rec.poll_once()
    stall = rec.stall()
    assert stall is not None and "1.2 s" in stall and rec.fault() is None
