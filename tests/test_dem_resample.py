"""`horizon-nav dem-resample`: a coarser map of a real DEM."""

from __future__ import annotations

from pathlib import Path

import numpy as np
import pytest

from horizon_nav.cli import main
from horizon_nav.core.dem.io import open_dem


def test_kepler_resampled_to_118_m(kepler_path: Path, tmp_path: Path) -> None:
    out = tmp_path / "k118.tif"
    assert main(["dem-resample", "--dem", str(kepler_path), "--pixel-m", "118", "--out",
                 str(out)]) == 0  # fmt: skip
    with open_dem(kepler_path) as fine, open_dem(out) as coarse:
        assert coarse.pixel_size_m == pytest.approx(118.0, rel=1e-6)
        assert coarse.body.name == fine.body.name
        a = fine.read_all()
        b = coarse.read_all()
    ha, hb = a.heights_m, b.heights_m
    # The LOLA 0.5 m scale was applied once: the same mean height, about -1.23 km.
    assert np.nanmean(hb) == pytest.approx(np.nanmean(ha), abs=10.0)
    assert -1400.0 < np.nanmean(hb) < -1100.0
    assert np.nanmax(hb) <= np.nanmax(ha) + 1e-3  # averaging never overshoots


def test_refuses_a_finer_pixel(kepler_path: Path, tmp_path: Path, capsys) -> None:  # type: ignore[no-untyped-def]
    code = main(["dem-resample", "--dem", str(kepler_path), "--pixel-m", "10", "--out",
                 str(tmp_path / "x.tif")])  # fmt: skip
    assert code == 2
    assert "not coarser" in capsys.readouterr().err
