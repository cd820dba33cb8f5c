"""``horizon-nav calibrate-imu``: the IMU's sky calibration (gyro matrix, g-sensitivity, camera
mount, accelerometer) from a session of star images with slews between them, written as the
file the device config names (``imu.calibration_file``). The parser lives here, to keep cli.py a
table of contents."""

from __future__ import annotations

import argparse
import json
import sys
from datetime import UTC, datetime
from pathlib import Path
from typing import Any

import numpy as np

EPILOG = """\
the procedure (about 2 minutes, one power-on, a clear night sky or the lunar sky):
  1. horizon-nav calibrate-imu --plan             # the orientations, in order
  2. on the device: power on, let it warm up a minute, then for each planned orientation
     point, hold still 2 s while the star image is taken, slew (3-5 s) to the next; the
     device records session.json, imu.csv and star_NN.png into one directory
  3. horizon-nav calibrate-imu --session DIR --out imu_cal.json
  4. set [imu] calibration_file = "imu_cal.json" in the device config; every press uses it
     (bundles record it, so a bundle is located with the calibration it was taken under)
Recalibrate after a knock, a remount of the camera, or a temperature far from the session's.

examples:
  horizon-nav calibrate-imu --plan --images 10
  horizon-nav calibrate-imu --session sessions/2027-01-05 --out imu_cal.json
  horizon-nav calibrate-imu --sim --seed 3 --out /tmp/imu_cal.json    # a simulated session,
                                                                      # compared with its truth
  horizon-nav calibrate-imu --sim --body earth --stars render --save-session /tmp/sess --json

exit status: 0 calibrated, 1 the session was rejected (the reason says what to do), 2 an
input error (unreadable session, bad arguments).
"""


def add_parser(sub: argparse._SubParsersAction[argparse.ArgumentParser], formatter: Any) -> None:
    p = sub.add_parser(
        "calibrate-imu",
        help="calibrate the IMU on the sky: gyro matrix, mount, accelerometer -> the device's file",
        formatter_class=formatter,
        description="Solve a calibration session: star images at >= 6 orientations with "
        "slews between them and still windows at each. A least-squares fit of the gyro's "
        "3 x 3 scale-and-misalignment matrix, its g-sensitivity, the camera-IMU rotation and "
        "the accelerometer's scale, cross-axis and bias against the star attitudes (gravity "
        "is known in the star frame from the site and the time). Prints the figures with "
        "their 1-sigma, what was left out and why; writes the calibration (JSON) with --out.",
        epilog=EPILOG,
    )
    what = p.add_mutually_exclusive_group(required=True)
    what.add_argument("--session", type=Path, metavar="DIR", help="a recorded session directory")
    what.add_argument("--sim", action="store_true", help="simulate a session of a sim unit")
    what.add_argument("--plan", action="store_true", help="print the orientations to visit")
    what.add_argument(
        "--record",
        type=Path,
        metavar="DIR",
        help="record a session on this device into DIR (the plan, the button after each "
        "pointing), then solve it; with --sim-device on the simulated device",
    )
    p.add_argument("--images", type=int, default=10, help="orientations (>= 6; --plan, --sim)")
    p.add_argument("--out", type=Path, metavar="FILE", help="write the calibration here (JSON)")
    p.add_argument("--json", action="store_true", help="print the result as one JSON object")
    r = p.add_argument_group("recording (--record)")
    r.add_argument("--config", type=Path, metavar="FILE", help="device config (TOML)")
    r.add_argument("--set", action="append", default=[], metavar="KEY=VALUE",
                   help="config override, as for horizon-nav device")  # fmt: skip
    r.add_argument(
        "--sim-device",
        action="store_true",
        help="the simulated device: built-in terrain, its user points as told",
    )
    r.add_argument("--lat", type=float, metavar="DEG", help="the site (default: the config's)")
    r.add_argument("--lon", type=float, metavar="DEG", help="the site (default: the config's)")
    r.add_argument(
        "--azimuth-offset-deg",
        type=float,
        default=None,
        help="turn the plan (default: clear of the Sun in simulation, 0 otherwise)",
    )
    s = p.add_argument_group("simulated sessions (--sim)")
    s.add_argument("--seed", type=int, default=0, help="the sim device (its IMU unit)")
    s.add_argument("--imu", choices=["mems", "tactical"], default="mems", help="IMU model")
    s.add_argument("--body", choices=["moon", "earth"], default="moon")
    s.add_argument("--temperature-c", type=float, default=20.0, help="the IMU's temperature")
    s.add_argument(
        "--stars",
        choices=["fast", "render"],
        default="fast",
        help="fast: star attitudes drawn with the Wahba covariance; render: rendered star "
        "fields solved by the star pipeline (slower, the real chain)",
    )
    s.add_argument("--save-session", type=Path, metavar="DIR", help="write the session here")


def _plan(n_images: int) -> dict[str, Any]:
    from horizon_nav.core.imu.sky_session import HOLD_S, SLEW_S, calibration_plan

    plan = calibration_plan(n_images)
    return {
        "hold_s": HOLD_S,
        "slew_s": list(SLEW_S),
        "orientations": [
            {
                "image": o.index + 1,
                "azimuth_deg": o.azimuth_deg,
                "elevation_deg": o.elevation_deg,
                "roll_deg": o.roll_deg,
                "instruction": o.instruction(),
            }
            for o in plan
        ],
    }


def _simulated(args: argparse.Namespace) -> tuple[Any, dict[str, Any] | None, Any]:
    """(session, None, truth) of a simulated session of the sim device ``--seed``."""
    from horizon_nav.commands.terrain_source import cache_dir
    from horizon_nav.core.imu.sky_session import write_session
    from horizon_nav.sim.imu import PROFILES, ImuUnitErrors
    from horizon_nav.sim.imu_calibration_session import (
        SessionSimOptions,
        simulate_calibration_session,
    )

    options = SessionSimOptions(n_images=args.images, imu_profile=args.imu, body=args.body,
                                temperature_c=args.temperature_c, stars=args.stars)  # fmt: skip
    unit = ImuUnitErrors.for_device(PROFILES[args.imu], args.seed)
    sim = simulate_calibration_session(options, rng=np.random.default_rng([args.seed, 2]),
                                       unit=unit, cache_dir=cache_dir())  # fmt: skip
    if args.save_session is not None:
        write_session(args.save_session, sim.session)
        for i, img in enumerate(sim.star_images):
            import cv2

            cv2.imwrite(str(args.save_session / f"star_{i + 1:02d}.png"), img)
    return sim.session, None, sim.truth


def _record(args: argparse.Namespace) -> Path:
    """Record a session into ``args.record`` on the device (or the simulated one)."""
    from horizon_nav.appliance.config import load
    from horizon_nav.appliance.imu_session_recorder import SessionSite, record_session
    from horizon_nav.core.camera import CameraModel, paper_camera
    from horizon_nav.core.imu.sky_session import calibration_plan
    from horizon_nav.sim.imu import R_IMU_FROM_CAM_NOMINAL

    if (args.record / "session.json").exists():
        raise FileExistsError(f"{args.record} holds a session already: choose a new directory")
    config = load(args.config, list(args.set))
    lat = config.sim.lat_deg if args.lat is None else args.lat
    lon = config.sim.lon_deg if args.lon is None else args.lon
    cam = CameraModel.load(config.camera.calibration) if config.camera.calibration else None
    if args.sim_device:
        devices, point, offset, body, sensor = _sim_recording(args, config, lat, lon)
    else:
        devices, point, offset, body, sensor = _hardware_recording(args, config)
    plan = calibration_plan(args.images, offset)
    print(f"calibration session: {len(plan)} orientations (plan turned {offset:.0f} deg); "
          "hold still 2 s at each, slew 3-5 s between them")  # fmt: skip
    try:
        return record_session(
            camera=devices.camera, imu=devices.imu, clock=devices.clock,
            camera_model=cam or paper_camera(), plan=plan,
            site=SessionSite(body=body, lat_deg=lat, lon_deg=lon),
            R_imu_from_cam_nominal=R_IMU_FROM_CAM_NOMINAL, imu_sensor=sensor,
            out_dir=args.record, point=point,
        )  # fmt: skip
    finally:
        for dev in (devices.camera, devices.imu):
            dev.close()


def _sim_recording(args: argparse.Namespace, config: Any, lat: float, lon: float) -> Any:
    """The sim device (its unit is the ``sim.seed``'s), and a user who points as told."""
    import math

    from horizon_nav.appliance.sim_device import SimDeviceOptions, build_sim_device
    from horizon_nav.commands.device import TERRAIN_RADIUS_M
    from horizon_nav.commands.terrain_source import cache_dir, choose_terrain
    from horizon_nav.core.dem.site import load_site_terrain
    from horizon_nav.core.imu.sky_session import sun_safe_offset_deg

    choice = choose_terrain(list(config.solver.dem))
    if choice.builtin:
        assert choice.default_lat_deg is not None and choice.default_lon_deg is not None
        lat, lon = choice.default_lat_deg, choice.default_lon_deg
    terrain = load_site_terrain(choice.paths, lat_deg=lat, lon_deg=lon, radius_m=TERRAIN_RADIUS_M)
    sim, _setup = build_sim_device(
        terrain, lat_deg=lat, lon_deg=lon, cache_dir=cache_dir(),
        options=SimDeviceOptions(imu_profile=config.imu.sim_profile, seed=config.sim.seed,
                                 speed=None, calibrated=False),
    )  # fmt: skip
    world, clock = sim.world, sim.devices.clock
    offset = args.azimuth_offset_deg
    if offset is None:
        s_az, s_el = world.sun_azimuth_elevation_rad(clock.now_ns())
        offset = sun_safe_offset_deg(args.images, math.degrees(s_az), math.degrees(s_el))

    def point(o: Any) -> None:
        plan = world.slew_to(math.radians(o.azimuth_deg), math.radians(o.elevation_deg),
                             duration_s=4.0, roll_rad=math.radians(o.roll_deg))  # fmt: skip
        clock.sleep((plan.end_ns - clock.now_ns()) * 1e-9)

    return sim.devices, point, offset, terrain.body.name, f"sim {config.imu.sim_profile}"


def _hardware_recording(args: argparse.Namespace, config: Any) -> Any:
    """The device's own camera, IMU and button: point, then press."""
    from types import SimpleNamespace

    from horizon_nav.appliance.hal import factory
    from horizon_nav.appliance.hal.clock_system import SystemClock

    camera, imu = factory.open_camera(config), factory.open_imu(config)
    button, clock = factory.open_button(config), SystemClock()

    def point(o: Any) -> None:
        print("  point there, then press the button")
        while not any(e.kind == "press" for e in button.poll(1.0)):
            pass

    devices = SimpleNamespace(camera=camera, imu=imu, clock=clock)
    return devices, point, args.azimuth_offset_deg or 0.0, config.device.body, config.imu.backend


def calibrate(args: argparse.Namespace) -> dict[str, Any]:
    """The command's JSON object: ``ok``, ``reason``, ``summary``, ``dropped``, ``fit``, and for
    simulated sessions ``truth_errors``; ``calibration_file`` when written."""
    from horizon_nav.commands.terrain_source import cache_dir
    from horizon_nav.core.imu.session_stars import solve_session_stars
    from horizon_nav.core.imu.sky_calibration import SkyCalibration, calibrate_on_sky
    from horizon_nav.core.imu.sky_session import read_session

    truth = None
    if args.sim:
        session, _, truth = _simulated(args)
    else:
        d = args.session if args.record is None else _record(args)
        session = solve_session_stars(read_session(d), d, cache_dir=cache_dir())
    created = datetime.now(UTC).isoformat(timespec="seconds")
    out = calibrate_on_sky(session, created_utc=created)
    if not isinstance(out, SkyCalibration):
        return {"ok": False, "reason": out.reason, "dropped": list(out.dropped)}
    res: dict[str, Any] = {
        "ok": True,
        "reason": None,
        "summary": out.calibration.summary(),
        "dropped": list(out.dropped),
        "fit": {
            "chi2": out.chi2,
            "dof": out.dof,
            "covariance_scale": out.covariance_scale,
            "images_used": len(out.images_used),
            "stills_used": len(out.stills_used),
            "span_gain": out.span_gain,
        },
    }
    if truth is not None:
        from horizon_nav.sim.imu_calibration_session import calibration_errors

        res["truth_errors"] = calibration_errors(out.calibration, truth)
    if args.out is not None:
        args.out.parent.mkdir(parents=True, exist_ok=True)
        out.calibration.save(args.out)
        res["calibration_file"] = str(args.out)
    return res


def _text(res: dict[str, Any]) -> str:
    """A readable report of a successful `calibrate` result."""
    s, f = res["summary"], res["fit"]

    def three(v: list[float], fmt: str = "{:+.0f}") -> str:
        return " / ".join(fmt.format(x) for x in v)

    lines = [
        f"gyro scale      {three(s['gyro_scale_ppm'])} ppm (x / y / z); "
        f"every matrix term to {s['gyro_matrix_sigma_ppm_max']:.0f} ppm (1 sigma)",
        f"gyro cross-axis {three(s['gyro_cross_axis_ppm'])} ppm",
        f"camera mount    to {three(s['mount_sigma_arcsec'], '{:.1f}')} arcsec (1 sigma, "
        "camera x / y / z)",
        f"accel bias      {three(s['accel_bias_mg'], '{:+.2f}')} mg "
        f"(1 sigma {s['accel_bias_sigma_mg']:.2f} mg)",
        f"accel scale     {three(s['accel_scale_ppm'])} ppm",
        f"fit             {f['images_used']} images, {f['stills_used']} still windows, "
        f"chi2/dof {f['chi2']:.0f}/{f['dof']}, slew residual rms "
        f"{s['residual_rms_arcsec']:.1f} arcsec, geometry gain {f['span_gain']:.0f}x",
    ]
    lines += [f"left out        {d}" for d in res["dropped"]]
    if "truth_errors" in res:
        e = res["truth_errors"]
        lines.append(
            f"vs truth        gyro matrix {e['gyro_matrix_error_max_ppm']:.0f} ppm worst term, "
            f"mount {three(e['mount_error_arcsec'], '{:+.1f}')} arcsec, accel bias "
            f"{three(e['accel_bias_error_unit_mg'], '{:+.2f}')} mg"
        )
    if "calibration_file" in res:
        lines.append(f"written         {res['calibration_file']}: set [imu] calibration_file to it")
    return "\n".join(lines)


def run(args: argparse.Namespace) -> int:
    from horizon_nav.core.imu.sky_session import SessionError

    try:
        if args.plan:
            plan = _plan(args.images)
            print(json.dumps(plan) if args.json else "\n".join(
                o["instruction"] for o in plan["orientations"]))  # fmt: skip
            return 0
        res = calibrate(args)
    except SessionError as exc:
        print(f"horizon-nav calibrate-imu: error: {exc}", file=sys.stderr)
        return 2
    if args.json:
        print(json.dumps(res))
    elif res["ok"]:
        print(_text(res))
    else:
        print(f"horizon-nav calibrate-imu: rejected: {res['reason']}", file=sys.stderr)
        for d in res["dropped"]:
            print(f"  left out: {d}", file=sys.stderr)
    return 0 if res["ok"] else 1
