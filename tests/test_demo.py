"""`uvbrdf demo` end to end on a tiny capture (what `make demo` runs, scaled down)."""

from __future__ import annotations

import json
import os
from pathlib import Path

from uvbrdf.cli.main import main


def test_demo_runs_the_pipeline_and_caches_its_capture(tmp_path, monkeypatch, capsys) -> None:
    # a fresh cache for the demo's capture, sharing the tabulated libraries of the usual cache
    cache = tmp_path / "cache"
    cache.mkdir()
    libs = Path(os.environ.get("UVBRDF_CACHE_DIR", "")) / "libraries"
    if os.environ.get("UVBRDF_CACHE_DIR") and libs.is_dir():
        (cache / "libraries").symlink_to(libs)
    monkeypatch.setenv("UVBRDF_CACHE_DIR", str(cache))
    out = tmp_path / "results"
    args = ["demo", "--out", str(out), "--photos", "8", "--size", "480x360", "--mm-per-pixel",
            "4", "--resolution", "coarse", "--holdout", "2", "--regularization", "0",
            "--no-progress"]
    assert main(args) == 0
    printed = capsys.readouterr().out
    assert f"report: {out.absolute() / 'report.html'}" in printed.splitlines()[-1]
    for name in ("library.png", "stack.npz", "reconstruction.npz", "surface/surface.png",
                 "surface/surface.ply", "relit/relit_00.png", "report.json", "report.html",
                 "run.json", "maps/normals.png", "traits/traits.png", "capture/capture.json"):
        assert (out / name).is_file(), name
    rep = json.loads((out / "report.json").read_text())
    cap = rep["capture"]
    assert cap["cached"] is False and Path(cap["folder"]).parent == cache / "demo-captures"
    assert cap["align"]["kept"] >= 6
    assert cap["align"]["camera_centre_error_mm_median"] < 1.0
    assert 0 <= cap["reconstruct"]["normal_error_deg_mean"] < 20
    assert 0 < cap["reconstruct"]["in_sample_relative_rmse"] < 0.5
    assert cap["heldout"]["ours"] > 0 and len(cap["heldout"]["photos"]) == 2
    page = (out / "report.html").read_text(encoding="utf-8")
    assert '<section id="truth">' in page and "<title>uvbrdf demo: a simulated capture" in page
    # the capture is cached: asking for it again does not simulate
    from uvbrdf.cli.commands.demo import demo_capture
    from uvbrdf.library.core import load_library

    folder, cached = demo_capture(load_library("synthetic", "coarse", progress=False), 8, 480,
                                  360, 0, progress=False)
    assert cached and str(folder) == cap["folder"]
    assert not list((cache / "demo-captures").glob(".*partial*"))
