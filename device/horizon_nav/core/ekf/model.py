"""Constant-velocity process model with white-acceleration noise, for irregular time steps.

Per axis the state is (position, velocity); a white acceleration of power spectral density
``q`` (m^2/s^3) over a step ``dt`` adds the covariance ``q [[dt^3/3, dt^2/2], [dt^2/2, dt]]``
(the continuous-time model discretised exactly). The noise is given as its square root,
``sigma_accel`` in m/s^1.5 (= m/s^2/sqrt(Hz)), horizontal and vertical apart: a walker's
vertical speed follows the ground slope and changes faster than its heading.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np
from numpy.typing import NDArray

F64 = NDArray[np.float64]


@dataclass(frozen=True)
class ConstantVelocity:
    """``horizontal_accel`` / ``vertical_accel``: sqrt of the white-acceleration PSD (m/s^1.5)
    in the local horizontal plane and along the local vertical. 0.05 m/s^1.5 lets a walker's
    velocity wander by about 0.07 m/s over 2 s."""

    horizontal_accel: float = 0.05
    vertical_accel: float = 0.05

    def __post_init__(self) -> None:
        for name in ("horizontal_accel", "vertical_accel"):
            v = getattr(self, name)
            if not (np.isfinite(v) and v >= 0.0):
                raise ValueError(f"{name} must be finite and >= 0 m/s^1.5, got {v}")

    def transition(self, dt_s: float) -> F64:
        """State transition (6, 6) over ``dt_s``."""
        F = np.eye(6)
        F[:3, 3:] = np.eye(3) * dt_s
        return F

    def process_noise(self, dt_s: float, up_body: F64 | None = None) -> F64:
        """Process covariance (6, 6) over ``dt_s``; ``up_body`` the local vertical (3,) in
        the body frame (None: isotropic with the horizontal value)."""
        if up_body is None:
            A = np.eye(3) * self.horizontal_accel**2
        else:
            u = np.asarray(up_body, dtype=np.float64)
            u = u / np.linalg.norm(u)
            vertical = np.outer(u, u)
            A = (self.horizontal_accel**2 * (np.eye(3) - vertical)
                 + self.vertical_accel**2 * vertical)  # fmt: skip
        Q = np.zeros((6, 6))
        Q[:3, :3] = A * dt_s**3 / 3.0
        Q[:3, 3:] = A * dt_s**2 / 2.0
        Q[3:, :3] = A * dt_s**2 / 2.0
        Q[3:, 3:] = A * dt_s
        return Q
