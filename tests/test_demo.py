"""`horizon-nav demo`, the README's main command, end to end on the built-in terrain."""

from __future__ import annotations

import json
from pathlib import Path

import pytest

from horizon_nav.cli import main


@pytest.mark.usefixtures("builtin_cache")
def test_demo_locates_and_writes_its_plots(
    tmp_path: Path, capsys: pytest.CaptureFixture[str]
) -> None:
    out = tmp_path / "demo"
    assert main(["demo", "--out", str(out)]) == 0
    text = capsys.readouterr().out
    assert "fix " in text and "built-in" in text
    summary = json.loads((out / "summary.json").read_text())
    fix = summary["position_fix"]
    assert not fix["failed"], fix
    assert fix["prior_error_m"] > 300.0
    assert fix["error_m"] < 20.0, fix  # from 320 m off; the noise floor here is metres
    assert fix["method"].startswith("profile+tdlt")
    for name in ("horizon_profile.png", "horizon_map.png", "camera_views.png",
                 "position_fix.png"):  # fmt: skip
        assert (out / name).stat().st_size > 10_000, name
