r"""Cross-library evaluation: a fixed dictionary scored on materials of another database.

The leave-one-out of :mod:`uvbrdf.sampling.loo` (Sec. 3.2, Fig. 3) measures Eq. (3) inside one
database: the held-out material's neighbours share its measurement set-up, its fitting
artefacts and its grazing behaviour. The method's real use is on materials that are not in the
dictionary's database. :func:`cross_library` fixes a dictionary (one library) and recovers every
material of a *target* set (another library, a user's ``.npz`` table or any Neural-BRDF zip),
from ``n_samples`` samples per trial of each sampling method, under each recovery option of
:mod:`uvbrdf.sampling.priors`; :func:`in_database` runs the same code as a leave-one-out over
the dictionary itself, so the two numbers stand side by side.

Both score whole tables with the metrics of :mod:`uvbrdf.sampling.loo` (``plain``,
``cosine`` = the headline, ``log``; predicting zero scores 1) over the bins measured in every
dictionary and target material, plus the whole-table baselines: the *dictionary floor* (the
best non-negative combination of dictionary atoms fitted to the whole target, the bound for
Eq. (3) with that dictionary), the same with the analytic atoms added (the bound for the
options that use them) and a Cook-Torrance fit to the whole target (Ngan et al. 2005's
cosine-weighted objective). :func:`choose_parameters` picks the options' parameters on a
declared half of the targets (:func:`choice_split`) or inside the dictionary, and
:func:`recommend` the option, so that the numbers reported on the other half are not tuned on
it.

Everything goes through one :class:`~uvbrdf.sampling.loo.LooSetup` over the stacked table
``[dictionary; analytic atoms; targets]``, so recovered abundances are scored from its Gram
matrices without reconstructing tables::

    ts = prepare_transfer(merl.table, syn.table, grid, dictionary_names=merl.names,
                          target_names=syn.names)
    res = cross_library(ts, priors=("none", "robust"))
    print(res.markdown())
"""

from __future__ import annotations

import itertools
import time
from dataclasses import dataclass
from typing import Any

import numpy as np
from numpy.typing import ArrayLike, NDArray

from uvbrdf.brdf.grid import Grid
from uvbrdf.common.nnls import nnls_l1_gram
from uvbrdf.common.progress import progress_bar
from uvbrdf.errors import UvbrdfError
from uvbrdf.sampling.analytic_fits import fit_cook_torrance
from uvbrdf.sampling.bands import band_energy_ratios, band_errors, band_grams
from uvbrdf.sampling.clusters import library_clusters
from uvbrdf.sampling.loo import per_material_errors
from uvbrdf.sampling.loo_errors import HEADLINE, METRICS, LooSetup, coef_errors, prepare
from uvbrdf.sampling.loo_result import LooResult
from uvbrdf.sampling.operators import METHODS, RANDOM_METHODS, sample
from uvbrdf.sampling.optimal_design import optimal
from uvbrdf.sampling.priors import (
    PRIORS,
    PriorParams,
    analytic_atoms,
    line_norms,
    seen_norms,
    solve_prior,
    uses_analytic,
)
from uvbrdf.sampling.recover import FIT_SPACES, fit_weights
from uvbrdf.sampling.samples import Samples, design_matrix

__all__ = [
    "TransferSetup",
    "prepare_transfer",
    "cross_library",
    "in_database",
    "leave_one_cluster_out",
    "CHOICE_GRID",
    "SAFE_CHOICE_GRID",
    "SAFE_TOLERANCE",
    "choose_safe_candidate",
    "recommend_option",
    "choice_split",
    "choose_parameters",
    "recommend",
    "result_key",
    "transfer_table",
]


@dataclass(frozen=True)
class TransferSetup:
    """A dictionary, the analytic atoms and a target set stacked into one :class:`LooSetup`.

    Attributes
    ----------
    setup : LooSetup
        Over the stacked table ``[dictionary; analytic; targets]``.
    n_dict, n_analytic, n_targets : int
    dictionary_label, target_label : str
        What the two sets are (e.g. ``"merl-nbrdf"``, ``"synthetic"``).
    """

    setup: LooSetup
    n_dict: int
    n_analytic: int
    n_targets: int
    dictionary_label: str = "dictionary"
    target_label: str = "targets"

    @property
    def grid(self) -> Grid:
        return self.setup.grid

    @property
    def n_atoms(self) -> int:
        """Columns a recovery may use: dictionary + analytic atoms."""
        return self.n_dict + self.n_analytic

    @property
    def dictionary_names(self) -> tuple[str, ...]:
        return self.setup.names[:self.n_dict]

    @property
    def target_names(self) -> tuple[str, ...]:
        return self.setup.names[self.n_atoms:]

    def whole_norms(self) -> NDArray[np.float64]:
        """(3, n_atoms) cosine-weighted whole-table norms of the atoms."""
        d = np.einsum("cii->ci", self.setup.grams["cosine"])
        return np.sqrt(d[:, :self.n_atoms])


def prepare_transfer(dictionary: ArrayLike, targets: ArrayLike | None, grid: Grid, *,
                     dictionary_names: tuple[str, ...] | list[str] | None = None,
                     target_names: tuple[str, ...] | list[str] | None = None,
                     dictionary_label: str = "dictionary", target_label: str = "targets",
                     analytic: bool = True, progress: bool = False) -> TransferSetup:
    """Stack a dictionary, the analytic atoms and a target set on one grid (one pass).

    Parameters
    ----------
    dictionary : array_like, (M_d, grid.size, 3)
    targets : array_like, (M_t, grid.size, 3), or None (only :func:`in_database` then)
    grid : Grid
        The grid both tables are stated on (tabulate them on the same one).
    dictionary_names, target_names : sequence of str, optional
    dictionary_label, target_label : str
    analytic : bool
        Append :func:`uvbrdf.sampling.priors.analytic_atoms` (needed by the options that use
        them).
    progress : bool

    Examples
    --------
    >>> g = Grid(8, 4, 4)
    >>> rng = np.random.default_rng(0)
    >>> D = rng.uniform(0.1, 1, (4, g.size, 3)).astype(np.float32)
    >>> ts = prepare_transfer(D, D[:2] * 0.5, g)
    >>> ts.n_dict, ts.n_analytic, ts.n_targets, ts.target_names
    (4, 21, 2, ('target-0', 'target-1'))
    """
    if not isinstance(grid, Grid):
        raise UvbrdfError("prepare_transfer: grid must be a uvbrdf.brdf.grid.Grid")
    D = np.asarray(dictionary, dtype=np.float32)
    if D.ndim != 3 or D.shape[1:] != (grid.size, 3):
        raise UvbrdfError(f"prepare_transfer: dictionary has shape {D.shape}, expected "
                          f"(M, {grid.size}, 3) for grid {grid.shape}")
    T = (np.zeros((0, grid.size, 3), np.float32) if targets is None
         else np.asarray(targets, dtype=np.float32))
    if T.ndim != 3 or T.shape[1:] != (grid.size, 3):
        raise UvbrdfError(f"prepare_transfer: targets have shape {T.shape}, expected "
                          f"(M, {grid.size}, 3) for grid {grid.shape} (tabulate them on the "
                          "dictionary's grid)")
    dn = (tuple(dictionary_names) if dictionary_names is not None
          else tuple(f"atom-{i}" for i in range(D.shape[0])))
    tn = (tuple(target_names) if target_names is not None
          else tuple(f"target-{i}" for i in range(T.shape[0])))
    if len(dn) != D.shape[0] or len(tn) != T.shape[0]:
        raise UvbrdfError("prepare_transfer: names do not match the tables' material counts")
    an_names, An = analytic_atoms(grid) if analytic else ((), np.zeros((0, grid.size, 3),
                                                                        np.float32))
    table = np.concatenate([D, An, T])
    setup = prepare(table, grid, dn + tuple(an_names) + tn, progress=progress)
    return TransferSetup(setup, D.shape[0], len(an_names), T.shape[0], dictionary_label,
                         target_label)


def result_key(method: str, prior: str) -> str:
    """Name of a (method, prior) row in a result: the method alone for Eq. (3).

    Examples
    --------
    >>> result_key("univariate", "none"), result_key("univariate", "robust")
    ('univariate', 'univariate+robust')
    """
    return method if prior == "none" else f"{method}+{prior}"


def _draw(ts: TransferSetup, method: str, n_samples: int, shape: tuple[int, int],
          rng: np.random.Generator, fit_space: str) -> Samples:
    setup = ts.setup
    valid = np.zeros(setup.grid.size, dtype=bool)
    valid[setup.rows] = True
    if method != "optimal":
        return sample(method, setup.grid, n_samples, shape=shape, rng=rng, valid=valid)
    # one deterministic set chosen from the whole dictionary (no target is in it)
    S = optimal(setup.table[:ts.n_dict], setup.grid, n_samples, rng=rng, valid=valid,
                weights=setup.bin_weights("plain" if fit_space == "plain" else "cosine"))
    rep = {k: np.broadcast_to(getattr(S, k), shape + getattr(S, k).shape).copy()
           for k in ("index", "weight", "theta_h", "theta_d", "phi_d")}
    return Samples("optimal", setup.grid, **rep)


def _evaluate(ts: TransferSetup, targets: NDArray[np.int64], exclude_self: bool, *,
              methods: tuple[str, ...], priors: tuple[str, ...], n_samples: int, trials: int,
              fit_space: str, alpha: float, noise: float, metrics: tuple[str, ...],
              baselines: bool | str | LooResult, seed: int, progress: bool,
              names: tuple[str, ...],
              label: str, params: PriorParams | None = None,
              candidates: list[PriorParams] | None = None,
              clusters: tuple[str, ...] | None = None,
              bands: tuple[float, ...] | None = None) -> LooResult:
    from uvbrdf.sampling.samples import add_noise

    t_start = time.perf_counter()
    setup = ts.setup
    known = METHODS + tuple(m for m in RANDOM_METHODS if m not in METHODS)
    for m in methods:
        if m not in known:
            raise UvbrdfError(f"{label}: unknown method {m!r}; use some of {known}")
    for p in priors:
        if p not in PRIORS:
            raise UvbrdfError(f"{label}: unknown prior {p!r}; use some of {PRIORS}")
        if uses_analytic(p) and ts.n_analytic == 0:
            raise UvbrdfError(f"{label}: prior {p!r} needs the analytic atoms "
                              "(prepare_transfer(..., analytic=True))")
    for m in metrics:
        if m not in METRICS:
            raise UvbrdfError(f"{label}: unknown metric {m!r}; use some of {METRICS}")
    if fit_space not in FIT_SPACES:
        raise UvbrdfError(f"{label}: fit_space must be one of {FIT_SPACES}, got {fit_space!r}")
    # numpy's isscalar TypeGuard narrows the float to generic | complex | str | ...
    if not (np.isscalar(alpha) and float(alpha) >= 0):  # type: ignore[arg-type]
        raise UvbrdfError(f"{label}: alpha must be a number >= 0, got {alpha!r}")
    if n_samples < 1 or trials < 1:
        raise UvbrdfError(f"{label}: n_samples and trials must be positive")
    Mt, n = targets.size, ts.n_atoms
    M = setup.n_materials
    Dtab = setup.table[:n]                                             # a view, no copy
    whole = ts.whole_norms()                                           # (3, n)
    Gcos = setup.grams["cosine"][:, :n, :n]
    pp = PriorParams() if params is None else params
    weighted = ("unseen-energy", "robust", "gated", "select", "safe")
    lines = (line_norms(Dtab, setup.grid, setup.bin_weights("cosine"))
             if any(p in weighted for p in priors) else None)
    errors: dict[str, NDArray[np.float64]] = {}
    timings: dict[str, float] = {}
    base_allowed = ~_held_out(ts, targets, exclude_self, clusters)
    bgrams = None if bands is None else band_grams(setup, bands)
    band_out: dict[str, list[Any]] = {}
    band_energy: dict[str, list[Any]] = {}

    for method in progress_bar(methods, show=progress, desc=label):
        t0 = time.perf_counter()
        rng = np.random.default_rng([seed, known.index(method)])
        T_m = 1 if (method == "optimal" and noise == 0) else trials
        S = _draw(ts, method, n_samples, (Mt, T_m), rng, fit_space)
        A = design_matrix(Dtab, S)                                     # (Mt, T, K, n, 3)
        v = np.maximum(setup.table[targets[:, None, None, None], S.index], 0.0)  # (Mt,T,K,P,3)
        y = np.einsum("mtkp,mtkpc->mtkc", S.weight.astype(np.float64), v)
        y = add_noise(y, noise, np.random.default_rng([seed, 50 + known.index(method)]))
        seen = None if lines is None else seen_norms(S, lines)         # (Mt, T, 3, n)
        raw = None
        if any(p in ("fit", "select", "safe") for p in priors):
            raw = (np.ascontiguousarray(A.transpose(0, 1, 4, 2, 3)),
                   np.ascontiguousarray(y.transpose(0, 1, 3, 2)), S.cosine_weights())
        if fit_space != "plain":
            w = fit_weights(S, y, fit_space)
            A = A * w[..., None, :]
            y = y * w
        A = np.ascontiguousarray(A.transpose(0, 1, 4, 2, 3))           # (Mt, T, 3, K, n)
        y = np.ascontiguousarray(y.transpose(0, 1, 3, 2))              # (Mt, T, 3, K)
        al = np.broadcast_to(base_allowed[:, None, None, :], A.shape[:3] + (n,))
        shared: dict[str, dict[str, NDArray[np.float64]]] = {}
        for ci, cand in enumerate([pp] if candidates is None else candidates):
            # members reused; candidates that differ only in safe's own fields share them
            cache = shared.setdefault(repr(_member_fields(cand)), {})
            for k in ("safe", "safe:weights"):
                cache.pop(k, None)
            for prior in priors:
                t1 = time.perf_counter()
                c = solve_prior(A, y, prior, alpha=alpha, allowed=al, n_dict=ts.n_dict,
                                seen=seen, whole=whole, energy_gram=Gcos, params=cand,
                                raw=raw, cache=cache)                  # (Mt, T, 3, n)
                coef = np.zeros((Mt * T_m, M, 3))
                coef[:, :n] = np.moveaxis(c, -2, -1).reshape(Mt * T_m, n, 3)
                key = result_key(method, prior) + ("" if candidates is None else f"@{ci}")
                errors[key] = coef_errors(setup, coef, np.repeat(targets, T_m), metrics
                                          ).reshape(Mt, T_m, -1)
                if bgrams is not None:
                    mat = np.repeat(targets, T_m)
                    band_out[key] = band_errors(setup, bgrams, coef, mat).reshape(
                        Mt, T_m, -1).tolist()
                    band_energy[key] = band_energy_ratios(bgrams, coef, mat).reshape(
                        Mt, T_m, -1).tolist()
                timings[key] = time.perf_counter() - t1
        timings[method] = time.perf_counter() - t0
    if isinstance(baselines, LooResult):
        # whole-table baselines of the same materials from another run (same bins): reused
        if tuple(baselines.names) != tuple(names) or "cook-torrance" not in baselines.errors:
            raise UvbrdfError(f"{label}: the baselines to reuse are for other materials")
        order = [baselines.metrics.index(m) for m in metrics]
        errors["cook-torrance"] = baselines.errors["cook-torrance"][:, :, order]
        timings["cook-torrance"] = 0.0
    if baselines is not False:
        t0 = time.perf_counter()
        errors["dictionary-floor"] = _floor(ts, targets, ~base_allowed, metrics)
        timings["dictionary-floor"] = time.perf_counter() - t0
        if ts.n_analytic:
            t0 = time.perf_counter()
            errors["dictionary+analytic-floor"] = _floor(ts, targets, ~base_allowed, metrics,
                                                         analytic=True)
            timings["dictionary+analytic-floor"] = time.perf_counter() - t0
    if baselines is True:
        t0 = time.perf_counter()
        valid = np.zeros(setup.grid.size, dtype=bool)
        valid[setup.rows] = True
        ct = fit_cook_torrance(setup.table[targets], setup.grid,
                               weights=setup.bin_weights("cosine"), valid=valid,
                               progress=progress)
        ev = ct.evaluator(setup.grid, rows=setup.rows)
        sub = LooSetup(setup.table[targets], setup.grid, names, setup.rows, setup.cos_w, {})
        errors["cook-torrance"] = per_material_errors(sub, ev, metrics)
        timings["cook-torrance"] = time.perf_counter() - t0
    timings["total"] = time.perf_counter() - t_start
    config = dict(kind=label, dictionary=ts.dictionary_label,
                  targets=ts.dictionary_label if exclude_self else ts.target_label,
                  n_materials=int(Mt), n_dictionary=ts.n_dict, n_analytic=ts.n_analytic,
                  grid=list(setup.grid.shape), methods=list(methods), priors=list(priors),
                  n_samples=int(n_samples), trials=int(trials), fit_space=fit_space,
                  alpha=float(alpha),  # type: ignore[arg-type]  # isscalar's TypeGuard, above
                  noise=float(noise), headline=HEADLINE, seed=int(seed),
                  n_bins=int(setup.rows.size), params=pp.to_dict())
    if clusters is not None:
        config["clusters"] = list(clusters)
    if bands is not None:
        config["theta_d_bands"] = {"edges_deg": [float(b) for b in bands], "errors": band_out,
                                   "energy_ratios": band_energy}
    return LooResult(names, tuple(metrics), errors, {}, config, timings)


def _member_fields(pp: PriorParams) -> dict[str, Any]:
    """The parameters that the options other than ``safe`` depend on."""
    return {k: v for k, v in pp.to_dict().items() if not k.startswith("safe_")}


def _held_out(ts: TransferSetup, targets: NDArray[np.int64], exclude_self: bool,
              clusters: tuple[str, ...] | None) -> NDArray[np.bool_]:
    """(Mt, n_atoms): the atoms each target's recovery may not use (itself in-database; its
    whole cluster of dictionary atoms with ``clusters``)."""
    held = np.zeros((targets.size, ts.n_atoms), bool)
    if exclude_self:
        held[np.arange(targets.size), targets] = True
    if clusters is not None:
        if len(clusters) != ts.n_dict or np.any(targets >= ts.n_dict):
            raise UvbrdfError(f"leave-one-cluster-out: {len(clusters)} cluster labels for "
                              f"{ts.n_dict} dictionary materials (give one per material)")
        lab = np.asarray(clusters)
        held[:, :ts.n_dict] |= lab[targets][:, None] == lab[None, :]
    return held


def _floor(ts: TransferSetup, targets: NDArray[np.int64], held: NDArray[np.bool_],
           metrics: tuple[str, ...], analytic: bool = False) -> NDArray[np.float64]:
    """(Mt, 1, n_metrics): best whole-table fit of each target by the dictionary atoms (and
    the analytic atoms with ``analytic``) it may use (``~held``)."""
    setup = ts.setup
    M = setup.n_materials
    nd = ts.n_atoms if analytic else ts.n_dict
    out = np.zeros((targets.size, len(metrics)))
    allowed = ~held[:, :nd]
    for space in ("plain", "cosine"):
        cols = [k for k, m in enumerate(metrics) if (m == "plain") == (space == "plain")]
        if not cols:
            continue
        G = setup.grams[space]
        c = np.zeros((targets.size, M, 3))
        for ch in range(3):
            c[:, :nd, ch] = nnls_l1_gram(G[ch, :nd, :nd], G[ch, targets, :nd], 0.0,
                                         allowed=allowed, ridge=1e-12)
        out[:, cols] = coef_errors(setup, c, targets, tuple(metrics[k] for k in cols))
    return out[:, None]


def cross_library(ts: TransferSetup, *, methods: tuple[str, ...] = ("univariate",),
                  priors: tuple[str, ...] = ("none", "robust"), n_samples: int = 20,
                  trials: int = 5, fit_space: str = "log", alpha: float = 0.0,
                  noise: float = 0.0, metrics: tuple[str, ...] = METRICS,
                  baselines: bool | LooResult = True, seed: int = 0, progress: bool = True,
                  params: PriorParams | None = None,
                  bands: tuple[float, ...] | None = None) -> LooResult:
    r"""Recover every target material with the fixed dictionary (no target is an atom).

    Parameters
    ----------
    ts : TransferSetup
        From :func:`prepare_transfer` (with targets).
    methods : tuple of str
        Sampling methods (:data:`uvbrdf.sampling.operators.METHODS`; ``optimal`` picks one set
        from the whole dictionary).
    priors : tuple of str
        Recovery options of :data:`uvbrdf.sampling.priors.PRIORS`; ``"none"`` is Eq. (3).
    n_samples, trials, fit_space, noise, seed
        As in :func:`uvbrdf.sampling.loo.leave_one_out`.
    alpha : float
        Dimensionless penalty of Eq. (3) for ``none`` / ``hybrid`` (chapter 02's
        cross-validation picks 0 for univariate samples).
    metrics : tuple of str
    baselines : bool or LooResult
        Also score the dictionary floors (dictionary atoms; dictionary + analytic atoms) and
        the whole-table Cook-Torrance fit; a result over the same materials (e.g. the
        in-database run of the reverse direction) reuses its Cook-Torrance row instead of
        refitting.
    progress : bool
    params : PriorParams, optional
        Parameters of the options (e.g. from :func:`choose_parameters`); default
        :class:`uvbrdf.sampling.priors.PriorParams`.
    bands : tuple of float, optional
        :math:`\theta_d` band edges in degrees: ``config["theta_d_bands"]`` then holds, per
        row, the band errors (:func:`uvbrdf.sampling.bands.band_errors`) and the band energy
        ratios (:func:`uvbrdf.sampling.bands.band_energy_ratios`), each (targets, trials,
        bands).

    Returns
    -------
    LooResult
        Rows named :func:`result_key` (``univariate``, ``univariate+robust``, ...), errors
        (targets, trials, metrics).

    Examples
    --------
    >>> from uvbrdf.brdf.models import CookTorrance
    >>> g = Grid(16, 8, 8)
    >>> th, td, pd = g.angles()
    >>> T = np.stack([CookTorrance(rho_d=r, F0=0.5, m=m).eval_angles(th, td, pd)
    ...               for r in (0.05, 0.2) for m in (0.1, 0.2, 0.4)]).astype(np.float32)
    >>> ts = prepare_transfer(T[::2], T[1::2], g)
    >>> res = cross_library(ts, trials=2, n_samples=8, baselines=False, progress=False)
    >>> res.methods, res.errors["univariate+robust"].shape
    (['univariate', 'univariate+robust'], (3, 2, 3))
    """
    if ts.n_targets == 0:
        raise UvbrdfError("cross_library: the TransferSetup has no targets; give targets to "
                          "prepare_transfer")
    targets = ts.n_atoms + np.arange(ts.n_targets)
    return _evaluate(ts, targets, False, methods=methods, priors=priors, n_samples=n_samples,
                     trials=trials, fit_space=fit_space, alpha=alpha, noise=noise,
                     metrics=metrics, baselines=baselines, seed=seed, progress=progress,
                     names=ts.target_names, label="cross-library", params=params, bands=bands)


def in_database(ts: TransferSetup, **kwargs: Any) -> LooResult:
    """Leave-one-out over the dictionary itself with the same options (the in-database number).

    Every dictionary material is recovered from the other dictionary atoms (and the analytic
    atoms where the option uses them). Keyword arguments as in :func:`cross_library`.

    Examples
    --------
    >>> g = Grid(8, 4, 4)
    >>> D = np.random.default_rng(0).uniform(0.1, 1, (5, g.size, 3)).astype(np.float32)
    >>> res = in_database(prepare_transfer(D, None, g), trials=1, n_samples=6,
    ...                   baselines=False, progress=False)
    >>> res.errors["univariate"].shape, res.config["targets"]
    ((5, 1, 3), 'dictionary')
    """
    opts = _dictionary_options(kwargs, "in_database")
    return _evaluate(ts, np.arange(ts.n_dict), True, names=ts.dictionary_names,
                     label="in-database", **opts)


def _dictionary_options(kwargs: dict[str, Any], label: str) -> dict[str, Any]:
    """The runs over the dictionary itself: :func:`cross_library`'s defaults, updated."""
    opts = dict(methods=("univariate",), priors=("none", "robust"), n_samples=20, trials=5,
                fit_space="log", alpha=0.0, noise=0.0, metrics=METRICS, baselines=True,
                seed=0, progress=True, params=None, bands=None)
    unknown = set(kwargs) - set(opts)
    if unknown:
        raise UvbrdfError(f"{label}: unknown arguments {sorted(unknown)}")
    opts.update(kwargs)
    return opts


def leave_one_cluster_out(ts: TransferSetup, clusters: tuple[str, ...] | list[str] | None = None,
                          **kwargs: Any) -> LooResult:
    """:func:`in_database` with each material's whole cluster held out of its dictionary.

    The stand-in for "a material the dictionary never saw" (:mod:`uvbrdf.sampling.clusters`):
    a metal is recovered without any metal, a phenolic without any phenolic or acrylic.
    Keyword arguments as in :func:`cross_library`; the result's ``config["clusters"]`` holds
    the labels and ``config["clustering"]`` how they were made.

    Parameters
    ----------
    ts : TransferSetup
    clusters : sequence of str, optional
        One label per dictionary material; default :func:`uvbrdf.sampling.clusters.
        library_clusters` (MERL families by name, else k-means clusters of the table).

    Examples
    --------
    >>> g = Grid(8, 4, 4)
    >>> D = np.random.default_rng(0).uniform(0.1, 1, (4, g.size, 3)).astype(np.float32)
    >>> ts = prepare_transfer(D, None, g, dictionary_names=["steel", "nickel", "pvc", "nylon"])
    >>> res = leave_one_cluster_out(ts, trials=1, n_samples=6, baselines=False, progress=False)
    >>> res.config["kind"], res.config["clusters"]
    ('leave-one-cluster-out', ['metals', 'metals', 'plastics', 'plastics'])
    """
    how = "given"
    if clusters is None:
        table = ts.setup.table[:ts.n_dict]
        clusters, how = library_clusters(ts.dictionary_names, table, ts.grid)
    lab = tuple(str(c) for c in clusters)
    if len(set(lab)) < 2:
        raise UvbrdfError("leave-one-cluster-out: the dictionary has a single cluster; "
                          "every atom would be held out")
    opts = _dictionary_options(kwargs, "leave_one_cluster_out")
    if opts["baselines"] is True:
        opts["baselines"] = "floors"      # Cook-Torrance does not depend on the held-out set
    res = _evaluate(ts, np.arange(ts.n_dict), True, names=ts.dictionary_names,
                    label="leave-one-cluster-out", clusters=lab,
                    **opts)
    res.config["clustering"] = how
    return res


#: The parameter grids :func:`choose_parameters` searches, stage by stage (each stage keeps the
#: choices of the stages before it): the option scored and the candidate values.
CHOICE_GRID: tuple[tuple[str, dict[str, tuple[Any, ...]]], ...] = (
    ("robust", {"robust_alpha": (1e-4, 3e-4, 1e-3, 3e-3, 1e-2), "power": (1.0, 2.0)}),
    ("gated", {"gate": (1.2, 1.6, 2.5, 4.0)}),
    ("fit", {"fresnel": (0.0, 1.0), "lobes": (1, 2)}),
)


#: The stage :func:`choose_parameters` runs with ``on="cluster"`` after :data:`CHOICE_GRID`:
#: ``safe``'s energy cap and the exponent of its members' held-out weights (0: equal thirds;
#: 1: inverse held-out squared errors, Bates & Granger 1969), chosen inside the dictionary by
#: :func:`choose_safe_candidate`.
SAFE_CHOICE_GRID: tuple[tuple[str, dict[str, tuple[Any, ...]]], ...] = (
    ("safe", {"safe_gate": (1.0, 1.1, 1.2, 1.3, 1.4, 1.5), "safe_power": (0.0, 0.25, 0.5, 1.0)}),
)
#: :func:`choose_safe_candidate`: the most leave-one-cluster-out trials worse than predicting
#: zero a candidate may have (half the 1 % the unseen sets are allowed, so that a choice run at
#: the bound keeps a margin on other draws).
SAFE_TOLERANCE: float = 0.005


def choose_safe_candidate(worse_than_zero: ArrayLike, in_database: ArrayLike,
                          out_of_cluster: ArrayLike, tolerance: float = SAFE_TOLERANCE) -> int:
    """The declared rule that picks ``safe``'s parameters: safe first, then accurate at home.

    Among the candidates whose share of leave-one-cluster-out trials worse than predicting
    zero is at most ``tolerance``, the one with the lowest in-database (leave-one-out) median:
    what a safe recovery gives up is measured where Eq. (3) is at its best. When none is
    within the tolerance, the fewest such trials, then the lowest leave-one-cluster-out median.

    Parameters
    ----------
    worse_than_zero, in_database, out_of_cluster : array_like, (n_candidates,)
        Per candidate: the leave-one-cluster-out share of trials worse than zero, and the
        median cosine errors in-database and leave-one-cluster-out.
    tolerance : float

    Returns
    -------
    int
        The chosen candidate's index.

    Examples
    --------
    >>> choose_safe_candidate([0.0, 0.004, 0.02], [0.56, 0.53, 0.50], [0.60, 0.59, 0.58])
    1
    >>> choose_safe_candidate([0.02, 0.01], [0.50, 0.52], [0.58, 0.61])
    1
    """
    f = np.asarray(worse_than_zero, dtype=np.float64)
    ind = np.asarray(in_database, dtype=np.float64)
    out = np.asarray(out_of_cluster, dtype=np.float64)
    if not (f.shape == ind.shape == out.shape) or f.ndim != 1 or f.size == 0:
        raise UvbrdfError("choose_safe_candidate: give one share and two medians per candidate")
    ok = np.flatnonzero(f <= tolerance + 1e-12)
    if ok.size:
        return int(ok[np.argmin(ind[ok])])
    return int(np.lexsort((out, f))[0])


def choice_split(n_targets: int) -> tuple[NDArray[np.int64], NDArray[np.int64]]:
    """The declared split of a target set: even positions choose, odd positions report.

    Examples
    --------
    >>> [a.tolist() for a in choice_split(5)]
    [[0, 2, 4], [1, 3]]
    """
    idx = np.arange(int(n_targets))
    return idx[0::2], idx[1::2]


def choose_parameters(ts: TransferSetup, *, on: str = "split", method: str = "univariate",
                      n_samples: int = 20, trials: int = 5, fit_space: str = "log",
                      alpha: float = 0.0, seed: int = 1, grid: tuple[tuple[str, dict[str, tuple[
                          Any, ...]]], ...] = CHOICE_GRID, progress: bool = False,
                      start: PriorParams | None = None,
                      clusters: tuple[str, ...] | list[str] | None = None
                      ) -> tuple[PriorParams, dict[str, Any]]:
    r"""Choose the options' parameters (:class:`~uvbrdf.sampling.priors.PriorParams`) without
    the materials they are reported on.

    Stage by stage (:data:`CHOICE_GRID`: first the ``robust`` penalty and weight exponent, then
    ``gated``'s gate, then ``fit``'s Fresnel rise and lobes), every candidate is scored by the
    median over materials of the mean cosine error over trials of that option, and the lowest
    is kept. The materials scored are

    * ``on="split"`` -- the *choice half* of the targets (:func:`choice_split`: even positions
      of the target order); report on the other half (and on all, saying so);
    * ``on="in-database"`` -- the dictionary itself, leave-one-out (every material recovered
      from the others): no target is looked at;
    * ``on="cluster"`` -- the dictionary itself, leave-one-cluster-out
      (:func:`leave_one_cluster_out`: every material recovered without its cluster), the
      in-library stand-in for materials from elsewhere (e.g. ``grid=SAFE_CHOICE_GRID``).

    For ``safe`` (made to be never worse than predicting zero) the candidates are ranked by
    the share of trials worse than zero first and the median second; with ``on="cluster"``
    the same candidates also run in-database (leave-one-out over the dictionary, same draws)
    and :func:`choose_safe_candidate` picks: within :data:`SAFE_TOLERANCE` of never worse
    than zero leave-one-cluster-out, the lowest in-database median.

    The draws use their own ``seed`` (default 1; the reported runs use 0), so not even the
    sample positions are shared with the runs that are reported.

    Parameters
    ----------
    ts : TransferSetup
    on : {"split", "in-database", "cluster"}
    method, n_samples, trials, fit_space, alpha
        As in :func:`cross_library` (the options are made for univariate samples).
    seed : int
    grid : tuple
        Stages ``(option, {field: candidates})``.
    progress : bool
    start : PriorParams, optional
        The parameters the first stage starts from (default :class:`PriorParams`).
    clusters : sequence of str, optional
        ``on="cluster"``: one label per dictionary material (default
        :func:`uvbrdf.sampling.clusters.library_clusters`).

    Returns
    -------
    params : PriorParams
    report : dict
        ``on``, the materials used, and per stage each candidate's score.

    Examples
    --------
    >>> from uvbrdf.brdf.models import CookTorrance
    >>> g = Grid(16, 8, 8)
    >>> th, td, pd = g.angles()
    >>> T = np.stack([CookTorrance(rho_d=r, F0=0.5, m=m).eval_angles(th, td, pd)
    ...               for r in (0.05, 0.2) for m in (0.1, 0.2, 0.4)]).astype(np.float32)
    >>> ts = prepare_transfer(T[::2], T[1::2], g)
    >>> pp, rep = choose_parameters(ts, trials=1, n_samples=8,
    ...                             grid=(("gated", {"gate": (1.2, 4.0)}),))
    >>> pp.gate in (1.2, 4.0), rep["on"], rep["materials"]
    (True, 'split', ['target-0', 'target-2'])
    """
    if on not in ("split", "in-database", "cluster"):
        raise UvbrdfError(f"choose_parameters: on must be 'split', 'in-database' or 'cluster', "
                          f"got {on!r}")
    labels = None
    if on == "split":
        if ts.n_targets < 2:
            raise UvbrdfError("choose_parameters: on='split' needs at least 2 targets")
        pick = choice_split(ts.n_targets)[0]
        targets, exclude, names = ts.n_atoms + pick, False, ts.target_names
    else:
        pick = np.arange(ts.n_dict)
        targets, exclude, names = pick, True, ts.dictionary_names
        if on == "cluster":
            labels = (tuple(str(c) for c in clusters) if clusters is not None else
                      library_clusters(ts.dictionary_names, ts.setup.table[:ts.n_dict],
                                       ts.grid)[0])
    chosen = PriorParams() if start is None else start
    stages = []
    for prior, fields in grid:
        keys = list(fields)
        combos = [dict(zip(keys, vals, strict=True))
                  for vals in itertools.product(*(fields[k] for k in keys))]
        cands = [PriorParams(**{**chosen.to_dict(), "members": chosen.members, **c})
                 for c in combos]
        res = _evaluate(ts, targets, exclude, methods=(method,), priors=(prior,),
                        n_samples=n_samples, trials=trials, fit_space=fit_space, alpha=alpha,
                        noise=0.0, metrics=("cosine",), baselines=False, seed=seed,
                        progress=progress, names=tuple(names[i] for i in pick),
                        label="choose-parameters", candidates=cands, clusters=labels)
        key = result_key(method, prior)
        errs = [res.errors[f"{key}@{i}"][:, :, 0] for i in range(len(cands))]
        scores = [float(np.median(e.mean(axis=1))) for e in errs]
        fails = [float((e > 1).mean()) for e in errs]
        stage: dict[str, Any] = {"option": prior, "candidates": combos, "scores": scores,
                                 "worse_than_zero": fails}
        if prior == "safe" and on == "cluster":
            home = _evaluate(ts, targets, exclude, methods=(method,), priors=(prior,),
                             n_samples=n_samples, trials=trials, fit_space=fit_space,
                             alpha=alpha, noise=0.0, metrics=("cosine",), baselines=False,
                             seed=seed, progress=progress, names=tuple(names[i] for i in pick),
                             label="choose-parameters", candidates=cands)
            stage["in_database"] = [float(np.median(home.errors[f"{key}@{i}"][:, :, 0].mean(
                axis=1))) for i in range(len(cands))]
            stage["rule"] = (f"leave-one-cluster-out worse than zero <= {SAFE_TOLERANCE:g}, "
                             "then the lowest in-database median")
            best = choose_safe_candidate(fails, stage["in_database"], scores)
        else:
            rank = [(f if prior == "safe" else 0.0, sc) for f, sc in zip(fails, scores,
                                                                         strict=True)]
            best = min(range(len(cands)), key=rank.__getitem__)
        chosen = cands[best]
        stage["chosen"] = combos[best]
        stages.append(stage)
    report = {"on": on, "method": method, "seed": int(seed), "n_samples": int(n_samples),
              "trials": int(trials), "materials": [names[i] for i in pick], "stages": stages,
              "params": chosen.to_dict()}
    return chosen, report


def recommend(result: LooResult, rows: ArrayLike, *, method: str = "univariate",
              options: tuple[str, ...] = PRIORS, metric: str = HEADLINE) -> tuple[str, float]:
    """The option with the lowest median error over the given materials (the choice half of a
    declared split: :func:`choice_split`), and that median.

    Report the chosen option on the *other* rows: it was picked on these.

    Examples
    --------
    >>> e = {"univariate": np.array([[[0.5]], [[2.0]]]),
    ...      "univariate+fit": np.array([[[0.2]], [[3.0]]])}
    >>> r = LooResult(("a", "b"), ("cosine",), e)
    >>> recommend(r, [0], options=("none", "fit"))
    ('fit', 0.2)
    """
    idx = np.asarray(rows, dtype=np.int64)
    if idx.size == 0:
        raise UvbrdfError("recommend: give at least one material row to choose on")
    k = result.metrics.index(metric)
    scores = {p: float(np.median(result.errors[result_key(method, p)][idx, :, k].mean(axis=1)))
              for p in options if result_key(method, p) in result.errors}
    if not scores:
        raise UvbrdfError(f"recommend: the result has no {method!r} rows of {options}")
    best = min(scores, key=scores.__getitem__)
    return best, scores[best]


def recommend_option(loco: LooResult, *, method: str = "univariate",
                     options: tuple[str, ...] | None = None, metric: str = HEADLINE
                     ) -> dict[str, Any]:
    """The recommended recovery option, chosen on a leave-one-cluster-out run of the dictionary.

    The declared rule: among the options run, those with the fewest trials worse than
    predicting zero (a recovery must first be safe), and among them the lowest median error.
    No target is looked at: :func:`leave_one_cluster_out` recovers every dictionary material
    without its whole cluster, the stand-in for a material the dictionary never saw.

    Returns
    -------
    dict
        ``option``, ``median``, ``worse_than_zero`` (share of trials), ``rule``, ``scores``
        (per option: median and share) and ``line`` (one sentence saying which and how).

    Examples
    --------
    >>> e = {"univariate": np.array([[[0.4], [1.5]], [[0.5], [0.6]]]),
    ...      "univariate+safe": np.array([[[0.6], [0.7]], [[0.6], [0.7]]])}
    >>> r = LooResult(("a", "b"), ("cosine",), e, config={"dictionary": "lib"})
    >>> rec = recommend_option(r)
    >>> rec["option"], rec["worse_than_zero"]
    ('safe', 0.0)
    """
    k = loco.metrics.index(metric)
    opts = PRIORS if options is None else options
    scores = {}
    for p in opts:
        key = result_key(method, p)
        if key in loco.errors:
            e = loco.errors[key][:, :, k]
            scores[p] = {"median": float(np.median(e.mean(axis=1))),
                         "worse_than_zero": float((e > 1).mean())}
    if not scores:
        raise UvbrdfError(f"recommend_option: the result has no {method!r} rows of {opts}")
    best = min(scores, key=lambda p: (scores[p]["worse_than_zero"], scores[p]["median"]))
    sc = scores[best]
    n_cl = len(set(loco.config.get("clusters", ())))
    where = loco.config.get("dictionary", "the dictionary")
    line = (f"recommended: {best} (chosen by leave-one-cluster-out inside {where}"
            + (f", {n_cl} clusters" if n_cl else "")
            + f": fewest trials worse than predicting zero ({100 * sc['worse_than_zero']:.1f} %),"
            f" then lowest median {metric} error ({sc['median']:.3f})")
    if best != "none" and "none" in scores:
        line += f"; Eq. (3) there: {scores['none']['median']:.3f} " \
                f"({100 * scores['none']['worse_than_zero']:.1f} %)"
    line += ")"
    return {"option": best, "median": sc["median"], "worse_than_zero": sc["worse_than_zero"],
            "rule": "fewest trials worse than zero, then lowest median; leave-one-cluster-out",
            "scores": scores, "line": line}


def transfer_table(results: dict[str, LooResult], metric: str = HEADLINE,
                   rows: list[str] | None = None) -> str:
    """A Markdown table: median error per row (method / prior) and column (a named result),
    with the share of trials worse than predicting zero.

    Examples
    --------
    >>> r = LooResult(("a", "b"), ("cosine",), {"univariate": np.array([[[0.5]], [[2.0]]])})
    >>> print(transfer_table({"run": r}))
    | method | run |
    |---|---|
    | univariate | 1.250 (50.0 %) |
    """
    cols = list(results)
    if rows is None:
        rows = []
        for r in results.values():
            rows += [m for m in r.methods if m not in rows]
    lines = ["| method | " + " | ".join(cols) + " |", "|---" * (1 + len(cols)) + "|"]
    for m in rows:
        cells = []
        for c in cols:
            r = results[c]
            if m not in r.errors:
                cells.append("")
                continue
            e = r.errors[m][:, :, r.metrics.index(metric)]
            cells.append(f"{np.median(e.mean(axis=1)):.3f} ({100 * (e > 1).mean():.1f} %)")
        lines.append(f"| {m} | " + " | ".join(cells) + " |")
    return "\n".join(lines)
