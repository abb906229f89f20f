"""Benchmark of the streamed, chunked stack: peak memory against the number of photos.

Photos of ``--side`` x ``--side`` pixels (random linear RGB, float32) are written into a
chunked stack one at a time (:class:`uvbrdf.capture.alignment.chunked.ChunkedStackWriter`, what the
streamed alignment does) for Q = ``--photos`` (two or more counts), and read back tile by tile
(:meth:`~uvbrdf.capture.alignment.chunked.ChunkedStack.window`, what each task of the tiled
reconstruction does: its memory is one tile of all photos, Q x tile^2, not the image).
The fixed reference, in the same run: the in-memory
:class:`~uvbrdf.capture.stack.AlignedStack` of the same photos (``np.stack``, what
``align_capture`` builds).  Peak memory is the Python heap's (``tracemalloc``; numpy's buffers
included); the ratio streamed / in-memory and the growth from the smallest to the largest Q
are the figures that travel.  Writes ``benchmarks/results/streaming_memory.json``.

Usage::

    .venv/bin/python benchmarks/streaming_memory.py [--side 512] [--photos 8 32]
"""

from __future__ import annotations

import argparse
import os
import shutil
import sys
import tempfile
import time
import tracemalloc
from pathlib import Path

os.environ.setdefault("OPENBLAS_NUM_THREADS", "1")

import numpy as np  # noqa: E402

HERE = Path(__file__).resolve().parent
RESULTS = HERE / "results" / "streaming_memory.json"
sys.path.insert(0, str(HERE.parent))
sys.path.insert(0, str(HERE))


def _photo(rng: np.random.Generator, side: int) -> np.ndarray:
    return rng.random((side, side, 3), dtype=np.float32)


def _peak(fn, *args):  # noqa: ANN001, ANN202
    tracemalloc.start()
    t0 = time.perf_counter()
    try:
        out = fn(*args)
        peak = tracemalloc.get_traced_memory()[1]
    finally:
        tracemalloc.stop()
    return out, peak / 2**20, time.perf_counter() - t0


def _streamed(path: Path, q: int, side: int, tile: int) -> object:
    from uvbrdf.capture.alignment.chunked import ChunkedStackWriter

    rng = np.random.default_rng(0)
    wr = ChunkedStackWriter(path, np.zeros((side, side, 3), np.float32), 1e-4, capacity=q,
                            chunk=tile, overwrite=True)
    for k in range(q):
        im = _photo(rng, side)
        wr.append(im, im[..., 1] > 0.01, [0, 0, 0.3], [0.01 * k, 0, 0.3], [1.0, 1.0, 1.0])
        del im
    return wr.close({})


def _read_tiles(cs, side: int, tile: int) -> int:  # noqa: ANN001
    n = 0
    for r in range(0, side, tile):             # read back tile by tile, as the tasks do
        for c in range(0, side, tile):
            n += int(cs.window(slice(r, r + tile), slice(c, c + tile)).valid.sum())
    return n


def _in_memory(q: int, side: int) -> int:
    rng = np.random.default_rng(0)
    photos = [_photo(rng, side) for _ in range(q)]
    stack = np.stack(photos)
    del photos
    return int((stack[..., 1] > 0.01).sum())


def main(argv: list[str] | None = None) -> int:
    from _common import machine_info, write_json

    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--side", type=int, default=512)
    ap.add_argument("--photos", type=int, nargs="+", default=[8, 32])
    ap.add_argument("--tile", type=int, default=128)
    a = ap.parse_args(argv)
    tmp = Path(tempfile.mkdtemp(prefix="uvbrdf-stream-"))
    try:
        _streamed(tmp / "warm.zarr", 2, 64, 32)        # imports and codecs, not measured
        rows = []
        for q in a.photos:
            cs, peak_s, t_s = _peak(_streamed, tmp / f"q{q}.zarr", q, a.side, a.tile)
            n_s, peak_r, t_r = _peak(_read_tiles, cs, a.side, a.tile)
            n_m, peak_m, t_m = _peak(_in_memory, q, a.side)
            assert n_s == n_m, (n_s, n_m)               # the same photos either way
            disk = sum(f.stat().st_size for f in (tmp / f"q{q}.zarr").rglob("*") if f.is_file())
            tile_mib = q * a.tile * a.tile * 13 / 2**20      # RGB float32 + mask of one tile
            rows.append({"photos": q, "streamed_peak_mib": round(peak_s, 1),
                         "tile_read_peak_mib": round(peak_r, 1),
                         "one_tile_window_mib": round(tile_mib, 1),
                         "tile_read_seconds": round(t_r, 2),
                         "in_memory_peak_mib": round(peak_m, 1),
                         "ratio_streamed_to_in_memory": round(peak_s / peak_m, 3),
                         "streamed_seconds": round(t_s, 2), "in_memory_seconds": round(t_m, 2),
                         "store_mib": round(disk / 2**20, 1)})
            print(f"Q = {q:3d}: streamed writing peak {peak_s:6.1f} MiB ({t_s:.1f} s); reading "
                  f"tile by tile {peak_r:6.1f} MiB (one tile window {tile_mib:.1f} MiB); in "
                  f"memory {peak_m:6.1f} MiB ({t_m:.1f} s)")
    finally:
        shutil.rmtree(tmp, ignore_errors=True)
    growth_s = rows[-1]["streamed_peak_mib"] / rows[0]["streamed_peak_mib"]
    growth_m = rows[-1]["in_memory_peak_mib"] / rows[0]["in_memory_peak_mib"]
    print(f"peak growth from Q = {a.photos[0]} to {a.photos[-1]}: streamed x{growth_s:.2f}, "
          f"in memory x{growth_m:.2f}")
    write_json(RESULTS, {"benchmark": "streaming_memory", "side": a.side, "tile": a.tile,
                         "rows": rows, "peak_growth_streamed": round(growth_s, 3),
                         "peak_growth_in_memory": round(growth_m, 3),
                         "load_average": list(os.getloadavg()), **machine_info()})
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
