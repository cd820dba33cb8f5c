"""The warm-up: kernels compiled once, reused across starts, discarded when the software
changes; the service's start-up thread reports progress and a queued press waits for it."""

from __future__ import annotations

import json
from pathlib import Path
from types import SimpleNamespace

import pytest

from horizon_nav.appliance import warmup
from horizon_nav.appliance.capture.model import WarmUpDone, WarmUpProgress


@pytest.fixture
def fake_cache(tmp_path: Path, monkeypatch: pytest.MonkeyPatch) -> dict[str, object]:
    """Two cheap steps, a kernel 'source' file and a cache dir of our own."""
    src = tmp_path / "kernel_src.py"
    src.write_text("x = 1\n")
    calls: list[str] = []
    flushed: list[int] = []
    steps = {"a": lambda: calls.append("a"), "b": lambda: calls.append("b")}
    monkeypatch.setattr(warmup, "_step_table", lambda sim: (steps, ("fake",)))
    monkeypatch.setattr(warmup, "_all_kernel_modules", lambda: ("fake",))
    monkeypatch.setattr(warmup.importlib.util, "find_spec",
                        lambda name: SimpleNamespace(origin=str(src)))  # fmt: skip
    monkeypatch.setattr(warmup, "cache_dir", lambda: tmp_path / "cache")
    monkeypatch.setattr(warmup, "flush_kernel_cache", lambda: flushed.append(1) or 7)
    return {"src": src, "calls": calls, "flushed": flushed, "dir": tmp_path / "cache"}


def test_a_cold_cache_is_flushed_compiled_and_stamped_then_reused(fake_cache) -> None:  # type: ignore[no-untyped-def]
    progress: list[tuple[int, int, str]] = []
    report = warmup.warm_up(warmup.WarmUpOptions(workers=1),
                            progress=lambda k, n, w: progress.append((k, n, w)))  # fmt: skip
    assert report.compiled and [s.name for s in report.steps] == ["a", "b"]
    assert all(s.compile_s is not None for s in report.steps)
    assert fake_cache["flushed"] == [1]  # no stamp: a cache of unknown origin is not trusted
    stamp = json.loads((fake_cache["dir"] / warmup.STAMP_NAME).read_text())
    assert stamp["steps"] == ["a", "b"] and stamp["fingerprint"] == warmup.fingerprint()
    assert progress[-1][0] == progress[-1][1] and "ready" in progress[-1][2]
    again = warmup.warm_up(warmup.WarmUpOptions(workers=1))
    assert not again.compiled and all(s.compile_s is None for s in again.steps)
    assert fake_cache["flushed"] == [1] and fake_cache["calls"] == ["a", "b", "a", "b"]


def test_changed_kernel_sources_discard_the_cache(fake_cache) -> None:  # type: ignore[no-untyped-def]
    warmup.warm_up(warmup.WarmUpOptions(workers=1))
    before = warmup.fingerprint()
    fake_cache["src"].write_text("x = 2  # an upgrade\n")
    assert warmup.fingerprint() != before
    report = warmup.warm_up(warmup.WarmUpOptions(workers=1))
    assert report.cache_flushed and report.compiled and fake_cache["flushed"] == [1, 1]


def test_parallel_compile_in_spawned_processes_on_the_real_kernels() -> None:
    """Two real (cheap, cached in CI) steps in two fresh processes, then loaded here."""
    done: list[str] = []
    got = warmup._compile_parallel(["ray casting", "horizon extraction"], False, 2,
                                   lambda k, n, w: done.append(w), 2)  # fmt: skip
    assert set(got) == {"ray casting", "horizon extraction"} and len(done) == 2
    assert all(s >= 0.0 for s in got.values())


def test_the_real_fingerprint_covers_every_kernel_module() -> None:
    modules = warmup._all_kernel_modules()
    assert "horizon_nav.core.kernels.sweep" in modules
    assert "horizon_nav.sim.render_kernels" in modules
    assert len(warmup.fingerprint()) == 20


def test_start_up_thread_reports_progress_then_done_and_never_raises() -> None:
    from horizon_nav.appliance.startup import StartUp

    class StubRunner:
        state = None

        def begin_warming(self) -> None:
            self.began = True

        def warm_up(self, progress):  # type: ignore[no-untyped-def]
            progress(1, 2, "compiling")
            progress(2, 2, "ready")
            raise RuntimeError("LLVM ran out of memory")

    runner = StubRunner()
    startup = StartUp(runner).start()  # type: ignore[arg-type]
    startup.join(5.0)
    events = startup.drain()
    assert runner.began and startup.done
    assert events[0] == WarmUpProgress(2, 2, "ready")  # progress coalesced to the newest
    assert events[-1] == WarmUpDone("RuntimeError: LLVM ran out of memory")


def test_a_failed_imu_self_test_at_start_degrades_health_but_does_not_stop_the_service() -> None:
    from horizon_nav.appliance.hal.base import HalError, SelfTestResult
    from horizon_nav.commands.device import imu_self_test_at_start

    class BadImu:
        name = "bad"

        def self_test(self) -> SelfTestResult:
            return SelfTestResult(False, {"gyro_x_ratio": 0.1}, reason="gyro x response 0.1")

    class NackImu:
        name = "nack"

        def self_test(self) -> SelfTestResult:
            raise HalError("I2C NACK at 0x68")

    assert imu_self_test_at_start(BadImu()).reason == "gyro x response 0.1"
    r = imu_self_test_at_start(NackImu())
    assert not r.ok and r.reason is not None and "NACK" in r.reason
