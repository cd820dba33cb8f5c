"""Vertical datums of DEM heights, and their conversion to ellipsoidal heights by PROJ.

The project's heights are above the body's ellipsoid (WGS84 on the Earth), as GNSS and the
frames are. Earth DEMs are often above a geoid instead: SRTM above EGM96, Copernicus GLO above
EGM2008. :func:`resolve_vertical_datum` says which datum a file's heights are in:

* the file's CRS when it says: a compound CRS with a vertical part (``EPSG:32611+5773``: EGM96
  height, ``+3855``: EGM2008 height), or a 3-D CRS with an ellipsoidal-height axis
  (``EPSG:4979``);
* otherwise the ``vertical_datum`` option: ``"egm96"``, ``"egm2008"``, ``"ellipsoid"`` (no
  conversion), or ``"auto"`` (the default), which takes an Earth DEM without a vertical CRS
  as EGM96 heights (the SRTM convention) and says so in the layer's ``vertical_datum_source``.

A Moon DEM is above the body's sphere already and gets nothing. An option that contradicts the
file's vertical CRS is an error; an option overrides a vertical CRS we cannot convert.

The geoid undulation N (the geoid's height above the ellipsoid) comes from PROJ's ``vgridshift``
on the geoid grid file, found by :func:`find_geoid_grid` in PROJ's data directories (including
Debian's ``/usr/share/proj``, package ``proj-data``; pyproj's wheels do not look there) and
given to PROJ by its full path, so PROJ never reaches for a network grid. Missing grid:
:class:`DemGeoidGridMissing`, saying what to install. Height above the ellipsoid = DEM height + N.
N is evaluated at nodes about 1 km apart over the window (the grids are 15' and 2.5', and
PROJ interpolates them bilinearly) and interpolated bilinearly in pixel space between them.
"""

from __future__ import annotations

import contextlib
import logging
import os
from collections.abc import Callable, Sequence
from dataclasses import dataclass
from pathlib import Path
from typing import Literal, get_args

import numpy as np
import pyproj
from numpy.typing import NDArray

from horizon_nav.core.dem.errors import DemGeoidGridMissing, DemUnits, DemVerticalDatum

log = logging.getLogger(__name__)

F64 = NDArray[np.float64]
F32 = NDArray[np.float32]

VerticalDatum = Literal["auto", "egm96", "egm2008", "ellipsoid"]
VERTICAL_DATUMS: tuple[str, ...] = get_args(VerticalDatum)
NODE_SPACING_M = 1000.0  # geoid nodes over a window; the grids' cells are 5-28 km
SYSTEM_PROJ_DIRS = (Path("/usr/share/proj"), Path("/usr/local/share/proj"))
_METRE_NAMES = {"metre", "meter", "metres", "meters", "m"}


@dataclass(frozen=True)
class GeoidModel:
    """A geoid: its vertical CRS and datum as EPSG names them, the grid files PROJ knows it by
    (current name first, then the older one), and how to get the grid."""

    name: str
    vertical_epsg: int
    datum_name: str
    grids: tuple[str, ...]
    install_hint: str


GEOIDS: dict[str, GeoidModel] = {
    "egm96": GeoidModel(
        "egm96", 5773, "EGM96 geoid", ("us_nga_egm96_15.tif", "egm96_15.gtx"),
        "install Debian's proj-data (sudo apt install proj-data: /usr/share/proj/egm96_15.gtx)",
    ),
    "egm2008": GeoidModel(
        "egm2008", 3855, "EGM2008 geoid", ("us_nga_egm08_25.tif", "egm08_25.gtx"),
        "Debian 12's proj-data does not ship it: copy us_nga_egm08_25.tif from the PROJ-data "
        "grids (projsync --file us_nga_egm08_25.tif, on a machine with network) into one of "
        "those directories or $PROJ_DATA",
    ),
}  # fmt: skip


@dataclass(frozen=True)
class VerticalInfo:
    """Which datum a DEM's heights are in (``egm96``, ``egm2008``, ``ellipsoid``) and why."""

    datum: str
    source: str

    @property
    def geoid(self) -> GeoidModel | None:
        return GEOIDS.get(self.datum)


def proj_grid_dirs() -> list[Path]:
    """Where geoid grids are looked for, in order: $PROJ_DATA and $PROJ_LIB, pyproj's data
    directories (its bundled one and any appended), pyproj's user directory, then
    /usr/share/proj (Debian's proj-data) and /usr/local/share/proj."""
    found: list[str] = []
    for var in ("PROJ_DATA", "PROJ_LIB"):
        found += os.environ.get(var, "").split(os.pathsep)
    with contextlib.suppress(pyproj.exceptions.DataDirError):
        found += pyproj.datadir.get_data_dir().split(os.pathsep)
    found.append(pyproj.datadir.get_user_data_dir())  # type: ignore[attr-defined]  # not in its stub
    found += [str(d) for d in SYSTEM_PROJ_DIRS]
    out: list[Path] = []
    for d in found:
        if d and Path(d) not in out:
            out.append(Path(d))
    return out


def find_geoid_grid(datum: str, dirs: Sequence[Path] | None = None) -> Path:
    """The grid file of a geoid (``egm96``, ``egm2008``) in ``dirs`` (default
    :func:`proj_grid_dirs`); :class:`DemGeoidGridMissing` when it is in none of them."""
    model = GEOIDS[datum]
    search = proj_grid_dirs() if dirs is None else list(dirs)
    for d in search:
        for name in model.grids:
            if (d / name).is_file():
                return d / name
    raise DemGeoidGridMissing(
        f"the {model.datum_name} grid ({' or '.join(model.grids)}) needed to convert "
        f"{datum.upper()} heights to ellipsoidal heights is not in "
        f"{', '.join(map(str, search)) or 'any PROJ data directory'}: "
        f"{model.install_hint}; or pass vertical_datum='ellipsoid' to use the heights as they are"
    )


def _file_vertical_datum(crs: pyproj.CRS, name: str) -> tuple[str | None, str]:
    """(datum, description) from a file's CRS; datum None when the CRS says nothing about
    heights, ``"unsupported"`` for a vertical CRS we cannot convert."""
    if crs.is_compound:
        vert = next((s for s in crs.sub_crs_list if s.is_vertical), None)
        if vert is None:
            return None, ""
        unit = vert.axis_info[0].unit_name.lower() if vert.axis_info else "metre"
        if unit not in _METRE_NAMES:
            raise DemUnits(f"{name}: the vertical CRS {vert.name} is in {unit!r}, not metres")
        code = vert.to_epsg(min_confidence=70)
        datum_name = vert.datum.name if vert.datum is not None else ""
        what = f"the file's vertical CRS {vert.name}" + (f" (EPSG:{code})" if code else "")
        for model in GEOIDS.values():
            if code == model.vertical_epsg or datum_name == model.datum_name:
                return model.name, what
        return "unsupported", what
    axes = crs.axis_info
    if len(axes) == 3 and "ellipsoidal height" in axes[2].name.lower():
        return "ellipsoid", f"the file's 3-D CRS {crs.name} (ellipsoidal heights)"
    return None, ""


def resolve_vertical_datum(crs: pyproj.CRS, *, earth: bool, option: str, name: str) -> VerticalInfo:
    """The datum of a DEM's heights from its full (maybe compound) CRS and the option (module
    docstring). Raises :class:`DemVerticalDatum` for a contradiction or an unusable datum."""
    if option not in VERTICAL_DATUMS:
        raise ValueError(f"vertical_datum must be one of {VERTICAL_DATUMS}, got {option!r}")
    if not earth:
        if option in GEOIDS:
            raise DemVerticalDatum(
                f"{name}: vertical_datum={option!r} is an Earth geoid, but this is a Moon DEM "
                "(heights above the body's sphere): use 'auto' or 'ellipsoid'"
            )
        return VerticalInfo("ellipsoid", "Moon DEM: heights above the body's sphere as they are")
    found, what = _file_vertical_datum(crs, name)
    if found == "unsupported":
        if option == "auto":
            raise DemVerticalDatum(
                f"{name}: {what} is not one this loader converts (EGM96, EGM2008 heights or "
                "ellipsoidal heights); convert the DEM (gdalwarp -t_srs EPSG:4979) or pass "
                "vertical_datum='egm96'|'egm2008'|'ellipsoid' to say what its heights are"
            )
        log.warning("%s: %s overridden by vertical_datum=%r", name, what, option)
        return VerticalInfo(option, f"option vertical_datum={option!r}, overriding {what}")
    if found is not None:
        if option not in ("auto", found):
            raise DemVerticalDatum(
                f"{name}: vertical_datum={option!r} contradicts {what} ({found}); pass 'auto' "
                "or fix the file's CRS (gdal_edit.py -a_srs)"
            )
        return VerticalInfo(found, what)
    if option == "auto":
        return VerticalInfo(
            "egm96",
            "auto: an Earth DEM without a vertical CRS, taken as EGM96 heights (the SRTM "
            "convention; pass vertical_datum='egm2008' for Copernicus GLO, 'ellipsoid' for "
            "ellipsoidal heights)",
        )
    return VerticalInfo(option, f"option vertical_datum={option!r} (no vertical CRS in the file)")


def geoid_undulation(grid: Path, lat_deg: F64, lon_deg: F64) -> F64:
    """Geoid height above the ellipsoid (m) by PROJ's vgridshift on ``grid`` at lat/lon
    degrees (WGS84); NaN at non-finite inputs and outside the grid."""
    lat = np.asarray(lat_deg, dtype=np.float64)
    lon = np.asarray(lon_deg, dtype=np.float64)
    ok = np.isfinite(lat) & np.isfinite(lon) & (np.abs(lat) <= 90.0)
    pipeline = (
        "+proj=pipeline +step +proj=unitconvert +xy_in=deg +xy_out=rad "
        f'+step +proj=vgridshift +grids="{grid}" +multiplier=1'
    )
    try:
        t = pyproj.Transformer.from_pipeline(pipeline)
    except pyproj.exceptions.ProjError as exc:
        raise DemGeoidGridMissing(f"PROJ cannot use the geoid grid {grid}: {exc}") from exc
    lon_w = (lon[ok] + 180.0) % 360.0 - 180.0
    with np.errstate(all="ignore"):
        _x, _y, z = t.transform(lon_w, lat[ok], np.zeros(lon_w.size), errcheck=False)
    n = np.full(lat.shape, np.nan)
    z = np.asarray(z, dtype=np.float64)
    n[ok] = np.where(np.isfinite(z) & (np.abs(z) < 1000.0), z, np.nan)
    return n


def _nodes(n: int, step: int) -> NDArray[np.int64]:
    """Node indices 0, step, 2 step, ... and always the last index n - 1."""
    return np.unique(np.append(np.arange(0, n, step), n - 1)).astype(np.int64)


def _interpolate_nodes(
    values: F64, node_rows: NDArray[np.int64], node_cols: NDArray[np.int64], shape: tuple[int, int]
) -> F32:
    """Bilinear between node values (len(node_rows), len(node_cols)) onto every pixel."""
    rows, cols = shape
    col_ix = np.arange(cols, dtype=np.float64)
    along = np.stack([np.interp(col_ix, node_cols, v) for v in values])  # (nodes, cols)
    if len(node_rows) == 1:
        return np.broadcast_to(along[0], (rows, cols)).astype(np.float32)
    out = np.empty((rows, cols), dtype=np.float32)
    for k in range(len(node_rows) - 1):
        r0, r1 = int(node_rows[k]), int(node_rows[k + 1])
        frac = ((np.arange(r0, r1 + 1) - r0) / (r1 - r0))[:, None]
        out[r0 : r1 + 1] = (1.0 - frac) * along[k] + frac * along[k + 1]
    return out


PixelToGeo = Callable[[F64, F64], tuple[F64, F64]]


def undulation_on_window(
    grid: Path,
    pixel_to_geo: PixelToGeo,
    *,
    col0: int,
    row0: int,
    heights_m: F32,
    pixel_size_m: float,
) -> F32:
    """N (m) at every pixel of a window whose (0, 0) is full-grid pixel (col0, row0):
    ``pixel_to_geo`` (full-grid col, row) -> (lat, lon) radians. PROJ at nodes about
    NODE_SPACING_M apart, bilinear between; exact at any pixel with a height whose nodes have
    no N (off the projection's domain). :class:`DemVerticalDatum` where the grid has none."""
    rows, cols = heights_m.shape
    step = max(1, int(NODE_SPACING_M // max(pixel_size_m, 1e-9)))
    nr, nc = _nodes(rows, step), _nodes(cols, step)
    C, R = np.meshgrid(nc + col0, nr + row0)
    lat, lon = pixel_to_geo(C.ravel().astype(np.float64), R.ravel().astype(np.float64))
    at_nodes = geoid_undulation(grid, np.degrees(lat), np.degrees(lon)).reshape(R.shape)
    n = _interpolate_nodes(at_nodes, nr, nc, (rows, cols))
    gap = np.isfinite(heights_m) & ~np.isfinite(n)
    if gap.any():
        r_ix, c_ix = np.nonzero(gap)
        lat, lon = pixel_to_geo((c_ix + col0).astype(np.float64), (r_ix + row0).astype(np.float64))
        n[gap] = geoid_undulation(grid, np.degrees(lat), np.degrees(lon))
        if not np.isfinite(n[gap]).all():
            raise DemVerticalDatum(
                f"the geoid grid {grid} has no value at some of the DEM's pixels; "
                "pass vertical_datum='ellipsoid' to use the heights as they are"
            )
    return n
