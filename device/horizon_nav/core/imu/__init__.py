"""IMU: timestamped samples, gyro integration through the slew, bias, CSV input/output."""

from horizon_nav.core.imu.integrate import (
    BiasEstimate,
    GyroNoise,
    Slew,
    SlewFailed,
    SlewOptions,
    estimate_gyro_bias,
    integrate_gyro,
    propagate_camera_attitude,
)
from horizon_nav.core.imu.samples import Gap, ImuDataError, ImuSamples, find_gaps

__all__ = [
    "BiasEstimate",
    "Gap",
    "GyroNoise",
    "ImuDataError",
    "ImuSamples",
    "Slew",
    "SlewFailed",
    "SlewOptions",
    "estimate_gyro_bias",
    "find_gaps",
    "integrate_gyro",
    "propagate_camera_attitude",
]
