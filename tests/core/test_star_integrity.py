"""Star attitude that cannot be quietly wrong (issue 18): a wrong focal length is fitted or
refused, planted mismatches are refused, a wide lens's distortion is used end to end, and the
reported sigma bounds the error against an independent solver (cedar-solve) and a truth."""

from __future__ import annotations

import json
import math
import os
from dataclasses import dataclass, replace
from pathlib import Path
from typing import Any

import numpy as np
import pytest

from horizon_nav.core.camera import CameraModel, Distortion
from horizon_nav.core.stars import (
    ARCSEC_PER_RAD,
    FocalFitOptions,
    StarAttitude,
    StarAttitudeFailed,
    StarDatabase,
    StarFailure,
    fit_attitude_and_focal,
    load_star_database,
    solve_star_attitude,
    with_focal_scale,
)

SEED = 20261217
# cedar-solve's own boresight uncertainty (its RMSE is 5-8 arcsec over 15-26 stars) and the
# effects neither solver models alike (its distortion term, catalogue epochs): a few arcsec.
REFERENCE_ARCSEC = 5.0
FOCAL_ERRORS = (0.02, -0.02, 0.05, -0.05, 0.10, -0.10)


def _unit(ra_rad: float, dec_rad: float) -> np.ndarray:
    c = math.cos(dec_rad)
    return np.array([c * math.cos(ra_rad), c * math.sin(ra_rad), math.sin(dec_rad)])


def _separation_arcsec(a: np.ndarray, b: np.ndarray) -> float:
    return math.atan2(float(np.linalg.norm(np.cross(a, b))), float(a @ b)) * ARCSEC_PER_RAD


def _rotation_error(R_est: np.ndarray, R_true: np.ndarray) -> np.ndarray:
    dR = R_est @ R_true.T
    return 0.5 * np.array([dR[2, 1] - dR[1, 2], dR[0, 2] - dR[2, 0], dR[1, 0] - dR[0, 1]])


# --------------------------------------------------------------------------------------------
# The attitude + focal-length fit on its own: synthetic matched stars, Monte Carlo


def _synthetic_stars(
    rng: np.random.Generator, camera: CameraModel, n: int
) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """n stars spread over the image at a random attitude: (true pixels, ICRS unit vectors,
    R_cam_from_icrs)."""
    from scipy.spatial.transform import Rotation

    uv = rng.uniform([20.0, 20.0], [camera.width_px - 20.0, camera.height_px - 20.0], (n, 2))
    R = Rotation.random(random_state=int(rng.integers(1 << 31))).as_matrix()
    v_icrs = camera.unproject(uv) @ R  # rows: R.T @ ray
    return uv, v_icrs, R


def test_focal_fit_recovers_scale_and_its_covariance_is_honest() -> None:
    """Monte Carlo: a camera 3 % off; the fitted scale is the truth, and the attitude error's
    NEES (3 dof) averages 3 within the chi-square bounds of the mean."""
    from scipy.stats import chi2

    rng = np.random.default_rng(SEED)
    true = replace(
        CameraModel.from_fov(width_px=1024, height_px=768, hfov_rad=math.radians(20.0)),
        distortion=Distortion(k1=-0.47),
    )
    calibrated = with_focal_scale(true, 1.03)
    sigma_px = 0.3
    nees, scale_z = [], []
    trials = 60
    for _ in range(trials):
        uv, v_icrs, R = _synthetic_stars(rng, true, 25)
        noisy = uv + rng.normal(0.0, sigma_px, uv.shape)
        fit = fit_attitude_and_focal(
            noisy, v_icrs, np.full(len(uv), sigma_px), calibrated, start_scale=1.0 / 1.03 * 1.004
        )
        assert not isinstance(fit, str), f"seed {SEED}: {fit}"
        assert fit.scale_fitted and fit.solution.n_inliers == len(uv)
        th = _rotation_error(fit.solution.R_cam_from_icrs, R)
        nees.append(float(th @ np.linalg.solve(fit.solution.covariance_rad2, th)))
        scale_z.append((fit.scale * 1.03 - 1.0) / fit.scale_sigma)
    lo, hi = chi2.ppf([0.001, 0.999], 3 * trials) / trials
    print(f"mean NEES {np.mean(nees):.2f} (bounds {lo:.2f}..{hi:.2f}), scale z rms "
          f"{np.sqrt(np.mean(np.square(scale_z))):.2f}")  # fmt: skip
    assert lo <= np.mean(nees) <= hi, f"seed {SEED}"
    assert 0.6 < np.sqrt(np.mean(np.square(scale_z))) < 1.5, f"seed {SEED}"


def test_focal_fit_holds_the_calibration_when_stars_cannot_measure_it() -> None:
    """Five stars near the centre do not determine the focal length: it is held at 1."""
    rng = np.random.default_rng(SEED + 1)
    cam = CameraModel.from_fov(width_px=1024, height_px=768, hfov_rad=math.radians(11.4))
    uv = rng.uniform([490.0, 360.0], [530.0, 400.0], (5, 2))
    v_icrs = cam.unproject(uv)  # identity attitude
    fit = fit_attitude_and_focal(uv, v_icrs, np.full(5, 0.2), cam, start_scale=1.01)
    assert not isinstance(fit, str)
    assert not fit.scale_fitted and fit.scale == 1.0 and fit.scale_sigma == 0.0
    narrow = fit_attitude_and_focal(
        uv, v_icrs, np.full(5, 0.2), cam, options=FocalFitOptions(focal_min_stars=3)
    )
    assert not isinstance(narrow, str)
    assert not narrow.scale_fitted  # determined worse than 0.5 %: held
    assert narrow.scale_sigma_free > 0.005


# --------------------------------------------------------------------------------------------
# Real sky frames (ESA / G. Pettersson) against cedar-solve 0.5.1


@pytest.fixture(scope="module")
def sky(tetra3_sky_dir: Path) -> dict[str, tuple[np.ndarray, dict[str, Any]]]:
    import cv2

    reference = json.loads((tetra3_sky_dir / "cedar_solve_0.5.1_solutions.json").read_text())
    out = {}
    for name, ref in sorted(reference.items()):
        img = cv2.imread(os.fspath(tetra3_sky_dir / name), cv2.IMREAD_UNCHANGED)
        assert img is not None and img.shape == (768, 1024), name
        out[name] = (img, ref)
    assert len(out) == 8
    return out


@pytest.fixture(scope="module")
def true_camera(sky: dict[str, tuple[np.ndarray, dict[str, Any]]]) -> CameraModel:
    """The frames' camera at cedar-solve's median field of view (the reference's focal)."""
    hfov = math.radians(float(np.median([ref["FOV"] for _, ref in sky.values()])))
    return CameraModel.from_fov(width_px=1024, height_px=768, hfov_rad=hfov)


def _check_against_cedar(out: StarAttitude, ref: dict[str, Any], label: str) -> float:
    """Boresight error vs cedar-solve must be within 3 x sigma + the reference's few arcsec."""
    sep = _separation_arcsec(
        _unit(out.boresight_ra_rad, out.boresight_dec_rad),
        _unit(math.radians(ref["RA"]), math.radians(ref["Dec"])),
    )
    sig = out.sigma_rad * ARCSEC_PER_RAD
    bound = 3.0 * math.hypot(sig[0], sig[1]) + REFERENCE_ARCSEC
    assert sep <= bound, f"{label}: {sep:.1f} arcsec from cedar-solve, bound {bound:.1f}"
    d_roll = (math.degrees(out.roll_rad) + ref["Roll"] + 180.0) % 360.0 - 180.0
    assert abs(d_roll) * 3600.0 <= 3.0 * sig[2] + 60.0, f"{label}: roll {d_roll * 3600:.0f}"
    return sep


@pytest.mark.slow
@pytest.mark.parametrize("focal_error", FOCAL_ERRORS)
def test_real_frames_with_a_wrong_focal_length_solve_right_or_fail(
    focal_error: float,
    sky: dict[str, tuple[np.ndarray, dict[str, Any]]],
    true_camera: CameraModel,
    star_cache_dir: Path,
) -> None:
    """The camera file's focal length off by 2, 5, 10 %: every success agrees with
    cedar-solve within its own bound and reports the focal length it found; none is wrong."""
    camera = with_focal_scale(true_camera, 1.0 + focal_error)
    db = load_star_database(camera, star_cache_dir)
    ok = 0
    for name, (img, ref) in sky.items():
        out = solve_star_attitude(img, camera, db)
        label = f"{name} focal {focal_error:+.0%}"
        if isinstance(out, StarAttitudeFailed):
            print(f"{label}: failed ({out.failure.value}): {out.reason}")
            continue
        ok += 1
        sep = _check_against_cedar(out, ref, label)
        d = out.diagnostics
        print(f"{label}: {sep:.1f} arcsec, {out.n_used}/{out.n_matched} stars, "
              f"fov {math.degrees(d.fov_rad):.4f} (calibrated "
              f"{math.degrees(d.fov_calibrated_rad):.4f}) deg")  # fmt: skip
        assert d.focal_fitted, label
        assert abs(d.focal_scale * (1.0 + focal_error) - 1.0) < 0.002, label
        assert abs(math.degrees(out.fov_rad) - ref["FOV"]) < 0.02, label
        assert out.n_used >= 0.75 * out.n_matched and out.n_used >= 20, label
        assert d.chi2_probability >= 1e-6
    # Today all eight but one (a database-dependent no_match of one frame at -10 %) solve.
    assert ok >= 6, f"only {ok} of 8 frames solved at focal error {focal_error:+.0%}"


@pytest.mark.slow
def test_planted_bright_fake_stars_do_not_make_a_wrong_success(
    sky: dict[str, tuple[np.ndarray, dict[str, Any]]],
    true_camera: CameraModel,
    star_cache_dir: Path,
) -> None:
    db = load_star_database(true_camera, star_cache_dir)
    rng = np.random.default_rng(SEED + 2)
    yy, xx = np.mgrid[0:768, 0:1024]
    for name in sorted(sky)[:4]:
        img, ref = sky[name]
        fake = img.astype(np.float64)
        for u, v in rng.uniform([30.0, 30.0], [994.0, 738.0], (8, 2)):
            fake += 20_000.0 * np.exp(-((xx - u) ** 2 + (yy - v) ** 2) / (2 * 1.5**2))
        out = solve_star_attitude(np.clip(fake, 0, 65535).astype(np.uint16), true_camera, db)
        if isinstance(out, StarAttitude):
            _check_against_cedar(out, ref, f"{name} with 8 fakes (seed {SEED + 2})")
        else:
            print(f"{name} with fakes: failed: {out.reason}")


@dataclass
class _Claimed:
    """Stands in for a tetra3rs SolveResult with another identification."""

    matched_centroids: np.ndarray
    matched_catalog_ids: np.ndarray
    rotation_matrix_icrs_to_camera: np.ndarray
    fov_deg: float
    probability: float
    rmse_arcsec: float
    parity_flip: bool = False
    status: str = "match_found"

    def __bool__(self) -> bool:
        return True


class _ClaimingSolver:
    """A pattern solver that claims a fixed identification, whatever the centroids."""

    def __init__(self, real: Any, claim: _Claimed) -> None:
        self.real, self.claim = real, claim

    def solve_from_centroids(self, pts: np.ndarray, **kwargs: Any) -> _Claimed:
        return self.claim

    def get_star_by_id(self, i: int) -> Any:
        return self.real.get_star_by_id(i)


def _claim(db: StarDatabase, result: Any, ids: np.ndarray | None = None) -> StarDatabase:
    claim = _Claimed(
        matched_centroids=np.asarray(result.matched_centroids),
        matched_catalog_ids=np.asarray(result.matched_catalog_ids if ids is None else ids),
        rotation_matrix_icrs_to_camera=np.asarray(result.rotation_matrix_icrs_to_camera),
        fov_deg=float(result.fov_deg),
        probability=float(result.probability),
        rmse_arcsec=float(result.rmse_arcsec),
    )
    return replace(db, solver=_ClaimingSolver(db.solver, claim))


def _real_result(img: np.ndarray, camera: CameraModel, db: StarDatabase) -> Any:
    """The library's own result for a frame, called as `identify_stars` calls it."""
    import tetra3rs

    from horizon_nav.core.stars import find_centroids

    c = find_centroids(img)
    order = np.argsort(-c.flux_dn, kind="stable")[:60]
    xy = camera.pixel_to_normalized(c.uv_px[order])
    pts = np.column_stack((camera.fx_px * xy, c.flux_dn[order]))
    t3 = tetra3rs.CameraModel(camera.fx_px, 1024, 768, crpix=[0.0, 0.0], parity_flip=False)
    res = db.solver.solve_from_centroids(
        pts, camera_model=t3, solve_timeout_ms=None, pattern_checking_stars=24
    )
    assert res, "the reference frame must identify"
    return res


@pytest.mark.slow
def test_a_frame_claimed_to_be_another_pointing_fails(
    sky: dict[str, tuple[np.ndarray, dict[str, Any]]],
    true_camera: CameraModel,
    star_cache_dir: Path,
) -> None:
    """The identification of one frame claimed for another frame's stars must fail."""
    db = load_star_database(with_focal_scale(true_camera, 1.02), star_cache_dir)
    cam = with_focal_scale(true_camera, 1.02)
    names = sorted(sky)
    for a, b in [(names[1], names[2]), (names[3], names[5]), (names[6], names[7])]:
        claimed = _claim(db, _real_result(sky[b][0], cam, db))
        out = solve_star_attitude(sky[a][0], cam, claimed)
        assert isinstance(out, StarAttitudeFailed), f"{a} accepted {b}'s identification"
        assert out.failure in (StarFailure.BAD_FIT, StarFailure.CAMERA_MODEL)
        print(f"{a} claimed as {b}: {out.reason}")


@pytest.mark.slow
def test_a_partly_wrong_identification_fails_or_drops_the_wrong_stars(
    sky: dict[str, tuple[np.ndarray, dict[str, Any]]],
    true_camera: CameraModel,
    star_cache_dir: Path,
) -> None:
    """40 % of the catalogue ids shuffled: refused. 10 % shuffled: the wrong ones are dropped
    and the answer is right, or it is refused."""
    db = load_star_database(true_camera, star_cache_dir)
    rng = np.random.default_rng(SEED + 3)
    name = sorted(sky)[2]
    img, ref = sky[name]
    real = _real_result(img, true_camera, db)
    ids = np.asarray(real.matched_catalog_ids)
    for fraction in (0.4, 0.1):
        k = max(2, round(fraction * ids.size))
        pick = rng.choice(ids.size, k, replace=False)
        wrong = ids.copy()
        wrong[pick] = ids[np.roll(pick, 1)]
        out = solve_star_attitude(img, true_camera, _claim(db, real, wrong))
        label = f"{name}: {k} of {ids.size} ids shuffled (seed {SEED + 3})"
        if fraction > 0.25:
            assert isinstance(out, StarAttitudeFailed), label
            assert out.failure is StarFailure.BAD_FIT, out.reason
            print(f"{label}: {out.reason}")
        elif isinstance(out, StarAttitude):
            _check_against_cedar(out, ref, label)
            assert out.n_used <= ids.size - k, label
            assert not np.any(out.fit.inlier[pick]), label


# --------------------------------------------------------------------------------------------
# A wide lens with strong distortion (k1 = -0.47 over 20 deg), rendered Hipparcos fields


@pytest.mark.slow
def test_wide_lens_distortion_is_used_end_to_end(star_cache_dir: Path) -> None:
    """Rendered through a 20 deg lens with k1 = -0.47: the camera with its k1 solves to the
    truth within 3 sigma, also with the focal length 2, 5 and 10 % off (the scale is fitted
    through the undistortion); the same camera without its k1 never gives a wrong success."""
    from horizon_nav.sim.render_stars import R_cam_from_icrs_pointing, render_star_field
    from horizon_nav.sim.star_catalog import load_hipparcos

    catalog = load_hipparcos(star_cache_dir)
    true = replace(
        CameraModel.from_fov(
            width_px=1024, height_px=768, hfov_rad=math.radians(20.0),
            distortion=Distortion(k1=-0.47),
        ),
        cx_px=515.2, cy_px=380.9,
    )  # fmt: skip
    t_ns = 1_735_689_600_000_000_000  # 2025-01-01: the database's proper-motion epoch
    rng = np.random.default_rng(SEED + 4)
    fields = []
    for _ in range(2):
        ra, dec = rng.uniform(0.0, 2 * math.pi), math.asin(rng.uniform(-0.9, 0.9))
        R = R_cam_from_icrs_pointing(ra, dec, rng.uniform(0.0, 2 * math.pi))
        fields.append((R, render_star_field(catalog, true, R, t_ns=t_ns, rng=rng).image))
    for scale in (1.0, 1.02, 0.95, 1.10):
        cam = with_focal_scale(true, scale)
        db = load_star_database(cam, star_cache_dir)
        for k, (R, img) in enumerate(fields):
            out = solve_star_attitude(img, cam, db)
            label = f"seed {SEED + 4} field {k} focal x{scale}"
            assert isinstance(out, StarAttitude), f"{label}: {out}"
            z = _rotation_error(out.R_cam_from_icrs, R) / out.sigma_rad
            assert np.all(np.abs(z) < 3.0), f"{label}: z {z}"
            assert out.diagnostics.focal_fitted
            assert abs(out.diagnostics.focal_scale * scale - 1.0) < 0.002, label
    flat = true.with_distortion(Distortion())
    db = load_star_database(flat, star_cache_dir)
    for k, (R, img) in enumerate(fields):
        out = solve_star_attitude(img, flat, db)
        if isinstance(out, StarAttitude):
            z = _rotation_error(out.R_cam_from_icrs, R) / out.sigma_rad
            assert np.all(np.abs(z) < 3.0), f"seed {SEED + 4} field {k} without k1: z {z}"
        else:
            print(f"field {k} without k1: {out.failure.value}: {out.reason}")
