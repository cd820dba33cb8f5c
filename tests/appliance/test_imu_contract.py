"""What every `Imu` backend must do, checked on each one that runs here: the ICM-42688-P driver
on its fake bus, and the serial IMU through a pseudo-terminal."""

from __future__ import annotations

from collections.abc import Callable, Iterator
from dataclasses import dataclass

import numpy as np
import pytest
from imu_test_support import G0, FrameSource, PtyLink, icm_rig, slow_turn_truth

from horizon_nav.appliance.hal.base import HalError, Imu
from horizon_nav.appliance.hal.imu_serial import SerialImu, SerialImuOptions
from horizon_nav.core.imu.samples import ImuSamples


@dataclass
class Backend:
    imu: Imu
    produce: Callable[[float], None]  # let the device make this many seconds of samples
    gyro_rad_s: tuple[float, float, float]  # what it is measuring
    accel_m_s2: tuple[float, float, float]


def _icm() -> Iterator[Backend]:
    rig = icm_rig(slow_turn_truth, bus_hz=None)  # transfers take no time: "nothing new" holds
    yield Backend(rig.imu, rig.clock.advance, (0.0, 0.0, 0.1), (0.0, 0.0, G0))
    rig.imu.close()


def _serial() -> Iterator[Backend]:
    link = PtyLink()
    src = FrameSource(rate_rad_s=(0.0, 0.0, 0.1), z_sine_rad_s=0.0)
    imu = SerialImu(link.port, options=SerialImuOptions(port=link.name))

    def produce(seconds: float) -> None:
        data = b"".join(src.frame()[0] for _ in range(round(seconds * src.rate_hz)))
        link.write(data)
        link.wait_readable(len(data))

    yield Backend(imu, produce, (0.0, 0.0, 0.1), src.accel_m_s2)
    imu.close()
    link.close()


@pytest.fixture(params=["icm42688", "serial"])
def backend(request: pytest.FixtureRequest) -> Iterator[Backend]:
    yield from {"icm42688": _icm, "serial": _serial}[request.param]()


def test_is_an_imu(backend):
    assert isinstance(backend.imu, Imu)
    assert isinstance(backend.imu.name, str) and backend.imu.name
    assert backend.imu.rate_hz > 0


def test_read_returns_time_ordered_samples_in_si_units(backend):
    backend.produce(0.2)
    s = backend.imu.read()
    assert isinstance(s, ImuSamples)
    assert len(s) >= 0.2 * backend.imu.rate_hz * 0.8
    assert s.t_ns.dtype == np.int64 and s.gyro_rad_s.shape == s.accel_m_s2.shape == (len(s), 3)
    assert np.all(np.diff(s.t_ns) > 0)
    np.testing.assert_allclose(s.median_period_s, 1.0 / backend.imu.rate_hz, rtol=0.01)
    # rad/s and m/s^2 (not dps, not g): the means match what the device measures
    np.testing.assert_allclose(s.gyro_rad_s.mean(axis=0), backend.gyro_rad_s, atol=1e-3)
    np.testing.assert_allclose(s.accel_m_s2.mean(axis=0), backend.accel_m_s2, atol=5e-3)


def test_read_drains_and_then_returns_none(backend):
    backend.produce(0.1)
    assert backend.imu.read() is not None
    assert backend.imu.read() is None


def test_consecutive_reads_continue_in_time(backend):
    backend.produce(0.1)
    a = backend.imu.read()
    backend.produce(0.1)
    b = backend.imu.read()
    assert a is not None and b is not None
    step_s = (int(b.t_ns[0]) - int(a.t_ns[-1])) * 1e-9
    assert 0 < step_s < 1.5 / backend.imu.rate_hz  # the next sample, nothing lost or repeated


def test_close_is_idempotent_and_reads_after_close_fail(backend):
    backend.imu.close()
    backend.imu.close()
    with pytest.raises(HalError):
        backend.imu.read()
