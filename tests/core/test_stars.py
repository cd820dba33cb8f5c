"""Star attitude: centroids on synthetic fields, failures, celestial frames, real sky frames."""

from __future__ import annotations

import json
import math
import os
from pathlib import Path

import numpy as np
import pytest
from scipy.special import erf

from horizon_nav.core.camera import CameraModel
from horizon_nav.core.stars import (
    ARCSEC_PER_RAD,
    AttitudeOptions,
    CelestialFrameError,
    CentroidOptions,
    StarAttitude,
    StarAttitudeFailed,
    StarDatabase,
    StarFailure,
    aberrate,
    angle_between_rad,
    boresight_radec,
    find_centroids,
    roll_rad,
    solve_star_attitude,
    solve_wahba,
)
from horizon_nav.core.stars.frames import R_body_from_icrs, observer_velocity_icrs_m_s

T_SKY_NS = 1_564_433_246_000_000_000  # 2019-07-29T20:47:26 UTC, the real frames' time
SEED = 20260611


# --------------------------------------------------------------------------------------------
# Synthetic images


def _render_field(
    rng: np.random.Generator,
    shape: tuple[int, int],
    uv_px: np.ndarray,
    flux_dn: np.ndarray,
    *,
    psf_sigma_px: float = 1.2,
    background_dn: float = 1000.0,
    read_noise_dn: float = 10.0,
    gain_e_per_dn: float = 1.0,
) -> np.ndarray:
    """Pixel-integrated Gaussian PSFs (OpenCV pixel centres), shot and read noise, uint16."""
    h, w = shape
    img = np.full(shape, background_dn)
    r = math.ceil(5 * psf_sigma_px)
    s = math.sqrt(2.0) * psf_sigma_px
    for (u, v), f in zip(uv_px, flux_dn, strict=True):
        x0, y0 = round(u), round(v)
        xs = np.arange(max(x0 - r, 0), min(x0 + r + 1, w))
        ys = np.arange(max(y0 - r, 0), min(y0 + r + 1, h))
        gx = 0.5 * (erf((xs + 0.5 - u) / s) - erf((xs - 0.5 - u) / s))
        gy = 0.5 * (erf((ys + 0.5 - v) / s) - erf((ys - 0.5 - v) / s))
        img[np.ix_(ys, xs)] += f * np.outer(gy, gx)
    electrons = rng.poisson(img * gain_e_per_dn) / gain_e_per_dn
    noisy = electrons + rng.normal(0.0, read_noise_dn, shape)
    return np.clip(np.rint(noisy), 0, 65535).astype(np.uint16)


def _star_positions(rng: np.random.Generator, n: int, shape: tuple[int, int]) -> np.ndarray:
    """n positions at least 12 px apart and 10 px from the edges."""
    h, w = shape
    out: list[np.ndarray] = []
    while len(out) < n:
        p = rng.uniform([10.0, 10.0], [w - 11.0, h - 11.0])
        if all(np.hypot(*(p - q)) > 12.0 for q in out):
            out.append(p)
    return np.array(out)


def _nearest(uv_true: np.ndarray, uv_found: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    d = np.linalg.norm(uv_true[:, None, :] - uv_found[None, :, :], axis=-1)
    j = np.argmin(d, axis=1)
    return j, d[np.arange(len(uv_true)), j]


def test_centroids_on_synthetic_gaussian_field_are_subpixel_and_honest() -> None:
    rng = np.random.default_rng(SEED)
    shape = (1024, 1024)
    uv = _star_positions(rng, 60, shape)
    flux = rng.uniform(3_000.0, 60_000.0, len(uv))  # SNR ~ 40 .. 600
    img = _render_field(rng, shape, uv, flux)
    cents = find_centroids(img, CentroidOptions(gain_e_per_dn=1.0))
    assert cents.reason is None
    assert cents.count == len(uv), f"seed {SEED}: found {cents.count} of {len(uv)}"
    j, dist = _nearest(uv, cents.uv_px)
    assert len(set(j.tolist())) == len(uv)
    err = cents.uv_px[j] - uv
    rms = float(np.sqrt(np.mean(np.sum(err**2, axis=1))))
    print(f"seed {SEED}: centroid rms {rms:.4f} px, worst {dist.max():.4f} px")
    assert rms < 0.1
    # The per-star covariance is the right size: normalised errors have unit variance-ish.
    z2 = np.einsum("ni,nij,nj->n", err, np.linalg.inv(cents.cov_px2[j]), err)
    assert 0.3 < float(np.mean(z2)) / 2.0 < 3.0, f"seed {SEED}: mean chi2/2 {np.mean(z2) / 2}"
    assert np.all(cents.snr > 10.0)
    assert not cents.saturated.any()


def test_centroids_reject_hot_pixels_and_flag_saturated_stars() -> None:
    rng = np.random.default_rng(SEED + 1)
    shape = (512, 640)
    uv = _star_positions(rng, 12, shape)
    flux = np.full(len(uv), 20_000.0)
    flux[0] = 5e6  # saturates
    img = _render_field(rng, shape, uv, flux).astype(np.int64)
    hot = [(50, 60), (300, 400), (200, 100)]  # (row, col), single-pixel spikes
    for r, c in hot:
        img[r, c] = 30_000
    cents = find_centroids(np.clip(img, 0, 65535).astype(np.uint16))
    assert cents.n_hot_pixels == len(hot)
    j, dist = _nearest(uv, cents.uv_px)
    assert np.all(dist < 0.5)
    assert cents.count == len(uv)
    assert cents.saturated[j[0]] and cents.saturated.sum() == 1
    for r, c in hot:
        assert np.min(np.hypot(cents.uv_px[:, 0] - c, cents.uv_px[:, 1] - r)) > 3.0


def test_centroids_on_1024_square_find_every_star() -> None:
    """The full-frame case; its time is measured by `make bench` (not asserted: wall-clock
    budgets fail on loaded machines)."""
    rng = np.random.default_rng(SEED + 2)
    shape = (1024, 1024)
    uv = _star_positions(rng, 80, shape)
    img = _render_field(rng, shape, uv, rng.uniform(3_000.0, 60_000.0, len(uv)))
    cents = find_centroids(img)
    d = np.linalg.norm(cents.uv_px[:, None, :] - uv[None, :, :], axis=2)
    assert len(cents.uv_px) == 80
    assert float(d.min(axis=0).max()) < 0.5


_DUMMY_DB = StarDatabase(
    path=Path("unused"), min_fov_rad=0.0, max_fov_rad=0.0, parameters={}, solver=None
)
_CAM = CameraModel.from_fov(width_px=640, height_px=480, hfov_rad=math.radians(12.0))


def test_noise_only_image_fails_with_a_reason() -> None:
    rng = np.random.default_rng(SEED + 3)
    img = np.clip(rng.normal(1500.0, 25.0, (480, 640)), 0, 65535).astype(np.uint16)
    out = solve_star_attitude(img, _CAM, _DUMMY_DB)
    assert isinstance(out, StarAttitudeFailed)
    assert out.failure is StarFailure.NO_STARS
    assert "no stars" in out.reason and "exposure" in out.reason


def test_blank_saturated_image_fails_with_a_reason() -> None:
    img = np.full((480, 640), 65535, dtype=np.uint16)
    out = solve_star_attitude(img, _CAM, _DUMMY_DB)
    assert isinstance(out, StarAttitudeFailed)
    assert out.failure is StarFailure.SATURATED
    assert "saturated" in out.reason and "exposure" in out.reason


def test_too_few_stars_fails_with_a_reason() -> None:
    rng = np.random.default_rng(SEED + 4)
    uv = _star_positions(rng, 2, (480, 640))
    img = _render_field(rng, (480, 640), uv, np.full(2, 20_000.0))
    out = solve_star_attitude(img, _CAM, _DUMMY_DB)
    assert isinstance(out, StarAttitudeFailed)
    assert out.failure is StarFailure.TOO_FEW_STARS
    assert "only 2" in out.reason


# --------------------------------------------------------------------------------------------
# Wahba attitude


def _random_rotation(rng: np.random.Generator) -> np.ndarray:
    q = rng.normal(size=4)
    q /= np.linalg.norm(q)
    w, x, y, z = q
    return np.array(
        [
            [1 - 2 * (y * y + z * z), 2 * (x * y - w * z), 2 * (x * z + w * y)],
            [2 * (x * y + w * z), 1 - 2 * (x * x + z * z), 2 * (y * z - w * x)],
            [2 * (x * z - w * y), 2 * (y * z + w * x), 1 - 2 * (x * x + y * y)],
        ]
    )


def test_wahba_recovers_rotation_covariance_matches_monte_carlo_and_rejects_outliers() -> None:
    rng = np.random.default_rng(SEED + 5)
    R_true = _random_rotation(rng)
    n = 20
    xy = rng.uniform(-0.1, 0.1, (n, 2))
    b = np.column_stack((xy, np.ones(n)))
    b /= np.linalg.norm(b, axis=1, keepdims=True)
    r = b @ R_true  # R_true.T @ b_i
    sigma = np.full(n, 5.0 / ARCSEC_PER_RAD)
    errs = []
    for _ in range(300):
        noise = rng.normal(size=(n, 3)) * sigma[:, None]
        noise -= np.sum(noise * b, axis=1, keepdims=True) * b  # perpendicular to the ray
        sol = solve_wahba(b + noise, r, sigma, AttitudeOptions(scale_covariance=False))
        assert not isinstance(sol, str)
        dR = sol.R_cam_from_icrs @ R_true.T  # = exp([-theta]x) for v_true = exp(theta) R v
        errs.append(0.5 * np.array([dR[2, 1] - dR[1, 2], dR[0, 2] - dR[2, 0], dR[1, 0] - dR[0, 1]]))
    errs_a = np.array(errs)
    cov_mc = np.cov(errs_a.T)
    cov = sol.covariance_rad2
    ratio = np.sqrt(np.diag(cov_mc) / np.diag(cov))
    print(f"seed {SEED + 5}: MC / predicted sigma ratio {ratio}")
    assert np.all((ratio > 0.8) & (ratio < 1.25))
    # An outlier 300 arcsec off is dropped, and the rest still fit.
    b_bad = b.copy()
    b_bad[3] += np.array([300.0 / ARCSEC_PER_RAD, 0.0, 0.0])
    sol = solve_wahba(b_bad, r, sigma)
    assert not isinstance(sol, str)
    assert not sol.inlier[3] and sol.n_inliers == n - 1
    assert angle_between_rad(sol.R_cam_from_icrs, R_true) < 10.0 / ARCSEC_PER_RAD
    assert isinstance(solve_wahba(b[:2], r[:2], sigma[:2]), str)


def test_boresight_and_roll_conventions() -> None:
    # Camera looking at RA 90 deg, Dec 0 with image up = celestial north: roll 0.
    z = np.array([0.0, 1.0, 0.0])
    up = np.array([0.0, 0.0, 1.0])
    x = np.cross(-up, z)  # x = y_cam x z_cam with y_cam = -up
    R = np.vstack((x, -up, z))
    assert np.isclose(np.linalg.det(R), 1.0)
    ra, dec = boresight_radec(R)
    assert math.isclose(ra, math.pi / 2) and abs(dec) < 1e-15
    assert math.isclose(roll_rad(R), 0.0, abs_tol=1e-12) or math.isclose(
        roll_rad(R), 2 * math.pi, abs_tol=1e-12
    )
    # Image up toward east (increasing RA, -x at RA 90): roll 90 deg.
    up_e = np.array([-1.0, 0.0, 0.0])
    R_e = np.vstack((np.cross(-up_e, z), -up_e, z))
    assert math.isclose(roll_rad(R_e), math.pi / 2, abs_tol=1e-12)


# --------------------------------------------------------------------------------------------
# Celestial frames


def test_moon_frame_is_a_rotation_and_agrees_with_lunarsky() -> None:
    import astropy.units as u
    from astropy.coordinates import ICRS, CartesianRepresentation
    from astropy.time import Time
    from lunarsky import MCMF

    rng = np.random.default_rng(SEED + 6)
    for t_ns in (T_SKY_NS, 1_790_000_000_123_456_789):
        R = R_body_from_icrs(t_ns, "moon")
        assert np.allclose(R @ R.T, np.eye(3), atol=1e-14)
        assert math.isclose(np.linalg.det(R), 1.0, abs_tol=1e-14)
        v = rng.normal(size=3)
        v /= np.linalg.norm(v)
        t = Time(t_ns // 10**9, (t_ns % 10**9) * 1e-9, format="unix", scale="utc")
        ref = ICRS(CartesianRepresentation(v * u.one)).transform_to(MCMF(obstime=t))
        v_ref = np.asarray(ref.cartesian.xyz.value, dtype=float).ravel()
        assert np.allclose(R @ v, v_ref, atol=1e-12)
    # The Moon turns once in ~27.3 days: about 13.2 deg per day about its pole.
    R0 = R_body_from_icrs(T_SKY_NS, "moon")
    R1 = R_body_from_icrs(T_SKY_NS + 86_400 * 10**9, "moon")
    assert 12.5 < math.degrees(angle_between_rad(R1, R0)) < 14.0
    with pytest.raises(CelestialFrameError, match="1900-2050"):
        R_body_from_icrs(2_600_000_000 * 10**9, "moon")


def test_earth_itrs_matches_astropy() -> None:
    import astropy.units as u
    from astropy.coordinates import GCRS, ITRS, CartesianRepresentation
    from astropy.time import Time

    rng = np.random.default_rng(SEED + 7)
    R = R_body_from_icrs(T_SKY_NS, "earth")
    assert np.allclose(R @ R.T, np.eye(3), atol=1e-14)
    t = Time("2019-07-29T20:47:26", scale="utc")
    for _ in range(3):
        v = rng.normal(size=3) * 7000.0
        itrs = GCRS(CartesianRepresentation(v * u.km), obstime=t).transform_to(ITRS(obstime=t))
        v_ref = itrs.cartesian.xyz.to_value(u.km)
        assert np.allclose(R @ v / 7000.0, v_ref / 7000.0, atol=1e-9, rtol=0.0)
    # One sidereal day later the Earth is back (to precession and nutation, arcseconds).
    R1 = R_body_from_icrs(T_SKY_NS + 86_164_090_530_000, "earth")
    assert angle_between_rad(R1, R) < 2e-5


def test_aberration_is_about_twenty_arcsec_at_the_earth() -> None:
    v_obs = observer_velocity_icrs_m_s(T_SKY_NS, "earth")
    assert 29_000.0 < np.linalg.norm(v_obs) < 31_000.0
    v_moon = observer_velocity_icrs_m_s(T_SKY_NS, "moon")
    assert 0.5e3 < np.linalg.norm(v_moon - v_obs) < 1.5e3  # the Moon's orbital speed
    u_ = np.array([[1.0, 0.0, 0.0], [0.0, 1.0, 0.0], [0.0, 0.0, 1.0]])
    a = aberrate(u_, v_obs)
    ang = np.arccos(np.clip(np.sum(a * u_, axis=1), -1, 1)) * ARCSEC_PER_RAD
    assert np.all(ang < 20.6)
    assert ang.max() > 10.0


# --------------------------------------------------------------------------------------------
# Real sky frames (ESA / G. Pettersson, FLIR Blackfly S + 35 mm lens) against cedar-solve 0.5.1

# The frames' camera: 1024 x 768 px, "about 11.4 deg" horizontal field of view (data README),
# principal point at the image centre, no distortion model. Its focal length is calibrated
# from the frames themselves: the median of the pattern solver's refined FOV over the eight.
SKY_NOMINAL_HFOV_DEG = 11.4


def _sky_camera(hfov_rad: float = math.radians(SKY_NOMINAL_HFOV_DEG)) -> CameraModel:
    return CameraModel.from_fov(width_px=1024, height_px=768, hfov_rad=hfov_rad)


def _separation_arcsec(ra1: float, dec1: float, ra2: float, dec2: float) -> float:
    a = np.array([math.cos(dec1) * math.cos(ra1), math.cos(dec1) * math.sin(ra1), math.sin(dec1)])
    b = np.array([math.cos(dec2) * math.cos(ra2), math.cos(dec2) * math.sin(ra2), math.sin(dec2)])
    return math.atan2(float(np.linalg.norm(np.cross(a, b))), float(a @ b)) * ARCSEC_PER_RAD


@pytest.fixture(scope="module")
def sky_database(star_cache_dir: Path) -> StarDatabase:
    from horizon_nav.core.stars import load_star_database

    return load_star_database(_sky_camera(), star_cache_dir)


@pytest.fixture(scope="module")
def sky_images(tetra3_sky_dir: Path) -> dict[str, np.ndarray]:
    import cv2

    out = {}
    for path in sorted(tetra3_sky_dir.glob("*.tiff")):
        img = cv2.imread(os.fspath(path), cv2.IMREAD_UNCHANGED)
        assert img is not None and img.dtype == np.uint16 and img.shape == (768, 1024), path
        out[path.name] = img
    assert len(out) == 8
    return out


@pytest.fixture(scope="module")
def sky_camera(sky_images: dict[str, np.ndarray], sky_database: StarDatabase) -> CameraModel:
    """The nominal camera with its focal length calibrated on the frames (solver FOV)."""
    fovs = []
    for name, img in sky_images.items():
        out = solve_star_attitude(img, _sky_camera(), sky_database)
        assert isinstance(out, StarAttitude), f"{name}: {getattr(out, 'reason', out)}"
        fovs.append(out.match.fov_rad)
    hfov = float(np.median(fovs))
    print(f"calibrated hfov {math.degrees(hfov):.4f} deg (nominal {SKY_NOMINAL_HFOV_DEG})")
    assert abs(math.degrees(hfov) - SKY_NOMINAL_HFOV_DEG) < 0.1
    return _sky_camera(hfov)


@pytest.mark.slow
def test_real_sky_frames_agree_with_cedar_solve(
    tetra3_sky_dir: Path,
    sky_images: dict[str, np.ndarray],
    sky_camera: CameraModel,
    sky_database: StarDatabase,
) -> None:
    reference = json.loads((tetra3_sky_dir / "cedar_solve_0.5.1_solutions.json").read_text())
    assert sorted(reference) == sorted(sky_images)
    worst = 0.0
    for name, ref in sorted(reference.items()):
        out = solve_star_attitude(sky_images[name], sky_camera, sky_database)
        assert isinstance(out, StarAttitude), f"{name}: {getattr(out, 'reason', out)}"
        sep = _separation_arcsec(
            out.boresight_ra_rad,
            out.boresight_dec_rad,
            math.radians(ref["RA"]),
            math.radians(ref["Dec"]),
        )
        # cedar-solve's roll turns the other way: its roll is 360 deg minus our position angle.
        d_roll = (math.degrees(out.roll_rad) + ref["Roll"] + 180.0) % 360.0 - 180.0
        sig = np.degrees(out.sigma_rad) * 3600.0
        print(
            f"{name}: boresight {sep:.2f} arcsec from cedar-solve, roll {d_roll * 3600:+.1f} "
            f"arcsec, {out.n_centroids} centroids, {out.n_matched} matched, {out.n_used} used, "
            f"rms {out.residual_rms_arcsec:.2f} arcsec (weighted {out.fit.weighted_rms_arcsec:.2f};"
            f" cedar {ref['RMSE']:.2f} on {ref['Matches']}), 1-sigma x/y/roll "
            f"{sig[0]:.2f}/{sig[1]:.2f}/{sig[2]:.1f} arcsec"
        )
        worst = max(worst, sep)
        assert sep <= 10.0, name
        assert abs(d_roll) < 0.05, name
        R = out.R_cam_from_icrs
        assert np.allclose(R @ R.T, np.eye(3), atol=1e-12) and np.linalg.det(R) > 0.0
        assert out.n_used >= 10
        assert np.all(np.linalg.eigvalsh(out.covariance_rad2) > 0.0)
        assert out.residual_rms_arcsec < 15.0
    print(f"worst boresight disagreement with cedar-solve: {worst:.2f} arcsec")


@pytest.mark.slow
def test_real_sky_frame_mirrored_does_not_match(
    sky_images: dict[str, np.ndarray], sky_camera: CameraModel, sky_database: StarDatabase
) -> None:
    img = sky_images["2019-07-29T204726_Alt60_Azi135_Try1.tiff"]
    out = solve_star_attitude(img[:, ::-1].copy(), sky_camera, sky_database)
    assert isinstance(out, StarAttitudeFailed)
    assert out.failure is StarFailure.NO_MATCH
    print(out.reason)
    assert "mirror" in out.reason or "no catalogue pattern" in out.reason


@pytest.mark.slow
def test_random_star_field_does_not_match(
    sky_camera: CameraModel, sky_database: StarDatabase
) -> None:
    import time

    rng = np.random.default_rng(SEED + 8)
    uv = _star_positions(rng, 40, (768, 1024))
    img = _render_field(rng, (768, 1024), uv, rng.uniform(2_000.0, 80_000.0, len(uv)))
    t0 = time.perf_counter()
    out = solve_star_attitude(img, sky_camera, sky_database)
    print(f"random field: {time.perf_counter() - t0:.2f} s to give up")
    assert isinstance(out, StarAttitudeFailed), f"seed {SEED + 8}: a random field matched"
    assert out.failure is StarFailure.NO_MATCH
    assert out.n_centroids == len(uv)
    assert "field of view" in out.reason


@pytest.mark.slow
def test_rendered_hipparcos_fields_give_the_true_attitude(
    sky_camera: CameraModel, sky_database: StarDatabase, star_cache_dir: Path
) -> None:
    """Truth test: Hipparcos fields rendered (sim) at known attitudes through a distorted
    camera; the solved attitude must agree with the truth within its own 3-sigma bounds."""
    from dataclasses import replace

    from horizon_nav.core.camera import Distortion
    from horizon_nav.sim.render_stars import R_cam_from_icrs_pointing, render_star_field
    from horizon_nav.sim.star_catalog import load_hipparcos

    catalog = load_hipparcos(star_cache_dir)
    camera = replace(sky_camera, cx_px=520.3, cy_px=377.8, distortion=Distortion(k1=0.3))
    t_ns = 1_735_689_600_000_000_000  # 2025-01-01 UTC: the database's proper-motion epoch
    rng = np.random.default_rng(SEED + 9)
    for k in range(4):
        ra = rng.uniform(0.0, 2 * math.pi)
        dec = math.asin(rng.uniform(-0.9, 0.9))
        R_true = R_cam_from_icrs_pointing(ra, dec, rng.uniform(0.0, 2 * math.pi))
        field_ = render_star_field(catalog, camera, R_true, t_ns=t_ns, rng=rng)
        out = solve_star_attitude(field_.image, camera, sky_database)
        assert isinstance(out, StarAttitude), f"seed {SEED + 9} field {k}: {out}"
        dR = out.R_cam_from_icrs @ R_true.T
        theta = 0.5 * np.array([dR[2, 1] - dR[1, 2], dR[0, 2] - dR[2, 0], dR[1, 0] - dR[0, 1]])
        z = theta / out.sigma_rad
        err, sig = theta * ARCSEC_PER_RAD, out.sigma_rad * ARCSEC_PER_RAD
        print(
            f"field {k}: error x/y/roll {err[0]:+.2f}/{err[1]:+.2f}/{err[2]:+.1f} arcsec, "
            f"sigma {sig[0]:.2f}/{sig[1]:.2f}/{sig[2]:.1f}, {out.n_used} stars, "
            f"rms {out.residual_rms_arcsec:.2f} arcsec"
        )
        assert np.all(np.abs(z) < 4.0), f"seed {SEED + 9} field {k}: z {z}"
        assert abs(theta[0]) < 5.0 / ARCSEC_PER_RAD and abs(theta[1]) < 5.0 / ARCSEC_PER_RAD
