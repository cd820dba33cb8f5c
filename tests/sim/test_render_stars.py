"""Star fields from the Hipparcos catalogue: stars where the camera model puts them."""

from __future__ import annotations

import math
from pathlib import Path

import numpy as np
import pytest

from horizon_nav.core.camera import paper_camera
from horizon_nav.sim.render_stars import (
    R_cam_from_icrs_pointing,
    StarFieldOptions,
    render_star_field,
)
from horizon_nav.sim.star_catalog import load_hipparcos

T_NS = 1_797_000_000_000_000_000  # 2026-12


@pytest.fixture(scope="module")
def catalog(tmp_path_factory: pytest.TempPathFactory):  # type: ignore[no-untyped-def]
    return load_hipparcos(tmp_path_factory.mktemp("cat"))


def test_catalogue_has_the_known_bright_stars(catalog) -> None:  # type: ignore[no-untyped-def]
    assert len(catalog.hip) > 117_000
    betelgeuse = np.flatnonzero(catalog.hip == 27989)[0]
    assert math.degrees(catalog.ra_rad[betelgeuse]) == pytest.approx(88.79, abs=0.01)
    assert math.degrees(catalog.dec_rad[betelgeuse]) == pytest.approx(7.41, abs=0.01)
    assert catalog.mag[betelgeuse] < 1.0
    # Barnard's star moves 10.4"/yr: over 35 years from the Hipparcos epoch, about 6 arcmin.
    b = np.flatnonzero(catalog.hip == 87937)[0]
    from horizon_nav.sim.star_catalog import J2000_UNIX_NS, NS_PER_JYEAR

    v0 = catalog.unit_vectors_icrs(int(J2000_UNIX_NS - 8.75 * NS_PER_JYEAR))[b]  # J1991.25
    v1 = catalog.unit_vectors_icrs(T_NS)[b]
    moved_arcmin = math.degrees(math.acos(min(1.0, float(v0 @ v1)))) * 60
    assert 5.5 < moved_arcmin < 6.5


def test_stars_land_where_the_camera_projects_them(catalog) -> None:  # type: ignore[no-untyped-def]
    cam = paper_camera()
    R = R_cam_from_icrs_pointing(math.radians(85.0), math.radians(0.0), math.radians(10.0))
    field = render_star_field(catalog, cam, R, t_ns=T_NS, rng=np.random.default_rng(1),
                              options=StarFieldOptions(hot_pixel_fraction=0.0))  # fmt: skip
    assert field.image.dtype == np.uint16 and field.image.shape == (1024, 1024)
    assert len(field.hip) > 50  # Orion, 30 deg field, mag 7.5
    # isolated stars only: a neighbour within the window would pull the centroid
    d = np.linalg.norm(field.uv_px[:, None, :] - field.uv_px[None, :, :], axis=2)
    np.fill_diagonal(d, np.inf)
    isolated = np.flatnonzero(d.min(axis=1) > 8.0)
    bright = isolated[np.argsort(field.mag[isolated])[:10]]
    assert len(bright) >= 5
    img = field.image.astype(np.float64)
    checked = 0
    for k in bright:
        u, v = field.uv_px[k]
        c, r = round(float(u)), round(float(v))
        if not (5 <= c < 1019 and 5 <= r < 1019):
            continue
        win = img[r - 4 : r + 5, c - 4 : c + 5] - np.median(img)
        win = np.clip(win, 0, None)
        yy, xx = np.mgrid[r - 4 : r + 5, c - 4 : c + 5]
        if img[r - 4 : r + 5, c - 4 : c + 5].max() >= 60000:
            continue  # saturated: centroid biased by clipping
        cu, cv = (win * xx).sum() / win.sum(), (win * yy).sum() / win.sum()
        assert math.hypot(cu - u, cv - v) < 0.15, (field.hip[k], cu - u, cv - v)
        checked += 1
    assert checked >= 3, "no unsaturated isolated bright star to check"
    # north up: a star north of the boresight appears at smaller v
    north = R_cam_from_icrs_pointing(math.radians(85.0), math.radians(0.0))
    p = north @ np.array([math.cos(math.radians(5)) * math.cos(math.radians(85)),
                          math.cos(math.radians(5)) * math.sin(math.radians(85)),
                          math.sin(math.radians(5))])  # fmt: skip
    assert cam.project(p[None, :])[0, 1] < cam.cy_px


def test_hot_pixels_and_saturation(catalog, tmp_path: Path) -> None:  # type: ignore[no-untyped-def]
    cam = paper_camera()
    R = R_cam_from_icrs_pointing(math.radians(85.0), math.radians(0.0))
    field = render_star_field(catalog, cam, R, t_ns=T_NS, rng=np.random.default_rng(2),
                              options=StarFieldOptions(hot_pixel_fraction=1e-4))  # fmt: skip
    assert len(field.hot_pixels) > 50
    r, c = field.hot_pixels[0]
    assert field.image[r, c] > 30000
    assert field.image.max() <= 60000  # full well 30000 e- at 0.5 e-/DN
