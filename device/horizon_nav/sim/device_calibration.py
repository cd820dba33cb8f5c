"""The sky calibration of a simulated device: what its owner would have done before the first
press.

A simulated device (seed ``S``) carries one IMU unit (`ImuUnitErrors.for_device`). Real
devices are calibrated on the sky before use (``horizon-nav calibrate-imu``), so by default the
simulated one is too: a simulated 10-image session of that unit (`simulate_calibration_session`,
star attitudes drawn with the Wahba covariance of the paper's camera: ``stars="fast"``) solved by
`calibrate_on_sky`. The result is cached as JSON under the cache directory (a session takes
about 2 s to simulate and solve), keyed by everything it depends on. Uncalibrated devices are
an explicit choice of the caller (``calibration=None``).
"""

from __future__ import annotations

import json
import logging
from dataclasses import dataclass
from pathlib import Path

import numpy as np

from horizon_nav.core.imu.calibration import CalibrationError, ImuCalibration
from horizon_nav.core.imu.sky_calibration import SkyCalibration, calibrate_on_sky
from horizon_nav.sim.imu import PROFILES, REFERENCE_TEMPERATURE_C, ImuUnitErrors
from horizon_nav.sim.imu_calibration_session import (
    SessionSimOptions,
    SimulatedSession,
    simulate_calibration_session,
)

log = logging.getLogger(__name__)
CACHE_VERSION = 1  # bump when the session simulator or the solver changes what they produce


@dataclass(frozen=True)
class SimCalibrationRequest:
    """Which device and which session: ``profile`` (`sim.imu.PROFILES`), the device ``seed``,
    the ``body`` and ``temperature_c`` of the session, ``images`` in it."""

    profile: str = "mems"
    seed: int = 0
    body: str = "moon"
    temperature_c: float = REFERENCE_TEMPERATURE_C
    images: int = 10

    @property
    def key(self) -> str:
        return (
            f"v{CACHE_VERSION}-{self.profile}-seed{self.seed}-{self.body}-"
            f"{self.temperature_c:+.1f}C-{self.images}img"
        )


def simulate_device_session(request: SimCalibrationRequest) -> SimulatedSession:
    """The session of the device's own unit (its session noise drawn from the seed too)."""
    if request.profile not in PROFILES:
        raise ValueError(f"unknown IMU profile {request.profile!r}: one of {sorted(PROFILES)}")
    unit = ImuUnitErrors.for_device(PROFILES[request.profile], request.seed)
    options = SessionSimOptions(
        n_images=request.images,
        imu_profile=request.profile,
        body=request.body,
        temperature_c=request.temperature_c,
    )
    rng = np.random.default_rng([int(request.seed), 2])
    return simulate_calibration_session(options, rng=rng, unit=unit)


def solve_device_session(request: SimCalibrationRequest) -> ImuCalibration:
    """Simulate and solve (no cache); a session that fails is a bug here, so it raises."""
    sim = simulate_device_session(request)
    out = calibrate_on_sky(sim.session, created_utc="simulated")
    if not isinstance(out, SkyCalibration):
        raise RuntimeError(f"the simulated calibration session failed: {out.reason}")
    return out.calibration


def sim_device_calibration(
    request: SimCalibrationRequest, cache_dir: Path | None
) -> ImuCalibration:
    """The device's calibration, from the cache when it holds this request's (``cache_dir``
    None: no cache). A cache file that does not read is solved again and rewritten."""
    path = (
        None if cache_dir is None else Path(cache_dir) / "imu_calibration" / f"{request.key}.json"
    )
    if path is not None and path.exists():
        try:
            return ImuCalibration.from_json(json.loads(path.read_text()), str(path))
        except (OSError, ValueError, CalibrationError) as exc:
            log.warning("%s: unreadable (%s); calibrating again", path, exc)
    cal = solve_device_session(request)
    if path is not None:
        try:
            path.parent.mkdir(parents=True, exist_ok=True)
            cal.save(path)
        except OSError as exc:  # a read-only or full cache costs 2 s per run, nothing more
            log.warning("could not cache the simulated calibration at %s: %s", path, exc)
    return cal
