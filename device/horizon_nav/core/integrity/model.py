"""What a fix says about its own integrity: a status, a protection level and the hypotheses.

The shape follows GNSS receiver autonomous integrity monitoring (RAIM): a fault-detection test
on the fit's normalised residuals (``test_statistic`` against ``threshold``) and a horizontal
protection level ``hpl_m`` that bounds the horizontal error with probability ``1 -
integrity_risk``. Unlike a GNSS fix a horizon fix can match in more than one place: every
minimum of the fit that explains the horizon about as well as the best one is kept as a
`Hypothesis`, and the bound covers all of them.

``status``:

* ``ok``: one hypothesis, the residuals pass the test: the fix and its covariance stand;
* ``ambiguous``: several hypotheses that differ beyond their covariances: the fix is the best
  one, the HPL holds all of them; a filter must not take it as one Gaussian measurement;
* ``fault``: the residuals fail the test (a wrong valley, a star mismatch, a camera knocked
  between the images): no fix (``ok: false``), ``reason`` says what to do.
"""

from __future__ import annotations

import math
from dataclasses import dataclass
from typing import Any, Literal

import numpy as np
from numpy.typing import NDArray

F64 = NDArray[np.float64]
Status = Literal["ok", "ambiguous", "fault"]
STATUSES: tuple[Status, ...] = ("ok", "ambiguous", "fault")
# Why a fault: the residual test failed, the fit had to turn the camera beyond the attitude's
# uncertainty, the horizon is nearer than the map resolves, or the fix lies outside its prior.
# The guidance after it and the benchmark's tally read this.
FaultKind = Literal["residual", "attitude", "near_horizon", "outside_prior"]
FAULT_KINDS: tuple[FaultKind, ...] = ("residual", "attitude", "near_horizon", "outside_prior")
# Faults that facing a farther horizon can cure (mostly near ground the map does not hold); an
# attitude or prior fault needs a retake or a better prior instead.
FACE_AWAY_FAULTS: tuple[FaultKind, ...] = ("near_horizon", "residual")


@dataclass(frozen=True)
class Hypothesis:
    """One minimum of the fit: where, how well it explains the horizon (``cost``: mean
    robust loss per observed point in sigma^2, 0.5 for a correct fit) and its (2, 2)
    east/north covariance (m^2, at the reported fix's radial ENU)."""

    p_body: F64
    lat_deg: float
    lon_deg: float
    cost: float
    covariance_enu_m2: F64

    def to_json(self) -> dict[str, Any]:
        C = np.asarray(self.covariance_enu_m2, dtype=np.float64)
        return {
            "lat_deg": self.lat_deg,
            "lon_deg": self.lon_deg,
            "cost": _finite_or_none(self.cost),
            "covariance_enu_m2": C.tolist() if np.isfinite(C).all() else None,
        }


@dataclass(frozen=True)
class Integrity:
    """A fix's integrity (module docstring). ``hypotheses`` best first (the fix is the
    first); ``reason`` is set for ``ambiguous`` (what tells them apart) and ``fault``."""

    status: Status
    hpl_m: float
    integrity_risk: float
    test_statistic: float
    threshold: float
    hypotheses: tuple[Hypothesis, ...]
    reason: str | None = None
    dof: int = 0  # of the residual test
    fault: FaultKind | None = None  # why, with status "fault" (None: not known)
    # of the predicted horizon, the share set aside as hidden by near ground the map does not
    # hold (`profile_fit.occlusion`): the fix rests on the rest
    hidden_fraction: float = 0.0

    def __post_init__(self) -> None:
        if self.status not in STATUSES:
            raise ValueError(f"status must be one of {STATUSES}, got {self.status!r}")
        if self.fault is not None and (self.status != "fault" or self.fault not in FAULT_KINDS):
            raise ValueError(
                f"fault must be one of {FAULT_KINDS}, and only with the status 'fault'; got "
                f"status {self.status!r}, fault {self.fault!r}"
            )
        if not 0.0 < self.integrity_risk < 1.0:
            raise ValueError(f"integrity_risk must be in (0, 1), got {self.integrity_risk}")

    @property
    def ok(self) -> bool:
        """A usable fix (``ok`` or ``ambiguous``)."""
        return self.status != "fault"

    def to_json(self) -> dict[str, Any]:
        """The ``integrity`` object of `horizon-nav locate`'s JSON and result.json."""
        return {
            "status": self.status,
            "hpl_m": _finite_or_none(self.hpl_m),
            "integrity_risk": self.integrity_risk,
            "test_statistic": _finite_or_none(self.test_statistic),
            "threshold": _finite_or_none(self.threshold),
            "dof": self.dof,
            "fault": self.fault,
            "reason": self.reason,
            "hidden_fraction": self.hidden_fraction,
            "hypotheses": [h.to_json() for h in self.hypotheses],
        }


def _finite_or_none(x: float) -> float | None:
    return float(x) if math.isfinite(x) else None


def filter_takes(status: Status | str | None) -> bool:
    """Whether a navigation filter may take a fix of this integrity status as one Gaussian
    measurement: an ``ok`` fix (or one from a solver without an integrity test, ``None``)
    yes; an ``ambiguous`` one no (its hypotheses are a mixture: the filter holds it and the
    next press searches wide enough for all of them); a ``fault`` is no fix at all."""
    return status is None or status == "ok"
