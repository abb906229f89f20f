r"""Analytic isotropic BRDF models, evaluable on directions or on half/difference angles.

Every model is a small frozen dataclass of per-channel parameters (scalars or arrays whose *last*
axis is RGB, shape (3,), broadcast against the samples) with

* ``eval(wi, wo)`` — unit light/view vectors in the local frame (z = normal), shape (..., 3) each,
  returning (..., 3) RGB values of :math:`f_r` in 1/sr, zero below the horizon;
* ``eval_angles(theta_h, theta_d, phi_d)`` — the same on Rusinkiewicz angles
(:mod:`uvbrdf.brdf.coords`);
* ``eval_nlv(n, l, v)`` — world-space normal, light and view vectors;
* ``univariate(theta_h, theta_d=0)`` — the collocated slice of the paper (Sec. 3).

The models (each cites its source):

* :class:`Lambert` — :math:`\rho_d/\pi`.
* :class:`CookTorrance` — Cook & Torrance (1982) *exactly as the paper's Eq. (1)*: Beckmann
  :math:`D` without the :math:`1/\pi` and with the :math:`(1-\rho_d)` weight, the V-groove
  :math:`G`, and a Fresnel term that is the constant :math:`F_0` (collocated, the paper's choice),
  Schlick's approximation or the exact dielectric Fresnel in :math:`\theta_d`.
* :class:`BlinnPhong` — Blinn (1977) with the normalisation used by Ngan et al. (2005).
* :class:`Ward` — isotropic Ward (1992), Ngan et al. (2005) form.
* :class:`AshikhminShirley` — Ashikhmin & Shirley (2000), Eqs. (4)-(5), isotropic :math:`n_u=n_v`.
* :class:`GGX` — Walter et al. (2007) microfacet model with the Smith GGX masking term.
"""

from __future__ import annotations

from dataclasses import dataclass, fields
from typing import TYPE_CHECKING, Any, ClassVar

if TYPE_CHECKING:
    from dataclasses import Field

import numpy as np
from numpy.typing import ArrayLike, NDArray

from uvbrdf.brdf.coords import half_diff_to_dirs, normalize, to_local
from uvbrdf.brdf.microfacet import beckmann_ndf, ggx_ndf, ggx_smith_g1, tan2_from_cos
from uvbrdf.errors import UvbrdfError

__all__ = [
    "AnalyticBRDF",
    "Lambert",
    "CookTorrance",
    "BlinnPhong",
    "Ward",
    "AshikhminShirley",
    "GGX",
    "schlick_fresnel",
    "dielectric_fresnel",
    "ior_from_f0",
    "MODELS",
]

Array = NDArray[np.float64]


# --------------------------------------------------------------------------------------------
# Fresnel
# --------------------------------------------------------------------------------------------
def schlick_fresnel(f0: ArrayLike, cos_d: ArrayLike) -> Array:
    r"""Schlick (1994): :math:`F = F_0 + (1 - F_0)(1 - \cos\theta_d)^5`.

    Examples
    --------
    >>> float(schlick_fresnel(0.04, 1.0)), float(schlick_fresnel(0.04, 0.0))
    (0.04, 1.0)
    """
    f0 = np.asarray(f0, float)
    c = np.clip(np.asarray(cos_d, float), 0.0, 1.0)
    return f0 + (1.0 - f0) * (1.0 - c) ** 5


def ior_from_f0(f0: ArrayLike) -> Array:
    r"""Real refractive index with normal-incidence reflectance :math:`F_0`:
    :math:`\eta = (1+\sqrt{F_0})/(1-\sqrt{F_0})`.

    Examples
    --------
    >>> round(float(ior_from_f0(0.04)), 6)
    1.5
    """
    s = np.sqrt(np.clip(np.asarray(f0, float), 0.0, 0.999999))
    return (1.0 + s) / (1.0 - s)


def dielectric_fresnel(eta: ArrayLike, cos_d: ArrayLike) -> Array:
    r"""Unpolarised Fresnel reflectance of a dielectric (Cook & Torrance 1982, Eq. 7):

    .. math:: F = \tfrac12 \frac{(g-c)^2}{(g+c)^2}
              \left[1 + \frac{(c(g+c)-1)^2}{(c(g-c)+1)^2}\right],\quad g^2 = \eta^2 + c^2 - 1.

    Examples
    --------
    >>> round(float(dielectric_fresnel(1.5, 1.0)), 6)
    0.04
    """
    c = np.clip(np.asarray(cos_d, float), 1e-12, 1.0)
    g = np.sqrt(np.asarray(eta, float) ** 2 + c**2 - 1.0)
    a = (g - c) / (g + c)
    b = (c * (g + c) - 1.0) / (c * (g - c) + 1.0)
    return 0.5 * a**2 * (1.0 + b**2)


# --------------------------------------------------------------------------------------------
# geometry shared by all models
# --------------------------------------------------------------------------------------------
@dataclass(frozen=True)
class _Geometry:
    cos_i: Array
    cos_o: Array
    cos_h: Array
    cos_d: Array

    @property
    def tan2_h(self) -> Array:
        return tan2_from_cos(self.cos_h)

    @property
    def above(self) -> NDArray[np.bool_]:
        return (self.cos_i > 0) & (self.cos_o > 0)


def _geometry(wi: ArrayLike, wo: ArrayLike) -> _Geometry:
    wi = np.asarray(wi, float)
    wo = np.asarray(wo, float)
    h = normalize(wi + wo)
    cos_d = np.clip(np.sum(wi * h, axis=-1), 0.0, 1.0)
    return _Geometry(wi[..., 2], wo[..., 2], np.clip(h[..., 2], -1.0, 1.0), cos_d)


def _p(x: ArrayLike) -> Array:
    """A parameter as an array whose last axis is RGB (scalars broadcast to 3)."""
    a = np.asarray(x, dtype=np.float64)
    return a if a.ndim and a.shape[-1] == 3 else np.broadcast_to(a[..., None], a.shape + (3,))


class AnalyticBRDF:
    """Base class: subclasses implement ``_eval(geometry) -> (..., 3)`` (above the horizon)."""

    name: ClassVar[str] = ""
    #: parameters that are per RGB channel (others are shared by the channels)
    per_channel: ClassVar[tuple[str, ...]] = ()
    if TYPE_CHECKING:  # every model is a dataclass: fields() and replace() take any of them
        __dataclass_fields__: ClassVar[dict[str, Field[Any]]]

    def params(self) -> dict[str, Array]:
        """The model's named parameters."""
        return {f.name: np.asarray(getattr(self, f.name)) for f in fields(self)}

    def _eval(self, g: _Geometry) -> Array:  # pragma: no cover - abstract
        raise NotImplementedError

    def eval(self, wi: ArrayLike, wo: ArrayLike) -> Array:
        """BRDF value (..., 3) for unit light ``wi`` and view ``wo`` in the local frame."""
        g = _geometry(wi, wo)
        with np.errstate(divide="ignore", invalid="ignore", over="ignore"):
            f = self._eval(_Geometry(*(x[..., None] for x in
                                       (g.cos_i, g.cos_o, g.cos_h, g.cos_d))))
        return np.where(g.above[..., None] & np.isfinite(f), f, 0.0)

    def eval_angles(self, theta_h: ArrayLike, theta_d: ArrayLike, phi_d: ArrayLike) -> Array:
        """BRDF value (..., 3) at Rusinkiewicz angles (radians)."""
        wi, wo = half_diff_to_dirs(theta_h, theta_d, phi_d)
        return self.eval(wi, wo)

    def eval_nlv(self, n: ArrayLike, l: ArrayLike, v: ArrayLike) -> Array:  # noqa: E741
        """BRDF value (..., 3) for world-space normal, light and view (unit or not)."""
        return self.eval(to_local(normalize(l), n), to_local(normalize(v), n))

    def univariate(self, theta_h: ArrayLike, theta_d: float = 0.0) -> Array:
        """The collocated slice rho(theta_h, theta_d, phi_d = pi/2) (phi_d = 0 if theta_d = 0).

        With a small flash/lens offset the half vector tilts away in the plane perpendicular to
        the offset, i.e. phi_d = pi/2 (Sec. 3, "a small, but fixed, offset").
        """
        th = np.asarray(theta_h, float)
        return self.eval_angles(th, np.full_like(th, theta_d), np.full_like(th, np.pi / 2))


# --------------------------------------------------------------------------------------------
# models
# --------------------------------------------------------------------------------------------
@dataclass(frozen=True)
class Lambert(AnalyticBRDF):
    r"""Lambertian reflector, :math:`f_r = \rho_d / \pi` (Lambert 1760).

    Examples
    --------
    >>> f = Lambert(albedo=(0.5, 0.5, 0.5)).eval_angles(0.2, 0.1, 0.0)
    >>> np.allclose(f, 0.5 / np.pi)
    True
    """

    albedo: ArrayLike = 0.5
    name: ClassVar[str] = "lambert"
    per_channel: ClassVar[tuple[str, ...]] = ("albedo",)

    def _eval(self, g: _Geometry) -> Array:
        return _p(self.albedo) / np.pi + 0.0 * g.cos_h


def _vgroove_g(g: _Geometry) -> Array:
    """Torrance-Sparrow V-groove masking/shadowing, min(1, 2 c_h c_o / c_d, 2 c_h c_i / c_d)."""
    cd = np.maximum(g.cos_d, 1e-12)
    return np.minimum(1.0, np.minimum(2 * g.cos_h * g.cos_o / cd, 2 * g.cos_h * g.cos_i / cd))


@dataclass(frozen=True)
class CookTorrance(AnalyticBRDF):
    r"""Cook-Torrance as written in Hui et al. (2017), Eq. (1), and its non-collocated form.

    .. math::
        \rho = \rho_d + \frac{(1-\rho_d)\, D\, G\, F}{\pi\, (\mathbf n\cdot\mathbf l)
               (\mathbf n\cdot\mathbf v)},\qquad
        D = \frac{e^{-\tan^2\theta_h/m^2}}{m^2\cos^4\theta_h},\qquad
        G = \min\!\Big(1, \frac{2\cos\theta_h\cos\theta_o}{\cos\theta_d},
                         \frac{2\cos\theta_h\cos\theta_i}{\cos\theta_d}\Big).

    In the collocated case :math:`\cos\theta_i=\cos\theta_o=\cos\theta_h`, :math:`\theta_d=0`,
    :math:`G = \min(1, 2\cos^2\theta_h)` and :math:`F = F_0`.  Note the paper's conventions:
    :math:`\rho_d` is the BRDF's additive floor itself (:math:`\rho(\pi/2) = \rho_d`, no
    :math:`1/\pi`), and Beckmann's :math:`D` carries no :math:`1/\pi`.

    Parameters
    ----------
    rho_d, F0 : per channel
    m : RMS slope (Beckmann roughness), shared or per channel.
    fresnel : {"constant", "schlick", "exact"}
        ``constant`` is the paper's collocated :math:`F=F_0`; ``schlick`` uses Schlick's
        approximation in :math:`\theta_d`; ``exact`` the dielectric Fresnel with
        :math:`\eta` from :func:`ior_from_f0`.

    Examples
    --------
    >>> ct = CookTorrance(rho_d=0.1, F0=0.5, m=0.2)
    >>> th = np.radians(10.0)
    >>> D = np.exp(-np.tan(th)**2 / 0.04) / (0.04 * np.cos(th)**4)
    >>> expect = 0.1 + 0.9 * D * 1.0 * 0.5 / (np.pi * np.cos(th)**2)
    >>> bool(np.allclose(ct.univariate(th), expect))
    True
    """

    rho_d: ArrayLike = 0.05
    F0: ArrayLike = 0.5
    m: ArrayLike = 0.2
    fresnel: str = "constant"
    name: ClassVar[str] = "cook-torrance"
    per_channel: ClassVar[tuple[str, ...]] = ("rho_d", "F0")

    def __post_init__(self) -> None:
        if self.fresnel not in ("constant", "schlick", "exact"):
            raise UvbrdfError(
                f"CookTorrance: fresnel must be 'constant', 'schlick' or 'exact', got "
                f"{self.fresnel!r}"
            )

    def fresnel_term(self, cos_d: Array) -> Array:
        f0 = _p(self.F0)
        if self.fresnel == "constant":
            return f0 + 0.0 * cos_d
        if self.fresnel == "schlick":
            return schlick_fresnel(f0, cos_d)
        return dielectric_fresnel(ior_from_f0(f0), cos_d)

    def _eval(self, g: _Geometry) -> Array:
        d = beckmann_ndf(g.cos_h, _p(self.m), g.tan2_h)        # includes the 1/pi
        rd = _p(self.rho_d)
        spec = d * _vgroove_g(g) * self.fresnel_term(g.cos_d) / (g.cos_i * g.cos_o)
        return rd + (1.0 - rd) * spec


@dataclass(frozen=True)
class BlinnPhong(AnalyticBRDF):
    r"""Normalised Blinn-Phong (Blinn 1977), in the form fitted by Ngan et al. (2005):

    .. math:: f_r = \frac{\rho_d}{\pi} + \rho_s \frac{n+2}{2\pi} \cos^n\theta_h .

    Examples
    --------
    >>> bp = BlinnPhong(rho_d=0.2, rho_s=0.1, n=50.0)
    >>> bool(np.allclose(bp.univariate(0.0), 0.2 / np.pi + 0.1 * 52 / (2 * np.pi)))
    True
    """

    rho_d: ArrayLike = 0.2
    rho_s: ArrayLike = 0.1
    n: ArrayLike = 50.0
    name: ClassVar[str] = "blinn-phong"
    per_channel: ClassVar[tuple[str, ...]] = ("rho_d", "rho_s")

    def _eval(self, g: _Geometry) -> Array:
        n = _p(self.n)
        return _p(self.rho_d) / np.pi + _p(self.rho_s) * (n + 2) / (2 * np.pi) * np.maximum(
            g.cos_h, 0.0) ** n


@dataclass(frozen=True)
class Ward(AnalyticBRDF):
    r"""Isotropic Ward (1992), "Measuring and modeling anisotropic reflection", Eq. (4):

    .. math:: f_r = \frac{\rho_d}{\pi} + \rho_s
              \frac{e^{-\tan^2\theta_h/\alpha^2}}{4\pi\alpha^2\sqrt{\cos\theta_i\cos\theta_o}}.

    Examples
    --------
    >>> w = Ward(rho_d=0.1, rho_s=0.05, alpha=0.1)
    >>> bool(np.allclose(w.univariate(0.0), 0.1 / np.pi + 0.05 / (4 * np.pi * 0.01)))
    True
    """

    rho_d: ArrayLike = 0.1
    rho_s: ArrayLike = 0.05
    alpha: ArrayLike = 0.1
    name: ClassVar[str] = "ward"
    per_channel: ClassVar[tuple[str, ...]] = ("rho_d", "rho_s")

    def _eval(self, g: _Geometry) -> Array:
        a2 = _p(self.alpha) ** 2
        lobe = np.exp(-g.tan2_h / a2) / (4 * np.pi * a2 * np.sqrt(g.cos_i * g.cos_o))
        return _p(self.rho_d) / np.pi + _p(self.rho_s) * lobe


@dataclass(frozen=True)
class AshikhminShirley(AnalyticBRDF):
    r"""Isotropic Ashikhmin & Shirley (2000), "An anisotropic Phong BRDF model", Eqs. (4), (5):

    .. math::
        f_s = \frac{n+1}{8\pi} \frac{\cos^n\theta_h}{\cos\theta_d \max(\cos\theta_i,\cos\theta_o)}
              F(\cos\theta_d),\quad F = R_s + (1-R_s)(1-\cos\theta_d)^5,

        f_d = \frac{28 R_d}{23\pi}(1-R_s)\Big(1-\big(1-\tfrac{\cos\theta_i}{2}\big)^5\Big)
              \Big(1-\big(1-\tfrac{\cos\theta_o}{2}\big)^5\Big).

    Examples
    --------
    >>> a = AshikhminShirley(R_d=0.3, R_s=0.05, n=100.0)
    >>> fd = 28 * 0.3 / (23 * np.pi) * 0.95 * (1 - 0.5**5) ** 2
    >>> bool(np.allclose(a.univariate(0.0), fd + 101 / (8 * np.pi) * 0.05))
    True
    """

    R_d: ArrayLike = 0.3
    R_s: ArrayLike = 0.05
    n: ArrayLike = 100.0
    name: ClassVar[str] = "ashikhmin-shirley"
    per_channel: ClassVar[tuple[str, ...]] = ("R_d", "R_s")

    def _eval(self, g: _Geometry) -> Array:
        n = _p(self.n)
        rs = _p(self.R_s)
        f = schlick_fresnel(rs, g.cos_d)
        spec = (n + 1) / (8 * np.pi) * np.maximum(g.cos_h, 0.0) ** n / (
            np.maximum(g.cos_d, 1e-12) * np.maximum(g.cos_i, g.cos_o)) * f
        diff = (28 * _p(self.R_d) / (23 * np.pi) * (1 - rs)
                * (1 - (1 - g.cos_i / 2) ** 5) * (1 - (1 - g.cos_o / 2) ** 5))
        return diff + spec


@dataclass(frozen=True)
class GGX(AnalyticBRDF):
    r"""GGX microfacet BRDF, Walter et al. (2007), "Microfacet models for refraction", Eqs. (33),
    (34), with Schlick's Fresnel and a Lambertian floor:

    .. math::
        f_r = \frac{\rho_d}{\pi} + \frac{F(\theta_d)\, D\, G_1(\theta_i) G_1(\theta_o)}
              {4\cos\theta_i\cos\theta_o},\quad
        D = \frac{\alpha^2}{\pi\cos^4\theta_h(\alpha^2 + \tan^2\theta_h)^2},\quad
        G_1 = \frac{2}{1 + \sqrt{1 + \alpha^2\tan^2\theta}}.

    Examples
    --------
    >>> g = GGX(rho_d=0.0, F0=1.0, alpha=0.5)
    >>> bool(np.allclose(g.univariate(0.0), 1 / (np.pi * 0.25) / 4))
    True
    """

    rho_d: ArrayLike = 0.1
    F0: ArrayLike = 0.04
    alpha: ArrayLike = 0.2
    name: ClassVar[str] = "ggx"
    per_channel: ClassVar[tuple[str, ...]] = ("rho_d", "F0")

    def _eval(self, g: _Geometry) -> Array:
        a = _p(self.alpha)
        d = ggx_ndf(g.cos_h, a, g.tan2_h)
        spec = schlick_fresnel(_p(self.F0), g.cos_d) * d * ggx_smith_g1(g.cos_i, a) \
            * ggx_smith_g1(g.cos_o, a) / (4 * g.cos_i * g.cos_o)
        return _p(self.rho_d) / np.pi + spec


#: model name -> class
MODELS: dict[str, type[AnalyticBRDF]] = {
    cls.name: cls for cls in (Lambert, CookTorrance, BlinnPhong, Ward, AshikhminShirley, GGX)
}
