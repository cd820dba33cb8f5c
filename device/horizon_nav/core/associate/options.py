"""Frozen options of the data-association solvers (`associate_icp`, `associate_gnc`)."""

from __future__ import annotations

import math
from dataclasses import dataclass, field
from typing import Literal

from horizon_nav.core.pnp import GateOptions, OpenCvPnPOptions, RefineOptions, TdltOptions

SolverName = Literal["tdlt", "epnp", "sqpnp"]
"""Pose solver used inside the association loop: TDLT (attitude held) or 6-DOF EPnP / SQPnP."""

RELAXED_GATES = GateOptions(max_rms_px=math.inf)
"""Gates of the solves inside the loop: no RMS gate. The loop's correspondences are soft (GNC)
or tentative (ICP), so their unweighted RMS says nothing about the pose; every point must still
be in front of the camera."""


def _positive(name: str, value: float) -> None:
    if not (value > 0.0 and math.isfinite(value)):
        raise ValueError(f"{name} must be a positive finite number, got {value}")


@dataclass(frozen=True)
class SolverOptions:
    """How a (weighted) pose solve inside the association loop is run.

    ``tdlt`` (default `TdltOptions` with `RELAXED_GATES`): options of `solve_tdlt`.
    ``opencv`` (default no refinement, `RELAXED_GATES`): options of the EPnP / SQPnP
    initialisation, run on the strongest pair of each observed point (see
    ``init_min_weight``). ``refine`` (default `RefineOptions` with `RELAXED_GATES`): the
    weighted Levenberg–Marquardt `refine_pose` that follows, on every pair with its weight; it
    starts from whichever of the OpenCV pose and the current pose has the lower weighted
    projective distance (OpenCV on a wrong hard assignment can be far off; the current pose is
    always a valid start). ``init_min_weight`` (default 0.1): an observed point takes part in
    the OpenCV initialisation when its strongest pair has at least this weight (association
    probability for GNC, 1 for ICP); with fewer than the solver's minimum, the refinement starts
    from the current pose alone.
    """

    tdlt: TdltOptions = field(default_factory=lambda: TdltOptions(gates=RELAXED_GATES))
    opencv: OpenCvPnPOptions = field(
        default_factory=lambda: OpenCvPnPOptions(refine=False, gates=RELAXED_GATES)
    )
    refine: RefineOptions = field(default_factory=lambda: RefineOptions(gates=RELAXED_GATES))
    init_min_weight: float = 0.1

    def __post_init__(self) -> None:
        if not 0.0 <= self.init_min_weight <= 1.0:
            raise ValueError(f"init_min_weight must be in [0, 1], got {self.init_min_weight}")


@dataclass(frozen=True)
class IcpOptions:
    """Options of `associate_icp`.

    ``max_iterations`` (default 30): association + solve rounds. ``max_distance_px`` (default
    inf, no gate): an observed point whose nearest projected model point is farther than this
    is left out of the solve. ``pixel_sigma_px`` (default 1.0 px): standard deviation of the
    observed pixels; the solve weights are ``1 / pixel_sigma_px**2`` (px^-2).
    ``step_tol_m`` (default 1e-3 m) and ``step_tol_rad`` (default 1e-7 rad): converged when a
    round moves the camera centre and turns the attitude by less than both, or when the
    association did not change. ``solver``: `SolverOptions`.
    """

    max_iterations: int = 30
    max_distance_px: float = math.inf
    pixel_sigma_px: float = 1.0
    step_tol_m: float = 1e-3
    step_tol_rad: float = 1e-7
    solver: SolverOptions = field(default_factory=SolverOptions)

    def __post_init__(self) -> None:
        if self.max_iterations < 1:
            raise ValueError(f"max_iterations must be >= 1, got {self.max_iterations}")
        if not self.max_distance_px > 0.0:
            raise ValueError(
                f"max_distance_px must be > 0 (inf disables), got {self.max_distance_px}"
            )
        for name in ("pixel_sigma_px", "step_tol_m", "step_tol_rad"):
            _positive(name, getattr(self, name))


@dataclass(frozen=True)
class SinkhornOptions:
    """Sinkhorn normalisation of the SoftPOSIT weights (slack row and column start at gamma).

    One sweep normalises every non-slack row (over its M model columns and the slack column),
    then every non-slack column (over its N observed rows and the slack row); the slack row and
    column themselves are never normalised. ``tol`` (default 1e-6): stop when the Frobenius
    norm of the change of the augmented (N+1) x (M+1) matrix over a sweep is at most this
    (entries are probabilities in [0, 1]). ``max_iterations`` (default 200 sweeps): the
    diagnostics record whether ``tol`` was reached.
    """

    tol: float = 1e-6
    max_iterations: int = 200

    def __post_init__(self) -> None:
        _positive("tol", self.tol)
        if self.max_iterations < 1:
            raise ValueError(f"max_iterations must be >= 1, got {self.max_iterations}")


@dataclass(frozen=True)
class TrustRegionOptions:
    """The trust-region acceptance check of `associate_gnc`.

    The step from the reference pose to the candidate, ``[omega, dp]`` (``omega`` (3,) rad:
    the small rotation ``R_new R_ref^T`` in camera axes; ``dp`` (3,) m: the camera-centre
    displacement in the reference camera's axes), has its squared Mahalanobis distance under
    the prior covariance compared with the chi-square quantile ``probability`` for ``dof``
    degrees of freedom. ``dof`` (default None): the dimension of the step that is checked (3
    for TDLT or a 3x3 covariance, else 6); setting it overrides only the threshold.
    ``probability`` (default 0.9973, 3 sigma). ``reference`` (default ``"previous"``, the
    paper's): the pose before the step; ``"prior"`` measures the whole way from the prior pose
    (bounds the accumulated drift too).
    """

    probability: float = 0.9973
    dof: int | None = None
    reference: Literal["previous", "prior"] = "previous"

    def __post_init__(self) -> None:
        if not 0.0 < self.probability < 1.0:
            raise ValueError(f"probability must be in (0, 1), got {self.probability}")
        if self.dof is not None and self.dof < 1:
            raise ValueError(f"dof must be >= 1 or None, got {self.dof}")
        if self.reference not in ("previous", "prior"):
            raise ValueError(f"reference must be 'previous' or 'prior', got {self.reference!r}")


@dataclass(frozen=True)
class GncOptions:
    """Options of `associate_gnc` (graduated non-convexity with SoftPOSIT weights).

    Control schedule: ``mu_initial`` (default 1e-3 px^-2; the paper: 1e-3 or 1e-4, not 0, which
    would pull every model point to the image centre), then ``mu <- mu * mu_factor +
    mu_increment`` while ``mu < mu_final`` (paper's Algorithm 1). The paper writes
    ``mu <- mu + delta_mu`` without a value; its SoftPOSIT source grows its control parameter
    geometrically. Defaults ``mu_factor`` 1.05 (SoftPOSIT's) and ``mu_increment`` 0: 128
    iterations from 1e-3 until ``mu`` passes ``mu_final`` 0.5, where the paper stops (1.5, 16
    iterations, failed most synthetic seeds by hundreds of metres).
    ``mu_factor=1`` with ``mu_increment > 0`` is the additive schedule.

    Kernel: ``kernel`` (default ``"truncated"``): pairs whose weight
    ``gamma exp(-mu (d^2 - alpha))`` is below ``kernel_rtol`` x gamma (default 1e-12) are dropped
    before Sinkhorn: a KD-tree radius query with ``radius^2 = alpha + ln(1 / kernel_rtol) /
    mu``. Every non-slack row and column holds a slack entry of at least about gamma, so the
    dropped pairs change the normalised matrix by a relative amount of order ``kernel_rtol``.
    ``"dense"`` computes all N x M pairs (reference; same answer to that tolerance).
    ``min_pair_weight`` (default 1e-6): pairs whose association probability after Sinkhorn is
    below this are left out of the pose solve (their share of the cost is negligible).

    ``projection_rtol`` (default 0): the projection check accepts a candidate when its weighted
    projective distance is at most ``(1 + projection_rtol)`` times the current pose's.
    ``residual`` (default ``"point"``, the paper's): the solve and the projection check weigh
    the full pixel distance of each pair; ``"normal"`` only its component across the observed
    horizon curve (point-to-curve; see `_common.weighted_solve`).
    ``sinkhorn``, ``trust_region``, ``solver``: `SinkhornOptions`, `TrustRegionOptions`,
    `SolverOptions`.
    """

    mu_initial: float = 1e-3
    mu_factor: float = 1.05
    mu_increment: float = 0.0
    mu_final: float = 0.5
    kernel: Literal["truncated", "dense"] = "truncated"
    kernel_rtol: float = 1e-12
    min_pair_weight: float = 1e-6
    projection_rtol: float = 0.0
    residual: Literal["point", "normal"] = "point"
    sinkhorn: SinkhornOptions = field(default_factory=SinkhornOptions)
    trust_region: TrustRegionOptions = field(default_factory=TrustRegionOptions)
    solver: SolverOptions = field(default_factory=SolverOptions)

    def __post_init__(self) -> None:
        for name in ("mu_initial", "mu_final"):
            _positive(name, getattr(self, name))
        if not (self.mu_factor >= 1.0 and math.isfinite(self.mu_factor)):
            raise ValueError(f"mu_factor must be finite and >= 1, got {self.mu_factor}")
        if not (self.mu_increment >= 0.0 and math.isfinite(self.mu_increment)):
            raise ValueError(f"mu_increment must be finite and >= 0, got {self.mu_increment}")
        if self.mu_factor == 1.0 and self.mu_increment == 0.0:
            raise ValueError("mu never grows: set mu_factor > 1 or mu_increment > 0")
        if self.kernel not in ("truncated", "dense"):
            raise ValueError(f"kernel must be 'truncated' or 'dense', got {self.kernel!r}")
        if not 0.0 < self.kernel_rtol < 1.0:
            raise ValueError(f"kernel_rtol must be in (0, 1), got {self.kernel_rtol}")
        if not 0.0 <= self.min_pair_weight < 1.0:
            raise ValueError(f"min_pair_weight must be in [0, 1), got {self.min_pair_weight}")
        if self.residual not in ("point", "normal"):
            raise ValueError(f"residual must be 'point' or 'normal', got {self.residual!r}")
        if not (self.projection_rtol >= 0.0 and math.isfinite(self.projection_rtol)):
            raise ValueError(f"projection_rtol must be finite and >= 0, got {self.projection_rtol}")

    def mu_schedule(self) -> tuple[float, ...]:
        """The control values (px^-2) the iterations run at, in order."""
        out: list[float] = []
        mu = self.mu_initial
        while mu < self.mu_final:
            out.append(mu)
            mu = mu * self.mu_factor + self.mu_increment
        return tuple(out)
