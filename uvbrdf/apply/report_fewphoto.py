r"""The report's sections for the few-photo model (:mod:`uvbrdf.svbrdf.few_photo`).

A capture of about nine flash photos is reconstructed by a nested family -- the flat Lambert +
global-lobe baseline, per-segment GGX lobes, per-pixel normals, per-pixel lobes -- whose level
is chosen per region by leave-one-photo-out with the one-standard-error rule (Hastie,
Tibshirani & Friedman, *The Elements of Statistical Learning*, Sec. 7.10).  These sections show
what a reader needs to trust it: the maps it fitted (:func:`few_photo_materials_section`), how
the level was chosen and where the photos did not see the sample often enough
(:func:`few_photo_choice_section`).  The held-out photo beside the baseline is the common
:func:`uvbrdf.apply.report_sections.heldout_section`.
"""

from __future__ import annotations

import html
from typing import Any

import numpy as np

from uvbrdf.apply.report_html import (
    extent_mm,
    figure_data_uri,
    img_tag,
    imshow_map,
    is_constant,
    map_axes,
    para,
    percentile_or,
    section,
)

__all__ = ["few_photo_materials_section", "few_photo_choice_section", "LEVEL_WORDS"]

#: What each level of the nested family adds, in words for the report.
LEVEL_WORDS = {
    "baseline": "flat normals, a Lambert albedo per pixel and one glossy lobe for the whole "
                "sample",
    "segments": "the baseline's albedo with one GGX lobe per material segment",
    "normals": "segment lobes plus a normal per pixel",
    "full": "segment lobes, a normal and a lobe of its own per pixel",
}
_LEVEL_COLOURS = ("#bbbbbb", "#4c72b0", "#dd8452", "#c44e52")


def few_photo_materials_section(rec: Any) -> str:
    """The few-photo model's maps: albedo (sRGB colour), lobe strength and lobe roughness.

    Examples
    --------
    >>> from uvbrdf.apply.model import FewPhotoResult
    >>> from uvbrdf.capture.simulator.fewphoto_scenes import fewphoto_scene
    >>> from uvbrdf.svbrdf.few_photo import fit_level
    >>> st, _ = fewphoto_scene("card", resolution=12, seed=0)
    >>> s = few_photo_materials_section(FewPhotoResult(fit_level(st, "segments"),
    ...                                                st.capture_geometry))
    >>> '<section id="brdf">' in s and "<img " in s
    True
    """
    import matplotlib.pyplot as plt
    from matplotlib.colors import LogNorm

    from uvbrdf.common.colour import linear_to_srgb8

    m = rec.model
    ext = extent_mm(rec.world_points)
    a = np.asarray(rec.albedo, np.float64)
    top = max(percentile_or(a, 99.5), 1e-12)
    ks = np.clip(np.asarray(rec.ks, np.float64).mean(-1), 0, None)
    rough = np.nan_to_num(np.asarray(m.roughness, np.float64), nan=1.0)
    panels = ["albedo"] + [n for n, v in (("ks", ks), ("rough", rough)) if not is_constant(v)]
    fig, axes = plt.subplots(1, len(panels), figsize=(5.4 * len(panels), 4.6), squeeze=False)
    ax = dict(zip(panels, axes[0], strict=True))
    ax["albedo"].imshow(linear_to_srgb8(a / top), extent=ext, interpolation="nearest")
    ax["albedo"].set_title("diffuse albedo (sRGB, 99.5th percentile = white)")
    map_axes(ax["albedo"], ext)
    if "ks" in ax:
        lo = max(percentile_or(ks[ks > 0], 1, 1e-6), 1e-9) if np.any(ks > 0) else 1e-9
        hi = max(percentile_or(ks, 99.5), 10 * lo)
        imshow_map(ax["ks"], fig, np.clip(ks, lo, hi), ext, "lobe strength k_s (RGB mean)",
                    "k_s (unitless, log scale)", cmap="inferno", norm=LogNorm(lo, hi))
    if "rough" in ax:
        imshow_map(ax["rough"], fig, rough, ext, "lobe roughness α",
                    "α (unitless, 0 = mirror)", cmap="viridis", vmin=0,
                    vmax=max(0.05, percentile_or(rough, 99.5)))
    fig.tight_layout()
    same = []
    if "ks" not in ax:
        same.append(f"the lobe strength k<sub>s</sub> is {percentile_or(ks, 50):.3g} everywhere")
    if "rough" not in ax:
        same.append(f"the roughness α is {percentile_or(rough, 50):.3g} everywhere")
    cal = ("The flash's power is unknown: the photos fix albedo and lobe strength only up to "
           "one common factor, chosen here so that the sample's median lobe is as strong as a "
           "dielectric's (a Fresnel reflectance of 4 % at normal incidence, as for most "
           "plastics, paints and glazes) without the bright albedo exceeding 1; the glTF "
           "material below uses the same factor.")
    text = para("The few-photo model's reflectance, ρ = a/π + k<sub>s</sub> D(θ<sub>h</sub>; α) / "
              "(4 cos θ<sub>i</sub> cos θ<sub>o</sub>), as maps: the Lambert albedo a, "
              "the strength k<sub>s</sub> of the glossy lobe and its roughness α (GGX or "
              f"Beckmann width; small is sharp; median {percentile_or(rough, 50):.2f}). "
              + (("One lobe covers the whole sample: " + " and ".join(same) + ". ")
                 if same else "") + cal)
    return section("Diffuse, specular and roughness", text + img_tag(figure_data_uri(fig),
                                                                    "few-photo maps"), "brdf")


def _cv_table(meta: dict[str, Any]) -> str:
    cv = meta.get("cv") or {}
    levels = list(meta.get("levels") or [])
    mean, se = cv.get("heldout_mean") or [], cv.get("heldout_se") or []
    rows = []
    for lv, mu, s in zip(levels, mean, se, strict=False):
        if not (np.isfinite(mu) and np.isfinite(s)):
            continue
        chosen = " (chosen for the whole sample)" if lv == meta.get("chosen") else ""
        rows.append(f"<tr><td>{html.escape(lv)}{chosen}</td>"
                    f"<td>{html.escape(LEVEL_WORDS.get(lv, ''))}</td>"
                    f"<td>{100 * mu:.1f} ± {100 * s:.1f} %</td></tr>")
    if not rows:
        return para("There were too few photos for the leave-one-photo-out choice; the baseline "
                  "level is used.")
    return ("<table><tr><th>level</th><th>what it fits</th><th>error on the left-out photo "
            "(mean ± standard error over the folds)</th></tr>" + "".join(rows) + "</table>")


def _ordinal(n: int) -> str:
    """1st, 2nd, 3rd, 4th, ... 11th, 12th, 13th, 21st."""
    suffix = "th" if 10 <= n % 100 <= 20 else {1: "st", 2: "nd", 3: "rd"}.get(n % 10, "th")
    return f"{n}{suffix}"


def _plural(n: int, word: str) -> str:
    return f"{n} {word}" + ("" if n == 1 else "s")


def few_photo_choice_section(rec: Any) -> str:
    """How the model's level was chosen (the CV table, in words), the level per region as a
    map and the under-observed pixels as a map.

    Examples
    --------
    >>> from uvbrdf.apply.model import FewPhotoResult
    >>> from uvbrdf.capture.simulator.fewphoto_scenes import fewphoto_scene
    >>> from uvbrdf.svbrdf.few_photo import fit_few_photo
    >>> st, _ = fewphoto_scene("card", resolution=12, seed=0)
    >>> s = few_photo_choice_section(FewPhotoResult(fit_few_photo(st, cv_pixels=12),
    ...                                             st.capture_geometry))
    >>> '<section id="choice">' in s and "one-standard-error" in s
    True
    """
    import matplotlib.pyplot as plt
    from matplotlib.colors import BoundaryNorm, ListedColormap

    from uvbrdf.svbrdf.few_photo_levels import LEVELS, MIN_OBSERVATIONS

    m = rec.model
    meta = rec.meta
    ext = extent_mm(rec.world_points)
    cv = meta.get("cv") or {}
    folds = int(cv.get("folds") or 0)
    stride = int(cv.get("stride") or 1)
    level = np.asarray(m.level, np.int64)
    fig, ax = plt.subplots(1, 2, figsize=(13, 4.8))
    cmap = ListedColormap(list(_LEVEL_COLOURS[:len(LEVELS)]))
    norm = BoundaryNorm(np.arange(len(LEVELS) + 1) - 0.5, len(LEVELS))
    im = ax[0].imshow(level, extent=ext, interpolation="nearest", cmap=cmap, norm=norm)
    # the material regions the level is chosen for, outlined and numbered (one level for the
    # whole sample is then still a map of where the regions lie)
    lab = np.asarray(m.labels, np.float64)
    n_lab = int(lab.max()) + 1 if lab.size else 0
    h_px, w_px = lab.shape
    for r in range(n_lab):
        if n_lab > 1:        # each region's own outline: shared borders coincide
            ax[0].contour((lab == r).astype(float), levels=[0.5], colors="k", linewidths=1.4,
                          extent=[ext[0], ext[1], ext[3], ext[2]], origin="upper")
        rows, cols = np.nonzero(lab == r)
        if rows.size:
            i = int(np.argmin((rows - np.median(rows)) ** 2 + (cols - np.median(cols)) ** 2))
            x = ext[0] + (cols[i] + 0.5) / w_px * (ext[1] - ext[0])
            y = ext[3] + (rows[i] + 0.5) / h_px * (ext[2] - ext[3])
            ax[0].text(x, y, f"region {r}", ha="center", va="center", fontsize=8,
                       bbox={"boxstyle": "round", "fc": "white", "ec": "k", "alpha": 0.85})
    ax[0].set_title("level used at each pixel (material regions outlined)")
    map_axes(ax[0], ext)
    cb = fig.colorbar(im, ax=ax[0], shrink=0.85, ticks=range(len(LEVELS)), label="level")
    cb.ax.set_yticklabels(list(LEVELS))
    nv = m.n_valid
    under_text = ""
    if nv is not None:
        nvf = np.asarray(nv, np.float64)
        imshow_map(ax[1], fig, nvf, ext, "photos that saw each pixel validly", "photos",
                    cmap="Blues", vmin=0, vmax=max(1.0, float(nvf.max())))
        u = np.asarray(m.under_observed, bool)
        if u.any():
            ax[1].contourf(u.astype(float), levels=[0.5, 1.5], colors="none", hatches=["xx"],
                           extent=[ext[0], ext[1], ext[3], ext[2]], origin="upper")
            ax[1].contour(u.astype(float), levels=[0.5], colors="#c33", linewidths=1.2,
                          extent=[ext[0], ext[1], ext[3], ext[2]], origin="upper")
        ax[1].set_title(f"photos per pixel (under {MIN_OBSERVATIONS}: red outline, hatched)")
        uo = meta.get("under_observed") or {}
        share = float(uo.get("share", float(u.mean())))
        if share > 0:
            under_text = (f"{100 * share:.1f} % of the pixels were seen validly (neither "
                          f"clipped nor too dark) by fewer than {MIN_OBSERVATIONS} photos: "
                          "their albedo and lobe are barely constrained, so treat them with "
                          "caution")
            quads = uo.get("share_by_quadrant") or {}
            if quads:
                worst = max(quads, key=lambda k: quads[k])
                under_text += f"; most of them lie in the {worst.replace('-', ' ')} quarter"
            under_text += "."
        else:
            under_text = (f"Every pixel was seen validly (neither clipped nor too dark) by at "
                          f"least {MIN_OBSERVATIONS} photos.")
    else:
        ax[1].axis("off")
    fig.tight_layout()
    shares = meta.get("level_share") or {}
    share_words = ", ".join(f"{lv} {100 * v:.0f} %" for lv, v in shares.items() if v > 0)
    n_reg = len(meta.get("regions") or [])
    words = (
        "With few photos, a model with a normal and a lobe per pixel fits the photos it sees "
        "and then predicts a new photo worse than a simple one. So the model is a ladder of "
        "levels, each adding freedom to the one below. Each level was fitted "
        f"{_plural(folds, 'time')}, each time without one of the photos, and scored on the "
        "photo it did not see: the relative RMS difference between that photo and its "
        "prediction, after one brightness scale (the flash power is unknown), where 0 % is "
        "perfect and 100 % is what predicting a black photo scores. The simplest level within "
        "one standard error of the best is kept (the one-standard-error rule), first for the "
        f"whole sample and then for each of the {_plural(n_reg, 'material region')}: more "
        "detail is used only where the photos show that it predicts better, and only once the "
        "whole sample shows it -- in a region either by a gain of its own or, where the "
        "region's own photos do not predict worse with it, by the whole sample's. "
        + (f"These scores come from a reduced image (every {_ordinal(stride)} pixel), so "
           if stride > 1 else "These scores ")
        + "rank the levels; the check on the held-out photo below measures the result.")
    text = (para(words) + _cv_table(meta)
            + para(f"Level per pixel: {html.escape(share_words or 'none')} of the pixels. "
                 + under_text))
    return section("How the model was chosen", text + img_tag(figure_data_uri(fig),
                                                              "level and observation maps"),
                   "choice")
