"""The fit's covariance with every error source, and the minima it keeps as hypotheses.

`fit_covariance`: the sandwich ``H^-1 M H^-1`` of the fit's weights ``w`` and each residual's
variance (pixel noise plus the DEM's per-point height error, its DEM part scaled to what the
residuals support, `error_model.dem_variance_scale`), plus the considered biases of
`error_model` (camera calibration, the DEM under the observer). With weights ``1 / v`` (the
fit weighting by the DEM too) it is the inverse of the information. The reported fix's
position columns are measured by predicting again half a metre away
(`measured_position_columns`): the analytic ones can claim far more than the horizon holds.

`keep_hypotheses`: every minimum the descents found that lies more than 3 sigma (combined
covariance) from every hypothesis already kept and that the data cannot rule out, best first.
Ruled out means both: its mean loss is more than ``hypothesis_loss`` above the best's (and
above ``accept_loss``), and its horizon fails the residual test (`error_model.residual_test`,
at ``explained_false_alarm``) that a fix there would have to pass, or that test has under
``TEST_MIN_DOF`` effective dof (a horizon within a posting or two of the map passes it at
any loss, ruling nothing out and nothing in); a place whose own horizon is nearer than the
map resolves is never ruled out by its misfit. Both only where the map has a stated error
(`FitErrorModel.polishes`); on a map that is the ground up to its slope term the pixel-noise
margin stands. The second half matters
where the map is not the truth: unmapped relief lifts every valley's pixel loss alike, the
best wins by chance, and a loss margin made for pixel noise alone would drop the right valley
(realistic GLD100 runs: a fix 1.35 km off, its true valley 1.3 sigma^2 worse in pixel loss,
both explained by the DEM error model; "ok" inside an HPL of 675 m).
A minimum it merges with a kept one only because its own covariance is wide (beyond 3 sigma
of the kept one's alone) is returned too: the fit's covariance holds it as it holds the
hypotheses (a curved valley's linear covariance can be centimetres across where its equal
minima lie metres across).
"""

from __future__ import annotations

import math
from dataclasses import dataclass
from typing import TYPE_CHECKING, NamedTuple

import numpy as np
from numpy.typing import NDArray

from horizon_nav.core.camera import CameraModel
from horizon_nav.core.dem.terrain import Terrain
from horizon_nav.core.frames import R_enu_from_body_radial
from horizon_nav.core.profile_fit.cost import huber_threshold_px
from horizon_nav.core.profile_fit.error_model import (
    PointErrors,
    camera_sensitivity,
    consider_covariance,
    dem_variance_scale,
    nearer_than_resolved,
    residual_test,
    scaled_point_weights,
)
from horizon_nav.core.profile_fit.ground import ground_tangent_basis, on_ground
from horizon_nav.core.profile_fit.normal_equations import design
from horizon_nav.core.profile_fit.residuals import ProfileResiduals

if TYPE_CHECKING:
    from horizon_nav.core.profile_fit.evaluator import Evaluator
    from horizon_nav.core.profile_fit.fit import ProfileFitOptions

F64 = NDArray[np.float64]
MAX_HYPOTHESES = 4
MAX_TRIED = 8  # distinct minima judged (each costs a prediction and a covariance)
TEST_MIN_DOF = 3  # the residual test's power to keep a valley in (module docstring)
SEPARATION_SIGMA = 3.0


@dataclass(frozen=True)
class FitHypothesis:
    """A kept minimum: position, mean loss per observed point (sigma^2) and its (2, 2)
    east/north covariance (m^2)."""

    p_body: F64
    cost: float
    covariance_horizontal_enu_m2: F64


class FitCovariance(NamedTuple):
    """`fit_covariance`'s answer. ``attitude_from_horizon`` (3, 3) rad^2, camera axes: the
    fitted attitude's covariance from the horizon alone (no attitude prior; an axis the
    horizon does not determine gets a variance of about a radian squared): what the IMU's
    per-press refinement may take the fit's attitude for (`core.imu.sky_calibration`)."""

    enu_m2: F64 | None
    pixel_only_enu_m2: F64 | None
    residuals: ProfileResiduals
    point_errors: PointErrors
    attitude_from_horizon: F64 | None = None


def fit_covariance(
    terrain: Terrain,
    camera: CameraModel,
    evaluate: Evaluator,
    res: ProfileResiduals,
    o: ProfileFitOptions,
    R_given: F64,
    measured: bool = False,
    columns: F64 | None = None,
) -> FitCovariance:
    """The east/north covariance with the considered biases, the same without them, the
    residuals re-weighted at this position, the per-point errors (and, when the attitude is
    refined, its covariance from the horizon alone). None where singular. ``res`` must be
    full-pixel residuals; the covariance is of the points near ground does not hide
    (`Evaluator.matched`). ``measured``: the position's columns of the design are measured
    by predicting again a step away (`measured_position_columns`), as the reported fix's
    covariance is; the search's screening keeps the analytic ones (no extra predictions).
    ``columns``: those measured columns at ``res``'s position when already at hand."""
    res_w, pe = evaluate.matched(res, o.huber_k)
    n_params = 5 if o.refines_attitude else 2
    scale = (
        dem_variance_scale(
            res_w, pe, o.pixel_sigma_px, o.huber_k, n_params, o.errors.dem_variance_floor
        )
        if o.errors.dem_error
        else 1.0
    )
    threshold = huber_threshold_px(res_w, o.huber_k * o.pixel_sigma_px, o.huber_anneal)
    A, w, _B = design(terrain, res_w, threshold, o)
    if measured:
        cols = measured_position_columns(terrain, evaluate, res_w, o) if columns is None else (
            np.where(res_w.ok[:, None], columns, 0.0))  # fmt: skip
        if cols is not None:
            A = A.copy()
            A[:, :2] = cols
    # the variance of each residual: pixel noise plus the DEM's part (scaled to what the
    # residuals support), per posting as the weights would count it
    v = o.pixel_sigma_px**2 / scaled_point_weights(pe, o.pixel_sigma_px, scale)
    H_data = (A * w[:, None]).T @ A
    meat_data = (A * (w**2 * v)[:, None]).T @ A
    H, meat = H_data.copy(), meat_data.copy()
    info_att = o.attitude_information()
    if A.shape[1] == 5 and info_att is not None:
        H[2:, 2:] += info_att
        meat[2:, 2:] += info_att
    H_inv = _inverse(H)
    if H_inv is None:
        return FitCovariance(None, None, res_w, pe)
    up = res_w.p_body / np.linalg.norm(res_w.p_body)
    b = np.concatenate((camera_sensitivity(res_w, camera), (res_w.J @ up)[:, None]), axis=1)
    S = np.zeros((5, 5))
    S[:4, :4] = o.errors.camera_covariance
    S[4, 4] = scale * pe.observer_sigma_m**2
    C_info = H_inv @ meat @ H_inv
    C = C_info + consider_covariance(H_inv, A, w, b, S)
    cov: F64 = 0.5 * (C[:2, :2] + C[:2, :2].T)
    pix: F64 = 0.5 * (H_inv[:2, :2] + H_inv[:2, :2].T)  # pixel noise only
    att = None
    if A.shape[1] == 5:
        att = _horizon_only_attitude(H_data, meat_data, A, w, b, S)
    return FitCovariance(cov, pix, res_w, pe, att)


# The step of `measured_position_columns`: where the residuals change linearly with the
# position (ideal GLD100 fixes: the measured columns agree within 3 % from 0.1 to 2 m) and
# well above the prediction's own resolution.
MEASURED_STEP_M = 0.5


def measured_position_columns(
    terrain: Terrain, evaluate: Evaluator, res: ProfileResiduals, o: ProfileFitOptions
) -> F64 | None:
    """(N, 2) px/m: d r / d (east, north on the ground) at ``res``'s position, by forward
    differences of fresh predictions ``MEASURED_STEP_M`` away (0 where a point is not
    predicted at both), or None where a step leaves the DEM.

    Why not the analytic Jacobian: it moves each horizon point as a fixed terrain point, and
    where the skyline is a rounded rise near the camera the point that forms it slides along
    the ground as the camera moves. There the analytic columns can claim many times the
    information the horizon holds (ideal GLD100 runs: a fix 1.37 m off claimed 0.11 m, the
    residuals changing by -0.085 times what the analytic column predicted along its weak
    axis; 6 of 300 fixes outside their HPL, mean NEES 179)."""
    B = ground_tangent_basis(terrain, res.p_body)
    cols = []
    ok = res.ok.copy()
    for k in range(2):
        q = on_ground(terrain, res.p_body + MEASURED_STEP_M * B[:, k], o.height_above_ground_m)
        if q is None:
            return None
        moved = evaluate(q, False, res.R_cam_from_body)
        ok &= moved.ok
        # the step's own length along the ground: on_ground lifts it onto the slope
        along = float(B[:, k] @ (q - res.p_body))
        if not along > 0.0:
            return None
        cols.append((moved.r_px - res.r_px) / along)
    out: F64 = np.where(ok[:, None], np.stack(cols, axis=1), 0.0)
    return out


# What the horizon-only attitude covariance assumes where the horizon says nothing: a radian
# (rad^-2), and a position known to 10 km (m^-2), so that the inverse exists.
_WEAK_ATTITUDE_INFO = 1.0
_WEAK_POSITION_INFO = 1e-8


def _horizon_only_attitude(H_data: F64, meat_data: F64, A: F64, w: F64, b: F64, S: F64
                           ) -> F64 | None:  # fmt: skip
    """(3, 3) the attitude block of the sandwich and consider covariance without the
    attitude prior (`FitCovariance.attitude_from_horizon`)."""
    reg = np.diag([_WEAK_POSITION_INFO] * 2 + [_WEAK_ATTITUDE_INFO] * 3)
    Hi = _inverse(H_data + reg)
    if Hi is None:
        return None
    C = Hi @ meat_data @ Hi + consider_covariance(Hi, A, w, b, S)
    out: F64 = 0.5 * (C[2:, 2:] + C[2:, 2:].T)
    return out


def _inverse(H: F64) -> F64 | None:
    try:
        H_inv: F64 = np.asarray(np.linalg.inv(H), dtype=np.float64)
    except np.linalg.LinAlgError:
        return None
    return H_inv if np.isfinite(H_inv).all() else None


def keep_hypotheses(
    terrain: Terrain,
    camera: CameraModel,
    evaluate: Evaluator,
    best: tuple[F64, ProfileResiduals, float],
    cov_best: F64 | None,
    pool: list[tuple[F64, ProfileResiduals, float]],
    o: ProfileFitOptions,
    R_given: F64,
) -> tuple[tuple[FitHypothesis, ...], list[F64]]:
    """The fit and the other minima worth keeping (module docstring), best first; and the
    minima the data cannot rule out that lie beyond 3 sigma of every kept one under its own
    covariance but within it once their own is added (the same valley by the combined
    covariance): the valley is wider, or more curved, than the kept one's covariance says,
    and the fit's covariance must hold them too (ideal GLD100: a fix 10.5 m off, 0.15 m
    across a valley whose covariance gave 7 mm, its equal minima up to 10 m across it)."""
    if cov_best is None:
        return (), []
    kept = [FitHypothesis(best[0], best[2], cov_best)]
    merged: list[FitHypothesis] = []
    limit = max(o.accept_loss, best[2] + o.hypothesis_loss)
    n_params = 5 if o.refines_attitude else 2
    tried = 0
    for p, res, q in sorted(pool, key=lambda t: t[2]):
        if len(kept) >= MAX_HYPOTHESES or tried >= MAX_TRIED:
            break
        if not q <= limit and not o.errors.polishes:
            continue  # the map is the ground up to its slope term: pixel noise sets the margin
        if any(_separation(h, p, h.covariance_horizontal_enu_m2) <= SEPARATION_SIGMA for h in kept):
            continue  # the same valley as one kept
        if any(_separation(m, p, cov_best) <= SEPARATION_SIGMA for m in merged):
            continue  # one merged already (two descents that ended in one place): count it once
        tried += 1
        if res.ok.size != evaluate.uv.shape[0]:  # coarse residuals: predict on all pixels
            res = evaluate(p, False, res.R_cam_from_body)
            if res.n_ok < o.min_points:
                continue
        cov, _pix, res_w, pe, _att = fit_covariance(terrain, camera, evaluate, res, o, R_given)
        if cov is None:
            continue
        if not q <= limit and not nearer_than_resolved(res_w, o.errors.map_resolution_m):
            T, threshold, dof = residual_test(res_w, pe, o.pixel_sigma_px, o.huber_k, n_params,
                                              o.explained_false_alarm)  # fmt: skip
            if not threshold >= T or dof < TEST_MIN_DOF:  # NaN (too few points) rules out too
                continue  # ruled out: a fix there would fail its residual test
        if all(_separation(h, p, h.covariance_horizontal_enu_m2 + cov) > SEPARATION_SIGMA
               for h in kept):  # fmt: skip
            kept.append(FitHypothesis(p, q, cov))
        else:
            merged.append(FitHypothesis(p, q, cov))
    return tuple(kept), [m.p_body for m in merged]


def _separation(h: FitHypothesis, p: F64, cov: F64) -> float:
    """Mahalanobis distance (sigma) from hypothesis ``h`` to ``p`` under ``cov`` (2, 2)."""
    d = R_enu_from_body_radial(h.p_body)[:2] @ (p - h.p_body)
    try:
        return math.sqrt(max(float(d @ np.linalg.solve(cov, d)), 0.0))
    except np.linalg.LinAlgError:
        return math.inf
