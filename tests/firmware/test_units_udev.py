"""The systemd units and udev rules, parsed: what they promise, and that they agree with the
configs they point at. (systemd-analyze verify runs on the installed tree in
test_image_install.py; Debian bookworm's udev 252 has no `udevadm verify`, hence the parser.)
"""

from __future__ import annotations

import json
import re
import tomllib
from pathlib import Path

import pytest
from firmware_support import FIRMWARE

UNITS = FIRMWARE / "systemd"
RULES = FIRMWARE / "udev" / "90-horizon-nav.rules"
DEVICE_TOML = FIRMWARE / "image" / "rootfs" / "etc" / "horizon-nav" / "device.toml"


def parse_unit(path: Path) -> dict[str, dict[str, list[str]]]:
    """Sections -> key -> every value in order (systemd keys may repeat)."""
    out: dict[str, dict[str, list[str]]] = {}
    section = None
    for raw in path.read_text().splitlines():
        line = raw.strip()
        if not line or line.startswith(("#", ";")):
            continue
        if line.startswith("[") and line.endswith("]"):
            section = out.setdefault(line[1:-1], {})
            continue
        assert section is not None and "=" in line, f"{path.name}: {raw!r}"
        k, v = line.split("=", 1)
        section.setdefault(k.strip(), []).append(v.strip())
    return out


def _one(unit: dict[str, dict[str, list[str]]], section: str, key: str) -> str:
    values = unit[section][key]
    assert len(values) == 1, (key, values)
    return values[0]


@pytest.mark.parametrize("name", ["device", "zenohd", "gui"])
def test_hardened_as_the_appliance_user(name: str) -> None:
    u = parse_unit(UNITS / f"horizon-nav-{name}.service")
    s = u["Service"]
    assert _one(u, "Service", "User") == "horizon-nav"
    assert _one(u, "Service", "Group") == "horizon-nav"
    for key, value in (("NoNewPrivileges", "yes"), ("ProtectSystem", "strict"),
                       ("ProtectHome", "yes"), ("PrivateTmp", "yes"),
                       ("CapabilityBoundingSet", "")):  # fmt: skip
        assert _one(u, "Service", key) == value, key
    assert _one(u, "Service", "Restart") in ("on-failure", "always")
    assert "StartLimitIntervalSec" in u["Unit"] and "StartLimitBurst" in u["Unit"]
    assert "AmbientCapabilities" not in s or s["AmbientCapabilities"] == [""]
    assert _one(u, "Install", "WantedBy") == "multi-user.target"


def test_device_unit_notify_watchdog_and_devices() -> None:
    u = parse_unit(UNITS / "horizon-nav-device.service")
    assert _one(u, "Service", "Type") == "notify"
    assert _one(u, "Service", "NotifyAccess") == "main"
    assert _one(u, "Service", "WatchdogSec") == "30s"
    assert _one(u, "Service", "Restart") == "on-failure"
    exec_start = _one(u, "Service", "ExecStart").split()
    assert exec_start == ["/opt/horizon-nav/venv/bin/horizon-nav", "device", "--config",
                          "/etc/horizon-nav/device.toml"]  # fmt: skip
    assert _one(u, "Service", "ReadWritePaths") == "/var/lib/horizon-nav"
    storage = tomllib.loads(DEVICE_TOML.read_text())["storage"]["root"]
    assert storage.startswith("/var/lib/horizon-nav/")  # writable under ProtectSystem=strict
    assert set(_one(u, "Service", "SupplementaryGroups").split()) == {"gpio", "i2c", "video",
                                                                      "dialout"}  # fmt: skip
    assert _one(u, "Service", "DevicePolicy") == "closed"
    allowed = {v.split()[0] for v in u["Service"]["DeviceAllow"]}
    assert allowed == {
        "char-gpiochip",
        "char-i2c",
        "char-video4linux",
        "char-media",
        "char-dma_heap",
        "char-ttyAMA",
        "char-pps",
        "char-usb_device",
    }
    assert "MemoryDenyWriteExecute" not in u["Service"]  # numba's JIT
    assert "horizon-nav-zenohd.service" in _one(u, "Unit", "After").split()


def test_router_and_gui_use_the_loopback_door() -> None:
    router = json.loads(json.dumps(_router_listen()))
    tcp = [ep for ep in router if ep.startswith("tcp/")]
    assert tcp == ["tcp/127.0.0.1:7447"]
    z = parse_unit(UNITS / "horizon-nav-zenohd.service")
    assert _one(z, "Service", "ExecStart") == (
        "/usr/bin/zenohd --config /etc/horizon-nav/zenoh/device-router.json5"
    )
    assert "127.0.0.1/7447" in _one(z, "Service", "ExecStartPost")
    g = parse_unit(UNITS / "horizon-nav-gui.service")
    cmd = _one(g, "Service", "ExecStart").split()
    assert cmd[0] == "/usr/bin/cage" and "/usr/local/bin/horizon-gui" in cmd
    assert cmd[cmd.index("--connect") + 1] == tcp[0] and "--kiosk" in cmd
    assert _one(g, "Service", "PAMName") == "login"
    assert _one(g, "Service", "TTYPath") == "/dev/tty7"
    assert {"video", "render", "input"} <= set(_one(g, "Service", "SupplementaryGroups").split())
    device = tomllib.loads(DEVICE_TOML.read_text())["zenoh"]
    assert device["mode"] == "client" and device["listen"] == [] and device["connect"] == tcp


def _router_listen() -> list[str]:
    zenoh = pytest.importorskip("zenoh")
    conf = zenoh.Config.from_file(str(FIRMWARE / "zenoh" / "device-router.json5"))
    return list(json.loads(conf.get_json("listen/endpoints")))


# udev: KEY[{attr}] OP "value", comma separated.
_TOKEN = re.compile(r'\s*([A-Z_]+)(?:\{([^}]+)\})?\s*(==|!=|\+=|-=|:=|=)\s*"([^"]*)"\s*(,|$)')
_MATCH = {"SUBSYSTEM", "KERNEL", "ATTR", "ATTRS", "DRIVERS", "ENV", "ACTION"}
_ASSIGN = {"GROUP", "MODE", "SYMLINK", "OWNER", "TAG", "RUN"}


def parse_rules(path: Path) -> list[list[tuple[str, str | None, str, str]]]:
    rules = []
    for n, raw in enumerate(path.read_text().splitlines(), 1):
        line = raw.strip()
        if not line or line.startswith("#"):
            continue
        tokens, pos = [], 0
        while pos < len(line):
            m = _TOKEN.match(line, pos)
            assert m, f"{path.name}:{n}: cannot parse from {line[pos:]!r}"
            key, attr, op, value, _ = m.groups()
            if op in ("==", "!="):
                assert key in _MATCH, f"{path.name}:{n}: {key} is not a match key"
            else:
                assert key in _ASSIGN, f"{path.name}:{n}: {key}{op} is not an assignment"
            if key == "MODE":
                assert re.fullmatch(r"0[0-7]{3}", value), f"{path.name}:{n}: MODE {value}"
            tokens.append((key, attr, op, value))
            pos = m.end()
        assert any(op == "==" for _, _, op, _ in tokens), f"{path.name}:{n}: matches nothing"
        rules.append(tokens)
    return rules


def _assigned(rules: list[list[tuple[str, str | None, str, str]]], key: str,
              **match: str) -> set[str]:  # fmt: skip
    out = set()
    for r in rules:
        matches = {k: v for k, _a, op, v in r if op == "=="}
        if all(matches.get(k) == v for k, v in match.items()):
            out |= {v for k, _a, op, v in r if k == key and op in ("=", "+=")}
    return out


def test_udev_rules_parse_and_grant_the_groups() -> None:
    rules = parse_rules(RULES)
    assert _assigned(rules, "GROUP", SUBSYSTEM="gpio") == {"gpio"}
    assert _assigned(rules, "GROUP", SUBSYSTEM="i2c-dev") == {"i2c"}
    assert _assigned(rules, "GROUP", SUBSYSTEM="video4linux") == {"video"}
    assert _assigned(rules, "GROUP", SUBSYSTEM="media") == {"video"}
    assert _assigned(rules, "GROUP", SUBSYSTEM="dma_heap") == {"video"}
    assert _assigned(rules, "GROUP", SUBSYSTEM="tty", KERNEL="ttyAMA0") == {"dialout"}
    assert _assigned(rules, "SYMLINK", SUBSYSTEM="tty", KERNEL="ttyAMA0") == {"horizon-nav-gnss"}
    assert _assigned(rules, "SYMLINK", SUBSYSTEM="video4linux") == {"horizon-nav-camera"}
    assert _assigned(rules, "GROUP", SUBSYSTEM="usb") == {"video"}  # DepthAI 03e7
    # The groups granted are the user's (sysusers.d) and the device unit's.
    sysusers = (FIRMWARE / "image/rootfs/usr/lib/sysusers.d/horizon-nav.conf").read_text()
    members = {ln.split()[2] for ln in sysusers.splitlines() if ln.startswith("m ")}
    granted = {v for r in rules for k, _a, _op, v in r if k == "GROUP"}
    assert granted <= members


def test_udev_parser_rejects_bad_rules(tmp_path: Path) -> None:
    bad = tmp_path / "bad.rules"
    for text in ('SUBSYSTEM=="gpio", GROUP=="gpio"', 'SUBSYSTEM=="gpio" GROUP="gpio"',
                 'GROUP="gpio"', 'SUBSYSTEM=="tty", MODE="660"'):  # fmt: skip
        bad.write_text(text + "\n")
        with pytest.raises(AssertionError):
            parse_rules(bad)
