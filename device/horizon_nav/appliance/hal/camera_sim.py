"""A simulated camera: renders what the device sees in the `SimWorld` at mid-exposure.

Scene (noise-free mean electrons per pixel for the exposure):

* the view entirely above the skyline (every border ray more than ``sky_margin_deg`` above
  the horizon at its azimuth): a Hipparcos star field (`sim.render_stars`);
* otherwise the horizon image by ray tracing the DEM (`sim.render_horizon`, lit by the Sun of
  the world's ephemeris), with the catalogue stars that stand above the terrain drawn into the
  black sky, as `sim.scenario` does.

Exposure model: every source is a rate, so the signal is proportional to ``exposure_s``: stars
``zero_mag_e_per_s * 10^(-0.4 m)`` e-/s, terrain ``radiance_e_per_s`` e-/s per unit radiance
of the renderer, a dark/stray-light background ``background_e_per_s`` per pixel, hot pixels
(a fixed set per camera) ``hot_pixel_e_per_s``. The defaults give `sim.scenario`'s images at
its exposures (0.2 s stars, 0.01 s horizon). One sensor for both: Poisson shot noise on the
electrons, Gaussian read noise ``read_noise_e``, clipping at ``full_well_e``, then analogue
``gain`` (x1 maps the full well to 65535 DN over ``bias_dn``, so x``g`` gives ``g`` times the
DN per electron and the ADC clips first), rounding and clipping to 16 bits. So a longer
exposure saturates more pixels, a shorter one is noisier relative to its signal, and a higher
gain brightens the image (DN, and read noise in DN) without adding electrons.

The attitude is the world's at mid-exposure (no motion blur: ``metadata["smear_px"]``, the
angular rate at mid-exposure times the exposure in pixels, says how much a real frame would
have smeared, for the state machine to reject such frames).
`capture` blocks on the world's clock until the frame is read out (start + exposure + readout;
instant with a manual `SimClock`). Rendering a 1024 x 1024 horizon takes about 2 s; use a
small camera model with the same FOV (``CameraModel.from_fov(width_px=256, ...)``) in tests.
"""

from __future__ import annotations

import contextlib
import logging
import math
from dataclasses import dataclass, field, replace
from typing import Literal

import numpy as np
from numpy.typing import NDArray

from horizon_nav.appliance.hal.base import Frame, HalError
from horizon_nav.appliance.hal.sim_world import SimWorld
from horizon_nav.core.frames import azimuth_elevation_enu
from horizon_nav.core.horizon.predict import HorizonOptions, horizon_profile
from horizon_nav.sim.render_horizon import HorizonRenderOptions, pixel_rays_cam, render_horizon
from horizon_nav.sim.render_stars import StarFieldOptions, render_star_field

log = logging.getLogger(__name__)
F64 = NDArray[np.float64]
ADC_MAX_DN = 65535

SkyMode = Literal["auto", "black", "bright"]


@dataclass(frozen=True)
class SimCameraOptions:
    """The simulated sensor and optics (see the module docstring for the exposure model).

    ``zero_mag_e_per_s`` (2e6): detected e-/s of a magnitude-0 star; ``star_limit_mag`` (7.5):
    fainter stars are not drawn; ``radiance_e_per_s`` (8e5): e-/s per unit rendered radiance;
    ``background_e_per_s`` (100): dark current and stray light, e-/s per pixel;
    ``psf_sigma_px`` (1.0): Gaussian PSF of stars and terrain; ``read_noise_e`` (3);
    ``full_well_e`` (20000, at most 65535); ``bias_dn`` (100); ``hot_pixel_fraction`` (1e-5) at
    ``hot_pixel_e_per_s`` (1e5); accepted ``exposure_s`` and ``gain`` ranges (requests outside
    are clamped, as sensor drivers do, and the frame carries the values used); ``readout_s``
    (0.03): time from the end of the exposure until the frame is returned; ``sky``: "auto"
    (black on the Moon, bright on Earth), "black" or "bright"; ``sky_margin_deg`` (0.5): the
    star-field renderer is used only when the whole view is this far above the skyline;
    ``star_margin_px`` (3): catalogue stars within this of the terrain are left out of horizon
    images; ``render``: the horizon renderer's options (its exposure, noise and PSF are set
    from these options); ``seed``: the noise and the hot pixels.
    """

    zero_mag_e_per_s: float = 2.0e6
    star_limit_mag: float = 7.5
    radiance_e_per_s: float = 8.0e5
    background_e_per_s: float = 100.0
    psf_sigma_px: float = 1.0
    read_noise_e: float = 3.0
    full_well_e: float = 20_000.0
    bias_dn: float = 100.0
    hot_pixel_fraction: float = 1e-5
    hot_pixel_e_per_s: float = 1.0e5
    min_exposure_s: float = 1e-5
    max_exposure_s: float = 10.0
    min_gain: float = 1.0
    max_gain: float = 16.0
    readout_s: float = 0.03
    sky: SkyMode = "auto"
    sky_margin_deg: float = 0.5
    star_margin_px: float = 3.0
    render: HorizonRenderOptions = field(default_factory=HorizonRenderOptions)
    seed: int = 0

    def __post_init__(self) -> None:
        for name in ("zero_mag_e_per_s", "radiance_e_per_s", "background_e_per_s",
                     "psf_sigma_px", "read_noise_e", "hot_pixel_e_per_s", "readout_s",
                     "sky_margin_deg", "star_margin_px"):  # fmt: skip
            value = getattr(self, name)
            if not (math.isfinite(value) and value >= 0.0):
                raise ValueError(f"{name} must be finite and >= 0, got {value!r}")
        if not 0.0 < self.full_well_e <= ADC_MAX_DN:
            raise ValueError(
                f"full_well_e must be in (0, {ADC_MAX_DN}] (the star renderer counts electrons "
                f"in 16 bits), got {self.full_well_e}"
            )
        if not 0.0 <= self.bias_dn < ADC_MAX_DN / 2:
            raise ValueError(f"bias_dn must be in [0, {ADC_MAX_DN // 2}), got {self.bias_dn}")
        if not 0.0 <= self.hot_pixel_fraction < 0.01:
            raise ValueError(
                f"hot_pixel_fraction must be in [0, 0.01), got {self.hot_pixel_fraction}"
            )
        if not 0.0 < self.min_exposure_s <= self.max_exposure_s:
            raise ValueError("need 0 < min_exposure_s <= max_exposure_s")
        if not 0.0 < self.min_gain <= self.max_gain:
            raise ValueError("need 0 < min_gain <= max_gain")
        if self.sky not in ("auto", "black", "bright"):
            raise ValueError(f"sky must be 'auto', 'black' or 'bright', got {self.sky!r}")

    @property
    def e_per_dn_unity(self) -> float:
        """Electrons per DN at gain 1 (the full well fills the 16 bits above the bias)."""
        return self.full_well_e / (ADC_MAX_DN - self.bias_dn)


class SimCamera:
    """`Camera` rendering the `SimWorld` (see the module docstring)."""

    name = "sim"

    def __init__(self, world: SimWorld, *, options: SimCameraOptions = SimCameraOptions()) -> None:
        self.world = world
        self.options = options
        self.camera = world.camera
        self._rng = np.random.default_rng(options.seed)
        h, w = self.camera.height_px, self.camera.width_px
        n_hot = int(self._rng.binomial(h * w, options.hot_pixel_fraction))
        flat = self._rng.choice(h * w, size=n_hot, replace=False)
        self.hot_pixels = np.stack(np.unravel_index(flat, (h, w)), axis=1).astype(np.int64)
        self._rays = pixel_rays_cam(self.camera)
        self._closed = False
        self.frames_taken = 0

    @property
    def sky(self) -> Literal["black", "bright"]:
        if self.options.sky != "auto":
            return self.options.sky
        return "bright" if self.world.body == "earth" else "black"

    def close(self) -> None:
        self._closed = True

    def saturated_dn(self, gain: float) -> int:
        """The DN at which pixels clip at this gain (the full well or the ADC, lower first)."""
        o = self.options
        full_well_dn = float(np.rint(o.full_well_e * (gain / o.e_per_dn_unity) + o.bias_dn))
        return min(ADC_MAX_DN, int(full_well_dn))

    def capture(self, *, exposure_s: float, gain: float) -> Frame:
        """One frame; ``exposure_s`` and ``gain`` are clamped to the sensor's ranges."""
        if self._closed:
            raise HalError("sim camera: capture() after close(); open a new SimCamera")
        if not (math.isfinite(exposure_s) and math.isfinite(gain)):
            raise ValueError(f"exposure_s and gain must be finite, got {exposure_s}, {gain}")
        o = self.options
        exp_s = min(max(float(exposure_s), o.min_exposure_s), o.max_exposure_s)
        g = min(max(float(gain), o.min_gain), o.max_gain)
        if (exp_s, g) != (exposure_s, gain):
            log.debug("sim camera: clamped exposure %g s gain %g to %g s, %g", exposure_s, gain,
                      exp_s, g)  # fmt: skip
        clock = self.world.clock
        t_start = clock.now_ns()
        t_mid = t_start + round(0.5 * exp_s * 1e9)
        R = self.world.R_cam_from_body(t_mid)
        # Rendering takes real seconds no camera spends: the sim's time waits for it.
        pause = getattr(clock, "paused", None)
        with pause() if pause is not None else contextlib.nullcontext():
            if self._sky_only(R):
                view, signal, n_stars = "stars", *self._star_scene(R, t_mid, exp_s)
            else:
                view, signal, n_stars = "horizon", *self._horizon_scene(R, t_mid, exp_s)
            image = self._sensor(signal, g, poisson_done=view == "stars")
        t_end = t_start + round((exp_s + o.readout_s) * 1e9)
        wait_s = (t_end - clock.now_ns()) * 1e-9
        if wait_s > 0:
            clock.sleep(wait_s)
        self.frames_taken += 1
        rate = float(np.linalg.norm(self.world.omega_imu_rad_s(np.array([t_mid]))[0]))
        ifov = self.camera.hfov_rad / self.camera.width_px
        return Frame(
            image=image,
            t_ns=t_mid,
            exposure_s=exp_s,
            gain=g,
            saturated_dn=self.saturated_dn(g),
            metadata={
                "backend": "sim",
                "view": view,
                "stars_drawn": n_stars,
                "smear_px": rate * exp_s / ifov,
                "requested_exposure_s": float(exposure_s),
                "requested_gain": float(gain),
                "frame_index": self.frames_taken - 1,
            },
        )

    # ---- scene ------------------------------------------------------------------------------

    def _sky_only(self, R_cam_from_body: F64) -> bool:
        """True when every border ray is ``sky_margin_deg`` above the skyline at its azimuth."""
        r = self._rays
        n = 32
        rows = np.linspace(0, r.shape[0] - 1, n).round().astype(int)
        cols = np.linspace(0, r.shape[1] - 1, n).round().astype(int)
        border = np.concatenate((r[0, cols], r[-1, cols], r[rows, 0], r[rows, -1]))
        enu = (border @ R_cam_from_body) @ self.world.observer.R_enu_from_body.T
        az, el = azimuth_elevation_enu(enu)
        bound = self.world.max_horizon_elevation_rad(az)
        return bool(np.all(el > bound + math.radians(self.options.sky_margin_deg)))

    def _star_scene(self, R_cam_from_body: F64, t_ns: int, exp_s: float) -> tuple[F64, int]:
        """Shot-noised electrons (H, W) of the star field (render_stars counts them at unity
        gain; the sensor stage below adds read noise and the rest)."""
        o = self.options
        sky_e = o.background_e_per_s * exp_s
        if self.sky == "bright":
            sky_e += o.render.sky_radiance * o.radiance_e_per_s * exp_s
        R_cam_from_icrs = R_cam_from_body @ self.world.R_body_from_icrs(t_ns)
        star_options = StarFieldOptions(
            zero_mag_photons=o.zero_mag_e_per_s * exp_s,
            limit_mag=o.star_limit_mag,
            psf_sigma_px=o.psf_sigma_px,
            background_e=sky_e,
            read_noise_e=0.0,
            gain_e_per_dn=1.0,
            full_well_e=float(ADC_MAX_DN),
            hot_pixel_fraction=0.0,
        )
        field_ = render_star_field(self.world.catalog, self.camera, R_cam_from_icrs, t_ns=t_ns,
                                   rng=self._rng, options=star_options)  # fmt: skip
        electrons = field_.image.astype(np.float64)
        hot = self._rng.poisson(o.hot_pixel_e_per_s * exp_s, len(self.hot_pixels))
        electrons[self.hot_pixels[:, 0], self.hot_pixels[:, 1]] += hot
        return electrons, len(field_.hip)

    def _sky_stars(self, R_cam_from_body: F64, t_ns: int, exp_s: float) -> F64:
        """(K, 3) u, v, electrons of the catalogue stars in the image that stand more than
        ``star_margin_px`` above the terrain at their azimuth."""
        o, cam, world = self.options, self.camera, self.world
        cat = world.catalog.brighter_than(o.star_limit_mag)
        v_body = cat.unit_vectors_icrs(t_ns) @ world.R_body_from_icrs(t_ns).T
        v_cam = v_body @ R_cam_from_body.T
        front = v_cam[:, 2] > 0.05
        uv, seen = cam.project_with_mask(v_cam[front])
        inside = seen & cam.in_image(uv, margin_px=-2.0)
        if not inside.any():
            return np.zeros((0, 3))
        uv = uv[inside]
        mag = cat.mag[front][inside]
        az, el = azimuth_elevation_enu(v_body[front][inside] @ world.observer.R_enu_from_body.T)
        prof = horizon_profile(world.terrain, world.observer, az, HorizonOptions())
        horizon_el = np.where(prof.ok, prof.elevation_rad, -math.pi / 2)
        margin = o.star_margin_px * cam.hfov_rad / cam.width_px
        above = el > horizon_el + margin
        flux = o.zero_mag_e_per_s * exp_s * 10.0 ** (-0.4 * mag[above])
        out: F64 = np.column_stack((uv[above], flux))
        return out

    def _horizon_scene(self, R_cam_from_body: F64, t_ns: int, exp_s: float) -> tuple[F64, int]:
        """Mean electrons (H, W) of the ray-traced horizon with the stars in its sky."""
        o, world = self.options, self.world
        stars = self._sky_stars(R_cam_from_body, t_ns, exp_s) if self.sky == "black" else None
        render_options = replace(
            o.render,
            sky=self.sky,
            psf_sigma_px=o.psf_sigma_px,
            exposure_e=max(o.radiance_e_per_s * exp_s, 1e-12),
            noise=False,
        )
        rendered = render_horizon(
            world.terrain,
            camera=self.camera,
            p_cam_body=world.observer.p_body,
            R_cam_from_body=R_cam_from_body,
            sun_dir_body=world.sun_dir_body(t_ns),
            rng=self._rng,
            options=render_options,
            stars_px_e=stars,
            rays_cam=self._rays,
        )
        signal = rendered.signal_e.astype(np.float64) + o.background_e_per_s * exp_s
        signal[self.hot_pixels[:, 0], self.hot_pixels[:, 1]] += o.hot_pixel_e_per_s * exp_s
        return signal, 0 if stars is None else len(stars)

    # ---- sensor -----------------------------------------------------------------------------

    def _sensor(self, signal_e: F64, gain: float, *, poisson_done: bool) -> NDArray[np.uint16]:
        """Electrons (H, W) -> uint16 DN: shot noise (unless already drawn), read noise, full
        well, gain, bias, rounding, 16-bit clipping."""
        o, rng = self.options, self._rng
        e = signal_e if poisson_done else rng.poisson(np.maximum(signal_e, 0.0)).astype(np.float64)
        e = e + rng.normal(0.0, o.read_noise_e, e.shape)
        e = np.minimum(e, o.full_well_e)
        dn = e * (gain / o.e_per_dn_unity) + o.bias_dn
        out: NDArray[np.uint16] = np.clip(np.rint(dn), 0, ADC_MAX_DN).astype(np.uint16)
        return out
