"""The fix pipeline on a real DEM: observed horizon at a true pose, a prior 300 m off."""

from __future__ import annotations

import math
import time
from dataclasses import dataclass
from pathlib import Path

import numpy as np
import pytest
from scipy.spatial import cKDTree

from horizon_nav.core.camera import paper_camera
from horizon_nav.core.dem import load_site_terrain
from horizon_nav.core.frames import R_cam_from_enu
from horizon_nav.core.horizon.predict import observer_above_ground, predict_camera_horizon
from horizon_nav.core.locate import LocateFailed, LocateFix, LocateOptions, locate
from horizon_nav.core.pnp import GateOptions, PnPResult, Pose, TdltOptions, solve_tdlt


@dataclass(frozen=True)
class _Nearest:
    """A plain nearest-neighbour association + TDLT (the ICP idea, one pass per call)."""

    ok: bool
    reason: str | None
    pose: Pose | None
    solve: PnPResult


def _nearest_tdlt(camera, uv_px, model_points_body, *, R_cam_from_body, prior, prior_covariance):  # type: ignore[no-untyped-def]
    pose = prior
    for _ in range(5):
        uv_model = camera.project(pose.to_cam(model_points_body))
        ok = np.isfinite(uv_model).all(axis=1)
        tree = cKDTree(uv_model[ok])
        _d, j = tree.query(uv_px)
        # Early on the association is poor: only the final fix is held to a tight gate.
        res = solve_tdlt(
            camera,
            model_points_body[ok][j],
            uv_px,
            R_cam_from_body,
            weights=np.full(len(uv_px), 1.0 / 0.1**2),
            options=TdltOptions(gates=GateOptions(max_rms_px=100.0)),
        )
        if not res.ok or res.pose is None:
            return _Nearest(False, res.reason, None, res)
        pose = res.pose
    return _Nearest(True, None, pose, res)


@pytest.fixture(scope="module")
def scene(gld100_path: Path):  # type: ignore[no-untyped-def]
    lat, lon = 25.5, 30.5
    terrain = load_site_terrain([gld100_path], lat_deg=lat, lon_deg=lon, radius_m=155_000.0)
    obs = observer_above_ground(terrain, math.radians(lat), math.radians(lon))
    cam = paper_camera()
    R = R_cam_from_enu(math.radians(45.0), math.radians(1.0)) @ obs.R_enu_from_body
    truth = predict_camera_horizon(
        terrain,
        p_cam_body=obs.p_body,
        R_cam_from_body=R,
        camera=cam,
        n_points=400,
        fov_widening=1.0,
    )
    uv = truth.image_px[truth.in_image]
    rng = np.random.default_rng(11)
    uv = uv + rng.normal(0.0, 0.1, uv.shape)
    return terrain, obs, cam, R, uv


def test_locate_improves_on_the_prior(scene) -> None:  # type: ignore[no-untyped-def]
    """Plain nearest-neighbour association slides along the horizon curve, so it only gets part
    of the way (GNC is the paper's answer); the pipeline itself must still move towards the
    truth, and say what it did."""
    terrain, obs, cam, R, uv = scene
    prior = obs.p_body + R.T @ np.array([300.0, 0.0, 200.0])  # camera x and z
    fix = locate(
        terrain,
        camera=cam,
        uv_observed_px=uv,
        R_cam_from_body=R,
        prior_position_body_m=prior,
        prior_covariance=np.eye(3) * 500.0**2,
        associate=_nearest_tdlt,
        options=LocateOptions(bootstrap_iterations=20),
        timer=time.perf_counter,
    )
    assert isinstance(fix, LocateFix), fix
    err = np.linalg.norm(fix.position_body_m - obs.p_body)
    assert err < 0.9 * math.hypot(300.0, 200.0), f"error {err:.1f} m, {fix.iterations} iterations"
    assert fix.covariance_enu_m2 is not None and np.all(np.diag(fix.covariance_enu_m2) > 0)
    assert fix.elapsed_s is not None and fix.steps[0].ok and fix.steps[0].moved_m > 1.0
    assert abs(fix.lat_deg - 25.5) < 0.01 and abs(fix.lon_deg - 30.5) < 0.01


def test_locate_reports_a_view_without_horizon(scene) -> None:  # type: ignore[no-untyped-def]
    terrain, obs, cam, _R, uv = scene
    R_sky = R_cam_from_enu(math.radians(45.0), math.radians(80.0)) @ obs.R_enu_from_body
    res = locate(
        terrain,
        camera=cam,
        uv_observed_px=uv,
        R_cam_from_body=R_sky,
        prior_position_body_m=obs.p_body,
        prior_covariance=np.eye(3),
        associate=_nearest_tdlt,
    )
    assert isinstance(res, LocateFailed)
    assert "no horizon" in res.reason


def test_locate_rejects_bad_observations(scene) -> None:  # type: ignore[no-untyped-def]
    terrain, obs, cam, R, uv = scene
    bad = uv.copy()
    bad[3] = np.nan
    with pytest.raises(ValueError, match="NaN"):
        locate(
            terrain,
            camera=cam,
            uv_observed_px=bad,
            R_cam_from_body=R,
            prior_position_body_m=obs.p_body,
            prior_covariance=np.eye(3),
            associate=_nearest_tdlt,
        )
    with pytest.raises(ValueError, match="N >= 4"):
        locate(
            terrain,
            camera=cam,
            uv_observed_px=uv[:2],
            R_cam_from_body=R,
            prior_position_body_m=obs.p_body,
            prior_covariance=np.eye(3),
            associate=_nearest_tdlt,
        )
