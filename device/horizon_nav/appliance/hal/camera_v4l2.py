"""USB / UVC cameras (and other V4L2 capture devices) through OpenCV's V4L2 backend.

Pixel formats, best first: ``Y16`` (16-bit grey; ``V4l2CameraOptions.y16_bit_depth`` says how
many low bits carry data), ``Y10`` (10-bit in 16-bit containers), ``GREY`` (8-bit), else the
driver's default converted by OpenCV to BGR and reduced to luma. Frames reach `Frame` on the
16-bit scale by bit replication (`camera_picamera2.replicate_to_16_bits`), so full scale is
65535 for every depth; the depth is in ``metadata["bit_depth"]``.

Exposure: ``CAP_PROP_AUTO_EXPOSURE`` set to V4L2's manual value (1, ``V4L2_EXPOSURE_MANUAL``;
OpenCV 4+ passes V4L2 values through unless ``OPENCV_VIDEOIO_V4L_RANGE_NORMALIZED`` is set),
then ``CAP_PROP_EXPOSURE`` = V4L2 ``exposure_time_absolute`` in units of 100 us. Gain units are
device-specific: `V4l2CameraOptions` maps analogue gain linearly onto the ``gain`` control, and
without a mapping only unity gain is accepted (an error says to configure one). Values read back
from the driver are what the `Frame` reports.

Timestamps: ``CAP_PROP_POS_MSEC`` is the V4L2 buffer timestamp (CLOCK_MONOTONIC on current
kernels). uvcvideo stamps a frame when its first USB packet arrives, i.e. about the end of the
exposure; the middle of the exposure is that minus ``latency_s`` minus half the exposure. A
timestamp that is not plausible on CLOCK_MONOTONIC (zero, in the future, older than
``max_timestamp_age_s``) is replaced by the host's monotonic time when ``read`` returned, and
``metadata["timestamp_source"]`` says ``"host"`` (coarser: it includes the USB transfer).
Monotonic times go to UTC by an offset measured at each capture
(`camera_picamera2.measure_clock_offset_ns`).

Freshness: UVC drivers queue frames and apply new controls a frame or two late, so `capture`
discards frames whose exposure started before the call, then ``settle_frames`` more after a
settings change.

Tested here against a stand-in ``VideoCapture`` (the class takes a factory) and against OpenCV
itself for a missing device; untested on a real camera.
"""

from __future__ import annotations

import logging
import os
import time
from collections.abc import Callable
from dataclasses import dataclass
from typing import Any, Protocol

import cv2
import numpy as np
from numpy.typing import NDArray

from horizon_nav.appliance.hal.base import (
    DeviceNotFound,
    DeviceTimeout,
    Frame,
    FrameCorrupt,
    HalError,
)
from horizon_nav.appliance.hal.camera_picamera2 import (
    measure_clock_offset_ns,
    replicate_to_16_bits,
)

log = logging.getLogger(__name__)

V4L2_EXPOSURE_MANUAL = 1
"""``V4L2_CID_EXPOSURE_AUTO`` menu value for manual exposure (3 is aperture priority)."""

_BIT_DEPTH_OF_FOURCC = {"Y16 ": 16, "Y10 ": 10, "GREY": 8}


class VideoCaptureLike(Protocol):
    """The part of ``cv2.VideoCapture`` this backend uses (so tests can inject a fake)."""

    def isOpened(self) -> bool: ...

    def set(self, prop: int, value: float) -> bool: ...

    def get(self, prop: int) -> float: ...

    def read(self) -> tuple[bool, Any]: ...

    def release(self) -> None: ...


def fourcc_code(fourcc: str) -> int:
    """A four-character code (``'Y16 '``) as the integer V4L2 and OpenCV use."""
    if len(fourcc) != 4:
        raise ValueError(f"a fourcc has 4 characters, got {fourcc!r}")
    return int.from_bytes(fourcc.encode("ascii"), "little")


def fourcc_name(code: float) -> str:
    """The integer from ``CAP_PROP_FOURCC`` back to four characters ('' when not valid)."""
    value = int(code)
    if value <= 0:
        return ""
    try:
        return value.to_bytes(4, "little").decode("ascii")
    except (OverflowError, UnicodeDecodeError):
        return ""


def to_uint16_image(
    array: NDArray[Any], *, bit_depth: int, width_px: int, height_px: int
) -> NDArray[np.uint16]:
    """A frame from ``VideoCapture.read`` to (H, W) uint16 on the 16-bit scale.

    (H, W) uint16: Y16/Y10 data with ``bit_depth`` significant low bits. (H, W) uint8: GREY.
    (H, W, 3) uint8: BGR, reduced to luma (OpenCV's Rec. 601 weights). (1, 2*H*W) uint8: an
    unconverted 16-bit buffer (OpenCV hands unknown formats over as one row of bytes), read as
    little-endian. Raises `FrameCorrupt` for anything else, or Y16 data outside ``bit_depth``.
    """
    a = np.asarray(array)
    if a.ndim == 2 and a.dtype == np.uint16:
        if bit_depth < 16:
            top = int(a.max(initial=0))
            if top >> bit_depth:
                raise FrameCorrupt(
                    f"16-bit frame holds {top}, more than {bit_depth} bits: set "
                    "V4l2CameraOptions.y16_bit_depth to the device's data width (16 when the "
                    "data is MSB-aligned)"
                )
        return replicate_to_16_bits(a, bit_depth)
    if (
        a.dtype == np.uint8
        and a.ndim == 2
        and a.shape[0] == 1
        and a.size == 2 * width_px * height_px
    ):
        raw = np.ascontiguousarray(a).view("<u2").reshape(height_px, width_px)
        return to_uint16_image(raw, bit_depth=bit_depth, width_px=width_px, height_px=height_px)
    if a.dtype == np.uint8 and a.ndim == 2:
        return replicate_to_16_bits(a, 8)
    if a.dtype == np.uint8 and a.ndim == 3 and a.shape[2] == 3:
        return replicate_to_16_bits(np.asarray(cv2.cvtColor(a, cv2.COLOR_BGR2GRAY), np.uint8), 8)
    raise FrameCorrupt(
        f"unexpected frame {a.dtype} {a.shape} from the V4L2 device: check the pixel format "
        "(`v4l2-ctl -d <dev> --list-formats-ext`)"
    )


def buffer_timestamp_mono_ns(
    pos_msec: float, *, host_mono_ns: int, max_age_s: float, future_tolerance_s: float = 0.001
) -> int | None:
    """The V4L2 buffer timestamp (``CAP_PROP_POS_MSEC``, ms) as CLOCK_MONOTONIC ns, or None when
    it cannot be a monotonic time of this frame (0 before the first frame, a driver stamping
    another clock, stale)."""
    if not pos_msec or pos_msec <= 0 or not np.isfinite(pos_msec):
        return None
    t_ns = round(pos_msec * 1e6)
    age_ns = host_mono_ns - t_ns
    if age_ns < -future_tolerance_s * 1e9 or age_ns > max_age_s * 1e9:
        return None
    return t_ns


@dataclass(frozen=True)
class V4l2CameraOptions:
    """``device``: the capture node. ``width_px``/``height_px``/``fps``: requested mode (None:
    the driver's). ``prefer_16_bit``: try Y16 then Y10 before GREY. ``y16_bit_depth``: data bits
    in Y16 words, LSB-aligned (16 when full scale). ``exposure_unit_s``: one step of
    ``CAP_PROP_EXPOSURE`` (V4L2: 100 us). Gain: control = ``gain_control_at_unity`` +
    (gain - 1) * ``gain_control_per_unit``; None (default) accepts unity gain only.
    ``latency_s``: buffer timestamp minus the end of the exposure. ``max_timestamp_age_s``: see
    `buffer_timestamp_mono_ns`. ``settle_frames``: frames discarded after a settings change.
    ``max_reads``: frames read per capture before giving up. ``buffer_count``: driver buffers
    (1 keeps frames fresh). ``read_timeout_s``: OpenCV's read timeout beyond the exposure."""

    device: str = "/dev/video0"
    width_px: int | None = None
    height_px: int | None = None
    fps: float | None = None
    prefer_16_bit: bool = True
    y16_bit_depth: int = 16
    exposure_unit_s: float = 100e-6
    auto_exposure_manual: int = V4L2_EXPOSURE_MANUAL
    gain_control_at_unity: float = 0.0
    gain_control_per_unit: float | None = None
    latency_s: float = 0.0
    max_timestamp_age_s: float = 5.0
    settle_frames: int = 2
    max_reads: int = 30
    buffer_count: int = 1
    read_timeout_s: float = 3.0


def _default_factory(device: str, api: int) -> VideoCaptureLike:
    return cv2.VideoCapture(device, api)


class V4l2Camera:
    """A `Camera` on a V4L2 device through ``cv2.VideoCapture(device, cv2.CAP_V4L2)``.
    ``video_capture_factory(device, api)`` builds the capture object (tests pass a fake);
    ``monotonic_ns`` / ``utc_ns`` read the clocks (CLOCK_MONOTONIC, UTC)."""

    def __init__(
        self,
        options: V4l2CameraOptions | None = None,
        *,
        video_capture_factory: Callable[[str, int], VideoCaptureLike] | None = None,
        monotonic_ns: Callable[[], int] = time.monotonic_ns,
        utc_ns: Callable[[], int] = time.time_ns,
    ) -> None:
        self.options = o = options or V4l2CameraOptions()
        self.name = f"v4l2:{o.device}"
        self._monotonic_ns = monotonic_ns
        self._utc_ns = utc_ns
        if not os.path.exists(o.device):
            raise DeviceNotFound(
                f"camera {self.name}: {o.device} does not exist; plug the USB camera in and "
                "look for its capture node with `v4l2-ctl --list-devices` (or `ls /dev/video*`)"
            )
        factory = video_capture_factory or _default_factory
        cap = factory(o.device, cv2.CAP_V4L2)
        if not cap.isOpened():
            raise DeviceNotFound(
                f"camera {self.name}: {o.device} exists but OpenCV's V4L2 backend cannot open "
                "it; check it is a capture node (a UVC camera also creates a metadata node), "
                "that this user is in the 'video' group, and that no other process holds it"
            )
        self._cap = cap
        self._closed = False
        try:
            self._configure()
        except Exception:
            cap.release()
            raise
        self._settings: tuple[float, float] | None = None
        self._exposure_s = 0.0
        self._gain = 1.0

    def _configure(self) -> None:
        o, cap = self.options, self._cap
        cap.set(cv2.CAP_PROP_BUFFERSIZE, float(o.buffer_count))
        if o.width_px is not None and o.height_px is not None:
            cap.set(cv2.CAP_PROP_FRAME_WIDTH, float(o.width_px))
            cap.set(cv2.CAP_PROP_FRAME_HEIGHT, float(o.height_px))
        if o.fps is not None:
            cap.set(cv2.CAP_PROP_FPS, float(o.fps))
        wanted = (["Y16 ", "Y10 "] if o.prefer_16_bit else []) + ["GREY"]
        self._fourcc = ""
        for fourcc in wanted:
            cap.set(cv2.CAP_PROP_FOURCC, float(fourcc_code(fourcc)))
            if fourcc_name(cap.get(cv2.CAP_PROP_FOURCC)) == fourcc:
                self._fourcc = fourcc
                break
        if self._fourcc:
            cap.set(cv2.CAP_PROP_CONVERT_RGB, 0.0)
            self._bit_depth = (
                o.y16_bit_depth if self._fourcc == "Y16 " else (_BIT_DEPTH_OF_FOURCC[self._fourcc])
            )
        else:
            self._fourcc = fourcc_name(cap.get(cv2.CAP_PROP_FOURCC)) or "?"
            cap.set(cv2.CAP_PROP_CONVERT_RGB, 1.0)
            self._bit_depth = 8
            log.warning(
                "%s offers no Y16/Y10/GREY mode; using %r converted to 8-bit luma",
                self.name,
                self._fourcc,
            )
        self._width_px = int(cap.get(cv2.CAP_PROP_FRAME_WIDTH))
        self._height_px = int(cap.get(cv2.CAP_PROP_FRAME_HEIGHT))
        log.info(
            "%s: %r %dx%d, %d-bit",
            self.name,
            self._fourcc,
            self._width_px,
            self._height_px,
            self._bit_depth,
        )

    def _apply(self, exposure_s: float, gain: float) -> None:
        o, cap = self.options, self._cap
        if not cap.set(cv2.CAP_PROP_AUTO_EXPOSURE, float(o.auto_exposure_manual)):
            raise HalError(
                f"camera {self.name} refused manual exposure (auto_exposure="
                f"{o.auto_exposure_manual}); check `v4l2-ctl -d {o.device} --list-ctrls` for "
                "auto_exposure and set V4l2CameraOptions.auto_exposure_manual to its manual value"
            )
        steps = max(1.0, round(exposure_s / o.exposure_unit_s))
        if not cap.set(cv2.CAP_PROP_EXPOSURE, float(steps)):
            raise HalError(
                f"camera {self.name} refused exposure {steps:g} x {o.exposure_unit_s:g} s; check "
                f"the exposure_time_absolute range in `v4l2-ctl -d {o.device} --list-ctrls`"
            )
        got = cap.get(cv2.CAP_PROP_EXPOSURE)
        self._exposure_s = got * o.exposure_unit_s if got > 0 else steps * o.exposure_unit_s
        if o.gain_control_per_unit is None:
            if abs(gain - 1.0) > 1e-9:
                raise HalError(
                    f"camera {self.name}: gain {gain} asked for but its gain units are not "
                    "configured; set V4l2CameraOptions.gain_control_at_unity and "
                    "gain_control_per_unit from the device's gain control (`v4l2-ctl "
                    "--list-ctrls`), or keep gain at 1"
                )
            self._gain = 1.0
        else:
            control = o.gain_control_at_unity + (gain - 1.0) * o.gain_control_per_unit
            if not cap.set(cv2.CAP_PROP_GAIN, float(round(control))):
                raise HalError(
                    f"camera {self.name} refused gain control {round(control)} (gain {gain}); "
                    "check the gain range in `v4l2-ctl --list-ctrls`"
                )
            got_gain = cap.get(cv2.CAP_PROP_GAIN)
            control_now = got_gain if got_gain >= 0 else round(control)
            self._gain = 1.0 + (control_now - o.gain_control_at_unity) / o.gain_control_per_unit
        timeout_ms = (self._exposure_s * 2.0 + o.read_timeout_s) * 1000.0
        cap.set(cv2.CAP_PROP_READ_TIMEOUT_MSEC, timeout_ms)
        if abs(self._exposure_s - exposure_s) > max(o.exposure_unit_s, 0.02 * exposure_s):
            log.warning(
                "%s: exposure %.6f s asked, the driver reports %.6f s",
                self.name,
                exposure_s,
                self._exposure_s,
            )

    def capture(self, *, exposure_s: float, gain: float) -> Frame:
        """The first frame exposed entirely after the call with these settings (after
        ``settle_frames`` more when they changed); ``t_ns`` mid-exposure, UTC."""
        if self._closed:
            raise HalError(f"camera {self.name} is closed")
        if not (exposure_s > 0 and gain > 0):
            raise ValueError(f"exposure_s and gain must be > 0, got {exposure_s}, {gain}")
        o = self.options
        settle = 0
        if self._settings != (exposure_s, gain):
            self._apply(exposure_s, gain)
            self._settings = (exposure_s, gain)
            settle = o.settle_frames
        t_call_ns = self._monotonic_ns()
        exposure_ns = round(self._exposure_s * 1e9)
        latency_ns = round(o.latency_s * 1e9)
        for _ in range(o.max_reads):
            ok, img = self._cap.read()
            host_ns = self._monotonic_ns()
            if not ok or img is None:
                raise DeviceTimeout(
                    f"camera {self.name}: no frame (read failed); check the USB cable and power, "
                    "`dmesg` for uvcvideo errors, and that no other process streams from it"
                )
            t_buf = buffer_timestamp_mono_ns(
                self._cap.get(cv2.CAP_PROP_POS_MSEC),
                host_mono_ns=host_ns,
                max_age_s=o.max_timestamp_age_s,
            )
            source = "v4l2" if t_buf is not None else "host"
            t_end_ns = (t_buf if t_buf is not None else host_ns) - latency_ns
            if t_end_ns - exposure_ns < t_call_ns:
                continue  # queued before the call, or exposed partly before it
            if settle > 0:
                settle -= 1
                continue
            image = to_uint16_image(
                img, bit_depth=self._bit_depth, width_px=self._width_px, height_px=self._height_px
            )
            offset_ns = measure_clock_offset_ns(self._monotonic_ns, self._utc_ns)
            return Frame(
                image=image,
                t_ns=t_end_ns - exposure_ns // 2 + offset_ns,
                exposure_s=self._exposure_s,
                gain=self._gain,
                saturated_dn=65535,
                metadata={
                    "backend": "v4l2",
                    "device": o.device,
                    "fourcc": self._fourcc,
                    "bit_depth": self._bit_depth,
                    "timestamp_source": source,
                    "utc_minus_monotonic_ns": offset_ns,
                },
            )
        raise DeviceTimeout(
            f"camera {self.name}: {o.max_reads} frames read and none exposed after the request "
            "with the new settings; the device may ignore manual exposure or its timestamps "
            "run on another clock (check `v4l2-ctl --all`)"
        )

    def close(self) -> None:
        if not self._closed:
            self._closed = True
            self._cap.release()
