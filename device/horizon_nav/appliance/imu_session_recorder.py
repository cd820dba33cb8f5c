"""Records an IMU calibration session on the device: what ``horizon-nav calibrate-imu
--session`` solves (format: `core.imu.sky_session`).

One power-on: the IMU is drained the whole time (`ImuRecorder`); for each planned orientation
(`calibration_plan`) the user is told where to point (``say``) and points (``point``: on the
hardware, the user turns the device and presses the button; in simulation, the sim user
slews), the recorder waits until the gyro says the device is still, takes the star image
(the capture machine's exposure policy: longer or more gain until enough star candidates,
shorter when saturated), and keeps the device held for the rest of the hold. The session
directory gets ``star_NN.png`` (16-bit), ``camera.json``, ``imu.csv`` and ``session.json``
with no star attitudes yet: the command solves them. A hold that never gets still, or a star
image that fails its exposure, is recorded as a failed image with the reason (the solve
leaves it out); the IMU going silent aborts the session with `HalError`, and ``abort``
(the user cancelled) with `SessionAborted`.

The recorder is the one the device already drains the IMU with (the service's), or a new one
for this session (the ``calibrate-imu --record`` command).
"""

from __future__ import annotations

import logging
from collections.abc import Callable
from dataclasses import dataclass
from pathlib import Path

import numpy as np

from horizon_nav.appliance.capture.exposure import (
    ExposureOptions,
    frame_stats,
    next_star_exposure,
)
from horizon_nav.appliance.hal.base import Camera, Clock, Frame, HalError, Imu
from horizon_nav.appliance.imu_recorder import ImuRecorder
from horizon_nav.core.camera import CameraModel
from horizon_nav.core.imu.sky_calibration import still_rate_spread_limit_rad_s
from horizon_nav.core.imu.sky_session import (
    GRAVITY_M_S2,
    PlannedOrientation,
    SkyImage,
    SkySession,
    write_session,
)

log = logging.getLogger(__name__)
S = 1_000_000_000


class SessionAborted(RuntimeError):
    """The session was stopped before its end (the reason is the message)."""


@dataclass(frozen=True)
class RecordOptions:
    """``hold_s`` the still hold at each orientation (the star image in its middle);
    ``still_rate_std_rad_s``: the largest per-axis standard deviation of the gyro's rate over a
    quarter of the hold for the device to count as still (None: the solve's own limit for the
    sensor, `sky_calibration.still_rate_spread_limit_rad_s`; a looser test let the end of a
    slew into a still window the solve then dropped); ``max_wait_s``: how long to wait for
    stillness before the image is marked failed."""

    hold_s: float = 2.0
    still_rate_std_rad_s: float | None = None
    max_wait_s: float = 60.0
    exposure: ExposureOptions = ExposureOptions()


@dataclass(frozen=True)
class SessionSite:
    """Where the session is made (the local vertical at each image comes from it)."""

    body: str
    lat_deg: float
    lon_deg: float
    height_m: float = 0.0


class _DrainingClock:
    """A manual sim clock (``speed`` None: time moves only when stepped) that drains the IMU
    after every step: with a recorder thread the clock would race ahead of the drained
    samples; inline, a seed records the same session at any machine load."""

    def __init__(self, clock: Clock, rec: ImuRecorder) -> None:
        self._clock, self._rec = clock, rec

    def now_ns(self) -> int:
        return self._clock.now_ns()

    def monotonic_ns(self) -> int:
        return self._clock.monotonic_ns()

    def sleep(self, seconds: float) -> None:
        self._clock.sleep(seconds)
        self._rec.poll_once()


def _is_still(rec: ImuRecorder, now_ns: int, span_s: float, limit: float) -> bool:
    w = rec.window(now_ns - int(span_s * S), now_ns)
    if w is None or len(w.t_ns) < 10:
        return False
    return bool(float(w.gyro_rad_s.std(axis=0, ddof=1).max()) <= limit)


Abort = Callable[[], str | None]  # the reason to stop now, or None to go on


def _never() -> str | None:
    return None


def _check_abort(abort: Abort) -> None:
    why = abort()
    if why is not None:
        raise SessionAborted(why)


def _wait_still(rec: ImuRecorder, clock: Clock, o: RecordOptions, limit: float,
                abort: Abort = _never) -> int | None:  # fmt: skip
    """The time the device became still (held still for a quarter of the hold), or None."""
    t_end = clock.now_ns() + int(o.max_wait_s * S)
    span = 0.25 * o.hold_s
    while clock.now_ns() < t_end:
        _check_abort(abort)
        now = clock.now_ns()
        if _is_still(rec, now, span, limit):
            return now - int(span * S)
        if rec.fault():
            raise HalError(f"the IMU failed during the session: {rec.fault()}")
        clock.sleep(0.05)
    return None


def _star_frame(camera: Camera, o: ExposureOptions) -> tuple[Frame | None, str | None]:
    exposure, gain = o.star_exposure_s, o.star_gain
    for tries in range(1, o.max_tries + 1):
        frame = camera.capture(exposure_s=exposure, gain=gain)
        stats = frame_stats(frame.image, saturated_dn=frame.saturated_dn)
        d = next_star_exposure(stats, exposure_s=exposure, gain=gain, tries=tries, options=o)
        if d.action == "ok":
            return frame, None
        if d.action == "fail":
            return None, d.reason
        exposure, gain = d.exposure_s, d.gain
    return None, "no usable star exposure"


def _one_image(index: int, camera: Camera, rec: ImuRecorder, clock: Clock, out_dir: Path,
               o: RecordOptions, still_limit: float, abort: Abort) -> SkyImage:  # fmt: skip
    import cv2

    t_still = _wait_still(rec, clock, o, still_limit, abort)
    if t_still is None:
        now = clock.now_ns()
        return SkyImage(now, now, now, failure=f"not held still within {o.max_wait_s:g} s")
    frame, why = _star_frame(camera, o.exposure)
    t_img = clock.now_ns() if frame is None else frame.t_ns
    while clock.now_ns() < max(t_img, t_still) + int(0.5 * o.hold_s * S):
        clock.sleep(0.05)
    t_end = clock.now_ns()
    # The window the device was held still: from stillness to the end of the hold, cut where
    # it moved (a knock after the image shows in the solve as a still-window outlier).
    start = min(t_still, t_img)
    if frame is None:
        return SkyImage(t_img, start, max(t_end, t_img), failure=f"star exposure: {why}")
    name = f"star_{index + 1:02d}.png"
    if not cv2.imwrite(str(out_dir / name), frame.image):
        raise OSError(f"could not write {out_dir / name} (disk full or read-only?)")
    return SkyImage(frame.t_ns, start, max(t_end, frame.t_ns), image_file=name)


def record_session(
    *,
    camera: Camera,
    imu: Imu,
    clock: Clock,
    camera_model: CameraModel,
    plan: tuple[PlannedOrientation, ...],
    site: SessionSite,
    R_imu_from_cam_nominal: np.ndarray,
    imu_sensor: str,
    out_dir: Path,
    point: Callable[[PlannedOrientation], None],
    say: Callable[[str], None] = print,
    temperature_c: float | None = None,
    options: RecordOptions = RecordOptions(),
    recorder: ImuRecorder | None = None,
    on_image: Callable[[PlannedOrientation, SkyImage], None] | None = None,
    abort: Abort = _never,
) -> Path:
    """Record the session into ``out_dir`` (created; must not hold a session already).
    ``recorder``: the one already draining ``imu`` (None: a new one for the session);
    ``on_image``: told of each image as it is taken; ``abort``: polled while waiting."""
    out_dir.mkdir(parents=True, exist_ok=True)
    if (out_dir / "session.json").exists():
        raise FileExistsError(f"{out_dir} holds a session already: choose a new directory")
    camera_model.save(out_dir / "camera.json")
    keep_s = len(plan) * (options.hold_s + options.max_wait_s) + 60.0
    own = recorder is None
    rec = recorder or ImuRecorder(imu, keep_s=keep_s, now_ns=clock.monotonic_ns)
    kept_ns = rec.keep_at_least(keep_s)
    if getattr(clock, "speed", 1.0) is None and not rec.running():
        clock = _DrainingClock(clock, rec)  # a manual sim clock: drain inline
    elif own:
        rec.start()
    limit = options.still_rate_std_rad_s
    if limit is None:
        limit = still_rate_spread_limit_rad_s(imu_sensor, float(imu.rate_hz))
    t0 = clock.now_ns()
    images = []
    try:
        for o in plan:
            _check_abort(abort)
            say(o.instruction())
            point(o)
            images.append(_one_image(o.index, camera, rec, clock, out_dir, options, limit, abort))
            im = images[-1]
            say(f"  image {o.index + 1}: " + (im.failure or "taken, slew to the next"))
            if on_image is not None:
                on_image(o, im)
        clock.sleep(0.2)
        samples = rec.window(t0, clock.now_ns())
    finally:
        if own:
            rec.stop()
        else:
            rec.keep_ns = kept_ns
    if samples is None:
        raise HalError("the IMU delivered no samples during the session: check its connection")
    session = SkySession(
        images=tuple(images),
        imu=samples,
        body=site.body,
        lat_deg=site.lat_deg,
        lon_deg=site.lon_deg,
        height_m=site.height_m,
        gravity_m_s2=GRAVITY_M_S2.get(site.body, 1.62),
        R_imu_from_cam_nominal=np.asarray(R_imu_from_cam_nominal, dtype=np.float64),
        temperature_c=temperature_c,
        imu_sensor=imu_sensor,
        camera_file="camera.json",
    )
    return write_session(out_dir, session)
