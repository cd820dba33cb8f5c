"""The device-tree overlay and the config.txt include, against the pin map and the config.

The overlay is compiled with dtc (warnings are failures) and read back from the .dtbo with
fdtget, so what is checked is what the firmware loads.
"""

from __future__ import annotations

import csv
import subprocess
from pathlib import Path

import pytest
from firmware_support import FIRMWARE, require_tool

from horizon_nav.appliance.config import DeviceConfig

DTS = FIRMWARE / "overlay" / "horizon-nav.dts"
BOOT_TXT = FIRMWARE / "boot" / "horizon-nav.txt"
PINMAP = FIRMWARE.parent / "carrier_board" / "pinmap.csv"
OV = "/fragment@0/__overlay__"


def _pins() -> dict[str, int]:
    """The pin map's GPIO rows (power, lanes and the module's own pins have no BCM number)."""
    with PINMAP.open(newline="") as f:
        return {row["signal"]: int(row["bcm_gpio"]) for row in csv.DictReader(f)
                if row["bcm_gpio"].strip()}  # fmt: skip


@pytest.fixture(scope="module")
def dtbo(tmp_path_factory: pytest.TempPathFactory) -> Path:
    dtc = require_tool("dtc", "device-tree-compiler")
    out = tmp_path_factory.mktemp("dtbo") / "horizon-nav.dtbo"
    r = subprocess.run([dtc, "-@", "-I", "dts", "-O", "dtb", "-o", str(out), str(DTS)],
                       capture_output=True, text=True, timeout=30)  # fmt: skip
    assert r.returncode == 0, r.stderr
    assert r.stderr == "", f"dtc warnings:\n{r.stderr}"
    return out


def _get(dtbo: Path, node: str, prop: str, kind: str = "u") -> list[str]:
    fdtget = require_tool("fdtget", "device-tree-compiler")
    r = subprocess.run([fdtget, "-t", kind, str(dtbo), node, prop], capture_output=True,
                       text=True, timeout=10, check=True)  # fmt: skip
    return r.stdout.split()


def test_overlay_targets_and_symbols(dtbo: Path) -> None:
    fixups = _get(dtbo, "/__fixups__", "gpio", "s") + _get(dtbo, "/__fixups__", "i2c_arm", "s")
    assert any(f.startswith("/fragment@0:target") for f in fixups)
    assert any(f.startswith("/fragment@1:target") for f in fixups)
    assert _get(dtbo, "/", "compatible", "s") == ["brcm,bcm2711"]


def test_pads_match_the_pin_map_and_the_device_config(dtbo: Path) -> None:
    pins, cfg = _pins(), DeviceConfig()
    button = [int(x) for x in _get(dtbo, f"{OV}/horizon_nav_button", "brcm,pins")]
    assert button == [pins["BUTTON_LOCATE"]] == [cfg.button.line]
    assert _get(dtbo, f"{OV}/horizon_nav_button", "brcm,function") == ["0"]  # input
    assert _get(dtbo, f"{OV}/horizon_nav_button", "brcm,pull") == ["2"]  # pull-up
    outs = [int(x) for x in _get(dtbo, f"{OV}/horizon_nav_outputs", "brcm,pins")]
    ind = cfg.indicator
    assert outs == [pins["LED_STATUS"], pins["LED_ERROR"], pins["BUZZER"]]
    assert outs == [ind.led_line, ind.led_error_line, ind.buzzer_line]
    assert _get(dtbo, f"{OV}/horizon_nav_outputs", "brcm,function") == ["1"]  # output
    assert _get(dtbo, f"{OV}/horizon_nav_outputs", "brcm,pull") == ["0", "0", "0"]
    imu = [int(x) for x in _get(dtbo, f"{OV}/horizon_nav_imu_int", "brcm,pins")]
    assert imu == [pins["IMU_INT1"]]
    assert _get(dtbo, f"{OV}/horizon_nav_imu_int", "brcm,pull") == ["0"]  # push-pull: no pull


def test_lines_are_named_by_the_pin_map(dtbo: Path) -> None:
    names = _get(dtbo, OV, "gpio-line-names", "s")
    assert len(names) == 58  # every BCM2711 line, or the kernel ignores the property
    for signal, bcm in _pins().items():
        if not signal.startswith("I2C1_"):
            assert names[bcm] == signal, (bcm, names[bcm], signal)
    assert names[2:4] == ["I2C1_SDA", "I2C1_SCL"]


def test_no_kernel_driver_claims_the_userspace_devices() -> None:
    """gpio-keys / gpio-leds would take the lines, inv_icm42600 the IMU: none may bind."""
    text = DTS.read_text()
    code = "\n".join(line.split("//")[0] for line in text.splitlines())
    assert "gpio-keys" not in code and "gpio-leds" not in code and "gpio-hog" not in code


def test_imu_node_is_disabled_on_i2c1_at_400khz(dtbo: Path) -> None:
    cfg = DeviceConfig().imu
    i2c = "/fragment@1/__overlay__"
    assert _get(dtbo, i2c, "clock-frequency") == ["400000"]
    imu = f"{i2c}/imu@{cfg.i2c_address:x}"
    assert _get(dtbo, imu, "reg") == [str(cfg.i2c_address)]
    assert _get(dtbo, imu, "status", "s") == ["disabled"]
    assert _get(dtbo, imu, "interrupts")[0] == str(_pins()["IMU_INT1"])
    assert cfg.i2c_bus == 1  # i2c_arm is I2C1 (GPIO2/3) on the CM4


def _boot_lines() -> list[str]:
    return [ln.strip() for ln in BOOT_TXT.read_text().splitlines()
            if ln.strip() and not ln.lstrip().startswith("#")]  # fmt: skip


def test_config_txt_include() -> None:
    lines = _boot_lines()
    pins = _pins()
    for needed in ("dtoverlay=vc4-kms-v3d", "dtoverlay=vc4-kms-dsi-7inch", "dtoverlay=imx477",
                   "camera_auto_detect=0", "display_auto_detect=0", "dtparam=i2c_arm=on",
                   "dtparam=i2c_arm_baudrate=400000", "enable_uart=1", "dtoverlay=disable-bt",
                   f"dtoverlay=pps-gpio,gpiopin={pins['GNSS_PPS']}", "dtparam=watchdog=on",
                   "dtoverlay=horizon-nav", "otg_mode=1"):  # fmt: skip
        assert needed in lines, needed
    # The firmware's pad settings agree with the overlay.
    assert f"gpio={pins['BUTTON_LOCATE']}=ip,pu" in lines
    assert f"gpio={pins['IMU_INT1']}=ip,pn" in lines
    outs = sorted([pins["LED_STATUS"], pins["LED_ERROR"], pins["BUZZER"]])
    assert f"gpio={','.join(map(str, outs))}=op,dl" in lines
    # otg_mode is a CM4 setting: under [cm4], and the file ends back in [all].
    sections = [ln for ln in lines if ln.startswith("[")]
    assert lines.index("otg_mode=1") > lines.index("[cm4]") and sections[-1] == "[all]"
    # Each dtoverlay once: a second vc4-kms-v3d would be applied twice.
    overlays = [ln.split(",")[0] for ln in lines if ln.startswith("dtoverlay=")]
    assert len(overlays) == len(set(overlays))


def test_gnss_uart_matches_the_config() -> None:
    pins = _pins()
    assert (pins["GNSS_TXD"], pins["GNSS_RXD"]) == (14, 15)  # UART0: the PL011 on 14/15
    assert DeviceConfig().gnss.serial_port == "/dev/ttyAMA0"
