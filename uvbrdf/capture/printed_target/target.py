r"""The printable calibration target: a sample window framed by four checkerboards.

Hui et al. (ICCV 2017), Sec. 4, "Acquisition setup and calibration": "For each view, we use the
four checker board patterns attached to the corners of the target to compute the homography. The
checker board patterns also allow us to compensate the lighting variations within each captured
image."  This module writes that target's printable files (:func:`write_target`: PDF at exact
physical size, PNG at print scale and the layout JSON); its geometry
(:class:`~uvbrdf.capture.printed_target.target_layout.TargetLayout`) is defined in
:mod:`~uvbrdf.capture.printed_target.target_layout` and its printed reflectance
(:func:`~uvbrdf.capture.printed_target.target_pattern.albedo_at`, used by the simulator to render
it analytically) in :mod:`~uvbrdf.capture.printed_target.target_pattern`.

World frame
-----------
The target plane is :math:`z = 0`; the origin is the centre of the sample window (which is also
the centre of the paper); :math:`x` runs along the paper width (left to right), :math:`y` along the
paper height (bottom to top) and :math:`+z` points out of the paper towards the camera.  Metres
in the code, millimetres in the JSON file and on the command line.

Boards
------
Two boards sit above the window (``TL`` at its left end, ``TR`` at its right end) and two below
(``BL``, ``BR``), separated from the window and from each other by at least one square of white
paper (the quiet zone the detector needs; the sample itself may be dark).  Each board has a
distinct inner-corner pattern ``(cols, rows)`` -- distinct as unordered pairs, so that a board is
identified by its pattern whatever the photo's rotation -- and ``cols + rows`` odd, so that the
board's outer corner squares differ in colour and a 180-degree rotation is distinguishable even
for a board seen alone.  Squares are indexed ``(a, b)`` with ``a = 0..cols`` from the left and
``b = 0..rows`` from the top; square ``(a, b)`` is black when ``a + b`` is even (every board's
top-left square is black).

Canonical corner order
----------------------
Inner corner ``(i, j)``, ``i = 0..cols-1`` along :math:`+x`, ``j = 0..rows-1`` along :math:`-y`
(top to bottom of the page), has index ``k = j * cols + i`` and world position
``(x_left + (i + 1) s, y_top - (j + 1) s, 0)``: rows then columns, starting at the top-left inner
corner as seen on the upright printed page.  This is also the order of ChArUco corner ids.

Printed reflectance
-------------------
Paper white ``0.85`` and ink black ``0.04`` (diffuse albedo, documented defaults stored in the
layout).  The window is outlined by a thin ink line just outside it (a guide for placing the
sample).  The printed files (:func:`write_target`) also carry a title, an orientation mark
(an arrow pointing to the top of the page, "TOP"), "print at 100 %" with a millimetre scale
bar to check the print with a ruler, and each board's id and pattern beside it
(:func:`render_annotations`); they lie outside :func:`annotation_keepout` (every board and the
window grown by 1.5 squares), so :func:`albedo_at`, which the detector, the lighting
compensation and the simulator rely on, does not model them.
"""

from __future__ import annotations

from pathlib import Path
from typing import Any

import numpy as np
from numpy.typing import NDArray

from uvbrdf.capture.printed_target.target_layout import OUTLINE_MM, PRINT_MARGIN_MM, TargetLayout
from uvbrdf.capture.printed_target.target_pattern import albedo_at, charuco_bitmap
from uvbrdf.common.colour import write_png
from uvbrdf.common.moved import moved_names
from uvbrdf.errors import UvbrdfError

__all__ = ["render_target", "render_annotations", "annotation_keepout", "write_target"]

#: names this module used to re-export, each now imported from where it is defined (a
#: DeprecationWarning on first use here; they go in the next release)
__getattr__ = moved_names(__name__, {
    **{n: f"uvbrdf.capture.printed_target.target_layout.{n}" for n in (
        "Board", "CHARUCO_DICTIONARY", "default_layout", "DEFAULT_PATTERNS", "layout_with",
        "PAPER_SIZES_MM", "TARGET_FORMAT", "validate_layout")},
    **{n: f"uvbrdf.capture.printed_target.target_pattern.{n}" for n in (
        "charuco_board", "inside_window", "white_points")},
})


#: Clearance (in squares) kept free of annotations around every board and around the window.
ANNOTATION_CLEARANCE_SQUARES = 1.5
_PT_MM = 25.4 / 72.0  # one typographic point in mm


def annotation_keepout(layout: TargetLayout) -> list[tuple[float, float, float, float]]:
    """Boxes ``(x_min, x_max, y_min, y_max)`` (metres) that annotations must not touch.

    Every board and the window (with its guide line), each grown by
    :data:`ANNOTATION_CLEARANCE_SQUARES` squares: the boards' quiet zones (which the detector
    and the ChArUco lighting points use) and the sample stay clear.

    Examples
    --------
    >>> from uvbrdf.capture.printed_target.target_layout import default_layout
    >>> boxes = annotation_keepout(default_layout())
    >>> len(boxes), [round(v * 1000, 1) for v in boxes[-1]]
    (5, [-60.9, 60.9, -60.9, 60.9])
    """
    c = ANNOTATION_CLEARANCE_SQUARES * max(b.square for b in layout.boards)
    out = [(x0 - c, x1 + c, y0 - c, y1 + c) for x0, x1, y0, y1 in
           (b.bounds() for b in layout.boards)]
    w, h = layout.window_size
    t = OUTLINE_MM / 1000.0 + c
    out.append((-w / 2 - t, w / 2 + t, -h / 2 - t, h / 2 + t))
    return out


def _scale_bar_mm(usable_mm: float) -> int:
    for n in (100, 50, 40, 30, 20, 10):
        if n <= usable_mm:
            return n
    return 0


def _annotations(layout: TargetLayout) -> list[dict[str, Any]]:
    """The printed annotations, in page millimetres (origin at the window centre, y up).

    Title and subtitle above the top boards; the orientation mark (an arrow with "TOP") at the
    top left; "print at 100 %" and a millimetre scale bar below the bottom boards (or, when
    there is no room there, upright along the left of the window); each board's
    id and pattern beside it, on the side away from the window.  An element whose free band is
    too small for it is left out.
    """
    mm = 1000.0
    pw, ph = (v * mm for v in layout.paper_size)
    m = PRINT_MARGIN_MM
    x0, x1, y0, y1 = (v * mm for v in layout.extent())
    c = ANNOTATION_CLEARANCE_SQUARES * max(b.square for b in layout.boards) * mm
    top = (y1 + c, ph / 2 - m)  # free band above the boards
    bottom = (-ph / 2 + m, y0 - c)  # and below them
    el: list[dict[str, Any]] = []
    w, h = (v * mm for v in layout.window_size)
    sq = layout.boards[0].square * mm
    band = top[1] - top[0]
    if band >= 8:
        arrow = min(band * 0.6, 14.0)
        ax0 = -pw / 2 + m + 2
        el.append({"kind": "arrow", "x": ax0 + arrow / 3, "y0": top[1] - arrow,
                   "y1": top[1] - 1, "w": arrow / 1.5})
        el.append({"kind": "text", "x": ax0 + arrow / 1.5 + 2, "y": top[1] - arrow / 2,
                   "s": "TOP", "size": min(10.0, arrow / 1.6 / _PT_MM), "ha": "left",
                   "va": "center", "weight": "bold"})
        t = min(16.0, 0.55 * band / 1.6 / _PT_MM)
        yc = (top[0] + top[1]) / 2
        el.append({"kind": "text", "x": 0.0, "y": yc + 0.15 * t * _PT_MM,
                   "s": "uvbrdf reflectance target", "size": t, "ha": "center",
                   "va": "bottom", "weight": "bold"})
        kind = "ChArUco (DICT_6X6_250)" if layout.is_charuco else "checkerboard"
        el.append({"kind": "text", "x": 0.0, "y": yc - 0.15 * t * _PT_MM,
                   "s": f"{layout.paper} | sample window {w:.0f} x {h:.0f} mm | {kind} "
                        f"squares {sq:g} mm", "size": 0.55 * t, "ha": "center", "va": "top"})
    band = bottom[1] - bottom[0]
    bar = _scale_bar_mm(min(pw - 2 * m - 20, 100.0))
    side = (-pw / 2 + m, x0 - c)  # free band left of the boards and the window
    if band >= 12 and bar:  # below the bottom boards
        t = min(9.0, 0.3 * band / 1.4 / _PT_MM)
        ytxt = bottom[1] - 1
        el.append({"kind": "text", "x": 0.0, "y": ytxt, "size": t, "ha": "center", "va": "top",
                   "weight": "bold",
                   "s": f"PRINT AT 100 % (actual size, no fit to page): the bar below must "
                        f"measure {bar} mm"})
        ybar = ytxt - 1.6 * t * _PT_MM - 4
        el.append({"kind": "scale", "x0": -bar / 2, "length": bar, "y": ybar,
                   "size": 0.8 * t, "vertical": False})
    elif side[1] - side[0] >= 12:  # else upright along the left of the window
        bar = _scale_bar_mm(h - 10)
        if bar:
            t = min(6.0, (side[1] - side[0]) / 6 / _PT_MM)
            xb = side[0] + 0.45 * (side[1] - side[0])
            el.append({"kind": "scale", "x0": xb, "length": bar, "y": -bar / 2,
                       "size": t, "vertical": True})
            el.append({"kind": "text", "x": xb + 4.5, "y": 0.0, "size": t, "ha": "left",
                       "va": "center", "weight": "bold", "rotation": 90,
                       "s": f"PRINT AT 100 % (no fit to page): this bar = {bar} mm"})
    for b in layout.boards:
        bx0, bx1, by0, by1 = (v * mm for v in b.bounds())
        left = (bx0 + bx1) / 2 < 0
        free = (bx0 - c) - (-pw / 2 + m) if left else (pw / 2 - m) - (bx1 + c)
        if free < 6:
            continue
        size = min(8.0, free / 4.5 / _PT_MM)
        el.append({"kind": "text", "x": bx0 - c if left else bx1 + c, "y": (by0 + by1) / 2,
                   "s": f"{b.id}\n{b.cols}x{b.rows}", "size": size,
                   "ha": "right" if left else "left", "va": "center", "weight": "bold"})
    return el


def _draw_annotations(ax: Any, layout: TargetLayout) -> None:
    """Draw :func:`_annotations` on a matplotlib axes in page millimetres."""
    from matplotlib.patches import Polygon, Rectangle

    for e in _annotations(layout):
        if e["kind"] == "text":
            ax.text(e["x"], e["y"], e["s"], ha=e["ha"], va=e["va"], fontsize=e["size"],
                    fontweight=e.get("weight", "normal"), color="black",
                    multialignment="center", linespacing=1.1, rotation=e.get("rotation", 0))
        elif e["kind"] == "arrow":
            x, y0, y1, w = e["x"], e["y0"], e["y1"], e["w"]
            head = (y1 - y0) * 0.45
            ax.add_patch(Polygon([(x - w / 2, y1 - head), (x, y1), (x + w / 2, y1 - head)],
                                 closed=True, facecolor="black", edgecolor="none"))
            ax.add_patch(Rectangle((x - w / 8, y0), w / 4, y1 - y0 - head, facecolor="black",
                                   edgecolor="none"))
        elif e["kind"] == "scale":
            n, lw = int(e["length"]), 0.2 / _PT_MM  # 0.2 mm lines, in points
            v = e["vertical"]

            def xy(a: float, b: float, e: dict[str, Any] = e, v: bool = v) -> tuple[float, float]:
                # a along the bar from its start, b across it (ticks on the +b side)
                return (e["x0"] + b, e["y"] + a) if v else (e["x0"] + a, e["y"] + b)

            p0, p1 = xy(0, -0.1), xy(n, 0.1)
            ax.add_patch(Rectangle(p0, p1[0] - p0[0], p1[1] - p0[1], facecolor="black",
                                   edgecolor="none"))
            for i in range(n + 1):
                tick = 3.0 if i % 10 == 0 else (2.0 if i % 5 == 0 else 1.2)
                (xa, ya), (xb, yb) = xy(i, 0), xy(i, tick)
                ax.plot([xa, xb], [ya, yb], color="black", linewidth=lw, solid_capstyle="butt")
                if i % 10 == 0:
                    tx, ty = xy(i, -0.8)
                    ax.text(tx, ty, f"{i}", ha="right" if v else "center",
                            va="center" if v else "top", fontsize=e["size"])
            tx, ty = xy(n + 2, 0)
            ax.text(tx, ty, "mm", ha="center" if v else "left", va="bottom" if v else "center",
                    fontsize=e["size"])


def render_annotations(layout: TargetLayout, dpi: float = 300.0) -> NDArray[np.uint8]:
    """The printed annotations alone, rasterised at print scale (255 = paper, 0 = ink).

    Same page raster as :func:`render_target` (row 0 at the top).  :func:`albedo_at` does not
    model them: they lie outside :func:`annotation_keepout`, so neither the board detector nor
    the lighting compensation nor the simulator's sample window sees them.

    Examples
    --------
    >>> from uvbrdf.capture.printed_target.target_layout import default_layout
    >>> lay = default_layout("A5")
    >>> img = render_annotations(lay, dpi=50)
    >>> img.shape == render_target(lay, dpi=50).shape, int(img.min()) < 128
    (True, True)
    """
    from matplotlib.backends.backend_agg import FigureCanvasAgg
    from matplotlib.figure import Figure

    pw, ph = layout.paper_size
    px = 0.0254 / dpi
    wpx, hpx = int(round(pw / px)), int(round(ph / px))
    fig = Figure(figsize=(wpx / dpi, hpx / dpi), dpi=dpi)
    canvas = FigureCanvasAgg(fig)
    ax = fig.add_axes((0, 0, 1, 1))
    ax.set_xlim(-pw / 2 * 1000, pw / 2 * 1000)
    ax.set_ylim(-ph / 2 * 1000, ph / 2 * 1000)
    ax.set_axis_off()
    _draw_annotations(ax, layout)
    canvas.draw()
    rgba = np.asarray(canvas.buffer_rgba())
    g = rgba[..., :3].mean(axis=-1)
    return np.round(g).astype(np.uint8)[:hpx, :wpx]


# -- printable files ---------------------------------------------------------------------------
def render_target(layout: TargetLayout, dpi: float = 300.0, supersample: int = 1) -> NDArray:
    """Rasterise the whole page at print scale.

    Parameters
    ----------
    layout : TargetLayout
    dpi : float
        Dots per inch; the image is ``paper_size / 25.4 mm * dpi`` pixels.
    supersample : int
        Sub-samples per pixel side (antialiasing).

    Returns
    -------
    (H, W) uint8
        255 = paper, 0 = ink (intermediate values at antialiased edges), row 0 at the top of the
        page.  The printed reflectance is ``black + (white - black) * image / 255``.

    Examples
    --------
    >>> from uvbrdf.capture.printed_target.target_layout import default_layout
    >>> img = render_target(default_layout("A5"), dpi=50)
    >>> img.shape, img.dtype, int(img.min()), int(img.max())
    ((413, 291), dtype('uint8'), 0, 255)
    """
    if not dpi > 0 or supersample < 1:
        raise UvbrdfError(f"render_target: need dpi > 0 and supersample >= 1, got {dpi}, "
                          f"{supersample}")
    pw, ph = layout.paper_size
    px = 0.0254 / dpi
    wpx, hpx = int(round(pw / px)), int(round(ph / px))
    acc = np.zeros((hpx, wpx), dtype=np.float64)
    ss = int(supersample)
    cols = (np.arange(wpx)[None, :] + 0.0)
    rows = (np.arange(hpx)[:, None] + 0.0)
    for sy in range(ss):
        for sx in range(ss):
            x = -pw / 2 + (cols + (sx + 0.5) / ss) * (pw / wpx)
            y = ph / 2 - (rows + (sy + 0.5) / ss) * (ph / hpx)
            xx, yy = np.broadcast_arrays(x, y)
            a = albedo_at(layout, np.stack([xx, yy], -1))
            acc += (a - layout.albedo_black) / (layout.albedo_white - layout.albedo_black)
    img = np.clip(acc / (ss * ss), 0.0, 1.0) * 255.0
    return np.round(img).astype(np.uint8)


def write_target(
    layout: TargetLayout, out_path: str | Path, dpi: float = 300.0
) -> dict[str, Path]:
    """Write the printable target: PDF (exact physical size), PNG at ``dpi`` and the layout JSON.

    ``out_path`` names the PDF (a missing suffix becomes ``.pdf``); the PNG and JSON are written
    beside it with the same stem.  Print the PDF at 100 % ("actual size", no fit-to-page) and
    check with a ruler that a board's square measures ``square_mm``.

    Returns
    -------
    dict
        ``{"pdf": path, "png": path, "json": path}``.

    Examples
    --------
    >>> from uvbrdf.capture.printed_target.target_layout import default_layout
    >>> import tempfile, pathlib
    >>> d = pathlib.Path(tempfile.mkdtemp())
    >>> out = write_target(default_layout("A5"), d / "t.pdf", dpi=40)
    >>> sorted(p.suffix for p in out.values())
    ['.json', '.pdf', '.png']
    """
    from matplotlib.figure import Figure  # no pyplot: leaves the caller's backend alone
    from matplotlib.patches import Rectangle

    if not 0 < dpi < float("inf"):
        raise UvbrdfError(f"write_target: dpi must be a positive number, got {dpi!r}")
    out_path = Path(out_path)
    if out_path.suffix.lower() != ".pdf":
        out_path = out_path.with_suffix(".pdf")
    out_path.parent.mkdir(parents=True, exist_ok=True)
    pw, ph = layout.paper_size
    mm = 1000.0
    fig = Figure(figsize=(pw / 0.0254, ph / 0.0254))
    ax = fig.add_axes((0, 0, 1, 1))
    ax.set_xlim(-pw / 2 * mm, pw / 2 * mm)
    ax.set_ylim(-ph / 2 * mm, ph / 2 * mm)
    ax.set_axis_off()
    k: dict[str, Any] = {"linewidth": 0, "facecolor": "black", "edgecolor": "none",
                         "antialiased": False}
    for b in layout.boards:
        if b.kind == "checker":
            for c in b.square_centres(black=True):
                ax.add_patch(Rectangle(((c[0] - b.square / 2) * mm, (c[1] - b.square / 2) * mm),
                                       b.square * mm, b.square * mm, **k))
        else:
            bmp = charuco_bitmap(b, 64)
            x0, x1, y0, y1 = b.bounds()
            ax.imshow(bmp, cmap="gray", vmin=0, vmax=255, interpolation="nearest",
                      extent=(x0 * mm, x1 * mm, y0 * mm, y1 * mm))
    w, h = layout.window_size
    t = OUTLINE_MM
    ax.add_patch(Rectangle((-w / 2 * mm - t / 2, -h / 2 * mm - t / 2), w * mm + t, h * mm + t,
                           fill=False, edgecolor="black", linewidth=t / 25.4 * 72))
    _draw_annotations(ax, layout)
    ax.set_aspect("equal")

    paths = {"pdf": out_path, "png": out_path.with_suffix(".png"),
             "json": out_path.with_suffix(".json")}
    tmp_pdf = out_path.with_name(out_path.name + ".partial.pdf")
    tmp_png = paths["png"].with_name(paths["png"].name + ".partial.png")
    try:
        fig.savefig(tmp_pdf, format="pdf")
        img = np.minimum(render_target(layout, dpi=dpi), render_annotations(layout, dpi=dpi))
        write_png(tmp_png, img, dpi=dpi)
        layout.save(paths["json"])
        tmp_pdf.replace(paths["pdf"])
        tmp_png.replace(paths["png"])
    finally:                     # nothing half-written is left on failure or interrupt
        tmp_pdf.unlink(missing_ok=True)
        tmp_png.unlink(missing_ok=True)
    return paths
