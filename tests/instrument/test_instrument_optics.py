"""The optics calculator against hand-computed numbers for the RPi HQ + Fujinon 12.5 mm."""

from __future__ import annotations

import itertools
import math

import pytest

from horizon_nav.core.camera import raspberry_pi_hq_12mm5
from horizon_nav.instrument.optics import (
    VEGA_V0_PHOTONS_M2_S_NM,
    Lens,
    Optics,
    Sensor,
    StarBudget,
    limiting_magnitude,
    pixel_footprint,
    stars_brighter_than,
)
from horizon_nav.instrument.tradestudy import default_optics


@pytest.fixture(scope="module")
def hq() -> Optics:
    return default_optics()


def test_default_is_the_papers_pick(hq: Optics) -> None:
    assert hq.sensor.name == "rpi_hq"
    assert (hq.sensor.width_px, hq.sensor.height_px, hq.sensor.pixel_um) == (4056, 3040, 1.55)
    assert (hq.lens.focal_mm, hq.lens.f_number) == (12.5, 1.6)


def test_fov_ifov_by_hand(hq: Optics) -> None:
    # 4056 px x 1.55 um = 6.2868 mm across; 3040 x 1.55 um = 4.712 mm down
    assert hq.ifov_rad == pytest.approx(1.55e-3 / 12.5, rel=1e-12)  # 124 urad
    assert math.degrees(hq.hfov_rad) == pytest.approx(2 * math.degrees(math.atan(3.1434 / 12.5)))
    assert math.degrees(hq.hfov_rad) == pytest.approx(28.231, abs=1e-3)
    assert math.degrees(hq.vfov_rad) == pytest.approx(21.348, abs=1e-3)
    assert hq.focal_px == pytest.approx(8064.516, abs=1e-3)
    # the core camera preset agrees (its FOV spans pixel edges: the same 4056 px)
    cam = raspberry_pi_hq_12mm5()
    assert cam.fx_px == pytest.approx(hq.focal_px)
    assert cam.hfov_rad == pytest.approx(hq.hfov_rad, rel=1e-9)


def test_footprint(hq: Optics) -> None:
    assert pixel_footprint(hq.ifov_rad, 5000.0) == pytest.approx(0.62)
    assert pixel_footprint(hq.ifov_rad, 5000.0, grazing_deg=30.0) == pytest.approx(1.24)
    assert pixel_footprint(hq.ifov_rad, 0.0) == 0.0
    with pytest.raises(ValueError, match="grazing"):
        pixel_footprint(hq.ifov_rad, 100.0, grazing_deg=0.0)


def test_limiting_magnitude_by_hand(hq: Optics) -> None:
    # photon budget typed out: F0 A tau QE band t eta vs the SNR-5 threshold
    f0 = 3.63e-11 / (6.62607015e-34 * 299_792_458.0 / 545e-9)
    assert f0 == pytest.approx(VEGA_V0_PHOTONS_M2_S_NM)
    assert f0 == pytest.approx(9.96e7, rel=1e-3)
    area = math.pi * (12.5e-3 / 1.6 / 2) ** 2
    s_v0 = f0 * area * 0.9 * 0.35 * 300.0 * 0.1 * 0.8
    bg = 9 * (0.5 * 0.1 + 3.0**2)
    s_needed = 0.5 * (25 + math.sqrt(625 + 100 * bg))
    expected = 2.5 * math.log10(s_v0 / s_needed)
    got = limiting_magnitude(hq.sensor, hq.lens, 0.1)
    assert got == pytest.approx(expected, abs=1e-9)
    assert got == pytest.approx(6.96, abs=0.01)


def test_limiting_magnitude_monotonic_and_plausible(hq: Optics) -> None:
    exposures = [0.01, 0.03, 0.1, 0.3, 1.0, 3.0]
    mags = [limiting_magnitude(hq.sensor, hq.lens, t) for t in exposures]
    assert all(b > a for a, b in itertools.pairwise(mags))
    # read-noise limited: +2.5 mag per decade; never more
    assert mags[4] - mags[2] == pytest.approx(2.5, abs=0.15)
    assert 5.0 < mags[2] < 8.5  # a 7.8 mm aperture at 0.1 s: about 7th magnitude
    # enough stars for lost-in-space identification (the star database goes to 7.5)
    omega = 4 * math.asin(math.sin(hq.hfov_rad / 2) * math.sin(hq.vfov_rad / 2))
    assert stars_brighter_than(mags[2], omega) > 50
    # Earth's night sky costs magnitude; a brighter sky costs more; bigger lens gains
    dark = limiting_magnitude(hq.sensor, hq.lens, 1.0, StarBudget(sky_mag_arcsec2=21.0))
    town = limiting_magnitude(hq.sensor, hq.lens, 1.0, StarBudget(sky_mag_arcsec2=18.0))
    assert town < dark < mags[4]
    big = Lens("big", focal_mm=12.5, f_number=0.8)
    assert limiting_magnitude(hq.sensor, big, 0.1) > mags[2] + 1.0
    assert limiting_magnitude(hq.sensor, hq.lens, 0.1, StarBudget(snr=10.0)) < mags[2]


def test_star_counts() -> None:
    assert stars_brighter_than(6.0, 4 * math.pi) == pytest.approx(5000, rel=0.1)
    assert stars_brighter_than(9.0, 4 * math.pi) == pytest.approx(120_000, rel=0.1)


def test_bad_inputs() -> None:
    with pytest.raises(ValueError, match="qe"):
        Sensor("x", 10, 10, 1.0, qe=1.5, read_noise_e=1.0)
    with pytest.raises(ValueError, match="positive"):
        Lens("x", focal_mm=0.0, f_number=1.4)
    hq = default_optics()
    with pytest.raises(ValueError, match="exposure"):
        limiting_magnitude(hq.sensor, hq.lens, 0.0)
