"""Replay a capture bundle's IMU log as the clock passes its timestamps.

`ReplayImu.read` hands out, bit for bit, the bundle's samples (``imu.csv``) with
``last read < t_ns <= clock now``, so the state machine sees the recorded FIFO stream again.
Use it with a `SimClock` set to the bundle's star time (`replay_clock`); the first read then
returns the still window recorded before the star image. Once every sample has been handed
out, reads return None (as a sensor that stopped; logged once).
"""

from __future__ import annotations

import logging
import threading
from pathlib import Path

import numpy as np

from horizon_nav.appliance.hal.base import Clock, HalError, SelfTestResult
from horizon_nav.appliance.hal.clock_sim import SimClock
from horizon_nav.core.bundle import Bundle, BundleError, read_bundle
from horizon_nav.core.imu.samples import ImuSamples

log = logging.getLogger(__name__)


def load_replay_bundle(bundle: Bundle | str | Path, *, device: str) -> Bundle:
    """A `Bundle` as given, or read from its directory (`HalError` naming the problem)."""
    if isinstance(bundle, Bundle):
        return bundle
    try:
        return read_bundle(Path(bundle))
    except BundleError as exc:
        raise HalError(f"{device}: cannot replay {bundle}: {exc}") from exc


def replay_clock(bundle: Bundle, *, speed: float | None = None) -> SimClock:
    """A `SimClock` (manual, or ``speed`` x real time) reading the bundle's star time, the
    start of a replay."""
    return SimClock(bundle.info.star.t_ns, speed=speed)


class ReplayImu:
    """`Imu` replaying ``bundle``'s samples on ``clock`` (see the module docstring)."""

    def __init__(self, bundle: Bundle | str | Path, *, clock: Clock) -> None:
        self.bundle = load_replay_bundle(bundle, device="replay IMU")
        self.clock = clock
        self._samples = self.bundle.imu
        self.rate_hz = 1.0 / self._samples.median_period_s
        self.name = f"replay {self.bundle.info.imu_sensor}"
        self._next = 0
        self._lock = threading.Lock()
        self._closed = False
        self._ended_logged = False

    @property
    def remaining(self) -> int:
        """Samples not handed out yet."""
        return len(self._samples) - self._next

    def read(self) -> ImuSamples | None:
        if self._closed:
            raise HalError("replay IMU: read() after close(); open a new ReplayImu")
        now = self.clock.now_ns()
        s = self._samples
        with self._lock:
            end = int(np.searchsorted(s.t_ns, now, side="right"))
            start = self._next
            if end <= start:
                if start >= len(s) and not self._ended_logged:
                    self._ended_logged = True
                    log.warning(
                        "replay IMU: the bundle %s holds no samples after %d ns (clock at %d ns); "
                        "reads return None from here",
                        self.bundle.info.bundle_id,
                        int(s.t_ns[-1]),
                        now,
                    )
                return None
            self._next = end
        return ImuSamples(
            s.t_ns[start:end].copy(), s.gyro_rad_s[start:end].copy(),
            s.accel_m_s2[start:end].copy(),
        )  # fmt: skip

    def self_test(self) -> SelfTestResult:
        return SelfTestResult(
            ok=True,
            details={"samples": float(len(self._samples)), "rate_hz": self.rate_hz},
        )

    def close(self) -> None:
        self._closed = True
