"""Optics calculator: FOV and IFOV from sensor and lens, pixel footprint at range, and a
photon-budget estimate of the limiting star magnitude for an exposure.

Geometry (pinhole, distortion ignored): a sensor of ``width_px x height_px`` pixels of pitch
``p`` behind a lens of focal length ``f`` sees ``FOV = 2 atan(n p / 2 f)`` across ``n`` pixels
and one pixel subtends ``IFOV = p / f`` at the centre (`fov`, `Optics.ifov_rad`). A pixel at
slant range ``R`` covers ``R IFOV`` across the line of sight and ``R IFOV / sin(g)`` along the
ground at grazing angle ``g`` (`pixel_footprint`).

Limiting magnitude (`limiting_magnitude`), a photon budget with a Vega zero point:

- star signal ``S = F0 10^(-0.4 V) A tau QE dlambda t eta`` electrons, with ``F0`` the photon
  flux density of a V = 0 star (`VEGA_V0_PHOTONS_M2_S_NM`, from Bessell's 3.63e-11 W m^-2 nm^-1
  at 545 nm), ``A = pi (f / 2N)^2`` the entrance pupil, ``tau`` the lens transmission, ``QE``
  the band-averaged quantum efficiency, ``dlambda`` the pass band (400-700 nm behind the HQ
  camera's IR-cut filter: 300 nm), ``t`` the exposure and ``eta`` the fraction of the PSF
  inside the ``n_pix`` pixels summed (the PSF is spread over a few pixels for a sub-pixel
  centroid);
- noise ``sqrt(S + n_pix (B t + D t + RN^2))`` with sky background ``B`` per pixel (the Moon's
  sky is black: 0; an Earth night sky is given as a surface brightness in V mag/arcsec^2, e.g.
  21 dark site, 18 suburban), dark current ``D`` and read noise ``RN``;
- the limiting magnitude is the V where ``S / noise`` equals the threshold (5 by default),
  solved in closed form from the quadratic in ``S``.

The flat-spectrum treatment (a star's V flux density across the whole band) is good to a few
tenths of a magnitude for Sun-like stars; hotter and cooler stars differ by more. Use it to
compare designs and exposures, not as a calibrated sensitivity.

Stars above a sunlit skyline (`glare_limited_magnitude`): the lens scatters the terrain's
light into the sky (`GlareModel`, the renderer's `sim.render_glare` model: a uniform veil of
``veiling_glare_index`` of the mean in-field irradiance plus a PSF wing falling as
``theta^-slope``; the figures are assumptions for a small refractive lens). With terrain of
reflectance ``I/F`` (surface brightness ``V_sun + 2.5 log10(pi sr in arcsec^2) - 2.5
log10(I/F)`` = 1.07 - 2.5 log10(I/F) mag/arcsec^2) below a straight skyline filling
``terrain_fraction`` of the field, the sky ``angle`` above it is ``glare_fraction`` of the
terrain's brightness (`glare_fraction`): the sky background of the photon budget above, per
pixel. The sky saturates the ``full_well_e`` in ``max_exposure``; the limiting magnitude is
given at the exposure asked for and at the longest exposure that keeps the sky at half the
well (longer only saturates the sky).
"""

from __future__ import annotations

import math
from dataclasses import dataclass, replace
from typing import Final

import numpy as np

H_PLANCK: Final = 6.62607015e-34
"""Planck constant (J s)."""
C_LIGHT: Final = 299_792_458.0
"""Speed of light (m/s)."""
VEGA_V0_W_M2_NM: Final = 3.63e-11
"""V = 0 flux density at the V band's effective wavelength (W m^-2 nm^-1, Bessell 1998)."""
V_EFFECTIVE_NM: Final = 545.0
"""Effective wavelength of the Johnson V band (nm)."""
VEGA_V0_PHOTONS_M2_S_NM: Final = VEGA_V0_W_M2_NM / (H_PLANCK * C_LIGHT / (V_EFFECTIVE_NM * 1e-9))
"""Photon flux density of a V = 0 star (photons s^-1 m^-2 nm^-1), about 1.0e8."""
ARCSEC_RAD: Final = math.pi / (180.0 * 3600.0)
SUN_V_MAG: Final = -26.76
"""The Sun's apparent V magnitude at 1 au (Willmer 2018)."""
ARCSEC2_PER_SR: Final = 1.0 / ARCSEC_RAD**2
FULL_WELL_E_PER_UM2: Final = 3300.0
"""A rough full well per um^2 of pixel for small-pixel CMOS (about 7,900 e- at 1.55 um; the
IMX477's own figure is unpublished): an estimate for the saturation of the glare-lit sky."""

# All-sky star counts: log10 N(<V) = a V + b, fitted to the usual round figures of about 5,000
# stars to V = 6 and 120,000 to V = 9 (uniform sky assumed when scaled to a field of view).
_COUNT_SLOPE: Final = 0.46
_COUNT_OFFSET: Final = 0.93


@dataclass(frozen=True)
class Sensor:
    """An image sensor (a row of ``hw/tradestudy/cameras.csv``)."""

    name: str
    width_px: int
    height_px: int
    pixel_um: float
    qe: float  # band-averaged quantum efficiency (0-1)
    read_noise_e: float  # electrons RMS per pixel per read
    dark_e_per_s: float = 0.0  # dark current, electrons per pixel per second
    model: str = ""

    def __post_init__(self) -> None:
        if self.width_px <= 0 or self.height_px <= 0 or self.pixel_um <= 0:
            raise ValueError(f"sensor {self.name!r}: size and pixel pitch must be positive")
        if not 0.0 < self.qe <= 1.0:
            raise ValueError(f"sensor {self.name!r}: qe must be in (0, 1], got {self.qe}")
        if self.read_noise_e < 0 or self.dark_e_per_s < 0:
            raise ValueError(f"sensor {self.name!r}: noise figures must be >= 0")


@dataclass(frozen=True)
class Lens:
    """A lens (a row of ``hw/tradestudy/lenses.csv``)."""

    name: str
    focal_mm: float
    f_number: float
    transmission: float = 0.9
    image_circle_mm: float | None = None  # the format it covers (2/3 in: 11 mm)
    model: str = ""

    def __post_init__(self) -> None:
        if self.focal_mm <= 0 or self.f_number <= 0:
            raise ValueError(f"lens {self.name!r}: focal length and f-number must be positive")
        if not 0.0 < self.transmission <= 1.0:
            raise ValueError(f"lens {self.name!r}: transmission must be in (0, 1]")

    @property
    def aperture_mm(self) -> float:
        """Entrance pupil diameter ``f / N`` (mm)."""
        return self.focal_mm / self.f_number


def fov(n_px: int, pixel_um: float, focal_mm: float) -> float:
    """Full field of view (rad) across ``n_px`` pixels of ``pixel_um`` behind ``focal_mm``."""
    return 2.0 * math.atan(0.5 * n_px * pixel_um * 1e-3 / focal_mm)


def pixel_footprint(ifov_rad: float, range_m: float, grazing_deg: float | None = None) -> float:
    """Size (m) of one pixel at slant range ``range_m``: across the line of sight, or along the
    ground when ``grazing_deg`` (angle between the line of sight and the ground) is given."""
    if range_m < 0:
        raise ValueError(f"range must be >= 0 m, got {range_m}")
    across = range_m * ifov_rad
    if grazing_deg is None:
        return across
    if not 0.0 < grazing_deg <= 90.0:
        raise ValueError(f"grazing angle must be in (0, 90] deg, got {grazing_deg}")
    return across / math.sin(math.radians(grazing_deg))


@dataclass(frozen=True)
class StarBudget:
    """Photon-budget settings of `limiting_magnitude` (defaults: the Moon, SNR 5, 3 x 3 px)."""

    snr: float = 5.0
    psf_pixels: int = 9  # pixels summed for one star (a 3 x 3 spot)
    psf_fraction: float = 0.8  # of the star's light inside those pixels
    band_nm: float = 300.0  # 400-700 nm behind an IR-cut filter
    sky_mag_arcsec2: float | None = None  # None: black sky (the Moon); Earth night: 18-22

    def __post_init__(self) -> None:
        if self.snr <= 0 or self.psf_pixels < 1 or not 0 < self.psf_fraction <= 1:
            raise ValueError("snr > 0, psf_pixels >= 1 and psf_fraction in (0, 1] needed")
        if self.band_nm <= 0:
            raise ValueError(f"band_nm must be positive, got {self.band_nm}")


def _electrons_per_s_at_v0(sensor: Sensor, lens: Lens, band_nm: float) -> float:
    area_m2 = math.pi * (0.5 * lens.aperture_mm * 1e-3) ** 2
    return VEGA_V0_PHOTONS_M2_S_NM * area_m2 * lens.transmission * sensor.qe * band_nm


def star_electrons(
    sensor: Sensor, lens: Lens, v_mag: float, exposure_s: float, budget: StarBudget = StarBudget()
) -> float:
    """Electrons collected in the summed pixels from a star of V magnitude ``v_mag``."""
    rate = _electrons_per_s_at_v0(sensor, lens, budget.band_nm)
    return float(rate * 10.0 ** (-0.4 * v_mag) * exposure_s * budget.psf_fraction)


def sky_electrons_per_pixel_s(sensor: Sensor, lens: Lens, budget: StarBudget) -> float:
    """Sky background rate per pixel (e-/s): 0 for a black sky."""
    if budget.sky_mag_arcsec2 is None:
        return 0.0
    ifov_arcsec = sensor.pixel_um * 1e-3 / lens.focal_mm / ARCSEC_RAD
    rate = _electrons_per_s_at_v0(sensor, lens, budget.band_nm)
    return float(rate * 10.0 ** (-0.4 * budget.sky_mag_arcsec2) * ifov_arcsec**2)


def limiting_magnitude(
    sensor: Sensor, lens: Lens, exposure_s: float, budget: StarBudget = StarBudget()
) -> float:
    """Faintest V magnitude detected at ``budget.snr`` in one exposure (module docstring)."""
    if exposure_s <= 0:
        raise ValueError(f"exposure must be positive, got {exposure_s} s")
    bg_var = budget.psf_pixels * (
        (sky_electrons_per_pixel_s(sensor, lens, budget) + sensor.dark_e_per_s) * exposure_s
        + sensor.read_noise_e**2
    )
    k2 = budget.snr**2
    # S / sqrt(S + bg_var) = snr  ->  S^2 - k2 S - k2 bg_var = 0
    s_needed = 0.5 * (k2 + math.sqrt(k2 * k2 + 4.0 * k2 * bg_var))
    s_v0 = star_electrons(sensor, lens, 0.0, exposure_s, budget)
    return 2.5 * math.log10(s_v0 / s_needed)


def stars_brighter_than(v_mag: float, solid_angle_sr: float) -> float:
    """Approximate number of stars brighter than ``v_mag`` in ``solid_angle_sr`` (uniform sky;
    all-sky counts ``log10 N = 0.46 V + 0.93``: a rough guide, a factor ~2 near the galactic
    plane and poles)."""
    return float(10.0 ** (_COUNT_SLOPE * v_mag + _COUNT_OFFSET) * solid_angle_sr / (4.0 * math.pi))


def rectangular_solid_angle(hfov_rad: float, vfov_rad: float) -> float:
    """Solid angle (sr) of a pinhole camera's rectangular field."""
    return 4.0 * math.asin(math.sin(0.5 * hfov_rad) * math.sin(0.5 * vfov_rad))


@dataclass(frozen=True)
class Optics:
    """A sensor behind a lens: the calculator's numbers (`summary`)."""

    sensor: Sensor
    lens: Lens

    @property
    def hfov_rad(self) -> float:
        return fov(self.sensor.width_px, self.sensor.pixel_um, self.lens.focal_mm)

    @property
    def vfov_rad(self) -> float:
        return fov(self.sensor.height_px, self.sensor.pixel_um, self.lens.focal_mm)

    @property
    def dfov_rad(self) -> float:
        diag = math.hypot(self.sensor.width_px, self.sensor.height_px)
        return 2.0 * math.atan(0.5 * diag * self.sensor.pixel_um * 1e-3 / self.lens.focal_mm)

    @property
    def ifov_rad(self) -> float:
        """Angle subtended by one pixel at the image centre (rad)."""
        return self.sensor.pixel_um * 1e-3 / self.lens.focal_mm

    @property
    def focal_px(self) -> float:
        """Focal length in pixels (the camera model's ``fx_px``)."""
        return self.lens.focal_mm / (self.sensor.pixel_um * 1e-3)

    def summary(
        self,
        *,
        exposure_s: float = 0.1,
        range_m: float = 5_000.0,
        grazing_deg: float = 5.0,
        budget: StarBudget = StarBudget(),
    ) -> dict[str, float | str]:
        """Every number of ``horizon-nav hw optics`` as a flat dict (units in the keys)."""
        mag = limiting_magnitude(self.sensor, self.lens, exposure_s, budget)
        diag_mm = math.hypot(self.sensor.width_px, self.sensor.height_px) * self.sensor.pixel_um
        diag_mm *= 1e-3
        circle = self.lens.image_circle_mm
        omega = rectangular_solid_angle(self.hfov_rad, self.vfov_rad)
        return {
            "sensor": self.sensor.name,
            "lens": self.lens.name,
            "width_px": self.sensor.width_px,
            "height_px": self.sensor.height_px,
            "pixel_um": self.sensor.pixel_um,
            "focal_mm": self.lens.focal_mm,
            "f_number": self.lens.f_number,
            "aperture_mm": self.lens.aperture_mm,
            "focal_px": self.focal_px,
            "hfov_deg": math.degrees(self.hfov_rad),
            "vfov_deg": math.degrees(self.vfov_rad),
            "dfov_deg": math.degrees(self.dfov_rad),
            "sensor_diagonal_mm": diag_mm,
            "lens_covers_sensor": "unknown" if circle is None else str(diag_mm <= circle),
            "ifov_urad": self.ifov_rad * 1e6,
            "ifov_arcsec": self.ifov_rad / ARCSEC_RAD,
            "range_m": range_m,
            "footprint_across_m": pixel_footprint(self.ifov_rad, range_m),
            "grazing_deg": grazing_deg,
            "footprint_along_ground_m": pixel_footprint(self.ifov_rad, range_m, grazing_deg),
            "exposure_s": exposure_s,
            "snr": budget.snr,
            "sky_mag_arcsec2": "black"
            if budget.sky_mag_arcsec2 is None
            else budget.sky_mag_arcsec2,
            "star_e_per_s_v0": star_electrons(self.sensor, self.lens, 0.0, 1.0, budget),
            "limiting_v_mag": mag,
            "stars_in_fov": stars_brighter_than(mag, omega),
        }


# ---- stars above a sunlit skyline: the glare-lit sky ---------------------------------------


def surface_brightness_mag_arcsec2(i_over_f: float) -> float:
    """V mag/arcsec^2 of a surface of reflectance ``I/F`` lit by the Sun at 1 au."""
    if not i_over_f > 0.0:
        raise ValueError(f"I/F must be > 0, got {i_over_f}")
    return SUN_V_MAG + 2.5 * math.log10(math.pi * ARCSEC2_PER_SR) - 2.5 * math.log10(i_over_f)


@dataclass(frozen=True)
class GlareModel:
    """The lens's scatter (the defaults of `sim.render_glare.GlareOptions`; assumptions for a
    small refractive lens without a baffle: ISO 9358 veiling-glare indices of 1-3 %, a few
    0.1 % integrated scatter per surface). ``veiling_glare_index``: fraction of the mean
    in-field irradiance spread uniformly; ``wing_fraction``: of each source's light in the
    wing within ``wing_max_deg``, flat inside ``wing_shoulder_deg``, falling as
    ``theta^-wing_slope`` beyond."""

    veiling_glare_index: float = 0.02
    wing_fraction: float = 0.01
    wing_slope: float = 2.0
    wing_shoulder_deg: float = 0.5
    wing_max_deg: float = 45.0

    def __post_init__(self) -> None:
        if not (0.0 <= self.veiling_glare_index < 0.5 and 0.0 <= self.wing_fraction < 0.5):
            raise ValueError("veiling_glare_index and wing_fraction must be in [0, 0.5)")
        if not 0.5 <= self.wing_slope <= 4.0:
            raise ValueError(f"wing_slope must be in [0.5, 4], got {self.wing_slope}")
        if not 0.0 < self.wing_shoulder_deg < self.wing_max_deg <= 90.0:
            raise ValueError("need 0 < wing_shoulder_deg < wing_max_deg <= 90")

    def wing_normalisation_per_deg2(self) -> float:
        """``c`` with ``integral c (theta^2 + theta0^2)^(-slope / 2) dOmega = 1`` over
        ``theta <= wing_max_deg`` (theta in degrees, dOmega in deg^2)."""
        n = self.wing_slope
        a = self.wing_shoulder_deg**2
        b = self.wing_max_deg**2 + a
        if abs(n - 2.0) < 1e-12:
            return 1.0 / (math.pi * math.log(b / a))
        e = 1.0 - 0.5 * n
        return float(1.0 / (math.pi * (b**e - a**e) / e))


def glare_fraction(
    angle_deg: float,
    *,
    hfov_deg: float,
    vfov_deg: float,
    terrain_fraction: float = 0.5,
    model: GlareModel = GlareModel(),
) -> float:
    """The sky's brightness from the glare over the terrain's, ``angle_deg`` above a straight,
    level skyline at mid-width of the field, uniform terrain below it down to the bottom of the
    field (``terrain_fraction`` of its height): the veil (``veiling_glare_index x
    terrain_fraction``) plus the wing integrated over the terrain (numerically)."""
    if not 0.0 < terrain_fraction <= 1.0:
        raise ValueError(f"terrain_fraction must be in (0, 1], got {terrain_fraction}")
    if not angle_deg > 0.0:
        raise ValueError(f"angle must be > 0 deg above the skyline, got {angle_deg}")
    veil = model.veiling_glare_index * terrain_fraction
    if model.wing_fraction == 0.0:
        return veil
    depth = terrain_fraction * vfov_deg
    c = model.wing_normalisation_per_deg2()
    y = angle_deg + np.geomspace(1e-3, depth + 1e-3, 600) - 1e-3  # below the skyline, deg
    x = np.linspace(-0.5 * hfov_deg, 0.5 * hfov_deg, 1201)
    r2 = x[None, :] ** 2 + y[:, None] ** 2
    k = c * (r2 + model.wing_shoulder_deg**2) ** (-0.5 * model.wing_slope)
    k = np.where(r2 <= model.wing_max_deg**2, k, 0.0)
    wing = float(np.trapezoid(np.trapezoid(k, x, axis=1), y))
    return veil + model.wing_fraction * wing


@dataclass(frozen=True)
class GlareLimit:
    """`glare_limited_magnitude` at one height above the skyline.

    ``glare_fraction``: sky / terrain brightness. ``sky_mag_arcsec2``: the glare-lit sky.
    ``sky_e_per_px``: its electrons per pixel in the exposure. ``saturated``: at or above the
    full well. ``limiting_v_mag``: at the exposure (NaN when saturated). ``max_exposure_s``:
    the longest exposure with the sky at half the full well; ``limiting_v_mag_at_max``: there.
    """

    angle_deg: float
    glare_fraction: float
    sky_mag_arcsec2: float
    sky_e_per_px: float
    saturated: bool
    limiting_v_mag: float
    max_exposure_s: float
    limiting_v_mag_at_max: float


def glare_limited_magnitude(
    sensor: Sensor,
    lens: Lens,
    exposure_s: float,
    angle_deg: float,
    *,
    terrain_i_over_f: float = 0.08,
    terrain_fraction: float = 0.5,
    glare: GlareModel = GlareModel(),
    budget: StarBudget = StarBudget(),
    full_well_e: float | None = None,
) -> GlareLimit:
    """The limiting magnitude ``angle_deg`` above a sunlit skyline (module doc).
    ``terrain_i_over_f`` (0.08): the mean reflectance of the terrain in view (the Moon's
    normal albedo ~0.1 times a typical photometric factor). ``full_well_e`` (None:
    ``FULL_WELL_E_PER_UM2`` x the pixel's area). ``budget.sky_mag_arcsec2``, when given, is
    a sky background added to the glare (Earth)."""
    if exposure_s <= 0:
        raise ValueError(f"exposure must be positive, got {exposure_s} s")
    optics = Optics(sensor, lens)
    frac = glare_fraction(
        angle_deg,
        hfov_deg=math.degrees(optics.hfov_rad),
        vfov_deg=math.degrees(optics.vfov_rad),
        terrain_fraction=terrain_fraction,
        model=glare,
    )
    sb_terrain = surface_brightness_mag_arcsec2(terrain_i_over_f)
    flux = 10.0 ** (-0.4 * sb_terrain) * frac
    if budget.sky_mag_arcsec2 is not None:
        flux += 10.0 ** (-0.4 * budget.sky_mag_arcsec2)
    sky_mag = -2.5 * math.log10(flux) if flux > 0.0 else math.inf
    b = replace(budget, sky_mag_arcsec2=None if math.isinf(sky_mag) else sky_mag)
    rate = sky_electrons_per_pixel_s(sensor, lens, b) + sensor.dark_e_per_s
    well = FULL_WELL_E_PER_UM2 * sensor.pixel_um**2 if full_well_e is None else full_well_e
    if not well > 0.0:
        raise ValueError(f"full_well_e must be > 0, got {full_well_e}")
    sky_e = rate * exposure_s
    saturated = sky_e >= well
    lim = math.nan if saturated else limiting_magnitude(sensor, lens, exposure_s, b)
    t_max = 0.5 * well / rate if rate > 0.0 else math.inf
    lim_max = limiting_magnitude(sensor, lens, t_max, b) if math.isfinite(t_max) else math.inf
    return GlareLimit(
        angle_deg=angle_deg,
        glare_fraction=frac,
        sky_mag_arcsec2=sky_mag,
        sky_e_per_px=sky_e,
        saturated=saturated,
        limiting_v_mag=lim,
        max_exposure_s=t_max,
        limiting_v_mag_at_max=lim_max,
    )
