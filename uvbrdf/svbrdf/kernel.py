r"""Compiled per-pixel kernels of the Eq. (6) search (numba): score, pick, refit, per pixel.

The vectorised numpy functions of :mod:`uvbrdf.svbrdf.search` define the mathematics (and stay
the reference the tests compare against); this module runs the same per-pixel step compiled,
in parallel over pixels, so that the (pixel x candidate x photo) work of a capture is not spread
over dozens of array passes:

for every pixel p at its level of the schedule,

1. collapse its BRDF :math:`\hat D\mathbf c_p` into a slice along :math:`\theta_h` at the
   pixel's mean :math:`\theta_d` (:meth:`~uvbrdf.svbrdf.search.SliceBank.pixel_tables`);
2. score every candidate normal of Eq. (6)
   (:func:`~uvbrdf.svbrdf.search.score_candidates`, with the per-channel scale refit) plus the
   tilt and smoothness priors, or, for the pixels marked ``full`` (badly fitted pixels at the
   coarse levels, the polish of :mod:`uvbrdf.svbrdf.pipeline`), give every candidate its own NNLS
   fit of the abundances (variable projection);
3. if a candidate beats the current normal, move there and refit the abundances (Eq. 7) with
   the RGB-gain model (:func:`~uvbrdf.svbrdf.search.fit_abundances` ``channels="gain"``) or
   per channel, and update the pixel's relative cost.

After the search, :func:`refine_at` takes Levenberg-Marquardt steps on each normal with the
abundances refitted for every normal tried (variable projection).

It is the longest module of the package, on purpose: numba compiles the kernels together with
the small inlined helpers they call (NNLS, design rows, slice lookups, the image-formation
formula), which cannot be imported from other modules' numpy code without losing the inlining,
and splitting them across files would scatter one compiled unit.

The NNLS is Lawson & Hanson's active-set method (1974, *Solving Least Squares Problems*,
ch. 23) on the normal equations, with a Cholesky factorisation of the passive block.

What keeps a step cheap (where its time goes: docs/reconstruction_notes.md, "Order of work and
memory at scale"): the photos' geometry is computed in one vectorisable pass before the table
lookups; the pixel's slice is summed over its own exemplars only and kept between steps while
its abundances do not change; the variable projection's per-candidate designs and Grams are
float32 (they only rank the candidates; the fit a move keeps is float64) and interpolate rows
precomputed at the current normal's :math:`\theta_h` nodes, where nearly all photos stay at the
fine levels.
"""

from __future__ import annotations

import math

import numpy as np
from numba import njit, prange
from numpy.typing import NDArray

__all__ = ["nnls_gram", "pixel_photo_data", "candidates_at", "search_step", "fit_at",
           "score_at", "prune_at", "design_at", "refine_at"]

HALF_PI = math.pi / 2


@njit(cache=True, nogil=True)
def _chol_solve_masked(g: NDArray, b: NDArray, mask: NDArray, out: NDArray) -> None:
    """Solve g[m, m] x = b[m] for the masked variables (others 0), Cholesky, clamped pivots."""
    k = b.shape[0]
    idx = np.empty(k, np.int64)
    s = 0
    for i in range(k):
        if mask[i]:
            idx[s] = i
            s += 1
    for i in range(k):
        out[i] = 0.0
    if s == 0:
        return
    scale = 1e-300
    for a in range(s):
        v = abs(g[idx[a], idx[a]])
        if v > scale:
            scale = v
    lo = np.zeros((s, s))
    for j in range(s):
        d = g[idx[j], idx[j]]
        for m in range(j):
            d -= lo[j, m] * lo[j, m]
        if d <= 1e-13 * scale:
            d = 1e-13 * scale
        d = math.sqrt(d)
        lo[j, j] = d
        for i in range(j + 1, s):
            t = g[idx[i], idx[j]]
            for m in range(j):
                t -= lo[i, m] * lo[j, m]
            lo[i, j] = t / d
    y = np.empty(s)
    for j in range(s):
        t = b[idx[j]]
        for m in range(j):
            t -= lo[j, m] * y[m]
        y[j] = t / lo[j, j]
    for j in range(s - 1, -1, -1):
        t = y[j]
        for m in range(j + 1, s):
            t -= lo[m, j] * out[idx[m]]
        out[idx[j]] = t / lo[j, j]


@njit(cache=True, nogil=True)
def nnls_gram(g: NDArray, b: NDArray, x0: NDArray, warm: bool, tol: float = 1e-9
              ) -> NDArray:
    r"""NNLS on normal equations, :math:`\min_{x\ge0}\tfrac12 x^\top G x - b^\top x`, one problem.

    The active-set method of Lawson & Hanson (1974, ch. 23), compiled for one problem (the
    batched numpy reference is :func:`uvbrdf.common.nnls.nnls_l1_gram`; it cannot be called
    inside this module's per-pixel loops): the passive set starts at the support of ``x0``
    when ``warm`` (else full for K <= 16, empty above), the inner loop steps back to
    feasibility, the outer loop adds the most violated variable while the objective improves.

    Examples
    --------
    >>> from scipy.optimize import nnls
    >>> rng = np.random.default_rng(0)
    >>> a = rng.normal(size=(20, 4)); y = rng.normal(size=20)
    >>> x = nnls_gram(a.T @ a, a.T @ y, np.zeros(4), False)
    >>> bool(np.allclose(x, nnls(a, y)[0], atol=1e-9))
    True
    """
    k = b.shape[0]
    passive = np.empty(k, np.bool_)
    for i in range(k):
        passive[i] = (x0[i] > 0) if warm else (k <= 16)
    x = np.zeros(k)
    z = np.empty(k)
    scale = 0.0
    gmax = 0.0
    for i in range(k):
        if abs(b[i]) > scale:
            scale = abs(b[i])
        for j in range(k):
            if abs(g[i, j]) > gmax:
                gmax = abs(g[i, j])
    scale = max(scale, gmax * 1e-12) + 1e-300
    f_prev = np.inf
    for _outer in range(3 * k + 5):
        for _inner in range(k + 1):
            _chol_solve_masked(g, b, passive, z)
            anybad = False
            for i in range(k):
                if passive[i] and z[i] <= 0:
                    anybad = True
            if not anybad:
                for i in range(k):
                    x[i] = z[i] if passive[i] else 0.0
                break
            alpha = np.inf
            for i in range(k):
                if passive[i] and z[i] <= 0:
                    den = x[i] - z[i]
                    r = x[i] / den if den != 0 else np.inf
                    if r < alpha:
                        alpha = r
            alpha = min(max(alpha, 0.0), 1.0)
            for i in range(k):
                if passive[i]:
                    bad = z[i] <= 0
                    den = x[i] - z[i]
                    r = x[i] / den if (bad and den != 0) else np.inf
                    x[i] = x[i] + alpha * (z[i] - x[i])
                    if x[i] <= 1e-14 * scale or (bad and r <= alpha + 1e-15):
                        passive[i] = False
                        x[i] = 0.0
                else:
                    x[i] = 0.0
        # optimality: the gradient b - G x must be <= 0 on the zero set
        f = 0.0
        best = -1
        wbest = -np.inf
        for i in range(k):
            gx = 0.0
            for j in range(k):
                gx += g[i, j] * x[j]
            f += 0.5 * x[i] * gx - b[i] * x[i]
            if not passive[i]:
                wi = b[i] - gx
                if wi > wbest:
                    wbest = wi
                    best = i
        if best < 0 or wbest <= tol * scale or not (f < f_prev - 1e-13 * abs(f)):
            break
        f_prev = f
        passive[best] = True
    for i in range(k):
        if x[i] < 0:
            x[i] = 0.0
    return x


@njit(cache=True, nogil=True)
def _acos(x: float) -> float:
    """arccos by Abramowitz & Stegun (1964) 4.4.46, absolute error <= 2e-8 rad."""
    ax = min(abs(x), 1.0)
    r = math.sqrt(1.0 - ax) * (1.5707963050 + ax * (-0.2145988016 + ax * (0.0889789874 + ax * (
        -0.0501743046 + ax * (0.0308918810 + ax * (-0.0170881256 + ax * (0.0066700901 + ax * (
            -0.0012624911))))))))
    return r if x >= 0 else math.pi - r


@njit(cache=True, nogil=True)
def _coords_h(theta_h: float, nh: int) -> tuple[int, float]:
    if theta_h < 0.0:
        theta_h = 0.0
    if theta_h > HALF_PI:
        theta_h = HALF_PI
    u = math.sqrt(theta_h / HALF_PI) * nh
    if u > nh - 1:
        u = nh - 1.0
    i = int(u)
    if i > nh - 2:
        i = max(nh - 2, 0)
    return i, u - i


@njit(cache=True, nogil=True)
def _coords_d(theta_d: float, ntd_grid: int, nj: int) -> tuple[int, int, float]:
    v = theta_d * (ntd_grid / HALF_PI)
    if v < 0.0:
        v = 0.0
    if v > nj - 1:
        v = nj - 1.0
    j = int(v)
    if j > nj - 2:
        j = max(nj - 2, 0)
    return j, min(j + 1, nj - 1), v - j


@njit(cache=True, nogil=True, fastmath=True)
def _photo_at(n0: float, n1: float, n2: float, h0: float, h1: float, h2: float, l0: float,
              l1: float, l2: float, v0: float, v1: float, v2: float, nh: int
              ) -> tuple[float, int, float]:
    """One photo at normal n: the shading (n . l, 0 where light or view is below the surface)
    and the theta_h node and fraction of the half vector h."""
    cl = n0 * l0 + n1 * l1 + n2 * l2
    cv = n0 * v0 + n1 * v1 + n2 * v2
    shade = cl if (cl > 0 and cv > 0) else 0.0
    ch = min(max(n0 * h0 + n1 * h1 + n2 * h2, -1.0), 1.0)
    i, f = _coords_h(_acos(ch), nh)
    return shade, i, f


@njit(cache=True, nogil=True, fastmath=True)
def _photos_at(n0: float, n1: float, n2: float, geo: NDArray, nh: int, shade: NDArray,
               node: NDArray, frac: NDArray) -> None:
    """:func:`_photo_at` for every photo (rows of :func:`_geo_rows`): a loop without table
    gathers, so that it vectorises; the gathers follow in their own loops."""
    for q in range(geo.shape[1]):
        shade[q], node[q], frac[q] = _photo_at(n0, n1, n2, geo[0, q], geo[1, q], geo[2, q],
                                               geo[3, q], geo[4, q], geo[5, q], geo[6, q],
                                               geo[7, q], geo[8, q], nh)


@njit(cache=True, nogil=True)
def _geo_rows(half: NDArray, light: NDArray, view: NDArray, irr: NDArray, geo: NDArray,
              irr_t: NDArray) -> None:
    """A pixel's photos as contiguous rows: geo (9, Q) the half, light and view vectors,
    irr_t (3, Q) the irradiance per channel."""
    for q in range(half.shape[0]):
        for i in range(3):
            geo[i, q] = half[q, i]
            geo[3 + i, q] = light[q, i]
            geo[6 + i, q] = view[q, i]
            irr_t[i, q] = irr[q, i]


@njit(cache=True, nogil=True, fastmath=True)
def _design_rows(n0: float, n1: float, n2: float, geo: NDArray, theta_d: NDArray,
                 irr_t: NDArray, bank: NDArray, ntd_grid: int, out: NDArray, buf: NDArray,
                 shade: NDArray, node: NDArray, frac: NDArray) -> None:
    """B[c, k, q] of Eq. (5) at normal n (bilinear in sqrt theta_h and theta_d), channel-major
    with the photos last so that the sums over photos below run over contiguous memory.

    Three passes: the geometry of every photo (no gathers, vectorises), the bilinear lookups
    photo-major into ``buf`` (Q, 3 K) (contiguous exemplar rows), then the shading per channel
    into ``out`` (contiguous stores, where one pass would scatter into ``out``; the measurement:
    docs/reconstruction_notes.md, "Threads and compiled kernels").  ``buf``, ``shade``,
    ``node``, ``frac`` are work arrays."""
    nq = geo.shape[1]
    nh, nj, k = bank.shape[0], bank.shape[1], bank.shape[2]
    m = k * 3
    flat = bank.reshape((nh, nj, m))
    _photos_at(n0, n1, n2, geo, nh, shade, node, frac)
    for q in range(nq):
        i = node[q]
        f = frac[q]
        j, j1, gd = _coords_d(theta_d[q], ntd_grid, nj)
        a00 = flat[i, j]
        a01 = flat[i, j1]
        a10 = flat[i + 1, j]
        a11 = flat[i + 1, j1]
        bq = buf[q]
        for t in range(m):
            lo = a00[t] + gd * (a01[t] - a00[t])
            hi = a10[t] + gd * (a11[t] - a10[t])
            bq[t] = lo + f * (hi - lo)
    for c in range(3):
        for kk in range(k):
            o = out[c, kk]
            col = kk * 3 + c
            for q in range(nq):
                o[q] = buf[q, col] * shade[q] * irr_t[c, q]


@njit(cache=True, nogil=True)
def _design(n0: float, n1: float, n2: float, half: NDArray, light: NDArray, view: NDArray,
            theta_d: NDArray, irr: NDArray, bank: NDArray, ntd_grid: int, out: NDArray) -> None:
    """:func:`_design_rows` from a pixel's (Q, 3) arrays (allocates its work arrays)."""
    nq = half.shape[0]
    geo = np.empty((9, nq))
    irr_t = np.empty((3, nq))
    _geo_rows(half, light, view, irr, geo, irr_t)
    _design_rows(n0, n1, n2, geo, theta_d, irr_t, bank, ntd_grid, out,
                 np.empty((nq, bank.shape[2] * 3)), np.empty(nq), np.empty(nq, np.int64),
                 np.empty(nq))


@njit(cache=True, nogil=True)
def _channels_first(obs: NDArray) -> NDArray:
    """(Q, 3) -> contiguous (3, Q) float64."""
    nq = obs.shape[0]
    out = np.empty((3, nq))
    for q in range(nq):
        for c in range(3):
            out[c, q] = obs[q, c]
    return out


@njit(cache=True, nogil=True)
def _atom_table_of(bank: NDArray, idx: NDArray, td: float, ntd_grid: int, out: NDArray) -> None:
    """:func:`_atom_table` of the exemplars ``idx``: out[a * 3 + c, i] for exemplar idx[a]."""
    nh, nj = bank.shape[0], bank.shape[1]
    j, j1, gd = _coords_d(td, ntd_grid, nj)
    for i in range(nh):
        for a in range(idx.size):
            kk = idx[a]
            for c in range(3):
                out[a * 3 + c, i] = bank[i, j, kk, c] + gd * (bank[i, j1, kk, c]
                                                              - bank[i, j, kk, c])


@njit(cache=True, nogil=True)
def _support(cv: NDArray) -> NDArray:
    """Indices of the exemplars an abundance vector (K, 3) uses (at least one)."""
    k = cv.shape[0]
    idx = np.empty(k, np.int64)
    s = 0
    for a in range(k):
        if cv[a, 0] + cv[a, 1] + cv[a, 2] > 0:
            idx[s] = a
            s += 1
    if s == 0:
        idx[0] = 0
        s = 1
    return idx[:s]


@njit(cache=True, nogil=True, fastmath=True)
def _atom_rows(atab: NDArray, node: NDArray, t0: NDArray, dt: NDArray) -> None:
    """The exemplar slices ``atab`` (3 K, n_h) at each photo's theta_h node: t0[m, q] =
    atab[m, node[q]] and the step to the next node dt[m, q] (so that a design at nearby
    normals, whose photos fall on the same nodes, needs no table lookups)."""
    for m in range(atab.shape[0]):
        row = atab[m]
        for q in range(node.shape[0]):
            i = node[q]
            a0 = row[i]
            t0[m, q] = a0
            dt[m, q] = row[i + 1] - a0


@njit(cache=True, nogil=True, fastmath=True)
def _design_td(n0: float, n1: float, n2: float, geo: NDArray, irr_t: NDArray, atab: NDArray,
               k: int, out: NDArray, shade: NDArray, node: NDArray, frac: NDArray,
               node0: NDArray, t0: NDArray, dt: NDArray) -> None:
    """:func:`_design` with every photo at the pixel's mean theta_d (the exemplar slices
    ``atab`` (3 K, n_h) of :func:`_atom_table`, irradiance ``irr_t`` (3, Q)): the
    per-candidate fits of the variable projection.  The photos whose theta_h node is
    ``node0`` (the current normal's, most of them at the fine levels) interpolate the rows
    ``t0``, ``dt`` of :func:`_atom_rows` without lookups; the others read ``atab`` (the same
    values either way).  ``shade``, ``node``, ``frac`` (Q,) are work arrays."""
    nq = geo.shape[1]
    _photos_at(n0, n1, n2, geo, atab.shape[1], shade, node, frac)
    for c in range(3):
        for kk in range(k):
            m = kk * 3 + c
            o = out[c, kk]
            a = t0[m]
            d = dt[m]
            for q in range(nq):
                o[q] = (a[q] + frac[q] * d[q]) * shade[q] * irr_t[c, q]
    for q in range(nq):
        if node[q] != node0[q]:
            i = node[q]
            f = frac[q]
            for c in range(3):
                sc = shade[q] * irr_t[c, q]
                for kk in range(k):
                    row = atab[kk * 3 + c]
                    a0 = row[i]
                    out[c, kk, q] = (a0 + f * (row[i + 1] - a0)) * sc


@njit(cache=True, nogil=True, fastmath=True)
def _grams(bq: NDArray, obs_t: NDArray, w: NDArray, gram: NDArray, rhs: NDArray) -> None:
    """Per-channel normal equations: gram[c] = B_c^T W B_c, rhs[c] = B_c^T W y_c
    (bq (3, K, Q), obs_t (3, Q))."""
    k, nq = bq.shape[1], bq.shape[2]
    wb = np.empty(nq)
    for c in range(3):
        for a in range(k):
            for q in range(nq):
                wb[q] = w[q] * bq[c, a, q]
            t = 0.0
            for q in range(nq):
                t += wb[q] * obs_t[c, q]
            rhs[c, a] = t
            for b2 in range(a, k):
                t = 0.0
                for q in range(nq):
                    t += wb[q] * bq[c, b2, q]
                gram[c, a, b2] = t
                gram[c, b2, a] = t


@njit(cache=True, nogil=True, fastmath=True)
def _grams32(bq: NDArray, obs_t: NDArray, w: NDArray, gram: NDArray, rhs: NDArray) -> None:
    """:func:`_grams` on a float32 design with float32 sums (twice the SIMD width): the
    variable projection's per-candidate fits, which only rank the candidates (the fit a move
    keeps is redone in float64, so the errors do not change: docs/reconstruction_notes.md,
    "Compiled kernels")."""
    k, nq = bq.shape[1], bq.shape[2]
    wb = np.empty(nq, np.float32)
    for c in range(3):
        for a in range(k):
            for q in range(nq):
                wb[q] = w[q] * bq[c, a, q]
            t = np.float32(0.0)
            for q in range(nq):
                t += wb[q] * obs_t[c, q]
            rhs[c, a] = t
            for b2 in range(a, k):
                t = np.float32(0.0)
                for q in range(nq):
                    t += wb[q] * bq[c, b2, q]
                gram[c, a, b2] = t
                gram[c, b2, a] = t


@njit(cache=True, nogil=True)
def _fit(gram: NDArray, rhs: NDArray, c_prev: NDArray, mu: float, prior: NDArray,
         has_prior: bool, l1: float, l1w: NDArray, gain: bool, n_alt: int, out: NDArray) -> None:
    """Abundances from the per-channel normal equations, like ``fit_abundances``."""
    k = rhs.shape[1]
    if not gain:
        for c in range(3):
            gm = gram[c].copy()
            rm = rhs[c].copy()
            tr = 0.0
            for a in range(k):
                tr += gm[a, a]
            if mu > 0:
                unit = tr / k + 1e-30
                for a in range(k):
                    gm[a, a] += mu * unit
                    if has_prior:
                        rm[a] += mu * unit * prior[a, c]
            else:
                for a in range(k):
                    gm[a, a] += 1e-12 * tr / k
            if l1 > 0:
                tr2 = 0.0
                for a in range(k):
                    tr2 += gm[a, a]
                for a in range(k):
                    rm[a] -= l1 * tr2 / k * l1w[a, c]
            x0 = np.empty(k)
            for a in range(k):
                x0[a] = c_prev[a, c]
            x = nnls_gram(gm, rm, x0, True)
            for a in range(k):
                out[a, c] = x[a]
        return
    # RGB gain: c_kc = a_k g_c
    g = np.empty(3)
    tot = 0.0
    for c in range(3):
        s = 0.0
        for a in range(k):
            s += c_prev[a, c]
        g[c] = s
        tot += s
    mean = tot / 3
    for c in range(3):
        g[c] = g[c] / max(mean, 1e-30) if tot > 0 else 1.0
    a_prev = np.empty(k)
    for a in range(k):
        a_prev[a] = (c_prev[a, 0] + c_prev[a, 1] + c_prev[a, 2]) / 3
    pri = np.zeros(k)
    if has_prior:
        for a in range(k):
            pri[a] = (prior[a, 0] + prior[a, 1] + prior[a, 2]) / 3
    av = np.zeros(k)
    gm = np.empty((k, k))
    rm = np.empty(k)
    for _ in range(max(1, n_alt)):
        for a in range(k):
            rm[a] = g[0] * rhs[0, a] + g[1] * rhs[1, a] + g[2] * rhs[2, a]
            for b2 in range(k):
                gm[a, b2] = (g[0] * g[0] * gram[0, a, b2] + g[1] * g[1] * gram[1, a, b2]
                             + g[2] * g[2] * gram[2, a, b2])
        tr = 0.0
        for a in range(k):
            tr += gm[a, a]
        unit = tr / k + 1e-30
        if mu > 0:
            for a in range(k):
                gm[a, a] += mu * unit
                if has_prior:
                    rm[a] += mu * unit * pri[a]
        else:
            for a in range(k):
                gm[a, a] += 1e-12 * unit
        av = nnls_gram(gm, rm, a_prev, True)
        a_prev = av
        gn = np.empty(3)
        for c in range(3):
            num = 0.0
            den = 0.0
            for a in range(k):
                num += av[a] * rhs[c, a]
                t = 0.0
                for b2 in range(k):
                    t += gram[c, a, b2] * av[b2]
                den += av[a] * t
            gn[c] = max(num, 0.0) / den if den > 0 else 0.0
        m = (gn[0] + gn[1] + gn[2]) / 3
        for c in range(3):
            g[c] = gn[c] / m if m > 0 else 1.0
    num = 0.0
    den = 0.0
    for c in range(3):
        for a in range(k):
            num += g[c] * av[a] * rhs[c, a]
            t = 0.0
            for b2 in range(k):
                t += gram[c, a, b2] * av[b2]
            den += g[c] * g[c] * av[a] * t
    sc = max(num, 0.0) / den if den > 0 else 0.0
    for a in range(k):
        for c in range(3):
            out[a, c] = av[a] * g[c] * sc


@njit(cache=True, nogil=True, fastmath=True)
def _cost(bq: NDArray, cv: NDArray, obs_t: NDArray, w: NDArray) -> float:
    """Weighted squared residual sum_q,c w_q (y_qc - sum_k B_ckq c_kc)^2."""
    k, nq = bq.shape[1], bq.shape[2]
    pred = np.empty(nq)
    r = 0.0
    for c in range(3):
        for q in range(nq):
            pred[q] = obs_t[c, q]
        for a in range(k):
            x = cv[a, c]
            if x != 0.0:
                for q in range(nq):
                    pred[q] -= x * bq[c, a, q]
        for q in range(nq):
            r += w[q] * pred[q] * pred[q]
    return r


@njit(cache=True, nogil=True, fastmath=True)
def _pixel_table(bank: NDArray, cp: NDArray, td: float, ntd_grid: int, tab: NDArray) -> None:
    """The pixel's BRDF slice along theta_h at theta_d = td: tab[i, c] = sum_k c_kc D_kc
    (over the exemplars the pixel uses)."""
    nh, nj, k = bank.shape[0], bank.shape[1], bank.shape[2]
    j, j1, gd = _coords_d(td, ntd_grid, nj)
    flat = bank.reshape((nh, nj, k * 3))
    w0 = np.empty(k * 3)
    w1 = np.empty(k * 3)
    cols = np.empty(k * 3, np.int64)
    m = 0
    for kk in range(k):
        if cp[kk, 0] == 0.0 and cp[kk, 1] == 0.0 and cp[kk, 2] == 0.0:
            continue
        for ch in range(3):
            cols[m] = kk * 3 + ch
            w0[m] = cp[kk, ch] * (1.0 - gd)
            w1[m] = cp[kk, ch] * gd
            m += 1
    for i in range(nh):
        b0 = flat[i, j]
        b1 = flat[i, j1]
        t0 = t1 = t2 = 0.0
        for a in range(0, m, 3):
            c0 = cols[a]
            t0 += w0[a] * b0[c0] + w1[a] * b1[c0]
            t1 += w0[a + 1] * b0[c0 + 1] + w1[a + 1] * b1[c0 + 1]
            t2 += w0[a + 2] * b0[c0 + 2] + w1[a + 2] * b1[c0 + 2]
        tab[i, 0] = t0
        tab[i, 1] = t1
        tab[i, 2] = t2


@njit(cache=True, nogil=True)
def _score_prep(irr: NDArray, obs: NDArray, w: NDArray, wt: NDArray, yy: NDArray) -> None:
    """Per-pixel, candidate-independent parts of :func:`_score_one` as contiguous rows (the
    geometry rows come from :func:`_geo_rows`): wt (6, Q) w E y and w E^2 per channel, yy (3,)
    sum w y^2."""
    nq = irr.shape[0]
    yy[:] = 0.0
    for q in range(nq):
        wq = w[q] if w[q] > 0 else 0.0
        for c in range(3):
            wt[c, q] = wq * irr[q, c] * obs[q, c]
            wt[3 + c, q] = wq * irr[q, c] * irr[q, c]
            yy[c] += wq * obs[q, c] * obs[q, c]


@njit(cache=True, nogil=True, fastmath=True)
def _score_one(n0: float, n1: float, n2: float, geo: NDArray, wt: NDArray, yy: NDArray,
               tab: NDArray, refit_scale: bool, shade: NDArray, node: NDArray, frac: NDArray
               ) -> float:
    """Weighted squared residual of one candidate normal with the pixel's slice ``tab``
    (Eq. 6; with the exact per-channel scale refit when ``refit_scale``), on the rows of
    :func:`_geo_rows` and :func:`_score_prep` (``shade``, ``node``, ``frac``: work arrays)."""
    nq = geo.shape[1]
    _photos_at(n0, n1, n2, geo, tab.shape[0], shade, node, frac)
    yp0 = yp1 = yp2 = 0.0
    pp0 = pp1 = pp2 = 0.0
    for q in range(nq):
        i = node[q]
        f = frac[q]
        sh = shade[q]
        a0 = tab[i, 0] + f * (tab[i + 1, 0] - tab[i, 0])
        a1 = tab[i, 1] + f * (tab[i + 1, 1] - tab[i, 1])
        a2 = tab[i, 2] + f * (tab[i + 1, 2] - tab[i, 2])
        s2 = sh * sh
        yp0 += sh * a0 * wt[0, q]
        yp1 += sh * a1 * wt[1, q]
        yp2 += sh * a2 * wt[2, q]
        pp0 += s2 * a0 * a0 * wt[3, q]
        pp1 += s2 * a1 * a1 * wt[4, q]
        pp2 += s2 * a2 * a2 * wt[5, q]
    if refit_scale:
        total = (yy[0] - (max(yp0, 0.0) / pp0 if pp0 > 0 else 0.0) * yp0
                 + yy[1] - (max(yp1, 0.0) / pp1 if pp1 > 0 else 0.0) * yp1
                 + yy[2] - (max(yp2, 0.0) / pp2 if pp2 > 0 else 0.0) * yp2)
    else:
        total = (yy[0] - 2 * yp0 + pp0) + (yy[1] - 2 * yp1 + pp1) + (yy[2] - 2 * yp2 + pp2)
    return max(total, 0.0)


@njit(cache=True, parallel=True)
def score_at(cand: NDArray, half: NDArray, light: NDArray, view: NDArray, td_mean: NDArray,
             irr: NDArray, obs: NDArray, w: NDArray, c: NDArray, bank: NDArray, ntd_grid: int,
             refit_scale: bool, out: NDArray) -> None:
    """Data cost of every candidate (P, C) like :func:`uvbrdf.svbrdf.search.score_candidates`
    (not divided by the pixel's energy)."""
    nh = bank.shape[0]
    nq = half.shape[1]
    for p in prange(cand.shape[0]):
        tab = np.empty((nh, 3))
        _pixel_table(bank, c[p], td_mean[p], ntd_grid, tab)
        geo = np.empty((9, nq))
        wt = np.empty((6, nq))
        yy = np.empty(3)
        _geo_rows(half[p], light[p], view[p], irr[p], geo, np.empty((3, nq)))
        _score_prep(irr[p], obs[p], w[p], wt, yy)
        shade = np.empty(nq)
        node = np.empty(nq, np.int64)
        frac = np.empty(nq)
        for ci in range(cand.shape[1]):
            out[p, ci] = _score_one(cand[p, ci, 0], cand[p, ci, 1], cand[p, ci, 2], geo, wt, yy,
                                     tab, refit_scale, shade, node, frac)


@njit(cache=True, parallel=True)
def pixel_photo_data(points: NDArray, light_pos: NDArray, camera_pos: NDArray,
                     light_axes: NDArray, light_int: NDArray, falloff: float,
                     intensities: NDArray, valid: NDArray, half: NDArray, light: NDArray,
                     view: NDArray, theta_d: NDArray, irr: NDArray, obs: NDArray, w: NDArray,
                     energy: NDArray, td_mean: NDArray) -> None:
    """Per pixel and photo, what the search reads (pixel-major, one pass): the geometry of
    :meth:`uvbrdf.capture.stack.AlignedStack.geometry` (unit light and view directions, irradiance
    E_q a_q / r^2 with the flash's falloff ``cos^falloff``), the half vector and theta_d, the
    observations with their validity weights (non-finite observations masked), the pixel's
    weighted energy and mean theta_d.

    Inputs: points (P, 3) world points; light_pos, camera_pos, light_axes, light_int (Q, 3);
    intensities (Q, P, 3); valid (Q, P).  Outputs: half, light, view, irr, obs (P, Q, 3),
    theta_d, w (P, Q) float32; energy (P,) float64; td_mean (P,) float32.
    """
    n_p = points.shape[0]
    n_q = light_pos.shape[0]
    for p in prange(n_p):
        e = 0.0
        tsum = 0.0
        wsum = 0.0
        for q in range(n_q):
            lx = light_pos[q, 0] - points[p, 0]
            ly = light_pos[q, 1] - points[p, 1]
            lz = light_pos[q, 2] - points[p, 2]
            vx = camera_pos[q, 0] - points[p, 0]
            vy = camera_pos[q, 1] - points[p, 1]
            vz = camera_pos[q, 2] - points[p, 2]
            ld = math.sqrt(lx * lx + ly * ly + lz * lz)
            vd = math.sqrt(vx * vx + vy * vy + vz * vz)
            lx, ly, lz = lx / ld, ly / ld, lz / ld
            vx, vy, vz = vx / vd, vy / vd, vz / vd
            cos_a = -(lx * light_axes[q, 0] + ly * light_axes[q, 1] + lz * light_axes[q, 2])
            cos_a = min(max(cos_a, 0.0), 1.0)
            fall = cos_a ** falloff if falloff != 0 else 1.0
            # the float32 directions, as the (Q, H, W) geometry stores them
            l0, l1, l2 = np.float32(lx), np.float32(ly), np.float32(lz)
            v0, v1, v2 = np.float32(vx), np.float32(vy), np.float32(vz)
            light[p, q, 0], light[p, q, 1], light[p, q, 2] = l0, l1, l2
            view[p, q, 0], view[p, q, 1], view[p, q, 2] = v0, v1, v2
            s0, s1, s2 = l0 + v0, l1 + v1, l2 + v2
            d0, d1, d2 = l0 - v0, l1 - v1, l2 - v2
            sn = math.sqrt(s0 * s0 + s1 * s1 + s2 * s2)
            half[p, q, 0], half[p, q, 1], half[p, q, 2] = s0 / sn, s1 / sn, s2 / sn
            td = math.atan2(math.sqrt(d0 * d0 + d1 * d1 + d2 * d2), sn)
            theta_d[p, q] = td
            finite = True
            for c in range(3):
                irr[p, q, c] = light_int[q, c] * (fall / (ld * ld))
                if not math.isfinite(intensities[q, p, c]):
                    finite = False
            wq = 1.0 if (valid[q, p] and finite) else 0.0
            w[p, q] = wq
            for c in range(3):
                y = intensities[q, p, c] if finite else 0.0
                obs[p, q, c] = y
                e += wq * np.float64(np.float32(y)) ** 2
            tsum += wq * np.float32(td)  # type: ignore[assignment]
            wsum += wq
        energy[p] = e
        td_mean[p] = tsum / max(wsum, 1.0)


@njit(cache=True, parallel=True)
def candidates_at(normals: NDArray, t_theta: NDArray, t_phi: NDArray, n_theta: int, n_phi: int,
                  max_tilt: float, out: NDArray) -> None:
    """:func:`uvbrdf.svbrdf.search.candidate_normals` compiled: the Eq. (6) grid around every
    normal (P, 3) with its own thresholds ``t_theta``, ``t_phi`` (P,), written to the first
    ``1 + n_theta * n_phi`` candidates of ``out`` (P, C, 3) float32 (the current normal
    first; the window's centre an exact copy of it; polar windows as rings over the full
    azimuth circle)."""
    m = n_theta * n_phi
    rings = max(n_theta - 1, 1)
    per = max(int(math.ceil((m - 1) / rings)), 1)
    # the polar window's nodes (fraction of th0 + T, azimuth offset), as candidate_normals
    ft = np.zeros(m)
    fp = np.zeros(m)
    for a in range(1, m):
        r = (a - 1) // per
        if r < rings:
            ft[a] = (r + 1) / rings
            fp[a] = ((a - 1) % per) / per * 2 * math.pi + r * (math.pi / per)
    centre = (n_theta // 2) * n_phi + n_phi // 2 if (n_theta % 2 == 1 and n_phi % 2 == 1) \
        else -1
    for p in prange(normals.shape[0]):
        x = np.float64(normals[p, 0])
        y = np.float64(normals[p, 1])
        z = np.float64(normals[p, 2])
        nrm = math.sqrt(x * x + y * y + z * z)
        th0 = math.atan2(math.hypot(x, y), z)
        ph0 = math.atan2(y, x)
        tt = t_theta[p]
        tp = t_phi[p]
        polar = th0 <= tt
        out[p, 0, 0] = x / nrm
        out[p, 0, 1] = y / nrm
        out[p, 0, 2] = z / nrm
        for a in range(m):
            if polar:
                th = (th0 + tt) * ft[a]
                ph = ph0 + fp[a]
            else:
                it, ip = a // n_phi, a % n_phi
                th = th0 + (tt * (-1.0 + 2.0 * it / (n_theta - 1)) if n_theta > 1 else 0.0)
                ph = ph0 + (tp * (-1.0 + 2.0 * ip / (n_phi - 1)) if n_phi > 1 else 0.0)
            if a == centre and not polar:
                out[p, 1 + a, 0] = out[p, 0, 0]
                out[p, 1 + a, 1] = out[p, 0, 1]
                out[p, 1 + a, 2] = out[p, 0, 2]
                continue
            if th < 0:
                ph += math.pi
            th = min(abs(th), max_tilt)
            st = math.sin(th)
            out[p, 1 + a, 0] = st * math.cos(ph)
            out[p, 1 + a, 1] = st * math.sin(ph)
            out[p, 1 + a, 2] = math.cos(th)


@njit(cache=True, parallel=True)
def search_step(rows: NDArray, cand: NDArray, half: NDArray, light: NDArray, view: NDArray,
                theta_d: NDArray, td_mean: NDArray, irr: NDArray, obs: NDArray, w: NDArray,
                energy: NDArray, c: NDArray, cost: NDArray, bank: NDArray, ntd_grid: int,
                full: NDArray, tabs: NDArray, tab_ok: NDArray,
                alpha: float, beta: float, nbar: NDArray, mu: float, cbar: NDArray,
                has_prior: bool, l1: float, l1w: NDArray, gain: bool, n_alt: int,
                refit_scale: bool, vp_support: bool, normals_out: NDArray, c_out: NDArray,
                cost_out: NDArray, moved: NDArray) -> None:
    """One step of the pixel-wise search for P pixels (see the module docstring).

    Arrays: rows (P,) the pixels' rows in the data arrays half, light, view (N, Q, 3),
    theta_d (N, Q), td_mean (N,), irr, obs (N, Q, 3), w (N, Q), energy (N,) (a whole tile,
    so that the active pixels need no copies); cand (P, C, 3) candidate normals (candidate
    0 = current);
    c (P, K, 3) current abundances; cost (P,) current relative cost; bank (n_h, J, K, 3) the
    exemplar slices; full (P,) bool, variable projection for that pixel; tabs (N, n_h, 3),
    tab_ok (N,) bool: a cache of the pixels' slices (valid where tab_ok; a step that moves
    a pixel refits its abundances and clears its flag; N = 0: no cache); nbar (P, 3),
    cbar (P, K, 3) neighbourhood means (used when beta / mu > 0); l1w (K, 3).
    ``vp_support``: the variable projection ranks the candidates with the exemplars the
    pixel's fit uses (a share can shrink to zero; the update of a pixel that moves refits on
    all of them, so an exemplar can still enter), as the refinement's Jacobian does
    (:func:`refine_at`).
    Outputs normals_out (P, 3), c_out (P, K, 3), cost_out (P,), moved (P,) bool.
    """
    p_n, n_c = cand.shape[0], cand.shape[1]
    nq = half.shape[1]
    nh, k = bank.shape[0], bank.shape[2]
    cached = tabs.shape[0] > 0
    for p in prange(p_n):
        r = rows[p]
        e = energy[r] if energy[r] > 0 else 1.0
        # 1. the pixel's slice along theta_h at its mean theta_d (scale refit; kept between
        # steps while the abundances do not change) or every exemplar's (variable projection)
        tab = tabs[r] if cached else np.empty((nh, 3))
        # the exemplars of the per-candidate fits (variable projection): all, or the support
        sup = np.arange(k)
        if full[p] and vp_support:
            sup = _support(c[p])
        ks = sup.size
        atab = np.empty((3 * ks, nh) if full[p] else (1, 1))
        node0 = np.empty(nq if full[p] else 1, np.int64)
        t0 = np.empty((3 * ks, nq) if full[p] else (1, 1))
        dt = np.empty((3 * ks, nq) if full[p] else (1, 1))
        if full[p]:
            _atom_table_of(bank, sup, td_mean[r], ntd_grid, atab)
        elif not (cached and tab_ok[r]):
            _pixel_table(bank, c[p], td_mean[r], ntd_grid, tab)
            if cached:
                tab_ok[r] = True
        bq = np.empty((3, k, nq))
        obs_t = _channels_first(obs[r])
        bq32 = np.empty((3, ks, nq) if full[p] else (1, 1, 1), np.float32)
        obs32 = obs_t.astype(np.float32) if full[p] else np.empty((1, 1), np.float32)
        gram = np.empty((3, k, k))
        rhs = np.empty((3, k))
        cv = np.empty((k, 3))
        # the per-candidate fits' work arrays, on the exemplars ``sup``
        kf = ks if full[p] else 1
        gram_s = np.empty((3, kf, kf))
        rhs_s = np.empty((3, kf))
        cv_s = np.empty((kf, 3))
        c_s = np.empty((kf, 3), c.dtype)
        cbar_s = np.empty((kf, 3), cbar.dtype)
        l1w_s = np.empty((kf, 3))
        if full[p]:
            for a in range(ks):
                c_s[a] = c[p, sup[a]]
                cbar_s[a] = cbar[p, sup[a]]
                l1w_s[a] = l1w[sup[a]]
        geo = np.empty((9, nq))
        wt = np.empty((6, nq))
        yy = np.empty(3)
        irr_t = np.empty((3, nq))
        _geo_rows(half[r], light[r], view[r], irr[r], geo, irr_t)
        _score_prep(irr[r], obs[r], w[r], wt, yy)
        buf = np.empty((nq, 3 * k))
        shade = np.empty(nq)
        node = np.empty(nq, np.int64)
        frac = np.empty(nq)
        if full[p]:
            _photos_at(cand[p, 0, 0], cand[p, 0, 1], cand[p, 0, 2], geo, nh, shade, node0,
                       frac)
            _atom_rows(atab, node0, t0, dt)
        best = 0
        best_cost = np.inf
        for ci in range(n_c):
            n0, n1, n2 = cand[p, ci, 0], cand[p, ci, 1], cand[p, ci, 2]
            if ci > 0 and n0 == cand[p, 0, 0] and n1 == cand[p, 0, 1] and n2 == cand[p, 0, 2]:
                continue                                # a copy of the current normal
            if full[p]:
                _design_td(n0, n1, n2, geo, irr_t, atab, ks, bq32, shade, node, frac, node0,
                           t0, dt)
                _grams32(bq32, obs32, w[r], gram_s, rhs_s)
                _fit(gram_s, rhs_s, c_s, 0.0, cbar_s, False, 0.0, l1w_s, gain, 1, cv_s)
                total = _cost(bq32, cv_s, obs_t, w[r]) / e
            else:
                total = _score_one(n0, n1, n2, geo, wt, yy, tab, refit_scale, shade, node,
                                   frac) / e
            if alpha > 0:
                total += alpha * math.acos(min(max(n2, -1.0), 1.0))
            if beta > 0:
                d0 = n0 - nbar[p, 0]
                d1 = n1 - nbar[p, 1]
                d2 = n2 - nbar[p, 2]
                total += beta * (d0 * d0 + d1 * d1 + d2 * d2)
            if total < best_cost:
                best_cost = total
                best = ci
        n0, n1, n2 = cand[p, best, 0], cand[p, best, 1], cand[p, best, 2]
        same = n0 == cand[p, 0, 0] and n1 == cand[p, 0, 1] and n2 == cand[p, 0, 2]
        normals_out[p, 0] = n0
        normals_out[p, 1] = n1
        normals_out[p, 2] = n2
        moved[p] = not same
        if same:
            c_out[p] = c[p]
            cost_out[p] = cost[p]
            continue
        if cached:
            tab_ok[r] = False
        # 3. the abundance update at the new normal (Eq. 7), with the priors
        _design_rows(n0, n1, n2, geo, theta_d[r], irr_t, bank, ntd_grid, bq, buf, shade, node,
                     frac)
        _grams(bq, obs_t, w[r], gram, rhs)
        _fit(gram, rhs, c[p], mu, cbar[p], has_prior, l1, l1w, gain, n_alt, cv)
        c_out[p] = cv
        cost_out[p] = _cost(bq, cv, obs_t, w[r]) / e


@njit(cache=True, nogil=True)
def _normal_equations(n: NDArray, half: NDArray, light: NDArray, view: NDArray,
                      theta_d: NDArray, irr: NDArray, obs: NDArray, w: NDArray, bank: NDArray,
                      ntd_grid: int, grams: bool
                      ) -> tuple[NDArray, NDArray, NDArray, NDArray]:
    """One pixel's design at normal n (3, K, Q), its normal equations (when ``grams``:
    gram (3, K, K), rhs (3, K)) and its observations channel-first (3, Q)."""
    k, nq = bank.shape[2], half.shape[0]
    bq = np.empty((3, k, nq))
    gram = np.empty((3, k, k))
    rhs = np.empty((3, k))
    obs_t = _channels_first(obs)
    _design(n[0], n[1], n[2], half, light, view, theta_d, irr, bank, ntd_grid, bq)
    if grams:
        _grams(bq, obs_t, w, gram, rhs)
    return bq, gram, rhs, obs_t


@njit(cache=True, parallel=True)
def fit_at(normals: NDArray, half: NDArray, light: NDArray, view: NDArray, theta_d: NDArray,
           irr: NDArray, obs: NDArray, w: NDArray, energy: NDArray, c_prev: NDArray,
           bank: NDArray, ntd_grid: int, gain: bool, n_alt: int, refit: bool,
           c_out: NDArray, cost_out: NDArray) -> None:
    """Abundances (Eq. 7, no priors; warm-started from ``c_prev``) when ``refit``, and the
    relative data cost, at fixed normals (P, 3); arrays as in :func:`search_step`."""
    p_n = normals.shape[0]
    k = bank.shape[2]
    l1w = np.zeros((k, 3))
    for p in prange(p_n):
        bq, gram, rhs, obs_t = _normal_equations(normals[p], half[p], light[p], view[p],
                                                 theta_d[p], irr[p], obs[p], w[p], bank,
                                                 ntd_grid, refit)
        cv = np.empty((k, 3))
        if refit:
            _fit(gram, rhs, c_prev[p], 0.0, c_prev[p], False, 0.0, l1w, gain, n_alt, cv)
        else:
            cv[:] = c_prev[p]
        c_out[p] = cv
        e = energy[p] if energy[p] > 0 else 1.0
        cost_out[p] = _cost(bq, cv, obs_t, w[p]) / e


@njit(cache=True, nogil=True)
def _gram_rss(gram: NDArray, rhs: NDArray, yy: NDArray, cv: NDArray) -> float:
    """Residual sum of squares from the normal equations: sum_c y'y - 2 x'b + x'Gx."""
    k = rhs.shape[1]
    r = 0.0
    for c in range(3):
        r += yy[c]
        for a in range(k):
            x = cv[a, c]
            if x == 0.0:
                continue
            r -= 2.0 * x * rhs[c, a]
            t = 0.0
            for b2 in range(k):
                t += gram[c, a, b2] * cv[b2, c]
            r += x * t
    return max(r, 0.0)


@njit(cache=True, parallel=True)
def prune_at(normals: NDArray, half: NDArray, light: NDArray, view: NDArray, theta_d: NDArray,
             irr: NDArray, obs: NDArray, w: NDArray, energy: NDArray, c_prev: NDArray,
             bank: NDArray, ntd_grid: int, gain: bool, n_alt: int, eligible: NDArray,
             tolerance: float, c_out: NDArray, cost_out: NDArray) -> None:
    r"""Backward elimination of exemplars per pixel within a residual tolerance.

    At fixed normals, repeatedly drop the ``eligible[p]`` exemplar whose removal (with the NNLS
    refit of the others) raises the residual least, while the residual sum of squares stays
    within ``1 + tolerance`` of the current one (a backward elimination, as in stepwise
    regression; the pixel keeps at least one exemplar).  Arrays as in :func:`fit_at`;
    eligible (P, K) bool.
    """
    p_n = normals.shape[0]
    nq = half.shape[1]
    k = bank.shape[2]
    l1w = np.zeros((k, 3))
    for p in prange(p_n):
        bq, gram, rhs, obs_t = _normal_equations(normals[p], half[p], light[p], view[p],
                                                 theta_d[p], irr[p], obs[p], w[p], bank,
                                                 ntd_grid, True)
        yy = np.zeros(3)
        n_obs = 0
        for q in range(nq):
            if w[p, q] > 0:
                n_obs += 3
                for c in range(3):
                    yy[c] += w[p, q] * obs[p, q, c] * obs[p, q, c]
        cur = np.empty((k, 3))
        for a in range(k):
            for c in range(3):
                cur[a, c] = c_prev[p, a, c]
        rss = _gram_rss(gram, rhs, yy, cur)
        active = np.zeros(k, np.bool_)
        for a in range(k):
            active[a] = cur[a, 0] + cur[a, 1] + cur[a, 2] > 0
        gm = np.empty((3, k, k))
        rm = np.empty((3, k))
        cv = np.empty((k, 3))
        best_c = np.empty((k, 3))
        while n_obs > 1 and rss > 0:
            n_act = 0
            for a in range(k):
                if active[a]:
                    n_act += 1
            if n_act <= 1:
                break
            best_j = -1
            best_rss = np.inf
            for j in range(k):
                if not (active[j] and eligible[p, j]):
                    continue
                gm[:] = gram
                rm[:] = rhs
                for c in range(3):
                    for a in range(k):
                        if not active[a] or a == j:
                            for b2 in range(k):
                                gm[c, a, b2] = 0.0
                                gm[c, b2, a] = 0.0
                            gm[c, a, a] = 1.0
                            rm[c, a] = 0.0
                _fit(gm, rm, cur, 0.0, cur, False, 0.0, l1w, gain, n_alt, cv)
                r_j = _gram_rss(gram, rhs, yy, cv)
                if r_j < best_rss:
                    best_rss = r_j
                    best_j = j
                    best_c[:] = cv
            if best_j < 0 or best_rss > (1.0 + tolerance) * rss:
                break
            active[best_j] = False
            cur[:] = best_c
            rss = best_rss
            for a in range(k):
                if cur[a, 0] + cur[a, 1] + cur[a, 2] <= 0:
                    active[a] = False
        c_out[p] = cur
        e = energy[p] if energy[p] > 0 else 1.0
        cost_out[p] = _cost(bq, cur, obs_t, w[p]) / e


@njit(cache=True, parallel=True)
def design_at(normals: NDArray, half: NDArray, light: NDArray, view: NDArray, theta_d: NDArray,
              irr: NDArray, bank: NDArray, ntd_grid: int, out: NDArray) -> None:
    """:func:`uvbrdf.svbrdf.search.design_matrix` compiled: out (P, Q, K, 3) float32 for the
    normals (P, 3); arrays as in :func:`fit_at`."""
    p_n = normals.shape[0]
    nq = half.shape[1]
    k = bank.shape[2]
    for p in prange(p_n):
        bq = np.empty((3, k, nq))
        _design(normals[p, 0], normals[p, 1], normals[p, 2], half[p], light[p], view[p],
                theta_d[p], irr[p], bank, ntd_grid, bq)
        for q in range(nq):
            for kk in range(k):
                for c in range(3):
                    out[p, q, kk, c] = bq[c, kk, q]


@njit(cache=True, parallel=True)
def residual_sums(normals: NDArray, half: NDArray, light: NDArray, view: NDArray,
                  theta_d: NDArray, irr: NDArray, c: NDArray, bank: NDArray, ntd_grid: int,
                  intensities: NDArray, num: NDArray, den: NDArray) -> None:
    """Per pixel, the summed squared residual of the fit (the design of :func:`design_at` at
    the normals (P, 3) times the abundances c (P, K, 3)) and the summed squared observation,
    over every photo whose observation is finite, masked or not: the terms of a relative RMSE.

    intensities (Q, P, 3) are the stack's, unmasked; other arrays as in :func:`fit_at`.
    Outputs num, den (P,) float64.
    """
    p_n = normals.shape[0]
    nq = half.shape[1]
    k = bank.shape[2]
    for p in prange(p_n):
        bq = np.empty((3, k, nq))
        _design(normals[p, 0], normals[p, 1], normals[p, 2], half[p], light[p], view[p],
                theta_d[p], irr[p], bank, ntd_grid, bq)
        a = 0.0
        b = 0.0
        for q in range(nq):
            if not (math.isfinite(intensities[q, p, 0]) and math.isfinite(intensities[q, p, 1])
                    and math.isfinite(intensities[q, p, 2])):
                continue
            for ch in range(3):
                pred = 0.0
                for kk in range(k):
                    pred += bq[ch, kk, q] * c[p, kk, ch]
                if not math.isfinite(pred):
                    continue
                y = np.float64(intensities[q, p, ch])
                a += (pred - y) ** 2
                b += y * y
        num[p] = a
        den[p] = b


@njit(cache=True, nogil=True)
def _vp_eval(n: NDArray, geo: NDArray, theta_d: NDArray, irr_t: NDArray, bank: NDArray,
             ntd_grid: int, obs_t: NDArray, w: NDArray, sw: NDArray, c0: NDArray, gain: bool,
             n_alt: int, bq: NDArray, buf: NDArray, shade: NDArray, node: NDArray,
             frac: NDArray, gram: NDArray, rhs: NDArray, cv: NDArray, r: NDArray) -> float:
    """Variable projection at normal n (rows of :func:`_geo_rows`): the NNLS fit ``cv``
    (K, 3) warm-started from ``c0``, the weighted residuals ``r`` (3 Q, ``sw`` = sqrt w) and
    their sum of squares."""
    nq = geo.shape[1]
    s = bank.shape[2]
    _design_rows(n[0], n[1], n[2], geo, theta_d, irr_t, bank, ntd_grid, bq, buf, shade, node,
                 frac)
    _grams(bq, obs_t, w, gram, rhs)
    _fit(gram, rhs, c0, 0.0, c0, False, 0.0, np.zeros((s, 3)), gain, n_alt, cv)
    tot = 0.0
    for c in range(3):
        for q in range(nq):
            pred = 0.0
            for a in range(s):
                pred += cv[a, c] * bq[c, a, q]
            v = sw[q] * (obs_t[c, q] - pred)
            r[c * nq + q] = v
            tot += v * v
    return tot


@njit(cache=True, nogil=True)
def _unit_step(n: NDArray, ta: NDArray, tb: NDArray, u: float, v: float, out: NDArray) -> None:
    """out = normalise(n + u ta + v tb)."""
    s = 0.0
    for i in range(3):
        out[i] = n[i] + u * ta[i] + v * tb[i]
        s += out[i] * out[i]
    s = math.sqrt(s)
    for i in range(3):
        out[i] /= s


@njit(cache=True, nogil=True)
def _tangents(n: NDArray, ta: NDArray, tb: NDArray) -> None:
    """An orthonormal basis (ta, tb) of the plane perpendicular to the unit vector n."""
    if abs(n[0]) < 0.9:
        ta[0], ta[1], ta[2] = 0.0, n[2], -n[1]           # n x (1, 0, 0)
    else:
        ta[0], ta[1], ta[2] = -n[2], 0.0, n[0]           # n x (0, 1, 0)
    s = math.sqrt(ta[0] * ta[0] + ta[1] * ta[1] + ta[2] * ta[2])
    for i in range(3):
        ta[i] /= s
    tb[0] = n[1] * ta[2] - n[2] * ta[1]
    tb[1] = n[2] * ta[0] - n[0] * ta[2]
    tb[2] = n[0] * ta[1] - n[1] * ta[0]


@njit(cache=True, nogil=True)
def _support_bank(bank: NDArray, cv: NDArray) -> tuple[NDArray, NDArray]:
    """The exemplars a fit uses (indices, at least one) and their slices (n_h, J, S, 3)."""
    idx = _support(cv)
    sub = np.empty((bank.shape[0], bank.shape[1], idx.size, 3), bank.dtype)
    for a in range(idx.size):
        sub[:, :, a] = bank[:, :, idx[a]]
    return idx, sub


#: Forward-difference step (radians) of the refinement's Jacobian, the largest step it takes
#: and the step below which it stops (0.02, 1 and 0.001 deg).
REFINE_H = math.radians(0.02)
REFINE_MAX_STEP = math.radians(1.0)
REFINE_MIN_STEP = math.radians(0.001)


@njit(cache=True, parallel=True)
def refine_at(normals: NDArray, half: NDArray, light: NDArray, view: NDArray,
              theta_d: NDArray, irr: NDArray, obs: NDArray, w: NDArray, energy: NDArray,
              c: NDArray, cost: NDArray, bank: NDArray, ntd_grid: int, gain: bool,
              n_alt: int, max_iter: int, rel_tol: float, max_tilt: float,
              normals_out: NDArray, c_out: NDArray, cost_out: NDArray, iters_out: NDArray
              ) -> None:
    r"""Levenberg-Marquardt refinement of each pixel's normal with variable projection.

    Minimises the pixel's data cost of Eq. (4) over its normal (two tangent-plane
    coordinates), the abundances refitted by NNLS for every normal tried (variable projection,
    Golub & Pereyra 1973, SIAM J. Numer. Anal. 10(2)).  The Jacobian of the weighted residuals
    is taken by forward differences (:data:`REFINE_H`) through the projection; steps are
    damped (Levenberg 1944, Marquardt 1963: :math:`(J^\top J + \lambda\,
    \mathrm{diag}\,J^\top J)\,\delta = -J^\top r`), capped at :data:`REFINE_MAX_STEP`,
    kept only when they lower the cost, and the pixel stops after ``max_iter`` steps, a step
    below :data:`REFINE_MIN_STEP` or a relative decrease below ``rel_tol``.  Where the grid of
    Eq. (6) ends in a narrow curved valley (a sharp lobe seen only on its flank) its
    axis-aligned moves all go uphill, while Gauss-Newton steps follow the valley.

    Arrays as in :func:`fit_at`, cost (P,) the current relative costs (kept for pixels
    without data); outputs normals_out (P, 3), c_out (P, K, 3), cost_out (P,) relative cost,
    iters_out (P,) accepted steps.
    """
    p_n = normals.shape[0]
    nq = half.shape[1]
    k = bank.shape[2]
    cos_max = math.cos(max_tilt)
    h = REFINE_H
    for p in prange(p_n):
        normals_out[p] = normals[p]
        c_out[p] = c[p]
        cost_out[p] = cost[p]
        iters_out[p] = 0
        if energy[p] <= 0:
            continue
        geo = np.empty((9, nq))
        irr_t = np.empty((3, nq))
        _geo_rows(half[p], light[p], view[p], irr[p], geo, irr_t)
        obs_t = _channels_first(obs[p])
        sw = np.empty(nq)
        for q in range(nq):
            sw[q] = math.sqrt(w[p, q]) if w[p, q] > 0 else 0.0
        bq = np.empty((3, k, nq))
        buf = np.empty((nq, 3 * k))
        shade = np.empty(nq)
        node = np.empty(nq, np.int64)
        frac = np.empty(nq)
        gram = np.empty((3, k, k))
        rhs = np.empty((3, k))
        c0 = c[p].astype(np.float64)
        cv = np.empty((k, 3))
        ct = np.empty((k, 3))
        m = 3 * nq
        r = np.empty(m)
        ra = np.empty(m)
        rb = np.empty(m)
        rt = np.empty(m)
        n = normals[p].astype(np.float64)
        nt = np.empty(3)
        ta = np.empty(3)
        tb = np.empty(3)
        td = theta_d[p]
        wp = w[p]
        f = _vp_eval(n, geo, td, irr_t, bank, ntd_grid, obs_t, wp, sw, c0, gain, n_alt, bq,
                     buf, shade, node, frac, gram, rhs, cv, r)
        c0[:] = cv
        lam = 1e-3
        for _ in range(max_iter):
            # the Jacobian through the projection on the exemplars the current fit uses (the
            # same derivative while the active set holds, at a fraction of the cost); the
            # trial steps refit on all of them, so an exemplar can still enter
            idx, sub = _support_bank(bank, c0)
            ns = idx.size
            cs = np.empty((ns, 3))
            for a in range(ns):
                cs[a] = c0[idx[a]]
            bqs = np.empty((3, ns, nq))
            bufs = np.empty((nq, 3 * ns))
            grs = np.empty((3, ns, ns))
            rhss = np.empty((3, ns))
            cts = np.empty((ns, 3))
            _tangents(n, ta, tb)
            _unit_step(n, ta, tb, h, 0.0, nt)
            _vp_eval(nt, geo, td, irr_t, sub, ntd_grid, obs_t, wp, sw, cs, gain, n_alt, bqs,
                     bufs, shade, node, frac, grs, rhss, cts, ra)
            _unit_step(n, ta, tb, 0.0, h, nt)
            _vp_eval(nt, geo, td, irr_t, sub, ntd_grid, obs_t, wp, sw, cs, gain, n_alt, bqs,
                     bufs, shade, node, frac, grs, rhss, cts, rb)
            a11 = a12 = a22 = g1 = g2 = 0.0
            for i in range(m):
                ja = (ra[i] - r[i]) / h
                jb = (rb[i] - r[i]) / h
                a11 += ja * ja
                a12 += ja * jb
                a22 += jb * jb
                g1 += ja * r[i]
                g2 += jb * r[i]
            if a11 + a22 <= 0:
                break
            moved = False
            step = 0.0
            rel = 0.0
            for _try in range(6):
                d11 = a11 * (1.0 + lam) + 1e-300
                d22 = a22 * (1.0 + lam) + 1e-300
                det = d11 * d22 - a12 * a12
                if det <= 0:
                    lam *= 4.0
                    continue
                u = -(d22 * g1 - a12 * g2) / det
                v = -(d11 * g2 - a12 * g1) / det
                step = math.sqrt(u * u + v * v)
                if step > REFINE_MAX_STEP:
                    u *= REFINE_MAX_STEP / step
                    v *= REFINE_MAX_STEP / step
                    step = REFINE_MAX_STEP
                _unit_step(n, ta, tb, u, v, nt)
                if nt[2] >= cos_max:
                    ft = _vp_eval(nt, geo, td, irr_t, bank, ntd_grid, obs_t, wp, sw, c0, gain,
                                  n_alt, bq, buf, shade, node, frac, gram, rhs, ct, rt)
                    if ft < f:
                        rel = (f - ft) / f
                        n[:] = nt
                        r[:] = rt
                        c0[:] = ct
                        f = ft
                        lam = max(lam / 3.0, 1e-7)
                        moved = True
                        iters_out[p] += 1
                        break
                lam *= 4.0
            if not moved or step < REFINE_MIN_STEP or rel < rel_tol:
                break
        if iters_out[p] > 0:                    # else the inputs copied above stand
            for i in range(3):
                normals_out[p, i] = n[i]
            c_out[p] = c0
            cost_out[p] = f / energy[p]
