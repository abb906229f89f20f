"""Chunked on-disk stacks: round trip, windows, the size switch, streamed alignment, memory."""

from __future__ import annotations

import json
import tracemalloc
import warnings
from pathlib import Path

import numpy as np
import pytest

from uvbrdf.capture.alignment.chunked import (
    ChunkedStack,
    ChunkedStackWriter,
    align_capture_chunked,
    as_stack,
    is_chunked_stack,
    open_chunked_stack,
    write_chunked_stack,
)
from uvbrdf.capture.stack import AlignedStack, crop_stack
from uvbrdf.errors import UvbrdfError


def _library():
    from uvbrdf.capture.simulator.scene import _toy_library

    return _toy_library(4)


@pytest.fixture(scope="module")
def small_stack() -> AlignedStack:
    """24 x 24 pixels, 8 photos, simulated on the sample grid."""
    from uvbrdf.capture.simulator.scene import make_scene
    from uvbrdf.capture.simulator.simulate import simulate_rectified_stack

    lib = _library()
    scene = make_scene("embossed", lib, size_mm=12, resolution=24, seed=1)
    stack, _ = simulate_rectified_stack(lib, scene, n_photos=8, noise=0.01, n_novel=0, seed=2)
    return stack


def _same_stack(a: AlignedStack, b: AlignedStack) -> None:
    assert a.intensities.tobytes() == b.intensities.tobytes()
    assert a.valid.tobytes() == b.valid.tobytes()
    ga, gb = a.capture_geometry.to_arrays(), b.capture_geometry.to_arrays()
    for k in ga:
        assert np.asarray(ga[k]).tobytes() == np.asarray(gb[k]).tobytes(), k
    assert json.dumps(a.meta, sort_keys=True, default=str) == json.dumps(
        b.meta, sort_keys=True, default=str)


def test_round_trip_equals_the_in_memory_stack(small_stack: AlignedStack, tmp_path: Path) -> None:
    cs = write_chunked_stack(small_stack, tmp_path / "s.zarr", chunk=12)
    assert is_chunked_stack(tmp_path / "s.zarr") and not is_chunked_stack(tmp_path)
    back = open_chunked_stack(tmp_path / "s.zarr")
    assert back.n_photos == 8 and back.shape == (24, 24) and back.chunk == (12, 12)
    _same_stack(back.load(), small_stack)
    # a window across chunk borders equals the in-memory crop, geometry included
    rows, cols = slice(5, 19), slice(11, 24)
    _same_stack(cs.window(rows, cols), crop_stack(small_stack, rows, cols))
    samp = cs.sample(8)
    assert samp.shape == (8, 8) and samp.meta["sample_stride"] == 3
    assert np.array_equal(samp.intensities, small_stack.intensities[:, ::3, ::3])
    assert samp.pixel_size == pytest.approx(3 * small_stack.pixel_size)
    with pytest.raises(UvbrdfError, match="already exists"):
        write_chunked_stack(small_stack, tmp_path / "s.zarr")
    with pytest.raises(UvbrdfError, match="rows"):
        cs.window(slice(30, 40), slice(0, 4))


def test_the_size_switch(small_stack: AlignedStack, tmp_path: Path,
                         monkeypatch: pytest.MonkeyPatch) -> None:
    p = tmp_path / "s.zarr"
    write_chunked_stack(small_stack, p, chunk=12)
    assert isinstance(as_stack(p), AlignedStack)                   # 55 kB < 1 GiB default
    monkeypatch.setenv("UVBRDF_CHUNKED_BYTES", "1000")
    assert isinstance(as_stack(p), ChunkedStack)
    monkeypatch.setenv("UVBRDF_CHUNKED_BYTES", "lots")
    with pytest.raises(UvbrdfError, match="UVBRDF_CHUNKED_BYTES"):
        as_stack(p)
    small_stack.save(tmp_path / "s.npz")                           # the .npz format unchanged
    _same_stack(as_stack(tmp_path / "s.npz"), small_stack)


def test_bad_stores_are_refused(small_stack: AlignedStack, tmp_path: Path) -> None:
    import zarr

    with pytest.raises(UvbrdfError, match="no zarr.json"):
        open_chunked_stack(tmp_path)
    g = zarr.open_group(str(tmp_path / "other.zarr"), mode="w")
    g.attrs["format"] = "something-else/1"
    with pytest.raises(UvbrdfError, match="not a uvbrdf chunked stack"):
        open_chunked_stack(tmp_path / "other.zarr")
    g = small_stack.capture_geometry
    wr = ChunkedStackWriter(tmp_path / "half.zarr", g.world_points, g.pixel_size, capacity=8)
    wr.append(small_stack.intensities[0], small_stack.valid[0], g.camera_positions[0],
              g.light_positions[0], g.light_intensities[0])
    with pytest.raises(UvbrdfError, match="interrupted"):        # never closed
        open_chunked_stack(tmp_path / "half.zarr")
    with pytest.raises(UvbrdfError, match="expected"):
        wr.append(np.zeros((3, 3, 3)), np.ones((3, 3), bool), [0, 0, 1], [0, 0, 1], 1.0)


def _peak_streamed(path: Path, q: int, side: int) -> int:
    rng = np.random.default_rng(0)
    pts = np.zeros((side, side, 3), np.float32)
    tracemalloc.start()
    wr = ChunkedStackWriter(path, pts, 1e-3, capacity=q, chunk=64)
    for k in range(q):
        photo = rng.random((side, side, 3), dtype=np.float32)
        wr.append(photo, photo[..., 0] > 0.1, [0, 0, 0.3], [0.01 * k, 0, 0.3], [1.0, 1.0, 1.0])
        del photo
    wr.close({})
    peak = tracemalloc.get_traced_memory()[1]
    tracemalloc.stop()
    return peak


def test_streamed_writing_memory_does_not_grow_with_photos(tmp_path: Path) -> None:
    side = 256                      # one photo: 256 x 256 x 3 float32 = 786 kB
    _peak_streamed(tmp_path / "warm.zarr", 2, side)    # imports and codec set-up, not counted
    p4 = _peak_streamed(tmp_path / "q4.zarr", 4, side)
    p12 = _peak_streamed(tmp_path / "q12.zarr", 12, side)
    photo = side * side * 3 * 4
    # an in-memory stack would need 8 more photos' bytes (+6.3 MB) for Q = 12; the streamed
    # peak stays within a fraction of one photo of the Q = 4 peak
    assert p12 < p4 + 0.5 * photo, (p4, p12, photo)
    assert p12 < 1.3 * p4, (p4, p12)


@pytest.fixture(scope="module")
def capture(tmp_path_factory: pytest.TempPathFactory) -> Path:
    from uvbrdf.capture.simulator.scene import make_scene
    from uvbrdf.capture.simulator.simulate import simulate_capture

    lib = _library()
    scene = make_scene("embossed", lib, resolution=16, seed=0)
    return simulate_capture(tmp_path_factory.mktemp("cap") / "capture", lib, scene, n_photos=4,
                            width=320, height=240, supersample=1, n_novel=0, progress=False,
                            seed=5)


def test_streamed_alignment_equals_align_capture(capture: Path, tmp_path: Path) -> None:
    from uvbrdf.capture.alignment.align import align_capture

    with warnings.catch_warnings():
        warnings.simplefilter("ignore", UserWarning)
        ref = align_capture(capture, 2e-3, progress=False, verbose=False)
        times: dict[str, float] = {}
        cs = align_capture_chunked(capture, tmp_path / "s.zarr", 2e-3, chunk=16, progress=False,
                                   verbose=False, timings=times)
    assert cs.n_photos == ref.n_photos >= 3
    _same_stack(cs.load(), ref)
    # the passes' seconds are handed back, not written into the store
    assert sorted(times) == ["close", "detect", "rectify"] and min(times.values()) > 0
    assert "timing" not in (tmp_path / "s.zarr" / "zarr.json").read_text()


def test_streamed_rectified_capture_equals_align_rectified(tmp_path: Path) -> None:
    from uvbrdf.capture.alignment.align import align_rectified
    from uvbrdf.capture.files.capture_io import write_capture

    rng = np.random.default_rng(0)
    imgs = [rng.uniform(0.0, 1.0, (12, 10, 3)).astype(np.float32) for _ in range(5)]
    cps = np.array([[0.01 * i, 0, 0.3] for i in range(5)])
    cap = write_capture(tmp_path / "cap", imgs, kind="rectified", plane=(0.05, 0.06),
                        camera_positions=cps, light_positions=cps + [0.01, 0, 0])
    ref = align_rectified(cap, verbose=False)
    times: dict[str, float] = {}
    cs = align_capture_chunked(cap, tmp_path / "s.zarr", chunk=4, progress=False, verbose=False,
                               timings=times)
    assert cs.n_photos == 5 and not ref.valid.all()          # some pixels saturated or dark
    assert list(times) == ["read"] and times["read"] > 0
    _same_stack(cs.load(), ref)
