"""Guidance after a press that needs another: which way to face next.

* ``ambiguous``: the fix's hypotheses (`core.integrity`) go to `core.planning.discriminate`,
  the heading where their horizons differ most;
* a ``fault`` from a horizon too near for the map, or residuals the map cannot explain (mostly
  near ground it does not hold): `core.planning.far_view` from the prior, the best predicted
  fix among the headings whose horizon is far enough for the map.

The heading is kept out of the Sun (a sunward view shows the slopes' shadowed sides), its
crests lit (`core.planning.illumination`), and written into the result's ``integrity``
(``suggested_azimuth_deg``, and the reason's "press again facing ..."); the runner steers
the next press there.
"""

from __future__ import annotations

import logging
import math
from typing import Any

import numpy as np
from numpy.typing import NDArray

from horizon_nav.core.camera import CameraModel
from horizon_nav.core.dem.errors import DemError
from horizon_nav.core.dem.terrain import Terrain
from horizon_nav.core.frames import body_to_geodetic
from horizon_nav.core.integrity.model import FACE_AWAY_FAULTS
from horizon_nav.core.planning.discriminate import discriminating_heading
from horizon_nav.core.planning.far_view import headings_clear_of_sun, retry_heading
from horizon_nav.core.profile_fit.error_model import NEAR_HORIZON_RESOLUTIONS
from horizon_nav.core.stars.frames import sun_direction_body

log = logging.getLogger(__name__)
F64 = NDArray[np.float64]


def sun_at(terrain: Terrain, p_body: F64, t_ns: int) -> F64:
    """The unit vector towards the Sun (body frame) at ``p_body`` and ``t_ns``."""
    out: F64 = sun_direction_body(t_ns, terrain.body, p_body)
    return out


def headings_away_from_sun(terrain: Terrain, p_body: F64, t_ns: int, step_deg: float = 10.0
                           ) -> F64:  # fmt: skip
    """`core.planning.far_view.headings_clear_of_sun` with the Sun at ``t_ns``."""
    return headings_clear_of_sun(p_body, sun_at(terrain, p_body, t_ns), step_deg)


def guide_next_press(result: dict[str, Any], terrain: Terrain, camera: CameraModel, t_ns: int,
                     prior_body: F64, faced_deg: float | None = None) -> float | None:  # fmt: skip
    """The heading (deg) the next press should face after ``result`` (module docstring),
    also written into ``result["integrity"]``; None when the result needs no other heading or
    no heading helps (logged). ``prior_body``: where the device believes it is; ``faced_deg``:
    the heading the refused press faced (not suggested again)."""
    integrity = result.get("integrity") or {}
    if integrity.get("status") == "ambiguous":
        return _guide_ambiguous(result, integrity, terrain, camera, t_ns)
    if integrity.get("status") == "fault" and integrity.get("fault") in FACE_AWAY_FAULTS:
        return _guide_far(result, integrity, terrain, camera, t_ns, prior_body, faced_deg)
    return None


def _guide_far(result: dict[str, Any], integrity: dict[str, Any], terrain: Terrain,
               camera: CameraModel, t_ns: int, prior_body: F64, faced_deg: float | None
               ) -> float | None:  # fmt: skip
    lat, lon, _h = body_to_geodetic(prior_body, terrain.body)
    model = (result.get("stages") or {}).get("solve", {}).get("error_model") or {}
    resolution = model.get("map_resolution_m")
    limit = None if resolution is None else NEAR_HORIZON_RESOLUTIONS * float(resolution)
    try:
        h = retry_heading(
            terrain, lat_deg=math.degrees(float(lat)), lon_deg=math.degrees(float(lon)),
            camera=camera, min_range_m=limit,
            azimuths_deg=headings_away_from_sun(terrain, prior_body, t_ns),
            avoid_azimuth_deg=faced_deg, sun_dir_body=sun_at(terrain, prior_body, t_ns),
        )  # fmt: skip
    except (ValueError, DemError) as exc:
        log.warning("no heading to suggest for the next press: %s", exc)
        return None
    if h.azimuth_deg is None:
        return None
    integrity["suggested_azimuth_deg"] = h.azimuth_deg
    integrity["suggested_range_m"] = h.median_range_m
    if h.far_enough:
        advice = (f"; press again facing {h.azimuth_deg:.0f}° (the map's horizon there is "
                  f"{h.median_range_m / 1e3:.1f} km away)")  # fmt: skip
    else:
        advice = (f"; no horizon here is as far as the map needs (the farthest, "
                  f"{h.median_range_m / 1e3:.1f} km at {h.azimuth_deg:.0f}°): move to higher, "
                  "open ground and press again")  # fmt: skip
    integrity["reason"] = f"{integrity.get('reason') or 'fault'}{advice}"
    if result.get("reason"):
        result["reason"] = f"{result['reason']}{advice}"
    return h.azimuth_deg


def _guide_ambiguous(result: dict[str, Any], integrity: dict[str, Any], terrain: Terrain,
                     camera: CameraModel, t_ns: int) -> float | None:  # fmt: skip
    hyps = integrity.get("hypotheses") or []
    if len(hyps) < 2:
        return None
    p = np.asarray(result["position_body_m"], dtype=np.float64)
    try:
        d = discriminating_heading(
            terrain, hypotheses_lat_lon_deg=[(h["lat_deg"], h["lon_deg"]) for h in hyps],
            camera=camera, azimuths_deg=headings_away_from_sun(terrain, p, t_ns),
        )  # fmt: skip
    except (ValueError, DemError) as exc:
        log.warning("no heading to tell the hypotheses apart: %s", exc)
        return None
    if d.azimuth_deg is None:
        return None
    integrity["suggested_azimuth_deg"] = d.azimuth_deg
    integrity["separation_px"] = d.separation_px
    integrity["reason"] = (f"the horizon matches the map in {len(hyps)} places; press again "
                           f"facing {d.azimuth_deg:.0f}° to tell them apart")  # fmt: skip
    return d.azimuth_deg
