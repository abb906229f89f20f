r"""The angular grid of a tabulated isotropic BRDF (MERL layout and its reductions).

A :class:`Grid` has ``n_theta_h x n_theta_d x n_phi_d`` nodes, stored flat with
:math:`\phi_d` fastest and :math:`\theta_h` slowest, exactly as the MERL ``.binary`` files
(Matusik et al. 2003, "A data-driven reflectance model", ACM TOG 22(3)):

.. math::
    \theta_h^{(i)} = \left(\frac{i}{n_h}\right)^2 \frac{\pi}{2},\qquad
    \theta_d^{(j)} = \frac{j}{n_d}\,\frac{\pi}{2},\qquad
    \phi_d^{(k)} = \frac{k}{n_\phi}\,\pi ,

i.e. node ``i`` sits at the *lower edge* of MERL's bin ``i`` (MERL's reader maps an angle to a bin
with ``floor``).  The square-root warp of :math:`\theta_h` packs nodes densely near the specular
peak; node (0, 0, 0) is exactly the collocated mirror direction.  The univariate slice of the
paper (Sec. 3, :math:`\theta_d = \phi_d = 0`) is the nodes ``(i, 0, 0)``.

Tables on a grid hold **negative values in unmeasured cells** (the MERL convention).
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np
from numpy.typing import ArrayLike, NDArray

from uvbrdf.errors import UvbrdfError

__all__ = ["Grid", "MERL_GRID", "RESOLUTIONS", "as_grid"]

HALF_PI = np.pi / 2


@dataclass(frozen=True)
class Grid:
    """An (n_theta_h, n_theta_d, n_phi_d) tabulation grid with MERL's warps.

    Examples
    --------
    >>> g = Grid(90, 45, 45)
    >>> g.shape, g.size
    ((90, 45, 45), 182250)
    >>> int(g.nearest_index(0.0, 0.0, 0.0))
    0
    """

    n_theta_h: int = 90
    n_theta_d: int = 90
    n_phi_d: int = 180

    def __post_init__(self) -> None:
        for name in ("n_theta_h", "n_theta_d", "n_phi_d"):
            v = getattr(self, name)
            if int(v) != v or v < 1:
                raise UvbrdfError(f"Grid: {name} must be a positive integer, got {v!r}")

    @property
    def shape(self) -> tuple[int, int, int]:
        return (self.n_theta_h, self.n_theta_d, self.n_phi_d)

    @property
    def size(self) -> int:
        return self.n_theta_h * self.n_theta_d * self.n_phi_d

    # -- node angles ------------------------------------------------------------------------
    def theta_h_nodes(self) -> NDArray[np.float64]:
        """theta_h of the nodes, (i / n)^2 * pi/2."""
        return (np.arange(self.n_theta_h) / self.n_theta_h) ** 2 * HALF_PI

    def theta_d_nodes(self) -> NDArray[np.float64]:
        """theta_d of the nodes, j / n * pi/2."""
        return np.arange(self.n_theta_d) / self.n_theta_d * HALF_PI

    def phi_d_nodes(self) -> NDArray[np.float64]:
        """phi_d of the nodes, k / n * pi."""
        return np.arange(self.n_phi_d) / self.n_phi_d * np.pi

    def angles(self) -> tuple[NDArray[np.float64], NDArray[np.float64], NDArray[np.float64]]:
        """(theta_h, theta_d, phi_d) of every node, flat arrays in storage order."""
        th, td, pd = np.meshgrid(
            self.theta_h_nodes(), self.theta_d_nodes(), self.phi_d_nodes(), indexing="ij"
        )
        return th.ravel(), td.ravel(), pd.ravel()

    def flat_index(self, i_h: ArrayLike, i_d: ArrayLike, i_p: ArrayLike) -> NDArray[np.int64]:
        """Flat storage index ``i_p + n_p * (i_d + n_d * i_h)``."""
        i_h, i_d, i_p = (np.asarray(a, dtype=np.int64) for a in (i_h, i_d, i_p))
        return i_p + self.n_phi_d * (i_d + self.n_theta_d * i_h)

    def univariate_indices(self) -> NDArray[np.int64]:
        """Flat indices of the univariate slice (theta_h nodes at theta_d = phi_d = 0)."""
        return self.flat_index(np.arange(self.n_theta_h), 0, 0)

    # -- continuous coordinates -------------------------------------------------------------
    def _continuous(
        self, theta_h: ArrayLike, theta_d: ArrayLike, phi_d: ArrayLike
    ) -> tuple[NDArray[np.float64], NDArray[np.float64], NDArray[np.float64]]:
        th = np.clip(np.asarray(theta_h, dtype=np.float64), 0.0, HALF_PI)
        u = np.sqrt(th / HALF_PI) * self.n_theta_h
        v = np.asarray(theta_d, dtype=np.float64) / HALF_PI * self.n_theta_d
        w = np.mod(np.asarray(phi_d, dtype=np.float64), np.pi) / np.pi * self.n_phi_d
        ub, vb, wb = np.broadcast_arrays(u, v, w)
        return ub, vb, wb

    def nearest_index(
        self, theta_h: ArrayLike, theta_d: ArrayLike, phi_d: ArrayLike
    ) -> NDArray[np.int64]:
        """Flat index of the cell containing each angle, with MERL's reader's ``floor`` rule.

        ``phi_d`` is folded into [0, pi) first (negative values gain pi; phi_d = pi wraps to
        bin 0, which reciprocity makes equivalent, where MERL's reader clamps it to bin
        ``n_phi_d - 1``).  Every node's own angles map back to the node.

        Examples
        --------
        >>> g = Grid(90, 45, 45)
        >>> bool(np.array_equal(g.nearest_index(*g.angles()), np.arange(g.size)))
        True
        """
        u, v, w = self._continuous(theta_h, theta_d, phi_d)
        # A tiny nudge so that the nodes' own angles (lower bin edges, computed in floating
        # point) land in their own bin rather than the one below.
        eps = 1e-9
        i_h = np.clip(np.floor(u + eps), 0, self.n_theta_h - 1)
        i_d = np.clip(np.floor(v + eps), 0, self.n_theta_d - 1)
        i_p = np.clip(np.floor(w + eps), 0, self.n_phi_d - 1)
        return self.flat_index(i_h, i_d, i_p)

    def trilinear(
        self, theta_h: ArrayLike, theta_d: ArrayLike, phi_d: ArrayLike
    ) -> tuple[NDArray[np.int64], NDArray[np.float64]]:
        """Indices and weights, each (..., 8), of trilinear interpolation between nodes.

        Interpolation is linear in the warped coordinates (sqrt theta_h, theta_d, phi_d);
        theta_h and theta_d clamp at the last node, phi_d wraps around (phi_d = pi is node 0,
        by reciprocity).
        """
        u, v, w = self._continuous(theta_h, theta_d, phi_d)
        u = np.clip(u, 0, self.n_theta_h - 1)
        v = np.clip(v, 0, self.n_theta_d - 1)
        parts = []
        for x, n, wrap in ((u, self.n_theta_h, False), (v, self.n_theta_d, False),
                           (w, self.n_phi_d, True)):
            i0 = np.floor(x).astype(np.int64)
            f = x - i0
            if wrap:
                i0 = np.mod(i0, n)
                i1 = np.mod(i0 + 1, n)
            else:
                i0 = np.minimum(i0, n - 1)
                i1 = np.minimum(i0 + 1, n - 1)
            parts.append((i0, i1, f))
        idx, wts = [], []
        for a in (0, 1):
            for b in (0, 1):
                for c in (0, 1):
                    ih = parts[0][a]
                    idd = parts[1][b]
                    ip = parts[2][c]
                    wgt = ((parts[0][2] if a else 1 - parts[0][2])
                           * (parts[1][2] if b else 1 - parts[1][2])
                           * (parts[2][2] if c else 1 - parts[2][2]))
                    idx.append(self.flat_index(ih, idd, ip))
                    wts.append(wgt)
        return np.stack(idx, axis=-1), np.stack(wts, axis=-1)

    def above_horizon(self) -> NDArray[np.bool_]:
        """Mask (size,) of nodes whose light and view directions are both above the surface."""
        from uvbrdf.brdf.coords import half_diff_to_dirs

        wi, wo = half_diff_to_dirs(*self.angles())
        return (wi[..., 2] > 0) & (wo[..., 2] > 0)


MERL_GRID = Grid(90, 90, 180)

#: Named resolutions accepted wherever a grid is asked for.
RESOLUTIONS: dict[str, Grid] = {
    "merl": MERL_GRID,
    "half": Grid(90, 45, 90),
    "medium": Grid(90, 45, 45),
    "coarse": Grid(45, 30, 30),
}


def as_grid(resolution: Grid | str | tuple[int, ...]) -> Grid:
    """Coerce a :class:`Grid`, a name in :data:`RESOLUTIONS` or a 3-tuple to a Grid.

    Examples
    --------
    >>> as_grid("medium").shape
    (90, 45, 45)
    >>> as_grid((10, 5, 5)).size
    250
    >>> as_grid("10,5,5").shape
    (10, 5, 5)
    """
    if isinstance(resolution, Grid):
        return resolution
    if isinstance(resolution, str) and "," in resolution:  # "NH,ND,NP" from a command line
        try:
            resolution = tuple(int(x) for x in resolution.split(","))
        except ValueError:
            raise UvbrdfError(
                f"resolution {resolution!r}: expected NH,ND,NP integers (e.g. 90,45,45)"
            ) from None
    if isinstance(resolution, str):
        try:
            return RESOLUTIONS[resolution]
        except KeyError:
            raise UvbrdfError(
                f"unknown resolution {resolution!r}; use one of {sorted(RESOLUTIONS)} "
                "or a tuple (n_theta_h, n_theta_d, n_phi_d)"
            ) from None
    try:
        n_h, n_d, n_p = (int(x) for x in resolution)
    except (TypeError, ValueError):
        raise UvbrdfError(
            f"resolution must be a Grid, a name or (n_theta_h, n_theta_d, n_phi_d); got "
            f"{resolution!r}"
        ) from None
    return Grid(n_h, n_d, n_p)
