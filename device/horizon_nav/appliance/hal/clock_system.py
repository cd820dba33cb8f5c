"""The device's real clock: wall time (UTC ns, from the system clock, which chrony or the GNSS
disciplines on the device), a monotonic clock for intervals, and a real sleep."""

from __future__ import annotations

import time


class SystemClock:
    """`Clock` on the host's clocks: ``now_ns`` is `time.time_ns` (UTC ns since the Unix
    epoch; it can step when the system time is corrected, so measure intervals with
    ``monotonic_ns``), ``monotonic_ns`` is `time.monotonic_ns` (arbitrary origin, never steps),
    ``sleep`` blocks the calling thread for ``seconds`` (negative or zero: returns at once)."""

    name = "system"

    def now_ns(self) -> int:
        return time.time_ns()

    def monotonic_ns(self) -> int:
        return time.monotonic_ns()

    def sleep(self, seconds: float) -> None:
        if seconds != seconds:  # NaN
            raise ValueError("sleep(seconds): got NaN; pass a finite number of seconds")
        if seconds > 0.0:
            time.sleep(seconds)
