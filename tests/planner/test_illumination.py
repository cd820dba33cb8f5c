"""Lit crests: the planner's model against the renderer, and the heading advisor keeping to
views whose skyline the Sun lights (a shadowed crest does not stand against a black sky)."""

from __future__ import annotations

import math

import numpy as np
import pytest

from horizon_nav.core.bodies import EARTH, MOON
from horizon_nav.core.camera import paper_camera
from horizon_nav.core.dem.terrain import Terrain
from horizon_nav.core.frames import R_cam_from_enu
from horizon_nav.core.horizon.predict import HorizonOptions, Observer, horizon_profile
from horizon_nav.core.planning import advise_heading
from horizon_nav.core.planning.advise import MIN_LIT_FRACTION
from horizon_nav.core.planning.illumination import lit_crests
from horizon_nav.sim.render_horizon import (
    HorizonRenderOptions,
    render_horizon,
    sun_direction_from_enu,
)


def _rendered_lit(terrain: Terrain, obs: Observer, az_deg: float, sun: np.ndarray
                  ) -> tuple[np.ndarray, np.ndarray]:  # fmt: skip
    """(model, render) lit flags for the crests of a 512 px view facing ``az_deg``: the
    render's two rows below its skyline in the crest's column hold any light."""
    cam = paper_camera().resized(width_px=512, height_px=512)
    az = math.radians(az_deg)
    el = float(horizon_profile(terrain, obs, np.array([az]), HorizonOptions()).elevation_rad[0])
    R = R_cam_from_enu(az, el) @ obs.R_enu_from_body
    r = render_horizon(terrain, camera=cam, p_cam_body=obs.p_body, R_cam_from_body=R,
                       sun_dir_body=sun, rng=np.random.default_rng(0),
                       options=HorizonRenderOptions(sky="black"))  # fmt: skip
    prof = horizon_profile(terrain, obs, az + np.linspace(-0.25, 0.25, 200), HorizonOptions())
    X = prof.p_body[prof.ok]
    model = lit_crests(terrain, X, sun, observer_body=obs.p_body)
    cols = np.round(cam.project((X - obs.p_body) @ R.T)[:, 0]).astype(int)
    keep = (cols >= 0) & (cols < cam.width_px) & np.isfinite(r.skyline_v_px[np.clip(cols, 0, 511)])
    rendered = np.array([
        float(r.radiance[math.ceil(r.skyline_v_px[c]):math.ceil(r.skyline_v_px[c]) + 2, c].max())
        > 0.02 for c in cols[keep]
    ])  # fmt: skip
    return model[keep], rendered


@pytest.mark.parametrize(
    ("az_deg", "sun_off_deg", "sun_el_deg"), [(0.0, 100.0, 8.0), (270.0, 90.0, 3.0)]
)
def test_lit_crests_agree_with_the_renderer(gld100_site, az_deg: float, sun_off_deg: float,
                                            sun_el_deg: float) -> None:  # type: ignore[no-untyped-def]  # fmt: skip
    terrain, obs = gld100_site
    sun = sun_direction_from_enu(obs.R_enu_from_body, math.radians(az_deg + sun_off_deg),
                                 math.radians(sun_el_deg))  # fmt: skip
    model, rendered = _rendered_lit(terrain, obs, az_deg, sun)
    assert 0.05 < rendered.mean() < 0.97  # a view with both: the test can tell them apart
    assert (model == rendered).mean() >= 0.9


def test_a_crest_facing_away_from_a_low_sun_is_dark_and_one_facing_it_lit(gld100_site
                                                                          ) -> None:  # type: ignore[no-untyped-def]  # fmt: skip
    terrain, obs = gld100_site
    az = math.radians(180.0)
    prof = horizon_profile(terrain, obs, az + np.linspace(-0.2, 0.2, 64), HorizonOptions())
    X = prof.p_body[prof.ok]
    behind = sun_direction_from_enu(obs.R_enu_from_body, az + math.pi, math.radians(20.0))
    ahead = sun_direction_from_enu(obs.R_enu_from_body, az, math.radians(2.0))
    assert lit_crests(terrain, X, behind, observer_body=obs.p_body).mean() > 0.95
    assert lit_crests(terrain, X, ahead, observer_body=obs.p_body).mean() < 0.2
    with pytest.raises(ValueError, match="sun_dir_body"):
        lit_crests(terrain, X, np.zeros(3))


def test_the_advisor_keeps_to_views_the_sun_lights(gld100_site) -> None:  # type: ignore[no-untyped-def]
    terrain, obs = gld100_site
    sun = sun_direction_from_enu(obs.R_enu_from_body, math.radians(90.0), math.radians(5.0))
    kw = dict(lat_deg=25.5, lon_deg=30.5, camera=paper_camera())
    dark = advise_heading(terrain, **kw)  # type: ignore[arg-type]
    lit = advise_heading(terrain, sun_dir_body=sun, **kw)  # type: ignore[arg-type]
    assert (dark.lit_fraction == 1.0).all()  # no Sun given: illumination left out
    toward = np.abs((lit.azimuths_deg - 90.0 + 180.0) % 360.0 - 180.0) <= 30.0
    assert (lit.lit_fraction[toward] < 0.5).all()  # facing a low Sun: the crests' backs
    assert np.isinf(lit.sigma_by_azimuth_m[lit.lit_fraction < MIN_LIT_FRACTION]).all()
    assert lit.best_azimuth_deg is not None
    k = int(np.flatnonzero(lit.azimuths_deg == lit.best_azimuth_deg)[0])
    assert lit.lit_fraction[k] >= MIN_LIT_FRACTION
    assert np.isfinite(dark.sigma_by_azimuth_m[toward]).any()  # what the Sun took away


def test_only_a_black_sky_hides_shadowed_crests() -> None:
    assert MOON.black_sky
    assert not EARTH.black_sky  # a bright sky stands over dark ground as over lit
