"""The device on simulated hardware: a `SimWorld` and the sim backends around it, the
simulated user that slews where the guidance says, and the truth for each bundle.

The user first points the camera at the sky with the Sun behind them (the terrain they will
then face is lit), and when the state machine asks for the slew, turns to the horizon in
``slew_s`` seconds.
"""

from __future__ import annotations

import math
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import numpy as np

from horizon_nav.appliance.capture import CaptureOptions
from horizon_nav.appliance.hal.button_sim import SimButton
from horizon_nav.appliance.hal.camera_sim import SimCamera, SimCameraOptions
from horizon_nav.appliance.hal.clock_sim import SimClock
from horizon_nav.appliance.hal.gnss_sim import SimGnss, SimGnssOptions
from horizon_nav.appliance.hal.imu_sim import SimImu, SimImuOptions
from horizon_nav.appliance.hal.indicator_sim import SimIndicator
from horizon_nav.appliance.hal.sim_world import SimWorld, SimWorldOptions
from horizon_nav.appliance.runner import Devices, RunnerSetup
from horizon_nav.core.camera import CameraModel, paper_camera
from horizon_nav.core.dem.terrain import Terrain
from horizon_nav.core.imu.calibration import ImuCalibration
from horizon_nav.core.locate_bundle import BundlePrior
from horizon_nav.sim.imu import PROFILES, ImuUnitErrors
from horizon_nav.sim.scenario import sunlit_time_ns

DEFAULT_SEARCH_START_NS = 1_798_761_600_000_000_000  # 2027-01-01T00:00Z
CALIBRATION_SLEW_S = 4.0  # the sim user's slew between a calibration's orientations


@dataclass(frozen=True)
class SimDeviceOptions:
    """``imu_profile`` (mems | tactical); ``slew_s``: how long the user takes to turn to the
    horizon; ``speed``: sim seconds per wall second (1: real time; None: a manual clock that
    moves only when the runner steps it, so a seed gives the same press at any machine load:
    run the runner with ``imu_thread=False``); ``prior_offset_m``: how
    far off the prior the device is told is (random bearing); ``seed``; ``gnss``: a simulated
    GNSS receiver at the truth (None: no receiver); ``calibration``: the device's sky
    calibration of its IMU (the unit is `ImuUnitErrors.for_device` of the seed, so a session
    simulated with that seed calibrates this very part); None: with ``calibrated`` the
    simulated 10-image sky session of this unit (`sim.device_calibration`, cached), without
    it none (the part's uncalibrated datasheet figures); ``temperature_c``: the IMU's
    temperature."""

    imu_profile: str = "mems"
    slew_s: float = 3.0
    speed: float | None = 1.0
    prior_offset_m: float = 300.0
    prior_sigma_m: float = 500.0
    star_elevation_deg: float = 60.0
    seed: int = 0
    gnss: SimGnssOptions | None = None
    calibration: ImuCalibration | None = None
    calibrated: bool = True
    temperature_c: float = 20.0

    def resolved_calibration(self, body: str, cache_dir: Path | None) -> ImuCalibration | None:
        """The calibration the device runs with (the class docstring)."""
        if self.calibration is not None or not self.calibrated:
            return self.calibration
        from horizon_nav.sim.device_calibration import (
            SimCalibrationRequest,
            sim_device_calibration,
        )

        request = SimCalibrationRequest(profile=self.imu_profile, seed=self.seed, body=body)
        return sim_device_calibration(request, cache_dir)


@dataclass
class SimDevice:
    devices: Devices
    world: SimWorld
    button: SimButton
    indicator: SimIndicator
    imu: SimImu
    gnss: SimGnss | None = None


def sim_capture_options(speed: float | None) -> CaptureOptions:
    """The hardware's timeouts, 4x longer in wall time: the sim camera ray-traces every frame
    (2-15 s on a loaded 2-core machine), which is slow, not a fault; a sim clock running
    ``speed`` times real time needs them ``speed`` times longer again in its own seconds."""
    if speed is None:  # manual time: rendering takes no device time, hardware timeouts hold
        return CaptureOptions()
    k = 4.0 * max(1.0, speed)
    return CaptureOptions(timeouts_s=tuple((p, k * s) for p, s in CaptureOptions().timeouts_s))


def build_sim_device(
    terrain: Terrain,
    *,
    lat_deg: float,
    lon_deg: float,
    cache_dir: Path,
    camera: CameraModel | None = None,
    t_ns: int | None = None,
    options: SimDeviceOptions = SimDeviceOptions(),
) -> tuple[SimDevice, RunnerSetup]:
    """The sim backends and the runner's set-up (prior ``prior_offset_m`` off the truth)."""
    cam = camera or paper_camera()
    if t_ns is None:
        t_ns = sunlit_time_ns(terrain, lat_deg, lon_deg, start_ns=DEFAULT_SEARCH_START_NS)
    start = t_ns
    clock = SimClock(start, speed=options.speed)
    probe = SimWorld(terrain, lat_deg=lat_deg, lon_deg=lon_deg, clock=clock, camera=cam,
                     cache_dir=cache_dir)  # fmt: skip
    sun_az, _sun_el = probe.sun_azimuth_elevation_rad(start)
    away = math.degrees(sun_az + math.pi) % 360.0
    unit = ImuUnitErrors.for_device(PROFILES[options.imu_profile], options.seed)
    mu = unit.mount_error_rad
    world = SimWorld(
        terrain, lat_deg=lat_deg, lon_deg=lon_deg, clock=clock, camera=cam, cache_dir=cache_dir,
        options=SimWorldOptions(start_azimuth_deg=away,
                                start_elevation_deg=options.star_elevation_deg,
                                mount_error_rad=(float(mu[0]), float(mu[1]), float(mu[2]))),
    )  # fmt: skip
    camera_dev = SimCamera(world, options=SimCameraOptions(seed=options.seed))
    imu = SimImu(
        world,
        options=SimImuOptions(
            profile=options.imu_profile,
            seed=options.seed,
            unit=unit,
            temperature_c=options.temperature_c,
        ),
    )
    button = SimButton(clock=clock)
    indicator = SimIndicator(clock=clock)
    gnss = None if options.gnss is None else SimGnss(world, options.gnss)
    devices = Devices(camera=camera_dev, imu=imu, clock=clock, button=button, indicator=indicator,
                      gnss=gnss)  # fmt: skip
    rng = np.random.default_rng(options.seed)
    bearing = float(rng.uniform(0.0, 2.0 * math.pi))
    r = float(terrain.body.mean_radius_m)
    d_lat = math.degrees(options.prior_offset_m * math.cos(bearing) / r)
    d_lon = math.degrees(options.prior_offset_m * math.sin(bearing)
                         / (r * math.cos(math.radians(lat_deg))))  # fmt: skip
    prior = BundlePrior(lat_deg + d_lat, lon_deg + d_lon, options.prior_sigma_m)

    def user_slews(azimuth_rad: float) -> None:
        world.slew_to(azimuth_rad, None, duration_s=options.slew_s)

    def user_points(azimuth_rad: float, elevation_rad: float, roll_rad: float) -> None:
        plan = world.slew_to(azimuth_rad, elevation_rad, duration_s=CALIBRATION_SLEW_S,
                             roll_rad=roll_rad)  # fmt: skip
        clock.sleep(max(0.0, (plan.end_ns - clock.now_ns()) * 1e-9))

    cal = options.resolved_calibration(terrain.body.name, cache_dir)
    snapshot: dict[str, Any] = {"imu": {"temperature_c": options.temperature_c}}
    if cal is not None:
        snapshot["imu_calibration"] = cal.to_json()
    setup = RunnerSetup(
        terrain=terrain, camera_model=cam,
        R_imu_from_cam=world.R_imu_from_cam_nominal if cal is None else cal.R_imu_from_cam,
        device_id="sim", prior=prior, star_cache_dir=cache_dir, config_snapshot=snapshot,
        imu_sensor=f"sim {options.imu_profile}", sim_user=user_slews, sim_point=user_points,
        truth=lambda t0, t1: world.truth_json(star_t_ns=t0, horizon_t_ns=t1),
        options=sim_capture_options(options.speed),
        imu_calibration_source="" if cal is None else (
            "simulated sky session" if options.calibration is None else "given"),
    )  # fmt: skip
    return SimDevice(devices, world, button, indicator, imu, gnss), setup
