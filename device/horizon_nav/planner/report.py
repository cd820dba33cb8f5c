"""Figures of a ``horizon-nav plan`` map over a hillshade of the region, and summary.md."""

from __future__ import annotations

import math
from pathlib import Path
from typing import Any

import matplotlib

matplotlib.use("Agg")
import matplotlib.pyplot as plt
import numpy as np
from matplotlib.colors import LogNorm

from horizon_nav.batch.plots import _hillshade, _save

HEADING_PANELS = 8


def _grids(result: dict[str, Any]) -> tuple[np.ndarray, np.ndarray, np.ndarray, np.ndarray]:
    """(lats, lons, best sigma (R, C), best azimuth (R, C)) with NaN where no fix."""
    lats = np.asarray(result["grid"]["lat_deg"])
    lons = np.asarray(result["grid"]["lon_deg"])
    shape = (lats.size, lons.size)
    best = np.array([np.nan if s["best_sigma_horizontal_m"] is None
                     else s["best_sigma_horizontal_m"] for s in result["sites"]])  # fmt: skip
    az = np.array([np.nan if s["best_azimuth_deg"] is None else s["best_azimuth_deg"]
                   for s in result["sites"]])  # fmt: skip
    return lats, lons, best.reshape(shape), az.reshape(shape)


def _sigma_cube(result: dict[str, Any]) -> np.ndarray:
    """(K, R, C) sigma per heading."""
    lats, lons = result["grid"]["lat_deg"], result["grid"]["lon_deg"]
    s = np.array([[np.nan if v is None else v for v in r["sigma_by_azimuth_m"]]
                  for r in result["sites"]], dtype=np.float64)  # fmt: skip
    return s.T.reshape(len(result["azimuths_deg"]), len(lats), len(lons))


def _relief(dem: str, extent: list[float], n: int = 400) -> tuple[np.ndarray, float]:
    """Hillshade (n_lat, n_lon) of the DEM over ``extent`` (lon0, lon1, lat0, lat1), north
    up, and the pixel size (m) it was sampled at."""
    from horizon_nav.core.dem.site import load_site_terrain
    from horizon_nav.core.raytrace import terrain_heights

    lo0, lo1, la0, la1 = extent
    lat_c, lon_c = 0.5 * (la0 + la1), 0.5 * (lo0 + lo1)
    terrain = load_site_terrain([dem], lat_deg=lat_c, lon_deg=lon_c, radius_m=1.0)
    r = terrain.body.mean_radius_m
    half = math.hypot(math.radians(la1 - la0), math.radians(lo1 - lo0) * math.cos(
        math.radians(lat_c))) * r / 2 + 2 * terrain.pixel_size_m  # fmt: skip
    terrain = load_site_terrain([dem], lat_deg=lat_c, lon_deg=lon_c, radius_m=half)
    ny = max(16, min(n, int(math.radians(la1 - la0) * r / terrain.pixel_size_m) + 1))
    nx = max(16, min(n, int(math.radians(lo1 - lo0) * r * math.cos(math.radians(lat_c))
                            / terrain.pixel_size_m) + 1))  # fmt: skip
    glat = np.linspace(la1, la0, ny)  # north at the top
    glon = np.linspace(lo0, lo1, nx)
    LA, LO = np.meshgrid(np.radians(glat), np.radians(glon), indexing="ij")
    h, _ = terrain_heights(terrain, LA.ravel(), LO.ravel())
    pixel_m = math.radians(la1 - la0) * r / max(ny - 1, 1)
    return _hillshade(h.reshape(ny, nx), pixel_m=pixel_m), pixel_m


def _background(ax: Any, shade: np.ndarray, extent: list[float]) -> None:
    ax.imshow(shade, cmap="gray", extent=extent, origin="upper", aspect="auto")
    ax.set_xlabel("longitude (deg E)")
    ax.set_ylabel("latitude (deg N)")


def _norm(values: np.ndarray) -> LogNorm:
    v = values[np.isfinite(values) & (values > 0)]
    if v.size == 0:
        return LogNorm(1e-2, 1.0)
    lo, hi = np.percentile(v, 2), np.percentile(v, 98)
    return LogNorm(vmin=max(lo, 1e-3), vmax=max(hi, lo * 1.01, 1e-3))


def write_report(result: dict[str, Any], out_dir: Path) -> Path:
    """best_sigma.png (the best heading's sigma and the heading, arrows), sigma_by_heading.png
    (one panel per heading, eight of them), gain.png (best against a typical heading), and
    summary.md. Returns summary.md's path."""
    out_dir = Path(out_dir)
    out_dir.mkdir(parents=True, exist_ok=True)
    lats, lons, best, az = _grids(result)
    la0, la1, lo0, lo1 = result["config"]["region"]
    dlat = (lats[1] - lats[0]) if lats.size > 1 else la1 - la0
    dlon = (lons[1] - lons[0]) if lons.size > 1 else lo1 - lo0
    extent = [lons[0] - dlon / 2, lons[-1] + dlon / 2, lats[0] - dlat / 2, lats[-1] + dlat / 2]
    shade, _px = _relief(result["config"]["dem"], extent)
    c = result["config"]
    what = (f"{c['solver']}, {c['pixel_noise_px']:g} px, {c['attitude_noise_arcsec']:g}\" "
            f"{'refined' if c['refine_attitude'] else 'held'}, DEM term "
            f"{'on' if c['dem_error'] else 'off'}")  # fmt: skip

    # 1. the best heading's sigma, with arrows along the heading
    fig, ax = plt.subplots(figsize=(8.5, 7.5))
    _background(ax, shade, extent)
    norm = _norm(best)
    im = ax.imshow(np.ma.masked_invalid(best)[::-1], cmap="viridis_r", norm=norm, alpha=0.6,
                   extent=extent, origin="upper", aspect="auto",
                   interpolation="nearest")  # fmt: skip
    fig.colorbar(im, ax=ax, label="predicted horizontal sigma, best heading (m)", shrink=0.85)
    LO, LA = np.meshgrid(lons, lats)
    thin = max(1, math.ceil(max(lats.size, lons.size) / 25))
    a = np.radians(az)
    ax.quiver(LO[::thin, ::thin], LA[::thin, ::thin], np.sin(a)[::thin, ::thin],
              np.cos(a)[::thin, ::thin], color="tab:red", scale=30, width=0.003,
              headwidth=3.5, pivot="tail")  # fmt: skip
    ax.set_xlim(extent[0], extent[1])
    ax.set_ylim(extent[2], extent[3])
    ax.set_title(f"Where to point: best heading (arrows) and its sigma\n{what}", fontsize=10)
    p1 = _save(fig, out_dir / "best_sigma.png")

    # 2. sigma for a few headings
    cube = _sigma_cube(result)
    azs = np.asarray(result["azimuths_deg"])
    want = np.arange(HEADING_PANELS) * 360.0 / HEADING_PANELS
    picks = sorted({int(np.argmin(np.abs(np.angle(np.exp(1j * np.radians(azs - w))))))
                    for w in want})  # fmt: skip
    cols = 4
    rows = math.ceil(len(picks) / cols)
    fig, axes = plt.subplots(rows, cols, figsize=(4 * cols, 3.6 * rows), squeeze=False)
    norm = _norm(cube)
    im = None
    for ax, k in zip(axes.ravel(), picks, strict=False):
        _background(ax, shade, extent)
        im = ax.imshow(np.ma.masked_invalid(cube[k])[::-1], cmap="viridis_r", norm=norm,
                       alpha=0.6, extent=extent, origin="upper", aspect="auto",
                       interpolation="nearest")  # fmt: skip
        ax.set_title(f"heading {azs[k]:.0f} deg", fontsize=9)
    for ax in axes.ravel()[len(picks) :]:
        ax.axis("off")
    if im is not None:
        fig.colorbar(im, ax=axes.ravel().tolist(), label="predicted horizontal sigma (m)",
                     shrink=0.8)  # fmt: skip
    fig.suptitle(f"Predicted sigma per heading (grey: no fix) - {what}", fontsize=10)
    fig.savefig(out_dir / "sigma_by_heading.png", dpi=100)
    plt.close(fig)

    # 3. what pointing well buys: best against the median heading per site
    with np.errstate(all="ignore"):
        typical = np.nanmedian(cube.reshape(cube.shape[0], -1), axis=0)
    b = best.ravel()
    ok = np.isfinite(b) & np.isfinite(typical)
    fig, ax = plt.subplots(figsize=(6, 4))
    if ok.any():
        edges = np.logspace(np.log10(max(np.nanmin(b[ok]), 1e-3)),
                            np.log10(max(np.nanmax(typical[ok]), 1e-2)), 40)  # fmt: skip
        ax.hist(b[ok], bins=edges, alpha=0.7, label="best heading")
        ax.hist(typical[ok], bins=edges, alpha=0.6, label="median heading")
        ax.set_xscale("log")
    ax.set_xlabel("predicted horizontal sigma (m)")
    ax.set_ylabel("sites")
    ax.legend()
    ax.set_title("What pointing well buys", fontsize=10)
    p3 = _save(fig, out_dir / "gain.png")

    s = result["summary"]

    def m(v: float | None) -> str:
        return "n/a" if v is None else f"{v:.3g} m"

    text = "\n".join([
        "# Where to point: predicted fix quality", "",
        f"- DEM `{Path(c['dem']).name}`, region {c['region']}, {s['sites']} sites "
        f"({len(lats)} x {len(lons)}, {c['step_m']:g} m apart), {len(azs)} headings",
        f"- model: {what}",
        f"- median sigma at the best heading {m(s['median_best_sigma_m'])}; at a site's median "
        f"heading {m(s['median_sigma_any_heading_m'])}; {s['sites_without_fix']} sites without "
        "a fix at any heading",
        f"- computed in {result['elapsed_s']:.1f} s", "",
        f"![best heading]({p1.name})", "",
        "![sigma per heading](sigma_by_heading.png)", "",
        f"![gain]({p3.name})", "",
    ])  # fmt: skip
    path = out_dir / "summary.md"
    path.write_text(text)
    return path
