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
"""

from __future__ import annotations

import hashlib
import json
import os
import warnings
import zipfile
from collections.abc import Iterable, Sequence
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any, Protocol, runtime_checkable

import numpy as np
from numpy.typing import NDArray

from uvbrdf.brdf.grid import Grid, as_grid
from uvbrdf.brdf.tabulated import TabulatedBRDF
from uvbrdf.errors import UvbrdfError
from uvbrdf.library.synthetic import TRAITS, definition_hash, geometry, synthetic_materials

__all__ = [
    "TRAITS",
    "MERL_TRAITS",
    "LIBRARIES",
    "Dictionary",
    "Library",
    "load_library",
    "load_nbrdf_zip",
    "read_table_npz",
    "load_source",
    "library_cache_path",
    "tabulate_synthetic",
]

#: Library names accepted by :func:`load_library`.
LIBRARIES: tuple[str, ...] = ("synthetic", "merl-nbrdf", "merl")

#: Bump when the tabulation code changes in a way that changes table values.
_TABULATION_VERSION = 1
_FORMAT = "uvbrdf-library/1"

_M, _F, _A = TRAITS  # "metal+metallic-paint", "fabric+diffuse-paint", "acrylic+plastic"

#: Trait labels of the 100 public MERL materials (Hui et al. 2017, Sec. 5.2, three groups chosen
#: "by visual inspection"). Materials outside the named families go to the closest group:
#: metallic minerals and effect (pearl, colour-changing) paints -> metal + metallic paint;
#: matte ceramics, foams and the diffuse standard -> fabric + diffuse paint; finished woods,
#: phenolics, rubbers, polymers (delrin, nylon, pvc, teflon, polyethylene), polished stones and
#: glossy ceramics (a coloured body under a dielectric gloss) -> acrylic + plastic.
MERL_TRAITS: dict[str, str] = {
    "alum-bronze": _M, "alumina-oxide": _F, "aluminium": _M, "aventurnine": _A,
    "beige-fabric": _F, "black-fabric": _F, "black-obsidian": _A, "black-oxidized-steel": _M,
    "black-phenolic": _A, "black-soft-plastic": _A, "blue-acrylic": _A, "blue-fabric": _F,
    "blue-metallic-paint": _M, "blue-metallic-paint2": _M, "blue-rubber": _A, "brass": _M,
    "cherry-235": _A, "chrome": _M, "chrome-steel": _M, "colonial-maple-223": _A,
    "color-changing-paint1": _M, "color-changing-paint2": _M, "color-changing-paint3": _M,
    "dark-blue-paint": _F, "dark-red-paint": _F, "dark-specular-fabric": _F, "delrin": _A,
    "fruitwood-241": _A, "gold-metallic-paint": _M, "gold-metallic-paint2": _M,
    "gold-metallic-paint3": _M, "gold-paint": _M, "gray-plastic": _A,
    "grease-covered-steel": _M, "green-acrylic": _A, "green-fabric": _F, "green-latex": _A,
    "green-metallic-paint": _M, "green-metallic-paint2": _M, "green-plastic": _A,
    "hematite": _M, "ipswich-pine-221": _A, "light-brown-fabric": _F, "light-red-paint": _F,
    "maroon-plastic": _A, "natural-209": _A, "neoprene-rubber": _A, "nickel": _M,
    "nylon": _A, "orange-paint": _F, "pearl-paint": _M, "pickled-oak-260": _A,
    "pink-fabric": _F, "pink-fabric2": _F, "pink-felt": _F, "pink-jasper": _A,
    "pink-plastic": _A, "polyethylene": _A, "polyurethane-foam": _F, "pure-rubber": _A,
    "purple-paint": _F, "pvc": _A, "red-fabric": _F, "red-fabric2": _F,
    "red-metallic-paint": _M, "red-phenolic": _A, "red-plastic": _A,
    "red-specular-plastic": _A, "silicon-nitrade": _A, "silver-metallic-paint": _M,
    "silver-metallic-paint2": _M, "silver-paint": _M, "special-walnut-224": _A,
    "specular-black-phenolic": _A, "specular-blue-phenolic": _A,
    "specular-green-phenolic": _A, "specular-maroon-phenolic": _A,
    "specular-orange-phenolic": _A, "specular-red-phenolic": _A,
    "specular-violet-phenolic": _A, "specular-white-phenolic": _A,
    "specular-yellow-phenolic": _A, "ss440": _M, "steel": _M, "teflon": _A,
    "tungsten-carbide": _M, "two-layer-gold": _M, "two-layer-silver": _M,
    "violet-acrylic": _A, "violet-rubber": _A, "white-acrylic": _A,
    "white-diffuse-bball": _F, "white-fabric": _F, "white-fabric2": _F, "white-marble": _A,
    "white-paint": _F, "yellow-matte-plastic": _A, "yellow-paint": _F,
    "yellow-phenolic": _A, "yellow-plastic": _A,
}

#: Trait of a material whose name is not in :data:`MERL_TRAITS` (e.g. a renamed MERL file).
UNLABELLED = "unlabelled"


def _table_hash(names: Sequence[str], table: NDArray[np.float32]) -> str:
    h = hashlib.sha256()
    h.update("\n".join(names).encode())
    h.update(str(table.shape).encode())
    h.update(np.ascontiguousarray(table).tobytes())
    return h.hexdigest()


# --------------------------------------------------------------------------------------------
# the Library
# --------------------------------------------------------------------------------------------
@runtime_checkable
class Dictionary(Protocol):
    """What the method needs of a dictionary of materials (Hui et al. 2017, Sec. 3.2 and 5.2).

    ``names`` (M,), a stacked ``table`` (M, grid.size, 3) of tabulated BRDFs (1/sr, MERL scale,
    negative = unmeasured) on ``grid``, and one trait label per material in ``traits``.
    :class:`Library` is the one implementation; a sub-dictionary is :meth:`Library.subset`.
    Functions downstream (the simulator, the scenes, the reconstruction, the trait maps) accept
    any object with these four attributes.

    Examples
    --------
    >>> g = Grid(2, 2, 2)
    >>> isinstance(Library(["x"], np.zeros((1, 8, 3)), g, [TRAITS[2]]), Dictionary)
    True
    """

    @property
    def names(self) -> list[str]: ...

    @property
    def table(self) -> NDArray[np.float32]: ...

    @property
    def grid(self) -> Grid: ...

    @property
    def traits(self) -> list[str]: ...


@dataclass(eq=False)
class Library:
    """A stack of tabulated materials on one grid, with trait labels and provenance.

    Parameters
    ----------
    names : list of str
        Unique material names.
    table : ndarray, shape (M, grid.size, 3), float32
        BRDF values in 1/sr (MERL scale); negative = unmeasured.
    grid : Grid
    traits : list of str
        One trait label per material (see :data:`TRAITS`).
    provenance : dict
        JSON-serialisable: ``source``, ``licence``, ``citation``, ``method``, ``sha256`` ...

    Examples
    --------
    >>> g = Grid(4, 2, 2)
    >>> lib = Library(["a", "b"], np.ones((2, g.size, 3), np.float32), g,
    ...               [TRAITS[0], TRAITS[1]])
    >>> len(lib), lib.index("b"), lib.univariate().shape
    (2, 1, (2, 4, 3))
    >>> lib.without(["a"]).names
    ['b']
    """

    names: list[str]
    table: NDArray[np.float32]
    grid: Grid
    traits: list[str]
    provenance: dict[str, Any] = field(default_factory=dict)

    def __post_init__(self) -> None:
        self.grid = as_grid(self.grid)
        self.names = [str(n) for n in self.names]
        self.traits = [str(t) for t in self.traits]
        t = np.asarray(self.table)
        if t.dtype != np.float32:
            t = t.astype(np.float32)
        m = len(self.names)
        if t.shape != (m, self.grid.size, 3):
            raise UvbrdfError(
                f"Library: table must have shape ({m}, {self.grid.size}, 3) for {m} names on grid "
                f"{self.grid.shape}, got {t.shape}")
        if len(self.traits) != m:
            raise UvbrdfError(f"Library: {len(self.traits)} trait labels for {m} materials")
        if len(set(self.names)) != m:
            dup = sorted({n for n in self.names if self.names.count(n) > 1})
            raise UvbrdfError(f"Library: material names must be unique; repeated: {dup}")
        self.table = t
        self._index = {n: i for i, n in enumerate(self.names)}

    def __len__(self) -> int:
        return len(self.names)

    def __repr__(self) -> str:
        src = self.provenance.get("library", self.provenance.get("source", "?"))
        return f"Library({src!r}, {len(self)} materials, grid {self.grid.shape})"

    # -- lookup -------------------------------------------------------------------------------
    def index(self, name: str | int) -> int:
        """Position of material ``name`` (an int is checked and returned).

        Examples
        --------
        >>> g = Grid(2, 2, 2)
        >>> Library(["x"], np.zeros((1, 8, 3)), g, [TRAITS[2]]).index("x")
        0
        """
        if isinstance(name, (int, np.integer)):
            i = int(name)
            if not -len(self) <= i < len(self):
                raise UvbrdfError(f"material index {i} out of range for {len(self)} materials")
            return i % len(self)
        try:
            return self._index[name]
        except KeyError:
            import difflib

            close = difflib.get_close_matches(str(name), self.names, n=3)
            hint = f"; did you mean {', '.join(close)}?" if close else ""
            raise UvbrdfError(f"no material {name!r} in this library{hint}") from None

    def _indices(self, names_or_indices: Iterable[str | int]) -> list[int]:
        if isinstance(names_or_indices, (str, int, np.integer)):
            names_or_indices = [names_or_indices]
        return [self.index(n) for n in names_or_indices]

    def brdf(self, name: str | int) -> TabulatedBRDF:
        """Material ``name`` (or index) as a :class:`~uvbrdf.brdf.tabulated.TabulatedBRDF` (a view).

        Examples
        --------
        >>> g = Grid(2, 2, 2)
        >>> Library(["x"], np.zeros((1, 8, 3)), g, [TRAITS[2]]).brdf("x").values.shape
        (8, 3)
        """
        i = self.index(name)
        return TabulatedBRDF(self.grid, self.table[i], self.names[i])

    def subset(self, names_or_indices: Iterable[str | int]) -> Library:
        """A new library of the given materials, in the given order (table copied).

        Examples
        --------
        >>> g = Grid(2, 2, 2)
        >>> lib = Library(["x", "y", "z"], np.zeros((3, 8, 3)), g, [TRAITS[0]] * 3)
        >>> lib.subset(["z", 0]).names
        ['z', 'x']
        """
        idx = self._indices(names_or_indices)
        prov = dict(self.provenance)
        prov["subset_of"] = self.provenance.get("sha256")
        table = self.table[idx]
        prov["sha256"] = _table_hash([self.names[i] for i in idx], table)
        return Library([self.names[i] for i in idx], table, self.grid,
                       [self.traits[i] for i in idx], prov)

    def without(self, names: Iterable[str | int]) -> Library:
        """All materials except ``names`` (e.g. leave-one-out, Sec. 3.2).

        Examples
        --------
        >>> g = Grid(2, 2, 2)
        >>> Library(["x", "y"], np.zeros((2, 8, 3)), g, [TRAITS[0]] * 2).without("x").names
        ['y']
        """
        drop = set(self._indices(names))
        return self.subset([i for i in range(len(self)) if i not in drop])

    # -- views --------------------------------------------------------------------------------
    def univariate(self) -> NDArray[np.float32]:
        """The univariate slices rho(theta_h, 0, 0) at the theta_h nodes: (M, n_theta_h, 3).

        Hui et al. (2017), Sec. 3: the nodes ``(i, 0, 0)`` of the grid, as stored.

        Examples
        --------
        >>> g = Grid(3, 2, 2)
        >>> t = np.arange(12.0).reshape(1, 12, 1).repeat(3, 2)
        >>> Library(["x"], t, g, [TRAITS[0]]).univariate()[0, :, 0]
        array([0., 4., 8.], dtype=float32)
        """
        return self.table[:, self.grid.univariate_indices()]

    @property
    def measured(self) -> NDArray[np.bool_]:
        """(M, grid.size) mask: all three channels >= 0."""
        return np.all(self.table >= 0, axis=-1)

    @property
    def measured_all(self) -> NDArray[np.bool_]:
        """(grid.size,) mask of nodes measured in every material."""
        return np.all(self.table >= 0, axis=(0, 2))

    def trait_groups(self) -> dict[str, list[int]]:
        """Trait label -> material indices, in :data:`TRAITS` order (other labels after).

        Examples
        --------
        >>> g = Grid(2, 2, 2)
        >>> traits = [TRAITS[2], TRAITS[0], TRAITS[2]]
        >>> lib = Library(["x", "y", "z"], np.zeros((3, 8, 3)), g, traits)
        >>> lib.trait_groups()
        {'metal+metallic-paint': [1], 'acrylic+plastic': [0, 2]}
        """
        order = list(TRAITS) + sorted(set(self.traits) - set(TRAITS))
        out = {t: [i for i, x in enumerate(self.traits) if x == t] for t in order}
        return {t: v for t, v in out.items() if v}

    def content_hash(self) -> str:
        """sha256 of the names and table bytes (what ``provenance['sha256']`` records)."""
        return _table_hash(self.names, self.table)

    # -- files --------------------------------------------------------------------------------
    def save(self, path: str | os.PathLike[str]) -> Path:
        """Write the library to one ``.npz`` file, atomically (temporary name, then rename).

        Uncompressed (tables of floats barely compress); the zip CRCs and the stored sha256
        let :meth:`load` detect corruption.

        Examples
        --------
        >>> import tempfile, os
        >>> g = Grid(2, 2, 2)
        >>> lib = Library(["x"], np.full((1, 8, 3), 0.5), g, [TRAITS[1]], {"source": "doc"})
        >>> p = lib.save(os.path.join(tempfile.mkdtemp(), "lib.npz"))
        >>> Library.load(p).names, float(Library.load(p).table.max())
        (['x'], 0.5)
        """
        p = Path(path)
        p.parent.mkdir(parents=True, exist_ok=True)
        prov = dict(self.provenance)
        prov.setdefault("sha256", self.content_hash())
        meta = {"format": _FORMAT, "names": self.names, "traits": self.traits,
                "grid": list(self.grid.shape), "provenance": prov}
        tmp = p.with_name(f".{p.name}.tmp-{os.getpid()}")
        try:
            with open(tmp, "wb") as f:
                np.savez(f, table=self.table,
                         meta=np.frombuffer(json.dumps(meta).encode(), dtype=np.uint8))
            os.replace(tmp, p)
        finally:
            if tmp.exists():
                tmp.unlink()
        return p

    @classmethod
    def load(cls, path: str | os.PathLike[str], verify: bool = True) -> Library:
        """Read a library written by :meth:`save`.

        Parameters
        ----------
        verify : bool
            Recompute the table's sha256 and compare it with the stored one.

        Raises
        ------
        UvbrdfError
            Missing, truncated, corrupt or foreign file (the message names it).
        """
        p = Path(path)
        if not p.is_file():
            raise UvbrdfError(f"{p}: library file not found")
        try:
            with np.load(p, allow_pickle=False) as z:
                meta = json.loads(bytes(z["meta"]).decode())
                table = z["table"]
        except (OSError, ValueError, KeyError, EOFError, zipfile.BadZipFile,
                json.JSONDecodeError, UnicodeDecodeError) as e:
            # numpy's hint for a non-zip file (load it unsafely) is never the fix
            why = "not an .npz archive of plain arrays" if "pickle" in str(e) else str(e)
            raise UvbrdfError(f"{p}: not a readable uvbrdf library file ({why}); delete it "
                              "(it is rebuilt when it is a cache file)") from None
        if meta.get("format") != _FORMAT:
            raise UvbrdfError(f"{p}: unknown library format {meta.get('format')!r}")
        lib = cls(meta["names"], table, Grid(*meta["grid"]), meta["traits"], meta["provenance"])
        if verify and lib.provenance.get("sha256") != lib.content_hash():
            raise UvbrdfError(f"{p}: content hash mismatch (file corrupt); delete it")
        return lib


# --------------------------------------------------------------------------------------------
# building the libraries
# --------------------------------------------------------------------------------------------
def _bar(total: int, desc: str, progress: bool, unit: str = "node"):
    if not progress:
        return None
    from tqdm.auto import tqdm

    return tqdm(total=total, desc=desc, unit=unit, unit_scale=True)


def tabulate_synthetic(grid: Grid | str | tuple[int, int, int] = "medium",
                       progress: bool = False, chunk: int = 1 << 15) -> Library:
    """Tabulate the synthetic materials (:func:`uvbrdf.library.synthetic.synthetic_materials`) on a
    grid.

    Nodes are processed in chunks: the light/view geometry of a chunk is computed once and
    shared by all materials; nodes below the horizon (:meth:`Grid.above_horizon`) are -1.

    Examples
    --------
    >>> lib = tabulate_synthetic((6, 3, 3))
    >>> lib.table.shape[1:], lib.table.dtype, len(lib) > 90
    ((54, 3), dtype('float32'), True)
    """
    from uvbrdf.brdf.coords import half_diff_to_dirs

    grid = as_grid(grid)
    mats = synthetic_materials()
    table = np.full((len(mats), grid.size, 3), -1.0, dtype=np.float32)
    above = np.flatnonzero(grid.above_horizon())
    th_n, td_n, pd_n = grid.theta_h_nodes(), grid.theta_d_nodes(), grid.phi_d_nodes()
    per_h = grid.n_theta_d * grid.n_phi_d
    bar = _bar(above.size * len(mats), f"tabulate synthetic {grid.shape}", progress)
    with np.errstate(divide="ignore", invalid="ignore", over="ignore", under="ignore"):
        for s in range(0, above.size, chunk):
            k = above[s:s + chunk]
            ih, rem = np.divmod(k, per_h)
            jd, kp = np.divmod(rem, grid.n_phi_d)
            wi, wo = half_diff_to_dirs(th_n[ih], td_n[jd], pd_n[kp])
            g = geometry(wi, wo)
            for m, mat in enumerate(mats):
                f = mat.eval_geometry(g)
                table[m, k] = np.where(np.isfinite(f), np.maximum(f, 0.0), 0.0)
                if bar is not None:
                    bar.update(k.size)
    if bar is not None:
        bar.close()
    names = [m.name for m in mats]
    prov = {
        "library": "synthetic",
        "source": "uvbrdf.library.synthetic (analytic lobes defined by the project)",
        "licence": "MIT (generated by uvbrdf)",
        "citation": f"uvbrdf synthetic library v{_synthetic_version()}; models: Walter et al. "
                    "2007 (GGX), Oren & Nayar 1994, Estevez & Kulla 2017 (sheen), Cook & "
                    "Torrance 1982 (Fresnel)",
        "method": f"analytic evaluation at the nodes of grid {grid.shape} (MERL warps, nodes at "
                  "bin lower edges); below-horizon nodes -1; float32",
        "definition_sha256": definition_hash(),
        "grid": list(grid.shape),
        "families": {m.name: m.family for m in mats},
    }
    table_hash = _table_hash(names, table)
    prov["sha256"] = table_hash
    return Library(names, table, grid, [m.trait for m in mats], prov)


def _synthetic_version() -> int:
    from uvbrdf.library.synthetic import SYNTHETIC_VERSION

    return SYNTHETIC_VERSION


def _nbrdf_zip(data_dir: str | os.PathLike[str] | None) -> Path:
    """Locate a verified ``merl_nbrdf.zip``: data_dir, $UVBRDF_DATA_DIR, the fetch cache."""
    from uvbrdf.library.data import dataset_cache_dir, find_local_file, read_manifest

    m = read_manifest("merl-nbrdf")
    entry = m["files"][0]
    p = find_local_file("merl-nbrdf", entry["name"], [data_dir] if data_dir else [])
    if p is not None:
        return p
    looked = [str(Path(data_dir))] if data_dir else []
    if os.environ.get("UVBRDF_DATA_DIR"):
        looked.append(f"$UVBRDF_DATA_DIR={os.environ['UVBRDF_DATA_DIR']} (and merl_fits/)")
    looked.append(str(dataset_cache_dir("merl-nbrdf")))
    raise UvbrdfError(
        f"merl-nbrdf: {entry['name']} (size {entry['size']}, sha256 {entry['sha256']}) not found "
        f"in {', '.join(looked)}. Run `uvbrdf fetch merl-nbrdf`, or download "
        f"{entry['urls'][0]} by hand and put it in a folder given as data_dir / "
        "$UVBRDF_DATA_DIR")


def _tabulate_nbrdf(zip_path: Path, grid: Grid, progress: bool) -> Library:
    from uvbrdf.brdf.nbrdf import read_nbrdf_zip, stack_networks
    from uvbrdf.library.data import read_manifest

    nets = read_nbrdf_zip(zip_path)
    st = stack_networks(nets)
    table = st.tabulate(grid, progress=progress)
    names = list(st.names)
    m = read_manifest("merl-nbrdf")
    prov = {
        "library": "merl-nbrdf",
        "source": f"{m['files'][0]['urls'][0]} (sha256 {m['files'][0]['sha256']})",
        "licence": m["licence"]["spdx"] + (" - " + m["licence"].get("notes", "")),
        "citation": m["citation"]["text"] + " Data: " + read_manifest("merl-100")["citation"][
            "text"],
        "method": f"Neural-BRDF networks (uvbrdf.brdf.nbrdf) evaluated at the nodes of grid "
                  f"{grid.shape}, max(0, exp(z) - 1); below-horizon nodes -1; float32",
        "grid": list(grid.shape),
    }
    traits = [MERL_TRAITS.get(n, UNLABELLED) for n in names]
    prov["sha256"] = _table_hash(names, table)
    return Library(names, table, grid, traits, prov)


def _merl_dir(data_dir: str | os.PathLike[str] | None) -> Path:
    d = data_dir if data_dir is not None else os.environ.get("UVBRDF_MERL_DIR")
    if d is None:
        from uvbrdf.library.data import dataset_cache_dir

        fetched = dataset_cache_dir("merl-100")
        if fetched.is_dir() and any(fetched.glob("*.binary")):
            return fetched
        raise UvbrdfError(
            "merl: no folder of MERL .binary files given; pass data_dir=... (CLI: --data-dir) or "
            "set UVBRDF_MERL_DIR (get the files with `uvbrdf fetch merl-100`, see "
            "data_manifest/merl-100.json)")
    p = Path(d).expanduser()
    if not p.is_dir():
        raise UvbrdfError(f"merl: {p} is not a folder of MERL .binary files")
    return p


def _merl_files(folder: Path) -> list[Path]:
    files = sorted(folder.glob("*.binary"))
    if not files:
        sub = folder / "merl-100"
        if sub.is_dir():
            files = sorted(sub.glob("*.binary"))
    if not files:
        raise UvbrdfError(f"merl: no *.binary files in {folder}")
    return files


def _merl_source_key(files: list[Path]) -> str:
    h = hashlib.sha256()
    for f in files:
        st = f.stat()
        h.update(f"{f.name}\0{st.st_size}\0{st.st_mtime_ns}\n".encode())
    return h.hexdigest()


def _tabulate_merl(folder: Path, grid: Grid, progress: bool) -> Library:
    from uvbrdf.brdf.merl import read_merl, validate_merl_file

    files = _merl_files(folder)
    good: list[Path] = []
    bad: list[str] = []
    for f in files:
        try:
            validate_merl_file(f)
            good.append(f)
        except UvbrdfError as e:
            bad.append(str(e))
    if bad:
        warnings.warn("merl: skipping invalid files: " + " | ".join(bad), stacklevel=3)
    if not good:
        raise UvbrdfError(f"merl: no valid MERL .binary file in {folder} ({len(bad)} invalid)")
    table = np.empty((len(good), grid.size, 3), dtype=np.float32)
    bar = _bar(len(good), f"read MERL files -> {grid.shape}", progress, unit="file")
    from uvbrdf.brdf.grid import MERL_GRID

    names = []
    for i, f in enumerate(good):
        b = read_merl(f, dtype=np.float32)
        if grid != MERL_GRID:
            coarser = all(a >= c for a, c in zip(MERL_GRID.shape, grid.shape, strict=True))
            b = b.resample(grid, "box" if coarser else "trilinear")
        v = b.values
        table[i] = np.where(np.all(v >= 0, axis=-1, keepdims=True), v, -1.0)
        names.append(f.stem)
        if bar is not None:
            bar.update(1)
    if bar is not None:
        bar.close()
    from uvbrdf.library.data import read_manifest

    m = read_manifest("merl-100")
    prov = {
        "library": "merl",
        "source": f"MERL .binary files in {folder}: " + ", ".join(f.name for f in good),
        "skipped": bad,
        "licence": m["licence"]["spdx"],
        "citation": m["citation"]["text"],
        "method": f"uvbrdf.brdf.merl.read_merl, box-averaged onto grid {grid.shape} "
                  f"(identity on the "
                  "MERL grid, trilinear if finer); unmeasured cells -1; float32",
        "grid": list(grid.shape),
    }
    traits = [MERL_TRAITS.get(n, UNLABELLED) for n in names]
    prov["sha256"] = _table_hash(names, table)
    return Library(names, table, grid, traits, prov)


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
        tqdm progress bars while tabulating.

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
        zp = _nbrdf_zip(data_dir)
        from uvbrdf.library.data import read_manifest

        key = _key("merl-nbrdf", read_manifest("merl-nbrdf")["files"][0]["sha256"])

        def build() -> Library:
            return _tabulate_nbrdf(zp, grid, progress)
    elif name == "merl":
        folder = _merl_dir(data_dir)
        key = _key("merl", str(folder.resolve()), _merl_source_key(_merl_files(folder)))

        def build() -> Library:
            return _tabulate_merl(folder, grid, progress)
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
        prov["sha256"] = _table_hash(names, table)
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
    prov["sha256"] = _table_hash(names, table)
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
