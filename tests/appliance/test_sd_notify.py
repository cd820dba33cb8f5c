"""sd_notify: the datagrams systemd would read, on a socket of the test's own."""

from __future__ import annotations

import os
import socket
from collections.abc import Iterator
from pathlib import Path

import pytest

from horizon_nav.appliance.sd_notify import Notifier


@pytest.fixture
def listener(tmp_path: Path) -> Iterator[tuple[socket.socket, str]]:
    path = str(tmp_path / "notify.sock")
    sock = socket.socket(socket.AF_UNIX, socket.SOCK_DGRAM)
    sock.bind(path)
    sock.settimeout(2.0)
    yield sock, path
    sock.close()


def _read(sock: socket.socket) -> str:
    return sock.recv(4096).decode()


def test_without_notify_socket_everything_is_a_no_op() -> None:
    n = Notifier({})
    assert not n.enabled
    assert not n.ready() and not n.watchdog() and not n.stopping() and not n.status("x")


def test_ready_status_stopping_arrive_as_datagrams(listener: tuple[socket.socket, str]) -> None:
    sock, path = listener
    n = Notifier({"NOTIFY_SOCKET": path})
    assert n.ready("serving hn-0001")
    assert _read(sock) == "READY=1\nSTATUS=serving hn-0001"
    assert n.status("capturing")
    assert _read(sock) == "STATUS=capturing"
    assert n.stopping()
    assert _read(sock) == "STOPPING=1"
    n.close()


def test_abstract_socket_names(tmp_path: Path) -> None:
    name = f"horizon-nav-test-{os.getpid()}-{tmp_path.name}"
    sock = socket.socket(socket.AF_UNIX, socket.SOCK_DGRAM)
    sock.bind("\0" + name)
    sock.settimeout(2.0)
    try:
        assert Notifier({"NOTIFY_SOCKET": "@" + name}).ready()
        assert _read(sock) == "READY=1"
    finally:
        sock.close()


def test_watchdog_pings_at_half_the_timeout(listener: tuple[socket.socket, str]) -> None:
    sock, path = listener
    n = Notifier({"NOTIFY_SOCKET": path, "WATCHDOG_USEC": "30000000"})
    assert n.watchdog_s == 15.0
    assert n.watchdog(now=100.0)
    assert _read(sock) == "WATCHDOG=1"
    assert not n.watchdog(now=114.9)  # too soon: nothing sent
    assert n.watchdog(now=115.0)
    assert _read(sock) == "WATCHDOG=1"
    sock.settimeout(0.05)
    with pytest.raises(TimeoutError):
        sock.recv(4096)


@pytest.mark.parametrize(
    ("env", "expected"),
    [
        ({"WATCHDOG_USEC": "0"}, None),
        ({"WATCHDOG_USEC": "junk"}, None),
        ({"WATCHDOG_USEC": "2000000", "WATCHDOG_PID": "1"}, None),  # meant for another process
        ({"WATCHDOG_USEC": "2000000", "WATCHDOG_PID": str(os.getpid())}, 1.0),
    ],
)
def test_watchdog_interval_from_the_environment(env: dict[str, str],
                                                expected: float | None) -> None:  # fmt: skip
    assert Notifier({"NOTIFY_SOCKET": "/nonexistent", **env}).watchdog_s == expected


def test_a_vanished_socket_is_logged_not_raised(tmp_path: Path) -> None:
    n = Notifier({"NOTIFY_SOCKET": str(tmp_path / "gone.sock")})
    assert n.enabled and not n.ready()


def test_serve_says_ready_pings_the_watchdog_and_says_stopping(
    listener: tuple[socket.socket, str], monkeypatch: pytest.MonkeyPatch
) -> None:
    """The service loop under a Type=notify unit with WatchdogSec= (a stub runner, no Zenoh)."""
    import threading
    from types import SimpleNamespace

    from horizon_nav.appliance.config import DeviceConfig
    from horizon_nav.appliance.service import TelemetryPublisher, serve

    sock, path = listener
    monkeypatch.setenv("NOTIFY_SOCKET", path)
    monkeypatch.setenv("WATCHDOG_USEC", "100000")  # a ping every 50 ms
    monkeypatch.delenv("WATCHDOG_PID", raising=False)
    stop = threading.Event()
    polls = []

    def poll(events: object = None) -> None:
        polls.append(1)
        if len(polls) >= 30:  # about 0.3 s of loop
            stop.set()

    runner = SimpleNamespace(state=None, poll=poll, recorder=None,
                             setup=SimpleNamespace(imu_sensor="sim"))  # fmt: skip
    pub = TelemetryPublisher(None, "hn-0001", SimpleNamespace(now_ns=lambda: 0), "moon")
    serve(runner, pub, None, DeviceConfig(), stop, warm_up=False)  # type: ignore[arg-type]
    got = _drain(sock)
    assert got[0] == "READY=1\nSTATUS=serving hn-0001"
    assert got[-1] == "STOPPING=1"
    assert got[1] == "WATCHDOG=1" and got.count("WATCHDOG=1") >= 3


def test_the_loop_survives_an_exception_and_says_ready_only_after_the_warm_up(
    listener: tuple[socket.socket, str], monkeypatch: pytest.MonkeyPatch
) -> None:
    """READY=1 comes after the warm-up's STATUS lines; a poll that raises is handed to
    `fail_internal` and the loop goes on."""
    import threading
    import time
    from types import SimpleNamespace

    from horizon_nav.appliance.capture.machine import warming_state
    from horizon_nav.appliance.config import DeviceConfig
    from horizon_nav.appliance.service import TelemetryPublisher, serve

    sock, path = listener
    monkeypatch.setenv("NOTIFY_SOCKET", path)
    stop = threading.Event()
    polls: list[object] = []
    failed: list[str] = []

    class Runner:
        state = warming_state(0)
        recorder = None
        setup = SimpleNamespace(imu_sensor="sim")

        def begin_warming(self) -> None:
            pass

        def warm_up(self, progress):  # type: ignore[no-untyped-def]
            progress(1, 2, "compiling horizon sweep")
            time.sleep(0.1)

        def poll(self, events=None):  # type: ignore[no-untyped-def]
            polls.append(events)
            for ev in events or []:
                if getattr(ev, "what", None):
                    self.state = SimpleNamespace(warm_up=ev)
            if len(polls) == 3:
                raise RuntimeError("a bug in the loop")
            if len(polls) >= 40:
                stop.set()

        def fail_internal(self, stage: str, exc: BaseException) -> None:
            failed.append(f"{stage}: {exc}")

    pub = TelemetryPublisher(None, "hn-0001", SimpleNamespace(now_ns=lambda: 0), "moon")
    serve(Runner(), pub, None, DeviceConfig(), stop)  # type: ignore[arg-type]
    got = _drain(sock)
    assert failed == ["the device loop: a bug in the loop"] and len(polls) >= 40
    ready = next(i for i, g in enumerate(got) if g.startswith("READY=1"))
    assert any(g.startswith("STATUS=warming up 1/2") for g in got[:ready]), got


def _drain(sock: socket.socket) -> list[str]:
    """Every notification the listener holds now."""
    sock.setblocking(False)
    got = []
    while True:
        try:
            got.append(_read(sock))
        except BlockingIOError:
            return got
