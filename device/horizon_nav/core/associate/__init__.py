"""Data association between observed horizon pixels and model horizon points, with the pose
(the source paper's "Data Association"; PAPER.md item 6).

* `associate_gnc`: graduated non-convexity with SoftPOSIT weights and Sinkhorn normalisation
  (slack row and column), a weighted PnP solve per control value ``mu``, and the paper's two
  acceptance checks (trust region, projection). See `gnc`.
* `associate_icp`: the iterative-closest-point baseline. See `icp`.
* `kernel`, `sinkhorn`: the SoftPOSIT weights (dense or KD-tree truncated) and the sparse /
  dense Sinkhorn normalisation, usable on their own.

Both solvers take a `CameraModel`, observed pixels (N, 2), body-frame model points (M, 3) and
a prior `Pose`, and return an `AssociationResult` with per-iteration `AssociationIteration`
diagnostics and the final `AssociationWeights`.
"""

from horizon_nav.core.associate.gnc import TrustRegion, associate_gnc
from horizon_nav.core.associate.icp import associate_icp
from horizon_nav.core.associate.kernel import (
    kernel_dense,
    kernel_radius_px,
    kernel_truncated,
    softposit_alpha,
    softposit_gamma,
)
from horizon_nav.core.associate.options import (
    GncOptions,
    IcpOptions,
    SinkhornOptions,
    SolverName,
    SolverOptions,
    TrustRegionOptions,
)
from horizon_nav.core.associate.result import (
    AssociationIteration,
    AssociationResult,
    AssociationWeights,
)
from horizon_nav.core.associate.sinkhorn import SinkhornResult, sinkhorn_dense, sinkhorn_sparse

__all__ = [
    "AssociationIteration",
    "AssociationResult",
    "AssociationWeights",
    "GncOptions",
    "IcpOptions",
    "SinkhornOptions",
    "SinkhornResult",
    "SolverName",
    "SolverOptions",
    "TrustRegion",
    "TrustRegionOptions",
    "associate_gnc",
    "associate_icp",
    "kernel_dense",
    "kernel_radius_px",
    "kernel_truncated",
    "sinkhorn_dense",
    "sinkhorn_sparse",
    "softposit_alpha",
    "softposit_gamma",
]
