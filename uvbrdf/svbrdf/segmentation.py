"""Spatially coherent segmentation of per-pixel features into a few materials.

K-means (Lloyd 1982) with k-means++ seeding (Arthur & Vassilvitskii 2007) on features smoothed
over neighbours, each at its own scale (a noisy feature more, a well-determined one less, so that
the smoothing reduces the noise without blurring thin materials into their neighbours), then a
3 x 3 majority filter, so that neighbours share a material unless the data differ.  Pixels
whose features are not trusted (``trusted`` False: e.g. seen validly by fewer than two photos)
take no part in the clustering and get the label of the nearest trusted pixel.
"""

from __future__ import annotations

from collections.abc import Sequence

import numpy as np
from numpy.typing import NDArray

__all__ = ["segment_features", "nearest_trusted", "majority_filter"]


def nearest_trusted(trusted: NDArray[np.bool_]) -> NDArray[np.int64]:
    """(H, W) flat index of the nearest trusted pixel of every pixel (itself when trusted;
    identity when no pixel is trusted).

    Examples
    --------
    >>> t = np.array([[True, False, False]])
    >>> nearest_trusted(t).tolist()
    [[0, 0, 0]]
    """
    from scipy.ndimage import distance_transform_edt

    h, w = trusted.shape
    if trusted.all() or not trusted.any():
        return np.arange(h * w).reshape(h, w)
    _, (ri, ci) = distance_transform_edt(~trusted, return_indices=True)
    return (ri * w + ci).astype(np.int64)


def segment_features(feat: NDArray, shape: tuple[int, int], k: int,
                     sigma: float | Sequence[float], seed: int,
                     trusted: NDArray[np.bool_] | None = None) -> NDArray[np.int64]:
    """Labels (P,) in 0..k-1 of per-pixel features (P, F) on an (H, W) grid (module text),
    each feature smoothed with its own Gaussian ``sigma`` (px; one for all, or one per
    feature: a feature that every photo determines needs less smoothing than one that only the
    photos with a highlight near the pixel determine, and more blurs thin materials into their
    neighbours).

    Examples
    --------
    >>> f = np.zeros((16, 1))
    >>> f[8:] = 1.0
    >>> segment_features(f, (4, 4), 2, 0.5, 0).reshape(4, 4)[[0, 3], 0].tolist() in ([0, 1],
    ...                                                                               [1, 0])
    True
    >>> f = np.zeros((64, 2))
    >>> f[:, 0] = np.tile([0.0, 0.0, 0.0, 1.0, 1.0, 0.0, 0.0, 0.0], 8)  # a 2-px line
    >>> f[:, 1] = np.random.default_rng(0).normal(size=64)              # a noisy feature
    >>> lab = segment_features(f, (8, 8), 2, [0.3, 3.0], 0).reshape(8, 8)
    >>> bool(np.all(lab[:, 3] != lab[:, 1]))      # the line kept: its feature barely smoothed
    True
    >>> lab = segment_features(f, (8, 8), 2, 3.0, 0).reshape(8, 8)
    >>> bool(np.all(lab[:, 3] != lab[:, 1]))      # smoothed as much as the noise: lost
    False
    """
    from scipy.ndimage import gaussian_filter

    h, w = shape
    f: NDArray[np.float64] = np.asarray(feat, np.float64).reshape(h * w, -1).copy()
    if trusted is not None:
        f = f[nearest_trusted(trusted.reshape(h, w)).ravel()]
    f = f.reshape(h, w, -1)
    sig = np.broadcast_to(np.asarray(sigma, np.float64), f.shape[-1:])
    f = np.stack([gaussian_filter(f[..., i], sig[i], mode="nearest") if sig[i] > 0 else f[..., i]
                  for i in range(f.shape[-1])], -1).reshape(h * w, -1)
    f = (f - f.mean(0)) / (f.std(0) + 1e-9)
    rng = np.random.default_rng(seed)
    k = max(1, min(k, h * w))
    cent = [f[rng.integers(len(f))]]
    for _ in range(1, k):
        d2 = np.min([np.sum((f - c) ** 2, 1) for c in cent], 0)
        cent.append(f[rng.choice(len(f), p=d2 / d2.sum())] if d2.sum() > 0 else f[0])
    c = np.array(cent)
    lab = np.zeros(len(f), np.int64)
    for _ in range(15):
        d2 = (f**2).sum(1)[:, None] - 2 * f @ c.T + (c**2).sum(1)[None]
        lab = np.argmin(d2, 1)
        newc = np.array([f[lab == j].mean(0) if np.any(lab == j) else c[j] for j in range(k)])
        if np.allclose(newc, c):
            break
        c = newc
    return majority_filter(lab.reshape(h, w), k).ravel()


def majority_filter(labels: NDArray, k: int, size: int = 3) -> NDArray[np.int64]:
    """(H, W) the most frequent label of each pixel's ``size`` x ``size`` neighbourhood.

    Examples
    --------
    >>> lab = np.zeros((3, 3), int)
    >>> lab[1, 1] = 1
    >>> int(majority_filter(lab, 2)[1, 1])
    0
    """
    from scipy.ndimage import uniform_filter

    onehot = np.stack([uniform_filter((labels == j).astype(float), size, mode="nearest")
                       for j in range(k)], -1)
    return np.argmax(onehot, -1).astype(np.int64)
