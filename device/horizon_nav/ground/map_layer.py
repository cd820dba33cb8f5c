"""The ground station's map: a top-down view of the site in metres east and north of the
scene's origin (`recording.Origin`), for the flight-control room's question "where is each
crew member, and how sure is that".

Map coordinates are ``(east, -north)``: Rerun's 2-D views put +y down, so negating north puts
north at the top of the screen. Entities:

- ``map/terrain``: the DEM's hillshade as an image, placed in metres by a ``Transform3D``
  (static); ``map/scale``: a scale bar with its length (static);
- ``map/plan/...``: the planner's layer (`plan_layer`); ``map/traverse/...``: the EVA plan
  (`traverse`);
- per device ``map/devices/<id>/``: ``track`` (the EKF), ``fix`` (labelled with its name and
  age), ``sigma`` (the 1- and 2-sigma ellipses), ``hpl`` (the protection level's circle,
  coloured by integrity status), ``heading`` (the camera's azimuth), ``truth`` (simulated).
"""

from __future__ import annotations

import math
from collections.abc import Callable
from typing import TYPE_CHECKING, Any

import numpy as np
from numpy.typing import ArrayLike, NDArray

from horizon_nav.core.bodies import Body
from horizon_nav.core.dem.terrain import Terrain
from horizon_nav.core.frames import body_to_geodetic
from horizon_nav.core.raytrace import terrain_heights
from horizon_nav.ground.integrity_layer import hpl_ring

if TYPE_CHECKING:
    from horizon_nav.ground.scene import Origin

F64 = NDArray[np.float64]
Emit = Callable[[str, Any], None]
"""(entity path, archetype) -> logged on the caller's timeline."""

FIX_GREEN, TRUTH_RED, TRACK_WHITE = [40, 200, 80], [230, 60, 60], [255, 255, 255]
HEADING_BLUE = [0, 190, 255]
# One colour per device (track, fix, ellipses), in the order the ground first hears them.
DEVICE_COLOURS = ([255, 170, 40], [80, 200, 255], [230, 110, 255], [120, 240, 120],
                  [255, 110, 110], [250, 250, 120])  # fmt: skip
# Negative radii are screen points: a line stays visible however far the map is zoomed out.
LINE_PX, POINT_PX = [-1.5], [-5.0]


def device_colour(index: int) -> list[int]:
    return list(DEVICE_COLOURS[index % len(DEVICE_COLOURS)])


# Draw order: the hillshade below the layers, the fix above its ellipses.
ORDER_TERRAIN, ORDER_LAYER, ORDER_DEVICE, ORDER_FIX = -10.0, 0.0, 5.0, 10.0


def to_map(p_enu: ArrayLike) -> F64:
    """(..., 3) or (..., 2) ENU metres -> (..., 2) map coordinates (east, -north)."""
    p = np.asarray(p_enu, dtype=np.float64)
    out: F64 = np.stack([p[..., 0], -p[..., 1]], axis=-1)
    return out


def hillshade(height_m: F64, cell_m: float, *, azimuth_deg: float = 315.0,
              altitude_deg: float = 45.0,
              exaggeration: float = 3.0) -> NDArray[np.uint8]:  # fmt: skip
    """RGB hillshade of a north-up grid (row 0 north), lit from ``azimuth_deg``, slopes
    exaggerated (mare plains are gentle); holes grey."""
    z = exaggeration * np.where(np.isfinite(height_m), height_m, np.nanmean(height_m))
    dz_dn, dz_de = np.gradient(z, cell_m)
    dz_dn = -dz_dn  # rows run southward
    az, alt = math.radians(azimuth_deg), math.radians(altitude_deg)
    light = np.array([math.sin(az) * math.cos(alt), math.cos(az) * math.cos(alt), math.sin(alt)])
    norm = np.sqrt(1.0 + dz_de**2 + dz_dn**2)
    shade = np.clip((-dz_de * light[0] - dz_dn * light[1] + light[2]) / norm, 0.0, 1.0)
    grey = (30 + 160 * shade).astype(np.uint8)  # mid-grey: light tracks and labels stand out
    rgb = np.stack([grey, grey, (grey * 0.95).astype(np.uint8)], axis=-1)
    rgb[~np.isfinite(height_m)] = 90
    return rgb


def _grid_heights(terrain: Terrain, origin: Origin, body: Body, radius_m: float,
                  cells: int) -> tuple[F64, float]:  # fmt: skip
    """Heights on a north-up ENU grid of ``cells`` x ``cells`` over +-``radius_m``."""
    cell = 2.0 * radius_m / cells
    c = (np.arange(cells) + 0.5) * cell - radius_m
    E, N = np.meshgrid(c, -c)  # row 0 is the north edge
    enu = np.stack([E, N, np.zeros_like(E)], axis=-1)
    p = origin.p0 + enu @ origin.R  # ENU -> body (R is orthonormal)
    lat, lon, _h = body_to_geodetic(p, body)
    h, covered = terrain_heights(terrain, lat, lon)
    return np.where(covered, h, np.nan), cell


def log_map_terrain(rec: Any, terrain: Terrain, origin: Origin, *, radius_m: float = 12_000.0,
                    cells: int = 480) -> int:  # fmt: skip
    """The hillshade and a scale bar (static). Returns the image's pixel count (0 when the
    DEM has no heights there)."""
    import rerun as rr

    h, cell = _grid_heights(terrain, origin, terrain.body, radius_m, cells)
    if not np.isfinite(h).any():
        return 0
    rr.log("map/terrain", rr.Transform3D(translation=[-radius_m, -radius_m, 0.0],
                                         scale=[cell, cell, 1.0]), static=True,
           recording=rec)  # fmt: skip
    rr.log("map/terrain", rr.Image(hillshade(h, cell), draw_order=ORDER_TERRAIN), static=True,
           recording=rec)  # fmt: skip
    log_scale_bar(rec, radius_m)
    return int(h.size)


def log_scale_bar(rec: Any, radius_m: float) -> None:
    """A bar of a round length (a fifth of the map or less) in the bottom-left corner."""
    import rerun as rr

    length = 10 ** math.floor(math.log10(0.4 * radius_m))
    length *= 5 if 5 * length <= 0.4 * radius_m else 2 if 2 * length <= 0.4 * radius_m else 1
    x0, y0 = -0.9 * radius_m, 0.9 * radius_m
    label = f"{length / 1000:g} km" if length >= 1000 else f"{length:g} m"
    rr.log("map/scale", rr.LineStrips2D([[[x0, y0], [x0 + length, y0]]], radii=[-2.0],
                                        colors=[[255, 255, 255]], labels=[label],
                                        draw_order=ORDER_FIX), static=True,
           recording=rec)  # fmt: skip


def ellipse(centre_en: ArrayLike, cov_en: ArrayLike, k: float, n: int = 72) -> F64:
    """(n + 1, 2) ENU east/north points of the k-sigma ellipse of a 2x2 covariance (closed)."""
    c = np.asarray(cov_en, dtype=np.float64)[:2, :2]
    w, V = np.linalg.eigh(0.5 * (c + c.T))
    t = np.linspace(0.0, 2.0 * math.pi, n + 1)
    unit = np.stack([np.cos(t), np.sin(t)], axis=1) * (k * np.sqrt(np.maximum(w, 0.0)))
    pts: F64 = np.asarray(centre_en, dtype=np.float64)[:2] + unit @ V.T
    pts[-1] = pts[0]
    return pts


def camera_azimuth_deg(R_cam_from_body: ArrayLike, origin: Origin) -> float:
    """The camera's boresight azimuth, degrees clockwise from north, in the origin's ENU."""
    R = np.asarray(R_cam_from_body, dtype=np.float64).reshape(3, 3)
    b = origin.R @ (R.T @ np.array([0.0, 0.0, 1.0]))
    return math.degrees(math.atan2(b[0], b[1])) % 360.0


def log_fix_on_map(emit: Emit, dev: str, p_enu: ArrayLike, *, cov_enu: ArrayLike | None,
                   label: str, hpl_m: float | None = None, hpl_colour: Any = None,
                   heading_deg: float | None = None, colour: Any = None) -> None:  # fmt: skip
    """A fix: its point and label, 1- and 2-sigma ellipses, HPL circle and heading arrow.
    A part without data is cleared, so nothing of an older fix stays standing."""
    import rerun as rr

    base = f"map/devices/{dev.removeprefix('devices/')}"
    c = colour or FIX_GREEN
    p = np.asarray(p_enu, dtype=np.float64)
    emit(f"{base}/fix", rr.Points2D(to_map(p[None]), radii=POINT_PX, colors=[c], labels=[label],
                                    draw_order=ORDER_FIX))  # fmt: skip
    if cov_enu is not None:
        rings = [to_map(ellipse(p, cov_enu, k)) for k in (1.0, 2.0)]
        emit(f"{base}/sigma", rr.LineStrips2D(rings, colors=[c, c], radii=LINE_PX,
                                              draw_order=ORDER_DEVICE))  # fmt: skip
    else:
        emit(f"{base}/sigma", rr.Clear(recursive=False))
    if hpl_m is not None and math.isfinite(hpl_m):
        ring = hpl_ring(p, hpl_m)
        emit(f"{base}/hpl", rr.LineStrips2D([to_map(ring)], colors=[hpl_colour or FIX_GREEN],
                                            radii=LINE_PX, draw_order=ORDER_DEVICE))  # fmt: skip
    else:
        emit(f"{base}/hpl", rr.Clear(recursive=False))
    if heading_deg is not None:
        a = math.radians(heading_deg)
        length = max(150.0, 3.0 * (hpl_m or 0.0))
        vec = [[length * math.sin(a), -length * math.cos(a)]]  # map y is south
        arrow = rr.Arrows2D(origins=to_map(p[None]), vectors=vec, colors=[HEADING_BLUE],
                            radii=LINE_PX, draw_order=ORDER_DEVICE)  # fmt: skip
        emit(f"{base}/heading", arrow)


def log_fix_label(emit: Emit, dev: str, label: str) -> None:
    """Only the fix's label (its age changes; the point does not)."""
    import rerun as rr

    base = f"map/devices/{dev.removeprefix('devices/')}"
    emit(f"{base}/fix", rr.Points2D.from_fields(labels=[label]))


def log_track_on_map(emit: Emit, dev: str, track_enu: ArrayLike, colour: Any = None) -> None:
    import rerun as rr

    pts = to_map(np.asarray(track_enu, dtype=np.float64).reshape(-1, 3))
    emit(f"map/devices/{dev.removeprefix('devices/')}/track",
         rr.LineStrips2D([pts], colors=[colour or TRACK_WHITE], radii=LINE_PX,
                         draw_order=ORDER_DEVICE))  # fmt: skip


def log_truth_on_map(emit: Emit, dev: str, p_enu: ArrayLike) -> None:
    import rerun as rr

    p = np.asarray(p_enu, dtype=np.float64)[None]
    emit(f"map/devices/{dev.removeprefix('devices/')}/truth",
         rr.Points2D(to_map(p), radii=POINT_PX, colors=[TRUTH_RED], labels=["truth"],
                     draw_order=ORDER_FIX))  # fmt: skip


def age_text(age_s: float) -> str:
    """'12 s', '4 min', '2.5 h' ago."""
    if age_s < 90:
        return f"{max(age_s, 0.0):.0f} s ago"
    if age_s < 5400:
        return f"{age_s / 60:.0f} min ago"
    return f"{age_s / 3600:.1f} h ago"
