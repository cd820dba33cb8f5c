"""Timestamped IMU samples and their checks (gaps, order, finiteness)."""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np
from numpy.typing import ArrayLike, NDArray

F64 = NDArray[np.float64]
I64 = NDArray[np.int64]


class ImuDataError(ValueError):
    """IMU samples that cannot be used as given (the message says what and what to do)."""


@dataclass(frozen=True)
class ImuSamples:
    """Gyro and accelerometer samples in the IMU frame.

    ``t_ns`` (N,) int64 UTC ns, strictly increasing; ``gyro_rad_s`` (N, 3) angular rate of the
    IMU frame relative to inertial space, expressed in the IMU frame; ``accel_m_s2`` (N, 3)
    specific force (what an accelerometer reads: +g up when at rest). Use `from_arrays` to
    build one with checks.
    """

    t_ns: I64
    gyro_rad_s: F64
    accel_m_s2: F64

    @classmethod
    def from_arrays(
        cls, t_ns: ArrayLike, gyro_rad_s: ArrayLike, accel_m_s2: ArrayLike
    ) -> ImuSamples:
        t = np.asarray(t_ns)
        if not np.issubdtype(t.dtype, np.integer):
            raise ImuDataError("t_ns must be integers (UTC nanoseconds)")
        t = t.astype(np.int64)
        g = np.asarray(gyro_rad_s, dtype=np.float64)
        a = np.asarray(accel_m_s2, dtype=np.float64)
        n = t.shape[0] if t.ndim == 1 else -1
        if t.ndim != 1 or g.shape != (n, 3) or a.shape != (n, 3):
            raise ImuDataError(
                f"IMU arrays must be t_ns (N,), gyro (N, 3), accel (N, 3); got {t.shape}, "
                f"{g.shape}, {a.shape}"
            )
        if n < 2:
            raise ImuDataError(f"need at least 2 IMU samples, got {n}")
        bad = ~(np.isfinite(g).all(axis=1) & np.isfinite(a).all(axis=1))
        if bad.any():
            first = int(np.flatnonzero(bad)[0])
            raise ImuDataError(
                f"{int(bad.sum())} IMU samples hold NaN or inf (first at index {first}, t_ns "
                f"{int(t[first])}); the sensor glitched: drop those rows or re-capture"
            )
        dt = np.diff(t)
        if np.any(dt <= 0):
            k = int(np.flatnonzero(dt <= 0)[0])
            raise ImuDataError(
                f"IMU timestamps are not strictly increasing at index {k + 1} ({int(t[k])} -> "
                f"{int(t[k + 1])} ns); sort the samples and drop duplicates"
            )
        return cls(t, g, a)

    def __len__(self) -> int:
        return int(self.t_ns.shape[0])

    @property
    def median_period_s(self) -> float:
        return float(np.median(np.diff(self.t_ns))) * 1e-9

    def window(self, t0_ns: int, t1_ns: int) -> ImuSamples:
        """The samples with ``t0_ns <= t <= t1_ns`` (possibly fewer than 2: no checks)."""
        m = (self.t_ns >= t0_ns) & (self.t_ns <= t1_ns)
        return ImuSamples(self.t_ns[m], self.gyro_rad_s[m], self.accel_m_s2[m])


@dataclass(frozen=True)
class Gap:
    """A stretch without samples longer than allowed."""

    start_ns: int  # last sample before the gap
    end_ns: int  # first sample after it

    @property
    def duration_s(self) -> float:
        return (self.end_ns - self.start_ns) * 1e-9


def find_gaps(samples: ImuSamples, *, max_gap_s: float) -> list[Gap]:
    """Intervals between consecutive samples longer than ``max_gap_s``."""
    dt = np.diff(samples.t_ns)
    idx = np.flatnonzero(dt > max_gap_s * 1e9)
    return [Gap(int(samples.t_ns[i]), int(samples.t_ns[i + 1])) for i in idx]
