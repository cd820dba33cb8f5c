"""The layering of ARCHITECTURE.md, checked mechanically."""

from __future__ import annotations

import subprocess
import sys

# (threading is banned from core's own code by ruff; numpy and numba import it themselves.)
FORBIDDEN_IN_CORE = [
    "zenoh",
    "rerun",
    "depthai",
    "picamera2",
    "smbus2",
    "serial",
    "gpiod",
    "matplotlib",
    "tqdm",
]


def test_core_imports_no_hardware_network_or_gui() -> None:
    code = (
        "import sys, importlib, pkgutil\n"
        "import horizon_nav.core as c\n"
        "for m in pkgutil.walk_packages(c.__path__, 'horizon_nav.core.'):\n"
        "    importlib.import_module(m.name)\n"
        f"bad = [m for m in {FORBIDDEN_IN_CORE!r} if m in sys.modules]\n"
        "print(','.join(bad))\n"
    )
    out = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True, check=True)
    assert out.stdout.strip() == "", f"horizon_nav.core pulled in: {out.stdout.strip()}"


def test_cli_help_is_fast_and_does_not_import_heavy_modules() -> None:
    code = (
        "import sys\n"
        "from horizon_nav.cli import build_parser\n"
        "build_parser().format_help()\n"
        "print(','.join(m for m in ('numba', 'rasterio', 'matplotlib') if m in sys.modules))\n"
    )
    out = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True, check=True)
    assert out.stdout.strip() == ""
