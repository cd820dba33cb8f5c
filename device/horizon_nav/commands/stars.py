"""``horizon-nav stars``: the star attitude (boresight RA/Dec, roll, field of view) of one
sky image, lost in space. The parser lives here, to keep cli.py a table of contents."""

from __future__ import annotations

import argparse
import json
import math
import sys
import time
from pathlib import Path
from typing import TYPE_CHECKING, Any

import numpy as np

from horizon_nav.core.stars.image_file import read_grey_image

if TYPE_CHECKING:  # the core is imported when the command runs, not for --help
    from horizon_nav.core.camera import CameraModel
    from horizon_nav.core.stars import StarAttitude, StarAttitudeFailed

DESCRIPTION = """\
Identify the stars in one sky image (lost in space: no prior pointing) and fit the camera's
attitude to them, with the focal length fitted too when the stars determine it. Prints the
boresight (the optical axis) in ICRS, the roll, the fitted and the calibrated horizontal
field of view, the stars identified and used, the residual RMS and the 1-sigma attitude
uncertainty.

roll_deg: the position angle of the image's up direction (towards row 0, camera -y) at the
boresight, measured from celestial north through east, in [0, 360). (cedar-solve's and
tetra3's "roll" runs the other way: theirs is 360 - roll_deg.)
fov_deg: the fitted horizontal field of view (left to right image edge); fov_deg_calibrated:
the camera file's (or --fov-deg). sigma_arcsec: 1-sigma rotation about the camera's x
(right), y (down) and z (boresight) axes; x and y are the pointing, z the roll.
residual_rms_arcsec: over the stars used. elapsed_s: the solve (centroids to attitude),
without loading the star pattern database.

The result is refused (exit 1, "ok": false and the reason) unless most of the identified
stars fit one attitude and their residuals agree with the centroid noise. Catalogue
directions are used as they are (no stellar aberration correction: the apparent sky differs
by up to 20 arcsec on Earth).
"""

EPILOG = """\
examples:
  horizon-nav stars sky.tiff --fov-deg 11.4
  horizon-nav stars sky.png --camera camera.json --json

--camera takes the camera file `horizon-nav calibrate` writes (core.camera JSON, or an OpenCV
calibration file); its distortion is undone before identification. --fov-deg assumes a
pinhole with the principal point at the centre. The star pattern database is generated once
per field of view (a few seconds) and cached in $HORIZON_NAV_CACHE or ~/.cache/horizon-nav.
Images: grey or colour (converted to grey), 8 or 16 bit, any format OpenCV reads.
"""


def add_parser(sub: argparse._SubParsersAction[argparse.ArgumentParser], formatter: Any) -> None:
    p = sub.add_parser(
        "stars",
        help="star attitude of one sky image: boresight RA/Dec, roll, field of view",
        formatter_class=formatter,
        description=DESCRIPTION,
        epilog=EPILOG,
    )
    p.add_argument("image", type=Path, metavar="IMAGE", help="sky image")
    cam = p.add_mutually_exclusive_group(required=True)
    cam.add_argument("--camera", type=Path, metavar="FILE", help="camera calibration file")
    cam.add_argument(
        "--fov-deg", type=float, metavar="F", help="horizontal field of view (pinhole camera)"
    )
    p.add_argument("--json", action="store_true", help="print one JSON object on stdout")


def camera_for(image: np.ndarray, camera_file: Path | None, fov_deg: float | None) -> CameraModel:
    """The camera model from the file, or a centred pinhole of ``fov_deg`` at the image size."""
    from horizon_nav.core.camera import CameraModel, CameraModelError

    h, w = image.shape
    if camera_file is not None:
        cam = CameraModel.load(camera_file)
        if (cam.width_px, cam.height_px) != (w, h):
            raise CameraModelError(
                f"camera file {str(camera_file)!r} is for {cam.width_px} x {cam.height_px} px "
                f"images, the image is {w} x {h}: use the calibration of this camera mode"
            )
        return cam
    if fov_deg is None or not 0.0 < fov_deg < 180.0:
        raise ValueError(f"--fov-deg must be in (0, 180), got {fov_deg}")
    return CameraModel.from_fov(width_px=w, height_px=h, hfov_rad=math.radians(fov_deg))


def to_json(
    out: StarAttitude | StarAttitudeFailed, camera: CameraModel, elapsed_s: float
) -> dict[str, Any]:
    """The command's JSON object (see the --help text)."""
    from horizon_nav.core.stars import ARCSEC_PER_RAD, StarAttitude, StarAttitudeFailed

    res: dict[str, Any] = {
        "ok": isinstance(out, StarAttitude),
        "reason": None,
        "ra_deg": None,
        "dec_deg": None,
        "roll_deg": None,
        "fov_deg": None,
        "fov_deg_calibrated": math.degrees(camera.hfov_rad),
        "matched": None,
        "used": None,
        "residual_rms_arcsec": None,
        "sigma_arcsec": None,
        "elapsed_s": elapsed_s,
    }
    if isinstance(out, StarAttitudeFailed):
        res["reason"] = out.reason
        if out.match is not None:
            res["matched"] = out.match.count
        if out.diagnostics is not None:
            res["fov_deg"] = math.degrees(out.diagnostics.fov_rad)
        return res
    res.update(
        ra_deg=math.degrees(out.boresight_ra_rad),
        dec_deg=math.degrees(out.boresight_dec_rad),
        roll_deg=math.degrees(out.roll_rad),
        fov_deg=math.degrees(out.fov_rad),
        matched=out.n_matched,
        used=out.n_used,
        residual_rms_arcsec=out.residual_rms_arcsec,
        sigma_arcsec=(out.sigma_rad * ARCSEC_PER_RAD).tolist(),
    )
    return res


def summary(res: dict[str, Any]) -> str:
    """A readable summary of a successful `to_json` result."""
    sx, sy, sz = res["sigma_arcsec"]
    fov, cal = res["fov_deg"], res["fov_deg_calibrated"]
    focal_pct = 100.0 * (math.tan(math.radians(cal) / 2) / math.tan(math.radians(fov) / 2) - 1)
    return "\n".join(
        [
            f"boresight  RA {res['ra_deg']:.5f} deg, Dec {res['dec_deg']:+.5f} deg (ICRS)",
            f"roll       {res['roll_deg']:.4f} deg (image up, north through east)",
            f"sigma      {sx:.1f} / {sy:.1f} arcsec pointing (x / y), {sz:.1f} arcsec roll",
            f"fov        {fov:.4f} deg fitted, {cal:.4f} deg calibrated "
            f"(focal length {focal_pct:+.2f} % from the calibration)",
            f"stars      {res['used']} used of {res['matched']} identified, "
            f"residual rms {res['residual_rms_arcsec']:.1f} arcsec",
            f"time       {res['elapsed_s']:.2f} s",
        ]
    )


def solve_image(
    image_path: Path, *, camera_file: Path | None, fov_deg: float | None
) -> dict[str, Any]:
    """Read, solve, and return the JSON object."""
    from horizon_nav.commands.terrain_source import cache_dir
    from horizon_nav.core.stars import load_star_database, solve_star_attitude

    image = read_grey_image(image_path)
    camera = camera_for(image, camera_file, fov_deg)
    database = load_star_database(camera, cache_dir())
    t0 = time.perf_counter()
    out = solve_star_attitude(image, camera, database)
    return to_json(out, camera, time.perf_counter() - t0)


def run(args: argparse.Namespace) -> int:
    from horizon_nav.core.stars import StarDatabaseError

    try:
        res = solve_image(args.image, camera_file=args.camera, fov_deg=args.fov_deg)
    except StarDatabaseError as exc:
        print(f"horizon-nav stars: error: {exc}", file=sys.stderr)
        return 2
    if args.json:
        print(json.dumps(res))
    elif res["ok"]:
        print(summary(res))
    if not res["ok"]:
        print(f"horizon-nav stars: no attitude: {res['reason']}", file=sys.stderr)
        return 1
    return 0
