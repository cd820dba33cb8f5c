"""Results of the data-association solvers: per-iteration diagnostics, weights, outcome."""

from __future__ import annotations

from dataclasses import dataclass
from typing import Any, Literal

import numpy as np
from numpy.typing import NDArray

from horizon_nav.core.pnp import PnPResult, Pose

F64 = NDArray[np.float64]
I64 = NDArray[np.int64]

RejectedBy = Literal["solver", "trust_region", "projection"]


@dataclass(frozen=True, eq=False)
class AssociationWeights:
    """Sparse N x M association matrix: ``values[k]`` belongs to (observed ``rows[k]``, model
    ``cols[k]``). GNC: the Sinkhorn association probabilities of the last iteration (pairs
    whose kernel weight was truncated are absent), with ``slack_rows`` (N,) (probability that
    observed point i matches no model point) and ``slack_cols`` (M,). ICP: the hard
    nearest-neighbour pairs of the last round, value 1, slacks 1 for unmatched points."""

    shape: tuple[int, int]
    rows: I64
    cols: I64
    values: F64
    slack_rows: F64
    slack_cols: F64

    def to_scipy(self) -> Any:
        """The N x M matrix as a ``scipy.sparse.csr_matrix``."""
        from scipy import sparse

        return sparse.csr_matrix((self.values, (self.rows, self.cols)), shape=self.shape)

    def to_dense(self) -> F64:
        """(N, M) dense array."""
        out = np.zeros(self.shape)
        np.add.at(out, (self.rows, self.cols), self.values)
        return out

    def best_match(self) -> I64:
        """(N,) the model index with the largest weight per observed point (-1: none, or the
        slack is larger)."""
        n = self.shape[0]
        best = np.full(n, -1, dtype=np.int64)
        if self.values.size == 0:
            return best
        order = np.lexsort((self.values, self.rows))  # by row, then ascending value
        last = np.r_[self.rows[order][1:] != self.rows[order][:-1], True]
        r, c, v = self.rows[order][last], self.cols[order][last], self.values[order][last]
        keep = v > self.slack_rows[r]
        best[r[keep]] = c[keep]
        return best


@dataclass(frozen=True, eq=False)
class AssociationIteration:
    """Diagnostics of one association iteration.

    ``index``: 0-based. ``mu``: GNC control (px^-2; NaN for ICP). ``kernel_radius_px``: the
    truncation radius (inf for the dense kernel and ICP). ``n_pairs``: pairs that entered the
    solve. ``n_effective``: effective correspondences, the association mass outside the slack
    (sum of the pair probabilities; ICP: the matched pairs). ``sinkhorn_iterations``,
    ``sinkhorn_change``: sweeps run and the Frobenius norm of the last sweep's change
    (0 and NaN for ICP); ``sinkhorn_converged``. ``accepted``: the step was taken;
    ``rejected_by`` / ``rejection``: which check refused it and why (None when accepted).
    ``mahalanobis_sq``: squared Mahalanobis distance of the step under the prior covariance,
    ``chi2_threshold`` its limit (NaN when not evaluated, e.g. ICP or a solver failure).
    ``weighted_distance_before_px2`` / ``_after_px2``: weighted projective distance
    ``sum_ij A_ij d_ij^2 / sum_ij A_ij`` (px^2) with this iteration's weights at the current
    pose and at the candidate (NaN without a candidate). ``step_rotation_rad``,
    ``step_translation_m``: size of the candidate's step (rotation angle, camera-centre
    displacement). ``solver_method``: the `PnPResult.method` of the solve.
    ``pose``: the pose after this iteration (unchanged when the step was rejected).
    """

    index: int
    mu: float
    kernel_radius_px: float
    n_pairs: int
    n_effective: float
    sinkhorn_iterations: int
    sinkhorn_change: float
    sinkhorn_converged: bool
    accepted: bool
    rejected_by: RejectedBy | None
    rejection: str | None
    mahalanobis_sq: float
    chi2_threshold: float
    weighted_distance_before_px2: float
    weighted_distance_after_px2: float
    step_rotation_rad: float
    step_translation_m: float
    solver_method: str
    pose: Pose


@dataclass(frozen=True, eq=False)
class AssociationResult:
    """Outcome of `associate_icp` / `associate_gnc`.

    ``ok``: a pose was found (GNC: at least one step accepted and the final solve passed its
    gates; ICP: every round solved). Then ``pose`` is set and ``reason`` is None; otherwise
    ``pose`` is None and ``reason`` says why (``"too few observed points: ..."``,
    ``"all model points behind the camera at the prior pose"``, ``"no step accepted ..."``,
    ``"solver failed at round k: ..."``). ``solve``: the `PnPResult` behind ``pose`` (the
    last accepted solve; its covariance uses the association-weighted pixel information); None
    when nothing was solved. ``method``: ``"gnc-tdlt"``, ``"icp-sqpnp"``, ...
    ``iterations``: per-iteration `AssociationIteration`. ``weights``: the final association
    (`AssociationWeights`), None when the loop never ran. ``converged``: ICP reached its step
    tolerance (GNC: True when the schedule ran to the end).
    """

    ok: bool
    reason: str | None
    method: str
    pose: Pose | None
    solve: PnPResult | None
    iterations: tuple[AssociationIteration, ...]
    weights: AssociationWeights | None
    converged: bool

    @classmethod
    def failure(
        cls,
        *,
        method: str,
        reason: str,
        solve: PnPResult | None = None,
        iterations: tuple[AssociationIteration, ...] = (),
        weights: AssociationWeights | None = None,
    ) -> AssociationResult:
        """A failed result."""
        return cls(
            ok=False,
            reason=reason,
            method=method,
            pose=None,
            solve=solve,
            iterations=iterations,
            weights=weights,
            converged=False,
        )

    @property
    def n_accepted(self) -> int:
        """Number of accepted steps."""
        return sum(1 for it in self.iterations if it.accepted)
