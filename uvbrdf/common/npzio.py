"""One-file ``.npz`` containers: atomic writes and format-checked reads.

Every result object of the package (aligned stacks, scenes, ground truth, reconstructions) is one
compressed ``.npz`` tagged with a ``format`` string.  Writes go to a temporary name that is renamed
into place, so an interrupted run never leaves a half-written file; reads check the tag and turn
any zip/IO/key error into a :class:`~uvbrdf.errors.UvbrdfError` that names the file and the fix.
"""

from __future__ import annotations

from collections.abc import Mapping
from pathlib import Path
from typing import Any

import numpy as np

from uvbrdf.errors import UvbrdfError

__all__ = ["save_npz", "load_npz"]


def save_npz(path: str | Path, arrays: Mapping[str, Any], fmt: str | None = None) -> Path:
    """Write ``arrays`` (plus ``format=fmt`` if given) to ``path`` (.npz added), atomically.

    Examples
    --------
    >>> import tempfile
    >>> p = save_npz(Path(tempfile.mkdtemp()) / "x", {"a": np.arange(3)}, fmt="demo/1")
    >>> p.name, load_npz(p, "demo/1", "demo")["a"].tolist()
    ('x.npz', [0, 1, 2])
    """
    path = Path(path)
    if path.suffix != ".npz":
        path = path.with_suffix(".npz")
    path.parent.mkdir(parents=True, exist_ok=True)
    tmp = path.with_name(path.name + ".partial.npz")
    data = dict(arrays)
    if fmt is not None:
        data["format"] = np.array(fmt)
    try:
        np.savez_compressed(tmp, **data)
        tmp.replace(path)
    finally:
        tmp.unlink(missing_ok=True)
    return path


def load_npz(path: str | Path, fmt: str, what: str, hint: str = "re-create it") -> dict[str, Any]:
    """Read every array of a file written by :func:`save_npz`, checking its ``format`` tag.

    Parameters
    ----------
    path : the file.
    fmt : the expected ``format`` tag.
    what : what the file is, for messages (e.g. ``"aligned stack"``).
    hint : what to do when it is missing or unreadable (e.g. ``"run `uvbrdf align` first"``).

    Examples
    --------
    >>> try:
    ...     load_npz("missing.npz", "demo/1", "demo", "make one")
    ... except UvbrdfError as e:
    ...     print(e)
    missing.npz: no such demo file; make one
    """
    path = Path(path)
    if not path.is_file():
        raise UvbrdfError(f"{path}: no such {what} file; {hint}")
    try:
        with np.load(path, allow_pickle=False) as z:
            found = str(z["format"]) if "format" in z.files else ""
            if found != fmt:
                raise UvbrdfError(f"{path}: not a {what} (format {found!r}, expected {fmt!r})")
            return {k: z[k] for k in z.files}
    except UvbrdfError:
        raise
    except Exception as e:  # zip, IO and key errors
        raise UvbrdfError(f"{path}: cannot read {what} ({e}); {hint}") from e
