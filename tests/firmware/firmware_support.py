"""Shared by the firmware checks: where firmware/ is, and the tools they need."""

from __future__ import annotations

import os
import shutil
from pathlib import Path

import pytest

FIRMWARE = Path(__file__).resolve().parents[2] / "firmware"


def require_tool(name: str, apt_package: str) -> str:
    """The path of ``name``; missing: a failure in CI (naming the package), else a skip."""
    path = shutil.which(name)
    if path is None:
        msg = f"{name} not found: apt install {apt_package} (the Debian package {apt_package})"
        if os.environ.get("CI"):
            pytest.fail(msg)
        pytest.skip(msg)
    return path
