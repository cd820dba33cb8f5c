"""The fit's one way to predict: residuals at a position, on all observed pixels or a coarse
subsample, with the DEM's per-point weights once a descent has them."""

from __future__ import annotations

from dataclasses import replace

import numpy as np
from numpy.typing import NDArray

from horizon_nav.core.camera import CameraModel
from horizon_nav.core.dem.terrain import Terrain
from horizon_nav.core.horizon.predict import HorizonOptions
from horizon_nav.core.profile_fit.error_model import FitErrorModel, PointErrors, point_errors
from horizon_nav.core.profile_fit.occlusion import set_aside_occluded
from horizon_nav.core.profile_fit.residuals import (
    ProfileResiduals,
    profile_residuals,
    residuals_from_points,
)

F64 = NDArray[np.float64]
# A reprojected prediction is trusted while the attitude has turned less than this (rad) since
# it was made: the observed pixels' vertical planes turn with it.
REUSE_TURN_RAD = 1e-4


class _Prediction:
    """The last full prediction on one pixel set: where, at which attitude, its points."""

    def __init__(self, res: ProfileResiduals, reach_m: float) -> None:
        assert res.R_cam_from_body is not None
        self.p, self.R = res.p_body, res.R_cam_from_body
        self.points, self.predicted = res.points_body, res.ok
        self.reach_m = reach_m  # how far from p it may be reprojected

    def covers(self, p: F64, R: F64) -> bool:
        turn = float(np.linalg.norm(R @ self.R.T - np.eye(3)))  # sqrt(2) x the small angle
        return float(np.linalg.norm(p - self.p)) <= self.reach_m and turn <= REUSE_TURN_RAD


class Evaluator:
    """``evaluate(p, use_coarse, R)``: `profile_residuals` at ``p`` (attitude ``R``, or the
    given one). `reweigh` computes the DEM's per-point errors at some residuals and, when the
    fit weights by them (``FitErrorModel.dem_weights``), keeps the weights for the full-pixel
    evaluations that follow (the coarse ones stay unweighted: they only bring the descent
    close). ``model_weights`` switches those weights on after the search (the fit's polish:
    `FitErrorModel.dem_polish`).

    ``reuse`` calls (the descent's trial steps) may reproject the last prediction instead of
    predicting again (`residuals_from_points`) when the position is within ``reuse_fraction``
    of the nearest predicted point's range (and half a DEM posting) of where it was made: the
    last steps of a descent move centimetres to metres, a prediction costs 5-100 ms. Such
    residuals say ``reprojected``; `fresh` predicts again at their position."""

    def __init__(
        self,
        terrain: Terrain,
        camera: CameraModel,
        R_given: F64,
        uv: F64,
        normals: F64,
        coarse: NDArray[np.int64] | None,
        horizon: HorizonOptions,
        pixel_sigma_px: float,
        errors: FitErrorModel,
        reuse_fraction: float = 0.0,
    ) -> None:
        self.terrain, self.camera, self.R_given = terrain, camera, R_given
        self.uv, self.normals, self.coarse = uv, normals, coarse
        self.horizon, self.pixel_sigma_px, self.errors = horizon, pixel_sigma_px, errors
        self.omega: F64 | None = None  # the point weights the fit's evaluations carry
        self.model_weights = errors.dem_error and errors.dem_weights  # set for the polish
        self.reuse_fraction = reuse_fraction
        self.occlusion = errors.occlusion
        self._last: dict[bool, _Prediction] = {}  # per pixel set (coarse or not)
        self.predictions = 0
        self.reprojections = 0

    def __call__(
        self, p: F64, use_coarse: bool, R_now: F64 | None = None, reuse: bool = False
    ) -> ProfileResiduals:
        R = self.R_given if R_now is None else R_now
        coarse = use_coarse and self.coarse is not None
        uv, normals = (self.uv[self.coarse], self.normals[self.coarse]) if coarse else (
            self.uv, self.normals)  # fmt: skip
        last = self._last.get(coarse)
        if reuse and last is not None and last.covers(p, R):
            self.reprojections += 1
            res = residuals_from_points(self.camera, R, p, uv, normals, last.points,
                                        last.predicted, reprojected=True)  # fmt: skip
        else:
            self.predictions += 1
            res = profile_residuals(self.terrain, self.camera, R, p, uv, normals, self.horizon)
            self._remember(coarse, res)
        if self.occlusion:
            res = replace(res, occlusion=True)
        return res if coarse or self.omega is None else replace(res, point_weight=self.omega)

    def fresh(self, res: ProfileResiduals, use_coarse: bool = False) -> ProfileResiduals:
        """``res`` predicted at its own position when it was reprojected (what a fit ends on
        and reports: its covariance and residual test want the prediction itself)."""
        if not res.reprojected:
            return res
        return self(res.p_body, use_coarse, res.R_cam_from_body)

    def _remember(self, coarse: bool, res: ProfileResiduals) -> None:
        if self.reuse_fraction <= 0.0 or res.n_ok == 0:
            return
        ranges = np.linalg.norm(res.points_body[res.ok] - res.p_body, axis=1)
        reach = min(self.reuse_fraction * float(ranges.min()), 0.5 * self.terrain.pixel_size_m)
        self._last[coarse] = _Prediction(res, reach)

    def reweigh(self, res: ProfileResiduals) -> tuple[ProfileResiduals, PointErrors]:
        """``res`` with the point weights computed at it (full-pixel residuals only), and the
        per-point errors behind them."""
        pe = point_errors(self.terrain, res, self.uv, self.camera, self.pixel_sigma_px,
                          self.errors)  # fmt: skip
        self.omega = pe.omega if self.model_weights else None
        return replace(res, point_weight=self.omega), pe

    def matched(self, res: ProfileResiduals, k: float) -> tuple[ProfileResiduals, PointErrors]:
        """`reweigh`, then without the points near ground hides (`occlusion`, more than ``k``
        sigma above the predicted skyline) where the fit allows for it: the residuals a
        covariance and a residual test are taken on."""
        res_w, pe = self.reweigh(res)
        if not self.occlusion:
            return res_w, pe
        return set_aside_occluded(res_w, pe, self.pixel_sigma_px, k), pe
