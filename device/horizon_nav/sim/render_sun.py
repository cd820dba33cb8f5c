"""Render the Sun's disc as the camera sees it through a neutral-density filter (the day's
attitude image on Earth): a limb-darkened disc (Eddington's law, u = 0.6), supersampled,
blurred by the PSF, with shot and read noise, the sky's background dimmed by the filter."""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np
from numpy.typing import ArrayLike, NDArray
from scipy import ndimage

from horizon_nav.core.camera import CameraModel
from horizon_nav.core.sun.disc import SUN_RADIUS_RAD

U16 = NDArray[np.uint16]


@dataclass(frozen=True)
class SunRenderOptions:
    """``peak_e``: electrons at the disc centre (the ND filter and exposure chosen to stay
    below ``full_well_e``); ``sky_e``: the filtered sky per pixel; ``supersample`` per axis."""

    peak_e: float = 15_000.0
    sky_e: float = 20.0
    limb_darkening: float = 0.6
    psf_sigma_px: float = 0.7
    supersample: int = 4
    read_noise_e: float = 5.0
    full_well_e: float = 19_000.0
    gain_e_per_dn: float = 0.3
    bias_dn: float = 100.0


def render_sun(
    camera: CameraModel,
    sun_cam: ArrayLike,
    rng: np.random.Generator,
    options: SunRenderOptions = SunRenderOptions(),
) -> U16:
    """The image (H, W) uint16 of the Sun in direction ``sun_cam`` (camera frame)."""
    o = options
    s = np.asarray(sun_cam, dtype=np.float64).reshape(3)
    s = s / np.linalg.norm(s)
    uv0 = camera.project(s.reshape(1, 3))[0]
    h, w = camera.height_px, camera.width_px
    signal = np.full((h, w), o.sky_e)
    if np.isfinite(uv0).all():
        r_px = SUN_RADIUS_RAD * camera.fx_px
        half = math.ceil(r_px * 1.5 + 4 * o.psf_sigma_px + 2)
        u0, v0 = round(float(uv0[0])), round(float(uv0[1]))
        c0, c1 = max(u0 - half, 0), min(u0 + half + 1, w)
        r0, r1 = max(v0 - half, 0), min(v0 + half + 1, h)
        if c0 < c1 and r0 < r1:
            n = o.supersample
            offs = (np.arange(n) + 0.5) / n - 0.5
            cols = (np.arange(c0, c1)[:, None] + offs[None, :]).ravel()
            rows = (np.arange(r0, r1)[:, None] + offs[None, :]).ravel()
            U, V = np.meshgrid(cols, rows)
            rays = camera.unproject(np.stack([U.ravel(), V.ravel()], axis=1))
            rays /= np.linalg.norm(rays, axis=1, keepdims=True)
            ang = np.arccos(np.clip(rays @ s, -1.0, 1.0)).reshape(U.shape)
            x = np.clip(ang / SUN_RADIUS_RAD, 0.0, 1.0)
            mu = np.sqrt(1.0 - x**2)
            disc = np.where(ang < SUN_RADIUS_RAD, 1.0 - o.limb_darkening * (1.0 - mu), 0.0)
            disc = disc.reshape(r1 - r0, n, c1 - c0, n).mean(axis=(1, 3))
            signal[r0:r1, c0:c1] += o.peak_e * disc
    if o.psf_sigma_px > 0:
        signal = ndimage.gaussian_filter(signal, o.psf_sigma_px, mode="nearest")
    e = rng.poisson(np.maximum(signal, 0.0)).astype(np.float64)
    e += rng.normal(0.0, o.read_noise_e, size=e.shape)
    e = np.minimum(e, o.full_well_e)
    return np.clip(np.rint(e / o.gain_e_per_dn + o.bias_dn), 0, 65535).astype(np.uint16)
