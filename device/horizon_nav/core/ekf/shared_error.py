"""The part of a fix's error that the next fix shares: the map's.

A horizon fix is off mostly by what the map does not hold (relief below its resolution) and by
the camera's calibration; both are the same for the next image of the same view. Fused as
independent, ten fixes of one view would claim a third of one fix's sigma while their error
stays that of one fix (realistic filter Monte Carlo, a traverse facing one landmark: the
filter's final sigma 5-7 m against errors of 15-42 m). So the filter carries the shared error
as a bias ``b`` (3,) of the fixes, ``z = p + b + n``: each fix brings its shared covariance
``B`` (its own covariance less what is independent from image to image: pixel noise and the
attitude of that press) and the direction it looked. Between two fixes ``b`` keeps the
fraction of the view they have in common: ``rho = max(0, 1 - |delta azimuth| / view
width)``, ``b <- rho b``, its covariance ``rho^2 P_bb + (1 - rho^2) B`` (a first-order
Gauss-Markov in the turn: one view's fixes share one map error, a new view brings a new one).

Opt-in (`filter-mc --shared-fix-errors`; the device does not pass it yet): on realistic
traverses "everything but the pixel noise" as shared leaves too little independent error and
the gate refuses good fixes (BENCHMARKS.md, navigation filter).
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np
from numpy.typing import NDArray

F64 = NDArray[np.float64]


@dataclass(frozen=True)
class SharedFixError:
    """What a fix says of its shared error: ``covariance_m2`` (3, 3) body frame (at most the
    fix's own covariance), the azimuth the camera looked at (rad, from north) and the width of
    its view (rad, the horizontal field of view)."""

    covariance_m2: F64
    view_azimuth_rad: float
    view_width_rad: float

    def __post_init__(self) -> None:
        if not (math.isfinite(self.view_azimuth_rad) and self.view_width_rad > 0.0):
            raise ValueError(
                "a shared fix error needs a finite view azimuth and a view width > 0, got "
                f"{self.view_azimuth_rad}, {self.view_width_rad}"
            )


@dataclass(frozen=True)
class SharedBias:
    """The filter's estimate of the bias: ``b`` (3,), its covariance ``P_bb`` (3, 3), its
    cross-covariance with the state ``P_xb`` (6, 3), and the last view's azimuth and width."""

    b: F64
    P_bb: F64
    P_xb: F64
    view_azimuth_rad: float
    view_width_rad: float


def view_overlap(a_rad: float, b_rad: float, width_rad: float) -> float:
    """The fraction of a view of ``width_rad`` two azimuths have in common (0 to 1)."""
    d = abs((a_rad - b_rad + math.pi) % (2.0 * math.pi) - math.pi)
    return max(0.0, 1.0 - d / width_rad)


def carried(bias: SharedBias | None, fix: SharedFixError) -> SharedBias:
    """The bias as this fix sees it (module docstring): a new one for a first fix."""
    B = 0.5 * (fix.covariance_m2 + fix.covariance_m2.T)
    if bias is None:
        return SharedBias(np.zeros(3), B, np.zeros((6, 3)), fix.view_azimuth_rad,
                          fix.view_width_rad)  # fmt: skip
    width = max(bias.view_width_rad, fix.view_width_rad)
    rho = view_overlap(bias.view_azimuth_rad, fix.view_azimuth_rad, width)
    P_bb = rho * rho * bias.P_bb + (1.0 - rho * rho) * B
    return SharedBias(rho * bias.b, 0.5 * (P_bb + P_bb.T), rho * bias.P_xb,
                      fix.view_azimuth_rad, fix.view_width_rad)  # fmt: skip


def independent_part(R: F64, shared: F64) -> F64:
    """``R - shared`` kept positive definite: its eigenvalues at least 1e-4 of R's largest
    (the pixel noise is never nothing)."""
    D = 0.5 * ((R - shared) + (R - shared).T)
    w, V = np.linalg.eigh(D)
    floor = 1e-4 * max(float(np.linalg.eigvalsh(R)[-1]), 1e-12)
    out: F64 = (V * np.maximum(w, floor)) @ V.T
    return 0.5 * (out + out.T)
