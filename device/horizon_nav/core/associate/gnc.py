"""Data association by graduated non-convexity (GNC) with SoftPOSIT weights (the paper's
"Data Association" and Algorithm 1).

Per iteration, at control ``mu`` (px^-2):

1. project the model points with the current pose;
2. SoftPOSIT weights ``W_ij = gamma exp(-mu (d_ij^2 - alpha))`` (`kernel`; truncated by a
   KD-tree radius query by default), Sinkhorn-normalised with a slack row and column into the
   association probabilities ``A_ij`` (`sinkhorn`);
3. a weighted pose solve on every pair with ``A_ij >= min_pair_weight``: pair (i, j) is model
   point j observed at pixel i with pixel information ``A_ij / sigma_px^2`` (px^-2). TDLT
   (attitude held) minimises ``sum_ij A_ij |proj(m_j) - p_i|^2 / sigma^2`` directly (its
   reweighting converges to that weighted maximum-likelihood solution); EPnP / SQPnP take no
   weights, so they initialise on the strongest pair of each observed point and the weighted
   LM `refine_pose` minimises the same cost (see `SolverOptions`);
4. two acceptance checks: the trust region (squared Mahalanobis distance of the step under the
   prior covariance <= chi-square quantile, `TrustRegionOptions`) and the projection check
   (the weighted projective distance ``sum A_ij d_ij^2 / sum A_ij`` with this iteration's
   ``A`` fixed must not increase at the candidate, up to ``projection_rtol``). A rejected step
   keeps the pose; ``mu`` advances either way (`GncOptions.mu_schedule`).
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np
from numpy.typing import ArrayLike, NDArray

from horizon_nav.core.associate import _common
from horizon_nav.core.associate.kernel import (
    kernel_dense,
    kernel_truncated,
    softposit_alpha,
    softposit_gamma,
)
from horizon_nav.core.associate.options import GncOptions, SolverName, TrustRegionOptions
from horizon_nav.core.associate.result import (
    AssociationIteration,
    AssociationResult,
    AssociationWeights,
    RejectedBy,
)
from horizon_nav.core.associate.sinkhorn import SinkhornResult, sinkhorn_dense, sinkhorn_sparse
from horizon_nav.core.camera import CameraModel
from horizon_nav.core.pnp import PnPResult, Pose

F64 = NDArray[np.float64]
I64 = NDArray[np.int64]


@dataclass(frozen=True, eq=False)
class TrustRegion:
    """Prepared trust-region check: ``components`` of the 6-vector step ``[omega, dp]`` that
    are checked, the inverse covariance over them and the chi-square threshold."""

    components: slice
    information: F64
    chi2_threshold: float

    @classmethod
    def build(
        cls, prior_covariance: ArrayLike, *, solver: SolverName, options: TrustRegionOptions
    ) -> TrustRegion:
        """From a (6, 6) ``[omega (rad), dp (m)]`` or (3, 3) translation (m^2) covariance.

        TDLT, or a 3x3 covariance, checks the translation only (the 3x3 translation block of a
        6x6 covariance: the marginal). ``ValueError`` unless symmetric positive definite.
        """
        from scipy.special import gammaincinv

        C = np.array(prior_covariance, dtype=np.float64)
        if C.shape not in ((3, 3), (6, 6)):
            raise ValueError(
                "prior_covariance must be (6, 6) over [rotation (rad, camera axes), camera "
                f"displacement (m, camera axes)] or (3, 3) translation (m^2), got {C.shape}"
            )
        if not np.all(np.isfinite(C)) or not np.allclose(C, C.T, rtol=1e-9, atol=0.0):
            raise ValueError("prior_covariance must be finite and symmetric")
        if solver == "tdlt" or C.shape == (3, 3):
            block = C[3:, 3:] if C.shape == (6, 6) else C
            components = slice(3, 6)
        else:
            block = C
            components = slice(0, 6)
        block = 0.5 * (block + block.T)
        if not np.linalg.eigvalsh(block)[0] > 0.0:
            raise ValueError("prior_covariance must be positive definite")
        dof = block.shape[0] if options.dof is None else options.dof
        threshold = 2.0 * float(gammaincinv(0.5 * dof, options.probability))
        info: F64 = np.asarray(np.linalg.inv(block), dtype=np.float64)
        return cls(components, info, threshold)

    def distance_sq(self, step: F64) -> float:
        """Squared Mahalanobis distance of a step ``[omega, dp]`` (6,)."""
        s = step[self.components]
        return float(s @ self.information @ s)


def associate_gnc(
    camera: CameraModel,
    uv_px: ArrayLike,
    model_points_body_m: ArrayLike,
    *,
    prior: Pose,
    prior_covariance: ArrayLike,
    pixel_sigma_px: float,
    R_cam_from_body: ArrayLike | None = None,
    solver: SolverName = "tdlt",
    options: GncOptions | None = None,
) -> AssociationResult:
    """Associate observed horizon pixels with model horizon points and solve the pose by GNC.

    ``uv_px`` (N, 2) observed pixels (as imaged); ``model_points_body_m`` (M, 3) body-frame
    model points (e.g. the predicted horizon; N and M need not match, the samplings need not
    correspond). ``prior``: the starting pose; ``R_cam_from_body`` (3, 3), when given, replaces
    its attitude (the attitude TDLT holds). ``prior_covariance``: (6, 6) over ``[omega (rad),
    dp (m)]`` (rotation small angle and camera displacement, both in camera axes) or (3, 3)
    camera displacement (m^2; for TDLT the translation block is used, see `TrustRegion`).
    ``pixel_sigma_px``: observed pixel standard deviation (sets ``alpha`` and the solve
    weights). ``solver``: ``"tdlt"``, ``"epnp"`` or ``"sqpnp"``. ``options``: `GncOptions`.

    Returns an `AssociationResult` (method ``"gnc-<solver>"``); bad point inputs (non-finite,
    too few, no model point in front of the camera) are a failed result with a reason;
    malformed arguments (shapes, covariance, options) raise ``ValueError``.
    """
    opts = GncOptions() if options is None else options
    solver = _common.check_solver(solver)
    method = f"gnc-{solver}"
    if not (pixel_sigma_px > 0.0 and math.isfinite(pixel_sigma_px)):
        raise ValueError(f"pixel_sigma_px must be a positive finite number, got {pixel_sigma_px}")
    uv, X = _common.as_arrays(uv_px, model_points_body_m)
    trust = TrustRegion.build(prior_covariance, solver=solver, options=opts.trust_region)
    problem = _common.input_problem(uv, X, solver)
    if problem is not None:
        return AssociationResult.failure(method=method, reason=problem)
    pose0 = _common.start_pose(prior, R_cam_from_body)
    _, valid0 = _common.project_model(camera, pose0, X)
    if not valid0.any():
        return AssociationResult.failure(
            method=method,
            reason=f"all {X.shape[0]} model points behind the camera at the prior pose; check "
            "the prior attitude and the model points' frame",
        )

    n, m = uv.shape[0], X.shape[0]
    normals = None
    if opts.residual == "normal":
        from horizon_nav.core.profile_fit.normals import curve_normals

        normals = curve_normals(uv)
    gamma = softposit_gamma(n, m)
    alpha = softposit_alpha(pixel_sigma_px)
    info_scale = 1.0 / pixel_sigma_px**2
    pose = pose0
    last_solve: PnPResult | None = None
    last_candidate: PnPResult | None = None
    history: list[AssociationIteration] = []
    weights: AssociationWeights | None = None
    for k, mu in enumerate(opts.mu_schedule()):
        uv_m, valid = _common.project_model(camera, pose, X)
        rows, cols, d2, sk, radius = _associate(uv, uv_m, valid, mu, alpha, gamma, opts)
        a = sk.values
        weights = AssociationWeights((n, m), rows, cols, a, sk.slack_rows, sk.slack_cols)
        use = a >= opts.min_pair_weight
        r_u, c_u, a_u = rows[use], cols[use], a[use]
        n_eff = float(np.sum(a))
        if normals is None:
            d_before = (
                float(np.sum(a_u * d2[use]) / np.sum(a_u))
                if a_u.size and np.sum(a_u) > 0
                else math.nan
            )
        else:
            d_before = _common.weighted_distance_px2(camera, pose, X, uv, r_u, c_u, a_u, normals)

        rejected_by: RejectedBy | None = None
        rejection: str | None = None
        m2 = thr = d_after = step_rot = step_m = math.nan
        solver_method = ""
        if r_u.size < _common.MIN_POINTS[solver]:
            rejected_by, rejection = (
                "solver",
                (f"too few pairs above min_pair_weight: {r_u.size} < {_common.MIN_POINTS[solver]}"),
            )
        else:
            res = _common.weighted_solve(
                camera,
                X,
                uv,
                r_u,
                c_u,
                a_u,
                info_scale_px2=info_scale,
                current=pose,
                solver=solver,
                options=opts.solver,
                normals=normals,
            )
            last_candidate = res
            solver_method = res.method
            if not res.ok or res.pose is None:
                rejected_by, rejection = "solver", f"solver failed: {res.reason}"
            else:
                cand = res.pose
                step = _common.pose_step(pose, cand)
                step_rot = float(np.linalg.norm(step[:3]))
                step_m = float(np.linalg.norm(step[3:]))
                ref = pose if opts.trust_region.reference == "previous" else pose0
                m2 = trust.distance_sq(_common.pose_step(ref, cand))
                thr = trust.chi2_threshold
                d_after = _common.weighted_distance_px2(camera, cand, X, uv, r_u, c_u, a_u, normals)
                if not m2 <= thr:
                    rejected_by, rejection = (
                        "trust_region",
                        (f"trust region: Mahalanobis^2 {m2:.4g} > chi2 threshold {thr:.4g}"),
                    )
                elif not d_after <= d_before * (1.0 + opts.projection_rtol):
                    rejected_by, rejection = (
                        "projection",
                        (
                            f"projection check: weighted distance {d_after:.6g} px^2 > "
                            f"{d_before:.6g} px^2 at the current pose"
                        ),
                    )
                else:
                    pose = cand
                    last_solve = res
        history.append(
            AssociationIteration(
                index=k,
                mu=mu,
                kernel_radius_px=radius,
                n_pairs=int(r_u.size),
                n_effective=n_eff,
                sinkhorn_iterations=sk.iterations,
                sinkhorn_change=sk.change,
                sinkhorn_converged=sk.converged,
                accepted=rejected_by is None,
                rejected_by=rejected_by,
                rejection=rejection,
                mahalanobis_sq=m2,
                chi2_threshold=thr,
                weighted_distance_before_px2=d_before,
                weighted_distance_after_px2=d_after,
                step_rotation_rad=step_rot,
                step_translation_m=step_m,
                solver_method=solver_method,
                pose=pose,
            )
        )

    its = tuple(history)
    if last_solve is None or last_solve.pose is None:
        counts: dict[str, int] = {}
        for it in its:
            key = it.rejected_by or "accepted"
            counts[key] = counts.get(key, 0) + 1
        summary = ", ".join(f"{v} by {k}" for k, v in counts.items())
        return AssociationResult.failure(
            method=method,
            reason=f"no step accepted in {len(its)} iterations (rejected: {summary})",
            solve=last_candidate,
            iterations=its,
            weights=weights,
        )
    return AssociationResult(
        ok=True,
        reason=None,
        method=method,
        pose=last_solve.pose,
        solve=last_solve,
        iterations=its,
        weights=weights,
        converged=True,
    )


def _associate(
    uv: F64,
    uv_m: F64,
    valid: NDArray[np.bool_],
    mu: float,
    alpha: float,
    gamma: float,
    opts: GncOptions,
) -> tuple[I64, I64, F64, SinkhornResult, float]:
    """Kernel + Sinkhorn: pairs (rows, cols), their squared distances, the Sinkhorn result
    (``values`` per pair) and the kernel radius (inf for dense)."""
    n, m = uv.shape[0], uv_m.shape[0]
    if opts.kernel == "truncated":
        kp = kernel_truncated(
            uv, uv_m, valid, mu=mu, alpha=alpha, gamma=gamma, rtol=opts.kernel_rtol
        )
        sk = sinkhorn_sparse(
            kp.rows, kp.cols, kp.values, (n, m), gamma=gamma, options=opts.sinkhorn
        )
        return kp.rows, kp.cols, kp.d2_px2, sk, kp.radius_px
    W, d2 = kernel_dense(uv, uv_m, valid, mu=mu, alpha=alpha, gamma=gamma)
    skd = sinkhorn_dense(W, gamma=gamma, options=opts.sinkhorn)
    rows, cols = np.nonzero(skd.values > 0.0)
    rows = rows.astype(np.int64)
    cols = cols.astype(np.int64)
    sk = SinkhornResult(
        skd.values[rows, cols],
        skd.slack_rows,
        skd.slack_cols,
        skd.iterations,
        skd.change,
        skd.converged,
    )
    return rows, cols, d2[rows, cols], sk, math.inf
