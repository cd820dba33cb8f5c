"""Earth by day in the attitude chain: the Sun-and-gravity attitude about the Sun line, from
the first still window and from both (`core.sun.two_window`), as the device makes it."""

from __future__ import annotations

import math
from pathlib import Path

import numpy as np

from horizon_nav.batch.attitude_chain import ChainOptions, draw_first_attitude, geodetic_up
from horizon_nav.core.camera import paper_camera
from horizon_nav.core.frames import R_cam_from_enu, R_enu_from_body

ARCSEC = math.pi / (180.0 * 3600.0)
SITE = (34.3, -118.2)


def _sun_line(two_windows: bool, n: int, cache: Path) -> tuple[np.ndarray, np.ndarray, float]:
    """(|error| about the Sun line, claimed sigma, fraction that used both windows)."""
    o = ChainOptions(imu="mems", source="sun", gravity_m_s2=9.80665, min_turn_deg=100.0,
                     turn_deg=180.0, two_windows=two_windows, cache_dir=cache)  # fmt: skip
    rng, cam = np.random.default_rng(7), paper_camera()
    up = geodetic_up(*SITE)
    R_eb = R_enu_from_body(math.radians(SITE[0]), math.radians(SITE[1]))
    err, sig, used = [], [], 0
    for _ in range(n):
        f = draw_first_attitude(R_cam_from_enu(rng.uniform(0, 2 * math.pi), 0.0) @ R_eb, up,
                                rng, o, cam)  # fmt: skip
        assert not isinstance(f, str), f
        err.append(abs(float(f.error_rad[2])))
        sig.append(math.sqrt(float(f.covariance_rad2[2, 2])))
        used += f.two_window is not None
    return np.array(err), np.array(sig), used / n


def test_both_still_windows_fix_the_sun_line_better_and_say_so_honestly(tmp_path: Path) -> None:
    one_e, one_s, one_used = _sun_line(False, 40, tmp_path)
    two_e, two_s, two_used = _sun_line(True, 40, tmp_path)
    assert one_used == 0.0 and two_used == 1.0
    # The same draws: the bias is out of "up", the error and the claim both shrink.
    assert np.median(two_e) < 0.5 * np.median(one_e)
    assert np.median(two_s) < 0.5 * np.median(one_s)
    assert np.median(two_e) < 150 * ARCSEC
    # ... and the claim still holds: at most one draw in 40 beyond 3 sigma, and the errors'
    # spread within the claimed one.
    for e, s in ((one_e, one_s), (two_e, two_s)):
        assert np.mean(e > 3 * s) <= 1 / 40
        assert 0.3 < float(np.mean((e / s) ** 2)) < 1.6
