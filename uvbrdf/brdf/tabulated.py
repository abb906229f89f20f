r"""Tabulated isotropic BRDFs: RGB values on a (theta_h, theta_d, phi_d)
:class:`~uvbrdf.brdf.grid.Grid`.

A :class:`TabulatedBRDF` is the common currency of the BRDF core (DESIGN.md): MERL files
(:mod:`uvbrdf.brdf.merl`), analytic models and Neural-BRDF networks tabulated with
:meth:`TabulatedBRDF.from_function`, and reduced-resolution copies made with
:meth:`TabulatedBRDF.resample` all share it.

Conventions (see :mod:`uvbrdf.brdf.grid`):

* ``values[k]`` belongs to grid node ``k`` (storage order ``phi_d`` fastest), and node ``i`` sits
  at the **lower edge** of MERL's bin ``i``: :math:`\theta_h^{(i)} = (i/n_h)^2\,\pi/2`,
  :math:`\theta_d^{(j)} = j/n_d\,\pi/2`, :math:`\phi_d^{(k)} = k/n_\phi\,\pi`.
* Values are BRDFs in 1/sr on MERL's scale (MERL's colour scales already applied).
* **Negative values mark unmeasured cells** (MERL's convention); a cell counts as measured only
  when all three channels are >= 0 (:attr:`TabulatedBRDF.measured`).
* Lookups: ``"nearest"`` is MERL's reader rule (the cell whose lower edge is below the angle,
  :meth:`Grid.nearest_index`); ``"trilinear"`` interpolates between nodes linearly in
  (:math:`\sqrt{\theta_h}`, :math:`\theta_d`, :math:`\phi_d`) (:meth:`Grid.trilinear`).
"""

from __future__ import annotations

from collections.abc import Callable
from dataclasses import dataclass

import numpy as np
from numpy.typing import ArrayLike, NDArray

from uvbrdf.brdf.coords import dirs_to_half_diff
from uvbrdf.brdf.grid import Grid, as_grid
from uvbrdf.common.progress import progress_bar
from uvbrdf.errors import UvbrdfError

__all__ = ["TabulatedBRDF", "INTERPOLATIONS", "RESAMPLE_METHODS"]

INTERPOLATIONS = ("nearest", "trilinear")
RESAMPLE_METHODS = ("trilinear", "nearest", "box")

#: Points per chunk in lookups (bounds the (chunk, 8, 3) temporaries of trilinear to ~50 MB).
_CHUNK = 1 << 18


def _check_interpolation(interpolation: str) -> str:
    if interpolation not in INTERPOLATIONS:
        raise UvbrdfError(
            f"interpolation must be one of {INTERPOLATIONS}, got {interpolation!r}"
        )
    return interpolation


@dataclass(eq=False)
class TabulatedBRDF:
    """An isotropic RGB BRDF tabulated on a :class:`~uvbrdf.brdf.grid.Grid`.

    Parameters
    ----------
    grid : Grid
        The tabulation grid (nodes at MERL bin lower edges).
    values : ndarray, shape (grid.size, 3), float32 or float64
        BRDF values in 1/sr, in the grid's storage order; negative = unmeasured.
        Integer input is converted to float64; float32 stays float32.
    name : str
        Material name (free text).

    Examples
    --------
    >>> g = Grid(8, 4, 4)
    >>> b = TabulatedBRDF(g, np.full((g.size, 3), 0.25), "grey")
    >>> b.eval([0.0, 0.6, 0.8], [0.0, -0.6, 0.8])
    array([0.25, 0.25, 0.25])
    >>> b.eval([0.0, 0.6, 0.8], [0.0, 0.6, -0.8])     # view below the horizon
    array([0., 0., 0.])
    """

    grid: Grid
    values: NDArray[np.floating]
    name: str = ""

    def __post_init__(self) -> None:
        if not isinstance(self.grid, Grid):
            self.grid = as_grid(self.grid)
        v = np.asarray(self.values)
        if not np.issubdtype(v.dtype, np.floating):
            v = v.astype(np.float64)
        if v.shape != (self.grid.size, 3):
            raise UvbrdfError(
                f"TabulatedBRDF {self.name!r}: values must have shape ({self.grid.size}, 3) for "
                f"grid {self.grid.shape}, got {v.shape}"
            )
        self.values = v

    # -- basic properties ---------------------------------------------------------------------
    @property
    def measured(self) -> NDArray[np.bool_]:
        """(grid.size,) mask of measured cells: all three channels >= 0 (NaN counts as not)."""
        return np.all(self.values >= 0, axis=-1)

    @property
    def dtype(self) -> np.dtype:
        return self.values.dtype

    def astype(self, dtype: type | np.dtype) -> TabulatedBRDF:
        """A copy with values of another float dtype (e.g. float32 for libraries).

        Examples
        --------
        >>> b = TabulatedBRDF(Grid(2, 2, 2), np.ones((8, 3)))
        >>> b.astype(np.float32).values.dtype
        dtype('float32')
        """
        return TabulatedBRDF(self.grid, self.values.astype(dtype), self.name)

    def grid_values(self) -> NDArray[np.floating]:
        """Values as a (n_theta_h, n_theta_d, n_phi_d, 3) view.

        Examples
        --------
        >>> TabulatedBRDF(Grid(3, 2, 4), np.zeros((24, 3))).grid_values().shape
        (3, 2, 4, 3)
        """
        return self.values.reshape(*self.grid.shape, 3)

    # -- evaluation ---------------------------------------------------------------------------
    def _lookup(
        self, theta_h: NDArray, theta_d: NDArray, phi_d: NDArray, interpolation: str
    ) -> tuple[NDArray[np.floating], NDArray[np.bool_]]:
        """Flat lookup (n,) angles -> (n, 3) values and (n,) 'has data' mask, chunked."""
        n = theta_h.shape[0]
        out = np.zeros((n, 3), dtype=self.values.dtype)
        ok = np.zeros(n, dtype=bool)
        for s in range(0, n, _CHUNK):
            sl = slice(s, min(n, s + _CHUNK))
            if interpolation == "nearest":
                idx = self.grid.nearest_index(theta_h[sl], theta_d[sl], phi_d[sl])
                v = self.values[idx]
                m = np.all(v >= 0, axis=-1)
                out[sl] = np.where(m[:, None], v, 0)
                ok[sl] = m
            else:
                idx, w = self.grid.trilinear(theta_h[sl], theta_d[sl], phi_d[sl])
                v = self.values[idx]
                m = np.all(v >= 0, axis=-1)
                w = w * m
                wsum = w.sum(axis=-1)
                good = wsum > 0
                acc = np.einsum("nk,nkc->nc", w, np.where(m[..., None], v, 0))
                out[sl] = np.divide(acc, wsum[:, None], out=np.zeros_like(acc),
                                    where=good[:, None])
                ok[sl] = good
        return out, ok

    def eval_angles(
        self,
        theta_h: ArrayLike,
        theta_d: ArrayLike,
        phi_d: ArrayLike,
        interpolation: str = "nearest",
    ) -> NDArray[np.floating]:
        r"""Evaluate at half/difference angles (radians), any broadcastable shapes.

        ``"nearest"`` returns the value of the cell containing the angle (MERL's floor rule,
        :math:`\phi_d` folded into :math:`[0,\pi)`), 0 for an unmeasured cell. ``"trilinear"``
        interpolates between the 8 surrounding nodes; unmeasured neighbours are dropped and the
        remaining weights renormalised to sum to 1 (0 when no neighbour is measured).
        No horizon test is made here (see :meth:`eval`).

        Returns
        -------
        ndarray, shape (..., 3), the dtype of ``values``.

        Examples
        --------
        >>> g = Grid(4, 2, 2)
        >>> v = np.zeros((g.size, 3)); v[g.flat_index(1, 0, 0)] = 1.0   # node at (1/4)^2 pi/2
        >>> b = TabulatedBRDF(g, v)
        >>> th = (1.5 / 4) ** 2 * np.pi / 2                              # half-way to node 2
        >>> b.eval_angles(th, 0.0, 0.0)[0], b.eval_angles(th, 0.0, 0.0, "trilinear")[0]
        (np.float64(1.0), np.float64(0.5))
        """
        _check_interpolation(interpolation)
        th, td, pd = np.broadcast_arrays(
            *(np.asarray(a, dtype=np.float64) for a in (theta_h, theta_d, phi_d))
        )
        shape = th.shape
        out, _ = self._lookup(th.ravel(), td.ravel(), pd.ravel(), interpolation)
        return out.reshape(*shape, 3)

    def eval(
        self, wi: ArrayLike, wo: ArrayLike, interpolation: str = "nearest"
    ) -> NDArray[np.floating]:
        r"""Evaluate :math:`\rho(\omega_i, \omega_o)` for unit light/view vectors.

        Directions are in the local shading frame (z = normal), shape (..., 3), broadcast
        together; they are converted with :func:`uvbrdf.brdf.coords.dirs_to_half_diff` (Rusinkiewicz
        1998) and looked up with :meth:`eval_angles`. Pairs with either direction at or below
        the horizon (z <= 0) give 0.

        Returns
        -------
        ndarray, shape (..., 3)
            RGB BRDF on MERL's scale (1/sr).

        Examples
        --------
        >>> b = TabulatedBRDF.from_function(lambda th, td, pd: np.cos(th)[..., None] * [1, 1, 1],
        ...                                 Grid(16, 8, 8))
        >>> w = np.array([0.0, 0.0, 1.0])
        >>> b.eval(w, w)                      # theta_h = 0: node 0, cos 0 = 1
        array([1., 1., 1.])
        """
        wi = np.asarray(wi, dtype=np.float64)
        wo = np.asarray(wo, dtype=np.float64)
        wi, wo = np.broadcast_arrays(wi, wo)
        theta_h, _, theta_d, phi_d = dirs_to_half_diff(wi, wo)
        out = self.eval_angles(theta_h, theta_d, phi_d, interpolation)
        above = (wi[..., 2] > 0) & (wo[..., 2] > 0)
        out[~above] = 0
        return out

    def univariate(
        self, theta_h: ArrayLike | None = None, interpolation: str = "trilinear"
    ) -> NDArray[np.floating]:
        r"""The univariate slice :math:`\rho(\theta_h, 0, 0)` (Hui et al. 2017, Sec. 3).

        With ``theta_h=None``: the node values ``(i, 0, 0)``, shape (n_theta_h, 3), as stored
        (negative if unmeasured). Otherwise the slice at the given angles, shape
        (..., 3), interpolated along the slice (``"trilinear"`` is linear in
        :math:`\sqrt{\theta_h}` between slice nodes) or ``"nearest"``.

        Examples
        --------
        >>> g = Grid(4, 2, 2)
        >>> v = np.zeros((g.size, 3)); v[g.univariate_indices()] = [[4.0], [3.0], [2.0], [1.0]]
        >>> b = TabulatedBRDF(g, v)
        >>> b.univariate()[:, 0]
        array([4., 3., 2., 1.])
        >>> float(b.univariate((0.5 / 4) ** 2 * np.pi / 2)[0])    # half-way between nodes 0, 1
        3.5
        """
        if theta_h is None:
            return self.values[self.grid.univariate_indices()].copy()
        th = np.asarray(theta_h, dtype=np.float64)
        return self.eval_angles(th, np.zeros_like(th), np.zeros_like(th), interpolation)

    # -- construction and conversion ---------------------------------------------------------
    @classmethod
    def from_function(
        cls,
        f: Callable[[NDArray, NDArray, NDArray], ArrayLike],
        grid: Grid | str | tuple[int, int, int],
        name: str = "",
        dtype: type | np.dtype = np.float64,
        chunk: int = 1 << 17,
        progress: bool = False,
    ) -> TabulatedBRDF:
        r"""Tabulate a callable ``f(theta_h, theta_d, phi_d) -> (..., 3)`` at the grid nodes.

        Nodes whose light or view direction is below the horizon
        (:meth:`Grid.above_horizon`) are not evaluated and are set to -1 (unmeasured), as in
        MERL files. Evaluation streams in chunks of ``chunk`` nodes, so a MERL-resolution table
        (1.458 M nodes) needs only the table plus a few tens of MB of temporaries (plus
        ~250 MB once for the horizon mask).

        Parameters
        ----------
        f : callable
            Vectorised over 1-D arrays of angles (radians); returns (n, 3) or (n,) (grey).
        grid : Grid, name or 3-tuple (see :func:`uvbrdf.brdf.grid.as_grid`)
        name : str
        dtype : float dtype of the table (float32 for libraries).
        chunk : int, nodes per call of ``f``.
        progress : bool, show a progress bar.

        Examples
        --------
        >>> b = TabulatedBRDF.from_function(lambda th, td, pd: np.ones_like(th), (4, 4, 4))
        >>> b.values.shape, bool((b.values[b.measured] == 1).all()), int((~b.measured).sum()) > 0
        ((64, 3), True, True)
        """
        grid = as_grid(grid)
        dtype = np.dtype(dtype)
        values = np.full((grid.size, 3), -1.0, dtype=dtype)
        above = np.flatnonzero(grid.above_horizon())
        th_n, td_n, pd_n = grid.theta_h_nodes(), grid.theta_d_nodes(), grid.phi_d_nodes()
        per_h = grid.n_theta_d * grid.n_phi_d
        bar = progress_bar(total=above.size, desc=f"tabulate {name}".strip(), show=progress,
                           unit="node")
        for s in range(0, above.size, chunk):
            k = above[s:s + chunk]
            ih, rem = np.divmod(k, per_h)
            jd, kp = np.divmod(rem, grid.n_phi_d)
            r = np.asarray(f(th_n[ih], td_n[jd], pd_n[kp]))
            if r.shape == k.shape:
                r = np.repeat(r[:, None], 3, axis=1)
            if r.shape != (k.size, 3):
                raise UvbrdfError(
                    f"from_function({name or getattr(f, '__name__', 'f')}): f must return "
                    f"({k.size}, 3) or ({k.size},) for {k.size} angles, got {r.shape}"
                )
            values[k] = r
            if bar is not None:
                bar.update(k.size)
        if bar is not None:
            bar.close()
        return cls(grid, values, name)

    def resample(
        self, grid: Grid | str | tuple[int, int, int], method: str = "trilinear"
    ) -> TabulatedBRDF:
        r"""Convert to another grid.

        Notes
        -----
        ``"trilinear"`` / ``"nearest"``
            Evaluate this table at the target nodes with :meth:`eval_angles`; target nodes with
            no measured source data become -1.
        ``"box"``
            Each target cell gets the mean of the measured source cells falling in it (a source
            cell is assigned by its centre in the warped coordinates
            :math:`(\sqrt{\theta_h}, \theta_d, \phi_d)`, i.e. source bin ``i`` -> target bin
            ``floor((i + 0.5) n_target / n_source)``). When the resolutions divide evenly (e.g.
            90x90x180 -> 90x45x45) the source bins nest exactly in the target bins. This is the
            right reduction for measured data (it averages out noise); the value represents the
            target bin, as MERL's values represent theirs. Target cells without measured source
            cells become -1. The target must not be finer than the source along any axis.

        Examples
        --------
        >>> fine = TabulatedBRDF(Grid(4, 4, 4), np.arange(64.0)[:, None].repeat(3, 1))
        >>> coarse = fine.resample(Grid(2, 2, 2), "box")
        >>> coarse.values[0]        # mean of source cells (0..1, 0..1, 0..1)
        array([10.5, 10.5, 10.5])
        >>> fine.resample(Grid(4, 4, 4), "nearest").values[5, 0]   # same grid: identity
        np.float64(5.0)
        """
        grid = as_grid(grid)
        if method not in RESAMPLE_METHODS:
            raise UvbrdfError(f"resample: method must be one of {RESAMPLE_METHODS}, got {method!r}")
        if method == "box":
            return self._box(grid)
        if grid == self.grid and method == "nearest":
            return TabulatedBRDF(grid, self.values.copy(), self.name)
        th, td, pd = grid.angles()
        out, ok = self._lookup(th, td, pd, method)
        out[~ok] = -1
        return TabulatedBRDF(grid, out, self.name)

    def _box(self, grid: Grid) -> TabulatedBRDF:
        src = self.grid
        for a, b, axis in zip(src.shape, grid.shape, ("n_theta_h", "n_theta_d", "n_phi_d"),
                              strict=True):
            if b > a:
                raise UvbrdfError(
                    f"resample(method='box'): target {axis}={b} is finer than the source's {a}; "
                    "use method='trilinear' to refine a grid"
                )

        def bins(n_src: int, n_tgt: int) -> NDArray[np.int64]:
            return ((2 * np.arange(n_src) + 1) * n_tgt) // (2 * n_src)

        ih = bins(src.n_theta_h, grid.n_theta_h)[:, None, None]
        jd = bins(src.n_theta_d, grid.n_theta_d)[None, :, None]
        kp = bins(src.n_phi_d, grid.n_phi_d)[None, None, :]
        target = np.asarray(grid.flat_index(ih, jd, kp)).ravel()
        meas = self.measured
        t = target[meas]
        count = np.bincount(t, minlength=grid.size)
        out = np.full((grid.size, 3), -1.0, dtype=self.values.dtype)
        has = count > 0
        for c in range(3):
            s = np.bincount(t, weights=self.values[meas, c], minlength=grid.size)
            out[has, c] = s[has] / count[has]
        return TabulatedBRDF(grid, out, self.name)
