"""DEM loading: every file kind in ../shared/data, independent checks, every bad input."""

from __future__ import annotations

import math
from pathlib import Path

import numpy as np
import pyproj
import pytest
import rasterio
from rasterio.transform import from_origin

from horizon_nav.core.bodies import EARTH, MOON
from horizon_nav.core.dem import (
    DemCorrupt,
    DemError,
    DemFileNotFound,
    DemOutsideCoverage,
    DemUnits,
    DemUnknownCrs,
    Terrain,
    load_site_terrain,
    open_dem,
)
from horizon_nav.core.raytrace import terrain_heights


def test_gld100_metadata_and_window(gld100_path: Path) -> None:
    with open_dem(gld100_path) as src:
        assert src.body is MOON
        assert src.pixel_size_m == pytest.approx(118.45, abs=0.01)
        layer = src.read_window(25.5, 30.5, 20_000.0)
        # Only the window is read: about 2 x 20 km / 118 m per side, not the 3072^2 file.
        assert 300 < layer.shape[0] < 400 and layer.mapping.kind == "affine"


def test_gld100_block_means_agree_with_ldem4(gld100_path: Path, ldem4_path: Path) -> None:
    """Independent products: GLD100 (WAC stereo) vs LOLA LDEM_4, 1-degree block means."""
    fine = open_dem(gld100_path).read_all()
    coarse = open_dem(ldem4_path)
    lat_c = np.arange(18.5, 30.0, 1.0)
    lon_c = np.arange(24.5, 36.0, 1.0)
    diffs = []
    for la in lat_c:
        for lo in lon_c:
            g_lat, g_lon = np.meshgrid(
                la + np.linspace(-0.45, 0.45, 40), lo + np.linspace(-0.45, 0.45, 40), indexing="ij"
            )
            g = fine.sample(np.radians(g_lat), np.radians(g_lon))
            c_layer = coarse.read_window(la, lo, 35_000.0)
            c = c_layer.sample(np.radians(g_lat), np.radians(g_lon))
            diffs.append((np.nanmean(g), np.nanmean(c)))
    d = np.array(diffs)
    assert np.corrcoef(d[:, 0], d[:, 1])[0, 1] > 0.99
    assert abs(np.mean(d[:, 0] - d[:, 1])) < 30.0  # README: 7 m on average
    assert np.median(np.abs(d[:, 0] - d[:, 1])) < 60.0


@pytest.mark.parametrize(
    ("fixture", "lat", "lon", "kind"),
    [
        ("gld100_path", 25.5, 30.5, "affine"),
        ("kepler_path", 8.12, -38.01, "lut"),
        ("tujunga_path", 34.3, -118.1, "lut"),
        ("jacksboro_path", 36.6, -84.2, "affine"),
        ("ldem4_path", 25.5, 30.5, "affine"),
    ],
)
def test_mapping_round_trips_through_the_crs(
    fixture: str, lat: float, lon: float, kind: str, request: pytest.FixtureRequest
) -> None:
    """The fast mapping agrees with pyproj + the geotransform to 0.01 px over the window."""
    src = open_dem(request.getfixturevalue(fixture))
    layer = src.read_window(lat, lon, 15_000.0)
    assert layer.mapping.kind == kind
    rng = np.random.default_rng(7)
    la = np.radians(lat + rng.uniform(-0.08, 0.08, 300))
    lo = np.radians(lon + rng.uniform(-0.08, 0.08, 300))
    col, row = layer.mapping.to_pixel(la, lo)
    col_f, row_f = src.forward(la, lo)
    ok = np.isfinite(col) & (col > 0) & (col < layer.shape[1] - 1) & (row > 0)
    assert ok.sum() > 100
    # Full-grid pixel minus the window offset: compare differences only.
    off_c = np.median(col_f[ok] - col[ok])
    off_r = np.median(row_f[ok] - row[ok])
    assert float(off_c) == pytest.approx(round(off_c), abs=0.01)
    assert float(off_r) == pytest.approx(round(off_r), abs=0.01)
    assert np.max(np.abs(col_f[ok] - col[ok] - off_c)) < 0.01
    assert np.max(np.abs(row_f[ok] - row[ok] - off_r)) < 0.01
    # And back: pixel centres to lat/lon to pixel.
    lat2, _lon2 = src.pixel_to_geo(col_f[ok], row_f[ok])
    assert np.allclose(lat2, la[ok], atol=1e-10)


def test_tujunga_heights_match_rasterio_sample(tujunga_path: Path) -> None:
    # the file's own numbers (EGM96 heights taken as they are; test_dem_geoid converts them)
    src = open_dem(tujunga_path, vertical_datum="ellipsoid")
    assert src.body is EARTH
    layer = src.read_window(34.3, -118.1, 10_000.0)
    with rasterio.open(tujunga_path) as ds:
        t = pyproj.Transformer.from_crs("EPSG:4326", ds.crs.to_wkt(), always_xy=True)
        lat = np.array([34.3, 34.31, 34.29])
        lon = np.array([-118.1, -118.09, -118.12])
        x, y = t.transform(lon, lat)
        # Nearest pixel centres: bilinear there equals the pixel value.
        rows, cols = rasterio.transform.rowcol(ds.transform, x, y)
        xc, yc = rasterio.transform.xy(ds.transform, rows, cols)
        lon_c, lat_c = pyproj.Transformer.from_crs(
            ds.crs.to_wkt(), "EPSG:4326", always_xy=True
        ).transform(xc, yc)
        want = np.array([ds.read(1)[r, c] for r, c in zip(rows, cols, strict=True)], float)
    got = layer.sample(np.radians(lat_c), np.radians(lon_c))
    assert np.allclose(got, want, atol=1e-3)


def test_kepler_applies_lola_scale(kepler_path: Path) -> None:
    layer = open_dem(kepler_path).read_all()
    # Real Kepler: floor about -3 km below the 1737.4 km sphere, not -6 km (unscaled DN).
    assert -3300 < np.nanmin(layer.heights_m) < -2800


def test_ldem4_radii_become_heights_and_longitude_wraps(ldem4_path: Path) -> None:
    src = open_dem(ldem4_path)
    assert src.wraps_longitude
    layer = src.read_window(10.0, 179.9, 200_000.0)  # straddles the 180 E seam
    lat = np.radians([10.0, 10.0])
    h = layer.sample(lat, np.radians([179.95, -179.95]))
    assert np.isfinite(h).all() and np.all(np.abs(h) < 12_000)
    with rasterio.open(src.path) as ds:
        raw = ds.read(1, window=((320, 321), (0, 1)))  # 0..0.25 E at 9.75..10 N
    assert float(raw[0, 0]) * 0.5 + 1737400.0 - MOON.equatorial_radius_m == pytest.approx(
        float(
            open_dem(ldem4_path)
            .read_window(9.875, 0.125, 10_000)
            .sample(np.radians([9.875]), np.radians([0.125]))[0]
        ),
        abs=0.1,
    )  # label rounds the pixel size


def test_polar_window_holds_every_longitude(ldem4_path: Path) -> None:
    layer = open_dem(ldem4_path).read_window(89.5, 10.0, 150_000.0)
    assert layer.shape[1] == 1440


def test_stack_falls_back_to_the_coarse_dem(gld100_path: Path, ldem4_path: Path) -> None:
    terrain = load_site_terrain(
        [gld100_path, ldem4_path], lat_deg=29.5, lon_deg=30.0, radius_m=150_000.0
    )
    assert len(terrain.layers) == 2
    lat = np.radians([29.5, 31.0])  # inside GLD100, then north of its 30 N edge
    h, cov = terrain_heights(terrain, lat, np.radians([30.0, 30.0]))
    assert cov.all() and np.isfinite(h).all()
    h_fine = terrain.layers[0].sample(lat[:1], np.radians([30.0]))
    assert h[0] == pytest.approx(float(h_fine[0]))
    h_coarse = terrain.layers[1].sample(lat[1:], np.radians([30.0]))
    assert h[1] == pytest.approx(float(h_coarse[0]))


def test_nodata_holes_are_not_heights(tmp_path: Path) -> None:
    z = np.full((50, 60), 100, dtype=np.int16)
    z[20:30, 20:30] = -32768
    path = _write_tif(
        tmp_path / "holes.tif",
        z,
        crs="IAU_2015:30100",
        nodata=-32768,
        transform=from_origin(30.0, 25.0, 0.01, 0.01),
    )
    layer = open_dem(path).read_all()
    assert np.isnan(layer.heights_m[25, 25]) and layer.heights_m[5, 5] == 100
    h = layer.sample(np.radians([25.0 - 0.255]), np.radians([30.255]))
    assert np.isnan(h[0])  # bilinear next to a hole is no height, not a blend with -32768
    # Behind a coarse layer the hole is filled from it.
    coarse = _write_tif(
        tmp_path / "coarse.tif",
        np.full((10, 10), 7, np.int16),
        crs="IAU_2015:30100",
        transform=from_origin(29.9, 25.1, 0.1, 0.1),
    )
    t = Terrain.of(layer, open_dem(coarse).read_all())
    hh, _ = terrain_heights(t, np.radians([25.0 - 0.255]), np.radians([30.255]))
    assert hh[0] == pytest.approx(7.0)


# -- bad inputs ------------------------------------------------------------------------------


def _write_tif(
    path: Path,
    z: np.ndarray,
    *,
    crs: str | None,
    transform: object = None,
    nodata: float | None = None,
    units: str | None = None,
    count: int = 1,
) -> Path:
    transform = transform or from_origin(30.0, 25.0, 0.01, 0.01)
    with rasterio.open(
        path,
        "w",
        driver="GTiff",
        width=z.shape[1],
        height=z.shape[0],
        count=count,
        dtype=z.dtype,
        crs=crs,
        transform=transform,
        nodata=nodata,
    ) as ds:
        for b in range(1, count + 1):
            ds.write(z, b)
        if units:
            ds.set_band_unit(1, units)
    return path


def test_missing_file() -> None:
    with pytest.raises(DemFileNotFound, match="does not exist"):
        open_dem("/nonexistent/dem.tif")


def test_truncated_file(gld100_path: Path, tmp_path: Path) -> None:
    data = gld100_path.read_bytes()
    bad = tmp_path / "truncated.tif"
    bad.write_bytes(data[: len(data) // 3])
    with pytest.raises(DemCorrupt, match=r"truncated or corrupt|not a readable"):
        open_dem(bad).read_window(25.5, 30.5, 150_000.0)


def test_garbage_file(tmp_path: Path) -> None:
    bad = tmp_path / "garbage.tif"
    bad.write_bytes(b"this is not a tiff" * 100)
    with pytest.raises(DemCorrupt, match="not a readable DEM"):
        open_dem(bad)


def test_no_crs(tmp_path: Path) -> None:
    p = _write_tif(tmp_path / "nocrs.tif", np.zeros((10, 10), np.int16), crs=None)
    with pytest.raises(DemUnknownCrs, match="no CRS"):
        open_dem(p)


def test_unknown_body(tmp_path: Path) -> None:
    mars = "+proj=longlat +R=3396190 +no_defs"
    p = _write_tif(tmp_path / "mars.tif", np.zeros((10, 10), np.int16), crs=mars)
    with pytest.raises(DemUnknownCrs, match="neither the Moon nor the Earth"):
        open_dem(p)


def test_feet_map_units(tmp_path: Path) -> None:
    p = _write_tif(
        tmp_path / "ft.tif",
        np.zeros((10, 10), np.int16),
        crs="EPSG:2229",
        transform=from_origin(6.4e6, 1.9e6, 100.0, 100.0),
    )
    with pytest.raises(DemUnits, match="not metres"):
        open_dem(p)


def test_feet_heights(tmp_path: Path) -> None:
    p = _write_tif(tmp_path / "hft.tif", np.zeros((10, 10), np.int16), crs="EPSG:4326", units="ft")
    with pytest.raises(DemUnits, match="heights are in 'ft'"):
        open_dem(p)


def test_impossible_heights_mean_wrong_scale(tmp_path: Path) -> None:
    p = _write_tif(
        tmp_path / "cm.tif", np.full((10, 10), 30000, np.int16) * 1, crs="IAU_2015:30100"
    )
    with pytest.raises(DemUnits, match="beyond any real terrain"):
        open_dem(p).read_all()


def test_multiband_is_refused(tmp_path: Path) -> None:
    p = _write_tif(tmp_path / "rgb.tif", np.zeros((10, 10), np.uint8), crs="EPSG:4326", count=3)
    with pytest.raises(DemCorrupt, match="exactly one"):
        open_dem(p)


def test_all_nodata_window(tmp_path: Path) -> None:
    p = _write_tif(
        tmp_path / "empty.tif",
        np.full((10, 10), -9999, np.int16),
        crs="IAU_2015:30100",
        nodata=-9999,
    )
    with pytest.raises(DemCorrupt, match="entirely nodata"):
        open_dem(p).read_all()


def test_site_outside_coverage(gld100_path: Path) -> None:
    with pytest.raises(DemOutsideCoverage, match=r"outside .*covers 18\.0000\.\.30\.0000"):
        open_dem(gld100_path).read_window(40.0, 30.5, 10_000.0)


def test_pds_image_without_label(ldem4_path: Path, tmp_path: Path) -> None:
    img = tmp_path / "LDEM_4.IMG"
    img.write_bytes(ldem4_path.read_bytes()[:4096])
    with pytest.raises(DemCorrupt, match=r"\.LBL"):
        open_dem(img)


def test_pds_label_without_image(ldem4_path: Path, tmp_path: Path) -> None:
    lbl = tmp_path / "LDEM_4.LBL"
    lbl.write_bytes(ldem4_path.with_suffix(".LBL").read_bytes())
    with pytest.raises(DemError):
        open_dem(lbl).read_window(0.0, 0.0, 10_000.0)


def test_bad_npz(tmp_path: Path) -> None:
    p = tmp_path / "bad.npz"
    np.savez(p, something=np.zeros(3))
    with pytest.raises(DemCorrupt, match="elevation"):
        open_dem(p)


def test_invalid_site_arguments(gld100_path: Path) -> None:
    with pytest.raises(ValueError, match="invalid site"):
        open_dem(gld100_path).read_window(math.nan, 30.0, 1000.0)


def test_window_too_large_for_memory(ldem4_path: Path, monkeypatch: pytest.MonkeyPatch) -> None:
    import horizon_nav.core.dem.io as dem_io

    monkeypatch.setattr(dem_io, "MAX_WINDOW_PIXELS", 100)
    with pytest.raises(DemError, match="smaller radius"):
        open_dem(ldem4_path).read_window(0.0, 0.0, 500_000.0)
