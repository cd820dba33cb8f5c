"""Rays: the first terrain hit of a ray, and the paper's upper/lower-ray bisection."""

from __future__ import annotations

import math

import numpy as np
from numba import njit

from horizon_nav.core.kernels.common import (
    INF,
    MAX_LEVEL,
    NAN,
    geodetic,
    marching_kernel,
)
from horizon_nav.core.kernels.terrain import (
    bound_segment,
    bound_track,
    covered_at,
    height_at,
    segment_min_clearance,
)


@njit(cache=True, inline="always")
def ray_height(O, d, t, refraction_k, a, e2):  # type: ignore[no-untyped-def]
    """(lat, lon, height) of the ray point at distance t, bent down by refraction."""
    lat, lon, h = geodetic(O[0] + t * d[0], O[1] + t * d[1], O[2] + t * d[2], a, e2)
    return lat, lon, h - refraction_k * t * t / (2.0 * a)


@njit(cache=True, inline="always")
def clearance(O, d, t, refraction_k, a, e2, T):  # type: ignore[no-untyped-def]
    """Ray height above the terrain at distance t (+inf over a hole, NaN outside)."""
    la, lo, hr = ray_height(O, d, t, refraction_k, a, e2)
    ht, _cov = height_at(la, lo, T)
    if ht != ht:
        return INF
    return hr - ht


@marching_kernel
def first_hit(O, d, step_m, max_range_m, refraction_k, substeps, T):  # type: ignore[no-untyped-def]
    """First intersection of the ray O + t d (t in (0, max_range]) with the terrain.

    Returns (status, t): status 1 hit, 0 miss within range, -1 left the coverage first.
    Samples lie on the grid t_k = k step_m (the last at max_range_m); a block of 2^level
    steps is skipped when the ray's lowest point over it clears the terrain bound.
    """
    body = T[6]
    a = body[0]
    e2 = body[1]
    bend = refraction_k / (2.0 * a)  # refraction lowers the ray by bend t^2
    kmax = max(math.ceil((max_range_m - 1e-9) / step_m), 0)
    t_perigee = -(O[0] * d[0] + O[1] * d[1] + O[2] * d[2])
    # The block start (t, lat, lon, height without refraction): the last block's end. The
    # last tested block end is kept too: it is sampled again when that block fails.
    t = 0.0
    la0, lo0, h0 = ray_height(O, d, 0.0, 0.0, a, e2)
    k_end = -1
    la_end = lo_end = h_end = NAN
    k = 0
    level = 0
    streak = 0
    # Fine steps left before the next block test, and the length of the next run: a ray
    # close to the terrain fails 2-step block after block, so the runs double (to 16).
    run_left = 1
    run = 1
    while k < kmax:
        k1 = min(k + (1 << level), kmax)
        t1 = min(k1 * step_m, max_range_m)
        if k1 != k_end:
            la1, lo1, h1 = ray_height(O, d, t1, 0.0, a, e2)
            if level > 0:
                la_end, lo_end, h_end, k_end = la1, lo1, h1, k1
        else:
            la1, lo1, h1 = la_end, lo_end, h_end
        if level > 0:
            # The height above a sphere (or any convex surface) along a line is convex: its
            # minimum over the block is at an end or at the perigee. On an ellipsoid the
            # middle sample and a margin also cover the one-step geodetic's error.
            hmin = min(h0, h1)
            if e2 != 0.0:
                _la, _lo, hm = ray_height(O, d, 0.5 * (t + t1), 0.0, a, e2)
                hmin = min(hmin, hm)
            if t < t_perigee < t1:
                _la, _lo, hp = ray_height(O, d, t_perigee, 0.0, a, e2)
                hmin = min(hmin, hp)
            if e2 != 0.0:
                hmin -= 0.5 + e2 * (t1 - t) ** 2 / (2.0 * a)
            hmin -= bend * t1 * t1
            # The footprint's arc: chord over the smallest radius it can have (< 5% below a).
            H = bound_track(la0, lo0, la1, lo1, (t1 - t) / (0.95 * a), T)
            if hmin > H and covered_at(la1, lo1, T):
                t = t1
                k = k1
                la0, lo0, h0 = la1, lo1, h1
                run = 1
                streak += 1
                if streak >= 2:
                    level = min(level + 1, MAX_LEVEL)
                    streak = 0
                continue
            level -= 1
            streak = 0
            if level == 0:
                run_left = run
                run = min(2 * run, 16)
            continue
        hr = h1 - bend * t1 * t1
        ht, cov = height_at(la1, lo1, T)
        if not cov:
            return -1, t
        hit = ht == ht and hr <= ht
        if not hit and substeps > 1:
            # The bilinear surface can poke up between two samples (a grazing ray over a
            # crest): if the pixel-level bound allows it, look between them too.
            hr0 = h0 - bend * t * t
            if min(hr0, hr) <= bound_segment(la0, lo0, la1, lo1, T):
                # The ray's height over the step sags below the chord by under a millimetre
                # (its curvature): that slack makes a touch count.
                slack = (t1 - t) ** 2 * (1.0 / (8.0 * a) + bend) + 1e-4
                g, u = segment_min_clearance(la0, lo0, la1, lo1, hr0, hr, T)
                if g == g:
                    if g <= slack:
                        t1 = t + u * (t1 - t)
                        hit = True
                else:
                    for m in range(1, substeps):
                        tm = t + (t1 - t) * m / substeps
                        if clearance(O, d, tm, refraction_k, a, e2, T) <= 0.0:
                            t1 = tm
                            hit = True
                            break
        if hit:
            # Bracketed between t (above) and t1 (below): refine the crossing.
            ta = t
            tb = t1
            for _ in range(30):
                tm = 0.5 * (ta + tb)
                la, lo, hr = ray_height(O, d, tm, refraction_k, a, e2)
                ht, cov = height_at(la, lo, T)
                if ht == ht and hr <= ht:
                    tb = tm
                else:
                    ta = tm
                if tb - ta < 1e-3:
                    break
            return 1, tb
        t = t1
        k = k1
        la0, lo0, h0 = la1, lo1, h1
        run_left -= 1
        level = 0 if run_left > 0 else 1
        streak = 0
    return 0, max_range_m


@njit(cache=True, inline="always")
def set_direction(d, el, Hd, U):  # type: ignore[no-untyped-def]
    """d <- the unit direction at elevation el in the vertical plane of Hd."""
    c = math.cos(el)
    s = math.sin(el)
    d[0] = c * Hd[0] + s * U[0]
    d[1] = c * Hd[1] + s * U[1]
    d[2] = c * Hd[2] + s * U[2]


@njit(cache=True, error_model="numpy")
def bisect_kernel(
    O,
    U,
    Hs,
    el0,
    half_angle,
    step_m,
    max_range_m,
    refraction_k,
    substeps,
    atol_m,
    rtol,
    max_iter,
    T,
):  # type: ignore[no-untyped-def]
    """The paper's bisection between a missing "upper" and a hitting "lower" ray.

    Hs: (N, 3) unit horizontal directions; el0: (N,) starting elevations (the observed rays).
    The rays are rotated in the vertical plane through the body centre, away from it (upper)
    and towards it (lower), by half_angle, widened until they bracket the horizon.
    Returns (N, 7): elevation of the final lower ray, hit distance, hit point x, y, z,
    iterations, status (0 ok, 1 no bracket: nothing hit down to -89 deg, 2 upper never misses,
    3 not converged).

    Warm start: when the previous direction is close, the bracket is centred on the horizon
    extrapolated from the last two points, half as wide as the last change or the last
    tolerance (neighbouring horizons are alike). Every bracket is verified by tracing both
    rays, so the result does not depend on the start; a ray that lands on the wrong side
    replaces the bracket end on that side, and the bracket widens by doubling from there.
    """
    n = Hs.shape[0]
    out = np.full((n, 7), NAN)
    lim = math.radians(89.0)
    d = np.empty(3)
    # The last two points' horizon elevations (NaN: none) and the last hit distance.
    prev = prev2 = t_prev = NAN
    for i in range(n):
        Hd = Hs[i]
        dot = Hs[i - 1, 0] * Hd[0] + Hs[i - 1, 1] * Hd[1] + Hs[i - 1, 2] * Hd[2] if i > 0 else 0.0
        close = dot > 0.9994
        warm = close and prev == prev
        if warm:
            slope = prev - prev2 if prev2 == prev2 else 0.0
            centre = prev + slope
            tol = (atol_m + rtol * t_prev) / t_prev
            h = min(max(0.5 * abs(slope), 0.5 * tol, 1e-7), half_angle)
        else:
            centre = el0[i]
            h = half_angle
        status = 0
        # Upper ray: widen upwards until it misses. When warm, each hitting one is kept as the
        # lower ray and each missing lower ray below as the upper one. (Not when cold: the
        # stopping rule is in metres at the lower ray's hit, so a different bracket can stop
        # elsewhere within tolerance, and cold starts reproduce the plain method exactly.)
        have_lo = False
        lo = t_lo = NAN
        du = h
        up = min(centre + du, lim)
        while True:
            set_direction(d, up, Hd, U)
            st, t = first_hit(O, d, step_m, max_range_m, refraction_k, substeps, T)
            if st != 1:
                break
            if warm:
                have_lo = True
                lo = up
                t_lo = t
            if up >= lim:
                break
            du *= 2.0
            up = min(centre + du, lim)
        if st == 1:
            out[i, 6] = 2.0
            prev = prev2 = NAN
            continue
        # Lower ray: widen downwards until it hits.
        dl = h
        while not have_lo:
            lo = max(centre - dl, -lim)
            set_direction(d, lo, Hd, U)
            st, t_lo = first_hit(O, d, step_m, max_range_m, refraction_k, substeps, T)
            if st == 1:
                have_lo = True
                break
            if lo <= -lim:
                break
            if warm:
                up = lo
            dl *= 2.0
        if not have_lo:
            out[i, 6] = 1.0
            prev = prev2 = NAN
            continue
        it = 0
        while (up - lo) * t_lo > atol_m + rtol * t_lo:
            if it >= max_iter:
                status = 3
                break
            mid = 0.5 * (up + lo)
            set_direction(d, mid, Hd, U)
            st, tm = first_hit(O, d, step_m, max_range_m, refraction_k, substeps, T)
            if st == 1:
                lo = mid
                t_lo = tm
            else:
                up = mid
            it += 1
        prev2 = prev
        prev = lo
        t_prev = t_lo
        set_direction(d, lo, Hd, U)
        out[i, 0] = lo
        out[i, 1] = t_lo
        out[i, 2] = O[0] + t_lo * d[0]
        out[i, 3] = O[1] + t_lo * d[1]
        out[i, 4] = O[2] + t_lo * d[2]
        out[i, 5] = it
        out[i, 6] = status
    return out
