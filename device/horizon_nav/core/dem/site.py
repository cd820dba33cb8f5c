"""Load the terrain around a site: one DEM or a stack (finest first), windowed."""

from __future__ import annotations

import logging
from collections.abc import Sequence
from pathlib import Path

from horizon_nav.core.dem.errors import DemError, DemOutsideCoverage
from horizon_nav.core.dem.geoid import VerticalDatum
from horizon_nav.core.dem.io import open_dem
from horizon_nav.core.dem.layer import DemLayer
from horizon_nav.core.dem.terrain import Terrain

log = logging.getLogger(__name__)


def load_site_terrain(
    paths: Sequence[str | Path],
    *,
    lat_deg: float,
    lon_deg: float,
    radius_m: float,
    vertical_datum: VerticalDatum = "auto",
) -> Terrain:
    """Read every DEM's window within ``radius_m`` of the site and stack them (finest first).

    The first DEM must hold the site; a DEM behind it that does not reach the site is an error
    (say so rather than silently dropping the far field). Heights are above the ellipsoid:
    ``vertical_datum`` (see `open_dem`) applies to every DEM whose CRS does not name its own;
    ``Terrain.vertical_datums`` says what each was in.
    """
    if not paths:
        raise ValueError("load_site_terrain needs at least one DEM path")
    layers: list[DemLayer] = []
    bodies: set[str] = set()
    for path in paths:
        with open_dem(path, vertical_datum=vertical_datum) as src:
            bodies.add(src.body.name)
            if len(bodies) > 1:
                raise DemError(
                    f"{path}: DEMs of different bodies cannot be stacked ({sorted(bodies)})"
                )
            try:
                layers.append(src.read_window(lat_deg, lon_deg, radius_m))
            except DemOutsideCoverage as exc:
                raise DemOutsideCoverage(f"{exc} [{path}]") from exc
            log.info("loaded %s: %s px window, heights from %s", src.name, layers[-1].shape,
                     src.vertical.datum)  # fmt: skip
    return Terrain(layers=tuple(layers))
