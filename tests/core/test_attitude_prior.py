"""The horizon image's attitude prior (`core.attitude_prior`): each error source alone moves the
covariance the way its model says, and the whole model matches the errors of gyro
integrations with those errors drawn."""

from __future__ import annotations

import math
from dataclasses import replace

import numpy as np
import pytest

from horizon_nav.core.attitude_prior import (
    ARCSEC,
    describe_weak_axes,
    slew_attitude_prior,
)
from horizon_nav.core.imu import ImuSamples, Slew, integrate_gyro, propagate_camera_attitude
from horizon_nav.core.imu.errors import (
    MEMS_ICM42688_GYRO,
    TACTICAL_LN200_GYRO,
    gyro_figures_for_bundle,
)
from horizon_nav.sim.imu import MEMS_ICM42688, TACTICAL_LN200, SlewTrajectory

R_IMU_FROM_CAM = np.array([[0.0, 0.0, 1.0], [-1.0, 0.0, 0.0], [0.0, -1.0, 0.0]])
NONE = replace(MEMS_ICM42688_GYRO, angle_random_walk=0.0, turn_on_bias_rad_s=0.0,
               bias_instability_rad_s=0.0, scale_factor=0.0, misalignment_rad=0.0,
               mount_sigma_rad=0.0, nonlinearity=0.0, g_sensitivity=0.0, scale_tc_per_k=0.0,
               bias_tc_rad_s_per_k=0.0)  # fmt: skip
RATE_HZ = 200.0
ZERO3 = np.zeros(3)


def _turn(axis_imu: tuple[float, float, float], angle_rad: float, duration_s: float,
          gyro: np.ndarray | None = None) -> tuple[ImuSamples, Slew]:  # fmt: skip
    """A constant-rate turn about ``axis_imu`` (or the rates ``gyro``) and its integration."""
    n = round(duration_s * RATE_HZ) + 1
    t_ns = np.round(np.arange(n) / RATE_HZ * 1e9).astype(np.int64)
    a = np.asarray(axis_imu, dtype=np.float64)
    w = np.tile(a / np.linalg.norm(a) * angle_rad / duration_s, (n, 1)) if gyro is None else gyro
    samples = ImuSamples.from_arrays(t_ns, w, np.tile([0.0, 0.0, 9.8], (n, 1)))
    slew = integrate_gyro(samples, int(t_ns[0]), int(t_ns[-1]))
    assert isinstance(slew, Slew)
    return samples, slew


def _prior(slew: Slew, figures=NONE, bias=ZERO3, C0=None, age=0.0):  # type: ignore[no-untyped-def]
    M = R_IMU_FROM_CAM.T @ slew.R_imu0_from_imu1.T @ R_IMU_FROM_CAM
    return slew_attitude_prior(
        initial_covariance_rad2=np.zeros((3, 3)) if C0 is None else C0, initial_source="test",
        R_cam1_from_cam0=M, slew=slew, R_imu_from_cam=R_IMU_FROM_CAM, figures=figures,
        figures_source="test", bias_sigma_rad_s=bias, bias_age_s=age,
    )  # fmt: skip


def test_the_sim_profiles_take_their_gyro_figures_from_core() -> None:
    for sim, core in ((MEMS_ICM42688, MEMS_ICM42688_GYRO), (TACTICAL_LN200, TACTICAL_LN200_GYRO)):
        assert sim.gyro_noise_density == core.angle_random_walk
        assert sim.gyro_scale_factor == core.scale_factor
        assert sim.gyro_turn_on_bias == core.turn_on_bias_rad_s
        assert sim.gyro_bias_instability == core.bias_instability_rad_s
    assert gyro_figures_for_bundle("sim mems")[0] is MEMS_ICM42688_GYRO
    assert gyro_figures_for_bundle("sim tactical")[0] is TACTICAL_LN200_GYRO
    assert gyro_figures_for_bundle("icm42688")[0] is MEMS_ICM42688_GYRO
    fig, note = gyro_figures_for_bundle("serial", {"imu": {"mount_sigma_arcsec": 20.0}})
    assert fig.name == "mems" and "no error profile" in note
    assert fig.mount_sigma_rad == pytest.approx(20.0 * ARCSEC)


def test_angle_random_walk_grows_with_the_square_root_of_the_duration() -> None:
    fig = replace(NONE, angle_random_walk=MEMS_ICM42688_GYRO.angle_random_walk)
    s1 = _prior(_turn((0, 0, 1), 1.0, 2.0)[1], fig).sigma_rad
    s2 = _prior(_turn((0, 0, 1), 1.0, 8.0)[1], fig).sigma_rad
    assert s1 == pytest.approx(np.full(3, fig.angle_random_walk * math.sqrt(2.0)), rel=1e-6)
    assert s2 == pytest.approx(2.0 * s1, rel=1e-6)


def test_the_scale_factor_term_doubles_with_the_slew_angle() -> None:
    fig = replace(NONE, scale_factor=MEMS_ICM42688_GYRO.scale_factor)
    # about IMU z = camera -y (R_imu_from_cam): the error is about that axis only
    p1 = _prior(_turn((0, 0, 1), math.radians(30.0), 3.0)[1], fig)
    p2 = _prior(_turn((0, 0, 1), math.radians(60.0), 3.0)[1], fig)
    assert p1.sigma_rad[1] == pytest.approx(fig.scale_factor * math.radians(30.0), rel=1e-6)
    assert p2.sigma_rad[1] == pytest.approx(2.0 * p1.sigma_rad[1], rel=1e-6)
    assert p2.sigma_rad[0] < 1e-12 and p2.sigma_rad[2] < 1e-12
    assert set(p2.terms) >= {"initial", "angle_random_walk", "bias", "scale_factor", "mount"}
    assert p2.sigma_rad[1] == pytest.approx(math.sqrt(p2.terms["scale_factor"][1, 1]))


def test_the_bias_term_grows_with_the_duration_and_the_turn_on_bias_without_a_still_window() -> (
    None
):
    fig = replace(NONE, turn_on_bias_rad_s=0.25 * math.pi / 180, bias_instability_rad_s=1e-5)
    sb = np.full(3, 2e-5)
    p1 = _prior(_turn((0, 0, 1), 1e-9, 2.0)[1], fig, bias=sb)
    p2 = _prior(_turn((0, 0, 1), 1e-9, 4.0)[1], fig, bias=sb)
    assert p1.sigma_rad == pytest.approx(sb * 2.0, rel=1e-6)
    assert p2.sigma_rad == pytest.approx(2.0 * p1.sigma_rad, rel=1e-6)
    aged = _prior(_turn((0, 0, 1), 1e-9, 2.0)[1], fig, bias=sb, age=50.0)
    drift = 1e-5 * math.sqrt(2.0 * (1.0 - math.exp(-0.5)))
    assert aged.sigma_rad == pytest.approx(np.full(3, math.hypot(2e-5, drift) * 2.0), rel=1e-6)
    unknown = _prior(_turn((0, 0, 1), 1e-9, 2.0)[1], fig, bias=None)
    assert unknown.sigma_rad == pytest.approx(np.full(3, math.hypot(0.25 * math.pi / 180, 1e-5)
                                                      * 2.0), rel=1e-6)  # fmt: skip


def test_the_mount_term_vanishes_without_a_turn_and_doubles_in_a_half_turn() -> None:
    fig = replace(NONE, mount_sigma_rad=60.0 * ARCSEC)
    still = _prior(_turn((0, 0, 1), 1e-12, 2.0)[1], fig)
    half = _prior(_turn((0, 0, 1), math.pi, 2.0)[1], fig)
    assert np.all(still.sigma_rad < 1e-3 * ARCSEC)
    # a half turn about camera -y: x and z (camera) errors flip, so (M - I) mu doubles them
    assert half.sigma_rad == pytest.approx([120.0 * ARCSEC, 0.0, 120.0 * ARCSEC], abs=1e-3 * ARCSEC)


def test_the_star_covariance_is_rotated_into_the_horizon_camera() -> None:
    C0 = np.diag([(5.0 * ARCSEC) ** 2, (5.0 * ARCSEC) ** 2, (40.0 * ARCSEC) ** 2])
    # 90 deg about IMU z (camera -y): the star image's roll (camera z) becomes camera x
    p = _prior(_turn((0, 0, 1), math.pi / 2, 2.0)[1], C0=C0)
    assert p.sigma_rad / ARCSEC == pytest.approx([40.0, 5.0, 5.0], rel=1e-6)
    notes = describe_weak_axes(p, threshold_rad=30.0 * ARCSEC)
    assert notes == [
        "attitude about the camera x axis (pitch) estimated by the fit: \u03c3_prior 40\u2033"
    ]
    sun = describe_weak_axes(p, sun_cam=[1.0, 0.0, 0.1], threshold_rad=30.0 * ARCSEC)
    assert sun[0].startswith("attitude about the Sun line")


def test_the_model_matches_drawn_gyro_errors_through_a_two_axis_slew() -> None:
    """Scale factor, misalignment, bias and white noise drawn (seed 11) on a slew whose rate
    axis moves: the horizon camera's attitude errors scatter as the prior says."""
    seed = 11
    rng = np.random.default_rng(seed)
    traj = SlewTrajectory(axis1=(0.3, 1.0, 0.2), angle1_rad=math.radians(70.0),
                          axis2=(0.0, 0.0, 1.0), angle2_rad=math.radians(40.0), duration_s=3.0,
                          start_s=0.5)  # fmt: skip
    T = 4.0
    n = int(T * RATE_HZ) + 1
    t_s = np.arange(n) / RATE_HZ
    t_ns = np.round(t_s * 1e9).astype(np.int64)
    w_true = traj.omega_imu(t_s)
    S_true = traj.R_imu0_from_imu(float(t_s[-1]))
    R_cam0 = np.eye(3)
    R_cam1_true = propagate_camera_attitude(R_cam0, Slew(S_true, T, n, 0.0, None), R_IMU_FROM_CAM)
    fig = replace(NONE, angle_random_walk=5e-4, scale_factor=3e-3, misalignment_rad=2e-3)
    sb = np.full(3, 2e-4)
    errors = []
    for _ in range(300):
        D = np.diag(rng.normal(0.0, fig.scale_factor, 3))
        off = ~np.eye(3, dtype=bool)
        D[off] = rng.normal(0.0, fig.misalignment_rad, 6)
        w = w_true @ (np.eye(3) + D).T + rng.normal(0.0, sb)
        w = w + rng.normal(0.0, fig.angle_random_walk * math.sqrt(RATE_HZ), w.shape)
        samples = ImuSamples.from_arrays(t_ns, w, np.tile([0.0, 0.0, 9.8], (n, 1)))
        slew = integrate_gyro(samples, int(t_ns[0]), int(t_ns[-1]))
        assert isinstance(slew, Slew)
        R1 = propagate_camera_attitude(R_cam0, slew, R_IMU_FROM_CAM)
        from scipy.spatial.transform import Rotation

        errors.append(Rotation.from_matrix(R_cam1_true @ R1.T).as_rotvec())
    prior = _prior(slew, fig, bias=sb)
    e = np.asarray(errors)
    emp = np.cov(e.T)
    model = prior.covariance_rad2
    # per-axis sigma within 15 % (300 draws: the sampling error of a sigma is ~4 %)
    assert np.sqrt(np.diag(emp)) == pytest.approx(np.sqrt(np.diag(model)), rel=0.15), seed
    # and the NEES of the draws is that of 3 degrees of freedom
    nees = np.einsum("ni,ij,nj->n", e, np.linalg.inv(model), e)
    assert 2.6 < nees.mean() < 3.4, (seed, nees.mean())
