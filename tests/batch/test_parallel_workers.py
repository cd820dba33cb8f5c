"""The local process pool's workers end with the benchmark that started them."""

from __future__ import annotations

import os
import signal
import subprocess
import sys
import time
from pathlib import Path

import pytest

SLOW = """
import os, time

def slow(cfg, index):
    open(os.path.join(cfg["dir"], str(os.getpid())), "w").close()
    time.sleep(120)
    return {"index": index}
"""


def _alive(pid: int) -> bool:
    try:
        state = Path(f"/proc/{pid}/status").read_text()
    except FileNotFoundError:
        return False
    return "State:\tZ" not in state  # a zombie has ended; only its parent has not reaped it


@pytest.mark.skipif(not sys.platform.startswith("linux"), reason="PR_SET_PDEATHSIG is Linux's")
def test_killed_benchmark_leaves_no_workers_running(tmp_path: Path) -> None:
    (tmp_path / "slowmod.py").write_text(SLOW)
    code = ("from horizon_nav.batch.parallel import map_runs; from slowmod import slow; "
            f"map_runs(slow, {{'dir': {str(tmp_path)!r}}}, 2, workers=2)")  # fmt: skip
    env = {**os.environ, "PYTHONPATH": os.pathsep.join([str(tmp_path), *sys.path])}
    parent = subprocess.Popen([sys.executable, "-c", code], env=env)
    try:
        deadline = time.monotonic() + 120.0
        while len(list(tmp_path.glob("[0-9]*"))) < 2 and time.monotonic() < deadline:
            assert parent.poll() is None, "the benchmark ended before its workers started"
            time.sleep(0.2)
        workers = [int(p.name) for p in tmp_path.glob("[0-9]*")]
        assert len(workers) == 2 and all(_alive(w) for w in workers)
    finally:
        parent.send_signal(signal.SIGKILL)
        parent.wait()
    deadline = time.monotonic() + 20.0
    while any(_alive(w) for w in workers) and time.monotonic() < deadline:
        time.sleep(0.2)
    left = [w for w in workers if _alive(w)]
    for w in left:
        os.kill(w, signal.SIGKILL)
    assert not left, f"workers {left} outlived their benchmark"
