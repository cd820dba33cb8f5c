"""Reference bodies: the Moon as a sphere, the Earth as the WGS84 ellipsoid.

One ellipsoid model covers both. With zero flattening geodetic and planetocentric latitude
coincide, so the Moon's planetocentric convention (LOLA, GLD100) falls out of the same formulas.
"""

from __future__ import annotations

from dataclasses import dataclass


@dataclass(frozen=True)
class Body:
    """A body-fixed reference surface (an oblate ellipsoid of revolution)."""

    name: str
    equatorial_radius_m: float
    flattening: float
    # Terrestrial refraction: a grazing ray curves with 1/R_ray = k / R_body (standard
    # atmosphere near the ground ~0.13); 0 without an atmosphere.
    refraction_coefficient: float = 0.0

    @property
    def polar_radius_m(self) -> float:
        return self.equatorial_radius_m * (1.0 - self.flattening)

    @property
    def eccentricity_squared(self) -> float:
        f = self.flattening
        return f * (2.0 - f)

    @property
    def mean_radius_m(self) -> float:
        return (2.0 * self.equatorial_radius_m + self.polar_radius_m) / 3.0

    @property
    def is_sphere(self) -> bool:
        return self.flattening == 0.0

    @property
    def black_sky(self) -> bool:
        """No atmosphere (none refracts): by day the sky stays black, and terrain in shadow
        does not stand against it."""
        return self.refraction_coefficient == 0.0


MOON = Body(name="moon", equatorial_radius_m=1_737_400.0, flattening=0.0)
"""IAU 2015 mean sphere; body frame = mean-Earth/polar-axis (the LOLA / GLD100 frame)."""

EARTH = Body(
    name="earth",
    equatorial_radius_m=6_378_137.0,
    flattening=1.0 / 298.257223563,
    refraction_coefficient=0.13,
)
"""WGS84; body frame = ECEF (ITRF)."""

BODIES: dict[str, Body] = {MOON.name: MOON, EARTH.name: EARTH}


def body_by_name(name: str) -> Body:
    """Look a body up by name (``moon`` or ``earth``, any case)."""
    try:
        return BODIES[name.strip().lower()]
    except KeyError:
        known = ", ".join(sorted(BODIES))
        raise ValueError(f"unknown body {name!r}; known bodies: {known}") from None
