"""Datasets: manifests (``data_manifest/*.json``), the cache, and hash-checked fetch.

Every external dataset the project can use is described by one JSON manifest in the project's
``data_manifest/`` folder (copied into wheels; see :func:`manifest_dir`): its files with download
URLs, sizes and sha256 hashes where published, its licence and how to cite it
(:func:`read_manifest`, :func:`validate_manifest`).

Where things live (the project's only on-disk state):

* **cache** — :func:`cache_dir`: ``$UVBRDF_CACHE_DIR`` if set, else ``pooch.os_cache("uvbrdf")``
  (e.g. ``~/.cache/uvbrdf`` on Linux). Downloads go to ``<cache>/data/<dataset>/`` and tabulated
  libraries to ``<cache>/libraries/`` (:mod:`uvbrdf.library.core`). Deleting it is always safe.
* **data** — :func:`data_dir`: ``$UVBRDF_DATA_DIR``, an optional folder of files fetched by hand
  (looked up before the cache; files there are never modified).

:func:`fetch` downloads with :func:`pooch.retrieve` to a temporary name in the destination,
checks the sha256 (and the size) and only then renames the file into place, so a failed or
corrupt download never leaves a file under the final name. A file already present with the
right hash is used without any network access. ``file://`` URLs (local mirrors) are copied.
"""

from __future__ import annotations

import hashlib
import json
import os
import shutil
from collections.abc import Iterable
from pathlib import Path
from typing import Any
from urllib.parse import unquote, urlparse

from uvbrdf.common.progress import progress_bar
from uvbrdf.errors import UvbrdfError

__all__ = [
    "MANIFEST_SCHEMA",
    "cache_dir",
    "data_dir",
    "manifest_dir",
    "list_manifests",
    "read_manifest",
    "validate_manifest",
    "dataset_cache_dir",
    "sha256_file",
    "find_local_file",
    "fetch",
]

#: Schema identifier every manifest carries in its ``"schema"`` field.
MANIFEST_SCHEMA = "uvbrdf-data-manifest/1"

_REQUIRED = ("schema", "name", "title", "description", "licence", "citation", "homepage", "files")
_FILE_REQUIRED = ("name", "size", "sha256", "urls")


def cache_dir() -> Path:
    """The one on-disk cache of the project: ``$UVBRDF_CACHE_DIR``, else ``pooch.os_cache``.

    The folder is not created here.

    Examples
    --------
    >>> import os
    >>> old = os.environ.get("UVBRDF_CACHE_DIR")
    >>> os.environ["UVBRDF_CACHE_DIR"] = "/tmp/uvbrdf-doc-cache"
    >>> str(cache_dir())
    '/tmp/uvbrdf-doc-cache'
    >>> _ = os.environ.pop("UVBRDF_CACHE_DIR") if old is None else os.environ.update(
    ...     UVBRDF_CACHE_DIR=old)
    """
    env = os.environ.get("UVBRDF_CACHE_DIR")
    if env:
        return Path(env).expanduser()
    import pooch

    return Path(pooch.os_cache("uvbrdf"))


def data_dir() -> Path | None:
    """The optional folder of hand-fetched data files, ``$UVBRDF_DATA_DIR`` (None if unset).

    Examples
    --------
    >>> import os
    >>> data_dir() == (Path(os.environ["UVBRDF_DATA_DIR"]) if "UVBRDF_DATA_DIR" in os.environ
    ...                else None)
    True
    """
    env = os.environ.get("UVBRDF_DATA_DIR")
    return Path(env).expanduser() if env else None


#: A checkout (or editable install) of the project: the folder holding ``uvbrdf/``.
_CHECKOUT_ROOT: Path = Path(__file__).resolve().parents[2]
#: The imported ``uvbrdf`` package folder (``site-packages/uvbrdf`` for an installed wheel).
_PACKAGE_ROOT: Path = Path(__file__).resolve().parents[1]
_MANIFEST_FOLDER = "data_manifest"


def _manifest_places() -> list[tuple[str, Path]]:
    """The candidate manifest folders after ``$UVBRDF_MANIFEST_DIR``, in lookup order."""
    return [
        ("the source checkout", _CHECKOUT_ROOT / _MANIFEST_FOLDER),
        ("the installed package", _PACKAGE_ROOT / _MANIFEST_FOLDER),
    ]


def manifest_dir() -> Path:
    """Folder of the dataset manifests (``*.json``), for checkouts and installed wheels alike.

    The manifests are kept once, in the project's ``data_manifest/`` folder; the wheel build
    ships a copy of them as package data at ``uvbrdf/data_manifest/`` (``pyproject.toml``
    maps that resource-only package onto the root folder, so nothing is duplicated in git).
    The first of these that exists is used:

    1. ``$UVBRDF_MANIFEST_DIR`` when set (an explicit choice: it must be an existing folder);
    2. ``<checkout>/data_manifest`` next to the ``uvbrdf/`` source folder, when that folder
       sits in a project checkout (a ``pyproject.toml`` beside it): a plain or editable
       install (``pip install -e .``, as ``make`` does) reads the manifests in place, so edits
       to them take effect at once;
    3. ``<package>/data_manifest`` inside the imported ``uvbrdf`` package, i.e.
       ``importlib.resources.files("uvbrdf") / "data_manifest"`` for a regular (non-zipped)
       install from a wheel or ``pip install .``.

    Returns
    -------
    Path

    Raises
    ------
    UvbrdfError
        When ``$UVBRDF_MANIFEST_DIR`` is set but not a folder, or when none of the places
        exists (the message lists every place looked and what to do).

    Examples
    --------
    >>> (manifest_dir() / "merl-nbrdf.json").is_file()
    True
    """
    env = os.environ.get("UVBRDF_MANIFEST_DIR")
    if env:
        d = Path(env).expanduser()
        if not d.is_dir():
            raise UvbrdfError(
                f"UVBRDF_MANIFEST_DIR={env!r} is not a folder; set it to a folder of dataset "
                "manifests (*.json, e.g. a checkout's data_manifest/) or unset it to use the "
                "manifests shipped with uvbrdf")
        return d
    places = _manifest_places()
    checkout, installed = places[0][1], places[1][1]
    if checkout.is_dir() and (checkout.parent / "pyproject.toml").is_file():
        return checkout
    if installed.is_dir():
        return installed
    looked = "; ".join(f"{what}: {p}" for what, p in places)
    raise UvbrdfError(
        f"no dataset manifest folder found (looked at $UVBRDF_MANIFEST_DIR: unset; {looked}); "
        "reinstall uvbrdf from a wheel or checkout (wheels ship uvbrdf/data_manifest/*.json), "
        "or set UVBRDF_MANIFEST_DIR to a folder of manifests such as a checkout's "
        "data_manifest/")


def list_manifests() -> list[str]:
    """Names of the datasets that have a manifest, sorted.

    Examples
    --------
    >>> {"merl-100", "merl-nbrdf"} <= set(list_manifests())
    True
    """
    d = manifest_dir()
    return sorted(p.stem for p in d.glob("*.json")) if d.is_dir() else []


def validate_manifest(manifest: dict[str, Any], where: str = "manifest") -> dict[str, Any]:
    """Check a manifest's structure (schema ``uvbrdf-data-manifest/1``); return it unchanged.

    Required top-level fields: ``schema, name, title, description, licence`` (an object with
    ``spdx``), ``citation`` (an object with ``text``), ``homepage``, ``files`` (a non-empty
    list). Every file has ``name`` (a plain file name), ``size`` (bytes, int > 0 or null),
    ``sha256`` (64 hex digits or null) and ``urls`` (list of strings, may be empty).

    Raises
    ------
    UvbrdfError
        Listing every problem found, prefixed by ``where``.

    Examples
    --------
    >>> try:
    ...     validate_manifest({"schema": MANIFEST_SCHEMA, "files": []})
    ... except UvbrdfError as e:
    ...     print(str(e)[:58])
    manifest: missing fields name, title, description, licence
    """
    problems: list[str] = []
    missing = [k for k in _REQUIRED if k not in manifest]
    if missing:
        problems.append("missing fields " + ", ".join(missing))
    if manifest.get("schema", MANIFEST_SCHEMA) != MANIFEST_SCHEMA:
        problems.append(f"schema is {manifest.get('schema')!r}, expected {MANIFEST_SCHEMA!r}")
    lic = manifest.get("licence", {"spdx": "?"})
    if not isinstance(lic, dict) or not isinstance(lic.get("spdx"), str):
        problems.append("licence must be an object with a string 'spdx'")
    cit = manifest.get("citation", {"text": "?"})
    if not isinstance(cit, dict) or not isinstance(cit.get("text"), str):
        problems.append("citation must be an object with a string 'text'")
    files = manifest.get("files", [])
    if not isinstance(files, list) or (not files and "files" in manifest):
        problems.append("files must be a non-empty list")
        files = []
    names = set()
    for i, f in enumerate(files):
        if not isinstance(f, dict):
            problems.append(f"files[{i}] is not an object")
            continue
        fm = [k for k in _FILE_REQUIRED if k not in f]
        if fm:
            problems.append(f"files[{i}] misses " + ", ".join(fm))
            continue
        n = f["name"]
        if not isinstance(n, str) or not n or "/" in n or "\\" in n or n.startswith("."):
            problems.append(f"files[{i}].name {n!r} is not a plain file name")
        elif n in names:
            problems.append(f"files[{i}].name {n!r} is repeated")
        names.add(n)
        s = f["size"]
        if s is not None and (not isinstance(s, int) or isinstance(s, bool) or s <= 0):
            problems.append(f"files[{i}].size must be a positive int or null, got {s!r}")
        h = f["sha256"]
        if h is not None and (not isinstance(h, str) or len(h) != 64
                              or any(c not in "0123456789abcdef" for c in h)):
            problems.append(f"files[{i}].sha256 must be 64 lower-case hex digits or null")
        u = f["urls"]
        if not isinstance(u, list) or not all(isinstance(x, str) for x in u):
            problems.append(f"files[{i}].urls must be a list of strings")
    if problems:
        raise UvbrdfError(f"{where}: " + "; ".join(problems))
    return manifest


def read_manifest(name: str) -> dict[str, Any]:
    """Read and validate ``data_manifest/<name>.json``.

    Examples
    --------
    >>> m = read_manifest("merl-nbrdf")
    >>> m["files"][0]["name"], m["files"][0]["size"]
    ('merl_nbrdf.zip', 461136)
    """
    p = manifest_dir() / f"{name}.json"
    if not p.is_file():
        raise UvbrdfError(
            f"no manifest for dataset {name!r} ({p} not found); known datasets: "
            f"{', '.join(list_manifests()) or 'none'}"
        )
    try:
        m = json.loads(p.read_text(encoding="utf-8"))
    except (OSError, json.JSONDecodeError) as e:
        raise UvbrdfError(f"{p}: not valid JSON ({e}); fix or restore the manifest") from None
    validate_manifest(m, where=str(p))
    if m["name"] != name:
        raise UvbrdfError(f"{p}: its 'name' is {m['name']!r}, expected {name!r}")
    return m


def dataset_cache_dir(name: str) -> Path:
    """Where :func:`fetch` puts dataset ``name`` by default: ``<cache_dir()>/data/<name>``.

    Examples
    --------
    >>> dataset_cache_dir("merl-nbrdf").parts[-2:]
    ('data', 'merl-nbrdf')
    """
    return cache_dir() / "data" / name


def sha256_file(path: str | os.PathLike[str], chunk: int = 1 << 20) -> str:
    """sha256 hex digest of a file, read in chunks.

    Examples
    --------
    >>> import tempfile
    >>> p = tempfile.mktemp()
    >>> _ = open(p, "wb").write(b"abc")
    >>> sha256_file(p)[:16]
    'ba7816bf8f01cfea'
    """
    h = hashlib.sha256()
    with open(path, "rb") as f:
        while True:
            b = f.read(chunk)
            if not b:
                break
            h.update(b)
    return h.hexdigest()


def _matches(path: Path, entry: dict[str, Any]) -> bool:
    if not path.is_file():
        return False
    if entry.get("size") is not None and path.stat().st_size != entry["size"]:
        return False
    if entry.get("sha256") is not None and sha256_file(path) != entry["sha256"]:
        return False
    return True


def find_local_file(
    name: str, filename: str, search: Iterable[str | os.PathLike[str] | None] = ()
) -> Path | None:
    """Find a valid local copy of one manifest file, without network access.

    Looks in each folder of ``search`` (and its manifest-listed ``search_subdirs``), then in
    :func:`data_dir` (and its subfolders), then in :func:`dataset_cache_dir`. A copy counts only
    if its size and sha256 (where the manifest gives them) match.

    Returns
    -------
    Path or None

    Examples
    --------
    >>> import tempfile
    >>> d = Path(tempfile.mkdtemp())
    >>> _ = (d / "merl_nbrdf.zip").write_bytes(b"not the real file")      # wrong size and hash
    >>> find_local_file("merl-nbrdf", "merl_nbrdf.zip", [d]) != d / "merl_nbrdf.zip"
    True
    """
    m = read_manifest(name)
    entry = _entry(m, filename)
    subdirs = [""] + list(m.get("search_subdirs", []))
    roots: list[Path] = [Path(s) for s in search if s is not None]
    dd = data_dir()
    if dd is not None:
        roots.append(dd)
    for root in roots:
        if root.is_file() and root.name == filename:
            if _matches(root, entry):
                return root
            continue
        for sub in subdirs:
            p = root / sub / filename
            if _matches(p, entry):
                return p
    p = dataset_cache_dir(name) / filename
    return p if _matches(p, entry) else None


def _entry(m: dict[str, Any], filename: str) -> dict[str, Any]:
    for f in m["files"]:
        if f["name"] == filename:
            return f
    raise UvbrdfError(f"dataset {m['name']!r} has no file {filename!r} in its manifest")


def _file_downloader(url: str, output_file: Any, pooch_obj: Any) -> None:  # noqa: ARG001
    """A pooch downloader for ``file://`` URLs (local mirrors): copies the file."""
    src = Path(unquote(urlparse(url).path))
    if not src.is_file():
        raise FileNotFoundError(f"{src} (from {url}) does not exist")
    if hasattr(output_file, "write"):
        with open(src, "rb") as f:
            shutil.copyfileobj(f, output_file)
    else:
        shutil.copyfile(src, output_file)


def _where_message(name: str, dest: Path, entries: list[dict[str, Any]]) -> str:
    lines = []
    for e in entries[:3]:
        facts = []
        if e.get("size") is not None:
            facts.append(f"{e['size']} bytes")
        if e.get("sha256") is not None:
            facts.append(f"sha256 {e['sha256']}")
        lines.append(f"{dest / e['name']}" + (f" ({', '.join(facts)})" if facts else ""))
    more = f" and {len(entries) - 3} more files listed in data_manifest/{name}.json" \
        if len(entries) > 3 else ""
    return ("download by hand and put " + "; ".join(lines) + more
            + " (or put the files in a folder and set UVBRDF_DATA_DIR to it)")


def _download_one(
    name: str, entry: dict[str, Any], dest: Path, progress: bool, homepage: str
) -> Path:
    import pooch

    target = dest / entry["name"]
    urls = list(entry["urls"])
    if not urls:
        raise UvbrdfError(
            f"{name}: {entry['name']} has no download URL (see {homepage}); "
            + _where_message(name, dest, [entry]))
    errors = []
    for url in urls:
        part = dest / f".{entry['name']}.part-{os.getpid()}"
        try:
            downloader = _file_downloader if url.startswith("file://") else None
            known = f"sha256:{entry['sha256']}" if entry.get("sha256") else None
            import logging

            logger = pooch.get_logger()
            level = logger.level
            logger.setLevel(logging.WARNING)       # pooch logs the hash when known_hash is None
            try:
                got = Path(pooch.retrieve(url, known_hash=known, fname=part.name, path=dest,
                                          downloader=downloader, progressbar=progress))
            finally:
                logger.setLevel(level)
            size = got.stat().st_size
            if entry.get("size") is not None and size != entry["size"]:
                got.unlink(missing_ok=True)
                errors.append(f"{url}: got {size} bytes, expected {entry['size']}")
                continue
            os.replace(got, target)
            return target
        except ValueError as e:       # pooch: hash mismatch (file already deleted by pooch)
            part.unlink(missing_ok=True)
            msg = str(e)
            if "hash" in msg.lower():
                raise UvbrdfError(
                    f"{name}: downloaded {entry['name']} from {url} but its sha256 does not match "
                    f"the manifest ({entry['sha256']}); the file was deleted. The source may have "
                    "changed or the download was corrupted: retry, or "
                    + _where_message(name, dest, [entry])) from None
            errors.append(f"{url}: {msg}")
        except Exception as e:        # network errors (requests), OSError, ...
            part.unlink(missing_ok=True)
            errors.append(f"{url}: {type(e).__name__}: {e}")
    raise UvbrdfError(
        f"{name}: could not download {entry['name']} ({'; '.join(errors)}). If this machine is "
        "offline, " + _where_message(name, dest, [entry]))


def fetch(name: str, dest: str | os.PathLike[str] | None = None, progress: bool = True
          ) -> list[Path]:
    """Make every file of dataset ``name`` available locally, downloading what is missing.

    For each file of ``data_manifest/<name>.json``: a copy already in ``dest`` (default
    :func:`dataset_cache_dir`), in :func:`data_dir` or in the cache that matches the manifest's
    size and sha256 is used as it is (no network). Otherwise it is downloaded with
    :func:`pooch.retrieve` (sha256 verified when the manifest has one) to a temporary name in
    ``dest``, its size checked, and renamed into place. Files with no published hash (MERL-100)
    are checked by size only.

    Parameters
    ----------
    name : str
        Dataset name, e.g. ``"merl-nbrdf"`` or ``"merl-100"``.
    dest : path-like, optional
        Destination folder (created if needed).
    progress : bool
        Show download progress bars (pooch's for one file, one over the files for several).

    Returns
    -------
    list of Path
        The local path of every file, in manifest order.

    Raises
    ------
    UvbrdfError
        On a hash mismatch (the bad download is deleted) or when a file cannot be downloaded
        (e.g. offline): the message says where to put the file by hand, with its expected size
        and sha256.

    Examples
    --------
    >>> import tempfile
    >>> try:
    ...     fetch("no-such-dataset")
    ... except UvbrdfError as e:
    ...     print(str(e)[:40])
    no manifest for dataset 'no-such-dataset
    """
    m = read_manifest(name)
    d = Path(dest).expanduser() if dest is not None else dataset_cache_dir(name)
    out: list[Path] = []
    todo = []
    for entry in m["files"]:
        target = d / entry["name"]
        if _matches(target, entry):
            out.append(target)
            continue
        local = find_local_file(name, entry["name"], [d])
        if local is not None and dest is None:
            out.append(local)
            continue
        if local is not None:
            d.mkdir(parents=True, exist_ok=True)
            part = d / f".{entry['name']}.part-{os.getpid()}"
            shutil.copyfile(local, part)
            os.replace(part, target)
            out.append(target)
            continue
        todo.append(entry)
        out.append(target)
    if todo:
        try:
            d.mkdir(parents=True, exist_ok=True)
        except OSError as e:
            raise UvbrdfError(f"cannot create the destination folder {d}: {e}") from None
        bar = progress_bar(total=len(todo), desc=f"fetch {name}", show=progress and len(todo) > 1,
                           unit="file")
        for entry in todo:
            _download_one(name, entry, d, progress and len(todo) == 1, m["homepage"])
            if bar is not None:
                bar.update(1)
        if bar is not None:
            bar.close()
    return out
