"""The horizon-profile fit and locate_profile on the real GLD100 DEM."""

from __future__ import annotations

import math
import time
from pathlib import Path

import numpy as np
import pytest

from horizon_nav.core.camera import paper_camera
from horizon_nav.core.dem import load_site_terrain
from horizon_nav.core.frames import R_cam_from_enu, R_enu_from_body_radial, geodetic_to_body
from horizon_nav.core.horizon.predict import observer_above_ground, predict_camera_horizon
from horizon_nav.core.locate import LocateFailed, LocateFix
from horizon_nav.core.locate_profile import ProfileLocateOptions, locate_profile
from horizon_nav.core.profile_fit import (
    ProfileFitOptions,
    curve_normals,
    fit_position,
    profile_residuals,
)
from horizon_nav.core.profile_fit.error_model import FitErrorModel


def test_curve_normals_are_perpendicular_and_point_up() -> None:
    u = np.linspace(0.0, 1000.0, 200)
    v = 500.0 + 100.0 * np.sin(u / 150.0)
    uv = np.stack((u, v), axis=1)
    rng = np.random.default_rng(0)
    perm = rng.permutation(len(u))  # order must not matter
    n = curve_normals(uv[perm])
    tangent = np.stack((np.ones_like(u), (100.0 / 150.0) * np.cos(u / 150.0)), axis=1)
    tangent /= np.linalg.norm(tangent, axis=1)[:, None]
    inner = slice(2, -2)
    assert np.allclose(np.linalg.norm(n, axis=1), 1.0)
    dots = np.einsum("ni,ni->n", n, tangent[perm])
    assert np.abs(dots[np.argsort(perm)][inner]).max() < 1e-3
    assert np.all(n[:, 1] < 0.0)  # up the image
    with pytest.raises(ValueError, match="repeat"):
        curve_normals(np.array([[1.0, 2.0], [1.0, 2.0], [3.0, 4.0]]))


@pytest.fixture(scope="module")
def scene(gld100_path: Path):  # type: ignore[no-untyped-def]
    """A level camera at 25.5 N 30.5 E looking at azimuth 45 (a distant horizon)."""
    lat, lon = 25.5, 30.5
    terrain = load_site_terrain([gld100_path], lat_deg=lat, lon_deg=lon, radius_m=155_000.0)
    obs = observer_above_ground(terrain, math.radians(lat), math.radians(lon))
    cam = paper_camera()
    R = R_cam_from_enu(math.radians(45.0), 0.0) @ obs.R_enu_from_body
    truth = predict_camera_horizon(
        terrain, p_cam_body=obs.p_body, R_cam_from_body=R, camera=cam, n_points=512,
        fov_widening=1.0,
    )  # fmt: skip
    uv = truth.image_px[truth.in_image]
    uv = uv + np.random.default_rng(3).normal(0.0, 0.1, uv.shape)
    return terrain, obs, cam, R, uv


def test_jacobian_matches_finite_differences(scene) -> None:  # type: ignore[no-untyped-def]
    """The envelope-theorem Jacobian (terrain point held fixed) against re-predicting the
    horizon after a small move: they agree where the horizon is distant."""
    terrain, obs, cam, R, uv = scene
    n = curve_normals(uv)
    opts = ProfileFitOptions().horizon
    base = profile_residuals(terrain, cam, R, obs.p_body, uv, n, opts)
    E = R_enu_from_body_radial(obs.p_body)
    for axis in (0, 1):
        d = E[axis] * 2.0  # 2 m east / north
        plus = profile_residuals(terrain, cam, R, obs.p_body + d, uv, n, opts)
        minus = profile_residuals(terrain, cam, R, obs.p_body - d, uv, n, opts)
        ok = base.ok & plus.ok & minus.ok
        fd = (plus.r_px - minus.r_px)[ok] / 4.0
        an = base.J[ok] @ E[axis]
        scale = np.abs(an).max()
        assert scale > 0.0
        assert np.median(np.abs(fd - an)) < 0.05 * scale


def test_fit_recovers_the_position_from_a_prior_400_m_off(scene) -> None:  # type: ignore[no-untyped-def]
    terrain, obs, cam, R, uv = scene
    prior = obs.p_body + R.T @ np.array([-250.0, 0.0, 300.0])
    fit = fit_position(
        terrain, camera=cam, uv_observed_px=uv, R_cam_from_body=R,
        prior_position_body_m=prior, prior_covariance_body_m2=np.eye(3) * 300.0**2,
        timer=time.perf_counter,
    )  # fmt: skip
    assert fit.ok, fit.reason
    err = np.linalg.norm(fit.p_body - obs.p_body)
    assert err < 5.0, f"{err:.2f} m after {len(fit.iterations)} iterations"
    assert fit.rms_px < 0.2
    assert fit.grid_evaluations == 25
    # every prediction counted: the grid's and at least the descent's first and final ones
    assert fit.predictions >= fit.grid_evaluations + 2
    assert fit.covariance_horizontal_enu_m2 is not None
    assert np.all(np.linalg.eigvalsh(fit.covariance_horizontal_enu_m2) > 0.0)
    assert all(it.elapsed_s is not None for it in fit.iterations)


@pytest.mark.parametrize("solver", ["tdlt", "epnp", "sqpnp"])
def test_locate_profile_with_each_solver(scene, solver: str) -> None:  # type: ignore[no-untyped-def]
    terrain, obs, cam, R, uv = scene
    prior = obs.p_body + R.T @ np.array([200.0, 0.0, -300.0])
    fix = locate_profile(
        terrain, camera=cam, uv_observed_px=uv, R_cam_from_body=R,
        prior_position_body_m=prior, prior_covariance_body_m2=np.eye(3) * 300.0**2,
        solver=solver,  # type: ignore[arg-type]
    )  # fmt: skip
    assert isinstance(fix, LocateFix), fix
    e_enu = R_enu_from_body_radial(obs.p_body) @ (fix.position_body_m - obs.p_body)
    horizontal = math.hypot(e_enu[0], e_enu[1])
    # TDLT holds the star-tracker attitude; 6-DOF solvers trade position for attitude.
    limit = 5.0 if solver == "tdlt" else 60.0
    assert horizontal < limit, f"{solver}: {horizontal:.2f} m"
    assert fix.method.startswith(f"profile+{solver}")
    assert fix.covariance_enu_m2 is not None
    # The height pseudo-measurement (sigma 1 m) bounds the vertical sigma; with TDLT the
    # horizontal uncertainty adds its climb on the local slope.
    C = fix.covariance_enu_m2
    slack = 0.1 * math.sqrt(C[0, 0] + C[1, 1]) if solver == "tdlt" else 0.0
    assert math.sqrt(C[2, 2]) <= 1.0 + slack + 1e-9
    assert abs(fix.lat_deg - 25.5) < 0.01 and abs(fix.lon_deg - 30.5) < 0.01


def test_without_surface_constraint_height_is_free(scene) -> None:  # type: ignore[no-untyped-def]
    terrain, obs, cam, R, uv = scene
    fix = locate_profile(
        terrain, camera=cam, uv_observed_px=uv, R_cam_from_body=R,
        prior_position_body_m=obs.p_body, prior_covariance_body_m2=np.eye(3) * 100.0**2,
        options=ProfileLocateOptions(surface_sigma_m=None),
    )  # fmt: skip
    assert isinstance(fix, LocateFix), fix
    assert fix.covariance_enu_m2 is not None and math.sqrt(fix.covariance_enu_m2[2, 2]) > 0.0


def test_bad_inputs_are_explained(scene) -> None:  # type: ignore[no-untyped-def]
    terrain, obs, cam, R, uv = scene
    cov = np.eye(3) * 100.0**2
    kw = dict(terrain=terrain, camera=cam, R_cam_from_body=R, prior_covariance_body_m2=cov)
    bad = uv.copy()
    bad[5, 1] = np.nan
    with pytest.raises(ValueError, match="NaN"):
        fit_position(uv_observed_px=bad, prior_position_body_m=obs.p_body, **kw)  # type: ignore[arg-type]
    with pytest.raises(ValueError, match="N >= 10"):
        fit_position(uv_observed_px=uv[:5], prior_position_body_m=obs.p_body, **kw)  # type: ignore[arg-type]
    with pytest.raises(ValueError, match="solver"):
        locate_profile(uv_observed_px=uv, prior_position_body_m=obs.p_body, solver="dlt", **kw)  # type: ignore[arg-type]
    far = geodetic_to_body(0.0, 0.0, 0.0, terrain.body)  # far outside the DEM window
    res = fit_position(uv_observed_px=uv, prior_position_body_m=far, **kw)  # type: ignore[arg-type]
    assert not res.ok and res.reason and "outside the DEM" in res.reason
    R_sky = R_cam_from_enu(math.radians(45.0), math.radians(80.0)) @ obs.R_enu_from_body
    sky = locate_profile(
        terrain, camera=cam, uv_observed_px=uv, R_cam_from_body=R_sky,
        prior_position_body_m=obs.p_body, prior_covariance_body_m2=cov,
    )  # fmt: skip
    assert isinstance(sky, LocateFailed)
    assert "horizon" in sky.reason


def test_attitude_refinement_absorbs_a_pitch_error(scene) -> None:  # type: ignore[no-untyped-def]
    """A 30" pitch error (a gyro scale-factor error over the slew) moves a far-horizon fix by
    many metres when the attitude is held; refined under a 30" prior it mostly does not."""
    from horizon_nav.core.pnp import so3_exp

    terrain, obs, cam, R, uv = scene
    R_off = so3_exp(np.array([math.radians(30.0 / 3600.0), 0.0, 0.0])) @ R
    prior = obs.p_body + R.T @ np.array([150.0, 0.0, -200.0])
    kw = dict(camera=cam, uv_observed_px=uv, R_cam_from_body=R_off, prior_position_body_m=prior,
              prior_covariance_body_m2=np.eye(3) * 300.0**2)  # fmt: skip
    held = fit_position(terrain, **kw)  # type: ignore[arg-type]
    refined = fit_position(
        terrain, options=ProfileFitOptions(attitude_sigma_rad=math.radians(30.0 / 3600.0)), **kw
    )  # type: ignore[arg-type]
    assert held.ok and refined.ok
    e_held = float(np.linalg.norm(held.p_body - obs.p_body))
    e_refined = float(np.linalg.norm(refined.p_body - obs.p_body))
    assert e_refined < 0.5 * e_held, (e_held, e_refined)
    assert refined.R_cam_from_body is not None

    # the refined attitude moved back towards the truth
    def angle(A: np.ndarray, B: np.ndarray) -> float:
        return math.acos(min(1.0, (np.trace(A @ B.T) - 1.0) / 2.0))

    assert angle(refined.R_cam_from_body, R) < angle(R_off, R)


def test_a_straight_near_crest_gives_no_information_along_itself() -> None:
    """Terrain z = 15 + 0.05 north - 0.1 |east - 150 m|: walking north on it slides the
    observer along the crest line, so the horizon does not change at all. The Jacobian must
    say so (it used to leak the along-curve motion of the crest through the observed
    normals' pixel noise and claim centimetre precision along it)."""
    from horizon_nav.core.bodies import MOON
    from horizon_nav.core.dem.layer import layer_from_lonlat_grid
    from horizon_nav.core.dem.terrain import Terrain
    from horizon_nav.core.profile_fit.ground import ground_tangent_basis, on_ground

    n, step = 241, 0.0001  # about 3 m cells
    lat = 10.012 - np.arange(n) * step
    lon = 19.988 + np.arange(n) * step
    m_per_deg = math.radians(1.0) * MOON.mean_radius_m
    east = (lon - 20.0) * m_per_deg * math.cos(math.radians(10.0))
    north = (lat - 10.0) * m_per_deg
    z = 15.0 + 0.05 * north[:, None] - 0.1 * np.abs(east[None, :] - 150.0)
    layer = layer_from_lonlat_grid(z, lat_north_deg=float(lat[0]), lon_west_deg=float(lon[0]),
                                   lat_step_deg=step, lon_step_deg=step, body=MOON)  # fmt: skip
    terrain = Terrain.of(layer)
    cam = paper_camera()
    obs = observer_above_ground(terrain, math.radians(10.0), math.radians(20.0))
    R = R_cam_from_enu(math.radians(90.0), math.radians(3.0)) @ obs.R_enu_from_body
    seen = predict_camera_horizon(terrain, p_cam_body=obs.p_body, R_cam_from_body=R,
                                  camera=cam, n_points=256, fov_widening=1.0)  # fmt: skip
    uv = seen.image_px[seen.in_image]
    assert uv.shape[0] > 100
    uv = uv + np.random.default_rng(4).normal(0.0, 0.1, uv.shape)
    normals = curve_normals(uv)
    o = ProfileFitOptions()
    res = profile_residuals(terrain, cam, R, obs.p_body, uv, normals, o.horizon)
    B = ground_tangent_basis(terrain, obs.p_body)
    j_east, j_north = (res.J @ B).T
    ok = res.ok
    # Walking 2 m north changes nothing; the Jacobian agrees.
    moved = on_ground(terrain, obs.p_body + 2.0 * B[:, 1], 1.7)
    assert moved is not None
    res2 = profile_residuals(terrain, cam, R, moved, uv, normals, o.horizon)
    both = ok & res2.ok
    assert np.sqrt(np.mean((res2.r_px - res.r_px)[both] ** 2)) < 0.01
    assert np.sqrt(np.mean(j_north[ok] ** 2)) < 0.01  # px per metre
    # Walking east (towards the crest) does change the horizon, and J predicts it.
    assert np.sqrt(np.mean(j_east[ok] ** 2)) > 0.05


def test_a_full_isotropic_attitude_covariance_is_the_scalar_prior(scene) -> None:  # type: ignore[no-untyped-def]
    """The full (3, 3) prior with sigma^2 I is the scalar path: same fit, same covariance."""
    from horizon_nav.core.pnp import so3_exp

    terrain, obs, cam, R, uv = scene
    sigma = math.radians(30.0 / 3600.0)
    R_off = so3_exp(np.array([sigma, -0.5 * sigma, 0.0])) @ R
    prior = obs.p_body + R.T @ np.array([150.0, 0.0, -200.0])
    kw = dict(camera=cam, uv_observed_px=uv, R_cam_from_body=R_off, prior_position_body_m=prior,
              prior_covariance_body_m2=np.eye(3) * 300.0**2)  # fmt: skip
    scalar = fit_position(terrain, options=ProfileFitOptions(attitude_sigma_rad=sigma), **kw)  # type: ignore[arg-type]
    full = fit_position(
        terrain,
        options=ProfileFitOptions(attitude_covariance_rad2=np.eye(3) * sigma**2),
        **kw,  # type: ignore[arg-type]
    )  # type: ignore[arg-type]
    assert scalar.ok and full.ok
    assert np.allclose(full.p_body, scalar.p_body, atol=1e-6)
    assert full.covariance_horizontal_enu_m2 is not None
    assert np.allclose(full.covariance_horizontal_enu_m2, scalar.covariance_horizontal_enu_m2,
                       rtol=1e-6)  # fmt: skip
    with pytest.raises(ValueError, match="positive definite"):
        ProfileFitOptions(attitude_covariance_rad2=np.diag([1.0, 1.0, -1.0]))  # type: ignore[arg-type]


def test_a_weak_attitude_axis_is_estimated_and_widens_the_reported_covariance(scene) -> None:  # type: ignore[no-untyped-def]
    """A 2,000" pitch error under a prior that knows pitch only to 3,000" (the rest to 5"):
    the fit estimates the pitch from the horizon; the reported covariance is the position's
    marginal of the joint (position, attitude) information: wider than with the attitude
    held, and the inverse of the Schur complement (position columns measured, as the fit's)."""
    from horizon_nav.core.pnp import so3_exp

    terrain, obs, cam, R, uv = scene
    arcsec = math.radians(1.0 / 3600.0)
    R_off = so3_exp(np.array([2000.0 * arcsec, 0.0, 0.0])) @ R
    prior = obs.p_body + R.T @ np.array([50.0, 0.0, -60.0])
    C = np.diag([3000.0**2, 5.0**2, 5.0**2]) * arcsec**2
    kw = dict(camera=cam, uv_observed_px=uv, R_cam_from_body=R_off, prior_position_body_m=prior,
              prior_covariance_body_m2=np.eye(3) * 100.0**2)  # fmt: skip
    # pixel noise only (the map is the truth here): the covariance is the information's inverse
    o = ProfileFitOptions(attitude_covariance_rad2=C,  # type: ignore[arg-type]
                          errors=FitErrorModel(dem_error=False))  # fmt: skip
    fit = fit_position(terrain, options=o, **kw)  # type: ignore[arg-type]
    assert fit.ok, fit.reason
    assert fit.R_cam_from_body is not None
    pitch_left = math.acos(min(1.0, (np.trace(fit.R_cam_from_body @ R.T) - 1.0) / 2.0)) / arcsec
    assert pitch_left < 200.0, pitch_left  # estimated from the horizon, not held at 2,000"
    assert np.linalg.norm(fit.p_body - obs.p_body) < 10.0
    assert fit.residuals is not None and fit.covariance_horizontal_enu_m2 is not None
    H = _measured_information(terrain, cam, uv, R_off, fit.residuals, o)
    schur = H[:2, :2] - H[:2, 2:] @ np.linalg.solve(H[2:, 2:], H[2:, :2])
    # the sandwich of the Huber weights equals the information's inverse but for the few
    # points the Huber loss down-weights, plus what the measured steps moved (its outer
    # product: never less; how far they move depends on where the search stopped, which
    # the noise draw decides: 0 to 2.4 m over 12 draws here)
    C_rep = fit.covariance_horizontal_enu_m2
    extra = np.linalg.eigvalsh(C_rep - np.linalg.inv(schur))
    assert extra.min() > -1e-3 * np.trace(C_rep), extra
    assert fit.refined_enu_m is not None
    C_sandwich = C_rep - np.outer(fit.refined_enu_m, fit.refined_enu_m)
    assert np.trace(C_sandwich) < 1.5 * np.trace(np.linalg.inv(schur))
    held = np.linalg.inv(H[:2, :2])
    assert np.trace(C_rep) > 1.2 * np.trace(held)


def _measured_information(terrain, cam, uv, R_given, res, o):  # type: ignore[no-untyped-def]
    """The fit's joint information at its residuals with the measured position columns."""
    from horizon_nav.core.profile_fit.cost import huber_threshold_px
    from horizon_nav.core.profile_fit.evaluator import Evaluator
    from horizon_nav.core.profile_fit.hypotheses import measured_position_columns
    from horizon_nav.core.profile_fit.normal_equations import design
    from horizon_nav.core.profile_fit.normals import curve_normals

    evaluate = Evaluator(terrain, cam, R_given, uv, curve_normals(uv), None, o.horizon,
                         o.pixel_sigma_px, o.errors)  # fmt: skip
    thr = huber_threshold_px(res, o.huber_k * o.pixel_sigma_px, o.huber_anneal)
    A, w, _B = design(terrain, res, thr, o)
    A = A.copy()
    A[:, :2] = measured_position_columns(terrain, evaluate, res, o)
    H = (A * w[:, None]).T @ A
    H[2:, 2:] += o.attitude_information()
    return H


def test_a_step_close_by_reprojects_the_last_prediction(scene) -> None:  # type: ignore[no-untyped-def]
    """The descent's short trial steps reuse the last prediction: the reprojected residuals
    agree with predicting again to well under the pixel noise, a long step predicts again,
    and `fresh` turns a reprojected result back into a prediction."""
    from horizon_nav.core.profile_fit.evaluator import Evaluator

    terrain, obs, cam, R, uv = scene
    o = ProfileFitOptions()
    ev = Evaluator(terrain, cam, R, uv, curve_normals(uv), None, o.horizon, 0.1, o.errors,
                   reuse_fraction=2e-3)  # fmt: skip
    E = R_enu_from_body_radial(obs.p_body)
    first = ev(obs.p_body, False)
    near = obs.p_body + 0.5 * E[0]  # 0.5 m east: a few 1e-4 of the nearest range here
    approx = ev(near, False, reuse=True)
    assert approx.reprojected and (ev.predictions, ev.reprojections) == (1, 1)
    exact = ev.fresh(approx)
    assert not exact.reprojected and ev.predictions == 2
    ok = approx.ok & exact.ok
    assert ok.mean() > 0.95 and first.n_ok == exact.n_ok
    d = np.abs(approx.r_px - exact.r_px)[ok]
    # px (the noise is 0.1): a few points sit where two ridges trade places and jump
    assert np.median(d) < 0.005 and np.percentile(d, 99) < 0.03 and d.max() < 0.2
    far = ev(obs.p_body + 400.0 * E[1], False, reuse=True)  # beyond half a posting
    assert not far.reprojected and ev.predictions == 3


def test_the_measured_columns_hold_where_the_analytic_ones_claim_too_much(gld100_path: Path
                                                                         ) -> None:  # fmt: skip
    """Where a rounded rise 86 m off forms part of the skyline (the ideal integrity set's run
    41: GLD100, 25-26 N 30-31 E, seed 0) the analytic columns, which hold each horizon point
    fixed on the terrain, predict a residual change along the fix's weak axis about -12 times
    the real one; the measured columns the covariance uses predict it."""
    from horizon_nav.batch import integrity_run as ir
    from horizon_nav.batch.integrity import IntegrityConfig
    from horizon_nav.core.profile_fit.evaluator import Evaluator
    from horizon_nav.core.profile_fit.ground import ground_tangent_basis, on_ground
    from horizon_nav.core.profile_fit.hypotheses import measured_position_columns

    cfg = IntegrityConfig(dem=str(gld100_path), region=(25.0, 26.0, 30.0, 31.0), runs=300
                          ).as_ideal()  # fmt: skip
    truth, _map, _info = ir.world(cfg)
    view = ir.draw_view(truth, cfg, 41, paper_camera())
    o = ProfileFitOptions(errors=FitErrorModel(dem_error=False))
    uv = view.uv_px
    evaluate = Evaluator(truth, paper_camera(), view.R_true, uv, curve_normals(uv), None,
                         o.horizon, o.pixel_sigma_px, o.errors)  # fmt: skip
    p = view.p_true_body
    res = evaluate(p, False, view.R_true)
    cols = measured_position_columns(truth, evaluate, res, o)
    assert cols is not None
    B = ground_tangent_basis(truth, p)
    A = res.J @ B
    weak = np.linalg.eigh(A.T @ A)[1][:, 0]  # the analytic columns' weakest direction
    q = on_ground(truth, p + B @ weak, o.height_above_ground_m)  # 1 m
    assert q is not None
    moved = evaluate(q, False, view.R_true)
    ok = res.ok & moved.ok
    step = np.linalg.lstsq(B, q - p, rcond=None)[0]
    actual = (moved.r_px - res.r_px)[ok]

    def gain(J: np.ndarray) -> float:
        pred = J[ok] @ step
        return float(actual @ pred / (pred @ pred))

    assert abs(gain(cols) - 1.0) < 0.2  # measured: the change as it is
    assert abs(gain(A) - 1.0) > 0.5  # analytic: far off here (the reason for measuring)
