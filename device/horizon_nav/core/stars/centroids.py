"""Star centroids in a 16-bit star-field image.

Pipeline (vectorised; OpenCV is imported inside `find_centroids` for the filters and the
connected components):

1. Background: medians of ``background_block_px`` blocks (every fourth pixel), bilinearly
   interpolated to the full image; the noise sigma is 1.4826 x the median absolute deviation of
   the background-subtracted samples.
2. Detection: the background-subtracted image is smoothed by a 3 x 3 box (a cheap matched filter)
   and thresholded at ``threshold_sigma`` times the smoothed noise (sigma / 3).
3. Connected components (8-connected). Components with a peak at or above the saturation level
   are flagged ``saturated``; components larger than ``max_blob_px`` are dropped (extended
   objects, glare); a component whose brightest pixel carries more than ``hot_pixel_fraction``
   of the flux in its 3 x 3 neighbourhood is a hot pixel (a single-pixel spike: a star's PSF
   spreads over its neighbours) and is dropped.
4. Centroid: intensity-weighted mean of the background-subtracted pixels in a
   ``(2 r + 1)^2`` window around the peak, recentred once; then (``weighting="gaussian"``, the
   default) the fixed point of the Gaussian-weighted mean with the weight's sigma equal to the
   PSF sigma (unbiased for a symmetric PSF; the faint outer pixels no longer add their noise).
   The PSF sigma is the median second moment of the ten brightest unsaturated stars; ``r`` is
   ``window_radius_px``, or by default 3 PSF sigmas (2.5 for ``"window"``), 2 to 6 px. The
   covariance is the linear propagation of per-pixel noise (background sigma, plus shot noise
   when ``gain_e_per_dn`` is known) through the estimator (for the Gaussian fixed point the
   moving weights double the error of one weighted mean). Stars whose window leaves the image
   are dropped (a truncated PSF biases the centroid).

Pixel coordinates follow OpenCV: (0, 0) is the centre of the top-left pixel; ``uv_px[:, 0]`` is
the column (x right), ``uv_px[:, 1]`` the row (y down).
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np
from numpy.typing import ArrayLike, NDArray

F64 = NDArray[np.float64]
BoolArray = NDArray[np.bool_]

_MAD_TO_SIGMA = 1.4826
_MAX_AUTO_R = 6
_PSF_PROBE_R = 5


@dataclass(frozen=True)
class CentroidOptions:
    """Options of `find_centroids`.

    ``threshold_sigma`` (default 5): detection threshold on the 3 x 3-smoothed image, in units
    of its noise. ``background_block_px`` (64): block size of the background median grid.
    ``window_radius_px`` (None: 3 x the PSF sigma measured on the image, 2 to 6 px):
    half-size of the centroid window. ``min_blob_px`` (1) / ``max_blob_px`` (2000): component
    sizes kept (pixels above the threshold in the smoothed image). ``hot_pixel_fraction``
    (0.6): a component whose peak pixel holds more than this fraction of its 3 x 3 flux is a
    hot pixel. ``saturation_dn``
    (None = the dtype's maximum for integer images, no saturation check for float images):
    pixel value at or above which the sensor is saturated. ``gain_e_per_dn`` (None: background
    noise only): electrons per DN, adds shot noise to the centroid uncertainty.
    ``max_stars`` (200): keep at most this many centroids, brightest first.
    ``saturated_image_fraction`` (0.5): when at least this fraction of the pixels is saturated
    the image is rejected as saturated. ``weighting`` (``"gaussian"`` or ``"window"``) and
    ``gaussian_iterations`` (6): the centroid estimator (step 4 of the module doc).
    """

    threshold_sigma: float = 5.0
    background_block_px: int = 64
    window_radius_px: int | None = None
    min_blob_px: int = 1
    max_blob_px: int = 2000
    hot_pixel_fraction: float = 0.6
    saturation_dn: float | None = None
    gain_e_per_dn: float | None = None
    max_stars: int = 200
    saturated_image_fraction: float = 0.5
    weighting: str = "gaussian"
    gaussian_iterations: int = 6

    def __post_init__(self) -> None:
        if not (self.threshold_sigma > 0.0 and math.isfinite(self.threshold_sigma)):
            raise ValueError(f"threshold_sigma must be > 0, got {self.threshold_sigma}")
        if self.background_block_px < 8:
            raise ValueError(f"background_block_px must be >= 8, got {self.background_block_px}")
        if self.window_radius_px is not None and self.window_radius_px < 1:
            raise ValueError(f"window_radius_px must be >= 1, got {self.window_radius_px}")
        if not 1 <= self.min_blob_px <= self.max_blob_px:
            raise ValueError(
                f"need 1 <= min_blob_px <= max_blob_px, got {self.min_blob_px}, {self.max_blob_px}"
            )
        if not 0.0 < self.hot_pixel_fraction <= 1.0:
            raise ValueError(f"hot_pixel_fraction must be in (0, 1], got {self.hot_pixel_fraction}")
        if self.gain_e_per_dn is not None and not self.gain_e_per_dn > 0.0:
            raise ValueError(f"gain_e_per_dn must be > 0 or None, got {self.gain_e_per_dn}")
        if self.weighting not in ("gaussian", "window"):
            raise ValueError(f"weighting must be 'gaussian' or 'window', got {self.weighting!r}")
        if self.gaussian_iterations < 1:
            raise ValueError(f"gaussian_iterations must be >= 1, got {self.gaussian_iterations}")
        if self.max_stars < 1:
            raise ValueError(f"max_stars must be >= 1, got {self.max_stars}")
        if not 0.0 < self.saturated_image_fraction <= 1.0:
            raise ValueError(
                f"saturated_image_fraction must be in (0, 1], got {self.saturated_image_fraction}"
            )


@dataclass(frozen=True, eq=False)
class Centroids:
    """Stars found in one image, brightest first.

    ``uv_px``: (N, 2) float64 subpixel centroids (OpenCV pixel convention). ``cov_px2``:
    (N, 2, 2) their covariance, px^2. ``sigma_px``: (N,) sqrt of the larger eigenvalue of
    ``cov_px2``. ``flux_dn``: (N,) background-subtracted flux in the window, DN. ``snr``: (N,)
    flux / its noise. ``peak_dn``: (N,) brightest raw pixel. ``n_pixels``: (N,) pixels of the
    component above the threshold. ``saturated``: (N,) bool, the peak reached the saturation
    level (the centroid of a flat top is less accurate; kept, flagged).

    Diagnostics: ``background_dn`` (median background), ``noise_dn`` (background sigma),
    ``threshold_dn`` (threshold on the smoothed image, above background), ``n_components``
    (connected components above the threshold), ``n_hot_pixels``, ``n_extended`` (too large),
    ``n_edge`` (window off the image), ``saturated_fraction`` (fraction of saturated pixels
    in the image). ``reason``: None, or why the image has no usable stars (saturated, flat).
    ``psf_sigma_px`` (per axis) and ``window_radius_px``: what the centroids were measured with.
    """

    uv_px: F64
    cov_px2: F64
    sigma_px: F64
    flux_dn: F64
    snr: F64
    peak_dn: F64
    n_pixels: NDArray[np.int64]
    saturated: BoolArray
    background_dn: float
    noise_dn: float
    threshold_dn: float
    n_components: int
    n_hot_pixels: int
    n_extended: int
    n_edge: int
    saturated_fraction: float
    reason: str | None = None
    psf_sigma_px: float = math.nan
    window_radius_px: int = 0

    @property
    def count(self) -> int:
        return int(self.uv_px.shape[0])


def _empty(
    *,
    background_dn: float,
    noise_dn: float,
    threshold_dn: float,
    saturated_fraction: float,
    reason: str | None,
    n_components: int = 0,
    n_hot_pixels: int = 0,
    n_extended: int = 0,
    n_edge: int = 0,
) -> Centroids:
    return Centroids(
        uv_px=np.zeros((0, 2)),
        cov_px2=np.zeros((0, 2, 2)),
        sigma_px=np.zeros(0),
        flux_dn=np.zeros(0),
        snr=np.zeros(0),
        peak_dn=np.zeros(0),
        n_pixels=np.zeros(0, dtype=np.int64),
        saturated=np.zeros(0, dtype=np.bool_),
        background_dn=background_dn,
        noise_dn=noise_dn,
        threshold_dn=threshold_dn,
        n_components=n_components,
        n_hot_pixels=n_hot_pixels,
        n_extended=n_extended,
        n_edge=n_edge,
        saturated_fraction=saturated_fraction,
        reason=reason,
    )


def estimate_background(
    image: NDArray[np.float32], block_px: int
) -> tuple[NDArray[np.float32], float, float]:
    """Smooth background (H, W) float32, noise sigma (DN) and median background (DN).

    Block medians over every fourth pixel in each direction, bilinear interpolation between block
    centres.
    """
    import cv2

    h, w = image.shape
    stride = 4
    sub = image[::stride, ::stride]
    b = max(block_px // stride, 4)
    nby, nbx = max(sub.shape[0] // b, 1), max(sub.shape[1] // b, 1)
    core = sub[: nby * b, : nbx * b] if sub.shape[0] >= b and sub.shape[1] >= b else sub
    by, bx = core.shape[0] // nby, core.shape[1] // nbx
    blocks = core[: nby * by, : nbx * bx].reshape(nby, by, nbx, bx).transpose(0, 2, 1, 3)
    grid = np.median(blocks.reshape(nby, nbx, by * bx), axis=-1).astype(np.float32)
    background = np.asarray(
        cv2.resize(grid, (w, h), interpolation=cv2.INTER_LINEAR), dtype=np.float32
    )
    resid = sub - background[::stride, ::stride]
    med = float(np.median(resid))
    noise = _MAD_TO_SIGMA * float(np.median(np.abs(resid - med)))
    return background, noise, float(np.median(grid))


def _psf_sigma_px(
    signal: NDArray[np.float32],
    px: NDArray[np.int64],
    py: NDArray[np.int64],
    peak: F64,
    saturated: BoolArray,
) -> float:
    """Median PSF sigma (px, per axis) of the ten brightest unsaturated stars (1.0 if none)."""
    h, w = signal.shape
    q = _PSF_PROBE_R
    ok = np.flatnonzero(~saturated & (px >= q) & (px < w - q) & (py >= q) & (py < h - q))
    if ok.size == 0:
        return 1.0
    top = ok[np.argsort(-peak[ok], kind="stable")][:10]
    wy, wx = np.mgrid[-q : q + 1, -q : q + 1]
    patch = signal[py[top, None] + wy.ravel()[None, :], px[top, None] + wx.ravel()[None, :]]
    patch = np.maximum(patch.astype(np.float64), 0.0)
    f = patch.sum(axis=1)
    mx = (patch * wx.ravel()).sum(axis=1) / f
    my = (patch * wy.ravel()).sum(axis=1) / f
    m2 = (patch * ((wx.ravel() - mx[:, None]) ** 2 + (wy.ravel() - my[:, None]) ** 2)).sum(
        axis=1
    ) / f
    return math.sqrt(max(float(np.median(m2)) / 2.0, 0.0))


def find_centroids(image: ArrayLike, options: CentroidOptions = CentroidOptions()) -> Centroids:
    """Detect stars in a grey image (H, W) (uint16 normally; any real dtype).

    Returns `Centroids`; when nothing usable is found it is empty, and ``reason`` says why for
    a saturated or flat image (an empty result without a reason means no star above the
    threshold).
    """
    import cv2

    img_in = np.asarray(image)
    if img_in.ndim != 2 or min(img_in.shape) < 2 * (options.window_radius_px or _MAX_AUTO_R) + 3:
        raise ValueError(
            f"image must be a 2-D grey image larger than the centroid window, got shape "
            f"{img_in.shape}; convert colour images to grey first"
        )
    if options.saturation_dn is not None:
        sat_level: float | None = float(options.saturation_dn)
    elif np.issubdtype(img_in.dtype, np.integer):
        sat_level = float(np.iinfo(img_in.dtype).max)
    else:
        sat_level = None
    img = img_in.astype(np.float32, copy=False)
    h, w = img.shape

    sat_fraction = (
        0.0 if sat_level is None else float(np.count_nonzero(img >= sat_level)) / img.size
    )
    if sat_fraction >= options.saturated_image_fraction:
        return _empty(
            background_dn=float(np.median(img)),
            noise_dn=0.0,
            threshold_dn=math.inf,
            saturated_fraction=sat_fraction,
            reason=(
                f"image is saturated ({100 * sat_fraction:.0f}% of the pixels at or above "
                f"{sat_level:g} DN): shorten the exposure or lower the gain, and check that the "
                "camera is not pointed at the Sun, the Moon, the Earth or a lit surface"
            ),
        )

    background, noise, bg_median = estimate_background(img, options.background_block_px)
    if not noise > 0.0:
        return _empty(
            background_dn=bg_median,
            noise_dn=noise,
            threshold_dn=math.inf,
            saturated_fraction=sat_fraction,
            reason=(
                "image has no noise (flat or mostly constant): it is not a star-field exposure; "
                "check the camera readout and the exposure"
            ),
        )

    signal = img - background
    smooth = cv2.blur(signal, (3, 3), borderType=cv2.BORDER_REFLECT)
    threshold = options.threshold_sigma * noise / 3.0
    mask = (smooth > threshold).astype(np.uint8)
    n_labels, labels, stats, _ = cv2.connectedComponentsWithStats(
        mask, connectivity=8, ltype=cv2.CV_32S
    )
    n_comp = n_labels - 1

    def no_stars(n_hot_pixels: int = 0, n_extended: int = 0, n_edge: int = 0) -> Centroids:
        return _empty(
            background_dn=bg_median,
            noise_dn=noise,
            threshold_dn=threshold,
            saturated_fraction=sat_fraction,
            reason=None,
            n_components=n_comp,
            n_hot_pixels=n_hot_pixels,
            n_extended=n_extended,
            n_edge=n_edge,
        )

    if n_comp == 0:
        return no_stars()

    # Peak (raw, background-subtracted) pixel of each component from the masked pixels only.
    flat_idx = np.flatnonzero(labels)
    lab = labels.ravel()[flat_idx]
    vals = signal.ravel()[flat_idx]
    order = np.lexsort((-vals, lab))
    first = np.ones(order.size, dtype=np.bool_)
    first[1:] = lab[order][1:] != lab[order][:-1]
    peak_flat = flat_idx[order[first]]
    comp_area = stats[1:, cv2.CC_STAT_AREA].astype(np.int64)
    peak_y, peak_x = np.divmod(peak_flat, w)
    raw_peak = img.ravel()[peak_flat].astype(np.float64)

    # 3 x 3 neighbourhood of each peak (edges clamped) for the hot-pixel test.
    dy, dx = np.mgrid[-1:2, -1:2]
    ny = np.clip(peak_y[:, None] + dy.ravel()[None, :], 0, h - 1)
    nx = np.clip(peak_x[:, None] + dx.ravel()[None, :], 0, w - 1)
    neigh = signal[ny, nx].astype(np.float64)
    peak_sig = neigh[:, 4]
    flux3 = np.maximum(neigh, 0.0).sum(axis=1)
    hot = (peak_sig > 0.0) & (peak_sig > options.hot_pixel_fraction * flux3)
    saturated = np.zeros(n_comp, dtype=np.bool_) if sat_level is None else raw_peak >= sat_level
    hot &= ~saturated
    extended = comp_area > options.max_blob_px
    small = comp_area < options.min_blob_px
    r_max = options.window_radius_px or _MAX_AUTO_R
    edge = (
        (peak_x < r_max + 1)
        | (peak_x > w - r_max - 2)
        | (peak_y < r_max + 1)
        | (peak_y > h - r_max - 2)
    )
    keep = ~(hot | extended | small | edge)
    counts = {
        "n_hot_pixels": int(np.count_nonzero(hot)),
        "n_extended": int(np.count_nonzero(extended)),
        "n_edge": int(np.count_nonzero(edge & ~(hot | extended | small))),
    }
    if not keep.any():
        return no_stars(**counts)

    px = peak_x[keep]
    py = peak_y[keep]
    area = comp_area[keep]
    peak_raw = raw_peak[keep]
    sat = saturated[keep]

    psf_sigma = _psf_sigma_px(signal, px, py, peak_raw, sat)
    gaussian = options.weighting == "gaussian"
    if options.window_radius_px is not None:
        r = options.window_radius_px
    else:
        r = int(min(max(math.ceil((3.0 if gaussian else 2.5) * psf_sigma), 2), _MAX_AUTO_R))
    var_bg = noise * noise
    wy, wx = np.mgrid[-r : r + 1, -r : r + 1]
    wy_f = wy.ravel().astype(np.float64)
    wx_f = wx.ravel().astype(np.float64)
    cx = px.astype(np.float64)
    cy = py.astype(np.float64)
    for _ in range(2):  # estimate, then recentre the window on the estimate once
        ix = np.clip(np.rint(cx).astype(np.int64), r, w - r - 1)
        iy = np.clip(np.rint(cy).astype(np.int64), r, h - r - 1)
        patch = signal[iy[:, None] + wy.ravel()[None, :], ix[:, None] + wx.ravel()[None, :]]
        patch = patch.astype(np.float64)
        flux = patch.sum(axis=1)
        good = flux > 0.0
        safe = np.where(good, flux, 1.0)
        ox = (patch * wx_f[None, :]).sum(axis=1) / safe
        oy = (patch * wy_f[None, :]).sum(axis=1) / safe
        cx = np.where(good, ix + ox, cx)
        cy = np.where(good, iy + oy, cy)

    # Gaussian-weighted centroid (fixed point of the weighted mean, weight sigma = PSF sigma):
    # unbiased for a symmetric PSF, and the faint outer pixels no longer add their noise.
    weight = np.ones_like(patch)
    amplification = 1.0
    if gaussian and psf_sigma > 0.0:
        sw2 = psf_sigma * psf_sigma
        for _ in range(options.gaussian_iterations):
            ix = np.clip(np.rint(cx).astype(np.int64), r, w - r - 1)
            iy = np.clip(np.rint(cy).astype(np.int64), r, h - r - 1)
            patch = signal[iy[:, None] + wy.ravel()[None, :], ix[:, None] + wx.ravel()[None, :]]
            patch = patch.astype(np.float64)
            gx = (ix[:, None] + wx_f[None, :]) - cx[:, None]
            gy = (iy[:, None] + wy_f[None, :]) - cy[:, None]
            weight = np.exp(-(gx * gx + gy * gy) / (2.0 * sw2))
            fg = (patch * weight).sum(axis=1)
            good_g = fg > 0.0
            safe_g = np.where(good_g, fg, 1.0)
            cx = np.where(good_g, cx + (patch * weight * gx).sum(axis=1) / safe_g, cx)
            cy = np.where(good_g, cy + (patch * weight * gy).sum(axis=1) / safe_g, cy)
            good &= good_g
        flux = patch.sum(axis=1)
        # The weights follow the estimate: the fixed point amplifies the noise of one weighted
        # mean by 1 / (1 - s_p^2 / (s_p^2 + s_w^2)) = 2 for s_w = s_p.
        amplification = 2.0

    var_pix = np.full_like(patch, var_bg)
    if options.gain_e_per_dn is not None:
        var_pix += np.maximum(patch, 0.0) / options.gain_e_per_dn
    dxp = (ix[:, None] + wx_f[None, :]) - cx[:, None]
    dyp = (iy[:, None] + wy_f[None, :]) - cy[:, None]
    fw = (patch * weight).sum(axis=1)
    f2 = np.where(good & (fw > 0.0), fw, 1.0) ** 2 / amplification**2
    wvar = weight * weight * var_pix
    cxx = (dxp * dxp * wvar).sum(axis=1) / f2
    cyy = (dyp * dyp * wvar).sum(axis=1) / f2
    cxy = (dxp * dyp * wvar).sum(axis=1) / f2
    snr = np.where(good, flux / np.sqrt(var_pix.sum(axis=1)), 0.0)

    valid = good & (snr > 0.0)
    idx = np.flatnonzero(valid)
    idx = idx[np.argsort(-flux[idx], kind="stable")][: options.max_stars]
    cov = np.empty((idx.size, 2, 2))
    cov[:, 0, 0] = cxx[idx]
    cov[:, 1, 1] = cyy[idx]
    cov[:, 0, 1] = cov[:, 1, 0] = cxy[idx]
    tr = cxx[idx] + cyy[idx]
    det = cxx[idx] * cyy[idx] - cxy[idx] ** 2
    lam_max = 0.5 * tr + np.sqrt(np.maximum(0.25 * tr * tr - det, 0.0))
    return Centroids(
        uv_px=np.stack((cx[idx], cy[idx]), axis=-1),
        cov_px2=cov,
        sigma_px=np.sqrt(lam_max),
        flux_dn=flux[idx],
        snr=snr[idx],
        peak_dn=peak_raw[idx],
        n_pixels=area[idx],
        saturated=sat[idx],
        background_dn=bg_median,
        noise_dn=noise,
        threshold_dn=threshold,
        n_components=n_comp,
        reason=None,
        saturated_fraction=sat_fraction,
        psf_sigma_px=psf_sigma,
        window_radius_px=r,
        **counts,
    )
