"""Digital elevation models: loading (any projection, windowed), stacking, sampling."""

from horizon_nav.core.dem.errors import (
    DemCorrupt,
    DemError,
    DemFileNotFound,
    DemOutsideCoverage,
    DemUnits,
    DemUnknownCrs,
)
from horizon_nav.core.dem.io import DemSource, open_dem
from horizon_nav.core.dem.layer import DemLayer
from horizon_nav.core.dem.site import load_site_terrain
from horizon_nav.core.dem.terrain import Terrain

__all__ = [
    "DemCorrupt",
    "DemError",
    "DemFileNotFound",
    "DemLayer",
    "DemOutsideCoverage",
    "DemSource",
    "DemUnits",
    "DemUnknownCrs",
    "Terrain",
    "load_site_terrain",
    "open_dem",
]
