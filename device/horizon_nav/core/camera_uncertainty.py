"""How well the camera model's focal length is known: calibration plus thermal drift.

The fix uses the calibrated `CameraModel`; the real focal length differs from it by the
calibration's own uncertainty and by the lens and mount growing or shrinking with temperature
(the device is calibrated at one temperature and used at another). A focal-length error ``e``
(a fraction) moves a pixel ``d`` px from the principal point by ``e d``: 1000 ppm is 0.5 px at
the edge of a 1024 px image, several times the extraction's noise.

Figures (`DEFAULT_CAMERA_UNCERTAINTY`), 1 sigma unless said:

* ``focal_ppm`` 200 ppm from calibration (ASSUMPTION: OpenCV ``calibrateCamera`` over 20-30
  chessboard views at 0.1-0.2 px reprojection RMS gives a focal standard deviation of 1-2 px on
  the HQ camera's ~8,065 px focal length, 120-250 ppm; check ``stdDeviationsIntrinsics`` of a
  real calibration);
* ``thermal_ppm_per_k`` 20 ppm/K (ASSUMPTION: an uncompensated lens focused at infinity in an
  aluminium C/CS mount scales the image with the lens-to-sensor spacing, aluminium's expansion
  of 23 ppm/K; the glass's dn/dT partly offsets it);
* ``temperature_span_k`` the half-range of the operating temperature around the calibration
  temperature, uniform: Earth 30 K (field use from -10 to +50 C against a 20 C calibration),
  Moon 50 K (a device in a suit-mounted or rover housing that keeps it within +-50 K of its
  calibration in sunlight and shadow; the bare surface swings by 300 K).

A focal-length draw is ``N(0, focal_ppm) + U(-span, span) * thermal_ppm_per_k``; its 1-sigma is
``sqrt(focal_ppm^2 + (thermal_ppm_per_k * span)^2 / 3)``. The fit's camera error model reads
the same figures (`focal_sigma_ppm`).
"""

from __future__ import annotations

import math
from collections.abc import Mapping
from dataclasses import dataclass, field, replace

import numpy as np

from horizon_nav.core.camera import CameraModel


@dataclass(frozen=True)
class CameraUncertainty:
    """Focal-length uncertainty (module docstring): ``focal_ppm`` calibration 1-sigma,
    ``thermal_ppm_per_k`` drift, ``temperature_span_k`` per body (half-range, uniform)."""

    focal_ppm: float = 200.0
    thermal_ppm_per_k: float = 20.0
    temperature_span_k: Mapping[str, float] = field(
        default_factory=lambda: {"earth": 30.0, "moon": 50.0}
    )
    source: str = (
        "calibration 200 ppm (assumed: calibrateCamera's focal sigma of 1-2 px on ~8,065 px), "
        "thermal 20 ppm/K (assumed: aluminium mount) over +-30 K (Earth) / +-50 K (Moon)"
    )

    def __post_init__(self) -> None:
        if not (self.focal_ppm >= 0.0 and self.thermal_ppm_per_k >= 0.0):
            raise ValueError("focal_ppm and thermal_ppm_per_k must be >= 0")

    def span_k(self, body: str) -> float:
        try:
            return float(self.temperature_span_k[body])
        except KeyError:
            raise ValueError(
                f"no temperature span for body {body!r}; known: {sorted(self.temperature_span_k)}"
            ) from None

    def focal_sigma_ppm(self, body: str) -> float:
        """1-sigma of the focal-length error (ppm): calibration and thermal drift together."""
        thermal = self.thermal_ppm_per_k * self.span_k(body)
        return math.sqrt(self.focal_ppm**2 + thermal**2 / 3.0)

    def draw_focal_ppm(self, rng: np.random.Generator, body: str) -> float:
        """One focal-length error (ppm): calibration (Gaussian) plus a temperature (uniform)."""
        cal = float(rng.normal(0.0, self.focal_ppm))
        dt = float(rng.uniform(-self.span_k(body), self.span_k(body)))
        return cal + self.thermal_ppm_per_k * dt


DEFAULT_CAMERA_UNCERTAINTY = CameraUncertainty()


def with_focal_error(camera: CameraModel, focal_ppm: float) -> CameraModel:
    """``camera`` with both focal lengths scaled by ``1 + focal_ppm * 1e-6`` (the principal
    point and the distortion unchanged)."""
    s = 1.0 + focal_ppm * 1e-6
    return replace(camera, fx_px=camera.fx_px * s, fy_px=camera.fy_px * s)
