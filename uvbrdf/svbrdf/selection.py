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
  degrees of freedom; when ``comparisons`` candidates are tested on the same folds the level
  is divided among them (Bonferroni), so the chance that any spurious one is kept stays at it;
* :func:`choose_nested` -- the rule used by the few-photo model: candidate 0 (the reference)
  unless others beat it significantly; a candidate that re-renders held-out data no better than
  predicting nothing (relative error 1, :func:`uvbrdf.common.metrics.heldout_scaled_error`) is
  never chosen; among the admissible ones the one-standard-error rule.
"""

from __future__ import annotations

import numpy as np
from numpy.typing import ArrayLike, NDArray

__all__ = ["one_standard_error", "paired_gain", "significant_gain", "choose_nested",
           "critical_value", "ZERO_ERROR"]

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


def choose_nested(errors: ArrayLike, z: float = 2.0, min_gain: float = 0.01,
                  comparisons: int | None = None) -> tuple[int, NDArray[np.bool_]]:
    """The chosen candidate of nested ones from their held-out errors (C, folds), and which were
    admissible (module text); the significance level is shared by ``comparisons`` tests
    (default: the C - 1 candidates above the reference).

    Examples
    --------
    >>> e = [[0.50, 0.52, 0.48, 0.51], [0.40, 0.41, 0.39, 0.42], [1.0, 1.0, 1.0, 1.0]]
    >>> choose_nested(e)[0]
    1
    >>> choose_nested([[0.5, 0.5, 0.5], [0.99, 1.0, 1.0]])[0]    # a wins-by-nothing level
    0
    """
    err = np.asarray(errors, np.float64)
    n_c, n_f = err.shape
    mean = np.nanmean(err, 1) if n_f else np.full(n_c, np.nan)
    se = (np.nanstd(err, 1, ddof=1) / np.sqrt(n_f)) if n_f > 1 else np.zeros(n_c)
    ok = np.zeros(n_c, bool)
    ok[0] = True
    for c in range(1, n_c):
        ok[c] = bool(np.isfinite(mean[c]) and mean[c] + se[c] < ZERO_ERROR
                     and significant_gain(err[0], err[c], z, min_gain,
                                          n_c - 1 if comparisons is None else comparisons))
    masked = np.where(ok, mean, np.nan)
    return one_standard_error(masked, np.where(ok, se, np.nan)), ok
