"""``horizon-nav hw``: the handheld's hardware numbers: the optics calculator with the error
budget (``optics``), the bill of materials (``bom``), the paper's trade study (``tradestudy``)
and the horizon-geometry survey behind the budget (``survey``). The parser lives here, to keep
cli.py a table of contents."""

from __future__ import annotations

import argparse
import json
import math
from dataclasses import asdict, replace
from pathlib import Path
from typing import Any

from horizon_nav.instrument import bom as bom_mod
from horizon_nav.instrument import tradestudy as ts
from horizon_nav.instrument.budget import (
    GLD100_SURVEY,
    BudgetInputs,
    Geometry,
    batch_validation,
    error_budget,
)
from horizon_nav.instrument.optics import (
    FULL_WELL_E_PER_UM2,
    GlareModel,
    Optics,
    StarBudget,
    glare_limited_magnitude,
    rectangular_solid_angle,
    stars_brighter_than,
    surface_brightness_mag_arcsec2,
)

HORIZON_STAR_ANGLES_DEG = (2.0, 5.0, 10.0)

EPILOG = """\
examples:
  horizon-nav hw optics                          # the paper's pick: RPi HQ + Fujinon 12.5 mm
  horizon-nav hw optics --lens fujinon_hf35ha_1b --exposure-s 0.5 --json
  horizon-nav hw optics --sky-mag-arcsec2 21 --pointing-arcsec 5   # Earth night, dark site
  horizon-nav hw optics --long-exposure-s 2 --veiling-glare 0.005   # stars above the skyline
  horizon-nav hw bom                             # the BOM and its total (checked)
  horizon-nav hw bom --write-total               # after editing hw/bom.csv
  horizon-nav hw tradestudy                      # Tables 3-7, every camera x lens, boards ranked
  horizon-nav hw survey --dem ../shared/data/moon/gld100_taurus_serenitatis_18N30N_24E36E.tif \\
      --region 25 26 30 31                       # the budget's range and geometry factors

The data are hw/bom.csv and hw/tradestudy/*.csv in the repository (or $HORIZON_NAV_HW).
"""


def add_parser(sub: argparse._SubParsersAction[argparse.ArgumentParser], formatter: Any) -> None:
    p = sub.add_parser(
        "hw",
        help="hardware: optics calculator + error budget, BOM, the paper's trade study",
        formatter_class=formatter,
        description="The handheld's hardware as numbers (hw/ in the repository).",
        epilog=EPILOG,
    )
    hw_sub = p.add_subparsers(dest="hw_command", metavar="WHAT", required=True)

    o = hw_sub.add_parser(
        "optics",
        help="FOV, IFOV, pixel footprint, limiting magnitude, error budget",
        formatter_class=formatter,
        description="Optics of a sensor behind a lens (names from hw/tradestudy/cameras.csv "
        "and lenses.csv, or their model names), the limiting star magnitude of one exposure "
        "(photon budget, Vega zero point) and the expected position error of one fix "
        "(pointing, pixel noise and DEM resolution; instrument/budget.py has the model).",
        epilog=EPILOG,
    )
    o.add_argument("--sensor", default=ts.DEFAULT_SENSOR, help="camera (sensor) name")
    o.add_argument("--lens", default=ts.DEFAULT_LENS, help="lens name")
    o.add_argument("--binning", type=int, default=1, help="pixel binning (2: 2x2)")
    o.add_argument("--exposure-s", type=float, default=0.1, help="star exposure")
    o.add_argument("--snr", type=float, default=5.0, help="detection threshold")
    o.add_argument(
        "--sky-mag-arcsec2",
        type=float,
        default=None,
        help="sky background (V mag/arcsec^2); default black sky (the Moon); "
        "Earth night 21 (dark) .. 18 (suburban)",
    )
    o.add_argument(
        "--range-m",
        type=float,
        default=GLD100_SURVEY.range_m,
        help="range to the horizon features (footprint and budget)",
    )
    o.add_argument(
        "--grazing-deg",
        type=float,
        default=5.0,
        help="line of sight to ground angle for the along-ground footprint",
    )
    o.add_argument(
        "--pointing-arcsec",
        type=float,
        default=20.0,
        help="attitude error at the horizon image, 1 sigma per axis",
    )
    o.add_argument("--pixel-noise-px", type=float, default=0.1, help="per horizon point")
    o.add_argument("--points", type=int, default=512, help="horizon points per image")
    o.add_argument(
        "--dem-resolution-m", type=float, default=118.0, help="map post spacing (0: map = truth)"
    )
    g = o.add_argument_group(
        "stars above a sunlit skyline",
        "the long exposure at the horizon pointing: the lens's glare from the sunlit terrain "
        "in the field lights the sky (instrument/optics.py: glare_limited_magnitude)",
    )
    g.add_argument("--long-exposure-s", type=float, default=1.0, help="the long exposure")
    g.add_argument(
        "--terrain-i-over-f",
        type=float,
        default=0.08,
        help="mean reflectance of the sunlit terrain in view (lunar normal albedo ~0.1)",
    )
    g.add_argument(
        "--terrain-fraction", type=float, default=0.5, help="of the field below the skyline"
    )
    g.add_argument(
        "--veiling-glare",
        type=float,
        default=GlareModel.veiling_glare_index,
        help="veiling-glare index: fraction of the mean in-field light spread uniformly",
    )
    g.add_argument(
        "--wing-fraction",
        type=float,
        default=GlareModel.wing_fraction,
        help="fraction of the light in the PSF's 1/theta^2 wing (within 45 deg)",
    )
    g.add_argument(
        "--full-well-e",
        type=float,
        default=None,
        help=f"full well (default {FULL_WELL_E_PER_UM2:g} e- per um^2 of pixel: an estimate)",
    )
    o.add_argument("--json", action="store_true", help="print one JSON object")

    b = hw_sub.add_parser(
        "bom",
        help="the bill of materials and its total",
        formatter_class=formatter,
        description=f"hw/bom.csv: every row checked, the total computed and compared with "
        f"the TOTAL row. Prices are estimates dated {bom_mod.PRICE_DATE}.",
    )
    b.add_argument("--path", type=Path, default=None, help="another BOM CSV")
    b.add_argument("--write-total", action="store_true", help="rewrite the TOTAL row")
    b.add_argument("--json", action="store_true", help="print one JSON object")

    t = hw_sub.add_parser(
        "tradestudy",
        help="the paper's Tables 3-7: cameras, lenses, compute boards",
        formatter_class=formatter,
        description="The trade-study CSVs, every camera x lens through the optics "
        "calculator, and the compute boards ranked (RAM for a DEM window, then peak power, "
        "then cost).",
    )
    t.add_argument("--exposure-s", type=float, default=0.1, help="for the limiting magnitude")
    t.add_argument("--json", action="store_true", help="print one JSON object")

    s = hw_sub.add_parser(
        "survey",
        help="range and geometry factors of the visible horizon on a DEM (for the budget)",
        formatter_class=formatter,
        description="Random batch-like sites (observer 1.7 m up, level boresight, the paper's "
        "1024 px / 30 deg camera): the median range to the horizon and the budget's geometry "
        "factors, plus the per-site information-matrix error for pixel noise alone.",
        epilog=EPILOG,
    )
    s.add_argument("--dem", required=True, type=Path, metavar="PATH", help="DEM")
    s.add_argument(
        "--region",
        required=True,
        nargs=4,
        type=float,
        metavar=("LATMIN", "LATMAX", "LONMIN", "LONMAX"),
    )
    s.add_argument("--sites", type=int, default=120)
    s.add_argument("--pixel-noise-px", type=float, default=0.1)
    s.add_argument("--json", action="store_true", help="print one JSON object")


def optics_report(args: argparse.Namespace) -> dict[str, Any]:
    sensor = ts.find_sensor(args.sensor)
    if args.binning < 1:
        raise ValueError(f"--binning must be >= 1, got {args.binning}")
    if args.binning > 1:
        sensor = replace(
            sensor,
            name=f"{sensor.name} ({args.binning}x{args.binning} binned)",
            width_px=sensor.width_px // args.binning,
            height_px=sensor.height_px // args.binning,
            pixel_um=sensor.pixel_um * args.binning,
        )
    optics = Optics(sensor, ts.find_lens(args.lens))
    star = StarBudget(snr=args.snr, sky_mag_arcsec2=args.sky_mag_arcsec2)
    summary = optics.summary(
        exposure_s=args.exposure_s,
        range_m=args.range_m,
        grazing_deg=args.grazing_deg,
        budget=star,
    )
    geometry = Geometry(
        range_m=args.range_m,
        g_lateral=GLD100_SURVEY.g_lateral,
        g_depth=GLD100_SURVEY.g_depth,
        source=GLD100_SURVEY.source,
    )
    budget = error_budget(
        BudgetInputs(
            pointing_arcsec=args.pointing_arcsec,
            pixel_noise_px=args.pixel_noise_px,
            ifov_rad=optics.ifov_rad,
            hfov_rad=optics.hfov_rad,
            n_points=args.points,
            dem_resolution_m=args.dem_resolution_m,
            geometry=geometry,
        )
    )
    return {
        "optics": summary,
        "horizon_stars": _horizon_stars(optics, args, star),
        "budget": {
            "inputs": {
                "pointing_arcsec": args.pointing_arcsec,
                "pixel_noise_px": args.pixel_noise_px,
                "points": args.points,
                "dem_resolution_m": args.dem_resolution_m,
                "geometry": asdict(geometry),
            },
            **budget.to_json(),
        },
        "validation": batch_validation(),
    }


def _horizon_stars(optics: Optics, args: argparse.Namespace, star: StarBudget) -> dict[str, Any]:
    """The limiting magnitude of the long exposure above a sunlit skyline."""
    glare = GlareModel(veiling_glare_index=args.veiling_glare, wing_fraction=args.wing_fraction)
    rows = [
        glare_limited_magnitude(
            optics.sensor,
            optics.lens,
            args.long_exposure_s,
            a,
            terrain_i_over_f=args.terrain_i_over_f,
            terrain_fraction=args.terrain_fraction,
            glare=glare,
            budget=star,
            full_well_e=args.full_well_e,
        )
        for a in HORIZON_STAR_ANGLES_DEG
    ]
    well = args.full_well_e or FULL_WELL_E_PER_UM2 * optics.sensor.pixel_um**2

    def clean(x: float) -> float | None:
        return x if math.isfinite(x) else None

    omega_sky = rectangular_solid_angle(optics.hfov_rad, optics.vfov_rad) * (
        1.0 - args.terrain_fraction
    )
    stars = [
        stars_brighter_than(r.limiting_v_mag_at_max, omega_sky)
        if math.isfinite(r.limiting_v_mag_at_max)
        else None
        for r in rows
    ]
    return {
        "exposure_s": args.long_exposure_s,
        "terrain_i_over_f": args.terrain_i_over_f,
        "terrain_mag_arcsec2": surface_brightness_mag_arcsec2(args.terrain_i_over_f),
        "terrain_fraction": args.terrain_fraction,
        "glare": asdict(glare),
        "full_well_e": well,
        "angles": [
            {
                **{k: clean(v) if isinstance(v, float) else v for k, v in asdict(r).items()},
                "stars_above_skyline_at_max": n,
            }
            for r, n in zip(rows, stars, strict=True)
        ],
    }


def _horizon_stars_text(h: dict[str, Any]) -> list[str]:
    """The horizon-stars block: the set-up, then one line per height above the skyline."""
    g = h["glare"]
    lines = [
        f"horizon stars    {h['exposure_s']:g} s exposure above a sunlit skyline: terrain I/F "
        f"{h['terrain_i_over_f']:g} ({h['terrain_mag_arcsec2']:.2f} mag/arcsec^2) filling "
        f"{h['terrain_fraction']:.0%} of the field",
        f"                 glare: veil {g['veiling_glare_index']:.1%} + PSF wing "
        f"{g['wing_fraction']:.1%}; full well {h['full_well_e']:.0f} e-",
    ]
    for r in h["angles"]:
        sky = r["sky_mag_arcsec2"]
        sky_text = "black sky" if sky is None else f"sky {sky:.2f} mag/arcsec^2"
        at = "saturated" if r["saturated"] else f"limit V {r['limiting_v_mag']:.2f}"
        t_max = r["max_exposure_s"]
        best = r["limiting_v_mag_at_max"]
        if sky is None or t_max is None or best is None:
            best_text = "no glare: the sky does not limit the exposure"
        else:
            best_text = (
                f"best {1e3 * t_max:.3g} ms (sky at half the well): V {best:.2f}, "
                f"~{r['stars_above_skyline_at_max']:.1f} stars above the skyline"
            )
        lines.append(
            f"  {r['angle_deg']:>4g} deg above  {sky_text}, {r['sky_e_per_px']:.3g} e-/px in "
            f"{h['exposure_s']:g} s: {at}; {best_text}"
        )
    return lines


def _optics_text(rep: dict[str, Any]) -> str:
    o, b, v = rep["optics"], rep["budget"], rep["validation"]
    sky = o["sky_mag_arcsec2"]
    sky_text = "black sky" if sky == "black" else f"sky {sky} mag/arcsec^2"
    lines = [
        f"sensor           {o['sensor']}: {o['width_px']} x {o['height_px']} px, "
        f"{o['pixel_um']:.3g} um",
        f"lens             {o['lens']}: {o['focal_mm']:g} mm f/{o['f_number']:g} "
        f"(aperture {o['aperture_mm']:.2f} mm)",
        f"focal length     {o['focal_px']:.1f} px; sensor diagonal {o['sensor_diagonal_mm']:.2f} mm"
        + (
            ""
            if o["lens_covers_sensor"] != "False"
            else " (larger than the lens's image circle: the corners vignette)"
        ),
        f"FOV              {o['hfov_deg']:.2f} x {o['vfov_deg']:.2f} deg "
        f"(diagonal {o['dfov_deg']:.2f} deg)",
        f"IFOV             {o['ifov_urad']:.1f} urad = {o['ifov_arcsec']:.2f} arcsec per pixel",
        f"pixel footprint  {o['footprint_across_m']:.3g} m across at {o['range_m']:.0f} m; "
        f"{o['footprint_along_ground_m']:.3g} m along the ground at {o['grazing_deg']:g} deg",
        f"limiting mag     V {o['limiting_v_mag']:.2f} in {o['exposure_s']:g} s at SNR "
        f"{o['snr']:g} ({sky_text}); about {o['stars_in_fov']:.0f} stars in the field",
        f'error budget     pointing {b["inputs"]["pointing_arcsec"]:g}" -> '
        f"{b['pointing_urad']:.1f} urad; pixel noise {b['inputs']['pixel_noise_px']:g} px over "
        f"{b['n_eff']:.0f} points -> {b['pixel_urad']:.2f} urad; DEM "
        f"{b['inputs']['dem_resolution_m']:g} m over {b['n_dem']:.0f} posts -> "
        f"{b['dem_urad']:.1f} urad",
        f"position error   1 sigma lateral {b['sigma_lateral_m']:.3g} m, along the boresight "
        f"{b['sigma_depth_m']:.3g} m; horizontal median {b['median_horizontal_m']:.3g} m, "
        f"p95 {b['p95_horizontal_m']:.3g} m (dominant: {b['dominant']})",
        f"model check      GLD100 batch (pixel noise only): model median "
        f"{v['model_median_horizontal_m']:.3f} m, measured {v['measured_median_horizontal_m']} m "
        f"(measured / model {v['measured_over_model']:.2f})",
        *_horizon_stars_text(rep["horizon_stars"]),
    ]
    return "\n".join(lines)


def _bom_cmd(args: argparse.Namespace) -> int:
    bom = bom_mod.write_total(args.path) if args.write_total else bom_mod.load(args.path)
    bom_mod.validate(bom)
    if args.json:
        print(
            json.dumps(
                {
                    "path": str(bom.path),
                    "price_date": bom_mod.PRICE_DATE,
                    "currency": "USD",
                    "lines": [{**asdict(x), "extended_usd": x.extended_usd} for x in bom.lines],
                    "total_usd": bom.total_usd,
                    "tbc": [x.part for x in bom.tbc],
                }
            )
        )
        return 0
    w = max(len(x.part) for x in bom.lines)
    w = min(w, 60)
    print(f"{'part':{w}s}  {'mpn':28s} {'qty':>3s} {'unit':>8s} {'ext':>8s}  source")
    for x in bom.lines:
        print(
            f"{x.part[:w]:{w}s}  {x.mpn[:28]:28s} {x.quantity:3d} {x.unit_cost_usd:8.2f} "
            f"{x.extended_usd:8.2f}  {x.source}"
        )
    print(
        f"{'TOTAL':{w}s}  {'':28s} {'':3s} {'':8s} {bom.total_usd:8.2f}  "
        f"USD, estimates dated {bom_mod.PRICE_DATE}"
    )
    if bom.tbc:
        print(f"{len(bom.tbc)} part(s) still TBC: " + "; ".join(x.part for x in bom.tbc))
    return 0


def _tradestudy(args: argparse.Namespace) -> dict[str, Any]:
    cams, lenses, boards = ts.load_cameras(), ts.load_lenses(), ts.load_compute()
    combos = []
    for c in cams:
        for lr in lenses:
            s = Optics(c.sensor, lr.lens).summary(exposure_s=args.exposure_s)
            combos.append(
                {
                    k: s[k]
                    for k in (
                        "sensor",
                        "lens",
                        "hfov_deg",
                        "vfov_deg",
                        "ifov_arcsec",
                        "limiting_v_mag",
                        "stars_in_fov",
                        "lens_covers_sensor",
                    )
                }
            )
    return {
        "cameras": [{**asdict(c), "sensor": asdict(c.sensor)} for c in cams],
        "lenses": [{**asdict(lr), "lens": asdict(lr.lens)} for lr in lenses],
        "compute": [asdict(b) for b in boards],
        "combinations": combos,
        "compute_ranked": [b.name for b in ts.rank_compute(boards)],
        "exposure_s": args.exposure_s,
    }


def _tradestudy_text(rep: dict[str, Any]) -> str:
    out = ["cameras (paper Table 3)"]
    for c in rep["cameras"]:
        s = c["sensor"]
        out.append(
            f"  {s['name']:18s} {c['manufacturer']} {c['model']}: {c['resolution_mp']:g} MP, "
            f"{s['pixel_um']:g} um, {c['interface']}, {c['cost_usd']:g} USD"
        )
    out.append("lenses (paper Table 4)")
    for lr in rep["lenses"]:
        le = lr["lens"]
        out.append(
            f"  {le['name']:18s} {lr['model']}: {le['focal_mm']:g} mm f/{le['f_number']:g}, "
            f"{lr['mount']}"
        )
    out.append(f"camera x lens (limiting magnitude in {rep['exposure_s']:g} s, black sky, SNR 5)")
    for x in rep["combinations"]:
        out.append(
            f"  {x['sensor']:18s} + {x['lens']:20s} {x['hfov_deg']:6.2f} x "
            f'{x["vfov_deg"]:5.2f} deg, IFOV {x["ifov_arcsec"]:6.2f}", '
            f"V {x['limiting_v_mag']:.2f}, ~{x['stars_in_fov']:.0f} stars"
            + ("" if x["lens_covers_sensor"] != "False" else "; vignettes")
        )
    out.append("compute boards (paper Tables 5-7), ranked")
    boards = {b["name"]: b for b in rep["compute"]}
    for i, name in enumerate(rep["compute_ranked"], 1):
        b = boards[name]
        cost = (
            "unpublished"
            if b["cost_usd_max"] is None
            else f"{b['cost_usd_min']:g}-{b['cost_usd_max']:g} USD"
        )
        out.append(
            f"  {i}. {name:18s} {b['cpu']}; {b['ram']}; {b['power_w_min']:g}-"
            f"{b['power_w_max']:g} W; {cost}"
        )
    return "\n".join(out)


def _survey(args: argparse.Namespace) -> int:
    from horizon_nav.core.camera import paper_camera
    from horizon_nav.core.dem.site import load_site_terrain
    from horizon_nav.instrument.survey import survey_geometry

    la0, la1, lo0, lo1 = args.region
    lat_c, lon_c = 0.5 * (la0 + la1), 0.5 * (lo0 + lo1)
    half_diag_m = 0.5 * math.hypot(la1 - la0, (lo1 - lo0) * math.cos(math.radians(lat_c)))
    radius = half_diag_m * math.radians(1.0) * 1_737_400.0 + 150_000.0
    terrain = load_site_terrain([args.dem], lat_deg=lat_c, lon_deg=lon_c, radius_m=radius)
    res = survey_geometry(
        terrain,
        tuple(args.region),
        paper_camera(),
        sites=args.sites,
        pixel_noise_px=args.pixel_noise_px,
    )
    if args.json:
        print(json.dumps(asdict(res)))
    else:
        g = res.geometry
        print(f"sites            {res.sites} (median {res.median_points:.0f} horizon points)")
        print(f"range            median {g.range_m:.0f} m")
        print(f"geometry         G_lat {g.g_lateral:.3f}, G_depth {g.g_depth:.3f}")
        print(
            f"pixel noise only median horizontal {res.info_median_horizontal_m:.3f} m, "
            f"p95 {res.info_p95_horizontal_m:.3f} m (information matrix)"
        )
    return 0


def run(args: argparse.Namespace) -> int:
    if args.hw_command == "optics":
        rep = optics_report(args)
        print(json.dumps(rep) if args.json else _optics_text(rep))
        return 0
    if args.hw_command == "bom":
        return _bom_cmd(args)
    if args.hw_command == "tradestudy":
        rep = _tradestudy(args)
        print(json.dumps(rep) if args.json else _tradestudy_text(rep))
        return 0
    if args.hw_command == "survey":
        return _survey(args)
    raise ValueError(f"unknown hw command {args.hw_command!r}")
