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

The shared setup and the error metrics live in :mod:`uvbrdf.sampling.loo_errors`, the result and
its figure in :mod:`uvbrdf.sampling.loo_result`; this module holds the harness. Each name is
imported from the module that defines it.
"""

from __future__ import annotations

import time
from typing import Any

import numpy as np
from numpy.typing import ArrayLike, NDArray

from uvbrdf.brdf.grid import Grid
from uvbrdf.common.metrics import brdf_error_terms
from uvbrdf.common.moved import moved_names
from uvbrdf.common.nnls import nnls_l1
from uvbrdf.common.progress import progress_bar
from uvbrdf.errors import UvbrdfError
from uvbrdf.sampling.analytic_fits import bivariate_model, fit_cook_torrance
from uvbrdf.sampling.loo_errors import (
    HEADLINE,
    METRICS,
    LooSetup,
    coef_errors,
    dictionary_floor,
    gram_errors,
    prepare,
)
from uvbrdf.sampling.loo_result import LooResult
from uvbrdf.sampling.operators import METHODS, RANDOM_METHODS, sample
from uvbrdf.sampling.optimal_design import optimal_folds
from uvbrdf.sampling.penalty import lambda_rule
from uvbrdf.sampling.recover import FIT_SPACES, fit_weights
from uvbrdf.sampling.samples import Samples, add_noise, design_matrix

__all__ = ["ALPHA_GRID", "BASELINES", "leave_one_out", "budget_sweep", "per_material_errors"]

#: names this module used to re-export, each now imported from where it is defined (a
#: DeprecationWarning on first use here; they go in the next release)
__getattr__ = moved_names(__name__, {
    "relative_errors": "uvbrdf.sampling.loo_errors.relative_errors",
    "figure_errors": "uvbrdf.sampling.loo_result.figure_errors",
    "STYLE": "uvbrdf.sampling.loo_result.STYLE",
})

#: Candidate dimensionless penalties alpha for cross-validation.
ALPHA_GRID: tuple[float, ...] = (0.0, 1e-4, 1e-3, 1e-2, 1e-1)
#: Whole-table baselines (and the dictionary floor), in reporting order.
BASELINES: tuple[str, ...] = ("dictionary-floor", "cook-torrance", "bivariate-model")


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
        Progress bars.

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
            for g in progress_bar(range(groups.max() + 1), show=progress, desc=f"{method}: CV",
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
        errors["cook-torrance"] = per_material_errors(
            setup, ct.evaluator(setup.grid, rows=setup.rows), metrics)
        timings["cook-torrance"] = time.perf_counter() - t0
        t0 = time.perf_counter()
        errors["bivariate-model"] = per_material_errors(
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


def per_material_errors(setup: LooSetup, estimate: Any, metrics: tuple[str, ...]
                         ) -> NDArray[np.float64]:
    """(M, 1, n_metrics) errors of ``estimate(i) -> (len(rows), 3)`` against each material
    (the metrics of :func:`uvbrdf.common.metrics.brdf_error_terms`; a whole-table estimate
    such as a fitted analytic model, scored like the recoveries).

    Examples
    --------
    >>> g = Grid(8, 4, 4)
    >>> T = np.random.default_rng(0).uniform(0.1, 1, (2, g.size, 3)).astype(np.float32)
    >>> s = prepare(T, g)
    >>> per_material_errors(s, lambda i: s.table[i, s.rows], ("cosine",)).ravel().tolist()
    [0.0, 0.0]
    """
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
    for k in progress_bar(budgets, show=progress, desc="budgets"):
        out[int(k)] = leave_one_out(setup, methods=methods, n_samples=int(k), metrics=metrics,
                                    baselines=False, progress=False, **kwargs)
    return out
