"""AlignedStack: validation, geometry and save/load."""

from __future__ import annotations

import numpy as np
import pytest

from uvbrdf.capture.stack import AlignedStack
from uvbrdf.errors import UvbrdfError


def _stack(q: int = 3, h: int = 4, w: int = 5) -> AlignedStack:
    rng = np.random.default_rng(1)
    yy, xx = np.mgrid[0:h, 0:w] * 1e-3
    pts = np.stack([xx, yy, np.zeros_like(xx)], -1)
    cams = np.c_[rng.uniform(-0.05, 0.05, (q, 2)), np.full(q, 0.3)]
    return AlignedStack(rng.random((q, h, w, 3)), rng.random((q, h, w)) > 0.2, pts, cams,
                        cams + [0.01, 0, 0], np.full((q, 3), 2.0), 1e-3, falloff_exponent=2.0,
                        meta={"photos": [f"{i}.png" for i in range(q)]})


def test_save_load_round_trip(tmp_path) -> None:
    s = _stack()
    p = s.save(tmp_path / "stack.npz")
    t = AlignedStack.load(p)
    for name in ("intensities", "valid", "world_points", "camera_positions", "light_positions",
                 "light_intensities", "light_axes"):
        np.testing.assert_array_equal(getattr(s, name), getattr(t, name))
    assert t.meta == s.meta and t.pixel_size == s.pixel_size and t.falloff_exponent == 2.0
    assert not list(tmp_path.glob("*.partial*"))


def test_geometry_irradiance_inverse_square() -> None:
    s = _stack()
    g = s.geometry()
    p = s.world_points[1, 2]
    d = np.linalg.norm(s.light_positions[0] - p)
    np.testing.assert_allclose(g.light_dist[0, 1, 2], d, rtol=1e-6)
    ldir = (s.light_positions[0] - p) / d
    cos_a = ldir[2]  # axis is -z
    np.testing.assert_allclose(g.irradiance[0, 1, 2], 2.0 * cos_a**2 / d**2, rtol=1e-5)
    np.testing.assert_allclose(np.linalg.norm(g.view_dirs, axis=-1), 1, rtol=1e-6)


@pytest.mark.parametrize("field,bad", [("valid", np.ones((2, 4, 5), bool)),
                                       ("camera_positions", np.zeros((3, 2))),
                                       ("world_points", np.full((4, 5, 3), np.nan))])
def test_bad_fields_are_named(field: str, bad: np.ndarray) -> None:
    s = _stack()
    kw = {k: getattr(s, k) for k in ("intensities", "valid", "world_points", "camera_positions",
                                     "light_positions", "light_intensities", "pixel_size")}
    kw[field] = bad
    with pytest.raises(UvbrdfError, match=field):
        AlignedStack(**kw)


def test_empty_stack_and_bad_file(tmp_path) -> None:
    with pytest.raises(UvbrdfError, match="no photos"):
        AlignedStack(np.zeros((0, 2, 2, 3)), np.zeros((0, 2, 2), bool), np.zeros((2, 2, 3)),
                     np.zeros((0, 3)), np.zeros((0, 3)), np.zeros((0, 3)), 1e-3)
    bad = tmp_path / "x.npz"
    bad.write_bytes(b"not a zip")
    with pytest.raises(UvbrdfError, match="x.npz"):
        AlignedStack.load(bad)
    with pytest.raises(UvbrdfError, match="no such"):
        AlignedStack.load(tmp_path / "missing.npz")
