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
* :func:`choose_nested` -- the rule used by the few-photo model: candidate 0 (the reference)
  unless others beat it significantly (by default Holm over the candidates; the caller may pass
  the outcome of Holm over a larger family, e.g. levels x regions) and by ``min_gain``; a
  candidate that re-renders held-out data no better than predicting nothing (relative error 1,
  :func:`uvbrdf.common.metrics.heldout_scaled_error`) is never chosen; among the admissible
  ones the one-standard-error rule.
"""

from __future__ import annotations

import numpy as np
from numpy.typing import ArrayLike, NDArray

__all__ = ["one_standard_error", "paired_gain", "significant_gain", "choose_nested",
           "critical_value", "paired_p_value", "holm", "nested_p_values", "ZERO_ERROR"]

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
