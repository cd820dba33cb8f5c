"""Robust cost of the normal residuals (Huber).

Near horizons change abruptly with the viewpoint (a closer ridge takes over), so a few
residuals can be tens of pixels while the rest agree: Huber keeps them from steering the
step. Pixels with no predicted horizon cost as much as a residual of ``missing_px``, so that
positions where fewer points are predicted are not favoured.
"""

from __future__ import annotations

import numpy as np
from numpy.typing import NDArray

from horizon_nav.core.profile_fit.residuals import ProfileResiduals

F64 = NDArray[np.float64]


def huber_rho(r: F64, threshold: float, occluding: bool = False) -> F64:
    """Huber loss of residuals ``r``: quadratic inside ``threshold``, linear outside;
    ``occluding``: constant below ``-threshold`` (near ground may hide the horizon there,
    `occlusion`)."""
    aa = np.abs(r)
    out: F64 = np.where(aa <= threshold, 0.5 * aa**2, threshold * aa - 0.5 * threshold**2)
    if occluding:
        out = np.where(r < -threshold, 0.5 * threshold**2, out)
    return out


def irls_weights(r: F64, threshold: float, occluding: bool = False) -> F64:
    """Iteratively-reweighted least-squares weights of `huber_rho`."""
    aa = np.abs(r)
    out: F64 = np.where(aa <= threshold, 1.0, threshold / np.maximum(aa, 1e-300))
    if occluding:
        out = np.where(r < -threshold, 0.0, out)
    return out


def huber_threshold_px(res: ProfileResiduals, floor_px: float, anneal: float) -> float:
    """The Huber threshold for the residuals at hand: ``anneal`` x their median |r|, never
    below ``floor_px`` (``huber_k`` sigma). Far from the solution every residual is large and
    a fixed threshold would turn the fit into a slow L1 crawl; the threshold shrinks to the
    noise-level one as the fit converges (graduated, like GNC)."""
    a = np.abs(scaled_residuals(res)[res.ok])
    med = float(np.median(a)) if a.size else 0.0
    return max(floor_px, anneal * med)


def robust_cost(res: ProfileResiduals, threshold_px: float, missing_px: float) -> float:
    """Sum of Huber losses (px^2) of the `scaled_residuals` (each point's variance counted when
    the residuals carry a ``point_weight``: the DEM's error, `error_model`); a missing point
    costs as much as a ``missing_px`` residual."""
    n_missing = res.ok.size - res.n_ok
    missing = float(huber_rho(np.array([missing_px]), threshold_px)[0])
    rho = huber_rho(scaled_residuals(res)[res.ok], threshold_px, res.occlusion)
    return float(np.sum(rho)) + n_missing * missing


def scaled_residuals(res: ProfileResiduals) -> F64:
    """Residuals in pixel-noise units times sigma_px: ``r_i sqrt(omega_i)`` (``r`` itself
    without point weights), so that one Huber threshold serves points of any variance."""
    if res.point_weight is None:
        return res.r_px
    out: F64 = res.r_px * np.sqrt(res.point_weight)
    return out


def point_irls_weights(res: ProfileResiduals, threshold_px: float) -> F64:
    """(N,) IRLS weights of the scaled Huber cost, including the point weights (0 where no
    prediction)."""
    z = scaled_residuals(res)
    w = irls_weights(z, threshold_px, res.occlusion)
    if res.point_weight is not None:
        w = w * res.point_weight
    out: F64 = np.where(res.ok, w, 0.0)
    return out


def median_abs_residual(res: ProfileResiduals, missing_px: float) -> float:
    """Median |normal residual| with missing points counted as ``missing_px`` (px)."""
    a = np.where(res.ok, np.abs(res.r_px), missing_px)
    return float(np.median(a))


def residual_statistic(
    res: ProfileResiduals, huber_k: float, pixel_sigma_px: float, omega: F64 | None = None
) -> float:
    """``sum 2 rho(z_i) / sigma_px^2`` over the predicted points: the sum of squared
    normalised residuals, Huber-clipped at ``huber_k`` sigma (the residual test's statistic).
    ``omega`` (N,): each point's pixel variance over its full variance (default: the
    residuals' own point weights, or none)."""
    z = scaled_residuals(res) if omega is None else res.r_px * np.sqrt(omega)
    z = z[res.ok]
    return float(np.sum(2.0 * huber_rho(z, huber_k * pixel_sigma_px))) / pixel_sigma_px**2
