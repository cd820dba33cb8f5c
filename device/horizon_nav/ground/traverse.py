"""An EVA traverse plan beside the track (``horizon-nav ground --traverse PLAN.geojson``): the
planned path of each device, and how far a fix is off it, in metres and in seconds.

The plan is a GeoJSON FeatureCollection in the body's latitude / longitude (degrees,
GeoJSON order ``[lon, lat]`` or ``[lon, lat, h]``; ``h`` is ignored, the path lies on the
reference surface). Latitude is in [-90, 90], longitude in [-180, 360). Either form, per
device:

- Point features, one per waypoint, with properties ``time`` (ISO 8601 UTC, e.g.
  ``"2027-03-01T10:00:00Z"``: a trailing ``Z`` or ``+00:00``; another explicit offset is
  converted, a time without one is refused), optional ``name``, optional ``device``. A
  device's waypoints are ordered by time, whatever their order in the file.
- One LineString per device with properties ``times`` (one ISO 8601 string per vertex,
  strictly increasing along the line), optional ``names`` (one per vertex), optional
  ``device``.

A feature without ``device`` (or with ``"device": "*"``) plans every device that has no path
of its own. A top-level ``"body": "moon" | "earth"`` names the body; without it the caller
gives it. For example::

    {"type": "FeatureCollection", "body": "moon", "features": [
      {"type": "Feature", "geometry": {"type": "Point", "coordinates": [30.6, 25.7]},
       "properties": {"time": "2027-03-01T10:00:00Z", "name": "egress"}},
      {"type": "Feature", "geometry": {"type": "Point", "coordinates": [30.6, 25.77]},
       "properties": {"time": "2027-03-01T10:40:00Z", "name": "crater rim"}}]}

Between waypoints the plan moves at constant speed, so a fix is compared with the plan twice:
by place (`Deviation.cross_track_m`, and the time the plan reaches the nearest point on the
path: `Deviation.schedule_s`) and by time (where the plan puts the device now:
`Deviation.from_planned_m`). Nothing here draws: the bridge logs the path and the deviations.
"""

from __future__ import annotations

import itertools
import json
import math
from collections.abc import Sequence
from dataclasses import dataclass, field
from datetime import datetime
from pathlib import Path
from typing import TYPE_CHECKING, Any

import numpy as np
from numpy.typing import ArrayLike, NDArray

from horizon_nav.core.bodies import BODIES, Body
from horizon_nav.core.frames import geodetic_to_body

if TYPE_CHECKING:
    from horizon_nav.ground.scene import Origin

F64 = NDArray[np.float64]

EVERY_DEVICE = "*"
"""The key of `Traverse.paths` for the path of every device without its own."""

_TIME_EXAMPLE = '"2027-03-01T10:00:00Z"'
# A corner lies on both of its legs; its two distances differ by rounding only.
_TIE_M = 1e-6
# Legs within this of the nearest are the same place (a route that comes back along itself,
# or crosses itself): the device's progress, or failing that the clock, picks between them.
RETRACE_M = 50.0
BACKWARD_COST = 3.0  # a move back along the route counts this many times a move forward

_Point = tuple[float, float, float, str | None]
"""A waypoint before assembly: (t_s, lat_deg, lon_deg, name or None)."""


class TraverseError(ValueError):
    """A traverse plan that cannot be used: the message names the file, the feature and the fix."""


@dataclass(frozen=True)
class Waypoint:
    name: str
    lat_deg: float
    lon_deg: float
    t_s: float
    """When the plan has the device here: UNIX seconds, UTC."""


@dataclass(frozen=True)
class Traverse:
    body: Body
    paths: dict[str, tuple[Waypoint, ...]]
    """Device id (or `EVERY_DEVICE`) -> its waypoints, in time order (at least 2)."""

    def path_for(self, device: str) -> tuple[Waypoint, ...] | None:
        """The device's own path, else the path of every device, else None."""
        own = self.paths.get(device)
        return own if own is not None else self.paths.get(EVERY_DEVICE)


# eq=False: the array field would make == raise instead of comparing.
@dataclass(frozen=True, eq=False)
class Deviation:
    cross_track_m: float
    """Horizontal distance from the planned path (the polyline), >= 0."""
    along_track_m: float
    """Distance along the path from its start to the nearest point on it."""
    planned_t_s: float
    """When the plan has the device at that nearest point (by distance within the leg)."""
    schedule_s: float
    """t_s - planned_t_s: > 0 behind schedule, < 0 ahead."""
    planned_enu_m: F64
    """(3,) where the plan puts the device at t_s (held at the first / last waypoint outside
    the plan's times), in the origin's ENU."""
    from_planned_m: float
    """Horizontal distance from ``planned_enu_m``."""
    leg: int
    """The leg (waypoint ``leg`` to ``leg + 1``) the nearest point is on."""


class PathGeometry:
    """One device's path in a local ENU frame (an `Origin`), computed once; the bridge calls
    `deviation` per fix / track sample.

    The nearest point is found in the origin's tangent plane, which shortens distances
    radial to the origin by (d/R)^2/2 at d from it: 1.7e-5 at 10 km on the Moon, 6.6e-5 at
    20 km (a 50 m cross-track 3 mm short; positions there 0.44 m inside the surface
    distance), 5e-6 at 20 km on the Earth. Lengths along the path are therefore the chords
    between the waypoints on the reference surface instead (L^3/24R^2 short of the surface
    distance: 0.1 mm for a 2 km leg on the Moon), and only the fraction within a leg comes
    from the plane.
    """

    def __init__(self, waypoints: Sequence[Waypoint], origin: Origin, body: Body) -> None:
        self.waypoints = tuple(waypoints)
        self.t_s = np.array([w.t_s for w in self.waypoints], dtype=np.float64)
        if self.t_s.size < 2 or not np.all(np.diff(self.t_s) > 0):
            raise TraverseError(
                f"a path needs 2 or more waypoints at strictly increasing times, got "
                f"{self.t_s.size} at {self.t_s.tolist()}: build it from "
                "`read_traverse(...).path_for(device)`"
            )
        lat = np.radians([w.lat_deg for w in self.waypoints])
        lon = np.radians([w.lon_deg for w in self.waypoints])
        p_body = geodetic_to_body(lat, lon, np.zeros(lat.size), body)
        self.enu_m: F64 = origin.enu(p_body).reshape(-1, 3)
        self.leg_m: F64 = np.linalg.norm(np.diff(p_body, axis=0), axis=1)
        self.along_m: F64 = np.concatenate([[0.0], np.cumsum(self.leg_m)])
        self._a = self.enu_m[:-1, :2]
        self._d = np.diff(self.enu_m[:, :2], axis=0)
        d2 = np.einsum("ij,ij->i", self._d, self._d)
        # A zero-length leg (a wait at a waypoint) projects everything onto its start.
        self._inv_d2 = np.where(d2 > 0, 1.0 / np.where(d2 > 0, d2, 1.0), 0.0)

    def deviation(self, p_enu: ArrayLike, t_s: float, *,
                  after_along_m: float | None = None) -> Deviation:  # fmt: skip
        """How far the device at ``p_enu`` (the origin's ENU; east / north used) at ``t_s``
        (UNIX s) is off the plan, in place and in time. ``after_along_m``: where along the
        route the device was last seen (`Deviation.along_track_m`), so that on a route that
        retraces itself the device is placed on the next pass, not an earlier one."""
        p = np.asarray(p_enu, dtype=np.float64).reshape(-1)
        if p.size not in (2, 3) or not np.all(np.isfinite(p)) or not math.isfinite(t_s):
            raise ValueError(f"need a finite ENU position (east, north[, up]) and time, got "
                             f"{p.tolist()} at {t_s}")  # fmt: skip
        rel = p[:2] - self._a  # (legs, 2), all legs at once
        u = np.clip(np.einsum("ij,ij->i", rel, self._d) * self._inv_d2, 0.0, 1.0)
        off = rel - u[:, None] * self._d
        dist = np.hypot(off[:, 0], off[:, 1])
        leg = self._pick(dist, u, t_s, after_along_m)
        f = float(u[leg])
        planned_t = float(self.t_s[leg] + f * (self.t_s[leg + 1] - self.t_s[leg]))
        planned = self.planned_at(t_s)
        return Deviation(
            cross_track_m=float(dist[leg]),
            along_track_m=float(self.along_m[leg] + f * self.leg_m[leg]),
            planned_t_s=planned_t,
            schedule_s=float(t_s) - planned_t,
            planned_enu_m=planned,
            from_planned_m=float(np.hypot(*(p[:2] - planned[:2]))),
            leg=leg,
        )

    def _pick(self, dist: F64, u: F64, t_s: float, after_along_m: float | None) -> int:
        """The leg the device is on. Ties go to the earlier leg (a device standing at a
        waypoint is at its arrival); legs retracing the nearest one are told apart by the
        device's progress along the route, else by the plan's time nearest ``t_s``."""
        near = np.flatnonzero(dist <= dist.min() + RETRACE_M)
        along = self.along_m[near] + u[near] * self.leg_m[near]
        planned = self.t_s[near] + u[near] * (self.t_s[near + 1] - self.t_s[near])
        if near.size == 1 or np.ptp(along) <= 2 * RETRACE_M:  # one place on the route
            return int(np.flatnonzero(dist <= dist.min() + _TIE_M)[0])
        if after_along_m is not None:
            # The pass nearest the last place seen, a crew walking its route forward: fix
            # noise moves it metres back and forth, the next pass is kilometres on.
            step = along - after_along_m
            cost = np.where(step >= 0.0, step, -BACKWARD_COST * step)
            return int(near[np.argmin(cost)])
        return int(near[np.argmin(np.abs(planned - t_s))])

    def planned_at(self, t_s: float) -> F64:
        """(3,) ENU where the plan puts the device at ``t_s``; held at the ends."""
        # np.interp holds the end values outside the plan's times: the clamp.
        return np.array([np.interp(t_s, self.t_s, self.enu_m[:, k]) for k in range(3)])


def read_traverse(path: Path, *, body: Body | None = None) -> Traverse:
    """The traverse plan in a GeoJSON file (the module docstring gives the format), checked.
    ``body`` is used when the file names none. Raises `TraverseError` saying what to fix."""
    doc = _load(path)
    plan_body = _plan_body(doc, path, body)
    parts: dict[str, list[_Part]] = {}
    for i, feature in enumerate(doc["features"]):
        device, part = _feature(feature, f"{path}: feature {i}", i)
        parts.setdefault(device, []).append(part)
    if not parts:
        raise TraverseError(f"{path}: the FeatureCollection has no features: add waypoints "
                            "(Points with a time, or a LineString with times)")  # fmt: skip
    paths = {dev: _assemble(dev, ps, path) for dev, ps in parts.items()}
    return Traverse(body=plan_body, paths=paths)


@dataclass
class _Part:
    """One feature's waypoints before a device's path is assembled."""

    feature: int
    line: bool
    points: list[_Point] = field(default_factory=list)


def _load(path: Path) -> dict[str, Any]:
    try:
        doc = json.loads(Path(path).read_text())
    except (OSError, UnicodeDecodeError, json.JSONDecodeError) as exc:
        raise TraverseError(f"{path}: not a readable JSON file ({exc}): write the plan as "
                            "a GeoJSON FeatureCollection") from exc  # fmt: skip
    if not (isinstance(doc, dict) and doc.get("type") == "FeatureCollection"
            and isinstance(doc.get("features"), list)):  # fmt: skip
        raise TraverseError(f'{path}: not a GeoJSON FeatureCollection: the top level needs '
                            '"type": "FeatureCollection" and a "features" list')  # fmt: skip
    return doc


def _plan_body(doc: dict[str, Any], path: Path, body: Body | None) -> Body:
    name = doc.get("body")
    if name is None:
        if body is None:
            raise TraverseError(f'{path}: the plan names no body: add "body": "moon" or '
                                '"earth" at its top level')  # fmt: skip
        return body
    found = BODIES.get(name.strip().lower()) if isinstance(name, str) else None
    if found is None:
        known = ", ".join(f'"{k}"' for k in BODIES)
        raise TraverseError(f'{path}: unknown body {name!r}: "body" is one of {known}')
    return found


def _feature(feature: Any, where: str, index: int) -> tuple[str, _Part]:
    """(device id, waypoints) of one feature."""
    if not isinstance(feature, dict) or feature.get("type") != "Feature":
        raise TraverseError(f'{where}: not a GeoJSON Feature: give it "type": "Feature"')
    geom = feature.get("geometry")
    if not isinstance(geom, dict):
        raise TraverseError(f"{where}: no geometry: give it a Point (a waypoint) or a "
                            "LineString (a device's path)")  # fmt: skip
    props = feature.get("properties") or {}
    if not isinstance(props, dict):
        raise TraverseError(f"{where}: properties are not an object")
    device = props.get("device", EVERY_DEVICE)
    if not isinstance(device, str) or not device:
        raise TraverseError(f"{where}: device {device!r} is not a device id: give a string, "
                            "or leave it out to plan every device")  # fmt: skip
    kind, coords = geom.get("type"), geom.get("coordinates")
    part = _Part(feature=index, line=kind == "LineString")
    if kind == "Point":
        lat, lon = _lat_lon(coords, where)
        part.points.append((_time_s(props.get("time"), where), lat, lon,
                            _name(props.get("name"), where)))  # fmt: skip
    elif kind == "LineString":
        part.points.extend(_line(coords, props, where))
    else:
        raise TraverseError(f"{where}: unsupported geometry {kind!r}: use Point features "
                            "(one per waypoint) or one LineString per device")  # fmt: skip
    return device, part


def _line(coords: Any, props: dict[str, Any], where: str) -> list[_Point]:
    if not isinstance(coords, list):
        raise TraverseError(f"{where}: LineString coordinates are not a list of [lon, lat]")
    times, names = props.get("times"), props.get("names")
    if not isinstance(times, list) or len(times) != len(coords):
        got = len(times) if isinstance(times, list) else "none"
        raise TraverseError(f'{where}: "times" has {got} entries for {len(coords)} vertices: '
                            "give one ISO 8601 UTC time per vertex")  # fmt: skip
    if names is not None and (not isinstance(names, list) or len(names) != len(coords)):
        raise TraverseError(f'{where}: "names" is not a list of one name per vertex '
                            f"({len(coords)}): fix it or leave it out")  # fmt: skip
    out: list[_Point] = []
    for k, pos in enumerate(coords):
        at = f"{where} vertex {k}"
        lat, lon = _lat_lon(pos, at)
        t = _time_s(times[k], at)
        if out and t <= out[-1][0]:
            raise TraverseError(f"{at}: time {times[k]} is not after the previous vertex's "
                                f"{times[k - 1]}: times must strictly increase along a "
                                "LineString")  # fmt: skip
        out.append((t, lat, lon, _name(names[k] if names else None, at)))
    return out


def _assemble(device: str, parts: list[_Part], path: Path) -> tuple[Waypoint, ...]:
    """A device's waypoints in time order, checked: one LineString or only Points."""
    who = "every device" if device == EVERY_DEVICE else f"device {device!r}"
    if len(parts) > 1 and any(p.line for p in parts):
        i = next(p.feature for p in parts[1:] if p.line or parts[0].line)
        raise TraverseError(f"{path}: feature {i}: {who} already has waypoints in feature "
                            f"{parts[0].feature}: give a device one LineString, or only "
                            "Points")  # fmt: skip
    pts = sorted(((*pt, p.feature) for p in parts for pt in p.points), key=lambda q: q[0])
    if len(pts) < 2:
        raise TraverseError(f"{path}: feature {parts[0].feature}: {who} has only {len(pts)} "
                            "waypoint: a path needs at least 2")  # fmt: skip
    for a, b in itertools.pairwise(pts):
        if b[0] <= a[0]:
            raise TraverseError(f"{path}: feature {b[4]}: {who} is planned at the same time "
                                f"as in feature {a[4]}: times must strictly increase")  # fmt: skip
    return tuple(Waypoint(name=n if n is not None else f"WP{k + 1}", lat_deg=lat,
                          lon_deg=lon, t_s=t)
                 for k, (t, lat, lon, n, _) in enumerate(pts))  # fmt: skip


def _lat_lon(pos: Any, where: str) -> tuple[float, float]:
    """(lat_deg, lon_deg) of a GeoJSON position [lon, lat] or [lon, lat, h]."""
    ok = isinstance(pos, list) and len(pos) in (2, 3)
    if not ok or not all(_is_number(v) for v in pos):
        raise TraverseError(f"{where}: position {pos!r} is not [lon, lat] or [lon, lat, h] "
                            "in finite degrees")  # fmt: skip
    lon, lat = float(pos[0]), float(pos[1])
    if not -90.0 <= lat <= 90.0:
        raise TraverseError(f"{where}: latitude {lat} is outside [-90, 90]: GeoJSON puts the "
                            "longitude first, [lon, lat]")  # fmt: skip
    if not -180.0 <= lon < 360.0:
        raise TraverseError(f"{where}: longitude {lon} is outside [-180, 360)")
    return lat, lon


def _time_s(value: Any, where: str) -> float:
    """UNIX seconds of an ISO 8601 time with an explicit offset (UTC: Z or +00:00)."""
    if not isinstance(value, str):
        raise TraverseError(f"{where}: no time: give an ISO 8601 UTC string such as "
                            f"{_TIME_EXAMPLE}")  # fmt: skip
    try:
        dt = datetime.fromisoformat(value.strip())
    except ValueError:
        raise TraverseError(f"{where}: time {value!r} is not ISO 8601: write it like "
                            f"{_TIME_EXAMPLE}") from None  # fmt: skip
    if dt.tzinfo is None:
        raise TraverseError(f"{where}: time {value!r} has no time zone: append Z (UTC)")
    return dt.timestamp()


def _name(value: Any, where: str) -> str | None:
    if value is None or isinstance(value, str):
        return value
    raise TraverseError(f"{where}: name {value!r} is not a string")


def _is_number(v: Any) -> bool:
    return isinstance(v, (int, float)) and not isinstance(v, bool) and math.isfinite(v)
