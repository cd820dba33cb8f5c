"""The device keeps the IMU calibration each press refines (`core.press_refinement`): an
accepted refinement becomes the calibration of the next press and, when the calibration came
from a file, is written over it (the old one kept as ``*.previous.json``, as a new sky session
does). A file that cannot be written (a full disk, a read-only card) loses nothing: the
refinement stays in use until power-off and the log says what to do."""

from __future__ import annotations

import logging
import shutil
from pathlib import Path
from typing import Any

from horizon_nav.core.imu.calibration import CalibrationError, ImuCalibration

log = logging.getLogger(__name__)


def refined_calibration(result: dict[str, Any]) -> ImuCalibration | None:
    """The calibration an ``ok`` press's ``imu_refinement`` stage accepted, or None."""
    stage = (result.get("stages") or {}).get("imu_refinement") or {}
    if not result.get("ok") or not stage.get("accepted") or "calibration" not in stage:
        return None
    try:
        return ImuCalibration.from_json(stage["calibration"], "the press's refinement")
    except CalibrationError as exc:
        log.warning("the press's IMU refinement is unreadable, not used: %s", exc)
        return None


def store_refined(cal: ImuCalibration, source: str) -> str | None:
    """Write ``cal`` over the calibration file ``source`` (when it is one); the problem, if
    writing failed, else None."""
    path = Path(source)
    if not source or path.suffix != ".json" or not path.is_file():
        return None  # a simulated or given calibration: kept in memory only
    try:
        shutil.copy2(path, path.with_name(path.stem + ".previous.json"))
        cal.save(path)
    except OSError as exc:
        return (f"the refined IMU calibration could not be written to {path} ({exc}); it stays "
                "in use until power-off: free space on the card (or make it writable)")  # fmt: skip
    return None
