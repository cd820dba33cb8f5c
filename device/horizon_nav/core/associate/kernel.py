"""SoftPOSIT association weights ``W_ij = gamma exp(-mu (d_ij^2 - alpha))``, dense or truncated.

``d_ij`` is the pixel distance (px) between observed point i and projected model point j,
``gamma = 1 / (max(N, M) + 1)``, ``alpha = 9.21 sigma_px^2 + 1`` (px^2; 9.21 is the 99 %
chi-square quantile for 2 dof), ``mu`` the GNC control (px^-2).

Truncation: a pair with ``W_ij < rtol * gamma`` has ``d^2 > alpha + ln(1 / rtol) / mu``; a
KD-tree radius query (``scipy.spatial.cKDTree.sparse_distance_matrix``) returns only the pairs
inside that radius, so the cost follows the number of pairs that matter, not N x M.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np
from numpy.typing import NDArray

F64 = NDArray[np.float64]
I64 = NDArray[np.int64]
BoolArray = NDArray[np.bool_]

CHI2_2DOF_99 = 9.21
"""The paper's kernel-width factor: chi-square 2 dof, 99 %."""


def softposit_gamma(n_observed: int, n_model: int) -> float:
    """``gamma = 1 / (max(N, M) + 1)``: the weight scale and the initial slack value."""
    return 1.0 / (max(n_observed, n_model) + 1)


def softposit_alpha(pixel_sigma_px: float) -> float:
    """``alpha = 9.21 sigma_px^2 + 1`` (px^2)."""
    return CHI2_2DOF_99 * pixel_sigma_px**2 + 1.0


def kernel_radius_px(mu: float, alpha: float, rtol: float) -> float:
    """Pixel distance beyond which ``W_ij < rtol * gamma``: ``sqrt(alpha + ln(1/rtol) / mu)``."""
    return math.sqrt(alpha + math.log(1.0 / rtol) / mu)


@dataclass(frozen=True, eq=False)
class KernelPairs:
    """Pairs of the (truncated) kernel: observed ``rows`` (K,), model ``cols`` (K,), squared
    pixel distances ``d2_px2`` (K,) and weights ``values`` (K,); ``radius_px`` the truncation
    radius (inf: all pairs)."""

    rows: I64
    cols: I64
    d2_px2: F64
    values: F64
    radius_px: float


def kernel_truncated(
    uv_observed_px: F64,
    uv_model_px: F64,
    valid_model: BoolArray,
    *,
    mu: float,
    alpha: float,
    gamma: float,
    rtol: float,
) -> KernelPairs:
    """SoftPOSIT weights of the pairs within `kernel_radius_px` (KD-tree radius query).

    ``uv_observed_px`` (N, 2), ``uv_model_px`` (M, 2) projected model points, ``valid_model``
    (M,) model points that project (in front of the camera); invalid ones get no pairs.
    """
    from scipy.spatial import cKDTree

    radius = kernel_radius_px(mu, alpha, rtol)
    idx = np.flatnonzero(valid_model)
    if idx.size == 0 or uv_observed_px.shape[0] == 0:
        e = np.empty(0)
        return KernelPairs(e.astype(np.int64), e.astype(np.int64), e, e, radius)
    t_obs = cKDTree(uv_observed_px)
    t_mod = cKDTree(uv_model_px[idx])
    out = t_obs.sparse_distance_matrix(t_mod, radius, output_type="ndarray")
    rows = np.asarray(out["i"], dtype=np.int64)
    cols = idx[np.asarray(out["j"], dtype=np.int64)]
    d2 = np.asarray(out["v"], dtype=np.float64) ** 2
    order = np.lexsort((cols, rows))
    rows, cols, d2 = rows[order], cols[order], d2[order]
    values = gamma * np.exp(-mu * (d2 - alpha))
    return KernelPairs(rows, cols, d2, values, radius)


def kernel_dense(
    uv_observed_px: F64,
    uv_model_px: F64,
    valid_model: BoolArray,
    *,
    mu: float,
    alpha: float,
    gamma: float,
) -> tuple[F64, F64]:
    """All N x M SoftPOSIT weights (reference implementation).

    Returns ``(W, d2)``, both (N, M): weights (0 in the columns of invalid model points) and
    squared pixel distances (inf there).
    """
    diff = uv_observed_px[:, None, :] - np.where(valid_model[:, None], uv_model_px, 0.0)[None]
    d2 = np.einsum("nmk,nmk->nm", diff, diff)
    d2 = np.where(valid_model[None, :], d2, np.inf)
    W: F64 = gamma * np.exp(-mu * (d2 - alpha))
    return W, d2
