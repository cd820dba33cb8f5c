"""The attitude-position trade along a fit's weak axis: a second well where the turn trades
with the position. A rendered demo-terrain press (`batch.rendered_integrity`, seed 8, run 31:
its true pose and the attitude its stars and gyro gave, 2.3 in NEES of its own prior) fixed
41 m off with 279" of yaw and an HPL of 66 m, misleading. The horizon here is the render's
own sub-pixel skyline at the true pose, with no extraction error, so the well the fit must
find is the truth's."""

from __future__ import annotations

import math

import numpy as np
import pytest

from horizon_nav.commands.terrain_source import choose_terrain
from horizon_nav.core.attitude_prior import AttitudePrior
from horizon_nav.core.camera import paper_camera
from horizon_nav.core.dem.site import load_site_terrain
from horizon_nav.core.frames import R_enu_from_body_radial
from horizon_nav.core.horizon.predict import observer_above_ground
from horizon_nav.core.locate import LocateFix
from horizon_nav.core.locate_bundle import attitude_fit_options
from horizon_nav.core.locate_profile import ProfileLocateOptions, locate_profile
from horizon_nav.core.pnp import so3_exp
from horizon_nav.core.press_errors import press_fit_options
from horizon_nav.sim.render_horizon import render_horizon

P_TRUE = np.array([1352326.4225287528, 796177.5646979315, 745446.1522732114])
R_TRUE = np.array([[-0.443017112266, -0.083283673152, 0.892636358226],
                   [-0.769464245044, -0.475630536196, -0.426263262125],
                   [0.46006587989, -0.875693680932, 0.146628657964]])  # fmt: skip
# R_given = exp([w]x) R_true: the chain's attitude error, horizon camera axes (rad)
W_GIVEN = np.array([-0.000332595, 0.000407123, 0.000484383])
ATTITUDE_COV = np.array([[2.192921e-07, 1.503360e-10, 1.162111e-09],
                         [1.503360e-10, 2.168834e-07, 3.741069e-09],
                         [1.162111e-09, 3.741069e-09, 2.129733e-07]])  # fmt: skip
PRIOR_DEG = (25.403546764481057, 30.4779196189872)
SUN_DIR_BODY = np.array([-0.31742558805644455, 0.9481850561030155, -0.013641679879754997])


@pytest.mark.usefixtures("builtin_cache")
def test_the_truth_well_down_the_weak_axis_is_found_with_the_turn_it_needs() -> None:
    choice = choose_terrain(None)
    terrain = load_site_terrain(choice.paths, lat_deg=25.5, lon_deg=30.5, radius_m=120e3)
    cam = paper_camera()
    rendered = render_horizon(terrain, camera=cam, p_cam_body=P_TRUE, R_cam_from_body=R_TRUE,
                              sun_dir_body=SUN_DIR_BODY, rng=np.random.default_rng(0))  # fmt: skip
    v = rendered.skyline_v_px
    u = np.flatnonzero(np.isfinite(v)).astype(np.float64)
    uv = np.column_stack((u, v[np.isfinite(v)]))  # one point per column, as extraction gives
    prior = AttitudePrior(covariance_rad2=ATTITUDE_COV, terms={})
    fit, _ = press_fit_options(attitude_fit_options(prior), terrain, lat_deg=PRIOR_DEG[0],
                               lon_deg=PRIOR_DEG[1], body="moon", pixel_sigma_px=0.03)  # fmt: skip
    p_prior = observer_above_ground(
        terrain, math.radians(PRIOR_DEG[0]), math.radians(PRIOR_DEG[1])
    ).p_body  # as locate_bundle's
    fix = locate_profile(terrain, camera=cam, uv_observed_px=uv,
                         R_cam_from_body=so3_exp(W_GIVEN) @ R_TRUE,
                         prior_position_body_m=p_prior,
                         prior_covariance_body_m2=np.eye(3) * 500.0**2,
                         options=ProfileLocateOptions(fit=fit))  # fmt: skip
    assert isinstance(fix, LocateFix), fix.reason
    d = (R_enu_from_body_radial(P_TRUE) @ (fix.position_body_m - P_TRUE))[:2]
    assert float(np.hypot(d[0], d[1])) < 3.0, d
    assert fix.integrity is not None
    assert float(np.hypot(d[0], d[1])) <= fix.integrity.hpl_m
