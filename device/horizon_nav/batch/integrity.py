"""The integrity benchmark: does the fix's protection level bound its error in a world that is
not its own map? Many runs, each drawn from (seed, index), realistic by default.

A run (`run_one`):

1. **Truth and map.** The map is the DEM as given (``--map-dem`` replaces it). The truth is the
   DEM plus the relief it does not hold (`core.dem.relief`: fractal relief below the DEM's
   effective resolution, as rough as its own deviogram says, `core.dem.roughness`, at most the
   product's stated error, `core.dem.accuracy`; small craters on the Moon), or
   ``--truth-dem`` as given. Built once per worker from the seed: one world for every run.
2. **Site and view** as the batch: uniform in the region, 1.7 m above the truth, a level
   boresight at a uniform azimuth, ``observed_points`` across the image.
3. **Camera.** The fit is given the nominal `paper_camera`; the observed horizon is ray-traced
   on the truth with the focal length off by a draw from `core.camera_uncertainty`
   (calibration and thermal drift over the body's temperature span).
4. **Pixels.** Gaussian noise of a sigma drawn per run, uniform in ``pixel_noise_px`` (0.1-0.3
   px: what extraction reports on real images; it measures 0.03 px on clean renders,
   BENCHMARKS.md), and the fit is told that sigma (the extraction's own estimate).
5. **Attitude** from the real chain (`batch.attitude_chain`: stars, or the Sun and gravity,
   through a 3-5 s slew of 40-70 deg measured by the simulated IMU of the chosen profile);
   the fit gets `locate_bundle.attitude_fit_options(prior)` as the device does.
6. **Prior** as the batch: offset uniform in ±``perturb_m`` along the camera's x and z.
7. **The fit**: `core.locate_profile.locate_profile` on the map, TDLT.

8. **The retry** (``retry``, on by default): after a fault that facing elsewhere can cure
   (`core.integrity.FACE_AWAY_FAULTS`), a second press at the same site facing the heading the
   device would suggest (`core.planning.far_view` on the map, from the prior: the best
   predicted fix among the headings whose horizon is far enough for the map), with a new star
   image, slew and pixel noise; the same camera and prior. The run's record is the first
   press's, the second under ``retry``.

A run's integrity comes from ``fix.integrity`` when the fit sets it; until then the status is
``ok`` and the HPL ``sqrt(largest eigenvalue of the 2x2 covariance) * sqrt(-2 ln risk)``
(``integrity_source: covariance-only``). MI (misleading information): a usable fix (``ok``
or ``ambiguous``) whose horizontal error exceeds its HPL. Availability: the fraction of runs
with a usable fix; the rest are ``fault`` (the fit's integrity test refused it) or
``unavailable`` (no fix: a failed fit or solve, a failed attitude chain, no site).

``ideal`` is the paper's set-up: truth = map, the attitude exact (and held by the fit), the
focal length exact, 0.1 px. The ablation (`ABLATION`) switches the error sources on one after
another over the same runs.
"""

from __future__ import annotations

import math
from dataclasses import asdict, dataclass, replace
from typing import TYPE_CHECKING, Any, Literal

import numpy as np
from numpy.typing import NDArray

from horizon_nav.core.ekf.consistency import chi2_mean_bounds

if TYPE_CHECKING:
    from horizon_nav.batch.checkpoint import RunCheckpoint

F64 = NDArray[np.float64]
INTEGRITY_RISK = 1e-4
SITE_ATTEMPTS = 20
USABLE = ("ok", "ambiguous")
# (stage name, relief, attitude chain, focal error): each adds one source to the one before
ABLATION: tuple[tuple[str, bool, bool, bool], ...] = (
    ("pixel only", False, False, False),
    ("+ attitude chain", False, True, False),
    ("+ focal length", False, True, True),
    ("+ DEM relief (all)", True, True, True),
)


@dataclass(frozen=True)
class IntegrityConfig:
    """The benchmark's set-up (``config`` in the JSON). ``relief``, ``attitude_chain`` and
    ``focal`` switch those error sources (all on by default; `ideal` turns them off).
    ``retry`` (True): after a fault the device's guidance can cure (a near horizon, residuals
    the map cannot explain) the user presses again at the same site facing the heading the
    device suggests (the best predicted fix among the headings whose horizon is far enough for
    the map, from the prior), as the device asks. ``heading``: the first press faces the one
    the device suggests from its prior by the same rule (``advised``, the default: the
    heading advisor on, as shipped) or the drawn heading (``drawn``: the stars' azimuth,
    anywhere; the paper's set-up, `as_ideal`)."""

    dem: str
    region: tuple[float, float, float, float]
    runs: int
    body: Literal["moon", "earth"] = "moon"
    truth_dem: str | None = None
    map_dem: str | None = None
    imu: Literal["mems", "tactical"] = "mems"
    attitude: Literal["stars", "sun"] = "stars"
    ideal: bool = False
    seed: int = 0
    dem_product: str | None = None
    relief: bool = True
    relief_band: Literal["sub-resolution", "broadband"] = "sub-resolution"
    attitude_chain: bool = True
    focal: bool = True
    pixel_noise_px: tuple[float, float] = (0.1, 0.3)
    perturb_m: float = 500.0
    observed_points: int = 512
    height_above_ground_m: float = 1.7
    max_range_m: float = 150_000.0
    slew_s: tuple[float, float] = (3.0, 5.0)
    pitch_deg: tuple[float, float] = (40.0, 70.0)
    stage: str = "realistic"
    retry: bool = True
    heading: Literal["drawn", "advised"] = "advised"

    def __post_init__(self) -> None:
        la0, la1, lo0, lo1 = self.region
        if not (-90.0 <= la0 < la1 <= 90.0) or not lo0 < lo1:
            raise ValueError(
                f"--region LATMIN LATMAX LONMIN LONMAX must have LATMIN < LATMAX within ±90 and "
                f"LONMIN < LONMAX, got {self.region}"
            )
        if self.runs < 1:
            raise ValueError(f"--runs must be >= 1, got {self.runs}")
        if self.body not in ("moon", "earth"):
            raise ValueError(f"--body must be moon or earth, got {self.body!r}")
        if self.relief_band not in ("sub-resolution", "broadband"):
            raise ValueError(
                f"--relief must be sub-resolution or broadband, got {self.relief_band!r}"
            )
        if self.heading not in ("drawn", "advised"):
            raise ValueError(f"--heading must be drawn or advised, got {self.heading!r}")
        if self.attitude not in ("stars", "sun"):
            raise ValueError(f"--attitude must be stars or sun, got {self.attitude!r}")
        lo, hi = self.pixel_noise_px
        if not 0.0 <= lo <= hi:
            raise ValueError(f"pixel noise range must be 0 <= lo <= hi, got {self.pixel_noise_px}")

    @classmethod
    def from_json(cls, d: dict[str, Any]) -> IntegrityConfig:
        keys = {f for f in cls.__dataclass_fields__}
        kw = {k: v for k, v in d.items() if k in keys}
        for k in ("region", "pixel_noise_px", "slew_s", "pitch_deg"):
            if k in kw:
                kw[k] = tuple(kw[k])
        return cls(**kw)

    def to_json(self) -> dict[str, Any]:
        d = asdict(self)
        for k in ("region", "pixel_noise_px", "slew_s", "pitch_deg"):
            d[k] = list(d[k])
        return d

    def as_ideal(self) -> IntegrityConfig:
        """The paper's set-up (module docstring)."""
        return replace(
            self,
            ideal=True,
            relief=False,
            attitude_chain=False,
            focal=False,
            pixel_noise_px=(0.1, 0.1),
            truth_dem=None,
            stage="ideal",
            heading="drawn",
        )

    def ablation_stage(self, name: str, relief: bool, chain: bool, focal: bool) -> IntegrityConfig:
        """The realistic set-up with only these sources on (the realistic pixel noise always)."""
        return replace(
            self,
            ideal=False,
            relief=relief,
            attitude_chain=chain,
            focal=focal,
            pixel_noise_px=default_pixel_range(False),
            stage=name,
        )


def attitude_label(config: dict[str, Any]) -> str:
    """``attitude stars (mems)``, or ``attitude exact`` when the chain is off (ideal)."""
    if not config.get("attitude_chain", True):
        return "attitude exact"
    return f"attitude {config['attitude']} ({config['imu']})"


def default_pixel_range(ideal: bool) -> tuple[float, float]:
    return (0.1, 0.1) if ideal else (0.1, 0.3)


def hpl_from_covariance(cov_en_m2: F64, integrity_risk: float = INTEGRITY_RISK) -> float:
    """``sqrt(largest eigenvalue) * sqrt(-2 ln risk)``: the radius that holds a 2-D Gaussian
    error along its worst axis with probability ``1 - risk`` (a Rayleigh tail)."""
    lam = float(np.max(np.linalg.eigvalsh(0.5 * (cov_en_m2 + cov_en_m2.T))))
    return math.sqrt(max(lam, 0.0)) * math.sqrt(-2.0 * math.log(integrity_risk))


def summarise(records: list[dict[str, Any]]) -> dict[str, Any]:
    """The ``summary`` of the CLI contract over the first presses (errors, HPL and NEES over
    the usable fixes; ``mi_count`` counts the retries' too: every fix the device reports),
    the faults by kind with where their refused fixes were (``faults``), and under
    ``after_retry`` the same figures over each run's final press."""
    out = _summary(records)
    out["mi_count"] += sum(bool((r.get("retry") or {}).get("mi")) for r in records)
    out["faults"] = fault_tally(records)
    out["after_retry"] = after_retry(records)
    out["by_true_skyline"] = by_true_skyline(records)
    return out


def by_true_skyline(records: list[dict[str, Any]]) -> dict[str, Any]:
    """The first presses split by where the true skyline lay (``true_skyline_near``): a
    skyline of near ground the map does not hold (a rise tens of metres off) hides the map's
    horizon, and no fit can match it; the ``far`` figures are what the map can give."""
    out: dict[str, Any] = {}
    for name, flag in (("near", True), ("far", False)):
        rs = [r for r in records if r.get("true_skyline_near") is flag]
        if rs:
            s = _summary(rs)
            out[name] = {k: s[k] for k in ("runs", "availability", "mi_count",
                                           "median_horizontal_m", "p95_horizontal_m")}  # fmt: skip
    return out


def fault_tally(records: list[dict[str, Any]]) -> dict[str, Any]:
    """Per fault kind: how many, and the median and 90th percentile of the refused fix's
    error (``withheld_error_m``: a refusal of a fix metres from the truth lost a good one)."""
    out: dict[str, Any] = {}
    faults = [r for r in records if r["status"] == "fault"]
    for kind in sorted({str(r.get("fault")) for r in faults}):
        rs = [r for r in faults if str(r.get("fault")) == kind]
        w = [r["withheld_error_m"] for r in rs if r.get("withheld_error_m") is not None]
        out[kind] = {
            "count": len(rs),
            "withheld_median_m": float(np.median(w)) if w else None,
            "withheld_p90_m": float(np.percentile(w, 90)) if w else None,
        }
    return out


def after_retry(records: list[dict[str, Any]]) -> dict[str, Any]:
    """The figures over each run's last press (its retry when it had one)."""
    final = [r.get("retry") or r for r in records]
    s = _summary(final)
    return {
        "retried": sum(1 for r in records if r.get("retry") is not None),
        **{k: s[k] for k in ("availability", "mi_count", "fault_fraction", "median_horizontal_m",
                             "p95_horizontal_m", "median_hpl_m", "nees2_mean", "nees2_bounds")},
    }  # fmt: skip


def nees2_figures(records: list[dict[str, Any]], statuses: tuple[str, ...] = USABLE
                  ) -> tuple[float | None, float | None, float | None]:  # fmt: skip
    """(mean horizontal NEES, its 95 % bounds) over the runs of these statuses. An ambiguous
    fix's covariance holds its hypotheses' spread (a mixture, not a Gaussian), so ``("ok",)``
    is the figure that tests the unimodal claim."""
    nees = [r["nees2"] for r in records if r["status"] in statuses and r.get("nees2") is not None]
    if not nees:
        return None, None, None
    lo, hi = chi2_mean_bounds(2, len(nees))
    return float(np.mean(nees)), lo, hi


def _summary(records: list[dict[str, Any]]) -> dict[str, Any]:
    n = len(records)
    usable = [r for r in records if r["status"] in USABLE]
    h = [r["horizontal_error_m"] for r in usable]
    hpl = [r["hpl_m"] for r in usable if r["hpl_m"] is not None]
    nees, lo, hi = nees2_figures(records)
    nees_ok, lo_ok, hi_ok = nees2_figures(records, ("ok",))

    def frac(status: str) -> float:
        return sum(r["status"] == status for r in records) / n if n else math.nan

    return {
        "runs": n,
        "availability": len(usable) / n if n else math.nan,
        "mi_count": sum(bool(r["mi"]) for r in records),
        "ambiguous_fraction": frac("ambiguous"),
        "fault_fraction": frac("fault"),
        "unavailable_fraction": frac("unavailable"),
        "median_horizontal_m": float(np.median(h)) if h else None,
        "p95_horizontal_m": float(np.percentile(h, 95)) if h else None,
        "median_hpl_m": float(np.median(hpl)) if hpl else None,
        "nees2_mean": nees,
        "nees2_bounds": [lo, hi],
        "nees2_mean_ok": nees_ok,
        "nees2_bounds_ok": [lo_ok, hi_ok],
        "median_elapsed_s": float(np.median([r["elapsed_s"] for r in records])) if n else None,
        "integrity_sources": sorted({r["integrity_source"] for r in usable}),
    }


def run_integrity(
    config: IntegrityConfig,
    *,
    runs: int | None = None,
    workers: int = 1,
    scheduler: Any = None,
    progress: Any = None,
    checkpoint: RunCheckpoint | None = None,
) -> dict[str, Any]:
    """``{"config", "summary", "runs"}`` for the first ``runs`` (default all) runs; with a
    ``checkpoint`` the runs it holds are reused and each new one is added as it finishes."""
    from horizon_nav import __version__
    from horizon_nav.batch.integrity_run import run_one
    from horizon_nav.batch.parallel import map_runs

    n = config.runs if runs is None else runs
    cfg = config.to_json()
    done = None
    if checkpoint is not None:
        done = checkpoint.load()
        checkpoint.start(cfg)
    records = map_runs(
        run_one,
        cfg,
        n,
        workers=workers,
        scheduler=scheduler,
        progress=progress,
        done=done,
        on_record=None if checkpoint is None else checkpoint.append,
    )
    truth = next((r.pop("world") for r in records if "world" in r), None)
    return {
        "config": {
            **cfg,
            "software_version": __version__,
            "integrity_risk": INTEGRITY_RISK,
            "workers": workers if scheduler is None else None,
            "scheduler": None if scheduler is None else str(scheduler),
            "truth_terrain": truth,
            **realism_figures(config),
        },
        "summary": summarise(records),
        "runs": records,
    }


def realism_figures(config: IntegrityConfig) -> dict[str, Any]:
    """The figures the run set was drawn with (camera, DEM, fit options set), for the JSON."""
    import dataclasses

    from horizon_nav.core.camera_uncertainty import DEFAULT_CAMERA_UNCERTAINTY as CU
    from horizon_nav.core.dem.accuracy import guess_product

    try:
        acc: dict[str, Any] | str = dataclasses.asdict(
            guess_product(config.map_dem or config.dem, override=config.dem_product)
        )
    except ValueError as exc:
        acc = str(exc)
    return {
        "camera_uncertainty": {
            "focal_ppm": CU.focal_ppm,
            "thermal_ppm_per_k": CU.thermal_ppm_per_k,
            "temperature_span_k": CU.span_k(config.body),
            "focal_sigma_ppm": CU.focal_sigma_ppm(config.body),
            "source": CU.source,
        }
        if config.focal
        else None,
        "map_vertical_accuracy": acc,
        "fit_options_set": ["pixel_sigma_px"]
        + (
            ["attitude_covariance_rad2", "ambiguity_check", "ambiguity_starts"]
            if config.attitude_chain
            else []
        )
        + (["errors.dem_vertical_sigma_m"] if config.relief or config.truth_dem else [])
        + (["errors.focal_sigma_ppm"] if config.focal else []),
    }


def run_ablation(
    config: IntegrityConfig,
    *,
    runs: int,
    reuse: dict[str, Any] | None = None,
    workers: int = 1,
    scheduler: Any = None,
    progress: Any = None,
) -> list[dict[str, Any]]:
    """Each `ABLATION` stage over the first ``runs`` runs: ``{"stage", "summary"}``. ``reuse``:
    a realistic result already holding those runs (its first ``runs`` stand for the last)."""
    out = []
    for name, relief, chain, focal in ABLATION:
        cfg = config.ablation_stage(name, relief, chain, focal)
        if reuse is not None and (relief, chain, focal) == (True, True, True):
            recs = reuse["runs"][:runs]
        else:
            recs = run_integrity(
                cfg, runs=runs, workers=workers, scheduler=scheduler, progress=progress
            )["runs"]
        out.append(
            {
                "stage": name,
                "relief": relief,
                "attitude_chain": chain,
                "focal": focal,
                "summary": summarise(recs),
            }
        )
    return out
