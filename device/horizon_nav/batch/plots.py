"""Plots people look at: horizon profiles (more to come: batch statistics, maps)."""

from __future__ import annotations

from pathlib import Path

import matplotlib

matplotlib.use("Agg")
import matplotlib.pyplot as plt  # noqa: E402
import numpy as np  # noqa: E402
from matplotlib.colors import LogNorm  # noqa: E402


def plot_horizon_profile(
    *,
    azimuth_deg: np.ndarray,
    elevation_deg: np.ndarray,
    range_m: np.ndarray,
    ok: np.ndarray,
    title: str,
    path: Path,
) -> Path:
    """Elevation against azimuth, coloured by the range to the horizon; range below."""
    az = np.degrees(np.unwrap(np.radians(azimuth_deg)))
    if np.ptp(az) >= 359.0:  # all around: show 0..360 in order
        order = np.argsort(np.mod(az, 360.0))
        az = np.mod(az, 360.0)[order]
        elevation_deg, range_m, ok = elevation_deg[order], range_m[order], ok[order]
    fig, (ax1, ax2) = plt.subplots(
        2, 1, figsize=(10, 6), sharex=True, gridspec_kw={"height_ratios": [3, 1.3]}
    )
    rng_km = np.where(ok, range_m, np.nan) / 1e3
    el = np.where(ok, elevation_deg, np.nan)
    ax1.fill_between(az, np.nanmin(el) - 0.5 if ok.any() else -1, el, color="0.85", step=None)
    ax1.plot(az, el, color="0.3", lw=0.8)
    finite = np.isfinite(rng_km) & (rng_km > 0)
    if finite.any():
        sc = ax1.scatter(
            az[finite], el[finite], c=rng_km[finite], s=6, cmap="viridis",
            norm=LogNorm(vmin=max(rng_km[finite].min(), 0.05), vmax=rng_km[finite].max()),
        )
        fig.colorbar(sc, ax=ax1, label="range to horizon (km)", pad=0.01)
        ax2.semilogy(az[finite], rng_km[finite], ".", ms=2, color="tab:blue")
    ax1.axhline(0.0, color="tab:red", lw=0.6, ls="--", label="local horizontal")
    ax1.set_ylabel("horizon elevation (deg)")
    ax1.set_title(title, fontsize=10)
    ax1.legend(loc="upper right", fontsize=8)
    ax1.grid(alpha=0.3)
    ax2.set_ylabel("range (km)")
    ax2.set_xlabel("azimuth (deg, clockwise from north)")
    ax2.grid(alpha=0.3, which="both")
    fig.tight_layout()
    path = Path(path)
    path.parent.mkdir(parents=True, exist_ok=True)
    fig.savefig(path, dpi=120)
    plt.close(fig)
    return path
