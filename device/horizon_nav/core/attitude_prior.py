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
* ``nonlinearity``: the scale change with the rate (``nl |w| / full scale``), as a scale error
  at the slew's peak rate; ``temperature``: the scale drift since the calibration (or the
  reference) at the scale-factor temperature coefficient; ``g_sensitivity``: the gyro reads
  ``G f``, and the still window removed ``G f`` as it was before the slew, so what is left is
  ``G (f(t) - f_still)``, about ``sigma_G |g| T theta / 2`` per axis.

With a sky calibration (`core.imu.calibration.ImuCalibration`) the ``scale_factor`` and
``misalignment`` terms become one ``gyro_calibration`` term from the calibration's covariance of
its matrix, and the ``mount`` and ``g_sensitivity`` terms take the calibration's sigmas; without
one they are the part's uncalibrated datasheet figures (a weak prior for the MEMS part: about
0.75 deg over a 60 deg slew from the cross-axis alone).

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

from horizon_nav.core.imu.calibration import ImuCalibration
from horizon_nav.core.imu.errors import OPERATING_SPAN_K, GyroErrorFigures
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
    calibration: ImuCalibration | None = None,
    temperature_c: float | None = None,
    gravity_m_s2: float = 0.0,
) -> AttitudePrior:
    """The horizon image's `AttitudePrior` (module docstring).

    ``initial_covariance_rad2`` (3, 3) rad^2 in the camera axes of the star (or Sun) image;
    ``R_cam1_from_cam0`` (3, 3): the camera at the horizon image from the one at the star image;
    ``slew`` from `integrate_gyro` (its sensitivities); ``R_imu_from_cam`` the mounting;
    ``bias_sigma_rad_s`` (3,) the standard error of the still-window bias estimate (None: no
    estimate, the turn-on bias is left in); ``bias_age_s``: from the still window's middle to
    the slew's middle (the bias drifts meanwhile); ``calibration``: the sky calibration the
    samples were corrected with (None: uncalibrated); ``temperature_c``: the IMU's temperature
    at the press (None: unknown, `OPERATING_SPAN_K` from the reference assumed);
    ``gravity_m_s2``: the body's gravity (for the g-sensitivity term; 0 leaves it out).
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
    # J (3, 9): the horizon camera's turn per entry D_ij of a rate error matrix (row-major).
    J = np.stack([A @ G[j][:, i] for i in range(3) for j in range(3)], axis=1)
    turned = f"the {slew.rotation_deg:.1f} deg turned"
    if calibration is None:
        diag = np.array([1.0 if i == j else 0.0 for i in range(3) for j in range(3)])
        terms["scale_factor"] = (J * diag) @ J.T * f.scale_factor**2
        sources["scale_factor"] = (
            f"scale factor {f.scale_factor * 1e6:.0f} ppm (uncalibrated) x {turned}, "
            f"{figures_source}"
        )
        terms["misalignment"] = (J * (1.0 - diag)) @ J.T * f.misalignment_rad**2
        sources["misalignment"] = (
            f"cross-axis {f.misalignment_rad * 1e3:.3g} mrad (uncalibrated) x {turned}, "
            f"{figures_source}"
        )
    else:
        terms["gyro_calibration"] = J @ calibration.gyro_matrix_covariance @ J.T
        sk = math.sqrt(float(np.max(np.diag(calibration.gyro_matrix_covariance))))
        sources["gyro_calibration"] = (
            f"sky calibration of {calibration.created_utc} ({calibration.n_images} images): "
            f"matrix sigma up to {sk * 1e6:.0f} ppm x {turned}"
        )
    Jd = J[:, [0, 4, 8]]  # the diagonal entries: scale errors
    ref_c = (
        20.0
        if calibration is None or calibration.temperature_c is None
        else (calibration.temperature_c)
    )
    dT = OPERATING_SPAN_K if temperature_c is None else abs(temperature_c - ref_c)
    if f.scale_tc_per_k > 0.0:
        terms["temperature"] = Jd @ Jd.T * (f.scale_tc_per_k * dT) ** 2
        sources["temperature"] = (
            f"scale {f.scale_tc_per_k * 1e6:.0f} ppm/K x {dT:.0f} K from "
            + ("the calibration" if calibration is not None else "the reference")
            + (" (temperature not recorded: the operating span)" if temperature_c is None else "")
        )
    peak = 0.5 * math.pi * math.radians(slew.rotation_deg) / T if T > 0 else 0.0
    if f.nonlinearity > 0.0 and peak > 0.0:
        nl = f.nonlinearity * peak / f.full_scale_rad_s
        terms["nonlinearity"] = Jd @ Jd.T * nl**2
        sources["nonlinearity"] = (
            f"non-linearity {f.nonlinearity * 100:.2g} % of reading at full scale x peak rate "
            f"{math.degrees(peak):.0f} deg/s: {nl * 1e6:.0f} ppm"
        )
    sg = f.g_sensitivity
    if calibration is not None:
        sg = math.sqrt(float(np.max(np.diag(calibration.g_sensitivity_covariance))))
    if sg > 0.0 and gravity_m_s2 > 0.0:
        s_e = sg * gravity_m_s2 * T * 0.5 * math.radians(slew.rotation_deg)
        terms["g_sensitivity"] = np.eye(3) * s_e**2
        sources["g_sensitivity"] = (
            f"g-sensitivity {math.degrees(sg) * 9.80665 * 1e3:.2g} mdps/g "
            + ("(calibrated) " if calibration is not None else "(uncalibrated) ")
            + f"x the change of gravity in IMU axes over {T:.2f} s"
        )
    D = M - np.eye(3)
    if calibration is None:
        terms["mount"] = D @ D.T * f.mount_sigma_rad**2
        mount_txt = f'{f.mount_sigma_rad / ARCSEC:.0f}" (uncalibrated), {figures_source}'
    else:
        terms["mount"] = D @ calibration.mount_covariance_rad2 @ D.T
        mount_txt = f'{float(calibration.mount_sigma_arcsec.max()):.1f}" (sky calibration)'
    sources["mount"] = f"camera-to-IMU mount {mount_txt} x |M - I| ({np.linalg.norm(D, 2):.2f})"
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
