"""Ground nearer than the map resolves hides part of the horizon (`profile_fit.occlusion`):
the cost stops growing on the hidden side, and the points hidden beyond their own sigmas are
set aside. The fix-level cases (a rim partly or mostly hidden) are planted with the other
faults in test_planted_wrong_valley.py."""

from __future__ import annotations

import numpy as np
import pytest

from horizon_nav.core.profile_fit.cost import huber_rho, irls_weights
from horizon_nav.core.profile_fit.error_model import PointErrors
from horizon_nav.core.profile_fit.occlusion import occluded_fraction, set_aside_occluded
from horizon_nav.core.profile_fit.residuals import ProfileResiduals


def test_the_cost_stops_growing_on_the_hidden_side_only() -> None:
    r = np.array([-10.0, -3.0, -1.0, 0.0, 1.0, 3.0, 10.0])
    plain, hidden = huber_rho(r, 2.0), huber_rho(r, 2.0, occluding=True)
    assert np.array_equal(plain[2:], hidden[2:])
    assert hidden[0] == hidden[1] == pytest.approx(2.0) and plain[0] > plain[1] > hidden[1]
    w = irls_weights(r, 2.0, occluding=True)
    assert w[0] == w[1] == 0.0 and w[-1] == pytest.approx(0.2) and w[3] == 1.0


def test_set_aside_takes_out_only_points_above_k_of_their_own_sigmas() -> None:
    n = 6
    r = np.array([-5.0, -0.5, -5.0, 5.0, 0.0, -5.0])
    ok = np.array([True, True, True, True, True, False])
    # the third point's variance is 100x the pixel noise's: 5 px is 0.5 of its sigma
    omega = np.array([1.0, 1.0, 0.01, 1.0, 1.0, 1.0])
    res = ProfileResiduals(p_body=np.zeros(3), points_body=np.ones((n, 3)), ok=ok, r_px=r,
                           J=np.ones((n, 3)), J_height=np.ones(n))  # fmt: skip
    pe = PointErrors(omega=omega, dem_var_px2=np.zeros(n), per_posting=np.ones(n),
                     observer_sigma_m=0.0)  # fmt: skip
    out = set_aside_occluded(res, pe, pixel_sigma_px=1.0, k=3.0)
    assert out.occluded is not None and out.occluded.tolist() == [True] + [False] * 5
    assert out.ok.tolist() == [False, True, True, True, True, False]
    assert out.r_px[0] == 0.0 and np.isnan(out.points_body[0]).all() and out.J_height[0] == 0.0
    assert occluded_fraction(out) == pytest.approx(1 / 5) and occluded_fraction(res) == 0.0


def test_a_fix_with_most_of_its_horizon_set_aside_is_a_near_horizon_fault() -> None:
    """`hidden_horizon_test` on a fit whose residuals had 6 of 10 points set aside: the
    reason says how much is hidden and what to do; with 4 of 10 there is nothing to say."""
    from horizon_nav.core.integrity.assess import hidden_horizon_test
    from horizon_nav.core.profile_fit.fit import ProfileFit

    def fit_with(hidden: int) -> ProfileFit:
        occ = np.arange(10) < hidden
        res = ProfileResiduals(p_body=np.zeros(3), points_body=np.ones((10, 3)), ok=~occ,
                               r_px=np.zeros(10), J=np.zeros((10, 3)), occluded=occ)  # fmt: skip
        return ProfileFit(ok=True, reason=None, p_body=np.zeros(3), start_p_body=np.zeros(3),
                          residuals=res, covariance_horizontal_enu_m2=np.eye(2), converged=True,
                          iterations=(), grid_evaluations=0, rms_px=0.0)  # fmt: skip

    reason = hidden_horizon_test(fit_with(6))
    assert reason is not None and "hides 60 %" in reason and "higher ground" in reason
    assert hidden_horizon_test(fit_with(4)) is None
