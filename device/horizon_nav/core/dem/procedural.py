"""Procedural lunar terrain: the built-in default site, needing no data files.

The terrain is built on a regular planetocentric lat/lon grid (north-up, heights in metres above
the 1737.4 km IAU sphere), all randomness coming from one ``numpy.random.default_rng(seed)``.
It follows the geological history of a mare / highland boundary:

1. Pre-mare crust: long-wavelength regional relief (spectral, Hurst 1) with a broad depression
   at the site centre (so that the centre ends up on the mare), massifs (elongated
   stretched-exponential hills whose height is modulated by a smooth fractal field) placed with
   the large craters on a ring around the site centre at spread-out azimuths (so that the horizon
   has structure tens of km away), and hummocky fractal roughness (Hurst ``roughness_hurst``).
2. Craters, oldest first. The population has a power-law cumulative size-frequency distribution
   N(>D) = density * (D / D_ref)^-slope, drawn as a Poisson count per logarithmic diameter bin,
   with diameters from the truncated power law within each bin and centres uniform by area over
   the grid plus a margin (so that the edges are cratered too); formation times are uniform.
   Each crater erases most of the older topography inside its rim down to the plane fitted to it
   (so a crater on a slope stays on the slope), keeping a fraction ``crater_inheritance``, and
   adds its profile scaled by a relief factor that models degradation (old and small craters are
   shallow and rounded, young large ones fresh).
3. Mare flooding part-way through the crater record: everything below the ``mare_fraction``
   area quantile is filled flat, erasing the older craters there; the younger craters then land
   on mare and highland alike, so the mare carries fewer craters than the highlands.
4. Regolith roughness (spectral, same spectrum as the crust roughness), added last everywhere.

Crater profile (r = distance / crater radius): a parabolic bowl (simple craters, depth/diameter
``crater_depth_ratio``), or for complex craters (above ``crater_complex_transition_m``) a flat
floor, parabolic walls and a central peak with depth and rim height growing as D^0.301 and
D^0.399 (Pike 1977); a rim ``crater_rim_height_ratio * D`` high; outside the rim an ejecta blanket
whose thickness falls off as r^-3 and reaches zero at ``crater_ejecta_extent_radii``. Larger
craters get azimuthal harmonics in rim radius and height so that they are not perfect circles.
The crater stamping loop is a numba kernel (cached on disk); everything else is numpy.

Horizontal geometry uses the mean-latitude equirectangular approximation around each feature
(dx = R cos((lat + lat_c) / 2) dlon, dy = R dlat), so features are round in metres on the sphere
to far better than a pixel over the feature sizes allowed here.

Determinism: the same options (seed included) give a bit-identical array with the same numpy
version. numpy does not promise identical ``Generator`` streams across its versions, so the cache
key includes the numpy version.
"""

from __future__ import annotations

import dataclasses
import hashlib
import itertools
import json
import logging
import math
import os
import tempfile
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import numpy as np
from numba import njit
from numpy.typing import NDArray

from horizon_nav import __version__ as _package_version
from horizon_nav.core.bodies import MOON

log = logging.getLogger(__name__)

F64 = NDArray[np.float64]
F32 = NDArray[np.float32]

GENERATOR_NAME = "horizon_nav.core.dem.procedural"
GENERATOR_VERSION = "1"
"""Bump whenever a change to this module changes the generated heights (it keys the cache)."""

MOON_CRS_AUTHORITY_CODE = "IAU_2015:30100"
"""IAU 2015 Moon sphere, planetocentric geographic (degrees, latitude north, longitude east)."""

MOON_SPHERE_WKT = (
    'GEOGCS["Moon (2015) - Sphere / Ocentric",'
    'DATUM["Moon (2015) - Sphere",'
    f'SPHEROID["Moon (2015) - Sphere",{MOON.equatorial_radius_m:.1f},0]],'
    'PRIMEM["Reference Meridian",0],'
    'UNIT["degree",0.0174532925199433],'
    'AXIS["Latitude",NORTH],AXIS["Longitude",EAST]]'
)
"""Fallback CRS (WKT1 GEOGCS on the 1737400 m sphere) for PROJ builds without the IAU authority."""

_R_M = MOON.equatorial_radius_m
_BINS_PER_OCTAVE = 4
_MAX_CRATERS = 2_000_000
_MIN_GRID_SIDE = 16
_MAX_GRID_SIDE = 8192
_MAX_FOOTPRINT_ABS_LAT_DEG = 80.0
_MAX_SIZE_M = 500_000.0
_MASSIF_EXPONENT = 1.5  # height = H exp(-q^1.5): rounded crest, steep flanks, long tail
_MASSIF_REACH = 5.0  # exp(-5^1.5) ~ 1.4e-5: stamp out to 5 half-widths
_MASSIF_MODULATION = 0.25  # relative crest irregularity from the second fractal field
_ERASE_INNER = 0.85  # crater erases older topography fully inside this radius fraction ...
_ERASE_OUTER = 1.15  # ... and not at all beyond this one
_PEAK_SIGMA = 0.1  # central peak Gaussian sigma, in crater radii (peak base ~0.25 D)
_LARGE_MIN_RELIEF = 0.6  # large craters are the oldest, but still well preserved
_N_HARMONICS = 4  # azimuthal rim harmonics 2..5
_RIM_BUMP_WIDTH = 0.3  # rim-height variation: Gaussian bump of this width (radii) at the rim
_HARMONICS_MIN_PIXELS = 6.0  # craters narrower than this many pixels stay round
_SMOOTH_BAND = 8.0  # smooth fields keep wavelengths down to corner / 8 (amplitude < 1/65)


@dataclass(frozen=True)
class ProceduralTerrainOptions:
    """Options of :func:`generate_lunar_terrain`. All defaults are documented per field.

    The defaults make a 120 km square site at 60 m (2000 x 2000) centred on 25.5 N 30.5 E (the
    source paper's batch-test area, eastern Mare Serenitatis / Taurus-Littrow): a mare plain over
    roughly 45 % of it, with the site centre on it, and cratered, hummocky highlands with three
    massifs and one 40 km crater 25-50 km away. Crater density N(>1 km) is 0.05 per km^2 on the
    highlands (near the equilibrium density of small lunar craters) and 0.01 per km^2 on the
    mare. RMS height differences come out at about 9 m over 1 km and 13 m over 3 km on the mare,
    110 m and 215 m on the highlands (the GLD100 DEM of the real area: 11 m, 18 m; 85 m, 200 m).

    Invalid values raise ``ValueError`` at construction; ints given for float fields are stored
    as floats, so equal options always serialise (and hash) the same.
    """

    seed: int = 0
    """Seed of ``numpy.random.default_rng``; the only source of randomness."""
    center_lat_deg: float = 25.5
    """Planetocentric latitude of the grid centre, degrees north."""
    center_lon_deg: float = 30.5
    """Longitude of the grid centre, degrees east (-180..360)."""
    size_m: float = 120_000.0
    """Side of the square site, metres; the grid has round(size_m / resolution_m) rows and cols."""
    resolution_m: float = 60.0
    """Grid spacing at the centre latitude, metres, the same north-south and east-west."""
    base_height_m: float = 0.0
    """Mean height of the pre-mare crust above the 1737.4 km sphere, metres."""
    site_clear_radius_m: float = 1_500.0
    """No population crater's rim zone (1.2 radii) reaches within this distance of the site
    centre, metres, so that an observer there stands on open ground, as at a chosen landing
    site (0 keeps the drawn population unchanged). Large features keep their own distances."""

    crater_sfd_slope: float = 2.0
    """Cumulative SFD slope s in N(>D) ~ D^-s (2 = the equilibrium slope of small lunar craters)."""
    crater_density_per_km2: float = 0.05
    """Cumulative number of craters with D >= ``crater_reference_diameter_m`` per km^2."""
    crater_reference_diameter_m: float = 1_000.0
    """Reference diameter of ``crater_density_per_km2``, metres."""
    crater_min_diameter_m: float = 200.0
    """Smallest crater drawn, metres (about 3 pixels at the default resolution)."""
    crater_max_diameter_m: float = 30_000.0
    """Largest crater of the SFD population, metres."""
    crater_depth_ratio: float = 0.2
    """Depth (rim crest to floor) / diameter of fresh simple craters."""
    crater_rim_height_ratio: float = 0.04
    """Rim height above the plain / diameter of fresh simple craters."""
    crater_complex_transition_m: float = 11_000.0
    """Diameter above which depth and rim grow sub-linearly (Pike 1977 laws meet near 11 km) and
    a flat floor and central peak appear (fully developed at twice this diameter), metres."""
    crater_complex_depth_exponent: float = 0.301
    """Complex craters: depth ~ D^exponent, continuous at the transition (Pike 1977)."""
    crater_complex_rim_exponent: float = 0.399
    """Complex craters: rim height ~ D^exponent, continuous at the transition (Pike 1977)."""
    crater_ejecta_exponent: float = 3.0
    """Ejecta thickness falls off as (r / R)^-exponent outside the rim."""
    crater_ejecta_extent_radii: float = 3.0
    """Ejecta reach zero at this many crater radii from the centre."""
    crater_min_relief_factor: float = 0.2
    """Relief factor (profile scale) of a fully degraded crater; a fresh crater has 1."""
    crater_degradation_rate: float = 1.5
    """Degradation: a crater of diameter D formed at time t (0 = oldest, 1 = now) keeps the
    relief factor f_min + (1 - f_min) exp(-(1 - t) (rate + (D_deg / D)^2)): large craters lose
    relief at ``rate`` per record length (infill, superposed impacts), small ones faster
    (diffusion goes as time / D^2); the rim is rounded accordingly."""
    crater_degradation_diameter_m: float = 500.0
    """Diameter D_deg of the diffusive term of ``crater_degradation_rate``, metres."""
    crater_inheritance: float = 0.2
    """Fraction of the older topography that survives inside a new crater's rim (0..1)."""
    crater_rim_irregularity: float = 0.02
    """RMS relative variation of the rim radius with azimuth (harmonics 2..5), for craters of at
    least 6 pixels across."""
    crater_rim_height_variation: float = 0.15
    """RMS relative variation of the rim height with azimuth (harmonics 2..5)."""

    mare_fraction: float = 0.45
    """Fraction of the site flooded by mare basalt: when the older craters have formed, the
    terrain below this area quantile is filled flat (0 = highland only)."""
    post_mare_crater_fraction: float = 0.2
    """Fraction of the crater population (the youngest) formed after the flooding: mare surfaces
    carry only these, highlands carry all."""

    roughness_rms_m: float = 10.0
    """RMS height of the regolith roughness added everywhere last (mare and highland), metres."""
    highland_roughness_rms_m: float = 50.0
    """RMS height of the hummocky roughness of the pre-mare crust (erased by flooding), metres."""
    roughness_hurst: float = 0.8
    """Hurst exponent H of both roughness fields (2-D power spectrum ~ k^-(2 + 2H))."""
    roughness_corner_wavelength_m: float = 8_000.0
    """Wavelength beyond which the roughness spectra flatten, metres."""
    regional_relief_rms_m: float = 400.0
    """RMS height of the long-wavelength regional relief (basin floors, plateaus), metres; with
    ``mare_fraction`` it sets the shape of the mare / highland boundary."""
    regional_corner_wavelength_m: float = 60_000.0
    """Corner wavelength of the regional relief spectrum (Hurst 1), metres."""
    site_depression_m: float = 600.0
    """Depth of a broad Gaussian depression (a basin floor) centred on the site, metres, so that
    with mare flooding the centre lies on the mare plain and looks out at highlands (0 = none)."""
    site_depression_radius_m: float = 25_000.0
    """E-folding radius of ``site_depression_m``, metres."""

    n_massifs: int = 3
    """Number of massifs."""
    massif_height_m: float = 1_800.0
    """Peak height of the tallest possible massif, metres; each draws a factor in [0.6, 1]."""
    massif_half_width_m: float = 4_500.0
    """Short-axis e-folding half-width of a massif, metres; each draws a factor in [0.7, 1.3]."""
    massif_max_aspect: float = 2.5
    """Largest long/short axis ratio of a massif; each draws one in [1, this]."""
    n_large_craters: int = 1
    """Number of large craters besides the SFD population (formed first, before the flooding)."""
    large_crater_diameter_m: float = 40_000.0
    """Diameter of the large craters, metres; each draws a factor in [0.8, 1.2]."""
    large_feature_min_distance_m: float = 25_000.0
    """Large features (massifs, large craters) sit at distances from the site centre drawn
    uniformly in [min, max], metres, at azimuths spread evenly around it (with jitter)."""
    large_feature_max_distance_m: float = 50_000.0
    """See ``large_feature_min_distance_m``."""

    def __post_init__(self) -> None:
        _validate(self)

    @property
    def grid_side(self) -> int:
        """Number of rows (= number of columns) of the grid."""
        return round(self.size_m / self.resolution_m)


def _validate(o: ProceduralTerrainOptions) -> None:
    def fail(msg: str) -> None:
        raise ValueError(f"ProceduralTerrainOptions: {msg}")

    for f in dataclasses.fields(o):
        v = getattr(o, f.name)
        if f.name == "seed" or f.name.startswith("n_"):
            if isinstance(v, bool) or not isinstance(v, int | np.integer):
                fail(f"{f.name} must be an int, got {v!r}")
            if v < 0:
                fail(f"{f.name} must be >= 0, got {v}")
            object.__setattr__(o, f.name, int(v))
        else:
            if isinstance(v, bool) or not isinstance(v, int | float | np.floating | np.integer):
                fail(f"{f.name} must be a number, got {v!r}")
            if not math.isfinite(v):
                fail(f"{f.name} must be finite, got {v!r}")
            object.__setattr__(o, f.name, float(v))

    def positive(name: str) -> None:
        if getattr(o, name) <= 0:
            fail(f"{name} must be > 0, got {getattr(o, name)}")

    def within(name: str, lo: float, hi: float) -> None:
        v = getattr(o, name)
        if not lo <= v <= hi:
            fail(f"{name} must be in [{lo:g}, {hi:g}], got {v}")

    for name in (
        "size_m",
        "resolution_m",
        "crater_reference_diameter_m",
        "crater_min_diameter_m",
        "crater_depth_ratio",
        "crater_complex_transition_m",
        "roughness_corner_wavelength_m",
        "massif_half_width_m",
        "large_crater_diameter_m",
    ):
        positive(name)
    within("center_lat_deg", -90.0, 90.0)
    within("center_lon_deg", -180.0, 360.0)
    within("size_m", 0.0, _MAX_SIZE_M)
    side = o.grid_side
    if not _MIN_GRID_SIDE <= side <= _MAX_GRID_SIDE:
        fail(
            f"size_m / resolution_m = {o.size_m / o.resolution_m:g} gives a {side} x {side} grid; "
            f"it must be {_MIN_GRID_SIDE}..{_MAX_GRID_SIDE} pixels per side"
        )
    half_extent_deg = math.degrees(0.5 * side * o.resolution_m / _R_M)
    if abs(o.center_lat_deg) + half_extent_deg > _MAX_FOOTPRINT_ABS_LAT_DEG:
        fail(
            f"the site reaches latitude {abs(o.center_lat_deg) + half_extent_deg:.2f} deg; a "
            f"lat/lon grid is only supported within +-{_MAX_FOOTPRINT_ABS_LAT_DEG:g} deg "
            "(use a polar projection for polar sites)"
        )
    within("base_height_m", -20_000.0, 20_000.0)
    within("site_clear_radius_m", 0.0, _MAX_SIZE_M)
    within("crater_sfd_slope", 0.1, 6.0)
    if o.crater_density_per_km2 < 0:
        fail(f"crater_density_per_km2 must be >= 0, got {o.crater_density_per_km2}")
    if o.crater_max_diameter_m <= o.crater_min_diameter_m:
        fail(
            f"crater_max_diameter_m ({o.crater_max_diameter_m}) must exceed "
            f"crater_min_diameter_m ({o.crater_min_diameter_m})"
        )
    within("crater_max_diameter_m", 0.0, 2.0 * _MAX_SIZE_M)
    within("crater_depth_ratio", 0.0, 0.5)
    within("crater_rim_height_ratio", 0.0, 0.2)
    within("crater_complex_depth_exponent", 0.0, 1.0)
    within("crater_complex_rim_exponent", 0.0, 1.0)
    within("crater_ejecta_exponent", 0.5, 10.0)
    within("crater_ejecta_extent_radii", _ERASE_OUTER, 20.0)
    within("crater_min_relief_factor", 0.0, 1.0)
    positive("crater_degradation_diameter_m")
    within("crater_degradation_rate", 0.0, 100.0)
    within("crater_inheritance", 0.0, 1.0)
    within("crater_rim_irregularity", 0.0, 0.3)
    within("crater_rim_height_variation", 0.0, 1.0)
    if not 0.0 <= o.mare_fraction < 1.0:
        fail(f"mare_fraction must be in [0, 1), got {o.mare_fraction}")
    within("post_mare_crater_fraction", 0.0, 1.0)
    within("roughness_rms_m", 0.0, 5_000.0)
    within("highland_roughness_rms_m", 0.0, 5_000.0)
    within("regional_relief_rms_m", 0.0, 10_000.0)
    positive("regional_corner_wavelength_m")
    within("site_depression_m", -10_000.0, 10_000.0)
    positive("site_depression_radius_m")
    if not 0.0 < o.roughness_hurst <= 1.0:
        fail(f"roughness_hurst must be in (0, 1], got {o.roughness_hurst}")
    within("massif_height_m", 0.0, 10_000.0)
    within("massif_max_aspect", 1.0, 10.0)
    within("large_crater_diameter_m", 0.0, 2.0 * _MAX_SIZE_M)
    within("large_feature_min_distance_m", 0.0, _MAX_SIZE_M)
    if o.large_feature_max_distance_m < o.large_feature_min_distance_m:
        fail(
            f"large_feature_max_distance_m ({o.large_feature_max_distance_m}) must be >= "
            f"large_feature_min_distance_m ({o.large_feature_min_distance_m})"
        )
    within("large_feature_max_distance_m", 0.0, _MAX_SIZE_M)
    for name in ("n_massifs", "n_large_craters"):
        if getattr(o, name) > 100:
            fail(f"{name} must be <= 100, got {getattr(o, name)}")
    area_km2 = (side * o.resolution_m / 1000.0) ** 2
    expected = _expected_cumulative_per_km2(o, o.crater_min_diameter_m) * area_km2
    if expected > _MAX_CRATERS:
        fail(
            f"the crater SFD asks for about {expected:.3g} craters (limit {_MAX_CRATERS:g}); "
            "raise crater_min_diameter_m or lower crater_density_per_km2"
        )


def _expected_cumulative_per_km2(o: ProceduralTerrainOptions, diameter_m: float) -> float:
    """Expected number per km^2 of population craters with diameter in [diameter_m, D_max]."""
    d = max(diameter_m, o.crater_min_diameter_m)
    if d >= o.crater_max_diameter_m:
        return 0.0
    s = o.crater_sfd_slope
    ref = o.crater_reference_diameter_m
    return float(
        o.crater_density_per_km2 * ((d / ref) ** -s - (o.crater_max_diameter_m / ref) ** -s)
    )


def expected_crater_count(
    options: ProceduralTerrainOptions, *, diameter_m: float, area_km2: float
) -> float:
    """Expected number of population craters with diameter in [diameter_m, crater_max_diameter_m]
    whose centres fall in ``area_km2`` (the truncated cumulative SFD the generator draws from)."""
    return _expected_cumulative_per_km2(options, diameter_m) * area_km2


@dataclass(frozen=True, eq=False)
class CraterPopulation:
    """Craters, in the order they were stamped (oldest first). Arrays are (N,) float64.

    ``formation_time``: 0 = start of the record, 1 = now (uniform, ascending). ``relief_factor``
    scales the fresh-crater profile (1 = fresh). A crater may be partly or fully erased by
    younger ones stamped over it, or flooded by mare if it formed before the flooding.
    """

    lat_deg: F64
    lon_deg: F64
    diameter_m: F64
    formation_time: F64
    relief_factor: F64

    def __len__(self) -> int:
        return int(self.diameter_m.shape[0])

    def to_array(self) -> F64:
        """(N, 3) float64: columns latitude (deg), longitude (deg), diameter (m)."""
        return np.stack([self.lat_deg, self.lon_deg, self.diameter_m], axis=-1)


@dataclass(frozen=True)
class Massif:
    """One massif: height = height_m * exp(-q^1.5) times a fractal crest modulation, where
    q^2 = (u / (half_width_m * aspect))^2 + (v / half_width_m)^2, u along the long axis, which
    points ``azimuth_rad`` clockwise from north."""

    lat_deg: float
    lon_deg: float
    height_m: float
    half_width_m: float
    aspect: float
    azimuth_rad: float


@dataclass(frozen=True, eq=False)
class ProceduralTerrain:
    """A generated site.

    ``heights_m``: (rows, cols) float32, metres above the 1737.4 km sphere, north-up: row 0 is
    the northernmost row, whose pixel centres lie at ``lat_north_deg``; column 0's centres lie at
    ``lon_west_deg``. Row i, column j has its centre at (lat_north_deg - i * lat_step_deg,
    lon_west_deg + j * lon_step_deg); both steps are positive.
    """

    heights_m: F32
    lat_north_deg: float
    lon_west_deg: float
    lat_step_deg: float
    lon_step_deg: float
    options: ProceduralTerrainOptions
    craters: CraterPopulation
    """The SFD population as stamped (large craters excluded): :func:`draw_crater_population`
    less the craters removed to keep the site centre clear."""
    large_craters: CraterPopulation
    massifs: tuple[Massif, ...]
    mare_level_m: float
    """Height the mare flooding filled to, metres (NaN without flooding)."""
    n_pre_mare_craters: int
    """``craters[:n]`` formed before the flooding (erased on the mare), the rest after."""

    @property
    def shape(self) -> tuple[int, int]:
        rows, cols = self.heights_m.shape
        return int(rows), int(cols)

    def lat_lon_grid_rad(self) -> tuple[F64, F64]:
        """Pixel-centre latitudes (rows,) and longitudes (cols,), float64 radians."""
        rows, cols = self.shape
        lat = np.radians(self.lat_north_deg - self.lat_step_deg * np.arange(rows))
        lon = np.radians(self.lon_west_deg + self.lon_step_deg * np.arange(cols))
        return lat, lon

    def bounds_deg(self) -> tuple[float, float, float, float]:
        """Pixel-corner footprint (west, south, east, north), degrees."""
        rows, cols = self.shape
        west = self.lon_west_deg - 0.5 * self.lon_step_deg
        north = self.lat_north_deg + 0.5 * self.lat_step_deg
        return west, north - rows * self.lat_step_deg, west + cols * self.lon_step_deg, north

    def gdal_geotransform(self) -> tuple[float, float, float, float, float, float]:
        """GDAL geotransform (pixel corners, degrees): (west, dlon, 0, north, 0, -dlat)."""
        west, _, _, north = self.bounds_deg()
        return (west, self.lon_step_deg, 0.0, north, 0.0, -self.lat_step_deg)

    def write_geotiff(self, path: str | os.PathLike[str]) -> str:
        """Write a single-band float32 GeoTIFF (deflate, tiled, nodata NaN, band unit metre).

        CRS: ``IAU_2015:30100`` when this PROJ build knows it, else :data:`MOON_SPHERE_WKT`.
        Tags: GENERATOR, GENERATOR_VERSION, PACKAGE_VERSION, OPTIONS (JSON), CRS_SOURCE.
        Returns the CRS source used (``"IAU_2015:30100"`` or ``"wkt-fallback"``).
        """
        import rasterio
        from rasterio.transform import Affine

        crs, crs_source = moon_geographic_crs()
        rows, cols = self.shape
        profile: dict[str, Any] = {
            "driver": "GTiff",
            "height": rows,
            "width": cols,
            "count": 1,
            "dtype": "float32",
            "crs": crs,
            "transform": Affine.from_gdal(*self.gdal_geotransform()),
            "nodata": float("nan"),
            "compress": "deflate",
            "predictor": 3,
            "tiled": True,
            "blockxsize": 256,
            "blockysize": 256,
        }
        with rasterio.open(os.fspath(path), "w", **profile) as dst:
            dst.write(self.heights_m.astype(np.float32, copy=False), 1)
            dst.set_band_unit(1, "metre")
            dst.set_band_description(1, "height above the 1737.4 km sphere")
            dst.update_tags(
                GENERATOR=GENERATOR_NAME,
                GENERATOR_VERSION=GENERATOR_VERSION,
                PACKAGE_VERSION=_package_version,
                OPTIONS=options_json(self.options),
                CRS_SOURCE=crs_source,
            )
        return crs_source


def moon_geographic_crs() -> tuple[Any, str]:
    """The Moon 2015 sphere geographic CRS as a ``rasterio.crs.CRS``, and where it came from:
    ``"IAU_2015:30100"`` from the PROJ database, or ``"wkt-fallback"`` (:data:`MOON_SPHERE_WKT`)."""
    from rasterio.crs import CRS
    from rasterio.errors import CRSError

    try:
        return CRS.from_string(MOON_CRS_AUTHORITY_CODE), MOON_CRS_AUTHORITY_CODE
    except CRSError:
        log.info("PROJ has no %s; using the WKT sphere", MOON_CRS_AUTHORITY_CODE)
        return CRS.from_wkt(MOON_SPHERE_WKT), "wkt-fallback"


def options_json(options: ProceduralTerrainOptions) -> str:
    """The options as canonical JSON (sorted keys); ``ProceduralTerrainOptions(**json.loads(s))``
    rebuilds them exactly."""
    return json.dumps(dataclasses.asdict(options), sort_keys=True)


# --------------------------------------------------------------------------------------------
# Grid and placement
# --------------------------------------------------------------------------------------------


@dataclass(frozen=True)
class _Grid:
    rows: int
    cols: int
    lat0_rad: float
    lon0_rad: float
    lat_north_rad: float
    lon_west_rad: float
    lat_step_rad: float
    lon_step_rad: float

    @classmethod
    def from_options(cls, o: ProceduralTerrainOptions) -> _Grid:
        n = o.grid_side
        lat0 = math.radians(o.center_lat_deg)
        lon0 = math.radians(o.center_lon_deg)
        dlat = o.resolution_m / _R_M
        dlon = o.resolution_m / (_R_M * math.cos(lat0))
        return cls(
            rows=n,
            cols=n,
            lat0_rad=lat0,
            lon0_rad=lon0,
            lat_north_rad=lat0 + 0.5 * (n - 1) * dlat,
            lon_west_rad=lon0 - 0.5 * (n - 1) * dlon,
            lat_step_rad=dlat,
            lon_step_rad=dlon,
        )

    @property
    def lat_rows_rad(self) -> F64:
        return self.lat_north_rad - self.lat_step_rad * np.arange(self.rows, dtype=np.float64)

    @property
    def lon_cols_rad(self) -> F64:
        return self.lon_west_rad + self.lon_step_rad * np.arange(self.cols, dtype=np.float64)

    def footprint_rad(self) -> tuple[float, float, float, float]:
        """Pixel-corner bounds (south, north, west, east), radians."""
        north = self.lat_north_rad + 0.5 * self.lat_step_rad
        west = self.lon_west_rad - 0.5 * self.lon_step_rad
        return (
            north - self.rows * self.lat_step_rad,
            north,
            west,
            west + self.cols * self.lon_step_rad,
        )

    def window(self, lat_rad: float, lon_rad: float, reach_m: float) -> tuple[int, int, int, int]:
        """Row/col slice bounds (r0, r1, c0, c1) of pixels within ``reach_m`` of a point."""
        dlat = reach_m / _R_M
        cos_min = math.cos(min(abs(lat_rad) + dlat, math.radians(89.9)))
        dlon = reach_m / (_R_M * cos_min)
        r0 = math.floor((self.lat_north_rad - (lat_rad + dlat)) / self.lat_step_rad)
        r1 = math.ceil((self.lat_north_rad - (lat_rad - dlat)) / self.lat_step_rad) + 1
        c0 = math.floor((lon_rad - dlon - self.lon_west_rad) / self.lon_step_rad)
        c1 = math.ceil((lon_rad + dlon - self.lon_west_rad) / self.lon_step_rad) + 1
        return max(r0, 0), min(r1, self.rows), max(c0, 0), min(c1, self.cols)

    def offsets_m(
        self, lat_rad: float, lon_rad: float, win: tuple[int, int, int, int]
    ) -> tuple[F64, F64]:
        """East (rows, cols) and north (rows, 1) offsets in metres of window pixels from a point,
        mean-latitude equirectangular."""
        r0, r1, c0, c1 = win
        lat = self.lat_rows_rad[r0:r1, None]
        lon = self.lon_cols_rad[None, c0:c1]
        north = _R_M * (lat - lat_rad)
        east = _R_M * np.cos(0.5 * (lat + lat_rad)) * (lon - lon_rad)
        return east, north


def _ring_positions(
    grid: _Grid, o: ProceduralTerrainOptions, n: int, rng: np.random.Generator
) -> tuple[F64, F64]:
    """(lat_rad, lon_rad) of n large features on the ring around the centre, spread azimuths."""
    if n == 0:
        return np.zeros(0), np.zeros(0)
    sector = 2.0 * math.pi / n
    az = (
        rng.uniform(0.0, 2.0 * math.pi) + sector * np.arange(n) + rng.uniform(-0.3, 0.3, n) * sector
    )
    dist = rng.uniform(o.large_feature_min_distance_m, o.large_feature_max_distance_m, n)
    lat = grid.lat0_rad + dist * np.cos(az) / _R_M
    lon = grid.lon0_rad + dist * np.sin(az) / (_R_M * np.cos(0.5 * (lat + grid.lat0_rad)))
    return lat, lon


def _sphere_box_area_km2(south: float, north: float, west: float, east: float) -> float:
    return float((_R_M / 1000.0) ** 2 * (east - west) * (math.sin(north) - math.sin(south)))


def draw_crater_population(
    options: ProceduralTerrainOptions, rng: np.random.Generator
) -> CraterPopulation:
    """Draw the SFD crater population of a site.

    Diameters span [crater_min_diameter_m, crater_max_diameter_m] in log bins (4 per octave);
    each bin's count is Poisson with mean area * (N(>D_lo) - N(>D_hi)) over the grid footprint
    widened by the ejecta reach of the bin's largest crater, diameters within a bin follow the
    truncated power law, centres are uniform by area on the sphere; formation times are uniform
    in [0, 1] and the population is returned oldest first.
    """
    o = options
    grid = _Grid.from_options(o)
    south, north, west, east = grid.footprint_rad()
    d_edges = _bin_edges_m(o)
    lat_parts: list[F64] = []
    lon_parts: list[F64] = []
    d_parts: list[F64] = []
    s = o.crater_sfd_slope
    ref = o.crater_reference_diameter_m
    lat_cap = math.radians(89.9)
    for d_lo, d_hi in itertools.pairwise(d_edges.tolist()):
        margin_m = 0.5 * d_hi * o.crater_ejecta_extent_radii
        mlat = margin_m / _R_M
        s_b, n_b = max(south - mlat, -lat_cap), min(north + mlat, lat_cap)
        mlon = margin_m / (_R_M * math.cos(max(abs(s_b), abs(n_b))))
        w_b, e_b = west - mlon, east + mlon
        area = _sphere_box_area_km2(s_b, n_b, w_b, e_b)
        lo_n = (d_lo / ref) ** -s
        hi_n = (d_hi / ref) ** -s
        count = int(rng.poisson(o.crater_density_per_km2 * area * (lo_n - hi_n)))
        if count == 0:
            continue
        u = rng.uniform(0.0, 1.0, count)
        d_parts.append(ref * (lo_n - u * (lo_n - hi_n)) ** (-1.0 / s))
        lat_parts.append(np.arcsin(rng.uniform(math.sin(s_b), math.sin(n_b), count)))
        lon_parts.append(rng.uniform(w_b, e_b, count))
    if d_parts:
        lat = np.concatenate(lat_parts)
        lon = np.concatenate(lon_parts)
        diam = np.concatenate(d_parts)
    else:
        lat, lon, diam = np.zeros(0), np.zeros(0), np.zeros(0)
    time: F64 = np.asarray(rng.uniform(0.0, 1.0, size=int(diam.shape[0])), dtype=np.float64)
    order = np.argsort(time, kind="stable")
    diam = diam[order]
    time = time[order]
    return CraterPopulation(
        lat_deg=np.degrees(lat[order]),
        lon_deg=np.degrees(lon[order]),
        diameter_m=diam,
        formation_time=time,
        relief_factor=relief_factor(o, diameter_m=diam, formation_time=time),
    )


def relief_factor(
    options: ProceduralTerrainOptions, *, diameter_m: F64, formation_time: F64
) -> F64:
    """Degradation state (N,) of craters of ``diameter_m`` (N,) metres formed at
    ``formation_time`` (N,) (0 = oldest, 1 = now): 1 = fresh, ``crater_min_relief_factor`` =
    fully degraded. See ``crater_degradation_rate``."""
    f_min = options.crater_min_relief_factor
    scale = (
        options.crater_degradation_rate
        + (options.crater_degradation_diameter_m / np.asarray(diameter_m)) ** 2
    )
    out: F64 = f_min + (1.0 - f_min) * np.exp(-(1.0 - np.asarray(formation_time)) * scale)
    return out


def _clear_site(
    pop: CraterPopulation, grid: _Grid, o: ProceduralTerrainOptions
) -> CraterPopulation:
    """Drop the craters whose rim zone (1.2 radii) reaches within ``site_clear_radius_m`` of the
    site centre."""
    if o.site_clear_radius_m <= 0.0 or len(pop) == 0:
        return pop
    lat = np.radians(pop.lat_deg)
    north = _R_M * (lat - grid.lat0_rad)
    east = _R_M * np.cos(0.5 * (lat + grid.lat0_rad)) * (np.radians(pop.lon_deg) - grid.lon0_rad)
    keep = np.hypot(east, north) >= o.site_clear_radius_m + 0.6 * pop.diameter_m
    return CraterPopulation(
        lat_deg=pop.lat_deg[keep],
        lon_deg=pop.lon_deg[keep],
        diameter_m=pop.diameter_m[keep],
        formation_time=pop.formation_time[keep],
        relief_factor=pop.relief_factor[keep],
    )


def _bin_edges_m(o: ProceduralTerrainOptions) -> F64:
    octaves = math.log2(o.crater_max_diameter_m / o.crater_min_diameter_m)
    n_bins = max(1, math.ceil(octaves * _BINS_PER_OCTAVE - 1e-9))
    return np.geomspace(o.crater_min_diameter_m, o.crater_max_diameter_m, n_bins + 1)


# --------------------------------------------------------------------------------------------
# Crater and massif shapes
# --------------------------------------------------------------------------------------------


def _crater_shapes(diameter_m: F64, o: ProceduralTerrainOptions) -> F64:
    """Fresh-crater dimensions (N, 4) for diameters (N,) metres: depth (rim crest to floor, m),
    rim height above the pre-impact surface (m), flat-floor radius / crater radius, central peak
    height (m). Simple below the transition; complex above, growing in over one more transition
    diameter (Pike 1977 floor diameter 0.187 D^1.249 km, Hale & Grieve 1982 peak height
    4.9 D^1.297 m)."""
    d = np.asarray(diameter_m, dtype=np.float64)
    dt = o.crater_complex_transition_m
    x = np.maximum(d / dt, 1.0)
    ramp = np.clip((d - dt) / dt, 0.0, 1.0)
    d_km = d / 1000.0
    depth = o.crater_depth_ratio * np.where(d <= dt, d, dt * x**o.crater_complex_depth_exponent)
    rim = o.crater_rim_height_ratio * np.where(d <= dt, d, dt * x**o.crater_complex_rim_exponent)
    floor_frac = ramp * np.minimum(0.187 * d_km**0.249, 0.6)
    peak = ramp * np.minimum(4.9 * d_km**1.297, 0.5 * depth)
    return np.stack([depth, rim, floor_frac, peak], axis=-1)


def crater_profile_m(
    r: F64, *, diameter_m: float, options: ProceduralTerrainOptions, relief: float = 1.0
) -> F64:
    """Height change (metres, same shape as ``r``) that a crater of ``diameter_m`` makes at
    normalised radius ``r`` (distance / crater radius, >= 0) relative to the pre-impact surface.

    Fresh (``relief`` = 1): inside, a floor at rim - depth, flat out to the floor radius (complex
    craters) and rising as a parabola to the rim crest, plus a Gaussian central peak (complex);
    outside, the ejecta rim * (r^-e - r_max^-e) / (1 - r_max^-e) out to r_max =
    crater_ejecta_extent_radii, zero beyond. The rim crest is the (polynomial) smooth minimum of
    the wall parabola and the ejecta curve, with a softness that grows as ``relief`` falls; the
    whole profile is then scaled by ``relief``. Erasure of older topography and the azimuthal
    rim variation are not included. This is the same code the generator stamps with.
    """
    shape = _crater_shapes(np.array([diameter_m]), options)[0]
    rr = np.ascontiguousarray(r, dtype=np.float64)
    out = np.empty_like(rr)
    _profile_many(
        rr.reshape(-1),
        out.reshape(-1),
        shape,
        float(options.crater_ejecta_exponent),
        float(options.crater_ejecta_extent_radii),
        float(relief),
    )
    return out


@njit(cache=True)
def _profile_at(r, depth, rim, floor_frac, peak, e, r_max, relief):  # type: ignore[no-untyped-def]
    """Scalar crater profile; see :func:`crater_profile_m`."""
    t = (r - floor_frac) / (1.0 - floor_frac)
    t = max(t, 0.0)
    wall = rim - depth + depth * t * t  # the wall parabola, extended past the rim
    tail = r_max**-e
    ejecta = rim * (max(r, 0.05) ** -e - tail) / (1.0 - tail)  # extended inside the rim
    ejecta = max(ejecta, 0.0)
    k = max(rim, 1e-3) * (0.1 + 1.5 * (1.0 - relief))
    h = min(max(0.5 + 0.5 * (ejecta - wall) / k, 0.0), 1.0)
    out = ejecta + h * (wall - ejecta) - k * h * (1.0 - h)
    if peak > 0.0:
        q = r / _PEAK_SIGMA
        out += peak * math.exp(-0.5 * q * q)
    return relief * out


@njit(cache=True)
def _profile_many(r, out, shape, e, r_max, relief):  # type: ignore[no-untyped-def]
    for i in range(r.shape[0]):
        out[i] = _profile_at(r[i], shape[0], shape[1], shape[2], shape[3], e, r_max, relief)


@njit(cache=True)
def _stamp_craters(  # type: ignore[no-untyped-def]
    heights, lat_rows, lon_cols, lat_c, lon_c, diam, relief, shapes, harm, wr, wh, params
):
    """Stamp craters i = 0.. in order into heights (rows, cols) metres, each over its window.

    lat_rows (rows,), lon_cols (cols,) radians; per crater (N,): lat_c, lon_c radians, diam m,
    relief; shapes (N, 4) from _crater_shapes; harm (N, 2, 2K) standard normals for the rim
    radius and height harmonics 2..K+1, weighted by wr, wh (K,). params: R, lat_north,
    lon_west, dlat, dlon, ejecta exponent, ejecta extent radii, inheritance, erase inner and
    outer radius fractions, minimum diameter for the harmonics (m).
    """
    rows, cols = heights.shape
    big_r, lat_north, lon_west, dlat, dlon = params[0], params[1], params[2], params[3], params[4]
    e, r_max, inherit = params[5], params[6], params[7]
    er_in, er_out, min_harm_d = params[8], params[9], params[10]
    n_harm = wr.shape[0]
    lat_cap = math.radians(89.9)
    for i in range(diam.shape[0]):
        radius = 0.5 * diam[i]
        reach = radius * r_max
        la_c = lat_c[i]
        lo_c = lon_c[i]
        d_lat = reach / big_r
        d_lon = reach / (big_r * math.cos(min(abs(la_c) + d_lat, lat_cap)))
        r0 = max(math.floor((lat_north - (la_c + d_lat)) / dlat), 0)
        r1 = min(math.ceil((lat_north - (la_c - d_lat)) / dlat) + 1, rows)
        c0 = max(math.floor((lo_c - d_lon - lon_west) / dlon), 0)
        c1 = min(math.ceil((lo_c + d_lon - lon_west) / dlon) + 1, cols)
        if r0 >= r1 or c0 >= c1:
            continue
        nr = r1 - r0
        nc = c1 - c0
        rbuf = np.empty((nr, nc))
        abuf = np.empty((nr, nc))
        xbuf = np.empty((nr, nc))
        ybuf = np.empty((nr, nc))
        use_harm = diam[i] >= min_harm_d
        # Normal equations of the plane h = p0 + p1 x + p2 y fitted inside the rim, x and y the
        # east and north offsets in crater radii.
        s1 = sx = sy = sxx = sxy = syy = sh_ = shx = shy = 0.0
        best = np.inf
        bi = 0
        bj = 0
        for a in range(nr):
            la = lat_rows[r0 + a]
            north = big_r * (la - la_c)
            east_scale = big_r * math.cos(0.5 * (la + la_c))
            for b in range(nc):
                east = east_scale * (lon_cols[c0 + b] - lo_c)
                rho = math.sqrt(east * east + north * north)
                r = rho / radius
                amp = 0.0
                if use_harm and rho > 0.0 and r < r_max * 1.5:
                    c1_ = east / rho
                    s1_ = north / rho
                    ck = c1_ * c1_ - s1_ * s1_  # harmonic 2
                    sk = 2.0 * s1_ * c1_
                    eps = 0.0
                    dlt = 0.0
                    for j in range(n_harm):
                        eps += wr[j] * (harm[i, 0, 2 * j] * ck + harm[i, 0, 2 * j + 1] * sk)
                        dlt += wh[j] * (harm[i, 1, 2 * j] * ck + harm[i, 1, 2 * j + 1] * sk)
                        ck, sk = ck * c1_ - sk * s1_, sk * c1_ + ck * s1_
                    r = r / max(1.0 + eps, 0.5)
                    amp = dlt  # relative rim-height change, applied as a bump at the rim
                x = east / radius
                y = north / radius
                rbuf[a, b] = r
                abuf[a, b] = amp
                xbuf[a, b] = x
                ybuf[a, b] = y
                if r < 1.0:
                    hv = heights[r0 + a, c0 + b]
                    s1 += 1.0
                    sx += x
                    sy += y
                    sxx += x * x
                    sxy += x * y
                    syy += y * y
                    sh_ += hv
                    shx += hv * x
                    shy += hv * y
                if r < best:
                    best = r
                    bi = a
                    bj = b
        # The pre-impact surface: the plane fitted inside the rim (so that a crater on a slope
        # keeps the slope), its mean if too few pixels, or the nearest pixel if none.
        p0 = heights[r0 + bi, c0 + bj]
        p1 = 0.0
        p2 = 0.0
        if s1 > 0.0:
            p0 = sh_ / s1
        if s1 >= 8.0:
            # Cramer's rule on [[s1, sx, sy], [sx, sxx, sxy], [sy, sxy, syy]] p = [sh, shx, shy].
            det = (
                s1 * (sxx * syy - sxy * sxy)
                - sx * (sx * syy - sxy * sy)
                + sy * (sx * sxy - sxx * sy)
            )
            if det > 1e-9 * s1 * s1 * s1:
                p0 = (
                    sh_ * (sxx * syy - sxy * sxy)
                    - sx * (shx * syy - sxy * shy)
                    + sy * (shx * sxy - sxx * shy)
                ) / det
                p1 = (
                    s1 * (shx * syy - sxy * shy)
                    - sh_ * (sx * syy - sxy * sy)
                    + sy * (sx * shy - shx * sy)
                ) / det
                p2 = (
                    s1 * (sxx * shy - shx * sxy)
                    - sx * (sx * shy - shx * sy)
                    + sh_ * (sx * sxy - sxx * sy)
                ) / det
        sh = shapes[i]
        for a in range(nr):
            for b in range(nc):
                r = rbuf[a, b]
                if r >= r_max:
                    continue
                t = min(max((er_out - r) / (er_out - er_in), 0.0), 1.0)
                erase = (1.0 - inherit) * t * t * (3.0 - 2.0 * t)
                old = heights[r0 + a, c0 + b]
                ref = p0 + p1 * xbuf[a, b] + p2 * ybuf[a, b]
                dh = _profile_at(r, sh[0], sh[1], sh[2], sh[3], e, r_max, relief[i])
                q = (r - 1.0) / _RIM_BUMP_WIDTH
                dh += abuf[a, b] * relief[i] * sh[1] * math.exp(-q * q)
                heights[r0 + a, c0 + b] = old + erase * (ref - old) + dh


def _harmonic_weights(rms: float) -> F64:
    """Per-harmonic weights (K,) for harmonics 2..K+1 with amplitude ~ 1/k and total RMS ``rms``."""
    inv_k = 1.0 / np.arange(2, 2 + _N_HARMONICS, dtype=np.float64)
    out: F64 = rms * inv_k / math.sqrt(float(np.sum(inv_k * inv_k)))
    return out


def _stamp_population(
    heights: F64,
    grid: _Grid,
    o: ProceduralTerrainOptions,
    pop: CraterPopulation,
    harmonics: F64,
    *,
    start: int,
    stop: int,
) -> None:
    """Stamp ``pop[start:stop]`` into ``heights`` (rows, cols) metres, in place, oldest first.

    ``harmonics``: (N, 2, 2K) standard normals for each crater's azimuthal rim harmonics.
    """
    if stop <= start:
        return
    sl = slice(start, stop)
    params = np.array(
        [
            _R_M,
            grid.lat_north_rad,
            grid.lon_west_rad,
            grid.lat_step_rad,
            grid.lon_step_rad,
            o.crater_ejecta_exponent,
            o.crater_ejecta_extent_radii,
            o.crater_inheritance,
            _ERASE_INNER,
            _ERASE_OUTER,
            _HARMONICS_MIN_PIXELS * o.resolution_m,
        ],
        dtype=np.float64,
    )
    _stamp_craters(
        heights,
        grid.lat_rows_rad,
        grid.lon_cols_rad,
        np.ascontiguousarray(np.radians(pop.lat_deg[sl])),
        np.ascontiguousarray(np.radians(pop.lon_deg[sl])),
        np.ascontiguousarray(pop.diameter_m[sl]),
        np.ascontiguousarray(pop.relief_factor[sl]),
        np.ascontiguousarray(_crater_shapes(pop.diameter_m[sl], o)),
        np.ascontiguousarray(harmonics[sl]),
        _harmonic_weights(o.crater_rim_irregularity),
        _harmonic_weights(o.crater_rim_height_variation),
        params,
    )


def _stamp_massif(field: F64, grid: _Grid, *, lat_rad: float, lon_rad: float, m: Massif) -> None:
    """Add one massif to ``field`` (rows, cols) metres, in place, over its window only."""
    long_m = m.half_width_m * m.aspect
    win = grid.window(lat_rad, lon_rad, _MASSIF_REACH * long_m)
    r0, r1, c0, c1 = win
    if r0 >= r1 or c0 >= c1:
        return
    east, north = grid.offsets_m(lat_rad, lon_rad, win)
    ca, sa = math.cos(m.azimuth_rad), math.sin(m.azimuth_rad)
    u = east * sa + north * ca  # along the long axis
    v = east * ca - north * sa
    q = np.sqrt((u / long_m) ** 2 + (v / m.half_width_m) ** 2)
    field[r0:r1, c0:c1] += m.height_m * np.exp(-(q**_MASSIF_EXPONENT))


def _spectral_pair(
    rows: int,
    cols: int,
    *,
    spacing_m: float,
    first: tuple[float, float],
    second: tuple[float, float],
    k_max_cpm: float | None,
    rng: np.random.Generator,
) -> tuple[F64, F64]:
    """Two independent periodic zero-mean fractal fields (rows, cols) with unit expected RMS.

    ``first`` and ``second`` give each field's (Hurst H, corner wavelength in metres): amplitude
    spectrum (k^2 + k0^2)^-((1 + H) / 2), k0 = 1 / corner. Spectral synthesis with one inverse
    FFT: with equal spectra, circular complex white noise, whose inverse transform has independent
    real and imaginary parts; otherwise Hermitian noise for each field, the second multiplied by i.
    Frequencies above ``k_max_cpm`` (cycles per metre) are left out, so smooth fields need only
    a small noise draw.
    """
    mr, mc = (rows - 1) // 2, (cols - 1) // 2
    if k_max_cpm is not None:
        mr = min(mr, math.ceil(k_max_cpm * rows * spacing_m))
        mc = min(mc, math.ceil(k_max_cpm * cols * spacing_m))
    m = np.arange(-mr, mr + 1)
    n = np.arange(-mc, mc + 1)
    ky = (m / (rows * spacing_m))[:, None]
    kx = (n / (cols * spacing_m))[None, :]
    k2 = kx * kx + ky * ky

    def amplitude(hurst: float, corner_m: float) -> F64:
        a: F64 = (k2 + corner_m**-2) ** (-0.5 * (1.0 + hurst))
        a[mr, mc] = 0.0
        return a

    shape = (2 * mr + 1, 2 * mc + 1)
    a1 = amplitude(*first)
    if second == first:
        noise = rng.standard_normal((2, *shape))
        spectrum = a1 * (noise[0] + 1j * noise[1])
        # Var(Re z) = Var(Im z) = sum(a^2) / N^2.
        norm1 = norm2 = math.sqrt(float(np.sum(a1 * a1)))
    else:
        a2 = amplitude(*second)
        noise = rng.standard_normal((4, *shape))
        b1 = noise[0] + 1j * noise[1]
        b2 = noise[2] + 1j * noise[3]
        h1 = (b1 + np.conj(b1[::-1, ::-1])) / math.sqrt(2.0)  # H(-k) = conj(H(k))
        h2 = (b2 + np.conj(b2[::-1, ::-1])) / math.sqrt(2.0)
        spectrum = a1 * h1 + 1j * (a2 * h2)
        # E|H|^2 = 2, so Var = 2 sum(a^2) / N^2.
        norm1 = math.sqrt(2.0 * float(np.sum(a1 * a1)))
        norm2 = math.sqrt(2.0 * float(np.sum(a2 * a2)))
    del noise
    full = np.zeros((rows, cols), dtype=np.complex128)
    full[np.ix_(m % rows, n % cols)] = spectrum
    del spectrum
    z = np.fft.ifft2(full)
    del full
    size = float(rows * cols)
    return z.real * (size / norm1), z.imag * (size / norm2)


# --------------------------------------------------------------------------------------------
# Generator
# --------------------------------------------------------------------------------------------


def generate_lunar_terrain(
    options: ProceduralTerrainOptions = ProceduralTerrainOptions(),
) -> ProceduralTerrain:
    """Generate a procedural lunar site (see the module docstring for the model).

    Deterministic for ``options`` (the seed included). Cost: two full-grid inverse FFTs plus
    stamping each crater over its window; the default 2000 x 2000 grid takes a few seconds on
    one core.
    """
    o = options
    rng = np.random.default_rng(o.seed)
    grid = _Grid.from_options(o)

    # Random draws, in a fixed order.
    n_large = o.n_large_craters + o.n_massifs
    ring_lat, ring_lon = _ring_positions(grid, o, n_large, rng)
    perm = rng.permutation(n_large)
    ring_lat, ring_lon = ring_lat[perm], ring_lon[perm]
    nl = o.n_large_craters
    large_d = o.large_crater_diameter_m * rng.uniform(0.8, 1.2, nl)
    large_t = np.zeros(nl)
    large = CraterPopulation(
        lat_deg=np.degrees(ring_lat[:nl]),
        lon_deg=np.degrees(ring_lon[:nl]),
        diameter_m=large_d,
        formation_time=large_t,
        relief_factor=np.maximum(
            relief_factor(o, diameter_m=large_d, formation_time=large_t), _LARGE_MIN_RELIEF
        ),
    )
    massifs = tuple(
        Massif(
            lat_deg=math.degrees(float(la)),
            lon_deg=math.degrees(float(lo)),
            height_m=o.massif_height_m * float(rng.uniform(0.6, 1.0)),
            half_width_m=o.massif_half_width_m * float(rng.uniform(0.7, 1.3)),
            aspect=float(rng.uniform(1.0, o.massif_max_aspect)),
            azimuth_rad=float(rng.uniform(0.0, math.pi)),
        )
        for la, lo in zip(ring_lat[nl:], ring_lon[nl:], strict=True)
    )
    craters = _clear_site(draw_crater_population(o, rng), grid, o)
    harm_large = rng.standard_normal((nl, 2, 2 * _N_HARMONICS))
    harm = rng.standard_normal((len(craters), 2, 2 * _N_HARMONICS))
    rough_spec = (o.roughness_hurst, o.roughness_corner_wavelength_m)
    highland_rough = regolith = None
    if o.roughness_rms_m > 0.0 or o.highland_roughness_rms_m > 0.0:
        highland_rough, regolith = _spectral_pair(
            grid.rows,
            grid.cols,
            spacing_m=o.resolution_m,
            first=rough_spec,
            second=rough_spec,
            k_max_cpm=None,
            rng=rng,
        )
    has_massifs = bool(massifs) and o.massif_height_m > 0.0
    regional = modulation = None
    if o.regional_relief_rms_m > 0.0 or has_massifs:
        mod_corner = 2.0 * o.massif_half_width_m
        regional, modulation = _spectral_pair(
            grid.rows,
            grid.cols,
            spacing_m=o.resolution_m,
            first=(1.0, o.regional_corner_wavelength_m),
            second=(1.0, mod_corner),
            k_max_cpm=_SMOOTH_BAND / min(o.regional_corner_wavelength_m, mod_corner),
            rng=rng,
        )

    # The pre-mare crust.
    heights = np.full((grid.rows, grid.cols), o.base_height_m, dtype=np.float64)
    if regional is not None and o.regional_relief_rms_m > 0.0:
        heights += o.regional_relief_rms_m * regional
    if o.site_depression_m != 0.0:
        east, north = grid.offsets_m(grid.lat0_rad, grid.lon0_rad, (0, grid.rows, 0, grid.cols))
        q2 = (east * east + north * north) / o.site_depression_radius_m**2
        heights -= o.site_depression_m * np.exp(-q2)
        del east, north, q2
    if has_massifs:
        assert modulation is not None
        relief = np.zeros_like(heights)
        for mas in massifs:
            _stamp_massif(
                relief,
                grid,
                lat_rad=math.radians(mas.lat_deg),
                lon_rad=math.radians(mas.lon_deg),
                m=mas,
            )
        heights += relief * np.maximum(1.0 + _MASSIF_MODULATION * modulation, 0.0)
        del relief
    del regional, modulation
    if highland_rough is not None and o.highland_roughness_rms_m > 0.0:
        heights += o.highland_roughness_rms_m * highland_rough
    del highland_rough

    # Craters, oldest first, with the mare flooding in between.
    _stamp_population(heights, grid, o, large, harm_large, start=0, stop=len(large))
    n_pre = int(np.searchsorted(craters.formation_time, 1.0 - o.post_mare_crater_fraction))
    _stamp_population(heights, grid, o, craters, harm, start=0, stop=n_pre)
    mare_level_m = math.nan
    if o.mare_fraction > 0.0:
        mare_level_m = float(np.quantile(heights, o.mare_fraction))
        np.maximum(heights, mare_level_m, out=heights)
    _stamp_population(heights, grid, o, craters, harm, start=n_pre, stop=len(craters))

    if regolith is not None and o.roughness_rms_m > 0.0:
        heights += o.roughness_rms_m * regolith
    log.debug(
        "procedural terrain seed=%d: %d craters (%d pre-mare), %d large craters, %d massifs, "
        "%dx%d, mare level %.1f m",
        o.seed,
        len(craters),
        n_pre,
        len(large),
        len(massifs),
        grid.rows,
        grid.cols,
        mare_level_m,
    )
    return ProceduralTerrain(
        heights_m=heights.astype(np.float32),
        lat_north_deg=math.degrees(grid.lat_north_rad),
        lon_west_deg=math.degrees(grid.lon_west_rad),
        lat_step_deg=math.degrees(grid.lat_step_rad),
        lon_step_deg=math.degrees(grid.lon_step_rad),
        options=o,
        craters=craters,
        large_craters=large,
        massifs=massifs,
        mare_level_m=mare_level_m,
        n_pre_mare_craters=n_pre,
    )


# --------------------------------------------------------------------------------------------
# Cache
# --------------------------------------------------------------------------------------------


def terrain_cache_key(options: ProceduralTerrainOptions) -> str:
    """Hex SHA-256 of the generator name and version, the numpy version and the options."""
    payload = json.dumps(
        {
            "generator": GENERATOR_NAME,
            "generator_version": GENERATOR_VERSION,
            "numpy": np.__version__,
            "options": dataclasses.asdict(options),
        },
        sort_keys=True,
    )
    return hashlib.sha256(payload.encode("utf-8")).hexdigest()


def cached_terrain_path(options: ProceduralTerrainOptions, cache_dir: Path) -> Path:
    """Path of the site's GeoTIFF in ``cache_dir``, generating and writing it on first use.

    The file name is derived from :func:`terrain_cache_key`. A new file is written to a temporary
    name in the same directory and renamed into place, so an interrupted write never leaves a
    partial file under the final name; an existing file is returned without regenerating.
    """
    cache_dir = Path(cache_dir)
    path = cache_dir / f"lunar_procedural_{terrain_cache_key(options)[:20]}.tif"
    if path.is_file():
        return path
    cache_dir.mkdir(parents=True, exist_ok=True)
    terrain = generate_lunar_terrain(options)
    fd, tmp_name = tempfile.mkstemp(prefix=f".{path.stem}.", suffix=".tmp.tif", dir=cache_dir)
    os.close(fd)
    tmp = Path(tmp_name)
    try:
        terrain.write_geotiff(tmp)
        os.replace(tmp, path)
    except BaseException:
        tmp.unlink(missing_ok=True)
        raise
    log.info("wrote procedural terrain %s", path)
    return path
