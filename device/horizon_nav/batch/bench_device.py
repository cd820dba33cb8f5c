"""The device section of BENCHMARKS.md (issue 6): press-to-fix compute per stage on the sim
device (built-in terrain, paper camera, the BOM's MEMS IMU sky-calibrated), and the service's
idle CPU and memory.

Compute times are the solve's own stage timings (`locate_bundle`: stars, imu, horizon, solve)
and the wall time of a whole press (which also holds the simulated user's slew, the 0.5 s
settle and the ray tracing of the images: a simulator cost, not the device's). Idle: the
service loop with nothing pressed, for ``idle_s`` seconds, CPU seconds per second and the
resident memory after the presses.
"""

from __future__ import annotations

import math
import os
import resource
import statistics
import tempfile
import threading
import time
from pathlib import Path
from typing import Any

from horizon_nav.batch.bench import _commit, _machine
from horizon_nav.batch.bench_batch import replace_section

STAGES = ("stars", "imu", "horizon", "solve", "total")


def _rss_mb() -> float:
    for line in Path("/proc/self/status").read_text().splitlines():
        if line.startswith("VmRSS:"):
            return int(line.split()[1]) / 1024.0
    return resource.getrusage(resource.RUSAGE_SELF).ru_maxrss / 1024.0


def run_device_section(*, out: Path, presses: int = 5, idle_s: float = 20.0) -> str:
    from horizon_nav.appliance.config import load
    from horizon_nav.appliance.service import serve
    from horizon_nav.commands.device import build_service

    tmp = Path(tempfile.mkdtemp(prefix="hn-bench-device-"))
    config = load(
        None,
        [
            f'storage.root="{tmp}"',
            "storage.min_free_bytes=0",
            "zenoh.listen=[]",
            'imu.sim_profile="mems"',  # the shipped part, calibrated (sim.imu_calibrated)
        ],
    )
    service = build_service(config, sim=True, telemetry=False, sim_speed=4.0)
    runner = service.runner
    rows: list[dict[str, Any]] = []
    try:
        runner.warm_up()
        for k in range(presses):
            t0 = time.perf_counter()
            rec = runner.capture(timeout_s=180.0)
            wall = time.perf_counter() - t0
            r = rec.result or {}
            rows.append(
                {
                    "ok": bool(r.get("ok")),
                    "wall_s": wall,
                    "error_m": (r.get("truth_error_m") or {}).get("horizontal"),
                    **{s: (r.get("elapsed_s") or {}).get(s) for s in STAGES},
                }
            )
            # The next press: the simulated user points at the sky again (a new world time).
            if k + 1 < presses and service.sim is not None:
                world = service.sim.world
                world.slew_to(
                    math.radians(world.options.start_azimuth_deg),
                    math.radians(world.options.start_elevation_deg),
                    duration_s=1.0,
                )
                deadline = time.monotonic() + 5.0
                while world.is_moving(world.clock.now_ns()) and time.monotonic() < deadline:
                    time.sleep(0.05)
        stop = threading.Event()
        th = threading.Thread(target=serve, args=(runner, service.publisher, None, config, stop))
        c0 = time.process_time()
        w0 = time.perf_counter()
        th.start()
        time.sleep(idle_s)
        stop.set()
        th.join()
        idle_cpu = (time.process_time() - c0) / (time.perf_counter() - w0)
        rss = _rss_mb()
    finally:
        service.close()
    return _format(rows, idle_cpu, rss, idle_s, out)


def _first_press_line(rows: list[dict[str, Any]]) -> str:
    """The first press after the service's warm-up against the later (warm) presses."""
    totals = [r["total"] for r in rows if r["ok"] and r.get("total") is not None]
    if len(totals) < 2 or not rows[0]["ok"]:
        return "First press after start: not measured (needs two fixes, the first among them)."
    first, warm = totals[0], statistics.median(totals[1:])
    return (f"First press after start (the service warmed up: kernels loaded from the cache): "
            f"{first * 1e3:.0f} ms compute against {warm * 1e3:.0f} ms for the later presses "
            f"({100 * (first / warm - 1):+.0f} %; goal: at most 20 % slower).")  # fmt: skip


def _format(
    rows: list[dict[str, Any]], idle_cpu: float, rss_mb: float, idle_s: float, out: Path
) -> str:
    ok = [r for r in rows if r["ok"]]

    def med(key: str, scale: float = 1e3) -> str:
        v = [r[key] for r in ok if r.get(key) is not None]
        return f"{statistics.median(v) * scale:.0f}" if v else "n/a"

    errs = [r["error_m"] for r in ok if r["error_m"] is not None]
    lines = [
        "## Device on simulated hardware (issue 6)",
        "",
        f"- machine: {_machine()}; commit {_commit()}; load average "
        f"{os.getloadavg()[0]:.1f} at the end (other work on the cores slows every figure)",
        "- made by `make bench-device` (`horizon-nav bench --device`)",
        "",
        f"{len(ok)}/{len(rows)} presses gave a fix (built-in terrain, paper camera 1024 px / 30 "
        f"deg, the BOM's MEMS IMU sky-calibrated, prior 300 m off); median error "
        f"{statistics.median(errs):.2f} m."
        if errs
        else "no fix",
        "",
        "| stars | imu | horizon | solve | total compute | press wall time |",
        "|---|---|---|---|---|---|",
        f"| {med('stars')} ms | {med('imu')} ms | {med('horizon')} ms | {med('solve')} ms | "
        f"{med('total')} ms | {med('wall_s', 1.0)} s |",
        "",
        _first_press_line(rows),
        "",
        f"Idle service loop ({idle_s:g} s, sim hardware, no telemetry): "
        f"{100 * idle_cpu:.1f} % of one core; resident memory {rss_mb:.0f} MB after the presses.",
        "",
        "Press wall time holds the simulator's work (ray tracing the 1024^2 horizon image, the "
        "star field) and the user's 3 s slew at 4x speed; the compute columns are the device's. "
        "Goal (issue 4): the press-to-fix computation <= 250 ms on one core.",
    ]
    text = "\n".join(lines)
    out.write_text(replace_section(out, "device", text))
    return text
