"""Capture bundles: one directory per button press (`format` documents version 1)."""

from horizon_nav.core.bundle.format import (
    FORMAT,
    VERSION,
    BundleError,
    BundleInfo,
    Exposure,
    Prior,
    check_gnss,
)
from horizon_nav.core.bundle.io import (
    Bundle,
    check_bundle_files,
    partial_dirs,
    partial_name,
    read_bundle,
    remove_partial,
    write_bundle,
    write_result,
)

__all__ = [
    "FORMAT",
    "VERSION",
    "Bundle",
    "BundleError",
    "BundleInfo",
    "Exposure",
    "Prior",
    "check_bundle_files",
    "check_gnss",
    "partial_dirs",
    "partial_name",
    "read_bundle",
    "remove_partial",
    "write_bundle",
    "write_result",
]
