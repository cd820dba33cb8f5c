"""``horizon-nav device``: the device service (real hardware, or ``--sim``), and the set-up
the demo shares with it."""

from __future__ import annotations

import logging
import signal
import threading
from dataclasses import dataclass, replace
from pathlib import Path
from typing import Any

from horizon_nav.appliance.config import DeviceConfig
from horizon_nav.appliance.power import LowBatteryPolicy, PowerGuard
from horizon_nav.appliance.runner import CaptureRunner, Devices, RunnerSetup
from horizon_nav.appliance.self_test import DeviceOpener, SelfTestReport, run_self_tests
from horizon_nav.appliance.service import TelemetryPublisher, serve
from horizon_nav.appliance.storage import BundleStore, RetentionOptions
from horizon_nav.appliance.telemetry import Telemetry
from horizon_nav.commands.terrain_source import cache_dir, choose_terrain
from horizon_nav.core.camera import paper_camera
from horizon_nav.core.dem.site import load_site_terrain
from horizon_nav.core.imu.calibration import CalibrationError, ImuCalibration, load_calibration
from horizon_nav.core.locate_bundle import BundlePrior

log = logging.getLogger(__name__)
TERRAIN_RADIUS_M = 155_000.0


@dataclass
class Service:
    runner: CaptureRunner
    telemetry: Telemetry | None
    publisher: TelemetryPublisher
    config: DeviceConfig
    sim: Any = None  # the SimDevice in sim mode
    power: PowerGuard | None = None  # the battery monitor and the low-battery shutdown

    def close(self) -> None:
        self.runner.close()
        if self.power is not None:
            self.power.monitor.close()
        if self.telemetry is not None:
            self.telemetry.close()


def build_service(
    config: DeviceConfig, *, sim: bool, telemetry: bool = True, sim_speed: float | None = 1.0
) -> Service:
    """Terrain, devices, store, runner and telemetry from the configuration. ``sim_speed``:
    sim seconds per wall second; None a manual sim clock (the runner drains the IMU inline:
    the same press at any machine load)."""
    store = BundleStore(
        Path(config.storage.root),
        RetentionOptions(
            max_bundles=config.storage.max_bundles, min_free_bytes=config.storage.min_free_bytes
        ),
    )
    cam = paper_camera()
    sim_device = None
    calibration, calibration_source = _imu_calibration(config, sim)
    if sim:
        from horizon_nav.appliance.hal.gnss_sim import SimGnssOptions
        from horizon_nav.appliance.sim_device import SimDeviceOptions, build_sim_device

        choice = choose_terrain(list(config.solver.dem))
        lat = config.sim.lat_deg if not choice.builtin else choice.default_lat_deg
        lon = config.sim.lon_deg if not choice.builtin else choice.default_lon_deg
        assert lat is not None and lon is not None
        terrain = load_site_terrain(
            choice.paths, lat_deg=lat, lon_deg=lon, radius_m=TERRAIN_RADIUS_M
        )
        sim_device, setup = build_sim_device(
            terrain,
            lat_deg=lat,
            lon_deg=lon,
            cache_dir=cache_dir(),
            camera=cam,
            options=SimDeviceOptions(
                imu_profile=config.imu.sim_profile,
                seed=config.sim.seed,
                calibration=calibration,
                calibrated=config.sim.imu_calibrated,
                speed=sim_speed,
                gnss=SimGnssOptions(
                    sigma_horizontal_m=config.gnss.sim_sigma_horizontal_m,
                    sigma_vertical_m=config.gnss.sim_sigma_vertical_m,
                    seed=config.sim.seed,
                )
                if config.gnss.backend == "sim"
                else None,
            ),
        )
        devices = sim_device.devices
        if config.gnss.backend == "nmea":  # a real receiver on the bench with simulated optics
            from horizon_nav.appliance.hal import factory

            devices.gnss = factory.open_gnss(config)
        if config.button.backend == "keyboard":  # press Enter in the terminal to locate
            from horizon_nav.appliance.hal.button_keyboard import KeyboardButton

            devices.button = KeyboardButton()
        setup = replace(
            setup,
            device_id=config.device.id,
            solver=config.solver.solver,
            config_snapshot={**config.to_dict(), **setup.config_snapshot},
            advise_heading=config.solver.advise_heading,
            imu_calibration_source=calibration_source or setup.imu_calibration_source,
        )
    else:
        from horizon_nav.appliance.hal import factory
        from horizon_nav.appliance.hal.clock_system import SystemClock

        s = config.solver
        if not s.dem or s.prior_lat_deg is None or s.prior_lon_deg is None:
            raise ValueError(
                "the device needs solver.dem and a prior (solver.prior_lat_deg, "
                "solver.prior_lon_deg) in its config; or run with --sim"
            )
        terrain = load_site_terrain(
            [Path(p) for p in s.dem],
            lat_deg=s.prior_lat_deg,
            lon_deg=s.prior_lon_deg,
            radius_m=TERRAIN_RADIUS_M,
        )
        import numpy as np

        from horizon_nav.appliance.hal.sim_world import R_IMU_FROM_CAM_DEFAULT

        devices = Devices(
            camera=factory.open_camera(config),
            imu=factory.open_imu(config, self_test=False),  # tested below: degraded, not dead
            clock=SystemClock(),
            button=factory.open_button(config),
            indicator=factory.open_indicator(config),
            gnss=factory.open_gnss(config),
        )
        snapshot = config.to_dict()
        R_imu_from_cam = np.asarray(R_IMU_FROM_CAM_DEFAULT, dtype=np.float64)
        if calibration is not None:
            R_imu_from_cam = calibration.R_imu_from_cam
            snapshot["imu_calibration"] = calibration.to_json()
        setup = RunnerSetup(
            terrain=terrain,
            camera_model=cam,
            R_imu_from_cam=R_imu_from_cam,
            device_id=config.device.id,
            prior=BundlePrior(s.prior_lat_deg, s.prior_lon_deg, s.prior_sigma_m),
            star_cache_dir=cache_dir(),
            solver=s.solver,
            config_snapshot=snapshot,
            imu_sensor=config.imu.backend,
            advise_heading=s.advise_heading,
            imu_calibration_source=calibration_source,
        )
    power = _attach_battery_and_time(config, devices, sim=sim)
    tel = Telemetry(config.zenoh, config.device.id) if telemetry else None
    pub = TelemetryPublisher(tel, config.device.id, devices.clock, terrain.body)
    runner = CaptureRunner(devices, setup, store, publish=pub,
                           imu_thread=not (sim and sim_speed is None))  # fmt: skip
    runner.imu_self_test = imu_self_test_at_start(devices.imu)
    return Service(runner, tel, pub, config, sim_device, power)


def _attach_battery_and_time(config: DeviceConfig, devices: Devices, *,
                             sim: bool) -> PowerGuard | None:  # fmt: skip
    """The battery monitor and the time-quality source into ``devices``, and the power guard
    (None without a battery monitor). In sim mode the clock is the simulated truth and a
    shutdown ends the service without powering the machine off."""
    from horizon_nav.appliance.hal import factory
    from horizon_nav.appliance.time_quality import SimTimeQuality, TimeQualityMonitor

    b = config.battery
    if sim and b.backend == "sim":
        from horizon_nav.appliance.hal.battery_sim import SimBattery, SimBatteryOptions

        devices.battery = SimBattery(devices.clock.monotonic_ns, SimBatteryOptions(
            start_fraction=b.sim_start_fraction, capacity_wh=b.sim_capacity_wh))  # fmt: skip
    else:
        devices.battery = factory.open_battery(config)
    devices.time_quality = SimTimeQuality() if sim else TimeQualityMonitor()
    if devices.battery is None:
        return None
    policy = LowBatteryPolicy(threshold_fraction=b.shutdown_below_fraction,
                              readings=b.shutdown_after_readings, poll_s=b.poll_s,
                              grace_s=b.shutdown_grace_s)  # fmt: skip
    if sim:
        return PowerGuard(devices.battery, policy, poweroff=_sim_poweroff, sync=lambda: None)
    return PowerGuard(devices.battery, policy)


def _sim_poweroff(reason: str) -> None:
    log.warning("sim: the device would power off now (%s); the service stops instead", reason)


def imu_self_test_at_start(imu: Any) -> Any:
    """The IMU's self-test when the service starts. A failure does not stop the service (a
    restart loop would leave the user nothing on screen): it is logged and Health reports
    the IMU degraded with the reason, and presses go on (a dead IMU then fails them)."""
    name = getattr(imu, "name", type(imu).__name__)
    try:
        result = imu.self_test()
    except Exception as exc:  # a bus error during the test is a failed test
        from horizon_nav.appliance.hal.base import SelfTestResult

        result = SelfTestResult(False, {}, reason=f"{type(exc).__name__}: {exc}")
    if not result.ok:
        log.warning("IMU %s: the self-test at start failed: %s; keep the device still and "
                    "restart, or run `horizon-nav device --self-test`", name,
                    result.reason)  # fmt: skip
    return result


def _imu_calibration(config: DeviceConfig,
                     sim: bool = False) -> tuple[ImuCalibration | None, str]:  # fmt: skip
    """The sky calibration ``imu.calibration_file`` names, else the one the device made
    itself (the GUI's calibration, beside the bundle store), else None; and its file ("" for
    none). A missing or bad named file is a `CalibrationError` saying what to do."""
    from horizon_nav.appliance.sky_calibration_job import CalibrationPaths

    own = CalibrationPaths.for_config("", config.storage.root).calibration_file
    if not config.imu.calibration_file and own.exists():
        return _own_calibration(own)
    if not config.imu.calibration_file and sim:
        log.info("sim: the IMU calibrated by a simulated sky session of its unit"
                 if config.sim.imu_calibrated else "sim: the IMU uncalibrated")  # fmt: skip
        return None, ""
    if not config.imu.calibration_file:
        log.warning("no IMU calibration (imu.calibration_file): presses use the part's "
                    "uncalibrated figures; calibrate it (the GUI's Health screen, or "
                    "horizon-nav calibrate-imu)")  # fmt: skip
        return None, ""
    cal = load_calibration(Path(config.imu.calibration_file))
    log.info("IMU calibration %s (%s, %d images)", config.imu.calibration_file,
             cal.created_utc, cal.n_images)  # fmt: skip
    return cal, config.imu.calibration_file


def _own_calibration(own: Path) -> tuple[ImuCalibration | None, str]:
    """The calibration the device made itself, else its previous one; a file that cannot be
    read does not stop the service (the GUI, which needs it running, is how to calibrate
    again): presses then take the datasheet's figures, and the log and Health say so."""
    for path in (own, own.with_name(own.stem + ".previous.json")):
        if not path.exists():
            continue
        try:
            cal = load_calibration(path)
        except CalibrationError as exc:
            log.error("IMU calibration: %s; calibrate again (the GUI's Health screen)", exc)
            continue
        log.info("IMU calibration %s (made on this device %s, %d images)", path,
                 cal.created_utc, cal.n_images)  # fmt: skip
        return cal, str(path)
    return None, ""


def run(config: DeviceConfig, *, sim: bool) -> int:
    """Serve until SIGINT / SIGTERM."""
    service = build_service(config, sim=sim)
    stop = threading.Event()
    for sig in (signal.SIGINT, signal.SIGTERM):
        signal.signal(sig, lambda *_: stop.set())
    log.info(
        "device %s serving (%s); Zenoh on %s",
        config.device.id,
        "sim" if sim else "hardware",
        ", ".join(config.zenoh.listen) or "-",
    )
    try:
        serve(
            service.runner, service.publisher, service.telemetry, config, stop, power=service.power
        )
    finally:
        service.close()
    return 0


# --- horizon-nav device --self-test (kept apart from the service above) -----------------------


def self_test(config: DeviceConfig, *, sim: bool) -> SelfTestReport:
    """``horizon-nav device --self-test``: open the configured devices one at a time (or the
    simulated ones), run every self-test a backend has (the IMU's; a camera or GNSS backend's
    when it has one), close them; the service is not started. Returns the
    `SelfTestReport` (``table()``, ``to_json()``, ``ok``)."""
    openers = _sim_self_test_openers(config) if sim else _hardware_self_test_openers(config)
    return run_self_tests(openers)


def _hardware_self_test_openers(config: DeviceConfig) -> list[DeviceOpener]:
    """The hardware backends through the factory (the IMU opened without its own check: the
    report runs it and shows every value)."""
    from horizon_nav.appliance.hal import factory

    return [
        DeviceOpener("imu", config.imu.backend, lambda: factory.open_imu(config, self_test=False)),
        DeviceOpener("camera", config.camera.backend, lambda: factory.open_camera(config)),
        DeviceOpener("gnss", config.gnss.backend, lambda: factory.open_gnss(config)),
        DeviceOpener("button", config.button.backend, lambda: factory.open_button(config)),
        DeviceOpener("indicator", config.indicator.backend, lambda: factory.open_indicator(config)),
        DeviceOpener("battery", config.battery.backend, lambda: factory.open_battery(config)),
    ]


def _sim_self_test_openers(config: DeviceConfig) -> list[DeviceOpener]:
    """The sim device's backends (the world of ``device --sim``: terrain, site, seed)."""
    from horizon_nav.appliance.hal import factory
    from horizon_nav.appliance.hal.gnss_sim import SimGnssOptions
    from horizon_nav.appliance.sim_device import SimDeviceOptions, build_sim_device

    choice = choose_terrain(list(config.solver.dem))
    lat = config.sim.lat_deg if not choice.builtin else choice.default_lat_deg
    lon = config.sim.lon_deg if not choice.builtin else choice.default_lon_deg
    assert lat is not None and lon is not None
    terrain = load_site_terrain(choice.paths, lat_deg=lat, lon_deg=lon, radius_m=TERRAIN_RADIUS_M)
    gnss = None
    if config.gnss.backend == "sim":
        gnss = SimGnssOptions(
            sigma_horizontal_m=config.gnss.sim_sigma_horizontal_m,
            sigma_vertical_m=config.gnss.sim_sigma_vertical_m,
            seed=config.sim.seed,
        )
    sim_device, _ = build_sim_device(
        terrain, lat_deg=lat, lon_deg=lon, cache_dir=cache_dir(), camera=paper_camera(),
        options=SimDeviceOptions(imu_profile=config.imu.sim_profile, seed=config.sim.seed,
                                 gnss=gnss, calibrated=False),  # the backends only
    )  # fmt: skip
    d = sim_device.devices
    if config.gnss.backend == "nmea":  # a real receiver on the bench, as `device --sim` does
        return [*_sim_openers(d), DeviceOpener("gnss", "nmea", lambda: factory.open_gnss(config))]
    return [*_sim_openers(d), DeviceOpener("gnss", config.gnss.backend, lambda: d.gnss)]


def _sim_openers(d: Devices) -> list[DeviceOpener]:
    """The sim device's IMU, camera, button and indicator (already open)."""
    return [
        DeviceOpener("imu", "sim", lambda: d.imu),
        DeviceOpener("camera", "sim", lambda: d.camera),
        DeviceOpener("button", "sim", lambda: d.button),
        DeviceOpener("indicator", "sim", lambda: d.indicator),
    ]
