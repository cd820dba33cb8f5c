"""IMU calibration on the sky: the gyro matrix, g-sensitivity, mount and accelerometer from star
images, and its refinement on every press.

**The session** (`core.imu.sky_session`): one power-on, ``N >= 6`` star images at planned
orientations, each taken while the device is held still, slews between them, the IMU running
throughout. **The model** (`core.imu.calibration`, IMU axes)::

    gyro  = K w + G f + b(t) + white      b(t) = b0 + beta(t) (beta: Gauss–Markov)
    accel = A f + b_a + white

with ``w`` the IMU's rotation relative to inertial space and ``f`` the specific force. The
camera is mounted by ``M = R_imu_from_cam_nominal @ exp([mu]x)``.

**Observations** (everything in ICRS: star attitudes are inertial and gyros sense inertial
rotation):

* each slew: the gyro integrated between the two image times with the corrected rate
  ``K^-1 (gyro - G f_hat - b(t))`` (trapezoid, exact exponential per interval, as
  `integrate_gyro`) against the stars' ``M R_cam_a R_cam_b^T M^T``;
* each still window: the mean gyro against ``K M R_cam w_body + G f + b``, where ``w_body``
  is the body's rotation (the Earth's 15 deg/h; 0.55 deg/h on the Moon), and the mean accel
  against ``A g M R_cam u + b_a`` with ``u`` the local vertical in ICRS at the image time.

**Unknowns**: K (6, see below), the mount ``mu`` (3), G (9), A (9), b_a (3), the session's
gyro bias b0 (3), its Gauss–Markov drift ``beta`` on nodes every ``bias_node_spacing_s``
(linear between them, the process's own prior), and each star attitude's error (3 per
image, its Wahba covariance as a prior: the same attitude enters two slews and a still, so its
error is shared, not counted three times). Datasheet figures (`core.imu.errors`) are a weak
prior on the calibration terms (they matter only for G on the Moon).

**The gauge** (a convention, stated in the output's notes): a small rotation of the gyro
triad (K's antisymmetric part) cannot be told from a rotation of the mount, nor from the same
rotation of the accelerometer triad: ``(K, G, A, M) -> (K R^T, G R^T, A R^T, R M)`` leaves
every observation unchanged. The IMU axes are taken to be **the gyro triad's own** (K
symmetric, its polar factor): the mount then carries the triad's rotation, and A the
accelerometer triad's rotation relative to it. A unit whose true K = S R (S symmetric) is
calibrated to K = S, mount ``R M_true``, G R^T, A R^T (`equivalent_gauge`). Every product of
the calibration (the corrected slews mapped through the mount) is the same in either gauge.

**Weights**: the white gyro noise (ARW) enters a slew (about ``ARW^2 T``) and the still means
(``ARW^2 / T_still``), correlated where a still window overlaps the slew's integration (the
full covariance of those rows is used); the accelerometer's noise density; the star
covariances and the Gauss–Markov process as priors. The covariance is ``(J^T W J)^-1`` scaled
by ``max(1, chi2 / dof)``.

**Rejections** (`SkyCalibrationFailed`, the reason says what to do): fewer than
``min_images`` usable star images or still windows; orientations that do not span (the data,
without the datasheet prior, must shrink every combination of K and the mount below
``1 / min_span_gain`` of its datasheet spread: the smallest eigenvalue of the scaled
information; the same test on A and b_a only adds a note); and after the outliers went, too
little left. Outliers are dropped and named in the notes: a still window where the device
moved (its rates' spread, or its residual failing the chi-square gate), a slew whose rotation
disagrees with the stars (a knock, an IMU dropout), a star image whose attitude disagrees with
both its slews (a wrong identification).

**Refinement** (`refine_with_press`): every press's star attitude and its fit's horizon
attitude bound the slew's rotation error; a Kalman update of K and the mount (the joint
covariance with the rest carried along) behind a chi-square gate.
"""

from __future__ import annotations

import itertools
import math
from dataclasses import dataclass, replace

import numpy as np
from numpy.typing import ArrayLike, NDArray
from scipy.linalg import cho_factor, cho_solve, cholesky, polar, solve_triangular
from scipy.optimize import least_squares

from horizon_nav.core.chi2 import chi2_isf
from horizon_nav.core.imu.calibration import ImuCalibration
from horizon_nav.core.imu.errors import (
    ACCEL_PROFILES,
    GYRO_PROFILES,
    AccelErrorFigures,
    GyroErrorFigures,
    profile_for_sensor,
)
from horizon_nav.core.imu.integrate import Slew
from horizon_nav.core.imu.samples import ImuSamples, find_gaps
from horizon_nav.core.imu.sky_session import SessionGeometry, SkySession, session_geometry
from horizon_nav.core.pnp import skew, so3_exp, so3_exp_batch

F64 = NDArray[np.float64]
I64 = NDArray[np.int64]
DEG = math.pi / 180.0
ARCSEC = DEG / 3600.0
G0 = 9.80665
REFERENCE_TEMPERATURE_C = 20.0

# K = I + T @ k for the symmetric parameters k = (xx, yy, zz, xy, xz, yz).
_SYM_PAIRS = ((0, 0), (1, 1), (2, 2), (0, 1), (0, 2), (1, 2))
_T_SYM: F64 = np.zeros((9, 6))
for _p, (_i, _j) in enumerate(_SYM_PAIRS):
    _T_SYM[3 * _i + _j, _p] = 1.0
    _T_SYM[3 * _j + _i, _p] = 1.0
_K_NAMES = ("gyro scale x", "gyro scale y", "gyro scale z",
            "gyro cross-axis xy", "gyro cross-axis xz", "gyro cross-axis yz")  # fmt: skip
_MOUNT_NAMES = ("mount about camera x", "mount about camera y", "mount about the boresight")
_A_NAMES = tuple(f"accel matrix {i}{j}" for i in "xyz" for j in "xyz")
_BA_NAMES = ("accel bias x", "accel bias y", "accel bias z")


# --------------------------------------------------------------------------------------------
# Small rotations


def so3_log(R: ArrayLike) -> F64:
    """Rotation vector (3,) of a rotation matrix (stable for small angles)."""
    from scipy.spatial.transform import Rotation

    out: F64 = Rotation.from_matrix(np.asarray(R, dtype=np.float64)).as_rotvec()
    return out


def right_jacobian(phi: ArrayLike) -> F64:
    """``exp(phi + d) ~ exp(phi) exp(J_r(phi) d)`` (3, 3)."""
    p = np.asarray(phi, dtype=np.float64).reshape(3)
    th = float(np.linalg.norm(p))
    W = skew(p)
    if th < 1e-6:
        out: F64 = np.eye(3) - 0.5 * W + (W @ W) / 6.0
        return out
    out = np.eye(3) - (1.0 - math.cos(th)) / th**2 * W + (th - math.sin(th)) / th**3 * (W @ W)
    return out


def equivalent_gauge(
    K: ArrayLike, G: ArrayLike, A: ArrayLike, R_imu_from_cam: ArrayLike
) -> tuple[F64, F64, F64, F64]:
    """A unit's (K, G, A, mount) in this calibration's gauge (module docstring): ``K = S R``
    (polar), returns ``(S, G R^T, A R^T, R @ R_imu_from_cam)``."""
    U, S = polar(np.asarray(K, dtype=np.float64), side="left")  # K = S U
    Sg: F64 = 0.5 * (S + S.T)
    Gg: F64 = np.asarray(G, dtype=np.float64) @ U.T
    Ag: F64 = np.asarray(A, dtype=np.float64) @ U.T
    Mg: F64 = U @ np.asarray(R_imu_from_cam, dtype=np.float64)
    return Sg, Gg, Ag, Mg


def _prefix_products(E: F64) -> F64:
    """(m + 1, 3, 3): I, E0, E0 E1, ..., E0 ... E_{m-1} (log2 m vectorised rounds)."""
    X = E.copy()
    d = 1
    m = X.shape[0]
    while d < m:
        X[d:] = X[:-d] @ X[d:]
        d *= 2
    out: F64 = np.concatenate((np.eye(3)[None], X), axis=0)
    return out


# --------------------------------------------------------------------------------------------
# Options and results


# The least spread the span test measures a session's gain against (K's terms, the mount).
SPAN_REFERENCE_K = 1e-3
SPAN_REFERENCE_MOUNT_RAD = 0.6e-3


@dataclass(frozen=True)
class SkyCalibrationOptions:
    """Options of `calibrate_on_sky`.

    ``gyro``/``accel``: the part's figures (None: the session's ``imu_sensor`` profile,
    `core.imu.errors`): the noise weights and the datasheet prior. ``min_images`` (6): fewest
    usable star images, and fewest still windows. ``gate_probability`` (1e-4): per
    observation group (a slew, a still's gyro, a still's accel; 3 dof), a residual less
    probable than this is an outlier. ``min_span_gain`` (5): the data alone must shrink every
    combination of K and the mount to at most 1/5 of its datasheet spread (or of 1000 ppm and
    124 arcsec where the datasheet's is smaller) (A and b_a below
    that get a note: on the Moon, with the boresight always above the horizon, the
    accelerometer's boresight scale and bias are weakly separated).
    ``bias_node_spacing_s`` (1 s): the Gauss–Markov bias's nodes (0: no drift modelled).
    ``max_still_rate_std_rad_s``: a still window whose rates spread more is not still (None:
    twice the gyro's per-sample noise plus 0.01 deg/s). ``gross_slew_error_rad`` (3 deg): a
    slew further off than this before the fit is an outlier at once. ``use_prior`` (True):
    the datasheet figures as a prior. ``max_gap_s`` (0.05): a longer gap in the samples spoils
    the slew across it.
    """

    gyro: GyroErrorFigures | None = None
    accel: AccelErrorFigures | None = None
    min_images: int = 6
    gate_probability: float = 1e-4
    min_span_gain: float = 5.0
    bias_node_spacing_s: float = 1.0
    max_still_rate_std_rad_s: float | None = None
    gross_slew_error_rad: float = 3.0 * DEG
    use_prior: bool = True
    max_gap_s: float = 0.05
    max_nfev: int = 50


@dataclass(frozen=True)
class SkyCalibration:
    """A solved session. ``calibration`` (the product); ``chi2`` / ``dof`` of the fit and the
    ``covariance_scale`` applied (``max(1, chi2 / dof)``); ``images_used`` (indices into the
    session's images with a star attitude in the fit), ``stills_used``; ``dropped``: what was
    left out and why; ``slew_residuals_arcsec`` (n, 3) the slews' final residuals (IMU axes at
    the earlier image); ``gyro_bias_rad_s`` this power-on's turn-on bias (session mean);
    ``span_gain``: how much the data alone shrink the worst-determined combination of the
    calibration terms below its datasheet spread; ``elapsed_evaluations``: residual
    evaluations."""

    calibration: ImuCalibration
    chi2: float
    dof: int
    covariance_scale: float
    images_used: tuple[int, ...]
    stills_used: tuple[int, ...]
    dropped: tuple[str, ...]
    slew_residuals_arcsec: F64
    gyro_bias_rad_s: F64
    span_gain: float
    evaluations: int
    ok: bool = True


@dataclass(frozen=True)
class SkyCalibrationFailed:
    reason: str
    dropped: tuple[str, ...] = ()
    ok: bool = False


# --------------------------------------------------------------------------------------------
# The problem


@dataclass
class _SlewLayout:
    a: int  # image index (session) at the start
    b: int
    j0: int  # sample bracketing the start: rate = (1 - l0) w[j0] + l0 w[j0 + 1]
    l0: float
    lo: int  # samples strictly inside: lo .. hi (hi < lo: none)
    hi: int
    j1: int
    l1: float
    dt: F64  # (m,) interval durations, s
    first: int  # the local sample range first .. last (inclusive)
    last: int


@dataclass
class _Still:
    image: int
    idx: I64  # samples in the window
    wbar: F64  # (n_nodes,) mean node weights over the window
    gyro_mean: F64
    accel_mean: F64


@dataclass
class _Eval:
    r: F64  # unwhitened data residuals then (whitened) prior rows
    J: F64
    n_data: int
    slew_cov: list[F64]  # per slew: (L, 3, 3) sample sensitivities @ K^-1
    slew_res: F64  # (n_slews, 3)


@dataclass
class _Figures:
    gyro: GyroErrorFigures
    accel: AccelErrorFigures
    sample_sigma_gyro: float  # rad/s per sample
    sample_sigma_accel: float


class _Problem:
    """The least-squares problem over one set of used images, stills and slews."""

    def __init__(
        self,
        session: SkySession,
        geometry: SessionGeometry,
        figures: _Figures,
        options: SkyCalibrationOptions,
        used_images: list[int],
        used_stills: list[int],
        dropped_slews: set[tuple[int, int]],
    ) -> None:
        self.session = session
        self.fig = figures
        self.opts = options
        imu = session.imu
        self.t_ns = imu.t_ns
        t_ref = int(imu.t_ns[0])
        self.t_s = (imu.t_ns - t_ref).astype(np.float64) * 1e-9
        self.gyro = imu.gyro_rad_s
        self.accel = imu.accel_m_s2
        self.images = used_images
        self.image_pos = {im: k for k, im in enumerate(used_images)}
        self.N = session.R_imu_from_cam_nominal
        self.g = session.gravity_m_s2
        self.up = geometry.up_icrs
        self.w_body = geometry.body_rate_icrs_rad_s
        self.R_meas = [np.asarray(session.images[i].R_cam_from_icrs) for i in used_images]
        self.star_cov = [np.asarray(session.images[i].covariance_rad2) for i in used_images]
        # Bias nodes over the session's images.
        t_first = (session.images[used_images[0]].still_start_ns - t_ref) * 1e-9
        t_last = (session.images[used_images[-1]].still_end_ns - t_ref) * 1e-9
        sp = options.bias_node_spacing_s
        gm = figures.gyro.bias_instability_rad_s > 0.0 or figures.gyro.rate_random_walk > 0.0
        if sp > 0.0 and gm:
            n_nodes = max(2, math.ceil((t_last - t_first) / sp) + 1)
            self.node_t = t_first + sp * np.arange(n_nodes)
        else:
            self.node_t = np.zeros(0)
        self.n_nodes = self.node_t.size
        if self.n_nodes:
            k = np.clip(((self.t_s - self.node_t[0]) // sp).astype(np.int64), 0, self.n_nodes - 2)
            alpha = np.clip((self.t_s - self.node_t[k]) / sp, 0.0, 1.0)
            self.node_k, self.node_a = k, alpha
        else:
            self.node_k = np.zeros(self.t_s.size, dtype=np.int64)
            self.node_a = np.zeros(self.t_s.size)
        # Slews between consecutive used images (less the dropped ones).
        self.slews: list[_SlewLayout] = []
        for a, b in itertools.pairwise(used_images):
            if (a, b) in dropped_slews:
                continue
            self.slews.append(self._layout(a, b))
        # Still windows.
        self.stills: list[_Still] = []
        for i in used_stills:
            if i not in self.image_pos:
                continue
            im = session.images[i]
            idx = np.flatnonzero((imu.t_ns >= im.still_start_ns) & (imu.t_ns <= im.still_end_ns))
            wbar = np.zeros(self.n_nodes)
            if self.n_nodes:
                np.add.at(wbar, self.node_k[idx], 1.0 - self.node_a[idx])
                np.add.at(wbar, self.node_k[idx] + 1, self.node_a[idx])
                wbar /= idx.size
            self.stills.append(
                _Still(i, idx, wbar, self.gyro[idx].mean(axis=0), self.accel[idx].mean(axis=0))
            )
        # Parameter layout.
        self.n_img = len(used_images)
        self.i_k = slice(0, 6)
        self.i_mu = slice(6, 9)
        self.i_G = slice(9, 18)
        self.i_A = slice(18, 27)
        self.i_ba = slice(27, 30)
        self.i_b0 = slice(30, 33)
        self.i_beta = slice(33, 33 + 3 * self.n_nodes)
        self.i_e = slice(self.i_beta.stop, self.i_beta.stop + 3 * self.n_img)
        self.n_par = self.i_e.stop
        self._prior_sigmas()
        self.L_white: F64 | None = None
        self.evaluations = 0
        self._cache: tuple[bytes, _Eval] | None = None

    # -- layout ---------------------------------------------------------------------------

    def _layout(self, a: int, b: int) -> _SlewLayout:
        t = self.t_ns
        ta, tb = self.session.images[a].t_ns, self.session.images[b].t_ns
        n = t.size
        j0 = int(np.searchsorted(t, ta, side="right")) - 1
        j0 = min(max(j0, 0), n - 2)
        l0 = float((ta - t[j0]) / (t[j0 + 1] - t[j0]))
        j1 = int(np.searchsorted(t, tb, side="right")) - 1
        j1 = min(max(j1, 0), n - 2)
        l1 = float((tb - t[j1]) / (t[j1 + 1] - t[j1]))
        inside = np.flatnonzero((t > ta) & (t < tb))
        lo, hi = (int(inside[0]), int(inside[-1])) if inside.size else (1, 0)
        nodes = np.concatenate(([float(ta)], t[inside].astype(np.float64), [float(tb)]))
        dt = np.diff(nodes) * 1e-9
        return _SlewLayout(a, b, j0, l0, lo, hi, j1, l1, dt, j0, j1 + 1)

    def _prior_sigmas(self) -> None:
        g, a = self.fig.gyro, self.fig.accel
        temp = self.session.temperature_c
        dT = 0.0 if temp is None else temp - REFERENCE_TEMPERATURE_C
        s_scale = math.hypot(g.scale_factor, g.scale_tc_per_k * dT)
        s_off = g.misalignment_rad / math.sqrt(2.0)
        self.sig_k = np.array([s_scale] * 3 + [s_off] * 3)
        self.sig_mu = np.full(3, math.hypot(g.mount_sigma_rad, s_off))
        self.sig_G = np.full(9, max(g.g_sensitivity, 1e-12))
        a_scale = math.hypot(a.scale_factor, a.scale_tc_per_k * dT)
        a_off = math.hypot(a.cross_axis, s_off)
        self.sig_A = np.array([a_scale if i == j else a_off for i in range(3) for j in range(3)])
        self.sig_ba = np.full(3, math.sqrt(a.bias_m_s2**2 + a.repeatability_m_s2**2
                                           + (a.bias_tc_m_s2_per_k * dT) ** 2))  # fmt: skip

    @property
    def calibration_sigmas(self) -> F64:
        """Datasheet sigmas of (k, mu, G, A, b_a) (30,)."""
        out: F64 = np.concatenate((self.sig_k, self.sig_mu, self.sig_G, self.sig_A, self.sig_ba))
        return out

    # -- state ----------------------------------------------------------------------------

    def unpack(self, x: F64) -> tuple[F64, F64, F64, F64, F64, F64, F64, F64]:
        K = np.eye(3) + (_T_SYM @ x[self.i_k]).reshape(3, 3)
        mu = x[self.i_mu]
        G = x[self.i_G].reshape(3, 3)
        A = np.eye(3) + x[self.i_A].reshape(3, 3)
        ba = x[self.i_ba]
        b0 = x[self.i_b0]
        beta = x[self.i_beta].reshape(-1, 3)
        e = x[self.i_e].reshape(-1, 3)
        return K, mu, G, A, ba, b0, beta, e

    def initial(self) -> F64:
        x = np.zeros(self.n_par)
        M = self.N
        if self.stills:
            b0 = []
            ba = []
            for s in self.stills:
                R = self.R_meas[self.image_pos[s.image]]
                b0.append(s.gyro_mean - M @ R @ self.w_body)
                ba.append(s.accel_mean - self.g * M @ R @ self.up[s.image])
            x[self.i_b0] = np.mean(b0, axis=0)
            x[self.i_ba] = np.mean(ba, axis=0)
        return x

    def bias_at(self, beta: F64) -> F64:
        if self.n_nodes == 0:
            return np.zeros((self.t_s.size, 3))
        out: F64 = (1.0 - self.node_a)[:, None] * beta[self.node_k] + self.node_a[:, None] * beta[
            self.node_k + 1
        ]
        return out

    # -- evaluation -----------------------------------------------------------------------

    def corrected(self, x: F64) -> tuple[F64, F64]:
        """(omega_hat, f_hat) for every sample."""
        K, _mu, G, A, ba, b0, beta, _e = self.unpack(x)
        f = (self.accel - ba) @ np.linalg.inv(A).T
        w = (self.gyro - f @ G.T - b0 - self.bias_at(beta)) @ np.linalg.inv(K).T
        return w, f

    def integrate(self, sl: _SlewLayout, w: F64) -> tuple[F64, F64]:
        """(R_hat (3, 3), sample sensitivities S (L, 3, 3) over sl.first .. sl.last)."""
        r0 = (1.0 - sl.l0) * w[sl.j0] + sl.l0 * w[sl.j0 + 1]
        r1 = (1.0 - sl.l1) * w[sl.j1] + sl.l1 * w[sl.j1 + 1]
        rates = np.vstack((r0[None], w[sl.lo : sl.hi + 1], r1[None]))
        steps = 0.5 * (rates[:-1] + rates[1:]) * sl.dt[:, None]
        C = _prefix_products(so3_exp_batch(steps))
        mid = 0.5 * (C[:-1] + C[1:]) * sl.dt[:, None, None]
        m = sl.dt.size
        node = np.zeros((m + 1, 3, 3))
        node[:-1] += 0.5 * mid
        node[1:] += 0.5 * mid
        S = np.zeros((sl.last - sl.first + 1, 3, 3))
        S[sl.j0 - sl.first] += (1.0 - sl.l0) * node[0]
        S[sl.j0 + 1 - sl.first] += sl.l0 * node[0]
        if sl.hi >= sl.lo:
            S[sl.lo - sl.first : sl.hi + 1 - sl.first] += node[1:-1]
        S[sl.j1 - sl.first] += (1.0 - sl.l1) * node[-1]
        S[sl.j1 + 1 - sl.first] += sl.l1 * node[-1]
        R: F64 = C[-1]
        return R, S

    def evaluate(self, x: F64) -> _Eval:
        key = x.tobytes()
        if self._cache is not None and self._cache[0] == key:
            return self._cache[1]
        self.evaluations += 1
        K, mu, G, A, ba, b0, beta, e = self.unpack(x)
        Kinv = np.linalg.inv(K)
        w, f = self.corrected(x)
        E = so3_exp(mu)
        M = self.N @ E
        Jr = right_jacobian(mu)
        Rt = [so3_exp(e[k]) @ self.R_meas[k] for k in range(self.n_img)]
        n_rows_data = 3 * (len(self.slews) + 2 * len(self.stills))
        rows: list[F64] = []
        jac: list[F64] = []
        slew_cov: list[F64] = []
        slew_res = np.zeros((len(self.slews), 3))
        nn = self.n_nodes
        for j, sl in enumerate(self.slews):
            Rh, S = self.integrate(sl, w)
            ka, kb = self.image_pos[sl.a], self.image_pos[sl.b]
            Q = Rt[ka] @ Rt[kb].T
            Rstar = M @ Q @ M.T
            r = so3_log(Rh @ Rstar.T)
            slew_res[j] = r
            P = S @ Kinv
            slew_cov.append(P)
            loc = slice(sl.first, sl.last + 1)
            Jrow = np.zeros((3, self.n_par))
            Jk = -np.einsum("naj,nk->ajk", P, w[loc]).reshape(3, 9)
            Jrow[:, self.i_k] = Jk @ _T_SYM
            Jrow[:, self.i_G] = -np.einsum("naj,nk->ajk", P, f[loc]).reshape(3, 9)
            Jrow[:, self.i_b0] = -P.sum(axis=0)
            if nn:
                arr = np.zeros((nn, 3, 3))
                kk, aa = self.node_k[loc], self.node_a[loc]
                np.add.at(arr, kk, -P * (1.0 - aa)[:, None, None])
                np.add.at(arr, kk + 1, -P * aa[:, None, None])
                Jrow[:, self.i_beta] = arr.transpose(1, 0, 2).reshape(3, 3 * nn)
            Jrow[:, self.i_mu] = -M @ (np.eye(3) - Q) @ Jr
            Jrow[:, self.i_e.start + 3 * ka : self.i_e.start + 3 * ka + 3] = -M
            Jrow[:, self.i_e.start + 3 * kb : self.i_e.start + 3 * kb + 3] = M @ Q
            rows.append(r)
            jac.append(Jrow)
        for s in self.stills:
            k = self.image_pos[s.image]
            R = Rt[k]
            v = R @ self.w_body  # the body's rotation, camera axes
            wE = M @ v
            fbar = f[s.idx].mean(axis=0)
            pred = K @ wE + G @ fbar + b0 + (beta.T @ s.wbar if nn else 0.0)
            rows.append(s.gyro_mean - pred)
            Jrow = np.zeros((3, self.n_par))
            Jrow[:, self.i_k] = -np.kron(np.eye(3), wE[None, :]) @ _T_SYM
            Jrow[:, self.i_G] = -np.kron(np.eye(3), fbar[None, :])
            Jrow[:, self.i_b0] = -np.eye(3)
            if nn:
                Jrow[:, self.i_beta] = -np.kron(s.wbar[None, :], np.eye(3))
            Jrow[:, self.i_mu] = K @ M @ skew(v) @ Jr
            Jrow[:, self.i_e.start + 3 * k : self.i_e.start + 3 * k + 3] = K @ M @ skew(v)
            jac.append(Jrow)
        for s in self.stills:
            k = self.image_pos[s.image]
            Ru = Rt[k] @ self.up[s.image]
            fi = self.g * M @ Ru
            rows.append(s.accel_mean - (A @ fi + ba))
            Jrow = np.zeros((3, self.n_par))
            Jrow[:, self.i_A] = -np.kron(np.eye(3), fi[None, :])
            Jrow[:, self.i_ba] = -np.eye(3)
            Jrow[:, self.i_mu] = self.g * A @ M @ skew(Ru) @ Jr
            Jrow[:, self.i_e.start + 3 * k : self.i_e.start + 3 * k + 3] = self.g * A @ M @ skew(Ru)
            jac.append(Jrow)
        r_data = np.concatenate(rows) if rows else np.zeros(0)
        J_data = np.vstack(jac) if jac else np.zeros((0, self.n_par))
        assert r_data.size == n_rows_data
        pr, pj = self._priors(x)
        ev = _Eval(np.concatenate((r_data, pr)), np.vstack((J_data, pj)), n_rows_data, slew_cov,
                   slew_res)  # fmt: skip
        self._cache = (key, ev)
        return ev

    def _priors(self, x: F64) -> tuple[F64, F64]:
        rows: list[F64] = []
        jac: list[F64] = []

        def add(sl: slice, sig: F64) -> None:
            Jp = np.zeros((sl.stop - sl.start, self.n_par))
            Jp[np.arange(sl.stop - sl.start), np.arange(sl.start, sl.stop)] = 1.0 / sig
            rows.append(x[sl] / sig)
            jac.append(Jp)

        if self.opts.use_prior:
            add(self.i_k, self.sig_k)
            add(self.i_mu, self.sig_mu)
            add(self.i_A, self.sig_A)
            add(self.i_ba, self.sig_ba)
        add(self.i_G, self.sig_G)  # always: G is weakly observed on the Moon
        # Star attitude errors.
        for k, C in enumerate(self.star_cov):
            Linv = np.linalg.inv(cholesky(C, lower=True))
            sl = slice(self.i_e.start + 3 * k, self.i_e.start + 3 * k + 3)
            Jp = np.zeros((3, self.n_par))
            Jp[:, sl] = Linv
            rows.append(Linv @ x[sl])
            jac.append(Jp)
        # The Gauss–Markov bias on its nodes.
        nn = self.n_nodes
        if nn:
            g = self.fig.gyro
            sp = self.opts.bias_node_spacing_s
            phi = math.exp(-sp / g.bias_tau_s)
            s0 = max(g.bias_instability_rad_s, 1e-12)
            q = math.sqrt(s0**2 * (1.0 - phi**2) + g.rate_random_walk**2 * sp)
            beta = x[self.i_beta].reshape(nn, 3)
            Jp = np.zeros((3 * nn, self.n_par))
            r = np.zeros(3 * nn)
            r[:3] = beta[0] / s0
            for a in range(3):
                Jp[a, self.i_beta.start + a] = 1.0 / s0
            r[3:] = ((beta[1:] - phi * beta[:-1]) / q).reshape(-1)
            rr = 3 + np.arange(3 * (nn - 1))
            Jp[rr, self.i_beta.start + 3 + np.arange(3 * (nn - 1))] = 1.0 / q
            Jp[rr, self.i_beta.start + np.arange(3 * (nn - 1))] = -phi / q
            rows.append(r)
            jac.append(Jp)
        return np.concatenate(rows), np.vstack(jac)

    def white_covariance(self, ev: _Eval) -> F64:
        """The data rows' white-noise covariance (slews and still gyro means correlated where
        a window overlaps a slew's integration; accel means independent)."""
        ns, nst = len(self.slews), len(self.stills)
        n = ev.n_data
        C = np.zeros((n, n))
        s2 = self.fig.sample_sigma_gyro**2
        a2 = self.fig.sample_sigma_accel**2
        for j, P in enumerate(ev.slew_cov):
            C[3 * j : 3 * j + 3, 3 * j : 3 * j + 3] = s2 * np.einsum("nab,ncb->ac", P, P)
            sl = self.slews[j]
            for i, s in enumerate(self.stills):
                inside = s.idx[(s.idx >= sl.first) & (s.idx <= sl.last)]
                if inside.size == 0:
                    continue
                X = s2 / s.idx.size * P[inside - sl.first].sum(axis=0)
                r0 = 3 * ns + 3 * i
                C[3 * j : 3 * j + 3, r0 : r0 + 3] = X
                C[r0 : r0 + 3, 3 * j : 3 * j + 3] = X.T
        for i, s in enumerate(self.stills):
            r0 = 3 * ns + 3 * i
            C[r0 : r0 + 3, r0 : r0 + 3] = np.eye(3) * s2 / s.idx.size
            r1 = 3 * ns + 3 * nst + 3 * i
            C[r1 : r1 + 3, r1 : r1 + 3] = np.eye(3) * a2 / s.idx.size
        return C

    def set_whitening(self, x: F64) -> F64:
        ev = self.evaluate(x)
        C = self.white_covariance(ev)
        self.C_white = C
        self.L_white = cholesky(C, lower=True) if C.size else np.zeros((0, 0))
        self._cache = None
        return C

    def whitened(self, x: F64) -> tuple[F64, F64]:
        ev = self.evaluate(x)
        assert self.L_white is not None
        nd = ev.n_data
        r = ev.r.copy()
        J = ev.J.copy()
        if nd:
            r[:nd] = solve_triangular(self.L_white, ev.r[:nd], lower=True)
            J[:nd] = solve_triangular(self.L_white, ev.J[:nd], lower=True)
        return r, J

    def groups(self) -> list[tuple[str, int, int]]:
        """(kind, image a, image b or -1) per 3 data rows, in row order."""
        out = [("slew", sl.a, sl.b) for sl in self.slews]
        out += [("gyro", s.image, -1) for s in self.stills]
        out += [("accel", s.image, -1) for s in self.stills]
        return out


# --------------------------------------------------------------------------------------------
# The solve


def still_rate_spread_limit_rad_s(imu_sensor: str, rate_hz: float) -> float:
    """The largest per-axis standard deviation of the gyro's rate (rad/s) a still window may
    have: twice the sensor's per-sample noise at ``rate_hz`` plus 0.01 deg/s. The recorder
    waits for it and the solve checks it, so a window the recorder calls still is one the
    solve keeps."""
    name, _note = profile_for_sensor(imu_sensor)
    return 2.0 * GYRO_PROFILES[name].angle_random_walk * math.sqrt(rate_hz) + 0.01 * DEG


def _figures(session: SkySession, options: SkyCalibrationOptions) -> _Figures:
    name, _note = profile_for_sensor(session.imu_sensor)
    g = options.gyro or GYRO_PROFILES[name]
    a = options.accel or ACCEL_PROFILES[name]
    rate = 1.0 / session.imu.median_period_s
    return _Figures(g, a, g.angle_random_walk * math.sqrt(rate), a.noise_density * math.sqrt(rate))


def _fit(problem: _Problem, x0: F64) -> F64:
    problem.set_whitening(x0)

    def fun(x: F64) -> F64:
        return problem.whitened(x)[0]

    def jac(x: F64) -> F64:
        return problem.whitened(x)[1]

    x = x0
    for _ in range(2):  # the second pass re-weights at the solution
        sol = least_squares(fun, x, jac=jac, method="lm", xtol=1e-12, ftol=1e-12, gtol=1e-12,
                            max_nfev=problem.opts.max_nfev)  # fmt: skip
        x = np.asarray(sol.x, dtype=np.float64)
        problem.set_whitening(x)
    return x


def _group_chi2(problem: _Problem, x: F64, P: F64) -> F64:
    """Each data group's residual chi-square against its own residual covariance
    (``Sigma - J P J^T``, the GLS residual covariance)."""
    ev = problem.evaluate(x)
    nd = ev.n_data
    Jd = ev.J[:nd]
    C = problem.C_white
    out = np.zeros(nd // 3)
    for g in range(nd // 3):
        sl = slice(3 * g, 3 * g + 3)
        Sg = C[sl, sl] - Jd[sl] @ P @ Jd[sl].T
        Sg = 0.5 * (Sg + Sg.T)
        w, V = np.linalg.eigh(Sg)
        w = np.maximum(w, 1e-6 * max(float(w.max()), 1e-30))
        z = V.T @ ev.r[sl]
        out[g] = float(np.sum(z * z / w))
    return out


def _precheck(
    session: SkySession, figures: _Figures, options: SkyCalibrationOptions
) -> tuple[list[int], list[int], list[str]] | SkyCalibrationFailed:
    """Images with a star attitude, still windows that are still; what was dropped."""
    dropped: list[str] = []
    images: list[int] = []
    n = len(session.images)
    if n < options.min_images:
        return SkyCalibrationFailed(
            f"the session has {n} star images; a calibration needs at least "
            f"{options.min_images} orientations that turn about different axes: record "
            f"{options.min_images} or more (horizon-nav calibrate-imu --plan)"
        )
    for i, im in enumerate(session.images):
        if im.ok:
            images.append(i)
        else:
            why = im.failure or "no star attitude"
            dropped.append(f"image {i + 1}: no star attitude ({why}); left out")
    if len(images) < options.min_images:
        return SkyCalibrationFailed(
            f"only {len(images)} of {n} star images gave an attitude (need "
            f"{options.min_images}): " + "; ".join(dropped) + ". Repeat those orientations "
            "(clear sky, no Sun or bright Moon in the field, hold still while the image is taken)",
            tuple(dropped),
        )
    imu = session.imu
    thr = options.max_still_rate_std_rad_s
    if thr is None:
        thr = 2.0 * figures.sample_sigma_gyro + 0.01 * DEG  # still_rate_spread_limit_rad_s
    stills: list[int] = []
    for i in images:
        im = session.images[i]
        m = (imu.t_ns >= im.still_start_ns) & (imu.t_ns <= im.still_end_ns)
        k = int(m.sum())
        if k < 10:
            dropped.append(f"image {i + 1}: only {k} IMU samples in its still window; still "
                           "readings left out")  # fmt: skip
            continue
        std = imu.gyro_rad_s[m].std(axis=0, ddof=1)
        if float(std.max()) > thr:
            dropped.append(
                f"image {i + 1}: the device moved during its still window (rate spread "
                f"{math.degrees(float(std.max())):.3f} deg/s, limit "
                f"{math.degrees(thr):.3f}); its still readings left out"
            )
            continue
        stills.append(i)
    if len(stills) < options.min_images:
        return SkyCalibrationFailed(
            f"only {len(stills)} still windows are usable (need {options.min_images}): "
            + "; ".join(d for d in dropped if "still" in d)
            + ". Repeat the session holding the device still (braced or on a tripod) for "
            "2 s at each orientation",
            tuple(dropped),
        )
    gaps = find_gaps(imu, max_gap_s=options.max_gap_s)
    t_a = session.images[images[0]].still_start_ns
    t_b = session.images[images[-1]].still_end_ns
    if imu.t_ns[0] > t_a or imu.t_ns[-1] < t_b:
        return SkyCalibrationFailed(
            "the IMU samples do not cover the session (they start or stop inside it): record "
            "the IMU from before the first image to after the last"
        )
    if gaps:
        g = gaps[0]
        return SkyCalibrationFailed(
            f"IMU dropout: no samples for {g.duration_s:.3f} s at {g.start_ns} ns; a "
            "calibration needs the IMU without gaps: check the IMU link and repeat"
        )
    return images, stills, dropped


def _span(problem: _Problem, x: F64, accel: bool = False) -> tuple[float, str]:
    """(gain, the weakest combination's leading terms): the data's information on (k, mu) (or
    on (A, b_a) with ``accel``), marginal over everything else (G and the nuisances with their
    priors, the other terms without), scaled by the datasheet sigmas; gain = the square root of
    its smallest eigenvalue: how much the data alone shrink the worst combination."""
    _r, J = problem.whitened(x)
    n_cal_prior = 6 + 3 + 9 + 3 if problem.opts.use_prior else 0
    nd = problem.evaluate(x).n_data
    keep = np.r_[np.arange(nd), np.arange(nd + n_cal_prior, J.shape[0])]
    Jd = J[keep]
    info = Jd.T @ Jd + np.eye(problem.n_par) * 1e-12
    if accel:
        t = np.arange(18, 30)
        D = np.concatenate((problem.sig_A, problem.sig_ba))
        names: tuple[str, ...] = (*_A_NAMES, *_BA_NAMES)
    else:
        t = np.arange(0, 9)
        # Against at least a reference spread: the test is of the geometry, and a tactical
        # part's small datasheet spread would otherwise fail any session.
        D = np.concatenate((np.maximum(problem.sig_k, SPAN_REFERENCE_K),
                            np.maximum(problem.sig_mu, SPAN_REFERENCE_MOUNT_RAD)))  # fmt: skip
        names = (*_K_NAMES, *_MOUNT_NAMES)
    o = np.setdiff1d(np.arange(problem.n_par), t)
    Itt, Ito, Ioo = info[np.ix_(t, t)], info[np.ix_(t, o)], info[np.ix_(o, o)]
    Im = Itt - Ito @ np.linalg.solve(Ioo, Ito.T)
    L = D[:, None] * Im * D[None, :]
    w, V = np.linalg.eigh(0.5 * (L + L.T))
    v = V[:, 0]
    lead = np.argsort(-np.abs(v))[:3]
    what = ", ".join(names[i] for i in lead if abs(v[i]) > 0.3) or names[int(lead[0])]
    return math.sqrt(max(float(w[0]), 0.0)), what


def calibrate_on_sky(
    session: SkySession,
    options: SkyCalibrationOptions = SkyCalibrationOptions(),
    *,
    geometry: SessionGeometry | None = None,
    created_utc: str = "",
) -> SkyCalibration | SkyCalibrationFailed:
    """Solve a session (module docstring). ``geometry``: the vertical and body rotation (None:
    `session_geometry`, from the site and the image times); ``created_utc`` goes into the
    calibration (core reads no clock)."""
    figures = _figures(session, options)
    pre = _precheck(session, figures, options)
    if isinstance(pre, SkyCalibrationFailed):
        return pre
    images, stills, dropped = pre
    geo = session_geometry(session) if geometry is None else geometry
    dropped_slews: set[tuple[int, int]] = set()
    gate = float(chi2_isf(options.gate_probability, 3))
    evaluations = 0
    # Gross outliers first: slews that disagree by degrees before any fit.
    prob = _Problem(session, geo, figures, options, images, stills, dropped_slews)
    x0 = prob.initial()
    ev0 = prob.evaluate(x0)
    gross = {(sl.a, sl.b) for sl, r in zip(prob.slews, ev0.slew_res, strict=True)
             if np.linalg.norm(r) > options.gross_slew_error_rad}  # fmt: skip
    for i in list(images):
        adj = [(a, b) for (a, b) in gross if i in (a, b)]
        if len(adj) == 2:
            images.remove(i)
            gross -= set(adj)
            dropped.append(f"image {i + 1}: its star attitude disagrees with the gyro on both "
                           "sides by degrees (a wrong identification?); left out")  # fmt: skip
    for a, b in gross:
        dropped_slews.add((a, b))
        dropped.append(f"slew image {a + 1} -> {b + 1}: the gyro's rotation disagrees with the "
                       "stars by degrees (a knock, or the rate beyond the gyro's range); "
                       "left out")  # fmt: skip
    while True:
        if len(images) < options.min_images or len([s for s in stills if s in images]) < (
            options.min_images
        ):
            return SkyCalibrationFailed(
                f"too little left after the outliers ({len(images)} star images, "
                f"{len([s for s in stills if s in images])} still windows; need "
                f"{options.min_images}): " + "; ".join(dropped) + ". Repeat the session",
                tuple(dropped),
            )
        prob = _Problem(session, geo, figures, options, images, stills, dropped_slews)
        if len(prob.slews) < options.min_images - 1:
            return SkyCalibrationFailed(
                f"only {len(prob.slews)} usable slews (need {options.min_images - 1}): "
                + "; ".join(dropped)
                + ". Repeat the session",
                tuple(dropped),
            )
        x = _fit(prob, prob.initial())
        evaluations += prob.evaluations
        r, J = prob.whitened(x)
        try:
            P = cho_solve(cho_factor(J.T @ J), np.eye(prob.n_par))
        except np.linalg.LinAlgError:
            return SkyCalibrationFailed(
                "the calibration is not determined by this session (singular normal "
                "equations): follow the plan (horizon-nav calibrate-imu --plan)",
                tuple(dropped),
            )
        chi = _group_chi2(prob, x, P)
        bad = np.flatnonzero(chi > gate)
        if bad.size == 0:
            break
        groups = prob.groups()
        worst = int(bad[np.argmax(chi[bad])])
        kind, a, b = groups[worst]
        failing = [groups[int(k)] for k in bad]
        if kind == "slew":
            blamed = None
            for img in (a, b):
                others = [g for g in failing if g != groups[worst] and img in (g[1], g[2])]
                if others:
                    blamed = img
                    break
            if blamed is not None:
                images.remove(blamed)
                dropped.append(
                    f"image {blamed + 1}: its star attitude disagrees with the gyro and "
                    f"accelerometer (slew chi2 {chi[worst]:.0f}, gate {gate:.0f}); left out"
                )
            else:
                dropped_slews.add((a, b))
                res = np.linalg.norm(prob.evaluate(x).slew_res[worst]) / ARCSEC
                dropped.append(
                    f"slew image {a + 1} -> {b + 1}: the gyro's rotation disagrees with the "
                    f'stars by {res:.0f}" (chi2 {chi[worst]:.0f}, gate {gate:.0f}): a knock '
                    "or an IMU glitch; left out"
                )
        else:
            stills.remove(a)
            dropped.append(
                f"image {a + 1}: the still window's {kind} mean disagrees with the model (chi2 "
                f"{chi[worst]:.0f}, gate {gate:.0f}): the device moved while held; its still "
                "readings left out"
            )
    gain, weakest = _span(prob, x)
    gain_a, weakest_a = _span(prob, x, accel=True)
    if gain_a < options.min_span_gain:
        dropped.append(
            f"accelerometer weakly determined: {weakest_a} (the data shrink its datasheet "
            f"spread {gain_a:.1f}x; gravity was seen from too few directions)"
        )
    if gain < options.min_span_gain:
        return SkyCalibrationFailed(
            f"the orientations do not span the rotation axes: {weakest} barely determined (the "
            f"data shrink its datasheet spread only {gain:.1f}x, need {options.min_span_gain:g}x)"
            ". Tilt, turn and roll the device between the images as the plan says "
            "(horizon-nav calibrate-imu --plan)",
            tuple(dropped),
        )
    return _result(prob, x, P, r, dropped, stills, gain, evaluations, created_utc)


def _nonlinearity_scale(session: SkySession, gyro: GyroErrorFigures) -> F64:
    """(3,) the scale error the unmodelled non-linearity leaves in K's diagonal: its
    datasheet figure at the slews' rms rate about each axis (K holds the non-linearity's mean
    over the session's rates; a press at rest, or faster, sees a different scale)."""
    w = np.abs(session.imu.gyro_rad_s)
    moving = w[np.linalg.norm(w, axis=1) > 5.0 * DEG]
    if gyro.nonlinearity <= 0.0 or moving.size == 0:
        return np.zeros(3)
    rms = np.sqrt(np.mean(moving**2, axis=0))
    out: F64 = gyro.nonlinearity * rms / gyro.full_scale_rad_s
    return out


def _result(
    prob: _Problem,
    x: F64,
    P: F64,
    r_white: F64,
    dropped: list[str],
    stills: list[int],
    gain: float,
    evaluations: int,
    created_utc: str,
) -> SkyCalibration:
    session = prob.session
    fig = prob.fig
    chi2 = float(r_white @ r_white)
    dof = r_white.size - prob.n_par
    scale = max(1.0, chi2 / max(dof, 1))
    Ps = P * scale
    K, mu, G, A, ba, b0, beta, _e = prob.unpack(x)
    Jr = right_jacobian(mu)
    # Joint covariance (K9, mount3, G9, A9, b_a3) from the parameters (k6, mu3, G9, A9, ba3).
    T = np.zeros((33, 30))
    T[:9, :6] = _T_SYM
    T[9:12, 6:9] = Jr
    T[12:21, 9:18] = np.eye(9)
    T[21:30, 18:27] = np.eye(9)
    T[30:33, 27:30] = np.eye(3)
    joint = T @ Ps[:30, :30] @ T.T
    joint[30:, 30:] += np.eye(3) * fig.accel.repeatability_m_s2**2
    joint[[0, 4, 8], [0, 4, 8]] += _nonlinearity_scale(session, fig.gyro) ** 2
    joint = 0.5 * (joint + joint.T)
    ev = prob.evaluate(x)
    res = ev.slew_res
    rms = float(np.sqrt(np.mean(res**2))) / ARCSEC if res.size else 0.0
    notes = [
        "IMU axes are the gyro triad's own (K symmetric); the mount carries the triad's "
        "rotation and A the accelerometer's relative to it",
        f"fit chi2 {chi2:.1f} for {dof} degrees of freedom; covariance scaled by {scale:.2f}",
        f"accelerometer scale against gravity {session.gravity_m_s2:g} m/s^2 at the site",
        f"accelerometer bias includes this power-on's repeatability "
        f"({fig.accel.repeatability_m_s2 / G0 * 1e3:.2g} mg, added to its covariance)",
    ]
    sg_post = float(np.sqrt(np.max(np.diag(joint[12:21, 12:21]))))
    sg_prior = fig.gyro.g_sensitivity
    if sg_prior > 0 and sg_post > sg_prior / 3.0:
        notes.append(
            f"g-sensitivity weakly observed: sigma {math.degrees(sg_post) * G0 * 1e3:.2g} "
            f"mdps/g against the datasheet's {math.degrees(sg_prior) * G0 * 1e3:.2g} "
            f"(gravity {session.gravity_m_s2:g} m/s^2)"
        )
    if fig.gyro.nonlinearity > 0:
        notes.append(
            "gyro scale non-linearity not modelled (its mean over the slews' rates is in K; "
            "its datasheet figure at those rates is in K's covariance)"
        )
    if session.temperature_c is not None:
        notes.append(f"K and A hold at {session.temperature_c:g} C (the session's temperature)")
    notes += dropped
    cal = ImuCalibration(
        gyro_matrix=K,
        gyro_matrix_covariance=joint[:9, :9],
        g_sensitivity=G,
        g_sensitivity_covariance=joint[12:21, 12:21],
        R_imu_from_cam=session.R_imu_from_cam_nominal @ so3_exp(mu),
        mount_covariance_rad2=joint[9:12, 9:12],
        accel_matrix=A,
        accel_bias_m_s2=ba,
        accel_covariance=joint[21:, 21:],
        temperature_c=session.temperature_c,
        n_images=len(prob.images),
        residual_rms_arcsec=rms,
        body=session.body,
        imu_sensor=session.imu_sensor,
        created_utc=created_utc,
        notes=tuple(notes),
        joint_covariance=joint,
    )
    bias = b0 + (beta.mean(axis=0) if prob.n_nodes else 0.0)
    return SkyCalibration(
        calibration=cal,
        chi2=chi2,
        dof=dof,
        covariance_scale=scale,
        images_used=tuple(prob.images),
        stills_used=tuple(s.image for s in prob.stills),
        dropped=tuple(dropped),
        slew_residuals_arcsec=res / ARCSEC,
        gyro_bias_rad_s=np.asarray(bias, dtype=np.float64),
        span_gain=gain,
        evaluations=evaluations,
    )


# --------------------------------------------------------------------------------------------
# Per-press refinement


@dataclass(frozen=True)
class PressRefineOptions:
    """``gate_probability`` (1e-3): a press whose rotation residual is less probable than this
    (3 dof) is rejected; ``gyro``: the figures for the noise (None: the calibration's
    ``imu_sensor`` profile)."""

    gate_probability: float = 1e-3
    gyro: GyroErrorFigures | None = None


def press_force_sensitivity(
    samples: ImuSamples, t0_ns: int, t1_ns: int, still_force_m_s2: ArrayLike
) -> F64:
    """(3, 3, 3) ``F[k] = integral of R_imu0_from_imu(t) (f_k(t) - f_still_k) dt`` over a
    press's slew from its (corrected) samples: a g-sensitivity error dG turns the slew by
    ``sum_k F[k] @ dG[:, k]`` once the still window's bias (which holds ``G f_still``) is
    removed."""
    t = samples.t_ns
    n = t.size
    j0 = min(max(int(np.searchsorted(t, t0_ns, side="right")) - 1, 0), n - 2)
    j1 = min(max(int(np.searchsorted(t, t1_ns, side="right")) - 1, 0), n - 2)
    inside = np.flatnonzero((t > t0_ns) & (t < t1_ns))
    lo, hi = (int(inside[0]), int(inside[-1])) if inside.size else (1, 0)
    nodes = np.concatenate(([float(t0_ns)], t[inside].astype(np.float64), [float(t1_ns)]))
    sl = _SlewLayout(0, 1, j0, float((t0_ns - t[j0]) / (t[j0 + 1] - t[j0])), lo, hi, j1,
                     float((t1_ns - t[j1]) / (t[j1 + 1] - t[j1])), np.diff(nodes) * 1e-9, j0,
                     j1 + 1)  # fmt: skip
    w = samples.gyro_rad_s
    r0 = (1.0 - sl.l0) * w[j0] + sl.l0 * w[j0 + 1]
    r1 = (1.0 - sl.l1) * w[j1] + sl.l1 * w[j1 + 1]
    rates = np.vstack((r0[None], w[lo : hi + 1], r1[None]))
    steps = 0.5 * (rates[:-1] + rates[1:]) * sl.dt[:, None]
    C = _prefix_products(so3_exp_batch(steps))
    mid = 0.5 * (C[:-1] + C[1:]) * sl.dt[:, None, None]
    f = samples.accel_m_s2
    f0 = (1.0 - sl.l0) * f[j0] + sl.l0 * f[j0 + 1]
    f1 = (1.0 - sl.l1) * f[j1] + sl.l1 * f[j1 + 1]
    fs = np.vstack((f0[None], f[lo : hi + 1], f1[None])) - np.asarray(still_force_m_s2)
    fmid = 0.5 * (fs[:-1] + fs[1:])
    out: F64 = np.einsum("nab,nk->kab", mid, fmid)
    return out


def refine_with_press(
    cal: ImuCalibration,
    slew: Slew,
    R_cam0_from_icrs: ArrayLike,
    cov0: ArrayLike,
    R_cam1_from_icrs: ArrayLike,
    cov1: ArrayLike,
    *,
    bias_sigma_rad_s: ArrayLike | None = None,
    force_sensitivity: ArrayLike | None = None,
    options: PressRefineOptions = PressRefineOptions(),
) -> tuple[ImuCalibration, bool, str]:
    """Refine ``cal`` with one press: ``slew`` integrated from the press's samples corrected
    by ``cal`` (`ImuCalibration.correct`) with the still window's bias removed
    (`integrate_gyro` with its sensitivities); ``R_cam0_from_icrs``/``cov0`` the star
    attitude at the star image, ``R_cam1_from_icrs``/``cov1`` the horizon image's attitude
    **from the horizon fit alone** (a fit that leaned on the gyro's prior would bound nothing:
    give its covariance without that prior, or inflate the axes it did not determine), both
    camera axes. ``bias_sigma_rad_s`` (3,): the still-window bias's standard error;
    ``force_sensitivity`` (`press_force_sensitivity`): models the g-sensitivity's residual
    error (None: left out).

    Returns (the refined calibration, accepted, reason). The slew's residual
    ``log(R_slew (M R0 R1^T M^T)^T)`` is modelled as ``H (dK, dmount, dG) + noise`` (ARW, the
    bias, both attitudes) and gated by its chi-square; an accepted press updates K, the mount
    and (through the joint covariance) what they are correlated with. K stays symmetric: the
    calibration's gauge (`core.imu.sky_calibration`) has no antisymmetric uncertainty."""
    name, _ = profile_for_sensor(cal.imu_sensor)
    fig = options.gyro or GYRO_PROFILES[name]
    M = cal.R_imu_from_cam
    R0 = np.asarray(R_cam0_from_icrs, dtype=np.float64)
    R1 = np.asarray(R_cam1_from_icrs, dtype=np.float64)
    Q = R0 @ R1.T
    r = so3_log(slew.R_imu0_from_imu1 @ (M @ Q @ M.T).T)
    if slew.rate_sensitivity is None or slew.bias_sensitivity is None:
        return cal, False, "the slew carries no sensitivities: integrate it with integrate_gyro"
    Kinv = np.linalg.inv(cal.gyro_matrix)
    H = np.zeros((3, 33))
    for j in range(3):
        for k in range(3):
            H[:, 3 * j + k] = slew.rate_sensitivity[k] @ Kinv[:, j]
    H[:, 9:12] = M @ (np.eye(3) - Q)
    T = max(slew.duration_s, 0.0)
    Rn = np.eye(3) * fig.angle_random_walk**2 * T
    Rn += M @ np.asarray(cov0, dtype=np.float64) @ M.T
    Rn += M @ Q @ np.asarray(cov1, dtype=np.float64) @ Q.T @ M.T
    if bias_sigma_rad_s is not None:
        B = slew.bias_sensitivity @ Kinv
        Rn += (B * np.asarray(bias_sigma_rad_s, dtype=np.float64) ** 2) @ B.T
    if force_sensitivity is not None:
        F = np.asarray(force_sensitivity, dtype=np.float64)
        for j in range(3):
            for k in range(3):
                H[:, 12 + 3 * j + k] = F[k] @ Kinv[:, j]
    P = cal.full_covariance()
    S = H @ P @ H.T + Rn
    S = 0.5 * (S + S.T)
    chi2 = float(r @ np.linalg.solve(S, r))
    gate = float(chi2_isf(options.gate_probability, 3))
    sig = np.sqrt(np.diag(S))
    if chi2 > gate:
        return (
            cal,
            False,
            (
                f"press rejected: the slew's rotation disagrees with the star and horizon "
                f'attitudes by {np.linalg.norm(r) / ARCSEC:.0f}" '
                f"(chi2 {chi2:.1f} > gate {gate:.1f}, "
                f'expected spread {np.linalg.norm(sig) / ARCSEC:.0f}"): a knock, a wrong star or '
                "horizon attitude; the calibration is unchanged"
            ),
        )
    Kg = P @ H.T @ np.linalg.inv(S)
    dx = Kg @ r
    IKH = np.eye(33) - Kg @ H
    Pn = IKH @ P @ IKH.T + Kg @ Rn @ Kg.T
    Pn = 0.5 * (Pn + Pn.T)
    dK = dx[:9].reshape(3, 3)
    dK = 0.5 * (dK + dK.T)
    notes = [n for n in cal.notes if not n.startswith("refined by presses:")]
    count = 1
    for n in cal.notes:
        if n.startswith("refined by presses:"):
            count = int(n.split(":")[1].split()[0]) + 1
    notes.append(f"refined by presses: {count}")
    new = replace(
        cal,
        gyro_matrix=cal.gyro_matrix + dK,
        gyro_matrix_covariance=Pn[:9, :9],
        R_imu_from_cam=M @ so3_exp(dx[9:12]),
        mount_covariance_rad2=Pn[9:12, 9:12],
        g_sensitivity=cal.g_sensitivity + dx[12:21].reshape(3, 3),
        g_sensitivity_covariance=Pn[12:21, 12:21],
        accel_matrix=cal.accel_matrix + dx[21:30].reshape(3, 3),
        accel_bias_m_s2=cal.accel_bias_m_s2 + dx[30:33],
        accel_covariance=Pn[21:, 21:],
        notes=tuple(notes),
        joint_covariance=Pn,
    )
    return (
        new,
        True,
        (
            f'press accepted: residual {np.linalg.norm(r) / ARCSEC:.0f}" (chi2 {chi2:.1f}, gate '
            f"{gate:.1f})"
        ),
    )


__all__ = [
    "PressRefineOptions",
    "SkyCalibration",
    "SkyCalibrationFailed",
    "SkyCalibrationOptions",
    "calibrate_on_sky",
    "equivalent_gauge",
    "press_force_sensitivity",
    "refine_with_press",
    "right_jacobian",
    "so3_log",
]
