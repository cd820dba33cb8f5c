"""Tests for horizon_nav.core.camera against OpenCV and analytic truths.

Random cases use numpy.random.default_rng(seed); every assertion message carries the seed.
"""

from __future__ import annotations

import json
import math
from dataclasses import replace
from pathlib import Path

import cv2
import numpy as np
import pytest

from horizon_nav.core.camera import (
    CALIBRATION_FORMAT,
    CALIBRATION_VERSION,
    CameraModel,
    CameraModelError,
    Distortion,
    paper_camera,
    raspberry_pi_hq_12mm5,
)

SEEDS = [0, 1, 2, 3, 4]
ZERO3 = np.zeros(3)
STRICT_CRITERIA = (cv2.TERM_CRITERIA_COUNT + cv2.TERM_CRITERIA_EPS, 1000, 1e-15)


def random_distortion(rng: np.random.Generator) -> Distortion:
    return Distortion(
        k1=rng.uniform(-0.4, 0.4),
        k2=rng.uniform(-0.2, 0.2),
        p1=rng.uniform(-2e-3, 2e-3),
        p2=rng.uniform(-2e-3, 2e-3),
        k3=rng.uniform(-0.1, 0.1),
    )


def random_camera(rng: np.random.Generator, *, skew_px: float = 0.0) -> CameraModel:
    """1280 x 960 camera whose image stays within |x|, |y| < 0.35 (normalised)."""
    fx = rng.uniform(1900.0, 3000.0)
    return CameraModel(
        width_px=1280,
        height_px=960,
        fx_px=fx,
        fy_px=fx * rng.uniform(0.97, 1.03),
        cx_px=639.5 + rng.uniform(-20.0, 20.0),
        cy_px=479.5 + rng.uniform(-20.0, 20.0),
        skew_px=skew_px,
        distortion=random_distortion(rng),
    )


def random_points_cam(rng: np.random.Generator, n: int = 500) -> np.ndarray:
    """(n, 3) points in front of the camera, normalised coordinates within +-0.35."""
    xy = rng.uniform(-0.35, 0.35, size=(n, 2))
    z = rng.uniform(0.5, 5000.0, size=n)
    return np.column_stack((xy * z[:, None], z))


def random_pixels(rng: np.random.Generator, cam: CameraModel, n: int = 500) -> np.ndarray:
    lo = [-0.5, -0.5]
    hi = [cam.width_px - 0.5, cam.height_px - 0.5]
    return rng.uniform(lo, hi, size=(n, 2))


def opencv_project(cam: CameraModel, points_cam: np.ndarray) -> np.ndarray:
    uv, _ = cv2.projectPoints(points_cam, ZERO3, ZERO3, cam.K, cam.dist_coeffs)
    return np.asarray(uv, dtype=np.float64).reshape(-1, 2)


def brown_conrady(xy: np.ndarray, d: Distortion) -> np.ndarray:
    """Independent, term-by-term statement of OpenCV's 5-term model."""
    x, y = xy[:, 0], xy[:, 1]
    r2 = x**2 + y**2
    radial = 1 + d.k1 * r2 + d.k2 * r2**2 + d.k3 * r2**3
    xd = x * radial + 2 * d.p1 * x * y + d.p2 * (r2 + 2 * x**2)
    yd = y * radial + d.p1 * (r2 + 2 * y**2) + 2 * d.p2 * x * y
    return np.column_stack((xd, yd))


# ---- OpenCV agreement ----------------------------------------------------------------------


@pytest.mark.parametrize("seed", SEEDS)
def test_opencv_project_points_ignores_skew(seed: int) -> None:
    """Premise of the OpenCV comparisons: cv2.projectPoints drops K[0, 1]."""
    rng = np.random.default_rng(seed)
    cam = random_camera(rng)
    pts = random_points_cam(rng, 50)
    K_skew = cam.K
    K_skew[0, 1] = 25.0
    uv_skew, _ = cv2.projectPoints(pts, ZERO3, ZERO3, K_skew, cam.dist_coeffs)
    np.testing.assert_array_equal(
        np.asarray(uv_skew).reshape(-1, 2),
        opencv_project(cam, pts),
        err_msg=f"seed={seed}: cv2.projectPoints now uses skew; compare skew against it directly",
    )


@pytest.mark.parametrize("seed", SEEDS)
def test_project_matches_opencv(seed: int) -> None:
    rng = np.random.default_rng(seed)
    cam = random_camera(rng)
    pts = random_points_cam(rng)
    np.testing.assert_allclose(
        cam.project(pts), opencv_project(cam, pts), rtol=0, atol=1e-9, err_msg=f"seed={seed}"
    )


@pytest.mark.parametrize("seed", SEEDS)
def test_pixel_to_normalized_matches_opencv_undistort_points(seed: int) -> None:
    rng = np.random.default_rng(seed)
    cam = random_camera(rng)
    uv = random_pixels(rng, cam)
    expected = cv2.undistortPoints(
        uv.reshape(-1, 1, 2), cam.K, cam.dist_coeffs, criteria=STRICT_CRITERIA
    )
    np.testing.assert_allclose(
        cam.pixel_to_normalized(uv),
        np.asarray(expected).reshape(-1, 2),
        rtol=0,
        atol=1e-12,
        err_msg=f"seed={seed}",
    )


def test_newton_beats_opencv_default_fixed_point_in_strong_distortion() -> None:
    """OpenCV's default 5 fixed-point steps leave a corner error; Newton must not."""
    cam = paper_camera().with_distortion(Distortion(k1=-0.5, k2=0.3))
    corner = np.array([[0.0, 0.0], [1023.0, 1023.0]])
    xy = cam.pixel_to_normalized(corner)
    np.testing.assert_allclose(cam.normalized_to_pixel(xy), corner, rtol=0, atol=1e-9)
    xy_cv = np.asarray(cv2.undistortPoints(corner.reshape(-1, 1, 2), cam.K, cam.dist_coeffs))
    err_cv_px = np.abs(cam.normalized_to_pixel(xy_cv.reshape(-1, 2)) - corner).max()
    assert err_cv_px > 1e-3  # the comparison above is not vacuous


# ---- skew (OpenCV cannot check it) ----------------------------------------------------------


@pytest.mark.parametrize("seed", SEEDS)
def test_skew_projection_analytic(seed: int) -> None:
    rng = np.random.default_rng(seed)
    skew_px = rng.uniform(-30.0, 30.0)
    cam = random_camera(rng, skew_px=skew_px)
    pts = random_points_cam(rng)
    xd = brown_conrady(pts[:, :2] / pts[:, 2:], cam.distortion)
    expected = np.column_stack(
        (
            cam.fx_px * xd[:, 0] + skew_px * xd[:, 1] + cam.cx_px,
            cam.fy_px * xd[:, 1] + cam.cy_px,
        )
    )
    np.testing.assert_allclose(cam.project(pts), expected, rtol=0, atol=1e-9, err_msg=f"{seed=}")
    # K carries the skew and maps distorted normalised coordinates to pixels.
    hom = np.column_stack((xd, np.ones(len(xd)))) @ cam.K.T
    np.testing.assert_allclose(hom[:, :2], expected, rtol=0, atol=1e-9, err_msg=f"{seed=}")
    assert cam.K[0, 1] == skew_px, f"{seed=}"
    # The skew moves u by skew * yd relative to the unskewed camera, v not at all.
    diff = cam.project(pts) - replace(cam, skew_px=0.0).project(pts)
    np.testing.assert_allclose(
        diff[:, 0], skew_px * xd[:, 1], rtol=0, atol=1e-9, err_msg=f"{seed=}"
    )
    np.testing.assert_allclose(diff[:, 1], 0.0, rtol=0, atol=1e-9, err_msg=f"{seed=}")
    # And the inverse honours it too.
    np.testing.assert_allclose(
        cam.pixel_to_normalized(cam.project(pts)),
        pts[:, :2] / pts[:, 2:],
        rtol=0,
        atol=1e-13,
        err_msg=f"{seed=}",
    )


# ---- round trips -----------------------------------------------------------------------------


@pytest.mark.parametrize("seed", SEEDS)
def test_unproject_project_round_trip(seed: int) -> None:
    rng = np.random.default_rng(seed)
    cam = random_camera(rng, skew_px=rng.uniform(-10.0, 10.0))
    uv = random_pixels(rng, cam, 2000)
    rays = cam.unproject(uv)
    np.testing.assert_allclose(
        np.linalg.norm(rays, axis=1), 1.0, rtol=0, atol=1e-15, err_msg=f"seed={seed}"
    )
    assert np.all(rays[:, 2] > 0), f"seed={seed}"
    np.testing.assert_allclose(cam.project(rays), uv, rtol=0, atol=1e-9, err_msg=f"seed={seed}")


@pytest.mark.parametrize("seed", SEEDS)
def test_project_unproject_round_trip(seed: int) -> None:
    rng = np.random.default_rng(seed)
    cam = random_camera(rng, skew_px=rng.uniform(-10.0, 10.0))
    pts = random_points_cam(rng, 2000)
    rays = cam.unproject(cam.project(pts))
    expected = pts / np.linalg.norm(pts, axis=1, keepdims=True)
    # 1e-9 px at fx >= 1900 px is about 5e-13 rad.
    np.testing.assert_allclose(rays, expected, rtol=0, atol=5e-13, err_msg=f"seed={seed}")


@pytest.mark.parametrize("seed", SEEDS)
def test_distort_undistort_round_trip(seed: int) -> None:
    rng = np.random.default_rng(seed)
    cam = random_camera(rng)
    xy = rng.uniform(-0.35, 0.35, size=(2000, 2))
    xd = cam.distort(xy)
    np.testing.assert_allclose(
        xd, brown_conrady(xy, cam.distortion), rtol=0, atol=1e-15, err_msg=f"seed={seed}"
    )
    back_px = (cam.undistort(xd) - xy) * cam.fx_px
    np.testing.assert_allclose(back_px, 0.0, rtol=0, atol=1e-9, err_msg=f"seed={seed}")
    xd2 = rng.uniform(-0.3, 0.3, size=(2000, 2))
    again_px = (cam.distort(cam.undistort(xd2)) - xd2) * cam.fx_px
    np.testing.assert_allclose(again_px, 0.0, rtol=0, atol=1e-9, err_msg=f"seed={seed}")


@pytest.mark.parametrize("seed", SEEDS)
def test_jacobian_matches_central_differences(seed: int) -> None:
    rng = np.random.default_rng(seed)
    d = random_distortion(rng)
    xy = rng.uniform(-0.35, 0.35, size=(200, 2))
    h = 1e-6
    fd = np.empty((200, 2, 2))
    for j in range(2):
        e = np.zeros(2)
        e[j] = h
        fd[:, :, j] = (d.distort(xy + e) - d.distort(xy - e)) / (2 * h)
    np.testing.assert_allclose(d.jacobian(xy), fd, rtol=0, atol=1e-8, err_msg=f"seed={seed}")


def test_leading_shape_is_kept_and_nan_passes_through() -> None:
    cam = paper_camera().with_distortion(Distortion(k1=-0.2, p1=1e-3))
    uv = np.array([[[10.0, 20.0], [np.nan, 5.0]], [[500.0, 600.0], [1000.0, 3.0]]])
    rays = cam.unproject(uv)
    assert rays.shape == (2, 2, 3)
    assert np.all(np.isnan(rays[0, 1]))
    assert np.all(np.isfinite(rays[[0, 1, 1], [0, 0, 1]]))
    np.testing.assert_allclose(cam.project(rays)[1], uv[1], rtol=0, atol=1e-9)


def test_zero_distortion_is_identity() -> None:
    d = Distortion()
    assert d.is_zero
    assert not Distortion(p2=1e-9).is_zero
    xy = np.array([[0.1, -0.2], [0.3, 0.4]])
    np.testing.assert_array_equal(d.distort(xy), xy)
    np.testing.assert_array_equal(d.undistort(xy), xy)
    np.testing.assert_array_equal(
        Distortion(k1=1, k2=2, p1=3, p2=4, k3=5).as_opencv(), [1, 2, 3, 4, 5]
    )


# ---- projection masks -------------------------------------------------------------------------


def test_points_behind_camera_are_nan_and_masked() -> None:
    cam = paper_camera()
    pts = np.array([[0.0, 0.0, 1.0], [0.0, 0.0, 0.0], [0.1, 0.1, -1.0], [1.0, 0.0, 1.0]])
    uv, mask = cam.project_with_mask(pts)
    np.testing.assert_allclose(uv[0], [511.5, 511.5], rtol=0, atol=1e-12)
    assert np.all(np.isnan(uv[1:3]))
    assert np.all(np.isfinite(uv[3]))
    assert mask.tolist() == [True, False, False, False]  # the last is 45 deg off axis


def test_in_image_edges_follow_pixel_centre_convention() -> None:
    cam = CameraModel(width_px=10, height_px=5, fx_px=10.0, fy_px=10.0, cx_px=4.5, cy_px=2.0)
    uv = np.array([[-0.5, -0.5], [9.5, 4.5], [-0.51, 0.0], [9.51, 0.0], [0.0, 4.51], [np.nan, 1]])
    assert cam.in_image(uv).tolist() == [True, True, False, False, False, False]
    assert cam.in_image([[0.0, 0.0], [1.0, 1.0]], margin_px=1.0).tolist() == [False, True]


def test_mask_rejects_points_folded_back_by_distortion() -> None:
    """k1 < 0: a point far off axis lands back inside the image but is not really seen."""
    cam = paper_camera().with_distortion(Distortion(k1=-0.5))
    far = np.array([[1.3, 0.0, 1.0]])  # 52 deg off axis, past the fold at r = sqrt(2/3)
    uv, mask = cam.project_with_mask(far)
    assert cam.in_image(uv)[0]
    assert not mask[0]


# ---- constructors and presets -----------------------------------------------------------------


@pytest.mark.parametrize(("width_px", "height_px"), [(1024, 1024), (4056, 3040), (640, 480)])
@pytest.mark.parametrize("hfov_deg", [5.0, 30.0, 90.0, 150.0])
def test_from_fov(width_px: int, height_px: int, hfov_deg: float) -> None:
    hfov = math.radians(hfov_deg)
    cam = CameraModel.from_fov(width_px=width_px, height_px=height_px, hfov_rad=hfov)
    assert cam.fx_px == cam.fy_px
    assert cam.skew_px == 0.0
    assert (cam.cx_px, cam.cy_px) == ((width_px - 1) / 2, (height_px - 1) / 2)
    assert cam.hfov_rad == pytest.approx(hfov, abs=1e-14)
    expected_v = 2 * math.atan(math.tan(hfov / 2) * height_px / width_px)
    assert cam.vfov_rad == pytest.approx(expected_v, abs=1e-14)
    # Independent: angle between the rays through the left and right image edges.
    left, right = cam.unproject([[-0.5, cam.cy_px], [width_px - 0.5, cam.cy_px]])
    assert math.acos(float(left @ right)) == pytest.approx(hfov, abs=1e-12)


def test_paper_camera() -> None:
    cam = paper_camera()
    assert (cam.width_px, cam.height_px) == (1024, 1024)
    assert math.degrees(cam.hfov_rad) == pytest.approx(30.0, abs=1e-12)
    assert cam.fx_px == pytest.approx(512 / math.tan(math.radians(15.0)), rel=1e-15)
    assert cam.distortion.is_zero


def test_raspberry_pi_hq_from_focal_length() -> None:
    cam = raspberry_pi_hq_12mm5()
    assert (cam.width_px, cam.height_px) == (4056, 3040)
    assert cam.fx_px == pytest.approx(12.5e-3 / 1.55e-6, rel=1e-15)
    assert cam.fy_px == cam.fx_px
    assert (cam.cx_px, cam.cy_px) == (2027.5, 1519.5)
    # Sensor 6.287 mm x 4.712 mm behind 12.5 mm: about 28.2 deg x 21.3 deg.
    assert cam.hfov_rad == pytest.approx(2 * math.atan(4056 * 1.55e-6 / 2 / 12.5e-3), rel=1e-12)
    assert cam.vfov_rad == pytest.approx(2 * math.atan(3040 * 1.55e-6 / 2 / 12.5e-3), rel=1e-12)
    same = CameraModel.from_focal_length(
        focal_length_m=12.5e-3, pixel_pitch_m=1.55e-6, width_px=4056, height_px=3040
    )
    assert same == cam
    rect = CameraModel.from_focal_length(
        focal_length_m=0.01, pixel_pitch_m=2e-6, pixel_pitch_y_m=4e-6, width_px=10, height_px=10
    )
    assert (rect.fx_px, rect.fy_px) == pytest.approx((5000.0, 2500.0))


def test_scaled_matches_cv2_resize() -> None:
    """Bin 2x2 with cv2.resize(INTER_AREA); a blob's centroid must land where scaled() says."""
    cam = CameraModel(width_px=64, height_px=48, fx_px=100.0, fy_px=90.0, cx_px=30.2, cy_px=25.7)
    half = cam.scaled(0.5)
    assert (half.width_px, half.height_px) == (32, 24)
    u0, v0 = 20.3, 17.8
    uu, vv = np.meshgrid(np.arange(64.0), np.arange(48.0))
    img = np.exp(-((uu - u0) ** 2 + (vv - v0) ** 2) / (2 * 2.0**2))
    small = np.asarray(cv2.resize(img, (32, 24), interpolation=cv2.INTER_AREA))
    su, sv = np.meshgrid(np.arange(32.0), np.arange(24.0))
    centroid = np.array([(small * su).sum(), (small * sv).sum()]) / small.sum()
    full_centroid = np.array([(img * uu).sum(), (img * vv).sum()]) / img.sum()
    np.testing.assert_allclose(full_centroid, [u0, v0], rtol=0, atol=1e-9)
    # The same direction through both models lands on the blob in both images.
    ray = cam.unproject([[u0, v0]])
    np.testing.assert_allclose(half.project(ray)[0], centroid, rtol=0, atol=1e-6)
    np.testing.assert_allclose(half.project(ray)[0], (np.array([u0, v0]) + 0.5) / 2 - 0.5)
    assert half.hfov_rad == pytest.approx(cam.hfov_rad, abs=1e-15)


def test_resized_keeps_rays_and_distortion() -> None:
    cam = raspberry_pi_hq_12mm5().with_distortion(Distortion(k1=-0.1, p2=1e-4))
    cam = replace(cam, skew_px=3.0)
    small = cam.resized(width_px=1332, height_px=990)
    pts = random_points_cam(np.random.default_rng(7), 100) * [0.4, 0.4, 1.0]
    sx, sy = 1332 / 4056, 990 / 3040
    expected = (cam.project(pts) + 0.5) * [sx, sy] - 0.5
    np.testing.assert_allclose(small.project(pts), expected, rtol=0, atol=1e-9)
    assert small.distortion == cam.distortion
    assert cam.scaled(1.0) == cam


def test_with_distortion_and_dist_coeffs() -> None:
    d = Distortion(k1=0.1, k2=-0.01, p1=1e-4, p2=2e-4, k3=1e-3)
    cam = paper_camera().with_distortion(d)
    assert cam.distortion == d
    np.testing.assert_array_equal(cam.dist_coeffs, [0.1, -0.01, 1e-4, 2e-4, 1e-3])
    assert paper_camera().distortion.is_zero  # the original is untouched (frozen)
    with pytest.raises(AttributeError):
        cam.fx_px = 1.0  # type: ignore[misc]


# ---- files --------------------------------------------------------------------------------------


def sample_camera() -> CameraModel:
    return CameraModel(
        width_px=2028,
        height_px=1520,
        fx_px=4032.1234567890123,
        fy_px=4030.987654321,
        cx_px=1013.25,
        cy_px=761.125,
        skew_px=0.75,
        distortion=Distortion(k1=-0.123456789, k2=0.0456, p1=1.5e-4, p2=-2.5e-4, k3=-0.001),
    )


def test_save_load_round_trip(tmp_path: Path) -> None:
    cam = sample_camera()
    path = tmp_path / "cam.json"
    cam.save(path)
    data = json.loads(path.read_text())
    assert data["format"] == CALIBRATION_FORMAT == "horizon-nav-camera"
    assert data["version"] == CALIBRATION_VERSION == 1
    assert data["distortion"] == {"k1": -0.123456789, "k2": 0.0456, "p1": 1.5e-4, "p2": -2.5e-4,
                                  "k3": -0.001}  # fmt: skip
    assert CameraModel.load(path) == cam  # floats survive JSON exactly
    assert CameraModel.load(str(path)) == cam
    assert CameraModel.from_dict(cam.to_dict()) == cam


def test_from_dict_defaults_optional_fields() -> None:
    data = paper_camera().to_dict()
    del data["skew_px"], data["distortion"]
    assert CameraModel.from_dict(data) == paper_camera()


def write_opencv_calibration(path: Path, cam: CameraModel, dist: np.ndarray) -> None:
    """As OpenCV's calibration sample writes it (extra keys included)."""
    fs = cv2.FileStorage(str(path), cv2.FILE_STORAGE_WRITE)
    fs.write("calibration_time", "Sat 14 Dec 2024 16:48:00")
    fs.write("nframes", 25)
    fs.write("image_width", cam.width_px)
    fs.write("image_height", cam.height_px)
    fs.write("board_width", 9)
    fs.write("board_height", 6)
    fs.write("square_size", 0.025)
    fs.write("flags", 0)
    fs.write("camera_matrix", cam.K)
    fs.write("distortion_coefficients", dist)
    fs.write("avg_reprojection_error", 0.21)
    fs.release()


@pytest.mark.parametrize("suffix", [".yml", ".yaml", ".xml", ".json"])
@pytest.mark.parametrize("layout", ["5x1", "1x5", "8x1"])
def test_load_opencv_filestorage(tmp_path: Path, suffix: str, layout: str) -> None:
    cam = sample_camera()
    dist = {
        "5x1": cam.dist_coeffs.reshape(5, 1),
        "1x5": cam.dist_coeffs.reshape(1, 5),
        "8x1": np.concatenate((cam.dist_coeffs, np.zeros(3))).reshape(8, 1),
    }[layout]
    path = tmp_path / f"calib{suffix}"
    write_opencv_calibration(path, cam, dist)
    assert CameraModel.load(path) == cam


def test_load_opencv_yaml_without_suffix(tmp_path: Path) -> None:
    cam = sample_camera()
    yml = tmp_path / "calib.yml"
    write_opencv_calibration(yml, cam, cam.dist_coeffs.reshape(5, 1))
    other = tmp_path / "calib.txt"
    other.write_bytes(yml.read_bytes())
    assert CameraModel.load(other) == cam


# ---- errors ---------------------------------------------------------------------------------


def good_kwargs() -> dict[str, object]:
    return {"width_px": 640, "height_px": 480, "fx_px": 500.0, "fy_px": 500.0,
            "cx_px": 319.5, "cy_px": 239.5}  # fmt: skip


@pytest.mark.parametrize(
    ("key", "value", "match"),
    [
        ("width_px", -640, "width_px must be a positive integer"),
        ("height_px", 0, "height_px must be a positive integer"),
        ("width_px", 640.0, "width_px must be a positive integer"),
        ("width_px", True, "width_px must be a positive integer"),
        ("fx_px", float("nan"), "fx_px must be finite"),
        ("fy_px", -500.0, "fy_px must be a positive focal length"),
        ("fx_px", 0.0, "fx_px must be a positive focal length"),
        ("cx_px", float("inf"), "cx_px must be finite"),
        ("skew_px", "0", "skew_px must be a real number"),
        ("distortion", (0.1, 0.0, 0.0, 0.0, 0.0), "distortion must be a Distortion"),
    ],
)
def test_bad_camera_values_raise(key: str, value: object, match: str) -> None:
    with pytest.raises(CameraModelError, match=match):
        CameraModel(**{**good_kwargs(), key: value})  # type: ignore[arg-type]


def test_camera_model_error_is_value_error() -> None:
    assert issubclass(CameraModelError, ValueError)
    with pytest.raises(CameraModelError, match=r"Distortion\.k2 must be finite"):
        Distortion(k2=float("nan"))


def test_bad_constructor_arguments_raise() -> None:
    with pytest.raises(CameraModelError, match=r"hfov_rad must be in \(0, pi\)"):
        CameraModel.from_fov(width_px=100, height_px=100, hfov_rad=30.0)  # degrees by mistake
    with pytest.raises(CameraModelError, match="focal_length_m must be positive"):
        CameraModel.from_focal_length(
            focal_length_m=-1.0, pixel_pitch_m=1e-6, width_px=10, height_px=10
        )
    with pytest.raises(CameraModelError, match="non-integer size"):
        raspberry_pi_hq_12mm5().scaled(1 / 3)
    with pytest.raises(CameraModelError, match="scale factor must be positive"):
        paper_camera().scaled(-2.0)
    with pytest.raises(CameraModelError, match=r"shape \(N, 3\)"):
        paper_camera().project([[1.0, 2.0]])
    with pytest.raises(CameraModelError, match=r"shape \(N, 2\)"):
        paper_camera().unproject([1.0, 2.0, 3.0])


def test_missing_file_raises(tmp_path: Path) -> None:
    for name in ("nope.json", "nope.yml"):
        with pytest.raises(CameraModelError, match="does not exist"):
            CameraModel.load(tmp_path / name)


def test_corrupt_json_raises(tmp_path: Path) -> None:
    path = tmp_path / "cam.json"
    path.write_text('{"format": "horizon-nav-camera", "version": 1,')
    with pytest.raises(CameraModelError, match="not valid JSON"):
        CameraModel.load(path)


@pytest.mark.parametrize(
    ("edit", "match"),
    [
        ({"version": 2}, "unsupported calibration file version 2"),
        ({"version": "1"}, "unsupported calibration file version '1'"),
        ({"format": "something-else"}, "not a Horizon Nav camera calibration"),
        ({"fx_px": None}, "fx_px must be a real number"),
        ({"width_px": -3}, "width_px must be a positive integer"),
        ({"fx": 1.0}, r"unknown key\(s\) \['fx'\]"),
        ({"distortion": {"k4": 0.1}}, r"unknown distortion key\(s\) \['k4'\]"),
        ({"distortion": [0.1, 0.0]}, "'distortion' must be an object"),
    ],
)
def test_bad_calibration_content_raises(
    tmp_path: Path, edit: dict[str, object], match: str
) -> None:
    path = tmp_path / "cam.json"
    path.write_text(json.dumps({**paper_camera().to_dict(), **edit}))
    with pytest.raises(CameraModelError, match=match):
        CameraModel.load(path)


def test_missing_keys_raise(tmp_path: Path) -> None:
    data = paper_camera().to_dict()
    del data["cy_px"], data["height_px"]
    with pytest.raises(CameraModelError, match=r"missing required key\(s\) \['height_px', 'cy_px'"):
        CameraModel.from_dict(data)
    path = tmp_path / "list.json"
    path.write_text("[1, 2, 3]")
    with pytest.raises(CameraModelError, match="expected a JSON object"):
        CameraModel.load(path)


def test_bad_opencv_files_raise(tmp_path: Path) -> None:
    cam = sample_camera()
    # Missing distortion_coefficients.
    path = tmp_path / "partial.yml"
    fs = cv2.FileStorage(str(path), cv2.FILE_STORAGE_WRITE)
    fs.write("image_width", 640)
    fs.write("image_height", 480)
    fs.write("camera_matrix", cam.K)
    fs.release()
    with pytest.raises(CameraModelError, match="has no 'distortion_coefficients'"):
        CameraModel.load(path)
    # Rational model terms are not supported.
    rational = tmp_path / "rational.yml"
    write_opencv_calibration(rational, cam, np.r_[cam.dist_coeffs, 0.01, 0.0, 0.0])
    with pytest.raises(CameraModelError, match="beyond k3"):
        CameraModel.load(rational)
    # Not a camera matrix.
    bad_k = tmp_path / "bad_k.yml"
    K = cam.K
    K[2, 2] = 2.0
    fs = cv2.FileStorage(str(bad_k), cv2.FILE_STORAGE_WRITE)
    fs.write("image_width", 640)
    fs.write("image_height", 480)
    fs.write("camera_matrix", K)
    fs.write("distortion_coefficients", cam.dist_coeffs)
    fs.release()
    with pytest.raises(CameraModelError, match="upper triangular"):
        CameraModel.load(bad_k)
    # Garbage with an OpenCV suffix.
    junk = tmp_path / "junk.xml"
    junk.write_text("<?xml version='1.0'?><opencv_storage><camera_matrix>")
    with pytest.raises(CameraModelError, match="OpenCV calibration file"):
        CameraModel.load(junk)


def test_absurd_distortion_fails_to_undistort_and_names_points() -> None:
    """k1 = -1: r (1 - r²) never exceeds 0.385, so a distorted radius of 0.5 has no inverse."""
    cam = paper_camera().with_distortion(Distortion(k1=-1.0))
    xd = np.array([[0.01, 0.0], [0.5, 0.0], [0.0, 0.02], [0.0, -0.6]])
    with pytest.raises(CameraModelError, match=r"failed for 2 of 4 points.*indices \[1, 3\]"):
        cam.undistort(xd)
    uv = [[cam.cx_px + 0.5 * cam.fx_px, cam.cy_px]]  # distorted radius 0.5
    with pytest.raises(CameraModelError, match="undistortion failed"):
        cam.unproject(uv)
    # The sane points alone are fine.
    np.testing.assert_allclose(cam.distort(cam.undistort(xd[[0, 2]])), xd[[0, 2]], atol=1e-15)


def test_iteration_cap_reports_non_convergence() -> None:
    d = Distortion(k1=-0.3, k2=0.1)
    with pytest.raises(CameraModelError, match="not converged in 1 steps"):
        d.undistort([[0.3, 0.2]], max_iterations=1)
    with pytest.raises(CameraModelError, match="max_iterations must be at least 1"):
        d.undistort([[0.3, 0.2]], max_iterations=0)
