"""DEM vertical datums: geoid heights converted to ellipsoidal heights by PROJ's geoid grids,
checked against PROJ's own command line (cs2cs), on the real SRTM file and on synthetic
GeoTIFFs that carry a compound or a 3-D CRS; missing grids and contradictions are errors."""

from __future__ import annotations

import logging
import os
import shutil
import subprocess
from pathlib import Path

import numpy as np
import pyproj
import pytest
import rasterio
from rasterio.transform import from_origin

from horizon_nav.core.dem import (
    DemError,
    DemGeoidGridMissing,
    DemSource,
    DemVerticalDatum,
    load_site_terrain,
    open_dem,
)
from horizon_nav.core.dem import geoid as geoid_mod
from horizon_nav.core.dem.geoid import find_geoid_grid, geoid_undulation

# PROJ's command line reports this many decimals; the loader's node interpolation is ~4 mm.
CS2CS_TOLERANCE_M = 0.01


@pytest.fixture(scope="module")
def egm96_grid() -> Path:
    try:
        return find_geoid_grid("egm96")
    except DemGeoidGridMissing as exc:
        if os.environ.get("CI"):
            pytest.fail(f"{exc} (make tools installs it)")
        pytest.skip(str(exc))


def cs2cs_undulation(lat_deg: np.ndarray, lon_deg: np.ndarray, grid: Path) -> np.ndarray:
    """EGM96 undulation at lat/lon by PROJ's cs2cs (EGM96 height 0 -> WGS84 ellipsoidal
    height), the EPSG operation PROJ chooses itself; skips when cs2cs is not installed."""
    exe = shutil.which("cs2cs")
    if exe is None:
        pytest.skip("cs2cs is not on PATH (Debian proj-bin; make tools installs it): "
                    "the comparison with PROJ's command line is skipped")  # fmt: skip
    dirs = [d for d in os.environ.get("PROJ_DATA", "").split(os.pathsep) if d]
    dirs += ["/usr/share/proj", str(grid.parent)]  # Debian's proj.db first, then the grid
    env = {**os.environ, "PROJ_NETWORK": "OFF", "PROJ_DATA": os.pathsep.join(dirs)}
    text = "".join(f"{la:.10f} {lo:.10f} 0\n" for la, lo in zip(lat_deg, lon_deg, strict=True))
    run = subprocess.run([exe, "-f", "%.6f", "EPSG:4326+5773", "EPSG:4979"], input=text,
                         capture_output=True, text=True, check=True, env=env)  # fmt: skip
    z = np.array([float(line.split()[2]) for line in run.stdout.splitlines()])
    assert np.all(np.abs(z) > 0.01), f"cs2cs gave 0: it did not find the grid ({run.stderr})"
    return z


def _write_tif(path: Path, crs: str, heights: np.ndarray, west: float, north: float,
               step: float) -> Path:  # fmt: skip
    with rasterio.open(path, "w", driver="GTiff", width=heights.shape[1],
                       height=heights.shape[0], count=1, dtype="float32",
                       crs=rasterio.crs.CRS.from_wkt(pyproj.CRS(crs).to_wkt()),
                       transform=from_origin(west, north, step, step)) as ds:  # fmt: skip
        ds.write(heights.astype(np.float32), 1)
    return path


def _ramp(rows: int = 40, cols: int = 50) -> np.ndarray:
    r, c = np.mgrid[0:rows, 0:cols]
    return 800.0 + 3.0 * r + 2.0 * c


def _pixel_geo(src: DemSource, rows: np.ndarray, cols: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    lat, lon = src.pixel_to_geo(cols.astype(float), rows.astype(float))
    return np.degrees(lat), np.degrees(lon)


def test_undulation_matches_cs2cs_around_the_world(egm96_grid: Path) -> None:
    lat = np.array([34.3, 0.0, 45.5, -33.9, 27.99, 64.1, -77.8, 10.0])
    lon = np.array([-118.2, 0.0, 7.2, 18.4, 86.93, -21.9, 166.7, 179.99])
    n = geoid_undulation(egm96_grid, lat, lon)
    assert -36.0 < n[0] < -31.0  # Big Tujunga: about -33.5 m (SRTM's zero is below the WGS84)
    assert np.max(np.abs(n - cs2cs_undulation(lat, lon, egm96_grid))) < CS2CS_TOLERANCE_M


def test_srtm_tujunga_is_taken_as_egm96_and_converted(
    tujunga_path: Path, egm96_grid: Path, caplog: pytest.LogCaptureFixture
) -> None:
    with caplog.at_level(logging.INFO, logger="horizon_nav.core.dem"):
        src = open_dem(tujunga_path)  # EPSG:32611, no vertical CRS: "auto" says EGM96
        layer = src.read_all()
    raw = open_dem(tujunga_path, vertical_datum="ellipsoid").read_all()
    assert src.vertical.datum == "egm96" and layer.vertical_datum == "egm96"
    assert "auto" in layer.vertical_datum_source and "EGM96" in layer.vertical_datum_source
    assert "EGM96 heights -> ellipsoidal" in caplog.text
    assert raw.vertical_datum == "ellipsoid" and raw.geoid_undulation_m is None
    rows = np.array([0, 0, 321, 642, 642, 100, 500])
    cols = np.array([0, 1196, 600, 0, 1196, 900, 250])
    ok = np.isfinite(raw.heights_m[rows, cols])
    lat, lon = _pixel_geo(src, rows[ok], cols[ok])
    want = cs2cs_undulation(lat, lon, egm96_grid)
    got = (layer.heights_m - raw.heights_m)[rows[ok], cols[ok]].astype(np.float64)
    assert np.max(np.abs(got - want)) < CS2CS_TOLERANCE_M
    lo, hi = layer.geoid_undulation_m  # type: ignore[misc]
    assert -35.0 < lo < hi < -32.0 and lo <= want.min() + 0.01 and want.max() - 0.01 <= hi
    # and through load_site_terrain, which the pipeline uses
    t = load_site_terrain([tujunga_path], lat_deg=34.3, lon_deg=-118.2, radius_m=5000.0)
    (entry,) = t.vertical_datums
    assert entry["vertical_datum"] == "egm96" and entry["geoid_undulation_m"] is not None


def test_compound_crs_egm96_height_is_read_from_the_file(tmp_path: Path, egm96_grid: Path) -> None:
    h = _ramp()
    path = _write_tif(tmp_path / "c.tif", "EPSG:32611+5773", h, 385_000.0, 3_800_000.0, 30.0)
    src = open_dem(path, vertical_datum="egm96")  # agreeing with the file is fine
    layer = src.read_all()
    assert layer.vertical_datum == "egm96" and "EPSG:5773" in layer.vertical_datum_source
    assert src.crs.is_projected and src.crs.to_epsg() == 32611  # the horizontal part
    rows, cols = np.array([0, 39, 20]), np.array([0, 49, 25])
    lat, lon = _pixel_geo(src, rows, cols)
    want = h[rows, cols] + cs2cs_undulation(lat, lon, egm96_grid)
    assert np.max(np.abs(layer.heights_m[rows, cols] - want)) < CS2CS_TOLERANCE_M
    for contradicting in ("egm2008", "ellipsoid"):
        with pytest.raises(DemVerticalDatum, match="contradicts"):
            open_dem(path, vertical_datum=contradicting)  # type: ignore[arg-type]


def test_ellipsoidal_crs_4979_is_left_as_it_is(tmp_path: Path) -> None:
    h = _ramp()
    path = _write_tif(tmp_path / "e.tif", "EPSG:4979", h, -118.3, 34.35, 0.0003)
    layer = open_dem(path).read_all()
    assert layer.vertical_datum == "ellipsoid" and "ellipsoidal" in layer.vertical_datum_source
    assert layer.geoid_undulation_m is None
    np.testing.assert_array_equal(layer.heights_m, h.astype(np.float32))
    with pytest.raises(DemVerticalDatum, match="contradicts"):
        open_dem(path, vertical_datum="egm96")


def test_explicit_option_on_a_file_without_vertical_crs(tmp_path: Path, egm96_grid: Path) -> None:
    h = _ramp()
    path = _write_tif(tmp_path / "p.tif", "EPSG:4326", h, -118.3, 34.35, 0.0003)
    plain = open_dem(path, vertical_datum="ellipsoid").read_all()
    np.testing.assert_array_equal(plain.heights_m, h.astype(np.float32))
    assert "option" in plain.vertical_datum_source
    converted = open_dem(path, vertical_datum="egm96").read_all()
    n = geoid_undulation(egm96_grid, np.array([34.35]), np.array([-118.3]))
    assert converted.heights_m[0, 0] - h[0, 0] == pytest.approx(n[0], abs=0.01)
    with pytest.raises(ValueError, match="vertical_datum must be one of"):
        open_dem(path, vertical_datum="navd88")  # type: ignore[arg-type]


def test_a_vertical_crs_it_cannot_convert_needs_the_option(
    tmp_path: Path, egm96_grid: Path
) -> None:
    # NAVD88 height: a vertical CRS the loader does not convert
    path = _write_tif(tmp_path / "n.tif", "EPSG:32611+5703", _ramp(), 385_000.0, 3_800_000.0,
                      30.0)  # fmt: skip
    with pytest.raises(DemVerticalDatum, match=r"NAVD88.*vertical_datum="):
        open_dem(path)
    layer = open_dem(path, vertical_datum="egm96").read_all()  # the user says what it is
    assert layer.vertical_datum == "egm96" and "overriding" in layer.vertical_datum_source


def test_missing_grid_is_a_clear_error(
    tmp_path: Path, tujunga_path: Path, monkeypatch: pytest.MonkeyPatch
) -> None:
    monkeypatch.setattr(geoid_mod, "proj_grid_dirs", lambda: [tmp_path])  # an empty data dir
    with pytest.raises(DemGeoidGridMissing) as info:
        open_dem(tujunga_path)  # "auto" on a DEM without vertical info still needs the grid
    msg = str(info.value)
    assert isinstance(info.value, DemError)
    assert "egm96_15" in msg and "apt install proj-data" in msg
    assert "vertical_datum='ellipsoid'" in msg and str(tmp_path) in msg
    with pytest.raises(DemGeoidGridMissing, match="EGM2008"):
        find_geoid_grid("egm2008", [tmp_path])
    assert open_dem(tujunga_path, vertical_datum="ellipsoid").read_all().vertical_datum == (
        "ellipsoid"
    )
    with pytest.raises(DemGeoidGridMissing, match="cannot use the geoid grid"):
        geoid_undulation(tmp_path / "bogus_geoid.gtx", np.array([34.3]), np.array([-118.2]))


def test_grid_is_found_in_proj_data_first(
    tmp_path: Path, egm96_grid: Path, monkeypatch: pytest.MonkeyPatch
) -> None:
    (tmp_path / egm96_grid.name).symlink_to(egm96_grid)
    monkeypatch.setenv("PROJ_DATA", str(tmp_path))
    assert find_geoid_grid("egm96") == tmp_path / egm96_grid.name


def test_moon_dems_are_unchanged(gld100_path: Path, monkeypatch: pytest.MonkeyPatch,
                                 tmp_path: Path) -> None:  # fmt: skip
    monkeypatch.setattr(geoid_mod, "proj_grid_dirs", lambda: [tmp_path])  # no grid needed
    layer = open_dem(gld100_path).read_all()
    assert layer.vertical_datum == "ellipsoid" and layer.geoid_undulation_m is None
    assert "Moon" in layer.vertical_datum_source
    with rasterio.open(gld100_path) as ds:  # the file's own numbers (metres, scale 1, offset 0)
        raw = ds.read(1)
        want = np.where(raw == ds.nodata, np.nan, raw.astype(np.float32))
    np.testing.assert_array_equal(layer.heights_m, want)
    with pytest.raises(DemVerticalDatum, match="Moon"):
        open_dem(gld100_path, vertical_datum="egm96")
