"""Figures and summary of an integrity benchmark result (`horizon-nav integrity --report`).

* ``stanford.png``: the Stanford diagram. Each usable fix is a point at (horizontal error,
  HPL), log-log. Below the diagonal the error exceeds the HPL: misleading information (MI),
  shaded red and counted; above ``alert_limit_m`` the HPL is too large for the operation
  (unavailable at that alert limit), shaded grey; runs without a usable fix (fault,
  unavailable) have no point and are counted in the legend. The guided second presses (a
  run's ``retry``) are hollow points, their MIs counted too.
* ``availability.png``: the fraction of runs whose fix is usable and whose HPL is within the
  alert limit, against the alert limit, for the first press and after the guided retry; the
  runs' statuses as a bar.
* ``ablation.png`` (when the result holds ``ablation``): median error, mean NEES (with its
  chi-square bounds) and MI count per stage, the error sources switched on one by one.
"""

from __future__ import annotations

import math
from pathlib import Path
from typing import Any

import matplotlib

matplotlib.use("Agg")
import matplotlib.pyplot as plt
import numpy as np

from horizon_nav.batch.integrity import attitude_label
from horizon_nav.batch.plots import _save

ALERT_LIMIT_M = 100.0
USABLE = ("ok", "ambiguous")
STATUS_COLOURS = {
    "ok": "tab:blue",
    "ambiguous": "tab:orange",
    "fault": "tab:red",
    "unavailable": "0.5",
}


def _points(runs: list[dict[str, Any]]) -> tuple[np.ndarray, np.ndarray, list[str]]:
    use = [r for r in runs if r["status"] in USABLE and r["hpl_m"] is not None]
    err = np.array([max(r["horizontal_error_m"], 1e-3) for r in use])
    hpl = np.array([max(r["hpl_m"], 1e-3) for r in use])
    return err, hpl, [r["status"] for r in use]


def plot_stanford(result: dict[str, Any], path: Path, alert_limit_m: float = ALERT_LIMIT_M) -> Path:
    """The Stanford diagram (module docstring)."""
    runs, s = result["runs"], result["summary"]
    err, hpl, status = _points(runs)
    err2, hpl2, _st2 = _points([r["retry"] for r in runs if r.get("retry")])
    fig, ax = plt.subplots(figsize=(7.5, 6.5))
    allv = np.concatenate([err, hpl, err2, hpl2, [alert_limit_m]])
    lo = 10 ** math.floor(math.log10(max(float(allv.min()), 1e-3)))
    hi = 10 ** math.ceil(math.log10(float(allv.max()) * 1.01))
    ax.fill_between([lo, hi], [lo, lo], [lo, hi], color="tab:red", alpha=0.12, lw=0)
    ax.fill_between([lo, hi], [alert_limit_m] * 2, [hi, hi], color="0.6", alpha=0.2, lw=0)
    ax.plot([lo, hi], [lo, hi], color="k", lw=0.8)
    ax.axhline(alert_limit_m, color="0.4", lw=0.8, ls="--")
    for st in USABLE:
        m = np.array([x == st for x in status], dtype=bool)
        if m.any():
            ax.scatter(
                err[m],
                hpl[m],
                s=10,
                alpha=0.7,
                color=STATUS_COLOURS[st],
                label=f"{st}: {int(m.sum())}",
            )
    if err2.size:
        ax.scatter(err2, hpl2, s=16, facecolors="none", edgecolors="tab:purple", alpha=0.8,
                   label=f"second press (guided): {err2.size} usable")  # fmt: skip
    mi = int(np.count_nonzero(err > hpl)) + int(np.count_nonzero(err2 > hpl2))
    n = len(runs)
    no_fix = n - len(err)
    ax.text(
        0.97,
        0.04,
        f"MI (error > HPL): {mi} of {n + err2.size} fixes",
        transform=ax.transAxes,
        ha="right",
        color="tab:red",
        fontsize=10,
    )
    ax.text(
        0.03,
        0.96,
        f"HPL > {alert_limit_m:g} m: unavailable at this alert limit "
        f"({int(np.count_nonzero(hpl > alert_limit_m))})",
        transform=ax.transAxes,
        va="top",
        fontsize=9,
        color="0.3",
    )
    ax.plot(
        [],
        [],
        " ",
        label=f"no usable fix: {no_fix} (fault {_count(runs, 'fault')}, "
        f"unavailable {_count(runs, 'unavailable')})",
    )
    ax.set_xscale("log")
    ax.set_yscale("log")
    ax.set_xlim(lo, hi)
    ax.set_ylim(lo, hi)
    ax.set_xlabel("horizontal error (m)")
    ax.set_ylabel("horizontal protection level (m)")
    src = ", ".join(s.get("integrity_sources") or [])
    ax.set_title(
        f"Stanford diagram: {_title(result, wrap=True)}\nHPL from {src or 'n/a'}", fontsize=9
    )
    ax.legend(loc="upper left", bbox_to_anchor=(0.0, 0.9), fontsize=8)
    ax.grid(alpha=0.3, which="both")
    return _save(fig, path)


def _count(runs: list[dict[str, Any]], status: str) -> int:
    return sum(r["status"] == status for r in runs)


def _title(result: dict[str, Any], *, wrap: bool = False) -> str:
    c = result["config"]
    sep = "\n" if wrap else ", "
    return (
        f"{Path(c['dem']).name}{sep}{c['stage']}, {c['body']}, {attitude_label(c)}, "
        f"{result['summary']['runs']} runs"
    )


def plot_availability(result: dict[str, Any], path: Path) -> Path:
    """Availability against the alert limit, and the statuses (module docstring)."""
    runs = result["runs"]
    n = max(len(runs), 1)
    _err, hpl, _st = _points(runs)
    fig, (ax1, ax2) = plt.subplots(1, 2, figsize=(11, 4.2), gridspec_kw={"width_ratios": [3, 1]})
    limits = np.logspace(-1, 4, 200)
    avail = [(np.count_nonzero(hpl <= a)) / n for a in limits]
    ax1.semilogx(limits, 100 * np.asarray(avail), color="tab:blue", label="first press")
    if any(r.get("retry") for r in runs):  # each run's last press: its guided retry if any
        _e, hpl_final, _s = _points([r.get("retry") or r for r in runs])
        final = [(np.count_nonzero(hpl_final <= a)) / n for a in limits]
        ax1.semilogx(limits, 100 * np.asarray(final), color="tab:purple",
                     label="after one guided retry")  # fmt: skip
    ax1.axhline(
        100 * result["summary"]["availability"],
        color="0.4",
        ls="--",
        lw=0.8,
        label=f"usable fix: {100 * result['summary']['availability']:.1f} %",
    )
    ax1.set_xlabel("alert limit (m)")
    ax1.set_ylabel("available (%): usable fix and HPL <= alert limit")
    ax1.set_ylim(0, 102)
    ax1.grid(alpha=0.3, which="both")
    ax1.legend(loc="upper left", fontsize=8)
    ax1.set_title(_title(result), fontsize=9)
    bottom = 0.0
    for st, colour in STATUS_COLOURS.items():
        v = 100 * _count(runs, st) / n
        ax2.bar([0], [v], bottom=[bottom], color=colour, label=f"{st} {v:.1f} %")
        bottom += v
    ax2.set_xticks([])
    ax2.set_ylabel("runs (%)")
    ax2.legend(fontsize=8, loc="lower center")
    return _save(fig, path)


def plot_ablation(result: dict[str, Any], path: Path) -> Path:
    """Median error, mean NEES and MI count per ablation stage."""
    stages = result["ablation"]
    names = [st["stage"] for st in stages]
    x = np.arange(len(names))
    s = [st["summary"] for st in stages]

    def vals(key: str) -> np.ndarray:
        return np.array([np.nan if v[key] is None else v[key] for v in s], dtype=float)

    fig, axes = plt.subplots(1, 3, figsize=(13, 4.2))
    axes[0].bar(x, vals("median_horizontal_m"), color="tab:blue")
    axes[0].set_yscale("log")
    axes[0].set_ylabel("median horizontal error (m)")
    axes[1].bar(x, vals("nees2_mean"), color="tab:purple")
    bounds = [v["nees2_bounds"] for v in s if v["nees2_bounds"][0] is not None]
    if bounds:
        axes[1].axhspan(
            bounds[0][0],
            bounds[0][1],
            color="tab:green",
            alpha=0.2,
            label="chi-square 95 % bounds (2 dof)",
        )
        axes[1].legend(fontsize=8)
    axes[1].set_yscale("log")
    axes[1].set_ylabel("mean horizontal NEES")
    axes[2].bar(x, [v["mi_count"] for v in s], color="tab:red")
    axes[2].set_ylabel(f"MI count (of {s[0]['runs']} runs)")
    for ax in axes:
        ax.set_xticks(x)
        ax.set_xticklabels(names, rotation=20, ha="right", fontsize=8)
        ax.grid(alpha=0.3, axis="y")
    fig.suptitle(f"Error sources switched on one after another: {_title(result)}", fontsize=9)
    return _save(fig, path)


def summary_markdown(result: dict[str, Any]) -> str:
    """summary.md: the contract summary, the ablation table, the figures."""
    s, c = result["summary"], result["config"]
    lines = [f"# Integrity benchmark: {_title(result)}", "", "| figure | value |", "|---|---|"]
    for k in (
        "availability",
        "mi_count",
        "ambiguous_fraction",
        "fault_fraction",
        "unavailable_fraction",
        "median_horizontal_m",
        "p95_horizontal_m",
        "median_hpl_m",
        "nees2_mean",
        "nees2_bounds",
        "median_elapsed_s",
    ):
        lines.append(f"| {k} | {_fmt(s.get(k))} |")
    lines += [
        "",
        f"commit {c.get('commit', '?')}; truth: "
        f"{(c.get('truth_terrain') or {}).get('truth', 'n/a')}",
        "",
    ]
    lines += _faults_and_retry_lines(s)
    if result.get("ablation"):
        lines += [
            "## Ablation",
            "",
            "| stage | runs | median error | NEES mean | MI | availability |",
            "|---|---|---|---|---|---|",
        ]
        for st in result["ablation"]:
            v = st["summary"]
            lines.append(
                f"| {st['stage']} | {v['runs']} | {_fmt(v['median_horizontal_m'])} m | "
                f"{_fmt(v['nees2_mean'])} | {v['mi_count']} | "
                f"{_fmt(v['availability'])} |"
            )
        lines += ["", "![ablation](ablation.png)", ""]
    lines += ["![Stanford diagram](stanford.png)", "", "![availability](availability.png)", ""]
    return "\n".join(lines)


def _faults_and_retry_lines(s: dict[str, Any]) -> list[str]:
    """The faults by kind (with how far off the refused fixes were) and the figures after the
    guided second press, as markdown tables (none when the summary has neither)."""
    lines: list[str] = []
    if s.get("faults"):
        lines += ["## Faults", "", "| kind | runs | refused fix off, median | p90 |",
                  "|---|---|---|---|"]  # fmt: skip
        for kind, f in s["faults"].items():
            lines.append(f"| {kind} | {f['count']} | {_fmt(f['withheld_median_m'])} m | "
                         f"{_fmt(f['withheld_p90_m'])} m |")  # fmt: skip
        lines.append("")
    split = s.get("by_true_skyline") or {}
    if split:
        lines += ["## By where the true skyline lay", "",
                  "Near: nearer than the device's near-horizon rule for the map (ground the map "
                  "does not hold forms the skyline); far: the rest.", "",
                  "| true skyline | runs | availability | MI | median horizontal | p95 |",
                  "|---|---|---|---|---|---|"]  # fmt: skip
        for name, f in split.items():
            lines.append(f"| {name} | {f['runs']} | {_fmt(f['availability'])} | "
                         f"{f['mi_count']} | {_fmt(f['median_horizontal_m'])} m | "
                         f"{_fmt(f['p95_horizontal_m'])} m |")  # fmt: skip
        lines.append("")
    a = s.get("after_retry") or {}
    if a.get("retried"):
        lines += [f"## After one guided retry ({a['retried']} runs pressed again)", "",
                  "| figure | value |", "|---|---|"]  # fmt: skip
        lines += [f"| {k} | {_fmt(v)} |" for k, v in a.items() if k != "retried"]
        lines.append("")
    return lines


def _fmt(v: Any) -> str:
    if v is None:
        return "n/a"
    if isinstance(v, list):
        return "-".join(_fmt(x) for x in v)
    if isinstance(v, float):
        return f"{v:.3g}"
    return str(v)


def write_report(result: dict[str, Any], out_dir: Path) -> Path:
    """The figures and summary.md into ``out_dir``; returns summary.md's path."""
    out = Path(out_dir)
    out.mkdir(parents=True, exist_ok=True)
    plot_stanford(result, out / "stanford.png")
    plot_availability(result, out / "availability.png")
    if result.get("ablation"):
        plot_ablation(result, out / "ablation.png")
    path = out / "summary.md"
    path.write_text(summary_markdown(result) + "\n")
    return path
