"""Layered device configuration: defaults, a TOML file, --set overrides, clear errors."""

from __future__ import annotations

from pathlib import Path

import pytest

from horizon_nav.appliance.config import ConfigError, DeviceConfig, load, parse_set


def test_defaults_are_valid_and_round_trip_through_toml(tmp_path: Path) -> None:
    cfg = load()
    assert cfg == DeviceConfig()
    f = tmp_path / "device.toml"
    f.write_text(cfg.to_toml())
    assert load(f) == cfg
    assert load(f).digest() == cfg.digest()


def test_layers_apply_in_order(tmp_path: Path) -> None:
    f = tmp_path / "device.toml"
    f.write_text(
        '[imu]\nbackend = "serial"\nrate_hz = 400\n[zenoh]\nconnect = ["tcp/10.0.0.2:7447"]\n'
    )
    cfg = load(f, ["imu.rate_hz=800", "device.id=unit-7", "solver.dem=['a.tif', 'b.tif']"])
    assert cfg.imu.backend == "serial" and cfg.imu.rate_hz == 800.0
    assert isinstance(cfg.imu.rate_hz, float)
    assert cfg.device.id == "unit-7" and cfg.zenoh.connect == ("tcp/10.0.0.2:7447",)
    assert cfg.solver.dem == ("a.tif", "b.tif")
    assert cfg.camera == DeviceConfig().camera  # untouched sections keep their defaults
    other = load(f, ["imu.rate_hz=800"])
    assert other.digest() != load(f).digest()


@pytest.mark.parametrize(
    ("text", "sets", "match"),
    [
        ("[imu]\nratehz = 400\n", [], r"unknown key imu\.ratehz; \[imu\] has .*rate_hz"),
        ("[lidar]\nx = 1\n", [], r"unknown section \[lidar\]"),
        ("[imu]\nrate_hz = 'fast'\n", [], r"imu\.rate_hz must be float"),
        ("", ["imu.backend=bmi088"], r"imu\.backend must be one of icm42688"),
        ("", ["device.id=bad id!"], r"device\.id: "),
        ("", ["zenoh.listen=['localhost:7447']"], r"must look like tcp/HOST:PORT"),
        ("", ["solver.prior_lat_deg=25.0"], r"go together"),
        ("", ["solver.map_sigma_m=-1.0"], r"solver\.map_sigma_m must be >= 0"),
        ("", ["imurate=5"], r"expected section\.key=value"),
        ("[imu\n", [], r"not valid TOML"),
    ],
)
def test_bad_configuration_names_the_key_and_layer(
    tmp_path: Path, text: str, sets: list[str], match: str
) -> None:
    f = tmp_path / "device.toml"
    f.write_text(text)
    with pytest.raises(ConfigError, match=match):
        load(f, sets)


def test_a_missing_file_is_a_clear_error(tmp_path: Path) -> None:
    with pytest.raises(ConfigError, match="not found"):
        load(tmp_path / "nope.toml")


def test_parse_set_values_are_toml() -> None:
    assert parse_set("imu.rate_hz=400") == {"imu": {"rate_hz": 400}}
    assert parse_set("zenoh.multicast_scouting=true") == {"zenoh": {"multicast_scouting": True}}
    assert parse_set("device.id=unit-7") == {"device": {"id": "unit-7"}}
