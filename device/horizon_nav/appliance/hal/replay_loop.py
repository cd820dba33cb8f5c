"""One recorded press, replayed again and again: the soak test's camera and IMU.

`LoopingReplay` holds a capture bundle and hands out, press after press, its star frame, then
its horizon frame, and an IMU stream in which the recorded slew plays out after each star
frame (the still part of the recording, cycled, between presses). Each press replays at the
recorded times: `rewind` sets the (manual) clock back to a little before the recorded star
image, so the star-to-body frame of every press is the recorded one. The IMU's timestamps
follow the clock, so the device sees that step back as a real clock correction would look.
"""

from __future__ import annotations

import numpy as np
from numpy.typing import NDArray

from horizon_nav.appliance.hal.base import Frame, HalError, SelfTestResult
from horizon_nav.appliance.hal.clock_sim import SimClock
from horizon_nav.core.bundle import Bundle
from horizon_nav.core.imu.samples import ImuSamples

S = 1_000_000_000
LEAD_S = 2.5  # the clock is rewound to this long before the recorded star image


class LoopingReplay:
    """The shared state of the looping camera and IMU (see the module docstring)."""

    def __init__(self, bundle: Bundle, clock: SimClock) -> None:
        if clock.speed is not None:
            raise ValueError("LoopingReplay needs a manual SimClock (speed=None)")
        self.bundle = bundle
        self.clock = clock
        imu = bundle.imu
        self.t_star_ns = int(bundle.info.star.t_ns)
        self.dt_ns = int(np.median(np.diff(imu.t_ns)))
        still = imu.t_ns < self.t_star_ns - S // 10
        if int(still.sum()) < 10:
            raise HalError(f"bundle {bundle.info.bundle_id}: under 10 still IMU samples before "
                           "the star image; record a press that holds still first")  # fmt: skip
        self._still_gyro = imu.gyro_rad_s[still]
        self._still_accel = imu.accel_m_s2[still]
        self._next_t_ns = 0  # the next IMU sample's time
        self._k = 0  # still-template index
        self._in_press = False
        self.camera = _Camera(self)
        self.imu = _Imu(self)
        self.presses = 0

    def rewind(self) -> None:
        """Before a press: the clock back to LEAD_S before the recorded star image (and a
        microsecond more each time, so that every press has its own capture id)."""
        self.clock.set_ns(self.t_star_ns - int(LEAD_S * S) - 1000 * self.presses)
        self._next_t_ns = self.clock.now_ns()
        self._in_press = False

    def samples_until(self, t_ns: int) -> ImuSamples | None:
        """The IMU samples in (last read, t_ns]: the recording inside a press, still outside."""
        if self._next_t_ns == 0:
            self._next_t_ns = t_ns
        n = (t_ns - self._next_t_ns) // self.dt_ns + 1
        if n <= 0:
            return None
        t = self._next_t_ns + self.dt_ns * np.arange(n, dtype=np.int64)
        self._next_t_ns = int(t[-1]) + self.dt_ns
        gyro, accel = self._still(n)
        if self._in_press:
            rec = self.bundle.imu
            idx = np.searchsorted(rec.t_ns, t)
            inside = (idx < len(rec.t_ns)) & (t >= self.t_star_ns)
            j = np.clip(idx[inside], 0, len(rec.t_ns) - 1)
            gyro[inside], accel[inside] = rec.gyro_rad_s[j], rec.accel_m_s2[j]
            after = t > rec.t_ns[-1]
            accel[after] = rec.accel_m_s2[-1]  # still, at the horizon pointing
        return ImuSamples(t, gyro, accel)

    def _still(self, n: int) -> tuple[NDArray[np.float64], NDArray[np.float64]]:
        m = len(self._still_gyro)
        i = (self._k + np.arange(n)) % m
        self._k = int((self._k + n) % m)
        return self._still_gyro[i].copy(), self._still_accel[i].copy()

    def frame(self, role: str) -> Frame:
        info = self.bundle.info
        exposure = info.star if role == "star" else info.horizon
        if role == "star":
            self._in_press = True
            self.presses += 1
        t_end = int(exposure.t_ns) + round(0.5 * exposure.exposure_s * 1e9)
        wait_s = (t_end - self.clock.now_ns()) * 1e-9
        if wait_s > 0:
            self.clock.sleep(wait_s)
        image = self.bundle.star if role == "star" else self.bundle.horizon
        return Frame(image=image.copy(), t_ns=int(exposure.t_ns),
                     exposure_s=float(exposure.exposure_s), gain=float(exposure.gain),
                     metadata={"backend": "replay-loop", "role": role,
                               "press": self.presses})  # fmt: skip


class _Camera:
    name = "replay-loop camera"

    def __init__(self, loop: LoopingReplay) -> None:
        self.loop = loop
        self._next = "star"

    def capture(self, *, exposure_s: float, gain: float) -> Frame:
        role, self._next = self._next, "horizon" if self._next == "star" else "star"
        return self.loop.frame(role)

    def reset(self) -> None:
        """The next frame is a star frame (a press that failed part-way)."""
        self._next = "star"

    def close(self) -> None:
        pass


class _Imu:
    name = "replay-loop imu"

    def __init__(self, loop: LoopingReplay) -> None:
        self.loop = loop
        self.rate_hz = S / loop.dt_ns

    def read(self) -> ImuSamples | None:
        return self.loop.samples_until(self.loop.clock.now_ns())

    def self_test(self) -> SelfTestResult:
        return SelfTestResult(True, {})  # a recording cannot be tested

    def close(self) -> None:
        pass
