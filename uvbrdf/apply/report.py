"""The report of one capture: a single self-contained HTML page (images embedded as data URIs).

Each ``*_section`` function takes the objects of the pipeline (capture folder, aligned stack,
reconstruction, surface, renders) and returns an HTML fragment; matplotlib figures carry labelled
axes and colourbars with units (millimetres and degrees at this edge, as everywhere in plots).
:func:`build_report` assembles them for :func:`uvbrdf.apply.run.run_capture`.

The page needs no network: no external scripts, styles or fonts.  A small inline script records
how many images decoded (``naturalWidth > 0``) and any script error into the element
``#selfcheck`` (``data-images``, ``data-loaded``, ``data-errors``), so that a headless browser can
check the page the way a person sees it (``tests/test_report.py``).

What the sections show follows the paper: the input photos and the board detections and
reprojection errors of Sec. 4's alignment; the normal map (Fig. 5b colours, RGB = (n + 1)/2);
the SV-BRDF as diffuse albedo, specular peak and GGX roughness; the abundances of the K exemplars
(Eq. 5); the material-trait map of Sec. 5.2 (Fig. 7); where the univariate samples pin the result
down (the smallest :math:`\\theta_h` each pixel saw, the residual, the normal uncertainty); a check
on photos the reconstruction did not see against the flat-normal Lambert + lobe baseline; the
surface of Sec. 5.1 and renders under novel lights.
"""

from __future__ import annotations

import html
from pathlib import Path
from typing import Any

import numpy as np

from uvbrdf.apply.report_html import render_page
from uvbrdf.apply.report_sections import (
    TOTAL_TOKEN,
    abundances_section,
    alignment_section,
    contact_sheet_section,
    detections_section,
    heldout_section,
    material_section,
    materials_section,
    normals_section,
    numbers_section,
    relight_section,
    surface_section,
    traits_section,
    trust_section,
)
from uvbrdf.common.moved import moved_names
from uvbrdf.common.progress import progress_bar
from uvbrdf.errors import UvbrdfError

__all__ = ["build_report", "find_browser", "browser_check"]

#: names this module used to re-export, each now imported from where it is defined (a
#: DeprecationWarning on first use here; they go in the next release)
__getattr__ = moved_names(__name__, {
    **{n: f"uvbrdf.apply.report_html.{n}" for n in (
        "extent_mm", "figure_data_uri", "img_tag", "jpeg_data_uri", "png_data_uri", "section")},
    **{n: f"uvbrdf.apply.report_sections.{n}" for n in (
        "fill_timings", "specular_peak", "TIMINGS_TOKEN")},
})


def build_report(ctx: Any, progress: bool = False) -> str:
    """The report of a :class:`uvbrdf.apply.run.RunContext` after the pipeline's stages.

    The sections follow the model the run fitted (:mod:`uvbrdf.apply.model`): the dictionary
    fit's abundances and confidence maps, or the few-photo model's choice of level and its
    under-observed pixels.  The run's times are placeholders (:data:`TIMINGS_TOKEN`) that
    :func:`uvbrdf.apply.run.run_capture` fills in once the run has ended, from the same clock
    as run.json.

    Examples
    --------
    >>> # see tests/test_run.py (OUT/report.html of `uvbrdf run`)
    """
    from uvbrdf.apply.model import is_few_photo
    from uvbrdf.apply.report_fewphoto import few_photo_choice_section, few_photo_materials_section
    from uvbrdf.surface.mesh import pbr_maps

    rec, stack = ctx.rec, ctx.stack
    few = rec is not None and is_few_photo(rec)
    held_names = list(rec.meta.get("heldout_photos", [])) if rec is not None else []
    warn = list(ctx.numbers.get("capture_warnings") or [])
    warn += [w for w in ctx.warnings if w not in warn]
    rn = ctx.numbers.get("reconstruct") or {}
    in_sample = (rn.get("in_sample_error"), rn.get("in_sample_error_all"))
    builders: list[tuple[str, Any]] = []
    if ctx.capture_dir is not None and stack is not None:
        builders += [("contact sheet", lambda: contact_sheet_section(
            ctx.capture_dir, stack, held_names, progress=progress)),
                     ("board detections", lambda: detections_section(ctx.capture_dir, stack))]
    if stack is not None:
        builders.append(("alignment", lambda: alignment_section(stack, held_names)))
    if rec is not None:
        builders.append(("normals", lambda: normals_section(rec)))
        if few:
            builders += [("materials", lambda: few_photo_materials_section(rec)),
                         ("choice", lambda: few_photo_choice_section(rec))]
        else:
            metallic = None
            if ctx.traits is not None:
                from uvbrdf.library.synthetic import TRAITS
                metallic = np.asarray(ctx.traits)[..., list(TRAITS).index("metal+metallic-paint")]
            rough = pbr_maps(rec, metallic)["roughness"]
            builders += [("materials", lambda: materials_section(rec, rough)),
                         ("abundances", lambda: abundances_section(rec))]
        builders.append(("traits", lambda: traits_section(rec, ctx.traits, few)))
        if not few:
            builders.append(("trust", lambda: trust_section(rec, warn)))
        builders += [
            ("held-out", lambda: heldout_section(ctx.check, rec, stack, in_sample)),
            ("surface", lambda: surface_section(ctx.images.get("surface"),
                                                ctx.numbers.get("surface"))),
            ("relight", lambda: relight_section(
                ctx.relit, rec.world_points, ctx.options.camera_m,
                ctx.extra.get("relit_exposure"),
                model_words="the few-photo model's albedo and glossy lobe" if few else None)),
            ("material", lambda: material_section(
                ctx.work / "material" if "material_files" in ctx.numbers else None)),
        ]
    builders.append(("numbers", lambda: numbers_section(ctx.numbers)))
    it = progress_bar(builders, desc="report", show=progress, unit="section", leave=False)
    sections = [make() for _, make in it]
    for extra in ctx.extra.get("report_sections", []):
        sections.insert(-1, extra)
    for w in warn:
        if w not in (ctx.numbers.get("capture_warnings") or []):
            ctx.warn(w)
    ctx.numbers["warnings"] = list(ctx.warnings)
    title = ctx.extra.get("title") or \
        f"uvbrdf report: {Path(str(ctx.capture_dir or ctx.source)).name}"
    model = ("the few-photo model (a flat Lambert + lobe baseline refined where the photos "
             "support it)" if few else "the per-pixel dictionary fit (Hui et al. 2017)")
    sub = (f"Reflectance capture from flash photos with {model}: "
           f"{ctx.numbers.get('align', {}).get('kept', '?')} photos aligned, "
           f"{rec.shape[1] if rec is not None else '?'} x "
           f"{rec.shape[0] if rec is not None else '?'} pixels of "
           f"{stack.pixel_size * 1e3:.2g} mm; the run took {TOTAL_TOKEN} s.")
    facts = [_error_fact(in_sample, few)] if in_sample[0] is not None else []
    return render_page(title, warn, sections, sub, facts)


def _error_fact(in_sample: tuple[Any, Any], few: bool) -> str:
    """The in-sample errors over the valid pixels and over all pixels, in one sentence."""
    v, a = in_sample
    out = (f"The model misses the photos it was fitted to by {100 * v:.1f} % over the valid "
           "pixels (neither clipped at white nor too dark: what the fit uses)")
    if a is not None and np.isfinite(a):
        out += f" and by {100 * a:.1f} % over all pixels of the sample"
    out += " (relative RMS" + (", after one brightness scale" if few else "") + \
        "; 0 % is a perfect fit, 100 % what a black image scores)."
    return out


# ------------------------------------------------------------------------------------------------
# checking the page the way a person sees it
# ------------------------------------------------------------------------------------------------
BROWSERS: tuple[str, ...] = ("chromium", "chromium-browser", "google-chrome", "chrome")


def find_browser() -> str | None:
    """Path of a Chromium-family browser on ``PATH`` (``$UVBRDF_BROWSER`` first), or None.

    Examples
    --------
    >>> b = find_browser()
    >>> b is None or Path(b).name != ""
    True
    """
    import os
    import shutil

    env = os.environ.get("UVBRDF_BROWSER")
    for name in ((env,) if env else ()) + BROWSERS:
        p = shutil.which(name)
        if p:
            return p
    return None


def browser_check(page: str | Path, screenshot: str | Path | None = None,
                  browser: str | None = None, window: tuple[int, int] = (1280, 2400),
                  timeout_s: float = 120.0) -> dict[str, Any]:
    """Open a report in headless Chromium: count decoded images, collect errors, screenshot.

    Runs the browser twice with a fresh profile (``--dump-dom``, then ``--screenshot``); the
    page's inline script writes the image counts and script errors into ``#selfcheck``
    (module docstring); console messages come from the browser's log (``--enable-logging``).

    Returns
    -------
    dict with ``images``, ``loaded`` (ints), ``errors`` (script errors), ``console`` (console
    lines of the log), ``text`` (the rendered page's text: the DOM without its tags, scripts
    and styles) and ``screenshot`` (Path or None).

    Examples
    --------
    >>> # see tests/test_report.py (skipped where no browser is installed)
    """
    import json
    import re
    import subprocess
    import tempfile

    exe = browser or find_browser()
    if exe is None:
        raise UvbrdfError("browser_check: no Chromium found; install it (Debian: apt-get install "
                          "chromium) or set UVBRDF_BROWSER")
    url = Path(page).resolve().as_uri()
    with tempfile.TemporaryDirectory(prefix="uvbrdf-browser-") as prof:
        base = [exe, "--headless", "--no-sandbox", "--disable-gpu", "--disable-quic",
                "--no-first-run", "--disable-background-networking",
                "--disable-component-update", "--disable-sync", "--hide-scrollbars",
                f"--user-data-dir={prof}", "--enable-logging=stderr", "--v=0",
                f"--window-size={window[0]},{window[1]}"]
        r = subprocess.run(base + ["--virtual-time-budget=10000", "--dump-dom", url],
                           capture_output=True, text=True, timeout=timeout_s)
        m = re.search(r'<p id="selfcheck"([^>]*)>', r.stdout)
        if r.returncode != 0 or m is None:
            raise UvbrdfError(f"browser_check: {exe} could not load {page} (exit "
                              f"{r.returncode}): {r.stderr.strip()[-300:]}")
        attrs = dict(re.findall(r'data-([a-z]+)="([^"]*)"', m.group(1)))
        body = re.sub(r"<(script|style)\b.*?</\1>", " ", r.stdout, flags=re.S | re.I)
        text = html.unescape(re.sub(r"\s+", " ", re.sub(r"<[^>]+>", " ", body))).strip()
        console = [ln for ln in r.stderr.splitlines() if "CONSOLE" in ln]
        shot = None
        if screenshot is not None:
            shot = Path(screenshot).resolve()
            shot.parent.mkdir(parents=True, exist_ok=True)
            r2 = subprocess.run(base + [f"--screenshot={shot}", url], capture_output=True,
                                text=True, timeout=timeout_s)
            console += [ln for ln in r2.stderr.splitlines() if "CONSOLE" in ln]
            if r2.returncode != 0 or not shot.is_file():
                raise UvbrdfError(f"browser_check: no screenshot from {exe} (exit "
                                  f"{r2.returncode}): {r2.stderr.strip()[-300:]}")
    return {"images": int(attrs.get("images", -1)), "loaded": int(attrs.get("loaded", -1)),
            "errors": json.loads(html.unescape(attrs.get("errors", "[]"))), "console": console,
            "text": text, "screenshot": shot}
