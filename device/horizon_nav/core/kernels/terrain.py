"""Terrain access in the kernels: lat/lon -> pixel, bilinear heights, bounds, exact per-cell
maxima and clearances along a step."""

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
from horizon_nav.core.kernels.common import (
    ELLIPSOID_DEFLECTION,
    INF,
    NAN,
)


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
def padded_box_bound(l, c0, r0, c1, r1, pad, pyr, pinfo, linfo):  # type: ignore[no-untyped-def]
    """Pyramid bound over the box of two pixel points grown by ``pad``; an end outside a LUT
    (NaN) makes it conservative: the whole layer (its top cell)."""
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
    unmapped = not (c0 == c0 and c1 == c1)
    whole = pyr[pinfo[l, linfo[l, 3] - 1, 0]] if unmapped else -INF
    return max(box, whole)


@njit(cache=True, inline="always")
def bound_track(lat0, lon0, lat1, lon1, arc, T):  # type: ignore[no-untyped-def]
    """Upper bound of terrain height over a great-circle track between two points.

    arc: the track's length (central angle, radians). Returns -inf when the track's footprint
    touches no layer.
    """
    _h, pyr, pinfo, linfo, params, luts, body = T
    # On an ellipsoid the terrain seen in a vertical plane stands up to deflection x height
    # beside the track (heights lie along the normal): pad by that many finest pixels.
    shift = 0.0 if body[1] == 0.0 else ELLIPSOID_DEFLECTION * body[2] / body[3]
    best = -INF
    for l in range(linfo.shape[0]):
        c0, r0 = to_pixel(l, lat0, lon0, params, luts, linfo)
        c1, r1 = to_pixel(l, lat1, lon1, params, luts, linfo)
        # The track bows out of the chord between its ends by up to arc / 8 of its extent
        # (measured on lat/lon grids to 80 deg latitude); pad by twice that, plus 5% and one
        # pixel for the projection and the sub-pixel footprint.
        pad = 1.0 + shift + (0.05 + 0.25 * arc) * max(abs(c1 - c0), abs(r1 - r0))
        best = max(best, padded_box_bound(l, c0, r0, c1, r1, pad, pyr, pinfo, linfo))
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
            best = max(best, padded_box_bound(l, c0, r0, c1, r1, pad, pyr, pinfo, linfo))
            continue
        # Level 0 of the pyramid: the heights with holes as -inf.
        off = pinfo[l, 0, 0]
        for i in range(i0, i1 + 1):
            for j in range(j0, j1 + 1):
                best = max(best, pyr[off + i * cols + j])
    return best


@njit(cache=True, inline="always")
def cell_height(h, off, cols, i, j, c, r):  # type: ignore[no-untyped-def]
    """Bilinear height of cell (i, j) at pixel (c, r) (extrapolated: the caller stays in it)."""
    x = c - j
    y = r - i
    k = off + i * cols + j
    return (1 - y) * ((1 - x) * h[k] + x * h[k + 1]) + y * (
        (1 - x) * h[k + cols] + x * h[k + cols + 1]
    )


@njit(cache=True, inline="always")
def line_in_layer(lat0, lon0, lat1, lon1, max_px, T):  # type: ignore[no-untyped-def]
    """(layer, c0, r0, dc, dr): the first layer holding both ends of a short stretch, its
    start pixel and the stretch in pixels; layer -1 when none holds it or it is longer than
    ``max_px`` pixels there."""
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
        if abs(c1 - c0) > max_px or abs(r1 - r0) > max_px:
            break
        return l, c0, r0, c1 - c0, r1 - r0
    return -1, NAN, NAN, NAN, NAN


@njit(cache=True, inline="always")
def step_pieces(lat0, lon0, lat1, lon1, T):  # type: ignore[no-untyped-def]
    """Where a short step lies in the DEM, cut at the cell edges it crosses.

    Returns (layer, c0, r0, dc, dr, u1, u2): the first layer holding both ends, the start
    pixel and the step in pixels, and the two cut points in the line parameter u in [0, 1]
    (1 when there is no cut): at most three pieces, each inside one cell. layer is -1 when
    no single layer holds the step or it is longer than a pixel.
    """
    l, c0, r0, dc, dr = line_in_layer(lat0, lon0, lat1, lon1, 1.0, T)
    if l < 0:
        return -1, NAN, NAN, NAN, NAN, NAN, NAN
    c1 = c0 + dc
    r1 = r0 + dr
    u1 = 1.0
    u2 = 1.0
    if int(c0) != int(c1):
        u1 = (max(int(c0), int(c1)) - c0) / dc
    if int(r0) != int(r1):
        u2 = (max(int(r0), int(r1)) - r0) / dr
    if u1 > u2:
        u1, u2 = u2, u1
    return l, c0, r0, dc, dr, u1, u2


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
        cell_height(h, off, cols, i, j, c0 + ua * dc, r0 + ua * dr),
        cell_height(h, off, cols, i, j, c0 + um * dc, r0 + um * dr),
        cell_height(h, off, cols, i, j, c0 + ub * dc, r0 + ub * dr),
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
