"""The report page's HTML building blocks: images as data URIs, sections, map axes, the page.

A report is one self-contained HTML page (:mod:`uvbrdf.apply.report`): every image is embedded
as a ``data:`` URI (RFC 2397; PNG, or JPEG for photos) and the page carries its own style and a
small self-check script, so it needs no network.  This module holds those pieces: the encoders,
``<img>`` and ``<section>`` fragments, the millimetre axes and colourbars of the map figures, and
:func:`render_page`, which puts title, warnings, table of contents and sections together.
"""

from __future__ import annotations

import base64
import html
import io
from collections.abc import Sequence
from typing import Any

import numpy as np
from numpy.typing import ArrayLike, NDArray

from uvbrdf.errors import UvbrdfError

__all__ = ["png_data_uri", "jpeg_data_uri", "figure_data_uri", "img_tag", "section", "extent_mm",
           "render_page", "is_constant"]

_CSS = """
body{font-family:sans-serif;max-width:1100px;margin:1em auto;padding:0 1em;color:#222}
h1{font-size:1.6em}h2{border-bottom:1px solid #ccc;padding-bottom:.2em;margin-top:1.6em}
.warn{background:#fff4d6;border:1px solid #e0b84c;padding:.5em 1em;border-radius:4px}
.ok{background:#e8f6e8;border:1px solid #7cbf7c;padding:.5em 1em;border-radius:4px}
.sheet{display:flex;flex-wrap:wrap;gap:6px}
.sheet figure{margin:0;width:164px;font-size:.75em}
.sheet img{width:160px;border:2px solid #4a4}
.sheet figure.dropped img{border-color:#c33;opacity:.6}
.sheet figure.held img{border-color:#36c}
table{border-collapse:collapse}td,th{border:1px solid #ccc;padding:.2em .6em;text-align:left}
img.fig{max-width:100%}
"""

_SCRIPT = """
window.__uvbrdfErrors = [];
window.addEventListener('error', function (e) {
  window.__uvbrdfErrors.push(String(e.message || (e.target && e.target.src || 'error')));
}, true);
window.addEventListener('load', function () {
  var imgs = Array.prototype.slice.call(document.images);
  var ok = imgs.filter(function (i) { return i.complete && i.naturalWidth > 0; }).length;
  var s = document.getElementById('selfcheck');
  s.setAttribute('data-images', String(imgs.length));
  s.setAttribute('data-loaded', String(ok));
  s.setAttribute('data-errors', JSON.stringify(window.__uvbrdfErrors));
  s.textContent = 'images: ' + ok + ' of ' + imgs.length + ' loaded';
});
"""


# ------------------------------------------------------------------------------------------------
# embedding
# ------------------------------------------------------------------------------------------------
def _as_uint8(img: ArrayLike) -> NDArray[np.uint8]:
    a = np.asarray(img)
    if a.dtype != np.uint8:
        raise UvbrdfError(f"report: images must be uint8, got {a.dtype}")
    if a.ndim == 3 and a.shape[-1] == 1:
        a = a[..., 0]
    if a.ndim not in (2, 3) or (a.ndim == 3 and a.shape[-1] not in (3, 4)):
        raise UvbrdfError(f"report: image must be (H, W), (H, W, 3) or (H, W, 4), got {a.shape}")
    return a


def png_data_uri(img: ArrayLike) -> str:
    """A ``data:image/png;base64,...`` URI of a uint8 image (grey, RGB or RGBA).

    Examples
    --------
    >>> png_data_uri(np.zeros((2, 3), np.uint8))[:22]
    'data:image/png;base64,'
    """
    from uvbrdf.common.colour import png_bytes

    return "data:image/png;base64," + base64.b64encode(
        png_bytes(_as_uint8(img), compress_level=6)).decode("ascii")


def jpeg_data_uri(img: ArrayLike, quality: int = 85) -> str:
    """A ``data:image/jpeg;base64,...`` URI (for photo thumbnails, where PNG is large).

    Examples
    --------
    >>> jpeg_data_uri(np.zeros((8, 8, 3), np.uint8))[:23]
    'data:image/jpeg;base64,'
    """
    from PIL import Image

    a = _as_uint8(img)
    if a.ndim == 3 and a.shape[-1] == 4:
        a = a[..., :3]
    buf = io.BytesIO()
    Image.fromarray(a).save(buf, format="JPEG", quality=int(quality))
    return "data:image/jpeg;base64," + base64.b64encode(buf.getvalue()).decode("ascii")


def figure_data_uri(fig: Any, dpi: int = 100) -> str:
    """A PNG data URI of a matplotlib figure (the figure is closed).

    Examples
    --------
    >>> import matplotlib.pyplot as plt
    >>> fig, ax = plt.subplots(); _ = ax.plot([0, 1])
    >>> figure_data_uri(fig)[:22]
    'data:image/png;base64,'
    """
    import matplotlib.pyplot as plt

    buf = io.BytesIO()
    fig.savefig(buf, format="png", dpi=dpi, bbox_inches="tight")
    plt.close(fig)
    return "data:image/png;base64," + base64.b64encode(buf.getvalue()).decode("ascii")


def img_tag(uri: str, alt: str, width: int | None = None, cls: str = "fig") -> str:
    """An ``<img>`` element for a data URI (``alt`` escaped).

    Examples
    --------
    >>> img_tag("data:image/png;base64,AA==", "a <b>", 400)
    '<img class="fig" src="data:image/png;base64,AA==" alt="a &lt;b&gt;" width="400">'
    """
    if not uri.startswith("data:image/"):
        raise UvbrdfError("img_tag: only embedded data:image/ URIs keep the report self-contained")
    w = f' width="{int(width)}"' if width else ""
    return f'<img class="{cls}" src="{uri}" alt="{html.escape(alt)}"{w}>'


def section(title: str, body: str, anchor: str) -> str:
    """An ``<h2>`` titled section.

    Examples
    --------
    >>> section("A & B", "<p>x</p>", "ab")
    '<section id="ab"><h2>A &amp; B</h2>\\n<p>x</p></section>'
    """
    return f'<section id="{anchor}"><h2>{html.escape(title)}</h2>\n{body}</section>'


def para(text: str) -> str:
    return f"<p>{text}</p>"


def display8(img: ArrayLike, exposure: float | None = None) -> NDArray[np.uint8]:
    """Linear RGB -> sRGB uint8 for display (auto exposure: 99th percentile -> white)."""
    from uvbrdf.common.colour import linear_to_srgb8
    from uvbrdf.common.colour import percentile_exposure as auto_exposure

    a = np.nan_to_num(np.asarray(img, np.float64))
    e = auto_exposure(a) if exposure is None else exposure
    return linear_to_srgb8(a * e)


def percentile_or(x: ArrayLike, q: float, default: float = 0.0) -> float:
    """``nanpercentile`` that returns ``default`` for an all-NaN array."""
    a = np.asarray(x, np.float64)
    a = a[np.isfinite(a)]
    return float(np.percentile(a, q)) if a.size else default


def is_constant(a: Any, rtol: float = 1e-3) -> bool:
    """Whether a map's finite values span less than ``rtol`` of their magnitude (a map not
    worth a panel: the report says its value instead).

    Examples
    --------
    >>> is_constant(np.full((3, 3), 0.2)), is_constant(np.arange(9.0))
    (True, False)
    """
    v = np.asarray(a, np.float64)
    v = v[np.isfinite(v)]
    if v.size == 0:
        return True
    return float(np.ptp(v)) <= rtol * max(float(np.abs(v).max()), 1e-12)


def extent_mm(world_points: ArrayLike) -> list[float]:
    """``imshow`` extent [left, right, bottom, top] in mm of a map on these world points.

    Examples
    --------
    >>> from uvbrdf.apply.edit import _doc_reconstruction
    >>> [round(v, 1) for v in extent_mm(_doc_reconstruction().world_points)]
    [-2.5, 2.5, -1.5, 1.5]
    """
    wp = np.asarray(world_points, np.float64) * 1e3
    return [float(wp[0, 0, 0]), float(wp[0, -1, 0]), float(wp[-1, 0, 1]), float(wp[0, 0, 1])]


def map_axes(ax: Any, extent: Sequence[float]) -> None:
    ax.set_xlabel("x (mm)")
    ax.set_ylabel("y (mm)")


def imshow_map(ax: Any, fig: Any, data: ArrayLike, extent: Sequence[float], title: str,
                unit: str, **kw: Any) -> None:
    im = ax.imshow(np.asarray(data), extent=extent, interpolation="nearest", **kw)
    ax.set_title(title)
    map_axes(ax, extent)
    fig.colorbar(im, ax=ax, shrink=0.85, label=unit)


def render_page(title: str, warnings: Sequence[str], sections: Sequence[str],
                subtitle: str = "", facts: Sequence[str] = ()) -> str:
    """The whole page: title, the "What to know about this capture" box (the ``warnings``,
    then plain ``facts`` such as the in-sample errors), sections, the self-check element.

    Examples
    --------
    >>> page = render_page("t", ["careful"], [section("s", "<p>x</p>", "s")])
    >>> page.startswith("<!DOCTYPE html>"), "careful" in page, 'id="selfcheck"' in page
    (True, True, True)
    """
    items = "".join(f'<li class="warning">{html.escape(w)}</li>' for w in warnings) + \
        "".join(f"<li>{html.escape(f)}</li>" for f in facts)
    if not warnings:
        items = "<li>No warnings: nothing in the photos or the fit needs your attention.</li>" \
            + items
    warn = (f'<div class="{"warn" if warnings else "ok"}" id="warnings"><b>What to know about '
            f"this capture</b><ul>{items}</ul></div>")
    toc = " · ".join(f'<a href="#{a}">{html.escape(t)}</a>' for a, t in _anchors(sections))
    return ("<!DOCTYPE html>\n<html lang=\"en\"><head><meta charset=\"utf-8\">"
            f"<title>{html.escape(title)}</title><style>{_CSS}</style>"
            f"<script>{_SCRIPT}</script></head><body>"
            f"<h1>{html.escape(title)}</h1><p>{html.escape(subtitle)}</p>{warn}"
            f"<p>{toc}</p>" + "\n".join(sections)
            + '<p id="selfcheck" data-images="-1" data-loaded="-1" data-errors="[]"></p>'
            "</body></html>\n")


def _anchors(sections: Sequence[str]) -> list[tuple[str, str]]:
    import re

    out = []
    for s in sections:
        m = re.match(r'<section id="([^"]+)"><h2>(.*?)</h2>', s)
        if m:
            out.append((m.group(1), html.unescape(m.group(2))))
    return out
