"""The device router's TLS and access control, on loopback, with certificates made here.

The committed configs (firmware/zenoh/*.json5) are loaded as they are; only the certificate
paths (under /etc/horizon-nav/tls/ on the device) and the ports are replaced. The router runs
in this process (the eclipse-zenoh package in router mode: zenohd itself is not installed
here), the device side is the real `Telemetry` with the [zenoh] section the image installs.
"""

from __future__ import annotations

import json
import socket
import subprocess
import time
import tomllib
from collections.abc import Callable, Iterator
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import pytest
from firmware_support import FIRMWARE, require_tool

from horizon_nav.appliance.config import ZenohSection
from horizon_nav.appliance.telemetry import Telemetry
from horizon_nav.msgs.convert import make_header
from horizon_nav.msgs.encoding import encode
from horizon_nav.msgs.keys import Stream
from horizon_nav.msgs.v1 import messages_pb2 as pb

zenoh = pytest.importorskip("zenoh")

DEVICE = "hn-test"
ROUTER = FIRMWARE / "zenoh" / "device-router.json5"
GROUND = FIRMWARE / "zenoh" / "ground-station.json5"
DEVICE_TOML = FIRMWARE / "image" / "rootfs" / "etc" / "horizon-nav" / "device.toml"
TLS_DIR = "/etc/horizon-nav/tls/"


def _free_port() -> int:
    with socket.socket() as s:
        s.bind(("127.0.0.1", 0))
        return int(s.getsockname()[1])


def _wait(cond: Callable[[], bool], timeout_s: float = 3.0, poke: Callable[[], Any] | None = None,
          ) -> bool:  # fmt: skip
    """Until ``cond`` holds (calling ``poke`` each round: declarations take a moment)."""
    end = time.monotonic() + timeout_s
    while time.monotonic() < end:
        if poke is not None:
            poke()
        if cond():
            return True
        time.sleep(0.05)
    return cond()


@dataclass(frozen=True)
class Pki:
    dir: Path
    rogue: Path  # another CA, its own "horizon-ground"


@pytest.fixture(scope="module")
def pki(tmp_path_factory: pytest.TempPathFactory) -> Pki:
    require_tool("openssl", "openssl")
    d = tmp_path_factory.mktemp("tls")
    rogue = d / "rogue"
    script = str(FIRMWARE / "tls" / "make-certs.sh")
    for args in (
        ["ca", d], ["device", d, DEVICE, "localhost", "127.0.0.1"],
        ["client", d, "horizon-ground"], ["client", d, "horizon-observer"],
        ["client", d, "intruder"], ["ca", rogue], ["client", rogue, "horizon-ground"],
    ):  # fmt: skip
        subprocess.run([script, *map(str, args)], check=True, capture_output=True, timeout=30)
    return Pki(d, rogue)


def _ins(conf: Any, path: str, value: Any) -> None:
    conf.insert_json5(path, json.dumps(value))


@dataclass
class Router:
    session: Any
    tcp: str
    tls: str


@pytest.fixture(scope="module")
def router(pki: Pki) -> Iterator[Router]:
    conf = zenoh.Config.from_file(str(ROUTER))
    tcp, tls = f"tcp/127.0.0.1:{_free_port()}", f"tls/127.0.0.1:{_free_port()}"
    _ins(conf, "listen/endpoints", [tcp, tls])
    _ins(conf, "transport/link/tls/root_ca_certificate", str(pki.dir / "ca.pem"))
    _ins(conf, "transport/link/tls/listen_certificate", str(pki.dir / f"{DEVICE}.pem"))
    _ins(conf, "transport/link/tls/listen_private_key", str(pki.dir / f"{DEVICE}.key"))
    session = zenoh.open(conf)
    yield Router(session, tcp, tls)
    session.close()


def _client(pki_dir: Path, cn: str | None, endpoint: str) -> Any:
    """A ground-station session from the committed config, with this certificate (or none)."""
    conf = zenoh.Config.from_file(str(GROUND))
    _ins(conf, "connect/endpoints", [endpoint])
    # Fail fast here: the committed config retries forever (a device out of range).
    _ins(conf, "connect/timeout_ms", 2000)
    _ins(conf, "connect/exit_on_failure", True)
    _ins(conf, "transport/link/tls/root_ca_certificate", str(pki_dir / "ca.pem"))
    if cn is None:
        _ins(conf, "transport/link/tls/enable_mtls", False)
        _ins(conf, "transport/link/tls/connect_certificate", None)
        _ins(conf, "transport/link/tls/connect_private_key", None)
    else:
        _ins(conf, "transport/link/tls/connect_certificate", str(pki_dir / f"{cn}.pem"))
        _ins(conf, "transport/link/tls/connect_private_key", str(pki_dir / f"{cn}.key"))
    return zenoh.open(conf)


def _local(endpoint: str) -> Any:
    """A local process (the GUI) on the loopback TCP door."""
    conf = zenoh.Config()
    _ins(conf, "mode", "client")
    _ins(conf, "connect/endpoints", [endpoint])
    _ins(conf, "scouting/multicast/enabled", False)
    return zenoh.open(conf)


@pytest.fixture
def device(router: Router) -> Iterator[Telemetry]:
    """The device service's Telemetry, with the [zenoh] section the image installs."""
    section = tomllib.loads(DEVICE_TOML.read_text())["zenoh"]
    port = router.tcp.rsplit(":", 1)[1]
    connect = tuple(ep.replace(":7447", f":{port}") for ep in section["connect"])
    tel = Telemetry(ZenohSection(mode=section["mode"], listen=tuple(section["listen"]),
                                 connect=connect), DEVICE)  # fmt: skip
    yield tel
    tel.close()


def _state(seq: int) -> pb.State:
    return pb.State(header=make_header(DEVICE, seq, 1_800_000_000_000_000_000 + seq),
                    state=pb.CAPTURE_STATE_IDLE)  # fmt: skip


def _put_locate(session: Any, request_id: str) -> None:
    msg = pb.Locate(header=make_header("ground-1", 1, 1_800_000_000_000_000_000),
                    request_id=request_id)  # fmt: skip
    payload, enc = encode(msg)
    session.put(f"horizon_nav/{DEVICE}/cmd/locate", payload, encoding=zenoh.Encoding(enc))


def _commands(tel: Telemetry) -> list[str]:
    out = []
    while not tel.commands.empty():
        out.append(tel.commands.get_nowait().message.request_id)
    return out


class Inbox:
    def __init__(self, session: Any, key: str) -> None:
        self.keys: list[str] = []
        self.sub = session.declare_subscriber(key, lambda s: self.keys.append(str(s.key_expr)))


def test_committed_configs_use_the_device_tls_paths() -> None:
    router = json.loads(zenoh.Config.from_file(str(ROUTER)).get_json("transport/link/tls"))
    ground = json.loads(zenoh.Config.from_file(str(GROUND)).get_json("transport/link/tls"))
    for tls in (router, ground):
        assert tls["enable_mtls"] is True
        paths = [v for k, v in tls.items() if k.endswith(("certificate", "private_key")) and v]
        assert len(paths) == 3 and all(p.startswith(TLS_DIR) for p in paths), paths
    acl = json.loads(zenoh.Config.from_file(str(ROUTER)).get_json("access_control"))
    assert acl["enabled"] is True and acl["default_permission"] == "deny"
    listen = json.loads(zenoh.Config.from_file(str(ROUTER)).get_json("listen/endpoints"))
    # Plain TCP only on loopback: the "local" subject relies on it.
    assert [ep for ep in listen if ep.startswith("tcp/")] == ["tcp/127.0.0.1:7447"]


def test_ground_station_gets_data_and_its_commands_arrive(pki: Pki, router: Router,
                                                          device: Telemetry) -> None:  # fmt: skip
    ground = _client(pki.dir, "horizon-ground", router.tls)
    try:
        inbox = Inbox(ground, f"horizon_nav/{DEVICE}/**")
        seq = iter(range(1, 10_000))
        assert _wait(lambda: bool(inbox.keys),
                     poke=lambda: device.publish(Stream.STATE, _state(next(seq))))  # fmt: skip
        assert inbox.keys[0] == f"horizon_nav/{DEVICE}/state"
        # The late joiner's query, answered by the device's queryable through the router.
        replies = list(ground.get(f"horizon_nav/{DEVICE}/**", timeout=2.0))
        assert [str(r.ok.key_expr) for r in replies if r.ok is not None] == [
            f"horizon_nav/{DEVICE}/state"
        ]
        got: list[str] = []
        assert _wait(lambda: "g1" in got, poke=lambda: (_put_locate(ground, "g1"),
                                                        got.extend(_commands(device))))  # fmt: skip
    finally:
        ground.close()


def test_the_local_gui_may_command(router: Router, device: Telemetry) -> None:
    gui = _local(router.tcp)
    try:
        got: list[str] = []
        assert _wait(
            lambda: "gui" in got,
            poke=lambda: (_put_locate(gui, "gui"), got.extend(_commands(device))),
        )
    finally:
        gui.close()


@pytest.mark.parametrize("cn", ["horizon-observer", "intruder"])
def test_other_common_names_cannot_command(pki: Pki, router: Router, device: Telemetry,
                                           cn: str) -> None:  # fmt: skip
    """Signed by the CA, connected, but not the ground station: its puts never arrive.

    The observer may still watch (its subscription gets data); an unknown name gets nothing.
    """
    ground = _client(pki.dir, "horizon-ground", router.tls)
    other = _client(pki.dir, cn, router.tls)
    try:
        # Its own puts reach its own subscribers locally: watch the device's stream only.
        watch = Inbox(other, f"horizon_nav/{DEVICE}/state")
        seq = iter(range(1, 10_000))
        got: list[str] = []

        def poke() -> None:
            device.publish(Stream.STATE, _state(next(seq)))
            _put_locate(other, f"from-{cn}")
            _put_locate(ground, "control")  # the same router path, allowed: a live control
            got.extend(_commands(device))

        assert _wait(lambda: "control" in got, poke=poke)
        _wait(lambda: False, timeout_s=1.0, poke=poke)  # a second more of both
        assert f"from-{cn}" not in got
        if cn == "horizon-observer":
            assert watch.keys, "the observer should receive the device's data"
        else:
            assert not watch.keys, "an unknown common name must receive nothing"
    finally:
        other.close()
        ground.close()


@pytest.mark.parametrize("who", ["other-ca", "no-cert"])
def test_clients_without_a_ca_certificate_cannot_connect(pki: Pki, router: Router,
                                                         who: str) -> None:  # fmt: skip
    # Its own CA signed a "horizon-ground": the router's mTLS check refuses it (and the
    # client, trusting only its CA, refuses the router).
    pki_dir, cn = (pki.rogue, "horizon-ground") if who == "other-ca" else (pki.dir, None)
    start = time.monotonic()
    with pytest.raises(zenoh.ZError):
        _client(pki_dir, cn, router.tls).close()
    assert time.monotonic() - start < 10.0


def test_plain_tcp_cannot_use_the_tls_door(router: Router) -> None:
    conf = zenoh.Config()
    _ins(conf, "mode", "client")
    _ins(conf, "connect/endpoints", ["tcp/" + router.tls.split("/", 1)[1]])
    _ins(conf, "connect/timeout_ms", 2000)
    _ins(conf, "scouting/multicast/enabled", False)
    with pytest.raises(zenoh.ZError):
        zenoh.open(conf).close()
