"""Truth trajectories of the filter scenarios on GLD100."""

from __future__ import annotations

import math

import numpy as np
import pytest

from horizon_nav.core.camera import paper_camera
from horizon_nav.core.dem.errors import DemOutsideCoverage
from horizon_nav.core.frames import R_enu_from_body_radial, body_to_geodetic
from horizon_nav.core.horizon.predict import predict_camera_horizon
from horizon_nav.core.raytrace import terrain_heights
from horizon_nav.sim.trajectories import epoch_times, landmark_azimuth, rotation, traverse

LAT, LON = math.radians(25.5), math.radians(30.5)


def test_epoch_times_are_the_papers_schedule() -> None:
    t = epoch_times(60.0, 2.0)
    assert t.size == 31 and t[0] == 0.0 and t[-1] == 60.0
    with pytest.raises(ValueError, match="interval"):
        epoch_times(60.0, 0.0)


def _height_above_ground(terrain, p):  # type: ignore[no-untyped-def]
    lat, lon, h = body_to_geodetic(p, terrain.body)
    g, _ = terrain_heights(terrain, np.atleast_1d(lat), np.atleast_1d(lon))
    return float(h) - float(g[0])


def test_traverse_walks_at_constant_speed_toward_the_landmark(gld100_site) -> None:  # type: ignore[no-untyped-def]
    terrain, _obs = gld100_site
    heading = landmark_azimuth(terrain, LAT, LON)
    eps = traverse(terrain, LAT, LON, heading_rad=heading, speed_m_s=1.5,
                   times_s=epoch_times(60.0, 2.0))  # fmt: skip
    start = eps[0].p_body
    R0 = R_enu_from_body_radial(start)
    for ep in eps:
        d = R0 @ (ep.p_body - start)
        assert math.hypot(d[0], d[1]) == pytest.approx(1.5 * ep.t_s, abs=0.05)
        if ep.t_s > 0:
            assert math.atan2(d[0], d[1]) % (2 * math.pi) == pytest.approx(heading, abs=1e-3)
        assert _height_above_ground(terrain, ep.p_body) == pytest.approx(1.7, abs=1e-3)
        assert np.linalg.norm((R0 @ ep.v_body)[:2]) == pytest.approx(1.5, rel=0.01)
    # The camera sees the horizon at every epoch (it is aimed at it).
    cam = paper_camera()
    for ep in eps[::10]:
        seen = predict_camera_horizon(terrain, p_cam_body=ep.p_body,
                                      R_cam_from_body=ep.R_cam_from_body, camera=cam,
                                      n_points=64, fov_widening=1.0)  # fmt: skip
        assert seen.in_image.sum() > 32


def test_rotation_turns_a_full_circle_on_the_spot(gld100_site) -> None:  # type: ignore[no-untyped-def]
    terrain, _obs = gld100_site
    eps = rotation(terrain, LAT, LON, azimuth0_rad=0.3, times_s=epoch_times(60.0, 2.0))
    az = np.unwrap([ep.azimuth_rad for ep in eps])
    assert az[-1] - az[0] == pytest.approx(2 * math.pi, abs=1e-9)
    assert np.allclose(np.diff(az), 2 * math.pi / 30)
    assert all(np.array_equal(ep.p_body, eps[0].p_body) for ep in eps)
    assert all(not ep.v_body.any() for ep in eps)


def test_a_traverse_off_the_dem_is_refused(gld100_site) -> None:  # type: ignore[no-untyped-def]
    terrain, _obs = gld100_site
    with pytest.raises(DemOutsideCoverage, match="leaves the DEM"):
        traverse(terrain, LAT, LON, heading_rad=0.0, speed_m_s=2000.0,
                 times_s=epoch_times(60.0, 2.0))  # fmt: skip
