"""Reconstruction I/O: round trip, files of the original writer, and the errors of bad files."""

from __future__ import annotations

import json
from pathlib import Path

import numpy as np
import pytest

from uvbrdf.brdf.grid import Grid
from uvbrdf.errors import UvbrdfError
from uvbrdf.svbrdf.result import RESULT_FORMAT, Reconstruction


def small_reconstruction(seed: int = 0) -> Reconstruction:
    """A 3 x 4 map with two exemplars on a tiny grid, every field random but valid."""
    rng = np.random.default_rng(seed)
    g = Grid(4, 3, 2)
    n = rng.normal(size=(3, 4, 3)) + [0, 0, 3]
    table = rng.uniform(0, 1, (2, g.size, 3))
    table[0, :5] = -1.0  # a few unmeasured cells
    q = 5
    return Reconstruction(
        normals=n / np.linalg.norm(n, axis=-1, keepdims=True),
        abundances=rng.uniform(0, 1, (3, 4, 2, 3)), exemplar_names=["red-matte", "gold metal"],
        exemplar_table=table, grid=g, residual=rng.uniform(0, 0.1, (3, 4)).astype(np.float32),
        coverage=rng.integers(0, 9, (3, 4, 6)).astype(np.uint16),
        coverage_edges=np.radians(np.linspace(0, 60, 7)),
        normal_uncertainty=rng.uniform(0, 0.01, (3, 4)).astype(np.float32),
        world_points=rng.normal(size=(3, 4, 3)).astype(np.float32), pixel_size=5e-4,
        camera_positions=np.abs(rng.normal(size=(q, 3))),  # above the plane z = 0
        light_positions=np.abs(rng.normal(size=(q, 3))),
        light_intensities=rng.uniform(0.1, 1, (q, 3)), light_axes=rng.normal(size=(q, 3)),
        falloff_exponent=2.5, valid_count=rng.integers(0, q, (3, 4)).astype(np.int16),
        meta={"k": 2, "options": {"regularization": 0.1}, "note": "test"},
    )


ARRAYS = ("normals", "abundances", "exemplar_table", "residual", "coverage", "coverage_edges",
          "normal_uncertainty", "world_points", "camera_positions", "light_positions",
          "light_intensities", "light_axes", "valid_count")


def assert_same(a: Reconstruction, b: Reconstruction) -> None:
    for k in ARRAYS:
        x, y = getattr(a, k), getattr(b, k)
        assert x.dtype == y.dtype and np.array_equal(x, y), k
    assert a.exemplar_names == b.exemplar_names
    assert a.grid.shape == b.grid.shape
    assert a.pixel_size == b.pixel_size and a.falloff_exponent == b.falloff_exponent
    assert a.meta == b.meta


def write_original_format(r: Reconstruction, path: Path) -> None:
    """The file layout of the first ``Reconstruction.save`` (format tag first, same keys)."""
    np.savez_compressed(
        path, format=np.array(RESULT_FORMAT), normals=r.normals, abundances=r.abundances,
        exemplar_names=np.array(json.dumps(r.exemplar_names)), exemplar_table=r.exemplar_table,
        grid=np.array(r.grid.shape), residual=r.residual, coverage=r.coverage,
        coverage_edges=r.coverage_edges, normal_uncertainty=r.normal_uncertainty,
        world_points=r.world_points, pixel_size=np.array(r.pixel_size),
        camera_positions=r.camera_positions, light_positions=r.light_positions,
        light_intensities=r.light_intensities, light_axes=r.light_axes,
        falloff_exponent=np.array(r.falloff_exponent), valid_count=r.valid_count,
        meta=np.array(json.dumps(r.meta, default=str)))


def test_round_trip_every_field(tmp_path: Path) -> None:
    r = small_reconstruction()
    p = r.save(tmp_path / "deep" / "dir" / "rec")
    assert p == tmp_path / "deep" / "dir" / "rec.npz" and p.is_file()
    assert sorted(q.name for q in p.parent.iterdir()) == ["rec.npz"]  # no partial file left
    back = Reconstruction.load(p)
    assert_same(r, back)
    # the per-pixel BRDF (unmeasured cells included) survives the trip
    assert np.array_equal(back.brdf_at(2, 3).values, r.brdf_at(2, 3).values)
    with np.load(p) as z:
        assert str(z["format"]) == RESULT_FORMAT
        assert json.loads(str(z["exemplar_names"])) == ["red-matte", "gold metal"]


def test_folder_means_its_reconstruction_npz(tmp_path: Path) -> None:
    r = small_reconstruction(1)
    r.save(tmp_path / "reconstruction.npz")
    assert_same(r, Reconstruction.load(tmp_path))


def test_reads_files_of_the_original_writer(tmp_path: Path) -> None:
    r = small_reconstruction(2)
    p = tmp_path / "old.npz"
    write_original_format(r, p)
    assert_same(r, Reconstruction.load(p))
    # and what the current writer produces holds the same arrays under the same keys
    with np.load(p) as old, np.load(r.save(tmp_path / "new.npz")) as new:
        assert sorted(old.files) == sorted(new.files)
        for k in old.files:
            assert old[k].dtype == new[k].dtype and np.array_equal(old[k], new[k]), k


def test_meta_with_non_json_values_is_stringified(tmp_path: Path) -> None:
    r = small_reconstruction(3)
    r.meta = {"path": Path("a/b"), "n": 3}
    back = Reconstruction.load(r.save(tmp_path / "m.npz"))
    assert back.meta == {"path": "a/b", "n": 3}


def test_bad_files_name_the_file_and_the_fix(tmp_path: Path) -> None:
    missing = tmp_path / "missing.npz"
    with pytest.raises(UvbrdfError, match=r"missing\.npz: no such reconstruction file; run "
                                          r"`uvbrdf reconstruct`"):
        Reconstruction.load(missing)
    with pytest.raises(UvbrdfError, match="no such reconstruction file"):
        Reconstruction.load(tmp_path)  # a folder without reconstruction.npz

    other = tmp_path / "other.npz"
    np.savez_compressed(other, format=np.array("uvbrdf-stack/1"), normals=np.zeros(3))
    with pytest.raises(UvbrdfError, match=r"other\.npz: not a reconstruction \(format "
                                          r"'uvbrdf-stack/1', expected "
                                          r"'uvbrdf-reconstruction/1'\)"):
        Reconstruction.load(other)

    junk = tmp_path / "junk.npz"
    junk.write_bytes(b"not a zip file at all")
    with pytest.raises(UvbrdfError, match=r"junk\.npz: cannot read reconstruction .*uvbrdf "
                                          r"reconstruct"):
        Reconstruction.load(junk)

    r = small_reconstruction(4)
    full = tmp_path / "full.npz"
    write_original_format(r, full)
    with np.load(full) as z:
        d = {k: z[k] for k in z.files if k != "light_axes"}
    np.savez_compressed(tmp_path / "partial.npz", **d)
    with pytest.raises(UvbrdfError, match=r"partial\.npz: reconstruction lacks field "
                                          r"'light_axes'"):
        Reconstruction.load(tmp_path / "partial.npz")


def test_interrupted_save_leaves_no_file(tmp_path: Path, monkeypatch: pytest.MonkeyPatch) -> None:
    r = small_reconstruction(5)
    p = r.save(tmp_path / "r.npz")
    before = p.read_bytes()

    def boom(*args: object, **kwargs: object) -> None:
        raise OSError("disk full")

    monkeypatch.setattr(np.lib.format, "write_array", boom)
    r.meta = {"changed": True}
    with pytest.raises(OSError, match="disk full"):
        r.save(p)
    assert p.read_bytes() == before  # the old file is untouched
    assert sorted(q.name for q in tmp_path.iterdir()) == ["r.npz"]
