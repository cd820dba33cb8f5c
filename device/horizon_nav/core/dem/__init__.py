"""Digital elevation models: loading (any projection, windowed), stacking, sampling."""

from horizon_nav.core.dem.errors import (
    DemCorrupt,
    DemError,
    DemFileNotFound,
    DemGeoidGridMissing,
    DemOutsideCoverage,
    DemUnits,
    DemUnknownCrs,
    DemVerticalDatum,
)
from horizon_nav.core.dem.geoid import VERTICAL_DATUMS, VerticalDatum
from horizon_nav.core.dem.io import DemSource, open_dem
from horizon_nav.core.dem.layer import DemLayer
from horizon_nav.core.dem.site import load_site_terrain
from horizon_nav.core.dem.terrain import Terrain

__all__ = [
    "VERTICAL_DATUMS",
    "DemCorrupt",
    "DemError",
    "DemFileNotFound",
    "DemGeoidGridMissing",
    "DemLayer",
    "DemOutsideCoverage",
    "DemSource",
    "DemUnits",
    "DemUnknownCrs",
    "DemVerticalDatum",
    "Terrain",
    "VerticalDatum",
    "load_site_terrain",
    "open_dem",
]
