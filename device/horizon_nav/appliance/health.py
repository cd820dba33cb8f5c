"""Device health from what really happened: the camera's frame outcomes, the IMU's samples.

Each tracker turns outcomes into a status the Health message reports (`DeviceStatus`-like
strings: "ok", "degraded", "fault", "unknown") with a sentence of detail for the screen.
"""

from __future__ import annotations

from dataclasses import dataclass

S = 1_000_000_000


@dataclass
class CameraHealth:
    """Frame outcomes: ``frames`` delivered, ``errors`` (capture calls that failed),
    ``consecutive_errors`` since the last good frame, ``last_error`` and when."""

    frames: int = 0
    errors: int = 0
    consecutive_errors: int = 0
    last_error: str | None = None
    last_error_t_ns: int | None = None
    last_frame_t_ns: int | None = None

    def ok(self, t_ns: int) -> None:
        self.frames += 1
        self.consecutive_errors = 0
        self.last_frame_t_ns = t_ns

    def failed(self, reason: str, t_ns: int) -> None:
        self.errors += 1
        self.consecutive_errors += 1
        self.last_error, self.last_error_t_ns = reason, t_ns

    def status(self) -> tuple[str, str]:
        """("unknown" before any frame, "ok", "degraded" after a failed frame, "fault" after
        three in a row), and the detail."""
        if self.consecutive_errors >= 3:
            n, why = self.consecutive_errors, self.last_error
            return "fault", f"{n} frames failed in a row ({why}): check the camera cable"
        if self.consecutive_errors > 0:
            return "degraded", f"the last frame failed: {self.last_error}"
        if self.frames == 0:
            return "unknown", "no frame taken yet"
        return "ok", ""
