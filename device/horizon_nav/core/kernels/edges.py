"""Horizon edge scanning (numba): the first persistent dark-to-light edge along each scan line.

`scan_edges` walks every line of ``A`` (indexed ``A[s, n]``: s along the scan from its start,
n the line) with a derivative-of-Gaussian filter, a running noise estimate that lags behind
the filter's support, a threshold on the gradient relative to that noise, and a persistence test
on the far side of each candidate. See `horizon_nav.core.horizon.extract` for the method.
"""

from __future__ import annotations

import math

import numpy as np
from numba import njit

# Columns of the scan_edges output.
E_POS, E_SIGMA, E_CONTRAST, E_NOISE, E_STATUS, E_BEFORE, E_AFTER, E_PEAK, E_SKIPPED = range(9)
N_COLS = 9
# Status codes (the IntEnum ColumnStatus in extract.py mirrors them).
ST_OK = 0
ST_NO_EDGE = 1
ST_AT_BORDER = 2
ST_OUTLIER = 3
ST_SHADOWED_CREST = 4


@njit(cache=True, inline="always")
def _grad(A, s, n, w, r, sign):  # type: ignore[no-untyped-def]
    g = 0.0
    for k in range(1, r + 1):
        g += w[k] * (float(A[s + k, n]) - float(A[s - k, n]))
    return sign * g


@njit(cache=True, error_model="numpy")
def scan_edges(
    A,
    sign,
    w,
    w_norm,
    dw_norm,
    threshold,
    persist,
    persist_fraction,
    min_contrast,
    min_noise,
    noise_window,
    border,
):  # type: ignore[no-untyped-def]
    """First accepted edge of every line.

    A: (L, N) image values (any dtype / layout) along the scan; sign: +1 for dark-to-light,
    -1 for light-to-dark. w: (r + 1,) half of the antisymmetric derivative filter
    (g(s) = sum_k w[k] (A[s + k] - A[s - k])); w_norm: its white-noise gain; dw_norm: the gain of
    g(s - 1) - g(s + 1). threshold: in sigmas of g. persist: samples of the far-side window;
    persist_fraction: the share of them that must stay above the mid level. min_contrast: DN.
    min_noise: noise floor (DN). noise_window: EMA length. border: samples kept from the ends.

    Returns (N, N_COLS): position along the scan (sub-sample), its sigma, contrast, pixel noise,
    status (ST_*), level before, level after, gradient peak, and the last candidate before the
    accepted edge that failed the far-side tests (NaN: none): a star, or a lit sliver of crest
    over shadowed ground (`extract` tells them apart by their neighbours).
    """
    L = A.shape[0]
    N = A.shape[1]
    r = w.shape[0] - 1
    out = np.full((N, N_COLS), np.nan)
    q = r + 1  # the far-side and near-side windows start this far from the edge
    s_min = max(border, q + persist, r + 1)
    s_max = L - 1 - max(border, q + persist, r + 1)  # last sample with room behind it
    c_gauss = math.sqrt(math.pi / 2.0)  # E|X| = sigma sqrt(2 / pi) for Gaussian X
    for n in range(N):
        out[n, E_STATUS] = ST_NO_EDGE
        # Initial noise: the median |first difference| of the first window (robust to an
        # edge or a star inside it); |d| has median 0.6745 sigma_d for Gaussian d.
        m0 = min(noise_window, L - 1)
        diffs = np.empty(m0)
        for s in range(m0):
            diffs[s] = abs(float(A[s + 1, n]) - float(A[s, n]))
        med = np.median(diffs)
        ema = med / 0.6745 * math.sqrt(2.0 / math.pi)  # as a mean |d|
        delay = r + 2
        s_noise = 0  # next difference index to feed into the EMA
        s = s_min
        g_prev = _grad(A, s - 1, n, w, r, sign)
        g_cur = _grad(A, s, n, w, r, sign)
        while s <= s_max:
            # Feed the noise EMA with the differences up to s - delay (clipped at 4 sigma_d).
            while s_noise < s - delay:
                d = abs(float(A[s_noise + 1, n]) - float(A[s_noise, n]))
                lim = 4.0 * ema * c_gauss
                ema += (min(d, lim) - ema) / noise_window
                s_noise += 1
            sigma_pix = max(ema * c_gauss / math.sqrt(2.0), min_noise)
            g_next = _grad(A, s + 1, n, w, r, sign)
            if g_cur > threshold * sigma_pix * w_norm and g_cur >= g_prev and g_cur > g_next:
                # Levels on both sides, and the far side's persistence.
                before = 0.0
                for k in range(s - q - persist + 1, s - q + 1):
                    before += sign * float(A[k, n])
                before /= persist
                after = 0.0
                d2 = 0.0
                for k in range(s + q, s + q + persist):
                    after += sign * float(A[k, n])
                    if k > s + q:
                        dd = float(A[k, n]) - float(A[k - 1, n])
                        d2 += dd * dd
                after /= persist
                contrast = after - before
                sigma_after = max(math.sqrt(d2 / max(persist - 1, 1) / 2.0), min_noise)
                ok = contrast >= min_contrast and contrast > threshold * math.sqrt(
                    (sigma_pix * sigma_pix + sigma_after * sigma_after) / persist
                )
                if ok:
                    mid = before + 0.5 * contrast
                    n_high = 0
                    for k in range(s + q, s + q + persist):
                        if sign * float(A[k, n]) > mid:
                            n_high += 1
                    ok = n_high >= persist_fraction * persist
                if ok:
                    # Sub-sample peak: a Gaussian through the three samples (parabola in log g),
                    # a parabola when a side sample is not positive.
                    gm, g0, gp = g_prev, g_cur, g_next
                    if gm > 0.0 and gp > 0.0:
                        lm, l0, lp = math.log(gm), math.log(g0), math.log(gp)
                        den = lm - 2.0 * l0 + lp
                        delta = 0.5 * (lm - lp) / den if den < 0.0 else 0.0
                        # d(delta) / d(g -+ 1) ~ +-0.5 / (den g -+ 1)
                        side = 0.5 * (gm + gp)
                        sig = 0.5 * dw_norm / (abs(den) * side) if den < 0.0 else 0.5
                    else:
                        den = gm - 2.0 * g0 + gp
                        delta = 0.5 * (gm - gp) / den if den < 0.0 else 0.0
                        sig = 0.5 * dw_norm / abs(den) if den < 0.0 else 0.5
                    delta = min(0.5, max(-0.5, delta))
                    sigma_edge = math.sqrt(0.5 * (sigma_pix**2 + sigma_after**2))
                    out[n, E_POS] = s + delta
                    out[n, E_SIGMA] = sig * sigma_edge
                    out[n, E_CONTRAST] = contrast
                    out[n, E_NOISE] = sigma_edge
                    out[n, E_STATUS] = ST_OK
                    out[n, E_BEFORE] = sign * before
                    out[n, E_AFTER] = sign * after
                    out[n, E_PEAK] = g0
                    break
                out[n, E_SKIPPED] = s
            g_prev = g_cur
            g_cur = g_next
            s += 1
        if out[n, E_STATUS] == ST_NO_EDGE:
            noise = max(ema * c_gauss / math.sqrt(2.0), min_noise)
            out[n, E_NOISE] = noise
            # A rising gradient where the side windows do not fit (next to either end of the
            # line): the horizon is at the border.
            for s2 in range(r, min(s_min, L - r)):
                if _grad(A, s2, n, w, r, sign) > threshold * noise * w_norm:
                    out[n, E_STATUS] = ST_AT_BORDER
                    break
            for s2 in range(max(s_max + 1, r), L - r):
                if _grad(A, s2, n, w, r, sign) > threshold * noise * w_norm:
                    out[n, E_STATUS] = ST_AT_BORDER
                    break
    return out


@njit(cache=True, inline="always")
def _cdf(z):  # type: ignore[no-untyped-def]
    return 0.5 * math.erfc(-z / math.sqrt(2.0))


@njit(cache=True, inline="always")
def _pdf(z):  # type: ignore[no-untyped-def]
    return math.exp(-0.5 * z * z) / math.sqrt(2.0 * math.pi)


@njit(cache=True, inline="always")
def _esf_row(J, k, x, sg, b, c):  # type: ignore[no-untyped-def]
    """Row k of the step-model Jacobian at offset x (pixel-integrated blurred step and ramp);
    returns the model's two basis values (B0, B1)."""
    zp = (x + 0.5) / sg
    zm = (x - 0.5) / sg
    Pp = _cdf(zp)
    Pm = _cdf(zm)
    pp = _pdf(zp)
    pm = _pdf(zm)
    B0 = ((x + 0.5) * Pp + sg * pp) - ((x - 0.5) * Pm + sg * pm)
    Kp = 0.5 * ((x + 0.5) ** 2 + sg * sg) * Pp + 0.5 * sg * (x + 0.5) * pp
    Km = 0.5 * ((x - 0.5) ** 2 + sg * sg) * Pm + 0.5 * sg * (x - 0.5) * pm
    B1 = Kp - Km
    J[k, 0] = 1.0
    J[k, 1] = B0
    J[k, 2] = B1
    J[k, 3] = -(b * (Pp - Pm) + c * B0)
    J[k, 4] = b * (pp - pm) + c * sg * (Pp - Pm)
    return B0, B1


@njit(cache=True)
def _solve_spd(M, b, p):  # type: ignore[no-untyped-def]
    """Solve M x = b for the leading p x p block of a symmetric positive definite M (Cholesky,
    in place: M's lower triangle is overwritten by the factor, b by x). False if not SPD."""
    for j in range(p):
        d = M[j, j]
        for k in range(j):
            d -= M[j, k] * M[j, k]
        if not d > 0.0:
            return False
        d = math.sqrt(d)
        M[j, j] = d
        for i in range(j + 1, p):
            x = M[i, j]
            for k in range(j):
                x -= M[i, k] * M[j, k]
            M[i, j] = x / d
    for i in range(p):
        x = b[i]
        for k in range(i):
            x -= M[i, k] * b[k]
        b[i] = x / M[i, i]
    for i in range(p - 1, -1, -1):
        x = b[i]
        for k in range(i + 1, p):
            x -= M[k, i] * b[k]
        b[i] = x / M[i, i]
    return True


@njit(cache=True, error_model="numpy")
def fit_esf(A, sign, lines, s0, sigma0, before, after, iterations, fit_sigma):  # type: ignore[no-untyped-def]
    """Least-squares fit of a blurred, pixel-integrated step with a sloped far side per line.

    Samples A[s, n] for s in round(s0) - before .. round(s0) + after; model, x = s - e:
    a + b [G(x + 1/2) - G(x - 1/2)] + c [K(x + 1/2) - K(x - 1/2)] with
    G(t) = t Phi(t / sigma) + sigma phi(t / sigma), K' = G: the sky level a, a step of b and a
    ramp of slope c beyond the edge e, blurred by a Gaussian of sigma and integrated over each
    pixel. Gauss–Newton on (a, b, c, e[, sigma]) from e = s0, sigma = sigma0 (per line).

    Returns (n, 4): e, its standard deviation (fit covariance times the residual variance),
    sigma, converged (1.0 / 0.0).
    """
    n_lines = lines.shape[0]
    m = before + after + 1
    out = np.full((n_lines, 4), np.nan)
    y = np.empty(m)
    J = np.empty((m, 5))
    M = np.empty((5, 5))
    g = np.empty(5)
    p = 5 if fit_sigma else 4
    for i in range(n_lines):
        n = lines[i]
        base = int(s0[i] + 0.5)  # s0 > 0: rounds to nearest
        for k in range(m):
            y[k] = sign * float(A[base - before + k, n])
        a = 0.0
        hi = 0.0
        for k in range(3):
            a += y[k] / 3.0
            hi += y[m - 1 - k] / 3.0
        b = hi - a
        c = 0.0
        e = s0[i]
        sg = sigma0[i]
        converged = False
        rss = 0.0
        var_e = math.nan
        for _it in range(iterations):
            rss = 0.0
            for q in range(5):
                g[q] = 0.0
                for r in range(5):
                    M[q, r] = 0.0
            for k in range(m):
                B0, B1 = _esf_row(J, k, base - before + k - e, sg, b, c)
                res = y[k] - (a + b * B0 + c * B1)
                rss += res * res
                for q in range(p):
                    g[q] += J[k, q] * res
                    for r in range(q + 1):
                        M[q, r] += J[k, q] * J[k, r]
            for q in range(p):
                for r in range(q):
                    M[r, q] = M[q, r]
            ok = _solve_spd(M, g, p)
            if not ok:
                break
            de = min(0.5, max(-0.5, g[3]))
            a += g[0]
            b += g[1]
            c += g[2]
            e += de
            if fit_sigma:
                sg = min(4.0, max(0.2, sg + min(0.5 * sg, max(-0.5 * sg, g[4]))))
            if abs(de) < 1e-4:
                converged = True
                break
        if converged:
            # Covariance of e: (J^T J)^-1 [3, 3] times the residual variance, at the solution.
            for q in range(5):
                for r in range(5):
                    M[q, r] = 0.0
            for k in range(m):
                _esf_row(J, k, base - before + k - e, sg, b, c)
                for q in range(p):
                    for r in range(q + 1):
                        M[q, r] += J[k, q] * J[k, r]
            for q in range(p):
                for r in range(q):
                    M[r, q] = M[q, r]
            for q in range(5):
                g[q] = 1.0 if q == 3 else 0.0
            if _solve_spd(M, g, p):
                var_e = g[3] * rss / max(m - p, 1)
        out[i, 0] = e
        out[i, 1] = math.sqrt(var_e) if var_e == var_e and var_e >= 0.0 else math.nan
        out[i, 2] = sg
        out[i, 3] = 1.0 if converged and abs(e - s0[i]) < 1.0 and b > 0.0 else 0.0
    return out
