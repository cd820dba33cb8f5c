"""The device's capture store: one bundle directory per press under ``root``, written
durably (`core.bundle.write_bundle`: fsync, rename, fsync), a retention policy, and a full
disk reported as `StorageFull` with what to do, never a crash.

Retention: before a write, the oldest bundles are deleted while there are more than
``max_bundles`` or less than ``min_free_bytes`` free after the write. Bundles are named
``<UTC time>-<bundle id>`` so that the name orders them by time.
"""

from __future__ import annotations

import errno
import logging
import shutil
from dataclasses import dataclass
from datetime import UTC, datetime
from pathlib import Path
from typing import Any

import numpy as np
from numpy.typing import NDArray

from horizon_nav.core.bundle import BundleError, BundleInfo, remove_partial, write_bundle
from horizon_nav.core.imu import ImuSamples

log = logging.getLogger(__name__)


class StorageFull(BundleError):
    """The capture cannot be stored: the disk is full even after retention."""


@dataclass(frozen=True)
class RetentionOptions:
    """``max_bundles`` kept (oldest deleted first); ``min_free_bytes`` left free after a
    write; ``safety_factor`` on the estimated bundle size (PNG may not compress noise)."""

    max_bundles: int = 2000
    min_free_bytes: int = 256 * 1024 * 1024
    safety_factor: float = 1.5

    def __post_init__(self) -> None:
        if self.max_bundles < 1 or self.min_free_bytes < 0 or self.safety_factor < 1.0:
            raise ValueError("max_bundles >= 1, min_free_bytes >= 0, safety_factor >= 1")


class BundleStore:
    """Capture bundles under ``root`` (created). Interrupted writes found at start-up are
    removed and listed in ``recovered``."""

    def __init__(self, root: Path, retention: RetentionOptions | None = None) -> None:
        self.root = Path(root)
        self.retention = retention or RetentionOptions()
        try:
            self.root.mkdir(parents=True, exist_ok=True)
        except OSError as exc:
            raise BundleError(f"cannot create the capture store {self.root}: {exc}; set "
                              "storage.root to a writable directory") from exc  # fmt: skip
        self.recovered = remove_partial(self.root)
        for p in self.recovered:
            log.warning("removed an interrupted capture write: %s", p.name)

    def bundles(self) -> list[Path]:
        """Complete bundles, oldest first."""
        out = [p for p in self.root.iterdir() if p.is_dir() and not p.name.startswith(".")]
        return sorted(p for p in out if (p / "bundle.json").exists())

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
            if isinstance(cause, OSError) and cause.errno in (errno.ENOSPC, errno.EDQUOT):
                raise StorageFull(self._full_message(need)) from exc
            raise

    def _make_room(self, need_bytes: int) -> None:
        r = self.retention
        existing = self.bundles()
        while existing and (len(existing) >= r.max_bundles
                            or self.free_bytes() - need_bytes < r.min_free_bytes):  # fmt: skip
            oldest = existing.pop(0)
            log.info("retention: deleting %s", oldest.name)
            shutil.rmtree(oldest, ignore_errors=True)
        if self.free_bytes() - need_bytes < 0:
            raise StorageFull(self._full_message(need_bytes))

    def _full_message(self, need_bytes: int) -> str:
        return (f"the disk holding {self.root} is full ({self.free_bytes() / 1e6:.1f} MB free, "
                f"a capture needs about {need_bytes / 1e6:.1f} MB): copy off and delete old "
                "captures, or lower storage.min_free_bytes")  # fmt: skip
