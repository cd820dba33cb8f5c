"""Load the terrain around a site: one DEM or a stack (finest first), windowed."""

from __future__ import annotations

import logging
from collections.abc import Sequence
from pathlib import Path

from horizon_nav.core.dem.errors import DemError, DemOutsideCoverage
from horizon_nav.core.dem.io import open_dem
from horizon_nav.core.dem.layer import DemLayer
from horizon_nav.core.dem.terrain import Terrain

log = logging.getLogger(__name__)


def load_site_terrain(
    paths: Sequence[str | Path], *, lat_deg: float, lon_deg: float, radius_m: float
) -> Terrain:
    """Read every DEM's window within ``radius_m`` of the site and stack them (finest first).

    The first DEM must hold the site; a DEM behind it that does not reach the site is an error
    (say so rather than silently dropping the far field).
    """
    if not paths:
        raise ValueError("load_site_terrain needs at least one DEM path")
    layers: list[DemLayer] = []
    bodies: set[str] = set()
    for path in paths:
        with open_dem(path) as src:
            bodies.add(src.body.name)
            if len(bodies) > 1:
                raise DemError(
                    f"{path}: DEMs of different bodies cannot be stacked ({sorted(bodies)})"
                )
            try:
                layers.append(src.read_window(lat_deg, lon_deg, radius_m))
            except DemOutsideCoverage as exc:
                raise DemOutsideCoverage(f"{exc} [{path}]") from exc
            log.info("loaded %s: %s px window", src.name, layers[-1].shape)
    return Terrain(layers=tuple(layers))
