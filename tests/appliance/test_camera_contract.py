"""What every `Camera` must do, checked on each backend that runs here (sim, replay)."""

from __future__ import annotations

import math
from collections.abc import Callable
from pathlib import Path

import numpy as np
import pytest

from horizon_nav.appliance.hal.base import Camera, HalError
from horizon_nav.core.camera import CameraModel

F = 64.0 / math.tan(math.radians(15.0))
TINY = CameraModel(width_px=128, height_px=128, fx_px=F, fy_px=F, cx_px=63.5, cy_px=63.5)


def _sim(gld100_site, star_cache_dir: Path, tmp_path: Path) -> Camera:  # type: ignore[no-untyped-def]
    from horizon_nav.appliance.hal.camera_sim import SimCamera
    from horizon_nav.appliance.hal.clock_sim import SimClock
    from horizon_nav.appliance.hal.sim_world import SimWorld

    terrain, _obs = gld100_site
    world = SimWorld(terrain, lat_deg=25.5, lon_deg=30.5, clock=SimClock(1_799_949_600_000_000_000),
                     camera=TINY, cache_dir=star_cache_dir)  # fmt: skip
    return SimCamera(world)


def _replay(gld100_site, star_cache_dir: Path, tmp_path: Path) -> Camera:  # type: ignore[no-untyped-def]
    from horizon_nav.appliance.hal.camera_replay import ReplayCamera
    from horizon_nav.appliance.hal.imu_replay import replay_clock
    from horizon_nav.core.bundle import BundleInfo, Exposure, Prior, read_bundle, write_bundle
    from horizon_nav.core.imu import ImuSamples

    t0 = 1_799_949_600_000_000_000
    info = BundleInfo(
        bundle_id="c-1", device_id="test", software_version="0", created_t_ns=t0 + 5 * 10**9,
        body="moon", camera=TINY, R_imu_from_cam=np.eye(3),
        star=Exposure("star.png", t0, 0.2, 1.0),
        horizon=Exposure("horizon.png", t0 + 5 * 10**9, 0.01),
        imu_file="imu.csv", imu_sensor="test", prior=Prior(25.5, 30.5, None, 300.0), config={},
    )  # fmt: skip
    rng = np.random.default_rng(0)
    img = rng.integers(0, 4000, (128, 128), dtype=np.uint16)
    t = t0 - 10**9 + np.arange(1400) * 5_000_000
    imu = ImuSamples.from_arrays(t, np.zeros((1400, 3)), np.tile([0.0, 0.0, 1.62], (1400, 1)))
    path = write_bundle(tmp_path / "b", info, star=img, horizon=img, imu=imu)
    bundle = read_bundle(path)
    return ReplayCamera(bundle, clock=replay_clock(bundle, speed=1000.0))


BACKENDS: dict[str, Callable[..., Camera]] = {"sim": _sim, "replay": _replay}


@pytest.mark.parametrize("backend", sorted(BACKENDS))
def test_camera_contract(backend: str, gld100_site, star_cache_dir, tmp_path) -> None:  # type: ignore[no-untyped-def]
    cam = BACKENDS[backend](gld100_site, star_cache_dir, tmp_path)
    assert isinstance(cam, Camera)
    a = cam.capture(exposure_s=0.2, gain=1.0)
    b = cam.capture(exposure_s=0.01, gain=1.0)
    for f in (a, b):
        assert f.image.dtype == np.uint16 and f.image.shape == (TINY.height_px, TINY.width_px)
        assert isinstance(f.t_ns, int) and f.t_ns > 1_700_000_000 * 10**9  # UTC ns
        assert f.exposure_s > 0 and f.gain >= 1.0 and 0 < f.saturated_dn <= 65535
    assert b.t_ns > a.t_ns  # frames come in time order
    cam.close()
    cam.close()  # idempotent
    with pytest.raises(HalError, match="close"):
        cam.capture(exposure_s=0.2, gain=1.0)
