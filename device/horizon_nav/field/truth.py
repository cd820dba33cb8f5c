"""The GNSS truth of one capture bundle, from its gnss.json.

Only fixes of NMEA quality >= ``min_quality`` (1: a GPS fix; 4: RTK fixed) count. Two ways:

* ``median`` (the default): the per-coordinate median of the good fixes in the bundle (the
  device keeps those from shortly before the star image until after the horizon image, about
  10-15 s while the user stands still). A median ignores a glitched epoch; it does not average
  away a receiver's slow wander, which is correlated over minutes.
* ``nearest``: the good fix nearest in time to the horizon image.

``dt_s`` is the time from the horizon image to the nearest good fix: seconds apart mean the
device clock and GNSS time disagree (a device without network or RTC), which ``median`` does
not mind (the device chose the fixes on its own clock) but ``nearest`` does.
"""

from __future__ import annotations

import math
from dataclasses import asdict, dataclass
from typing import Any, Literal

import numpy as np

from horizon_nav.core.bodies import Body
from horizon_nav.core.frames import R_enu_from_body, geodetic_to_body

TruthMethod = Literal["median", "nearest"]


@dataclass(frozen=True)
class GnssTruth:
    """The truth: geodetic (``height_m`` above the ellipsoid), from ``n_fixes`` good fixes out
    of ``n_received``; ``t_ns`` of the nearest one and ``dt_s`` from the horizon image to it;
    the worst ``quality`` and the median ``hdop`` of those used; ``spread_m``: how far the used
    fixes lie from the truth horizontally (95th percentile), a check that the user stood still;
    ``receive_lag_s``: the smallest (device clock when read - fix time) when the device
    recorded it: the receiver's output latency (0.1-0.5 s) plus the device clock's error (the
    smallest, as fixes buffered while the device was busy solving are read late)."""

    method: str
    lat_deg: float
    lon_deg: float
    height_m: float
    n_fixes: int
    n_received: int
    t_ns: int
    dt_s: float
    quality: int
    hdop: float | None
    spread_m: float
    receiver: str
    receive_lag_s: float | None = None

    def to_json(self) -> dict[str, Any]:
        return asdict(self)


def gnss_truth(
    gnss: dict[str, Any] | None,
    horizon_t_ns: int,
    body: Body,
    *,
    method: TruthMethod = "median",
    min_quality: int = 1,
) -> GnssTruth | str:
    """The truth from a bundle's (checked) gnss.json, or why there is none."""
    if gnss is None:
        return "no gnss.json (recorded without a GNSS receiver)"
    fixes = gnss["fixes"]
    good = [f for f in fixes if f["quality"] >= min_quality]
    if not good:
        if not fixes:
            return f"gnss.json holds no fixes ({gnss['receiver']}: no position yet?)"
        best = max(f["quality"] for f in fixes)
        return (f"none of the {len(fixes)} GNSS fixes has quality >= {min_quality} (best "
                f"{best}: the receiver had no fix yet)")  # fmt: skip
    dt = np.array([(f["t_ns"] - horizon_t_ns) / 1e9 for f in good])
    k = int(np.argmin(np.abs(dt)))
    used = good if method == "median" else [good[k]]
    lat = float(np.median([f["lat_deg"] for f in used]))
    lon = float(np.median([f["lon_deg"] for f in used]))
    h = float(np.median([f["height_m"] for f in used]))
    # horizontal spread of the used fixes about the truth
    R = R_enu_from_body(math.radians(lat), math.radians(lon))
    p0 = geodetic_to_body(math.radians(lat), math.radians(lon), h, body)
    pts = geodetic_to_body(
        np.radians([f["lat_deg"] for f in used]),
        np.radians([f["lon_deg"] for f in used]),
        np.array([f["height_m"] for f in used]),
        body,
    )
    en = (pts - p0) @ R[:2].T
    spread = float(np.percentile(np.hypot(en[:, 0], en[:, 1]), 95))
    hdops = [f["hdop"] for f in used if f["hdop"] is not None]
    lags = [(f["received_t_ns"] - f["t_ns"]) / 1e9 for f in fixes if "received_t_ns" in f]
    return GnssTruth(
        method=method, lat_deg=lat, lon_deg=lon, height_m=h, n_fixes=len(used),
        n_received=len(fixes), t_ns=int(good[k]["t_ns"]), dt_s=float(dt[k]),
        quality=int(min(f["quality"] for f in used)),
        hdop=float(np.median(hdops)) if hdops else None, spread_m=spread,
        receiver=str(gnss["receiver"]),
        receive_lag_s=float(min(lags)) if lags else None,
    )  # fmt: skip
