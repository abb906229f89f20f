"""The one output transaction: check ``--out`` before any work, write beside it, move at the end.

Every command that writes files goes through an :class:`OutputTransaction`, so that

* ``--out`` is checked before any work starts: a path under a file, an unwritable place, an
  existing file or folder that is not a uvbrdf output (unless ``--force``) are refused with one
  line naming the argument and the fix;
* everything is written into a temporary sibling (same folder, so the final move is a rename on
  the same file system), and moved into place only when the command succeeded;
* nothing is left behind on failure or interrupt (the temporary sibling and any folder the
  transaction created are removed).

How a command uses it (declare every output at the top of ``run``, then do the work)::

    from uvbrdf.common.outputs import OutputTransaction

    def run(args):
        with OutputTransaction(force=args.force) as tx:
            folder = tx.folder(args.out)             # a temporary sibling folder of --out
            ...                                      # the work, writing into ``folder``
        return 0                                     # leaving the block moved it into place

``tx.file(path)`` gives a temporary sibling file for one output file, ``tx.files_in(folder)`` a
temporary folder whose files are moved into an existing (possibly shared) folder such as
``results/``.  The command line adds ``--force`` to every sub-command.
"""

from __future__ import annotations

import json
import os
import shutil
import zipfile
from collections.abc import Callable, Iterable
from dataclasses import dataclass
from pathlib import Path
from types import TracebackType

from uvbrdf.errors import UvbrdfError

__all__ = ["OutputTransaction", "is_project_file", "is_project_folder", "PROJECT_FILES"]

#: file names (globs) whose presence marks a folder as a uvbrdf output that may be replaced
PROJECT_FILES: tuple[str, ...] = (
    "capture.json", "gt.npz", "stack.npz", "reconstruction.npz", "summary.json", "run.json",
    "height.npy", "relit.npy", "traits.json", "report.json", "surface.ply", "loo_*.json",
    "library_*.png",
)


def is_project_file(path: str | os.PathLike[str]) -> bool:
    """Whether ``path`` is a file uvbrdf wrote (a tagged ``.npz`` or JSON, or a target layout's
    PDF/PNG beside its JSON), which a command may replace without ``--force``.

    Examples
    --------
    >>> import tempfile, numpy as np
    >>> d = Path(tempfile.mkdtemp())
    >>> np.savez(d / "a.npz", format=np.array("uvbrdf-aligned-stack/1"))
    >>> _ = (d / "notes.txt").write_text("mine")
    >>> is_project_file(d / "a.npz"), is_project_file(d / "notes.txt")
    (True, False)
    """
    p = Path(path)
    if not p.is_file():
        return False
    suffix = p.suffix.lower()
    try:
        if suffix == ".npz":
            if not zipfile.is_zipfile(p):
                return False
            with zipfile.ZipFile(p) as z:
                return "format.npy" in z.namelist()
        if suffix == ".json":
            with open(p, encoding="utf-8") as fh:
                d = json.load(fh)
            return isinstance(d, dict) and str(d.get("format", "")).startswith("uvbrdf")
        if suffix in (".pdf", ".png"):      # a printable target: its layout JSON sits beside it
            return is_project_file(p.with_suffix(".json"))
    except (OSError, ValueError, zipfile.BadZipFile):
        return False
    return False


def is_project_folder(path: str | os.PathLike[str]) -> bool:
    """Whether folder ``path`` holds a uvbrdf output (one of :data:`PROJECT_FILES`, or a tagged
    ``.npz`` / JSON file that :func:`is_project_file` recognises).

    Examples
    --------
    >>> import tempfile
    >>> d = Path(tempfile.mkdtemp())
    >>> is_project_folder(d)
    False
    >>> _ = (d / "summary.json").write_text("{}")
    >>> is_project_folder(d)
    True
    """
    p = Path(path)
    if not p.is_dir():
        return False
    if any(any(p.glob(g)) for g in PROJECT_FILES):
        return True
    tagged = (f for f in sorted(p.iterdir())[:200] if f.suffix.lower() in (".npz", ".json"))
    return any(is_project_file(f) for f in tagged)


@dataclass
class _Item:
    kind: str               # "file", "folder" or "files_in"
    final: Path
    tmp: Path
    replace: bool = False   # folder: replace the whole folder instead of merging into it
    clear: bool = False     # a file (with --force) stands where the folder goes


def _what(what: str, path: Path) -> str:
    return f"{what} {path}" if what else str(path)


class OutputTransaction:
    """Outputs of one command: checked up front, written to temporary siblings, moved at the end.

    Parameters
    ----------
    force : bool
        Replace an existing file or non-empty folder that is not a uvbrdf output (``--force``).

    Notes
    -----
    Leaving the ``with`` block normally commits (renames every temporary sibling into place);
    leaving it by any exception, ``KeyboardInterrupt`` included, removes the temporary siblings
    and the folders the transaction created.  Outside a ``with`` block call :meth:`commit` or
    :meth:`rollback` yourself.

    Examples
    --------
    >>> import tempfile
    >>> d = Path(tempfile.mkdtemp())
    >>> with OutputTransaction() as tx:
    ...     tmp = tx.folder(d / "out")
    ...     _ = (tmp / "a.txt").write_text("done")
    >>> sorted(p.name for p in d.iterdir()), (d / "out" / "a.txt").read_text()
    (['out'], 'done')
    >>> try:
    ...     with OutputTransaction() as tx:
    ...         tmp = tx.folder(d / "other")
    ...         _ = (tmp / "a.txt").write_text("half")
    ...         raise KeyboardInterrupt
    ... except KeyboardInterrupt:
    ...     pass
    >>> sorted(p.name for p in d.iterdir())
    ['out']
    """

    def __init__(self, force: bool = False) -> None:
        self.force = bool(force)
        self._items: list[_Item] = []
        self._made: list[Path] = []      # folders this transaction created, outermost first
        self._done = False

    # -- context ---------------------------------------------------------------------------
    def __enter__(self) -> OutputTransaction:
        return self

    def __exit__(self, et: type[BaseException] | None, ev: BaseException | None,
                 tb: TracebackType | None) -> None:
        if et is None:
            self.commit()
        else:
            self.rollback()

    # -- declarations (each checks its target now, before any work) ------------------------
    def file(self, path: str | os.PathLike[str], what: str = "--out",
             ours: Callable[[Path], bool] | None = None) -> Path:
        """Declare one output file; returns its temporary sibling (same suffix) to write.

        An existing file is replaced only if it is a uvbrdf output (``ours``, default
        :func:`is_project_file`) or with ``--force``; a folder at ``path`` is always refused.
        """
        path = Path(path)
        self._check_file(path, what, ours or is_project_file)
        final = Path(os.path.abspath(path))
        parent = self._make_parent(final, what)
        tmp = parent / f".{final.stem}.partial-{os.getpid()}{final.suffix}"
        self._probe(tmp, what, path, folder=False)
        self._items.append(_Item("file", final, tmp))
        return tmp

    def folder(self, path: str | os.PathLike[str], what: str = "--out",
               ours: Callable[[Path], bool] | None = None, replace: bool = False) -> Path:
        """Declare an output folder; returns a temporary sibling folder to fill.

        At commit its entries are moved into ``path`` (created if missing), replacing entries of
        the same name; with ``replace=True`` the whole folder is replaced.  A non-empty folder
        that is not a uvbrdf output (``ours``, default :func:`is_project_folder`) or a file at
        ``path`` needs ``--force``.
        """
        path = Path(path)
        clear = False
        if path.is_file() or path.is_symlink() and not path.exists():
            if not self.force:
                raise UvbrdfError(f"{_what(what, path)}: is a file, not a folder; choose another "
                                  "folder name, or pass --force to replace the file")
            clear = True
        elif path.is_dir():
            if not os.access(path, os.W_OK | os.X_OK):
                raise UvbrdfError(f"{_what(what, path)}: folder is not writable; choose a "
                                  "writable folder")
            if any(path.iterdir()) and not (ours or is_project_folder)(path) and not self.force:
                raise UvbrdfError(f"{_what(what, path)}: folder is not empty and holds no uvbrdf "
                                  "output; choose an empty or new folder, or pass --force to "
                                  "write into it")
        final = Path(os.path.abspath(path))       # "." and "a/.." have no name of their own
        parent = self._make_parent(final, what)
        tmp = parent / f".{final.name}.partial-{os.getpid()}"
        self._probe(tmp, what, path, folder=True)
        self._items.append(_Item("folder", final, tmp, replace=replace, clear=clear))
        return tmp

    def files_in(self, folder: str | os.PathLike[str], names: Iterable[str] = (),
                 what: str = "--out", ours: Callable[[Path], bool] | None = None) -> Path:
        """Declare files written into a shared folder (e.g. ``results/``); returns a temporary
        folder whose files are moved into ``folder`` at commit (other files there stay).

        ``names`` lists the files known up front; each existing one must be a uvbrdf output
        (``ours``, default :func:`is_project_file`) or ``--force`` be given.
        """
        folder = Path(folder)
        if folder.exists() and not folder.is_dir():
            raise UvbrdfError(f"{_what(what, folder)}: is a file, not a folder; choose a folder")
        for n in names:
            self._check_file(folder / n, what, ours or is_project_file)
        self._make_dirs(folder, what)
        tmp = folder / f".uvbrdf.partial-{os.getpid()}"
        self._probe(tmp, what, folder, folder=True)
        self._items.append(_Item("files_in", folder, tmp))
        return tmp

    # -- end -------------------------------------------------------------------------------
    def commit(self) -> list[Path]:
        """Move every temporary sibling into place; returns the final paths."""
        if self._done:
            return []
        out = []
        try:
            for it in self._items:
                if it.kind == "file":
                    os.replace(it.tmp, it.final)
                    out.append(it.final)
                elif it.kind == "folder":
                    if it.clear:
                        it.final.unlink()
                    if it.replace or not it.final.exists():
                        _replace_folder(it.tmp, it.final)
                    else:
                        _merge(it.tmp, it.final)
                        shutil.rmtree(it.tmp, ignore_errors=True)
                    out.append(it.final)
                else:
                    for f in sorted(it.tmp.iterdir()):
                        dest = it.final / f.name
                        if dest.is_dir() and not f.is_dir():
                            shutil.rmtree(dest)
                        os.replace(f, dest)
                        out.append(dest)
                    shutil.rmtree(it.tmp, ignore_errors=True)
        except OSError as e:
            self.rollback()
            raise UvbrdfError(f"{e.filename or it.final}: cannot move the output into place "
                              f"({e.strerror}); check free space and permissions") from None
        self._done = True
        return out

    def rollback(self) -> None:
        """Remove every temporary sibling and the folders this transaction created."""
        if self._done:
            return
        self._done = True
        for it in self._items:
            if it.tmp.is_dir():
                shutil.rmtree(it.tmp, ignore_errors=True)
            else:
                it.tmp.unlink(missing_ok=True)
                # writers that add their own suffix (np.savez: x.npz) leave siblings of tmp
                for f in it.tmp.parent.glob(it.tmp.name + "*"):
                    f.unlink(missing_ok=True)
        for d in reversed(self._made):
            try:
                d.rmdir()
            except OSError:
                pass

    # -- helpers ---------------------------------------------------------------------------
    def _check_file(self, path: Path, what: str, ours: Callable[[Path], bool]) -> None:
        if path.is_dir():
            raise UvbrdfError(f"{_what(what, path)}: is a folder; give a file name")
        if path.exists() and not self.force and not ours(path):
            raise UvbrdfError(f"{_what(what, path)}: exists and is not a uvbrdf output; choose "
                              "another name, or pass --force to replace it")

    def _make_parent(self, path: Path, what: str) -> Path:
        parent = Path(os.path.abspath(path)).parent
        self._make_dirs(parent, what)
        return parent

    def _make_dirs(self, folder: Path, what: str) -> None:
        folder = Path(os.path.abspath(folder))
        missing = []
        p = folder
        while not p.exists():
            missing.append(p)
            if p.parent == p:
                break
            p = p.parent
        if p.exists() and not p.is_dir():
            raise UvbrdfError(f"{_what(what, folder)}: {p} is a file, not a folder; choose "
                              "another place")
        for d in reversed(missing):
            try:
                d.mkdir()
            except OSError as e:
                raise UvbrdfError(f"{_what(what, folder)}: cannot create folder {d} "
                                  f"({e.strerror}); choose a writable place") from None
            self._made.append(d)

    def _probe(self, tmp: Path, what: str, final: Path, folder: bool) -> None:
        try:
            if folder:
                if tmp.exists():
                    shutil.rmtree(tmp)
                tmp.mkdir()
            else:
                tmp.touch()
        except OSError as e:
            self.rollback()
            raise UvbrdfError(f"{_what(what, final)}: cannot write there ({e.strerror}); choose "
                              "a writable place") from None


def _replace_folder(tmp: Path, final: Path) -> None:
    if final.exists():
        old = final.with_name(f".{final.name}.old-{os.getpid()}")
        os.replace(final, old)
        os.replace(tmp, final)
        shutil.rmtree(old, ignore_errors=True)
    else:
        os.replace(tmp, final)


def _merge(src: Path, dest: Path) -> None:
    for f in sorted(src.iterdir()):
        d = dest / f.name
        if f.is_dir():
            if d.is_dir():
                _merge(f, d)
                continue
            if d.exists():
                d.unlink()
            os.replace(f, d)
        else:
            if d.is_dir():
                shutil.rmtree(d)
            os.replace(f, d)
