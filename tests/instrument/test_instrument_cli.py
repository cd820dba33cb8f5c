"""`horizon-nav hw ...` end to end through cli.main."""

from __future__ import annotations

import json

import pytest

from horizon_nav.cli import main


def test_hw_optics_json(capsys: pytest.CaptureFixture[str]) -> None:
    assert main(["hw", "optics", "--json"]) == 0
    rep = json.loads(capsys.readouterr().out)
    o = rep["optics"]
    assert o["sensor"] == "rpi_hq" and o["lens"] == "fujinon_hf12.5ha_1b"
    assert o["hfov_deg"] == pytest.approx(28.23, abs=0.01)
    assert o["ifov_urad"] == pytest.approx(124.0)
    assert o["lens_covers_sensor"] == "True"
    assert rep["budget"]["median_horizontal_m"] > 0
    assert rep["validation"]["measured_over_model"] > 0


def test_hw_optics_text_and_options(capsys: pytest.CaptureFixture[str]) -> None:
    argv = [
        "hw",
        "optics",
        "--lens",
        "fujinon_hf35ha_1b",
        "--binning",
        "2",
        "--exposure-s",
        "0.5",
        "--sky-mag-arcsec2",
        "21",
    ]
    assert main(argv) == 0
    out = capsys.readouterr().out
    assert "2028 x 1520 px" in out and "35 mm" in out and "sky 21" in out


def test_hw_unknown_sensor(capsys: pytest.CaptureFixture[str]) -> None:
    assert main(["hw", "optics", "--sensor", "nope"]) == 2
    err = capsys.readouterr().err
    assert "unknown sensor 'nope'" in err and "rpi_hq" in err


def test_hw_bom_and_tradestudy(capsys: pytest.CaptureFixture[str]) -> None:
    assert main(["hw", "bom", "--json"]) == 0
    b = json.loads(capsys.readouterr().out)
    assert b["total_usd"] == pytest.approx(sum(x["extended_usd"] for x in b["lines"]), abs=0.01)
    assert b["price_date"] == "2026-12"
    assert main(["hw", "bom"]) == 0
    assert "TOTAL" in capsys.readouterr().out
    assert main(["hw", "tradestudy", "--json"]) == 0
    t = json.loads(capsys.readouterr().out)
    assert t["compute_ranked"][0] == "rpi_cm4" and len(t["combinations"]) == 6
