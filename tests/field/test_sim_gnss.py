"""`sim.gnss.simulated_gnss_fixes`: receiver epochs on whole seconds, the noise it is asked for
about the ellipsoid normal, fixes a capture bundle accepts."""

from __future__ import annotations

import math

import numpy as np
import pytest

from horizon_nav.core.bodies import EARTH
from horizon_nav.core.bundle import check_gnss
from horizon_nav.core.frames import R_enu_from_body, geodetic_to_body
from horizon_nav.sim.gnss import epochs_ns, simulated_gnss_fixes

S = 1_000_000_000
T0 = 1_798_833_600_000_000_000


def test_epochs_are_whole_seconds_within_the_interval() -> None:
    assert epochs_ns(T0 + 1, T0 + 3 * S) == [T0 + S, T0 + 2 * S, T0 + 3 * S]
    assert epochs_ns(T0, T0 + S // 2, rate_hz=4.0) == [T0, T0 + S // 4, T0 + S // 2]
    assert epochs_ns(T0 + 1, T0 + S - 1) == []
    with pytest.raises(ValueError, match="rate_hz"):
        epochs_ns(T0, T0 + S, rate_hz=0.0)


def test_noise_is_east_north_up_about_the_ellipsoid_normal() -> None:
    lat, lon, h = 34.29, -118.2, 900.0
    fixes = simulated_gnss_fixes(lat, lon, h, t0_ns=T0, t1_ns=T0 + 3999 * S,
                                 sigma_horizontal_m=1.5, sigma_vertical_m=3.0,
                                 rng=np.random.default_rng(0))  # fmt: skip
    assert len(fixes) == 4000
    assert check_gnss({"receiver": "sim", "fixes": fixes}, source="test")["fixes"] == fixes
    p0 = geodetic_to_body(math.radians(lat), math.radians(lon), h, EARTH)
    pts = geodetic_to_body(np.radians([f["lat_deg"] for f in fixes]),
                           np.radians([f["lon_deg"] for f in fixes]),
                           np.array([f["height_m"] for f in fixes]), EARTH)  # fmt: skip
    e = (pts - p0) @ R_enu_from_body(math.radians(lat), math.radians(lon)).T
    np.testing.assert_allclose(np.std(e, axis=0), [1.5, 1.5, 3.0], rtol=0.05)
    np.testing.assert_allclose(np.mean(e, axis=0), 0.0, atol=0.15)
    # the height error is the up error: the noise is about the normal, not the radial
    np.testing.assert_allclose(np.array([f["height_m"] for f in fixes]) - h, e[:, 2], atol=1e-3)


def test_zero_noise_reports_the_truth() -> None:
    (f,) = simulated_gnss_fixes(34.29, -118.2, 900.0, t0_ns=T0, t1_ns=T0, sigma_horizontal_m=0.0,
                                sigma_vertical_m=0.0, rng=np.random.default_rng(0), quality=4,
                                hdop=0.6)  # fmt: skip
    assert f["lat_deg"] == pytest.approx(34.29, abs=1e-12)
    assert f["lon_deg"] == pytest.approx(-118.2, abs=1e-12)
    assert f["height_m"] == pytest.approx(900.0, abs=1e-6)
    assert (f["t_ns"], f["quality"], f["hdop"]) == (T0, 4, 0.6)
