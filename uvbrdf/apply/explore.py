"""Look inside a reconstruction: one pixel's observations against its fit, and a movable light.

What a reader of Sec. 4 wants to see of a result: at a pixel, the photos' intensities turned
back into BRDF values (divided by the shading :math:`E_q a_q/r^2\\,\\mathbf n\\cdot\\mathbf l` at
the estimated normal) against :math:`\\theta_h`, beside the fitted univariate slice
:math:`\\hat D\\hat{\\mathbf c}_p` and the abundances that make it; and the sample relit by a
light the user moves. :func:`pixel_observations` and :func:`relit_srgb` compute, the two
figure functions draw, and :func:`explorer` wires them to ipywidgets sliders for JupyterLab
(the ``notebooks`` extra).
"""

from __future__ import annotations

import importlib.util
import os
from typing import TYPE_CHECKING, Any

import numpy as np
from numpy.typing import ArrayLike, NDArray

from uvbrdf.capture.stack import AlignedStack, crop_stack
from uvbrdf.common.colour import linear_to_srgb8
from uvbrdf.errors import UvbrdfError
from uvbrdf.svbrdf.result import Reconstruction

if TYPE_CHECKING:
    from ipywidgets import VBox
    from matplotlib.figure import Figure

__all__ = ["pixel_observations", "pixel_figure", "relit_srgb", "explorer", "notebook_backend",
           "surface_view", "surface_stills", "SURFACE_VIEWS"]

#: the four still views of :func:`surface_stills`: name -> (azimuth, elevation) in degrees added to
#: pyvista's isometric view (the sample turned by 90 degrees between the first three)
SURFACE_VIEWS: dict[str, tuple[float, float]] = {
    "front": (-120.0, 25.0), "right": (-30.0, 25.0), "back": (60.0, 25.0),
    "left, from higher up": (150.0, 45.0)}


def pixel_observations(stack: AlignedStack, result: Reconstruction, row: int, col: int,
                       n_fit: int = 200) -> dict[str, NDArray]:
    """The BRDF values one pixel's photos measured, and the fitted slice, against theta_h.

    Parameters
    ----------
    stack : AlignedStack
        The photos the reconstruction was fitted to.
    result : Reconstruction
    row, col : int
        The pixel.
    n_fit : int
        Points of the fitted curve, from 0 to the largest observed theta_h.

    Returns
    -------
    dict
        ``theta_h`` (Q,) radians, ``rho`` (Q, 3) measured BRDF values (1/sr, the intensity
        divided by the shading at the estimated normal), ``valid`` (Q,), ``fit_theta_h``
        (n_fit,), ``fit_rho`` (n_fit, 3) the fitted univariate slice, ``abundances`` (K, 3).

    Examples
    --------
    >>> from uvbrdf.library.core import load_library
    >>> from uvbrdf.capture.simulator.scene import make_scene
    >>> from uvbrdf.capture.simulator.simulate import simulate_rectified_stack
    >>> from uvbrdf.svbrdf.pipeline import reconstruct
    >>> lib = load_library("synthetic", "coarse", progress=False)
    >>> scene = make_scene("flat", lib, size_mm=10, resolution=8, seed=0,
    ...                    materials=["synth-red-phenolic"])
    >>> st, _ = simulate_rectified_stack(lib, scene, n_photos=20, noise=0.0, seed=0)
    >>> rec = reconstruct(st, lib, regularization=0.0, k=3, progress=False)
    >>> obs = pixel_observations(st, rec, 3, 4)
    >>> obs["rho"].shape, obs["fit_rho"].shape
    ((20, 3), (200, 3))
    """
    h, w = stack.shape
    if not (0 <= row < h and 0 <= col < w):
        raise UvbrdfError(f"pixel_observations: pixel ({row}, {col}) is outside the "
                          f"{h} x {w} stack")
    one = crop_stack(stack, slice(row, row + 1), slice(col, col + 1))
    g = one.geometry()
    n = np.asarray(result.normals[row, col], np.float64)
    l_, v_ = g.light_dirs[:, 0, 0], g.view_dirs[:, 0, 0]
    hv = (l_ + v_) / np.linalg.norm(l_ + v_, axis=-1, keepdims=True)
    theta_h = np.arccos(np.clip(hv @ n, -1.0, 1.0))
    shade = g.irradiance[:, 0, 0] * np.clip(l_ @ n, 1e-6, None)[:, None]
    rho = one.intensities[:, 0, 0] / shade
    valid = one.valid[:, 0, 0] & (l_ @ n > 0)
    fit_th = np.linspace(0.0, float(theta_h[valid].max()) if valid.any() else np.pi / 3, n_fit)
    fit = result.brdf_at(row, col).univariate(fit_th)
    return {"theta_h": theta_h, "rho": rho, "valid": valid, "fit_theta_h": fit_th,
            "fit_rho": np.asarray(fit), "abundances": np.asarray(result.abundances[row, col])}


def pixel_figure(stack: AlignedStack, result: Reconstruction, row: int, col: int,
                 fig: Figure | None = None) -> Figure:
    """Two panels for one pixel: measured BRDF values and the fitted slice against theta_h
    (log scale, per channel), and its abundances per exemplar. Returns the matplotlib figure."""
    import matplotlib.pyplot as plt

    obs = pixel_observations(stack, result, row, col)
    if fig is None:
        fig = plt.figure(figsize=(10, 3.2))
    fig.clf()
    a0, a1 = fig.subplots(1, 2, gridspec_kw={"width_ratios": [1.4, 1]})
    ok = obs["valid"]
    for c, col_ in enumerate("rgb"):
        a0.semilogy(np.degrees(obs["theta_h"][ok]), np.maximum(obs["rho"][ok, c], 1e-6), ".",
                    color=col_, ms=4, label=f"photos ({col_.upper()})" if c == 0 else None)
        a0.semilogy(np.degrees(obs["fit_theta_h"]), np.maximum(obs["fit_rho"][:, c], 1e-6), "-",
                    color=col_, lw=1.2, label="fitted slice" if c == 0 else None)
    a0.set_xlabel(r"$\theta_h$ (deg)")
    a0.set_ylabel(r"$\rho$ (1/sr)")
    a0.set_title(f"pixel (row {row}, column {col}): {int(ok.sum())} photos", fontsize=9)
    a0.legend(fontsize=7)
    ab = obs["abundances"]
    names = [n.removeprefix("synth-") for n in result.exemplar_names]
    x = np.arange(len(names))
    for c, col_ in enumerate("rgb"):
        a1.bar(x + (c - 1) * 0.27, ab[:, c], width=0.27, color=col_)
    a1.set_xticks(x, names, rotation=60, ha="right", fontsize=7)
    a1.set_ylabel("abundance")
    a1.set_title("abundances (R, G, B)", fontsize=9)
    fig.tight_layout()
    return fig


def relit_srgb(result: Reconstruction, light_position: ArrayLike,
               camera_position: ArrayLike = (0.0, 0.0, 0.3), exposure: float | None = None
               ) -> NDArray[np.uint8]:
    """The sample relit by an isotropic point light (metres, sample frame), as 8-bit sRGB.

    ``exposure`` scales the linear image before the sRGB curve (default: its 99th percentile
    maps to white).

    Examples
    --------
    >>> # relit_srgb(rec, [0.05, 0.0, 0.2]).shape == (*rec.shape, 3)
    """
    img = np.asarray(result.render(camera_position, light_position), np.float64)
    if exposure is None:
        top = float(np.percentile(img, 99))
        exposure = 1.0 / top if top > 0 else 1.0
    return linear_to_srgb8(img * exposure)


def explorer(stack: AlignedStack, result: Reconstruction) -> VBox:
    """An ipywidgets panel: sliders pick a pixel (its :func:`pixel_figure`) and move a light
    (the relit sample, :func:`relit_srgb`). Needs ipywidgets (``pip install uvbrdf[notebooks]``)
    and a live kernel; in a saved notebook only the last drawn state remains."""
    try:
        import ipywidgets as W
    except ImportError as e:  # pragma: no cover - depends on the environment
        raise UvbrdfError("explorer: needs ipywidgets; install the notebooks extra "
                          "(pip install 'uvbrdf[notebooks]')") from e
    import matplotlib.pyplot as plt
    from IPython.display import display

    h, w = result.shape
    half = 0.5 * result.pixel_size * max(h, w)
    row = W.IntSlider(value=h // 2, min=0, max=h - 1, description="row")
    col = W.IntSlider(value=w // 2, min=0, max=w - 1, description="column")
    lx = W.FloatSlider(value=0.0, min=-0.3, max=0.3, step=0.005, description="light x (m)")
    ly = W.FloatSlider(value=0.05, min=-0.3, max=0.3, step=0.005, description="light y (m)")
    lz = W.FloatSlider(value=0.25, min=0.05, max=0.6, step=0.005, description="light z (m)")
    out_px, out_light = W.Output(), W.Output()

    def draw_pixel(*_: Any) -> None:
        with out_px:
            out_px.clear_output(wait=True)
            fig = pixel_figure(stack, result, row.value, col.value)
            display(fig)
            plt.close(fig)

    def draw_light(*_: Any) -> None:
        with out_light:
            out_light.clear_output(wait=True)
            fig, ax = plt.subplots(figsize=(4, 4))
            ax.imshow(relit_srgb(result, (lx.value, ly.value, lz.value)),
                      extent=(-half * 1e3, half * 1e3, half * 1e3, -half * 1e3))
            ax.plot(col.value * result.pixel_size * 1e3 - half * 1e3,
                    row.value * result.pixel_size * 1e3 - half * 1e3, "c+", ms=12)
            ax.set_xlabel("x (mm)")
            ax.set_ylabel("y (mm)")
            ax.set_title("relit (cross: the picked pixel)", fontsize=9)
            display(fig)
            plt.close(fig)

    for s_ in (row, col):
        s_.observe(draw_pixel, names="value")
        s_.observe(draw_light, names="value")
    for s_ in (lx, ly, lz):
        s_.observe(draw_light, names="value")
    draw_pixel()
    draw_light()
    return W.VBox([W.HBox([row, col]), out_px, W.HBox([lx, ly, lz]), out_light])


def notebook_backend() -> str:
    """pyvista's notebook backend for this session: ``"static"`` (a PNG kept in the saved
    notebook) when rendering off screen (``PYVISTA_OFF_SCREEN=true``, as in CI and ``make``) or
    when trame is not installed, else ``"trame"`` (an interactive view served by the kernel).
    ``UVBRDF_PYVISTA_BACKEND`` overrides.

    Examples
    --------
    >>> notebook_backend() in ("static", "trame", "html", "client", "server")
    True
    """
    forced = os.environ.get("UVBRDF_PYVISTA_BACKEND")
    if forced:
        return forced
    if os.environ.get("PYVISTA_OFF_SCREEN", "").lower() in ("1", "true", "yes"):
        return "static"
    return "trame" if importlib.util.find_spec("trame") is not None else "static"


def surface_view(result: Reconstruction, height: ArrayLike, z_scale: float = 8.0,
                 backend: str | None = None, window_size: tuple[int, int] = (700, 450)) -> Any:
    """Show the textured 3-D surface in a notebook with pyvista (Sec. 5.1).

    Interactive (rotate, zoom) with the ``trame`` backend in JupyterLab, a static picture
    otherwise (:func:`notebook_backend` chooses). ``height`` in metres, from
    :func:`uvbrdf.surface.mesh.surface_from_reconstruction`; the relief is drawn ``z_scale``
    times exaggerated.
    """
    if not os.environ.get("DISPLAY"):
        os.environ.setdefault("VTK_DEFAULT_OPENGL_WINDOW", "vtkEGLRenderWindow")
    import pyvista as pv

    from uvbrdf.surface.mesh import surface_mesh

    mesh = surface_mesh(result, np.asarray(height, np.float64))
    mesh.points[:, 2] *= z_scale
    backend = backend or notebook_backend()
    pl = pv.Plotter(window_size=list(window_size), off_screen=backend == "static")
    rgb = "rgb" in mesh.point_data
    pl.add_mesh(mesh, scalars="rgb" if rgb else None, rgb=rgb, smooth_shading=True)
    pl.view_isometric()
    pl.camera.elevation = 25
    pl.add_text(f"relief x{z_scale:g}", font_size=9)
    return pl.show(jupyter_backend=backend, return_viewer=backend != "static")


def surface_stills(result: Reconstruction, height: ArrayLike, z_scale: float = 8.0,
                   window_size: tuple[int, int] = (360, 270)) -> Any:
    """A matplotlib figure of the textured surface from the four sides of :data:`SURFACE_VIEWS`
    (off-screen pictures, :func:`uvbrdf.surface.mesh.surface_image`): the still counterpart of
    :func:`surface_view` where a notebook is read without a kernel (Sec. 5.1, Fig. 5c).
    """
    import matplotlib.pyplot as plt

    from uvbrdf.surface.mesh import surface_image

    fig, ax = plt.subplots(1, len(SURFACE_VIEWS), figsize=(12, 2.6))
    for a, (name, (az, el)) in zip(ax, SURFACE_VIEWS.items(), strict=True):
        img = surface_image(result, np.asarray(height, np.float64), z_scale=z_scale,
                            window_size=window_size, azimuth=az, elevation=el)
        a.imshow(img[15:-15, 30:-30])
        a.set_title(f"{name} (relief x{z_scale:g})", fontsize=8)
        a.axis("off")
    fig.tight_layout()
    return fig
