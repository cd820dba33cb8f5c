"""Compile (or load from the disk cache) the horizon renderer's kernels: a sim device renders
every horizon frame with them, and the first render would otherwise compile for minutes.

`STEPS` extends `horizon_nav.core.kernels.warmup.STEPS` for a simulated device.
"""

from __future__ import annotations

import math
from collections.abc import Callable

import numpy as np

from horizon_nav.core.bodies import MOON
from horizon_nav.core.camera import CameraModel
from horizon_nav.core.frames import R_cam_from_enu
from horizon_nav.core.horizon.predict import observer_above_ground
from horizon_nav.core.kernels.warmup import _cone_terrain
from horizon_nav.sim.render_horizon import HorizonRenderOptions, render_horizon


def warm_renderer() -> None:
    """A 32 x 24 px render of the warm-up cone, lit, with shadows, antialiasing and the PSF.
    Without ``skip_sky`` (same kernels, an empty horizon table): the sweep it would call is
    compiled by its own step, in another process, not twice."""
    terrain = _cone_terrain(MOON)
    obs = observer_above_ground(terrain, math.radians(10.0), math.radians(20.02))
    camera = CameraModel.from_fov(width_px=32, height_px=24, hfov_rad=math.radians(30.0))
    R_cam_from_body = R_cam_from_enu(math.radians(90.0), 0.0) @ obs.R_enu_from_body
    sun_enu = np.array([-0.6, 0.0, 0.8])  # behind the camera, 53 deg up
    for sky in ("black", "bright"):
        render_horizon(terrain, camera=camera, p_cam_body=obs.p_body,
                       R_cam_from_body=R_cam_from_body,
                       sun_dir_body=obs.R_enu_from_body.T @ sun_enu,
                       rng=np.random.default_rng(0),
                       options=HorizonRenderOptions(sky=sky, skip_sky=False),
                       stars_px_e=np.array([[10.0, 3.0, 500.0]]))  # fmt: skip


STEPS: dict[str, Callable[[], None]] = {"horizon renderer (sim)": warm_renderer}
KERNEL_MODULES = ("horizon_nav.sim.render_kernels",)
