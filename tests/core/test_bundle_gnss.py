"""gnss.json in the capture bundle: round trip, absent in old bundles, every malformed file
named with what is wrong, and nothing written when the GNSS data is bad."""

from __future__ import annotations

import json
import math
from pathlib import Path
from typing import Any

import numpy as np
import pytest

from horizon_nav.core.bundle import (
    BundleError,
    BundleInfo,
    Exposure,
    Prior,
    read_bundle,
    write_bundle,
)
from horizon_nav.core.camera import CameraModel
from horizon_nav.core.imu import ImuSamples

T0 = 1_790_000_000_000_000_000
CAM = CameraModel(width_px=32, height_px=24, fx_px=60.0, fy_px=60.0, cx_px=15.5, cy_px=11.5)


def _info() -> BundleInfo:
    return BundleInfo(
        bundle_id="g-1", device_id="test", software_version="0.test", created_t_ns=T0,
        body="earth", camera=CAM, R_imu_from_cam=np.eye(3),
        star=Exposure("star.png", T0, 0.2), horizon=Exposure("horizon.png", T0 + 9 * 10**9, 0.01),
        imu_file="imu.csv", imu_sensor="test", prior=Prior(34.29, -118.2, None, 300.0),
    )  # fmt: skip


def _fix(k: int, **kw: Any) -> dict[str, Any]:
    return {"t_ns": T0 + k * 10**9, "lat_deg": 34.29 + k * 1e-6, "lon_deg": -118.2,
            "height_m": 1012.5, "quality": 1, "hdop": 0.9, "satellites": 11, **kw}  # fmt: skip


def _write(path: Path, gnss: dict[str, Any] | None) -> Path:
    img = np.zeros((24, 32), dtype=np.uint16)
    t = T0 + np.arange(20) * 5_000_000
    imu = ImuSamples.from_arrays(t, np.zeros((20, 3)), np.tile([0.0, 0.0, 9.8], (20, 1)))
    return write_bundle(path, _info(), star=img, horizon=img, imu=imu, gnss=gnss)


def test_gnss_round_trips(tmp_path: Path) -> None:
    fixes = [_fix(k) for k in range(-3, 12)]
    fixes[0]["received_t_ns"] = fixes[0]["t_ns"] + 300_000_000  # optional: the device clock
    gnss = {"receiver": "nmea:/dev/ttyAMA0", "fixes": fixes}
    b = read_bundle(_write(tmp_path / "b", gnss))
    assert b.gnss == gnss
    assert isinstance(b.gnss["fixes"][0]["t_ns"], int)


def test_a_bundle_without_gnss_reads_as_before(tmp_path: Path) -> None:
    p = _write(tmp_path / "b", None)
    assert not (p / "gnss.json").exists()
    assert read_bundle(p).gnss is None


def test_unknown_hdop_is_null(tmp_path: Path) -> None:
    gnss = {"receiver": "nmea", "fixes": [_fix(0, hdop=math.nan), _fix(1, hdop=None)]}
    p = _write(tmp_path / "b", gnss)
    assert [f["hdop"] for f in json.loads((p / "gnss.json").read_text())["fixes"]] == [None, None]


@pytest.mark.parametrize(
    ("gnss", "says"),
    [
        ([], "not a JSON object"),
        ({"fixes": []}, "'receiver'"),
        ({"receiver": "x", "fixes": {}}, "'fixes' must be a list"),
        ({"receiver": "x", "fixes": [{"t_ns": 1}]}, "fixes[0]: missing lat_deg"),
        ({"receiver": "x", "fixes": [_fix(0), _fix(1, lat_deg=91.0)]}, "fixes[1]: lat_deg"),
        ({"receiver": "x", "fixes": [_fix(0, quality="1")]}, "quality must be an integer"),
        ({"receiver": "x", "fixes": [_fix(0, t_ns=1.5)]}, "t_ns must be an integer"),
        ({"receiver": "x", "fixes": [_fix(0, height_m=math.inf)]}, "height_m"),
        ({"receiver": "x", "fixes": [_fix(0, satellites=True)]}, "satellites"),
    ],
)
def test_malformed_gnss_json_names_the_file_and_the_problem(
    tmp_path: Path, gnss: Any, says: str
) -> None:
    p = _write(tmp_path / "b", None)
    (p / "gnss.json").write_text(json.dumps(gnss))
    with pytest.raises(BundleError) as e:
        read_bundle(p)
    assert str(p / "gnss.json") in str(e.value) and says in str(e.value)


def test_gnss_json_that_is_not_json(tmp_path: Path) -> None:
    p = _write(tmp_path / "b", None)
    (p / "gnss.json").write_text('{"receiver": "x", "fixes": [')
    with pytest.raises(BundleError, match=r"gnss\.json: not valid JSON"):
        read_bundle(p)


def test_bad_gnss_is_refused_before_anything_is_written(tmp_path: Path) -> None:
    with pytest.raises(BundleError, match="fixes\\[0\\]: missing"):
        _write(tmp_path / "b", {"receiver": "x", "fixes": [{"t_ns": 1}]})
    assert list(tmp_path.iterdir()) == []
