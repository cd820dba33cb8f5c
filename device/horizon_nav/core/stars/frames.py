"""Celestial frames: ICRS -> body-fixed at an instant (UTC nanoseconds since the Unix epoch).

* Moon: mean-Earth/polar-axis (``MOON_ME``, the LOLA / GLD100 frame), from the DE421 lunar
  libration angles (the binary PCK ``moon_pa_de421_1900-2050.bpc`` bundled with ``lunarsky``)
  and the constant principal-axis -> mean-Earth rotation for DE421. DE421's frame is the ICRF,
  so no frame bias is applied. Covers 1900-2050.
* Earth: ITRS (ITRF), astropy's IAU 2006/2000A chain (GCRS -> CIRS -> ITRS, with the IERS
  Earth orientation values bundled in ``astropy-iers-data``; nothing is downloaded). GCRS and
  ICRS axes coincide (the GCRS is only moved to the geocentre), so the rotation is the one
  from GCRS to ITRS at the instant.

These are pure frame rotations for directions: stellar aberration (up to ~20 arcsec from the
observer's velocity) is not a rotation and is applied to the catalogue directions instead
(`aberrate`, `observer_velocity_icrs_m_s`).

``astropy`` and ``lunarsky`` are imported only inside the functions that use them.
"""

from __future__ import annotations

import math
from typing import Any

import numpy as np
from numpy.typing import ArrayLike, NDArray

from horizon_nav.core.bodies import Body, body_by_name

F64 = NDArray[np.float64]

SPEED_OF_LIGHT_M_S = 299_792_458.0

# Coverage of lunarsky's DE421 lunar PCK (1900-01-01 .. 2050-01-01 UTC), Unix ns.
_MOON_PCK_START_NS = -2_208_988_800 * 10**9
_MOON_PCK_END_NS = 2_524_608_000 * 10**9


class CelestialFrameError(ValueError):
    """A celestial frame rotation cannot be computed for this time or body."""


def _astropy_time(t_ns: int) -> Any:
    from astropy.time import Time

    if isinstance(t_ns, bool) or not isinstance(t_ns, (int, np.integer)):
        raise CelestialFrameError(
            f"t_ns must be an integer number of UTC nanoseconds since 1970, got {t_ns!r}"
        )
    sec, frac_ns = divmod(int(t_ns), 10**9)
    return Time(float(sec), frac_ns * 1e-9, format="unix", scale="utc")


def _body_name(body: Body | str) -> str:
    return (body_by_name(body) if isinstance(body, str) else body).name


def R_moon_me_from_icrs(t_ns: int) -> F64:
    """ICRS -> Moon mean-Earth/polar-axis at ``t_ns`` (DE421 libration, via lunarsky)."""
    if not _MOON_PCK_START_NS <= int(t_ns) < _MOON_PCK_END_NS:
        raise CelestialFrameError(
            f"t_ns {t_ns} is outside the DE421 lunar libration table (1900-2050); pass the "
            "image time in UTC nanoseconds since 1970"
        )
    from astropy.time import Time
    from astropy.utils import iers
    from lunarsky.spice_utils import j2000_to_moon_me

    with iers.conf.set_temp("auto_download", False):
        t = _astropy_time(t_ns)
        et_s = (t.tdb - Time("J2000", scale="tt")).sec
    R = np.asarray(j2000_to_moon_me(np.array([et_s]))[0], dtype=np.float64)
    return R


def R_itrs_from_icrs(t_ns: int) -> F64:
    """ICRS (GCRS axes) -> ITRS at ``t_ns`` (astropy; bundled IERS tables only)."""
    import astropy.units as u
    from astropy.coordinates import GCRS, ITRS, CartesianRepresentation
    from astropy.utils import iers

    t = _astropy_time(t_ns)
    basis = CartesianRepresentation(np.eye(3) * u.km)  # columns: unit x, y, z
    try:
        with iers.conf.set_temp("auto_download", False):
            itrs = GCRS(basis, obstime=t).transform_to(ITRS(obstime=t))
    except (ValueError, iers.IERSRangeError) as exc:
        raise CelestialFrameError(
            f"Earth orientation at t_ns {t_ns} is not in the bundled IERS tables ({exc}); "
            "update the astropy-iers-data package (uv lock --upgrade-package astropy-iers-data)"
        ) from None
    xyz = itrs.cartesian.xyz.to_value(u.km)  # (3 components, 3 basis vectors)
    R = np.asarray(xyz, dtype=np.float64)
    return R


def R_body_from_icrs(t_ns: int, body: Body | str) -> F64:
    """ICRS -> body-fixed frame of ``body`` (``MOON`` / ``EARTH`` or their names) at ``t_ns``.

    ``v_body = R_body_from_icrs(t_ns, body) @ v_icrs``; with the star attitude,
    ``R_cam_from_body = R_cam_from_icrs @ R_body_from_icrs(t_ns, body).T``.
    """
    name = _body_name(body)
    if name == "moon":
        return R_moon_me_from_icrs(t_ns)
    if name == "earth":
        return R_itrs_from_icrs(t_ns)
    raise CelestialFrameError(f"no celestial frame for body {name!r}; known: moon, earth")


def observer_velocity_icrs_m_s(t_ns: int, body: Body | str) -> F64:
    """Barycentric velocity (3,) m/s, ICRS, of the centre of ``body`` at ``t_ns``.

    From astropy's built-in ephemeris (ERFA epv00 / its Moon series: a few cm/s for the Earth,
    better than 0.1% for the Moon, far below what aberration needs). An observer on the surface
    adds its rotation speed (0.5 km/s on the Earth's equator, 4.6 m/s on the Moon's: under
    0.35 arcsec of aberration), which is ignored.
    """
    import astropy.units as u
    from astropy.coordinates import get_body_barycentric_posvel
    from astropy.utils import iers

    name = _body_name(body)
    if name not in ("moon", "earth"):
        raise CelestialFrameError(f"no ephemeris for body {name!r}; known: moon, earth")
    with iers.conf.set_temp("auto_download", False):
        t = _astropy_time(t_ns)
        _, vel = get_body_barycentric_posvel(name, t, ephemeris="builtin")
    out: F64 = np.asarray(vel.xyz.to_value(u.m / u.s), dtype=np.float64).reshape(3)
    return out


def aberrate(v_icrs: ArrayLike, velocity_icrs_m_s: ArrayLike) -> F64:
    """Catalogue (barycentric) unit directions (N, 3) -> apparent directions seen by an
    observer moving at ``velocity_icrs_m_s`` (3,): special-relativistic aberration, exact."""
    u_ = np.asarray(v_icrs, dtype=np.float64)
    u_ = u_ / np.linalg.norm(u_, axis=-1, keepdims=True)
    beta = np.asarray(velocity_icrs_m_s, dtype=np.float64).reshape(3) / SPEED_OF_LIGHT_M_S
    b2 = float(beta @ beta)
    if b2 == 0.0:
        same: F64 = u_.copy()
        return same
    gamma_inv = math.sqrt(1.0 - b2)
    ub = u_ @ beta
    # Apparent direction: (gamma^-1 u + (1 + (u.b)/(1 + gamma^-1)) b) / (1 + u.b)
    out = gamma_inv * u_ + (1.0 + ub / (1.0 + gamma_inv))[..., None] * beta
    out = out / np.linalg.norm(out, axis=-1, keepdims=True)
    result: F64 = out
    return result


def sun_direction_body(t_ns: int, body: Body | str, observer_body_m: F64 | None = None) -> F64:
    """Unit vector (3,) towards the Sun in the body frame of ``body`` at UTC ``t_ns``.

    From the body's centre, or from ``observer_body_m`` (body frame, m) when given: the
    parallax is 8.8" on the Earth (it matters for an attitude from the Sun), 2.4" on the Moon.
    The Sun and the Moon come from astropy's built-in ephemeris (``get_body``, geocentric,
    offline, arc-second level). Moon: their difference rotated into MOON_ME with lunarsky's
    bundled DE421 orientation (its own ICRS -> MCMF transform would download a planetary
    kernel). Earth: GCRS -> ITRS with the bundled IERS tables. No refraction: see
    `refraction_lift_rad` for the apparent elevation seen through the Earth's atmosphere.
    """
    import astropy.units as u
    from astropy.coordinates import get_body
    from astropy.utils import iers

    name = _body_name(body)
    if name not in ("moon", "earth"):
        raise CelestialFrameError(f"no Sun direction for body {name!r}; known: moon, earth")
    with iers.conf.set_temp("auto_download", False):
        t = _astropy_time(t_ns)
        sun = np.asarray(get_body("sun", t).cartesian.xyz.to_value(u.m), dtype=np.float64)
        if name == "moon":
            moon = np.asarray(get_body("moon", t).cartesian.xyz.to_value(u.m), dtype=np.float64)
            v = R_moon_me_from_icrs(t_ns) @ (sun.reshape(3) - moon.reshape(3))
        else:
            v = R_itrs_from_icrs(t_ns) @ sun.reshape(3)
    if observer_body_m is not None:
        v = v - np.asarray(observer_body_m, dtype=np.float64).reshape(3)
    out: F64 = v / np.linalg.norm(v)
    return out


def refraction_lift_rad(elevation_rad: ArrayLike, *, pressure_hpa: float = 1010.0,
                        temperature_c: float = 10.0) -> F64:  # fmt: skip
    """How much the Earth's atmosphere lifts a celestial object seen at true (airless)
    ``elevation_rad``: Saemundsson's formula, scaled for pressure and temperature (0.1'
    level down to the horizon, 0 at the zenith; 29' at a true altitude of 0 (34' at an
    apparent 0), 1.7' at 30 deg).
    For stars and the Sun only: terrain is refracted through `RayMarchOptions`."""
    h = np.degrees(np.asarray(elevation_rad, dtype=np.float64))
    r_arcmin = 1.02 / np.tan(np.radians(h + 10.3 / (h + 5.11)))
    r_arcmin = r_arcmin * (pressure_hpa / 1010.0) * (283.0 / (273.0 + temperature_c))
    out: F64 = np.radians(np.where(h > -1.0, np.maximum(r_arcmin, 0.0), 0.0) / 60.0)
    return out
