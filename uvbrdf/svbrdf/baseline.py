r"""The reference baseline of Sec. 4's evaluation: flat normals, per-pixel Lambert albedo and one
global specular lobe.

.. math::
    \rho_p(\theta_h) = \frac{a_p}{\pi} + k_s\,\frac{\exp(-\tan^2\theta_h/m^2)}
        {\pi m^2\cos^4\theta_h}\,\frac{1}{4\cos\theta_i\cos\theta_o},\qquad
    \mathbf n_p = \mathbf e_z,

with RGB albedo :math:`a_p \ge 0` per pixel and a Beckmann lobe (Cook & Torrance 1982) of one
roughness :math:`m` and one RGB strength :math:`k_s` for the whole sample.  It is fitted by
alternating exact least squares: for a grid of roughnesses, the albedos (per pixel, per channel)
and :math:`k_s` (global, per channel) solve a linear least-squares problem (block elimination of
the albedos); the roughness with the smallest residual wins.  An independent implementation of
Sec. 4 re-rendered held-out hand-held photos worse than this baseline; it is the bar the
reconstruction has to clear (notebook 04).
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np
from numpy.typing import ArrayLike, NDArray

from uvbrdf.brdf.microfacet import beckmann_ndf
from uvbrdf.capture.image_formation import render_point_light
from uvbrdf.capture.stack import AlignedStack
from uvbrdf.errors import UvbrdfError

__all__ = ["LambertLobeBaseline", "fit_baseline", "beckmann_lobe", "ROUGHNESS_GRID"]

F32 = np.float32
_UP = np.array([0.0, 0.0, 1.0])
#: The baseline's roughness grid (Beckmann m) of :func:`fit_baseline`.
ROUGHNESS_GRID = np.geomspace(0.03, 0.6, 16)


def beckmann_lobe(cos_h: ArrayLike, cos_i: ArrayLike, cos_o: ArrayLike, m: ArrayLike
                  ) -> NDArray[np.float64]:
    r"""Unit-strength Beckmann specular term :math:`D(\theta_h; m)/(4\cos\theta_i\cos\theta_o)`
    (:func:`uvbrdf.brdf.microfacet.beckmann_ndf`, Cook & Torrance 1982), cosines floored at 1e-6.

    Examples
    --------
    >>> round(float(beckmann_lobe(1.0, 1.0, 1.0, 0.5)), 6)    # 1 / (pi m^2 * 4)
    0.31831
    """
    ch = np.clip(np.asarray(cos_h, np.float64), 1e-6, 1.0)
    ci = np.clip(np.asarray(cos_i, np.float64), 1e-6, None)
    co = np.clip(np.asarray(cos_o, np.float64), 1e-6, None)
    return beckmann_ndf(ch, m) / (4 * ci * co)


@dataclass
class LambertLobeBaseline:
    """Fitted baseline: ``albedo`` (H, W, 3), global ``ks`` (3,) and roughness ``m``; flat normals.

    ``render(camera, light, intensity)`` gives linear RGB (H, W, 3) on the sample plane.
    """

    albedo: NDArray[np.float32]
    ks: NDArray[np.float64]
    m: float
    world_points: NDArray[np.float32]
    in_sample_error: float = float("nan")

    def render(self, camera_position: ArrayLike, light_position: ArrayLike,
               light_intensity: ArrayLike = 1.0, light_axis: ArrayLike | None = None,
               falloff_exponent: float = 0.0) -> NDArray[np.float32]:
        """Render the baseline for one camera and point light (same conventions as
        :meth:`uvbrdf.svbrdf.result.Reconstruction.render`; the forward model of
        :func:`uvbrdf.capture.image_formation.render_point_light`)."""
        axis = None if light_axis is None or not falloff_exponent else light_axis
        return render_point_light(self.world_points, _UP, camera_position, light_position,
                                  self._rho, light_intensity, axis,
                                  falloff_exponent if axis is not None else 0.0)

    def _rho(self, ld: NDArray, vd: NDArray) -> NDArray[np.float64]:
        h = ld + vd
        h /= np.linalg.norm(h, axis=-1, keepdims=True)
        spec = beckmann_lobe(h[..., 2], ld[..., 2], vd[..., 2], self.m)
        return self.albedo / np.pi + self.ks * spec[..., None]


def fit_baseline(stack: AlignedStack, roughness: ArrayLike | None = None) -> LambertLobeBaseline:
    """Fit flat-normal Lambert albedo per pixel + one global Beckmann lobe to a stack.

    Exact least squares for every roughness of the grid (albedos eliminated per pixel; the
    non-negativity of albedo and strength is enforced by clipping, which is exact when the
    unconstrained solution is feasible, the usual case).

    Examples
    --------
    >>> # base = fit_baseline(stack); base.render([0, 0, .3], [.1, 0, .3], 1.0)
    """
    ms = ROUGHNESS_GRID if roughness is None else np.asarray(roughness, float)
    q = stack.n_photos
    h, w = stack.shape
    if q == 0 or h * w == 0:
        raise UvbrdfError("fit_baseline: the stack is empty")
    if ms.size == 0:
        raise UvbrdfError("fit_baseline: roughness is an empty grid; pass at least one value")
    g = stack.geometry()
    ld = g.light_dirs.astype(np.float64)
    vd = g.view_dirs.astype(np.float64)
    hv = ld + vd
    hv /= np.linalg.norm(hv, axis=-1, keepdims=True)
    cos_i = np.clip(ld[..., 2], 0, None)
    front = ((ld[..., 2] > 0) & (vd[..., 2] > 0)).astype(np.float64)
    s = g.irradiance.astype(np.float64) * (cos_i * front)[..., None]          # Q, H, W, 3
    y = np.nan_to_num(stack.intensities.astype(np.float64))
    wv = (stack.valid & np.all(np.isfinite(stack.intensities), -1)).astype(np.float64)[..., None]
    # the per-pixel sums of the normal equations, expanded so that each roughness costs three
    # weighted sums over the photos of its lobe (same least squares, no (Q, H, W, 3) columns
    # per roughness): A = s / pi (diffuse column), B = s * lobe (specular column)
    ws2 = wv * s * s
    wsy = wv * s * y
    aa = ws2.sum(0) / np.pi**2
    ay = wsy.sum(0) / np.pi
    yy = np.sum(wv * y * y, 0)
    safe = np.where(aa > 0, aa, 1)
    best = None
    for m in ms:
        lob = beckmann_lobe(hv[..., 2], ld[..., 2], vd[..., 2], m)
        # per pixel: y = a * A + ks * B ; eliminate a: a = (A.y - ks A.B) / A.A
        ab = np.einsum("qhwc,qhw->hwc", ws2, lob) / np.pi
        bb = np.einsum("qhwc,qhw->hwc", ws2, lob * lob)
        by = np.einsum("qhwc,qhw->hwc", wsy, lob)
        num = np.sum(by - ab * ay / safe, axis=(0, 1))
        den = np.sum(bb - ab**2 / safe, axis=(0, 1))
        ks = np.maximum(np.where(den > 0, num / np.where(den > 0, den, 1), 0), 0)
        a = np.maximum((ay - ks * ab) / safe, 0) * (aa > 0)
        # sum_q w (a A + ks B - y)^2, expanded in the same sums
        err = float(np.sum(yy + a * (a * aa - 2 * ay) + ks * (ks * bb - 2 * by)
                           + 2 * a * ks * ab))
        if best is None or err < best[0]:
            best = (err, m, ks, a)
    assert best is not None                 # checked above: the roughness grid is not empty
    err, m, ks, a = best
    tot = float(np.sum(wv * y**2))
    return LambertLobeBaseline(a.astype(F32), ks, float(m), stack.world_points,
                               float(np.sqrt(err / tot)) if tot > 0 else float("nan"))
