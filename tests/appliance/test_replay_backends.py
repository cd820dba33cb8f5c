"""The replay backends: a recorded capture bundle handed out again, bit for bit and in order,
on a simulated clock; a clear failure past its end; the replayed press gives the same fix."""

from __future__ import annotations

import math
import shutil
from pathlib import Path

import numpy as np
import pytest

from horizon_nav.appliance.hal.base import Camera, HalError, Imu
from horizon_nav.appliance.hal.camera_replay import ReplayCamera, ReplayExhausted
from horizon_nav.appliance.hal.clock_sim import SimClock
from horizon_nav.appliance.hal.imu_replay import ReplayImu, replay_clock
from horizon_nav.core.bundle import Bundle, read_bundle, write_bundle
from horizon_nav.core.camera import CameraModel
from horizon_nav.core.dem.terrain import Terrain
from horizon_nav.core.imu import ImuSamples

T0_NS = 1_799_949_600_000_000_000  # sunlit at the GLD100 test site (see test_sim_backends)
S = 1_000_000_000
SMALL = CameraModel.from_fov(width_px=256, height_px=256, hfov_rad=math.radians(30.0))


@pytest.fixture(scope="module")
def terrain(gld100_site) -> Terrain:  # type: ignore[no-untyped-def]
    return gld100_site[0]  # type: ignore[no-any-return]


@pytest.fixture(scope="module")
def bundle_path(
    terrain: Terrain, star_cache_dir: Path, tmp_path_factory: pytest.TempPathFactory
) -> Path:
    """A simulated press (sim.scenario) on the small camera."""
    from horizon_nav.sim.scenario import ScenarioOptions, simulate_capture

    out = tmp_path_factory.mktemp("replay") / "bundle"
    options = ScenarioOptions(azimuth_deg=200.0, t_ns=T0_NS, seed=3, imu_profile="tactical")
    return simulate_capture(terrain, lat_deg=25.5, lon_deg=30.5, out_dir=out, options=options,
                            cache_dir=star_cache_dir, camera=SMALL)  # fmt: skip


@pytest.fixture
def bundle(bundle_path: Path) -> Bundle:
    return read_bundle(bundle_path)


def _replay_press(bundle: Bundle, *, step_s: float = 0.07) -> tuple[list, ImuSamples, SimClock]:  # type: ignore[type-arg]
    """What a capture loop does: read the IMU as time passes, take the star frame, wait
    through the slew, take the horizon frame, read a little more."""
    clock = replay_clock(bundle)
    cam, imu = ReplayCamera(bundle, clock=clock), ReplayImu(bundle, clock=clock)
    reads: list[ImuSamples] = []

    def read() -> None:
        s = imu.read()
        if s is not None:
            # Nothing from the future, nothing twice.
            assert int(s.t_ns[-1]) <= clock.now_ns()
            if reads:
                assert int(s.t_ns[0]) > int(reads[-1].t_ns[-1])
            reads.append(s)

    read()
    frames = [cam.capture(exposure_s=0.2, gain=1.0)]
    while clock.now_ns() < bundle.info.horizon.t_ns - S:
        clock.advance(step_s)
        read()
    frames.append(cam.capture(exposure_s=0.01, gain=1.0))
    while imu.remaining:
        clock.advance(step_s)
        read()
    assert imu.read() is None
    samples = ImuSamples.from_arrays(
        np.concatenate([r.t_ns for r in reads]),
        np.concatenate([r.gyro_rad_s for r in reads]),
        np.concatenate([r.accel_m_s2 for r in reads]),
    )
    return frames, samples, clock


def test_replay_hands_out_the_bundle_bit_exactly_in_order(bundle: Bundle) -> None:
    frames, samples, _clock = _replay_press(bundle)
    star, horizon = frames
    for frame, exposure, image, role in ((star, bundle.info.star, bundle.star, "star"),
                                         (horizon, bundle.info.horizon, bundle.horizon,
                                          "horizon")):  # fmt: skip
        assert frame.image.dtype == np.uint16 and np.array_equal(frame.image, image)
        assert frame.t_ns == exposure.t_ns and frame.exposure_s == exposure.exposure_s
        assert frame.gain == exposure.gain and frame.metadata["role"] == role
    assert star.metadata["requested_exposure_s"] == 0.2
    assert np.array_equal(samples.t_ns, bundle.imu.t_ns)
    assert np.array_equal(samples.gyro_rad_s, bundle.imu.gyro_rad_s)
    assert np.array_equal(samples.accel_m_s2, bundle.imu.accel_m_s2)


def test_replay_camera_waits_for_the_frame_and_fails_clearly_past_the_end(
    bundle: Bundle,
) -> None:
    clock = replay_clock(bundle)
    assert clock.now_ns() == bundle.info.star.t_ns
    cam = ReplayCamera(bundle, clock=clock)
    assert isinstance(cam, Camera) and cam.remaining == 2
    cam.capture(exposure_s=0.2, gain=1.0)
    # Blocks (on the simulated clock) until the star exposure has ended.
    assert clock.now_ns() == bundle.info.star.t_ns + round(0.5 * bundle.info.star.exposure_s * S)
    cam.capture(exposure_s=0.01, gain=1.0)
    assert clock.now_ns() >= bundle.info.horizon.t_ns
    with pytest.raises(ReplayExhausted, match="holds 2 frames") as err:
        cam.capture(exposure_s=0.01, gain=1.0)
    assert isinstance(err.value, HalError) and bundle.info.bundle_id in str(err.value)
    cam.close()
    with pytest.raises(HalError, match="after close"):
        cam.capture(exposure_s=0.01, gain=1.0)


def test_replay_imu_follows_the_clock(bundle: Bundle) -> None:
    clock = replay_clock(bundle)
    imu = ReplayImu(bundle, clock=clock)
    assert isinstance(imu, Imu) and imu.self_test().ok
    assert imu.rate_hz == pytest.approx(200.0)
    first = imu.read()  # the still window recorded before the star image
    assert first is not None and int(first.t_ns[-1]) <= bundle.info.star.t_ns
    assert int(first.t_ns[0]) == int(bundle.imu.t_ns[0])
    assert imu.read() is None  # the clock has not moved
    clock.advance(0.0301)
    s = imu.read()
    assert s is not None and len(s) == 6
    clock.advance_to(int(bundle.imu.t_ns[-1]) + S)
    rest = imu.read()
    assert rest is not None and imu.remaining == 0
    assert len(first) + len(s) + len(rest) == len(bundle.imu)
    assert imu.read() is None


def test_replay_of_a_missing_or_broken_bundle_is_a_hal_error(
    bundle_path: Path, tmp_path: Path
) -> None:
    clock = SimClock(T0_NS)
    with pytest.raises(HalError, match=r"replay camera: cannot replay .*not a bundle"):
        ReplayCamera(tmp_path / "nothing", clock=clock)
    broken = tmp_path / "broken"
    shutil.copytree(bundle_path, broken)
    (broken / "imu.csv").unlink()
    with pytest.raises(HalError, match=r"replay IMU: cannot replay .*imu\.csv"):
        ReplayImu(broken, clock=clock)


def test_a_replayed_press_reproduces_its_result(
    bundle: Bundle, terrain: Terrain, star_cache_dir: Path, tmp_path: Path
) -> None:
    """The replayed frames and samples, written as a new bundle, solve to the same fix."""
    from horizon_nav.core.locate_bundle import locate_bundle

    frames, samples, _clock = _replay_press(bundle, step_s=0.013)
    path = write_bundle(tmp_path / "replayed", bundle.info, star=frames[0].image,
                        horizon=frames[1].image, imu=samples, truth=bundle.truth)  # fmt: skip
    original = locate_bundle(bundle, terrain, star_cache_dir=star_cache_dir)
    replayed = locate_bundle(read_bundle(path), terrain, star_cache_dir=star_cache_dir)
    assert original["ok"], original["reason"]
    assert replayed["ok"] and replayed["position_body_m"] == original["position_body_m"]
    assert replayed["covariance_enu_m2"] == original["covariance_enu_m2"]
