"""The filter Monte Carlo set-up (what ``config`` in the JSON holds)."""

from __future__ import annotations

from dataclasses import asdict, dataclass
from typing import Any, Literal

from horizon_nav.sim.trajectories import SCENARIOS

Fixes = Literal["pipeline", "gaussian"]
FIXES: tuple[Fixes, ...] = ("pipeline", "gaussian")


@dataclass(frozen=True)
class FilterMcConfig:
    """One scenario's Monte Carlo.

    ``fixes``: ``pipeline`` runs the horizon-profile fix and solver on the horizon ray-traced
    at the true pose of every epoch, with the filter's prediction as its prior and the
    solver's covariance as R; ``gaussian`` draws each fix as truth + N(0, R) with R diagonal
    in the camera frame (``gaussian_sigma_cam_m``: lateral, vertical, boresight), a quick mode
    that tests the filter, not the pipeline.
    Pipeline fixes are realistic by default (`filter_mc.realism`: the truth is the map plus
    the relief it does not hold, the focal length off, pixel noise drawn in
    ``pixel_noise_range_px``, each image's attitude from the star-and-slew chain through the
    ``imu`` model); ``ideal`` is the paper's set-up (truth = map, pixel noise
    ``pixel_noise_px``, attitude noise ``attitude_noise_arcsec``). ``shared_fix_errors``
    (True, as the device): the filter is told which part of each fix's error later fixes of
    the same view share (`core.ekf.shared_error`: everything but the pixel noise and the
    press's attitude, plus the map's height under the camera) and fuses them by split
    covariance intersection; False fuses the fixes as independent (`--independent-fixes`).
    The filter starts at truth + N(0, P0): ``prior_sigma_m`` horizontal per axis,
    ``prior_vertical_sigma_m``, ``velocity_sigma_m_s`` per axis.
    """

    dem: str
    scenario: str
    runs: int
    region: tuple[float, float, float, float]
    fixes: str = "pipeline"
    seed: int = 0
    duration_s: float = 60.0
    interval_s: float = 2.0
    speed_m_s: float = 1.0  # traverse
    prior_sigma_m: float = 100.0
    prior_vertical_sigma_m: float = 5.0
    velocity_sigma_m_s: float = 0.5
    accel_noise_horizontal: float = 0.05  # filter process noise, m/s^1.5
    accel_noise_vertical: float = 0.05
    gate_probability: float = 0.999
    surface_constraint: bool = False  # the pipeline's fixes already hold it
    surface_sigma_m: float = 1.0
    solver: str = "tdlt"
    pixel_noise_px: float = 0.1
    attitude_noise_arcsec: float = 5.0
    observed_points: int = 512
    fit_prior_floor_m: float = 20.0  # the fit's grid covers at least +-2x this around the track
    gaussian_sigma_cam_m: tuple[float, float, float] = (2.0, 1.0, 5.0)
    height_above_ground_m: float = 1.7
    max_range_m: float = 150_000.0
    map_dem: str | None = None
    ideal: bool = False
    imu: str = "mems"
    pixel_noise_range_px: tuple[float, float] = (0.1, 0.3)
    shared_fix_errors: bool = True

    def __post_init__(self) -> None:
        if self.scenario not in SCENARIOS:
            raise ValueError(f"--scenario must be one of {', '.join(SCENARIOS)}, got "
                             f"{self.scenario!r}")  # fmt: skip
        if self.fixes not in FIXES:
            raise ValueError(f"--fixes must be one of {', '.join(FIXES)}, got {self.fixes!r}")
        if self.solver not in ("tdlt", "epnp", "sqpnp"):
            raise ValueError(f"--solver must be tdlt, epnp or sqpnp, got {self.solver!r}")
        if self.runs < 1:
            raise ValueError(f"--runs must be >= 1, got {self.runs}")
        la0, la1, lo0, lo1 = self.region
        if not (-90.0 <= la0 < la1 <= 90.0) or not lo0 < lo1:
            raise ValueError(f"--region LATMIN LATMAX LONMIN LONMAX must be ordered, got "
                             f"{self.region}")  # fmt: skip
        if not (self.interval_s > 0 and self.duration_s >= self.interval_s):
            raise ValueError(f"need --interval-s > 0 and --duration-s >= it, got "
                             f"{self.interval_s}, {self.duration_s}")  # fmt: skip
        positive = ("prior_sigma_m", "prior_vertical_sigma_m", "velocity_sigma_m_s",
                    "surface_sigma_m", "fit_prior_floor_m")  # fmt: skip
        for name in positive:
            if not getattr(self, name) > 0:
                raise ValueError(f"{name} must be > 0, got {getattr(self, name)}")
        if min(self.gaussian_sigma_cam_m) <= 0:
            raise ValueError(f"--gaussian-sigma-m must be > 0, got {self.gaussian_sigma_cam_m}")
        if not 0.0 < self.gate_probability < 1.0:
            raise ValueError(f"--gate-probability must be in (0, 1), got {self.gate_probability}")
        if self.observed_points < 16 or not self.max_range_m > 0:
            raise ValueError(f"need --observed-points >= 16 and --max-range-m > 0, got "
                             f"{self.observed_points}, {self.max_range_m}")  # fmt: skip
        if self.speed_m_s < 0 or self.pixel_noise_px < 0 or self.attitude_noise_arcsec < 0:
            raise ValueError("--speed-m-s, pixel and attitude noise must be >= 0")
        if self.imu not in ("mems", "tactical"):
            raise ValueError(f"--imu must be mems or tactical, got {self.imu!r}")
        lo, hi = self.pixel_noise_range_px
        if not 0.0 <= lo <= hi:
            raise ValueError(f"pixel noise range must be 0 <= lo <= hi, got ({lo}, {hi})")

    def to_json(self) -> dict[str, Any]:
        d = asdict(self)
        d["region"] = list(self.region)
        d["gaussian_sigma_cam_m"] = list(self.gaussian_sigma_cam_m)
        d["pixel_noise_range_px"] = list(self.pixel_noise_range_px)
        return d

    @classmethod
    def from_json(cls, d: dict[str, Any]) -> FilterMcConfig:
        tuples: dict[str, Any] = {k: tuple(d[k]) for k in ("region", "gaussian_sigma_cam_m",
                                           "pixel_noise_range_px") if k in d}  # fmt: skip
        return cls(**{**d, **tuples})
