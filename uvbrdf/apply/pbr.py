r"""A glTF 2.0 metallic-roughness material fitted per pixel to the recovered SV-BRDF.

Game engines and DCC tools (Blender, Unreal, three.js, Filament) render one BRDF, the glTF 2.0
metallic-roughness model (Khronos, *glTF 2.0 Specification*, Appendix B, "BRDF
Implementation"): a Lambertian base and a GGX / Trowbridge-Reitz microfacet lobe with the
separable (height-uncorrelated) Smith visibility and Schlick's Fresnel,

.. math::
    f = (1 - F)\,\frac{c_{diff}}{\pi} + F\,D\,V,\qquad
    F = f_0 + (1 - f_0)(1 - |\mathbf v\cdot\mathbf h|)^5,\qquad
    f_0 = \mathrm{mix}(0.04, \mathbf b, m),\quad c_{diff} = \mathrm{mix}(\mathbf b, 0, m),

.. math::
    D = \frac{\alpha^2}{\pi\,((\mathbf n\cdot\mathbf h)^2(\alpha^2 - 1) + 1)^2},\qquad
    V = \frac{1}{(|\mathbf n\cdot\mathbf l| + \sqrt{\alpha^2 + (1-\alpha^2)(\mathbf n\cdot
        \mathbf l)^2})\,(|\mathbf n\cdot\mathbf v| + \sqrt{\alpha^2 + (1-\alpha^2)(\mathbf n\cdot
        \mathbf v)^2})},

with base colour :math:`\mathbf b`, metallic :math:`m` and perceptual roughness :math:`r`,
:math:`\alpha = r^2` (:func:`gltf_brdf`).  The reconstruction's BRDF of pixel :math:`p`,
:math:`\hat\rho_p = \hat D\hat{\mathbf c}_p` (Hui et al. 2017, Sec. 4), is a mixture of full
tabulated exemplars; :func:`fit_gltf_material` finds the five glTF parameters that reproduce it
over the directions that matter (:func:`fit_directions`: half angles up to 75 deg, difference
angles up to 60 deg, both directions at least 5 deg above the horizon) in cosine-weighted
radiance :math:`\rho\cos\theta_i` under a cube-root (lightness-like, as CIE L*) error, so that
the dark diffuse floor counts as much as a bright highlight (of the powers 1/3, 1/2 and 1, it
gave the smallest difference in displayed 8-bit sRGB on the library materials of the tests).  It
is a grid search over roughness with metallic 0 or 1 and the base colour in closed form, then a
Levenberg-Marquardt polish of all five parameters in the box :math:`[0, 1]^5` from the best start
of each branch.

:func:`render_gltf` renders the fitted maps with the capture's image-formation model
(:math:`E\cos^k\alpha/r^2\,f\,(\mathbf n\cdot\mathbf l)^+`, as
:func:`uvbrdf.capture.shading.render_points`), and :func:`fit_report` compares them with the
reconstruction's own renderings (:meth:`~uvbrdf.svbrdf.result.Reconstruction.render`) under the
capture's flashes and under novel lights.
"""

from __future__ import annotations

from typing import TYPE_CHECKING, Any

import numpy as np
from numpy.typing import ArrayLike, NDArray

from uvbrdf.brdf.coords import half_diff_to_dirs, to_local
from uvbrdf.brdf.grid import Grid
from uvbrdf.brdf.microfacet import ggx_ndf
from uvbrdf.brdf.tabulated import TabulatedBRDF
from uvbrdf.common.metrics import relative_error
from uvbrdf.common.progress import progress_bar
from uvbrdf.errors import UvbrdfError
from uvbrdf.svbrdf.result import Reconstruction

if TYPE_CHECKING:
    from matplotlib.figure import Figure

__all__ = [
    "DIELECTRIC_F0",
    "gltf_brdf",
    "fit_directions",
    "exemplar_samples",
    "fit_gltf_material",
    "render_gltf",
    "fit_report",
    "fit_figure",
]

F32 = np.float32
#: glTF's dielectric specular reflectance at normal incidence (index of refraction 1.5)
DIELECTRIC_F0 = 0.04
_R_MIN = 0.03  # smallest perceptual roughness fitted (alpha = 9e-4)


def _ggx_terms(nl: NDArray, nv: NDArray, nh: NDArray, alpha: NDArray
               ) -> NDArray[np.float64]:
    r"""D * V of the glTF specular lobe (shapes broadcast): GGX's D
    (:func:`uvbrdf.brdf.microfacet.ggx_ndf`) times glTF's separable Smith visibility
    :math:`V = G_1 G_1 / (4 |n\cdot l| |n\cdot v|)` (glTF 2.0 Appendix B.3.2)."""
    a2 = alpha**2
    d = _ggx_d(nh, alpha)
    v = 1.0 / ((np.abs(nl) + np.sqrt(a2 + (1 - a2) * nl**2))
               * (np.abs(nv) + np.sqrt(a2 + (1 - a2) * nv**2)))
    return d * v


def _ggx_d(nh: NDArray, alpha: NDArray) -> NDArray[np.float64]:
    """GGX's D at n.h (zero where n.h <= 0, whose lobes glTF never evaluates)."""
    with np.errstate(divide="ignore", invalid="ignore"):
        return np.where(nh > 0, ggx_ndf(nh, alpha), 0.0)


def _half_terms(wi: NDArray, wo: NDArray) -> tuple[NDArray, NDArray, NDArray, NDArray]:
    """n.l, n.v, n.h, |v.h| of local-frame directions (..., 3)."""
    h = wi + wo
    h = h / np.maximum(np.linalg.norm(h, axis=-1, keepdims=True), 1e-12)
    return wi[..., 2], wo[..., 2], h[..., 2], np.abs(np.sum(wo * h, axis=-1))


def gltf_brdf(base_color: ArrayLike, metallic: ArrayLike, roughness: ArrayLike,
              wi: ArrayLike, wo: ArrayLike) -> NDArray[np.float64]:
    r"""The glTF 2.0 metallic-roughness BRDF (1/sr) for local-frame unit directions (z = normal).

    glTF 2.0 Specification, Appendix B.3 (the module text gives the formula).  ``base_color``
    (..., 3) linear, ``metallic`` and ``roughness`` (...) in [0, 1] (perceptual roughness,
    :math:`\alpha = r^2`), ``wi``, ``wo`` (..., 3), all broadcast together.  Zero where either
    direction is below the horizon.

    Examples
    --------
    >>> up = np.array([0.0, 0.0, 1.0])
    >>> float(gltf_brdf([0.5, 0.5, 0.5], 0.0, 1.0, up, up)[0]) > 0.5 * 0.96 / np.pi
    True
    >>> # a white metal at normal incidence: F = 1, so f = D V = 1 / (4 pi alpha^2)
    >>> bool(np.isclose(gltf_brdf([1, 1, 1], 1.0, 0.5, up, up)[0], 1 / (4 * np.pi * 0.25**2)))
    True
    """
    b = np.asarray(base_color, np.float64)
    m = np.asarray(metallic, np.float64)[..., None]
    r = np.asarray(roughness, np.float64)
    wi = np.asarray(wi, np.float64)
    wo = np.asarray(wo, np.float64)
    nl, nv, nh, vh = _half_terms(wi, wo)
    dv = _ggx_terms(nl, nv, nh, np.maximum(r, 1e-3) ** 2)[..., None]
    s = ((1.0 - vh) ** 5)[..., None]
    f0 = DIELECTRIC_F0 * (1 - m) + b * m
    fres = f0 + (1 - f0) * s
    f = (1 - fres) * (1 - m) * b / np.pi + fres * dv
    above = ((nl > 0) & (nv > 0))[..., None]
    return np.where(above, f, 0.0)


def fit_directions(theta_h_max_deg: float = 75.0, theta_d_deg: ArrayLike = (0, 15, 30, 45, 60),
                   phi_d_deg: ArrayLike = (0, 90), n_theta_h: int = 20,
                   min_elevation_deg: float = 5.0) -> tuple[NDArray[np.float64],
                                                           NDArray[np.float64]]:
    r"""Light and view directions (S, 3), local frame, over which the material is fitted.

    Half angles :math:`\theta_h = \theta_{max} u^2` for ``n_theta_h`` values of :math:`u` in
    [0, 1] (MERL's square-root spacing: dense near the specular peak, Matusik et al. 2003), each
    with every difference angle :math:`\theta_d` of ``theta_d_deg`` and, for
    :math:`\theta_d > 0`, every :math:`\phi_d` of ``phi_d_deg`` (an isotropic BRDF needs
    :math:`\phi_h = 0` only); pairs with a direction less than ``min_elevation_deg`` above the
    horizon are dropped.  :math:`\theta_d = 0` is the univariate slice the capture measured
    (Sec. 3), the rest are the directions novel lights see.

    Examples
    --------
    >>> wi, wo = fit_directions()
    >>> wi.shape == wo.shape, bool(np.all(wi[:, 2] > np.sin(np.radians(5))))
    (True, True)
    """
    th_max = np.radians(theta_h_max_deg)
    if not (0 < th_max < np.pi / 2 and n_theta_h >= 2):
        raise UvbrdfError("fit_directions: theta_h_max_deg must be in (0, 90) and n_theta_h >= 2")
    th = th_max * np.linspace(0, 1, n_theta_h) ** 2
    rows = []
    for td in np.radians(np.atleast_1d(np.asarray(theta_d_deg, np.float64))):
        for pd in ([0.0] if td == 0 else np.radians(np.atleast_1d(
                np.asarray(phi_d_deg, np.float64)))):
            rows.append(np.stack(np.broadcast_arrays(th, td, pd), -1))
    a = np.concatenate(rows)
    wi, wo = half_diff_to_dirs(a[:, 0], a[:, 1], a[:, 2])
    ok = (wi[:, 2] > np.sin(np.radians(min_elevation_deg))) & \
        (wo[:, 2] > np.sin(np.radians(min_elevation_deg)))
    return wi[ok], wo[ok]


def exemplar_samples(table: ArrayLike, grid: Grid, wi: ArrayLike, wo: ArrayLike
                     ) -> NDArray[np.float64]:
    """Exemplar BRDFs (K, grid.size, 3) at local directions (S, 3): (K, S, 3), trilinear,
    unmeasured cells as 0.

    Examples
    --------
    >>> g = Grid(8, 4, 4)
    >>> wi, wo = fit_directions(n_theta_h=4)
    >>> exemplar_samples(np.full((2, g.size, 3), 0.1), g, wi, wo).shape[0]
    2
    """
    t = np.asarray(table)
    if t.ndim != 3 or t.shape[1:] != (grid.size, 3):
        raise UvbrdfError(f"exemplar_samples: table must be (K, {grid.size}, 3), got {t.shape}")
    return np.stack([np.maximum(np.asarray(TabulatedBRDF(grid, t[k]).eval(
        wi, wo, interpolation="trilinear"), np.float64), 0) for k in range(t.shape[0])])


def _candidates(cos_i: NDArray, nl: NDArray, nv: NDArray, nh: NDArray, vh: NDArray,
                rough: NDArray) -> tuple[NDArray, NDArray, NDArray, NDArray]:
    """Per candidate (metallic 0/1 x roughness): f cos_i = A b + B, each (G, S)."""
    dv = _ggx_terms(nl[None], nv[None], nh[None], (rough**2)[:, None])  # R, S
    s = (1 - vh) ** 5
    f_d = DIELECTRIC_F0 + (1 - DIELECTRIC_F0) * s
    a0 = np.broadcast_to((1 - f_d) / np.pi, dv.shape)
    b0 = f_d * dv
    a1 = (1 - s) * dv
    b1 = s * dv
    a = np.concatenate([a0, a1]) * cos_i
    b = np.concatenate([b0, b1]) * cos_i
    met = np.r_[np.zeros(len(rough)), np.ones(len(rough))]
    return a, b, met, np.r_[rough, rough]


#: the per-sample geometry of :func:`_model`: cos_i, n.l, n.v, n.h and v.h
_Geo = tuple[NDArray, NDArray, NDArray, NDArray, NDArray]


def _model(x: NDArray, cos_i: NDArray, nl: NDArray, nv: NDArray, nh: NDArray, vh: NDArray,
           jacobian: bool = False) -> tuple[NDArray, ...]:
    """f cos_i (P, S, 3) for parameters x (P, 5) = (b_r, b_g, b_b, metallic, roughness), and
    with ``jacobian`` its derivatives by the pixel's own channel's base colour, by metallic and
    by roughness (each (P, S, 3); analytic)."""
    b = x[:, None, :3]
    m = x[:, None, 3:4]
    r = x[:, 4:5]
    alpha = r**2
    a2 = alpha**2
    q = nh**2 * (a2 - 1.0) + 1.0            # D = a2 / (pi q^2), for the derivative
    sl = np.sqrt(a2 + (1 - a2) * nl**2)
    sv = np.sqrt(a2 + (1 - a2) * nv**2)
    dv = _ggx_d(nh, alpha) / ((np.abs(nl) + sl) * (np.abs(nv) + sv))  # P, S
    s = ((1 - vh) ** 5)[None, :, None]
    c = cos_i[None, :, None]
    f0 = DIELECTRIC_F0 * (1 - m) + b * m
    fres = f0 + (1 - f0) * s
    dv3 = dv[..., None]
    f = ((1 - fres) * (1 - m) * b / np.pi + fres * dv3) * c
    if not jacobian:
        return (f,)
    one_s = 1 - s
    jb = (-m * one_s * (1 - m) * b / np.pi + (1 - fres) * (1 - m) / np.pi + m * one_s * dv3) * c
    db = (b - DIELECTRIC_F0) * one_s  # dF / dm
    jm = (-db * (1 - m) * b / np.pi - (1 - fres) * b / np.pi + db * dv3) * c
    # d ln(DV) / d alpha, then d alpha / d r = 2 r
    dln = 2 / alpha - 4 * alpha * nh**2 / q \
        - (alpha * (1 - nl**2) / sl) / (np.abs(nl) + sl) \
        - (alpha * (1 - nv**2) / sv) / (np.abs(nv) + sv)
    jr = fres * (dv * dln * 2 * r)[..., None] * c
    return f, jb, jm, jr


def _normal_equations(w: NDArray, res: NDArray, jb: NDArray, jm: NDArray, jr: NDArray
                      ) -> tuple[NDArray, NDArray]:
    """J^T W J (P, 5, 5) and J^T W r (P, 5) from the structured Jacobian."""
    p = w.shape[0]
    jtj = np.zeros((p, 5, 5))
    wb, wm, wr = w * jb, w * jm, w * jr
    ch = np.arange(3)
    jtj[:, ch, ch] = np.einsum("psc,psc->pc", wb, jb)
    jtj[:, ch, 3] = jtj[:, 3, ch] = np.einsum("psc,psc->pc", wb, jm)
    jtj[:, ch, 4] = jtj[:, 4, ch] = np.einsum("psc,psc->pc", wb, jr)
    jtj[:, 3, 3] = np.einsum("psc,psc->p", wm, jm)
    jtj[:, 3, 4] = jtj[:, 4, 3] = np.einsum("psc,psc->p", wm, jr)
    jtj[:, 4, 4] = np.einsum("psc,psc->p", wr, jr)
    jtr = np.empty((p, 5))
    jtr[:, :3] = np.einsum("psc,psc->pc", wb, res)
    jtr[:, 3] = np.einsum("psc,psc->p", wm, res)
    jtr[:, 4] = np.einsum("psc,psc->p", wr, res)
    return jtj, jtr


def _fit_chunk(y: NDArray, w: NDArray, geo: _Geo, cand: tuple[NDArray, ...],
               iterations: int) -> tuple[NDArray, NDArray, NDArray, NDArray]:
    """Fit parameters (P, 5) to targets y (P, S, 3) with weights w, once per branch: returns
    the dielectric fit and loss (metallic 0) and the metal fit and loss (metallic 1).

    The grid search keeps the best candidate of each branch; both are polished with their
    metallic held at the branch's value, so a coarse roughness grid that happens to favour the
    wrong branch cannot trap the fit in it, and the caller chooses the branch.
    """
    a, bb, met, rough = cand
    p = y.shape[0]
    wt = np.ascontiguousarray(w.transpose(0, 2, 1)).reshape(p * 3, -1)
    wy = np.ascontiguousarray((w * y).transpose(0, 2, 1)).reshape(p * 3, -1)
    saa, sab, sbb = wt @ (a * a).T, wt @ (a * bb).T, wt @ (bb * bb).T
    sya, syb = wy @ a.T, wy @ bb.T
    syy = np.einsum("ps,ps->p", wy, np.ascontiguousarray(y.transpose(0, 2, 1)).reshape(p * 3, -1))
    bcol = np.clip((sya - sab) / np.maximum(saa, 1e-300), 0, 1)
    loss = bcol**2 * saa + 2 * bcol * sab + sbb - 2 * bcol * sya - 2 * syb + syy[:, None]
    loss = loss.reshape(p, 3, -1).sum(1)
    bcol = bcol.reshape(p, 3, -1)
    starts = []
    for branch in (0.0, 1.0):
        cols = np.flatnonzero(met == branch)
        g = cols[np.argmin(loss[:, cols], axis=1)]
        x = np.empty((p, 5))
        x[:, :3] = np.take_along_axis(bcol, g[:, None, None], 2)[..., 0]
        x[:, 3] = met[g]
        x[:, 4] = rough[g]
        starts.append(x)
    lo = np.tile([0.0, 0, 0, 0, _R_MIN], (2 * p, 1))
    hi = np.ones((2 * p, 5))
    hi[:p, 3], lo[p:, 3] = 0.0, 1.0                 # each branch keeps its metallic
    x, cost = _polish(np.concatenate(starts), np.concatenate([y, y]), np.concatenate([w, w]),
                      geo, iterations, lo, hi)
    return x[:p], cost[:p], x[p:], cost[p:]


def _metal_pixels(metal_cost: NDArray, dielectric_cost: NDArray, margin: float,
                  size: int = 3) -> NDArray[np.bool_]:
    """(H, W) where the metal branch is used: where it beats the dielectric one by the factor
    ``margin``, at the pixel and in the majority of its ``size`` x ``size`` neighbourhood.

    Metallic is 0 or 1 for most real materials (glTF 2.0 specification, Sec. 3.9.2), and a
    material covers more than one pixel; a texel whose BRDF neither branch reproduces (a
    mixture of metal and dielectric exemplars, or brighter than glTF's bounded base colour
    allows) would otherwise take the branch of its own noisy costs, and a metal pixel among
    dielectric ones renders black away from its highlight: speckle.  A dielectric pick is never
    overruled (a metal forced on a dielectric texel renders black as well).

    Examples
    --------
    >>> c = np.ones((5, 5)); c[2, 2] = 0.1          # one pixel where the metal branch wins
    >>> bool(_metal_pixels(c, np.ones((5, 5)), 0.5).any())
    False
    """
    from scipy.ndimage import uniform_filter

    pick = metal_cost < margin * dielectric_cost
    return pick & (uniform_filter(pick.astype(np.float64), size, mode="nearest") > 0.5)


def _polish(x: NDArray, y: NDArray, w: NDArray, geo: _Geo, iterations: int,
            lo: NDArray | None = None, hi: NDArray | None = None) -> tuple[NDArray, NDArray]:
    """Levenberg-Marquardt on all five parameters, box-constrained (``lo`` / ``hi`` per
    parameter, or per pixel and parameter; default [0, 1]); returns x and loss."""
    p = len(x)
    lo = np.array([0, 0, 0, 0, _R_MIN]) if lo is None else lo
    hi = np.ones(5) if hi is None else hi
    f, jb, jm, jr = _model(x, *geo, jacobian=True)
    res = f - y
    cost = np.einsum("psc,psc->p", w * res, res)
    lam = np.full(p, 1e-3)
    eye = np.eye(5)
    for it in range(iterations):
        jtj, jtr = _normal_equations(w, res, jb, jm, jr)
        dg = np.maximum(np.einsum("pii->pi", jtj), 1e-300)
        delta = np.linalg.solve(jtj + (lam[:, None] * dg)[:, :, None] * eye,
                                -jtr[..., None])[..., 0]
        xn = np.clip(x + delta, lo, hi)
        last = it == iterations - 1
        out = _model(xn, *geo, jacobian=not last)
        rn = out[0] - y
        cn = np.einsum("psc,psc->p", w * rn, rn)
        better = cn < cost
        x[better], res[better], cost[better] = xn[better], rn[better], cn[better]
        if not last:
            jb[better], jm[better], jr[better] = (j[better] for j in out[1:])
        lam = np.where(better, lam * 0.3, lam * 10.0)
    return x, cost


def fit_gltf_material(rec: Reconstruction, directions: tuple[ArrayLike, ArrayLike] | None = None,
                      n_roughness: int = 64, iterations: int = 5, chunk: int = 1024,
                      power: float = 1 / 3, metal_margin: float = 0.5, progress: bool = False
                      ) -> dict[str, NDArray[np.float32]]:
    r"""Per-pixel glTF metallic-roughness parameters fitted to the reconstruction's BRDFs.

    For each pixel, the target is its BRDF :math:`\hat\rho_p = \hat D\hat{\mathbf c}_p`
    (Hui et al. 2017, Sec. 4) times :math:`\cos\theta_i` at the ``directions`` (default
    :func:`fit_directions`); the error is the squared difference of cube roots, linearised at
    the target (weights :math:`\tfrac19 (y + \epsilon)^{-4/3}`, :math:`\epsilon` 1 % of the
    pixel's mean): a lightness-like metric in which the diffuse floor counts as much as the
    highlight.  First a grid search over ``n_roughness`` perceptual roughnesses (0.03 .. 1,
    geometric steps) with metallic 0 or 1, where the model is linear in the base colour and each
    channel's base colour has a closed form (clipped to [0, 1]); then, from the best candidate
    of each of the two branches, ``iterations`` Levenberg-Marquardt steps on the base colour and
    roughness with the branch's metallic held (Marquardt 1963; analytic Jacobian, box [0, 1]).
    Metallic is 0 or 1 (glTF's guidance for most real materials; a mixture of dielectric
    exemplars is otherwise often matched about as well by a dark, partly metallic lobe): the
    metal branch where its error is below ``metal_margin`` times the dielectric one's, at the
    pixel and in the majority of its 3 x 3 neighbourhood (:func:`_metal_pixels`), so that a texel
    the glTF model cannot reproduce does not flip to a metal among dielectric neighbours and
    render as a black speck.
    ``power`` is the compression: 1/3 the cube root, 1 plain least squares of the
    cosine-weighted BRDF (weights :math:`p^2 (y+\epsilon)^{2p-2}`).

    Returns
    -------
    dict of float32 maps in the reconstruction's pixel order: ``base_color`` (H, W, 3) linear,
    ``metallic`` (H, W), ``roughness`` (H, W) perceptual (:math:`\alpha = r^2`), ``fit_error``
    (H, W): the relative RMS error of the fitted cosine-weighted BRDF over the directions,
    :math:`\sqrt{\sum w(f-y)^2/\sum w y^2}` (NaN where the pixel's BRDF is zero everywhere;
    such a pixel gets black, dielectric, roughness 1).

    Examples
    --------
    >>> from uvbrdf.apply.edit import _doc_reconstruction
    >>> m = fit_gltf_material(_doc_reconstruction())      # Lambertian albedo 0.8 | 0.2
    >>> b = m["base_color"][..., 0]
    >>> bool(abs(b[0, 0] - 0.8) < 0.05 and abs(b[0, -1] - 0.2) < 0.02), float(m["metallic"].max())
    (True, 0.0)
    """
    if n_roughness < 2 or iterations < 0 or chunk < 1 or not 0 < power <= 1 or \
            not 0 < metal_margin <= 1:
        raise UvbrdfError("fit_gltf_material: n_roughness >= 2, iterations >= 0, chunk >= 1, "
                          "power and metal_margin in (0, 1] needed")
    wi, wo = fit_directions() if directions is None else (
        np.asarray(directions[0], np.float64), np.asarray(directions[1], np.float64))
    if wi.ndim != 2 or wi.shape != wo.shape or wi.shape[1] != 3 or len(wi) < 6:
        raise UvbrdfError(f"fit_gltf_material: directions must be two (S, 3) arrays, S >= 6, got "
                          f"{wi.shape} and {wo.shape}")
    e = exemplar_samples(rec.exemplar_table, rec.grid, wi, wo)  # K, S, 3
    nl, nv, nh, vh = _half_terms(wi, wo)
    cos_i = np.maximum(nl, 0)
    geo = (cos_i, nl, nv, nh, vh)
    rough = np.geomspace(_R_MIN, 1.0, n_roughness)
    cand = _candidates(cos_i, nl, nv, nh, vh, rough)
    h, w = rec.shape
    ab = rec.abundances.reshape(h * w, rec.n_exemplars, 3).astype(np.float64)
    fits = np.zeros((2, h * w, 5))      # dielectric, metal
    costs = np.zeros((2, h * w))
    norm = np.ones(h * w)
    dead_all = np.zeros(h * w, bool)
    for p0 in progress_bar(range(0, h * w, chunk), desc="PBR fit", show=progress, unit="chunk",
                           leave=False):
        c = ab[p0:p0 + chunk]
        y = np.einsum("pkc,ksc->psc", c, e) * cos_i[None, :, None]
        ym = y.mean(axis=(1, 2), keepdims=True)
        dead = ~(ym[:, 0, 0] > 0)  # no reflectance at all (e.g. a pixel no photo saw)
        ym[dead] = 1.0
        wgt = power**2 * (np.where(dead[:, None, None], 0.0, y) + 0.01 * ym) ** (2 * power - 2)
        xd, cd, xm, cm = _fit_chunk(np.where(dead[:, None, None], 0.0, y), wgt, geo, cand,
                                    iterations)
        sl = slice(p0, p0 + chunk)
        fits[0, sl], costs[0, sl], fits[1, sl], costs[1, sl] = xd, cd, xm, cm
        norm[sl] = np.maximum(np.einsum("psc,psc->p", wgt, y * y), 1e-300)
        dead_all[sl] = dead
    metal = _metal_pixels(costs[1].reshape(h, w), costs[0].reshape(h, w), metal_margin).ravel()
    out = np.where(metal[:, None], fits[1], fits[0])
    out[dead_all] = (0.0, 0.0, 0.0, 0.0, 1.0)
    err = np.sqrt(np.where(metal, costs[1], costs[0]) / norm)
    err[dead_all] = np.nan
    out = out.reshape(h, w, 5)
    return {"base_color": out[..., :3].astype(F32), "metallic": out[..., 3].astype(F32),
            "roughness": out[..., 4].astype(F32), "fit_error": err.reshape(h, w).astype(F32)}


def render_gltf(maps: dict[str, NDArray], rec: Reconstruction, camera_positions: ArrayLike,
                light_positions: ArrayLike, light_intensities: ArrayLike,
                light_axes: ArrayLike | None = None, falloff_exponent: float = 0.0
                ) -> NDArray[np.float32]:
    r"""Render glTF maps on the reconstruction's geometry, (Q, H, W, 3) linear.

    :math:`I_p = E\cos^k\alpha/r^2\; f(\mathbf b_p, m_p, r_p; \mathbf l, \mathbf v)\,
    (\mathbf n_p\cdot\mathbf l)^+` with :func:`gltf_brdf`, the reconstruction's normals and
    world points and :func:`uvbrdf.capture.shading.geometry_at`: the image-formation model
    of :meth:`~uvbrdf.svbrdf.result.Reconstruction.render`, so the two compare pixel by pixel.

    Examples
    --------
    >>> from uvbrdf.apply.edit import _doc_reconstruction
    >>> rec = _doc_reconstruction()
    >>> m = {"base_color": np.full(rec.shape + (3,), 0.5), "metallic": np.zeros(rec.shape),
    ...      "roughness": np.ones(rec.shape)}
    >>> render_gltf(m, rec, [[0, 0, 0.3]], [[0, 0, 0.3]], [[1.0, 1, 1]]).shape
    (1, 4, 6, 3)
    """
    from uvbrdf.capture.image_formation import shaded_intensity
    from uvbrdf.capture.shading import geometry_at

    need = ("base_color", "metallic", "roughness")
    if any(k not in maps for k in need):
        raise UvbrdfError(f"render_gltf: maps need {need}; build them with fit_gltf_material()")
    cam = np.atleast_2d(np.asarray(camera_positions, np.float64))
    e = np.asarray(light_intensities, np.float64)
    e = np.broadcast_to(e if e.ndim == 2 else e.reshape(-1, 1), (len(cam), 3))
    geom = geometry_at(rec.world_points, cam, light_positions, e, light_axes, falloff_exponent)
    n = np.asarray(rec.normals, np.float64)
    n = np.where(np.all(np.isfinite(n), axis=-1, keepdims=True), n, [0.0, 0.0, 1.0])
    out = np.zeros(geom.irradiance.shape, F32)
    for q in range(len(cam)):
        wi = to_local(geom.light_dirs[q].astype(np.float64), n)
        wo = to_local(geom.view_dirs[q].astype(np.float64), n)
        f = gltf_brdf(maps["base_color"], maps["metallic"], maps["roughness"], wi, wo)
        out[q] = shaded_intensity(geom.irradiance[q], f, wi[..., 2], wo[..., 2], np.float64)
    return out


def _srgb8_rmse(pred: NDArray, ref: NDArray, exposure: float) -> float:
    """RMS difference in 8-bit sRGB levels of two linear image sets at one exposure."""
    from uvbrdf.common.colour import linear_to_srgb8

    a = linear_to_srgb8(np.asarray(pred, np.float64) * exposure).astype(np.float64)
    b = linear_to_srgb8(np.asarray(ref, np.float64) * exposure).astype(np.float64)
    return float(np.sqrt(np.mean((a - b) ** 2)))


def fit_report(rec: Reconstruction, maps: dict[str, NDArray], n_capture: int = 4,
               novel: dict[str, ArrayLike] | None = None, baseline: dict[str, NDArray] | None
               = None) -> dict[str, Any]:
    r"""How well the glTF material reproduces the reconstruction: renders of both, compared.

    Under ``n_capture`` of the capture's flash photos (evenly spaced; their cameras, flashes,
    intensities and falloff) and under ``novel`` lights (``camera_positions`` /
    ``light_positions`` (Q, 3), default :func:`uvbrdf.apply.relight.light_orbit` of 4 lights
    10 cm off axis, 30 cm up, an isotropic source with the capture's median intensity), the
    relative RMS difference :math:`\lVert I_{glTF} - I_{rec}\rVert / \lVert I_{rec}\rVert`
    over all pixels and channels, per image and overall
    (:func:`uvbrdf.common.metrics.relative_error`: NaN for a reference rendered black), and the
    RMS difference in 8-bit sRGB levels at one exposure (the 99th percentile of the
    reconstruction's renderings maps to white: the difference a person sees); ``baseline`` maps
    (e.g.
    :func:`uvbrdf.surface.mesh.pbr_maps`, roughness from the lobe width alone) are scored the
    same way for comparison.  Also the median and 95th percentile of the per-pixel BRDF fit
    error (``fit_error`` map).

    Returns
    -------
    dict with ``capture`` and ``novel`` (each ``rel_rmse``, ``per_image``, ``srgb8_rmse``, and
    ``baseline_rel_rmse`` / ``baseline_srgb8_rmse`` when a baseline is given),
    ``fit_error_median``, ``fit_error_p95``, ``capture_photos`` (indices), plus ``images``: the
    renderings (``capture_rec``, ``capture_gltf``, ``novel_rec``, ``novel_gltf``; (Q, H, W, 3)
    linear) for figures.
    """
    from uvbrdf.apply.relight import default_intensity, light_orbit
    from uvbrdf.common.colour import percentile_exposure as auto_exposure

    q_all = len(rec.camera_positions)
    if q_all == 0:
        raise UvbrdfError("fit_report: the reconstruction holds no capture photos")
    qs = np.unique(np.linspace(0, q_all - 1, max(1, min(n_capture, q_all))).round().astype(int))
    orbit = light_orbit(4) if novel is None else novel
    ncam = np.atleast_2d(np.asarray(orbit["camera_positions"], np.float64))
    nlig = np.atleast_2d(np.asarray(orbit["light_positions"], np.float64))
    if ncam.shape != nlig.shape or ncam.shape[1] != 3:
        raise UvbrdfError("fit_report: novel camera_positions and light_positions must be (Q, 3)")
    e0 = default_intensity(rec)
    cap_rec = np.stack([rec.render_photo(int(q)) for q in qs])
    cap_fit = render_gltf(maps, rec, rec.camera_positions[qs], rec.light_positions[qs],
                          rec.light_intensities[qs], rec.light_axes[qs], rec.falloff_exponent)
    nov_rec = np.stack([rec.render(c, li, e0) for c, li in zip(ncam, nlig, strict=True)])
    nov_fit = render_gltf(maps, rec, ncam, nlig, np.tile(e0, (len(ncam), 1)))
    out: dict[str, Any] = {}
    for key, ref, fit, args in (
            ("capture", cap_rec, cap_fit, (rec.camera_positions[qs], rec.light_positions[qs],
                                           rec.light_intensities[qs], rec.light_axes[qs],
                                           rec.falloff_exponent)),
            ("novel", nov_rec, nov_fit, (ncam, nlig, np.tile(e0, (len(ncam), 1))))):
        expo = auto_exposure(ref)
        d: dict[str, Any] = {"rel_rmse": float(relative_error(fit, ref)),
                             "per_image": [float(relative_error(f, r))
                                           for f, r in zip(fit, ref, strict=True)],
                             "srgb8_rmse": _srgb8_rmse(fit, ref, expo)}
        if baseline is not None:
            base = render_gltf(baseline, rec, *args)
            d["baseline_rel_rmse"] = float(relative_error(base, ref))
            d["baseline_srgb8_rmse"] = _srgb8_rmse(base, ref, expo)
        out[key] = d
    fe = np.asarray(maps.get("fit_error", np.full(rec.shape, np.nan)), np.float64)
    out["fit_error_median"] = float(np.nanmedian(fe)) if np.isfinite(fe).any() else float("nan")
    out["fit_error_p95"] = float(np.nanpercentile(fe, 95)) if np.isfinite(fe).any() else \
        float("nan")
    out["capture_photos"] = [int(q) for q in qs]
    out["images"] = {"capture_rec": cap_rec, "capture_gltf": cap_fit, "novel_rec": nov_rec,
                     "novel_gltf": nov_fit}
    return out


def fit_figure(rec: Reconstruction, report: dict[str, Any], max_columns: int = 4) -> Figure:
    """A matplotlib figure of :func:`fit_report`'s renderings: for each light (columns; capture
    flashes, then novel lights), the reconstruction's rendering above the glTF material's, both
    with the same exposure (the 99th percentile of the pair maps to white), and the relative
    RMS difference in the title.  Images are shown the right way up (+y at the top).

    Examples
    --------
    >>> from uvbrdf.apply.edit import _doc_reconstruction
    >>> rec = _doc_reconstruction()
    >>> fig = fit_figure(rec, fit_report(rec, fit_gltf_material(rec)))
    >>> len(fig.axes)
    8
    """
    import matplotlib.pyplot as plt

    from uvbrdf.common.colour import linear_to_srgb8
    from uvbrdf.common.colour import percentile_exposure as auto_exposure

    im = report.get("images", {})
    cols: list[tuple[str, NDArray, NDArray, float]] = []
    for key, label in (("capture", "capture flash"), ("novel", "novel light")):
        for i, (a, b) in enumerate(zip(im.get(f"{key}_rec", []), im.get(f"{key}_gltf", []),
                                       strict=True)):
            cols.append((f"{label} {i + 1}", a, b, report[key]["per_image"][i]))
    if not cols:
        raise UvbrdfError("fit_figure: the report holds no renderings; build it with fit_report()")
    sel = [cols[i] for i in np.unique(np.linspace(0, len(cols) - 1, min(max_columns, len(cols)))
                                      .round().astype(int))]
    sx, sy = np.sign(rec.world_points[0, 1, 0] - rec.world_points[0, 0, 0]), \
        np.sign(rec.world_points[1, 0, 1] - rec.world_points[0, 0, 1])

    def show(img: NDArray) -> NDArray:
        out = img[::-1] if sy > 0 else img
        return out[:, ::-1] if sx < 0 else out

    fig, axes = plt.subplots(2, len(sel), figsize=(2.6 * len(sel), 5.6), squeeze=False,
                             layout="constrained")
    for c, (title, a, b, err) in enumerate(sel):
        e = auto_exposure(np.concatenate([a, b]))
        for r, (img, who) in enumerate(((a, "reconstruction"), (b, "glTF material"))):
            ax = axes[r, c]
            ax.imshow(linear_to_srgb8(show(img) * e))
            ax.set_xticks([])
            ax.set_yticks([])
            if c == 0:
                ax.set_ylabel(who)
        axes[0, c].set_title(f"{title}\nrel. RMS diff. {100 * err:.1f} %", fontsize=9)
    fig.suptitle("glTF metallic-roughness fit vs. the tabulated SV-BRDF (same exposure per "
                 "column)", fontsize=10)
    return fig
