"""Where the ground station's recording goes: a file, the web viewer, or the native viewer.

The viewers are the ``rerun`` executable that ships with rerun-sdk, started here as a child
process so that we choose its bind address (the SDK's own ``serve_grpc`` listens on every
interface) and so that it runs with its usage analytics switched off: a ground station sends
nothing anywhere but to its viewers. The child gets a private config directory
(``$HORIZON_NAV_CACHE/rerun``, default ``~/.cache/horizon-nav/rerun``) in which
``rerun analytics disable`` has been run once.
"""

from __future__ import annotations

import os
import socket
import subprocess
import time
from dataclasses import dataclass
from pathlib import Path
from typing import Any


class SinkError(RuntimeError):
    """The viewer could not be started (the message says why and what to try)."""


@dataclass
class Viewer:
    """A running ``rerun`` child: ``grpc_url`` is where the SDK streams to, ``web_url`` what a
    browser opens (web viewer only)."""

    process: subprocess.Popen[bytes]
    grpc_url: str
    web_url: str | None

    def close(self, timeout_s: float = 5.0) -> None:
        if self.process.poll() is None:
            self.process.terminate()
            try:
                self.process.wait(timeout=timeout_s)
            except subprocess.TimeoutExpired:
                self.process.kill()
                self.process.wait()


def rerun_executable() -> Path:
    import rerun_cli  # type: ignore[import-untyped]

    exe = Path(rerun_cli.__file__).parent / "rerun"
    if not exe.exists():
        raise SinkError(f"the rerun viewer is missing ({exe}): reinstall rerun-sdk (uv sync)")
    return exe


def viewer_env() -> dict[str, str]:
    """The environment of the viewer: a private config directory with analytics off."""
    root = Path(os.environ.get("HORIZON_NAV_CACHE", Path.home() / ".cache" / "horizon-nav"))
    cfg = root / "rerun" / "config"
    env = {**os.environ, "XDG_CONFIG_HOME": str(cfg),
           "XDG_DATA_HOME": str(root / "rerun" / "data")}  # fmt: skip
    marker = cfg / "rerun" / "analytics.json"
    if not marker.exists() or b'"analytics_enabled":false' not in marker.read_bytes():
        cfg.mkdir(parents=True, exist_ok=True)
        subprocess.run([str(rerun_executable()), "analytics", "disable"], env=env,
                       capture_output=True, timeout=60, check=False)  # fmt: skip
    return env


def free_port(host: str = "127.0.0.1") -> int:
    with socket.socket(socket.AF_INET6 if ":" in host else socket.AF_INET) as s:
        s.bind((host, 0))
        return int(s.getsockname()[1])


def _wait_listening(host: str, port: int, proc: subprocess.Popen[bytes], timeout_s: float) -> None:
    deadline = time.monotonic() + timeout_s
    connect_host = "127.0.0.1" if host in ("0.0.0.0", "") else "::1" if host == "::" else host
    while time.monotonic() < deadline:
        if proc.poll() is not None:
            err = proc.stderr.read().decode(errors="replace")[-800:] if proc.stderr else ""
            raise SinkError(f"the rerun viewer exited with code {proc.returncode}: {err.strip()}")
        try:
            with socket.create_connection((connect_host, port), timeout=0.5):
                return
        except OSError:
            time.sleep(0.1)
    raise SinkError(f"the rerun viewer did not listen on {host}:{port} within {timeout_s:.0f} s")


def start_web_viewer(*, bind: str = "127.0.0.1", grpc_port: int | None = None,
                     web_port: int | None = None, files: tuple[Path, ...] = (),
                     timeout_s: float = 30.0) -> Viewer:  # fmt: skip
    """The web viewer and its gRPC proxy, both on ``bind`` (loopback unless asked);
    ``files``: recordings it serves from the start."""
    grpc_port = grpc_port or free_port(bind)
    web_port = web_port or free_port(bind)
    cmd = [str(rerun_executable()), "--serve-web", "--bind", bind, "--port", str(grpc_port),
           "--web-viewer-port", str(web_port), "--server-memory-limit", "25%",
           *map(str, files)]  # fmt: skip
    proc = subprocess.Popen(cmd, env=viewer_env(), stdout=subprocess.DEVNULL,
                            stderr=subprocess.PIPE)  # fmt: skip
    try:
        _wait_listening(bind, grpc_port, proc, timeout_s)
        _wait_listening(bind, web_port, proc, timeout_s)
    except SinkError:
        proc.kill()
        raise
    host = f"[{bind}]" if ":" in bind else bind
    grpc = f"rerun+http://{host}:{grpc_port}/proxy"
    return Viewer(proc, grpc, f"http://{host}:{web_port}/?url={grpc}")


def start_native_viewer(*, files: tuple[Path, ...] = (), timeout_s: float = 30.0) -> Viewer:
    """The desktop viewer (needs a display), listening on a free loopback port; it stays open
    after we exit (the user closes its window)."""
    if not (os.environ.get("DISPLAY") or os.environ.get("WAYLAND_DISPLAY")):
        raise SinkError("no display for the native viewer: use --serve (a browser) or "
                        "--record FILE.rrd (open it later with `rerun FILE.rrd`)")  # fmt: skip
    port = free_port()
    # A viewer left open through a long EVA keeps at most a quarter of the memory (it drops
    # the oldest data beyond that).
    cmd = [str(rerun_executable()), "--bind", "127.0.0.1", "--port", str(port),
           "--expect-data-soon", "--memory-limit", "25%", *map(str, files)]  # fmt: skip
    proc = subprocess.Popen(cmd, env=viewer_env(), stdout=subprocess.DEVNULL,
                            stderr=subprocess.PIPE)  # fmt: skip
    try:
        _wait_listening("127.0.0.1", port, proc, timeout_s)
    except SinkError:
        proc.kill()
        raise
    return Viewer(proc, f"rerun+http://127.0.0.1:{port}/proxy", None)


def attach(rec: Any, *, record: Path | None, viewers: list[Viewer], blueprint: Any) -> None:
    """Send ``rec`` to the file and to every viewer."""
    import rerun as rr

    sinks: list[Any] = []
    if record is not None:
        record.parent.mkdir(parents=True, exist_ok=True)
        sinks.append(rr.FileSink(str(record)))
    sinks.extend(rr.GrpcSink(v.grpc_url) for v in viewers)
    if not sinks:
        raise SinkError("nowhere to send the recording: give --record, --serve or --spawn")
    rec.set_sinks(*sinks, default_blueprint=blueprint)


class Rotation:
    """``--rotate-mb``: whenever the current file passes ``max_bytes``, the recording goes on
    in ``NAME-0001.rrd``, ``NAME-0002.rrd``, ... (the viewers keep their streams). Each new
    file is made to stand alone by the bridge's `restate` (layout, terrain, layers, tables)."""

    def __init__(self, rec: Any, first: Path, max_bytes: float, viewers: list[Viewer],
                 blueprint: Any) -> None:  # fmt: skip
        if max_bytes < 1e6:
            raise SinkError(f"--rotate-mb {max_bytes / 1e6:g}: give at least 1 MB per file")
        self.rec, self.max_bytes, self.viewers, self.blueprint = rec, max_bytes, viewers, blueprint
        self.files = [first]

    def due(self) -> bool:
        try:
            return self.files[-1].stat().st_size > self.max_bytes
        except FileNotFoundError:  # not written yet
            return False

    def rotate(self) -> Path:
        import rerun as rr

        first = self.files[0]
        nxt = first.with_name(f"{first.stem}-{len(self.files):04d}{first.suffix}")
        sinks = [rr.FileSink(str(nxt)), *(rr.GrpcSink(v.grpc_url) for v in self.viewers)]
        self.rec.set_sinks(*sinks, default_blueprint=self.blueprint)
        self.files.append(nxt)
        return nxt

    def poll(self, bridge: Any) -> None:
        """On the bridge's poll: rotate when due, then restate the scene in the new file."""
        if self.due():
            nxt = self.rotate()
            bridge.restate()
            bridge.note(f"recording continues in {nxt} ({self.max_bytes / 1e6:g} MB per file)")


def screenshot(recording: Path, png: Path, *, window: str = "1600x1000",
               timeout_s: float = 300.0) -> None:  # fmt: skip
    """A PNG of the native viewer showing ``recording`` (Rerun's own ``--screenshot-to``;
    needs a display: under Xvfb, software Vulkan does it)."""
    if not (os.environ.get("DISPLAY") or os.environ.get("WAYLAND_DISPLAY")):
        raise SinkError("a screenshot needs a display: run under xvfb-run (Debian's xvfb)")
    png.parent.mkdir(parents=True, exist_ok=True)
    cmd = [str(rerun_executable()), "--window-size", window, "--screenshot-to", str(png),
           str(recording)]  # fmt: skip
    done = subprocess.run(cmd, env={**viewer_env(), "XDG_RUNTIME_DIR": str(png.parent)},
                          capture_output=True, timeout=timeout_s, check=False)  # fmt: skip
    if done.returncode != 0 or not png.exists():
        err = done.stderr.decode(errors="replace")[-600:].strip()
        raise SinkError(f"the viewer took no screenshot (exit {done.returncode}): {err}")
