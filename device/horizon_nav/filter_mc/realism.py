"""What a filter Monte Carlo run's pipeline fixes see and are told: realistic by default, the
paper's set-up with ``ideal``.

Realistic (the integrity benchmark's model, `batch.integrity`, so the two agree):

* **terrain**: the truth is the DEM plus the relief it does not hold (`batch.integrity_run.
  world`: sub-resolution fractal relief and small craters, as rough as the map's own
  deviogram); the fit's map is the DEM as given and is told the map's height error and
  resolution as the device measures them (`batch.integrity_run.map_figures`);
* **camera**: the horizon is imaged with the focal length off by one draw per run (the
  device's calibration and thermal drift, `core.camera_uncertainty`), the fit given the
  nominal camera and told the focal uncertainty;
* **pixels**: a noise sigma drawn per run in ``pixel_noise_range_px`` (what extraction reports
  on real images), the fit told it;
* **attitude**: every image is a press, its attitude from the chain the device runs (stars,
  then a slew through the simulated IMU of ``imu``, `batch.attitude_chain`), the fit given the
  chain's own prior (`core.locate_bundle.attitude_fit_options`).

Ideal: truth = map, the nominal camera, ``pixel_noise_px``, the attitude off by
``attitude_noise_arcsec`` per axis and the fit told that.

Random streams: the trajectory and the pixel noise come from the run's own stream (as before
realism existed, so ideal runs are unchanged); the focal draw from ``[seed, index, 3]``, the
pixel sigma from ``[seed, index, 1]`` and the attitude chain from ``[seed, index, 2]``.
"""

from __future__ import annotations

import dataclasses
import math
from dataclasses import dataclass
from typing import TYPE_CHECKING, Any

import numpy as np
from numpy.typing import NDArray

from horizon_nav.core.camera import CameraModel, paper_camera
from horizon_nav.core.dem.terrain import Terrain
from horizon_nav.core.pnp import so3_exp
from horizon_nav.core.profile_fit import ProfileFitOptions
from horizon_nav.core.profile_fit.error_model import FitErrorModel
from horizon_nav.filter_mc.config import FilterMcConfig

if TYPE_CHECKING:
    from horizon_nav.batch.integrity import IntegrityConfig

F64 = NDArray[np.float64]
ARCSEC = math.pi / (180.0 * 3600.0)


@dataclass(frozen=True)
class FixWorld:
    """One run's world: the terrain imaged (``truth``) and the fit's map (``chart``), the
    camera that images the truth (``seen_by``) and the one the fit is given (``nominal``),
    the pixel noise, what the fit is told of the map and camera (``errors``), the attitude
    chain's random stream (None: ideal) and what the truth is (``info``)."""

    truth: Terrain
    chart: Terrain
    seen_by: CameraModel
    nominal: CameraModel
    pixel_sigma_px: float
    errors: FitErrorModel
    chain_rng: np.random.Generator | None
    info: dict[str, Any]


def fix_world(config: FilterMcConfig, index: int) -> FixWorld:
    """The world of run ``index`` (module docstring)."""
    from horizon_nav.batch.run_one import region_terrains

    nominal = paper_camera()
    if config.ideal or config.fixes != "pipeline":
        truth, chart = region_terrains(config.dem, config.map_dem, config.region,
                                       config.max_range_m)  # fmt: skip
        return FixWorld(truth, chart, nominal, nominal, config.pixel_noise_px, FitErrorModel(),
                        None, {"truth": "the DEM as given (truth = map)"})  # fmt: skip
    from horizon_nav.batch.integrity_run import map_figures, world
    from horizon_nav.core.camera_uncertainty import DEFAULT_CAMERA_UNCERTAINTY as CU
    from horizon_nav.core.camera_uncertainty import with_focal_error

    ic = integrity_config(config)
    truth, chart, info = world(ic)
    vertical, resolution = map_figures(ic)
    ppm = CU.draw_focal_ppm(np.random.default_rng([config.seed, index, 3]), ic.body)
    sigma_px = float(np.random.default_rng([config.seed, index, 1]).uniform(
        *config.pixel_noise_range_px))  # fmt: skip
    errors = FitErrorModel(dem_vertical_sigma_m=vertical, map_resolution_m=resolution,
                           focal_sigma_ppm=CU.focal_sigma_ppm(ic.body))  # fmt: skip
    return FixWorld(truth, chart, with_focal_error(nominal, ppm), nominal, sigma_px, errors,
                    np.random.default_rng([config.seed, index, 2]),
                    {**info, "focal_error_ppm": ppm, "pixel_sigma_px": sigma_px})  # fmt: skip


def integrity_config(config: FilterMcConfig) -> IntegrityConfig:
    """The integrity benchmark's set-up of the same map, region and seed: its realistic world
    is the filter's (one builder, cached per worker)."""
    from horizon_nav.batch.integrity import IntegrityConfig
    from horizon_nav.core.dem.io import open_dem

    with open_dem(config.dem) as src:
        body = "earth" if src.body.name.lower() == "earth" else "moon"
    return IntegrityConfig(dem=config.dem, region=config.region, runs=1, map_dem=config.map_dem,
                           imu=config.imu, seed=config.seed, body=body,  # type: ignore[arg-type]
                           max_range_m=config.max_range_m)  # fmt: skip


def given_attitude(
    w: FixWorld, config: FilterMcConfig, R_true: F64, p_true: F64, omega_ideal: F64
) -> tuple[F64, ProfileFitOptions] | str:
    """(the attitude the fit is given, its options: pixel sigma, errors and the attitude
    prior), or why the attitude chain gave none. ``omega_ideal`` (rad, drawn by the caller
    from the run's stream whatever the mode) is the ideal set-up's error."""
    if w.chain_rng is None:
        sigma = config.attitude_noise_arcsec * ARCSEC
        fo = ProfileFitOptions(pixel_sigma_px=max(w.pixel_sigma_px, 0.01), ambiguity_check=True,
                               attitude_sigma_rad=sigma if sigma > 0 else None)  # fmt: skip
        return so3_exp(omega_ideal) @ R_true, fo
    from horizon_nav.batch.attitude_chain import ChainOptions, draw_attitude_chain, geodetic_up
    from horizon_nav.batch.integrity_run import GRAVITY_M_S2
    from horizon_nav.core.frames import body_to_geodetic
    from horizon_nav.core.locate_bundle import attitude_fit_options

    earth = w.truth.body.name.lower() == "earth"
    opts = ChainOptions(imu=config.imu, slew_s=(3.0, 5.0), pitch_deg=(40.0, 70.0),
                        gravity_m_s2=GRAVITY_M_S2["earth" if earth else "moon"])  # fmt: skip
    up = None
    if earth:
        lat, lon, _h = body_to_geodetic(p_true, w.truth.body)
        up = geodetic_up(math.degrees(float(lat)), math.degrees(float(lon)))
    chain = draw_attitude_chain(R_true, p_true, w.chain_rng, opts, w.nominal, up_body=up)
    if isinstance(chain, str):
        return chain
    fo = dataclasses.replace(
        attitude_fit_options(chain.prior), pixel_sigma_px=max(w.pixel_sigma_px, 0.01),
        errors=w.errors,
    )  # fmt: skip
    return chain.R_given, fo
