"""A simulated IMU: the `SimWorld`'s attitude history sampled through `sim.imu`'s error models.

Samples lie on a fixed grid, ``rate_hz`` from the clock's time when the IMU was opened
(``t_k = t_open + round(k * 1e9 / rate_hz)`` UTC ns); `SimImu.read` returns those between the
last read and the clock's now, like draining a FIFO. Their truth is the world's rate
(`SimWorld.omega_imu_rad_s`) and specific force (``+g`` up), their errors those of
`sim.imu.ImuErrorModel` (``"mems"``: ICM-42688 class; ``"tactical"``: LN-200S class) streamed
by `sim.imu.ImuErrorProcess`, so a bias, its drift and the scale factor hold across reads.

Faults, to test the state machine: ``dropouts_ns`` windows (or `SimImu.add_dropout` at run
time) deliver no samples (the sensor's errors keep evolving), and ``fail_self_test`` makes
`self_test` report a failure. A read after a pause longer than ``max_backlog_s`` returns only
the newest ``max_backlog_s`` (a FIFO overflow; logged), the older errors advanced in closed form.
"""

from __future__ import annotations

import logging
import math
import threading
from dataclasses import dataclass

import numpy as np

from horizon_nav.appliance.hal.base import HalError, SelfTestResult
from horizon_nav.appliance.hal.sim_world import SimWorld
from horizon_nav.core.imu.samples import ImuSamples
from horizon_nav.sim.imu import (
    PROFILES,
    REFERENCE_TEMPERATURE_C,
    ImuErrorModel,
    ImuErrorProcess,
    ImuUnitErrors,
)

log = logging.getLogger(__name__)


@dataclass(frozen=True)
class SimImuOptions:
    """``profile`` ("mems" or "tactical", see `sim.imu.PROFILES`) or an explicit ``model``
    (overrides it); ``rate_hz`` (200); ``seed`` of the sensor's errors; ``ideal`` (False): no
    errors at all; ``dropouts_ns``: ``(start_ns, end_ns)`` UTC windows without samples;
    ``max_backlog_s`` (60): the most a single read returns; ``fail_self_test`` (False);
    ``unit``: the part's own errors (None: a unit drawn from ``seed``, as
    `ImuUnitErrors.for_device`), read at ``temperature_c``."""

    profile: str = "mems"
    model: ImuErrorModel | None = None
    rate_hz: float = 200.0
    seed: int = 0
    ideal: bool = False
    dropouts_ns: tuple[tuple[int, int], ...] = ()
    max_backlog_s: float = 60.0
    fail_self_test: bool = False
    unit: ImuUnitErrors | None = None
    temperature_c: float = REFERENCE_TEMPERATURE_C

    def __post_init__(self) -> None:
        if self.model is None and self.profile not in PROFILES:
            raise ValueError(f"profile must be one of {sorted(PROFILES)}, got {self.profile!r}")
        if not (math.isfinite(self.rate_hz) and 0.0 < self.rate_hz <= 100_000.0):
            raise ValueError(f"rate_hz must be in (0, 1e5], got {self.rate_hz!r}")
        if not self.max_backlog_s > 0:
            raise ValueError(f"max_backlog_s must be > 0, got {self.max_backlog_s}")
        for start, end in self.dropouts_ns:
            if end <= start:
                raise ValueError(f"dropout window ({start}, {end}) ns must end after it starts")

    @property
    def error_model(self) -> ImuErrorModel:
        return PROFILES[self.profile] if self.model is None else self.model


class SimImu:
    """`Imu` sampling the `SimWorld` (see the module docstring)."""

    def __init__(self, world: SimWorld, *, options: SimImuOptions = SimImuOptions()) -> None:
        self.world = world
        self.options = options
        self.model = options.error_model
        self.rate_hz = float(options.rate_hz)
        self.name = f"sim {self.model.name}"
        unit = options.unit or ImuUnitErrors.for_device(self.model, options.seed)
        self._errors = ImuErrorProcess(self.model, rate_hz=self.rate_hz, ideal=options.ideal,
                                       rng=np.random.default_rng(options.seed), unit=unit,
                                       temperature_c=options.temperature_c)  # fmt: skip
        self._lock = threading.Lock()
        self._t_open_ns = world.clock.now_ns()
        self._next_k = 0
        self._dropouts: list[tuple[int, int]] = [(int(a), int(b)) for a, b in options.dropouts_ns]
        self._closed = False

    def sample_time_ns(self, k: int) -> int:
        """UTC ns of sample ``k`` on the grid (0: the time the IMU was opened)."""
        return self._t_open_ns + round(k * 1e9 / self.rate_hz)

    def add_dropout(self, start_ns: int, duration_s: float) -> None:
        """No samples from ``start_ns`` for ``duration_s`` (fault injection)."""
        if not (math.isfinite(duration_s) and duration_s > 0):
            raise ValueError(f"duration_s must be finite and > 0, got {duration_s!r}")
        with self._lock:
            self._dropouts.append((int(start_ns), int(start_ns) + round(duration_s * 1e9)))

    def _last_k(self, now_ns: int) -> int:
        """The last grid index at or before ``now_ns``."""
        k = math.floor((now_ns - self._t_open_ns) * self.rate_hz / 1e9)
        while k >= 0 and self.sample_time_ns(k) > now_ns:
            k -= 1
        while self.sample_time_ns(k + 1) <= now_ns:
            k += 1
        return k

    def read(self) -> ImuSamples | None:
        """The samples since the last read, up to the clock's now (None if none)."""
        if self._closed:
            raise HalError("sim IMU: read() after close(); open a new SimImu")
        now = self.world.clock.now_ns()
        with self._lock:
            k_last = self._last_k(now)
            first = self._next_k
            if k_last < first:
                return None
            backlog = math.ceil(self.options.max_backlog_s * self.rate_hz)
            if k_last - first + 1 > backlog:
                lost = k_last - first + 1 - backlog
                log.warning(
                    "sim IMU: %d samples (%.1f s) not read in time, FIFO overflowed; read more "
                    "often",
                    lost,
                    lost / self.rate_hz,
                )
                self._errors.skip(lost)
                first += lost
            k = np.arange(first, k_last + 1, dtype=np.int64)
            self._next_k = k_last + 1
            t = self._t_open_ns + np.round(k * 1e9 / self.rate_hz).astype(np.int64)
            gyro, accel = self._errors.apply(
                self.world.omega_imu_rad_s(t), self.world.specific_force_imu_m_s2(t)
            )
            keep = np.ones(t.size, dtype=bool)
            for start, end in self._dropouts:
                keep &= ~((t >= start) & (t < end))
        if not keep.any():
            return None
        return ImuSamples(t[keep], gyro[keep], accel[keep])

    def self_test(self) -> SelfTestResult:
        m = self.model
        details = {
            "rate_hz": self.rate_hz,
            "gyro_noise_density_rad_s_rthz": m.gyro_noise_density,
            "accel_noise_density_m_s2_rthz": m.accel_noise_density,
        }
        if self.options.fail_self_test:
            return SelfTestResult(
                ok=False,
                details=details,
                reason="sim IMU: self-test failure injected (SimImuOptions.fail_self_test)",
            )
        return SelfTestResult(ok=True, details=details)

    def close(self) -> None:
        self._closed = True
