"""Button backends at the interface: the pure debouncer (hand-made and randomised bouncy edge
sequences against the presses that produced them), the gpiod backend against a stand-in line
request replaying real ``gpiod.EdgeEvent`` objects, the simulated and keyboard buttons."""

from __future__ import annotations

import contextlib
import os
import threading
import time
from collections.abc import Iterator
from typing import Any

import gpiod
import numpy as np
import pytest
from gpiod.line import Bias, Clock, Direction, Edge, Value

from horizon_nav.appliance.hal.base import Button, ButtonEvent, DeviceNotFound
from horizon_nav.appliance.hal.button_gpiod import (
    DebounceOptions,
    Debouncer,
    GpiodButton,
    GpiodButtonOptions,
)
from horizon_nav.appliance.hal.button_keyboard import KeyboardButton, KeyboardButtonOptions
from horizon_nav.appliance.hal.button_sim import SimButton, SimButtonOptions

MS = 1_000_000
S = 1_000_000_000
SEED = 7301


# --------------------------------------------------------------------------- debouncer


def test_clean_press_and_release() -> None:
    d = Debouncer()
    assert d.edge(100 * MS, 1) == []
    assert d.advance(129 * MS) == []  # not yet stable for 30 ms
    assert d.advance(130 * MS) == [("press", 100 * MS)]
    assert d.pressed
    assert d.edge(600 * MS, 0) == []
    assert d.advance(700 * MS) == [("release", 600 * MS)]
    assert d.next_deadline_ns() is None


def test_bounces_are_one_press_stamped_at_first_contact() -> None:
    d = Debouncer(DebounceOptions(debounce_s=0.03))
    for t, level in [(0, 1), (1, 0), (2, 1), (4, 0), (5, 1)]:
        assert d.edge(t * MS, level) == []
    assert d.next_deadline_ns() == 35 * MS
    assert d.advance(34 * MS) == []
    assert d.advance(35 * MS) == [("press", 0)]


def test_glitch_shorter_than_the_window_is_ignored() -> None:
    d = Debouncer()
    d.edge(0, 1)
    d.edge(10 * MS, 0)
    assert d.advance(1 * S) == []
    assert not d.pressed and d.next_deadline_ns() is None


def test_long_press_once_and_before_the_release() -> None:
    d = Debouncer(DebounceOptions(long_press_s=2.0))
    d.edge(0, 1)
    assert d.advance(50 * MS) == [("press", 0)]
    assert d.next_deadline_ns() == 2 * S
    assert d.advance(1999 * MS) == []
    assert d.advance(2 * S) == [("long_press", 2 * S)]
    assert d.advance(2500 * MS) == []
    d.edge(3 * S, 0)
    assert d.advance(4 * S) == [("release", 3 * S)]


def test_events_in_order_when_advanced_late() -> None:
    """Nothing is polled during a 2.5 s press: the edges alone give press, long press, release
    in order, with their true times."""
    d = Debouncer()
    d.edge(0, 1)
    out = d.edge(2500 * MS, 0)
    out += d.advance(5 * S)
    assert out == [("press", 0), ("long_press", 2 * S), ("release", 2500 * MS)]


def test_short_press_has_no_long_press_and_held_at_start_is_ignored() -> None:
    d = Debouncer()
    out = d.edge(0, 1)
    out += d.edge(1900 * MS, 0)  # confirms the press first
    out += d.advance(5 * S)
    assert out == [("press", 0), ("release", 1900 * MS)]
    held = Debouncer(initial_level=1)
    held.edge(1 * S, 0)
    assert held.advance(2 * S) == []  # released: its press was never seen
    held.edge(3 * S, 1)
    assert held.advance(6 * S) == [("press", 3 * S), ("long_press", 5 * S)]


def bouncy_edges(rng: np.random.Generator, t0_ns: int, level: int) -> list[tuple[int, int]]:
    """A contact burst starting at t0 that ends at ``level``: up to 6 bounces within 8 ms."""
    n = int(rng.integers(0, 4)) * 2  # an even number of extra edges keeps the final level
    times = np.sort(rng.integers(1, 8 * MS, size=n)) + t0_ns
    edges = [(t0_ns, level)]
    for i, t in enumerate(times):
        edges.append((int(t), level if i % 2 else 1 - level))
    return edges


def test_randomised_presses_are_recovered() -> None:
    """Random presses (50 ms .. 3.5 s long, 80 ms .. 1 s apart) with contact bounce, polled at
    random moments: the debounced events are exactly those of the presses."""
    rng = np.random.default_rng(SEED)
    edges: list[tuple[int, int]] = []
    expected: list[tuple[str, int]] = []
    t = 100 * MS
    for _ in range(40):
        duration = int(rng.integers(50 * MS, 3500 * MS))
        edges += bouncy_edges(rng, t, 1)
        edges += bouncy_edges(rng, t + duration, 0)
        expected.append(("press", t))
        if duration >= 2 * S:
            expected.append(("long_press", t + 2 * S))
        expected.append(("release", t + duration))
        t += duration + int(rng.integers(80 * MS, 1 * S))
    polls = np.sort(rng.integers(0, t, size=300))
    d = Debouncer()
    got: list[tuple[str, int]] = []
    i = 0
    for tp in polls:
        while i < len(edges) and edges[i][0] <= tp:
            got += d.edge(*edges[i])
            i += 1
        got += d.advance(int(tp))
    for e in edges[i:]:
        got += d.edge(*e)
    got += d.advance(t + 5 * S)
    assert got == expected, f"seed {SEED}"


# --------------------------------------------------------------------------- gpiod backend


class FakeClock:
    def __init__(self, t_ns: int = 1000 * S) -> None:
        self.t_ns = t_ns

    def monotonic_ns(self) -> int:
        return self.t_ns

    def utc_ns(self) -> int:
        return self.t_ns + 1_700_000_000 * S


class FakeLineRequest:
    """Stands in for gpiod.LineRequest: edges are scripted as (t_ns, logical level) on the
    shared clock and come out as real gpiod.EdgeEvent objects; waiting advances the clock."""

    def __init__(
        self,
        clock: FakeClock,
        offset: int,
        edges: list[tuple[int, int]],
        buffer_size: int | None = None,
    ) -> None:
        self.clock, self.offset = clock, offset
        self.edges = sorted(edges)
        self.seq = 0
        self.released = False
        self.buffer_size = buffer_size  # the kernel's: older due edges are dropped
        self.waits = 0

    def get_value(self, line: int) -> Value:
        assert line == self.offset
        return Value.INACTIVE

    def _due(self) -> bool:
        return bool(self.edges) and self.edges[0][0] <= self.clock.t_ns

    def wait_edge_events(self, timeout: float) -> bool:
        self.waits += 1
        if not self._due() and timeout > 0:
            until = self.clock.t_ns + round(timeout * 1e9)
            nxt = self.edges[0][0] if self.edges else until
            self.clock.t_ns = max(self.clock.t_ns, min(until, nxt))
        return self._due()

    def read_edge_events(self) -> list[gpiod.EdgeEvent]:
        out = []
        due = sum(1 for t, _ in self.edges if t <= self.clock.t_ns)
        if self.buffer_size is not None and due > self.buffer_size:
            for _ in range(due - self.buffer_size):  # the kernel overwrote the oldest
                self.edges.pop(0)
                self.seq += 1
        while self._due():
            t, level = self.edges.pop(0)
            self.seq += 1
            kind = gpiod.EdgeEvent.Type.RISING_EDGE if level else gpiod.EdgeEvent.Type.FALLING_EDGE
            out.append(gpiod.EdgeEvent(kind.value, t, self.offset, self.seq, self.seq))
        return out

    def release(self) -> None:
        self.released = True


@pytest.fixture
def rig() -> tuple[FakeClock, dict[str, Any]]:
    return FakeClock(), {}


def make_button(
    clock: FakeClock,
    calls: dict[str, Any],
    edges: list[tuple[int, int]],
    buffer_size: int | None = None,
) -> GpiodButton:
    def request_lines(path: str, **kw: Any) -> FakeLineRequest:
        calls["path"] = path
        calls.update(kw)
        (line,) = kw["config"]
        calls["request"] = FakeLineRequest(clock, line, edges, buffer_size)
        return calls["request"]

    return GpiodButton(
        GpiodButtonOptions(line=17),
        request_lines=request_lines,
        monotonic_ns=clock.monotonic_ns,
        utc_ns=clock.utc_ns,
    )


def test_gpiod_button_requests_an_active_low_pulled_up_input(rig: Any) -> None:
    clock, calls = rig
    button = make_button(clock, calls, [])
    assert isinstance(button, Button)
    settings = calls["config"][17]
    assert settings.direction == Direction.INPUT
    assert settings.edge_detection == Edge.BOTH
    assert settings.bias == Bias.PULL_UP
    assert settings.active_low is True
    assert settings.event_clock == Clock.MONOTONIC
    assert calls["path"] == "/dev/gpiochip0" and calls["consumer"] == "horizon-nav-button"
    t0 = clock.t_ns
    assert button.poll(0.25) == []
    assert clock.t_ns - t0 == 250 * MS  # it waited out the timeout on the line
    button.close()
    assert calls["request"].released


def test_gpiod_button_debounced_events_on_utc(rig: Any) -> None:
    clock, calls = rig
    t0 = clock.t_ns
    edges = [(t0 + 1 * S, 1), (t0 + 1 * S + 2 * MS, 0), (t0 + 1 * S + 3 * MS, 1)]
    edges += [(t0 + 4 * S, 0), (t0 + 4 * S + 1 * MS, 1), (t0 + 4 * S + 4 * MS, 0)]
    button = make_button(clock, calls, edges)
    utc = 1_700_000_000 * S
    assert button.poll(10.0) == [ButtonEvent("press", t0 + 1 * S + utc)]
    # The long press is reported while the button is still held, 2 s after the press.
    assert button.poll(10.0) == [ButtonEvent("long_press", t0 + 3 * S + utc)]
    assert clock.t_ns == t0 + 3 * S
    assert button.poll(10.0) == [ButtonEvent("release", t0 + 4 * S + utc)]
    assert button.poll(0.0) == []


def test_gpiod_missing_chip_is_device_not_found(tmp_path: Any) -> None:
    with pytest.raises(DeviceNotFound, match="gpiodetect"):
        GpiodButton(GpiodButtonOptions(chip_path="/dev/gpiochip99"))
    not_a_chip = tmp_path / "gpiochip0"
    not_a_chip.write_bytes(b"")
    with pytest.raises(DeviceNotFound, match="GPIO chip"):
        GpiodButton(GpiodButtonOptions(chip_path=str(not_a_chip)))


# --------------------------------------------------------------------------- faults


def poll_for(button: Button, clock: FakeClock, *, until_ns: int, every_s: float) -> list[Any]:
    """Poll like the service loop (``every_s`` timeouts) until ``until_ns``; (kind, t) UTC."""
    out: list[Any] = []
    while clock.t_ns < until_ns:
        out += [(e.kind, e.t_ns) for e in button.poll(every_s)]
    return out


def test_a_button_held_down_gives_one_long_press_not_a_flood(rig: Any) -> None:
    clock, calls = rig
    t0 = clock.t_ns
    edges = [(t0 + 100 * MS, 1), (t0 + 101 * MS, 0), (t0 + 102 * MS, 1)]  # bouncy contact
    edges += [(t0 + 30 * S, 0)]  # stuck down for 30 s (a jammed key, a knee on the button)
    button = make_button(clock, calls, edges)
    utc = 1_700_000_000 * S
    got = poll_for(button, clock, until_ns=t0 + 31 * S, every_s=0.02)
    assert got == [
        ("press", t0 + 100 * MS + utc),
        ("long_press", t0 + 2100 * MS + utc),
        ("release", t0 + 30 * S + utc),
    ]
    assert calls["request"].waits < 4 * 31 / 0.02  # no busy loop while held


def test_chattering_contacts_are_one_press(rig: Any) -> None:
    """Bounces at contact (every 3 ms for 25 ms), glitches while held (open for 5 ms, each
    shorter than the 30 ms debounce), bounces at the release: one press, one release."""
    clock, calls = rig
    t0 = clock.t_ns
    edges = [(t0 + 1 * S + k * 3 * MS, 1 - k % 2) for k in range(9)]  # ends pressed (k = 8)
    for t_glitch in (1300, 1500, 1550):
        edges += [(t0 + t_glitch * MS, 0), (t0 + (t_glitch + 5) * MS, 1)]
    edges += [(t0 + 1800 * MS + k * 2 * MS, k % 2) for k in range(7)]  # ends released (k = 6)
    button = make_button(clock, calls, edges)
    utc = 1_700_000_000 * S
    got = poll_for(button, clock, until_ns=t0 + 3 * S, every_s=0.05)
    assert got == [("press", t0 + 1 * S + utc), ("release", t0 + 1800 * MS + utc)]
    assert button.lost_edges == 0  # type: ignore[attr-defined]


def test_a_release_just_before_the_long_press_does_not_spin_the_poll() -> None:
    """Released 10 ms before the long press: while the release settles, the wake-up time is
    never in the past (the poll would spin on a zero timeout until the burst ends)."""
    d = Debouncer()
    d.edge(0, 1)
    assert d.advance(50 * MS) == [("press", 0)]
    d.edge(1990 * MS, 0)
    assert d.advance(2005 * MS) == []
    wake = d.next_deadline_ns()
    assert wake is not None and wake > 2005 * MS
    assert d.advance(wake) == [("release", 1990 * MS)]


def test_the_wake_up_time_is_never_in_the_past() -> None:
    """Random bouncy presses, some released around the long-press time, polled at random:
    after every advance(t), next_deadline_ns() is None or later than t."""
    rng = np.random.default_rng(SEED + 1)
    d = Debouncer()
    t = 0
    for _ in range(200):
        duration = int(rng.choice([rng.integers(40, 400), rng.integers(1950, 2050)])) * MS
        for edge_t, level in bouncy_edges(rng, t, 1) + bouncy_edges(rng, t + duration, 0):
            d.edge(edge_t, level)
            poll_t = edge_t + int(rng.integers(0, 40 * MS))
            d.advance(poll_t)
            wake = d.next_deadline_ns()
            assert wake is None or wake > poll_t, f"seed {SEED + 1}"
        t += duration + int(rng.integers(50, 300)) * MS


def storm_edges(rng: np.random.Generator, t0: int, n: int) -> tuple[list[Any], list[int]]:
    """``n`` bouncy presses 40 ms long, 80 ms apart (faster than anyone presses)."""
    edges: list[tuple[int, int]] = []
    starts = []
    for k in range(n):
        start = t0 + k * 80 * MS
        starts.append(start)
        edges += bouncy_edges(rng, start, 1) + bouncy_edges(rng, start + 40 * MS, 0)
    return edges, starts


def test_a_press_storm_polled_in_time_gives_every_press(rig: Any) -> None:
    clock, calls = rig
    t0 = clock.t_ns + 1 * S
    edges, starts = storm_edges(np.random.default_rng(SEED), t0, 50)
    button = make_button(clock, calls, edges)
    got = poll_for(button, clock, until_ns=t0 + 5 * S, every_s=0.02)
    utc = 1_700_000_000 * S
    assert [t - utc for k, t in got if k == "press"] == starts, f"seed {SEED}"
    assert [k for k, _ in got] == ["press", "release"] * 50
    assert button.lost_edges == 0  # type: ignore[attr-defined]


def test_a_press_storm_overflowing_the_kernel_buffer_is_counted(rig: Any) -> None:
    """The service does not poll for 4 s during a storm of 50 presses (about 400 edges, the
    kernel keeps the newest 64): the lost edges are counted, the presses reported are the
    last real ones, in order, each followed by its release, and the button ends released."""
    clock, calls = rig
    t0 = clock.t_ns + 1 * S
    edges, starts = storm_edges(np.random.default_rng(SEED), t0, 50)
    button = make_button(clock, calls, edges, buffer_size=64)
    clock.t_ns = t0 + 4 * S  # busy elsewhere: nothing read meanwhile
    got = poll_for(button, clock, until_ns=t0 + 6 * S, every_s=0.02)
    utc = 1_700_000_000 * S
    presses = [t - utc for k, t in got if k == "press"]
    n = len(presses)
    assert 0 < n < 50, f"seed {SEED}"
    # the newest presses survive; the first may have lost its first contact edges
    assert presses[1:] == starts[50 - n + 1 :] and 0 <= presses[0] - starts[50 - n] < 8 * MS
    assert [k for k, _ in got] == ["press", "release"] * n
    assert not button._debouncer.pressed  # type: ignore[attr-defined]
    assert button.lost_edges == len(edges) - 64  # type: ignore[attr-defined]


# --------------------------------------------------------------------------- simulated


class SimClock:
    """A simulated clock: sleeping advances it instantly."""

    def __init__(self, t_ns: int = 1_700_000_000 * S) -> None:
        self.t_ns = t_ns
        self.slept_s = 0.0

    def now_ns(self) -> int:
        return self.t_ns

    def monotonic_ns(self) -> int:
        return self.t_ns

    def sleep(self, seconds: float) -> None:
        self.slept_s += seconds
        self.t_ns += round(seconds * 1e9)


def test_sim_button_scripted_presses_in_simulated_time() -> None:
    clock = SimClock()
    t0 = clock.t_ns
    button = SimButton(SimButtonOptions(presses=((1.0, 0.2), (3.0, 2.5))), clock=clock)
    assert isinstance(button, Button)
    wall = time.monotonic()
    got = [button.poll(10.0) for _ in range(5)]
    assert got == [
        [ButtonEvent("press", t0 + 1 * S)],
        [ButtonEvent("release", t0 + 1200 * MS)],
        [ButtonEvent("press", t0 + 3 * S)],
        [ButtonEvent("long_press", t0 + 5 * S)],
        [ButtonEvent("release", t0 + 5500 * MS)],
    ]
    assert clock.t_ns == t0 + 5500 * MS
    assert button.poll(0.5) == [] and clock.t_ns == t0 + 6 * S
    assert time.monotonic() - wall < 0.5  # simulated time: no real waiting


def test_sim_button_press_from_another_thread_wakes_poll() -> None:
    button = SimButton(SimButtonOptions(long_press_s=0.1))  # real time: keep it short
    timer = threading.Timer(0.05, button.press, kwargs={"duration_s": 0.02})
    wall = time.monotonic()
    timer.start()
    events = button.poll(5.0)
    assert [e.kind for e in events] == ["press"]
    assert time.monotonic() - wall < 2.0
    assert [e.kind for e in button.poll(1.0)] == ["release"]
    button.long_press()
    kinds = []
    while len(kinds) < 3:
        kinds += [e.kind for e in button.poll(5.0)]
    assert kinds == ["press", "long_press", "release"]


def test_sim_button_held_down_gives_one_long_press() -> None:
    clock = SimClock()
    t0 = clock.t_ns
    button = SimButton(SimButtonOptions(presses=((1.0, 30.0),)), clock=clock)
    got = []
    while clock.t_ns < t0 + 32 * S:
        got += [(e.kind, e.t_ns - t0) for e in button.poll(0.02)]
    assert got == [("press", 1 * S), ("long_press", 3 * S), ("release", 31 * S)]


def test_sim_button_press_storm_while_held_is_one_press() -> None:
    """`press` called 20 times 50 ms apart (each 150 ms long): the button never comes up
    between them, so (as on the real one) one press, then the release 150 ms after the last."""
    clock = SimClock()
    t0 = clock.t_ns
    button = SimButton(SimButtonOptions(long_press_s=2.0), clock=clock)
    for _ in range(20):
        button.press()
        clock.sleep(0.05)
    got = []
    while clock.t_ns < t0 + 3 * S:
        got += [(e.kind, e.t_ns - t0) for e in button.poll(0.02)]
    assert got == [("press", 0), ("release", 19 * 50 * MS + 150 * MS)]
    spaced = SimButton(SimButtonOptions(presses=((0.0, 0.1), (0.1, 0.1), (0.5, 2.5))), clock=clock)
    kinds = [e.kind for _ in range(8) for e in spaced.poll(1.0)]
    assert kinds == ["press", "release", "press", "release", "press", "long_press", "release"]


def test_sim_button_with_a_stopped_clock_does_not_hang() -> None:
    class Stopped(SimClock):
        def sleep(self, seconds: float) -> None:
            pass

    button = SimButton(SimButtonOptions(presses=((1.0, 0.1),)), clock=Stopped())
    assert button.poll(5.0) == []
    assert button.pending == 2


# --------------------------------------------------------------------------- keyboard


@pytest.fixture
def pipe() -> Iterator[tuple[int, int]]:
    r, w = os.pipe()
    yield r, w
    for fd in (r, w):
        with contextlib.suppress(OSError):
            os.close(fd)


def test_keyboard_enter_is_a_press_and_q_a_long_press(pipe: tuple[int, int]) -> None:
    r, w = pipe
    button = KeyboardButton(KeyboardButtonOptions(require_tty=False), fd=r, utc_ns=lambda: 123)
    assert isinstance(button, Button)
    assert button.poll(0.02) == []
    os.write(w, b"\n")
    assert button.poll(1.0) == [ButtonEvent("press", 123), ButtonEvent("release", 123)]
    os.write(w, b"Q")  # no Enter yet: nothing
    assert button.poll(0.02) == []
    os.write(w, b"\nhello\n\n")
    assert [e.kind for e in button.poll(1.0)] == [
        "press",
        "long_press",
        "release",
        "press",
        "release",
    ]
    os.close(w)
    wall = time.monotonic()
    assert button.poll(0.05) == []  # end of input: waits out the timeout, no busy loop
    assert button.poll(0.05) == []
    assert 0.08 <= time.monotonic() - wall < 1.0


def test_keyboard_needs_a_terminal(pipe: tuple[int, int]) -> None:
    with pytest.raises(DeviceNotFound, match="not a terminal"):
        KeyboardButton(fd=pipe[0])
