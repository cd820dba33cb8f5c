"""Attitude by day on Earth: the Sun's disc in an image, the accelerometer's gravity, and
the two vectors' attitude (`sun_gravity_attitude`)."""

from horizon_nav.core.sun.attitude import (
    SunGravityAttitude,
    SunGravityFailed,
    gravity_up_cam,
    sun_gravity_attitude,
)
from horizon_nav.core.sun.disc import SunDisc, SunDiscFailed, find_sun_disc

__all__ = [
    "SunDisc",
    "SunDiscFailed",
    "SunGravityAttitude",
    "SunGravityFailed",
    "find_sun_disc",
    "gravity_up_cam",
    "sun_gravity_attitude",
]
