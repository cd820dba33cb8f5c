"""Per-sensor gyro error figures: what the attitude prior of a fix is built from.

One `GyroErrorFigures` per IMU profile (1 sigma, per axis). The simulator's profiles
(`sim.imu.MEMS_ICM42688`, `TACTICAL_LN200`) take their gyro terms from these, so the covariance
the pipeline claims and the errors the sim makes come from one table (the sim does not yet draw
the misalignment or the mount error).

| figure (1 sigma) | ``mems`` (TDK ICM-42688-P, shipped) | ``tactical`` (LN-200S class) |
|---|---|---|
| angle random walk | 2.8 mdps/sqrt(Hz) | 0.07 deg/sqrt(h) |
| turn-on bias | 0.25 deg/s | 1 deg/h |
| bias instability (tau 100 s) | 5 deg/h | 0.35 deg/h |
| scale factor | 0.25 % | 100 ppm |
| misalignment (per coupling) | 0.5 mrad | 0.1 mrad |
| camera-to-IMU mount (per axis) | 60" | 60" |

Sources: TDK ICM-42688-P datasheet (gyro rate noise 2.8 mdps/sqrt(Hz), zero-rate
offset +-0.5 dps, sensitivity error +-0.5 % taken as 2 sigma; bias instability is not in the
datasheet, 5 deg/h is typical of the class); LN-200S data sheet (ARW 0.07 deg/sqrt(h),
bias 1 deg/h, scale factor 100 ppm). Misalignment (non-orthogonal input axes) is an
ASSUMPTION: 0.5 mrad for the MEMS part presumes its cross-axis coupling is calibrated at install
(the datasheet's uncalibrated cross-axis sensitivity is +-1.25 %, i.e. about 6 mrad: use that
figure for an uncalibrated unit), 0.1 mrad for a tactical unit; `sim.imu` does not draw it yet.
Mount: the camera-to-IMU boresight calibration
(``R_imu_from_cam``), 60" 1 sigma per axis unless the bundle's config says otherwise
(``imu.mount_sigma_arcsec``).
"""

from __future__ import annotations

import math
from dataclasses import dataclass, replace
from typing import Any

DEG = math.pi / 180.0
ARCSEC = DEG / 3600.0


@dataclass(frozen=True)
class GyroErrorFigures:
    """1-sigma gyro error figures of one IMU profile (see the module's table).

    ``angle_random_walk`` rad/sqrt(s) (= rate noise density rad/s/sqrt(Hz));
    ``turn_on_bias_rad_s`` the bias before any still-window estimate; ``bias_instability_rad_s``
    the first-order Gauss–Markov part, correlation time ``bias_tau_s``;
    ``rate_random_walk`` rad/s/sqrt(s); ``scale_factor`` (fraction, independent per axis);
    ``misalignment_rad`` (each of the six off-diagonal input-axis couplings, independent);
    ``mount_sigma_rad`` the camera-to-IMU mounting uncertainty per axis.
    """

    name: str
    angle_random_walk: float
    turn_on_bias_rad_s: float
    bias_instability_rad_s: float
    bias_tau_s: float
    rate_random_walk: float
    scale_factor: float
    misalignment_rad: float
    mount_sigma_rad: float


MEMS_ICM42688_GYRO = GyroErrorFigures(
    name="mems",
    angle_random_walk=2.8e-3 * DEG,
    turn_on_bias_rad_s=0.25 * DEG,
    bias_instability_rad_s=5.0 * DEG / 3600.0,
    bias_tau_s=100.0,
    rate_random_walk=0.0,
    scale_factor=2.5e-3,
    misalignment_rad=0.5e-3,
    mount_sigma_rad=60.0 * ARCSEC,
)
TACTICAL_LN200_GYRO = GyroErrorFigures(
    name="tactical",
    angle_random_walk=0.07 * DEG / 60.0,
    turn_on_bias_rad_s=1.0 * DEG / 3600.0,
    bias_instability_rad_s=0.35 * DEG / 3600.0,
    bias_tau_s=100.0,
    rate_random_walk=0.0,
    scale_factor=100e-6,
    misalignment_rad=0.1e-3,
    mount_sigma_rad=60.0 * ARCSEC,
)
GYRO_PROFILES = {"mems": MEMS_ICM42688_GYRO, "tactical": TACTICAL_LN200_GYRO}


def gyro_figures_for_bundle(
    imu_sensor: str, config: dict[str, Any] | None = None
) -> tuple[GyroErrorFigures, str]:
    """The figures of the IMU a bundle names, and where they came from.

    ``imu_sensor`` as the bundle records it: ``"sim mems"`` / ``"sim tactical"`` (the
    simulator's profiles), ``"icm42688"`` (the shipped chip), ``"replay <sensor>"`` (a replayed
    bundle's). Anything else (``serial``, ``depthai``, unknown) gets the shipped MEMS figures,
    and the note says so. ``config`` (the bundle's config snapshot) may override the mount:
    ``imu.mount_sigma_arcsec``.
    """
    s = imu_sensor.lower()
    if "tactical" in s or "ln200" in s:
        fig, note = TACTICAL_LN200_GYRO, f"profile tactical (imu sensor {imu_sensor!r})"
    elif "mems" in s or "icm42688" in s or "icm-42688" in s:
        fig, note = MEMS_ICM42688_GYRO, f"profile mems (imu sensor {imu_sensor!r})"
    else:
        fig = MEMS_ICM42688_GYRO
        note = f"imu sensor {imu_sensor!r} has no error profile: the shipped MEMS figures"
    mount = ((config or {}).get("imu") or {}).get("mount_sigma_arcsec")
    if mount is not None:
        fig = replace(fig, mount_sigma_rad=float(mount) * ARCSEC)
        note += f', mount {float(mount):g}" from the config'
    return fig, note
