"""``horizon-nav calibrate``: camera calibration from chessboard / ChArUco images (OpenCV),
writing the camera file the device loads. The parser lives here, to keep cli.py a table of
contents."""

from __future__ import annotations

import argparse
import json
import math
import sys
import tempfile
from pathlib import Path
from typing import Any

EPILOG = """\
examples:
  # a printed chessboard of 10 x 7 squares (9 x 6 inner corners), 25 mm squares
  horizon-nav calibrate views/*.png --board chessboard --cols 10 --rows 7 --square-mm 25 \\
      --out camera.json --plot calib.png
  # a ChArUco board (OpenCV's default dictionary here: DICT_5X5_100)
  horizon-nav calibrate views/*.png --board charuco --cols 10 --rows 7 --square-mm 25 \\
      --marker-mm 18 --out camera.json --json
  # self-test: render 14 views through a known camera, calibrate, compare
  horizon-nav calibrate --selftest --board charuco --out /tmp/camera.json

Take 12-20 views: the board tilted 30-45 deg in different directions, at several distances,
filling the corners of the image too (distortion is largest there). Use the camera mode
(resolution, binning) the device will run; the file is for that image size. Then set
`[camera] calibration = "camera.json"` in the device config.
"""

SELFTEST_TOLERANCES = {"focal_rel": 0.005, "principal_px": 2.0, "rms_px": 0.3}


def add_parser(sub: argparse._SubParsersAction[argparse.ArgumentParser], formatter: Any) -> None:
    p = sub.add_parser(
        "calibrate",
        help="calibrate the camera from chessboard / ChArUco images -> the device's camera file",
        formatter_class=formatter,
        description="Find the board in every image, run OpenCV's calibrateCamera (pinhole, "
        "zero skew, k1 k2 p1 p2 [k3]) and write the Horizon Nav camera file (core.camera "
        "JSON). Prints the intrinsics with their 1-sigma, the overall and per-image "
        "reprojection RMS, and the images skipped (board not found) with the reason.",
        epilog=EPILOG,
    )
    p.add_argument("images", nargs="*", type=Path, metavar="IMAGE", help="board images")
    p.add_argument("--board", choices=["chessboard", "charuco"], required=True)
    p.add_argument("--cols", type=int, default=10, help="squares across the board")
    p.add_argument("--rows", type=int, default=7, help="squares down the board")
    p.add_argument("--square-mm", type=float, default=25.0, help="square side")
    p.add_argument(
        "--marker-mm",
        type=float,
        default=None,
        help="ChArUco marker side (default 0.72 x --square-mm)",
    )
    p.add_argument("--dictionary", default="DICT_5X5_100", help="ChArUco ArUco dictionary")
    p.add_argument("--k3", action="store_true", help="also fit k3 (wide-angle lenses)")
    p.add_argument(
        "--max-view-rms",
        type=float,
        default=None,
        metavar="PX",
        help="drop views with a larger reprojection RMS, then calibrate again",
    )
    p.add_argument("--out", required=True, type=Path, metavar="FILE", help="camera file (JSON)")
    p.add_argument("--plot", type=Path, metavar="PNG", help="per-image RMS and coverage plot")
    p.add_argument("--json", action="store_true", help="print the result as one JSON object")
    p.add_argument(
        "--selftest",
        action="store_true",
        help="render views through a known camera and calibrate those",
    )


def _board(args: argparse.Namespace) -> Any:
    from horizon_nav.calibration.boards import BoardSpec

    marker = args.marker_mm
    if args.board == "charuco" and marker is None:
        marker = round(0.72 * args.square_mm, 3)
    return BoardSpec(
        kind=args.board,
        cols=args.cols,
        rows=args.rows,
        square_mm=args.square_mm,
        marker_mm=marker if args.board == "charuco" else None,
        dictionary=args.dictionary,
    )


def write_plot(result: Any, path: Path) -> None:
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    cam = result.camera
    fig, (ax1, ax2) = plt.subplots(1, 2, figsize=(12, 4.5))
    names = [Path(v.name).name for v in result.views]
    rms = [v.rms_px if v.rms_px is not None else 0.0 for v in result.views]
    colours = [
        "tab:blue" if v.used else ("tab:orange" if v.found else "tab:red") for v in result.views
    ]
    ax1.bar(range(len(rms)), rms, color=colours)
    ax1.axhline(result.rms_px, color="k", lw=0.8, ls="--", label=f"overall {result.rms_px:.3f} px")
    ax1.set_xticks(range(len(rms)), names, rotation=70, fontsize=7)
    ax1.set_ylabel("reprojection RMS (px)")
    ax1.set_title("per image (red: board not found, orange: dropped)")
    ax1.legend()
    for v in result.views:
        if v.image_points is not None:
            ax2.plot(
                v.image_points[:, 0], v.image_points[:, 1], ".", ms=2, alpha=0.8 if v.used else 0.2
            )
    ax2.set_xlim(-0.5, cam.width_px - 0.5)
    ax2.set_ylim(cam.height_px - 0.5, -0.5)
    ax2.set_aspect("equal")
    ax2.set_title(f"coverage: corners in {cam.width_px} x {cam.height_px} px")
    fig.tight_layout()
    path.parent.mkdir(parents=True, exist_ok=True)
    fig.savefig(path, dpi=110)
    plt.close(fig)


def _summary(result: Any, out: Path) -> str:
    c, s = result.camera, result.std
    d = c.distortion
    lines = [
        f"board     {result.board.describe()}",
        f"views     {len(result.used_views)} used of {len(result.views)}",
        f"fx, fy    {c.fx_px:.2f} +- {s.get('fx_px', math.nan):.2f}, "
        f"{c.fy_px:.2f} +- {s.get('fy_px', math.nan):.2f} px",
        f"cx, cy    {c.cx_px:.2f} +- {s.get('cx_px', math.nan):.2f}, "
        f"{c.cy_px:.2f} +- {s.get('cy_px', math.nan):.2f} px",
        f"k1 k2 k3  {d.k1:.5f} {d.k2:.5f} {d.k3:.5f}",
        f"p1 p2     {d.p1:.6f} {d.p2:.6f}",
        f"rms       {result.rms_px:.3f} px",
    ]
    for v in result.views:
        if v.used:
            lines.append(f"  {v.name}: {v.n_points} corners, rms {v.rms_px:.3f} px")
        else:
            lines.append(f"  {v.name}: skipped: {v.reason}")
    lines.append(f"wrote     {out}")
    return "\n".join(lines)


def _selftest(args: argparse.Namespace, board: Any) -> tuple[list[Path], Any, Path]:
    from horizon_nav.calibration.render import reference_camera, render_set

    truth = reference_camera()
    tmp = Path(tempfile.mkdtemp(prefix="horizon-nav-calib-"))
    return render_set(tmp, truth, board, 14, seed=0), truth, tmp


def run(args: argparse.Namespace) -> int:
    from horizon_nav.calibration.boards import CalibrationError
    from horizon_nav.calibration.calibrate import CalibrationOptions, calibrate_images

    board = _board(args)
    truth = None
    images = list(args.images)
    if args.selftest:
        if images:
            raise CalibrationError("--selftest renders its own images; pass no IMAGE arguments")
        images, truth, tmp = _selftest(args, board)
        print(f"selftest: rendered {len(images)} views in {tmp}", file=sys.stderr)
    elif not images:
        raise CalibrationError(
            "no images given: pass the board images (e.g. views/*.png), or --selftest"
        )
    options = CalibrationOptions(fix_k3=not args.k3, max_view_rms_px=args.max_view_rms)
    result = calibrate_images(images, board, options)
    args.out.parent.mkdir(parents=True, exist_ok=True)
    result.camera.save(args.out)
    if args.plot:
        write_plot(result, args.plot)
    status = 0
    out: dict[str, Any] = {"out": str(args.out), **result.to_json()}
    if truth is not None:
        c = result.camera
        check = {
            "fx_rel_error": abs(c.fx_px / truth.fx_px - 1.0),
            "fy_rel_error": abs(c.fy_px / truth.fy_px - 1.0),
            "principal_error_px": math.hypot(c.cx_px - truth.cx_px, c.cy_px - truth.cy_px),
            "rms_px": result.rms_px,
        }
        tol = SELFTEST_TOLERANCES
        ok = (
            max(check["fx_rel_error"], check["fy_rel_error"]) <= tol["focal_rel"]
            and check["principal_error_px"] <= tol["principal_px"]
            and check["rms_px"] <= tol["rms_px"]
        )
        out["selftest"] = {"truth": truth.to_dict(), **check, "tolerances": tol, "ok": ok}
        status = 0 if ok else 1
    if args.json:
        print(json.dumps(out))
    else:
        print(_summary(result, args.out))
        if args.plot:
            print(f"plot      {args.plot}")
        if truth is not None:
            st = out["selftest"]
            print(
                f"selftest  fx {st['fx_rel_error'] * 100:.3f} %, fy {st['fy_rel_error'] * 100:.3f}"
                f" %, principal point {st['principal_error_px']:.2f} px off the truth: "
                f"{'ok' if st['ok'] else 'FAILED'}"
            )
    return status
