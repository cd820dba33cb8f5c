"""The press-to-locate button on a GPIO line, through the libgpiod v2 Python bindings (``gpiod``
2.x).

The line is requested as an input with a pull-up and active-low (the button shorts it to
ground), edge detection on both edges and kernel timestamps on CLOCK_MONOTONIC. With active-low
set, the kernel reports edges in logical terms: a rising edge is "became active", i.e. pressed.
Contacts bounce for a few ms, so the edges go through `Debouncer`, a pure state machine fed
with ``(t_ns, level)`` that reports a press or release once the level has been stable for
``debounce_s`` (stamped at the first edge of the burst, the moment of contact), and a long
press once the button has been held ``long_press_s``. Software debouncing keeps this
independent of whether the GPIO driver implements the kernel's debounce (the BCM2711's does
not in hardware). Kernel timestamps go to UTC by an offset ``UTC - CLOCK_MONOTONIC`` measured
at each poll.

Faults: chattering contacts (bounces, or glitches while held, shorter than ``debounce_s``) are
one press; a button held down gives one ``long_press`` and nothing more until released; a
press storm gives every press whose edges reached us; when more edges than
``event_buffer_size`` arrive between polls the kernel drops the oldest, and the gap in the
line's sequence numbers is counted in ``lost_edges`` and logged.

Tested here: `Debouncer` exhaustively, `GpiodButton` against a stand-in line request that
replays edge events built as real ``gpiod.EdgeEvent`` objects, and opening a missing chip.
Untested: a real GPIO chip (the CI machine has none; the ``gpio-sim`` kernel module would give
one).
"""

from __future__ import annotations

import logging
import time
from collections.abc import Callable
from dataclasses import dataclass
from typing import Any, Literal

from horizon_nav.appliance.hal.base import ButtonEvent, DeviceNotFound, HalError
from horizon_nav.appliance.hal.camera_picamera2 import measure_clock_offset_ns

log = logging.getLogger(__name__)

EventKind = Literal["press", "release", "long_press"]


@dataclass(frozen=True)
class DebounceOptions:
    """``debounce_s``: the level must hold this long (no edges) to count; shorter pulses are
    noise. ``long_press_s``: held this long, a ``long_press`` follows the ``press``."""

    debounce_s: float = 0.030
    long_press_s: float = 2.0


class Debouncer:
    """Debounced button events from raw edges, without hardware or clocks.

    Feed edges in time order with `edge` (``level`` 1 = pressed) and call `advance` with the
    current time (same clock, ns); both return ``(kind, t_ns)`` events in time order:
    ``press`` at the first edge of the burst that ended pressed, ``long_press`` at press +
    ``long_press_s`` (once per press, before its release), ``release`` at the first edge of the
    burst that ended released. `next_deadline_ns` is when `advance` could next report something
    without a new edge (None: only an edge can change anything). A button already held when the
    debouncer starts (``initial_level`` 1) reports nothing until it has been released and
    pressed again. An edge stamped before the latest time seen is taken at that time.
    """

    def __init__(
        self, options: DebounceOptions | None = None, *, initial_level: int = 0, t0_ns: int = 0
    ) -> None:
        o = options or DebounceOptions()
        if o.debounce_s < 0 or o.long_press_s <= o.debounce_s:
            raise ValueError(
                f"need 0 <= debounce_s < long_press_s, got {o.debounce_s}, {o.long_press_s}"
            )
        self.options = o
        self._debounce_ns = round(o.debounce_s * 1e9)
        self._long_ns = round(o.long_press_s * 1e9)
        level = 1 if initial_level else 0
        self._stable = level
        self._raw = level
        self._now = t0_ns
        self._last_edge_ns = t0_ns
        self._burst_start_ns: int | None = None
        self._press_ns: int | None = None
        self._long_sent = False
        self._held_at_start = bool(level)

    @property
    def pressed(self) -> bool:
        """The debounced state (True while held)."""
        return self._stable == 1

    def _check_long(self, out: list[tuple[EventKind, int]]) -> None:
        if self._stable != 1 or self._press_ns is None or self._long_sent:
            return
        held_until = self._now if self._raw == self._stable else self._burst_start_ns
        assert held_until is not None
        if held_until - self._press_ns >= self._long_ns:
            self._long_sent = True
            out.append(("long_press", self._press_ns + self._long_ns))

    def advance(self, t_ns: int) -> list[tuple[EventKind, int]]:
        """Events that became certain by ``t_ns``."""
        self._now = max(self._now, t_ns)
        out: list[tuple[EventKind, int]] = []
        self._check_long(out)
        quiet = self._now - self._last_edge_ns >= self._debounce_ns
        if self._burst_start_ns is not None and quiet:
            t_event = self._burst_start_ns
            self._burst_start_ns = None
            if self._raw != self._stable:
                self._stable = self._raw
                if self._stable == 1:
                    self._press_ns = t_event
                    self._long_sent = False
                    out.append(("press", t_event))
                    self._check_long(out)
                else:
                    self._press_ns = None
                    if self._held_at_start:
                        self._held_at_start = False
                    else:
                        out.append(("release", t_event))
        return out

    def edge(self, t_ns: int, level: int) -> list[tuple[EventKind, int]]:
        """A raw edge to ``level`` (1 pressed, 0 released) at ``t_ns``. A repeated level (the
        kernel missed the edge in between) counts as bounce activity."""
        out = self.advance(t_ns)
        t = self._now
        level = 1 if level else 0
        if self._burst_start_ns is None:
            self._burst_start_ns = t
        self._last_edge_ns = t
        self._raw = level
        return out

    def next_deadline_ns(self) -> int | None:
        """When `advance` could next report something without a new edge; after an
        ``advance(t)`` it is later than ``t`` (or None), so a poll waiting for it never spins.
        While a release is settling the long press waits for the burst's outcome, not for
        press + ``long_press_s`` (which may have passed: the release came just before it)."""
        candidates = []
        if self._burst_start_ns is not None:
            candidates.append(self._last_edge_ns + self._debounce_ns)
        releasing = self._burst_start_ns is not None and self._raw != self._stable
        waiting_long = self._stable == 1 and self._press_ns is not None and not self._long_sent
        if waiting_long and not releasing:
            assert self._press_ns is not None
            candidates.append(self._press_ns + self._long_ns)
        return min(candidates) if candidates else None


@dataclass(frozen=True)
class GpiodButtonOptions:
    """``chip_path``: the GPIO character device (the CM4's header GPIOs are on
    ``/dev/gpiochip0``; ``gpioinfo`` lists them). ``line``: offset (17 = GPIO17) or line name
    (``"GPIO17"``). ``active_low`` / ``pull_up``: the button shorts the line to ground.
    ``debounce``: `DebounceOptions`. ``event_buffer_size``: kernel edge events kept between
    polls."""

    chip_path: str = "/dev/gpiochip0"
    line: int | str = 17
    active_low: bool = True
    pull_up: bool = True
    debounce: DebounceOptions = DebounceOptions()
    consumer: str = "horizon-nav-button"
    event_buffer_size: int = 64


class GpiodButton:
    """A `Button` on a GPIO line (module doc). ``request_lines``: ``gpiod.request_lines`` or a
    stand-in with its signature; ``monotonic_ns`` / ``utc_ns``: the clocks (CLOCK_MONOTONIC,
    the kernel's edge-event clock; UTC)."""

    def __init__(
        self,
        options: GpiodButtonOptions | None = None,
        *,
        request_lines: Callable[..., Any] | None = None,
        monotonic_ns: Callable[[], int] = time.monotonic_ns,
        utc_ns: Callable[[], int] = time.time_ns,
    ) -> None:
        self.options = o = options or GpiodButtonOptions()
        self.name = f"gpiod:{o.chip_path}:{o.line}"
        self._monotonic_ns = monotonic_ns
        self._utc_ns = utc_ns
        try:
            import gpiod
            from gpiod.line import Bias, Clock, Direction, Edge, Value
        except ImportError as exc:
            raise DeviceNotFound(
                f"button {self.name}: the gpiod (libgpiod v2) bindings are missing ({exc}); "
                "they are a project dependency: reinstall the environment (`uv sync`)"
            ) from exc
        self._rising = gpiod.EdgeEvent.Type.RISING_EDGE
        self._active = Value.ACTIVE
        settings = gpiod.LineSettings(
            direction=Direction.INPUT,
            edge_detection=Edge.BOTH,
            bias=Bias.PULL_UP if o.pull_up else Bias.AS_IS,
            active_low=o.active_low,
            event_clock=Clock.MONOTONIC,
        )
        request = request_lines or gpiod.request_lines
        try:
            self._request = request(
                o.chip_path,
                config={o.line: settings},
                consumer=o.consumer,
                event_buffer_size=o.event_buffer_size,
            )
        except FileNotFoundError as exc:
            raise DeviceNotFound(
                f"button {self.name}: no GPIO chip {o.chip_path}; list the chips with "
                "`gpiodetect` and set GpiodButtonOptions.chip_path"
            ) from exc
        except PermissionError as exc:
            raise DeviceNotFound(
                f"button {self.name}: no permission on {o.chip_path}; add the user to the "
                "'gpio' group (or install a udev rule for /dev/gpiochip*)"
            ) from exc
        except (OSError, ValueError) as exc:
            raise DeviceNotFound(
                f"button {self.name}: cannot request line {o.line!r} on {o.chip_path} ({exc}); "
                "check that it is a GPIO chip (`gpiodetect`), the line's offset or name "
                "(`gpioinfo`), and that no other process (or a device-tree overlay) holds it"
            ) from exc
        try:
            initial = 1 if self._request.get_value(o.line) == self._active else 0
        except OSError as exc:
            self._request.release()
            raise HalError(f"button {self.name}: cannot read the line ({exc})") from exc
        self._debouncer = Debouncer(o.debounce, initial_level=initial, t0_ns=monotonic_ns())
        self._closed = False
        self._last_seqno = 0  # the kernel numbers a request's edges from 1
        self.lost_edges = 0  # edges the kernel dropped (its buffer overflowed between polls)
        if initial:
            log.warning("%s is held at start; it counts once released and pressed", self.name)

    def _drain(self) -> list[tuple[EventKind, int]]:
        out: list[tuple[EventKind, int]] = []
        while self._request.wait_edge_events(0):
            for ev in self._request.read_edge_events():
                self._count_lost(int(ev.line_seqno))
                level = 1 if ev.event_type == self._rising else 0
                out += self._debouncer.edge(int(ev.timestamp_ns), level)
        return out

    def _count_lost(self, seqno: int) -> None:
        """Gaps in the line's sequence numbers: the kernel's edge buffer overflowed (it drops
        the oldest edges, so the level stays right; presses in the lost stretch are gone)."""
        last, self._last_seqno = self._last_seqno, seqno
        if seqno <= last + 1:
            return
        lost = seqno - last - 1
        self.lost_edges += lost
        log.warning(
            "%s: %d edges lost (more than event_buffer_size=%d between polls: a press storm or "
            "a noisy line); presses in that stretch are missed; check the wiring for "
            "interference or raise GpiodButtonOptions.event_buffer_size",
            self.name,
            lost,
            self.options.event_buffer_size,
        )

    def poll(self, timeout_s: float) -> list[ButtonEvent]:
        """Debounced events since the last poll, waiting up to ``timeout_s`` for the first;
        ``t_ns`` UTC from the kernel's edge timestamps."""
        if self._closed:
            raise HalError(f"button {self.name} is closed")
        deadline_ns = self._monotonic_ns() + round(max(0.0, timeout_s) * 1e9)
        found: list[tuple[EventKind, int]] = []
        try:
            while True:
                now_ns = self._monotonic_ns()
                found += self._drain()
                found += self._debouncer.advance(now_ns)
                if found or now_ns >= deadline_ns:
                    break
                wait_ns = deadline_ns - now_ns
                wake = self._debouncer.next_deadline_ns()
                if wake is not None:
                    wait_ns = min(wait_ns, max(0, wake - now_ns))
                self._request.wait_edge_events(wait_ns / 1e9)
        except OSError as exc:
            raise HalError(
                f"button {self.name}: reading edge events failed ({exc}); was the GPIO chip "
                "removed or the line released?"
            ) from exc
        if not found:
            return []
        offset = measure_clock_offset_ns(self._monotonic_ns, self._utc_ns)
        return [ButtonEvent(kind=kind, t_ns=t + offset) for kind, t in found]

    def close(self) -> None:
        if not self._closed:
            self._closed = True
            self._request.release()
