"""Raspberry Pi CSI cameras (HQ camera IMX477, global-shutter IMX296, mono OV9281, ...) through
picamera2 / libcamera, raw sensor data only.

UNTESTED ON HARDWARE, AND THE BACKEND CLASS IS NOT EXERCISED AGAINST THE REAL LIBRARY HERE:
picamera2 is not on PyPI in a usable form (it needs the system libcamera bindings), so it is not
a dependency of this project. On the device it comes from Raspberry Pi OS
(``sudo apt install python3-picamera2``) and the virtual environment must be created with
``--system-site-packages``. `Picamera2Camera` is written against picamera2's documented API
(`Picamera2.global_camera_info`, `sensor_modes`, `create_still_configuration(raw=...)`,
`set_controls`, `capture_request` jobs, `make_array("raw")`, `get_metadata`); the tests run it
against a stand-in that follows that API, which checks our control flow, not picamera2.

What IS tested here are the pure conversions every frame goes through:

* `parse_raw_format`: libcamera's raw format names (``SRGGB12``, ``SRGGB12_CSI2P``, ``R10``,
  ``R10_CSI2P``, ...) to bit depth and packing; the Pi 5's compressed ``*_PISP_COMP1`` formats
  are refused (ask for an unpacked format instead).
* `unpack_raw`: a raw buffer as picamera2 hands it over ((H, stride) uint8 rows, stride padding
  on the right) to (H, W) uint16 sensor values, for unpacked 16-bit little-endian containers and
  MIPI CSI-2 packed 10-bit (4 pixels in 5 bytes) and 12-bit (2 pixels in 3 bytes) data.
* `replicate_to_16_bits`: n-bit values to the 16-bit scale of `Frame` by bit replication, so
  full scale maps to 65535 exactly and 0 to 0 (``saturated_dn`` stays 65535 for every depth).
* `mid_exposure_boottime_ns` and `measure_clock_offset_ns`: the sensor timestamp to the middle
  of the exposure and then to UTC.

Timestamps: libcamera's ``SensorTimestamp`` is nanoseconds on CLOCK_BOOTTIME (monotonic, counts
suspend). On the Pi it is taken at the CSI-2 frame start, i.e. when the first row starts to be
read out, which is the END of that row's exposure (`Picamera2CameraOptions.sensor_timestamp_is`
selects the other reading of libcamera's definition, "the first row starts exposing"). The
middle of the exposure of the centre row is then ``ts - exposure/2 + readout/2`` with
``readout_s`` the first-to-last-row readout time of the sensor mode (0 for global shutter).
That boot-clock time is put on UTC by an offset ``UTC - BOOTTIME`` measured at every capture by
bracketing a `time.time_ns` read between two CLOCK_BOOTTIME reads (error below a few us; it
follows NTP/PPS steering of the system clock, which the `Clock` also reads).

Bayer sensors give the raw mosaic (not demosaiced; ``metadata["bayer_order"]`` says which);
the mono HQ variant and OV9281-class sensors give plain grey values.

The pure helpers are shared with `camera_depthai` (packed RAW10) and `camera_v4l2` (scaling).
"""

from __future__ import annotations

import logging
import re
import time
from collections.abc import Callable, Mapping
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

log = logging.getLogger(__name__)

_INSTALL_HINT = (
    "on Raspberry Pi OS install it with `sudo apt install python3-picamera2` and create the "
    "virtual environment with `--system-site-packages` (it is not installable from PyPI into "
    "this project's lock)"
)


# --------------------------------------------------------------------------- pure helpers


@dataclass(frozen=True)
class RawFormat:
    """A libcamera raw pixel format: ``bit_depth`` significant bits per pixel, ``packed`` MIPI
    CSI-2 packing (``_CSI2P``), ``mono`` (R formats) or Bayer with ``bayer_order``."""

    name: str
    bit_depth: int
    packed: bool
    mono: bool
    bayer_order: str | None


_RAW_NAME = re.compile(r"^(?:S(?P<bayer>[RGB]{4})|R)(?P<bits>\d+)(?:_(?P<packing>\w+))?$")


def parse_raw_format(name: str) -> RawFormat:
    """Parse ``SRGGB12``, ``SBGGR10_CSI2P``, ``R12``, ``R10_CSI2P``, ``SRGGB16`` ... Raises
    `ValueError` for formats this backend cannot unpack (compressed ``PISP_COMP1`` on the Pi 5,
    non-raw formats), naming what to ask for instead."""
    if "PISP_COMP" in name:
        raise ValueError(
            f"raw format {name!r} is the Pi 5's compressed format; configure an unpacked raw "
            "format such as 'SRGGB12' (Picamera2CameraOptions.raw_format)"
        )
    m = _RAW_NAME.match(name)
    if m is None:
        raise ValueError(
            f"{name!r} is not a raw sensor format (expected e.g. 'SRGGB12', 'R10_CSI2P')"
        )
    bits = int(m.group("bits"))
    packing = m.group("packing")
    if packing not in (None, "CSI2P"):
        raise ValueError(f"raw format {name!r}: unknown packing {packing!r}")
    if bits not in (8, 10, 12, 14, 16) or (packing == "CSI2P" and bits not in (8, 10, 12)):
        raise ValueError(f"raw format {name!r}: unsupported bit depth {bits}")
    bayer = m.group("bayer")
    return RawFormat(
        name=name,
        bit_depth=bits,
        packed=packing == "CSI2P",
        mono=bayer is None,
        bayer_order=bayer,
    )


def packed_row_bytes(width_px: int, bit_depth: int) -> int:
    """Bytes holding one row of ``width_px`` MIPI CSI-2 packed pixels (before stride padding)."""
    if bit_depth == 8:
        return width_px
    if bit_depth == 10:
        return 5 * -(-width_px // 4)
    if bit_depth == 12:
        return 3 * -(-width_px // 2)
    raise ValueError(f"no CSI-2 packing for {bit_depth}-bit data")


def unpack_raw(
    buffer: NDArray[np.uint8],
    *,
    width_px: int,
    bit_depth: int,
    packed: bool,
) -> NDArray[np.uint16]:
    """Raw rows to sensor values.

    ``buffer``: (H, stride) uint8, one image row per array row, padding after the pixels (what
    ``make_array("raw")`` returns), or a flat buffer of H * stride bytes reshaped by the caller.
    Returns (H, width_px) uint16 holding values in [0, 2**bit_depth). Unpacked formats are
    little-endian 16-bit containers (8-bit: one byte) with the value in the low bits; CSI-2
    packed 10-bit stores the 8 high bits of 4 pixels then one byte of their 2 low bits (pixel 0
    in bits 1..0), 12-bit the 8 high bits of 2 pixels then one byte of their low nibbles
    (pixel 0 in bits 3..0). Raises `FrameCorrupt` when a row is shorter than the pixels need,
    or an unpacked value does not fit ``bit_depth`` (the data is not aligned as assumed).
    """
    rows = np.asarray(buffer)
    if rows.dtype != np.uint8 or rows.ndim != 2:
        raise FrameCorrupt(
            f"raw buffer must be (H, stride) uint8, got {rows.dtype} {rows.shape}: check the "
            "stream's format and stride"
        )
    h, stride = rows.shape
    if packed:
        need = packed_row_bytes(width_px, bit_depth)
    else:
        need = width_px * (1 if bit_depth == 8 else 2)
    if stride < need:
        raise FrameCorrupt(
            f"raw rows are {stride} bytes but {width_px} px of {bit_depth}-bit "
            f"{'packed' if packed else 'unpacked'} data need {need}: the stream's format or "
            "size does not match the buffer"
        )
    data = rows[:, :need]
    if bit_depth == 8:
        return data.astype(np.uint16)
    if not packed:
        values = np.ascontiguousarray(data).view("<u2").reshape(h, width_px).astype(np.uint16)
        top = int(values.max(initial=0))
        if top >> bit_depth:
            raise FrameCorrupt(
                f"unpacked {bit_depth}-bit raw data holds {top} (> {2**bit_depth - 1}): the "
                "sensor data is not LSB-aligned as libcamera documents; check raw_format"
            )
        return values
    if bit_depth == 10:
        groups = data.reshape(h, -1, 5).astype(np.uint16)
        low = groups[:, :, 4]
        out = np.empty((h, groups.shape[1], 4), dtype=np.uint16)
        for i in range(4):
            out[:, :, i] = (groups[:, :, i] << 2) | ((low >> (2 * i)) & 0x3)
        return out.reshape(h, -1)[:, :width_px]
    groups = data.reshape(h, -1, 3).astype(np.uint16)
    low = groups[:, :, 2]
    out = np.empty((h, groups.shape[1], 2), dtype=np.uint16)
    out[:, :, 0] = (groups[:, :, 0] << 4) | (low & 0xF)
    out[:, :, 1] = (groups[:, :, 1] << 4) | (low >> 4)
    return out.reshape(h, -1)[:, :width_px]


def replicate_to_16_bits(values: NDArray[np.integer], bit_depth: int) -> NDArray[np.uint16]:
    """n-bit values (8 <= n <= 16) onto the 16-bit scale by bit replication: the value shifted
    to the top and its high bits repeated below, so 0 -> 0 and 2**n - 1 -> 65535 exactly and
    the map is monotonic (a plain shift would clip at 65536 - 2**(16-n), and multiplying by
    65535 / (2**n - 1) is not an integer for n = 10, 12)."""
    if not 8 <= bit_depth <= 16:
        raise ValueError(f"bit_depth must be 8..16, got {bit_depth}")
    v = np.asarray(values).astype(np.uint32)
    if bit_depth == 16:
        return v.astype(np.uint16)
    shift = 16 - bit_depth
    out = v << shift
    filled = bit_depth
    while filled < 16:
        out |= v << shift >> filled
        filled += bit_depth
    return (out & 0xFFFF).astype(np.uint16)


def mid_exposure_boottime_ns(
    sensor_timestamp_ns: int,
    *,
    exposure_s: float,
    readout_s: float = 0.0,
    timestamp_is: Literal["readout_start", "exposure_start"] = "readout_start",
) -> int:
    """The middle of the centre row's exposure on the sensor timestamp's clock (ns).

    ``readout_start``: the timestamp is when row 0 starts being read out (its exposure ends);
    ``exposure_start``: when row 0 starts exposing. ``readout_s`` is the rolling shutter's
    row-0-to-last-row delay (0 for a global shutter); the centre row lags row 0 by half of it."""
    half_exposure_ns = round(exposure_s * 0.5e9)
    half_readout_ns = round(readout_s * 0.5e9)
    if timestamp_is == "readout_start":
        return sensor_timestamp_ns - half_exposure_ns + half_readout_ns
    return sensor_timestamp_ns + half_exposure_ns + half_readout_ns


def measure_clock_offset_ns(
    read_clock_ns: Callable[[], int],
    read_utc_ns: Callable[[], int],
    *,
    samples: int = 5,
) -> int:
    """``UTC - clock`` in ns: each sample reads the clock, UTC, the clock again, and the sample
    with the tightest bracket gives UTC minus the bracket's midpoint (an error of at most half
    that bracket, a few us on a Pi)."""
    best_width: int | None = None
    best_offset = 0
    for _ in range(max(1, samples)):
        c0 = read_clock_ns()
        u = read_utc_ns()
        c1 = read_clock_ns()
        width = c1 - c0
        if best_width is None or width < best_width:
            best_width = width
            best_offset = u - (c0 + c1) // 2
    return best_offset


def settings_applied(
    metadata: Mapping[str, Any],
    *,
    exposure_s: float,
    gain: float,
    exposure_tolerance_s: float,
    gain_tolerance: float,
) -> bool:
    """Whether a frame's metadata shows the requested exposure (``ExposureTime`` us) and
    ``AnalogueGain`` within tolerance (the sensor quantises exposure to whole lines and gain to
    register steps; new controls reach the sensor a few frames after they are set)."""
    try:
        got_exposure_s = float(metadata["ExposureTime"]) * 1e-6
        got_gain = float(metadata["AnalogueGain"])
    except (KeyError, TypeError, ValueError):
        return False
    return abs(got_exposure_s - exposure_s) <= exposure_tolerance_s and abs(
        got_gain - gain
    ) <= gain_tolerance * max(gain, 1.0)


def _boottime_ns() -> int:
    return time.clock_gettime_ns(time.CLOCK_BOOTTIME)


# --------------------------------------------------------------------------- the backend


@dataclass(frozen=True)
class Picamera2CameraOptions:
    """``camera_num``: libcamera's index (``rpicam-hello --list-cameras``). ``raw_format``: an
    unpacked raw format (``'SRGGB12'``, ``'R10'``); None picks the sensor mode with the most bits
    and then the most pixels, unpacked. ``size_px``: (W, H) of the raw stream; None takes that
    mode's size. ``main_size_px``: the ISP output picamera2 always produces beside raw (kept
    small: we do not use it). ``readout_s``: rolling-shutter readout of the mode (s) for the
    centre-row timestamp, 0 for global shutter. ``sensor_timestamp_is``: see the module doc.
    ``frame_overhead_s``: frame duration beyond the exposure (blanking), ``min_frame_duration_s``
    the shortest frame we ask for. Settling: up to ``settle_frames_max`` frames are read until
    the metadata shows the requested exposure within ``max(exposure_tolerance_s, rel * t)`` and
    gain within ``gain_tolerance`` (relative). ``timeout_s``: extra wait per frame beyond its
    duration."""

    camera_num: int = 0
    raw_format: str | None = None
    size_px: tuple[int, int] | None = None
    main_size_px: tuple[int, int] = (640, 480)
    readout_s: float = 0.0
    sensor_timestamp_is: Literal["readout_start", "exposure_start"] = "readout_start"
    frame_overhead_s: float = 0.005
    min_frame_duration_s: float = 1.0 / 30.0
    settle_frames_max: int = 8
    exposure_tolerance_s: float = 100e-6
    exposure_tolerance_rel: float = 0.02
    gain_tolerance: float = 0.05
    timeout_s: float = 2.0


def choose_sensor_mode(
    modes: list[Mapping[str, Any]], *, raw_format: str | None, size_px: tuple[int, int] | None
) -> tuple[str, tuple[int, int], RawFormat]:
    """The (unpacked format, size, parsed format) to configure from picamera2's ``sensor_modes``
    (dicts with ``format``, ``unpacked``, ``bit_depth``, ``size``). An explicit ``raw_format``
    and ``size_px`` win; otherwise the deepest mode, then the largest. Raises `HalError` when
    nothing fits, listing the modes."""
    if raw_format is not None:
        fmt = parse_raw_format(raw_format)
        if fmt.packed:
            raise HalError(
                f"raw_format {raw_format!r} is packed; ask for the unpacked name "
                f"({raw_format.split('_')[0]!r}): picamera2 unpacks for us"
            )
        if size_px is None:
            sized = [m for m in modes if int(m.get("bit_depth", 0)) == fmt.bit_depth]
            if not sized:
                raise HalError(f"no {fmt.bit_depth}-bit sensor mode; modes: {modes}")
            size_px = tuple(max(sized, key=lambda m: m["size"][0] * m["size"][1])["size"])
        return raw_format, (int(size_px[0]), int(size_px[1])), fmt
    candidates = [m for m in modes if "unpacked" in m and "size" in m]
    if not candidates:
        raise HalError(f"the camera lists no raw sensor modes: {modes}")
    best = max(candidates, key=lambda m: (int(m.get("bit_depth", 0)), m["size"][0] * m["size"][1]))
    name = str(best["unpacked"])
    size = tuple(size_px) if size_px is not None else tuple(best["size"])
    return name, (int(size[0]), int(size[1])), parse_raw_format(name)


class Picamera2Camera:
    """A `Camera` on a Raspberry Pi CSI camera: raw frames, manual exposure and analogue gain,
    auto exposure / white balance off. ``picamera2_module``: injected stand-in for tests (the
    real module is imported here, lazily, otherwise). Untested on hardware: see the module doc.
    """

    def __init__(
        self,
        options: Picamera2CameraOptions | None = None,
        *,
        picamera2_module: Any = None,
        read_boottime_ns: Callable[[], int] = _boottime_ns,
        read_utc_ns: Callable[[], int] = time.time_ns,
    ) -> None:
        self.options = o = options or Picamera2CameraOptions()
        self._read_boottime_ns = read_boottime_ns
        self._read_utc_ns = read_utc_ns
        if picamera2_module is None:
            try:
                import picamera2

                picamera2_module = picamera2
            except ImportError as exc:
                raise DeviceNotFound(
                    f"camera picamera2:{o.camera_num}: the picamera2 library is missing "
                    f"({exc}); {_INSTALL_HINT}"
                ) from exc
        cls = picamera2_module.Picamera2
        cameras = list(cls.global_camera_info())
        if o.camera_num >= len(cameras):
            raise DeviceNotFound(
                f"camera picamera2:{o.camera_num}: libcamera sees {len(cameras)} camera(s) "
                f"{[c.get('Model') for c in cameras]}; check the CSI ribbon cable (contacts "
                "towards the board), the camera's dtoverlay in /boot/firmware/config.txt "
                "(e.g. dtoverlay=imx477,cam0 on a CM4 carrier) and `rpicam-hello --list-cameras`"
            )
        model = str(cameras[o.camera_num].get("Model", "unknown"))
        self.name = f"picamera2:{o.camera_num}:{model}"
        try:
            self._cam = cls(o.camera_num)
        except (RuntimeError, IndexError, OSError) as exc:
            raise DeviceNotFound(
                f"camera {self.name}: libcamera could not open it ({exc}); is another process "
                "(rpicam-*, a second horizon-nav) holding it?"
            ) from exc
        try:
            fmt_name, size, self._format = choose_sensor_mode(
                list(self._cam.sensor_modes), raw_format=o.raw_format, size_px=o.size_px
            )
            config = self._cam.create_still_configuration(
                main={"size": tuple(o.main_size_px)},
                raw={"format": fmt_name, "size": size},
                buffer_count=2,
                queue=False,
                controls={"AeEnable": False, "AwbEnable": False},
            )
            self._cam.configure(config)
            raw_cfg = self._cam.camera_configuration()["raw"]
            self._raw_format_name = str(raw_cfg["format"])
            self._format = parse_raw_format(self._raw_format_name)
            self._width_px = int(raw_cfg["size"][0])
            self._cam.start()
        except Exception:
            self._cam.close()
            raise
        self._closed = False
        log.info(
            "%s: raw %s %dx%d (%d-bit)",
            self.name,
            self._raw_format_name,
            self._width_px,
            int(raw_cfg["size"][1]),
            self._format.bit_depth,
        )

    def capture(self, *, exposure_s: float, gain: float) -> Frame:
        """One raw frame exposed with these settings (the first frame that starts after the
        call and whose metadata shows them), scaled to 16 bits; ``t_ns`` the middle of the
        centre row's exposure, UTC."""
        if self._closed:
            raise HalError(f"camera {self.name} is closed")
        if not (exposure_s > 0 and gain > 0):
            raise ValueError(f"exposure_s and gain must be > 0, got {exposure_s}, {gain}")
        o = self.options
        exposure_us = max(1, round(exposure_s * 1e6))
        frame_us = round(max(o.min_frame_duration_s, exposure_s + o.frame_overhead_s) * 1e6)
        self._cam.set_controls(
            {
                "AeEnable": False,
                "AwbEnable": False,
                "ExposureTime": exposure_us,
                "AnalogueGain": float(gain),
                "FrameDurationLimits": (frame_us, frame_us),
            }
        )
        t_set_boot_ns = self._read_boottime_ns()
        tol_s = max(o.exposure_tolerance_s, o.exposure_tolerance_rel * exposure_s)
        last_md: Mapping[str, Any] = {}
        for _ in range(o.settle_frames_max):
            job = self._cam.capture_request(wait=False)
            try:
                request = job.get_result(timeout=frame_us * 1e-6 + o.timeout_s)
            except TimeoutError as exc:
                raise DeviceTimeout(
                    f"camera {self.name}: no frame within {frame_us * 1e-6 + o.timeout_s:.1f} s; "
                    "check the ribbon cable and `dmesg` for unicam/CSI errors"
                ) from exc
            try:
                md = request.get_metadata()
                last_md = md
                if not (
                    self._exposure_start_boottime_ns(md) >= t_set_boot_ns
                    and settings_applied(
                        md,
                        exposure_s=exposure_s,
                        gain=gain,
                        exposure_tolerance_s=tol_s,
                        gain_tolerance=o.gain_tolerance,
                    )
                ):
                    continue
                raw = request.make_array("raw")
            finally:
                request.release()
            return self._frame(raw, md)
        raise HalError(
            f"camera {self.name}: after {o.settle_frames_max} frames the sensor reports "
            f"ExposureTime {last_md.get('ExposureTime')} us, AnalogueGain "
            f"{last_md.get('AnalogueGain')} instead of {exposure_us} us, {gain}; check the "
            "sensor mode's exposure_limits (picamera2 `sensor_modes`) and the gain range"
        )

    def _exposure_start_boottime_ns(self, md: Mapping[str, Any]) -> int:
        """When the frame's first row started exposing (boot clock, ns); -1 without metadata
        (never after the request, so the frame is skipped)."""
        try:
            ts = int(md["SensorTimestamp"])
            exposure_s = float(md["ExposureTime"]) * 1e-6
        except (KeyError, TypeError, ValueError):
            return -1
        if self.options.sensor_timestamp_is == "readout_start":
            return ts - round(exposure_s * 1e9)
        return ts

    def _frame(self, raw: NDArray[np.uint8], md: Mapping[str, Any]) -> Frame:
        o = self.options
        values = unpack_raw(
            raw,
            width_px=self._width_px,
            bit_depth=self._format.bit_depth,
            packed=self._format.packed,
        )
        exposure_s = float(md["ExposureTime"]) * 1e-6
        t_boot = mid_exposure_boottime_ns(
            int(md["SensorTimestamp"]),
            exposure_s=exposure_s,
            readout_s=o.readout_s,
            timestamp_is=o.sensor_timestamp_is,
        )
        offset = measure_clock_offset_ns(self._read_boottime_ns, self._read_utc_ns)
        meta: dict[str, Any] = {
            "backend": "picamera2",
            "raw_format": self._raw_format_name,
            "bit_depth": self._format.bit_depth,
            "bayer_order": self._format.bayer_order,
            "sensor_timestamp_ns": int(md["SensorTimestamp"]),
            "utc_minus_boottime_ns": offset,
        }
        for key, name in (
            ("SensorTemperature", "sensor_temperature_c"),
            ("DigitalGain", "digital_gain"),
            ("FrameDuration", "frame_duration_us"),
        ):
            if key in md:
                meta[name] = md[key]
        return Frame(
            image=replicate_to_16_bits(values, self._format.bit_depth),
            t_ns=t_boot + offset,
            exposure_s=exposure_s,
            gain=float(md["AnalogueGain"]),
            saturated_dn=65535,
            metadata=meta,
        )

    def close(self) -> None:
        if self._closed:
            return
        self._closed = True
        try:
            self._cam.stop()
        finally:
            self._cam.close()
