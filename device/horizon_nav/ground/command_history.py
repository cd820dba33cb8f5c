"""Every command a device was sent (Locate, Cancel, SetPrior: by whom, when) and how it
ended, as flight-control tools keep a command history.

The bridge sees commands because they travel on the devices' own keys
(``horizon_nav/<id>/cmd/...``); the sender is the command's header. A command's outcome comes
from the device's answer carrying its ``request_id``: the Fix of a Locate, a State that ends
the capture (fix, failed, or idle again after a cancel). The newest rows make the table.
"""

from __future__ import annotations

from collections import deque
from dataclasses import dataclass
from datetime import UTC, datetime

# Capture states that end a Locate (lower-case, without the enum's prefix): a fix, a failure,
# or back to idle (cancelled).
ENDING_STATES = frozenset({"fix", "failed", "idle"})


@dataclass
class CommandRecord:
    device: str
    command: str  # "locate", "cancel", "set_prior"
    request_id: str
    sender: str
    sent_s: float  # the ground's clock (UNIX s) when it was seen
    detail: str = ""
    outcome: str = "pending"
    latency_s: float | None = None  # seen to outcome, s

    def line(self) -> str:
        who = f" from {self.sender}" if self.sender else ""
        req = f" {self.request_id}" if self.request_id else ""
        extra = f" ({self.detail})" if self.detail else ""
        return f"{self.device} <- {self.command}{req}{who}{extra}"


class CommandHistory:
    """Commands by request id, newest ``keep`` kept for the table."""

    def __init__(self, keep: int = 40) -> None:
        self.rows: deque[CommandRecord] = deque(maxlen=keep)
        self._open: dict[tuple[str, str], CommandRecord] = {}

    def sent(self, record: CommandRecord) -> None:
        self.rows.append(record)
        if record.request_id and record.command == "locate":
            self._open[(record.device, record.request_id)] = record

    def answered(self, device: str, request_id: str, outcome: str,
                 now_s: float) -> CommandRecord | None:  # fmt: skip
        """The Locate ``request_id`` ended with ``outcome``; None when it was not seen (sent
        before the ground station started) or has ended already."""
        rec = self._open.pop((device, request_id), None) if request_id else None
        if rec is not None:
            rec.outcome = outcome
            rec.latency_s = now_s - rec.sent_s
        return rec

    def table_markdown(self) -> str:
        if not self.rows:
            return "No command seen yet: Locate, Cancel and SetPrior appear here with outcomes."
        lines = ["| sent (UTC) | device | command | request | from | outcome | took |",
                 "|---|---|---|---|---|---|---|"]  # fmt: skip
        for r in reversed(self.rows):
            when = datetime.fromtimestamp(r.sent_s, UTC).strftime("%H:%M:%S")
            took = "" if r.latency_s is None else f"{r.latency_s:.1f} s"
            cmd = r.command + (f" ({r.detail})" if r.detail else "")
            lines.append(f"| {when} | {r.device} | {cmd} | {r.request_id or '-'} | "
                         f"{r.sender or '-'} | {r.outcome} | {took} |")  # fmt: skip
        return "\n".join(lines)
