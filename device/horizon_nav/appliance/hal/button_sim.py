"""A simulated press-to-locate button: presses scripted at given times, or made by `press` /
`long_press` (tests, the demo, another thread).

It reports what the real (debounced) button reports for the same press: ``press`` at the start,
``long_press`` at start + ``long_press_s`` when the press lasts longer than that, ``release`` at
the end; each event is handed out by `poll` once its time has come. A press that starts while
the button is still held (a storm of `press` calls, overlapping scripted presses) extends the
hold, as on the real button: one press, at most one long press, one release at the end. Time
comes from a `Clock` (a simulated clock whose ``sleep`` advances it makes `poll` instant);
without one, the system clock, and a `press` from another thread wakes a waiting `poll`.
"""

from __future__ import annotations

import heapq
import itertools
import threading
import time
from dataclasses import dataclass
from typing import Literal

from horizon_nav.appliance.hal.base import ButtonEvent, Clock, HalError

EventKind = Literal["press", "release", "long_press"]

_SLICE_S = 0.05
"""With an injected clock and nothing scheduled, `poll` sleeps in slices this long (clock
time) so that a `press` from another thread is seen soon."""


@dataclass(frozen=True)
class SimButtonOptions:
    """``presses``: (start_s, duration_s) pairs, start relative to when the button is made.
    ``long_press_s``: as the real button's. ``press_duration_s``: `press`'s default length."""

    presses: tuple[tuple[float, float], ...] = ()
    long_press_s: float = 2.0
    press_duration_s: float = 0.15


class SimButton:
    """A `Button` driven by a script or by calls (module doc)."""

    def __init__(self, options: SimButtonOptions | None = None, *, clock: Clock | None = None):
        self.options = o = options or SimButtonOptions()
        self._clock = clock
        self._cond = threading.Condition()
        self._queue: list[tuple[int, int, EventKind]] = []
        self._seq = itertools.count()
        self._closed = False
        self._hold: tuple[int, int, bool] | None = None  # (press, release, long press?) ns
        t0 = self._now_ns()
        for start_s, duration_s in sorted(o.presses):
            self._schedule(t0 + round(start_s * 1e9), duration_s)

    def _now_ns(self) -> int:
        return self._clock.now_ns() if self._clock is not None else time.time_ns()

    def _schedule(self, t_ns: int, duration_s: float) -> None:
        if duration_s <= 0:
            raise ValueError(f"a press lasts > 0 s, got {duration_s}")
        end_ns = t_ns + round(duration_s * 1e9)
        long_ns = round(self.options.long_press_s * 1e9)
        with self._cond:
            if self._hold is not None and t_ns < self._hold[1]:  # still held: extend the hold
                start, old_end, long_sent = self._hold
                end_ns = max(end_ns, old_end)
                self._queue = [e for e in self._queue if not (e[2] == "release" and e[1] == -1)]
                heapq.heapify(self._queue)
            else:
                start, long_sent = t_ns, False
                heapq.heappush(self._queue, (t_ns, next(self._seq), "press"))
            if not long_sent and end_ns - start > long_ns:
                heapq.heappush(self._queue, (start + long_ns, next(self._seq), "long_press"))
                long_sent = True
            # the pending release is marked by sequence -1 (there is at most one)
            heapq.heappush(self._queue, (end_ns, -1, "release"))
            self._hold = (start, end_ns, long_sent)
            self._cond.notify_all()

    def press(self, duration_s: float | None = None) -> None:
        """A press starting now, ``duration_s`` long (default ``press_duration_s``)."""
        self._schedule(self._now_ns(), duration_s or self.options.press_duration_s)

    def long_press(self) -> None:
        """A press held 0.5 s past ``long_press_s``."""
        self._schedule(self._now_ns(), self.options.long_press_s + 0.5)

    @property
    def pending(self) -> int:
        """Events scheduled and not yet handed out."""
        with self._cond:
            return len(self._queue)

    def _take_due(self, now_ns: int) -> list[ButtonEvent]:
        out = []
        while self._queue and self._queue[0][0] <= now_ns:
            t, _, kind = heapq.heappop(self._queue)
            out.append(ButtonEvent(kind=kind, t_ns=t))
        return out

    def poll(self, timeout_s: float) -> list[ButtonEvent]:
        if self._closed:
            raise HalError("the simulated button is closed")
        deadline = self._now_ns() + round(max(0.0, timeout_s) * 1e9)
        while True:
            with self._cond:
                now = self._now_ns()
                due = self._take_due(now)
                if due or now >= deadline:
                    return due
                wait_ns = deadline - now
                if self._queue:
                    wait_ns = min(wait_ns, self._queue[0][0] - now)
                if self._clock is None:
                    self._cond.wait(wait_ns / 1e9)
                    continue
                if not self._queue:
                    wait_ns = min(wait_ns, round(_SLICE_S * 1e9))
            self._clock.sleep(max(wait_ns, 1_000) / 1e9)
            if self._now_ns() <= now:
                # The clock did not move (a simulated clock stepped by someone else, or coarser
                # than the wait): hand out what is due rather than spin.
                with self._cond:
                    return self._take_due(self._now_ns())

    def close(self) -> None:
        self._closed = True
