"""A simulated GNSS receiver (``gnss.backend = "sim"``): the `SimWorld`'s true position plus
noise, one fix per epoch (``rate_hz``, default 1 Hz) of the world's clock, as
`sim.gnss.simulated_gnss_fixes` draws them (east/north/up noise about the ellipsoid normal).

`read` returns the fixes of the epochs passed since the last read (the first read: since the
receiver was made), like a receiver whose output was buffered; a clock set backwards gives
nothing until it passes the last epoch again. ``latency_s`` holds each fix back that long after
its epoch (real receivers output 0.1 to 0.5 s after the epoch).
"""

from __future__ import annotations

import math
import threading
from dataclasses import dataclass

import numpy as np

from horizon_nav.appliance.hal.base import GnssFix
from horizon_nav.appliance.hal.sim_world import SimWorld
from horizon_nav.core.frames import body_to_geodetic
from horizon_nav.sim.gnss import simulated_gnss_fixes


@dataclass(frozen=True)
class SimGnssOptions:
    """Noise 1 sigma per horizontal axis and vertical; what every fix reports as its quality,
    HDOP and satellites; the output rate; ``latency_s`` (see the module docstring)."""

    sigma_horizontal_m: float = 1.5
    sigma_vertical_m: float = 3.0
    quality: int = 1
    hdop: float = 0.9
    satellites: int = 12
    rate_hz: float = 1.0
    latency_s: float = 0.0
    seed: int = 0

    def __post_init__(self) -> None:
        if not (self.sigma_horizontal_m >= 0.0 and self.sigma_vertical_m >= 0.0):
            raise ValueError("SimGnssOptions: the sigmas must be >= 0")
        if not (math.isfinite(self.latency_s) and self.latency_s >= 0.0):
            raise ValueError("SimGnssOptions: latency_s must be finite and >= 0")


class SimGnss:
    """`Gnss` on a `SimWorld` (module doc)."""

    def __init__(self, world: SimWorld, options: SimGnssOptions | None = None) -> None:
        self.options = o = options or SimGnssOptions()
        self.name = "sim"
        self.world = world
        lat, lon, h = body_to_geodetic(world.observer.p_body, world.terrain.body)
        self.truth_lat_deg = math.degrees(float(lat))
        self.truth_lon_deg = math.degrees(float(lon))
        self.truth_height_m = float(h)
        self._rng = np.random.default_rng([o.seed, 0x6E55])  # apart from the other sim noise
        self._lock = threading.Lock()
        self._after_ns = world.clock.now_ns()  # epochs up to here are delivered
        self._closed = False

    def read(self) -> list[GnssFix]:
        o = self.options
        with self._lock:
            if self._closed:
                return []
            until = self.world.clock.now_ns() - round(o.latency_s * 1e9)
            if until <= self._after_ns:
                return []
            fixes = simulated_gnss_fixes(
                self.truth_lat_deg, self.truth_lon_deg, self.truth_height_m,
                t0_ns=self._after_ns + 1, t1_ns=until,
                sigma_horizontal_m=o.sigma_horizontal_m, sigma_vertical_m=o.sigma_vertical_m,
                rng=self._rng, rate_hz=o.rate_hz, quality=o.quality, hdop=o.hdop,
                satellites=o.satellites, body=self.world.terrain.body,
            )  # fmt: skip
            self._after_ns = until
        return [GnssFix(**f) for f in fixes]

    def close(self) -> None:
        with self._lock:
            self._closed = True
