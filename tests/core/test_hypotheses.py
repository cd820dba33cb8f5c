"""`keep_hypotheses`: which minima are other places, and which are the fit's own valley seen
wider than its covariance says."""

from __future__ import annotations

from types import SimpleNamespace

import numpy as np
import pytest

from horizon_nav.core.bodies import body_by_name
from horizon_nav.core.frames import R_enu_from_body_radial, geodetic_to_body
from horizon_nav.core.profile_fit import ProfileFitOptions, hypotheses

N_PIXELS = 64


def _rotated(sigma_narrow: float, sigma_long: float) -> np.ndarray:
    """(2, 2) east-north covariance, its long axis 30 deg east of north."""
    a = np.radians(30.0)
    V = np.array([[np.cos(a), np.sin(a)], [-np.sin(a), np.cos(a)]])  # columns: narrow, long
    return V @ np.diag([sigma_narrow**2, sigma_long**2]) @ V.T


def _at(p0: np.ndarray, narrow_m: float, long_m: float) -> np.ndarray:
    """The body point this far along the narrow and long axes of `_rotated` from p0."""
    a = np.radians(30.0)
    en = narrow_m * np.array([np.cos(a), -np.sin(a)]) + long_m * np.array([np.sin(a), np.cos(a)])
    return p0 + R_enu_from_body_radial(p0)[:2].T @ en


def test_a_minimum_merged_by_its_own_covariance_is_returned_for_the_fit_to_hold(
    monkeypatch: pytest.MonkeyPatch,
) -> None:
    """A fit 7 mm across and 28 m along its valley (the ideal GLD100 run 108 shape): a minimum
    as good 18 m along and 0.6 m across is hundreds of sigma from the fit under the fit's
    covariance but within 3 sigma once its own (wide) covariance is added, so it is the same
    valley and no hypothesis; the fit's covariance must still hold it (it is returned as
    merged, once however many descents ended there). One 500 m along is another place
    (kept); one inside the fit's own 3 sigma is neither. Candidates' covariances are given,
    not predicted."""
    moon = body_by_name("moon")
    p0 = geodetic_to_body(0.0, 0.0, 1.7, moon)
    cov_fit = _rotated(0.007, 27.7)
    merged_p = _at(p0, 0.6, -17.6)
    far_p = _at(p0, 0.0, 500.0)
    inside_p = _at(p0, 0.0, 20.0)
    own = {id(merged_p): _rotated(1.0, 30.0), id(far_p): _rotated(0.01, 25.0)}

    def given_covariance(_terrain, _camera, _evaluate, res, _o, _R):  # type: ignore[no-untyped-def]
        return own[res.key], None, res, None, None

    monkeypatch.setattr(hypotheses, "fit_covariance", given_covariance)
    evaluate = SimpleNamespace(uv=np.zeros((N_PIXELS, 2)))

    def res(p: np.ndarray) -> SimpleNamespace:
        return SimpleNamespace(ok=np.ones(N_PIXELS, bool), key=id(p), R_cam_from_body=None)

    again = merged_p + 1e-4  # a second descent that ended in the same place: counted once
    own[id(again)] = own[id(merged_p)]
    pool = [(merged_p, res(merged_p), 0.481), (far_p, res(far_p), 0.49),
            (inside_p, res(inside_p), 0.483), (again, res(again), 0.4811)]  # fmt: skip
    best = (p0, res(p0), 0.482)
    kept, merged = hypotheses.keep_hypotheses(
        None, None, evaluate, best, cov_fit, pool, ProfileFitOptions(), np.eye(3),  # type: ignore[arg-type]
    )  # fmt: skip
    assert [h.p_body.tolist() for h in kept] == [p0.tolist(), far_p.tolist()]
    assert [m.tolist() for m in merged] == [merged_p.tolist()]
    assert hypotheses._separation(kept[0], merged_p, cov_fit) > 50.0  # beyond the fit alone
