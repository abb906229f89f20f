"""`uvbrdf run` on a small simulated capture of raw photos (not a pre-rectified stack)."""

from __future__ import annotations

import json

import numpy as np
import pytest

from uvbrdf.apply.run import DEFAULT_STAGES, RunOptions, Stage, holdout_indices, run_capture
from uvbrdf.cli.main import main
from uvbrdf.errors import UvbrdfError

RUN_ARGS = ["--mm-per-pixel", "4", "--resolution", "coarse", "--holdout", "2", "-k", "6",
            "--regularization", "0", "--no-progress"]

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
    from uvbrdf.capture.simulate import simulate_capture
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


def test_run_points_a_few_photo_capture_to_the_few_photo_model(result) -> None:
    rj = json.loads((result / "run.json").read_text())
    hint = [w for w in rj["warnings"] if "--model auto" in w]
    assert len(hint) == 1 and str(result / "stack.npz") in hint[0], rj["warnings"]
    assert "--model auto --out FEW_PHOTO" in (result / "report.html").read_text(encoding="utf-8")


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
    from uvbrdf.apply.report import browser_check, find_browser

    if find_browser() is None:
        pytest.skip("no Chromium on PATH (Debian: apt-get install chromium; .ci/run installs it)")
    res = browser_check(result / "report.html", tmp_path / "report.png")
    n = (result / "report.html").read_text(encoding="utf-8").count("<img ")
    assert res["images"] == n and res["loaded"] == n, res
    assert res["errors"] == [] and res["console"] == [], res
    assert res["screenshot"].stat().st_size > 10_000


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

    from uvbrdf.apply.report import contact_sheet_section

    meta = {"photos": [f"photos/{i:04d}.png" for i in range(10) if i != 4],
            "dropped": {"photos/0004.png": "blurred (Laplacian variance 1.0 < 0.25 x median 9.0)"}}
    html = contact_sheet_section(capture, SimpleNamespace(meta=meta), ["photos/0007.png"])
    assert html.count('<figure class="kept">') == 8
    assert html.count('<figure class="held">') == 1 and "0007.png: held out" in html
    assert html.count('<figure class="dropped">') == 1
    assert "0004.png: dropped: blurred (Laplacian variance 1.0" in html
    assert "9 kept" in html and "1 dropped" in html
