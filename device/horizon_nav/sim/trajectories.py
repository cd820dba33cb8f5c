"""Truth trajectories for the navigation-filter scenarios (the paper's two, PAPER.md item 9).

- ``traverse``: walking (or driving) at constant horizontal speed toward a landmark, the
  camera on it. The landmark is the highest point of the horizon seen from the start (the
  peak one would head for); the height follows the DEM ``eye_height_m`` above the ground, so
  the vertical speed changes with the slope, as it does for a real traverse.
- ``rotation``: standing still and turning on the spot, one image every step, a full turn
  over the run (an astronaut photographing the horizon all around).

Every epoch carries the true position, velocity and camera attitude. The camera is aimed at
the horizon (boresight at the horizon's elevation in that azimuth, no roll), as a user aims it:
a level camera would miss a horizon more than half the field of view up or down.
"""

from __future__ import annotations

import math
from dataclasses import dataclass
from typing import Literal

import numpy as np
from numpy.typing import NDArray

from horizon_nav.core.dem.errors import DemOutsideCoverage
from horizon_nav.core.dem.terrain import Terrain
from horizon_nav.core.frames import R_cam_from_enu, R_enu_from_body_radial
from horizon_nav.core.horizon.predict import (
    HorizonOptions,
    horizon_profile,
    observer_above_ground,
    observer_at,
)
from horizon_nav.core.profile_fit.ground import on_ground

F64 = NDArray[np.float64]
ScenarioName = Literal["traverse", "rotation"]
SCENARIOS: tuple[ScenarioName, ...] = ("traverse", "rotation")


@dataclass(frozen=True)
class TruthEpoch:
    """The truth at one image: time (s from the start), position (m) and velocity (m/s) in
    the body frame, and the camera's azimuth and attitude."""

    t_s: float
    p_body: F64
    v_body: F64
    azimuth_rad: float
    R_cam_from_body: F64


def epoch_times(duration_s: float = 60.0, interval_s: float = 2.0) -> F64:
    """Image times 0, interval, ..., duration (the paper: every 2 s for 60 s, 31 images)."""
    if not (interval_s > 0 and duration_s >= 0):
        raise ValueError(f"need interval_s > 0 and duration_s >= 0, got {interval_s}, {duration_s}")
    n = math.floor(duration_s / interval_s + 1e-9) + 1
    out: F64 = np.arange(n) * interval_s
    return out


def landmark_azimuth(terrain: Terrain, lat_rad: float, lon_rad: float, samples: int = 72) -> float:
    """Azimuth (rad) of the highest horizon point seen from the site."""
    obs = observer_above_ground(terrain, lat_rad, lon_rad)
    az = np.arange(samples) * (2.0 * math.pi / samples)
    prof = horizon_profile(terrain, obs, az, HorizonOptions(method="sweep"))
    el = np.where(prof.ok, prof.elevation_rad, -np.inf)
    return float(az[int(np.argmax(el))])


def horizon_elevation(terrain: Terrain, p_body: F64, azimuth_rad: float) -> float:
    """Elevation (rad) of the horizon seen from ``p_body`` in one azimuth (0 if none)."""
    prof = horizon_profile(terrain, observer_at(terrain, p_body), np.array([azimuth_rad]),
                           HorizonOptions(method="sweep"))  # fmt: skip
    return float(prof.elevation_rad[0]) if bool(prof.ok[0]) else 0.0


def traverse(
    terrain: Terrain,
    lat_rad: float,
    lon_rad: float,
    *,
    heading_rad: float,
    speed_m_s: float,
    times_s: F64,
    eye_height_m: float = 1.7,
) -> list[TruthEpoch]:
    """Constant horizontal velocity along ``heading_rad`` from the site, the camera looking
    along it. ``DemOutsideCoverage`` if the path leaves the DEM."""
    start = observer_above_ground(terrain, lat_rad, lon_rad, height_above_ground_m=eye_height_m)
    R0 = start.R_enu_from_body
    d = R0.T @ np.array([math.sin(heading_rad), math.cos(heading_rad), 0.0])
    positions = []
    for t in times_s:
        p = on_ground(terrain, start.p_body + d * (speed_m_s * float(t)), eye_height_m)
        if p is None:
            raise DemOutsideCoverage(
                f"the traverse leaves the DEM after {float(t):.0f} s: choose another site"
            )
        positions.append(p)
    P = np.array(positions)
    # The velocity at each image: central differences of the path (one-sided at the ends).
    V = np.gradient(P, np.asarray(times_s, dtype=np.float64), axis=0) if len(P) > 1 else P * 0
    out = []
    for t, p, v in zip(times_s, P, V, strict=True):
        el = horizon_elevation(terrain, p, heading_rad)
        R = R_cam_from_enu(heading_rad, el) @ R_enu_from_body_radial(p)
        out.append(TruthEpoch(float(t), p, v, heading_rad, R))
    return out


def rotation(
    terrain: Terrain,
    lat_rad: float,
    lon_rad: float,
    *,
    azimuth0_rad: float,
    times_s: F64,
    turns: float = 1.0,
    eye_height_m: float = 1.7,
) -> list[TruthEpoch]:
    """Standing at the site, turning ``turns`` full circles clockwise over ``times_s``."""
    obs = observer_above_ground(terrain, lat_rad, lon_rad, height_above_ground_m=eye_height_m)
    t = np.asarray(times_s, dtype=np.float64)
    span = float(t[-1] - t[0]) if t.size > 1 else 1.0
    out = []
    for tk in t:
        az = (azimuth0_rad + 2.0 * math.pi * turns * (tk - t[0]) / span) % (2.0 * math.pi)
        el = horizon_elevation(terrain, obs.p_body, az)
        R = R_cam_from_enu(az, el) @ obs.R_enu_from_body
        out.append(TruthEpoch(float(tk), obs.p_body.copy(), np.zeros(3), az, R))
    return out
