r"""Named material libraries on a grid: ``synthetic``, ``merl-nbrdf`` and ``merl``.

A :class:`Library` is the dictionary of Hui et al. (2017), Sec. 3.2: :math:`M` tabulated
isotropic BRDFs stacked into one ``(M, grid.size, 3)`` float32 table (MERL scale, 1/sr; negative
= unmeasured, e.g. below the horizon), with one trait label per material (Sec. 5.2) and a
provenance record (source, licence, citation, how it was made, content hash).

:func:`load_library` builds one of three libraries at a chosen resolution
(:data:`uvbrdf.brdf.grid.RESOLUTIONS`) and caches the table on disk:

``"synthetic"``
    The project's own ~100 analytic materials (:mod:`uvbrdf.library.synthetic`); always available.
``"merl-nbrdf"``
    All 100 MERL materials as Neural-BRDF networks (Sztrajman et al. 2021), tabulated on the
    grid (:mod:`uvbrdf.brdf.nbrdf`); needs ``merl_nbrdf.zip`` (``uvbrdf fetch merl-nbrdf``).
``"merl"``
    Real MERL ``.binary`` files from a folder (``data_dir``, else ``$UVBRDF_MERL_DIR``, else
    the fetch cache of ``uvbrdf fetch merl-100``), each
    size/header-checked; files that fail the check are **skipped with a warning naming them**
    (so a partly downloaded set still loads); an error is raised if none is valid. Each file is
    box-averaged onto the requested grid (:meth:`TabulatedBRDF.resample`, ``"box"``).

The cache (:func:`uvbrdf.library.data.cache_dir` ``/libraries``) holds one ``.npz`` per (library,
grid shape, source/definition hash); it is written atomically, its table's sha256 is checked on
every load, and a corrupt or unreadable cache file is rebuilt (with a warning), never trusted.

Trait labels of the 100 MERL materials are :data:`MERL_TRAITS`: the paper's three groups
(metal + metallic paint, fabric + diffuse paint, acrylic + plastic), with every other material
assigned to the closest group by its reflectance (see the table's comments).

The :class:`Library` type lives in :mod:`uvbrdf.library.dictionary`, the tabulation of the
three libraries (and :data:`MERL_TRAITS`) in :mod:`uvbrdf.library.tabulate`; this module holds
the cache and the loaders; each name is imported from the module that defines it.
"""

from __future__ import annotations

import hashlib
import os
import warnings
import zipfile
from pathlib import Path

import numpy as np

from uvbrdf.brdf.grid import Grid, as_grid
from uvbrdf.common.moved import moved_names
from uvbrdf.errors import UvbrdfError
from uvbrdf.library.dictionary import Library, table_hash
from uvbrdf.library.synthetic import definition_hash
from uvbrdf.library.tabulate import (
    MERL_TRAITS,
    UNLABELLED,
    merl_dir,
    merl_files,
    merl_source_key,
    nbrdf_zip,
    tabulate_merl,
    tabulate_nbrdf,
    tabulate_synthetic,
)

__all__ = [
    "LIBRARIES",
    "load_library",
    "load_nbrdf_zip",
    "read_table_npz",
    "load_source",
    "library_cache_path",
]

#: names this module used to re-export, each now imported from where it is defined (a
#: DeprecationWarning on first use here; they go in the next release)
__getattr__ = moved_names(__name__, {
    "Dictionary": "uvbrdf.library.dictionary.Dictionary",
    "TRAITS": "uvbrdf.library.synthetic.TRAITS",
})

#: Library names accepted by :func:`load_library`.
LIBRARIES: tuple[str, ...] = ("synthetic", "merl-nbrdf", "merl")

#: Bump when the tabulation code changes in a way that changes table values.
_TABULATION_VERSION = 1


def library_cache_path(name: str, grid: Grid, source_key: str) -> Path:
    """Cache file of a library: ``<cache_dir>/libraries/<name>-<nh>x<nd>x<np>-<key16>.npz``.

    ``source_key`` hashes what the table is made from (the synthetic definitions, the NBRDF
    zip's sha256, or the MERL files' names, sizes and mtimes) and the tabulation code version.

    Examples
    --------
    >>> library_cache_path("synthetic", Grid(90, 45, 45), "ab" * 32).name
    'synthetic-90x45x45-abababababababab.npz'
    """
    from uvbrdf.library.data import cache_dir

    nh, nd, npd = grid.shape
    return cache_dir() / "libraries" / f"{name}-{nh}x{nd}x{npd}-{source_key[:16]}.npz"


def _key(*parts: str) -> str:
    return hashlib.sha256(
        "\n".join((f"tabulation-v{_TABULATION_VERSION}",) + parts).encode()).hexdigest()


def load_library(
    name: str,
    resolution: Grid | str | tuple[int, int, int] = "medium",
    *,
    data_dir: str | os.PathLike[str] | None = None,
    cache: bool = True,
    progress: bool = True,
) -> Library:
    """Load a named material library tabulated on a grid (cached on disk).

    Parameters
    ----------
    name : {"synthetic", "merl-nbrdf", "merl"}
        ``"synthetic"``: the project's analytic materials (always available).
        ``"merl-nbrdf"``: the 100 MERL materials from ``merl_nbrdf.zip`` (looked up in
        ``data_dir`` (a folder, its ``merl_fits/``, or the file itself), ``$UVBRDF_DATA_DIR``,
        then the fetch cache; verified by sha256). ``"merl"``: MERL ``.binary`` files in
        ``data_dir``, ``$UVBRDF_MERL_DIR`` or the ``merl-100`` fetch cache; invalid files are
        skipped with a warning.
    resolution : Grid, name in :data:`uvbrdf.brdf.grid.RESOLUTIONS` or 3-tuple
    data_dir : path-like, optional
        Where the source data is (see above).
    cache : bool
        Read/write the table in ``<cache_dir>/libraries`` (:func:`library_cache_path`). A cache
        file that fails to load or verify is rebuilt with a warning.
    progress : bool
        Progress bars while tabulating.

    Returns
    -------
    Library
        float32 table (M, grid.size, 3), -1 below the horizon / where unmeasured.

    Raises
    ------
    UvbrdfError
        Unknown name or resolution, or missing source data (the message says how to get it).

    Examples
    --------
    >>> from uvbrdf.library.synthetic import TRAITS
    >>> lib = load_library("synthetic", (8, 4, 4), cache=False, progress=False)
    >>> lib.table.shape, sorted(set(lib.traits)) == sorted(TRAITS)
    ((109, 128, 3), True)
    """
    grid = as_grid(resolution)
    if name == "synthetic":
        key = _key("synthetic", definition_hash())

        def build() -> Library:
            return tabulate_synthetic(grid, progress=progress)
    elif name == "merl-nbrdf":
        zp = nbrdf_zip(data_dir)
        from uvbrdf.library.data import read_manifest

        key = _key("merl-nbrdf", read_manifest("merl-nbrdf")["files"][0]["sha256"])

        def build() -> Library:
            return tabulate_nbrdf(zp, grid, progress)
    elif name == "merl":
        folder = merl_dir(data_dir)
        key = _key("merl", str(folder.resolve()), merl_source_key(merl_files(folder)))

        def build() -> Library:
            return tabulate_merl(folder, grid, progress)
    else:
        raise UvbrdfError(f"unknown library {name!r}; use one of {', '.join(LIBRARIES)}")

    if not cache:
        return build()
    path = library_cache_path(name, grid, key)
    if path.exists():
        try:
            lib = Library.load(path)
            if lib.grid == grid:
                return lib
            raise UvbrdfError(f"{path}: grid {lib.grid.shape} does not match {grid.shape}")
        except UvbrdfError as e:
            warnings.warn(f"rebuilding library cache: {e}", stacklevel=2)
            path.unlink(missing_ok=True)
    lib = build()
    lib.provenance["cache_file"] = path.name
    try:
        lib.save(path)
    except OSError as e:
        warnings.warn(f"could not write the library cache {path}: {e}", stacklevel=2)
    return lib



def load_nbrdf_zip(
    path: str | os.PathLike[str],
    resolution: Grid | str | tuple[int, int, int] = "medium",
    *,
    cache: bool = True,
    progress: bool = True,
) -> Library:
    """Tabulate *any* Neural-BRDF zip of the ``merl_nbrdf.zip`` format (Sztrajman et al. 2021).

    The members ``<folder>/<material>.h5`` are read by :func:`uvbrdf.brdf.nbrdf.read_nbrdf_zip`
    (three dense layers, ``exp(z) - 1`` output); the zip is identified by its own sha256 (no
    manifest entry is needed), which keys the cache. Materials are unlabelled unless their name
    is a MERL name.

    Parameters
    ----------
    path : path-like
        The zip file.
    resolution, cache, progress
        As in :func:`load_library`.

    Raises
    ------
    UvbrdfError
        Missing or unreadable zip, or members that are not Neural-BRDF weight files.
    """
    from uvbrdf.brdf.nbrdf import read_nbrdf_zip, stack_networks

    p = Path(path).expanduser()
    if not p.is_file():
        raise UvbrdfError(f"{p}: no such Neural-BRDF zip; give a .zip of <material>.h5 weight "
                          "files (the format of merl_nbrdf.zip)")
    grid = as_grid(resolution)
    h = hashlib.sha256()
    with open(p, "rb") as fh:
        for block in iter(lambda: fh.read(1 << 20), b""):
            h.update(block)
    digest = h.hexdigest()
    label = "nbrdf-" + "".join(ch if ch.isalnum() or ch in "-_" else "-" for ch in p.stem)

    def build() -> Library:
        st = stack_networks(read_nbrdf_zip(p))
        table = st.tabulate(grid, progress=progress)
        names = list(st.names)
        prov = {
            "library": label,
            "source": f"{p.name} (sha256 {digest})",
            "licence": "as stated by the zip's publisher",
            "citation": "Sztrajman, Rainer, Ritschel, Weyrich, Neural BRDF Representation and "
                        "Importance Sampling, CGF 40(6), 2021 (network format)",
            "method": f"Neural-BRDF networks (uvbrdf.brdf.nbrdf) evaluated at the nodes of grid "
                      f"{grid.shape}, max(0, exp(z) - 1); below-horizon nodes -1; float32",
            "grid": list(grid.shape),
        }
        traits = [MERL_TRAITS.get(n, UNLABELLED) for n in names]
        prov["sha256"] = table_hash(names, table)
        return Library(names, table, grid, traits, prov)

    if not cache:
        return build()
    cpath = library_cache_path(label, grid, _key("nbrdf-zip", digest))
    if cpath.exists():
        try:
            lib = Library.load(cpath)
            if lib.grid == grid:
                return lib
        except UvbrdfError as e:
            warnings.warn(f"rebuilding library cache: {e}", stacklevel=2)
        cpath.unlink(missing_ok=True)
    lib = build()
    lib.provenance["cache_file"] = cpath.name
    try:
        lib.save(cpath)
    except OSError as e:
        warnings.warn(f"could not write the library cache {cpath}: {e}", stacklevel=2)
    return lib


def read_table_npz(path: str | os.PathLike[str]) -> Library:
    """Read a user's own material table: an ``.npz`` with ``table`` (M, N, 3), ``grid``
    (n_theta_h, n_theta_d, n_phi_d) with N their product, and optionally ``names`` (M,).

    Values are BRDFs in 1/sr on MERL's grid warps (:mod:`uvbrdf.brdf.grid`), negative =
    unmeasured. Materials are unlabelled unless their name is a MERL name.

    Examples
    --------
    >>> import tempfile
    >>> d = tempfile.mkdtemp()
    >>> np.savez(f"{d}/t.npz", table=np.full((2, 8 * 4 * 4, 3), 0.1, np.float32),
    ...          grid=[8, 4, 4], names=["a", "b"])
    >>> lib = read_table_npz(f"{d}/t.npz")
    >>> lib.names, lib.grid.shape
    (['a', 'b'], (8, 4, 4))
    """
    p = Path(path).expanduser()
    if not p.is_file():
        raise UvbrdfError(f"{p}: no such file; give an .npz with arrays 'table' (M, N, 3) "
                          "and 'grid' (n_theta_h, n_theta_d, n_phi_d)")
    if not zipfile.is_zipfile(p):
        raise UvbrdfError(f"{p}: not an .npz archive (a text or other file named .npz?); "
                          "save the table with numpy.savez(path, table=..., grid=...)")
    try:
        with np.load(p, allow_pickle=False) as z:
            if "table" not in z or "grid" not in z:
                raise UvbrdfError(f"{p}: needs arrays 'table' and 'grid'; has "
                                  f"{sorted(z.files)}")
            table = np.asarray(z["table"], dtype=np.float32)
            grid = as_grid(tuple(int(x) for x in np.asarray(z["grid"]).ravel()))
            names = [str(n) for n in z["names"]] if "names" in z else None
    except UvbrdfError:
        raise
    except (OSError, ValueError, zipfile.BadZipFile) as e:
        why = "it holds Python objects (pickled arrays), which uvbrdf never loads" \
            if "pickle" in str(e) else str(e)
        raise UvbrdfError(f"{p}: not a readable .npz ({why}); save plain numeric arrays "
                          "table, grid [, names]") from None
    if table.ndim != 3 or table.shape[1:] != (grid.size, 3):
        raise UvbrdfError(f"{p}: table has shape {table.shape}, expected (M, {grid.size}, 3) "
                          f"for grid {grid.shape}")
    if names is not None and len(names) != table.shape[0]:
        raise UvbrdfError(f"{p}: {len(names)} names for {table.shape[0]} materials; give one "
                          "name per material (or none)")
    if names is None:
        names = [f"{p.stem}-{i}" for i in range(table.shape[0])]
    bad = ~np.isfinite(table)
    if bad.any():
        raise UvbrdfError(f"{p}: the table holds {int(bad.sum()):,} NaN/infinite values; mark "
                          "unmeasured cells with a negative value (the MERL convention)")
    prov = {"library": p.stem, "source": str(p), "licence": "the user's",
            "citation": "", "method": "read from a user's .npz table", "grid": list(grid.shape)}
    prov["sha256"] = table_hash(names, table)
    return Library(names, table, grid, [MERL_TRAITS.get(n, UNLABELLED) for n in names], prov)


def load_source(
    spec: str | os.PathLike[str],
    resolution: Grid | str | tuple[int, int, int] = "medium",
    *,
    data_dir: str | os.PathLike[str] | None = None,
    cache: bool = True,
    progress: bool = True,
) -> Library:
    """A library by name (:data:`LIBRARIES`), a Neural-BRDF ``.zip`` or a user ``.npz`` table.

    ``.npz`` tables keep their own grid (``resolution`` is ignored for them); the others are
    tabulated on ``resolution``.

    Examples
    --------
    >>> load_source("synthetic", (8, 4, 4), cache=False, progress=False).table.shape
    (109, 128, 3)
    """
    s = str(spec)
    if s in LIBRARIES:
        return load_library(s, resolution, data_dir=data_dir, cache=cache, progress=progress)
    if s.endswith(".zip"):
        return load_nbrdf_zip(s, resolution, cache=cache, progress=progress)
    if s.endswith(".npz"):
        return read_table_npz(s)
    raise UvbrdfError(f"{s!r}: not a library ({', '.join(LIBRARIES)}), a Neural-BRDF .zip or "
                      "an .npz table")
