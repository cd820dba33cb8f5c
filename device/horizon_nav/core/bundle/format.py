"""The capture bundle: one directory per button press (format version 1).

The same format for the simulator, the device and replay::

    <bundle>/
      bundle.json   what was captured (below)
      star.png      16-bit grey star image
      horizon.png   16-bit grey horizon image
      imu.csv       t_ns + gyro (rad/s) + accelerometer (m/s^2) in the IMU frame, SI units in
                    the column names (`horizon_nav.core.imu.io`)
      truth.json    simulated bundles only: the true pose at both images
      gnss.json     optional (Earth field tests): GNSS fixes around the capture (below)
      result.json   once solved: the fix, or why it failed

``bundle.json`` (all times UTC ns; angles in degrees only where named ``_deg``)::

    {"format": "horizon-nav-bundle", "version": 1, "bundle_id", "device_id",
     "software_version", "created_t_ns", "body": "moon" | "earth",
     "camera": {CameraModel.to_dict()}, "R_imu_from_cam": 3x3,
     "star": {"file", "t_ns", "exposure_s", "gain"},
     "horizon": {"file", "t_ns", "exposure_s", "gain"},
     "imu": {"file", "sensor"},
     "prior": {"lat_deg", "lon_deg", "height_m" | null, "sigma_horizontal_m"},
     "config": {...}}

``gnss.json`` (optional; absent in older bundles and without a receiver): every fix received
from shortly before the star image until after the horizon image, oldest first::

    {"receiver": "nmea:/dev/ttyAMA0" | "sim" | ...,
     "fixes": [{"t_ns", "lat_deg", "lon_deg", "height_m", "quality", "hdop", "satellites"}]}

``t_ns`` is the fix's own UTC (from the receiver), ``height_m`` is above the WGS84 ellipsoid,
``quality`` the NMEA GGA fix quality (0 none, 1 GPS, 2 DGPS, 4 RTK fixed, 5 RTK float),
``hdop`` null when the receiver did not report it. Optional per fix: ``received_t_ns``, the
device clock when the device read the fix (minus ``t_ns``, at its smallest: the receiver's
latency plus the device clock's error, which on the Earth moves a fix 0.4 m per ms). The
writer and the reader check every fix (`check_gnss`).

A reader refuses a bundle of another format or a newer version with a message that says so;
missing or malformed files are `BundleError` naming the file and what is wrong.
"""

from __future__ import annotations

import math
from dataclasses import dataclass, field
from typing import Any

import numpy as np
from numpy.typing import NDArray

from horizon_nav.core.camera import CameraModel

FORMAT = "horizon-nav-bundle"
VERSION = 1
F64 = NDArray[np.float64]


class BundleError(ValueError):
    """A capture bundle that cannot be read or written (the message names the file)."""


@dataclass(frozen=True)
class Exposure:
    file: str
    t_ns: int
    exposure_s: float
    gain: float = 1.0


@dataclass(frozen=True)
class Prior:
    lat_deg: float
    lon_deg: float
    height_m: float | None
    sigma_horizontal_m: float


@dataclass(frozen=True, eq=False)
class BundleInfo:
    """The contents of ``bundle.json``."""

    bundle_id: str
    device_id: str
    software_version: str
    created_t_ns: int
    body: str
    camera: CameraModel
    R_imu_from_cam: F64
    star: Exposure
    horizon: Exposure
    imu_file: str
    imu_sensor: str
    prior: Prior
    config: dict[str, Any] = field(default_factory=dict)
    # What the first image gives the attitude from: "stars" (the star image), or "sun" (Earth
    # by day: the first image is the Sun's disc through the ND filter, with gravity).
    attitude_source: str = "stars"

    def to_json(self) -> dict[str, Any]:
        return {
            "format": FORMAT,
            "version": VERSION,
            "bundle_id": self.bundle_id,
            "device_id": self.device_id,
            "software_version": self.software_version,
            "created_t_ns": int(self.created_t_ns),
            "body": self.body,
            "camera": self.camera.to_dict(),
            "R_imu_from_cam": np.asarray(self.R_imu_from_cam).tolist(),
            "star": _exposure_json(self.star),
            "horizon": _exposure_json(self.horizon),
            "imu": {"file": self.imu_file, "sensor": self.imu_sensor},
            "prior": {
                "lat_deg": self.prior.lat_deg,
                "lon_deg": self.prior.lon_deg,
                "height_m": self.prior.height_m,
                "sigma_horizontal_m": self.prior.sigma_horizontal_m,
            },
            "config": self.config,
            "attitude": {"source": self.attitude_source},
        }

    @classmethod
    def from_json(cls, d: Any, *, source: str) -> BundleInfo:
        if not isinstance(d, dict):
            raise BundleError(f"{source}: not a JSON object")
        if d.get("format") != FORMAT:
            raise BundleError(f"{source}: not a capture bundle (format {_short(d.get('format'))})")
        v = d.get("version")
        if isinstance(v, bool) or not isinstance(v, int) or v > VERSION or v < 1:
            raise BundleError(
                f"{source}: bundle format version {_short(v)}; this software reads up to "
                f"{VERSION}: update horizon-nav"
            )
        try:
            R = np.asarray(d["R_imu_from_cam"], dtype=np.float64)
            if R.shape != (3, 3) or not np.allclose(R @ R.T, np.eye(3), atol=1e-6):
                raise BundleError(f"{source}: R_imu_from_cam is not a 3x3 rotation")
            p = d["prior"]
            return cls(
                bundle_id=str(d["bundle_id"]),
                device_id=str(d["device_id"]),
                software_version=str(d["software_version"]),
                created_t_ns=int(d["created_t_ns"]),
                body=_body(d["body"], source),
                camera=CameraModel.from_dict(d["camera"], source=f"{source}: camera"),
                R_imu_from_cam=R,
                star=_exposure(d["star"], "star", source),
                horizon=_exposure(d["horizon"], "horizon", source),
                imu_file=_file_name(d["imu"], "imu", source),
                imu_sensor=str(d["imu"].get("sensor", "unknown")),
                prior=_prior(p, source),
                config=dict(d.get("config", {})),
                attitude_source=_attitude_source(d.get("attitude", {}), source),
            )
        # OverflowError: an integer too large for a float (JSON numbers have no limit)
        except (KeyError, TypeError, ValueError, OverflowError) as exc:
            if isinstance(exc, BundleError):
                raise
            raise BundleError(f"{source}: missing or malformed field: "
                             f"{_short(exc, 200)}") from exc  # fmt: skip


def _prior(p: Any, source: str) -> Prior:
    prior = Prior(
        lat_deg=float(p["lat_deg"]),
        lon_deg=float(p["lon_deg"]),
        height_m=None if p.get("height_m") is None else float(p["height_m"]),
        sigma_horizontal_m=float(p["sigma_horizontal_m"]),
    )
    ok = (-90.0 <= prior.lat_deg <= 90.0 and math.isfinite(prior.lon_deg)
          and 0.0 < prior.sigma_horizontal_m < math.inf
          and (prior.height_m is None or math.isfinite(prior.height_m)))  # fmt: skip
    if not ok:
        raise BundleError(
            f"{source}: prior {prior} is out of range (lat_deg in [-90, 90], lon_deg finite, "
            "sigma_horizontal_m > 0 and finite, height_m finite or null); correct the prior "
            "in bundle.json or locate with --prior"
        )
    return prior


def _file_name(d: Any, name: str, source: str) -> str:
    """``d["file"]``: a plain file name inside the bundle directory."""
    v = d["file"]
    if (not isinstance(v, str) or v in ("", ".", "..") or any(c in v for c in "/\\\0")
            or len(v) > 255):  # fmt: skip
        raise BundleError(f"{source}: {name}.file must be a file name inside the bundle "
                          f"directory, got {_short(v)}")  # fmt: skip
    return v


def _attitude_source(d: Any, source: str) -> str:
    v = d.get("source", "stars") if isinstance(d, dict) else None
    if v not in ("stars", "sun"):
        raise BundleError(f"{source}: attitude.source must be 'stars' or 'sun', got {_short(v)}")
    return str(v)


def _body(v: Any, source: str) -> str:
    if v not in ("moon", "earth"):
        raise BundleError(f"{source}: body must be 'moon' or 'earth', got {_short(v)}")
    return str(v)


def _exposure_json(e: Exposure) -> dict[str, Any]:
    return {"file": e.file, "t_ns": int(e.t_ns), "exposure_s": e.exposure_s, "gain": e.gain}


def _exposure(d: Any, name: str, source: str) -> Exposure:
    e = Exposure(_file_name(d, name, source), int(d["t_ns"]), float(d["exposure_s"]),
                 float(d.get("gain", 1)))  # fmt: skip
    if not 0 < e.exposure_s < math.inf:
        raise BundleError(f"{source}: {name}.exposure_s must be > 0 and finite, got {e.exposure_s}")
    if not 0 <= e.gain < math.inf:
        raise BundleError(f"{source}: {name}.gain must be >= 0 and finite, got {e.gain}")
    return e


GNSS_FIX_FIELDS = ("t_ns", "lat_deg", "lon_deg", "height_m", "quality", "hdop", "satellites")


def check_gnss(d: Any, *, source: str) -> dict[str, Any]:
    """``gnss.json`` checked and normalised (ints as ints, floats as floats, hdop None when
    unknown); a `BundleError` naming ``source``, the fix and the field when it is malformed."""
    if not isinstance(d, dict):
        raise BundleError(f"{source}: not a JSON object")
    receiver = d.get("receiver")
    if not isinstance(receiver, str) or not receiver:
        raise BundleError(f"{source}: 'receiver' must be a non-empty string, "
                          f"got {_short(receiver)}")  # fmt: skip
    fixes = d.get("fixes")
    if not isinstance(fixes, list):
        raise BundleError(f"{source}: 'fixes' must be a list, got {type(fixes).__name__}")
    out = []
    for i, f in enumerate(fixes):
        where = f"{source}: fixes[{i}]"
        if not isinstance(f, dict):
            raise BundleError(f"{where}: not a JSON object")
        missing = [k for k in GNSS_FIX_FIELDS if k not in f]
        if missing:
            raise BundleError(f"{where}: missing {', '.join(missing)}")
        out.append({
            "t_ns": _int_field(f["t_ns"], where, "t_ns"),
            "lat_deg": _float_field(f["lat_deg"], where, "lat_deg", -90.0, 90.0),
            "lon_deg": _float_field(f["lon_deg"], where, "lon_deg", -180.0, 360.0),
            "height_m": _float_field(f["height_m"], where, "height_m", -1e5, 1e5),
            "quality": _int_field(f["quality"], where, "quality"),
            "hdop": _hdop(f["hdop"], where),
            "satellites": _int_field(f["satellites"], where, "satellites"),
        })  # fmt: skip
        if f.get("received_t_ns") is not None:
            out[-1]["received_t_ns"] = _int_field(f["received_t_ns"], where, "received_t_ns")
    return {"receiver": receiver, "fixes": out}


def _int_field(v: Any, where: str, name: str) -> int:
    # JSON has one number type: an integral float (1.0) is accepted, a bool or 1.5 is not.
    # (an int is checked as it is: math.isfinite(10**400) would overflow)
    if (isinstance(v, bool) or not isinstance(v, (int, float))
            or (isinstance(v, float) and (not math.isfinite(v) or v != int(v)))):  # fmt: skip
        raise BundleError(f"{where}: {name} must be an integer, got {_short(v)}")
    if not -(2**63) <= v < 2**63:
        raise BundleError(f"{where}: {name} must be an integer within 64 bits, got {_short(v)}")
    return int(v)


def _float_field(v: Any, where: str, name: str, lo: float, hi: float) -> float:
    # Compared before float(): an integer beyond a float's range (10**400) is out of range too.
    if isinstance(v, bool) or not isinstance(v, (int, float)) or not lo <= v <= hi:
        raise BundleError(f"{where}: {name} must be a number within {lo:g}..{hi:g}, "
                          f"got {_short(v)}")  # fmt: skip
    return float(v)


def _short(v: Any, limit: int = 80) -> str:
    """``repr(v)``, cut to ``limit`` characters (a garbage field can be megabytes long)."""
    try:
        r = repr(v)
    except ValueError:  # an int of more than sys.get_int_max_str_digits() digits
        return f"an integer of about {int(v.bit_length() * 0.30103)} digits"
    return r if len(r) <= limit else f"{r[: limit - 20]}... ({len(r)} characters)"


def _hdop(v: Any, where: str) -> float | None:
    # A receiver that leaves the HDOP field empty gives NaN (`NmeaGnss`): unknown, as null.
    if v is None or (isinstance(v, float) and math.isnan(v)):
        return None
    return _float_field(v, where, "hdop", 0.0, 1e4)
