"""Calibration on rendered target images with known intrinsics and distortion.

Tolerances (the reference camera: 1024 x 768, fx 880, fy 884, k1 -0.21, k2 0.09, p1 1.2e-3,
p2 -9e-4; 12 views, 2 DN read noise, 0.7 px PSF): fx, fy within 0.5 %, principal point
within 2 px, reprojection RMS < 0.3 px, k1 within 0.01, k2 within 0.03, p1, p2 within 3e-4,
and the distortion field within 0.5 px of the truth's over the central 80 % of the image
(measured: 0.29 px chessboard, 0.44 px ChArUco).
"""

from __future__ import annotations

import json
from pathlib import Path

import cv2
import numpy as np
import pytest

from horizon_nav.calibration.boards import BoardSpec, CalibrationError, Detection, detect
from horizon_nav.calibration.calibrate import (
    CalibrationResult,
    calibrate_detections,
    calibrate_images,
)
from horizon_nav.calibration.render import (
    board_texture,
    random_views,
    reference_camera,
    render_view,
)
from horizon_nav.cli import main
from horizon_nav.core.camera import CameraModel

TRUTH = reference_camera()
BOARDS = {
    "chessboard": BoardSpec("chessboard", 10, 7, 25.0),
    "charuco": BoardSpec("charuco", 10, 7, 25.0, 18.0),
}
N_VIEWS = 12


@pytest.fixture(scope="module")
def rendered() -> dict[str, list[np.ndarray]]:
    out = {}
    for kind, spec in BOARDS.items():
        rng = np.random.default_rng(7)
        tex = board_texture(spec)
        out[kind] = [
            render_view(
                TRUTH, spec, v.R_cam_from_board, v.t_cam_from_board_mm, rng=rng, texture=tex
            )
            for v in random_views(TRUTH, spec, N_VIEWS, rng)
        ]
    return out


@pytest.fixture(scope="module")
def results(rendered: dict[str, list[np.ndarray]]) -> dict[str, CalibrationResult]:
    res = {}
    for kind, images in rendered.items():
        dets: list[tuple[str, Detection | str]] = [
            (f"{kind}_{k:02d}", detect(img, BOARDS[kind])) for k, img in enumerate(images)
        ]
        res[kind] = calibrate_detections(dets, (TRUTH.width_px, TRUTH.height_px), BOARDS[kind])
    return res


@pytest.mark.parametrize("kind", list(BOARDS))
def test_recovers_known_intrinsics(kind: str, results: dict[str, CalibrationResult]) -> None:
    r = results[kind]
    c, d, t = r.camera, r.camera.distortion, TRUTH.distortion
    assert len(r.used_views) == N_VIEWS
    assert r.rms_px < 0.3
    assert all(v.rms_px is not None and v.rms_px < 0.3 for v in r.used_views)
    assert c.fx_px == pytest.approx(TRUTH.fx_px, rel=0.005)
    assert c.fy_px == pytest.approx(TRUTH.fy_px, rel=0.005)
    assert np.hypot(c.cx_px - TRUTH.cx_px, c.cy_px - TRUTH.cy_px) < 2.0
    assert d.k1 == pytest.approx(t.k1, abs=0.01)
    assert d.k2 == pytest.approx(t.k2, abs=0.03)
    assert d.p1 == pytest.approx(t.p1, abs=3e-4)
    assert d.p2 == pytest.approx(t.p2, abs=3e-4)
    # the distortion field (pixel shift from the pinhole position, each model with its own K)
    # within 0.5 px of the truth's over the central 80 % of the image
    uu, vv = np.meshgrid(
        np.linspace(0.1, 0.9, 25) * TRUTH.width_px, np.linspace(0.1, 0.9, 19) * TRUTH.height_px
    )
    uv = np.stack((uu.ravel(), vv.ravel()), axis=1)

    def shift(cam: CameraModel) -> np.ndarray:
        xy = cam.pixel_to_normalized(uv)
        return uv - (xy * [cam.fx_px, cam.fy_px] + [cam.cx_px, cam.cy_px])

    assert np.max(np.linalg.norm(shift(c) - shift(TRUTH), axis=1)) < 0.5
    # the reported 1-sigma are honest to within a generous factor
    assert abs(c.fx_px - TRUTH.fx_px) < 6 * r.std["fx_px"] + 0.5


def test_writes_the_file_the_device_loads(
    results: dict[str, CalibrationResult], tmp_path: Path
) -> None:
    path = tmp_path / "camera.json"
    results["charuco"].camera.save(path)
    loaded = CameraModel.load(path)
    assert loaded == results["charuco"].camera
    assert json.loads(path.read_text())["format"] == "horizon-nav-camera"


def _write(images: list[np.ndarray], folder: Path) -> list[Path]:
    folder.mkdir(parents=True, exist_ok=True)
    paths = []
    for k, img in enumerate(images):
        p = folder / f"view_{k:02d}.png"
        assert cv2.imwrite(str(p), img)
        paths.append(p)
    return paths


def test_cli_end_to_end(
    rendered: dict[str, list[np.ndarray]], tmp_path: Path, capsys: pytest.CaptureFixture[str]
) -> None:
    paths = _write(rendered["charuco"], tmp_path / "views")
    blank = tmp_path / "views" / "blank.png"
    cv2.imwrite(str(blank), np.full((TRUTH.height_px, TRUTH.width_px), 128, np.uint8))
    out, plot = tmp_path / "cam.json", tmp_path / "rms.png"
    argv = [
        "calibrate",
        *map(str, paths),
        str(blank),
        "--board",
        "charuco",
        "--cols",
        "10",
        "--rows",
        "7",
        "--square-mm",
        "25",
        "--marker-mm",
        "18",
        "--out",
        str(out),
        "--plot",
        str(plot),
        "--json",
    ]
    assert main(argv) == 0
    rep = json.loads(capsys.readouterr().out)
    assert rep["views_used"] == N_VIEWS and rep["rms_px"] < 0.3
    skipped = [v for v in rep["views"] if not v["found"]]
    assert [Path(v["name"]).name for v in skipped] == ["blank.png"]
    assert "ChArUco corners" in skipped[0]["reason"]
    cam = CameraModel.load(out)
    assert cam.fx_px == pytest.approx(TRUTH.fx_px, rel=0.005)
    assert plot.stat().st_size > 10_000


def test_error_paths(
    rendered: dict[str, list[np.ndarray]], tmp_path: Path, capsys: pytest.CaptureFixture[str]
) -> None:
    spec = BOARDS["chessboard"]
    paths = _write(rendered["chessboard"], tmp_path / "v")
    # missing and unreadable files
    with pytest.raises(CalibrationError, match="do not exist"):
        calibrate_images([tmp_path / "missing.png"], spec)
    junk = tmp_path / "junk.png"
    junk.write_text("not an image")
    with pytest.raises(CalibrationError, match="not an image"):
        calibrate_images([junk], spec)
    # the wrong board size: found nowhere, and the message says what to check
    with pytest.raises(CalibrationError, match=r"not found in any .*squares, not inner corners"):
        calibrate_images(paths[:1], BoardSpec("chessboard", 9, 7, 25.0))
    # too few views
    with pytest.raises(CalibrationError, match="only 3 of 3 images"):
        calibrate_images(paths[:3], spec)
    # mixed image sizes
    small = tmp_path / "small.png"
    cv2.imwrite(str(small), rendered["chessboard"][0][:400, :600])
    with pytest.raises(CalibrationError, match="one camera mode"):
        calibrate_images([paths[0], small], spec)
    # bad board definitions
    with pytest.raises(CalibrationError, match="marker-mm"):
        BoardSpec("charuco", 10, 7, 25.0, 30.0)
    with pytest.raises(CalibrationError, match="ambiguous"):
        BoardSpec("chessboard", 8, 8, 25.0)
    with pytest.raises(CalibrationError, match="known: DICT_"):
        BoardSpec("charuco", 10, 7, 25.0, 18.0, dictionary="DICT_NOPE")
    # through the CLI: exit 2 and the reason on stderr
    assert main(["calibrate", "--board", "chessboard", "--out", str(tmp_path / "c.json")]) == 2
    assert "no images given" in capsys.readouterr().err
