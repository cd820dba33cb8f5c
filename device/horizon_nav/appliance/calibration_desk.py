"""The device service's side of a sky calibration of the IMU (`sky_calibration_job`): a
``cmd/calibrate`` command starts one when the device is idle, the button goes to it while it
runs (a press: "pointed"; a long press: cancel), ``cmd/cancel`` stops it, and its progress is
published on stream "calibration" with the State CALIBRATING, on every change and once a
second. A command the device cannot take now is answered with a FAILED Calibration saying
why, so the screen that sent it can show the reason.
"""

from __future__ import annotations

import logging
import math
import time
from typing import TYPE_CHECKING, Any

from horizon_nav.appliance.capture.model import ACTIVE, Phase
from horizon_nav.appliance.hal.base import HalError
from horizon_nav.appliance.sky_calibration_job import (
    CalibrationPaths,
    CalibrationProgress,
    CalPhase,
    JobOptions,
    SkyCalibrationJob,
)
from horizon_nav.msgs.v1 import messages_pb2 as pb

if TYPE_CHECKING:
    from horizon_nav.appliance.runner import CaptureRunner

log = logging.getLogger(__name__)
HEARTBEAT_S = 1.0

PHASE = {CalPhase.POINT: pb.CALIBRATION_PHASE_POINT, CalPhase.HOLD: pb.CALIBRATION_PHASE_HOLD,
         CalPhase.SOLVING: pb.CALIBRATION_PHASE_SOLVING, CalPhase.DONE: pb.CALIBRATION_PHASE_DONE,
         CalPhase.FAILED: pb.CALIBRATION_PHASE_FAILED}  # fmt: skip


class CalibrationDesk:
    def __init__(self, runner: CaptureRunner, paths: CalibrationPaths) -> None:
        self.runner = runner
        self.paths = paths
        self.job: SkyCalibrationJob | None = None
        self._sent: CalibrationProgress | None = None
        self._sent_at = 0.0
        self._started_ns = 0

    @property
    def active(self) -> bool:
        """A calibration runs (or its last word is still to be published)."""
        return self.job is not None

    def start(self, request_id: str, images: int = 0) -> bool:
        """Start a calibration, or say why not (a FAILED Calibration); True when started."""
        why = self._refusal()
        n = images or JobOptions().images
        if why is not None:
            log.warning("calibration refused: %s", why)
            now = self.runner.dev.clock.now_ns()
            self._publish(CalibrationProgress(request_id, CalPhase.FAILED, n, why, now))
            return False
        self._started_ns = self.runner.dev.clock.now_ns()
        self.job = SkyCalibrationJob(self.runner, self.paths, request_id=request_id,
                                     options=JobOptions(images=n),
                                     sim_pointer=self.runner.setup.sim_point).start()  # fmt: skip
        log.info("calibration %s started: %d orientations", request_id or "(button)", n)
        return True

    def _refusal(self) -> str | None:
        r = self.runner
        if self.job is not None:
            return "a calibration is running already: finish or cancel it first"
        if r.state.phase is Phase.WARMING:
            return "the device is starting up: calibrate once it is ready"
        if r.state.phase in ACTIVE:
            return "a press is running: wait for its fix (or cancel it), then calibrate"
        if r.presses_refused is not None:
            return f"the device takes no new work: {r.presses_refused}"
        return None

    def cancel(self, reason: str = "cancelled") -> None:
        if self.job is not None:
            self.job.cancel(reason)

    def poll(self) -> None:
        """One loop turn while `active`: the button, the progress; the end of the job."""
        job = self.job
        if job is None:
            return
        self._button(job)
        p = job.progress
        if p is not self._sent or time.monotonic() - self._sent_at >= HEARTBEAT_S:
            self._publish(p)
            self._publish_state(p)
        if p.finished:
            self.job = None
            self.runner.publish("state", self.runner.state)  # IDLE again: presses go on

    def _button(self, job: SkyCalibrationJob) -> None:
        button = self.runner.dev.button
        if button is None:
            return
        try:
            for b in button.poll(0.0):
                if b.kind == "press":
                    job.press()
                elif b.kind == "long_press":
                    job.cancel("cancelled with the button")
        except HalError as exc:
            log.warning("button: %s", exc)

    def _publish(self, p: CalibrationProgress) -> None:
        self._sent, self._sent_at = p, time.monotonic()
        self.runner.publish("calibration", p)

    def _publish_state(self, p: CalibrationProgress) -> None:
        if not p.finished:
            self.runner.publish("calibrating", (p, self._started_ns))


def calibration_message(p: CalibrationProgress, header: pb.Header) -> pb.Calibration:
    """The stream "calibration" message of a progress snapshot."""
    msg = pb.Calibration(header=header, request_id=p.request_id, phase=PHASE[p.phase],
                         image=p.image, images=p.images, message=p.message,
                         since_t_ns=p.since_ns)  # fmt: skip
    if p.target is not None and p.phase in (CalPhase.POINT, CalPhase.HOLD):
        t = p.target
        msg.target.azimuth_deg = t.azimuth_deg % 360.0
        msg.target.elevation_deg = t.elevation_deg
        msg.target.roll_deg = math.remainder(t.roll_deg, 360.0)
    for im in p.taken:
        msg.taken.add(image=im.image, ok=im.ok, failure=im.failure)
    if p.result is not None and p.phase is CalPhase.DONE:
        _result(msg.result, p.result)
    return msg


def _result(out: Any, r: dict[str, Any]) -> None:
    out.gyro_scale_ppm.extend(float(v) for v in r["gyro_scale_ppm"])
    out.gyro_matrix_sigma_ppm_max = float(r["gyro_matrix_sigma_ppm_max"])
    out.mount_sigma_arcsec.extend(float(v) for v in r["mount_sigma_arcsec"])
    out.accel_bias_mg.extend(float(v) for v in r["accel_bias_mg"])
    out.images_used = int(r["images_used"])
    out.stills_used = int(r["stills_used"])
    out.residual_rms_arcsec = float(r["residual_rms_arcsec"])
    out.calibration_file = str(r["calibration_file"])
    out.session_dir = str(r["session_dir"])


def calibrating_state(p: CalibrationProgress, started_ns: int, header: pb.Header) -> pb.State:
    """The State while a calibration runs: CALIBRATING, with the step's sentence."""
    return pb.State(header=header, state=pb.CAPTURE_STATE_CALIBRATING, message=p.message,
                    since_t_ns=started_ns, request_id=p.request_id)  # fmt: skip
