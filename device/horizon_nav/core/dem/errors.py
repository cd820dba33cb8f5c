"""DEM errors. Each message says what went wrong and what to do next."""

from __future__ import annotations


class DemError(Exception):
    """Base class for every DEM problem."""


class DemFileNotFound(DemError, FileNotFoundError):
    """The DEM path does not exist (or a PDS3 label's data file is missing)."""


class DemCorrupt(DemError):
    """The file exists but cannot be read as a DEM (truncated, corrupt, wrong format)."""


class DemUnknownCrs(DemError):
    """The file has no CRS, or one whose body or projection we cannot use."""


class DemUnits(DemError):
    """Heights or map coordinates are not in metres."""


class DemOutsideCoverage(DemError):
    """A requested site or point is outside the DEM's coverage."""


class DemVerticalDatum(DemError):
    """The heights' vertical datum is unsupported, contradicts the option, or cannot be used."""


class DemGeoidGridMissing(DemVerticalDatum):
    """The PROJ geoid grid a conversion to ellipsoidal heights needs is not installed."""
