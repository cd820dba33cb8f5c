"""Read and write capture bundles (see `format`). Writes go to a temporary directory whose
files are flushed to the disk (fsync) before it is renamed into place and the parent directory
is flushed: a full disk, a crash or a power cut at any point leaves either the whole bundle or
only a ``.<name>.partial`` directory (`partial_dirs` finds them; the device's store moves them
into its quarantine, `remove_partial` deletes them). A write that fails raises `BundleError`
and leaves nothing behind, not even a bundle it had already renamed into place.

`check_bundle_files` is the cheap check of a complete bundle (its ``bundle.json`` parses and the
files it names exist); `read_bundle` is the full one."""

from __future__ import annotations

import json
import os
import shutil
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import numpy as np
from numpy.typing import NDArray

from horizon_nav.core.bundle.format import BundleError, BundleInfo, check_gnss
from horizon_nav.core.imu import ImuSamples
from horizon_nav.core.imu.io import read_imu_csv, write_imu_csv

U16 = NDArray[np.uint16]


@dataclass(frozen=True)
class Bundle:
    path: Path
    info: BundleInfo
    star: U16
    horizon: U16
    imu: ImuSamples
    truth: dict[str, Any] | None
    result: dict[str, Any] | None
    gnss: dict[str, Any] | None = None  # gnss.json (`format.check_gnss`), None when absent


def _write_durable(path: Path, data: bytes) -> None:
    """Write ``data`` and flush it to the disk before returning."""
    with open(path, "wb") as f:
        f.write(data)
        f.flush()
        os.fsync(f.fileno())


def fsync_dir(path: Path) -> None:
    """Make a directory's entries (a rename into it, a new file) durable."""
    fd = os.open(path, os.O_RDONLY)
    try:
        os.fsync(fd)
    finally:
        os.close(fd)


def _write_png16(path: Path, image: U16) -> None:
    import cv2

    img = np.asarray(image)
    if img.dtype != np.uint16 or img.ndim != 2:
        raise BundleError(f"{path.name}: images are 2-D uint16, got {img.dtype} {img.shape}")
    ok, encoded = cv2.imencode(".png", img)
    if not ok:
        raise BundleError(f"cannot encode {path.name} as PNG")
    _write_durable(path, encoded.tobytes())


_PNG_SIGNATURE = b"\x89PNG\r\n\x1a\n"


def _read_png16(path: Path, *, width_px: int, height_px: int) -> U16:
    """The 16-bit grey image in ``path``, of the camera model's size. The header is checked
    before decoding, so a damaged one cannot make the decoder allocate a huge image."""
    import cv2

    if not path.is_file():
        raise BundleError(f"{path}: missing")
    try:
        data = path.read_bytes()
    except OSError as exc:
        raise BundleError(f"{path}: cannot be read ({exc})") from exc
    unreadable = f"{path}: not a readable PNG (corrupt or truncated"
    # signature, then the IHDR chunk: length 13, b"IHDR", width, height, bit depth, colour type
    if len(data) < 26 or data[:8] != _PNG_SIGNATURE or data[8:16] != b"\x00\x00\x00\x0dIHDR":
        raise BundleError(f"{unreadable}: no PNG header); copy the bundle again")
    width, height = int.from_bytes(data[16:20], "big"), int.from_bytes(data[20:24], "big")
    if (width, height) != (width_px, height_px):
        raise BundleError(
            f"{path}: the image is {width} x {height} px but the camera model in bundle.json "
            f"is {width_px} x {height_px}"
        )
    if (data[24], data[25]) != (16, 0):
        raise BundleError(f"{path}: expected a 16-bit grey PNG, got bit depth {data[24]} and "
                          f"colour type {data[25]}")  # fmt: skip
    img = cv2.imdecode(np.frombuffer(data, dtype=np.uint8), cv2.IMREAD_UNCHANGED)
    if img is None:
        raise BundleError(f"{unreadable}); copy the bundle again")
    if img.dtype != np.uint16 or img.shape != (height_px, width_px):
        raise BundleError(f"{path}: expected a 16-bit grey PNG of {width_px} x {height_px} px, "
                          f"got {img.dtype} {img.shape}")  # fmt: skip
    out: U16 = np.asarray(img, dtype=np.uint16)
    return out


def write_bundle(
    path: Path,
    info: BundleInfo,
    *,
    star: U16,
    horizon: U16,
    imu: ImuSamples,
    truth: dict[str, Any] | None = None,
    gnss: dict[str, Any] | None = None,
) -> Path:
    """Write a new bundle directory at ``path`` (it must not exist); ``gnss``: the optional
    gnss.json (``{"receiver", "fixes": [...]}``, checked before anything is written)."""
    path = Path(path)
    if gnss is not None:
        gnss = check_gnss(gnss, source=f"{path / 'gnss.json'} (to write)")
    if path.exists():
        raise BundleError(f"{path} exists: a bundle is never overwritten; choose a new --out")
    tmp = path.with_name(f".{path.name}.partial")
    if tmp.exists():
        shutil.rmtree(tmp)
    try:
        tmp.mkdir(parents=True)
        _write_png16(tmp / info.star.file, star)
        _write_png16(tmp / info.horizon.file, horizon)
        write_imu_csv(tmp / info.imu_file, imu)
        with open(tmp / info.imu_file, "rb+") as f:
            os.fsync(f.fileno())
        if truth is not None:
            _write_json(tmp / "truth.json", truth)
        if gnss is not None:
            _write_json(tmp / "gnss.json", gnss)
        _write_json(tmp / "bundle.json", info.to_json())
        fsync_dir(tmp)
        os.replace(tmp, path)
    except OSError as exc:
        shutil.rmtree(tmp, ignore_errors=True)
        raise BundleError(f"cannot write the bundle {path}: {exc}; free space and retry") from exc
    try:
        fsync_dir(path.parent)
    except OSError as exc:  # the rename may not survive a power cut: withdraw the bundle
        _withdraw(path, tmp)
        raise BundleError(f"cannot write the bundle {path}: flushing {path.parent} failed "
                          f"({exc}); free space and retry") from exc  # fmt: skip
    return path


def _withdraw(path: Path, tmp: Path) -> None:
    """Take a bundle that was renamed into place out again (back to its partial name, then
    deleted), so that a failed write never leaves a bundle the caller was told is not there."""
    try:
        os.replace(path, tmp)
    except OSError:
        shutil.rmtree(path, ignore_errors=True)
    shutil.rmtree(tmp, ignore_errors=True)


def write_result(path: Path, result: dict[str, Any]) -> None:
    """``result.json`` of a solved bundle (replaces an older one atomically)."""
    try:
        _write_json(Path(path) / "result.json", result)
    except OSError as exc:
        raise BundleError(f"cannot write {Path(path) / 'result.json'}: {exc}; free space and "
                          "solve the bundle again (horizon-nav locate)") from exc  # fmt: skip


def _write_json(path: Path, data: dict[str, Any]) -> None:
    tmp = path.with_name(f".{path.name}.tmp")
    text = json.dumps(data, indent=1, allow_nan=False) + "\n"
    try:
        _write_durable(tmp, text.encode("utf-8"))
        os.replace(tmp, path)
    except OSError:
        tmp.unlink(missing_ok=True)
        raise


PARTIAL_SUFFIX = ".partial"


def partial_dirs(directory: Path) -> list[Path]:
    """The ``.<name>.partial`` directories interrupted writes left in ``directory``, sorted."""
    return sorted(p for p in Path(directory).glob(f".*{PARTIAL_SUFFIX}") if p.is_dir())


def partial_name(partial: Path) -> str:
    """The bundle name an interrupted write was writing: ``.<name>.partial`` -> ``<name>``."""
    return partial.name.removeprefix(".").removesuffix(PARTIAL_SUFFIX)


def remove_partial(directory: Path) -> list[Path]:
    """Delete the ``.*.partial`` directories interrupted writes left in ``directory``."""
    removed = partial_dirs(directory)
    for p in removed:
        shutil.rmtree(p, ignore_errors=True)
    return removed


def check_bundle_files(path: Path) -> BundleInfo:
    """The cheap check of a complete bundle directory: ``bundle.json`` parses, and the files it
    names (images, IMU log) exist and are not empty; their contents are not decoded
    (`read_bundle` does that). A `BundleError` naming the first problem."""
    path = Path(path)
    info = BundleInfo.from_json(_read_json(path / "bundle.json"), source=str(path / "bundle.json"))
    for name in (info.star.file, info.horizon.file, info.imu_file):
        f = path / name
        if not f.is_file():
            raise BundleError(f"{f}: named by bundle.json but missing")
        if f.stat().st_size == 0:
            raise BundleError(f"{f}: named by bundle.json but empty")
    return info


def _read_json(path: Path) -> Any:
    try:
        return json.loads(path.read_text(encoding="utf-8"))
    except FileNotFoundError:
        raise BundleError(f"{path}: missing") from None
    # ValueError: not UTF-8 text, or an integer of more than 4300 digits; RecursionError:
    # arrays or objects nested thousands deep
    except (OSError, ValueError, RecursionError) as exc:
        raise BundleError(f"{path}: not valid JSON ({str(exc)[:200]})") from exc


def _read_object(path: Path) -> dict[str, Any] | None:
    """An optional JSON object file (truth.json, result.json): None when absent."""
    if not path.exists():
        return None
    d = _read_json(path)
    if not isinstance(d, dict):
        raise BundleError(f"{path}: not a JSON object (got a {type(d).__name__})")
    return d


def read_bundle(path: Path) -> Bundle:
    """Read and check a bundle directory: any missing or malformed file is a `BundleError`
    naming it."""
    path = Path(path)
    if not path.is_dir():
        raise BundleError(f"{path}: not a bundle directory")
    info = BundleInfo.from_json(_read_json(path / "bundle.json"), source=str(path / "bundle.json"))
    size = {"width_px": info.camera.width_px, "height_px": info.camera.height_px}
    star = _read_png16(path / info.star.file, **size)
    horizon = _read_png16(path / info.horizon.file, **size)
    try:
        imu = read_imu_csv(path / info.imu_file)
    except ValueError as exc:
        raise BundleError(f"{path / info.imu_file}: {exc}") from exc
    truth = _read_object(path / "truth.json")
    result = _read_object(path / "result.json")
    gnss_path = path / "gnss.json"
    gnss = check_gnss(_read_json(gnss_path), source=str(gnss_path)) if gnss_path.exists() else None
    return Bundle(path, info, star, horizon, imu, truth, result, gnss)
