r"""The project's own synthetic material library: ~100 analytic materials spanning what MERL spans.

The MERL database (Matusik et al. 2003) cannot be shipped with the project, so this module
defines a library of its own from analytic reflectance lobes. It is deterministic (all values
come from the definitions below and from one fixed-seed :class:`numpy.random.Generator`, so the
tabulated bytes are the same on every run) and mirrors MERL's families:

* **metals** with sharp and broad lobes: a GGX microfacet lobe (Walter et al. 2007) with the
  exact unpolarised *conductor* Fresnel term of complex index :math:`n + ik` (per RGB channel),
  which turns every metal white-ish at grazing :math:`\theta_d`;
* **metallic paints**: a coloured diffuse base plus a broad tinted "flake" lobe (aluminium
  conductor Fresnel times the flake colour), under a clear
  dielectric coat whose transmission :math:`(1-F(\theta_i))(1-F(\theta_o))` dims the base at
  grazing angles; two-layer metals are a conductor under such a coat;
* **acrylics, plastics, phenolics**: a coloured diffuse body under a dielectric (exact Fresnel in
  :math:`\theta_d`) GGX/Beckmann lobe of sharp to moderate width;
* **fabrics**: an Oren-Nayar (1994) rough-diffuse base with a "sheen" lobe (the Charlie
  distribution of Estevez & Kulla 2017, with Ashikhmin & Premoze's 2007 denominator) that rises
  towards grazing angles, and a retro-reflective lobe that peaks when light and view coincide
  (:math:`\theta_d = 0`), as in velvet and felt;
* **diffuse paints**: Oren-Nayar with a faint broad dielectric gloss;
* woods, rubbers and stones: combinations of the above.

Values are on MERL's scale: :math:`f_r` in 1/sr after MERL's colour scales (diffuse albedos
0.03-0.9, i.e. :math:`f_r` about 0.01-0.3; the sharpest metal peaks reach a few hundred 1/sr).

Trait labels follow the three groups of Hui et al. (2017), Sec. 5.2 (:data:`TRAITS`). Materials
outside the three named families go to the closest group: lacquered woods, rubbers, polished
stones and ceramics (a coloured body under a dielectric gloss) to ``"acrylic+plastic"``;
unfinished woods and rough stones (matte, rough diffuse) to ``"fabric+diffuse-paint"``;
metallic minerals (hematite-like) to ``"metal+metallic-paint"``.
"""

from __future__ import annotations

import hashlib
from collections.abc import Callable, Sequence
from dataclasses import dataclass, field

import numpy as np
from numpy.typing import ArrayLike, NDArray

from uvbrdf.brdf.coords import half_diff_to_dirs, normalize
from uvbrdf.brdf.microfacet import beckmann_ndf, beckmann_smith_g1, ggx_ndf, ggx_smith_g1

__all__ = [
    "TRAITS",
    "SYNTHETIC_VERSION",
    "SYNTHETIC_SEED",
    "Geometry",
    "geometry",
    "conductor_fresnel",
    "dielectric_fresnel_exact",
    "Lambertian",
    "OrenNayar",
    "Microfacet",
    "Sheen",
    "Retro",
    "Coat",
    "SyntheticMaterial",
    "synthetic_materials",
    "definition_hash",
]

#: The three material-trait groups of Hui et al. (2017), Sec. 5.2, in a fixed order.
TRAITS: tuple[str, str, str] = ("metal+metallic-paint", "fabric+diffuse-paint", "acrylic+plastic")

#: Bump when the definitions change; part of the cache key of tabulated libraries.
SYNTHETIC_VERSION = 1
#: Seed of the generator that jitters the definitions (same seed, same bytes).
SYNTHETIC_SEED = 2017

Array = NDArray[np.float64]
RGB = tuple[float, float, float]


# --------------------------------------------------------------------------------------------
# geometry
# --------------------------------------------------------------------------------------------
@dataclass(frozen=True)
class Geometry:
    """Cosines of one batch of (light, view) pairs, each of shape (..., 1) to broadcast on RGB.

    ``cos_phi`` is the cosine of the azimuth difference between ``wi`` and ``wo`` (0 when either
    is the normal), used by Oren-Nayar.
    """

    cos_i: Array
    cos_o: Array
    cos_h: Array
    cos_d: Array
    cos_phi: Array

    @property
    def above(self) -> NDArray[np.bool_]:
        return ((self.cos_i > 0) & (self.cos_o > 0))[..., 0]


def geometry(wi: ArrayLike, wo: ArrayLike) -> Geometry:
    """Geometry of unit light/view directions (..., 3) in the local frame (z = normal).

    Examples
    --------
    >>> g = geometry([0.0, 0.0, 1.0], [0.6, 0.0, 0.8])
    >>> float(g.cos_o[0]), round(float(g.cos_d[0]), 6)
    (0.8, 0.948683)
    """
    wi = np.asarray(wi, dtype=np.float64)
    wo = np.asarray(wo, dtype=np.float64)
    wi, wo = np.broadcast_arrays(wi, wo)
    h = normalize(wi + wo)
    cos_d = np.clip(np.sum(wi * h, axis=-1), 0.0, 1.0)
    pi = np.hypot(wi[..., 0], wi[..., 1])
    po = np.hypot(wo[..., 0], wo[..., 1])
    dot = wi[..., 0] * wo[..., 0] + wi[..., 1] * wo[..., 1]
    den = pi * po
    cos_phi = np.divide(dot, den, out=np.zeros_like(dot), where=den > 1e-12)
    return Geometry(*(np.asarray(x)[..., None] for x in (
        wi[..., 2], wo[..., 2], np.clip(h[..., 2], -1.0, 1.0), cos_d, np.clip(cos_phi, -1, 1))))


# --------------------------------------------------------------------------------------------
# Fresnel terms
# --------------------------------------------------------------------------------------------
def conductor_fresnel(n: ArrayLike, k: ArrayLike, cos_t: ArrayLike) -> Array:
    r"""Exact unpolarised Fresnel reflectance of a conductor with complex index :math:`n + ik`.

    The standard closed form (e.g. Pharr, Jakob & Humphreys, *Physically Based Rendering*, 3rd
    ed., Sec. 8.2.1, ``FrConductor``), with :math:`a^2+b^2 =
    \sqrt{(n^2-k^2-\sin^2\theta)^2 + 4n^2k^2}`:

    .. math::
        R_s = \frac{a^2+b^2 - 2a\cos\theta + \cos^2\theta}{a^2+b^2 + 2a\cos\theta + \cos^2\theta},
        \quad
        R_p = R_s\,\frac{(a^2+b^2)\cos^2\theta - 2a\cos\theta\sin^2\theta + \sin^4\theta}
                        {(a^2+b^2)\cos^2\theta + 2a\cos\theta\sin^2\theta + \sin^4\theta},

    :math:`F = (R_s + R_p)/2`. At normal incidence :math:`F = ((n-1)^2+k^2)/((n+1)^2+k^2)`.

    Examples
    --------
    >>> round(float(conductor_fresnel(0.2, 3.0, 1.0)), 6)   # ((0.2-1)^2+9)/((1.2)^2+9)
    0.923372
    >>> float(conductor_fresnel(0.2, 3.0, 0.0))
    1.0
    """
    n = np.asarray(n, dtype=np.float64)
    k = np.asarray(k, dtype=np.float64)
    c = np.clip(np.asarray(cos_t, dtype=np.float64), 0.0, 1.0)
    c2 = c * c
    s2 = 1.0 - c2
    t0 = n * n - k * k - s2
    a2b2 = np.sqrt(t0 * t0 + 4.0 * n * n * k * k)
    a = np.sqrt(np.maximum(0.5 * (a2b2 + t0), 0.0))
    t2 = 2.0 * a * c
    rs = (a2b2 + c2 - t2) / (a2b2 + c2 + t2)
    t3 = a2b2 * c2 + s2 * s2
    t4 = t2 * s2
    rp = rs * (t3 - t4) / np.maximum(t3 + t4, 1e-300)
    return np.where(c > 0, 0.5 * (rs + rp), 1.0)


def dielectric_fresnel_exact(eta: ArrayLike, cos_t: ArrayLike) -> Array:
    r"""Unpolarised Fresnel reflectance of a dielectric of real index :math:`\eta` (from air).

    The conductor formula with :math:`k = 0` (:func:`conductor_fresnel`); equal to Cook &
    Torrance's (1982) Eq. 7 (:func:`uvbrdf.brdf.models.dielectric_fresnel`).

    Examples
    --------
    >>> round(float(dielectric_fresnel_exact(1.5, 1.0)), 6)
    0.04
    """
    return conductor_fresnel(eta, 0.0, cos_t)


# --------------------------------------------------------------------------------------------
# lobes (each: frozen dataclass of plain floats/tuples, ``f(g) -> (..., 3)`` above the horizon)
# --------------------------------------------------------------------------------------------
def _rgb(x: float | Sequence[float]) -> Array:
    a = np.asarray(x, dtype=np.float64)
    return np.broadcast_to(a, (3,)) if a.ndim == 0 else a


@dataclass(frozen=True)
class Lambertian:
    r"""Lambertian lobe :math:`\rho/\pi` (albedo per channel)."""

    albedo: RGB

    def f(self, g: Geometry) -> Array:
        return _rgb(self.albedo) / np.pi + 0.0 * g.cos_h


@dataclass(frozen=True)
class OrenNayar:
    r"""Rough diffuse lobe of Oren & Nayar (1994), "Generalization of Lambert's reflectance model",
    qualitative model (their Eq. 30):

    .. math::
        f = \frac{\rho}{\pi}\big(A + B \max(0, \cos(\phi_i-\phi_o)) \sin\alpha \tan\beta\big),
        \quad A = 1 - \frac{\sigma^2}{2(\sigma^2+0.33)},\ B = \frac{0.45\sigma^2}{\sigma^2+0.09},

    :math:`\alpha = \max(\theta_i,\theta_o)`, :math:`\beta = \min(\theta_i,\theta_o)`; it
    back-scatters (brighter when light and view coincide) for :math:`\sigma > 0`.
    """

    albedo: RGB
    sigma: float = 0.3

    def f(self, g: Geometry) -> Array:
        s2 = self.sigma**2
        a = 1.0 - 0.5 * s2 / (s2 + 0.33)
        b = 0.45 * s2 / (s2 + 0.09)
        cmin = np.clip(np.minimum(g.cos_i, g.cos_o), 0.0, 1.0)
        cmax = np.clip(np.maximum(g.cos_i, g.cos_o), 1e-12, 1.0)
        sin_alpha = np.sqrt(1.0 - cmin**2)
        tan_beta = np.sqrt(1.0 - cmax**2) / cmax
        return _rgb(self.albedo) / np.pi * (a + b * np.maximum(g.cos_phi, 0.0) * sin_alpha
                                            * tan_beta)


@dataclass(frozen=True)
class Microfacet:
    r"""Microfacet specular lobe (Walter et al. 2007, Eq. 20) with a choice of NDF and Fresnel:

    .. math:: f = w\,\frac{F(\theta_d)\, D(\theta_h)\, G_1(\theta_i) G_1(\theta_o)}
                      {4\cos\theta_i\cos\theta_o}.

    ``distribution`` is ``"ggx"`` (Walter Eq. 33, Smith :math:`G_1` Eq. 34) or ``"beckmann"``
    (Eq. 25, with Walter's rational approximation of Smith's :math:`G_1`, Eq. 27).
    The Fresnel term is the conductor one (:func:`conductor_fresnel`) when ``k`` is given, else
    the dielectric one of index ``eta``; ``weight`` tints the lobe per channel.
    """

    alpha: float
    eta: RGB | float = 1.5
    k: RGB | float | None = None
    weight: RGB | float = 1.0
    distribution: str = "ggx"

    def fresnel(self, c: Array) -> Array:
        if self.k is None:
            return dielectric_fresnel_exact(_rgb(self.eta), c)
        return conductor_fresnel(_rgb(self.eta), _rgb(self.k), c)

    def f(self, g: Geometry) -> Array:
        g1: Callable[[ArrayLike, ArrayLike], NDArray[np.float64]]
        if self.distribution == "ggx":
            d = ggx_ndf(g.cos_h, self.alpha)
            g1 = ggx_smith_g1
        else:
            d = beckmann_ndf(g.cos_h, self.alpha)
            g1 = beckmann_smith_g1
        return (_rgb(self.weight) * self.fresnel(g.cos_d) * d * g1(g.cos_i, self.alpha)
                * g1(g.cos_o, self.alpha) / (4.0 * g.cos_i * g.cos_o))


@dataclass(frozen=True)
class Sheen:
    r"""Cloth sheen: the "Charlie" inverted distribution of Estevez & Kulla (2017),
    :math:`D = (2 + 1/r)\sin^{1/r}\theta_h / (2\pi)`, with the smooth denominator of Ashikhmin &
    Premoze (2007), "Distribution-based BRDFs":

    .. math:: f = c\,\frac{D(\theta_h)}{4(\cos\theta_i + \cos\theta_o - \cos\theta_i\cos\theta_o)}.

    It vanishes at the mirror direction and rises towards grazing :math:`\theta_h` (velvet).
    """

    color: RGB
    roughness: float = 0.4

    def f(self, g: Geometry) -> Array:
        inv = 1.0 / self.roughness
        sin_h = np.sqrt(np.clip(1.0 - g.cos_h**2, 0.0, 1.0))
        d = (2.0 + inv) * sin_h**inv / (2.0 * np.pi)
        den = 4.0 * np.maximum(g.cos_i + g.cos_o - g.cos_i * g.cos_o, 1e-12)
        return _rgb(self.color) * d / den


@dataclass(frozen=True)
class Retro:
    r"""A phenomenological retro-reflective lobe (fibres that send light back to the source):

    .. math:: f = \frac{c}{\pi}\,\exp\!\big(-\theta_d^2/w^2\big),

    maximal when light and view coincide (:math:`\theta_d = 0`, the collocated setting of the
    paper) and symmetric in :math:`\omega_i, \omega_o` (reciprocal). It makes the collocated slice
    brighter than the rest of the BRDF, a case univariate sampling cannot see.
    """

    color: RGB
    width: float = 0.3

    def f(self, g: Geometry) -> Array:
        td = np.arccos(np.clip(g.cos_d, -1.0, 1.0))
        return _rgb(self.color) / np.pi * np.exp(-(td / self.width) ** 2)


@dataclass(frozen=True)
class Coat:
    r"""A clear dielectric coat over a base: :math:`f = f_{\rm coat} +
    T(\theta_i)\,T(\theta_o)\, e^{-\tau(1/\cos\theta_i + 1/\cos\theta_o)} f_{\rm base}`,
    with :math:`T = 1 - F_{\eta}(\cos\theta)` (exact dielectric Fresnel) and a per-channel
    absorption depth ``tau`` (0 = clear). A common layered approximation (e.g. Weidlich &
    Wilkie 2007, "Arbitrarily layered micro-facet surfaces", without refraction of the lobes).
    """

    alpha: float = 0.03
    eta: float = 1.5
    tau: RGB | float = 0.0
    distribution: str = "ggx"

    def lobe(self) -> Microfacet:
        return Microfacet(self.alpha, self.eta, None, 1.0, self.distribution)

    def transmit(self, g: Geometry) -> Array:
        t = ((1.0 - dielectric_fresnel_exact(self.eta, g.cos_i))
             * (1.0 - dielectric_fresnel_exact(self.eta, g.cos_o)))
        tau = _rgb(self.tau)
        if np.any(tau > 0):
            ci = np.maximum(g.cos_i, 1e-6)
            co = np.maximum(g.cos_o, 1e-6)
            t = t * np.exp(-tau * (1.0 / ci + 1.0 / co))
        return t


Lobe = Lambertian | OrenNayar | Microfacet | Sheen | Retro


@dataclass(frozen=True)
class SyntheticMaterial:
    """One synthetic material: base lobes, an optional clear coat, a name, family and trait.

    Examples
    --------
    >>> m = SyntheticMaterial("grey", "fabric+diffuse-paint", "diffuse-paint",
    ...                       (Lambertian((0.5, 0.5, 0.5)),))
    >>> w = np.array([0.0, 0.0, 1.0])
    >>> bool(np.allclose(m.eval(w, w), 0.5 / np.pi))
    True
    """

    name: str
    trait: str
    family: str
    lobes: tuple[Lobe, ...]
    coat: Coat | None = None
    description: str = field(default="", compare=False)

    def eval_geometry(self, g: Geometry) -> Array:
        """BRDF (..., 3) for a precomputed :class:`Geometry` (no horizon test)."""
        base: Array | float = 0.0
        for lobe in self.lobes:
            base = base + lobe.f(g)
        if self.coat is None:
            return base + 0.0 * g.cos_h
        return self.coat.lobe().f(g) + self.coat.transmit(g) * base

    def eval(self, wi: ArrayLike, wo: ArrayLike) -> Array:
        """BRDF (..., 3) in 1/sr for unit light/view directions in the local frame; 0 below the
        horizon."""
        g = geometry(wi, wo)
        with np.errstate(divide="ignore", invalid="ignore", over="ignore"):
            f = self.eval_geometry(g)
        ok = g.above[..., None] & np.isfinite(f)
        return np.where(ok, f, 0.0)

    def eval_angles(self, theta_h: ArrayLike, theta_d: ArrayLike, phi_d: ArrayLike) -> Array:
        """BRDF (..., 3) at Rusinkiewicz angles (radians)."""
        wi, wo = half_diff_to_dirs(theta_h, theta_d, phi_d)
        return self.eval(wi, wo)


# --------------------------------------------------------------------------------------------
# the library definition
# --------------------------------------------------------------------------------------------
#: Approximate complex refractive indices (n, k) at about 650 / 550 / 450 nm (red, green, blue),
#: rounded from common optical-constant tables (refractiveindex.info); good to ~10 %, which is
#: all a plausible colour needs.
METAL_NK: dict[str, tuple[RGB, RGB]] = {
    "gold": ((0.18, 0.42, 1.37), (3.42, 2.35, 1.77)),
    "copper": ((0.27, 0.68, 1.32), (3.61, 2.63, 2.29)),
    "brass": ((0.44, 0.53, 1.09), (3.70, 2.77, 1.83)),
    "bronze": ((0.60, 0.85, 1.20), (3.30, 2.60, 2.10)),
    "silver": ((0.16, 0.12, 0.14), (4.83, 3.12, 2.15)),
    "aluminium": ((1.66, 0.88, 0.52), (9.22, 6.27, 4.84)),
    "chrome": ((3.10, 3.18, 2.30), (3.30, 3.33, 3.13)),
    "steel": ((2.87, 2.95, 2.65), (3.03, 2.93, 2.81)),
    "nickel": ((1.98, 1.80, 1.65), (3.74, 3.27, 2.86)),
    "titanium": ((2.74, 2.54, 2.27), (3.81, 3.43, 3.04)),
    "tungsten": ((3.50, 3.40, 3.20), (2.80, 2.70, 2.55)),
}


def _jit(rng: np.random.Generator, x: float, rel: float = 0.08) -> float:
    """Multiplicative jitter, rounded to 4 significant digits (stable reprs)."""
    return float(f"{x * float(np.exp(rng.normal(0.0, rel))):.4g}")


def _col(rng: np.random.Generator, c: RGB, rel: float = 0.05) -> RGB:
    return tuple(float(f"{min(0.95, v * float(np.exp(rng.normal(0.0, rel)))):.4g}")
                 for v in c)  # type: ignore[return-value]


def _metals(rng: np.random.Generator) -> list[SyntheticMaterial]:
    out: list[SyntheticMaterial] = []
    t = TRAITS[0]
    for metal in ("gold", "copper", "brass", "bronze", "silver", "aluminium", "chrome", "steel",
                  "nickel", "titanium"):
        n, k = METAL_NK[metal]
        sharp = _jit(rng, 0.02, 0.25)
        broad = _jit(rng, 0.18, 0.2)
        haze = (Microfacet(0.4, n, k, weight=_jit(rng, 0.03, 0.3)),
                Lambertian((0.004, 0.004, 0.004)))
        out.append(SyntheticMaterial(
            f"synth-{metal}-sharp", t, "metal", (Microfacet(sharp, n, k),) + haze,
            description=f"polished {metal}: GGX alpha={sharp}, conductor Fresnel, faint haze"))
        out.append(SyntheticMaterial(
            f"synth-{metal}-broad", t, "metal",
            (Microfacet(broad, n, k, distribution="beckmann"),) + haze,
            description=f"rough {metal}: Beckmann alpha={broad}, conductor Fresnel, faint haze"))
    n, k = METAL_NK["chrome"]
    out.append(SyntheticMaterial(
        "synth-chrome-mirror", t, "metal",
        (Microfacet(0.008, n, k), Lambertian((0.002, 0.002, 0.002))),
        description="mirror chrome, GGX alpha=0.008"))
    n, k = METAL_NK["steel"]
    out.append(SyntheticMaterial(
        "synth-steel-greasy", t, "metal",
        (Microfacet(0.015, n, k, weight=0.45), Microfacet(0.25, n, k, weight=0.55)),
        description="grease-covered steel: a sharp and a broad conductor lobe"))
    n, k = METAL_NK["aluminium"]
    out.append(SyntheticMaterial(
        "synth-aluminium-sandblasted", t, "metal",
        (Microfacet(0.42, n, k, distribution="beckmann"), Lambertian((0.02, 0.02, 0.02))),
        description="sandblasted aluminium: very broad conductor lobe"))
    n, k = METAL_NK["tungsten"]
    out.append(SyntheticMaterial(
        "synth-tungsten-carbide", t, "metal",
        (Microfacet(0.05, n, k), Microfacet(0.35, n, k, weight=0.05)),
        description="tungsten carbide: grey conductor, GGX alpha=0.05"))
    out.append(SyntheticMaterial(
        "synth-oxidized-steel-dark", t, "metal",
        (Microfacet(0.06, (2.2, 2.1, 2.0), (0.9, 0.85, 0.8)), Lambertian((0.03, 0.028, 0.026))),
        description="black oxidised steel: dark, weakly absorbing conductor film"))
    return out


def _metallic_paints(rng: np.random.Generator) -> list[SyntheticMaterial]:
    t = TRAITS[0]
    paints = {
        "blue": ((0.02, 0.05, 0.25), (0.25, 0.45, 0.9)),
        "red": ((0.25, 0.02, 0.02), (0.9, 0.3, 0.2)),
        "green": ((0.03, 0.18, 0.06), (0.35, 0.85, 0.4)),
        "gold": ((0.25, 0.16, 0.04), (0.95, 0.75, 0.35)),
        "silver": ((0.12, 0.12, 0.13), (0.85, 0.85, 0.88)),
        "purple": ((0.12, 0.03, 0.2), (0.6, 0.3, 0.85)),
        "black": ((0.01, 0.01, 0.012), (0.3, 0.3, 0.32)),
        "orange": ((0.35, 0.1, 0.02), (0.95, 0.55, 0.2)),
        "teal": ((0.02, 0.15, 0.15), (0.3, 0.8, 0.75)),
        "bronze": ((0.15, 0.08, 0.03), (0.8, 0.55, 0.35)),
        "champagne": ((0.3, 0.26, 0.2), (0.9, 0.82, 0.68)),
        "pearl": ((0.55, 0.55, 0.6), (0.7, 0.75, 0.9)),
    }
    out = []
    al_n, al_k = METAL_NK["aluminium"]     # flakes: aluminium pigment, tinted
    for colour, (base, flake) in paints.items():
        fa = _jit(rng, 0.25, 0.2)
        ca = _jit(rng, 0.035, 0.25)
        fw = _jit(rng, 0.5, 0.2)
        out.append(SyntheticMaterial(
            f"synth-{colour}-metallic-paint", t, "metallic-paint",
            (Lambertian(_col(rng, base)),
             Microfacet(fa, al_n, al_k, tuple(fw * c for c in flake))),  # type: ignore
            Coat(alpha=ca, eta=1.5),
            description=f"{colour} metallic paint: diffuse base, flake lobe alpha={fa}, "
                        f"clear coat alpha={ca}"))
    for metal in ("gold", "silver"):
        n, k = METAL_NK[metal]
        out.append(SyntheticMaterial(
            f"synth-two-layer-{metal}", t, "metallic-paint",
            (Microfacet(_jit(rng, 0.12, 0.2), n, k, weight=0.9),),
            Coat(alpha=_jit(rng, 0.02, 0.2), eta=1.5),
            description=f"{metal} under a clear lacquer (two-layer)"))
    return out


def _dielectrics(rng: np.random.Generator) -> list[SyntheticMaterial]:
    t = TRAITS[2]
    out = []

    def add(name: str, family: str, base: RGB, alpha: float, eta: float,
            dist: str = "ggx", extra: tuple[Lobe, ...] = ()) -> None:
        a = _jit(rng, alpha, 0.15)
        out.append(SyntheticMaterial(
            name, t, family, (Lambertian(_col(rng, base)),) + extra,
            Coat(alpha=a, eta=eta, distribution=dist),
            description=f"{family}: diffuse body under a dielectric lobe (eta={eta}, "
                        f"{dist} alpha={a})"))

    for c, base in {"white": (0.8, 0.8, 0.78), "blue": (0.05, 0.12, 0.5),
                    "green": (0.06, 0.4, 0.12), "violet": (0.25, 0.08, 0.45),
                    "red": (0.55, 0.04, 0.04), "black": (0.01, 0.01, 0.01)}.items():
        add(f"synth-{c}-acrylic", "acrylic", base, 0.015, 1.49)
    for c, base, a in (("white", (0.75, 0.75, 0.72), 0.08), ("gray", (0.18, 0.18, 0.18), 0.06),
                       ("red", (0.5, 0.03, 0.03), 0.1), ("yellow", (0.7, 0.55, 0.05), 0.09),
                       ("green", (0.04, 0.3, 0.08), 0.07), ("blue", (0.04, 0.08, 0.4), 0.12),
                       ("pink", (0.8, 0.35, 0.45), 0.1), ("maroon", (0.2, 0.02, 0.03), 0.05),
                       ("black-soft", (0.015, 0.015, 0.015), 0.3),
                       ("yellow-matte", (0.65, 0.5, 0.08), 0.45)):
        add(f"synth-{c}-plastic", "plastic", base, a, 1.5, "beckmann" if a > 0.2 else "ggx")
    for c, base in {"black": (0.01, 0.008, 0.008), "red": (0.35, 0.02, 0.015),
                    "orange": (0.5, 0.12, 0.01), "yellow": (0.55, 0.4, 0.02),
                    "blue": (0.02, 0.05, 0.3), "green": (0.02, 0.2, 0.05),
                    "violet": (0.15, 0.04, 0.3), "white": (0.7, 0.68, 0.62)}.items():
        add(f"synth-{c}-phenolic", "phenolic", base, 0.03, 1.6)
    add("synth-delrin", "plastic", (0.7, 0.7, 0.68), 0.12, 1.48)
    add("synth-teflon", "plastic", (0.75, 0.75, 0.75), 0.3, 1.35, "beckmann")
    add("synth-nylon", "plastic", (0.65, 0.62, 0.5), 0.2, 1.53)
    add("synth-pvc", "plastic", (0.3, 0.32, 0.35), 0.08, 1.54)
    add("synth-polyethylene", "plastic", (0.6, 0.6, 0.62), 0.25, 1.51, "beckmann")
    return out


def _fabrics(rng: np.random.Generator) -> list[SyntheticMaterial]:
    t = TRAITS[1]
    out = []
    for c, base in {"pink": (0.6, 0.25, 0.3), "grey": (0.25, 0.25, 0.25),
                    "green": (0.1, 0.3, 0.12)}.items():
        b = _col(rng, base)
        out.append(SyntheticMaterial(
            f"synth-{c}-felt", t, "fabric",
            (OrenNayar(b, _jit(rng, 0.6, 0.1)), Sheen(tuple(0.2 * v for v in b), 0.5),  # type: ignore
             Retro(tuple(0.15 * v for v in b), 0.35)),  # type: ignore
            description=f"{c} felt: Oren-Nayar, weak sheen, retro-reflection"))
    for c, base in {"red": (0.4, 0.02, 0.03), "blue": (0.03, 0.05, 0.35),
                    "black": (0.02, 0.02, 0.02)}.items():
        b = _col(rng, base)
        sheen = tuple(min(1.0, 0.6 * v + 0.05) for v in b)
        out.append(SyntheticMaterial(
            f"synth-{c}-velvet", t, "fabric",
            (OrenNayar(b, 0.5), Sheen(sheen, _jit(rng, 0.3, 0.1)),  # type: ignore
             Retro(tuple(0.5 * v for v in b), 0.25)),  # type: ignore
            description=f"{c} velvet: Oren-Nayar, strong grazing sheen, retro-reflection"))
    for c, base in {"white": (0.75, 0.75, 0.72), "beige": (0.55, 0.45, 0.32),
                    "light-brown": (0.4, 0.28, 0.17)}.items():
        b = _col(rng, base)
        out.append(SyntheticMaterial(
            f"synth-{c}-cotton", t, "fabric",
            (OrenNayar(b, _jit(rng, 0.4, 0.1)), Retro(tuple(0.1 * v for v in b), 0.4),  # type: ignore
             Sheen(tuple(0.08 * v for v in b), 0.6)),  # type: ignore
            description=f"{c} cotton: Oren-Nayar with faint retro-reflection and sheen"))
    for c, base in {"dark-blue": (0.03, 0.04, 0.12), "gold": (0.35, 0.25, 0.08)}.items():
        b = _col(rng, base)
        out.append(SyntheticMaterial(
            f"synth-{c}-satin", t, "fabric",
            (OrenNayar(b, 0.3), Microfacet(_jit(rng, 0.3, 0.1), 1.55, weight=1.5),
             Sheen(tuple(0.3 * v + 0.02 for v in b), 0.35)),  # type: ignore
            description=f"{c} satin: Oren-Nayar, broad dielectric gloss, sheen"))
    return out


def _diffuse_paints(rng: np.random.Generator) -> list[SyntheticMaterial]:
    t = TRAITS[1]
    out = []
    for c, base in {"white": (0.8, 0.8, 0.78), "light-red": (0.6, 0.15, 0.12),
                    "dark-red": (0.25, 0.03, 0.03), "dark-blue": (0.03, 0.05, 0.22),
                    "orange": (0.7, 0.3, 0.05), "yellow": (0.72, 0.6, 0.1),
                    "purple": (0.25, 0.08, 0.3), "green": (0.12, 0.35, 0.1),
                    "grey": (0.3, 0.3, 0.3), "black-matte": (0.03, 0.03, 0.03),
                    "beige": (0.6, 0.52, 0.4)}.items():
        sig = _jit(rng, 0.2, 0.3)
        gloss = _jit(rng, 0.4, 0.15)
        out.append(SyntheticMaterial(
            f"synth-{c}-paint", t, "diffuse-paint",
            (OrenNayar(_col(rng, base), sig), Microfacet(gloss, 1.5, weight=0.6)),
            description=f"{c} matte paint: Oren-Nayar sigma={sig}, faint gloss alpha={gloss}"))
    out.append(SyntheticMaterial(
        "synth-white-chalk", t, "diffuse-paint", (Lambertian((0.85, 0.85, 0.83)),),
        description="ideal white Lambertian (chalk / diffuse standard)"))
    return out


def _woods_rubbers_stones(rng: np.random.Generator) -> list[SyntheticMaterial]:
    out = []
    for c, base in {"pine": (0.55, 0.38, 0.2), "oak": (0.42, 0.3, 0.17),
                    "walnut": (0.15, 0.08, 0.04)}.items():
        out.append(SyntheticMaterial(
            f"synth-{c}-lacquered", TRAITS[2], "wood",
            (Lambertian(_col(rng, base)),), Coat(alpha=_jit(rng, 0.06, 0.2), eta=1.52,
                                                tau=(0.02, 0.04, 0.08)),
            description=f"lacquered {c}: wood body under an amber-tinted clear coat"))
    for c, base in {"pine": (0.6, 0.45, 0.27), "oak": (0.45, 0.34, 0.2),
                    "cherry": (0.4, 0.2, 0.1)}.items():
        out.append(SyntheticMaterial(
            f"synth-{c}-unfinished", TRAITS[1], "wood",
            (OrenNayar(_col(rng, base), _jit(rng, 0.35, 0.1)),
             Microfacet(0.5, 1.5, weight=0.4, distribution="beckmann")),
            description=f"unfinished {c}: rough diffuse with faint broad gloss"))
    for c, base in {"black": (0.02, 0.02, 0.02), "blue": (0.04, 0.07, 0.3),
                    "violet": (0.2, 0.07, 0.3), "neoprene": (0.05, 0.05, 0.05),
                    "green-latex": (0.08, 0.3, 0.08)}.items():
        a = _jit(rng, 0.35, 0.15)
        out.append(SyntheticMaterial(
            f"synth-{c}-rubber", TRAITS[2], "rubber",
            (Lambertian(_col(rng, base)),), Coat(alpha=a, eta=1.52, distribution="beckmann"),
            description=f"{c} rubber: diffuse body, broad dielectric lobe alpha={a}"))
    stones: list[tuple[str, str, tuple[Lobe, ...], Coat | None]] = [
        ("synth-white-marble", TRAITS[2], (Lambertian((0.8, 0.78, 0.75)),), Coat(0.02, 1.49)),
        ("synth-pink-jasper", TRAITS[2], (Lambertian((0.5, 0.25, 0.22)),), Coat(0.03, 1.54)),
        ("synth-black-obsidian", TRAITS[2], (Lambertian((0.008, 0.008, 0.01)),),
         Coat(0.01, 1.49)),
        ("synth-alumina-ceramic", TRAITS[2], (Lambertian((0.75, 0.73, 0.7)),),
         Coat(0.12, 1.76)),
        ("synth-granite-rough", TRAITS[1], (OrenNayar((0.3, 0.28, 0.27), 0.5),), None),
        ("synth-slate-rough", TRAITS[1], (OrenNayar((0.08, 0.09, 0.1), 0.45),
                                          Microfacet(0.45, 1.5, weight=0.5)), None),
        ("synth-hematite", TRAITS[0], (Microfacet(0.04, (3.0, 3.1, 3.2), (0.6, 0.45, 0.35)),
                                       Lambertian((0.02, 0.015, 0.015))), None),
    ]
    for name, trait, lobes, coat in stones:
        out.append(SyntheticMaterial(name, trait, "stone", lobes, coat,
                                     description="stone/mineral"))
    return out


def synthetic_materials() -> list[SyntheticMaterial]:
    """The definitions of the synthetic library, in library order (deterministic).

    Examples
    --------
    >>> mats = synthetic_materials()
    >>> len(mats), mats[0].name, mats[0].trait
    (109, 'synth-gold-sharp', 'metal+metallic-paint')
    >>> len({m.name for m in mats}) == len(mats)
    True
    """
    rng = np.random.default_rng(SYNTHETIC_SEED)
    mats = (_metals(rng) + _metallic_paints(rng) + _dielectrics(rng) + _fabrics(rng)
            + _diffuse_paints(rng) + _woods_rubbers_stones(rng))
    return mats


def definition_hash() -> str:
    """sha256 (hex) of the library definition: version, seed and every material's repr.

    Part of the cache key of tabulated synthetic libraries, so editing a definition invalidates
    cached tables.

    Examples
    --------
    >>> len(definition_hash())
    64
    """
    h = hashlib.sha256(f"uvbrdf-synthetic-v{SYNTHETIC_VERSION}-seed{SYNTHETIC_SEED}".encode())
    for m in synthetic_materials():
        h.update(repr(m).encode())
    return h.hexdigest()
