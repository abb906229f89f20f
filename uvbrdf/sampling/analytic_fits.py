r"""Whole-BRDF baselines of Fig. 3: a Cook-Torrance fit and the bivariate (phi_d-averaged) model.

Both see the *entire* table of the material (no sampling budget), as in the paper: "For the
Cook-Torrance model, we used the parameters reported in [Ngan et al. 2005] -- these parameters
were optimized over the entire BRDF" (Sec. 3.2).

* :func:`fit_cook_torrance` fits, per material, the Cook-Torrance form that Ngan, Durand &
  Matusik (2005), "Experimental analysis of BRDF models" (EGSR), fitted to MERL,

  .. math::
      f_r = \frac{\rho_d}{\pi} + \rho_s\,\frac{F_S(F_0,\cos\theta_d)\, D(\theta_h)\, G}
            {4\cos\theta_i\cos\theta_o},\quad
      D = \frac{e^{-\tan^2\theta_h/m^2}}{\pi m^2\cos^4\theta_h},

  with Schlick's Fresnel :math:`F_S` and the V-groove :math:`G` (the lobe of
  :class:`uvbrdf.brdf.models.CookTorrance` with ``fresnel="schlick"``, which is 4 x this one).
  :math:`\rho_d, \rho_s, F_0` are per channel and :math:`m` is shared (Ngan shares :math:`F_0`
  too; per-channel :math:`F_0` is a slight superset).  Because :math:`F_S` is linear in
  :math:`F_0`, :math:`f_r = \rho_d/\pi + a\,(L_1) + b\,(L_0)` with :math:`L_{F_0}` the lobe at
  that :math:`F_0`, :math:`a = \rho_s F_0 \ge 0` and :math:`b = \rho_s(1-F_0) \ge 0`: for a
  fixed roughness the fit is an exact 3-column NNLS per channel, and :math:`m` is found by a
  1-D search over a log grid. The objective is the (optionally weighted) squared error over the
  measured bins; ``weights = cos theta_i cos theta_o`` gives Ngan's cosine-weighted fit.
* :func:`bivariate_model` is the bivariate reduction of Romeiro, Vasilyev & Zickler (2008),
  "Passive reflectometry" (ECCV): the BRDF averaged over :math:`\phi_d` at every
  :math:`(\theta_h, \theta_d)`, which is the best :math:`\phi_d`-independent approximation in the
  plain L2 sense.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np
from numpy.typing import ArrayLike, NDArray

from uvbrdf.brdf.grid import Grid
from uvbrdf.brdf.models import CookTorrance
from uvbrdf.common.nnls import nnls_l1_gram
from uvbrdf.common.progress import progress_bar
from uvbrdf.errors import UvbrdfError
from uvbrdf.sampling.samples import valid_bins

__all__ = [
    "CookTorranceFit",
    "cook_torrance_lobe",
    "fit_cook_torrance",
    "bivariate_model",
    "M_GRID",
]

#: Default roughness grid of the Cook-Torrance fit (log-spaced, 12 % steps).
M_GRID: NDArray[np.float64] = np.geomspace(0.001, 1.0, 60)


def cook_torrance_lobe(grid: Grid, m: float, F0: float, rows: ArrayLike | None = None
                       ) -> NDArray[np.float64]:
    r"""Ngan's Cook-Torrance specular lobe :math:`F_S D G / (4\cos\theta_i\cos\theta_o)` at the
    grid nodes (all, or the flat indices ``rows``), zero below the horizon.

    Examples
    --------
    >>> g = Grid(8, 4, 4)
    >>> lobe = cook_torrance_lobe(g, 0.3, 1.0)
    >>> expect = 1.0 / (np.pi * 0.09) / 4       # theta_h = 0 node: D = 1/(pi m^2), G = F = 1
    >>> bool(np.isclose(lobe[0], expect))
    True
    """
    th, td, pd = grid.angles()
    if rows is not None:
        r = np.asarray(rows)
        th, td, pd = th[r], td[r], pd[r]
    ct = CookTorrance(rho_d=0.0, F0=float(F0), m=float(m), fresnel="schlick")
    return ct.eval_angles(th, td, pd)[..., 0] / 4.0     # Ngan's D has the 1/pi, Eq. (1) not


class _CTBasis:
    r"""Cook-Torrance lobes at fixed bins for any roughness, from two evaluations of the model.

    With :math:`m = 1` the model gives :math:`V_{F_0}(\theta) = K_{F_0}(\theta)\,e^{-\tan^2
    \theta_h}`, so :math:`L_{F_0}(m) = V_{F_0}\, e^{-\tan^2\theta_h (1/m^2 - 1)} / (4 m^2)`
    exactly (for :math:`m \le 1`, where nothing overflows).
    """

    def __init__(self, grid: Grid, rows: NDArray[np.int64]) -> None:
        th, td, pd = (a[rows] for a in grid.angles())
        self.v1 = CookTorrance(rho_d=0.0, F0=1.0, m=1.0, fresnel="schlick").eval_angles(
            th, td, pd)[..., 0]
        self.v0 = CookTorrance(rho_d=0.0, F0=0.0, m=1.0, fresnel="schlick").eval_angles(
            th, td, pd)[..., 0]
        self.t2 = np.tan(th) ** 2

    def lobes(self, m: float) -> tuple[NDArray[np.float64], NDArray[np.float64]]:
        if not 0 < m <= 1:
            raise UvbrdfError(f"Cook-Torrance roughness must be in (0, 1], got {m}")
        e = np.exp(-self.t2 * (1.0 / m**2 - 1.0)) / (4.0 * m**2)
        return self.v1 * e, self.v0 * e


@dataclass(frozen=True)
class CookTorranceFit:
    r"""Per-material Cook-Torrance parameters (Ngan et al. 2005 form).

    Attributes
    ----------
    rho_d, rho_s, F0 : ndarray, (M, 3)
    m : ndarray, (M,)
    sse : ndarray, (M,)
        The minimised (weighted) squared error, summed over channels.
    """

    rho_d: NDArray[np.float64]
    rho_s: NDArray[np.float64]
    F0: NDArray[np.float64]
    m: NDArray[np.float64]
    sse: NDArray[np.float64]

    def evaluator(self, grid: Grid, rows: ArrayLike | None = None):  # noqa: ANN201
        """A function ``i -> (n_rows, 3)`` tabulating material ``i`` (the lobe geometry is
        computed once, so evaluating many materials is cheap).

        Examples
        --------
        >>> fit = CookTorranceFit(np.full((2, 3), 0.5), np.zeros((2, 3)), np.ones((2, 3)),
        ...                       np.array([0.2, 0.3]), np.zeros(2))
        >>> fit.evaluator(Grid(4, 2, 2), rows=[0, 1])(1).shape
        (2, 3)
        """
        r = np.arange(grid.size) if rows is None else np.asarray(rows, dtype=np.int64)
        basis = _CTBasis(grid, r)

        def one(i: int) -> NDArray[np.float32]:
            l1, l0 = basis.lobes(float(self.m[i]))
            a, b = self.rho_s[i] * self.F0[i], self.rho_s[i] * (1 - self.F0[i])
            return (self.rho_d[i] / np.pi + l1[:, None] * a + l0[:, None] * b).astype(
                np.float32)

        return one

    def evaluate(self, grid: Grid, rows: ArrayLike | None = None, material: int | None = None
                 ) -> NDArray[np.float32]:
        """Tabulate the fitted BRDFs, (M, n_rows, 3), or (n_rows, 3) for one ``material``.

        Examples
        --------
        >>> fit = CookTorranceFit(np.full((1, 3), 0.5), np.zeros((1, 3)), np.ones((1, 3)),
        ...                       np.array([0.2]), np.zeros(1))
        >>> bool(np.allclose(fit.evaluate(Grid(4, 2, 2), rows=[0]), 0.5 / np.pi))
        True
        """
        mats = range(self.m.size) if material is None else [int(material)]
        one = self.evaluator(grid, rows)
        out = [one(i) for i in mats]
        return out[0] if material is not None else np.stack(out)


def fit_cook_torrance(table: ArrayLike, grid: Grid, *, weights: ArrayLike | None = None,
                      valid: ArrayLike | None = None, m_grid: ArrayLike | None = None,
                      tile: int = 32768, progress: bool = False) -> CookTorranceFit:
    r"""Fit the Cook-Torrance model of Ngan et al. (2005) to whole tabulated BRDFs.

    Minimises :math:`\sum_{\text{bins}} w^2 (f_r - \rho)^2` per material over the bins measured
    in every material (or ``valid``), exactly in the linear parameters (NNLS) for each
    roughness of ``m_grid``, keeping the best roughness.

    Parameters
    ----------
    table : array_like, (M, grid.size, 3)
        Tabulated BRDFs (negative = unmeasured).
    grid : Grid
    weights : array_like, (grid.size,), optional
        Per-bin weights (``cos theta_i cos theta_o`` for Ngan's cosine-weighted fit).
    valid : array_like of bool, (grid.size,), optional
    m_grid : array_like, optional
        Roughness candidates (default :data:`M_GRID`).
    tile : int
        Bins per streamed tile.
    progress : bool
        Show a progress bar over the roughness grid.

    Returns
    -------
    CookTorranceFit

    Examples
    --------
    >>> g = Grid(30, 15, 15)
    >>> truth = CookTorranceFit(np.array([[0.3, 0.2, 0.1]]), np.array([[0.4, 0.4, 0.4]]),
    ...                         np.array([[0.6, 0.6, 0.6]]), np.array([0.25]), np.zeros(1))
    >>> table = np.where(g.above_horizon()[:, None], truth.evaluate(g), -1.0)
    >>> fit = fit_cook_torrance(table, g, m_grid=[0.1, 0.25, 0.5])
    >>> float(fit.m[0]), np.round(fit.rho_s[0], 4).tolist(), np.round(fit.F0[0], 4).tolist()
    (0.25, [0.4, 0.4, 0.4], [0.6, 0.6, 0.6])
    """
    T = np.asarray(table)
    if T.ndim != 3 or T.shape[1] != grid.size or T.shape[2] != 3:
        raise UvbrdfError(f"fit_cook_torrance: table has shape {T.shape}, expected (M, "
                          f"{grid.size}, 3) for grid {grid.shape}")
    M = T.shape[0]
    ok = valid_bins(T) & grid.above_horizon() if valid is None else np.asarray(valid, bool)
    rows = np.flatnonzero(ok)
    if rows.size == 0:
        raise UvbrdfError("fit_cook_torrance: no bin is measured in every material")
    w = None if weights is None else np.asarray(weights, dtype=np.float64)
    ms = M_GRID if m_grid is None else np.asarray(m_grid, dtype=np.float64)
    if ms.min() <= 0 or ms.max() > 1:
        raise UvbrdfError("fit_cook_torrance: m_grid values must be in (0, 1]")
    rr = np.zeros((M, 3))                    # sum w^2 rho^2 per material and channel
    G = np.zeros((ms.size, 3, 3))            # per roughness: Gram of (1/pi, L_1, L_0)
    b = np.zeros((ms.size, 3, M * 3))        # per roughness: columns^T W^2 rho
    for s in progress_bar(range(0, rows.size, tile), desc="Cook-Torrance fit", show=progress):
        r = rows[s:s + tile]
        basis = _CTBasis(grid, r)
        X = np.maximum(T[:, r, :], 0.0).astype(np.float64)           # (M, t, 3)
        ww = np.ones(r.size) if w is None else w[r] ** 2
        rr += np.einsum("mtc,t,mtc->mc", X, ww, X)
        Xw = (X * ww[None, :, None]).transpose(1, 0, 2).reshape(r.size, M * 3)
        lob = np.empty((ms.size, 2, r.size))
        for k, m in enumerate(ms):
            lob[k, 0], lob[k, 1] = basis.lobes(float(m))
        lw = lob * ww
        c0 = 1.0 / np.pi
        G[:, 0, 0] += c0 * c0 * ww.sum()
        G[:, 0, 1:] += c0 * lw.sum(axis=2)
        G[:, 1:, 1:] += lw @ np.swapaxes(lob, 1, 2)
        b[:, 0] += c0 * Xw.sum(axis=0)
        b[:, 1:] += (lob.reshape(-1, r.size) @ Xw).reshape(ms.size, 2, M * 3)
    G[:, 1:, 0] = G[:, 0, 1:]
    b = b.transpose(0, 2, 1)                                          # (n_m, M*3, 3)
    c = nnls_l1_gram(np.repeat(G, M * 3, axis=0), b.reshape(-1, 3)).reshape(ms.size, M, 3, 3)
    bb = b.reshape(ms.size, M, 3, 3)
    e = (rr[None] - 2 * np.einsum("kmcj,kmcj->kmc", c, bb)
         + np.einsum("kmci,kij,kmcj->kmc", c, G, c))
    sse = np.maximum(e, 0.0).sum(axis=2)                              # (n_m, M)
    coef = c
    best = np.argmin(sse, axis=0)
    c = coef[best, np.arange(M)]                                   # (M, 3, 3)
    rho_d = c[..., 0]
    a, b_ = c[..., 1], c[..., 2]
    rho_s = a + b_
    F0 = np.divide(a, rho_s, out=np.zeros_like(a), where=rho_s > 0)
    return CookTorranceFit(rho_d=rho_d, rho_s=rho_s, F0=F0, m=ms[best],
                           sse=sse[best, np.arange(M)])


def bivariate_model(table: ArrayLike, grid: Grid, valid: ArrayLike | None = None
                    ) -> NDArray[np.float32]:
    r"""The bivariate reduction of Romeiro et al. (2008): :math:`\bar\rho(\theta_h, \theta_d)`
    = mean of the measured :math:`\rho(\theta_h, \theta_d, \cdot)` over :math:`\phi_d`,
    broadcast back over :math:`\phi_d`.

    Parameters
    ----------
    table : array_like, (grid.size, 3) or (M, grid.size, 3); negative = unmeasured.
    grid : Grid
    valid : array_like of bool, (grid.size,), optional
        Cells that take part in the average (default: the non-negative ones, per material).

    Returns
    -------
    ndarray, same shape as ``table``, float32 (cells with no measured phi_d get -1).

    Examples
    --------
    >>> g = Grid(2, 2, 4)
    >>> t = np.arange(g.size, dtype=float)[:, None].repeat(3, 1)
    >>> bivariate_model(t, g)[:4, 0]
    array([1.5, 1.5, 1.5, 1.5], dtype=float32)
    """
    T = np.asarray(table, dtype=np.float32)
    single = T.ndim == 2
    if single:
        T = T[None]
    if T.ndim != 3 or T.shape[1] != grid.size:
        raise UvbrdfError(f"bivariate_model: table has shape {np.shape(table)}, expected "
                          f"(..., {grid.size}, 3) for grid {grid.shape}")
    C = T.shape[-1]
    X = T.reshape(T.shape[0], grid.n_theta_h, grid.n_theta_d, grid.n_phi_d, C)
    ok = X >= 0
    if valid is not None:
        ok &= np.asarray(valid, bool).reshape(1, *grid.shape, 1)
    s = np.where(ok, X, 0.0).sum(axis=3, keepdims=True)
    n = ok.sum(axis=3, keepdims=True)
    mean = np.where(n > 0, s / np.maximum(n, 1), -1.0).astype(np.float32)
    out = np.broadcast_to(mean, X.shape).reshape(T.shape).copy()
    return out[0] if single else out
