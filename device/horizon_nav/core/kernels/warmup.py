"""Compile (or load from the disk cache) every kernel once, on a tiny synthetic terrain.

The device runs this at start-up so that the first button press does not wait for numba, and
the test runner runs it before starting parallel workers, so that they load one cache instead
of compiling the same kernels at the same time.
"""

from __future__ import annotations

import math

import numpy as np

from horizon_nav.core.bodies import EARTH, MOON, Body


def warm_up() -> None:
    """Run the sweep (with and without the crest search), the bisection and the samplers on
    a small cone on the Moon and on the Earth (sphere and ellipsoid code paths), and the
    horizon extraction on a small synthetic image."""
    from horizon_nav.core.dem.layer import layer_from_lonlat_grid
    from horizon_nav.core.dem.terrain import Terrain
    from horizon_nav.core.horizon.predict import (
        HorizonOptions,
        horizon_profile,
        observer_above_ground,
    )
    from horizon_nav.core.raytrace import cast_ray, terrain_heights

    for body in (MOON, EARTH):
        terrain = Terrain.of(_cone_layer(body, layer_from_lonlat_grid))
        obs = observer_above_ground(terrain, math.radians(10.0), math.radians(20.0))
        az = np.radians(np.linspace(0.0, 40.0, 8))
        for opts in (
            HorizonOptions(method="sweep"),
            HorizonOptions(method="sweep", sweep_crest_search=False),
            HorizonOptions(method="bisect"),
        ):
            horizon_profile(terrain, obs, az, opts)
        cast_ray(terrain, obs.p_body, obs.R_enu_from_body[1] - 0.01 * obs.R_enu_from_body[2])
        terrain_heights(terrain, np.radians([10.0]), np.radians([20.0]))
    _warm_extraction()


def _warm_extraction() -> None:
    """The horizon-extraction kernels, on a synthetic sky-over-ground step image."""
    from horizon_nav.core.horizon.extract import extract_horizon

    rows = np.arange(64, dtype=np.float64)[:, None]
    image = np.where(rows > 30.0 + 0.1 * np.arange(64)[None, :], 2000.0, 10.0)
    image = image + np.random.default_rng(0).normal(0.0, 3.0, image.shape)
    extract_horizon(np.clip(image, 0, 65535).astype(np.uint16))


def _cone_layer(body: Body, make):  # type: ignore[no-untyped-def]
    n = 101
    step = 0.002
    lat = 10.1 - np.arange(n) * step
    lon = 19.9 + np.arange(n) * step
    LAT, LON = np.meshgrid(lat, lon, indexing="ij")
    d = np.hypot(LAT - 10.0, (LON - 20.05) * math.cos(math.radians(10.0)))
    z = np.maximum(0.0, 300.0 - d * 1e4)
    return make(
        z,
        lat_north_deg=float(lat[0]),
        lon_west_deg=float(lon[0]),
        lat_step_deg=step,
        lon_step_deg=step,
        body=body,
        name=f"warm-up {body.name}",
    )


if __name__ == "__main__":
    warm_up()
