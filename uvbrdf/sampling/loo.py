r"""Leave-one-out evaluation of BRDF recovery over a material library (Sec. 3.2, Fig. 3).

For every material of a library, the dictionary of Eq. (3) is the *other* materials; each
sampled method (:data:`uvbrdf.sampling.operators.METHODS`) takes ``n_samples`` measurements of the
held-out
material, recovers :math:`\hat\rho = D\hat c` and is scored against the whole table, over
``trials`` random draws.  The whole-table baselines of :mod:`uvbrdf.sampling.analytic_fits`
(Cook-Torrance
fit, bivariate model) and the *dictionary floor* -- the best non-negative combination of the
other materials fitted to the whole held-out table, a lower bound for every sampled method --
are scored the same way.

Metrics (relative errors over the bins measured in every material; predicting zero scores 1):

* ``plain`` -- :math:`\lVert\hat\rho-\rho\rVert_2/\lVert\rho\rVert_2`, the "relative BRDF
  error" the paper names.  On MERL-like tables it is dominated by the grazing corner
  (:math:`\theta_d \gtrsim 70^\circ`), where values are huge, few photographs ever look, and
  the reference data is least constrained.
* ``cosine`` -- the same on :math:`\rho\cos\theta_i\cos\theta_o`: errors of reflected radiance
  weighted by projected solid angle, the weighting Ngan et al. (2005) fitted with.  **This is
  the headline** (:data:`HEADLINE`): it measures what a capture or a rendering sees, is not
  dominated by a few unphysical corner bins, and is what lambda is cross-validated on.
* ``log`` -- the same on :math:`\ln(1 + \rho\cos\theta_i\cos\theta_o)`: compresses specular
  peaks so that lobe *shape* errors across the whole domain count (close to ``cosine`` for
  dark materials).

The penalty of Eq. (3) is :math:`\lambda = \alpha\lVert y\rVert\bar a`
(:func:`uvbrdf.sampling.recover.lambda_rule`); ``alpha="cv"`` chooses :math:`\alpha` *without
looking
at the held-out material*: the materials are split into ``cv_groups`` groups, and for the
materials of group :math:`g` the :math:`\alpha` of a grid is used that minimises the median
headline error of an inner leave-one-out over the other groups, whose dictionaries exclude all
of group :math:`g`.  (Caveat: the ``optimal`` sample sets of inner materials were selected from
dictionaries that contain group-g materials -- a second-order leak, into the choice of alpha
only.)

Speed: the folds share everything but one dictionary column, so each method gathers
:math:`S D` for the whole library once per (material, trial) and solves all folds, trials and
channels in one batched call of :func:`uvbrdf.common.nnls.nnls_l1` with the held-out atom
disallowed; the plain and cosine errors come from the library's Gram matrices (no
reconstruction), the log error from one streamed pass over the table.

Any table works (a built-in library, a user's own measured materials, another database)::

    res = leave_one_out(table, grid, names=names)          # table (M, grid.size, 3)
    print(res.markdown())
"""

from __future__ import annotations

import json
import os
import tempfile
import time
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import numpy as np
from numpy.typing import ArrayLike, NDArray

from uvbrdf.brdf.grid import Grid
from uvbrdf.common.metrics import BRDF_METRICS, brdf_error_terms
from uvbrdf.common.nnls import nnls_l1, nnls_l1_gram
from uvbrdf.errors import UvbrdfError
from uvbrdf.sampling.analytic_fits import bivariate_model, fit_cook_torrance
from uvbrdf.sampling.operators import METHODS, RANDOM_METHODS, sample
from uvbrdf.sampling.optimal_design import optimal_folds
from uvbrdf.sampling.recover import FIT_SPACES, fit_weights, lambda_rule
from uvbrdf.sampling.samples import Samples, add_noise, bin_cosines, design_matrix, valid_bins

__all__ = [
    "METRICS",
    "HEADLINE",
    "ALPHA_GRID",
    "BASELINES",
    "LooSetup",
    "LooResult",
    "prepare",
    "relative_errors",
    "gram_errors",
    "coef_errors",
    "dictionary_floor",
    "leave_one_out",
    "budget_sweep",
    "figure_errors",
]

#: Error metrics, in reporting order (:data:`uvbrdf.common.metrics.BRDF_METRICS`).
METRICS: tuple[str, ...] = BRDF_METRICS
#: The metric the chapter leads with and cross-validates lambda on (see the module docstring).
HEADLINE: str = "cosine"
#: Candidate dimensionless penalties alpha for cross-validation.
ALPHA_GRID: tuple[float, ...] = (0.0, 1e-4, 1e-3, 1e-2, 1e-1)
#: Whole-table baselines (and the dictionary floor), in reporting order.
BASELINES: tuple[str, ...] = ("dictionary-floor", "cook-torrance", "bivariate-model")

_TILE = 16384


def _tqdm(it: Any, progress: bool, **kw: Any) -> Any:
    if not progress:
        return it
    try:
        from tqdm.auto import tqdm
    except ImportError:  # pragma: no cover
        return it
    return tqdm(it, **kw)


@dataclass(frozen=True)
class LooSetup:
    """What every fold shares: the table, the evaluation bins, per-metric Gram matrices.

    Attributes
    ----------
    table : ndarray, (M, grid.size, 3)
        The library (negative = unmeasured).
    grid : Grid
    names : tuple of str
    rows : ndarray of int64
        Flat indices of the bins measured in every material: the evaluation set.
    cos_w : ndarray, (len(rows),)
        :math:`\\cos\\theta_i\\cos\\theta_o` at those bins.
    grams : dict
        ``"plain"`` and ``"cosine"``: (3, M, M) Gram matrices :math:`D_c^\\top W^2 D_c`.
    """

    table: NDArray[np.float32]
    grid: Grid
    names: tuple[str, ...]
    rows: NDArray[np.int64]
    cos_w: NDArray[np.float64]
    grams: dict[str, NDArray[np.float64]]

    @property
    def n_materials(self) -> int:
        return int(self.table.shape[0])

    def weights(self, metric: str) -> NDArray[np.float64] | None:
        """Per-row weights of a metric's (linear) norm: None for plain, cos for the others."""
        if metric == "plain":
            return None
        if metric in ("cosine", "log"):
            return self.cos_w
        raise UvbrdfError(f"unknown metric {metric!r}; use one of {METRICS}")

    def bin_weights(self, space: str) -> NDArray[np.float64] | None:
        """Full-grid weights (grid.size,) of a fitting space (None = plain)."""
        if space == "plain":
            return None
        w = np.zeros(self.grid.size)
        w[self.rows] = self.cos_w
        return w


def prepare(table: ArrayLike, grid: Grid, names: list[str] | tuple[str, ...] | None = None, *,
            progress: bool = False) -> LooSetup:
    """Precompute what all leave-one-out folds share (one pass over the table).

    Parameters
    ----------
    table : array_like, (M, grid.size, 3)
        Any tabulated library on ``grid``; negative cells are unmeasured.
    grid : Grid
        The grid the table is stated on.
    names : sequence of str, optional
    progress : bool

    Examples
    --------
    >>> g = Grid(6, 3, 3)
    >>> T = np.random.default_rng(0).uniform(0, 1, (4, g.size, 3)).astype(np.float32)
    >>> s = prepare(T, g)
    >>> s.grams["plain"].shape, s.rows.size == int(g.above_horizon().sum())
    ((3, 4, 4), True)
    """
    if not isinstance(grid, Grid):
        raise UvbrdfError("prepare: grid must be a uvbrdf.brdf.grid.Grid "
                          "(see uvbrdf.brdf.grid.as_grid)")
    T = np.asarray(table)
    if T.ndim != 3 or T.shape[1] != grid.size or T.shape[2] != 3:
        raise UvbrdfError(f"prepare: table has shape {T.shape}, expected (M, {grid.size}, 3) "
                          f"for grid {grid.shape}")
    M = T.shape[0]
    if M < 2:
        raise UvbrdfError("prepare: leave-one-out needs at least 2 materials")
    T = T.astype(np.float32, copy=False)
    names = tuple(names) if names is not None else tuple(f"material-{i}" for i in range(M))
    if len(names) != M:
        raise UvbrdfError(f"prepare: {len(names)} names for {M} materials")
    ok = valid_bins(T) & grid.above_horizon()
    rows = np.flatnonzero(ok)
    if rows.size == 0:
        raise UvbrdfError("prepare: no bin is measured in every material")
    ci, co = bin_cosines(grid)
    cw = (ci * co)[rows]
    grams = {k: np.zeros((3, M, M)) for k in ("plain", "cosine")}
    for s in _tqdm(range(0, rows.size, _TILE), progress, desc="Gram matrices"):
        r = rows[s:s + _TILE]
        for c in range(3):
            X = np.maximum(T[:, r, c], 0.0).astype(np.float64)          # (M, t)
            grams["plain"][c] += X @ X.T
            X *= cw[s:s + _TILE]
            grams["cosine"][c] += X @ X.T
    return LooSetup(T, grid, names, rows, cw, grams)


def relative_errors(setup: LooSetup, estimate: ArrayLike, material: int | ArrayLike,
                    metrics: tuple[str, ...] = METRICS) -> NDArray[np.float64]:
    """Relative errors of full tables against library materials, over ``setup.rows``.

    Parameters
    ----------
    setup : LooSetup
    estimate : array_like, (B, grid.size, 3) or (grid.size, 3)
        Estimated tables (negative cells count as 0).
    material : int or array_like of int, (B,)
        The library index each estimate is compared with.
    metrics : tuple of str

    Returns
    -------
    ndarray, (B, len(metrics)) (or (len(metrics),) for one table)

    Examples
    --------
    >>> g = Grid(6, 3, 3)
    >>> T = np.random.default_rng(0).uniform(0, 1, (3, g.size, 3)).astype(np.float32)
    >>> s = prepare(T, g)
    >>> relative_errors(s, T[1], 1).tolist(), relative_errors(s, 0 * T[1], 1).tolist()
    ([0.0, 0.0, 0.0], [1.0, 1.0, 1.0])
    """
    E = np.asarray(estimate)
    single = E.ndim == 2
    if single:
        E = E[None]
    mat = np.broadcast_to(np.asarray(material, dtype=np.int64), (E.shape[0],))
    num = np.zeros((E.shape[0], len(metrics)))
    den = np.zeros((E.shape[0], len(metrics)))
    for s in range(0, setup.rows.size, _TILE):
        r = setup.rows[s:s + _TILE]
        est = np.maximum(E[:, r, :].astype(np.float64), 0.0)
        tru = np.maximum(setup.table[mat][:, r, :].astype(np.float64), 0.0)
        dn, dd = brdf_error_terms(est, tru, setup.cos_w[s:s + _TILE], metrics)
        num += dn
        den += dd
    out = np.sqrt(num / np.maximum(den, 1e-300))
    return out[0] if single else out


def gram_errors(setup: LooSetup, coef: ArrayLike, material: ArrayLike, metric: str
                ) -> NDArray[np.float64]:
    r"""Relative error of :math:`D c` against material ``material`` from the Gram matrices.

    :math:`\lVert W(Dc - \rho_m)\rVert^2 = c^\top G c - 2 c^\top G_{:,m} + G_{mm}` per channel,
    so no table is reconstructed (``plain`` and ``cosine`` only).

    Parameters
    ----------
    coef : array_like, (..., M, 3)
        Abundances over the whole library (held-out atoms carry 0).
    material : array_like of int, (...)
    metric : {"plain", "cosine"}

    Examples
    --------
    >>> g = Grid(6, 3, 3)
    >>> T = np.random.default_rng(0).uniform(0, 1, (3, g.size, 3)).astype(np.float32)
    >>> s = prepare(T, g)
    >>> c = np.zeros((3, 3)); c[2] = 1.0                 # D c = material 2
    >>> round(float(gram_errors(s, c, 2, "cosine")), 6), float(gram_errors(s, 0 * c, 0, "plain"))
    (0.0, 1.0)
    """
    if metric not in setup.grams:
        raise UvbrdfError(f"gram_errors: metric must be one of {sorted(setup.grams)}")
    G = setup.grams[metric]                                  # (3, M, M)
    c = np.asarray(coef, dtype=np.float64)
    m = np.broadcast_to(np.asarray(material, dtype=np.int64), c.shape[:-2])
    cc = np.moveaxis(c, -1, -2)                              # (..., 3, M)
    Gc = np.einsum("cij,...cj->...ci", G, cc)
    quad = (cc * Gc).sum(axis=(-2, -1))
    cross = np.take_along_axis(Gc, m[..., None, None], axis=-1)[..., 0].sum(-1)
    diag = np.einsum("cii->ci", G)                           # (3, M)
    gmm = diag[:, m].sum(0)
    return np.sqrt(np.maximum(quad - 2 * cross + gmm, 0.0) / np.maximum(gmm, 1e-300))


def coef_errors(setup: LooSetup, coef: ArrayLike, material: ArrayLike,
                metrics: tuple[str, ...] = METRICS) -> NDArray[np.float64]:
    """Errors of :math:`D c` in every metric: Gram matrices where possible, else one streamed
    reconstruction (``log``).

    Parameters
    ----------
    coef : array_like, (B, M, 3)
    material : array_like of int, (B,)

    Returns
    -------
    ndarray, (B, len(metrics))

    Examples
    --------
    >>> g = Grid(6, 3, 3)
    >>> T = np.random.default_rng(0).uniform(0, 1, (3, g.size, 3)).astype(np.float32)
    >>> s = prepare(T, g)
    >>> c = np.zeros((1, 3, 3)); c[0, 0] = 0.5
    >>> e = coef_errors(s, c, [0])          # half of material 0: 0.5 in the linear metrics
    >>> np.round(e[0, :2], 6).tolist(), bool(0.4 < e[0, 2] < 0.5)   # log1p is concave
    ([0.5, 0.5], True)
    """
    c = np.asarray(coef, dtype=np.float64)
    mat = np.asarray(material, dtype=np.int64)
    out = np.zeros((c.shape[0], len(metrics)))
    stream = [k for k, m in enumerate(metrics) if m not in setup.grams]
    for k, m in enumerate(metrics):
        if m in setup.grams:
            out[:, k] = gram_errors(setup, c, mat, m)
    if stream:
        sm = tuple(metrics[k] for k in stream)
        num = np.zeros((c.shape[0], len(sm)))
        den = np.zeros((c.shape[0], len(sm)))
        c32 = np.ascontiguousarray(c.transpose(2, 0, 1).astype(np.float32))    # (3, B, M)
        used, inv, counts = np.unique(mat, return_inverse=True, return_counts=True)
        # problems grouped by material in equal runs (the harness's layout): broadcast, no gather
        T = int(counts[0])
        blocks = bool(np.all(counts == T) and np.array_equal(mat, np.repeat(used, T)))
        for s in range(0, setup.rows.size, _TILE // 4):
            r = setup.rows[s:s + _TILE // 4]
            cw = setup.cos_w[s:s + _TILE // 4].astype(np.float32)
            X = np.ascontiguousarray(np.maximum(setup.table[:, r, :], 0.0).transpose(2, 0, 1))
            est = c32 @ X                                                      # (3, B, t)
            for k, mname in enumerate(sm):
                if mname != "log":  # pragma: no cover - only log is streamed today
                    raise UvbrdfError(f"coef_errors: cannot stream metric {mname!r}")
                tru = np.log1p(X[:, used, :] * cw)                             # (3, U, t)
                np.maximum(est, 0.0, out=est)
                est *= cw
                np.log1p(est, out=est)
                if blocks:
                    d = est.reshape(3, used.size, T, -1)
                    d -= tru[:, :, None, :]
                else:
                    est -= tru[:, inv, :]
                num[:, k] += np.einsum("cbt,cbt->b", est, est)
                den[:, k] += np.einsum("cut,cut->u", tru, tru)[inv]
        out[:, stream] = np.sqrt(num / np.maximum(den, 1e-300))
    return out


def dictionary_floor(setup: LooSetup, metric: str = HEADLINE) -> NDArray[np.float64]:
    r"""Leave-one-out best fits :math:`\min_{c\ge0}\lVert W(D_{-m}c - \rho_m)\rVert` of every
    material by the others, on the whole table (the bound for any sampled method).

    Solved on the shared Gram matrix (:func:`uvbrdf.common.nnls.nnls_l1_gram` with the held-out
    atom disallowed).  Returns the abundances (M, M, 3) (zero on the diagonal).

    Examples
    --------
    >>> g = Grid(6, 3, 3)
    >>> T = np.random.default_rng(0).uniform(0, 1, (3, g.size, 3)).astype(np.float32)
    >>> T[2] = 0.5 * T[0] + 0.25 * T[1]
    >>> c = dictionary_floor(prepare(T, g), "plain")
    >>> np.round(c[2, :, 0], 4).tolist()
    [0.5, 0.25, 0.0]
    """
    G = setup.grams[metric]
    M = setup.n_materials
    allowed = ~np.eye(M, dtype=bool)
    c = np.zeros((M, M, 3))
    for ch in range(3):
        c[:, :, ch] = nnls_l1_gram(G[ch], G[ch], 0.0, allowed=allowed, ridge=1e-12)
    return c


# --------------------------------------------------------------------------------------------
# results
# --------------------------------------------------------------------------------------------
@dataclass
class LooResult:
    """Errors of every method on every held-out material.

    Attributes
    ----------
    names : tuple of str
    metrics : tuple of str
    errors : dict
        method -> (M, trials, len(metrics)) relative errors (trials = 1 for deterministic
        methods and the whole-table baselines).
    alphas : dict
        sampled method -> (M,) the dimensionless penalty used for each held-out material.
    config : dict
    timings : dict
        Seconds per stage.
    """

    names: tuple[str, ...]
    metrics: tuple[str, ...]
    errors: dict[str, NDArray[np.float64]]
    alphas: dict[str, NDArray[np.float64]] = field(default_factory=dict)
    config: dict[str, Any] = field(default_factory=dict)
    timings: dict[str, float] = field(default_factory=dict)

    @property
    def methods(self) -> list[str]:
        return list(self.errors)

    def per_material(self, method: str, metric: str = HEADLINE) -> NDArray[np.float64]:
        """(M,) error of each held-out material, averaged over trials (as the paper does)."""
        if method not in self.errors:
            raise UvbrdfError(f"no method {method!r} in this result; have {self.methods}")
        if metric not in self.metrics:
            raise UvbrdfError(f"no metric {metric!r} in this result; have {self.metrics}")
        return self.errors[method][:, :, self.metrics.index(metric)].mean(axis=1)

    def summary(self) -> list[dict[str, Any]]:
        """One row per method: mean and median (over materials) of every metric."""
        out = []
        for m in self.methods:
            row: dict[str, Any] = {"method": m}
            for met in self.metrics:
                e = self.per_material(m, met)
                row[f"{met}_mean"] = float(e.mean())
                row[f"{met}_median"] = float(np.median(e))
            out.append(row)
        return out

    def markdown(self, digits: int = 3) -> str:
        """The summary as a Markdown table (median / mean per metric)."""
        head = "| method | " + " | ".join(f"{m} median | {m} mean" for m in self.metrics) + " |"
        sep = "|---" * (1 + 2 * len(self.metrics)) + "|"
        lines = [head, sep]
        for row in self.summary():
            cells = [f"{row[f'{m}_median']:.{digits}f} | {row[f'{m}_mean']:.{digits}f}"
                     for m in self.metrics]
            lines.append(f"| {row['method']} | " + " | ".join(cells) + " |")
        return "\n".join(lines)

    def win_rate(self, a: str, b: str, metric: str = HEADLINE) -> float:
        """Fraction of materials on which method ``a`` has a lower error than ``b``."""
        return float(np.mean(self.per_material(a, metric) < self.per_material(b, metric)))

    def to_dict(self) -> dict[str, Any]:
        return {
            "names": list(self.names), "metrics": list(self.metrics),
            "errors": {k: v.tolist() for k, v in self.errors.items()},
            "alphas": {k: v.tolist() for k, v in self.alphas.items()},
            "config": self.config, "timings": self.timings, "summary": self.summary(),
        }

    def save(self, path: str | os.PathLike[str]) -> Path:
        """Write the result as JSON (atomically: a temporary name, then rename)."""
        p = Path(path)
        p.parent.mkdir(parents=True, exist_ok=True)
        fd, tmp = tempfile.mkstemp(dir=p.parent, prefix=p.name, suffix=".partial")
        with os.fdopen(fd, "w") as fh:
            json.dump(self.to_dict(), fh, indent=1)
        os.replace(tmp, p)
        return p

    @classmethod
    def load(cls, path: str | os.PathLike[str]) -> LooResult:
        """Read a result written by :meth:`save`."""
        try:
            d = json.loads(Path(path).read_text())
            return cls(tuple(d["names"]), tuple(d["metrics"]),
                       {k: np.asarray(v, dtype=np.float64) for k, v in d["errors"].items()},
                       {k: np.asarray(v, dtype=np.float64) for k, v in d["alphas"].items()},
                       d.get("config", {}), d.get("timings", {}))
        except (OSError, ValueError, KeyError) as e:
            raise UvbrdfError(f"{path}: not a leave-one-out result ({e}); re-run `uvbrdf loo`"
                              ) from None


# --------------------------------------------------------------------------------------------
# the harness
# --------------------------------------------------------------------------------------------
def _draw(setup: LooSetup, method: str, n_samples: int, trials: int, interp: str,
          rng: np.random.Generator, fit_space: str, progress: bool) -> Samples:
    """Samples for every (held-out material, trial): batch shape (M, trials)."""
    M = setup.n_materials
    valid = np.zeros(setup.grid.size, dtype=bool)
    valid[setup.rows] = True
    if method != "optimal":
        return sample(method, setup.grid, n_samples, shape=(M, trials), rng=rng, interp=interp,
                      valid=valid)
    # optimal: one deterministic set per fold, chosen from the fold's training dictionary
    gram_all = setup.grams["plain" if fit_space == "plain" else "cosine"].sum(axis=0)
    S = optimal_folds(setup.table, setup.grid, n_samples, rng=rng, valid=valid,
                      weights=setup.bin_weights(fit_space), gram=gram_all, progress=progress)
    rep = {k: np.repeat(getattr(S, k)[:, None], trials, axis=1)
           for k in ("index", "weight", "theta_h", "theta_d", "phi_d")}
    return Samples("optimal", setup.grid, **rep)


def _solve_batch(A: NDArray, y: NDArray, alpha: NDArray, allowed: NDArray,
                 atom_w: NDArray | None) -> NDArray:
    """A (..., 3, K, M), y (..., 3, K), alpha broadcastable to (..., 3) -> c (..., 3, M)."""
    lam = lambda_rule(A, y, alpha, allowed=allowed)                  # (..., 3)
    lam_full = lam[..., None] if atom_w is None else lam[..., None] * atom_w
    return nnls_l1(A, y, lam_full, allowed=allowed)


def _groups(M: int, n_groups: int, rng: np.random.Generator) -> NDArray[np.int64]:
    g = np.empty(M, dtype=np.int64)
    g[rng.permutation(M)] = np.arange(M) % max(1, min(n_groups, M))
    return g


def leave_one_out(table: ArrayLike | LooSetup, grid: Grid | None = None, *,
                  names: list[str] | tuple[str, ...] | None = None,
                  methods: tuple[str, ...] = METHODS, n_samples: int = 20, trials: int = 5,
                  interp: str = "nearest", noise: float = 0.0,
                  alpha: float | str = "cv", alpha_grid: tuple[float, ...] = ALPHA_GRID,
                  cv_groups: int = 5, cv_trials: int = 2, fit_space: str = "plain",
                  atom_norm: bool = False, baselines: bool = True,
                  metrics: tuple[str, ...] = METRICS, seed: int = 0,
                  progress: bool = True) -> LooResult:
    r"""Leave-one-out BRDF recovery over a whole library (Sec. 3.2, Fig. 3).

    Parameters
    ----------
    table : array_like (M, grid.size, 3), or a :class:`LooSetup` from :func:`prepare`
        The library: any tabulated materials on ``grid`` (negative = unmeasured).
    grid : Grid
        The grid the table is stated on (not needed with a LooSetup).
    names : sequence of str, optional
    methods : tuple of str
        Sampled methods, from :data:`uvbrdf.sampling.operators.METHODS`.
    n_samples, trials : int
        Budget per material and random trials per method (``optimal`` is deterministic and
        runs once per fold unless ``noise > 0``).
    interp : {"nearest", "trilinear"}
        How samples read the table.
    noise : float
        Relative measurement noise (:func:`uvbrdf.sampling.operators.add_noise`).
    alpha : float or "cv"
        Dimensionless penalty of :func:`uvbrdf.sampling.recover.lambda_rule`, or ``"cv"`` (grouped
        cross-validation over the training materials, see the module docstring).
    alpha_grid, cv_groups, cv_trials
        Cross-validation candidates, number of material groups, trials used by CV.
    fit_space : {"plain", "cosine", "log"}
        Norm of the data term of Eq. (3) (:func:`uvbrdf.sampling.recover.fit_weights`): ``plain`` as
        written, ``cosine`` (reflected radiance) or ``log`` (linearised log space).
    atom_norm : bool
        Weight the l1 term by each atom's whole-table norm in ``fit_space`` (equivalent to
        recovering with unit-norm atoms).
    baselines : bool
        Also score :data:`BASELINES`.
    metrics : tuple of str
        From :data:`METRICS` (``log`` costs one streamed reconstruction per method).
    seed : int
        Seeds every draw (same seed, same numbers).
    progress : bool
        tqdm progress bars.

    Returns
    -------
    LooResult

    Examples
    --------
    >>> from uvbrdf.brdf.models import CookTorrance
    >>> g = Grid(16, 8, 8)
    >>> th, td, pd = g.angles()
    >>> T = np.stack([CookTorrance(rho_d=r, F0=0.5, m=m).eval_angles(th, td, pd)
    ...               for r in (0.05, 0.2) for m in (0.1, 0.2, 0.4)]).astype(np.float32)
    >>> res = leave_one_out(T, g, methods=("univariate",), trials=2, n_samples=8,
    ...                     alpha=1e-3, baselines=False, progress=False)
    >>> res.errors["univariate"].shape
    (6, 2, 3)
    """
    t_start = time.perf_counter()
    setup = table if isinstance(table, LooSetup) else prepare(table, grid, names,  # type: ignore
                                                              progress=progress)
    if interp not in ("nearest", "trilinear"):
        raise UvbrdfError(f"leave_one_out: interp must be 'nearest' or 'trilinear', got "
                          f"{interp!r}")
    if fit_space not in FIT_SPACES:
        raise UvbrdfError(f"leave_one_out: fit_space must be one of {FIT_SPACES}, got "
                          f"{fit_space!r}")
    known = METHODS + tuple(m for m in RANDOM_METHODS if m not in METHODS)
    for m in methods:
        if m not in known:
            raise UvbrdfError(f"leave_one_out: unknown method {m!r}; use some of {known}")
    for m in metrics:
        if m not in METRICS:
            raise UvbrdfError(f"leave_one_out: unknown metric {m!r}; use some of {METRICS}")
    if not (isinstance(alpha, str) and alpha == "cv") and not (
            np.isscalar(alpha) and float(alpha) >= 0):  # type: ignore[arg-type]
        raise UvbrdfError(f"leave_one_out: alpha must be a number >= 0 or 'cv', got {alpha!r}")
    M = setup.n_materials
    timings: dict[str, float] = {"prepare": time.perf_counter() - t_start}
    errors: dict[str, NDArray[np.float64]] = {}
    alphas: dict[str, NDArray[np.float64]] = {}
    fit_gram = setup.grams["plain" if fit_space == "plain" else "cosine"]
    atom_w = None
    if atom_norm:
        nrm = np.sqrt(np.einsum("cii->ci", fit_gram))                 # (3, M)
        atom_w = nrm / np.sqrt((nrm**2).mean(axis=1, keepdims=True))
    groups = _groups(M, cv_groups, np.random.default_rng([seed, 99]))
    cv_metric = HEADLINE if HEADLINE in setup.grams else "plain"
    arange = np.arange(M)

    for method in methods:
        t0 = time.perf_counter()
        rng = np.random.default_rng([seed, known.index(method)])
        T_m = 1 if (method == "optimal" and noise == 0) else trials
        S = _draw(setup, method, n_samples, T_m, interp, rng, fit_space, progress)
        A = design_matrix(setup.table, S)                              # (M, T, K, M_atoms, 3)
        y = A[arange, :, :, arange, :]                                 # (M, T, K, 3)
        y = add_noise(y, noise, np.random.default_rng([seed, 50 + known.index(method)]))
        if fit_space != "plain":
            w = fit_weights(S, y, fit_space)                           # (M, T, K, 3)
            A = A * w[..., None, :]
            y = y * w
        A = np.ascontiguousarray(A.transpose(0, 1, 4, 2, 3))           # (M, T, 3, K, M_atoms)
        y = np.ascontiguousarray(y.transpose(0, 1, 3, 2))              # (M, T, 3, K)
        aw = None if atom_w is None else atom_w[None, None]            # (1, 1, 3, M)
        # ---- alpha: fixed or cross-validated over groups of training materials
        if isinstance(alpha, str):
            a_grid = np.asarray(alpha_grid, dtype=np.float64)
            per_mat = np.zeros(M)
            tc = min(cv_trials, T_m)
            for g in _tqdm(range(groups.max() + 1), progress, desc=f"{method}: CV",
                           leave=False):
                inner = np.flatnonzero(groups != g)
                ok = (groups != g)[None, :] & (inner[:, None] != arange[None, :])  # (I, M)
                Ai = A[inner, :tc]                                     # (I, tc, 3, K, M)
                yi = y[inner, :tc]
                L = a_grid.size
                Ab = np.broadcast_to(Ai[None], (L,) + Ai.shape)
                yb = np.broadcast_to(yi[None], (L,) + yi.shape)
                al = np.broadcast_to(ok[None, :, None, None, :], (L,) + Ai.shape[:3] + (M,))
                ab = np.broadcast_to(a_grid[:, None, None, None], (L,) + Ai.shape[:3])
                c = _solve_batch(Ab, yb, ab, al, aw)                   # (L, I, tc, 3, M)
                e = gram_errors(setup, np.moveaxis(c, -2, -1),
                                np.broadcast_to(inner[None, :, None], c.shape[:3]), cv_metric)
                score = np.median(e.mean(axis=2), axis=1)              # (L,)
                per_mat[groups == g] = a_grid[int(np.argmin(score))]
            alpha_m = per_mat
        else:
            alpha_m = np.full(M, float(alpha))
        allowed = np.broadcast_to((arange[:, None] != arange[None, :])[:, None, None, :],
                                  A.shape[:3] + (M,))
        c = _solve_batch(A, y, np.broadcast_to(alpha_m[:, None, None], A.shape[:3]),
                         allowed, aw)                                  # (M, T, 3, M)
        coef = np.moveaxis(c, -2, -1).reshape(M * T_m, M, 3)
        target = np.repeat(arange, T_m)
        errors[method] = coef_errors(setup, coef, target, metrics).reshape(M, T_m, -1)
        alphas[method] = alpha_m
        timings[method] = time.perf_counter() - t0

    if baselines:
        t0 = time.perf_counter()
        # each metric's floor is the best fit in that metric's own norm (log: the cosine fit)
        fl = np.zeros((M, len(metrics)))
        for space in ("plain", "cosine"):
            cols = [k for k, m in enumerate(metrics) if (m == "plain") == (space == "plain")]
            if cols:
                e = coef_errors(setup, dictionary_floor(setup, space), arange,
                                tuple(metrics[k] for k in cols))
                fl[:, cols] = e
        errors["dictionary-floor"] = fl[:, None]
        timings["dictionary-floor"] = time.perf_counter() - t0
        t0 = time.perf_counter()
        valid = np.zeros(setup.grid.size, dtype=bool)
        valid[setup.rows] = True
        ct = fit_cook_torrance(setup.table, setup.grid, weights=setup.bin_weights("cosine"),
                               valid=valid, progress=progress)
        errors["cook-torrance"] = _per_material_errors(
            setup, ct.evaluator(setup.grid, rows=setup.rows), metrics)
        timings["cook-torrance"] = time.perf_counter() - t0
        t0 = time.perf_counter()
        errors["bivariate-model"] = _per_material_errors(
            setup, lambda i: bivariate_model(setup.table[i], setup.grid, valid)[setup.rows],
            metrics)
        timings["bivariate-model"] = time.perf_counter() - t0
    timings["total"] = time.perf_counter() - t_start
    config = dict(n_materials=M, grid=list(setup.grid.shape), methods=list(methods),
                  n_samples=int(n_samples), trials=int(trials), interp=interp,
                  noise=float(noise), alpha=alpha if isinstance(alpha, str) else float(alpha),
                  alpha_grid=list(alpha_grid), cv_groups=int(cv_groups),
                  cv_trials=int(cv_trials), fit_space=fit_space, atom_norm=bool(atom_norm),
                  headline=HEADLINE, seed=int(seed), n_bins=int(setup.rows.size))
    return LooResult(setup.names, tuple(metrics), errors, alphas, config, timings)


def _per_material_errors(setup: LooSetup, estimate: Any, metrics: tuple[str, ...]
                         ) -> NDArray[np.float64]:
    """(M, 1, n_metrics) errors of ``estimate(i) -> (len(rows), 3)`` against each material."""
    M = setup.n_materials
    out = np.zeros((M, 1, len(metrics)))
    for i in range(M):
        est = np.maximum(np.asarray(estimate(i), dtype=np.float64), 0.0)
        tru = np.maximum(setup.table[i, setup.rows].astype(np.float64), 0.0)
        num, den = brdf_error_terms(est[None], tru[None], setup.cos_w, metrics)
        out[i, 0] = np.sqrt(num[0] / np.maximum(den[0], 1e-300))
    return out


def budget_sweep(setup: LooSetup, budgets: tuple[int, ...] = (5, 10, 20, 40, 80), *,
                 methods: tuple[str, ...] = METHODS, metrics: tuple[str, ...] = ("plain",
                                                                                  "cosine"),
                 progress: bool = True, **kwargs: Any) -> dict[int, LooResult]:
    """Leave-one-out at several sample budgets (the paper's Remark, Sec. 3.2).

    Keyword arguments go to :func:`leave_one_out` (baselines are not repeated).

    Examples
    --------
    >>> g = Grid(8, 4, 4)
    >>> T = np.random.default_rng(0).uniform(0.1, 1, (5, g.size, 3)).astype(np.float32)
    >>> out = budget_sweep(prepare(T, g), (3, 6), methods=("univariate",), trials=1,
    ...                    alpha=0.0, progress=False)
    >>> sorted(out), out[3].errors["univariate"].shape
    ([3, 6], (5, 1, 2))
    """
    out = {}
    for k in _tqdm(budgets, progress, desc="budgets"):
        out[int(k)] = leave_one_out(setup, methods=methods, n_samples=int(k), metrics=metrics,
                                    baselines=False, progress=False, **kwargs)
    return out


#: Colours and line styles of the methods in :func:`figure_errors`.
STYLE: dict[str, tuple[str, str]] = {
    "univariate": ("C3", "-"), "univariate-stratified": ("C1", "-"),
    "bivariate": ("C0", "-"), "isotropic": ("C2", "-"), "isotropic-grid": ("C2", "--"),
    "optimal": ("C4", "-"), "dictionary-floor": ("k", ":"), "cook-torrance": ("C5", "-."),
    "bivariate-model": ("C7", "-."),
}


def figure_errors(result: LooResult, metric: str = HEADLINE, *, methods: list[str] | None = None,
                  ax: Any = None, path: str | os.PathLike[str] | None = None,
                  log: bool = True, dpi: int = 80) -> Any:
    """Fig. 3 of the paper: per-material errors of every method, each sorted, with its mean.

    Parameters
    ----------
    result : LooResult
    metric : str
    methods : list of str, optional (default: all in the result)
    ax : matplotlib Axes, optional
    path : where to save the figure (PNG/PDF by suffix, written atomically), optional
    log : log-scaled error axis

    Returns
    -------
    matplotlib.figure.Figure
    """
    import matplotlib.pyplot as plt

    methods = result.methods if methods is None else methods
    if ax is None:
        fig, ax = plt.subplots(figsize=(6.4, 3.6), dpi=dpi)
    else:
        fig = ax.figure
    x = np.arange(1, len(result.names) + 1)
    for m in methods:
        e = np.sort(result.per_material(m, metric))
        col, ls = STYLE.get(m, ("C9", "-"))
        ax.plot(x, e, color=col, ls=ls, lw=1.4, label=f"{m} (mean {e.mean():.2f})")
        ax.axhline(e.mean(), color=col, ls=ls, lw=0.6, alpha=0.5)
    ax.set_xlabel("materials, sorted by error (per method)")
    ax.set_ylabel(f"relative BRDF error ({metric})")
    if log:
        ax.set_yscale("log")
    ax.grid(True, which="both", alpha=0.25)
    ax.legend(fontsize=7, loc="upper left")
    cfg = result.config
    ax.set_title(f"leave-one-out, {cfg.get('n_materials', '?')} materials, "
                 f"{cfg.get('n_samples', '?')} samples, {cfg.get('fit_space', '?')} fit",
                 fontsize=9)
    if path is not None:
        p = Path(path)
        p.parent.mkdir(parents=True, exist_ok=True)
        tmp = p.with_name(p.stem + ".partial" + p.suffix)
        fig.savefig(tmp, dpi=dpi, bbox_inches="tight")
        os.replace(tmp, p)
    return fig
