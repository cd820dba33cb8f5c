"""The service's start-up in a thread: the loop serves (state, health, queued presses) while
the kernels compile or load, and tells systemd READY=1 only once they are done.

`StartUp.drain()` hands the loop the progress as capture events (`WarmUpProgress`, then one
`WarmUpDone`), so the state machine publishes the ``warming`` state and queues a press.
"""

from __future__ import annotations

import logging
import queue
import threading

from horizon_nav.appliance.capture.model import Event, WarmUpDone, WarmUpProgress
from horizon_nav.appliance.runner import CaptureRunner

log = logging.getLogger(__name__)


class StartUp:
    def __init__(self, runner: CaptureRunner) -> None:
        self.runner = runner
        self._events: queue.Queue[Event] = queue.Queue()
        self._thread = threading.Thread(target=self._run, name="warm-up", daemon=True)
        self.done = False  # WarmUpDone was handed out
        self.error: str | None = None
        self.last: WarmUpProgress | None = None

    def start(self) -> StartUp:
        self.runner.begin_warming()
        self._thread.start()
        return self

    def _run(self) -> None:
        def progress(k: int, n: int, what: str) -> None:
            self._events.put(WarmUpProgress(min(k, n), n, what))

        error = None
        try:
            report = self.runner.warm_up(progress=progress)
            log.info("warm-up done in %.1f s (%s)", report.total_s,
                     "compiled" if report.compiled else "from the cache")  # fmt: skip
        except Exception as exc:  # the device still serves; the first press compiles instead
            log.exception("warm-up failed")
            error = f"{type(exc).__name__}: {exc}"
        self._events.put(WarmUpDone(error))

    def drain(self) -> list[Event]:
        """The events since the last call (progress coalesced to the newest)."""
        out: list[Event] = []
        while True:
            try:
                ev = self._events.get_nowait()
            except queue.Empty:
                break
            if isinstance(ev, WarmUpProgress):
                self.last = ev
            elif isinstance(ev, WarmUpDone):
                if self.last is not None:
                    out.append(self.last)
                out.append(ev)
                self.done, self.error = True, ev.error
                return out
        if self.last is not None:
            out.append(self.last)
            self.last = None
        return out

    def join(self, timeout_s: float) -> None:
        self._thread.join(timeout_s)
