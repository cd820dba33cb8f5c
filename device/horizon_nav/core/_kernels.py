"""Compiled kernels for terrain sampling and ray marching (numba, cached on disk).

Everything here works on the packed terrain of :mod:`horizon_nav.core.dem.terrain` and on
plain floats, so numba compiles it to tight loops. The Python-facing API lives in
:mod:`horizon_nav.core.raytrace` and :mod:`horizon_nav.core.horizon`.

Acceleration: each layer carries a max-height pyramid. A ray (or a sweep along an azimuth)
advances in blocks of 2^k steps; a block is skipped whole when a bound on the terrain under
its footprint proves it cannot touch the ray (or cannot beat the highest elevation so far).

Speed: the marching kernels (sweep_march, sweep_refine, first_hit, ...) allocate nothing and
are compiled with ``_nrt=False``. With reference counting on, every inlined helper that
unpacks the terrain tuple increfs and decrefs its seven arrays (atomic operations the
pruning pass cannot remove across the loops); that was more than half the run time.
"""

from __future__ import annotations

import math

import numpy as np
from numba import njit

from horizon_nav.core.dem.mapping import (
    P_C0,
    P_CLAT,
    P_CLON,
    P_CREF,
    P_DLAT,
    P_DLON,
    P_INVPERIOD,
    P_KIND,
    P_LAT0,
    P_LON0,
    P_NLAT,
    P_NLON,
    P_PERIOD,
    P_R0,
    P_RLAT,
    P_RLON,
)

# The marching kernels allocate nothing, so they run without numba's reference counting
# (``_nrt`` is numba's private switch for it; checked against the pinned numba in the tests).
marching_kernel = njit(cache=True, error_model="numpy", _nrt=False)  # type: ignore[call-overload]

NAN = math.nan
INF = math.inf
MAX_LEVEL = 14
# Normal-vs-radial deflection bound on the Earth (~0.19 deg), for conservative block bounds.
ELLIPSOID_DEFLECTION = 3.4e-3
# Columns of the sweep's per-step table (sweep_kernel).
TR_PHI, TR_COS, TR_SIN, TR_TAG, TR_LAT, TR_LON, TR_RAD = range(7)


@njit(cache=True, inline="always")
def to_pixel(l, lat, lon, params, luts, linfo):  # type: ignore[no-untyped-def]
    if params[l, P_KIND] == 0.0:
        col = params[l, P_C0] + params[l, P_CLON] * lon + params[l, P_CLAT] * lat
        row = params[l, P_R0] + params[l, P_RLON] * lon + params[l, P_RLAT] * lat
        # Longitude wrap, branch-free (period 0 for non-global grids): a branch here made the
        # whole mapping 10x slower in the compiled loops. int(x + 8) - 8 is floor for x > -8.
        k = int((col - params[l, P_CREF]) * params[l, P_INVPERIOD] + 8.0) - 8
        col -= params[l, P_PERIOD] * k
        return col, row
    fi = (lat - params[l, P_LAT0]) / params[l, P_DLAT]
    dl = lon - params[l, P_LON0] + math.pi
    dl -= 2.0 * math.pi * (int(dl * (0.5 / math.pi) + 8.0) - 8)
    dl -= math.pi
    fj = dl / params[l, P_DLON]
    nlat = int(params[l, P_NLAT])
    nlon = int(params[l, P_NLON])
    if not (fi >= 0.0 and fi <= nlat - 1 and fj >= 0.0 and fj <= nlon - 1):
        return NAN, NAN
    i = min(int(fi), nlat - 2)
    j = min(int(fj), nlon - 2)
    a = fi - i
    b = fj - j
    off = linfo[l, 4]
    k00 = off + (i * nlon + j) * 2
    k01 = k00 + 2
    k10 = k00 + nlon * 2
    k11 = k10 + 2
    col = (1 - a) * ((1 - b) * luts[k00] + b * luts[k01]) + a * (
        (1 - b) * luts[k10] + b * luts[k11]
    )
    row = (1 - a) * ((1 - b) * luts[k00 + 1] + b * luts[k01 + 1]) + a * (
        (1 - b) * luts[k10 + 1] + b * luts[k11 + 1]
    )
    return col, row


@njit(cache=True, inline="always")
def height_at(lat, lon, T):  # type: ignore[no-untyped-def]
    """(height_m or NaN for a hole, covered) from the first layer with a valid height.

    covered is False when the point lies outside every layer (the march should stop there).
    """
    heights, _pyr, _pinfo, linfo, params, luts, _body = T
    covered = False
    for l in range(linfo.shape[0]):
        col, row = to_pixel(l, lat, lon, params, luts, linfo)
        rows = linfo[l, 1]
        cols = linfo[l, 2]
        if not (col >= 0.0 and col <= cols - 1 and row >= 0.0 and row <= rows - 1):
            continue
        covered = True
        # Layers are at least 2 x 2 (pack_layers checks): special cases for 1-pixel-wide
        # layers here made every lookup 5x slower in the compiled loops.
        j = min(int(col), cols - 2)
        i = min(int(row), rows - 2)
        b = col - j
        a = row - i
        k = linfo[l, 0] + i * cols + j
        h00 = heights[k]
        h01 = heights[k + 1]
        h10 = heights[k + cols]
        h11 = heights[k + cols + 1]
        v = (1 - a) * ((1 - b) * h00 + b * h01) + a * ((1 - b) * h10 + b * h11)
        if v == v:  # not NaN: this layer answers
            return v, True
    return NAN, covered


@njit(cache=True, inline="always")
def covered_at(lat, lon, T):  # type: ignore[no-untyped-def]
    """True if some layer's grid holds the point (holes count as covered)."""
    linfo = T[3]
    for l in range(linfo.shape[0]):
        col, row = to_pixel(l, lat, lon, T[4], T[5], linfo)
        if col >= 0.0 and col <= linfo[l, 2] - 1 and row >= 0.0 and row <= linfo[l, 1] - 1:
            return True
    return False


@njit(cache=True, inline="always")
def pyramid_max(l, c_lo, c_hi, r_lo, r_hi, pyr, pinfo, linfo):  # type: ignore[no-untyped-def]
    """Max height of layer l over the pixels of the box [c_lo, c_hi] x [r_lo, r_hi].

    Coordinates are pixel-centre based and may exceed the layer; -inf if the box misses it.
    """
    rows = linfo[l, 1]
    cols = linfo[l, 2]
    # int() of a clamped non-negative value is floor; +1 covers ceil. min and max return
    # their first argument when the second is NaN: a NaN box comes out empty.
    i0 = int(min(rows, max(0.0, r_lo)))
    i1 = int(min(rows - 1, max(-1.0, r_hi + 1.0)))
    j0 = int(min(cols, max(0.0, c_lo)))
    j1 = int(min(cols - 1, max(-1.0, c_hi + 1.0)))
    if i0 > i1 or j0 > j1:
        return -INF
    # The level of cells larger than the box (the smallest k with 2^k > extent; frexp instead
    # of a search loop) holds it in at most 2 x 2 cells; the top level is a single cell.
    k = min(math.frexp(float(max(i1 - i0, j1 - j0)))[1], linfo[l, 3] - 1)
    off, prow, pcol = pinfo[l, k, 0], pinfo[l, k, 1], pinfo[l, k, 2]
    a0 = off + (i0 >> k) * pcol
    a1 = off + min(i1 >> k, prow - 1) * pcol
    b0 = j0 >> k
    b1 = min(j1 >> k, pcol - 1)
    return max(max(pyr[a0 + b0], pyr[a0 + b1]), max(pyr[a1 + b0], pyr[a1 + b1]))


@njit(cache=True, inline="always")
def bound_track(lat0, lon0, lat1, lon1, arc, T):  # type: ignore[no-untyped-def]
    """Upper bound of terrain height over a great-circle track between two points.

    arc: the track's length (central angle, radians). Returns -inf when the track's footprint
    touches no layer.
    """
    _h, pyr, pinfo, linfo, params, luts, _body = T
    best = -INF
    for l in range(linfo.shape[0]):
        c0, r0 = to_pixel(l, lat0, lon0, params, luts, linfo)
        c1, r1 = to_pixel(l, lat1, lon1, params, luts, linfo)
        # The track bows out of the chord between its ends by up to arc / 8 of its extent
        # (measured on lat/lon grids to 80 deg latitude); pad by twice that, plus 5% and one
        # pixel for the projection and the sub-pixel footprint.
        pad = 1.0 + (0.05 + 0.25 * arc) * max(abs(c1 - c0), abs(r1 - r0))
        box = pyramid_max(
            l,
            min(c0, c1) - pad,
            max(c0, c1) + pad,
            min(r0, r1) - pad,
            max(r0, r1) + pad,
            pyr,
            pinfo,
            linfo,
        )
        # An end outside a LUT (NaN): be conservative, use the whole layer (its top cell).
        unmapped = not (c0 == c0 and c1 == c1)
        whole = pyr[pinfo[l, linfo[l, 3] - 1, 0]] if unmapped else -INF
        best = max(best, max(box, whole))
    return best


@njit(cache=True, inline="always")
def bound_segment(lat0, lon0, lat1, lon1, T):  # type: ignore[no-untyped-def]
    """Upper bound of the bilinear terrain between two close points (one ray step apart).

    The maximum over the pixels of the cells the segment can cross: the bilinear surface
    lies below its vertices. Much tighter than the pyramid (whose cells grow with the box),
    which matters for grazing rays: they look between every pair of samples it cannot clear.
    """
    _h, pyr, pinfo, linfo, params, luts, _body = T
    best = -INF
    for l in range(linfo.shape[0]):
        c0, r0 = to_pixel(l, lat0, lon0, params, luts, linfo)
        c1, r1 = to_pixel(l, lat1, lon1, params, luts, linfo)
        rows = linfo[l, 1]
        cols = linfo[l, 2]
        # Vertices floor(min) .. floor(max) + 1, clamped; a NaN end gives an empty range.
        i0 = int(min(rows - 2, max(0.0, min(r0, r1))))
        i1 = int(min(rows - 2, max(-1.0, max(r0, r1)))) + 1
        j0 = int(min(cols - 2, max(0.0, min(c0, c1))))
        j1 = int(min(cols - 2, max(-1.0, max(c0, c1)))) + 1
        unmapped = not (c0 == c0 and c1 == c1)
        if unmapped or (i1 - i0) * (j1 - j0) > 16:
            # Outside a LUT, or a long step: the pyramid bound (whole layer when unmapped).
            pad = 1.0 + 0.05 * max(abs(c1 - c0), abs(r1 - r0))
            box = pyramid_max(
                l,
                min(c0, c1) - pad,
                max(c0, c1) + pad,
                min(r0, r1) - pad,
                max(r0, r1) + pad,
                pyr,
                pinfo,
                linfo,
            )
            whole = pyr[pinfo[l, linfo[l, 3] - 1, 0]] if unmapped else -INF
            best = max(best, max(box, whole))
            continue
        # Level 0 of the pyramid: the heights with holes as -inf.
        off = pinfo[l, 0, 0]
        for i in range(i0, i1 + 1):
            for j in range(j0, j1 + 1):
                best = max(best, pyr[off + i * cols + j])
    return best


@njit(cache=True, inline="always")
def _cell_height(h, off, cols, i, j, c, r):  # type: ignore[no-untyped-def]
    """Bilinear height of cell (i, j) at pixel (c, r) (extrapolated: the caller stays in it)."""
    x = c - j
    y = r - i
    k = off + i * cols + j
    return (1 - y) * ((1 - x) * h[k] + x * h[k + 1]) + y * (
        (1 - x) * h[k + cols] + x * h[k + cols + 1]
    )


@njit(cache=True, inline="always")
def step_pieces(lat0, lon0, lat1, lon1, T):  # type: ignore[no-untyped-def]
    """Where a short step lies in the DEM, cut at the cell edges it crosses.

    Returns (layer, c0, r0, dc, dr, u1, u2): the first layer holding both ends, the start
    pixel and the step in pixels, and the two cut points in the line parameter u in [0, 1]
    (1 when there is no cut): at most three pieces, each inside one cell. layer is -1 when
    no single layer holds the step or it is longer than a pixel.
    """
    linfo = T[3]
    for l in range(linfo.shape[0]):
        c0, r0 = to_pixel(l, lat0, lon0, T[4], T[5], linfo)
        c1, r1 = to_pixel(l, lat1, lon1, T[4], T[5], linfo)
        rows = linfo[l, 1]
        cols = linfo[l, 2]
        if not (
            min(c0, c1) >= 0.0
            and max(c0, c1) <= cols - 1
            and min(r0, r1) >= 0.0
            and max(r0, r1) <= rows - 1
        ):
            continue
        dc = c1 - c0
        dr = r1 - r0
        if abs(dc) > 1.0 or abs(dr) > 1.0:
            break
        u1 = 1.0
        u2 = 1.0
        if int(c0) != int(c1):
            u1 = (max(int(c0), int(c1)) - c0) / dc
        if int(r0) != int(r1):
            u2 = (max(int(r0), int(r1)) - r0) / dr
        if u1 > u2:
            u1, u2 = u2, u1
        return l, c0, r0, dc, dr, u1, u2
    return -1, NAN, NAN, NAN, NAN, NAN, NAN


@njit(cache=True, inline="always")
def piece_heights(l, c0, r0, dc, dr, ua, ub, T):  # type: ignore[no-untyped-def]
    """Bilinear heights at the start, middle and end of the piece [ua, ub] (one cell)."""
    linfo = T[3]
    rows = linfo[l, 1]
    cols = linfo[l, 2]
    off = linfo[l, 0]
    um = 0.5 * (ua + ub)
    i = min(int(r0 + um * dr), rows - 2)
    j = min(int(c0 + um * dc), cols - 2)
    h = T[0]
    return (
        _cell_height(h, off, cols, i, j, c0 + ua * dc, r0 + ua * dr),
        _cell_height(h, off, cols, i, j, c0 + um * dc, r0 + um * dr),
        _cell_height(h, off, cols, i, j, c0 + ub * dc, r0 + ub * dr),
    )


@njit(cache=True, inline="always")
def quadratic_extremum(ga, gm, gb, ua, ub, sign):  # type: ignore[no-untyped-def]
    """Interior extremum of the quadratic through (0, ga), (1/2, gm), (1, gb) on [ua, ub].

    sign = 1 for a maximum, -1 for a minimum. Returns (value, u) or (NaN, NaN) when the
    extremum is not inside the piece.
    """
    A = 2.0 * (ga - 2.0 * gm + gb)  # g(v) = A v^2 + B v + ga, v in [0, 1]
    B = -3.0 * ga + 4.0 * gm - gb
    if sign * A < 0.0:  # opens downwards for a maximum, upwards for a minimum
        v = -B / (2.0 * A)
        if 0.0 < v < 1.0:
            return ga - B * B / (4.0 * A), ua + (ub - ua) * v
    return NAN, NAN


@njit(cache=True, inline="always")
def segment_max_height(lat0, lon0, lat1, lon1, T):  # type: ignore[no-untyped-def]
    """Exact maximum of the bilinear terrain along a short step (one layer maps both ends).

    Along a straight line the bilinear surface is a quadratic in each cell it crosses
    (step_pieces), so each piece's maximum is closed-form. Returns (height, u) with u in
    [0, 1] where along the step it is reached; falls back to the vertex bound and u = NaN
    when that is not possible (a hole, a layer edge, ends in different layers, long steps).
    """
    l, c0, r0, dc, dr, u1, u2 = step_pieces(lat0, lon0, lat1, lon1, T)
    if l < 0:
        return bound_segment(lat0, lon0, lat1, lon1, T), NAN
    best = -INF
    u_best = 0.0
    ua = 0.0
    for piece in range(3):
        ub = u1 if piece == 0 else (u2 if piece == 1 else 1.0)
        if ub <= ua:
            continue
        ha, hm, hb = piece_heights(l, c0, r0, dc, dr, ua, ub, T)
        if ha != ha or hm != hm or hb != hb:
            return bound_segment(lat0, lon0, lat1, lon1, T), NAN
        if ha > best:
            best, u_best = ha, ua
        if hb > best:
            best, u_best = hb, ub
        v, u = quadratic_extremum(ha, hm, hb, ua, ub, 1.0)
        if v > best:
            best, u_best = v, u
        ua = ub
    return best, u_best


@njit(cache=True, inline="always")
def segment_min_clearance(lat0, lon0, lat1, lon1, hr0, hr1, T):  # type: ignore[no-untyped-def]
    """Smallest (ray height - terrain height) along a short ray step, exactly.

    The ray's height is taken as linear between its ends hr0, hr1 (its curvature over a step
    of a pixel is under a millimetre); the terrain is a quadratic per cell crossed, so the
    clearance is a quadratic per piece. Returns (clearance, u) with u in [0, 1] where it is
    smallest, or (NaN, NaN) when the step is not that simple (see segment_max_height) and the
    caller must sample instead.
    """
    l, c0, r0, dc, dr, u1, u2 = step_pieces(lat0, lon0, lat1, lon1, T)
    if l < 0:
        return NAN, NAN
    best = INF
    u_best = 0.0
    ua = 0.0
    for piece in range(3):
        ub = u1 if piece == 0 else (u2 if piece == 1 else 1.0)
        if ub <= ua:
            continue
        ha, hm, hb = piece_heights(l, c0, r0, dc, dr, ua, ub, T)
        ga = hr0 + ua * (hr1 - hr0) - ha
        gm = hr0 + 0.5 * (ua + ub) * (hr1 - hr0) - hm
        gb = hr0 + ub * (hr1 - hr0) - hb
        if ga != ga or gm != gm or gb != gb:
            return NAN, NAN
        if ga < best:
            best, u_best = ga, ua
        if gb < best:
            best, u_best = gb, ub
        v, u = quadratic_extremum(ga, gm, gb, ua, ub, -1.0)
        if v < best:
            best, u_best = v, u
        ua = ub
    return best, u_best


@njit(cache=True, inline="always")
def geodetic(x, y, z, a, e2):  # type: ignore[no-untyped-def]
    """Body-fixed point -> (lat, lon, height). Sphere exact; ellipsoid one Bowring step."""
    lon = math.atan2(y, x)
    rho = math.sqrt(x * x + y * y)  # not hypot: slower, and body coordinates cannot overflow
    if e2 == 0.0:
        # atan of the ratio is half the cost of atan2 here (rho = 0 gives +-inf: +-pi/2).
        return math.atan(z / rho), lon, math.sqrt(rho * rho + z * z) - a
    b = a * math.sqrt(1.0 - e2)
    ep2 = e2 / (1.0 - e2)
    beta = math.atan2(a * z, b * rho)
    sb = math.sin(beta)
    cb = math.cos(beta)
    lat = math.atan2(z + ep2 * b * sb * sb * sb, rho - e2 * a * cb * cb * cb)
    sl = math.sin(lat)
    cl = math.cos(lat)
    n = a / math.sqrt(1.0 - e2 * sl * sl)
    h = rho / cl - n if abs(cl) > 0.5 else z / sl - n * (1.0 - e2)
    return lat, lon, h


@njit(cache=True, inline="always")
def surface_along(ux, uy, uz, a, e2):  # type: ignore[no-untyped-def]
    """Reference-surface point along unit direction u from the centre.

    Returns lat, lon, the point (x, y, z) and the unit surface normal (nx, ny, nz).
    """
    if e2 == 0.0:
        lat = math.asin(max(-1.0, min(1.0, uz)))
        lon = math.atan2(uy, ux)
        return lat, lon, a * ux, a * uy, a * uz, ux, uy, uz
    b2 = a * a * (1.0 - e2)
    r = 1.0 / math.sqrt((ux * ux + uy * uy) / (a * a) + uz * uz / b2)
    x = r * ux
    y = r * uy
    z = r * uz
    rho = math.hypot(x, y)
    lat = math.atan2(z, rho * (1.0 - e2))
    lon = math.atan2(y, x)
    cl = math.cos(lat)
    return lat, lon, x, y, z, cl * math.cos(lon), cl * math.sin(lon), math.sin(lat)


@marching_kernel
def sweep_point_ellipsoid(ux, uy, uz, N, T):  # type: ignore[no-untyped-def]
    """sweep_point on an ellipsoid (kept out of line: the sphere path stays small)."""
    body = T[6]
    a = body[0]
    e2 = body[1]
    lat, lon, sx, sy, sz, nx, ny, nz = surface_along(ux, uy, uz, a, e2)
    h, cov = height_at(lat, lon, T)
    if not cov or h != h:
        return cov, False, NAN, NAN, NAN
    px = sx + h * nx
    py = sy + h * ny
    pz = sz + h * nz
    # Heights lie along the normal, which leaves the plane: pull the point back into it.
    r = math.sqrt(px * px + py * py + pz * pz)
    e = (px * N[0] + py * N[1] + pz * N[2]) / r
    ux -= e * N[0]
    uy -= e * N[1]
    uz -= e * N[2]
    un = math.sqrt(ux * ux + uy * uy + uz * uz)
    lat, lon, sx, sy, sz, nx, ny, nz = surface_along(ux / un, uy / un, uz / un, a, e2)
    h, cov = height_at(lat, lon, T)
    if not cov or h != h:
        return cov, False, NAN, NAN, NAN
    return True, True, sx + h * nx, sy + h * ny, sz + h * nz


@njit(cache=True, inline="always")
def sweep_point(c, s, lat, lon, U, D, N, T):  # type: ignore[no-untyped-def]
    """Terrain point in the vertical plane (U, D) through O, at central angle phi.

    c, s: cos and sin of phi; lat, lon: of the reference-surface point there (from
    surface_along; the march has them already). Returns (covered, has_height, x, y, z).
    On an ellipsoid the point is pulled back into the plane (heights lie along the normal,
    which leaves it).
    """
    body = T[6]
    a = body[0]
    ux = c * U[0] + s * D[0]
    uy = c * U[1] + s * D[1]
    uz = c * U[2] + s * D[2]
    if body[1] != 0.0:
        return sweep_point_ellipsoid(ux, uy, uz, N, T)
    h, cov = height_at(lat, lon, T)
    if not cov or h != h:
        return cov, False, NAN, NAN, NAN
    return True, True, a * ux + h * ux, a * uy + h * uy, a * uz + h * uz


@njit(cache=True, inline="always")
def tan_elevation(px, py, pz, O, U):  # type: ignore[no-untyped-def]
    vx = px - O[0]
    vy = py - O[1]
    vz = pz - O[2]
    up = vx * U[0] + vy * U[1] + vz * U[2]
    hz2 = vx * vx + vy * vy + vz * vz - up * up
    hz = math.sqrt(max(hz2, 1e-30))
    return up / hz, math.sqrt(vx * vx + vy * vy + vz * vz)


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
        lat, lon, sx, sy, sz, _nx, _ny, _nz = surface_along(
            c * U[0] + s * D[0], c * U[1] + s * D[1], c * U[2] + s * D[2], a, e2
        )
        track[k, TR_LAT] = lat
        track[k, TR_LON] = lon
        track[k, TR_RAD] = a if e2 == 0.0 else math.sqrt(sx * sx + sy * sy + sz * sz)
        track[k, TR_TAG] = tag
    return track[k, TR_LAT], track[k, TR_LON], track[k, TR_RAD]


GOLDEN = 0.3819660112501051  # 2 - golden ratio: the golden-section step
GOLDEN_ITERATIONS = 28  # shrinks the bracket by 0.618^28 ~ 1e-6


@marching_kernel
def sweep_tan_at(phi, O, U, D, N, curv, T):  # type: ignore[no-untyped-def]
    """(tan elevation or -inf, x, y, z, slant range) of the terrain at central angle phi."""
    body = T[6]
    c = math.cos(phi)
    s = math.sin(phi)
    lat, lon, _x, _y, _z, _nx, _ny, _nz = surface_along(
        c * U[0] + s * D[0], c * U[1] + s * D[1], c * U[2] + s * D[2], body[0], body[1]
    )
    cov, has_h, px, py, pz = sweep_point(c, s, lat, lon, U, D, N, T)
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
    """sweep_golden on a sphere without trigonometry per evaluation.

    Over one step the ground track is a straight line in DEM pixels and the direction from
    the centre is the normalised chord between the step's ends (errors of micro-pixels), so
    each evaluation is a bilinear lookup and a square root. Falls back to sweep_golden on an
    ellipsoid or when the step is not inside one layer.
    """
    body = T[6]
    a = body[0]
    if body[1] != 0.0:
        return sweep_golden(O, U, D, N, lo, hi, best, bx, by, bz, best_rng, curv, T)
    ca = math.cos(lo)
    sa = math.sin(lo)
    cb = math.cos(hi)
    sb = math.sin(hi)
    u0x = ca * U[0] + sa * D[0]
    u0y = ca * U[1] + sa * D[1]
    u0z = ca * U[2] + sa * D[2]
    u1x = cb * U[0] + sb * D[0]
    u1y = cb * U[1] + sb * D[1]
    u1z = cb * U[2] + sb * D[2]
    la0 = math.asin(max(-1.0, min(1.0, u0z)))
    lo0 = math.atan2(u0y, u0x)
    la1 = math.asin(max(-1.0, min(1.0, u1z)))
    lo1 = math.atan2(u1y, u1x)
    l, c0, r0, dc, dr, _u1, _u2 = step_pieces(la0, lo0, la1, lo1, T)
    if l < 0:
        return sweep_golden(O, U, D, N, lo, hi, best, bx, by, bz, best_rng, curv, T)
    linfo = T[3]
    rows = linfo[l, 1]
    cols = linfo[l, 2]
    off = linfo[l, 0]
    h = T[0]
    va = 0.0
    vb = 1.0
    fbest = -INF
    pbx = pby = pbz = prng = NAN
    x1 = GOLDEN
    x2 = 1.0 - GOLDEN
    f1 = f2 = -INF
    pending = 0
    for it in range(GOLDEN_ITERATIONS + 2):
        # Evaluate the pending point(s): at the start both, then the one that moved.
        for which in range(2):
            if it > 0 and which != pending:
                continue
            v = x1 if which == 0 else x2
            c = c0 + v * dc
            r = r0 + v * dr
            i = min(int(r), rows - 2)
            j = min(int(c), cols - 2)
            ht = _cell_height(h, off, cols, i, j, c, r)
            dx = u0x + v * (u1x - u0x)
            dy = u0y + v * (u1y - u0y)
            dz = u0z + v * (u1z - u0z)
            k = (a + ht) / math.sqrt(dx * dx + dy * dy + dz * dz)
            px = k * dx
            py = k * dy
            pz = k * dz
            t, rng = tan_elevation(px, py, pz, O, U)
            f = t + curv * rng if ht == ht else -INF
            if f > fbest:
                fbest, pbx, pby, pbz, prng = f, px, py, pz, rng
            if which == 0:
                f1 = f
            else:
                f2 = f
        if (vb - va) * (hi - lo) < 3e-6 * lo:
            break
        if f1 >= f2:
            vb = x2
            x2, f2 = x1, f1
            x1 = va + GOLDEN * (vb - va)
            pending = 0
        else:
            va = x1
            x1, f1 = x2, f2
            x2 = vb - GOLDEN * (vb - va)
            pending = 1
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
                    # unless it crosses the equator) plus a margin.
                    r_surf = a
                    if e2 != 0.0:
                        r_surf = (a if la0 * la1 <= 0.0 else max(r0, r1)) + 1.0
                    tb = tan_bound(
                        r_surf + H + margin_h,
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
            track[k1, TR_COS], track[k1, TR_SIN], la, lo, U, D, N, T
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
        lat, lon, _x, _y, _z, _nx, _ny, _nz = surface_along(
            c * U[0] + s * D[0], c * U[1] + s * D[1], c * U[2] + s * D[2], a, e2
        )
        cov, has_h, px, py, pz = sweep_point(c, s, lat, lon, U, D, N, T)
        if cov and has_h:
            t, rng = tan_elevation(px, py, pz, O, U)
            t += curv * rng
            if t > best:
                best = t
                bx, by, bz = px, py, pz
                best_rng = rng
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
    for i in range(n):
        D = Ds[i]
        N[0] = U[1] * D[2] - U[2] * D[1]
        N[1] = U[2] * D[0] - U[0] * D[2]
        N[2] = U[0] * D[1] - U[1] * D[0]
        close = i > 0 and (Ds[i - 1, 0] * D[0] + Ds[i - 1, 1] * D[1] + Ds[i - 1, 2] * D[2]) > 0.9994
        threshold = prev - 0.0005 if close and prev > -INF else -INF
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
            best, bx, by, bz, best_rng = sweep_refine(
                O, U, D, N, lo, hi, 2 * refine, best, bx, by, bz, best_rng, curv, T
            )
            best, bx, by, bz, best_rng = sweep_golden(
                O, U, D, N, lo, hi, best, bx, by, bz, best_rng, curv, T
            )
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


@njit(cache=True)
def heights_kernel(lat, lon, T):  # type: ignore[no-untyped-def]
    n = lat.shape[0]
    out = np.empty(n)
    cov = np.empty(n, dtype=np.bool_)
    for i in range(n):
        h, c = height_at(lat[i], lon[i], T)
        out[i] = h
        cov[i] = c
    return out, cov
