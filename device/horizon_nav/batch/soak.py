"""The soak test: many presses in one device process, watched for leaks.

One press is recorded on simulated hardware (rendered once), then replayed again and again
through `appliance.hal.replay_loop` on a manual clock (no rendering, no wall-clock timing), by
one `CaptureRunner` publishing on Zenoh as the service does. Every press must be stored and
solved, or failed with its reason; the process's resident memory, open files and threads are
measured after a few presses (caches filled) and at the end.

``horizon-nav soak --presses 1000`` (``make soak``); the test suite runs 50.
"""

from __future__ import annotations

import gc
import logging
import math
import os
import statistics
import time
from collections import Counter
from collections.abc import Callable
from dataclasses import dataclass, field, replace
from pathlib import Path
from typing import Any

from horizon_nav.appliance.capture import CaptureOptions, Phase
from horizon_nav.appliance.capture.exposure import ExposureOptions
from horizon_nav.appliance.capture.model import Press
from horizon_nav.appliance.hal.clock_sim import SimClock
from horizon_nav.appliance.hal.replay_loop import LEAD_S, LoopingReplay
from horizon_nav.appliance.runner import CaptureRecord, CaptureRunner, Devices, RunnerSetup
from horizon_nav.appliance.storage import BundleStore, RetentionOptions
from horizon_nav.core.bundle import read_bundle
from horizon_nav.core.camera import CameraModel
from horizon_nav.core.dem.terrain import Terrain

log = logging.getLogger(__name__)
S = 1_000_000_000


@dataclass(frozen=True)
class SoakOptions:
    """``presses`` replayed; ``baseline_presses`` before the first resource reading (caches
    and allocator pools fill during the first presses); ``step_s`` of device time per loop
    turn; ``press_limit_s`` of device time before a press counts as hung; ``camera_px``: the
    recorded press's (square, 30 deg) camera; ``telemetry``: publish on Zenoh (loopback,
    no endpoints) as the service does."""

    presses: int = 1000
    baseline_presses: int = 10
    step_s: float = 0.02
    press_limit_s: float = 120.0
    camera_px: int = 256
    telemetry: bool = True
    seed: int = 0


@dataclass
class SoakReport:
    presses: int
    fixes: int
    failures: dict[str, int]
    stored: int
    unstored: int
    hung: int
    rss_baseline_mb: float
    rss_end_mb: float
    fds_baseline: int
    fds_end: int
    threads_baseline: int
    threads_end: int
    press_compute_s: dict[str, float]
    wall_s: float
    notes: list[str] = field(default_factory=list)

    @property
    def rss_growth_mb(self) -> float:
        return self.rss_end_mb - self.rss_baseline_mb

    def problems(self, *, max_rss_growth_mb: float = 20.0) -> list[str]:
        """What breaks the soak's bounds (empty: within them)."""
        out = []
        if self.unstored or self.hung:
            out.append(f"{self.unstored} presses not stored, {self.hung} hung")
        if self.fixes + sum(self.failures.values()) != self.presses:
            out.append("a press ended neither in a fix nor in a failure with its reason")
        if self.rss_growth_mb > max_rss_growth_mb:
            out.append(f"RSS grew {self.rss_growth_mb:.1f} MB (limit {max_rss_growth_mb} MB)")
        if self.fds_end > self.fds_baseline:
            out.append(f"open files grew from {self.fds_baseline} to {self.fds_end}")
        if self.threads_end > self.threads_baseline:
            out.append(f"threads grew from {self.threads_baseline} to {self.threads_end}")
        return out

    def to_json(self) -> dict[str, Any]:
        return {**vars(self), "rss_growth_mb": self.rss_growth_mb, "problems": self.problems()}


def rss_mb() -> float:
    """This process's resident set size (Linux /proc), MB."""
    with open("/proc/self/status", encoding="ascii") as f:
        for line in f:
            if line.startswith("VmRSS:"):
                return int(line.split()[1]) / 1024.0
    return math.nan


def process_counts() -> tuple[int, int]:
    """(open file descriptors, OS threads) of this process (Linux /proc)."""
    with open("/proc/self/status", encoding="ascii") as f:
        threads = next((int(line.split()[1]) for line in f if line.startswith("Threads:")), -1)
    return len(os.listdir("/proc/self/fd")), threads


def record_press(terrain: Terrain, *, lat_deg: float, lon_deg: float, cache_dir: Path,
                 out_dir: Path, camera_px: int, seed: int) -> tuple[Path, RunnerSetup]:  # fmt: skip
    """One press on simulated hardware (rendered): its bundle and the runner's set-up."""
    from horizon_nav.appliance.sim_device import SimDeviceOptions, build_sim_device

    camera = CameraModel.from_fov(width_px=camera_px, height_px=camera_px,
                                  hfov_rad=math.radians(30.0))  # fmt: skip
    options = SimDeviceOptions(speed=4.0, slew_s=2.0, seed=seed)
    sim, setup = build_sim_device(terrain, lat_deg=lat_deg, lon_deg=lon_deg,
                                  cache_dir=cache_dir, camera=camera, options=options)  # fmt: skip
    runner = CaptureRunner(sim.devices, setup, BundleStore(out_dir / "recorded"))
    try:
        runner.warm_up()
        rec = runner.capture(timeout_s=300.0)
    finally:
        runner.close()
    if rec.bundle is None or not (rec.result or {}).get("ok"):
        raise RuntimeError(f"the press to replay did not give a fix: {rec.states[-1].message}")
    return rec.bundle, setup


def _replay_runner(bundle_path: Path, setup: RunnerSetup, out_dir: Path,
                   options: SoakOptions) -> tuple[CaptureRunner, LoopingReplay, Any]:  # fmt: skip
    bundle = read_bundle(bundle_path)
    clock = SimClock(int(bundle.info.star.t_ns) - int(LEAD_S * S), speed=None)
    loop = LoopingReplay(bundle, clock)
    devices = Devices(camera=loop.camera, imu=loop.imu, clock=clock)  # type: ignore[arg-type]
    # every press replays one recording: refining the IMU calibration on it would count that
    # one press's data again at every press (and the presses would stop being alike)
    replay_setup = replace(setup, sim_user=None, truth=None, refine_imu_calibration=False,
                           options=CaptureOptions(exposure=ExposureOptions(max_tries=1),
                                                  settle_s=0.0))  # fmt: skip
    retention = RetentionOptions(max_bundles=options.presses + 10, min_free_bytes=0)
    store = BundleStore(out_dir / "captures", retention)
    telemetry = None
    publish = None
    if options.telemetry:
        from horizon_nav.appliance.config import ZenohSection
        from horizon_nav.appliance.service import TelemetryPublisher
        from horizon_nav.appliance.telemetry import Telemetry

        telemetry = Telemetry(ZenohSection(listen=(), connect=()), "soak")
        publish = TelemetryPublisher(telemetry, "soak", clock, setup.terrain.body)
    runner = CaptureRunner(devices, replay_setup, store, publish=publish, imu_thread=False)
    return runner, loop, telemetry


def _one_press(runner: CaptureRunner, loop: LoopingReplay, options: SoakOptions) -> str:
    """Rewind, press, step device time until FIX or FAILED: 'fix', a failure kind, 'hung'."""
    loop.rewind()
    loop.camera.reset()
    runner.start_over()
    runner.record = CaptureRecord()
    runner.poll([Press()])
    clock = loop.clock
    end = clock.monotonic_ns() + int(options.press_limit_s * S)
    while runner.state.phase not in (Phase.FIX, Phase.FAILED):
        if clock.monotonic_ns() > end:
            return "hung"
        clock.advance(options.step_s)
        runner.poll()
    if runner.state.phase is Phase.FIX:
        return "fix"
    return str(runner.state.failure or "failed")


def soak(bundle_path: Path, setup: RunnerSetup, out_dir: Path,
         options: SoakOptions = SoakOptions(),
         progress: Callable[[int], None] | None = None) -> SoakReport:  # fmt: skip
    """Replay ``bundle_path``'s press ``options.presses`` times in one runner."""
    t_wall = time.perf_counter()
    runner, loop, telemetry = _replay_runner(bundle_path, setup, out_dir, options)
    outcomes: Counter[str] = Counter()
    compute: list[float] = []
    stored = unstored = 0
    base: tuple[float, int, int] | None = None
    # Every rewind steps the IMU's clock back: expected here, so not a warning per press.
    recorder_log = logging.getLogger("horizon_nav.appliance.imu_recorder")
    level = recorder_log.level
    recorder_log.setLevel(logging.ERROR)
    try:
        runner.load_star_database()
        for k in range(options.presses):
            t0 = time.perf_counter()
            outcome = _one_press(runner, loop, options)
            compute.append(time.perf_counter() - t0)
            outcomes[outcome] += 1
            ok = runner.record.bundle is not None and Path(runner.record.bundle).is_dir()
            stored, unstored = stored + ok, unstored + (not ok)
            if k + 1 == min(options.baseline_presses, options.presses):
                gc.collect()
                base = (rss_mb(), *process_counts())
            if progress is not None:
                progress(k + 1)
        gc.collect()
        end = (rss_mb(), *process_counts())
    finally:
        recorder_log.setLevel(level)
        runner.close()
        if telemetry is not None:
            telemetry.close()
    assert base is not None
    fixes = outcomes.pop("fix", 0)
    hung = outcomes.get("hung", 0)
    q = statistics.quantiles(compute, n=20) if len(compute) > 1 else compute * 19
    return SoakReport(
        presses=options.presses, fixes=fixes, failures=dict(outcomes), stored=stored,
        unstored=unstored, hung=hung, rss_baseline_mb=base[0], rss_end_mb=end[0],
        fds_baseline=base[1], fds_end=end[1], threads_baseline=base[2], threads_end=end[2],
        press_compute_s={"median": statistics.median(compute), "p95": q[-1],
                         "max": max(compute)},
        wall_s=time.perf_counter() - t_wall,
    )  # fmt: skip
