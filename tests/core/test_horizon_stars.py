"""Stars at the horizon: the long exposure's glare and the prior-guided star attitude.

A synthetic ridge (600 m, 8 km north of the site, a wavy crest) under a 384 px, 30 deg camera
looking level north; Hipparcos stars drawn above the skyline. By night (Sun below the horizon,
earthshine on the terrain) the sky stays dark enough for a second-long exposure with the
glare in it; by day the sunlit ridge's glare forces the auto-exposure down to ~0.1 ms.
"""

from __future__ import annotations

import math
from pathlib import Path

import numpy as np
import pytest
from scipy.spatial.transform import Rotation

from horizon_nav.core.bodies import MOON
from horizon_nav.core.camera import CameraModel
from horizon_nav.core.dem.layer import layer_from_lonlat_grid
from horizon_nav.core.dem.terrain import Terrain
from horizon_nav.core.frames import R_cam_from_enu
from horizon_nav.core.horizon.predict import Observer, observer_above_ground
from horizon_nav.core.stars.frames import R_body_from_icrs
from horizon_nav.core.stars.prior_match import (
    CatalogStars,
    PriorMatchFailed,
    PriorMatchFailure,
    PriorStarAttitude,
    solve_prior_attitude,
)
from horizon_nav.instrument import tradestudy as ts
from horizon_nav.instrument.optics import GlareModel, glare_fraction, glare_limited_magnitude
from horizon_nav.sim.render_glare import (
    GlareOptions,
    LongExposureImage,
    glare_signal,
    render_long_exposure,
)
from horizon_nav.sim.render_horizon import HorizonRenderOptions, sun_direction_from_enu
from horizon_nav.sim.star_catalog import load_hipparcos

ARCSEC = math.pi / (180.0 * 3600.0)
T_NS = 1_798_761_600_000_000_000  # 2027-01-01
CAM = CameraModel.from_fov(width_px=384, height_px=384, hfov_rad=math.radians(30.0))
EARTHSHINE = HorizonRenderOptions(ambient=2e-5)  # the night: a full Earth lights ~1e-5 of the Sun


@pytest.fixture(scope="module")
def ridge() -> tuple[Terrain, Observer]:
    n = 241
    lat = np.linspace(26.0, 25.0, n)[:, None]
    lon = np.linspace(30.0, 31.0, n)[None, :]
    dist_km = (lat - 25.5) * 30.3
    crest = 1.0 + 0.4 * np.sin(lon * 2.0 * math.pi * 6.0)
    h = np.broadcast_to(600.0 * np.exp(-(((dist_km - 8.0) / 2.0) ** 2)) * crest, (n, n))
    layer = layer_from_lonlat_grid(
        np.ascontiguousarray(h),
        lat_north_deg=26.0,
        lon_west_deg=30.0,
        lat_step_deg=1.0 / (n - 1),
        lon_step_deg=1.0 / (n - 1),
        body=MOON,
    )
    terrain = Terrain.of(layer)
    return terrain, observer_above_ground(terrain, math.radians(25.5), math.radians(30.5))


@pytest.fixture(scope="module")
def catalog(star_cache_dir: Path) -> CatalogStars:
    cat = load_hipparcos(star_cache_dir).brighter_than(9.0)
    return CatalogStars(cat.unit_vectors_icrs(T_NS), cat.mag, cat.hip)


def _truth(obs: Observer) -> tuple[np.ndarray, np.ndarray]:
    """(R_cam_from_body, R_cam_from_icrs) of the level camera looking north."""
    R_body = R_cam_from_enu(0.0, 0.0) @ obs.R_enu_from_body
    return R_body, R_body @ R_body_from_icrs(T_NS, "moon")


def _render(
    ridge: tuple[Terrain, Observer],
    catalog: CatalogStars,
    sun_az_deg: float,
    sun_el_deg: float,
    base: HorizonRenderOptions,
) -> LongExposureImage:
    terrain, obs = ridge
    R_body, R_icrs = _truth(obs)
    sun = sun_direction_from_enu(
        obs.R_enu_from_body, math.radians(sun_az_deg), math.radians(sun_el_deg)
    )
    return render_long_exposure(
        terrain,
        camera=CAM,
        p_cam_body=obs.p_body,
        R_cam_from_body=R_body,
        sun_dir_body=sun,
        stars_cam=catalog.v_icrs @ R_icrs.T,
        stars_mag=catalog.magnitude,
        rng=np.random.default_rng(7),
        base=base,
    )


@pytest.fixture(scope="module")
def night(ridge: tuple[Terrain, Observer], catalog: CatalogStars) -> LongExposureImage:
    return _render(ridge, catalog, 180.0, -10.0, EARTHSHINE)


@pytest.fixture(scope="module")
def day(ridge: tuple[Terrain, Observer], catalog: CatalogStars) -> LongExposureImage:
    return _render(ridge, catalog, 180.0, 20.0, HorizonRenderOptions())


def _prior(R_icrs: np.ndarray, offset_rad: float, seed: int) -> np.ndarray:
    axis = np.random.default_rng(seed).normal(size=3)
    axis *= offset_rad / np.linalg.norm(axis)
    return np.asarray(Rotation.from_rotvec(axis).as_matrix() @ R_icrs)


def test_night_frame_is_solved_from_a_prior_0p2_deg_off(
    ridge: tuple[Terrain, Observer], catalog: CatalogStars, night: LongExposureImage
) -> None:
    assert night.exposure_s == pytest.approx(1.0)  # the dark sky needs no shortening
    assert float(np.median(night.glare_e)) > 10.0  # but the earthlit terrain's glare is in it
    sky_ok = np.isfinite(night.skyline_v_px)
    assert sky_ok.all() and 100.0 < float(np.median(night.skyline_v_px)) < 200.0
    assert night.stars_uv_px.shape[0] > 100
    # The stars drawn are above the skyline, none behind the ridge.
    col = np.clip(np.rint(night.stars_uv_px[:, 0]).astype(int), 0, CAM.width_px - 1)
    assert np.all(night.stars_uv_px[:, 1] < night.skyline_v_px[col])
    _, R_icrs = _truth(ridge[1])
    P = np.eye(3) * (600.0 * ARCSEC) ** 2
    for seed in (1, 2):
        res = solve_prior_attitude(
            night.image_dn,
            CAM,
            catalog,
            _prior(R_icrs, math.radians(0.2), seed),
            P,
            skyline_v_px=night.skyline_v_px,
        )
        assert isinstance(res, PriorStarAttitude), getattr(res, "reason", "")
        assert res.n_used >= 30
        err = Rotation.from_matrix(R_icrs @ res.R_cam_from_icrs.T).as_rotvec()
        sigma = res.sigma_rad
        assert np.all(np.abs(err) < 4.0 * sigma), (err / ARCSEC, sigma / ARCSEC)
        assert np.all(np.abs(err[:2]) < 5.0 * ARCSEC)  # pointing: a few arcsec (211" pixels)
        assert abs(err[2]) < 20.0 * ARCSEC  # roll: the long lever is the field's width
        assert np.all(sigma[:2] < 5.0 * ARCSEC) and np.all(sigma > 0.05 * ARCSEC)
        # It found the attitude the prior was off by.
        assert np.linalg.norm(res.correction_rad) == pytest.approx(math.radians(0.2), rel=0.02)


def test_prior_far_off_fails_with_a_reason(
    ridge: tuple[Terrain, Observer], catalog: CatalogStars, night: LongExposureImage
) -> None:
    _, R_icrs = _truth(ridge[1])
    P = np.eye(3) * (600.0 * ARCSEC) ** 2
    for off_deg in (1.5, 4.0):
        res = solve_prior_attitude(
            night.image_dn,
            CAM,
            catalog,
            _prior(R_icrs, math.radians(off_deg), 3),
            P,
            skyline_v_px=night.skyline_v_px,
        )
        assert isinstance(res, PriorMatchFailed), off_deg
        assert res.failure in (
            PriorMatchFailure.TOO_FEW_STARS,
            PriorMatchFailure.BAD_FIT,
            PriorMatchFailure.AMBIGUOUS,
            PriorMatchFailure.PRIOR_INCONSISTENT,
        )
        assert "prior" in res.reason and len(res.reason) > 40


def test_sunlit_ridge_leaves_too_few_stars(
    ridge: tuple[Terrain, Observer], catalog: CatalogStars, day: LongExposureImage
) -> None:
    # The glare fills the well in ~0.1 ms: the auto-exposure is cut; only the brightest stars
    # would remain and none is bright enough here.
    assert day.exposure_s < 2e-3
    _, R_icrs = _truth(ridge[1])
    P = np.eye(3) * (600.0 * ARCSEC) ** 2
    res = solve_prior_attitude(
        day.image_dn,
        CAM,
        catalog,
        _prior(R_icrs, math.radians(0.2), 1),
        P,
        skyline_v_px=day.skyline_v_px,
    )
    assert isinstance(res, PriorMatchFailed)
    assert res.failure is PriorMatchFailure.TOO_FEW_STARS
    assert "stars above the skyline" in res.reason and "darker sky" in res.reason
    # Without the auto-exposure the sky saturates, and the solver says so.
    terrain, obs = ridge
    R_body, _ = _truth(obs)
    sun = sun_direction_from_enu(obs.R_enu_from_body, math.pi, math.radians(20.0))
    from horizon_nav.sim.render_glare import LongExposure

    sat = render_long_exposure(
        terrain,
        camera=CAM,
        p_cam_body=obs.p_body,
        R_cam_from_body=R_body,
        sun_dir_body=sun,
        stars_cam=np.zeros((0, 3)),
        stars_mag=np.zeros(0),
        rng=np.random.default_rng(0),
        exposure=LongExposure(max_sky_fill=None),
    )
    assert sat.sky_saturated_fraction > 0.9
    res = solve_prior_attitude(sat.image_dn, CAM, catalog, R_icrs, P, skyline_v_px=sat.skyline_v_px)
    assert isinstance(res, PriorMatchFailed) and res.failure is PriorMatchFailure.SATURATED
    assert "shorten the exposure" in res.reason


def _height_profile(img: LongExposureImage, heights: np.ndarray) -> np.ndarray:
    """Median over the columns of the glare ``heights`` px above each column's skyline."""
    cols = np.arange(CAM.width_px)
    rows = np.rint(img.skyline_v_px[None, :] - heights[:, None]).astype(int)
    return np.asarray(np.median(img.glare_e[rows, cols[None, :]], axis=1))


def test_glare_brightens_the_sky_towards_the_skyline(day: LongExposureImage) -> None:
    g = _height_profile(day, np.array([2.0, 8.0, 20.0, 40.0, 80.0, 110.0]))
    assert np.all(np.diff(g) < 0.0), g  # monotonic: brighter nearer the skyline
    assert g[0] > 1.1 * g[-1]  # the wing: ~20 % over the veil at the skyline
    # The veil sets the floor: 2 % of the mean in-field light, everywhere.
    direct = day.rendered.signal_e.astype(np.float64) * (day.exposure_s / day.requested_exposure_s)
    assert g[-1] > 0.02 * float(np.maximum(direct, 0.0).mean())
    # The model alone: a bright lower half, the sky above it falls off with height.
    scene = np.zeros((CAM.height_px, CAM.width_px))
    scene[200:] = 1e6
    sky = glare_signal(scene, CAM, GlareOptions())[:200, 192]
    assert np.all(np.diff(sky[::10]) > 0.0)  # rising towards row 200
    none = glare_signal(scene, CAM, GlareOptions(veiling_glare_index=0.0, wing_fraction=0.0))
    assert np.all(none == 0.0)


def test_glare_limited_magnitude_brightens_with_terrain_and_glare() -> None:
    sensor, lens = ts.find_sensor(), ts.find_lens()

    def lim(**kw: object) -> float:
        r = glare_limited_magnitude(sensor, lens, 1.0, 5.0, **kw)  # type: ignore[arg-type]
        return r.limiting_v_mag_at_max

    base = lim()
    assert math.isfinite(base)
    assert lim(terrain_fraction=0.8) < base < lim(terrain_fraction=0.2)
    assert lim(glare=GlareModel(veiling_glare_index=0.05)) < base
    assert base < lim(glare=GlareModel(veiling_glare_index=0.005, wing_fraction=0.002))
    assert lim(terrain_i_over_f=0.2) < base < lim(terrain_i_over_f=0.03)
    # The wing's share falls with the height above the skyline; the veil stays.
    kw = dict(hfov_deg=28.0, vfov_deg=21.0, terrain_fraction=0.5)
    f = [glare_fraction(a, **kw) for a in (0.5, 2.0, 5.0, 10.0)]  # type: ignore[arg-type]
    assert np.all(np.diff(f) < 0.0) and f[-1] > 0.02 * 0.5
    sat = glare_limited_magnitude(sensor, lens, 1.0, 5.0)
    assert sat.saturated and math.isnan(sat.limiting_v_mag) and 0.0 < sat.max_exposure_s < 1.0
