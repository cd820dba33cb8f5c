"""The ground station's benchmarks (``make bench-ground`` -> BENCHMARKS.md "Ground station"):

- **A long EVA**: ``devices`` simulated devices walking their planned traverses for ``hours``,
  a press every ``press_every_s`` (the states with 5 Hz guidance during the slew, both
  1-Mpx images, the horizon points, the fix with its integrity, the track, a log line, the
  Locate that asked for it) and telemetry at the device's own rates (health every 5 s, IMU
  batches of 20 samples at 10 Hz), fed to the bridge as fast as it takes them, into a
  recording file. Reported: the bridge's memory over the session (RSS, sampled every
  simulated 10 minutes), the .rrd's size, and the time per simulated hour.
- **Latency on loopback**: fixes published by a device process over Zenoh (every other one an
  integrity fault) to a live bridge; the time from publication to the bridge having drawn the
  fix or raised the alarm and flushed it to its recording.

The messages are made here, not by the capture pipeline, so the figures are the ground
station's own (the device's compute per press is in the "Device" section).
"""

from __future__ import annotations

import argparse
import json
import math
import resource
import sys
import threading
import time
from dataclasses import dataclass
from datetime import UTC, datetime
from pathlib import Path
from typing import Any

import numpy as np
from numpy.typing import NDArray

from horizon_nav.core.bodies import MOON
from horizon_nav.core.ekf.filter import FilterState
from horizon_nav.core.frames import geodetic_to_body
from horizon_nav.core.imu.samples import ImuSamples
from horizon_nav.ground.bridge import Bridge
from horizon_nav.ground.sinks import Rotation
from horizon_nav.ground.traverse import Traverse, Waypoint
from horizon_nav.msgs import convert
from horizon_nav.msgs.keys import Stream
from horizon_nav.msgs.v1 import messages_pb2 as pb

F64 = NDArray[np.float64]
T0 = 1_800_000_000.0  # the EVA's start, UNIX s
SITE = (25.5, 30.5)
STATES = ("star_exposure", "star_solve", "slew", "horizon_exposure", "solve", "fix", "idle")


def _rss_mb() -> float:
    with open("/proc/self/statm") as f:
        return int(f.read().split()[1]) * resource.getpagesize() / 1e6


def _frame(rng: np.random.Generator, sky_row: int) -> NDArray[np.uint16]:
    """A 1024 x 1024 16-bit frame: dark sky with stars above a lit, textured terrain."""
    img = rng.normal(400, 30, (1024, 1024))
    rows = np.arange(1024)[:, None]
    skyline = sky_row + 40 * np.sin(np.linspace(0, 6, 1024))[None, :]
    img += np.where(rows > skyline, 9000 + 3000 * rng.random((1024, 1024)), 0)
    ys, xs = rng.integers(0, 1024, (2, 150))
    img[ys, xs] = 40000
    return np.clip(img, 0, 65535).astype(np.uint16)


@dataclass
class _Device:
    name: str
    seq: int = 0
    battery: float = 1.0

    def header(self, t_s: float) -> pb.Header:
        self.seq += 1
        return convert.make_header(self.name, self.seq, int(t_s * 1e9))


def eva_traverse(devices: int, hours: float) -> Traverse:
    """Each device walks a 3 km leg east then back, its own lane 300 m further north."""
    lat0, lon0 = SITE
    paths = {}
    for k in range(devices):
        lat = lat0 + math.degrees(300.0 * k / MOON.mean_radius_m)
        dlon = math.degrees(3000.0 / (MOON.mean_radius_m * math.cos(math.radians(lat))))
        pts = [(lon0, 0.0), (lon0 + dlon, 0.5), (lon0, 1.0)]
        paths[f"crew-{k + 1}"] = tuple(
            Waypoint(f"wp{i}", lat, lon, T0 + f * hours * 3600) for i, (lon, f) in enumerate(pts)
        )
    return Traverse(body=MOON, paths=paths)


class _Eva:
    """Makes each device's messages at the device's rates."""

    def __init__(self, bridge: Bridge, traverse: Traverse, devices: int, seed: int = 1) -> None:
        self.bridge, self.traverse = bridge, traverse
        self.rng = np.random.default_rng(seed)
        self.devices = [_Device(f"crew-{k + 1}") for k in range(devices)]
        self.frames = [_frame(self.rng, 300 + 40 * k) for k in range(3)]
        self.messages = 0

    def send(self, dev: _Device, stream: Stream, msg: Any) -> None:
        self.bridge.log(dev.name, stream, msg)
        self.messages += 1

    def position(self, dev: _Device, t_s: float) -> F64:
        """Where the device is: on its plan, 20 m off to one side, a few minutes late."""
        wps = self.traverse.paths[dev.name]
        ts = np.array([w.t_s for w in wps]) + 180.0
        lat = float(np.interp(t_s, ts, [w.lat_deg for w in wps])) + math.degrees(20 / 1.7374e6)
        lon = float(np.interp(t_s, ts, [w.lon_deg for w in wps]))
        out: F64 = geodetic_to_body(math.radians(lat), math.radians(lon), -2000.0, MOON)
        return out

    def health(self, dev: _Device, t_s: float, hours: float) -> None:
        ok = pb.DeviceHealth(status=pb.DEVICE_STATUS_OK)
        dev.battery = max(
            0.0, 1.0 - (t_s - T0) / (hours * 3600) * (0.6 if dev.name != "crew-3" else 0.95)
        )
        self.send(
            dev,
            Stream.HEALTH,
            pb.Health(
                header=dev.header(t_s),
                camera=ok,
                imu=ok,
                link=pb.LinkHealth(status=pb.DEVICE_STATUS_OK),
                disk_free_bytes=int(20e9),
                disk_total_bytes=int(32e9),
                uptime_s=t_s - T0,
                battery=pb.Battery(charge_fraction=dev.battery),
                cpu_temperature_c=55.0,
            ),
        )

    def imu(self, dev: _Device, t_s: float) -> None:
        t = (t_s + np.arange(20) * 0.005) * 1e9
        g = self.rng.normal(0, 1e-3, (20, 3))
        a = self.rng.normal(0, 1e-2, (20, 3)) + np.array([0.0, 0.0, 1.62])
        s = ImuSamples(t.astype(np.int64), g, a)
        batch = convert.imu_batch_from_samples(s, header=dev.header(t_s), sensor="sim icm42688")
        self.send(dev, Stream.IMU, batch)

    def press(self, dev: _Device, t_s: float, k: int) -> None:
        """One press from its Locate to its track (about 20 s of device time)."""
        req = f"{dev.name}-r{k}"
        self.send(
            dev,
            Stream.CMD_LOCATE,
            pb.Locate(header=convert.make_header("ground-1", k, int(t_s * 1e9)), request_id=req),
        )
        for i, name in enumerate(STATES):
            ts = t_s + 2.0 * i
            state = pb.State(
                header=dev.header(ts),
                request_id=req,
                message=name,
                state=pb.CaptureState.Value(f"CAPTURE_STATE_{name.upper()}"),
            )
            self.send(dev, Stream.STATE, state)
            if name == "slew":  # guidance at 5 Hz for 8 s
                for j in range(40):
                    g = pb.State(header=dev.header(ts + 0.2 * j), state=state.state, request_id=req)
                    g.guidance.delta_azimuth_deg = 60.0 * (1 - j / 40)
                    self.send(dev, Stream.STATE, g)
        t_img = t_s + 8.0
        for kind, stream in (
            (pb.IMAGE_KIND_STAR, Stream.IMAGE_STAR),
            (pb.IMAGE_KIND_HORIZON, Stream.IMAGE_HORIZON),
        ):
            frame = self.frames[(k + kind) % len(self.frames)]
            self.send(
                dev,
                stream,
                convert.image_from_array(
                    frame,
                    header=dev.header(t_img),
                    kind=kind,
                    t_ns=int(t_img * 1e9),
                    exposure_s=0.1,
                    gain=1.0,
                    bundle_id=req,
                ),
            )
        self._result(dev, t_s + 12.0, k, req)

    def _result(self, dev: _Device, t_s: float, k: int, req: str) -> None:
        u = np.arange(1024.0)
        v = 400 + 40 * np.sin(u / 160)
        obs = np.stack([u, v], axis=1)
        self.send(
            dev,
            Stream.HORIZON_POINTS,
            convert.horizon_points_from_arrays(
                obs,
                header=dev.header(t_s),
                t_ns=int(t_s * 1e9),
                uv_predicted_px=obs + 0.2,
                residual_px=self.rng.normal(0, 0.3, 1024),
            ),
        )
        p = self.position(dev, t_s)
        fault = k % 20 == 19  # one press in twenty: an integrity fault
        hpl = float(self.rng.uniform(20, 90))
        self.send(
            dev, Stream.FIX, fix_message(dev.header(t_s), p, fault=fault, hpl_m=hpl, request_id=req)
        )
        if not fault:
            st = FilterState(int(t_s * 1e9), np.r_[p, 0, 0, 0], np.eye(6) * 20.0)
            self.send(
                dev, Stream.TRACK, convert.track_from_filter_state(st, header=dev.header(t_s))
            )
        self.send(
            dev,
            Stream.LOG,
            pb.Log(
                header=dev.header(t_s),
                level=pb.LOG_LEVEL_INFO,
                logger="capture",
                message=f"{req} done",
            ),
        )


def fix_message(
    header: pb.Header, p_body: F64, *, fault: bool, hpl_m: float, request_id: str = ""
) -> pb.Fix:
    """A Fix at ``p_body`` with its integrity (ok, or a fault without a position)."""
    integrity: dict[str, Any] = {
        "status": "fault" if fault else "ok",
        "hpl_m": None if fault else hpl_m,
        "integrity_risk": 1e-5,
        "test_statistic": 10.0,
        "threshold": 100.0,
        "dof": 1000,
        "reason": "the camera moved" if fault else None,
        "hypotheses": [],
    }
    res: dict[str, Any] = {
        "ok": not fault,
        "reason": "integrity: fault" if fault else None,
        "stages": {"solve": {"ok": not fault}},
        "integrity": integrity,
    }
    if not fault:
        res.update(
            lat_deg=SITE[0],
            lon_deg=SITE[1],
            height_m=-2000.0,
            position_body_m=list(p_body),
            covariance_enu_m2=np.diag([25.0, 16.0, 36.0]).tolist(),
        )
    return convert.fix_from_locate_result(
        res, header=header, t_ns=header.t_ns, bundle_id=request_id, request_id=request_id
    )


def run_eva(
    out: Path,
    *,
    hours: float = 4.0,
    devices: int = 3,
    press_every_s: float = 120.0,
    progress: bool = True,
    terrain_for: Any = None,
    rotate_mb: float | None = None,
    plan_hours: float | None = None,
) -> dict[str, Any]:
    """The long-EVA benchmark (module doc); the recording is written to ``out``.
    ``terrain_for``: as `Bridge`'s (the terrain under the map; None: no DEM)."""
    import rerun as rr
    from tqdm import tqdm

    rec = rr.RecordingStream("horizon-nav-ground-eva")
    rec.save(str(out))
    now = [T0]
    traverse = eva_traverse(devices, plan_hours or hours)
    bridge = Bridge(rec, traverse=traverse, clock=lambda: now[0], terrain_for=terrain_for)
    rotation = None if rotate_mb is None else Rotation(rec, out, rotate_mb * 1e6, [], None)
    eva = _Eva(bridge, traverse, devices)
    rss = [(0.0, _rss_mb())]
    started = time.perf_counter()
    steps = int(hours * 36000)  # 0.1 s of device time each
    for step in tqdm(range(steps), desc="EVA (0.1 s steps)", disable=not progress, mininterval=2.0):
        t = T0 + step * 0.1
        now[0] = t + 0.05
        for k, dev in enumerate(eva.devices):
            eva.imu(dev, t)
            if step % 50 == k:
                eva.health(dev, t, hours)
            # Presses staggered by 40 s between devices.
            if (step - 400 * k) % int(press_every_s * 10) == 0 and step >= 400 * k:
                eva.press(dev, t, (step - 400 * k) // int(press_every_s * 10))
        if step % 5 == 0:
            bridge.tick()
        if step % 2 == 0:
            # Rerun's batcher cuts its chunks every 200 ms in real time: cut them at the same
            # device-time rate, so the file has as many chunks as a live session's would.
            rec.flush()
        if step % 600 == 0 and rotation is not None:
            rotation.poll(bridge)
        if step % 6000 == 0 and step:
            rss.append(((t - T0) / 3600, _rss_mb()))
    rec.flush()
    rec.disconnect()
    wall = time.perf_counter() - started
    files = [out] if rotation is None else rotation.files
    rss.append((hours, _rss_mb()))
    return {
        "hours": hours,
        "devices": devices,
        "press_every_s": press_every_s,
        "messages": eva.messages,
        "wall_s": wall,
        "wall_s_per_hour": wall / hours,
        "rrd_mb": sum(f.stat().st_size for f in files) / 1e6,
        "files": len(files),
        "rotate_mb": rotate_mb,
        "rss_mb": rss,
        "peak_rss_mb": resource.getrusage(resource.RUSAGE_SELF).ru_maxrss / 1e3,
        "alarms_showing": bridge.supervisor.board.active,
        "alarm_rows": [f"{r.device} {r.limit} {r.state}" for r in bridge.supervisor.board.rows()],
    }


class _TimedBridge(Bridge):
    """A bridge that notes when each Fix has been drawn (and its alarms raised) and flushed
    to the recording."""

    def __init__(self, *a: Any, **kw: Any) -> None:
        super().__init__(*a, **kw)
        self.drawn: dict[int, float] = {}

    def log(self, device: str, stream: Stream, msg: Any) -> None:
        super().log(device, stream, msg)
        if stream is Stream.FIX:
            self.rec.flush()
            self.drawn[int(msg.header.seq)] = time.time()


def run_latency(workdir: Path, *, fixes: int = 40, every_s: float = 0.25) -> dict[str, Any]:
    """Loopback latency (module doc): publication to drawn-and-flushed, per fix."""
    import rerun as rr
    import zenoh

    from horizon_nav.appliance.config import ZenohSection
    from horizon_nav.appliance.telemetry import Telemetry, zenoh_config
    from horizon_nav.ground.bridge import run_bridge
    from horizon_nav.ground.sinks import free_port

    endpoint = f"tcp/127.0.0.1:{free_port()}"
    device = Telemetry(ZenohSection(listen=(endpoint,)), "crew-1")
    rec = rr.RecordingStream("horizon-nav-ground-latency")
    rec.save(str(workdir / "latency.rrd"))
    bridge = _TimedBridge(rec)
    session = zenoh.open(zenoh_config(ZenohSection(listen=(), connect=(endpoint,))))
    stop = threading.Event()
    thread = threading.Thread(
        target=run_bridge,
        args=(session, rec, stop),
        kwargs={"bridge": bridge, "catch_up": False},
        daemon=True,
    )
    thread.start()
    sent: dict[int, float] = {}
    try:
        time.sleep(2.0)  # the link comes up
        p = geodetic_to_body(math.radians(SITE[0]), math.radians(SITE[1]), -2000.0, MOON)
        for k in range(fixes):
            header = convert.make_header("crew-1", k + 1, time.time_ns())
            msg = fix_message(header, p, fault=k % 2 == 1, hpl_m=30.0)
            sent[k + 1] = time.time()
            device.publish(Stream.FIX, msg)
            time.sleep(every_s)
        time.sleep(1.0)
    finally:
        stop.set()
        thread.join(timeout=10)
        session.close()  # type: ignore[no-untyped-call]
        device.close()
        rec.disconnect()
    lat = np.array([bridge.drawn[s] - t for s, t in sent.items() if s in bridge.drawn]) * 1e3
    return {
        "fixes": fixes,
        "received": int(lat.size),
        "median_ms": float(np.median(lat)),
        "p95_ms": float(np.percentile(lat, 95)),
        "max_ms": float(lat.max()),
        "faults_alarmed": sum("integrity" in r.limit for r in bridge.supervisor.board.rows()),
    }


def _eva_rows(eva: dict[str, Any], label: str) -> list[str]:
    rss = eva["rss_mb"]
    mid = rss[len(rss) // 2]
    return [
        f"| {label}: bridge memory (RSS) at start / {mid[0]:.0f} h / end of the EVA | "
        f"{rss[0][1]:.0f} / {mid[1]:.0f} / {rss[-2][1]:.0f} MB | < 500 MB |",
        f"| {label}: bridge peak RSS (whole run, closing the file included) | "
        f"{eva['peak_rss_mb']:.0f} MB | < 500 MB |",
        f"| {label}: recording | {eva['rrd_mb']:.0f} MB in {eva['files']} file(s) "
        f"({eva['rrd_mb'] / eva['hours']:.0f} MB/h) | report |",
    ]


def ground_section(evas: dict[str, dict[str, Any]], latency: dict[str, Any], command: str) -> str:
    eva = evas["rotated"]
    lines = [
        "## Ground station: a long EVA, and the latency to the ground",
        "",
        f"Measured {datetime.now(UTC):%Y-%m-%d} with `{command}` (this machine; the messages are",
        "made by the benchmark at the device's rates and fed as fast as the bridge takes them,",
        "with Rerun's chunks cut every 200 ms of device time as its batcher does live; the",
        "device's own compute per press is in the Device section). Each EVA runs in its own",
        "process.",
        "",
        "| figure | value | goal |",
        "|---|---|---|",
        f"| EVA | {eva['devices']} devices, {eva['hours']:g} h, a press every "
        f"{eva['press_every_s']:g} s, {eva['messages']:,} messages | 4 h, 3 devices |",
        *_eva_rows(eva, f"rotated at {eva['rotate_mb']:g} MB (the default)"),
        *_eva_rows(evas["one file"], "one file (`--rotate-mb 0`)"),
        f"| bridge time per EVA hour | {eva['wall_s_per_hour']:.0f} s | well under 3,600 s |",
        f"| alarms showing at the end | {eva['alarms_showing']}: "
        f"{'; '.join(eva['alarm_rows']) or 'none'} | the planted ones |",
        f"| fix published -> drawn and flushed (loopback, {latency['received']} of "
        f"{latency['fixes']} fixes, half of them faults) | median {latency['median_ms']:.1f} ms, "
        f"p95 {latency['p95_ms']:.1f} ms, max {latency['max_ms']:.1f} ms | <= 1 s |",
        "",
        "Planted: one press in twenty an integrity fault (cleared by the next fix, so it stays",
        'as "cleared, unacknowledged" until someone acknowledges it), crew-3\'s battery drained',
        "to 5 %. The crews walk 20 m off their planned lanes, 3 minutes late (within limits;",
        "a fix just past the turn-around, where the way out and back are the same line, can",
        "read as still going out: a schedule warning, when one shows).",
        "Rerun's file sink keeps memory per chunk until its file is closed (about 10 kB a",
        "chunk here), so one file grows the bridge by about 50 MB an hour and spikes as it",
        "closes; rotation bounds it, and the bridge cuts chunks: health figures are logged",
        "when they move (or once a minute), IMU plot samples in 2 s columns. Images are JPEG",
        "(quality 90), the IMU plots at 20 Hz, the track its last 5,000 points per device.",
    ]
    return "\n".join(lines)


def _eva_in_child(out: Path, hours: float, devices: int, rotate_mb: float | None) -> dict[str, Any]:
    """One EVA in a fresh process (its RSS is the bridge's own, not the latency run's)."""
    import subprocess

    res = out.with_suffix(".json")
    cmd = [
        sys.executable,
        "-m",
        "horizon_nav.ground.bench_ground",
        "--eva-child",
        str(out),
        "--hours",
        str(hours),
        "--devices",
        str(devices),
        "--json",
        str(res),
        "--rotate-mb",
        str(rotate_mb or 0),
    ]
    subprocess.run(cmd, check=True)
    eva: dict[str, Any] = json.loads(res.read_text())
    return eva


def main(argv: list[str] | None = None) -> int:
    ap = argparse.ArgumentParser(
        prog="python -m horizon_nav.ground.bench_ground",
        description=__doc__,
        formatter_class=argparse.RawDescriptionHelpFormatter,
    )
    ap.add_argument("--hours", type=float, default=4.0)
    ap.add_argument("--devices", type=int, default=3)
    ap.add_argument(
        "--rotate-mb",
        type=float,
        default=50.0,
        help="the rotated EVA's file size (as `horizon-nav ground`'s default)",
    )
    ap.add_argument("--workdir", type=Path, default=Path("bench_out/ground"))
    ap.add_argument("--out", type=Path, help="BENCHMARKS.md to rewrite the section of")
    ap.add_argument("--json", type=Path, help="write the figures here too")
    ap.add_argument("--command", default="make bench-ground")
    ap.add_argument(
        "--eva-child",
        type=Path,
        metavar="FILE.rrd",
        help="run one EVA into FILE.rrd (its figures to --json) and stop",
    )
    ap.add_argument("--dem", type=Path, help="--eva-child: the DEM under the map")
    ap.add_argument(
        "--plan-hours",
        type=float,
        help="--eva-child: the planned traverse's length (default: --hours)",
    )
    ap.add_argument(
        "--screenshot",
        type=Path,
        metavar="PNG",
        help="--eva-child: then the native viewer's picture of it (needs a display)",
    )
    a = ap.parse_args(argv)
    if a.eva_child is not None:
        return _child(a)
    a.workdir.mkdir(parents=True, exist_ok=True)
    latency = run_latency(a.workdir)
    print(f"latency: median {latency['median_ms']:.1f} ms, max {latency['max_ms']:.1f} ms")
    evas = {}
    for label, rotate, name in (
        ("rotated", a.rotate_mb, "eva_rotated"),
        ("one file", None, "eva_one_file"),
    ):
        d = a.workdir / name
        d.mkdir(exist_ok=True)
        for old in d.glob("*.rrd"):
            old.unlink()
        evas[label] = _eva_in_child(d / "eva.rrd", a.hours, a.devices, rotate)
        e = evas[label]
        print(
            f"EVA {label}: {e['messages']:,} messages, peak RSS {e['peak_rss_mb']:.0f} MB, "
            f"rrd {e['rrd_mb']:.0f} MB in {e['files']} files, {e['wall_s']:.0f} s"
        )
    if a.json is not None:
        a.json.write_text(json.dumps({"eva": evas, "latency": latency}, indent=1))
    if a.out is not None:
        from horizon_nav.batch.bench_batch import replace_section

        a.out.write_text(replace_section(a.out, "ground", ground_section(evas, latency, a.command)))
    return 0


def _child(a: argparse.Namespace) -> int:
    from horizon_nav.core.dem.site import load_site_terrain

    def terrain_for(lat: float, lon: float) -> Any:
        return load_site_terrain([a.dem], lat_deg=lat, lon_deg=lon, radius_m=25_000.0)

    eva = run_eva(
        a.eva_child,
        hours=a.hours,
        devices=a.devices,
        terrain_for=None if a.dem is None else terrain_for,
        rotate_mb=a.rotate_mb if a.rotate_mb else None,
        progress=sys.stderr.isatty(),
        plan_hours=a.plan_hours,
    )
    if a.json is not None:
        a.json.write_text(json.dumps(eva))
    if a.screenshot is not None:
        from horizon_nav.ground.sinks import screenshot

        screenshot(a.eva_child, a.screenshot)
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
