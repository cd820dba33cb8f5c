"""Where the ``hw/`` data (BOM, trade-study CSVs) are found."""

from __future__ import annotations

import os
from pathlib import Path

HW_ENV = "HORIZON_NAV_HW"
"""Environment variable that overrides the ``hw/`` directory."""


class HwDataError(ValueError):
    """The ``hw/`` data are missing or malformed."""


def hw_dir() -> Path:
    """The ``hw/`` directory: ``$HORIZON_NAV_HW``, else the repository checkout's ``hw/`` (this
    file is ``device/horizon_nav/instrument/paths.py``), else ``horizon_nav/_hw`` inside an
    installed wheel (force-included by the build)."""
    env = os.environ.get(HW_ENV)
    if env:
        p = Path(env)
        if not (p / "bom.csv").is_file():
            raise HwDataError(
                f"${HW_ENV}={env!r} has no bom.csv; point it at the repository's hw/ directory"
            )
        return p
    here = Path(__file__).resolve()
    candidates = (here.parents[3] / "hw", here.parents[1] / "_hw")
    for p in candidates:
        if (p / "bom.csv").is_file() and (p / "tradestudy").is_dir():
            return p
    raise HwDataError(
        "hw/ data not found (looked in " + ", ".join(str(c) for c in candidates) + "); run from "
        f"a repository checkout or set {HW_ENV}=/path/to/repo/hw"
    )
