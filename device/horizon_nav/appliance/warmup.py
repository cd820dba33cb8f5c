"""The device's warm-up: every compiled kernel ready before the first press.

numba compiles a kernel at its first call and caches the machine code on disk. Compiling all
of them takes minutes (about two here, several on a Cortex-A72), so it must never happen
inside a press, where the user's timeouts run out meanwhile. `warm_up`:

1. **Checks the cache is of this software.** numba invalidates a cached kernel when its own
   source file changes, but not when a kernel it inlines from another file does. A fingerprint
   of all kernel sources (and the numba and Python versions, and the CPU) is kept beside the
   cache; when it differs (an upgrade), every kernel's cache index is flushed.
2. **Compiles in parallel** (a cold or stale cache): the independent step groups run in
   ``workers`` fresh processes, each writing its kernels into the shared cache.
3. **Loads** every step in this process, now from the cache (about a second each).

It runs at install (``make setup``, the image's install.sh: ``horizon-nav warm-up``) and at
service start, before systemd is told READY=1 (see `horizon_nav.appliance.service`).
"""

from __future__ import annotations

import hashlib
import importlib
import importlib.util
import json
import logging
import multiprocessing
import os
import platform
import sys
import time
from collections.abc import Callable
from concurrent.futures import ProcessPoolExecutor, as_completed
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

log = logging.getLogger(__name__)

STAMP_NAME = "horizon-nav-kernels.json"
# (step done, steps in all, what is happening now)
Progress = Callable[[int, int, str], None]


@dataclass(frozen=True)
class WarmUpOptions:
    """``sim``: also the sim camera's horizon renderer. ``workers``: processes that compile a
    cold cache in parallel (1: compile in this process; default: the cores, at most 4)."""

    sim: bool = False
    workers: int = field(default_factory=lambda: max(1, min(4, os.cpu_count() or 1)))


@dataclass(frozen=True)
class StepTiming:
    name: str
    compile_s: float | None  # in a worker process; None when the cache was already warm
    load_s: float  # in this process


@dataclass(frozen=True)
class WarmUpReport:
    """What the warm-up did: per step, the compile time (None: cached) and the load time;
    ``cache_flushed``: a stale cache (other kernel sources) was discarded first."""

    steps: tuple[StepTiming, ...]
    total_s: float
    compiled: bool
    cache_flushed: bool
    cache_dir: str | None

    def to_json(self) -> dict[str, Any]:
        return {
            "total_s": self.total_s,
            "compiled": self.compiled,
            "cache_flushed": self.cache_flushed,
            "cache_dir": self.cache_dir,
            "steps": [vars(s) for s in self.steps],
        }


def _step_table(sim: bool) -> tuple[dict[str, Callable[[], None]], tuple[str, ...]]:
    from horizon_nav.core.kernels import warmup as core_warmup

    steps = dict(core_warmup.STEPS)
    modules: tuple[str, ...] = core_warmup.KERNEL_MODULES
    if sim:
        from horizon_nav.sim import warmup as sim_warmup

        steps = {**sim_warmup.STEPS, **steps}  # the renderer is the slowest: first
        modules = modules + sim_warmup.KERNEL_MODULES
    return steps, modules


def _all_kernel_modules() -> tuple[str, ...]:
    return _step_table(sim=True)[1]


def fingerprint() -> str:
    """Hash of every kernel source file, numba's and Python's versions and the CPU."""
    import numba

    h = hashlib.sha256()
    h.update(f"{numba.__version__} {sys.version} {platform.machine()}".encode())
    for name in _all_kernel_modules():
        spec = importlib.util.find_spec(name)
        if spec is None or spec.origin is None:
            raise RuntimeError(f"kernel module {name} not found: is the package installed?")
        h.update(name.encode())
        h.update(Path(spec.origin).read_bytes())
    return h.hexdigest()[:20]


def _dispatchers(module_name: str) -> list[Any]:
    from numba.core.registry import CPUDispatcher

    module = importlib.import_module(module_name)
    return [v for v in vars(module).values() if isinstance(v, CPUDispatcher)]


def cache_dir() -> Path | None:
    """Where numba caches the core kernels (None: caching is off)."""
    cache = getattr(_dispatchers("horizon_nav.core.kernels.sweep")[0], "_cache", None)
    path = getattr(cache, "_cache_path", None)
    return None if path is None else Path(path)


def _read_stamp(directory: Path | None) -> dict[str, Any]:
    if directory is None:
        return {}
    try:
        data = json.loads((directory / STAMP_NAME).read_text())
        return data if isinstance(data, dict) else {}
    except (OSError, ValueError):
        return {}


def _write_stamp(directory: Path | None, fp: str, steps: list[str]) -> None:
    if directory is None:
        return
    try:
        directory.mkdir(parents=True, exist_ok=True)
        tmp = directory / f".{STAMP_NAME}.tmp"
        tmp.write_text(json.dumps({"fingerprint": fp, "steps": sorted(steps)}))
        tmp.replace(directory / STAMP_NAME)
    except OSError as exc:  # a read-only cache still works, it just compiles each start
        log.warning("warm-up: cannot write the kernel cache stamp in %s: %s", directory, exc)


def flush_kernel_cache() -> int:
    """Discard every cached kernel of this package (their index files); returns how many."""
    n = 0
    for name in _all_kernel_modules():
        for d in _dispatchers(name):
            cache = getattr(d, "_cache", None)
            if cache is not None and hasattr(cache, "flush"):
                cache.flush()
                n += 1
    return n


def _compile_step(name: str, sim: bool) -> float:
    """In a worker process: run one step (compiling into the shared cache); its seconds."""
    t0 = time.perf_counter()
    _step_table(sim)[0][name]()
    return time.perf_counter() - t0


def _compile_parallel(names: list[str], sim: bool, workers: int, progress: Progress,
                      total: int) -> dict[str, float]:  # fmt: skip
    """Each step in a fresh (spawned: the caller may hold threads) process."""
    done: dict[str, float] = {}
    ctx = multiprocessing.get_context("spawn")
    with ProcessPoolExecutor(max_workers=min(workers, len(names)), mp_context=ctx) as pool:
        futures = {pool.submit(_compile_step, n, sim): n for n in names}
        for fut in as_completed(futures):
            name = futures[fut]
            done[name] = fut.result()
            progress(len(done), total, f"compiled {name} ({done[name]:.0f} s)")
    return done


def warm_up(options: WarmUpOptions = WarmUpOptions(), *,
            progress: Progress | None = None) -> WarmUpReport:  # fmt: skip
    """Every kernel compiled (in parallel when the cache is cold) and loaded here."""
    report = progress or (lambda k, n, what: None)
    t0 = time.perf_counter()
    steps, _modules = _step_table(options.sim)
    directory = cache_dir()
    fp = fingerprint()
    stamp = _read_stamp(directory)
    flushed = False
    if directory is not None and stamp.get("fingerprint") != fp:
        # Another version's cache, or one of unknown origin: a kernel whose inlined callee
        # changed would load stale code, so start clean (costs nothing on an empty cache).
        n = flush_kernel_cache()
        flushed = bool(stamp)
        log.info("warm-up: kernel cache %s: %d kernels flushed", "of other software"
                 if stamp else "without a stamp", n)  # fmt: skip
    cached = set(stamp.get("steps", [])) if stamp.get("fingerprint") == fp else set()
    to_compile = [n for n in steps if n not in cached]
    total = len(steps) + (len(to_compile) if options.workers > 1 and len(to_compile) > 1 else 0)
    compile_s: dict[str, float] = {}
    if options.workers > 1 and len(to_compile) > 1:
        report(0, total, f"compiling {len(to_compile)} kernel groups in "
                         f"{min(options.workers, len(to_compile))} processes")  # fmt: skip
        compile_s = _compile_parallel(to_compile, options.sim, options.workers, report, total)
    timings = []
    for i, (name, run) in enumerate(steps.items()):
        k = total - len(steps) + i
        report(k, total, f"{'loading' if name in cached or name in compile_s else 'compiling'} "
                         f"{name}")  # fmt: skip
        t = time.perf_counter()
        run()
        load_s = time.perf_counter() - t
        if name in to_compile and name not in compile_s:
            compile_s[name] = load_s  # compiled here
        timings.append(StepTiming(name, compile_s.get(name), load_s))
    report(total, total, "kernels ready")
    _write_stamp(directory, fp, sorted(cached | set(steps)))
    return WarmUpReport(tuple(timings), time.perf_counter() - t0, bool(to_compile), flushed,
                        None if directory is None else str(directory))  # fmt: skip
