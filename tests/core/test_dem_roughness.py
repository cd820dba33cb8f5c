"""The map's roughness: the fBm law that turns a deviogram into sub-resolution relief, and its
measurement on a DEM (planted fields of known Hurst exponent and amplitude)."""

from __future__ import annotations

import math

import numpy as np
import pytest

from horizon_nav.core.bodies import MOON
from horizon_nav.core.dem.layer import layer_from_lonlat_grid
from horizon_nav.core.dem.roughness import (
    fbm_structure_integral,
    map_height_error,
    measure_roughness,
    sub_resolution_sigma,
)
from horizon_nav.core.dem.terrain import Terrain

SPACING_M = 10.0
N = 2048
RES_M = 200.0


def _fbm(hurst: float, seed: int) -> tuple[np.ndarray, np.ndarray]:
    """(the full field, its waves shorter than RES_M) of one power-law realisation."""
    rng = np.random.default_rng(seed)
    spec = np.fft.rfft2(rng.standard_normal((N, N)))
    k = np.hypot(np.fft.fftfreq(N, SPACING_M)[:, None], np.fft.rfftfreq(N, SPACING_M)[None, :])
    k[0, 0] = np.inf
    amp = k ** (-(1.0 + hurst))
    return np.fft.irfft2(spec * amp, s=(N, N)), np.fft.irfft2(
        spec * amp * (k > 1 / RES_M), s=(N, N)
    )


def _deviogram(f: np.ndarray, lag_m: float) -> float:
    s = round(lag_m / SPACING_M)
    return math.sqrt(0.5 * (np.mean((f[:, s:] - f[:, :-s]) ** 2) + np.mean((f[s:] - f[:-s]) ** 2)))


def test_structure_integral_matches_quadrature() -> None:
    from scipy import integrate, special

    for h in (0.5, 0.8):

        def integrand(x: float, h: float = h) -> float:
            return float(x ** (-1 - 2 * h) * (1 - special.j0(x)))

        head = integrate.quad(integrand, 0, 60, limit=400)
        tail = 60 ** (-2 * h) / (2 * h)  # the J0 part beyond 60 averages out to < 1e-3
        assert fbm_structure_integral(h) == pytest.approx(head[0] + tail, rel=2e-3)


@pytest.mark.parametrize("hurst", [0.6, 0.8])
def test_sub_resolution_sigma_of_a_planted_fbm(hurst: float) -> None:
    full, short = _fbm(hurst, seed=3)
    predicted = sub_resolution_sigma(_deviogram(full, 2 * RES_M), 2 * RES_M, RES_M, hurst)
    # a periodic 20 km field lacks the longest waves: its deviogram reads a little low
    assert 0.8 * short.std() < predicted < 1.1 * short.std(), (predicted, short.std())


def _terrain(heights: np.ndarray, name: str) -> Terrain:
    dlat = math.degrees(SPACING_M / MOON.mean_radius_m)
    layer = layer_from_lonlat_grid(heights.astype(np.float32), lat_north_deg=0.5 * N * dlat,
                                   lon_west_deg=-0.5 * N * dlat, lat_step_deg=dlat,
                                   lon_step_deg=dlat, body=MOON, name=name)  # fmt: skip
    return Terrain(layers=(layer,))


def test_measured_roughness_recovers_the_planted_hurst_and_relief() -> None:
    full, short = _fbm(0.8, seed=5)
    full *= 30.0 / _deviogram(full, 400.0)  # 30 m RMS difference at 400 m
    rough = measure_roughness(_terrain(full, "planted"), 0.0, 0.0, radius_m=3_000.0,
                              resolution_m=RES_M, lags_resolutions=(2.0, 4.0, 8.0))  # fmt: skip
    assert rough.hurst == pytest.approx(0.8, abs=0.1)
    expected = short.std() * 30.0 / _deviogram(_fbm(0.8, seed=5)[0], 400.0)
    assert rough.sub_resolution_sigma_m == pytest.approx(expected, rel=0.3)


def test_map_height_error_takes_the_smaller_figure_and_says_why() -> None:
    full, _ = _fbm(0.8, seed=7)
    full *= 30.0 / _deviogram(full, 400.0)
    gld = map_height_error(_terrain(full, "planted gld100"), 0.0, 0.0, radius_m=3_000.0)
    assert gld.product == "gld100" and gld.sigma_m < gld.stated_sigma_m == 20.0
    assert "measured roughness" in gld.note and gld.roughness is not None
    proc = map_height_error(_terrain(full, "procedural"), 0.0, 0.0, radius_m=3_000.0)
    assert proc.sigma_m == 0.0 and proc.roughness is None
    unknown = map_height_error(_terrain(full, "mystery"), 0.0, 0.0, radius_m=3_000.0)
    assert unknown.product is None and unknown.sigma_m > 0.0
    outside = map_height_error(_terrain(full, "gld100"), 40.0, 0.0, radius_m=3_000.0)
    assert outside.sigma_m == 20.0 and "stated accuracy" in outside.note
