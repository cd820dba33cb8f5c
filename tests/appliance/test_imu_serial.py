"""The serial (LN-200S class) IMU: the frame, the decoder, and the backend through a pty."""

from __future__ import annotations

import numpy as np
import pytest
from imu_test_support import FrameSource, PtyLink

from horizon_nav.appliance.hal.base import HalError
from horizon_nav.appliance.hal.imu_icm42688 import ImuDropout
from horizon_nav.appliance.hal.imu_serial import (
    DELTA_ANGLE_LSB_RAD,
    DELTA_VELOCITY_LSB_M_S,
    FRAME_LEN,
    STATUS_BIT_FAIL,
    FrameDecoder,
    SerialImu,
    SerialImuOptions,
    crc16_ccitt_false,
    encode_frame,
)


def test_crc16_ccitt_false_check_value():
    assert crc16_ccitt_false(b"123456789") == 0x29B1  # the catalogue's check value
    assert crc16_ccitt_false(b"") == 0xFFFF


def test_frame_layout_and_roundtrip():
    data = encode_frame(
        seq=65535,
        sensor_time_us=2**32 + 5,  # wraps to 5
        delta_angle_rad=[1e-3, -2e-4, 0.2],
        delta_velocity_m_s=[0.01, -0.02, 4.0e-3],
        status=0x0102,
    )
    assert len(data) == FRAME_LEN == 37
    assert data[:3] == b"\xa5\x5a\x20"  # sync, length 32
    assert data[3:5] == b"\xff\xff" and data[5:9] == (5).to_bytes(4, "big")
    assert int.from_bytes(data[-2:], "big") == crc16_ccitt_false(data[:-2])
    (f,) = FrameDecoder().feed(data)
    assert (f.seq, f.sensor_time_us, f.status) == (65535, 5, 0x0102)
    np.testing.assert_allclose(f.delta_angle_rad, [1e-3, -2e-4, 0.2], atol=DELTA_ANGLE_LSB_RAD)
    np.testing.assert_allclose(
        f.delta_velocity_m_s, [0.01, -0.02, 4.0e-3], atol=DELTA_VELOCITY_LSB_M_S
    )
    with pytest.raises(ValueError, match="int32 range"):
        encode_frame(
            seq=0, sensor_time_us=0, delta_angle_rad=[1.0, 0, 0], delta_velocity_m_s=[0, 0, 0]
        )


def test_decoder_resynchronises_after_garbage_and_bad_frames():
    src = FrameSource()
    frames = [src.frame()[0] for _ in range(6)]
    bad = bytearray(frames[2])
    bad[12] ^= 0x10  # a bit flip inside the delta-angles
    stream = (
        b"\x00\x13\xa5\x5a\x99junk"  # garbage holding a false sync
        + frames[0]
        + frames[1]
        + bytes(bad)
        + frames[3][:10]  # a frame cut in two by the reads
    )
    dec = FrameDecoder()
    got = dec.feed(stream)
    got += dec.feed(frames[3][10:] + b"\xa5" + frames[4] + frames[5])
    assert [f.seq for f in got] == [0, 1, 3, 4, 5]
    assert dec.stats.crc_errors == 1
    assert dec.stats.sync_losses == 3  # the leading garbage, the bad frame, the stray 0xA5
    assert dec.stats.frames == 5


@pytest.fixture
def link():
    pty = PtyLink()
    yield pty
    pty.close()


def test_pty_stream_with_garbage_a_corrupt_frame_and_a_sequence_gap(link):
    src = FrameSource(sensor_time_us=2**32 - 40_000)  # the sensor clock wraps during the test
    imu = SerialImu(link.port, options=SerialImuOptions(port=link.name))
    expected_rates = []
    batches = []
    for first, last in ((0, 30), (30, 60)):
        data = bytearray(b"\x17\x00\xa5garbage before the first frame" if first == 0 else b"")
        for i in range(first, last):
            frame, rate, _ = src.frame(skip=3 if i == 40 else 0)
            if i == 20:
                frame = frame[:15] + bytes([frame[15] ^ 0xFF]) + frame[16:]  # the CRC fails
            else:
                expected_rates.append(rate)
            data += frame
        batches.append(bytes(data))
    samples = []
    for data in batches:  # one read per batch (each fits the pty's 4 KiB buffer)
        link.write(data)
        link.wait_readable(len(data))
        samples.append(imu.read())
    t = np.concatenate([s.t_ns for s in samples])
    gyro = np.concatenate([s.gyro_rad_s for s in samples])
    accel = np.concatenate([s.accel_m_s2 for s in samples])

    assert [len(s) for s in samples] == [29, 30]  # 60 frames, one corrupted
    assert np.all(np.diff(t) > 0)  # across the sensor clock's 32-bit wrap too
    # rates are delta / dt: the mean rate over each interval, to the quantisation
    np.testing.assert_allclose(gyro, np.array(expected_rates), atol=DELTA_ANGLE_LSB_RAD / 2.5e-3)
    np.testing.assert_allclose(accel, np.tile([0.1, 0.0, 1.625], (59, 1)), atol=1e-5)
    st = imu.decoder.stats
    assert st.crc_errors == 1
    assert st.sync_losses == 2  # the leading garbage and the resync after the bad frame
    # the corrupted frame and the 3 skipped frames are two dropouts
    assert [d.lost_samples for d in imu.dropouts] == [1, 3]
    assert all("sequence gap" in d.reason for d in imu.dropouts)
    assert imu.dropouts[0].duration_s == pytest.approx(2 * 2.5e-3, abs=1e-6)
    assert imu.dropouts[1].duration_s == pytest.approx(4 * 2.5e-3, abs=1e-6)
    assert imu.stats.lost_frames == 4
    # within a read, samples sit 2.5 ms apart on the sensor clock except across the gaps
    steps = [np.diff(s.t_ns) * 1e-9 for s in samples]
    assert sum(int(np.count_nonzero(np.abs(d - 2.5e-3) > 1e-6)) for d in steps) == 2
    assert imu.read() is None
    imu.close()
    imu.close()


def test_pty_sequence_gap_raises_when_asked(link):
    src = FrameSource()
    imu = SerialImu(link.port, options=SerialImuOptions(port=link.name, on_dropout="raise"))
    data = b"".join(src.frame()[0] for _ in range(5)) + src.frame(skip=7)[0]
    link.write(data)
    link.wait_readable(len(data))
    with pytest.raises(ImuDropout) as info:
        imu.read()
    assert isinstance(info.value, HalError) and str(info.value).startswith("IMU dropout")
    assert len(info.value.samples) == 6 and info.value.dropouts[0].lost_samples == 7


def test_self_test_reads_the_status_word(link):
    src = FrameSource()
    imu = SerialImu(link.port, options=SerialImuOptions(port=link.name, self_test_s=0.0))
    healthy = b"".join(src.frame()[0] for _ in range(40))
    link.write(healthy)
    link.wait_readable(len(healthy))
    result = imu.self_test()  # no listening time: the frames already waiting are judged
    assert result.ok, result.reason
    assert result.details["frames"] == 40
    assert len(imu.read()) == 40  # the self-test's frames stay for read
    failing = b"".join(src.frame(status=STATUS_BIT_FAIL)[0] for _ in range(40))
    link.write(failing)
    link.wait_readable(len(failing))
    result = imu.self_test()
    assert not result.ok and "faults" in result.reason


def test_read_after_close_is_a_hal_error(link):
    imu = SerialImu(link.port, options=SerialImuOptions(port=link.name))
    imu.close()
    with pytest.raises(HalError, match="closed"):
        imu.read()
