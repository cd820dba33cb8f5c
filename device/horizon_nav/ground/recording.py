"""Capture bundles (and the terrain around them) into a Rerun recording, for ground teams.

The same scene as live: each bundle's result goes through the bridge as the Fix the device
would have published (so the map, the alarms, the EVA plan and the integrity layers are the
live ones), and the bundle adds what only it holds: the truth when simulated, the camera at
the capture pose with its horizon image, the star image, and on the image the observed
horizon and the one predicted at the fix (extracted here when the bundle was never solved).
Everything is on the ``device_time`` timeline (the horizon image's time), in the local ENU
frame at the first bundle's fix, truth or prior (`scene.Origin`). Devices are told apart by
entity path (``devices/<device_id>/...``).

A day of captures is read one bundle at a time (bundle.json first, to order them), so memory
stays that of one bundle; unreadable bundles are listed, not fatal.
"""

from __future__ import annotations

import logging
import math
from collections.abc import Callable
from pathlib import Path
from typing import Any

import numpy as np

from horizon_nav.core.bundle import Bundle, BundleError, read_bundle
from horizon_nav.core.bundle.io import check_bundle_files
from horizon_nav.core.dem.terrain import Terrain
from horizon_nav.core.frames import geodetic_to_body
from horizon_nav.ground.alarms import Limit
from horizon_nav.ground.bridge import Bridge, display_jpeg
from horizon_nav.ground.map_layer import log_map_terrain, log_truth_on_map
from horizon_nav.ground.scene import Origin, log_terrain
from horizon_nav.ground.traverse import Traverse
from horizon_nav.msgs import convert
from horizon_nav.msgs.keys import Stream

log = logging.getLogger(__name__)
Progress = Callable[[int, int], None]
"""(bundles done, bundles in all)."""


def _log_result(bridge: Bridge, bundle: Bundle, seq: int, logged: dict[str, Any]) -> None:
    """The bundle's result as its Fix, through the bridge (fix, ellipsoid, integrity, map,
    alarms, plan); the fix's ENU goes into ``logged``."""
    info, res = bundle.info, bundle.result
    if res is None:
        return
    t_ns = info.horizon.t_ns
    header = convert.make_header(info.device_id, seq, t_ns)
    fix = convert.fix_from_locate_result(res, header=header, t_ns=t_ns, bundle_id=info.bundle_id)
    bridge.log(info.device_id, Stream.FIX, fix)
    if res.get("ok") and bridge.origin is not None:
        logged["fix_enu_m"] = bridge.origin.enu(res["position_body_m"])


def log_bundle(rec: Any, bundle: Bundle, origin: Origin, bridge: Bridge | None = None,
               seq: int = 0) -> dict[str, Any]:  # fmt: skip
    """One capture at its horizon image's time; returns what was logged (for the caller).
    ``bridge``: draws the result (module doc); None draws only what the bundle holds."""
    import rerun as rr

    info = bundle.info
    dev = f"devices/{info.device_id}"
    logged: dict[str, Any] = {"bundle": info.bundle_id}
    if bridge is not None:
        _log_result(bridge, bundle, seq, logged)
    rec.reset_time()
    rec.set_time("device_time", timestamp=info.horizon.t_ns * 1e-9)
    truth = bundle.truth or {}
    cam_pos = None
    if "p_body_m" in truth:
        t = origin.enu(truth["p_body_m"])
        rr.log(f"{dev}/truth", rr.Points3D([t], radii=[2.0], colors=[[230, 60, 60]]), recording=rec)
        log_truth_on_map(lambda e, a: rr.log(e, a, recording=rec), dev, t)
        logged["truth_enu_m"] = t
        cam_pos = t
    elif "fix_enu_m" in logged:
        cam_pos = logged["fix_enu_m"]
    if cam_pos is not None:
        _log_camera(rec, bundle, origin, cam_pos)
    _log_images(rec, bundle, logged)
    return logged


def _log_camera(rec: Any, bundle: Bundle, origin: Origin, cam_pos: Any) -> None:
    import rerun as rr

    dev, cam = f"devices/{bundle.info.device_id}", bundle.info.camera
    R_cb = (bundle.truth or {}).get("R_cam_from_body_horizon") or (bundle.result or {}).get(
        "R_cam_from_body")  # fmt: skip
    if R_cb is not None:
        R_enu_cam = origin.R @ np.asarray(R_cb, dtype=np.float64).T  # cam axes in ENU
        rr.log(f"{dev}/camera", rr.Transform3D(translation=cam_pos, mat3x3=R_enu_cam),
               recording=rec)  # fmt: skip
    else:
        rr.log(f"{dev}/camera", rr.Transform3D(translation=cam_pos), recording=rec)
    rr.log(f"{dev}/camera/image", rr.Pinhole(
        focal_length=[cam.fx_px, cam.fy_px], principal_point=[cam.cx_px, cam.cy_px],
        width=cam.width_px, height=cam.height_px), recording=rec)  # fmt: skip


def _log_images(rec: Any, bundle: Bundle, logged: dict[str, Any]) -> None:
    """The star and horizon images (JPEG) and the horizon points on the latter."""
    import rerun as rr

    from horizon_nav.core.horizon.extract import HorizonExtraction, extract_horizon

    info, res = bundle.info, bundle.result or {}
    dev = f"devices/{info.device_id}"

    rr.log(f"star_images/{info.device_id}", display_jpeg(bundle.star, 99.9), recording=rec)
    rr.log(f"{dev}/camera/image", display_jpeg(bundle.horizon, 99.5), recording=rec)
    hp = res.get("horizon_points")
    if hp is not None:  # what the solve saw, and its prediction at the fix
        uv = np.asarray(hp["observed_uv_px"], dtype=np.float32).reshape(-1, 2)
        pred = np.array(hp.get("predicted_uv_px") or [], dtype=np.float64).reshape(-1, 2)
        pred = pred[np.isfinite(pred).all(axis=1)]
        if pred.size:
            rr.log(f"{dev}/camera/image/predicted",
                   rr.Points2D(pred.astype(np.float32), radii=[1.0], colors=[[0, 190, 255]]),
                   recording=rec)  # fmt: skip
            logged["predicted_points"] = int(pred.shape[0])
    else:  # an unsolved bundle: extract here
        ext = extract_horizon(bundle.horizon, camera=info.camera)
        uv = (np.asarray(ext.uv_px, dtype=np.float32) if isinstance(ext, HorizonExtraction)
              else np.zeros((0, 2), np.float32))  # fmt: skip
    if uv.size:
        rr.log(f"{dev}/camera/image/observed", rr.Points2D(uv, radii=[1.0],
                                                           colors=[[255, 200, 0]]),
               recording=rec)  # fmt: skip
        logged["observed_points"] = int(uv.shape[0])


def bundle_dirs(paths: list[Path]) -> list[Path]:
    """Bundle directories, given as themselves or as folders holding them."""
    dirs: list[Path] = []
    for p in map(Path, paths):
        if (p / "bundle.json").exists():
            dirs.append(p)
        elif p.is_dir():
            dirs.extend(sorted(q for q in p.iterdir() if (q / "bundle.json").exists()))
        else:
            raise FileNotFoundError(f"{p}: not a bundle or a folder of bundles")
    return dirs


def _anchor(first: Bundle, terrain: Terrain | None) -> Origin:
    """The scene's frame: the first bundle's fix, else its truth, else its prior."""
    from horizon_nav.core.bodies import EARTH, MOON

    anchor = (first.result or {}).get("position_body_m") or (first.truth or {}).get("p_body_m")
    if anchor is None:
        pr = first.info.prior
        body = terrain.body if terrain is not None else MOON if first.info.body == "moon" else EARTH
        anchor = geodetic_to_body(math.radians(pr.lat_deg), math.radians(pr.lon_deg), 0.0, body)
    return Origin(np.asarray(anchor, dtype=np.float64))


def _ordered(paths: list[Path], broken: list[str]) -> list[tuple[int, Path]]:
    """(horizon time, directory) of every bundle whose bundle.json reads, oldest first."""
    found = []
    for d in bundle_dirs(paths):
        try:
            found.append((check_bundle_files(d).horizon.t_ns, d))
        except BundleError as exc:
            broken.append(f"{d}: {exc}")
    return sorted(found)


def _static_layers(rec: Any, origin: Origin, first: Bundle, terrain: Terrain | None,
                   plan: list[dict[str, Any]] | None) -> tuple[int, int]:  # fmt: skip
    """Terrain mesh, map hillshade and planner layer; (triangles, plan sites)."""
    from horizon_nav.ground.plan_layer import body_of_position, log_plan

    triangles = 0
    if terrain is not None:
        pr = first.info.prior
        triangles = log_terrain(rec, terrain, origin, lat_deg=pr.lat_deg, lon_deg=pr.lon_deg)
        log_map_terrain(rec, terrain, origin)
    sites = 0 if not plan else log_plan(rec, plan, origin, body_of_position(origin.p0), terrain)
    return triangles, sites


def bundles_to_rrd(
    paths: list[Path],
    out: Path,
    *,
    terrain: Terrain | None = None,
    application_id: str = "horizon-nav-ground",
    plan: list[dict[str, Any]] | None = None,
    limits: list[Limit] | None = None,
    traverse: Traverse | None = None,
    progress: Progress | None = None,
) -> dict[str, Any]:
    """Read every bundle under ``paths`` (bundle directories or folders of them), write the
    recording to ``out``. Unreadable bundles are listed in the result, not fatal."""
    import rerun as rr

    from horizon_nav.ground.blueprint import ground_blueprint

    broken: list[str] = []
    ordered = _ordered(paths, broken)
    first = None
    while ordered and first is None:  # the first bundle that reads whole anchors the scene
        try:
            first = read_bundle(ordered[0][1])
        except BundleError as exc:
            broken.append(f"{ordered.pop(0)[1]}: {exc}")
    if first is None:
        raise BundleError(f"no readable capture bundle in {', '.join(map(str, paths))}"
                          + (f" ({len(broken)} broken)" if broken else ""))  # fmt: skip
    origin = _anchor(first, terrain)
    rec = rr.RecordingStream(application_id)
    out.parent.mkdir(parents=True, exist_ok=True)
    rec.save(str(out), default_blueprint=ground_blueprint(window_s=None))
    triangles, plan_sites = _static_layers(rec, origin, first, terrain, plan)
    now = [0.0]
    bridge = Bridge(rec, limits=limits, traverse=traverse, clock=lambda: now[0], window_s=None)
    bridge.origin = origin
    logged = []
    for k, (t_ns, d) in enumerate(ordered):
        try:
            b = first if k == 0 else read_bundle(d)
        except BundleError as exc:
            broken.append(f"{d}: {exc}")
            continue
        now[0] = t_ns * 1e-9  # the ground "hears" each capture at its time
        logged.append(log_bundle(rec, b, origin, bridge, seq=k))
        bridge.tick()
        if progress is not None:
            progress(k + 1, len(ordered))
    rec.flush()
    rec.disconnect()  # finish the file
    return {"recording": str(out), "bundles": len(logged), "broken": broken,
            "terrain_triangles": triangles, "plan_sites": plan_sites, "logged": logged,
            "alarms_showing": bridge.supervisor.board.active}  # fmt: skip
