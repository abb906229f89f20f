r"""The scale-free penalty of Eq. (3) of Hui et al. (2017): one dimensionless alpha for any
material, albedo and sample count.

Shared by :mod:`uvbrdf.sampling.recover` (Eq. 3 as written) and :mod:`uvbrdf.sampling.priors`
(the recovery options), which both solve Eq. (3) with :math:`\lambda = \alpha\,\lVert y
\rVert\,\bar a`.
"""

from __future__ import annotations

import numpy as np
from numpy.typing import ArrayLike, NDArray

__all__ = ["lambda_rule"]

Array = NDArray[np.float64]


def lambda_rule(A: ArrayLike, y: ArrayLike, alpha: ArrayLike, *,
                allowed: ArrayLike | None = None) -> Array:
    r"""The scale-free penalty :math:`\lambda = \alpha\,\lVert y\rVert_2\,\bar a`.

    :math:`\bar a` is the RMS norm of the (allowed) columns of :math:`A`. With this choice the
    penalty and the data term of Eq. (3) both scale as :math:`\lVert y\rVert^2`, so one
    dimensionless :math:`\alpha` fits materials of any albedo and any sample count.

    Parameters
    ----------
    A : array_like, (..., K, n)
    y : array_like, (..., K)
    alpha : float or array_like broadcastable to (...)
    allowed : array_like of bool, (..., n), optional

    Returns
    -------
    lam : ndarray, (...)

    Examples
    --------
    >>> float(lambda_rule(np.eye(2) * 3.0, [3.0, 4.0], 0.1))
    1.5
    """
    A = np.asarray(A, dtype=np.float64)
    y = np.asarray(y, dtype=np.float64)
    col2 = np.einsum("...kn,...kn->...n", A, A)
    if allowed is None:
        rms = np.sqrt(col2.mean(-1))
    else:
        al = np.broadcast_to(np.asarray(allowed, bool), col2.shape)
        rms = np.sqrt((col2 * al).sum(-1) / np.maximum(al.sum(-1), 1))
    return np.asarray(alpha, dtype=np.float64) * np.linalg.norm(y, axis=-1) * rms
