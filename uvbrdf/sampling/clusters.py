r"""Clusters of a material library: the held-out groups of a leave-one-cluster-out evaluation.

A leave-one-out over one database (Hui et al. 2017, Sec. 3.2, Fig. 3) recovers each material
from a dictionary that still holds its near twins (the same paint in another colour, the same
phenolic with another pigment), which share its grazing behaviour. A material *from elsewhere*
has no such twin. Holding out the whole family of a material (leave-one-cluster-out) is the
in-library stand-in for "a material the dictionary never saw": the recovery has to extrapolate
from other families.

Two ways to name the families:

* :func:`merl_family` -- by name, for the 100 MERL materials (Matusik et al. 2003): metals,
  metallic paints, phenolics and acrylics, plastics, fabrics, woods, paints, rubbers, and the
  stones, ceramics and foams that fit none of them (:data:`MERL_FAMILIES`);
* :func:`table_clusters` -- for a library without such names: k-means (Lloyd 1982, with the
  k-means++ seeding of Arthur & Vassilvitskii 2007) on the log-space reflected radiance
  :math:`\ln(1+\rho\cos\theta_i\cos\theta_o)` of every material, so materials that look alike
  under the same light fall in one cluster.

:func:`library_clusters` picks the first when every name is a MERL name, else the second.
"""

from __future__ import annotations

import re

import numpy as np
from numpy.typing import ArrayLike, NDArray

from uvbrdf.brdf.grid import Grid
from uvbrdf.errors import UvbrdfError
from uvbrdf.sampling.samples import bin_cosines, valid_bins

__all__ = ["MERL_FAMILIES", "merl_family", "table_clusters", "library_clusters"]

#: The families of the MERL database, in reporting order, each with the name patterns that
#: place a material in it (first match wins, so metallic paints are tested before paints).
MERL_FAMILIES: tuple[tuple[str, str], ...] = (
    ("metallic-paints", r"metallic-paint|color-changing-paint|pearl-paint|gold-paint|"
                        r"silver-paint|two-layer-"),
    ("metals", r"bronze|aluminium|steel|brass|chrome|nickel|ss440|tungsten|hematite"),
    ("phenolics+acrylics", r"phenolic|acrylic"),
    ("plastics", r"plastic|delrin|nylon|pvc|teflon|polyethylene"),
    ("fabrics", r"fabric|felt"),
    ("woods", r"-\d{3}$"),
    ("paints", r"paint"),
    ("rubbers", r"rubber|latex"),
    ("stones+ceramics", r"oxide|aventurnine|obsidian|jasper|foam|nitrade|bball|marble"),
)


def merl_family(name: str) -> str | None:
    """The MERL family of a material name (:data:`MERL_FAMILIES`), or None if it has none.

    Examples
    --------
    >>> [merl_family(n) for n in ("gold-metallic-paint", "chrome-steel", "cherry-235",
    ...                           "white-paint", "blue-rubber", "my-sample")]
    ['metallic-paints', 'metals', 'woods', 'paints', 'rubbers', None]
    """
    for family, pattern in MERL_FAMILIES:
        if re.search(pattern, str(name)):
            return family
    return None


def table_clusters(table: ArrayLike, grid: Grid, n_clusters: int = 8, *, seed: int = 0,
                   max_bins: int = 4096, iterations: int = 50, restarts: int = 10
                   ) -> NDArray[np.int64]:
    r"""k-means clusters of a library's materials by their log-space reflected radiance.

    Each material is the vector :math:`\ln(1+\rho\cos\theta_i\cos\theta_o)` (RGB averaged) over
    at most ``max_bins`` evenly spaced bins measured in every material; Lloyd's iterations
    from ``restarts`` k-means++ seedings (Arthur & Vassilvitskii 2007) drawn with ``seed``,
    keeping the run with the smallest within-cluster sum of squares.

    Parameters
    ----------
    table : array_like, (M, grid.size, 3); negative = unmeasured.
    grid : Grid
    n_clusters : int
        At most M.
    seed : int
    max_bins, iterations, restarts : int

    Returns
    -------
    ndarray of int64, (M,)
        Cluster index per material, numbered by first appearance.

    Examples
    --------
    >>> g = Grid(8, 4, 4)
    >>> rng = np.random.default_rng(0)
    >>> T = np.concatenate([rng.uniform(0.0, 0.1, (3, g.size, 3)),
    ...                     rng.uniform(5.0, 6.0, (3, g.size, 3))]).astype(np.float32)
    >>> table_clusters(T, g, 2).tolist()
    [0, 0, 0, 1, 1, 1]
    """
    T = np.asarray(table, dtype=np.float32)
    if T.ndim != 3 or T.shape[1:] != (grid.size, 3):
        raise UvbrdfError(f"table_clusters: table has shape {T.shape}, expected (M, "
                          f"{grid.size}, 3) for grid {grid.shape}")
    M = T.shape[0]
    if not 1 <= n_clusters <= M:
        raise UvbrdfError(f"table_clusters: n_clusters must be in 1..{M}, got {n_clusters}")
    rows = np.flatnonzero(valid_bins(T) & grid.above_horizon())
    if rows.size == 0:
        raise UvbrdfError("table_clusters: no bin is measured in every material")
    rows = rows[np.linspace(0, rows.size - 1, min(max_bins, rows.size)).astype(np.int64)]
    ci, co = bin_cosines(grid)
    X = np.log1p(np.maximum(T[:, rows], 0.0).mean(-1) * (ci * co)[rows]).astype(np.float64)
    rng = np.random.default_rng(seed)
    best, label = np.inf, np.zeros(M, dtype=np.int64)
    for _ in range(restarts):
        lab, inertia = _lloyd(X, n_clusters, rng, iterations)
        if inertia < best - 1e-12:
            best, label = inertia, lab
    _, first = np.unique(label, return_index=True)
    order = np.argsort(np.argsort(first))                # renumber by first appearance
    return order[np.searchsorted(np.unique(label), label)]


def _lloyd(X: NDArray[np.float64], k: int, rng: np.random.Generator, iterations: int
           ) -> tuple[NDArray[np.int64], float]:
    """One k-means run from a k-means++ seeding: labels and the within-cluster sum of squares."""
    M = X.shape[0]
    centres = [X[rng.integers(M)]]
    for _ in range(1, k):
        d2 = np.min([((X - c) ** 2).sum(1) for c in centres], axis=0)
        p = d2 / d2.sum() if d2.sum() > 0 else np.full(M, 1.0 / M)
        centres.append(X[rng.choice(M, p=p)])
    C = np.array(centres)
    label = np.full(M, -1, dtype=np.int64)
    for _ in range(iterations):
        new = np.argmin(((X[:, None] - C[None]) ** 2).sum(-1), axis=1)
        if np.array_equal(new, label):
            break
        label = new
        for j in range(k):
            if np.any(label == j):
                C[j] = X[label == j].mean(0)
    return label, float(((X - C[label]) ** 2).sum())


def library_clusters(names: tuple[str, ...] | list[str], table: ArrayLike, grid: Grid, *,
                     n_clusters: int = 8, seed: int = 0) -> tuple[tuple[str, ...], str]:
    """Cluster label per material: the MERL families when every name has one, else k-means
    clusters of the table (:func:`table_clusters`, labelled ``cluster-<k>``).

    Returns
    -------
    labels : tuple of str, (M,)
    how : str
        ``"merl-families"``, ``"k-means"`` or ``"one-per-material"`` (when k-means finds a
        single cluster: the leave-one-cluster-out is then the leave-one-out).

    Examples
    --------
    >>> g = Grid(8, 4, 4)
    >>> T = np.ones((3, g.size, 3), np.float32)
    >>> library_clusters(["steel", "nickel", "pvc"], T, g)
    (('metals', 'metals', 'plastics'), 'merl-families')
    >>> library_clusters(["a", "b", "c"], T * [[[1.0]], [[1.0]], [[9.0]]], g, n_clusters=2)
    (('cluster-0', 'cluster-0', 'cluster-1'), 'k-means')
    """
    fam = [merl_family(n) for n in names]
    if fam and all(f is not None for f in fam):
        return tuple(str(f) for f in fam), "merl-families"
    k = table_clusters(table, grid, min(n_clusters, len(names)), seed=seed)
    if np.unique(k).size < 2:              # indistinguishable materials: each its own cluster
        return tuple(f"cluster-{i}" for i in range(len(names))), "one-per-material"
    return tuple(f"cluster-{i}" for i in k), "k-means"
