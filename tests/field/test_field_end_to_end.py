"""One real rendered Earth press through the whole field-test chain: `horizon-nav simulate
--body earth --gnss-sigma-m 2` over Big Tujunga (SRTM 30 m), `horizon-nav locate`, then
`horizon-nav field-report`: its error agrees with the simulator's truth error to within what
the GNSS noise (2 m, median of 15 fixes) allows."""

from __future__ import annotations

import json
from pathlib import Path

import pytest

from horizon_nav.cli import main


@pytest.mark.slow
def test_simulated_earth_press_scored_against_its_gnss(tmp_path: Path, tujunga_path: Path,
                                                        capsys: pytest.CaptureFixture[str]
                                                        ) -> None:  # fmt: skip
    dem = str(tujunga_path)
    b = tmp_path / "day1" / "b1"
    assert main(["simulate", "--dem", dem, "--lat", "34.32", "--lon", "-118.15",
                 "--azimuth-deg", "0", "--utc", "2027-01-01T20:00Z", "--imu", "tactical",
                 "--body", "earth", "--gnss-sigma-m", "2", "--out", str(b)]) == 0  # fmt: skip
    gnss = json.loads((b / "gnss.json").read_text())
    assert gnss["receiver"] == "sim" and len(gnss["fixes"]) >= 10
    assert main(["locate", str(b), "--dem", dem]) == 0
    out, rep_dir = tmp_path / "field.json", tmp_path / "report"
    assert main(["field-report", str(tmp_path / "day1"), "--dem", dem, "--json", str(out),
                 "--report", str(rep_dir)]) == 0  # fmt: skip
    capsys.readouterr()
    rep = json.loads(out.read_text())
    (f,) = rep["fixes"]
    truth_err = json.loads((b / "result.json").read_text())["truth_error_m"]
    # the GNSS median is within ~1.5 m (3 sigma / sqrt(15) per axis, generously) of the truth
    assert abs(f["error_horizontal_m"] - truth_err["horizontal"]) < 1.5
    assert abs(f["error_vertical_m"] - truth_err["vertical"]) < 3.0
    assert rep["cep50_m"] == pytest.approx(f["error_horizontal_m"])
    assert f["range_to_horizon_m"] > 0 and f["relief_m"] > 100.0
    for name in (
        "fixes_map.png",
        "error_vs_range.png",
        "error_vs_relief.png",
        "error_cdf.png",
        "report.md",
    ):
        assert (rep_dir / name).is_file(), name
