"""The HTML report: its sections on a tiny reconstruction, and the page in a headless browser."""

from __future__ import annotations

import base64
import re

import numpy as np
import pytest

from uvbrdf.apply.edit import _doc_reconstruction
from uvbrdf.apply.report import browser_check, find_browser
from uvbrdf.apply.report_html import img_tag, png_data_uri, render_page
from uvbrdf.apply.report_sections import (
    abundances_section,
    alignment_section,
    heldout_section,
    materials_section,
    normals_section,
    numbers_section,
    relight_section,
    specular_peak,
    surface_section,
    traits_section,
    trust_section,
)
from uvbrdf.apply.run import heldout_check
from uvbrdf.capture.stack import AlignedStack
from uvbrdf.errors import UvbrdfError
from uvbrdf.svbrdf.baseline import fit_baseline


def _stack(rec, q: int = 5) -> AlignedStack:
    """Photos of the doc reconstruction rendered with flashes at a few positions."""
    cams = np.array([[0.02 * np.cos(a), 0.02 * np.sin(a), 0.3] for a in np.linspace(0, 6, q)])
    imgs = np.stack([rec.render(c, c + [0.01, 0, 0], 1.0) for c in cams])
    meta = {"photos": [f"photos/{i:04d}.png" for i in range(q)],
            "dropped": {"photos/0099.png": "boards not found: B (need 4)"},
            "reprojection_rms_px": [0.1 + 0.01 * i for i in range(q)],
            "homography_rms_px": [0.2] * q}
    return AlignedStack(imgs, np.ones(imgs.shape[:3], bool), rec.world_points, cams,
                        cams + [0.01, 0, 0], np.ones((q, 3)), rec.pixel_size, meta=meta)


@pytest.fixture(scope="module")
def page_parts():
    rec = _doc_reconstruction()
    stack = _stack(rec)
    base = fit_baseline(stack)
    chk = heldout_check(stack, rec, [1, 3], base)
    traits = np.zeros(rec.shape + (3,), np.float32)
    traits[:, :3, 1] = 1
    traits[:, 3:, 2] = 1
    relit = [(np.array([0.1, 0.0, 0.25]), rec.render([0, 0, 0.3], [0.1, 0, 0.25], 1.0))]
    sections = [alignment_section(stack, ["photos/0001.png"]), normals_section(rec),
                materials_section(rec), abundances_section(rec), traits_section(rec, traits),
                trust_section(rec, []), heldout_section(chk, rec, stack),
                surface_section(np.full((40, 60, 3), 200, np.uint8)),
                relight_section(relit, rec.world_points, [0, 0, 0.3]),
                numbers_section({"align": {"kept": 5, "dropped": {"x": "why"}}, "seconds": 1.5})]
    return rec, stack, chk, sections


def test_data_uris_and_tags() -> None:
    uri = png_data_uri(np.arange(12, dtype=np.uint8).reshape(3, 4))
    raw = base64.b64decode(uri.split(",", 1)[1])
    assert raw[:8] == b"\x89PNG\r\n\x1a\n"
    with pytest.raises(UvbrdfError, match="uint8"):
        png_data_uri(np.zeros((2, 2)))
    with pytest.raises(UvbrdfError, match="self-contained"):
        img_tag("https://example.org/x.png", "remote")


def test_specular_peak_of_lambertian_and_glossy() -> None:
    rec = _doc_reconstruction()
    diffuse, peak = specular_peak(rec)
    assert np.allclose(diffuse[:, :3], 0.8, atol=1e-5) and np.allclose(diffuse[:, 3:], 0.2,
                                                                       atol=1e-5)
    assert np.allclose(peak, 0.0, atol=1e-6)           # Lambertian: no lobe above the floor
    glossy = rec.exemplar_table.copy()
    uni = rec.grid.univariate_indices()
    glossy[0, uni[0]] += 5.0                            # a peak at theta_h = 0 on the first atom
    import dataclasses
    _, peak2 = specular_peak(dataclasses.replace(rec, exemplar_table=glossy))
    assert np.allclose(peak2[:, :3], 5.0, atol=1e-4) and np.allclose(peak2[:, 3:], 0, atol=1e-6)


def test_heldout_check_scores_truth_better_than_baseline(page_parts) -> None:
    rec, stack, chk, _ = page_parts
    assert chk["photos"] == [1, 3]
    assert chk["ours"] < 1e-5                      # the photos were rendered by rec itself
    assert chk["baseline"] is not None and chk["baseline"] >= chk["ours"]
    assert len(chk["per_photo"]["ours"]) == 2 and chk["oracle"] is None
    with pytest.raises(UvbrdfError, match="no held-out"):
        heldout_check(stack, rec, [])


def test_sections_have_titles_images_and_explanations(page_parts) -> None:
    rec, stack, chk, sections = page_parts
    for s in sections:
        assert re.match(r'<section id="[a-z]+"><h2>', s)
    joined = "\n".join(sections)
    for name in rec.exemplar_names:                 # abundance maps are named by exemplar
        assert name in sections[3]
    assert "baseline" in sections[6] and "100 %" in sections[6]     # what the error means
    assert "fabric+diffuse-paint" in sections[4]                    # trait legend
    assert "θ_h" in sections[5]
    assert "src=\"http" not in joined and "<link" not in joined
    page = render_page("report", ["a warning"], sections)
    assert page.index("a warning") < page.index('<section id="alignment">')
    n_img = page.count("<img ")
    # one figure in each section but the numbers and the normals: the doc sample is one
    # tilted plane, said in words instead of a uniform map
    assert n_img == 8 and "same everywhere (tilted 5.7 deg" in sections[1]
    # every novel-light panel is at least 400 px wide: the figure is 2 x 1.25 x 450 / 100 in
    m = re.search(r'<section id="relight">.*?src="data:image/png;base64,([^"]+)"', page, re.S)
    from io import BytesIO

    from PIL import Image
    w, h = Image.open(BytesIO(base64.b64decode(m.group(1)))).size
    assert w >= 400 and h >= 400


def test_page_in_headless_browser(page_parts, tmp_path) -> None:
    if find_browser() is None:
        pytest.skip("no Chromium on PATH (Debian: apt-get install chromium; .ci/run installs it)")
    *_, sections = page_parts
    page = tmp_path / "report.html"
    page.write_text(render_page("report", [], sections), encoding="utf-8")
    res = browser_check(page, tmp_path / "shot.png", window=(1000, 1400))
    assert res["images"] == page.read_text().count("<img ") and res["images"] == 8
    assert res["loaded"] == res["images"], res
    assert res["errors"] == [] and res["console"] == [], res
    words = re.findall(r"[A-Za-z]+", res["text"])
    assert "None" not in words and "nan" not in [w.lower() for w in words]
    from PIL import Image
    shot = np.asarray(Image.open(res["screenshot"]).convert("RGB"))
    assert shot.shape[:2] == (1400, 1000)
    assert shot.std() > 10                      # not a blank page


def test_browser_reports_a_broken_image(tmp_path) -> None:
    """The check can fail: an undecodable image is counted as not loaded."""
    if find_browser() is None:
        pytest.skip("no Chromium on PATH (Debian: apt-get install chromium; .ci/run installs it)")
    good = img_tag(png_data_uri(np.zeros((4, 4), np.uint8)), "ok")
    bad = '<img class="fig" src="data:image/png;base64,AAAA" alt="broken">'
    page = tmp_path / "broken.html"
    page.write_text(render_page("broken", [], [f'<section id="x"><h2>x</h2>{good}{bad}'
                                               "</section>"]), encoding="utf-8")
    res = browser_check(page)
    assert res["images"] == 2 and res["loaded"] == 1


def test_numbers_have_no_none_nan_or_second_clock() -> None:
    from uvbrdf.apply.report_sections import TIMINGS_TOKEN, fill_timings

    s = numbers_section({"reconstruct": {"strength": None, "in_sample_error": float("nan"),
                                         "chosen": "segments"}, "seconds": None,
                         "timings_s": {"align": 1.0, "total": 2.0}})
    assert "None" not in s and "nan" not in s and "segments" in s
    assert TIMINGS_TOKEN in s and "align" not in s.split(TIMINGS_TOKEN)[1][:60]
    filled = fill_timings(s, {"align": 1.0, "report": 0.5, "total": 1.75})
    assert "align 1.0 s, report 0.5 s; total 1.8 s" in filled and "{{uvbrdf:" not in filled


def test_rectified_alignment_has_no_empty_panel(page_parts) -> None:
    rec, stack, *_ = page_parts
    import dataclasses

    bare = dataclasses.replace(stack, meta={"photos": stack.meta["photos"]})
    s = alignment_section(bare, ["photos/0001.png"])
    assert "already rectified" in s and "no reprojection errors" not in s
    assert s.count("<img ") == 1


def test_heldout_difference_maps_on_a_stated_robust_scale(page_parts) -> None:
    rec, stack, chk, _ = page_parts
    s = heldout_section(chk, rec, stack, in_sample=(0.02, 0.14))
    assert "99th percentile of the differences" in s
    assert "2.0 % over the valid pixels" in s and "14.0 % over all pixels" in s
    assert "cross-validation" not in s                     # a score that ranks, not measures
    one = dict(chk, photos=chk["photos"][:1],
               per_photo={k: v[:1] for k, v in chk["per_photo"].items()})
    assert "1 photo, from the middle of the capture, was" in heldout_section(one, rec, stack)


def test_singular_exemplar() -> None:
    import dataclasses

    rec = _doc_reconstruction()
    one = dataclasses.replace(rec, abundances=rec.abundances[:, :, :1],
                              exemplar_names=rec.exemplar_names[:1],
                              exemplar_table=rec.exemplar_table[:1])
    s = abundances_section(one)
    assert "mix of 1 exemplars" not in s and "multiple of one exemplar" in s
