"""`NavigationEkf`: constant-velocity EKF over position fixes, with an innovation gate.

A fix that disagrees with the track by more than the gate (chi-square of the innovation with
3 degrees of freedom at ``gate_probability``) is rejected and reported, never absorbed: one
wrong fix (an ambiguous horizon matched to the wrong ridge) must not drag the track away.
When enough consecutive fixes are rejected *and agree with each other* (each step between
them passes the same gate, allowing for the motion the track predicts), the track itself is
the suspect (it was started from a bad prior, or the user was carried): the filter widens its
covariance to cover the latest fix, takes it, and says so. "Enough" is
``reset_after_rejections``, or as many as the fixes that confirmed the track (at most
``max_reset_rejections``): evidence against a track must outweigh the evidence for it.
Rejected fixes that disagree among themselves are the pipeline's mistakes (an ambiguous
horizon matched in different places) and leave the track alone.

Covariances are symmetrised after every step and updates use the Joseph form, which keeps
``P`` positive definite in floating point whatever the gain.

A fix may say which part of its error later fixes of the same view share (the map's,
`shared_error`): the filter then carries its covariance split into an independent and a
possibly correlated part and fuses such fixes by split covariance intersection, so that many
images of one view do not claim more than the map lets one view know.
"""

from __future__ import annotations

import itertools
import math
from dataclasses import dataclass, replace

import numpy as np
from numpy.typing import ArrayLike, NDArray

from horizon_nav.core.chi2 import chi2_ppf
from horizon_nav.core.ekf.model import ConstantVelocity
from horizon_nav.core.ekf.shared_error import (
    SharedFixError,
    bounded_part,
    intersection_weight,
    seen_fraction,
)

F64 = NDArray[np.float64]


# A fix's shared part is at most this fraction of its covariance: its pixel noise is never
# nothing (and the intersection's R_dep / (1 - omega) stays finite in every direction).
FIX_SHARED_AT_MOST = 1.0 - 1e-4


class EkfInputError(ValueError):
    """A measurement or time the filter cannot take (the message says which and why)."""


@dataclass(frozen=True)
class FilterState:
    """The estimate at ``t_ns``: ``x`` (6,) = position (m) and velocity (m/s), body frame."""

    t_ns: int
    x: F64
    P: F64

    @property
    def position_body_m(self) -> F64:
        out: F64 = self.x[:3]
        return out

    @property
    def velocity_body_m_s(self) -> F64:
        out: F64 = self.x[3:]
        return out

    @property
    def position_covariance_m2(self) -> F64:
        out: F64 = self.P[:3, :3]
        return out


@dataclass(frozen=True)
class UpdateOutcome:
    """What one measurement did. ``nis`` = innovation^T S^-1 innovation, ``gate`` its limit."""

    kind: str  # "fix" or "surface"
    t_ns: int
    accepted: bool
    innovation: F64
    innovation_covariance: F64
    nis: float
    gate: float
    reason: str | None = None  # why it was rejected
    reset: bool = False  # the track was widened to take this fix (after rejections)
    omega: float | None = None  # the split intersection's weight (`shared_error`); None: plain


def _check_covariance(C: ArrayLike, n: int, name: str) -> F64:
    M = np.asarray(C, dtype=np.float64)
    if M.shape != (n, n):
        raise EkfInputError(f"{name} must be ({n}, {n}), got {M.shape}")
    if not np.isfinite(M).all():
        raise EkfInputError(f"{name} holds NaN or inf")
    scale = max(float(np.max(np.abs(M))), 1e-300)
    if float(np.max(np.abs(M - M.T))) > 1e-9 * scale:
        raise EkfInputError(f"{name} is not symmetric (max |C - C^T| = "
                            f"{float(np.max(np.abs(M - M.T))):.3g})")  # fmt: skip
    try:
        np.linalg.cholesky(M)
    except np.linalg.LinAlgError:
        eig = np.linalg.eigvalsh(0.5 * (M + M.T))
        raise EkfInputError(
            f"{name} is not positive definite (smallest eigenvalue {eig[0]:.3g}): a fix "
            "without a usable covariance cannot be weighed; drop it or give its covariance"
        ) from None
    out: F64 = 0.5 * (M + M.T)
    return out


def _check_shared(B: ArrayLike, R: F64) -> F64:
    """A fix's shared covariance: finite, symmetric, positive semi-definite (a fix's map error
    is horizontal: rank 2 is normal)."""
    M = np.asarray(B, dtype=np.float64)
    if M.shape != (3, 3) or not np.isfinite(M).all():
        raise EkfInputError(f"fix shared covariance_m2 must be a finite (3, 3), got {M.shape}")
    M = 0.5 * (M + M.T)
    scale = max(float(np.linalg.eigvalsh(R)[-1]), 1e-12)
    if float(np.linalg.eigvalsh(M)[0]) < -1e-9 * scale:
        raise EkfInputError("fix shared covariance_m2 has a negative eigenvalue: it must be "
                            "a part of the fix's covariance (positive semi-definite)")  # fmt: skip
    out: F64 = M
    return out


def _check_vector(v: ArrayLike, n: int, name: str) -> F64:
    a = np.asarray(v, dtype=np.float64).reshape(-1)
    if a.shape != (n,) or not np.isfinite(a).all():
        raise EkfInputError(f"{name} must be {n} finite numbers, got {np.asarray(v).tolist()}")
    return a


class NavigationEkf:
    """Constant-velocity filter; see the module docstring.

    ``gate_probability`` (0.999): a consistent fix passes the gate with this probability
    (None: no gate). ``reset_after_rejections`` (3; None: never): the fewest agreeing
    rejected fixes in a row that widen the track; a track confirmed by more accepted fixes
    needs as many (at most ``max_reset_rejections``, 10).
    """

    def __init__(
        self,
        model: ConstantVelocity | None = None,
        *,
        gate_probability: float | None = 0.999,
        reset_after_rejections: int | None = 3,
        reset_velocity_sigma_m_s: float = 1.0,
        max_reset_rejections: int = 10,
    ) -> None:
        if gate_probability is not None and not 0.0 < gate_probability < 1.0:
            raise ValueError(f"gate_probability must be in (0, 1) or None, got {gate_probability}")
        if reset_after_rejections is not None and reset_after_rejections < 1:
            raise ValueError(f"reset_after_rejections must be >= 1, got {reset_after_rejections}")
        self.model = model or ConstantVelocity()
        self.gate_probability = gate_probability
        self.reset_after_rejections = reset_after_rejections
        self.reset_velocity_sigma_m_s = reset_velocity_sigma_m_s
        self.max_reset_rejections = max(max_reset_rejections, reset_after_rejections or 1)
        self._state: FilterState | None = None
        self._rejected: list[tuple[int, F64, F64]] = []  # consecutive rejected fixes
        self._confirmed = 0  # fixes accepted since the track started or was widened
        self._P_dep = np.zeros((6, 6))  # the part of P later fixes may share (`shared_error`)
        self._views: list[tuple[float, float]] = []  # (azimuth, width) of the fused shared fixes

    # -- state -------------------------------------------------------------------------------

    @property
    def initialized(self) -> bool:
        return self._state is not None

    @property
    def state(self) -> FilterState:
        if self._state is None:
            raise EkfInputError("the filter has no state yet: initialize it (from a prior or "
                                "the first fix) before predicting or updating")  # fmt: skip
        return self._state

    def initialize(
        self,
        t_ns: int,
        position_body_m: ArrayLike,
        position_covariance_m2: ArrayLike,
        velocity_body_m_s: ArrayLike = (0.0, 0.0, 0.0),
        velocity_covariance: ArrayLike | None = None,
        shared: SharedFixError | None = None,
    ) -> FilterState:
        """Start (or restart) the track. ``velocity_covariance`` defaults to
        ``reset_velocity_sigma_m_s``^2 per axis; ``shared``: the part of the position
        covariance later fixes share, when the track starts from a fix (`shared_error`)."""
        p = _check_vector(position_body_m, 3, "position_body_m")
        v = _check_vector(velocity_body_m_s, 3, "velocity_body_m_s")
        Pp = _check_covariance(position_covariance_m2, 3, "position_covariance_m2")
        Pv = (
            np.eye(3) * self.reset_velocity_sigma_m_s**2
            if velocity_covariance is None
            else _check_covariance(velocity_covariance, 3, "velocity_covariance")
        )
        P = np.zeros((6, 6))
        P[:3, :3], P[3:, 3:] = Pp, Pv
        self._state = FilterState(int(t_ns), np.concatenate((p, v)), P)
        self._rejected = []
        self._confirmed = 0
        self._P_dep, self._views = np.zeros((6, 6)), []
        if shared is not None:
            B = _check_shared(shared.covariance_m2, Pp)
            self._P_dep[:3, :3] = bounded_part(Pp, B, FIX_SHARED_AT_MOST)
            self._views = [(shared.view_azimuth_rad, shared.view_width_rad)]
        return self._state

    # -- propagation -------------------------------------------------------------------------

    def predict(self, t_ns: int) -> FilterState:
        """Propagate to ``t_ns`` (>= the state's time; irregular steps are fine)."""
        s = self.state
        t_ns = int(t_ns)
        if t_ns < s.t_ns:
            raise EkfInputError(
                f"time went backwards: asked for {t_ns} ns but the filter is at {s.t_ns} ns "
                f"({(s.t_ns - t_ns) * 1e-9:.3f} s later); fixes must come in time order "
                "(check the device clock or sort the captures)"
            )
        dt = (t_ns - s.t_ns) * 1e-9
        if dt == 0.0:
            return s
        F = self.model.transition(dt)
        Q = self.model.process_noise(dt, up_body=s.x[:3] if np.any(s.x[:3]) else None)
        P = F @ s.P @ F.T + Q
        self._state = FilterState(t_ns, F @ s.x, 0.5 * (P + P.T))
        self._P_dep = F @ self._P_dep @ F.T  # the process noise is independent of every fix
        return self._state

    @property
    def shared_position_covariance_m2(self) -> F64:
        """The part of the position covariance that later fixes may share (`shared_error`)."""
        out: F64 = self._P_dep[:3, :3].copy()
        return out

    # -- measurements ------------------------------------------------------------------------

    def update_position(
        self,
        t_ns: int,
        position_body_m: ArrayLike,
        covariance_m2: ArrayLike,
        shared: SharedFixError | None = None,
    ) -> UpdateOutcome:
        """A position fix (body frame, m) with its covariance (3, 3), at ``t_ns``; ``shared``:
        the part of that covariance later fixes of the same view share (`shared_error`)."""
        z = _check_vector(position_body_m, 3, "fix position_body_m")
        R = _check_covariance(covariance_m2, 3, "fix covariance_m2")
        s = self.predict(t_ns)
        H = np.zeros((3, 6))
        H[:, :3] = np.eye(3)
        if shared is not None:
            shared = replace(shared, covariance_m2=_check_shared(shared.covariance_m2, R))
        out = self._take_fix(t_ns, z - s.x[:3], H, R, shared, gate=True)
        if out.accepted:
            self._rejected = []
            self._confirmed += 1
            return out
        self._rejected.append((int(t_ns), z, R))
        if self.reset_after_rejections is None:
            return out
        # A track that n fixes agreed with is given up only after as many disagree in a row.
        n = min(max(self.reset_after_rejections, self._confirmed), self.max_reset_rejections)
        if len(self._rejected) < n:
            return out
        recent = self._rejected[-n:]
        if not self._agree(recent, out.gate):
            return replace(out, reason=f"{out.reason}; the last {n} rejected fixes disagree "
                           "with each other too: keeping the track")  # fmt: skip
        d = z - self.state.x[:3]
        self._widen(d)
        taken = self._take_fix(t_ns, d, H, R, shared, gate=False)
        return replace(
            taken, accepted=False, reset=True, nis=out.nis, gate=out.gate,
            reason=f"{out.reason}; {n} fixes in a row agree with each other but not with "
            "the track: widened the track to take this fix",
        )  # fmt: skip

    def _widen(self, d: F64) -> None:
        """Widen the track to cover a fix ``d`` away (and let the velocity start again), so
        that the fix is then taken with its own covariance: a fix vague along some direction
        moves the track only along the others, where a hard restart at the fix would adopt
        its worst direction. The widened track starts its shared error afresh."""
        st = self.state
        P = st.P.copy()
        P[:3, :3] += np.eye(3) * float(d @ d)  # isotropic: d dT would couple the axes
        P[3:, :] = 0.0
        P[:, 3:] = 0.0
        P[3:, 3:] = np.eye(3) * self.reset_velocity_sigma_m_s**2
        self._state = FilterState(st.t_ns, st.x.copy(), P)
        self._rejected = []
        self._confirmed = 0
        self._P_dep, self._views = np.zeros((6, 6)), []

    def _take_fix(
        self, t_ns: int, nu: F64, H: F64, R: F64, shared: SharedFixError | None, gate: bool
    ) -> UpdateOutcome:
        """One fix through `apply`, its shared part split by how much of its view the track
        has seen (`shared_error`)."""
        if shared is None:
            return self.apply(t_ns, nu, H, R, kind="fix", gate=gate)
        R_sh = bounded_part(R, shared.covariance_m2, FIX_SHARED_AT_MOST)
        rho = seen_fraction(shared, self._views)
        out = self.apply(t_ns, nu, H, R, kind="fix", gate=gate, R_shared=R_sh,
                         R_correlated=rho * R_sh)  # fmt: skip
        if out.accepted or not gate:
            self._views = [*self._views[-255:], (shared.view_azimuth_rad,
                                                 shared.view_width_rad)]  # fmt: skip
        return out

    def _agree(self, fixes: list[tuple[int, F64, F64]], gate: float) -> bool:
        """Do consecutive fixes agree, given the motion the track predicts between them?"""
        v, Pv = self.state.x[3:], self.state.P[3:, 3:]
        for (t0, z0, R0), (t1, z1, R1) in itertools.pairwise(fixes):
            dt = (t1 - t0) * 1e-9
            Q = self.model.process_noise(dt, up_body=z1)[:3, :3]
            d = z1 - z0 - v * dt
            C = R0 + R1 + Pv * dt * dt + Q
            if float(d @ np.linalg.solve(C, d)) > gate:
                return False
        return True

    def apply(
        self,
        t_ns: int,
        innovation: F64,
        H: F64,
        R: F64,
        *,
        kind: str,
        gate: bool = True,
        R_shared: F64 | None = None,
        R_correlated: F64 | None = None,
    ) -> UpdateOutcome:
        """A measurement already linearised at the current state (``t_ns`` must be the state's
        time: call `predict` first): innovation (m,), Jacobian H (m, 6), noise R (m, m).
        ``R_shared``: the part of R later measurements share (it joins the state's shared
        part); ``R_correlated``: the part that may be correlated with the state's shared
        part, weighed by split covariance intersection (`shared_error`). Both None: an
        independent measurement."""
        s = self.state
        if int(t_ns) != s.t_ns:
            raise EkfInputError(f"apply() at {t_ns} ns but the state is at {s.t_ns} ns: "
                                "predict to the measurement time first")  # fmt: skip
        m = innovation.shape[0]
        R_sh = np.zeros((m, m)) if R_shared is None else R_shared
        R_co = np.zeros((m, m)) if R_correlated is None else R_correlated
        P_dep, P_ind = self._P_dep, s.P - self._P_dep
        omega = intersection_weight(s.P, P_dep, H, R, R_co)
        P1, R1 = s.P, R
        if omega is not None:
            P1, R1 = P_ind + P_dep / omega, (R - R_co) + R_co / (1.0 - omega)
        out, x, P, K = self._update(s.t_ns, s.x, P1, innovation, H, R1, kind, gate)
        out = replace(out, omega=omega)
        if out.accepted:
            self._state = FilterState(s.t_ns, x, P)
            I_KH = np.eye(6) - K @ H
            P_ind_new = I_KH @ P_ind @ I_KH.T + K @ (R - R_sh) @ K.T
            self._P_dep = bounded_part(P, P - P_ind_new)
        return out

    def _update(
        self, t_ns: int, x: F64, P: F64, nu: F64, H: F64, R: F64, kind: str, gate: bool
    ) -> tuple[UpdateOutcome, F64, F64, F64]:
        """(outcome, state, covariance, gain) of one gated Joseph-form update of ``x``,
        ``P``; the gain is zero for a rejected measurement."""
        m = nu.shape[0]
        S = H @ P @ H.T + R
        S = 0.5 * (S + S.T)
        d2 = float(nu @ np.linalg.solve(S, nu))
        limit = math.inf
        if gate and self.gate_probability is not None:
            limit = float(chi2_ppf(self.gate_probability, m))
        if not d2 <= limit:
            sig = np.sqrt(np.diag(S))
            return UpdateOutcome(
                kind, t_ns, False, nu, S, d2, limit,
                reason=(f"{kind} rejected: innovation chi2 {d2:.1f} > gate {limit:.1f} "
                        f"(|innovation| {np.linalg.norm(nu):.1f} m, predicted sigma "
                        f"{', '.join(f'{v:.1f}' for v in sig)} m)"),
            ), x, P, np.zeros((x.shape[0], m))  # fmt: skip
        K = np.asarray(np.linalg.solve(S, H @ P).T, dtype=np.float64)  # P H^T S^-1
        I_KH = np.eye(x.shape[0]) - K @ H
        P_new = I_KH @ P @ I_KH.T + K @ R @ K.T
        out = UpdateOutcome(kind, t_ns, True, nu, S, d2, limit)
        return out, x + K @ nu, 0.5 * (P_new + P_new.T), K
