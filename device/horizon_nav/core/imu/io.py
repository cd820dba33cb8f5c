"""IMU samples from CSV files: our capture bundle's ``imu.csv`` and common logger formats.

Columns are found by name; the unit in each header decides the conversion (deg/s or rad/s
for rates; g or m/s^2 for specific force; ns or s for time). The bundle format writes
``t_ns,gyro_x_rad_s,gyro_y_rad_s,gyro_z_rad_s,accel_x_m_s2,accel_y_m_s2,accel_z_m_s2``.
"""

from __future__ import annotations

import csv
import math
import re
from pathlib import Path

import numpy as np

from horizon_nav.core.imu.samples import ImuDataError, ImuSamples

G0 = 9.80665
BUNDLE_COLUMNS = (
    "t_ns", "gyro_x_rad_s", "gyro_y_rad_s", "gyro_z_rad_s",
    "accel_x_m_s2", "accel_y_m_s2", "accel_z_m_s2",
)  # fmt: skip


def _find(header: list[str], axis: str, kind: str) -> tuple[int, float]:
    """Index and scale to SI of the column for ``kind`` ('gyro'/'accel') and ``axis``."""
    for i, h in enumerate(header):
        low = h.strip().lower()
        if kind == "gyro" and not re.search(r"gyr", low):
            continue
        if kind == "accel" and not re.search(r"acc", low):
            continue
        if not re.search(rf"(^|[\s_]){axis}([\s_(]|$)", low):
            continue
        if kind == "gyro":
            if "deg" in low or "dps" in low:
                return i, math.pi / 180.0
            if "rad" in low:
                return i, 1.0
        else:
            if "m_s2" in low or "m/s" in low:
                return i, 1.0
            if re.search(r"\(g\)|_g$|\bg\b", low):
                return i, G0
        raise ImuDataError(f"column {h!r}: no unit I know in its header (deg/s, rad/s, g, m/s^2)")
    raise ImuDataError(f"no {kind} {axis} column in the header {header}")


def read_imu_csv(path: Path, *, t0_ns: int = 0) -> ImuSamples:
    """Samples from a CSV file. A time column in seconds is offset by ``t0_ns``."""
    try:
        with open(path, newline="", encoding="utf-8") as f:
            rows = list(csv.reader(f))
    except OSError as exc:
        raise ImuDataError(f"cannot read {path}: {exc}") from exc
    except UnicodeDecodeError as exc:
        raise ImuDataError(f"{path}: not UTF-8 text ({exc}); is it a CSV file?") from exc
    except csv.Error as exc:  # a field over csv.field_size_limit() (128 KiB), ...
        raise ImuDataError(f"{path}: not a readable CSV file ({exc})") from exc
    if len(rows) < 3:
        raise ImuDataError(f"{path}: a header and at least 2 samples are needed")
    header = rows[0]
    low = [h.strip().lower() for h in header]
    if "t_ns" in low:
        ti, tscale = low.index("t_ns"), None
    else:
        cand = [i for i, h in enumerate(low) if h.startswith("time") and "(s)" in h]
        if not cand:
            raise ImuDataError(f"{path}: no time column (t_ns, or 'Time (s)')")
        ti, tscale = cand[0], 1e9
    cols = [_find(header, a, "gyro") for a in "xyz"] + [_find(header, a, "accel") for a in "xyz"]
    try:
        body = rows[1:]
        if tscale is None:
            t = np.array([int(r[ti]) for r in body], dtype=np.int64)
        else:
            t = t0_ns + np.round(np.array([float(r[ti]) for r in body]) * tscale).astype(np.int64)
        vals = np.array([[float(r[i]) * s for i, s in cols] for r in body], dtype=np.float64)
    except (ValueError, IndexError) as exc:
        raise ImuDataError(f"{path}: malformed row ({str(exc)[:200]}); every row needs every "
                           "column") from exc  # fmt: skip
    except OverflowError as exc:  # a time beyond int64 nanoseconds
        raise ImuDataError(f"{path}: a time is out of range ({exc}); t_ns must fit in 64 bits "
                           "(UTC ns)") from exc  # fmt: skip
    return ImuSamples.from_arrays(t, vals[:, :3], vals[:, 3:])


def write_imu_csv(path: Path, samples: ImuSamples) -> None:
    """The bundle format (SI units, names carry them)."""
    tmp = path.with_name(f".{path.name}.tmp")
    with open(tmp, "w", newline="", encoding="utf-8") as f:
        w = csv.writer(f)
        w.writerow(BUNDLE_COLUMNS)
        for t, g, a in zip(samples.t_ns, samples.gyro_rad_s, samples.accel_m_s2, strict=True):
            w.writerow([int(t), *(f"{v:.9e}" for v in g), *(f"{v:.9e}" for v in a)])
    tmp.replace(path)
