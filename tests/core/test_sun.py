"""Attitude by day on Earth: the Sun's disc, refraction, and Sun + gravity (TRIAD)."""

from __future__ import annotations

import math

import numpy as np
import pytest
from scipy.spatial.transform import Rotation

from horizon_nav.core.bodies import EARTH
from horizon_nav.core.camera import paper_camera
from horizon_nav.core.frames import (
    R_cam_from_enu,
    R_enu_from_body,
    azimuth_elevation_enu,
    geodetic_to_body,
)
from horizon_nav.core.stars.frames import refraction_lift_rad, sun_direction_body
from horizon_nav.core.stars.refraction import refracted_directions
from horizon_nav.core.sun import (
    SunDiscFailed,
    SunGravityFailed,
    find_sun_disc,
    gravity_up_cam,
    sun_gravity_attitude,
)
from horizon_nav.core.sun.disc import SUN_RADIUS_RAD
from horizon_nav.sim.imu import PROFILES
from horizon_nav.sim.render_sun import render_sun

CAM = paper_camera()
R_IC = np.array([[0.0, 0.0, 1.0], [-1.0, 0.0, 0.0], [0.0, -1.0, 0.0]])
T_DAY = 1_798_833_600_000_000_000  # 2027-01-01T20:00Z: noon in California
LAT, LON = math.radians(34.3), math.radians(-118.2)


def test_refraction_matches_the_standard_values() -> None:
    lift = np.degrees(refraction_lift_rad(np.radians([0.0, 10.0, 45.0, 90.0]))) * 60.0
    assert lift[0] == pytest.approx(29.0, abs=0.5)  # arcmin at a true altitude of 0
    assert lift[1] == pytest.approx(5.4, abs=0.1)
    assert lift[2] == pytest.approx(1.0, abs=0.05)
    assert lift[3] == pytest.approx(0.0, abs=0.01)
    up = np.array([0.0, 0.0, 1.0])
    v = np.array([[math.cos(math.radians(45)), 0.0, math.sin(math.radians(45))]])
    w = refracted_directions(v, up)[0]
    assert math.degrees(math.asin(w[2])) - 45.0 == pytest.approx(lift[2] / 60.0, rel=1e-6)


def test_the_sun_is_where_it_should_be_at_noon_in_california() -> None:
    s = sun_direction_body(T_DAY, EARTH, geodetic_to_body(LAT, LON, 0.0, EARTH))
    az, el = azimuth_elevation_enu(R_enu_from_body(LAT, LON) @ s)
    # Local solar noon is ~19:55 UTC at -118.2 E; in early January the Sun culminates
    # at 90 - 34.3 - 23.0 = 32.7 deg.
    assert math.degrees(float(az)) % 360 == pytest.approx(181.0, abs=2.0)
    assert math.degrees(float(el)) == pytest.approx(32.7, abs=0.5)


def test_the_disc_centre_is_found_to_a_few_hundredths_of_a_pixel() -> None:
    rng = np.random.default_rng(3)
    errs = []
    for _ in range(10):
        d = np.array([rng.normal(0, 0.05), rng.normal(0, 0.05), 1.0])
        img = render_sun(CAM, d, rng)
        disc = find_sun_disc(img, expected_radius_px=SUN_RADIUS_RAD * CAM.fx_px)
        assert not isinstance(disc, SunDiscFailed), disc
        errs.append(disc.uv_px - CAM.project(d.reshape(1, 3))[0])
        assert disc.radius_px == pytest.approx(SUN_RADIUS_RAD * CAM.fx_px, rel=0.1)
    assert np.sqrt(np.mean(np.square(errs))) < 0.05


def test_no_sun_a_cut_disc_and_two_suns_are_refused_with_reasons() -> None:
    rng = np.random.default_rng(4)
    dark = render_sun(CAM, np.array([0.0, 0.0, -1.0]), rng)  # behind the camera
    assert "no Sun" in find_sun_disc(dark).reason  # type: ignore[union-attr]
    edge = CAM.unproject(np.array([[1.0, 500.0]]))[0]
    assert "border" in find_sun_disc(render_sun(CAM, edge, rng)).reason  # type: ignore[union-attr]
    a = render_sun(CAM, np.array([-0.1, 0.0, 1.0]), rng).astype(np.int32)
    b = render_sun(CAM, np.array([0.1, 0.0, 1.0]), rng).astype(np.int32)
    two = np.clip(a + b - 100, 0, 65535).astype(np.uint16)
    assert "bright regions" in find_sun_disc(two).reason  # type: ignore[union-attr]


def _trial(rng: np.random.Generator, profile: str) -> tuple[np.ndarray, np.ndarray]:
    m = PROFILES[profile]
    t = T_DAY + int(rng.uniform(-2, 2) * 3600e9)
    p = geodetic_to_body(LAT, LON, 1000.0, EARTH)
    E = R_enu_from_body(LAT, LON)
    up = E[2]
    s = sun_direction_body(t, EARTH, p)
    s_app = refracted_directions(s, up)[0]
    az, el = azimuth_elevation_enu(E @ s_app)
    R = R_cam_from_enu(float(az) + rng.normal(0, 0.03), float(el) + rng.normal(0, 0.03),
                       rng.normal(0, 0.05)) @ E  # fmt: skip
    disc = find_sun_disc(render_sun(CAM, R @ s_app, rng))
    assert not isinstance(disc, SunDiscFailed)
    f = (R_IC @ R @ up) * 9.80665 + rng.normal(0, m.accel_bias, 3)
    f = f + rng.normal(0, m.accel_noise_density * math.sqrt(200.0), (400, 3))
    lift = float(refraction_lift_rad(math.asin(float(s @ up))))
    att = sun_gravity_attitude(disc.uv_px, sun_sigma_px=disc.sigma_px, camera=CAM,
                               up_cam=gravity_up_cam(f, R_IC),
                               gravity_sigma_rad=m.accel_bias / 9.80665, sun_dir_body=s,
                               up_body=up, refraction_lift_rad=lift)  # fmt: skip
    assert not isinstance(att, SunGravityFailed), att
    d = Rotation.from_matrix(att.R_cam_from_body @ R.T).as_rotvec()
    return d, att.covariance_rad2


def test_sun_and_gravity_give_the_attitude_within_its_stated_covariance() -> None:
    """The accuracy stated in the README: tactical IMU, ~6" across the Sun line, ~70" about
    it (the gravity's 300 ug); the covariance is consistent (mean NEES near 3)."""
    rng = np.random.default_rng(5)
    trials = [_trial(rng, "tactical") for _ in range(40)]
    e = np.degrees(np.array([d for d, _ in trials])) * 3600.0
    nees = [d @ np.linalg.solve(c, d) for d, c in trials]
    assert np.sqrt(np.mean(e[:, :2] ** 2)) < 8.0  # arcsec, across the Sun line, per axis
    assert 30.0 < np.sqrt(np.mean(e[:, 2] ** 2)) < 120.0  # about it: the accelerometer bias
    assert 1.5 < np.mean(nees) < 5.0


def test_a_sun_at_the_zenith_or_a_wrong_clock_is_refused() -> None:
    up = np.array([0.0, 0.0, 1.0])
    att = sun_gravity_attitude(np.array([511.5, 511.5]), sun_sigma_px=0.05, camera=CAM,
                               up_cam=np.array([0.0, 0.0, 1.0]), gravity_sigma_rad=3e-4,
                               sun_dir_body=up, up_body=up)  # fmt: skip
    assert isinstance(att, SunGravityFailed) and "zenith" in att.reason
    s = np.array([math.cos(0.5), 0.0, math.sin(0.5)])
    up_cam = np.array([0.0, -math.cos(0.9), math.sin(0.9)])  # 0.4 rad off what it should be
    att = sun_gravity_attitude(np.array([511.5, 511.5]), sun_sigma_px=0.05, camera=CAM,
                               up_cam=up_cam, gravity_sigma_rad=3e-4, sun_dir_body=s,
                               up_body=up)  # fmt: skip
    assert isinstance(att, SunGravityFailed) and "clock" in att.reason
