"""The horizon renderer: geometry against the prediction, shading laws, shadows, sensor model."""

from __future__ import annotations

import math

import numpy as np
import pytest

from horizon_nav.core.bodies import MOON
from horizon_nav.core.camera import CameraModel, Distortion, paper_camera
from horizon_nav.core.dem.layer import layer_from_lonlat_grid
from horizon_nav.core.dem.terrain import Terrain
from horizon_nav.core.frames import R_cam_from_enu
from horizon_nav.core.horizon.predict import (
    HorizonOptions,
    Observer,
    horizon_profile,
    observer_above_ground,
    predict_camera_horizon,
)
from horizon_nav.sim.render_horizon import (
    HorizonRenderOptions,
    pixel_rays_cam,
    render_horizon,
    sun_direction_body,
    sun_direction_from_enu,
)

SITE_LAT, SITE_LON = 25.5, 30.5
BORESIGHT_AZ_DEG = 45.0
SEED = 20261214


@pytest.fixture(scope="module")
def terrain(gld100_site) -> Terrain:  # type: ignore[no-untyped-def]
    return gld100_site[0]  # type: ignore[no-any-return]


@pytest.fixture(scope="module")
def observer(gld100_site) -> Observer:  # type: ignore[no-untyped-def]
    return gld100_site[1]  # type: ignore[no-any-return]


def _pose(observer: Observer, az_deg: float = BORESIGHT_AZ_DEG) -> np.ndarray:
    return R_cam_from_enu(math.radians(az_deg), 0.0) @ observer.R_enu_from_body


def _sun(observer: Observer, az_deg: float = BORESIGHT_AZ_DEG + 200.0, el_deg: float = 25.0):
    return sun_direction_from_enu(
        observer.R_enu_from_body, math.radians(az_deg), math.radians(el_deg)
    )


def _truth_v(terrain: Terrain, observer: Observer, R: np.ndarray, cam: CameraModel) -> np.ndarray:
    """The predicted silhouette (bisection) interpolated at every column."""
    ch = predict_camera_horizon(
        terrain,
        p_cam_body=observer.p_body,
        R_cam_from_body=R,
        camera=cam,
        n_points=8 * cam.width_px,
        options=HorizonOptions(method="bisect"),
    )
    uv = ch.image_px[ch.in_image]
    order = np.argsort(uv[:, 0])
    return np.interp(np.arange(cam.width_px), uv[order, 0], uv[order, 1])


def test_rendered_skyline_matches_the_prediction_and_is_deterministic(
    terrain: Terrain, observer: Observer
) -> None:
    cam = CameraModel.from_fov(width_px=256, height_px=256, hfov_rad=math.radians(30.0))
    R = _pose(observer)
    kw = dict(
        camera=cam, p_cam_body=observer.p_body, R_cam_from_body=R, sun_dir_body=_sun(observer)
    )
    a = render_horizon(terrain, rng=np.random.default_rng(SEED), **kw)
    b = render_horizon(terrain, rng=np.random.default_rng(SEED), **kw)
    c = render_horizon(terrain, rng=np.random.default_rng(SEED + 1), **kw)
    assert a.image_dn.dtype == np.uint16 and a.image_dn.shape == (256, 256)
    assert np.array_equal(a.image_dn, b.image_dn), f"not deterministic (seed {SEED})"
    assert not np.array_equal(a.image_dn, c.image_dn)
    truth = _truth_v(terrain, observer, R, cam)
    d = a.skyline_v_px - truth
    assert np.isfinite(d).all()
    print(
        f"render skyline - predicted: rms {np.sqrt(np.mean(d**2)):.2e} px, max {abs(d).max():.2e}"
    )
    assert np.sqrt(np.mean(d**2)) < 0.01 and abs(d).max() < 0.05
    # Black sky at the bias level above the horizon, lit terrain well below it.
    o = a.options
    v = np.arange(256)[:, None]
    sky = v < truth[None, :] - 4
    ground = v > truth[None, :] + 4
    assert abs(float(np.mean(a.image_dn[sky])) - o.bias_dn) < 3.0
    assert float(np.median(a.image_dn[ground])) > o.bias_dn + 0.3 * o.exposure_e / o.gain_e_per_dn


def test_full_frame_render(terrain: Terrain, observer: Observer) -> None:
    """The paper's 1024 x 1024 camera with rays reused (its time: `make bench-images`)."""
    cam = paper_camera()
    rays = pixel_rays_cam(cam)
    r = render_horizon(
        terrain,
        rng=np.random.default_rng(SEED),
        camera=cam,
        p_cam_body=observer.p_body,
        R_cam_from_body=_pose(observer),
        sun_dir_body=_sun(observer),
        rays_cam=rays,
    )
    assert r.image_dn.shape == (1024, 1024)
    assert np.isfinite(r.skyline_v_px).all()


def test_skipping_sky_rays_changes_nothing(terrain: Terrain, observer: Observer) -> None:
    cam = CameraModel.from_fov(width_px=128, height_px=128, hfov_rad=math.radians(30.0))
    R = R_cam_from_enu(math.radians(300.0), math.radians(2.0), math.radians(5.0)) @ (
        observer.R_enu_from_body
    )
    kw = dict(
        camera=cam, p_cam_body=observer.p_body, R_cam_from_body=R, sun_dir_body=_sun(observer)
    )
    fast = render_horizon(terrain, rng=np.random.default_rng(1), **kw)
    slow = render_horizon(
        terrain, rng=np.random.default_rng(1), options=HorizonRenderOptions(skip_sky=False), **kw
    )
    assert np.array_equal(fast.ray_status == 1, slow.ray_status == 1)
    assert np.array_equal(fast.image_dn, slow.image_dn)


def _flat_terrain() -> Terrain:
    n = 200
    layer = layer_from_lonlat_grid(
        np.zeros((n, n)),
        lat_north_deg=26.0,
        lon_west_deg=30.0,
        lat_step_deg=1.0 / (n - 1),
        lon_step_deg=1.0 / (n - 1),
        body=MOON,
    )
    return Terrain.of(layer)


@pytest.mark.parametrize("law", ["lommel_seeliger", "lunar_lambert"])
def test_reflectance_laws_on_flat_ground(law: str) -> None:
    """On level ground the normal is the radial: compare each hit pixel with the law."""
    terrain = _flat_terrain()
    obs = observer_above_ground(terrain, math.radians(25.5), math.radians(30.5))
    cam = CameraModel.from_fov(width_px=64, height_px=64, hfov_rad=math.radians(30.0))
    R = R_cam_from_enu(math.radians(10.0), math.radians(-10.0)) @ obs.R_enu_from_body
    sun = _sun(obs, 150.0, 30.0)
    o = HorizonRenderOptions(reflectance=law, psf_sigma_px=0.0, noise=False)  # type: ignore[arg-type]
    r = render_horizon(
        terrain,
        camera=cam,
        p_cam_body=obs.p_body,
        R_cam_from_body=R,
        sun_dir_body=sun,
        rng=np.random.default_rng(0),
        options=o,
    )
    hit = r.ray_status == 1
    assert hit.mean() > 0.5
    rays = pixel_rays_cam(cam)
    d_body = (rays / np.linalg.norm(rays, axis=-1, keepdims=True)) @ R  # rows: R^T d
    p = obs.p_body + r.hit_range_m[..., None].astype(np.float64) * d_body
    n = p / np.linalg.norm(p, axis=-1, keepdims=True)
    mu0 = n @ sun
    mu = -np.sum(n * d_body, axis=-1)
    if law == "lommel_seeliger":
        expected = mu0 / (mu0 + mu)
    else:
        g = np.degrees(np.arccos(np.clip(-(d_body @ sun), -1.0, 1.0)))
        L = 1.0 - 0.019 * g + 2.42e-4 * g**2 - 1.46e-6 * g**3
        expected = L * 2.0 * mu0 / (mu0 + mu) + (1.0 - L) * mu0
    # Away from the skyline (whose pixels mix sky in).
    inner = hit & np.roll(hit, -1, axis=0) & np.roll(hit, 1, axis=0)
    np.testing.assert_allclose(r.radiance[inner], expected[inner], rtol=2e-5, atol=2e-6)


def test_cast_shadows_follow_the_horizon_towards_the_sun(
    terrain: Terrain, observer: Observer
) -> None:
    """The ground next to the observer is in the shadow of the hills exactly when the Sun is
    below the horizon (the prediction's sweep) in the Sun's azimuth."""
    cam = CameraModel.from_fov(width_px=128, height_px=128, hfov_rad=math.radians(30.0))
    sun_az = math.radians(BORESIGHT_AZ_DEG + 90.0)
    hill_el = float(horizon_profile(terrain, observer, np.array([sun_az])).elevation_rad[0])
    assert math.degrees(hill_el) > 8.0  # the hills south-east of the site
    for delta_deg, in_shadow in ((-3.0, True), (3.0, False)):
        kw = dict(
            camera=cam,
            p_cam_body=observer.p_body,
            R_cam_from_body=_pose(observer),
            sun_dir_body=sun_direction_from_enu(
                observer.R_enu_from_body, sun_az, hill_el + math.radians(delta_deg)
            ),
            rng=np.random.default_rng(0),
        )
        lit = render_horizon(
            terrain, options=HorizonRenderOptions(shadows=False, noise=False), **kw
        )
        shaded = render_horizon(terrain, options=HorizonRenderOptions(noise=False), **kw)
        near = (lit.ray_status == 1) & (lit.hit_range_m < 100.0)
        assert near.sum() > 1000
        attached = float(np.mean(lit.radiance[near] == 0.0))
        cast = float(np.mean(shaded.radiance[near] == 0.0))
        print(
            f"Sun {delta_deg:+.0f} deg from the hills: near ground dark {attached:.3f} "
            f"(attached) / {cast:.3f} (with cast shadows)"
        )
        assert attached < 0.02
        assert cast > 0.98 if in_shadow else cast < 0.02
        # One shadow ray per pixel (no reuse per DEM sub-cell) agrees almost everywhere.
        exact = render_horizon(
            terrain, options=HorizonRenderOptions(noise=False, shadow_memo_per_dem_px=0), **kw
        )
        hit = lit.ray_status == 1
        assert np.mean((exact.radiance[hit] == 0.0) != (shaded.radiance[hit] == 0.0)) < 0.02


def test_distorted_camera_skyline_matches_the_prediction(
    terrain: Terrain, observer: Observer
) -> None:
    cam = CameraModel.from_fov(
        width_px=192, height_px=192, hfov_rad=math.radians(30.0)
    ).with_distortion(Distortion(k1=-0.2, k2=0.05, p1=1e-3))
    R = R_cam_from_enu(math.radians(BORESIGHT_AZ_DEG), math.radians(-3.0)) @ (
        observer.R_enu_from_body
    )
    r = render_horizon(
        terrain,
        camera=cam,
        p_cam_body=observer.p_body,
        R_cam_from_body=R,
        sun_dir_body=_sun(observer),
        rng=np.random.default_rng(0),
    )
    d = r.skyline_v_px - _truth_v(terrain, observer, R, cam)
    assert np.isfinite(d).all()
    assert np.sqrt(np.mean(d**2)) < 0.01


def test_stars_bright_sky_and_noise_model() -> None:
    terrain = _flat_terrain()
    obs = observer_above_ground(terrain, math.radians(25.5), math.radians(30.5))
    cam = CameraModel.from_fov(width_px=96, height_px=96, hfov_rad=math.radians(30.0))
    R = R_cam_from_enu(0.0, math.radians(5.0)) @ obs.R_enu_from_body
    kw = dict(camera=cam, p_cam_body=obs.p_body, R_cam_from_body=R, sun_dir_body=_sun(obs, 180, 30))
    o = HorizonRenderOptions(noise=False, bias_dn=0.0, gain_e_per_dn=1.0, full_well_e=1e9)
    flux = 5000.0
    r = render_horizon(
        terrain, rng=np.random.default_rng(0), options=o, stars_px_e=[[40.3, 10.6, flux]], **kw
    )
    stamp = r.signal_e[0:25, 25:56].astype(np.float64)
    assert abs(stamp.sum() - flux) < 1.0  # the spot holds the star's electrons
    assert np.unravel_index(np.argmax(stamp), stamp.shape) == (11, 15)
    bright = render_horizon(
        terrain,
        rng=np.random.default_rng(0),
        options=HorizonRenderOptions(sky="bright", sky_radiance=1.5, noise=False),
        **kw,
    )
    assert float(bright.signal_e[5, 50]) == pytest.approx(1.5 * bright.options.exposure_e, rel=1e-6)
    # Noise: sky pixels scatter by the read noise (in DN), lit ground by shot noise.
    noisy = render_horizon(
        terrain,
        rng=np.random.default_rng(0),
        options=HorizonRenderOptions(read_noise_e=6.0, gain_e_per_dn=1.0),
        **kw,
    )
    assert float(np.std(noisy.image_dn[:20].astype(np.float64))) == pytest.approx(6.0, rel=0.1)


def test_options_are_validated() -> None:
    with pytest.raises(ValueError, match="reflectance"):
        HorizonRenderOptions(reflectance="lambert")  # type: ignore[arg-type]
    with pytest.raises(ValueError, match="sky"):
        HorizonRenderOptions(sky="grey")  # type: ignore[arg-type]
    with pytest.raises(ValueError, match="exposure_e"):
        HorizonRenderOptions(exposure_e=0.0)
    with pytest.raises(ValueError, match="psf_sigma_px"):
        HorizonRenderOptions(psf_sigma_px=-1.0)


def test_sun_direction_from_utc() -> None:
    """The Sun stays within 1.6 deg of the lunar equator and its sub-solar longitude moves
    west by about 12.2 deg per day (one synodic month per turn)."""
    t0 = 1_700_000_000_000_000_000  # 2023-11-14 22:13 UTC, 1.5 days after new moon
    day = 86_400 * 10**9
    s0 = sun_direction_body(t0)
    s1 = sun_direction_body(t0 + day)
    assert np.linalg.norm(s0) == pytest.approx(1.0)
    assert abs(math.degrees(math.asin(s0[2]))) < 1.6
    lon0 = math.degrees(math.atan2(s0[1], s0[0]))
    lon1 = math.degrees(math.atan2(s1[1], s1[0]))
    assert (lon1 - lon0 + 180.0) % 360.0 - 180.0 == pytest.approx(-12.2, abs=0.8)
    assert 130.0 < lon0 < 180.0  # just after new moon the Sun lights the far side
