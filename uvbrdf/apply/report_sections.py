"""The report's sections: one HTML fragment per stage of the method, each with its figures.

Hui et al. (ICCV 2017): the input photos, the board detections and reprojection errors of the
alignment (Sec. 4); the normal map (Fig. 5b colours, RGB = (n + 1)/2); the SV-BRDF as diffuse
albedo, specular peak and GGX roughness; the abundances of the K exemplars (Eq. 5); the
material-trait map of Sec. 5.2 (Fig. 7); where the univariate samples pin the result down; the
check on held-out photos against the flat-normal Lambert + lobe baseline; the surface of
Sec. 5.1; renders under novel lights; and the run's numbers.  Each ``*_section`` function takes
pipeline objects and returns a fragment built with :mod:`uvbrdf.apply.report_html`.
"""

from __future__ import annotations

import html
import json
from collections.abc import Sequence
from pathlib import Path
from typing import TYPE_CHECKING, Any, cast

import numpy as np
from numpy.typing import ArrayLike, NDArray

if TYPE_CHECKING:
    from matplotlib.colors import ListedColormap

from uvbrdf.apply.report_html import (
    display8,
    extent_mm,
    figure_data_uri,
    img_tag,
    imshow_map,
    is_constant,
    jpeg_data_uri,
    map_axes,
    para,
    percentile_or,
    png_data_uri,
    section,
)
from uvbrdf.common.progress import progress_bar

__all__ = ["specular_peak", "contact_sheet_section", "detections_section", "alignment_section",
           "normals_section", "materials_section", "abundances_section", "traits_section",
           "trust_section", "heldout_section", "surface_section", "material_section",
           "relight_section", "numbers_section", "fill_timings", "TIMINGS_TOKEN",
           "TOTAL_TOKEN"]


# ------------------------------------------------------------------------------------------------
# the BRDF as maps
# ------------------------------------------------------------------------------------------------
def specular_peak(rec: Any, floor_deg: float = 60.0) -> tuple[NDArray[np.float32],
                                                                 NDArray[np.float32]]:
    r"""Diffuse albedo and specular peak of each pixel's univariate slice.

    ``diffuse`` (H, W, 3) is :math:`\pi\hat\rho_p(\theta_f, 0, 0)` at :math:`\theta_f` =
    ``floor_deg`` (outside the lobe; the albedo of a Lambertian surface), ``peak`` (H, W) the
    channel mean of :math:`\hat\rho_p(0) - \hat\rho_p(\theta_f)` in 1/sr: how far the collocated
    slice :math:`\hat D_{uni}\hat{\mathbf c}_p` (Eq. 5) rises above its floor.

    Examples
    --------
    >>> from uvbrdf.apply.edit import _doc_reconstruction
    >>> d, s = specular_peak(_doc_reconstruction())
    >>> d.shape, s.shape, round(float(d[0, 0, 0]), 3)
    ((4, 6, 3), (4, 6), 0.8)
    """
    g = rec.grid
    th = g.theta_h_nodes()
    uni = np.maximum(np.asarray(rec.exemplar_table)[:, g.univariate_indices(), :], 0)
    f = int(np.clip(np.searchsorted(th, np.radians(floor_deg)), 1, th.size - 1))
    c = np.asarray(rec.abundances, np.float64)
    top = np.einsum("hwkc,kc->hwc", c, uni[:, 0])
    floor = np.einsum("hwkc,kc->hwc", c, uni[:, f])
    return (np.pi * floor).astype(np.float32), (top - floor).mean(axis=-1).astype(np.float32)


# ------------------------------------------------------------------------------------------------
# sections
# ------------------------------------------------------------------------------------------------
def contact_sheet_section(capture_dir: str | Path, stack: Any,
                          heldout: Sequence[str] = (), max_photos: int = 80,
                          thumb_px: int = 160, progress: bool = False) -> str:
    """Thumbnails of the input photos: kept (green), held out (blue), dropped (red, with why).

    Examples
    --------
    >>> # see tests/test_report.py
    """
    from uvbrdf.capture.files.capture_io import read_capture

    cap = read_capture(capture_dir)
    kept = set(stack.meta.get("photos", []))
    dropped = dict(stack.meta.get("dropped", {}))
    held = set(heldout)
    idx = list(range(len(cap)))
    if len(idx) > max_photos:
        idx = [int(i) for i in np.unique(np.linspace(0, len(cap) - 1, max_photos).round())]
    figs = []
    for i in progress_bar(idx, desc="report: contact sheet", show=progress, unit="photo",
                          leave=False):
        name = cap.photos[i].file
        img = cap.read_photo(i)
        step = max(1, int(np.ceil(img.shape[1] / thumb_px)))
        small = display8(img[::step, ::step])
        if name in dropped:
            cls, why = "dropped", f"dropped: {dropped[name]}"
        elif name in held:
            cls, why = "held", "held out (check)"
        elif name in kept:
            cls, why = "kept", "kept"
        else:
            cls, why = "dropped", "not used"
        figs.append(f'<figure class="{cls}">{img_tag(jpeg_data_uri(small), name, cls="")}'
                    f"<figcaption>{html.escape(Path(name).name)}: {html.escape(why)}"
                    "</figcaption></figure>")
    n_kept = len(kept)
    text = para(f"{len(cap)} photos in <code>{html.escape(str(cap.root))}</code>: {n_kept} kept "
              f"(green), {len(held)} of them held out for the check below (blue), "
              f"{len(dropped)} dropped (red, with the reason)."
              + (f" Showing {len(idx)} of them, evenly spread." if len(idx) < len(cap) else "")
              + " Thumbnails are tone-mapped for display (auto exposure, sRGB).")
    return section("Input photos", text + '<div class="sheet">' + "".join(figs) + "</div>",
                   "photos")


def detections_section(capture_dir: str | Path, stack: Any, n: int = 3) -> str:
    """The boards found in ``n`` kept photos (corners in the board's canonical order, first corner
    circled), as the alignment of Sec. 4 used them.

    Examples
    --------
    >>> # see tests/test_report.py
    """
    import matplotlib.pyplot as plt

    from uvbrdf.capture.alignment.detect import detect_boards
    from uvbrdf.capture.files.capture_io import read_capture

    cap = read_capture(capture_dir)
    if cap.kind != "photos" or cap.target is None:
        return section("Board detections", para("A pre-rectified capture: no boards to detect."),
                       "boards")
    names = [p.file for p in cap.photos]
    kept = [names.index(f) for f in stack.meta.get("photos", []) if f in names]
    pick = [kept[int(i)] for i in np.unique(np.linspace(0, len(kept) - 1, min(n, len(kept)))
                                            .round())] if kept else []
    if not pick:
        return section("Board detections", para("No kept photo to show."), "boards")
    fig, axes = plt.subplots(1, len(pick), figsize=(5.2 * len(pick), 4.2), squeeze=False)
    # the stubs type tab10 as a Colormap and its colours as any ArrayLike: a tuple of RGB tuples
    tab10 = cast("ListedColormap", plt.cm.tab10)
    colours = cast("Sequence[tuple[float, float, float]]", tab10.colors)
    for ax, i in zip(axes[0], pick, strict=True):
        img = cap.read_photo(i)
        dets = detect_boards(img, cap.target)
        ax.imshow(display8(img), extent=[-0.5, img.shape[1] - 0.5, img.shape[0] - 0.5, -0.5])
        for k, (bid, d) in enumerate(sorted(dets.items())):
            c = colours[k % len(colours)]
            pts = d.image_points
            ax.plot(pts[:, 0], pts[:, 1], ".", ms=2.5, color=c, label=f"board {bid}")
            ax.plot(pts[0, 0], pts[0, 1], "o", mfc="none", ms=9, color=c)
        ax.set_title(f"{Path(names[i]).name}: {len(dets)} of {len(cap.target.boards)} boards")
        ax.set_xlabel("column (px)")
        ax.set_ylabel("row (px)")
        ax.legend(fontsize=7, loc="lower right")
    fig.tight_layout()
    text = para("The checkerboards found in a few of the kept photos; each board's corners give "
              "the photo's homography and, with the camera matrix, the camera pose (Sec. 4).")
    return section("Board detections", text + img_tag(figure_data_uri(fig), "board detections"),
                   "boards")


def alignment_section(stack: Any, heldout: Sequence[str] = ()) -> str:
    """Reprojection error per photo and the camera (flash) positions over the sample.

    Examples
    --------
    >>> # see tests/test_report.py
    """
    import matplotlib.pyplot as plt

    m = stack.meta
    names = [Path(p).name for p in m.get("photos", [])]
    rms = np.asarray(m.get("reprojection_rms_px", []), float)
    hrms = np.asarray(m.get("homography_rms_px", []), float)
    cams = np.asarray(stack.camera_positions) * 1e3
    photos = list(m.get("photos", []))
    held = np.array([p in set(heldout) for p in photos], bool) if photos else \
        np.zeros(len(cams), bool)
    if rms.size:
        fig, (a0, a1) = plt.subplots(1, 2, figsize=(12, 4.2),
                                     gridspec_kw={"width_ratios": [1.6, 1]})
        x = np.arange(rms.size)
        a0.bar(x - 0.2, rms, 0.4, label="pose (PnP) reprojection RMS")
        if hrms.size == rms.size:
            a0.bar(x + 0.2, hrms, 0.4, label="homography RMS")
        a0.set_xticks(x[:: max(1, x.size // 20)], [names[i] for i in x[:: max(1, x.size // 20)]],
                      rotation=60, ha="right", fontsize=7)
        a0.set_ylabel("RMS error (px)")
        a0.set_xlabel("kept photo")
        a0.set_title(f"board corners re-projected (median {np.median(rms):.3f} px)")
        a0.set_ylim(0, 1.3 * max(float(rms.max()), float(hrms.max()) if hrms.size else 0.0,
                                 1e-3))
        a0.legend(fontsize=8, loc="upper right", ncol=2)
    else:
        fig, a1 = plt.subplots(figsize=(6.5, 4.6))
    sc = a1.scatter(cams[:, 0], cams[:, 1], c=cams[:, 2], cmap="viridis", s=30,
                    edgecolors=np.where(held, "#36c", "none").tolist(), linewidths=1.5)
    ext = extent_mm(stack.world_points)
    a1.add_patch(plt.Rectangle((min(ext[:2]), min(ext[2:])), abs(ext[1] - ext[0]),
                               abs(ext[3] - ext[2]), fill=False, ls="--", color="k"))
    a1.set_aspect("equal")
    a1.set_xlabel("x (mm)")
    a1.set_ylabel("y (mm)")
    a1.set_title("camera centres (sample dashed)")
    fig.colorbar(sc, ax=a1, label="height above the sample (mm)")
    fig.tight_layout()
    where = ("where the camera (and its flash) was for each kept photo, seen from above; blue "
             "rings mark the photos held out for the check.")
    if rms.size:
        text = para("Left: how far the detected board corners lie from where the estimated pose "
                  "projects them; a good alignment is well under a pixel. Right: " + where)
    else:
        text = para("The photos came already rectified onto the sample plane, with the camera "
                  "and flash positions given in capture.json, so there are no boards to "
                  "re-project. The plot shows " + where)
    return section("Alignment", text + img_tag(figure_data_uri(fig), "alignment errors"),
                   "alignment")


def _normal_key(size: int = 128) -> NDArray[np.uint8]:
    from uvbrdf.svbrdf.result import normals_to_rgb

    y, x = np.mgrid[1:-1:size * 1j, -1:1:size * 1j]
    r2 = x**2 + y**2
    n = np.stack([x, y, np.sqrt(np.clip(1 - r2, 0, 1))], -1)
    rgb = normals_to_rgb(n)
    rgb[r2 > 1] = 255
    return rgb


def normals_section(rec: Any) -> str:
    """The normal map (RGB = (n + 1)/2, the paper's Fig. 5b) with its colour key and the tilt.

    Examples
    --------
    >>> # see tests/test_report.py
    """
    import matplotlib.pyplot as plt

    from uvbrdf.svbrdf.result import normals_to_rgb

    ext = extent_mm(rec.world_points)
    n = np.asarray(rec.normals, np.float64)
    tilt = np.degrees(np.arccos(np.clip(n[..., 2], -1, 1)))
    if is_constant(n[..., 0], 1e-6) and is_constant(n[..., 1], 1e-6):
        flat = percentile_or(tilt, 50) < 0.05
        return section("Normals", para(
            "The normals are the same everywhere ("
            + ("the sample plane's own: the model kept the sample flat, because the photos did "
               "not show that per-pixel normals predict them better" if flat else
               f"tilted {percentile_or(tilt, 50):.1f} deg from the sample plane's normal")
            + "), so there is no normal map to show, and the 3-D surface is a plane."),
            "normals")
    fig, (a0, a1, a2) = plt.subplots(1, 3, figsize=(14, 4.4),
                                     gridspec_kw={"width_ratios": [1, 0.45, 1.1]})
    a0.imshow(normals_to_rgb(n), extent=ext, interpolation="nearest")
    a0.set_title("normal map")
    map_axes(a0, ext)
    a1.imshow(_normal_key(), extent=[-1, 1, -1, 1])
    a1.set_title("colour key")
    a1.set_xlabel("normal x component")
    a1.set_ylabel("normal y component")
    imshow_map(a2, fig, tilt, ext, "tilt from the sample plane's normal", "tilt (deg)",
                cmap="magma", vmin=0, vmax=max(5.0, float(percentile_or(tilt, 99))))
    fig.tight_layout()
    text = para(f"Per-pixel normals in the sample frame (x right, y up, z towards the camera): "
              f"median tilt {percentile_or(tilt, 50):.1f} deg, 99th percentile "
              f"{percentile_or(tilt, 99):.1f} deg.")
    return section("Normals", text + img_tag(figure_data_uri(fig), "normal map"), "normals")


def materials_section(rec: Any, roughness: ArrayLike | None = None) -> str:
    """Diffuse albedo, specular peak and GGX roughness maps with colourbars and units.

    ``roughness`` (H, W) is glTF's perceptual roughness (:func:`uvbrdf.surface.mesh.pbr_maps`);
    computed when not given.

    Examples
    --------
    >>> # see tests/test_report.py
    """
    import matplotlib.pyplot as plt
    from matplotlib.colors import LogNorm

    from uvbrdf.common.colour import linear_to_srgb8

    if roughness is None:
        from uvbrdf.surface.mesh import pbr_maps
        roughness = pbr_maps(rec)["roughness"]
    diffuse, peak = specular_peak(rec)
    ext = extent_mm(rec.world_points)
    fig, ax = plt.subplots(2, 2, figsize=(12, 9.5))
    ax[0, 0].imshow(linear_to_srgb8(np.clip(diffuse, 0, 1)), extent=ext, interpolation="nearest")
    ax[0, 0].set_title("diffuse colour (sRGB)")
    map_axes(ax[0, 0], ext)
    imshow_map(ax[0, 1], fig, diffuse.mean(-1), ext, "diffuse albedo (RGB mean)",
                "albedo π ρ(θ_h = 60°) (unitless)", cmap="gray", vmin=0,
                vmax=max(1e-3, float(percentile_or(diffuse.mean(-1), 99.5))))
    pk = np.clip(np.nan_to_num(peak), 1e-3, None)
    imshow_map(ax[1, 0], fig, pk, ext, "specular peak above the diffuse floor",
                "ρ(θ_h = 0) − ρ(θ_h = 60°) (1/sr)", cmap="inferno",
                norm=LogNorm(vmin=1e-3, vmax=max(2e-3, float(pk.max()))))
    imshow_map(ax[1, 1], fig, np.asarray(roughness), ext, "roughness (glTF, √α of GGX)",
                "roughness (unitless, 0 = mirror)", cmap="viridis", vmin=0, vmax=1)
    fig.tight_layout()
    text = para("The recovered SV-BRDF (each pixel's univariate slice, Eq. 5) summarised as three "
              "maps: the albedo of its diffuse floor, how high its specular lobe rises above "
              "that floor (log scale), and the GGX roughness whose lobe has the same half width.")
    return section("Diffuse, specular and roughness", text + img_tag(figure_data_uri(fig),
                                                                    "material maps"), "brdf")


def abundances_section(rec: Any) -> str:
    """One map per exemplar of its abundance (RGB mean), named by the exemplar (Eq. 5).

    Examples
    --------
    >>> # see tests/test_report.py
    """
    import matplotlib.pyplot as plt

    k = rec.n_exemplars
    cols = min(4, k)
    rows = int(np.ceil(k / cols))
    ext = extent_mm(rec.world_points)
    ab = np.asarray(rec.abundances, np.float64).mean(-1)
    top = max(1e-6, float(percentile_or(ab, 99.5)))
    fig, axes = plt.subplots(rows, cols, figsize=(3.6 * cols, 3.2 * rows), squeeze=False)
    for i, ax in enumerate(axes.ravel()):
        if i >= k:
            ax.axis("off")
            continue
        imshow_map(ax, fig, ab[..., i], ext, rec.exemplar_names[i], "abundance", cmap="gray",
                    vmin=0, vmax=top)
        ax.title.set_fontsize(9)
    fig.tight_layout()
    share = ab.sum(axis=(0, 1)) / max(ab.sum(), 1e-12)
    order = np.argsort(-share)
    lst = ", ".join(f"{html.escape(rec.exemplar_names[i])} {100 * share[i]:.0f} %" for i in order)
    text = para(f"Each pixel's BRDF is a non-negative mix of {k} exemplars chosen from the "
               f"dictionary (Eq. 5); share of the total abundance: {lst}." if k != 1 else
               f"Every pixel's BRDF is a non-negative multiple of one exemplar chosen from the "
               f"dictionary (Eq. 5), {lst}.")
    return section("Exemplar abundances", text + img_tag(figure_data_uri(fig), "abundances"),
                   "abundances")


def traits_section(rec: Any, fractions: ArrayLike | None, few_photo: bool = False) -> str:
    """The material-trait map (Sec. 5.2, Fig. 7) with a legend of the groups.

    Examples
    --------
    >>> # see tests/test_report.py
    """
    import matplotlib.pyplot as plt
    from matplotlib.patches import Patch

    from uvbrdf.apply.traits import TRAIT_COLOURS, trait_false_colour, trait_segmentation
    from uvbrdf.library.synthetic import TRAITS

    if fractions is None:
        return section("Material traits", para("Not computed."), "traits")
    m = np.asarray(fractions)
    seg = trait_segmentation(m)
    ext = extent_mm(rec.world_points)
    if few_photo:
        how = ("The few-photo model has no library labels: a pixel's metal share is the glTF "
               "material's metallic (a surface without a diffuse body is a conductor), and its "
               "dielectric rest counts as acrylic + plastic in proportion to its smoothness "
               "(1 − √α) and as fabric + diffuse paint otherwise.")
    else:
        how = ("Each exemplar carries its library's trait label; a pixel's colour mixes the "
               "groups by the share of reflected energy their exemplars contribute.")
    if all(is_constant(m[..., i], 1e-3) for i in range(m.shape[-1])):
        words = ", ".join(f"{html.escape(g)} {100 * float(m[..., i].mean()):.0f} %"
                          for i, g in enumerate(TRAITS))
        return section("Material traits", para(how) + para(
            f"The whole sample has the same mix of traits ({words}), so there is no map to "
            "show."), "traits")
    fig, ax = plt.subplots(figsize=(7, 5))
    # matplotlib's stub wants a 4-tuple; imshow takes any sequence of four numbers
    ax.imshow(trait_false_colour(m), extent=ext,  # type: ignore[arg-type]
              interpolation="nearest")
    map_axes(ax, ext)
    ax.set_title("material traits (colours mixed by energy fraction)")
    ax.legend(handles=[Patch(color=TRAIT_COLOURS[g], label=f"{g} "
                             f"({100 * np.mean(seg == i):.0f} % of pixels)")
                       for i, g in enumerate(TRAITS)],
              loc="upper left", bbox_to_anchor=(1.02, 1), fontsize=8)
    fig.tight_layout()
    legend = "<ul>" + "".join(
        '<li><span style="display:inline-block;width:1em;height:1em;background:rgb('
        + ",".join(str(int(round(255 * c))) for c in TRAIT_COLOURS[g]) + f')"></span> '
        f"{html.escape(g)}: {100 * np.mean(seg == i):.0f} % of the pixels</li>"
        for i, g in enumerate(TRAITS)) + "</ul>"
    text = para(how) + legend
    return section("Material traits", text + img_tag(figure_data_uri(fig), "trait map"), "traits")


def trust_section(rec: Any, warnings_out: list[str] | None = None) -> str:
    """Where to trust the result: smallest theta_h seen, residual, normal uncertainty, photos.

    Appends a warning to ``warnings_out`` when many pixels never saw their highlight.

    Examples
    --------
    >>> # see tests/test_report.py
    """
    import matplotlib.pyplot as plt

    ext = extent_mm(rec.world_points)
    thmin = np.degrees(rec.theta_h_min())
    res = 100 * np.asarray(rec.residual, np.float64)
    sig = np.degrees(np.asarray(rec.normal_uncertainty, np.float64))
    cnt = np.asarray(rec.valid_count)
    fig, ax = plt.subplots(2, 2, figsize=(12, 9.5))
    imshow_map(ax[0, 0], fig, thmin, ext, "smallest half-angle θ_h seen", "θ_h min (deg)",
                cmap="viridis_r", vmin=0, vmax=max(10.0, float(percentile_or(thmin, 99))))
    imshow_map(ax[0, 1], fig, res, ext, "in-sample residual", "relative RMS residual (%)",
                cmap="magma", vmin=0, vmax=max(1.0, float(percentile_or(res, 99))))
    imshow_map(ax[1, 0], fig, sig, ext, "normal uncertainty (lower bound)", "std. dev. (deg)",
                cmap="cividis", vmin=0, vmax=max(0.5, float(percentile_or(sig, 99))))
    imshow_map(ax[1, 1], fig, cnt, ext, "photos usable per pixel", "photos", cmap="Blues",
                vmin=0)
    fig.tight_layout()
    seen5 = float(np.mean(np.nan_to_num(thmin, nan=90.0) <= 5.0))
    seen10 = float(np.mean(np.nan_to_num(thmin, nan=90.0) <= 10.0))
    if warnings_out is not None and seen10 < 0.5:
        warnings_out.append(f"only {100 * seen10:.0f} % of the pixels saw a half-angle under "
                            "10 deg: their specular peaks come from the dictionary prior, not "
                            "from measurements; take photos closer to the mirror direction")
    text = para(
        "The method measures each pixel's BRDF only along θ_h (the univariate slice). A pixel "
        "whose smallest θ_h is large never saw its highlight: its specular peak is inferred "
        f"from the dictionary. Here {100 * seen5:.0f} % of the pixels saw θ_h ≤ 5° and "
        f"{100 * seen10:.0f} % θ_h ≤ 10°. The residual is how far the fit misses the photos it "
        f"used (median {percentile_or(res, 50):.1f} %); the normal uncertainty is the spread the "
        f"data allow with the BRDF held fixed (median {percentile_or(sig, 50):.2f} deg; a lower "
        "bound, useful to rank pixels).")
    return section("Where to trust the result", text + img_tag(figure_data_uri(fig),
                                                               "confidence maps"), "trust")


def _pct(v: float | None) -> str:
    return "n/a" if v is None or not np.isfinite(v) else f"{100 * v:.1f} %"


def _in_sample_words(valid: float | None, every: float | None) -> str:
    """The in-sample error over the valid pixels beside the one over all pixels, in words."""
    if valid is None or not np.isfinite(valid):
        return ""
    out = (f"On the photos it was fitted to, the model misses by {_pct(valid)} over the valid "
           "pixels (those neither clipped at white nor too dark: what the fit uses)")
    if every is not None and np.isfinite(every):
        out += (f" and by {_pct(every)} over all pixels of the sample (clipped and dark ones "
                "included, each at its recorded value; the fit was told to ignore those, so "
                "this figure is large when many pixels are clipped or the sample's edges are "
                "dark, and is no sign of a bad fit by itself)")
    return out + ". "


def _robust_top(maps: Sequence[NDArray], q: float = 99.0) -> float:
    """The ``q``-th percentile of the finite values of ``maps`` (a colour scale a few outliers
    cannot stretch), at least 1e-6."""
    vals = np.concatenate([np.asarray(m, np.float64).ravel() for m in maps])
    return max(percentile_or(vals, q), 1e-6)


def heldout_section(check: dict[str, Any], rec: Any, stack: Any,
                    in_sample: tuple[float | None, float | None] | None = None,
                    diff_percentile: float = 99.0) -> str:
    """The held-out-photo check, in words, beside the flat-normal Lambert baseline's number,
    and the median held-out photo shown as photo / model / baseline with their errors and
    their difference maps (one colour scale: the ``diff_percentile``-th percentile, stated).

    ``check`` is :func:`uvbrdf.apply.run.heldout_check`'s result (empty: no check); with
    ``check["metric"] == "scaled"`` every prediction was scored (and is shown) after one global
    scale.  ``in_sample`` is the in-sample error over the valid pixels and over all pixels
    (default ``rec.meta``'s ``in_sample_error`` / ``in_sample_error_all``).

    Examples
    --------
    >>> # see tests/test_report.py
    """
    import matplotlib.pyplot as plt

    if not check:
        return section("Held-out photos", para(
            "No photos were held out (too few photos kept, or the check was switched off), so "
            "there is no test of the result on photos it did not see."), "heldout")
    scaled = check.get("metric") == "scaled"
    ours, base, orc = check["ours"], check.get("baseline"), check.get("oracle")
    ins, ins_all = in_sample if in_sample is not None else (
        rec.meta.get("in_sample_error"), rec.meta.get("in_sample_error_all"))
    n_held = len(check["photos"])
    rows = [("this reconstruction", _pct(ours)),
            ("flat normals + per-pixel Lambert albedo + one global lobe (the baseline), fitted "
             "to the same photos", _pct(base))]
    if orc is not None:
        rows.append(("the simulator's true normals and materials", _pct(orc)))
    tab = ("<table><tr><th>prediction of the held-out photo" + ("" if n_held == 1 else "s")
           + "</th><th>relative error</th></tr>"
           + "".join(f"<tr><td>{html.escape(a)}</td><td>{b}</td></tr>" for a, b in rows
                     if b != "n/a") + "</table>")
    verdict = ""
    if base is not None:
        if ours < base:
            verdict = (f"The reconstruction predicts {'it' if n_held == 1 else 'them'} "
                       f"{base / max(ours, 1e-12):.1f} times better than the baseline, so its "
                       "normals and BRDFs explain how the sample's appearance changes with "
                       "the light.")
        else:
            verdict = (f"The reconstruction does <b>not</b> beat the baseline on "
                       f"{'this photo' if n_held == 1 else 'these photos'}: treat its normals "
                       "and specular maps with caution.")
    if orc is not None and np.isfinite(orc):
        verdict += (f" The simulated truth itself scores {_pct(orc)}: the reconstruction is "
                    f"{100 * (ours - orc):.1f} percentage points above that floor.")
    held_words = ("1 photo, from the middle of the capture, was" if n_held == 1 else
                  f"{n_held} photos, spread over the capture, were")
    words = (
        f"{held_words} set aside before the reconstruction and "
        f"{'is' if n_held == 1 else 'are'} predicted here from the camera and flash positions "
        "alone. The error is the relative RMS difference √(Σ(predicted − measured)² / Σ "
        "measured²) over the sample's valid pixels"
        + (", after one brightness scale per photo (the flash power is unknown) and with "
           "clipped pixels counting only when predicted darker than white" if scaled else "")
        + ": 0 % is a perfect prediction, 100 % is what predicting a black photo scores. It is "
        "not the error of the normals: a highlight shifted by one pixel, or a little too "
        "bright, adds a lot because highlights carry most of the squared signal, so a few tens "
        "of per cent can still go with normals accurate to about a degree. Compare it with the "
        "baseline fitted to the same photos, which knows nothing of normals or spatially "
        "varying highlights. ")
    if orc is not None:
        words += ("The last row is the floor: the exact simulated sample itself misses the "
                  "photos by that much (sensor noise, alignment and resampling). ")
    words += _in_sample_words(ins, ins_all)
    fig_html = ""
    if "pred" in check:
        per = check["per_photo"]["ours"]
        j = int(np.argsort(per)[len(per) // 2])
        q = check["photos"][j]
        meas = np.nan_to_num(np.asarray(stack.intensities[q], np.float64))
        val = np.asarray(stack.valid[q], bool)
        from uvbrdf.common.colour import percentile_exposure as auto_exposure

        e = auto_exposure(meas)
        panels: list[tuple[str, NDArray[np.float64], str | None]] = [
            ("measured photo", meas, None)]
        for key, label, who in (("pred", "this reconstruction", "ours"),
                                ("pred_baseline", "baseline", "baseline")):
            if key not in check:
                continue
            pred = np.asarray(check[key][j], np.float64)
            if scaled:
                pp = float(np.sum(np.where(val[..., None], pred**2, 0)))
                pred = pred * (float(np.sum(np.where(val[..., None], pred * meas, 0))) / pp
                               if pp > 0 else 1.0)
            panels.append((f"{label}: error {_pct(check['per_photo'][who][j])}", pred, who))
        bright = max(float(np.percentile(meas.mean(-1), 99)), 1e-12)
        diffs = [(t, np.where(val, 100 * np.abs(im - meas).mean(-1) / bright, np.nan))
                 for t, im, who in panels if who is not None]
        top = _robust_top([d for _, d in diffs], diff_percentile)
        ext = extent_mm(stack.world_points)
        ncol = len(panels)
        fig, axes = plt.subplots(2, ncol, figsize=(4.6 * ncol, 8.6), squeeze=False)
        for ax, (t, im, _) in zip(axes[0], panels, strict=True):
            ax.imshow(display8(np.where(val[..., None], im, 0), e), extent=ext,
                      interpolation="nearest")
            ax.set_title(t, fontsize=10)
            map_axes(ax, ext)
        axes[1, 0].axis("off")
        for ax, (t, d) in zip(axes[1, 1:], diffs, strict=True):
            imshow_map(ax, fig, d, ext, "|" + t.split(":")[0] + " − photo|",
                        "% of the photo's bright level", cmap="magma", vmin=0, vmax=top)
        fig.tight_layout()
        name = Path(stack.meta.get("photos", [str(q)])[q]).name if stack.meta.get("photos") \
            else str(q)
        fig_html = para(
            f"The {'held-out' if n_held == 1 else 'median held-out'} photo "
            f"({html.escape(name)}) and its predictions at the same exposure (top), and the "
            "difference of each prediction from the photo (bottom) as a share of the photo's "
            f"bright level (its 99th percentile); the colour scale ends at the "
            f"{diff_percentile:g}th percentile of the differences ({top:.1f} %), so a few "
            "clipped or misaligned pixels do not wash it out. Pixels that are not valid "
            "(clipped, dark or off the sample) are black in the photos and left blank in the "
            "differences.") + img_tag(figure_data_uri(fig),
                                                             "held-out photo")
    return section("Held-out photos", para(words) + tab + para(verdict) + fig_html, "heldout")


def surface_section(image: ArrayLike | None, relief: dict[str, float] | None = None) -> str:
    """The integrated surface (Sec. 5.1): an off-screen pyvista screenshot.

    Examples
    --------
    >>> section_html = surface_section(None)
    >>> "not rendered" in section_html
    True
    """
    if image is None:
        return section("3-D surface", para("The 3-D surface was not rendered (no OpenGL for VTK "
                                         "here); surface/surface.ply holds the mesh."), "surface")
    txt = ""
    if relief and relief.get("relief_range_mm", 0.0) < 1e-4:
        txt = "The normals are flat, so the surface is a plane; "
    elif relief:
        txt = (f"Relief range {relief['relief_range_mm']:.3f} mm (RMS "
               f"{relief['relief_rms_mm']:.3f} mm), exaggerated in the picture; ")
    text = para(txt + "the normals integrated by a confidence-weighted Poisson solve and "
              "textured with the albedo. The mesh is in surface/ (PLY, OBJ).")
    return section("3-D surface", text + img_tag(png_data_uri(np.asarray(image, np.uint8)),
                                                 "3-D surface", 800), "surface")


def material_section(material_dir: str | Path | None) -> str:
    """The glTF material export: what was written, how well the one-lobe glTF material
    reproduces the reconstruction (``material.json``), and the side-by-side renders.

    Examples
    --------
    >>> "not exported" in material_section(None)
    True
    """
    if material_dir is None or not (Path(material_dir) / "material.json").is_file():
        return section("Material for engines", para("The material was not exported."), "material")
    d = Path(material_dir)
    info = json.loads((d / "material.json").read_text())
    fit = info.get("fit", {})
    keys = [(k, n) for k, n in (("capture", "4 of the capture's flashes"),
                                ("novel", "4 novel lights around the sample")) if k in fit]
    with_base = all(fit[k].get("baseline_rel_rmse") is not None for k, _ in keys)
    rows = "".join(
        f"<tr><td>{name}</td><td>{100 * fit[key]['rel_rmse']:.1f} %</td>"
        f"<td>{fit[key]['srgb8_rmse']:.1f}</td>"
        + (f"<td>{100 * fit[key]['baseline_rel_rmse']:.1f} %</td>" if with_base else "")
        + "</tr>" for key, name in keys)
    table = ("<table><tr><th>lights</th><th>difference, relative RMS</th>"
             "<th>difference, sRGB RMS (8-bit levels)</th>"
             + ("<th>quick lobe-width maps, relative RMS</th>" if with_base else "")
             + "</tr>" + rows + "</table>") if rows else ""
    explain = ("Both renders use the same normals, cameras and lights; the table says how far "
               "the glTF material's render is from the reconstruction's: the relative RMS "
               "difference √(Σ(glTF − reconstruction)² / Σ reconstruction²) over all pixels "
               "(0 % is identical), and the same difference in 8-bit sRGB levels at one "
               "exposure (0-255; under about 3 is hard to see). ")
    if with_base:
        explain += ("The last column scores, for comparison, quick maps whose roughness comes "
                    "from the width of each pixel's specular lobe alone (no fit); the fitted "
                    "material should be closer than they are. ")
    text = para("A glTF 2.0 metallic-roughness material (Lambert base + GGX, Schlick Fresnel) "
              "fitted per pixel to the recovered SV-BRDF, for Blender and game engines: "
              "<code>material/material.glb</code> (mesh with UVs, base colour, packed "
              "metallic-roughness and tangent-space normal textures), "
              "<code>material/material.obj</code> + <code>.mtl</code> and the PNG textures. "
              "The glTF material is one lobe per pixel, so it can only approximate the "
              "reconstruction. " + explain)
    fig = ""
    if table and (d / "fit_comparison.png").is_file():
        import imageio.v3 as iio

        fig = img_tag(png_data_uri(iio.imread(d / "fit_comparison.png")[..., :3]),
                      "the reconstruction and its glTF fit rendered side by side", 900)
    return section("Material for engines", text + table + fig, "material")


def relight_section(renders: Sequence[tuple[ArrayLike, ArrayLike]], world_points: ArrayLike,
                    camera_m: ArrayLike, exposure: float | None = None,
                    panel_px: int = 450, model_words: str | None = None) -> str:
    """Renders under novel point lights, each shown with its shorter side >= ``panel_px`` pixels.

    ``renders``: (light position in metres, linear RGB image) pairs, one exposure for all; each
    image is enlarged by an integer factor (each sample pixel a block of screen pixels).
    ``model_words`` says what renders them (default: the dictionary's 3-D tables).

    Examples
    --------
    >>> # see tests/test_report.py
    """
    if not renders:
        return section("Novel lights", para("No renders."), "relight")
    from uvbrdf.common.colour import percentile_exposure as auto_exposure

    imgs = [np.asarray(im) for _, im in renders]
    e = auto_exposure(np.stack(imgs)) if exposure is None else exposure
    wp = np.asarray(world_points, np.float64)
    h, w = imgs[0].shape[:2]
    px_mm = float(np.linalg.norm(wp[0, -1] - wp[0, 0]) / max(w - 1, 1)) * 1e3
    k = max(1, int(np.ceil(panel_px / max(1, min(h, w)))))
    figs = []
    for light, im in renders:
        lt = np.asarray(light, float) * 1e3
        big = np.repeat(np.repeat(display8(im, e), k, axis=0), k, axis=1)
        cap = f"light at ({lt[0]:.0f}, {lt[1]:.0f}, {lt[2]:.0f}) mm"
        figs.append(f'<figure style="margin:0">{img_tag(png_data_uri(big), cap)}'
                    f"<figcaption>{html.escape(cap)}</figcaption></figure>")
    c = np.asarray(camera_m, float) * 1e3
    text = para(f"The reconstruction re-rendered with the camera at ({c[0]:.0f}, {c[1]:.0f}, "
              f"{c[2]:.0f}) mm above the sample centre and a point light away from it ("
              + (model_words or "full 3-D exemplar tables, so the lights see the BRDF's θ_d "
                 "dependence") + "); one exposure for "
              f"all, sRGB; x to the right, y up; {w} x {h} pixels of {px_mm:.2g} mm, each shown "
              f"as {k} x {k} screen pixels. Linear renders: relit/relit.npy.")
    return section("Novel lights", text + '<div style="display:flex;flex-wrap:wrap;gap:8px">'
                   + "".join(figs) + "</div>", "relight")


#: Stands for the run's timings in a report built before the run ended; replaced by
#: :func:`fill_timings` with the same numbers that run.json holds.
TIMINGS_TOKEN = "{{uvbrdf:timings}}"
#: Stands for the run's total time (seconds), likewise.
TOTAL_TOKEN = "{{uvbrdf:total}}"


def fill_timings(page: str, timings: dict[str, float]) -> str:
    """Put the run's timings (stage -> seconds, with ``total``) into a page built with
    :data:`TIMINGS_TOKEN` / :data:`TOTAL_TOKEN`: the report and run.json then quote the
    same clock.

    Examples
    --------
    >>> fill_timings("took " + TOTAL_TOKEN + " s: " + TIMINGS_TOKEN,
    ...              {"align": 1.0, "report": 0.5, "total": 1.6})
    'took 1.6 s: align 1.0 s, report 0.5 s; total 1.6 s'
    """
    parts = ", ".join(f"{k} {v:.1f} s" for k, v in timings.items() if k != "total")
    total = float(timings.get("total", sum(v for k, v in timings.items() if k != "total")))
    return (page.replace(TIMINGS_TOKEN, f"{parts}; total {total:.1f} s")
            .replace(TOTAL_TOKEN, f"{total:.1f}"))


def numbers_section(numbers: dict[str, Any], timings: bool = True) -> str:
    """A table of the run's numbers (photos, errors, timings, versions).

    Examples
    --------
    >>> "<table>" in numbers_section({"align": {"kept": 3}})
    True

    The times are a placeholder (:data:`TIMINGS_TOKEN`) that :func:`fill_timings` fills in.
    """
    def fmt(v: Any) -> str:
        if isinstance(v, float):
            return f"{v:.4g}" if np.isfinite(v) else "not measured"
        if isinstance(v, dict):
            return ", ".join(f"{k}: {fmt(x)}" for k, x in v.items()) or "none"
        if isinstance(v, (list, tuple)):
            return ", ".join(fmt(x) for x in v) if len(v) <= 12 else \
                ", ".join(fmt(x) for x in v[:12]) + f", ... ({len(v)})"
        return "not measured" if v is None else str(v)

    rows = []
    for group, vals in numbers.items():
        if group in ("warnings", "files", "timings_s", "capture_warnings"):
            continue
        if isinstance(vals, dict):
            for k, v in vals.items():
                if k in ("per_photo",) or v is None:
                    continue
                rows.append((group, k, fmt(v)))
        elif vals is not None:
            rows.append((group, "", fmt(vals)))
    tab = "<table><tr><th>stage</th><th>quantity</th><th>value</th></tr>" + "".join(
        f"<tr><td>{html.escape(a)}</td><td>{html.escape(b)}</td><td>{html.escape(c)}</td></tr>"
        for a, b, c in rows) + "</table>"
    timing = para(f"Time per stage: {TIMINGS_TOKEN}.") if timings else ""
    return section("The numbers", para("Everything also in run.json (errors are relative RMS, "
                                     "fractions of 1; times in seconds).") + timing + tab,
                   "numbers")
