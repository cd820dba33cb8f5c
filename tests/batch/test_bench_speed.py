"""The speed benchmark's table: distributions and goals read off the runs it is given."""

from __future__ import annotations

from horizon_nav.batch.bench_speed import CASES, speed_section


def _runs(ms: list[float], iterations: list[int], failed: int = 0) -> list[dict[str, object]]:
    return [
        {"elapsed_s": t / 1e3, "iterations": n, "failed": i < failed, "predictions": 10 * n}
        for i, (t, n) in enumerate(zip(ms, iterations, strict=True))
    ]  # fmt: skip


def test_rows_hold_median_p95_max_and_judge_the_goals() -> None:
    moon = {"case": CASES[0], "runs": _runs([50.0] * 18 + [2000.0] * 2, [5] * 18 + [200] * 2),
            "sweep_s": [0.004, 0.009]}  # fmt: skip
    earth = {"case": CASES[3], "runs": _runs([300.0, 350.0], [10, 12], failed=1),
             "sweep_s": []}  # fmt: skip
    text = speed_section([moon, earth], commit="abc", machine="m", load=0.5)
    rows = [line for line in text.splitlines() if line.startswith("| ") and "case |" not in line]
    moon_row, earth_row = rows
    # two slow fixes in 20 put the p95 on them: iterations 5 / 200 / 200, ms 50 / 2000 / 2000
    assert "| 5 / 200 / 200 |" in moon_row and "| 50 / 2000 / 2000 |" in moon_row
    assert "median <= 100 ms: yes" in moon_row and "p95 <= 300 ms: **no**" in moon_row
    assert "6.5 / 9.0 ms (**no**)" in moon_row  # the worst heading misses 5 ms
    # predictions 10x the iterations here: 50 / 2000 / 2000, 1 ms each
    assert "| 50 / 2000 / 2000 | 50 / 2000 / 2000 | 1.0 / 1.0 / 1.0 |" in moon_row
    assert "| 2 | 50% |" in earth_row and "p95 <= 400 ms: yes" in earth_row
    assert "load average 0.5" in text
