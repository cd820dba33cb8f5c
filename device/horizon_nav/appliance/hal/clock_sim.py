"""A simulated clock: time that moves only when told to (manual), or faster than real time.

`SimClock` implements `Clock` for the sim and replay backends, so a whole capture (seconds of
slew, exposures, IMU FIFO reads) runs as fast as the computer can render it:

* manual (``speed=None``, the default): time stands still until `advance` or `sleep` moves it;
  ``sleep(s)`` returns at once, ``s`` later in simulated time.
* fast (``speed=k``): simulated time flows at ``k`` times real time on its own; ``sleep(s)``
  blocks for ``s / k`` real seconds. ``advance`` still jumps ahead.

``now_ns`` is UTC ns from ``start_ns``; ``monotonic_ns`` counts simulated time since the clock
was made (it never steps back, also across `set_ns`). Thread-safe. ``with clock.paused():``
stops the flow while the simulator itself works (ray tracing a frame takes real seconds that
no camera would spend), so a fast clock's captures do not depend on the computer's load.
"""

from __future__ import annotations

import contextlib
import math
import threading
import time
from collections.abc import Iterator


class SimClock:
    """`Clock` in simulated time; see the module docstring.

    ``start_ns``: UTC ns the clock reads at creation. ``speed``: None for manual time, or the
    factor (> 0) by which simulated time outruns real time.
    """

    name = "sim"

    def __init__(self, start_ns: int, *, speed: float | None = None) -> None:
        if speed is not None and not (math.isfinite(speed) and speed > 0.0):
            raise ValueError(f"speed must be None (manual) or a finite factor > 0, got {speed!r}")
        self.speed = speed
        self._lock = threading.Lock()
        self._wall_origin_ns = int(start_ns)
        self._advanced_ns = 0
        self._real0_ns = time.monotonic_ns()
        self._pauses = 0  # nested paused() blocks
        self._paused_real_ns = 0  # real time the flow stopped at

    def _elapsed_ns(self) -> int:
        """Simulated ns since creation (caller holds the lock)."""
        flowed = 0
        if self.speed is not None:
            real = self._paused_real_ns if self._pauses else time.monotonic_ns()
            flowed = round((real - self._real0_ns) * self.speed)
        return self._advanced_ns + flowed

    @contextlib.contextmanager
    def paused(self) -> Iterator[None]:
        """Simulated time stands still inside the block (fast mode; manual time is still)."""
        with self._lock:
            if self._pauses == 0:
                self._paused_real_ns = time.monotonic_ns()
            self._pauses += 1
        try:
            yield
        finally:
            with self._lock:
                self._pauses -= 1
                if self._pauses == 0:  # the flow resumes where it stopped
                    self._real0_ns += time.monotonic_ns() - self._paused_real_ns

    def now_ns(self) -> int:
        with self._lock:
            return self._wall_origin_ns + self._elapsed_ns()

    def monotonic_ns(self) -> int:
        with self._lock:
            return self._elapsed_ns()

    def advance(self, seconds: float) -> None:
        """Move simulated time ``seconds`` (>= 0) ahead at once."""
        if not (math.isfinite(seconds) and seconds >= 0.0):
            raise ValueError(
                f"advance(seconds) needs a finite value >= 0, got {seconds!r}; simulated time "
                "never runs backwards (use set_ns to restart the wall clock elsewhere)"
            )
        with self._lock:
            self._advanced_ns += round(seconds * 1e9)

    def advance_to(self, t_ns: int) -> None:
        """Advance until ``now_ns() >= t_ns`` (nothing when already there)."""
        with self._lock:
            behind = int(t_ns) - (self._wall_origin_ns + self._elapsed_ns())
            if behind > 0:
                self._advanced_ns += behind

    def set_ns(self, t_ns: int) -> None:
        """Set the wall time to ``t_ns`` UTC ns (a time step, as when the system clock is
        corrected; ``monotonic_ns`` is unaffected)."""
        with self._lock:
            self._wall_origin_ns = int(t_ns) - self._elapsed_ns()

    def sleep(self, seconds: float) -> None:
        """Manual: advance by ``seconds`` and return at once. Fast: block ``seconds / speed``
        real seconds. Zero or negative: return at once."""
        if seconds != seconds:  # NaN
            raise ValueError("sleep(seconds): got NaN; pass a finite number of seconds")
        if seconds <= 0.0:
            return
        if self.speed is None:
            self.advance(seconds)
        else:
            time.sleep(seconds / self.speed)
