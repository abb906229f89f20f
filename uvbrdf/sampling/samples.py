r"""The linear sampling operator S and its reads: measurements y = S rho + eta (Sec. 3.2, Eq. 3).

A :class:`Samples` maps a tabulated BRDF :math:`\rho` (a table ``(grid.size, 3)`` on a
:class:`~uvbrdf.brdf.grid.Grid`) to measurements :math:`y_i = S_i\rho + \eta_i` (Eq. 3 of Hui et
al. 2017), stored as ``(index, weight)`` pairs into the flat table: one tap per sample for MERL's
nearest-bin (``floor``) rule, eight for trilinear interpolation (:meth:`Grid.trilinear`). This
module holds the operator type, the reads at given angles (:func:`at_angles`), the measured-cell
mask (:func:`valid_bins`), the noisy measurement (:func:`measure`, :func:`add_noise`) and
:math:`S D` for a whole dictionary in one gather (:func:`design_matrix`); the strategies that
draw an operator are in :mod:`uvbrdf.sampling.operators` and :mod:`uvbrdf.sampling.optimal_design`.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np
from numpy.typing import ArrayLike, NDArray

from uvbrdf.brdf.coords import fold_phi_d, half_diff_to_dirs
from uvbrdf.brdf.grid import Grid
from uvbrdf.errors import UvbrdfError

__all__ = [
    "Samples",
    "valid_bins",
    "bin_cosines",
    "at_angles",
    "measure",
    "add_noise",
    "design_matrix",
    "INTERPOLATIONS",
    "check_grid",
    "as_generator",
    "batch_shape",
]

#: an index into the batch axes of a :class:`Samples` (an int, a slice, an integer or boolean
#: array, or a tuple of them), as numpy takes it
BatchIndex = (int | slice | NDArray[np.integer] | NDArray[np.bool_]
              | tuple[int | slice | NDArray[np.integer] | NDArray[np.bool_], ...])

#: how a sample reads the table between grid nodes
INTERPOLATIONS = ("nearest", "trilinear")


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

    def __getitem__(self, key: BatchIndex) -> Samples:
        """Sub-batch, e.g. ``S[3]`` or ``S[:, :2]`` (the K and tap axes are kept)."""
        t = self.theta_h[key]
        if t.ndim == 0 or t.shape[-1] != self.n_samples:
            raise UvbrdfError("Samples: index only the batch axes, not the sample axis")
        return Samples(self.method, self.grid, self.index[key], self.weight[key],
                       t, self.theta_d[key], self.phi_d[key])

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


def check_grid(grid: Grid) -> Grid:
    """``grid`` itself when it is a :class:`~uvbrdf.brdf.grid.Grid`, else one clear error.

    Examples
    --------
    >>> check_grid(Grid(8, 4, 4)).shape
    (8, 4, 4)
    """
    if not isinstance(grid, Grid):
        raise UvbrdfError("sampling: grid must be a uvbrdf.brdf.grid.Grid, "
                          f"got {type(grid).__name__}"
                          " (use uvbrdf.brdf.grid.as_grid)")
    return grid


def as_generator(rng: np.random.Generator | int | None) -> np.random.Generator:
    """A generator as given, or :func:`numpy.random.default_rng` of a seed (None: fresh).

    Examples
    --------
    >>> g = np.random.default_rng(0)
    >>> as_generator(g) is g, type(as_generator(1)).__name__
    (True, 'Generator')
    """
    return rng if isinstance(rng, np.random.Generator) else np.random.default_rng(rng)


def batch_shape(shape: int | tuple[int, ...]) -> tuple[int, ...]:
    """A batch shape as a tuple of ints (an int ``n`` is ``(n,)``).

    Examples
    --------
    >>> batch_shape(3), batch_shape((2, 4))
    ((3,), (2, 4))
    """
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
    wi, wo = half_diff_to_dirs(*check_grid(grid).angles())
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
    grid = check_grid(grid)
    if interp not in INTERPOLATIONS:
        raise UvbrdfError(f"sampling: interp must be one of {INTERPOLATIONS}, got {interp!r}")
    th, td, pd = np.broadcast_arrays(*(np.asarray(a, dtype=np.float64)
                                       for a in (theta_h, theta_d, phi_d)))
    if th.ndim == 0:
        th, td, pd = th[None], td[None], pd[None]
    pd = fold_phi_d(pd)
    if interp == "nearest":
        idx = grid.nearest_index(th, td, pd)[..., None]
        w: NDArray[np.floating] = np.ones(idx.shape, np.float32)
    else:
        idx, w = grid.trilinear(th, td, pd)
        w = w.astype(np.float32)
    return Samples(method, grid, idx.astype(np.int64), w, th.copy(), td.copy(), pd.copy())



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
    return y * (1.0 + noise * as_generator(rng).standard_normal(y.shape))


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
    >>> from uvbrdf.sampling.operators import univariate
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
    >>> from uvbrdf.sampling.operators import univariate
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
