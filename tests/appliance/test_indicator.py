"""Indicator backends at the interface: the pure pattern scheduler against the pattern
definitions (levels sampled on a 1 ms grid, next-change times), the GPIO backend against a
stand-in line request (real time, short patterns), the simulated indicator."""

from __future__ import annotations

import itertools
import threading
import time
from typing import Any

import numpy as np
import pytest
from gpiod.line import Direction, Value

from horizon_nav.appliance.hal.base import DeviceNotFound, Indicator
from horizon_nav.appliance.hal.indicator_gpio import (
    DEFAULT_PATTERNS,
    GpioIndicator,
    GpioIndicatorOptions,
    LineSequence,
    PatternScheduler,
    sequence_level,
)
from horizon_nav.appliance.hal.indicator_sim import SimIndicator

MS = 1_000_000
S = 1_000_000_000


def sample(s: PatternScheduler, channel: str, t0_ns: int, seconds: float) -> np.ndarray:
    return np.array(
        [s.levels(t0_ns + k * MS)[channel] for k in range(round(seconds * 1000))], dtype=bool
    )


def rising_edges(levels: np.ndarray) -> int:
    return int(np.count_nonzero(levels[1:] & ~levels[:-1]) + levels[0])


def test_sequence_levels() -> None:
    blink = LineSequence(((True, 0.1), (False, 0.3)), repeat=True)
    assert sequence_level(blink, 0) == (True, 100 * MS)
    assert sequence_level(blink, 250 * MS) == (False, 400 * MS)
    assert sequence_level(blink, 450 * MS) == (True, 500 * MS)
    once = LineSequence(((True, 0.2),), after=False)
    assert sequence_level(once, 199 * MS) == (True, 200 * MS)
    assert sequence_level(once, 200 * MS) == (False, None)
    assert sequence_level(LineSequence(after=True), 10 * S) == (True, None)
    with pytest.raises(ValueError, match="> 0"):
        LineSequence(((True, 0.0),))


def test_default_patterns_blink_as_documented() -> None:
    s = PatternScheduler()
    t0 = 123 * S
    assert s.levels(t0) == {"led": False, "led_error": False, "buzzer": False}  # off at start
    s.show("idle", t0)
    led = sample(s, "led", t0, 9.0)
    assert rising_edges(led) == 3 and led.sum() == 3 * 50  # a 50 ms flash every 3 s
    s.show("busy", t0)
    assert rising_edges(sample(s, "led", t0, 1.0)) == 5  # 5 Hz
    s.show("attention", t0)
    assert rising_edges(sample(s, "led", t0, 3.0)) == 6  # a double flash per second
    buzzer = sample(s, "buzzer", t0, 3.0)
    assert rising_edges(buzzer) == 2 and buzzer.sum() == 160  # two 80 ms beeps, once
    s.show("ok", t0)
    assert sample(s, "led", t0, 2.0).all()
    assert sample(s, "buzzer", t0, 2.0).sum() == 150
    s.show("error", t0)
    assert rising_edges(sample(s, "led", t0, 2.2)) == 6  # triple flash per 1.1 s
    assert sample(s, "led_error", t0, 2.2).all()
    assert sample(s, "buzzer", t0, 2.2).sum() == 600
    s.show("off", t0)
    assert not any(s.levels(t0 + 5 * S).values()) and s.next_change_ns(t0) is None


def test_next_change_is_where_the_levels_change() -> None:
    rng = np.random.default_rng(11)
    s = PatternScheduler()
    for pattern in DEFAULT_PATTERNS:
        s.show(pattern, 0)
        for t in rng.integers(0, 5 * S, size=50):
            t = int(t)
            nxt = s.next_change_ns(t)
            if nxt is None:
                assert s.levels(t) == s.levels(t + 60 * S), pattern
                continue
            assert nxt > t
            assert s.levels(nxt - 1) == s.levels(t), (pattern, t)
            assert s.levels(nxt) != s.levels(t), (pattern, t)


def test_showing_again_restarts_the_pattern_and_bad_names() -> None:
    s = PatternScheduler()
    s.show("busy", 0)
    assert s.levels(150 * MS)["led"] is False
    s.show("busy", 100 * MS)
    assert s.levels(150 * MS)["led"] is True
    with pytest.raises(ValueError, match="unknown pattern"):
        s.show("disco", 0)  # type: ignore[arg-type]
    with pytest.raises(ValueError, match="missing"):
        PatternScheduler({"off": {}})
    only_led = PatternScheduler(channels=("led",))  # no buzzer fitted: its steps are ignored
    only_led.show("ok", 0)
    assert only_led.levels(0) == {"led": True} and only_led.next_change_ns(0) is None


# --------------------------------------------------------------------------- GPIO backend


class FakeOutputRequest:
    """Stands in for gpiod.LineRequest on output lines: records every set_values with the
    monotonic time."""

    def __init__(self, config: dict[Any, Any]) -> None:
        self.config = config
        self.calls: list[tuple[int, dict[Any, Value]]] = []
        self.lock = threading.Lock()
        self.released = False

    def set_values(self, values: dict[Any, Value]) -> None:
        with self.lock:
            self.calls.append((time.monotonic_ns(), dict(values)))

    def release(self) -> None:
        self.released = True

    def history(self, line: Any) -> list[tuple[int, bool]]:
        with self.lock:
            return [(t, v[line] == Value.ACTIVE) for t, v in self.calls if line in v]


FAST = {
    **DEFAULT_PATTERNS,
    "busy": {"led": LineSequence(((True, 0.02), (False, 0.02)), repeat=True)},
    "ok": {"led": LineSequence(after=True), "buzzer": LineSequence(((True, 0.05),))},
}


def test_gpio_indicator_drives_the_lines() -> None:
    made: dict[str, FakeOutputRequest] = {}

    def request_lines(path: str, *, config: dict[Any, Any], consumer: str) -> FakeOutputRequest:
        made["r"] = FakeOutputRequest(config)
        made["path"] = path  # type: ignore[assignment]
        return made["r"]

    ind = GpioIndicator(GpioIndicatorOptions(), patterns=FAST, request_lines=request_lines)
    assert isinstance(ind, Indicator)
    r = made["r"]
    assert set(r.config) == {27, 22}
    for settings in r.config.values():
        assert settings.direction == Direction.OUTPUT and settings.output_value == Value.INACTIVE
    ind.show("busy")
    time.sleep(0.3)
    led = r.history(27)
    levels = [v for _, v in led]
    assert levels[0] is True
    assert all(a != b for a, b in itertools.pairwise(levels))  # only changes written
    assert 4 <= len(levels) <= 16, levels  # ~15 toggles in 0.3 s; the machine may be loaded
    ind.show("ok")
    time.sleep(0.2)
    buzzer = r.history(22)
    assert [v for _, v in buzzer] == [True, False]
    beep_ns = buzzer[1][0] - buzzer[0][0]
    assert 40 * MS <= beep_ns <= 150 * MS
    assert r.history(27)[-1][1] is True  # steady on
    ind.close()
    assert r.released
    _, last = r.calls[-1]
    assert last == {27: Value.INACTIVE, 22: Value.INACTIVE}


def test_gpio_indicator_missing_chip() -> None:
    with pytest.raises(DeviceNotFound, match="gpiodetect"):
        GpioIndicator(GpioIndicatorOptions(chip_path="/dev/gpiochip99"))


# --------------------------------------------------------------------------- simulated


class SimClock:
    def __init__(self) -> None:
        self.t_ns = 1_700_000_000 * S

    def now_ns(self) -> int:
        return self.t_ns

    def monotonic_ns(self) -> int:
        return self.t_ns

    def sleep(self, seconds: float) -> None:
        self.t_ns += round(seconds * 1e9)


def test_sim_indicator_records_and_blinks() -> None:
    clock = SimClock()
    ind = SimIndicator(clock=clock)
    assert isinstance(ind, Indicator)
    assert ind.current == "off"
    t0 = clock.t_ns
    ind.show("busy")
    clock.sleep(1.0)
    ind.show("ok")
    assert ind.history == [(t0, "busy"), (t0 + S, "ok")]
    assert ind.levels(t0 + S + 100 * MS) == {"led": True, "led_error": False, "buzzer": True}
    assert ind.levels(t0 + S + 200 * MS)["buzzer"] is False
    ind.close()
    assert ind.patterns_shown == ["busy", "ok", "off"]
