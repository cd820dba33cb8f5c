"""The field report's figures and summary (from the `analyse.field_report` JSON).

``fixes_map.png``: hillshade of the DEM around the sites (the repository's hillshade,
`batch.plots`) with the truths, the fixes and the error lines to scale, and the east/north
errors with the CEP50/CEP95 circles; ``error_cdf.png``; with a DEM ``error_vs_range.png`` and
``error_vs_relief.png``; ``report.md``.
"""

from __future__ import annotations

import math
from datetime import UTC, datetime
from pathlib import Path
from typing import Any

import matplotlib

matplotlib.use("Agg")
import matplotlib.pyplot as plt
import numpy as np
from matplotlib.patches import Circle

from horizon_nav.batch.plots import _hillshade as hillshade  # the repository's one hillshade
from horizon_nav.core.bodies import body_by_name

GRID_SAMPLES = 400  # hillshade samples across the map


def _save(fig: Any, path: Path) -> Path:
    fig.tight_layout()
    fig.savefig(path, dpi=110)
    plt.close(fig)
    return path


def _scored(report: dict[str, Any]) -> list[dict[str, Any]]:
    return [f for f in report["fixes"] if f["error_horizontal_m"] is not None]


def write_report(report: dict[str, Any], out_dir: Path) -> list[Path]:
    """Every figure and report.md into ``out_dir`` (created); the paths written."""
    out_dir = Path(out_dir)
    out_dir.mkdir(parents=True, exist_ok=True)
    written = [plot_map(report, out_dir / "fixes_map.png"),
               plot_cdf(report, out_dir / "error_cdf.png")]  # fmt: skip
    if report["config"]["dem"] is not None:
        written.append(plot_against(report, "range_to_horizon_m", out_dir / "error_vs_range.png"))
        written.append(plot_against(report, "relief_m", out_dir / "error_vs_relief.png"))
    written.append(write_markdown(report, out_dir / "report.md", [p.name for p in written]))
    return written


# --------------------------------------------------------------------------- the map


def _local_en(lat_deg: Any, lon_deg: Any, lat0: float, lon0: float, r: float) -> Any:
    """East/north metres on the tangent plane at (lat0, lon0) (maps of a few km)."""
    e = np.radians(np.asarray(lon_deg) - lon0) * r * math.cos(math.radians(lat0))
    n = np.radians(np.asarray(lat_deg) - lat0) * r
    return e, n


def plot_map(report: dict[str, Any], path: Path) -> Path:
    with_truth = [f for f in report["fixes"] if f["truth"] is not None]
    body = body_by_name(with_truth[0]["body"])
    r = body.mean_radius_m
    lat_t = np.array([f["truth"]["lat_deg"] for f in with_truth])
    lon_t = np.array([f["truth"]["lon_deg"] for f in with_truth])
    lat0, lon0 = float(np.median(lat_t)), float(np.median(lon_t))
    et, nt = _local_en(lat_t, lon_t, lat0, lon0, r)
    scored = _scored(report)
    ef = np.array([f["error_enu_m"][0] for f in scored]) if scored else np.zeros(0)
    nf = np.array([f["error_enu_m"][1] for f in scored]) if scored else np.zeros(0)
    es, ns = _local_en([f["truth"]["lat_deg"] for f in scored],
                       [f["truth"]["lon_deg"] for f in scored], lat0, lon0, r)  # fmt: skip
    half = max(1000.0, 0.6 * max(np.ptp(et), np.ptp(nt)))
    ce, cn = 0.5 * (et.max() + et.min()), 0.5 * (nt.max() + nt.min())

    fig, (ax, bx) = plt.subplots(1, 2, figsize=(13, 6.2), gridspec_kw={"width_ratios": [1.2, 1]})
    dem = report["config"]["dem"]
    if dem is not None:
        z, step = _dem_grid(Path(dem), lat0, lon0, ce, cn, half, r)
        if z is not None:
            ext = [(ce - half) / 1e3, (ce + half) / 1e3, (cn - half) / 1e3, (cn + half) / 1e3]
            ax.imshow(hillshade(z, pixel_m=step), cmap="gray", origin="lower", extent=ext)
            im = ax.imshow(z, cmap="terrain", alpha=0.35, origin="lower", extent=ext)
            fig.colorbar(im, ax=ax, label="DEM height (m)", shrink=0.75)
    else:
        ax.text(0.5, 0.02, "no --dem: no hillshade", transform=ax.transAxes, ha="center")
    ax.plot(et / 1e3, nt / 1e3, "o", ms=7, mfc="none", mec="lime", mew=1.5, label="GNSS truth")
    if scored:
        ax.plot((es + ef) / 1e3, (ns + nf) / 1e3, "x", color="red", ms=6, label="fix")
        for x, y, dx, dy in zip(es, ns, ef, nf, strict=True):
            ax.plot([x / 1e3, (x + dx) / 1e3], [y / 1e3, (y + dy) / 1e3], "-", color="red", lw=1)
    ax.set_xlim((ce - half) / 1e3, (ce + half) / 1e3)
    ax.set_ylim((cn - half) / 1e3, (cn + half) / 1e3)
    ax.set_aspect("equal")
    ax.set_xlabel(f"east (km) of {lat0:.5f}, {lon0:.5f}")
    ax.set_ylabel("north (km)")
    ax.set_title("sites: truth, fix, error line (to scale)", fontsize=10)
    ax.legend(loc="upper right", fontsize=8)

    if scored:
        bx.plot(ef, nf, "x", color="red")
        for key, style in (("cep50_m", "-"), ("cep95_m", "--")):
            rad = report[key]
            bx.add_patch(Circle((0, 0), rad, fill=False, ls=style, color="k",
                                    label=f"{key[:5].upper()} {rad:.1f} m"))  # fmt: skip
        lim = 1.15 * max(float(np.max(np.hypot(ef, nf))), report["cep95_m"], 1.0)
        bx.set_xlim(-lim, lim)
        bx.set_ylim(-lim, lim)
        bx.legend(loc="upper right", fontsize=8)
    else:
        bx.text(0.5, 0.5, "no scored fix", transform=bx.transAxes, ha="center")
    bx.axhline(0, color="0.7", lw=0.6)
    bx.axvline(0, color="0.7", lw=0.6)
    bx.set_aspect("equal")
    bx.set_xlabel("east error (m)")
    bx.set_ylabel("north error (m)")
    bx.set_title(f"fix - truth, {len(scored)} fixes", fontsize=10)
    return _save(fig, path)


def _dem_grid(dem: Path, lat0: float, lon0: float, ce: float, cn: float, half: float,
              r: float) -> tuple[Any, float]:  # fmt: skip
    """DEM heights on a regular east/north grid over the map (NaN outside the DEM)."""
    from horizon_nav.core.dem.errors import DemError
    from horizon_nav.core.dem.site import load_site_terrain
    from horizon_nav.core.raytrace import terrain_heights

    try:
        radius = math.hypot(abs(ce) + half, abs(cn) + half)
        terrain = load_site_terrain([dem], lat_deg=lat0, lon_deg=lon0, radius_m=radius)
    except DemError:
        return None, 1.0
    step = max(2.0 * half / GRID_SAMPLES, terrain.pixel_size_m)
    axis = np.arange(-half, half + step / 2, step)
    E, N = np.meshgrid(ce + axis, cn + axis)
    lat = math.radians(lat0) + N / r
    lon = math.radians(lon0) + E / (r * math.cos(math.radians(lat0)))
    z, _covered = terrain_heights(terrain, lat, lon)
    return (z if np.isfinite(z).any() else None), step


# --------------------------------------------------------------------------- statistics


def plot_cdf(report: dict[str, Any], path: Path) -> Path:
    scored = _scored(report)
    fig, ax = plt.subplots(figsize=(7.5, 4.8))
    if scored:
        h = np.sort([f["error_horizontal_m"] for f in scored])
        v = np.sort(np.abs([f["error_vertical_m"] for f in scored]))
        p = np.arange(1, len(h) + 1) / len(h)
        ax.step(h, p, where="post", color="tab:blue", label="horizontal")
        ax.step(v, p, where="post", color="tab:orange", label="|vertical|")
        for key, style in (("cep50_m", "-"), ("cep95_m", "--")):
            ax.axvline(report[key], color="k", ls=style, lw=0.9,
                       label=f"{key[:5].upper()} {report[key]:.1f} m")  # fmt: skip
        ax.legend(loc="lower right", fontsize=8)
    ax.set_xlabel("error (m)")
    ax.set_ylabel("fraction of fixes")
    ax.set_ylim(0, 1.02)
    ax.grid(alpha=0.3)
    n_failed = len(report["failed"])
    ax.set_title(f"{len(scored)} fixes against GNSS truth ({n_failed} failed, not shown)",
                 fontsize=10)  # fmt: skip
    return _save(fig, path)


def plot_against(report: dict[str, Any], key: str, path: Path) -> Path:
    """Horizontal and |vertical| error against ``range_to_horizon_m`` or ``relief_m``."""
    pts = [f for f in _scored(report) if f[key] is not None]
    fig, ax = plt.subplots(figsize=(7.5, 4.8))
    scale, label = ((1e3, "median range to the horizon in the image (km)")
                    if key == "range_to_horizon_m" else
                    (1.0, f"terrain relief within {report['config']['relief_radius_m'] / 1e3:g} "
                     "km: p95 - p5 of the heights (m)"))  # fmt: skip
    if pts:
        x = np.array([f[key] for f in pts]) / scale
        ax.plot(x, [f["error_horizontal_m"] for f in pts], "o", color="tab:blue",
                label="horizontal")  # fmt: skip
        ax.plot(x, np.abs([f["error_vertical_m"] for f in pts]), "s", mfc="none",
                color="tab:orange", label="|vertical|")  # fmt: skip
        if key == "range_to_horizon_m" and x.min() > 0 and x.max() / x.min() > 5:
            ax.set_xscale("log")
        ax.legend(fontsize=8)
    else:
        ax.text(0.5, 0.5, f"no scored fix with {key}", transform=ax.transAxes, ha="center")
    ax.set_xlabel(label)
    ax.set_ylabel("error (m)")
    ax.grid(alpha=0.3, which="both")
    ax.set_title(f"error against {key.replace('_m', '').replace('_', ' ')}", fontsize=10)
    return _save(fig, path)


# --------------------------------------------------------------------------- report.md


def _m(v: Any, digits: int = 1) -> str:
    return "-" if v is None else f"{v:.{digits}f}"


def _datum_line(cfg: dict[str, Any]) -> str:
    """How the fix heights were put on the ellipsoid, for report.md."""
    given = cfg.get("dem_geoid_offset_source", "explicit" if cfg["dem_geoid_offset_m"] else "")
    if given == "explicit":  # (a report from before the loader converted: no source, N != 0)
        text = (f"DEM vertical datum offset {cfg['dem_geoid_offset_m']:g} m (given, added to "
                "the fix heights).")  # fmt: skip
    else:
        text = ("Fix heights above the ellipsoid as solved (the DEM loader converts geoid "
                "heights; no offset added).")  # fmt: skip
    for d in cfg.get("dem_vertical_datum") or []:
        n = d["geoid_undulation_m"]
        applied = "none" if n is None else f"{n[0]:.2f}..{n[1]:.2f} m"
        text += (f" DEM `{d['name']}`: heights in {d['vertical_datum']} ({d['source']}), "
                 f"geoid undulation applied {applied}.")  # fmt: skip
    return text


def write_markdown(report: dict[str, Any], path: Path, figures: list[str]) -> Path:
    c, cfg = report["counts"], report["config"]
    lines = [
        "# Field report",
        "",
        f"{c['bundles']} bundles: {c['scored']} fixes scored against GNSS truth, "
        f"{c['failed']} failed, {c['no_truth']} without truth, {c['unreadable']} unreadable.",
        "",
        "| statistic | value |",
        "|---|---|",
        f"| CEP50 (horizontal, m) | {_m(report['cep50_m'])} |",
        f"| CEP95 (horizontal, m) | {_m(report['cep95_m'])} |",
        f"| median vertical error (signed, m) | {_m(report['median_vertical_m'])} |",
        f"| median absolute vertical error (m) | {_m(report['median_abs_vertical_m'])} |",
        f"| RMS horizontal (m) | {_m(report['rms_horizontal_m'])} |",
        f"| worst horizontal (m) | {_m(report['max_horizontal_m'])} |",
        "",
        f"Truth: the {cfg['truth_method']} of the GNSS fixes of quality >= "
        f"{cfg['min_quality']} in each bundle's gnss.json. Errors are fix minus truth in "
        "east-north-up at the truth (up along the ellipsoid normal); CEP50/95 are the 50th/95th "
        "percentiles of the horizontal errors of the scored fixes (failed fixes are not in "
        "them: read them with the failure count).",
        _datum_line(cfg) + f" GNSS antenna {cfg['antenna_above_camera_m']:g} m above the camera.",
    ]
    if cfg["dem"] is None:
        lines += ["", "No `--dem`: the range to the horizon and the terrain relief are not "
                  "computed (null in the JSON) and their figures are not drawn."]  # fmt: skip
    else:
        lines += ["", f"DEM `{cfg['dem']}`: range = median slant range of the horizon "
                  "predicted at the truth along the image's azimuths; relief = p95 - p5 of the "
                  f"DEM heights within {cfg['relief_radius_m']:g} m."]  # fmt: skip
    for note in report["notes"]:
        lines += ["", f"Note: {note}."]
    lines += ["", "## Figures", ""] + [f"![{f}]({f})" for f in figures]
    lines += ["", "## Fixes", "",
              "| bundle | UTC | ok | horizontal (m) | vertical (m) | claimed sigma (m) | "
              "range (km) | relief (m) | GNSS fixes | reason |",
              "|---|---|---|---|---|---|---|---|---|---|"]  # fmt: skip
    for f in report["fixes"]:
        utc = datetime.fromtimestamp(f["t_ns"] / 1e9, tz=UTC).strftime("%Y-%m-%d %H:%M:%S")
        rng = None if f["range_to_horizon_m"] is None else f["range_to_horizon_m"] / 1e3
        n_gnss = "-" if f["truth"] is None else str(f["truth"]["n_fixes"])
        why = f["reason"] or f["truth_reason"] or ""
        lines.append(
            f"| {f['bundle']} | {utc} | {'yes' if f['ok'] else 'no'} | "
            f"{_m(f['error_horizontal_m'], 2)} | {_m(f['error_vertical_m'], 2)} | "
            f"{_m(f['sigma_horizontal_m'], 2)} | {_m(rng, 2)} | {_m(f['relief_m'], 0)} | "
            f"{n_gnss} | {why.replace('|', '/')} |"
        )
    for title, key in (("Failed", "failed"), ("Without GNSS truth", "no_truth")):
        if report[key]:
            lines += ["", f"## {title}", ""]
            lines += [f"- `{x['path']}`: {x['reason']}" for x in report[key]]
    if report["unreadable"]:
        lines += ["", "## Unreadable", ""]
        lines += [f"- `{x['path']}`: {x['reason']}" for x in report["unreadable"]]
    path.write_text("\n".join(lines) + "\n", encoding="utf-8")
    return path
