r"""Material-trait maps (Hui et al. 2017, Sec. 5.2, Fig. 7).

The paper groups library materials by trait (:data:`uvbrdf.library.core.TRAITS`: metal + metallic
paint, fabric + diffuse paint, acrylic + plastic) and maps, per pixel :math:`p` and trait group
:math:`M_i`,

.. math:: m_p^i = \frac{\sum_{j\in M_i} c_p(j)}{\sum_k c_p(k)} ,

the share of the pixel's abundances held by exemplars of that trait.  Two choices are made
explicit here:

* **Energy weighting** (default, ``weighting="energy"``).  Abundances multiply atoms of very
  different magnitude -- a black plastic's BRDF is a hundredth of a white paint's -- so a raw
  abundance of a dark atom is not comparable with one of a bright atom.  Each abundance is
  weighted by its atom's directional albedo at normal incidence :math:`a_k`
  (:func:`uvbrdf.surface.mesh.directional_albedo`, the fraction of light arriving along the normal
  that the atom reflects): :math:`c_p(k)\,a_k` is the energy the atom contributes to the pixel,
  and :math:`m_p^i` becomes *the fraction of the pixel's reflected energy that comes from
  materials of trait i*.  ``weighting="none"`` is the paper's formula on the raw abundances.
* **Channels.**  A reconstruction has one abundance vector per colour channel; the weighted
  abundances are summed over R, G and B before the ratio (energy summed over the spectrum).

:func:`trait_segmentation` labels each pixel with its dominant trait (arg-max), and
:func:`trait_false_colour` renders the fractions as one image.  Trait labels are looked up by
exemplar name in the library the exemplars came from (or any name -> trait mapping).
"""

from __future__ import annotations

from collections.abc import Mapping, Sequence

import numpy as np
from numpy.typing import ArrayLike, NDArray

from uvbrdf.errors import UvbrdfError
from uvbrdf.library.dictionary import Dictionary
from uvbrdf.library.synthetic import TRAITS
from uvbrdf.surface.mesh import directional_albedo
from uvbrdf.svbrdf.result import Reconstruction

__all__ = [
    "WEIGHTINGS",
    "TRAIT_COLOURS",
    "exemplar_traits",
    "trait_fractions",
    "trait_maps",
    "scene_trait_maps",
    "trait_segmentation",
    "trait_false_colour",
    "segmentation_accuracy",
]

F32 = np.float32
WEIGHTINGS = ("energy", "none")

#: Display colour (sRGB values in [0, 1]) of each trait in :func:`trait_false_colour`.
TRAIT_COLOURS: dict[str, tuple[float, float, float]] = {
    TRAITS[0]: (0.95, 0.65, 0.10),   # metal + metallic paint: gold
    TRAITS[1]: (0.20, 0.75, 0.30),   # fabric + diffuse paint: green
    TRAITS[2]: (0.25, 0.45, 0.95),   # acrylic + plastic: blue
}


def _trait_lookup(source: Dictionary | Mapping[str, str]) -> Mapping[str, str]:
    if isinstance(source, Mapping):
        return {str(k): str(v) for k, v in source.items()}
    if hasattr(source, "names") and hasattr(source, "traits"):
        return dict(zip([str(n) for n in source.names], [str(t) for t in source.traits],
                        strict=True))
    raise UvbrdfError(f"traits: expected a Library (names, traits) or a name -> trait mapping, "
                      f"got {type(source).__name__}")


def exemplar_traits(names: Sequence[str], library: Dictionary | Mapping[str, str]
                    ) -> list[str]:
    """Trait label of each named material, looked up in a Library or a name -> trait mapping.

    Examples
    --------
    >>> exemplar_traits(["a", "b"], {"a": "metal+metallic-paint", "b": "acrylic+plastic"})
    ['metal+metallic-paint', 'acrylic+plastic']
    >>> try:
    ...     exemplar_traits(["a", "zz"], {"a": "metal+metallic-paint"})
    ... except UvbrdfError as e:
    ...     print(str(e)[:60])
    traits: no trait label for exemplar(s) ['zz'] in the library
    """
    lookup = _trait_lookup(library)
    missing = [n for n in names if n not in lookup]
    if missing:
        raise UvbrdfError(f"traits: no trait label for exemplar(s) {missing[:5]} in the library; "
                          "pass the library the reconstruction's exemplars came from")
    return [lookup[n] for n in names]


def trait_fractions(abundances: ArrayLike, traits: Sequence[str],
                    energies: ArrayLike | None = None,
                    groups: Sequence[str] = TRAITS) -> NDArray[np.float32]:
    r"""Per-pixel trait fractions :math:`m_p^i` (..., G) of abundances over K labelled atoms.

    Parameters
    ----------
    abundances : (..., K) or (..., K, 3)
        Non-negative abundances (per channel or one per atom).
    traits : K trait labels, each one of ``groups``.
    energies : (K,) or (K, 3), optional
        Weights of the atoms (their directional albedo); None = unweighted (the paper's formula).
    groups : the G trait groups, in output order.

    Returns
    -------
    (..., G) float32 summing to 1 where the pixel has any weight, all 0 where it has none.

    Examples
    --------
    >>> c = np.array([[0.5, 0.5]])
    >>> trait_fractions(c, ["acrylic+plastic", "metal+metallic-paint"]).tolist()
    [[0.5, 0.0, 0.5]]
    >>> trait_fractions(c, ["acrylic+plastic", "metal+metallic-paint"], [0.1, 0.3]).round(3)
    array([[0.75, 0.  , 0.25]], dtype=float32)
    """
    c = np.asarray(abundances, np.float64)
    k = len(traits)
    per_channel = c.ndim >= 2 and c.shape[-1] == 3 and c.shape[-2] == k
    if not per_channel and (c.ndim < 1 or c.shape[-1] != k):
        raise UvbrdfError(f"traits: abundances {c.shape} do not end in ({k},) or ({k}, 3) for "
                          f"{k} trait labels")
    if np.any(c < 0) or not np.all(np.isfinite(c)):
        raise UvbrdfError("traits: abundances must be finite and non-negative")
    groups = [str(g) for g in groups]
    bad = sorted({t for t in traits if t not in groups})
    if bad:
        raise UvbrdfError(f"traits: trait label(s) {bad} are not among the groups {groups}; "
                          "pass groups= including them")
    if energies is None:
        e = np.ones((k, 3)) if per_channel else np.ones(k)
    else:
        e = np.asarray(energies, np.float64)
        if e.shape == (k, 3) and not per_channel:
            e = e.sum(axis=-1)
        elif e.shape == (k,) and per_channel:
            e = np.repeat(e[:, None], 3, axis=1)
        if e.shape != ((k, 3) if per_channel else (k,)) or np.any(e < 0):
            raise UvbrdfError(f"traits: energies must be non-negative, shape ({k},) or ({k}, 3), "
                              f"got {e.shape}")
    wk = np.einsum("...kc,kc->...k", c, e) if per_channel else c * e  # (..., K)
    member = np.array([[t == g for g in groups] for t in traits], np.float64)  # K, G
    num = wk @ member
    tot = num.sum(axis=-1, keepdims=True)
    out = np.divide(num, tot, out=np.zeros_like(num), where=tot > 0)
    return out.astype(F32)


def trait_maps(rec: Reconstruction, library: Dictionary | Mapping[str, str],
               weighting: str = "energy", groups: Sequence[str] = TRAITS,
               exemplar_albedo: ArrayLike | None = None) -> NDArray[np.float32]:
    r"""Trait maps (H, W, G) of a reconstruction (Sec. 5.2, Fig. 7), groups in ``groups`` order.

    :math:`m_p^i` of :func:`trait_fractions` on the reconstruction's abundances, with the
    exemplars' trait labels from ``library`` (looked up by name) and, for
    ``weighting="energy"``, each exemplar's directional albedo computed from its own table
    (see the module docstring).

    Examples
    --------
    >>> from uvbrdf.apply.edit import _doc_reconstruction
    >>> rec = _doc_reconstruction()     # white (albedo 0.8) left, dark (0.2) right
    >>> lab = {"white": "fabric+diffuse-paint", "dark": "acrylic+plastic"}
    >>> m = trait_maps(rec, lab)
    >>> m.shape, m[0, 0].tolist(), m[0, 5].tolist()
    ((4, 6, 3), [0.0, 1.0, 0.0], [0.0, 0.0, 1.0])
    >>> mixed = rec.abundances.copy(); mixed[:] = 0.5        # half and half of each atom
    >>> from uvbrdf.apply.edit import with_abundances
    >>> [round(float(v), 3) for v in trait_maps(with_abundances(rec, mixed, {}), lab)[0, 0]]
    [0.0, 0.8, 0.2]
    """
    if weighting not in WEIGHTINGS:
        raise UvbrdfError(f"trait_maps: weighting must be one of {WEIGHTINGS}, got {weighting!r}")
    traits = exemplar_traits(rec.exemplar_names, library)
    energies = None
    if weighting == "energy":
        energies = directional_albedo(rec.exemplar_table, rec.grid) if exemplar_albedo is None \
            else np.asarray(exemplar_albedo, np.float64)
    return trait_fractions(rec.abundances, traits, energies, groups)


def scene_trait_maps(abundances: ArrayLike, material_names: Sequence[str], library: Dictionary,
                     weighting: str = "energy", groups: Sequence[str] = TRAITS
                     ) -> NDArray[np.float32]:
    """Ground-truth trait maps (H, W, G) of a simulated scene's abundances over library materials.

    Same definition as :func:`trait_maps`; the materials' tables (for the energy weights) and
    labels come from ``library`` (a :class:`uvbrdf.library.core.Library`).

    Examples
    --------
    >>> from uvbrdf.capture.simulator.scene import _toy_library
    >>> lib = _toy_library(2)
    >>> lib.traits = ["fabric+diffuse-paint", "acrylic+plastic"]
    >>> c = np.zeros((1, 2, 2)); c[0, 0, 0] = 1; c[0, 1, 1] = 1
    >>> scene_trait_maps(c, lib.names, lib).tolist()
    [[[0.0, 1.0, 0.0], [0.0, 0.0, 1.0]]]
    """
    if weighting not in WEIGHTINGS:
        raise UvbrdfError(f"scene_trait_maps: weighting must be one of {WEIGHTINGS}, got "
                          f"{weighting!r}")
    names = [str(n) for n in material_names]
    traits = exemplar_traits(names, library)
    energies = None
    if weighting == "energy":
        lib_names = [str(n) for n in library.names]
        rows = [lib_names.index(n) for n in names]
        energies = directional_albedo(np.asarray(library.table)[rows], library.grid)
    return trait_fractions(abundances, traits, energies, groups)


def trait_segmentation(fractions: ArrayLike) -> NDArray[np.int16]:
    """Dominant trait per pixel (arg-max of the fractions), -1 where a pixel has no weight.

    Examples
    --------
    >>> trait_segmentation(np.array([[[0.2, 0.7, 0.1], [0, 0, 0]]])).tolist()
    [[1, -1]]
    """
    f = np.asarray(fractions)
    lab = np.argmax(f, axis=-1).astype(np.int16)
    lab[f.sum(axis=-1) <= 0] = -1
    return lab


def trait_false_colour(fractions: ArrayLike, groups: Sequence[str] = TRAITS,
                       palette: Mapping[str, Sequence[float]] | None = None
                       ) -> NDArray[np.uint8]:
    """An 8-bit image (H, W, 3) mixing each trait's display colour by its fraction.

    Colours: :data:`TRAIT_COLOURS` (gold metal, green fabric/diffuse paint, blue
    acrylic/plastic) unless ``palette`` maps each group to an sRGB triple in [0, 1].

    Examples
    --------
    >>> trait_false_colour(np.array([[[1.0, 0, 0], [0, 0.5, 0.5]]])).tolist()
    [[[242, 166, 26], [57, 153, 159]]]
    """
    f = np.asarray(fractions, np.float64)
    groups = [str(g) for g in groups]
    pal = dict(TRAIT_COLOURS if palette is None else palette)
    if f.shape[-1] != len(groups):
        raise UvbrdfError(f"trait_false_colour: fractions end in {f.shape[-1]}, expected "
                          f"{len(groups)} groups")
    missing = [g for g in groups if g not in pal]
    if missing:
        raise UvbrdfError(f"trait_false_colour: no colour for group(s) {missing}; pass palette=")
    cols = np.array([pal[g] for g in groups], np.float64)
    return np.round(np.clip(f @ cols, 0, 1) * 255).astype(np.uint8)


def segmentation_accuracy(pred: ArrayLike, truth: ArrayLike, mask: ArrayLike | None = None
                          ) -> float:
    """Fraction of pixels (within ``mask``) whose labels agree.

    Examples
    --------
    >>> segmentation_accuracy([[0, 1, 2, 2]], [[0, 1, 1, 2]])
    0.75
    """
    p = np.asarray(pred)
    t = np.asarray(truth)
    if p.shape != t.shape:
        raise UvbrdfError(f"segmentation_accuracy: shapes {p.shape} and {t.shape} differ")
    m = np.ones(p.shape, bool) if mask is None else np.asarray(mask, bool)
    if m.shape != p.shape or not m.any():
        raise UvbrdfError("segmentation_accuracy: mask must match the labels and select pixels")
    return float(np.mean(p[m] == t[m]))
