r"""Material editing on a reconstruction (Hui et al. 2017, Sec. 5.2, Fig. 6).

A reconstructed pixel's BRDF is :math:`\hat\rho_p = \hat D\hat{\mathbf c}_p` (Sec. 4), linear in
its abundances, so the mean BRDF of a region :math:`R` is the BRDF of its mean abundances,

.. math:: \bar\rho_R = \frac1{|R|}\sum_{p\in R}\hat D\hat{\mathbf c}_p
          = \hat D\,\bar{\mathbf c}_R,\qquad
          \bar{\mathbf c}_R = \frac1{|R|}\sum_{p\in R}\hat{\mathbf c}_p

(per colour channel).  "Material editing" in the paper's sense replaces the BRDFs of a region
and re-renders the sample with the *original* estimated normals and view/lighting:

* :func:`swap_materials` -- two regions exchange their mean BRDFs;
* :func:`transfer_material` -- a region takes the mean BRDF of a region of *another*
  reconstruction; the result's exemplar set is the union of both (:func:`merge_exemplars`),
  the other pixels keep their abundances (zero on the added exemplars).

Every edit returns a new :class:`~uvbrdf.svbrdf.result.Reconstruction` (normals, geometry,
residual and coverage copied; ``meta["edits"]`` records what was done).  Rendering is per
pixel, so an edited render differs from the original only inside the edited masks.
"""

from __future__ import annotations

import copy
from dataclasses import fields, replace
from typing import Any

import numpy as np
from numpy.typing import ArrayLike, NDArray

from uvbrdf.brdf.grid import Grid
from uvbrdf.brdf.tabulated import TabulatedBRDF
from uvbrdf.errors import UvbrdfError
from uvbrdf.svbrdf.result import Reconstruction

__all__ = [
    "check_mask",
    "region_abundances",
    "region_brdf",
    "with_abundances",
    "merge_exemplars",
    "swap_materials",
    "transfer_material",
]

F32 = np.float32


def check_mask(rec: Reconstruction, mask: ArrayLike, name: str = "mask") -> NDArray[np.bool_]:
    """A region of ``rec`` as an (H, W) boolean array; UvbrdfError if shaped wrong or empty.

    Accepts booleans or numbers that are all 0 or 1.

    Examples
    --------
    >>> rec = _doc_reconstruction()
    >>> int(check_mask(rec, np.eye(4, 6)).sum())
    4
    >>> try:
    ...     check_mask(rec, np.zeros((4, 6), bool))
    ... except UvbrdfError as e:
    ...     print(e)
    mask: the region is empty (no pixel selected); select at least one pixel
    """
    m = np.asarray(mask)
    if m.shape != rec.shape:
        raise UvbrdfError(f"{name}: shape {m.shape} does not match the reconstruction's "
                          f"{rec.shape} map; give one value per pixel")
    if m.dtype != bool:
        if not np.issubdtype(m.dtype, np.number) or not np.all(np.isin(m, (0, 1))):
            raise UvbrdfError(f"{name}: must be boolean (or 0/1), got {m.dtype} values; "
                              "threshold it first")
        m = m.astype(bool)
    if not m.any():
        raise UvbrdfError(f"{name}: the region is empty (no pixel selected); select at least "
                          "one pixel")
    return m


def region_abundances(rec: Reconstruction, mask: ArrayLike) -> NDArray[np.float64]:
    r"""Mean abundances :math:`\bar{\mathbf c}_R` (K, 3) of a region: its mean BRDF on
    :math:`\hat D` (Sec. 5.2).

    Examples
    --------
    >>> rec = _doc_reconstruction()
    >>> region_abundances(rec, np.ones((4, 6), bool))[:, 0].tolist()
    [0.5, 0.5]
    """
    m = check_mask(rec, mask)
    return rec.abundances[m].astype(np.float64).mean(axis=0)


def region_brdf(rec: Reconstruction, mask: ArrayLike, name: str = "region mean"
                ) -> TabulatedBRDF:
    r"""The mean BRDF :math:`\hat D\bar{\mathbf c}_R` of a region as a TabulatedBRDF.

    Cells unmeasured in an exemplar the region uses are unmeasured (negative) in the result.

    Examples
    --------
    >>> rec = _doc_reconstruction()
    >>> b = region_brdf(rec, np.ones((4, 6), bool))
    >>> round(float(b.values[0, 0] * np.pi), 6)
    0.5
    """
    c = region_abundances(rec, mask)
    t = rec.exemplar_table.astype(np.float64)
    vals = np.einsum("kgc,kc->gc", np.maximum(t, 0), c)
    used = np.any(c > 0, axis=1)
    if used.any():
        vals[np.any(np.any(t[used] < 0, axis=-1), axis=0)] = -1.0
    return TabulatedBRDF(rec.grid, vals, name)


def with_abundances(rec: Reconstruction, abundances: ArrayLike, edit: dict[str, Any],
                    exemplar_names: list[str] | None = None,
                    exemplar_table: ArrayLike | None = None) -> Reconstruction:
    """A copy of ``rec`` with new abundances (and optionally a new exemplar set).

    Normals, geometry and maps are copied; ``edit`` is appended to ``meta["edits"]``.

    Examples
    --------
    >>> rec = _doc_reconstruction()
    >>> new = with_abundances(rec, rec.abundances[..., ::-1, :], {"op": "flip"})
    >>> new.meta["edits"], bool(np.array_equal(new.normals, rec.normals))
    ([{'op': 'flip'}], True)
    """
    meta = copy.deepcopy(rec.meta)
    meta.setdefault("edits", []).append(edit)
    names = list(rec.exemplar_names) if exemplar_names is None else list(exemplar_names)
    table = rec.exemplar_table if exemplar_table is None else np.asarray(exemplar_table)
    new: dict[str, Any] = {"abundances": np.array(abundances, F32), "exemplar_names": names,
                           "exemplar_table": np.array(table, F32), "meta": meta}
    for f in fields(rec):
        v = getattr(rec, f.name)
        if f.name not in new and isinstance(v, np.ndarray):
            new[f.name] = v.copy()
    return replace(rec, **new)


def swap_materials(rec: Reconstruction, mask_a: ArrayLike, mask_b: ArrayLike) -> Reconstruction:
    r"""Swap the mean BRDFs of two regions (Sec. 5.2, Fig. 6): pixels of A get
    :math:`\bar{\mathbf c}_B`, pixels of B get :math:`\bar{\mathbf c}_A`; all others unchanged.

    The regions must not overlap.

    Examples
    --------
    >>> rec = _doc_reconstruction()
    >>> left = np.zeros((4, 6), bool); left[:, :3] = True
    >>> out = swap_materials(rec, left, ~left)
    >>> out.abundances[0, 0, :, 0].tolist(), out.abundances[0, 5, :, 0].tolist()
    ([0.0, 1.0], [1.0, 0.0])
    """
    a = check_mask(rec, mask_a, "mask_a")
    b = check_mask(rec, mask_b, "mask_b")
    if np.any(a & b):
        raise UvbrdfError(f"swap_materials: mask_a and mask_b overlap in {int((a & b).sum())} "
                          "pixels; give two disjoint regions")
    ca, cb = region_abundances(rec, a), region_abundances(rec, b)
    ab = rec.abundances.copy()
    ab[a] = cb.astype(F32)
    ab[b] = ca.astype(F32)
    return with_abundances(rec, ab, {"op": "swap", "pixels_a": int(a.sum()),
                                     "pixels_b": int(b.sum())})


def merge_exemplars(rec: Reconstruction, source: Reconstruction
                    ) -> tuple[list[str], NDArray[np.float32], NDArray[np.int64]]:
    """The union of two reconstructions' exemplar sets.

    Returns the merged names (``rec``'s first, then the source's new ones), the merged table
    (K', grid.size, 3) and, for each source exemplar, its row in the merged set.  An exemplar
    of the same name *and* table is shared; a same-named one with a different table is added
    as ``"<name> (source)"``.  Both must be tabulated on the same grid.

    Examples
    --------
    >>> rec = _doc_reconstruction()
    >>> names, table, rows = merge_exemplars(rec, rec)
    >>> names, table.shape, rows.tolist()
    (['white', 'dark'], (2, 32, 3), [0, 1])
    """
    if rec.grid != source.grid:
        raise UvbrdfError(f"transfer: the reconstructions use different grids "
                          f"({rec.grid.shape} vs {source.grid.shape}); reconstruct both with "
                          "the same library resolution")
    names = list(rec.exemplar_names)
    tables = [t for t in rec.exemplar_table]
    rows = []
    for name, tab in zip(source.exemplar_names, source.exemplar_table, strict=True):
        if name in names and np.array_equal(tables[names.index(name)], tab):
            rows.append(names.index(name))
            continue
        new = name if name not in names else f"{name} (source)"
        while new in names:
            new += "'"
        names.append(new)
        tables.append(tab)
        rows.append(len(names) - 1)
    return names, np.stack(tables).astype(F32), np.asarray(rows, np.int64)


def transfer_material(rec: Reconstruction, mask: ArrayLike, source: Reconstruction,
                      source_mask: ArrayLike) -> Reconstruction:
    r"""Give a region the mean BRDF of a region of another reconstruction (Sec. 5.2).

    Pixels in ``mask`` get :math:`\bar{\mathbf c}` of ``source_mask`` in ``source``, expressed on
    the union of both exemplar sets (:func:`merge_exemplars`); every other pixel keeps its
    BRDF (its abundances, zero on the added exemplars).  ``source`` may be ``rec`` itself.

    Examples
    --------
    >>> rec = _doc_reconstruction()
    >>> left = np.zeros((4, 6), bool); left[:, :3] = True
    >>> out = transfer_material(rec, left, rec, ~left)
    >>> out.exemplar_names, out.abundances[0, 0, :, 0].tolist()
    (['white', 'dark'], [0.0, 1.0])
    """
    m = check_mask(rec, mask, "mask")
    sm = check_mask(source, source_mask, "source_mask")
    names, table, rows = merge_exemplars(rec, source)
    cs = region_abundances(source, sm)
    h, w = rec.shape
    ab = np.zeros((h, w, len(names), 3), F32)
    ab[:, :, :rec.n_exemplars] = rec.abundances
    c_new = np.zeros((len(names), 3), np.float64)
    np.add.at(c_new, rows, cs)
    ab[m] = c_new.astype(F32)
    return with_abundances(rec, ab, {"op": "transfer", "pixels": int(m.sum()),
                                     "source_pixels": int(sm.sum()),
                                     "added_exemplars": names[rec.n_exemplars:]},
                           exemplar_names=names, exemplar_table=table)


def _doc_reconstruction() -> Reconstruction:
    """A 4 x 6 reconstruction for examples: white (albedo 0.8) left half, dark (0.2) right half,
    Lambertian, on a plane rising by 0.1 per metre along +x; pixel size 1 mm."""
    g = Grid(4, 2, 4)
    h, w, ps = 4, 6, 1e-3
    table = np.stack([np.full((g.size, 3), 0.8 / np.pi), np.full((g.size, 3), 0.2 / np.pi)])
    ab = np.zeros((h, w, 2, 3), F32)
    ab[:, :3, 0] = 1.0
    ab[:, 3:, 1] = 1.0
    x = (np.arange(w) + 0.5) * ps - w * ps / 2
    y = h * ps / 2 - (np.arange(h) + 0.5) * ps
    xx, yy = np.meshgrid(x, y)
    wp = np.stack([xx, yy, np.zeros_like(xx)], -1)
    n = np.tile(np.array([-0.1, 0.0, 1.0]) / np.hypot(0.1, 1.0), (h, w, 1))
    cam = np.array([[0.0, 0.0, 0.3]])
    return Reconstruction(
        normals=n, abundances=ab, exemplar_names=["white", "dark"], exemplar_table=table,
        grid=g, residual=np.zeros((h, w), F32), coverage=np.zeros((h, w, 1), np.uint16),
        coverage_edges=np.array([0.0, np.pi / 2]), normal_uncertainty=np.zeros((h, w), F32),
        world_points=wp, pixel_size=ps, camera_positions=cam, light_positions=cam,
        light_intensities=np.ones((1, 3)), light_axes=np.array([[0.0, 0.0, -1.0]]),
        valid_count=np.full((h, w), 9, np.int16))
