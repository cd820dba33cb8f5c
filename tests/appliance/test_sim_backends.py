"""The sim backends: clocks, the world's attitude, the camera (stars solvable, skyline where the
prediction says, exposure and gain), the IMU (integrates to the true slew, dropouts), and a
closed-loop capture from the backends to a fix."""

from __future__ import annotations

import logging
import math
import time
from pathlib import Path

import numpy as np
import pytest

from horizon_nav.appliance.hal.base import Camera, Clock, HalError, Imu
from horizon_nav.appliance.hal.camera_sim import SimCamera, SimCameraOptions
from horizon_nav.appliance.hal.clock_sim import SimClock
from horizon_nav.appliance.hal.clock_system import SystemClock
from horizon_nav.appliance.hal.imu_sim import SimImu, SimImuOptions
from horizon_nav.appliance.hal.sim_world import SimWorld, SimWorldOptions
from horizon_nav.core.camera import CameraModel
from horizon_nav.core.dem.terrain import Terrain
from horizon_nav.core.imu import ImuSamples, SlewFailed, estimate_gyro_bias, integrate_gyro
from horizon_nav.core.stars import (
    StarAttitude,
    angle_between_rad,
    load_star_database,
    solve_star_attitude,
)
from horizon_nav.sim.imu import PROFILES, ImuErrorModel, ImuErrorProcess
from horizon_nav.sim.star_catalog import StarCatalog, load_hipparcos

# 2027-01-14T18:00Z: `sim.scenario.sunlit_time_ns` from 2027-01-01 at the GLD100 test site
# (the Sun 20-45 deg up); checked in `test_world_truth_and_sun`.
T0_NS = 1_799_949_600_000_000_000
LAT, LON, AZ_DEG = 25.5, 30.5, 200.0
S = 1_000_000_000
ARCSEC = math.pi / (180.0 * 3600.0)
SMALL = CameraModel.from_fov(width_px=256, height_px=256, hfov_rad=math.radians(30.0))


@pytest.fixture(scope="module")
def terrain(gld100_site) -> Terrain:  # type: ignore[no-untyped-def]
    return gld100_site[0]  # type: ignore[no-any-return]


@pytest.fixture(scope="module")
def catalog(star_cache_dir: Path) -> StarCatalog:
    return load_hipparcos(star_cache_dir)


def _world(
    terrain: Terrain, catalog: StarCatalog, *, camera: CameraModel = SMALL, **options: object
) -> SimWorld:
    opts = SimWorldOptions(start_azimuth_deg=AZ_DEG, **options)  # type: ignore[arg-type]
    return SimWorld(terrain, lat_deg=LAT, lon_deg=LON, clock=SimClock(T0_NS), camera=camera,
                    options=opts, catalog=catalog)  # fmt: skip


def _drain(imu: SimImu, clock: SimClock, until_ns: int, rng: np.random.Generator) -> ImuSamples:
    """Read the IMU at irregular intervals until the clock passes ``until_ns``."""
    parts = []
    while clock.now_ns() < until_ns:
        clock.advance(float(rng.uniform(0.003, 0.25)))
        s = imu.read()
        if s is not None:
            parts.append(s)
    return ImuSamples.from_arrays(
        np.concatenate([p.t_ns for p in parts]),
        np.concatenate([p.gyro_rad_s for p in parts]),
        np.concatenate([p.accel_m_s2 for p in parts]),
    )


# --------------------------------------------------------------------------------------------
# Clocks


def test_sim_clock_manual_time_moves_only_when_told() -> None:
    clock = SimClock(T0_NS)
    assert isinstance(clock, Clock)
    assert clock.now_ns() == T0_NS and clock.monotonic_ns() == 0
    t = time.perf_counter()
    clock.sleep(3600.0)  # instant
    assert time.perf_counter() - t < 0.1
    clock.advance(0.25)
    assert clock.now_ns() == T0_NS + 3600 * S + S // 4
    clock.advance_to(T0_NS)  # already past: nothing
    assert clock.monotonic_ns() == 3600 * S + S // 4
    clock.set_ns(5 * S)
    assert clock.now_ns() == 5 * S and clock.monotonic_ns() == 3600 * S + S // 4
    clock.advance_to(7 * S)
    assert clock.now_ns() == 7 * S
    with pytest.raises(ValueError, match="never runs backwards"):
        clock.advance(-1.0)
    with pytest.raises(ValueError, match="speed"):
        SimClock(T0_NS, speed=0.0)


def test_sim_clock_fast_flows_at_its_speed() -> None:
    clock = SimClock(T0_NS, speed=100.0)
    t0, m0 = clock.now_ns(), clock.monotonic_ns()
    clock.sleep(2.0)  # 20 ms of real time
    dt = (clock.now_ns() - t0) * 1e-9
    assert 2.0 <= dt < 20.0, dt
    assert clock.monotonic_ns() - m0 >= 2 * S
    clock.advance(10.0)
    assert (clock.now_ns() - t0) * 1e-9 >= 12.0


def test_system_clock_is_utc_and_monotonic() -> None:
    clock = SystemClock()
    assert isinstance(clock, Clock)
    assert abs(clock.now_ns() - time.time_ns()) < S
    m0 = clock.monotonic_ns()
    clock.sleep(0.01)
    clock.sleep(-1.0)  # returns at once
    assert clock.monotonic_ns() - m0 >= 10_000_000


# --------------------------------------------------------------------------------------------
# The world


def test_world_slew_turns_smoothly_to_the_horizon(terrain: Terrain, catalog: StarCatalog) -> None:
    world = _world(terrain, catalog)
    R_sky = world.R_cam_from_body(T0_NS)
    R_expected = world.R_cam_from_body_pointing(math.radians(AZ_DEG), math.radians(60.0))
    assert np.allclose(R_sky, R_expected, atol=1e-12)
    start = T0_NS + 3 * S
    plan = world.slew_to(math.radians(AZ_DEG), start_ns=start, duration_s=5.0)
    # Default elevation: the horizon's at that azimuth (sweep), so it sits mid-image.
    assert plan.elevation_rad == pytest.approx(world.horizon_elevation_rad(math.radians(AZ_DEG)))
    assert plan.angle_rad == pytest.approx(math.radians(60.0) - plan.elevation_rad, abs=1e-9)
    assert np.allclose(world.R_cam_from_body(start - 1), R_sky, atol=1e-12)
    assert np.allclose(world.R_cam_from_body(plan.end_ns + 10 * S), plan.R_cam_from_body_end,
                       atol=1e-12)  # fmt: skip
    truth = world.truth(plan.end_ns)
    assert truth.azimuth_deg == pytest.approx(AZ_DEG, abs=1e-9) and not truth.moving
    assert world.truth((start + plan.end_ns) // 2).moving
    # Rates: zero outside the slew, smooth (zero at both ends) inside, and their integral is
    # the rotation.
    t = start + np.arange(0, 5 * S + 1, S // 1000, dtype=np.int64)
    w = world.omega_imu_rad_s(t)
    assert np.abs(world.omega_imu_rad_s(np.array([start - S, plan.end_ns + S]))).max() == 0.0
    assert np.linalg.norm(w[0]) < 1e-12 and np.linalg.norm(w[-1]) < 1e-12
    ideal = ImuSamples.from_arrays(t, w, world.specific_force_imu_m_s2(t))
    slew = integrate_gyro(ideal, int(t[0]), int(t[-1]))
    R_true = world.R_imu_from_body_many(t[:1])[0] @ world.R_imu_from_body_many(t[-1:])[0].T
    assert angle_between_rad(slew.R_imu0_from_imu1, R_true) < 0.1 * ARCSEC  # type: ignore[union-attr]
    # At rest the accelerometer reads g along the local up.
    f = world.specific_force_imu_m_s2(np.array([T0_NS]))[0]
    up_imu = world.R_imu_from_body_many([T0_NS])[0] @ world.observer.R_enu_from_body[2]
    assert np.allclose(f, 1.62 * up_imu)
    # Slews do not overlap and are never in the past.
    with pytest.raises(ValueError, match="scheduled until"):
        world.slew_to(0.0, 0.0, start_ns=plan.end_ns - 1)
    world.clock.advance(20.0)  # type: ignore[attr-defined]
    with pytest.raises(ValueError, match="in the past"):
        world.slew_to(0.0, 0.0, start_ns=plan.end_ns)
    world.slew_to(math.radians(AZ_DEG + 20.0), duration_s=2.0)  # a turn along the horizon
    assert world.truth(world.clock.now_ns() + 2 * S).azimuth_deg == pytest.approx(AZ_DEG + 20.0)
    # Optionally the gyro also senses the Moon's rotation (2.66e-6 rad/s) while still.
    spun = _world(terrain, catalog, gyro_senses_body_rotation=True)
    w_still = spun.omega_imu_rad_s(np.array([T0_NS]))[0]
    assert np.linalg.norm(w_still) == pytest.approx(2.6617e-6, rel=1e-9)


def test_world_truth_and_sun(terrain: Terrain, catalog: StarCatalog) -> None:
    world = _world(terrain, catalog)
    _az, el = world.sun_azimuth_elevation_rad(T0_NS)
    assert 15.0 < math.degrees(el) < 50.0
    truth = world.truth(T0_NS).to_json()
    assert truth["lat_deg"] == pytest.approx(LAT) and truth["lon_deg"] == pytest.approx(LON)
    assert truth["height_m"] == pytest.approx(world.observer.ground_height_m + 1.7)
    assert truth["elevation_deg"] == pytest.approx(60.0)
    q = np.asarray(truth["q_cam_from_body"])
    assert q[0] >= 0 and np.linalg.norm(q) == pytest.approx(1.0)
    bundle_truth = world.truth_json(star_t_ns=T0_NS, horizon_t_ns=T0_NS + 9 * S)
    assert {"p_body_m", "R_cam_from_body_star", "R_cam_from_body_horizon",
            "sun_elevation_deg", "sun_azimuth_deg"} <= set(bundle_truth)  # fmt: skip


# --------------------------------------------------------------------------------------------
# The camera


def test_star_frame_is_solvable_and_timed(
    terrain: Terrain, catalog: StarCatalog, star_cache_dir: Path
) -> None:
    world = _world(terrain, catalog)
    cam = SimCamera(world)
    assert isinstance(cam, Camera)
    t_start = world.clock.now_ns()
    frame = cam.capture(exposure_s=0.2, gain=1.0)
    assert frame.metadata["view"] == "stars" and frame.metadata["stars_drawn"] > 100
    assert frame.image.shape == (256, 256) and frame.image.dtype == np.uint16
    assert frame.t_ns == t_start + S // 10  # mid-exposure
    assert world.clock.now_ns() == t_start + round(0.23 * S)  # exposure + readout
    att = solve_star_attitude(frame.image, SMALL, load_star_database(SMALL, star_cache_dir))
    assert isinstance(att, StarAttitude), att
    R_true = world.R_cam_from_body(frame.t_ns) @ world.R_body_from_icrs(frame.t_ns)
    err = angle_between_rad(att.R_cam_from_icrs, R_true)
    print(f"star attitude error {err / ARCSEC:.1f} arcsec, {att.n_used} stars")
    assert err < 30.0 * ARCSEC and att.n_used >= 10


def test_horizon_frame_skyline_is_where_the_prediction_says(
    terrain: Terrain, catalog: StarCatalog
) -> None:
    from horizon_nav.core.horizon.extract import HorizonExtraction, extract_horizon
    from horizon_nav.core.horizon.predict import predict_camera_horizon

    world = _world(terrain, catalog)
    plan = world.slew_to(math.radians(AZ_DEG), duration_s=4.0)
    world.clock.advance_to(plan.end_ns)  # type: ignore[attr-defined]
    cam = SimCamera(world)
    frame = cam.capture(exposure_s=0.01, gain=1.0)
    assert frame.metadata["view"] == "horizon" and frame.metadata["stars_drawn"] > 0
    assert frame.metadata["smear_px"] == 0.0
    ext = extract_horizon(frame.image, camera=SMALL)
    assert isinstance(ext, HorizonExtraction), ext
    pred = predict_camera_horizon(terrain, p_cam_body=world.observer.p_body,
                                  R_cam_from_body=world.R_cam_from_body(frame.t_ns), camera=SMALL,
                                  n_points=1024)  # fmt: skip
    ok = pred.profile.ok & np.isfinite(pred.image_px).all(axis=1)
    order = np.argsort(pred.image_px[ok, 0])
    u, v = ext.uv_px[:, 0], ext.uv_px[:, 1]
    dv = v - np.interp(u, pred.image_px[ok, 0][order], pred.image_px[ok, 1][order])
    print(f"{len(dv)} skyline points, median |dv| {np.median(np.abs(dv)):.3f} px")
    assert len(dv) > 200
    assert np.median(np.abs(dv)) < 0.3 and np.percentile(np.abs(dv), 90) < 1.0


def test_exposure_and_gain_scale_signal_noise_and_saturation(
    terrain: Terrain, catalog: StarCatalog
) -> None:
    world = _world(terrain, catalog)
    plan = world.slew_to(math.radians(AZ_DEG), duration_s=4.0)
    world.clock.advance_to(plan.end_ns)  # type: ignore[attr-defined]
    cam = SimCamera(world, options=SimCameraOptions(seed=5))
    bias = cam.options.bias_dn
    frames = {e: cam.capture(exposure_s=e, gain=1.0) for e in (0.005, 0.01, 0.03, 0.1)}
    saturated = {e: float(np.mean(f.image >= f.saturated_dn)) for e, f in frames.items()}
    print("saturated fraction by exposure:", saturated)
    assert saturated[0.005] == 0.0 and saturated[0.01] < 1e-3
    assert saturated[0.005] <= saturated[0.01] <= saturated[0.03] < saturated[0.1]
    assert saturated[0.1] > 0.2
    # Unsaturated terrain (the image's bottom rows): signal proportional to the exposure,
    # relative noise falling as 1 / sqrt(signal).
    lo = frames[0.005].image[-40:].astype(float) - bias
    hi = frames[0.01].image[-40:].astype(float) - bias
    assert float(hi.mean() / lo.mean()) == pytest.approx(2.0, rel=0.05)
    sky_lo = frames[0.005].image[:20].astype(float)  # sky rows: background + read noise
    sky_hi = frames[0.1].image[:20].astype(float)
    assert float(np.median(sky_hi)) > float(np.median(sky_lo))
    # Gain: twice the DN per electron (and the ADC clips at fewer electrons).
    g2 = cam.capture(exposure_s=0.005, gain=2.0)
    ratio = float(np.mean(g2.image[-40:].astype(float) - bias) / lo.mean())
    assert ratio == pytest.approx(2.0, rel=0.05)
    assert g2.saturated_dn == 65535 and frames[0.01].saturated_dn == 65535
    # Out-of-range requests are clamped and reported.
    long = cam.capture(exposure_s=50.0, gain=0.1)
    assert long.exposure_s == cam.options.max_exposure_s and long.gain == cam.options.min_gain
    assert long.metadata["requested_exposure_s"] == 50.0
    assert float(np.mean(long.image >= long.saturated_dn)) > saturated[0.1]
    # Star frames: a longer exposure clips more stars.
    world2 = _world(terrain, catalog)
    cam2 = SimCamera(world2)
    sat = [int(np.sum(cam2.capture(exposure_s=e, gain=4.0).image >= 65535)) for e in (0.02, 1.0)]
    assert sat[0] < sat[1]
    cam.close()
    with pytest.raises(HalError, match="after close"):
        cam.capture(exposure_s=0.01, gain=1.0)


# --------------------------------------------------------------------------------------------
# The IMU


def _expected_slew_error_rad(
    model: ImuErrorModel, *, angle_rad: float, slew_s: float, still_s: float
) -> float:
    """1-sigma size of the integrated attitude error: scale factor and the two cross-axis
    couplings onto the turn on the angle, angle random walk, the still-window bias estimate's
    error and the bias drift over the slew."""
    sf = math.sqrt(model.gyro_scale_factor**2 + 2.0 * model.gyro_cross_axis**2) * angle_rad
    arw = model.gyro_noise_density * math.sqrt(slew_s)
    bias = model.gyro_noise_density / math.sqrt(still_s) * slew_s
    drift = model.gyro_bias_instability * slew_s
    return math.sqrt(sf**2 + 3.0 * (arw**2 + bias**2 + drift**2))


@pytest.mark.parametrize("profile", ["mems", "tactical"])
def test_imu_integrates_to_the_true_slew(
    terrain: Terrain, catalog: StarCatalog, profile: str
) -> None:
    seed = 11
    world = _world(terrain, catalog)
    imu = SimImu(world, options=SimImuOptions(profile=profile, seed=seed))
    assert isinstance(imu, Imu) and imu.rate_hz == 200.0
    assert imu.self_test().ok
    rng = np.random.default_rng(seed)
    clock: SimClock = world.clock  # type: ignore[assignment]
    t_star = T0_NS + 2 * S
    plan = world.slew_to(math.radians(AZ_DEG), start_ns=t_star + S, duration_s=6.0)
    t_horizon = plan.end_ns + S
    samples = _drain(imu, clock, t_horizon + S // 2, rng)
    # Reads in irregular chunks still give the one grid: no gaps, no repeats.
    assert np.all(np.diff(samples.t_ns) == 5_000_000)
    assert samples.t_ns[0] == T0_NS
    bias = estimate_gyro_bias(samples, T0_NS, t_star)
    assert bias.still, bias.reason
    from horizon_nav.core.imu import SlewOptions

    b = (float(bias.bias_rad_s[0]), float(bias.bias_rad_s[1]), float(bias.bias_rad_s[2]))
    slew = integrate_gyro(samples, t_star, t_horizon, SlewOptions(bias_rad_s=b))
    assert not isinstance(slew, SlewFailed), slew.reason
    R = world.R_imu_from_body_many(np.array([t_star, t_horizon]))
    err = angle_between_rad(slew.R_imu0_from_imu1, R[0] @ R[1].T)
    sigma = _expected_slew_error_rad(PROFILES[profile], angle_rad=plan.angle_rad,
                                     slew_s=(t_horizon - t_star) / S, still_s=2.0)  # fmt: skip
    print(f"seed {seed} {profile}: slew error {err / ARCSEC:.1f} arcsec, "
          f"1 sigma {sigma / ARCSEC:.1f} arcsec")  # fmt: skip
    assert err < 4.0 * sigma, f"seed {seed}"
    # The accelerometer sees g along the local up (within its bias) while still.
    f_mean = samples.window(T0_NS, t_star).accel_m_s2.mean(axis=0)
    f_true = world.specific_force_imu_m_s2(np.array([T0_NS]))[0]
    assert np.linalg.norm(f_mean - f_true) < 5.0 * PROFILES[profile].accel_bias * math.sqrt(3)


def test_imu_dropout_is_detected_as_a_slew_failure(terrain: Terrain, catalog: StarCatalog) -> None:
    world = _world(terrain, catalog)
    t_star = T0_NS + 2 * S
    plan = world.slew_to(math.radians(AZ_DEG), start_ns=t_star + S, duration_s=6.0)
    window = (t_star + 4 * S, t_star + 4 * S + S // 2)
    imu = SimImu(world, options=SimImuOptions(dropouts_ns=(window,)))
    clock: SimClock = world.clock  # type: ignore[assignment]
    samples = _drain(imu, clock, plan.end_ns + 2 * S, np.random.default_rng(3))
    slew = integrate_gyro(samples, t_star, plan.end_ns + S)
    assert isinstance(slew, SlewFailed) and "dropout" in slew.reason
    # Injected at run time: the same.
    world2 = _world(terrain, catalog)
    world2.slew_to(math.radians(AZ_DEG), start_ns=t_star + S, duration_s=6.0)
    imu2 = SimImu(world2)
    imu2.add_dropout(t_star + 2 * S, 0.2)
    clock2: SimClock = world2.clock  # type: ignore[assignment]
    samples2 = _drain(imu2, clock2, plan.end_ns + 2 * S, np.random.default_rng(4))
    gap = np.diff(samples2.t_ns).max() * 1e-9
    assert gap == pytest.approx(0.205, abs=0.006)
    slew2 = integrate_gyro(samples2, t_star, plan.end_ns + S)
    assert isinstance(slew2, SlewFailed) and "dropout" in slew2.reason


def test_imu_fifo_overflow_self_test_fault_and_close(
    terrain: Terrain, catalog: StarCatalog, caplog: pytest.LogCaptureFixture
) -> None:
    world = _world(terrain, catalog)
    imu = SimImu(world, options=SimImuOptions(max_backlog_s=1.0, fail_self_test=True))
    assert imu.read() is not None  # the sample at the opening time
    assert imu.read() is None  # nothing new: time has not moved
    world.clock.advance(5.0)  # type: ignore[attr-defined]
    with caplog.at_level(logging.WARNING):
        s = imu.read()
    assert s is not None and len(s) == 200 and "overflowed" in caplog.text
    assert s.t_ns[-1] == world.clock.now_ns()
    result = imu.self_test()
    assert not result.ok and "injected" in (result.reason or "")
    imu.close()
    with pytest.raises(HalError, match="after close"):
        imu.read()


def test_imu_error_process_streams_the_model() -> None:
    """Chunking does not change the statistics: still white noise at the model's density, the
    turn-on bias constant across chunks."""
    model = PROFILES["tactical"]
    proc = ImuErrorProcess(model, rate_hz=200.0, rng=np.random.default_rng(7))
    parts = [proc.apply(np.zeros((n, 3)), np.zeros((n, 3)))[0] for n in (1, 7, 500, 3, 4489)]
    w = np.concatenate(parts)
    assert w.shape == (5000, 3)
    sigma = model.gyro_noise_density * math.sqrt(200.0)
    assert np.std(w - w.mean(axis=0), axis=0) == pytest.approx(np.full(3, sigma), rel=0.1)
    assert np.abs(w.mean(axis=0) - proc.gyro_bias_rad_s).max() < 5 * sigma / math.sqrt(5000)
    ideal = ImuErrorProcess(model, rate_hz=200.0, rng=np.random.default_rng(7), ideal=True)
    x = np.ones((4, 3))
    assert np.array_equal(ideal.apply(x, x)[0], x)


# --------------------------------------------------------------------------------------------
# Closed loop: the sim backends -> a capture bundle -> a fix


def test_closed_loop_capture_from_the_sim_backends_locates(
    terrain: Terrain, catalog: StarCatalog, star_cache_dir: Path, tmp_path: Path
) -> None:
    from horizon_nav.core.bundle import BundleInfo, Exposure, Prior, read_bundle, write_bundle
    from horizon_nav.core.frames import R_enu_from_body_radial, body_to_geodetic
    from horizon_nav.core.locate_bundle import locate_bundle

    world = _world(terrain, catalog)
    clock: SimClock = world.clock  # type: ignore[assignment]
    imu = SimImu(world, options=SimImuOptions(profile="tactical", seed=2))
    cam = SimCamera(world, options=SimCameraOptions(seed=2))
    rng = np.random.default_rng(2)
    clock.advance(2.0)  # held still: the gyro bias window
    star = cam.capture(exposure_s=0.2, gain=1.0)
    plan = world.slew_to(math.radians(AZ_DEG), start_ns=clock.now_ns() + S, duration_s=5.0)
    during = _drain(imu, clock, plan.end_ns + S, rng)  # the first read drains the still window
    horizon = cam.capture(exposure_s=0.01, gain=1.0)
    after = _drain(imu, clock, horizon.t_ns + S // 2, rng)
    log_ = ImuSamples.from_arrays(
        np.concatenate((during.t_ns, after.t_ns)),
        np.concatenate((during.gyro_rad_s, after.gyro_rad_s)),
        np.concatenate((during.accel_m_s2, after.accel_m_s2)),
    )
    assert log_.t_ns[0] == T0_NS
    p_body = world.observer.p_body
    E = R_enu_from_body_radial(p_body)
    lat, lon, _h = body_to_geodetic(p_body + E.T @ np.array([300.0, -200.0, 0.0]), terrain.body)
    info = BundleInfo(
        bundle_id="sim-closed-loop", device_id="sim", software_version="test",
        created_t_ns=horizon.t_ns, body="moon", camera=SMALL, R_imu_from_cam=world.R_imu_from_cam,
        star=Exposure("star.png", star.t_ns, star.exposure_s, star.gain),
        horizon=Exposure("horizon.png", horizon.t_ns, horizon.exposure_s, horizon.gain),
        imu_file="imu.csv", imu_sensor=imu.name,
        prior=Prior(math.degrees(float(lat)), math.degrees(float(lon)), None, 500.0),
    )  # fmt: skip
    truth = world.truth_json(star_t_ns=star.t_ns, horizon_t_ns=horizon.t_ns)
    path = write_bundle(tmp_path / "bundle", info, star=star.image, horizon=horizon.image,
                        imu=log_, truth=truth)  # fmt: skip
    result = locate_bundle(read_bundle(path), terrain, star_cache_dir=star_cache_dir)
    assert result["ok"], result["reason"]
    e = E @ (np.asarray(result["position_body_m"]) - p_body)
    print(f"closed loop: fix error east {e[0]:.1f} m, north {e[1]:.1f} m, up {e[2]:.1f} m")
    assert math.hypot(e[0], e[1]) < 20.0
    # What the next fix of this view shares (the map's part), for the filter: at most the
    # fix's own covariance, the view the camera looked at.
    shared = result["shared_error"]
    C, B = np.asarray(result["covariance_enu_m2"]), np.asarray(shared["covariance_enu_m2"])
    assert np.linalg.eigvalsh(C - B).min() > -1e-6 and np.trace(B) > 0.0
    off = (shared["view_azimuth_deg"] - AZ_DEG + 180.0) % 360.0 - 180.0
    assert abs(off) < 1.0 and shared["view_width_deg"] == pytest.approx(
        math.degrees(SMALL.hfov_rad)
    )
    # The overlay: observed points, and the prediction at the fix lying on them.
    hp = result["horizon_points"]
    obs = np.asarray(hp["observed_uv_px"])
    pred = np.array(hp["predicted_uv_px"], dtype=float)  # None -> nan
    resid = np.array(hp["residual_px"], dtype=float)
    assert obs.shape == pred.shape and obs.shape[0] == len(hp["sigma_px"]) == resid.shape[0]
    ok = np.isfinite(resid)
    assert ok.mean() > 0.9
    assert np.median(np.abs(resid[ok])) < 1.0  # px: the fit's residuals
    assert np.abs(pred[ok, 0] - obs[ok, 0]).max() < 2.0  # in the pixel ray's vertical plane
    assert np.median(np.abs(pred[ok, 1] - obs[ok, 1])) < 1.0


def test_a_paused_fast_clock_stands_still_and_resumes_where_it_stopped() -> None:
    import time as _time

    from horizon_nav.appliance.hal.clock_sim import SimClock

    clock = SimClock(0, speed=50.0)
    with clock.paused():
        t0 = clock.now_ns()
        _time.sleep(0.05)  # 2.5 s of simulated time, had it flowed
        assert clock.now_ns() == t0
    t1 = clock.now_ns()
    assert 0 <= t1 - t0 < 1e9  # resumed from where it stopped, not 2.5 s later
    _time.sleep(0.02)
    assert clock.now_ns() - t1 >= 0.9e9  # and flows again, at 50x
