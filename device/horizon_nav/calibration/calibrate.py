"""Camera calibration from images of a chessboard or ChArUco board (OpenCV).

`calibrate_images` reads the images (8-bit or 16-bit, colour is converted to grey), finds the
board in each (`boards.detect`; images without it are skipped with the reason), runs
``cv2.calibrateCameraExtended`` (pinhole, zero skew, Brown-Conrady k1, k2, p1, p2 and
optionally k3: the `core.camera` model), and reports the overall and per-view reprojection RMS
and the intrinsics' standard deviations. `CalibrationResult.camera` is a `CameraModel`;
``camera.save(path)`` writes the file the device loads (``[camera] calibration = "PATH"``).
"""

from __future__ import annotations

import math
from collections.abc import Sequence
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any, Final

import numpy as np
from numpy.typing import NDArray

from horizon_nav.calibration.boards import BoardSpec, CalibrationError, Detection, detect
from horizon_nav.core.camera import CameraModel, Distortion

F64 = NDArray[np.float64]
MIN_VIEWS: Final = 5
RECOMMENDED_VIEWS: Final = 12


@dataclass(frozen=True)
class CalibrationOptions:
    fix_k3: bool = True  # k3 is poorly determined for moderate fields and trades with k1, k2
    fix_principal_point: bool = False
    max_view_rms_px: float | None = None  # drop views above this and calibrate again
    min_views: int = MIN_VIEWS


@dataclass(frozen=True)
class ViewResult:
    name: str
    found: bool
    reason: str | None = None
    n_points: int = 0
    rms_px: float | None = None
    used: bool = False
    image_points: F64 | None = field(default=None, repr=False)

    def to_json(self) -> dict[str, Any]:
        return {
            "name": self.name,
            "found": self.found,
            "reason": self.reason,
            "n_points": self.n_points,
            "rms_px": self.rms_px,
            "used": self.used,
        }


@dataclass(frozen=True)
class CalibrationResult:
    camera: CameraModel
    rms_px: float
    views: tuple[ViewResult, ...]
    std: dict[str, float]  # 1-sigma of fx_px, fy_px, cx_px, cy_px, k1, k2, p1, p2, k3
    board: BoardSpec

    @property
    def used_views(self) -> list[ViewResult]:
        return [v for v in self.views if v.used]

    def to_json(self) -> dict[str, Any]:
        return {
            "camera": self.camera.to_dict(),
            "rms_px": self.rms_px,
            "std": self.std,
            "board": self.board.to_json(),
            "views_used": len(self.used_views),
            "views": [v.to_json() for v in self.views],
        }


def read_gray(path: Path) -> NDArray[np.uint8]:
    """An image as 8-bit grey (16-bit scaled down, colour converted); `CalibrationError` if it
    cannot be read."""
    import cv2

    img = cv2.imread(str(path), cv2.IMREAD_UNCHANGED)
    if img is None:
        why = "does not exist" if not path.exists() else "is not an image OpenCV can read"
        raise CalibrationError(f"{path} {why}; pass PNG/JPEG/TIFF images of the board")
    if img.ndim == 3:
        img = cv2.cvtColor(img, cv2.COLOR_BGRA2GRAY if img.shape[2] == 4 else cv2.COLOR_BGR2GRAY)
    if img.dtype == np.uint16:
        img = (img / 257.0).round().astype(np.uint8)
    elif img.dtype != np.uint8:
        raise CalibrationError(f"{path}: unsupported pixel type {img.dtype}; use 8 or 16 bit")
    return np.ascontiguousarray(img)


def calibrate_detections(
    detections: Sequence[tuple[str, Detection | str]],
    image_size: tuple[int, int],
    board: BoardSpec,
    options: CalibrationOptions = CalibrationOptions(),
) -> CalibrationResult:
    """Calibrate from per-view detections (``(name, Detection or reason)``) of images of
    ``image_size`` = (width, height) pixels."""
    import cv2

    found = [(k, d) for k, (_, d) in enumerate(detections) if isinstance(d, Detection)]
    if not found:
        reasons = "; ".join(f"{n}: {d}" for n, d in list(detections)[:3])
        raise CalibrationError(
            f"the board ({board.describe()}) was not found in any of the {len(detections)} "
            f"images ({reasons}); check --board, --cols/--rows (squares, not inner corners)"
            + (" and --dictionary" if board.kind == "charuco" else "")
        )
    if len(found) < options.min_views:
        raise CalibrationError(
            f"only {len(found)} of {len(detections)} images show the board, need at least "
            f"{options.min_views} (better {RECOMMENDED_VIEWS}-20): take more views, tilted "
            "30-45 deg in different directions, covering the corners of the image"
        )
    w, h = image_size
    flags = cv2.CALIB_FIX_K3 if options.fix_k3 else 0
    if options.fix_principal_point:
        flags |= cv2.CALIB_FIX_PRINCIPAL_POINT
    crit = (cv2.TERM_CRITERIA_COUNT + cv2.TERM_CRITERIA_EPS, 200, 1e-12)

    def run(use: list[tuple[int, Detection]]) -> tuple[Any, ...]:
        obj = [d.object_points.astype(np.float32) for _, d in use]
        img = [d.image_points.astype(np.float32).reshape(-1, 1, 2) for _, d in use]
        try:
            return tuple(
                cv2.calibrateCameraExtended(
                    obj, img, (w, h), None, None, flags=flags, criteria=crit
                )
            )
        except cv2.error as exc:
            raise CalibrationError(
                f"OpenCV calibration failed ({exc}); the views may be degenerate (all "
                "frontal or all at one distance): tilt the board in several directions"
            ) from None

    use = found
    out = run(use)
    if options.max_view_rms_px is not None:
        rms_views = np.asarray(out[7], np.float64).ravel()
        keep = [u for u, r in zip(use, rms_views, strict=True) if r <= options.max_view_rms_px]
        if len(keep) < options.min_views:
            raise CalibrationError(
                f"only {len(keep)} views have a reprojection RMS <= {options.max_view_rms_px} "
                f"px (need {options.min_views}); raise --max-view-rms or retake the views"
            )
        if len(keep) < len(use):
            use = keep
            out = run(use)
    rms, K, dist, rvecs, tvecs, std_intr = out[:6]
    dist = np.asarray(dist, np.float64).ravel()
    camera = CameraModel(
        width_px=w,
        height_px=h,
        fx_px=float(K[0, 0]),
        fy_px=float(K[1, 1]),
        cx_px=float(K[0, 2]),
        cy_px=float(K[1, 2]),
        skew_px=0.0,
        distortion=Distortion.from_opencv(dist[:5] if dist.size >= 5 else dist),
    )
    std = np.asarray(std_intr, np.float64).ravel()
    std_keys = ("fx_px", "fy_px", "cx_px", "cy_px", "k1", "k2", "p1", "p2", "k3")
    used_index = {k: i for i, (k, _) in enumerate(use)}
    views = []
    for k, (name, d) in enumerate(detections):
        if not isinstance(d, Detection):
            views.append(ViewResult(name=name, found=False, reason=d))
            continue
        i = used_index.get(k)
        if i is None:
            views.append(
                ViewResult(
                    name=name,
                    found=True,
                    n_points=d.n_points,
                    used=False,
                    reason="reprojection RMS above --max-view-rms",
                    image_points=d.image_points,
                )
            )
            continue
        proj, _ = cv2.projectPoints(d.object_points, rvecs[i], tvecs[i], K, dist)
        err = proj.reshape(-1, 2) - d.image_points
        views.append(
            ViewResult(
                name=name,
                found=True,
                n_points=d.n_points,
                used=True,
                rms_px=float(math.sqrt(np.mean(np.sum(err**2, axis=1)))),
                image_points=d.image_points,
            )
        )
    return CalibrationResult(
        camera=camera,
        rms_px=float(rms),
        views=tuple(views),
        std={k: float(v) for k, v in zip(std_keys, std[: len(std_keys)], strict=False)},
        board=board,
    )


def calibrate_images(
    paths: Sequence[Path], board: BoardSpec, options: CalibrationOptions = CalibrationOptions()
) -> CalibrationResult:
    """Read, detect and calibrate (module docstring). All images must have one size."""
    if not paths:
        raise CalibrationError("no images given; pass the calibration images (e.g. views/*.png)")
    unreadable = [p for p in paths if not Path(p).is_file()]
    if unreadable:
        shown = ", ".join(str(p) for p in unreadable[:5])
        raise CalibrationError(f"{len(unreadable)} image path(s) do not exist: {shown}")
    detections: list[tuple[str, Detection | str]] = []
    size: tuple[int, int] | None = None
    for p in paths:
        gray = read_gray(Path(p))
        this = (int(gray.shape[1]), int(gray.shape[0]))
        if size is None:
            size = this
        elif this != size:
            raise CalibrationError(
                f"{p} is {this[0]} x {this[1]} px but the first image is {size[0]} x "
                f"{size[1]}; calibrate one camera mode (resolution) at a time"
            )
        detections.append((str(p), detect(gray, board)))
    assert size is not None
    return calibrate_detections(detections, size, board, options)
