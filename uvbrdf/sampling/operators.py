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

The operator type and its reads live in :mod:`uvbrdf.sampling.samples`, the dictionary-driven
``optimal`` sets in :mod:`uvbrdf.sampling.optimal_design`; this module holds the random
strategies. Each name is imported from the module that defines it.

Tables hold negative values in unmeasured cells; samplers never use a cell outside ``valid``
(default: the bins whose node is above the horizon), and reads treat negative cells as 0.

Example, with a user's own dictionary on any grid::

    g = Grid(90, 45, 45)                                   # the grid the table is stated on
    S = univariate(g, 20, shape=(5,), rng=np.random.default_rng(0))   # 5 trials x 20 samples
    A = design_matrix(my_table, S)                         # (5, 20, n_materials, 3) = S D
"""

from __future__ import annotations

import numpy as np
from numpy.typing import ArrayLike, NDArray

from uvbrdf.brdf.coords import dirs_to_half_diff, fold_phi_d
from uvbrdf.brdf.grid import HALF_PI, Grid
from uvbrdf.common.moved import moved_names
from uvbrdf.errors import UvbrdfError
from uvbrdf.sampling.samples import (
    INTERPOLATIONS,
    Samples,
    as_generator,
    at_angles,
    batch_shape,
    check_grid,
)

__all__ = ["METHODS", "RANDOM_METHODS", "univariate", "bivariate", "isotropic", "sample"]

#: names this module used to re-export, each now imported from where it is defined (a
#: DeprecationWarning on first use here; they go in the next release)
__getattr__ = moved_names(__name__, {
    **{n: f"uvbrdf.sampling.optimal_design.{n}" for n in ("optimal", "optimal_folds")},
    **{n: f"uvbrdf.sampling.samples.{n}" for n in (
        "add_noise", "bin_cosines", "design_matrix", "measure", "valid_bins")},
})

#: The sampling strategies of Fig. 3, in display order.
METHODS: tuple[str, ...] = ("univariate", "bivariate", "isotropic", "optimal")
#: Strategies :func:`sample` draws by name: the random ones of :data:`METHODS` and two variants,
#: ``univariate-stratified`` (one sample per stratum of the theta_h axis) and
#: ``isotropic-grid`` (isotropic, uniform over the table's bins).
RANDOM_METHODS: tuple[str, ...] = ("univariate", "bivariate", "isotropic",
                                   "univariate-stratified", "isotropic-grid")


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
    grid, rng, shape = check_grid(grid), as_generator(rng), batch_shape(shape)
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
        bins = np.clip(np.floor(u), 0, nh - 1).astype(int)
        if not ok_all[bins].all():  # move samples off unmeasured bins to the closest measured one
            good = np.flatnonzero(ok_all)
            nearest = np.abs(good[None, :] - bins.reshape(-1, 1)).argmin(axis=1)
            near = good[nearest].reshape(bins.shape)
            u = np.where(ok_all[bins], u, near + 0.5)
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
    grid, rng, shape = check_grid(grid), as_generator(rng), batch_shape(shape)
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
    grid, rng, shape = check_grid(grid), as_generator(rng), batch_shape(shape)
    if interp not in INTERPOLATIONS:
        raise UvbrdfError(f"sampling: interp must be one of {INTERPOLATIONS}, got {interp!r}")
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
    rng = as_generator(rng)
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
