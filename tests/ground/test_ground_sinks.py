"""The ground station's sinks: the web viewer on loopback only, analytics off, the CLI."""

from __future__ import annotations

import json
import urllib.request
from pathlib import Path

import pytest

from horizon_nav.cli import main
from horizon_nav.ground.sinks import SinkError, start_native_viewer, start_web_viewer, viewer_env


def _listening(port: int) -> set[str]:
    """Local addresses (hex, as in /proc/net/tcp*) listening on ``port``."""
    found = set()
    for table in ("/proc/net/tcp", "/proc/net/tcp6"):
        try:
            lines = Path(table).read_text().splitlines()[1:]
        except OSError:
            continue
        for line in lines:
            local, _remote, state = line.split()[1:4]
            addr, p = local.rsplit(":", 1)
            if int(p, 16) == port and state == "0A":  # LISTEN
                found.add(addr)
    return found


@pytest.fixture
def private_cache(tmp_path: Path, monkeypatch: pytest.MonkeyPatch) -> Path:
    monkeypatch.setenv("HORIZON_NAV_CACHE", str(tmp_path / "cache"))
    return tmp_path / "cache"


def test_the_web_viewer_listens_on_loopback_only_with_analytics_off(private_cache: Path) -> None:
    viewer = start_web_viewer()
    try:
        grpc_port = int(viewer.grpc_url.rsplit(":", 1)[1].split("/")[0])
        web_port = int(viewer.web_url.split(":")[2].split("/")[0])  # type: ignore[union-attr]
        with urllib.request.urlopen(f"http://127.0.0.1:{web_port}/", timeout=10) as r:
            assert r.status == 200
        for port in (grpc_port, web_port):
            assert _listening(port) == {"0100007F"}, port  # 127.0.0.1, nothing else
    finally:
        viewer.close()
    assert viewer.process.poll() is not None
    cfg = private_cache / "rerun" / "config" / "rerun" / "analytics.json"
    assert json.loads(cfg.read_text())["analytics_enabled"] is False
    assert viewer_env()["XDG_CONFIG_HOME"] == str(private_cache / "rerun" / "config")


def test_no_display_for_the_native_viewer_says_what_to_use(
    private_cache: Path, monkeypatch: pytest.MonkeyPatch
) -> None:
    monkeypatch.delenv("DISPLAY", raising=False)
    monkeypatch.delenv("WAYLAND_DISPLAY", raising=False)
    with pytest.raises(SinkError, match="--serve"):
        start_native_viewer()


def test_ground_live_serves_for_the_duration_then_stops(
    private_cache: Path, capsys: pytest.CaptureFixture[str]
) -> None:
    # Nothing on the endpoint: the bridge waits (no error), serves the viewer, stops on time.
    assert main(["ground", "--connect", "tcp/127.0.0.1:9", "--serve", "--duration-s", "2",
                 "--json"]) == 0  # fmt: skip
    lines = capsys.readouterr().out.strip().splitlines()
    out = json.loads(lines[-1])
    assert out["url"].startswith("http://127.0.0.1:") and "rerun+http://127.0.0.1:" in out["url"]
    assert out["received"] == 0 and out["malformed"] == 0
    assert any(line.startswith("web viewer: open http://127.0.0.1:") for line in lines)


def test_from_bundles_without_record_is_a_clear_error(
    tmp_path: Path, capsys: pytest.CaptureFixture[str]
) -> None:
    assert main(["ground", "--from-bundles", str(tmp_path)]) == 2
    assert "--record FILE.rrd" in capsys.readouterr().err
