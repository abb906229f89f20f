"""Sphere rendering, the library figure and the `uvbrdf library` command."""

from __future__ import annotations

import numpy as np
import pytest

from uvbrdf.brdf.grid import Grid
from uvbrdf.brdf.models import BlinnPhong, Lambert
from uvbrdf.brdf.render import render_sphere, sphere_normals
from uvbrdf.brdf.tabulated import TabulatedBRDF
from uvbrdf.cli.main import main
from uvbrdf.errors import UvbrdfError


def test_lambert_sphere_is_the_cosine_law():
    rho = np.array([0.8, 0.5, 0.2])
    img = render_sphere(Lambert(albedo=rho), size=64)
    n, m = sphere_normals(64)
    expect = rho / np.pi * n[..., 2:3]
    assert img.shape == (64, 64, 3) and img.dtype == np.float32
    assert np.allclose(img[m], expect[m], rtol=1e-6, atol=1e-7)
    assert np.all(img[~m] == 0)


def test_lambert_sphere_under_an_oblique_light():
    light = np.array([0.6, 0.0, 0.8])
    img = render_sphere(Lambert(albedo=np.pi).eval, size=48, light_dir=light, exposure=2.0)
    n, m = sphere_normals(48)
    expect = 2.0 * np.clip(n @ light, 0, None)
    assert np.allclose(img[m, 1], expect[m], atol=1e-6)
    # the lit side is on the right (+x): mean of right half > left half
    assert img[:, 24:, 0].mean() > 2 * img[:, :24, 0].mean()


def test_view_direction_rotates_the_visible_hemisphere():
    # collocated: a Lambertian sphere seen from any direction is the same cosine image
    a = render_sphere(Lambert(albedo=1.0), size=32)
    b = render_sphere(Lambert(albedo=1.0), size=32, view_dir=(1.0, 1.0, 0.5))
    assert np.allclose(a, b, atol=1e-6)


def test_highlight_sits_where_the_normal_is_the_half_vector():
    light = np.array([0.0, np.sin(0.6), np.cos(0.6)])
    img = render_sphere(BlinnPhong(rho_d=0.0, rho_s=1.0, n=2000.0), size=101, light_dir=light)
    n, _ = sphere_normals(101)
    iy, ix = np.unravel_index(np.argmax(img[..., 0]), img.shape[:2])
    h = (light + [0, 0, 1]) / np.linalg.norm(light + [0, 0, 1])
    assert np.degrees(np.arccos(np.clip(n[iy, ix] @ h, -1, 1))) < 2.0


def test_tabulated_brdf_renders_like_its_function():
    g = Grid(90, 8, 8)
    lam = TabulatedBRDF(g, np.full((g.size, 3), 0.25))
    img = render_sphere(lam, size=32)
    n, m = sphere_normals(32)
    assert np.allclose(img[m, 2], 0.25 * n[m, 2], atol=1e-6)


def test_bad_arguments():
    with pytest.raises(UvbrdfError, match="size"):
        render_sphere(Lambert(), size=0)
    with pytest.raises(UvbrdfError, match="light_dir"):
        render_sphere(Lambert(), size=8, light_dir=(0, 0, 0))
    with pytest.raises(UvbrdfError, match="brdf_eval"):
        render_sphere(42, size=8)
    with pytest.raises(UvbrdfError, match="shape"):
        render_sphere(lambda wi, wo: np.ones(3), size=8)


def test_library_figure_and_cli(tmp_path, cache_dir):
    import matplotlib

    matplotlib.use("Agg")
    from uvbrdf.library.core import load_library
    from uvbrdf.library.figure import library_figure

    lib = load_library("synthetic", Grid(16, 8, 8), progress=False)
    fig = library_figure(lib, ["synth-gold-sharp", 5, "synth-red-velvet"], tmp_path / "f.png",
                         size=32)
    assert (tmp_path / "f.png").stat().st_size > 5000
    assert len(fig.axes) == 4
    import matplotlib.pyplot as plt

    plt.close(fig)
    assert main(["library", "synthetic", "--resolution", "16,8,8", "--out", str(tmp_path),
                 "--no-progress", "--materials", "synth-gold-sharp,synth-white-paint"]) == 0
    assert (tmp_path / "library_synthetic_16x8x8.png").is_file()
    assert main(["library", "synthetic", "--resolution", "x,y", "--out", str(tmp_path)]) == 2
