"""Veiling glare and stray light in the horizon camera, and the long star exposure at the
horizon pointing that it limits.

**Glare model** (`glare_signal`, `add_glare`; `HorizonRenderOptions.glare`). Light from the
sunlit terrain in the field does not all stay in its image: the lens scatters a part of it
over the whole sensor. Two terms, both of the scene in the field only:

* **veiling glare** (``veiling_glare_index``, 2 %): that fraction of the mean in-field
  irradiance spread uniformly over the image (the diffuse veil of the ISO 9358 veiling-glare
  index: ghost reflections between the surfaces, the barrel, the sensor's cover glass);
* **PSF wing** (``wing_fraction``, 1 %, ``wing_slope`` 2): a fraction of each pixel's light
  spread by a wide kernel ``K(theta) ~ (theta^2 + theta0^2)^(-slope / 2)`` (a Harvey-type
  scatter law: surface micro-roughness and contamination; slope 2, flat inside the shoulder
  ``wing_shoulder_rad`` 0.5 deg), normalised to ``wing_fraction`` within
  ``wing_max_rad`` (45 deg), convolved with the scene by FFT (on a grid coarser by the
  shoulder / 4, then interpolated: the kernel is smooth there). This term is what brightens
  the sky near the skyline; the veil sets the floor everywhere.

The direct image keeps ``1 - veiling_glare_index - wing_fraction`` of the light. Figures:
an **assumption**, typical of a small refractive lens with anti-reflection coatings, clean and
without a baffle (ISO 9358 indices of 1-3 % for photographic lenses; a few 0.1 % total
integrated scatter per surface for a handful of surfaces). A lens with the veil and the wing
used here measures an ISO veiling-glare index of about 2.8 % (the wing's share of a
field-filling source adds 0.75 x ``wing_fraction``). Not modelled: stray light from sources
outside the field (the Sun, terrain beyond the frame), ghost images of the Sun, blooming of the
saturated terrain into the sky (CMOS anti-blooming assumed).

**Radiometry of the long exposure** (`LongExposure`). Stars and terrain come from one photon
budget: a star of magnitude ``m`` gives ``star_zero_mag_e_per_s x 10^(-0.4 m)`` electrons per
second (default 2e6 e-/s at magnitude 0: the project's star images, `sim.scenario`, 2e4 e- in
0.01 s and 4e5 in 0.2 s), and a surface of reflectance ``I/F`` has the surface brightness
``V_sun + 2.5 log10(pi sr in arcsec^2) - 2.5 log10(I/F)`` = 1.07 - 2.5 log10(I/F)
V mag/arcsec^2 (the Sun's V = -26.76 at 1 au), so a pixel of solid angle ``Omega`` (the
camera's centre pixel, ``1 / (fx fy)`` sr) collects ``star_zero_mag_e_per_s x
10^(-0.4 SB) x Omega_arcsec2`` electrons per second. The renderer's radiance 1 (the
lunar-Lambert law's own reflectance factor) is ``terrain_i_over_f`` = 0.1 (the Moon's normal
albedo in V: mare 0.07-0.1, highlands 0.15-0.2; an assumption), i.e. 3.57 V mag/arcsec^2.
For the paper's camera (105 arcsec pixels) that is 8e8 e-/s per pixel: the terrain saturates
the 19,000 e- full well in 25 us, and 2 % of half a field of it puts ~8e6 e-/s into every sky
pixel. The horizon image's own exposure (`HorizonRenderOptions.exposure_e` = 8000 e- per unit
radiance) is not on this scale: it is a nominal, well-exposed image (its "0.01 s" would be
about 10 us with these figures).

**The long exposure** (`render_long_exposure`): the horizon view rendered noise-free with the
terrain at this radiometry, the glare added, the catalogue stars above the skyline drawn with
the PSF (those behind the terrain left out), then the sensor (`render_horizon.read_out`:
shot and read noise, full well, DN). With ``max_sky_fill`` set (default 0.5) the exposure is
shortened, as an auto-exposure would, until the brightest 1 % of the sky at least
``metering_angle_rad`` (2 deg) above the skyline (all the sky when none is that high) reaches
at most that fraction of the full well; None keeps the exposure asked for (the sky then
saturates wherever the glare fills the well).
"""

from __future__ import annotations

import math
from dataclasses import dataclass, field, replace

import numpy as np
from numpy.typing import ArrayLike, NDArray

from horizon_nav.core.camera import CameraModel
from horizon_nav.core.dem.terrain import Terrain
from horizon_nav.sim.render_horizon import (
    HorizonRenderOptions,
    RenderedHorizon,
    add_point_sources,
    read_out,
    render_horizon,
)

F64 = NDArray[np.float64]
F32 = NDArray[np.float32]

SUN_V_MAG = -26.76
"""The Sun's apparent V magnitude at 1 au (Willmer 2018)."""
ARCSEC2_PER_SR = (180.0 * 3600.0 / math.pi) ** 2
SB_UNIT_I_OVER_F = SUN_V_MAG + 2.5 * math.log10(math.pi * ARCSEC2_PER_SR)
"""Surface brightness (V mag/arcsec^2) of a surface with I/F = 1 lit by the Sun at 1 au."""


@dataclass(frozen=True)
class GlareOptions:
    """The lens's scatter (module doc; the figures are assumptions for a small refractive lens).

    ``veiling_glare_index`` (0.02): fraction of the mean in-field irradiance added uniformly.
    ``wing_fraction`` (0.01): fraction of each pixel's light in the wide PSF wing within
    ``wing_max_rad`` (45 deg). ``wing_slope`` (2): the wing falls as ``theta^-slope`` beyond
    ``wing_shoulder_rad`` (0.5 deg). ``downsample`` (None: the shoulder / 4 in pixels, at
    least 1): the grid of the FFT convolution, in pixels.
    """

    veiling_glare_index: float = 0.02
    wing_fraction: float = 0.01
    wing_slope: float = 2.0
    wing_shoulder_rad: float = math.radians(0.5)
    wing_max_rad: float = math.radians(45.0)
    downsample: int | None = None

    def __post_init__(self) -> None:
        for name in ("veiling_glare_index", "wing_fraction"):
            v = getattr(self, name)
            if not (math.isfinite(v) and 0.0 <= v < 0.5):
                raise ValueError(f"{name} must be in [0, 0.5), got {v!r}")
        if not 0.5 <= self.wing_slope <= 4.0:
            raise ValueError(f"wing_slope must be in [0.5, 4], got {self.wing_slope}")
        if not 0.0 < self.wing_shoulder_rad < self.wing_max_rad <= math.pi / 2:
            raise ValueError(
                "need 0 < wing_shoulder_rad < wing_max_rad <= pi / 2, got "
                f"{self.wing_shoulder_rad}, {self.wing_max_rad}"
            )
        if self.downsample is not None and self.downsample < 1:
            raise ValueError(f"downsample must be >= 1, got {self.downsample}")


def wing_normalisation(options: GlareOptions) -> float:
    """``c`` (sr^-1) with ``integral of c (theta^2 + theta0^2)^(-slope / 2) dOmega = 1`` over
    ``theta <= wing_max_rad`` (small-angle, flat sky: ``dOmega = 2 pi theta dtheta``)."""
    n = options.wing_slope
    a = options.wing_shoulder_rad**2
    b = options.wing_max_rad**2 + a
    if abs(n - 2.0) < 1e-12:
        integral = math.pi * math.log(b / a)
    else:
        e = 1.0 - 0.5 * n
        integral = math.pi * (b**e - a**e) / e
    return 1.0 / integral


def wing_kernel(shape: tuple[int, int], cell_rad: float, options: GlareOptions) -> F64:
    """The wing's kernel on a grid of ``cell_rad`` cells: (2 H - 1, 2 W - 1), centred, each
    cell the fraction of a source's wing light (``wing_fraction`` in all) it receives."""
    h, w = shape
    dy = np.arange(-(h - 1), h, dtype=np.float64)[:, None] * cell_rad
    dx = np.arange(-(w - 1), w, dtype=np.float64)[None, :] * cell_rad
    theta2 = dx * dx + dy * dy
    c = wing_normalisation(options)
    k = c * (theta2 + options.wing_shoulder_rad**2) ** (-0.5 * options.wing_slope)
    k *= cell_rad * cell_rad
    k[theta2 > options.wing_max_rad**2] = 0.0
    out: F64 = options.wing_fraction * k
    return out


def glare_signal(signal_e: ArrayLike, camera: CameraModel, options: GlareOptions) -> F64:
    """(H, W) electrons the lens scatters from ``signal_e`` (the in-field image, electrons per
    pixel; negative values count as 0) into every pixel: the veil plus the wing."""
    import cv2
    from scipy.signal import fftconvolve

    src = np.maximum(np.asarray(signal_e, dtype=np.float64), 0.0)
    h, w = src.shape
    ifov = 1.0 / math.sqrt(camera.fx_px * camera.fy_px)
    out = np.full((h, w), options.veiling_glare_index * float(src.mean()))
    if options.wing_fraction == 0.0:
        return out
    f = options.downsample or max(1, int(options.wing_shoulder_rad / ifov / 4.0))
    hd, wd = -(-h // f), -(-w // f)
    padded = np.zeros((hd * f, wd * f))
    padded[:h, :w] = src
    coarse = padded.reshape(hd, f, wd, f).mean(axis=(1, 3))
    wing = fftconvolve(coarse, wing_kernel((hd, wd), f * ifov, options), mode="same")
    wing = np.maximum(wing, 0.0)  # FFT round-off
    if f > 1:
        wing = np.asarray(
            cv2.resize(wing, (wd * f, hd * f), interpolation=cv2.INTER_LINEAR), dtype=np.float64
        )
    out += wing[:h, :w]
    return out


def add_glare(signal_e: ArrayLike, camera: CameraModel, options: GlareOptions) -> F64:
    """The image with the glare: the direct light less what is scattered, plus `glare_signal`."""
    s = np.asarray(signal_e, dtype=np.float64)
    keep = 1.0 - options.veiling_glare_index - options.wing_fraction
    out: F64 = s * keep + glare_signal(s, camera, options)
    return out


def terrain_e_per_s(camera: CameraModel, i_over_f: float, star_zero_mag_e_per_s: float) -> float:
    """Electrons per second in the centre pixel from terrain of reflectance ``i_over_f`` under
    the Sun at 1 au, on the stars' photon budget (module doc)."""
    if not i_over_f > 0.0:
        raise ValueError(f"i_over_f must be > 0, got {i_over_f}")
    sb = SB_UNIT_I_OVER_F - 2.5 * math.log10(i_over_f)
    omega_arcsec2 = ARCSEC2_PER_SR / (camera.fx_px * camera.fy_px)
    return float(star_zero_mag_e_per_s * 10.0 ** (-0.4 * sb) * omega_arcsec2)


@dataclass(frozen=True)
class LongExposure:
    """The long star exposure at the horizon pointing (module doc).

    ``exposure_s`` (1.0): asked for. ``star_zero_mag_e_per_s`` (2e6): electrons per second
    of a magnitude-0 star. ``terrain_i_over_f`` (0.1): I/F of the renderer's radiance 1.
    ``glare``: the lens's scatter (None: none; not a real lens). ``max_sky_fill`` (0.5):
    auto-exposure: the exposure is shortened until the brightest 1 % of the sky at least
    ``metering_angle_rad`` (2 deg) above the skyline is at most this fraction of the full
    well (None: as asked). ``star_limit_mag`` (8.5): fainter catalogue stars are not drawn.
    """

    exposure_s: float = 1.0
    star_zero_mag_e_per_s: float = 2.0e6
    terrain_i_over_f: float = 0.1
    glare: GlareOptions | None = field(default_factory=GlareOptions)
    max_sky_fill: float | None = 0.5
    metering_angle_rad: float = math.radians(2.0)
    star_limit_mag: float = 8.5

    def __post_init__(self) -> None:
        if not (math.isfinite(self.exposure_s) and self.exposure_s > 0.0):
            raise ValueError(f"exposure_s must be > 0, got {self.exposure_s}")
        if not self.star_zero_mag_e_per_s > 0.0 or not self.terrain_i_over_f > 0.0:
            raise ValueError("star_zero_mag_e_per_s and terrain_i_over_f must be > 0")
        if self.max_sky_fill is not None and not 0.0 < self.max_sky_fill <= 1.0:
            raise ValueError(f"max_sky_fill must be in (0, 1] or None, got {self.max_sky_fill}")
        if not self.metering_angle_rad >= 0.0:
            raise ValueError(f"metering_angle_rad must be >= 0, got {self.metering_angle_rad}")

    def star_electrons(self, mag: ArrayLike, exposure_s: float | None = None) -> F64:
        """Electrons of stars of magnitude ``mag`` in ``exposure_s`` (default: asked for)."""
        t = self.exposure_s if exposure_s is None else exposure_s
        out: F64 = self.star_zero_mag_e_per_s * t * 10.0 ** (-0.4 * np.asarray(mag, np.float64))
        return out


@dataclass(frozen=True, eq=False)
class LongExposureImage:
    """A rendered long exposure.

    ``image_dn`` (H, W) uint16. ``exposure_s``: the exposure taken (the auto-exposure's, at
    most the one asked for: ``requested_exposure_s``). ``signal_e`` (H, W): noise-free
    electrons (terrain, glare, stars; before the full well). ``glare_e`` (H, W): the glare's
    part. ``skyline_v_px`` (W,): the render's sub-pixel skyline (`RenderedHorizon`).
    ``stars_uv_px`` (K, 2), ``stars_mag`` (K,), ``stars_index`` (K,): the stars drawn (above
    the skyline, inside the image) and their rows in the arrays given. ``sky_saturated_fraction``:
    of the sky pixels above the skyline, those at the full well (noise-free).
    ``rendered``: the noise-free render (terrain radiance, ray status, the Sun in the camera).
    """

    image_dn: NDArray[np.uint16]
    exposure_s: float
    requested_exposure_s: float
    signal_e: F32
    glare_e: F32
    skyline_v_px: F64
    stars_uv_px: F64
    stars_mag: F64
    stars_index: NDArray[np.int64]
    sky_saturated_fraction: float
    rendered: RenderedHorizon


_BASE = HorizonRenderOptions()


def sky_rows_above(skyline_v_px: ArrayLike, height_px: int) -> F64:
    """(H, W) how far each pixel is above the skyline of its column (px, positive in the sky;
    -inf in columns without a skyline: treated as no sky)."""
    sky = np.asarray(skyline_v_px, dtype=np.float64)
    v = np.arange(height_px, dtype=np.float64)[:, None]
    out: F64 = np.where(np.isfinite(sky)[None, :], sky[None, :] - v, -np.inf)
    return out


def render_long_exposure(
    terrain: Terrain,
    *,
    camera: CameraModel,
    p_cam_body: ArrayLike,
    R_cam_from_body: ArrayLike,
    sun_dir_body: ArrayLike,
    stars_cam: ArrayLike,
    stars_mag: ArrayLike,
    rng: np.random.Generator,
    exposure: LongExposure = LongExposure(),
    base: HorizonRenderOptions = _BASE,
    rays_cam: F64 | None = None,
) -> LongExposureImage:
    """Render the long star exposure at the horizon pointing (module doc).

    ``stars_cam`` (N, 3): catalogue unit vectors in the camera frame (the caller rotates the
    catalogue with the true attitude); ``stars_mag`` (N,) their magnitudes. ``base``: the
    scene and sensor (its ``exposure_e`` and ``glare`` are replaced by the exposure's).
    """
    e = exposure
    v_cam = np.asarray(stars_cam, dtype=np.float64).reshape(-1, 3)
    mag = np.asarray(stars_mag, dtype=np.float64).reshape(-1)
    if mag.shape[0] != v_cam.shape[0]:
        raise ValueError(f"stars_mag has {mag.shape[0]} values for {v_cam.shape[0]} stars")
    t = e.exposure_s
    opts = replace(
        base,
        exposure_e=terrain_e_per_s(camera, e.terrain_i_over_f, e.star_zero_mag_e_per_s) * t,
        glare=None,
        noise=False,
    )
    r = render_horizon(terrain, camera=camera, p_cam_body=p_cam_body,
                       R_cam_from_body=R_cam_from_body, sun_dir_body=sun_dir_body, rng=rng,
                       options=opts, rays_cam=rays_cam)  # fmt: skip
    direct = r.signal_e.astype(np.float64)
    if e.glare is not None:
        glare = glare_signal(direct, camera, e.glare)
        signal = direct * (1.0 - e.glare.veiling_glare_index - e.glare.wing_fraction) + glare
    else:
        glare = np.zeros_like(direct)
        signal = direct
    h, w = camera.height_px, camera.width_px
    above = sky_rows_above(r.skyline_v_px, h)
    # No skyline in a column: sky where the pixel's ray missed the terrain.
    no_line = ~np.isfinite(r.skyline_v_px)
    if no_line.any():
        miss = r.ray_status != 1
        above[:, no_line] = np.where(miss[:, no_line], np.inf, -np.inf)

    scale = 1.0
    ifov = 1.0 / math.sqrt(camera.fx_px * camera.fy_px)
    if e.max_sky_fill is not None:
        metered = above >= max(e.metering_angle_rad / ifov, 1.0)
        if not metered.any():  # no sky that high (a hill fills the view): meter what sky there is
            metered = above >= 1.0
        if metered.any():
            level = float(np.percentile(signal[metered], 99.0))
            if level > 0.0:
                scale = min(1.0, e.max_sky_fill * base.full_well_e / level)

    front = v_cam[:, 2] > 0.05
    idx = np.flatnonzero(front & (mag <= e.star_limit_mag))
    uv, seen = camera.project_with_mask(v_cam[idx])
    inside = seen & (uv[:, 0] >= -0.5) & (uv[:, 0] <= w - 0.5)
    inside &= (uv[:, 1] >= -0.5) & (uv[:, 1] <= h - 0.5)
    idx, uv = idx[inside], uv[inside]
    col = np.clip(np.rint(uv[:, 0]).astype(np.int64), 0, w - 1)
    row = np.clip(np.rint(uv[:, 1]).astype(np.int64), 0, h - 1)
    sky_line = r.skyline_v_px[col]
    visible = np.where(np.isfinite(sky_line), uv[:, 1] < sky_line - 0.5, above[row, col] > 0)
    idx, uv = idx[visible], uv[visible]
    stars = np.column_stack((uv, e.star_electrons(mag[idx], t)))
    add_point_sources(signal, stars, base.psf_sigma_px)

    signal *= scale
    glare *= scale
    image = read_out(signal, base, rng)
    sky = above > 0
    sat = float(np.mean(signal[sky] >= base.full_well_e)) if sky.any() else 0.0
    return LongExposureImage(
        image_dn=image,
        exposure_s=t * scale,
        requested_exposure_s=t,
        signal_e=signal.astype(np.float32),
        glare_e=glare.astype(np.float32),
        skyline_v_px=r.skyline_v_px,
        stars_uv_px=uv,
        stars_mag=mag[idx],
        stars_index=idx.astype(np.int64),
        sky_saturated_fraction=sat,
        rendered=r,
    )
