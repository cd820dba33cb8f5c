"""carrier_board/pinmap.csv agrees with the schematic, the device config and the overlay."""

from __future__ import annotations

import csv
import re
from pathlib import Path

import pytest

from horizon_nav.appliance.config import DeviceConfig

from .kicad import BOARD, ROOT, schematic_nets

PINMAP = BOARD / "pinmap.csv"
OVERLAY_DIR = ROOT / "firmware" / "overlay"
COLUMNS = ["signal", "bcm_gpio", "direction", "function", "consumer", "cm4_connector", "cm4_pin"]


def rows() -> list[dict[str, str]]:
    with PINMAP.open(newline="") as fh:
        return list(csv.DictReader(fh))


def gpio_of(signal: str) -> int:
    found = [int(r["bcm_gpio"]) for r in rows() if r["signal"] == signal and r["bcm_gpio"]]
    assert len(found) == 1, f"{signal}: expected one bcm_gpio row, got {found}"
    return found[0]


def test_columns_kept() -> None:
    with PINMAP.open(newline="") as fh:
        header = next(csv.reader(fh))
    assert header[: len(COLUMNS)] == COLUMNS


def test_every_row_has_cm4_pins_and_gpio_numbers_are_unique() -> None:
    seen: dict[int, str] = {}
    for r in rows():
        assert r["cm4_connector"] in ("J1", "J2"), r
        pins = [int(p) for p in r["cm4_pin"].split()]
        assert pins, r
        lo, hi = (1, 100) if r["cm4_connector"] == "J1" else (101, 200)
        assert all(lo <= p <= hi for p in pins), r
        if r["bcm_gpio"]:
            g = int(r["bcm_gpio"])
            assert g not in seen or seen[g] == r["signal"], (
                f"GPIO{g}: {seen.get(g)} and {r['signal']}"
            )
            seen[g] = r["signal"]


def test_pinmap_matches_schematic(tmp_path: Path) -> None:
    """Each listed CM4 pin carries the row's net on the schematic's CM4 connector symbols."""
    nets = schematic_nets(tmp_path)
    problems = []
    for r in rows():
        want = r.get("net") or r["signal"]
        for p in (int(x) for x in r["cm4_pin"].split()):
            ref, pin = ("J1", str(p)) if p <= 100 else ("J2", str(p - 100))
            got = nets.get((ref, pin))
            if got != want:
                problems.append(
                    f"{r['signal']}: CM4 pin {p} ({ref}.{pin}) on {got!r}, not {want!r}"
                )
    assert not problems, "\n".join(problems)


def test_pinmap_matches_device_config() -> None:
    cfg = DeviceConfig()
    assert cfg.button.line == gpio_of("BUTTON_LOCATE")
    assert cfg.indicator.led_line == gpio_of("LED_STATUS")
    assert cfg.indicator.led_error_line == gpio_of("LED_ERROR")
    assert cfg.indicator.buzzer_line == gpio_of("BUZZER")
    # the IMU sits on I2C1 (BCM GPIO2/3 = /dev/i2c-1) at 0x68 (AD0 to GND on the board)
    assert cfg.imu.i2c_bus == 1
    assert (gpio_of("I2C1_SDA"), gpio_of("I2C1_SCL")) == (2, 3)
    assert cfg.imu.i2c_address == 0x68
    # the GNSS connector is on UART0 (GPIO14/15), /dev/ttyAMA0
    assert cfg.gnss.serial_port == "/dev/ttyAMA0"
    assert (gpio_of("GNSS_TXD"), gpio_of("GNSS_RXD")) == (14, 15)


def _overlay() -> tuple[Path, str]:
    files = sorted(OVERLAY_DIR.glob("*.dts"))
    if not files:
        pytest.fail(f"no device-tree overlay in {OVERLAY_DIR} (the carrier overlay)")
    preferred = [f for f in files if "horizon-nav" in f.name]
    path = (preferred or files)[0]
    return path, re.sub(r"//[^\n]*|/\*.*?\*/", "", path.read_text(), flags=re.S)


def test_overlay_gpio_numbers_match_pinmap() -> None:
    path, text = _overlay()
    pins: set[int] = set()
    for m in re.finditer(r"brcm,pins\s*=\s*<([^>]*)>", text):
        pins |= {int(x, 0) for x in m.group(1).split()}
    pins |= {int(m.group(1), 0) for m in re.finditer(r"<&gpio\s+(\w+)", text)}
    assert pins, f"{path}: no brcm,pins / &gpio references found"
    known = {int(r["bcm_gpio"]): r["signal"] for r in rows() if r["bcm_gpio"]}
    unknown = sorted(p for p in pins if p not in known)
    assert not unknown, f"{path.name}: GPIOs {unknown} not in pinmap.csv"
    for signal in ("BUTTON_LOCATE", "LED_STATUS", "LED_ERROR", "BUZZER", "IMU_INT1"):
        assert gpio_of(signal) in pins, f"{path.name} lacks {signal} (GPIO{gpio_of(signal)})"


def test_overlay_imu_address_matches() -> None:
    path, text = _overlay()
    nodes = re.findall(r"imu@([0-9a-fA-F]+)", text)
    if nodes:
        assert {int(n, 16) for n in nodes} == {0x68}, f"{path.name}: IMU at {nodes}, not 0x68"
