"""Gravity from the two still windows of a day press: the turn away from the Sun separates
the accelerometer's bias from gravity (`core.sun.two_window`)."""

from __future__ import annotations

import math

import numpy as np
import pytest

from horizon_nav.core.sun.two_window import (
    ReadingErrors,
    StillWindow,
    still_window_after,
    two_window_gravity,
)

G = 9.80665
ARCSEC = math.pi / (180.0 * 3600.0)
MG = G * 1e-3


def _rot(axis: np.ndarray, angle: float) -> np.ndarray:
    from scipy.spatial.transform import Rotation

    a = np.asarray(axis, dtype=np.float64)
    return np.asarray(Rotation.from_rotvec(a / np.linalg.norm(a) * angle).as_matrix())


def _window(f: np.ndarray, sigma: float = 0.0) -> StillWindow:
    return StillWindow(f_cam=f, cov_m2_s4=np.eye(3) * max(sigma, 1e-9) ** 2, n=200)


def _tilt(a: np.ndarray, b: np.ndarray) -> float:
    return math.acos(float(np.clip(a @ b / np.linalg.norm(a) / np.linalg.norm(b), -1, 1)))


# The Sun image: camera pitched 40 deg up (OpenCV axes: y down, z forward), "up" in its axes.
PITCH = math.radians(40.0)
UP0 = np.array([0.0, -math.cos(PITCH), math.sin(PITCH)])


def test_a_turn_about_the_vertical_takes_out_the_bias_across_it() -> None:
    """A 150 deg turn about the vertical: the 3 mg bias across the vertical is found to the
    windows' noise, and "up" is ten times better than from the first window alone."""
    b = np.array([3.0, -2.0, 1.5]) * MG
    M = _rot(UP0, math.radians(150.0)).T  # a world-fixed vector in the second camera's axes
    G0 = G * UP0
    w0, w1 = _window(G0 + b, 20e-6 * G), _window(M @ G0 + b, 20e-6 * G)
    g = two_window_gravity(w0, w1, M_cam1_from_cam0=M, M_covariance_rad2=np.eye(3) * 1e-12,
                           errors=ReadingErrors(bias_prior_sigma_m_s2=5 * MG))  # fmt: skip
    one = _tilt(G0 + b, G0)
    two = _tilt(g.up_cam0, UP0)
    assert one > 200 * ARCSEC  # a 3 mg bias across the vertical: ~ 700"
    assert two < 10 * ARCSEC and two < one / 10
    across = b - (b @ UP0) * UP0
    est = g.bias_cam_m_s2 - (g.bias_cam_m_s2 @ UP0) * UP0
    np.testing.assert_allclose(est, across, atol=0.05 * MG)
    assert g.turn_deg == pytest.approx(150.0, abs=1e-6)
    assert g.sigma_rad < 10 * ARCSEC


def test_a_pure_pitch_leaves_the_bias_along_its_axis_to_the_prior() -> None:
    """A turn about the camera's x axis cannot see the bias along x: its sigma stays the
    prior's, and so does the vertical's tilt about the axis that bias moves it."""
    M = _rot(np.array([1.0, 0.0, 0.0]), math.radians(-40.0)).T
    G0 = G * UP0
    prior = 2 * MG
    g = two_window_gravity(_window(G0, 1e-6), _window(M @ G0, 1e-6), M_cam1_from_cam0=M,
                           M_covariance_rad2=np.eye(3) * 1e-14,
                           errors=ReadingErrors(bias_prior_sigma_m_s2=prior))  # fmt: skip
    assert g.bias_sigma_m_s2[0] == pytest.approx(prior, rel=0.05)
    assert g.bias_sigma_m_s2[1] < 0.2 * prior and g.bias_sigma_m_s2[2] < 0.2 * prior
    assert g.sigma_rad == pytest.approx(prior / G, rel=0.1)


def test_the_covariance_holds_over_a_monte_carlo() -> None:
    """Window noise, a gyro error of the turn and a bias drawn from their stated sigmas: the
    vertical's error NEES (2 dof) has its chi-square mean."""
    rng = np.random.default_rng(3)
    S = np.diag(np.square([40.0, 60.0, 30.0])) * ARCSEC**2
    noise, prior = 30e-6 * G, 1.0 * MG
    nees = []
    for _ in range(400):
        axis = UP0 + rng.normal(0.0, 0.3, 3)
        M_true = _rot(axis, math.radians(rng.uniform(100.0, 180.0))).T
        w = rng.multivariate_normal(np.zeros(3), S)  # the gyro's error: M_true = exp(w) M
        M_meas = _rot(w, float(np.linalg.norm(w))).T @ M_true
        b = rng.normal(0.0, prior, 3)
        G0 = G * UP0
        f0 = G0 + b + rng.normal(0.0, noise, 3)
        f1 = M_true @ G0 + b + rng.normal(0.0, noise, 3)
        g = two_window_gravity(_window(f0, noise), _window(f1, noise), M_cam1_from_cam0=M_meas,
                               M_covariance_rad2=S,
                               errors=ReadingErrors(bias_prior_sigma_m_s2=prior))  # fmt: skip
        e = np.cross(g.up_cam0, UP0)  # small rotation taking the estimate to the truth
        nees.append(float(e @ np.linalg.pinv(g.covariance_rad2, hermitian=True) @ e))
    assert 1.6 < float(np.mean(nees)) < 2.5


def test_the_still_window_at_the_horizon_image_is_found_or_refused() -> None:
    t = np.arange(0, 2_000_000_000, 5_000_000, dtype=np.int64)  # 200 Hz for 2 s
    gyro = np.zeros((t.size, 3))
    gyro[t < 1_500_000_000] = 0.5  # turning until 1.5 s
    m = still_window_after(t, gyro, 1_900_000_000)
    assert not isinstance(m, str) and int(m.sum()) == 80  # 1.6 s to the end
    moving = still_window_after(t, gyro, 1_600_000_000)
    assert isinstance(moving, str) and "moved" in moving
    short = still_window_after(t, gyro, 2_100_000_000, lead_s=0.05)
    assert isinstance(short, str) and "samples" in short


def test_identical_samples_do_not_make_the_solve_singular() -> None:
    f = np.tile(G * UP0, (50, 1))
    w = StillWindow.from_samples(f, np.eye(3))
    M = _rot(UP0, math.radians(150.0)).T
    g = two_window_gravity(w, StillWindow.from_samples(f @ M.T, np.eye(3)), M_cam1_from_cam0=M,
                           M_covariance_rad2=np.zeros((3, 3)),
                           errors=ReadingErrors(bias_prior_sigma_m_s2=MG))  # fmt: skip
    assert np.isfinite(g.sigma_rad) and _tilt(g.up_cam0, UP0) < 1 * ARCSEC


def test_a_window_needs_samples_and_a_bias_prior_must_be_positive() -> None:
    with pytest.raises(ValueError, match="hold still longer"):
        StillWindow.from_samples(np.zeros((5, 3)), np.eye(3))
    with pytest.raises(ValueError, match="bias_prior_sigma_m_s2"):
        ReadingErrors(bias_prior_sigma_m_s2=0.0)
