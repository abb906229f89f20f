"""The one output transaction: check ``--out`` before any work, write beside it, move at the end.

Every command that writes files goes through an :class:`OutputTransaction`, so that

* ``--out`` is checked before any work starts: a path under a file, an unwritable place, a
  folder where a file is expected, and any existing output (a file, or a non-empty folder) unless
  ``--force`` are refused with one line naming the argument and the fix;
* everything is written into a hidden temporary sibling (same folder, so the final move is a
  rename on the same file system), and moved into place only when the command succeeded;
* nothing is left behind on failure or interrupt (the temporary sibling and any folder the
  transaction created are removed); the command line turns SIGTERM and SIGHUP into the same
  interrupt as Ctrl-C;
* each temporary sibling's name records its owner (``.OUT.partial-PID-START-N``: the process id
  and the process's start time), so the partials a killed command (SIGKILL, a power cut) left
  behind are recognised and removed by the next command writing beside them
  (:func:`sweep_stale_partials`), which says so in one warning line;
* two commands writing one ``--out`` at once never mix: the first to finish moves its output
  into place, the other fails with one line and keeps nothing (unless ``--force``).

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

import errno
import itertools
import json
import os
import re
import shutil
import warnings
import zipfile
from collections.abc import Callable, Iterable
from dataclasses import dataclass
from pathlib import Path
from types import TracebackType

from uvbrdf.errors import UvbrdfError

__all__ = ["OutputTransaction", "is_project_file", "is_project_folder", "PROJECT_FILES",
           "partial_path", "owner_alive", "sweep_stale_partials", "final_name"]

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


# -- owned temporary names -----------------------------------------------------------------------
_SEQ = itertools.count()
#: ``.partial-PID-START-N`` (or the older ``.partial-PID``) inside a temporary sibling's name
_OWNER_RE = re.compile(r"\.(?:partial|old)-(\d+)(?:-(\d+))?(?:-\d+)?(?=\.|$)")


def _start_time(pid: int) -> int | None:
    """Process ``pid``'s start time (clock ticks after boot, /proc/PID/stat field 22), or None
    where /proc is not there or the process is gone."""
    try:
        with open(f"/proc/{pid}/stat", encoding="ascii", errors="replace") as fh:
            text = fh.read()
    except OSError:
        return None
    try:
        return int(text.rsplit(")", 1)[1].split()[19])
    except (IndexError, ValueError):
        return None


def _owner_tag() -> str:
    pid = os.getpid()
    return f"{pid}-{_start_time(pid) or 0}-{next(_SEQ)}"


def partial_path(final: str | os.PathLike[str], kind: str = "partial") -> Path:
    """The hidden temporary sibling of ``final`` owned by this process.

    Its name records the owner: ``.NAME.partial-PID-START-N`` for a folder or a file without a
    suffix, ``.STEM.partial-PID-START-N.SUFFIX`` for a file with one (writers such as
    ``np.savez`` keep the suffix), with the process id, its start time (:func:`owner_alive`) and
    a counter.  ``kind="old"`` names the sibling an output being replaced is moved to.

    Examples
    --------
    >>> p = partial_path("/data/scan")
    >>> p.parent.as_posix(), p.name.startswith(".scan.partial-%d-" % os.getpid())
    ('/data', True)
    >>> partial_path("/data/stack.npz").suffix
    '.npz'
    """
    final = Path(os.path.abspath(final))
    tag = f"{kind}-{_owner_tag()}"
    if final.suffix and kind == "partial":
        return final.with_name(f".{final.stem}.{tag}{final.suffix}")
    return final.with_name(f".{final.name}.{tag}")


def owner_alive(pid: int, start: int | None) -> bool:
    """Whether process ``pid`` still runs and is the one that started at ``start`` (clock ticks,
    as in :func:`partial_path`; 0 or None: the process id alone decides).

    Examples
    --------
    >>> owner_alive(os.getpid(), _start_time(os.getpid()))
    True
    >>> owner_alive(os.getpid(), (_start_time(os.getpid()) or 0) + 1)   # a re-used process id
    False
    """
    if pid <= 0:
        return False
    try:
        os.kill(pid, 0)
    except ProcessLookupError:
        return False
    except PermissionError:            # another user's process: alive
        pass
    if start:
        now = _start_time(pid)
        if now is not None and now != start:
            return False
    return True


def _stale_candidates(final: Path) -> list[Path]:
    """Hidden siblings of ``final`` that are its temporaries, a temporary's own temporaries
    (``..NAME.partial-...``, left when a writer inside a command was killed too) included."""
    heads = (f"{final.name}.", f"{final.stem}.", "uvbrdf.")
    try:
        entries = list(final.parent.iterdir())
    except OSError:
        return []
    return sorted(p for p in entries if p.name.startswith(".")
                  and p.name.lstrip(".").startswith(heads)
                  and (".partial-" in p.name or ".old-" in p.name))


def sweep_stale_partials(final: str | os.PathLike[str], say: bool = True) -> list[Path]:
    """Remove the temporary siblings of ``final`` whose owner process has ended.

    A command stopped by SIGKILL (or a crash of the machine) cannot clean up; its hidden
    ``.NAME.partial-PID-START-N`` (and ``.NAME.old-...``) siblings are recognised by their owner
    (:func:`owner_alive`) and removed here, before the next command writes beside them.
    Partials of running commands, and names that record no owner, are left alone.  With
    ``say`` one warning line names what was removed.

    Returns
    -------
    list of Path: what was removed.

    Examples
    --------
    >>> import tempfile
    >>> d = Path(tempfile.mkdtemp())
    >>> (d / ".scan.partial-999999999-1-0").mkdir()          # no such process
    >>> (d / (".scan.partial-%d-0-0" % os.getpid())).mkdir()  # this one: still running
    >>> [p.name for p in sweep_stale_partials(d / "scan", say=False)]
    ['.scan.partial-999999999-1-0']
    """
    final = Path(os.path.abspath(final))
    removed = []
    for p in _stale_candidates(final):
        m = _OWNER_RE.search(p.name)
        if m is None:
            continue
        pid, start = int(m.group(1)), int(m.group(2)) if m.group(2) else None
        if owner_alive(pid, start):
            continue
        try:
            if p.is_dir() and not p.is_symlink():
                shutil.rmtree(p)
            else:
                p.unlink()
        except OSError:
            continue
        removed.append(p)
    if removed and say:
        n = len(removed)
        warnings.warn(f"removed {n} stale partial output{'s' if n != 1 else ''} of stopped "
                      f"commands beside {final} ({', '.join(p.name for p in removed[:3])}"
                      f"{' ...' if n > 3 else ''})", stacklevel=3)
    return removed


def final_name(path: str | os.PathLike[str]) -> str:
    """The output path a temporary sibling (or a file inside one) stands for.

    Examples
    --------
    >>> final_name(partial_path("/data/scan") / "maps" / "normals.png")
    '/data/scan/maps/normals.png'
    >>> final_name(partial_path("/data/stack.npz"))
    '/data/stack.npz'
    """
    parts = list(Path(path).parts)
    for i, part in enumerate(parts):
        m = _OWNER_RE.search(part)
        if part.startswith(".") and m is not None and ".partial-" in part:
            parts[i] = part[1:m.start()] + part[m.end():]
    return str(Path(*parts)) if parts else str(path)


@dataclass
class _Item:
    kind: str               # "file", "folder" or "files_in"
    final: Path
    tmp: Path
    replace: bool = False   # folder: replace the whole folder instead of merging into it
    clear: bool = False     # a file (with --force) stands where the folder goes
    existed: bool = False   # the output was there when declared (so --force was given)
    names: tuple[str, ...] = ()


def _what(what: str, path: Path) -> str:
    return f"{what} {path}" if what else str(path)


def _occupied(path: Path) -> bool:
    """Whether ``path`` holds an output: a file, a symlink, or a non-empty folder."""
    if path.is_dir() and not path.is_symlink():
        try:
            return any(path.iterdir())
        except OSError:
            return True
    return path.exists() or path.is_symlink()


def _lost_race(what: str, path: Path) -> UvbrdfError:
    return UvbrdfError(f"{_what(what, path)}: another command wrote it while this one ran; its "
                       "output is kept and this one's discarded; choose another --out, or pass "
                       "--force to replace it")


class OutputTransaction:
    """Outputs of one command: checked up front, written to temporary siblings, moved at the end.

    Parameters
    ----------
    force : bool
        Replace an existing output file, or write into a non-empty folder (``--force``).

    Notes
    -----
    Leaving the ``with`` block normally commits (renames every temporary sibling into place);
    leaving it by any exception, ``KeyboardInterrupt`` included, removes the temporary siblings
    and the folders the transaction created.  Outside a ``with`` block call :meth:`commit` or
    :meth:`rollback` yourself.  Without ``force`` an output that another command put in place
    meanwhile is not replaced: the commit fails (:class:`UvbrdfError`) and keeps nothing.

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
    >>> try:                       # an existing output needs --force
    ...     OutputTransaction().folder(d / "out")
    ... except UvbrdfError as e:
    ...     print(str(e).split(": ", 1)[1].split(";")[0])
    folder is not empty and holds no uvbrdf output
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

        An existing file is replaced only with ``--force``; a folder at ``path`` is always
        refused (the message names a file inside it).  ``ours`` (default
        :func:`is_project_file`) only words the message.
        """
        path = Path(path)
        self._check_file(path, what, ours or is_project_file)
        final = Path(os.path.abspath(path))
        self._make_parent(final, what)
        sweep_stale_partials(final)
        tmp = partial_path(final)
        self._probe(tmp, what, path, folder=False)
        self._items.append(_Item("file", final, tmp, existed=_occupied(final)))
        return tmp

    def folder(self, path: str | os.PathLike[str], what: str = "--out",
               ours: Callable[[Path], bool] | None = None, replace: bool = False) -> Path:
        """Declare an output folder; returns a temporary sibling folder to fill.

        At commit its entries are moved into ``path`` (created if missing), replacing entries of
        the same name; with ``replace=True`` the whole folder is replaced.  A non-empty folder
        or a file at ``path`` needs ``--force``; ``ours`` (default :func:`is_project_folder`)
        only words the message.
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
            if any(path.iterdir()) and not self.force:
                if (ours or is_project_folder)(path):
                    raise UvbrdfError(f"{_what(what, path)}: already holds a uvbrdf output; "
                                      "choose another folder, or pass --force to replace it")
                raise UvbrdfError(f"{_what(what, path)}: folder is not empty and holds no uvbrdf "
                                  "output; choose an empty or new folder, or pass --force to "
                                  "write into it")
        final = Path(os.path.abspath(path))       # "." and "a/.." have no name of their own
        self._make_parent(final, what)
        sweep_stale_partials(final)
        tmp = partial_path(final)
        self._probe(tmp, what, path, folder=True)
        self._items.append(_Item("folder", final, tmp, replace=replace, clear=clear,
                                 existed=_occupied(final)))
        return tmp

    def files_in(self, folder: str | os.PathLike[str], names: Iterable[str] = (),
                 what: str = "--out", ours: Callable[[Path], bool] | None = None) -> Path:
        """Declare files written into a shared folder (e.g. ``results/``); returns a temporary
        folder whose files are moved into ``folder`` at commit (other files there stay).

        ``names`` lists the files known up front; an existing one needs ``--force``.
        """
        folder = Path(folder)
        if folder.exists() and not folder.is_dir():
            raise UvbrdfError(f"{_what(what, folder)}: is a file, not a folder; choose a folder")
        names = tuple(names)
        for n in names:
            self._check_file(folder / n, what, ours or is_project_file)
        self._make_dirs(folder, what)
        tmp = Path(os.path.abspath(folder)) / f".uvbrdf.partial-{_owner_tag()}"
        sweep_stale_partials(tmp.parent / ".uvbrdf")
        self._probe(tmp, what, folder, folder=True)
        self._items.append(_Item("files_in", folder, tmp, names=names,
                                 existed=any(_occupied(folder / n) for n in names)))
        return tmp

    # -- end -------------------------------------------------------------------------------
    def commit(self) -> list[Path]:
        """Move every temporary sibling into place; returns the final paths.

        Without ``force``, an output that appeared since it was declared (another command
        writing the same ``--out``) is not replaced: everything is rolled back and a
        :class:`UvbrdfError` says so.
        """
        if self._done:
            return []
        out = []
        it = None
        try:
            if not self.force:
                for it in self._items:
                    if it.kind == "files_in":
                        for f in sorted(it.tmp.iterdir()):
                            dest = it.final / f.name
                            if not _occupied(dest):
                                continue
                            if f.name in it.names:
                                raise _lost_race("--out", dest)
                            raise UvbrdfError(f"--out {dest}: exists; choose another --out "
                                              "folder, or pass --force to replace it")
                    elif not it.existed and _occupied(it.final):
                        raise _lost_race("--out", it.final)
            for it in self._items:
                if it.kind == "file":
                    if not it.existed and not self.force:
                        _link_new(it.tmp, it.final)          # atomic: fails if it appeared
                    else:
                        os.replace(it.tmp, it.final)
                    out.append(it.final)
                elif it.kind == "folder":
                    if it.clear:
                        it.final.unlink()
                    if it.replace or not it.final.exists():
                        _replace_folder(it.tmp, it.final)   # rename: fails if it appeared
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
        except UvbrdfError:
            self.rollback()
            raise
        except OSError as e:
            self.rollback()
            final = it.final if it is not None else ""
            if e.errno in (errno.EEXIST, errno.ENOTEMPTY) and it is not None:
                raise _lost_race("--out", it.final) from None
            raise UvbrdfError(f"{final}: cannot move the output into place "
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
                for f in it.tmp.parent.glob(glob_escape(it.tmp.name) + "*"):
                    f.unlink(missing_ok=True)
        for d in reversed(self._made):
            try:
                d.rmdir()
            except OSError:
                pass

    # -- helpers ---------------------------------------------------------------------------
    def _check_file(self, path: Path, what: str, ours: Callable[[Path], bool]) -> None:
        if path.is_dir():
            hint = path / (path.name if path.suffix else "out")
            raise UvbrdfError(f"{_what(what, path)}: is a folder, where a file is expected; give "
                              f"a file name, e.g. {what + ' ' if what else ''}{hint}")
        if (path.exists() or path.is_symlink()) and not self.force:
            if ours(path):
                raise UvbrdfError(f"{_what(what, path)}: exists (a uvbrdf output); choose another "
                                  "name, or pass --force to replace it")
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


def glob_escape(name: str) -> str:
    """``name`` with the glob metacharacters escaped (for :meth:`Path.glob`)."""
    return re.sub(r"([*?\[])", r"[\1]", name)


def _link_new(tmp: Path, final: Path) -> None:
    """Move file ``tmp`` to ``final`` only if ``final`` does not exist (atomically, by a hard
    link where the file system has them)."""
    try:
        os.link(tmp, final)
    except FileExistsError:
        raise
    except OSError:                       # no hard links here (some network/FAT file systems)
        if final.exists():
            raise FileExistsError(errno.EEXIST, "exists", str(final)) from None
        os.replace(tmp, final)
        return
    tmp.unlink()


def _replace_folder(tmp: Path, final: Path) -> None:
    if final.exists():
        old = partial_path(final, "old")
        os.replace(final, old)
        os.replace(tmp, final)
        shutil.rmtree(old, ignore_errors=True)
    else:
        os.rename(tmp, final)     # fails (ENOTEMPTY/EEXIST) if another command put one there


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
