"""The sky calibration run by the device service (`cmd/calibrate`, the GUI's Calibrate
screen): the progress it publishes, the calibration it stores and hands to every later press,
and what it refuses or rejects, with the reason."""

from __future__ import annotations

import dataclasses
import time
from pathlib import Path
from types import SimpleNamespace
from typing import Any

import numpy as np
import pytest

from horizon_nav.appliance.calibration_desk import CalibrationDesk
from horizon_nav.appliance.capture import Phase
from horizon_nav.appliance.capture.model import CaptureState
from horizon_nav.appliance.runner import CaptureRunner
from horizon_nav.appliance.service import (
    TelemetryPublisher,
    _serve_once,
    handle_command,
    health_message,
)
from horizon_nav.appliance.sim_device import SimDeviceOptions, build_sim_device
from horizon_nav.appliance.sky_calibration_job import CalibrationPaths
from horizon_nav.appliance.storage import BundleStore
from horizon_nav.core.bundle import read_bundle
from horizon_nav.core.imu.calibration import load_calibration
from horizon_nav.msgs.keys import Stream
from horizon_nav.msgs.v1 import messages_pb2 as pb
from horizon_nav.msgs.validate import validate


class _Telemetry:
    """Records what the service publishes, each message checked against the schema."""

    def __init__(self) -> None:
        self.sent: list[tuple[Stream, Any]] = []

    def publish(self, stream: Stream, msg: Any) -> None:
        validate(msg)
        self.sent.append((stream, msg))

    def calibrations(self) -> list[pb.Calibration]:
        return [m for s, m in self.sent if s is Stream.CALIBRATION]

    def states(self) -> list[pb.State]:
        return [m for s, m in self.sent if s is Stream.STATE]


Service = tuple[CaptureRunner, Any, TelemetryPublisher, _Telemetry, CalibrationDesk]


def _service(gld100_site: Any, star_cache_dir: Path, tmp_path: Path, *,
             sim_point: bool = True) -> Service:  # fmt: skip
    """The sim device on a manual clock (the same session at any load), its publisher, and
    the desk; ``sim_point`` False: the hardware's way (the user points, then presses)."""
    terrain, _obs = gld100_site
    sim, setup = build_sim_device(
        terrain, lat_deg=25.5, lon_deg=30.5, cache_dir=star_cache_dir,
        options=SimDeviceOptions(speed=None, seed=2, calibrated=False),
    )  # fmt: skip
    if not sim_point:
        setup = dataclasses.replace(setup, sim_point=None)
    tel = _Telemetry()
    pub = TelemetryPublisher(tel, "sim", sim.devices.clock, terrain.body)  # type: ignore[arg-type]
    runner = CaptureRunner(sim.devices, setup, BundleStore(tmp_path / "captures"), publish=pub,
                           imu_thread=False)  # fmt: skip
    desk = CalibrationDesk(runner, CalibrationPaths(tmp_path / "imu_cal.json",
                                                    tmp_path / "sessions"))  # fmt: skip
    return runner, sim, pub, tel, desk


def _run(runner: CaptureRunner, pub: TelemetryPublisher, desk: CalibrationDesk,
         until: Any = None, timeout_s: float = 180.0) -> None:  # fmt: skip
    """The service loop's turns until the calibration ends (or ``until()`` holds)."""
    end = time.monotonic() + timeout_s
    while desk.active and time.monotonic() < end:
        _serve_once(runner, pub, None, [], desk)
        if until is not None and until():
            return
        time.sleep(0.01)
    assert not desk.active, "the calibration did not end in time"


def test_a_calibration_from_the_gui_is_stored_and_used_by_the_next_press(
    gld100_site: Any, star_cache_dir: Path, tmp_path: Path
) -> None:
    runner, _sim, pub, tel, desk = _service(gld100_site, star_cache_dir, tmp_path)
    try:
        assert not health_message(runner, pub, 0.0, None).imu_calibration.calibrated
        handle_command(runner, pub, Stream.CMD_CALIBRATE,
                       pb.Calibrate(request_id="gui-1", images=7), desk)  # fmt: skip
        assert desk.active
        handle_command(runner, pub, Stream.CMD_LOCATE, pb.Locate(request_id="gui-2"), desk)
        _run(runner, pub, desk)
        cals = tel.calibrations()
        phases = [c.phase for c in cals]
        assert phases[-1] == pb.CALIBRATION_PHASE_DONE, cals[-1].message
        for p in (pb.CALIBRATION_PHASE_HOLD, pb.CALIBRATION_PHASE_SOLVING):
            assert p in phases
        held = [c for c in cals if c.phase == pb.CALIBRATION_PHASE_HOLD]
        assert {c.image for c in held} == set(range(1, 8)) and all(c.HasField("target")
                                                                  for c in held)  # fmt: skip
        done = cals[-1]
        assert done.request_id == "gui-1" and len(done.taken) == 7
        assert all(t.ok for t in done.taken) and done.result.images_used == 7
        assert 0 < done.result.gyro_matrix_sigma_ppm_max < 400
        assert "every press uses it" in done.message
        states = tel.states()
        assert any(s.state == pb.CAPTURE_STATE_CALIBRATING for s in states)
        assert states[-1].state == pb.CAPTURE_STATE_IDLE  # presses go on
        assert not any(s.state == pb.CAPTURE_STATE_STAR_EXPOSURE for s in states)  # Locate waited
        cal = load_calibration(tmp_path / "imu_cal.json")
        assert Path(done.result.calibration_file) == tmp_path / "imu_cal.json"
        assert (Path(done.result.session_dir) / "session.json").exists()
        np.testing.assert_allclose(runner.setup.R_imu_from_cam, cal.R_imu_from_cam)
        k = health_message(runner, pub, 0.0, None).imu_calibration  # what Health says now
        assert k.calibrated and k.images == 7 and k.source == str(tmp_path / "imu_cal.json")
        assert k.created_utc == cal.created_utc and 0 < k.mount_sigma_arcsec_max < 60
        rec = runner.capture(timeout_s=180)
        assert rec.bundle is not None and rec.result is not None, rec.states[-1].message
        stored = read_bundle(rec.bundle).info.config["imu_calibration"]
        assert stored == cal.to_json()  # the press is solved with the new calibration
        assert rec.result["stages"]["imu_calibration"]["applied"] is True
    finally:
        runner.close()


def test_a_session_at_one_orientation_is_rejected_and_the_old_calibration_stays(
    gld100_site: Any, star_cache_dir: Path, tmp_path: Path
) -> None:
    """The hardware's way: the device waits for the button at each orientation. A user who
    presses without turning gives a session the solve cannot use: FAILED with the reason."""
    runner, sim, pub, tel, desk = _service(gld100_site, star_cache_dir, tmp_path,
                                           sim_point=False)  # fmt: skip
    (tmp_path / "imu_cal.json").write_text("the previous calibration")
    try:
        assert desk.start("gui-3", 6)

        def press_when_asked() -> bool:
            job = desk.job
            asked = job is not None and job.progress.phase.value == "point" and job.progress.image
            if asked and not sim.button.pending:
                sim.button.press()
            return False

        _run(runner, pub, desk, until=press_when_asked)
        last = tel.calibrations()[-1]
        assert last.phase == pb.CALIBRATION_PHASE_FAILED
        assert "rejected" in last.message and "calibration in use stays" in last.message
        assert "session is kept in" in last.message
        assert (tmp_path / "imu_cal.json").read_text() == "the previous calibration"
        assert "imu_calibration" not in runner.setup.config_snapshot
        points = [c for c in tel.calibrations() if c.phase == pb.CALIBRATION_PHASE_POINT]
        assert points and "press the button" in points[-1].message
    finally:
        runner.close()


def test_cancel_stops_a_calibration_waiting_for_the_user(
    gld100_site: Any, star_cache_dir: Path, tmp_path: Path
) -> None:
    runner, _sim, pub, tel, desk = _service(gld100_site, star_cache_dir, tmp_path,
                                            sim_point=False)  # fmt: skip
    try:
        handle_command(runner, pub, Stream.CMD_CALIBRATE, pb.Calibrate(request_id="g"), desk)

        def asked() -> bool:
            return any(c.phase == pb.CALIBRATION_PHASE_POINT for c in tel.calibrations())

        _run(runner, pub, desk, until=asked)
        handle_command(runner, pub, Stream.CMD_CANCEL, pb.Cancel(), desk)
        _run(runner, pub, desk)
        last = tel.calibrations()[-1]
        assert last.phase == pb.CALIBRATION_PHASE_FAILED and last.images == 10
        assert last.message.startswith("cancelled")
        assert not (tmp_path / "imu_cal.json").exists()
        assert tel.states()[-1].state == pb.CAPTURE_STATE_IDLE
    finally:
        runner.close()


@pytest.mark.parametrize(
    ("phase", "said"),
    [(Phase.WARMING, "starting up"), (Phase.SLEW, "a press is running")],
)
def test_a_calibrate_the_device_cannot_take_now_is_answered_with_the_reason(
    phase: Phase, said: str, tmp_path: Path
) -> None:
    published: list[tuple[str, Any]] = []
    runner = SimpleNamespace(
        state=CaptureState(phase=phase), presses_refused=None,
        dev=SimpleNamespace(clock=SimpleNamespace(now_ns=lambda: 5)),
        publish=lambda kind, payload: published.append((kind, payload)),
    )  # fmt: skip
    desk = CalibrationDesk(runner, CalibrationPaths(tmp_path / "c.json", tmp_path / "s"))  # type: ignore[arg-type]
    assert not desk.start("gui-4") and not desk.active
    ((kind, p),) = published
    assert kind == "calibration" and p.phase.value == "failed" and said in p.message
    assert p.request_id == "gui-4" and p.images == 10


def test_a_corrupt_own_calibration_falls_back_and_never_stops_the_service(tmp_path: Path) -> None:
    """The GUI, which needs the service running, is how to calibrate again: a device-made
    file that cannot be read gives the previous one, else none (datasheet figures)."""
    from horizon_nav.appliance.config import load
    from horizon_nav.commands.device import _imu_calibration
    from horizon_nav.sim.device_calibration import SimCalibrationRequest, sim_device_calibration

    config = load(None, [f'storage.root="{tmp_path / "captures"}"'])
    own = tmp_path / "imu_calibration.json"
    own.write_text("{ truncated")
    assert _imu_calibration(config) == (None, "")
    good = sim_device_calibration(SimCalibrationRequest(profile="mems", seed=1, body="moon"), None)
    assert good is not None
    good.save(tmp_path / "imu_calibration.previous.json")
    cal, source = _imu_calibration(config)
    assert cal is not None and source.endswith("imu_calibration.previous.json")
    assert cal.created_utc == good.created_utc
