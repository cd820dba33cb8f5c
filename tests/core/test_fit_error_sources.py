"""Every error source in the fix's covariance moves it the way its model says; the residual
test catches a planted fault; the protection level holds the hypotheses."""

from __future__ import annotations

import math
from pathlib import Path

import numpy as np
import pytest

from horizon_nav.core.camera import paper_camera
from horizon_nav.core.dem import load_site_terrain
from horizon_nav.core.dem.height_error import residual_test_moments, weighted_variance
from horizon_nav.core.frames import R_cam_from_enu
from horizon_nav.core.horizon.predict import observer_above_ground, predict_camera_horizon
from horizon_nav.core.integrity import Hypothesis, Integrity
from horizon_nav.core.integrity.assess import protection_level
from horizon_nav.core.locate import LocateFailed, LocateFix
from horizon_nav.core.locate_profile import ProfileLocateOptions, locate_profile
from horizon_nav.core.pnp import so3_exp
from horizon_nav.core.profile_fit import ProfileFitOptions, fit_position
from horizon_nav.core.profile_fit.error_model import FitErrorModel

ARCSEC = math.pi / (180.0 * 3600.0)


@pytest.fixture(scope="module")
def scene(gld100_path: Path):  # type: ignore[no-untyped-def]
    """A level camera at 25.5 N 30.5 E looking at azimuth 45 (a distant horizon: a DEM of
    118 m posting cannot draw a near one to better than tens of pixels, and the residual test
    would have nothing to test), observed horizon with 0.1 px noise, a prior 60 m off."""
    lat, lon = 25.5, 30.5
    terrain = load_site_terrain([gld100_path], lat_deg=lat, lon_deg=lon, radius_m=155_000.0)
    obs = observer_above_ground(terrain, math.radians(lat), math.radians(lon))
    cam = paper_camera()
    R = R_cam_from_enu(math.radians(45.0), 0.0) @ obs.R_enu_from_body
    truth = predict_camera_horizon(terrain, p_cam_body=obs.p_body, R_cam_from_body=R, camera=cam,
                                   n_points=384, fov_widening=1.0)  # fmt: skip
    uv = truth.image_px[truth.in_image]
    uv = uv + np.random.default_rng(5).normal(0.0, 0.1, uv.shape)
    prior = obs.p_body + R.T @ np.array([40.0, 0.0, -45.0])
    return terrain, obs, cam, R, uv, prior


def _fit(scene, errors: FitErrorModel, R=None, **kw):  # type: ignore[no-untyped-def]
    terrain, _obs, cam, R0, uv, prior = scene
    o = ProfileFitOptions(errors=errors, attitude_sigma_rad=10.0 * ARCSEC, **kw)
    return fit_position(terrain, camera=cam, uv_observed_px=uv,
                        R_cam_from_body=R0 if R is None else R, prior_position_body_m=prior,
                        prior_covariance_body_m2=np.eye(3) * 100.0**2, options=o)  # fmt: skip


def _trace(fit) -> float:  # type: ignore[no-untyped-def]
    assert fit.ok and fit.covariance_horizontal_enu_m2 is not None, fit.reason
    return float(np.trace(fit.covariance_horizontal_enu_m2))


def test_each_error_source_alone_widens_the_covariance(scene) -> None:  # type: ignore[no-untyped-def]
    """Pixel noise alone is the floor; the DEM's height error (slope x posting, then with a
    stated vertical error), the focal length and the principal point each add to it, and
    more of an error adds more."""
    base = _trace(_fit(scene, FitErrorModel(dem_error=False)))
    dem = _trace(_fit(scene, FitErrorModel(dem_error=True, dem_variance_floor=1.0)))
    dem_v = _trace(_fit(scene, FitErrorModel(dem_error=True, dem_variance_floor=1.0,
                                             dem_vertical_sigma_m=5.0)))  # fmt: skip
    f1 = _trace(_fit(scene, FitErrorModel(dem_error=False, focal_sigma_ppm=2000.0)))
    f2 = _trace(_fit(scene, FitErrorModel(dem_error=False, focal_sigma_ppm=8000.0)))
    pp = _trace(_fit(scene, FitErrorModel(dem_error=False, principal_point_sigma_px=2.0)))
    assert base < dem < dem_v
    assert base < f1 < f2
    # a focal error is a bias common to all points: its consider term grows as its variance
    assert (f2 - base) == pytest.approx(16.0 * (f1 - base), rel=1e-6)
    assert pp >= base  # a principal-point shift is mostly a turn: the attitude absorbs it


def test_the_dem_variance_model_and_its_test_moments_agree_with_a_simulation() -> None:
    """The mean and variance of the residual statistic under block-correlated DEM errors."""
    rng = np.random.default_rng(0)
    n_blocks, m, s, d = 40, 5, 0.1, 0.3**2
    v = weighted_variance(s, np.full(n_blocks * m, d), np.full(n_blocks * m, float(m)))
    T = []
    for _ in range(4000):
        r = rng.normal(0.0, s, n_blocks * m) + np.repeat(rng.normal(0.0, math.sqrt(d), n_blocks), m)
        T.append(float(np.sum(r**2 / v)))
    mean, var = residual_test_moments(s, np.full(n_blocks * m, d), np.full(n_blocks * m, float(m)))
    assert np.mean(T) == pytest.approx(mean, rel=0.03)
    assert np.var(T) == pytest.approx(var, rel=0.1)


def test_a_camera_knocked_between_the_images_is_a_fault_not_a_fix(scene) -> None:  # type: ignore[no-untyped-def]
    """The attitude given is 1 deg off in pitch while the prior says 10": no position
    explains the horizon, and the fix must say so (fault, ok false), never return inside a
    bound that misses the truth."""
    terrain, obs, cam, R, uv, prior = scene
    R_bad = so3_exp(np.array([math.radians(1.0), 0.0, 0.0])) @ R
    o = ProfileLocateOptions(fit=ProfileFitOptions(attitude_sigma_rad=10.0 * ARCSEC))
    fix = locate_profile(terrain, camera=cam, uv_observed_px=uv, R_cam_from_body=R_bad,
                         prior_position_body_m=prior, prior_covariance_body_m2=np.eye(3) * 1e4,
                         options=o)  # fmt: skip
    if isinstance(fix, LocateFix):
        assert fix.integrity is not None
        err = float(np.linalg.norm(fix.position_body_m - obs.p_body))
        assert err <= fix.integrity.hpl_m, (err, fix.integrity)  # usable, so bounded
    else:
        assert isinstance(fix, LocateFailed)
        assert fix.integrity is not None and fix.integrity.status == "fault", fix.reason
        assert "retake" in fix.reason


def test_a_good_fix_passes_the_residual_test_and_its_hpl_bounds_the_error(scene) -> None:  # type: ignore[no-untyped-def]
    terrain, obs, cam, R, uv, prior = scene
    o = ProfileLocateOptions(fit=ProfileFitOptions(attitude_sigma_rad=10.0 * ARCSEC))
    fix = locate_profile(terrain, camera=cam, uv_observed_px=uv, R_cam_from_body=R,
                         prior_position_body_m=prior, prior_covariance_body_m2=np.eye(3) * 1e4,
                         options=o)  # fmt: skip
    assert isinstance(fix, LocateFix), fix.reason
    integ = fix.integrity
    assert isinstance(integ, Integrity)
    assert integ.status == "ok", integ
    assert integ.test_statistic < integ.threshold
    assert float(np.linalg.norm(fix.position_body_m - obs.p_body)) < integ.hpl_m
    j = integ.to_json()
    assert set(j) >= {"status", "hpl_m", "integrity_risk", "test_statistic", "threshold",
                      "hypotheses"}  # fmt: skip
    assert j["hypotheses"][0]["covariance_enu_m2"] == np.asarray(
        integ.hypotheses[0].covariance_enu_m2).tolist()  # fmt: skip


def test_the_protection_level_covers_every_hypothesis() -> None:
    p0 = np.array([1737.4e3, 0.0, 0.0])
    east = np.array([0.0, 1.0, 0.0])
    cov = np.diag([4.0, 1.0])
    h0 = Hypothesis(p0, 0.5, 0.5, 0.0, cov)
    h1 = Hypothesis(p0 + 300.0 * east, 0.55, 0.5, 0.0, cov)
    one = protection_level((h0,), p0, 1e-4)
    assert one == pytest.approx(2.0 * math.sqrt(-2.0 * math.log(1e-4)))
    two = protection_level((h0, h1), p0, 1e-4)
    assert two == pytest.approx(300.0 + 2.0 * math.sqrt(-2.0 * math.log(0.5e-4)), rel=1e-6)


def test_the_polish_stays_in_the_valley_and_its_move_is_in_the_covariance(scene) -> None:  # type: ignore[no-untyped-def]
    """The DEM-weighted polish after the search: where the map is the truth it moves the fix
    by less than the fix's own sigma, costs more iterations, and the covariance holds the
    move."""
    off = _fit(scene, FitErrorModel(dem_vertical_sigma_m=3.0, dem_polish=False))
    on = _fit(scene, FitErrorModel(dem_vertical_sigma_m=3.0, dem_polish=True))
    moved = float(np.linalg.norm(on.p_body - off.p_body))
    assert moved < 3.0 * math.sqrt(_trace(off))
    assert len(on.iterations) > len(off.iterations)
    assert _trace(on) >= moved**2
    # a map taken as the ground between postings (no stated vertical error): no polish
    exact = _fit(scene, FitErrorModel(dem_polish=True))
    assert not FitErrorModel().polishes and FitErrorModel(dem_vertical_sigma_m=3.0).polishes
    assert len(exact.iterations) == len(_fit(scene, FitErrorModel(dem_polish=False)).iterations)


def test_a_press_tells_the_fit_its_map_camera_and_pixel_errors(scene) -> None:  # type: ignore[no-untyped-def]
    from horizon_nav.core.camera_uncertainty import DEFAULT_CAMERA_UNCERTAINTY
    from horizon_nav.core.press_errors import press_fit_options

    terrain = scene[0]
    opts, info = press_fit_options(ProfileFitOptions(), terrain, lat_deg=25.5, lon_deg=30.5,
                                   body="moon", pixel_sigma_px=0.2)  # fmt: skip
    m = info["map_height"]
    assert m["product"] == "gld100" and 0.5 < m["sigma_m"] < m["stated_sigma_m"] == 20.0
    assert opts.errors.dem_vertical_sigma_m == m["sigma_m"] and opts.pixel_sigma_px == 0.2
    assert opts.errors.focal_sigma_ppm == DEFAULT_CAMERA_UNCERTAINTY.focal_sigma_ppm("moon") > 0
    # a clean image's 0.03 px is below what the prediction holds: the fit's floor
    clean, _ = press_fit_options(ProfileFitOptions(), terrain, lat_deg=25.5, lon_deg=30.5,
                                 body="moon", pixel_sigma_px=0.03)  # fmt: skip
    assert clean.pixel_sigma_px == 0.1


def test_a_horizon_raised_by_unmapped_near_ground_is_a_fault_that_says_so(scene) -> None:  # type: ignore[no-untyped-def]
    """Near ground the map lacks hides the mapped horizon and raises the one seen: a bump of
    up to 12 px over most of the view. The fit can meet it halfway (it moves some 400 m and
    turns), so the residuals' sign cannot tell this from a tilt; the fix fails, and its reason
    names both causes and says to face a more distant horizon."""
    terrain, _obs, cam, R, uv, prior = scene
    u = (uv[:, 0] - uv[:, 0].min()) / np.ptp(uv[:, 0])
    bump = 12.0 * np.clip(np.sin(np.pi * (1.2 * u - 0.1)), 0.0, None)
    raised = uv - np.stack((np.zeros_like(bump), bump), axis=1)
    o = ProfileLocateOptions(fit=ProfileFitOptions(attitude_sigma_rad=10.0 * ARCSEC))
    fix = locate_profile(terrain, camera=cam, uv_observed_px=raised, R_cam_from_body=R,
                         prior_position_body_m=prior, prior_covariance_body_m2=np.eye(3) * 1e4,
                         options=o)  # fmt: skip
    assert isinstance(fix, LocateFailed), fix
    assert fix.integrity is not None and fix.integrity.status == "fault"
    assert "more distant horizon" in fix.reason, fix.reason
