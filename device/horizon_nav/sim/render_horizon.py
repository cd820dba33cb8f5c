"""Render a 16-bit horizon image by ray tracing the DEM for every pixel.

Pipeline (`render_horizon`):

1. **Geometry.** Every pixel centre is unprojected through the camera model (distortion
   included) to a ray, rotated into the body frame and marched to its first terrain hit with the
   core kernel `first_hit` (the function the horizon prediction bisects with). Two exact
   shortcuts: a ray stops where it has cleared the highest terrain (on a sphere without
   refraction), and a ray more than two pixels above the horizon at its azimuth (a sweep,
   `horizon_profile`, four azimuths per pixel across the image) is sky without marching
   (``skip_sky``; the image is identical without it, only slower).
2. **Skyline to sub-pixel.** Along each column, where one pixel centre hits and the next
   does not, the boundary is bisected between the two rays (``edge_iterations`` halvings, 2^-16
   px by default). The per-column boundaries are returned as ``skyline_v_px``: the render's
   own sub-pixel truth (it agrees with `predict_camera_horizon` to about 1e-3 px).
3. **Shading.** McEwen's lunar-Lambert law (default; McEwen 1991, with his phase polynomial
   L(g) = 1 - 0.019 g + 2.42e-4 g^2 - 1.46e-6 g^3, g in degrees) or Lommel–Seeliger
   (``reflectance="lommel_seeliger"``: mu0 / (mu0 + mu)), times ``albedo``. mu0 and mu are the
   cosines of incidence and emission on the DEM's normal (central differences over one DEM
   pixel). Attached shadow where mu0 <= 0; cast shadow where a ray from the hit point (lifted
   ``shadow_lift_m``) towards the Sun hits the terrain, marched coarser
   (``shadow_step_fraction`` DEM pixels per step, no sub-step search).
4. **Sky.** Black on the Moon; ``sky="bright"`` gives a uniform sky of ``sky_radiance`` (Earth),
   and ``haze_visibility_m`` > 0 veils the terrain with it by distance (Koschmieder's aerial
   perspective: the contrast falls to 2 % at the visibility), as distant ridges look on Earth.
5. **Optics.** The scene is taken as constant over each pixel cell (the radiance at its
   centre) except where the skyline splits a cell: its two pieces are sky and the terrain of
   the neighbouring pixel. A Gaussian PSF (``psf_sigma_px``) blurs that scene exactly and each
   pixel integrates the result: per column, the discrete kernel of a blurred unit cell plus the
   closed-form correction for the split cell; then per row (the PSF is separable). So the edge
   in the image is the one a continuous Gaussian blur of the true silhouette gives, not a
   staircase of whole pixels. ``psf_sigma_px=0`` gives plain box coverage of the split cells.
6. **Sensor.** Electrons (``exposure_e`` per unit radiance), Poisson shot noise, Gaussian read
   noise, full well, gain and bias to DN, rounding and clipping to uint16 (`read_out`). Point
   sources (stars) are added as PSF spots integrated over the pixels before the noise. All
   randomness comes from the ``rng`` passed in.
7. **Glare** (``glare``, off by default; `sim.render_glare`): a lens's veiling glare and the
   wide wing of its PSF scatter the lit terrain's light into the sky, added to the signal after
   the PSF and before the stars. The long star exposure at the horizon
   (`render_glare.render_long_exposure`) turns it on.

The Sun is a body-frame unit vector (from the Moon towards the Sun); `sun_direction_body`
computes it from a UTC time with astropy and lunarsky (MCMF = the MOON_ME frame of GLD100/LOLA).
"""

from __future__ import annotations

import math
from dataclasses import dataclass, field
from typing import TYPE_CHECKING, Literal

import numpy as np
from numpy.typing import ArrayLike, NDArray
from scipy.special import erf

from horizon_nav.core.camera import CameraModel
from horizon_nav.core.dem.terrain import Terrain
from horizon_nav.core.frames import R_enu_from_body_radial
from horizon_nav.core.horizon.predict import HorizonOptions, horizon_profile, observer_at
from horizon_nav.core.raytrace import RayMarchOptions
from horizon_nav.sim import render_kernels as _rk

if TYPE_CHECKING:
    from horizon_nav.sim.render_glare import GlareOptions

F64 = NDArray[np.float64]
F32 = NDArray[np.float32]
U16 = NDArray[np.uint16]

Reflectance = Literal["lunar_lambert", "lommel_seeliger"]
Sky = Literal["black", "bright"]


@dataclass(frozen=True)
class HorizonRenderOptions:
    """How a horizon image is rendered (see the module docstring for the pipeline).

    reflectance: "lunar_lambert" (McEwen, default) or "lommel_seeliger". albedo: multiplies
    the law (1.0: the law's own reflectance factor). ambient: radiance added to every terrain
    pixel (earthshine / multiple scattering; 0 on the Moon by default).
    sky: "black" (Moon) or "bright" (Earth: uniform ``sky_radiance``). haze_visibility_m:
    meteorological visibility of the aerial-perspective veil (0: none, the Moon).
    shadows: cast shadows by a second ray to the Sun, ``shadow_step_fraction`` DEM pixels per
    step, out to ``shadow_max_range_m``, from ``shadow_lift_m`` above the hit point; one test per
    1 / ``shadow_memo_per_dem_px`` of a DEM pixel is reused by every hit in it (0: one per
    pixel).
    skip_sky: rays more than two pixels above the horizon of a sweep (`horizon_profile`) at
    their azimuth are sky without marching (same image, several times faster).
    antialias: place the skyline to sub-pixel (``edge_iterations`` halvings) and split its
    cells; False leaves whole pixels (and ``skyline_v_px`` NaN).
    psf_sigma_px: Gaussian PSF sigma (0: none). exposure_e: electrons for radiance 1.
    read_noise_e: Gaussian read noise (electrons RMS). full_well_e: saturation.
    gain_e_per_dn, bias_dn: electrons -> DN. noise: False gives the noise-free image (still
    rounded to DN). march: the rays' `RayMarchOptions` (the prediction's defaults).
    glare: `render_glare.GlareOptions` (veiling glare and the PSF's wide wing, scattered from
    the scene into the whole image), or None (default: no glare, the short horizon exposure).
    """

    reflectance: Reflectance = "lunar_lambert"
    albedo: float = 1.0
    ambient: float = 0.0
    sky: Sky = "black"
    sky_radiance: float = 1.2
    haze_visibility_m: float = 0.0
    shadows: bool = True
    shadow_step_fraction: float = 2.0
    shadow_max_range_m: float = 60_000.0
    shadow_lift_m: float = 0.5
    shadow_memo_per_dem_px: int = 2
    antialias: bool = True
    skip_sky: bool = True
    edge_iterations: int = 16
    psf_sigma_px: float = 0.7
    exposure_e: float = 8000.0
    read_noise_e: float = 5.0
    full_well_e: float = 19_000.0
    gain_e_per_dn: float = 0.3
    bias_dn: float = 100.0
    noise: bool = True
    march: RayMarchOptions = field(default_factory=RayMarchOptions)
    glare: GlareOptions | None = None

    def __post_init__(self) -> None:
        if self.reflectance not in ("lunar_lambert", "lommel_seeliger"):
            raise ValueError(
                f"reflectance must be 'lunar_lambert' or 'lommel_seeliger', got "
                f"{self.reflectance!r}"
            )
        if self.sky not in ("black", "bright"):
            raise ValueError(f"sky must be 'black' or 'bright', got {self.sky!r}")
        for name in ("albedo", "ambient", "sky_radiance", "psf_sigma_px", "read_noise_e",
                     "haze_visibility_m"):  # fmt: skip
            value = getattr(self, name)
            if not (math.isfinite(value) and value >= 0.0):
                raise ValueError(f"{name} must be finite and >= 0, got {value!r}")
        for name in ("exposure_e", "full_well_e", "gain_e_per_dn", "shadow_step_fraction"):
            value = getattr(self, name)
            if not (math.isfinite(value) and value > 0.0):
                raise ValueError(f"{name} must be finite and > 0, got {value!r}")
        if not self.shadow_max_range_m > 0.0 or not self.shadow_lift_m >= 0.0:
            raise ValueError("shadow_max_range_m must be > 0 and shadow_lift_m >= 0")
        if not 0 <= self.shadow_memo_per_dem_px <= 16:
            raise ValueError(
                f"shadow_memo_per_dem_px must be in [0, 16], got {self.shadow_memo_per_dem_px}"
            )
        if not 1 <= self.edge_iterations <= 40:
            raise ValueError(f"edge_iterations must be in [1, 40], got {self.edge_iterations}")
        if not 0.0 <= self.bias_dn < 65535.0:
            raise ValueError(f"bias_dn must be in [0, 65535), got {self.bias_dn}")


@dataclass(frozen=True)
class RenderedHorizon:
    """A rendered horizon image with its truth.

    image_dn: (H, W) uint16, the image as the sensor reads it. signal_e: (H, W) float32, the
    noise-free electrons after the PSF (before full well). radiance: (H, W) float32 before the
    PSF. hit_range_m: (H, W) float32 range of each pixel centre's hit (NaN: sky).
    ray_status: (H, W) int8 per pixel centre: 1 hit, 0 miss within range, -1 left the DEM.
    skyline_v_px: (W,) the first sky-to-terrain boundary from the top of each column (row
    coordinate, pixel-centre convention, as imaged), NaN where the column has none (all sky,
    or terrain from the top row). sun_cam: the Sun's unit direction in the camera frame.
    """

    image_dn: NDArray[np.uint16]
    signal_e: F32
    radiance: F32
    hit_range_m: F32
    ray_status: NDArray[np.int8]
    skyline_v_px: F64
    sun_cam: F64
    options: HorizonRenderOptions


def pixel_rays_cam(camera: CameraModel) -> F64:
    """(H, W, 3) unnormalised camera-frame rays (x, y, 1) of every pixel centre (undistorted)."""
    u, v = np.meshgrid(
        np.arange(camera.width_px, dtype=np.float64),
        np.arange(camera.height_px, dtype=np.float64),
    )
    xy = camera.pixel_to_normalized(np.stack((u, v), axis=-1))
    rays = np.empty((camera.height_px, camera.width_px, 3))
    rays[..., :2] = xy
    rays[..., 2] = 1.0
    return rays


def _unit(v: ArrayLike, name: str) -> F64:
    a = np.asarray(v, dtype=np.float64).reshape(3)
    n = float(np.linalg.norm(a))
    if not (math.isfinite(n) and n > 0.0):
        raise ValueError(f"{name} must be a finite non-zero 3-vector, got {a.tolist()}")
    out: F64 = a / n
    return out


def first_skyline(status: NDArray[np.int8], edges: F64) -> F64:
    """Per column, the first sky -> terrain boundary from the top (NaN if none / from row 0)."""
    w = status.shape[1]
    hit = status == 1
    down = ~hit[:-1] & hit[1:]  # sky at v, terrain at v + 1
    has = down.any(axis=0) & ~hit[0]
    first = np.argmax(down, axis=0)
    # The first sky -> terrain transition of a column whose top row is sky: all sky above it.
    out = np.full(w, np.nan)
    cols = np.flatnonzero(has)
    out[cols] = edges[first[cols], cols]
    return out


def add_point_sources(signal: F64, stars: F64, sigma_px: float) -> None:
    """Add point sources (N, 3: u, v, electrons) to ``signal`` in place, as Gaussian spots of
    ``sigma_px`` (at least 0.3 px) integrated over the pixels."""
    h, w = signal.shape
    s = max(sigma_px, 0.3)
    r = max(3, math.ceil(5.0 * s))
    k = np.arange(-r, r + 1, dtype=np.float64)
    for u0, v0, flux in stars:
        if not (math.isfinite(u0) and math.isfinite(v0) and flux > 0.0):
            continue
        iu, iv = round(u0), round(v0)
        cu = iu + k
        cv = iv + k
        pu = 0.5 * (
            erf((cu + 0.5 - u0) / (s * math.sqrt(2.0)))
            - erf((cu - 0.5 - u0) / (s * math.sqrt(2.0)))
        )
        pv = 0.5 * (
            erf((cv + 0.5 - v0) / (s * math.sqrt(2.0)))
            - erf((cv - 0.5 - v0) / (s * math.sqrt(2.0)))
        )
        ok_u = (cu >= 0) & (cu < w)
        ok_v = (cv >= 0) & (cv < h)
        if not ok_u.any() or not ok_v.any():
            continue
        stamp = flux * np.outer(pv[ok_v], pu[ok_u])
        signal[np.ix_(cv[ok_v].astype(int), cu[ok_u].astype(int))] += stamp


def _horizon_table(
    terrain: Terrain,
    camera: CameraModel,
    O: F64,
    R_cam_from_body: F64,
    rays: F64,
    o: HorizonRenderOptions,
) -> tuple[F64, float, float, F64, float]:
    """The horizon (sweep) across the image's azimuths, so that rays well above it need no
    march: (R_enu_from_body, first azimuth, step, elevations, margin); an empty table when the
    image's azimuths span more than 180 deg (looking near the zenith) or skip_sky is off."""
    E = np.ascontiguousarray(R_enu_from_body_radial(O))
    none = (E, 0.0, 1.0, np.zeros(0), 0.0)
    if not o.skip_sky:
        return none
    ifov = camera.hfov_rad / camera.width_px
    border = np.concatenate((rays[0], rays[-1], rays[:, 0], rays[:, -1]))
    enu = (border @ R_cam_from_body) @ E.T  # camera -> body -> ENU, rows
    az = np.arctan2(enu[:, 0], enu[:, 1])
    boresight = E @ R_cam_from_body[2]
    az_c = math.atan2(boresight[0], boresight[1])
    rel = np.angle(np.exp(1j * (az - az_c)))
    lo, hi = float(rel.min()), float(rel.max())
    if hi - lo > math.pi or np.hypot(boresight[0], boresight[1]) < 0.2:
        return none
    az_step = 0.25 * ifov
    n = math.ceil((hi - lo) / az_step) + 7
    az0 = az_c + lo - 3.0 * az_step
    obs = observer_at(terrain, O)
    prof = horizon_profile(
        terrain,
        obs,
        np.mod(az0 + az_step * np.arange(n), 2.0 * math.pi),
        HorizonOptions(method="sweep", march=o.march),
    )
    table = np.where(prof.ok, prof.elevation_rad, np.inf)
    return E, az0, az_step, np.ascontiguousarray(table), 2.0 * ifov + 1e-4


def render_horizon(
    terrain: Terrain,
    *,
    camera: CameraModel,
    p_cam_body: ArrayLike,
    R_cam_from_body: ArrayLike,
    sun_dir_body: ArrayLike,
    rng: np.random.Generator,
    options: HorizonRenderOptions = HorizonRenderOptions(),
    stars_px_e: ArrayLike | None = None,
    rays_cam: F64 | None = None,
) -> RenderedHorizon:
    """Render the horizon image a camera at ``p_cam_body`` (body frame, metres) with attitude
    ``R_cam_from_body`` sees, lit by the Sun in direction ``sun_dir_body`` (unit vector, body
    frame, towards the Sun).

    ``stars_px_e``: optional (N, 3) point sources (u_px, v_px, electrons), drawn with the PSF.
    ``rays_cam``: the camera's `pixel_rays_cam`, to reuse across renders of one camera.
    Deterministic for a given ``rng`` state.
    """
    O = np.ascontiguousarray(np.asarray(p_cam_body, dtype=np.float64).reshape(3))
    R = np.asarray(R_cam_from_body, dtype=np.float64).reshape(3, 3)
    if not np.allclose(R @ R.T, np.eye(3), atol=1e-9) or np.linalg.det(R) < 0:
        raise ValueError("R_cam_from_body must be a proper rotation matrix")
    R_body_from_cam = np.ascontiguousarray(R.T)
    sun = np.ascontiguousarray(_unit(sun_dir_body, "sun_dir_body"))
    rays = pixel_rays_cam(camera) if rays_cam is None else rays_cam
    if rays.shape != (camera.height_px, camera.width_px, 3):
        raise ValueError(f"rays_cam has shape {rays.shape}, expected the camera's (H, W, 3)")
    rays = np.ascontiguousarray(rays, dtype=np.float64)
    o = options
    m = o.march
    h, w = camera.height_px, camera.width_px
    T = terrain.packed
    d = np.empty(3)
    hit_t = np.empty((h, w))
    status = np.empty((h, w), dtype=np.int8)
    step = m.step_m(terrain)
    k = m.refraction_k(terrain)
    hmax = max(float(np.nanmax(layer.heights_m)) for layer in terrain.layers) + 1.0
    E, az0, az_step, table, margin = _horizon_table(terrain, camera, O, R, rays, o)
    _rk.trace_pixels(
        O,
        R_body_from_cam,
        rays,
        step,
        m.max_range_m,
        k,
        m.substeps,
        hmax,
        E,
        az0,
        az_step,
        table,
        margin,
        T,
        d,
        hit_t,
        status,
    )

    edges = np.full((h, w), np.nan)
    _rk.skyline_crossings(
        O,
        R_body_from_cam,
        rays,
        status,
        step,
        m.max_range_m,
        k,
        m.substeps,
        hmax,
        T,
        d,
        o.edge_iterations,
        edges,
    )

    memo_sub = o.shadow_memo_per_dem_px
    rows0, cols0 = terrain.layers[0].shape
    memo = np.full(
        (rows0 * memo_sub + 1, cols0 * memo_sub + 1) if memo_sub else (1, 1), -1, np.int8
    )
    sky_level = 0.0 if o.sky == "black" else o.sky_radiance
    radiance = np.full((h, w), sky_level)
    _rk.shade_hits(
        O,
        R_body_from_cam,
        rays,
        status,
        hit_t,
        sun,
        0 if o.reflectance == "lommel_seeliger" else 1,
        o.albedo,
        terrain.pixel_size_m,
        o.shadows,
        o.shadow_step_fraction * terrain.pixel_size_m,
        o.shadow_max_range_m,
        o.shadow_lift_m,
        hmax,
        memo_sub,
        memo,
        T,
        d,
        np.empty(3),
        radiance,
    )
    if o.ambient > 0.0:
        radiance[status == 1] += o.ambient
    if o.haze_visibility_m > 0.0:
        hit = status == 1
        tau = np.exp(-3.912 * hit_t[hit] / o.haze_visibility_m)
        radiance[hit] = radiance[hit] * tau + sky_level * (1.0 - tau)
    sky = np.full((h, w), sky_level)
    if not o.antialias:
        edges[:] = np.nan
    if o.psf_sigma_px > 0.0:
        radius = max(1, math.ceil(4.0 * o.psf_sigma_px + 0.5))
        blurred = _rk.blur_columns_with_edges(radiance, status, edges, sky, o.psf_sigma_px, radius)
        signal = _rk.blur_rows(blurred, o.psf_sigma_px, radius) * o.exposure_e
    else:
        signal = _rk.antialias_columns(radiance, status, edges, sky) * o.exposure_e
    if o.glare is not None:
        from horizon_nav.sim.render_glare import add_glare

        signal = add_glare(signal, camera, o.glare)
    if stars_px_e is not None:
        stars = np.asarray(stars_px_e, dtype=np.float64).reshape(-1, 3)
        add_point_sources(signal, stars, o.psf_sigma_px)
    dn = read_out(signal, o, rng)
    skyline = first_skyline(status, edges) if o.antialias else np.full(w, np.nan)
    return RenderedHorizon(
        image_dn=dn,
        signal_e=signal.astype(np.float32),
        radiance=radiance.astype(np.float32),
        hit_range_m=hit_t.astype(np.float32),
        ray_status=status,
        skyline_v_px=skyline,
        sun_cam=R @ sun,
        options=o,
    )


def read_out(signal_e: F64, options: HorizonRenderOptions, rng: np.random.Generator) -> U16:
    """The sensor (step 6 of the module doc): ``signal_e`` (H, W) noise-free electrons ->
    Poisson shot noise and Gaussian read noise (when ``options.noise``), the full well, gain
    and bias, rounded and clipped to uint16 DN."""
    o = options
    electrons = signal_e
    if o.noise:
        electrons = rng.poisson(np.maximum(signal_e, 0.0)).astype(np.float64)
        electrons += rng.normal(0.0, o.read_noise_e, size=signal_e.shape)
    electrons = np.minimum(electrons, o.full_well_e)
    dn: U16 = np.clip(np.rint(electrons / o.gain_e_per_dn + o.bias_dn), 0, 65535).astype(np.uint16)
    return dn


def sun_direction_body(t_ns: int, body: str = "moon", observer_body_m: F64 | None = None) -> F64:
    """The Sun's direction (from the body's centre, or the observer), body frame
    (`core.stars.frames`)."""
    from horizon_nav.core.stars.frames import sun_direction_body as _sun

    return _sun(int(t_ns), body, observer_body_m)


def sun_direction_from_enu(
    R_enu_from_body: ArrayLike, azimuth_rad: float, elevation_rad: float
) -> F64:
    """Body-frame unit vector towards a Sun at (azimuth, elevation) in a local ENU frame."""
    from horizon_nav.core.frames import direction_enu

    R = np.asarray(R_enu_from_body, dtype=np.float64).reshape(3, 3)
    out: F64 = R.T @ direction_enu(azimuth_rad, elevation_rad)
    return out
