"""Shared pieces of the IMU backend tests: truths, the ICM-42688 rig, a pty serial link."""

from __future__ import annotations

import contextlib
import math
import os
import time
from dataclasses import dataclass

import numpy as np

from horizon_nav.appliance.hal.clock_sim import SimClock
from horizon_nav.appliance.hal.fake_icm42688 import FakeIcm42688Bus
from horizon_nav.appliance.hal.imu_icm42688 import Icm42688Imu, Icm42688Options
from horizon_nav.appliance.hal.imu_serial import encode_frame

T0_NS = 1_750_000_000_000_000_000  # 2025-06-15, UTC ns
G0 = 9.80665


def moving_truth(t_ns: int) -> tuple[np.ndarray, np.ndarray]:
    """A device turning about all three axes (rad/s) and shaken a little (m/s^2)."""
    s = (t_ns - T0_NS) * 1e-9
    gyro = np.array([0.5 * math.sin(2 * math.pi * 0.7 * s), 0.2 * math.cos(1.9 * s), -0.3])
    accel = np.array([0.3, -0.2 * math.sin(3.0 * s), G0 + 0.1 * math.cos(s)])
    return gyro, accel


def still_truth(t_ns: int) -> tuple[np.ndarray, np.ndarray]:
    """At rest on Earth, z up, turning only slowly (a tiny rate keeps the gyro non-zero)."""
    return np.array([0.0, 0.0, 0.0]), np.array([0.0, 0.0, G0])


def slow_turn_truth(t_ns: int) -> tuple[np.ndarray, np.ndarray]:
    """0.1 rad/s about z, at rest otherwise (the contract test's SI check)."""
    return np.array([0.0, 0.0, 0.1]), np.array([0.0, 0.0, G0])


@dataclass
class IcmRig:
    clock: SimClock
    fake: FakeIcm42688Bus
    imu: Icm42688Imu


def icm_rig(
    truth=moving_truth, *, options: Icm42688Options | None = None, **fake_kw: object
) -> IcmRig:
    clock = SimClock(T0_NS)
    fake = FakeIcm42688Bus(truth, clock, **fake_kw)  # type: ignore[arg-type]
    imu = Icm42688Imu(
        fake, options=options or Icm42688Options(), now_ns=clock.now_ns, sleep_s=clock.sleep
    )
    return IcmRig(clock, fake, imu)


class PtyLink:
    """A pseudo-terminal pair: ``port`` is pyserial on the slave side, ``write`` feeds the
    master side (what the IMU would send)."""

    def __init__(self, baud: int = 921600) -> None:
        import serial

        self.master_fd, self.slave_fd = os.openpty()
        self.name = os.ttyname(self.slave_fd)
        self.port = serial.Serial(self.name, baudrate=baud, timeout=0)  # raw mode, no echo

    def write(self, data: bytes) -> None:
        view = memoryview(data)
        while view:
            n = os.write(self.master_fd, view[:1024])
            view = view[n:]

    def wait_readable(self, nbytes: int, timeout_s: float = 3.0) -> None:
        """Until the slave holds ``nbytes`` (the pty hands data over asynchronously)."""
        deadline = time.monotonic() + timeout_s
        while self.port.in_waiting < nbytes:
            if time.monotonic() > deadline:
                raise TimeoutError(f"pty delivered {self.port.in_waiting} of {nbytes} bytes")
            time.sleep(0.001)

    def close(self) -> None:
        self.port.close()
        for fd in (self.master_fd, self.slave_fd):
            with contextlib.suppress(OSError):
                os.close(fd)


@dataclass
class FrameSource:
    """Frames of a tactical IMU turning at ``rate_rad_s`` + a sine on z, at ``rate_hz``; the
    deltas are the exact integrals over each interval (so rate = delta / dt is their mean)."""

    rate_hz: float = 400.0
    seq: int = 0
    sensor_time_us: int = 10_000_000
    rate_rad_s: tuple[float, float, float] = (0.2, -0.1, 0.05)
    z_sine_rad_s: float = 0.1  # amplitude of a 1 rad/s sine added on z
    accel_m_s2: tuple[float, float, float] = (0.1, 0.0, 1.625)  # on the Moon

    @property
    def dt_us(self) -> int:
        return round(1e6 / self.rate_hz)

    def mean_rate(self, t0_us: int, t1_us: int) -> np.ndarray:
        a, b = t0_us * 1e-6, t1_us * 1e-6
        sine_mean = -(math.cos(b) - math.cos(a)) / (b - a)  # mean of sin(t) over [a, b]
        w = np.array(self.rate_rad_s, dtype=float)
        w[2] += self.z_sine_rad_s * sine_mean
        return w

    def frame(self, *, status: int = 0, skip: int = 0) -> tuple[bytes, np.ndarray, np.ndarray]:
        """The next frame (after dropping ``skip`` frames) and its mean rate and accel."""
        self.seq += skip
        self.sensor_time_us += skip * self.dt_us
        t0 = self.sensor_time_us
        t1 = t0 + self.dt_us
        dt = self.dt_us * 1e-6
        rate = self.mean_rate(t0, t1)
        accel = np.array(self.accel_m_s2)
        data = encode_frame(
            seq=self.seq,
            sensor_time_us=t1,
            delta_angle_rad=rate * dt,
            delta_velocity_m_s=accel * dt,
            status=status,
        )
        self.seq += 1
        self.sensor_time_us = t1
        return data, rate, accel
