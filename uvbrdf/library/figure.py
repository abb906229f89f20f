"""The figure of a material library: univariate slices on a log scale and rendered spheres.

Hui et al. (2017), Sec. 3 / Fig. 2: what a collocated flash sees of each material -- its
univariate slice :math:`\rho(\theta_h, 0, 0)` -- beside a sphere rendered from its whole table
(:func:`uvbrdf.brdf.render.render_sphere`).
"""

from __future__ import annotations

import os
from collections.abc import Sequence
from pathlib import Path
from typing import TYPE_CHECKING

import numpy as np
from numpy.typing import ArrayLike

from uvbrdf.brdf.render import render_sphere, sphere_normals
from uvbrdf.common.colour import percentile_exposure, tonemap
from uvbrdf.errors import UvbrdfError
from uvbrdf.library.dictionary import Library

if TYPE_CHECKING:
    from matplotlib.figure import Figure

__all__ = ["library_figure"]


def library_figure(
    library: Library,
    names: Sequence[str | int] | None = None,
    path: str | os.PathLike[str] | None = None,
    size: int = 96,
    dpi: int = 80,
    light_dir: ArrayLike | None = None,
    exposure: float | str = np.pi,
) -> Figure:
    """Figure of a library: univariate slices on a log scale and rendered spheres.

    Top: :math:`\\rho(\\theta_h, 0, 0)` (the nodes ``(i, 0, 0)``, green channel) of the chosen
    materials against :math:`\\theta_h` in degrees, log scale. Below: one sphere per material
    under a collocated light (or ``light_dir``), rendered from its table with nearest-cell
    lookup, all with the same ``exposure`` (default :math:`\\pi`: a white Lambertian surface
    facing the light is white; highlights clip as in a photograph) or ``"auto"`` (each sphere's
    99th percentile -> white).

    Parameters
    ----------
    library : :class:`uvbrdf.library.core.Library`
    names : materials (names or indices); default up to 8 spread over the library.
    path : where to save the figure (PNG/PDF by suffix, written atomically); None: do not save.

    Returns
    -------
    matplotlib.figure.Figure

    Examples
    --------
    >>> import matplotlib.pyplot as plt
    >>> from uvbrdf.brdf.grid import Grid
    >>> from uvbrdf.brdf.models import Lambert
    >>> g = Grid(8, 4, 4)
    >>> grey = Lambert(albedo=(0.5, 0.5, 0.5)).eval_angles(*g.angles())
    >>> lib = Library(["grey"], grey[None], g, ["fabric+diffuse-paint"])
    >>> fig = library_figure(lib, size=16)
    >>> len(fig.axes), fig.axes[0].get_ylabel().endswith("(1/sr, green)")
    (2, True)
    >>> plt.close(fig)
    """
    import matplotlib.pyplot as plt

    if names is None:
        k = min(8, len(library))
        names = list(np.linspace(0, len(library) - 1, k).round().astype(int))
    idx = [library.index(n) for n in names]
    if not idx:
        raise UvbrdfError("library_figure: no materials to show")
    ncol = len(idx)
    fig = plt.figure(figsize=(max(6.0, 1.3 * ncol), 5.2), dpi=dpi)
    gs = fig.add_gridspec(2, ncol, height_ratios=[2.2, 1.0])
    ax = fig.add_subplot(gs[0, :])
    th = np.degrees(library.grid.theta_h_nodes())
    uni = library.univariate()
    cmap = plt.get_cmap("tab10")
    for j, i in enumerate(idx):
        y = uni[i, :, 1].astype(float)
        y = np.where(y > 0, y, np.nan)
        ax.semilogy(th, y, color=cmap(j % 10), lw=1.4, label=library.names[i])
    ax.set_xlabel(r"$\theta_h$ (deg), $\theta_d=\phi_d=0$")
    ax.set_ylabel(r"$\rho$ (1/sr, green)")
    ax.set_xlim(0, 90)
    top = np.nanmax(np.where(uni[idx, :, 1] > 0, uni[idx, :, 1], np.nan))
    if np.isfinite(top):
        ax.set_ylim(max(1e-4, top * 1e-7), top * 3.0)
    ax.grid(True, which="both", alpha=0.25)
    ax.legend(fontsize=7, ncol=2, loc="upper right")
    src = library.provenance.get("library", "")
    ax.set_title(f"univariate slices: {src} library, grid {library.grid.shape}", fontsize=9)
    for j, i in enumerate(idx):
        a = fig.add_subplot(gs[1, j])
        img = render_sphere(library.brdf(i).eval, size=size, light_dir=light_dir)
        _, mask = sphere_normals(size)
        e = percentile_exposure(img, 99.0, mask) if exposure == "auto" else float(exposure)
        a.imshow(tonemap(img, e))
        a.set_axis_off()
        a.set_title(library.names[i], fontsize=6, color=cmap(j % 10))
    fig.tight_layout()
    if path is not None:
        p = Path(path)
        p.parent.mkdir(parents=True, exist_ok=True)
        tmp = p.with_name(f".{p.stem}.tmp-{os.getpid()}{p.suffix}")
        try:
            fig.savefig(tmp, dpi=dpi)
            os.replace(tmp, p)
        finally:
            if tmp.exists():
                tmp.unlink()
    return fig
