"""Where a command's terrain comes from: DEM files given by the user, or the built-in site."""

from __future__ import annotations

import logging
import os
from collections.abc import Sequence
from dataclasses import dataclass
from pathlib import Path

from horizon_nav.core.dem.procedural import ProceduralTerrainOptions, cached_terrain_path

log = logging.getLogger(__name__)

BUILTIN_TERRAIN = ProceduralTerrainOptions()
"""The default site: procedural lunar terrain centred at the options' centre."""


def cache_dir() -> Path:
    """$HORIZON_NAV_CACHE, else $XDG_CACHE_HOME/horizon-nav, else ~/.cache/horizon-nav."""
    env = os.environ.get("HORIZON_NAV_CACHE")
    if env:
        return Path(env)
    xdg = os.environ.get("XDG_CACHE_HOME")
    return (Path(xdg) if xdg else Path.home() / ".cache") / "horizon-nav"


@dataclass(frozen=True)
class TerrainChoice:
    paths: tuple[Path, ...]
    builtin: bool
    default_lat_deg: float | None
    default_lon_deg: float | None


def choose_terrain(dem_paths: Sequence[str] | None) -> TerrainChoice:
    """The user's DEMs, or the built-in terrain (generated once and cached as a GeoTIFF)."""
    if dem_paths:
        return TerrainChoice(tuple(Path(p) for p in dem_paths), False, None, None)
    target = cache_dir()
    try:
        path = cached_terrain_path(BUILTIN_TERRAIN, target)
    except OSError as exc:
        raise OSError(
            f"cannot write the built-in terrain to {target}: {exc}. Free some space there, or "
            "point HORIZON_NAV_CACHE at a writable directory"
        ) from exc
    log.info("built-in terrain: %s", path)
    return TerrainChoice(
        (path,), True, BUILTIN_TERRAIN.center_lat_deg, BUILTIN_TERRAIN.center_lon_deg
    )
