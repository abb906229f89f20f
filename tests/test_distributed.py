"""Tiles and photos as dask.distributed tasks: a two-worker LocalCluster gives the loop's bytes."""

from __future__ import annotations

import warnings
from pathlib import Path

import numpy as np
import pytest

from uvbrdf.capture.alignment.chunked import align_capture_chunked, write_chunked_stack
from uvbrdf.common.tasks import connect, run_tasks, worker_count
from uvbrdf.errors import UvbrdfError
from uvbrdf.svbrdf.tiled import reconstruct_tiled, tiles_done


def _library():
    from uvbrdf.capture.simulator.scene import _toy_library

    return _toy_library(4)


@pytest.fixture(scope="module")
def client():
    """LocalCluster(n_workers=2, threads_per_worker=1, processes=True, loopback, no dashboard)."""
    with connect(workers=2) as c:
        yield c


def _rec_bytes(res, path: Path) -> dict[str, bytes]:
    with np.load(res.save(path)) as z:
        return {k: z[k].tobytes() for k in z.files}


def test_two_worker_cluster_equals_the_in_process_run(client, tmp_path: Path) -> None:
    from uvbrdf.capture.simulator.scene import make_scene
    from uvbrdf.capture.simulator.simulate import simulate_rectified_stack

    assert worker_count(client) == 2
    lib = _library()
    scene = make_scene("embossed", lib, size_mm=12, resolution=24, seed=1)
    stack, _ = simulate_rectified_stack(lib, scene, n_photos=8, noise=0.01, n_novel=0, seed=2)
    path = tmp_path / "stack.zarr"
    write_chunked_stack(stack, path, chunk=12)
    # the global decisions run in this process either way: give them (exemplars, strength), so
    # that the test times the tiles.  In-process the compiled search uses its default thread
    # count, on the cluster one thread per task: the bytes must not depend on it
    opts = {"exemplars": tuple(lib.names[:2]), "regularization": 0.0}
    here = reconstruct_tiled(path, lib, out=tmp_path / "a" / "rec.zarr", tile=12, halo=2, **opts)
    there = reconstruct_tiled(path, lib, out=tmp_path / "b" / "rec.zarr", tile=12, halo=2,
                              client=client, **opts)
    assert tiles_done(tmp_path / "b" / "rec.zarr") == 4
    a = _rec_bytes(here, tmp_path / "a" / "r.npz")
    b = _rec_bytes(there, tmp_path / "b" / "r.npz")
    assert a.keys() == b.keys()
    for k in a:
        assert a[k] == b[k], k


def test_streamed_alignment_on_the_cluster_equals_the_loop(client, tmp_path: Path) -> None:
    from uvbrdf.capture.simulator.scene import make_scene
    from uvbrdf.capture.simulator.simulate import simulate_capture

    lib = _library()
    scene = make_scene("embossed", lib, resolution=16, seed=0)
    cap = simulate_capture(tmp_path / "capture", lib, scene, n_photos=3, width=320, height=240,
                           supersample=1, n_novel=0, progress=False, seed=5)
    with warnings.catch_warnings():
        warnings.simplefilter("ignore", UserWarning)
        loop = align_capture_chunked(cap, tmp_path / "loop.zarr", 4e-3, chunk=8,
                                     progress=False, verbose=False).load()
        dist = align_capture_chunked(cap, tmp_path / "dist.zarr", 4e-3, chunk=8, client=client,
                                     progress=False, verbose=False).load()
    assert loop.intensities.tobytes() == dist.intensities.tobytes()
    assert loop.valid.tobytes() == dist.valid.tobytes()
    assert loop.light_intensities.tobytes() == dist.light_intensities.tobytes()
    assert loop.meta == dist.meta


def test_run_tasks_keeps_the_order_on_the_cluster(client) -> None:
    assert list(run_tasks(pow, range(7), client, args=(2,), window=2)) == [
        i * i for i in range(7)]


def test_a_scheduler_that_does_not_answer_is_a_clear_error() -> None:
    with pytest.raises(UvbrdfError, match=r"--scheduler tcp://127\.0\.0\.1:9.*dask scheduler"):
        with connect(scheduler="tcp://127.0.0.1:9", timeout=1.0):
            pass
    with pytest.raises(UvbrdfError, match="--workers"):
        with connect(workers=-1):
            pass
