"""`locate_bundle`: a fix from a capture bundle, every stage with its diagnostics.

0. **imu_calibration**: the IMU's sky calibration the bundle was taken under (its config
   snapshot's ``imu_calibration``, `core.imu.calibration`) corrects the samples and states the
   mount; without one the prior takes the part's uncalibrated figures, and the stage says so.
1. **stars**: lost-in-space attitude of the star image (`core.stars`), turned into the body
   frame at the star image's time (`R_body_from_icrs`).
2. **imu**: the gyro bias from the still window before the star image (when it is still), the
   attitude carried through the slew to the horizon image (`core.imu`), and the covariance
   the chain produced (``attitude_prior``: `core.attitude_prior`, the star or Sun-and-gravity
   covariance rotated through the slew plus the gyro's and the mount's errors for the IMU
   profile the bundle names, `core.imu.errors`).
3. **horizon**: the horizon extracted from the horizon image (`core.horizon.extract`).
4. **solve**: `locate_profile` with the carried attitude, refined within that full (3, 3)
   prior (horizon camera axes) and the position prior; the reported covariance is the
   position's marginal with the attitude estimated, the DEM's height error and the camera's
   calibration counted (`profile_fit.error_model`). ``integrity`` holds the residual test,
   the protection level and the hypotheses (`core.integrity`); a fix that fails the test is
   ``ok: false`` with that object kept. Axes whose prior sigma exceeds
   `WEAK_AXIS_SIGMA_RAD` are named in ``stages["solve"]["notes"]`` (estimated by the fit).
5. **imu_refinement**: after an ``ok`` fix, the sky calibration refined by the press (the star
   and the horizon fit's attitudes bound the slew's error; `core.press_refinement`), behind a
   gate; the device adopts an accepted one for its next presses. Never fails the press.

A stage that fails stops the pipeline with its reason (``{"ok": false, "reason": ...}``); the
stages that ran keep their diagnostics. core reads no clock: pass ``timer``.

Once the horizon is extracted, ``horizon_points`` holds the observed pixels and their sigma;
after a fix also the horizon predicted at the fix in each observed pixel's vertical plane and
the signed residual across it (None where there is no prediction): what the GUI and the
ground station overlay on the image.
"""

from __future__ import annotations

import dataclasses
import math
from collections.abc import Callable
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import numpy as np
from numpy.typing import NDArray

from horizon_nav.core.attitude_prior import (
    AttitudePrior,
    describe_weak_axes,
    slew_attitude_prior,
)
from horizon_nav.core.bundle import Bundle
from horizon_nav.core.dem.terrain import Terrain
from horizon_nav.core.ekf.shared_error import SharedFixError
from horizon_nav.core.frames import R_enu_from_body, R_enu_from_body_radial, geodetic_to_body
from horizon_nav.core.horizon.extract import (
    HorizonExtraction,
    HorizonExtractOptions,
    extract_horizon,
)
from horizon_nav.core.imu import (
    Slew,
    SlewFailed,
    SlewOptions,
    estimate_gyro_bias,
    integrate_gyro,
    propagate_camera_attitude,
)
from horizon_nav.core.imu.calibration import (
    CalibrationError,
    ImuCalibration,
    calibration_from_config,
)
from horizon_nav.core.imu.errors import (
    gyro_figures_for_bundle,
)
from horizon_nav.core.locate import LocateFix
from horizon_nav.core.locate_profile import ProfileLocateOptions, Solver, locate_profile
from horizon_nav.core.press_errors import press_fit_options
from horizon_nav.core.press_sun import SunStage, imu_temperature_c, sun_stage, two_window_stage
from horizon_nav.core.profile_fit import ProfileFitOptions
from horizon_nav.core.profile_fit.normals import curve_normals
from horizon_nav.core.profile_fit.residuals import profile_residuals
from horizon_nav.core.raytrace import terrain_heights
from horizon_nav.core.stars import StarAttitude, load_star_database, solve_star_attitude
from horizon_nav.core.stars.frames import R_body_from_icrs
from horizon_nav.core.stars.refraction import refraction_corrected_attitude

F64 = NDArray[np.float64]
ARCSEC = math.pi / (180.0 * 3600.0)
EARTH_RATE_RAD_S = 7.2921159e-5  # sidereal, about the ITRS z axis
GRAVITY_M_S2 = {"moon": 1.62, "earth": 9.80665}


@dataclass(frozen=True)
class BundlePrior:
    lat_deg: float
    lon_deg: float
    sigma_m: float


class _StageFailed(Exception):
    """A stage's failure: the reason the JSON gives, and the integrity object when the solve
    failed its residual test."""

    def __init__(self, reason: str, integrity: dict[str, Any] | None = None) -> None:
        super().__init__(reason)
        self.reason, self.integrity = reason, integrity


@dataclass
class _Press:
    """What the stages fill in as they run: their diagnostics, their elapsed seconds (with a
    ``timer``) and, once the horizon is extracted, its points."""

    timer: Callable[[], float] | None
    calibration: ImuCalibration | None = None
    map_sigma_m: float | None = None  # the map's height error when stated (else measured)
    stages: dict[str, Any] = field(default_factory=dict)
    elapsed: dict[str, float] = field(default_factory=dict)
    points: dict[str, Any] | None = None
    # for the calibration's refinement (stage 5): the slew, its bias's standard error, and
    # the attitude it started from with its covariance
    slew: Slew | None = None
    bias_sigma_rad_s: F64 | None = None
    start: tuple[F64, F64] | None = None

    def now(self) -> float:
        return self.timer() if self.timer else 0.0

    def lap(self, name: str, t0: float) -> None:
        if self.timer:
            self.elapsed[name] = self.timer() - t0

    def fail(self, stage: str, reason: str, **extra: Any) -> _StageFailed:
        self.stages[stage] = {"ok": False, "reason": reason, **extra}
        return _StageFailed(f"{stage}: {reason}")

    def failed(self, reason: str, integrity: dict[str, Any] | None, t_all: float) -> dict[str, Any]:
        self.lap("total", t_all)
        out = {"ok": False, "reason": reason, "lat_deg": None, "lon_deg": None,
               "height_m": None, "position_body_m": None, "covariance_enu_m2": None,
               "integrity": integrity, "stages": self.stages,
               "elapsed_s": self.elapsed}  # fmt: skip
        if self.points is not None:
            out["horizon_points"] = self.points
        return out


@dataclass(frozen=True)
class _InitialAttitude:
    """The first image's attitude (camera from body), its covariance and where it came from,
    and by day the Sun stage (the Sun's direction in that camera; None by night)."""

    R_cam0: F64
    covariance_rad2: F64
    source: str
    sun: SunStage | None

    @property
    def sun_cam0(self) -> F64 | None:
        if self.sun is None:
            return None
        return np.asarray(self.sun.stage["sun_cam"], dtype=np.float64)


_SUN_SOURCE = "the Sun-and-gravity covariance (camera axes at the Sun image)"


def locate_bundle(
    bundle: Bundle,
    terrain: Terrain,
    *,
    star_cache_dir: Path,
    prior: BundlePrior | None = None,
    solver: Solver = "tdlt",
    options: ProfileLocateOptions | None = None,
    timer: Callable[[], float] | None = None,
    map_sigma_m: float | None = None,
) -> dict[str, Any]:
    """The JSON of `horizon-nav locate` (see its --help): ok, reason, position, covariance,
    per-stage diagnostics and per-stage elapsed seconds. ``map_sigma_m``: the map's height
    error (1 sigma, m) when it is known better than the press measures it (the bundle config's
    ``solver.map_sigma_m`` otherwise; 0: the map is the ground, a simulation's ideal)."""
    press = _Press(timer, map_sigma_m=_stated_map_sigma(bundle, map_sigma_m))
    t_all = press.now()
    try:
        bundle = _calibrated(bundle, press)
        first = _initial_attitude(bundle, star_cache_dir, press)
        R_cam1, att_prior, weak = _slew(bundle, first, press)
        ext = _horizon(bundle, press)
        fix, used = _solve(bundle, terrain, ext, R_cam1, att_prior, weak, prior, solver,
                           options, press)  # fmt: skip
    except _StageFailed as f:
        return press.failed(f.reason, f.integrity, t_all)
    assert press.points is not None
    press.points.update(_predicted_points(terrain, bundle.info.camera, fix, ext.uv_px, used))
    press.stages["imu_refinement"] = _refinement(bundle, fix, press)
    press.lap("total", t_all)
    return _fix_json(fix, bundle.info.camera, press)


def _refinement(bundle: Bundle, fix: LocateFix, press: _Press) -> dict[str, Any]:
    """Stage 5: the IMU's sky calibration refined by this press (`core.press_refinement`);
    never a reason for the press to fail."""
    from horizon_nav.core.press_refinement import refine_stage

    if press.start is None:
        return {"accepted": False, "reason": "no attitude at the start of the slew"}
    try:
        return refine_stage(bundle.info, press.calibration, press.slew, press.bias_sigma_rad_s,
                            press.start, fix)  # fmt: skip
    except (ValueError, np.linalg.LinAlgError) as exc:
        return {"accepted": False, "reason": f"the refinement could not be computed: {exc}"}


def _stated_map_sigma(bundle: Bundle, given: float | None) -> float | None:
    stated = given
    if stated is None:
        stated = (bundle.info.config.get("solver") or {}).get("map_sigma_m")
    if stated is not None and not float(stated) >= 0.0:
        raise ValueError(f"the map's height error must be >= 0 m, got {stated}")
    return None if stated is None else float(stated)


def _calibrated(bundle: Bundle, press: _Press) -> Bundle:
    """Stage 0: the IMU's sky calibration the bundle was taken under (its config snapshot's
    ``imu_calibration``) applied to the samples; the bundle as it is without one."""
    try:
        cal = calibration_from_config(bundle.info.config)
    except CalibrationError as exc:
        hint = "locate with it removed from bundle.json, or recalibrate (horizon-nav calibrate-imu)"
        raise press.fail("imu", f"{exc}; {hint}") from None
    press.calibration = cal
    if cal is None:
        press.stages["imu_calibration"] = {
            "applied": False,
            "note": "uncalibrated IMU: the datasheet's scale, cross-axis and mount figures "
            "(a weak attitude prior for a MEMS part); calibrate it (the GUI's Health screen, "
            "or horizon-nav calibrate-imu)",
        }
        return bundle
    press.stages["imu_calibration"] = {"applied": True, **cal.summary(),
                                       "created_utc": cal.created_utc}  # fmt: skip
    info = dataclasses.replace(bundle.info, R_imu_from_cam=cal.R_imu_from_cam)
    return dataclasses.replace(bundle, info=info, imu=cal.correct(bundle.imu))


def _initial_attitude(bundle: Bundle, star_cache_dir: Path, press: _Press) -> _InitialAttitude:
    """Stage 1: the stars (or, on Earth by day, the Sun and gravity)."""
    info, cam = bundle.info, bundle.info.camera
    t0 = press.now()
    up_prior = R_enu_from_body(math.radians(info.prior.lat_deg),
                               math.radians(info.prior.lon_deg))[2]  # fmt: skip
    if info.attitude_source == "sun":
        sun = sun_stage(bundle, up_prior, press.calibration)
        press.lap("stars", t0)
        if isinstance(sun, str):
            raise press.fail("sun", sun)
        press.stages["sun"] = sun.stage
        return _InitialAttitude(sun.R_cam0, sun.covariance_rad2, _SUN_SOURCE, sun)
    db = load_star_database(cam, star_cache_dir)
    att = solve_star_attitude(bundle.star, cam, db)
    press.lap("stars", t0)
    if not isinstance(att, StarAttitude):
        raise press.fail("stars", att.reason)
    R_body_icrs = R_body_from_icrs(info.star.t_ns, info.body)
    if info.body == "earth":  # the atmosphere lifts every star: solve against that
        R_cam0 = refraction_corrected_attitude(att, cam, R_body_icrs, up_prior)
    else:
        R_cam0 = att.R_cam_from_icrs @ R_body_icrs.T
    press.stages["stars"] = {
        "ok": True,
        "centroids": att.n_centroids,
        "matched": att.n_matched,
        "used": att.n_used,
        "residual_rms_arcsec": att.residual_rms_arcsec,
        "sigma_arcsec": (np.sqrt(np.diag(att.covariance_rad2)) / ARCSEC).tolist(),
        "refraction_corrected": info.body == "earth",
    }
    return _InitialAttitude(
        R_cam0, np.asarray(att.covariance_rad2, dtype=np.float64),
        f"the star Wahba covariance ({att.n_used} stars, camera axes at the star image)", None,
    )  # fmt: skip


def _slew(
    bundle: Bundle, first: _InitialAttitude, press: _Press
) -> tuple[F64, AttitudePrior, list[str]]:
    """Stage 2: the gyro carried through the slew; the horizon camera's attitude, the prior the
    chain produced and the axes too weak to fix through."""
    info, imu = bundle.info, bundle.imu
    t0 = press.now()
    still = estimate_gyro_bias(imu, int(imu.t_ns[0]), info.star.t_ns)
    b = still.bias_rad_s if still.still else np.zeros(3)
    spin = np.zeros(3)
    if info.body == "earth":
        # The gyro also reads the Earth's 15 deg/h: part of the still window's mean (not a
        # bias), and turning with the device during the slew: remove it as a body rate.
        spin = info.R_imu_from_cam @ first.R_cam0 @ np.array([0.0, 0.0, EARTH_RATE_RAD_S])
        if still.still:
            b = b - spin
    bias = (float(b[0]), float(b[1]), float(b[2]))
    body_rate = (float(spin[0]), float(spin[1]), float(spin[2]))
    slew = integrate_gyro(imu, info.star.t_ns, info.horizon.t_ns,
                          SlewOptions(bias_rad_s=bias, body_rate_rad_s=body_rate))  # fmt: skip
    press.lap("imu", t0)
    if isinstance(slew, SlewFailed):
        raise press.fail("imu", slew.reason)
    M = propagate_camera_attitude(np.eye(3), slew, info.R_imu_from_cam)  # horizon from star camera
    figures, figures_source = gyro_figures_for_bundle(info.imu_sensor, info.config)

    def prior_from(C0: F64, source: str) -> AttitudePrior:
        return slew_attitude_prior(
            initial_covariance_rad2=C0, initial_source=source,
            R_cam1_from_cam0=M, slew=slew, R_imu_from_cam=info.R_imu_from_cam, figures=figures,
            figures_source=figures_source,
            bias_sigma_rad_s=still.sigma_rad_s if still.still else None,
            bias_age_s=0.5 * (info.horizon.t_ns - int(imu.t_ns[0])) * 1e-9,
            calibration=press.calibration, temperature_c=imu_temperature_c(info.config),
            gravity_m_s2=GRAVITY_M_S2.get(info.body, 1.62),
        )  # fmt: skip

    if first.sun is not None:  # by day: "up" again from both still windows
        sun = two_window_stage(bundle, first.sun, M_cam1_from_cam0=M,
                               M_covariance_rad2=prior_from(np.zeros((3, 3)), "").covariance_rad2,
                               cal=press.calibration)  # fmt: skip
        press.stages["sun"] = sun.stage
        first = _InitialAttitude(sun.R_cam0, sun.covariance_rad2, _SUN_SOURCE, sun)
    R_cam1 = M @ first.R_cam0
    att_prior = prior_from(first.covariance_rad2, first.source)
    press.slew, press.start = slew, (first.R_cam0, first.covariance_rad2)
    press.bias_sigma_rad_s = np.asarray(still.sigma_rad_s) if still.still else None
    sun_cam = None if first.sun_cam0 is None else M @ first.sun_cam0
    weak = describe_weak_axes(att_prior, sun_cam=sun_cam)
    press.stages["attitude_prior"] = {**att_prior.to_json(), "estimated_by_fit": weak,
                                      "imu_profile": figures.name}  # fmt: skip
    press.stages["imu"] = {
        "ok": True,
        "duration_s": slew.duration_s,
        "rotation_deg": slew.rotation_deg,
        "samples": slew.samples_used,
        "bias_removed_deg_h": (np.degrees(np.asarray(bias)) * 3600).tolist(),
        "bias_note": still.reason,
    }
    return R_cam1, att_prior, weak


def _horizon(bundle: Bundle, press: _Press) -> HorizonExtraction:
    """Stage 3: the horizon extracted from the horizon image."""
    t0 = press.now()
    ext = extract_for_body(bundle.horizon, bundle.info.camera, bundle.info.body)
    press.lap("horizon", t0)
    if not isinstance(ext, HorizonExtraction):
        raise press.fail("horizon", ext.reason)
    press.stages["horizon"] = {
        "ok": True,
        "points": ext.n_points,
        "median_sigma_px": float(np.median(ext.sigma_px)),
    }
    press.points = {"observed_uv_px": ext.uv_px.tolist(), "sigma_px": ext.sigma_px.tolist()}
    return ext


def _solve(
    bundle: Bundle,
    terrain: Terrain,
    ext: HorizonExtraction,
    R_cam1: F64,
    att_prior: AttitudePrior,
    weak: list[str],
    prior: BundlePrior | None,
    solver: Solver,
    options_given: ProfileLocateOptions | None,
    press: _Press,
) -> tuple[LocateFix, ProfileLocateOptions]:
    """Stage 4: the fit from the prior with the carried attitude, told the press's errors
    (`core.press_errors`) unless ``options_given``; the fix and the options it used."""
    info = bundle.info
    t0 = press.now()
    pr = prior or BundlePrior(info.prior.lat_deg, info.prior.lon_deg,
                              info.prior.sigma_horizontal_m)  # fmt: skip
    lat, lon = math.radians(pr.lat_deg), math.radians(pr.lon_deg)
    g, _ = terrain_heights(terrain, np.array([lat]), np.array([lon]))
    if not math.isfinite(float(g[0])):
        press.stages["solve"] = {"ok": False, "reason": "prior outside the DEM"}
        raise _StageFailed(f"solve: the prior {pr.lat_deg}, {pr.lon_deg} is outside the DEM")
    p_prior = geodetic_to_body(lat, lon, float(g[0]) + 1.7, terrain.body)
    error_model: dict[str, Any] | None = None
    if options_given is None:
        fit_opts, error_model = press_fit_options(
            attitude_fit_options(att_prior), terrain, lat_deg=pr.lat_deg, lon_deg=pr.lon_deg,
            body=info.body, pixel_sigma_px=float(np.median(ext.sigma_px)),
            map_sigma_m=press.map_sigma_m,
        )  # fmt: skip
        options = ProfileLocateOptions(fit=fit_opts)
    else:
        options = options_given
    fix = locate_profile(
        terrain, camera=info.camera, uv_observed_px=ext.uv_px, R_cam_from_body=R_cam1,
        prior_position_body_m=p_prior, prior_covariance_body_m2=np.eye(3) * pr.sigma_m**2,
        solver=solver, options=options, timer=press.timer,
    )  # fmt: skip
    press.lap("solve", t0)
    if not isinstance(fix, LocateFix):
        press.stages["solve"] = {"ok": False, "reason": fix.reason, "iterations": fix.iterations,
                                 "error_model": error_model}  # fmt: skip
        integrity = None if fix.integrity is None else fix.integrity.to_json()
        raise _StageFailed(f"solve: {fix.reason}", integrity)
    press.stages["solve"] = {
        "ok": True,
        "method": fix.method,
        "iterations": fix.iterations,
        "grid_evaluations": fix.grid_evaluations,
        "predictions": fix.predictions,
        "rms_px": fix.rms_px,
        # the position after each iteration (LM trial, accepted or not: then unchanged)
        "track_body_m": [s.position_body_m.tolist() for s in fix.steps],
        "prior_body_m": p_prior.tolist(),
        "attitude_prior": "full covariance"
        if options.fit.attitude_covariance_rad2 is not None
        else ("isotropic" if options.fit.attitude_sigma_rad is not None else "held"),
        "notes": weak if options.fit.refines_attitude else [],
        "error_model": error_model,
    }
    return fix, options


def _fix_json(fix: LocateFix, cam: Any, press: _Press) -> dict[str, Any]:
    """The JSON of a fix (`locate_bundle`)."""
    return {
        "ok": True,
        "reason": None,
        "lat_deg": fix.lat_deg,
        "lon_deg": fix.lon_deg,
        "height_m": fix.height_m,
        "position_body_m": fix.position_body_m.tolist(),
        "covariance_enu_m2": None
        if fix.covariance_enu_m2 is None
        else fix.covariance_enu_m2.tolist(),
        "integrity": None if fix.integrity is None else fix.integrity.to_json(),
        "shared_error": _shared_error_json(fix),
        "stages": press.stages,
        "elapsed_s": press.elapsed,
        "horizon_points": press.points,
        "R_cam_from_body": np.asarray(fix.pose.R_cam_from_body).tolist(),
        "camera": {
            "fx_px": cam.fx_px,
            "fy_px": cam.fy_px,
            "cx_px": cam.cx_px,
            "cy_px": cam.cy_px,
            "width_px": cam.width_px,
            "height_px": cam.height_px,
        },
    }


def _shared_error_json(fix: LocateFix) -> dict[str, Any] | None:
    """The part of the fix's covariance the next fix of the same view shares (ENU m^2, the
    view's azimuth and width in degrees: `core.ekf.shared_error`), None without one."""
    se = fix.shared_error
    if se is None:
        return None
    R = R_enu_from_body_radial(fix.position_body_m)
    return {"covariance_enu_m2": (R @ se.covariance_m2 @ R.T).tolist(),
            "view_azimuth_deg": math.degrees(se.view_azimuth_rad) % 360.0,
            "view_width_deg": math.degrees(se.view_width_rad)}  # fmt: skip


def shared_error_from_json(result: dict[str, Any]) -> SharedFixError | None:
    """The inverse of `_shared_error_json`: a fix result's shared error in the body frame at
    its ``position_body_m``; None when the fix has none (the filter takes it as
    independent). Raises ValueError on a malformed entry."""
    se = result.get("shared_error")
    if not se:
        return None
    try:
        B_enu = np.asarray(se["covariance_enu_m2"], dtype=np.float64)
        azimuth, width = float(se["view_azimuth_deg"]), float(se["view_width_deg"])
        p = np.asarray(result["position_body_m"], dtype=np.float64)
    except (KeyError, TypeError, ValueError) as exc:
        raise ValueError(f"malformed shared_error in the fix result ({exc!r}): it needs "
                         "covariance_enu_m2, view_azimuth_deg, view_width_deg and the fix's "
                         "position_body_m") from None  # fmt: skip
    if B_enu.shape != (3, 3) or not np.isfinite(B_enu).all():
        raise ValueError(f"shared_error covariance_enu_m2 must be a finite 3 x 3, got {se}")
    R = R_enu_from_body_radial(p)
    B = R.T @ B_enu @ R
    return SharedFixError(0.5 * (B + B.T), math.radians(azimuth), math.radians(width))


def attitude_fit_options(prior: AttitudePrior) -> ProfileFitOptions:
    """The fit's options for a horizon image whose attitude prior is ``prior``: the attitude
    refined within that full covariance (horizon camera axes). With a weak axis (sigma above
    `WEAK_AXIS_SIGMA_RAD`) attitude and position trade along curved valleys that one
    linearised covariance does not cover (a pan on a far horizon against a sideways move):
    the fit looks for other valleys from 4 starts instead of 3 (``ambiguity_starts``; the
    check itself is always on: every valley that explains the horizon as well is kept)."""
    rows = tuple((float(r[0]), float(r[1]), float(r[2])) for r in prior.covariance_rad2)
    weak = bool(prior.weak_axes())
    return ProfileFitOptions(attitude_covariance_rad2=rows, ambiguity_check=True,
                             ambiguity_starts=4 if weak else 3)  # fmt: skip


def extract_for_body(image: Any, cam: Any, body: str) -> Any:
    """The horizon of an image taken on ``body``: a black sky over lit terrain on the Moon; on
    the Earth a sky brighter than the terrain (day, and the night's skyglow over unlit
    ground), else (snow, a sunlit cliff) the other polarity, whichever holds more lines."""
    if body != "earth":
        return extract_horizon(image, camera=cam)
    best: Any = None
    for polarity in ("light_to_dark", "dark_to_light"):
        ext = extract_horizon(image, camera=cam,
                              options=HorizonExtractOptions(polarity=polarity))  # fmt: skip
        if isinstance(ext, HorizonExtraction) and ext.n_points >= 0.6 * image.shape[1]:
            return ext
        better = isinstance(ext, HorizonExtraction) and (
            not isinstance(best, HorizonExtraction) or ext.n_points > best.n_points
        )
        if best is None or better:
            best = ext
    return best


def _predicted_points(terrain: Terrain, cam: Any, fix: LocateFix, uv: F64,
                      options: ProfileLocateOptions) -> dict[str, Any]:  # fmt: skip
    """The horizon predicted at the fix along the observed pixels, and the residuals."""
    R = np.asarray(fix.pose.R_cam_from_body)
    p = np.asarray(fix.position_body_m)
    res = profile_residuals(terrain, cam, R, p, uv, curve_normals(uv), options.fit.horizon)
    pred = cam.project((res.points_body - p) @ R.T)
    pred[~res.ok] = np.nan
    r = np.where(res.ok, res.r_px, np.nan)
    return {"predicted_uv_px": _json_floats(pred), "residual_px": _json_floats(r)}


def _json_floats(a: F64) -> list[Any]:
    """Nested lists with None for NaN (strict JSON has no NaN)."""
    obj = np.asarray(a, dtype=object)
    obj[~np.isfinite(np.asarray(a, dtype=np.float64))] = None
    return obj.tolist()  # type: ignore[no-any-return]
