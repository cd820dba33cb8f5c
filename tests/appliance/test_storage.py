"""The capture store: durable writes survive a kill at any point, retention, a full disk."""

from __future__ import annotations

import errno
import os
import signal
import subprocess
import sys
import textwrap
import time
from pathlib import Path

import numpy as np
import pytest

from horizon_nav.appliance.storage import BundleStore, RetentionOptions, StorageFull
from horizon_nav.core.bundle import BundleInfo, Exposure, Prior, read_bundle
from horizon_nav.core.camera import CameraModel
from horizon_nav.core.imu import ImuSamples

T0 = 1_790_000_000_000_000_000
CAM = CameraModel(width_px=64, height_px=64, fx_px=120.0, fy_px=120.0, cx_px=31.5, cy_px=31.5)


def _info(k: int) -> BundleInfo:
    return BundleInfo(
        bundle_id=f"b-{k:04d}", device_id="test", software_version="0.test",
        created_t_ns=T0 + k * 1_000_000_000, body="moon", camera=CAM, R_imu_from_cam=np.eye(3),
        star=Exposure("star.png", T0, 0.2, 4.0), horizon=Exposure("horizon.png", T0 + 1, 0.01),
        imu_file="imu.csv", imu_sensor="test", prior=Prior(25.5, 30.5, None, 300.0), config={},
    )  # fmt: skip


def _arrays(k: int) -> tuple[np.ndarray, np.ndarray, ImuSamples]:
    rng = np.random.default_rng(k)
    img = rng.integers(0, 65535, (64, 64), dtype=np.uint16)
    t = T0 + np.arange(50) * 5_000_000
    imu = ImuSamples.from_arrays(t, rng.normal(0, 1e-3, (50, 3)), rng.normal(0, 1, (50, 3)))
    return img, img[::-1].copy(), imu


def _save(store: BundleStore, k: int) -> Path:
    star, horizon, imu = _arrays(k)
    return store.save(_info(k), star=star, horizon=horizon, imu=imu, truth={"k": k})


def test_bundles_are_named_in_time_order_and_read_back(tmp_path: Path) -> None:
    store = BundleStore(tmp_path / "captures")
    paths = [_save(store, k) for k in (3, 1, 2)]
    assert store.bundles() == sorted(paths)
    b = read_bundle(paths[0])
    assert b.info.bundle_id == "b-0003" and b.truth == {"k": 3}
    np.testing.assert_array_equal(b.star, _arrays(3)[0])


def test_retention_keeps_the_newest(tmp_path: Path) -> None:
    store = BundleStore(tmp_path, RetentionOptions(max_bundles=3, min_free_bytes=0))
    for k in range(6):
        _save(store, k)
    assert [p.name.split("-", 1)[1] for p in store.bundles()] == ["b-0003", "b-0004", "b-0005"]


def test_a_full_disk_is_reported_and_nothing_half_written_stays(
    tmp_path: Path, monkeypatch: pytest.MonkeyPatch
) -> None:
    store = BundleStore(tmp_path, RetentionOptions(min_free_bytes=0))
    _save(store, 0)
    import horizon_nav.core.bundle.io as bio

    real = bio._write_durable

    def full(path: Path, data: bytes) -> None:
        if path.name == "horizon.png":
            raise OSError(errno.ENOSPC, "No space left on device")
        real(path, data)

    monkeypatch.setattr(bio, "_write_durable", full)
    with pytest.raises(StorageFull, match=r"disk .* is full"):
        _save(store, 1)
    assert len(store.bundles()) == 1
    assert not list(tmp_path.glob(".*.partial"))


def test_no_room_even_after_retention_is_storage_full(
    tmp_path: Path, monkeypatch: pytest.MonkeyPatch
) -> None:
    store = BundleStore(tmp_path, RetentionOptions(min_free_bytes=10**6))
    _save(store, 0)
    monkeypatch.setattr(BundleStore, "free_bytes", lambda self: 1000)
    with pytest.raises(StorageFull, match="copy off and delete old captures"):
        _save(store, 1)
    assert store.bundles() == []  # retention deleted what it could first


WRITER = textwrap.dedent(
    """
    import sys, numpy as np
    sys.path.insert(0, {tests!r})
    from appliance.test_storage import BundleStore, RetentionOptions, _save
    store = BundleStore(sys.argv[1], RetentionOptions(min_free_bytes=0))
    k = 0
    print("ready", flush=True)
    while True:
        _save(store, k)
        k += 1
    """
)


def test_killing_the_writer_at_random_points_loses_nothing_written(tmp_path: Path) -> None:
    """SIGKILL a process that writes bundles in a loop, at random moments, eight times: what
    is left is only complete bundles (each readable) and partial directories that the next
    store removes."""
    root = tmp_path / "store"
    script = tmp_path / "writer.py"
    script.write_text(WRITER.format(tests=str(Path(__file__).resolve().parents[1])))
    rng = np.random.default_rng(11)
    for trial in range(8):
        proc = subprocess.Popen([sys.executable, str(script), str(root)], stdout=subprocess.PIPE,
                                env={**os.environ, "PYTHONHASHSEED": "0"})  # fmt: skip
        assert proc.stdout is not None
        assert proc.stdout.readline().strip() == b"ready", f"trial {trial}: writer did not start"
        time.sleep(float(rng.uniform(0.0, 0.3)))
        proc.send_signal(signal.SIGKILL)
        proc.wait()
        store = BundleStore(root)
        for p in store.bundles():
            read_bundle(p)  # every complete bundle is intact
        assert not list(root.glob(".*.partial")), f"trial {trial}: partial not removed"
    assert store.bundles(), "the writer never completed a bundle"


def test_an_unwritable_root_is_a_clear_error(tmp_path: Path) -> None:
    blocker = tmp_path / "file"
    blocker.write_text("x")
    from horizon_nav.core.bundle import BundleError

    with pytest.raises(BundleError, match=r"storage\.root"):
        BundleStore(blocker / "captures")
