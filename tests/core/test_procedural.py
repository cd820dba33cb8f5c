"""Procedural lunar terrain: determinism, grid geometry, crater statistics and shapes, GeoTIFF
output and the on-disk cache.

Truths used: the spherical geodesic distance from pyproj.Geod on the 1737.4 km sphere (grid
spacing, crater circularity), the spherical-rectangle area formula and the power-law SFD written
out here (crater counts), the profile numbers of the brief (depth/diameter 0.2, rim 0.04 D,
ejecta (r/R)^-3) and rasterio/pyproj reading the written file back.
"""

from __future__ import annotations

import dataclasses
import json
import math
import os
from pathlib import Path
from typing import Any

import numpy as np
import pyproj
import pytest
import rasterio

from horizon_nav.core.dem import procedural as proc
from horizon_nav.core.dem.procedural import (
    ProceduralTerrain,
    ProceduralTerrainOptions,
    cached_terrain_path,
    draw_crater_population,
    generate_lunar_terrain,
    moon_geographic_crs,
)

R_MOON_M = 1_737_400.0
GEOD = pyproj.Geod(a=R_MOON_M, f=0.0)


def small_options(**overrides: Any) -> ProceduralTerrainOptions:
    """A 12 km, 200 x 200 site with every layer switched on, scaled down to fit."""
    kw: dict[str, Any] = {
        "size_m": 12_000.0,
        "resolution_m": 60.0,
        "crater_min_diameter_m": 120.0,
        "crater_max_diameter_m": 3_000.0,
        "large_crater_diameter_m": 4_000.0,
        "large_feature_min_distance_m": 2_500.0,
        "large_feature_max_distance_m": 4_500.0,
        "massif_half_width_m": 800.0,
        "massif_height_m": 300.0,
        "regional_corner_wavelength_m": 10_000.0,
        "regional_relief_rms_m": 50.0,
        "roughness_corner_wavelength_m": 2_000.0,
        "site_clear_radius_m": 300.0,
    }
    kw.update(overrides)
    return ProceduralTerrainOptions(**kw)


def flat_single_crater_options(diameter_m: float, **overrides: Any) -> ProceduralTerrainOptions:
    """One large crater at the site centre on a flat plain: no population, massifs, roughness,
    regional relief, site depression, flooding or azimuthal rim variation."""
    kw: dict[str, Any] = {
        "size_m": 4.0 * diameter_m,
        "resolution_m": diameter_m / 100.0,
        "crater_density_per_km2": 0.0,
        "n_massifs": 0,
        "n_large_craters": 1,
        "large_crater_diameter_m": diameter_m,
        "large_feature_min_distance_m": 0.0,
        "large_feature_max_distance_m": 0.0,
        "roughness_rms_m": 0.0,
        "highland_roughness_rms_m": 0.0,
        "regional_relief_rms_m": 0.0,
        "mare_fraction": 0.0,
        "site_depression_m": 0.0,
        "site_clear_radius_m": 0.0,
        "crater_rim_irregularity": 0.0,
        "crater_rim_height_variation": 0.0,
    }
    kw.update(overrides)
    return ProceduralTerrainOptions(**kw)


def pixel_centres_deg(t: ProceduralTerrain) -> tuple[np.ndarray, np.ndarray]:
    """(rows, cols) latitude and longitude grids of pixel centres, degrees."""
    rows, cols = t.shape
    lat = t.lat_north_deg - t.lat_step_deg * np.arange(rows)
    lon = t.lon_west_deg + t.lon_step_deg * np.arange(cols)
    return np.meshgrid(lat, lon, indexing="ij")


def distance_to_m(t: ProceduralTerrain, lat_deg: float, lon_deg: float) -> np.ndarray:
    """Geodesic distance (rows, cols) metres of each pixel centre from a point."""
    lat, lon = pixel_centres_deg(t)
    _, _, dist = GEOD.inv(np.full_like(lon, lon_deg), np.full_like(lat, lat_deg), lon, lat)
    return np.asarray(dist)


@pytest.fixture(scope="module")
def default_terrain() -> ProceduralTerrain:
    return generate_lunar_terrain()


# --------------------------------------------------------------------------------------------
# Determinism, grid and plausibility
# --------------------------------------------------------------------------------------------


def test_same_seed_gives_identical_terrain() -> None:
    a = generate_lunar_terrain(small_options(seed=7))
    b = generate_lunar_terrain(small_options(seed=7))
    np.testing.assert_array_equal(a.heights_m, b.heights_m)
    np.testing.assert_array_equal(a.craters.to_array(), b.craters.to_array())
    assert a.massifs == b.massifs


def test_different_seed_gives_different_terrain() -> None:
    a = generate_lunar_terrain(small_options(seed=7))
    b = generate_lunar_terrain(small_options(seed=8))
    assert a.heights_m.shape == b.heights_m.shape
    # Not just a few pixels: the two sites are unrelated.
    assert np.mean(a.heights_m != b.heights_m) > 0.99
    assert abs(np.corrcoef(a.heights_m.ravel(), b.heights_m.ravel())[0, 1]) < 0.5


@pytest.mark.parametrize(
    ("lat_deg", "lon_deg", "size_m", "res_m"),
    [(25.5, 30.5, 12_000.0, 60.0), (-60.0, 200.0, 9_000.0, 45.0), (0.0, -170.0, 3_200.0, 20.0)],
)
def test_grid_shape_and_spacing_match_options(
    lat_deg: float, lon_deg: float, size_m: float, res_m: float
) -> None:
    o = small_options(center_lat_deg=lat_deg, center_lon_deg=lon_deg, size_m=size_m)
    o = dataclasses.replace(o, resolution_m=res_m)
    t = generate_lunar_terrain(o)
    n = round(size_m / res_m)
    assert t.heights_m.shape == (n, n)
    assert t.heights_m.dtype == np.float32
    assert t.lat_step_deg > 0.0
    assert t.lon_step_deg > 0.0
    # The centre of the grid is the requested centre.
    assert t.lat_north_deg - 0.5 * (n - 1) * t.lat_step_deg == pytest.approx(lat_deg, abs=1e-9)
    assert t.lon_west_deg + 0.5 * (n - 1) * t.lon_step_deg == pytest.approx(lon_deg, abs=1e-9)
    # Geodesic spacing between neighbouring pixel centres at the centre latitude (independent:
    # pyproj on the 1737.4 km sphere) equals resolution_m in both directions.
    _, _, d_ns = GEOD.inv(lon_deg, lat_deg, lon_deg, lat_deg + t.lat_step_deg)
    _, _, d_ew = GEOD.inv(lon_deg, lat_deg, lon_deg + t.lon_step_deg, lat_deg)
    assert d_ns == pytest.approx(res_m, rel=1e-9)
    assert d_ew == pytest.approx(res_m, rel=1e-6)
    lat_rad, lon_rad = t.lat_lon_grid_rad()
    assert lat_rad.shape == (n,)
    assert lon_rad.shape == (n,)
    assert np.all(np.diff(lat_rad) < 0.0)
    assert np.all(np.diff(lon_rad) > 0.0)
    assert math.degrees(lat_rad[0]) == pytest.approx(t.lat_north_deg, abs=1e-12)
    assert math.degrees(lon_rad[0]) == pytest.approx(t.lon_west_deg, abs=1e-12)


def test_default_site_is_plausible_lunar_terrain(default_terrain: ProceduralTerrain) -> None:
    t = default_terrain
    o = t.options
    assert o == ProceduralTerrainOptions()
    assert t.heights_m.shape == (2000, 2000)
    h = t.heights_m.astype(np.float64)
    assert np.all(np.isfinite(h))
    # The Moon's total relief is -9.1 .. +10.8 km; a 120 km site spans a few km at most.
    assert -9_000.0 < h.min() < -300.0
    assert 300.0 < h.max() < 10_000.0
    assert 100.0 < h.std() < 2_000.0
    # Mare flooding: about mare_fraction of the site lies near the flood level (the regolith
    # roughness and young craters spread it a little).
    near_level = np.abs(h - t.mare_level_m) < 4.0 * o.roughness_rms_m
    assert 0.3 < near_level.mean() < 0.55
    # The observer at the centre stands on open, gentle ground of the mare plain or a young
    # ejecta blanket over it (site depression + clear radius), not in a crater.
    c = h.shape[0] // 2
    assert abs(h[c, c] - t.mare_level_m) < 200.0
    k = int(1_000.0 / o.resolution_m)
    grad_y, grad_x = np.gradient(h[c - k : c + k + 1, c - k : c + k + 1], o.resolution_m)
    assert np.median(np.degrees(np.arctan(np.hypot(grad_x, grad_y)))) < 5.0
    # Slopes: gentle on average, with steep crater walls and massif flanks present.
    slope_deg = np.degrees(np.arctan(np.abs(np.diff(h, axis=1)) / o.resolution_m))
    assert 0.5 < np.median(slope_deg) < 10.0
    assert np.percentile(slope_deg, 99.9) > 20.0
    assert len(t.massifs) == 3
    assert len(t.large_craters) == 1
    # Large features lie on the ring around the centre.
    for lat, lon in [(m.lat_deg, m.lon_deg) for m in t.massifs] + [
        (float(a), float(b))
        for a, b in zip(t.large_craters.lat_deg, t.large_craters.lon_deg, strict=True)
    ]:
        _, _, d = GEOD.inv(o.center_lon_deg, o.center_lat_deg, lon, lat)
        assert o.large_feature_min_distance_m - 100.0 < d < o.large_feature_max_distance_m + 100.0


def test_default_site_centre_is_clear_and_highlands_are_more_cratered(
    default_terrain: ProceduralTerrain,
) -> None:
    t = default_terrain
    o = t.options
    c = t.craters
    _, _, d = GEOD.inv(
        np.full(len(c), o.center_lon_deg), np.full(len(c), o.center_lat_deg), c.lon_deg, c.lat_deg
    )
    assert np.all(d >= o.site_clear_radius_m + 0.6 * c.diameter_m - 1.0)
    # Only the craters younger than the flooding survive on the mare.
    n_post = len(c) - t.n_pre_mare_craters
    assert n_post / len(c) == pytest.approx(o.post_mare_crater_fraction, abs=0.02)
    assert np.all(c.formation_time[t.n_pre_mare_craters :] >= 1.0 - o.post_mare_crater_fraction)
    assert np.all(np.diff(c.formation_time) >= 0.0)
    assert np.all((c.relief_factor >= o.crater_min_relief_factor) & (c.relief_factor <= 1.0))


# --------------------------------------------------------------------------------------------
# Crater population
# --------------------------------------------------------------------------------------------


def sphere_box_area_km2(south: float, north: float, west: float, east: float) -> float:
    """Area of a lat/lon rectangle on the Moon sphere, km^2 (arguments in degrees)."""
    r_km = R_MOON_M / 1000.0
    return (
        r_km**2
        * math.radians(east - west)
        * (math.sin(math.radians(north)) - math.sin(math.radians(south)))
    )


@pytest.mark.parametrize("slope", [1.5, 2.0, 3.0])
def test_crater_counts_follow_the_cumulative_sfd(slope: float) -> None:
    density, d_min, d_max = 0.05, 300.0, 30_000.0
    o = ProceduralTerrainOptions(
        seed=11,
        size_m=100_000.0,
        resolution_m=500.0,
        crater_sfd_slope=slope,
        crater_density_per_km2=density,
        crater_min_diameter_m=d_min,
        crater_max_diameter_m=d_max,
        site_clear_radius_m=0.0,
    )
    t = generate_lunar_terrain(o)
    west, south, east, north = t.bounds_deg()
    c = t.craters
    assert np.all((c.diameter_m >= d_min) & (c.diameter_m <= d_max))
    inside = (c.lat_deg >= south) & (c.lat_deg < north) & (c.lon_deg >= west) & (c.lon_deg < east)
    diam = c.diameter_m[inside]
    area = sphere_box_area_km2(south, north, west, east)
    assert area == pytest.approx(100.0**2, rel=1e-3)

    thresholds = d_min * 2.0 ** np.arange(7)
    observed = np.array([np.sum(diam >= d) for d in thresholds])
    expected = density * area * ((thresholds / 1000.0) ** -slope - (d_max / 1000.0) ** -slope)
    np.testing.assert_allclose(
        [proc.expected_crater_count(o, diameter_m=d, area_km2=area) for d in thresholds],
        expected,
        rtol=1e-12,
    )
    # Each cumulative count is Poisson: within 4 sigma of its expectation.
    assert np.all(np.abs(observed - expected) <= 4.0 * np.sqrt(expected) + 1.0), (
        f"seed {o.seed}: observed {observed}, expected {expected.round(1)}"
    )
    # The fitted log-log slope of N(>D) over the well-populated range matches the option.
    ok = expected > 30.0
    trunc = (d_max / 1000.0) ** -slope
    n_corr = observed[ok] - density * area * trunc  # undo the truncation at d_max
    fit = np.polyfit(np.log(thresholds[ok]), np.log(n_corr), 1)[0]
    assert -fit == pytest.approx(slope, abs=0.12), f"seed {o.seed}: fitted slope {-fit:.3f}"


def test_crater_centres_are_uniform_by_area() -> None:
    o = ProceduralTerrainOptions(
        seed=3, size_m=100_000.0, resolution_m=500.0, crater_min_diameter_m=300.0
    )
    pop = draw_crater_population(o, np.random.default_rng(3))
    t = generate_lunar_terrain(dataclasses.replace(o, crater_density_per_km2=0.0))
    west, south, east, north = t.bounds_deg()
    lat_mid = 0.5 * (south + north)
    lon_mid = 0.5 * (west + east)
    inside = (
        (pop.lat_deg >= south)
        & (pop.lat_deg < north)
        & (pop.lon_deg >= west)
        & (pop.lon_deg < east)
    )
    counts = []
    for lat_lo, lat_hi in ((south, lat_mid), (lat_mid, north)):
        for lon_lo, lon_hi in ((west, lon_mid), (lon_mid, east)):
            q = inside & (pop.lat_deg >= lat_lo) & (pop.lat_deg < lat_hi)
            q &= (pop.lon_deg >= lon_lo) & (pop.lon_deg < lon_hi)
            frac = sphere_box_area_km2(lat_lo, lat_hi, lon_lo, lon_hi) / sphere_box_area_km2(
                south, north, west, east
            )
            counts.append((int(q.sum()), frac * int(inside.sum())))
    for got, want in counts:
        assert abs(got - want) < 4.0 * math.sqrt(want), counts


# --------------------------------------------------------------------------------------------
# Crater shapes
# --------------------------------------------------------------------------------------------


def test_single_simple_crater_has_bowl_raised_rim_and_ejecta() -> None:
    t = generate_lunar_terrain(flat_single_crater_options(5_000.0, seed=4))
    assert len(t.craters) == 0
    assert len(t.large_craters) == 1
    d_m = float(t.large_craters.diameter_m[0])
    f = float(t.large_craters.relief_factor[0])
    assert 4_000.0 <= d_m <= 6_000.0
    assert 0.6 <= f <= 1.0
    radius = 0.5 * d_m
    h = t.heights_m.astype(np.float64)
    dist = distance_to_m(t, float(t.large_craters.lat_deg[0]), float(t.large_craters.lon_deg[0]))
    r = dist / radius

    # Flat plain beyond the ejecta.
    assert np.all(h[r > 3.05] == 0.0)
    # Depression: the centre sits at rim - depth = (0.04 - 0.2) D below the plain (times relief).
    floor_m = f * (0.04 - 0.2) * d_m
    assert h[r < 0.03].mean() == pytest.approx(floor_m, rel=0.01)
    assert np.all(h[r < 0.85] < 0.0)
    # Raised rim at about one radius, ~0.04 D high (softened by degradation by at most ~20 %).
    assert np.all(h[(r > 1.0) & (r < 1.3)] > 0.0)
    ring = (r > 0.8) & (r < 1.3)
    r_peak = r[ring][np.argmax(h[ring])]
    assert 0.97 < r_peak < 1.05
    assert 0.75 * f * 0.04 * d_m < h[ring].max() <= 1.001 * f * 0.04 * d_m
    # Radial symmetry in metres on the sphere: the height is a function of geodesic distance.
    for lo, hi in ((0.3, 0.35), (0.7, 0.72), (1.5, 1.52), (2.0, 2.02)):
        band = h[(r > lo) & (r < hi)]
        band_profile = proc.crater_profile_m(
            np.array([lo, hi]), diameter_m=d_m, options=t.options, relief=f
        )
        assert band.max() - band.min() <= np.abs(np.diff(band_profile))[0] + 0.05

    # Ejecta thin as (r/R)^-3, tapered to zero at 3 radii.
    def ejecta_model(x: float) -> float:
        return (x**-3 - 3.0**-3) / (1.0 - 3.0**-3)

    h15 = h[(r > 1.49) & (r < 1.51)].mean()
    h20 = h[(r > 1.99) & (r < 2.01)].mean()
    h25 = h[(r > 2.49) & (r < 2.51)].mean()
    assert h20 / h15 == pytest.approx(ejecta_model(2.0) / ejecta_model(1.5), rel=0.03)
    assert h25 / h15 == pytest.approx(ejecta_model(2.5) / ejecta_model(1.5), rel=0.03)


def test_large_crater_is_complex_with_flat_floor_and_central_peak() -> None:
    t = generate_lunar_terrain(flat_single_crater_options(40_000.0, seed=2))
    d_m = float(t.large_craters.diameter_m[0])
    h = t.heights_m.astype(np.float64)
    r = distance_to_m(t, float(t.large_craters.lat_deg[0]), float(t.large_craters.lon_deg[0]))
    r /= 0.5 * d_m
    f = float(t.large_craters.relief_factor[0])
    floor = h[(r > 0.36) & (r < 0.42)]
    assert floor.max() - floor.min() < 2.0  # flat floor (the central peak's foot aside)
    depth_m = h[(r > 0.8) & (r < 1.3)].max() - floor.mean()
    # Shallower than a fresh simple crater (0.2 D) but still km deep.
    assert 0.05 * d_m < depth_m / f < 0.15 * d_m
    assert depth_m > 1_000.0
    assert h[r < 0.03].mean() > floor.mean() + 100.0  # central peak


def rim_radius_spread(t: ProceduralTerrain) -> float:
    """Max - min over 36 azimuth sectors of the rim-crest radius / nominal radius."""
    lat_c, lon_c = float(t.large_craters.lat_deg[0]), float(t.large_craters.lon_deg[0])
    lat, lon = pixel_centres_deg(t)
    az, _, dist = GEOD.inv(np.full_like(lon, lon_c), np.full_like(lat, lat_c), lon, lat)
    r = np.asarray(dist) / (0.5 * float(t.large_craters.diameter_m[0]))
    sector = np.floor((np.asarray(az) % 360.0) / 10.0).astype(int)
    h = t.heights_m.astype(np.float64)
    ring = (r > 0.7) & (r < 1.4)
    crest = []
    for k in range(36):
        m = ring & (sector == k)
        crest.append(r[m][np.argmax(h[m])])
    return float(np.ptp(crest))


def test_crater_rims_are_irregular_only_when_asked() -> None:
    round_crater = generate_lunar_terrain(flat_single_crater_options(5_000.0, seed=4))
    assert rim_radius_spread(round_crater) < 0.03
    o = flat_single_crater_options(5_000.0, seed=4, crater_rim_irregularity=0.05)
    assert rim_radius_spread(generate_lunar_terrain(o)) > 0.08


# --------------------------------------------------------------------------------------------
# GeoTIFF and cache
# --------------------------------------------------------------------------------------------


def iau_code_known_to_proj() -> bool:
    try:
        pyproj.CRS.from_user_input("IAU_2015:30100")
    except pyproj.exceptions.CRSError:
        return False
    return True


def test_crs_source_matches_this_proj_build() -> None:
    crs, source = moon_geographic_crs()
    if iau_code_known_to_proj():
        assert source == "IAU_2015:30100"
    else:
        assert source == "wkt-fallback"
    ell = pyproj.CRS.from_wkt(crs.to_wkt()).ellipsoid
    assert ell is not None
    assert ell.semi_major_metre == pytest.approx(R_MOON_M)
    assert ell.semi_minor_metre == pytest.approx(R_MOON_M)


def check_geotiff(path: Path, t: ProceduralTerrain, crs_source: str) -> None:
    with rasterio.open(path) as src:
        assert src.count == 1
        assert src.dtypes == ("float32",)
        assert src.nodata is not None
        assert math.isnan(src.nodata)
        assert src.profile["compress"].lower() == "deflate"
        assert src.profile["tiled"]
        heights = src.read(1)
        np.testing.assert_array_equal(heights, t.heights_m)
        crs = pyproj.CRS.from_wkt(src.crs.to_wkt())
        assert crs.is_geographic
        assert crs.ellipsoid is not None
        assert crs.ellipsoid.semi_major_metre == pytest.approx(R_MOON_M)
        assert crs.ellipsoid.semi_minor_metre == pytest.approx(R_MOON_M)
        # Pixel centre (0, 0) is (lon_west, lat_north); GDAL's corner is half a step out.
        x0, y0 = src.xy(0, 0)
        assert x0 == pytest.approx(t.lon_west_deg, abs=1e-12)
        assert y0 == pytest.approx(t.lat_north_deg, abs=1e-12)
        tr = src.transform
        assert tr.a == pytest.approx(t.lon_step_deg, rel=1e-12)
        assert tr.e == pytest.approx(-t.lat_step_deg, rel=1e-12)
        assert tr.b == 0.0
        assert tr.d == 0.0
        assert tr.c == pytest.approx(t.lon_west_deg - 0.5 * t.lon_step_deg, abs=1e-12)
        assert tr.f == pytest.approx(t.lat_north_deg + 0.5 * t.lat_step_deg, abs=1e-12)
        # The site centre maps back to the middle of the grid.
        row, col = src.index(t.options.center_lon_deg, t.options.center_lat_deg)
        n = t.shape[0]
        assert abs(row - (n - 1) / 2) <= 0.5
        assert abs(col - (n - 1) / 2) <= 0.5
        tags = src.tags()
        assert tags["GENERATOR"] == "horizon_nav.core.dem.procedural"
        assert tags["GENERATOR_VERSION"] == proc.GENERATOR_VERSION
        assert tags["PACKAGE_VERSION"]
        assert tags["CRS_SOURCE"] == crs_source
        assert ProceduralTerrainOptions(**json.loads(tags["OPTIONS"])) == t.options
        assert src.units == ("metre",)


def test_geotiff_round_trip(tmp_path: Path) -> None:
    t = generate_lunar_terrain(small_options(seed=5))
    path = tmp_path / "site.tif"
    source = t.write_geotiff(path)
    assert source == moon_geographic_crs()[1]
    check_geotiff(path, t, source)


def test_geotiff_wkt_fallback(tmp_path: Path, monkeypatch: pytest.MonkeyPatch) -> None:
    # A code no PROJ database has stands in for a build without the IAU authority.
    monkeypatch.setattr(proc, "MOON_CRS_AUTHORITY_CODE", "IAU_2015:999999")
    _, source = moon_geographic_crs()
    assert source == "wkt-fallback"
    t = generate_lunar_terrain(small_options(seed=5))
    path = tmp_path / "site.tif"
    assert t.write_geotiff(path) == "wkt-fallback"
    check_geotiff(path, t, "wkt-fallback")


def test_cache_writes_once_and_reuses(tmp_path: Path, monkeypatch: pytest.MonkeyPatch) -> None:
    o = small_options(seed=9)
    cache = tmp_path / "cache"
    path = cached_terrain_path(o, cache)
    assert path.is_file()
    assert path.parent == cache
    assert sorted(p.name for p in cache.iterdir()) == [path.name]  # no temp files left
    with rasterio.open(path) as src:
        np.testing.assert_array_equal(src.read(1), generate_lunar_terrain(o).heights_m)
    mtime = path.stat().st_mtime_ns

    def must_not_run(*_: object, **__: object) -> ProceduralTerrain:
        raise AssertionError("regenerated a cached terrain")

    monkeypatch.setattr(proc, "generate_lunar_terrain", must_not_run)
    again = cached_terrain_path(ProceduralTerrainOptions(**dataclasses.asdict(o)), cache)
    assert again == path
    assert path.stat().st_mtime_ns == mtime
    monkeypatch.undo()
    other = cached_terrain_path(dataclasses.replace(o, seed=10), cache)
    assert other != path
    assert other.is_file()


def test_interrupted_cache_write_leaves_no_file(
    tmp_path: Path, monkeypatch: pytest.MonkeyPatch
) -> None:
    o = small_options(seed=9)
    real_write = ProceduralTerrain.write_geotiff

    def write_then_die(self: ProceduralTerrain, path: str | os.PathLike[str]) -> str:
        real_write(self, path)
        with open(path, "r+b") as fh:
            fh.truncate(100)
        raise KeyboardInterrupt

    monkeypatch.setattr(ProceduralTerrain, "write_geotiff", write_then_die)
    with pytest.raises(KeyboardInterrupt):
        cached_terrain_path(o, tmp_path)
    assert list(tmp_path.iterdir()) == []
    monkeypatch.undo()
    path = cached_terrain_path(o, tmp_path)
    with rasterio.open(path) as src:
        assert src.read(1).shape == (200, 200)


def test_equal_options_hash_equal() -> None:
    a = ProceduralTerrainOptions(resolution_m=100, size_m=6_000)
    b = ProceduralTerrainOptions(resolution_m=100.0, size_m=6_000.0)
    assert a == b
    assert proc.terrain_cache_key(a) == proc.terrain_cache_key(b)
    assert proc.terrain_cache_key(a) != proc.terrain_cache_key(dataclasses.replace(a, seed=1))


# --------------------------------------------------------------------------------------------
# Validation
# --------------------------------------------------------------------------------------------


@pytest.mark.parametrize(
    ("overrides", "match"),
    [
        ({"seed": -1}, "seed"),
        ({"seed": 1.5}, "seed"),
        ({"seed": True}, "seed"),
        ({"resolution_m": 0.0}, "resolution_m"),
        ({"size_m": -5.0}, "size_m"),
        ({"size_m": 500.0}, "grid"),
        ({"resolution_m": 5.0}, "grid"),
        ({"center_lat_deg": 95.0}, "center_lat_deg"),
        ({"center_lat_deg": 79.5}, "latitude"),
        ({"center_lon_deg": 400.0}, "center_lon_deg"),
        ({"roughness_rms_m": float("nan")}, "finite"),
        ({"crater_min_diameter_m": 5_000.0, "crater_max_diameter_m": 1_000.0}, "exceed"),
        ({"crater_sfd_slope": 0.0}, "crater_sfd_slope"),
        ({"crater_density_per_km2": -0.1}, "crater_density_per_km2"),
        ({"crater_min_diameter_m": 1.0}, "craters"),
        ({"crater_depth_ratio": 0.8}, "crater_depth_ratio"),
        ({"crater_ejecta_extent_radii": 1.0}, "crater_ejecta_extent_radii"),
        ({"roughness_hurst": 1.5}, "roughness_hurst"),
        ({"mare_fraction": 1.0}, "mare_fraction"),
        ({"n_massifs": -1}, "n_massifs"),
        ({"n_large_craters": 2.0}, "n_large_craters"),
        ({"large_feature_min_distance_m": 9.0, "large_feature_max_distance_m": 1.0}, "max"),
        ({"massif_max_aspect": 0.5}, "massif_max_aspect"),
    ],
)
def test_invalid_options_raise(overrides: dict[str, Any], match: str) -> None:
    with pytest.raises(ValueError, match=match):
        ProceduralTerrainOptions(**overrides)
