"""The star attitudes of a calibration session's images: a session is recorded with its star
images only (``star_NN.png``), and these are solved here, lost in space, before the
calibration solve. An image whose stars are not identified keeps the reason and is left out
of the solve."""

from __future__ import annotations

import dataclasses
from collections.abc import Callable
from pathlib import Path
from typing import Any

from horizon_nav.core.camera import CameraModel
from horizon_nav.core.imu.sky_session import SkySession
from horizon_nav.core.stars import StarAttitude, load_star_database, solve_star_attitude
from horizon_nav.core.stars.image_file import read_grey_image


def images_to_solve(session: SkySession) -> list[int]:
    """The indices of the images recorded without a star attitude (and not failed)."""
    return [i for i, im in enumerate(session.images)
            if not im.ok and im.failure is None and im.image_file]  # fmt: skip


def solve_session_stars(
    session: SkySession,
    directory: Path,
    *,
    database: Any = None,
    cache_dir: Path | None = None,
    progress: Callable[[int, int], None] | None = None,
) -> SkySession:
    """``session`` with a star attitude (or a failure) for every image recorded without one.
    ``database``: the star pattern database for the session's camera (None: loaded from
    ``cache_dir``); ``progress(done, todo)`` after each image."""
    todo = images_to_solve(session)
    if not todo:
        return session
    if not session.camera_file:
        raise ValueError(f"{directory}: images to solve but session.json names no camera file")
    camera = CameraModel.load(directory / session.camera_file)
    if database is None:
        if cache_dir is None:
            raise ValueError("solve_session_stars needs a star database or a cache_dir")
        database = load_star_database(camera, cache_dir)
    images = list(session.images)
    for k, i in enumerate(todo):
        im = images[i]
        assert im.image_file is not None
        out = solve_star_attitude(read_grey_image(directory / im.image_file), camera, database)
        if isinstance(out, StarAttitude):
            images[i] = dataclasses.replace(im, R_cam_from_icrs=out.R_cam_from_icrs,
                                            covariance_rad2=out.covariance_rad2)  # fmt: skip
        else:
            images[i] = dataclasses.replace(im, failure=f"stars: {out.reason}")
        if progress is not None:
            progress(k + 1, len(todo))
    return dataclasses.replace(session, images=tuple(images))
