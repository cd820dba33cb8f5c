"""The soak, in CI: 50 presses in one runner on the looping replay (``make soak`` runs
1000): every press stored and fixed, memory, open files and threads flat."""

from __future__ import annotations

from pathlib import Path

import pytest

from horizon_nav.batch.soak import SoakOptions, soak


@pytest.mark.slow
def test_fifty_presses_in_one_process_lose_nothing_and_leak_nothing(
    recorded_press, tmp_path: Path
) -> None:  # type: ignore[no-untyped-def]
    bundle, setup = recorded_press
    report = soak(bundle, setup, tmp_path, SoakOptions(presses=50, baseline_presses=10))
    assert report.problems(max_rss_growth_mb=20.0) == [], report.to_json()
    assert report.fixes == 50 and report.stored == 50, report.to_json()
    assert len(list((tmp_path / "captures").iterdir())) >= 50


def test_a_press_across_a_clock_step_back_restarts_the_imu_buffer() -> None:
    """The sample clock set back (an RTC-less boot corrected by GNSS or NTP): the recorder
    starts its buffer again rather than dropping every new sample as a repeat."""
    import numpy as np

    from horizon_nav.appliance.imu_recorder import ImuRecorder
    from horizon_nav.core.imu.samples import ImuSamples

    def chunk(t0_s: float) -> ImuSamples:
        t = (np.int64(round(t0_s * 1e9)) + 5_000_000 * np.arange(10)).astype(np.int64)
        return ImuSamples(t, np.zeros((10, 3)), np.tile([0.0, 0.0, 1.62], (10, 1)))

    script = [chunk(100.0), chunk(40.0)]  # a minute back

    class Imu:
        name, rate_hz = "scripted", 200.0

        def read(self) -> ImuSamples | None:
            return script.pop(0) if script else None

    rec = ImuRecorder(Imu())  # type: ignore[arg-type]
    rec.poll_once()
    assert rec.poll_once() == 10 and rec.clock_steps == 1
    w = rec.window(0, 200 * 10**9)
    assert w is not None and w.t_ns[0] == 40 * 10**9 and len(w) == 10
