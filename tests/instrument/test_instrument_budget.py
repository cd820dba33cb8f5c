"""The error budget: its algebra, and the loose check against the measured batches."""

from __future__ import annotations

import math

import pytest

from horizon_nav.instrument.budget import (
    ARCSEC_RAD,
    GLD100_SURVEY,
    BudgetInputs,
    Geometry,
    batch_validation,
    error_budget,
    radial_quantile,
)


def test_radial_quantiles() -> None:
    # circular: Rayleigh; one axis only: half-normal
    assert radial_quantile(1.0, 1.0, 0.5) == pytest.approx(math.sqrt(2 * math.log(2)), rel=1e-6)
    assert radial_quantile(2.0, 2.0, 0.95) == pytest.approx(
        2 * math.sqrt(-2 * math.log(0.05)), rel=1e-6
    )
    assert radial_quantile(1.0, 1e-9, 0.5) == pytest.approx(0.6745, abs=1e-3)
    assert radial_quantile(0.0, 0.0, 0.5) == 0.0


def test_pixel_noise_only_by_hand() -> None:
    g = Geometry(range_m=4000.0, g_lateral=0.1, g_depth=0.05)
    b = error_budget(
        BudgetInputs(
            pointing_arcsec=0.0,
            pixel_noise_px=0.1,
            ifov_rad=1e-4,
            n_points=400,
            dem_resolution_m=0.0,
            geometry=g,
        )
    )
    sig = 0.1 * 1e-4 / 20.0  # over sqrt(400) points
    assert b.pixel_urad == pytest.approx(sig * 1e6)
    assert b.sigma_lateral_m == pytest.approx(4000.0 * sig / 0.1)
    assert b.sigma_depth_m == pytest.approx(4000.0 * sig / 0.05)
    assert b.dominant == "pixel noise"
    assert b.sigma_depth_m > b.sigma_lateral_m  # the paper: worst along the boresight


def test_terms_scale() -> None:
    base = error_budget(BudgetInputs(dem_resolution_m=0.0))
    assert base.dominant == "pointing"
    worse = error_budget(BudgetInputs(dem_resolution_m=0.0, pointing_arcsec=40.0))
    assert worse.median_horizontal_m == pytest.approx(2 * base.median_horizontal_m, rel=0.02)
    assert base.pointing_urad == pytest.approx(20.0 * ARCSEC_RAD * 1e6)
    coarse = error_budget(BudgetInputs(dem_resolution_m=237.0))
    fine = error_budget(BudgetInputs(dem_resolution_m=5.0))
    assert coarse.median_horizontal_m > fine.median_horizontal_m > base.median_horizontal_m
    far_g = Geometry(8000.0, GLD100_SURVEY.g_lateral, GLD100_SURVEY.g_depth)
    # pointing maps to position through the range; a DEM height error subtends less far away
    far = error_budget(BudgetInputs(dem_resolution_m=0.0, geometry=far_g))
    assert far.median_horizontal_m == pytest.approx(
        base.median_horizontal_m * 8000.0 / GLD100_SURVEY.range_m, rel=0.01
    )
    far_dem = error_budget(BudgetInputs(pointing_arcsec=0.0, geometry=far_g))
    near_dem = error_budget(BudgetInputs(pointing_arcsec=0.0))
    assert far_dem.median_horizontal_m < near_dem.median_horizontal_m
    with pytest.raises(ValueError, match="pointing"):
        BudgetInputs(pointing_arcsec=-1.0)


def test_against_measured_batches() -> None:
    v = batch_validation()
    # GLD100, pixel noise only: the fit's own errors come on top of the model
    assert v["measured_median_horizontal_m"] == 0.378
    assert 1.0 < v["measured_over_model"] < 3.0
    # Kepler realistic (25" attitude, 118 m map from 47 m truth): pointing-dominated
    assert 0.7 < v["realistic_measured_over_model"] < 1.5
