r"""A few-photo SV-BRDF model that falls back instead of overfitting: a nested family chosen by
leave-one-photo-out with the one-standard-error rule.

With about nine hand-held flash photos a per-pixel fit (Hui et al. 2017, Sec. 4, Eqs. 4-7) has
about as many unknowns per pixel as observations of its highlight: it fits the photos it saw and
re-renders a left-out one worse than the simple flat-normal Lambert + global-lobe baseline
(:mod:`uvbrdf.svbrdf.baseline`).  :func:`fit_few_photo` fits a **nested family**, each level
adding freedom to the one before,

0. ``"baseline"`` -- flat normals, per-pixel Lambert albedo, one global Beckmann lobe (the
   baseline);
1. ``"segments"`` -- per-pixel albedo and one GGX lobe per segment: pixels are grouped into
   ``n_segments`` spatially coherent materials (k-means on spatially smoothed per-pixel lobe and
   colour features, then a majority filter: neighbours share a material unless the data differ);
2. ``"normals"`` -- level 1 plus per-pixel normals with a prior to the plane
   (:math:`\lambda\,\theta_n^2` in units of the pixel's energy) and spatial smoothing;
3. ``"full"`` -- level 2 plus a per-pixel lobe (roughness and strength per pixel, shrunk towards
   the segment's);

all with the same reflectance, :math:`\rho = a_p/\pi + k_s D_m(\theta_h)/(4\cos\theta_i
\cos\theta_o)`, and the stack's image formation.  Level 0 has the baseline's Beckmann
:math:`D` (Cook & Torrance 1982); from level 1 on :math:`D` is GGX (Trowbridge-Reitz, Walter et
al. 2007, Eq. 33; :func:`ggx_lobe`): with nine photos the peak of a glossy lobe is seen by one
or two of them and clipped there, and what the others see is its tail, where Beckmann's falls
exponentially and GGX's (like real glazes, plastics and inks) as :math:`\tan^{-4}\theta_h`.
On the glossy tile of the realistic suite a Beckmann lobe per segment re-rendered left-out
photos no better than the baseline; a GGX lobe per segment did (``benchmarks/few_photo.py``).
The segmentation's per-pixel lobe features use GGX as well.

The level is chosen by **leave-one-photo-out** (every photo held out once, the
model fitted on the others, the held-out photo re-rendered and compared after one global scale)
with the **one-standard-error rule over folds** (Hastie, Tibshirani & Friedman, *The Elements of
Statistical Learning*, Sec. 7.10): the simplest level whose mean held-out error is within one
standard error of the best level's -- never a single-fold minimum.  The rule is applied to the
whole sample and to each segment (the *region*), so a region keeps the baseline unless the data
there say otherwise; when every region falls back to the baseline, a warning says so.

Clipped pixels (invalid and at the white level) are **lower bounds**: a prediction above the
clipped value costs nothing, one below it costs its shortfall (censored least squares by
iterated majorisation: the clipped target is replaced by :math:`\max(\hat I, I)`).  The
per-capture **flash scale and white balance** are unknown: they are absorbed into the albedo and
lobe strengths (all photos share them), and the held-out comparison fits one global scale.
Gamma-encoded photos are decoded to linear on reading (:mod:`uvbrdf.capture.capture_io`).
"""

from __future__ import annotations

import json
import time
import warnings
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import numpy as np
from numpy.typing import ArrayLike, NDArray

from uvbrdf.capture.stack import AlignedStack
from uvbrdf.common.npzio import load_npz, save_npz
from uvbrdf.errors import UvbrdfError
from uvbrdf.svbrdf.baseline import beckmann_lobe

__all__ = ["LEVELS", "SHAPES", "MIN_OBSERVATIONS", "under_observed_summary",
           "DICTIONARIES", "FewPhotoModel", "fit_few_photo", "fit_level",
           "ggx_lobe", "heldout_scaled_error", "real_capture_dictionary",
           "choose_real_capture_model", "REAL_CAPTURE_MODEL", "FEW_PHOTOS"]

LEVELS = ("baseline", "segments", "normals", "full")
FORMAT = "uvbrdf-few-photo/1"
F32 = np.float32
_M_GRID = np.geomspace(0.02, 0.7, 18)
#: The lobe shapes: 0 Beckmann (the baseline's), 1 GGX / Trowbridge-Reitz (heavier tails).
SHAPES = ("beckmann", "ggx")
_GGX = (1,)
#: A pixel seen validly by fewer photos than this is under-observed (:attr:`FewPhotoModel.n_valid`).
MIN_OBSERVATIONS = 2


@dataclass
class FewPhotoModel:
    """Per-pixel parameters of the few-photo model (any level) and what the choice trusted.

    ``normals`` (H, W, 3), ``albedo`` (H, W, 3), ``roughness`` (H, W) the lobe's m (Beckmann)
    or alpha (GGX), ``ks`` (H, W, 3); ``labels`` (H, W) segment per pixel; ``level`` (H, W)
    index into :data:`LEVELS` per pixel; ``meta`` the cross-validation table, the chosen levels
    and the timing; ``lobe_shape`` (H, W) index into :data:`SHAPES` per pixel; ``n_valid``
    (H, W) how many photos saw the pixel validly (neither clipped nor dark nor off the sample):
    a pixel with fewer than :data:`MIN_OBSERVATIONS` is *under-observed*.
    """

    normals: NDArray[np.float32]
    albedo: NDArray[np.float32]
    roughness: NDArray[np.float32]
    ks: NDArray[np.float32]
    labels: NDArray[np.int16]
    level: NDArray[np.int8]
    world_points: NDArray[np.float32]
    falloff_exponent: float = 0.0
    meta: dict[str, Any] = field(default_factory=dict)
    lobe_shape: NDArray[np.int8] | None = None
    n_valid: NDArray[np.int16] | None = None

    @property
    def under_observed(self) -> NDArray[np.bool_] | None:
        """(H, W) True where fewer than :data:`MIN_OBSERVATIONS` photos saw the pixel validly."""
        return None if self.n_valid is None else self.n_valid < MIN_OBSERVATIONS

    @property
    def shape(self) -> tuple[int, int]:
        return (int(self.albedo.shape[0]), int(self.albedo.shape[1]))

    def render(self, camera_position: ArrayLike, light_position: ArrayLike,
               light_intensity: ArrayLike = 1.0, light_axis: ArrayLike | None = None
               ) -> NDArray[np.float32]:
        r"""Linear RGB (H, W, 3) for one camera and point light (the stack's image formation),
        with the fitted :math:`\cos^k` fall-off about ``light_axis`` (default: from the camera
        towards the sample's centre; flash fall-off and lens vignetting of a collocated phone).

        Examples
        --------
        >>> from uvbrdf.capture.fewphoto_scenes import fewphoto_scene
        >>> st, _ = fewphoto_scene("lid", resolution=12, seed=0)
        >>> m = fit_level(st, "baseline")
        >>> m.render(st.camera_positions[0], st.light_positions[0]).shape
        (12, 12, 3)
        """
        p = self.world_points.astype(np.float64)
        lv = np.asarray(light_position, float) - p
        vv = np.asarray(camera_position, float) - p
        r = np.linalg.norm(lv, axis=-1)
        ld = lv / r[..., None]
        vd = vv / np.linalg.norm(vv, axis=-1, keepdims=True)
        e = np.broadcast_to(np.asarray(light_intensity, float), (3,))
        cp = np.asarray(camera_position, float)
        ax = -cp / np.linalg.norm(cp) if light_axis is None else np.asarray(light_axis, float)
        fall = np.clip(np.sum(-ld * ax, -1), 0, 1) ** self.falloff_exponent
        irr = (e * (fall / r**2)[..., None])[None]
        pred = _predict(self.normals.reshape(1, -1, 3), irr.reshape(1, -1, 3),
                        ld.reshape(1, -1, 3), vd.reshape(1, -1, 3), self.albedo.reshape(-1, 3),
                        self.roughness.ravel(), self.ks.reshape(-1, 3),
                        None if self.lobe_shape is None else self.lobe_shape.ravel())
        return pred.reshape(*self.shape, 3).astype(F32)

    def save(self, path: str | Path) -> Path:
        """Write the model to one ``.npz`` (temporary name, then renamed).

        Examples
        --------
        >>> import tempfile
        >>> from uvbrdf.capture.fewphoto_scenes import fewphoto_scene
        >>> st, _ = fewphoto_scene("lid", resolution=10, seed=0)
        >>> p = fit_level(st, "baseline").save(Path(tempfile.mkdtemp()) / "m.npz")
        >>> FewPhotoModel.load(p).shape
        (10, 10)
        """
        return save_npz(path, {
            "normals": self.normals, "albedo": self.albedo, "roughness": self.roughness,
            "ks": self.ks, "labels": self.labels, "level": self.level,
            "world_points": self.world_points,
            "falloff_exponent": np.array(self.falloff_exponent),
            "lobe_shape": (np.zeros(self.shape, np.int8) if self.lobe_shape is None
                           else self.lobe_shape),
            "n_valid": (np.full(self.shape, -1, np.int16) if self.n_valid is None
                        else self.n_valid),
            "meta": np.array(json.dumps(self.meta, default=str))}, fmt=FORMAT)

    @classmethod
    def load(cls, path: str | Path) -> FewPhotoModel:
        """Read a model written by :meth:`save`."""
        d = load_npz(path, FORMAT, "few-photo model", "run `uvbrdf reconstruct --model auto`")
        return cls(d["normals"], d["albedo"], d["roughness"], d["ks"], d["labels"], d["level"],
                   d["world_points"], float(d["falloff_exponent"]), json.loads(str(d["meta"])),
                   d["lobe_shape"] if "lobe_shape" in d else None,
                   d["n_valid"] if "n_valid" in d and d["n_valid"].min() >= 0 else None)

    def render_photo(self, stack: AlignedStack, q: int) -> NDArray[np.float32]:
        """Re-render photo ``q`` of ``stack`` (its camera, light and intensity)."""
        return self.render(stack.camera_positions[q], stack.light_positions[q],
                           stack.light_intensities[q], stack.light_axes[q])


# -- data --------------------------------------------------------------------------------------
@dataclass
class _Data:
    irr: NDArray[np.float64]      # Q, P, 3 irradiance factor
    ld: NDArray[np.float64]       # Q, P, 3
    vd: NDArray[np.float64]
    y: NDArray[np.float64]        # Q, P, 3
    w: NDArray[np.float64]        # Q, P  valid
    clip: NDArray[np.bool_]       # Q, P  clipped (lower bound)
    shape: tuple[int, int]
    cos_a: NDArray[np.float64]    # Q, P  cosine off the flash/camera axis
    _h: NDArray[np.float64] | None = field(default=None, repr=False)

    def half(self) -> NDArray[np.float64]:
        """The half vectors (Q, P, 3), computed once."""
        if self._h is None:
            self._h = _half(self.ld, self.vd)
        return self._h


def _with_falloff(d: _Data, k: float) -> _Data:
    return _Data(d.irr * (d.cos_a**k)[..., None], d.ld, d.vd, d.y, d.w, d.clip, d.shape, d.cos_a,
                 d._h)


def _data(stack: AlignedStack, saturation: float) -> _Data:
    g = stack.geometry()
    q = stack.n_photos
    y = np.nan_to_num(stack.intensities.astype(np.float64)).reshape(q, -1, 3)
    fin = np.all(np.isfinite(stack.intensities), -1).reshape(q, -1)
    w = (stack.valid.reshape(q, -1) & fin)
    clip = ~w & fin & np.any(y >= saturation, -1)
    ld = g.light_dirs.reshape(q, -1, 3).astype(np.float64)
    cos_a = np.clip(np.einsum("qpc,qc->qp", -ld, stack.light_axes), 1e-6, 1.0)
    return _Data(g.irradiance.reshape(q, -1, 3).astype(np.float64), ld,
                 g.view_dirs.reshape(q, -1, 3).astype(np.float64), y, w.astype(np.float64), clip,
                 stack.shape, cos_a)


def _half(ld: NDArray, vd: NDArray) -> NDArray[np.float64]:
    h = ld + vd
    h /= np.linalg.norm(h, axis=-1, keepdims=True)
    return h


def _cosines(n: NDArray, ld: NDArray, vd: NDArray, h: NDArray | None = None
             ) -> tuple[NDArray, NDArray, NDArray, NDArray]:
    """cos_i, cos_o, cos_h (Q, P) and the front mask for normals n (P, 3)."""
    if h is None:
        h = _half(ld, vd)
    if n.ndim == 2:
        ci, co, ch = (np.einsum("qpc,pc->qp", x, n) for x in (ld, vd, h))
    else:
        ci, co, ch = (np.sum(n * x, -1) for x in (ld, vd, h))
    front = (ci > 0) & (co > 0)
    return ci, co, ch, front


def _columns(n: NDArray, d: _Data, m: NDArray | float, shape: NDArray | None = None
             ) -> tuple[NDArray, NDArray]:
    """Diffuse and unit-strength lobe columns (Q, P, 3) for normals n, roughness m and lobe
    shape (P,)."""
    ci, co, ch, front = _cosines(n, d.ld, d.vd, d.half())
    s = d.irr * (np.clip(ci, 0, None) * front)[..., None]
    m_ = np.broadcast_to(np.asarray(m, float), ch.shape[-1:])
    lobe = _lobe(ch, ci, co, m_, shape)
    return s / np.pi, s * lobe[..., None]


def _lobe(ch: NDArray, ci: NDArray, co: NDArray, m: NDArray, shape: NDArray | None = None
         ) -> NDArray[np.float64]:
    """The lobe term with a per-pixel roughness and shape (broadcast over photos): the
    baseline's Beckmann (``shape`` 0) or the GGX distribution (1, Walter et al. 2007, Eq. 33)."""
    if shape is None or not np.any(shape):
        return beckmann_lobe(ch, ci, co, m)
    g = np.asarray(shape, bool)
    if g.all():
        return ggx_lobe(ch, ci, co, m)
    return np.where(g, ggx_lobe(ch, ci, co, m), beckmann_lobe(ch, ci, co, m))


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
    a2 = np.asarray(alpha, np.float64) ** 2
    t2 = (1 - ch**2) / ch**2
    return a2 / (np.pi * ch**4 * (a2 + t2) ** 2) / (4 * ci * co)


def _predict(n: NDArray, irr: NDArray, ld: NDArray, vd: NDArray, a: NDArray, m: NDArray,
             ks: NDArray, shape: NDArray | None = None, h: NDArray | None = None
             ) -> NDArray[np.float64]:
    ci, co, ch, front = _cosines(n, ld, vd, h)
    s = irr * (np.clip(ci, 0, None) * front)[..., None]
    return s * (a / np.pi + ks * _lobe(ch, ci, co, m, shape)[..., None])


def _target(d: _Data, pred: NDArray | None) -> tuple[NDArray, NDArray]:
    """Weights and targets with clipped values as lower bounds (majorisation step)."""
    if pred is None:
        return d.w[..., None] * np.ones(3), d.y
    y = np.where(d.clip[..., None], np.maximum(pred, d.y), d.y)
    w = (d.w + d.clip)[..., None] * np.ones(3)
    return w, y


# -- the levels ----------------------------------------------------------------------------------
@dataclass
class _Fit:
    n: NDArray[np.float64]     # P, 3
    a: NDArray[np.float64]     # P, 3
    m: NDArray[np.float64]     # P
    ks: NDArray[np.float64]    # P, 3
    labels: NDArray[np.int64]  # P
    shape: NDArray[np.int8] | None = None   # P lobe shape (index into SHAPES); None: Beckmann

    def predict(self, d: _Data) -> NDArray[np.float64]:
        return _predict(self.n, d.irr, d.ld, d.vd, self.a, self.m, self.ks, self.shape,
                        d.half())


def _shared_lobe(d: _Data, n: NDArray, labels: NDArray[np.int64], n_seg: int, pred: NDArray | None,
                 per_pixel: bool = False, prior: _Fit | None = None, shrink: float = 1.0,
                 shapes: tuple[int, ...] = (0,)
                 ) -> tuple[NDArray, NDArray, NDArray, NDArray]:
    """Albedo per pixel and, per segment (or per pixel), the lobe of the grid (shape, m) that
    minimises the (censored) squared error; exact least squares for albedo and strength at
    every (shape, m)."""
    w, y = _target(d, pred)
    p = y.shape[1]
    best_err = np.full(p if per_pixel else n_seg, np.inf)
    best_m = np.zeros_like(best_err)
    best_ks = np.zeros((best_err.size, 3))
    best_sh = np.zeros(best_err.size, np.int8)
    ci, co, ch, front = _cosines(n, d.ld, d.vd, d.half())
    sd = d.irr * (np.clip(ci, 0, None) * front)[..., None]        # Q, P, 3
    ws2 = w * sd * sd
    wsy = w * sd * y
    aa = ws2.sum(0) / np.pi**2
    ay = wsy.sum(0) / np.pi
    yy = np.sum(w * y**2, 0)
    # the Beckmann term of beckmann_lobe, its m-independent factors computed once
    chc = np.clip(ch, 1e-6, 1.0)
    t2 = (1 - chc**2) / chc**2
    inv = 1.0 / (np.pi * chc**4 * 4 * np.clip(ci, 1e-6, None) * np.clip(co, 1e-6, None))
    wsb = np.concatenate([ws2, wsy], -1)                             # Q, P, 6
    safe = np.where(aa > 0, aa, 1.0)
    for sh, m in ((sh, m) for sh in shapes for m in _M_GRID):
        lobe = (m**2 / (m**2 + t2) ** 2 * inv if sh == 1
                else np.exp(-t2 / m**2) * (inv / m**2))                    # Q, P
        ab_by = np.einsum("qpc,qp->pc", wsb, lobe)
        ab, by = ab_by[:, :3] / np.pi, ab_by[:, 3:]
        bb = np.einsum("qpc,qp->pc", ws2, lobe**2)
        num = by - ab * ay / safe                       # P, 3
        den = bb - ab**2 / safe
        if per_pixel:
            assert prior is not None
            k0 = prior.ks
            lam = shrink * np.maximum(den, 1e-30)
            ks = np.maximum((num + lam * k0) / (den + lam), 0)
            sse = yy - ay**2 / safe - 2 * ks * num + ks**2 * den
            err = np.sum(sse + lam * (ks - k0) ** 2, -1)
            logd = np.log(m / np.maximum(prior.m, 1e-6))
            err = err + shrink * 0.05 * np.sum(yy, -1) * logd**2
            better = err < best_err
            best_err = np.where(better, err, best_err)
            best_m = np.where(better, m, best_m)
            best_ks = np.where(better[:, None], ks, best_ks)
            best_sh = np.where(better, np.int8(sh), best_sh)
        else:
            nums = np.column_stack([np.bincount(labels, num[:, c], n_seg) for c in range(3)])
            dens = np.column_stack([np.bincount(labels, den[:, c], n_seg) for c in range(3)])
            ks = np.maximum(np.where(dens > 0, nums / np.where(dens > 0, dens, 1), 0), 0)
            kp = ks[labels]
            sse = yy - ay**2 / safe - 2 * kp * num + kp**2 * den
            err = np.bincount(labels, np.sum(sse, -1), n_seg)
            better = err < best_err
            best_err = np.where(better, err, best_err)
            best_m = np.where(better, m, best_m)
            best_ks = np.where(better[:, None], ks, best_ks)
            best_sh = np.where(better, np.int8(sh), best_sh)
    m_p = best_m if per_pixel else best_m[labels]
    ks_p = best_ks if per_pixel else best_ks[labels]
    sh_p = best_sh if per_pixel else best_sh[labels]
    a_col, b_col = _columns(n, d, m_p, sh_p)
    aa = np.sum(w * a_col**2, 0)
    ay = np.sum(w * a_col * (y - ks_p * b_col), 0)
    a = np.maximum(ay / np.where(aa > 0, aa, 1.0), 0) * (aa > 0)
    return a, m_p, ks_p, sh_p


def _fit_lobes(d: _Data, n: NDArray, labels: NDArray, n_seg: int, iters: int,
               per_pixel: bool = False, prior: _Fit | None = None,
               shapes: tuple[int, ...] = (0,)) -> _Fit:
    pred = None
    a = m = ks = sh = None
    for _ in range(iters + 1):
        a, m, ks, sh = _shared_lobe(d, n, labels, n_seg, pred, per_pixel, prior, shapes=shapes)
        if not d.clip.any():
            break
        pred = _predict(n, d.irr, d.ld, d.vd, a, m, ks, sh, d.half())
    assert a is not None and m is not None and ks is not None
    return _Fit(n, a, m, ks, labels, sh)


def _features(d: _Data, base: _Fit) -> NDArray[np.float64]:
    """Per-pixel features for the segmentation: lobe roughness and strength of a per-pixel fit
    (shrunk to the baseline's) and the albedo's chromaticity and brightness."""
    pp = _fit_lobes(d, base.n, base.labels, 1, 0, per_pixel=True, prior=base, shapes=_GGX)
    a = pp.a + 1e-6
    bright = a.sum(-1)
    chroma = a / bright[:, None]
    spec = pp.ks.sum(-1) / (bright + pp.ks.sum(-1) + 1e-6)
    return np.column_stack([np.log(pp.m), 2 * spec, chroma[:, :2] * 3, 0.5 * np.log(bright)])


def _segment(feat: NDArray, shape: tuple[int, int], k: int, sigma: float, seed: int
             ) -> NDArray[np.int64]:
    """Spatially coherent k-means: features smoothed over neighbours, k-means++ (seeded), then
    a 3 x 3 majority filter."""
    from scipy.ndimage import gaussian_filter, uniform_filter

    h, w = shape
    f = feat.reshape(h, w, -1)
    f = np.stack([gaussian_filter(f[..., i], sigma, mode="nearest") for i in range(f.shape[-1])],
                 -1).reshape(h * w, -1)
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
        lab = np.argmin(((f[:, None, :] - c[None]) ** 2).sum(-1), 1)
        newc = np.array([f[lab == j].mean(0) if np.any(lab == j) else c[j] for j in range(k)])
        if np.allclose(newc, c):
            break
        c = newc
    onehot = np.stack([uniform_filter((lab.reshape(h, w) == j).astype(float), 3, mode="nearest")
                       for j in range(k)], -1)
    return np.argmax(onehot, -1).ravel()


def _tilt_candidates(max_tilt_deg: float, rings: int, n_az: int) -> NDArray[np.float64]:
    out = [np.array([0.0, 0.0, 1.0])]
    for t in np.radians(np.linspace(0, max_tilt_deg, rings + 1)[1:]):
        for ph in np.linspace(0, 2 * np.pi, n_az, endpoint=False) + t:
            out.append(np.array([np.sin(t) * np.cos(ph), np.sin(t) * np.sin(ph), np.cos(t)]))
    return np.array(out)


def _normal_search(d: _Data, fit: _Fit, tilt_prior: float, smooth: float, pred: NDArray | None,
                   max_tilt_deg: float = 28.0) -> NDArray[np.float64]:
    """Per-pixel normal minimising the (censored) error + tilt_prior * energy * tilt^2 with the
    level-1 lobes (albedo refitted per candidate), then smoothed over neighbours."""
    from scipy.ndimage import gaussian_filter

    w, y = _target(d, pred)
    energy = np.sum(w * y**2, axis=(0, 2))
    p = y.shape[1]

    def score(n: NDArray) -> NDArray:
        a_col, b_col = _columns(n, d, fit.m, fit.shape)
        r = y - fit.ks * b_col
        aa = np.sum(w * a_col**2, 0)
        ar = np.sum(w * a_col * r, 0)
        a = np.maximum(ar / np.where(aa > 0, aa, 1), 0)
        sse = np.sum(w * (r - a * a_col) ** 2, axis=(0, 2))
        tilt = np.arccos(np.clip(n[..., 2], -1, 1))
        return sse + tilt_prior * energy * tilt**2

    best = np.tile([0.0, 0.0, 1.0], (p, 1))
    best_s = score(best)
    for c in _tilt_candidates(max_tilt_deg, 5, 8)[1:]:
        n = np.broadcast_to(c, (p, 3))
        s = score(n)
        b = s < best_s
        best = np.where(b[:, None], n, best)
        best_s = np.where(b, s, best_s)
    # a local pass around each pixel's best candidate (half the ring spacing)
    step = np.radians(max_tilt_deg / 5 / 2)
    for dx, dy in ((1, 0), (-1, 0), (0, 1), (0, -1)):
        n = best + step * np.array([dx, dy, 0.0])
        n /= np.linalg.norm(n, axis=1, keepdims=True)
        s = score(n)
        b = s < best_s
        best = np.where(b[:, None], n, best)
        best_s = np.where(b, s, best_s)
    if smooth > 0:
        h, wd = d.shape
        g = np.stack([gaussian_filter(best[:, i].reshape(h, wd), smooth, mode="nearest")
                      for i in range(3)], -1).reshape(-1, 3)
        best = g / np.linalg.norm(g, axis=1, keepdims=True)
    return best


@dataclass
class _Options:
    n_segments: int = 3
    tilt_prior: float = 0.3
    normal_smoothing_px: float = 1.0
    segment_smoothing_px: float = 1.5
    clip_iterations: int = 1
    shapes: tuple[int, ...] = _GGX
    seed: int = 0


def _fit_all(d: _Data, upto: int, o: _Options, scale_px: float = 1.0,
             fits: list[_Fit] | None = None) -> list[_Fit]:
    """Fit levels 0..upto (each from the previous one), continuing ``fits`` if given."""
    p = d.y.shape[1]
    flat = np.tile([0.0, 0.0, 1.0], (p, 1))
    zeros = np.zeros(p, np.int64)
    fits = list(fits) if fits else [_fit_lobes(d, flat, zeros, 1, o.clip_iterations)]
    if upto >= 1 and len(fits) < 2:
        # features shrunk towards one global lobe of the family's (GGX) shape
        glob = fits[0] if o.shapes == (0,) else _fit_lobes(d, flat, zeros, 1, o.clip_iterations,
                                                             shapes=o.shapes)
        lab = _segment(_features(d, glob), d.shape, o.n_segments,
                       max(0.5, o.segment_smoothing_px / scale_px), o.seed)
        fits.append(_fit_lobes(d, flat, lab, o.n_segments, o.clip_iterations, shapes=o.shapes))
    if upto >= 2 and len(fits) < 3:
        f1 = fits[1]
        pred = f1.predict(d) if d.clip.any() else None
        n = _normal_search(d, f1, o.tilt_prior, max(0.5, o.normal_smoothing_px / scale_px), pred)
        fits.append(_fit_lobes(d, n, f1.labels, o.n_segments, o.clip_iterations,
                               shapes=o.shapes))
    if upto >= 3 and len(fits) < 4:
        f2 = fits[2]
        fits.append(_fit_lobes(d, f2.n, f2.labels, o.n_segments, o.clip_iterations,
                               per_pixel=True, prior=f2, shapes=o.shapes))
    return fits


def _as_model(fit: _Fit, stack: AlignedStack, level: int | NDArray, meta: dict[str, Any],
              falloff: float = 0.0) -> FewPhotoModel:
    h, w = stack.shape
    lev = np.broadcast_to(np.asarray(level, np.int8).reshape(-1), (h * w,)).reshape(h, w).copy() \
        if np.ndim(level) else np.full((h, w), int(level), np.int8)
    shape = np.zeros(h * w, np.int8) if fit.shape is None else fit.shape
    n_valid = _n_valid(stack)
    meta.setdefault("under_observed", under_observed_summary(n_valid))
    return FewPhotoModel(fit.n.reshape(h, w, 3).astype(F32), fit.a.reshape(h, w, 3).astype(F32),
                         fit.m.reshape(h, w).astype(F32), fit.ks.reshape(h, w, 3).astype(F32),
                         fit.labels.reshape(h, w).astype(np.int16), lev, stack.world_points,
                         stack.falloff_exponent + falloff, meta,
                         shape.reshape(h, w).astype(np.int8), n_valid)


def _n_valid(stack: AlignedStack) -> NDArray[np.int16]:
    """(H, W) the number of photos with a valid, finite observation of each pixel."""
    fin = np.all(np.isfinite(stack.intensities), -1)
    return np.sum(stack.valid & fin, axis=0).astype(np.int16)


def under_observed_summary(n_valid: ArrayLike) -> dict[str, Any]:
    """The share of under-observed pixels (fewer than :data:`MIN_OBSERVATIONS` valid photos)
    and where they lie: the bounding box (rows, columns) and the share per image quadrant.

    Examples
    --------
    >>> s = under_observed_summary(np.array([[0, 3], [5, 9]]))
    >>> s["share"], s["bbox"]
    (0.25, [0, 1, 0, 1])
    """
    nv = np.asarray(n_valid)
    u = nv < MIN_OBSERVATIONS
    h, w = nv.shape
    rows, cols = np.nonzero(u)
    bbox = ([int(rows.min()), int(rows.max()) + 1, int(cols.min()), int(cols.max()) + 1]
            if rows.size else None)
    quads = {f"{a}-{b}": float(u[sa, sb].mean()) if u[sa, sb].size else 0.0
             for a, sa in (("top", slice(0, h // 2 or 1)), ("bottom", slice(h // 2, None)))
             for b, sb in (("left", slice(0, w // 2 or 1)), ("right", slice(w // 2, None)))}
    return {"share": float(u.mean()), "min_observations": MIN_OBSERVATIONS, "bbox": bbox,
            "share_by_quadrant": quads}


def fit_level(stack: AlignedStack, level: str = "baseline", *, n_segments: int = 3,
              saturation: float = 0.98, seed: int = 0) -> FewPhotoModel:
    """Fit one level of the nested family (module text) to a stack, without any model choice.

    Examples
    --------
    >>> from uvbrdf.capture.fewphoto_scenes import fewphoto_scene
    >>> st, _ = fewphoto_scene("card", resolution=12, seed=0)
    >>> int(fit_level(st, "segments").labels.max()) <= 2
    True
    """
    if level not in LEVELS:
        raise UvbrdfError(f"fit_level: level must be one of {LEVELS}, got {level!r}")
    li = LEVELS.index(level)
    fits = _fit_all(_data(stack, saturation), li, _Options(n_segments=n_segments, seed=seed))
    return _as_model(fits[li], stack, li, {"level": level})


# -- evaluation ----------------------------------------------------------------------------------
def heldout_scaled_error(pred: ArrayLike, obs: ArrayLike, valid: ArrayLike,
                         clipped: ArrayLike | None = None) -> tuple[float, float, float]:
    r"""Relative RMSE of a re-rendered photo after one global scale, clipped pixels as bounds.

    The scale :math:`s = \langle \hat I, I\rangle / \langle\hat I, \hat I\rangle` is fitted over
    the valid pixels; the error :math:`\sqrt{\sum r^2 / \sum I^2}` counts valid pixels and, for
    clipped ones, only a prediction below the clipped value (:math:`r = \max(0, I - s\hat I)`).
    Returns ``(error, sum r^2, sum I^2)``.

    Examples
    --------
    >>> e, _, _ = heldout_scaled_error(2 * np.ones((2, 2, 3)), np.ones((2, 2, 3)),
    ...                                np.ones((2, 2), bool))
    >>> round(e, 6)
    0.0
    """
    p = np.asarray(pred, np.float64)
    y = np.nan_to_num(np.asarray(obs, np.float64))
    v = np.asarray(valid, bool)[..., None] & np.isfinite(p)
    c = np.zeros_like(v) if clipped is None else (np.asarray(clipped, bool)[..., None] & ~v)
    pp = float(np.sum(np.where(v, p * p, 0)))
    s = float(np.sum(np.where(v, p * y, 0))) / pp if pp > 0 else 1.0
    r2 = np.where(v, (s * p - y) ** 2, 0) + np.where(c, np.maximum(0, y - s * p) ** 2, 0)
    e2 = np.where(v | c, y**2, 0)
    num, den = float(r2.sum()), float(e2.sum())
    return (float(np.sqrt(num / den)) if den > 0 else float("nan")), num, den


def _strided(stack: AlignedStack, stride: int) -> AlignedStack:
    sl = slice(stride // 2, None, stride)
    return AlignedStack(stack.intensities[:, sl, sl], stack.valid[:, sl, sl],
                        stack.world_points[sl, sl], stack.camera_positions,
                        stack.light_positions, stack.light_intensities,
                        stack.pixel_size * stride, stack.light_axes, stack.falloff_exponent,
                        dict(stack.meta))


def _subset(d: _Data, idx: NDArray[np.int64]) -> _Data:
    return _Data(d.irr[idx], d.ld[idx], d.vd[idx], d.y[idx], d.w[idx], d.clip[idx], d.shape,
                 d.cos_a[idx], None if d._h is None else d._h[idx])


def _choose_falloff(d: _Data, grid: tuple[float, ...], o: _Options) -> float:
    """The fall-off exponent k (flash cone and vignetting about the camera's axis, one number
    per capture) with the smallest in-sample error of one global lobe of the family's shape
    (GGX: a Beckmann lobe's missing tails would be explained by the fall-off instead)."""
    best = (np.inf, 0.0)
    p = d.y.shape[1]
    flat = np.tile([0.0, 0.0, 1.0], (p, 1))
    for k in grid:
        dk = _with_falloff(d, k)
        f = _fit_lobes(dk, flat, np.zeros(p, np.int64), 1, o.clip_iterations, shapes=o.shapes)
        pred = f.predict(dk)
        wt, y = _target(dk, pred)
        sse = float(np.sum(wt * (pred - y) ** 2))
        best = min(best, (sse, float(k)))
    return best[1]


def _one_se(mean: NDArray, se: NDArray) -> int:
    ok = np.isfinite(mean)
    if not ok.any():
        return 0
    best = int(np.nanargmin(mean))
    return int(np.flatnonzero(mean <= mean[best] + se[best])[0])


def fit_few_photo(
    stack: AlignedStack,
    *,
    levels: tuple[str, ...] = LEVELS,
    n_segments: int = 3,
    tilt_prior: float = 0.3,
    cv_pixels: int = 48,
    saturation: float = 0.98,
    per_region: bool = True,
    falloff_grid: tuple[float, ...] = (0.0, 1.0, 2.0, 3.0, 4.0, 6.0),
    seed: int = 0,
    progress: bool = False,
) -> FewPhotoModel:
    r"""Fit the nested few-photo family and choose its level by leave-one-photo-out (module text).

    Parameters
    ----------
    stack : AlignedStack
        Linear intensities; invalid pixels at or above ``saturation`` are clipped lower bounds.
    levels : tuple of str
        The candidate levels, a prefix-closed subset of :data:`LEVELS` (``"baseline"`` first).
    n_segments : int
        Materials of the ``segments`` level and above.
    tilt_prior : float
        Weight of the normals' prior to the plane (per radian squared, relative to the pixel's
        energy).
    cv_pixels : int
        The model choice runs on a strided sub-image of about ``cv_pixels`` pixels a side.
    per_region : bool
        Apply the one-standard-error rule per segment as well (else one level for the sample).
    falloff_grid : tuple of float
        Candidate exponents k of a :math:`\cos^k` fall-off about the flash/camera axis (flash
        cone and lens vignetting of a collocated phone, on top of the stack's own); the one
        with the smallest in-sample baseline error is used (one number per capture; ``()``:
        none).
    seed : int
    progress : bool
        A tqdm bar over the folds.

    Returns
    -------
    FewPhotoModel
        ``meta["cv"]``: per level the held-out error of every fold, its mean and standard
        error; ``meta["chosen"]`` the sample's level; ``meta["regions"]`` the level per region
        and its pixel share; ``meta["fell_back"]`` True when every region kept the baseline.

    Examples
    --------
    >>> from uvbrdf.capture.fewphoto_scenes import fewphoto_scene
    >>> st, _ = fewphoto_scene("tile", resolution=16, seed=0)
    >>> m = fit_few_photo(st, cv_pixels=16)
    >>> m.meta["chosen"] in LEVELS
    True
    """
    t0 = time.perf_counter()
    if not levels or levels[0] != "baseline" or any(lv not in LEVELS for lv in levels):
        raise UvbrdfError(f"fit_few_photo: levels must start with 'baseline' and be among "
                          f"{LEVELS}, got {levels!r}")
    top = max(LEVELS.index(lv) for lv in levels)
    cand = sorted({LEVELS.index(lv) for lv in levels})
    q = stack.n_photos
    if q < 2:
        raise UvbrdfError(f"fit_few_photo: need >= 2 photos, got {q}")
    o = _Options(n_segments=n_segments, tilt_prior=tilt_prior, seed=seed)
    h, w = stack.shape
    stride = max(1, int(round(max(h, w) / cv_pixels)))
    small = _strided(stack, stride)
    ds = _data(small, saturation)
    k_fall = _choose_falloff(ds, falloff_grid, o) if falloff_grid else 0.0
    ds = _with_falloff(ds, k_fall)
    # regions for the choice: the segmentation of the whole capture (scoring only, not fitting)
    full = _with_falloff(_data(stack, saturation), k_fall)
    fits_full = _fit_all(full, min(top, 1), o)
    region_full = fits_full[1].labels if top >= 1 else np.zeros(h * w, np.int64)
    sl = slice(stride // 2, None, stride)
    region = region_full.reshape(h, w)[sl, sl].ravel()
    n_reg = int(region_full.max()) + 1
    folds = list(range(q)) if q >= 3 else []
    num = np.zeros((len(cand), len(folds), n_reg))
    den = np.zeros_like(num)
    err = np.full((len(cand), len(folds)), np.nan)
    it: Any = folds
    if progress:
        from tqdm.auto import tqdm
        it = tqdm(folds, desc="few-photo model choice", unit="fold")
    for fi, hq in enumerate(it):
        tr = np.setdiff1d(np.arange(q), [hq])
        fits = _fit_all(_subset(ds, tr), top, o, scale_px=stride)
        test = _subset(ds, np.array([hq]))
        for ci, li in enumerate(cand):
            f = fits[li]
            pred = f.predict(test)
            e, _, _ = heldout_scaled_error(pred, test.y, test.w > 0, test.clip)
            err[ci, fi] = e
            # per region: the same scale, sums within the region
            v = (test.w > 0)[..., None]
            c = test.clip[..., None] & ~v
            pp = float(np.sum(np.where(v, pred**2, 0)))
            s = float(np.sum(np.where(v, pred * test.y, 0))) / pp if pp > 0 else 1.0
            r2 = (np.where(v, (s * pred - test.y) ** 2, 0)
                  + np.where(c, np.maximum(0, test.y - s * pred) ** 2, 0)).sum(axis=(0, 2))
            e2 = np.where(v | c, test.y**2, 0).sum(axis=(0, 2))
            num[ci, fi] = np.bincount(region, r2, n_reg)
            den[ci, fi] = np.bincount(region, e2, n_reg)
    nf = max(len(folds), 1)
    if folds:
        mean = np.nanmean(err, 1)
        se = np.nanstd(err, 1, ddof=1) / np.sqrt(nf) if nf > 1 else np.zeros(len(cand))
        chosen = cand[_one_se(mean, se)]
    else:
        mean = se = np.full(len(cand), np.nan)
        chosen = 0
    level_of_region = np.full(n_reg, chosen, np.int64)
    regions_meta = []
    for r in range(n_reg):
        share = float(np.mean(region_full == r))
        if per_region and folds:
            with np.errstate(invalid="ignore", divide="ignore"):
                er = np.sqrt(num[:, :, r] / den[:, :, r])
            mr = np.nanmean(er, 1) if np.isfinite(er).any() else np.full(len(cand), np.nan)
            sr = np.nanstd(er, 1, ddof=1) / np.sqrt(nf) if nf > 1 else np.zeros(len(cand))
            level_of_region[r] = cand[_one_se(mr, sr)] if np.isfinite(mr).any() else 0
            regions_meta.append({"region": r, "share": share,
                                 "level": LEVELS[int(level_of_region[r])],
                                 "heldout_mean": [float(x) for x in mr],
                                 "heldout_se": [float(x) for x in sr]})
        else:
            regions_meta.append({"region": r, "share": share, "level": LEVELS[chosen]})
    pix_level = level_of_region[region_full]
    used = int(pix_level.max())
    if used > 1:                           # the costlier levels only where some region uses them
        fits_full = _fit_all(full, used, o, fits=fits_full)
    out = _Fit(fits_full[0].n.copy(), fits_full[0].a.copy(), fits_full[0].m.copy(),
               fits_full[0].ks.copy(), region_full, np.zeros(h * w, np.int8))
    assert out.shape is not None
    for li in range(1, used + 1):
        sel = pix_level == li
        f = fits_full[li]
        out.n[sel], out.a[sel], out.m[sel], out.ks[sel] = f.n[sel], f.a[sel], f.m[sel], f.ks[sel]
        out.shape[sel] = 0 if f.shape is None else f.shape[sel]
    fell_back = bool(np.all(pix_level == 0))
    meta = {
        "levels": [LEVELS[i] for i in cand],
        "cv": {"folds": len(folds), "rule": "one standard error over leave-one-photo-out folds",
               "heldout_error": err.tolist(), "heldout_mean": [float(x) for x in mean],
               "heldout_se": [float(x) for x in se], "stride": stride,
               "metric": "relative RMSE after one global scale, clipped pixels as lower bounds"},
        "chosen": LEVELS[chosen],
        "regions": regions_meta,
        "fell_back": fell_back,
        "level_share": {LEVELS[i]: float(np.mean(pix_level == i)) for i in range(top + 1)},
        "flash_scale": "unknown: absorbed into the albedo and lobe strengths",
        "falloff_exponent": k_fall,
        "timing_s": time.perf_counter() - t0,
    }
    if fell_back:
        warnings.warn("few-photo model: the photos do not support more than the flat-normal "
                      "Lambert + global-lobe baseline; it is used everywhere", stacklevel=2)
    return _as_model(out, stack, pix_level, meta, k_fall)


# -- the dictionary of a real capture --------------------------------------------------------------
#: The candidate dictionaries of a real few-photo capture: the libraries of
#: :func:`uvbrdf.library.core.load_library`, their union, and each with the analytic Lambert +
#: GGX atoms of :func:`uvbrdf.sampling.priors.analytic_atoms` appended.
DICTIONARIES: tuple[str, ...] = ("synthetic", "merl-nbrdf", "synthetic+merl-nbrdf",
                                 "synthetic+analytic", "merl-nbrdf+analytic",
                                 "synthetic+merl-nbrdf+analytic")
_ATOM_TRAITS = {"lambert": "fabric+diffuse-paint", "F1": "metal+metallic-paint",
                "F0": "acrylic+plastic"}
#: What a real few-photo capture (about nine hand-held flash photos, uncalibrated) is
#: reconstructed with: ``"few-photo"``, this module's nested model (``uvbrdf reconstruct
#: --model auto``), not a dictionary fit.  Chosen on the realistic suite by
#: ``benchmarks/fewphoto_dictionary.py`` (``benchmarks/results/fewphoto_dictionary.json``,
#: :func:`choose_real_capture_model`): no dictionary of :data:`DICTIONARIES` re-rendered the
#: left-out photos better than the flat Lambert + lobe baseline on every scene, and the nested
#: model contains that baseline and beat it on every scene (``benchmarks/few_photo.py``).
REAL_CAPTURE_MODEL = "few-photo"
#: Up to this many photos a capture is in the few-photo regime of :data:`REAL_CAPTURE_MODEL`
#: (the dictionary fit's cross-validation leaves one photo out up to the same count).
FEW_PHOTOS = 12


def real_capture_dictionary(spec: str, resolution: str = "medium", *, progress: bool = False
                            ) -> Any:
    """The dictionary named by ``spec``: library names joined by ``+``, ``analytic`` for the
    physically based atoms (a Lambertian and GGX lobes at two Fresnel ends, Walter et al. 2007;
    :func:`uvbrdf.sampling.priors.analytic_atoms`).

    Parameters
    ----------
    spec : str
        E.g. ``"synthetic"``, ``"synthetic+merl-nbrdf"`` or ``"merl-nbrdf+analytic"`` (one of
        :data:`DICTIONARIES`, or any ``+``-join of library names and ``analytic``).
    resolution : str
        The library grid (:func:`uvbrdf.library.core.load_library`).
    progress : bool

    Returns
    -------
    uvbrdf.library.dictionary.Library

    Examples
    --------
    >>> lib = real_capture_dictionary("synthetic+analytic", "coarse")
    >>> lib.names[-1], len(lib) == 109 + 21
    ('ggx-a0.7-F0', True)
    """
    from uvbrdf.library.core import load_library
    from uvbrdf.library.dictionary import Library
    from uvbrdf.sampling.priors import analytic_atoms

    parts = [p.strip() for p in str(spec).split("+")]
    if not parts or any(not p for p in parts) or parts == ["analytic"] \
            or len(set(parts)) != len(parts):
        raise UvbrdfError(f"dictionary {spec!r}: name one or more libraries joined by '+', "
                          f"optionally with 'analytic' (e.g. {DICTIONARIES[3]!r})")
    libs = [load_library(p, resolution, progress=progress) for p in parts if p != "analytic"]
    grid = libs[0].grid
    names = [n for lib in libs for n in lib.names]
    tables = [np.asarray(lib.table) for lib in libs]
    traits = [t for lib in libs for t in lib.traits]
    if "analytic" in parts:
        an, at = analytic_atoms(grid)
        names += list(an)
        tables.append(at)
        traits += [_ATOM_TRAITS["lambert" if n == "lambert" else n.rsplit("-", 1)[1]]
                   for n in an]
    if len(libs) == 1 and "analytic" not in parts:
        return libs[0]
    if len(set(names)) != len(names):
        raise UvbrdfError(f"dictionary {spec!r}: the libraries share material names")
    prov = {"source": f"uvbrdf.svbrdf.few_photo.real_capture_dictionary({spec!r})",
            "parts": {lib.provenance.get("source", p): len(lib) for p, lib in
                      zip([p for p in parts if p != "analytic"], libs, strict=True)}}
    return Library(names, np.concatenate(tables, 0), grid, traits, prov)


def choose_real_capture_model(errors: dict[str, dict[str, float]], baseline: dict[str, float],
                              nested: str = "few-photo") -> tuple[str, str]:
    """The model a real few-photo capture should use, from held-out errors on a suite.

    ``errors[candidate][scene]`` is a candidate's mean leave-one-photo-out error on a scene
    (relative RMSE after one global scale, :func:`heldout_scaled_error`): the dictionary fits
    and the nested few-photo model (key ``nested``); ``baseline[scene]`` the flat Lambert +
    lobe baseline's on the same folds.  Candidates missing a scene are not considered.  A
    dictionary qualifies only when it is below the baseline on **every** scene; the best
    qualifying one (largest mean relative gain :math:`1 - e/e_\\text{baseline}`) is chosen
    unless the nested model gains at least as much.  When no dictionary qualifies the nested
    model is chosen: it contains the baseline (its level 0) and falls back to it where the
    photos support nothing more.  Returns ``(candidate, reason)``.

    Examples
    --------
    >>> base = {"a": 0.5, "b": 0.4}
    >>> choose_real_capture_model({"few-photo": {"a": 0.3, "b": 0.35},
    ...                            "synthetic": {"a": 0.2, "b": 0.45}}, base)[0]
    'few-photo'
    >>> choose_real_capture_model({"few-photo": {"a": 0.45, "b": 0.39},
    ...                            "synthetic": {"a": 0.2, "b": 0.3}}, base)[0]
    'synthetic'
    """
    scenes = sorted(baseline)
    if not scenes:
        raise UvbrdfError("choose_real_capture_model: no scenes in the baseline's errors")

    def gain(c: str) -> float:
        return float(np.mean([1 - errors[c][s] / baseline[s] for s in scenes]))

    full = [c for c, row in errors.items()
            if all(s in row and np.isfinite(row[s]) for s in scenes)]
    dicts = [c for c in full if c != nested]
    ok = sorted(c for c in dicts if all(errors[c][s] < baseline[s] for s in scenes))
    if not ok:
        return nested, (f"no dictionary ({', '.join(sorted(dicts)) or 'none measured'}) "
                        "re-rendered left-out photos better than the flat Lambert + lobe "
                        "baseline on every scene; the nested model contains the baseline and "
                        "falls back to it where the photos support nothing more")
    best = max(ok, key=gain)
    if nested in full and gain(nested) >= gain(best):
        return nested, (f"its mean gain over the baseline ({100 * gain(nested):.0f} %) is at "
                        f"least the best dictionary's ({best}, {100 * gain(best):.0f} %)")
    return best, (f"below the baseline on every scene with the largest mean gain "
                  f"({100 * gain(best):.0f} %)")
