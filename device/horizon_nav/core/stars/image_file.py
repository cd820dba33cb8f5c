"""Reading a sky image from a file as one grey channel at its own bit depth (the star
pipeline's input), whatever OpenCV reads: grey or colour, 8 or 16 bit."""

from __future__ import annotations

from pathlib import Path

import numpy as np


def read_grey_image(path: Path) -> np.ndarray:
    """The image as one channel at its own bit depth (colour averaged by OpenCV's weights)."""
    import cv2

    if not path.is_file():
        raise OSError(f"image {str(path)!r} does not exist or is not a file")
    img = cv2.imread(str(path), cv2.IMREAD_UNCHANGED)
    if img is None:
        raise ValueError(f"cannot read {str(path)!r} as an image (OpenCV does not know it)")
    if img.ndim == 3 and img.shape[2] == 1:
        img = img[:, :, 0]
    elif img.ndim == 3 and img.shape[2] in (3, 4):
        code = cv2.COLOR_BGR2GRAY if img.shape[2] == 3 else cv2.COLOR_BGRA2GRAY
        img = cv2.cvtColor(img, code)
    if img.ndim != 2:
        raise ValueError(f"{str(path)!r}: unsupported image layout {img.shape}")
    if img.dtype not in (np.uint8, np.uint16, np.float32, np.float64):
        raise ValueError(f"{str(path)!r}: unsupported pixel type {img.dtype}; use 8 or 16 bit")
    return np.ascontiguousarray(img)
