"""Compiled loops of the horizon renderer (numba), built on the core ray-marching kernels.

Every pixel's ray is marched with `horizon_nav.core.kernels.rays.first_hit` (the same
function the horizon prediction bisects with), so the rendered skyline and the predicted one
share one definition of "the ray hits the terrain".

Rays are passed unnormalised as ``(x, y, 1)`` (undistorted normalised coordinates): along an
image column they are then linear in the pixel coordinate for a pinhole camera, so a ray between
two pixel centres is their linear interpolation (exactly without distortion; with distortion the
error is second order in a pixel, far below a micro-radian).
"""

from __future__ import annotations

import math

import numpy as np
from numba import njit

from horizon_nav.core.kernels.common import geodetic, marching_kernel
from horizon_nav.core.kernels.rays import first_hit
from horizon_nav.core.kernels.terrain import height_at, to_pixel


@njit(cache=True, inline="always")
def _body_dir(R, rx, ry, rz):  # type: ignore[no-untyped-def]
    """Unit body-frame direction of the camera ray (rx, ry, rz); R = R_body_from_cam."""
    x = R[0, 0] * rx + R[0, 1] * ry + R[0, 2] * rz
    y = R[1, 0] * rx + R[1, 1] * ry + R[1, 2] * rz
    z = R[2, 0] * rx + R[2, 1] * ry + R[2, 2] * rz
    n = math.sqrt(x * x + y * y + z * z)
    return x / n, y / n, z / n


@njit(cache=True, inline="always")
def clear_range(O, d, max_range_m, refraction_k, hmax, T):  # type: ignore[no-untyped-def]
    """The range past which the ray O + t d is above every terrain height (hmax above the
    sphere), capped at max_range_m: nothing is hit beyond it, so the march can stop there.

    Only on a sphere without refraction (else max_range_m): |O + t d| is convex in t, so past
    the larger root of |O + t d| = a + hmax the ray stays outside that sphere.
    """
    body = T[6]
    a = body[0]
    if body[1] != 0.0 or refraction_k != 0.0:
        return max_range_m
    r = a + hmax
    od = O[0] * d[0] + O[1] * d[1] + O[2] * d[2]
    oo = O[0] * O[0] + O[1] * O[1] + O[2] * O[2]
    disc = od * od - oo + r * r
    if disc <= 0.0:
        return max_range_m if oo <= r * r else 1e-3  # (outside and not crossing: misses)
    t_out = -od + math.sqrt(disc)
    return min(max_range_m, max(t_out + 1.0, 1e-3))


@njit(cache=True, inline="always")
def above_horizon(d, E, az0, az_step, table, margin):  # type: ignore[no-untyped-def]
    """True when direction d is more than ``margin`` above the horizon table around its azimuth.

    E (3, 3): R_enu_from_body (radial) at the observer. table (n,): the horizon's elevation at
    azimuths az0 + i az_step (radians; +inf where unknown). The largest of the four samples
    around the ray's azimuth is the bound (a crest between samples is covered by the margin).
    """
    e = E[0, 0] * d[0] + E[0, 1] * d[1] + E[0, 2] * d[2]
    nn = E[1, 0] * d[0] + E[1, 1] * d[1] + E[1, 2] * d[2]
    up = E[2, 0] * d[0] + E[2, 1] * d[1] + E[2, 2] * d[2]
    rel = math.atan2(e, nn) - az0
    rel -= 2.0 * math.pi * math.floor(rel / (2.0 * math.pi) + 0.5)
    x = rel / az_step
    n = table.shape[0]
    if not (x >= 1.0 and x <= n - 3.0):
        return False
    i = int(x)
    bound = max(max(table[i - 1], table[i]), max(table[i + 1], table[i + 2]))
    el = math.atan2(up, math.sqrt(e * e + nn * nn))
    return el > bound + margin


@marching_kernel
def trace_pixels(
    O,
    R,
    rays,
    step_m,
    max_range_m,
    refraction_k,
    substeps,
    hmax,
    E,
    az0,
    az_step,
    table,
    margin,
    T,
    d,
    out_t,
    out_st,
):  # type: ignore[no-untyped-def]
    """First hit of every pixel's ray. rays (H, W, 3) camera frame; d (3,) scratch.

    Rays clearly above the horizon (`above_horizon`; an empty table turns it off) are sky
    without marching. out_t (H, W): hit distance (NaN unless hit); out_st (H, W) int8: 1 hit,
    0 miss (within range, or above all terrain / the horizon), -1 left the coverage.
    """
    h, w = out_t.shape
    for v in range(h):
        for u in range(w):
            d[0], d[1], d[2] = _body_dir(R, rays[v, u, 0], rays[v, u, 1], rays[v, u, 2])
            if above_horizon(d, E, az0, az_step, table, margin):
                out_st[v, u] = 0
                out_t[v, u] = math.nan
                continue
            rng = clear_range(O, d, max_range_m, refraction_k, hmax, T)
            st, t = first_hit(O, d, step_m, rng, refraction_k, substeps, T)
            out_st[v, u] = st
            out_t[v, u] = t if st == 1 else math.nan
    return 0


@marching_kernel
def skyline_crossings(
    O, R, rays, st, step_m, max_range_m, refraction_k, substeps, hmax, T, d, iterations, out_e
):  # type: ignore[no-untyped-def]
    """Sub-pixel sky/terrain boundaries along every column, by bisection between pixel centres.

    For each vertically adjacent pair (v, v + 1) where one ray hits and the other does not,
    out_e[v, u] is the boundary's row coordinate in (v, v + 1) (NaN elsewhere).
    """
    h, w = st.shape
    for u in range(w):
        for v in range(h - 1):
            a = st[v, u] == 1
            b = st[v + 1, u] == 1
            if a == b:
                continue
            lo = 0.0  # fraction towards v + 1 on the side of pixel v's status
            hi = 1.0
            for _ in range(iterations):
                f = 0.5 * (lo + hi)
                rx = (1.0 - f) * rays[v, u, 0] + f * rays[v + 1, u, 0]
                ry = (1.0 - f) * rays[v, u, 1] + f * rays[v + 1, u, 1]
                rz = (1.0 - f) * rays[v, u, 2] + f * rays[v + 1, u, 2]
                d[0], d[1], d[2] = _body_dir(R, rx, ry, rz)
                rng = clear_range(O, d, max_range_m, refraction_k, hmax, T)
                s, _t = first_hit(O, d, step_m, rng, refraction_k, substeps, T)
                if (s == 1) == a:
                    lo = f
                else:
                    hi = f
            out_e[v, u] = v + 0.5 * (lo + hi)
    return 0


@njit(cache=True, inline="always")
def _lunar_lambert_l(phase_rad):  # type: ignore[no-untyped-def]
    """McEwen's limb-darkening weight L(g) of the lunar-Lambert law (g in degrees inside),
    held to [0, 1]: the cubic fit turns negative past about 104 deg of phase (the Sun ahead of
    the camera), which would render sunlit terrain black."""
    g = math.degrees(phase_rad)
    L = 1.0 + g * (-0.019 + g * (2.42e-4 + g * -1.46e-6))
    return min(max(L, 0.0), 1.0)


@marching_kernel
def shade_hits(
    O,
    R,
    rays,
    st,
    hit_t,
    sun,
    law,
    albedo,
    baseline_m,
    shadows,
    shadow_step_m,
    shadow_range_m,
    shadow_lift_m,
    hmax,
    memo_sub,
    memo,
    T,
    d,
    P,
    out,
):  # type: ignore[no-untyped-def]
    """Radiance (reflectance factor times albedo) of every hit pixel; out is left alone elsewhere.

    law 0: Lommel–Seeliger mu0 / (mu0 + mu). law 1: McEwen's lunar-Lambert
    L(g) 2 mu0 / (mu0 + mu) + (1 - L(g)) mu0. mu0 = cos(incidence), mu = cos(emission), from
    the DEM normal by central differences over baseline_m; zero where mu0 <= 0 or where a ray
    from the hit point towards the sun hits the terrain (cast shadow).

    memo (rows * memo_sub, cols * memo_sub) int8 over the first DEM layer's grid, -1 filled:
    the shadow test's result per 1 / memo_sub of a DEM pixel, reused by every later hit in
    that sub-cell (the near field, where many pixels land in one DEM pixel). memo_sub 0: no
    reuse (memo may then be 1 x 1).
    """
    linfo = T[3]
    params = T[4]
    luts = T[5]
    mrows = memo.shape[0]
    mcols = memo.shape[1]
    body = T[6]
    a = body[0]
    e2 = body[1]
    h, w = st.shape
    for v in range(h):
        for u in range(w):
            if st[v, u] != 1:
                continue
            dx, dy, dz = _body_dir(R, rays[v, u, 0], rays[v, u, 1], rays[v, u, 2])
            t = hit_t[v, u]
            px = O[0] + t * dx
            py = O[1] + t * dy
            pz = O[2] + t * dz
            lat, lon, _hh = geodetic(px, py, pz, a, e2)
            sl = math.sin(lat)
            cl = math.cos(lat)
            so = math.sin(lon)
            co = math.cos(lon)
            dlat = baseline_m / a
            dlon = baseline_m / (a * max(cl, 1e-9))
            he, _c = height_at(lat, lon + dlon, T)
            hw, _c = height_at(lat, lon - dlon, T)
            hn, _c = height_at(lat + dlat, lon, T)
            hs, _c = height_at(lat - dlat, lon, T)
            gx = (he - hw) / (2.0 * baseline_m)
            gy = (hn - hs) / (2.0 * baseline_m)
            if gx != gx or gy != gy:
                gx = 0.0
                gy = 0.0
            # normal = up - gx east - gy north (ENU), in the body frame
            ex, ey, ez = -so, co, 0.0
            nx_, ny_, nz_ = -sl * co, -sl * so, cl
            ux, uy, uz = cl * co, cl * so, sl
            nx = ux - gx * ex - gy * nx_
            ny = uy - gx * ey - gy * ny_
            nz = uz - gx * ez - gy * nz_
            nn = math.sqrt(nx * nx + ny * ny + nz * nz)
            nx /= nn
            ny /= nn
            nz /= nn
            mu0 = nx * sun[0] + ny * sun[1] + nz * sun[2]
            if mu0 <= 0.0:
                out[v, u] = 0.0
                continue
            mu = max(-(nx * dx + ny * dy + nz * dz), 0.0)
            if shadows:
                mi = -1
                mj = -1
                known = -1
                if memo_sub > 0:
                    col, row = to_pixel(0, lat, lon, params, luts, linfo)
                    if col >= 0.0 and row >= 0.0:
                        mi = int(row * memo_sub + 0.5)
                        mj = int(col * memo_sub + 0.5)
                        if mi < mrows and mj < mcols:
                            known = memo[mi, mj]
                        else:
                            mi = -1
                if known < 0:
                    P[0] = px + shadow_lift_m * ux
                    P[1] = py + shadow_lift_m * uy
                    P[2] = pz + shadow_lift_m * uz
                    rng = clear_range(P, sun, shadow_range_m, 0.0, hmax, T)
                    s, _ts = first_hit(P, sun, shadow_step_m, rng, 0.0, 1, T)
                    known = 1 if s == 1 else 0
                    if mi >= 0:
                        memo[mi, mj] = known
                if known == 1:
                    out[v, u] = 0.0
                    continue
            if law == 0:
                r = mu0 / (mu0 + mu)
            else:
                cg = -(sun[0] * dx + sun[1] * dy + sun[2] * dz)
                g = math.acos(max(-1.0, min(1.0, cg)))
                L = _lunar_lambert_l(g)
                r = L * 2.0 * mu0 / (mu0 + mu) + (1.0 - L) * mu0
            out[v, u] = albedo * r
    return 0


@njit(cache=True)
def antialias_columns(radiance, st, edges, sky):  # type: ignore[no-untyped-def]
    """Mix sky and terrain in the two pixels around every sub-pixel boundary (box coverage
    along the column; the terrain side's radiance stands for the sliver next to it)."""
    h, w = st.shape
    out = radiance.copy()
    for u in range(w):
        for v in range(h - 1):
            e = edges[v, u]
            if e != e:
                continue
            if st[v + 1, u] == 1:  # sky above, terrain below
                L = radiance[v + 1, u]
                f0 = max(0.0, v + 0.5 - e)  # terrain fraction of pixel v
                f1 = min(1.0, v + 1.5 - e)  # and of pixel v + 1
            else:  # terrain above, sky below
                L = radiance[v, u]
                f0 = min(1.0, e - (v - 0.5))
                f1 = max(0.0, e - (v + 0.5))
            out[v, u] = f0 * L + (1.0 - f0) * sky[v, u]
            out[v + 1, u] = f1 * L + (1.0 - f1) * sky[v + 1, u]
    return out


@njit(cache=True, inline="always")
def _gi(t, sigma):  # type: ignore[no-untyped-def]
    """G(t) = integral of Phi(t / sigma) dt = t Phi(t / sigma) + sigma phi(t / sigma)."""
    z = t / sigma
    return t * 0.5 * math.erfc(-z / math.sqrt(2.0)) + sigma * math.exp(-0.5 * z * z) / math.sqrt(
        2.0 * math.pi
    )


@njit(cache=True, inline="always")
def _piece(j, c, d, sigma):  # type: ignore[no-untyped-def]
    """Share of a unit-radiance piece [c, d] (row coordinates) that a Gaussian of sigma blurs
    into pixel j (the blurred piece integrated over [j - 1/2, j + 1/2])."""
    return (_gi(d - j + 0.5, sigma) - _gi(d - j - 0.5, sigma)) - (
        _gi(c - j + 0.5, sigma) - _gi(c - j - 0.5, sigma)
    )


@njit(cache=True)
def psf_kernel(sigma, radius):  # type: ignore[no-untyped-def]
    """(2 radius + 1,) weights: a unit pixel cell blurred by a Gaussian, integrated over each
    pixel (the exact PSF of a scene that is constant over every pixel)."""
    w = np.empty(2 * radius + 1)
    for k in range(-radius, radius + 1):
        w[k + radius] = _piece(0.0, k - 0.5, k + 0.5, sigma)
    return w


@njit(cache=True)
def blur_columns_with_edges(scene, st, edges, sky, sigma, radius):  # type: ignore[no-untyped-def]
    """Blur every column by the Gaussian PSF, exactly for a scene that is constant over each
    pixel cell except where a sky/terrain boundary splits a cell.

    scene (H, W): radiance per pixel centre. edges (H, W): the boundary between rows v and
    v + 1 (NaN: none). The split cell is the one holding the boundary; its two pieces take the
    sky level and the terrain radiance of the terrain-side pixel. Returns the column-blurred
    (H, W) image; the row direction is blurred separately with `psf_kernel` (separable PSF).
    """
    h, w_ = scene.shape
    w = psf_kernel(sigma, radius)
    cells = scene.copy()
    out = np.zeros((h, w_))
    for u in range(w_):
        # The split cells: give them their terrain value; the sky piece is a correction below.
        for v in range(h - 1):
            e = edges[v, u]
            if e != e:
                continue
            terrain_below = st[v + 1, u] == 1
            cell = v if e < v + 0.5 else v + 1
            T = scene[v + 1, u] if terrain_below else scene[v, u]
            cells[cell, u] = T
        for v in range(h):
            acc = 0.0
            for k in range(-radius, radius + 1):
                j = min(max(v - k, 0), h - 1)  # edge rows repeat (mode "nearest")
                acc += w[k + radius] * cells[j, u]
            out[v, u] = acc
        for v in range(h - 1):
            e = edges[v, u]
            if e != e:
                continue
            terrain_below = st[v + 1, u] == 1
            cell = v if e < v + 0.5 else v + 1
            T = scene[v + 1, u] if terrain_below else scene[v, u]
            S = sky[cell, u]
            # The sky piece of the split cell: [cell - 1/2, e] if the terrain is below.
            lo = cell - 0.5 if terrain_below else e
            hi = e if terrain_below else cell + 0.5
            for j in range(max(cell - radius - 1, 0), min(cell + radius + 2, h)):
                out[j, u] += (S - T) * _piece(float(j), lo, hi, sigma)
    return out


@njit(cache=True)
def blur_rows(img, sigma, radius):  # type: ignore[no-untyped-def]
    """Blur every row with `psf_kernel` (edge pixels repeat)."""
    h, w_ = img.shape
    w = psf_kernel(sigma, radius)
    out = np.empty((h, w_))
    for v in range(h):
        for u in range(w_):
            acc = 0.0
            for k in range(-radius, radius + 1):
                j = min(max(u - k, 0), w_ - 1)
                acc += w[k + radius] * img[v, j]
            out[v, u] = acc
    return out
