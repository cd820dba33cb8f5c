"""Shared fixtures: the real data directory (../shared/data or $HORIZON_NAV_DATA)."""

from __future__ import annotations

import os
from pathlib import Path

import pytest

PROJECT_ROOT = Path(__file__).resolve().parents[1]
# The user's cache, read before any fixture (builtin_cache) points HORIZON_NAV_CACHE elsewhere.
_USER_CACHE = os.environ.get("HORIZON_NAV_CACHE")


def data_dir() -> Path:
    env = os.environ.get("HORIZON_NAV_DATA")
    return Path(env) if env else PROJECT_ROOT.parent / "shared" / "data"


def require_data(relative: str) -> Path:
    """A real data file; in CI a missing file fails the test, elsewhere it skips."""
    path = data_dir() / relative
    if not path.exists():
        msg = f"real data file {path} is missing (set HORIZON_NAV_DATA)"
        if os.environ.get("CI"):
            pytest.fail(msg)
        pytest.skip(msg)
    return path


@pytest.fixture(scope="session")
def gld100_path() -> Path:
    return require_data("moon/gld100_taurus_serenitatis_18N30N_24E36E.tif")


@pytest.fixture(scope="session")
def kepler_path() -> Path:
    return require_data("moon/kepler_lola_47m_ortho.tif")


@pytest.fixture(scope="session")
def ldem4_path() -> Path:
    return require_data("moon/LDEM_4.IMG")


@pytest.fixture(scope="session")
def tujunga_path() -> Path:
    return require_data("earth/srtm_bigtujunga30m_utm11.tif")


@pytest.fixture(scope="session")
def reference_horizons_path() -> Path:
    return require_data("moon/reference_horizons.json")


@pytest.fixture(scope="session")
def jacksboro_path() -> Path:
    import matplotlib.cbook

    return Path(matplotlib.cbook.get_sample_data("jacksboro_fault_dem.npz", asfileobj=False))


@pytest.fixture(scope="session")
def builtin_cache(tmp_path_factory: pytest.TempPathFactory) -> Path:
    """A session-wide cache for the built-in terrain, so it is generated once."""
    d = tmp_path_factory.mktemp("cache")
    os.environ["HORIZON_NAV_CACHE"] = str(d)
    return d


@pytest.fixture(scope="session")
def tetra3_sky_dir() -> Path:
    """The eight real night-sky frames and cedar-solve's solutions for them."""
    return require_data("stars/tetra3_sky/cedar_solve_0.5.1_solutions.json").parent


@pytest.fixture(scope="session")
def star_cache_dir() -> Path:
    """Where star pattern databases are cached between test runs: the project's cache
    ($HORIZON_NAV_CACHE, else ~/.cache/horizon-nav) as it was when the tests started."""
    return Path(_USER_CACHE) if _USER_CACHE else Path.home() / ".cache" / "horizon-nav"


@pytest.fixture(scope="session")
def gld100_site(gld100_path: Path):  # type: ignore[no-untyped-def]
    """GLD100 within 60 km of 25.5 N 30.5 E and the observer 1.7 m above it there (shared by
    the rendering and extraction tests)."""
    import math

    from horizon_nav.core.dem import load_site_terrain
    from horizon_nav.core.horizon.predict import observer_above_ground

    terrain = load_site_terrain([gld100_path], lat_deg=25.5, lon_deg=30.5, radius_m=60_000)
    return terrain, observer_above_ground(terrain, math.radians(25.5), math.radians(30.5))


@pytest.fixture(scope="session")
def recorded_press(gld100_site, star_cache_dir: Path,
                   tmp_path_factory: pytest.TempPathFactory):  # type: ignore[no-untyped-def]  # fmt: skip
    """One press rendered on simulated hardware over GLD100 (256 px camera): its bundle and
    the runner's set-up, for the replayed-hardware tests (soak, router restart)."""
    from horizon_nav.batch.soak import record_press

    terrain, _obs = gld100_site
    out = tmp_path_factory.mktemp("recorded")
    return record_press(terrain, lat_deg=25.5, lon_deg=30.5, cache_dir=star_cache_dir,
                        out_dir=out, camera_px=256, seed=0)  # fmt: skip
