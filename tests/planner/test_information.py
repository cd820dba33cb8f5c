"""The predicted fix covariance (`core.planning.information`) and the heading advisor on
synthetic terrain: sanity of the information matrix, and the advice facing the terrain that
tells the most."""

from __future__ import annotations

import math

import numpy as np
import pytest

from horizon_nav.core.bodies import MOON
from horizon_nav.core.camera import paper_camera
from horizon_nav.core.dem.errors import DemOutsideCoverage
from horizon_nav.core.dem.layer import layer_from_lonlat_grid
from horizon_nav.core.dem.terrain import Terrain
from horizon_nav.core.frames import R_cam_from_enu
from horizon_nav.core.horizon.predict import observer_above_ground, predict_camera_horizon
from horizon_nav.core.planning import (
    ErrorModel,
    advise_heading,
    predict_fix,
    predict_view,
    site_geometry,
)

PIXEL_ONLY = ErrorModel(dem_error=False, attitude_sigma_arcsec=0.0, refine_attitude=False)


def ridge_terrain(dist_m: float, height_m: float, posting_m: float = 100.0) -> Terrain:
    """A plain with a bumpy north-south range ``dist_m`` east of (0, 0), 80 km square."""
    n = int(80_000.0 / posting_m) + 1
    step = math.degrees(posting_m / MOON.mean_radius_m)
    x = (np.arange(n) - n // 2) * posting_m
    y = (n // 2 - np.arange(n)) * posting_m
    X, Y = np.meshgrid(x, y)
    crest = height_m * (1 + 0.3 * np.sin(Y / 1500.0) + 0.2 * np.sin(Y / 610.0))
    h = crest * np.exp(-0.5 * ((X - dist_m) / (0.15 * dist_m + 200.0)) ** 2)
    layer = layer_from_lonlat_grid(h, lat_north_deg=step * (n // 2), lon_west_deg=-step * (n // 2),
                                   lat_step_deg=step, lon_step_deg=step, body=MOON)  # fmt: skip
    return Terrain.of(layer)


@pytest.fixture(scope="module")
def far_ridge() -> Terrain:
    return ridge_terrain(20_000.0, 800.0)


def _prediction(terrain: Terrain, az_deg: float, model: ErrorModel, solver: str = "tdlt"):  # type: ignore[no-untyped-def]
    cam = paper_camera()
    obs = observer_above_ground(terrain, 0.0, 0.0)
    R = R_cam_from_enu(math.radians(az_deg), 0.0) @ obs.R_enu_from_body
    seen = predict_camera_horizon(terrain, p_cam_body=obs.p_body, R_cam_from_body=R, camera=cam,
                                  n_points=512, fov_widening=1.0)  # fmt: skip
    return predict_view(terrain, camera=cam, p_cam_body=obs.p_body, R_cam_from_body=R,
                        points_body=seen.p_body[seen.profile.ok], solver=solver,
                        model=model)  # type: ignore[arg-type]  # fmt: skip


@pytest.mark.parametrize("solver", ["tdlt", "epnp"])
def test_sigma_scales_linearly_with_pixel_noise_and_covariance_is_spd(
    far_ridge: Terrain, solver: str
) -> None:
    a = _prediction(far_ridge, 90.0, PIXEL_ONLY, solver)
    b = _prediction(far_ridge, 90.0, ErrorModel(pixel_sigma_px=0.2, dem_error=False,
                                                attitude_sigma_arcsec=0.0,
                                                refine_attitude=False), solver)  # fmt: skip
    assert a.ok and b.ok, (a.reason, b.reason)
    if solver == "tdlt":
        assert b.sigma_horizontal_m == pytest.approx(2.0 * a.sigma_horizontal_m, rel=1e-9)
    else:  # the surface height's 1 m does not scale with the pixels
        assert a.sigma_horizontal_m < b.sigma_horizontal_m <= 2.0 * a.sigma_horizontal_m
    for p in (a, b, _prediction(far_ridge, 90.0, ErrorModel(), solver)):
        C = p.covariance_en_m2
        assert np.allclose(C, C.T, rtol=0, atol=1e-12 * np.abs(C).max())
        assert np.linalg.eigvalsh(C).min() > 0.0
        # every error term only adds: the parts are no larger than the whole
        assert p.sigma_pixel_m <= p.sigma_no_dem_m * (1 + 1e-9) <= p.sigma_horizontal_m * (1 + 1e-9)


def test_attitude_error_held_costs_more_than_refined(far_ridge: Terrain) -> None:
    held = _prediction(far_ridge, 90.0, ErrorModel(dem_error=False, refine_attitude=False))
    refined = _prediction(far_ridge, 90.0, ErrorModel(dem_error=False, refine_attitude=True))
    exact = _prediction(far_ridge, 90.0, PIXEL_ONLY)
    assert exact.sigma_horizontal_m < refined.sigma_horizontal_m <= held.sigma_horizontal_m


def test_a_distant_range_beats_a_near_one_and_the_plain(far_ridge: Terrain) -> None:
    """The paper's remark, under the whole error model (the DEM term makes a near horizon pay
    for its range: the same height error is a larger angle)."""
    near = ridge_terrain(1_000.0, 40.0)
    far = _prediction(far_ridge, 90.0, ErrorModel())
    close = _prediction(near, 90.0, ErrorModel())
    plain = _prediction(far_ridge, 270.0, ErrorModel())
    assert far.sigma_horizontal_m < 0.8 * close.sigma_horizontal_m
    assert far.sigma_horizontal_m < 0.2 * plain.sigma_horizontal_m


def test_too_few_points_is_no_fix(far_ridge: Terrain) -> None:
    cam = paper_camera()
    obs = observer_above_ground(far_ridge, 0.0, 0.0)
    site = site_geometry(far_ridge, obs.p_body, ErrorModel())
    R = R_cam_from_enu(math.radians(90.0), 0.0) @ obs.R_enu_from_body
    p = predict_fix(site, camera=cam, R_cam_from_body=R, points_body=np.zeros((0, 3)))
    assert not p.ok and math.isinf(p.sigma_horizontal_m) and "points" in (p.reason or "")
    with pytest.raises(ValueError, match="solver"):
        predict_fix(site, camera=cam, R_cam_from_body=R, points_body=np.zeros((0, 3)),
                    solver="dlt")  # type: ignore[arg-type]  # fmt: skip


@pytest.mark.parametrize("model", [PIXEL_ONLY, ErrorModel()], ids=["pixel-only", "full"])
def test_advise_points_at_the_range(far_ridge: Terrain, model: ErrorModel) -> None:
    adv = advise_heading(far_ridge, lat_deg=0.0, lon_deg=0.0, camera=paper_camera(), model=model)
    assert adv.ok and adv.azimuths_deg.size == 36 and adv.sigma_by_azimuth_m.size == 36
    # the range spans azimuths ~27..153 deg inside the DEM; the plain is west of the site
    assert 30.0 <= adv.best_azimuth_deg <= 150.0, adv.sigma_by_azimuth_m  # type: ignore[operator]
    west = adv.sigma_by_azimuth_m[27]  # 270 deg
    assert adv.best_sigma_horizontal_m < 0.2 * west
    assert adv.best_sigma_horizontal_m == pytest.approx(np.min(adv.sigma_by_azimuth_m))


def test_advise_matches_the_exact_prediction_on_the_observed_points(far_ridge: Terrain) -> None:
    """One 360 deg sweep at 128 azimuths per FOV stands for the 512 observed points."""
    for model in (PIXEL_ONLY, ErrorModel()):
        adv = advise_heading(far_ridge, lat_deg=0.0, lon_deg=0.0, camera=paper_camera(),
                             model=model, azimuths_deg=[60.0, 90.0, 120.0])  # fmt: skip
        for az, s in zip(adv.azimuths_deg, adv.sigma_by_azimuth_m, strict=True):
            exact = _prediction(far_ridge, float(az), model).sigma_horizontal_m
            assert s == pytest.approx(exact, rel=0.15), (az, model)


def test_advise_errors(far_ridge: Terrain) -> None:
    with pytest.raises(DemOutsideCoverage):
        advise_heading(far_ridge, lat_deg=5.0, lon_deg=0.0, camera=paper_camera())
    with pytest.raises(ValueError, match="azimuths_deg"):
        advise_heading(far_ridge, lat_deg=0.0, lon_deg=0.0, camera=paper_camera(),
                       azimuths_deg=[])  # fmt: skip
    with pytest.raises(ValueError, match="pixel_sigma_px"):
        ErrorModel(pixel_sigma_px=0.0)
