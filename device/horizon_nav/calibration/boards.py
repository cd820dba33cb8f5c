"""Calibration targets: chessboard and ChArUco board definitions and their detection (OpenCV).

A board is described as printed: ``cols x rows`` *squares* of ``square_mm`` (a chessboard of
9 x 7 squares has 8 x 6 inner corners). Board coordinates are millimetres with the origin at
the board's top-left outer corner, x to the right, y down the printed face, z into the board
(a frontal view has ``R_cam_from_board = I``). An inner corner ``(i, j)`` (0-based, x fastest)
is at ``((i + 1) s, (j + 1) s, 0)``; OpenCV's ChArUco boards use the same frame.
"""

from __future__ import annotations

from dataclasses import dataclass
from typing import Any, Final, Literal

import numpy as np
from numpy.typing import NDArray

F64 = NDArray[np.float64]

BoardKind = Literal["chessboard", "charuco"]
DEFAULT_DICTIONARY: Final = "DICT_5X5_100"
MIN_CHARUCO_CORNERS: Final = 8  # fewer gives a weak, often degenerate homography per view


class CalibrationError(ValueError):
    """Calibration inputs or results are unusable; the message says what to do next."""


@dataclass(frozen=True)
class BoardSpec:
    """A printed target. ``marker_mm`` and ``dictionary`` are for ChArUco only."""

    kind: BoardKind
    cols: int
    rows: int
    square_mm: float
    marker_mm: float | None = None
    dictionary: str = DEFAULT_DICTIONARY

    def __post_init__(self) -> None:
        if self.kind not in ("chessboard", "charuco"):
            raise CalibrationError(f"board must be chessboard or charuco, got {self.kind!r}")
        if self.cols < 3 or self.rows < 3:
            raise CalibrationError(
                f"a board needs at least 3 x 3 squares, got {self.cols} x {self.rows}; "
                "--cols/--rows count squares, not inner corners"
            )
        if self.cols == self.rows and self.kind == "chessboard":
            # a square chessboard's corner order is ambiguous under 90 deg rotations
            raise CalibrationError(
                f"a chessboard of {self.cols} x {self.rows} squares is ambiguous under "
                "rotation; use one with different numbers of columns and rows (e.g. 10 x 7)"
            )
        if not self.square_mm > 0:
            raise CalibrationError(f"--square-mm must be positive, got {self.square_mm}")
        if self.kind == "charuco":
            if self.marker_mm is None or not 0 < self.marker_mm < self.square_mm:
                raise CalibrationError(
                    f"a ChArUco board needs --marker-mm between 0 and --square-mm "
                    f"({self.square_mm}), got {self.marker_mm}; typically 0.75 x the square"
                )
            _dictionary(self.dictionary)

    @property
    def width_mm(self) -> float:
        return self.cols * self.square_mm

    @property
    def height_mm(self) -> float:
        return self.rows * self.square_mm

    @property
    def inner_corners(self) -> tuple[int, int]:
        """(per row, per column) inner corners: OpenCV's chessboard ``patternSize``."""
        return self.cols - 1, self.rows - 1

    def corner_points(self) -> F64:
        """(N, 3) board coordinates (mm) of every inner corner, x fastest (ChArUco ids)."""
        nx, ny = self.inner_corners
        j, i = np.mgrid[0:ny, 0:nx]
        pts = np.stack(((i.ravel() + 1.0), (j.ravel() + 1.0), np.zeros(nx * ny)), axis=1)
        out: F64 = pts * np.array([self.square_mm, self.square_mm, 1.0])
        return out

    def describe(self) -> str:
        s = f"{self.kind} {self.cols} x {self.rows} squares of {self.square_mm:g} mm"
        if self.kind == "charuco":
            s += f", markers {self.marker_mm:g} mm ({self.dictionary})"
        return s

    def to_json(self) -> dict[str, Any]:
        d: dict[str, Any] = {
            "kind": self.kind,
            "cols": self.cols,
            "rows": self.rows,
            "square_mm": self.square_mm,
        }
        if self.kind == "charuco":
            d |= {"marker_mm": self.marker_mm, "dictionary": self.dictionary}
        return d


def _dictionary(name: str) -> Any:
    import cv2

    code = getattr(cv2.aruco, name, None)
    if not name.startswith("DICT_") or not isinstance(code, int):
        known = sorted(n for n in dir(cv2.aruco) if n.startswith("DICT_") and n.isupper())
        raise CalibrationError(f"unknown ArUco dictionary {name!r}; known: {', '.join(known)}")
    return cv2.aruco.getPredefinedDictionary(code)


def charuco_board(spec: BoardSpec) -> Any:
    """The OpenCV ``CharucoBoard`` of ``spec``."""
    import cv2

    if spec.kind != "charuco" or spec.marker_mm is None:
        raise CalibrationError("charuco_board needs a ChArUco BoardSpec")
    dictionary = _dictionary(spec.dictionary)
    n_markers = (spec.cols * spec.rows) // 2
    if n_markers > dictionary.bytesList.shape[0]:
        raise CalibrationError(
            f"{spec.dictionary} has {dictionary.bytesList.shape[0]} markers, the board "
            f"{spec.describe()} needs {n_markers}; use a larger dictionary (e.g. DICT_5X5_250)"
        )
    try:
        return cv2.aruco.CharucoBoard(
            (spec.cols, spec.rows), spec.square_mm, spec.marker_mm, dictionary
        )
    except cv2.error as exc:
        raise CalibrationError(f"cannot build the ChArUco board {spec.describe()}: {exc}") from None


@dataclass(frozen=True)
class Detection:
    """Board corners found in one image: pixels (N, 2) and board points (N, 3), in mm."""

    image_points: F64
    object_points: F64

    @property
    def n_points(self) -> int:
        return int(self.image_points.shape[0])


def _spacing_px(points: F64) -> float:
    """Median distance from each corner to its nearest neighbour (pixels)."""
    d = np.linalg.norm(points[:, None, :] - points[None, :, :], axis=-1)
    np.fill_diagonal(d, np.inf)
    return float(np.median(d.min(axis=1)))


def _refine(gray: NDArray[np.uint8], points: F64, half_window: int) -> F64:
    import cv2

    crit = (cv2.TERM_CRITERIA_EPS + cv2.TERM_CRITERIA_COUNT, 100, 1e-5)
    pts = cv2.cornerSubPix(
        gray,
        points.astype(np.float32).reshape(-1, 1, 2),
        (half_window, half_window),
        (-1, -1),
        crit,
    )
    return np.asarray(pts, np.float64).reshape(-1, 2)


def detect(gray: NDArray[np.uint8], spec: BoardSpec) -> Detection | str:
    """Find the board in an 8-bit grey image: a `Detection`, or the reason it was not found.

    Chessboard: OpenCV's classic detector, falling back to the sector-based one
    (``findChessboardCornersSB``, more robust, less precise on sharp images); ChArUco: the
    ``CharucoDetector``. Corners are then refined by ``cornerSubPix`` with a window scaled to
    the corner spacing (ChArUco: kept inside the gap between a corner and the next marker), the
    best of the windows tried on rendered boards (about 0.03 px RMS).
    """
    import cv2

    if spec.kind == "chessboard":
        flags = cv2.CALIB_CB_ADAPTIVE_THRESH | cv2.CALIB_CB_NORMALIZE_IMAGE
        found, corners = cv2.findChessboardCorners(gray, spec.inner_corners, flags=flags)
        if not found or corners is None:
            sb = cv2.CALIB_CB_NORMALIZE_IMAGE | cv2.CALIB_CB_ACCURACY
            found, corners = cv2.findChessboardCornersSB(gray, spec.inner_corners, flags=sb)
        if not found or corners is None:
            nx, ny = spec.inner_corners
            return (
                f"no chessboard of {nx} x {ny} inner corners found (the whole board, with its "
                "white border, must be in view; --cols/--rows count squares)"
            )
        pts = np.asarray(corners, np.float64).reshape(-1, 2)
        half = int(np.clip(round(0.12 * _spacing_px(pts)), 2, 10))
        return Detection(image_points=_refine(gray, pts, half), object_points=spec.corner_points())
    board = charuco_board(spec)
    detector = cv2.aruco.CharucoDetector(board)
    corners, ids, _, marker_ids = detector.detectBoard(gray)
    if ids is None or len(ids) < MIN_CHARUCO_CORNERS:
        n_m = 0 if marker_ids is None else len(marker_ids)
        n_c = 0 if ids is None else len(ids)
        return (
            f"only {n_c} ChArUco corners ({n_m} markers) found, need {MIN_CHARUCO_CORNERS}; "
            f"check --dictionary ({spec.dictionary}), --cols/--rows and the lighting"
        )
    pts = np.asarray(corners, np.float64).reshape(-1, 2)
    assert spec.marker_mm is not None
    gap_px = _spacing_px(pts) * (spec.square_mm - spec.marker_mm) / (2.0 * spec.square_mm)
    half = int(np.clip(round(0.4 * gap_px), 2, 10))
    obj, img = board.matchImagePoints(_refine(gray, pts, half).astype(np.float32), ids)
    return Detection(
        image_points=np.asarray(img, np.float64).reshape(-1, 2),
        object_points=np.asarray(obj, np.float64).reshape(-1, 3),
    )
