r"""Choosing among nested models by held-out error: the one-standard-error rule, guarded.

Given the held-out errors of nested candidates (simplest first) over the same folds,

* :func:`one_standard_error` -- the simplest candidate whose mean error is within one standard
  error of the best one's (Hastie, Tibshirani & Friedman, *The Elements of Statistical
  Learning*, 2nd ed., Sec. 7.10), never a single-fold minimum;
* :func:`paired_gain` -- the mean relative gain of a candidate over a reference across folds
  and its standard error (the folds are paired: the same photo is held out for both);
* :func:`significant_gain` -- whether that gain is real: larger than a critical multiple of its
  standard error and than a minimum share (a paired one-sided test; Dietterich 1998 for paired
  fold comparisons);
* :func:`critical_value` -- that multiple: ``z`` names the one-sided level of a normal test
  (z = 2: 2.3 %), and with few folds the paired mean difference is Student-t with folds - 1
  degrees of freedom; ``comparisons`` divides the level (the k-th step of Holm's procedure
  tests at the level divided by the k-th largest number of hypotheses not yet rejected);
* :func:`paired_p_value` -- the one-sided p-value of that paired t-test;
* :func:`holm` -- which of a family of hypotheses tested together are rejected at a
  family-wise level by Holm's step-down procedure (Holm 1979): the same guarantee as
  Bonferroni's division of the level by the family's size (the chance that any true null is
  rejected stays at most the level), but every hypothesis Bonferroni rejects is rejected and
  usually more;
* :func:`graph_procedure` -- which hypotheses a sequentially rejective graph rejects (Bretz,
  Maurer, Brannath & Posch 2009): the level is split among the hypotheses by weights, and a
  rejected hypothesis passes its share along the graph's edges; Holm's procedure,
  fixed-sequence tests (Westfall & Krishen 2001) and gatekeeping procedures (Dmitrienko &
  Tamhane 2007) are special graphs, all with the family-wise level kept;
* :func:`gatekept_regions` -- the few-photo model's region tests as a serial gatekeeping
  procedure: the whole-sample gain first, at the full level; only when it is shown, the
  regions at the full level again, each region a fixed sequence along the nested levels and
  Holm's sharing between the regions;
* :func:`choose_regions` -- the few-photo model's choice per region: the whole sample's
  level by :func:`choose_nested`, the gatekept region tests, and what a region without a gain
  of its own keeps (the baseline, or the whole sample's shown level where its own folds do not
  re-render worse with it);
* :func:`choose_nested` -- the rule used by the few-photo model: candidate 0 (the reference)
  unless others beat it significantly (by default Holm over the candidates; the caller may pass
  the outcome of Holm over a larger family, e.g. levels x regions) and by ``min_gain``; a
  candidate that re-renders held-out data no better than predicting nothing (relative error 1,
  :func:`uvbrdf.common.metrics.heldout_scaled_error`) is never chosen; among the admissible
  ones the one-standard-error rule.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np
from numpy.typing import ArrayLike, NDArray

__all__ = ["one_standard_error", "paired_gain", "significant_gain", "choose_nested",
           "critical_value", "paired_p_value", "holm", "nested_p_values", "graph_procedure",
           "gatekept_regions", "choose_regions", "RegionChoice", "ZERO_ERROR"]

#: The relative held-out error of a prediction of zero (after the scale fit): no information.
ZERO_ERROR = 1.0


def one_standard_error(mean: ArrayLike, se: ArrayLike) -> int:
    """Index of the simplest candidate with ``mean <= mean[best] + se[best]`` (0 when none is
    finite).

    Examples
    --------
    >>> one_standard_error([0.50, 0.45, 0.44], [0.02, 0.02, 0.02])
    1
    """
    mu = np.asarray(mean, np.float64)
    s = np.asarray(se, np.float64)
    ok = np.isfinite(mu)
    if not ok.any():
        return 0
    best = int(np.nanargmin(mu))
    return int(np.flatnonzero(mu <= mu[best] + np.nan_to_num(s[best]))[0])


def paired_gain(reference: ArrayLike, candidate: ArrayLike) -> tuple[float, float]:
    r"""Mean relative gain :math:`1 - \bar e_c / \bar e_r` and its standard error from the paired
    per-fold differences :math:`e_r - e_c` (divided by :math:`\bar e_r`).

    Examples
    --------
    >>> g, se = paired_gain([0.5, 0.6, 0.4], [0.4, 0.5, 0.3])
    >>> round(g, 3), round(se, 3)
    (0.2, 0.0)
    """
    r = np.asarray(reference, np.float64)
    c = np.asarray(candidate, np.float64)
    ok = np.isfinite(r) & np.isfinite(c)
    if ok.sum() < 2 or not np.mean(r[ok]) > 0:
        return float("nan"), float("nan")
    scale = float(np.mean(r[ok]))
    diff = (r[ok] - c[ok]) / scale
    return float(diff.mean()), float(diff.std(ddof=1) / np.sqrt(ok.sum()))


def critical_value(z: float, n_folds: int, comparisons: int = 1) -> float:
    """The multiple of the standard error a paired gain over ``n_folds`` folds must exceed: the
    Student-t quantile (``n_folds - 1`` degrees of freedom) at the one-sided level of a normal
    ``z``, divided among ``comparisons`` tests (module text); ``inf`` with fewer than 2 folds.

    Examples
    --------
    >>> round(critical_value(2.0, 1000), 2), round(critical_value(2.0, 9), 2)
    (2.0, 2.37)
    >>> round(critical_value(2.0, 9, comparisons=4), 2)
    3.27
    """
    from scipy.stats import norm, t

    if n_folds < 2:
        return float("inf")
    return float(t.isf(norm.sf(z) / max(1, int(comparisons)), n_folds - 1))


def significant_gain(reference: ArrayLike, candidate: ArrayLike, z: float = 2.0,
                     min_gain: float = 0.01, comparisons: int = 1) -> bool:
    """True when the candidate's paired gain over the reference exceeds
    :func:`critical_value` standard errors (level of ``z``, over the valid folds, shared by
    ``comparisons`` tests) and ``min_gain``.

    Examples
    --------
    >>> significant_gain([0.5, 0.6, 0.4, 0.5], [0.45, 0.58, 0.33, 0.46])
    True
    >>> significant_gain([0.5, 0.6, 0.4, 0.5], [0.30, 0.70, 0.45, 0.46])
    False
    """
    g, se = paired_gain(reference, candidate)
    n = int(np.sum(np.isfinite(np.asarray(reference, np.float64))
                   & np.isfinite(np.asarray(candidate, np.float64))))
    return bool(np.isfinite(g) and g > min_gain and g > critical_value(z, n, comparisons) * se)


def paired_p_value(reference: ArrayLike, candidate: ArrayLike) -> float:
    r"""One-sided p-value of the paired t-test that the candidate's gain over the reference
    (:func:`paired_gain`) is positive: :math:`P(T_{n-1} \ge g / s_g)` over the ``n`` valid
    folds (Student-t; Dietterich 1998); 1 when it cannot be computed (fewer than 2 folds), 0
    for a positive gain without spread.

    Examples
    --------
    >>> round(paired_p_value([0.5, 0.6, 0.4, 0.5], [0.45, 0.58, 0.33, 0.46]), 4)
    0.0114
    >>> paired_p_value([0.5, 0.6], [0.5, 0.6])
    1.0
    """
    from scipy.stats import t

    g, se = paired_gain(reference, candidate)
    n = int(np.sum(np.isfinite(np.asarray(reference, np.float64))
                   & np.isfinite(np.asarray(candidate, np.float64))))
    if not np.isfinite(g) or not np.isfinite(se):
        return 1.0
    if se == 0:
        return 0.0 if g > 0 else 1.0
    return float(t.sf(g / se, n - 1))


def holm(p_values: ArrayLike, alpha: float) -> NDArray[np.bool_]:
    r"""Which hypotheses of a family are rejected at family-wise level ``alpha`` by Holm's
    step-down procedure (S. Holm, *A simple sequentially rejective multiple test procedure*,
    Scand. J. Statist. 6, 65-70, 1979).

    With the m p-values sorted, :math:`p_{(1)} \le \dots \le p_{(m)}`, the hypotheses
    :math:`H_{(1)}, \dots, H_{(k)}` are rejected for the largest k with
    :math:`p_{(j)} \le \alpha / (m - j + 1)` for every :math:`j \le k`.  The chance of
    rejecting any true null hypothesis is at most ``alpha`` whatever their dependence (as with
    Bonferroni's :math:`p \le \alpha / m`, which it always includes).  Non-finite p-values
    count in the family and are never rejected.

    Examples
    --------
    The four p-values of Holm's procedure at alpha = 0.05 (Bonferroni: only 0.01):

    >>> holm([0.01, 0.04, 0.03, 0.005], 0.05).tolist()
    [True, False, False, True]
    >>> holm([0.01, 0.02, 0.03, 0.04], 0.05).tolist()
    [True, False, False, False]
    >>> holm([0.01, 0.015, 0.02, 0.04], 0.05).tolist()
    [True, True, True, True]
    """
    p = np.asarray(p_values, np.float64).ravel()
    p = np.where(np.isfinite(p), p, np.inf)
    m = p.size
    order = np.argsort(p, kind="stable")
    passed = p[order] <= alpha / (m - np.arange(m))
    k = m if passed.all() else int(np.argmin(passed))
    out = np.zeros(m, bool)
    out[order[:k]] = True
    return out.reshape(np.shape(p_values))


def graph_procedure(p_values: ArrayLike, weights: ArrayLike, transitions: ArrayLike,
                    alpha: float) -> NDArray[np.bool_]:
    r"""Which hypotheses a sequentially rejective graph rejects at family-wise level ``alpha``
    (F. Bretz, W. Maurer, W. Brannath & M. Posch, *A graphical approach to sequentially
    rejective multiple test procedures*, Statist. Med. 28, 586-604, 2009, Algorithm 1).

    Hypothesis j holds the share :math:`w_j \alpha` of the level (:math:`\sum_j w_j \le 1`);
    while some non-rejected :math:`p_j \le w_j \alpha`, :math:`H_j` is rejected, every other
    :math:`w_l` grows by :math:`w_j g_{jl}` and the edges are updated,
    :math:`g_{lk} \leftarrow (g_{lk} + g_{lj} g_{jk}) / (1 - g_{lj} g_{jl})` (0 when the
    denominator vanishes).  The rows of ``transitions`` G (m, m; zero diagonal) sum to at most
    1.  The chance of rejecting any true hypothesis is at most ``alpha`` whatever their
    dependence (a closed Bonferroni procedure), and what is rejected does not depend on the
    order of the rejections.  A single weight 1 with edges around a cycle is a fixed-sequence
    test (each hypothesis at the full level once all before it are rejected); equal weights
    and a complete graph with equal edges are Holm's procedure.

    Examples
    --------
    Fixed sequence: the second at the full level only once the first is rejected.

    >>> g = [[0, 1], [0, 0]]
    >>> graph_procedure([0.04, 0.01], [1, 0], g, 0.05).tolist()
    [True, True]
    >>> graph_procedure([0.06, 0.01], [1, 0], g, 0.05).tolist()
    [False, False]

    Holm's procedure as a graph:

    >>> graph_procedure([0.01, 0.04, 0.03, 0.005], [0.25] * 4,
    ...                 (np.ones((4, 4)) - np.eye(4)) / 3, 0.05).tolist()
    [True, False, False, True]
    """
    p = np.asarray(p_values, np.float64).ravel()
    p = np.where(np.isfinite(p), p, np.inf)
    w = np.asarray(weights, np.float64).ravel().copy()
    g = np.asarray(transitions, np.float64).copy()
    m = p.size
    if w.size != m or g.shape != (m, m):
        raise ValueError(f"graph_procedure: {m} p-values need {m} weights and an {m} x {m} "
                         f"transition matrix, got {w.size} and {g.shape}")
    np.fill_diagonal(g, 0.0)
    rejected = np.zeros(m, bool)
    while True:
        cand = np.flatnonzero(~rejected & (p <= w * alpha))
        if cand.size == 0:
            break
        j = int(cand[0])
        rejected[j] = True
        left = np.flatnonzero(~rejected)
        w[left] += w[j] * g[j, left]
        w[j] = 0.0
        # g_lk <- (g_lk + g_lj g_jk) / (1 - g_lj g_jl) between the hypotheses left
        den = 1.0 - g[:, j] * g[j, :]
        upd = (g + np.outer(g[:, j], g[j, :])) / np.where(den > 1e-12, den, np.inf)[:, None]
        g = np.zeros_like(g)
        g[np.ix_(left, left)] = upd[np.ix_(left, left)]
        np.fill_diagonal(g, 0.0)
    return rejected


def gatekept_regions(p_sample: ArrayLike, p_region: ArrayLike, alpha: float
                     ) -> tuple[bool, NDArray[np.bool_]]:
    r"""The region tests of the few-photo choice as a serial gatekeeping procedure (A.
    Dmitrienko & A. C. Tamhane, *Gatekeeping procedures with clinical trial applications*,
    Pharmaceut. Statist. 6, 171-180, 2007; the fixed-sequence principle of P. H. Westfall & A.
    Krishen, J. Statist. Plann. Inference 99, 25-40, 2001).

    ``p_sample`` (C - 1,) are the whole sample's p-values of the levels 1..C-1 against the
    baseline, ``p_region`` (R, C - 1) the same per region.  The gate is the whole-sample
    hypothesis that no level beats the baseline, rejected at ``alpha`` when Holm's procedure
    (:func:`holm`) rejects any level's; only then are the regions tested, again at the full
    ``alpha``: a graph (:func:`graph_procedure`) in which every region starts with
    :math:`\alpha / R` on its first level, a rejected level passes its share to the region's
    next level (a fixed sequence along the nested levels: a richer level is tested only once
    the simpler one has shown its gain there), and a region whose last level is rejected
    shares its level among the other regions (Holm's procedure between the regions).

    The family-wise level over the gate and all region hypotheses is ``alpha``: while the
    gate's hypothesis is true no region can be tested without its false rejection (chance at
    most ``alpha``), and once it is false the region graph alone keeps ``alpha``.

    Returns whether the gate opened and (R, C - 1) which region hypotheses are rejected.

    Examples
    --------
    >>> gate, sig = gatekept_regions([0.001, 0.2], [[0.007, 0.005], [0.3, 0.4]], 0.0228)
    >>> gate, sig.tolist()
    (True, [[True, True], [False, False]])
    >>> gatekept_regions([0.05, 0.2], [[0.001, 0.001], [0.3, 0.4]], 0.0228)[0]
    False
    """
    ps = np.asarray(p_sample, np.float64).ravel()
    pr = np.atleast_2d(np.asarray(p_region, np.float64))
    n_r, n_l = pr.shape
    out = np.zeros((n_r, n_l), bool)
    gate = bool(ps.size and holm(ps, alpha).any())
    if not gate or pr.size == 0:
        return gate, out
    m = n_r * n_l
    w = np.zeros(m)
    w[::n_l] = 1.0 / n_r
    g = np.zeros((m, m))
    for r in range(n_r):
        for lv in range(n_l - 1):
            g[r * n_l + lv, r * n_l + lv + 1] = 1.0
        if n_r > 1:
            last = r * n_l + n_l - 1
            for r2 in range(n_r):
                if r2 != r:
                    g[last, r2 * n_l] = 1.0 / (n_r - 1)
    return gate, graph_procedure(pr.ravel(), w, g, alpha).reshape(n_r, n_l)


def nested_p_values(errors: ArrayLike) -> NDArray[np.float64]:
    """The :func:`paired_p_value` of every candidate 1..C-1 over candidate 0 from held-out
    errors (C, folds).

    Examples
    --------
    >>> nested_p_values([[0.5, 0.6, 0.4, 0.5], [0.45, 0.5, 0.33, 0.47]]).round(4).tolist()
    [0.0124]
    """
    err = np.asarray(errors, np.float64)
    return np.array([paired_p_value(err[0], err[c]) for c in range(1, err.shape[0])])


def choose_nested(errors: ArrayLike, z: float = 2.0, min_gain: float = 0.01,
                  significant: ArrayLike | None = None) -> tuple[int, NDArray[np.bool_]]:
    """The chosen candidate of nested ones from their held-out errors (C, folds), and which were
    admissible (module text).  ``significant`` (C - 1 booleans) says which candidates beat the
    reference in a test of a larger family (e.g. :func:`holm` over levels x regions); by
    default :func:`holm` over these C - 1 candidates at the one-sided normal level of ``z``.

    Examples
    --------
    >>> e = [[0.50, 0.52, 0.48, 0.51], [0.40, 0.41, 0.39, 0.42], [1.0, 1.0, 1.0, 1.0]]
    >>> choose_nested(e)[0]
    1
    >>> choose_nested([[0.5, 0.5, 0.5], [0.99, 1.0, 1.0]])[0]    # a wins-by-nothing level
    0
    >>> choose_nested(e, significant=[False, False])[0]           # lost in a larger family
    0
    """
    from scipy.stats import norm

    err = np.asarray(errors, np.float64)
    n_c, n_f = err.shape
    if significant is None:
        sig = holm(nested_p_values(err), float(norm.sf(z)))
    else:
        sig = np.asarray(significant, bool).ravel()
        if sig.size != n_c - 1:
            raise ValueError(f"choose_nested: significant needs {n_c - 1} entries, got "
                             f"{sig.size}")
    mean = np.nanmean(err, 1) if n_f else np.full(n_c, np.nan)
    se = (np.nanstd(err, 1, ddof=1) / np.sqrt(n_f)) if n_f > 1 else np.zeros(n_c)
    ok = np.zeros(n_c, bool)
    ok[0] = True
    for c in range(1, n_c):
        g = paired_gain(err[0], err[c])[0]
        ok[c] = bool(sig[c - 1] and np.isfinite(mean[c]) and mean[c] + se[c] < ZERO_ERROR
                     and np.isfinite(g) and g > min_gain)
    masked = np.where(ok, mean, np.nan)
    return one_standard_error(masked, np.where(ok, se, np.nan)), ok


@dataclass
class RegionChoice:
    """What :func:`choose_regions` decided: ``sample`` the whole sample's candidate and
    ``sample_admissible`` (C,) which were admissible for it; ``gate`` whether the whole
    sample's gain was shown; ``p_sample`` (C - 1,), ``p_region`` (R, C - 1) the p-values and
    ``significant`` (R, C - 1) the gatekept rejections; ``regions`` (R,) the candidate per
    region, ``admissible`` (R, C) each region's own admissible ones and ``inherited`` (R,)
    where a region took the whole sample's candidate without a gain of its own."""

    sample: int
    sample_admissible: NDArray[np.bool_]
    gate: bool
    p_sample: NDArray[np.float64]
    p_region: NDArray[np.float64]
    significant: NDArray[np.bool_]
    regions: NDArray[np.int64]
    admissible: NDArray[np.bool_]
    inherited: NDArray[np.bool_]


def choose_regions(errors: ArrayLike, region_errors: ArrayLike, z: float = 2.0,
                   min_gain: float = 0.01, default: str = "baseline") -> RegionChoice:
    """The candidate per region from held-out errors of the whole sample (C, folds) and of each
    region (C, folds, R): the whole sample's by :func:`choose_nested`; the regions' tests by
    :func:`gatekept_regions` at the one-sided normal level of ``z``, and per region
    :func:`choose_nested` with those rejections.  A region with no admissible candidate of its
    own keeps candidate 0 (``default="baseline"``) or, with ``default="sample"``, the whole
    sample's when the gate opened and the region's own mean held-out error with it is below its
    error with candidate 0 (the shown gain of the sample applies where the region's own folds
    do not speak against it; a region with fewer than two finite folds keeps candidate 0).

    Examples
    --------
    Region 0 shows its own gain; region 1 gains too little to be significant on its own; region
    2 re-renders worse with the richer candidate:

    >>> f = np.linspace(0, 0.02, 9)
    >>> reg = np.stack([np.stack([0.50 + f, 0.40 + f]),
    ...                 np.stack([0.50 + f, 0.49 + f[::-1]]),
    ...                 np.stack([0.40 + f, 0.42 + f[::-1]])], -1)
    >>> whole = reg.mean(-1)
    >>> choose_regions(whole, reg).regions.tolist()
    [1, 0, 0]
    >>> choose_regions(whole, reg, default="sample").regions.tolist()
    [1, 1, 0]
    """
    from scipy.stats import norm

    if default not in ("baseline", "sample"):
        raise ValueError(f"choose_regions: default must be 'baseline' or 'sample', got "
                         f"{default!r}")
    err = np.asarray(errors, np.float64)
    er = np.asarray(region_errors, np.float64)
    n_c, n_f, n_r = er.shape
    p_s = nested_p_values(err) if n_f > 1 else np.ones(n_c - 1)
    ci_s, ok_s = choose_nested(err, z, min_gain, holm(p_s, float(norm.sf(z))))
    p_r = np.ones((n_r, n_c - 1))
    seen = np.isfinite(er[0]).sum(0) >= 2
    for r in np.flatnonzero(seen):
        p_r[r] = nested_p_values(er[:, :, r])
    gate, sig = gatekept_regions(p_s, p_r, float(norm.sf(z)))
    pick = np.zeros(n_r, np.int64)
    ok = np.zeros((n_r, n_c), bool)
    inherited = np.zeros(n_r, bool)
    for r in np.flatnonzero(seen):
        ci_r, ok[r] = choose_nested(er[:, :, r], z, min_gain, sig[r])
        if (ci_r == 0 and default == "sample" and gate and ci_s > 0
                and np.nanmean(er[ci_s, :, r]) < np.nanmean(er[0, :, r])):
            ci_r, inherited[r] = ci_s, True
        pick[r] = ci_r
    return RegionChoice(ci_s, ok_s, gate, p_s, p_r, sig, pick, ok, inherited)
