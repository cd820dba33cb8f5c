"""Capture bundles (and the terrain around them) into a Rerun recording, for ground teams.

Everything is drawn in one local metric frame: east-north-up in metres at ``origin`` (the
first bundle's fix or prior), so the DEM mesh, the fixes with their 3-sigma ellipsoids, the
truth and the camera share an axis system Rerun can orbit. Per bundle, on the ``capture``
timeline (UTC): the fix, the truth when simulated, the camera (a pinhole at the capture pose
when the attitude is known) with its horizon image, and on it the observed horizon and the
one predicted at the fix (from the bundle's result; extracted here when the bundle was never
solved). Devices are told apart by entity path (``devices/<device_id>/...``).
"""

from __future__ import annotations

import logging
import math
from pathlib import Path
from typing import Any

import numpy as np
from numpy.typing import NDArray

from horizon_nav.core.bundle import Bundle, BundleError, read_bundle
from horizon_nav.core.dem.terrain import Terrain
from horizon_nav.core.frames import R_enu_from_body_radial, geodetic_to_body
from horizon_nav.core.raytrace import terrain_heights

log = logging.getLogger(__name__)
F64 = NDArray[np.float64]


class Origin:
    """The local ENU frame: ``enu(p_body)`` -> metres east, north, up of ``p0``."""

    def __init__(self, p0_body: F64) -> None:
        self.p0 = np.asarray(p0_body, dtype=np.float64)
        self.R = R_enu_from_body_radial(self.p0)

    def enu(self, p_body: Any) -> F64:
        out: F64 = (np.asarray(p_body, dtype=np.float64) - self.p0) @ self.R.T
        return out


def log_terrain(
    rec: Any,
    terrain: Terrain,
    origin: Origin,
    *,
    lat_deg: float,
    lon_deg: float,
    radius_m: float = 20_000.0,
    cells: int = 160,
) -> int:
    """A decimated, hill-shaded mesh of the DEM around the site (static). Returns the number
    of triangles."""
    import rerun as rr

    r = float(terrain.body.mean_radius_m)
    d_lat = math.degrees(radius_m / r)
    d_lon = d_lat / max(math.cos(math.radians(lat_deg)), 1e-6)
    lat = np.radians(np.linspace(lat_deg - d_lat, lat_deg + d_lat, cells))
    lon = np.radians(np.linspace(lon_deg - d_lon, lon_deg + d_lon, cells))
    LAT, LON = np.meshgrid(lat, lon, indexing="ij")
    h, covered = terrain_heights(terrain, LAT.ravel(), LON.ravel())
    h = np.where(covered & np.isfinite(h), h, np.nan)
    if not np.isfinite(h).any():
        raise ValueError("the DEM has no heights around the bundles' site")
    h = np.where(np.isfinite(h), h, np.nanmin(h))
    p = np.stack(
        [
            geodetic_to_body(a, b, c, terrain.body)
            for a, b, c in zip(LAT.ravel(), LON.ravel(), h, strict=True)
        ]
    )
    v = origin.enu(p)
    k = np.arange(cells * cells).reshape(cells, cells)
    a, b, c, d = k[:-1, :-1].ravel(), k[:-1, 1:].ravel(), k[1:, :-1].ravel(), k[1:, 1:].ravel()
    tri = np.concatenate([np.stack([a, c, b], 1), np.stack([b, c, d], 1)])
    z = v[:, 2].reshape(cells, cells)
    gy, gx = np.gradient(z, 2 * radius_m / cells)
    shade = np.clip(0.5 + 0.5 * (-(gx - gy) / np.sqrt(1 + gx**2 + gy**2)), 0.0, 1.0).ravel()
    colors = (np.stack([shade, shade, shade * 0.95], 1) * 255).astype(np.uint8)
    rr.log(
        "terrain",
        rr.Mesh3D(
            vertex_positions=v.astype(np.float32), triangle_indices=tri, vertex_colors=colors
        ),
        static=True,
        recording=rec,
    )
    return int(tri.shape[0])


def _ellipsoid(cov_enu: F64) -> tuple[F64, F64]:
    """(half sizes at 3 sigma, xyzw quaternion of the principal axes)."""
    from scipy.spatial.transform import Rotation

    w, V = np.linalg.eigh(0.5 * (cov_enu + cov_enu.T))
    if np.linalg.det(V) < 0:
        V[:, 0] *= -1
    q = Rotation.from_matrix(V).as_quat()
    return 3.0 * np.sqrt(np.maximum(w, 0.0)), q


def _log_result(rec: Any, bundle: Bundle, origin: Origin, logged: dict[str, Any]) -> None:
    """The bundle's result: the fix with its ellipsoid, sigma, stars matched and integrity
    (`integrity_layer`), or why there is none; the fix's ENU goes into ``logged``."""
    import rerun as rr

    from horizon_nav.core.bodies import EARTH, MOON
    from horizon_nav.ground.integrity_layer import hypotheses_enu, log_integrity

    info, res = bundle.info, bundle.result or {}
    dev = f"devices/{info.device_id}"

    def emit(entity: str, archetype: Any) -> None:
        rr.log(entity, archetype, recording=rec)

    integrity = res.get("integrity")
    if not res.get("ok"):
        title = f"{info.bundle_id}: no fix: {res.get('reason')}"
        if integrity is not None:
            log_integrity(emit, dev, integrity, title=title)
        else:
            emit(f"{dev}/log", rr.TextLog(title))
        return
    p = origin.enu(res["position_body_m"])
    emit(f"{dev}/fix", rr.Points3D([p], radii=[2.0], colors=[[40, 200, 80]],
                                   labels=[info.bundle_id]))  # fmt: skip
    cov = res.get("covariance_enu_m2")
    if cov is not None:
        half, q = _ellipsoid(np.asarray(cov, dtype=np.float64))
        emit(f"{dev}/fix/ellipsoid", rr.Ellipsoids3D(
            centers=[p], half_sizes=[half], quaternions=[q], colors=[[40, 200, 80]]))  # fmt: skip
        sigma = math.sqrt(max(float(np.trace(np.asarray(cov)[:2, :2])), 0.0))
        emit(f"{dev}/sigma_horizontal_m", rr.Scalars(sigma))
    stars = (res.get("stages") or {}).get("stars") or {}
    if "matched" in stars:
        emit(f"{dev}/stars_matched", rr.Scalars(float(stars["matched"])))
    hyps = None
    if integrity is not None and integrity.get("hypotheses") and res.get("height_m") is not None:
        body = MOON if info.body == "moon" else EARTH
        hyps = hypotheses_enu(integrity, origin, body, float(res["height_m"]))
    log_integrity(emit, dev, integrity, title=f"{info.bundle_id}: fix", centre_enu=p,
                  hypotheses=hyps)  # fmt: skip
    logged["fix_enu_m"] = p


def log_bundle(rec: Any, bundle: Bundle, origin: Origin) -> dict[str, Any]:
    """One capture on the ``capture`` timeline; returns what was logged (for the caller)."""
    import rerun as rr

    from horizon_nav.core.horizon.extract import HorizonExtraction, extract_horizon

    info = bundle.info
    dev = f"devices/{info.device_id}"
    rec.set_time("capture", timestamp=info.horizon.t_ns * 1e-9)
    logged: dict[str, Any] = {"bundle": info.bundle_id}
    res = bundle.result or {}
    _log_result(rec, bundle, origin, logged)
    truth = bundle.truth or {}
    cam_pos = None
    if "p_body_m" in truth:
        t = origin.enu(truth["p_body_m"])
        rr.log(f"{dev}/truth", rr.Points3D([t], radii=[2.0], colors=[[230, 60, 60]]), recording=rec)
        logged["truth_enu_m"] = t
        cam_pos = t
    elif "fix_enu_m" in logged:
        cam_pos = logged["fix_enu_m"]
    cam = info.camera
    if cam_pos is not None:
        R_cb = truth.get("R_cam_from_body_horizon") or res.get("R_cam_from_body")
        if R_cb is not None:
            R_enu_cam = origin.R @ np.asarray(R_cb, dtype=np.float64).T  # cam axes in ENU
            rr.log(
                f"{dev}/camera",
                rr.Transform3D(translation=cam_pos, mat3x3=R_enu_cam),
                recording=rec,
            )
        else:
            rr.log(f"{dev}/camera", rr.Transform3D(translation=cam_pos), recording=rec)
        rr.log(
            f"{dev}/camera/image",
            rr.Pinhole(
                focal_length=[cam.fx_px, cam.fy_px],
                principal_point=[cam.cx_px, cam.cy_px],
                width=cam.width_px,
                height=cam.height_px,
            ),
            recording=rec,
        )
    star = bundle.star
    s_scale = float(np.percentile(star, 99.9)) or 1.0
    star8 = (np.clip(star / s_scale, 0, 1) * 255).astype(np.uint8)
    rr.log(f"star_images/{info.device_id}", rr.Image(star8), recording=rec)
    img = bundle.horizon
    scale = float(np.percentile(img, 99.5)) or 1.0
    rr.log(
        f"{dev}/camera/image",
        rr.Image((np.clip(img / scale, 0, 1) * 255).astype(np.uint8)),
        recording=rec,
    )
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
        ext = extract_horizon(img, camera=cam)
        uv = (np.asarray(ext.uv_px, dtype=np.float32) if isinstance(ext, HorizonExtraction)
              else np.zeros((0, 2), np.float32))  # fmt: skip
    if uv.size:
        rr.log(
            f"{dev}/camera/image/observed",
            rr.Points2D(uv, radii=[1.0], colors=[[255, 200, 0]]),
            recording=rec,
        )
        logged["observed_points"] = int(uv.shape[0])
    return logged


def bundles_to_rrd(
    paths: list[Path],
    out: Path,
    *,
    terrain: Terrain | None = None,
    application_id: str = "horizon-nav-ground",
    plan: list[dict[str, Any]] | None = None,
) -> dict[str, Any]:
    """Read every bundle under ``paths`` (bundle directories or folders of them), write the
    recording to ``out``. Unreadable bundles are listed in the result, not fatal."""
    import rerun as rr

    dirs: list[Path] = []
    for p in paths:
        p = Path(p)
        if (p / "bundle.json").exists():
            dirs.append(p)
        elif p.is_dir():
            dirs.extend(sorted(q for q in p.iterdir() if (q / "bundle.json").exists()))
        else:
            raise FileNotFoundError(f"{p}: not a bundle or a folder of bundles")
    bundles, broken = [], []
    for d in dirs:
        try:
            bundles.append(read_bundle(d))
        except BundleError as exc:
            broken.append(f"{d}: {exc}")
    if not bundles:
        raise BundleError(
            f"no readable capture bundle in {', '.join(map(str, paths))}"
            + (f" ({len(broken)} broken)" if broken else "")
        )
    bundles.sort(key=lambda b: b.info.horizon.t_ns)
    first = bundles[0]
    anchor = (first.result or {}).get("position_body_m") or (first.truth or {}).get("p_body_m")
    if anchor is None:
        pr = first.info.prior
        body = terrain.body if terrain is not None else None
        if body is None:
            from horizon_nav.core.bodies import EARTH, MOON

            body = MOON if first.info.body == "moon" else EARTH
        anchor = geodetic_to_body(math.radians(pr.lat_deg), math.radians(pr.lon_deg), 0.0, body)
    origin = Origin(np.asarray(anchor, dtype=np.float64))
    from horizon_nav.ground.blueprint import ground_blueprint

    rec = rr.RecordingStream(application_id)
    out.parent.mkdir(parents=True, exist_ok=True)
    devices = list(dict.fromkeys(b.info.device_id for b in bundles))
    rec.save(str(out), default_blueprint=ground_blueprint(devices, timeline="capture"))
    triangles = 0
    if terrain is not None:
        pr = first.info.prior
        triangles = log_terrain(rec, terrain, origin, lat_deg=pr.lat_deg, lon_deg=pr.lon_deg)
    plan_sites = 0
    if plan:
        from horizon_nav.ground.plan_layer import body_of_position, log_plan

        plan_sites = log_plan(rec, plan, origin, body_of_position(origin.p0), terrain)
    logged = [log_bundle(rec, b, origin) for b in bundles]
    rec.flush()
    rec.disconnect()  # finish the file
    return {
        "recording": str(out),
        "bundles": len(logged),
        "broken": broken,
        "terrain_triangles": triangles,
        "plan_sites": plan_sites,
        "logged": logged,
    }
