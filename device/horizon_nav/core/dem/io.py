"""Open DEM files of any projection and read windows of them into :class:`DemLayer`.

Everything GDAL reads goes through rasterio (GeoTIFF in any CRS pyproj knows, PDS3 IMG+LBL,
ISIS cubes, ...). matplotlib's ``jacksboro_fault_dem.npz`` is wrapped into an in-memory GeoTIFF
so it takes the same path. Only the window around a site is read, so global products larger
than memory work.

Heights come out above the body's ellipsoid (sphere on the Moon): Earth DEMs above a geoid
(SRTM: EGM96, Copernicus GLO: EGM2008) are converted with PROJ's geoid grids when read. The
datum is the file's vertical CRS when it has one, else the ``vertical_datum`` option of
:func:`open_dem` (default ``"auto"``: an Earth DEM without one is EGM96, the SRTM convention);
see :mod:`horizon_nav.core.dem.geoid`. Each layer records the datum, why, and the undulation
range applied.
"""

from __future__ import annotations

import logging
import math
from collections.abc import Iterator
from contextlib import contextmanager
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import numpy as np
import pyproj
import rasterio
import rasterio.errors
from numpy.typing import NDArray
from rasterio.io import MemoryFile
from rasterio.windows import Window

from horizon_nav.core.bodies import EARTH, MOON, Body
from horizon_nav.core.dem.errors import (
    DemCorrupt,
    DemError,
    DemFileNotFound,
    DemOutsideCoverage,
    DemUnits,
    DemUnknownCrs,
)
from horizon_nav.core.dem.geoid import (
    VerticalDatum,
    find_geoid_grid,
    resolve_vertical_datum,
    undulation_on_window,
)
from horizon_nav.core.dem.layer import DemLayer
from horizon_nav.core.dem.mapping import GridMapping, build_lut, fit_affine

log = logging.getLogger(__name__)

F64 = NDArray[np.float64]

_METRE_NAMES = {"metre", "meter", "metres", "meters", "m"}
_MAX_ABS_HEIGHT_M = 25_000.0  # Moon: -9.1..+10.8 km; Earth: -11..+8.8 km
MAX_WINDOW_PIXELS = 400_000_000  # 1.6 GB of float32; beyond this ask for a smaller radius


def _body_from_crs(crs: pyproj.CRS, path: Path) -> tuple[Body, float]:
    """The body a CRS lives on, and the reference radius offset (CRS sphere - body sphere)."""
    ell = crs.ellipsoid
    if ell is None:
        raise DemUnknownCrs(f"{path}: the CRS has no ellipsoid; re-save the DEM with a full CRS")
    a = float(ell.semi_major_metre)
    inv_f = float(ell.inverse_flattening)
    if abs(a - MOON.equatorial_radius_m) < 20_000.0 and (inv_f == 0.0 or inv_f > 1e6):
        return MOON, a - MOON.equatorial_radius_m
    if abs(a - EARTH.equatorial_radius_m) < 1_000.0 and abs(inv_f - 298.257) < 0.1:
        return EARTH, 0.0
    raise DemUnknownCrs(
        f"{path}: the CRS ellipsoid (a = {a:.0f} m, 1/f = {inv_f:g}) is neither the Moon nor "
        "the Earth; only lunar spheres and WGS84/GRS80 are supported"
    )


def _check_units(crs: pyproj.CRS, band_unit: str | None, path: Path) -> None:
    if crs.is_projected:
        unit = crs.axis_info[0].unit_name.lower() if crs.axis_info else ""
        if unit not in _METRE_NAMES:
            raise DemUnits(
                f"{path}: map coordinates are in {unit!r}, not metres; reproject the DEM "
                "(e.g. gdalwarp -t_srs with a metre-based CRS)"
            )
    if band_unit and band_unit.strip().lower() not in _METRE_NAMES:
        raise DemUnits(
            f"{path}: heights are in {band_unit!r}, not metres; convert them (gdal_calc.py) or set "
            "the band's unit and scale so that scale * DN is metres"
        )


@dataclass(frozen=True)
class Coverage:
    """Lat/lon box a DEM covers (degrees; lon_east may exceed 180 across the antimeridian)."""

    lat_south_deg: float
    lat_north_deg: float
    lon_west_deg: float
    lon_east_deg: float

    def describe(self) -> str:
        return (
            f"{self.lat_south_deg:.4f}..{self.lat_north_deg:.4f} deg lat, "
            f"{self.lon_west_deg:.4f}..{self.lon_east_deg:.4f} deg lon"
        )


class DemSource:
    """An opened DEM. Nothing but metadata is read until :meth:`read_window`."""

    def __init__(
        self,
        path: Path,
        dataset: Any,
        *,
        name: str | None = None,
        vertical_datum: VerticalDatum = "auto",
    ) -> None:
        self.path = path
        self._ds = dataset
        self.name = name or path.name
        if dataset.count != 1:
            raise DemCorrupt(f"{path}: {dataset.count} bands; a DEM must have exactly one")
        if dataset.crs is None:
            raise DemUnknownCrs(
                f"{path}: no CRS in the file; add one (gdal_edit.py -a_srs) and try again"
            )
        try:
            full_crs = pyproj.CRS.from_wkt(dataset.crs.to_wkt())
            self.crs = full_crs.to_2d()  # the horizontal part of a compound or 3-D CRS
        except pyproj.exceptions.CRSError as exc:
            raise DemUnknownCrs(f"{path}: PROJ cannot read the CRS: {exc}") from exc
        self.body, self.radius_offset_m = _body_from_crs(self.crs, path)
        _check_units(self.crs, dataset.units[0] if dataset.units else None, path)
        self.vertical = resolve_vertical_datum(
            full_crs, earth=self.body is EARTH, option=vertical_datum, name=self.name
        )
        # looked up now, so a missing grid fails at open, not at the first read
        self.geoid_grid: Path | None = None
        if self.vertical.geoid is not None:
            self.geoid_grid = find_geoid_grid(self.vertical.datum)
        self.width: int = int(dataset.width)
        self.height: int = int(dataset.height)
        self.transform = dataset.transform
        if self.transform.b != 0 or self.transform.d != 0:
            raise DemUnknownCrs(f"{path}: rotated geotransforms are not supported; gdalwarp it")
        self.scale = float(dataset.scales[0] or 1.0)
        self.offset = float(dataset.offsets[0] or 0.0)
        self.nodata = dataset.nodata
        geog = self.crs.geodetic_crs if self.body is MOON else pyproj.CRS.from_epsg(4326)
        if geog is None:
            raise DemUnknownCrs(f"{path}: the CRS has no geodetic base CRS")
        self._to_map = pyproj.Transformer.from_crs(geog, self.crs, always_xy=True)
        self._to_geo = pyproj.Transformer.from_crs(self.crs, geog, always_xy=True)
        if self.crs.is_geographic:
            self.pixel_size_m = math.radians(abs(self.transform.a)) * self.body.mean_radius_m
        else:
            self.pixel_size_m = float(abs(self.transform.a))
        self.coverage = self._coverage()
        self._global_mapping: GridMapping | None = None
        self._affine_checked = False

    # -- geometry -----------------------------------------------------------------------------

    def forward(self, lat_rad: F64, lon_rad: F64) -> tuple[F64, F64]:
        """(lat, lon) radians -> full-grid pixel-centre (col, row); NaN where undefined."""
        with np.errstate(all="ignore"):
            x, y = self._to_map.transform(np.degrees(lon_rad), np.degrees(lat_rad), errcheck=False)
        x = np.asarray(x, dtype=np.float64)
        y = np.asarray(y, dtype=np.float64)
        t = self.transform
        col = (x - t.c) / t.a - 0.5
        row = (y - t.f) / t.e - 0.5
        bad = ~(np.isfinite(col) & np.isfinite(row)) | (np.abs(col) > 1e12)
        col[bad] = np.nan
        row[bad] = np.nan
        return col, row

    def pixel_to_geo(self, col: F64, row: F64) -> tuple[F64, F64]:
        """Full-grid pixel-centre (col, row) -> (lat, lon) radians."""
        t = self.transform
        x = t.c + (np.asarray(col) + 0.5) * t.a
        y = t.f + (np.asarray(row) + 0.5) * t.e
        with np.errstate(all="ignore"):
            lon, lat = self._to_geo.transform(x, y, errcheck=False)
        return np.radians(np.asarray(lat, dtype=np.float64)), np.radians(
            np.asarray(lon, dtype=np.float64)
        )

    def _edge_pixels(
        self, c0: float, r0: float, c1: float, r1: float, n: int = 64
    ) -> tuple[F64, F64]:
        s = np.linspace(0.0, 1.0, n)
        cols = np.concatenate(
            [c0 + (c1 - c0) * s, np.full(n, c1), c1 - (c1 - c0) * s, np.full(n, c0)]
        )
        rows = np.concatenate(
            [np.full(n, r0), r0 + (r1 - r0) * s, np.full(n, r1), r1 - (r1 - r0) * s]
        )
        return cols, rows

    def _coverage(self) -> Coverage:
        cols, rows = self._edge_pixels(-0.5, -0.5, self.width - 0.5, self.height - 0.5)
        lat, lon = self.pixel_to_geo(cols, rows)
        ok = np.isfinite(lat) & np.isfinite(lon)
        if not ok.any():
            raise DemUnknownCrs(f"{self.path}: no pixel of the DEM maps to a latitude/longitude")
        lat_d, lon_d = np.degrees(lat[ok]), np.degrees(lon[ok])
        lon_u = np.degrees(np.unwrap(np.radians(lon_d)))
        span = float(lon_u.max() - lon_u.min())
        if span >= 359.0:
            return Coverage(float(lat_d.min()), float(lat_d.max()), -180.0, 180.0)
        # Orthographic / polar grids can contain a pole that no edge pixel reaches.
        return Coverage(
            float(lat_d.min()), float(lat_d.max()), float(lon_u.min()), float(lon_u.max())
        )

    @property
    def global_mapping(self) -> GridMapping | None:
        """The full-grid mapping if the grid is affine in lon/lat, else None (LUT per window)."""
        if not self._affine_checked:
            cov = self.coverage
            lat_c, lon_c = self.pixel_to_geo(
                np.array([self.width / 2.0]), np.array([self.height / 2.0])
            )
            self._global_mapping = fit_affine(
                self.forward,
                lat_bounds_rad=(math.radians(cov.lat_south_deg), math.radians(cov.lat_north_deg)),
                lon_bounds_rad=(math.radians(cov.lon_west_deg), math.radians(cov.lon_east_deg)),
                width_px=self.width,
                center_rad=(float(lat_c[0]), float(lon_c[0])),
            )
            self._affine_checked = True
        return self._global_mapping

    @property
    def wraps_longitude(self) -> bool:
        gm = self.global_mapping
        return gm is not None and gm.wraps_longitude

    def contains(self, lat_deg: float, lon_deg: float) -> bool:
        col, row = self.forward(
            np.array([math.radians(lat_deg)]), np.array([math.radians(lon_deg)])
        )
        c, r = float(col[0]), float(row[0])
        if not (math.isfinite(c) and math.isfinite(r)):
            return False
        if self.wraps_longitude:
            return -0.5 <= r <= self.height - 0.5
        return -0.5 <= c <= self.width - 0.5 and -0.5 <= r <= self.height - 0.5

    # -- reading ------------------------------------------------------------------------------

    def read_window(self, lat_deg: float, lon_deg: float, radius_m: float) -> DemLayer:
        """Read the part of the DEM within ``radius_m`` of a site (clipped to the coverage)."""
        if not (math.isfinite(lat_deg) and math.isfinite(lon_deg)) or abs(lat_deg) > 90:
            raise ValueError(f"invalid site latitude/longitude {lat_deg}, {lon_deg}")
        if not self.contains(lat_deg, lon_deg):
            raise DemOutsideCoverage(
                f"site {lat_deg:.5f}, {lon_deg:.5f} deg is outside {self.name} "
                f"(covers {self.coverage.describe()}); choose a site inside it or another DEM"
            )
        az = np.linspace(0, 2 * np.pi, 96, endpoint=False)
        lat_r, lon_r = [], []
        for frac in (0.0, 0.25, 0.5, 0.75, 1.0):
            la, lo = destination(
                math.radians(lat_deg),
                math.radians(lon_deg),
                az,
                radius_m * frac / self.body.mean_radius_m,
            )
            lat_r.append(la)
            lon_r.append(lo)
        lat_a, lon_a = np.concatenate(lat_r), np.concatenate(lon_r)
        col, row = self.forward(lat_a, lon_a)
        ok = np.isfinite(col) & np.isfinite(row)
        wraps = self.wraps_longitude
        if wraps:
            c_site = float(
                self.forward(np.array([math.radians(lat_deg)]), np.array([math.radians(lon_deg)]))[
                    0
                ][0]
            )
            col = c_site + (col - c_site + self.width / 2) % self.width - self.width / 2
        c0 = math.floor(np.nanmin(col[ok])) - 2
        c1 = math.ceil(np.nanmax(col[ok])) + 3
        r0 = max(0, math.floor(np.nanmin(row[ok])) - 2)
        r1 = min(self.height, math.ceil(np.nanmax(row[ok])) + 3)
        if wraps:
            pole_lat = 90.0 if lat_deg >= 0 else -90.0
            if math.radians(abs(pole_lat - lat_deg)) * self.body.mean_radius_m <= radius_m:
                # The circle holds a pole: every longitude, rows out to the pole.
                _, pole_row = self.forward(np.array([math.radians(pole_lat)]), np.array([0.0]))
                r0 = max(0, min(r0, math.floor(float(pole_row[0]))))
                r1 = min(self.height, max(r1, math.ceil(float(pole_row[0])) + 1))
                c0, c1 = 0, self.width
            if c1 - c0 >= self.width:
                c0, c1 = 0, self.width
        else:
            c0, c1 = max(0, c0), min(self.width, c1)
        return self._read(c0, r0, c1, r1)

    def read_all(self) -> DemLayer:
        """Read the whole DEM (refused beyond MAX_WINDOW_PIXELS)."""
        return self._read(0, 0, self.width, self.height)

    def _read(self, c0: int, r0: int, c1: int, r1: int) -> DemLayer:
        ncols, nrows = c1 - c0, r1 - r0
        if ncols <= 0 or nrows <= 0:
            raise DemOutsideCoverage(f"{self.name}: the requested window holds no pixels")
        if ncols * nrows > MAX_WINDOW_PIXELS:
            raise DemError(
                f"{self.name}: a {ncols} x {nrows} window does not fit the memory budget; "
                "ask for a smaller radius (--max-range-m)"
            )
        pieces = []
        c = c0
        while c < c1:  # wrap-around for global grids: read modulo the width
            cc = c % self.width
            n = min(c1 - c, self.width - cc)
            pieces.append(self._read_raw(Window(cc, r0, n, nrows)))
            c += n
        raw = pieces[0] if len(pieces) == 1 else np.hstack(pieces)
        heights = self._to_heights(raw)
        undulation = self._to_ellipsoidal(heights, c0, r0)
        mapping = self._window_mapping(c0, r0, c1, r1)
        layer = DemLayer(
            heights_m=heights,
            mapping=mapping,
            body=self.body,
            pixel_size_m=self.pixel_size_m,
            name=self.name,
            crs_wkt=self.crs.to_wkt(),
            vertical_datum=self.vertical.datum,
            vertical_datum_source=self.vertical.source,
            geoid_undulation_m=undulation,
        )
        if layer.valid_fraction == 0.0:
            raise DemCorrupt(f"{self.name}: the window around the site is entirely nodata")
        return layer

    def _to_ellipsoidal(
        self, heights: NDArray[np.float32], c0: int, r0: int
    ) -> tuple[float, float] | None:
        """Add the geoid undulation to geoid heights in place (module docstring); the range of
        N applied, None when the heights were ellipsoidal already."""
        if self.geoid_grid is None or not np.isfinite(heights).any():
            return None
        n = undulation_on_window(
            self.geoid_grid,
            self.pixel_to_geo,
            col0=c0,
            row0=r0,
            heights_m=heights,
            pixel_size_m=self.pixel_size_m,
        )
        good = np.isfinite(heights)
        heights[good] += n[good]
        lo, hi = float(np.min(n[good])), float(np.max(n[good]))
        log.info(
            "%s: %s heights -> ellipsoidal, N %.2f..%.2f m (%s; grid %s)",
            self.name, self.vertical.datum.upper(), lo, hi, self.vertical.source,
            self.geoid_grid.name,
        )  # fmt: skip
        return lo, hi

    def _read_raw(self, window: Window) -> NDArray[Any]:
        try:
            return np.asarray(self._ds.read(1, window=window))
        except rasterio.errors.RasterioIOError as exc:
            raise DemCorrupt(
                f"{self.path}: reading pixels failed ({exc}); the file is truncated or corrupt, "
                "download or export it again"
            ) from exc

    def _to_heights(self, raw: NDArray[Any]) -> NDArray[np.float32]:
        h = raw.astype(np.float64)
        bad = ~np.isfinite(h)
        if self.nodata is not None and np.isfinite(self.nodata):
            bad |= raw == self.nodata
        h = h * self.scale + self.offset
        good = ~bad
        if good.any() and np.median(h[good]) > 0.5 * self.body.equatorial_radius_m:
            h -= self.body.equatorial_radius_m + self.radius_offset_m  # values were radii (PDS)
        h += self.radius_offset_m
        h[bad] = np.nan
        if good.any():
            lo, hi = float(np.min(h[good])), float(np.max(h[good]))
            if max(abs(lo), abs(hi)) > _MAX_ABS_HEIGHT_M:
                raise DemUnits(
                    f"{self.name}: heights span {lo:.0f}..{hi:.0f} m, beyond any real terrain; "
                    "the scale or units are wrong (LOLA products need scale 0.5)"
                )
        return h.astype(np.float32)

    def _window_mapping(self, c0: int, r0: int, c1: int, r1: int) -> GridMapping:
        gm = self.global_mapping
        if gm is not None:
            return gm.shifted(col0=c0, row0=r0, ncols=c1 - c0)
        cols, rows = self._edge_pixels(c0 - 1.0, r0 - 1.0, c1, r1, n=128)
        lat, lon = self.pixel_to_geo(cols, rows)
        ok = np.isfinite(lat) & np.isfinite(lon)
        lon_u = np.unwrap(lon[ok])
        lat_lo, lat_hi = float(lat[ok].min()), float(lat[ok].max())
        lon_lo, lon_hi = float(lon_u.min()), float(lon_u.max())

        def forward_window(la: F64, lo: F64) -> tuple[F64, F64]:
            col, row = self.forward(la, lo)
            return col - c0, row - r0

        return build_lut(
            forward_window,
            lat_bounds_rad=(lat_lo, lat_hi),
            lon_bounds_rad=(lon_lo, lon_hi),
            pixel_size_rad=self.pixel_size_m / self.body.mean_radius_m,
        )

    def close(self) -> None:
        self._ds.close()

    def __enter__(self) -> DemSource:
        return self

    def __exit__(self, *exc: object) -> None:
        self.close()


def destination(
    lat_rad: float, lon_rad: float, azimuth_rad: F64, angle_rad: float
) -> tuple[F64, F64]:
    """Great-circle destination on a sphere: start, azimuth (from north), central angle."""
    sl, cl = math.sin(lat_rad), math.cos(lat_rad)
    sa, ca = math.sin(angle_rad), math.cos(angle_rad)
    lat2 = np.arcsin(np.clip(sl * ca + cl * sa * np.cos(azimuth_rad), -1.0, 1.0))
    lon2 = lon_rad + np.arctan2(np.sin(azimuth_rad) * sa * cl, ca - sl * np.sin(lat2))
    return lat2, lon2


def _jacksboro_dataset(path: Path) -> Any:
    """matplotlib's USGS 3" sample DEM as an in-memory GeoTIFF (EPSG:4326, metres)."""
    try:
        with np.load(path) as d:
            z = np.asarray(d["elevation"])
            dx, dy = float(d["dx"]), float(d["dy"])
            west, north = float(d["xmin"]), max(float(d["ymin"]), float(d["ymax"]))
    except (OSError, ValueError, KeyError) as exc:
        raise DemCorrupt(
            f"{path}: not a readable DEM .npz (needs elevation, dx, dy, xmin, ymin, ymax): {exc}"
        ) from exc
    if z.ndim != 2:
        raise DemCorrupt(f"{path}: 'elevation' must be 2-D, got shape {z.shape}")
    mem = MemoryFile()
    transform = rasterio.transform.from_origin(west, north, dx, dy)
    with mem.open(
        driver="GTiff",
        width=z.shape[1],
        height=z.shape[0],
        count=1,
        dtype=z.dtype,
        crs="EPSG:4326",
        transform=transform,
    ) as ds:
        ds.write(z, 1)
    return mem.open()


def open_dem(path: str | Path, *, vertical_datum: VerticalDatum = "auto") -> DemSource:
    """Open a DEM: any single-band raster GDAL reads, a PDS3 IMG/LBL pair, or a DEM .npz.

    ``vertical_datum``: what the heights are above when the file's CRS does not say (module
    docstring); windows read from it are in heights above the ellipsoid either way.
    """
    p = Path(path).expanduser()
    if not p.exists():
        raise DemFileNotFound(
            f"DEM file {p} does not exist; check the path (or omit --dem to use "
            "the built-in terrain)"
        )
    if p.is_dir():
        raise DemCorrupt(f"{p} is a directory; give the DEM file itself")
    if p.suffix.lower() == ".npz":
        mem_ds = _jacksboro_dataset(p)
        try:
            return DemSource(p, mem_ds, vertical_datum=vertical_datum)
        except (DemError, ValueError):
            mem_ds.close()
            raise
    if p.suffix.lower() == ".img":
        label = next(
            (q for q in (p.with_suffix(".LBL"), p.with_suffix(".lbl")) if q.exists()), None
        )
        if label is not None:
            p = label
    try:
        ds = rasterio.open(p)
    except rasterio.errors.RasterioIOError as exc:
        msg = str(exc)
        if "No such file" in msg or "does not exist" in msg:
            raise DemFileNotFound(f"{p}: a file it refers to is missing ({msg})") from exc
        hint = " (a PDS3 .IMG needs its .LBL label beside it)" if p.suffix.lower() == ".img" else ""
        raise DemCorrupt(f"{p}: not a readable DEM{hint}: {msg}") from exc
    try:
        return DemSource(p, ds, vertical_datum=vertical_datum)
    except (DemError, ValueError):
        ds.close()
        raise


@contextmanager
def opened(path: str | Path, *, vertical_datum: VerticalDatum = "auto") -> Iterator[DemSource]:
    src = open_dem(path, vertical_datum=vertical_datum)
    try:
        yield src
    finally:
        src.close()
