r"""An aligned stack on disk in chunks (zarr), written one photo at a time, read one tile at a time.

Hui et al. (ICCV 2017), Sec. 4, process about 100 photos of a sample; a phone's 12 MP photos of
the 100 mm window rectify to 1,000-2,000 pixels a side, so the in-memory
:class:`~uvbrdf.capture.stack.AlignedStack` of such a capture (100 x 2048^2 x 3 float32 = 5 GB)
outgrows a machine before any work array.  The chunked stack holds the same fields in a zarr
v3 store (https://zarr.dev; one directory, readable by every worker of a cluster on a shared
file system):

====================  ====================  ==================================================
array                 shape, dtype          chunks
====================  ====================  ==================================================
``intensities``       (Q, H, W, 3) float32  one photo x ``chunk`` x ``chunk`` pixels x RGB
``valid``             (Q, H, W) bool        one photo x ``chunk`` x ``chunk`` pixels
``world_points``      (H, W, 3) float32     ``chunk`` x ``chunk``
``camera_positions``  (Q, 3) float64        whole (also ``light_positions``,
                                            ``light_intensities``, ``light_axes``)
====================  ====================  ==================================================

and in the group's attributes the format tag, ``pixel_size``, ``falloff_exponent``, the stack's
``meta`` and ``complete`` (written last, so a store whose writing was interrupted is refused).
One photo per chunk along Q lets a writer add a photo without touching the chunks of the
others (:class:`ChunkedStackWriter`, used by the streamed alignment,
:func:`align_capture_chunked`): peak memory does not grow with the number of photos.

:class:`ChunkedStack` reads any pixel window as an in-memory ``AlignedStack``
(:meth:`ChunkedStack.window`, the geometry sliced by
:meth:`~uvbrdf.capture.geometry.CaptureGeometry.crop`) or a strided sample of the whole sample
(:meth:`ChunkedStack.sample`).  **The switch** between the two forms is one size:
:func:`as_stack` loads a chunked store into memory when its intensities take at most
:func:`chunked_threshold` bytes (``UVBRDF_CHUNKED_BYTES``, default 1 GiB) and returns the chunked
form above it; ``.npz`` stacks are read as before.
"""

from __future__ import annotations

import json
import os
import shutil
from dataclasses import replace
from pathlib import Path
from typing import TYPE_CHECKING, Any

import numpy as np
from numpy.typing import ArrayLike, NDArray

from uvbrdf.capture.geometry import CaptureGeometry, HoldsCaptureGeometry
from uvbrdf.capture.image_formation import valid_mask
from uvbrdf.capture.stack import AlignedStack
from uvbrdf.common.progress import progress_bar
from uvbrdf.errors import UvbrdfError

if TYPE_CHECKING:
    from uvbrdf.capture.alignment.align import AlignOptions

__all__ = [
    "CHUNKED_FORMAT",
    "align_capture_chunked",
    "ChunkedStack",
    "ChunkedStackWriter",
    "as_stack",
    "chunked_threshold",
    "is_chunked_stack",
    "open_chunked_stack",
    "write_chunked_stack",
]

CHUNKED_FORMAT = "uvbrdf-chunked-stack/1"

#: default pixels per side of a spatial chunk
DEFAULT_CHUNK = 256

#: default of :func:`chunked_threshold` (bytes of intensities)
DEFAULT_CHUNKED_BYTES = 1 << 30

_PER_PHOTO = ("camera_positions", "light_positions", "light_intensities", "light_axes")

_FIX = ("write it with `uvbrdf align CAPTURE --out STACK.zarr` or "
        "uvbrdf.capture.alignment.chunked.write_chunked_stack")


def chunked_threshold() -> int:
    """Bytes of intensities above which :func:`as_stack` keeps a chunked stack on disk.

    ``UVBRDF_CHUNKED_BYTES`` (an integer number of bytes) if set, else 1 GiB.

    Examples
    --------
    >>> chunked_threshold() > 0
    True
    """
    raw = os.environ.get("UVBRDF_CHUNKED_BYTES")
    if raw is None or raw.strip() == "":
        return DEFAULT_CHUNKED_BYTES
    try:
        val = int(float(raw))
    except ValueError:
        raise UvbrdfError(f"UVBRDF_CHUNKED_BYTES={raw!r}: must be a number of bytes, e.g. "
                          "1000000000") from None
    if val < 0:
        raise UvbrdfError(f"UVBRDF_CHUNKED_BYTES={raw!r}: must be >= 0")
    return val


def is_chunked_stack(path: str | os.PathLike[str]) -> bool:
    """Whether ``path`` is a directory holding a zarr group tagged as a chunked stack.

    Examples
    --------
    >>> import tempfile
    >>> is_chunked_stack(tempfile.mkdtemp())
    False
    """
    p = Path(path) / "zarr.json"
    if not p.is_file():
        return False
    try:
        attrs = json.loads(p.read_text(encoding="utf-8")).get("attributes", {})
    except (OSError, ValueError):
        return False
    return isinstance(attrs, dict) and attrs.get("format") == CHUNKED_FORMAT


def _chunks(h: int, w: int, chunk: int) -> tuple[int, int]:
    if int(chunk) < 1:
        raise UvbrdfError(f"chunk must be >= 1 pixel, got {chunk}")
    return min(int(chunk), max(h, 1)), min(int(chunk), max(w, 1))


class ChunkedStackWriter:
    """Write a chunked stack photo by photo (the appender of the streamed alignment).

    Parameters
    ----------
    path : path
        The store directory to create (``.zarr`` by convention).  An existing one is replaced
        only with ``overwrite=True``.
    world_points : (H, W, 3) array
        The sample grid (metres, plane z = 0).
    pixel_size : float
        Metres per pixel.
    falloff_exponent : float
        k of the flash's :math:`\\cos^k` falloff.
    capacity : int
        Most photos that will be appended (the store is trimmed to the appended ones when
        closed).
    chunk : int
        Pixels per side of a spatial chunk (default 256).
    overwrite : bool
        Replace an existing store at ``path``.

    Notes
    -----
    :meth:`append` writes the photo's chunks at once and keeps only its (3,)-vectors of
    geometry in memory, so memory does not grow with the number of photos.  :meth:`close`
    writes the per-photo geometry, ``meta`` and, last, ``complete``.

    Examples
    --------
    >>> import tempfile
    >>> pts = np.zeros((4, 5, 3), np.float32)
    >>> path = Path(tempfile.mkdtemp()) / "s.zarr"
    >>> with ChunkedStackWriter(path, pts, 1e-3, 0.0, capacity=3, chunk=2) as wr:
    ...     for q in range(2):
    ...         _ = wr.append(np.full((4, 5, 3), q, np.float32), np.ones((4, 5), bool),
    ...                       [0, 0, 0.3], [0.01 * q, 0, 0.3], [1.0, 1.0, 1.0])
    ...     cs = wr.close({"photos": ["a", "b"]})
    >>> cs.n_photos, cs.shape, cs.window(slice(0, 2), slice(0, 2)).intensities[1, 0, 0].tolist()
    (2, (4, 5), [1.0, 1.0, 1.0])
    """

    def __init__(self, path: str | os.PathLike[str], world_points: ArrayLike, pixel_size: float,
                 falloff_exponent: float = 0.0, *, capacity: int, chunk: int = DEFAULT_CHUNK,
                 overwrite: bool = False) -> None:
        import zarr

        self.path = Path(path)
        pts = np.asarray(world_points, dtype=np.float32)
        if pts.ndim != 3 or pts.shape[-1] != 3:
            raise UvbrdfError(f"{self.path}: world_points must be (H, W, 3), got {pts.shape}")
        if int(capacity) < 1:
            raise UvbrdfError(f"{self.path}: capacity must be >= 1 photo, got {capacity}")
        if self.path.exists():
            if not overwrite:
                raise UvbrdfError(f"{self.path}: already exists; choose another path or pass "
                                  "overwrite=True (--force)")
            if self.path.is_dir():
                shutil.rmtree(self.path)
            else:
                self.path.unlink()
        h, w = pts.shape[:2]
        self.capacity = int(capacity)
        ch, cw = _chunks(h, w, chunk)
        g = zarr.open_group(str(self.path), mode="w")
        g.attrs.update({"format": CHUNKED_FORMAT, "complete": False})
        self._inten = g.create_array("intensities", shape=(self.capacity, h, w, 3),
                                     chunks=(1, ch, cw, 3), dtype="float32", fill_value=0.0)
        self._valid = g.create_array("valid", shape=(self.capacity, h, w), chunks=(1, ch, cw),
                                     dtype="bool", fill_value=False)
        wp = g.create_array("world_points", shape=pts.shape, chunks=(ch, cw, 3),
                            dtype="float32")
        wp[...] = pts
        self._group = g
        self._geometry = {"pixel_size": float(pixel_size),
                          "falloff_exponent": float(falloff_exponent)}
        self._rows: dict[str, list[list[float]]] = {k: [] for k in _PER_PHOTO}
        self.shape = (h, w)
        self.n_photos = 0
        self._closed = False

    def __enter__(self) -> ChunkedStackWriter:
        return self

    def __exit__(self, *exc: Any) -> None:
        pass    # an unclosed store stays incomplete ("complete" is False): open refuses it

    def append(self, intensities: ArrayLike, valid: ArrayLike, camera_position: ArrayLike,
               light_position: ArrayLike, light_intensity: ArrayLike,
               light_axis: ArrayLike | None = None) -> int:
        """Write one rectified photo (H, W, 3) and its mask (H, W); returns its index."""
        if self._closed:
            raise UvbrdfError(f"{self.path}: the writer is closed")
        if self.n_photos >= self.capacity:
            raise UvbrdfError(f"{self.path}: more photos than the capacity {self.capacity}")
        im = np.asarray(intensities, dtype=np.float32)
        va = np.asarray(valid, dtype=bool)
        if im.shape != (*self.shape, 3) or va.shape != self.shape:
            raise UvbrdfError(f"{self.path}: photo {self.n_photos} is {im.shape} / mask "
                              f"{va.shape}, expected {(*self.shape, 3)} / {self.shape}")
        q = self.n_photos
        self._inten[q] = im
        self._valid[q] = va
        axis = [0.0, 0.0, -1.0] if light_axis is None else light_axis
        li = np.broadcast_to(np.asarray(light_intensity, dtype=np.float64), (3,))
        for key, val in zip(_PER_PHOTO, (camera_position, light_position, li, axis),
                            strict=True):
            self._rows[key].append([float(x) for x in np.asarray(val, np.float64).reshape(3)])
        self.n_photos += 1
        return q

    def close(self, meta: dict[str, Any] | None = None) -> ChunkedStack:
        """Trim to the appended photos, write the geometry, ``meta`` and ``complete``; open."""
        if self.n_photos == 0:
            raise UvbrdfError(f"{self.path}: no photo was appended; the stack would be empty")
        q = self.n_photos
        h, w = self.shape
        if q < self.capacity:
            self._inten.resize((q, h, w, 3))
            self._valid.resize((q, h, w))
        for key, rows in self._rows.items():
            a = self._group.create_array(key, shape=(q, 3), chunks=(q, 3), dtype="float64")
            a[...] = np.asarray(rows, dtype=np.float64)
        self._group.attrs.update({**self._geometry, "meta": json.loads(json.dumps(
            meta or {}, default=_json_default)), "n_photos": q, "shape": [h, w]})
        self._group.attrs.update({"complete": True})
        self._closed = True
        stack = open_chunked_stack(self.path)
        stack.validate_geometry()
        return stack


def _json_default(obj: Any) -> Any:
    if isinstance(obj, np.generic):
        return obj.item()
    if isinstance(obj, np.ndarray):
        return obj.tolist()
    if isinstance(obj, Path):
        return str(obj)
    raise TypeError(f"not JSON serialisable: {type(obj).__name__}")


class ChunkedStack(HoldsCaptureGeometry):
    """A chunked aligned stack on disk (:func:`open_chunked_stack`); reads windows on demand.

    Attributes
    ----------
    path : Path
    n_photos : int
    shape : (H, W)
    chunk : (rows, cols) of a spatial chunk
    capture_geometry : CaptureGeometry
        The whole geometry in memory (world points H x W x 3 float32 and the per-photo
        vectors; small beside the intensities); its fields are attributes too, as for an
        :class:`AlignedStack`.
    meta : dict

    Examples
    --------
    >>> import tempfile
    >>> q, h, w = 2, 6, 5
    >>> yy, xx = np.mgrid[0:h, 0:w] * 1e-3
    >>> pts = np.stack([xx, yy, 0 * xx], -1)
    >>> s = AlignedStack(np.random.default_rng(0).random((q, h, w, 3)), np.ones((q, h, w), bool),
    ...                  pts, [[0, 0, .3], [.05, 0, .3]], [[0, 0, .3], [.05, 0, .3]],
    ...                  np.ones((q, 3)), 1e-3)
    >>> cs = write_chunked_stack(s, Path(tempfile.mkdtemp()) / "s.zarr", chunk=4)
    >>> win = cs.window(slice(2, 6), slice(1, 3))
    >>> win.shape, bool(np.array_equal(win.intensities, s.intensities[:, 2:6, 1:3]))
    ((4, 2), True)
    >>> cs.sample(3).shape
    (3, 3)
    """

    def __init__(self, path: Path, group: Any) -> None:
        self.path = path
        self._group = group
        self._inten = group["intensities"]
        self._valid = group["valid"]
        attrs = group.attrs
        self.meta: dict[str, Any] = dict(attrs.get("meta", {}))
        self.n_photos = int(self._inten.shape[0])
        self.shape = (int(self._inten.shape[1]), int(self._inten.shape[2]))
        self.chunk = (int(self._inten.chunks[1]), int(self._inten.chunks[2]))
        self.capture_geometry = CaptureGeometry(
            world_points=np.asarray(group["world_points"][...]),
            camera_positions=np.asarray(group["camera_positions"][...]),
            light_positions=np.asarray(group["light_positions"][...]),
            light_intensities=np.asarray(group["light_intensities"][...]),
            pixel_size=float(attrs["pixel_size"]),
            light_axes=np.asarray(group["light_axes"][...]),
            falloff_exponent=float(attrs["falloff_exponent"]))

    def __repr__(self) -> str:
        h, w = self.shape
        return f"ChunkedStack({str(self.path)!r}, {self.n_photos} photos, {h} x {w} px)"

    @property
    def nbytes(self) -> int:
        """Bytes of the intensities when loaded (Q x H x W x 3 float32)."""
        h, w = self.shape
        return self.n_photos * h * w * 3 * 4

    def validate_geometry(self) -> None:
        """Raise :class:`UvbrdfError` naming the store when its geometry is inconsistent."""
        try:
            self.capture_geometry.validate(str(self.path), n_photos=self.n_photos,
                                           shape=self.shape)
        except UvbrdfError as e:
            raise UvbrdfError(f"{e}; {_FIX}") from None
        if self._valid.shape != (self.n_photos, *self.shape):
            raise UvbrdfError(f"{self.path}: valid has shape {self._valid.shape}, expected "
                              f"{(self.n_photos, *self.shape)}; {_FIX}")

    def window(self, rows: slice, cols: slice) -> AlignedStack:
        """The in-memory stack of a pixel window (all photos), geometry cropped to it."""
        rows, cols = _check_slice(rows, self.shape[0], "rows"), _check_slice(
            cols, self.shape[1], "cols")
        return AlignedStack(np.asarray(self._inten[:, rows, cols]),
                            np.asarray(self._valid[:, rows, cols]), meta=dict(self.meta),
                            capture_geometry=self.capture_geometry.crop(rows, cols))

    def sample(self, max_side: int) -> AlignedStack:
        """A strided sub-image of at most ``max_side`` pixels a side (all photos).

        Every ``s``-th row and column, ``s = ceil(max(H, W) / max_side)``; its pixel size is
        ``s`` times the stack's (the world points are the sampled pixels' own).
        """
        if int(max_side) < 1:
            raise UvbrdfError(f"sample: max_side must be >= 1, got {max_side}")
        s = max(1, -(-max(self.shape) // int(max_side)))
        sl = slice(None, None, s)
        geo = replace(self.capture_geometry.crop(sl, sl),
                      pixel_size=self.capture_geometry.pixel_size * s)
        return AlignedStack(np.asarray(self._inten[:, sl, sl]),
                            np.asarray(self._valid[:, sl, sl]),
                            meta={**self.meta, "sample_stride": s}, capture_geometry=geo)

    def load(self) -> AlignedStack:
        """The whole stack in memory (an :class:`AlignedStack`)."""
        return self.window(slice(None), slice(None))


def _check_slice(s: Any, n: int, name: str) -> slice:
    if not isinstance(s, slice):
        raise UvbrdfError(f"window: {name} must be a slice, got {type(s).__name__}")
    start, stop, step = s.indices(n)
    if step != 1 or stop <= start:
        raise UvbrdfError(f"window: {name} {s} selects no contiguous pixels of 0..{n - 1}")
    return slice(start, stop)


def open_chunked_stack(path: str | os.PathLike[str]) -> ChunkedStack:
    """Open a chunked stack written by :class:`ChunkedStackWriter` / :func:`write_chunked_stack`.

    Raises :class:`UvbrdfError` naming the path for anything else (not a zarr store, another
    format, an interrupted write, missing arrays).

    Examples
    --------
    >>> import tempfile
    >>> open_chunked_stack(tempfile.mkdtemp())  # doctest: +ELLIPSIS
    Traceback (most recent call last):
    ...
    uvbrdf.errors.UvbrdfError: ...: not a uvbrdf chunked stack (no zarr.json); write it with ...
    """
    import zarr

    p = Path(path)
    if not p.is_dir() or not (p / "zarr.json").is_file():
        raise UvbrdfError(f"{p}: not a uvbrdf chunked stack (no zarr.json); {_FIX}")
    try:
        g = zarr.open_group(str(p), mode="r")
        attrs = dict(g.attrs)
    except Exception as e:  # noqa: BLE001 - any reader failure is a bad store
        raise UvbrdfError(f"{p}: not a readable zarr store ({type(e).__name__}); {_FIX}") from None
    if attrs.get("format") != CHUNKED_FORMAT:
        raise UvbrdfError(f"{p}: not a uvbrdf chunked stack (format {attrs.get('format')!r}, "
                          f"expected {CHUNKED_FORMAT!r}); {_FIX}")
    if not attrs.get("complete"):
        raise UvbrdfError(f"{p}: the stack's writing was interrupted (not marked complete); "
                          "write it again (`uvbrdf align ... --force`)")
    missing = [k for k in ("intensities", "valid", "world_points", *_PER_PHOTO)
               if k not in g]
    missing += [k for k in ("pixel_size", "falloff_exponent") if k not in attrs]
    if missing:
        raise UvbrdfError(f"{p}: chunked stack lacks {', '.join(missing)}; {_FIX}")
    return ChunkedStack(p, g)


def write_chunked_stack(stack: AlignedStack, path: str | os.PathLike[str], *,
                        chunk: int = DEFAULT_CHUNK, overwrite: bool = False) -> ChunkedStack:
    """Write an in-memory :class:`AlignedStack` as a chunked stack (photo by photo).

    Examples
    --------
    >>> # see ChunkedStack; tests/test_chunked.py checks the round trip byte for byte
    """
    g = stack.capture_geometry
    assert g.light_axes is not None  # CaptureGeometry fills it in
    with ChunkedStackWriter(path, g.world_points, g.pixel_size, g.falloff_exponent,
                            capacity=stack.n_photos, chunk=chunk, overwrite=overwrite) as wr:
        for q in range(stack.n_photos):
            wr.append(stack.intensities[q], stack.valid[q], g.camera_positions[q],
                      g.light_positions[q], g.light_intensities[q], g.light_axes[q])
        return wr.close(stack.meta)


def as_stack(path: str | os.PathLike[str], max_bytes: int | None = None
             ) -> AlignedStack | ChunkedStack:
    """Read a stack file: an ``.npz`` into memory; a chunked store into memory when its
    intensities take at most ``max_bytes`` (default :func:`chunked_threshold`), else the
    :class:`ChunkedStack` that reads tiles on demand.

    Examples
    --------
    >>> import tempfile
    >>> pts = np.zeros((2, 2, 3))
    >>> s = AlignedStack(np.ones((1, 2, 2, 3)), np.ones((1, 2, 2), bool), pts, [[0, 0, .3]],
    ...                  [[0, 0, .3]], [1.0], 1e-3)
    >>> p = Path(tempfile.mkdtemp()) / "s.zarr"
    >>> _ = write_chunked_stack(s, p)
    >>> type(as_stack(p)).__name__, type(as_stack(p, max_bytes=0)).__name__
    ('AlignedStack', 'ChunkedStack')
    """
    p = Path(path)
    if p.is_dir():
        cs = open_chunked_stack(p)
        limit = chunked_threshold() if max_bytes is None else int(max_bytes)
        return cs.load() if cs.nbytes <= limit else cs
    return AlignedStack.load(p)


# ------------------------------------------------------------------------------------------------
# streamed alignment: one photo at a time into a chunked stack, in a loop or on a cluster
# ------------------------------------------------------------------------------------------------
def _capture(root: str) -> Any:
    """The capture at ``root``, read once per process (each worker reads it from the files)."""
    from uvbrdf.capture.files.capture_io import read_capture
    from uvbrdf.common.tasks import load_once

    return load_once(root, "capture.json", read_capture)


def _detect_task(i: int, root: str, need: int) -> Any:
    from uvbrdf.capture.alignment.align import detect_photo

    return detect_photo(_capture(root), i, need)


def _rectify_task(item: tuple[int, Any], root: str, camera: Any, world: NDArray[np.float32],
                  options: AlignOptions) -> Any:
    from uvbrdf.capture.alignment.align import rectify_photo_of_capture

    i, det = item
    return rectify_photo_of_capture(_capture(root), i, det, camera, world, options)


def _rectified_task(i: int, root: str, saturation: float, dark_threshold: float) -> Any:
    im = _capture(root).read_photo(i)
    return im, valid_mask(im, saturation, dark_threshold)


def align_capture_chunked(
    capture_dir: str | os.PathLike[str],
    out: str | os.PathLike[str],
    pixel_size_m: float = 0.5e-3,
    options: AlignOptions | None = None,
    *,
    chunk: int = DEFAULT_CHUNK,
    client: Any = None,
    overwrite: bool = False,
    progress: bool = True,
    verbose: bool = True,
    timings: dict[str, float] | None = None,
    **former: Any,
) -> ChunkedStack:
    """:func:`uvbrdf.capture.alignment.align.align_capture` streamed into a chunked stack at
    ``out``.

    The same two passes (board detection, then pose, rectification and light per photo,
    :func:`~uvbrdf.capture.alignment.align.align_photos`; ``options`` and ``former`` as in
    ``align_capture``) with the same results, but each photo is read,
    rectified and written into the store (:class:`ChunkedStackWriter`) one at a time: memory
    holds the detections, the geometry and a few photos, whatever their number.  The per-photo
    work (:func:`~uvbrdf.capture.alignment.align.detect_photo`,
    :func:`~uvbrdf.capture.alignment.align.rectify_photo_of_capture`) runs in a loop here or as
    tasks on ``client`` (a dask.distributed client, :func:`uvbrdf.common.tasks.connect`; the capture
    folder must then be readable by every worker), in the photos' order either way.  A
    rectified capture (kind ``"rectified"``) is streamed the same way
    (:func:`~uvbrdf.capture.alignment.align.align_rectified`).

    ``timings``, when given a dict, receives the wall seconds of the passes: ``detect``
    (reading every photo, its blur metric and board detection), ``rectify`` (reading it again,
    pose, rectification, validity, light, writing its chunks) and ``close`` (the store's
    metadata); a rectified capture has ``read`` instead of the first two.  They are not
    written into the store (its bytes do not depend on the run).

    Examples
    --------
    >>> # tests/test_chunked.py: the streamed stack equals align_capture's, byte for byte
    """
    import time

    from uvbrdf.capture.alignment.align import align_options, align_photos
    from uvbrdf.capture.files.capture_io import read_capture
    from uvbrdf.common.tasks import load_once, run_tasks

    o = align_options(options, former)
    cap = read_capture(capture_dir)
    root = str(cap.root)
    load_once(root, "capture.json", read_capture, value=cap)   # this process's tasks use it

    def bar_of(total: int, desc: str) -> Any:
        return progress_bar(total=total, desc=desc, show=progress, leave=False)

    times = timings if timings is not None else {}
    t0 = time.perf_counter()
    if cap.kind == "rectified":
        res = _stream_rectified(cap, root, out, o, chunk, client, overwrite, bar_of, verbose)
        times["read"] = time.perf_counter() - t0
        return res
    writers: list[ChunkedStackWriter] = []

    def mapped(task: Any, items: Any, total: int, desc: str, args: tuple[Any, ...]) -> Any:
        bar = bar_of(total, desc)
        try:
            yield from run_tasks(task, items, client, args=args, progress=bar)
        finally:
            if bar is not None:
                bar.close()

    def store(world: NDArray[np.float32], n_photos: int) -> Any:
        nonlocal t0
        times["detect"] = time.perf_counter() - t0
        t0 = time.perf_counter()
        writers.append(ChunkedStackWriter(out, world, pixel_size_m, cap.falloff_exponent,
                                          capacity=n_photos, chunk=chunk, overwrite=overwrite))

        def keep(one: dict[str, Any]) -> None:
            writers[0].append(one["intensities"], one["valid"], one["camera_position"],
                              one["light_position"], one["light_intensity"], one["light_axis"])
        return keep

    n = len(cap)
    try:
        meta, _ = align_photos(
            cap, pixel_size_m, o,
            detect=lambda need: mapped(_detect_task, range(n), n, "detecting boards",
                                       (root, need)),
            rectify=lambda order, dets, camera, world: mapped(
                _rectify_task, ((i, dets[i]) for i in order), len(order), "rectifying",
                (root, camera, world, o)),
            store=store, verbose=verbose)
    except UvbrdfError:
        for w in writers:                   # no half-written store
            shutil.rmtree(w.path, ignore_errors=True)
        raise
    times["rectify"] = time.perf_counter() - t0
    t0 = time.perf_counter()
    res = writers[0].close(meta)
    times["close"] = time.perf_counter() - t0
    return res


def _stream_rectified(cap: Any, root: str, out: str | os.PathLike[str], options: AlignOptions,
                      chunk: int, client: Any, overwrite: bool, bar_of: Any,
                      verbose: bool) -> ChunkedStack:
    """:func:`~uvbrdf.capture.alignment.align.align_rectified`, one photo at a time into the
    store."""
    from uvbrdf.capture.alignment.align import rectified_geometry, require_photos
    from uvbrdf.common.tasks import run_tasks

    n = len(cap)
    require_photos(cap.root, n, options.min_photos, {})
    first = cap.read_photo(0)
    h, w = first.shape[:2]
    del first
    meta, geo = rectified_geometry(cap, h, w)
    writer = ChunkedStackWriter(out, geo.world_points, geo.pixel_size, cap.falloff_exponent,
                                capacity=n, chunk=chunk, overwrite=overwrite)
    assert geo.light_axes is not None  # CaptureGeometry fills it in
    bar = bar_of(n, "reading")
    for q, (im, valid) in enumerate(run_tasks(_rectified_task, range(n), client,
                                              args=(root, options.saturation,
                                                    options.dark_threshold),
                                              progress=bar)):
        if im.shape[:2] != (h, w):
            shutil.rmtree(writer.path, ignore_errors=True)
            raise UvbrdfError(f"{cap.photo_path(q)}: size {im.shape[1]}x{im.shape[0]} differs "
                              f"from the first photo's {w}x{h}")
        writer.append(im, valid, geo.camera_positions[q], geo.light_positions[q],
                      geo.light_intensities[q], geo.light_axes[q])
    if bar is not None:
        bar.close()
    if verbose:
        print(f"read {n} rectified photos from {cap.root.name}")
    return writer.close(meta)
