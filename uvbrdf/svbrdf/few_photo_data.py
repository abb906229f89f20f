r"""The photos of a few-photo capture as the fits see them: observations, validity, clipping and
the light/view geometry, with the reflectance of the nested family on top.

Photo :math:`q` sees pixel :math:`p` as

.. math::
    I_p^q = g_q\,\frac{E_q\,a_q(p)\cos^{k}\alpha_{pq}}{r_{pq}^2}\,
            \Big(\frac{\mathbf a_p}{\pi} + \mathbf k_{s,p}\,
            \frac{D(\theta_h; m_p)}{4\cos\theta_i\cos\theta_o}\Big)\cos\theta_i ,

the stack's image formation (:func:`uvbrdf.capture.image_formation.light_view_geometry`, Hui et
al. 2017, Sec. 4) with two per-capture unknowns the refinements estimate
(:mod:`uvbrdf.svbrdf.few_photo_refine`): a per-photo exposure gain :math:`g_q` and an extra
flash fall-off exponent :math:`k` about the flash's axis; the light and camera positions
themselves may be corrected too.  :math:`D` is Beckmann's (the baseline's, Cook & Torrance 1982)
or GGX (Trowbridge-Reitz; Walter et al. 2007, Eq. 33).

Clipped pixels (invalid and at the white level) are **lower bounds** (censored least squares by
iterated majorisation: the clipped target is replaced by :math:`\max(\hat I, I)`,
:func:`censored_target`).
"""

from __future__ import annotations

from dataclasses import dataclass, field, replace

import numpy as np
from numpy.typing import ArrayLike, NDArray

from uvbrdf.brdf.microfacet import ggx_ndf
from uvbrdf.capture.image_formation import VALIDITY, light_view_geometry, saturated_mask
from uvbrdf.capture.stack import AlignedStack
from uvbrdf.svbrdf.baseline import beckmann_lobe

__all__ = ["PhotoData", "photo_data", "with_geometry", "photo_subset_data", "pixel_subset_data",
           "strided_stack", "strided_labels",
           "ggx_lobe", "lobe", "predict", "columns", "cosines", "censored_target",
           "half_vectors", "pixel_arrays", "lobe_shapes"]


@dataclass
class PhotoData:
    """Observations and geometry of Q photos of P pixels (float64; module text).

    ``y`` (Q, P, 3) linear values, ``w`` (Q, P) 1 where valid, ``clip`` (Q, P) clipped (lower
    bounds); ``irr`` (Q, P, 3) the irradiance factor with the gains and the extra fall-off,
    ``ld``/``vd`` (Q, P, 3) unit directions to the light and the camera, ``cos_a`` (Q, P) the
    cosine off the flash's axis; the geometry's inputs ``points`` (P, 3), ``cams``/``lights``/
    ``e``/``axes`` (Q, 3), ``k_stack`` the stack's own fall-off, ``k_extra``, ``gains`` (Q,).
    """

    y: NDArray[np.float64]
    w: NDArray[np.float64]
    clip: NDArray[np.bool_]
    shape: tuple[int, int]
    points: NDArray[np.float64]
    cams: NDArray[np.float64]
    lights: NDArray[np.float64]
    e: NDArray[np.float64]
    axes: NDArray[np.float64]
    k_stack: float
    k_extra: float = 0.0
    gains: NDArray[np.float64] | None = None
    irr: NDArray[np.float64] = field(default=None, repr=False)    # type: ignore[arg-type]
    ld: NDArray[np.float64] = field(default=None, repr=False)     # type: ignore[arg-type]
    vd: NDArray[np.float64] = field(default=None, repr=False)     # type: ignore[arg-type]
    cos_a: NDArray[np.float64] = field(default=None, repr=False)  # type: ignore[arg-type]
    _h: NDArray[np.float64] | None = field(default=None, repr=False)

    def __post_init__(self) -> None:
        if self.irr is None:
            self._geometry()

    def _geometry(self) -> None:
        g = light_view_geometry(self.points, self.cams, self.lights, self.e, self.axes,
                                self.k_stack, dtype=np.float64)
        self.ld = np.asarray(g.light_dirs, np.float64)   # float64 already (dtype above)
        self.vd = np.asarray(g.view_dirs, np.float64)
        self.cos_a = np.clip(np.einsum("qpc,qc->qp", -self.ld, self.axes), 1e-6, 1.0)
        irr = np.asarray(g.irradiance, np.float64)
        if self.k_extra:
            irr = irr * (self.cos_a**self.k_extra)[..., None]
        if self.gains is not None:
            irr = irr * np.asarray(self.gains, np.float64)[:, None, None]
        self.irr = irr
        self._h = None

    @property
    def n_photos(self) -> int:
        return int(self.y.shape[0])

    def half(self) -> NDArray[np.float64]:
        """The half vectors (Q, P, 3), computed once."""
        if self._h is None:
            self._h = half_vectors(self.ld, self.vd)
        return self._h


def photo_data(stack: AlignedStack, saturation: float = VALIDITY.saturation) -> PhotoData:
    """The stack's photos as :class:`PhotoData` (clipped: invalid, finite, at ``saturation``).

    Examples
    --------
    >>> from uvbrdf.capture.simulator.fewphoto_scenes import fewphoto_scene
    >>> st, _ = fewphoto_scene("lid", resolution=8, seed=0)
    >>> photo_data(st).y.shape
    (9, 64, 3)
    """
    q = stack.n_photos
    y = np.nan_to_num(stack.intensities.astype(np.float64)).reshape(q, -1, 3)
    fin = np.all(np.isfinite(stack.intensities), -1).reshape(q, -1)
    w = stack.valid.reshape(q, -1) & fin
    clip = ~w & fin & saturated_mask(y, saturation)
    return PhotoData(y, w.astype(np.float64), clip, stack.shape,
                     stack.world_points.reshape(-1, 3).astype(np.float64),
                     np.asarray(stack.camera_positions, np.float64),
                     np.asarray(stack.light_positions, np.float64),
                     np.asarray(stack.light_intensities, np.float64),
                     np.asarray(stack.light_axes, np.float64), float(stack.falloff_exponent))


def with_geometry(d: PhotoData, *, cams: ArrayLike | None = None,
                  lights: ArrayLike | None = None, gains: ArrayLike | None = None,
                  k_extra: float | None = None) -> PhotoData:
    """The same observations under other camera/light positions, gains or extra fall-off (the
    refinements' candidates); ``None`` keeps a field."""
    out = replace(d, irr=None, ld=None, vd=None, cos_a=None, _h=None,  # type: ignore[arg-type]
                  cams=d.cams if cams is None else np.asarray(cams, np.float64),
                  lights=d.lights if lights is None else np.asarray(lights, np.float64),
                  gains=d.gains if gains is None else np.asarray(gains, np.float64),
                  k_extra=d.k_extra if k_extra is None else float(k_extra))
    return out


def photo_subset_data(d: PhotoData, idx: ArrayLike) -> PhotoData:
    """Photos ``idx`` of ``d`` (geometry kept, not recomputed)."""
    i = np.asarray(idx, np.int64)
    return PhotoData(d.y[i], d.w[i], d.clip[i], d.shape, d.points, d.cams[i], d.lights[i],
                     d.e[i], d.axes[i], d.k_stack, d.k_extra,
                     None if d.gains is None else d.gains[i], d.irr[i], d.ld[i], d.vd[i],
                     d.cos_a[i], None if d._h is None else d._h[i])


def pixel_subset_data(d: PhotoData, idx: ArrayLike, shape: tuple[int, int] | None = None
                      ) -> PhotoData:
    """Pixels ``idx`` (flat) of ``d``, on a grid of ``shape`` (default one row)."""
    i = np.asarray(idx, np.int64)
    return PhotoData(d.y[:, i], d.w[:, i], d.clip[:, i], (1, i.size) if shape is None else shape,
                     d.points[i], d.cams, d.lights, d.e, d.axes, d.k_stack, d.k_extra, d.gains,
                     d.irr[:, i], d.ld[:, i], d.vd[:, i], d.cos_a[:, i],
                     None if d._h is None else d._h[:, i])


def strided_stack(stack: AlignedStack, stride: int) -> AlignedStack:
    """Every ``stride``-th pixel of the stack in both directions (centred), same photos."""
    sl = slice(stride // 2, None, stride)
    return AlignedStack(stack.intensities[:, sl, sl], stack.valid[:, sl, sl],
                        stack.world_points[sl, sl], stack.camera_positions,
                        stack.light_positions, stack.light_intensities,
                        stack.pixel_size * stride, stack.light_axes, stack.falloff_exponent,
                        dict(stack.meta))


def strided_labels(labels: ArrayLike, stride_from: int, stride_to: int,
                   shape_to: tuple[int, int]) -> NDArray[np.int64]:
    """Labels (h, w) of the :func:`strided_stack` of stride ``stride_from`` read at the pixels of
    the one of stride ``stride_to`` (shape ``shape_to``), each at the nearest pixel centre;
    flattened (P,).

    Examples
    --------
    >>> lab = np.arange(16).reshape(4, 4)          # stride 1 of a 4 x 4 image
    >>> strided_labels(lab, 1, 2, (2, 2)).tolist()  # the centred pixels 1 and 3
    [5, 7, 13, 15]
    """
    lab = np.asarray(labels)
    centres = [stride_to // 2 + stride_to * np.arange(n) for n in shape_to]
    idx = [np.clip(np.rint((c - stride_from // 2) / stride_from).astype(np.int64), 0, m - 1)
           for c, m in zip(centres, lab.shape, strict=True)]
    return lab[np.ix_(idx[0], idx[1])].ravel().astype(np.int64)


def half_vectors(ld: NDArray, vd: NDArray) -> NDArray[np.float64]:
    """Unit half vectors of unit light and view directions."""
    h = ld + vd
    h /= np.linalg.norm(h, axis=-1, keepdims=True)
    return h


def cosines(n: NDArray, ld: NDArray, vd: NDArray, h: NDArray | None = None
            ) -> tuple[NDArray, NDArray, NDArray, NDArray]:
    """cos_i, cos_o, cos_h (Q, P) and the front mask for normals n (P, 3)."""
    if h is None:
        h = half_vectors(ld, vd)
    if n.ndim == 2:
        ci, co, ch = (np.einsum("qpc,pc->qp", x, n) for x in (ld, vd, h))
    else:
        ci, co, ch = (np.sum(n * x, -1) for x in (ld, vd, h))
    front = (ci > 0) & (co > 0)
    return ci, co, ch, front


def ggx_lobe(cos_h: ArrayLike, cos_i: ArrayLike, cos_o: ArrayLike, alpha: ArrayLike
             ) -> NDArray[np.float64]:
    r"""Unit-strength GGX (Trowbridge-Reitz) term :math:`D(\theta_h;\alpha)/(4\cos\theta_i
    \cos\theta_o)` with :math:`D = \alpha^2/(\pi\cos^4\theta_h(\alpha^2+\tan^2\theta_h)^2)`
    (Walter et al. 2007, Eq. 33): the same peak as Beckmann's at :math:`m = \alpha`, with
    tails falling as :math:`\tan^{-4}\theta_h` instead of exponentially.

    Examples
    --------
    >>> round(float(ggx_lobe(1.0, 1.0, 1.0, 0.5)), 6)    # 1 / (pi alpha^2 * 4), as Beckmann
    0.31831
    """
    ch = np.clip(np.asarray(cos_h, np.float64), 1e-6, 1.0)
    ci = np.clip(np.asarray(cos_i, np.float64), 1e-6, None)
    co = np.clip(np.asarray(cos_o, np.float64), 1e-6, None)
    return ggx_ndf(ch, alpha) / (4 * ci * co)


def lobe(ch: NDArray, ci: NDArray, co: NDArray, m: NDArray, shape: NDArray | None = None
         ) -> NDArray[np.float64]:
    """The lobe term with a per-pixel roughness and shape (broadcast over photos): Beckmann
    (``shape`` 0, :func:`uvbrdf.svbrdf.baseline.beckmann_lobe`) or GGX (1, :func:`ggx_lobe`).

    Examples
    --------
    >>> round(float(lobe(np.ones(1), np.ones(1), np.ones(1), np.array([0.5]), np.array([1]))[0]), 6)
    0.31831
    """
    if shape is None or not np.any(shape):
        return beckmann_lobe(ch, ci, co, m)
    g = np.asarray(shape, bool)
    if g.all():
        return ggx_lobe(ch, ci, co, m)
    return np.where(g, ggx_lobe(ch, ci, co, m), beckmann_lobe(ch, ci, co, m))


def columns(n: NDArray, d: PhotoData, m: NDArray | float, shape: NDArray | None = None
            ) -> tuple[NDArray, NDArray]:
    """Diffuse and unit-strength lobe columns (Q, P, 3) for normals n, roughness m and lobe
    shape (P,): the prediction is ``a * diffuse + ks * lobe``."""
    ci, co, ch, front = cosines(n, d.ld, d.vd, d.half())
    s = d.irr * (np.clip(ci, 0, None) * front)[..., None]
    m_ = np.broadcast_to(np.asarray(m, float), ch.shape[-1:])
    return s / np.pi, s * lobe(ch, ci, co, m_, shape)[..., None]


def predict(n: NDArray, irr: NDArray, ld: NDArray, vd: NDArray, a: NDArray, m: NDArray,
            ks: NDArray, shape: NDArray | None = None, h: NDArray | None = None
            ) -> NDArray[np.float64]:
    """Linear intensities (Q, P, 3) of the reflectance of the module text (per-pixel normals
    (P, 3): the compiled :func:`uvbrdf.svbrdf.few_photo_kernel.predict_pixels`, one pass)."""
    if np.ndim(n) == 2 and np.ndim(irr) == 3 and np.shape(irr)[1] == np.shape(n)[0]:
        from uvbrdf.svbrdf.few_photo_kernel import predict_pixels

        p = np.shape(n)[0]
        hv = half_vectors(ld, vd) if h is None else h
        n_, irr_, ld_, vd_, hv_ = pixel_arrays(n, irr, ld, vd, hv)
        return predict_pixels(n_, irr_, ld_, vd_, hv_,
                              _f64(np.broadcast_to(a, (p, 3))),
                              _f64(np.broadcast_to(np.asarray(m, np.float64), (p,))),
                              _f64(np.broadcast_to(ks, (p, 3))), lobe_shapes(shape, p))
    ci, co, ch, front = cosines(n, ld, vd, h)
    s = irr * (np.clip(ci, 0, None) * front)[..., None]
    return s * (a / np.pi + ks * lobe(ch, ci, co, m, shape)[..., None])


def _f64(x: ArrayLike) -> NDArray[np.float64]:
    return np.ascontiguousarray(x, dtype=np.float64)


def pixel_arrays(*arrays: ArrayLike) -> tuple[NDArray[np.float64], ...]:
    """The arrays as contiguous float64 (what the compiled kernels take)."""
    return tuple(_f64(x) for x in arrays)


def lobe_shapes(shape: NDArray | None, p: int) -> NDArray[np.int8]:
    """(P,) lobe shape per pixel (0 Beckmann, 1 GGX; ``None``: Beckmann everywhere)."""
    if shape is None:
        return np.zeros(p, np.int8)
    return np.ascontiguousarray(np.broadcast_to(np.asarray(shape, np.int8), (p,)))


def censored_target(d: PhotoData, pred: NDArray | None) -> tuple[NDArray, NDArray]:
    """Weights (Q, P, 3) and targets with clipped values as lower bounds (majorisation step):
    a clipped pixel counts only where the prediction is below its value."""
    if pred is None:
        return d.w[..., None] * np.ones(3), d.y
    y = np.where(d.clip[..., None], np.maximum(pred, d.y), d.y)
    w = (d.w + d.clip)[..., None] * np.ones(3)
    return w, y
