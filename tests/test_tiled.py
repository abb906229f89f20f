"""The tiled reconstruction: tiles equal across runs, resume after a kill, refused stores."""

from __future__ import annotations

import os
import signal
import subprocess
import sys
import time
from pathlib import Path

import numpy as np
import pytest

from uvbrdf.capture.alignment.chunked import write_chunked_stack
from uvbrdf.capture.stack import AlignedStack
from uvbrdf.errors import UvbrdfError
from uvbrdf.svbrdf.tiled import plan_tiles, reconstruct_tiled, tiles_done

ROOT = Path(__file__).resolve().parents[1]
#: small and quick: two exemplars, no priors, one compiled-search thread (tiny tiles on shared
#: cores; the search's results do not depend on its thread count)
FAST = {"k": 2, "regularization": 0.0, "workers": 1}


def _library():
    from uvbrdf.capture.simulator.scene import _toy_library

    return _toy_library(4)


@pytest.fixture(scope="module")
def chunked(tmp_path_factory: pytest.TempPathFactory) -> tuple[AlignedStack, Path]:
    """24 x 24 pixels, 8 photos of the toy library, as a chunked stack in chunks of 12."""
    from uvbrdf.capture.simulator.scene import make_scene
    from uvbrdf.capture.simulator.simulate import simulate_rectified_stack

    lib = _library()
    scene = make_scene("embossed", lib, size_mm=12, resolution=24, seed=1)
    stack, _ = simulate_rectified_stack(lib, scene, n_photos=8, noise=0.01, n_novel=0, seed=2)
    path = tmp_path_factory.mktemp("chunked") / "stack.zarr"
    write_chunked_stack(stack, path, chunk=12)
    return stack, path


def rec_arrays(path: Path) -> dict[str, bytes]:
    """Every array of a saved reconstruction (meta included), as bytes."""
    with np.load(path) as z:
        return {k: z[k].tobytes() for k in z.files}


def test_plan_tiles_cover_the_grid_once() -> None:
    tiles = plan_tiles((10, 7), 4)
    seen = np.zeros((10, 7), int)
    for r, c in tiles:
        seen[r, c] += 1
    assert len(tiles) == 6 and np.all(seen == 1)
    with pytest.raises(UvbrdfError, match="--tile"):
        plan_tiles((4, 4), 0)


def test_tiled_reconstruction_and_its_store(chunked, tmp_path: Path) -> None:
    stack, path = chunked
    lib = _library()
    store = tmp_path / "rec.zarr"
    res = reconstruct_tiled(path, lib, out=store, tile=12, halo=2, **FAST)
    assert tiles_done(store) == 4 and res.normals.shape == (24, 24, 3)
    assert res.meta["tiles"]["n_tiles"] == 4 and len(res.exemplar_names) <= 2
    assert np.isfinite(res.meta["in_sample_error"]) and res.meta["in_sample_error"] < 0.2
    # the tiled normals agree with the in-memory reconstruction given the same decisions
    from uvbrdf.common.metrics import angular_error
    from uvbrdf.svbrdf.pipeline import reconstruct

    whole = reconstruct(stack, lib, exemplars=tuple(res.exemplar_names), regularization=0.0,
                        calibrated=True, workers=1)
    err = np.degrees(angular_error(res.normals, whole.normals))
    assert np.median(err) < 0.5
    # a re-run reads the finished store: the same bytes
    again = reconstruct_tiled(path, lib, out=store, tile=12, halo=2, **FAST)
    a, b = res.save(tmp_path / "a" / "r.npz"), again.save(tmp_path / "b" / "r.npz")
    assert rec_arrays(a) == rec_arrays(b)
    # a store written for other inputs is refused; restart=True starts it over
    with pytest.raises(UvbrdfError, match="other inputs.*restart"):
        reconstruct_tiled(path, lib, out=store, tile=6, halo=2, **FAST)
    res6 = reconstruct_tiled(path, lib, out=store, tile=6, halo=2, restart=True, **FAST)
    assert tiles_done(store) == 16 and res6.meta["tiles"]["n_tiles"] == 16
    (tmp_path / "foreign").mkdir()
    (tmp_path / "foreign" / "notes.txt").write_text("mine")
    with pytest.raises(UvbrdfError, match="not a tiled reconstruction store"):
        reconstruct_tiled(path, lib, out=tmp_path / "foreign", tile=12, **FAST)


CLI = [sys.executable, "-m", "uvbrdf.cli", "reconstruct"]
OPTS = ["--resolution", "coarse", "-k", "3", "--regularization", "0", "--no-progress",
        "--tile", "6", "--halo", "2"]


def _env() -> dict[str, str]:
    env = dict(os.environ)
    env["PYTHONPATH"] = str(ROOT) + os.pathsep + env.get("PYTHONPATH", "")
    env.setdefault("OPENBLAS_NUM_THREADS", "1")
    env["NUMBA_NUM_THREADS"] = "1"      # one compiled-search thread: tiny tiles, shared cores
    return env


def test_killed_reconstruct_resumes_to_the_same_bytes(chunked, tmp_path: Path) -> None:
    _, path = chunked
    env = _env()
    # uninterrupted
    full = subprocess.run([*CLI, str(path), "--out", str(tmp_path / "full"), *OPTS], env=env,
                          capture_output=True, text=True, timeout=600)
    assert full.returncode == 0, full.stderr
    # killed (SIGKILL) once the store records a finished tile, before the last of 16
    out, store = tmp_path / "part", tmp_path / "part.tiles.zarr"
    proc = subprocess.Popen([*CLI, str(path), "--out", str(out), *OPTS], env=env,
                            stdout=subprocess.PIPE, stderr=subprocess.PIPE)
    t0 = time.monotonic()
    while tiles_done(store) < 1 and proc.poll() is None and time.monotonic() - t0 < 600:
        time.sleep(0.005)
    proc.send_signal(signal.SIGKILL)
    proc.wait()
    done = tiles_done(store)
    assert 1 <= done < 16, done
    assert not out.exists()
    resumed = subprocess.run([*CLI, str(path), "--out", str(out), *OPTS], env=env,
                             capture_output=True, text=True, timeout=600)
    assert resumed.returncode == 0, resumed.stderr
    line = [ln for ln in resumed.stdout.splitlines() if ln.startswith("resuming:")]
    assert line and line[0].startswith(f"resuming: {done} of 16 tiles done")
    a = rec_arrays(tmp_path / "full" / "reconstruction.npz")
    b = rec_arrays(out / "reconstruction.npz")
    assert a.keys() == b.keys()
    for k in a:                                    # every array, meta included
        assert a[k] == b[k], k


def test_run_options_carry_the_tile_arguments(tmp_path: Path) -> None:
    import argparse

    from uvbrdf.cli.commands import run as run_cmd

    parser = argparse.ArgumentParser()
    run_cmd.add_arguments(parser)
    plain = run_cmd.options_from_args(parser.parse_args(["cap", "--out", "o"]))
    assert plain.tiles is None                                       # in memory, as before
    args = parser.parse_args(["cap", "--out", "o", "--tile", "64", "--workers", "2",
                              "--restart", "--tiles", str(tmp_path / "t.zarr")])
    assert run_cmd.options_from_args(args).tiles == {
        "tile": 64, "halo": 4, "restart": True, "store": str(tmp_path / "t.zarr"),
        "workers": 2, "scheduler": None}


def test_cli_refuses_a_store_that_is_not_a_stack(tmp_path: Path, capsys) -> None:
    import zarr

    from uvbrdf.cli.main import main

    zarr.open_group(str(tmp_path / "x.zarr"), mode="w").attrs["format"] = "mine/1"
    assert main(["reconstruct", str(tmp_path / "x.zarr"), "--out", str(tmp_path / "r"),
                 *OPTS]) == 2
    err = capsys.readouterr().err
    assert "x.zarr: not a uvbrdf chunked stack" in err and "uvbrdf align" in err
    assert not (tmp_path / "r").exists()
