"""Field-test analysis: every capture bundle's fix against its GNSS truth (`field_report`).

A bundle is, in this order: unreadable (listed with why, not fatal), without truth
(``no_truth``: no gnss.json or no good fix in it), failed (``failed``: no result.json, i.e.
never solved, or a result that says ``ok: false``, with its reason), or scored. A bundle can be
both failed and without truth. The statistics are over the scored fixes only, so CEP95 is
read together with how many failed.
"""

from __future__ import annotations

import math
import os
from collections.abc import Callable, Iterable, Sequence
from dataclasses import dataclass
from pathlib import Path
from typing import Any

from horizon_nav.core.bodies import body_by_name
from horizon_nav.core.bundle import Bundle, BundleError, read_bundle
from horizon_nav.core.dem.errors import DemError
from horizon_nav.core.dem.terrain import Terrain
from horizon_nav.field.errors import error_statistics, fix_error
from horizon_nav.field.terrain import site_terrain
from horizon_nav.field.truth import TruthMethod, gnss_truth


class NoBundles(ValueError):
    """No capture bundle under the given paths."""


class NoTruth(ValueError):
    """Bundles, but none with GNSS truth: says how to record it."""


HOW_TO_RECORD = (
    'record GNSS with the captures: on the device set [gnss] backend = "nmea" (and '
    "serial_port, baud) in /etc/horizon-nav/device.toml; in simulation: horizon-nav simulate "
    '--gnss-sigma-m 2, or gnss.backend = "sim" with horizon-nav device --sim'
)


@dataclass(frozen=True)
class FieldOptions:
    """See `field_report` and the `horizon-nav field-report` help."""

    truth_method: TruthMethod = "median"
    min_quality: int = 1
    # None: the fixes are above the ellipsoid already (the DEM loader converts geoid heights,
    # `core.dem.geoid`); a number overrides it, for fixes solved on heights left in a geoid
    dem_geoid_offset_m: float | None = None
    antenna_above_camera_m: float = 0.0
    relief_radius_m: float = 5000.0
    max_range_m: float = 50_000.0

    def __post_init__(self) -> None:
        if self.truth_method not in ("median", "nearest"):
            raise ValueError(f"truth method must be median or nearest, got {self.truth_method!r}")
        if not self.relief_radius_m > 0 or not self.max_range_m > 0:
            raise ValueError("relief radius and max range must be > 0")


def find_bundles(paths: Iterable[Path]) -> list[Path]:
    """Bundle directories (with bundle.json) at or anywhere below ``paths``, in name order;
    temporary ``.partial`` directories of interrupted writes are skipped."""
    found: list[Path] = []
    for p in map(Path, paths):
        if (p / "bundle.json").is_file():
            found.append(p)
            continue
        if not p.is_dir():
            raise FileNotFoundError(f"{p}: not a capture bundle or a folder of bundles")
        for root, dirs, files in os.walk(p):
            dirs[:] = sorted(d for d in dirs if not d.startswith("."))
            if "bundle.json" in files:
                found.append(Path(root))
                dirs[:] = []  # a bundle holds no bundles
    seen: set[Path] = set()
    out = []
    for d in found:
        key = d.resolve()
        if key not in seen:
            seen.add(key)
            out.append(d)
    return out


class _TerrainCache:
    """The DEM read around the sites: one window, read again only for a site too far from it."""

    def __init__(self, dem: Path, options: FieldOptions) -> None:
        self.dem = dem
        self.margin_m = max(options.max_range_m, options.relief_radius_m)
        self.radius_m = self.margin_m + 20_000.0
        self.terrain: Terrain | None = None
        self.centre: tuple[float, float] | None = None

    def around(self, lat_deg: float, lon_deg: float) -> Terrain:
        from horizon_nav.core.dem.site import load_site_terrain

        if self.terrain is not None and self.centre is not None:
            r = self.terrain.body.mean_radius_m
            d_lat = math.radians(lat_deg - self.centre[0]) * r
            d_lon = math.radians(lon_deg - self.centre[1]) * r * math.cos(math.radians(lat_deg))
            if math.hypot(d_lat, d_lon) + self.margin_m <= self.radius_m:
                return self.terrain
        self.terrain = load_site_terrain([self.dem], lat_deg=lat_deg, lon_deg=lon_deg,
                                         radius_m=self.radius_m)  # fmt: skip
        self.centre = (lat_deg, lon_deg)
        return self.terrain


def field_report(
    paths: Sequence[Path],
    *,
    dem: Path | None = None,
    options: FieldOptions = FieldOptions(),
    progress: Callable[[int, int], None] | None = None,
) -> dict[str, Any]:
    """The field-report JSON (see `horizon-nav field-report --help`) for the bundles under
    ``paths``. `NoBundles` when there are none, `NoTruth` when none has GNSS truth."""
    from horizon_nav import __version__

    dirs = find_bundles(paths)
    if not dirs:
        raise NoBundles(f"no capture bundle (a directory with bundle.json) in "
                        f"{', '.join(map(str, paths))}")  # fmt: skip
    cache = _TerrainCache(Path(dem), options) if dem is not None else None
    entries: list[dict[str, Any]] = []
    unreadable: list[dict[str, Any]] = []
    for i, d in enumerate(dirs):
        try:
            bundle = read_bundle(d)
        except BundleError as exc:
            unreadable.append({"path": str(d), "reason": str(exc)})
        else:
            entries.append(_one(bundle, cache, options))
        if progress is not None:
            progress(i + 1, len(dirs))
    if not entries:
        raise NoBundles(f"none of the {len(dirs)} bundles could be read: "
                        + "; ".join(u["reason"] for u in unreadable[:5]))  # fmt: skip
    if not any(e["truth"] is not None for e in entries):
        raise NoTruth(f"none of the {len(entries)} readable bundles has GNSS truth (gnss.json "
                      f"with a fix of quality >= {options.min_quality}): "
                      f"{HOW_TO_RECORD}")  # fmt: skip
    entries.sort(key=lambda e: e["t_ns"])
    scored = [e for e in entries if e["error_horizontal_m"] is not None]
    stats = error_statistics([e["error_horizontal_m"] for e in scored],
                             [e["error_vertical_m"] for e in scored])  # fmt: skip
    failed = [{"bundle": e["bundle"], "path": e["path"], "reason": e["reason"]}
              for e in entries if not e["ok"]]  # fmt: skip
    no_truth = [{"bundle": e["bundle"], "path": e["path"], "reason": e["truth_reason"]}
                for e in entries if e["truth"] is None]  # fmt: skip
    notes = []
    if dem is None:
        notes.append("no --dem: range_to_horizon_m and relief_m are null")
    datum_config, datum_note = _vertical_datum_config(options, cache)
    notes += _clock_notes(entries) + datum_note
    return {
        "fixes": entries,
        **stats,
        "n_scored": len(scored),
        "failed": failed,
        "no_truth": no_truth,
        "unreadable": unreadable,
        "counts": {
            "bundles": len(dirs),
            "readable": len(entries),
            "scored": len(scored),
            "failed": len(failed),
            "no_truth": len(no_truth),
            "unreadable": len(unreadable),
        },
        "config": {
            "dem": None if dem is None else str(dem),
            "paths": [str(p) for p in paths],
            "truth_method": options.truth_method,
            "min_quality": options.min_quality,
            **datum_config,
            "antenna_above_camera_m": options.antenna_above_camera_m,
            "relief_radius_m": options.relief_radius_m,
        },
        "notes": notes,
        "software_version": __version__,
    }


def _clock_notes(entries: list[dict[str, Any]]) -> list[str]:
    """Notes on the device clock against GNSS time, from the bundles' truth."""
    notes = []
    clock = [e["truth"]["dt_s"] for e in entries if e["truth"] is not None]
    lags = [e["truth"]["receive_lag_s"] for e in entries
            if e["truth"] is not None and e["truth"]["receive_lag_s"] is not None]  # fmt: skip
    worst_lag = max((abs(x) for x in lags), default=0.0)
    if worst_lag > 1.0:
        notes.append(f"GNSS fixes arrived up to {worst_lag:.1f} s off their own time on the "
                     "device clock: the device clock is off (on the Earth 1 s of clock error "
                     "is ~400 m of fix error): discipline it to GNSS (chrony)")  # fmt: skip
    worst_dt = max((abs(x) for x in clock), default=0.0)
    if worst_dt > 30.0:
        notes.append(f"the device clock and GNSS time differ by up to {worst_dt:.0f} s "
                     "(no network or RTC on the device?)")  # fmt: skip
    return notes


def _vertical_datum_config(
    options: FieldOptions, cache: _TerrainCache | None
) -> tuple[dict[str, Any], list[str]]:
    """The report's vertical datum entries: the offset added to the fix heights and where it
    came from, the datum the loader found for the --dem (its heights, how it decided, the
    geoid undulation it applied), and a note when an explicit offset is given."""
    explicit = options.dem_geoid_offset_m is not None
    config: dict[str, Any] = {
        "dem_geoid_offset_m": options.dem_geoid_offset_m if explicit else 0.0,
        "dem_geoid_offset_source": "explicit" if explicit else "loader",
        "dem_vertical_datum": None,
    }
    if cache is not None and cache.terrain is not None:
        config["dem_vertical_datum"] = cache.terrain.vertical_datums
    notes = []
    if explicit and options.dem_geoid_offset_m != 0.0:
        notes.append(f"--dem-geoid-offset-m {options.dem_geoid_offset_m:g}: added to the fix "
                     "heights; the DEM loader already puts geoid heights (SRTM's EGM96) on the "
                     "ellipsoid, so this is only for fixes solved on heights left in a "
                     "geoid")  # fmt: skip
    return config, notes


def _one(bundle: Bundle, cache: _TerrainCache | None, o: FieldOptions) -> dict[str, Any]:
    info = bundle.info
    body = body_by_name(info.body)
    res = bundle.result
    ok = bool(res is not None and res.get("ok"))
    if res is None:
        reason = "not solved (no result.json): run horizon-nav locate on it"
    elif not ok:
        reason = str(res.get("reason") or "failed (no reason given)")
    else:
        reason = None
    truth = gnss_truth(bundle.gnss, info.horizon.t_ns, body, method=o.truth_method,
                       min_quality=o.min_quality)  # fmt: skip
    entry: dict[str, Any] = {
        "bundle": info.bundle_id, "path": str(bundle.path), "t_ns": info.horizon.t_ns,
        "body": info.body, "ok": ok, "reason": reason,
        "truth": None if isinstance(truth, str) else truth.to_json(),
        "truth_reason": truth if isinstance(truth, str) else None,
        "fix": None, "error_horizontal_m": None, "error_vertical_m": None, "error_enu_m": None,
        "sigma_horizontal_m": None, "nees_horizontal": None,
        "range_to_horizon_m": None, "relief_m": None, "relief_std_m": None,
        "azimuth_span_deg": None, "terrain_note": None,
    }  # fmt: skip
    if ok and res is not None:
        entry["fix"] = {k: res.get(k) for k in ("lat_deg", "lon_deg", "height_m")}
    if isinstance(truth, str):
        return entry
    if ok and res is not None:
        try:
            err = fix_error(res, truth, body, dem_geoid_offset_m=o.dem_geoid_offset_m or 0.0,
                            antenna_above_camera_m=o.antenna_above_camera_m)  # fmt: skip
        except (ValueError, TypeError) as exc:
            entry.update(ok=False, reason=f"result.json: {exc}")
        else:
            entry.update(
                error_horizontal_m=err.horizontal_m, error_vertical_m=err.vertical_m,
                error_enu_m=err.enu_m.tolist(), sigma_horizontal_m=err.sigma_horizontal_m,
                nees_horizontal=err.nees_horizontal,
            )  # fmt: skip
    if cache is not None:
        try:
            terrain = cache.around(truth.lat_deg, truth.lon_deg)
        except DemError as exc:  # this site is off the DEM: the others may not be
            entry["terrain_note"] = f"DEM: {exc}"
            return entry
        if terrain.body.name != body.name:
            entry["terrain_note"] = f"the DEM is of the {terrain.body.name}, the bundle {body.name}"
        else:
            st = site_terrain(terrain, truth.lat_deg, truth.lon_deg,
                              result=res if entry["ok"] else None, camera=info.camera,
                              relief_radius_m=o.relief_radius_m)  # fmt: skip
            entry.update(range_to_horizon_m=st.range_to_horizon_m, relief_m=st.relief_m,
                         relief_std_m=st.relief_std_m,
                         azimuth_span_deg=None if st.azimuth_span_deg is None
                         else list(st.azimuth_span_deg), terrain_note=st.note)  # fmt: skip
    return entry
