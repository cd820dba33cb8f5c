"""Horizon prediction from a DEM (this package) and, later, extraction from images."""
