"""The navigation EKF: known answers on linear cases, the gate, consistency, bad inputs."""

from __future__ import annotations

import math

import numpy as np
import pytest

from horizon_nav.core.bodies import MOON
from horizon_nav.core.dem.layer import layer_from_lonlat_grid
from horizon_nav.core.dem.terrain import Terrain
from horizon_nav.core.ekf import (
    ConstantVelocity,
    EkfInputError,
    NavigationEkf,
    SharedFixError,
    chi2_mean_bounds,
    nees,
    surface_update,
)
from horizon_nav.core.ekf.shared_error import bounded_part
from horizon_nav.core.frames import body_to_geodetic, geodetic_to_body
from horizon_nav.core.locate_bundle import shared_error_from_json
from horizon_nav.core.raytrace import terrain_heights

S = 1_000_000_000  # ns per second


def _still_filter(q: float = 0.0) -> NavigationEkf:
    return NavigationEkf(ConstantVelocity(q, q), gate_probability=None)


def test_first_fix_is_the_weighted_mean_of_prior_and_fix() -> None:
    ekf = _still_filter()
    ekf.initialize(0, [0.0, 0.0, 0.0], np.eye(3) * 100.0)
    out = ekf.update_position(0, [10.0, -4.0, 2.0], np.diag([100.0, 300.0, 100.0 / 3.0]))
    assert out.accepted
    s = ekf.state
    np.testing.assert_allclose(s.x[:3], [5.0, -1.0, 1.5], atol=1e-12)
    np.testing.assert_allclose(np.diag(s.P)[:3], [50.0, 75.0, 25.0], rtol=1e-12)


def test_without_process_noise_the_filter_is_the_least_squares_line_fit() -> None:
    """Constant velocity, no process noise, a flat prior: the final state must equal the
    least-squares straight line through the fixes, and P its covariance."""
    rng = np.random.default_rng(1)
    sigma = 3.0
    t = np.array([0.0, 1.5, 2.0, 4.5, 7.0, 8.0, 11.0])  # irregular steps
    truth_p0, truth_v = np.array([100.0, -50.0, 20.0]), np.array([1.0, 0.5, -0.1])
    z = truth_p0 + t[:, None] * truth_v + rng.normal(0, sigma, (t.size, 3))
    ekf = _still_filter()
    ekf.initialize(0, z[0], np.eye(3) * 1e10, velocity_covariance=np.eye(3) * 1e10)
    for tk, zk in zip(t, z, strict=True):
        assert ekf.update_position(int(tk * S), zk, np.eye(3) * sigma**2).accepted
    # Least squares of p(t_end) and v on p(t) = p_end + (t - t_end) v, per axis.
    A = np.stack((np.ones_like(t), t - t[-1]), axis=1)
    coef, *_ = np.linalg.lstsq(A, z, rcond=None)
    cov = np.linalg.inv(A.T @ A) * sigma**2
    s = ekf.state
    np.testing.assert_allclose(s.x[:3], coef[0], atol=1e-5)
    np.testing.assert_allclose(s.x[3:], coef[1], atol=1e-6)
    np.testing.assert_allclose(s.P[0, 0], cov[0, 0], rtol=1e-6)
    np.testing.assert_allclose(s.P[3, 3], cov[1, 1], rtol=1e-6)
    np.testing.assert_allclose(s.P[0, 3], cov[0, 1], rtol=1e-6)


def test_process_noise_composes_over_split_steps() -> None:
    """The discretisation is exact: two half steps give the same covariance as one step."""
    m = ConstantVelocity(0.3, 0.1)
    up = np.array([0.2, 0.3, 0.9])
    F1, Q1 = m.transition(1.25), m.process_noise(1.25, up)
    composed = F1 @ Q1 @ F1.T + Q1
    np.testing.assert_allclose(composed, m.process_noise(2.5, up), rtol=1e-12, atol=1e-15)
    # The vertical takes the vertical value: up^T Q_pp up = sv^2 dt^3 / 3.
    u = up / np.linalg.norm(up)
    assert u @ m.process_noise(3.0, up)[:3, :3] @ u == pytest.approx(0.01 * 27.0 / 3.0)


def test_missing_fixes_grow_the_covariance_and_irregular_steps_agree() -> None:
    a = NavigationEkf(ConstantVelocity(0.2, 0.2))
    b = NavigationEkf(ConstantVelocity(0.2, 0.2))
    for f in (a, b):
        f.initialize(0, [1.0, 2.0, 3.0], np.eye(3), [0.5, 0.0, 0.0], np.eye(3) * 0.01)
    a.predict(10 * S)
    for t in (1, 3, 3, 7, 10):  # a zero step too
        b.predict(t * S)
    np.testing.assert_allclose(a.state.P, b.state.P, rtol=1e-12)
    np.testing.assert_allclose(a.state.x, [6.0, 2.0, 3.0, 0.5, 0.0, 0.0])
    assert a.state.P[0, 0] > 1.0 + 100 * 0.01  # velocity uncertainty and process noise


def test_gate_rejects_a_planted_outlier_and_keeps_the_track() -> None:
    rng = np.random.default_rng(2)
    ekf = NavigationEkf(ConstantVelocity(0.05, 0.05))
    ekf.initialize(0, [0.0, 0.0, 0.0], np.eye(3) * 400.0)
    R = np.diag([9.0, 9.0, 1.0])
    for k in range(1, 8):
        ok = ekf.update_position(2 * k * S, rng.normal(0, [3.0, 3.0, 1.0]), R)
        assert ok.accepted
    before = ekf.state
    wrong = ekf.update_position(16 * S, [120.0, -80.0, 0.0], R)  # a ridge 150 m off
    assert not wrong.accepted and not wrong.reset
    assert wrong.nis > wrong.gate and "rejected" in (wrong.reason or "")
    np.testing.assert_allclose(ekf.state.x[:3], before.x[:3] + 2.0 * before.x[3:], atol=1e-9)
    # The next good fix is taken again.
    assert ekf.update_position(18 * S, rng.normal(0, [3.0, 3.0, 1.0]), R).accepted


def test_consecutive_agreeing_rejections_move_the_track_to_the_fixes() -> None:
    ekf = NavigationEkf(ConstantVelocity(0.01, 0.01), reset_after_rejections=3)
    ekf.initialize(0, [0.0, 0.0, 0.0], np.eye(3))  # confidently wrong start
    R = np.eye(3) * 4.0
    outs = [ekf.update_position(k * S, [500.0, 0.0, 0.0], R) for k in (1, 2, 3)]
    assert [o.accepted for o in outs] == [False, False, False]
    assert [o.reset for o in outs] == [False, False, True]
    np.testing.assert_allclose(ekf.state.x[:3], [500.0, 0.0, 0.0], atol=0.01)
    assert ekf.update_position(4 * S, [501.0, 0.0, 0.0], R).accepted


def test_rejected_fixes_that_disagree_with_each_other_leave_the_track_alone() -> None:
    ekf = NavigationEkf(ConstantVelocity(0.01, 0.01), reset_after_rejections=3)
    ekf.initialize(0, [0.0, 0.0, 0.0], np.eye(3))
    R = np.eye(3) * 4.0
    wild = ([300.0, 0.0, 0.0], [0.0, -400.0, 0.0], [250.0, 250.0, 0.0], [-300.0, 0.0, 0.0])
    outs = [ekf.update_position((k + 1) * S, z, R) for k, z in enumerate(wild)]
    assert not any(o.accepted or o.reset for o in outs)
    assert "disagree with each other" in (outs[-1].reason or "")
    np.testing.assert_allclose(ekf.state.x[:3], [0.0, 0.0, 0.0], atol=1e-9)


def test_a_track_reset_keeps_the_track_where_the_fix_is_vague() -> None:
    """The fixes are sharp in east, vague in north: after the reset the track takes their
    east and keeps (mostly) its own north."""
    ekf = NavigationEkf(ConstantVelocity(0.01, 0.01), reset_after_rejections=3)
    ekf.initialize(0, [0.0, 0.0, 0.0], np.eye(3))
    R = np.diag([1.0, 1e6, 1.0])
    for k in (1, 2, 3):
        out = ekf.update_position(k * S, [100.0, 80.0, 0.0], R)
    assert out.reset
    x = ekf.state.x[:3]
    assert abs(x[0] - 100.0) < 0.5 and abs(x[1]) < 5.0


def _monte_carlo_nees(runs: int, r_scale: float) -> tuple[float, float]:
    """Mean NEES at the last epoch of a constant-velocity truth with white-acceleration noise,
    filtered with the true model and the fix noise told ``r_scale`` times its variance, and the
    mean over all epochs."""
    rng = np.random.default_rng(3)
    q, sigma, dt, n = 0.1, 5.0, 2.0, 31
    model = ConstantVelocity(q, q)
    values = np.zeros((runs, n))
    for r in range(runs):
        x = np.concatenate((rng.normal(0, 20.0, 3), rng.normal(0, 0.5, 3)))
        ekf = NavigationEkf(model, gate_probability=None)
        P0 = np.diag([400.0] * 3 + [0.25] * 3)
        x0 = x + rng.multivariate_normal(np.zeros(6), P0)
        ekf.initialize(0, x0[:3], P0[:3, :3], x0[3:], P0[3:, 3:])
        for k in range(n):
            if k:
                x = model.transition(dt) @ x + rng.multivariate_normal(
                    np.zeros(6), model.process_noise(dt)
                )
            z = x[:3] + rng.normal(0, sigma, 3)
            ekf.update_position(int(k * dt * S), z, np.eye(3) * sigma**2 * r_scale)
            values[r, k] = nees(ekf.state.x - x, ekf.state.P)
    return float(values[:, -1].mean()), float(values.mean())


def test_nees_of_a_tuned_filter_is_inside_its_bounds_and_of_a_mistuned_one_is_not() -> None:
    runs = 150
    lo, hi = chi2_mean_bounds(6, runs, 0.95)
    last, _all = _monte_carlo_nees(runs, 1.0)
    assert lo <= last <= hi
    told_too_good, _ = _monte_carlo_nees(runs, 0.25)  # the fixes claimed 2x better
    assert told_too_good > hi


def _shared_error_runs(runs: int, turn_deg: float, told: bool) -> tuple[float, float]:
    """(mean position NEES after the last fix, its mean final sigma (m, trace / 3)): 20
    fixes 2 s apart of a device known to stand still, turning ``turn_deg`` between them; each
    fix off by a map error of 10 m (1 sigma) shared by the fixes of one view (a 15 deg view:
    the same draw for every fix of a run when ``turn_deg`` is 0, a fresh one for every fix
    when it is 15 or more) and by 1 m of its own; ``told``: the fixes say which part is
    shared."""
    B, r = np.eye(3) * 100.0, np.eye(3) * 1.0
    width = math.radians(15.0)
    values, sig = [], []
    for run in range(runs):
        rng = np.random.default_rng([11, run])
        ekf = _still_filter()
        ekf.initialize(0, np.zeros(3), np.eye(3) * 1e4, velocity_covariance=np.eye(3) * 1e-10)
        bias = rng.multivariate_normal(np.zeros(3), B)
        for k in range(20):
            if turn_deg >= 15.0 and k > 0:
                bias = rng.multivariate_normal(np.zeros(3), B)
            z = bias + rng.multivariate_normal(np.zeros(3), r)
            shared = SharedFixError(B, math.radians(k * turn_deg), width) if told else None
            assert ekf.update_position(k * 2 * S, z, B + r, shared).accepted
        values.append(nees(ekf.state.x[:3], ekf.state.P[:3, :3]))
        sig.append(math.sqrt(np.trace(ekf.state.P[:3, :3]) / 3.0))
    return float(np.mean(values)), float(np.mean(sig))


def test_the_error_fixes_of_one_view_share_is_not_averaged_away() -> None:
    """Twenty fixes of one view share its map error: taken as independent the filter claims
    a fifth of one fix's sigma while its error stays one fix's (NEES far above 3); told the
    shared part, it keeps one view's sigma and its NEES is chi-square. Facing a new view at
    every fix (18 deg turns, never back to an earlier view) the errors are independent and
    the sigma falls as sqrt(20) either way."""
    runs = 200
    lo, hi = chi2_mean_bounds(3, runs, 0.95)
    naive, naive_sigma = _shared_error_runs(runs, 0.0, told=False)
    assert naive > 3.0 * hi and naive_sigma < 3.0
    nees_told, sigma_told = _shared_error_runs(runs, 0.0, told=True)
    assert lo <= nees_told <= hi and sigma_told == pytest.approx(10.0, rel=0.05)
    turning, sigma_turning = _shared_error_runs(runs, 18.0, told=True)
    assert lo <= turning <= hi
    assert sigma_turning == pytest.approx(math.sqrt(101.0 / 20.0), rel=0.05)
    with pytest.raises(ValueError, match="view width"):
        SharedFixError(B := np.eye(3), 0.0, 0.0)
    assert B.shape == (3, 3)


def test_a_shared_error_that_drifts_keeps_the_filter_consistent_and_refuses_nothing() -> None:
    """The map error a rover carries along a traverse drifts (here an AR(1), correlation
    0.8 from fix to fix): neither shared nor independent. Split covariance intersection
    assumes nothing about that correlation, so the filter told the shared part stays
    consistent (NEES at most chi-square) and takes every fix, where a bias state learnt from
    the first fixes made the gate refuse later, good ones."""
    runs, rho = 200, 0.8
    B, r = np.eye(3) * 100.0, np.eye(3) * 1.0
    _lo, hi = chi2_mean_bounds(3, runs, 0.95)
    values, refused = [], 0
    for run in range(runs):
        rng = np.random.default_rng([12, run])
        ekf = NavigationEkf(ConstantVelocity(0.0, 0.0), gate_probability=0.999)
        ekf.initialize(0, np.zeros(3), np.eye(3) * 1e4, velocity_covariance=np.eye(3) * 1e-10)
        bias = rng.multivariate_normal(np.zeros(3), B)
        for k in range(20):
            if k > 0:
                bias = rho * bias + math.sqrt(1 - rho**2) * rng.multivariate_normal(np.zeros(3), B)
            z = bias + rng.multivariate_normal(np.zeros(3), r)
            out = ekf.update_position(k * 2 * S, z, B + r, SharedFixError(B, 0.0, 0.5))
            refused += not out.accepted
        values.append(nees(ekf.state.x[:3], ekf.state.P[:3, :3]))
    assert refused == 0 and float(np.mean(values)) <= hi


def test_a_shared_part_is_kept_inside_its_covariance() -> None:
    """A rank-2 map error larger than the fix's small vertical sigma is clipped so that
    both the shared part and the rest stay covariances (the rest keeps 1e-4 of R)."""
    R = np.diag([400.0, 900.0, 1.0])
    B = np.array([[500.0, 0.0, 20.0], [0.0, 800.0, 0.0], [20.0, 0.0, 0.5]])
    part = bounded_part(R, B, 1.0 - 1e-4)
    assert np.linalg.eigvalsh(part).min() >= -1e-9
    assert np.linalg.eigvalsh(R - part).min() >= 1e-4 * 0.99
    inside = np.diag([100.0, 200.0, 0.5])  # already inside: unchanged
    assert np.allclose(bounded_part(R, inside, 1.0 - 1e-4), inside)


def test_a_malformed_shared_error_in_a_fix_result_is_a_clear_error() -> None:
    result = {"position_body_m": [1737400.0, 0.0, 0.0],
              "shared_error": {"covariance_enu_m2": [[1.0, 0.0], [0.0, 1.0]],
                               "view_azimuth_deg": 10.0, "view_width_deg": 30.0}}  # fmt: skip
    with pytest.raises(ValueError, match="3 x 3"):
        shared_error_from_json(result)
    result["shared_error"]["covariance_enu_m2"] = np.diag([4.0, 9.0, 0.0]).tolist()
    got = shared_error_from_json(result)
    assert got is not None and got.view_azimuth_rad == pytest.approx(math.radians(10.0))
    # ENU (east, north, up) at (R, 0, 0) on the x axis: up is body x, east body y.
    assert np.allclose(np.diag(got.covariance_m2), [0.0, 4.0, 9.0])
    assert shared_error_from_json({"position_body_m": [1.0, 0.0, 0.0]}) is None
    del result["shared_error"]["view_width_deg"]
    with pytest.raises(ValueError, match="malformed shared_error"):
        shared_error_from_json(result)


def test_chi2_mean_bounds_known_values() -> None:
    lo, hi = chi2_mean_bounds(3, 1, 0.95)
    assert lo == pytest.approx(0.2158, abs=1e-4) and hi == pytest.approx(9.3484, abs=1e-4)
    lo, hi = chi2_mean_bounds(6, 1000, 0.95)
    assert lo < 6.0 < hi and hi - lo < 0.5


@pytest.mark.parametrize(
    ("cov", "match"),
    [
        (np.diag([1.0, 1.0, -1.0]), "not positive definite"),
        (np.zeros((3, 3)), "not positive definite"),
        (np.array([[1.0, 0.5, 0.0], [0.0, 1.0, 0.0], [0.0, 0.0, 1.0]]), "not symmetric"),
        (np.eye(2), r"must be \(3, 3\)"),
        (np.diag([1.0, np.nan, 1.0]), "NaN"),
    ],
)
def test_bad_fix_covariance_is_refused_and_the_state_is_untouched(cov, match) -> None:  # type: ignore[no-untyped-def]
    ekf = _still_filter(0.1)
    ekf.initialize(5 * S, [1.0, 2.0, 3.0], np.eye(3))
    before = ekf.state
    with pytest.raises(EkfInputError, match=match):
        ekf.update_position(6 * S, [1.0, 2.0, 3.0], cov)
    assert ekf.state is before


def test_time_going_backwards_and_uninitialised_use_are_refused() -> None:
    ekf = _still_filter()
    with pytest.raises(EkfInputError, match="no state yet"):
        ekf.predict(0)
    ekf.initialize(10 * S, [0.0, 0.0, 0.0], np.eye(3))
    with pytest.raises(EkfInputError, match="time went backwards"):
        ekf.update_position(9 * S, [0.0, 0.0, 0.0], np.eye(3))
    with pytest.raises(EkfInputError, match="finite"):
        ekf.update_position(11 * S, [0.0, math.inf, 0.0], np.eye(3))


def _tilted_plane() -> Terrain:
    """Heights rising 0.1 m per metre towards the east around 10 N 20 E."""
    n, step = 61, 0.001
    lat = 10.03 - np.arange(n) * step
    lon = 19.97 + np.arange(n) * step
    metres_east = (lon - 20.0) * math.radians(1.0) * MOON.mean_radius_m * math.cos(math.radians(10))
    z = np.broadcast_to(500.0 + 0.1 * metres_east[None, :], (n, n)).copy()
    layer = layer_from_lonlat_grid(z, lat_north_deg=float(lat[0]), lon_west_deg=float(lon[0]),
                                   lat_step_deg=step, lon_step_deg=step, body=MOON)  # fmt: skip
    return Terrain.of(layer)


def test_surface_constraint_pulls_the_height_to_the_dem() -> None:
    terrain = _tilted_plane()
    lat, lon = math.radians(10.0), math.radians(20.0)
    ground = float(terrain_heights(terrain, np.array([lat]), np.array([lon]))[0][0])
    p = geodetic_to_body(lat, lon, ground + 30.0, MOON)  # 30 m too high, 10 m sigma
    ekf = _still_filter()
    ekf.initialize(0, p, np.eye(3) * 100.0)
    for _ in range(3):  # relinearise: the slope couples height and easting
        out = surface_update(ekf, terrain, eye_height_m=1.7, sigma_m=0.5)
        assert out.accepted
    _la, _lo, h = body_to_geodetic(ekf.state.x[:3], MOON)
    g2 = float(terrain_heights(terrain, np.atleast_1d(_la), np.atleast_1d(_lo))[0][0])
    assert float(h) - g2 == pytest.approx(1.7, abs=0.05)
    assert ekf.state.P[2, 2] < 100.0


def test_surface_constraint_outside_the_dem_is_a_clear_error() -> None:
    ekf = _still_filter()
    ekf.initialize(0, geodetic_to_body(math.radians(40.0), math.radians(20.0), 0.0, MOON),
                   np.eye(3))  # fmt: skip
    with pytest.raises(EkfInputError, match="no DEM height"):
        surface_update(ekf, _tilted_plane())
