"""Data association: SoftPOSIT kernel, Sinkhorn, GNC (with its acceptance checks) and ICP."""

from __future__ import annotations

import itertools
import math
import time
from dataclasses import dataclass
from typing import Any

import numpy as np
import pytest
from numpy.typing import NDArray

from horizon_nav.core.associate import (
    GncOptions,
    SinkhornOptions,
    _common,
    associate_gnc,
    associate_icp,
    kernel_dense,
    kernel_truncated,
    sinkhorn_dense,
    sinkhorn_sparse,
    softposit_alpha,
    softposit_gamma,
)
from horizon_nav.core.bodies import MOON
from horizon_nav.core.camera import CameraModel
from horizon_nav.core.frames import R_cam_from_enu, R_enu_from_body, geodetic_to_body
from horizon_nav.core.pnp import PnPResult, Pose

F64 = NDArray[np.float64]

CAMERA = CameraModel.from_fov(width_px=1024, height_px=1024, hfov_rad=math.radians(30.0))
PRIOR_COV = np.diag([500.0**2] * 3)


@dataclass(frozen=True)
class Scene:
    pose: Pose  # true pose
    prior: Pose  # offset 300-500 m in camera x and z
    uv: F64  # (N, 2) observed pixels
    model: F64  # (M, 3) model points (body frame, m), a different sampling of the horizon
    seed: int


def make_scene(seed: int, *, n_obs: int = 250, n_model: int = 300) -> Scene:
    """A horizon-like curve on the Moon 1-50 km away (mostly far) across a 1.25 x 30 deg field.

    Observed: the true-pose projection of a dense polyline of the curve, resampled at regular
    image columns (one point per column step, as an edge extractor gives) + 0.1 px noise.
    Model: the same curve at random azimuths (not one-to-one with the observed points).
    """
    rng = np.random.default_rng(seed)
    lat, lon = math.radians(-20 + 5 * rng.random()), math.radians(30 + 5 * rng.random())
    p_cam = geodetic_to_body(lat, lon, 2.0, MOON)
    R_eb = R_enu_from_body(lat, lon)
    az0 = 2 * math.pi * rng.random()
    pose = Pose.from_camera_position(p_cam, R_cam_from_enu(az0, 0.0, 0.0) @ R_eb)
    half = math.radians(15.0) * 1.25
    params = [
        (
            rng.uniform(0, 2 * math.pi),
            rng.uniform(0, 2 * math.pi),
            rng.normal(0, 0.3 / (k + 1) ** 0.8),
            rng.normal(0, 1.5 / (k + 1) ** 0.8),
        )
        for k in range(30)
    ]

    def points(a: F64) -> F64:
        x = (a + half) / (2 * half)
        lr = np.full_like(a, 0.8)
        el = np.zeros_like(a)
        for k, (p1, p2, c1, c2) in enumerate(params):
            lr += c1 * np.sin((k + 1) * math.pi * x + p1)
            el += c2 * np.sin((k + 1) * math.pi * x + p2)
        r = 1e3 * 50.0 ** np.clip(lr, 0.0, 1.0)  # 1-50 km
        el = np.radians(el)
        az = az0 + a
        d = np.stack((np.sin(az) * np.cos(el), np.cos(az) * np.cos(el), np.sin(el)), axis=1)
        out: F64 = p_cam + (r[:, None] * d) @ R_eb
        return out

    uv_dense = CAMERA.project(pose.to_cam(points(np.linspace(-half, half, 8000))))
    u = np.linspace(2.0, 1021.0, n_obs) + rng.uniform(-1, 1)
    uv = np.stack((u, np.interp(u, uv_dense[:, 0], uv_dense[:, 1])), axis=1)
    uv += rng.normal(0.0, 0.1, uv.shape)
    model = points(np.sort(rng.uniform(-half, half, n_model)))
    sx, sz = rng.choice([-1.0, 1.0], 2)
    dt = np.array([sx * rng.uniform(300, 500), 0.0, sz * rng.uniform(300, 500)])
    return Scene(pose, pose.perturbed(dt_m=dt), uv, model, seed)


def err_m(pose: Pose | None, truth: Pose) -> float:
    return math.inf if pose is None else float(np.linalg.norm(pose.p_cam_body - truth.p_cam_body))


# ---- kernel and Sinkhorn ---------------------------------------------------------------------


def test_softposit_constants() -> None:
    assert softposit_gamma(10, 20) == pytest.approx(1 / 21)
    assert softposit_alpha(2.0) == pytest.approx(9.21 * 4 + 1)


@pytest.mark.parametrize("seed", [0, 1])
def test_sinkhorn_rows_and_columns_sum_to_one(seed: int) -> None:
    rng = np.random.default_rng(seed)
    n, m = 40, 55
    W = rng.random((n, m)) * (rng.random((n, m)) < 0.3)
    gamma = softposit_gamma(n, m)
    opts = SinkhornOptions(tol=1e-12, max_iterations=5000)
    dense = sinkhorn_dense(W, gamma=gamma, options=opts)
    rows, cols = np.nonzero(W)
    sparse = sinkhorn_sparse(rows, cols, W[rows, cols], (n, m), gamma=gamma, options=opts)
    for res, A in ((dense, dense.values), (sparse, _to_dense(rows, cols, sparse.values, n, m))):
        assert res.converged, f"seed {seed}"
        np.testing.assert_allclose(A.sum(axis=1) + res.slack_rows, 1.0, atol=1e-9)
        np.testing.assert_allclose(A.sum(axis=0) + res.slack_cols, 1.0, atol=1e-9)
    np.testing.assert_allclose(_to_dense(rows, cols, sparse.values, n, m), dense.values, atol=1e-12)
    np.testing.assert_allclose(sparse.slack_rows, dense.slack_rows, atol=1e-12)


def _to_dense(rows: Any, cols: Any, values: F64, n: int, m: int) -> F64:
    out = np.zeros((n, m))
    out[rows, cols] = values
    return out


def test_truncated_kernel_matches_dense_and_report_time_ratio() -> None:
    seed = 7
    rng = np.random.default_rng(seed)
    n = m = 500
    u = np.linspace(0, 1023, n)
    uv_obs = np.stack((u, 500 + 30 * np.sin(u / 80)), axis=1) + rng.normal(0, 0.5, (n, 2))
    um = np.sort(rng.uniform(0, 1023, m))
    uv_mod = np.stack((um + 3, 504 + 30 * np.sin(um / 80)), axis=1)
    valid = np.ones(m, dtype=bool)
    valid[:5] = False
    gamma, alpha = softposit_gamma(n, m), softposit_alpha(0.5)
    opts = SinkhornOptions(tol=1e-9, max_iterations=1000)
    for mu in (1e-3, 0.05, 0.5):
        t0 = time.perf_counter()
        W, _ = kernel_dense(uv_obs, uv_mod, valid, mu=mu, alpha=alpha, gamma=gamma)
        dense = sinkhorn_dense(W, gamma=gamma, options=opts)
        t1 = time.perf_counter()
        kp = kernel_truncated(uv_obs, uv_mod, valid, mu=mu, alpha=alpha, gamma=gamma, rtol=1e-12)
        sparse = sinkhorn_sparse(kp.rows, kp.cols, kp.values, (n, m), gamma=gamma, options=opts)
        t2 = time.perf_counter()
        A = _to_dense(kp.rows, kp.cols, sparse.values, n, m)
        assert np.max(np.abs(A - dense.values)) < 1e-9, f"seed {seed} mu {mu}"
        np.testing.assert_allclose(sparse.slack_cols, dense.slack_cols, atol=1e-9)
        print(
            f"mu {mu:g}: dense {1e3 * (t1 - t0):.1f} ms, truncated {1e3 * (t2 - t1):.1f} ms "
            f"({kp.rows.size} of {n * m} pairs), ratio {(t1 - t0) / (t2 - t1):.1f}"
        )


# ---- GNC and ICP on horizon scenes -------------------------------------------------------------


def test_gnc_converges_and_beats_icp() -> None:
    s = make_scene(6)
    g = associate_gnc(
        CAMERA, s.uv, s.model, prior=s.prior, prior_covariance=PRIOR_COV, pixel_sigma_px=0.1
    )
    i = associate_icp(CAMERA, s.uv, s.model, prior=s.prior)
    eg, ei, e0 = err_m(g.pose, s.pose), err_m(i.pose, s.pose), err_m(s.prior, s.pose)
    assert g.ok, f"seed {s.seed}: {g.reason}"
    assert i.ok, f"seed {s.seed}: {i.reason}"
    assert eg < 10.0, f"seed {s.seed}: GNC error {eg:.2f} m (prior {e0:.0f} m, ICP {ei:.1f} m)"
    assert eg <= ei + 1.0, f"seed {s.seed}: GNC {eg:.2f} m vs ICP {ei:.2f} m"
    its = g.iterations
    assert len(its) == len(GncOptions().mu_schedule())
    assert all(b.mu > a.mu for a, b in itertools.pairwise(its))
    assert its[-1].kernel_radius_px < its[0].kernel_radius_px
    assert g.weights is not None and g.weights.to_scipy().shape == (250, 300)
    assert g.solve is not None and g.solve.covariance_cam is not None


def test_gnc_recovers_from_outliers() -> None:
    s = make_scene(6)
    rng = np.random.default_rng(100)
    uv = s.uv.copy()
    bad = rng.choice(uv.shape[0], uv.shape[0] // 5, replace=False)
    uv[bad] = rng.uniform(0, 1023, (bad.size, 2))
    g = associate_gnc(
        CAMERA, uv, s.model, prior=s.prior, prior_covariance=PRIOR_COV, pixel_sigma_px=0.1
    )
    eg = err_m(g.pose, s.pose)
    assert g.ok, f"seed {s.seed}/100: {g.reason}"
    assert eg < 30.0, f"seed {s.seed}/100: GNC error with 20% outliers {eg:.2f} m"
    assert g.weights is not None
    # the outliers end up in the slack
    assert np.median(g.weights.slack_rows[bad]) > 0.9, f"seed {s.seed}/100"


# ---- acceptance checks -----------------------------------------------------------------------

SHORT = GncOptions(mu_initial=0.05, mu_factor=2.0)  # mu 0.05, 0.1, 0.2, 0.4


def _stub(bad_at: int, make_bad: Any) -> Any:
    real = _common.weighted_solve
    calls = {"n": 0}

    def solve(*args: Any, **kwargs: Any) -> PnPResult:
        res = real(*args, **kwargs)
        k = calls["n"]
        calls["n"] += 1
        if k != bad_at or res.pose is None:
            return res
        return PnPResult(
            ok=True,
            reason=None,
            method="stub",
            pose=make_bad(kwargs["current"]),
            candidate_pose=None,
            iterations=0,
            residuals_px=res.residuals_px,
            rms_px=res.rms_px,
            in_front_fraction=1.0,
        )

    return solve


def test_trust_region_rejects_planted_far_step(monkeypatch: pytest.MonkeyPatch) -> None:
    s = make_scene(6)
    far = _stub(1, lambda cur: cur.perturbed(dt_m=(-10e3, 0.0, 0.0)))  # camera 10 km right
    monkeypatch.setattr(_common, "weighted_solve", far)
    g = associate_gnc(
        CAMERA,
        s.uv,
        s.model,
        prior=s.pose,
        prior_covariance=PRIOR_COV,
        pixel_sigma_px=0.1,
        options=SHORT,
    )
    it = g.iterations
    assert it[1].rejected_by == "trust_region", it[1].rejection
    assert it[1].mahalanobis_sq > it[1].chi2_threshold
    assert it[1].step_translation_m == pytest.approx(10e3, rel=1e-3)
    # rejected: the pose is kept while mu advances
    assert it[1].pose is it[0].pose
    assert it[2].mu > it[1].mu > it[0].mu
    assert it[0].accepted and it[2].accepted
    assert g.ok and err_m(g.pose, s.pose) < 20.0


def test_projection_check_rejects_worse_step(monkeypatch: pytest.MonkeyPatch) -> None:
    s = make_scene(6)
    worse = _stub(2, lambda cur: cur.perturbed(dt_m=(-150.0, 0.0, 0.0)))  # within the region
    monkeypatch.setattr(_common, "weighted_solve", worse)
    g = associate_gnc(
        CAMERA,
        s.uv,
        s.model,
        prior=s.pose,
        prior_covariance=PRIOR_COV,
        pixel_sigma_px=0.1,
        options=SHORT,
    )
    it = g.iterations[2]
    assert it.rejected_by == "projection", it.rejection
    assert it.mahalanobis_sq <= it.chi2_threshold
    assert it.weighted_distance_after_px2 > it.weighted_distance_before_px2
    assert it.pose is g.iterations[1].pose
    assert g.iterations[3].mu > it.mu


# ---- bad inputs ------------------------------------------------------------------------------


def test_bad_inputs_are_failed_results() -> None:
    s = make_scene(6, n_obs=30, n_model=40)
    kw: dict[str, Any] = dict(prior=s.prior, prior_covariance=PRIOR_COV, pixel_sigma_px=0.1)
    r = associate_gnc(CAMERA, s.uv[:1], s.model, **kw)
    assert not r.ok and r.pose is None and "too few observed" in (r.reason or "")
    r = associate_gnc(CAMERA, s.uv, s.model[:1], **kw)
    assert not r.ok and "too few model" in (r.reason or "")
    uv = s.uv.copy()
    uv[3] = np.nan
    r = associate_gnc(CAMERA, uv, s.model, **kw)
    assert not r.ok and "non-finite" in (r.reason or "")
    r = associate_icp(CAMERA, uv, s.model, prior=s.prior)
    assert not r.ok and "non-finite" in (r.reason or "")
    behind = s.prior.perturbed(omega_cam_rad=(0.0, math.pi, 0.0))  # looking backwards
    r = associate_gnc(CAMERA, s.uv, s.model, **{**kw, "prior": behind})
    assert not r.ok and "behind the camera" in (r.reason or "")
    r = associate_icp(CAMERA, s.uv, s.model, prior=behind)
    assert not r.ok and "behind the camera" in (r.reason or "")
    with pytest.raises(ValueError, match="prior_covariance"):
        associate_gnc(CAMERA, s.uv, s.model, **{**kw, "prior_covariance": np.eye(2)})
    with pytest.raises(ValueError, match="mu never grows"):
        GncOptions(mu_factor=1.0)


def test_gnc_point_to_curve_residual_converges() -> None:
    """With only the across-curve residual, model points may slide along the observed curve,
    so the two samplings need not correspond; GNC must still land on the truth."""
    s = make_scene(6)
    g = associate_gnc(
        CAMERA, s.uv, s.model, prior=s.prior, prior_covariance=PRIOR_COV, pixel_sigma_px=0.1,
        options=GncOptions(residual="normal"),
    )  # fmt: skip
    assert g.ok, f"seed {s.seed}: {g.reason}"
    assert err_m(g.pose, s.pose) < 10.0, f"seed {s.seed}: {err_m(g.pose, s.pose):.2f} m"
    with pytest.raises(ValueError, match="residual"):
        GncOptions(residual="l1")  # type: ignore[arg-type]
