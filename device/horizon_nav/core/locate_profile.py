"""`locate_profile`: a fix from the horizon-profile fit plus one weighted PnP solve.

1. `fit_position` finds the camera position on the surface that best explains the observed
   horizon (coarse grid over the prior, then Levenberg–Marquardt with re-prediction).
2. The last prediction pairs every observed pixel with a 3-D horizon point (same vertical
   plane). The chosen solver runs once on those pairs, weighted by
   ``w_i / sigma^2 (n_i n_i^T + tangent_weight t_i t_i^T)`` (``n``/``t`` the observed curve's
   normal/tangent, ``w`` the Huber weight): the along-curve error of a pair says nothing, so
   it gets almost no weight. TDLT holds the star-tracker attitude; as the fit already is the
   translation-only solve, TDLT checks it through its gates and the fit's position is the one
   reported. EPnP / SQPnP solve all six degrees of freedom: OpenCV's pose (unweighted) refined
   by the weighted LM `refine_pose`. The fitted pose is deliberately not used as their start,
   so that the solvers are compared on the same pairs (their weakness on near-coplanar
   distant points shows).
3. The user stands ``height_above_ground_m`` above the DEM: that is a pseudo-measurement of
   the solved position's height with sigma ``surface_sigma_m`` (how well the stance is
   known) combined with the map's height error under the camera (`map_height_sigma_m`, where
   the map is known to differ from the ground), fused by a Kalman update. None skips it.
4. The fix's covariance (TDLT, with the surface height): the fit's horizontal covariance,
   from the information of the profile residuals, carried along the ground, plus the height
   sigma. The weighted solve's own covariance holds the paired terrain points fixed and is
   far too small where a near horizon slides along itself; the 6-DOF solvers still report
   theirs (read it as a lower bound).
"""

from __future__ import annotations

import math
from collections.abc import Callable
from dataclasses import dataclass, field, replace
from typing import Literal

import numpy as np
from numpy.typing import ArrayLike, NDArray

from horizon_nav.core.camera import CameraModel
from horizon_nav.core.dem.height_error import height_sigma_m, terrain_slope
from horizon_nav.core.dem.terrain import Terrain
from horizon_nav.core.ekf.shared_error import SharedFixError
from horizon_nav.core.frames import R_enu_from_body_radial, body_to_geodetic
from horizon_nav.core.integrity.assess import IntegrityOptions, assess_fit, solve_fault
from horizon_nav.core.locate import BootstrapStep, LocateFailed, LocateFix
from horizon_nav.core.pnp import (
    GateOptions,
    OpenCvPnPOptions,
    PnPResult,
    Pose,
    RefineOptions,
    TdltOptions,
    refine_pose,
    solve_pnp_opencv,
    solve_tdlt,
)
from horizon_nav.core.profile_fit import ProfileFit, ProfileFitOptions, curve_normals, fit_position
from horizon_nav.core.profile_fit.cost import irls_weights
from horizon_nav.core.profile_fit.ground import ground_tangent_basis, height_gradient
from horizon_nav.core.raytrace import terrain_heights

F64 = NDArray[np.float64]
Solver = Literal["tdlt", "epnp", "sqpnp"]


@dataclass(frozen=True)
class ProfileLocateOptions:
    """``fit``: `ProfileFitOptions`. ``tangent_weight`` (1e-4): weight of the along-curve
    error relative to the across-curve one. ``surface_sigma_m`` (1.0 m): sigma of the height
    pseudo-measurement, None to skip it. ``gates``: acceptance of the final solve (2 px RMS).
    ``integrity``: the residual test's false-alarm rate and the HPL's integrity risk
    (`core.integrity.assess`); a fix that fails the test is a `LocateFailed` carrying it."""

    fit: ProfileFitOptions = ProfileFitOptions()
    tangent_weight: float = 1e-4
    surface_sigma_m: float | None = 1.0
    gates: GateOptions = field(default_factory=GateOptions)
    integrity: IntegrityOptions = IntegrityOptions()

    def __post_init__(self) -> None:
        if not 0.0 <= self.tangent_weight <= 1.0:
            raise ValueError(f"tangent_weight must be in [0, 1], got {self.tangent_weight}")
        if self.surface_sigma_m is not None and not self.surface_sigma_m > 0.0:
            raise ValueError(f"surface_sigma_m must be > 0 or None, got {self.surface_sigma_m}")


def locate_profile(
    terrain: Terrain,
    *,
    camera: CameraModel,
    uv_observed_px: ArrayLike,
    R_cam_from_body: ArrayLike,
    prior_position_body_m: ArrayLike,
    prior_covariance_body_m2: ArrayLike,
    solver: Solver = "tdlt",
    options: ProfileLocateOptions = ProfileLocateOptions(),
    timer: Callable[[], float] | None = None,
) -> LocateFix | LocateFailed:
    """A position fix (see module docstring). Malformed inputs raise ``ValueError``; a fix
    that cannot be made is a `LocateFailed` with the reason."""
    if solver not in ("tdlt", "epnp", "sqpnp"):
        raise ValueError(f"solver must be 'tdlt', 'epnp' or 'sqpnp', got {solver!r}")
    t_start = timer() if timer else None
    uv = np.asarray(uv_observed_px, dtype=np.float64)
    R = np.asarray(R_cam_from_body, dtype=np.float64).reshape(3, 3)
    fit = fit_position(
        terrain,
        camera=camera,
        uv_observed_px=uv,
        R_cam_from_body=R,
        prior_position_body_m=prior_position_body_m,
        prior_covariance_body_m2=prior_covariance_body_m2,
        options=options.fit,
        timer=timer,
    )
    steps = _steps(fit)

    def elapsed() -> float | None:
        return (timer() - t_start) if timer and t_start is not None else None

    if not fit.ok or fit.residuals is None:
        return LocateFailed(reason=fit.reason or "fit failed", steps=steps, elapsed_s=elapsed())
    # the residual test first: a fit that does not explain the horizon is a fault, whatever
    # the solve on its pairs would say
    fo = options.fit
    info_att = fo.attitude_information()
    prior = (np.asarray(prior_position_body_m, dtype=np.float64).reshape(3),
             np.asarray(prior_covariance_body_m2, dtype=np.float64).reshape(3, 3))  # fmt: skip
    integrity = assess_fit(fit, p_fix_body=fit.p_body, body=terrain.body, huber_k=fo.huber_k,
                           pixel_sigma_px=fo.pixel_sigma_px, n_params=5 if fo.refines_attitude
                           else 2, options=options.integrity, prior=prior,
                           map_resolution_m=fo.errors.map_resolution_m,
                           attitude=None if info_att is None else (R, info_att))  # fmt: skip
    if integrity.status == "fault":
        return LocateFailed(reason=f"integrity: {integrity.reason}", steps=steps,
                            elapsed_s=elapsed(), integrity=integrity)  # fmt: skip
    res = fit.residuals
    ok = res.ok
    X, uvo = res.points_body[ok], uv[ok]
    info = _pair_information(uv, res.r_px, options)[ok]
    R_fit = R if fit.R_cam_from_body is None else fit.R_cam_from_body
    start = Pose.from_camera_position(fit.p_body, R_fit)
    gates = _gates(fit, options)
    solved = _solve(camera, X, uvo, info, start, solver, gates)
    if not solved.ok or solved.pose is None:
        failed = f"{solved.method} on the fitted horizon: {solved.reason}"
        if not solved.rms_px > gates.max_rms_px:  # not the horizon's misfit: say what failed
            return LocateFailed(reason=failed, steps=steps, elapsed_s=elapsed())
        # the misfit the Huber-clipped residual test let through: a residual fault
        fault = solve_fault(integrity, failed)
        return LocateFailed(reason=f"integrity: {fault.reason}", steps=steps,
                            elapsed_s=elapsed(), integrity=fault)  # fmt: skip
    p, pose, cov = _reported_position(terrain, fit, solved, solver, options)
    lat, lon, h = body_to_geodetic(p, terrain.body)
    R_enu = R_enu_from_body_radial(p)
    return LocateFix(
        pose=pose,
        position_body_m=p,
        lat_deg=math.degrees(float(lat)),
        lon_deg=math.degrees(float(lon)),
        height_m=float(h),
        covariance_body_m2=cov,
        covariance_enu_m2=None if cov is None else R_enu @ cov @ R_enu.T,
        rms_px=float(solved.rms_px),
        steps=steps,
        elapsed_s=elapsed(),
        method=f"profile+{solved.method}",
        grid_evaluations=fit.grid_evaluations,
        predictions=fit.predictions,
        integrity=integrity,
        shared_error=_shared_error(
            terrain,
            fit,
            p,
            pose.R_cam_from_body,
            camera,
            map_height_sigma_m(terrain, p, options.fit),
        )
        if solver == "tdlt" and cov is not None
        else None,
        attitude_covariance_horizon_rad2=fit.attitude_covariance_horizon_rad2,
    )


def _shared_error(
    terrain: Terrain, fit: ProfileFit, p: F64, R_cam: F64, camera: CameraModel,
    height_sigma: float,
) -> SharedFixError | None:  # fmt: skip
    """The part of the fix's covariance that is not the pixel noise (with the attitude prior
    of this press): the map's height error, the camera's calibration, the polish's move and
    the other hypotheses, which the next image of the same view shares
    (`core.ekf.shared_error`), carried along the ground as the fix's own covariance is
    (`_profile_covariance`), plus the map's ``height_sigma`` under the camera along the
    vertical. None without both horizontal covariances."""
    full, pix = fit.covariance_horizontal_enu_m2, fit.covariance_pixel_only_enu_m2
    if full is None or pix is None:
        return None
    w, V = np.linalg.eigh(0.5 * ((full - pix) + (full - pix).T))
    B_en = (V * np.maximum(w, 0.0)) @ V.T
    T = ground_tangent_basis(terrain, p)
    boresight = R_enu_from_body_radial(p) @ (np.asarray(R_cam).T @ np.array([0.0, 0.0, 1.0]))
    azimuth = math.atan2(float(boresight[0]), float(boresight[1]))
    up = R_enu_from_body_radial(p)[2]
    B = T @ B_en @ T.T + height_sigma**2 * np.outer(up, up)
    return SharedFixError(0.5 * (B + B.T), azimuth, camera.hfov_rad)


def map_height_sigma_m(terrain: Terrain, p: F64, fit: ProfileFitOptions) -> float:
    """The map's height error under the camera at ``p`` (`core.dem.height_error`: posting x
    slope / sqrt(12) and the product's random error, the model the fit's points use), where
    the map is known to differ from the ground (a stated vertical error); 0 otherwise. The
    user stands on the ground, not on the map: the fix's height is no better than this, and
    every fix taken here shares it."""
    e = fit.errors
    if not (e.dem_error and e.dem_vertical_sigma_m > 0.0):
        return 0.0
    posting = e.dem_posting_m or terrain.pixel_size_m
    lat, lon, _h = body_to_geodetic(p, terrain.body)
    slope = terrain_slope(terrain, np.atleast_1d(lat), np.atleast_1d(lon), posting)
    return float(height_sigma_m(posting, slope, e.dem_vertical_sigma_m)[0])


def _reported_position(
    terrain: Terrain,
    fit: ProfileFit,
    solved: PnPResult,
    solver: Solver,
    options: ProfileLocateOptions,
) -> tuple[F64, Pose, F64 | None]:
    """(position, pose, covariance body m^2) the fix reports (module docstring, steps 2-4)."""
    assert solved.pose is not None
    pose = solved.pose
    p = pose.p_cam_body
    cov = solved.covariance_position_body
    if solver == "tdlt":
        # The fit is the translation-only solve itself, on the horizon as the DEM draws it;
        # the linear solve on its pairs (terrain points held fixed) checks it through the
        # gates but is less accurate (batch median 0.79 m against 0.39 m): report the fit.
        p = fit.p_body
        pose = Pose.from_camera_position(p, pose.R_cam_from_body)
    if options.surface_sigma_m is not None and cov is not None:
        sigma = math.hypot(options.surface_sigma_m, map_height_sigma_m(terrain, p, options.fit))
        p, cov = _fuse_surface_height(terrain, p, cov, replace(options, surface_sigma_m=sigma))
        pose = Pose.from_camera_position(p, pose.R_cam_from_body)
        if solver == "tdlt" and fit.covariance_horizontal_enu_m2 is not None:
            cov = _profile_covariance(terrain, p, fit.covariance_horizontal_enu_m2, sigma)
    return p, pose, cov


def _gates(fit: ProfileFit, options: ProfileLocateOptions) -> GateOptions:
    """The solve's gates, its RMS limit widened to 3 x the RMS the error model expects of the
    residuals (pixel noise plus the DEM's part): where the map cannot draw the horizon to 2 px
    (a near ridge on a coarse DEM) the residual test, not a fixed limit, judges the fit."""
    g = options.gates
    pe, res = fit.point_errors, fit.residuals
    if pe is None or res is None or not res.ok.any():
        return g
    expected = math.sqrt(float(np.mean(options.fit.pixel_sigma_px**2 + pe.dem_var_px2[res.ok])))
    return replace(g, max_rms_px=max(g.max_rms_px, 3.0 * expected))


def _pair_information(uv: F64, r_px: F64, options: ProfileLocateOptions) -> F64:
    """(N, 2, 2) pixel information of each pair (module docstring, step 2)."""
    fo = options.fit
    n = curve_normals(uv)
    t = np.stack((-n[:, 1], n[:, 0]), axis=1)
    w = irls_weights(r_px, fo.huber_k * fo.pixel_sigma_px) / fo.pixel_sigma_px**2
    nn = np.einsum("ni,nj->nij", n, n)
    tt = np.einsum("ni,nj->nij", t, t)
    out: F64 = w[:, None, None] * (nn + options.tangent_weight * tt)
    return out


def _solve(
    camera: CameraModel,
    X: F64,
    uv: F64,
    info: F64,
    start: Pose,
    solver: Solver,
    gates: GateOptions,
) -> PnPResult:
    try:
        if solver == "tdlt":
            return solve_tdlt(
                camera, X, uv, start.R_cam_from_body, weights=info,
                options=TdltOptions(gates=gates),
            )  # fmt: skip
        init = solve_pnp_opencv(
            camera, X, uv, algorithm=solver, weights=info,
            options=OpenCvPnPOptions(refine=False, gates=GateOptions(max_rms_px=math.inf)),
        )  # fmt: skip
        cand = init.pose if init.ok else init.candidate_pose
        if cand is None:
            return init
        # Converged at 0.1 mm / 1 nrad: far below the noise; the default 1e-7 m can take more
        # than 50 LM iterations on this near-degenerate geometry.
        refine = RefineOptions(max_iterations=100, step_tol_m=1e-4, step_tol_rad=1e-9, gates=gates)
        return refine_pose(
            camera, X, uv, cand, weights=info, options=refine, method=f"{solver}+refine"
        )
    except ValueError as exc:
        return PnPResult.failure(method=solver, reason=f"solver input: {exc}", n_points=len(X))


def _profile_covariance(terrain: Terrain, p: F64, cov_en: F64, surface_sigma_m: float) -> F64:
    """Body-frame covariance of a fix on the ground: the fit's (east, north) covariance
    (from the profile residuals' information, which knows that a horizon sliding along
    itself says nothing) carried along the ground, plus the height sigma along the vertical.

    The weighted solve's own covariance treats the paired terrain points as fixed landmarks
    and claims centimetres along near, straight horizons that do not constrain it at all."""
    B = ground_tangent_basis(terrain, p)
    up = R_enu_from_body_radial(p)[2]
    out: F64 = B @ cov_en @ B.T + surface_sigma_m**2 * np.outer(up, up)
    return 0.5 * (out + out.T)


def _fuse_surface_height(
    terrain: Terrain, p: F64, cov: F64, options: ProfileLocateOptions
) -> tuple[F64, F64]:
    """Kalman update of (p, cov) with "height above the DEM = height_above_ground_m"."""
    assert options.surface_sigma_m is not None
    lat, lon, h = body_to_geodetic(p, terrain.body)
    ground, _ = terrain_heights(terrain, np.atleast_1d(lat), np.atleast_1d(lon))
    if not math.isfinite(float(ground[0])):
        return p, cov
    innovation = options.fit.height_above_ground_m - (float(h) - float(ground[0]))
    g = height_gradient(terrain, p)
    S = float(g @ cov @ g) + options.surface_sigma_m**2
    K = cov @ g / S
    p_new: F64 = p + K * innovation
    cov_new = cov - np.outer(K, g @ cov)
    cov_new = 0.5 * (cov_new + cov_new.T)
    return p_new, cov_new


def _steps(fit: ProfileFit) -> tuple[BootstrapStep, ...]:
    out = []
    p = fit.start_p_body
    for it in fit.iterations:
        moved = float(np.linalg.norm(it.p_body - p)) if it.accepted else 0.0
        if it.accepted:
            p = it.p_body
        out.append(
            BootstrapStep(
                position_body_m=p,
                moved_m=moved,
                predicted_points=it.n_points,
                ok=it.accepted,
                reason=None if it.accepted else "step rejected: the cost rose",
                elapsed_s=it.elapsed_s,
            )
        )
    return tuple(out)
