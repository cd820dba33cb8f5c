"""Normals of the observed horizon curve in the image.

Only the component of a pixel error across the horizon carries information: a predicted point
may sit anywhere along the observed curve (the two samplings need not correspond), so
residuals are taken along the curve's normal (point-to-curve, as point-to-plane ICP does).
"""

from __future__ import annotations

import numpy as np
from numpy.typing import ArrayLike, NDArray

F64 = NDArray[np.float64]


def curve_normals(uv_px: ArrayLike) -> F64:
    """Unit normals (N, 2) of the horizon curve through observed pixels (N >= 2, 2).

    The points are ordered along the image's u axis (a horizon extracted by scanning gives one
    point per column) and the tangent taken by central differences of the neighbours (one-sided
    at the ends). Normals point up the image (negative v), so a positive residual means the
    predicted point lies above the observed curve.
    """
    uv = np.asarray(uv_px, dtype=np.float64)
    if uv.ndim != 2 or uv.shape[1] != 2 or uv.shape[0] < 2:
        raise ValueError(f"uv_px must be (N >= 2, 2), got {uv.shape}")
    order = np.argsort(uv[:, 0], kind="stable")
    tangent = np.gradient(uv[order], axis=0)
    length = np.linalg.norm(tangent, axis=1)
    if not np.all(length > 0.0):
        raise ValueError("observed horizon pixels repeat: drop duplicate points first")
    tangent /= length[:, None]
    normal = np.stack((tangent[:, 1], -tangent[:, 0]), axis=1)
    normal *= np.where(normal[:, 1] > 0.0, -1.0, 1.0)[:, None]
    out = np.empty_like(normal)
    out[order] = normal
    return out
