"""The device configuration: one root dataclass built in layers.

1. the package defaults (the dataclasses below);
2. a TOML file (``/etc/horizon-nav/device.toml`` on the device, ``--config FILE``);
3. ``--set section.key=value`` overrides (the value parsed as TOML: ``--set imu.rate_hz=400``,
   ``--set device.id="unit-7"``).

Parsed and validated once (unknown sections or keys, wrong types and bad values are a
`ConfigError` naming the key, the layer it came from and what is allowed), then passed down
explicitly, embedded in every capture bundle (`to_dict`) and published on Zenoh (`to_toml`).
"""

from __future__ import annotations

import dataclasses
import hashlib
import re
import tomllib
import types
import typing
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

DEFAULT_PATH = Path("/etc/horizon-nav/device.toml")
SCHEMA_VERSION = 1


class ConfigError(ValueError):
    """A configuration layer is wrong; the message names the key and the layer."""


@dataclass(frozen=True)
class DeviceSection:
    id: str = "hn-0001"  # the Zenoh key segment (msgs.keys: lower-case letters, digits, -, _)
    body: str = "moon"  # moon | earth
    mode: str = "hardware"  # hardware | sim

    def validate(self) -> None:
        from horizon_nav.msgs.keys import InvalidKey, validate_device_id

        try:
            validate_device_id(self.id)
        except InvalidKey as exc:
            raise ValueError(f"device.id: {exc}") from None
        _choice("device.body", self.body, ("moon", "earth"))
        _choice("device.mode", self.mode, ("hardware", "sim"))


@dataclass(frozen=True)
class CameraSection:
    backend: str = "picamera2"  # picamera2 | v4l2 | depthai | sim | replay
    device: str = ""  # /dev/videoN for v4l2, a bundle directory for replay
    calibration: str = ""  # camera model file (JSON); empty: the paper's 1024^2 30 deg camera

    def validate(self) -> None:
        _choice("camera.backend", self.backend, ("picamera2", "v4l2", "depthai", "sim", "replay"))


@dataclass(frozen=True)
class ImuSection:
    backend: str = "icm42688"  # icm42688 | serial | depthai | sim | replay
    i2c_bus: int = 1
    i2c_address: int = 0x68
    serial_port: str = "/dev/ttyUSB0"  # an external serial IMU (USB adapter)
    baud: int = 921600
    rate_hz: float = 200.0
    sim_profile: str = "mems"  # mems | tactical
    # The sky calibration (horizon-nav calibrate-imu --out FILE); "": the one the device made
    # itself (the GUI's Calibrate screen: imu_calibration.json beside storage.root), if any,
    # else none, and the press takes the part's uncalibrated datasheet figures (a weak prior
    # for the MEMS part). A calibration on the device overwrites the file named here.
    calibration_file: str = ""

    def validate(self) -> None:
        _choice("imu.backend", self.backend, ("icm42688", "serial", "depthai", "sim", "replay"))
        _choice("imu.sim_profile", self.sim_profile, ("mems", "tactical"))
        if not 10.0 <= self.rate_hz <= 8000.0:
            raise ValueError("imu.rate_hz must be within 10..8000")
        if self.i2c_address not in (0x68, 0x69):
            raise ValueError("imu.i2c_address must be 0x68 or 0x69 (104 or 105) for the ICM-42688")


@dataclass(frozen=True)
class ButtonSection:
    backend: str = "gpiod"  # gpiod | keyboard | sim
    chip: str = "/dev/gpiochip0"
    line: int = 17
    debounce_ms: float = 30.0

    def validate(self) -> None:
        _choice("button.backend", self.backend, ("gpiod", "keyboard", "sim"))
        if not 0.0 <= self.debounce_ms <= 500.0:
            raise ValueError("button.debounce_ms must be within 0..500")


@dataclass(frozen=True)
class IndicatorSection:
    """Status LEDs and buzzer on GPIO lines (BCM numbers of the carrier board's pin map)."""

    backend: str = "gpio"  # gpio | sim
    chip: str = "/dev/gpiochip0"
    led_line: int = 27  # green status LED
    led_error_line: int | None = 23  # red error LED (None: not fitted)
    buzzer_line: int | None = 22  # active buzzer (None: not fitted)

    def validate(self) -> None:
        _choice("indicator.backend", self.backend, ("gpio", "sim"))
        lines = [x for x in (self.led_line, self.led_error_line, self.buzzer_line) if x is not None]
        if len(set(lines)) != len(lines) or any(not 0 <= x <= 53 for x in lines):
            raise ValueError("indicator lines must be distinct BCM GPIO numbers within 0..53")


@dataclass(frozen=True)
class GnssSection:
    backend: str = "none"  # none | nmea | sim (truth + noise, with --sim)
    serial_port: str = "/dev/ttyAMA0"  # the carrier board's GNSS connector (UART0)
    baud: int = 9600
    sim_sigma_horizontal_m: float = 1.5  # sim: 1-sigma per horizontal axis
    sim_sigma_vertical_m: float = 3.0

    def validate(self) -> None:
        _choice("gnss.backend", self.backend, ("none", "nmea", "sim"))
        if not (self.sim_sigma_horizontal_m >= 0.0 and self.sim_sigma_vertical_m >= 0.0):
            raise ValueError("gnss.sim_sigma_horizontal_m and sim_sigma_vertical_m must be >= 0")


@dataclass(frozen=True)
class BatterySection:
    """The battery monitor (MAX17048 fuel gauge + BQ25895 charger on I2C) and the clean
    shutdown on low battery: below ``shutdown_below_fraction`` for ``shutdown_after_readings``
    readings in a row (``poll_s`` apart), on battery, the device finishes or stops the press
    (``shutdown_grace_s`` for one in progress) and powers off; 0 disables it."""

    backend: str = "none"  # none | sim (with --sim) | max17048
    i2c_bus: int = 1
    fuel_gauge_address: int = 0x36  # the MAX17048's only address
    charger_address: int = 0x6A  # the BQ25895's only address
    shutdown_below_fraction: float = 0.05
    shutdown_after_readings: int = 3
    poll_s: float = 2.0
    shutdown_grace_s: float = 30.0
    sim_start_fraction: float = 0.9  # sim: the charge at start
    sim_capacity_wh: float = 12.0  # sim: the pack (4 W idle: 3 h)

    def validate(self) -> None:
        _choice("battery.backend", self.backend, ("none", "sim", "max17048"))
        if self.fuel_gauge_address != 0x36:
            raise ValueError("battery.fuel_gauge_address must be 0x36 (54): the MAX17048 "
                             "answers only there")  # fmt: skip
        if self.charger_address != 0x6A:
            raise ValueError("battery.charger_address must be 0x6a (106): the BQ25895 answers "
                             "only there")  # fmt: skip
        if not 0 <= self.i2c_bus <= 31:
            raise ValueError("battery.i2c_bus must be within 0..31 (/dev/i2c-N; the board: 1)")
        if not 0.0 <= self.shutdown_below_fraction <= 0.5:
            raise ValueError("battery.shutdown_below_fraction must be within 0..0.5 (a "
                             "fraction: 0.05 is 5 %; 0 disables the shutdown)")  # fmt: skip
        if not 1 <= self.shutdown_after_readings <= 100:
            raise ValueError("battery.shutdown_after_readings must be within 1..100")
        if not (0.1 <= self.poll_s <= 60.0 and 0.0 <= self.shutdown_grace_s <= 300.0):
            raise ValueError("battery.poll_s must be within 0.1..60 s and "
                             "battery.shutdown_grace_s within 0..300 s")  # fmt: skip
        if not (0.0 <= self.sim_start_fraction <= 1.0 and self.sim_capacity_wh > 0.0):
            raise ValueError("battery.sim_start_fraction must be within 0..1 and "
                             "battery.sim_capacity_wh > 0")  # fmt: skip


@dataclass(frozen=True)
class StorageSection:
    root: str = "/var/lib/horizon-nav/captures"
    max_bundles: int = 2000
    min_free_bytes: int = 256 * 1024 * 1024

    def validate(self) -> None:
        if self.max_bundles < 1 or self.min_free_bytes < 0:
            raise ValueError("storage.max_bundles must be >= 1 and min_free_bytes >= 0")


@dataclass(frozen=True)
class ZenohSection:
    mode: str = "peer"  # peer | client
    listen: tuple[str, ...] = ("tcp/127.0.0.1:7447",)
    connect: tuple[str, ...] = ()
    multicast_scouting: bool = False

    def validate(self) -> None:
        _choice("zenoh.mode", self.mode, ("peer", "client"))
        for ep in (*self.listen, *self.connect):
            if not re.fullmatch(r"(tcp|udp|tls|quic|ws|unixsock-stream)/.+", ep):
                raise ValueError(f"zenoh endpoint {ep!r} must look like tcp/HOST:PORT")


@dataclass(frozen=True)
class SolverSection:
    dem: tuple[str, ...] = ()  # DEM files, finest first
    solver: str = "tdlt"
    prior_lat_deg: float | None = None
    prior_lon_deg: float | None = None
    prior_sigma_m: float = 500.0
    # After the star image, guide the slew to the heading with the best predicted fix among
    # those whose horizon is far enough for the map and whose crests the Sun lights
    # (core.planning.far_view, .illumination; the Sun kept behind). Rendered presses
    # (`make bench-headings`): on GLD100 96.7 % available against 80 % facing away from the
    # Sun, half the HPL; on the built-in terrain 95 % either way, the median 4.1 against
    # 1.7 m. False: toward the stars' azimuth.
    advise_heading: bool = True
    # The map's height error (1 sigma, m) when known better than the press measures it from
    # the map's roughness (a survey-grade DTM); None: measured. 0: the map is the ground.
    map_sigma_m: float | None = None

    def validate(self) -> None:
        _choice("solver.solver", self.solver, ("tdlt", "epnp", "sqpnp"))
        if self.map_sigma_m is not None and not self.map_sigma_m >= 0.0:
            raise ValueError("solver.map_sigma_m must be >= 0 (or left out: measured)")
        if (self.prior_lat_deg is None) != (self.prior_lon_deg is None):
            raise ValueError("solver.prior_lat_deg and prior_lon_deg go together")
        if self.prior_lat_deg is not None and not -90.0 <= self.prior_lat_deg <= 90.0:
            raise ValueError("solver.prior_lat_deg must be within -90..90")
        if not self.prior_sigma_m > 0.0:
            raise ValueError("solver.prior_sigma_m must be > 0")


@dataclass(frozen=True)
class SimSection:
    lat_deg: float = 25.5
    lon_deg: float = 30.5
    utc: str = ""  # empty: the first sunlit time at the site
    seed: int = 0
    # The simulated device's IMU comes calibrated by a simulated sky session of its own unit
    # (as a real device is before use) unless imu.calibration_file names one; false: none.
    imu_calibrated: bool = True


@dataclass(frozen=True)
class DeviceConfig:
    device: DeviceSection = field(default_factory=DeviceSection)
    camera: CameraSection = field(default_factory=CameraSection)
    imu: ImuSection = field(default_factory=ImuSection)
    button: ButtonSection = field(default_factory=ButtonSection)
    indicator: IndicatorSection = field(default_factory=IndicatorSection)
    gnss: GnssSection = field(default_factory=GnssSection)
    battery: BatterySection = field(default_factory=BatterySection)
    storage: StorageSection = field(default_factory=StorageSection)
    zenoh: ZenohSection = field(default_factory=ZenohSection)
    solver: SolverSection = field(default_factory=SolverSection)
    sim: SimSection = field(default_factory=SimSection)

    def to_dict(self) -> dict[str, Any]:
        return {"schema_version": SCHEMA_VERSION, **dataclasses.asdict(self)}

    def to_toml(self) -> str:
        """The whole configuration as TOML (None values left out), loadable by `load`."""
        lines = [f"# horizon-nav device configuration, schema {SCHEMA_VERSION}"]
        for f in dataclasses.fields(self):
            lines.append(f"\n[{f.name}]")
            for k, v in dataclasses.asdict(getattr(self, f.name)).items():
                if v is not None:
                    lines.append(f"{k} = {_toml_value(v)}")
        return "\n".join(lines) + "\n"

    def digest(self) -> str:
        return hashlib.sha256(self.to_toml().encode()).hexdigest()[:16]


def _choice(key: str, value: str, allowed: tuple[str, ...]) -> None:
    if value not in allowed:
        raise ValueError(f"{key} must be one of {', '.join(allowed)}, got {value!r}")


def _toml_value(v: Any) -> str:
    if isinstance(v, bool):
        return "true" if v else "false"
    if isinstance(v, (int, float)):
        return repr(v)
    if isinstance(v, str):
        return '"' + v.replace("\\", "\\\\").replace('"', '\\"') + '"'
    if isinstance(v, (list, tuple)):
        return "[" + ", ".join(_toml_value(x) for x in v) + "]"
    raise TypeError(f"cannot write {type(v).__name__} to TOML")


def _coerce(key: str, value: Any, annotation: Any, layer: str) -> Any:
    """``value`` as the field's type, or a ConfigError."""
    hint = annotation
    origin = typing.get_origin(hint)
    if origin in (typing.Union, types.UnionType):
        args = [a for a in typing.get_args(hint) if a is not type(None)]
        if value is None:
            return None
        hint = args[0]
        origin = typing.get_origin(hint)
    if origin is tuple:
        if not isinstance(value, list):
            raise ConfigError(f"{layer}: {key} must be a list, got {value!r}")
        return tuple(_coerce(key, v, typing.get_args(hint)[0], layer) for v in value)
    if hint is float and isinstance(value, int) and not isinstance(value, bool):
        return float(value)
    if hint in (int, float, str, bool) and (
        not isinstance(value, hint) or (hint is int and isinstance(value, bool))
    ):
        raise ConfigError(f"{layer}: {key} must be {hint.__name__}, got {value!r}")
    return value


def _apply(cfg: DeviceConfig, data: dict[str, Any], layer: str) -> DeviceConfig:
    sections = {f.name: f for f in dataclasses.fields(cfg)}
    changes: dict[str, Any] = {}
    for name, values in data.items():
        if name not in sections:
            raise ConfigError(f"{layer}: unknown section [{name}]; sections are "
                              f"{', '.join(sections)}")  # fmt: skip
        if not isinstance(values, dict):
            raise ConfigError(f"{layer}: [{name}] must be a table of keys")
        section = changes.get(name, getattr(cfg, name))
        hints = typing.get_type_hints(type(section))
        fields = {f.name for f in dataclasses.fields(section)}
        kw = {}
        for k, v in values.items():
            if k not in fields:
                raise ConfigError(f"{layer}: unknown key {name}.{k}; [{name}] has "
                                  f"{', '.join(sorted(fields))}")  # fmt: skip
            kw[k] = _coerce(f"{name}.{k}", v, hints[k], layer)
        changes[name] = dataclasses.replace(section, **kw)
    return dataclasses.replace(cfg, **changes)


def parse_set(item: str) -> dict[str, Any]:
    """``section.key=value`` (value in TOML syntax; a bare word is taken as a string)."""
    if "=" not in item or "." not in item.split("=", 1)[0]:
        raise ConfigError(f"--set {item!r}: expected section.key=value (e.g. imu.rate_hz=400)")
    path, raw = item.split("=", 1)
    section, key = path.strip().split(".", 1)
    try:
        value = tomllib.loads(f"v = {raw.strip()}")["v"]
    except tomllib.TOMLDecodeError:
        value = raw.strip()  # device.id=unit-7 without quotes
    return {section: {key: value}}


def load(path: Path | None = None, overrides: list[str] | tuple[str, ...] = (),
         *, base: DeviceConfig | None = None) -> DeviceConfig:  # fmt: skip
    """Defaults (or ``base``), then the TOML file at ``path`` (None: none), then overrides."""
    cfg = base or DeviceConfig()
    if path is not None:
        try:
            data = tomllib.loads(Path(path).read_text(encoding="utf-8"))
        except FileNotFoundError:
            raise ConfigError(f"config file {path} not found (default {DEFAULT_PATH})") from None
        except tomllib.TOMLDecodeError as exc:
            raise ConfigError(f"{path}: not valid TOML: {exc}") from exc
        except OSError as exc:
            raise ConfigError(f"{path}: cannot read it: {exc}") from exc
        data.pop("schema_version", None)
        cfg = _apply(cfg, data, str(path))
    for item in overrides:
        cfg = _apply(cfg, parse_set(item), f"--set {item}")
    for f in dataclasses.fields(cfg):
        section = getattr(cfg, f.name)
        check = getattr(section, "validate", None)
        if check is not None:
            try:
                check()
            except ValueError as exc:
                raise ConfigError(str(exc)) from None
    return cfg
