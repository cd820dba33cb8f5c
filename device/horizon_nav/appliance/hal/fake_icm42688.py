"""A fake I2C bus holding an ICM-42688-P: the hardware stand-in for the driver's bus-level tests.

`FakeIcm42688Bus` has the `smbus2.SMBus` methods the driver uses (``read_byte_data``,
``write_byte_data``, ``read_i2c_block_data``, ``write_i2c_block_data``, ``close``) and behaves
like the chip as the datasheet (TDK DS-000347) describes it. It is written from that description
alone, with its own register constants, and shares no code with the driver, so a test of the
driver against it checks the driver's reading of the datasheet against a second one.

What it models:

* register banks (``REG_BANK_SEL`` at 0x76 in every bank), reset values of the registers the
  driver touches, ``WHO_AM_I`` (0x47, or any value for the wrong-chip case);
* ``DEVICE_CONFIG.SOFT_RESET_CONFIG``: registers back to reset, FIFO emptied, sensors off,
  ``INT_STATUS.RESET_DONE_INT`` set, and the chip deaf (NACK) for 1 ms;
* ``PWR_MGMT0``: the gyro (30 ms) and accelerometer (10 ms) start up, delivering -32768 ("no
  data") meanwhile; a register write within 200 us of leaving OFF is a recorded violation;
* sampling at the configured ODR in sensor time; the sensor clock runs ``sensor_clock_ppm`` off
  the host clock and its timestamp counter (1 or 16 us, ``TMST_CONFIG.TMST_RES``) is free-running
  from ``timestamp_start_us``;
* the 2048-byte FIFO in bypass, stream (oldest packet dropped when full) or stop-on-full mode
  (new packets dropped), ``FIFO_LOST_PKT0/1`` counting what was dropped, ``INT_STATUS.
  FIFO_FULL_INT`` (clear on read), ``FIFO_COUNTH`` latching the count (bytes or records, either
  endianness), ``FIFO_DATA`` popping bytes (0xFF when empty), ``FIFO_RESUME_PARTIAL_RD``,
  ``SIGNAL_PATH_RESET.FIFO_FLUSH``; packets 1, 2 (8 bytes, one sensor) and 3 (16 bytes: header,
  accel, gyro, temperature int8, 16-bit timestamp), ``HEADER_ODR_*`` set on the first packet
  after an ODR change; 20-bit packets (``FIFO_HIRES_EN``) are not modelled (a violation);
* the data registers (``TEMP_DATA1``.. ``GYRO_DATA_Z0``) and ``INT_STATUS.DATA_RDY_INT``;
* the self-test: ``SELF_TEST_CONFIG.EN_G*_ST`` add each gyro axis's response, ``EN_A*_ST`` with
  ``ACCEL_ST_POWER`` each accelerometer axis's; the response is the factory value encoded by
  the codes in bank 1 ``XG_ST_DATA``.. and bank 2 ``XA_ST_DATA``.. (2620 / 2^(3 - FS_SEL) *
  1.01^(code - 1) LSB at +-250 dps / +-4 g), times ``gyro_st_gain`` / ``accel_st_gain`` (1: a
  healthy chip; 0.3 on an axis: a failing one);
* the I2C bus: each transfer takes bus time (9 bits a byte at ``bus_hz``), advancing the clock;
  faults: NACK as ``OSError(121, 'Remote I/O error')`` like Linux (``nack``, ``nack_after``, a
  wrong address), a corrupt packet header (``corrupt_next_headers``);
* a transaction log: every transfer in ``transfers_log`` (`BusTransfer`: the calling thread,
  the operation, the bank, the register, the bytes), and ``on_transfer`` called with each
  before it happens (a test can hold one thread mid-sequence there), so tests can check that
  two threads' sequences of transfers never interleave. The fake itself is not thread-safe:
  like the real bus, it relies on the driver to serialise its users.

The truth is a callable ``truth(t_ns) -> (gyro_rad_s (3,), accel_m_s2 (3,))`` evaluated at the
true UTC instant of each sample (``t_ns`` of the host clock the fake shares with the test).
Every sample it makes is kept in ``emitted`` (`EmittedSample`: true time, timestamp, truth, raw
LSB), so a test can compare what the driver returns with what the chip saw.
"""

from __future__ import annotations

import math
import threading
from collections import deque
from collections.abc import Callable, Sequence
from dataclasses import dataclass
from typing import Protocol

import numpy as np
from numpy.typing import ArrayLike, NDArray

# Register addresses (DS-000347 register map), written out again here on purpose.
_BANK_SEL = 0x76
_B0_DEVICE_CONFIG = 0x11
_B0_FIFO_CONFIG = 0x16
_B0_TEMP_DATA1 = 0x1D
_B0_GYRO_DATA_Z0 = 0x2A
_B0_INT_STATUS = 0x2D
_B0_FIFO_COUNTH = 0x2E
_B0_FIFO_COUNTL = 0x2F
_B0_FIFO_DATA = 0x30
_B0_SIGNAL_PATH_RESET = 0x4B
_B0_INTF_CONFIG0 = 0x4C
_B0_INTF_CONFIG1 = 0x4D
_B0_PWR_MGMT0 = 0x4E
_B0_GYRO_CONFIG0 = 0x4F
_B0_ACCEL_CONFIG0 = 0x50
_B0_GYRO_CONFIG1 = 0x51
_B0_GYRO_ACCEL_CONFIG0 = 0x52
_B0_ACCEL_CONFIG1 = 0x53
_B0_TMST_CONFIG = 0x54
_B0_FIFO_CONFIG1 = 0x5F
_B0_FIFO_LOST_PKT0 = 0x6C
_B0_FIFO_LOST_PKT1 = 0x6D
_B0_SELF_TEST_CONFIG = 0x70
_B0_WHO_AM_I = 0x75
_B1_XG_ST_DATA = 0x5F
_B2_XA_ST_DATA = 0x3B

# Reset values (register map "Reset value" column) of what the driver reads or modifies.
_RESET_B0 = {
    0x13: 0x05,  # DRIVE_CONFIG
    _B0_INTF_CONFIG0: 0x30,
    _B0_INTF_CONFIG1: 0x91,
    _B0_GYRO_CONFIG0: 0x06,
    _B0_ACCEL_CONFIG0: 0x06,
    _B0_GYRO_CONFIG1: 0x16,
    _B0_GYRO_ACCEL_CONFIG0: 0x11,
    _B0_ACCEL_CONFIG1: 0x0D,
    _B0_TMST_CONFIG: 0x23,
    0x64: 0x10,  # INT_CONFIG1
}

_ODR_HZ = {
    0x1: 32000.0, 0x2: 16000.0, 0x3: 8000.0, 0x4: 4000.0, 0x5: 2000.0, 0x6: 1000.0, 0x7: 200.0,
    0x8: 100.0, 0x9: 50.0, 0xA: 25.0, 0xB: 12.5, 0xC: 6.25, 0xD: 3.125, 0xE: 1.5625, 0xF: 500.0,
}  # fmt: skip
_GYRO_FS_DPS = (2000.0, 1000.0, 500.0, 250.0, 125.0, 62.5, 31.25, 15.625)  # by GYRO_FS_SEL
_ACCEL_FS_G = (16.0, 8.0, 4.0, 2.0)  # by ACCEL_FS_SEL (codes 4..7 reserved)
_G0 = 9.80665
_FIFO_BYTES = 2048
_GYRO_STARTUP_S = 0.030
_ACCEL_STARTUP_S = 0.010
_RESET_DEAF_S = 0.001
_PWR_QUIET_S = 200e-6
_GYRO_ST_SETTLE_S = 0.050
_ACCEL_ST_SETTLE_S = 0.010
_NO_DATA = -32768
EREMOTEIO = 121


class FakeBusClock(Protocol):
    """What the fake needs of the clock it shares with the test (`SimClock` has it)."""

    def now_ns(self) -> int: ...

    def advance(self, seconds: float) -> None: ...


Truth = Callable[[int], tuple[ArrayLike, ArrayLike]]


@dataclass(frozen=True)
class EmittedSample:
    """One sample the fake chip took: ``t_ns`` its true UTC instant, ``timestamp`` the 16-bit
    FIFO timestamp it carried, the truth at ``t_ns`` and the raw LSB it output (after noise and
    the self-test response; -32768 while starting), and whether it went into the FIFO."""

    t_ns: int
    timestamp: int
    gyro_rad_s: NDArray[np.float64]
    accel_m_s2: NDArray[np.float64]
    gyro_lsb: tuple[int, ...]
    accel_lsb: tuple[int, ...]
    in_fifo: bool


@dataclass(frozen=True)
class BusTransfer:
    """One I2C transfer the fake saw: ``thread`` (`threading.get_ident` of the caller), ``op``
    ("read", "read_block", "write", "write_block"), the ``bank`` selected when it started,
    the first ``register`` and ``length`` data bytes."""

    thread: int
    op: str
    bank: int
    register: int
    length: int


def _st_lsb(code: int, fs_sel: int) -> float:
    """Factory self-test response encoded by ``code``, in LSB at full-scale code ``fs_sel``."""
    return 0.0 if code == 0 else 2620.0 / 2.0 ** (3 - fs_sel) * 1.01 ** (code - 1)


class FakeIcm42688Bus:
    """An I2C bus with one ICM-42688-P on it (see the module docstring).

    ``truth``: gyro rad/s and accel m/s^2 at a true UTC ns; ``clock``: the host clock shared
    with the driver (``now_ns``, ``advance``); ``address`` (0x68); ``who_am_i`` (0x47);
    ``sensor_clock_ppm``: how fast the chip's clock runs against the host's (+2000: 0.2 % fast);
    ``timestamp_start_us``: the timestamp counter at power-on (start near 65535 to wrap at
    once); ``gyro_st_codes`` / ``accel_st_codes``: factory self-test codes (bank 1 / bank 2);
    ``gyro_st_gain`` / ``accel_st_gain``: the actual response relative to the factory one per
    axis; ``bus_hz`` (400 kHz; None: transfers take no time); ``rng`` with
    ``gyro_noise_rad_s`` / ``accel_noise_m_s2``: white noise per sample (1 sigma);
    ``temperature_degC``.
    """

    def __init__(
        self,
        truth: Truth,
        clock: FakeBusClock,
        *,
        address: int = 0x68,
        who_am_i: int = 0x47,
        sensor_clock_ppm: float = 0.0,
        timestamp_start_us: int = 0,
        gyro_st_codes: Sequence[int] = (121, 126, 117),
        accel_st_codes: Sequence[int] = (108, 112, 104),
        gyro_st_gain: Sequence[float] = (1.0, 1.0, 1.0),
        accel_st_gain: Sequence[float] = (1.0, 1.0, 1.0),
        bus_hz: float | None = 400_000.0,
        rng: np.random.Generator | None = None,
        gyro_noise_rad_s: float = 0.0,
        accel_noise_m_s2: float = 0.0,
        temperature_degC: float = 25.0,
    ) -> None:
        self.truth = truth
        self.clock = clock
        self.address = address
        self.who_am_i = who_am_i
        self.sensor_clock_ppm = sensor_clock_ppm
        self.timestamp_start_us = timestamp_start_us
        self.gyro_st_codes = tuple(int(c) for c in gyro_st_codes)
        self.accel_st_codes = tuple(int(c) for c in accel_st_codes)
        self.gyro_st_gain = np.asarray(gyro_st_gain, dtype=np.float64)
        self.accel_st_gain = np.asarray(accel_st_gain, dtype=np.float64)
        self.bus_hz = bus_hz
        self.rng = rng
        self.gyro_noise_rad_s = gyro_noise_rad_s
        self.accel_noise_m_s2 = accel_noise_m_s2
        self.temperature_degC = temperature_degC
        # fault injection
        self.nack = False
        self.nack_after: int | None = None  # NACK once this many more transfers went through
        self._corrupt_headers: deque[int] = deque()
        # what tests inspect
        self.emitted: list[EmittedSample] = []
        self.writes: list[tuple[int, int, int]] = []  # (bank, register, value)
        self.violations: list[str] = []
        self.transfers = 0
        self.transfers_log: list[BusTransfer] = []
        self.on_transfer: Callable[[BusTransfer], None] | None = None
        self.lost_packets = 0
        self.closed = False
        self._power_on_ns = clock.now_ns()
        self._soft_reset(initial=True)

    # --- state --------------------------------------------------------------------------------

    def _soft_reset(self, *, initial: bool = False) -> None:
        self._regs = [bytearray(128) for _ in range(5)]
        for reg, value in _RESET_B0.items():
            self._regs[0][reg] = value
        self._regs[0][_B0_WHO_AM_I] = self.who_am_i & 0xFF
        self._regs[1][_B1_XG_ST_DATA : _B1_XG_ST_DATA + 3] = bytes(self.gyro_st_codes)
        self._regs[2][_B2_XA_ST_DATA : _B2_XA_ST_DATA + 3] = bytes(self.accel_st_codes)
        self._bank = 0
        self._fifo: deque[bytes] = deque()
        self._fifo_len = 0
        self._head_used = 0  # bytes of the head packet already read
        self._lost = 0
        self._int_status = 0 if initial else 0x10  # RESET_DONE_INT
        self._count_latch = 0
        self._latest = {"gyro": (_NO_DATA,) * 3, "accel": (_NO_DATA,) * 3, "temp": 0}
        now = self.clock.now_ns()
        self._deaf_until_ns = now if initial else now + round(_RESET_DEAF_S * 1e9)
        self._gyro_on_ns: int | None = None
        self._accel_on_ns: int | None = None
        self._quiet_until_ns = 0
        self._gyro_st_since: list[int | None] = [None, None, None]
        self._accel_st_since: list[int | None] = [None, None, None]
        self._grid_origin_ns: int | None = None  # sensor ns of sample 0 of the current grid
        self._next_k = 0
        self._odr_changed = False
        self._last_update_ns = now

    def _sensor_ns(self, host_ns: int) -> float:
        return (host_ns - self._power_on_ns) * (1.0 + self.sensor_clock_ppm * 1e-6)

    def _host_ns(self, sensor_ns: float) -> int:
        return self._power_on_ns + round(sensor_ns / (1.0 + self.sensor_clock_ppm * 1e-6))

    def _odr_hz(self) -> float | None:
        b0 = self._regs[0]
        g = _ODR_HZ.get(b0[_B0_GYRO_CONFIG0] & 0x0F)
        a = _ODR_HZ.get(b0[_B0_ACCEL_CONFIG0] & 0x0F)
        if self._gyro_on_ns is not None:
            return g
        return a if self._accel_on_ns is not None else None

    def _restart_grid(self) -> None:
        """Sampling restarts (power mode or ODR changed) at the current instant."""
        now = self.clock.now_ns()
        self._grid_origin_ns = self._sensor_ns(now) if self._odr_hz() else None
        self._next_k = 1
        self._odr_changed = True

    def _violate(self, what: str) -> None:
        if what not in self.violations:
            self.violations.append(what)

    # --- time passes --------------------------------------------------------------------------

    def _update(self) -> None:
        """Take every sample due by now (in order), into the data registers and the FIFO."""
        now = self.clock.now_ns()
        odr = self._odr_hz()
        if odr is None or self._grid_origin_ns is None:
            self._last_update_ns = now
            return
        period_sensor_ns = 1e9 / odr
        b0 = self._regs[0]
        differ = (b0[_B0_GYRO_CONFIG0] ^ b0[_B0_ACCEL_CONFIG0]) & 0x0F
        while True:
            s_ns = self._grid_origin_ns + self._next_k * period_sensor_ns
            h_ns = self._host_ns(s_ns)
            if h_ns > now:
                break
            if differ and self._gyro_on_ns is not None and self._accel_on_ns is not None:
                self._violate("sampling with different gyro and accel ODRs (not modelled)")
            self._sample(h_ns, s_ns)
            self._next_k += 1
        self._last_update_ns = now

    def _sample(self, h_ns: int, s_ns: float) -> None:
        b0 = self._regs[0]
        gyro_t, accel_t = (np.asarray(v, dtype=np.float64).reshape(3) for v in self.truth(h_ns))
        gyro = gyro_t.copy()
        accel = accel_t.copy()
        if self.rng is not None:
            gyro += self.rng.normal(0.0, self.gyro_noise_rad_s, 3)
            accel += self.rng.normal(0.0, self.accel_noise_m_s2, 3)
        st = b0[_B0_SELF_TEST_CONFIG]
        g_fs = _GYRO_FS_DPS[b0[_B0_GYRO_CONFIG0] >> 5]
        a_fs = _ACCEL_FS_G[(b0[_B0_ACCEL_CONFIG0] >> 5) & 0x3]
        for i in range(3):
            since = self._gyro_st_since[i]
            if since is not None and h_ns - since >= _GYRO_ST_SETTLE_S * 1e9:
                dps = _st_lsb(self.gyro_st_codes[i], 3) / (32768.0 / 250.0)
                gyro[i] += math.radians(dps) * self.gyro_st_gain[i]
            since = self._accel_st_since[i]
            if since is not None and st & 0x40 and h_ns - since >= _ACCEL_ST_SETTLE_S * 1e9:
                g = _st_lsb(self.accel_st_codes[i], 2) / (32768.0 / 4.0)
                accel[i] += g * _G0 * self.accel_st_gain[i]
        gyro_ok = self._gyro_on_ns is not None and h_ns - self._gyro_on_ns >= _GYRO_STARTUP_S * 1e9
        accel_ok = (
            self._accel_on_ns is not None and h_ns - self._accel_on_ns >= _ACCEL_STARTUP_S * 1e9
        )
        g_lsb = self._quantise(np.degrees(gyro), 32768.0 / g_fs) if gyro_ok else (_NO_DATA,) * 3
        a_lsb = self._quantise(accel / _G0, 32768.0 / a_fs) if accel_ok else (_NO_DATA,) * 3
        self._latest = {
            "gyro": g_lsb,
            "accel": a_lsb,
            "temp": round((self.temperature_degC - 25.0) * 132.48),
        }
        self._int_status |= 0x08  # DATA_RDY_INT
        res_us = 16.0 if b0[_B0_TMST_CONFIG] & 0x08 else 1.0
        counter = math.floor((self.timestamp_start_us + s_ns / 1000.0) / res_us)
        ts16 = counter & 0xFFFF
        in_fifo = self._push(g_lsb, a_lsb, ts16)
        self.emitted.append(EmittedSample(h_ns, ts16, gyro_t, accel_t, g_lsb, a_lsb, in_fifo))

    @staticmethod
    def _quantise(value: NDArray[np.float64], lsb_per_unit: float) -> tuple[int, int, int]:
        q = np.clip(np.rint(value * lsb_per_unit), -32767, 32767).astype(int)
        return int(q[0]), int(q[1]), int(q[2])

    def _push(self, g: tuple[int, ...], a: tuple[int, ...], ts16: int) -> bool:
        b0 = self._regs[0]
        mode = b0[_B0_FIFO_CONFIG] >> 6
        cfg1 = b0[_B0_FIFO_CONFIG1]
        if mode == 0 or not cfg1 & 0x03:
            return False
        if cfg1 & 0x10:
            self._violate("FIFO_HIRES_EN (20-bit packets) is not modelled")
        big = bool(b0[_B0_INTF_CONFIG0] & 0x10)  # SENSOR_DATA_ENDIAN

        def word(v: int) -> bytes:
            return int(v).to_bytes(2, "big" if big else "little", signed=True)

        temp8 = max(-128, min(127, round((self.temperature_degC - 25.0) * 2.07)))
        temp = temp8.to_bytes(1, "big", signed=True)
        odr_bits = 0x03 if self._odr_changed else 0
        self._odr_changed = False
        if cfg1 & 0x01 and cfg1 & 0x02:  # packet 3
            tmst = 0x08 if b0[_B0_TMST_CONFIG] & 0x01 else 0x00
            header = 0x40 | 0x20 | tmst | odr_bits
            stamp = (ts16 if tmst else 0).to_bytes(2, "big" if big else "little")
            body = b"".join(word(v) for v in a) + b"".join(word(v) for v in g) + temp + stamp
        elif cfg1 & 0x01:  # packet 1: accel
            header = 0x40 | (odr_bits & 0x02)
            body = b"".join(word(v) for v in a) + temp
        else:  # packet 2: gyro
            header = 0x20 | (odr_bits & 0x01)
            body = b"".join(word(v) for v in g) + temp
        if self._corrupt_headers:
            header = self._corrupt_headers.popleft()
        packet = bytes([header]) + body
        stored = True
        if self._fifo_len + len(packet) > _FIFO_BYTES:
            self._int_status |= 0x02  # FIFO_FULL_INT
            if mode == 1:  # stream: drop the oldest packets to make room
                while self._fifo and self._fifo_len + len(packet) > _FIFO_BYTES:
                    old = self._fifo.popleft()
                    self._fifo_len -= len(old) - self._head_used
                    self._head_used = 0
                    self._count_lost()
            else:  # stop-on-full: the new packet is dropped
                self._count_lost()
                stored = False
        if stored:
            self._fifo.append(packet)
            self._fifo_len += len(packet)
            if self._fifo_len + len(packet) > _FIFO_BYTES:
                self._int_status |= 0x02  # full: no room for the next packet
        return stored

    def _count_lost(self) -> None:
        self.lost_packets += 1
        self._lost = min(self._lost + 1, 0xFFFF)

    # --- the bus ------------------------------------------------------------------------------

    def _transfer(self, i2c_addr: int, nbytes: int, op: str, register: int) -> None:
        """Logs the transfer (``transfers_log``, ``on_transfer``), then the checks before it
        (closed, NACK, address, reset) and the bus time it takes."""
        record = BusTransfer(threading.get_ident(), op, self._bank, register, nbytes - 1)
        if self.on_transfer is not None:
            self.on_transfer(record)
        self.transfers_log.append(record)
        if self.closed:
            raise OSError(9, "Bad file descriptor")
        self.transfers += 1
        if self.bus_hz:
            self.clock.advance(9.0 * (nbytes + 2) / self.bus_hz)
        if self.nack_after is not None:
            if self.nack_after <= 0:
                self.nack = True
            self.nack_after -= 1
        now = self.clock.now_ns()
        if self.nack or i2c_addr != self.address or now < self._deaf_until_ns:
            raise OSError(EREMOTEIO, "Remote I/O error")
        self._update()

    def read_byte_data(self, i2c_addr: int, register: int, force: bool | None = None) -> int:
        self._transfer(i2c_addr, 2, "read", register)
        value = self._read_reg(register)
        self._end_read()
        return value

    def read_i2c_block_data(
        self, i2c_addr: int, register: int, length: int, force: bool | None = None
    ) -> list[int]:
        if not 1 <= length <= 32:
            raise ValueError("Desired block length over 32 bytes")  # what smbus2 says
        self._transfer(i2c_addr, 1 + length, "read_block", register)
        out = []
        reg = register
        for _ in range(length):
            out.append(self._read_reg(reg))
            if reg != _B0_FIFO_DATA or self._bank != 0:
                reg = (reg + 1) & 0x7F  # auto-increment, except in FIFO_DATA
        self._end_read()
        return out

    def write_byte_data(
        self, i2c_addr: int, register: int, value: int, force: bool | None = None
    ) -> None:
        self._transfer(i2c_addr, 2, "write", register)
        self._write_reg(register, value & 0xFF)

    def write_i2c_block_data(
        self, i2c_addr: int, register: int, data: Sequence[int], force: bool | None = None
    ) -> None:
        if len(data) > 32:
            raise ValueError("Data length cannot exceed 32 bytes")
        self._transfer(i2c_addr, 1 + len(data), "write_block", register)
        for i, value in enumerate(data):
            self._write_reg((register + i) & 0x7F, int(value) & 0xFF)

    def close(self) -> None:
        self.closed = True

    def _end_read(self) -> None:
        """A read transfer ended: without FIFO_RESUME_PARTIAL_RD a half-read packet is read
        again from its start next time."""
        if self._head_used and not self._regs[0][_B0_FIFO_CONFIG1] & 0x40:
            self._fifo_len += self._head_used
            self._head_used = 0

    # --- registers ----------------------------------------------------------------------------

    def _read_reg(self, reg: int) -> int:
        if reg == _BANK_SEL:
            return self._bank
        if self._bank != 0:
            return self._regs[self._bank][reg]
        b0 = self._regs[0]
        if reg == _B0_INT_STATUS:
            value, self._int_status = self._int_status, 0  # clear on read
            return value
        if reg in (_B0_FIFO_COUNTH, _B0_FIFO_COUNTL):
            if reg == _B0_FIFO_COUNTH:  # reading H latches the count
                records = bool(b0[_B0_INTF_CONFIG0] & 0x40)
                self._count_latch = len(self._fifo) if records else self._fifo_len
            hi, lo = (self._count_latch >> 8) & 0xFF, self._count_latch & 0xFF
            big = bool(b0[_B0_INTF_CONFIG0] & 0x20)
            first, second = (hi, lo) if big else (lo, hi)
            return first if reg == _B0_FIFO_COUNTH else second
        if reg == _B0_FIFO_DATA:
            return self._pop_fifo()
        if _B0_TEMP_DATA1 <= reg <= _B0_GYRO_DATA_Z0:
            return self._data_reg(reg)
        if reg == _B0_FIFO_LOST_PKT0:
            return self._lost & 0xFF
        if reg == _B0_FIFO_LOST_PKT1:
            return self._lost >> 8
        if reg in (_B0_SIGNAL_PATH_RESET, _B0_DEVICE_CONFIG):
            return 0  # self-clearing bits
        return b0[reg]

    def _pop_fifo(self) -> int:
        if not self._fifo:
            return 0xFF
        head = self._fifo[0]
        value = head[self._head_used]
        self._head_used += 1
        self._fifo_len -= 1
        if self._head_used == len(head):
            self._fifo.popleft()
            self._head_used = 0
        return value

    def _data_reg(self, reg: int) -> int:
        big = bool(self._regs[0][_B0_INTF_CONFIG0] & 0x10)
        words = [self._latest["temp"], *self._latest["accel"], *self._latest["gyro"]]
        off = reg - _B0_TEMP_DATA1
        raw = int(words[off // 2]) & 0xFFFF
        hi_first = off % 2 == 0  # *_DATA1 / X1 come first in the map
        high = hi_first if big else not hi_first
        return (raw >> 8) if high else (raw & 0xFF)

    def _write_reg(self, reg: int, value: int) -> None:
        now = self.clock.now_ns()
        self.writes.append((self._bank, reg, value))
        if now < self._quiet_until_ns:
            self._violate("register written within 200 us of PWR_MGMT0 leaving OFF")
        if reg == _BANK_SEL:
            if value & 0x07 > 4:
                self._violate(f"REG_BANK_SEL {value} does not exist")
            self._bank = value & 0x07
            return
        if self._bank != 0:
            self._regs[self._bank][reg] = value
            return
        b0 = self._regs[0]
        if reg == _B0_DEVICE_CONFIG:
            if value & 0x01:
                self._soft_reset()
                return
            b0[reg] = value
            return
        if reg == _B0_SIGNAL_PATH_RESET:
            if value & 0x02:  # FIFO_FLUSH
                self._fifo.clear()
                self._fifo_len = 0
                self._head_used = 0
            return
        if reg == _B0_WHO_AM_I or reg in (_B0_INT_STATUS, _B0_FIFO_COUNTH, _B0_FIFO_COUNTL):
            self._violate(f"write to read-only register 0x{reg:02x}")
            return
        if reg == _B0_PWR_MGMT0:
            self._set_power(value)
            b0[reg] = value
            self._restart_grid()
            return
        if reg == _B0_SELF_TEST_CONFIG:
            for i in range(3):
                self._gyro_st_since[i] = (
                    (self._gyro_st_since[i] or now) if value & (1 << i) else None
                )
                self._accel_st_since[i] = (
                    (self._accel_st_since[i] or now) if value & (1 << (i + 3)) else None
                )
            b0[reg] = value
            return
        old = b0[reg]
        b0[reg] = value
        if reg in (_B0_GYRO_CONFIG0, _B0_ACCEL_CONFIG0) and (old & 0x0F) != (value & 0x0F):
            self._restart_grid()

    def _set_power(self, value: int) -> None:
        now = self.clock.now_ns()
        gyro_on = (value >> 2) & 0x3 == 0x3
        accel_on = value & 0x3 in (0x2, 0x3)
        left_off = (gyro_on and self._gyro_on_ns is None) or (
            accel_on and self._accel_on_ns is None
        )
        self._gyro_on_ns = (self._gyro_on_ns or now) if gyro_on else None
        self._accel_on_ns = (self._accel_on_ns or now) if accel_on else None
        if left_off:
            self._quiet_until_ns = now + round(_PWR_QUIET_S * 1e9)

    # --- test helpers -------------------------------------------------------------------------

    def peek(self, bank: int, register: int) -> int:
        """A register's stored value, without a bus transfer or side effects."""
        return self._regs[bank][register]

    def corrupt_next_headers(self, count: int = 1, *, value: int = 0x3C) -> None:
        """The next ``count`` packets get header ``value`` (a bit error on the way in)."""
        self._corrupt_headers.extend([value & 0xFF] * count)

    @property
    def fifo_bytes(self) -> int:
        return self._fifo_len
