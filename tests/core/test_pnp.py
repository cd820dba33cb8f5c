"""PnP solvers: TDLT, EPnP / SQPnP through OpenCV, weighted LM refinement, gates, covariance."""

from __future__ import annotations

import math
from dataclasses import dataclass

import cv2
import numpy as np
import pytest
from numpy.typing import NDArray
from scipy.optimize import least_squares

from horizon_nav.core.bodies import MOON
from horizon_nav.core.camera import CameraModel
from horizon_nav.core.frames import R_cam_from_enu, R_enu_from_body, geodetic_to_body
from horizon_nav.core.pnp import (
    GateOptions,
    OpenCvPnPOptions,
    Pose,
    RefineOptions,
    TdltOptions,
    evaluate_pose,
    refine_pose,
    solve_epnp,
    solve_sqpnp,
    solve_tdlt,
)

F64 = NDArray[np.float64]

CAMERA = CameraModel.from_fov(width_px=1024, height_px=1024, hfov_rad=math.radians(30.0))


@dataclass(frozen=True)
class Scene:
    pose: Pose
    X: F64  # (N, 3) body points, m
    uv: F64  # (N, 2) exact pixels
    seed: int


def make_scene(seed: int, n: int = 50, camera: CameraModel = CAMERA) -> Scene:
    """Horizon-like geometry on the Moon: points 1-50 km away on the surface (heights 0-150 m),
    across the 30 deg FOV, camera 2 m above the surface looking near the horizontal."""
    rng = np.random.default_rng(seed)
    lat, lon = math.radians(-20.0 + 5 * rng.random()), math.radians(30.0 + 5 * rng.random())
    p_cam = geodetic_to_body(lat, lon, 2.0, MOON)
    R_ebody = R_enu_from_body(lat, lon)
    az0 = 2 * math.pi * rng.random()
    R_ce = R_cam_from_enu(az0, math.radians(-1.0 + 2 * rng.random()), math.radians(rng.normal()))
    pose = Pose.from_camera_position(p_cam, R_ce @ R_ebody)
    az = az0 + np.radians(rng.uniform(-13.0, 13.0, 4 * n))
    rng_m = np.exp(rng.uniform(math.log(1e3), math.log(5e4), 4 * n))
    h = rng.uniform(0.0, 150.0, 4 * n)
    theta = rng_m / MOON.equatorial_radius_m
    horiz = np.stack((np.sin(az), np.cos(az), np.zeros_like(az)), axis=1)  # ENU
    up = np.array([0.0, 0.0, 1.0])
    r = MOON.equatorial_radius_m + h
    e_enu = r[:, None] * (np.cos(theta)[:, None] * up + np.sin(theta)[:, None] * horiz)
    # body point = body centre + R_body_from_enu e_enu (ENU at the camera, origin at the centre)
    X = e_enu @ R_ebody  # rows: R_ebody.T @ e
    uv, mask = CAMERA.project_with_mask(pose.to_cam(X), margin_px=2.0)
    X, uv = X[mask][:n], uv[mask][:n]
    assert X.shape[0] == n, f"seed {seed}: only {X.shape[0]} points in view"
    return Scene(pose=pose, X=X, uv=uv, seed=seed)


def pos_err_m(a: Pose, b: Pose) -> float:
    return float(np.linalg.norm(a.p_cam_body - b.p_cam_body))


def ml_translation(scene: Scene, uv_obs: F64, t0: F64) -> F64:
    """Independent ML translation: scipy least_squares on the pixel error (unit weights)."""
    R = scene.pose.R_cam_from_body

    def fun(t: F64) -> F64:
        out: F64 = (CAMERA.project(scene.X @ R.T + t) - uv_obs).ravel()
        return out

    sol = least_squares(fun, t0, method="lm", xtol=1e-15, ftol=1e-15, gtol=1e-15)
    return np.asarray(sol.x, dtype=np.float64)


# ---- exact data ---------------------------------------------------------------------------


@pytest.mark.parametrize("seed", [1, 2, 3])
def test_every_solver_recovers_exact_pose(seed: int) -> None:
    s = make_scene(seed)
    R = s.pose.R_cam_from_body
    for form in ("svd", "lstsq"):
        for reweight in (False, True):
            res = solve_tdlt(
                CAMERA, s.X, s.uv, R, options=TdltOptions(form=form, reweight=reweight)
            )
            assert res.ok, f"seed {seed} {form}: {res.reason}"
            assert res.pose is not None
            assert pos_err_m(res.pose, s.pose) < 1e-5, f"seed {seed} {form} {reweight}"
            assert res.rms_px < 1e-6, f"seed {seed}"
    for solver in (solve_epnp, solve_sqpnp):
        res = solver(CAMERA, s.X, s.uv)
        assert res.ok, f"seed {seed} {res.method}: {res.reason}"
        assert res.pose is not None
        assert pos_err_m(res.pose, s.pose) < 1e-5, f"seed {seed} {res.method}"
        assert res.pose.rotation_error_rad(s.pose) < 1e-10, f"seed {seed} {res.method}"
        assert res.covariance_cam is not None and res.covariance_cam.shape == (6, 6)
    start = s.pose.perturbed(omega_cam_rad=[2e-3, -1e-3, 3e-3]).moved([50.0, -30.0, 5.0])
    res = refine_pose(CAMERA, s.X, s.uv, start)
    assert res.ok, f"seed {seed}: {res.reason}"
    assert res.pose is not None
    assert pos_err_m(res.pose, s.pose) < 1e-5, f"seed {seed}"
    assert res.pose.rotation_error_rad(s.pose) < 1e-10, f"seed {seed}"


def test_tdlt_forms_agree_and_reach_ml_with_noise() -> None:
    seed = 11
    s = make_scene(seed)
    rng = np.random.default_rng(seed)
    uv = s.uv + rng.normal(0.0, 0.1, s.uv.shape)
    R = s.pose.R_cam_from_body
    a = solve_tdlt(CAMERA, s.X, uv, R, options=TdltOptions(form="svd"))
    b = solve_tdlt(CAMERA, s.X, uv, R, options=TdltOptions(form="lstsq"))
    assert a.ok and b.ok and a.pose is not None and b.pose is not None, f"seed {seed}"
    assert a.iterations <= 6 and b.iterations <= 6, f"seed {seed}: {a.iterations} {b.iterations}"
    t_ml = ml_translation(s, uv, s.pose.t_cam_from_body)
    sigma_m = math.sqrt(float(np.max(np.linalg.eigvalsh(b.covariance_cam))))  # type: ignore[arg-type]
    for res in (a, b):
        assert res.pose is not None
        d = float(np.linalg.norm(res.pose.t_cam_from_body - t_ml))
        # within 1e-6 of the statistical spread at 0.1 px (covariance above is for 1 px)
        assert d < 1e-6 * 0.1 * sigma_m, f"seed {seed} {res.method}: {d} m from ML"
    # the unweighted single solve is not the ML solution (depth-weighted algebraic error)
    c = solve_tdlt(CAMERA, s.X, uv, R, options=TdltOptions(reweight=False))
    assert c.pose is not None
    assert np.linalg.norm(c.pose.t_cam_from_body - t_ml) > 1e-4, f"seed {seed}"


def test_tdlt_single_solve_matches_hand_built_normal_equations() -> None:
    """Paper's appendix rows, in pixels with K, for 3 points; t_paper = camera position in camera
    axes = -t_cam_from_body."""
    seed = 5
    s = make_scene(seed, n=3)
    rng = np.random.default_rng(seed)
    uv = s.uv + rng.normal(0.0, 0.5, s.uv.shape)
    R = s.pose.R_cam_from_body
    kx, ky, al, cx, cy = CAMERA.fx_px, CAMERA.fy_px, CAMERA.skew_px, CAMERA.cx_px, CAMERA.cy_px
    N = np.zeros((3, 3))
    rhs = np.zeros(3)
    for i in range(3):
        x, y, z = R @ s.X[i]
        a, b = uv[i, 0] - cx, uv[i, 1] - cy
        M = np.array([[kx, al, -a, a * z - al * y - kx * x], [0.0, ky, -b, b * z - ky * y]])
        N += M[:, :3].T @ M[:, :3]
        rhs -= M[:, :3].T @ M[:, 3]
    t_paper = np.linalg.solve(N, rhs)
    res = solve_tdlt(CAMERA, s.X, uv, R, options=TdltOptions(reweight=False))
    assert res.pose is not None, f"seed {seed}: {res.reason}"
    np.testing.assert_allclose(res.pose.t_cam_from_body, -t_paper, rtol=0, atol=1e-6)


def test_tdlt_covariance_matches_monte_carlo() -> None:
    seed = 21
    s = make_scene(seed)
    rng = np.random.default_rng(seed)
    sigma = 0.1
    w = np.full(s.X.shape[0], 1.0 / sigma**2)
    R = s.pose.R_cam_from_body
    ests = []
    res = None
    for _ in range(200):
        uv = s.uv + rng.normal(0.0, sigma, s.uv.shape)
        res = solve_tdlt(CAMERA, s.X, uv, R, weights=w)
        assert res.ok and res.pose is not None, f"seed {seed}: {res.reason}"
        ests.append(res.pose.p_cam_body)
    assert res is not None and res.covariance_position_enu is not None
    E = np.asarray(ests) @ s.pose.R_enu_from_body().T
    C_mc = np.cov(E.T)
    C = res.covariance_position_enu
    ratio = np.diag(C_mc) / np.diag(C)
    assert np.all(np.abs(ratio - 1.0) < 0.2), f"seed {seed}: MC / predicted variance {ratio}"


def test_refine_covariance_matches_monte_carlo() -> None:
    seed = 22
    s = make_scene(seed)
    rng = np.random.default_rng(seed)
    ests = []
    res = None
    for _ in range(200):
        uv = s.uv + rng.normal(0.0, 1.0, s.uv.shape)
        res = refine_pose(CAMERA, s.X, uv, s.pose)
        assert res.ok and res.pose is not None, f"seed {seed}: {res.reason}"
        ests.append(res.pose.p_cam_body)
    assert res is not None and res.covariance_position_body is not None
    C_mc = np.cov(np.asarray(ests).T)
    ratio = np.diag(C_mc) / np.diag(res.covariance_position_body)
    assert np.all(np.abs(ratio - 1.0) < 0.25), f"seed {seed}: MC / predicted variance {ratio}"


# ---- weights ------------------------------------------------------------------------------


def test_weighted_refinement_ignores_downweighted_outlier() -> None:
    seed = 31
    s = make_scene(seed)
    uv = s.uv.copy()
    uv[7] += [25.0, -15.0]
    w = np.ones(s.X.shape[0])
    w[7] = 1e-8
    loose = RefineOptions(gates=GateOptions(max_rms_px=100.0))
    weighted = refine_pose(CAMERA, s.X, uv, s.pose, weights=w, options=loose)
    plain = refine_pose(CAMERA, s.X, uv, s.pose, options=loose)
    assert weighted.pose is not None and plain.pose is not None, f"seed {seed}"
    e_w, e_p = pos_err_m(weighted.pose, s.pose), pos_err_m(plain.pose, s.pose)
    assert e_w < 1e-4 * e_p and e_p > 0.1, f"seed {seed}: weighted {e_w} m, unweighted {e_p} m"
    # 2x2 information matrices: the same as scalars when isotropic
    W = w[:, None, None] * np.eye(2)
    wm = refine_pose(CAMERA, s.X, uv, s.pose, weights=W, options=loose)
    assert wm.pose is not None
    assert pos_err_m(wm.pose, weighted.pose) < 1e-6, f"seed {seed}"
    # TDLT too
    tw = solve_tdlt(CAMERA, s.X, uv, s.pose.R_cam_from_body, weights=w,
                    options=TdltOptions(gates=GateOptions(max_rms_px=100.0)))  # fmt: skip
    assert tw.pose is not None and pos_err_m(tw.pose, s.pose) < 1e-2, f"seed {seed}"


# ---- gates --------------------------------------------------------------------------------


def test_gates_reject_planted_bad_poses() -> None:
    s = make_scene(41)
    behind = s.pose.perturbed(omega_cam_rad=[0.0, math.pi, 0.0])
    res = evaluate_pose(CAMERA, s.X, s.uv, behind)
    assert not res.ok and res.pose is None and res.candidate_pose is behind
    assert res.reason is not None and "behind camera" in res.reason
    off = s.pose.moved(s.pose.R_body_from_cam @ [300.0, 0.0, 0.0])
    res = evaluate_pose(CAMERA, s.X, s.uv, off, gates=GateOptions(max_rms_px=1.0))
    assert not res.ok and res.reason is not None
    assert res.reason.startswith("reprojection rms") and "> gate 1 px" in res.reason
    assert res.rms_px > 1.0
    good = evaluate_pose(CAMERA, s.X, s.uv, s.pose)
    assert good.ok and good.reason is None and good.rms_px < 1e-6
    # TDLT with the attitude flipped: no valid solution in front
    flipped = behind.R_cam_from_body
    res = solve_tdlt(CAMERA, s.X, s.uv, flipped)
    assert not res.ok and res.reason is not None and res.pose is None


def test_opencv_failures_become_reasons(monkeypatch: pytest.MonkeyPatch) -> None:
    s = make_scene(42)

    def raises(*args: object, **kwargs: object) -> None:
        raise cv2.error("planted failure")

    monkeypatch.setattr(cv2, "solvePnP", raises)
    res = solve_epnp(CAMERA, s.X, s.uv)
    assert not res.ok and res.reason is not None and res.reason.startswith("cv2 error")

    def nan(*args: object, **kwargs: object) -> tuple[bool, F64, F64]:
        return True, np.full((3, 1), np.nan), np.zeros((3, 1))

    monkeypatch.setattr(cv2, "solvePnP", nan)
    res = solve_sqpnp(CAMERA, s.X, s.uv)
    assert not res.ok and res.reason == "non-finite"

    def far(*args: object, **kwargs: object) -> tuple[bool, F64, F64]:
        return True, np.zeros((3, 1)), np.array([[0.0], [0.0], [-1e7]])

    monkeypatch.setattr(cv2, "solvePnP", far)
    res = solve_epnp(CAMERA, s.X, s.uv, options=OpenCvPnPOptions(refine=False))
    assert not res.ok and res.reason is not None and "behind camera" in res.reason


# ---- bad inputs ---------------------------------------------------------------------------


def test_bad_inputs_raise() -> None:
    s = make_scene(51, n=10)
    R = s.pose.R_cam_from_body
    with pytest.raises(ValueError, match="too few points"):
        solve_tdlt(CAMERA, s.X[:1], s.uv[:1], R)
    with pytest.raises(ValueError, match="too few points"):
        solve_epnp(CAMERA, s.X[:3], s.uv[:3])
    with pytest.raises(ValueError, match="too few points"):
        solve_sqpnp(CAMERA, s.X[:2], s.uv[:2])
    with pytest.raises(ValueError, match=r"shape \(N, 3\)"):
        solve_tdlt(CAMERA, s.X[:, :2], s.uv, R)
    with pytest.raises(ValueError, match="pixels"):
        solve_epnp(CAMERA, s.X, s.uv[:-1])
    X = s.X.copy()
    X[3, 1] = np.nan
    with pytest.raises(ValueError, match="non-finite"):
        solve_sqpnp(CAMERA, X, s.uv)
    with pytest.raises(ValueError, match="weights must have shape"):
        solve_tdlt(CAMERA, s.X, s.uv, R, weights=np.ones(3))
    with pytest.raises(ValueError, match=">= 0"):
        refine_pose(CAMERA, s.X, s.uv, s.pose, weights=-np.ones(10))
    with pytest.raises(ValueError, match="positive semi-definite"):
        solve_tdlt(CAMERA, s.X, s.uv, R, weights=np.broadcast_to(-np.eye(2), (10, 2, 2)))
    with pytest.raises(ValueError, match="not a rotation"):
        solve_tdlt(CAMERA, s.X, s.uv, 2 * R)
    with pytest.raises(ValueError, match="form"):
        TdltOptions(form="qr")  # type: ignore[arg-type]
    with pytest.raises(ValueError, match="finite"):
        Pose(R, [np.nan, 0.0, 0.0])


def test_pose_helpers() -> None:
    s = make_scene(61, n=5)
    p = s.pose
    q = Pose.from_camera_position(p.p_cam_body, p.R_cam_from_body)
    np.testing.assert_allclose(q.t_cam_from_body, p.t_cam_from_body, rtol=0, atol=1e-8)
    R_ce = p.R_cam_from_body @ p.R_enu_from_body().T
    r = Pose.from_enu_attitude(p.p_cam_body, R_ce)
    np.testing.assert_allclose(r.R_cam_from_body, p.R_cam_from_body, atol=1e-14)
    assert p.rotation_error_rad(p.perturbed(omega_cam_rad=[0.0, 1e-6, 0.0])) == pytest.approx(
        1e-6, rel=1e-6
    )


def test_distorted_camera_and_residual_scaled_covariance() -> None:
    from horizon_nav.core.camera import Distortion
    from horizon_nav.core.pnp import CovarianceOptions

    seed = 71
    cam = CAMERA.with_distortion(Distortion(k1=-0.12, k2=0.05, p1=1e-4, p2=-2e-4))
    s = make_scene(seed)
    uv = cam.project(s.pose.to_cam(s.X))
    R = s.pose.R_cam_from_body
    for form in ("svd", "lstsq"):
        res = solve_tdlt(cam, s.X, uv, R, options=TdltOptions(form=form))
        assert res.pose is not None and pos_err_m(res.pose, s.pose) < 1e-5, f"seed {seed}"
    res = solve_sqpnp(cam, s.X, uv)
    assert res.pose is not None and pos_err_m(res.pose, s.pose) < 1e-5, f"seed {seed}"
    # weights 1 px^-2 but 0.1 px noise: the a-posteriori factor is about 0.01
    rng = np.random.default_rng(seed)
    noisy = uv + rng.normal(0.0, 0.1, uv.shape)
    plain = solve_tdlt(cam, s.X, noisy, R)
    scaled = solve_tdlt(
        cam, s.X, noisy, R,
        options=TdltOptions(covariance=CovarianceOptions(scale_by_residual_variance=True)),
    )  # fmt: skip
    assert plain.covariance_cam is not None and scaled.covariance_cam is not None
    assert 0.005 < plain.residual_variance < 0.02, f"seed {seed}: {plain.residual_variance}"
    np.testing.assert_allclose(
        scaled.covariance_cam, plain.covariance_cam * plain.residual_variance, rtol=1e-12
    )


def test_batched_rotation_helpers_match_the_sequential_product() -> None:
    from horizon_nav.core.pnp import ordered_product, so3_exp, so3_exp_batch

    rng = np.random.default_rng(5)
    # Large, tiny (series branch) and zero rotation vectors, an odd count to exercise padding.
    w = np.concatenate((rng.normal(0, 0.7, (20, 3)), rng.normal(0, 1e-6, (6, 3)), np.zeros((1, 3))))
    Rs = so3_exp_batch(w)
    for k in range(len(w)):
        np.testing.assert_allclose(Rs[k], so3_exp(w[k]), atol=1e-15)
    expected = np.eye(3)
    for R in Rs:
        expected = expected @ R
    np.testing.assert_allclose(ordered_product(Rs), expected, atol=1e-13)
    np.testing.assert_array_equal(ordered_product(np.empty((0, 3, 3))), np.eye(3))
