"""Integrity of a fix: fault detection on the residuals, a protection level, the hypotheses."""

from horizon_nav.core.integrity.model import (
    FACE_AWAY_FAULTS,
    FAULT_KINDS,
    STATUSES,
    FaultKind,
    Hypothesis,
    Integrity,
    Status,
    filter_takes,
)

__all__ = [
    "FACE_AWAY_FAULTS",
    "FAULT_KINDS",
    "STATUSES",
    "FaultKind",
    "Hypothesis",
    "Integrity",
    "Status",
    "filter_takes",
]
