"""The OAK IMU backend without an OAK: opening fails clearly, and the report handling runs on
made-up depthai reports (duck-typed like depthai 3.12's IMUData / IMUPacket / IMUReport)."""

from __future__ import annotations

from types import SimpleNamespace

import numpy as np
import pytest

from horizon_nav.appliance.hal.base import DeviceNotFound
from horizon_nav.appliance.hal.imu_depthai import (
    DepthaiImu,
    DepthaiImuOptions,
    open_depthai_imu,
    pair_accel_to_gyro,
)


def test_open_without_a_device_is_device_not_found():
    dai = pytest.importorskip("depthai")
    if dai.Device.getAllAvailableDevices():
        pytest.skip("an OAK is attached")
    with pytest.raises(DeviceNotFound, match="no Luxonis OAK device found"):
        open_depthai_imu()


def test_pair_accel_to_gyro_interpolates_linearly():
    tg = np.array([10, 20, 30, 40], dtype=np.int64)
    ta = np.array([5, 25, 45], dtype=np.int64)
    accel = np.array([[0.0, 1.0, 2.0], [2.0, 1.0, 0.0], [4.0, 1.0, -2.0]])
    t, _, a = pair_accel_to_gyro(tg, np.zeros((4, 3)), ta, accel)
    np.testing.assert_array_equal(t, tg)
    np.testing.assert_allclose(a[:, 0], [0.5, 1.5, 2.5, 3.5])  # 0.1 per ns from (5, 0)
    np.testing.assert_allclose(a[:, 2], [1.5, 0.5, -0.5, -1.5])


def _report(seq, t_ns, xyz):
    ts = SimpleNamespace(sec=t_ns // 1_000_000_000, nsec=t_ns % 1_000_000_000)
    return SimpleNamespace(x=xyz[0], y=xyz[1], z=xyz[2], sequence=seq, timestamp=ts)


class _Queue:
    def __init__(self):
        self.messages = []

    def tryGetAll(self):  # depthai's name
        out, self.messages = self.messages, []
        return out


class _Closable:
    def __init__(self):
        self.calls = 0

    def stop(self):
        self.calls += 1

    def close(self):
        self.calls += 1


def test_reports_become_utc_samples_and_sequence_gaps_are_dropouts():
    mono0 = 5_000_000_000_000  # the steady clock the reports are stamped in
    utc_minus_mono = 1_750_000_000_000_000_000 - mono0
    queue = _Queue()
    device, pipeline = _Closable(), _Closable()
    imu = DepthaiImu(
        device=device,
        pipeline=pipeline,
        queue=queue,
        options=DepthaiImuOptions(),
        imu_type="BMI270",
        now_ns=lambda: mono0 + utc_minus_mono,
        monotonic_ns=lambda: mono0,
    )
    packets = []
    for k, seq in enumerate([7, 8, 9, 12, 13]):  # 10 and 11 missing
        t = mono0 - 100_000_000 + 5_000_000 * k
        packets.append(
            SimpleNamespace(
                gyroscope=_report(seq, t, (0.0, 0.0, 0.1 * k)),
                acceleroMeter=_report(seq, t - 1_000_000, (0.0, 0.0, 9.8)),
            )
        )
    queue.messages = [SimpleNamespace(packets=packets[:3]), SimpleNamespace(packets=packets[3:])]
    s = imu.read()
    assert len(s) == 5
    assert int(s.t_ns[0]) == mono0 - 100_000_000 + utc_minus_mono  # UTC = steady + offset
    np.testing.assert_allclose(s.gyro_rad_s[:, 2], [0.0, 0.1, 0.2, 0.3, 0.4])
    np.testing.assert_allclose(s.accel_m_s2[:, 2], 9.8)
    assert [d.lost_samples for d in imu.dropouts] == [2]
    assert imu.read() is None
    imu.close()
    imu.close()
    assert device.calls == pipeline.calls == 1
