"""The capture runner closed-loop on simulated hardware over GLD100: a press gives a fix
near the truth; an IMU dropout fails clearly; a stored bundle replays to the same fix."""

from __future__ import annotations

import math
from pathlib import Path

import numpy as np
import pytest

from horizon_nav.appliance.capture import CaptureOptions, Failure, Phase
from horizon_nav.appliance.capture.exposure import ExposureOptions
from horizon_nav.appliance.hal.camera_replay import ReplayCamera
from horizon_nav.appliance.hal.imu_replay import ReplayImu, replay_clock
from horizon_nav.appliance.runner import CaptureRunner, Devices, RunnerSetup
from horizon_nav.appliance.sim_device import SimDeviceOptions, build_sim_device
from horizon_nav.appliance.storage import BundleStore
from horizon_nav.core.bundle import read_bundle
from horizon_nav.core.camera import CameraModel

# A small camera with the paper's 30 deg field of view keeps rendering fast.
F = 128.0 / math.tan(math.radians(15.0))
SMALL = CameraModel(width_px=256, height_px=256, fx_px=F, fy_px=F, cx_px=127.5, cy_px=127.5)


def _runner(gld100_site, star_cache_dir: Path, tmp_path: Path, *, imu_thread: bool = True,
            **kw):  # type: ignore[no-untyped-def]  # fmt: skip
    """The sim device at 8x (wall-clock threads), or with ``speed=None`` on a manual clock
    stepped by the runner (``imu_thread=False``: the IMU drained inline)."""
    terrain, _obs = gld100_site
    sim, setup = build_sim_device(
        terrain, lat_deg=25.5, lon_deg=30.5, cache_dir=star_cache_dir, camera=SMALL,
        options=SimDeviceOptions(**{"speed": 8.0, "slew_s": 2.0, **kw}),
    )  # fmt: skip
    published: list[tuple[str, object]] = []
    runner = CaptureRunner(
        sim.devices, setup, BundleStore(tmp_path / "captures"),
        publish=lambda kind, payload: published.append((kind, payload)), imu_thread=imu_thread,
    )  # fmt: skip
    return runner, sim, setup, published


def test_a_press_on_simulated_hardware_gives_a_fix(gld100_site, star_cache_dir, tmp_path) -> None:  # type: ignore[no-untyped-def]
    # on the manual clock: with wall-clock threads the press's attitude, and so whether its
    # fix is ok or ambiguous (held from the filter: no track), varies with the machine's load
    runner, sim, _setup, published = _runner(gld100_site, star_cache_dir, tmp_path,
                                             imu_thread=False, speed=None)  # fmt: skip
    try:
        rec = runner.capture(timeout_s=120)
    finally:
        runner.close()
    phases = [s.phase for s in rec.states]
    assert phases[0] is Phase.STAR_EXPOSURE and phases[-1] is Phase.FIX, rec.states[-1].message
    for p in (Phase.STAR_SOLVE, Phase.SLEW, Phase.HORIZON_EXPOSURE, Phase.SOLVE):
        assert p in phases
    assert rec.result is not None and rec.result["ok"]
    assert rec.result["truth_error_m"]["horizontal"] < 30.0  # prior 300 m off
    b = read_bundle(rec.bundle)  # type: ignore[arg-type]
    assert b.result is not None and b.truth is not None and b.info.device_id == "sim"
    kinds = {k for k, _ in published}
    assert {"state", "image/star", "image/horizon", "fix", "track"} <= kinds
    assert runner.ekf.initialized
    # The track carries the map's share of the fix's error, so later fixes of this view
    # do not average it away (`core.ekf.shared_error`).
    assert rec.result["shared_error"] is not None
    assert np.trace(runner.ekf.shared_position_covariance_m2) > 0.0
    assert [p for _t, p in sim.indicator.history][-1] == "ok"


def test_an_imu_dropout_mid_slew_fails_and_says_so(gld100_site, star_cache_dir, tmp_path) -> None:  # type: ignore[no-untyped-def]
    runner, sim, _setup, _pub = _runner(gld100_site, star_cache_dir, tmp_path)
    now = sim.devices.clock.now_ns()
    # Samples stop from 0.5 s (sim time) after the press for 2 s: during the slew.
    sim.imu.add_dropout(now + 500_000_000, 2.0)
    try:
        rec = runner.capture(timeout_s=120)
    finally:
        runner.close()
    last = rec.states[-1]
    assert last.phase is Phase.FAILED and last.failure is Failure.IMU_DROPOUT, last.message
    assert "press again" in last.message


def test_a_stored_bundle_replays_to_the_same_fix(gld100_site, star_cache_dir, tmp_path) -> None:  # type: ignore[no-untyped-def]
    runner, _sim, setup, _pub = _runner(gld100_site, star_cache_dir, tmp_path)
    try:
        first = runner.capture(timeout_s=120)
    finally:
        runner.close()
    assert first.result is not None and first.result["ok"], first.states[-1].message
    bundle = read_bundle(first.bundle)  # type: ignore[arg-type]
    clock = replay_clock(bundle, speed=8.0)  # time runs: the recorded slew plays out
    devices = Devices(camera=ReplayCamera(bundle, clock=clock), imu=ReplayImu(bundle, clock=clock),
                      clock=clock)  # fmt: skip
    # Replay cannot retake an exposure: accept the recorded frames as they are.
    replay_setup = RunnerSetup(**{**setup.__dict__, "sim_user": None, "truth": None,
                                  "options": CaptureOptions(exposure=ExposureOptions(max_tries=1),
                                                            settle_s=0.0)})  # fmt: skip
    replay = CaptureRunner(devices, replay_setup, BundleStore(tmp_path / "replayed"))
    try:
        again = replay.capture(timeout_s=120)
    finally:
        replay.close()
    if again.result is None:
        pytest.fail(f"replay ended in {again.states[-1].phase}: {again.states[-1].message}")
    assert again.result["ok"]
    assert again.result["lat_deg"] == pytest.approx(first.result["lat_deg"], abs=1e-7)
    assert again.result["lon_deg"] == pytest.approx(first.result["lon_deg"], abs=1e-7)


def test_an_unexpected_exception_fails_that_press_and_the_next_press_works(
    gld100_site, star_cache_dir, tmp_path, caplog
) -> None:  # type: ignore[no-untyped-def]
    """The supervision boundary: a camera backend bug (not a HalError) fails the press with
    INTERNAL_ERROR and a traceback in the log; the runner serves the next press."""
    runner, sim, _setup, _pub = _runner(gld100_site, star_cache_dir, tmp_path)
    real = sim.devices.camera

    class BuggyOnce:
        calls = 0

        def __getattr__(self, name):  # type: ignore[no-untyped-def]
            return getattr(real, name)

        def capture(self, **kw):  # type: ignore[no-untyped-def]
            BuggyOnce.calls += 1
            if BuggyOnce.calls == 1:
                raise RuntimeError("driver bug: buffer index out of range")
            return real.capture(**kw)

    runner.dev.camera = BuggyOnce()  # type: ignore[assignment]
    try:
        first = runner.capture(timeout_s=60)
        assert first.states[-1].failure is Failure.INTERNAL_ERROR, first.states[-1].message
        assert "driver bug" in first.states[-1].message
        assert any(r.exc_info and "driver bug" in str(r.exc_info[1]) for r in caplog.records)
        assert runner.internal_errors == 1
        second = runner.capture(timeout_s=120)
    finally:
        runner.close()
    assert second.states[-1].phase is Phase.FIX, second.states[-1].message


def test_on_a_manual_clock_a_seed_gives_the_same_press_under_any_load(
    gld100_site, star_cache_dir, tmp_path
) -> None:  # type: ignore[no-untyped-def]
    """Virtual time: the runner steps a manual clock and drains the IMU inline, so two runs
    of one seed give the same states at the same device times and the same fix, even with
    CPU hogs beside them."""
    import subprocess
    import sys

    hog = subprocess.Popen([sys.executable, "-c", "while True: pass"])  # a core taken
    runs = []
    try:
        for k in range(2):
            runner, _sim, _setup, _pub = _runner(gld100_site, star_cache_dir, tmp_path / str(k),
                                                 imu_thread=False, speed=None, seed=3)  # fmt: skip
            try:
                runs.append(runner.capture(timeout_s=300))
            finally:
                runner.close()
    finally:
        hog.kill()
        hog.wait()
    a, b = runs
    assert a.states[-1].phase is Phase.FIX, a.states[-1].message
    assert [(s.phase, s.message) for s in a.states] == [(s.phase, s.message) for s in b.states]
    assert a.state_t_ns == b.state_t_ns
    assert len(set(a.state_t_ns)) > len({s.phase for s in a.states})  # guidance has own times
    assert a.result is not None and b.result is not None
    assert a.result["lat_deg"] == b.result["lat_deg"] and a.result["lon_deg"] == b.result["lon_deg"]


def test_a_press_refines_the_imu_calibration_the_next_press_uses(  # type: ignore[no-untyped-def]
    gld100_site, star_cache_dir, tmp_path, monkeypatch
) -> None:
    """The sim unit's sky calibration (its simulated session), refined by one press: the star
    and the horizon fit's attitudes bound the slew's error, the mount's and the gyro matrix's
    covariance shrink, and the device runs the next press with the refined calibration. A
    calibration file is written over (the old one kept); one that cannot be written loses
    nothing."""
    from horizon_nav.appliance.press_calibration import store_refined
    from horizon_nav.core.imu.calibration import ImuCalibration, load_calibration

    runner, _sim, setup, _pub = _runner(gld100_site, star_cache_dir, tmp_path, imu_thread=False,
                                        speed=None)  # fmt: skip
    before = ImuCalibration.from_json(setup.config_snapshot["imu_calibration"], "sim")
    try:
        rec = runner.capture(timeout_s=300)
    finally:
        runner.close()
    assert rec.result is not None and rec.result["ok"], rec.result
    stage = rec.result["stages"]["imu_refinement"]
    assert stage["accepted"], stage["reason"]
    after = ImuCalibration.from_json(runner.setup.config_snapshot["imu_calibration"], "runner")
    assert "refined by presses: 1" in after.notes
    assert np.trace(after.mount_covariance_rad2) < np.trace(before.mount_covariance_rad2)
    assert np.trace(after.gyro_matrix_covariance) <= np.trace(before.gyro_matrix_covariance)
    assert np.allclose(runner.setup.R_imu_from_cam, after.R_imu_from_cam)
    # the device's calibration file takes it, the old one kept beside it
    path = tmp_path / "imu_calibration.json"
    before.save(path)
    assert store_refined(after, str(path)) is None
    assert load_calibration(path).notes == after.notes
    assert load_calibration(path.with_name("imu_calibration.previous.json")).notes == before.notes
    import errno

    def full_disk(self, path):  # type: ignore[no-untyped-def]
        raise OSError(errno.ENOSPC, "No space left on device")

    monkeypatch.setattr(ImuCalibration, "save", full_disk)
    problem = store_refined(after, str(path))
    assert problem is not None and "stays in use until power-off" in problem, problem
    assert load_calibration(path).notes == after.notes  # the file as it was: nothing lost
    assert store_refined(after, "simulated sky session") is None  # nothing to write
