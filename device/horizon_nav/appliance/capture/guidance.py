"""Slew guidance: where the boresight points, and how far from the target direction."""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np
from numpy.typing import NDArray

F64 = NDArray[np.float64]


@dataclass(frozen=True)
class Pointing:
    azimuth_rad: float  # clockwise from north, [0, 2 pi)
    elevation_rad: float
    roll_rad: float = 0.0  # about the boresight; positive when the image's right edge dips


def boresight_pointing(R_cam_from_body: F64, R_enu_from_body: F64) -> Pointing:
    """Azimuth / elevation of the camera's boresight (its +z axis) at the site, and its roll
    (camera +x right, +y down: level when +y points as far down as it can)."""
    axes_enu = np.asarray(R_enu_from_body) @ np.asarray(R_cam_from_body).T  # columns x, y, z
    d = axes_enu[:, 2]
    az = math.atan2(float(d[0]), float(d[1])) % (2.0 * math.pi)
    el = math.atan2(float(d[2]), math.hypot(float(d[0]), float(d[1])))
    roll = math.atan2(-float(axes_enu[2, 0]), -float(axes_enu[2, 1]))
    return Pointing(az, el, roll)


def wrap_pi(angle_rad: float) -> float:
    """The angle in [-pi, pi)."""
    return (angle_rad + math.pi) % (2.0 * math.pi) - math.pi
