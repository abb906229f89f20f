r"""The reconstruction of Sec. 4 tile by tile: larger than memory, resumable, distributed.

Hui et al. (ICCV 2017), Sec. 4, solve each pixel's normal and abundances (Eqs. 5-7) given the K
exemplars of the whole sample (Eq. 4).  Only the exemplars -- and here the cross-validated
number K' and prior strength s -- are global; everything else is per pixel, with the
spatial-coherence priors reaching a few neighbours.  :func:`reconstruct_tiled` therefore

1. takes the **global decisions once**, on a strided sample of at most ``sample_side`` pixels a
   side (:meth:`uvbrdf.capture.alignment.chunked.ChunkedStack.sample`, which fits in memory): it
   runs
   :func:`~uvbrdf.svbrdf.pipeline.reconstruct` there and keeps its exemplars (in order) and its
   strength;
2. solves **each tile independently**: the tile plus a ``halo`` of pixels on every side (so the
   coherence priors see neighbours across the tile's border) is read from the stack
   (:meth:`~uvbrdf.capture.alignment.chunked.ChunkedStack.window`), reconstructed with the given
   exemplars and strength (``ReconstructOptions.exemplars``, a number as ``regularization``),
   cropped to
   the tile and written into a chunked result store (zarr, one chunk per tile, so concurrent
   tiles never share a chunk);
3. writes a **completion record** per tile last (a small JSON file, written to a temporary name
   and renamed: atomic), so a re-run skips every finished tile (**resume**);
4. **assembles** the :class:`~uvbrdf.svbrdf.result.Reconstruction` from the store: the global
   flash scale of an uncalibrated capture (step 4 of the pipeline: the per-channel median of
   the summed abundances, over all pixels) is applied here, once, and the in-sample errors are
   the tiles' sums combined.

The tiles run through :func:`uvbrdf.common.tasks.run_tasks`: a loop in this process by default,
or tasks on a dask.distributed ``Client`` (:func:`uvbrdf.common.tasks.connect`).  A tile's
result depends only on the stack, the decisions and the tile, so the loop, a cluster of any
size and an interrupted-then-resumed run give the same bytes (the compiled search's results
do not depend on its thread count; tasks on a cluster use one thread each).

Store layout (``out``, a zarr v3 group): arrays ``normals`` (H, W, 3), ``abundances``
(H, W, K, 3) (before the flash scale), ``residual``, ``normal_uncertainty`` (H, W) float32,
``coverage`` (H, W, B) uint16, ``valid_count`` (H, W) int16, chunked by ``tile``; attributes
``format``, ``config`` (what the result depends on; a store written for other inputs is
refused) and ``decisions``; folder ``done/`` with one ``R_C.json`` record per finished tile.
"""

from __future__ import annotations

import hashlib
import json
import os
import shutil
import time
from dataclasses import asdict, replace
from pathlib import Path
from typing import TYPE_CHECKING, Any

import numpy as np
from numpy.typing import NDArray

from uvbrdf.capture.alignment.chunked import ChunkedStack, open_chunked_stack
from uvbrdf.capture.image_formation import saturated_mask
from uvbrdf.capture.stack import AlignedStack, capture_theta_d_max, is_calibrated
from uvbrdf.common.progress import progress_bar
from uvbrdf.common.tasks import load_once, run_tasks
from uvbrdf.errors import UvbrdfError
from uvbrdf.library.dictionary import Dictionary
from uvbrdf.svbrdf.options import ReconstructOptions
from uvbrdf.svbrdf.pipeline import reconstruct
from uvbrdf.svbrdf.result import Reconstruction
from uvbrdf.svbrdf.search import slice_bank
from uvbrdf.svbrdf.solver import predict_intensities, row_tiles

if TYPE_CHECKING:
    from distributed import Client

__all__ = ["TILED_FORMAT", "plan_tiles", "reconstruct_tiled", "tiles_done"]

TILED_FORMAT = "uvbrdf-tiled-result/1"

#: default tile side (pixels) and halo (pixels on each side)
DEFAULT_TILE = 128
DEFAULT_HALO = 4
#: default side of the strided sample the global decisions are taken on
DEFAULT_SAMPLE_SIDE = 128

F32 = np.float32
_MAPS = ("normals", "abundances", "residual", "normal_uncertainty", "coverage", "valid_count")


def plan_tiles(shape: tuple[int, int], tile: int) -> list[tuple[slice, slice]]:
    """The tiles of an (H, W) grid, row-major: ``tile`` x ``tile`` pixels, smaller at the end.

    Examples
    --------
    >>> [(r.start, r.stop, c.start, c.stop) for r, c in plan_tiles((5, 3), 4)]
    [(0, 4, 0, 3), (4, 5, 0, 3)]
    """
    if int(tile) < 1:
        raise UvbrdfError(f"--tile must be >= 1 pixel, got {tile}")
    h, w = shape
    return [(slice(r, min(r + tile, h)), slice(c, min(c + tile, w)))
            for r in range(0, h, tile) for c in range(0, w, tile)]


def _record_name(rows: slice, cols: slice) -> str:
    return f"{rows.start}_{cols.start}.json"


def tiles_done(out: str | os.PathLike[str]) -> int:
    """Number of finished tiles recorded in a result store (0 if there is none).

    Examples
    --------
    >>> import tempfile
    >>> tiles_done(tempfile.mkdtemp())
    0
    """
    d = Path(out) / "done"
    return len(list(d.glob("*.json"))) if d.is_dir() else 0


def _sample(stack: AlignedStack | ChunkedStack, side: int) -> AlignedStack:
    if isinstance(stack, ChunkedStack):
        return stack.sample(side)
    s = max(1, -(-max(stack.shape) // int(side)))
    if s == 1:
        return stack
    sl = slice(None, None, s)
    geo = replace(stack.capture_geometry.crop(sl, sl),
                  pixel_size=stack.capture_geometry.pixel_size * s)
    return AlignedStack(stack.intensities[:, sl, sl], stack.valid[:, sl, sl],
                        meta={**stack.meta, "sample_stride": s}, capture_geometry=geo)


def _window(stack: AlignedStack | ChunkedStack, rows: slice, cols: slice) -> AlignedStack:
    if isinstance(stack, ChunkedStack):
        return stack.window(rows, cols)
    return AlignedStack(stack.intensities[:, rows, cols], stack.valid[:, rows, cols],
                        meta=dict(stack.meta),
                        capture_geometry=stack.capture_geometry.crop(rows, cols))


def _digest(*arrays: Any) -> str:
    h = hashlib.sha256()
    for a in arrays:
        a = np.ascontiguousarray(a)
        h.update(str((a.dtype.str, a.shape)).encode())
        h.update(a.tobytes())
    return h.hexdigest()[:32]


def _config(stack: AlignedStack | ChunkedStack, library: Dictionary, opts: ReconstructOptions,
            tile: int, halo: int, sample_side: int) -> dict[str, Any]:
    """What a tiled result depends on (not where it runs): compared when resuming."""
    g = stack.capture_geometry
    o = {k: (str(v) if k == "schedule" else v) for k, v in asdict(opts).items()
         if k != "workers"}
    return {
        "n_photos": int(stack.n_photos), "shape": list(stack.shape),
        "geometry": _digest(g.world_points, g.camera_positions, g.light_positions,
                            g.light_intensities, g.light_axes,
                            np.array([g.pixel_size, g.falloff_exponent])),
        "stack_meta": _digest(np.frombuffer(json.dumps(stack.meta, sort_keys=True,
                                                       default=str).encode(), np.uint8)),
        "library": _digest(np.frombuffer(json.dumps(list(library.names)).encode(), np.uint8),
                           np.asarray(library.table), np.array(library.grid.shape)),
        "options": json.loads(json.dumps(o, default=str)),
        "tile": int(tile), "halo": int(halo), "sample_side": int(sample_side),
    }


def _decide(stack: AlignedStack | ChunkedStack, library: Dictionary, opts: ReconstructOptions,
            sample_side: int, progress: bool) -> dict[str, Any]:
    """Step 1: exemplars (in order) and strength from a reconstruction of the sample.

    The sample's own maps are not kept, so the steps after its final search (polish,
    Levenberg-Marquardt refinement, unseen-lobe pruning) are skipped there: the exemplar
    selection and the cross-validation use neither, so the decisions are the same.
    """
    sample = _sample(stack, sample_side)
    quick = replace(opts, polish_levels=0, refine_iterations=0, unseen_rise=0.0)
    res = reconstruct(sample, library, quick, progress=progress)
    m = res.meta
    return {"exemplars": list(res.exemplar_names), "strength": float(m["strength"]),
            "cv": m["cv"], "exemplar_scores": m["exemplar_scores"],
            "exemplar_method": m["exemplar_method"], "first_selection": m["first_selection"],
            "sample_shape": list(sample.shape),
            "sample_stride": int(sample.meta.get("sample_stride", 1))}


def _stack_ref(stack: AlignedStack | ChunkedStack) -> AlignedStack | str:
    """What a task gets: the path of a chunked stack (each worker opens it), else the stack."""
    return str(stack.path) if isinstance(stack, ChunkedStack) else stack


def _open_ref(ref: AlignedStack | str) -> AlignedStack | ChunkedStack:
    """An in-memory stack as it is, a chunked stack's path opened once per process (opened
    again when the store was rewritten at the same path: its ``zarr.json`` is the stamp)."""
    if isinstance(ref, AlignedStack):
        return ref
    return load_once(ref, "zarr.json", open_chunked_stack)


def _empty_maps(h: int, w: int, k: int, n_bins: int, vc: NDArray) -> dict[str, NDArray]:
    normals = np.zeros((h, w, 3), F32)
    normals[..., 2] = 1
    return {"normals": normals, "abundances": np.zeros((h, w, k, 3), F32),
            "residual": np.full((h, w), np.nan, F32),
            "normal_uncertainty": np.full((h, w), np.nan, F32),
            "coverage": np.zeros((h, w, n_bins), np.uint16), "valid_count": vc}


def _solve_tile(job: dict[str, Any], stack_ref: AlignedStack | str, library: Dictionary,
                opts: ReconstructOptions) -> dict[str, Any]:
    """One tile: read it with its halo, reconstruct, crop, write its maps, then its record.

    Returns the record (the tile's in-sample sums).  Run in this process or on a worker.
    """
    stack = _open_ref(stack_ref)
    out = Path(job["out"])
    rows, cols = slice(*job["rows"]), slice(*job["cols"])
    record = out / "done" / _record_name(rows, cols)
    if record.is_file():                 # finished by another attempt (a resubmitted task)
        return json.loads(record.read_text())
    h, w = stack.shape
    halo = int(job["halo"])
    wr = slice(max(rows.start - halo, 0), min(rows.stop + halo, h))
    wc = slice(max(cols.start - halo, 0), min(cols.stop + halo, w))
    win = _window(stack, wr, wc)
    inner = (slice(rows.start - wr.start, rows.stop - wr.start),
             slice(cols.start - wc.start, cols.stop - wc.start))
    th, tw = rows.stop - rows.start, cols.stop - cols.start
    finite = np.all(np.isfinite(win.intensities), axis=-1)
    valid = win.valid & finite
    if opts.saturation is not None:
        valid &= ~saturated_mask(win.intensities, opts.saturation)
    has_signal = bool(np.any(np.where(valid[..., None], win.intensities, 0) > 0))
    n_bins = len(opts.coverage_bins_deg) - 1
    sums = {"num": 0.0, "den": 0.0, "num_all": 0.0, "den_all": 0.0}
    if not has_signal:      # nothing to fit here (outside the photos, or black): empty maps
        vc = valid[:, inner[0], inner[1]].sum(axis=0).astype(np.int16)
        maps: dict[str, Any] = _empty_maps(th, tw, len(opts.exemplars or ()), n_bins, vc)
    else:
        res = reconstruct(win, library, opts)
        maps = {"normals": res.normals, "abundances": res.abundances,
                "residual": res.residual, "normal_uncertainty": res.normal_uncertainty,
                "coverage": res.coverage, "valid_count": res.valid_count}
        maps = {k: np.ascontiguousarray(v[inner]) for k, v in maps.items()}
        # in-sample sums over the tile (without its halo): the slice model's predictions of
        # the photos (as the pipeline's in-sample errors), over the valid pixels and over every
        # pixel with data
        bank = slice_bank(res.exemplar_table, res.grid, capture_theta_d_max(win))
        hw = win.shape[0] * win.shape[1]
        pred = predict_intensities(win, bank, res.normals.reshape(hw, 3),
                        np.ascontiguousarray(res.abundances.reshape(hw, -1, 3)),
                        row_tiles(win, 3, opts.tile_elements))[:, inner[0], inner[1]]
        obs = win.intensities[:, inner[0], inner[1]].astype(np.float64)
        pred = pred.astype(np.float64)
        ok = np.isfinite(pred) & np.isfinite(obs)
        d2 = np.where(ok, pred - obs, 0) ** 2
        o2 = np.where(ok, obs, 0) ** 2
        v_in = valid[:, inner[0], inner[1]]
        seen = finite[:, inner[0], inner[1]]
        sums = {"num": float(d2[v_in].sum()), "den": float(o2[v_in].sum()),
                "num_all": float(d2[seen].sum()), "den_all": float(o2[seen].sum())}
    import zarr

    g = zarr.open_group(str(out), mode="r+")
    for name in _MAPS:
        g[name][rows, cols] = maps[name]  # type: ignore[index]
    rec = {"rows": [rows.start, rows.stop], "cols": [cols.start, cols.stop], **sums}
    tmp = record.with_name(f".{record.name}.{os.getpid()}.tmp")
    tmp.write_text(json.dumps(rec))
    os.replace(tmp, record)             # the record last: a killed task leaves no record
    return rec


def _create_store(out: Path, shape: tuple[int, int], k: int, n_bins: int, tile: int,
                  config: dict[str, Any], decisions: dict[str, Any]) -> None:
    import zarr

    h, w = shape
    t = min(tile, max(h, w))
    g = zarr.open_group(str(out), mode="w")
    specs = {"normals": ((h, w, 3), (t, t, 3), "float32", 0.0),
             "abundances": ((h, w, k, 3), (t, t, k, 3), "float32", 0.0),
             "residual": ((h, w), (t, t), "float32", float("nan")),
             "normal_uncertainty": ((h, w), (t, t), "float32", float("nan")),
             "coverage": ((h, w, n_bins), (t, t, n_bins), "uint16", 0),
             "valid_count": ((h, w), (t, t), "int16", 0)}
    for name, (shp, chunks, dtype, fill) in specs.items():
        g.create_array(name, shape=shp, chunks=chunks, dtype=dtype, fill_value=fill)
    (out / "done").mkdir()
    g.attrs.update({"format": TILED_FORMAT, "config": config, "decisions": decisions})


def _open_store(out: Path, config: dict[str, Any]) -> dict[str, Any] | None:
    """The decisions of an existing store written for ``config``; None when there is none."""
    if not out.exists():
        return None
    import zarr

    fix = "pass restart=True (`--restart`) to start it over, or choose another path"
    try:
        attrs: dict[str, Any] = dict(zarr.open_group(str(out), mode="r").attrs)
    except Exception:  # noqa: BLE001 - any reader failure is a foreign folder
        raise UvbrdfError(f"{out}: exists and is not a tiled reconstruction store; {fix}"
                          ) from None
    if attrs.get("format") != TILED_FORMAT:
        raise UvbrdfError(f"{out}: exists and is not a tiled reconstruction store (format "
                          f"{attrs.get('format')!r}); {fix}")
    if attrs.get("config") != json.loads(json.dumps(config)):
        old = attrs.get("config") or {}
        diff = sorted(k for k in set(old) | set(config) if old.get(k) != config.get(k))
        raise UvbrdfError(f"{out}: was written for other inputs (differs in {', '.join(diff)}); "
                          f"{fix}")
    return dict(attrs["decisions"])


def reconstruct_tiled(
    stack: AlignedStack | ChunkedStack | str | os.PathLike[str],
    library: Dictionary,
    options: ReconstructOptions | None = None,
    *,
    out: str | os.PathLike[str],
    tile: int = DEFAULT_TILE,
    halo: int = DEFAULT_HALO,
    sample_side: int = DEFAULT_SAMPLE_SIDE,
    client: Client | None = None,
    restart: bool = False,
    progress: bool = False,
    verbose: bool = False,
    **overrides: Any,
) -> Reconstruction:
    """Reconstruct tile by tile into a resumable chunked store (module docstring), then assemble.

    Parameters
    ----------
    stack : ChunkedStack, AlignedStack or path of a chunked stack
        The capture (:mod:`uvbrdf.capture.alignment.chunked`).  An in-memory stack works too (its
        tiles are sliced from memory; on a cluster it is sent to the workers once).
    library : Dictionary
        As for :func:`~uvbrdf.svbrdf.pipeline.reconstruct`.
    options : ReconstructOptions, optional
        As for ``reconstruct``; ``**overrides`` set fields.  ``exemplars`` and a numeric
        ``regularization`` given here skip the corresponding global decision.
    out : path
        The result store (a directory, ``.zarr`` by convention).  An existing store for the same
        inputs is resumed; for other inputs it is refused.
    tile, halo : int
        Tile side and the pixels of context on each side (default 128 and 4).
    sample_side : int
        Side of the strided sample of the global decisions (default 128).
    client : distributed.Client, optional
        Run the tiles on this cluster (:func:`uvbrdf.common.tasks.connect`); None: a loop here.
        ``out`` (and a chunked stack) must then be on a file system every worker sees.
    restart : bool
        Delete an existing store first.
    progress, verbose : bool
        A progress bar over tiles; print ``resuming: D of N tiles done`` when resuming.

    Returns
    -------
    Reconstruction
        ``meta["tiles"]`` records the tiling; the rest of ``meta`` as ``reconstruct``'s.

    Examples
    --------
    >>> import tempfile
    >>> from uvbrdf.brdf.grid import Grid
    >>> from uvbrdf.brdf.models import CookTorrance, Lambert
    >>> from uvbrdf.capture.simulator.scene import make_scene
    >>> from uvbrdf.capture.simulator.simulate import simulate_rectified_stack
    >>> from uvbrdf.library.dictionary import Library
    >>> g = Grid(16, 4, 4)
    >>> mats = [Lambert(albedo=(0.6, 0.2, 0.1)), CookTorrance(rho_d=0.1, F0=0.05, m=0.2)]
    >>> table = np.stack([m.eval_angles(*g.angles()) for m in mats]).astype(np.float32)
    >>> lib = Library(["red-matte", "gloss"], table, g, ["fabric+diffuse-paint", "acrylic+plastic"])
    >>> scene = make_scene("embossed", lib, size_mm=10, resolution=8, seed=0)
    >>> stack, truth = simulate_rectified_stack(lib, scene, n_photos=8, noise=0.0, seed=0)
    >>> store = Path(tempfile.mkdtemp()) / "rec.zarr"
    >>> opts = ReconstructOptions(k=2, regularization=0.0, workers=1)
    >>> res = reconstruct_tiled(stack, lib, opts, out=store, tile=4, halo=2)
    >>> res.normals.shape, tiles_done(store), res.meta["tiles"]["n_tiles"]
    ((8, 8, 3), 4, 4)
    >>> again = reconstruct_tiled(stack, lib, opts, out=store, tile=4, halo=2)  # resumes: done
    >>> bool(np.array_equal(again.abundances, res.abundances))
    True
    """
    t0 = time.perf_counter()
    opts = replace(options) if options is not None else ReconstructOptions()
    for key, val in overrides.items():
        if not hasattr(opts, key):
            raise UvbrdfError(f"reconstruct_tiled: unknown option {key!r}")
        setattr(opts, key, val)
    opts.check()
    if not isinstance(stack, (AlignedStack, ChunkedStack)):
        stack = open_chunked_stack(stack)
    if int(halo) < 0:
        raise UvbrdfError(f"--halo must be >= 0 pixels, got {halo}")
    if int(sample_side) < 2:
        raise UvbrdfError(f"sample_side must be >= 2 pixels, got {sample_side}")
    out = Path(out)
    tiles = plan_tiles(stack.shape, int(tile))
    config = _config(stack, library, opts, int(tile), int(halo), int(sample_side))
    if restart and out.exists():
        shutil.rmtree(out)
    decisions = _open_store(out, config)
    if decisions is None:
        if opts.exemplars is not None and not isinstance(opts.regularization, str):
            decisions = {"exemplars": list(opts.exemplars),
                         "strength": float(opts.regularization), "cv": None,
                         "exemplar_scores": {}, "exemplar_method": "given",
                         "first_selection": list(opts.exemplars), "sample_shape": None,
                         "sample_stride": None}
        else:
            decisions = _decide(stack, library, opts, int(sample_side), progress)
        for stale in out.parent.glob(f".{out.name}.partial-*"):    # of killed earlier runs
            shutil.rmtree(stale, ignore_errors=True)
        tmp = out.with_name(f".{out.name}.partial-{os.getpid()}")
        out.parent.mkdir(parents=True, exist_ok=True)
        _create_store(tmp, stack.shape, len(decisions["exemplars"]),
                      len(opts.coverage_bins_deg) - 1, int(tile), config, decisions)
        os.replace(tmp, out)
    t_dec = time.perf_counter()
    n_done = tiles_done(out)
    if verbose and n_done:
        print(f"resuming: {n_done} of {len(tiles)} tiles done ({out})")
    names = list(decisions["exemplars"])
    sub = library.subset(names) if hasattr(library, "subset") else library
    # per tile: the given exemplars and strength, no flash scale (applied once, below); on a
    # cluster one compiled-search thread per task (each worker thread runs one task)
    tile_opts = replace(opts, exemplars=tuple(names), regularization=decisions["strength"],
                        k=len(names), calibrated=True, workers=1 if client is not None
                        else opts.workers)
    todo = [(r, c) for r, c in tiles if not (out / "done" / _record_name(r, c)).is_file()]
    jobs = [{"out": str(out), "rows": [r.start, r.stop], "cols": [c.start, c.stop],
             "halo": int(halo)} for r, c in todo]
    bar = progress_bar(total=len(tiles), desc="tiles", show=progress,
                       initial=len(tiles) - len(todo), unit="tile")
    try:
        for _ in run_tasks(_solve_tile, jobs, client, args=(_stack_ref(stack), sub, tile_opts),
                           progress=bar):
            pass
    finally:
        if bar is not None:
            bar.close()
    t_tiles = time.perf_counter()
    res = _assemble(out, stack, library, opts, decisions, tiles, int(tile), int(halo),
                    int(sample_side))
    res.meta["timing_s"] = {"decisions": t_dec - t0, "tiles": t_tiles - t_dec,
                            "assemble": time.perf_counter() - t_tiles,
                            "total": time.perf_counter() - t0}
    return res


def _assemble(out: Path, stack: AlignedStack | ChunkedStack, library: Dictionary,
              opts: ReconstructOptions, decisions: dict[str, Any],
              tiles: list[tuple[slice, slice]], tile: int, halo: int, sample_side: int
              ) -> Reconstruction:
    """The Reconstruction of a finished store, with the global flash scale applied."""
    import zarr

    missing = [t for t in tiles if not (out / "done" / _record_name(*t)).is_file()]
    if missing:
        raise UvbrdfError(f"{out}: {len(missing)} of {len(tiles)} tiles are not finished; run "
                          "reconstruct_tiled again to finish them")
    g = zarr.open_group(str(out), mode="r")
    maps = {name: np.asarray(g[name][...]) for name in _MAPS}  # type: ignore[index]
    recs = [json.loads((out / "done" / _record_name(*t)).read_text()) for t in tiles]
    tot = {k: float(np.sum([r[k] for r in recs])) for k in ("num", "den", "num_all", "den_all")}
    names = list(decisions["exemplars"])
    pos = {n: i for i, n in enumerate(library.names)}
    ex_table = np.ascontiguousarray(np.asarray(library.table)[[pos[n] for n in names]],
                                    dtype=F32)
    calibrated = is_calibrated(stack, opts.calibrated)
    scale = np.ones(3)
    c = maps["abundances"]
    if not calibrated:      # step 4 of the pipeline, over all pixels of all tiles
        h, w = stack.shape
        flat = c.reshape(h * w, len(names), 3)
        s = flat.sum(axis=1)
        good = np.isfinite(maps["residual"].reshape(-1)) & (s.sum(axis=1) > 0)
        if good.any():
            scale = np.median(s[good], axis=0).astype(np.float64)
            scale = np.where(scale > 0, scale, 1.0)
        c = (c / scale[None, None, None, :]).astype(F32)
    n_lo = opts.schedule
    meta = {
        "options": {k: (list(v) if isinstance(v, tuple) else v) for k, v in asdict(opts).items()
                    if k != "schedule" and not (k == "exemplars" and v is None)},
        "schedule_deg": [[float(np.degrees(lv.t_theta)), float(np.degrees(lv.t_phi)),
                          lv.n_theta, lv.n_phi] for lv in n_lo],
        "strength": float(decisions["strength"]),
        "cv": decisions["cv"],
        "exemplar_scores": decisions["exemplar_scores"],
        "exemplar_method": decisions["exemplar_method"],
        "first_selection": decisions["first_selection"],
        "calibrated": calibrated,
        "flash_scale": scale.tolist(),
        "in_sample_error": float(np.sqrt(tot["num"] / tot["den"])) if tot["den"] > 0
        else float("nan"),
        "in_sample_error_all": float(np.sqrt(tot["num_all"] / tot["den_all"]))
        if tot["den_all"] > 0 else float("nan"),
        "in_sample_pixels": "in_sample_error: valid pixels only; in_sample_error_all: every "
                            "pixel with data (clipped and dark ones included); both summed over "
                            "the tiles",
        "history": [],
        "theta_d_max_deg": float(np.degrees(capture_theta_d_max(stack))),  # type: ignore[arg-type]
        "n_photos": int(stack.n_photos),
        "stack_meta": stack.meta,
        "tiles": {"tile": tile, "halo": halo, "n_tiles": len(tiles), "sample_side": sample_side,
                  "sample_shape": decisions["sample_shape"],
                  "sample_stride": decisions["sample_stride"]},
    }
    return Reconstruction(
        normals=maps["normals"], abundances=c, exemplar_names=names, exemplar_table=ex_table,
        grid=library.grid, residual=maps["residual"], coverage=maps["coverage"],
        coverage_edges=np.radians(np.asarray(opts.coverage_bins_deg, dtype=np.float64)),
        normal_uncertainty=maps["normal_uncertainty"], valid_count=maps["valid_count"],
        meta=meta, capture_geometry=stack.capture_geometry.with_flash_scale(scale))
