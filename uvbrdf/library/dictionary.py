r"""The dictionary of Eq. (3): a material library as one table (Hui et al. 2017, Sec. 3.2).

:class:`Library` stacks :math:`M` tabulated isotropic BRDFs into one ``(M, grid.size, 3)``
float32 table (MERL scale, 1/sr; negative = unmeasured, e.g. below the horizon), with one trait
label per material (Sec. 5.2) and a provenance record; it selects sub-dictionaries
(:meth:`Library.subset`, :meth:`Library.without`), reads the univariate slice and saves / loads
itself as a content-hashed ``.npz``. :class:`Dictionary` is the protocol the later layers accept
(``names``, ``table``, ``grid``, ``traits``). The named libraries are built and cached by
:func:`uvbrdf.library.core.load_library`.
"""

from __future__ import annotations

import hashlib
import json
import os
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
from uvbrdf.library.synthetic import TRAITS

__all__ = ["Dictionary", "Library"]

_FORMAT = "uvbrdf-library/1"


def table_hash(names: Sequence[str], table: NDArray[np.float32]) -> str:
    """SHA-256 of a library's material names, table shape and table bytes (its identity in
    provenance records and caches)."""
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
        prov["sha256"] = table_hash([self.names[i] for i in idx], table)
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
        return table_hash(self.names, self.table)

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
