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


def huber_rho(r: F64, threshold: float) -> F64:
    """Huber loss of residuals ``r``: quadratic inside ``threshold``, linear outside."""
    aa = np.abs(r)
    out: F64 = np.where(aa <= threshold, 0.5 * aa**2, threshold * aa - 0.5 * threshold**2)
    return out


def irls_weights(r: F64, threshold: float) -> F64:
    """Iteratively-reweighted least-squares weights of the Huber loss."""
    aa = np.abs(r)
    out: F64 = np.where(aa <= threshold, 1.0, threshold / np.maximum(aa, 1e-300))
    return out


def huber_threshold_px(res: ProfileResiduals, floor_px: float, anneal: float) -> float:
    """The Huber threshold for the residuals at hand: ``anneal`` x their median |r|, never
    below ``floor_px`` (``huber_k`` sigma). Far from the solution every residual is large and
    a fixed threshold would turn the fit into a slow L1 crawl; the threshold shrinks to the
    noise-level one as the fit converges (graduated, like GNC)."""
    a = np.abs(res.r_px[res.ok])
    med = float(np.median(a)) if a.size else 0.0
    return max(floor_px, anneal * med)


def robust_cost(res: ProfileResiduals, threshold_px: float, missing_px: float) -> float:
    """Sum of Huber losses (px^2); a missing point costs as much as a ``missing_px`` residual."""
    n_missing = res.ok.size - res.n_ok
    missing = float(huber_rho(np.array([missing_px]), threshold_px)[0])
    return float(np.sum(huber_rho(res.r_px[res.ok], threshold_px))) + n_missing * missing


def median_abs_residual(res: ProfileResiduals, missing_px: float) -> float:
    """Median |normal residual| with missing points counted as ``missing_px`` (px)."""
    a = np.where(res.ok, np.abs(res.r_px), missing_px)
    return float(np.median(a))
