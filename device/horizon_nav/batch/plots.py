"""Plots people look at: horizon profiles (more to come: batch statistics, maps)."""

from __future__ import annotations

from pathlib import Path

import matplotlib

matplotlib.use("Agg")
import matplotlib.pyplot as plt
import numpy as np
from matplotlib.colors import LogNorm


def _save(fig: plt.Figure, path: Path, *, dpi: int = 110) -> Path:
    fig.tight_layout()
    path = Path(path)
    path.parent.mkdir(parents=True, exist_ok=True)
    fig.savefig(path, dpi=dpi)
    plt.close(fig)
    return path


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
            az[finite],
            el[finite],
            c=rng_km[finite],
            s=6,
            cmap="viridis",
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
    return _save(fig, path, dpi=120)


def _hillshade(
    z: np.ndarray, *, azimuth_deg: float = 315.0, altitude_deg: float = 35.0, pixel_m: float = 1.0
) -> np.ndarray:
    zz = np.where(np.isfinite(z), z, np.nanmean(z))
    gy, gx = np.gradient(zz, pixel_m)
    slope = np.arctan(np.hypot(gx, gy))
    aspect = np.arctan2(-gx, gy)
    az, alt = np.radians(azimuth_deg), np.radians(altitude_deg)
    shade = np.sin(alt) * np.cos(slope) + np.cos(alt) * np.sin(slope) * np.cos(az - aspect)
    out: np.ndarray = np.clip(shade, 0, 1)
    return out


def plot_horizon_map(*, terrain_layer, observer, profile, path: Path) -> Path:  # type: ignore[no-untyped-def]
    """Hillshade of the DEM window with the observer and its horizon points on it."""
    layer = terrain_layer
    z = layer.heights_m
    col, row = layer.mapping.to_pixel(profile.lat_rad, profile.lon_rad)
    oc, orow = layer.mapping.to_pixel(np.array([observer.lat_rad]), np.array([observer.lon_rad]))
    fig, ax = plt.subplots(figsize=(8, 8))
    ax.imshow(_hillshade(z, pixel_m=layer.pixel_size_m), cmap="gray", origin="upper")
    im = ax.imshow(z, cmap="terrain", alpha=0.35, origin="upper")
    fig.colorbar(im, ax=ax, label="height (m)", shrink=0.8)
    ok = profile.ok & np.isfinite(col)
    ax.scatter(col[ok], row[ok], s=4, c="tab:red", label="horizon points")
    ax.plot(oc, orow, marker="*", ms=14, color="yellow", mec="k", label="observer")
    ax.set_title(f"{layer.name}: horizon points around the site", fontsize=10)
    ax.set_xlabel("DEM column")
    ax.set_ylabel("DEM row")
    ax.legend(loc="lower right")
    return _save(fig, path)


def plot_camera_views(views, *, camera, path: Path) -> Path:  # type: ignore[no-untyped-def]
    """The predicted horizon in the image plane for each (heading, CameraHorizon)."""
    fig, axes = plt.subplots(1, len(views), figsize=(4 * len(views), 4.3))
    for ax, (heading, view) in zip(np.atleast_1d(axes), views, strict=True):
        uv = view.image_px
        ax.add_patch(
            plt.Rectangle((-0.5, -0.5), camera.width_px, camera.height_px, fill=False, ec="k", lw=1)
        )
        ax.plot(uv[:, 0], uv[:, 1], "-", color="tab:blue", lw=0.8, label="widened FOV (1.25)")
        ax.plot(
            uv[view.in_image, 0], uv[view.in_image, 1], ".", ms=2, color="tab:red", label="in image"
        )
        ax.set_xlim(-0.2 * camera.width_px, 1.2 * camera.width_px)
        ax.set_ylim(1.2 * camera.height_px, -0.2 * camera.height_px)
        ax.set_aspect("equal")
        ax.set_title(f"heading {heading:.0f} deg", fontsize=10)
        ax.set_xlabel("u (px)")
    np.atleast_1d(axes)[0].set_ylabel("v (px)")
    np.atleast_1d(axes)[0].legend(loc="lower left", fontsize=7)
    fig.suptitle("Predicted horizon in the paper's 1024 x 1024, 30 deg camera", fontsize=11)
    return _save(fig, path)


def plot_fix(
    *,
    camera,  # type: ignore[no-untyped-def]
    uv_observed: np.ndarray,
    uv_at_prior: np.ndarray,
    uv_at_fix: np.ndarray,
    offsets_en_m: dict[str, np.ndarray],
    sigma_en_m2: np.ndarray | None,
    title: str,
    path: Path,
) -> Path:
    """Left: observed horizon and the horizon predicted at the prior and at the fix. Right: the
    prior, the fix (with its 3-sigma ellipse) and the truth in local east/north metres."""
    fig, (ax, bx) = plt.subplots(1, 2, figsize=(11, 4.6), gridspec_kw={"width_ratios": [1.6, 1]})
    ax.plot(uv_at_prior[:, 0], uv_at_prior[:, 1], "-", color="tab:orange", lw=1.2,
            label="predicted at the prior")  # fmt: skip
    ax.plot(uv_observed[:, 0], uv_observed[:, 1], ".", ms=2.5, color="k", label="observed")
    ax.plot(uv_at_fix[:, 0], uv_at_fix[:, 1], "-", color="tab:green", lw=1.0,
            label="predicted at the fix")  # fmt: skip
    ax.set_xlim(0, camera.width_px)
    v = np.concatenate([uv_observed[:, 1], uv_at_prior[:, 1]])
    v = v[np.isfinite(v) & (np.abs(v - camera.height_px / 2) < 2 * camera.height_px)]
    pad = max(20.0, 0.1 * float(np.ptp(v))) if v.size else 50.0
    if v.size:
        ax.set_ylim(float(v.max()) + pad, float(v.min()) - pad)
    ax.set_xlabel("u (px)")
    ax.set_ylabel("v (px)")
    ax.legend(fontsize=8, loc="best")
    ax.set_title("horizon in the image", fontsize=10)
    styles = {"prior": ("tab:orange", "o"), "fix": ("tab:green", "*"), "truth": ("k", "+")}
    for name, en in offsets_en_m.items():
        c, m = styles.get(name, ("tab:blue", "x"))
        bx.plot(en[0], en[1], m, color=c, ms=12, label=name)
    if sigma_en_m2 is not None and "fix" in offsets_en_m:
        w, vec = np.linalg.eigh(sigma_en_m2)
        t = np.linspace(0, 2 * np.pi, 100)
        ell = vec @ (3.0 * np.sqrt(np.clip(w, 0, None))[:, None] * np.stack([np.cos(t), np.sin(t)]))
        f = offsets_en_m["fix"]
        bx.plot(f[0] + ell[0], f[1] + ell[1], "-", color="tab:green", lw=1, label="fix 3 sigma")
    bx.set_aspect("equal", adjustable="datalim")
    bx.set_xlabel("east of the truth (m)")
    bx.set_ylabel("north of the truth (m)")
    bx.grid(alpha=0.3)
    bx.legend(fontsize=8, loc="best")
    bx.set_title("position", fontsize=10)
    fig.suptitle(title, fontsize=11)
    return _save(fig, path)
