"""A fix's integrity in the ground station's recording, the same for the live bridge (from
`Fix.integrity`) and for bundles (result.json's ``integrity``), both in the JSON form
(`Integrity.to_json`):

- ``<dev>/log``: one text entry per fix at the status's level (ok: INFO, ambiguous: WARN,
  fault: ERROR), the one-line summary (`integrity_line`) after a title naming the fix;
- ``<dev>/hpl_m``: the horizontal protection level as a time series;
- ``<dev>/fix/hpl``: a circle of that radius around the fix in its local horizontal plane,
  coloured by status (green, amber, red);
- ``<dev>/fix/hypotheses``: an ambiguous fix's other hypotheses, at the fix's height.

A fix without integrity (an older device) or without a bound clears the circle and the
hypotheses, so none is left standing around a newer fix.
"""

from __future__ import annotations

import math
from collections.abc import Callable, Mapping
from typing import TYPE_CHECKING, Any

import numpy as np
from numpy.typing import NDArray

from horizon_nav.core.bodies import Body
from horizon_nav.core.frames import geodetic_to_body
from horizon_nav.core.integrity.summary import integrity_line

if TYPE_CHECKING:
    from horizon_nav.ground.scene import Origin

F64 = NDArray[np.float64]
Emit = Callable[[str, Any], None]
"""(entity path, archetype) -> logged on the caller's timeline."""

STATUS_COLOURS = {"ok": [40, 200, 80], "ambiguous": [255, 176, 0], "fault": [230, 60, 60]}
STATUS_LEVELS = {"ok": "INFO", "ambiguous": "WARN", "fault": "ERROR"}
UNKNOWN_COLOUR = [200, 200, 200]


def hpl_ring(centre_enu: Any, radius_m: float, n: int = 72) -> F64:
    """(n + 1, 3) points of a closed circle of ``radius_m`` around ``centre_enu`` in the
    local horizontal (east-north) plane."""
    t = np.linspace(0.0, 2.0 * math.pi, n + 1)
    c = np.asarray(centre_enu, dtype=np.float64).reshape(3)
    ring = np.stack([c[0] + radius_m * np.sin(t), c[1] + radius_m * np.cos(t),
                     np.full_like(t, c[2])], axis=1)  # fmt: skip
    ring[-1] = ring[0]  # exactly closed
    return ring


def hypotheses_enu(integrity: Mapping[str, Any], origin: Origin, body: Body,
                   height_m: float) -> F64:  # fmt: skip
    """(N, 3) local ENU of the hypotheses (best first), at ``height_m`` (the fix's)."""
    pts = [geodetic_to_body(math.radians(float(h["lat_deg"])), math.radians(float(h["lon_deg"])),
                            height_m, body)
           for h in integrity.get("hypotheses") or []]  # fmt: skip
    if not pts:
        return np.zeros((0, 3))
    return origin.enu(np.asarray(pts, dtype=np.float64)).reshape(-1, 3)


def log_integrity(emit: Emit, dev: str, integrity: Mapping[str, Any] | None, *, title: str,
                  centre_enu: Any = None, hypotheses: F64 | None = None) -> None:  # fmt: skip
    """Log one fix's integrity (module doc). ``title`` starts the text entry ("fix b-1",
    "no fix b-1: why"); ``centre_enu``: where the fix is drawn (None for a failed fix: nothing
    is drawn or cleared); ``hypotheses``: (N, 3) ENU, the first being the fix."""
    import rerun as rr

    if integrity is None:
        if centre_enu is not None:
            _clear(emit, dev)
        return
    status = str(integrity.get("status") or "unknown")
    emit(f"{dev}/log", rr.TextLog(f"{title}; {integrity_line(integrity)}",
                                  level=STATUS_LEVELS.get(status, "WARN")))  # fmt: skip
    raw = integrity.get("hpl_m")
    hpl = float(raw) if raw is not None else math.nan
    if math.isfinite(hpl):
        emit(f"{dev}/hpl_m", rr.Scalars(hpl))
    if centre_enu is None:
        return
    if not math.isfinite(hpl):
        _clear(emit, dev)
        return
    colour = STATUS_COLOURS.get(status, UNKNOWN_COLOUR)
    ring = hpl_ring(centre_enu, hpl)
    label = f"HPL {hpl:.1f} m ({status})"
    emit(f"{dev}/fix/hpl", rr.LineStrips3D([ring], colors=[colour], labels=[label]))
    others = None if hypotheses is None else np.asarray(hypotheses, dtype=np.float64)[1:]
    if others is not None and len(others):
        labels = [f"hypothesis {i + 2}" for i in range(len(others))]
        emit(f"{dev}/fix/hypotheses", rr.Points3D(others, radii=[2.0], colors=[colour],
                                                  labels=labels))  # fmt: skip
    else:
        emit(f"{dev}/fix/hypotheses", rr.Clear(recursive=False))


def _clear(emit: Emit, dev: str) -> None:
    import rerun as rr

    emit(f"{dev}/fix/hpl", rr.Clear(recursive=False))
    emit(f"{dev}/fix/hypotheses", rr.Clear(recursive=False))
