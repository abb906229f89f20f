r"""Per-pixel normals of the few-photo model: a search over tilted normals with a prior to the
plane and a smoothness prior to the neighbours.

For every pixel the normal minimises

.. math::
    E(\mathbf n) = \sum_q w_q\,\lVert I_q - \hat I_q(\mathbf n)\rVert^2
      + \lambda\,\mathcal E_p\,\theta_n^2 + \mu\,\mathcal E_p\,
        \lVert\mathbf n - \bar{\mathbf n}_p\rVert^2 ,

with the segment's lobe fixed and the albedo refitted per candidate (variable projection),
:math:`\mathcal E_p` the pixel's energy :math:`\sum_q w_q I_q^2` (so the weights are relative),
:math:`\theta_n` the tilt from the plane's normal and :math:`\bar{\mathbf n}_p` the mean normal of
the pixel's neighbours from the previous sweep (a Gaussian Markov random field prior on the
normal map, solved by alternating sweeps; the smoothness terms of Nam et al. 2018 and Gao et al.
2019 in a search instead of gradient descent).  Candidates: the plane's normal, rings of tilts up
to ``max_tilt_deg`` and a local pass around each pixel's best.

**Why the priors are strong.**  Under a near-collocated flash every photo lights a pixel from
close to where it is seen from, and the few photos of a hand-held capture light it from within
a narrow cone.  The diffuse part then determines the normal as photometric stereo with a
nearly degenerate light matrix does (Woodham 1980: :math:`I_q = \mathbf b\cdot\mathbf l_q`
with :math:`\mathbf b = a\,\mathbf n`): the in-plane components of :math:`\mathbf b`, the
tilt, are determined as much less well than its normal component, the albedo, as the light
matrix's in-plane singular values are smaller than its normal one (about ten times, for
cameras 10-30 cm above a sample of 8 cm).  Relative errors of a few per cent -- noise,
sub-pixel misregistration, the lobe model's mismatch -- are then tilts of several degrees, which
a free per-pixel normal fits (and re-renders a left-out photo worse with); only a highlight, where
a photo's half vector meets the normal, pins the normal down, and only where it falls.  Hence
the prior to the plane, as a regularisation path chosen by leave-one-photo-out
(:data:`uvbrdf.svbrdf.few_photo.TILT_PATH`), and the smoothness prior.
"""

from __future__ import annotations

import numpy as np
from numpy.typing import NDArray

from uvbrdf.svbrdf.few_photo_data import (
    PhotoData,
    censored_target,
    columns,
    lobe_shapes,
    pixel_arrays,
)
from uvbrdf.svbrdf.few_photo_kernel import normal_scores

__all__ = ["tilt_candidates", "search_normals", "neighbour_mean"]


def tilt_candidates(max_tilt_deg: float, rings: int, n_az: int) -> NDArray[np.float64]:
    """Unit normals: +z, then ``rings`` rings of ``n_az`` azimuths up to ``max_tilt_deg``.

    Examples
    --------
    >>> tilt_candidates(20, 2, 4).shape
    (9, 3)
    """
    out = [np.array([0.0, 0.0, 1.0])]
    for t in np.radians(np.linspace(0, max_tilt_deg, rings + 1)[1:]):
        for ph in np.linspace(0, 2 * np.pi, n_az, endpoint=False) + t:
            out.append(np.array([np.sin(t) * np.cos(ph), np.sin(t) * np.sin(ph), np.cos(t)]))
    return np.array(out)


def neighbour_mean(x: NDArray, shape: tuple[int, int], sigma: float,
                   weight: NDArray | None = None) -> NDArray[np.float64]:
    """Gaussian-weighted mean (P, C) of a per-pixel map over its neighbours (normalised
    convolution with optional per-pixel weights (P,); the pixel itself included).

    Examples
    --------
    >>> float(neighbour_mean(np.ones((16, 2)), (4, 4), 1.0).round(6).max())
    1.0
    """
    from scipy.ndimage import gaussian_filter

    h, w = shape
    xv = np.asarray(x, np.float64).reshape(h, w, -1)
    wt = np.ones((h, w)) if weight is None else np.asarray(weight, np.float64).reshape(h, w)
    den = gaussian_filter(wt, sigma, mode="nearest")
    out = np.stack([gaussian_filter(xv[..., i] * wt, sigma, mode="nearest")
                    for i in range(xv.shape[-1])], -1)
    return (out / np.maximum(den, 1e-12)[..., None]).reshape(h * w, -1)


def search_normals(d: PhotoData, m: NDArray, ks: NDArray, shape: NDArray | None,
                   tilt_prior: float, smoothness: float, sigma: float, pred: NDArray | None,
                   albedo_max: float = np.inf, max_tilt_deg: float = 28.0, sweeps: int = 2,
                   init: NDArray | None = None) -> NDArray[np.float64]:
    """Per-pixel normals (P, 3) minimising the module text's energy for the lobes (m, ks, shape)
    fixed; ``sweeps`` alternations with the neighbours' mean (``sigma`` px).  With ``init``
    (e.g. a coarser level's normals) the candidate rings are skipped: only the local passes
    and the neighbour sweeps run from it."""
    w, y = censored_target(d, pred)
    energy = np.sum(w * y**2, axis=(0, 2))
    p = y.shape[1]

    arrays = pixel_arrays(d.irr, d.ld, d.vd, d.half(), w, y,
                          np.broadcast_to(np.asarray(m, np.float64), (p,)),
                          np.broadcast_to(ks, (p, 3)))
    ggx = lobe_shapes(shape, p)
    energy_ = pixel_arrays(energy)[0]
    no_nbar = np.zeros((0, 3))

    def score(n: NDArray, nbar: NDArray | None) -> NDArray:
        if np.ndim(n) == 2:        # the compiled energy (one pass over the photos per pixel)
            irr, ld, vd, hv, w_, y_, m_, ks_ = arrays
            return normal_scores(pixel_arrays(n)[0],
                                 no_nbar if nbar is None else pixel_arrays(nbar)[0], irr, ld,
                                 vd, hv, w_, y_, m_, ks_, ggx, energy_, float(tilt_prior),
                                 float(smoothness), float(albedo_max))
        a_col, b_col = columns(n, d, m, shape)
        r = y - ks * b_col
        aa = np.sum(w * a_col**2, 0)
        ar = np.sum(w * a_col * r, 0)
        a = np.clip(ar / np.where(aa > 0, aa, 1), 0, albedo_max)
        sse = np.sum(w * (r - a * a_col) ** 2, axis=(0, 2))
        tilt = np.arccos(np.clip(n[..., 2], -1, 1))
        out = sse + tilt_prior * energy * tilt**2
        if nbar is not None:
            out = out + smoothness * energy * np.sum((n - nbar) ** 2, -1)
        return out

    def better(best: NDArray, best_s: NDArray, n: NDArray, nbar: NDArray | None
               ) -> tuple[NDArray, NDArray]:
        s = score(n, nbar)
        b = s < best_s
        return np.where(b[:, None], n, best), np.where(b, s, best_s)

    best = np.tile([0.0, 0.0, 1.0], (p, 1))
    best_s = score(best, None)
    if init is not None:
        best, best_s = better(best, best_s, np.asarray(init, np.float64), None)
    else:
        for c in tilt_candidates(max_tilt_deg, 5, 8)[1:]:
            best, best_s = better(best, best_s, np.broadcast_to(c, (p, 3)), None)
    step = np.radians(max_tilt_deg / 5 / 2)
    nbar = None
    for sweep in range(max(1, sweeps)):
        if sweep:
            nbar = neighbour_mean(best, d.shape, sigma)
            nbar /= np.linalg.norm(nbar, axis=1, keepdims=True)
            best_s = score(best, nbar)
            best, best_s = better(best, best_s, nbar, nbar)
        for dx, dy in ((1, 0), (-1, 0), (0, 1), (0, -1)):
            n = best + step / (1 + sweep) * np.array([dx, dy, 0.0])
            n /= np.linalg.norm(n, axis=1, keepdims=True)
            best, best_s = better(best, best_s, n, nbar)
    return best
