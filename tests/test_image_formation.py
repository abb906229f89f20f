"""One image-formation model: the stack, shading and the compiled kernel agree with it."""

from __future__ import annotations

import numpy as np
import pytest
from test_normal_search import _toy_bank

from uvbrdf.capture.image_formation import (
    angular_falloff,
    flash_falloff,
    light_view_geometry,
    shaded_intensity,
)
from uvbrdf.capture.shading import geometry_at, local_angles, shade
from uvbrdf.capture.stack import AlignedStack
from uvbrdf.svbrdf.kernel import design_at, pixel_photo_data
from uvbrdf.svbrdf.search import slice_bank


def _capture(q: int = 12, h: int = 3, w: int = 4, seed: int = 0, falloff: float = 2.0):
    """A small hand-held capture: cameras 20-35 cm above, flash 1 cm off, axes tilted."""
    rng = np.random.default_rng(seed)
    cam = np.stack([rng.uniform(-0.1, 0.1, q), rng.uniform(-0.1, 0.1, q),
                    rng.uniform(0.2, 0.35, q)], -1)
    lig = cam + [0.01, 0.0, 0.0]
    look = np.stack([rng.uniform(-0.01, 0.01, q), rng.uniform(-0.01, 0.01, q), np.zeros(q)], -1)
    axes = look - cam
    axes /= np.linalg.norm(axes, axis=1, keepdims=True)
    e = rng.uniform(0.5, 2.0, (q, 3))
    yy, xx = np.mgrid[0:h, 0:w] * 2e-3
    pts = np.stack([xx - xx.mean(), yy - yy.mean(), np.zeros_like(xx)], -1)
    stack = AlignedStack(rng.uniform(0.1, 1.0, (q, h, w, 3)), np.ones((q, h, w), bool), pts,
                         cam, lig, e, 2e-3, axes, falloff)
    return stack


def test_irradiance_formula_by_hand() -> None:
    # a flash 0.5 m above the point, axis tilted by 30 deg: E cos^2(30 deg) / 0.25
    ax = [[0.0, -np.sin(np.pi / 6), -np.cos(np.pi / 6)]]
    g = light_view_geometry(np.zeros((1, 3)), [[0, 0, 0.5]], [[0, 0, 0.5]], [[1.0, 2.0, 3.0]],
                            ax, 2.0)
    expect = np.array([1.0, 2.0, 3.0]) * np.cos(np.pi / 6) ** 2 / 0.25
    np.testing.assert_allclose(g.irradiance[0, 0], expect, rtol=1e-6)
    np.testing.assert_allclose(g.light_dirs[0, 0], [0, 0, 1])
    # behind the flash: no light; k = 0: isotropic
    assert float(flash_falloff(np.array([[0.0, 0.0, 1.0]]), [[0.0, 0.0, 1.0]], 2.0)[0]) == 0.0
    assert angular_falloff(np.array([0.3]), 0.0).tolist() == [1.0]
    # shading: facing away from the camera or the light is black
    out = shaded_intensity(np.ones((2, 1, 3)), np.ones((2, 1, 3)), np.array([[0.5], [0.5]]),
                           np.array([[0.2], [-0.2]]))
    assert out[0, 0, 0] == np.float32(0.5) and out[1, 0, 0] == 0.0


def test_stack_and_shading_use_the_one_model() -> None:
    stack = _capture()
    ref = light_view_geometry(stack.world_points, stack.camera_positions, stack.light_positions,
                              stack.light_intensities, stack.light_axes, stack.falloff_exponent)
    g = stack.geometry()
    for name in ("light_dirs", "view_dirs", "light_dist", "view_dist", "irradiance"):
        assert np.array_equal(getattr(g, name), getattr(ref, name)), name
    g2 = geometry_at(stack.world_points, stack.camera_positions, stack.light_positions,
                     stack.light_intensities, stack.light_axes, stack.falloff_exponent)
    np.testing.assert_allclose(g2.irradiance, ref.irradiance, rtol=1e-6)
    # shade() is irradiance x BRDF x cosine for a Lambertian table
    gr, table = _toy_bank()
    n = np.tile([0.0, 0.0, 1.0], stack.shape + (1,))
    img = shade(table[:1], gr, n, np.ones(stack.shape + (1,)), g.light_dirs, g.view_dirs,
                g.irradiance)
    cos_i = np.einsum("hwx,qhwx->qhw", n, g.light_dirs)
    cos_o = np.einsum("hwx,qhwx->qhw", n, g.view_dirs)
    rho = np.broadcast_to(np.array([0.6, 0.4, 0.3], np.float32) / np.pi, img.shape)
    np.testing.assert_allclose(img, shaded_intensity(g.irradiance, rho, cos_i, cos_o), rtol=1e-5)


@pytest.mark.parametrize("falloff", [0.0, 2.0, 3.5])
def test_compiled_geometry_matches_the_model(falloff: float) -> None:
    stack = _capture(falloff=falloff, seed=int(falloff * 10))
    q = stack.n_photos
    pts = np.ascontiguousarray(stack.world_points.reshape(-1, 3), dtype=np.float64)
    n_p = pts.shape[0]
    inten = np.ascontiguousarray(stack.intensities.reshape(q, n_p, 3))
    vmask = np.ascontiguousarray(stack.valid.reshape(q, n_p))
    half, light, view, irr, obs = (np.empty((n_p, q, 3), np.float32) for _ in range(5))
    td, wv = np.empty((n_p, q), np.float32), np.empty((n_p, q), np.float32)
    energy, td_mean = np.empty(n_p), np.empty(n_p, np.float32)
    pixel_photo_data(pts, stack.light_positions, stack.camera_positions, stack.light_axes,
                     stack.light_intensities, float(stack.falloff_exponent), inten, vmask, half,
                     light, view, td, irr, obs, wv, energy, td_mean)
    ref = light_view_geometry(pts, stack.camera_positions, stack.light_positions,
                              stack.light_intensities, stack.light_axes, stack.falloff_exponent)
    np.testing.assert_allclose(np.moveaxis(irr, 0, 1), ref.irradiance, rtol=2e-6)
    np.testing.assert_allclose(np.moveaxis(light, 0, 1), ref.light_dirs, atol=1e-7)
    np.testing.assert_allclose(np.moveaxis(view, 0, 1), ref.view_dirs, atol=1e-7)
    _, td_ref, _ = local_angles(np.array([0.0, 0.0, 1.0]), ref.light_dirs, ref.view_dirs)
    np.testing.assert_allclose(np.moveaxis(td, 0, 1), td_ref, atol=1e-6)


def test_compiled_design_matches_the_model() -> None:
    """The kernel's B (Eq. 5: irradiance x exemplar slice x cosine) against the model with the
    same exemplar slices (the bank's own bilinear lookup), at tilted normals."""
    stack = _capture(q=20, seed=5)
    gr, table = _toy_bank()
    ref = light_view_geometry(stack.world_points.reshape(-1, 3), stack.camera_positions,
                              stack.light_positions, stack.light_intensities, stack.light_axes,
                              stack.falloff_exponent)
    light = np.ascontiguousarray(np.moveaxis(ref.light_dirs, 0, 1))      # (P, Q, 3)
    view = np.ascontiguousarray(np.moveaxis(ref.view_dirs, 0, 1))
    irr = np.ascontiguousarray(np.moveaxis(ref.irradiance, 0, 1))
    hv = light + view
    half = (hv / np.linalg.norm(hv, axis=-1, keepdims=True)).astype(np.float32)
    d = light - view
    td = np.arctan2(np.linalg.norm(d, axis=-1), np.linalg.norm(hv, axis=-1)).astype(np.float32)
    bank = slice_bank(table, gr, float(td.max()))
    rng = np.random.default_rng(1)
    p = light.shape[0]
    tilt, az = rng.uniform(0, 0.3, p), rng.uniform(0, 2 * np.pi, p)
    n = np.stack([np.sin(tilt) * np.cos(az), np.sin(tilt) * np.sin(az), np.cos(tilt)],
                 -1).astype(np.float32)
    out = np.empty((p, stack.n_photos, bank.n_exemplars, 3), np.float32)
    design_at(n, half, light, view, td, irr, bank.hjkc(), gr.n_theta_d, out)
    cos_i = np.einsum("px,pqx->pq", n, light)
    cos_o = np.einsum("px,pqx->pq", n, view)
    th = np.arccos(np.clip(np.einsum("px,pqx->pq", n, half), -1, 1))
    rho = bank.eval(th, td)                                              # (P, Q, K, 3)
    model = np.stack([shaded_intensity(irr, rho[:, :, k], cos_i, cos_o)
                      for k in range(bank.n_exemplars)], axis=2)
    scale = float(np.abs(model).max())
    assert scale > 0
    np.testing.assert_allclose(out, model, rtol=1e-4, atol=1e-6 * scale)


def test_render_point_light_is_the_geometry_times_the_shading() -> None:
    from uvbrdf.capture.image_formation import (
        light_view_geometry,
        render_point_light,
        shaded_intensity,
    )

    rng = np.random.default_rng(0)
    pts = np.c_[rng.uniform(-0.05, 0.05, (40, 2)), np.zeros(40)]
    n = rng.normal([0, 0, 1], 0.2, (40, 3))
    n /= np.linalg.norm(n, axis=1, keepdims=True)
    cam, light, axis = [0.02, 0.0, 0.2], [0.03, 0.01, 0.2], [0.1, 0.0, -1.0]
    axis = np.array(axis) / np.linalg.norm(axis)

    def brdf(ld, vd):  # type: ignore[no-untyped-def]
        return np.full(ld.shape, 0.3) + 0.1 * ld[..., :1] * vd

    img = render_point_light(pts, n, cam, light, brdf, [1.0, 0.5, 2.0], axis, 2.0)
    g = light_view_geometry(pts, [cam], [light], [[1.0, 0.5, 2.0]], [axis], 2.0)
    ref = shaded_intensity(g.irradiance, brdf(g.light_dirs.astype(float),
                                              g.view_dirs.astype(float)),
                           np.sum(n * g.light_dirs, -1), np.sum(n * g.view_dirs, -1))[0]
    assert img.dtype == np.float32
    np.testing.assert_allclose(img, ref, rtol=2e-6, atol=1e-12)
    back = render_point_light(pts, -n, cam, light, brdf)
    assert np.all(back == 0)                                     # facing away: black


def test_valid_mask_has_one_definition() -> None:
    from uvbrdf.capture.image_formation import VALIDITY, saturated_mask, valid_mask

    im = np.array([[0.5, 0.5, 0.5], [0.2, VALIDITY.saturation, 0.2], [1e-4, 1e-4, 1e-4],
                   [0.1, 0.1, 0.1]])
    assert valid_mask(im).tolist() == [True, False, False, True]
    assert saturated_mask(im).tolist() == [False, True, False, False]
    assert valid_mask(im, saturated=[False, False, False, True]).tolist() == [
        True, True, False, False]
    assert valid_mask(im, saturation=0.4, dark_threshold=0.0).tolist() == [
        False, False, True, True]
