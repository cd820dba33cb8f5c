"""Streams the device forwards besides the capture's own: IMU batches and log records.

Both are drained by the service loop (one thread publishes: the Zenoh publishers are
declared lazily and are not shared across threads). `LogForwarder` is a logging handler that
only queues, so a record logged from any thread (or from the telemetry itself, when a
publication fails) never re-enters the publisher; the queue is bounded and counts what it had
to drop.
"""

from __future__ import annotations

import logging
import threading
from collections import deque
from collections.abc import Callable

from horizon_nav.appliance.imu_recorder import ImuRecorder
from horizon_nav.msgs import convert
from horizon_nav.msgs.v1 import messages_pb2 as pb

HeaderFn = Callable[[], pb.Header]


class ImuForwarder:
    """ImuBatch messages of the samples recorded since the previous batch, at most
    ``rate_hz`` batches a second (the ground station's IMU-rate plots)."""

    def __init__(self, recorder: ImuRecorder, sensor: str, *, rate_hz: float = 10.0) -> None:
        self.recorder = recorder
        self.sensor = sensor
        self.period_s = 1.0 / rate_hz
        self._last_t_ns: int | None = None
        self._last_sent_s = -1e9

    def due(self, now_s: float) -> bool:
        return now_s - self._last_sent_s >= self.period_s

    def batch(self, now_s: float, header: HeaderFn) -> pb.ImuBatch | None:
        """The next batch (None when nothing new was recorded)."""
        self._last_sent_s = now_s
        latest = self.recorder.health().latest_t_ns
        if latest is None or (self._last_t_ns is not None and latest <= self._last_t_ns):
            return None
        start = latest - 2_000_000_000 if self._last_t_ns is None else self._last_t_ns + 1
        s = self.recorder.window(start, latest)
        if s is None:
            return None
        self._last_t_ns = int(s.t_ns[-1])
        return convert.imu_batch_from_samples(s, header=header(), sensor=self.sensor)


class LogForwarder(logging.Handler):
    """Queues ``horizon_nav`` log records for the ``log`` stream: those the loggers let
    through (WARNING by default, INFO with ``-v``); levels are left as the CLI set them, so
    the console shows no more than before."""

    def __init__(self, *, level: int = logging.INFO, capacity: int = 256) -> None:
        super().__init__(level)
        self._records: deque[logging.LogRecord] = deque(maxlen=capacity)
        self._lock = threading.Lock()
        self.dropped = 0

    def emit(self, record: logging.LogRecord) -> None:
        with self._lock:
            if len(self._records) == self._records.maxlen:
                self.dropped += 1
            self._records.append(record)

    def drain(self, header: HeaderFn) -> list[pb.Log]:
        with self._lock:
            records = list(self._records)
            self._records.clear()
        out = []
        for r in records:
            try:
                out.append(convert.log_from_record(r, header=header()))
            except Exception:  # a record that cannot be formatted is not worth a crash
                self.dropped += 1
        return out

    def install(self, logger_name: str = "horizon_nav") -> None:
        logging.getLogger(logger_name).addHandler(self)

    def uninstall(self, logger_name: str = "horizon_nav") -> None:
        logging.getLogger(logger_name).removeHandler(self)
