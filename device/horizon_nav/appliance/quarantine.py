"""The capture store's quarantine: bundle directories the device cannot trust (an interrupted
write, a complete bundle that fails the start-up check) are moved, never deleted on sight, into
``<root>/quarantine/<name>-<reason>`` with a ``quarantine.json`` record::

    {"format": "horizon-nav-quarantine", "name": "<the bundle's name in the store>",
     "reason": "interrupted write" | "unreadable", "detail": "<what was wrong>",
     "found_t_ns": <UTC ns>, "found_utc": "<ISO 8601>", "what_to_do": "<next step>"}

The quarantine keeps at most ``max_entries`` (the oldest found are deleted first); nothing else
deletes from it. Moves are renames within the store's filesystem; a deletion first renames the
directory to ``<root>/.<name>.deleting`` (so a kill mid-way never leaves half a bundle that looks
whole) and the next start finishes it (`finish_deletions`).
"""

from __future__ import annotations

import json
import logging
import os
import shutil
from collections.abc import Callable
from dataclasses import dataclass
from datetime import UTC, datetime
from pathlib import Path
from typing import Any

from horizon_nav.core.bundle.io import fsync_dir

log = logging.getLogger(__name__)

QUARANTINE_DIR = "quarantine"
RECORD = "quarantine.json"
FORMAT = "horizon-nav-quarantine"
DELETING_SUFFIX = ".deleting"

INTERRUPTED = "interrupted write"
UNREADABLE = "unreadable"
WHAT_TO_DO = {
    INTERRUPTED: "the press it held was not stored (power or the service was cut while it was "
    "written); nothing to recover: copy it off only to investigate, and check the power supply "
    "and shutdown if it recurs",
    UNREADABLE: "the capture is damaged and no longer listed as one: copy the directory off to "
    "see what is left (horizon-nav reads what it can), then delete it",
}


@dataclass(frozen=True)
class QuarantineEntry:
    """One quarantined directory. ``found_t_ns``: UTC ns when it was quarantined (None when its
    record is missing or unreadable: a kill between the move and the record)."""

    path: Path
    name: str
    reason: str
    detail: str
    found_t_ns: int | None


class Quarantine:
    """The quarantine of the store at ``store_root``; ``now_ns()`` gives UTC ns for records."""

    def __init__(self, store_root: Path, *, max_entries: int, now_ns: Callable[[], int]) -> None:
        self.store_root = Path(store_root)
        self.dir = self.store_root / QUARANTINE_DIR
        self.max_entries = max_entries
        self._now_ns = now_ns

    def admit(self, path: Path, *, name: str, reason: str, detail: str) -> QuarantineEntry:
        """Move the directory ``path`` (on the store's filesystem) in, then write its record.
        OSError when the move fails (the directory stays where it was)."""
        self.dir.mkdir(exist_ok=True)
        dest = self._free_name(f"{name}-{reason.replace(' ', '-')}")
        os.replace(path, dest)
        t_ns = self._now_ns()
        record = {"format": FORMAT, "name": name, "reason": reason, "detail": detail,
                  "found_t_ns": t_ns, "found_utc": _utc(t_ns),
                  "what_to_do": WHAT_TO_DO.get(reason, "")}  # fmt: skip
        try:
            _write_record(dest / RECORD, record)
        except OSError as exc:  # the move is what matters; the record is for people
            log.warning("quarantine: cannot write %s: %s", dest / RECORD, exc)
        return QuarantineEntry(dest, name, reason, detail, t_ns)

    def entries(self) -> list[QuarantineEntry]:
        """Everything held, oldest found first (entries without a record sort by mtime)."""
        if not self.dir.is_dir():
            return []
        out = [_entry(p) for p in self.dir.iterdir() if p.is_dir() and not p.name.startswith(".")]
        return sorted(out, key=_age_key)

    def prune(self) -> list[QuarantineEntry]:
        """Delete the oldest entries beyond ``max_entries``; returns what was deleted."""
        held = self.entries()
        excess = held[: max(0, len(held) - self.max_entries)]
        for e in excess:
            discard_tree(e.path, self.store_root)
        return excess

    def flush(self) -> None:
        """fsync the store root and the quarantine directory (after moves)."""
        for d in (self.store_root, self.dir):
            if d.is_dir():
                fsync_dir(d)

    def _free_name(self, base: str) -> Path:
        dest, n = self.dir / base, 1
        while dest.exists():
            n += 1
            dest = self.dir / f"{base}-{n}"
        return dest


def discard_tree(path: Path, store_root: Path) -> None:
    """Delete the directory ``path``: renamed to ``<store_root>/.<name>.deleting`` first (one
    atomic step takes it out of every listing), then removed."""
    doomed = Path(store_root) / f".{path.name}{DELETING_SUFFIX}"
    if doomed.exists():
        shutil.rmtree(doomed, ignore_errors=True)
    try:
        os.replace(path, doomed)
    except OSError as exc:
        log.warning("cannot rename %s for deletion (%s); deleting it in place", path, exc)
        doomed = path
    shutil.rmtree(doomed, ignore_errors=True)


def finish_deletions(store_root: Path) -> list[Path]:
    """Remove the ``.*.deleting`` directories a kill during a deletion left behind."""
    left = sorted(p for p in Path(store_root).glob(f".*{DELETING_SUFFIX}") if p.is_dir())
    for p in left:
        shutil.rmtree(p, ignore_errors=True)
    return left


def _entry(path: Path) -> QuarantineEntry:
    try:
        d = json.loads((path / RECORD).read_text(encoding="utf-8"))
        t = d.get("found_t_ns")
        return QuarantineEntry(path, str(d["name"]), str(d["reason"]), str(d.get("detail", "")),
                               int(t) if isinstance(t, int) else None)  # fmt: skip
    except (OSError, ValueError, KeyError, TypeError, AttributeError):
        return QuarantineEntry(path, path.name, "unknown", f"{RECORD} missing or unreadable", None)


def _age_key(e: QuarantineEntry) -> tuple[int, str]:
    if e.found_t_ns is not None:
        return e.found_t_ns, e.path.name
    try:
        return e.path.stat().st_mtime_ns, e.path.name
    except OSError:
        return 0, e.path.name


def _utc(t_ns: int) -> str:
    return datetime.fromtimestamp(t_ns / 1e9, tz=UTC).isoformat(timespec="seconds")


def _write_record(path: Path, data: dict[str, Any]) -> None:
    tmp = path.with_name(f".{path.name}.tmp")
    try:
        with open(tmp, "wb") as f:
            f.write((json.dumps(data, indent=1) + "\n").encode("utf-8"))
            f.flush()
            os.fsync(f.fileno())
        os.replace(tmp, path)
    except OSError:
        tmp.unlink(missing_ok=True)
        raise
