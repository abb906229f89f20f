"""One-file ``.npz`` containers: atomic, byte-reproducible writes and checked reads.

Every result object of the package (aligned stacks, scenes, ground truth, reconstructions) is one
compressed ``.npz`` tagged with a ``format`` string.  Writes go to a temporary name that is renamed
into place, so an interrupted run never leaves a half-written file, and carry no time stamp, so
the same arrays give the same bytes.  Reads check that the file is a zip archive (never loading
pickles), its tag and the arrays it must hold, and turn any zip/IO/key/JSON error into a
:class:`~uvbrdf.errors.UvbrdfError` that names the file and the fix.
"""

from __future__ import annotations

import json
import os
import zipfile
from collections.abc import Iterable, Mapping
from pathlib import Path
from typing import Any

import numpy as np

from uvbrdf.errors import UvbrdfError

__all__ = ["save_npz", "load_npz", "json_field"]

#: the zip entries' fixed time stamp (the earliest a zip can hold): no run-dependent bytes
_EPOCH = (1980, 1, 1, 0, 0, 0)


def save_npz(path: str | Path, arrays: Mapping[str, Any], fmt: str | None = None) -> Path:
    """Write ``arrays`` (plus ``format=fmt`` if given) to ``path`` (.npz added), atomically.

    The file is what :func:`numpy.savez_compressed` writes, except that every entry has the same
    fixed time stamp: equal arrays give byte-identical files.

    Examples
    --------
    >>> import tempfile
    >>> d = Path(tempfile.mkdtemp())
    >>> p = save_npz(d / "x", {"a": np.arange(3)}, fmt="demo/1")
    >>> p.name, load_npz(p, "demo/1", "demo")["a"].tolist()
    ('x.npz', [0, 1, 2])
    >>> p.read_bytes() == save_npz(d / "y", {"a": np.arange(3)}, fmt="demo/1").read_bytes()
    True
    """
    path = Path(path)
    if path.suffix != ".npz":
        path = path.with_suffix(".npz")
    path.parent.mkdir(parents=True, exist_ok=True)
    # one temporary name per process: two processes filling the same cache entry at once
    # (parallel test workers, dask workers) each write their own file and the last move wins
    tmp = path.with_name(f"{path.name}.partial-{os.getpid()}.npz")
    data = dict(arrays)
    if fmt is not None:
        data["format"] = np.array(fmt)
    try:
        with zipfile.ZipFile(tmp, "w", compression=zipfile.ZIP_DEFLATED, allowZip64=True) as zf:
            for key, val in data.items():
                info = zipfile.ZipInfo(f"{key}.npy", date_time=_EPOCH)
                info.compress_type = zipfile.ZIP_DEFLATED
                info.external_attr = 0o644 << 16
                with zf.open(info, "w", force_zip64=True) as fh:
                    np.lib.format.write_array(fh, np.asanyarray(val), allow_pickle=False)
        tmp.replace(path)
    finally:
        tmp.unlink(missing_ok=True)
    return path


def load_npz(path: str | Path, fmt: str, what: str, hint: str = "re-create it",
             required: Iterable[str] = ()) -> dict[str, Any]:
    """Read every array of a file written by :func:`save_npz`, checking its ``format`` tag.

    Parameters
    ----------
    path : the file.
    fmt : the expected ``format`` tag.
    what : what the file is, for messages (e.g. ``"aligned stack"``).
    hint : what to do when it is missing or unreadable (e.g. ``"run `uvbrdf align` first"``).
    required : arrays the file must hold; a missing one is named in the error.

    Examples
    --------
    >>> try:
    ...     load_npz("missing.npz", "demo/1", "demo", "make one")
    ... except UvbrdfError as e:
    ...     print(e)
    missing.npz: no such demo file; make one
    >>> import tempfile
    >>> p = Path(tempfile.mkdtemp()) / "notes.npz"
    >>> _ = p.write_text("not numbers")
    >>> try:
    ...     load_npz(p, "demo/1", "demo", "make one")
    ... except UvbrdfError as e:
    ...     print(str(e).split(": ", 1)[1])
    cannot read demo (not an .npz archive: a text or other file named .npz?); make one
    """
    path = Path(path)
    if path.is_dir():
        raise UvbrdfError(f"{path}: is a folder, not a {what} file; {hint}")
    if not path.is_file():
        raise UvbrdfError(f"{path}: no such {what} file; {hint}")
    if not zipfile.is_zipfile(path):
        raise UvbrdfError(f"{path}: cannot read {what} (not an .npz archive: a text or other "
                          f"file named .npz?); {hint}")
    try:
        with np.load(path, allow_pickle=False) as z:
            found = str(z["format"]) if "format" in z.files else ""
            if found != fmt:
                raise UvbrdfError(f"{path}: not a {what} (format {found!r}, expected {fmt!r}); "
                                  f"{hint}")
            data = {k: z[k] for k in z.files}
            missing = [k for k in required if k not in data]
            if missing:
                raise UvbrdfError(f"{path}: {what} lacks field{'s' if len(missing) > 1 else ''} "
                                  f"{', '.join(repr(k) for k in missing)} (damaged or written "
                                  f"by something else); {hint}")
            return data
    except UvbrdfError:
        raise
    except ValueError as e:   # object arrays: never load pickles, never suggest allow_pickle
        if "pickle" in str(e):
            raise UvbrdfError(f"{path}: holds Python objects (pickled arrays), which uvbrdf "
                              f"never loads; {hint}") from None
        raise UvbrdfError(f"{path}: cannot read {what} ({e}); {hint}") from None
    except Exception as e:  # zip, IO and key errors
        raise UvbrdfError(f"{path}: cannot read {what} ({type(e).__name__}: {e}); "
                          f"{hint}") from None


def json_field(data: Mapping[str, Any], key: str, path: str | Path, hint: str) -> Any:
    """Decode the JSON text stored as array ``key`` of a loaded container (e.g. ``meta``).

    Examples
    --------
    >>> json_field({"meta": np.array('{"a": 1}')}, "meta", "x.npz", "re-create it")
    {'a': 1}
    >>> try:
    ...     json_field({"meta": np.array("{oops")}, "meta", "x.npz", "re-create it")
    ... except UvbrdfError as e:
    ...     print(str(e)[:48])
    x.npz: 'meta' is not valid JSON (Expecting prope
    """
    arr = np.asarray(data[key])
    if arr.dtype.kind not in "US" or arr.ndim != 0:
        raise UvbrdfError(f"{path}: '{key}' must be one JSON string, got a {arr.dtype} array of "
                          f"shape {arr.shape}; {hint}")
    try:
        return json.loads(str(arr))
    except json.JSONDecodeError as e:
        raise UvbrdfError(f"{path}: '{key}' is not valid JSON ({e}); {hint}") from None
