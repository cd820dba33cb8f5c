"""Star-field images from the Hipparcos catalogue: what the camera sees of the sky.

Stars brighter than ``limit_mag`` are projected through the camera model (distortion
included) at ``R_cam_from_icrs``; each gets ``photons = zero_mag_photons * 10^(-0.4 m)``
spread by a Gaussian PSF (integrated over each pixel, so centroids are unbiased), on a
background; then shot noise (Poisson), read noise, hot pixels (a fixed random set), gain and
quantisation to 16 bits with saturation. The truth (pixel position, magnitude, HIP number of
every star in the image) comes back with the image.
"""

from __future__ import annotations

import math
from collections.abc import Callable
from dataclasses import dataclass

import numpy as np
from numpy.typing import NDArray
from scipy.special import erf

from horizon_nav.core.camera import CameraModel
from horizon_nav.sim.star_catalog import StarCatalog

F64 = NDArray[np.float64]
U16 = NDArray[np.uint16]


@dataclass(frozen=True)
class StarFieldOptions:
    """``zero_mag_photons``: detected photo-electrons of a magnitude-0 star per exposure
    (aperture x QE x exposure folded in; the default gives SNR ~ 10 at magnitude 7 for the
    defaults below); ``limit_mag`` (7.5): fainter stars are not drawn; ``psf_sigma_px`` (1.0);
    ``background_e`` (20 e-/px), ``read_noise_e`` (3 e-), ``gain_e_per_dn`` (0.5),
    ``full_well_e`` (30000), ``hot_pixel_fraction`` (1e-5) at ``hot_pixel_e`` (20000 e-)."""

    zero_mag_photons: float = 4.0e5
    limit_mag: float = 7.5
    psf_sigma_px: float = 1.0
    background_e: float = 20.0
    read_noise_e: float = 3.0
    gain_e_per_dn: float = 0.5
    full_well_e: float = 30000.0
    hot_pixel_fraction: float = 1e-5
    hot_pixel_e: float = 20000.0
    window_sigma: float = 4.0


@dataclass(frozen=True)
class StarField:
    image: U16
    uv_px: F64  # (K, 2) true star positions (distorted, as imaged)
    mag: F64  # (K,)
    hip: NDArray[np.int64]  # (K,)
    hot_pixels: NDArray[np.int64]  # (H, 2) row, col


def render_star_field(
    catalog: StarCatalog,
    camera: CameraModel,
    R_cam_from_icrs: F64,
    *,
    t_ns: int,
    rng: np.random.Generator,
    options: StarFieldOptions = StarFieldOptions(),
    apparent: Callable[[F64], F64] | None = None,
) -> StarField:
    """``apparent``: maps catalogue unit vectors (N, 3, ICRS axes) to where the camera sees
    them (the atmosphere's refraction on Earth); None: as catalogued."""
    o = options
    cat = catalog.brighter_than(o.limit_mag)
    v = cat.unit_vectors_icrs(t_ns)
    if apparent is not None:
        v = apparent(v)
    v_cam = v @ np.asarray(R_cam_from_icrs).T
    front = v_cam[:, 2] > 0.05
    uv, seen = camera.project_with_mask(v_cam[front])
    h, w = camera.height_px, camera.width_px
    inside = seen & (uv[:, 0] > -3) & (uv[:, 0] < w + 2) & (uv[:, 1] > -3) & (uv[:, 1] < h + 2)
    uv = uv[inside]
    mag = cat.mag[front][inside]
    hip = cat.hip[front][inside]
    electrons = np.full((h, w), o.background_e)
    r = math.ceil(o.window_sigma * o.psf_sigma_px)
    s = o.psf_sigma_px * math.sqrt(2.0)
    flux = o.zero_mag_photons * 10.0 ** (-0.4 * mag)
    for (u, v), f in zip(uv, flux, strict=True):
        c0, r0 = round(float(u)), round(float(v))
        cols = np.arange(c0 - r, c0 + r + 1)
        rows = np.arange(r0 - r, r0 + r + 1)
        # pixel-integrated Gaussian: pixel k covers [k - 0.5, k + 0.5]
        fx = 0.5 * (erf((cols + 0.5 - u) / s) - erf((cols - 0.5 - u) / s))
        fy = 0.5 * (erf((rows + 0.5 - v) / s) - erf((rows - 0.5 - v) / s))
        okc = (cols >= 0) & (cols < w)
        okr = (rows >= 0) & (rows < h)
        if not okc.any() or not okr.any():
            continue
        electrons[np.ix_(rows[okr], cols[okc])] += f * np.outer(fy[okr], fx[okc])
    n_hot = rng.binomial(h * w, o.hot_pixel_fraction)
    hot = np.stack((rng.integers(0, h, n_hot), rng.integers(0, w, n_hot)), axis=1)
    electrons[hot[:, 0], hot[:, 1]] += o.hot_pixel_e
    noisy = rng.poisson(electrons).astype(np.float64) + rng.normal(0.0, o.read_noise_e, (h, w))
    noisy = np.clip(noisy, 0.0, o.full_well_e)
    dn = np.clip(np.round(noisy / o.gain_e_per_dn), 0, 65535).astype(np.uint16)
    keep = (uv[:, 0] >= -0.5) & (uv[:, 0] <= w - 0.5) & (uv[:, 1] >= -0.5) & (uv[:, 1] <= h - 0.5)
    return StarField(dn, uv[keep], mag[keep], hip[keep], hot.astype(np.int64))


def R_cam_from_icrs_pointing(ra_rad: float, dec_rad: float, roll_rad: float = 0.0) -> F64:
    """Camera attitude with the boresight at (RA, Dec); roll 0 puts celestial north up the
    image (towards -v), roll turns the image clockwise."""
    z = np.array([math.cos(dec_rad) * math.cos(ra_rad), math.cos(dec_rad) * math.sin(ra_rad),
                  math.sin(dec_rad)])  # fmt: skip
    north = np.array([0.0, 0.0, 1.0])
    y = -(north - z * (north @ z))  # image down = away from north
    if np.linalg.norm(y) < 1e-9:
        y = np.array([1.0, 0.0, 0.0]) - z * z[0]
    y /= np.linalg.norm(y)
    x = np.cross(y, z)
    R0 = np.stack((x, y, z))
    c, s_ = math.cos(roll_rad), math.sin(roll_rad)
    roll = np.array([[c, -s_, 0.0], [s_, c, 0.0], [0.0, 0.0, 1.0]])
    out: F64 = roll @ R0
    return out
