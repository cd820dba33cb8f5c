"""Bundles for the capture-store tests, and the writer process of the power-loss test.

Run as a script, ``python storage_support.py serve ROOT LOG`` is a fork server: everything is
imported once, then each ``run`` line on stdin forks a writer child that saves bundles into
ROOT through `BundleStore.save` until it is killed. The child appends the index of each bundle
to LOG (fsync) before saving it, prints ``save <k> <t>`` just before the save starts
(``time.monotonic()``, s: the clock is system-wide) and ``saved <k> <duration s>``; the server
prints ``child <pid>`` for each child and ``exit <status>`` when it is gone (-9: SIGKILL).
``calibrate DIR N`` times N saves into DIR and prints ``duration <median s>``.
``python storage_support.py full-disk DIR`` runs the real full-disk check on a tiny filesystem
mounted at DIR (`_real_full_disk`).
"""

from __future__ import annotations

import errno
import gc
import json
import os
import sys
import time
import traceback
from pathlib import Path

import numpy as np

from horizon_nav.appliance.storage import BundleStore, RetentionOptions
from horizon_nav.core.bundle import BundleError, BundleInfo, Exposure, Prior, read_bundle
from horizon_nav.core.camera import CameraModel
from horizon_nav.core.imu import ImuSamples

T0 = 1_790_000_000_000_000_000
SIZE_PX = 64
CAM = CameraModel(width_px=SIZE_PX, height_px=SIZE_PX, fx_px=120.0, fy_px=120.0, cx_px=31.5,
                  cy_px=31.5)  # fmt: skip
# The writer never deletes: every bundle it started must be accounted for.
KILL_RETENTION = RetentionOptions(min_free_bytes=0, max_bundles=100_000, max_quarantined=100_000)
CHILD_LIMIT_S = 20.0  # a child nobody kills stops by itself


def info(k: int) -> BundleInfo:
    """bundle.json of bundle ``k``: named ``<UTC time>-b-<k>``, created k seconds after T0."""
    return BundleInfo(
        bundle_id=f"b-{k:04d}", device_id="test", software_version="0.test",
        created_t_ns=T0 + k * 1_000_000_000, body="moon", camera=CAM, R_imu_from_cam=np.eye(3),
        star=Exposure("star.png", T0, 0.2, 4.0), horizon=Exposure("horizon.png", T0 + 1, 0.01),
        imu_file="imu.csv", imu_sensor="test", prior=Prior(25.5, 30.5, None, 300.0), config={},
    )  # fmt: skip


def arrays(k: int) -> tuple[np.ndarray, np.ndarray, ImuSamples]:
    """Star and horizon images ((64, 64) uint16 noise) and a 50-sample (0.25 s) IMU window."""
    rng = np.random.default_rng(k)
    img = rng.integers(0, 65535, (SIZE_PX, SIZE_PX), dtype=np.uint16)
    t = T0 + np.arange(50) * 5_000_000
    imu = ImuSamples.from_arrays(t, rng.normal(0, 1e-3, (50, 3)), rng.normal(0, 1, (50, 3)))
    return img, img[::-1].copy(), imu


def save(store: BundleStore, k: int) -> Path:
    """Save bundle ``k`` (with a truth.json ``{"k": k}``)."""
    star, horizon, imu = arrays(k)
    return store.save(info(k), star=star, horizon=horizon, imu=imu, truth={"k": k})


def bundle_index(name: str) -> int:
    """``<UTC time>-b-0012`` -> 12."""
    return int(name.rsplit("-", 1)[1])


def _say(line: str) -> None:
    os.write(1, (line + "\n").encode())


def _next_index(log_path: Path) -> int:
    if not log_path.exists():
        return 0
    done = [int(x) for x in log_path.read_text().split()]
    return max(done, default=-1) + 1


def _writer(store: BundleStore, log_path: Path) -> None:
    """The child: save bundles in a loop, logging each index (fsync) before its save."""
    _say(f"child {os.getpid()}")
    k = _next_index(log_path)
    fd = os.open(log_path, os.O_WRONLY | os.O_APPEND | os.O_CREAT, 0o644)
    end = time.monotonic() + CHILD_LIMIT_S
    while time.monotonic() < end:
        os.write(fd, f"{k}\n".encode())
        os.fsync(fd)
        t0 = time.monotonic()
        _say(f"save {k} {t0:.6f}")
        save(store, k)
        _say(f"saved {k} {time.monotonic() - t0:.6f}")
        k += 1


def _calibrate(directory: Path, n: int) -> float:
    """Median duration of one `BundleStore.save` here, s (two warm-up saves first)."""
    store = BundleStore(directory, KILL_RETENTION)
    times = []
    for k in range(n + 2):
        t = time.perf_counter()
        save(store, k)
        times.append(time.perf_counter() - t)
    return float(np.median(times[2:]))


def _serve(root: Path, log_path: Path) -> None:
    """The server loop. The children share one store opened here (the test opens a new one
    after every kill: that is the restart under test; the writer's own is only a writer)."""
    store: BundleStore | None = None
    for line in sys.stdin:
        cmd = line.split()
        if cmd[:1] == ["calibrate"]:
            _say(f"duration {_calibrate(Path(cmd[1]), int(cmd[2])):.6f}")
        elif cmd == ["run"]:
            store = store or BundleStore(root, KILL_RETENTION)
            gc.freeze()  # the child's collector leaves the shared pages alone (fewer copies)
            pid = os.fork()
            if pid == 0:
                code = 1
                try:
                    _writer(store, log_path)
                    code = 0
                except BaseException:
                    traceback.print_exc()
                finally:
                    os._exit(code)
            _, status = os.waitpid(pid, 0)
            _say(f"exit {-os.WTERMSIG(status) if os.WIFSIGNALED(status) else status}")


def tree(root: Path) -> dict[str, bytes]:
    """Every file and directory under ``root`` (relative path -> contents, b"/" for a dir)."""
    return {str(p.relative_to(root)): b"/" if p.is_dir() else p.read_bytes()
            for p in sorted(Path(root).rglob("*"))}  # fmt: skip


def _fill(path: Path, leave_bytes: int) -> None:
    """Fill the filesystem of ``path`` with one file, then give back ``leave_bytes`` (whole
    4096-byte pages)."""
    fd = os.open(path, os.O_WRONLY | os.O_CREAT | os.O_TRUNC, 0o644)
    try:
        while True:
            try:
                if os.write(fd, b"\0" * 4096) < 4096:
                    break
            except OSError as exc:
                if exc.errno != errno.ENOSPC:
                    raise
                break
        size = os.lseek(fd, 0, os.SEEK_CUR) // 4096 * 4096
    finally:
        os.close(fd)
    os.truncate(path, max(0, size - leave_bytes))


def _real_full_disk(directory: Path) -> None:
    """On a tiny tmpfs at ``directory``: fill it so that a save meets the real ENOSPC at each
    of its writes in turn (0, 4, 8, ... KiB left), then free the space and save again. Prints
    one JSON line per attempt: ``leave`` (bytes), ``error`` (what the failed save raised, ""
    when it fit), ``unchanged`` (the store's files are exactly as before), ``listed`` (the
    listing too)."""
    root = directory / "store"
    store = BundleStore(root, RetentionOptions(min_free_bytes=0))
    save(store, 0)
    save(store, 1)
    # The space check passes (the disk fills between the check and the write, e.g. a log).
    BundleStore.free_bytes = lambda self: 10**12  # type: ignore[method-assign]
    for k, leave in enumerate(range(0, 64 * 1024, 4096), start=2):
        _fill(directory / "filler", leave)
        before, listed = tree(root), store.bundles()
        error = ""
        try:
            save(store, k)
        except BundleError as exc:
            error = f"{type(exc).__name__}: {exc}"
        line = {"leave": leave, "error": error, "unchanged": tree(root) == before,
                "listed": store.bundles() == listed}  # fmt: skip
        (directory / "filler").unlink()
        if error:
            read_bundle(save(store, k))  # space is back: the same capture is stored
        print(json.dumps(line), flush=True)


if __name__ == "__main__":
    if sys.argv[1] == "serve":
        _serve(Path(sys.argv[2]), Path(sys.argv[3]))
    elif sys.argv[1] == "full-disk":
        _real_full_disk(Path(sys.argv[2]))
