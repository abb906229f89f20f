"""`uvbrdf run` on small simulated captures: ten raw photos with the dictionary fit, and nine
rectified photos with the few-photo model (the default for <= 12 photos)."""

from __future__ import annotations

import json

import numpy as np
import pytest

from uvbrdf.apply.run import DEFAULT_STAGES, RunOptions, Stage, holdout_indices, run_capture
from uvbrdf.capture.simulator.fewphoto_scenes import write_fewphoto_capture
from uvbrdf.cli.main import main
from uvbrdf.errors import UvbrdfError

RUN_ARGS = ["--mm-per-pixel", "4", "--resolution", "coarse", "--holdout", "2", "-k", "6",
            "--regularization", "0", "--no-progress", "--model", "dictionary"]

#: every file `uvbrdf run` writes for this capture (6 exemplars)
EXPECTED = ["report.html", "run.json", "stack.npz", "reconstruction.npz",
            "maps/normals.png", "maps/residual.png", "maps/theta_h_min.png",
            "maps/normal_uncertainty.png", "surface/height.npy", "surface/surface.ply",
            "surface/surface.obj", "surface/albedo.png", "surface/surface.png",
            "relit/relit.npy", "relit/lights.json", "traits/traits.npy", "traits/traits.png",
            "traits/traits.json"] + [f"relit/relit_{i:02d}.png" for i in range(4)]


@pytest.fixture(scope="module")
def capture(tmp_path_factory):
    """Ten raw 480 x 360 photos of the target and a sample (simulated, with ground truth)."""
    from uvbrdf.capture.simulator.simulate import simulate_capture
    from uvbrdf.library.core import load_library

    lib = load_library("synthetic", "coarse", progress=False)
    return simulate_capture(tmp_path_factory.mktemp("cap") / "capture", lib, n_photos=10,
                            width=480, height=360, supersample=1, scene_resolution=60,
                            n_novel=1, seed=4)


@pytest.fixture(scope="module")
def result(capture, tmp_path_factory):
    out = tmp_path_factory.mktemp("run") / "scan"
    rc = main(["run", str(capture), "--out", str(out), *RUN_ARGS])
    assert rc == 0
    return out


def test_run_writes_every_output(result, capsys) -> None:
    for name in EXPECTED:
        assert (result / name).is_file(), name
        assert (result / name).stat().st_size > 0, name
    rj = json.loads((result / "run.json").read_text())
    ab = [f for f in rj["files"] if f.startswith("maps/abundance_")]
    assert len(ab) == len(rj["reconstruct"]["exemplars"]) >= 1
    assert set(EXPECTED) - {"run.json"} <= set(rj["files"])
    for f in rj["files"]:
        assert (result / f).is_file(), f
    assert not list(result.parent.glob(".scan.*"))            # no temporary sibling left
    assert rj["align"]["photos"] == 10 and rj["align"]["kept"] >= 8
    assert rj["align"]["reprojection_rms_px_median"] < 0.5
    assert rj["reconstruct"]["photos_held_out"] == 2
    assert rj["reconstruct"]["photos_fitted"] == rj["align"]["kept"] - 2
    ho = rj["heldout"]
    assert 0 < ho["oracle"] < ho["ours"] < 1 and 0 < ho["baseline"] < 1
    assert set(rj["timings_s"]) >= {s.name for s in DEFAULT_STAGES} | {"total"}
    assert rj["versions"]["numpy"] == np.__version__
    assert len(rj["traits"]["area_fraction"]) == 3


def test_a_dictionary_fit_of_few_photos_says_so(result) -> None:
    rj = json.loads((result / "run.json").read_text())
    assert rj["reconstruct"]["model"] == "dictionary"
    hint = [w for w in rj["warnings"] if "--model dictionary" in w]
    assert len(hint) == 1 and "per-pixel dictionary fit" in hint[0], rj["warnings"]
    assert "leave out --model dictionary" in (result / "report.html").read_text(encoding="utf-8")


def test_report_html_shows_each_part(result) -> None:
    page = (result / "report.html").read_text(encoding="utf-8")
    for anchor in ("photos", "boards", "alignment", "normals", "brdf", "abundances", "traits",
                   "trust", "heldout", "surface", "relight", "numbers"):
        assert f'<section id="{anchor}">' in page, anchor
    assert page.index('id="warnings"') < page.index('<section id="photos">')
    assert page.count('<figure class="') == 10                 # one thumbnail per photo
    assert "true normals and materials" in page                 # the floor of the check
    assert 'src="http' not in page and "<link" not in page


def test_report_in_headless_browser(result, tmp_path) -> None:
    from uvbrdf.apply.report import find_browser

    if find_browser() is None:
        pytest.skip("no Chromium on PATH (Debian: apt-get install chromium; .ci/run installs it)")
    assert_report_reads_well(result, tmp_path)


def assert_report_reads_well(out, tmp_path) -> dict:
    """The report in headless Chromium: every image decodes, no script error, no ``None`` or
    ``nan`` in the text, no blank figure panel, and its run time is run.json's."""
    import re

    from uvbrdf.apply.report import browser_check

    page = (out / "report.html").read_text(encoding="utf-8")
    res = browser_check(out / "report.html", tmp_path / "report.png")
    n = page.count("<img ")
    assert res["images"] == n and res["loaded"] == n, res
    assert res["errors"] == [] and res["console"] == [], res
    assert res["screenshot"].stat().st_size > 10_000
    words = re.findall(r"[A-Za-z]+", res["text"])
    assert "None" not in words and "nan" not in [w.lower() for w in words], \
        [res["text"][max(0, i - 60):i + 60] for i in [res["text"].find("None"),
                                                     res["text"].lower().find("nan")]]
    assert "{{uvbrdf:" not in res["text"]
    blank = blank_panels(page)
    assert blank == [], blank
    rj = json.loads((out / "run.json").read_text())
    total = f"{rj['timings_s']['total']:.1f}"
    assert f"the run took {total} s" in res["text"] and f"total {total} s" in res["text"]
    return res


def blank_panels(page: str, min_px: int = 40, share: float = 0.97) -> list[str]:
    """Figure panels of a report that are one flat colour: each figure is cut into panels at
    its all-white columns and then rows; a panel where one colour (to 32 levels a channel)
    covers more than ``share`` of its non-white pixels is blank (a uniform map scores 0.97 or
    more, as does a map of 0-5 % on a 0-300 % colour scale (0.98); an abundance map with its
    exemplar in a few per cent of the pixels 0.93-0.96, real few-photo maps at most 0.77)."""
    import base64
    import io
    import re

    from PIL import Image

    def runs(ink):
        idx = np.flatnonzero(np.diff(np.concatenate([[0], ink.astype(int), [0]])))
        return [(a, b) for a, b in zip(idx[::2], idx[1::2], strict=True) if b - a >= min_px]

    out = []
    for k, (alt, uri) in enumerate(re.findall(
            r'<img class="fig" src="data:image/png;base64,([^"]+)" alt="([^"]*)"', page)):
        uri, alt = alt, uri
        im = np.asarray(Image.open(io.BytesIO(base64.b64decode(uri))).convert("RGB"))
        ink = np.any(im < 245, axis=-1)
        for c0, c1 in runs(ink.any(axis=0)):
            for r0, r1 in runs(ink[:, c0:c1].any(axis=1)):
                px = im[r0:r1, c0:c1].reshape(-1, 3)
                px = px[np.any(px < 245, axis=-1)]
                if px.size == 0:
                    continue
                _, counts = np.unique(px // 32, axis=0, return_counts=True)
                if counts.max() > share * len(px):
                    out.append(f"figure {k} ({alt}): panel rows {r0}-{r1}, columns {c0}-{c1}")
    return out


def test_gltf_material_has_no_metal_specks(result) -> None:
    """The glTF fit of the run's reconstruction: metallic is 0 or 1, and no metal pixel sits
    among dielectric ones (before, texels the glTF model cannot reproduce took metallic
    0.3-1.0 amid neighbours of 0.0-0.1 and rendered as dark specks)."""
    from scipy.ndimage import uniform_filter

    from uvbrdf.apply.pbr import fit_gltf_material
    from uvbrdf.svbrdf.result import Reconstruction

    m = fit_gltf_material(Reconstruction.load(result / "reconstruction.npz"))
    met = m["metallic"]
    assert set(np.unique(met).tolist()) <= {0.0, 1.0}
    neighbours = np.rint(9 * uniform_filter(met.astype(float), 3, mode="constant") - met)
    assert not np.any((met == 1) & (neighbours < 2)), neighbours[met == 1]
    assert np.all(np.isfinite(m["base_color"])) and np.all(np.isfinite(m["roughness"]))


def test_existing_output_is_refused(result, capture, capsys) -> None:
    before = (result / "run.json").read_bytes()
    assert main(["run", str(capture), "--out", str(result), *RUN_ARGS]) == 2
    err = capsys.readouterr().err
    assert "already exists" in err and "--force" in err
    assert (result / "run.json").read_bytes() == before


def test_force_replaces_the_output_whole(capture, tmp_path) -> None:
    out = tmp_path / "scan"
    out.mkdir()
    (out / "old.txt").write_text("from an earlier run")
    note = Stage("note", lambda ctx: ctx.path("note.txt").write_text("new"))
    with pytest.raises(UvbrdfError, match="already exists"):
        run_capture(capture, out, RunOptions(progress=False), stages=[note])
    ctx = run_capture(capture, out, RunOptions(progress=False), stages=[note], force=True)
    assert sorted(p.name for p in out.iterdir()) == ["note.txt", "run.json"]
    assert ctx.work == out.absolute() and sorted(p.name for p in tmp_path.iterdir()) == ["scan"]


def test_failing_stage_leaves_nothing(capture, tmp_path) -> None:
    def boom(ctx):
        raise UvbrdfError("stage failed on purpose")

    out = tmp_path / "scan"
    stages = [s for s in DEFAULT_STAGES if s.name == "align"] + [Stage("boom", boom)]
    with pytest.raises(UvbrdfError, match="on purpose"):
        run_capture(capture, out, RunOptions(pixel_size_m=4e-3, progress=False), stages=stages)
    assert not out.exists() and list(tmp_path.iterdir()) == []


def test_bad_inputs(tmp_path, capsys) -> None:
    empty = tmp_path / "empty"
    empty.mkdir()
    assert main(["run", str(empty), "--out", str(tmp_path / "o")]) == 2
    # a folder without capture.json goes through `uvbrdf init`, which finds no photos in it
    assert "no photos here" in capsys.readouterr().err
    assert not (tmp_path / "o").exists() and sorted(p.name for p in tmp_path.iterdir()) == \
        ["empty"]
    assert main(["run", str(tmp_path / "nope"), "--out", str(tmp_path / "o")]) == 2
    assert "no such capture folder" in capsys.readouterr().err
    assert main(["run", str(empty), "--out", str(empty / "inside")]) == 2
    assert "inside the capture folder" in capsys.readouterr().err
    assert main(["run", str(empty), "--out", str(tmp_path / "o"), "--mm-per-pixel", "0"]) == 2
    assert "--mm-per-pixel" in capsys.readouterr().err
    assert main(["run", str(empty), "--out", str(tmp_path / "o"), "--holdout", "-1"]) == 2
    assert "--holdout" in capsys.readouterr().err
    assert main(["run", str(empty), "--out", str(tmp_path / "o"), "--regularization", "x"]) == 2
    assert "--regularization" in capsys.readouterr().err
    with pytest.raises(UvbrdfError, match="no stage 'nope'"):
        run_capture(empty, tmp_path / "o", RunOptions(progress=False),
                    extra_stages=[("nope", Stage("x", lambda c: None))])


def test_holdout_indices_spread_and_bounded() -> None:
    h = holdout_indices(100, 5)
    assert h.tolist() == [16, 33, 50, 66, 82]           # evenly spread, never the ends
    assert holdout_indices(7, 4).tolist() == [3] and holdout_indices(6, 4).size == 0
    assert holdout_indices(40, 0).size == 0


def test_contact_sheet_marks_kept_held_and_dropped(capture) -> None:
    from types import SimpleNamespace

    from uvbrdf.apply.report_sections import contact_sheet_section

    meta = {"photos": [f"photos/{i:04d}.png" for i in range(10) if i != 4],
            "dropped": {"photos/0004.png": "blurred (Laplacian variance 1.0 < 0.25 x median 9.0)"}}
    html = contact_sheet_section(capture, SimpleNamespace(meta=meta), ["photos/0007.png"])
    assert html.count('<figure class="kept">') == 8
    assert html.count('<figure class="held">') == 1 and "0007.png: held out" in html
    assert html.count('<figure class="dropped">') == 1
    assert "0004.png: dropped: blurred (Laplacian variance 1.0" in html
    assert "9 kept" in html and "1 dropped" in html


# ------------------------------------------------------------------------------------------------
# nine rectified photos: the few-photo model from start to end
# ------------------------------------------------------------------------------------------------
FEW_EXPECTED = ["report.html", "run.json", "stack.npz", "few_photo.npz", "maps/normals.png",
                "maps/albedo.png", "maps/roughness.png", "maps/level.png",
                "maps/under_observed.png", "surface/height.npy", "surface/surface.ply",
                "surface/albedo.png", "relit/relit.npy", "traits/traits.npy",
                "material/material.glb", "material/material.json", "material/base_color.png"]


@pytest.fixture(scope="module")
def few_result(tmp_path_factory):
    import contextlib
    import io

    cap = write_fewphoto_capture(tmp_path_factory.mktemp("fewcap") / "capture")
    out = tmp_path_factory.mktemp("fewrun") / "scan"
    buf = io.StringIO()
    with contextlib.redirect_stdout(buf):
        rc = main(["run", str(cap), "--out", str(out), "--mm-per-pixel", f"{80 / 24:.6f}",
                   "--resolution", "coarse", "--no-image", "--no-progress"])
    assert rc == 0
    return out, buf.getvalue()


def test_nine_photos_run_the_few_photo_model_end_to_end(few_result) -> None:
    out, printed = few_result
    for name in FEW_EXPECTED:
        assert (out / name).is_file() and (out / name).stat().st_size > 0, name
    assert not (out / "reconstruction.npz").exists()
    rj = json.loads((out / "run.json").read_text())
    r = rj["reconstruct"]
    assert r["model"] == "few-photo" and r["photos_fitted"] == 8 and r["photos_held_out"] == 1
    assert r["chosen"] in ("baseline", "segments", "normals", "full")
    assert abs(sum(r["level_share"].values()) - 1) < 1e-6
    assert 0 < r["in_sample_error"] < 1 and 0 < r["in_sample_error_all"] < 1
    ho = rj["heldout"]
    assert ho["metric"] == "scaled" and len(ho["photos"]) == 1
    assert 0 < ho["ours"] < 1 and 0 < ho["baseline"] < 1
    # the surface, relighting, traits and glTF come from the model
    from uvbrdf.svbrdf.few_photo import FewPhotoModel

    model = FewPhotoModel.load(out / "few_photo.npz")
    assert model.shape == (24, 24)
    assert np.load(out / "traits" / "traits.npy").shape == (24, 24, 3)
    mat = json.loads((out / "material" / "material.json").read_text())
    assert mat["fit"]["capture"]["rel_rmse"] < 0.6       # the glTF maps re-render the model
    assert "baseline_rel_rmse" not in mat["fit"]["capture"]
    # the one printed line: level shares and the held-out error against the baseline
    line = [ln for ln in printed.splitlines() if "few-photo model, level per region:" in ln]
    assert len(line) == 1 and "of the pixels" in line[0], printed
    assert f"held-out photo error {100 * ho['ours']:.1f} % vs the baseline " \
           f"{100 * ho['baseline']:.1f} %" in line[0]


def test_few_photo_report_sections(few_result) -> None:
    out, _ = few_result
    page = (out / "report.html").read_text(encoding="utf-8")
    for anchor in ("photos", "alignment", "normals", "brdf", "choice", "traits", "heldout",
                   "surface", "relight", "material", "numbers"):
        assert f'<section id="{anchor}">' in page, anchor
    for anchor in ("abundances", "trust"):
        assert f'<section id="{anchor}">' not in page, anchor
    assert "What to know about this capture" in page
    choice = page[page.index('<section id="choice">'):page.index('<section id="traits">')]
    for lv in ("baseline", "segments", "normals", "full"):      # the CV table, in words
        assert f"<td>{lv}" in choice, lv
    assert "one-standard-error rule" in choice and "±" in choice
    assert 'alt="level and observation maps"' in choice and "Level per pixel: " in choice
    assert "were seen validly" in choice or "Every pixel was seen validly" in choice
    held = page[page.index('<section id="heldout">'):page.index('<section id="surface">')]
    assert "(the baseline), fitted to the same photos" in held and "<td>this reconstruction" in held
    assert "difference of each prediction from the photo" in held
    assert "99th percentile of the differences" in held
    assert "over the valid pixels" in page and "over all pixels" in page
    import re

    words = re.sub(r'src="data:[^"]+"', "", page)             # the text, not the images
    assert "mix of 1 exemplars" not in words and not re.search(r"\b1th\b", words)
    assert "reprojection" not in page.split('<section id="alignment">')[1].split("</section>")[0]


def test_few_photo_report_in_headless_browser(few_result, tmp_path) -> None:
    from uvbrdf.apply.report import find_browser

    if find_browser() is None:
        pytest.skip("no Chromium on PATH (Debian: apt-get install chromium; .ci/run installs it)")
    assert_report_reads_well(few_result[0], tmp_path)


def test_capture_warnings_open_the_report(tmp_path) -> None:
    """init's warnings (run.json's ``capture_warnings``) head the "What to know" box."""
    cap = write_fewphoto_capture(tmp_path / "cap", resolution=12)
    stages = [s for s in DEFAULT_STAGES if s.name in ("align", "report")]
    note = "3 photos have no exposure in their EXIF; assumed equal"
    doc = json.loads((cap / "capture.json").read_text())
    doc["intake"] = {"warnings": [note]}              # as `uvbrdf init` records them
    (cap / "capture.json").write_text(json.dumps(doc))
    run_capture(cap, tmp_path / "out", RunOptions(pixel_size_m=0.08 / 12, progress=False),
                stages=stages)
    page = (tmp_path / "out" / "report.html").read_text(encoding="utf-8")
    box = page[page.index('id="warnings"'):page.index("</div>", page.index('id="warnings"'))]
    assert "What to know about this capture" in box and note in box
    assert page.index(note) < page.index('<section id="photos">')
    rj = json.loads((tmp_path / "out" / "run.json").read_text())
    assert rj["capture_warnings"] == [note] and note not in rj["warnings"]
