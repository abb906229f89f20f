r"""Sampling operators S: which BRDF values a measurement budget observes (Sec. 3.2, Fig. 3).

A sampling operator maps a tabulated BRDF :math:`\rho` (a table ``(grid.size, 3)`` on a
:class:`~uvbrdf.brdf.grid.Grid`) to measurements :math:`y_i = S_i\rho + \eta_i` (Eq. 3 of Hui et al.
2017).  Every operator here is *linear* and stored as ``(index, weight)`` pairs into the flat
table: one tap per sample for MERL's nearest-bin (``floor``) rule, eight for trilinear
interpolation between nodes (:meth:`Grid.trilinear`), so :math:`S D` for a whole dictionary is
one gather (:func:`design_matrix`).

The strategies compared in the paper's Fig. 3, each for a budget of ``n_samples``:

* :func:`univariate` -- collocated light and camera: random :math:`\theta_h` at
  :math:`\theta_d = \phi_d = 0` (the paper's method);
* :func:`bivariate` -- random :math:`(\theta_h, \theta_d)` at a fixed :math:`\phi_d = \pi/2`
  (the "bivariate sampling" of Sec. 3.2, in the space of Romeiro et al. 2008);
* :func:`isotropic` -- Hui et al. (2016): normal at the pole, random light/view pairs uniform
  over the hemisphere (the full 3-D isotropic space);
* :func:`optimal` -- an optimised set in the spirit of Nielsen et al. (2015) and Xu et al.
  (2016): bins chosen greedily from the *training* dictionary to minimise the condition number
  of its principal components sampled at the chosen bins.

Random draws are "uniform over the grid" by default: univariate/bivariate samples pick distinct
bins of the table's (warped) axes, i.e. the way one samples "the :math:`\theta_h` axis of the
BRDFs"; the sample position is jittered uniformly inside its bin (which matters only for
trilinear reads).  ``spacing="angle"`` draws uniform angles instead.  :func:`measure` applies an
operator to a table and optionally adds noise.

Tables hold negative values in unmeasured cells; samplers never use a cell outside ``valid``
(default: the bins whose node is above the horizon), and reads treat negative cells as 0.

Example, with a user's own dictionary on any grid::

    g = Grid(90, 45, 45)                                   # the grid the table is stated on
    S = univariate(g, 20, shape=(5,), rng=np.random.default_rng(0))   # 5 trials x 20 samples
    A = design_matrix(my_table, S)                         # (5, 20, n_materials, 3) = S D
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np
from numpy.typing import ArrayLike, NDArray

from uvbrdf.brdf.coords import dirs_to_half_diff, fold_phi_d, half_diff_to_dirs
from uvbrdf.brdf.grid import HALF_PI, Grid
from uvbrdf.errors import UvbrdfError

__all__ = [
    "METHODS",
    "RANDOM_METHODS",
    "Samples",
    "valid_bins",
    "bin_cosines",
    "at_angles",
    "univariate",
    "bivariate",
    "isotropic",
    "optimal",
    "optimal_folds",
    "sample",
    "measure",
    "add_noise",
    "design_matrix",
]

#: The sampling strategies of Fig. 3, in display order.
METHODS: tuple[str, ...] = ("univariate", "bivariate", "isotropic", "optimal")
#: Strategies :func:`sample` draws by name: the random ones of :data:`METHODS` and two variants,
#: ``univariate-stratified`` (one sample per stratum of the theta_h axis) and
#: ``isotropic-grid`` (isotropic, uniform over the table's bins).
RANDOM_METHODS: tuple[str, ...] = ("univariate", "bivariate", "isotropic",
                                   "univariate-stratified", "isotropic-grid")

_INTERP = ("nearest", "trilinear")


@dataclass(frozen=True)
class Samples:
    """A linear sampling operator: ``K`` samples per batch element, each a weighted table read.

    Attributes
    ----------
    method : str
        Name of the strategy that produced it.
    grid : Grid
        The grid of the tables it reads.
    index : ndarray of int64, (..., K, P)
        Flat table indices of each sample's taps (P = 1 nearest, 8 trilinear).
    weight : ndarray of float32, (..., K, P)
        Tap weights (each sample's weights sum to 1).
    theta_h, theta_d, phi_d : ndarray of float64, (..., K)
        Where the samples are, in radians (phi_d folded into [0, pi)).

    Examples
    --------
    >>> S = at_angles(Grid(10, 5, 5), [0.0, 0.3], [0.0, 0.2], [0.0, 1.0])
    >>> S.n_samples, S.batch_shape, S.index.shape
    (2, (), (2, 1))
    >>> S.apply(np.arange(250.0)[:, None].repeat(3, 1))[:, 0]
    array([  0., 101.])
    """

    method: str
    grid: Grid
    index: NDArray[np.int64]
    weight: NDArray[np.float32]
    theta_h: NDArray[np.float64]
    theta_d: NDArray[np.float64]
    phi_d: NDArray[np.float64]

    def __post_init__(self) -> None:
        if self.index.shape != self.weight.shape or self.index.ndim < 2:
            raise UvbrdfError(f"Samples: index {self.index.shape} and weight "
                              f"{self.weight.shape} must share a shape (..., K, P)")
        for name in ("theta_h", "theta_d", "phi_d"):
            if getattr(self, name).shape != self.index.shape[:-1]:
                raise UvbrdfError(f"Samples: {name} must have shape {self.index.shape[:-1]}")

    @property
    def n_samples(self) -> int:
        """K, the samples per batch element (the measurement budget)."""
        return int(self.index.shape[-2])

    @property
    def batch_shape(self) -> tuple[int, ...]:
        """Leading shape: e.g. (materials, trials)."""
        return tuple(self.index.shape[:-2])

    @property
    def interp(self) -> str:
        """'nearest' (one tap) or 'trilinear' (eight)."""
        return "nearest" if self.index.shape[-1] == 1 else "trilinear"

    def __getitem__(self, key: object) -> Samples:
        """Sub-batch, e.g. ``S[3]`` or ``S[:, :2]`` (the K and tap axes are kept)."""
        t = self.theta_h[key]  # type: ignore[index]
        if t.ndim == 0 or t.shape[-1] != self.n_samples:
            raise UvbrdfError("Samples: index only the batch axes, not the sample axis")
        return Samples(self.method, self.grid, self.index[key], self.weight[key],  # type: ignore
                       t, self.theta_d[key], self.phi_d[key])  # type: ignore[index]

    def cosines(self) -> tuple[NDArray[np.float64], NDArray[np.float64]]:
        """(cos theta_i, cos theta_o) of each sample's light and view directions (..., K)."""
        wi, wo = half_diff_to_dirs(self.theta_h, self.theta_d, self.phi_d)
        return wi[..., 2], wo[..., 2]

    def cosine_weights(self) -> NDArray[np.float64]:
        """cos theta_i * cos theta_o per sample (clipped at 0): weights of a cosine-weighted fit."""
        ci, co = self.cosines()
        return np.clip(ci, 0.0, None) * np.clip(co, 0.0, None)

    def apply(self, table: ArrayLike) -> NDArray[np.float64]:
        """:math:`S\\rho` for one table ``(grid.size, 3)``: returns (..., K, 3), noise-free."""
        t = np.asarray(table)
        if t.ndim != 2 or t.shape[0] != self.grid.size:
            raise UvbrdfError(f"Samples.apply: table has shape {t.shape}, expected "
                              f"({self.grid.size}, channels) for grid {self.grid.shape}")
        v = np.maximum(t[self.index], 0.0).astype(np.float64)
        return np.einsum("...kp,...kpc->...kc", self.weight.astype(np.float64), v)


def _check_grid(grid: Grid) -> Grid:
    if not isinstance(grid, Grid):
        raise UvbrdfError("sampling: grid must be a uvbrdf.brdf.grid.Grid, "
                          f"got {type(grid).__name__}"
                          " (use uvbrdf.brdf.grid.as_grid)")
    return grid


def _rng(rng: np.random.Generator | int | None) -> np.random.Generator:
    return rng if isinstance(rng, np.random.Generator) else np.random.default_rng(rng)


def _shape(shape: int | tuple[int, ...]) -> tuple[int, ...]:
    return (int(shape),) if np.ndim(shape) == 0 else tuple(int(s) for s in shape)  # type: ignore


def valid_bins(table: ArrayLike) -> NDArray[np.bool_]:
    """Bins measured (non-negative) in every material and channel of a table.

    Parameters
    ----------
    table : array_like, (N, 3) or (M, N, 3)

    Returns
    -------
    ndarray of bool, (N,)

    Examples
    --------
    >>> valid_bins(np.array([[[1.0, 0, 0], [-1, 0, 0]], [[2.0, 0, 0], [1, 1, 1]]]))
    array([ True, False])
    """
    t = np.asarray(table)
    if t.ndim == 2:
        t = t[None]
    if t.ndim != 3:
        raise UvbrdfError(f"valid_bins: table must be (N, 3) or (M, N, 3), got {t.shape}")
    return np.all(t >= 0, axis=(0, 2))


def bin_cosines(grid: Grid) -> tuple[NDArray[np.float64], NDArray[np.float64]]:
    """(cos theta_i, cos theta_o) at every grid node, clipped at 0 (flat, storage order).

    Examples
    --------
    >>> ci, co = bin_cosines(Grid(4, 2, 2))
    >>> float(ci[0]), float(co[0])
    (1.0, 1.0)
    """
    wi, wo = half_diff_to_dirs(*_check_grid(grid).angles())
    return np.clip(wi[..., 2], 0.0, None), np.clip(wo[..., 2], 0.0, None)


def at_angles(grid: Grid, theta_h: ArrayLike, theta_d: ArrayLike, phi_d: ArrayLike, *,
              interp: str = "nearest", method: str = "custom") -> Samples:
    """A sampling operator reading a table at given angles (radians).

    ``nearest`` uses MERL's reader rule (:meth:`Grid.nearest_index`, ``floor`` per axis);
    ``trilinear`` interpolates between nodes (:meth:`Grid.trilinear`).

    Examples
    --------
    >>> g = Grid(4, 2, 2)
    >>> S = at_angles(g, [0.1], [0.0], [0.0], interp="trilinear")
    >>> S.index.shape, round(float(S.weight.sum()), 6)
    ((1, 8), 1.0)
    """
    grid = _check_grid(grid)
    if interp not in _INTERP:
        raise UvbrdfError(f"sampling: interp must be one of {_INTERP}, got {interp!r}")
    th, td, pd = np.broadcast_arrays(*(np.asarray(a, dtype=np.float64)
                                       for a in (theta_h, theta_d, phi_d)))
    if th.ndim == 0:
        th, td, pd = th[None], td[None], pd[None]
    pd = fold_phi_d(pd)
    if interp == "nearest":
        idx = grid.nearest_index(th, td, pd)[..., None]
        w = np.ones(idx.shape, np.float32)
    else:
        idx, w = grid.trilinear(th, td, pd)
        w = w.astype(np.float32)
    return Samples(method, grid, idx.astype(np.int64), w, th.copy(), td.copy(), pd.copy())


def _theta_h_of(u: NDArray[np.float64], n: int) -> NDArray[np.float64]:
    """Inverse of the sqrt warp: warped coordinate u in [0, n) -> theta_h."""
    return (np.clip(u, 0.0, n) / n) ** 2 * HALF_PI


def _pick_bins(rng: np.random.Generator, shape: tuple[int, ...], ok: NDArray[np.bool_],
               k: int) -> NDArray[np.int64]:
    """k distinct candidates (flat positions into ``ok``) per batch element, uniformly."""
    n_ok = int(ok.sum())
    if n_ok == 0:
        raise UvbrdfError("sampling: no valid bins to sample from (check the table's measured "
                          "cells / the valid mask)")
    cand = np.flatnonzero(ok)
    if k <= n_ok:
        keys = rng.random(shape + (n_ok,))
        pos = np.argpartition(keys, k - 1, axis=-1)[..., :k] if k < n_ok else np.argsort(keys)
        pos = np.take_along_axis(pos, np.argsort(np.take_along_axis(keys, pos, -1), -1), -1)
    else:  # budget larger than the candidate set: draw with replacement
        pos = rng.integers(0, n_ok, shape + (k,))
    return cand[pos]


def _finish(grid: Grid, method: str, interp: str, th: NDArray[np.float64],
            td: NDArray[np.float64], pd: NDArray[np.float64], snap: tuple,
            valid: NDArray[np.bool_]) -> Samples:
    """Build the operator; trilinear samples whose taps touch invalid cells snap to their node."""
    S = at_angles(grid, th, td, pd, interp=interp, method=method)
    if interp == "trilinear":
        bad = np.any(~valid[S.index] & (S.weight > 0), axis=-1)
        if bad.any():
            th, td, pd = th.copy(), td.copy(), pd.copy()
            th[bad], td[bad], pd[bad] = snap[0][bad], snap[1][bad], snap[2][bad]
            S = at_angles(grid, th, td, pd, interp=interp, method=method)
    return S


def univariate(grid: Grid, n_samples: int, *, shape: int | tuple[int, ...] = (),
               rng: np.random.Generator | int | None = None, interp: str = "nearest",
               spacing: str = "grid", valid: ArrayLike | None = None) -> Samples:
    r"""Univariate sampling (the paper's method): random :math:`\theta_h` at
    :math:`\theta_d = \phi_d = 0`, i.e. a collocated light and camera (Sec. 3, Eq. 3).

    Parameters
    ----------
    grid : Grid
    n_samples : int
        Budget K per batch element.
    shape : int or tuple
        Batch shape, e.g. ``(n_materials, n_trials)``; every element draws independently.
    rng : Generator or seed
    interp : {"nearest", "trilinear"}
    spacing : {"grid", "stratified", "angle"}
        ``grid``: K distinct :math:`\theta_h` bins, uniformly (the sqrt-warped axis packs
        them near the specular peak) -- the paper's "randomly sample the :math:`\theta_h`
        axis"; ``stratified``: one random position in each of K equal strata of the warped axis
        (even coverage, as a flash photo sweeping :math:`\theta_h` gives); ``angle``:
        :math:`\theta_h` uniform in [0, pi/2) (rarely near the peak).
    valid : array_like of bool, (grid.size,), optional
        Cells that may be read (default: nodes above the horizon).

    Examples
    --------
    >>> S = univariate(Grid(90, 45, 45), 20, shape=(5,), rng=np.random.default_rng(0))
    >>> S.index.shape, bool(np.all(S.theta_d == 0)), bool(np.all(S.phi_d == 0))
    ((5, 20, 1), True, True)
    >>> bool(np.all(np.isin(S.index, Grid(90, 45, 45).univariate_indices())))
    True
    """
    grid, rng, shape = _check_grid(grid), _rng(rng), _shape(shape)
    valid = grid.above_horizon() if valid is None else np.asarray(valid, bool)
    nh = grid.n_theta_h
    if spacing == "grid":
        ok = valid[grid.univariate_indices()]
        i = _pick_bins(rng, shape, ok, int(n_samples)).astype(np.float64)
        u = i + rng.random(i.shape)
    elif spacing in ("angle", "stratified"):
        k = int(n_samples)
        if spacing == "angle":
            u = np.sqrt(rng.random(shape + (k,))) * nh
        else:
            u = (np.arange(k) + rng.random(shape + (k,))) / k * nh
        ok_all = valid[grid.univariate_indices()]
        if not ok_all.any():
            raise UvbrdfError("univariate: no valid bin on the univariate slice")
        i = np.clip(np.floor(u), 0, nh - 1).astype(int)
        if not ok_all[i].all():  # move samples off unmeasured bins to the closest measured one
            good = np.flatnonzero(ok_all)
            near = good[np.abs(good[None, :] - i.reshape(-1, 1)).argmin(axis=1)].reshape(i.shape)
            u = np.where(ok_all[i], u, near + 0.5)
        i = np.clip(np.floor(u), 0, nh - 1)
    else:
        raise UvbrdfError(f"univariate: spacing must be 'grid', 'stratified' or 'angle', got "
                          f"{spacing!r}")
    th = _theta_h_of(u, nh)
    zero = np.zeros_like(th)
    return _finish(grid, "univariate", interp, th, zero, zero,
                   (_theta_h_of(i, nh), zero, zero), valid)


def bivariate(grid: Grid, n_samples: int, *, shape: int | tuple[int, ...] = (),
              rng: np.random.Generator | int | None = None, interp: str = "nearest",
              spacing: str = "grid", phi_d: float = HALF_PI,
              valid: ArrayLike | None = None) -> Samples:
    r"""Bivariate sampling: random :math:`(\theta_h, \theta_d)` at a fixed :math:`\phi_d`.

    The 2-D space of Romeiro et al. (2008); the paper's "bivariate sampling" (Sec. 3.2).
    :math:`\phi_d = \pi/2` (default) keeps every :math:`(\theta_h, \theta_d)` with both angles
    below :math:`\pi/2` above the horizon (:math:`\cos\theta_{i,o} =
    \cos\theta_h\cos\theta_d`).

    Parameters
    ----------
    grid, n_samples, shape, rng, interp, valid
        As in :func:`univariate`.
    spacing : {"grid", "angle"}
        ``grid``: K distinct (theta_h, theta_d) bins; ``angle``: theta_h and theta_d uniform.
    phi_d : float
        The fixed difference azimuth (radians).

    Examples
    --------
    >>> S = bivariate(Grid(90, 45, 45), 20, rng=0)
    >>> S.n_samples, bool(np.allclose(S.phi_d, np.pi / 2))
    (20, True)
    """
    grid, rng, shape = _check_grid(grid), _rng(rng), _shape(shape)
    valid = grid.above_horizon() if valid is None else np.asarray(valid, bool)
    nh, nd = grid.n_theta_h, grid.n_theta_d
    pd0 = float(fold_phi_d(phi_d))
    k_p = int(np.clip(np.floor(pd0 / np.pi * grid.n_phi_d), 0, grid.n_phi_d - 1))
    ii, jj = np.meshgrid(np.arange(nh), np.arange(nd), indexing="ij")
    ok = valid[grid.flat_index(ii, jj, k_p)].ravel()
    k = int(n_samples)
    if spacing == "grid":
        b = _pick_bins(rng, shape, ok, k)
        i, j = (b // nd).astype(np.float64), (b % nd).astype(np.float64)
        u, v = i + rng.random(i.shape), j + rng.random(j.shape)
    elif spacing == "angle":
        u = np.sqrt(rng.random(shape + (k,))) * nh
        v = rng.random(shape + (k,)) * nd
        i, j = np.floor(u), np.floor(v)
        bad = ~ok[(i * nd + j).astype(int)]
        if bad.any():
            first = np.flatnonzero(ok)[0]
            u[bad], v[bad] = first // nd, first % nd
            i, j = np.floor(u), np.floor(v)
    else:
        raise UvbrdfError(f"bivariate: spacing must be 'grid' or 'angle', got {spacing!r}")
    th, td = _theta_h_of(u, nh), v / nd * HALF_PI
    pd = np.full_like(th, pd0)
    return _finish(grid, "bivariate", interp, th, td, pd,
                   (_theta_h_of(i, nh), j / nd * HALF_PI, pd), valid)


def isotropic(grid: Grid, n_samples: int, *, shape: int | tuple[int, ...] = (),
              rng: np.random.Generator | int | None = None, interp: str = "nearest",
              spacing: str = "hemisphere", valid: ArrayLike | None = None,
              max_rounds: int = 200) -> Samples:
    r"""Isotropic sampling as in Hui et al. (2016): normal at the pole and random light/view
    pairs, read at their Rusinkiewicz angles (the full 3-D isotropic space).

    Parameters
    ----------
    grid, n_samples, shape, rng, interp, valid
        As in :func:`univariate`.
    spacing : {"hemisphere", "grid"}
        ``hemisphere`` (default): light and view drawn independently and uniformly in solid
        angle over the upper hemisphere -- few pairs land near the specular peak
        (:math:`	heta_h` small); draws whose cell (trilinear: any tap with weight > 0) is not
        ``valid`` are redrawn.  ``grid``: K distinct valid bins of the whole
        :math:`(	heta_h, 	heta_d, \phi_d)` table, uniformly ("randomly sample the isotropic
        BRDF space", Sec. 3.2, read literally), which over-samples the specular peak as the
        sqrt-warped :math:`	heta_h` axis does.

    Examples
    --------
    >>> g = Grid(90, 45, 45)
    >>> S = isotropic(g, 20, shape=(2,), rng=0)
    >>> S.index.shape, bool(g.above_horizon()[S.index].all())
    ((2, 20, 1), True)
    >>> bool(np.median(isotropic(g, 200, rng=0, spacing="grid").theta_h)
    ...      < np.median(isotropic(g, 200, rng=0).theta_h))
    True
    """
    grid, rng, shape = _check_grid(grid), _rng(rng), _shape(shape)
    if interp not in _INTERP:
        raise UvbrdfError(f"sampling: interp must be one of {_INTERP}, got {interp!r}")
    valid = grid.above_horizon() if valid is None else np.asarray(valid, bool)
    full = shape + (int(n_samples),)
    if spacing == "grid":
        cand = np.flatnonzero(valid)
        if cand.size == 0:
            raise UvbrdfError("isotropic: no valid bins to sample from")
        b = cand[rng.integers(0, cand.size, full)]        # duplicates are rare and harmless
        i_h, rem = np.divmod(b, grid.n_theta_d * grid.n_phi_d)
        i_d, i_p = np.divmod(rem, grid.n_phi_d)
        u, v, w = (x + rng.random(full) for x in (i_h, i_d, i_p))
        th = _theta_h_of(u, grid.n_theta_h)
        td, pd = v / grid.n_theta_d * HALF_PI, w / grid.n_phi_d * np.pi
        snap = (_theta_h_of(i_h.astype(float), grid.n_theta_h),
                i_d / grid.n_theta_d * HALF_PI, i_p / grid.n_phi_d * np.pi)
        return _finish(grid, "isotropic", interp, th, td, pd, snap, valid)
    if spacing != "hemisphere":
        raise UvbrdfError(f"isotropic: spacing must be 'hemisphere' or 'grid', got {spacing!r}")
    ang = [np.zeros(full) for _ in range(3)]
    todo = np.ones(full, dtype=bool)
    for _ in range(max_rounds):
        n = int(todo.sum())
        if n == 0:
            break
        ci, co = rng.random(n), rng.random(n)
        pi_, po = rng.uniform(0, 2 * np.pi, n), rng.uniform(0, 2 * np.pi, n)
        si, so = np.sqrt(1 - ci**2), np.sqrt(1 - co**2)
        wi = np.stack([si * np.cos(pi_), si * np.sin(pi_), ci], -1)
        wo = np.stack([so * np.cos(po), so * np.sin(po), co], -1)
        th, _, td, pd = dirs_to_half_diff(wi, wo)
        pd = fold_phi_d(pd)
        S = at_angles(grid, th, td, pd, interp=interp)
        good = np.all(valid[S.index] | (S.weight == 0), axis=-1) & (ci > 0) & (co > 0)
        pos = tuple(p[good] for p in np.nonzero(todo))
        for a, val in zip(ang, (th, td, pd), strict=True):
            a[pos] = val[good]
        todo[pos] = False
    if todo.any():
        raise UvbrdfError("isotropic: could not draw valid samples (the valid mask covers "
                          "almost none of the hemisphere; check the table's measured cells)")
    return at_angles(grid, *ang, interp=interp, method="isotropic")


def _weighted_gram(dictionary: NDArray, rows: NDArray[np.int64], weights: NDArray | None,
                   atoms: NDArray[np.int64]) -> NDArray[np.float64]:
    """sum_c D_c^T W^2 D_c over the given bins and atoms, streamed in tiles (M, M)."""
    M = atoms.size
    G = np.zeros((M, M))
    for s in range(0, rows.size, 16384):
        r = rows[s:s + 16384]
        X = np.maximum(dictionary[np.ix_(atoms, r)], 0.0).astype(np.float32)   # (M, t, 3)
        if weights is not None:
            X = X * weights[r][None, :, None].astype(np.float32)
        X = X.reshape(M, -1)
        G += (X @ X.T).astype(np.float64)
    return G


def _greedy_condition(X: NDArray[np.float64], G: NDArray[np.float64], K: int, kb: int,
                      shortlist: int) -> NDArray[np.int64]:
    """Greedy minimisation of the condition number of the sampled principal components.

    ``X`` (M, Nc, 3): the (weighted) atoms at the candidate bins; ``G`` (M, M): their Gram
    matrix over the whole table. Returns K candidate positions (into Nc).
    """
    from scipy.linalg import eigh

    M, Nc = X.shape[0], X.shape[1]
    ev, V = eigh(G, subset_by_index=[M - kb, M - 1])                   # top kb, ascending
    ev, V = np.maximum(ev[::-1], 1e-300), V[:, ::-1]
    Q = (np.ascontiguousarray(X.transpose(1, 2, 0)).reshape(Nc * 3, M) @ V) / np.sqrt(ev)
    chosen: list[int] = []
    avail = np.ones(Nc, dtype=bool)
    for t in range(1, K + 1):
        k = min(t, kb)
        Qf = Q[:, :k]                                                  # (Nc * 3, k)
        Qs = Q.reshape(Nc, 3, kb)[chosen, :, :k].reshape(-1, k)
        SS = Qs.T @ Qs
        eps = 1e-9 * max(np.trace(SS), 1e-300) + 1e-300
        inv = np.linalg.inv(SS + eps * np.eye(k))
        lev = ((Qf @ inv) * Qf).reshape(Nc, 3 * k).sum(axis=1)
        if not avail.any():
            avail[:] = True                  # budget beyond the pool: allow repeats
        lev = np.where(avail, lev, -np.inf)
        n_top = min(shortlist, Nc)
        top = np.argpartition(-lev, n_top - 1)[:n_top]
        top = top[np.isfinite(lev[top])]
        Qt = Q.reshape(Nc, 3, kb)[top, :, :k]
        e = np.linalg.eigvalsh(SS[None] + np.swapaxes(Qt, 1, 2) @ Qt)
        cond = np.sqrt(np.maximum(e[:, -1], 0) / np.maximum(e[:, 0], 1e-300))
        best = int(top[np.lexsort((-lev[top], cond))[0]])
        chosen.append(best)
        avail[best] = False
    return np.asarray(chosen, dtype=np.int64)


def optimal(dictionary: ArrayLike, grid: Grid, n_samples: int, *,
            rng: np.random.Generator | int | None = None, valid: ArrayLike | None = None,
            weights: ArrayLike | None = None, n_candidates: int = 2048,
            n_basis: int | None = None, shortlist: int = 48,
            gram: ArrayLike | None = None, atoms: ArrayLike | None = None,
            interp: str = "nearest") -> Samples:
    r"""An optimised sample set chosen from a training dictionary (after Nielsen et al. 2015).

    Nielsen et al. (2015), "On optimal, minimal BRDF sampling for reflectance acquisition",
    choose directions that minimise the condition number of the dictionary's principal
    components sampled there; Xu et al. (2016) extend it to near-field captures. Here, greedily
    for :math:`t = 1..K`: with :math:`Q_t` the first :math:`\min(t, n_{basis})` principal
    components of the (channel-stacked, optionally ``weights``-weighted) dictionary,
    add the candidate bin that minimises :math:`\kappa(S_t Q_t)`.  Candidates are a random pool
    of ``n_candidates`` valid nodes; the exact condition number is evaluated on the
    ``shortlist`` candidates of largest leverage :math:`q^\top (S^\top S)^{-1} q`.

    Samples sit on grid nodes, so nearest and trilinear reads coincide.

    Parameters
    ----------
    dictionary : array_like, (M, grid.size, 3)
        The training materials (never the material to be recovered).
    grid, n_samples, rng, valid
        As in :func:`univariate`.
    weights : array_like, (grid.size,), optional
        Per-bin weights of the space the recovery works in (e.g. cos theta_i cos theta_o).
    n_candidates, n_basis, shortlist : int
        Candidate pool size, number of principal components (default K), exact-evaluation
        shortlist per step.
    gram : array_like, (M, M), optional
        Precomputed :math:`\sum_c D_c^\top W^2 D_c` over the valid bins and ``atoms`` (saves a
        pass over the table when many folds share one library).
    atoms : array_like of int, optional
        Materials of ``dictionary`` that form the training set (default: all); lets
        leave-one-out folds share one table without copying it.
    interp : str
        Kept for interface symmetry; nodes read identically either way.

    Examples
    --------
    >>> g = Grid(16, 4, 4)
    >>> D = np.random.default_rng(0).uniform(0, 1, (6, g.size, 3))
    >>> S = optimal(D, g, 5, rng=0)
    >>> S.n_samples, len(set(S.index.ravel().tolist()))
    (5, 5)
    """
    grid, rng = _check_grid(grid), _rng(rng)
    D = np.asarray(dictionary)
    if D.ndim != 3 or D.shape[1] != grid.size:
        raise UvbrdfError(f"optimal: dictionary has shape {D.shape}, expected (M, "
                          f"{grid.size}, 3) on grid {grid.shape}")
    atoms = np.arange(D.shape[0]) if atoms is None else np.asarray(atoms, dtype=np.int64)
    if valid is None:
        valid = grid.above_horizon() & valid_bins(D[atoms])
    valid = np.asarray(valid, bool)
    w = None if weights is None else np.asarray(weights, dtype=np.float64)
    rows = np.flatnonzero(valid)
    if rows.size == 0:
        raise UvbrdfError("optimal: no valid bins")
    K = int(n_samples)
    kb = min(K if n_basis is None else int(n_basis), atoms.size)
    G = (_weighted_gram(D, rows, w, atoms) if gram is None
         else np.asarray(gram, dtype=np.float64))
    if G.shape != (atoms.size, atoms.size):
        raise UvbrdfError(f"optimal: gram has shape {G.shape}, expected {(atoms.size,) * 2}")
    cand = rows if rows.size <= n_candidates else np.sort(
        rng.choice(rows, size=n_candidates, replace=False))
    X = np.maximum(D[np.ix_(atoms, cand)], 0.0).astype(np.float64)   # (M, Nc, 3)
    if w is not None:
        X = X * w[cand][None, :, None]
    chosen = _greedy_condition(X, G, K, kb, shortlist)
    idx = cand[chosen]
    i_h, rem = np.divmod(idx, grid.n_theta_d * grid.n_phi_d)
    i_d, i_p = np.divmod(rem, grid.n_phi_d)
    th = grid.theta_h_nodes()[i_h]
    td = grid.theta_d_nodes()[i_d]
    pd = grid.phi_d_nodes()[i_p]
    return Samples("optimal", grid, idx[:, None].astype(np.int64),
                   np.ones((K, 1), np.float32), th, td, pd)


def optimal_folds(dictionary: ArrayLike, grid: Grid, n_samples: int, *,
                  rng: np.random.Generator | int | None = None,
                  valid: ArrayLike | None = None, weights: ArrayLike | None = None,
                  gram: ArrayLike | None = None, n_candidates: int = 2048,
                  n_basis: int | None = None, shortlist: int = 48,
                  progress: bool = False) -> Samples:
    r"""The :func:`optimal` set of every leave-one-out fold: fold ``m`` is chosen from all
    materials but ``m``; the folds share one random candidate pool (gathered once).

    Parameters
    ----------
    dictionary : array_like, (M, grid.size, 3)
    grid, n_samples, rng, valid, weights, n_candidates, n_basis, shortlist
        As in :func:`optimal`.
    gram : array_like, (M, M), optional
        :math:`\sum_c D_c^\top W^2 D_c` of the whole library (each fold drops a row/column).
    progress : bool

    Returns
    -------
    Samples with batch shape (M,).

    Examples
    --------
    >>> g = Grid(16, 4, 4)
    >>> D = np.random.default_rng(0).uniform(0, 1, (5, g.size, 3))
    >>> S = optimal_folds(D, g, 4, rng=0)
    >>> S.index.shape, bool(np.array_equal(S[2].index, optimal(np.delete(D, 2, 0), g, 4,
    ...                                    rng=0).index))
    ((5, 4, 1), True)
    """
    grid, rng = _check_grid(grid), _rng(rng)
    D = np.asarray(dictionary)
    if D.ndim != 3 or D.shape[1] != grid.size:
        raise UvbrdfError(f"optimal_folds: dictionary has shape {D.shape}, expected (M, "
                          f"{grid.size}, 3) on grid {grid.shape}")
    M = D.shape[0]
    valid = (grid.above_horizon() & valid_bins(D)) if valid is None else np.asarray(valid, bool)
    w = None if weights is None else np.asarray(weights, dtype=np.float64)
    rows = np.flatnonzero(valid)
    if rows.size == 0:
        raise UvbrdfError("optimal_folds: no valid bins")
    K = int(n_samples)
    kb = min(K if n_basis is None else int(n_basis), M - 1)
    G = (_weighted_gram(D, rows, w, np.arange(M)) if gram is None
         else np.asarray(gram, dtype=np.float64))
    cand = rows if rows.size <= n_candidates else np.sort(
        rng.choice(rows, size=n_candidates, replace=False))
    X = np.maximum(D[:, cand, :], 0.0).astype(np.float64)
    if w is not None:
        X = X * w[cand][None, :, None]
    it = range(M)
    if progress:
        from tqdm.auto import tqdm

        it = tqdm(it, desc="optimal sets", leave=False)
    idx = np.empty((M, K), dtype=np.int64)
    for m in it:
        atoms = np.delete(np.arange(M), m)
        idx[m] = cand[_greedy_condition(X[atoms], G[np.ix_(atoms, atoms)], K, kb, shortlist)]
    i_h, rem = np.divmod(idx, grid.n_theta_d * grid.n_phi_d)
    i_d, i_p = np.divmod(rem, grid.n_phi_d)
    return Samples("optimal", grid, idx[..., None], np.ones((M, K, 1), np.float32),
                   grid.theta_h_nodes()[i_h], grid.theta_d_nodes()[i_d],
                   grid.phi_d_nodes()[i_p])


def sample(method: str, grid: Grid, n_samples: int, *, shape: int | tuple[int, ...] = (),
           rng: np.random.Generator | int | None = None, interp: str = "nearest",
           valid: ArrayLike | None = None) -> Samples:
    """Draw with one of the random strategies by name (:data:`RANDOM_METHODS`): 'univariate',
    'bivariate', 'isotropic' (hemisphere pairs), 'univariate-stratified' (one sample per
    stratum of the theta_h axis) or 'isotropic-grid' (uniform over the table's bins).

    Examples
    --------
    >>> sample("bivariate", Grid(8, 4, 4), 3, shape=(2,), rng=0).index.shape
    (2, 3, 1)
    >>> sample("isotropic-grid", Grid(8, 4, 4), 3, rng=0).method
    'isotropic-grid'
    """
    rng = _rng(rng)
    kw = dict(shape=shape, rng=rng, interp=interp, valid=valid)
    if method == "univariate":
        return univariate(grid, n_samples, **kw)  # type: ignore[arg-type]
    if method == "bivariate":
        return bivariate(grid, n_samples, **kw)  # type: ignore[arg-type]
    if method == "isotropic":
        return isotropic(grid, n_samples, **kw)  # type: ignore[arg-type]
    if method in ("univariate-stratified", "isotropic-grid"):
        fn = univariate if method == "univariate-stratified" else isotropic
        S = fn(grid, n_samples, spacing="stratified" if fn is univariate else "grid",
               **kw)  # type: ignore[arg-type]
        return Samples(method, S.grid, S.index, S.weight, S.theta_h, S.theta_d, S.phi_d)
    raise UvbrdfError(f"sample: method must be one of {RANDOM_METHODS} (use optimal() for the "
                      f"dictionary-driven set), got {method!r}")


def add_noise(y: ArrayLike, noise: float, rng: np.random.Generator | int | None = None
              ) -> NDArray[np.float64]:
    r"""Multiplicative Gaussian measurement noise, :math:`y(1 + \sigma\varepsilon)`.

    A relative noise level suits BRDF samples whose values span several decades (a photo's
    shot noise and calibration errors grow with the signal); ``noise`` is :math:`\sigma`.

    Examples
    --------
    >>> add_noise([1.0, 2.0], 0.0).tolist()
    [1.0, 2.0]
    >>> y = add_noise(np.ones(100000), 0.1, rng=0)
    >>> round(float(y.std()), 2)
    0.1
    """
    y = np.asarray(y, dtype=np.float64)
    if noise < 0:
        raise UvbrdfError(f"add_noise: noise must be >= 0, got {noise}")
    if noise == 0:
        return y.copy()
    return y * (1.0 + noise * _rng(rng).standard_normal(y.shape))


def measure(table: ArrayLike, samples: Samples, *, noise: float = 0.0,
            rng: np.random.Generator | int | None = None) -> NDArray[np.float64]:
    r"""Measurements :math:`y = S\rho + \eta` of one tabulated BRDF.

    Parameters
    ----------
    table : array_like, (grid.size, 3)
    samples : Samples
    noise : float
        Relative noise level (see :func:`add_noise`).
    rng : Generator or seed

    Returns
    -------
    ndarray, (..., K, 3)

    Examples
    --------
    >>> g = Grid(4, 2, 2)
    >>> measure(np.full((g.size, 3), 0.5), univariate(g, 2, rng=0))
    array([[0.5, 0.5, 0.5],
           [0.5, 0.5, 0.5]])
    """
    return add_noise(samples.apply(table), noise, rng)


def design_matrix(dictionary: ArrayLike, samples: Samples) -> NDArray[np.float64]:
    r""":math:`S D`: every dictionary atom read by the operator, shape (..., K, M, 3).

    Parameters
    ----------
    dictionary : array_like, (M, grid.size, 3); negative cells read as 0.
    samples : Samples

    Examples
    --------
    >>> g = Grid(4, 2, 2)
    >>> D = np.stack([np.full((g.size, 3), 1.0), np.full((g.size, 3), 2.0)])
    >>> design_matrix(D, univariate(g, 3, shape=(5,), rng=0)).shape
    (5, 3, 2, 3)
    """
    D = np.asarray(dictionary)
    if D.ndim != 3 or D.shape[1] != samples.grid.size:
        raise UvbrdfError(f"design_matrix: dictionary has shape {D.shape}, expected (M, "
                          f"{samples.grid.size}, 3) on grid {samples.grid.shape}")
    out = None
    for p in range(samples.index.shape[-1]):
        v = np.maximum(D[:, samples.index[..., p], :], 0.0).astype(np.float64)  # (M, ..., K, 3)
        v = v * samples.weight[..., p][None, ..., None]
        out = v if out is None else out + v
    assert out is not None
    return np.moveaxis(out, 0, -2)
