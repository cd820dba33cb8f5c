"""Stars seen through the Earth's atmosphere: every star is lifted towards the zenith by the
refraction at its elevation (about 30' at the horizon, 1' at 45 deg), so a star attitude solved
against the catalogue is tilted by about the field's mean lift (tens of arcseconds at the
elevations we use) and slightly scaled. `refracted_directions` gives the apparent
directions; `refraction_corrected_attitude` re-solves the camera's attitude in the body
frame against the apparent directions of the matched stars."""

from __future__ import annotations

import numpy as np
from numpy.typing import ArrayLike, NDArray

from horizon_nav.core.camera import CameraModel
from horizon_nav.core.stars.attitude import wahba_svd
from horizon_nav.core.stars.frames import refraction_lift_rad
from horizon_nav.core.stars.solve import StarAttitude

F64 = NDArray[np.float64]


def refracted_directions(v_body: ArrayLike, up_body: ArrayLike) -> F64:
    """Apparent unit directions (N, 3) of true directions ``v_body`` (N, 3) at a site whose
    vertical is ``up_body``: each one turned towards the zenith by its refraction lift."""
    v = np.asarray(v_body, dtype=np.float64).reshape(-1, 3)
    v = v / np.linalg.norm(v, axis=1, keepdims=True)
    up = np.asarray(up_body, dtype=np.float64).reshape(3)
    up = up / np.linalg.norm(up)
    sin_el = np.clip(v @ up, -1.0, 1.0)
    el = np.arcsin(sin_el)
    horiz = v - sin_el[:, None] * up[None, :]
    norm = np.linalg.norm(horiz, axis=1, keepdims=True)
    horiz = np.where(norm > 1e-12, horiz / np.maximum(norm, 1e-12), 0.0)
    e = el + refraction_lift_rad(el)
    out: F64 = np.cos(e)[:, None] * horiz + np.sin(e)[:, None] * up[None, :]
    near_zenith = norm[:, 0] <= 1e-12
    out[near_zenith] = v[near_zenith]
    return out


def refraction_corrected_attitude(
    att: StarAttitude, camera: CameraModel, R_body_from_icrs: ArrayLike, up_body: ArrayLike
) -> F64:
    """``R_cam_from_body`` from the matched inlier stars against their apparent (refracted)
    directions at the site. The covariance of ``att`` still applies (refraction moves the
    references, not the noise)."""
    idx = att.match.centroid_index[att.fit.inlier]
    xy = camera.pixel_to_normalized(att.centroids.uv_px[idx])
    b = np.column_stack((xy, np.ones(idx.size)))
    b /= np.linalg.norm(b, axis=1, keepdims=True)
    R_bi = np.asarray(R_body_from_icrs, dtype=np.float64).reshape(3, 3)
    r = refracted_directions(att.match.v_icrs[att.fit.inlier] @ R_bi.T, up_body)
    return wahba_svd(b, r, np.ones(idx.size))
