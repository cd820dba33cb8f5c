"""A fix's integrity from its fit: the residual test, the protection level and the status.

**Residual test** (fault detection). ``T = sum_i 2 rho(z_i) / sigma_px^2`` over the predicted
points, ``z_i`` the residuals scaled by their variance (`profile_fit.cost.scaled_residuals`) and
``rho`` the fit's Huber loss (a few extraction outliers do not fail a fix; a wrong valley, whose
residuals are large over a whole stretch, does). Without a fault ``T`` is a sum of squared
normalised residuals whose DEM part is shared within postings (`core.dem.height_error
.residual_test_moments`): its mean and variance, less the fitted parameters, give a scaled
chi-square ``c chi2(nu)`` (Satterthwaite), and the threshold is its ``1 - false_alarm`` quantile.

**Protection level.** For each hypothesis ``h`` (the fit's kept minima), ``|d_h| + K_h
sqrt(lambda_max(C_h))`` with ``d_h`` its horizontal offset from the reported fix and ``K_h =
sqrt(-2 ln(risk / n))``: for a 2-D Gaussian ``P(|e| > K sqrt(lambda_max)) <= exp(-K^2 / 2)``,
and the integrity risk is split evenly over the ``n`` hypotheses. The HPL is the largest.

It bounds the error only as far as the covariance is honest: which is what the integrity
benchmark (`horizon-nav integrity`) measures, counting runs whose error exceeds their HPL.

**Prior test.** The fit searches the prior's region but its descents can walk out of it, and
a wrong valley far outside explains a horizon as well as the right one inside (the realistic
GLD100 set: fixes 1.3-2.6 km off, "ok" inside an HPL of 0.7-2 km). The fix's offset from the
prior against their summed horizontal covariances is a chi-square with 2 dof; beyond its
``1 - false_alarm`` quantile the fix is a fault ("not where the prior says").

**Attitude test.** The fit refines the attitude within its prior (the stars and the gyro
chain), and a wrong valley can be reached by turning the camera far beyond it: the simulated
device once fixed 190 m off with the camera turned 0.5 deg against a 49" prior. The turn's
``omega' C^-1 omega`` is a chi-square with 3 dof (conservative: the turn's own covariance is the
prior's less the fit's); beyond its ``1 - false_alarm`` quantile the fix is a fault (a star
mismatch, the camera moved between the images, or a valley the attitude rules out).

**Hidden-horizon test.** Where the fit allows for near ground hiding the horizon
(`profile_fit.occlusion`), the residual test and the covariance are those of the points left
once the hidden ones are set aside; a fix with more than ``MAX_OCCLUDED_FRACTION`` of its
horizon hidden is a near-horizon fault: the sliver left is matched by wrong places too.

**Near-horizon test.** A horizon nearer than a few times the map's effective resolution is
relief the map does not hold (a rise, a rim, boulders): the fit then learns next to nothing
and its bound says so (realistic GLD100, 300 m resolution, 150 runs: with the horizon's median
range under 600 m the error was 580-600 m, the prior's own spread, inside HPLs of about 21 km;
600-900 m, 180 m (5 runs); beyond 3 km, 32 m inside 286 m). Such a fix learned nothing: it is
a fault that says to face a farther horizon, below ``NEAR_HORIZON_RESOLUTIONS`` (2) x the
resolution, when the fit's error model knows it. Searching on once the first descents see a
near horizon matters: a wrong valley can sit behind a near slope that the right one does not
(Earth day captures failed their residual test when the search stopped there).
"""

from __future__ import annotations

import math
from dataclasses import dataclass, replace

import numpy as np
from numpy.typing import NDArray

from horizon_nav.core.bodies import Body
from horizon_nav.core.chi2 import chi2_isf
from horizon_nav.core.frames import R_enu_from_body_radial, body_to_geodetic
from horizon_nav.core.integrity.model import FaultKind, Hypothesis, Integrity, Status
from horizon_nav.core.profile_fit.error_model import (
    NEAR_HORIZON_RESOLUTIONS,
    horizon_range_m,
    nearer_than_resolved,
    residual_test,
)
from horizon_nav.core.profile_fit.fit import ProfileFit, attitude_mahalanobis2
from horizon_nav.core.profile_fit.occlusion import (
    MAX_OCCLUDED_FRACTION,
    mostly_hidden,
    occluded_fraction,
)
from horizon_nav.core.stars.solve import angle_between_rad

F64 = NDArray[np.float64]


@dataclass(frozen=True)
class IntegrityOptions:
    """``integrity_risk`` (1e-4 per fix): the probability the HPL may fail to bound the
    error; ``false_alarm`` (1e-3): the probability a correct fix fails the residual test."""

    integrity_risk: float = 1e-4
    false_alarm: float = 1e-3

    def __post_init__(self) -> None:
        for name in ("integrity_risk", "false_alarm"):
            v = getattr(self, name)
            if not 0.0 < v < 0.5:
                raise ValueError(f"{name} must be in (0, 0.5), got {v}")


def residual_test_of_fit(
    fit: ProfileFit, huber_k: float, pixel_sigma_px: float, n_params: int, false_alarm: float
) -> tuple[float, float, int]:
    """(statistic, threshold, effective dof) of the fit's residual test (module docstring)."""
    if fit.residuals is None:
        return math.inf, math.nan, 0
    return residual_test(fit.residuals, fit.point_errors, pixel_sigma_px, huber_k, n_params,
                         false_alarm)  # fmt: skip


def protection_level(
    hypotheses: tuple[Hypothesis, ...], p_fix_body: F64, integrity_risk: float
) -> float:
    """The HPL (m) over the hypotheses (module docstring); inf without any."""
    if not hypotheses:
        return math.inf
    k = math.sqrt(-2.0 * math.log(integrity_risk / len(hypotheses)))
    E = R_enu_from_body_radial(p_fix_body)[:2]
    out = 0.0
    for h in hypotheses:
        d = float(np.linalg.norm(E @ (h.p_body - p_fix_body)))
        lam = float(np.linalg.eigvalsh(np.asarray(h.covariance_enu_m2))[-1])
        out = max(out, d + k * math.sqrt(max(lam, 0.0)))
    return out


def prior_test(
    p_fix_body: F64,
    cov_fix_enu_m2: F64 | None,
    prior_body: F64,
    prior_covariance_body_m2: F64,
    false_alarm: float,
) -> str | None:
    """Why the fix cannot be where the prior allows (module docstring), or None."""
    E = R_enu_from_body_radial(p_fix_body)[:2]
    d = E @ (np.asarray(p_fix_body) - np.asarray(prior_body))
    S = E @ np.asarray(prior_covariance_body_m2) @ E.T
    if cov_fix_enu_m2 is not None:
        S = S + np.asarray(cov_fix_enu_m2)[:2, :2]
    try:
        m2 = float(d @ np.linalg.solve(0.5 * (S + S.T), d))
    except np.linalg.LinAlgError:
        return None
    limit = -2.0 * math.log(false_alarm)  # chi-square (2 dof) upper quantile
    if m2 <= limit:
        return None
    sigma = math.sqrt(max(float(np.linalg.eigvalsh(E @ prior_covariance_body_m2 @ E.T)[-1]), 0.0))
    return (f"the best match is {float(np.linalg.norm(d)):.0f} m from the prior position, "
            f"beyond what its {sigma:.0f} m (1 sigma) allows (test {m2:.1f} > {limit:.1f}): the "
            "horizon matched another place; check the prior position (or widen it, "
            "--prior-sigma-m) and press again, facing another way if it repeats")  # fmt: skip


def attitude_test(fit: ProfileFit, R_given: F64, information_rad2: F64, false_alarm: float
                  ) -> str | None:  # fmt: skip
    """Why the fit's attitude cannot be the one the attitude chain gave (module docstring),
    or None (also when the fit held the attitude)."""
    if fit.R_cam_from_body is None:
        return None
    m2 = attitude_mahalanobis2(fit.R_cam_from_body, R_given, information_rad2)
    limit = float(chi2_isf(false_alarm, 3))
    if m2 <= limit:
        return None
    turn = math.degrees(angle_between_rad(fit.R_cam_from_body, R_given)) * 3600.0
    return (f"the horizon fits only with the camera turned {turn:.0f}\" from the attitude the "
            f"stars and the gyro gave, beyond their uncertainty (test {m2:.1f} > {limit:.1f}): "
            "a star mismatch, the camera moved between the images, or a place the attitude "
            "rules out; hold the device still between the two images and retake both")  # fmt: skip


def near_horizon_test(fit: ProfileFit, map_resolution_m: float | None) -> str | None:
    """Why the horizon is too near for the map (module docstring), or None."""
    res = fit.residuals
    if map_resolution_m is None or res is None or not nearer_than_resolved(res, map_resolution_m):
        return None
    r = horizon_range_m(res)
    limit = NEAR_HORIZON_RESOLUTIONS * map_resolution_m
    return (f"the horizon in view is {r:.0f} m away (median), nearer than the map resolves "
            f"({NEAR_HORIZON_RESOLUTIONS:g} x its {map_resolution_m:.0f} m resolution = "
            f"{limit:.0f} m): relief the map does not hold shapes it, and a fix from it would "
            "be hundreds of metres off; face a horizon farther than that (a distant ridge or "
            "crater wall above the near ground) and press again")  # fmt: skip


def hidden_horizon_test(fit: ProfileFit) -> str | None:
    """Why too much of the horizon is hidden by near ground the map does not hold
    (`profile_fit.occlusion`), or None."""
    if fit.residuals is None or not mostly_hidden(fit.residuals):
        return None
    f = occluded_fraction(fit.residuals)
    return (f"ground near the camera that the map does not hold (a rise, a rim or rocks) hides "
            f"{100.0 * f:.0f} % of the horizon in view (at most "
            f"{100.0 * MAX_OCCLUDED_FRACTION:.0f} % may be hidden): what is left is too little "
            "to tell this place from others; face a direction where a distant ridge or "
            "crater wall stands clear above the near ground, or step onto higher ground, and "
            "press again")  # fmt: skip


def assess_fit(
    fit: ProfileFit,
    *,
    p_fix_body: F64,
    body: Body,
    huber_k: float,
    pixel_sigma_px: float,
    n_params: int,
    options: IntegrityOptions = IntegrityOptions(),
    prior: tuple[F64, F64] | None = None,
    map_resolution_m: float | None = None,
    attitude: tuple[F64, F64] | None = None,
) -> Integrity:
    """The `Integrity` of a fit whose reported position is ``p_fix_body``; ``prior`` (position,
    covariance, body frame) adds the prior test, ``map_resolution_m`` the near-horizon test,
    ``attitude`` (the given attitude, its prior's information in rad^-2) the attitude test."""
    T, threshold, dof = residual_test_of_fit(fit, huber_k, pixel_sigma_px, n_params,
                                             options.false_alarm)  # fmt: skip
    hyps = tuple(_hypothesis(h.p_body, h.cost, h.covariance_horizontal_enu_m2, body)
                 for h in fit.hypotheses)  # fmt: skip
    hpl = protection_level(hyps, p_fix_body, options.integrity_risk)
    status: Status = "ok"
    reason = None
    fault: FaultKind | None = None
    off_prior = None
    if prior is not None:
        off_prior = prior_test(p_fix_body, fit.covariance_horizontal_enu_m2, prior[0], prior[1],
                               options.false_alarm)  # fmt: skip
    too_near = near_horizon_test(fit, map_resolution_m) or hidden_horizon_test(fit)
    turned = None if attitude is None else attitude_test(fit, attitude[0], attitude[1],
                                                         options.false_alarm)  # fmt: skip
    if not threshold >= T:
        status, fault, reason = "fault", "residual", _fault_reason(T, threshold)
    elif turned is not None:
        status, fault, reason = "fault", "attitude", turned
    elif too_near is not None:
        status, fault, reason = "fault", "near_horizon", too_near
    elif off_prior is not None:
        status, fault, reason = "fault", "outside_prior", off_prior
    elif len(hyps) > 1:
        status = "ambiguous"
        E = R_enu_from_body_radial(p_fix_body)[:2]
        far = max(float(np.linalg.norm(E @ (h.p_body - p_fix_body))) for h in hyps[1:])
        reason = (f"the horizon matches the map in {len(hyps)} places up to {far:.0f} m apart; "
                  "press again facing another direction to tell them apart")  # fmt: skip
    return Integrity(status=status, hpl_m=hpl, integrity_risk=options.integrity_risk,
                     test_statistic=T, threshold=threshold, hypotheses=hyps, reason=reason,
                     dof=dof, fault=fault,
                     hidden_fraction=0.0 if fit.residuals is None
                     else occluded_fraction(fit.residuals))  # fmt: skip


def solve_fault(integrity: Integrity, solve_reason: str) -> Integrity:
    """``integrity`` as a residual fault: the fit passed its residual test, Huber-clipped so
    that a few wild points cannot fail it, but the solve on the fitted pairs failed its RMS
    gate (``solve_reason``): a large part of the horizon lies far from the map's. What the
    user can do is what a failed residual test asks for."""
    reason = (f"the horizon does not match the map at the best position ({solve_reason}): "
              f"{_CAUSES_AND_REMEDIES}")  # fmt: skip
    return replace(integrity, status="fault", fault="residual", reason=reason)


_CAUSES_AND_REMEDIES = (
    "the attitude may be wrong (a star mismatch, the camera moved between the images), the "
    "position may be outside the prior, or ground near the camera that the map does not hold "
    "(a rise, a rim or rocks within a few hundred metres) hides the mapped horizon; face a "
    "more distant horizon and press again, retake both images, or widen the prior"
)


def _fault_reason(T: float, threshold: float) -> str:
    """What a failed residual test may mean, and what to do about each cause."""
    return (f"the horizon does not match the map at the best position (residual test {T:.0f} > "
            f"{threshold:.0f}): {_CAUSES_AND_REMEDIES}")  # fmt: skip


def _hypothesis(p: F64, cost: float, cov: F64, body: Body) -> Hypothesis:
    lat, lon, _h = body_to_geodetic(p, body)
    return Hypothesis(p_body=p, lat_deg=math.degrees(float(lat)), lon_deg=math.degrees(float(lon)),
                      cost=cost, covariance_enu_m2=cov)  # fmt: skip
