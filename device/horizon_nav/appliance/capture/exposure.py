"""Auto-exposure for the two images, as pure decisions on a frame's statistics.

Stars: enough compact peaks above the background, few saturated pixels (a few saturated
bright stars are fine: their centroids are down-weighted). Too few: lengthen the exposure
(then raise the gain); a saturated background means the Sun, the Earth or lit terrain is in
view, which no exposure fixes at the longest end. Horizon: the lit terrain's 99th percentile
near half the full scale, so the skyline edge is neither clipped nor lost in the noise.
"""

from __future__ import annotations

from dataclasses import dataclass
from typing import Literal

import cv2
import numpy as np
from numpy.typing import NDArray

from horizon_nav.appliance.capture.model import FrameStats


@dataclass(frozen=True)
class ExposureOptions:
    """Limits and targets. Star: ``star_exposure_s`` first, within ``star_exposure_range_s``,
    gains up to ``max_gain``, at least ``min_star_candidates`` peaks, at most
    ``max_star_saturated`` of the pixels clipped. Horizon: ``horizon_exposure_s`` first,
    within ``horizon_exposure_range_s``, p99 within ``horizon_p99_window`` of full scale
    (target its centre), ``dark_fraction``: p99 below this at the longest exposure means
    no lit terrain. ``max_tries`` per image."""

    star_exposure_s: float = 0.2
    star_exposure_range_s: tuple[float, float] = (0.01, 2.0)
    star_gain: float = 1.0
    max_gain: float = 16.0
    min_star_candidates: int = 12
    max_star_saturated: float = 0.002
    horizon_exposure_s: float = 0.01
    horizon_exposure_range_s: tuple[float, float] = (1e-4, 0.5)
    horizon_gain: float = 1.0
    horizon_p99_window: tuple[float, float] = (0.25, 0.85)
    max_horizon_saturated: float = 0.02
    dark_fraction: float = 0.05
    max_tries: int = 5


@dataclass(frozen=True)
class ExposureDecision:
    action: Literal["ok", "retry", "fail"]
    exposure_s: float
    gain: float
    reason: str | None = None


def frame_stats(image: NDArray[np.uint16], *, saturated_dn: int = 65535) -> FrameStats:
    """The statistics the policies decide on, in a few milliseconds for a 1024^2 frame."""
    img = np.asarray(image)
    if img.ndim != 2 or img.size == 0:
        raise ValueError(f"frame must be a non-empty 2-D image, got shape {img.shape}")
    flat = img.ravel()
    sample = flat[:: max(1, flat.size // 262_144)].astype(np.float64)
    p50, p99, p999 = np.percentile(sample, [50.0, 99.0, 99.9])
    mad = float(np.median(np.abs(sample - p50)))
    noise = max(1.4826 * mad, 1.0)
    saturated = float(np.count_nonzero(flat >= saturated_dn)) / flat.size
    # Star candidates: connected blobs above background + 8 sigma, no larger than a star.
    mask = (img.astype(np.float32) > p50 + 8.0 * noise).astype(np.uint8)
    n, _labels, stats, _c = cv2.connectedComponentsWithStats(mask, connectivity=8)
    areas = stats[1:, cv2.CC_STAT_AREA] if n > 1 else np.zeros(0)
    compact = int(np.count_nonzero((areas >= 2) & (areas <= 400)))
    return FrameStats(
        p999_dn=float(p999),
        p99_dn=float(p99),
        saturated_fraction=saturated,
        background_dn=float(p50),
        noise_dn=noise,
        star_candidates=compact,
        full_scale_dn=float(saturated_dn),
    )


def next_star_exposure(
    stats: FrameStats, *, exposure_s: float, gain: float, tries: int, options: ExposureOptions
) -> ExposureDecision:
    """Decide on a star frame taken at ``exposure_s`` / ``gain`` (``tries`` so far, 1-based)."""
    o = options
    lo, hi = o.star_exposure_range_s
    if stats.saturated_fraction > o.max_star_saturated:
        if exposure_s <= lo * 1.0001 or tries >= o.max_tries:
            return ExposureDecision(
                "fail",
                exposure_s,
                gain,
                (
                    f"the star image is saturated ({100 * stats.saturated_fraction:.1f} % of the "
                    "pixels) even at the shortest exposure: the Sun, the Earth or lit terrain is "
                    "in view; point at dark sky and press again"
                ),
            )
        return ExposureDecision("retry", max(lo, exposure_s / 4.0), max(1.0, gain / 2.0))
    if stats.star_candidates >= o.min_star_candidates:
        return ExposureDecision("ok", exposure_s, gain)
    if tries >= o.max_tries or (exposure_s >= hi * 0.9999 and gain >= o.max_gain * 0.9999):
        return ExposureDecision(
            "fail",
            exposure_s,
            gain,
            (
                f"only {stats.star_candidates} star candidates at {exposure_s:g} s, gain {gain:g} "
                f"(need {o.min_star_candidates}): is the lens cap on or the lens dewed? Point at "
                "clear sky away from the Sun and the Earth and press again"
            ),
        )
    if exposure_s < hi * 0.9999:
        return ExposureDecision("retry", min(hi, exposure_s * 3.0), gain)
    return ExposureDecision("retry", exposure_s, min(o.max_gain, gain * 2.0))


def next_horizon_exposure(
    stats: FrameStats, *, exposure_s: float, gain: float, tries: int, options: ExposureOptions
) -> ExposureDecision:
    """Decide on a horizon frame (lit terrain below a dark sky)."""
    o = options
    lo, hi = o.horizon_exposure_range_s
    w_lo, w_hi = o.horizon_p99_window
    level = stats.p99_dn / stats.full_scale_dn
    if w_lo <= level <= w_hi and stats.saturated_fraction <= o.max_horizon_saturated:
        return ExposureDecision("ok", exposure_s, gain)
    if level < o.dark_fraction and exposure_s >= hi * 0.9999:
        return ExposureDecision(
            "fail",
            exposure_s,
            gain,
            (
                "no lit terrain in the horizon image even at the longest exposure: the slopes in "
                "view are in shadow (face away from the Sun) or the camera points at the sky; "
                "aim at the horizon with the Sun behind you and press again"
            ),
        )
    if tries >= o.max_tries:
        # Usable even if not ideal: extraction copes with a dim or partly clipped image.
        return ExposureDecision(
            "ok",
            exposure_s,
            gain,
            f"exposure not converged after {tries} tries (p99 at "
            f"{100 * level:.0f} % of full scale)",
        )
    target = 0.5 * (w_lo + w_hi)
    scale = target / max(level, 1e-3)
    if stats.saturated_fraction > o.max_horizon_saturated:
        scale = min(scale, 0.5)
    return ExposureDecision("retry", float(np.clip(exposure_s * scale, lo, hi)), gain)
