"""A press's last stage: the IMU's sky calibration refined by what the press measured.

The star image fixes the attitude at the start of the slew, the horizon fit (its attitude
from the horizon alone, `profile_fit.hypotheses.FitCovariance`) the one at the end; the gyro
integrated between them must agree, and what it does not is the calibration's gyro matrix
and camera mount (`core.imu.sky_calibration.refine_with_press`: a Kalman update behind a
chi-square gate, so a knock between the images or a wrong star or horizon attitude changes
nothing). Only an ``ok`` fix with the attitude refined and a calibration to refine takes part.

The frames: on the Moon the slew is integrated against the stars (inertial), so both
attitudes go in as camera-from-ICRS; on Earth the slew has the Earth's rate taken out
(`core.locate_bundle`, stage 2), so both stay camera-from-body.
"""

from __future__ import annotations

from typing import Any

import numpy as np
from numpy.typing import NDArray

from horizon_nav.core.bundle import BundleInfo
from horizon_nav.core.imu.calibration import ImuCalibration
from horizon_nav.core.imu.integrate import Slew
from horizon_nav.core.locate import LocateFix

F64 = NDArray[np.float64]


def refine_stage(
    info: BundleInfo,
    calibration: ImuCalibration | None,
    slew: Slew | None,
    bias_sigma_rad_s: F64 | None,
    start: tuple[F64, F64],
    fix: LocateFix,
) -> dict[str, Any]:
    """The ``imu_refinement`` stage of `locate_bundle`'s JSON: ``accepted``, ``reason`` and,
    when accepted, the refined ``calibration`` (its JSON) with its ``summary``. ``start`` is
    the slew's first attitude (camera from body at the star or Sun image) and its covariance
    (rad^2, camera axes)."""
    why = _skip_reason(calibration, slew, fix)
    if why is not None:
        return {"accepted": False, "reason": why}
    assert calibration is not None and slew is not None
    assert fix.attitude_covariance_horizon_rad2 is not None
    from horizon_nav.core.imu.sky_calibration import refine_with_press

    R0 = start[0] @ _frame(info.star.t_ns, info.body)
    R1 = np.asarray(fix.pose.R_cam_from_body) @ _frame(info.horizon.t_ns, info.body)
    new, accepted, reason = refine_with_press(
        calibration, slew, R0, start[1], R1, fix.attitude_covariance_horizon_rad2,
        bias_sigma_rad_s=bias_sigma_rad_s,
    )  # fmt: skip
    out: dict[str, Any] = {"accepted": accepted, "reason": reason}
    if accepted:
        out["calibration"] = new.to_json()
        out["summary"] = new.summary()
    return out


def _skip_reason(calibration: ImuCalibration | None, slew: Slew | None, fix: LocateFix
                 ) -> str | None:  # fmt: skip
    if calibration is None:
        return "no sky calibration to refine (run `horizon-nav calibrate-imu`)"
    if slew is None or slew.rate_sensitivity is None:
        return "the slew carries no sensitivities"
    status = None if fix.integrity is None else fix.integrity.status
    if status != "ok":
        return f"the fix is {status or 'without an integrity test'}: it refines nothing"
    if fix.attitude_covariance_horizon_rad2 is None:
        return "the fit held the attitude: the horizon says nothing about it"
    return None


def _frame(t_ns: int, body: str) -> F64:
    """Body-from-the-frame-the-slew-was-integrated-in (module docstring)."""
    if body == "earth":
        return np.eye(3)
    from horizon_nav.core.stars.frames import R_body_from_icrs

    out: F64 = np.asarray(R_body_from_icrs(t_ns, body), dtype=np.float64)
    return out
