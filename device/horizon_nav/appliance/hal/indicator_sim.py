"""A simulated status indicator: records every pattern shown (with its time), and says what the
real LED and buzzer would be doing at any time through the same `PatternScheduler` as
`indicator_gpio`, so tests and the demo can check both the sequence of patterns and the
blinking."""

from __future__ import annotations

import logging
import time
from collections.abc import Mapping

from horizon_nav.appliance.hal.base import Clock, HalError, IndicatorPattern
from horizon_nav.appliance.hal.indicator_gpio import (
    CHANNELS,
    DEFAULT_PATTERNS,
    LineSequence,
    PatternScheduler,
)

log = logging.getLogger(__name__)


class SimIndicator:
    """An `Indicator` that keeps ``history``: (t_ns UTC, pattern) for each `show`, and an
    ``off`` at `close` (the real lines are switched off then). Time comes from ``clock`` (the
    system clock without one)."""

    def __init__(
        self,
        *,
        clock: Clock | None = None,
        patterns: Mapping[str, Mapping[str, LineSequence]] = DEFAULT_PATTERNS,
    ) -> None:
        self._clock = clock
        self._scheduler = PatternScheduler(patterns, channels=CHANNELS)
        self.history: list[tuple[int, str]] = []
        self._closed = False

    def _now_ns(self) -> int:
        return self._clock.now_ns() if self._clock is not None else time.time_ns()

    def show(self, pattern: IndicatorPattern) -> None:
        if self._closed:
            raise HalError("the simulated indicator is closed")
        t = self._now_ns()
        self._scheduler.show(pattern, t)
        self.history.append((t, pattern))
        log.debug("indicator: %s", pattern)

    @property
    def current(self) -> str:
        """The pattern shown last (``off`` before any)."""
        return self._scheduler.pattern

    @property
    def patterns_shown(self) -> list[str]:
        return [p for _, p in self.history]

    def levels(self, t_ns: int | None = None) -> dict[str, bool]:
        """What each line (``led``, ``led_error``, ``buzzer``) would be at ``t_ns`` (UTC, default
        now) under the current pattern."""
        return self._scheduler.levels(self._now_ns() if t_ns is None else t_ns)

    def close(self) -> None:
        if not self._closed:
            self._closed = True
            self.history.append((self._now_ns(), "off"))
            self._scheduler.show("off", self._now_ns())
