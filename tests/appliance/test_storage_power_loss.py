"""Power loss: a writer process killed (SIGKILL) at random moments during its saves, 200 times;
after each kill a new `BundleStore` on the same root must find no corrupt bundle, quarantine
and report every interrupted write, and account for every bundle the writer started."""

from __future__ import annotations

import os
import select
import signal
import subprocess
import sys
import time
from collections import Counter
from pathlib import Path

import numpy as np
import pytest
from storage_support import KILL_RETENTION, bundle_index

from horizon_nav.appliance.quarantine import INTERRUPTED
from horizon_nav.appliance.storage import BundleStore
from horizon_nav.core.bundle import BundleError, partial_dirs, partial_name, read_bundle

SUPPORT = Path(__file__).with_name("storage_support.py")
KILLS = 200
SEED = int(os.environ.get("HORIZON_NAV_POWER_LOSS_SEED", "20260921"))
TIMEOUT_S = 30.0


class Writer:
    """The fork server of `storage_support` (imports once; one writer child per ``run``)."""

    def __init__(self, root: Path, log: Path, stderr: Path) -> None:
        env = {**os.environ, "OPENBLAS_NUM_THREADS": "1", "OMP_NUM_THREADS": "1"}
        self._err = open(stderr, "wb")  # noqa: SIM115 (closed in close())
        self.proc = subprocess.Popen([sys.executable, str(SUPPORT), "serve", str(root), str(log)],
                                     stdin=subprocess.PIPE, stdout=subprocess.PIPE,
                                     stderr=self._err, env=env)  # fmt: skip
        self._buf = b""

    def send(self, line: str) -> None:
        assert self.proc.stdin is not None
        self.proc.stdin.write(line.encode() + b"\n")
        self.proc.stdin.flush()

    def line(self) -> str:
        """The next line the server or its child printed (TIMEOUT_S at most)."""
        assert self.proc.stdout is not None
        fd = self.proc.stdout.fileno()
        while b"\n" not in self._buf:
            ready, _, _ = select.select([fd], [], [], TIMEOUT_S)
            chunk = os.read(fd, 4096) if ready else b""
            if not chunk:
                raise AssertionError(f"the writer said nothing for {TIMEOUT_S} s or exited")
            self._buf += chunk
        out, self._buf = self._buf.split(b"\n", 1)
        return out.decode()

    def expect(self, word: str) -> str:
        """Skip lines until one starting with ``word``; return the rest of it."""
        while True:
            head, _, rest = self.line().partition(" ")
            if head == word:
                return rest

    def close(self) -> None:
        if self.proc.stdin is not None:
            self.proc.stdin.close()
        try:
            self.proc.wait(timeout=10)
        except subprocess.TimeoutExpired:
            self.proc.kill()
            self.proc.wait()
        self._err.close()


class KillTimer:
    """Kill moments uniform over one save's duration: the median of the last saves the writer
    measured (a full disk cache or a loaded machine changes it), first the calibration's."""

    def __init__(self, rng: np.random.Generator, calibrated_s: float) -> None:
        self.rng = rng
        self.durations_s = [calibrated_s]

    def save_s(self) -> float:
        return float(np.median(self.durations_s[-15:]))

    def kill(self, w: Writer) -> int:
        """Start a child, let 0 or 1 saves finish, SIGKILL it at a uniform moment of the next
        save (from its start as the child stamped it); returns the child's exit status."""
        w.send("run")
        pid = int(w.expect("child"))
        if self.rng.integers(0, 2):
            w.expect("save")
            self.durations_s.append(float(w.expect("saved").split()[1]))
        t0 = float(w.expect("save").split()[1])
        time.sleep(max(0.0, t0 + float(self.rng.uniform(0.0, self.save_s())) - time.monotonic()))
        os.kill(pid, signal.SIGKILL)
        return int(w.expect("exit"))


def _started(log: Path) -> set[int]:
    """The bundle indices the writer logged (fsync) before starting their saves."""
    return {int(x) for x in log.read_text().split()} if log.exists() else set()


class Ledger:
    """What became of every bundle the writer started, checked after each kill."""

    def __init__(self) -> None:
        self.complete: set[int] = set()
        self.quarantined: set[int] = set()
        self.never_begun: set[int] = set()  # killed after logging, before its first byte
        self.interrupted: Counter[str] = Counter()  # the fate of each kill's last save

    def check(self, root: Path, new: set[int]) -> None:
        """Open a new store on ``root`` (the restart) and account for the ``new`` indices."""
        left = {partial_name(p) for p in partial_dirs(root)}
        store = BundleStore(root, KILL_RETENTION)
        assert not partial_dirs(root), "partial directories left in the store"
        assert {e.name for e in store.quarantined} == left, "an interrupted write not reported"
        assert all(e.reason == INTERRUPTED for e in store.quarantined), store.quarantined
        if left:
            assert f"({len(left)} interrupted write)" in store.quarantine_summary()
        complete = {bundle_index(p.name): p for p in store.bundles()}
        new_complete = complete.keys() - self.complete
        for k in new_complete:
            read_bundle(complete[k])  # a corrupt bundle raises, naming the file
        new_quarantined = {bundle_index(n) for n in left}
        assert not new_complete & new_quarantined and new_complete | new_quarantined <= new
        missing = new - new_complete - new_quarantined
        assert missing <= {max(new)}, f"bundles {sorted(missing)} vanished"
        last = max(new)
        self.interrupted["complete" if last in new_complete else "quarantined"
                         if last in new_quarantined else "not begun"] += 1  # fmt: skip
        self.complete |= new_complete
        self.quarantined |= new_quarantined
        self.never_begun |= missing


@pytest.mark.slow
def test_200_kills_during_saves_lose_nothing_unreported(tmp_path: Path) -> None:
    """Every complete bundle reads back (0 corrupt), every interrupted write is quarantined and
    reported, and complete + quarantined + never begun (at most the last of each kill) is
    exactly what the writer started."""
    root, log, err = tmp_path / "store", tmp_path / "progress.log", tmp_path / "writer.stderr"
    rng = np.random.default_rng(SEED)
    ledger = Ledger()
    t_start = time.perf_counter()
    w = Writer(root, log, err)
    try:
        w.send(f"calibrate {tmp_path / 'calibration'} 10")
        timer = KillTimer(rng, float(w.expect("duration")))
        for trial in range(KILLS):
            before = _started(log)
            try:
                status = timer.kill(w)
                assert status == -signal.SIGKILL, f"the writer ended by itself ({status})"
                ledger.check(root, _started(log) - before)
            except (AssertionError, BundleError) as exc:
                raise AssertionError(f"seed {SEED}, kill {trial} (rerun with HORIZON_NAV_"
                                     f"POWER_LOSS_SEED={SEED}): {exc}\nwriter stderr: "
                                     f"{err.read_text()[-2000:]}") from exc  # fmt: skip
    finally:
        w.close()
    elapsed_s = time.perf_counter() - t_start
    final = BundleStore(root, KILL_RETENTION)
    held = {bundle_index(e.name) for e in final.quarantine.entries()}
    started = _started(log)
    ctx = f"seed {SEED}: {ledger.interrupted}"
    assert held == ledger.quarantined, ctx
    assert {bundle_index(p.name) for p in final.bundles()} == ledger.complete, ctx
    assert started == ledger.complete | ledger.quarantined | ledger.never_begun, ctx
    assert len(started) == len(ledger.complete) + len(held) + len(ledger.never_begun), ctx
    assert ledger.interrupted["quarantined"] >= KILLS // 4, f"kills missed the writes ({ctx})"
    sys.stdout.write(
        f"\npower loss (seed {SEED}): {KILLS} kills in {elapsed_s:.1f} s, a save takes "
        f"{timer.durations_s[0] * 1e3:.1f} ms (calibrated), {timer.save_s() * 1e3:.1f} ms (last "
        f"measured); started {len(started)}, complete {len(ledger.complete)}, "
        f"corrupt 0, quarantined {len(held)}, never begun {len(ledger.never_begun)}; the "
        f"interrupted save: {dict(ledger.interrupted)}\n"
    )
