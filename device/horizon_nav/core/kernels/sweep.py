"""The sweep: the highest terrain elevation along each azimuth (with the crest search)."""

from __future__ import annotations

import math

import numpy as np
from numba import njit

from horizon_nav.core.kernels.common import (
    ELLIPSOID_DEFLECTION,
    INF,
    MAX_LEVEL,
    NAN,
    ellipsoid_normal,
    latlon_shift,
    marching_kernel,
    surface_latlon,
)
from horizon_nav.core.kernels.pixel_line import (
    GOLDEN,
    GOLDEN_ITERATIONS,
    cell_tan_at,
    crest_on_line,
    golden_on_line,
    pulled_back_point,
    stretch_line,
    tan_elevation,
)
from horizon_nav.core.kernels.terrain import (
    bound_track,
    covered_at,
    height_at,
    segment_max_height,
)

TR_PHI, TR_COS, TR_SIN, TR_TAG, TR_LAT, TR_LON, TR_RAD = range(7)
# Beyond this range one pull-back step of `sweep_point_ellipsoid` leaves under 0.1 urad
# (its error is about 2 mm at 1-2 km heights; the refinement round the best takes two).
ONE_PULLBACK_STEP_BEYOND_M = 20_000.0


@marching_kernel
def sweep_point_ellipsoid(ux, uy, uz, lat, lon, r, N, steps, T):  # type: ignore[no-untyped-def]
    """sweep_point on an ellipsoid (kept out of line: the sphere path stays small).

    Heights lie along the normal, which leaves the vertical plane by up to 0.19 deg: the
    terrain seen in the plane stands where the pulled-back direction u - e N meets the
    surface, e the point's offset from the plane over its radius (one fixed-point step from
    the height straight below). The pull-back (a few metres) moves lat/lon, the surface
    radius and the normal to first order, so no surface point is recomputed.
    """
    body = T[6]
    e2 = body[1]
    h, cov = height_at(lat, lon, T)
    if not cov or h != h:
        return cov, False, NAN, NAN, NAN
    nx, ny, nz = ellipsoid_normal(ux, uy, uz, e2)
    px = r * ux + h * nx
    py = r * uy + h * ny
    pz = r * uz + h * nz
    ge = (nx * N[0] + ny * N[1] + nz * N[2]) / math.sqrt(px * px + py * py + pz * pz)
    dlat, dlon = latlon_shift(ux, uy, uz, N[0], N[1], N[2], e2)
    # Fixed-point steps: each leaves about slope x deflection (~3e-3) of the last one's
    # error: millimetres after one at 1-2 km heights (20" at 100 m), micrometres after two.
    # ``steps``: two near the observer, one where millimetres are below 0.1 urad.
    for _ in range(steps):
        e = h * ge
        h, cov = height_at(lat + e * dlat, lon + e * dlon, T)
        if not cov or h != h:
            return cov, False, NAN, NAN, NAN
    px, py, pz = pulled_back_point(ux, uy, uz, r, e, h, N, body[0], e2)
    return True, True, px, py, pz


@njit(cache=True, inline="always")
def sweep_point(c, s, lat, lon, r, U, D, N, T):  # type: ignore[no-untyped-def]
    """Terrain point in the vertical plane (U, D) through O, at central angle phi.

    c, s: cos and sin of phi; lat, lon, r: of the reference-surface point there (from
    surface_latlon; the march has them already). Returns (covered, has_height, x, y, z).
    """
    body = T[6]
    a = body[0]
    ux = c * U[0] + s * D[0]
    uy = c * U[1] + s * D[1]
    uz = c * U[2] + s * D[2]
    if body[1] != 0.0:
        steps = 1 if s * a > ONE_PULLBACK_STEP_BEYOND_M else 2
        return sweep_point_ellipsoid(ux, uy, uz, lat, lon, r, N, steps, T)
    h, cov = height_at(lat, lon, T)
    if not cov or h != h:
        return cov, False, NAN, NAN, NAN
    return True, True, a * ux + h * ux, a * uy + h * uy, a * uz + h * uz


@njit(cache=True, inline="always")
def tan_bound(r_top, r_obs, ca, sa, cb, sb):  # type: ignore[no-untyped-def]
    """Max over phi in [phi_a, phi_b] of tan(elevation) of a point at radius r_top.

    ca, sa, cb, sb: cos and sin of phi_a and phi_b (0 <= phi_a < phi_b < pi/2). The maximum
    is at phi* = acos(r_top / r_obs) clamped to the interval, decided on the cosines (no acos).
    """
    c = ca
    s = sa
    if r_top < r_obs:
        q = r_top / r_obs  # cos(phi*)
        if q <= cb:
            c = cb
            s = sb
        elif q < ca:
            c = q
            s = math.sqrt(1.0 - q * q)
    if s <= 0.0:
        return INF
    return (r_top * c - r_obs) / (r_top * s)


@njit(cache=True, inline="always")
def track_point(k, U, D, track, tag, a, e2):  # type: ignore[no-untyped-def]
    """(lat, lon, radius) of the reference surface at step k along the current azimuth.

    The march asks for the same steps repeatedly (block ends, middles, fine samples, the
    fallback re-run), so each is computed once per azimuth: track[k, TR_TAG] == tag marks
    it valid.
    """
    if track[k, TR_TAG] != tag:
        c = track[k, TR_COS]
        s = track[k, TR_SIN]
        lat, lon, r = surface_latlon(
            c * U[0] + s * D[0], c * U[1] + s * D[1], c * U[2] + s * D[2], a, e2
        )
        track[k, TR_LAT] = lat
        track[k, TR_LON] = lon
        track[k, TR_RAD] = r
        track[k, TR_TAG] = tag
    return track[k, TR_LAT], track[k, TR_LON], track[k, TR_RAD]


SWEEP_MARGIN_GROWTH = 2.0
MAX_LINE_PX = 4.0  # longest stretch `sweep_refine_cells` takes as a straight pixel line


@marching_kernel
def sweep_tan_at(phi, O, U, D, N, curv, T):  # type: ignore[no-untyped-def]
    """(tan elevation or -inf, x, y, z, slant range) of the terrain at central angle phi."""
    body = T[6]
    c = math.cos(phi)
    s = math.sin(phi)
    lat, lon, r = surface_latlon(
        c * U[0] + s * D[0], c * U[1] + s * D[1], c * U[2] + s * D[2], body[0], body[1]
    )
    cov, has_h, px, py, pz = sweep_point(c, s, lat, lon, r, U, D, N, T)
    if not (cov and has_h):
        return -INF, NAN, NAN, NAN, NAN
    t, rng = tan_elevation(px, py, pz, O, U)
    return t + curv * rng, px, py, pz, rng


@marching_kernel
def sweep_golden(O, U, D, N, lo, hi, best, bx, by, bz, best_rng, curv, T):  # type: ignore[no-untyped-def]
    """Raise (best, point, range) with a golden-section search for the maximum on [lo, hi].

    Between DEM cell edges the bilinear surface is smooth, and at an edge it has a kink that
    a crest often sits on: fixed sub-samples miss the crest by slope x spacing, which at a
    100 m range is tenths of a degree. The search converges onto it.
    """
    x1 = lo + GOLDEN * (hi - lo)
    x2 = hi - GOLDEN * (hi - lo)
    f1, p1x, p1y, p1z, r1 = sweep_tan_at(x1, O, U, D, N, curv, T)
    f2, p2x, p2y, p2z, r2 = sweep_tan_at(x2, O, U, D, N, curv, T)
    for _ in range(GOLDEN_ITERATIONS):
        if hi - lo < 3e-6 * lo:  # the bracket is 3e-6 of the range: elevation error << 1 urad
            break
        if f1 >= f2:
            hi = x2
            x2, f2, p2x, p2y, p2z, r2 = x1, f1, p1x, p1y, p1z, r1
            x1 = lo + GOLDEN * (hi - lo)
            f1, p1x, p1y, p1z, r1 = sweep_tan_at(x1, O, U, D, N, curv, T)
        else:
            lo = x1
            x1, f1, p1x, p1y, p1z, r1 = x2, f2, p2x, p2y, p2z, r2
            x2 = hi - GOLDEN * (hi - lo)
            f2, p2x, p2y, p2z, r2 = sweep_tan_at(x2, O, U, D, N, curv, T)
    if f1 > best:
        best, bx, by, bz, best_rng = f1, p1x, p1y, p1z, r1
    if f2 > best:
        best, bx, by, bz, best_rng = f2, p2x, p2y, p2z, r2
    return best, bx, by, bz, best_rng


@marching_kernel
def sweep_golden_cells(O, U, D, N, lo, hi, best, bx, by, bz, best_rng, curv, T):  # type: ignore[no-untyped-def]
    """The most elevated point of the step [lo, hi] without trigonometry per evaluation
    (`cell_tan_at`): on a sphere without refraction exactly (`crest_on_line`), otherwise by
    a golden-section search (`golden_on_line`).

    Over one step the ground track is a straight line in DEM pixels and the direction from
    the centre is the chord between the step's ends (errors of micro-pixels). Falls back to
    sweep_golden when the step is not inside one layer.
    """
    inside, S = stretch_line(lo, hi, U, D, N, 1.0, T)
    if not inside:
        return sweep_golden(O, U, D, N, lo, hi, best, bx, by, bz, best_rng, curv, T)
    if T[6][1] == 0.0 and curv == 0.0:
        fbest, pbx, pby, pbz, prng = crest_on_line(S, 0.0, 1.0, lo, hi - lo, O, U, N, T)
    else:
        fbest, pbx, pby, pbz, prng = golden_on_line(S, 0.0, 1.0, lo, hi - lo, O, U, N, curv, T)
    if fbest > best:
        return fbest, pbx, pby, pbz, prng
    return best, bx, by, bz, best_rng


@marching_kernel
def sweep_march(
    O,
    U,
    D,
    N,
    threshold,
    kmax,
    track,
    tag,
    r_ref,
    r_obs,
    curv,
    margin_h,
    cand_k,
    cand_tb,
    cand_u,
    crest_search,
    T,
):  # type: ignore[no-untyped-def]
    """March one azimuth; only terrain above tan(elevation) ``threshold`` is looked at.

    Steps k = 0..kmax at central angles track[k, TR_PHI] (see sweep_kernel).
    Returns (best tan, step of best (-1 if nothing beat the threshold), x, y, z, slant range,
    step where the first uncovered sample stopped the march (kmax if none), fine samples).
    """
    body = T[6]
    a = body[0]
    e2 = body[1]
    best = threshold
    best_k = -1
    bx = by = bz = NAN
    best_rng = NAN
    k = 0
    level = 0
    # Fine samples left before the next block test, and the length of the next run: close
    # to the threshold 2-step blocks fail one after another, so the runs double (to 16).
    run_left = 1
    run = 1
    covered_k = kmax
    fine = 0
    n_cand = 0  # steps (k, k + 1) a crest between the samples could top the best in
    grade = body[4]  # steepest |dh/ds| of the DEM
    t_prev = NAN  # tan elevation of the sample at step k, if step k was sampled
    while k < kmax:
        k1 = min(k + (1 << level), kmax)
        if level > 0:
            la1, lo1, r1 = track_point(k1, U, D, track, tag, a, e2)
            if covered_at(la1, lo1, T):
                la0, lo0, r0 = track_point(k, U, D, track, tag, a, e2)
                phi0 = track[k, TR_PHI]
                phi1 = track[k1, TR_PHI]
                H = bound_track(la0, lo0, la1, lo1, phi1 - phi0, T)
                skip = H == -INF
                if not skip:
                    # Surface radius over the block: exact on a sphere; on an ellipsoid the
                    # larger end radius (|lat| has no interior minimum on a great-circle arc
                    # unless it crosses the equator) plus a margin that also covers the
                    # pull-back's centimetre (bound_track pads the footprint for its metres).
                    r_surf = a
                    if e2 != 0.0:
                        r_surf = (a if la0 * la1 <= 0.0 else max(r0, r1)) + 1.0
                    tb = tan_bound(
                        r_surf + H,
                        r_obs,
                        track[k, TR_COS],
                        track[k, TR_SIN],
                        track[k1, TR_COS],
                        track[k1, TR_SIN],
                    )
                    skip = tb + curv * phi1 * r_ref <= best
                if skip:
                    k = k1
                    t_prev = NAN
                    run = 1
                    level = min(level + 1, MAX_LEVEL)
                    continue
            level -= 1
            if level == 0:
                run_left = run
                run = min(2 * run, 16)
            continue
        la, lo, _r = track_point(k1, U, D, track, tag, a, e2)
        cov, has_h, px, py, pz = sweep_point(
            track[k1, TR_COS], track[k1, TR_SIN], la, lo, _r, U, D, N, T
        )
        fine += 1
        if not cov:
            covered_k = k
            break
        # A sample that raised the best is likely followed by more (a slope rising into
        # view): test no block then, just take the next sample.
        run_left -= 1
        if has_h:
            t, rng = tan_elevation(px, py, pz, O, U)
            t += curv * rng
            if t > best:
                best = t
                best_k = k1
                bx, by, bz = px, py, pz
                best_rng = rng
                run_left = max(run_left, 1)
        t_here = t if has_h else NAN
        # Cheap first test: from the two samples, the terrain between them can rise at most
        # at the steepest grade of the DEM (half a step up from the nearer one).
        maybe = crest_search and k > 0
        if maybe and t_prev == t_prev and t_here == t_here:
            half = 0.5 * (track[k1, TR_PHI] - track[k, TR_PHI]) * r_ref
            s_near = max(track[k, TR_PHI] * r_ref, 1e-3)
            t_hi = max(t_prev, t_here)
            # (+ half / a: the body's curvature drops a nearer point less; refraction alike)
            slack = half / a + 2.0 * curv * half + margin_h / s_near
            maybe = t_hi + (grade + abs(t_hi)) * half / s_near + slack > best
        t_prev = t_here
        if maybe:
            # A crest between the two samples can stand higher than both: if the step's
            # exact highest point, seen from its near end, could beat the best, search it.
            la0, lo0, r0 = track_point(k, U, D, track, tag, a, e2)
            hmax, u_max = segment_max_height(la0, lo0, la, lo, T)
            r_surf = a if e2 == 0.0 else max(r0, _r) + 1.0
            tb = tan_bound(
                r_surf + hmax + margin_h,
                r_obs,
                track[k, TR_COS],
                track[k, TR_SIN],
                track[k1, TR_COS],
                track[k1, TR_SIN],
            )
            tb += curv * track[k1, TR_PHI] * r_ref
            if tb > best:
                # Searched after the march, when the best is known and most steps can be
                # dismissed by their bound alone.
                cand_k[n_cand] = k
                cand_tb[n_cand] = tb
                cand_u[n_cand] = u_max
                n_cand += 1
        level = 0 if run_left > 0 else 1
        k = k1
    # Highest bound first: the first search usually sets a best that dismisses the rest.
    for _ in range(n_cand):
        m = 0
        for q in range(1, n_cand):
            if cand_tb[q] > cand_tb[m]:
                m = q
        if cand_tb[m] <= best:
            break
        cand_tb[m] = -INF  # taken
        kc = cand_k[m]
        phi_a = track[kc, TR_PHI]
        phi_b = track[kc + 1, TR_PHI]
        if cand_u[m] == cand_u[m] and phi_b - phi_a < 0.02 * phi_a:
            # The step's highest point (a cell-edge kink or a quadratic's top): far
            # out the range hardly changes over a step, so the highest point is the most
            # elevated one to second order. Near the observer a golden-section search.
            f, px, py, pz, rng = sweep_tan_at(
                phi_a + cand_u[m] * (phi_b - phi_a), O, U, D, N, curv, T
            )
            if f > best:
                best, bx, by, bz, best_rng = f, px, py, pz, rng
                best_k = kc + 1
        else:
            b0 = best
            best, bx, by, bz, best_rng = sweep_golden_cells(
                O, U, D, N, phi_a, phi_b, best, bx, by, bz, best_rng, curv, T
            )
            if best > b0:
                best_k = kc + 1
    return best, best_k, bx, by, bz, best_rng, covered_k, fine


@marching_kernel
def sweep_refine(O, U, D, N, lo, hi, m_max, best, bx, by, bz, best_rng, curv, T):  # type: ignore[no-untyped-def]
    """Raise (best, point, range) with the samples at phi = lo + (hi - lo) m / m_max."""
    body = T[6]
    a = body[0]
    e2 = body[1]
    # Equal steps: rotate (cos, sin) by a fixed angle instead of evaluating them each time
    # (the rounding this accumulates over a few dozen steps is ~1e-15 rad).
    c = math.cos(lo)
    s = math.sin(lo)
    cd = math.cos((hi - lo) / m_max)
    sd = math.sin((hi - lo) / m_max)
    for m in range(m_max + 1):
        if m > 0:
            c, s = c * cd - s * sd, s * cd + c * sd
        lat, lon, r = surface_latlon(
            c * U[0] + s * D[0], c * U[1] + s * D[1], c * U[2] + s * D[2], a, e2
        )
        cov, has_h, px, py, pz = sweep_point(c, s, lat, lon, r, U, D, N, T)
        if cov and has_h:
            t, rng = tan_elevation(px, py, pz, O, U)
            t += curv * rng
            if t > best:
                best = t
                bx, by, bz = px, py, pz
                best_rng = rng
    return best, bx, by, bz, best_rng


@marching_kernel
def sweep_refine_cells(O, U, D, N, lo, hi, m_max, best, bx, by, bz, best_rng, curv, T):  # type: ignore[no-untyped-def]
    """Raise (best, point, range) with the most elevated point of [lo, hi]: on a sphere
    without refraction exactly (`crest_on_line`); otherwise ``m_max + 1`` samples evenly
    over it, then the golden-section search on the bracket round the best of them. Both on
    the straight pixel line of the stretch (`cell_tan_at`, no trigonometry per sample).
    Falls back to `sweep_refine` and `sweep_golden` when the stretch is not inside one layer
    or longer than ``MAX_LINE_PX`` pixels (the line's curvature).

    The exact crest is up to 2.1 urad higher than the samples' golden search. That once
    turned the ideal GLD100 integrity run 12 misleading (its true well is narrower than the
    fit's step towards it, tests/batch/test_integrity.py): the other-valley search's
    descents now halve their step on a rejected trial (`profile_fit.fit._lm`) and no longer
    hang on micro-radians."""
    inside, S = stretch_line(lo, hi, U, D, N, MAX_LINE_PX, T)
    if not inside:
        best, bx, by, bz, best_rng = sweep_refine(
            O, U, D, N, lo, hi, m_max, best, bx, by, bz, best_rng, curv, T
        )
        return sweep_golden(O, U, D, N, lo, hi, best, bx, by, bz, best_rng, curv, T)
    if T[6][1] == 0.0 and curv == 0.0:
        f, px, py, pz, rng = crest_on_line(S, 0.0, 1.0, lo, hi - lo, O, U, N, T)
        if f > best:
            return f, px, py, pz, rng
        return best, bx, by, bz, best_rng
    fbest = -INF
    v_best = 0.5
    pbx = pby = pbz = prng = NAN
    for m in range(m_max + 1):
        v = m / m_max
        f, px, py, pz, rng = cell_tan_at(v, S, O, U, N, curv, T)
        if f > fbest:
            fbest, pbx, pby, pbz, prng, v_best = f, px, py, pz, rng, v
    # The samples found the peak to one spacing: the golden section closes in on it there.
    h = 1.0 / m_max
    f, px, py, pz, rng = golden_on_line(
        S, max(v_best - h, 0.0), min(v_best + h, 1.0), lo, hi - lo, O, U, N, curv, T
    )
    if f > fbest:
        fbest, pbx, pby, pbz, prng = f, px, py, pz, rng
    if fbest > best:
        return fbest, pbx, pby, pbz, prng
    return best, bx, by, bz, best_rng


@njit(cache=True, error_model="numpy")
def sweep_kernel(O, U, Ds, step_m, max_range_m, refraction_k, refine, crest_search, T):  # type: ignore[no-untyped-def]
    """Highest terrain elevation along each azimuth.

    O: (3,) observer; U: (3,) radial up at O; Ds: (N, 3) unit horizontal directions.
    Returns (N, 8): tan(el) (apparent, with refraction), slant range, x, y, z, covered range
    (arc length at which the first uncovered sample stopped the march, or max range),
    fine samples taken, and a status (0 ok, 1 no terrain seen).

    Neighbouring azimuths see similar horizons, so each march first looks only above the
    previous azimuth's elevation less a margin (everything lower is skipped by the pyramid);
    if nothing there beats it, the march is redone without the threshold. Exact either way.
    """
    body = T[6]
    a = body[0]
    e2 = body[1]
    hmax_abs = body[2]
    r_obs = math.sqrt(O[0] * O[0] + O[1] * O[1] + O[2] * O[2])
    r_ref = a if e2 == 0.0 else r_obs  # arc length <-> central angle; exact on the sphere
    dphi = step_m / r_ref
    phi_max = max_range_m / r_ref
    curv = refraction_k / (2.0 * a)
    margin_h = 2.0 * ELLIPSOID_DEFLECTION * hmax_abs if e2 != 0.0 else 0.0
    # The march steps on the grid phi_k = k dphi (the last step ends at phi_max): every
    # azimuth uses the same angles, so their cosines and sines are tabulated once.
    kmax = max(math.ceil((phi_max - 1e-15) / dphi), 0)
    # One row per step (one cache line): the angle, its cos and sin, and the per-azimuth
    # memo of track_point.
    track = np.empty((kmax + 1, 7))
    for k in range(kmax + 1):
        phi = min(k * dphi, phi_max)
        track[k, TR_PHI] = phi
        track[k, TR_COS] = math.cos(phi)
        track[k, TR_SIN] = math.sin(phi)
        track[k, TR_TAG] = -1.0
    n = Ds.shape[0]
    out = np.full((n, 8), NAN)
    N = np.empty(3)
    cand_k = np.empty(kmax + 1, dtype=np.int64)
    cand_tb = np.empty(kmax + 1)
    cand_u = np.empty(kmax + 1)
    prev = -INF
    prev2 = -INF
    for i in range(n):
        D = Ds[i]
        N[0] = U[1] * D[2] - U[2] * D[1]
        N[1] = U[2] * D[0] - U[0] * D[2]
        N[2] = U[0] * D[1] - U[1] * D[0]
        close = i > 0 and (Ds[i - 1, 0] * D[0] + Ds[i - 1, 1] * D[1] + Ds[i - 1, 2] * D[2]) > 0.9994
        # The margin: twice the last change between neighbours (sparse azimuths, as the
        # coarse grid's, change more from one to the next and would fail a fixed margin,
        # marching twice), at least 0.0005.
        margin = 0.0005
        if prev2 > -INF:
            margin = max(margin, SWEEP_MARGIN_GROWTH * abs(prev - prev2))
        threshold = prev - margin if close and prev > -INF else -INF
        best, best_k, bx, by, bz, best_rng, covered_k, fine = sweep_march(
            O,
            U,
            D,
            N,
            threshold,
            kmax,
            track,
            i,
            r_ref,
            r_obs,
            curv,
            margin_h,
            cand_k,
            cand_tb,
            cand_u,
            crest_search,
            T,
        )
        if best_k < 0 and threshold > -INF:
            best, best_k, bx, by, bz, best_rng, covered_k, fine2 = sweep_march(
                O,
                U,
                D,
                N,
                -INF,
                kmax,
                track,
                i,
                r_ref,
                r_obs,
                curv,
                margin_h,
                cand_k,
                cand_tb,
                cand_u,
                crest_search,
                T,
            )
            fine += fine2
        covered_to = track[covered_k, TR_PHI]
        if best_k >= 0 and refine > 0:
            # Local refinement: the discrete maximum sits within one step of the true one.
            lo = max(track[best_k, TR_PHI] - dphi, dphi * 1e-3)
            hi = min(track[best_k, TR_PHI] + dphi, covered_to)
            best, bx, by, bz, best_rng = sweep_refine_cells(
                O, U, D, N, lo, hi, 2 * refine, best, bx, by, bz, best_rng, curv, T
            )
        prev2 = prev if close else -INF
        prev = best if best_k >= 0 else -INF
        out[i, 0] = best if best_k >= 0 else NAN
        out[i, 1] = best_rng
        out[i, 2] = bx
        out[i, 3] = by
        out[i, 4] = bz
        out[i, 5] = covered_to * r_ref
        out[i, 6] = fine
        out[i, 7] = 0.0 if best_k >= 0 else 1.0
    return out
