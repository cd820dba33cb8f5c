"""Position by fitting the predicted horizon profile to the observed one, on the surface.

The user stands on the ground (``height_above_ground_m`` above the DEM), so the search is over
the two horizontal coordinates:

1. **Coarse start** (`ProfileFitOptions.grid_points`): the median |normal residual| on a
   subsample of the observed pixels at a grid of positions spanning the prior's horizontal
   covariance (``grid_sigma`` standard deviations along its principal axes). Near horizons
   make the cost non-convex at the scale of a prior of hundreds of metres; the grid puts the
   descent in the right valley. The best grid point starts step 2.
2. **Levenberg–Marquardt** on the Huber cost of the normal residuals (`cost`), with the
   horizon predicted again at every trial position (one prediction per iteration) and the
   Jacobian of `residuals`. A trial that raises the cost is rejected (damping x10); an
   accepted one lowers the damping. Converged when an accepted step is below
   ``convergence_m`` or below ``convergence_sigma`` standard deviations of the current
   estimate.
3. **Measured steps** (`_measured_steps`): up to two Gauss–Newton steps on position columns
   measured by predicting again half a metre away, where the analytic Jacobian stopped the
   descent short of the minimum.

The result carries the horizontal covariance (the sandwich of the Gauss–Newton information on
the measured columns, IRLS weights at the solution, `hypotheses.fit_covariance`), the
residuals of the last prediction and per-iteration diagnostics.
"""

from __future__ import annotations

import math
from collections.abc import Callable
from dataclasses import dataclass, field, replace

import numpy as np
from numpy.typing import ArrayLike, NDArray

from horizon_nav.core.camera import CameraModel
from horizon_nav.core.dem.terrain import Terrain
from horizon_nav.core.frames import R_enu_from_body_radial
from horizon_nav.core.horizon.predict import HorizonOptions
from horizon_nav.core.pnp import so3_exp
from horizon_nav.core.profile_fit.cost import (
    huber_threshold_px,
    median_abs_residual,
    robust_cost,
)
from horizon_nav.core.profile_fit.error_model import (
    FitErrorModel,
    PointErrors,
    nearer_than_resolved,
    residual_test,
)
from horizon_nav.core.profile_fit.evaluator import Evaluator
from horizon_nav.core.profile_fit.ground import on_ground
from horizon_nav.core.profile_fit.hypotheses import (
    FitHypothesis,
    fit_covariance,
    keep_hypotheses,
    measured_position_columns,
)
from horizon_nav.core.profile_fit.normal_equations import design, normal_equations
from horizon_nav.core.profile_fit.normals import curve_normals
from horizon_nav.core.profile_fit.occlusion import mostly_hidden
from horizon_nav.core.profile_fit.residuals import ProfileResiduals, profile_residuals

F64 = NDArray[np.float64]
PROMISING_LOSS = 20.0  # x the acceptable loss: an alternative worth a full descent


WEAK_AXIS_STARTS_M = (20.0, 50.0, 100.0, 300.0)  # `_along_axes`
STRONG_AXIS_STARTS_M = (50.0, 100.0)  # fewer: each start is a coarse descent (fix time)
# Rejected trials before an other-valley descent gives up (damping x10 and the step halved
# each, `_lm`): a near skyline makes wells narrower than a start's distance to them (ideal
# GLD100 run 12: a start 13 m from the truth stalled there after three, and the fix 301 m
# off was ok inside an HPL of 103 m; with six it creeps in).
OTHER_VALLEY_REJECTIONS = 6


@dataclass(frozen=True)
class ProfileFitOptions:
    """Options of `fit_position`.

    ``pixel_sigma_px`` (0.1): observed pixel noise (1 sigma), sets the weights and covariance.
    ``huber_k`` (3): Huber threshold in sigma at convergence. ``huber_anneal`` (3): while the
    residuals are large the threshold is this many times their median (`huber_threshold_px`).
    ``missing_px`` (20): the cost of a pixel with no predicted horizon, as a residual.
    ``height_above_ground_m`` (1.7): camera above the DEM.
    ``grid_points`` (5 per axis; 1 starts at the prior), ``grid_sigma`` (2: half-width in prior
    standard deviations), ``grid_sample_points`` (48 observed pixels per grid evaluation).
    ``max_iterations`` (20: LM predictions), ``max_rejections`` (3: consecutive rejected trials
    that end the fit at a minimum), ``max_step_m`` (200: longest step), ``convergence_m``
    (0.05), ``convergence_sigma`` (0.1), ``initial_damping`` (1e-3), ``secant`` (True: Broyden
    correction of the Jacobian, see `_normal_equations`), ``min_points`` (10 predicted points a
    position needs). ``max_starts`` (4): descents from the best distinct grid points, tried in
    turn until one ends with a mean Huber loss per observed point <= ``accept_loss`` (0.65
    sigma^2; a correct fit has 0.5, a wrong valley that matches most of the horizon but not a
    part of it has more); the best of those tried is kept. When none is accepted the
    grid is refined (spacing halved, up to ``grid_levels`` (3) levels: 5, 9, 17 points per axis):
    near horizons (a crater rim 100 m away) have valleys narrower than the coarse spacing.
    Then, if still none is accepted, grids of these half-widths (``local_search_m``, 80 and 30
    m) around the best fit so far, two descents each. ``min_grid_spacing_resolutions`` (0.5;
    0 turns it off): where the map's effective resolution is known
    (``FitErrorModel.map_resolution_m``) no refined grid over the prior is finer than this
    many resolutions: it would look for valleys narrower than the map can draw (realistic
    GLD100, 150 runs: a faulted press's search 6.2 -> 2.8 s with the same availability;
    `_finer_than_map`). The local grids stay: round the best fit they are cheap, and where
    the map is the ground (the simulated device) they find the valley a coarse grid missed.
    ``coarse_points`` (128; 0 turns it off): the descent first runs on this many observed
    pixels until its step is below ``coarse_convergence_m`` (2 m), then on all of them.
    ``attitude_sigma_rad`` (None): 1-sigma of the given attitude per axis; set, the descent also
    refines the attitude (a small rotation held to the given one by this prior): a pitch
    error otherwise turns into a position error of metres per arcsecond on far horizons.
    ``attitude_covariance_rad2`` (None): the full (3, 3) prior instead (rad^2, small rotation
    ``omega`` in the camera axes of the given attitude, ``R = exp([omega]x) R_given``: the
    horizon camera's frame, see `core.attitude_prior`); when given it replaces
    ``attitude_sigma_rad`` in the prior term (information ``inv(C)``), the cost and the step
    clamp (3 sigma in the Mahalanobis sense). An axis with a huge variance is estimated by the
    fit from the horizon alone. Stored as nested tuples (arrays are accepted).
    ``ambiguity_check`` (True): after the fit, coarse descents from the
    ``ambiguity_starts`` (3) best grid points more than 3 sigma away (attitude held) and up
    to 12 starts along the covariance's axes (attitude free; `_other_valleys`): a
    clearly better valley replaces the fit; one that explains the horizon about as well
    is kept as a hypothesis (``ambiguous``, `core.integrity`). Off only where speed matters
    more than knowing (a fix that does not look cannot say it is ambiguous).
    ``horizon``: how the horizon is predicted. ``errors``: the error sources beyond pixel
    noise (`error_model`: the DEM's height error per point; the camera's calibration
    and the DEM under the observer enter the covariance as considered biases).
    ``hypothesis_loss`` (0.1): a minimum whose mean loss is within this of the best (or
    below ``accept_loss``) and more than 3 sigma away is kept as a hypothesis (`hypotheses`);
    so is one the residual test cannot rule out (`hypotheses`).
    ``accept_explained`` (True): where the map is known not to be the truth (a stated vertical
    error), a descent also ends the search when its residuals pass the residual test a fix
    must pass (at ``explained_false_alarm``, 1e-3, the fault test's default) with at least
    ``accept_min_dof`` (10) effective dof: no valley then reaches the pixel-noise loss, and
    without this the search ran every grid level (5-6 s a realistic GLD100 press, against
    0.5 s, with the same availability and no misleading fix over 360 runs).
    ``reuse_range_fraction`` (2e-3; 0 turns it off): a trial step within this fraction of the
    nearest horizon point's range (and half a posting) of the last prediction reprojects
    that prediction instead of predicting again (`Evaluator`); every descent ends on a
    prediction made at its own position.
    """

    pixel_sigma_px: float = 0.1
    huber_k: float = 3.0
    huber_anneal: float = 3.0
    missing_px: float = 20.0
    height_above_ground_m: float = 1.7
    grid_points: int = 5
    grid_sigma: float = 2.0
    grid_sample_points: int = 24
    max_iterations: int = 20
    max_rejections: int = 3
    max_step_m: float = 200.0
    convergence_m: float = 0.05
    convergence_sigma: float = 0.25
    initial_damping: float = 1e-3
    secant: bool = True
    coarse_points: int = 128
    coarse_convergence_m: float = 2.0
    max_starts: int = 4
    attitude_sigma_rad: float | None = None
    attitude_covariance_rad2: tuple[tuple[float, float, float], ...] | None = None
    grid_levels: int = 3
    local_search_m: tuple[float, ...] = (80.0, 30.0)
    min_grid_spacing_resolutions: float = 0.5
    accept_loss: float = 0.65
    ambiguity_check: bool = True
    ambiguity_starts: int = 3
    hypothesis_loss: float = 0.1
    explained_false_alarm: float = 1e-3
    accept_explained: bool = True
    accept_min_dof: int = 10
    min_points: int = 10
    reuse_range_fraction: float = 2e-3
    horizon: HorizonOptions = HorizonOptions(method="sweep")
    errors: FitErrorModel = FitErrorModel()

    def __post_init__(self) -> None:
        for name in ("pixel_sigma_px", "huber_k", "missing_px", "max_step_m", "initial_damping"):
            v = getattr(self, name)
            if not (v > 0.0 and math.isfinite(v)):
                raise ValueError(f"{name} must be a positive finite number, got {v}")
        if self.grid_points < 1:
            raise ValueError(f"grid_points must be >= 1, got {self.grid_points}")
        if not 0.0 < self.explained_false_alarm < 0.5:
            raise ValueError(
                f"explained_false_alarm must be in (0, 0.5), got {self.explained_false_alarm}"
            )
        if not self.min_grid_spacing_resolutions >= 0.0:
            raise ValueError("min_grid_spacing_resolutions must be >= 0, got "
                             f"{self.min_grid_spacing_resolutions}")  # fmt: skip
        if not self.reuse_range_fraction >= 0.0:
            raise ValueError(f"reuse_range_fraction must be >= 0, got {self.reuse_range_fraction}")
        if self.max_iterations < 1 or self.max_rejections < 1:
            raise ValueError("max_iterations and max_rejections must be >= 1")
        if not self.huber_anneal >= 0.0:
            raise ValueError(f"huber_anneal must be >= 0, got {self.huber_anneal}")
        if self.min_points < 3 or self.grid_sample_points < 3:
            raise ValueError("min_points and grid_sample_points must be >= 3")
        if self.attitude_sigma_rad is not None and not (
            self.attitude_sigma_rad > 0.0 and math.isfinite(self.attitude_sigma_rad)
        ):
            raise ValueError(f"attitude_sigma_rad must be > 0, got {self.attitude_sigma_rad}")
        if self.attitude_covariance_rad2 is not None:
            C = np.asarray(self.attitude_covariance_rad2, dtype=np.float64)
            if C.shape != (3, 3) or not np.isfinite(C).all():
                raise ValueError(f"attitude_covariance_rad2 must be a finite (3, 3), got {C.shape}")
            C = 0.5 * (C + C.T)
            if not np.linalg.eigvalsh(C)[0] > 0.0:
                raise ValueError("attitude_covariance_rad2 must be positive definite")
            rows = tuple((float(r[0]), float(r[1]), float(r[2])) for r in C)
            object.__setattr__(self, "attitude_covariance_rad2", rows)

    @property
    def refines_attitude(self) -> bool:
        """The fit refines the attitude within a prior (scalar or full)."""
        return self.attitude_covariance_rad2 is not None or self.attitude_sigma_rad is not None

    def attitude_information(self) -> F64 | None:
        """(3, 3) rad^-2: the inverse of the attitude prior's covariance (None: held)."""
        if self.attitude_covariance_rad2 is not None:
            out: F64 = np.linalg.inv(np.asarray(self.attitude_covariance_rad2, dtype=np.float64))
            return 0.5 * (out + out.T)
        if self.attitude_sigma_rad is not None:
            return np.eye(3) / self.attitude_sigma_rad**2
        return None


@dataclass(frozen=True)
class FitIteration:
    """One LM trial: a prediction at a candidate position and whether it was taken."""

    p_body: F64  # the candidate
    accepted: bool
    cost: float  # robust cost at the candidate (inf when nothing was predicted)
    step_m: float
    damping: float
    n_points: int  # predicted points at the candidate
    elapsed_s: float | None
    first_of_start: bool = False  # the first trial from a new start position


@dataclass(frozen=True)
class ProfileFit:
    """Outcome of `fit_position`. ``ok`` False: ``reason`` says why, the rest is the best
    known state (``residuals`` may be None when nothing was ever predicted)."""

    ok: bool
    reason: str | None
    p_body: F64
    start_p_body: F64  # the grid's best point (the prior on the ground when no grid)
    residuals: ProfileResiduals | None
    covariance_horizontal_enu_m2: F64 | None  # (2, 2) east, north
    converged: bool
    iterations: tuple[FitIteration, ...]
    grid_evaluations: int
    rms_px: float
    R_cam_from_body: F64 | None = None  # the attitude of the fit (refined when asked)
    starts: int = 1  # descents run (a bad valley makes the fit try the next grid start)
    # per observed point, sigma^2: the Huber loss plus the attitude prior (0.5: a good fit)
    mean_loss: float = math.nan
    alternative_p_body: F64 | None = None  # another valley explaining the horizon as well
    hypotheses: tuple[FitHypothesis, ...] = ()  # every kept minimum, best (the fit) first
    point_errors: PointErrors | None = None  # the DEM's per-point errors at the fit
    covariance_pixel_only_enu_m2: F64 | None = None  # (2, 2) without the considered biases
    # the fitted attitude's covariance from the horizon alone (`FitCovariance`), camera axes
    attitude_covariance_horizon_rad2: F64 | None = None
    # (2,) east, north m: what the polish and the measured steps moved the search's minimum
    # (two estimates of one valley: its outer product is in the covariance)
    refined_enu_m: F64 | None = None
    # horizon predictions made (grid points, LM trials, other valleys, covariance): the work,
    # which ``iterations`` (the descents' accepted and rejected LM steps) undercounts
    predictions: int = 0


def fit_position(
    terrain: Terrain,
    *,
    camera: CameraModel,
    uv_observed_px: ArrayLike,
    R_cam_from_body: ArrayLike,
    prior_position_body_m: ArrayLike,
    prior_covariance_body_m2: ArrayLike,
    options: ProfileFitOptions = ProfileFitOptions(),
    timer: Callable[[], float] | None = None,
) -> ProfileFit:
    """Camera position on the surface from observed horizon pixels and a known attitude.

    ``uv_observed_px`` (N, 2) as imaged; ``R_cam_from_body`` (3, 3); the prior (3,) m and its
    (3, 3) covariance in the body frame (only its horizontal part is used, for the grid).
    ``ValueError`` on malformed inputs; a fit that cannot proceed is a result with ``ok`` False.
    """
    o = options
    uv = np.asarray(uv_observed_px, dtype=np.float64)
    if uv.ndim != 2 or uv.shape[1] != 2 or uv.shape[0] < o.min_points:
        raise ValueError(f"uv_observed_px must be (N >= {o.min_points}, 2), got {uv.shape}")
    if not np.isfinite(uv).all():
        raise ValueError("uv_observed_px holds NaN or inf; drop those points first")
    R = np.asarray(R_cam_from_body, dtype=np.float64).reshape(3, 3)
    prior = np.asarray(prior_position_body_m, dtype=np.float64).reshape(3)
    C = np.asarray(prior_covariance_body_m2, dtype=np.float64)
    if C.shape != (3, 3) or not np.isfinite(C).all():
        raise ValueError(f"prior_covariance_body_m2 must be a finite (3, 3), got {C.shape}")
    normals = curve_normals(uv)

    p0 = on_ground(terrain, prior, o.height_above_ground_m)
    if p0 is None:
        return _failed(prior, "the prior position is outside the DEM (no height there)")

    coarse = _subsample(uv.shape[0], o.coarse_points) if o.coarse_points else None

    evaluate = Evaluator(terrain, camera, R, uv, normals, coarse, o.horizon, o.pixel_sigma_px,
                         o.errors, o.reuse_range_fraction)  # fmt: skip

    search = _Search(terrain, camera, evaluate, uv, normals, R, o, timer, first_start=p0)
    _grid_search(search, p0, C)
    _local_search(search)
    best = search.best
    if best is None or best.res is None:
        return replace(
            _failed(search.first_start, search.problem, n_grid=search.n_grid,
                    history=search.history),
            predictions=search.n_grid + evaluate.predictions,
        )  # fmt: skip
    # Too near everywhere: no other valley to look for either (the fix is refused anyway).
    level0 = [] if search.too_near else search.level0_starts
    fit = _finish(terrain, camera, evaluate, best, search.candidates, level0, o, timer, R,
                  search.history, search.n_grid, C)  # fmt: skip
    return replace(fit, predictions=search.n_grid + evaluate.predictions)


@dataclass
class _Search:
    """The search's inputs and what it has found so far (`_grid_search`, `_local_search`)."""

    terrain: Terrain
    camera: CameraModel
    evaluate: Evaluator
    uv: F64
    normals: F64
    R: F64
    o: ProfileFitOptions
    timer: Callable[[], float] | None
    first_start: F64
    history: list[FitIteration] = field(default_factory=list)
    candidates: list[_Descent] = field(default_factory=list)
    best: _Descent | None = None
    problem: str = "no start position"
    n_grid: int = 0
    level0_starts: list[F64] = field(default_factory=list)
    too_near: bool = False  # every grid point and the first descent see a horizon the map cannot

    def done(self) -> bool:
        return self.best is not None and (_good(self.best, self.o) or self.too_near)

    def descend(self, start: F64) -> _Descent | None:
        """One descent from ``start``, kept as a candidate (and the best when it is)."""
        d = _descend_start(self.terrain, self.evaluate, start, self.o, self.timer, self.R)
        self.history.extend(d.iterations)
        if d.res is None or d.res.n_ok < self.o.min_points:
            self.problem = d.problem
            return None
        self.candidates.append(d)
        if self.best is None or d.quality < self.best.quality:
            self.best = d
        return d

    def starts(self, centre: F64, C: F64, points: int) -> tuple[list[F64], list[F64], bool]:
        starts, n, ranked, all_near = _grid_starts(
            self.terrain, self.camera, self.R, self.uv, self.normals, centre, C, self.o, points
        )
        self.n_grid += n
        return starts, ranked if n else [], all_near


def _grid_search(s: _Search, p0: F64, C: F64) -> None:
    """Grids over the prior, refined level by level until a descent is good (`_good`), or
    every grid point sees a horizon the map cannot draw, or the next level would be finer
    than the map (`_finer_than_map`)."""
    o = s.o
    for level in range(o.grid_levels if o.grid_points > 1 else 1):
        points = (o.grid_points - 1) * 2**level + 1
        if level > 0 and _finer_than_map(_grid_spacing_m(p0, C, o, points), o):
            return
        starts, ranked, all_near = s.starts(p0, C, points)
        if level == 0:
            s.first_start = starts[0]
            s.level0_starts = ranked  # every grid point, best first
        for start in starts[: o.max_starts]:
            d = s.descend(start)
            if d is None or d.res is None:
                continue
            s.too_near = level == 0 and all_near and nearer_than_resolved(
                d.res, o.errors.map_resolution_m)  # fmt: skip
            if s.done():
                return


def _local_search(s: _Search) -> None:
    """Still not explained: the right valley may be narrower than the finest grid (a rim 100 m
    away) but close to the best fit, so small grids round it, two descents each. Not where
    the whole prior region sees a horizon nearer than the map resolves: the near-horizon test
    (`core.integrity.assess`) refuses any fix there, so the search (hundreds of predictions,
    seconds on a CM4) would only delay "face a farther horizon"."""
    o = s.o
    for half_width in o.local_search_m:
        if s.best is None or s.done():
            return
        C_local = np.eye(3) * (half_width / o.grid_sigma) ** 2
        starts, _ranked, _near = s.starts(s.best.p, C_local, o.grid_points)
        for start in starts[:2]:
            s.descend(start)


def _finish(
    terrain: Terrain,
    camera: CameraModel,
    evaluate: Evaluator,
    best: _Descent,
    candidates: list[_Descent],
    level0_starts: list[F64],
    o: ProfileFitOptions,
    timer: Callable[[], float] | None,
    R: F64,
    history: list[FitIteration],
    n_grid: int,
    cov_prior: F64 | None = None,
) -> ProfileFit:
    """The fit's result from its best descent: covariance (with the considered biases), the
    other valleys when asked (`_other_valleys`), and the kept hypotheses."""
    assert best.res is not None
    others: list[tuple[F64, ProfileResiduals, float]] = []
    if o.ambiguity_check and level0_starts:
        cov0 = fit_covariance(terrain, camera, evaluate, best.res, o, R)[0]
        if cov0 is not None:
            better, others = _other_valleys(terrain, evaluate, best, cov0, level0_starts, o,
                                            timer, R, cov_prior)  # fmt: skip
            if better is not None:
                d = _descend(terrain, evaluate, better, o, timer, R, halve_on_reject=True)
                history.extend(d.iterations)
                if d.res is not None and d.res.n_ok >= o.min_points and d.quality < best.quality:
                    candidates.append(best)
                    best = d
    assert best.res is not None
    p_search = best.p
    if o.errors.polishes and not evaluate.model_weights:
        best = _polish(terrain, evaluate, best, o, timer, R, history)
    best, cols = _measured_steps(terrain, evaluate, best, o, R)
    assert best.res is not None
    cov, cov_pix, res, pe, att_horizon = fit_covariance(terrain, camera, evaluate, best.res, o, R,
                                                        measured=True, columns=cols)  # fmt: skip
    moved = R_enu_from_body_radial(best.p)[:2] @ (best.p - p_search)
    if cov is not None:  # two estimates of one valley differ by model error: count it
        cov = cov + np.outer(moved, moved)
    pool = [(c.p, c.res, c.quality) for c in candidates if c is not best and c.res is not None]
    hyps, merged = keep_hypotheses(terrain, camera, evaluate, (best.p, res, best.quality), cov,
                                   pool + others, o, R)  # fmt: skip
    alternative = hyps[1].p_body if len(hyps) > 1 else None
    if cov is not None:  # the fix's covariance holds every minimum the data cannot rule out
        E = R_enu_from_body_radial(best.p)[:2]
        for q in [h.p_body for h in hyps[1:]] + merged:
            d_en = E @ (q - best.p)
            cov = cov + np.outer(d_en, d_en)
    a = res.r_px[res.ok]
    return ProfileFit(
        ok=True,
        reason=None,
        p_body=best.p,
        start_p_body=best.start,
        residuals=res,
        covariance_horizontal_enu_m2=cov,
        converged=best.converged,
        iterations=tuple(history),
        grid_evaluations=n_grid,
        rms_px=float(np.sqrt(np.mean(a**2))) if a.size else math.nan,
        R_cam_from_body=res.R_cam_from_body,
        starts=sum(1 for it in history if it.first_of_start) or 1,
        mean_loss=best.quality,
        alternative_p_body=alternative,
        hypotheses=hyps,
        point_errors=pe,
        covariance_pixel_only_enu_m2=cov_pix,
        attitude_covariance_horizon_rad2=att_horizon,
        refined_enu_m=moved,
    )


def _polish(
    terrain: Terrain,
    evaluate: Evaluator,
    best: _Descent,
    o: ProfileFitOptions,
    timer: Callable[[], float] | None,
    R_given: F64,
    history: list[FitIteration],
) -> _Descent:
    """One more descent from the chosen minimum with the DEM model's point weights
    (`FitErrorModel.dem_polish`). The covariance that follows keeps the search's pixel
    weights: the model-weighted one (its inverse information) was optimistic where unmapped
    relief near the observer biases the whole near horizon (GLD100 with sub-resolution
    relief, 40 runs: NEES 16; the pixel-weighted sandwich at the polished position plus the
    polish's move, 3.4 on those 40 and 1.61 on 200). The minimum as it was when the polish
    loses its points."""
    assert best.res is not None
    evaluate.model_weights = True
    res_w = evaluate.reweigh(best.res)[0]
    p, res, _used, converged = _lm(
        terrain, lambda q, Rq: evaluate(q, False, Rq, reuse=True), res_w, o, timer, history,
        o.max_iterations, o.convergence_m, R_given, evaluate.fresh,
    )  # fmt: skip
    evaluate.model_weights = False
    evaluate.omega = None
    if res.n_ok < o.min_points:
        return best
    # The valley's quality stays the search's (hypotheses are compared on one loss).
    return _Descent(best.start, p, replace(res, point_weight=None), best.iterations,
                    converged, best.quality, "")  # fmt: skip


MEASURED_STEPS = 2


def _measured_steps(
    terrain: Terrain, evaluate: Evaluator, best: _Descent, o: ProfileFitOptions, R_given: F64
) -> tuple[_Descent, F64 | None]:
    """Up to ``MEASURED_STEPS`` Gauss–Newton steps of the position on the measured columns
    (`measured_position_columns`), each taken only when it lowers the cost. Where the
    analytic Jacobian claims information the horizon does not hold the descent stops where
    that Jacobian's gradient vanishes, short of the minimum (ideal GLD100: a fix 9.6 m off
    whose cost fell further towards the truth); these steps finish it. Also returns the
    measured columns at the returned position when it has them (None otherwise), so that the
    covariance there does not predict them again."""
    cols: F64 | None = None
    for _ in range(MEASURED_STEPS):
        res = best.res
        if res is None or res.R_cam_from_body is None:
            break
        cols = measured_position_columns(terrain, evaluate, res, o)
        if cols is None:
            break
        threshold = huber_threshold_px(res, o.huber_k * o.pixel_sigma_px, o.huber_anneal)
        _A, w, B = design(terrain, res, threshold, o)
        try:
            delta = -np.linalg.solve((cols * w[:, None]).T @ cols, (cols * w[:, None]).T @ res.r_px)
        except np.linalg.LinAlgError:
            break
        step = float(np.linalg.norm(delta))
        if not math.isfinite(step) or step < o.convergence_m:
            break
        delta *= min(1.0, o.max_step_m / step)
        cand = on_ground(terrain, res.p_body + B @ delta, o.height_above_ground_m)
        if cand is None:
            break
        new = evaluate(cand, False, res.R_cam_from_body)
        R = res.R_cam_from_body
        if new.n_ok < o.min_points or not (
            _total_cost(new, threshold, o, R, R_given) < _total_cost(res, threshold, o, R, R_given)
        ):
            break
        best = replace(best, p=cand, res=new)  # its quality stays the search's, as `_polish`
        cols = None  # measured at the position left behind
    return best, cols


def _descend_start(
    terrain: Terrain,
    evaluate: Evaluator,
    start: F64,
    o: ProfileFitOptions,
    timer: Callable[[], float] | None,
    R_given: F64,
) -> _Descent:
    """`_descend`, and when the attitude is refined and that descent is not acceptable, again
    with the attitude held during the coarse descent; the better of the two. Freed from the
    start, a weak attitude prior can let the attitude twist to fit a wrong valley (a
    Sun-and-gravity capture on Big Tujunga, 130" prior, found none of its starts acceptable);
    held, it cannot, and is refined once the position is close."""
    d = _descend(terrain, evaluate, start, o, timer, R_given)
    if not o.refines_attitude or not o.coarse_points or _good(d, o):
        return d
    held = _descend(terrain, evaluate, start, o, timer, R_given, hold=True)
    held.iterations[:0] = d.iterations
    if held.res is not None and held.res.n_ok >= o.min_points and held.quality < d.quality:
        return held
    d.iterations[:] = held.iterations
    return d


@dataclass
class _Descent:
    start: F64
    p: F64
    res: ProfileResiduals | None
    iterations: list[FitIteration]
    converged: bool
    quality: float  # per observed point (sigma^2): Huber loss, missing points, attitude prior
    problem: str
    explained: bool = False  # passes the residual test with the DEM error model


def _good(d: _Descent, o: ProfileFitOptions) -> bool:
    """A descent that ends the search: its pixel-noise loss is acceptable. (Ending it once the
    DEM error model explains the residuals was tried: where the model is pessimistic a wrong
    valley passes, and the simulated device's fix moved 400 m.)"""
    return d.quality <= o.accept_loss or d.explained


def _descend(
    terrain: Terrain,
    evaluate: Evaluator,
    start: F64,
    o: ProfileFitOptions,
    timer: Callable[[], float] | None,
    R_given: F64,
    hold: bool = False,
    halve_on_reject: bool = False,
) -> _Descent:
    """Levenberg–Marquardt from ``start`` (module docstring, step 2): first on a subsample of
    ``coarse_points`` observed pixels (4x cheaper predictions while the steps are long), then
    on all of them from where the coarse descent stopped. ``hold``: the coarse descent holds
    the attitude (refined only on all pixels; see `_descend_start`). ``halve_on_reject``:
    as `_lm`'s."""
    history: list[FitIteration] = []
    p = start
    R_start: F64 | None = None
    budget = o.max_iterations
    if o.coarse_points:
        coarse = evaluate(p, True)
        if coarse.n_ok >= o.min_points:
            o_c = replace(o, attitude_sigma_rad=None, attitude_covariance_rad2=None) if hold else o
            p, res_c, used, _conv = _lm(
                terrain, lambda q, Rq: evaluate(q, True, Rq, reuse=True), coarse, o_c, timer,
                history, budget, o.coarse_convergence_m, R_given,
                lambda r: evaluate.fresh(r, use_coarse=True), halve_on_reject=halve_on_reject,
            )  # fmt: skip
            R_start = res_c.R_cam_from_body
            budget = max(budget - used, o.max_rejections + 1)
    res = evaluate(p, False, R_start)
    if res.n_ok < o.min_points:
        return _Descent(
            start, p, None, history, False, math.inf,
            f"the DEM predicts a horizon for only {res.n_ok} of {res.ok.size} observed pixels "
            "at the start position; check the attitude (is the camera pointed at the horizon?)",
        )  # fmt: skip
    res = evaluate.reweigh(res)[0]
    p, res, _used, converged = _lm(
        terrain, lambda q, Rq: evaluate(q, False, Rq, reuse=True), res, o, timer, history,
        budget, o.convergence_m, R_given, evaluate.fresh, halve_on_reject=halve_on_reject,
    )  # fmt: skip
    quality = _mean_cost(res, o, R_given)
    explained = o.accept_explained and o.errors.polishes and _explained(evaluate, res, o)
    return _Descent(start, p, res, history, converged, quality, "", explained)


def _explained(evaluate: Evaluator, res: ProfileResiduals, o: ProfileFitOptions) -> bool:
    """Whether the residuals pass the residual test a fix must pass (DEM model included) and
    that test has the power to tell (``accept_min_dof``): a horizon within a posting or two
    of the map (a near rise) passes at any pixel loss."""
    res_w, pe = evaluate.matched(res, o.huber_k)
    n_params = 5 if o.refines_attitude else 2
    T, threshold, dof = residual_test(res_w, pe, o.pixel_sigma_px, o.huber_k, n_params,
                                      o.explained_false_alarm)  # fmt: skip
    return bool(threshold >= T) and dof >= o.accept_min_dof and not mostly_hidden(res_w)


def _lm(
    terrain: Terrain,
    evaluate: Callable[[F64, F64], ProfileResiduals],
    res: ProfileResiduals,
    o: ProfileFitOptions,
    timer: Callable[[], float] | None,
    history: list[FitIteration],
    max_iterations: int,
    convergence_m: float,
    R_given: F64,
    fresh: Callable[[ProfileResiduals], ProfileResiduals] | None = None,
    stop_at: Callable[[F64, ProfileResiduals], bool] | None = None,
    halve_on_reject: bool = False,
) -> tuple[F64, ProfileResiduals, int, bool]:
    """LM iterations from the residuals ``res`` at ``res.p_body``; appends to ``history``.
    Returns the position, its residuals (with the attitude they were computed at; ``fresh``
    predicts them again where the last step was only reprojected), the iterations used and
    whether it converged. ``stop_at(p, res)``: where the descent may stop at once (it
    reached somewhere known). With an attitude prior (``o.attitude_sigma_rad``
    or ``o.attitude_covariance_rad2``) the attitude is refined too, held to the given one by
    that prior. ``halve_on_reject``: a rejected trial also halves the next one's length (the
    other-valley search, whose wells may be narrower than the Gauss-Newton step towards them:
    there the damping alone shrank the step by a few per cent per rejection, and a descent
    13 m from the truth's well stalled at its start, ideal GLD100 integrity run 12; the
    fit's own descents keep the damping alone, which takes fewer predictions there)."""
    p = res.p_body
    assert res.R_cam_from_body is not None
    R = res.R_cam_from_body
    floor_px = o.huber_k * o.pixel_sigma_px
    lam = o.initial_damping
    converged = False
    rejections = 0
    used = 0
    first = not history
    secant: tuple[F64, F64, NDArray[np.bool_]] | None = None
    info_att = o.attitude_information()
    radius = o.max_step_m
    for _ in range(max_iterations):
        used += 1
        t0 = timer() if timer else None
        threshold = huber_threshold_px(res, floor_px, o.huber_anneal)
        cost = _total_cost(res, threshold, o, R, R_given)
        H, g, B = normal_equations(terrain, res, threshold, o, secant, R_given)
        stepped = _damped_step(H, g, lam, o, info_att, radius)
        if stepped is None:
            break  # the horizon does not constrain the position here: keep what we have
        delta, step = stepped
        R_cand = so3_exp(delta[2:]) @ R if delta.size > 2 else R
        cand = on_ground(terrain, p + B @ delta[:2], o.height_above_ground_m)
        new = evaluate(cand, R_cand) if cand is not None else None
        c_new = math.inf
        if new is not None and new.n_ok >= o.min_points:
            c_new = _total_cost(new, threshold, o, R_cand, R_given)
        accepted = c_new < cost
        history.append(
            FitIteration(
                p_body=cand if cand is not None else p + B @ delta[:2],
                accepted=accepted,
                cost=c_new,
                step_m=step,
                damping=lam,
                n_points=new.n_ok if new is not None else 0,
                elapsed_s=(timer() - t0) if timer and t0 is not None else None,
                first_of_start=first,
            )
        )
        first = False
        if accepted and new is not None and cand is not None:
            secant = (new.r_px - res.r_px, delta, new.ok & res.ok) if o.secant else None
            p, res, R = cand, new, R_cand
            lam = max(lam / 10.0, 1e-9)
            radius = o.max_step_m
            rejections = 0
            sigma_step = math.sqrt(max(float(delta @ H @ delta), 0.0))
            if step < convergence_m or sigma_step < o.convergence_sigma:
                converged = True
                break
            if stop_at is not None and stop_at(p, res):
                break
        else:
            lam *= 10.0
            if halve_on_reject:
                radius = 0.5 * step
            rejections += 1
            if rejections >= o.max_rejections:
                # No step lowers the cost: a minimum, to the resolution of the prediction.
                converged = True
                break
    return p, res if fresh is None else fresh(res), used, converged


def _damped_step(
    H: F64, g: F64, lam: float, o: ProfileFitOptions, info_att: F64 | None, radius: float
) -> tuple[F64, float] | None:
    """The LM step (position, then the attitude's turn) and its horizontal length (m), at most
    ``radius`` (the whole step scaled) and a 3-sigma turn of the attitude prior; None where H
    is singular."""
    try:
        delta: F64 = np.asarray(
            -np.linalg.solve(H + lam * np.diag(np.diag(H)), g), dtype=np.float64
        )
    except np.linalg.LinAlgError:
        return None
    step = float(np.linalg.norm(delta[:2]))
    if step > radius:
        delta *= radius / step
        step = radius
    if delta.size > 2 and info_att is not None:
        # the prior makes larger turns than 3 sigma implausible
        rot_sigma = math.sqrt(max(float(delta[2:] @ info_att @ delta[2:]), 0.0))
        if rot_sigma > 3.0:
            delta[2:] *= 3.0 / rot_sigma
    return delta, step


def _total_cost(
    res: ProfileResiduals, threshold_px: float, o: ProfileFitOptions, R: F64, R_given: F64
) -> float:
    """Robust cost in units of sigma^2 (half a chi-square), plus the attitude prior."""
    c = robust_cost(res, threshold_px, o.missing_px) / o.pixel_sigma_px**2
    info_att = o.attitude_information()
    if info_att is not None:
        c += 0.5 * attitude_mahalanobis2(R, R_given, info_att)
    return c


def _mean_cost(res: ProfileResiduals, o: ProfileFitOptions, R_given: F64) -> float:
    """A descent's quality: `_total_cost` per observed point at the pixel-noise Huber floor.
    The attitude prior counts as the descent itself counts it: a valley reached by turning the
    camera far from the stars' and gyro's attitude is no valley (a 0.5 deg twist against a 49"
    prior once passed with a pixel loss of 0.53 while the truth was 190 m away)."""
    assert res.R_cam_from_body is not None
    floor_px = o.huber_k * o.pixel_sigma_px
    return _total_cost(res, floor_px, o, res.R_cam_from_body, R_given) / res.ok.size


def attitude_mahalanobis2(R: F64, R_given: F64, information_rad2: F64) -> float:
    """``omega' I omega`` of the turn ``R = exp([omega]x) R_given`` against the attitude
    prior's information ``I`` (rad^-2): chi-square with 3 dof when the prior is honest."""
    from scipy.spatial.transform import Rotation

    omega = Rotation.from_matrix(R @ R_given.T).as_rotvec()
    return float(omega @ information_rad2 @ omega)


def _other_valleys(
    terrain: Terrain,
    evaluate: Evaluator,
    best: _Descent,
    cov_en: F64,
    starts: list[F64],
    o: ProfileFitOptions,
    timer: Callable[[], float] | None,
    R_given: F64,
    cov_prior: F64 | None = None,
) -> tuple[F64 | None, list[tuple[F64, ProfileResiduals, float]]]:
    """(a better valley or None, the other valleys its full descents found: position,
    residuals, mean loss on all pixels).

    Descents on the coarse pixels only (about a tenth of the fit's cost each) from the
    ``ambiguity_starts`` best-scoring grid starts more than 3 sigma from the fit, and from
    either side of it along its covariance's axes (`_along_axes`). A near,
    featureless horizon can match in two places: a fix that only knows one of them claims a
    precision it does not have, and a filter that trusts it follows the wrong one. A valley
    clearly better than the fit's (the fit stopped in a local minimum that passed the
    acceptance loss) is returned first, for a full descent. A coarse descent that ends within
    ``PROMISING_LOSS`` times the acceptable loss goes on with a full descent.
    """
    E = R_enu_from_body_radial(best.p)[:2]
    info = np.linalg.inv(cov_en)

    def mahalanobis(q: F64) -> float:
        d = E @ (q - best.p)
        return math.sqrt(max(float(d @ info @ d), 0.0))

    far = _valley_starts(terrain, best.p, cov_en, starts, o, cov_prior, mahalanobis)
    if not far:
        return None, []
    here = evaluate(best.p, True, best.res.R_cam_from_body if best.res else None)
    if here.n_ok < o.min_points:
        return None, []
    q_here = _mean_cost(here, o, R_given)
    similar: list[tuple[F64, ProfileResiduals, float]] = []
    # a well inside the covariance counts as another only this far from the fit (m): nearer,
    # the two are one valley's bottom seen on the coarse pixels and on all of them
    spacing_inside_m = max(1.0, 0.5 * math.sqrt(float(np.linalg.eigvalsh(cov_en)[0])))

    def clearly_better(q: F64, res: ProfileResiduals) -> bool:
        return _mean_cost(res, o, R_given) < q_here - o.hypothesis_loss

    def back_in_fit(q: F64, res: ProfileResiduals) -> bool:
        # in the fit's own well and no better than the fit: the rest of the way is its
        # bottom (about half an axis descent's predictions went there)
        near = float(np.linalg.norm(E @ (q - best.p))) <= spacing_inside_m
        return near and not clearly_better(q, res)

    for start, held in far:
        stop = (lambda q, _r: mahalanobis(q) <= 3.0) if held else back_in_fit
        got = _coarse_other_descent(terrain, evaluate, start, held, o, timer, R_given, stop)
        if got is None:
            continue
        p_alt, q_alt = got
        if mahalanobis(p_alt) <= 3.0:
            inside_better = not held and q_alt < q_here - o.hypothesis_loss and float(
                np.linalg.norm(E @ (p_alt - best.p))) > spacing_inside_m  # fmt: skip
            if inside_better:  # a clearly better well the fit's covariance did not exclude
                return p_alt, similar
            continue  # it came back to the fit's valley
        # The mean loss of a correct fit scatters by about 0.5 sqrt(2 / N) (0.06 on 128 px).
        if q_alt < q_here - o.hypothesis_loss:
            return p_alt, similar
        if q_alt > PROMISING_LOSS * max(o.accept_loss, q_here):
            continue
        # Promising but not there yet (a weak attitude lets position and turn trade slowly):
        # a full descent says whether it is another valley as good as the fit's.
        d = _descend(terrain, evaluate, p_alt, o, timer, R_given, halve_on_reject=True)
        if d.res is None or d.res.n_ok < o.min_points or mahalanobis(d.p) <= 3.0:
            continue
        if d.quality < best.quality - o.hypothesis_loss:
            return d.p, similar
        similar.append((d.p, d.res, d.quality))  # `keep_hypotheses` judges whether it stays
    return None, similar


def _valley_starts(
    terrain: Terrain,
    p: F64,
    cov_en: F64,
    starts: list[F64],
    o: ProfileFitOptions,
    cov_prior: F64 | None,
    mahalanobis: Callable[[F64], float],
) -> list[tuple[F64, bool]]:
    """`_other_valleys`' starts, each with whether its descent holds the attitude: the
    ``ambiguity_starts`` best grid starts beyond 3 sigma and one grid spacing of the fit at
    ``p`` (held), then `_along_axes` (free)."""
    E = R_enu_from_body_radial(p)[:2]
    # a start within one grid spacing of the fit descends back into its valley: skip those
    spacing = _grid_spacing_m(p, cov_prior, o, o.grid_points) if cov_prior is not None else 0.0
    grid = [
        q for q in starts if mahalanobis(q) > 3.0 and float(np.linalg.norm(E @ (q - p))) > spacing
    ][: o.ambiguity_starts]
    return [(q, True) for q in grid] + [(q, False) for q in _along_axes(terrain, p, cov_en, o)]


def _coarse_other_descent(
    terrain: Terrain,
    evaluate: Evaluator,
    start: F64,
    held: bool,
    o: ProfileFitOptions,
    timer: Callable[[], float] | None,
    R_given: F64,
    stop_at: Callable[[F64, ProfileResiduals], bool],
) -> tuple[F64, float] | None:
    """One of `_other_valleys`' descents on the coarse pixels from ``start``: (where it
    ended, its mean loss there), None where the start sees too few points.

    From the grid's starts (``held``) the attitude is held (as `_descend_start`'s second
    try): a weak attitude prior lets the turn trade with the position along the way and the
    descent stall, and it stops once back in the fit's valley. Along the fit's own axes the
    valley is that trade: there the other well lies where the attitude turns too (a rendered
    demo press: the truth 41 m down the weak axis and 279" of yaw from the fit, out of reach
    of the held attitude), and it may lie inside the fit's covariance: descend to its
    bottom. ``stop_at(p, res)``: where the descent has come back to the fit."""
    coarse = evaluate(start, True)
    if coarse.n_ok < o.min_points:
        return None
    rejections = max(o.max_rejections, OTHER_VALLEY_REJECTIONS)
    opts = (replace(o, attitude_sigma_rad=None, attitude_covariance_rad2=None,
                    max_rejections=rejections) if held
            else replace(o, max_rejections=rejections))  # fmt: skip
    p_alt, res_alt, _used, _conv = _lm(
        terrain, lambda q, Rq: evaluate(q, True, Rq, reuse=True), coarse, opts, timer, [],
        o.max_iterations, o.coarse_convergence_m, R_given,
        lambda r: evaluate.fresh(r, use_coarse=True),
        stop_at, halve_on_reject=True,
    )  # fmt: skip
    return p_alt, _mean_cost(res_alt, o, R_given)


def _along_axes(terrain: Terrain, p: F64, cov_en: F64, o: ProfileFitOptions) -> list[F64]:
    """Starts 20, 50, 100 and 300 m either side of the fit along its covariance's weakest
    axis, then 50 and 100 m along its strongest (those beyond 3 sigma), all well inside the
    coarse grid's spacing. A far horizon seen along the line of sight barely changes over
    hundreds of metres on the weak axis: the grid's starts may all lie across that valley,
    while the fit sits in a narrow well on it (ideal GLD100: a fix 133 m off with 0.4 m sigma
    along the axis, the horizon there matching the true one to 0.01 px; another 23 m off in a
    well 0.01 x 1.1 m wide, inside the grid's spacing and short of the 100 m starts). Across
    it a near horizon's cost is rugged: a rendered demo press (near ridges 1.3 km off on one
    side of the view) stopped in a well 56 m from the truth's, its residuals 0.085 px against
    0.054 at the truth, accepted and ok inside 41 m."""
    w, V = np.linalg.eigh(0.5 * (cov_en + cov_en.T))
    out = []
    for k, distances in ((1, WEAK_AXIS_STARTS_M), (0, STRONG_AXIS_STARTS_M)):
        axis = R_enu_from_body_radial(p)[:2].T @ V[:, k]
        for d in distances:
            if d > 3.0 * math.sqrt(max(float(w[k]), 0.0)):
                for sign in (1.0, -1.0):
                    q = on_ground(terrain, p + sign * d * axis, o.height_above_ground_m)
                    if q is not None:
                        out.append(q)
    return out


def _subsample(n: int, k: int) -> NDArray[np.int64]:
    """``k`` indices spread evenly over ``n`` (all of them when ``k >= n``)."""
    out: NDArray[np.int64] = np.unique(np.linspace(0, n - 1, min(k, n)).round().astype(np.int64))
    return out


def _grid_spacing_m(p0: F64, C: F64, o: ProfileFitOptions, grid_points: int) -> float:
    """The coarse grid's spacing along the prior's narrow axis (m)."""
    E = R_enu_from_body_radial(p0)[:2]
    ev = np.linalg.eigvalsh(0.5 * (E @ C @ E.T + (E @ C @ E.T).T))
    return 2.0 * o.grid_sigma * math.sqrt(max(float(ev[0]), 0.0)) / max(grid_points - 1, 1)


def _finer_than_map(spacing_m: float, o: ProfileFitOptions) -> bool:
    """A grid of this spacing looks for valleys narrower than the map resolves
    (``min_grid_spacing_resolutions``; never where the resolution is unknown)."""
    res = o.errors.map_resolution_m
    return res is not None and spacing_m < o.min_grid_spacing_resolutions * res


def _grid_starts(
    terrain: Terrain,
    camera: CameraModel,
    R: F64,
    uv: F64,
    normals: F64,
    p0: F64,
    C: F64,
    o: ProfileFitOptions,
    grid_points: int,
) -> tuple[list[F64], int, list[F64], bool]:
    """Start positions, best first: ``grid_points`` x ``grid_points`` positions by median
    |residual|, keeping only those at least 1.5 grid spacings from a better one (one start per
    valley); the number of positions scored; every scored position, best first (twin
    valleys closer than 1.5 spacings are one start, but the ambiguity check must see both);
    and whether every scored position sees a horizon nearer than the map resolves
    (`nearer_than_resolved`; False where the map's resolution is unknown). ``[p0]`` without a
    grid.
    """
    if grid_points == 1:
        return [p0], 0, [p0], False
    E = R_enu_from_body_radial(p0)[:2]  # east, north in body axes
    Ch = E @ C @ E.T
    Ch = 0.5 * (Ch + Ch.T)
    evals, evecs = np.linalg.eigh(Ch)
    if not evals[0] > 0.0:
        raise ValueError("prior_covariance_body_m2 must be positive definite horizontally")
    sub = _subsample(uv.shape[0], o.grid_sample_points)
    s = np.linspace(-o.grid_sigma, o.grid_sigma, grid_points)
    scored: list[tuple[float, F64]] = []
    all_near = o.errors.map_resolution_m is not None
    for a in s:
        for b in s:
            offset_en = evecs @ (np.sqrt(evals) * np.array([a, b]))
            q = on_ground(terrain, p0 + E.T @ offset_en, o.height_above_ground_m)
            if q is None:
                continue
            res = profile_residuals(terrain, camera, R, q, uv[sub], normals[sub], o.horizon)
            scored.append((median_abs_residual(res, o.missing_px), q))
            all_near = all_near and nearer_than_resolved(res, o.errors.map_resolution_m)
    if not scored:
        return [p0], 0, [p0], False
    scored.sort(key=lambda t: t[0])
    spacing = _grid_spacing_m(p0, C, o, grid_points)
    starts: list[F64] = []
    for _c, q in scored:
        if all(np.linalg.norm(q - k) > 1.5 * spacing for k in starts):
            starts.append(q)
    return starts, len(scored), [q for _c, q in scored], all_near


def _failed(
    p: F64,
    reason: str,
    *,
    res: ProfileResiduals | None = None,
    n_grid: int = 0,
    history: list[FitIteration] | None = None,
) -> ProfileFit:
    return ProfileFit(
        ok=False,
        reason=reason,
        p_body=p,
        start_p_body=p,
        residuals=res,
        covariance_horizontal_enu_m2=None,
        converged=False,
        iterations=tuple(history or ()),
        grid_evaluations=n_grid,
        rms_px=math.nan,
    )
