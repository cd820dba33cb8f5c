"""The capture store: durable writes, retention, the quarantine, a full disk."""

from __future__ import annotations

import builtins
import errno
import json
import logging
import os
import shutil
import subprocess
import sys
from collections.abc import Callable
from pathlib import Path
from typing import Any

import numpy as np
import pytest
from storage_support import arrays, bundle_index, info, save, tree

import horizon_nav.core.bundle.io as bio
import horizon_nav.core.imu.io as imu_io
from horizon_nav.appliance.quarantine import INTERRUPTED, UNREADABLE, Quarantine
from horizon_nav.appliance.storage import BundleStore, RetentionOptions, StorageFull
from horizon_nav.core.bundle import BundleError, read_bundle

SUPPORT = Path(__file__).with_name("storage_support.py")


def _clock(start_ns: int = 1_800_000_000_000_000_000) -> Callable[[], int]:
    """A fake UTC clock advancing 1 s per reading."""
    t = iter(range(start_ns, start_ns + 10**15, 1_000_000_000))
    return lambda: next(t)


def test_bundles_are_named_in_time_order_and_read_back(tmp_path: Path) -> None:
    store = BundleStore(tmp_path / "captures")
    paths = [save(store, k) for k in (3, 1, 2)]
    assert store.bundles() == sorted(paths)
    b = read_bundle(paths[0])
    assert b.info.bundle_id == "b-0003" and b.truth == {"k": 3}
    np.testing.assert_array_equal(b.star, arrays(3)[0])


def test_retention_keeps_the_newest(tmp_path: Path) -> None:
    store = BundleStore(tmp_path, RetentionOptions(max_bundles=3, min_free_bytes=0))
    for k in range(6):
        save(store, k)
    assert [bundle_index(p.name) for p in store.bundles()] == [3, 4, 5]
    assert sorted(p.name for p in tmp_path.iterdir()) == sorted(p.name for p in store.bundles())


def test_no_room_even_after_retention_is_storage_full(
    tmp_path: Path, monkeypatch: pytest.MonkeyPatch
) -> None:
    store = BundleStore(tmp_path, RetentionOptions(min_free_bytes=10**6))
    save(store, 0)
    monkeypatch.setattr(BundleStore, "free_bytes", lambda self: 1000)
    with pytest.raises(StorageFull, match="copy off and delete old captures"):
        save(store, 1)
    assert store.bundles() == []  # retention deleted what it could first


def test_an_unwritable_root_is_a_clear_error(tmp_path: Path) -> None:
    blocker = tmp_path / "file"
    blocker.write_text("x")
    with pytest.raises(BundleError, match=r"storage\.root"):
        BundleStore(blocker / "captures")


# --- the quarantine ---------------------------------------------------------------------------


def _interrupt(store: BundleStore, k: int, files: tuple[str, ...] = ("star.png",)) -> str:
    """Leave what an interrupted write of bundle ``k`` leaves: ``.<name>.partial``."""
    name = store.path_for(info(k)).name
    partial = store.root / f".{name}.partial"
    partial.mkdir()
    for f in files:
        (partial / f).write_bytes(b"\x89PNG half")
    return name


def test_an_interrupted_write_is_quarantined_not_deleted(
    tmp_path: Path, caplog: pytest.LogCaptureFixture
) -> None:
    store = BundleStore(tmp_path)
    kept = save(store, 0)
    name = _interrupt(store, 1)
    with caplog.at_level(logging.WARNING):
        store = BundleStore(tmp_path, now_ns=_clock())
    (e,) = store.quarantined
    assert e.path == tmp_path / "quarantine" / f"{name}-interrupted-write"
    assert (e.path / "star.png").read_bytes() == b"\x89PNG half"  # moved, not deleted
    record = json.loads((e.path / "quarantine.json").read_text())
    assert record["name"] == name and record["reason"] == INTERRUPTED
    assert record["found_utc"] == "2027-01-15T08:00:00+00:00" and "star.png" in record["detail"]
    assert store.recovered == [e.path]
    assert store.bundles() == [kept] and not list(tmp_path.glob(".*"))
    assert any("quarantined" in r.message and "not stored" in r.message for r in caplog.records)
    summary = store.quarantine_summary()
    assert "\n" not in summary
    assert "1 quarantined at start (1 interrupted write); 1 held in" in summary
    assert "copy them off" in summary
    assert BundleStore(tmp_path).quarantined == []  # reported once, kept
    assert "none quarantined at start; 1 held" in BundleStore(tmp_path).quarantine_summary()


def test_bundles_that_fail_the_start_check_are_quarantined_with_the_reason(
    tmp_path: Path,
) -> None:
    store = BundleStore(tmp_path)
    good, bad_json, no_image, empty_imu = (save(store, k) for k in range(4))
    (bad_json / "bundle.json").write_text('{"format": "horizon-nav-bun')
    (no_image / "horizon.png").unlink()
    (empty_imu / "imu.csv").write_bytes(b"")
    (tmp_path / "stray").mkdir()  # a directory that claims no bundle.json
    store = BundleStore(tmp_path)
    why = {e.name: e.detail for e in store.quarantined}
    assert all(e.reason == UNREADABLE for e in store.quarantined)
    assert "not valid JSON" in why[bad_json.name]
    assert "horizon.png: named by bundle.json but missing" in why[no_image.name]
    assert "imu.csv: named by bundle.json but empty" in why[empty_imu.name]
    assert "bundle.json: missing" in why["stray"]
    assert store.bundles() == [good]
    assert "4 quarantined at start (4 unreadable)" in store.quarantine_summary()


def test_a_bundle_that_cannot_be_moved_is_still_never_listed(
    tmp_path: Path, monkeypatch: pytest.MonkeyPatch, caplog: pytest.LogCaptureFixture
) -> None:
    store = BundleStore(tmp_path)
    good, bad = save(store, 0), save(store, 1)
    (bad / "star.png").unlink()

    def refuse(*args: Any, **kwargs: Any) -> Any:
        raise OSError(errno.EROFS, "Read-only file system")

    monkeypatch.setattr(Quarantine, "admit", refuse)
    store = BundleStore(tmp_path)
    assert store.bundles() == [good] and bad.exists()
    assert any("cannot move" in r.message and "restart" in r.message for r in caplog.records)


def test_the_quarantine_keeps_50_and_retention_never_touches_it(tmp_path: Path) -> None:
    """52 interrupted writes: the 2 found first go; saving past max_bundles deletes captures,
    never quarantined ones, and they never count as captures."""
    opts = RetentionOptions(max_bundles=2, min_free_bytes=0)
    clock = _clock()
    store = BundleStore(tmp_path, opts, now_ns=clock)
    names = [_interrupt(store, k) for k in range(30)]
    BundleStore(tmp_path, opts, now_ns=clock)
    names += [_interrupt(store, k) for k in range(30, 52)]
    store = BundleStore(tmp_path, opts, now_ns=clock)
    held = store.quarantine.entries()
    assert [e.name for e in held] == names[2:]
    for k in range(100, 105):
        save(store, k)
    assert [bundle_index(p.name) for p in store.bundles()] == [103, 104]
    assert store.quarantine.entries() == held
    assert "50 held" in store.quarantine_summary() and "limit 50" in store.quarantine_summary()


def test_a_deletion_a_kill_interrupted_is_finished_not_quarantined(tmp_path: Path) -> None:
    store = BundleStore(tmp_path)
    doomed = save(store, 0)
    doomed.rename(tmp_path / f".{doomed.name}.deleting")
    (tmp_path / f".{doomed.name}.deleting" / "star.png").unlink()  # half deleted
    store = BundleStore(tmp_path)
    assert store.quarantined == [] and store.bundles() == [] and list(tmp_path.iterdir()) == []


# --- a full disk ------------------------------------------------------------------------------


class DiskFills:
    """Counts the file-system writes of a save (each written file's first write and its close,
    every fsync, mkdir and rename) and fails number ``fail_at`` with ENOSPC."""

    def __init__(self, fail_at: int | None) -> None:
        self.fail_at = fail_at
        self.ops: list[str] = []

    def hit(self, what: str) -> None:
        self.ops.append(what)
        if len(self.ops) - 1 == self.fail_at:
            raise OSError(errno.ENOSPC, os.strerror(errno.ENOSPC), what)

    def open(self, file: Any, mode: str = "r", *args: Any, **kwargs: Any) -> Any:
        f = builtins.open(file, mode, *args, **kwargs)  # noqa: SIM115 (the wrapper closes it)
        return _Filling(f, self, Path(file).name) if set(mode) & set("wa+") else f

    def install(self, m: pytest.MonkeyPatch) -> None:
        real_fsync, real_replace, real_mkdir = os.fsync, os.replace, Path.mkdir
        for module in (bio, imu_io):
            m.setattr(module, "open", self.open, raising=False)

        def fsync(fd: int) -> None:
            self.hit(f"fsync {Path(os.readlink(f'/proc/self/fd/{fd}')).name}")
            real_fsync(fd)

        def replace(src: Any, dst: Any) -> None:
            self.hit(f"rename {Path(src).name} -> {Path(dst).name}")
            real_replace(src, dst)

        def mkdir(path: Path, *args: Any, **kwargs: Any) -> None:
            self.hit(f"mkdir {path.name}")
            real_mkdir(path, *args, **kwargs)

        m.setattr(os, "fsync", fsync)
        m.setattr(os, "replace", replace)
        m.setattr(Path, "mkdir", mkdir)


class _Filling:
    """A file whose first write and whose close (the flush) can meet a full disk."""

    def __init__(self, f: Any, disk: DiskFills, name: str) -> None:
        self._f, self._disk, self._name, self._written = f, disk, name, False

    def write(self, data: Any) -> int:
        if not self._written:
            self._written = True
            self._disk.hit(f"write {self._name}")
        return int(self._f.write(data))

    def close(self) -> None:
        try:
            if self._written and not self._f.closed:
                self._disk.hit(f"close {self._name}")
        finally:
            self._f.close()

    def __enter__(self) -> _Filling:
        return self

    def __exit__(self, *exc: object) -> None:
        self.close()

    def __getattr__(self, name: str) -> Any:
        return getattr(self._f, name)


def _save_with(disk: DiskFills, store: BundleStore, k: int) -> Path:
    with pytest.MonkeyPatch.context() as m:
        disk.install(m)
        return save(store, k)


def test_a_full_disk_at_every_write_of_a_save_leaves_the_store_as_it_was(tmp_path: Path) -> None:
    """ENOSPC injected at each write of one save in turn: StorageFull saying what to do, not
    one file of the store changed (earlier bundles untouched, nothing partial), and the same
    save succeeds once there is space again."""
    store = BundleStore(tmp_path, RetentionOptions(min_free_bytes=0))
    save(store, 0)
    counting = DiskFills(None)
    _save_with(counting, store, 1)
    assert len(counting.ops) >= 15, counting.ops  # every file, fsync and rename was seen
    for i, op in enumerate(counting.ops):
        k = 2 + i
        before, listed = tree(tmp_path), store.bundles()
        with pytest.raises(StorageFull) as err:
            _save_with(DiskFills(i), store, k)
        msg = str(err.value)
        assert "was not stored (No space left on device)" in msg, (op, msg)
        assert "is full" in msg and "copy off and delete old captures" in msg, (op, msg)
        assert tree(tmp_path) == before, f"ENOSPC at {op!r} changed the store"
        assert store.bundles() == listed
        assert read_bundle(save(store, k)).truth == {"k": k}, f"after ENOSPC at {op!r}"
    assert BundleStore(tmp_path).quarantined == []


def _unprivileged_tmpfs() -> bool:
    if shutil.which("unshare") is None:
        return False
    try:
        cmd = ["unshare", "-Urm", "sh", "-c", "mount -t tmpfs -o size=64k tmpfs /mnt"]
        return subprocess.run(cmd, capture_output=True, timeout=10).returncode == 0
    except (OSError, subprocess.TimeoutExpired):
        return False


def test_a_real_full_disk_leaves_the_store_as_it_was(tmp_path: Path) -> None:
    """The kernel's own ENOSPC, on a 4 MiB tmpfs in a private user + mount namespace (no
    privileges, nothing mounted outside the test): filled to 0, 4, 8, ... KiB left, every
    save that does not fit is StorageFull, changes nothing, and fits once space returns."""
    if not _unprivileged_tmpfs():
        pytest.skip("unprivileged user namespaces are not available (unshare -Urm)")
    disk = tmp_path / "disk"
    disk.mkdir()
    script = 'mount -t tmpfs -o size=4m tmpfs "$1" && exec "$2" "$3" full-disk "$1"'
    cmd = ["unshare", "-Urm", "sh", "-c", script, "sh", str(disk), sys.executable, str(SUPPORT)]
    run = subprocess.run(cmd, capture_output=True, text=True, timeout=120)
    assert run.returncode == 0, run.stderr
    lines = [json.loads(x) for x in run.stdout.splitlines()]
    failed = [x for x in lines if x["error"]]
    assert len(failed) >= 5, lines  # the first attempts cannot fit
    assert not lines[-1]["error"], "64 KiB left should fit a bundle"
    for x in failed:
        assert x["error"].startswith("StorageFull:") and "is full" in x["error"], x
        assert x["unchanged"] and x["listed"], x
