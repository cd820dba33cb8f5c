"""Sinkhorn normalisation of SoftPOSIT weights with a slack row and column (sparse and dense).

The N x M weights are augmented by a slack column (one entry per observed point) and a slack
row (one per model point), all initialised to ``gamma``. A sweep divides every non-slack row
(its M entries and its slack-column entry) by its sum, then every non-slack column (its N
entries and its slack-row entry) by its sum; the slack row and column are never normalised,
so they absorb the points that match nothing. Sweeps repeat until the Frobenius norm of the
change of the augmented matrix is at most `SinkhornOptions.tol`. After the last sweep the
non-slack columns sum to 1 exactly and the non-slack rows to within about the tolerance (both
including their slack entry).

The sparse form keeps only the kernel's pairs: per sweep, two ``np.bincount`` over the pairs.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np
from numpy.typing import NDArray

from horizon_nav.core.associate.options import SinkhornOptions

F64 = NDArray[np.float64]
I64 = NDArray[np.int64]


@dataclass(frozen=True, eq=False)
class SinkhornResult:
    """``values``: the normalised pair entries (same layout as the input: (K,) sparse or (N, M)
    dense); ``slack_rows`` (N,): each observed point's slack-column entry (probability of no
    match); ``slack_cols`` (M,): each model point's slack-row entry. ``iterations``: sweeps run;
    ``change``: Frobenius norm of the last sweep's change; ``converged``: it reached ``tol``."""

    values: F64
    slack_rows: F64
    slack_cols: F64
    iterations: int
    change: float
    converged: bool


def sinkhorn_sparse(
    rows: I64,
    cols: I64,
    values: F64,
    shape: tuple[int, int],
    *,
    gamma: float,
    options: SinkhornOptions | None = None,
) -> SinkhornResult:
    """Sinkhorn on K pairs (``rows``, ``cols``, ``values`` (K,)) of an N x M matrix."""
    opts = SinkhornOptions() if options is None else options
    n, m = shape
    a = np.array(values, dtype=np.float64)
    s_row = np.full(n, gamma)  # slack column entry of each observed row
    s_col = np.full(m, gamma)  # slack row entry of each model column
    change = math.inf
    it = 0
    while it < opts.max_iterations:
        it += 1
        a_old, sr_old, sc_old = a, s_row, s_col
        row_sum = np.bincount(rows, weights=a, minlength=n) + s_row
        a = a / row_sum[rows]
        s_row = s_row / row_sum
        col_sum = np.bincount(cols, weights=a, minlength=m) + s_col
        a = a / col_sum[cols]
        s_col = s_col / col_sum
        change = math.sqrt(
            float(np.sum((a - a_old) ** 2))
            + float(np.sum((s_row - sr_old) ** 2))
            + float(np.sum((s_col - sc_old) ** 2))
        )
        if change <= opts.tol:
            break
    return SinkhornResult(a, s_row, s_col, it, change, change <= opts.tol)


def sinkhorn_dense(
    W: F64, *, gamma: float, options: SinkhornOptions | None = None
) -> SinkhornResult:
    """Sinkhorn on a dense (N, M) weight matrix (reference implementation)."""
    opts = SinkhornOptions() if options is None else options
    n, m = W.shape
    A = np.full((n + 1, m + 1), gamma)
    A[:n, :m] = W
    change = math.inf
    it = 0
    while it < opts.max_iterations:
        it += 1
        old = A.copy()
        A[:n, :] /= A[:n, :].sum(axis=1, keepdims=True)
        A[:, :m] /= A[:, :m].sum(axis=0, keepdims=True)
        change = float(np.linalg.norm(A - old))
        if change <= opts.tol:
            break
    return SinkhornResult(
        A[:n, :m].copy(), A[:n, m].copy(), A[n, :m].copy(), it, change, change <= opts.tol
    )
