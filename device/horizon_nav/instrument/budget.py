"""Error budget: pointing, pixel noise and DEM resolution -> the expected position error.

The model (a linearised, translation-only view of the horizon-profile fit, height pinned by
the DEM as in `locate_profile`):

A horizon point at range ``R`` is measured as an elevation angle at a fixed image column. A
shift of the observer changes it by ``c dx / R``: ``c_lat = s cos a + e sin a`` for a lateral
shift and ``c_depth = e cos a - s sin a`` along the boresight, where ``a`` is the point's
azimuth off the boresight, ``e`` its elevation and ``s = de/da`` the slope of the horizon
profile there. The geometry factors ``G = rms(c)`` over the visible horizon are small: the
horizon is nearly flat in the image, so a lateral shift shows only through the profile's
slopes (``G_lat ~ 0.1``) and a boresight shift only through ``e`` and the slopes across the
narrow field (``G_depth ~ 0.04``); the paper's "errors largest along the boresight".

Angular errors, per axis (rad):

- pointing ``sigma_p`` (star attitude + gyro through the slew): common to every point, it
  does not average down. A yaw error is a lateral shift of ``R sigma_p`` (one range: the two
  are indistinguishable); a pitch error, with the height pinned, leaks into the boresight
  through ``G_depth``;
- pixel noise ``sigma_px IFOV / sqrt(N_eff)``, independent per point;
- the DEM: a crest misplaced by up to half a post ``d`` on terrain of slope ``m`` is
  ``m d / sqrt(12)`` high or low (plus the map's own vertical error ``sigma_v``), i.e.
  ``sqrt(sigma_v^2 + m^2 d^2 / 12) / R`` per point, independent only between DEM posts:
  ``N_dem = hfov R / d`` of them along the horizon.

Position (m), 1 sigma::

    sigma_lat   = R sqrt(sigma_p^2 + (sigma_pix^2 + sigma_dem^2) / G_lat^2)
    sigma_depth = R sqrt(sigma_p^2 + sigma_pix^2 + sigma_dem^2) / G_depth

and the horizontal error is the 2-D Gaussian of those two (median and p95 by quadrature).

Defaults (`GLD100_SURVEY`): ``R`` = 3.95 km, ``G_lat`` = 0.086, ``G_depth`` = 0.044, the
medians over 395 sites of the batch's set-up on GLD100 (25-26 N 30-31 E, observer 1.7 m up,
level boresight, paper camera; `survey.survey_geometry` recomputes them, `KEPLER_SURVEY` is the
same on the Kepler LOLA DEM).

Validation against measured batches (BENCHMARKS.md, TDLT, 0.1 px pixel noise, 512 points;
`batch_validation`):

- GLD100, attitude not perturbed, map = truth (no DEM term): model median horizontal 0.18 m,
  measured 0.378 m (measured / model = 2.1). The error scales as ``R / G`` and both vary a lot
  between sites, so the median of the product is above the product of the medians; the
  per-site information matrix on the actual profiles (`survey.survey_geometry`) gives
  0.37 m (ratio 1.03) and p95 5.9 m (measured 7.4 m);
- Kepler, 25" attitude noise per axis, map resampled from 47 m to 118 m: model median 12.0 m,
  measured 13.7 m (ratio 1.14); pointing dominates.
"""

from __future__ import annotations

import math
from dataclasses import asdict, dataclass
from typing import Final

import numpy as np

ARCSEC_RAD: Final = math.pi / (180.0 * 3600.0)


@dataclass(frozen=True)
class Geometry:
    """Range and geometry factors of a site's visible horizon (module docstring)."""

    range_m: float
    g_lateral: float
    g_depth: float
    source: str = ""


GLD100_SURVEY: Final = Geometry(
    range_m=3950.0,
    g_lateral=0.086,
    g_depth=0.044,
    source="medians of 395 batch-like sites on GLD100, 25-26 N 30-31 E "
    "(survey_geometry, sites=400, seed=1234)",
)
KEPLER_SURVEY: Final = Geometry(
    range_m=14600.0,
    g_lateral=0.142,
    g_depth=0.171,
    source="medians of 387 batch-like sites on kepler_lola_47m_ortho, 7.95-8.30 N "
    "38.18-37.84 W (survey_geometry, sites=400, seed=1234)",
)

MEASURED_GLD100_TDLT_MEDIAN_M: Final = 0.378
"""BENCHMARKS.md: 2,500 GLD100 runs, TDLT, 0.1 px pixel noise, attitude not perturbed."""
MEASURED_KEPLER_REALISTIC_MEDIAN_M: Final = 13.7
"""BENCHMARKS.md: 500 Kepler runs, TDLT, truth 47 m LOLA, map resampled to 118 m, 25" noise."""


@dataclass(frozen=True)
class BudgetInputs:
    """Inputs of `error_budget`. Defaults: the handheld (HQ + 12.5 mm) on a 118 m DEM."""

    pointing_arcsec: float = 20.0  # per axis at the horizon image: the paper's 20-30"
    pixel_noise_px: float = 0.1  # per horizon point (the paper; measured 0.025 px rendered)
    ifov_rad: float = 1.24e-4  # HQ 1.55 um behind 12.5 mm
    hfov_rad: float = math.radians(28.2)
    n_points: int = 512
    correlation_points: float = 1.0  # neighbouring points sharing one noise sample
    dem_resolution_m: float = 118.0  # GLD100 post spacing; 0: the map is the truth
    dem_slope: float = math.tan(math.radians(15.0))
    dem_vertical_sigma_m: float = 0.0
    geometry: Geometry = GLD100_SURVEY

    def __post_init__(self) -> None:
        for key in (
            "pointing_arcsec",
            "pixel_noise_px",
            "dem_resolution_m",
            "dem_slope",
            "dem_vertical_sigma_m",
        ):
            if getattr(self, key) < 0:
                raise ValueError(f"{key} must be >= 0, got {getattr(self, key)}")
        if self.ifov_rad <= 0 or self.hfov_rad <= 0 or self.n_points < 1:
            raise ValueError("ifov_rad, hfov_rad > 0 and n_points >= 1 needed")
        if self.correlation_points < 1:
            raise ValueError("correlation_points must be >= 1")
        g = self.geometry
        if g.range_m <= 0 or g.g_lateral <= 0 or g.g_depth <= 0:
            raise ValueError("range and geometry factors must be positive")


@dataclass(frozen=True)
class Budget:
    """`error_budget`'s result: angular terms (urad) and position errors (m)."""

    pointing_urad: float
    pixel_urad: float  # after averaging over N_eff points
    dem_urad: float  # after averaging over N_dem posts
    n_eff: float
    n_dem: float
    sigma_lateral_m: float
    sigma_depth_m: float
    sigma_horizontal_m: float  # sqrt(lat^2 + depth^2)
    median_horizontal_m: float
    p95_horizontal_m: float
    dominant: str

    def to_json(self) -> dict[str, float | str]:
        return asdict(self)


def radial_quantile(sigma_x: float, sigma_y: float, q: float) -> float:
    """Quantile ``q`` of ``sqrt(x^2 + y^2)`` for independent ``x ~ N(0, sx^2)``, ``y ~ N(0,
    sy^2)``: ``P(r < m) = integral over |x| < m of pdf(x) P(|y| < sqrt(m^2 - x^2))``, with
    ``x = m sin(phi)`` (smooth, also for a degenerate ellipse), then bisection on ``m``."""
    s_major, s_minor = max(sigma_x, sigma_y), min(sigma_x, sigma_y)
    if s_major <= 0:
        return 0.0
    phi = (np.arange(512) + 0.5) * (math.pi / 512) - 0.5 * math.pi
    erf = np.frompyfunc(math.erf, 1, 1)

    def cdf(m: float) -> float:
        x = m * np.sin(phi)
        pdf = np.exp(-0.5 * (x / s_major) ** 2) / (s_major * math.sqrt(2.0 * math.pi))
        half = m * np.cos(phi)
        inner = (
            np.ones_like(half)
            if s_minor <= 0
            else erf(half / (s_minor * math.sqrt(2.0))).astype(np.float64)
        )
        return float(np.sum(pdf * inner * m * np.cos(phi)) * (math.pi / 512))

    lo, hi = 0.0, 10.0 * (s_major + s_minor)
    for _ in range(60):
        mid = 0.5 * (lo + hi)
        lo, hi = (mid, hi) if cdf(mid) < q else (lo, mid)
    return 0.5 * (lo + hi)


def error_budget(inputs: BudgetInputs = BudgetInputs()) -> Budget:
    """Expected position error of one fix (see the module docstring for the model)."""
    g = inputs.geometry
    r = g.range_m
    n_eff = inputs.n_points / inputs.correlation_points
    sig_p = inputs.pointing_arcsec * ARCSEC_RAD
    sig_pix = inputs.pixel_noise_px * inputs.ifov_rad / math.sqrt(n_eff)
    d = inputs.dem_resolution_m
    if d > 0:
        n_dem = min(max(inputs.hfov_rad * r / d, 1.0), float(inputs.n_points))
        sig_h = math.sqrt(inputs.dem_vertical_sigma_m**2 + (inputs.dem_slope * d) ** 2 / 12.0)
    else:
        n_dem = float(inputs.n_points)
        sig_h = inputs.dem_vertical_sigma_m
    sig_dem = sig_h / r / math.sqrt(n_dem)
    lat = r * math.sqrt(sig_p**2 + (sig_pix**2 + sig_dem**2) / g.g_lateral**2)
    depth = r * math.sqrt(sig_p**2 + sig_pix**2 + sig_dem**2) / g.g_depth
    terms = {"pointing": sig_p, "pixel noise": sig_pix, "DEM": sig_dem}
    return Budget(
        pointing_urad=sig_p * 1e6,
        pixel_urad=sig_pix * 1e6,
        dem_urad=sig_dem * 1e6,
        n_eff=n_eff,
        n_dem=n_dem,
        sigma_lateral_m=lat,
        sigma_depth_m=depth,
        sigma_horizontal_m=math.hypot(lat, depth),
        median_horizontal_m=radial_quantile(lat, depth, 0.5),
        p95_horizontal_m=radial_quantile(lat, depth, 0.95),
        dominant=max(terms, key=lambda k: terms[k]),
    )


def batch_validation() -> dict[str, float]:
    """The model at two measured batches' set-ups (module docstring) against their medians:
    GLD100 with pixel noise alone, and Kepler with 25" attitude noise and a 118 m map."""
    paper = {"ifov_rad": math.radians(30.0) / 1024, "hfov_rad": math.radians(30.0)}
    ideal = error_budget(
        BudgetInputs(pointing_arcsec=0.0, dem_resolution_m=0.0, geometry=GLD100_SURVEY, **paper)
    )
    realistic = error_budget(
        BudgetInputs(pointing_arcsec=25.0, dem_resolution_m=118.0, geometry=KEPLER_SURVEY, **paper)
    )
    return {
        "model_median_horizontal_m": ideal.median_horizontal_m,
        "measured_median_horizontal_m": MEASURED_GLD100_TDLT_MEDIAN_M,
        "measured_over_model": MEASURED_GLD100_TDLT_MEDIAN_M / ideal.median_horizontal_m,
        "realistic_model_median_horizontal_m": realistic.median_horizontal_m,
        "realistic_measured_median_horizontal_m": MEASURED_KEPLER_REALISTIC_MEDIAN_M,
        "realistic_measured_over_model": (
            MEASURED_KEPLER_REALISTIC_MEDIAN_M / realistic.median_horizontal_m
        ),
    }
