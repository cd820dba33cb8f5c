"""Statistics of a filter Monte Carlo: final errors, NEES / NIS against their chi-square
bounds, the fate of the fixes, and the per-epoch curves the report draws."""

from __future__ import annotations

import math
from typing import Any

import numpy as np
from numpy.typing import NDArray

from horizon_nav.core.ekf import chi2_mean_bounds

F64 = NDArray[np.float64]
STATE_DOF = 6
FIX_DOF = 3


def _pct(values: list[float] | F64, q: float) -> float | None:
    a = np.asarray(values, dtype=np.float64)
    a = a[np.isfinite(a)]
    return float(np.percentile(a, q)) if a.size else None


def epoch_arrays(runs: list[dict[str, Any]]) -> dict[str, F64]:
    """(runs, epochs, ...) arrays over the runs that have epochs: ``t_s`` (epochs,),
    ``error_enu_m`` and ``sigma_enu_m`` (R, K, 3), ``nees`` (R, K), ``nis`` (R, K; NaN
    where no fix was weighed), ``status`` (R, K) strings."""
    good = [r for r in runs if r.get("epochs")]
    if not good:
        return {}
    k = min(len(r["epochs"]) for r in good)

    def grab(key: str) -> F64:
        out = np.array([[np.nan if e[key] is None else e[key] for e in r["epochs"][:k]]
                        for r in good], dtype=np.float64)  # fmt: skip
        return out

    def grab3(key: str) -> F64:
        return np.array([[[np.nan if v is None else v for v in e[key]] for e in r["epochs"][:k]]
                         for r in good], dtype=np.float64)  # fmt: skip

    return {
        "t_s": np.array([e["t_s"] for e in good[0]["epochs"][:k]], dtype=np.float64),
        "error_enu_m": grab3("error_enu_m"),
        "sigma_enu_m": grab3("sigma_enu_m"),
        "nees": grab("nees"),
        "nis": grab("nis"),
        "status": np.array([[e["status"] for e in r["epochs"][:k]] for r in good]),
    }


def summarise(runs: list[dict[str, Any]]) -> dict[str, Any]:
    """The contract's statistics (see `horizon-nav filter-mc --help`)."""
    a = epoch_arrays(runs)
    failed_runs = sum(1 for r in runs if r.get("failed"))
    if not a:
        return {"runs_used": 0, "failed_runs": failed_runs,
                "final_error_horizontal_m": {"median": None, "p95": None},
                "final_error_3d_m": {"median": None, "p95": None},
                "nees_mean": None, "nees_bounds": None,
                "rejected_fixes_fraction": None}  # fmt: skip
    e = a["error_enu_m"]
    n_used = e.shape[0]
    final_h = np.hypot(e[:, -1, 0], e[:, -1, 1])
    final_3d = np.linalg.norm(e[:, -1, :], axis=1)
    nees_by_epoch = np.nanmean(a["nees"], axis=0)
    lo, hi = chi2_mean_bounds(STATE_DOF, n_used, 0.95)
    status = a["status"]
    weighed = np.isin(status, ("accepted", "rejected", "reset"))
    rejected = np.isin(status, ("rejected", "reset"))
    nis = a["nis"][weighed & np.isfinite(a["nis"])]
    nis_lo, nis_hi = chi2_mean_bounds(FIX_DOF, max(int(nis.size), 1), 0.95)
    inside = (nees_by_epoch >= lo) & (nees_by_epoch <= hi)
    # Monte Carlo spread against the filter's own sigma, per ENU axis, at the last epoch.
    mc_rms = np.sqrt(np.nanmean(e[:, -1, :] ** 2, axis=0))
    filt = np.sqrt(np.nanmean(a["sigma_enu_m"][:, -1, :] ** 2, axis=0))
    return {
        "runs_used": n_used,
        "failed_runs": failed_runs,
        "final_error_horizontal_m": {"median": _pct(final_h, 50), "p95": _pct(final_h, 95)},
        "final_error_3d_m": {"median": _pct(final_3d, 50), "p95": _pct(final_3d, 95)},
        "nees_mean": float(np.nanmean(nees_by_epoch)),
        "nees_bounds": [lo, hi],
        "nees_median": _pct(a["nees"].ravel(), 50),
        "nees_final_mean": float(nees_by_epoch[-1]),
        "nees_epochs_inside_fraction": float(np.mean(inside)),
        "nees_by_epoch": [round(float(v), 4) for v in nees_by_epoch],
        "nis_mean": float(np.mean(nis)) if nis.size else None,
        "nis_bounds": [nis_lo, nis_hi],
        "fixes_attempted": int(status.size),
        "rejected_fixes_fraction": float(rejected.sum() / max(int(weighed.sum()), 1)),
        "failed_fixes_fraction": float(np.mean(status == "failed")),
        "resets": int(np.sum(status == "reset")),
        "held_fixes_fraction": float(np.mean(status == "held")),
        "fix_mi": fix_misleading(runs),
        "final_rms_error_enu_m": [float(v) for v in mc_rms],
        "final_filter_sigma_enu_m": [float(v) for v in filt],
        "n_epochs": int(e.shape[1]),
    }


def fix_misleading(runs: list[dict[str, Any]]) -> int:
    """Fixes with status ``ok`` whose horizontal error exceeds their HPL (misleading
    information), over every epoch of every run."""
    return sum(1 for r in runs for e in r.get("epochs", [])
               if e.get("integrity") == "ok" and e.get("hpl_m") is not None
               and e.get("fix_error_horizontal_m") is not None
               and e["fix_error_horizontal_m"] > e["hpl_m"])  # fmt: skip


def result_json(config: dict[str, Any], runs: list[dict[str, Any]], version: str) -> dict[str, Any]:
    """The whole OUT file: the contract's keys first, then the details."""
    s = summarise(runs)
    return {
        "scenario": config["scenario"],
        "runs": len(runs),
        "fixes": config["fixes"],
        "final_error_horizontal_m": s["final_error_horizontal_m"],
        "final_error_3d_m": s["final_error_3d_m"],
        "nees_mean": s["nees_mean"],
        "nees_bounds": s["nees_bounds"],
        "rejected_fixes_fraction": s["rejected_fixes_fraction"],
        "summary": s,
        "config": config,
        "software_version": version,
        "run_records": runs,
    }


def summary_text(result: dict[str, Any]) -> str:
    s = result["summary"]

    def m(v: float | None) -> str:
        return "n/a" if v is None or not math.isfinite(v) else f"{v:.3g} m"

    lo, hi = s["nees_bounds"] or (math.nan, math.nan)
    return "\n".join([
        f"scenario          {result['scenario']} ({result['fixes']} fixes), {result['runs']} runs"
        + (f", {s['failed_runs']} without a site" if s["failed_runs"] else ""),
        f"final horizontal  median {m(s['final_error_horizontal_m']['median'])}, "
        f"p95 {m(s['final_error_horizontal_m']['p95'])}",
        f"final 3-D         median {m(s['final_error_3d_m']['median'])}, "
        f"p95 {m(s['final_error_3d_m']['p95'])}",
        f"NEES (6 dof)      mean {s['nees_mean']:.2f} (95 % bounds {lo:.2f}-{hi:.2f}; "
        f"{100 * s['nees_epochs_inside_fraction']:.0f} % of epochs inside)",
        f"fixes             {100 * s['rejected_fixes_fraction']:.1f} % rejected by the gate, "
        f"{100 * s['failed_fixes_fraction']:.1f} % failed, {s['resets']} resets, "
        f"{100 * s.get('held_fixes_fraction', 0.0):.1f} % held (ambiguous), "
        f"{s.get('fix_mi', 0)} ok fixes beyond their HPL",
    ])  # fmt: skip
