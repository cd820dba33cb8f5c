"""A tactical-grade IMU on a serial link (pyserial): delta-angles and delta-velocities per frame.

For the Northrop Grumman LN-200S class: such units integrate on board and send, at a fixed
rate (400 Hz typical), the angle turned and the velocity gained over each interval, so no
sample is lost to sampling between frames. Their native protocols are SDLC/RS-485 and vary by
variant; this backend reads our own frame, which an adapter (or a future simulator,
`encode_frame`) produces from them.

Frame (all multi-byte fields big-endian, 37 bytes)::

    offset size  field
    0      2     sync 0xA5 0x5A
    2      1     length: bytes from `seq` through `status` = 32
    3      2     seq: uint16 sequence counter, +1 per frame (wraps)
    5      4     sensor_time_us: uint32, the sensor's clock at the END of the interval, 1 us LSB
                 (wraps every 71.6 min)
    9      12    delta_angle x, y, z: int32, LSB 2^-33 rad (1.16e-10 rad; +-0.25 rad a frame,
                 100 rad/s at 400 Hz)
    21     12    delta_velocity x, y, z: int32, LSB 2^-27 m/s (7.45e-9 m/s; +-16 m/s a frame)
    33     2     status: uint16 flags (STATUS_*; any of STATUS_FAULTS fails the self-test)
    35     2     CRC-16/CCITT-FALSE (poly 0x1021, init 0xFFFF, no reflection, no final XOR)
                 over bytes 0..34

Parsing (`FrameDecoder`): bytes are searched for the sync; a candidate needs the right length
byte and CRC, else the search resumes one byte after the false sync (a sync pattern inside
data is not trusted). Bytes skipped while searching count as a sync loss (one per run of
garbage), bad CRCs as crc_errors. A sequence step other than +1 is a gap: the frames in
between were lost (a `Dropout`; with ``on_dropout="raise"`` an `ImuDropout`).

Samples: rates = delta / dt with dt the difference of consecutive frames' sensor times (the
nominal 1 / rate_hz after a gap or for the first frame); each sample is stamped at the middle
of its interval (where the mean rate belongs), UTC through `SensorClockSync`: a frame was
complete when its last byte arrived, so the host time after the read minus the frame's
transmission time (370 bits at ``baud``) bounds its end from above; the smallest such bound
over the window (at the fitted sensor clock rate) is the estimate, late by the smallest
latency seen.
"""

from __future__ import annotations

import logging
import time
from collections import deque
from collections.abc import Callable
from dataclasses import dataclass, field
from typing import Literal, Protocol

import numpy as np
from numpy.typing import ArrayLike, NDArray

from horizon_nav.appliance.hal.base import DeviceNotFound, HalError, SelfTestResult
from horizon_nav.appliance.hal.imu_icm42688 import (
    ClockSyncOptions,
    Dropout,
    ImuDropout,
    SensorClockSync,
    samples_from_rows,
)
from horizon_nav.core.imu.samples import ImuSamples

log = logging.getLogger(__name__)

F64 = NDArray[np.float64]

SYNC = b"\xa5\x5a"
PAYLOAD_LEN = 32  # seq .. status
FRAME_LEN = len(SYNC) + 1 + PAYLOAD_LEN + 2  # 37
DELTA_ANGLE_LSB_RAD = 2.0**-33
DELTA_VELOCITY_LSB_M_S = 2.0**-27
SENSOR_TIME_LSB_NS = 1000
SEQ_WRAP = 1 << 16
TIME_WRAP = 1 << 32
BITS_PER_BYTE_ON_WIRE = 10  # 8N1: start + 8 data + stop

# status word
STATUS_GYRO_FAULT = 1 << 0
STATUS_ACCEL_FAULT = 1 << 1
STATUS_GYRO_OVERRANGE = 1 << 2
STATUS_ACCEL_OVERRANGE = 1 << 3
STATUS_BIT_FAIL = 1 << 4  # the unit's built-in test failed
STATUS_TEMPERATURE = 1 << 5  # outside the calibrated temperature range
STATUS_FAULTS = STATUS_GYRO_FAULT | STATUS_ACCEL_FAULT | STATUS_BIT_FAIL

_INT32_MAX = (1 << 31) - 1


def _crc_table() -> list[int]:
    table = []
    for byte in range(256):
        crc = byte << 8
        for _ in range(8):
            crc = ((crc << 1) ^ 0x1021) if crc & 0x8000 else (crc << 1)
        table.append(crc & 0xFFFF)
    return table


_CRC_TABLE = _crc_table()


def crc16_ccitt_false(data: bytes | bytearray | memoryview) -> int:
    """CRC-16/CCITT-FALSE (check value 0x29B1 for b"123456789")."""
    crc = 0xFFFF
    for b in bytes(data):
        crc = ((crc << 8) & 0xFFFF) ^ _CRC_TABLE[((crc >> 8) ^ b) & 0xFF]
    return crc


@dataclass(frozen=True)
class SerialImuFrame:
    """One decoded frame: ``delta_angle_rad`` (3,) and ``delta_velocity_m_s`` (3,) over the
    interval ending at ``sensor_time_us`` (the sensor's uint32 clock)."""

    seq: int
    sensor_time_us: int
    delta_angle_rad: F64
    delta_velocity_m_s: F64
    status: int


def _scaled_int32(values: ArrayLike, lsb: float, what: str) -> list[int]:
    q = np.rint(np.asarray(values, dtype=np.float64).reshape(3) / lsb)
    if not np.all(np.abs(q) <= _INT32_MAX):
        raise ValueError(f"{what} {values} exceeds the frame's int32 range (+-{_INT32_MAX * lsb})")
    return [int(v) for v in q]


def encode_frame(
    *,
    seq: int,
    sensor_time_us: int,
    delta_angle_rad: ArrayLike,
    delta_velocity_m_s: ArrayLike,
    status: int = 0,
) -> bytes:
    """The 37-byte frame (module docstring) for one interval; ``seq`` and ``sensor_time_us``
    wrap (mod 2^16, 2^32)."""
    payload = bytearray()
    payload += (seq % SEQ_WRAP).to_bytes(2, "big")
    payload += (sensor_time_us % TIME_WRAP).to_bytes(4, "big")
    for v in _scaled_int32(delta_angle_rad, DELTA_ANGLE_LSB_RAD, "delta_angle_rad"):
        payload += v.to_bytes(4, "big", signed=True)
    for v in _scaled_int32(delta_velocity_m_s, DELTA_VELOCITY_LSB_M_S, "delta_velocity_m_s"):
        payload += v.to_bytes(4, "big", signed=True)
    payload += (status & 0xFFFF).to_bytes(2, "big")
    body = SYNC + bytes([PAYLOAD_LEN]) + bytes(payload)
    return body + crc16_ccitt_false(body).to_bytes(2, "big")


def _decode_payload(frame: bytes) -> SerialImuFrame:
    p = frame[3 : 3 + PAYLOAD_LEN]
    ints = [int.from_bytes(p[6 + 4 * i : 10 + 4 * i], "big", signed=True) for i in range(6)]
    return SerialImuFrame(
        seq=int.from_bytes(p[0:2], "big"),
        sensor_time_us=int.from_bytes(p[2:6], "big"),
        delta_angle_rad=np.array(ints[:3], dtype=np.float64) * DELTA_ANGLE_LSB_RAD,
        delta_velocity_m_s=np.array(ints[3:], dtype=np.float64) * DELTA_VELOCITY_LSB_M_S,
        status=int.from_bytes(p[30:32], "big"),
    )


@dataclass
class DecoderStats:
    frames: int = 0
    crc_errors: int = 0
    sync_losses: int = 0  # runs of bytes skipped to find a frame
    garbage_bytes: int = 0
    bad_length: int = 0


class FrameDecoder:
    """Turns a byte stream into frames, resynchronising after garbage (module docstring)."""

    def __init__(self) -> None:
        self._buf = bytearray()
        self._skipping = False
        self.stats = DecoderStats()

    def _skip(self, n: int) -> None:
        if n <= 0:
            return
        del self._buf[:n]
        self.stats.garbage_bytes += n
        if not self._skipping:
            self._skipping = True
            self.stats.sync_losses += 1

    def feed(self, data: bytes) -> list[SerialImuFrame]:
        """Frames completed by ``data`` (a partial frame waits for the next call)."""
        self._buf += data
        out: list[SerialImuFrame] = []
        while True:
            at = self._buf.find(SYNC)
            if at < 0:
                # keep a trailing first sync byte: the rest of the pattern may follow
                keep = 1 if self._buf[-1:] == SYNC[:1] else 0
                self._skip(len(self._buf) - keep)
                return out
            self._skip(at)
            if len(self._buf) < FRAME_LEN:
                return out
            frame = bytes(self._buf[:FRAME_LEN])
            if frame[2] != PAYLOAD_LEN:
                self.stats.bad_length += 1
                self._skip(1)
                continue
            crc = int.from_bytes(frame[-2:], "big")
            if crc16_ccitt_false(frame[:-2]) != crc:
                self.stats.crc_errors += 1
                self._skip(1)
                continue
            del self._buf[:FRAME_LEN]
            self._skipping = False
            self.stats.frames += 1
            out.append(_decode_payload(frame))


class SerialLike(Protocol):
    """The subset of `serial.Serial` used (non-blocking: opened with ``timeout=0``)."""

    def read(self, size: int = 1) -> bytes: ...

    @property
    def in_waiting(self) -> int: ...

    def close(self) -> None: ...


@dataclass(frozen=True)
class SerialImuOptions:
    """``port`` (/dev/ttyAMA0), ``baud`` (921600: 37 bytes x 400 Hz need 148 kbit/s);
    ``rate_hz`` (400: the frame rate, for dt when it cannot be measured); ``on_dropout`` ("mark"
    or "raise", as for the ICM-42688); ``self_test_s`` (0.5: how long `self_test` listens);
    ``max_read_bytes`` (65536: bytes taken per read); ``clock_sync``."""

    port: str = "/dev/ttyAMA0"
    baud: int = 921600
    rate_hz: float = 400.0
    on_dropout: Literal["mark", "raise"] = "mark"
    self_test_s: float = 0.5
    max_read_bytes: int = 65536
    clock_sync: ClockSyncOptions = field(default_factory=ClockSyncOptions)

    def validate(self) -> None:
        if not self.rate_hz > 0:
            raise ValueError("rate_hz must be > 0")
        if self.on_dropout not in ("mark", "raise"):
            raise ValueError('on_dropout must be "mark" or "raise"')
        needed = FRAME_LEN * BITS_PER_BYTE_ON_WIRE * self.rate_hz
        if self.baud < needed:
            raise ValueError(
                f"baud {self.baud} cannot carry {self.rate_hz:g} frames/s ({needed:.0f} bit/s)"
            )


@dataclass
class SerialImuStats:
    reads: int = 0
    samples: int = 0
    lost_frames: int = 0
    duplicate_frames: int = 0
    dropouts: int = 0
    status_or: int = 0  # every status bit seen since open
    overrange_frames: int = 0
    time_glitches: int = 0


class SerialImu:
    """An `Imu` reading `encode_frame` frames from ``port`` (a `serial.Serial` opened with
    ``timeout=0``, owned from now on). ``now_ns``: the host's UTC clock; ``sleep_s``: used by
    `self_test`."""

    name = "serial"

    def __init__(
        self,
        port: SerialLike,
        *,
        options: SerialImuOptions = SerialImuOptions(),
        now_ns: Callable[[], int] = time.time_ns,
        sleep_s: Callable[[float], None] = time.sleep,
    ) -> None:
        options.validate()
        self.options = options
        self.rate_hz = float(options.rate_hz)
        self._port: SerialLike | None = port
        self._now_ns = now_ns
        self._sleep = sleep_s
        self.decoder = FrameDecoder()
        self.stats = SerialImuStats()
        self.dropouts: deque[Dropout] = deque(maxlen=1000)
        self._sync = SensorClockSync(float(SENSOR_TIME_LSB_NS), options.clock_sync)
        self._nominal_dt_us = 1e6 / options.rate_hz
        self._tx_ns = round(FRAME_LEN * BITS_PER_BYTE_ON_WIRE / options.baud * 1e9)
        self._pending: list[tuple[SerialImuFrame, int]] = []  # (frame, upper bound on its end)
        self._last_seq: int | None = None
        self._last_time_raw: int | None = None
        self._last_ticks: int | None = None
        self._last_t_ns: int | None = None

    @property
    def _where(self) -> str:
        return f"serial IMU on {self.options.port}"

    def _poll(self) -> None:
        """Take what the port holds into decoded frames (pending until `read`)."""
        if self._port is None:
            raise HalError(f"{self._where} is closed; open a new one")
        chunks = []
        total = 0
        try:
            while total < self.options.max_read_bytes:
                waiting = self._port.in_waiting
                if waiting <= 0:
                    break
                data = self._port.read(min(waiting, self.options.max_read_bytes - total))
                if not data:
                    break
                chunks.append(data)
                total += len(data)
        except OSError as exc:
            raise HalError(
                f"{self._where}: read failed ({exc}); is the adapter unplugged? check the cable "
                "and `dmesg`"
            ) from exc
        t_read = self._now_ns()
        frames = self.decoder.feed(b"".join(chunks))
        # frames that arrived in this read ended before t_read minus their transmission time
        # (and the later ones in the burst needed more wire time after the earlier ones)
        for i, f in enumerate(frames):
            self._pending.append((f, t_read - self._tx_ns * (len(frames) - i)))

    def read(self) -> ImuSamples | None:
        """Every sample decoded since the last read (module docstring)."""
        self._poll()
        self.stats.reads += 1
        pending, self._pending = self._pending, []
        if not pending:
            return None
        ticks_end: list[int] = []
        dt_us: list[float] = []
        d_angle: list[F64] = []
        d_vel: list[F64] = []
        gaps: list[tuple[int, int, str]] = []  # (index in batch, frames lost, why)
        for frame, upper in pending:
            if self._last_seq is not None:
                step = (frame.seq - self._last_seq) % SEQ_WRAP
                if step == 0 or step > SEQ_WRAP // 2:
                    self.stats.duplicate_frames += 1
                    log.debug("%s: frame seq %d repeated or old, dropped", self._where, frame.seq)
                    continue
            else:
                step = 1
            if self._last_time_raw is None or self._last_ticks is None:
                ticks = frame.sensor_time_us
                dt = self._nominal_dt_us
            else:
                d = (frame.sensor_time_us - self._last_time_raw) % TIME_WRAP
                dt = float(d) if step == 1 else self._nominal_dt_us
                if not 0 < d < (step + 2) * self._nominal_dt_us:
                    log.warning(
                        "%s: sensor time stepped %d us over %d frames (nominal %.0f us each): "
                        "the IMU's clock glitched or it restarted; using the nominal interval",
                        self._where,
                        d,
                        step,
                        self._nominal_dt_us,
                    )
                    d = round(step * self._nominal_dt_us)
                    dt = self._nominal_dt_us
                    self.stats.time_glitches += 1
                ticks = self._last_ticks + d
            if step > 1:
                gaps.append((len(ticks_end), step - 1, "sequence gap"))
            self._last_seq = frame.seq
            self._last_time_raw = frame.sensor_time_us
            self._last_ticks = ticks
            self._sync.observe(ticks, upper_ns=upper)
            self.stats.status_or |= frame.status
            if frame.status & (STATUS_GYRO_OVERRANGE | STATUS_ACCEL_OVERRANGE):
                self.stats.overrange_frames += 1
            ticks_end.append(ticks)
            dt_us.append(dt)
            d_angle.append(frame.delta_angle_rad)
            d_vel.append(frame.delta_velocity_m_s)
        if not ticks_end:
            return None
        dt_s = np.asarray(dt_us) * 1e-6
        mid_ticks = np.asarray(ticks_end, dtype=np.float64) - 0.5 * np.asarray(dt_us)
        t_ns = self._sync.to_utc_ns(mid_ticks)
        if self._last_t_ns is not None and t_ns[0] <= self._last_t_ns:
            t_ns = t_ns + (self._last_t_ns + 1 - int(t_ns[0]))
        # strictly increasing even where a glitch put two mid-points together
        if np.any(np.diff(t_ns) <= 0):
            for i in range(1, len(t_ns)):
                t_ns[i] = max(int(t_ns[i]), int(t_ns[i - 1]) + 1)
        gyro = np.stack(d_angle) / dt_s[:, None]
        accel = np.stack(d_vel) / dt_s[:, None]
        prev_t = self._last_t_ns
        self._last_t_ns = int(t_ns[-1])
        samples = samples_from_rows(t_ns, gyro, accel)
        self.stats.samples += len(samples)
        dropouts = []
        for i, lost, why in gaps:
            start = int(t_ns[i - 1]) if i > 0 else (prev_t if prev_t is not None else int(t_ns[i]))
            dropouts.append(
                Dropout(
                    start_ns=start,
                    end_ns=int(t_ns[i]),
                    lost_samples=lost,
                    reason=f"{why}: {lost} frames lost on the serial link (check the baud rate, "
                    "the cable and that the reader keeps up)",
                )
            )
        if dropouts:
            self.stats.lost_frames += sum(d.lost_samples for d in dropouts)
            self.stats.dropouts += len(dropouts)
            self.dropouts.extend(dropouts)
            msg = "IMU dropout: " + "; ".join(d.reason for d in dropouts)
            log.warning("%s: %s", self._where, msg)
            if self.options.on_dropout == "raise":
                raise ImuDropout(msg, dropouts=dropouts, samples=samples)
        return samples

    def self_test(self) -> SelfTestResult:
        """Listens ``self_test_s``: frames must arrive at >= 80 % of ``rate_hz`` with good CRCs
        and no fault flags (the unit's built-in test result travels in the status word). The
        frames stay pending for the next `read`."""
        stats0 = DecoderStats(**vars(self.decoder.stats))
        n0 = len(self._pending)
        t0 = self._now_ns()
        self._sleep(self.options.self_test_s)
        self._poll()
        elapsed_s = max((self._now_ns() - t0) * 1e-9, self.options.self_test_s)
        frames = self._pending[n0:]
        st = self.decoder.stats
        status = 0
        for f, _ in frames:
            status |= f.status
        details = {
            "frames": float(len(frames)),
            "rate_hz": len(frames) / elapsed_s,
            "crc_errors": float(st.crc_errors - stats0.crc_errors),
            "sync_losses": float(st.sync_losses - stats0.sync_losses),
            "status_or": float(status),
        }
        problems = []
        if len(frames) < 0.8 * self.rate_hz * elapsed_s:
            problems.append(
                f"{len(frames)} frames in {elapsed_s:.2f} s, expected {self.rate_hz:g}/s: check "
                f"the IMU's power, {self.options.port} and the baud rate ({self.options.baud})"
            )
        if details["crc_errors"]:
            problems.append(f"{details['crc_errors']:.0f} CRC errors: check the cable and baud")
        if status & STATUS_FAULTS:
            problems.append(f"the IMU reports faults (status 0x{status:04x}): service the unit")
        return SelfTestResult(ok=not problems, details=details, reason="; ".join(problems) or None)

    def close(self) -> None:
        """Closes the port; a second call does nothing."""
        port, self._port = self._port, None
        if port is not None:
            try:
                port.close()
            except OSError as exc:
                log.debug("closing %s: %s", self._where, exc)


def open_serial_imu(
    options: SerialImuOptions = SerialImuOptions(),
    *,
    now_ns: Callable[[], int] = time.time_ns,
    sleep_s: Callable[[float], None] = time.sleep,
) -> SerialImu:
    """Open ``options.port`` with pyserial (8N1, non-blocking)."""
    options.validate()
    try:
        import serial
    except ImportError as exc:
        raise HalError(
            "pyserial is not installed: install horizon-nav with its dependencies"
        ) from exc
    try:
        port = serial.Serial(options.port, baudrate=options.baud, timeout=0)
    except serial.SerialException as exc:
        if isinstance(exc.__cause__, FileNotFoundError) or "No such file" in str(exc):
            raise DeviceNotFound(
                f"no serial port {options.port}: check the adapter is plugged in (`ls /dev/tty*`) "
                "and imu.serial_port"
            ) from exc
        raise HalError(
            f"cannot open {options.port}: {exc}; check permissions (group dialout) and that no "
            "other process holds it"
        ) from exc
    port.reset_input_buffer()
    return SerialImu(port, options=options, now_ns=now_ns, sleep_s=sleep_s)
