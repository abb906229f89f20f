"""`uvbrdf demo` end to end on a tiny capture (what `make demo` runs, scaled down)."""

from __future__ import annotations

import json

from uvbrdf.cli.main import main


def test_demo_pipeline_writes_everything(tmp_path, cache_dir) -> None:
    out = tmp_path / "results"
    rc = main(["demo", "--out", str(out), "--photos", "8", "--size", "480x360",
               "--mm-per-pixel", "4", "--resolution", "coarse", "--no-progress"])
    assert rc == 0
    for name in ("library.png", "stack.npz", "reconstruction.npz", "surface.png", "surface.ply",
                 "relit.png", "report.json", "capture/capture.json"):
        assert (out / name).is_file(), name
    rep = json.loads((out / "report.json").read_text())["capture"]
    assert rep["align"]["kept"] >= 6
    assert rep["align"]["camera_centre_error_mm_median"] < 1.0
    assert 0 <= rep["reconstruct"]["normal_error_deg_mean"] < 20
    assert 0 < rep["reconstruct"]["in_sample_relative_rmse"] < 0.5
