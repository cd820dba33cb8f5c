"""A sky calibration of a drawn unit, drawn from a solved session's covariance: for Monte Carlo
runs that need thousands of calibrated devices (a session takes about 2 s to simulate and solve).

The template is one real simulated session (`sim.device_calibration`, cached) of the profile on
the body; each draw is the unit's truth in the calibration's gauge (`equivalent_gauge`) plus an
error drawn from the template's joint covariance, which the calibration Monte Carlo
(`batch.imu_calibration_mc`) shows to be honest (mean NEES 6.4 for the gyro matrix's 6 terms,
2.3 for the mount's 3). The drawn calibration carries the template's covariance.
"""

from __future__ import annotations

import dataclasses
import functools
from pathlib import Path

import numpy as np

from horizon_nav.core.imu.calibration import ImuCalibration
from horizon_nav.core.imu.sky_calibration import equivalent_gauge
from horizon_nav.core.pnp import so3_exp
from horizon_nav.sim.device_calibration import SimCalibrationRequest, sim_device_calibration
from horizon_nav.sim.imu import R_IMU_FROM_CAM_NOMINAL, REFERENCE_TEMPERATURE_C, ImuUnitErrors


@functools.lru_cache(maxsize=8)
def template_calibration(profile: str, body: str, cache_dir: Path | None) -> ImuCalibration:
    """The session the draws take their covariance from (device seed 0)."""
    return sim_device_calibration(SimCalibrationRequest(profile=profile, body=body), cache_dir)


def draw_calibration(
    unit: ImuUnitErrors,
    template: ImuCalibration,
    rng: np.random.Generator,
    accel_repeat_m_s2: np.ndarray | None = None,
) -> ImuCalibration:
    """``unit``'s calibration at the template's temperature, its errors drawn from the
    template's covariance. ``accel_repeat_m_s2``: the session power-on's accelerometer
    repeatability draw (None: drawn within the covariance, which holds it)."""
    T = REFERENCE_TEMPERATURE_C if template.temperature_c is None else template.temperature_c
    dT = T - REFERENCE_TEMPERATURE_C
    K_true = unit.gyro_matrix + np.diag(unit.gyro_scale_tc * dT)
    A_true = unit.accel_matrix + np.diag(unit.accel_scale_tc * dT)
    M_true = unit.R_imu_from_cam(R_IMU_FROM_CAM_NOMINAL)
    K, G, A, M = equivalent_gauge(K_true, unit.g_sensitivity, A_true, M_true)
    b_a = unit.accel_bias + unit.accel_bias_tc * dT
    # K is symmetric in the calibration's gauge: its 9 entries have 6 degrees of freedom, so
    # the covariance is singular (a square root by eigenvalues, not Cholesky).
    P = template.full_covariance()
    w, V = np.linalg.eigh(0.5 * (P + P.T))
    e = V @ (np.sqrt(np.clip(w, 0.0, None)) * rng.standard_normal(P.shape[0]))
    if accel_repeat_m_s2 is not None:
        b_a = b_a + accel_repeat_m_s2
    return dataclasses.replace(
        template,
        gyro_matrix=K + e[:9].reshape(3, 3),
        # R_true = R_cal exp([e]x): the calibration's mount is the truth turned back by e.
        R_imu_from_cam=M @ so3_exp(-e[9:12]),
        g_sensitivity=G + e[12:21].reshape(3, 3),
        accel_matrix=A + e[21:30].reshape(3, 3),
        accel_bias_m_s2=b_a + e[30:33],
        notes=(*template.notes, "drawn from a session's covariance (Monte Carlo)"),
    )
