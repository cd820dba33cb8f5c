"""The cold-start benchmark's first-locate figure and the CLI's kernel preload."""

from __future__ import annotations

import pytest

from horizon_nav.batch.bench_cold_start import _first_locate_lines, _stage_minima


def test_stage_minima_take_each_stage_at_its_least() -> None:
    runs = [{"load": 0.5, "solve": 0.2}, {"load": 0.3, "solve": 0.4}]
    assert _stage_minima(runs) == {"load": 0.3, "solve": 0.2}


def test_first_locate_lines_say_what_being_first_costs_against_the_goal() -> None:
    warm = {"load": 0.40, "stars": 0.04, "imu": 0.01, "horizon": 0.02, "solve": 0.30}
    quick = {**warm, "load": 0.50, "horizon": 0.10}  # 0.18 s more in all
    text = "\n".join(_first_locate_lines({"fresh": quick, "warm": warm, "wall_s": 3.0}))
    assert "**0.18 s**" in text and "met" in text and "not met" not in text
    assert "| horizon | 100 ms | 20 ms | +80 ms |" in text
    slow = {**warm, "horizon": 0.60}
    text = "\n".join(_first_locate_lines({"fresh": slow, "warm": warm, "wall_s": 3.0}))
    assert "**0.58 s**" in text and "**not met**" in text
    faster = {**slow, "solve": 0.10}  # a stage that ran faster fresh offsets nothing
    assert "**0.58 s**" in "\n".join(_first_locate_lines({"fresh": faster, "warm": warm,
                                                          "wall_s": 3.0}))  # fmt: skip
    assert "not measured" in "\n".join(_first_locate_lines(None))


def test_the_kernel_preload_never_raises_into_the_press(monkeypatch: pytest.MonkeyPatch) -> None:
    """A preload that fails (a broken cache, say) ends quietly: the press's own call meets the
    problem and reports it."""
    import horizon_nav.core.kernels.warmup as warmup
    from horizon_nav.commands.capture import load_kernels_meanwhile

    def broken() -> None:
        raise RuntimeError("cache unreadable")

    monkeypatch.setattr(warmup, "warm_extraction", broken)
    seen: list[object] = []
    monkeypatch.setattr("threading.excepthook", lambda args: seen.append(args))
    thread = load_kernels_meanwhile()
    thread.join(timeout=30.0)
    assert not thread.is_alive() and seen == []
