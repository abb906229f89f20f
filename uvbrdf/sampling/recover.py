r"""Dictionary-based BRDF recovery from sparse samples: Eq. (3) of Hui et al. (2017), Sec. 3.2.

A BRDF is modelled as a non-negative combination of measured materials (the dictionary
:math:`D = [\rho_1, \ldots, \rho_M]`), :math:`\rho = D\mathbf c,\ \mathbf c \ge 0`, and the
abundances are estimated from samples :math:`y_i = S_i\rho + \eta` by

.. math::
    \widehat{\mathbf c} = \operatorname*{arg\,min}_{\mathbf c \ge 0}
        \sum_i \lVert y_i - S_i D \mathbf c\rVert_2^2 + \lambda \lVert \mathbf c\rVert_1 .
    \tag{3}

For :math:`\mathbf c \ge 0` the :math:`\ell_1` term is *linear*, :math:`\lambda \mathbf 1^\top
\mathbf c`, so Eq. (3) is the convex quadratic programme

.. math::
    \min_{\mathbf c \ge 0}\ \mathbf c^\top G \mathbf c - 2 \mathbf f^\top \mathbf c,\qquad
    G = A^\top A,\quad \mathbf f = A^\top y - \tfrac{\lambda}{2}\mathbf 1,\quad A = S D,

which :func:`uvbrdf.common.nnls.nnls_l1` solves *exactly* (to round-off) with the active-set
method of Lawson & Hanson (1974), "Solving Least Squares Problems", Ch. 23, written on the Gram
form and run in lock-step over a batch of independent problems (materials x trials x RGB
channels), so one call solves thousands of small systems with a few dozen vectorised iterations.
A tiny ridge (``ridge`` x each atom's own :math:`G_{jj}`, so it is invariant to the atoms'
scales) makes every sub-problem non-singular when the number of atoms exceeds the number of
samples; it changes the objective by a relative ~1e-10.

Recovery is per RGB channel (each channel has its own abundances), as in Hui et al. (2016).
The penalty :math:`\lambda` follows the scale-free rule of :func:`lambda_rule`,
:math:`\lambda = \alpha\,\lVert y\rVert\,\bar a` with :math:`\bar a` the RMS column norm of
:math:`A`, so :math:`\alpha` is dimensionless: the data term and the penalty then both scale as
:math:`\lVert y\rVert^2`.  :mod:`uvbrdf.sampling.loo` chooses :math:`\alpha` by cross-validation
over the
training materials.

Any dictionary works: a table ``(M, grid.size, 3)`` on a stated :class:`~uvbrdf.brdf.grid.Grid`
(negative = unmeasured) -- a built-in library, a user's own measured materials or another
database -- together with a :class:`~uvbrdf.sampling.operators.Samples` operator on the same grid::

    from uvbrdf import recover, sampling
    S = sampling.univariate(grid, 20, rng=np.random.default_rng(0))
    y = sampling.measure(my_material_table, S)          # (20, 3) measurements
    fit = recover.recover(S, y, my_dictionary_table)     # abundances per channel
    rho_hat = recover.reconstruct(fit.coef, my_dictionary_table)
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np
from numpy.typing import ArrayLike, NDArray

from uvbrdf.common.nnls import nnls_l1
from uvbrdf.errors import UvbrdfError
from uvbrdf.sampling.penalty import lambda_rule
from uvbrdf.sampling.priors import (
    PRIORS,
    PriorParams,
    analytic_atoms,
    line_norms,
    seen_norms,
    solve_prior,
    uses_analytic,
)
from uvbrdf.sampling.samples import Samples, bin_cosines, design_matrix

__all__ = ["FIT_SPACES", "fit_weights", "Recovery", "recover", "reconstruct", "objective"]

Array = NDArray[np.float64]


def objective(A: ArrayLike, y: ArrayLike, c: ArrayLike, lam: ArrayLike = 0.0) -> Array:
    r"""Value of Eq. (3), :math:`\lVert y - Ac\rVert^2 + \lambda^\top c`, per problem.

    Examples
    --------
    >>> float(objective([[1.0, 0.0]], [2.0], [1.0, 5.0], lam=0.5))
    4.0
    """
    A, y, c = (np.asarray(a, dtype=np.float64) for a in (A, y, c))
    r = y - np.einsum("...kn,...n->...k", A, c)
    lam = np.asarray(lam, dtype=np.float64)
    pen = (lam * c).sum(-1) if lam.ndim and lam.shape[-1] == c.shape[-1] else lam * c.sum(-1)
    return (r**2).sum(-1) + pen


#: Norms the data term of Eq. (3) can be measured in (see :func:`fit_weights`).
FIT_SPACES: tuple[str, ...] = ("plain", "cosine", "log")


def fit_weights(samples: Samples, y: ArrayLike, space: str = "plain") -> Array:
    r"""Per-sample, per-channel weights :math:`\omega` of the data term
    :math:`\sum_i \omega_i^2 (y_i - S_i D c)^2` of Eq. (3) in a chosen space.

    * ``plain`` -- :math:`\omega = 1`: Eq. (3) as written.
    * ``cosine`` -- :math:`\omega = \cos	heta_i\cos	heta_o` of each sample: a least-squares
      fit of reflected radiance, so grazing samples (huge BRDF values, tiny radiance) no longer
      dominate the fit.
    * ``log`` -- :math:`\omega = \kappa / (1 + \kappa y)` with :math:`\kappa =
      \cos	heta_i\cos	heta_o`: the first-order (Gauss-Newton) linearisation of the log-space
      residual :math:`\ln(1+\kappa y) - \ln(1+\kappa\,S D c)` at the measurements, i.e. a
      relative error for bright samples (specular peaks) and a cosine-weighted one for dark
      samples; the problem stays an exact NNLS.

    Parameters
    ----------
    samples : Samples
    y : array_like, (..., K, 3)
        Measurements (negative values are treated as 0 in the log weights).
    space : {"plain", "cosine", "log"}

    Returns
    -------
    ndarray, (..., K, 3)

    Examples
    --------
    >>> from uvbrdf.brdf.grid import Grid
    >>> from uvbrdf.sampling.samples import at_angles
    >>> S = at_angles(Grid(8, 4, 4), [0.0], [0.0], [0.0])
    >>> fit_weights(S, [[3.0, 1.0, 0.0]], "log")
    array([[0.25, 0.5 , 1.  ]])
    """
    y = np.asarray(y, dtype=np.float64)
    if y.shape[:-1] != samples.theta_h.shape:
        raise UvbrdfError(f"fit_weights: y has shape {y.shape}, expected "
                          f"{samples.theta_h.shape + (3,)}")
    if space == "plain":
        return np.ones_like(y)
    k = samples.cosine_weights()[..., None]
    if space == "cosine":
        return np.broadcast_to(k, y.shape).copy()
    if space == "log":
        return k / (1.0 + k * np.maximum(y, 0.0))
    raise UvbrdfError(f"fit_weights: space must be one of {FIT_SPACES}, got {space!r}")


@dataclass(frozen=True)
class Recovery:
    """Result of :func:`recover`: abundances per RGB channel and the penalties used.

    Attributes
    ----------
    coef : ndarray, (..., n_atoms, 3)
        Non-negative abundances :math:`\\hat c` per channel (the dictionary's atoms, then the
        analytic atoms when the prior appends them).
    lam : ndarray, (..., 3)
        The penalty :math:`\\lambda` of each channel.
    prior : str
        The recovery option used (:data:`uvbrdf.sampling.priors.PRIORS`).
    atoms : ndarray, (n_analytic, grid.size, 3), optional
        The analytic atoms appended to the dictionary (None for Eq. (3)).
    """

    coef: Array
    lam: Array
    prior: str = "none"
    atoms: NDArray[np.float32] | None = None

    def table(self, dictionary: ArrayLike) -> NDArray[np.float32]:
        """The recovered BRDF table :math:`\\hat\\rho` (..., grid.size, 3), analytic atoms
        included."""
        D = np.asarray(dictionary, dtype=np.float32)
        if self.atoms is not None:
            D = np.concatenate([np.maximum(D, 0.0), self.atoms])
        return reconstruct(self.coef, D)


def recover(samples: Samples, y: ArrayLike, dictionary: ArrayLike, *, alpha: float = 1e-3,
            lam: ArrayLike | None = None, space: str = "plain",
            sample_weights: ArrayLike | None = None,
            atom_weights: ArrayLike | None = None,
            allowed: ArrayLike | None = None, prior: str = "none",
            params: PriorParams | None = None) -> Recovery:
    r"""Recover abundances from measurements ``y = S rho`` with Eq. (3), per RGB channel.

    Parameters
    ----------
    samples : Samples
        The sampling operator (any batch shape ``(...)``, K samples) on the dictionary's grid.
    y : array_like, (..., K, 3)
        Measurements (e.g. from :func:`uvbrdf.sampling.operators.measure`).
    dictionary : array_like, (n_atoms, grid.size, 3)
        The dictionary table (negative = unmeasured; such cells count as 0).
    alpha : float
        Dimensionless penalty of :func:`lambda_rule` (ignored when ``lam`` is given).
    lam : array_like, broadcastable to (..., 3), optional
        Explicit penalties per problem and channel.
    space : {"plain", "cosine", "log"}
        Norm of the data term (:func:`fit_weights`); ignored when ``sample_weights`` is given.
    sample_weights : array_like, (..., K) or (..., K, 3), optional
        Explicit per-sample weights: recovery in the norm
        :math:`\sum_i w_i^2 (y_i - S_i D c)^2`.
    atom_weights : array_like, (n_atoms,) or (n_atoms, 3), optional
        Weights of the l1 norm (e.g. atom norms: equivalent to normalising the atoms).
    allowed : array_like of bool, (n_atoms,) or (..., n_atoms), optional
        Atoms that may be used (e.g. all but the material being recovered, without copying
        the table); the penalty rule then uses the allowed columns only.
    prior : str
        Recovery option of :data:`uvbrdf.sampling.priors.PRIORS`: ``"none"`` is Eq. (3) as
        written (the default, the paper's reference, and the best inside the dictionary's
        database); for a material that may come from anywhere, ``"safe"`` (the energy-capped
        mean of Eq. 3, ``"fit"`` and ``"robust"``, checked on its own samples), the option
        :func:`uvbrdf.sampling.transfer.recommend_option` picks by leave-one-cluster-out and
        ``uvbrdf recover`` uses; ``"robust"`` (dictionary + physically based microfacet atoms,
        l1 weighted by each atom's unseen energy) or ``"fit"`` (a log-space microfacet fit)
        when a declared set of such materials has chosen them (chapter 02, "transfer").
        With analytic atoms the coefficients cover them too: use :meth:`Recovery.table`.
    params : PriorParams, optional
        Parameters of the options (:class:`uvbrdf.sampling.priors.PriorParams`; default its
        defaults); ignored by ``"none"``.

    Returns
    -------
    Recovery

    Examples
    --------
    >>> from uvbrdf.brdf.grid import Grid
    >>> from uvbrdf.sampling.operators import univariate
    >>> from uvbrdf.sampling.samples import measure
    >>> g = Grid(8, 2, 2)
    >>> D = np.random.default_rng(1).uniform(0.1, 1.0, (3, g.size, 3)).astype(np.float32)
    >>> S = univariate(g, 6, rng=np.random.default_rng(0))
    >>> fit = recover(S, measure(0.5 * D[0] + 0.2 * D[2], S), D, alpha=0.0)
    >>> np.round(fit.coef[:, 0], 4)
    array([0.5, 0. , 0.2])
    >>> rob = recover(S, measure(D[1], S), D, prior="robust")
    >>> rob.coef.shape, rob.table(D).shape             # 3 atoms + 21 analytic ones
    ((24, 3), (32, 3))
    """
    if prior not in PRIORS:
        raise UvbrdfError(f"recover: prior must be one of {PRIORS}, got {prior!r}")
    if prior != "none":
        return _recover_prior(samples, y, dictionary, alpha=alpha, space=space,
                              sample_weights=sample_weights, atom_weights=atom_weights,
                              allowed=allowed, prior=prior, params=params)
    A = design_matrix(dictionary, samples)          # (..., K, n, 3)
    y = np.asarray(y, dtype=np.float64)
    if y.shape != A.shape[:-2] + (3,):
        raise UvbrdfError(f"recover: y has shape {y.shape}, expected {A.shape[:-2] + (3,)} "
                          "(the samples' batch shape, K samples, 3 channels)")
    A = np.moveaxis(A, -1, -3)                      # (..., 3, K, n)
    yc = np.moveaxis(y, -1, -2)                     # (..., 3, K)
    if sample_weights is None:
        w = fit_weights(samples, y, space)
    else:
        w = np.asarray(sample_weights, dtype=np.float64)
        if w.shape == y.shape[:-1]:
            w = np.broadcast_to(w[..., None], y.shape)
    w = np.moveaxis(w, -1, -2)                      # (..., 3, K)
    A = A * w[..., None]
    yc = yc * w
    al = None
    if allowed is not None:
        al = np.asarray(allowed, bool)
        if al.shape[-1] != A.shape[-1]:
            raise UvbrdfError(f"recover: allowed has {al.shape[-1]} atoms, the dictionary "
                              f"{A.shape[-1]}")
        al = np.broadcast_to(al[..., None, :], A.shape[:-2] + (A.shape[-1],))
    if lam is None:
        lam_c = lambda_rule(A, yc, alpha, allowed=al)
    else:
        lam_c = np.broadcast_to(np.asarray(lam, dtype=np.float64), y.shape[:-2] + (3,))
    lam_full = lam_c[..., None]
    if atom_weights is not None:
        aw = np.asarray(atom_weights, dtype=np.float64)
        aw = aw.T if aw.ndim == 2 else aw[None, :]
        lam_full = lam_full * aw
    c = nnls_l1(A, yc, lam_full, allowed=al)        # (..., 3, n)
    return Recovery(coef=np.moveaxis(c, -2, -1), lam=np.asarray(lam_c))


def _recover_prior(samples: Samples, y: ArrayLike, dictionary: ArrayLike, *, alpha: float,
                   space: str, sample_weights: ArrayLike | None,
                   atom_weights: ArrayLike | None, allowed: ArrayLike | None,
                   prior: str, params: PriorParams | None = None) -> Recovery:
    """:func:`recover` under a prior of :mod:`uvbrdf.sampling.priors`."""
    D = np.maximum(np.asarray(dictionary, dtype=np.float32), 0.0)
    grid = samples.grid
    if D.ndim != 3 or D.shape[1:] != (grid.size, 3):
        raise UvbrdfError(f"recover: dictionary has shape {D.shape}, expected (M, {grid.size}, "
                          f"3) on grid {grid.shape}")
    nd = D.shape[0]
    An = analytic_atoms(grid)[1] if uses_analytic(prior) else None
    full = D if An is None else np.concatenate([D, An])
    A = design_matrix(full, samples)                # (..., K, n, 3)
    y = np.asarray(y, dtype=np.float64)
    if y.shape != A.shape[:-2] + (3,):
        raise UvbrdfError(f"recover: y has shape {y.shape}, expected {A.shape[:-2] + (3,)}")
    if sample_weights is None:
        w = fit_weights(samples, y, space)
    else:
        w = np.asarray(sample_weights, dtype=np.float64)
        if w.shape == y.shape[:-1]:
            w = np.broadcast_to(w[..., None], y.shape)
    raw = (np.moveaxis(A, -1, -3), np.moveaxis(y, -1, -2), samples.cosine_weights())
    A = np.moveaxis(A * w[..., None, :], -1, -3)    # (..., 3, K, n)
    yc = np.moveaxis(y * w, -1, -2)                 # (..., 3, K)
    n = full.shape[0]
    al = np.ones(n, bool)
    if allowed is not None:
        a0 = np.asarray(allowed, bool)
        if a0.shape[-1] != nd:
            raise UvbrdfError(f"recover: allowed has {a0.shape[-1]} atoms, the dictionary {nd}")
        al = np.concatenate([a0, np.ones(a0.shape[:-1] + (n - nd,), bool)], axis=-1)
    al = np.broadcast_to(al[..., None, :], A.shape[:-2] + (n,))
    aw = None
    if atom_weights is not None:
        aw = np.asarray(atom_weights, dtype=np.float64)
        aw = aw.T if aw.ndim == 2 else np.broadcast_to(aw[None, :], (3, nd))
        aw = np.concatenate([aw, np.ones((3, n - nd))], axis=1)
    ci, co = bin_cosines(grid)
    cw = np.where(grid.above_horizon(), ci * co, 0.0)
    lines = line_norms(full, grid, cw)              # (n, L, 3)
    whole = np.sqrt(lines.sum(axis=1)).T            # (3, n)
    seen = seen_norms(samples, lines)
    G = None
    if prior in ("gated", "select", "safe"):
        X = full.astype(np.float64) * cw[None, :, None]
        G = np.einsum("ikc,jkc->cij", X, X)
    pp = PriorParams() if params is None else params
    c = solve_prior(A, yc, prior, alpha=alpha, allowed=al, n_dict=nd, seen=seen, whole=whole,
                    energy_gram=G, atom_weights=aw, params=pp, raw=raw)
    a_used = {"analytic": 0.0, "fit": 0.0, "unseen-energy": pp.robust_alpha,
              "robust": pp.robust_alpha}.get(prior, alpha)
    lam = lambda_rule(A, yc, a_used, allowed=al)    # the base penalty (before atom weights)
    return Recovery(coef=np.moveaxis(c, -2, -1), lam=np.asarray(lam), prior=prior, atoms=An)


def reconstruct(coef: ArrayLike, dictionary: ArrayLike) -> NDArray[np.float32]:
    r"""The recovered BRDF table :math:`\hat\rho = D\hat c`, per channel.

    Parameters
    ----------
    coef : array_like, (..., n_atoms, 3)
    dictionary : array_like, (n_atoms, N, 3); negative (unmeasured) cells count as 0.

    Returns
    -------
    ndarray, (..., N, 3), float32

    Examples
    --------
    >>> D = np.array([[[1.0, 2.0, 3.0]], [[-1.0, 1.0, 1.0]]])   # 2 atoms, 1 bin
    >>> reconstruct(np.array([[2.0, 1.0, 0.0], [1.0, 1.0, 1.0]]), D)   # coef (atoms, 3)
    array([[2., 3., 1.]], dtype=float32)
    """
    D = np.maximum(np.asarray(dictionary, dtype=np.float32), 0.0)
    c = np.asarray(coef, dtype=np.float32)
    if c.shape[-2] != D.shape[0]:
        raise UvbrdfError(f"reconstruct: {c.shape[-2]} coefficients for {D.shape[0]} atoms (a "
                          "recovery with analytic atoms: use Recovery.table(dictionary))")
    return np.einsum("mnc,...mc->...nc", D, c)
