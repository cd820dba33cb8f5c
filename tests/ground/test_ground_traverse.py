"""The EVA traverse plan: GeoJSON read and checked, and a fix's deviation from the planned path
(cross-track, along-track, schedule), against spherical geometry on the Moon and haversine on
the Earth."""

from __future__ import annotations

import itertools
import json
import math
from datetime import UTC, datetime, timedelta
from pathlib import Path
from typing import Any

import numpy as np
import pytest

from horizon_nav.core.bodies import EARTH, MOON, Body
from horizon_nav.core.frames import geodetic_to_body
from horizon_nav.ground.scene import Origin
from horizon_nav.ground.traverse import (
    EVERY_DEVICE,
    PathGeometry,
    Traverse,
    TraverseError,
    Waypoint,
    read_traverse,
)

T0 = datetime(2027, 3, 1, 10, 0, 0, tzinfo=UTC)
LEG_S = 1000.0  # 2 km legs at 2 m/s
LAT0, LON0 = 25.7, 30.6


def _iso(t_s: float) -> str:
    return (T0 + timedelta(seconds=t_s)).strftime("%Y-%m-%dT%H:%M:%S.%fZ")


def _dest(lat: float, lon: float, bearing_deg: float, d_m: float,
          r_m: float) -> tuple[float, float]:  # fmt: skip
    """The spherical direct problem: (lat, lon) degrees ``d_m`` from a point along a bearing."""
    p1, l1, b, a = math.radians(lat), math.radians(lon), math.radians(bearing_deg), d_m / r_m
    p2 = math.asin(math.sin(p1) * math.cos(a) + math.cos(p1) * math.sin(a) * math.cos(b))
    l2 = l1 + math.atan2(math.sin(b) * math.sin(a) * math.cos(p1),
                         math.cos(a) - math.sin(p1) * math.sin(p2))  # fmt: skip
    return math.degrees(p2), math.degrees(l2)


def _bearing(lat1: float, lon1: float, lat2: float, lon2: float) -> float:
    p1, p2, dl = math.radians(lat1), math.radians(lat2), math.radians(lon2 - lon1)
    y = math.sin(dl) * math.cos(p2)
    x = math.cos(p1) * math.sin(p2) - math.sin(p1) * math.cos(p2) * math.cos(dl)
    return math.degrees(math.atan2(y, x))


def _haversine(lat1: float, lon1: float, lat2: float, lon2: float, r_m: float) -> float:
    p1, p2 = math.radians(lat1), math.radians(lat2)
    dp, dl = p2 - p1, math.radians(lon2 - lon1)
    h = math.sin(dp / 2) ** 2 + math.cos(p1) * math.cos(p2) * math.sin(dl / 2) ** 2
    return 2 * r_m * math.asin(math.sqrt(h))


def _path(bearings: list[float], leg_m: float, r_m: float, lat: float = LAT0,
          lon: float = LON0) -> list[tuple[float, float]]:  # fmt: skip
    pts = [(lat, lon)]
    for b in bearings:
        pts.append(_dest(*pts[-1], b, leg_m, r_m))
    return pts


def _waypoints(pts: list[tuple[float, float]]) -> list[Waypoint]:
    t0 = T0.timestamp()
    return [Waypoint(f"W{k}", lat, lon, t0 + k * LEG_S) for k, (lat, lon) in enumerate(pts)]


def _origin(lat: float, lon: float, body: Body) -> Origin:
    return Origin(geodetic_to_body(math.radians(lat), math.radians(lon), 0.0, body))


def _enu(origin: Origin, lat: float, lon: float, body: Body) -> Any:
    return origin.enu(geodetic_to_body(math.radians(lat), math.radians(lon), 0.0, body))


def _off_leg(a: tuple[float, float], b: tuple[float, float], frac: float, right_m: float,
             r_m: float) -> tuple[float, float]:  # fmt: skip
    """A point ``right_m`` to the right of the great circle a -> b, ``frac`` of the way along."""
    m = _dest(*a, _bearing(*a, *b), frac * _haversine(*a, *b, r_m), r_m)
    return _dest(*m, _bearing(*m, *b) + 90.0, right_m, r_m)


SQUARE = _path([0.0, 90.0, 180.0, 270.0], 2000.0, MOON.equatorial_radius_m)


@pytest.fixture
def square() -> PathGeometry:
    return PathGeometry(_waypoints(SQUARE), _origin(LAT0, LON0, MOON), MOON)


def _point(lon: float, lat: float, t: str | None, **props: Any) -> dict[str, Any]:
    if t is not None:
        props["time"] = t
    return {"type": "Feature", "geometry": {"type": "Point", "coordinates": [lon, lat]},
            "properties": props}  # fmt: skip


def _line(pts: list[tuple[float, float]], times: list[str], **props: Any) -> dict[str, Any]:
    coords = [[lon, lat] for lat, lon in pts]
    return {"type": "Feature", "geometry": {"type": "LineString", "coordinates": coords},
            "properties": {"times": times, **props}}  # fmt: skip


def _square_points(**props: Any) -> list[dict[str, Any]]:
    return [_point(lon, lat, _iso(k * LEG_S), **props) for k, (lat, lon) in enumerate(SQUARE)]


def _write(tmp_path: Path, doc: Any, name: str = "plan.geojson") -> Path:
    path = tmp_path / name
    path.write_text(doc if isinstance(doc, str) else json.dumps(doc))
    return path


def _collection(features: list[dict[str, Any]], body: str | None = "moon") -> dict[str, Any]:
    doc: dict[str, Any] = {"type": "FeatureCollection", "features": features}
    if body is not None:
        doc["body"] = body
    return doc


def test_fifty_metres_right_of_the_second_leg(square: PathGeometry) -> None:
    lat, lon = _off_leg(SQUARE[1], SQUARE[2], 0.5, 50.0, MOON.equatorial_radius_m)
    t_plan = T0.timestamp() + 1.5 * LEG_S
    d = square.deviation(_enu(_origin(LAT0, LON0, MOON), lat, lon, MOON), t_plan)
    assert d.leg == 1
    assert d.cross_track_m == pytest.approx(50.0, abs=0.01)
    assert d.along_track_m == pytest.approx(3000.0, abs=0.01)
    assert d.planned_t_s == pytest.approx(t_plan, abs=0.01)
    assert d.schedule_s == pytest.approx(0.0, abs=0.01)
    assert d.from_planned_m == pytest.approx(50.0, abs=0.01)


def test_a_point_beyond_the_end() -> None:
    pts = SQUARE[:4]  # north, east, south: open (the full square returns to its start)
    g = PathGeometry(_waypoints(pts), _origin(LAT0, LON0, MOON), MOON)
    ahead = _bearing(*pts[3], *pts[2]) + 180.0  # on along the last leg
    lat, lon = _dest(*pts[3], ahead, 300.0, MOON.equatorial_radius_m)
    t_end = T0.timestamp() + 3 * LEG_S
    d = g.deviation(_enu(_origin(LAT0, LON0, MOON), lat, lon, MOON), t_end + 600.0)
    assert d.leg == 2
    assert d.cross_track_m == pytest.approx(300.0, abs=0.01)  # to the last waypoint
    assert d.along_track_m == pytest.approx(6000.0, abs=0.01)
    assert d.planned_t_s == pytest.approx(t_end)
    assert d.schedule_s == pytest.approx(600.0)
    np.testing.assert_allclose(d.planned_enu_m, g.enu_m[-1], atol=1e-9)
    assert d.from_planned_m == pytest.approx(300.0, abs=0.01)


def test_behind_and_ahead_of_schedule(square: PathGeometry) -> None:
    p = 0.5 * (square.enu_m[1] + square.enu_m[2])
    t_mid = T0.timestamp() + 1.5 * LEG_S
    assert square.deviation(p, t_mid + 120.0).schedule_s == pytest.approx(120.0, abs=0.01)
    assert square.deviation(p, t_mid - 60.0).schedule_s == pytest.approx(-60.0, abs=0.01)
    # Standing still at a corner: at the arrival (the earlier leg), ever further behind.
    corner = square.enu_m[1]
    t1 = T0.timestamp() + LEG_S
    late = [square.deviation(corner, t1 + dt) for dt in (0.0, 100.0, 500.0)]
    assert [d.leg for d in late] == [0, 0, 0]
    np.testing.assert_allclose([d.schedule_s for d in late], [0.0, 100.0, 500.0], atol=1e-6)
    assert late[2].from_planned_m == pytest.approx(1000.0, abs=0.01)  # the plan is 1 km on


def test_a_wait_at_a_waypoint_is_a_zero_length_leg() -> None:
    wps = _waypoints([SQUARE[0], SQUARE[1], SQUARE[1], SQUARE[2]])
    g = PathGeometry(wps, _origin(LAT0, LON0, MOON), MOON)
    t1 = wps[1].t_s
    d = g.deviation(g.enu_m[1], t1 + 1500.0)  # the plan left 500 s ago
    assert d.leg == 0
    assert d.cross_track_m == pytest.approx(0.0, abs=1e-6)
    assert d.schedule_s == pytest.approx(1500.0, abs=1e-6)
    np.testing.assert_allclose(g.planned_at(t1 + 500.0), g.enu_m[1], atol=1e-9)


def test_planned_at_interpolates_and_holds_the_ends(square: PathGeometry) -> None:
    t0 = T0.timestamp()
    expected = 0.75 * square.enu_m[1] + 0.25 * square.enu_m[2]
    np.testing.assert_allclose(square.planned_at(t0 + 1.25 * LEG_S), expected, atol=1e-9)
    np.testing.assert_allclose(square.planned_at(t0 - 100.0), square.enu_m[0], atol=1e-9)
    np.testing.assert_allclose(square.planned_at(t0 + 9 * LEG_S), square.enu_m[-1], atol=1e-9)
    d = square.deviation(square.enu_m[0], t0 + 0.5 * LEG_S)
    np.testing.assert_allclose(d.planned_enu_m, square.planned_at(t0 + 0.5 * LEG_S))
    assert d.from_planned_m == pytest.approx(1000.0, abs=0.01)
    assert square.enu_m.shape == (5, 3)


def test_ten_kilometres_of_two_kilometre_legs_right_to_centimetres() -> None:
    r = MOON.equatorial_radius_m
    pts = _path([60.0, 80.0, 40.0, 70.0, 50.0], 2000.0, r)
    g = PathGeometry(_waypoints(pts), _origin(LAT0, LON0, MOON), MOON)
    lat, lon = _off_leg(pts[4], pts[5], 0.5, 50.0, r)
    d = g.deviation(_enu(_origin(LAT0, LON0, MOON), lat, lon, MOON), 0.0)
    assert d.leg == 4
    assert d.cross_track_m == pytest.approx(50.0, abs=0.01)
    # The tangent plane alone would be 4 cm short here.
    assert d.along_track_m == pytest.approx(9000.0, abs=0.01)


def test_linestring_form_reads_as_the_point_form(tmp_path: Path) -> None:
    times = [_iso(k * LEG_S) for k in range(len(SQUARE))]
    line = read_traverse(_write(tmp_path, _collection([_line(SQUARE, times)]), "line.geojson"))
    shuffled = _square_points()[::-1]  # the file's order does not matter: time does
    pts = read_traverse(_write(tmp_path, _collection(shuffled), "points.geojson"))
    assert line == pts
    assert list(line.paths) == [EVERY_DEVICE]
    wps = line.paths[EVERY_DEVICE]
    assert [w.name for w in wps] == ["WP1", "WP2", "WP3", "WP4", "WP5"]
    assert (wps[1].lat_deg, wps[1].lon_deg) == pytest.approx(SQUARE[1])
    assert wps[2].t_s == pytest.approx(T0.timestamp() + 2 * LEG_S)


def test_per_device_and_every_device_paths(tmp_path: Path) -> None:
    times = [_iso(k * LEG_S) for k in range(3)]
    own = _line(SQUARE[:3], times, device="hn-02", names=["egress", "rim", "ridge"])
    tr = read_traverse(_write(tmp_path, _collection([*_square_points(), own])))
    assert set(tr.paths) == {EVERY_DEVICE, "hn-02"}
    path_02 = tr.path_for("hn-02")
    assert path_02 is not None
    assert [w.name for w in path_02] == ["egress", "rim", "ridge"]
    assert tr.path_for("hn-07") == tr.paths[EVERY_DEVICE]
    assert len(tr.paths[EVERY_DEVICE]) == 5
    only = read_traverse(_write(tmp_path, _collection([own]), "only.geojson"))
    assert only.path_for("hn-07") is None


def test_the_body_comes_from_the_file_else_the_caller(tmp_path: Path) -> None:
    feats = _square_points()
    assert read_traverse(_write(tmp_path, _collection(feats, "Earth")), body=MOON).body is EARTH
    no_body = _write(tmp_path, _collection(feats, None), "nobody.geojson")
    assert read_traverse(no_body, body=MOON).body is MOON
    with pytest.raises(TraverseError, match=r"nobody\.geojson: the plan names no body"):
        read_traverse(no_body)


def _bad(kind: str) -> tuple[Any, str]:
    """A broken plan and what its error must say."""
    feats = _square_points()
    t = [_iso(k * LEG_S) for k in range(len(SQUARE))]
    if kind == "not json":
        return '{"type": "FeatureCollection", ', "not a readable JSON"
    if kind == "not a collection":
        return feats[0], "not a GeoJSON FeatureCollection"
    if kind == "unknown body":
        return _collection(feats, "mars"), "unknown body 'mars'"
    if kind == "no features":
        return _collection([]), "has no features"
    edits: dict[str, tuple[int, str, Any, str]] = {
        "no geometry": (1, "geometry", None, "feature 1: no geometry"),
        "polygon": (2, "geometry", {"type": "Polygon", "coordinates": []},
                    "feature 2: unsupported geometry 'Polygon'"),
        "lat > 90": (1, "coordinates", [30.6, 95.0], "feature 1: latitude 95.0 is outside"),
        "lon 360": (3, "coordinates", [360.0, 25.7], "feature 3: longitude 360.0 is outside"),
        "lon < -180": (3, "coordinates", [-180.5, 25.7], "feature 3: longitude -180.5"),
        "lat, lon swapped": (1, "coordinates", [25.7, 130.6], "feature 1: latitude 130.6"),
        "no time": (2, "time", None, "feature 2: no time"),
        "bad time": (2, "time", "yesterday", "feature 2: time 'yesterday' is not ISO 8601"),
        "naive time": (4, "time", "2027-03-01T10:00:00", "feature 4: time '2027-03-01T10:00:00' "
                       "has no time zone"),
        "same time": (2, "time", t[1], "feature 2: every device is planned at the same time "
                      "as in feature 1"),
    }  # fmt: skip
    if kind in edits:
        i, key, value, msg = edits[kind]
        if key == "geometry":
            feats[i]["geometry"] = value
        elif key == "coordinates":
            feats[i]["geometry"]["coordinates"] = value
        elif value is None:
            del feats[i]["properties"]["time"]
        else:
            feats[i]["properties"]["time"] = value
        return _collection(feats), msg
    if kind == "one waypoint":
        solo = _point(30.6, 25.7, t[0], device="hn-09")
        return _collection([*feats, solo]), "feature 5: device 'hn-09' has only 1 waypoint"
    if kind == "times not increasing":
        swapped = [t[0], t[2], t[1], t[3], t[4]]
        return _collection([_line(SQUARE, swapped)]), f"feature 0 vertex 2: time {t[1]} is not"
    if kind == "times too short":
        return _collection([_line(SQUARE, t[:3])]), 'feature 0: "times" has 3 entries for 5'
    assert kind == "two lines"
    two = [_line(SQUARE, t), _line(SQUARE, t)]
    return _collection(two), "feature 1: every device already has waypoints in feature 0"


@pytest.mark.parametrize("kind", [
    "not json", "not a collection", "unknown body", "no features", "no geometry", "polygon",
    "lat > 90", "lon 360", "lon < -180", "lat, lon swapped", "no time", "bad time",
    "naive time", "same time", "one waypoint", "times not increasing", "times too short",
    "two lines",
])  # fmt: skip
def test_a_broken_plan_says_where_and_what(tmp_path: Path, kind: str) -> None:
    doc, msg = _bad(kind)
    path = _write(tmp_path, doc)
    with pytest.raises(TraverseError) as err:
        read_traverse(path, body=MOON)
    assert isinstance(err.value, ValueError)
    assert str(err.value).startswith(f"{path}: ")
    assert msg in str(err.value)


def test_a_path_needs_two_waypoints_in_time_order() -> None:
    wps = _waypoints(SQUARE[:2])
    with pytest.raises(TraverseError, match="strictly increasing"):
        PathGeometry(wps[::-1], _origin(LAT0, LON0, MOON), MOON)
    with pytest.raises(TraverseError, match="got 1"):
        PathGeometry(wps[:1], _origin(LAT0, LON0, MOON), MOON)


def test_an_earth_path_against_haversine(tmp_path: Path) -> None:
    lat0, lon0, r = 34.3, -118.2, EARTH.mean_radius_m
    pts = _path([45.0, 90.0, 135.0, 200.0], 1000.0, r, lat0, lon0)
    times = [_iso(k * LEG_S) for k in range(len(pts))]
    tr = read_traverse(_write(tmp_path, _collection([_line(pts, times)], "earth")))
    assert isinstance(tr, Traverse)
    assert tr.body is EARTH
    wps = tr.path_for("hn-01")
    assert wps is not None
    origin = _origin(lat0, lon0, EARTH)
    g = PathGeometry(wps, origin, EARTH)
    legs = [_haversine(*a, *b, r) for a, b in itertools.pairwise(pts)]
    np.testing.assert_allclose(g.leg_m, legs, rtol=0.005)
    lat, lon = _off_leg(pts[2], pts[3], 0.25, -200.0, r)  # 200 m left of the third leg
    t = wps[2].t_s + 0.25 * LEG_S
    d = g.deviation(_enu(origin, lat, lon, EARTH), t)
    assert d.leg == 2
    assert d.cross_track_m == pytest.approx(200.0, rel=0.005)
    assert d.along_track_m == pytest.approx(sum(legs[:2]) + 0.25 * legs[2], rel=0.005)
    assert d.planned_t_s == pytest.approx(t, abs=0.005 * LEG_S)
    planned = _dest(*pts[2], _bearing(*pts[2], *pts[3]), 0.25 * legs[2], r)
    assert d.from_planned_m == pytest.approx(_haversine(lat, lon, *planned, r), rel=0.005)


def test_a_route_that_comes_back_along_itself_follows_the_device() -> None:
    """Out 2 km north and back: at the same place, going out and coming back are told apart
    by the device's progress along the route, or by the clock when there is none."""
    pts = [SQUARE[0], SQUARE[1], SQUARE[0]]
    g = PathGeometry(_waypoints(pts), _origin(LAT0, LON0, MOON), MOON)
    halfway = 0.5 * (g.enu_m[0] + g.enu_m[1])  # 1 km out, on both legs
    t = T0.timestamp()
    out, back = t + 0.5 * LEG_S, t + 1.5 * LEG_S
    assert g.deviation(halfway, out).leg == 0 and g.deviation(halfway, back).leg == 1
    assert g.deviation(halfway, back).schedule_s == pytest.approx(0.0, abs=0.01)
    # Progress: a device seen at the turn-around is on its way back, even running late.
    late = g.deviation(halfway, back + 900.0, after_along_m=2000.0)
    assert late.leg == 1 and late.along_track_m == pytest.approx(3000.0, abs=0.01)
    assert late.schedule_s == pytest.approx(900.0, abs=0.01)
    # ... and one last seen 500 m out is still going out, however late the clock says it is.
    slow = g.deviation(halfway, back, after_along_m=500.0)
    assert slow.leg == 0 and slow.schedule_s == pytest.approx(LEG_S, abs=0.01)


def test_a_device_walking_an_out_and_back_route_stays_on_schedule() -> None:
    """Fixes every 100 m out and back, 3 minutes late: never put on the wrong pass."""
    pts = [SQUARE[0], SQUARE[1], SQUARE[0]]
    g = PathGeometry(_waypoints(pts), _origin(LAT0, LON0, MOON), MOON)
    t0, along = T0.timestamp(), None
    for k in range(41):
        s = 100.0 * k  # along the route, m
        leg, f = (0, s / 2000.0) if s <= 2000.0 else (1, (s - 2000.0) / 2000.0)
        p = g.enu_m[leg] + f * (g.enu_m[leg + 1] - g.enu_m[leg]) + np.array([3.0, 0.0, 0.0])
        d = g.deviation(p, t0 + s / 2.0 + 180.0, after_along_m=along)
        along = d.along_track_m
        assert d.along_track_m == pytest.approx(s, abs=0.5), k
        assert d.schedule_s == pytest.approx(180.0, abs=1.0), k
