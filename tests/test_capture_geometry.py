"""One capture geometry, held by the aligned stack and by the reconstruction."""

from __future__ import annotations

import dataclasses
import json

import numpy as np
import pytest

from uvbrdf.brdf.grid import Grid
from uvbrdf.capture.geometry import GEOMETRY_FIELDS, CaptureGeometry
from uvbrdf.capture.stack import STACK_FORMAT, AlignedStack, crop_stack, photo_subset, pixel_sample
from uvbrdf.common.npzio import save_npz
from uvbrdf.errors import UvbrdfError
from uvbrdf.svbrdf.result import RESULT_FORMAT, Reconstruction


def _geometry(q: int = 3, h: int = 2, w: int = 4) -> CaptureGeometry:
    rng = np.random.default_rng(0)
    yy, xx = np.mgrid[0:h, 0:w] * 1e-3
    cams = np.c_[rng.uniform(-0.05, 0.05, (q, 2)), rng.uniform(0.2, 0.3, q)]
    axes = -cams / np.linalg.norm(cams, axis=1, keepdims=True)
    return CaptureGeometry(np.stack([xx, yy, 0 * xx], -1), cams, cams + [0.01, 0, 0],
                           rng.uniform(0.5, 2, (q, 3)), 1e-3, axes, 2.0)


def _stack(geo: CaptureGeometry) -> AlignedStack:
    q, (h, w) = geo.n_photos, geo.shape
    rng = np.random.default_rng(1)
    return AlignedStack(rng.random((q, h, w, 3)), rng.random((q, h, w)) > 0.2,
                        meta={"note": "test"}, capture_geometry=geo)


def _result(geo: CaptureGeometry) -> Reconstruction:
    g = Grid(4, 2, 2)
    h, w = geo.shape
    return Reconstruction(np.tile([0.0, 0.0, 1.0], (h, w, 1)), np.ones((h, w, 1, 3)), ["white"],
                          np.full((1, g.size, 3), 0.2), g, np.zeros((h, w)),
                          np.zeros((h, w, 1), np.uint16), np.array([0.0, np.pi / 2]),
                          np.zeros((h, w)), capture_geometry=geo)


def test_subsets_scale_and_checks() -> None:
    geo = _geometry()
    sub = geo.photos([2, 0])
    assert np.array_equal(sub.camera_positions, geo.camera_positions[[2, 0]])
    assert np.array_equal(sub.light_axes, geo.light_axes[[2, 0]])
    assert sub.world_points is geo.world_points
    assert geo.crop(slice(0, 1), slice(1, 3)).shape == (1, 2)
    s = geo.with_flash_scale([2.0, 1.0, 0.5]).with_flash_scale(2.0)
    assert s.flash_scale.tolist() == [4.0, 2.0, 1.0]
    assert np.array_equal(s.light_intensities, geo.light_intensities * [2.0, 1.0, 0.5] * 2.0)
    assert np.allclose(s.capture_light_intensities, geo.light_intensities, rtol=1e-15)
    assert np.array_equal(s.light_view().irradiance[0],
                          geo.with_flash_scale([4.0, 2.0, 1.0]).light_view().irradiance[0])
    with pytest.raises(UvbrdfError, match="light_positions"):
        dataclasses.replace(geo, light_positions=geo.light_positions[:2]).validate()
    with pytest.raises(UvbrdfError, match="pixel_size"):
        dataclasses.replace(geo, pixel_size=0.0).validate()
    with pytest.raises(UvbrdfError, match="flash_scale"):
        dataclasses.replace(geo, flash_scale=[1.0, np.inf, 1.0]).validate()
    back = CaptureGeometry.from_arrays(geo.to_arrays())
    for name in GEOMETRY_FIELDS:
        assert np.array_equal(getattr(back, name), getattr(geo, name)), name


def test_stack_holds_the_geometry(tmp_path) -> None:
    geo = _geometry()
    st = _stack(geo)
    assert st.capture_geometry is geo
    for name in ("world_points", "camera_positions", "light_positions", "light_intensities",
                 "light_axes"):
        assert np.array_equal(getattr(st, name), getattr(geo, name)), name
    assert st.pixel_size == geo.pixel_size and st.falloff_exponent == 2.0
    # the positional constructor of the seven fields still works and means the same
    old = AlignedStack(st.intensities, st.valid, geo.world_points, geo.camera_positions,
                       geo.light_positions, geo.light_intensities, geo.pixel_size, geo.light_axes,
                       geo.falloff_exponent, st.meta)
    assert np.array_equal(old.geometry().irradiance, st.geometry().irradiance)
    # replace() of a geometry field updates the held geometry
    moved = dataclasses.replace(st, world_points=st.world_points + np.float32(1e-3))
    assert np.allclose(moved.world_points, st.world_points + 1e-3)
    assert moved.capture_geometry.camera_positions is geo.camera_positions
    # sub-stacks share the geometry's methods
    assert photo_subset(st, [1]).capture_geometry.n_photos == 1
    assert crop_stack(st, slice(0, 1), slice(0, 2)).capture_geometry.shape == (1, 2)
    assert pixel_sample(st, np.array([0, 1]), np.array([3, 0])).shape == (1, 2)
    with pytest.raises(UvbrdfError, match="camera_positions"):
        AlignedStack(st.intensities[:2], st.valid[:2], capture_geometry=geo)
    with pytest.raises(UvbrdfError, match="missing"):
        AlignedStack(st.intensities, st.valid, geo.world_points)
    # on disk: the keys of the files written before the geometry was one object
    p = st.save(tmp_path / "s.npz")
    back = AlignedStack.load(p)
    for name in GEOMETRY_FIELDS:
        assert np.array_equal(getattr(back, name), getattr(st, name)), name
    with np.load(p) as z:
        assert sorted(z.files) == sorted(["format", "intensities", "valid", "meta",
                                          *GEOMETRY_FIELDS])
    old_file = save_npz(tmp_path / "old.npz", {"intensities": st.intensities, "valid": st.valid,
                                               **geo.to_arrays(), "meta": np.array(json.dumps({}))},
                        fmt=STACK_FORMAT)
    assert np.array_equal(AlignedStack.load(old_file).geometry().irradiance,
                          st.geometry().irradiance)


def test_result_holds_the_scaled_geometry(tmp_path) -> None:
    geo = _geometry()
    scale = np.array([2.0, 1.5, 0.5])
    res = _result(geo.with_flash_scale(scale))
    assert np.array_equal(res.light_intensities, geo.light_intensities * scale)
    assert res.flash_scale.tolist() == scale.tolist()
    # photo q of the stack's geometry, rendered with the result's flash scale, is its own photo
    assert np.array_equal(res.render_photo(1, geo), res.render_photo(1))
    assert np.array_equal(res.render_photo(1, res.capture_geometry), res.render_photo(1))
    by_hand = res.render(geo.camera_positions[1], geo.light_positions[1],
                         geo.light_intensities[1] * scale, geo.light_axes[1], 2.0)
    assert np.array_equal(res.render_photo(1), by_hand)
    with pytest.raises(UvbrdfError, match="out of range"):
        res.render_photo(3)
    # replace() keeps the geometry, or updates one of its fields
    r2 = dataclasses.replace(res, normals=res.normals * 1)
    assert r2.capture_geometry is res.capture_geometry
    r3 = dataclasses.replace(res, light_intensities=np.ones((3, 3)))
    assert r3.light_intensities.tolist() == np.ones((3, 3)).tolist()
    # on disk the scale is in meta (as reconstruct() has always written it), the keys unchanged
    back = Reconstruction.load(res.save(tmp_path / "r"))
    assert back.meta["flash_scale"] == scale.tolist() and "flash_scale" not in res.meta
    assert np.array_equal(back.flash_scale, scale)
    assert np.array_equal(back.light_intensities, res.light_intensities)
    assert np.array_equal(back.render_photo(0), res.render_photo(0))
    assert np.array_equal(back.render_photo(2, geo), res.render_photo(2))
    # a file without the scale in meta renders its own photos the same
    old = dict(normals=res.normals, abundances=res.abundances,
               exemplar_names=np.array(json.dumps(res.exemplar_names)),
               exemplar_table=res.exemplar_table, grid=np.array(res.grid.shape),
               residual=res.residual, coverage=res.coverage, coverage_edges=res.coverage_edges,
               normal_uncertainty=res.normal_uncertainty, valid_count=res.valid_count,
               meta=np.array(json.dumps({})), **res.capture_geometry.to_arrays())
    old_res = Reconstruction.load(save_npz(tmp_path / "old.npz", old, fmt=RESULT_FORMAT))
    assert np.array_equal(old_res.render_photo(2), res.render_photo(2))
