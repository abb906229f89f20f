r"""Where a recovery's error lives: the whole-table error split by :math:`\theta_d` band.

Univariate samples (Hui et al. 2017, Sec. 3.1) all lie at :math:`\theta_d \approx 0`; the rest
of the table, the Fresnel rise towards grazing :math:`\theta_d` included, comes from the
dictionary (Eq. 3) or the prior. Splitting the cosine-weighted error of
:mod:`uvbrdf.sampling.loo_errors` over bands of :math:`\theta_d`,

.. math::
    e_b^2 = \frac{\lVert W_b (D\mathbf c - \rho)\rVert^2}{\lVert W \rho\rVert^2},\qquad
    \sum_b e_b^2 = e^2 ,

(:math:`W_b` the cosine weights :math:`\cos\theta_i\cos\theta_o` restricted to the band's
bins) says which part of the extrapolation dominates. Like :func:`~uvbrdf.sampling.loo_errors.
gram_errors` it works on the Gram matrices of the band (:func:`band_grams`), so no table is
reconstructed. :func:`band_energy_ratios` gives the direction of a band's error: the
recovered cosine-weighted energy in the band over the material's, :math:`\lVert W_b D\mathbf
c\rVert / \lVert W_b \rho\rVert` (below 1: the band is drawn too low).
"""

from __future__ import annotations

import numpy as np
from numpy.typing import ArrayLike, NDArray

from uvbrdf.errors import UvbrdfError
from uvbrdf.sampling.loo_errors import ROW_TILE, LooSetup

__all__ = ["THETA_D_BANDS", "band_grams", "band_errors", "band_energy_ratios"]

#: Default band edges in degrees of :math:`\theta_d` (the last band is the grazing corner).
THETA_D_BANDS: tuple[float, ...] = (0.0, 20.0, 40.0, 60.0, 75.0, 90.0)


def band_grams(setup: LooSetup, edges_deg: tuple[float, ...] = THETA_D_BANDS
               ) -> NDArray[np.float64]:
    r"""Cosine-weighted Gram matrices of the library per :math:`\theta_d` band.

    Parameters
    ----------
    setup : LooSetup
    edges_deg : tuple of float
        Increasing band edges in degrees (a bin is in band b when edge b <= theta_d < edge
        b+1; the last edge is inclusive).

    Returns
    -------
    ndarray, (n_bands, 3, M, M)
        They sum to ``setup.grams["cosine"]`` when the edges cover [0, 90].

    Examples
    --------
    >>> from uvbrdf.brdf.grid import Grid
    >>> from uvbrdf.sampling.loo_errors import prepare
    >>> g = Grid(6, 6, 3)
    >>> s = prepare(np.random.default_rng(0).uniform(0, 1, (3, g.size, 3)), g)
    >>> G = band_grams(s, (0.0, 45.0, 90.0))
    >>> G.shape, bool(np.allclose(G.sum(0), s.grams["cosine"]))
    ((2, 3, 3, 3), True)
    """
    e = np.asarray(edges_deg, dtype=np.float64)
    if e.ndim != 1 or e.size < 2 or np.any(np.diff(e) <= 0):
        raise UvbrdfError(f"band_grams: edges must increase, got {edges_deg}")
    td = np.degrees(setup.grid.angles()[1][setup.rows])
    band = np.clip(np.searchsorted(e, td, side="right") - 1, 0, e.size - 2)
    band[td > e[-1]] = -1
    band[td < e[0]] = -1
    M = setup.n_materials
    out = np.zeros((e.size - 1, 3, M, M))
    for s in range(0, setup.rows.size, ROW_TILE):
        r = setup.rows[s:s + ROW_TILE]
        b = band[s:s + ROW_TILE]
        for c in range(3):
            X = np.maximum(setup.table[:, r, c], 0.0).astype(np.float64)
            X *= setup.cos_w[s:s + ROW_TILE]
            for k in np.unique(b[b >= 0]):
                Xk = X[:, b == k]
                out[k, c] += Xk @ Xk.T
    return out


def band_errors(setup: LooSetup, grams: ArrayLike, coef: ArrayLike, material: ArrayLike
                ) -> NDArray[np.float64]:
    r"""Per-band errors :math:`e_b` of :math:`D\mathbf c` against material ``material``.

    Parameters
    ----------
    setup : LooSetup
        Gives the whole-table cosine norm of each material (the common denominator).
    grams : array_like, (n_bands, 3, M, M)
        From :func:`band_grams`.
    coef : array_like, (B, M, 3)
    material : array_like of int, (B,)

    Returns
    -------
    ndarray, (B, n_bands): :math:`\sum_b e_b^2` is the squared cosine error.

    Examples
    --------
    >>> from uvbrdf.brdf.grid import Grid
    >>> from uvbrdf.sampling.loo_errors import gram_errors, prepare
    >>> g = Grid(6, 6, 3)
    >>> s = prepare(np.random.default_rng(0).uniform(0, 1, (3, g.size, 3)), g)
    >>> c = np.zeros((1, 3, 3)); c[0, 1] = 0.7
    >>> e = band_errors(s, band_grams(s, (0.0, 45.0, 90.0)), c, [0])
    >>> bool(np.isclose((e**2).sum(), gram_errors(s, c, [0], "cosine")[0] ** 2))
    True
    """
    quad, cross, gmm_b = _band_terms(grams, coef, material, "band_errors")
    m = np.asarray(material, dtype=np.int64)
    den = np.einsum("cii->ci", setup.grams["cosine"])[:, m].sum(0)     # (B,)
    return np.sqrt(np.maximum(quad - 2 * cross + gmm_b, 0.0) / np.maximum(den, 1e-300)[:, None])


def _band_terms(grams: ArrayLike, coef: ArrayLike, material: ArrayLike, label: str
                ) -> tuple[NDArray[np.float64], NDArray[np.float64], NDArray[np.float64]]:
    """Per problem and band (B, nb): c'G_b c, c'G_b[:, m] and G_b[m, m], RGB summed."""
    G = np.asarray(grams, dtype=np.float64)
    c = np.moveaxis(np.asarray(coef, dtype=np.float64), -1, -2)        # (B, 3, M)
    m = np.asarray(material, dtype=np.int64)
    if G.ndim != 4 or c.ndim != 3 or c.shape[-1] != G.shape[-1] or m.shape != c.shape[:1]:
        raise UvbrdfError(f"{label}: grams {G.shape}, coef {np.shape(coef)} and material "
                          f"{m.shape} do not match ((nb, 3, M, M), (B, M, 3), (B,))")
    Gc = np.einsum("kcij,bcj->bkci", G, c)                             # (B, nb, 3, M)
    quad = np.einsum("bkci,bci->bk", Gc, c)
    cross = np.take_along_axis(Gc, m[:, None, None, None], axis=-1)[..., 0].sum(-1)
    own = np.einsum("kcii->kci", G)[:, :, m].sum(1).T                  # (B, nb)
    return quad, cross, own


def band_energy_ratios(grams: ArrayLike, coef: ArrayLike, material: ArrayLike
                       ) -> NDArray[np.float64]:
    r"""Per-band energy ratios :math:`\lVert W_b D\mathbf c\rVert / \lVert W_b \rho\rVert`
    of :math:`D\mathbf c` against material ``material`` (RGB summed).

    Parameters
    ----------
    grams : array_like, (n_bands, 3, M, M)
        From :func:`band_grams`.
    coef : array_like, (B, M, 3)
    material : array_like of int, (B,)

    Returns
    -------
    ndarray, (B, n_bands): 1 where the recovery carries the material's energy in the band,
    below 1 where it draws the band too low (NaN for a band where the material is zero).

    Examples
    --------
    >>> from uvbrdf.brdf.grid import Grid
    >>> from uvbrdf.sampling.loo_errors import prepare
    >>> g = Grid(6, 6, 3)
    >>> s = prepare(np.random.default_rng(0).uniform(0, 1, (3, g.size, 3)), g)
    >>> c = np.zeros((1, 3, 3)); c[0, 1] = 0.5
    >>> band_energy_ratios(band_grams(s, (0.0, 45.0, 90.0)), c, [1]).round(6).tolist()
    [[0.5, 0.5]]
    """
    quad, _, own = _band_terms(grams, coef, material, "band_energy_ratios")
    with np.errstate(divide="ignore", invalid="ignore"):
        return np.where(own > 0, np.sqrt(np.maximum(quad, 0.0) / own), np.nan)
