"""GNSS truth into the capture bundle: the sim receiver at the world's clock, a press on
simulated hardware writing gnss.json, and a receiver that fails now and then never stopping a
capture (its errors are counted)."""

from __future__ import annotations

import math
from pathlib import Path

import numpy as np
import pytest

from horizon_nav.appliance.capture import Phase
from horizon_nav.appliance.config import ConfigError, load
from horizon_nav.appliance.hal.base import Gnss, GnssFix, HalError
from horizon_nav.appliance.hal.clock_sim import SimClock
from horizon_nav.appliance.hal.gnss_sim import SimGnss, SimGnssOptions
from horizon_nav.appliance.hal.sim_world import SimWorld
from horizon_nav.appliance.runner import CaptureRunner
from horizon_nav.appliance.sim_device import SimDeviceOptions, build_sim_device
from horizon_nav.appliance.storage import BundleStore
from horizon_nav.core.bundle import read_bundle
from horizon_nav.core.camera import CameraModel
from horizon_nav.core.frames import R_enu_from_body, geodetic_to_body

F = 128.0 / math.tan(math.radians(15.0))
SMALL = CameraModel(width_px=256, height_px=256, fx_px=F, fy_px=F, cx_px=127.5, cy_px=127.5)
S = 1_000_000_000
T0 = 1_798_800_000_000_000_000 + 250_000_000  # not on a whole second


def _enu_errors(fixes: list[dict], lat: float, lon: float, h: float, body) -> np.ndarray:  # type: ignore[no-untyped-def,type-arg]
    p0 = geodetic_to_body(math.radians(lat), math.radians(lon), h, body)
    pts = geodetic_to_body(np.radians([f["lat_deg"] for f in fixes]),
                           np.radians([f["lon_deg"] for f in fixes]),
                           np.array([f["height_m"] for f in fixes]), body)  # fmt: skip
    out: np.ndarray = (pts - p0) @ R_enu_from_body(math.radians(lat), math.radians(lon)).T
    return out


def test_sim_gnss_gives_one_fix_per_second_of_sim_time_around_the_truth(gld100_site) -> None:  # type: ignore[no-untyped-def]
    terrain, _obs = gld100_site
    clock = SimClock(T0)
    world = SimWorld(terrain, lat_deg=25.5, lon_deg=30.5, clock=clock, camera=SMALL)
    gnss = SimGnss(world, SimGnssOptions(sigma_horizontal_m=1.5, sigma_vertical_m=3.0))
    assert isinstance(gnss, Gnss)
    assert gnss.read() == []  # no epoch has passed
    clock.advance(0.5)
    assert gnss.read() == []  # 0.75 s past the second
    clock.advance(0.3)
    (first,) = gnss.read()  # the epoch at the next whole second
    assert first.t_ns == T0 - 250_000_000 + S
    assert (first.quality, first.hdop, first.satellites) == (1, 0.9, 12)
    clock.advance(998.95)
    fixes = [first, *gnss.read()]
    t = np.array([f.t_ns for f in fixes])
    assert len(fixes) == 1000 and np.all(np.diff(t) == S)
    assert gnss.read() == []  # handed over once
    e = _enu_errors([f.__dict__ for f in fixes], gnss.truth_lat_deg, gnss.truth_lon_deg,
                    gnss.truth_height_m, terrain.body)  # fmt: skip
    # 1000 draws: the sample sigmas within ~10 % of the configured ones, no bias
    assert np.std(e[:, 0]) == pytest.approx(1.5, rel=0.1)
    assert np.std(e[:, 1]) == pytest.approx(1.5, rel=0.1)
    assert np.std(e[:, 2]) == pytest.approx(3.0, rel=0.1)
    assert abs(np.mean(e[:, 2])) < 0.3
    # the truth is the world's observer (1.7 m above the DEM)
    assert gnss.truth_height_m == pytest.approx(world.observer.height_m, abs=1e-6)


def test_config_accepts_the_sim_backend_and_checks_its_sigmas() -> None:
    assert load(overrides=["gnss.backend=sim"]).gnss.backend == "sim"
    with pytest.raises(ConfigError, match="sim_sigma"):
        load(overrides=["gnss.backend=sim", "gnss.sim_sigma_vertical_m=-1"])


def _capture(gld100_site, star_cache_dir: Path, tmp_path: Path, gnss_options=None,  # type: ignore[no-untyped-def]
             gnss=None):  # fmt: skip
    terrain, _obs = gld100_site
    sim, setup = build_sim_device(
        terrain, lat_deg=25.5, lon_deg=30.5, cache_dir=star_cache_dir, camera=SMALL,
        options=SimDeviceOptions(speed=4.0, slew_s=2.0, gnss=gnss_options),
    )  # fmt: skip
    if gnss is not None:
        sim.devices.gnss = gnss(sim.devices.clock)
    runner = CaptureRunner(sim.devices, setup, BundleStore(tmp_path / "captures"))
    # the device idles before the press: the receiver's fixes from before the star image
    end = sim.devices.clock.now_ns() + 4 * S
    while sim.devices.clock.now_ns() < end:
        runner.poll()
        sim.devices.clock.sleep(0.05)
    try:
        rec = runner.capture(timeout_s=120)
    finally:
        runner.close()
    # The press ran to its end: stored and solved. (Whether the solve succeeds is not what is
    # tested here; under CPU load the wall-clock-driven sim slew can fail its gate.)
    last = rec.states[-1]
    assert last.phase in (Phase.FIX, Phase.FAILED) and rec.bundle is not None, last.message
    assert rec.result is not None, last.message
    return runner, read_bundle(rec.bundle)


def test_a_press_stores_the_sim_receivers_fixes_in_gnss_json(gld100_site, star_cache_dir,  # type: ignore[no-untyped-def]
                                                              tmp_path) -> None:  # fmt: skip
    runner, b = _capture(gld100_site, star_cache_dir, tmp_path, gnss_options=SimGnssOptions())
    assert b.gnss is not None and b.gnss["receiver"] == "sim"
    t = np.array([f["t_ns"] for f in b.gnss["fixes"]])
    star, horizon = b.info.star.t_ns, b.info.horizon.t_ns
    # from shortly before the star image until after the horizon image, every second
    assert star - 4 * S <= t[0] <= star and t[-1] >= horizon
    assert np.all(np.diff(t) == S)
    assert b.truth is not None
    e = _enu_errors(b.gnss["fixes"], b.truth["lat_deg"], b.truth["lon_deg"], b.truth["height_m"],
                    runner.setup.terrain.body)  # fmt: skip
    assert np.all(np.abs(e[:, :2]) < 1.5 * 6) and np.all(np.abs(e[:, 2]) < 3.0 * 6)
    assert runner.gnss_status.errors == 0 and runner.gnss_status.fixes >= len(t)
    # the device clock when read: the sim receiver has no latency and the runner polls at
    # 5 Hz when idle (fixes that came while it was solving the stars are read late)
    lag = np.array([f["received_t_ns"] for f in b.gnss["fixes"]]) - t
    assert np.all(lag >= 0) and lag.min() < 0.3 * S


class FlakyGnss:
    """A receiver at a fixed position whose reads fail every third time (a loose cable)."""

    name = "flaky"

    def __init__(self, clock) -> None:  # type: ignore[no-untyped-def]
        self.clock = clock
        self.calls = 0
        self.last = clock.now_ns() // S

    def read(self) -> list[GnssFix]:
        self.calls += 1
        if self.calls % 3 == 0:
            raise HalError("GNSS flaky: the serial port failed")
        if self.calls % 7 == 0:
            raise RuntimeError("a backend bug")
        now = self.clock.now_ns() // S
        out = [GnssFix(k * S, 25.5, 30.5, 100.0, 4, float("nan"), 9)
               for k in range(self.last + 1, now + 1)]  # fmt: skip
        self.last = now
        return out

    def close(self) -> None:
        pass


def test_a_failing_receiver_never_stops_a_capture(gld100_site, star_cache_dir,  # type: ignore[no-untyped-def]
                                                  tmp_path) -> None:  # fmt: skip
    runner, b = _capture(gld100_site, star_cache_dir, tmp_path, gnss=FlakyGnss)
    assert b.result is not None
    assert b.result["ok"] or "gnss" not in str(b.result["reason"]).lower(), b.result["reason"]
    assert runner.gnss_status.errors > 0 and runner.gnss_status.backend == "flaky"
    assert b.gnss is not None and b.gnss["receiver"] == "flaky" and b.gnss["fixes"]
    # fixes that arrived around the press; the receiver left HDOP empty -> null
    assert {f["quality"] for f in b.gnss["fixes"]} == {4}
    assert all(f["hdop"] is None for f in b.gnss["fixes"])
    assert b.gnss["fixes"][-1]["t_ns"] >= b.info.horizon.t_ns
