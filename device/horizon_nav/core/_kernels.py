"""Compiled kernels for terrain sampling and ray marching (numba, cached on disk).

Everything here works on the packed terrain of :mod:`horizon_nav.core.dem.terrain` and on
plain floats, so numba compiles it to tight loops. The Python-facing API lives in
:mod:`horizon_nav.core.raytrace` and :mod:`horizon_nav.core.horizon`.

Acceleration: each layer carries a max-height pyramid. A ray (or a sweep along an azimuth)
advances in blocks of 2^k steps; a block is skipped whole when a bound on the terrain under
its footprint proves it cannot touch the ray (or cannot beat the highest elevation so far).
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
    P_KIND,
    P_LAT0,
    P_LON0,
    P_NLAT,
    P_INVPERIOD,
    P_NLON,
    P_PERIOD,
    P_R0,
    P_RLAT,
    P_RLON,
)

NAN = math.nan
INF = math.inf
MAX_LEVEL = 14
# Normal-vs-radial deflection bound on the Earth (~0.19 deg), for conservative block bounds.
ELLIPSOID_DEFLECTION = 3.4e-3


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
    col = (1 - a) * ((1 - b) * luts[k00] + b * luts[k01]) + a * ((1 - b) * luts[k10] + b * luts[k11])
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
    # int() of a clamped non-negative value is floor; +1 covers ceil.
    i0 = int(min(max(r_lo, 0.0), rows))
    i1 = int(min(max(r_hi + 1.0, -1.0), rows - 1))
    j0 = int(min(max(c_lo, 0.0), cols))
    j1 = int(min(max(c_hi + 1.0, -1.0), cols - 1))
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
def bound_over(lats, lons, n, T):  # type: ignore[no-untyped-def]
    """Upper bound of terrain height over the footprint of n lat/lon points (a short track).

    Returns -inf when the footprint touches no layer.
    """
    _h, pyr, pinfo, linfo, params, luts, _body = T
    best = -INF
    for l in range(linfo.shape[0]):
        c_lo = INF
        c_hi = -INF
        r_lo = INF
        r_hi = -INF
        unmapped = False
        for m in range(n):
            col, row = to_pixel(l, lats[m], lons[m], params, luts, linfo)
            unmapped |= col != col
            c_lo = min(c_lo, col)
            c_hi = max(c_hi, col)
            r_lo = min(r_lo, row)
            r_hi = max(r_hi, row)
        if unmapped:
            # Outside a LUT: be conservative, use the whole layer.
            c_lo = -1e18
            c_hi = 1e18
            r_lo = -1e18
            r_hi = 1e18
        # The track bends between samples: pad by a fraction of its extent plus one pixel.
        pad = 1.0 + 0.05 * max(c_hi - c_lo, r_hi - r_lo)
        best = max(best, pyramid_max(l, c_lo - pad, c_hi + pad, r_lo - pad, r_hi + pad, pyr, pinfo, linfo))
    return best


@njit(cache=True, inline="always")
def geodetic(x, y, z, a, e2):  # type: ignore[no-untyped-def]
    """Body-fixed point -> (lat, lon, height). Sphere exact; ellipsoid one Bowring step."""
    lon = math.atan2(y, x)
    rho = math.hypot(x, y)
    if e2 == 0.0:
        return math.atan2(z, rho), lon, math.sqrt(rho * rho + z * z) - a
    b = a * math.sqrt(1.0 - e2)
    ep2 = e2 / (1.0 - e2)
    beta = math.atan2(a * z, b * rho)
    sb = math.sin(beta)
    cb = math.cos(beta)
    lat = math.atan2(z + ep2 * b * sb * sb * sb, rho - e2 * a * cb * cb * cb)
    sl = math.sin(lat)
    cl = math.cos(lat)
    n = a / math.sqrt(1.0 - e2 * sl * sl)
    if abs(cl) > 0.5:
        h = rho / cl - n
    else:
        h = z / sl - n * (1.0 - e2)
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


@njit(cache=True, inline="always")
def sweep_point(phi, O, U, D, N, T):  # type: ignore[no-untyped-def]
    """Terrain point at central angle phi along the vertical plane (U, D) through O.

    Returns (covered, has_height, x, y, z, lat, lon). On an ellipsoid the point is pulled back
    into the plane (heights lie along the normal, which leaves it).
    """
    body = T[6]
    a = body[0]
    e2 = body[1]
    c = math.cos(phi)
    s = math.sin(phi)
    ux = c * U[0] + s * D[0]
    uy = c * U[1] + s * D[1]
    uz = c * U[2] + s * D[2]
    lat, lon, sx, sy, sz, nx, ny, nz = surface_along(ux, uy, uz, a, e2)
    h, cov = height_at(lat, lon, T)
    if not cov or h != h:
        return cov, False, NAN, NAN, NAN, lat, lon
    px = sx + h * nx
    py = sy + h * ny
    pz = sz + h * nz
    if e2 != 0.0:
        r = math.sqrt(px * px + py * py + pz * pz)
        e = (px * N[0] + py * N[1] + pz * N[2]) / r
        ux -= e * N[0]
        uy -= e * N[1]
        uz -= e * N[2]
        un = math.sqrt(ux * ux + uy * uy + uz * uz)
        lat, lon, sx, sy, sz, nx, ny, nz = surface_along(ux / un, uy / un, uz / un, a, e2)
        h, cov = height_at(lat, lon, T)
        if not cov or h != h:
            return cov, False, NAN, NAN, NAN, lat, lon
        px = sx + h * nx
        py = sy + h * ny
        pz = sz + h * nz
    return True, True, px, py, pz, lat, lon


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
def tan_bound(r_top, r_obs, phi_a, phi_b):  # type: ignore[no-untyped-def]
    """Max over phi in [phi_a, phi_b] of tan(elevation) of a point at radius r_top."""
    if r_top >= r_obs:
        phi = phi_a
    else:
        phi_star = math.acos(r_top / r_obs)
        phi = min(max(phi_star, phi_a), phi_b)
    if phi <= 0.0:
        return INF
    return (r_top * math.cos(phi) - r_obs) / (r_top * math.sin(phi))


@njit(cache=True)
def sweep_march(O, U, D, N, threshold, dphi, phi_max, r_ref, r_obs, curv, margin_h, T):  # type: ignore[no-untyped-def]
    """March one azimuth; only terrain above tan(elevation) ``threshold`` is looked at.

    Returns (best tan, phi of best (NaN if nothing beat the threshold), x, y, z, slant range,
    covered angle, fine samples).
    """
    body = T[6]
    a = body[0]
    e2 = body[1]
    lats = np.empty(3)
    lons = np.empty(3)
    best = threshold
    best_phi = NAN
    bx = by = bz = NAN
    best_rng = NAN
    phi = 0.0
    level = 0
    streak = 0  # consecutive successful skips: grow the block only after two
    covered_to = phi_max
    fine = 0
    while phi < phi_max - 1e-15:
        phi1 = min(phi + dphi * (1 << level), phi_max)
        if level > 0:
            r_surf = 0.0
            for m in range(3):
                f = phi + (phi1 - phi) * 0.5 * m
                c = math.cos(f)
                s = math.sin(f)
                lat_m, lon_m, sx, sy, sz, _nx, _ny, _nz = surface_along(
                    c * U[0] + s * D[0], c * U[1] + s * D[1], c * U[2] + s * D[2], a, e2
                )
                lats[m] = lat_m
                lons[m] = lon_m
                if e2 != 0.0:
                    r_surf = max(r_surf, math.sqrt(sx * sx + sy * sy + sz * sz))
            if covered_at(lats[2], lons[2], T):
                H = bound_over(lats, lons, 3, T)
                skip = H == -INF
                if not skip:
                    # Surface radius over the block: exact on a sphere; on an ellipsoid the
                    # larger sampled radius (monotone in |lat|) plus a margin.
                    r_top = (a if e2 == 0.0 else r_surf + 1.0) + H + margin_h
                    tb = tan_bound(r_top, r_obs, phi, phi1) + curv * phi1 * r_ref
                    skip = tb <= best
                if skip:
                    phi = phi1
                    streak += 1
                    if streak >= 2:
                        level = min(level + 1, MAX_LEVEL)
                        streak = 0
                    continue
            level -= 1
            streak = 0
            continue
        cov, has_h, px, py, pz, _la, _lo = sweep_point(phi1, O, U, D, N, T)
        fine += 1
        if not cov:
            covered_to = phi
            break
        if has_h:
            t, rng = tan_elevation(px, py, pz, O, U)
            t += curv * rng
            if t > best:
                best = t
                best_phi = phi1
                bx, by, bz = px, py, pz
                best_rng = rng
        phi = phi1
        level = 1
        streak = 0
    return best, best_phi, bx, by, bz, best_rng, covered_to, fine


@njit(cache=True)
def sweep_kernel(O, U, Ds, step_m, max_range_m, refraction_k, refine, T):  # type: ignore[no-untyped-def]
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
    n = Ds.shape[0]
    out = np.full((n, 8), NAN)
    N = np.empty(3)
    prev = -INF
    for i in range(n):
        D = Ds[i]
        N[0] = U[1] * D[2] - U[2] * D[1]
        N[1] = U[2] * D[0] - U[0] * D[2]
        N[2] = U[0] * D[1] - U[1] * D[0]
        close = i > 0 and (Ds[i - 1, 0] * D[0] + Ds[i - 1, 1] * D[1] + Ds[i - 1, 2] * D[2]) > 0.9994
        threshold = prev - 0.01 if close and prev > -INF else -INF
        best, best_phi, bx, by, bz, best_rng, covered_to, fine = sweep_march(
            O, U, D, N, threshold, dphi, phi_max, r_ref, r_obs, curv, margin_h, T
        )
        if best_phi != best_phi and threshold > -INF:
            best, best_phi, bx, by, bz, best_rng, covered_to, fine2 = sweep_march(
                O, U, D, N, -INF, dphi, phi_max, r_ref, r_obs, curv, margin_h, T
            )
            fine += fine2
        if best_phi == best_phi and refine > 0:
            # Local refinement: the discrete maximum sits within one step of the true one.
            lo = max(best_phi - dphi, dphi * 1e-3)
            hi = min(best_phi + dphi, covered_to)
            for m in range(2 * refine + 1):
                f = lo + (hi - lo) * m / (2 * refine)
                cov, has_h, px, py, pz, _la, _lo = sweep_point(f, O, U, D, N, T)
                if cov and has_h:
                    t, rng = tan_elevation(px, py, pz, O, U)
                    t += curv * rng
                    if t > best:
                        best = t
                        bx, by, bz = px, py, pz
                        best_rng = rng
        prev = best if best_phi == best_phi else -INF
        out[i, 0] = best if best_phi == best_phi else NAN
        out[i, 1] = best_rng
        out[i, 2] = bx
        out[i, 3] = by
        out[i, 4] = bz
        out[i, 5] = covered_to * r_ref
        out[i, 6] = fine
        out[i, 7] = 0.0 if best_phi == best_phi else 1.0
    return out


@njit(cache=True, inline="always")
def ray_height(O, d, t, refraction_k, a, e2):  # type: ignore[no-untyped-def]
    """(lat, lon, height) of the ray point at distance t, bent down by refraction."""
    lat, lon, h = geodetic(O[0] + t * d[0], O[1] + t * d[1], O[2] + t * d[2], a, e2)
    return lat, lon, h - refraction_k * t * t / (2.0 * a)


@njit(cache=True)
def first_hit(O, d, step_m, max_range_m, refraction_k, substeps, T):  # type: ignore[no-untyped-def]
    """First intersection of the ray O + t d (t in (0, max_range]) with the terrain.

    Returns (status, t): status 1 hit, 0 miss within range, -1 left the coverage first.
    """
    body = T[6]
    a = body[0]
    e2 = body[1]
    lats = np.empty(3)
    lons = np.empty(3)
    t = 0.0
    level = 0
    t_perigee = -(O[0] * d[0] + O[1] * d[1] + O[2] * d[2])
    streak = 0
    while t < max_range_m - 1e-9:
        t1 = min(t + step_m * (1 << level), max_range_m)
        if level > 0:
            hmin = INF
            for m in range(3):
                tm = t + (t1 - t) * 0.5 * m
                la, lo, hm = ray_height(O, d, tm, 0.0, a, e2)
                lats[m] = la
                lons[m] = lo
                hmin = min(hmin, hm)
            if t < t_perigee < t1:
                _la, _lo, hp = ray_height(O, d, t_perigee, 0.0, a, e2)
                hmin = min(hmin, hp)
            if e2 != 0.0:
                hmin -= 0.5 + e2 * (t1 - t) ** 2 / (2.0 * a)
            hmin -= refraction_k * t1 * t1 / (2.0 * a)
            H = bound_over(lats, lons, 3, T)
            if hmin > H and covered_at(lats[2], lons[2], T):
                t = t1
                streak += 1
                if streak >= 2:
                    level = min(level + 1, MAX_LEVEL)
                    streak = 0
                continue
            level -= 1
            streak = 0
            continue
        la, lo, hr = ray_height(O, d, t1, refraction_k, a, e2)
        ht, cov = height_at(la, lo, T)
        if not cov:
            return -1, t
        hit = ht == ht and hr <= ht
        if not hit and substeps > 1:
            # The bilinear surface can poke up between two samples (a grazing ray over a
            # crest): if the pixel-level bound allows it, look between them too.
            la0, lo0, h0 = ray_height(O, d, t, refraction_k, a, e2)
            lats[0] = la0
            lons[0] = lo0
            lats[1] = la
            lons[1] = lo
            if min(h0, hr) <= bound_over(lats, lons, 2, T):
                for m in range(1, substeps):
                    tm = t + (t1 - t) * m / substeps
                    la, lo, hm = ray_height(O, d, tm, refraction_k, a, e2)
                    ht, cov = height_at(la, lo, T)
                    if ht == ht and hm <= ht:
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
        level = 1
        streak = 0
    return 0, max_range_m


@njit(cache=True, inline="always")
def direction_at(el, Hd, U):  # type: ignore[no-untyped-def]
    c = math.cos(el)
    s = math.sin(el)
    d = np.empty(3)
    d[0] = c * Hd[0] + s * U[0]
    d[1] = c * Hd[1] + s * U[1]
    d[2] = c * Hd[2] + s * U[2]
    return d


@njit(cache=True)
def bisect_kernel(O, U, Hs, el0, half_angle, step_m, max_range_m, refraction_k, substeps,
                  atol_m, rtol, max_iter, T):  # type: ignore[no-untyped-def]
    """The paper's bisection between a missing "upper" and a hitting "lower" ray.

    Hs: (N, 3) unit horizontal directions; el0: (N,) starting elevations (the observed rays).
    The rays are rotated in the vertical plane through the body centre, away from it (upper)
    and towards it (lower), by half_angle, widened until they bracket the horizon.
    Returns (N, 7): elevation of the final lower ray, hit distance, hit point x, y, z,
    iterations, status (0 ok, 1 no bracket: nothing hit down to -89 deg, 2 upper never misses,
    3 not converged).
    """
    n = Hs.shape[0]
    out = np.full((n, 7), NAN)
    lim = math.radians(89.0)
    for i in range(n):
        Hd = Hs[i]
        status = 0
        du = half_angle
        up = min(el0[i] + du, lim)
        while True:
            st, _t = first_hit(O, direction_at(up, Hd, U), step_m, max_range_m, refraction_k, substeps, T)
            if st != 1 or up >= lim:
                break
            du *= 2.0
            up = min(el0[i] + du, lim)
        if up >= lim:
            st, _t = first_hit(O, direction_at(up, Hd, U), step_m, max_range_m, refraction_k, substeps, T)
            if st == 1:
                out[i, 6] = 2.0
                continue
        dl = half_angle
        lo = max(el0[i] - dl, -lim)
        while True:
            st, t_lo = first_hit(O, direction_at(lo, Hd, U), step_m, max_range_m, refraction_k, substeps, T)
            if st == 1 or lo <= -lim:
                break
            dl *= 2.0
            lo = max(el0[i] - dl, -lim)
        if st != 1:
            out[i, 6] = 1.0
            continue
        it = 0
        while (up - lo) * t_lo > atol_m + rtol * t_lo:
            if it >= max_iter:
                status = 3
                break
            mid = 0.5 * (up + lo)
            st, tm = first_hit(O, direction_at(mid, Hd, U), step_m, max_range_m, refraction_k, substeps, T)
            if st == 1:
                lo = mid
                t_lo = tm
            else:
                up = mid
            it += 1
        d = direction_at(lo, Hd, U)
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
