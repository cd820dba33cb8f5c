"""The fix pipeline: observed horizon pixels + attitude + prior + DEM -> a position fix.

Two ways, the same result types:

* `horizon_nav.core.locate_profile.locate_profile` (ours; the default of the product and of the
  batch analysis): fit the position on the surface to the horizon profile
  (`horizon_nav.core.profile_fit`), then solve the pose once with the chosen PnP solver on the
  final pairs, weighted across the horizon curve, and fuse the surface height.
* `locate` (the paper's bootstrap): per bootstrap iteration (20 by default) predict the horizon
  the camera would see at the current pose (FOV widened by 1.25), associate the observed points
  with the predicted ones and solve (an ``Associate`` callable: GNC or ICP over TDLT / EPnP /
  SQPnP), take the solved pose as the next prior. Stops early once the position moves less
  than ``convergence_m``.

core never reads a clock: pass ``timer`` (for example ``time.perf_counter``) to get timings.
"""

from __future__ import annotations

import math
from collections.abc import Callable
from dataclasses import dataclass, field
from typing import Protocol

import numpy as np
from numpy.typing import ArrayLike, NDArray

from horizon_nav.core.camera import CameraModel
from horizon_nav.core.dem.terrain import Terrain
from horizon_nav.core.ekf.shared_error import SharedFixError
from horizon_nav.core.frames import body_to_geodetic
from horizon_nav.core.horizon.predict import (
    HorizonOptions,
    predict_along_pixels,
    predict_camera_horizon,
)
from horizon_nav.core.integrity.model import Integrity
from horizon_nav.core.pnp import PnPResult, Pose

F64 = NDArray[np.float64]


class AssociationLike(Protocol):
    """What the pipeline needs from an association result."""

    @property
    def ok(self) -> bool: ...
    @property
    def reason(self) -> str | None: ...
    @property
    def pose(self) -> Pose | None: ...
    @property
    def solve(self) -> PnPResult: ...


class Associate(Protocol):
    """Match observed pixels to predicted model points and solve for the pose."""

    def __call__(
        self,
        camera: CameraModel,
        uv_px: F64,
        model_points_body: F64,
        *,
        R_cam_from_body: F64,
        prior: Pose,
        prior_covariance: F64,
    ) -> AssociationLike: ...


@dataclass(frozen=True)
class LocateOptions:
    """bootstrap_iterations: predict-associate-solve rounds (the paper's 20).

    convergence_m: stop early when an iteration moves the position less than this.
    predicted_points: horizon points predicted per iteration across the widened FOV (when
    predict_along_observed is off).
    """

    bootstrap_iterations: int = 20
    convergence_m: float = 0.05
    predicted_points: int = 512
    fov_widening: float = 1.25
    horizon: HorizonOptions = HorizonOptions(method="sweep")
    # A pose below the ground sees no horizon: lift it to this height above the DEM first
    # (the user stands on the surface). None leaves the pose alone.
    lift_to_height_above_ground_m: float | None = 1.7
    # True: the paper's prediction, one model point in the vertical plane of each observed
    # pixel (plus the widened margins). Off by default: with it, same-azimuth pairs hold the
    # pose near the prior (measured on GLD100, see the issue 3 notes). False samples
    # predicted_points evenly across the widened FOV.
    predict_along_observed: bool = False

    def __post_init__(self) -> None:
        if self.bootstrap_iterations < 1:
            raise ValueError("bootstrap_iterations must be >= 1")
        if self.convergence_m < 0:
            raise ValueError("convergence_m must be >= 0")
        if self.predicted_points < 4:
            raise ValueError("predicted_points must be >= 4")


@dataclass(frozen=True)
class BootstrapStep:
    """One predict-associate-solve round."""

    position_body_m: F64  # (3,) after the step (unchanged if the step failed)
    moved_m: float
    predicted_points: int
    ok: bool
    reason: str | None
    elapsed_s: float | None


@dataclass(frozen=True)
class LocateFix:
    pose: Pose
    position_body_m: F64  # (3,)
    lat_deg: float
    lon_deg: float
    height_m: float
    covariance_body_m2: F64 | None  # (3, 3) of the position
    covariance_enu_m2: F64 | None  # (3, 3), radial ENU at the fix
    rms_px: float
    steps: tuple[BootstrapStep, ...]
    elapsed_s: float | None
    method: str = "bootstrap"
    grid_evaluations: int = 0  # coarse-start predictions (locate_profile), not iterations
    predictions: int = 0  # every horizon prediction the fit made (locate_profile)
    integrity: Integrity | None = None  # status, protection level, hypotheses (profile fit)
    # the part of the covariance the next fix of this view shares (the map's; profile fit)
    shared_error: SharedFixError | None = None
    # the fitted attitude's covariance from the horizon alone (rad^2, camera axes; profile fit
    # with the attitude refined): what the IMU's per-press refinement takes it for
    attitude_covariance_horizon_rad2: F64 | None = None

    @property
    def iterations(self) -> int:
        return len(self.steps)


@dataclass(frozen=True)
class LocateFailed:
    reason: str
    steps: tuple[BootstrapStep, ...] = field(default_factory=tuple)
    elapsed_s: float | None = None
    integrity: Integrity | None = None  # set when the fix failed its integrity test (fault)

    @property
    def iterations(self) -> int:
        return len(self.steps)


def locate(
    terrain: Terrain,
    *,
    camera: CameraModel,
    uv_observed_px: ArrayLike,
    R_cam_from_body: ArrayLike,
    prior_position_body_m: ArrayLike,
    prior_covariance: ArrayLike,
    associate: Associate,
    options: LocateOptions = LocateOptions(),
    timer: Callable[[], float] | None = None,
) -> LocateFix | LocateFailed:
    """Solve for the camera position from observed horizon pixels (N, 2, distorted).

    ``prior_covariance`` is what the associator's trust region uses (3x3 position or 6x6
    [rotation, translation], as that associator expects). If a later iteration fails, the fix
    is the last successful one and ``steps`` records the failure; if the first fails, the
    result is a ``LocateFailed`` with its reason.
    """
    uv = np.asarray(uv_observed_px, dtype=np.float64)
    if uv.ndim != 2 or uv.shape[1] != 2 or uv.shape[0] < 4:
        raise ValueError(f"uv_observed_px must be (N >= 4, 2), got {uv.shape}")
    if not np.isfinite(uv).all():
        raise ValueError("uv_observed_px holds NaN or inf; drop those points first")
    R = np.asarray(R_cam_from_body, dtype=np.float64).reshape(3, 3)
    p = np.asarray(prior_position_body_m, dtype=np.float64).reshape(3)
    cov = np.asarray(prior_covariance, dtype=np.float64)
    t_start = timer() if timer else None
    pose = Pose.from_camera_position(p, R)
    steps: list[BootstrapStep] = []
    last: PnPResult | None = None
    for _ in range(options.bootstrap_iterations):
        t0 = timer() if timer else None
        pose = _lift_above_ground(terrain, pose, options.lift_to_height_above_ground_m)
        if options.predict_along_observed:
            predicted = predict_along_pixels(
                terrain,
                p_cam_body=pose.p_cam_body,
                R_cam_from_body=pose.R_cam_from_body,
                camera=camera,
                uv_px=uv,
                fov_widening=options.fov_widening,
                options=options.horizon,
            )
        else:
            predicted = predict_camera_horizon(
                terrain,
                p_cam_body=pose.p_cam_body,
                R_cam_from_body=pose.R_cam_from_body,
                camera=camera,
                n_points=options.predicted_points,
                fov_widening=options.fov_widening,
                options=options.horizon,
            )
        model = predicted.p_body[
            _in_widened_view(predicted.image_px, predicted.profile.ok, camera, options.fov_widening)
        ]
        if model.shape[0] < 4:
            steps.append(
                _step(
                    pose,
                    0.0,
                    int(model.shape[0]),
                    False,
                    "the DEM predicts no horizon in view at this pose",
                    t0,
                    timer,
                )
            )
            break
        result = associate(
            camera,
            uv,
            model,
            R_cam_from_body=pose.R_cam_from_body,
            prior=pose,
            prior_covariance=cov,
        )
        if not result.ok or result.pose is None:
            steps.append(
                _step(
                    pose,
                    0.0,
                    int(model.shape[0]),
                    False,
                    result.reason or "association failed",
                    t0,
                    timer,
                )
            )
            break
        moved = float(np.linalg.norm(result.pose.p_cam_body - pose.p_cam_body))
        pose = result.pose
        last = result.solve
        steps.append(_step(pose, moved, int(model.shape[0]), True, None, t0, timer))
        if moved < options.convergence_m:
            break
    elapsed = (timer() - t_start) if timer and t_start is not None else None
    if last is None:
        reason = steps[-1].reason if steps else "no iteration ran"
        return LocateFailed(reason=reason or "failed", steps=tuple(steps), elapsed_s=elapsed)
    lat, lon, h = body_to_geodetic(pose.p_cam_body, terrain.body)
    return LocateFix(
        pose=pose,
        position_body_m=pose.p_cam_body,
        lat_deg=math.degrees(float(lat)),
        lon_deg=math.degrees(float(lon)),
        height_m=float(h),
        covariance_body_m2=last.covariance_position_body,
        covariance_enu_m2=last.covariance_position_enu,
        rms_px=float(last.rms_px),
        steps=tuple(steps),
        elapsed_s=elapsed,
    )


def _lift_above_ground(terrain: Terrain, pose: Pose, height_m: float | None) -> Pose:
    """The pose moved straight up to ``height_m`` above the DEM if it is below that."""
    if height_m is None:
        return pose
    from horizon_nav.core.frames import geodetic_to_body
    from horizon_nav.core.raytrace import terrain_heights

    lat, lon, h = body_to_geodetic(pose.p_cam_body, terrain.body)
    ground, _covered = terrain_heights(terrain, np.atleast_1d(lat), np.atleast_1d(lon))
    g = float(ground[0])
    if not math.isfinite(g) or float(h) >= g + height_m:
        return pose
    p = geodetic_to_body(float(lat), float(lon), g + height_m, terrain.body)
    return Pose.from_camera_position(p, pose.R_cam_from_body)


def _in_widened_view(
    uv: F64, ok: NDArray[np.bool_], camera: CameraModel, widen: float
) -> NDArray[np.bool_]:
    """Predicted points that land in the image widened by ``widen`` (both axes)."""
    half_w = 0.5 * camera.width_px * widen
    half_h = 0.5 * camera.height_px * widen
    cx = 0.5 * (camera.width_px - 1)
    cy = 0.5 * (camera.height_px - 1)
    with np.errstate(invalid="ignore"):
        inside: NDArray[np.bool_] = (
            ok
            & np.isfinite(uv).all(axis=1)
            & (np.abs(uv[:, 0] - cx) <= half_w)
            & (np.abs(uv[:, 1] - cy) <= half_h)
        )
    return inside


def _step(
    pose: Pose,
    moved: float,
    n: int,
    ok: bool,
    reason: str | None,
    t0: float | None,
    timer: Callable[[], float] | None,
) -> BootstrapStep:
    return BootstrapStep(
        position_body_m=pose.p_cam_body,
        moved_m=moved,
        predicted_points=n,
        ok=ok,
        reason=reason,
        elapsed_s=(timer() - t0) if timer and t0 is not None else None,
    )
