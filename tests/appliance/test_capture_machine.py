"""Every path of the capture state machine, driven event by event."""

from __future__ import annotations

import math

import numpy as np
import pytest

from horizon_nav.appliance.capture import CaptureOptions, CaptureState, Failure, Phase, step
from horizon_nav.appliance.capture.exposure import frame_stats
from horizon_nav.appliance.capture.model import (
    Announce,
    BeginSlew,
    Cancel,
    CaptureError,
    Expose,
    FrameCaptured,
    FrameStats,
    Guide,
    ImuDropout,
    Indicate,
    Press,
    SaveBundle,
    SlewUpdate,
    Solve,
    Solved,
    SolveStars,
    StarsSolved,
    StorageError,
    Tick,
)

S = 1_000_000_000
GOOD_STARS = FrameStats(p999_dn=30000, p99_dn=900, saturated_fraction=1e-5, background_dn=400,
                        noise_dn=20, star_candidates=60)  # fmt: skip
FEW_STARS = FrameStats(p999_dn=600, p99_dn=450, saturated_fraction=0.0, background_dn=400,
                       noise_dn=20, star_candidates=3)  # fmt: skip
GLARE = FrameStats(p999_dn=65535, p99_dn=65535, saturated_fraction=0.3, background_dn=60000,
                   noise_dn=200, star_candidates=0)  # fmt: skip
GOOD_HORIZON = FrameStats(p999_dn=40000, p99_dn=35000, saturated_fraction=0.0,
                          background_dn=300, noise_dn=30, star_candidates=5)  # fmt: skip
DARK_HORIZON = FrameStats(p999_dn=500, p99_dn=420, saturated_fraction=0.0, background_dn=400,
                          noise_dn=20, star_candidates=0)  # fmt: skip


class Driver:
    """Feeds events at increasing times and keeps the effects."""

    def __init__(self, options: CaptureOptions | None = None) -> None:
        self.state = CaptureState()
        self.t = 10 * S
        self.options = options or CaptureOptions()
        self.effects: list[object] = []

    def send(self, event: object, dt_s: float = 0.1) -> list[object]:
        self.t += int(dt_s * S)
        self.state, eff = step(self.state, event, self.t, self.options)  # type: ignore[arg-type]
        self.effects.extend(eff)
        return list(eff)

    @property
    def cid(self) -> str:
        assert self.state.capture_id is not None
        return self.state.capture_id

    def to_slew(self, azimuth_rad: float = 1.0) -> None:
        self.send(Press())
        self.send(FrameCaptured(self.cid, "star", GOOD_STARS))
        self.send(StarsSolved(self.cid, True, n_matched=42, pointing_azimuth_rad=azimuth_rad))
        assert self.state.phase is Phase.SLEW

    def to_solve(self) -> None:
        self.to_slew()
        for _ in range(8):  # steady at the horizon for more than settle_s
            self.send(SlewUpdate(self.cid, 1.0, 0.01, 0.001, horizon_elevation_rad=0.0))
        assert self.state.phase is Phase.HORIZON_EXPOSURE
        self.send(FrameCaptured(self.cid, "horizon", GOOD_HORIZON))
        assert self.state.phase is Phase.SOLVE


def kinds(effects: list[object]) -> list[type]:
    return [type(e) for e in effects if not isinstance(e, (Announce, Indicate))]


def test_a_press_goes_through_every_phase_to_a_fix() -> None:
    d = Driver()
    eff = d.send(Press())
    assert d.state.phase is Phase.STAR_EXPOSURE and d.state.attempt == 1
    assert kinds(eff) == [Expose] and eff[0].kind == "star"  # type: ignore[attr-defined]
    assert any(isinstance(e, Announce) for e in eff)
    assert kinds(d.send(FrameCaptured(d.cid, "star", GOOD_STARS))) == [SolveStars]
    eff = d.send(StarsSolved(d.cid, True, n_matched=42, pointing_azimuth_rad=1.0))
    assert d.state.phase is Phase.SLEW and d.state.stars_matched == 42
    begin = next(e for e in eff if isinstance(e, BeginSlew))
    assert begin.azimuth_rad == 1.0
    assert "slew down" in d.state.message
    # Still looking up: guidance says tilt down, nothing is taken.
    eff = d.send(SlewUpdate(d.cid, 1.0, math.radians(40.0), 0.3, horizon_elevation_rad=0.0))
    g = next(e for e in eff if isinstance(e, Guide))
    assert g.delta_elevation_rad < 0 and not g.too_fast and "tilt down" in d.state.message
    # At the horizon and steady: after settle_s the horizon exposure starts.
    d.send(SlewUpdate(d.cid, 1.0, 0.02, 0.001, horizon_elevation_rad=0.0))
    assert d.state.phase is Phase.SLEW
    d.send(SlewUpdate(d.cid, 1.0, 0.02, 0.001, horizon_elevation_rad=0.0), dt_s=0.6)
    assert d.state.phase is Phase.HORIZON_EXPOSURE
    eff = d.send(FrameCaptured(d.cid, "horizon", GOOD_HORIZON))
    assert d.state.phase is Phase.SOLVE and kinds(eff) == [SaveBundle, Solve]
    result = {"ok": True, "lat_deg": 25.5, "lon_deg": 30.5, "reason": None}
    eff = d.send(Solved(d.cid, result))
    assert d.state.phase is Phase.FIX and d.state.fix == result
    assert Indicate("ok") in eff and "25.50000, 30.50000" in d.state.message


def test_star_auto_exposure_lengthens_then_raises_gain_then_gives_up() -> None:
    d = Driver()
    d.send(Press())
    seen = []
    while d.state.phase is Phase.STAR_EXPOSURE:
        seen.append((d.state.exposure_s, d.state.gain))
        d.send(FrameCaptured(d.cid, "star", FEW_STARS))
    assert d.state.phase is Phase.FAILED and d.state.failure is Failure.NO_STARS
    assert "lens cap" in d.state.message
    exposures = [e for e, _ in seen]
    assert exposures == sorted(exposures) and exposures[-1] <= 2.0
    assert len(seen) <= CaptureOptions().exposure.max_tries


def test_a_saturated_star_image_shortens_and_then_fails_with_advice() -> None:
    d = Driver()
    d.send(Press())
    d.send(FrameCaptured(d.cid, "star", GLARE))
    assert d.state.phase is Phase.STAR_EXPOSURE and d.state.exposure_s == pytest.approx(0.05)
    while d.state.phase is Phase.STAR_EXPOSURE:
        d.send(FrameCaptured(d.cid, "star", GLARE))
    assert d.state.failure is Failure.NO_STARS and "Sun" in d.state.message


def test_star_id_failure_retries_longer_when_too_few_and_fails_otherwise() -> None:
    d = Driver()
    d.send(Press())
    d.send(FrameCaptured(d.cid, "star", GOOD_STARS))
    d.send(StarsSolved(d.cid, False, reason="only 4 stars", too_few_stars=True))
    assert d.state.phase is Phase.STAR_EXPOSURE and d.state.exposure_s == pytest.approx(0.6)
    d.send(FrameCaptured(d.cid, "star", GOOD_STARS))
    d.send(StarsSolved(d.cid, False, reason="no match in the database"))
    assert d.state.phase is Phase.FAILED and d.state.failure is Failure.STAR_ID_FAILED
    assert "no match in the database" in d.state.message


def test_imu_dropout_during_the_slew_fails_with_a_retry() -> None:
    d = Driver()
    d.to_slew()
    d.send(ImuDropout(d.cid, "no samples for 0.2 s"))
    assert d.state.failure is Failure.IMU_DROPOUT and "press again" in d.state.message
    d.send(Press())
    assert d.state.phase is Phase.STAR_EXPOSURE and d.state.attempt == 2


def test_a_fast_slew_warns_and_a_very_fast_one_fails() -> None:
    d = Driver()
    d.to_slew()
    eff = d.send(SlewUpdate(d.cid, 1.0, 0.5, math.radians(90.0)))
    assert next(e for e in eff if isinstance(e, Guide)).too_fast
    assert d.state.message.startswith("slow down")
    d.send(SlewUpdate(d.cid, 1.0, 0.5, math.radians(400.0)))
    assert d.state.phase is Phase.SLEW  # a moment is tolerated
    d.send(SlewUpdate(d.cid, 1.0, 0.5, math.radians(400.0)), dt_s=0.6)
    assert d.state.failure is Failure.SLEW_TOO_FAST and "turn slowly" in d.state.message


def test_guidance_turns_toward_the_target_azimuth() -> None:
    d = Driver()
    d.to_slew(azimuth_rad=math.radians(350.0))
    eff = d.send(SlewUpdate(d.cid, math.radians(20.0), 0.0, 0.01, horizon_elevation_rad=0.0))
    g = next(e for e in eff if isinstance(e, Guide))
    assert math.degrees(g.delta_azimuth_rad) == pytest.approx(-30.0)  # left, across north
    assert "turn left 30 deg" in d.state.message and d.state.phase is Phase.SLEW


def test_a_second_press_while_slewing_takes_the_horizon_now() -> None:
    d = Driver()
    d.to_slew()
    eff = d.send(Press())
    assert d.state.phase is Phase.HORIZON_EXPOSURE
    assert [e.kind for e in eff if isinstance(e, Expose)] == ["horizon"]


def test_no_lit_horizon_fails_and_a_bright_one_shortens() -> None:
    d = Driver()
    d.to_slew()
    d.send(Press())
    bright = FrameStats(p999_dn=65535, p99_dn=65535, saturated_fraction=0.2, background_dn=400,
                        noise_dn=20, star_candidates=0)  # fmt: skip
    d.send(FrameCaptured(d.cid, "horizon", bright))
    assert d.state.phase is Phase.HORIZON_EXPOSURE and d.state.exposure_s < 0.01
    while d.state.phase is Phase.HORIZON_EXPOSURE:
        d.send(FrameCaptured(d.cid, "horizon", DARK_HORIZON))
    assert d.state.failure is Failure.NO_HORIZON and "Sun behind you" in d.state.message


@pytest.mark.parametrize(
    ("reason", "failure"),
    [
        ("solve: tdlt on the fitted horizon: reprojection rms 2.9 px > gate 2 px",
         Failure.SOLVER_REJECTED),
        ("horizon: only 0 scan lines hold a horizon point", Failure.NO_HORIZON),
        ("stars: too few stars", Failure.STAR_ID_FAILED),
        ("imu: IMU dropout", Failure.IMU_DROPOUT),
    ],
)  # fmt: skip
def test_a_failed_solve_names_its_stage(reason: str, failure: Failure) -> None:
    d = Driver()
    d.to_solve()
    d.send(Solved(d.cid, {"ok": False, "reason": reason}))
    assert d.state.phase is Phase.FAILED and d.state.failure is failure
    assert reason in d.state.message


def test_timeouts_per_phase() -> None:
    d = Driver()
    d.to_slew()
    d.send(Tick(), dt_s=44.0)
    assert d.state.phase is Phase.SLEW
    d.send(Tick(), dt_s=2.0)
    assert d.state.failure is Failure.TIMEOUT and "slew down" in d.state.message
    d2 = Driver()
    d2.send(Tick(), dt_s=1000.0)  # idle never times out
    assert d2.state.phase is Phase.IDLE


def test_cancel_and_late_events_of_the_cancelled_capture() -> None:
    d = Driver()
    d.send(Press())
    old = d.cid
    d.send(Cancel())
    assert d.state.failure is Failure.CANCELLED and "press to start again" in d.state.message
    assert d.send(FrameCaptured(old, "star", GOOD_STARS)) == []  # read out after the cancel
    d.send(Press(), dt_s=1.0)
    assert d.cid != old and d.state.attempt == 2
    before = d.state
    assert d.send(FrameCaptured(old, "star", GOOD_STARS)) == [] and d.state is before
    assert d.send(Cancel()) != [] and d.send(Cancel()) == []  # cancelling twice is harmless


def test_a_press_while_busy_is_ignored() -> None:
    d = Driver()
    d.send(Press())
    before = d.state
    assert d.send(Press()) == [] and d.state is before


def test_camera_and_storage_errors() -> None:
    d = Driver()
    d.send(Press())
    d.send(CaptureError(d.cid, "frame timeout"))
    assert d.state.failure is Failure.CAMERA_ERROR and "camera cable" in d.state.message
    d = Driver()
    d.to_solve()
    d.send(StorageError(d.cid, "No space left on device"))
    assert d.state.failure is Failure.STORAGE_ERROR and "free space" in d.state.message


def test_frame_stats_of_a_star_field_and_a_glare_frame() -> None:
    rng = np.random.default_rng(1)
    img = rng.normal(400.0, 20.0, (256, 256))
    yy, xx = np.mgrid[0:256, 0:256]
    for y, x in rng.uniform(10, 246, (30, 2)):
        img += 5000.0 * np.exp(-((yy - y) ** 2 + (xx - x) ** 2) / (2 * 1.2**2))
    s = frame_stats(np.clip(img, 0, 65535).astype(np.uint16))
    assert 25 <= s.star_candidates <= 30 and s.saturated_fraction == 0.0
    assert s.background_dn == pytest.approx(400.0, abs=5) and s.noise_dn == pytest.approx(
        20, rel=0.2
    )
    glare = np.full((64, 64), 65535, np.uint16)
    g = frame_stats(glare)
    assert g.saturated_fraction == 1.0 and g.star_candidates == 0
    with pytest.raises(ValueError, match="2-D"):
        frame_stats(np.zeros((0,), np.uint16))


# -- start-up and supervision ------------------------------------------------------------------


def _warming_driver() -> Driver:
    from horizon_nav.appliance.capture.machine import warming_state

    d = Driver()
    d.state = warming_state(d.t)
    return d


def test_a_press_while_warming_is_queued_and_starts_when_ready() -> None:
    from horizon_nav.appliance.capture.model import WarmUpDone, WarmUpProgress

    d = _warming_driver()
    d.send(WarmUpProgress(1, 5, "compiled horizon sweep (60 s)"))
    assert d.state.phase is Phase.WARMING and "compiled horizon sweep" in d.state.message
    eff = d.send(Press("req-1"))
    assert d.state.phase is Phase.WARMING and d.state.queued_press == Press("req-1")
    assert "queued" in d.state.message and kinds(eff) == []  # nothing exposed yet
    d.send(Tick(), dt_s=600.0)  # no timeout while warming, however long it takes
    assert d.state.phase is Phase.WARMING
    eff = d.send(WarmUpDone())
    assert d.state.phase is Phase.STAR_EXPOSURE and d.state.queued_press is None
    assert kinds(eff) == [Expose]
    phases = [e.state.phase for e in eff if isinstance(e, Announce)]
    assert phases == [Phase.IDLE, Phase.STAR_EXPOSURE]  # ready, then the queued press


def test_cancel_while_warming_drops_the_queued_press_and_a_failed_warm_up_still_serves() -> None:
    from horizon_nav.appliance.capture.model import WarmUpDone

    d = _warming_driver()
    d.send(Press())
    d.send(Cancel())
    assert d.state.queued_press is None and "queued" not in d.state.message
    d.send(WarmUpDone(error="RuntimeError: LLVM out of memory"))
    assert d.state.phase is Phase.IDLE and "LLVM out of memory" in d.state.message
    d.send(Press())
    assert d.state.phase is Phase.STAR_EXPOSURE  # the device serves on (presses compile)


def test_an_internal_error_or_imu_fault_fails_the_press_with_its_kind() -> None:
    from horizon_nav.appliance.capture.model import ImuFault, InternalError

    d = Driver()
    d.to_slew()
    d.send(InternalError(d.cid, "the slew guidance", "ZeroDivisionError: float division"))
    assert d.state.phase is Phase.FAILED and d.state.failure is Failure.INTERNAL_ERROR
    assert "ZeroDivisionError" in d.state.message and "press again" in d.state.message
    d.send(Press())
    d.send(ImuFault(d.cid, "3 IMU reads failed in a row (bus NACK)"))
    assert d.state.failure is Failure.IMU_FAULT and "bus NACK" in d.state.message
    d.send(InternalError("cap-old", "the solve", "late"))  # another capture's: ignored
    assert d.state.failure is Failure.IMU_FAULT
