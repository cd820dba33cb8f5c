"""Where to point to tell an ambiguous fix's hypotheses apart.

When the horizon matches the map in several places (`core.integrity`: ``ambiguous``), the next
image should face where the horizons seen from those places differ most. One 360 degree sweep
at each hypothesis (`horizon_profile`); for each candidate heading, the RMS difference of the
horizon elevation between every pair of hypotheses over a level camera's field of view, in
pixels (``fx`` times radians); the heading whose least-separated pair is best separated wins.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np
from numpy.typing import ArrayLike, NDArray

from horizon_nav.core.camera import CameraModel
from horizon_nav.core.dem.terrain import Terrain
from horizon_nav.core.horizon.predict import HorizonOptions, horizon_profile, observer_above_ground

F64 = NDArray[np.float64]
SWEEP_STEP_DEG = 1.0
DEFAULT_HORIZON = HorizonOptions()


@dataclass(frozen=True)
class Discrimination:
    """``azimuth_deg`` the heading that best separates the hypotheses (None when none does),
    ``separation_px`` the RMS horizon difference of its least-separated pair there, and per
    candidate ``azimuths_deg`` / ``separation_by_azimuth_px``."""

    azimuth_deg: float | None
    separation_px: float
    azimuths_deg: F64
    separation_by_azimuth_px: F64


def discriminating_heading(
    terrain: Terrain,
    *,
    hypotheses_lat_lon_deg: ArrayLike,
    camera: CameraModel,
    azimuths_deg: ArrayLike | None = None,
    horizon: HorizonOptions = DEFAULT_HORIZON,
) -> Discrimination:
    """The heading that tells the hypotheses (K, 2: lat, lon deg; K >= 2) apart (module
    docstring). ``azimuths_deg``: the candidates (default every 10 degrees); a candidate where
    a hypothesis has no horizon in view scores 0."""
    ll = np.asarray(hypotheses_lat_lon_deg, dtype=np.float64).reshape(-1, 2)
    if ll.shape[0] < 2:
        raise ValueError(f"need at least 2 hypotheses, got {ll.shape[0]}")
    default = np.arange(36, dtype=np.float64) * 10.0
    cand: F64 = default if azimuths_deg is None else np.asarray(azimuths_deg, dtype=np.float64)
    sweep = np.arange(0.0, 360.0, SWEEP_STEP_DEG)
    el = np.empty((ll.shape[0], sweep.size))
    for k, (lat, lon) in enumerate(ll):
        obs = observer_above_ground(terrain, math.radians(lat), math.radians(lon))
        prof = horizon_profile(terrain, obs, np.radians(sweep), horizon)
        el[k] = np.where(prof.ok, prof.elevation_rad, np.nan)
    half = 0.5 * math.degrees(camera.hfov_rad)
    score = np.zeros(cand.size)
    for j, az in enumerate(cand):
        off = np.abs((sweep - az + 180.0) % 360.0 - 180.0)
        window = el[:, off <= half]
        worst = math.inf
        for a in range(ll.shape[0]):
            for b in range(a + 1, ll.shape[0]):
                d = window[a] - window[b]
                d = d[np.isfinite(d)]
                sep = camera.fx_px * math.sqrt(float(np.mean(d**2))) if d.size >= 3 else 0.0
                worst = min(worst, sep)
        score[j] = worst
    best = int(np.argmax(score))
    ok = score[best] > 0.0
    return Discrimination(azimuth_deg=float(cand[best]) if ok else None,
                          separation_px=float(score[best]), azimuths_deg=cand,
                          separation_by_azimuth_px=score)  # fmt: skip
