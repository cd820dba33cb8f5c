"""Figures of a filter Monte Carlo, like the paper's Figs. 15-16, and a summary page.

- ``residuals.png``: post-update position error per axis (east, north, up) of every run
  (thin lines, up to 300 drawn) with the filter's own 1-3 sigma (RMS over the runs) and the
  Monte Carlo 3-sigma (3 x the RMS error over the runs, and 3 x the robust spread that leaves
  out the few runs locked onto a wrong valley). The axes are local east/north/up
  rather than the paper's camera frame: the camera turns in the rotation scenario.
- ``nees.png``: mean NEES per epoch against its 95 % chi-square bounds; mean NIS likewise.
- ``errors.png``: median and 95th percentile of the horizontal error over time, and the
  fixes' fate per epoch (accepted / rejected / failed).
"""

from __future__ import annotations

from pathlib import Path
from typing import Any

import matplotlib

matplotlib.use("Agg")
import matplotlib.pyplot as plt
import numpy as np

from horizon_nav.core.ekf import chi2_mean_bounds
from horizon_nav.filter_mc.summary import epoch_arrays, summary_text

MAX_LINES = 300


def _save(fig: Any, path: Path) -> Path:
    fig.tight_layout()
    fig.savefig(path, dpi=110)
    plt.close(fig)
    return path


def draw_residuals(a: dict[str, Any], title: str, path: Path) -> Path:
    t, e, s = a["t_s"], a["error_enu_m"], a["sigma_enu_m"]
    fig, axes = plt.subplots(3, 1, figsize=(9, 8), sharex=True)
    sig = np.sqrt(np.nanmean(s**2, axis=0))  # (K, 3)
    mc = np.sqrt(np.nanmean(e**2, axis=0))
    # The same spread without the few runs that lock onto a wrong valley (their errors of
    # tens of metres dominate an RMS): 1.4826 x the median absolute error.
    robust = 1.4826 * np.nanmedian(np.abs(e), axis=0)
    for k, (ax, name) in enumerate(zip(axes, ("east", "north", "up"), strict=True)):
        for run in e[:MAX_LINES, :, k]:
            ax.plot(t, run, color="tab:blue", lw=0.4, alpha=0.25)
        for m, style in ((1, ":"), (2, "--"), (3, "-")):
            ax.plot(t, m * sig[:, k], "k" + style, lw=1.0, label=f"filter {m}σ" if k == 0 else None)
            ax.plot(t, -m * sig[:, k], "k" + style, lw=1.0)
        ax.plot(
            t, 3 * mc[:, k], color="tab:red", lw=1.2, label="Monte Carlo 3σ" if k == 0 else None
        )
        ax.plot(t, -3 * mc[:, k], color="tab:red", lw=1.2)
        ax.plot(t, 3 * robust[:, k], color="tab:red", lw=1.0, ls="--",
                label="Monte Carlo 3σ (robust)" if k == 0 else None)  # fmt: skip
        ax.plot(t, -3 * robust[:, k], color="tab:red", lw=1.0, ls="--")
        lim = float(np.nanmax(4 * sig[1:, k])) if t.size > 1 else float(4 * sig[0, k])
        ax.set_ylim(-lim, lim)
        ax.set_ylabel(f"{name} error (m)")
        ax.grid(alpha=0.3)
    axes[0].set_title(title)
    axes[0].legend(loc="upper right", fontsize=8, ncol=2)
    axes[-1].set_xlabel("time (s)")
    return _save(fig, path)


def draw_nees(a: dict[str, Any], title: str, path: Path) -> Path:
    t = a["t_s"]
    n = a["nees"].shape[0]
    lo, hi = chi2_mean_bounds(6, n, 0.95)
    fig, (ax1, ax2) = plt.subplots(2, 1, figsize=(9, 6), sharex=True)
    ax1.plot(t, np.nanmean(a["nees"], axis=0), "o-", ms=3, label="mean NEES (6 dof)")
    ax1.plot(t, np.nanmedian(a["nees"], axis=0), "s--", ms=3, color="tab:gray",
             label="median NEES (chi2(6) median: 5.35)")  # fmt: skip
    ax1.axhspan(lo, hi, color="tab:green", alpha=0.2, label=f"95 % bounds, {n} runs")
    ax1.axhline(6.0, color="k", lw=0.8)
    ax1.set_yscale("log")
    ax1.set_ylabel("NEES")
    ax1.set_title(title)
    ax1.legend(fontsize=8)
    nis = a["nis"]
    counts = np.sum(np.isfinite(nis), axis=0)
    mean_nis = np.where(counts > 0, np.nansum(nis, axis=0) / np.maximum(counts, 1), np.nan)
    ax2.plot(t, mean_nis, "o-", ms=3, color="tab:purple", label="mean NIS (3 dof)")
    nlo, nhi = chi2_mean_bounds(3, max(int(np.median(counts)), 1), 0.95)
    ax2.axhspan(nlo, nhi, color="tab:green", alpha=0.2, label="95 % bounds")
    ax2.set_yscale("log")
    ax2.set_ylabel("NIS")
    ax2.set_xlabel("time (s)")
    ax2.legend(fontsize=8)
    for ax in (ax1, ax2):
        ax.grid(alpha=0.3, which="both")
    return _save(fig, path)


def draw_errors(a: dict[str, Any], title: str, path: Path) -> Path:
    t, e = a["t_s"], a["error_enu_m"]
    h = np.hypot(e[..., 0], e[..., 1])
    fig, (ax1, ax2) = plt.subplots(2, 1, figsize=(9, 6), sharex=True,
                                   gridspec_kw={"height_ratios": [3, 1.4]})  # fmt: skip
    ax1.plot(t, np.nanmedian(h, axis=0), "o-", ms=3, label="median")
    ax1.plot(t, np.nanpercentile(h, 95, axis=0), "s-", ms=3, label="95th percentile")
    ax1.set_yscale("log")
    ax1.set_ylabel("horizontal error (m)")
    ax1.set_title(title)
    ax1.grid(alpha=0.3, which="both")
    ax1.legend(fontsize=8)
    st = a["status"]
    bottom = np.zeros(t.size)
    width = 0.8 * (t[1] - t[0]) if t.size > 1 else 1.0
    for name, colour in (("accepted", "tab:green"), ("rejected", "tab:orange"),
                         ("reset", "tab:red"), ("failed", "tab:gray")):  # fmt: skip
        frac = np.mean(st == name, axis=0)
        ax2.bar(t, frac, width, bottom=bottom, color=colour, label=name)
        bottom += frac
    ax2.set_ylim(0, 1)
    ax2.set_ylabel("fixes")
    ax2.set_xlabel("time (s)")
    ax2.legend(fontsize=7, ncol=4, loc="lower right")
    return _save(fig, path)


def write_report(result: dict[str, Any], out_dir: Path) -> list[Path]:
    """The figures and ``summary.md`` in ``out_dir`` (created)."""
    out_dir.mkdir(parents=True, exist_ok=True)
    a = epoch_arrays(result["run_records"])
    paths: list[Path] = []
    if a:
        what = f"{result['scenario']}, {result['fixes']} fixes, {a['nees'].shape[0]} runs"
        paths.append(draw_residuals(a, f"Post-update position error ({what})",
                                    out_dir / "residuals.png"))  # fmt: skip
        paths.append(draw_nees(a, f"Filter consistency ({what})", out_dir / "nees.png"))
        paths.append(draw_errors(a, f"Error over time ({what})", out_dir / "errors.png"))
    c = result["config"]
    lines = [
        f"# Filter Monte Carlo: {result['scenario']}",
        "",
        "```",
        summary_text(result),
        "```",
        "",
        f"DEM `{Path(c['dem']).name}`, region {c['region']}, seed {c['seed']}; an image every "
        f"{c['interval_s']:g} s for {c['duration_s']:g} s; initial sigma {c['prior_sigma_m']:g} m "
        f"horizontal; process noise {c['accel_noise_horizontal']:g} / "
        f"{c['accel_noise_vertical']:g} m/s^1.5; gate {c['gate_probability']:g}.",
        "",
    ]
    lines += [f"![{p.stem}]({p.name})" for p in paths]
    summary = out_dir / "summary.md"
    summary.write_text("\n".join(lines) + "\n")
    return [*paths, summary]
