"""Synthetic calibration images: a board rendered through a known `core.camera` model.

Each output pixel is split into ``supersample x supersample`` samples; each sample's ray
(`CameraModel.pixel_to_normalized`: the model's exact inverse distortion) is intersected with
the board plane (a homography of normalised coordinates), the board's texture is sampled there,
and the samples are averaged (pixel integration). A Gaussian blur stands in for the lens PSF,
then the grey levels are scaled to a realistic contrast with Gaussian read noise. Detected
corners then carry the model's distortion exactly, so calibration can be checked against the
known intrinsics.
"""

from __future__ import annotations

import math
from dataclasses import dataclass
from pathlib import Path
from typing import Final

import numpy as np
from numpy.typing import NDArray

from horizon_nav.calibration.boards import BoardSpec, CalibrationError, charuco_board
from horizon_nav.core.camera import CameraModel, Distortion

F64 = NDArray[np.float64]
U8 = NDArray[np.uint8]

TEXTURE_PX_PER_MM: Final = 8.0
BACKGROUND: Final = 0.35  # grey around the board (fraction of white)
_RAY_CACHE: dict[tuple[CameraModel, int], tuple[F64, F64]] = {}


def reference_camera() -> CameraModel:
    """The calibration tests' camera: 1024 x 768, about 60 deg across, visible distortion."""
    return CameraModel(
        width_px=1024,
        height_px=768,
        fx_px=880.0,
        fy_px=884.0,
        cx_px=517.3,
        cy_px=379.1,
        distortion=Distortion(k1=-0.21, k2=0.09, p1=0.0012, p2=-0.0009),
    )


def board_texture(spec: BoardSpec, px_per_mm: float = TEXTURE_PX_PER_MM) -> tuple[U8, float]:
    """The printed board as an 8-bit image with a white margin of one square, and the margin
    (mm). Texture pixel ``(c, r)`` covers board ``x in [c, c + 1) / px_per_mm - margin``."""
    margin_mm = spec.square_mm
    margin_px = round(margin_mm * px_per_mm)
    w = round(spec.width_mm * px_per_mm)
    h = round(spec.height_mm * px_per_mm)
    if abs(w - spec.width_mm * px_per_mm) > 1e-6 or abs(h - spec.height_mm * px_per_mm) > 1e-6:
        raise CalibrationError("choose px_per_mm so that the board is a whole number of pixels")
    if spec.kind == "charuco":
        img = charuco_board(spec).generateImage(
            (w + 2 * margin_px, h + 2 * margin_px), marginSize=margin_px, borderBits=1
        )
        return np.asarray(img, np.uint8), margin_px / px_per_mm
    y, x = np.mgrid[0:h, 0:w]
    sq = spec.square_mm * px_per_mm
    black = ((np.floor((x + 0.5) / sq) + np.floor((y + 0.5) / sq)) % 2) == 0
    board = np.where(black, 0, 255).astype(np.uint8)
    out = np.full((h + 2 * margin_px, w + 2 * margin_px), 255, np.uint8)
    out[margin_px : margin_px + h, margin_px : margin_px + w] = board
    return out, margin_px / px_per_mm


def _rays(camera: CameraModel, supersample: int) -> tuple[F64, F64]:
    """Undistorted normalised (x, y) of every sample, shape (H * S, W * S), cached."""
    from scipy.interpolate import RectBivariateSpline

    key = (camera, supersample)
    if key not in _RAY_CACHE:
        s = supersample
        offs = (np.arange(s) + 0.5) / s - 0.5
        u = (np.arange(camera.width_px)[:, None] + offs[None, :]).ravel()
        v = (np.arange(camera.height_px)[:, None] + offs[None, :]).ravel()
        # the exact inverse on a 4 px grid, then a bicubic spline: the map is smooth, and the
        # spline's error (< 1e-6 px) is far below the corner detectors' noise
        gu = np.linspace(-0.5, camera.width_px - 0.5, camera.width_px // 4 + 1)
        gv = np.linspace(-0.5, camera.height_px - 0.5, camera.height_px // 4 + 1)
        guu, gvv = np.meshgrid(gu, gv)
        xy = camera.pixel_to_normalized(np.stack((guu.ravel(), gvv.ravel()), axis=1))
        x = RectBivariateSpline(gv, gu, xy[:, 0].reshape(guu.shape), kx=3, ky=3)(v, u)
        y = RectBivariateSpline(gv, gu, xy[:, 1].reshape(guu.shape), kx=3, ky=3)(v, u)
        _RAY_CACHE.clear()  # one camera at a time: the arrays are large
        # float32: 1e-7 relative is 1e-4 px here, and halves the per-view work
        _RAY_CACHE[key] = (x.astype(np.float32), y.astype(np.float32))
    return _RAY_CACHE[key]


def render_view(
    camera: CameraModel,
    spec: BoardSpec,
    R_cam_from_board: F64,
    t_cam_from_board_mm: F64,
    *,
    rng: np.random.Generator,
    supersample: int = 3,
    blur_px: float = 0.7,
    noise_dn: float = 2.0,
    texture: tuple[U8, float] | None = None,
) -> U8:
    """One 8-bit grey image of the board at pose ``p_cam = R p_board + t`` (mm)."""
    import cv2

    tex, margin_mm = board_texture(spec) if texture is None else texture
    ppm = (tex.shape[1]) / (spec.width_mm + 2.0 * margin_mm)
    x, y = _rays(camera, supersample)
    H = np.column_stack((R_cam_from_board[:, 0], R_cam_from_board[:, 1], t_cam_from_board_mm))
    # board point -> texture pixel, then the inverse homography: texture pixel per sample
    T = np.array(
        [[ppm, 0.0, margin_mm * ppm - 0.5], [0.0, ppm, margin_mm * ppm - 0.5], [0.0, 0.0, 1.0]]
    )
    M = (T @ np.linalg.inv(H)).astype(np.float32)
    W = M[2, 0] * x + M[2, 1] * y + M[2, 2]
    W[W <= 0] = np.float32(1e-12)  # behind the camera: mapped far outside the texture
    inv_w = np.float32(1.0) / W
    map_x = (M[0, 0] * x + M[0, 1] * y + M[0, 2]) * inv_w
    map_y = (M[1, 0] * x + M[1, 1] * y + M[1, 2]) * inv_w
    samples = cv2.remap(
        tex,
        map_x,
        map_y,
        cv2.INTER_LINEAR,
        borderMode=cv2.BORDER_CONSTANT,
        borderValue=round(255 * BACKGROUND),
    )
    # pixel integration: INTER_AREA by an integer factor is the block mean
    img = cv2.resize(
        samples.astype(np.float32) / np.float32(255.0),
        (camera.width_px, camera.height_px),
        interpolation=cv2.INTER_AREA,
    )
    if blur_px > 0:
        img = cv2.GaussianBlur(img, (0, 0), blur_px)
    dn = 25.0 + 200.0 * img + rng.normal(0.0, noise_dn, img.shape)
    return np.clip(np.rint(dn), 0, 255).astype(np.uint8)


def _rot(axis: int, angle: float) -> F64:
    c, s = math.cos(angle), math.sin(angle)
    R = np.eye(3)
    i, j = [(1, 2), (0, 2), (0, 1)][axis]
    R[i, i], R[i, j], R[j, i], R[j, j] = c, -s, s, c
    return R


@dataclass(frozen=True)
class View:
    R_cam_from_board: F64
    t_cam_from_board_mm: F64


def random_views(
    camera: CameraModel,
    spec: BoardSpec,
    n: int,
    rng: np.random.Generator,
    *,
    max_tilt_deg: float = 40.0,
    fill: tuple[float, float] = (0.45, 0.75),
) -> list[View]:
    """``n`` board poses spread over the field: tilted up to ``max_tilt_deg``, the board
    spanning ``fill`` of the image width, the whole board (with margin) in view."""
    views: list[View] = []
    corners = np.array(
        [
            [x, y, 0.0]
            for x in (-spec.square_mm, spec.width_mm + spec.square_mm)
            for y in (-spec.square_mm, spec.height_mm + spec.square_mm)
        ]
    )
    centre = np.array([spec.width_mm / 2, spec.height_mm / 2, 0.0])
    tries = 0
    while len(views) < n:
        tries += 1
        if tries > 200 * n:
            raise CalibrationError("cannot place the board in view; use a smaller board")
        tilt = math.radians(max_tilt_deg)
        R = (
            _rot(2, rng.uniform(-0.35, 0.35))
            @ _rot(0, rng.uniform(-tilt, tilt))
            @ _rot(1, rng.uniform(-tilt, tilt))
        )
        # distance at which the board spans the wanted fraction of the image width
        frac = rng.uniform(*fill)
        z = camera.fx_px * spec.width_mm / (frac * camera.width_px)
        u = rng.uniform(0.2, 0.8) * camera.width_px
        v = rng.uniform(0.2, 0.8) * camera.height_px
        xn = (u - camera.cx_px) / camera.fx_px
        yn = (v - camera.cy_px) / camera.fy_px
        t = z * np.array([xn, yn, 1.0]) - R @ centre
        uv, ok = camera.project_with_mask((R @ corners.T).T + t, margin_px=4.0)
        if ok.all() and np.all(np.isfinite(uv)):
            views.append(View(R, t))
    return views


def render_set(
    out_dir: Path,
    camera: CameraModel,
    spec: BoardSpec,
    n: int,
    *,
    seed: int = 0,
    noise_dn: float = 2.0,
) -> list[Path]:
    """Render ``n`` views to ``out_dir/view_NN.png``; returns the paths."""
    import cv2

    rng = np.random.default_rng(seed)
    out_dir.mkdir(parents=True, exist_ok=True)
    texture = board_texture(spec)
    paths = []
    for k, view in enumerate(random_views(camera, spec, n, rng)):
        img = render_view(
            camera,
            spec,
            view.R_cam_from_board,
            view.t_cam_from_board_mm,
            rng=rng,
            noise_dn=noise_dn,
            texture=texture,
        )
        p = out_dir / f"view_{k:02d}.png"
        if not cv2.imwrite(str(p), img):
            raise CalibrationError(f"cannot write {p}")
        paths.append(p)
    return paths
