"""The horizon image's attitude prior: the covariance the attitude chain actually produced.

The attitude the position fit starts from is the star (or Sun-and-gravity) attitude carried
through the gyro slew. Its error, a small rotation ``omega`` in the **horizon camera's axes**
(OpenCV camera frame at the horizon image; ``R_true = exp([omega]x) R_given``, the fit's
convention), is the sum of independent terms, each mapped into that frame:

* ``initial``: the star Wahba covariance (`StarAttitude.covariance_rad2`, camera axes at the
  star image) or, by day on Earth, the Sun-and-gravity one (camera axes at the Sun image),
  rotated through the slew: ``M C M^T`` with ``M = R_cam1_from_cam0``.
* ``angle_random_walk``: white rate noise, ``ARW^2 T`` per axis (isotropic, so the turning
  does not matter).
* ``bias``: the gyro bias left after the still-window estimate (its standard error, plus the
  Gauss–Markov drift from the window to the slew: ``sigma_bi^2 * 2 (1 - exp(-dt / tau))``), or
  the turn-on bias and instability when no still window was found; through
  ``Slew.bias_sensitivity`` (``~ sigma_b T``).
* ``scale_factor`` and ``misalignment``: per-axis scale errors and the six cross-axis
  couplings, through ``Slew.rate_sensitivity`` (``~ sigma_sf x the angle turned``).
* ``mount``: the camera-to-IMU mounting error ``mu`` (camera axes): it turns the horizon
  attitude by ``(M - I) mu``, zero without a slew and up to ``2 mu`` for a half turn.
* ``rate_random_walk``: ``RRW^2 T^3 / 3`` (0 for both shipped profiles).

Figures come from `core.imu.errors` (per profile). A principal axis of the prior whose sigma
exceeds ``WEAK_AXIS_SIGMA_RAD`` is one the attitude chain does not really know (the Sun line by
day, a long MEMS slew): the fit estimates the attitude about it from the horizon, and the
result says so.
"""

from __future__ import annotations

import math
from dataclasses import dataclass, field

import numpy as np
from numpy.typing import ArrayLike, NDArray

from horizon_nav.core.imu.errors import GyroErrorFigures
from horizon_nav.core.imu.integrate import Slew

F64 = NDArray[np.float64]
ARCSEC = math.pi / (180.0 * 3600.0)
# Above this 1-sigma (300", 1.5 mrad) an axis is reported as estimated by the fit: the
# horizon then constrains it better than the prior (a 1 px pitch is ~ 60" on the paper's
# camera and a well-fitted horizon gives a few tenths of a pixel).
WEAK_AXIS_SIGMA_RAD = 300.0 * ARCSEC


@dataclass(frozen=True)
class AttitudePrior:
    """``covariance_rad2`` (3, 3): the attitude error of the horizon image, small rotation in
    the horizon camera's axes (OpenCV, at the horizon image). ``terms``: each error source's
    (3, 3) part of it (same frame), ``sources``: where each term's figures came from."""

    covariance_rad2: F64
    terms: dict[str, F64] = field(default_factory=dict)
    sources: dict[str, str] = field(default_factory=dict)

    @property
    def sigma_rad(self) -> F64:
        """(3,) 1-sigma about the horizon camera's x, y, z axes."""
        out: F64 = np.sqrt(np.maximum(np.diag(self.covariance_rad2), 0.0))
        return out

    def weak_axes(self, threshold_rad: float = WEAK_AXIS_SIGMA_RAD) -> list[tuple[F64, float]]:
        """Principal axes (unit (3,), horizon camera axes) with their sigma (rad) above
        ``threshold_rad``, weakest first."""
        w, v = np.linalg.eigh(0.5 * (self.covariance_rad2 + self.covariance_rad2.T))
        out = [(v[:, i], math.sqrt(max(float(w[i]), 0.0))) for i in range(3)]
        return sorted([a for a in out if a[1] > threshold_rad], key=lambda a: -a[1])

    def to_json(self) -> dict[str, object]:
        return {
            "frame": "horizon camera (OpenCV axes at the horizon image); R_true = exp([w]x) R",
            "sigma_arcsec": (self.sigma_rad / ARCSEC).tolist(),
            "covariance_rad2": self.covariance_rad2.tolist(),
            "terms": {
                k: {
                    "sigma_arcsec": (np.sqrt(np.maximum(np.diag(c), 0.0)) / ARCSEC).tolist(),
                    "source": self.sources.get(k, ""),
                }
                for k, c in self.terms.items()
            },
        }


def slew_attitude_prior(
    *,
    initial_covariance_rad2: ArrayLike,
    initial_source: str,
    R_cam1_from_cam0: ArrayLike,
    slew: Slew,
    R_imu_from_cam: ArrayLike,
    figures: GyroErrorFigures,
    figures_source: str,
    bias_sigma_rad_s: ArrayLike | None,
    bias_age_s: float = 0.0,
) -> AttitudePrior:
    """The horizon image's `AttitudePrior` (module docstring).

    ``initial_covariance_rad2`` (3, 3) rad^2 in the camera axes of the star (or Sun) image;
    ``R_cam1_from_cam0`` (3, 3): the camera at the horizon image from the one at the star image;
    ``slew`` from `integrate_gyro` (its sensitivities); ``R_imu_from_cam`` the mounting;
    ``bias_sigma_rad_s`` (3,) the standard error of the still-window bias estimate (None: no
    estimate, the turn-on bias is left in); ``bias_age_s``: from the still window's middle to
    the slew's middle (the bias drifts meanwhile).
    """
    M = np.asarray(R_cam1_from_cam0, dtype=np.float64).reshape(3, 3)
    R_ic = np.asarray(R_imu_from_cam, dtype=np.float64).reshape(3, 3)
    C0 = np.asarray(initial_covariance_rad2, dtype=np.float64).reshape(3, 3)
    f = figures
    T = max(slew.duration_s, 0.0)
    # An error e of R_imu0_from_imu1 (imu0 axes) turns the horizon camera by -R_ci S^T e.
    A = R_ic.T @ slew.R_imu0_from_imu1.T
    terms: dict[str, F64] = {}
    sources: dict[str, str] = {}

    terms["initial"] = M @ C0 @ M.T
    sources["initial"] = f"{initial_source}, rotated through the slew"
    terms["angle_random_walk"] = np.eye(3) * f.angle_random_walk**2 * T
    sources["angle_random_walk"] = (
        f"ARW {f.angle_random_walk / (math.pi / 180.0) * 1e3:.3g} mdps/sqrt(Hz) x sqrt({T:.2f} s)"
        f", {figures_source}"
    )
    drift2 = f.bias_instability_rad_s**2 * 2.0 * (1.0 - math.exp(-abs(bias_age_s) / f.bias_tau_s))
    if bias_sigma_rad_s is None:
        var_b = np.full(3, f.turn_on_bias_rad_s**2 + f.bias_instability_rad_s**2)
        how = "no still window: turn-on bias and instability"
    else:
        sb = np.asarray(bias_sigma_rad_s, dtype=np.float64).reshape(3)
        var_b = sb**2 + drift2
        how = f"still-window bias estimate + instability drift over {abs(bias_age_s):.1f} s"
    Bs = slew.bias_sensitivity if slew.bias_sensitivity is not None else np.eye(3) * T
    AB = A @ Bs
    terms["bias"] = (AB * var_b) @ AB.T
    sources["bias"] = (
        f"{how} (sigma {math.sqrt(float(var_b.max())) / (math.pi / 180.0) * 3600:.3g} deg/h)"
        f" x {T:.2f} s, {figures_source}"
    )
    G = slew.rate_sensitivity
    if G is None:  # no sensitivities: the worst case, the whole angle about every axis
        G = np.stack([np.eye(3) * math.radians(slew.rotation_deg)] * 3)
    sf = np.zeros((3, 3))
    mis = np.zeros((3, 3))
    for j in range(3):
        for i in range(3):
            u = A @ G[j][:, i]
            if i == j:
                sf += np.outer(u, u)
            else:
                mis += np.outer(u, u)
    terms["scale_factor"] = sf * f.scale_factor**2
    sources["scale_factor"] = (
        f"scale factor {f.scale_factor * 1e6:.0f} ppm x the {slew.rotation_deg:.1f} deg turned, "
        f"{figures_source}"
    )
    terms["misalignment"] = mis * f.misalignment_rad**2
    sources["misalignment"] = (
        f"misalignment {f.misalignment_rad * 1e3:.2g} mrad x the {slew.rotation_deg:.1f} deg "
        f"turned, {figures_source}"
    )
    D = M - np.eye(3)
    terms["mount"] = D @ D.T * f.mount_sigma_rad**2
    sources["mount"] = (
        f'camera-to-IMU mount {f.mount_sigma_rad / ARCSEC:.0f}" x |M - I| '
        f"({np.linalg.norm(D, 2):.2f}), {figures_source}"
    )
    if f.rate_random_walk > 0.0:
        terms["rate_random_walk"] = np.eye(3) * f.rate_random_walk**2 * T**3 / 3.0
        sources["rate_random_walk"] = f"RRW x {T:.2f} s^1.5, {figures_source}"
    C = sum(terms.values(), np.zeros((3, 3)))
    C = 0.5 * (C + C.T)
    return AttitudePrior(covariance_rad2=C, terms=terms, sources=sources)


def describe_weak_axes(
    prior: AttitudePrior, *, sun_cam: ArrayLike | None = None,
    threshold_rad: float = WEAK_AXIS_SIGMA_RAD,
) -> list[str]:  # fmt: skip
    """One sentence per weak axis of ``prior``: ``"attitude about the Sun line estimated by the
    fit: sigma_prior 8,151\""`` (``sun_cam``: the Sun's direction in the horizon camera's axes,
    when the attitude came from it), else about the nearest camera axis."""
    names = ("the camera x axis (pitch)", "the camera y axis (pan)", "the boresight (roll)")
    sun = None if sun_cam is None else np.asarray(sun_cam, dtype=np.float64).reshape(3)
    out = []
    for axis, sigma in prior.weak_axes(threshold_rad):
        if sun is not None and abs(float(axis @ sun)) / np.linalg.norm(sun) > math.cos(
            math.radians(20.0)
        ):
            name = "the Sun line"
        else:
            name = names[int(np.argmax(np.abs(axis)))]
        out.append(f"attitude about {name} estimated by the fit: \u03c3_prior "
                   f"{sigma / ARCSEC:,.0f}\u2033")  # fmt: skip
    return out
