"""A truth terrain rougher than its map: the DEM plus the relief the DEM does not hold.

A DEM is a smoothed, noisy picture of the ground: below its effective resolution it holds
nothing, and its heights are off by the product's random error (`core.dem.accuracy`). To
test a fix against a world that is not its own map, `truth_terrain` adds relief in one of two
bands (``ReliefOptions.band``):

* **"sub-resolution"** (the default): the waves shorter than the effective resolution, which
  the DEM cannot hold: a Gaussian random field with the fractional-Brownian 2-D power spectrum
  ``k^-(2 + 2H)`` for ``|k| > 1 / effective_resolution_m``, ``sigma_m`` RMS. The caller takes
  ``sigma_m`` from the DEM's own roughness (`core.dem.roughness`: the continuation of its
  deviogram below the resolution, at most the product's stated accuracy), so the truth is as
  rough as the region, not as a global figure.
* **"broadband"** (a stress case): ``sigma_m`` (the product's stated accuracy) spread over a
  spectrum ``(k^2 + k0^2)^-(1 + H)`` with ``k0 = 1 / corner_m``, the corner at ten times the
  effective resolution (`CORNER_RESOLUTIONS`; flat beyond): most of it in waves of the
  resolution and longer, as stereo artefacts would be. It is made in two bands: on the DEM's
  own grid (wavelengths of four postings and more, out to the far field) and on the fine grid
  (between two fine postings and four DEM postings); each band's RMS is its share of the
  spectrum's variance (closed form), so the sum has ``sigma_m``.

Both use Hurst exponent ``hurst`` (0.8: lunar and terrestrial topography at 100 m-1 km).

* **Small craters** (the Moon): the fine grid also gets the craters the DEM cannot resolve,
  diameters from ``crater_min_diameter_m`` up to the effective resolution, drawn and stamped
  by `core.dem.procedural` (its SFD, shapes, degradation and erasure of older relief) with the
  mare density by default (N(>1 km) = 0.01 per km^2, slope 2: 1 crater > 100 m per km^2).
  Boulders (metres) are below any posting here and left out. Crater relief comes on top of
  ``sigma_m`` (`Relief.crater_rms_m` says how much).

The fine grid is a north-up lat/lon grid over the region plus ``margin_m``, at
``fine_posting_m`` (default a quarter of the DEM's posting, coarser if the grid would exceed
``max_side`` pixels), its heights the DEM (plus any coarse band) resampled (bilinear) plus the
fine band and the craters, tapered to nothing over the outer ``taper_fraction`` so that it
meets the coarse layer without a step. The truth `Terrain` stacks it in front of the coarse
layer(s); beyond the fine grid the truth is the map (far ridges, where sub-resolution relief
moves the horizon least).

Deterministic for ``seed``: every worker of a Monte Carlo builds the same world.
"""

from __future__ import annotations

import math
from dataclasses import dataclass, replace

import numpy as np
from numpy.typing import NDArray

from horizon_nav.core.dem.layer import DemLayer, layer_from_lonlat_grid
from horizon_nav.core.dem.terrain import Terrain

F64 = NDArray[np.float64]
MOON_MARE_CRATER_DENSITY = 0.01  # N(>1 km) per km^2 (core.dem.procedural: the mare's)
# The coarse band stops at 4 DEM postings: shorter waves would be flattened by the bilinear
# interpolation between posts (a 2-post wave vanishes between them) and miss their share.
SPLIT_CYCLES = 0.25
# The spectrum's corner, in effective resolutions: the DEM's error is correlated over about ten
# resolution cells, and the relief below its resolution then has RMS slopes of a few degrees at
# tens of metres (measured: tests/batch/test_integrity.py), as lunar and terrestrial plains.
# A corner at the resolution itself would put 20 m of relief into 300 m waves: 19 deg slopes at
# 30 m, rougher than any highland.
CORNER_RESOLUTIONS = 10.0
PURE_POWER_LAW_CORNERS = 1000.0
RELIEF_BANDS = ("sub-resolution", "broadband")


@dataclass(frozen=True)
class ReliefOptions:
    """See the module docstring. ``region`` (lat min, lat max, lon min, lon max) deg is where
    the fine grid goes; ``effective_resolution_m`` the DEM's (`VerticalAccuracy`)."""

    sigma_m: float
    effective_resolution_m: float
    region: tuple[float, float, float, float]
    seed: int = 0
    hurst: float = 0.8
    margin_m: float = 5_000.0
    fine_posting_m: float | None = None
    max_side: int = 3072
    taper_fraction: float = 0.1
    craters: bool = False
    crater_density_per_km2: float = MOON_MARE_CRATER_DENSITY
    crater_min_diameter_m: float | None = None  # default 4 fine postings
    band: str = "sub-resolution"  # or "broadband" (module docstring)

    def __post_init__(self) -> None:
        if not self.sigma_m >= 0.0:
            raise ValueError(f"relief sigma_m must be >= 0, got {self.sigma_m}")
        if not 0.0 < self.hurst < 1.0:
            raise ValueError(f"hurst must be in (0, 1), got {self.hurst}")
        if not self.effective_resolution_m > 0.0:
            raise ValueError("effective_resolution_m must be > 0")
        if self.band not in RELIEF_BANDS:
            raise ValueError(f"relief band must be one of {RELIEF_BANDS}, got {self.band!r}")

    @property
    def corner_m(self) -> float:
        if self.band == "sub-resolution":  # a pure power law: the corner far beyond the band
            return PURE_POWER_LAW_CORNERS * self.effective_resolution_m
        return CORNER_RESOLUTIONS * self.effective_resolution_m


@dataclass(frozen=True)
class Relief:
    """The truth terrain and what went into it: the RMS of each fractal band as made, the
    craters' RMS on the fine grid, and the fine grid's posting and shape."""

    terrain: Terrain
    coarse_rms_m: float
    fine_rms_m: float
    crater_rms_m: float
    craters: int
    fine_posting_m: float
    fine_shape: tuple[int, int]
    fine_grid_deg: tuple[float, float, float, float]  # lat north, lon west, dlat, dlon

    def fine_lat_lon_rad(self) -> tuple[F64, F64]:
        """(rows, cols) latitude and longitude (rad) of the fine grid's pixel centres."""
        lat_n, lon_w, dlat, dlon = self.fine_grid_deg
        rows, cols = self.fine_shape
        lat = np.radians(lat_n - dlat * np.arange(rows))[:, None]
        lon = np.radians(lon_w + dlon * np.arange(cols))[None, :]
        la, lo = np.broadcast_arrays(lat, lon)
        return np.array(la), np.array(lo)

    def to_json(self) -> dict[str, float | int | list[int]]:
        return {
            "coarse_rms_m": self.coarse_rms_m,
            "fine_rms_m": self.fine_rms_m,
            "crater_rms_m": self.crater_rms_m,
            "craters": self.craters,
            "fine_posting_m": self.fine_posting_m,
            "fine_shape": list(self.fine_shape),
        }


def fbm_variance_below(k_cpm: float, *, hurst: float, corner_m: float) -> float:
    """Variance (up to a constant) of the spectrum ``(k^2 + k0^2)^-(1+H)`` over 0 <= |k| <=
    ``k_cpm`` (2-D): ``(k0^-2H - (k^2 + k0^2)^-H) / 2H``."""
    k0 = 1.0 / corner_m
    return float((k0 ** (-2 * hurst) - (k_cpm**2 + k0**2) ** (-hurst)) / (2.0 * hurst))


def spectral_field(
    shape: tuple[int, int],
    spacing_m: float,
    *,
    hurst: float,
    corner_m: float,
    k_min_cpm: float,
    rng: np.random.Generator,
    k_max_cpm: float | None = None,
) -> F64:
    """A periodic zero-mean field of unit RMS on a grid of ``spacing_m``: white noise shaped by
    the amplitude spectrum ``(k^2 + k0^2)^-((1 + H) / 2)`` for ``k_min_cpm < |k|`` (cycles per
    metre) up to ``k_max_cpm`` (None: the grid's Nyquist), nothing outside."""
    from scipy import fft

    rows, cols = shape
    # Made on the next FFT-friendly size and cropped (a periodic field, cut: still stationary).
    pr, pc = fft.next_fast_len(rows, real=True), fft.next_fast_len(cols, real=True)
    spec = fft.rfft2(rng.standard_normal((pr, pc)).astype(np.float32), workers=1)
    ky = np.fft.fftfreq(pr, d=spacing_m).astype(np.float32)[:, None]
    kx = np.fft.rfftfreq(pc, d=spacing_m).astype(np.float32)[None, :]
    k2 = ky * ky + kx * kx
    amp = (k2 + np.float32(corner_m**-2)) ** np.float32(-0.5 * (1.0 + hurst))
    amp[k2 <= k_min_cpm**2] = 0.0
    if k_max_cpm is not None:
        amp[k2 > k_max_cpm**2] = 0.0
    spec *= amp
    del amp, k2
    field: F64 = np.asarray(fft.irfft2(spec, s=(pr, pc), workers=1)[:rows, :cols], np.float64)
    rms = float(np.sqrt(np.mean(field * field)))
    if rms > 0.0:
        field /= rms
    return field


def _band_sigmas(
    o: ReliefOptions, dem_posting_m: float, fine_posting_m: float
) -> tuple[float, float]:
    """The RMS of the coarse band (wavelengths >= 4 DEM postings) and of the fine band
    (between 2 fine and 4 DEM postings), splitting ``sigma_m`` by the spectrum's variance."""
    if o.band == "sub-resolution":
        return 0.0, o.sigma_m
    kw = {"hurst": o.hurst, "corner_m": o.corner_m}
    v_dem = fbm_variance_below(SPLIT_CYCLES / dem_posting_m, **kw)
    v_all = fbm_variance_below(0.5 / fine_posting_m, **kw)
    frac = v_dem / v_all if v_all > 0 else 1.0
    return o.sigma_m * math.sqrt(frac), o.sigma_m * math.sqrt(max(1.0 - frac, 0.0))


def _fine_band_start(o: ReliefOptions, dem_posting_m: float) -> float:
    """Cycles per metre where the fine band begins: the effective resolution for the
    sub-resolution relief, four DEM postings for the broadband one's short waves."""
    if o.band == "sub-resolution":
        return 1.0 / o.effective_resolution_m
    return SPLIT_CYCLES / dem_posting_m


def truth_terrain(dem: Terrain, options: ReliefOptions) -> Relief:
    """The truth terrain (module docstring) over ``dem``'s layers."""
    o = options
    rng = np.random.default_rng([o.seed, 4242])
    posting = dem.pixel_size_m
    fine_posting, shape, grid = _fine_grid(o, dem, posting)
    sig_c, sig_f = _band_sigmas(o, posting, fine_posting)
    coarse, coarse_rms = _coarse_layers(dem, o, sig_c, rng)
    lat_n, lon_w, dlat, dlon = grid
    lat = np.radians(lat_n - dlat * np.arange(shape[0]))[:, None]
    lon = np.radians(lon_w + dlon * np.arange(shape[1]))[None, :]
    lat_g, lon_g = np.broadcast_arrays(lat, lon)
    base = _sample(coarse, lat_g, lon_g)
    fine = sig_f * spectral_field(
        shape,
        fine_posting,
        hurst=o.hurst,
        corner_m=o.corner_m,
        k_min_cpm=_fine_band_start(o, posting),
        rng=rng,
    )
    stamped = base + fine
    n_craters, crater_rms = 0, 0.0
    if o.craters:
        before = stamped.copy()
        n_craters = _stamp_craters(stamped, dem, o, grid, shape, fine_posting, rng)
        d = (stamped - before)[np.isfinite(before)]
        crater_rms = float(np.sqrt(np.mean(d * d))) if d.size else 0.0
    heights = base + _taper(shape, o.taper_fraction) * (stamped - base)
    fine_layer = layer_from_lonlat_grid(
        heights,
        lat_north_deg=lat_n,
        lon_west_deg=lon_w,
        lat_step_deg=dlat,
        lon_step_deg=dlon,
        body=dem.body,
        name=f"{dem.layers[0].name} fine relief",
    )
    fine_ok = fine[np.isfinite(base)]
    return Relief(
        terrain=Terrain(layers=(fine_layer, *coarse)),
        coarse_rms_m=coarse_rms,
        fine_rms_m=float(np.sqrt(np.mean(fine_ok * fine_ok))) if fine_ok.size else 0.0,
        crater_rms_m=crater_rms,
        craters=n_craters,
        fine_posting_m=fine_posting,
        fine_shape=shape,
        fine_grid_deg=grid,
    )


def _coarse_layers(
    dem: Terrain, o: ReliefOptions, sigma_m: float, rng: np.random.Generator
) -> tuple[list[DemLayer], float]:
    """The DEM's layers with the broadband relief's long waves (none: the layers as given) and
    that band's RMS as made."""
    if sigma_m <= 0.0:
        return list(dem.layers), 0.0
    out: list[DemLayer] = []
    rms = 0.0
    for layer in dem.layers:
        field = spectral_field(
            layer.shape,
            layer.pixel_size_m,
            hurst=o.hurst,
            corner_m=o.corner_m,
            k_min_cpm=0.0,
            rng=rng,
            k_max_cpm=SPLIT_CYCLES / layer.pixel_size_m,
        )
        h = (layer.heights_m.astype(np.float64) + sigma_m * field).astype(np.float32)
        rms = rms or sigma_m * float(np.sqrt(np.mean(field * field)))
        out.append(replace(layer, heights_m=h, pyramid=[], name=f"{layer.name} + relief"))
    return out, rms


def _fine_grid(
    o: ReliefOptions, dem: Terrain, posting: float
) -> tuple[float, tuple[int, int], tuple[float, float, float, float]]:
    """(posting m, (rows, cols), (lat north, lon west, dlat, dlon) deg) of the square fine grid
    centred on the region, holding the region plus the margin."""
    la0, la1, lo0, lo1 = o.region
    lat_c, lon_c = 0.5 * (la0 + la1), 0.5 * (lo0 + lo1)
    r = dem.body.mean_radius_m
    coslat = math.cos(math.radians(lat_c))
    side_m = max(math.radians(la1 - la0) * r, math.radians(lo1 - lo0) * r * coslat)
    side_m += 2.0 * o.margin_m
    fine = o.fine_posting_m or 0.25 * posting
    fine = max(fine, side_m / o.max_side)
    n = max(round(side_m / fine), 16)
    dlat = math.degrees(fine / r)
    dlon = math.degrees(fine / (r * coslat))
    lat_n = lat_c + 0.5 * (n - 1) * dlat
    lon_w = lon_c - 0.5 * (n - 1) * dlon
    return fine, (n, n), (lat_n, lon_w, dlat, dlon)


def _sample(layers: list[DemLayer], lat: F64, lon: F64) -> F64:
    """Heights of the first layer with a valid one (a Terrain's priority), NaN in none."""
    out = np.full(lat.shape, np.nan)
    for layer in layers:
        todo = ~np.isfinite(out)
        if not todo.any():
            break
        out[todo] = layer.sample(lat[todo], lon[todo])
    return out


def _taper(shape: tuple[int, int], fraction: float) -> F64:
    """1 inside, a raised cosine to 0 over the outer ``fraction`` of each side."""

    def ramp(n: int) -> F64:
        w = max(int(fraction * n), 1)
        x = np.ones(n)
        t = 0.5 - 0.5 * np.cos(np.pi * np.arange(w) / w)
        x[:w] = t
        x[n - w :] = t[::-1]
        return x

    out: F64 = np.outer(ramp(shape[0]), ramp(shape[1]))
    return out


def _stamp_craters(
    heights: F64,
    dem: Terrain,
    o: ReliefOptions,
    grid: tuple[float, float, float, float],
    shape: tuple[int, int],
    posting: float,
    rng: np.random.Generator,
) -> int:
    """Stamp the sub-resolution crater population into ``heights`` (in place); the count."""
    from horizon_nav.core.dem import procedural as pc

    lat_n, lon_w, dlat, dlon = grid
    n = shape[0]
    lat_c = lat_n - 0.5 * (n - 1) * dlat
    lon_c = lon_w + 0.5 * (n - 1) * dlon
    d_min = o.crater_min_diameter_m or 4.0 * posting
    d_max = max(o.effective_resolution_m, 1.5 * d_min)
    opts = pc.ProceduralTerrainOptions(
        seed=o.seed,
        center_lat_deg=lat_c,
        center_lon_deg=lon_c,
        size_m=n * posting,
        resolution_m=posting,
        site_clear_radius_m=0.0,
        crater_density_per_km2=o.crater_density_per_km2,
        crater_min_diameter_m=d_min,
        crater_max_diameter_m=d_max,
    )
    g = pc._Grid(
        rows=n,
        cols=n,
        lat0_rad=math.radians(lat_c),
        lon0_rad=math.radians(lon_c),
        lat_north_rad=math.radians(lat_n),
        lon_west_rad=math.radians(lon_w),
        lat_step_rad=math.radians(dlat),
        lon_step_rad=math.radians(dlon),
    )
    pop = pc.draw_crater_population(opts, rng)
    if len(pop) == 0:
        return 0
    harmonics = rng.standard_normal((len(pop), 2, 2 * pc._N_HARMONICS))
    ok = np.isfinite(heights)
    work = np.where(ok, heights, np.nanmean(heights) if ok.any() else 0.0)
    pc._stamp_population(work, g, opts, pop, harmonics, start=0, stop=len(pop))
    heights[ok] = work[ok]
    return len(pop)
