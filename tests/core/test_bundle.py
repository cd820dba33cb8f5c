"""Capture bundles: round trip, versioning, and every broken file named in the error."""

from __future__ import annotations

import json
from pathlib import Path

import numpy as np
import pytest

from horizon_nav.core.bundle import (
    BundleError,
    BundleInfo,
    Exposure,
    Prior,
    read_bundle,
    write_bundle,
    write_result,
)
from horizon_nav.core.camera import paper_camera
from horizon_nav.core.imu import ImuSamples

T0 = 1_790_000_000_000_000_000


def _info() -> BundleInfo:
    return BundleInfo(
        bundle_id="b-0001",
        device_id="sim-1",
        software_version="0.test",
        created_t_ns=T0,
        body="moon",
        camera=paper_camera(),
        R_imu_from_cam=np.eye(3),
        star=Exposure("star.png", T0, 0.2, 4.0),
        horizon=Exposure("horizon.png", T0 + 9_000_000_000, 0.01),
        imu_file="imu.csv",
        imu_sensor="sim mems",
        prior=Prior(25.5, 30.5, None, 300.0),
        config={"imu": {"rate_hz": 200}},
    )


def _write(path: Path) -> Path:
    rng = np.random.default_rng(0)
    img = rng.integers(0, 65535, (1024, 1024), dtype=np.uint16)
    t = T0 + np.arange(100) * 5_000_000
    imu = ImuSamples.from_arrays(t, rng.normal(0, 1e-3, (100, 3)), rng.normal(0, 1, (100, 3)))
    return write_bundle(path, _info(), star=img, horizon=img[::-1].copy(), imu=imu,
                        truth={"lat_deg": 25.5})  # fmt: skip


def test_round_trip(tmp_path: Path) -> None:
    p = _write(tmp_path / "b")
    b = read_bundle(p)
    assert b.info.to_json() == _info().to_json()
    assert b.star.dtype == np.uint16 and b.star.shape == (1024, 1024)
    assert len(b.imu) == 100 and b.truth == {"lat_deg": 25.5} and b.result is None
    write_result(p, {"ok": True})
    assert read_bundle(p).result == {"ok": True}
    assert not list(tmp_path.glob(".*partial"))
    with pytest.raises(BundleError, match="never overwritten"):
        _write(p)


def test_newer_version_and_other_formats_are_refused(tmp_path: Path) -> None:
    p = _write(tmp_path / "b")
    d = json.loads((p / "bundle.json").read_text())
    d["version"] = 99
    (p / "bundle.json").write_text(json.dumps(d))
    with pytest.raises(BundleError, match="update horizon-nav"):
        read_bundle(p)
    d["version"], d["format"] = 1, "something-else"
    (p / "bundle.json").write_text(json.dumps(d))
    with pytest.raises(BundleError, match="not a capture bundle"):
        read_bundle(p)


@pytest.mark.parametrize(
    ("damage", "message"),
    [
        (lambda p: (p / "star.png").write_bytes(b"\x89PNG broken"), "star.png: not a readable"),
        (lambda p: (p / "horizon.png").unlink(), "horizon.png: missing"),
        (lambda p: (p / "imu.csv").write_text("t_ns,x\n1,2\n"), "imu.csv"),
        (lambda p: (p / "bundle.json").write_text("{"), "not valid JSON"),
        (lambda p: (p / "truth.json").write_text("[1,"), "truth.json: not valid JSON"),
    ],
)
def test_damaged_files_are_named(tmp_path: Path, damage, message: str) -> None:  # type: ignore[no-untyped-def]
    p = _write(tmp_path / "b")
    damage(p)
    with pytest.raises(BundleError, match=message):
        read_bundle(p)


def test_missing_fields_are_named(tmp_path: Path) -> None:
    p = _write(tmp_path / "b")
    d = json.loads((p / "bundle.json").read_text())
    del d["prior"]
    (p / "bundle.json").write_text(json.dumps(d))
    with pytest.raises(BundleError, match="prior"):
        read_bundle(p)
