"""A planted wrong valley: two identical craters, the observer in one, a prior covering both.
The horizon is the same from either floor, so the fix must not claim one of them inside a
tight bound: it is ambiguous (both kept, the HPL holding both) or, when it found only the
right one, bounded. Never ``ok`` with the truth outside its HPL."""

from __future__ import annotations

import math

import numpy as np
import pytest

from horizon_nav.core.bodies import body_by_name
from horizon_nav.core.camera import paper_camera
from horizon_nav.core.dem.layer import layer_from_lonlat_grid
from horizon_nav.core.dem.terrain import Terrain
from horizon_nav.core.frames import R_cam_from_enu, R_enu_from_body_radial, geodetic_to_body
from horizon_nav.core.horizon.predict import observer_above_ground, predict_camera_horizon
from horizon_nav.core.integrity import Integrity
from horizon_nav.core.locate import LocateFailed, LocateFix
from horizon_nav.core.locate_profile import ProfileLocateOptions, locate_profile
from horizon_nav.core.planning.discriminate import discriminating_heading
from horizon_nav.core.planning.far_view import retry_heading
from horizon_nav.core.profile_fit import ProfileFitOptions, fit_position
from horizon_nav.core.profile_fit.error_model import FitErrorModel

ARCSEC = math.pi / (180.0 * 3600.0)
SPACING_M = 1400.0  # between the two crater centres, east-west


STEP_M = 20.0
CELLS = 600  # 12 km square


def _grid() -> tuple[np.ndarray, np.ndarray]:
    """East and north (m) of the twin-crater grid's cells (row 0 north)."""
    x = (np.arange(CELLS) - CELLS / 2) * STEP_M
    return np.meshgrid(x, -x)


def _twin_heights() -> np.ndarray:
    """Flat mare at 0 m with two identical 1 km craters (rim 50 m) SPACING_M apart on the
    equator, and an 800 m hill to the north-east that breaks the symmetry for the heading
    advice (out of a south-facing camera's view)."""
    X, Y = _grid()

    def crater(cx: float, cy: float, radius: float, rim: float) -> np.ndarray:
        r = np.hypot(X - cx, Y - cy) / radius
        inside = -0.6 * rim * (1.0 - r**2)
        outside = rim * np.exp(-(((r - 1.0) / 0.25) ** 2))
        return np.where(r < 1.0, inside + rim * np.exp(-(((r - 1.0) / 0.15) ** 2)), outside)

    h = crater(-SPACING_M / 2, 0.0, 500.0, 50.0) + crater(SPACING_M / 2, 0.0, 500.0, 50.0)
    return h + 800.0 * np.exp(-((X - 3000.0) ** 2 + (Y - 3000.0) ** 2) / (2.0 * 600.0**2))


def _terrain(h: np.ndarray, m_per_deg: float) -> Terrain:
    step_deg = STEP_M / m_per_deg
    half = (CELLS / 2) * step_deg
    layer = layer_from_lonlat_grid(h, lat_north_deg=half, lon_west_deg=-half,
                                   lat_step_deg=step_deg, lon_step_deg=step_deg,
                                   body=body_by_name("moon"), name="twin craters")  # fmt: skip
    return Terrain.of(layer)


def _bounded_or_fault(fix: LocateFix | LocateFailed, p_true: np.ndarray
                      ) -> tuple[Integrity, float] | None:  # fmt: skip
    """None for a fault (the only failure allowed); else the fix's integrity and horizontal
    error, asserted inside its HPL."""
    if not isinstance(fix, LocateFix):
        assert fix.integrity is not None and fix.integrity.status == "fault", fix.reason
        return None
    integ = fix.integrity
    assert integ is not None
    e = R_enu_from_body_radial(p_true) @ (fix.position_body_m - p_true)
    err = math.hypot(e[0], e[1])
    assert err <= integ.hpl_m, (err, integ.status, integ.hpl_m)
    return integ, err


@pytest.fixture(scope="module")
def twin_craters() -> tuple[Terrain, float]:
    """The twin craters (`_twin_heights`) and metres per degree."""
    m_per_deg = math.radians(1.0) * body_by_name("moon").mean_radius_m
    return _terrain(_twin_heights(), m_per_deg), m_per_deg


@pytest.mark.parametrize("prior_east_m", [0.0, 300.0, -300.0])
def test_a_planted_wrong_valley_is_never_ok_outside_its_bound(  # type: ignore[no-untyped-def]
    twin_craters, prior_east_m: float
) -> None:
    terrain, m_per_deg = twin_craters
    cam = paper_camera()
    lon_true = -SPACING_M / 2 / m_per_deg + 60.0 / m_per_deg
    obs = observer_above_ground(terrain, 0.0, math.radians(lon_true))
    R = R_cam_from_enu(math.radians(180.0), 0.0) @ obs.R_enu_from_body  # facing south
    truth = predict_camera_horizon(terrain, p_cam_body=obs.p_body, R_cam_from_body=R, camera=cam,
                                   n_points=256, fov_widening=1.0)  # fmt: skip
    uv = truth.image_px[truth.in_image]
    uv = uv + np.random.default_rng(2).normal(0.0, 0.1, uv.shape)
    # the prior sits between the craters, its sigma covering both floors. The attitude is known
    # to 600" (the Sun and gravity by day): the local vertical 1.4 km away turns by 166" in the
    # body frame, and a 10" star attitude would tell the twins apart by that alone.
    prior = geodetic_to_body(0.0, math.radians(prior_east_m / m_per_deg), 1.7, terrain.body)
    o = ProfileLocateOptions(fit=ProfileFitOptions(attitude_sigma_rad=600.0 * ARCSEC))
    fix = locate_profile(terrain, camera=cam, uv_observed_px=uv, R_cam_from_body=R,
                         prior_position_body_m=prior,
                         prior_covariance_body_m2=np.eye(3) * 500.0**2, options=o)  # fmt: skip
    checked = _bounded_or_fault(fix, obs.p_body)
    if checked is None:
        return
    integ, _err = checked
    if prior_east_m == 0.0:  # halfway: both floors are as likely, and both must be kept
        assert integ.status == "ambiguous" and len(integ.hypotheses) >= 2, integ
        far = max(float(np.linalg.norm(h.p_body - fix.position_body_m)) for h in integ.hypotheses)
        assert far == pytest.approx(SPACING_M, rel=0.1)


def test_the_discriminating_heading_faces_what_differs(twin_craters) -> None:  # type: ignore[no-untyped-def]
    """From the two floors the view south is the same; to the north-east the hill stands at
    different azimuths: the advice points to where the horizons differ."""
    terrain, m_per_deg = twin_craters
    lon_a = -SPACING_M / 2 / m_per_deg
    hyps = [(0.0, lon_a), (0.0, -lon_a)]
    d = discriminating_heading(terrain, hypotheses_lat_lon_deg=hyps, camera=paper_camera())
    assert d.azimuth_deg is not None
    south = float(d.separation_by_azimuth_px[list(d.azimuths_deg).index(180.0)])
    assert d.separation_px > 3.0 * max(south, 0.1), (d.azimuth_deg, d.separation_px, south)
    with pytest.raises(ValueError, match="at least 2"):
        discriminating_heading(terrain, hypotheses_lat_lon_deg=hyps[:1], camera=paper_camera())


def test_the_true_valley_stays_a_hypothesis_when_the_map_is_off_there(  # type: ignore[no-untyped-def]
    twin_craters,
) -> None:
    """The map is not the truth: 1.5 m of unmapped bumps on the observer's crater rim (the
    map's stated vertical error), while the twin crater on the map matches the seen horizon
    exactly. The wrong twin then has the lower pixel loss; the true crater, worse by far more
    than pixel noise explains, is still explained by the DEM error model, so it must stay a
    hypothesis and the bound must hold the truth (a loss margin made for pixel noise alone
    dropped it: "ok" 1.4 km off inside a bound of metres)."""
    truth_terrain, m_per_deg = twin_craters
    X, Y = _grid()
    r = np.hypot(X + SPACING_M / 2, Y) / 500.0
    ring = (r > 0.8) & (r < 1.3)
    bumps = 1.5 * np.sin(2 * np.pi * X / 90.0) * np.sin(2 * np.pi * Y / 110.0) * ring
    chart = _terrain(_twin_heights() + bumps, m_per_deg)
    cam = paper_camera()
    lon_true = -SPACING_M / 2 / m_per_deg + 60.0 / m_per_deg
    obs = observer_above_ground(truth_terrain, 0.0, math.radians(lon_true))
    R = R_cam_from_enu(math.radians(180.0), 0.0) @ obs.R_enu_from_body
    seen = predict_camera_horizon(truth_terrain, p_cam_body=obs.p_body, R_cam_from_body=R,
                                  camera=cam, n_points=256, fov_widening=1.0)  # fmt: skip
    uv = seen.image_px[seen.in_image]
    uv = uv + np.random.default_rng(3).normal(0.0, 0.1, uv.shape)
    prior = geodetic_to_body(0.0, 0.0, 1.7, truth_terrain.body)
    fit = ProfileFitOptions(attitude_sigma_rad=600.0 * ARCSEC,
                            errors=FitErrorModel(dem_vertical_sigma_m=1.5))  # fmt: skip
    fix = locate_profile(chart, camera=cam, uv_observed_px=uv, R_cam_from_body=R,
                         prior_position_body_m=prior, prior_covariance_body_m2=np.eye(3) * 500.0**2,
                         options=ProfileLocateOptions(fit=fit))  # fmt: skip
    checked = _bounded_or_fault(fix, obs.p_body)
    if checked is None:
        return
    integ, err = checked
    if err > 500.0:  # the fit took the twin: the true crater must be one of its hypotheses
        assert integ.status == "ambiguous", integ
        near = min(float(np.linalg.norm(h.p_body - obs.p_body)) for h in integ.hypotheses)
        assert near < 200.0, near


def _crater_floor_view(twin_craters):  # type: ignore[no-untyped-def]
    """(terrain, camera, observer, attitude, observed pixels, prior) on the west crater's
    floor, 60 m east of its centre, facing south: its rim, about 500 m away, is the horizon;
    0.1 px noise, the prior 50 m off."""
    terrain, m_per_deg = twin_craters
    cam = paper_camera()
    lon_true = -SPACING_M / 2 / m_per_deg + 60.0 / m_per_deg
    obs = observer_above_ground(terrain, 0.0, math.radians(lon_true))
    R = R_cam_from_enu(math.radians(180.0), 0.0) @ obs.R_enu_from_body
    seen = predict_camera_horizon(terrain, p_cam_body=obs.p_body, R_cam_from_body=R, camera=cam,
                                  n_points=256, fov_widening=1.0)  # fmt: skip
    uv = seen.image_px[seen.in_image]
    uv = uv + np.random.default_rng(4).normal(0.0, 0.1, uv.shape)
    prior = obs.p_body + R_enu_from_body_radial(obs.p_body).T @ np.array([40.0, -30.0, 0.0])
    return terrain, cam, obs, R, uv, prior


@pytest.mark.parametrize("resolution_m", [None, 150.0, 400.0])
def test_a_horizon_nearer_than_the_map_resolves_is_a_fault(  # type: ignore[no-untyped-def]
    twin_craters, resolution_m: float | None
) -> None:
    """From a crater floor the horizon is its rim, about 500 m away. A map that resolves
    400 m cannot draw it (the limit is twice that): a fault that says to face a farther
    horizon. One that resolves 150 m can; an unknown resolution is not tested."""
    terrain, cam, obs, R, uv, prior = _crater_floor_view(twin_craters)
    errors = FitErrorModel(dem_vertical_sigma_m=0.5, map_resolution_m=resolution_m)
    fit = ProfileFitOptions(attitude_sigma_rad=30.0 * ARCSEC, errors=errors)
    fix = locate_profile(terrain, camera=cam, uv_observed_px=uv, R_cam_from_body=R,
                         prior_position_body_m=prior, prior_covariance_body_m2=np.eye(3) * 100.0**2,
                         options=ProfileLocateOptions(fit=fit))  # fmt: skip
    if resolution_m == 400.0:
        assert not isinstance(fix, LocateFix)
        assert fix.integrity is not None and fix.integrity.status == "fault"
        assert fix.integrity.fault == "near_horizon"
        assert fix.integrity.to_json()["fault"] == "near_horizon"
        assert "nearer than the map resolves" in fix.reason and "farther" in fix.reason
    else:
        assert isinstance(fix, LocateFix), fix.reason
        assert np.linalg.norm(fix.position_body_m - obs.p_body) < 20.0
    with pytest.raises(ValueError, match="map_resolution_m"):
        FitErrorModel(map_resolution_m=0.0)


def test_a_horizon_too_near_everywhere_ends_the_search_early(twin_craters) -> None:  # type: ignore[no-untyped-def]
    """Where every grid point and the first descent see a horizon nearer than the map
    resolves, the near-horizon test refuses any fix: the search stops there (no further
    grid levels, local grids or other valleys) and the fit ends where it would have."""
    terrain, cam, _obs, R, uv, prior = _crater_floor_view(twin_craters)
    fits = {}
    for resolution_m in (150.0, 400.0):
        errors = FitErrorModel(dem_vertical_sigma_m=0.5, map_resolution_m=resolution_m)
        o = ProfileFitOptions(attitude_sigma_rad=30.0 * ARCSEC, errors=errors)
        fits[resolution_m] = fit_position(
            terrain, camera=cam, uv_observed_px=uv, R_cam_from_body=R,
            prior_position_body_m=prior, prior_covariance_body_m2=np.eye(3) * 100.0**2, options=o,
        )  # fmt: skip
    resolved, unresolved = fits[150.0], fits[400.0]
    assert resolved.ok and unresolved.ok
    assert unresolved.predictions < resolved.predictions  # no ambiguity search (71 -> 56)
    assert np.linalg.norm(unresolved.p_body - resolved.p_body) < 1.0


def test_the_retry_heading_faces_a_horizon_far_enough_for_the_map() -> None:
    """In a valley between a ridge 400 m to the west and a higher one 5 km to the east: after
    a near-horizon fault on a map that needs 800 m, the next press looks east; headings that
    are not candidates are never chosen, and where none is far enough the farthest is named
    as such."""
    X, _Y = _grid()
    h = 100.0 * np.exp(-(((X + 400.0) / 100.0) ** 2)) + 500.0 * np.exp(
        -(((X - 5000.0) / 400.0) ** 2)
    )
    terrain = _terrain(h, math.radians(1.0) * body_by_name("moon").mean_radius_m)
    cam = paper_camera()
    r = retry_heading(terrain, lat_deg=0.0, lon_deg=0.0, camera=cam, min_range_m=800.0)
    assert r.azimuth_deg is not None and 0.0 < r.azimuth_deg < 180.0, r
    assert r.far_enough and r.median_range_m >= 800.0 and math.isfinite(r.sigma_horizontal_m)
    # refused there, the next suggestion is another view (half a field of view away at least)
    again = retry_heading(terrain, lat_deg=0.0, lon_deg=0.0, camera=cam, min_range_m=800.0,
                          avoid_azimuth_deg=r.azimuth_deg)  # fmt: skip
    assert again.azimuth_deg is not None
    off = abs((again.azimuth_deg - r.azimuth_deg + 180.0) % 360.0 - 180.0)
    assert off >= 0.5 * math.degrees(cam.hfov_rad), (again, r)
    west = retry_heading(terrain, lat_deg=0.0, lon_deg=0.0, camera=cam, min_range_m=800.0,
                         azimuths_deg=[260.0, 270.0, 280.0])  # fmt: skip
    assert west.azimuth_deg in (260.0, 270.0, 280.0) and not west.far_enough, west
    assert west.median_range_m < 800.0
    with pytest.raises(ValueError, match="non-empty"):
        retry_heading(terrain, lat_deg=0.0, lon_deg=0.0, camera=cam, azimuths_deg=[])


@pytest.mark.parametrize("knock_arcsec", [1000.0, 2000.0])
def test_a_camera_knocked_between_the_images_is_a_fault(  # type: ignore[no-untyped-def]
    twin_craters, knock_arcsec: float
) -> None:
    """The horizon image's attitude is off by far more than its 30" prior says (the camera
    turned about its vertical between the star and the horizon image). The fit can explain
    the rim only by turning the camera back beyond that prior: an attitude fault that says to
    retake, not a fix."""
    from scipy.spatial.transform import Rotation

    terrain, m_per_deg = twin_craters
    cam = paper_camera()
    obs = observer_above_ground(
        terrain, 0.0, math.radians(-SPACING_M / 2 / m_per_deg + 60.0 / m_per_deg)
    )
    R = R_cam_from_enu(math.radians(180.0), 0.0) @ obs.R_enu_from_body
    seen = predict_camera_horizon(terrain, p_cam_body=obs.p_body, R_cam_from_body=R, camera=cam,
                                  n_points=256, fov_widening=1.0)  # fmt: skip
    uv = seen.image_px[seen.in_image]
    uv = uv + np.random.default_rng(4).normal(0.0, 0.1, uv.shape)
    R_given = Rotation.from_rotvec([0.0, knock_arcsec * ARCSEC, 0.0]).as_matrix() @ R
    E = R_enu_from_body_radial(obs.p_body)
    prior = obs.p_body + E.T @ np.array([150.0, -100.0, 0.0])
    fit = ProfileFitOptions(attitude_sigma_rad=30.0 * ARCSEC)
    fix = locate_profile(terrain, camera=cam, uv_observed_px=uv, R_cam_from_body=R_given,
                         prior_position_body_m=prior, prior_covariance_body_m2=np.eye(3) * 300.0**2,
                         options=ProfileLocateOptions(fit=fit))  # fmt: skip
    assert isinstance(fix, LocateFailed), (fix.integrity, fix.position_body_m - obs.p_body)
    assert fix.integrity is not None and fix.integrity.fault == "attitude", fix.reason
    assert "retake both" in fix.reason and "turned" in fix.reason


def test_no_grid_over_the_prior_is_finer_than_the_map_resolves(twin_craters) -> None:  # type: ignore[no-untyped-def]
    """A horizon no place explains (the rim raised 30 px, and the DEM model's explanation, whose
    Huber-clipped test passes it, switched off: the search runs every grid it may) refines
    the grid over the prior down to half the map's resolution and no finer: a valley
    narrower than the map draws is not worth seconds of search on a CM4. The prior's 100 m
    sigma gives grid spacings of 100, 50 and 25 m; the two local grids round the best fit
    (25 points each) always run."""
    terrain, cam, _obs, R, uv, prior = _crater_floor_view(twin_craters)
    raised = uv - np.array([0.0, 30.0])
    scored = {}
    for resolution_m in (None, 60.0, 150.0):
        errors = FitErrorModel(dem_vertical_sigma_m=0.5, map_resolution_m=resolution_m)
        fit = fit_position(
            terrain, camera=cam, uv_observed_px=raised, R_cam_from_body=R,
            prior_position_body_m=prior, prior_covariance_body_m2=np.eye(3) * 100.0**2,
            options=ProfileFitOptions(errors=errors, accept_explained=False),
        )  # fmt: skip
        assert fit.ok and fit.mean_loss > 0.65  # a best position, explaining nothing
        scored[resolution_m] = fit.grid_evaluations
    local = 25 + 25
    assert scored[150.0] == 25 + local  # the first grid only (the next, 50 m, is under 75 m)
    assert scored[60.0] == 25 + 81 + local  # the 100 and 50 m grids
    assert scored[None] == 25 + 81 + 289 + local  # the resolution unknown: every grid
    unlimited = ProfileFitOptions(min_grid_spacing_resolutions=0.0)
    assert unlimited.min_grid_spacing_resolutions == 0.0
    with pytest.raises(ValueError, match="min_grid_spacing_resolutions"):
        ProfileFitOptions(min_grid_spacing_resolutions=-1.0)


def test_a_horizon_the_solve_cannot_fit_is_a_residual_fault_with_a_remedy(  # type: ignore[no-untyped-def]
    twin_craters, monkeypatch: pytest.MonkeyPatch
) -> None:
    """A third of the rim 10 px high (ground the map does not hold; the fit's allowance for
    it, `profile_fit.occlusion`, switched off): the Huber-clipped residual test lets it
    through, the solve's RMS gate does not. That is the horizon's misfit, so the press is a
    residual fault that tells the user what to do (the device's retry guidance acts on it),
    not a bare solver message. (The fit's measured steps find a place 24 m off whose horizon
    passes the gate, inside its 148 m HPL; they are off here so that the gate's path is the
    one tested.)"""
    from horizon_nav.core.profile_fit import fit as profile_fit

    monkeypatch.setattr(profile_fit, "MEASURED_STEPS", 0)
    terrain, cam, _obs, R, uv, prior = _crater_floor_view(twin_craters)
    raised = uv.copy()
    raised[: int(0.3 * uv.shape[0]), 1] -= 10.0
    errors = FitErrorModel(dem_vertical_sigma_m=0.5, map_resolution_m=100.0,
                           near_occlusion=False)  # fmt: skip
    fix = locate_profile(
        terrain, camera=cam, uv_observed_px=raised, R_cam_from_body=R,
        prior_position_body_m=prior, prior_covariance_body_m2=np.eye(3) * 100.0**2,
        options=ProfileLocateOptions(fit=ProfileFitOptions(attitude_sigma_rad=30.0 * ARCSEC,
                                                           errors=errors)),
    )  # fmt: skip
    assert not isinstance(fix, LocateFix)
    assert fix.integrity is not None and fix.integrity.status == "fault", fix.reason
    assert fix.integrity.fault == "residual", fix.reason
    assert "reprojection rms" in fix.reason and "face a more distant horizon" in fix.reason
    assert fix.integrity.test_statistic <= fix.integrity.threshold  # the test itself passed


def _locate(  # type: ignore[no-untyped-def]
    twin, hidden_fraction: float, errors: FitErrorModel, shift_px: float = 10.0
):
    """The crater-floor press with the first ``hidden_fraction`` of the rim seen ``shift_px``
    higher than the map draws it (a rise in front of it that the map does not hold)."""
    terrain, cam, obs, R, uv, prior = _crater_floor_view(twin)
    seen = uv.copy()
    seen[: int(hidden_fraction * uv.shape[0]), 1] -= shift_px
    fit = ProfileFitOptions(attitude_sigma_rad=30.0 * ARCSEC, errors=errors)
    fix = locate_profile(terrain, camera=cam, uv_observed_px=seen, R_cam_from_body=R,
                         prior_position_body_m=prior, prior_covariance_body_m2=np.eye(3) * 100.0**2,
                         options=ProfileLocateOptions(fit=fit))  # fmt: skip
    return fix, obs.p_body


@pytest.mark.parametrize("shift_px", [10.0, 20.0])
def test_a_horizon_mostly_hidden_is_never_ok_outside_its_bound(  # type: ignore[no-untyped-def]
    twin_craters, shift_px: float
) -> None:
    """Seven tenths of the rim seen higher than the map draws it: whether the fit sets them
    aside (and then refuses: too little is left) or explains them by moving, it never
    claims a fix its bound does not hold."""
    fix, p_true = _locate(twin_craters, 0.7, FitErrorModel(dem_vertical_sigma_m=0.5,
                                                            map_resolution_m=100.0),
                          shift_px)  # fmt: skip
    _bounded_or_fault(fix, p_true)
