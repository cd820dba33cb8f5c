"""The device's capture store: one bundle directory per press under ``root``, written
durably (`core.bundle.write_bundle`: fsync, rename, fsync), a retention policy, a quarantine
for what cannot be trusted, and a full disk reported as `StorageFull` with what to do, never a
crash.

Start-up: deletions a kill interrupted are finished; interrupted writes (``.<name>.partial``)
and complete bundles that fail the cheap check (`core.bundle.check_bundle_files`) are moved
into the quarantine (`appliance.quarantine`), listed in ``BundleStore.quarantined``, logged as
warnings and summarised by `BundleStore.quarantine_summary`. Quarantined bundles are never
listed by `BundleStore.bundles` (they are not captures), and only the quarantine's own limit
deletes them.

Retention: before a write, the oldest bundles are deleted while there are more than
``max_bundles`` or less than ``min_free_bytes`` free after the write. Bundles are named
``<UTC time>-<bundle id>`` so that the name orders them by time.
"""

from __future__ import annotations

import errno
import logging
import os
import shutil
import time
from collections import Counter
from collections.abc import Callable
from dataclasses import dataclass
from datetime import UTC, datetime
from pathlib import Path
from typing import Any

import numpy as np
from numpy.typing import NDArray

from horizon_nav.appliance.quarantine import (
    INTERRUPTED,
    QUARANTINE_DIR,
    UNREADABLE,
    WHAT_TO_DO,
    Quarantine,
    QuarantineEntry,
    discard_tree,
    finish_deletions,
)
from horizon_nav.core.bundle import (
    BundleError,
    BundleInfo,
    check_bundle_files,
    partial_dirs,
    partial_name,
    write_bundle,
)
from horizon_nav.core.imu import ImuSamples

log = logging.getLogger(__name__)

_FULL_ERRNOS = (errno.ENOSPC, errno.EDQUOT)


class StorageFull(BundleError):
    """The capture cannot be stored: the disk is full even after retention."""


@dataclass(frozen=True)
class RetentionOptions:
    """``max_bundles`` kept (oldest deleted first); ``min_free_bytes`` left free after a
    write; ``safety_factor`` on the estimated bundle size (PNG may not compress noise);
    ``max_quarantined`` directories kept in the quarantine (oldest found deleted first)."""

    max_bundles: int = 2000
    min_free_bytes: int = 256 * 1024 * 1024
    safety_factor: float = 1.5
    max_quarantined: int = 50

    def __post_init__(self) -> None:
        if (self.max_bundles < 1 or self.min_free_bytes < 0 or self.safety_factor < 1.0
                or self.max_quarantined < 0):  # fmt: skip
            raise ValueError("max_bundles >= 1, min_free_bytes >= 0, safety_factor >= 1, "
                             "max_quarantined >= 0")  # fmt: skip


class BundleStore:
    """Capture bundles under ``root`` (created). At start-up, interrupted writes and bundles
    that fail the cheap check are quarantined (``quarantined``, this start's entries);
    ``now_ns()`` (UTC ns) dates the quarantine records."""

    def __init__(self, root: Path, retention: RetentionOptions | None = None, *,
                 now_ns: Callable[[], int] = time.time_ns) -> None:  # fmt: skip
        self.root = Path(root)
        self.retention = retention or RetentionOptions()
        try:
            self.root.mkdir(parents=True, exist_ok=True)
        except OSError as exc:
            raise BundleError(f"cannot create the capture store {self.root}: {exc}; set "
                              "storage.root to a writable directory") from exc  # fmt: skip
        self.quarantine = Quarantine(self.root, max_entries=self.retention.max_quarantined,
                                     now_ns=now_ns)  # fmt: skip
        self.quarantined: list[QuarantineEntry] = []
        self._untrusted: set[Path] = set()  # failed the check but could not be moved
        self._recover()

    @property
    def recovered(self) -> list[Path]:
        """Where this start's quarantined directories are now (the older name)."""
        return [e.path for e in self.quarantined]

    def _recover(self) -> None:
        """Finish interrupted deletions, quarantine interrupted writes and unreadable bundles,
        keep the quarantine within its limit."""
        for p in finish_deletions(self.root):
            log.info("finished deleting %s (a deletion was interrupted)", p.name)
        for p in partial_dirs(self.root):
            self._quarantine(p, partial_name(p), INTERRUPTED, _partial_detail(p))
        for p in self._candidates():
            try:
                check_bundle_files(p)
            except BundleError as exc:
                self._quarantine(p, p.name, UNREADABLE, str(exc))
        if self.quarantined:
            self.quarantine.flush()
        for e in self.quarantine.prune():
            log.info("quarantine: deleted the oldest entry %s (limit %d)", e.path.name,
                     self.quarantine.max_entries)  # fmt: skip

    def _quarantine(self, path: Path, name: str, reason: str, detail: str) -> None:
        try:
            entry = self.quarantine.admit(path, name=name, reason=reason, detail=detail)
        except OSError as exc:
            if reason == UNREADABLE:
                self._untrusted.add(path)  # never listed as a capture, even where it is
            log.error("cannot move %s into %s (%s): %s; it is not used as a capture. Free "
                      "space or fix the permissions and restart", path, self.quarantine.dir,
                      detail, exc)  # fmt: skip
            return
        self.quarantined.append(entry)
        log.warning("quarantined %s (%s: %s) as %s: %s", name, reason, detail, entry.path,
                    WHAT_TO_DO[reason])  # fmt: skip

    def quarantine_summary(self) -> str:
        """One line for the operator (health detail, systemd status, the log): what this start
        quarantined, what the quarantine holds, what to do."""
        held = len(self.quarantine.entries())
        if not held and not self.quarantined:
            return "capture store: nothing quarantined"
        found = Counter(e.reason for e in self.quarantined)
        now = ", ".join(f"{n} {r}" for r, n in sorted(found.items()))
        start = f"{len(self.quarantined)} quarantined at start ({now})" if found else (
            "none quarantined at start")  # fmt: skip
        return (f"capture store: {start}; {held} held in {self.quarantine.dir} (limit "
                f"{self.quarantine.max_entries}, oldest deleted first): these are not captures;"
                " copy them off to investigate, then delete them")  # fmt: skip

    def _candidates(self) -> list[Path]:
        """Directories in the root that should be bundles (not hidden, not the quarantine),
        by name (one directory read; this runs before every save)."""
        with os.scandir(self.root) as it:
            names = sorted(e.name for e in it if e.is_dir() and not e.name.startswith(".")
                           and e.name != QUARANTINE_DIR)  # fmt: skip
        return [p for p in (self.root / n for n in names) if p not in self._untrusted]

    def bundles(self) -> list[Path]:
        """Complete bundles, oldest first (never the quarantine's)."""
        return [p for p in self._candidates() if os.path.exists(os.path.join(p, "bundle.json"))]

    def free_bytes(self) -> int:
        return int(shutil.disk_usage(self.root).free)

    def path_for(self, info: BundleInfo) -> Path:
        stamp = datetime.fromtimestamp(info.created_t_ns / 1e9, tz=UTC).strftime("%Y%m%dT%H%M%S")
        return self.root / f"{stamp}-{info.bundle_id}"

    def save(
        self,
        info: BundleInfo,
        *,
        star: NDArray[np.uint16],
        horizon: NDArray[np.uint16],
        imu: ImuSamples,
        truth: dict[str, Any] | None = None,
        gnss: dict[str, Any] | None = None,
    ) -> Path:
        """Write one bundle (after making room); `StorageFull` when there is none. ``gnss``:
        the bundle's gnss.json (`core.bundle.format`), None without a receiver."""
        need = int(self.retention.safety_factor * (star.nbytes + horizon.nbytes
                                                   + 100 * len(imu.t_ns) + 64 * 1024))  # fmt: skip
        self._make_room(need)
        path = self.path_for(info)
        try:
            return write_bundle(path, info, star=star, horizon=horizon, imu=imu, truth=truth,
                                gnss=gnss)  # fmt: skip
        except BundleError as exc:
            cause = exc.__cause__
            if isinstance(cause, OSError) and cause.errno in _FULL_ERRNOS:
                raise StorageFull(f"{path.name} was not stored ({cause.strerror}): "
                                  + self._full_message(need)) from exc  # fmt: skip
            raise

    def _make_room(self, need_bytes: int) -> None:
        r = self.retention
        existing = self.bundles()
        while existing and (len(existing) >= r.max_bundles
                            or self.free_bytes() - need_bytes < r.min_free_bytes):  # fmt: skip
            oldest = existing.pop(0)
            log.info("retention: deleting %s", oldest.name)
            discard_tree(oldest, self.root)
        if self.free_bytes() - need_bytes < 0:
            raise StorageFull(self._full_message(need_bytes))

    def _full_message(self, need_bytes: int) -> str:
        held = len(self.quarantine.entries())
        also = f" and the {held} quarantined in {self.quarantine.dir}" if held else ""
        return (f"the disk holding {self.root} is full ({self.free_bytes() / 1e6:.1f} MB free, "
                f"a capture needs about {need_bytes / 1e6:.1f} MB): copy off and delete old "
                f"captures{also}, or lower storage.min_free_bytes")  # fmt: skip


def _partial_detail(partial: Path) -> str:
    """What an interrupted write left: the files it had written (names only)."""
    try:
        names = sorted(p.name for p in partial.iterdir())
    except OSError:
        names = []
    return "the write stopped before the bundle was complete (power cut, crash or kill); " + (
        f"it had written {', '.join(names)}" if names else "it had written nothing"
    )
