"""The ICM-42688-P driver against the fake chip, at the bus level.

Expected register values are written out from the datasheet (DS-000347), not taken from the
driver's constants; sample values and times are compared with what the fake chip saw.
"""

from __future__ import annotations

import contextlib
import math
import threading
import time

import numpy as np
import pytest
from imu_test_support import T0_NS, icm_rig, moving_truth, still_truth

from horizon_nav.appliance.hal.base import DeviceNotFound, HalError
from horizon_nav.appliance.hal.clock_sim import SimClock
from horizon_nav.appliance.hal.fake_icm42688 import BusTransfer, FakeIcm42688Bus
from horizon_nav.appliance.hal.imu_icm42688 import (
    Icm42688Imu,
    Icm42688Options,
    ImuDropout,
    SensorClockSync,
)


def _collect(rig, *, reads: int, every_s: float):
    out = []
    for _ in range(reads):
        rig.clock.advance(every_s)
        s = rig.imu.read()
        if s is not None:
            out.append(s)
    t = np.concatenate([s.t_ns for s in out])
    g = np.concatenate([s.gyro_rad_s for s in out])
    a = np.concatenate([s.accel_m_s2 for s in out])
    return t, g, a


def _delivered(fake):
    """What the chip put into the FIFO with valid data (the driver skips -32768)."""
    return [e for e in fake.emitted if e.in_fifo and -32768 not in e.gyro_lsb + e.accel_lsb]


def _read_so_far(fake):
    """`_delivered` less the packets still in the FIFO (sampled after the last count latch)."""
    delivered = _delivered(fake)
    return delivered[: len(delivered) - fake.fifo_bytes // 16]


@pytest.mark.parametrize(
    ("odr_hz", "gyro_fs_dps", "accel_fs_g", "gyro_config0", "accel_config0"),
    [
        (200.0, 500.0, 4.0, 0b010_0_0111, 0b010_0_0111),  # defaults: FS_SEL 2, ODR 0111
        (1000.0, 2000.0, 16.0, 0b000_0_0110, 0b000_0_0110),
        (100.0, 250.0, 2.0, 0b011_0_1000, 0b011_0_1000),
        (500.0, 15.625, 8.0, 0b111_0_1111, 0b001_0_1111),
    ],
)
def test_configuration_follows_the_datasheet(
    odr_hz, gyro_fs_dps, accel_fs_g, gyro_config0, accel_config0
):
    opts = Icm42688Options(odr_hz=odr_hz, gyro_fs_dps=gyro_fs_dps, accel_fs_g=accel_fs_g)
    rig = icm_rig(still_truth, options=opts)
    f = rig.fake
    assert f.violations == []
    assert f.peek(0, 0x4F) == gyro_config0  # GYRO_CONFIG0
    assert f.peek(0, 0x50) == accel_config0  # ACCEL_CONFIG0
    # INTF_CONFIG0: FIFO_COUNT_ENDIAN | SENSOR_DATA_ENDIAN (big), count in bytes, SPI disabled
    assert f.peek(0, 0x4C) == 0b0011_0010
    assert f.peek(0, 0x4D) & 0b111 == 0b001  # INTF_CONFIG1: CLKSEL PLL, RTC_MODE off
    assert f.peek(0, 0x16) >> 6 == 0b01  # FIFO_CONFIG: stream-to-FIFO
    # FIFO_CONFIG1: RESUME_PARTIAL_RD, TMST_FSYNC_EN, TEMP_EN, GYRO_EN, ACCEL_EN; HIRES off
    assert f.peek(0, 0x5F) == 0b0100_1111
    tmst = f.peek(0, 0x54)  # TMST_CONFIG: TMST_EN, absolute, 1 us, no FSYNC, not to registers
    assert tmst & 0b1_1111 == 0b0_0001
    assert f.peek(0, 0x4E) & 0x0F == 0b1111  # PWR_MGMT0: gyro LN, accel LN

    writes = [(bank, reg) for bank, reg, _ in f.writes]
    reset = writes.index((0, 0x11))  # DEVICE_CONFIG soft reset comes first ...
    assert all(writes.index((0, r)) > reset for r in (0x4C, 0x4F, 0x50, 0x54, 0x5F, 0x16, 0x4E))
    # ... the sensors go on only once everything else is set
    assert max(writes.index((0, r)) for r in (0x4F, 0x50, 0x54, 0x5F, 0x16)) < writes.index(
        (0, 0x4E)
    )
    assert rig.imu.rate_hz == odr_hz


def test_block_reads_of_at_most_32_bytes_whole_packets():
    rig = icm_rig(moving_truth)
    lengths = []
    original = rig.fake.read_i2c_block_data

    def spy(addr, reg, length, force=None):
        if reg == 0x30:
            lengths.append(length)
        return original(addr, reg, length)

    rig.fake.read_i2c_block_data = spy  # type: ignore[method-assign]
    rig.clock.advance(0.3)
    s = rig.imu.read()
    assert s is not None and len(s) > 50
    assert max(lengths) <= 32
    assert sum(lengths) % 16 == 0  # whole 16-byte packets only


def test_samples_equal_the_truth_within_quantisation():
    # the chip's clock runs 0.2 % fast; reads at 37 ms fall at every phase of the 5 ms ODR
    rig = icm_rig(moving_truth, sensor_clock_ppm=2000.0)
    t, g, a = _collect(rig, reads=120, every_s=0.037)
    truth = _read_so_far(rig.fake)
    assert len(t) == len(truth)  # nothing lost, nothing invented
    g_true = np.array([e.gyro_rad_s for e in truth])
    a_true = np.array([e.accel_m_s2 for e in truth])
    gyro_lsb = 500.0 / 32768.0 * math.pi / 180.0
    accel_lsb = 4.0 / 32768.0 * 9.80665
    assert np.abs(g - g_true).max() <= 0.5 * gyro_lsb * 1.001
    assert np.abs(a - a_true).max() <= 0.5 * accel_lsb * 1.001
    # times: strictly increasing, and within the sync's error of the true sampling instants
    assert np.all(np.diff(t) > 0)
    err_ns = t - np.array([e.t_ns for e in truth])
    assert np.abs(err_ns).max() < 2.5e6  # half an ODR period, before the rate is fitted
    # once the rate is fitted: within the bracket of the FIFO_COUNT read (90 us at 400 kHz)
    late = err_ns[len(err_ns) // 2 :]
    assert np.abs(late).max() < 200e3
    assert np.median(np.abs(late)) < 100e3
    assert rig.imu._sync.rate_error == pytest.approx(1 / 1.002 - 1, abs=2e-5)
    assert rig.imu.dropouts.maxlen and len(rig.imu.dropouts) == 0


@pytest.mark.parametrize("resolution_us", [1, 16])
def test_timestamps_monotonic_across_the_16_bit_wrap(resolution_us):
    opts = Icm42688Options(timestamp_resolution_us=resolution_us)
    rig = icm_rig(moving_truth, options=opts, timestamp_start_us=65_400 * resolution_us)
    pauses = [0.01, 0.05, 0.6, 0.003, 0.2, 0.41, 0.07] * 3  # 0.6 s: nine 1 us wraps in one read
    out = []
    for p in pauses:
        rig.clock.advance(p)
        s = rig.imu.read()
        if s is not None:
            out.append(s)
    stamps = np.array([e.timestamp for e in rig.fake.emitted])
    assert np.any(np.diff(stamps) < 0)  # the chip's counter did wrap
    t = np.concatenate([s.t_ns for s in out])
    steps = np.diff(t)
    assert np.all(steps > 0)
    assert steps.max() < 1.5 * 5e6  # no false gaps or jumps of a wrap (65.5 ms or 1.05 s)
    true_t = np.array([e.t_ns for e in _read_so_far(rig.fake)])
    assert len(t) == len(true_t)
    assert np.abs(t - true_t).max() < 3e6
    assert len(rig.imu.dropouts) == 0


def test_fifo_overflow_is_a_dropout_and_times_stay_right():
    rig = icm_rig(moving_truth, sensor_clock_ppm=-1500.0)
    _collect(rig, reads=135, every_s=0.037)  # 5 s at varied phases: the clock sync settles
    n_before = len(_delivered(rig.fake))
    rig.clock.advance(1.0)  # the FIFO holds 0.64 s at 200 Hz
    s = rig.imu.read()
    assert rig.fake.lost_packets > 0
    assert len(rig.imu.dropouts) == 1
    d = rig.imu.dropouts[0]
    assert d.lost_samples == rig.fake.lost_packets
    assert "FIFO" in d.reason and "read it more often" in d.reason
    period_s = 0.005 / (1 - 1500e-6)  # the chip's 5 ms in host time (its clock runs slow)
    assert d.duration_s == pytest.approx((d.lost_samples + 1) * period_s, abs=0.2e-3)
    assert rig.imu.stats.overflows == 1
    # the samples after the gap carry their true times (wraps resolved with the host clock)
    after = [e for e in _read_so_far(rig.fake)[n_before:] if e.t_ns >= s.t_ns[0] - 1_000_000]
    assert len(after) == len(s) == 128  # a full FIFO
    assert np.abs(s.t_ns - np.array([e.t_ns for e in after])).max() < 0.2e6
    assert s.t_ns[0] == d.end_ns
    # and reading goes on without another dropout
    _collect(rig, reads=5, every_s=0.05)
    assert len(rig.imu.dropouts) == 1


def test_overflow_raises_imu_dropout_when_asked():
    rig = icm_rig(moving_truth, options=Icm42688Options(on_dropout="raise"))
    _collect(rig, reads=5, every_s=0.05)
    rig.clock.advance(1.2)
    with pytest.raises(ImuDropout) as info:
        rig.imu.read()
    assert isinstance(info.value, HalError)
    assert str(info.value).startswith("IMU dropout")
    assert info.value.samples is not None and len(info.value.samples) == 128  # a full FIFO
    assert info.value.dropouts[0].lost_samples == rig.fake.lost_packets
    rig.clock.advance(0.05)
    # the next read carries on (more than 10: the 2 KiB read itself took ~50 ms of bus time)
    assert len(rig.imu.read()) >= 10
    assert len(rig.imu.dropouts) == 1


def test_corrupt_header_is_skipped_and_reported():
    rig = icm_rig(moving_truth)
    _collect(rig, reads=5, every_s=0.05)
    packets_before = rig.imu.stats.packets
    rig.fake.corrupt_next_headers(1, value=0x3C)
    rig.clock.advance(0.05)
    s = rig.imu.read()
    assert rig.imu.stats.corrupt_packets == 1
    assert len(s) == rig.imu.stats.packets - packets_before - 1  # all but the corrupt one
    assert len(rig.imu.dropouts) == 1
    d = rig.imu.dropouts[0]
    assert "corrupt" in d.reason and d.lost_samples == 1
    assert d.duration_s == pytest.approx(0.010, abs=0.2e-3)  # one 5 ms sample missing
    # each delivered sample is one the chip took (reads every 50 ms = 10 ODR periods fall at
    # one phase, so the clock sync stays within half a period, not better)
    true_t = np.array([e.t_ns for e in _read_so_far(rig.fake)])
    assert all(np.min(np.abs(true_t - t)) < 2.5e6 for t in s.t_ns)
    assert len({int(np.argmin(np.abs(true_t - t))) for t in s.t_ns}) == len(s)


def test_invalid_samples_while_the_gyro_starts_are_skipped():
    rig = icm_rig(moving_truth, options=Icm42688Options(startup_s=0.0))
    rig.clock.advance(0.1)
    s = rig.imu.read()
    assert rig.imu.stats.invalid_samples >= 5  # 30 ms of gyro start-up at 200 Hz
    assert np.isfinite(s.gyro_rad_s).all() and len(rig.imu.dropouts) == 0


def test_saturation_is_counted():
    rig = icm_rig(lambda t: (np.array([12.0, 0.0, 0.0]), np.array([0.0, 0.0, 9.8])))
    rig.clock.advance(0.1)
    s = rig.imu.read()
    assert rig.imu.stats.saturated_samples == len(s)
    assert s.gyro_rad_s[:, 0].max() == pytest.approx(32767 * 500 / 32768 * math.pi / 180)


def test_nack_is_a_hal_error_naming_the_bus():
    rig = icm_rig(moving_truth)
    rig.fake.nack = True
    rig.clock.advance(0.05)
    with pytest.raises(HalError) as info:
        rig.imu.read()
    msg = str(info.value)
    assert "/dev/i2c-1 address 0x68" in msg and "Remote I/O error" in msg
    assert "did not acknowledge" in msg and "i2cdetect" in msg


def test_nothing_at_the_address_is_device_not_found():
    clock = SimClock(T0_NS)
    fake = FakeIcm42688Bus(still_truth, clock, address=0x69)
    with pytest.raises(DeviceNotFound, match="address 0x68"):
        Icm42688Imu(fake, now_ns=clock.now_ns, sleep_s=clock.sleep)
    assert fake.closed  # a failed open releases the bus


def test_wrong_who_am_i_is_device_not_found():
    clock = SimClock(T0_NS)
    fake = FakeIcm42688Bus(still_truth, clock, who_am_i=0x12)
    with pytest.raises(DeviceNotFound) as info:
        Icm42688Imu(fake, now_ns=clock.now_ns, sleep_s=clock.sleep, bus_name="/dev/i2c-3")
    msg = str(info.value)
    assert "/dev/i2c-3 address 0x68" in msg and "0x12" in msg and "0x47" in msg


def test_self_test_passes_on_a_healthy_chip_and_restores_the_configuration():
    rig = icm_rig(still_truth, rng=np.random.default_rng(7), gyro_noise_rad_s=2e-3)
    rig.clock.advance(0.05)
    rig.imu.read()
    before = {r: rig.fake.peek(0, r) for r in (0x16, 0x4E, 0x4F, 0x50, 0x51, 0x52, 0x53, 0x70)}
    result = rig.imu.self_test()
    assert result.ok, result.reason
    for ax in "xyz":
        assert result.details[f"gyro_{ax}_ratio"] == pytest.approx(1.0, abs=0.02)
        assert result.details[f"accel_{ax}_ratio"] == pytest.approx(1.0, abs=0.02)
    # the factory value from the code: 2620 LSB * 1.01^(121 - 1) at 131.072 LSB/dps
    assert result.details["gyro_x_factory_dps"] == pytest.approx(
        2620 * 1.01**120 / 131.072, rel=1e-6
    )
    assert {r: rig.fake.peek(0, r) for r in before} == before
    assert rig.fake.violations == []
    rig.clock.advance(0.1)
    s = rig.imu.read()
    assert s is not None and len(s) >= 10
    assert np.abs(s.accel_m_s2[:, 2] - 9.80665).max() < 0.01  # back at +-4 g, no ST response
    assert len(rig.imu.dropouts) == 0  # the self-test pause is not a dropout


@pytest.mark.parametrize(
    ("fake_kw", "truth", "expect"),
    [
        ({"gyro_st_gain": (1.0, 0.3, 1.0)}, still_truth, "gyro y responds 0.30"),
        ({"accel_st_gain": (1.0, 1.0, 1.8)}, still_truth, "accelerometer z responds 1.80"),
        ({}, lambda t: (np.array([0.0, 0.5, 0.0]), np.array([0.0, 0.0, 9.8])), "keep the device"),
    ],
)
def test_a_failing_self_test_says_which_axis(fake_kw, truth, expect):
    rig = icm_rig(truth, **fake_kw)
    result = rig.imu.self_test()
    assert not result.ok
    assert expect in result.reason


def test_clock_sync_recovers_rate_and_offset():
    rng = np.random.default_rng(3)
    true_ns_per_tick = 1000.0 * (1 - 800e-6)
    origin = T0_NS + 123_456_789
    sync = SensorClockSync(1000.0)
    period = 5e6
    ticks = 0
    for _ in range(200):
        ticks += int(rng.integers(20_000, 60_000))
        t_true = origin + ticks * true_ns_per_tick
        latch = t_true + rng.uniform(0, period)  # the count latched within a period after
        sync.observe(ticks, upper_ns=int(latch + 50e3), lower_ns=int(latch - period))
    assert sync.ns_per_tick == pytest.approx(true_ns_per_tick, rel=1.5e-4)  # 3 sigma
    probe = np.array([ticks - 10_000, ticks])
    expected = origin + probe * true_ns_per_tick
    assert np.abs(sync.to_utc_ns(probe) - expected).max() < 100e3


def test_close_is_idempotent_and_reads_after_close_fail():
    rig = icm_rig(still_truth)
    rig.imu.close()
    rig.imu.close()
    assert rig.fake.closed
    assert rig.fake.peek(0, 0x4E) == 0  # sensors off
    with pytest.raises(HalError, match="closed"):
        rig.imu.read()


# --- threads: the recorder reading while a self-test runs ---------------------------------------


class _Tagged:
    """Labels every transfer the fake sees with the call its thread is in ("read 3",
    "self-test"); `interleaved` lists the calls whose transfers are not one contiguous run."""

    def __init__(self, fake: FakeIcm42688Bus) -> None:
        self.current: dict[int, str] = {}
        self.labels: list[str] = []
        self.pause_in: str | None = None  # the first transfer of this call waits for `go`
        self.go = threading.Event()
        fake.on_transfer = self._on_transfer

    def _on_transfer(self, record: BusTransfer) -> None:
        label = self.current.get(record.thread, "?")
        self.labels.append(label)
        if label == self.pause_in:
            self.pause_in = None
            self.go.wait(2.0)  # hold the self-test mid-sequence: the recorder gets its chance
            time.sleep(0.05)

    def interleaved(self) -> list[str]:
        first: dict[str, int] = {}
        last: dict[str, int] = {}
        for i, label in enumerate(self.labels):
            first.setdefault(label, i)
            last[label] = i
        return [k for k in first if len(set(self.labels[first[k] : last[k] + 1])) > 1]


def _self_test_while_recording(rig, tags: _Tagged) -> tuple[list[str], list[BaseException]]:
    """A recorder-like thread calls ``read`` in a loop; the main thread runs the self-test,
    which pauses at its first transfer until the recorder has entered a ``read``. Returns
    the recorder's call labels in order and the errors of both threads."""
    errors: list[BaseException] = []
    calls: list[str] = []
    stop = threading.Event()
    self_testing = threading.Event()

    def recorder() -> None:
        k = 0
        while not stop.is_set():
            k += 1
            tags.current[threading.get_ident()] = label = f"read {k}"
            calls.append(label)
            if self_testing.is_set():
                tags.go.set()  # about to read while the self-test is mid-sequence
            try:
                rig.imu.read()
            except HalError as exc:
                errors.append(exc)
            time.sleep(0.001)

    thread = threading.Thread(target=recorder, daemon=True)
    thread.start()
    time.sleep(0.02)
    tags.current[threading.get_ident()] = tags.pause_in = "self-test"
    self_testing.set()
    try:
        rig.imu.self_test()
    except HalError as exc:
        errors.append(exc)
    tags.current[threading.get_ident()] = "main"
    time.sleep(0.02)
    stop.set()
    thread.join(5.0)
    return calls, errors


def test_a_self_test_while_the_recorder_reads_never_interleaves_bus_sequences():
    rig = icm_rig(still_truth)
    rig.clock.advance(0.05)
    tags = _Tagged(rig.fake)
    calls, errors = _self_test_while_recording(rig, tags)
    assert errors == []
    assert tags.go.is_set()  # a read was called while the self-test was mid-sequence ...
    assert tags.interleaved() == []  # ... and waited: every call's transfers are one run
    st = [i for i, lab in enumerate(tags.labels) if lab == "self-test"]
    after = {lab for lab in tags.labels[st[-1] + 1 :] if lab.startswith("read")}
    assert after and len(calls) > len(after)  # reads before the self-test and after it
    assert rig.imu.last_self_test is not None and rig.imu.last_self_test.ok
    assert rig.fake.violations == []
    rig.fake.on_transfer = None
    rig.clock.advance(0.1)
    s = rig.imu.read()  # recording goes on at the configured scale, no dropout
    assert s is not None and np.abs(s.accel_m_s2[:, 2] - 9.80665).max() < 0.01
    assert len(rig.imu.dropouts) == 0


def test_without_the_lock_the_interleaving_is_seen():
    """The check above can fail: with the driver's lock replaced by a no-op, the recorder's
    read lands inside the self-test's sequence (and confuses its register bank)."""
    rig = icm_rig(still_truth)
    rig.clock.advance(0.05)
    rig.imu._lock = contextlib.nullcontext()  # type: ignore[assignment]
    tags = _Tagged(rig.fake)
    _self_test_while_recording(rig, tags)
    assert "self-test" in tags.interleaved()


def test_last_self_test_keeps_a_failure_and_a_bus_error():
    rig = icm_rig(still_truth, gyro_st_gain=(1.0, 0.3, 1.0))
    assert rig.imu.last_self_test is None
    result = rig.imu.self_test()
    assert rig.imu.last_self_test == result and not result.ok
    assert result.limits["gyro_y_ratio"] == (0.5, None)
    assert result.limits["accel_x_ratio"] == (0.5, 1.5)
    assert result.limits["gyro_x_offset_dps"] == (-20.0, 20.0)
    assert rig.imu.last_self_test_t_ns is not None
    rig.fake.nack_after = 50  # the bus fails in the middle of the next self-test
    with pytest.raises(HalError, match="did not acknowledge"):
        rig.imu.self_test()
    kept = rig.imu.last_self_test
    assert kept is not None and not kept.ok and "did not acknowledge" in (kept.reason or "")
