"""TDK InvenSense ICM-42688-P on I2C (smbus2): the appliance's MEMS IMU, register by register.

Why this chip: its gyro noise density is about 2.8 mdps/sqrt(Hz) (the slew's attitude error is
mostly that angle random walk), it speaks both I2C and SPI (I2C here; SPI stays free for a faster
board), its 2 KiB FIFO packs a sensor timestamp into every packet (so sample times do not depend
on when Linux gets round to reading the bus), and a KiCad symbol and footprint exist: the KiCad
library ``Sensor_Motion`` carries ICM-42688-P with an LGA-14 2.5x3 mm footprint (the
carrier-board issue will verify it).

Register and field names below are the datasheet's (TDK DS-000347, "ICM-42688-P Datasheet",
section "Register map" and the per-register descriptions). What `Icm42688Imu` writes, in order:

1. ``REG_BANK_SEL`` = 0 (a previous process may have left another bank selected), ``WHO_AM_I``
   must read 0x47, else `DeviceNotFound` naming the bus, the address and the value read.
2. ``DEVICE_CONFIG.SOFT_RESET_CONFIG``, then 1 ms of silence (the datasheet's wait before the
   next register access); ``INT_STATUS.RESET_DONE_INT`` is checked (a warning if absent).
3. ``INTF_CONFIG0``: ``FIFO_COUNT_ENDIAN`` and ``SENSOR_DATA_ENDIAN`` big-endian,
   ``FIFO_COUNT_REC`` = 0 (the count is in bytes), ``UI_SIFS_CFG`` = 0b10 (SPI off: I2C only).
   ``INTF_CONFIG1.CLKSEL`` = 0b01 (PLL when available), ``RTC_MODE`` = 0.
4. ``GYRO_CONFIG0`` (``GYRO_FS_SEL``, ``GYRO_ODR``) and ``ACCEL_CONFIG0`` (``ACCEL_FS_SEL``,
   ``ACCEL_ODR``) from `Icm42688Options`; the UI filters keep their reset defaults.
5. ``TMST_CONFIG``: ``TMST_EN`` = 1, ``TMST_RES`` = 0 (1 us) or 1 (16 us), ``TMST_DELTA_EN`` = 0
   (absolute timestamps, not deltas), ``TMST_FSYNC_EN`` = 0 (FSYNC is not wired),
   ``TMST_TO_REGS_EN`` = 0.
6. ``FIFO_CONFIG1``: ``FIFO_ACCEL_EN``, ``FIFO_GYRO_EN``, ``FIFO_TEMP_EN``,
   ``FIFO_TMST_FSYNC_EN`` (the timestamp field) and ``FIFO_RESUME_PARTIAL_RD``; ``FIFO_HIRES_EN``
   = 0, so every packet is the datasheet's "packet 3" (16 bytes, below).
7. ``FIFO_CONFIG.FIFO_MODE`` = 0b01 (stream-to-FIFO), ``SIGNAL_PATH_RESET.FIFO_FLUSH``.
8. ``PWR_MGMT0``: ``GYRO_MODE`` = ``ACCEL_MODE`` = 0b11 (low-noise), then 200 us without
   register writes (the datasheet's rule after leaving OFF) and ``startup_s`` for the gyro.

Every configuration write is read back (not the self-clearing reset and flush bits); a mismatch
is a `HalError` (a bus corrupting writes).

FIFO packet 3 (big-endian): header, ACCEL X/Y/Z int16, GYRO X/Y/Z int16, TEMP int8
(degC = raw / 2.07 + 25), TIMESTAMP uint16. The header bits: ``HEADER_MSG`` (bit 7: FIFO empty),
``HEADER_ACCEL`` (6), ``HEADER_GYRO`` (5), ``HEADER_20`` (4: 20-bit packet), ``HEADER_TIMESTAMP_
FSYNC`` (3:2, 0b10 = an ODR timestamp), ``HEADER_ODR_ACCEL`` / ``HEADER_ODR_GYRO`` (1, 0: the ODR
changed; ignored). A read takes ``FIFO_COUNTH``/``FIFO_COUNTL`` (reading H latches the count),
then ``INT_STATUS`` (``FIFO_FULL_INT``, cleared by that read) and ``FIFO_LOST_PKT0/1``, then
whole packets from ``FIFO_DATA`` in I2C block reads of at most 32 bytes (the SMBus block limit).
A packet whose header is not accel + gyro + ODR timestamp is corrupt: it is skipped and counted
(packets are fixed-size, so the framing survives). A sample holding -32768 (the chip's "no
data", while a sensor starts) is skipped and counted. Full-scale codes give the sensitivity
(32768 / full scale, LSB per dps or per g); rates become rad/s and accelerations m/s^2 (g =
9.80665 m/s^2). A sample at +-32767 is counted as saturated (raise ``gyro_fs_dps``).

Timestamps: the packet's 16-bit TIMESTAMP counts sensor ticks (1 or 16 us of the chip's own
clock) and wraps every 65.536 ms (1 us). Within one read, packets are consecutive, so each
step is the difference modulo 2^16 (one ODR period, far below the wrap). Across reads it is the
same unless ``FIFO_FULL_INT`` or a change of ``FIFO_LOST_PKT`` says packets were lost (or a
self-test paused the FIFO): then the number of wraps comes from the host clock (the elapsed
host time turned into ticks by `SensorClockSync`). Unwrapped ticks go to UTC by anchoring at
read time: ``now_ns()`` just before and just after the FIFO_COUNT read brackets the instant the
count latched; the newest packet was sampled within one ODR period before that instant, so each
read gives a lower and an upper bound on the newest packet's UTC time. `SensorClockSync` fits
the sensor clock's rate (ns per tick: the rate leaving the widest margin between all the lower
and upper bounds of the last ``window_s``, nominal until ``min_span_s`` of history; it differs
from nominal by the chip's oscillator error, up to a percent or so) and places the offset in
the middle of the tightest bounds at that rate, so the error shrinks from half an ODR period
to the bus latency (about half the FIFO_COUNT transfer) as reads at varied phases accumulate
(reads locked to a multiple of the ODR period all see one phase and stay within half a
period). The digital filter's group delay is not in the packets: ``filter_delay_s`` is
subtracted when set. Sample times are strictly increasing across reads (a correction that
would move a batch before the previous sample shifts that batch, counted in ``stats``).

Dropouts: a gap of more than 1.5 ODR periods between delivered samples (lost to a FIFO overflow
when the appliance did not read for longer than the FIFO holds, or to corrupt/invalid packets)
is a `Dropout` (UTC ends, samples lost, the reason), logged as a warning and kept in
``dropouts``. With ``on_dropout="mark"`` (the default) `read` still returns the samples (the
slew integrator refuses a gap longer than its ``max_gap_s``: `SlewFailed`); with ``"raise"``
it raises `ImuDropout`
(a `HalError`, message starting "IMU dropout") carrying the samples and the dropouts.
`Dropout`, `ImuDropout`, `SensorClockSync` and `samples_from_rows` are shared with the serial and
OAK backends (`imu_serial`, `imu_depthai`).

Self-test (`Icm42688Imu.self_test`): the datasheet names the registers; the procedure, the
code formula and the limits are those of TDK's reference driver (eMD) for the ICM-426xx
family. Gyro at +-250 dps and accel at +-4 g, 1 kHz, 3rd-order UI filters at ODR/10; the
average of 200 samples of each axis without and with ``SELF_TEST_CONFIG.EN_G*_ST`` (gyro,
200 ms to settle) and ``EN_A*_ST`` + ``ACCEL_ST_POWER`` (accel, 25 ms); the response
|on - off| is compared with the factory response stored as a code in bank 1 ``XG_ST_DATA``..
``ZG_ST_DATA`` and bank 2 ``XA_ST_DATA``..``ZA_ST_DATA`` (response = 2620 / 2^(3 - FS_SEL) *
1.01^(code - 1) LSB at the self-test full scale). Pass: gyro ratio > 0.5 with the off-level
within +-20 dps (the device must be still); accel ratio within (0.5, 1.5). An unprogrammed
code (0) falls back to absolute limits: gyro response >= 60 dps, accel 50..1200 mg. The
configuration is restored afterwards and the FIFO restarts (the pause is not a dropout). The
result (``details`` and the ``limits`` they were judged against) is kept in ``last_self_test``
(a self-test that raised is kept as a failed result with the error as its reason), for the
health report and ``horizon-nav device --self-test``.

Threads: one lock per driver (``threading.RLock``) is held for every sequence of bus
transfers: the configuration at open, each `read` (FIFO count, status, lost packets, data),
the whole `self_test` (it switches register banks and the FIFO mode) and `close`. So the IMU
recorder's thread reading every 20 ms and a self-test from another thread take turns; neither
sees the other's half-finished sequence (a read waits out a running self-test, ~1 s).
"""

from __future__ import annotations

import logging
import math
import threading
import time
from collections import deque
from collections.abc import Callable, Sequence
from dataclasses import dataclass, field
from typing import Literal, Protocol

import numpy as np
from numpy.typing import ArrayLike, NDArray

from horizon_nav.appliance.hal.base import (
    DeviceNotFound,
    DeviceTimeout,
    FrameCorrupt,
    HalError,
    SelfTestResult,
)
from horizon_nav.core.imu.samples import ImuSamples

log = logging.getLogger(__name__)

F64 = NDArray[np.float64]
I64 = NDArray[np.int64]
G0_M_S2 = 9.80665  # standard gravity: the accelerometer's "g"
DEG = math.pi / 180.0

# --- register map (DS-000347 "Register map"); addresses are per bank ---------------------------
REG_BANK_SEL = 0x76  # in every bank; BANK_SEL[2:0]
# user bank 0
DEVICE_CONFIG = 0x11
FIFO_CONFIG = 0x16
TEMP_DATA1 = 0x1D
ACCEL_DATA_X1 = 0x1F  # X1 X0 Y1 Y0 Z1 Z0, then GYRO_DATA_X1 at 0x25
GYRO_DATA_X1 = 0x25
INT_STATUS = 0x2D
FIFO_COUNTH = 0x2E
FIFO_COUNTL = 0x2F
FIFO_DATA = 0x30
SIGNAL_PATH_RESET = 0x4B
INTF_CONFIG0 = 0x4C
INTF_CONFIG1 = 0x4D
PWR_MGMT0 = 0x4E
GYRO_CONFIG0 = 0x4F
ACCEL_CONFIG0 = 0x50
GYRO_CONFIG1 = 0x51
GYRO_ACCEL_CONFIG0 = 0x52
ACCEL_CONFIG1 = 0x53
TMST_CONFIG = 0x54
FIFO_CONFIG1 = 0x5F
FIFO_LOST_PKT0 = 0x6C  # low byte; FIFO_LOST_PKT1 (0x6D) the high byte
SELF_TEST_CONFIG = 0x70
WHO_AM_I = 0x75
# user bank 1
XG_ST_DATA = 0x5F  # then YG_ST_DATA 0x60, ZG_ST_DATA 0x61
# user bank 2
XA_ST_DATA = 0x3B  # then YA_ST_DATA 0x3C, ZA_ST_DATA 0x3D

WHO_AM_I_ICM42688P = 0x47

# --- fields -----------------------------------------------------------------------------------
SOFT_RESET_CONFIG = 0x01  # DEVICE_CONFIG bit 0
FIFO_MODE_SHIFT = 6  # FIFO_CONFIG[7:6]: 00 bypass, 01 stream-to-FIFO, 1x stop-on-full
FIFO_MODE_MASK = 0b11 << FIFO_MODE_SHIFT
FIFO_MODE_BYPASS = 0b00 << FIFO_MODE_SHIFT
FIFO_MODE_STREAM = 0b01 << FIFO_MODE_SHIFT
# INT_STATUS
FIFO_FULL_INT = 1 << 1
DATA_RDY_INT = 1 << 3
RESET_DONE_INT = 1 << 4
# SIGNAL_PATH_RESET
FIFO_FLUSH = 1 << 1
# INTF_CONFIG0
FIFO_COUNT_REC = 1 << 6
FIFO_COUNT_ENDIAN = 1 << 5
SENSOR_DATA_ENDIAN = 1 << 4
UI_SIFS_CFG_MASK = 0b11
UI_SIFS_CFG_DISABLE_SPI = 0b10
# INTF_CONFIG1
RTC_MODE = 1 << 2
CLKSEL_MASK = 0b11
CLKSEL_PLL = 0b01
# PWR_MGMT0
GYRO_MODE_LN = 0b11 << 2
ACCEL_MODE_LN = 0b11
# GYRO_CONFIG0 / ACCEL_CONFIG0: FS_SEL[7:5], ODR[3:0]
FS_SEL_SHIFT = 5
GYRO_FS_SEL = {2000.0: 0, 1000.0: 1, 500.0: 2, 250.0: 3, 125.0: 4, 62.5: 5, 31.25: 6, 15.625: 7}
ACCEL_FS_SEL = {16.0: 0, 8.0: 1, 4.0: 2, 2.0: 3}
ODR_CODE = {
    32000.0: 0x1, 16000.0: 0x2, 8000.0: 0x3, 4000.0: 0x4, 2000.0: 0x5, 1000.0: 0x6,
    200.0: 0x7, 100.0: 0x8, 50.0: 0x9, 25.0: 0xA, 12.5: 0xB, 500.0: 0xF,
}  # fmt: skip
# GYRO_CONFIG1.GYRO_UI_FILT_ORD[3:2], ACCEL_CONFIG1.ACCEL_UI_FILT_ORD[4:3]: 0b10 = 3rd order
GYRO_UI_FILT_ORD_MASK = 0b11 << 2
GYRO_UI_FILT_ORD_3RD = 0b10 << 2
ACCEL_UI_FILT_ORD_MASK = 0b11 << 3
ACCEL_UI_FILT_ORD_3RD = 0b10 << 3
# GYRO_ACCEL_CONFIG0: ACCEL_UI_FILT_BW[7:4], GYRO_UI_FILT_BW[3:0]; 4 = max(400 Hz, ODR) / 10
UI_FILT_BW_ODR_DIV_10 = 4
# TMST_CONFIG
TMST_TO_REGS_EN = 1 << 4
TMST_RES = 1 << 3  # 0: 1 us, 1: 16 us
TMST_DELTA_EN = 1 << 2
TMST_FSYNC_EN = 1 << 1
TMST_EN = 1 << 0
# FIFO_CONFIG1
FIFO_RESUME_PARTIAL_RD = 1 << 6
FIFO_WM_GT_TH = 1 << 5
FIFO_HIRES_EN = 1 << 4
FIFO_TMST_FSYNC_EN = 1 << 3
FIFO_TEMP_EN = 1 << 2
FIFO_GYRO_EN = 1 << 1
FIFO_ACCEL_EN = 1 << 0
# SELF_TEST_CONFIG
ACCEL_ST_POWER = 1 << 6
EN_AZ_ST = 1 << 5
EN_AY_ST = 1 << 4
EN_AX_ST = 1 << 3
EN_GZ_ST = 1 << 2
EN_GY_ST = 1 << 1
EN_GX_ST = 1 << 0

# --- FIFO packet ------------------------------------------------------------------------------
HEADER_MSG = 1 << 7
HEADER_ACCEL = 1 << 6
HEADER_GYRO = 1 << 5
HEADER_20 = 1 << 4
HEADER_TIMESTAMP_FSYNC_MASK = 0b11 << 2
HEADER_TIMESTAMP_ODR = 0b10 << 2
HEADER_ODR_ACCEL = 1 << 1
HEADER_ODR_GYRO = 1 << 0
PACKET3_HEADER = HEADER_ACCEL | HEADER_GYRO | HEADER_TIMESTAMP_ODR  # 0x68
HEADER_KIND_MASK = 0xFF & ~(HEADER_ODR_ACCEL | HEADER_ODR_GYRO)  # the ODR-change bits ignored
PACKET3_BYTES = 16
FIFO_SIZE_BYTES = 2048
INVALID_SAMPLE = -32768
SATURATED_LSB = 32767
FIFO_TEMP_LSB_PER_DEGC = 2.07
TEMP_OFFSET_DEGC = 25.0
I2C_BLOCK_MAX = 32  # SMBus block transfers carry at most 32 bytes
TIMESTAMP_WRAP = 1 << 16
RATE_MARGIN_FITTED = 1e-3  # the ODR period's uncertainty once the clock rate is fitted

# --- timing (datasheet) -----------------------------------------------------------------------
SOFT_RESET_WAIT_S = 0.002  # 1 ms required after SOFT_RESET_CONFIG; 2 ms for margin
PWR_MGMT0_QUIET_S = 200e-6  # no register writes for 200 us after leaving OFF

# --- self-test (TDK's ICM-426xx reference procedure) ----------------------------------------
ST_GYRO_FS_DPS = 250.0
ST_ACCEL_FS_G = 4.0
ST_ODR_HZ = 1000.0
ST_SAMPLES = 200
ST_GYRO_ON_SETTLE_S = 0.060
ST_GYRO_ST_SETTLE_S = 0.200
ST_ACCEL_SETTLE_S = 0.025
ST_OTP_BASE_LSB = 2620.0
ST_GYRO_MIN_RATIO = 0.5
ST_GYRO_MIN_DPS = 60.0
ST_GYRO_MAX_OFFSET_DPS = 20.0
ST_ACCEL_MIN_RATIO = 0.5
ST_ACCEL_MAX_RATIO = 1.5
ST_ACCEL_MIN_MG = 50.0
ST_ACCEL_MAX_MG = 1200.0


class SmbusLike(Protocol):
    """The subset of `smbus2.SMBus` the driver uses (a fake passes for it in tests)."""

    def read_byte_data(self, i2c_addr: int, register: int) -> int: ...

    def write_byte_data(self, i2c_addr: int, register: int, value: int) -> None: ...

    def read_i2c_block_data(self, i2c_addr: int, register: int, length: int) -> list[int]: ...

    def write_i2c_block_data(self, i2c_addr: int, register: int, data: Sequence[int]) -> None: ...

    def close(self) -> None: ...


# --- dropouts (shared with the other IMU backends) --------------------------------------------


@dataclass(frozen=True)
class Dropout:
    """Samples the IMU did not deliver: ``lost_samples`` between the delivered samples at
    ``start_ns`` and ``end_ns`` (UTC ns); ``reason`` says why and what to change."""

    start_ns: int
    end_ns: int
    lost_samples: int
    reason: str

    @property
    def duration_s(self) -> float:
        return (self.end_ns - self.start_ns) * 1e-9


class ImuDropout(HalError):
    """IMU dropout (raised with ``on_dropout="raise"``): ``dropouts`` lists the gaps, ``samples``
    holds what was read (the read is complete: nothing is lost by the raise)."""

    def __init__(
        self, message: str, *, dropouts: Sequence[Dropout], samples: ImuSamples | None
    ) -> None:
        super().__init__(message)
        self.dropouts = list(dropouts)
        self.samples = samples


def samples_from_rows(t_ns: I64, gyro_rad_s: F64, accel_m_s2: F64) -> ImuSamples:
    """`ImuSamples` from rows a backend decoded (any N >= 1: one read may bring one sample);
    the same checks as `ImuSamples.from_arrays` except its minimum of 2."""
    if len(t_ns) >= 2:
        return ImuSamples.from_arrays(t_ns, gyro_rad_s, accel_m_s2)
    t = np.asarray(t_ns, dtype=np.int64).reshape(-1)
    g = np.asarray(gyro_rad_s, dtype=np.float64).reshape(-1, 3)
    a = np.asarray(accel_m_s2, dtype=np.float64).reshape(-1, 3)
    if not (np.isfinite(g).all() and np.isfinite(a).all()):
        raise FrameCorrupt("the IMU delivered a non-finite sample; check the sensor's output")
    return ImuSamples(t, g, a)


# --- sensor clock -> UTC ----------------------------------------------------------------------


@dataclass(frozen=True)
class ClockSyncOptions:
    """How sensor ticks are mapped to UTC (see `SensorClockSync`).

    ``window_s`` (10 s): observations older than this are forgotten (the oscillator drifts with
    temperature, and a host clock step ages out); ``min_span_s`` (1 s): history needed before the
    rate is fitted (nominal until then); ``max_rate_error`` (0.05): a fitted rate further than
    this fraction from nominal is clamped and logged (the chip's clock is not that far off);
    ``rate_refit_s`` (0.25 s): the rate is refitted at most this often (it changes slowly; the
    offset follows every observation).
    """

    window_s: float = 10.0
    min_span_s: float = 1.0
    max_rate_error: float = 0.05
    rate_refit_s: float = 0.25


class SensorClockSync:
    """Maps a sensor's unwrapped tick counter to UTC ns from read-time bounds.

    Each `observe` says: the sample stamped ``ticks`` happened no later than ``upper_ns`` and
    (when known) no earlier than ``lower_ns``, both UTC from the host clock. The rate (ns per
    tick) is the one leaving the widest margin between all lower and upper bounds in the window
    (golden-section search: the margin is concave in the rate), or the least-squares slope of
    the upper bounds when there are no lower ones; nominal until ``min_span_s``. The offset is
    the middle of the tightest lower and upper bounds at that rate (the smallest upper bound
    alone without lower bounds). Delays on the host (a preempted read) only loosen bounds.
    """

    def __init__(
        self, nominal_ns_per_tick: float, options: ClockSyncOptions = ClockSyncOptions()
    ) -> None:
        if not (nominal_ns_per_tick > 0 and math.isfinite(nominal_ns_per_tick)):
            raise ValueError(f"nominal_ns_per_tick must be > 0, got {nominal_ns_per_tick!r}")
        self.nominal_ns_per_tick = float(nominal_ns_per_tick)
        self.options = options
        self._obs: deque[tuple[int, int | None, int]] = deque()
        self._anchor_ticks = 0
        self._anchor_ns = 0
        self._ns_per_tick = self.nominal_ns_per_tick
        self._rate_clamped = False
        self._fitted = False
        self._rate_fit_ns: int | None = None

    @property
    def ready(self) -> bool:
        return bool(self._obs)

    @property
    def fitted(self) -> bool:
        """Whether the rate is fitted (else nominal: not ``min_span_s`` of history yet)."""
        return self._fitted

    @property
    def ns_per_tick(self) -> float:
        return self._ns_per_tick

    @property
    def rate_error(self) -> float:
        """Fitted rate relative to nominal, minus 1 (e.g. 2e-3: the sensor clock runs slow)."""
        return self._ns_per_tick / self.nominal_ns_per_tick - 1.0

    def reset(self) -> None:
        self._obs.clear()
        self._ns_per_tick = self.nominal_ns_per_tick
        self._fitted = False
        self._rate_fit_ns = None

    def observe(self, ticks: int, *, upper_ns: int, lower_ns: int | None = None) -> None:
        if self._obs and upper_ns < self._obs[-1][2] - int(self.options.window_s * 1e9):
            log.warning("host clock stepped back by more than the sync window: clock sync reset")
            self._obs.clear()
        if self._obs and ticks <= self._obs[-1][0]:
            log.debug(
                "clock sync: ticks %d not after %d, observation ignored", ticks, self._obs[-1][0]
            )
            return
        self._obs.append((int(ticks), None if lower_ns is None else int(lower_ns), int(upper_ns)))
        horizon = int(upper_ns) - int(self.options.window_s * 1e9)
        while len(self._obs) > 2 and self._obs[0][2] < horizon:
            self._obs.popleft()
        self._refit()

    def _refit(self) -> None:
        ref_ticks, _, ref_up = self._obs[-1]
        k = np.array([o[0] - ref_ticks for o in self._obs], dtype=np.float64)
        up = np.array([o[2] - ref_up for o in self._obs], dtype=np.float64)
        lo = np.array(
            [np.nan if o[1] is None else o[1] - ref_up for o in self._obs], dtype=np.float64
        )
        has_lo = ~np.isnan(lo)
        k_lo, lo = k[has_lo], lo[has_lo]
        o = self.options
        s = self.nominal_ns_per_tick
        s_min = self.nominal_ns_per_tick * (1.0 - o.max_rate_error)
        s_max = self.nominal_ns_per_tick * (1.0 + o.max_rate_error)
        self._fitted = len(self._obs) >= 3 and (up.max() - up.min()) >= o.min_span_s * 1e9
        due = self._rate_fit_ns is None or ref_up - self._rate_fit_ns >= o.rate_refit_s * 1e9
        if self._fitted and not due:
            s = self._ns_per_tick
        elif self._fitted and lo.size >= 2:
            # the rate that leaves the widest margin between all lower and upper bounds: the
            # margin is concave in the rate (a min of lines minus a max of lines)
            def margin(rate: float) -> float:
                return float(np.min(up - rate * k) - np.max(lo - rate * k_lo))

            s = _golden_max(margin, s_min, s_max)
        elif self._fitted:
            # only upper bounds: least squares through them (their latency is a constant
            # plus noise), the offset from the smallest one below
            kc = k - k.mean()
            s = float(kc @ (up - up.mean()) / (kc @ kc))
        if self._fitted and due:
            self._rate_fit_ns = ref_up
        if self._fitted and not s_min * (1 + 1e-9) < s < s_max * (1 - 1e-9):
            if not self._rate_clamped:
                log.warning(
                    "sensor clock runs %.2f %% or more off nominal, beyond the %.1f %% allowed: "
                    "clamped; check the IMU's clock source and the host clock",
                    100.0 * (s / self.nominal_ns_per_tick - 1.0),
                    100.0 * o.max_rate_error,
                )
            self._rate_clamped = True
            s = min(max(s, s_min), s_max)
        upper = float(np.min(up - s * k))
        offset = 0.5 * (upper + float(np.max(lo - s * k_lo))) if lo.size else upper
        self._ns_per_tick = s
        self._anchor_ticks = ref_ticks
        self._anchor_ns = ref_up + round(offset)

    def to_utc_ns(self, ticks: ArrayLike) -> I64:
        """UTC ns of sensor ticks (any shape; float ticks allowed for sub-tick instants)."""
        if not self._obs:
            raise RuntimeError("SensorClockSync.to_utc_ns before any observation")
        rel = np.asarray(ticks, dtype=np.float64) - float(self._anchor_ticks)
        return self._anchor_ns + np.rint(rel * self._ns_per_tick).astype(np.int64)

    def ticks_at(self, t_ns: int) -> float:
        """The sensor tick count at UTC ``t_ns`` (the inverse map)."""
        if not self._obs:
            raise RuntimeError("SensorClockSync.ticks_at before any observation")
        return self._anchor_ticks + (t_ns - self._anchor_ns) / self._ns_per_tick


def _golden_max(f: Callable[[float], float], a: float, b: float, *, iters: int = 80) -> float:
    """The maximiser of a unimodal (here concave) ``f`` on [a, b] by golden-section search."""
    inv_phi = (math.sqrt(5.0) - 1.0) / 2.0
    c, d = b - inv_phi * (b - a), a + inv_phi * (b - a)
    fc, fd = f(c), f(d)
    for _ in range(iters):
        if fc >= fd:
            b, d, fd = d, c, fc
            c = b - inv_phi * (b - a)
            fc = f(c)
        else:
            a, c, fc = c, d, fd
            d = a + inv_phi * (b - a)
            fd = f(d)
    return 0.5 * (a + b)


# --- the driver -------------------------------------------------------------------------------


@dataclass(frozen=True)
class Icm42688Options:
    """ICM-42688-P configuration.

    ``bus`` (1): ``/dev/i2c-<bus>``; ``address`` (0x68; 0x69 with AP_AD0 high); ``odr_hz``
    (200): one of 12.5, 25, 50, 100, 200, 500, 1000, ... 32000 (the FIFO holds 128 packets:
    0.64 s at 200 Hz, so read at least every ~0.5 s); ``gyro_fs_dps`` (500: a hand slew stays
    well inside, 65.5 LSB/dps); ``accel_fs_g`` (4: handling bumps do not clip);
    ``timestamp_resolution_us`` (1 or 16: 1 us wraps every 65.5 ms, 16 us every 1.05 s);
    ``startup_s`` (0.05: the gyro's start-up time with margin); ``filter_delay_s`` (0: the UI
    filter's group delay to subtract from sample times, when characterised); ``on_dropout``
    ("mark" returns the samples with the gap and keeps a `Dropout`, "raise" raises `ImuDropout`);
    ``clock_sync``: `ClockSyncOptions`.
    """

    bus: int = 1
    address: int = 0x68
    odr_hz: float = 200.0
    gyro_fs_dps: float = 500.0
    accel_fs_g: float = 4.0
    timestamp_resolution_us: int = 1
    startup_s: float = 0.05
    filter_delay_s: float = 0.0
    on_dropout: Literal["mark", "raise"] = "mark"
    clock_sync: ClockSyncOptions = field(default_factory=ClockSyncOptions)

    def validate(self) -> None:
        if float(self.odr_hz) not in ODR_CODE:
            raise ValueError(
                f"odr_hz {self.odr_hz} is not an ICM-42688-P rate; use one of {sorted(ODR_CODE)}"
            )
        if float(self.gyro_fs_dps) not in GYRO_FS_SEL:
            raise ValueError(f"gyro_fs_dps must be one of {sorted(GYRO_FS_SEL)}")
        if float(self.accel_fs_g) not in ACCEL_FS_SEL:
            raise ValueError(f"accel_fs_g must be one of {sorted(ACCEL_FS_SEL)}")
        if self.timestamp_resolution_us not in (1, 16):
            raise ValueError("timestamp_resolution_us must be 1 or 16")
        if self.on_dropout not in ("mark", "raise"):
            raise ValueError('on_dropout must be "mark" or "raise"')
        if not 0 <= self.address <= 0x7F:
            raise ValueError(f"address 0x{self.address:x} is not a 7-bit I2C address")


@dataclass
class Icm42688Stats:
    """Counters since open (diagnostics for health and the capture bundle)."""

    reads: int = 0
    packets: int = 0
    samples: int = 0
    empty_packets: int = 0
    corrupt_packets: int = 0
    invalid_samples: int = 0
    saturated_samples: int = 0
    lost_packets: int = 0
    overflows: int = 0
    dropouts: int = 0
    time_shifts: int = 0
    fifo_lost_pkt: int = 0  # the last FIFO_LOST_PKT register value


@dataclass(frozen=True)
class _Observation:
    """Per-slot decode of one FIFO read."""

    good: NDArray[np.bool_]
    valid: NDArray[np.bool_]
    ts16: I64
    accel_raw: NDArray[np.int32]
    gyro_raw: NDArray[np.int32]
    temp_raw: NDArray[np.int8]


class Icm42688Imu:
    """An `Imu` on an ICM-42688-P. ``bus``: an `smbus2.SMBus` (or anything with its methods,
    `SmbusLike`), owned from now on (``close`` closes it); ``now_ns``: the host's UTC clock;
    ``sleep_s``: how to wait (seconds); ``bus_name``: for messages (default
    ``/dev/i2c-<options.bus>``). Configures the chip at once (see the module docstring)."""

    name = "icm42688"

    def __init__(
        self,
        bus: SmbusLike,
        *,
        options: Icm42688Options = Icm42688Options(),
        now_ns: Callable[[], int] = time.time_ns,
        sleep_s: Callable[[float], None] = time.sleep,
        bus_name: str | None = None,
    ) -> None:
        options.validate()
        self.options = options
        self.rate_hz = float(options.odr_hz)
        self._bus: SmbusLike | None = bus
        self._addr = int(options.address)
        self._now_ns = now_ns
        self._sleep = sleep_s
        self._where = f"{bus_name or f'/dev/i2c-{options.bus}'} address 0x{self._addr:02x}"
        self._bank = -1
        self.stats = Icm42688Stats()
        self.dropouts: deque[Dropout] = deque(maxlen=1000)
        self.temperature_degC: float | None = None
        res = options.timestamp_resolution_us
        self._period_ticks = 1e6 / options.odr_hz / res
        self._period_ns = 1e9 / options.odr_hz
        self._sync = SensorClockSync(1000.0 * res, options.clock_sync)
        self._gyro_rad_s_per_lsb = options.gyro_fs_dps / 32768.0 * DEG
        self._accel_m_s2_per_lsb = options.accel_fs_g / 32768.0 * G0_M_S2
        self._fifo_s = (FIFO_SIZE_BYTES // PACKET3_BYTES) / options.odr_hz
        self._last_ts16: int | None = None
        self._last_ticks: int | None = None
        self._last_emitted_ticks: int | None = None
        self._last_emitted_ns: int | None = None
        self._lost_reg: int | None = None
        self._overflow_pending = False
        self._resync = False
        self._lock = threading.RLock()  # held by every sequence of bus transfers
        self.last_self_test: SelfTestResult | None = None
        self.last_self_test_t_ns: int | None = None
        try:
            with self._lock:
                self._configure()
        except BaseException:
            self._close_bus()
            raise

    # --- bus access ---------------------------------------------------------------------------

    def _bus_error(self, what: str, exc: OSError, *, at_open: bool = False) -> HalError:
        errno = exc.errno
        if errno == 121:  # EREMOTEIO: no ACK
            hint = (
                "the chip did not acknowledge: check its 3.3 V supply, the SDA/SCL wiring and "
                "pull-ups, and the address (AP_AD0 low 0x68, high 0x69; `i2cdetect -y "
                f"{self.options.bus}` lists what answers)"
            )
        elif errno == 110:  # ETIMEDOUT
            hint = "the bus timed out (SCL held low?): power-cycle the IMU and check the wiring"
        else:
            hint = "check the I2C bus (dtparam=i2c_arm=on) and the wiring"
        msg = f"ICM-42688-P at {self._where}: {what} failed ({exc}); {hint}"
        if at_open and errno in (121, 6, 19):  # EREMOTEIO, ENXIO, ENODEV
            return DeviceNotFound(msg)
        if errno == 110:
            return DeviceTimeout(msg)
        return HalError(msg)

    def _require_bus(self) -> SmbusLike:
        if self._bus is None:
            raise HalError(f"ICM-42688-P at {self._where} is closed; open a new one")
        return self._bus

    def _read_u8(self, reg: int, what: str) -> int:
        bus = self._require_bus()
        try:
            return int(bus.read_byte_data(self._addr, reg)) & 0xFF
        except OSError as exc:
            raise self._bus_error(what, exc) from exc

    def _read_block(self, reg: int, length: int, what: str) -> list[int]:
        bus = self._require_bus()
        try:
            data = bus.read_i2c_block_data(self._addr, reg, length)
        except OSError as exc:
            raise self._bus_error(what, exc) from exc
        if len(data) != length:
            raise FrameCorrupt(
                f"ICM-42688-P at {self._where}: {what} returned {len(data)} bytes, asked for "
                f"{length}; check the I2C driver"
            )
        return [int(b) & 0xFF for b in data]

    def _write_u8(self, reg: int, value: int, what: str, *, verify: bool = True) -> None:
        bus = self._require_bus()
        try:
            bus.write_byte_data(self._addr, reg, value & 0xFF)
        except OSError as exc:
            raise self._bus_error(what, exc) from exc
        if verify:
            back = self._read_u8(reg, f"reading back {what}")
            if back != value & 0xFF:
                raise HalError(
                    f"ICM-42688-P at {self._where}: wrote 0x{value:02x} for {what}, read back "
                    f"0x{back:02x}; the bus is corrupting transfers (pull-ups, cable length, "
                    "bus speed) or the chip is not an ICM-42688-P"
                )

    def _update_bits(self, reg: int, mask: int, value: int, what: str) -> None:
        """Read-modify-write (keeps reserved bits at what the chip holds)."""
        old = self._read_u8(reg, f"reading {what}")
        self._write_u8(reg, (old & ~mask & 0xFF) | (value & mask), what)

    def _select_bank(self, bank: int) -> None:
        if bank != self._bank:
            self._write_u8(REG_BANK_SEL, bank, f"REG_BANK_SEL={bank}", verify=False)
            self._bank = bank

    # --- configuration ------------------------------------------------------------------------

    def _configure(self) -> None:
        o = self.options
        bus = self._require_bus()
        try:  # the first contact: a NACK here means nothing answers at this address
            bus.write_byte_data(self._addr, REG_BANK_SEL, 0)
            who = int(bus.read_byte_data(self._addr, WHO_AM_I)) & 0xFF
        except OSError as exc:
            raise self._bus_error("the first access (WHO_AM_I)", exc, at_open=True) from exc
        self._bank = 0
        self._check_who_am_i(who)
        self._write_u8(DEVICE_CONFIG, SOFT_RESET_CONFIG, "DEVICE_CONFIG soft reset", verify=False)
        self._sleep(SOFT_RESET_WAIT_S)
        self._bank = 0  # the reset selects bank 0
        status = self._read_u8(INT_STATUS, "reading INT_STATUS after reset")
        if not status & RESET_DONE_INT:
            log.warning("ICM-42688-P at %s: RESET_DONE_INT not set after soft reset", self._where)
        self._check_who_am_i(self._read_u8(WHO_AM_I, "reading WHO_AM_I after reset"))
        self._write_u8(
            INTF_CONFIG0,
            FIFO_COUNT_ENDIAN | SENSOR_DATA_ENDIAN | UI_SIFS_CFG_DISABLE_SPI,
            "INTF_CONFIG0",
        )
        self._update_bits(INTF_CONFIG1, CLKSEL_MASK | RTC_MODE, CLKSEL_PLL, "INTF_CONFIG1")
        odr = ODR_CODE[float(o.odr_hz)]
        self._write_u8(
            GYRO_CONFIG0, (GYRO_FS_SEL[float(o.gyro_fs_dps)] << FS_SEL_SHIFT) | odr, "GYRO_CONFIG0"
        )
        self._write_u8(
            ACCEL_CONFIG0,
            (ACCEL_FS_SEL[float(o.accel_fs_g)] << FS_SEL_SHIFT) | odr,
            "ACCEL_CONFIG0",
        )
        tmst = TMST_EN | (TMST_RES if o.timestamp_resolution_us == 16 else 0)
        self._update_bits(
            TMST_CONFIG,
            TMST_TO_REGS_EN | TMST_RES | TMST_DELTA_EN | TMST_FSYNC_EN | TMST_EN,
            tmst,
            "TMST_CONFIG",
        )
        self._write_u8(
            FIFO_CONFIG1,
            FIFO_RESUME_PARTIAL_RD
            | FIFO_TMST_FSYNC_EN
            | FIFO_TEMP_EN
            | FIFO_GYRO_EN
            | FIFO_ACCEL_EN,
            "FIFO_CONFIG1",
        )
        self._start_fifo()
        self._write_u8(PWR_MGMT0, GYRO_MODE_LN | ACCEL_MODE_LN, "PWR_MGMT0", verify=False)
        self._sleep(PWR_MGMT0_QUIET_S)
        back = self._read_u8(PWR_MGMT0, "reading back PWR_MGMT0")
        if back & 0x0F != GYRO_MODE_LN | ACCEL_MODE_LN:
            raise HalError(
                f"ICM-42688-P at {self._where}: PWR_MGMT0 reads 0x{back:02x} after setting "
                "low-noise gyro + accel; the chip refused (supply too low?) or the bus corrupts"
            )
        self._sleep(o.startup_s)
        log.info(
            "ICM-42688-P at %s: %g Hz, +-%g dps, +-%g g, FIFO %.2f s",
            self._where,
            o.odr_hz,
            o.gyro_fs_dps,
            o.accel_fs_g,
            self._fifo_s,
        )

    def _check_who_am_i(self, who: int) -> None:
        if who != WHO_AM_I_ICM42688P:
            raise DeviceNotFound(
                f"no ICM-42688-P at {self._where}: WHO_AM_I reads 0x{who:02x}, expected "
                f"0x{WHO_AM_I_ICM42688P:02x}; another chip answers at this address (check the "
                "part fitted and imu.i2c_address)"
            )

    def _start_fifo(self) -> None:
        self._update_bits(FIFO_CONFIG, FIFO_MODE_MASK, FIFO_MODE_STREAM, "FIFO_CONFIG")
        self._write_u8(SIGNAL_PATH_RESET, FIFO_FLUSH, "SIGNAL_PATH_RESET FIFO_FLUSH", verify=False)

    # --- reading ------------------------------------------------------------------------------

    def read(self) -> ImuSamples | None:
        """Every sample the FIFO holds (see the module docstring for timing and dropouts).
        Waits for a self-test running in another thread to finish (the driver's lock)."""
        with self._lock:
            return self._read_locked()

    def _read_locked(self) -> ImuSamples | None:
        self._require_bus()
        self._select_bank(0)
        t0 = self._now_ns()
        raw = self._read_block(FIFO_COUNTH, 2, "reading FIFO_COUNTH/FIFO_COUNTL")
        t1 = self._now_ns()
        count = (raw[0] << 8) | raw[1]
        status = self._read_u8(INT_STATUS, "reading INT_STATUS")
        lost_b = self._read_block(FIFO_LOST_PKT0, 2, "reading FIFO_LOST_PKT0/1")
        lost_reg = lost_b[0] | (lost_b[1] << 8)
        self.stats.reads += 1
        self.stats.fifo_lost_pkt = lost_reg
        overflow = bool(status & FIFO_FULL_INT) or (
            self._lost_reg is not None and lost_reg != self._lost_reg
        )
        self._lost_reg = lost_reg
        self._overflow_pending |= overflow
        if count > FIFO_SIZE_BYTES + PACKET3_BYTES:
            raise FrameCorrupt(
                f"ICM-42688-P at {self._where}: FIFO_COUNT reads {count} bytes, more than the "
                f"{FIFO_SIZE_BYTES}-byte FIFO; the bus corrupts reads (check pull-ups and wiring)"
            )
        n = count // PACKET3_BYTES
        if n == 0:
            return None
        data = self._read_fifo(n * PACKET3_BYTES)
        return self._decode(data, t0=t0, t1=t1)

    def _read_fifo(self, nbytes: int) -> bytes:
        out = bytearray()
        while len(out) < nbytes:
            chunk = min(I2C_BLOCK_MAX, nbytes - len(out))
            out.extend(self._read_block(FIFO_DATA, chunk, "reading FIFO_DATA"))
        return bytes(out)

    @staticmethod
    def _split(data: bytes) -> _Observation:
        pk = np.frombuffer(data, dtype=np.uint8).reshape(-1, PACKET3_BYTES)
        header = pk[:, 0]
        good = (header & HEADER_KIND_MASK) == PACKET3_HEADER
        hi = pk[:, 1:13:2].astype(np.int32)
        lo = pk[:, 2:13:2].astype(np.int32)
        words = (hi << 8) | lo
        words = np.where(words >= 32768, words - 65536, words).astype(np.int32)
        accel_raw, gyro_raw = words[:, 0:3], words[:, 3:6]
        invalid = (accel_raw == INVALID_SAMPLE).any(axis=1) | (gyro_raw == INVALID_SAMPLE).any(
            axis=1
        )
        ts16 = (pk[:, 14].astype(np.int64) << 8) | pk[:, 15].astype(np.int64)
        return _Observation(
            good=good,
            valid=good & ~invalid,
            ts16=ts16,
            accel_raw=accel_raw,
            gyro_raw=gyro_raw,
            temp_raw=pk[:, 13].view(np.int8),
        )

    def _decode(self, data: bytes, *, t0: int, t1: int) -> ImuSamples | None:
        obs = self._split(data)
        n = len(obs.good)
        header = np.frombuffer(data[::PACKET3_BYTES], dtype=np.uint8)
        empty = (header & HEADER_MSG) != 0
        st = self.stats
        st.packets += n
        st.empty_packets += int(empty.sum())
        corrupt = ~obs.good & ~empty
        if corrupt.any():
            st.corrupt_packets += int(corrupt.sum())
            log.warning(
                "ICM-42688-P at %s: %d corrupt FIFO packets skipped (header 0x%02x, expected "
                "0x%02x)",
                self._where,
                int(corrupt.sum()),
                int(header[corrupt][0]),
                PACKET3_HEADER,
            )
        st.invalid_samples += int((obs.good & ~obs.valid).sum())

        # unwrap the 16-bit timestamps of the packets with a trusted header
        good_idx = np.flatnonzero(obs.good)
        if good_idx.size == 0:
            return None
        ticks = np.zeros(n, dtype=np.int64)
        trusted = np.zeros(n, dtype=bool)
        first = int(good_idx[0])
        ticks[first] = self._first_ticks(int(obs.ts16[first]), first, n, t0=t0, t1=t1)
        trusted[first] = True
        last_i = first
        for i in good_idx[1:]:
            i = int(i)
            d = (int(obs.ts16[i]) - int(obs.ts16[last_i])) % TIMESTAMP_WRAP
            if d < 0.5 * self._period_ticks * (i - last_i):
                st.corrupt_packets += 1  # a header that passed but a timestamp that did not
                continue
            ticks[i] = ticks[last_i] + d
            trusted[i] = True
            last_i = i
        newest = last_i

        # the read's timing bounds on the newest trusted packet
        behind = n - 1 - newest
        p_ns = self._period_ticks * self._sync.ns_per_tick
        margin = RATE_MARGIN_FITTED if self._sync.fitted else self.options.clock_sync.max_rate_error
        p_max, p_min = p_ns * (1.0 + margin), p_ns * (1.0 - margin)
        self._sync.observe(
            int(ticks[newest]),
            upper_ns=t1 - int(p_min * behind),
            lower_ns=t0 - int(p_max * (1 + behind)),
        )
        self._last_ts16 = int(obs.ts16[newest])
        self._last_ticks = int(ticks[newest])

        keep = trusted & obs.valid
        gyro_raw = obs.gyro_raw[keep]
        accel_raw = obs.accel_raw[keep]
        st.saturated_samples += int(
            ((np.abs(gyro_raw) >= SATURATED_LSB).any(axis=1)
             | (np.abs(accel_raw) >= SATURATED_LSB).any(axis=1)).sum()
        )  # fmt: skip
        if keep.any():
            self.temperature_degC = float(
                obs.temp_raw[keep][-1] / FIFO_TEMP_LSB_PER_DEGC + TEMP_OFFSET_DEGC
            )
        kept_ticks = ticks[keep]
        kept_slots = np.flatnonzero(keep)
        dropouts = self._find_dropouts(kept_ticks, kept_slots, obs, empty)
        self._overflow_pending = False
        self._resync = False
        if kept_ticks.size == 0:
            self._report(dropouts, None)
            return None
        t_ns = self._sync.to_utc_ns(kept_ticks) - round(self.options.filter_delay_s * 1e9)
        if self._last_emitted_ns is not None and t_ns[0] <= self._last_emitted_ns:
            gap_ns = (kept_ticks[0] - (self._last_emitted_ticks or 0)) * self._sync.ns_per_tick
            shift = self._last_emitted_ns + max(1, round(gap_ns)) - int(t_ns[0])
            t_ns = t_ns + shift
            st.time_shifts += 1
            log.debug("ICM-42688-P: batch shifted %d ns to keep times increasing", shift)
        # Dropout ends: the UTC of the delivered samples on either side of each gap
        known = dict(zip(kept_ticks.tolist(), t_ns.tolist(), strict=True))
        if self._last_emitted_ticks is not None and self._last_emitted_ns is not None:
            known[self._last_emitted_ticks] = self._last_emitted_ns
        dropouts = [
            Dropout(
                start_ns=known[d.start_ns],
                end_ns=known[d.end_ns],
                lost_samples=d.lost_samples,
                reason=d.reason,
            )
            for d in dropouts
        ]
        self._last_emitted_ticks = int(kept_ticks[-1])
        self._last_emitted_ns = int(t_ns[-1])
        samples = samples_from_rows(
            t_ns, gyro_raw * self._gyro_rad_s_per_lsb, accel_raw * self._accel_m_s2_per_lsb
        )
        st.samples += len(samples)
        self._report(dropouts, samples)
        return samples

    def _first_ticks(self, ts16: int, slot: int, n: int, *, t0: int, t1: int) -> int:
        """Unwrapped ticks of this read's first trusted packet (see the module docstring)."""
        if self._last_ticks is None or self._last_ts16 is None:
            return ts16  # the first read: the origin is arbitrary
        d = (ts16 - self._last_ts16) % TIMESTAMP_WRAP
        continuity = self._last_ticks + d
        if not self._sync.ready:
            return continuity
        # where the host clock puts this packet: the newest sampled within a period before the
        # count latched (between t0 and t1), this one (n - 1 - slot) periods earlier
        t_est = (t0 + t1) // 2 - int(self._period_ns * (0.5 + (n - 1 - slot)))
        est = self._sync.ticks_at(t_est)
        by_host = ts16 + TIMESTAMP_WRAP * round((est - ts16) / TIMESTAMP_WRAP)
        while by_host <= self._last_ticks:
            by_host += TIMESTAMP_WRAP
        if self._overflow_pending or self._resync or d == 0:
            return by_host
        if by_host != continuity:
            log.warning(
                "ICM-42688-P at %s: timestamps say %d ticks since the last read, the host clock "
                "%d: packets were lost without FIFO_FULL_INT; taking the host clock's",
                self._where,
                d,
                by_host - self._last_ticks,
            )
            return by_host
        return continuity

    def _find_dropouts(
        self, kept_ticks: I64, kept_slots: NDArray[np.intp], obs: _Observation, empty: NDArray
    ) -> list[Dropout]:
        """Gaps > 1.5 periods between delivered samples; ``start_ns``/``end_ns`` hold ticks here
        (turned into UTC by the caller)."""
        out: list[Dropout] = []
        if kept_ticks.size == 0:
            return out
        prev_ticks = None if self._resync else self._last_emitted_ticks
        ticks = kept_ticks if prev_ticks is None else np.concatenate([[prev_ticks], kept_ticks])
        slots = kept_slots if prev_ticks is None else np.concatenate([[-1], kept_slots])
        steps = np.diff(ticks)
        for j in np.flatnonzero(steps > 1.5 * self._period_ticks + 1):  # + 1 tick: rounding
            missing = round(steps[j] / self._period_ticks) - 1
            a, b = int(slots[j]), int(slots[j + 1])
            skipped = np.zeros(len(obs.good), dtype=bool)
            skipped[max(a + 1, 0) : b] = True
            n_corrupt = int((skipped & ~obs.good & ~empty).sum())
            n_invalid = int((skipped & obs.good & ~obs.valid).sum())
            lost = max(missing - n_corrupt - n_invalid, 0)
            parts = []
            if lost:
                self.stats.lost_packets += lost
                parts.append(
                    f"{lost} samples lost in the FIFO (it holds {self._fifo_s:.2f} s at "
                    f"{self.rate_hz:g} Hz: read it more often)"
                )
            if n_corrupt:
                parts.append(f"{n_corrupt} corrupt packets (check the I2C wiring)")
            if n_invalid:
                parts.append(f"{n_invalid} invalid samples (a sensor restarted?)")
            out.append(
                Dropout(
                    start_ns=int(ticks[j]),
                    end_ns=int(ticks[j + 1]),
                    lost_samples=int(missing),
                    reason="; ".join(parts) or "samples missing",
                )
            )
        if out and self._overflow_pending:
            self.stats.overflows += 1
        return out

    def _report(self, dropouts: list[Dropout], samples: ImuSamples | None) -> None:
        if not dropouts:
            return
        self.stats.dropouts += len(dropouts)
        self.dropouts.extend(dropouts)
        msg = "IMU dropout: " + "; ".join(
            f"{d.lost_samples} samples ({d.duration_s * 1e3:.1f} ms gap) at {d.start_ns} ns: "
            f"{d.reason}"
            for d in dropouts
        )
        log.warning("ICM-42688-P at %s: %s", self._where, msg)
        if self.options.on_dropout == "raise":
            raise ImuDropout(msg, dropouts=dropouts, samples=samples)

    # --- self-test ----------------------------------------------------------------------------

    def self_test(self) -> SelfTestResult:
        """The chip's self-test against its factory codes (module docstring); keep the device
        still. Restores the configuration; the FIFO restarts afterwards. Holds the driver's
        lock throughout (a concurrent `read` waits); the result is kept in
        ``last_self_test``, also when the self-test raised (a bus error: `HalError`)."""
        with self._lock:
            t_ns = self._now_ns()
            try:
                result = self._self_test_locked()
            except HalError as exc:
                failed = SelfTestResult(ok=False, details={}, reason=str(exc))
                self.last_self_test, self.last_self_test_t_ns = failed, t_ns
                raise
            self.last_self_test, self.last_self_test_t_ns = result, t_ns
            return result

    def _self_test_locked(self) -> SelfTestResult:
        self._require_bus()
        self._select_bank(0)
        saved_regs = (
            FIFO_CONFIG, GYRO_CONFIG0, ACCEL_CONFIG0, GYRO_CONFIG1, ACCEL_CONFIG1,
            GYRO_ACCEL_CONFIG0, SELF_TEST_CONFIG, PWR_MGMT0,
        )  # fmt: skip
        saved = {r: self._read_u8(r, f"saving register 0x{r:02x}") for r in saved_regs}
        try:
            return self._run_self_test()
        finally:
            self._select_bank(0)
            self._write_u8(SELF_TEST_CONFIG, 0, "SELF_TEST_CONFIG")
            for r in saved_regs[1:-1]:
                self._write_u8(r, saved[r], f"restoring register 0x{r:02x}")
            self._write_u8(PWR_MGMT0, saved[PWR_MGMT0], "PWR_MGMT0", verify=False)
            self._sleep(max(PWR_MGMT0_QUIET_S, self.options.startup_s))
            self._write_u8(FIFO_CONFIG, saved[FIFO_CONFIG], "restoring FIFO_CONFIG")
            self._write_u8(SIGNAL_PATH_RESET, FIFO_FLUSH, "FIFO_FLUSH", verify=False)
            self._resync = True

    def _run_self_test(self) -> SelfTestResult:
        self._update_bits(FIFO_CONFIG, FIFO_MODE_MASK, FIFO_MODE_BYPASS, "FIFO_CONFIG (bypass)")
        odr = ODR_CODE[ST_ODR_HZ]
        self._write_u8(
            GYRO_CONFIG0, (GYRO_FS_SEL[ST_GYRO_FS_DPS] << FS_SEL_SHIFT) | odr, "GYRO_CONFIG0 (ST)"
        )
        self._write_u8(
            ACCEL_CONFIG0,
            (ACCEL_FS_SEL[ST_ACCEL_FS_G] << FS_SEL_SHIFT) | odr,
            "ACCEL_CONFIG0 (ST)",
        )
        self._update_bits(GYRO_CONFIG1, GYRO_UI_FILT_ORD_MASK, GYRO_UI_FILT_ORD_3RD, "GYRO_CONFIG1")
        self._update_bits(
            ACCEL_CONFIG1, ACCEL_UI_FILT_ORD_MASK, ACCEL_UI_FILT_ORD_3RD, "ACCEL_CONFIG1"
        )
        self._write_u8(
            GYRO_ACCEL_CONFIG0,
            (UI_FILT_BW_ODR_DIV_10 << 4) | UI_FILT_BW_ODR_DIV_10,
            "GYRO_ACCEL_CONFIG0",
        )
        self._write_u8(PWR_MGMT0, GYRO_MODE_LN | ACCEL_MODE_LN, "PWR_MGMT0", verify=False)
        self._sleep(PWR_MGMT0_QUIET_S)

        self._sleep(ST_GYRO_ON_SETTLE_S)
        g_off = self._average(GYRO_DATA_X1)
        self._write_u8(SELF_TEST_CONFIG, EN_GX_ST | EN_GY_ST | EN_GZ_ST, "SELF_TEST_CONFIG (gyro)")
        self._sleep(ST_GYRO_ST_SETTLE_S)
        g_on = self._average(GYRO_DATA_X1)
        self._write_u8(SELF_TEST_CONFIG, 0, "SELF_TEST_CONFIG off")

        self._sleep(ST_ACCEL_SETTLE_S)
        a_off = self._average(ACCEL_DATA_X1)
        self._write_u8(
            SELF_TEST_CONFIG,
            EN_AX_ST | EN_AY_ST | EN_AZ_ST | ACCEL_ST_POWER,
            "SELF_TEST_CONFIG (accel)",
        )
        self._sleep(ST_ACCEL_SETTLE_S)
        a_on = self._average(ACCEL_DATA_X1)
        self._write_u8(SELF_TEST_CONFIG, 0, "SELF_TEST_CONFIG off")

        self._select_bank(1)
        g_codes = self._read_block(XG_ST_DATA, 3, "reading XG/YG/ZG_ST_DATA (bank 1)")
        self._select_bank(2)
        a_codes = self._read_block(XA_ST_DATA, 3, "reading XA/YA/ZA_ST_DATA (bank 2)")
        self._select_bank(0)
        return judge_self_test(g_off, g_on, g_codes, a_off, a_on, a_codes)

    def _average(self, first_reg: int) -> F64:
        """Mean of ``ST_SAMPLES`` fresh samples (DATA_RDY_INT) of 3 int16 big-endian registers."""
        acc = np.zeros(3)
        got = 0
        poll_s = 0.5 / ST_ODR_HZ
        t_limit = self._now_ns() + int((ST_SAMPLES / ST_ODR_HZ * 3 + 0.5) * 1e9)
        while got < ST_SAMPLES:
            if self._read_u8(INT_STATUS, "polling INT_STATUS (self-test)") & DATA_RDY_INT:
                b = self._read_block(first_reg, 6, "reading sensor data (self-test)")
                v = np.array([(b[0] << 8) | b[1], (b[2] << 8) | b[3], (b[4] << 8) | b[5]])
                acc += np.where(v >= 32768, v - 65536, v)
                got += 1
            else:
                self._sleep(poll_s)
            if self._now_ns() > t_limit:
                raise DeviceTimeout(
                    f"ICM-42688-P at {self._where}: DATA_RDY_INT stopped during the self-test "
                    f"({got} of {ST_SAMPLES} samples); power-cycle the IMU"
                )
        return acc / ST_SAMPLES

    def close(self) -> None:
        """Sensors off (best effort) and the bus closed; a second call does nothing. Waits for
        a read or self-test in another thread to finish."""
        with self._lock:
            if self._bus is None:
                return
            try:
                self._select_bank(0)
                self._bus.write_byte_data(self._addr, PWR_MGMT0, 0)
            except (OSError, HalError) as exc:
                log.debug("ICM-42688-P at %s: could not power down on close: %s", self._where, exc)
            self._close_bus()

    def _close_bus(self) -> None:
        bus, self._bus = self._bus, None
        if bus is not None:
            try:
                bus.close()
            except OSError as exc:
                log.debug("closing %s: %s", self._where, exc)


def st_otp_lsb(code: int, fs_sel: int) -> float:
    """Factory self-test response (LSB at the full-scale code ``fs_sel``) from its stored
    code: 2620 / 2^(3 - fs_sel) * 1.01^(code - 1); 0 for an unprogrammed code."""
    if code == 0:
        return 0.0
    return ST_OTP_BASE_LSB / 2.0 ** (3 - fs_sel) * 1.01 ** (code - 1)


def judge_self_test(
    gyro_off_lsb: F64,
    gyro_on_lsb: F64,
    gyro_codes: Sequence[int],
    accel_off_lsb: F64,
    accel_on_lsb: F64,
    accel_codes: Sequence[int],
) -> SelfTestResult:
    """Apply the self-test limits (module docstring) to averaged outputs at the self-test full
    scales (+-250 dps, +-4 g; LSB) and the factory codes; details in dps, g and ratios."""
    g_lsb_per_dps = 32768.0 / ST_GYRO_FS_DPS
    a_lsb_per_g = 32768.0 / ST_ACCEL_FS_G
    details: dict[str, float] = {}
    limits: dict[str, tuple[float | None, float | None]] = {}
    problems: list[str] = []
    for i, ax in enumerate("xyz"):
        limits[f"gyro_{ax}_offset_dps"] = (-ST_GYRO_MAX_OFFSET_DPS, ST_GYRO_MAX_OFFSET_DPS)
        resp = abs(float(gyro_on_lsb[i] - gyro_off_lsb[i]))
        otp = st_otp_lsb(int(gyro_codes[i]), GYRO_FS_SEL[ST_GYRO_FS_DPS])
        off_dps = float(gyro_off_lsb[i]) / g_lsb_per_dps
        details[f"gyro_{ax}_response_dps"] = resp / g_lsb_per_dps
        details[f"gyro_{ax}_factory_dps"] = otp / g_lsb_per_dps
        details[f"gyro_{ax}_offset_dps"] = off_dps
        if otp > 0:
            ratio = resp / otp
            details[f"gyro_{ax}_ratio"] = ratio
            limits[f"gyro_{ax}_ratio"] = (ST_GYRO_MIN_RATIO, None)
            if ratio <= ST_GYRO_MIN_RATIO:
                problems.append(
                    f"gyro {ax} responds {ratio:.2f} x its factory value (needs > "
                    f"{ST_GYRO_MIN_RATIO}): the gyro is damaged, replace the IMU"
                )
        else:
            limits[f"gyro_{ax}_response_dps"] = (ST_GYRO_MIN_DPS, None)
            if resp / g_lsb_per_dps < ST_GYRO_MIN_DPS:
                problems.append(
                    f"gyro {ax} responds {resp / g_lsb_per_dps:.1f} dps (needs >= "
                    f"{ST_GYRO_MIN_DPS:g} dps without a factory code): replace the IMU"
                )
        if abs(off_dps) > ST_GYRO_MAX_OFFSET_DPS:
            problems.append(
                f"gyro {ax} reads {off_dps:.1f} dps at rest (limit +-{ST_GYRO_MAX_OFFSET_DPS:g}): "
                "keep the device still during the self-test and retry"
            )
    for i, ax in enumerate("xyz"):
        resp = abs(float(accel_on_lsb[i] - accel_off_lsb[i]))
        otp = st_otp_lsb(int(accel_codes[i]), ACCEL_FS_SEL[ST_ACCEL_FS_G])
        details[f"accel_{ax}_response_g"] = resp / a_lsb_per_g
        details[f"accel_{ax}_factory_g"] = otp / a_lsb_per_g
        if otp > 0:
            ratio = resp / otp
            details[f"accel_{ax}_ratio"] = ratio
            limits[f"accel_{ax}_ratio"] = (ST_ACCEL_MIN_RATIO, ST_ACCEL_MAX_RATIO)
            if not ST_ACCEL_MIN_RATIO < ratio < ST_ACCEL_MAX_RATIO:
                problems.append(
                    f"accelerometer {ax} responds {ratio:.2f} x its factory value (needs "
                    f"{ST_ACCEL_MIN_RATIO}..{ST_ACCEL_MAX_RATIO}): replace the IMU"
                )
        else:
            limits[f"accel_{ax}_response_g"] = (ST_ACCEL_MIN_MG / 1e3, ST_ACCEL_MAX_MG / 1e3)
            mg = 1000.0 * resp / a_lsb_per_g
            if not ST_ACCEL_MIN_MG <= mg <= ST_ACCEL_MAX_MG:
                problems.append(
                    f"accelerometer {ax} responds {mg:.0f} mg (needs {ST_ACCEL_MIN_MG:g}.."
                    f"{ST_ACCEL_MAX_MG:g} mg without a factory code): replace the IMU"
                )
    if problems:
        return SelfTestResult(ok=False, details=details, reason="; ".join(problems), limits=limits)
    return SelfTestResult(ok=True, details=details, limits=limits)


def open_icm42688(
    options: Icm42688Options = Icm42688Options(),
    *,
    now_ns: Callable[[], int] = time.time_ns,
    sleep_s: Callable[[float], None] = time.sleep,
) -> Icm42688Imu:
    """Open ``/dev/i2c-<options.bus>`` with smbus2 and configure the chip."""
    options.validate()
    try:
        import smbus2
    except ImportError as exc:
        raise HalError(
            "smbus2 is not installed: install horizon-nav with its dependencies"
        ) from exc
    path = f"/dev/i2c-{options.bus}"
    try:
        bus = smbus2.SMBus(options.bus)
    except FileNotFoundError as exc:
        raise DeviceNotFound(
            f"no I2C bus {path}: enable it (dtparam=i2c_arm=on in /boot/firmware/config.txt) or "
            "set imu.i2c_bus"
        ) from exc
    except PermissionError as exc:
        raise HalError(f"no permission to open {path}: add the service user to group i2c") from exc
    except OSError as exc:
        raise HalError(f"cannot open {path}: {exc}") from exc
    return Icm42688Imu(bus, options=options, now_ns=now_ns, sleep_s=sleep_s, bus_name=path)
