"""The committed schematic, symbol library and project files are what the generator writes.

(The PCB is also generated, by tools/pcb.py with the pcbnew API and our router, but that
takes about a minute and needs the system python3 with pcbnew; ERC/DRC check it instead.)
"""

from __future__ import annotations

import subprocess
import sys

from .kicad import BOARD


def test_schematic_is_generated_output() -> None:
    res = subprocess.run(
        [sys.executable, str(BOARD / "tools" / "generate.py"), "--check"],
        capture_output=True,
        text=True,
        timeout=120,
        check=False,
    )
    assert res.returncode == 0, res.stdout + res.stderr
