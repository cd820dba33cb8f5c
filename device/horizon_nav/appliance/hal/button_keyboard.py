"""The press-to-locate button as the Enter key in a terminal (the demo on a laptop, bench work).

An empty line (Enter) is a press: ``press`` and ``release`` at the time the line was read. A
line holding the long-press key (``q`` by default) is a long press: ``press``, ``long_press``,
``release``, in the order the real button reports them (only the time is not the real one:
all three carry the time the line was read). Other text is ignored (logged). The terminal stays
in its normal line mode, so a key counts once Enter is pressed; `poll` waits on the descriptor
with ``select`` and reads with ``os.read`` (no Python buffering between ``select`` and the
read). End of input (stdin closed, Ctrl-D) stops the button: `poll` then only waits out its
timeout.
"""

from __future__ import annotations

import logging
import os
import select
import sys
import time
from collections.abc import Callable
from dataclasses import dataclass

from horizon_nav.appliance.hal.base import ButtonEvent, DeviceNotFound, HalError

log = logging.getLogger(__name__)


@dataclass(frozen=True)
class KeyboardButtonOptions:
    """``long_press_key``: the line that means a long press (case-insensitive).
    ``require_tty``: refuse a descriptor that is not a terminal (a service's stdin is
    /dev/null; tests pass a pipe and turn this off)."""

    long_press_key: str = "q"
    require_tty: bool = True


class KeyboardButton:
    """A `Button` reading lines from ``fd`` (default: stdin)."""

    def __init__(
        self,
        options: KeyboardButtonOptions | None = None,
        *,
        fd: int | None = None,
        utc_ns: Callable[[], int] = time.time_ns,
    ) -> None:
        self.options = o = options or KeyboardButtonOptions()
        self._fd = sys.stdin.fileno() if fd is None else fd
        self._utc_ns = utc_ns
        if o.require_tty and not os.isatty(self._fd):
            raise DeviceNotFound(
                "keyboard button: stdin is not a terminal; run in a terminal, or use the "
                "simulated button (button = 'sim') for scripted presses"
            )
        self._buffer = b""
        self._eof = False
        self._closed = False
        log.info("keyboard button: Enter = press, %r + Enter = long press", o.long_press_key)

    def _events_for(self, line: bytes, t_ns: int) -> list[ButtonEvent]:
        text = line.decode("utf-8", errors="replace").strip()
        if text == "":
            return [ButtonEvent("press", t_ns), ButtonEvent("release", t_ns)]
        if text.lower() == self.options.long_press_key.lower():
            return [
                ButtonEvent("press", t_ns),
                ButtonEvent("long_press", t_ns),
                ButtonEvent("release", t_ns),
            ]
        log.info(
            "keyboard button: ignored %r (Enter = press, %r = long press)",
            text,
            self.options.long_press_key,
        )
        return []

    def poll(self, timeout_s: float) -> list[ButtonEvent]:
        if self._closed:
            raise HalError("the keyboard button is closed")
        deadline = time.monotonic() + max(0.0, timeout_s)
        while True:
            remaining = max(0.0, deadline - time.monotonic())
            if self._eof:
                time.sleep(remaining)
                return []
            try:
                readable, _, _ = select.select([self._fd], [], [], remaining)
            except (OSError, ValueError) as exc:
                raise HalError(f"keyboard button: waiting on input failed ({exc})") from exc
            events: list[ButtonEvent] = []
            if readable:
                chunk = os.read(self._fd, 4096)
                t_ns = self._utc_ns()
                if not chunk:
                    self._eof = True
                    log.warning("keyboard button: end of input; no more presses from it")
                self._buffer += chunk
                *lines, self._buffer = self._buffer.split(b"\n")
                for line in lines:
                    events += self._events_for(line, t_ns)
            if events or remaining <= 0.0:
                return events

    def close(self) -> None:
        self._closed = True
