"""Keeps the IMU's recent samples while the rest of the device blocks on exposures and solves.

A thread drains the `Imu` every ``poll_s`` (an ICM-42688 FIFO holds under a second at 200 Hz,
so it must be read while the star exposure integrates) into a buffer of the last
``keep_s`` seconds. The thread is supervised: a read that raises anything (a bus error, a
garbage frame, a bug) is counted and kept, the thread backs off (doubling up to
``max_backoff_s``) and goes on; it never dies silently. `health()` reports the counts and
`fault()` says when a press can no longer trust the IMU (reads failing in a row, or samples
that stopped coming while the reads go on).
"""

from __future__ import annotations

import logging
import threading
import time
from collections import deque
from collections.abc import Callable
from dataclasses import dataclass

import numpy as np

from horizon_nav.appliance.hal.base import HalError, Imu
from horizon_nav.core.imu.samples import ImuDataError, ImuSamples

log = logging.getLogger(__name__)
S = 1_000_000_000
STEP_BACK_NS = S // 2  # samples this much older than the buffer: the clock was set back


@dataclass(frozen=True)
class RecorderHealth:
    """``read_errors``: reads that raised (``crashes`` of them not a `HalError`: a bug or
    garbage); ``consecutive_errors`` since the last good read; ``latest_t_ns``: the newest
    sample; ``stalled_s``: how long reads have returned nothing (0 while samples come)."""

    samples: int
    latest_t_ns: int | None
    read_errors: int
    last_error: str | None
    crashes: int = 0
    consecutive_errors: int = 0
    stalled_s: float = 0.0
    running: bool = True


@dataclass(frozen=True)
class RecorderOptions:
    """``poll_s`` between reads, ``keep_s`` of samples kept; a fault after ``fault_errors``
    failed reads in a row or ``stale_s`` of reads that bring nothing; the back-off after a
    failed read doubles from ``poll_s`` up to ``max_backoff_s``."""

    poll_s: float = 0.02
    keep_s: float = 120.0
    fault_errors: int = 3
    stale_s: float = 1.0
    max_backoff_s: float = 1.0


def _check(got: ImuSamples) -> None:
    """A backend's batch re-checked (a glitching sensor or driver may hand garbage)."""
    t = np.asarray(got.t_ns)
    g, a = np.asarray(got.gyro_rad_s), np.asarray(got.accel_m_s2)
    if t.ndim != 1 or g.shape != (len(t), 3) or a.shape != (len(t), 3):
        raise ImuDataError(f"IMU batch of shapes {t.shape}, {g.shape}, {a.shape}")
    if not (np.isfinite(g).all() and np.isfinite(a).all()):
        raise ImuDataError("IMU batch holds NaN or inf (the sensor glitched)")
    if len(t) > 1 and np.any(np.diff(t) <= 0):
        raise ImuDataError("IMU batch times are not increasing")


class ImuRecorder:
    def __init__(self, imu: Imu, *, poll_s: float = 0.02, keep_s: float = 120.0,
                 now_ns: Callable[[], int] | None = None,
                 options: RecorderOptions | None = None) -> None:  # fmt: skip
        self.imu = imu
        self.options = options or RecorderOptions(poll_s=poll_s, keep_s=keep_s)
        self.poll_s = self.options.poll_s
        self.keep_ns = int(self.options.keep_s * 1e9)
        self._now_ns = now_ns or time.monotonic_ns  # the device clock (the stall's timebase)
        self._chunks: deque[ImuSamples] = deque()
        self._lock = threading.Lock()
        self._stop = threading.Event()
        self._thread: threading.Thread | None = None
        self._errors = 0
        self._crashes = 0
        self._consecutive = 0
        self._last_error: str | None = None
        self._last_poll_ns: int | None = None  # device time of the last read attempt
        self._last_data_ns: int | None = None  # ... and of the last read that brought samples
        self.clock_steps = 0  # times the sample clock stepped back (the buffer restarted)

    def start(self) -> ImuRecorder:
        self._thread = threading.Thread(target=self._run, name="imu-recorder", daemon=True)
        self._thread.start()
        return self

    def running(self) -> bool:
        """Whether the recorder's thread drains the IMU (False: the caller polls it)."""
        return self._thread is not None and self._thread.is_alive()

    def keep_at_least(self, seconds: float) -> int:
        """Keep at least ``seconds`` of samples from now on (a calibration session needs its
        whole span); returns the previous ``keep_ns``, to restore it afterwards."""
        previous = self.keep_ns
        self.keep_ns = max(self.keep_ns, int(seconds * 1e9))
        return previous

    def stop(self) -> None:
        self._stop.set()
        if self._thread is not None:
            self._thread.join(timeout=2.0)

    def poll_once(self) -> int:
        """Drain the IMU once (the thread calls this; tests may call it directly). Never
        raises: a failure is counted, logged and returned as 0 samples."""
        now = self._now_ns()
        try:
            got = self.imu.read()
            if got is not None and len(got) > 0:
                _check(got)
        except Exception as exc:  # supervised: the thread must outlive any read
            self._failed(exc)
            return 0
        with self._lock:
            self._last_poll_ns = now
            self._consecutive = 0
            if got is None or len(got) == 0:
                return 0
            if self._chunks and got.t_ns[0] < self._chunks[-1].t_ns[-1] - STEP_BACK_NS:
                back_s = (int(self._chunks[-1].t_ns[-1]) - int(got.t_ns[0])) / S
                log.warning("IMU time stepped back by %.1f s (the clock was set): the "
                            "buffer starts again; a press across the step fails",
                            back_s)  # fmt: skip
                self._chunks.clear()
                self.clock_steps += 1
            if self._chunks and got.t_ns[0] <= self._chunks[-1].t_ns[-1]:
                keep = got.t_ns > self._chunks[-1].t_ns[-1]  # overlap: drop repeats
                got = ImuSamples(got.t_ns[keep], got.gyro_rad_s[keep], got.accel_m_s2[keep])
                if len(got) == 0:
                    return 0
            self._last_data_ns = now
            self._chunks.append(got)
            horizon = int(got.t_ns[-1]) - self.keep_ns
            while self._chunks and int(self._chunks[0].t_ns[-1]) < horizon:
                self._chunks.popleft()
        return len(got)

    def _failed(self, exc: Exception) -> None:
        crash = not isinstance(exc, HalError)
        with self._lock:
            self._errors += 1
            self._crashes += int(crash)
            self._consecutive += 1
            first = self._last_error != str(exc)
            self._last_error = f"{type(exc).__name__}: {exc}" if crash else str(exc)
        if crash and first:
            log.exception("IMU read raised an unexpected error (the recorder goes on)")
        elif first:
            log.warning("IMU read failed: %s", exc)

    def _run(self) -> None:
        while not self._stop.is_set():
            self.poll_once()
            with self._lock:
                k = self._consecutive
            wait = self.poll_s if k == 0 else min(self.poll_s * 2.0**k,
                                                  self.options.max_backoff_s)  # fmt: skip
            self._stop.wait(wait)

    def window(self, t0_ns: int, t1_ns: int) -> ImuSamples | None:
        """Samples with t0 <= t <= t1 (None when fewer than 2)."""
        with self._lock:
            chunks = list(self._chunks)
        if not chunks:
            return None
        t = np.concatenate([c.t_ns for c in chunks])
        m = (t >= t0_ns) & (t <= t1_ns)
        if int(m.sum()) < 2:
            return None
        g = np.concatenate([c.gyro_rad_s for c in chunks])[m]
        a = np.concatenate([c.accel_m_s2 for c in chunks])[m]
        return ImuSamples(t[m], g, a)

    def health(self) -> RecorderHealth:
        with self._lock:
            n = sum(len(c) for c in self._chunks)
            latest = int(self._chunks[-1].t_ns[-1]) if self._chunks else None
            stalled = 0.0
            if self._last_poll_ns is not None and self._last_data_ns is not None:
                stalled = max(0.0, (self._last_poll_ns - self._last_data_ns) / S)
            running = self._thread is None or self._thread.is_alive()
            return RecorderHealth(n, latest, self._errors, self._last_error, self._crashes,
                                  self._consecutive, stalled, running)  # fmt: skip

    def fault(self) -> str | None:
        """Why the IMU cannot be trusted now: reads failing, or the recorder gone (None:
        it can). A stall (reads that bring nothing) is `stall`."""
        h = self.health()
        if not h.running and not self._stop.is_set():
            return "the IMU recorder stopped"
        if h.consecutive_errors >= self.options.fault_errors:
            return f"{h.consecutive_errors} IMU reads failed in a row ({h.last_error})"
        return None

    def stall(self) -> str | None:
        """Why the samples stopped: reads go on but bring nothing for ``stale_s`` (None:
        they come)."""
        h = self.health()
        if h.stalled_s > self.options.stale_s:
            return f"no IMU samples for {h.stalled_s:.1f} s (the sensor stalled)"
        return None
