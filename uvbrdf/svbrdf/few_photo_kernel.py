r"""Compiled per-pixel kernels of the few-photo model (numba): the forward model and the sums
of its exact sub-problems, one pass over the photos per pixel.

The numpy functions of :mod:`uvbrdf.svbrdf.few_photo_data`, :mod:`uvbrdf.svbrdf.normal_search`
and :mod:`uvbrdf.svbrdf.few_photo_levels` define the mathematics; each of them computes, per
candidate (a normal, a roughness of the grid), several (photos x pixels x 3) arrays -- the
cosines, the lobe, the diffuse and lobe columns, their products -- and then sums them over the
photos.  These kernels evaluate the same formulas per pixel with the photos in the innermost
loop, so a candidate costs one pass over the data instead of a dozen (serially: the kernels
are called thousands of times on small sub-images, where a thread pool costs more than it
gains):

* :func:`predict_pixels` -- the reflectance of the module text of
  :mod:`uvbrdf.svbrdf.few_photo_data`,
  :math:`I = E\cos\theta_i\,(\mathbf a/\pi + \mathbf k_s D/(4\cos\theta_i\cos\theta_o))`,
  Beckmann's :math:`D` (Cook & Torrance 1982) or GGX (Walter et al. 2007, Eq. 33) per pixel;
* :func:`albedo_sums` -- the normal equations of the exact per-pixel albedo for fixed lobes
  (:math:`\sum_q w\,A^2` and :math:`\sum_q w\,A\,(y - k_s B)`);
* :func:`normal_scores` -- the energy of :mod:`uvbrdf.svbrdf.normal_search` (variable
  projection: the albedo refitted for the candidate normal, then the tilt and smoothness
  priors);
* :func:`lobe_grid_sums` -- the per-pixel sums of one roughness of the lobe grid
  (:math:`\sum_q w s^2 L`, :math:`\sum_q w s y L`, :math:`\sum_q w s^2 L^2`).

The arithmetic is that of the numpy code (same clamps, same order of operations per term), in
float64; only the order of the sums differs, so the results agree to float rounding.
"""

from __future__ import annotations

import math

import numpy as np
from numba import njit
from numpy.typing import NDArray

__all__ = ["predict_pixels", "albedo_sums", "normal_scores", "lobe_grid_sums"]

_PI = math.pi


@njit(cache=True, nogil=True, inline="always", error_model="numpy")
def _lobe(ch: float, ci: float, co: float, m: float, ggx: bool) -> float:
    """Unit-strength lobe D/(4 cos_i cos_o), cosines clamped as in
    :func:`uvbrdf.svbrdf.few_photo_data.ggx_lobe` and
    :func:`uvbrdf.svbrdf.baseline.beckmann_lobe`."""
    c = min(max(ch, 1e-6), 1.0)
    i = max(ci, 1e-6)
    o = max(co, 1e-6)
    c2 = max(c * c, 1e-300)
    t2 = (1.0 - c2) / c2
    m2 = m * m
    if ggx:
        d = m2 / (_PI * c**4 * (m2 + t2) ** 2)
    else:
        d = math.exp(-t2 / m2) / (_PI * m2 * c**4)
    return d / (4 * i * o)


@njit(cache=True, nogil=True, inline="always", error_model="numpy")
def _shade(n: NDArray, ld: NDArray, vd: NDArray, h: NDArray, m: NDArray, ggx: NDArray, q: int,
           p: int) -> tuple[float, float]:
    """The shading factor max(cos_i, 0) * front and the unit-strength lobe of photo q, pixel p
    (:func:`uvbrdf.svbrdf.few_photo_data.cosines` and :func:`_lobe`)."""
    ci = ld[q, p, 0] * n[p, 0] + ld[q, p, 1] * n[p, 1] + ld[q, p, 2] * n[p, 2]
    co = vd[q, p, 0] * n[p, 0] + vd[q, p, 1] * n[p, 1] + vd[q, p, 2] * n[p, 2]
    ch = h[q, p, 0] * n[p, 0] + h[q, p, 1] * n[p, 1] + h[q, p, 2] * n[p, 2]
    sh = max(ci, 0.0) if (ci > 0 and co > 0) else 0.0
    return sh, _lobe(ch, ci, co, m[p], ggx[p] != 0)


@njit(cache=True, nogil=True, error_model="numpy")
def predict_pixels(n: NDArray, irr: NDArray, ld: NDArray, vd: NDArray, h: NDArray,
                   a: NDArray, m: NDArray, ks: NDArray, ggx: NDArray) -> NDArray[np.float64]:
    """Linear intensities (Q, P, 3) for normals n (P, 3), irradiance factors irr and unit
    light, view and half vectors (Q, P, 3), albedo a (P, 3), roughness m (P,), strength ks
    (P, 3) and lobe shape ggx (P,) (module text).

    Examples
    --------
    >>> up = np.array([[[0.0, 0.0, 1.0]]])           # light, view and half vector along n
    >>> predict_pixels(up[0], np.ones((1, 1, 3)), up, up, up, np.full((1, 3), np.pi),
    ...                np.array([0.5]), np.zeros((1, 3)), np.zeros(1, np.int8)).tolist()
    [[[1.0, 1.0, 1.0]]]
    """
    nq, npx = irr.shape[0], irr.shape[1]
    out = np.empty((nq, npx, 3))
    for p in range(npx):
        for q in range(nq):
            sh, lob = _shade(n, ld, vd, h, m, ggx, q, p)
            for c in range(3):
                s = irr[q, p, c] * sh
                out[q, p, c] = s * (a[p, c] / _PI + ks[p, c] * lob)
    return out


@njit(cache=True, nogil=True, error_model="numpy")
def albedo_sums(n: NDArray, irr: NDArray, ld: NDArray, vd: NDArray, h: NDArray, w: NDArray,
                y: NDArray, m: NDArray, ks: NDArray, ggx: NDArray
                ) -> tuple[NDArray[np.float64], NDArray[np.float64]]:
    """Per pixel (P, 3) :math:`\\sum_q w A^2` and :math:`\\sum_q w A (y - k_s B)` for the
    diffuse column A = s/pi and the lobe column B = s * lobe (weights w and targets y
    (Q, P, 3)).

    Examples
    --------
    >>> up = np.array([[[0.0, 0.0, 1.0]]])
    >>> aa, ay = albedo_sums(up[0], np.ones((1, 1, 3)), up, up, up, np.ones((1, 1, 3)),
    ...                      np.ones((1, 1, 3)), np.array([0.5]), np.zeros((1, 3)),
    ...                      np.zeros(1, np.int8))
    >>> (ay / aa).round(6).tolist()                  # the exact albedo: y = a / pi
    [[3.141593, 3.141593, 3.141593]]
    """
    nq, npx = irr.shape[0], irr.shape[1]
    aa = np.zeros((npx, 3))
    ay = np.zeros((npx, 3))
    for p in range(npx):
        for q in range(nq):
            sh, lob = _shade(n, ld, vd, h, m, ggx, q, p)
            for c in range(3):
                s = irr[q, p, c] * sh
                ac = s / _PI
                wa = w[q, p, c] * ac
                aa[p, c] += wa * ac
                ay[p, c] += wa * (y[q, p, c] - ks[p, c] * (s * lob))
    return aa, ay


@njit(cache=True, nogil=True, error_model="numpy")
def normal_scores(n: NDArray, nbar: NDArray, irr: NDArray, ld: NDArray, vd: NDArray,
                  h: NDArray, w: NDArray, y: NDArray, m: NDArray, ks: NDArray, ggx: NDArray,
                  energy: NDArray, tilt_prior: float, smoothness: float, albedo_max: float
                  ) -> NDArray[np.float64]:
    """The energy (P,) of :func:`uvbrdf.svbrdf.normal_search.search_normals` for candidate
    normals n (P, 3): squared residual with the albedo refitted (clipped to [0, albedo_max]),
    plus the tilt prior, plus the smoothness prior to nbar (P, 3; no such term when nbar has
    no rows).

    Examples
    --------
    >>> up = np.array([[[0.0, 0.0, 1.0]]])
    >>> one = np.ones((1, 1, 3))
    >>> normal_scores(up[0], np.zeros((0, 3)), one, up, up, up, one, one, np.array([0.5]),
    ...               np.zeros((1, 3)), np.zeros(1, np.int8), np.ones(1), 0.3, 1.0,
    ...               np.inf).round(12).tolist()     # fitted exactly, untilted
    [0.0]
    """
    nq, npx = irr.shape[0], irr.shape[1]
    has_nbar = nbar.shape[0] > 0
    out = np.empty(npx)
    for p in range(npx):
        acol = np.empty((nq, 3))
        res = np.empty((nq, 3))
        aa = np.zeros(3)
        ar = np.zeros(3)
        for q in range(nq):
            sh, lob = _shade(n, ld, vd, h, m, ggx, q, p)
            for c in range(3):
                s = irr[q, p, c] * sh
                ac = s / _PI
                r = y[q, p, c] - ks[p, c] * (s * lob)
                acol[q, c] = ac
                res[q, c] = r
                aa[c] += w[q, p, c] * ac * ac
                ar[c] += w[q, p, c] * ac * r
        sse = 0.0
        for c in range(3):
            a = ar[c] / (aa[c] if aa[c] > 0 else 1.0)
            a = min(max(a, 0.0), albedo_max)
            for q in range(nq):
                e = res[q, c] - a * acol[q, c]
                sse += w[q, p, c] * e * e
        tilt = math.acos(min(max(n[p, 2], -1.0), 1.0))
        v = sse + tilt_prior * energy[p] * tilt**2
        if has_nbar:
            d2 = 0.0
            for c in range(3):
                d2 += (n[p, c] - nbar[p, c]) ** 2
            v = v + smoothness * energy[p] * d2
        out[p] = v
    return out


@njit(cache=True, nogil=True, error_model="numpy")
def lobe_grid_sums(t2: NDArray, inv: NDArray, ws2: NDArray, wsy: NDArray, m: float,
                   ggx: bool) -> tuple[NDArray[np.float64], NDArray[np.float64]]:
    """For one roughness m of the grid, per pixel (P, 6) :math:`\\sum_q [w s^2, w s y] L` and
    (P, 3) :math:`\\sum_q w s^2 L^2` with the lobe L from tan^2 theta_h (t2) and
    1/(pi cos^4 theta_h 4 cos_i cos_o) (inv), both (Q, P): the sums of
    :func:`uvbrdf.svbrdf.few_photo_levels._lobe_search`.

    Examples
    --------
    >>> ab_by, bb = lobe_grid_sums(np.zeros((1, 1)), np.ones((1, 1)), np.ones((1, 1, 3)),
    ...                            np.ones((1, 1, 3)), 0.5, True)    # GGX peak: 1 / m^2
    >>> ab_by.tolist(), bb.tolist()
    ([[4.0, 4.0, 4.0, 4.0, 4.0, 4.0]], [[16.0, 16.0, 16.0]])
    """
    nq, npx = t2.shape[0], t2.shape[1]
    ab_by = np.zeros((npx, 6))
    bb = np.zeros((npx, 3))
    m2 = m**2
    for p in range(npx):
        for q in range(nq):
            if ggx:
                lob = m2 / (m2 + t2[q, p]) ** 2 * inv[q, p]
            else:
                lob = math.exp(-t2[q, p] / m2) * (inv[q, p] / m2)
            for c in range(3):
                ab_by[p, c] += ws2[q, p, c] * lob
                ab_by[p, 3 + c] += wsy[q, p, c] * lob
                bb[p, c] += ws2[q, p, c] * (lob * lob)
    return ab_by, bb
