"""The IMU section of BENCHMARKS.md: the shipped part (TDK ICM-42688-P model) from its sky
calibration to the attitude a press hands the fit.

1. **Sky calibration** (`batch.imu_calibration_mc`): simulated devices, one 10-image session
   each, on seeds the calibration was never tuned on; errors against the planted unit and
   the covariance's honesty (NEES).
2. **The attitude chain** (`batch.attitude_chain`): a unit drawn per run, sky-calibrated (its
   calibration drawn from a session's covariance) or not; on the Moon the star attitude carried
   through a 2-5 s slew to the horizon camera; on Earth by day the Sun-and-gravity attitude
   about the Sun line, split by the Sun's elevation (the advice threshold,
   `core.press_sun.SUN_HIGH_DEG`).
3. **Stars at the horizon** (`batch.horizon_stars`): the long exposure over sunlit terrain with
   the lens's glare; how often it gives an attitude.
"""

from __future__ import annotations

import math
from pathlib import Path
from typing import Any

import numpy as np
from tqdm import tqdm

from horizon_nav.batch.bench import GLD100, _commit, _data_dir, _machine
from horizon_nav.batch.bench_batch import replace_section

ARCSEC = math.pi / (180 * 3600)
EARTH_SITE = (34.3, -118.2)  # Big Tujunga


def _calibration_rows(runs: int, seed: int) -> dict[str, dict[str, Any]]:
    from horizon_nav.batch.imu_calibration_mc import one_run, summarise

    out = {}
    for body in ("moon", "earth"):
        rows = [one_run(seed + i, 10, "mems", body, "fast", None)
                for i in tqdm(range(runs), desc=f"calibration {body}", leave=False)]  # fmt: skip
        out[body] = summarise(rows)
    return out


def _chain_moon(n: int, calibrated: bool, seed: int) -> dict[str, Any]:
    """Star attitude carried to the horizon camera: error per axis and the prior's honesty."""
    from horizon_nav.batch.attitude_chain import ChainOptions, draw_attitude_chain
    from horizon_nav.core.camera import paper_camera
    from horizon_nav.core.frames import R_cam_from_enu, R_enu_from_body

    o = ChainOptions(imu="mems", calibrated=calibrated, slew_s=(2.0, 5.0))
    rng, cam = np.random.default_rng(seed), paper_camera()
    lat = math.radians(25.5)
    p = 1_737_400.0 * np.array([math.cos(lat), 0.0, math.sin(lat)])
    R_eb = R_enu_from_body(lat, 0.0)
    E, S, nees = [], [], []
    for _ in range(n):
        d = draw_attitude_chain(R_cam_from_enu(rng.uniform(0, 2 * math.pi), 0.0) @ R_eb, p, rng,
                                o, cam)  # fmt: skip
        if isinstance(d, str):
            continue
        P = d.prior.covariance_rad2
        E.append(np.abs(d.omega_rad) / ARCSEC)
        S.append(np.sqrt(np.diag(P)) / ARCSEC)
        nees.append(float(d.omega_rad @ np.linalg.solve(P, d.omega_rad)))
    e, s = np.array(E), np.array(S)
    return {
        "n": len(E),
        "median": np.median(e, 0).tolist(),
        "p95": np.percentile(e, 95, 0).tolist(),
        "sigma_median": np.median(s, 0).tolist(),
        "nees": float(np.mean(nees)),
        "beyond_3_sigma": float(np.mean(e > 3 * s)),
    }


def _chain_sun(n: int, calibrated: bool, seed: int, two_windows: bool = True) -> dict[str, Any]:
    """Sun-and-gravity attitude about the Sun line (the Sun near the boresight: camera z), the
    horizon image facing away from the Sun as the device asks (a turn of 100-180 deg)."""
    from horizon_nav.batch.attitude_chain import ChainOptions, draw_first_attitude, geodetic_up
    from horizon_nav.core.camera import paper_camera
    from horizon_nav.core.frames import R_cam_from_enu, R_enu_from_body
    from horizon_nav.core.press_sun import SUN_CLEARANCE_DEG, SUN_HIGH_DEG

    o = ChainOptions(
        imu="mems",
        source="sun",
        gravity_m_s2=9.80665,
        calibrated=calibrated,
        min_turn_deg=SUN_CLEARANCE_DEG,
        turn_deg=180.0,
        two_windows=two_windows,
    )
    rng, cam = np.random.default_rng(seed), paper_camera()
    up = geodetic_up(*EARTH_SITE)
    R_eb = R_enu_from_body(math.radians(EARTH_SITE[0]), math.radians(EARTH_SITE[1]))
    rows = []
    for _ in range(n):
        f = draw_first_attitude(R_cam_from_enu(rng.uniform(0, 2 * math.pi), 0.0) @ R_eb, up, rng,
                                o, cam)  # fmt: skip
        if isinstance(f, str):
            continue
        el = math.degrees(math.asin(float(np.clip(f.R_cam0_true[2] @ up, -1, 1))))
        e = f.error_rad
        rows.append((el, abs(e[2]) / ARCSEC, math.sqrt(f.covariance_rad2[2, 2]) / ARCSEC,
                     float(e @ np.linalg.solve(f.covariance_rad2, e))))  # fmt: skip
    a = np.array(rows)
    out: dict[str, Any] = {"n": len(rows), "nees": float(a[:, 3].mean())}
    for name, m in (("low", a[:, 0] <= SUN_HIGH_DEG), ("high", a[:, 0] > SUN_HIGH_DEG)):
        out[name] = {"n": int(m.sum()), "median": float(np.median(a[m, 1])),
                     "p95": float(np.percentile(a[m, 1], 95)),
                     "sigma_median": float(np.median(a[m, 2]))} if m.any() else None  # fmt: skip
    out["beyond_3_sigma"] = float(np.mean(a[:, 1] > 3 * a[:, 2]))
    return out


def run_imu_section(*, data_dir: Path | None, out: Path, calibration_runs: int = 30,
                    chain_runs: int = 300, horizon_views: int = 40) -> str:  # fmt: skip
    from horizon_nav.batch.horizon_stars import HorizonStarsConfig, run_horizon_stars
    from horizon_nav.commands.terrain_source import cache_dir

    cal = _calibration_rows(calibration_runs, seed=5000)
    moon = {c: _chain_moon(chain_runs, c, seed=21) for c in (True, False)}
    sun = {
        "sky-calibrated, both still windows (shipped)": _chain_sun(chain_runs, True, seed=22),
        "sky-calibrated, the first still window only": _chain_sun(chain_runs, True, seed=22,
                                                                  two_windows=False),
        "uncalibrated, both still windows": _chain_sun(chain_runs, False, seed=22),
    }  # fmt: skip
    dem = _data_dir(data_dir) / GLD100
    hs = run_horizon_stars(HorizonStarsConfig(dem=str(dem), runs=horizon_views, seed=1),
                           cache=cache_dir(), progress=True)["summary"]  # fmt: skip
    text = _format(cal, moon, sun, hs, calibration_runs, horizon_views)
    out.write_text(replace_section(out, "imu", text))
    return text


def _three(v: list[float], fmt: str = "{:.0f}") -> str:
    return " / ".join(fmt.format(x) for x in v)


def _format(cal: dict[str, Any], moon: dict[bool, Any], sun: dict[str, Any], hs: dict[str, Any],
            n_cal: int, n_views: int) -> str:  # fmt: skip
    lines = [
        "## IMU: the shipped part, calibrated on the sky",
        "",
        f"- machine: {_machine()}; commit {_commit()}",
        "- made by `make bench-imu` (`horizon-nav bench --imu`); the part: TDK ICM-42688-P "
        "as its datasheet describes it (`core.imu.errors`), one unit per simulated device",
        "",
        f"### Sky calibration ({n_cal} devices per body, 10 images each, seeds 5000+: not tuned "
        "on; `python -m horizon_nav.batch.imu_calibration_mc`)",
        "",
        "| body | calibrated | gyro matrix worst term median / 95 % / max | within 200 ppm | "
        'mount 95 % (camera x / y / z) | all axes within 20" | NEES gyro (6) / mount (3) | '
        "beyond 3 sigma | solve |",
        "|---|---|---|---|---|---|---|---|---|",
    ]
    for body, s in cal.items():
        k, m = s["gyro_matrix_worst_term_ppm"], s["mount_error_arcsec_per_axis"]
        lines.append(
            f"| {body} | {s['calibrated']}/{s['runs']} | {k['median']:.0f} / {k['p95']:.0f} / "
            f"{k['max']:.0f} ppm | {100 * s['gyro_within_goal']:.0f} % | "
            f'{_three(m["p95"], "{:.1f}")}" | {100 * s["mount_within_goal"]:.0f} % | '
            f"{s['mean_nees_gyro_matrix']:.1f} / {s['mean_nees_mount']:.1f} | "
            f"{100 * s['fraction_beyond_3_sigma']:.1f} % | {s['solve_s_median']:.1f} s |"
        )
    lines += ["", "Goals: gyro scale and misalignment <= 200 ppm, mounting <= 20\" from <= 10 "
              "images.", "", "### The attitude a press hands the fit (MEMS)", "",
              "| chain | IMU | error median (x / y / z) | 95 % | claimed sigma median | "
              "mean NEES (3) | beyond 3 sigma |", "|---|---|---|---|---|---|---|"]  # fmt: skip
    for c, r in moon.items():
        lines.append(
            f"| Moon: stars, 2-5 s slew to the horizon ({r['n']} runs) | "
            f'{"sky-calibrated" if c else "uncalibrated"} | {_three(r["median"])}" | '
            f'{_three(r["p95"])}" | {_three(r["sigma_median"])}" | {r["nees"]:.2f} | '
            f"{100 * r['beyond_3_sigma']:.1f} % |"
        )
    for label, r in sun.items():
        for part in ("low", "high"):
            p = r[part]
            if p is None:
                continue
            what = "Sun <= 60 deg up" if part == "low" else "Sun > 60 deg up"
            lines.append(
                f"| Earth by day: about the Sun line, {what} ({p['n']} runs) | "
                f'{label} | {p["median"]:.0f}" | '
                f'{p["p95"]:.0f}" | {p["sigma_median"]:.0f}" | {r["nees"]:.2f} (all) | '
                f"{100 * r['beyond_3_sigma']:.1f} % (all) |"
            )
    lines += [
        "",
        'Goal: Earth by day <= 120" about the Sun line after calibration. From the first still '
        "window alone what is left after calibration is the accelerometer's bias that changes "
        "at every power-on (1 mg repeatability, twice: the session's and the press's; a 1 mg "
        'tilt is 206"). The device faces away from the Sun for the horizon image (a turn of '
        "100-180 deg in azimuth) and holds still again there: gravity turns with the world and "
        "the bias with the device, so the two windows separate them (`core.sun.two_window`); "
        "what is left is the gyro's error of the turn and the accelerometer matrix's residual.",
    ]
    lines += _horizon_lines(hs, n_views)
    return "\n".join(lines)


def _horizon_lines(hs: dict[str, Any], n_views: int) -> list[str]:
    e = hs.get("error_arcsec") or {}
    errs = "; ".join(
        f"{a}: median {v['median']:.1f}\", 95 % {v['p95']:.1f}\"" for a, v in e.items()
        if v.get("median") is not None
    ) or "no attitude to measure"  # fmt: skip
    fails = ", ".join(f"{k} {v}" for k, v in hs["failures"].items()) or "none"
    return [
        "",
        f"### Stars at the horizon ({n_views} lunar views on GLD100, Sun 5-60 deg up, long "
        "exposure with the lens's glare: 2 % veiling glare, 1 % PSF wing; "
        "`python -m horizon_nav.batch.horizon_stars`)",
        "",
        f"- views with an attitude: {hs['with_attitude']}/{hs['runs']}; failures: {fails}",
        f"- attitude error when used: {errs}",
        "",
        "Goal: <= 10\" about each axis when used. The sunlit terrain's glare makes the "
        "auto-exposure cut the long exposure to about a millisecond, and the stars above the "
        "skyline drown (`horizon-nav hw optics` gives the limiting magnitude against that "
        "background); with dark terrain in view (night, earthshine) the solve works "
        "(tests/core/test_horizon_stars.py). The press keeps the gyro chain.",
    ]
