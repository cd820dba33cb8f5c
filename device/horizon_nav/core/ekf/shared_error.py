"""The part of a fix's error that later fixes share (the map's), and how the filter weighs it.

A horizon fix is off mostly by what the map does not hold (relief below its resolution) and by
the camera's calibration; both are the same for the next image of the same view. Fused as
independent, ten fixes of one view would claim a third of one fix's sigma while their error
stays that of one fix (realistic filter Monte Carlo, a traverse facing one landmark: the
filter's final sigma 5-7 m against errors of 15-42 m).

How much two fixes share is not known well enough to estimate it as a bias: on a traverse the
map error moves with the rover, and a bias state learnt from the first fixes made the filter
refuse a third of the later, good ones. So the filter fuses by *split covariance
intersection* (Julier and Uhlmann, 2001): its covariance is carried as an independent part
and a part that may be correlated with later fixes, ``P = P_ind + P_dep``; a fix brings the
same split, ``R = R_ind + R_dep`` (``R_dep`` = `SharedFixError.covariance_m2`, everything but
the pixel noise of that press). The update weighs ``P_dep / omega`` against
``R_dep / (1 - omega)`` with the ``omega`` that leaves the smallest covariance (determinant): the
result is consistent whatever the correlation between the two dependent parts is.

Only the part of the fix's view that an earlier fix has seen can be correlated with the
track: ``rho = max(0, 1 - |delta azimuth| / view width)`` over the views fused since the track
started. The fix's ``rho R_dep`` goes through the intersection, ``(1 - rho) R_dep`` is
weighed as independent; afterwards all of ``R_dep``'s share of the update joins ``P_dep``,
since the next fix of this view shares it.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np
from numpy.typing import NDArray
from scipy.optimize import minimize_scalar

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


def view_overlap(a_rad: float, b_rad: float, width_rad: float) -> float:
    """The fraction of a view of ``width_rad`` two azimuths have in common (0 to 1)."""
    d = abs((a_rad - b_rad + math.pi) % (2.0 * math.pi) - math.pi)
    return max(0.0, 1.0 - d / width_rad)


def seen_fraction(fix: SharedFixError, views: list[tuple[float, float]]) -> float:
    """``rho``: the largest fraction of the fix's view that one of ``views`` (azimuth, width)
    has in common with it (0 for a first fix or a new view)."""
    rho = 0.0
    for azimuth, width in views:
        rho = max(rho, view_overlap(azimuth, fix.view_azimuth_rad, max(width, fix.view_width_rad)))
    return rho


def bounded_part(total: F64, part: F64, at_most: float = 1.0) -> F64:
    """``part`` projected so that ``0 <= part <= at_most * total`` (in the Loewner order:
    its eigenvalues clipped to [0, at_most] in ``total``'s whitened frame), so that ``part``
    and ``total - part`` are both covariances. A fix's shared part kept to at most
    ``1 - 1e-4`` of its covariance leaves the pixel noise some weight; the filter's shared
    part is kept inside its covariance against round-off."""
    L = np.linalg.cholesky(0.5 * (total + total.T))
    W = np.linalg.solve(L, np.linalg.solve(L, part).T)  # L^-1 part L^-T (part symmetric)
    w, V = np.linalg.eigh(0.5 * (W + W.T))
    out: F64 = L @ ((V * np.clip(w, 0.0, at_most)) @ V.T) @ L.T
    return 0.5 * (out + out.T)


def _negligible(M: F64, scale: F64) -> bool:
    return float(np.max(np.abs(M))) <= 1e-12 * max(float(np.max(np.abs(scale))), 1e-300)


def intersection_weight(P: F64, P_dep: F64, H: F64, R: F64, R_dep: F64) -> float | None:
    """The split-intersection ``omega`` in (0, 1) that minimises the determinant of the
    updated covariance (the whole state's: a position-only criterion would let the velocity's
    share, which a position fix does not shrink, grow without bound); None when either
    dependent part is nothing (a plain update)."""
    if _negligible(P_dep, P) or _negligible(R_dep, R):
        return None
    P_ind, R_ind = P - P_dep, R - R_dep

    def log_det(omega: float) -> float:
        P1 = P_ind + P_dep / omega
        S = H @ P1 @ H.T + R_ind + R_dep / (1.0 - omega)
        HP = H @ P1
        sign, value = np.linalg.slogdet(P1 - HP.T @ np.linalg.solve(S, HP))
        # a finite penalty: the bounded search's parabolic step turns inf - inf into NaN
        return float(value) if sign > 0 else 1e300

    best = minimize_scalar(log_det, bounds=(1e-3, 1.0 - 1e-3), method="bounded",
                           options={"xatol": 1e-4})  # fmt: skip
    return float(best.x)
