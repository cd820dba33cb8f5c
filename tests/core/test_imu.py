"""Gyro integration through the slew against analytic truth, noise theory and real data."""

from __future__ import annotations

import math
from pathlib import Path

import numpy as np
import pytest

from horizon_nav.core.imu import (
    GyroNoise,
    ImuDataError,
    ImuSamples,
    Slew,
    SlewFailed,
    SlewOptions,
    estimate_gyro_bias,
    integrate_gyro,
    propagate_camera_attitude,
)
from horizon_nav.core.imu.io import read_imu_csv, write_imu_csv
from horizon_nav.core.pnp import so3_exp
from horizon_nav.sim.imu import MEMS_ICM42688, TACTICAL_LN200, SlewTrajectory, simulate_imu

ARCSEC = math.pi / (180 * 3600)
T0 = 1_790_000_000_000_000_000  # 2026-09 UTC ns
SLEW = SlewTrajectory(
    axis1=(1.0, 0.0, 0.0),
    angle1_rad=math.radians(-60.0),
    axis2=(0.0, 1.0, 0.2),
    angle2_rad=math.radians(35.0),
    duration_s=6.0,
)


def _angle(R: np.ndarray) -> float:
    return math.acos(max(-1.0, min(1.0, (np.trace(R) - 1.0) / 2.0)))


def test_constant_rate_is_exact() -> None:
    w = np.array([0.1, -0.2, 0.3])
    t = T0 + np.arange(0, 1001) * 10_000_000  # 100 Hz, 10 s
    s = ImuSamples.from_arrays(t, np.tile(w, (t.size, 1)), np.zeros((t.size, 3)))
    t0, t1 = T0 + 3_333_333, T0 + 9_876_543_210
    res = integrate_gyro(s, t0, t1)
    assert isinstance(res, Slew), res
    truth = so3_exp(w * (t1 - t0) * 1e-9)
    assert _angle(res.R_imu0_from_imu1.T @ truth) < 1e-12


def test_slew_matches_the_analytic_trajectory() -> None:
    """Two-axis slew (the rate axis moves): the trapezoid + exponential integrator's error
    falls with the sample period squared and is far below a star tracker's 5"."""
    errors = []
    for rate in (100.0, 400.0):
        s = simulate_imu(SLEW, t0_ns=T0, duration_s=9.0, rate_hz=rate, model=MEMS_ICM42688,
                         up_imu0=np.array([0.0, -1.0, 0.0]), gravity_m_s2=1.62,
                         rng=np.random.default_rng(0), ideal=True)  # fmt: skip
        res = integrate_gyro(s, T0 + 500_000_000, T0 + 8_500_000_000)
        assert isinstance(res, Slew), res
        truth = SLEW.R_imu0_from_imu(0.5).T @ SLEW.R_imu0_from_imu(8.5)
        errors.append(_angle(res.R_imu0_from_imu1.T @ truth))
        assert res.rotation_deg > 60.0
    assert errors[0] < 1.0 * ARCSEC, errors
    assert errors[1] < errors[0] / 8.0, errors  # second order: 4x the rate, 16x less error


@pytest.mark.parametrize("model", [MEMS_ICM42688, TACTICAL_LN200], ids=lambda m: m.name)
def test_attitude_error_grows_as_theory_says(model) -> None:  # type: ignore[no-untyped-def]
    """White rate noise only (bias removed exactly): the angle error per axis after T seconds
    has sigma ARW * sqrt(T); 200 seeded runs agree within 20 %."""
    from dataclasses import replace

    white = replace(model.without_unit_errors(), gyro_turn_on_bias=0.0,
                    gyro_bias_instability=0.0, gyro_lsb=0.0)  # fmt: skip
    T = 8.0
    errs = []
    for seed in range(200):
        s = simulate_imu(SLEW, t0_ns=T0, duration_s=T + 0.5, rate_hz=200.0, model=white,
                         up_imu0=np.array([0.0, 0.0, 1.0]), gravity_m_s2=9.8,
                         rng=np.random.default_rng(seed))  # fmt: skip
        res = integrate_gyro(s, T0, T0 + int(T * 1e9))
        assert isinstance(res, Slew)
        truth = SLEW.R_imu0_from_imu(0.0).T @ SLEW.R_imu0_from_imu(T)
        D = res.R_imu0_from_imu1.T @ truth
        errs.append([D[2, 1], D[0, 2], D[1, 0]])
    sigma = float(np.std(np.asarray(errs)))
    theory = math.sqrt(GyroNoise(model.gyro_noise_density, 0.0).angle_variance_rad2(T))
    assert sigma == pytest.approx(theory, rel=0.2), (sigma / ARCSEC, theory / ARCSEC)


def test_bias_is_estimated_from_a_still_window_and_removed() -> None:
    s = simulate_imu(SLEW, t0_ns=T0, duration_s=8.0, rate_hz=200.0, model=MEMS_ICM42688,
                     up_imu0=np.array([0.0, 0.0, 1.0]), gravity_m_s2=1.62,
                     rng=np.random.default_rng(5))  # fmt: skip
    b = estimate_gyro_bias(s, T0, T0 + 900_000_000)  # the slew starts at 1 s
    assert b.still and b.reason is None
    raw = integrate_gyro(s, T0 + 900_000_000, T0 + 7_500_000_000)
    opts = SlewOptions(bias_rad_s=tuple(b.bias_rad_s))  # type: ignore[arg-type]
    fixed = integrate_gyro(s, T0 + 900_000_000, T0 + 7_500_000_000, opts)
    truth = SLEW.R_imu0_from_imu(0.9).T @ SLEW.R_imu0_from_imu(7.5)
    assert isinstance(raw, Slew) and isinstance(fixed, Slew)
    e_raw = _angle(raw.R_imu0_from_imu1.T @ truth)
    e_fixed = _angle(fixed.R_imu0_from_imu1.T @ truth)
    assert e_fixed < 0.5 * e_raw, (e_raw / ARCSEC, e_fixed / ARCSEC)
    moving = estimate_gyro_bias(s, T0 + 2_000_000_000, T0 + 4_000_000_000)
    assert not moving.still and moving.reason and "moved" in moving.reason


def test_dropouts_and_short_logs_are_reported() -> None:
    s = simulate_imu(SLEW, t0_ns=T0, duration_s=8.0, rate_hz=200.0, model=TACTICAL_LN200,
                     up_imu0=np.array([0.0, 0.0, 1.0]), gravity_m_s2=1.62,
                     rng=np.random.default_rng(1))  # fmt: skip
    keep = (s.t_ns < T0 + 3_000_000_000) | (s.t_ns > T0 + 3_200_000_000)  # 0.2 s dropout
    gap = ImuSamples(s.t_ns[keep], s.gyro_rad_s[keep], s.accel_m_s2[keep])
    res = integrate_gyro(gap, T0 + 100_000_000, T0 + 7_000_000_000)
    assert isinstance(res, SlewFailed) and "dropout" in res.reason
    # the same gap outside the slew does not matter
    assert isinstance(integrate_gyro(gap, T0 + 3_500_000_000, T0 + 7_000_000_000), Slew)
    short = integrate_gyro(s, T0 + 100_000_000, T0 + 9_000_000_000)
    assert isinstance(short, SlewFailed) and "IMU stopped" in short.reason
    back = integrate_gyro(s, T0 + 2_000_000_000, T0 + 1_000_000_000)
    assert isinstance(back, SlewFailed) and "older" in back.reason
    with pytest.raises(ImuDataError, match="strictly increasing"):
        ImuSamples.from_arrays(s.t_ns[::-1], s.gyro_rad_s, s.accel_m_s2)
    bad = s.gyro_rad_s.copy()
    bad[7, 1] = np.nan
    with pytest.raises(ImuDataError, match="NaN"):
        ImuSamples.from_arrays(s.t_ns, bad, s.accel_m_s2)


def test_camera_attitude_follows_the_mount() -> None:
    R_imu_from_cam = so3_exp(np.array([0.0, 0.0, math.pi / 2]))
    R0 = so3_exp(np.array([0.3, -0.2, 0.1]))
    turn = so3_exp(np.array([0.0, 0.5, 0.0]))
    slew = Slew(R_imu0_from_imu1=turn, duration_s=5.0, samples_used=10, rotation_deg=28.6,
                covariance_rad2=None)  # fmt: skip
    R1 = propagate_camera_attitude(R0, slew, R_imu_from_cam)
    # a body-fixed vector seen from the camera: the camera turned by the mount-rotated turn
    v_body = np.array([0.2, 0.3, 0.9])
    expected = R_imu_from_cam.T @ turn.T @ R_imu_from_cam @ R0 @ v_body
    assert np.allclose(R1 @ v_body, expected)


def test_bundle_csv_round_trip_and_real_log(tmp_path: Path) -> None:
    from conftest import require_data

    real = read_imu_csv(require_data("imu/fusion_example_sensor_data.csv"), t0_ns=T0)
    assert len(real) == 13_514 and real.median_period_s == pytest.approx(0.01, rel=0.05)
    # The log starts at rest: gravity about 1 g, the gyro bias a fraction of a deg/s.
    assert np.linalg.norm(real.accel_m_s2[:50].mean(axis=0)) == pytest.approx(9.81, rel=0.02)
    b = estimate_gyro_bias(real, T0, T0 + 1_000_000_000)
    assert b.still and np.degrees(np.abs(b.bias_rad_s)).max() < 1.0
    path = tmp_path / "imu.csv"
    write_imu_csv(path, real)
    back = read_imu_csv(path)
    assert np.array_equal(back.t_ns, real.t_ns)
    assert np.allclose(back.gyro_rad_s, real.gyro_rad_s, rtol=1e-8)
    bad = tmp_path / "bad.csv"
    bad.write_text("t_ns,gyro_x,gyro_y,gyro_z\n1,2,3,4\n2,3,4,5\n")
    with pytest.raises(ImuDataError, match="unit"):
        read_imu_csv(bad)
