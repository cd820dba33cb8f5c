"""Perspective-n-point solvers for horizon navigation (issue 3).

* `solve_tdlt`: translation-only DLT for a known attitude (the source paper's appendix), SVD or
  least-squares form, weighted, iteratively reweighted to the maximum-likelihood solution.
* `solve_epnp`, `solve_sqpnp` (`solve_pnp_opencv`): OpenCV's 6-DOF solvers, then by default the
  weighted Levenberg–Marquardt `refine_pose` (how weights enter 6-DOF solving).
* `evaluate_pose`: the acceptance gates and covariance every solver ends with.

All take a `CameraModel`, body points (N, 3) m, observed pixels (N, 2) and optional weights
(pixel information, (N,) or (N, 2, 2), px^-2) and return a `PnPResult`: failures are values with
a ``reason``; bad inputs raise ``ValueError``. See `covariance` for the covariance layout.
"""

from horizon_nav.core.pnp.covariance import CovarianceOptions
from horizon_nav.core.pnp.opencv_pnp import (
    OpenCvPnPOptions,
    solve_epnp,
    solve_pnp_opencv,
    solve_sqpnp,
)
from horizon_nav.core.pnp.pose import Pose, ordered_product, skew, so3_exp, so3_exp_batch
from horizon_nav.core.pnp.refine import RefineOptions, refine_pose
from horizon_nav.core.pnp.result import GateOptions, PnPResult, evaluate_pose
from horizon_nav.core.pnp.tdlt import TdltOptions, solve_tdlt

__all__ = [
    "CovarianceOptions",
    "GateOptions",
    "OpenCvPnPOptions",
    "PnPResult",
    "Pose",
    "RefineOptions",
    "TdltOptions",
    "evaluate_pose",
    "ordered_product",
    "refine_pose",
    "skew",
    "so3_exp",
    "so3_exp_batch",
    "solve_epnp",
    "solve_pnp_opencv",
    "solve_sqpnp",
    "solve_tdlt",
]
