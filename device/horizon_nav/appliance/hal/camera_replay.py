"""Replay a capture bundle's two frames: the star image, then the horizon image.

`ReplayCamera.capture` returns them in that order, bit for bit, with the bundle's times
(``t_ns`` mid-exposure), exposures and gains (the requested settings are only noted in the
metadata: a recording cannot be re-exposed); a third capture is a `ReplayExhausted`. Like a
real camera, a capture blocks on the clock until its frame has been read out (the recorded
mid-exposure time plus half the exposure), so an `imu_replay.ReplayImu` on the same clock has
handed out the samples up to it; with a manual `SimClock` that wait is instant. Start the
clock at the bundle's star time (`imu_replay.replay_clock`).
"""

from __future__ import annotations

import logging
import math
from pathlib import Path

from horizon_nav.appliance.hal.base import Clock, Frame, HalError
from horizon_nav.appliance.hal.imu_replay import load_replay_bundle
from horizon_nav.core.bundle import Bundle

log = logging.getLogger(__name__)
ROLES = ("star", "horizon")


class ReplayExhausted(HalError):
    """More frames were asked of a replay than the bundle holds."""


class ReplayCamera:
    """`Camera` replaying ``bundle``'s star and horizon frames on ``clock``."""

    def __init__(self, bundle: Bundle | str | Path, *, clock: Clock) -> None:
        self.bundle = load_replay_bundle(bundle, device="replay camera")
        self.clock = clock
        self.name = f"replay {self.bundle.info.bundle_id}"
        self._next = 0
        self._closed = False

    @property
    def remaining(self) -> int:
        """Frames not handed out yet (2, 1 or 0)."""
        return len(ROLES) - self._next

    def capture(self, *, exposure_s: float, gain: float) -> Frame:
        if self._closed:
            raise HalError("replay camera: capture() after close(); open a new ReplayCamera")
        info = self.bundle.info
        if self._next >= len(ROLES):
            raise ReplayExhausted(
                f"replay camera: the bundle {info.bundle_id} ({self.bundle.path}) holds 2 frames "
                f"(star, horizon), both handed out; capture {self._next + 1} has no recording. "
                "The state machine took more frames than the recorded press did (an exposure "
                "retry?): replay with the recorded settings, or record a new bundle"
            )
        role = ROLES[self._next]
        exposure = info.star if role == "star" else info.horizon
        image = self.bundle.star if role == "star" else self.bundle.horizon
        self._next += 1
        if not (
            math.isclose(exposure_s, exposure.exposure_s, rel_tol=1e-6)
            and math.isclose(gain, exposure.gain, rel_tol=1e-6)
        ):
            log.info(
                "replay camera: %s frame asked with %g s, gain %g; the recording has %g s, "
                "gain %g (returned as recorded)",
                role,
                exposure_s,
                gain,
                exposure.exposure_s,
                exposure.gain,
            )
        t_end = exposure.t_ns + round(0.5 * exposure.exposure_s * 1e9)
        wait_s = (t_end - self.clock.now_ns()) * 1e-9
        if wait_s > 0:
            self.clock.sleep(wait_s)
        return Frame(
            image=image.copy(),
            t_ns=int(exposure.t_ns),
            exposure_s=float(exposure.exposure_s),
            gain=float(exposure.gain),
            saturated_dn=65535,
            metadata={
                "backend": "replay",
                "bundle_id": info.bundle_id,
                "bundle_path": str(self.bundle.path),
                "role": role,
                "requested_exposure_s": float(exposure_s),
                "requested_gain": float(gain),
            },
        )

    def close(self) -> None:
        self._closed = True
