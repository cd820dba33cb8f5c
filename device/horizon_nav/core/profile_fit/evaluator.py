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
from horizon_nav.core.profile_fit.residuals import ProfileResiduals, profile_residuals

F64 = NDArray[np.float64]


class Evaluator:
    """``evaluate(p, use_coarse, R)``: `profile_residuals` at ``p`` (attitude ``R``, or the
    given one). `reweigh` computes the DEM's per-point errors at some residuals and, when the
    fit weights by them (``FitErrorModel.dem_weights``), keeps the weights for the full-pixel
    evaluations that follow (the coarse ones stay unweighted: they only bring the descent
    close). ``model_weights`` switches those weights on after the search (the fit's polish:
    `FitErrorModel.dem_polish`)."""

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
    ) -> None:
        self.terrain, self.camera, self.R_given = terrain, camera, R_given
        self.uv, self.normals, self.coarse = uv, normals, coarse
        self.horizon, self.pixel_sigma_px, self.errors = horizon, pixel_sigma_px, errors
        self.omega: F64 | None = None  # the point weights the fit's evaluations carry
        self.model_weights = errors.dem_error and errors.dem_weights  # set for the polish

    def __call__(self, p: F64, use_coarse: bool, R_now: F64 | None = None) -> ProfileResiduals:
        R = self.R_given if R_now is None else R_now
        if use_coarse and self.coarse is not None:
            c = self.coarse
            return profile_residuals(self.terrain, self.camera, R, p, self.uv[c],
                                     self.normals[c], self.horizon)  # fmt: skip
        res = profile_residuals(self.terrain, self.camera, R, p, self.uv, self.normals,
                                self.horizon)  # fmt: skip
        return res if self.omega is None else replace(res, point_weight=self.omega)

    def reweigh(self, res: ProfileResiduals) -> tuple[ProfileResiduals, PointErrors]:
        """``res`` with the point weights computed at it (full-pixel residuals only), and the
        per-point errors behind them."""
        pe = point_errors(self.terrain, res, self.uv, self.camera, self.pixel_sigma_px,
                          self.errors)  # fmt: skip
        self.omega = pe.omega if self.model_weights else None
        return replace(res, point_weight=self.omega), pe
