"""How rough the ground is below what the DEM resolves, measured from the DEM itself.

A DEM holds the relief at its resolved wavelengths; what it smooths away is the continuation of
that relief to shorter waves. Lunar and terrestrial topography is self-affine over 100 m to a
few km (LOLA deviograms give Hurst exponents of 0.7-0.95 at 57 m to 2.7 km baselines; Rosenburg
et al. 2011, JGR 116, E02001), so the relief the DEM lacks follows from its own structure
function at resolved lags:

* the **deviogram** ``v(L) = sqrt(<(h(x + L) - h(x))^2>)`` at ``lags_resolutions`` multiples of
  the effective resolution (resolved, so the DEM's smoothing barely touches them), east and
  north, over a disc round the site;
* a least-squares line through ``log v`` against ``log L`` gives the Hurst exponent ``H`` and
  ``v`` at the resolution;
* for an isotropic 2-D fractional-Brownian surface (power spectrum ``C k^-(2 + 2H)``) the
  variance of the waves shorter than ``res`` is ``D(L) (res / L)^2H / (4H (2 pi)^2H I(H))`` with
  ``D = v^2`` and ``I(H) = Gamma(1 - H) / (2^(2H+1) H Gamma(1 + H))`` (the integral of
  ``x^(-1-2H) (1 - J0(x))``): `sub_resolution_sigma`.

On GLD100's Taurus-Serenitatis batch area (25-26 N, 30-31 E) this gives about 4 m RMS in
waves under 300 m and H ~ 0.8; on the mare a metre or two. The product's stated accuracy
(10-20 m) also holds errors at resolved wavelengths (stereo artefacts), which change a horizon
differently; `core.dem.relief` builds either kind of truth.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np

from horizon_nav.core.dem.terrain import Terrain
from horizon_nav.core.raytrace import terrain_heights

LAGS_RESOLUTIONS = (2.0, 4.0, 8.0)
HURST_RANGE = (0.3, 0.95)  # beyond it a fit over three lags is not trusted


@dataclass(frozen=True)
class Roughness:
    """The DEM's deviogram at ``lags_m`` (``rms_difference_m``), the fitted ``hurst``, and
    ``sub_resolution_sigma_m``: the RMS of the relief in waves shorter than ``resolution_m``."""

    resolution_m: float
    lags_m: tuple[float, ...]
    rms_difference_m: tuple[float, ...]
    hurst: float
    sub_resolution_sigma_m: float
    samples: int

    def to_json(self) -> dict[str, float | int | list[float]]:
        return {
            "resolution_m": self.resolution_m,
            "lags_m": list(self.lags_m),
            "rms_difference_m": list(self.rms_difference_m),
            "hurst": self.hurst,
            "sub_resolution_sigma_m": self.sub_resolution_sigma_m,
            "samples": self.samples,
        }


def fbm_structure_integral(hurst: float) -> float:
    """``I(H) = int_0^inf x^(-1-2H) (1 - J0(x)) dx`` in closed form (0 < H < 1)."""
    h = hurst
    return float(math.gamma(1.0 - h) / (2.0 ** (2.0 * h + 1.0) * h * math.gamma(1.0 + h)))


def sub_resolution_sigma(rms_difference_m: float, lag_m: float, resolution_m: float,
                         hurst: float) -> float:  # fmt: skip
    """RMS of a 2-D fBm's waves shorter than ``resolution_m`` given its deviogram value
    ``rms_difference_m`` at ``lag_m`` (module docstring)."""
    h = hurst
    ratio = (resolution_m / lag_m) ** (2.0 * h) / (
        4.0 * h * (2.0 * math.pi) ** (2.0 * h) * fbm_structure_integral(h)
    )
    return float(rms_difference_m * math.sqrt(ratio))


def measure_roughness(
    terrain: Terrain,
    lat_deg: float,
    lon_deg: float,
    *,
    radius_m: float,
    resolution_m: float,
    samples: int = 20_000,
    seed: int = 0,
    lags_resolutions: tuple[float, ...] = LAGS_RESOLUTIONS,
) -> Roughness:
    """The deviogram of ``terrain`` round (lat, lon) within ``radius_m`` and what it implies
    below ``resolution_m``; ValueError when too few points have heights there."""
    rng = np.random.default_rng([seed, 9191])
    r_body = terrain.body.mean_radius_m
    lat0, lon0 = math.radians(lat_deg), math.radians(lon_deg)
    rad = radius_m * np.sqrt(rng.uniform(0.0, 1.0, samples))
    ang = rng.uniform(0.0, 2.0 * math.pi, samples)
    lat = lat0 + rad * np.cos(ang) / r_body
    coslat = np.maximum(np.cos(lat), 1e-9)
    lon = lon0 + rad * np.sin(ang) / (r_body * coslat)
    h0, _ = terrain_heights(terrain, lat, lon)
    lags = tuple(k * resolution_m for k in lags_resolutions)
    rms: list[float] = []
    for lag in lags:
        d_e, _ = terrain_heights(terrain, lat, lon + lag / (r_body * coslat))
        d_n, _ = terrain_heights(terrain, lat + lag / r_body, lon)
        diffs = np.concatenate((d_e - h0, d_n - h0))
        diffs = diffs[np.isfinite(diffs)]
        if diffs.size < 100:
            raise ValueError(
                f"only {diffs.size} height pairs at lag {lag:.0f} m round {lat_deg:.3f}, "
                f"{lon_deg:.3f}: the DEM has too few heights there to measure its roughness"
            )
        rms.append(float(np.sqrt(np.mean(diffs * diffs))))
    slope, intercept = np.polyfit(np.log(lags), np.log(np.maximum(rms, 1e-6)), 1)
    hurst = float(np.clip(slope, *HURST_RANGE))
    v_res = float(np.exp(intercept + slope * math.log(resolution_m)))
    return Roughness(
        resolution_m=resolution_m,
        lags_m=lags,
        rms_difference_m=tuple(rms),
        hurst=hurst,
        sub_resolution_sigma_m=sub_resolution_sigma(v_res, resolution_m, resolution_m, hurst),
        samples=samples,
    )


@dataclass(frozen=True)
class MapHeightError:
    """The map's random height error round a site, as the fit models it: ``sigma_m``, the
    product row it came from (``product``; None when the DEM is not recognised) and the
    roughness measured there (None when it could not be)."""

    sigma_m: float
    product: str | None
    stated_sigma_m: float | None
    roughness: Roughness | None
    note: str

    def to_json(self) -> dict[str, object]:
        return {
            "sigma_m": self.sigma_m,
            "product": self.product,
            "stated_sigma_m": self.stated_sigma_m,
            "roughness": None if self.roughness is None else self.roughness.to_json(),
            "note": self.note,
        }


def map_height_error(
    terrain: Terrain,
    lat_deg: float,
    lon_deg: float,
    *,
    radius_m: float,
    product: str | None = None,
    samples: int = 20_000,
    seed: int = 0,
) -> MapHeightError:
    """The relief the map lacks round (lat, lon): the sub-resolution RMS its own deviogram
    implies, at most the product's stated accuracy (`core.dem.accuracy`; ``product`` names it
    when the DEM's name does not). One figure for the fit's error model and the integrity
    benchmark's truth. A product exact by construction (procedural) gives 0; an unknown
    product the measured figure alone; an unmeasurable site the stated figure alone."""
    from horizon_nav.core.dem.accuracy import guess_product

    try:
        acc = guess_product(terrain, override=product)
    except ValueError:
        acc = None
    if acc is not None and acc.random_sigma_m == 0.0:
        return MapHeightError(0.0, acc.product, 0.0, None, acc.source)
    res = acc.resolution_m(terrain.pixel_size_m) if acc else 2.0 * terrain.pixel_size_m
    try:
        rough = measure_roughness(terrain, lat_deg, lon_deg, radius_m=radius_m,
                                  resolution_m=res, samples=samples, seed=seed)  # fmt: skip
    except ValueError as exc:
        if acc is None:
            return MapHeightError(0.0, None, None, None, f"unknown product and {exc}")
        return MapHeightError(acc.random_sigma_m, acc.product, acc.random_sigma_m, None,
                              f"stated accuracy ({exc})")  # fmt: skip
    if acc is None:
        return MapHeightError(rough.sub_resolution_sigma_m, None, None, rough,
                              "measured roughness (the DEM product is not recognised)")  # fmt: skip
    sigma = min(acc.random_sigma_m, rough.sub_resolution_sigma_m)
    which = "measured roughness" if sigma < acc.random_sigma_m else "stated accuracy"
    return MapHeightError(sigma, acc.product, acc.random_sigma_m, rough,
                          f"{which} (the smaller of the two)")  # fmt: skip
