"""Simulated GNSS truth: the fixes a receiver standing at a known position would report.

`simulated_gnss_fixes` gives one fix per receiver epoch (whole multiples of ``1 / rate_hz``
seconds of UTC, as receivers solve) within ``[t0_ns, t1_ns]``, the position perturbed in the
local east-north-up frame of the ellipsoid normal: east and north each ``N(0,
sigma_horizontal_m^2)`` (so the radial horizontal error is Rayleigh; its median is 1.18 sigma),
up ``N(0, sigma_vertical_m^2)``. Errors are independent from epoch to epoch; a real receiver's
wander slowly (correlated over minutes), which matters when fixes are averaged, not here.

The fixes are plain dicts with the fields of `appliance.hal.base.GnssFix` (and of the capture
bundle's gnss.json), so both the simulator's bundles and the sim GNSS backend use them.
"""

from __future__ import annotations

import math
from typing import Any

import numpy as np

from horizon_nav.core.bodies import EARTH, Body
from horizon_nav.core.frames import R_enu_from_body, body_to_geodetic, geodetic_to_body

NS_PER_S = 1_000_000_000


def epochs_ns(t0_ns: int, t1_ns: int, rate_hz: float = 1.0) -> list[int]:
    """The receiver epochs (multiples of ``1 / rate_hz`` s since the Unix epoch) in
    ``[t0_ns, t1_ns]``."""
    if not (math.isfinite(rate_hz) and 0.0 < rate_hz <= 100.0):
        raise ValueError(f"rate_hz must be within (0, 100], got {rate_hz!r}")
    step = round(NS_PER_S / rate_hz)
    first = -(-int(t0_ns) // step) * step  # ceil
    return list(range(first, int(t1_ns) + 1, step))


def simulated_gnss_fixes(
    lat_deg: float,
    lon_deg: float,
    height_m: float,
    *,
    t0_ns: int,
    t1_ns: int,
    sigma_horizontal_m: float,
    sigma_vertical_m: float,
    rng: np.random.Generator,
    rate_hz: float = 1.0,
    quality: int = 1,
    hdop: float = 0.9,
    satellites: int = 12,
    body: Body = EARTH,
) -> list[dict[str, Any]]:
    """GNSS fixes around the true geodetic position (``height_m`` above the ellipsoid) at
    every epoch in ``[t0_ns, t1_ns]``; see the module docstring."""
    if not (sigma_horizontal_m >= 0.0 and sigma_vertical_m >= 0.0):
        raise ValueError(
            f"GNSS sigmas must be >= 0, got {sigma_horizontal_m!r} horizontal, "
            f"{sigma_vertical_m!r} vertical"
        )
    times = epochs_ns(t0_ns, t1_ns, rate_hz)
    if not times:
        return []
    lat, lon = math.radians(lat_deg), math.radians(lon_deg)
    p = geodetic_to_body(lat, lon, height_m, body)
    sigma = np.array([sigma_horizontal_m, sigma_horizontal_m, sigma_vertical_m])
    err_enu = rng.standard_normal((len(times), 3)) * sigma
    # Exact: offset the body-fixed point along the local axes and convert back.
    q = p + err_enu @ R_enu_from_body(lat, lon)
    la, lo, h = body_to_geodetic(q, body)
    return [
        {
            "t_ns": int(t),
            "lat_deg": math.degrees(float(la[i])),
            "lon_deg": math.degrees(float(lo[i])),
            "height_m": float(h[i]),
            "quality": int(quality),
            "hdop": float(hdop),
            "satellites": int(satellites),
        }
        for i, t in enumerate(times)
    ]
