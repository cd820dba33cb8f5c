"""Lost-in-space star attitude (``R_cam_from_icrs``) and the celestial frames.

* `centroids`: stars in a 16-bit image (background, threshold, components, hot pixels,
  saturation, subpixel centroids with per-star covariance).
* `identify`: ``tetra3rs`` pattern identification; its database generated once per field of
  view and cached under the caller's cache directory.
* `attitude`: weighted Wahba (SVD) attitude, QUEST covariance, outlier rejection, boresight
  RA/Dec and roll.
* `camera_fit`: attitude and focal-length scale fitted to the matched stars in pixels through
  the camera model (distortion included), marginal covariance.
* `solve`: the pipeline, `solve_star_attitude` -> `StarAttitude` | `StarAttitudeFailed`, with
  the integrity tests (match fraction, residual chi-square, focal length against the
  calibration).
* `frames`: `R_body_from_icrs(t_ns, body)` (Moon mean-Earth via lunarsky's DE421 libration,
  Earth ITRS via astropy), observer velocity and aberration.

Vendor libraries (tetra3rs, astropy, lunarsky) are imported inside the functions that use them.
"""

from horizon_nav.core.stars.attitude import (
    ARCSEC_PER_RAD,
    AttitudeOptions,
    WahbaSolution,
    boresight_radec,
    roll_rad,
    solve_wahba,
)
from horizon_nav.core.stars.camera_fit import (
    FocalFit,
    FocalFitOptions,
    fit_attitude_and_focal,
    with_focal_scale,
)
from horizon_nav.core.stars.centroids import CentroidOptions, Centroids, find_centroids
from horizon_nav.core.stars.frames import (
    CelestialFrameError,
    R_body_from_icrs,
    R_itrs_from_icrs,
    R_moon_me_from_icrs,
    aberrate,
    observer_velocity_icrs_m_s,
)
from horizon_nav.core.stars.identify import (
    IdentifyFailed,
    IdentifyOptions,
    StarDatabase,
    StarDatabaseError,
    StarDatabaseOptions,
    StarMatch,
    identify_stars,
    load_star_database,
)
from horizon_nav.core.stars.solve import (
    StarAttitude,
    StarAttitudeDiagnostics,
    StarAttitudeFailed,
    StarAttitudeOptions,
    StarFailure,
    angle_between_rad,
    solve_star_attitude,
)

__all__ = [
    "ARCSEC_PER_RAD",
    "AttitudeOptions",
    "CelestialFrameError",
    "CentroidOptions",
    "Centroids",
    "FocalFit",
    "FocalFitOptions",
    "IdentifyFailed",
    "IdentifyOptions",
    "R_body_from_icrs",
    "R_itrs_from_icrs",
    "R_moon_me_from_icrs",
    "StarAttitude",
    "StarAttitudeDiagnostics",
    "StarAttitudeFailed",
    "StarAttitudeOptions",
    "StarDatabase",
    "StarDatabaseError",
    "StarDatabaseOptions",
    "StarFailure",
    "StarMatch",
    "WahbaSolution",
    "aberrate",
    "angle_between_rad",
    "boresight_radec",
    "find_centroids",
    "fit_attitude_and_focal",
    "identify_stars",
    "load_star_database",
    "observer_velocity_icrs_m_s",
    "roll_rad",
    "solve_star_attitude",
    "solve_wahba",
    "with_focal_scale",
]
