"""The heading advisor on the device: after the star image the slew is guided toward the
heading with the best predicted fix (when enabled), the Sun kept behind the camera."""

from __future__ import annotations

import math

import pytest

from horizon_nav.appliance.capture import CaptureOptions, CaptureState, Phase, step
from horizon_nav.appliance.capture.model import BeginSlew, StarsSolved


def _star_solve_state() -> CaptureState:
    return CaptureState(phase=Phase.STAR_SOLVE, since_ns=0, capture_id="c1", exposure_s=0.2,
                        gain=1.0)  # fmt: skip


def test_the_slew_goes_to_the_suggested_heading_and_says_why() -> None:
    ev = StarsSolved("c1", True, n_matched=40, pointing_azimuth_rad=math.radians(300.0),
                     suggested_azimuth_rad=math.radians(120.0), suggested_sigma_m=4.2)  # fmt: skip
    state, effects = step(_star_solve_state(), ev, 1, CaptureOptions())
    slew = next(e for e in effects if isinstance(e, BeginSlew))
    assert math.degrees(slew.azimuth_rad) == math.degrees(state.target_azimuth_rad or 0.0)
    assert round(math.degrees(slew.azimuth_rad)) == 120
    assert "120 deg (best view here: about 4 m expected)" in state.message


def test_without_advice_the_slew_follows_the_stars_azimuth() -> None:
    ev = StarsSolved("c1", True, n_matched=40, pointing_azimuth_rad=math.radians(300.0))
    state, _ = step(_star_solve_state(), ev, 1, CaptureOptions())
    assert round(math.degrees(state.target_azimuth_rad or 0.0)) == 300
    assert "best view" not in state.message


def test_the_runner_asks_the_advisor_and_keeps_the_sun_behind(monkeypatch) -> None:  # type: ignore[no-untyped-def]
    import numpy as np

    from horizon_nav.appliance import runner as runner_mod
    from horizon_nav.core.planning.far_view import RetryHeading

    seen: dict[str, object] = {}

    def fake_retry(terrain, *, lat_deg, lon_deg, camera, min_range_m, azimuths_deg,  # type: ignore[no-untyped-def]
                   sun_dir_body):  # fmt: skip
        seen.update(azimuths=np.asarray(azimuths_deg), min_range_m=min_range_m, sun=sun_dir_body)
        return RetryHeading(40.0, 5000.0, 3.0, far_enough=True)

    def fake_limit(terrain, lat, lon, *, map_sigma_m):  # type: ignore[no-untyped-def]
        seen["map_sigma_m"] = map_sigma_m
        return 600.0

    monkeypatch.setattr(runner_mod, "retry_heading", fake_retry)
    monkeypatch.setattr(runner_mod, "near_horizon_limit_m", fake_limit)
    sun_enu_az = 200.0  # the Sun in the south-south-west, 30 deg up

    class R:  # the runner's attributes _advice needs
        setup = type("S", (), {"advise_heading": True, "terrain": type("T", (), {"body": "moon"})(),
                                "camera_model": None,
                                "config_snapshot": {"solver": {"map_sigma_m": 2.5}}})()  # fmt: skip
        prior = type("P", (), {"lat_deg": 25.5, "lon_deg": 30.5})()

        def __init__(self) -> None:
            self._advice_cache: dict = {}  # type: ignore[type-arg]
            self._retry_az = None  # the last press asked for no other heading

        def _prior_position(self):  # type: ignore[no-untyped-def]
            return np.array([0.0, 0.0, 1_737_400.0])  # the north pole: ENU easy to read

    az = math.radians(sun_enu_az)
    from horizon_nav.appliance import retry_guidance as guidance_mod

    monkeypatch.setattr(guidance_mod, "sun_direction_body", lambda t, b, p: np.array(
        [math.sin(az) * math.cos(0.5), math.cos(az) * math.cos(0.5), math.sin(0.5)]))  # fmt: skip
    from horizon_nav.core.planning import far_view

    monkeypatch.setattr(far_view, "R_enu_from_body_radial", lambda p: np.eye(3))
    best = runner_mod.CaptureRunner._advice(R(), 0)  # type: ignore[arg-type]
    assert best == (40.0, 3.0)
    # far enough for the map (the near-horizon test's limit, from the stated map error)
    assert seen["min_range_m"] == 600.0 and seen["map_sigma_m"] == 2.5
    cands = seen["azimuths"]
    off = np.abs((cands - sun_enu_az + 180.0) % 360.0 - 180.0)  # type: ignore[operator]
    assert off.min() >= 100.0 and 20.0 in cands and 200.0 not in cands  # type: ignore[operator]
    assert np.asarray(seen["sun"])[2] == pytest.approx(math.sin(0.5))  # its crests' light


def _fault_result(kind: str, resolution_m: float | None = 300.0) -> dict:  # type: ignore[type-arg]
    reason = "integrity: the horizon in view is 300 m away (median), nearer than the map resolves"
    return {"ok": False, "reason": reason,
            "stages": {"solve": {"ok": False, "error_model": {"map_resolution_m": resolution_m}}},
            "integrity": {"status": "fault", "fault": kind, "reason": reason[11:],
                          "hypotheses": []}}  # fmt: skip


def test_after_a_near_horizon_fault_the_next_press_faces_a_far_enough_horizon(monkeypatch) -> None:  # type: ignore[no-untyped-def]
    import numpy as np

    from horizon_nav.appliance import retry_guidance as guidance_mod
    from horizon_nav.core.planning.far_view import RetryHeading

    seen: dict[str, object] = {}

    def fake_retry(terrain, *, lat_deg, lon_deg, camera, min_range_m, azimuths_deg,  # type: ignore[no-untyped-def]
                   avoid_azimuth_deg, sun_dir_body):  # fmt: skip
        seen.update(site=(lat_deg, lon_deg), min_range_m=min_range_m, avoid=avoid_azimuth_deg,
                    sun=list(sun_dir_body))  # fmt: skip
        return RetryHeading(
            212.0, 2400.0, 9.0, far_enough=min_range_m is None or min_range_m < 2400.0
        )

    monkeypatch.setattr(guidance_mod, "retry_heading", fake_retry)
    monkeypatch.setattr(
        guidance_mod, "headings_away_from_sun", lambda t, p, ns: np.arange(0, 360, 10.0)
    )
    monkeypatch.setattr(guidance_mod, "body_to_geodetic", lambda p, b: (0.1, 0.2, 0.0))
    monkeypatch.setattr(guidance_mod, "sun_at", lambda t, p, ns: np.array([0.0, 0.0, 1.0]))
    terrain = type("T", (), {"body": "moon"})()
    prior = np.array([1_737_400.0, 0.0, 0.0])
    result = _fault_result("near_horizon")
    az = guidance_mod.guide_next_press(result, terrain, None, 0, prior, 95.0)  # type: ignore[arg-type]
    assert az == 212.0 and result["integrity"]["suggested_azimuth_deg"] == 212.0
    assert seen == {"site": (math.degrees(0.1), math.degrees(0.2)), "min_range_m": 600.0,
                    "avoid": 95.0, "sun": [0.0, 0.0, 1.0]}  # fmt: skip
    for text in (result["reason"], result["integrity"]["reason"]):
        assert "press again facing 212°" in text and "2.4 km" in text, text
    # Where no heading is far enough (a 2 km map resolution: 4 km needed) it says to move.
    deep = _fault_result("near_horizon", resolution_m=2000.0)
    guidance_mod.guide_next_press(deep, terrain, None, 0, prior)  # type: ignore[arg-type]
    assert "move to higher, open ground" in deep["reason"], deep["reason"]
    # A fault that facing elsewhere cannot cure (the fix outside its prior) gets no heading.
    other = _fault_result("outside_prior")
    assert guidance_mod.guide_next_press(other, terrain, None, 0, prior) is None  # type: ignore[arg-type]
    assert "suggested_azimuth_deg" not in other["integrity"]
    assert guidance_mod.guide_next_press({"ok": True}, terrain, None, 0, prior) is None  # type: ignore[arg-type]
