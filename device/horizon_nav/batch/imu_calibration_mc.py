"""Monte Carlo of the IMU's sky calibration: does it recover the planted unit, and is its
covariance honest?

Each run is one simulated device (`ImuUnitErrors.for_device` of the run's seed: its own scale,
cross-axis, g-sensitivity, accelerometer and mount errors) calibrated by one simulated session
(`sim.imu_calibration_session`, ``images`` orientations, star attitudes drawn with the
paper camera's Wahba covariance, or rendered and solved with ``--stars render``) and compared
with its truth in the calibration's gauge. Reported: the worst gyro-matrix term (ppm) and the
mount error about each camera axis (arcsec) against the goals (200 ppm, 20 arcsec), the
accelerometer bias error (mg), and the covariance's honesty: NEES of the gyro matrix's six
independent terms and of the mount (their means should be near 6 and 3), and the fraction of
single terms beyond 3 sigma (0.27 % expected).

    uv run python -m horizon_nav.batch.imu_calibration_mc --runs 50 --json out.json
"""

from __future__ import annotations

import argparse
import json
import sys
import time
from pathlib import Path
from typing import Any

import numpy as np
from tqdm import tqdm

GOAL_GYRO_PPM = 200.0
GOAL_MOUNT_ARCSEC = 20.0
_SYM = (0, 4, 8, 1, 2, 5)  # K's independent terms (row-major indices; K is symmetric)


def one_run(seed: int, images: int, profile: str, body: str, stars: str,
            cache_dir: Path | None) -> dict[str, Any]:  # fmt: skip
    """One device, one session: the errors against the truth and their NEES."""
    from horizon_nav.core.imu.sky_calibration import SkyCalibration, calibrate_on_sky, so3_log
    from horizon_nav.sim.imu import PROFILES, ImuUnitErrors
    from horizon_nav.sim.imu_calibration_session import (
        SessionSimOptions,
        simulate_calibration_session,
    )

    unit = ImuUnitErrors.for_device(PROFILES[profile], seed)
    options = SessionSimOptions(n_images=images, imu_profile=profile, body=body, stars=stars)
    sim = simulate_calibration_session(options, rng=np.random.default_rng([seed, 2]), unit=unit,
                                       cache_dir=cache_dir)  # fmt: skip
    t0 = time.perf_counter()
    out = calibrate_on_sky(sim.session)
    elapsed = time.perf_counter() - t0
    if not isinstance(out, SkyCalibration):
        return {"seed": seed, "ok": False, "reason": out.reason, "solve_s": elapsed}
    cal, eq = out.calibration, sim.truth.equivalent()
    dK = (cal.gyro_matrix - eq["K"]).reshape(9)[list(_SYM)]
    PK = cal.gyro_matrix_covariance[np.ix_(_SYM, _SYM)]
    e_mount = so3_log(cal.R_imu_from_cam.T @ eq["R_imu_from_cam"])
    Pm = cal.mount_covariance_rad2
    db = cal.accel_bias_m_s2 - eq["b_a"]
    z = np.concatenate((dK / np.sqrt(np.diag(PK)), e_mount / np.sqrt(np.diag(Pm))))
    return {
        "seed": seed,
        "ok": True,
        "solve_s": elapsed,
        "gyro_matrix_error_max_ppm": float(np.abs(dK).max() * 1e6),
        "gyro_matrix_sigma_max_ppm": float(np.sqrt(np.diag(PK)).max() * 1e6),
        "mount_error_arcsec": (np.degrees(e_mount) * 3600.0).tolist(),
        "mount_sigma_arcsec": (np.degrees(np.sqrt(np.diag(Pm))) * 3600.0).tolist(),
        "accel_bias_error_mg": (db / 9.80665 * 1e3).tolist(),
        "nees_gyro_matrix": float(dK @ np.linalg.solve(PK, dK)),
        "nees_mount": float(e_mount @ np.linalg.solve(Pm, e_mount)),
        "beyond_3_sigma": int(np.sum(np.abs(z) > 3.0)),
        "terms": int(z.size),
        "dropped": list(out.dropped),
    }


def summarise(rows: list[dict[str, Any]]) -> dict[str, Any]:
    ok = [r for r in rows if r["ok"]]
    if not ok:
        return {"runs": len(rows), "calibrated": 0}
    k = np.array([r["gyro_matrix_error_max_ppm"] for r in ok])
    m = np.abs(np.array([r["mount_error_arcsec"] for r in ok]))
    ab = np.abs(np.array([r["accel_bias_error_mg"] for r in ok]))
    return {
        "runs": len(rows),
        "calibrated": len(ok),
        "gyro_matrix_worst_term_ppm": {"median": float(np.median(k)),
                                       "p95": float(np.percentile(k, 95)), "max": float(k.max())},
        "gyro_within_goal": float(np.mean(k <= GOAL_GYRO_PPM)),
        "mount_error_arcsec_per_axis": {"median": np.median(m, axis=0).tolist(),
                                        "p95": np.percentile(m, 95, axis=0).tolist(),
                                        "max": m.max(axis=0).tolist()},
        "mount_within_goal": float(np.mean(m.max(axis=1) <= GOAL_MOUNT_ARCSEC)),
        "accel_bias_error_mg_p95": np.percentile(ab, 95, axis=0).tolist(),
        "mean_nees_gyro_matrix": float(np.mean([r["nees_gyro_matrix"] for r in ok])),
        "mean_nees_mount": float(np.mean([r["nees_mount"] for r in ok])),
        "fraction_beyond_3_sigma": sum(r["beyond_3_sigma"] for r in ok)
        / sum(r["terms"] for r in ok),
        "solve_s_median": float(np.median([r["solve_s"] for r in ok])),
        "failures": [r["reason"] for r in rows if not r["ok"]],
    }  # fmt: skip


def _text(s: dict[str, Any], args: argparse.Namespace) -> str:
    if not s.get("calibrated"):
        return f"{s['runs']} sessions, none calibrated"
    k, m = s["gyro_matrix_worst_term_ppm"], s["mount_error_arcsec_per_axis"]

    def fmt3(v: list[float]) -> str:
        return " / ".join(f"{x:.1f}" for x in v)

    return "\n".join([
        f"{s['calibrated']}/{s['runs']} sessions calibrated ({args.images} images, "
        f"{args.imu}, {args.body}, stars {args.stars})",
        f"gyro matrix worst term  median {k['median']:.0f}, 95 % {k['p95']:.0f}, max "
        f"{k['max']:.0f} ppm; within {GOAL_GYRO_PPM:.0f} ppm: {100 * s['gyro_within_goal']:.0f} %",
        f"mount (camera x/y/z)    median {fmt3(m['median'])}, 95 % {fmt3(m['p95'])} arcsec; "
        f"all axes within {GOAL_MOUNT_ARCSEC:.0f}\": {100 * s['mount_within_goal']:.0f} %",
        f"accel bias 95 %         {fmt3(s['accel_bias_error_mg_p95'])} mg",
        f"honesty                 mean NEES gyro {s['mean_nees_gyro_matrix']:.1f} (6), mount "
        f"{s['mean_nees_mount']:.1f} (3); beyond 3 sigma "
        f"{100 * s['fraction_beyond_3_sigma']:.1f} % (0.3 %)",
        f"solve                   {s['solve_s_median']:.1f} s median",
    ])  # fmt: skip


def main(argv: list[str] | None = None) -> int:
    p = argparse.ArgumentParser(
        prog="python -m horizon_nav.batch.imu_calibration_mc",
        description=__doc__.split("\n\n")[0] if __doc__ else None,
        epilog="example: python -m horizon_nav.batch.imu_calibration_mc --runs 50 "
        "--images 10 --json /tmp/cal_mc.json",
    )
    p.add_argument("--runs", type=int, default=50, help="devices (one session each)")
    p.add_argument("--seed", type=int, default=1000, help="the first device's seed")
    p.add_argument("--images", type=int, default=10, help="orientations per session")
    p.add_argument("--imu", choices=["mems", "tactical"], default="mems")
    p.add_argument("--body", choices=["moon", "earth"], default="moon")
    p.add_argument("--stars", choices=["fast", "render"], default="fast")
    p.add_argument("--json", type=Path, metavar="FILE", help="rows and summary")
    args = p.parse_args(argv)
    cache = None
    if args.stars == "render":
        from horizon_nav.commands.terrain_source import cache_dir

        cache = cache_dir()
    rows = [one_run(args.seed + i, args.images, args.imu, args.body, args.stars, cache)
            for i in tqdm(range(args.runs), desc="sessions", unit="run",
                          disable=not sys.stderr.isatty())]  # fmt: skip
    s = summarise(rows)
    print(_text(s, args))
    if args.json is not None:
        args.json.write_text(json.dumps({"summary": s, "rows": rows}, indent=1) + "\n")
    return 0


if __name__ == "__main__":
    sys.exit(main())
