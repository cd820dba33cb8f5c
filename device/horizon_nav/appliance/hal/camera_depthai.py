"""Luxonis OAK cameras through depthai v3 (written against depthai 3.12): one mono sensor (the
OAK-D's left/right OV9282 on CAM_B / CAM_C, or an OAK-1's sensor on CAM_A), raw frames, manual
exposure and ISO.

UNTESTED ON HARDWARE: no OAK is attached here. Opening without one raises `DeviceNotFound`
(tested against the installed depthai); the frame conversion and the checks on each frame
(`imgframe_to_uint16`, `frame_settings_match`, `timedelta_ns`) are tested on real
``depthai.ImgFrame`` objects built in memory. The pipeline calls (``Pipeline(device)``,
``node.Camera.build(socket, sensorFps=...)``, ``Camera.raw`` / ``requestFullResolutionOutput``,
``Output.createOutputQueue``, ``inputControl.createInputQueue``, ``CameraControl
.setManualExposure(us, iso)``) follow depthai's v3 signatures as installed, but their behaviour
on a device is not exercised.

Pixels: ``output="raw"`` reads the sensor's RAW10 stream. depthai documents it as MIPI CSI-2
packed (4 pixels in 5 bytes) while ``ImgFrame.typeToBpp(RAW10)`` says 2 bytes per pixel, so the
packing is decided per frame from the stride (>= 2 W bytes: 16-bit little-endian words,
>= 5/4 W: packed). ``output="isp"`` takes the ISP's NV12 output at full resolution and keeps its
Y plane (8-bit, denoised/sharpened: worse for star centroids, kept for sensors whose raw stream
the firmware will not give). Values reach the 16-bit scale by bit replication.

Gain: depthai sets sensitivity as ISO; ``gain = ISO / iso_at_unity`` (100 by default: the
OV9282 spans ISO 100..1600, i.e. 1..16x analogue).

Timestamps: ``ImgFrame.getTimestamp(CameraExposureOffset.MIDDLE)`` is the middle of the exposure
on ``depthai.Clock`` (the host's steady clock, which depthai keeps synchronised to the device's
clock); it goes to UTC by an offset between ``depthai.Clock.now()`` and `time.time_ns` measured
at each capture. Long exposures need a low sensor frame rate (``sensor_fps`` <= 1 / exposure):
the firmware caps the exposure at the frame time, which `capture` reports as an error.
"""

from __future__ import annotations

import contextlib
import datetime as dt
import logging
import time
from dataclasses import dataclass
from typing import Any, Literal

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
    packed_row_bytes,
    replicate_to_16_bits,
    unpack_raw,
)

log = logging.getLogger(__name__)


def timedelta_ns(td: dt.timedelta) -> int:
    """A `datetime.timedelta` (depthai's timestamps and exposure times) as integer ns, exactly
    (timedelta holds whole microseconds)."""
    return (td.days * 86_400 + td.seconds) * 1_000_000_000 + td.microseconds * 1_000


def _raw_from_rows(
    data: NDArray[np.uint8], *, width_px: int, height_px: int, stride: int, bit_depth: int
) -> NDArray[np.uint16]:
    if stride >= 2 * width_px:
        return unpack_raw(
            data.reshape(height_px, stride), width_px=width_px, bit_depth=bit_depth, packed=False
        )
    if bit_depth in (10, 12) and stride >= packed_row_bytes(width_px, bit_depth):
        return unpack_raw(
            data.reshape(height_px, stride), width_px=width_px, bit_depth=bit_depth, packed=True
        )
    raise FrameCorrupt(
        f"{bit_depth}-bit raw rows of {stride} bytes cannot hold {width_px} px; the frame "
        "metadata does not match its data"
    )


def imgframe_to_uint16(
    type_name: str, data: NDArray[np.uint8], *, width_px: int, height_px: int, stride: int
) -> tuple[NDArray[np.uint16], int]:
    """An ImgFrame's bytes to ((H, W) uint16 on the 16-bit scale, sensor bit depth).

    ``type_name``: ``ImgFrame.getType().name`` (RAW8, RAW10, RAW12, RAW16, GRAY8, NV12,
    YUV420p, YUV400p); ``data``: ``getData()`` (flat uint8); ``stride``: bytes per row (0:
    inferred from the data length). Raises `FrameCorrupt` for sizes that do not add up and
    `HalError` for a type this backend does not read."""
    flat = np.asarray(data, dtype=np.uint8).reshape(-1)
    if height_px <= 0 or width_px <= 0:
        raise FrameCorrupt(f"frame of {width_px} x {height_px} px")
    planar_y = type_name in ("NV12", "YUV420p", "YUV400p", "GRAY8")
    if stride <= 0:
        n_rows = height_px * 3 // 2 if type_name in ("NV12", "YUV420p") else height_px
        stride = flat.size // n_rows
    if flat.size < stride * height_px:
        raise FrameCorrupt(
            f"{type_name} frame has {flat.size} bytes, {stride} x {height_px} needed "
            "(a metadata-only transfer, or a truncated frame)"
        )
    rows = flat[: stride * height_px]
    if planar_y or type_name == "RAW8":
        if stride < width_px:
            raise FrameCorrupt(f"{type_name} rows of {stride} bytes for {width_px} px")
        y = rows.reshape(height_px, stride)[:, :width_px]
        return replicate_to_16_bits(y, 8), 8
    depth = {"RAW10": 10, "RAW12": 12, "RAW14": 14, "RAW16": 16}.get(type_name)
    if depth is None:
        raise HalError(
            f"depthai frame type {type_name} is not read by this backend; use output='raw' "
            "(RAW10) or 'isp' (NV12)"
        )
    values = _raw_from_rows(
        rows, width_px=width_px, height_px=height_px, stride=stride, bit_depth=depth
    )
    return replicate_to_16_bits(values, depth), depth


def frame_settings_match(
    *,
    exposure_us: int,
    iso: int,
    start_ns: int,
    want_exposure_us: int,
    want_iso: int,
    not_before_ns: int,
    exposure_tolerance_us: int,
    iso_tolerance: float,
) -> bool:
    """Whether a frame (exposure ``exposure_us``, sensitivity ``iso``, exposure start
    ``start_ns`` on depthai's clock) was taken with the requested settings after the request."""
    return (
        start_ns >= not_before_ns
        and abs(exposure_us - want_exposure_us) <= exposure_tolerance_us
        and abs(iso - want_iso) <= iso_tolerance * want_iso
    )


@dataclass(frozen=True)
class DepthaiCameraOptions:
    """``device_id``: an OAK's id (``depthai.Device.getAllAvailableDevices()``), None for the
    first one. ``socket``: a ``depthai.CameraBoardSocket`` name (CAM_B, CAM_C: the OAK-D's mono
    pair; CAM_A: an OAK-1). ``output``: ``"raw"`` or ``"isp"`` (module doc). ``sensor_fps``:
    the sensor rate, which bounds the exposure (None: depthai's choice). ``iso_at_unity``: ISO
    of unity analogue gain. ``iso_range``: what the sensor accepts. Settling: frames are read for
    up to ``settle_frames_max`` until one shows the exposure within ``max(exposure_tolerance_s,
    exposure_tolerance_rel * t)`` and the ISO within ``iso_tolerance`` (relative).
    ``timeout_s``: wait per frame beyond its exposure."""

    device_id: str | None = None
    socket: str = "CAM_B"
    output: Literal["raw", "isp"] = "raw"
    sensor_fps: float | None = None
    iso_at_unity: float = 100.0
    iso_range: tuple[int, int] = (100, 1600)
    settle_frames_max: int = 10
    exposure_tolerance_s: float = 50e-6
    exposure_tolerance_rel: float = 0.02
    iso_tolerance: float = 0.05
    timeout_s: float = 2.0


class DepthaiCamera:
    """A `Camera` on one OAK mono sensor (module doc; untested on hardware)."""

    def __init__(self, options: DepthaiCameraOptions | None = None) -> None:
        self.options = o = options or DepthaiCameraOptions()
        self.name = f"depthai:{o.device_id or 'first'}:{o.socket}"
        try:
            import depthai as dai
        except ImportError as exc:
            raise DeviceNotFound(
                f"camera {self.name}: the depthai library is missing ({exc}); it is a project "
                "dependency: reinstall the environment (`uv sync`)"
            ) from exc
        self._dai: Any = dai
        infos = list(dai.Device.getAllAvailableDevices())
        if o.device_id is not None:
            infos = [i for i in infos if i.getDeviceId() == o.device_id]
        if not infos:
            raise DeviceNotFound(
                f"camera {self.name}: no OAK device found"
                + (f" with id {o.device_id}" if o.device_id else "")
                + "; check the USB3 cable (a USB2 port or a charge-only cable also fails), the "
                "udev rule for Movidius devices (vendor 03e7, see Luxonis' install guide), and "
                "`lsusb | grep 03e7`; in a container pass /dev/bus/usb through"
            )
        try:
            socket = getattr(dai.CameraBoardSocket, o.socket)
        except AttributeError as exc:
            raise HalError(
                f"camera {self.name}: unknown socket {o.socket!r}; use one of "
                f"{sorted(dai.CameraBoardSocket.__members__)}"
            ) from exc
        try:
            self._device = dai.Device(infos[0])
        except RuntimeError as exc:
            raise DeviceNotFound(
                f"camera {self.name}: found {infos[0].getDeviceId()} but could not connect "
                f"({exc}); is another process using it, or is its power supply too weak?"
            ) from exc
        try:
            self._open_pipeline(socket)
        except Exception:
            self._device.close()
            raise
        self._closed = False

    def _open_pipeline(self, socket: Any) -> None:
        dai, o = self._dai, self.options
        connected = list(self._device.getConnectedCameras())
        if socket not in connected:
            raise DeviceNotFound(
                f"camera {self.name}: no sensor on {o.socket}; this OAK has "
                f"{[s.name for s in connected]}"
            )
        self._pipeline = dai.Pipeline(self._device)
        cam = self._pipeline.create(dai.node.Camera)
        if o.sensor_fps is not None:
            cam = cam.build(socket, sensorFps=float(o.sensor_fps))
        else:
            cam = cam.build(socket)
        if o.output == "raw":
            out = cam.raw
        else:
            out = cam.requestFullResolutionOutput(dai.ImgFrame.Type.NV12)
        self._frames = out.createOutputQueue(maxSize=4, blocking=False)
        self._control = cam.inputControl.createInputQueue()
        self._pipeline.start()
        log.info("%s: pipeline started (%s output)", self.name, o.output)

    def _clock_ns(self) -> int:
        return timedelta_ns(self._dai.Clock.now())

    def capture(self, *, exposure_s: float, gain: float) -> Frame:
        """One frame with this exposure and gain (as ISO), taken after the call; ``t_ns`` the
        middle of the exposure, UTC."""
        if self._closed:
            raise HalError(f"camera {self.name} is closed")
        if not (exposure_s > 0 and gain > 0):
            raise ValueError(f"exposure_s and gain must be > 0, got {exposure_s}, {gain}")
        dai, o = self._dai, self.options
        exposure_us = max(1, round(exposure_s * 1e6))
        iso = round(gain * o.iso_at_unity)
        if not o.iso_range[0] <= iso <= o.iso_range[1]:
            raise ValueError(
                f"gain {gain} is ISO {iso}, outside the sensor's {o.iso_range}; "
                f"use gains {o.iso_range[0] / o.iso_at_unity:g}.."
                f"{o.iso_range[1] / o.iso_at_unity:g}"
            )
        self._frames.tryGetAll()
        ctrl = dai.CameraControl()
        ctrl.setManualExposure(exposure_us, iso)
        not_before = self._clock_ns()
        self._control.send(ctrl)
        tol_us = round(max(o.exposure_tolerance_s, o.exposure_tolerance_rel * exposure_s) * 1e6)
        timeout = dt.timedelta(seconds=exposure_s + o.timeout_s)
        last = (0, 0)
        for _ in range(o.settle_frames_max):
            msg = self._frames.get(timeout)
            if msg is None:
                raise DeviceTimeout(
                    f"camera {self.name}: no frame within {timeout.total_seconds():.1f} s; check "
                    "the USB connection and the device's power"
                )
            got_us = timedelta_ns(msg.getExposureTime()) // 1000
            got_iso = int(msg.getSensitivity())
            last = (got_us, got_iso)
            start_ns = timedelta_ns(msg.getTimestamp(dai.CameraExposureOffset.START))
            if not frame_settings_match(
                exposure_us=got_us,
                iso=got_iso,
                start_ns=start_ns,
                want_exposure_us=exposure_us,
                want_iso=iso,
                not_before_ns=not_before,
                exposure_tolerance_us=tol_us,
                iso_tolerance=o.iso_tolerance,
            ):
                continue
            image, depth = imgframe_to_uint16(
                msg.getType().name,
                np.asarray(msg.getData(), dtype=np.uint8),
                width_px=int(msg.getWidth()),
                height_px=int(msg.getHeight()),
                stride=int(msg.getStride()),
            )
            mid_ns = timedelta_ns(msg.getTimestamp(dai.CameraExposureOffset.MIDDLE))
            offset = measure_clock_offset_ns(self._clock_ns, time.time_ns)
            meta: dict[str, Any] = {
                "backend": "depthai",
                "socket": o.socket,
                "frame_type": msg.getType().name,
                "bit_depth": depth,
                "iso": got_iso,
                "sequence": int(msg.getSequenceNum()),
                "utc_minus_depthai_clock_ns": offset,
            }
            with contextlib.suppress(AttributeError, RuntimeError):
                meta["sensor_temperature_c"] = float(msg.getSensorTemperature())
            return Frame(
                image=image,
                t_ns=mid_ns + offset,
                exposure_s=got_us * 1e-6,
                gain=got_iso / o.iso_at_unity,
                saturated_dn=65535,
                metadata=meta,
            )
        raise HalError(
            f"camera {self.name}: after {o.settle_frames_max} frames the sensor reports "
            f"{last[0]} us / ISO {last[1]} instead of {exposure_us} us / ISO {iso}; long "
            f"exposures need sensor_fps <= {1.0 / exposure_s:.2f} (DepthaiCameraOptions)"
        )

    def close(self) -> None:
        if self._closed:
            return
        self._closed = True
        try:
            self._pipeline.stop()
        finally:
            self._device.close()
