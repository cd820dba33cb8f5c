"""Integrity of a fix: fault detection on the residuals, a protection level, the hypotheses."""

from horizon_nav.core.integrity.model import (
    STATUSES,
    Hypothesis,
    Integrity,
    Status,
    filter_takes,
)

__all__ = ["STATUSES", "Hypothesis", "Integrity", "Status", "filter_takes"]
