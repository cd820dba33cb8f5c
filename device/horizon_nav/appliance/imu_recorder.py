"""Keeps the IMU's recent samples while the rest of the device blocks on exposures and solves.

A thread drains the `Imu` every ``poll_s`` (an ICM-42688 FIFO holds under a second at 200 Hz,
so it must be read while the star exposure integrates) into a buffer of the last
``keep_s`` seconds. Read errors are counted and kept, never raised into the thread's void:
`health()` reports them, and `window()` hands the capture its samples.
"""

from __future__ import annotations

import logging
import threading
from collections import deque
from dataclasses import dataclass

import numpy as np

from horizon_nav.appliance.hal.base import HalError, Imu
from horizon_nav.core.imu.samples import ImuSamples

log = logging.getLogger(__name__)


@dataclass(frozen=True)
class RecorderHealth:
    samples: int
    latest_t_ns: int | None
    read_errors: int
    last_error: str | None


class ImuRecorder:
    def __init__(self, imu: Imu, *, poll_s: float = 0.02, keep_s: float = 120.0) -> None:
        self.imu = imu
        self.poll_s = poll_s
        self.keep_ns = int(keep_s * 1e9)
        self._chunks: deque[ImuSamples] = deque()
        self._lock = threading.Lock()
        self._stop = threading.Event()
        self._thread: threading.Thread | None = None
        self._errors = 0
        self._last_error: str | None = None

    def start(self) -> ImuRecorder:
        self._thread = threading.Thread(target=self._run, name="imu-recorder", daemon=True)
        self._thread.start()
        return self

    def stop(self) -> None:
        self._stop.set()
        if self._thread is not None:
            self._thread.join(timeout=2.0)

    def poll_once(self) -> int:
        """Drain the IMU once (the thread calls this; tests may call it directly)."""
        try:
            got = self.imu.read()
        except HalError as exc:
            with self._lock:
                self._errors += 1
                self._last_error = str(exc)
            log.warning("IMU read failed: %s", exc)
            return 0
        if got is None or len(got) == 0:
            return 0
        with self._lock:
            if self._chunks and got.t_ns[0] <= self._chunks[-1].t_ns[-1]:
                keep = got.t_ns > self._chunks[-1].t_ns[-1]  # overlap: drop repeats
                got = ImuSamples(got.t_ns[keep], got.gyro_rad_s[keep], got.accel_m_s2[keep])
                if len(got) == 0:
                    return 0
            self._chunks.append(got)
            horizon = int(got.t_ns[-1]) - self.keep_ns
            while self._chunks and int(self._chunks[0].t_ns[-1]) < horizon:
                self._chunks.popleft()
        return len(got)

    def _run(self) -> None:
        while not self._stop.is_set():
            self.poll_once()
            self._stop.wait(self.poll_s)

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
            return RecorderHealth(n, latest, self._errors, self._last_error)
