"""``horizon-nav stars IMAGE``: the JSON contract on a real sky frame (against cedar-solve),
a camera file, colour 8-bit input, and the failure on an image without stars."""

from __future__ import annotations

import json
import math
import os
from pathlib import Path
from typing import Any

import numpy as np
import pytest

from horizon_nav.cli import main
from horizon_nav.core.camera import CameraModel

KEYS = {
    "ok", "reason", "ra_deg", "dec_deg", "roll_deg", "fov_deg", "fov_deg_calibrated",
    "matched", "used", "residual_rms_arcsec", "sigma_arcsec", "elapsed_s",
}  # fmt: skip
FRAME = "2019-07-29T204726_Alt60_Azi45_Try1.tiff"


@pytest.fixture
def star_cache(star_cache_dir: Path, monkeypatch: pytest.MonkeyPatch) -> Path:
    """The command caches its pattern database where the other star tests do."""
    monkeypatch.setenv("HORIZON_NAV_CACHE", str(star_cache_dir))
    return star_cache_dir


def _reference(tetra3_sky_dir: Path) -> dict[str, Any]:
    ref: dict[str, Any] = json.loads(
        (tetra3_sky_dir / "cedar_solve_0.5.1_solutions.json").read_text()
    )[FRAME]
    return ref


def _separation_arcsec(ra1: float, dec1: float, ra2: float, dec2: float) -> float:
    r1, d1, r2, d2 = map(math.radians, (ra1, dec1, ra2, dec2))
    a = np.array([math.cos(d1) * math.cos(r1), math.cos(d1) * math.sin(r1), math.sin(d1)])
    b = np.array([math.cos(d2) * math.cos(r2), math.cos(d2) * math.sin(r2), math.sin(d2)])
    return math.degrees(math.atan2(float(np.linalg.norm(np.cross(a, b))), float(a @ b))) * 3600


def _run(capsys: pytest.CaptureFixture[str], *args: str) -> tuple[int, str, str]:
    code = main(["stars", *args])
    out = capsys.readouterr()
    return code, out.out, out.err


def _check_contract(doc: dict[str, Any], ref: dict[str, Any], fov_calibrated: float) -> None:
    assert set(doc) == KEYS
    assert doc["ok"] is True and doc["reason"] is None
    sep = _separation_arcsec(doc["ra_deg"], doc["dec_deg"], ref["RA"], ref["Dec"])
    sx, sy, sz = doc["sigma_arcsec"]
    assert 0.0 < sx < 5.0 and 0.0 < sy < 5.0 and 0.0 < sz < 60.0
    assert sep <= 3.0 * math.hypot(sx, sy) + 5.0, sep
    # roll_deg: position angle of image up, north through east; cedar-solve's runs the other way
    d_roll = (doc["roll_deg"] + ref["Roll"] + 180.0) % 360.0 - 180.0
    assert abs(d_roll) < 0.05 and 0.0 <= doc["roll_deg"] < 360.0
    assert abs(doc["fov_deg"] - ref["FOV"]) < 0.02
    assert doc["fov_deg_calibrated"] == pytest.approx(fov_calibrated, abs=1e-9)
    assert 20 <= doc["used"] <= doc["matched"]
    assert 0.0 < doc["residual_rms_arcsec"] < 15.0
    assert doc["elapsed_s"] >= 0.0


@pytest.mark.slow
def test_stars_json_contract_on_a_real_frame(
    tetra3_sky_dir: Path, star_cache: Path, capsys: pytest.CaptureFixture[str]
) -> None:
    """--fov-deg 2 % off the frame's true 11.43 deg: the fitted FOV is the true one."""
    code, out, err = _run(capsys, str(tetra3_sky_dir / FRAME), "--fov-deg", "11.2", "--json")
    assert code == 0, err
    _check_contract(json.loads(out), _reference(tetra3_sky_dir), 11.2)


@pytest.mark.slow
def test_stars_camera_file_and_colour_8_bit_image(
    tetra3_sky_dir: Path, star_cache: Path, tmp_path: Path, capsys: pytest.CaptureFixture[str]
) -> None:
    import cv2

    img = cv2.imread(os.fspath(tetra3_sky_dir / FRAME), cv2.IMREAD_UNCHANGED)
    stretched = np.clip((img.astype(np.float64) - 1500.0) / 20.0, 0, 255).astype(np.uint8)
    colour = tmp_path / "sky.png"
    assert cv2.imwrite(os.fspath(colour), cv2.merge([stretched, stretched, stretched]))
    camera = tmp_path / "camera.json"
    calibrated = CameraModel.from_fov(width_px=1024, height_px=768, hfov_rad=math.radians(12.0))
    calibrated.save(camera)
    code, out, err = _run(capsys, str(colour), "--camera", str(camera), "--json")
    assert code == 0, err
    _check_contract(json.loads(out), _reference(tetra3_sky_dir), 12.0)
    code, out, err = _run(capsys, str(colour), "--camera", str(camera))
    assert code == 0, err
    assert "boresight" in out and "fitted" in out and "calibrated" in out
    print(out)


def test_stars_on_a_black_image_fails_with_a_reason(
    tmp_path: Path, star_cache: Path, capsys: pytest.CaptureFixture[str]
) -> None:
    import cv2

    black = tmp_path / "black.png"
    assert cv2.imwrite(os.fspath(black), np.zeros((480, 640), np.uint16))
    code, out, err = _run(capsys, str(black), "--fov-deg", "12")
    assert code == 1 and out == ""
    assert "no attitude" in err and "exposure" in err
    code, out, err = _run(capsys, str(black), "--fov-deg", "12", "--json")
    assert code == 1
    doc = json.loads(out)
    assert set(doc) == KEYS and doc["ok"] is False and "exposure" in doc["reason"]
    assert doc["ra_deg"] is None and doc["sigma_arcsec"] is None


def test_stars_dark_noise_image_fails_with_a_reason(
    tmp_path: Path, star_cache: Path, capsys: pytest.CaptureFixture[str]
) -> None:
    import cv2

    rng = np.random.default_rng(5)
    dark = tmp_path / "dark.tiff"
    assert cv2.imwrite(os.fspath(dark), rng.normal(1000, 10, (480, 640)).astype(np.uint16))
    code, _, err = _run(capsys, str(dark), "--fov-deg", "12")
    assert code == 1
    assert "no stars found" in err and "lengthen the exposure" in err


def test_stars_camera_file_for_another_image_size_is_an_error(
    tmp_path: Path, capsys: pytest.CaptureFixture[str]
) -> None:
    import cv2

    img = tmp_path / "sky.png"
    assert cv2.imwrite(os.fspath(img), np.zeros((480, 640), np.uint8))
    camera = tmp_path / "camera.json"
    CameraModel.from_fov(width_px=1024, height_px=768, hfov_rad=0.2).save(camera)
    code, _, err = _run(capsys, str(img), "--camera", str(camera))
    assert code == 2 and "1024 x 768" in err and "640 x 480" in err
