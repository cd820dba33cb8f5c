"""Status LED(s) and buzzer on GPIO output lines (libgpiod v2), and the patterns they show.

Patterns are data (`DEFAULT_PATTERNS`): per line, a `LineSequence` of (level, duration_s) steps
from the moment the pattern is shown, repeated or played once and then held at ``after``.
`PatternScheduler` is the pure part: given a time, the level of every line and when the next
change is due, so the patterns are tested without hardware or threads. `GpioIndicator` drives
the lines from a small thread that sleeps until the scheduler's next change (or a new `show`).

Lines: ``led`` (the status LED), ``led_error`` (an optional second, red LED) and ``buzzer``
(an ACTIVE buzzer, one with its own oscillator, switched on and off; a passive piezo would need
PWM, which this does not do). The defaults:

========== ===================================== ===================================
pattern    LED                                   buzzer / red LED
========== ===================================== ===================================
off        off                                   off
idle       50 ms flash every 3 s (heartbeat)     off
busy       5 Hz blink                            off
attention  double flash every second              two short beeps, once
ok         steady on                             one short beep
error      triple flash every 1.1 s              one long beep; red LED steady on
========== ===================================== ===================================

Tested here: the scheduler, and `GpioIndicator` against a stand-in line request (which lines
are requested, levels set over time, everything off at close), and opening a missing chip.
Untested: real GPIO lines.
"""

from __future__ import annotations

import logging
import threading
import time
from collections.abc import Callable, Mapping
from dataclasses import dataclass
from typing import Any

from horizon_nav.appliance.hal.base import DeviceNotFound, HalError, IndicatorPattern

log = logging.getLogger(__name__)

CHANNELS = ("led", "led_error", "buzzer")


@dataclass(frozen=True)
class LineSequence:
    """A line's levels after a pattern starts: ``steps`` (on, duration_s) played in order,
    again and again when ``repeat``, else once and then ``after`` held. No steps: ``after``
    throughout (steady)."""

    steps: tuple[tuple[bool, float], ...] = ()
    repeat: bool = False
    after: bool = False

    def __post_init__(self) -> None:
        if any(d <= 0 for _, d in self.steps):
            raise ValueError(f"step durations must be > 0 s: {self.steps}")


STEADY_ON = LineSequence(after=True)
STEADY_OFF = LineSequence()

DEFAULT_PATTERNS: Mapping[str, Mapping[str, LineSequence]] = {
    "off": {},
    "idle": {"led": LineSequence(((True, 0.05), (False, 2.95)), repeat=True)},
    "busy": {"led": LineSequence(((True, 0.1), (False, 0.1)), repeat=True)},
    "attention": {
        "led": LineSequence(((True, 0.1), (False, 0.1), (True, 0.1), (False, 0.7)), repeat=True),
        "buzzer": LineSequence(((True, 0.08), (False, 0.08), (True, 0.08))),
    },
    "ok": {"led": STEADY_ON, "buzzer": LineSequence(((True, 0.15),))},
    "error": {
        "led": LineSequence(
            ((True, 0.08), (False, 0.08), (True, 0.08), (False, 0.08), (True, 0.08), (False, 0.7)),
            repeat=True,
        ),
        "led_error": STEADY_ON,
        "buzzer": LineSequence(((True, 0.6),)),
    },
}


def sequence_level(seq: LineSequence, elapsed_ns: int) -> tuple[bool, int | None]:
    """(level, elapsed ns of the next step boundary or None) ``elapsed_ns`` after the start."""
    if elapsed_ns < 0:
        raise ValueError(f"elapsed time must be >= 0, got {elapsed_ns} ns")
    durations = [round(d * 1e9) for _, d in seq.steps]
    total = sum(durations)
    if total == 0:
        return seq.after, None
    if elapsed_ns >= total and not seq.repeat:
        return seq.after, None
    cycle_start = (elapsed_ns // total) * total if seq.repeat else 0
    t = cycle_start
    for (level, _), d in zip(seq.steps, durations, strict=True):
        if elapsed_ns < t + d:
            return level, t + d
        t += d
    raise AssertionError("unreachable: elapsed_ns within the cycle")


class PatternScheduler:
    """Which level each line has at a time, for the pattern last shown (pure: time is an
    argument, ns on any monotonic clock). ``channels``: the lines fitted; patterns may drive
    others (a buzzer that is not there), which are left out."""

    def __init__(
        self,
        patterns: Mapping[str, Mapping[str, LineSequence]] = DEFAULT_PATTERNS,
        *,
        channels: tuple[str, ...] = CHANNELS,
    ) -> None:
        missing = {"off", "idle", "busy", "attention", "ok", "error"} - set(patterns)
        if missing:
            raise ValueError(f"patterns missing: {sorted(missing)}")
        for name, lines in patterns.items():
            unknown = set(lines) - set(CHANNELS) - set(channels)
            if unknown:
                raise ValueError(f"pattern {name!r} drives unknown lines {sorted(unknown)}")
        self.patterns = patterns
        self.channels = channels
        self.pattern: str = "off"
        self._t0_ns = 0

    def show(self, pattern: IndicatorPattern | str, t_ns: int) -> None:
        if pattern not in self.patterns:
            raise ValueError(f"unknown pattern {pattern!r}; known: {sorted(self.patterns)}")
        self.pattern = pattern
        self._t0_ns = t_ns

    def levels(self, t_ns: int) -> dict[str, bool]:
        elapsed = max(0, t_ns - self._t0_ns)
        lines = self.patterns[self.pattern]
        return {ch: sequence_level(lines.get(ch, STEADY_OFF), elapsed)[0] for ch in self.channels}

    def next_change_ns(self, t_ns: int) -> int | None:
        """The next step boundary after ``t_ns`` on any line (None: the levels are final)."""
        elapsed = max(0, t_ns - self._t0_ns)
        lines = self.patterns[self.pattern]
        boundaries = [
            b
            for ch in self.channels
            if (b := sequence_level(lines.get(ch, STEADY_OFF), elapsed)[1]) is not None
        ]
        return self._t0_ns + min(boundaries) if boundaries else None


@dataclass(frozen=True)
class GpioIndicatorOptions:
    """``chip_path``: the GPIO character device. ``led_line`` / ``led_error_line`` /
    ``buzzer_line``: offsets or names (None: not fitted). ``active_low``: per-line polarity
    for lines driven through a transistor that inverts. ``consumer``: shown by ``gpioinfo``."""

    chip_path: str = "/dev/gpiochip0"
    led_line: int | str = 27
    led_error_line: int | str | None = None
    buzzer_line: int | str | None = 22
    led_active_low: bool = False
    buzzer_active_low: bool = False
    consumer: str = "horizon-nav-indicator"


class GpioIndicator:
    """An `Indicator` on GPIO lines (module doc). ``request_lines``: ``gpiod.request_lines`` or
    a stand-in; ``monotonic_ns``: the clock the patterns run on."""

    def __init__(
        self,
        options: GpioIndicatorOptions | None = None,
        *,
        patterns: Mapping[str, Mapping[str, LineSequence]] = DEFAULT_PATTERNS,
        request_lines: Callable[..., Any] | None = None,
        monotonic_ns: Callable[[], int] = time.monotonic_ns,
    ) -> None:
        self.options = o = options or GpioIndicatorOptions()
        self.name = f"gpio-indicator:{o.chip_path}"
        self._monotonic_ns = monotonic_ns
        try:
            import gpiod
            from gpiod.line import Direction, Value
        except ImportError as exc:
            raise DeviceNotFound(
                f"indicator {self.name}: the gpiod (libgpiod v2) bindings are missing ({exc}); "
                "they are a project dependency: reinstall the environment (`uv sync`)"
            ) from exc
        self._on, self._off = Value.ACTIVE, Value.INACTIVE
        lines: dict[str, tuple[int | str, bool]] = {"led": (o.led_line, o.led_active_low)}
        if o.led_error_line is not None:
            lines["led_error"] = (o.led_error_line, o.led_active_low)
        if o.buzzer_line is not None:
            lines["buzzer"] = (o.buzzer_line, o.buzzer_active_low)
        self._lines = {ch: line for ch, (line, _) in lines.items()}
        config: dict[Any, Any] = {
            line: gpiod.LineSettings(
                direction=Direction.OUTPUT, output_value=Value.INACTIVE, active_low=low
            )
            for line, low in lines.values()
        }
        request = request_lines or gpiod.request_lines
        try:
            self._request = request(o.chip_path, config=config, consumer=o.consumer)
        except FileNotFoundError as exc:
            raise DeviceNotFound(
                f"indicator {self.name}: no GPIO chip {o.chip_path}; list the chips with "
                "`gpiodetect` and set GpioIndicatorOptions.chip_path"
            ) from exc
        except PermissionError as exc:
            raise DeviceNotFound(
                f"indicator {self.name}: no permission on {o.chip_path}; add the user to the "
                "'gpio' group"
            ) from exc
        except (OSError, ValueError) as exc:
            raise DeviceNotFound(
                f"indicator {self.name}: cannot request lines {list(config)} on {o.chip_path} "
                f"({exc}); check them with `gpioinfo` (another process or overlay may hold one)"
            ) from exc
        self._scheduler = PatternScheduler(patterns, channels=tuple(self._lines))
        self._applied: dict[str, bool] = dict.fromkeys(self._lines, False)
        self._cond = threading.Condition()
        self._stop = False
        self._error: BaseException | None = None
        self._thread = threading.Thread(target=self._run, name="indicator", daemon=True)
        self._thread.start()

    @property
    def pattern(self) -> str:
        return self._scheduler.pattern

    def _set(self, levels: Mapping[str, bool]) -> None:
        changed = {ch: lv for ch, lv in levels.items() if self._applied.get(ch) != lv}
        if changed:
            self._request.set_values(
                {self._lines[ch]: self._on if lv else self._off for ch, lv in changed.items()}
            )
            self._applied.update(changed)

    def _run(self) -> None:
        with self._cond:
            while not self._stop:
                now = self._monotonic_ns()
                try:
                    self._set(self._scheduler.levels(now))
                except OSError as exc:
                    self._error = exc
                    log.error("%s: setting the lines failed: %s", self.name, exc)
                    return
                nxt = self._scheduler.next_change_ns(now)
                self._cond.wait(None if nxt is None else max(0, nxt - now) / 1e9)

    def show(self, pattern: IndicatorPattern) -> None:
        if self._error is not None:
            raise HalError(
                f"indicator {self.name}: the GPIO lines failed ({self._error}); check the chip "
                "is still there, then reopen the backend"
            ) from self._error
        if self._stop:
            raise HalError(f"indicator {self.name} is closed")
        with self._cond:
            self._scheduler.show(pattern, self._monotonic_ns())
            self._cond.notify_all()

    def close(self) -> None:
        with self._cond:
            if self._stop:
                return
            self._stop = True
            self._cond.notify_all()
        self._thread.join(timeout=2.0)
        try:
            self._request.set_values(dict.fromkeys(self._lines.values(), self._off))
        except OSError as exc:
            log.warning("%s: could not switch the lines off: %s", self.name, exc)
        finally:
            self._request.release()
