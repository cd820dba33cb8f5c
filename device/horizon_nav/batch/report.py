"""Batch report: the paper's figures and a markdown summary from batch-analysis results.

``write_report(results, out_dir)`` takes the JSON result of one batch analysis (a dict), or a
list of them (one per solver: tdlt, epnp, sqpnp, ...), and writes into ``out_dir``:

- ``error_distributions.png`` (the paper's Fig. 8): the position error along each camera axis
  (x right / lateral, y down, z boresight), one row of histograms per solver, with the median
  and the 95th percentile of |error| annotated. A horizon constrains the axes unequally, so the
  widths differ; a median away from zero is a bias, not noise. Each panel's bins stop at the
  99th percentile of |error| of the non-outlier runs (shared by the solvers when their scales
  are alike) so a divergent run does not flatten the rest; how many runs fall outside is said
  in the title.
- ``xz_coupling.png`` (Figs. 9-11): x error against z error with the sample's 1-sigma and
  3-sigma covariance ellipses (a tilted ellipse is the lateral / boresight coupling of a
  horizon fix; gross outliers, see OUTLIER_MADS, are left out of it and counted); below,
  horizontal error against the prior's offset sqrt(x^2 + z^2), failed runs marked at the top,
  which shows how far off a prior may be and still converge.
- ``covariance.png`` (Figs. 12-13): the sample covariance and correlation of the error
  components, 3 x 3 for position, 6 x 6 with the rotation errors of 6-DOF solvers, values
  written in the cells: which errors trade against which (gross outliers left out, counted).
- ``timing_failures.png``: elapsed time and iterations per run and the failed fraction, per
  solver (the picture beside Table 2).
- ``error_map.png``: the run sites (lon, lat) coloured by horizontal error on a log scale,
  failed runs as red crosses: whether errors or failures cluster in some terrain.
- ``summary.md``: the config, the Table-2-like statistics (one column per solver), the failure
  reasons with counts, and each figure with a caption saying what to look for.

Statistics are computed from ``runs`` (the batch's own ``summary`` is not needed). A run is
failed when ``failed`` is true or it has no finite ``error_cam_m``; failed runs are counted but
left out of every error statistic. Timing and iteration statistics use every run that reports
them (a failed run costs time too). Matplotlib is imported inside the drawing functions and used
through its object-oriented API on the Agg canvas (no pyplot state), so importing this module
is cheap and safe in any process.
"""

from __future__ import annotations

import json
import math
import os
from collections import Counter
from collections.abc import Callable, Sequence
from dataclasses import dataclass
from pathlib import Path
from typing import TYPE_CHECKING, Any

import numpy as np
from numpy.typing import NDArray

if TYPE_CHECKING:
    from matplotlib.axes import Axes
    from matplotlib.figure import Figure

F64 = NDArray[np.float64]

DPI = 110
REASON_MAX_CHARS = 120
SUMMARY_NAME = "summary.md"
AXES = ("x", "y", "z")
AXIS_NAMES = {"x": "x (lateral, right)", "y": "y (down)", "z": "z (boresight)"}
NO_SUCCESS = "no successful runs"
# Solvers share a histogram range when their 99th percentiles differ by at most this factor.
SHARE_RANGE_FACTOR = 5.0
# Covariances (ellipses, heatmaps) leave out gross outliers: successful runs whose 3-D error is
# beyond median + OUTLIER_MADS robust sigmas (1.4826 MAD), once there are OUTLIER_MIN_RUNS runs.
# One undetected divergence would otherwise be the whole covariance. Histograms and Table 2
# keep every successful run.
OUTLIER_MADS = 10.0
OUTLIER_MIN_RUNS = 10


# --------------------------------------------------------------------------------------------
# Input: validation and parsing
# --------------------------------------------------------------------------------------------


@dataclass(frozen=True)
class Batch:
    """One solver's batch, as per-run arrays (failed runs hold NaN errors)."""

    label: str  # column name: the solver, made unique when a solver appears twice
    config: dict[str, Any]
    failed: NDArray[np.bool_]  # (n,)
    reasons: list[str]  # one per failed run
    lat_deg: F64  # (n,)
    lon_deg: F64  # (n,)
    prior_offset_cam_m: F64  # (n, 3)
    error_cam_m: F64  # (n, 3)
    error_horizontal_m: F64  # (n,)
    error_3d_m: F64  # (n,)
    rotation_error_deg: F64  # (n, 3)
    elapsed_s: F64  # (n,)
    iterations: F64  # (n,)

    @property
    def n_runs(self) -> int:
        return int(self.failed.size)

    @property
    def ok(self) -> NDArray[np.bool_]:
        return ~self.failed

    @property
    def n_ok(self) -> int:
        return int(self.ok.sum())

    @property
    def has_rotation(self) -> bool:
        """A 6-DOF result: every successful run reports its rotation error."""
        return self.n_ok > 0 and bool(np.isfinite(self.rotation_error_deg[self.ok]).all())

    @property
    def core(self) -> NDArray[np.bool_]:
        """Successful runs that are not gross outliers (see OUTLIER_MADS)."""
        core: NDArray[np.bool_] = self.ok & np.isfinite(self.error_3d_m)
        if int(core.sum()) < OUTLIER_MIN_RUNS:
            return core
        e = self.error_3d_m[core]
        med = float(np.median(e))
        sigma = 1.4826 * float(np.median(np.abs(e - med)))
        if sigma > 0.0:
            core &= ~(self.error_3d_m > med + OUTLIER_MADS * sigma)
        return core

    @property
    def n_outliers(self) -> int:
        return self.n_ok - int(self.core.sum())


def _float(value: Any) -> float:
    try:
        return float(value) if value is not None else math.nan
    except (TypeError, ValueError):
        return math.nan


def _vec3(value: Any, *, where: str) -> F64:
    if value is None:
        return np.full(3, np.nan)
    try:
        arr = np.asarray(value, dtype=np.float64).reshape(3)
    except (TypeError, ValueError) as exc:
        raise ValueError(f"{where}: expected [x, y, z] or null, got {value!r}") from exc
    return arr


def _labels(solvers: Sequence[str]) -> list[str]:
    counts = Counter(solvers)
    seen: Counter[str] = Counter()
    out = []
    for s in solvers:
        seen[s] += 1
        out.append(s if counts[s] == 1 else f"{s} #{seen[s]}")
    return out


def _parse_batch(result: dict[str, Any], label: str, index: int) -> Batch:
    runs = result["runs"]
    if not isinstance(runs, list):
        raise ValueError(f"batch result #{index}: 'runs' must be a list, got {type(runs)}")
    n = len(runs)
    err = np.full((n, 3), np.nan)
    rot = np.full((n, 3), np.nan)
    prior = np.full((n, 3), np.nan)
    eh, e3, lat, lon, elapsed, iters = (np.full(n, np.nan) for _ in range(6))
    failed = np.zeros(n, dtype=bool)
    reasons: list[str] = []
    for i, run in enumerate(runs):
        where = f"batch result #{index} ({label}), run {i}"
        if not isinstance(run, dict):
            raise ValueError(f"{where}: expected a dict, got {type(run).__name__}")
        err[i] = _vec3(run.get("error_cam_m"), where=f"{where} error_cam_m")
        rot[i] = _vec3(run.get("rotation_error_deg"), where=f"{where} rotation_error_deg")
        prior[i] = _vec3(run.get("prior_offset_cam_m"), where=f"{where} prior_offset_cam_m")
        lat[i], lon[i] = _float(run.get("lat_deg")), _float(run.get("lon_deg"))
        elapsed[i], iters[i] = _float(run.get("elapsed_s")), _float(run.get("iterations"))
        failed[i] = bool(run.get("failed", False)) or not np.isfinite(err[i]).all()
        if failed[i]:
            reason = run.get("reason")
            if reason is None:
                reason = "(no reason given)" if run.get("failed") else "(no error recorded)"
            reasons.append(str(reason))
            continue
        h = _float(run.get("error_horizontal_m"))
        eh[i] = h if np.isfinite(h) else math.hypot(err[i, 0], err[i, 2])
        d = _float(run.get("error_3d_m"))
        e3[i] = d if np.isfinite(d) else float(np.linalg.norm(err[i]))
    config = result.get("config") or {}
    return Batch(
        label=label,
        config=dict(config) if isinstance(config, dict) else {"config": config},
        failed=failed,
        reasons=reasons,
        lat_deg=lat,
        lon_deg=lon,
        prior_offset_cam_m=prior,
        error_cam_m=np.where(failed[:, None], np.nan, err),
        error_horizontal_m=eh,
        error_3d_m=e3,
        rotation_error_deg=np.where(failed[:, None], np.nan, rot),
        elapsed_s=elapsed,
        iterations=iters,
    )


def load_batches(results: dict[str, Any] | list[dict[str, Any]]) -> list[Batch]:
    """Validate one batch result or a list of them and parse each into a `Batch`.

    Raises ValueError naming what is missing (``solver``, ``runs``) or malformed.
    """
    items = [results] if isinstance(results, dict) else results
    if not isinstance(items, list | tuple) or not items:
        raise ValueError("results must be a batch result dict or a non-empty list of them")
    for i, item in enumerate(items):
        if not isinstance(item, dict):
            raise ValueError(f"batch result #{i} must be a dict, got {type(item).__name__}")
        missing = [key for key in ("solver", "runs") if key not in item]
        if missing:
            names = ", ".join(repr(k) for k in missing)
            raise ValueError(f"batch result #{i} is missing required key(s): {names}")
    labels = _labels([str(item["solver"]) for item in items])
    return [_parse_batch(item, labels[i], i) for i, item in enumerate(items)]


# --------------------------------------------------------------------------------------------
# Statistics (Table 2)
# --------------------------------------------------------------------------------------------


def _finite(a: F64) -> F64:
    out: F64 = a[np.isfinite(a)]
    return out


def _median(a: F64) -> float:
    a = _finite(a)
    return float(np.median(a)) if a.size else math.nan


def _percentile(a: F64, q: float) -> float:
    a = _finite(a)
    return float(np.percentile(a, q)) if a.size else math.nan


@dataclass(frozen=True)
class Stats:
    """Table 2 for one solver. NaN where there is nothing to compute from."""

    n_runs: int
    n_ok: int
    n_failed: int
    failed_fraction: float
    elapsed_mean_s: float
    elapsed_std_s: float  # sample std (ddof=1); NaN for fewer than 2 timed runs
    elapsed_median_s: float
    median_iterations: float
    median_elapsed_per_iteration_s: float  # median over runs of elapsed / iterations
    median_horizontal_m: float
    p95_horizontal_m: float
    median_3d_m: float
    median_abs_error_m: tuple[float, float, float]  # x, y, z
    median_rotation_deg: float  # median norm of the rotation error; NaN for 3-DOF solvers
    n_outliers: int  # successful runs left out of the covariances (see OUTLIER_MADS)


def batch_stats(b: Batch) -> Stats:
    elapsed = _finite(b.elapsed_s)
    per_iter = b.elapsed_s / np.where(b.iterations > 0, b.iterations, np.nan)
    err_ok = b.error_cam_m[b.ok]
    rot_norm = np.linalg.norm(b.rotation_error_deg[b.ok], axis=1) if b.has_rotation else None
    return Stats(
        n_runs=b.n_runs,
        n_ok=b.n_ok,
        n_failed=b.n_runs - b.n_ok,
        failed_fraction=(b.n_runs - b.n_ok) / b.n_runs if b.n_runs else math.nan,
        elapsed_mean_s=float(elapsed.mean()) if elapsed.size else math.nan,
        elapsed_std_s=float(elapsed.std(ddof=1)) if elapsed.size > 1 else math.nan,
        elapsed_median_s=_median(elapsed),
        median_iterations=_median(b.iterations),
        median_elapsed_per_iteration_s=_median(per_iter),
        median_horizontal_m=_median(b.error_horizontal_m[b.ok]),
        p95_horizontal_m=_percentile(b.error_horizontal_m[b.ok], 95.0),
        median_3d_m=_median(b.error_3d_m[b.ok]),
        median_abs_error_m=(
            _median(np.abs(err_ok[:, 0])),
            _median(np.abs(err_ok[:, 1])),
            _median(np.abs(err_ok[:, 2])),
        ),
        median_rotation_deg=_median(rot_norm) if rot_norm is not None else math.nan,
        n_outliers=b.n_outliers,
    )


def fmt_number(v: float) -> str:
    """How numbers appear in summary.md: 4 significant digits, ``n/a`` for NaN."""
    return "n/a" if not math.isfinite(v) else f"{v:.4g}"


def fmt_fraction(failed: int, runs: int) -> str:
    return "n/a (0 runs)" if runs == 0 else f"{failed / runs:.3f} ({failed}/{runs})"


# --------------------------------------------------------------------------------------------
# Figures
# --------------------------------------------------------------------------------------------


def _figure(width: float, height: float) -> Figure:
    from matplotlib.backends.backend_agg import FigureCanvasAgg
    from matplotlib.figure import Figure

    fig = Figure(figsize=(width, height), dpi=DPI, layout="constrained")
    FigureCanvasAgg(fig)
    return fig


def _grid(fig: Figure, nrows: int, ncols: int) -> NDArray[Any]:
    axes: NDArray[Any] = np.atleast_2d(fig.subplots(nrows, ncols, squeeze=False))
    return axes


def _save(fig: Figure, path: Path) -> Path:
    """Write the PNG under a temporary name, then rename it into place."""
    tmp = path.with_name(f".{path.name}.{os.getpid()}.tmp")
    try:
        fig.savefig(tmp, format="png", dpi=DPI)
        os.replace(tmp, path)
    finally:
        tmp.unlink(missing_ok=True)
    return path


def _note(ax: Axes, text: str) -> None:
    ax.text(
        0.5,
        0.5,
        text,
        transform=ax.transAxes,
        ha="center",
        va="center",
        fontsize=11,
        color="0.35",
        bbox={"boxstyle": "round", "fc": "0.95", "ec": "0.7"},
    )


def _robust_limit(values: F64, q: float = 99.0) -> float:
    """The q-th percentile of |values|, never zero (1.0 with nothing to go on)."""
    a = np.abs(_finite(values))
    if not a.size:
        return 1.0
    lim = float(np.percentile(a, q))
    if lim <= 0.0:
        lim = float(a.max())
    return lim if lim > 0.0 else 1.0


def _shared_limits(limits: list[float]) -> list[float]:
    """One range for all solvers when their scales are alike, else each its own."""
    present = [v for v in limits if math.isfinite(v)]
    if present and max(present) <= SHARE_RANGE_FACTOR * min(present):
        return [max(present)] * len(limits)
    return limits


def draw_error_distributions(batches: list[Batch], path: Path) -> Path:
    """Fig. 8: per-axis error histograms, one row per solver, median / p95 of |error| marked."""
    fig = _figure(12.5, 3.1 * len(batches) + 0.6)
    axes = _grid(fig, len(batches), 3)
    for j, axis in enumerate(AXES):
        limits = _shared_limits([_robust_limit(b.error_cam_m[b.core, j]) for b in batches])
        for i, b in enumerate(batches):
            _error_histogram(axes[i, j], b.error_cam_m[b.ok, j], limits[i], b.label, axis)
    fig.suptitle(
        "Position error per camera axis (x right, y down, z boresight); bins span ±99th "
        "percentile of |error| (outliers aside)",
        fontsize=12,
    )
    return _save(fig, path)


def _error_histogram(ax: Axes, e: F64, lim: float, label: str, axis: str) -> None:
    ax.set_xlabel(f"{axis} error (m)")
    ax.set_ylabel("runs")
    e = _finite(e)
    if not e.size:
        ax.set_title(f"{label}: {AXIS_NAMES[axis]}", fontsize=10)
        _note(ax, NO_SUCCESS)
        return
    outside = int((np.abs(e) > lim).sum())
    ax.hist(e, bins=np.linspace(-lim, lim, 41).tolist(), color="tab:blue", alpha=0.75)
    med, p95 = float(np.median(np.abs(e))), float(np.percentile(np.abs(e), 95.0))
    for sign in (-1.0, 1.0):
        first = sign > 0
        ax.axvline(
            sign * med, color="tab:green", ls=":", lw=1.3, label=_legend("±median |e|", first)
        )
        ax.axvline(sign * p95, color="tab:red", ls="--", lw=1.1, label=_legend("±p95 |e|", first))
    ax.text(
        0.02,
        0.97,
        f"n = {e.size}\nmedian |e| = {med:.3g} m\np95 |e| = {p95:.3g} m\n"
        f"bias (median) = {np.median(e):+.3g} m",
        transform=ax.transAxes,
        va="top",
        fontsize=8,
        bbox={"boxstyle": "round", "fc": "white", "alpha": 0.8, "ec": "0.8"},
    )
    ax.set_xlim(-lim, lim)
    ax.legend(loc="upper right", fontsize=7)
    beyond = f"; {outside} of {e.size} beyond ±{lim:.3g} m" if outside else ""
    ax.set_title(f"{label}: {AXIS_NAMES[axis]}{beyond}", fontsize=10)


def _legend(label: str, show: bool) -> str:
    return label if show else "_nolegend_"


def _ellipse_axes(cov: F64) -> tuple[float, float, float]:
    """Semi-axes (1 sigma) and the angle (deg) of a 2 x 2 covariance's ellipse."""
    vals, vecs = np.linalg.eigh(cov)
    vals = np.clip(vals, 0.0, None)
    angle = math.degrees(math.atan2(vecs[1, 1], vecs[0, 1]))
    return math.sqrt(vals[1]), math.sqrt(vals[0]), angle


def draw_xz_coupling(batches: list[Batch], path: Path) -> Path:
    """Figs. 9-11: x vs z error with covariance ellipses; error vs prior offset below."""
    fig = _figure(4.6 * len(batches) + 0.5, 9.0)
    axes = _grid(fig, 2, len(batches))
    for i, b in enumerate(batches):
        _xz_scatter(axes[0, i], b)
        _error_vs_prior(axes[1, i], b)
    fig.suptitle(
        "Lateral (x) / boresight (z) error coupling,\nand what converges from how far off",
        fontsize=12,
    )
    return _save(fig, path)


def _xz_scatter(ax: Axes, b: Batch) -> None:
    ax.set_xlabel("x error, lateral (m)")
    ax.set_ylabel("z error, boresight (m)")
    title = f"{b.label}: x vs z error"
    ex, ez = b.error_cam_m[b.ok, 0], b.error_cam_m[b.ok, 2]
    if not ex.size:
        ax.set_title(title, fontsize=10)
        _note(ax, NO_SUCCESS)
        return
    ax.scatter(ex, ez, s=9, alpha=0.6, color="tab:blue", label=f"runs (n = {ex.size})")
    core = b.error_cam_m[b.core][:, [0, 2]]
    lim = max(_robust_limit(core[:, 0]), _robust_limit(core[:, 1]))
    if core.shape[0] >= 3:
        cov = np.cov(core, rowvar=False)
        _draw_ellipses(ax, core.mean(axis=0), cov, b.n_outliers)
        sx, sz = math.sqrt(cov[0, 0]), math.sqrt(cov[1, 1])
        lim = max(lim, 3 * sx, 3 * sz)
        rho = cov[0, 1] / (sx * sz) if sx > 0 and sz > 0 else math.nan
        title += f", ρ = {rho:+.2f}"
    lim *= 1.1
    outside = int(((np.abs(ex) > lim) | (np.abs(ez) > lim)).sum())
    if outside:
        title += f"\n({_plural(outside, 'run')} outside the view)"
    ax.axhline(0.0, color="0.6", lw=0.7)
    ax.axvline(0.0, color="0.6", lw=0.7)
    ax.set_xlim(-lim, lim)
    ax.set_ylim(-lim, lim)
    ax.set_aspect("equal")
    ax.grid(alpha=0.3)
    ax.legend(loc="upper right", fontsize=7)
    ax.set_title(title, fontsize=10)


def _draw_ellipses(ax: Axes, centre: F64, cov: F64, n_outliers: int) -> None:
    """The 1-sigma and 3-sigma ellipses of a 2 x 2 sample covariance."""
    from matplotlib.patches import Ellipse

    a, c, angle = _ellipse_axes(cov)
    left_out = f", {_plural(n_outliers, 'outlier')} left out" if n_outliers else ""
    for k, style, share in ((1, "-", "39%"), (3, "--", "98.9%")):
        ax.add_patch(
            Ellipse(
                (float(centre[0]), float(centre[1])),
                2 * k * a,
                2 * k * c,
                angle=angle,
                fill=False,
                ec="tab:red",
                ls=style,
                lw=1.4,
                label=f"{k}σ ({share} if Gaussian{left_out})",
            )
        )


def _plural(n: int, word: str) -> str:
    return f"{n} {word}" + ("" if n == 1 else "s")


def _error_vs_prior(ax: Axes, b: Batch) -> None:
    ax.set_xlabel("prior offset √(x² + z²) (m)")
    ax.set_ylabel("horizontal error (m)")
    ax.set_title(f"{b.label}: horizontal error vs prior offset", fontsize=10)
    offset = np.hypot(b.prior_offset_cam_m[:, 0], b.prior_offset_cam_m[:, 2])
    ok = b.ok & np.isfinite(offset) & np.isfinite(b.error_horizontal_m)
    bad = b.failed & np.isfinite(offset)
    if ok.any():
        err = b.error_horizontal_m[ok]
        floor = float(err[err > 0].min()) / 2 if (err > 0).any() else 1e-6
        ax.scatter(offset[ok], np.maximum(err, floor), s=9, alpha=0.6, label="converged runs")
        ax.set_yscale("log")
        _binned_median(ax, offset[ok], err)
    else:
        _note(ax, NO_SUCCESS)
        ax.set_yticks([])
    if bad.any():
        if not ok.any():  # the crosses sit in axes coordinates: give the x axis their range
            ax.set_xlim(0.0, float(offset[bad].max()) * 1.1 or 1.0)
        ax.scatter(
            offset[bad],
            np.full(int(bad.sum()), 0.96),
            transform=ax.get_xaxis_transform(),
            marker="x",
            color="red",
            s=30,
            label=f"failed ({int(bad.sum())}), drawn at the top",
        )
    if ok.any() or bad.any():
        ax.legend(loc="lower right", fontsize=7)
    ax.grid(alpha=0.3, which="both")


def _binned_median(ax: Axes, x: F64, y: F64, nbins: int = 8) -> None:
    if x.size < 2 * nbins or np.ptp(x) <= 0:
        return
    edges = np.unique(np.quantile(x, np.linspace(0, 1, nbins + 1)))
    idx = np.clip(np.searchsorted(edges, x, side="right") - 1, 0, edges.size - 2)
    centres, medians = [], []
    for k in range(edges.size - 1):
        sel = idx == k
        if sel.any():
            centres.append(float(np.median(x[sel])))
            medians.append(float(np.median(y[sel])))
    ax.plot(centres, medians, "-o", color="tab:orange", ms=4, lw=1.5, label="binned median")


def _component_names(b: Batch) -> list[str]:
    names = [f"{a} (m)" for a in AXES]
    return names + [f"rot {a} (deg)" for a in AXES] if b.has_rotation else names


def _error_matrix(b: Batch) -> F64:
    """(n_core, 3 or 6): position errors (m), then rotation errors (deg) for 6-DOF solvers."""
    cols = [b.error_cam_m[b.core]]
    if b.has_rotation:
        cols.append(b.rotation_error_deg[b.core])
    out: F64 = np.hstack(cols)
    return out


def draw_covariance(batches: list[Batch], path: Path) -> Path:
    """Figs. 12-13: covariance and correlation of the error components, one row per solver."""
    size = max(6 if b.has_rotation else 3 for b in batches)
    cell = 0.75 if size == 6 else 1.1
    fig = _figure(2 * size * cell + 4.0, (size * cell + 1.6) * len(batches) + 0.5)
    axes = _grid(fig, len(batches), 2)
    for i, b in enumerate(batches):
        _covariance_pair(fig, axes[i, 0], axes[i, 1], b)
    fig.suptitle("Sample covariance and correlation of the errors (camera frame)", fontsize=12)
    return _save(fig, path)


def _covariance_pair(fig: Figure, ax_cov: Axes, ax_cor: Axes, b: Batch) -> None:
    from matplotlib.colors import Normalize, SymLogNorm

    names = _component_names(b)
    units = "m², m·deg, deg²" if b.has_rotation else "m²"
    n = int(b.core.sum())
    left_out = f", {_plural(b.n_outliers, 'outlier')} left out" if b.n_outliers else ""
    ax_cov.set_title(f"{b.label}: covariance ({units}), n = {n}{left_out}", fontsize=10)
    ax_cor.set_title(f"{b.label}: correlation", fontsize=10)
    if n < 2:
        for ax in (ax_cov, ax_cor):
            _note(ax, NO_SUCCESS if n == 0 else "one successful run: no covariance")
            ax.set_xticks([])
            ax.set_yticks([])
        return
    cov = np.cov(_error_matrix(b), rowvar=False)
    sd = np.sqrt(np.diag(cov))
    with np.errstate(divide="ignore", invalid="ignore"):
        cor = cov / np.outer(sd, sd)
    vmax = float(np.abs(cov).max()) or 1.0
    cov_norm = SymLogNorm(linthresh=vmax * 1e-3, vmin=-vmax, vmax=vmax)
    _matrix_panel(fig, ax_cov, cov, names, cov_norm, ".2g", "covariance (symmetric log scale)")
    cor_norm = Normalize(vmin=-1.0, vmax=1.0)
    _matrix_panel(fig, ax_cor, cor, names, cor_norm, "+.2f", "correlation coefficient")


def _matrix_panel(
    fig: Figure, ax: Axes, mat: F64, names: list[str], norm: Any, spec: str, label: str
) -> None:
    """A heatmap with its values written in the cells (white on the dark ones)."""
    im = ax.imshow(mat, cmap="RdBu_r", norm=norm)
    fig.colorbar(im, ax=ax, label=label, shrink=0.85)
    fs = 7 if len(names) > 3 else 9
    for (r, c), v in np.ndenumerate(mat):
        finite = math.isfinite(v)
        dark = finite and abs(float(norm(v)) - 0.5) > 0.3
        text = f"{v:{spec}}" if finite else "n/a"
        ax.text(c, r, text, ha="center", va="center", fontsize=fs, color="w" if dark else "k")
    ax.set_xticks(range(len(names)), names, rotation=45, ha="right", fontsize=8)
    ax.set_yticks(range(len(names)), names, fontsize=8)


def draw_timing_failures(batches: list[Batch], path: Path) -> Path:
    """Elapsed time and iterations per run (box plots) and failed fraction, per solver."""
    fig = _figure(max(11.0, 1.6 * len(batches) * 3), 4.2)
    ax_t, ax_i, ax_f = _grid(fig, 1, 3)[0]
    _boxplot(ax_t, batches, [b.elapsed_s for b in batches], "elapsed per run (s)", log=True)
    ax_t.set_title("Elapsed time per run", fontsize=10)
    _boxplot(ax_i, batches, [b.iterations for b in batches], "iterations per run", log=False)
    ax_i.set_title("Iterations per run", fontsize=10)
    labels = [b.label for b in batches]
    fractions = [(b.n_runs - b.n_ok) / b.n_runs if b.n_runs else 0.0 for b in batches]
    bars = ax_f.bar(range(len(batches)), fractions, color="tab:red", alpha=0.7)
    for bar, b in zip(bars, batches, strict=True):
        ax_f.annotate(
            f"{b.n_runs - b.n_ok}/{b.n_runs}",
            (bar.get_x() + bar.get_width() / 2, bar.get_height()),
            ha="center",
            va="bottom",
            fontsize=8,
        )
    ax_f.set_xticks(range(len(batches)), labels)
    ax_f.set_ylim(0.0, max([*fractions, 0.05]) * 1.2)
    ax_f.set_ylabel("failed fraction of runs")
    ax_f.set_title("Failed runs", fontsize=10)
    fig.suptitle("Cost and failure rate per solver (Table 2)", fontsize=12)
    return _save(fig, path)


def _boxplot(ax: Axes, batches: list[Batch], data: list[F64], ylabel: str, *, log: bool) -> None:
    ax.set_ylabel(ylabel)
    values = [_finite(d) for d in data]
    if log:
        values = [v[v > 0] for v in values]
    pos = [i for i, v in enumerate(values) if v.size]
    if pos:
        ax.boxplot([values[i] for i in pos], positions=pos, widths=0.5)
        if log:
            ax.set_yscale("log")
        ax.grid(alpha=0.3, axis="y", which="both")
    else:
        _note(ax, "nothing recorded")
    ax.set_xticks(range(len(batches)), [b.label for b in batches])
    ax.set_xlim(-0.6, len(batches) - 0.4)


def draw_error_map(batches: list[Batch], path: Path) -> Path:
    """The run sites coloured by horizontal error (log scale), failed runs as red crosses."""
    from matplotlib.colors import LogNorm

    fig = _figure(4.8 * len(batches) + 1.2, 4.8)
    axes = _grid(fig, 1, len(batches))[0]
    all_err = np.concatenate([b.error_horizontal_m[b.ok] for b in batches])
    positive = all_err[np.isfinite(all_err) & (all_err > 0)]
    lo, hi, extend = _colour_range(positive)
    norm = LogNorm(vmin=lo, vmax=hi)
    mappable = None
    for ax, b in zip(axes, batches, strict=True):
        sc = _site_map(ax, b, norm)
        if mappable is None:
            mappable = sc
    if mappable is not None:
        fig.colorbar(
            mappable,
            ax=list(axes),
            label="horizontal error (m, log scale, 1st-99th percentile)",
            shrink=0.9,
            extend=extend,
        )
    fig.suptitle("Run sites coloured by horizontal error; failed runs as red crosses", fontsize=12)
    return _save(fig, path)


def _colour_range(positive: F64) -> tuple[float, float, str]:
    """A robust log colour range (1st..99th percentile) and the colorbar's ``extend``."""
    if not positive.size:
        return 0.1, 10.0, "neither"
    lo, hi = (float(v) for v in np.percentile(positive, [1.0, 99.0]))
    if hi <= lo:
        lo, hi = lo / 3.0, lo * 3.0
    below, above = bool(positive.min() < lo), bool(positive.max() > hi)
    extend = {(True, True): "both", (True, False): "min", (False, True): "max"}
    return lo, hi, extend.get((below, above), "neither")


def _site_map(ax: Axes, b: Batch, norm: Any) -> Any:
    ax.set_xlabel("longitude (deg)")
    ax.set_ylabel("latitude (deg)")
    ax.set_title(f"{b.label}: {b.n_ok} converged, {b.n_runs - b.n_ok} failed", fontsize=10)
    located = np.isfinite(b.lat_deg) & np.isfinite(b.lon_deg)
    ok = b.ok & located & np.isfinite(b.error_horizontal_m)
    bad = b.failed & located
    sc = None
    if ok.any():
        err = np.maximum(b.error_horizontal_m[ok], norm.vmin)
        sc = ax.scatter(
            b.lon_deg[ok], b.lat_deg[ok], c=err, norm=norm, cmap="viridis", s=16, ec="none"
        )
    if bad.any():
        ax.scatter(
            b.lon_deg[bad], b.lat_deg[bad], marker="x", color="red", s=36, label="failed run"
        )
        ax.legend(loc="upper right", fontsize=7)
    if not located.any():
        _note(ax, "no run sites recorded")
    elif not ok.any():
        _note(ax, NO_SUCCESS)
    if located.any():
        mean_lat = float(np.mean(b.lat_deg[located]))
        ax.set_aspect(1.0 / max(math.cos(math.radians(mean_lat)), 0.05), adjustable="datalim")
    ax.grid(alpha=0.3)
    return sc


# --------------------------------------------------------------------------------------------
# Markdown
# --------------------------------------------------------------------------------------------


@dataclass(frozen=True)
class FigureSpec:
    filename: str
    heading: str
    caption: str  # what to look for
    draw: Callable[[list[Batch], Path], Path]


FIGURES = (
    FigureSpec(
        "error_distributions.png",
        "Error distributions per camera axis (Fig. 8)",
        "Look for the widest axis (usually z, along the boresight, which a horizon constrains "
        "least) and for a median away from zero: a bias points at a systematic error (DEM, "
        "calibration, refraction), not noise.",
        draw_error_distributions,
    ),
    FigureSpec(
        "xz_coupling.png",
        "Lateral / boresight coupling and convergence (Figs. 9-11)",
        "Look for a tilted, elongated ellipse (x and z errors trade against each other) and, "
        "in the bottom row, the prior offset beyond which errors grow or runs fail: the "
        "convergence basin.",
        draw_xz_coupling,
    ),
    FigureSpec(
        "covariance.png",
        "Error covariance and correlation (Figs. 12-13)",
        "Look for large off-diagonal correlations: x with z, and for 6-DOF solvers lateral "
        "position with rotation about y (a pan looks like a sideways step against a distant "
        "horizon).",
        draw_covariance,
    ),
    FigureSpec(
        "timing_failures.png",
        "Cost and failures",
        "Look at cost and spread against the failed fraction: a solver that is cheap per run "
        "but fails often is not cheaper.",
        draw_timing_failures,
    ),
    FigureSpec(
        "error_map.png",
        "Error map",
        "Look for clusters of large errors or of failures in particular terrain (flat areas, "
        "few distant features) rather than scatter spread evenly over the region.",
        draw_error_map,
    ),
)


def _one_line(text: str, max_chars: int = REASON_MAX_CHARS) -> str:
    """Whitespace collapsed to single spaces, cut to max_chars (ending in an ellipsis)."""
    text = " ".join(text.split())
    return text if len(text) <= max_chars else text[: max_chars - 1].rstrip() + "…"


def _cell(value: Any) -> str:
    """A markdown table cell: one line, long text cut, pipes escaped."""
    if isinstance(value, float):
        text = f"{value:g}"
    elif isinstance(value, list | tuple | dict):
        text = json.dumps(value, separators=(", ", ": "), default=str)
    else:
        text = str(value)
    return _one_line(text).replace("|", "\\|")


def _table(header: list[str], rows: list[list[str]], *, numeric: bool = True) -> list[str]:
    """A markdown table; the first column left-aligned, the others right-aligned if numeric."""
    align = "---:" if numeric else "---"
    rule = "|---|" + "".join(f"{align}|" for _ in header[1:])
    return ["| " + " | ".join(header) + " |", rule] + ["| " + " | ".join(r) + " |" for r in rows]


def _config_section(batches: list[Batch]) -> list[str]:
    keys: list[str] = []
    for b in batches:
        keys += [k for k in b.config if k not in keys]
    if not keys:
        return ["## Configuration", "", "No configuration recorded.", ""]
    rows = [[_cell(k)] + [_cell(b.config.get(k, "")) for b in batches] for k in keys]
    header = ["key"] + [_cell(b.label) for b in batches]
    return ["## Configuration", "", *_table(header, rows, numeric=False), ""]


def _stats_section(batches: list[Batch]) -> list[str]:
    stats = [batch_stats(b) for b in batches]
    n = fmt_number
    rows: list[tuple[str, Callable[[Stats], str]]] = [
        ("runs", lambda s: str(s.n_runs)),
        ("successful runs", lambda s: str(s.n_ok)),
        ("failed fraction", lambda s: fmt_fraction(s.n_failed, s.n_runs)),
        ("elapsed per run, mean (s)", lambda s: n(s.elapsed_mean_s)),
        ("elapsed per run, std (s)", lambda s: n(s.elapsed_std_s)),
        ("elapsed per run, median (s)", lambda s: n(s.elapsed_median_s)),
        ("iterations, median", lambda s: n(s.median_iterations)),
        ("elapsed per iteration, median (s)", lambda s: n(s.median_elapsed_per_iteration_s)),
        ("horizontal error, median (m)", lambda s: n(s.median_horizontal_m)),
        ("horizontal error, p95 (m)", lambda s: n(s.p95_horizontal_m)),
        ("3-D error, median (m)", lambda s: n(s.median_3d_m)),
        ("\\|x\\| error, median (m)", lambda s: n(s.median_abs_error_m[0])),
        ("\\|y\\| error, median (m)", lambda s: n(s.median_abs_error_m[1])),
        ("\\|z\\| error, median (m)", lambda s: n(s.median_abs_error_m[2])),
        ("rotation error norm, median (deg)", lambda s: n(s.median_rotation_deg)),
        ("outliers left out of the covariances", lambda s: str(s.n_outliers)),
    ]
    header = ["statistic"] + [_cell(b.label) for b in batches]
    body = [[name] + [get(s) for s in stats] for name, get in rows]
    return [
        "## Results (Table 2)",
        "",
        "Error statistics use successful runs only; failed runs are counted in the failed "
        "fraction. Timing uses every run that reports it; elapsed per iteration is the median "
        "over runs of elapsed / iterations; std is the sample standard deviation. Outliers "
        f"(3-D error beyond the median + {OUTLIER_MADS:g} robust sigmas, from "
        f"{OUTLIER_MIN_RUNS} successful runs on) stay in this table and the histograms but are "
        "left out of the covariance ellipses and heatmaps.",
        "",
        *_table(header, body),
        "",
    ]


def failure_counts(b: Batch) -> Counter[str]:
    """Failure reasons (one line, cut to REASON_MAX_CHARS) with their counts."""
    return Counter(_one_line(r) for r in b.reasons)


def _failures_section(batches: list[Batch]) -> list[str]:
    counts = [failure_counts(b) for b in batches]
    total: Counter[str] = Counter()
    for c in counts:
        total.update(c)
    if not total:
        return ["## Failure reasons", "", "No failed runs.", ""]
    reasons = sorted(total, key=lambda r: (-total[r], r))
    rows = [[_cell(r)] + [str(c.get(r, 0)) for c in counts] for r in reasons]
    header = ["reason"] + [_cell(b.label) for b in batches]
    return ["## Failure reasons", "", *_table(header, rows), ""]


def _figures_section() -> list[str]:
    lines = ["## Figures", ""]
    for spec in FIGURES:
        lines += [f"### {spec.heading}", "", f"![{spec.heading}]({spec.filename})", ""]
        lines += [f"*{spec.caption}*", ""]
    return lines


def render_summary(batches: list[Batch]) -> str:
    """The text of summary.md (the figures it embeds are written by `write_report`)."""
    total = sum(b.n_runs for b in batches)
    solvers = ", ".join(b.label for b in batches)
    lines = [
        "# Batch report: monocular horizon navigation",
        "",
        f"Solvers: {solvers}. Runs: {total} in all. Camera frame: x right (lateral), y down, "
        "z along the boresight.",
        "",
        *_config_section(batches),
        *_stats_section(batches),
        *_failures_section(batches),
        *_figures_section(),
    ]
    return "\n".join(lines).rstrip() + "\n"


def _write_text(path: Path, text: str) -> Path:
    tmp = path.with_name(f".{path.name}.{os.getpid()}.tmp")
    try:
        tmp.write_text(text, encoding="utf-8")
        os.replace(tmp, path)
    finally:
        tmp.unlink(missing_ok=True)
    return path


def write_report(results: dict[str, Any] | list[dict[str, Any]], out_dir: Path) -> Path:
    """Write the figures and summary.md for one batch result or a list (one per solver).

    Creates ``out_dir`` if missing; every file is written under a temporary name and renamed
    into place. Returns the path of summary.md. Raises ValueError for malformed input (a result
    missing ``solver`` or ``runs``, runs that are not dicts, vectors that are not 3 numbers).
    """
    batches = load_batches(results)
    out = Path(out_dir)
    out.mkdir(parents=True, exist_ok=True)
    for spec in FIGURES:
        spec.draw(batches, out / spec.filename)
    return _write_text(out / SUMMARY_NAME, render_summary(batches))
