"""Camera backends at the interface: the pure raw/timestamp conversions (against encodings built
here from the MIPI CSI-2 and libcamera definitions), the picamera2 and V4L2 backends against
stand-ins of their libraries, and the real OpenCV / depthai for missing devices."""

from __future__ import annotations

import datetime as dt
from pathlib import Path
from typing import Any, ClassVar

import cv2
import numpy as np
import pytest

from horizon_nav.appliance.hal.base import (
    Camera,
    DeviceNotFound,
    DeviceTimeout,
    FrameCorrupt,
    HalError,
)
from horizon_nav.appliance.hal.camera_depthai import (
    DepthaiCamera,
    DepthaiCameraOptions,
    frame_settings_match,
    imgframe_to_uint16,
    timedelta_ns,
)
from horizon_nav.appliance.hal.camera_picamera2 import (
    Picamera2Camera,
    Picamera2CameraOptions,
    choose_sensor_mode,
    measure_clock_offset_ns,
    mid_exposure_boottime_ns,
    parse_raw_format,
    replicate_to_16_bits,
    settings_applied,
    unpack_raw,
)
from horizon_nav.appliance.hal.camera_v4l2 import (
    V4l2Camera,
    V4l2CameraOptions,
    buffer_timestamp_mono_ns,
    fourcc_code,
    fourcc_name,
    to_uint16_image,
)

SEED = 20240611


# --------------------------------------------------------------------------- encodings


def pack_csi2_row(row: list[int], bits: int) -> bytes:
    """One row in MIPI CSI-2 RAW10 / RAW12 packing, written from the spec: RAW10 = 4 bytes of
    the pixels' 8 MSBs, then a byte of their 2 LSBs (pixel 0 in bits 1..0); RAW12 = 2 MSB bytes,
    then a byte of their 4 LSBs (pixel 0 in bits 3..0). A short last group is zero-padded."""
    out = bytearray()
    group = 4 if bits == 10 else 2
    for i in range(0, len(row), group):
        px = list(row[i : i + group]) + [0] * (group - len(row[i : i + group]))
        out += bytes(p >> (bits - 8) for p in px)
        low_bits = bits - 8
        out.append(sum((p & ((1 << low_bits) - 1)) << (low_bits * k) for k, p in enumerate(px)))
    return bytes(out)


def rows_with_stride(rows: list[bytes], stride: int) -> np.ndarray:
    buf = np.zeros((len(rows), stride), dtype=np.uint8)
    for i, r in enumerate(rows):
        buf[i, : len(r)] = np.frombuffer(r, dtype=np.uint8)
        buf[i, len(r) :] = 0xA5  # padding must be ignored
    return buf


# --------------------------------------------------------------------------- raw formats


def test_raw_format_names() -> None:
    f = parse_raw_format("SRGGB12_CSI2P")
    assert (f.bit_depth, f.packed, f.mono, f.bayer_order) == (12, True, False, "RGGB")
    f = parse_raw_format("R10")
    assert (f.bit_depth, f.packed, f.mono) == (10, False, True)
    assert parse_raw_format("SBGGR16").bit_depth == 16
    with pytest.raises(ValueError, match="compressed"):
        parse_raw_format("RGGB16_PISP_COMP1")
    with pytest.raises(ValueError, match="not a raw"):
        parse_raw_format("XBGR8888")


@pytest.mark.parametrize(("bits", "width"), [(10, 12), (10, 13), (12, 10), (12, 7)])
def test_unpack_csi2_packed_matches_spec_encoding(bits: int, width: int) -> None:
    rng = np.random.default_rng(SEED)
    values = rng.integers(0, 2**bits, size=(3, width))
    values[0, 0], values[0, 1] = 2**bits - 1, 0  # full scale and zero survive
    rows = [pack_csi2_row(list(map(int, r)), bits) for r in values]
    stride = len(rows[0]) + 7  # padding on the right, as the ISP aligns rows
    got = unpack_raw(rows_with_stride(rows, stride), width_px=width, bit_depth=bits, packed=True)
    assert got.dtype == np.uint16
    np.testing.assert_array_equal(got, values, err_msg=f"seed {SEED}")


def test_unpack_unpacked_little_endian_and_checks() -> None:
    values = np.array([[0, 1, 4095, 2048], [17, 300, 4000, 5]], dtype=np.uint16)
    rows = [r.astype("<u2").tobytes() for r in values]
    got = unpack_raw(rows_with_stride(rows, 12), width_px=4, bit_depth=12, packed=False)
    np.testing.assert_array_equal(got, values)
    # A value above 12 bits means the data is not LSB-aligned as assumed: refuse, don't clip.
    bad = [np.array([4096, 0, 0, 0], dtype="<u2").tobytes()]
    with pytest.raises(FrameCorrupt, match="LSB-aligned"):
        unpack_raw(rows_with_stride(bad, 8), width_px=4, bit_depth=12, packed=False)
    with pytest.raises(FrameCorrupt, match="need"):
        unpack_raw(np.zeros((2, 7), np.uint8), width_px=4, bit_depth=12, packed=False)


@pytest.mark.parametrize("bits", [8, 10, 12, 14])
def test_replicate_to_16_bits_spans_the_full_scale(bits: int) -> None:
    v = np.arange(2**bits)
    r = replicate_to_16_bits(v, bits).astype(np.int64)
    assert r[0] == 0 and r[-1] == 65535
    assert np.all(np.diff(r) > 0)  # strictly monotonic: no two DN collapse
    ideal = v * 65535 / (2**bits - 1)
    assert np.max(np.abs(r - ideal)) < 1.0 + 1e-9  # within one 16-bit step of exact scaling
    np.testing.assert_array_equal(replicate_to_16_bits(v[:5], 16), v[:5])


def test_mid_exposure_from_sensor_timestamp() -> None:
    ts = 1_000_000_000
    # Timestamp at the start of readout: exposure ended there; the centre row lags by half the
    # readout.
    assert mid_exposure_boottime_ns(ts, exposure_s=0.2) == ts - 100_000_000
    assert (
        mid_exposure_boottime_ns(ts, exposure_s=0.2, readout_s=0.03)
        == ts - 100_000_000 + 15_000_000
    )
    assert (
        mid_exposure_boottime_ns(ts, exposure_s=0.2, timestamp_is="exposure_start")
        == ts + 100_000_000
    )


def test_clock_offset_uses_the_tightest_bracket() -> None:
    """A clock whose reads are 3 us apart except one tight pair; UTC = clock + offset at the
    instant UTC is read. The estimate is within half the tightest bracket."""
    offset = 1_700_000_000_000_000_000
    steps = iter([3000, 3000, 3000, 3000, 200, 200, 3000, 3000, 3000, 3000] * 2)
    t = [5_000_000_000]

    def clock() -> int:
        t[0] += next(steps)
        return t[0]

    def utc() -> int:
        t[0] += next(steps)
        return t[0] + offset

    est = measure_clock_offset_ns(clock, utc, samples=5)
    assert abs(est - offset) <= 200


def test_settings_applied_tolerances() -> None:
    md = {"ExposureTime": 199_980, "AnalogueGain": 4.02}
    kw = {"exposure_tolerance_s": 100e-6, "gain_tolerance": 0.05}
    assert settings_applied(md, exposure_s=0.2, gain=4.0, **kw)
    assert not settings_applied(md, exposure_s=0.01, gain=4.0, **kw)
    assert not settings_applied(md, exposure_s=0.2, gain=1.0, **kw)
    assert not settings_applied({}, exposure_s=0.2, gain=4.0, **kw)


def test_choose_sensor_mode() -> None:
    modes = [
        {"format": "SRGGB10_CSI2P", "unpacked": "SRGGB10", "bit_depth": 10, "size": (1332, 990)},
        {"format": "SRGGB12_CSI2P", "unpacked": "SRGGB12", "bit_depth": 12, "size": (2028, 1080)},
        {"format": "SRGGB12_CSI2P", "unpacked": "SRGGB12", "bit_depth": 12, "size": (4056, 3040)},
    ]
    name, size, fmt = choose_sensor_mode(modes, raw_format=None, size_px=None)
    assert (name, size, fmt.bit_depth) == ("SRGGB12", (4056, 3040), 12)
    name, size, _ = choose_sensor_mode(modes, raw_format="SRGGB10", size_px=None)
    assert (name, size) == ("SRGGB10", (1332, 990))
    with pytest.raises(HalError, match="unpacked"):
        choose_sensor_mode(modes, raw_format="SRGGB12_CSI2P", size_px=None)


# --------------------------------------------------------------------------- picamera2


def test_picamera2_missing_library_is_device_not_found() -> None:
    """picamera2 is not installed here (and must not be): opening says so and how to get it."""
    with pytest.raises(DeviceNotFound, match=r"picamera2.*apt install python3-picamera2"):
        Picamera2Camera()


class FakeRequest:
    def __init__(self, cam: FakePicamera2, md: dict[str, Any], raw: np.ndarray) -> None:
        self.cam, self.md, self.raw = cam, md, raw

    def get_metadata(self) -> dict[str, Any]:
        return dict(self.md)

    def make_array(self, name: str) -> np.ndarray:
        assert name == "raw"
        return self.raw.copy()

    def release(self) -> None:
        self.cam.outstanding -= 1


class FakeJob:
    def __init__(self, request: FakeRequest) -> None:
        self.request = request

    def get_result(self, timeout: float) -> FakeRequest:
        assert timeout > 0
        return self.request


class FakePicamera2:
    """Stands in for picamera2.Picamera2 as documented: controls reach the sensor
    ``latency`` frames after `set_controls`; frames come every ``period_ns`` on a boot clock
    shared with the test; raw rows are unpacked 12-bit, stride padded."""

    cameras: ClassVar[list[dict[str, Any]]] = [{"Model": "imx477", "Num": 0}]
    width, height, stride = 6, 4, 16

    def __init__(self, num: int) -> None:
        self.num = num
        self.boot_ns = 10_000_000_000
        self.period_ns = 100_000_000
        self.latency = 2
        self.applied = {"ExposureTime": 10_000, "AnalogueGain": 1.0}
        self.queued: list[tuple[int, dict[str, Any]]] = []
        self.outstanding = 0
        self.started = self.closed = False
        self.sensor_modes = [
            {"format": "SRGGB12_CSI2P", "unpacked": "SRGGB12", "bit_depth": 12, "size": (6, 4)}
        ]
        self.pixels = (np.arange(24).reshape(4, 6) * 170).astype(np.uint16)  # up to 3910

    @classmethod
    def global_camera_info(cls) -> list[dict[str, Any]]:
        return cls.cameras

    def create_still_configuration(self, **kw: Any) -> dict[str, Any]:
        return kw

    def configure(self, config: dict[str, Any]) -> None:
        assert config["raw"] == {"format": "SRGGB12", "size": (6, 4)}
        self.config = config

    def camera_configuration(self) -> dict[str, Any]:
        return {"raw": {"format": "SRGGB12", "size": (6, 4), "stride": self.stride}}

    def start(self) -> None:
        self.started = True

    def set_controls(self, controls: dict[str, Any]) -> None:
        assert controls["AeEnable"] is False
        self.queued.append((self.latency, controls))

    def capture_request(self, wait: bool) -> FakeJob:
        assert wait is False
        self.boot_ns += self.period_ns
        self.queued = [(n - 1, c) for n, c in self.queued]
        for n, c in self.queued:
            if n <= 0:
                self.applied = {k: c[k] for k in ("ExposureTime", "AnalogueGain")}
        self.queued = [(n, c) for n, c in self.queued if n > 0]
        md = {"SensorTimestamp": self.boot_ns, "SensorTemperature": 31.0, **self.applied}
        raw = np.zeros((self.height, self.stride), dtype=np.uint8)
        raw[:, : 2 * self.width] = self.pixels.astype("<u2").view(np.uint8).reshape(self.height, -1)
        self.outstanding += 1
        return FakeJob(FakeRequest(self, md, raw))

    def stop(self) -> None:
        self.started = False

    def close(self) -> None:
        self.closed = True


def test_picamera2_capture_waits_for_settings_and_stamps_utc() -> None:
    fake: dict[str, FakePicamera2] = {}

    class Module:
        class Picamera2(FakePicamera2):
            def __init__(self, num: int) -> None:
                super().__init__(num)
                fake["cam"] = self

    offset = 1_700_000_000_000_000_000

    def boot() -> int:
        return fake["cam"].boot_ns if "cam" in fake else 0

    cam = Picamera2Camera(
        Picamera2CameraOptions(readout_s=0.0),
        picamera2_module=Module,
        read_boottime_ns=boot,
        read_utc_ns=lambda: boot() + offset,
    )
    assert isinstance(cam, Camera)
    assert cam.name == "picamera2:0:imx477"
    frame = cam.capture(exposure_s=0.05, gain=4.0)
    f = fake["cam"]
    assert frame.exposure_s == pytest.approx(0.05) and frame.gain == pytest.approx(4.0)
    # The frame is the first one with the new settings; its timestamp is its readout start, so
    # mid-exposure is 25 ms earlier, on UTC.
    assert frame.t_ns == f.boot_ns - 25_000_000 + offset
    np.testing.assert_array_equal(frame.image, replicate_to_16_bits(f.pixels, 12))
    assert frame.metadata["bit_depth"] == 12 and frame.metadata["sensor_temperature_c"] == 31.0
    assert f.outstanding == 0, "every request goes back to the camera"
    cam.close()
    assert f.closed and not f.started


def test_picamera2_no_camera_and_settings_never_applied() -> None:
    class Empty:
        class Picamera2(FakePicamera2):
            cameras: ClassVar[list[dict[str, Any]]] = []

    with pytest.raises(DeviceNotFound, match="ribbon cable"):
        Picamera2Camera(picamera2_module=Empty)

    class Stuck:
        class Picamera2(FakePicamera2):
            def set_controls(self, controls: dict[str, Any]) -> None:
                pass  # the sensor keeps its old exposure

    cam = Picamera2Camera(
        Picamera2CameraOptions(settle_frames_max=3),
        picamera2_module=Stuck,
        read_boottime_ns=lambda: 0,
    )
    with pytest.raises(HalError, match="exposure_limits"):
        cam.capture(exposure_s=0.05, gain=2.0)
    cam.close()


# --------------------------------------------------------------------------- V4L2


class FakeClock:
    def __init__(self, t_ns: int = 50_000_000_000) -> None:
        self.t_ns = t_ns

    def monotonic_ns(self) -> int:
        return self.t_ns

    def utc_ns(self) -> int:
        return self.t_ns + 1_700_000_000_000_000_000


class FakeVideoCapture:
    """Stands in for cv2.VideoCapture on a V4L2 device: a set of pixel formats, controls that
    take effect ``latency`` frames after they are set, ``stale`` frames already queued when
    `read` is first called, frames of ``max(exposure, 1/30 s)`` stamped (POS_MSEC) when they
    end on the shared monotonic clock. Each image is filled with the exposure steps it was
    taken with, so the test can tell which frame it got."""

    def __init__(
        self,
        clock: FakeClock,
        *,
        formats: tuple[str, ...] = ("YUYV", "Y16 "),
        stale: int = 2,
        latency: int = 1,
        stamps: bool = True,
        has_gain: bool = True,
    ) -> None:
        self.clock, self.formats, self.latency = clock, formats, latency
        self.stamps, self.has_gain = stamps, has_gain
        self.props: dict[int, float] = {
            cv2.CAP_PROP_FOURCC: float(fourcc_code(formats[0])),
            cv2.CAP_PROP_FRAME_WIDTH: 4.0,
            cv2.CAP_PROP_FRAME_HEIGHT: 3.0,
            cv2.CAP_PROP_CONVERT_RGB: 1.0,
            cv2.CAP_PROP_EXPOSURE: 100.0,
            cv2.CAP_PROP_GAIN: 0.0,
            cv2.CAP_PROP_AUTO_EXPOSURE: 3.0,
        }
        self.effective_exposure = 100.0
        self.pending: list[tuple[int, float]] = []
        self.stale = [(clock.t_ns - (stale - i) * 33_000_000, 100.0) for i in range(stale)]
        self.released = False
        self.last_end_ns = 0
        self.sensor_end_ns = 0

    def isOpened(self) -> bool:
        return True

    def set(self, prop: int, value: float) -> bool:
        if prop == cv2.CAP_PROP_FOURCC:
            name = fourcc_name(value)
            if name in self.formats:
                self.props[prop] = value
            return True
        if prop == cv2.CAP_PROP_GAIN and not self.has_gain:
            return False
        if prop == cv2.CAP_PROP_EXPOSURE:
            self.pending.append((self.latency, value))
        self.props[prop] = value
        return True

    def get(self, prop: int) -> float:
        if prop == cv2.CAP_PROP_POS_MSEC:
            return self.last_end_ns / 1e6 if self.stamps else 0.0
        if prop == cv2.CAP_PROP_GAIN and not self.has_gain:
            return -1.0
        return self.props.get(prop, -1.0)

    def read(self) -> tuple[bool, np.ndarray]:
        if self.stale:
            end_ns, exposure = self.stale.pop(0)
        else:
            self.pending = [(n - 1, v) for n, v in self.pending]
            for n, v in self.pending:
                if n < 0:
                    self.effective_exposure = v
            self.pending = [(n, v) for n, v in self.pending if n >= 0]
            exposure = self.effective_exposure
            duration = max(round(exposure * 100e-6 * 1e9), 33_000_000)
            # The sensor streams back to back; a read waits for the next frame to end.
            self.sensor_end_ns = max(self.sensor_end_ns, self.clock.t_ns - 33_000_000)
            self.sensor_end_ns += duration
            end_ns = self.sensor_end_ns
        self.clock.t_ns = max(self.clock.t_ns, end_ns + 1_000_000)  # USB transfer and decode
        self.last_end_ns = end_ns
        fmt = fourcc_name(self.props[cv2.CAP_PROP_FOURCC])
        if fmt == "Y16 ":
            img = np.full((3, 4), int(exposure) * 10, dtype=np.uint16)
        elif fmt == "GREY":
            img = np.full((3, 4), min(255, int(exposure)), dtype=np.uint8)
        else:
            img = np.zeros((3, 4, 3), dtype=np.uint8)
            img[..., 1] = min(255, int(exposure))  # green only: luma = 0.587 g
        return True, img

    def release(self) -> None:
        self.released = True


@pytest.fixture
def fake_device(tmp_path: Path) -> str:
    dev = tmp_path / "video0"
    dev.touch()
    return str(dev)


def make_v4l2(device: str, clock: FakeClock, cap: FakeVideoCapture, **kw: Any) -> V4l2Camera:
    return V4l2Camera(
        V4l2CameraOptions(device=device, **kw),
        video_capture_factory=lambda dev, api: cap,
        monotonic_ns=clock.monotonic_ns,
        utc_ns=clock.utc_ns,
    )


def test_v4l2_y16_fresh_frame_with_requested_exposure(fake_device: str) -> None:
    clock = FakeClock()
    cap = FakeVideoCapture(clock, stale=2, latency=1)
    cam = make_v4l2(fake_device, clock, cap, settle_frames=1)
    assert isinstance(cam, Camera)
    assert fourcc_name(cap.props[cv2.CAP_PROP_FOURCC]) == "Y16 "
    assert cap.props[cv2.CAP_PROP_CONVERT_RGB] == 0.0
    t_call = clock.t_ns
    frame = cam.capture(exposure_s=0.2, gain=1.0)
    assert cap.props[cv2.CAP_PROP_AUTO_EXPOSURE] == 1.0  # V4L2_EXPOSURE_MANUAL
    assert cap.props[cv2.CAP_PROP_EXPOSURE] == 2000.0  # 0.2 s in 100 us units
    assert frame.exposure_s == pytest.approx(0.2)
    # Not a stale frame and not one taken before the exposure took effect:
    assert np.all(frame.image == 20000), frame.image
    assert frame.image.dtype == np.uint16 and frame.metadata["bit_depth"] == 16
    assert frame.metadata["timestamp_source"] == "v4l2"
    end_ns = cap.last_end_ns
    assert end_ns - 200_000_000 >= t_call
    assert frame.t_ns == end_ns - 100_000_000 + 1_700_000_000_000_000_000
    # Same settings again: no settling, but the frame already exposing when the call came
    # (it started 1 ms before, while the last one was being read) is not taken: the one after.
    frame2 = cam.capture(exposure_s=0.2, gain=1.0)
    assert frame2.t_ns == frame.t_ns + 2 * 200_000_000
    cam.close()
    assert cap.released


def test_v4l2_grey_and_bgr_fallbacks_scale_to_16_bits(fake_device: str) -> None:
    clock = FakeClock()
    cap = FakeVideoCapture(clock, formats=("YUYV", "GREY"), stale=0, latency=0)
    cam = make_v4l2(fake_device, clock, cap, settle_frames=0)
    frame = cam.capture(exposure_s=0.01, gain=1.0)  # 100 units -> 8-bit value 100
    assert frame.metadata["fourcc"] == "GREY" and frame.metadata["bit_depth"] == 8
    assert np.all(frame.image == 100 * 257)

    cap = FakeVideoCapture(clock, formats=("YUYV",), stale=0, latency=0)
    cam = make_v4l2(fake_device, clock, cap, settle_frames=0)
    assert cap.props[cv2.CAP_PROP_CONVERT_RGB] == 1.0
    frame = cam.capture(exposure_s=0.02, gain=1.0)  # green 200 -> luma round(0.587 * 200)
    assert frame.metadata["fourcc"] == "YUYV"
    assert np.all(frame.image == round(0.587 * 200) * 257)


def test_v4l2_gain_needs_a_mapping(fake_device: str) -> None:
    clock = FakeClock()
    cap = FakeVideoCapture(clock, stale=0)
    cam = make_v4l2(fake_device, clock, cap)
    with pytest.raises(HalError, match="gain_control_per_unit"):
        cam.capture(exposure_s=0.01, gain=4.0)
    cam = make_v4l2(fake_device, clock, cap, gain_control_at_unity=16.0, gain_control_per_unit=16.0)
    frame = cam.capture(exposure_s=0.01, gain=4.0)
    assert cap.props[cv2.CAP_PROP_GAIN] == 64.0 and frame.gain == pytest.approx(4.0)


def test_v4l2_host_timestamp_fallback(fake_device: str) -> None:
    clock = FakeClock()
    cap = FakeVideoCapture(clock, stale=0, stamps=False)
    cam = make_v4l2(fake_device, clock, cap, settle_frames=0)
    frame = cam.capture(exposure_s=0.05, gain=1.0)
    assert frame.metadata["timestamp_source"] == "host"
    # Host time when read returned (1 ms after the frame ended) minus half the exposure.
    host_ns = clock.t_ns
    assert frame.t_ns == host_ns - 25_000_000 + 1_700_000_000_000_000_000


def test_v4l2_read_failure_is_a_timeout(fake_device: str) -> None:
    clock = FakeClock()
    cap = FakeVideoCapture(clock, stale=0)
    cap.read = lambda: (False, None)  # type: ignore[method-assign]
    cam = make_v4l2(fake_device, clock, cap)
    with pytest.raises(DeviceTimeout, match="USB cable"):
        cam.capture(exposure_s=0.01, gain=1.0)


def test_v4l2_missing_device_is_device_not_found(tmp_path: Path) -> None:
    with pytest.raises(DeviceNotFound, match=r"/dev/video99 does not exist.*v4l2-ctl"):
        V4l2Camera(V4l2CameraOptions(device="/dev/video99"))
    # A path that exists but is no video device: the real OpenCV V4L2 backend fails to open it.
    not_a_camera = tmp_path / "video7"
    not_a_camera.write_bytes(b"")
    with pytest.raises(DeviceNotFound, match="cannot open"):
        V4l2Camera(V4l2CameraOptions(device=str(not_a_camera)))


def test_v4l2_frame_conversion_and_timestamps() -> None:
    y10 = np.array([[0, 1023], [512, 7]], dtype=np.uint16)
    got = to_uint16_image(y10, bit_depth=10, width_px=2, height_px=2)
    np.testing.assert_array_equal(got, replicate_to_16_bits(y10, 10))
    with pytest.raises(FrameCorrupt, match="y16_bit_depth"):
        to_uint16_image(y10 * 4, bit_depth=10, width_px=2, height_px=2)
    flat = y10.astype("<u2").view(np.uint8).reshape(1, -1)  # an unconverted buffer, one row
    np.testing.assert_array_equal(to_uint16_image(flat, bit_depth=10, width_px=2, height_px=2), got)
    with pytest.raises(FrameCorrupt):
        to_uint16_image(np.zeros((2, 2, 2), np.uint8), bit_depth=8, width_px=2, height_px=2)
    host = 100_000_000_000
    assert buffer_timestamp_mono_ns(99_990.5, host_mono_ns=host, max_age_s=5) == 99_990_500_000
    assert buffer_timestamp_mono_ns(0.0, host_mono_ns=host, max_age_s=5) is None
    assert buffer_timestamp_mono_ns(200_000.0, host_mono_ns=host, max_age_s=5) is None  # future
    assert buffer_timestamp_mono_ns(1.7e12, host_mono_ns=host, max_age_s=5) is None  # realtime
    assert fourcc_name(fourcc_code("Y16 ")) == "Y16 " and fourcc_name(0) == ""


# --------------------------------------------------------------------------- depthai


def make_imgframe(type_name: str, data: np.ndarray, width: int, height: int, stride: int) -> Any:
    dai = pytest.importorskip("depthai")
    f = dai.ImgFrame()
    f.setType(getattr(dai.ImgFrame.Type, type_name))
    f.setWidth(width)
    f.setHeight(height)
    f.setStride(stride)
    f.setData(np.ascontiguousarray(data, dtype=np.uint8).reshape(-1))
    return f


def convert(f: Any) -> tuple[np.ndarray, int]:
    return imgframe_to_uint16(
        f.getType().name,
        np.asarray(f.getData(), dtype=np.uint8),
        width_px=f.getWidth(),
        height_px=f.getHeight(),
        stride=f.getStride(),
    )


def test_depthai_raw10_packed_and_unpacked_imgframes() -> None:
    rng = np.random.default_rng(SEED)
    values = rng.integers(0, 1024, size=(3, 8))
    packed = [pack_csi2_row(list(map(int, r)), 10) for r in values]
    f = make_imgframe("RAW10", rows_with_stride(packed, 10), 8, 3, 10)
    image, depth = convert(f)
    assert depth == 10
    np.testing.assert_array_equal(image, replicate_to_16_bits(values, 10), err_msg=f"seed {SEED}")
    words = values.astype("<u2").view(np.uint8)
    f = make_imgframe("RAW10", words, 8, 3, 16)
    image, depth = convert(f)
    np.testing.assert_array_equal(image, replicate_to_16_bits(values, 10))


def test_depthai_nv12_keeps_the_y_plane_and_rejects_bad_frames() -> None:
    y = np.arange(24, dtype=np.uint8).reshape(4, 6) * 10
    nv12 = np.concatenate([y, np.full((2, 6), 128, np.uint8)])
    image, depth = convert(make_imgframe("NV12", nv12, 6, 4, 6))
    assert depth == 8
    np.testing.assert_array_equal(image, y.astype(np.uint16) * 257)
    with pytest.raises(FrameCorrupt, match="truncated"):
        convert(make_imgframe("RAW10", np.zeros(20, np.uint8), 8, 3, 10))
    with pytest.raises(HalError, match="not read by this backend"):
        convert(make_imgframe("BGR888i", np.zeros(72, np.uint8), 4, 6, 12))


def test_depthai_timestamps_and_settings_check() -> None:
    dai = pytest.importorskip("depthai")
    assert timedelta_ns(dt.timedelta(days=1, seconds=2, microseconds=3)) == (86_402_000_003_000)
    f = dai.ImgFrame()
    cam = f.cam
    cam.exposureTimeUs, cam.sensitivityIso = 20_000, 400
    f.cam = cam
    f.setTimestamp(dt.timedelta(seconds=100))
    # depthai's timestamp is the end of the exposure; MIDDLE and START are derived from it.
    assert timedelta_ns(f.getTimestamp(dai.CameraExposureOffset.MIDDLE)) == 99_990_000_000
    start = timedelta_ns(f.getTimestamp(dai.CameraExposureOffset.START))
    kw = {"want_exposure_us": 20_000, "want_iso": 400, "exposure_tolerance_us": 50}
    assert frame_settings_match(
        exposure_us=20_010, iso=400, start_ns=start, not_before_ns=start, iso_tolerance=0.05, **kw
    )
    assert not frame_settings_match(
        exposure_us=20_010,
        iso=400,
        start_ns=start,
        not_before_ns=start + 1,
        iso_tolerance=0.05,
        **kw,
    )
    assert not frame_settings_match(
        exposure_us=20_010, iso=100, start_ns=start, not_before_ns=0, iso_tolerance=0.05, **kw
    )


def test_depthai_without_device_is_device_not_found() -> None:
    dai = pytest.importorskip("depthai")
    if dai.Device.getAllAvailableDevices():
        pytest.skip("an OAK is attached: this test is about its absence")
    with pytest.raises(DeviceNotFound, match=r"no OAK device found.*03e7"):
        DepthaiCamera(DepthaiCameraOptions())


def test_backend_modules_import_no_vendor_library() -> None:
    """Importing the backends (as a factory does) loads no vendor library: they are imported
    when a backend is opened, so everything imports on a laptop and in CI."""
    import subprocess
    import sys

    modules = [
        "camera_picamera2",
        "camera_v4l2",
        "camera_depthai",
        "button_gpiod",
        "button_sim",
        "button_keyboard",
        "gnss_nmea",
        "indicator_gpio",
        "indicator_sim",
    ]
    code = (
        "import sys\n"
        + "".join(f"import horizon_nav.appliance.hal.{m}\n" for m in modules)
        + "print(sorted(m for m in ('picamera2', 'depthai', 'gpiod', 'serial') "
        "if m in sys.modules))\n"
    )
    out = subprocess.run(
        [sys.executable, "-c", code], capture_output=True, text=True, check=True, timeout=120
    )
    assert out.stdout.strip() == "[]", out.stdout + out.stderr
