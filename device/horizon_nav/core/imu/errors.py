"""Per-sensor IMU error figures: what the simulator draws and the fix's attitude prior claims.

One `GyroErrorFigures` and one `AccelErrorFigures` per IMU profile (1 sigma, per axis, for a
part **as it leaves the reel**: no calibration). The simulator's profiles
(`sim.imu.MEMS_ICM42688`, `TACTICAL_LN200`) take every term from these, so the covariance the
pipeline claims and the errors the sim makes come from one table. A sky calibration
(`core.imu.calibration.ImuCalibration`) replaces the scale, cross-axis, g-sensitivity and mount
terms by what it measured, with its covariance.

Gyro:

| figure (1 sigma) | ``mems`` (TDK ICM-42688-P, shipped) | ``tactical`` (LN-200S class) |
|---|---|---|
| angle random walk | 2.8 mdps/sqrt(Hz) | 0.07 deg/sqrt(h) |
| turn-on bias | 0.25 deg/s | 1 deg/h |
| bias instability (tau 100 s) | 5 deg/h | 0.35 deg/h |
| scale factor | 0.25 % | 100 ppm |
| cross-axis (each of six couplings) | 6.25 mrad (0.625 %) | 0.1 mrad |
| scale non-linearity (at full scale) | 0.05 % of reading | 0 |
| full scale | 250 deg/s | 1000 deg/s |
| g-sensitivity (each of nine terms) | 0.03 deg/s/g | 1 deg/h/g |
| scale-factor temperature coefficient | 25 ppm/K | 0 (compensated) |
| bias temperature coefficient | 2.5 mdps/K | 0 (compensated) |
| camera-to-IMU mount (per axis) | 0.25 deg | 0.25 deg |

Accelerometer:

| figure (1 sigma) | ``mems`` | ``tactical`` |
|---|---|---|
| noise density | 70 ug/sqrt(Hz) | 50 ug/sqrt(Hz) |
| bias (the unit's, fixed) | 20 mg | 300 ug |
| bias repeatability (power-on to power-on) | 1 mg | 50 ug |
| scale factor | 0.25 % | 300 ppm |
| cross-axis (each coupling) | 5 mrad (0.5 %) | 0.1 mrad |
| non-linearity (at full scale) | 0.05 % | 0 |
| full scale | 2 g | 40 g |
| bias temperature coefficient | 0.075 mg/K | 0 |
| scale-factor temperature coefficient | 25 ppm/K | 0 |

Sources: TDK ICM-42688-P datasheet (DS-000347): gyro rate noise 2.8 mdps/sqrt(Hz), zero-rate
offset +-0.5 dps, sensitivity tolerance +-0.5 %, non-linearity +-0.1 %, cross-axis sensitivity
+-1.25 %, zero-rate offset change +-0.005 dps/K; accelerometer noise 70 ug/sqrt(Hz), zero-g
offset +-20 mg (kept as 1 sigma: board stress after soldering adds to it), sensitivity +-0.5 %,
non-linearity +-0.1 %, cross-axis +-1 %, zero-g change +-0.15 mg/K, sensitivity change
+-0.005 %/K. Datasheet +- limits are taken as 2 sigma. ASSUMPTIONS (not in the datasheet):
bias instability 5 deg/h (typical of the class), gyro scale-factor temperature coefficient
25 ppm/K (the accelerometer's figure), g-sensitivity 0.03 deg/s/g (modern consumer MEMS gyros
state 0.01-0.1), accelerometer bias repeatability 1 mg, the mount 0.25 deg (a machined bracket
and a board on standoffs: 0.5 deg as 2 sigma). LN-200S data sheet: ARW 0.07 deg/sqrt(h), bias
1 deg/h, scale factor 100 ppm; it is factory-compensated over temperature.

The device's interior follows the lunar day and night inside its heated enclosure:
``OPERATING_SPAN_K`` (30 K either side of a 20 C calibration) is the temperature change the
prior assumes when a press does not record the IMU's temperature.
"""

from __future__ import annotations

import math
from dataclasses import dataclass, replace
from typing import Any

DEG = math.pi / 180.0
ARCSEC = DEG / 3600.0
G0 = 9.80665
# The interior temperature change the prior assumes when a press records none (module text).
OPERATING_SPAN_K = 30.0


@dataclass(frozen=True)
class GyroErrorFigures:
    """1-sigma gyro error figures of one IMU profile, uncalibrated (see the module's table).

    ``angle_random_walk`` rad/sqrt(s) (= rate noise density rad/s/sqrt(Hz));
    ``turn_on_bias_rad_s`` the bias before any still-window estimate; ``bias_instability_rad_s``
    the first-order Gauss–Markov part, correlation time ``bias_tau_s``;
    ``rate_random_walk`` rad/s/sqrt(s); ``scale_factor`` (fraction, independent per axis);
    ``misalignment_rad`` (each of the six cross-axis couplings, independent);
    ``mount_sigma_rad`` the camera-to-IMU mounting uncertainty per axis;
    ``nonlinearity`` the scale change at ``full_scale_rad_s`` (it grows linearly with the
    rate: ``s(w) = s + nl |w| / full_scale``); ``g_sensitivity`` rad/s per m/s^2 (each of the
    nine terms); ``scale_tc_per_k`` and ``bias_tc_rad_s_per_k`` per kelvin.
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
    nonlinearity: float = 0.0
    full_scale_rad_s: float = 250.0 * DEG
    g_sensitivity: float = 0.0
    scale_tc_per_k: float = 0.0
    bias_tc_rad_s_per_k: float = 0.0


@dataclass(frozen=True)
class AccelErrorFigures:
    """1-sigma accelerometer error figures of one IMU profile, uncalibrated (module table).

    ``noise_density`` m/s^2/sqrt(Hz); ``bias_m_s2`` the unit's fixed bias, ``repeatability_m_s2``
    what changes from one power-on to the next; ``scale_factor`` and ``cross_axis`` (fractions);
    ``nonlinearity`` the scale change at ``full_scale_m_s2``; ``bias_tc_m_s2_per_k`` and
    ``scale_tc_per_k`` per kelvin.
    """

    noise_density: float
    bias_m_s2: float
    repeatability_m_s2: float
    scale_factor: float
    cross_axis: float
    nonlinearity: float
    full_scale_m_s2: float
    bias_tc_m_s2_per_k: float
    scale_tc_per_k: float


MEMS_ICM42688_GYRO = GyroErrorFigures(
    name="mems",
    angle_random_walk=2.8e-3 * DEG,
    turn_on_bias_rad_s=0.25 * DEG,
    bias_instability_rad_s=5.0 * DEG / 3600.0,
    bias_tau_s=100.0,
    rate_random_walk=0.0,
    scale_factor=2.5e-3,
    misalignment_rad=6.25e-3,
    mount_sigma_rad=0.25 * DEG,
    nonlinearity=5e-4,
    full_scale_rad_s=250.0 * DEG,
    g_sensitivity=0.03 * DEG / G0,
    scale_tc_per_k=25e-6,
    bias_tc_rad_s_per_k=2.5e-3 * DEG,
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
    mount_sigma_rad=0.25 * DEG,
    nonlinearity=0.0,
    full_scale_rad_s=1000.0 * DEG,
    g_sensitivity=1.0 * DEG / 3600.0 / G0,
)
GYRO_PROFILES = {"mems": MEMS_ICM42688_GYRO, "tactical": TACTICAL_LN200_GYRO}

MEMS_ICM42688_ACCEL = AccelErrorFigures(
    noise_density=70e-6 * G0,
    bias_m_s2=20e-3 * G0,
    repeatability_m_s2=1e-3 * G0,
    scale_factor=2.5e-3,
    cross_axis=5e-3,
    nonlinearity=5e-4,
    full_scale_m_s2=2.0 * G0,
    bias_tc_m_s2_per_k=0.075e-3 * G0,
    scale_tc_per_k=25e-6,
)
TACTICAL_LN200_ACCEL = AccelErrorFigures(
    noise_density=50e-6 * G0,
    bias_m_s2=300e-6 * G0,
    repeatability_m_s2=50e-6 * G0,
    scale_factor=300e-6,
    cross_axis=0.1e-3,
    nonlinearity=0.0,
    full_scale_m_s2=40.0 * G0,
    bias_tc_m_s2_per_k=0.0,
    scale_tc_per_k=0.0,
)
ACCEL_PROFILES = {"mems": MEMS_ICM42688_ACCEL, "tactical": TACTICAL_LN200_ACCEL}


def profile_for_sensor(imu_sensor: str) -> tuple[str, str]:
    """(profile name, note) for the IMU a bundle names: ``"sim mems"`` / ``"sim tactical"``
    (the simulator's profiles), ``"icm42688"`` (the shipped chip), ``"replay <sensor>"`` (a
    replayed bundle's). Anything else (``serial``, ``depthai``, unknown) gets the shipped MEMS
    figures, and the note says so."""
    s = imu_sensor.lower()
    if "tactical" in s or "ln200" in s:
        return "tactical", f"profile tactical (imu sensor {imu_sensor!r})"
    if "mems" in s or "icm42688" in s or "icm-42688" in s:
        return "mems", f"profile mems (imu sensor {imu_sensor!r})"
    return "mems", f"imu sensor {imu_sensor!r} has no error profile: the shipped MEMS figures"


def gyro_figures_for_bundle(
    imu_sensor: str, config: dict[str, Any] | None = None
) -> tuple[GyroErrorFigures, str]:
    """The gyro figures of the IMU a bundle names (`profile_for_sensor`), and where they came
    from. ``config`` (the bundle's config snapshot) may override the mount:
    ``imu.mount_sigma_arcsec``."""
    name, note = profile_for_sensor(imu_sensor)
    fig = GYRO_PROFILES[name]
    mount = ((config or {}).get("imu") or {}).get("mount_sigma_arcsec")
    if mount is not None:
        fig = replace(fig, mount_sigma_rad=float(mount) * ARCSEC)
        note += f', mount {float(mount):g}" from the config'
    return fig, note


def accel_figures_for_bundle(imu_sensor: str) -> AccelErrorFigures:
    """The accelerometer figures of the IMU a bundle names (`profile_for_sensor`)."""
    return ACCEL_PROFILES[profile_for_sensor(imu_sensor)[0]]
