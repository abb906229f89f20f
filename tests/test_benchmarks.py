"""The scale benchmarks' arithmetic counts, the cross-validation's stacked folds, and the
benchmark scripts' quick mode (``benchmarks/run_all.py --quick``)."""

from __future__ import annotations

import importlib.util
import json
import os
import subprocess
import sys
from pathlib import Path

import numpy as np
import pytest

from uvbrdf.brdf.grid import Grid
from uvbrdf.brdf.models import CookTorrance, Lambert
from uvbrdf.capture.simulator.scene import make_scene
from uvbrdf.capture.simulator.simulate import simulate_rectified_stack
from uvbrdf.capture.stack import capture_theta_d_max
from uvbrdf.library.dictionary import Library
from uvbrdf.svbrdf.cross_validation import (
    _fit_per_fold,
    _fit_stacked,
    _stacked_folds,
    cross_validate,
    photo_folds,
)
from uvbrdf.svbrdf.options import ReconstructOptions
from uvbrdf.svbrdf.search import slice_bank

BENCH = Path(__file__).resolve().parents[1] / "benchmarks"


def _bench_module(name: str):
    """The benchmark script ``benchmarks/NAME.py`` as a module (its sibling _common importable)."""
    spec = importlib.util.spec_from_file_location(f"{name}_bench", BENCH / f"{name}.py")
    mod = importlib.util.module_from_spec(spec)
    sys.path.insert(0, str(BENCH))
    spec.loader.exec_module(mod)
    return mod


def _scale():
    return _bench_module("scale")


def test_score_flops_per_candidate_photo_and_setup():
    s = _scale()
    assert s.PHOTO_GEOMETRY_FLOPS + s.SCORE_ACCUMULATE_FLOPS == 67
    one = s.score_flops(100, 1, 10, 90)
    # linear in candidates: 67 per photo plus the per-channel scale refit
    assert s.score_flops(100, 11, 10, 90) - one == 10 * (100 * 67 + 12)
    # the pixel slice costs 4 per node, exemplar and channel, paid once per pixel
    assert s.score_flops(100, 1, 20, 90) - one == 90 * 10 * 3 * 4
    # variable projection: about K + 10 per candidate x photo x exemplar x channel
    per = s.variable_projection_flops(100, 10) / (100 * 10 * 3)
    assert 15 < per < 25


@pytest.fixture(scope="module")
def few_capture():
    g = Grid(16, 4, 4)
    mats = [Lambert(albedo=(0.6, 0.2, 0.1)), CookTorrance(rho_d=0.1, F0=0.05, m=0.2),
            CookTorrance(rho_d=0.3, F0=0.04, m=0.4)]
    table = np.stack([m.eval_angles(*g.angles()) for m in mats]).astype(np.float32)
    lib = Library(["red", "gloss", "satin"], table, g, ["fabric+diffuse-paint"] * 3)
    scene = make_scene("embossed", lib, size_mm=10, resolution=10, seed=0)
    stack, _ = simulate_rectified_stack(lib, scene, n_photos=7, noise=0.01, seed=1)
    bank = slice_bank(table, g, capture_theta_d_max(stack))
    return stack, bank


def test_stacked_folds_mask_only_the_held_out_photos(few_capture):
    stack, _ = few_capture
    folds = photo_folds(stack.n_photos, ReconstructOptions())
    tall, vt, wts = _stacked_folds(stack, stack.valid, folds)
    h = stack.shape[0]
    assert tall.shape == (h * len(folds), stack.shape[1]) and wts.shape[1] == h * len(folds)
    for f, test in enumerate(folds):
        blk = vt[:, f * h:(f + 1) * h]
        assert not blk[test].any()
        others = np.setdiff1d(np.arange(stack.n_photos), test)
        assert np.array_equal(blk[others], stack.valid[others])
    # no neighbour weight reaches across a block boundary (up from a block's first row)
    assert np.all(wts[0, h::h] == 0)


def test_stacked_cv_gives_the_per_fold_errors(few_capture):
    stack, bank = few_capture
    # the cross-validation's own iteration cap, so that cross_validate is comparable
    opts = ReconstructOptions(cv_models=((3, 1.0), (2, 1.0), (1, 0.0)), workers=1, max_iter=16)
    folds = photo_folds(stack.n_photos, opts)
    models = [(3, 1.0), (2, 1.0), (1, 0.0)]
    held_s, train_s = _fit_stacked(stack, stack.valid, bank, folds, models, opts)
    held_p, train_p = _fit_per_fold(stack, stack.valid, bank, folds, models, opts)
    np.testing.assert_allclose(held_s, held_p, rtol=1e-4)
    np.testing.assert_allclose(train_s, train_p, rtol=1e-4)
    cv = cross_validate(stack, bank, stack.valid, opts)
    np.testing.assert_allclose(cv["heldout_error"], held_p.mean(axis=1), rtol=1e-4)


#: benchmark scripts that read the MERL Neural-BRDF networks (the reference data of ../shared,
#: given by $UVBRDF_DATA_DIR): skipped when that data is not there
NEEDS_MERL_DATA = ("transfer",)


def _run_all():
    spec = importlib.util.spec_from_file_location("run_all_bench", BENCH / "run_all.py")
    mod = importlib.util.module_from_spec(spec)
    spec.loader.exec_module(mod)
    return mod


RUN_ALL = _run_all()
#: every script ``run_all.py --quick`` runs, each smoke-run by its own test (so that each stays
#: well under the suite's two-minute limit and the scripts can run on parallel workers);
#: ``scale`` is run section by section below
QUICK_SCRIPTS = [n for n in RUN_ALL.names_in_folder() if n not in RUN_ALL.QUICK_SKIP]
SCALE_SECTIONS = ("kernel", "large", "few", "dask", "e2e")


def test_every_script_is_smoke_run_or_skipped_with_a_reason():
    names = RUN_ALL.names_in_folder()
    assert "scale" in names and set(QUICK_SCRIPTS) | set(RUN_ALL.QUICK_SKIP) == set(names)
    assert all(RUN_ALL.QUICK_SKIP.values())
    assert set(RUN_ALL.QUICK_ARGS) <= set(names)


def _quick(name: str, out: Path, *extra: str) -> None:
    """``run_all.py --quick NAME`` (the script's own quick arguments), into ``out``."""
    r = subprocess.run([sys.executable, str(BENCH / "run_all.py"), "--quick", "--quick-dir",
                        str(out), name, *extra], capture_output=True, text=True)
    assert r.returncode == 0, r.stdout[-2000:] + r.stderr[-2000:]


@pytest.mark.parametrize("name", [n for n in QUICK_SCRIPTS if n != "scale"])
def test_quick_run(name, tmp_path):
    if name in NEEDS_MERL_DATA and not os.environ.get("UVBRDF_DATA_DIR"):
        pytest.skip(f"{name} reads the MERL Neural-BRDF networks ($UVBRDF_DATA_DIR unset)")
    _quick(name, tmp_path)
    assert sorted(p.stem for p in tmp_path.glob("*.json")) == [name]
    res = json.loads((tmp_path / f"{name}.json").read_text())
    assert res
    if name == "few_photo":
        _check_few_photo_oracle(res)


#: the few-photo benchmark's oracle columns (per row) and their summary means
ORACLE_KEYS = ("oracle_true", "oracle_recorded", "oracle_recorded_offset", "oracle_true_shifted",
               "oracle_recorded_offset_blurred", "headroom", "headroom_recorded", "headroom_true",
               "headroom_blurred")


def _check_few_photo_oracle(res: dict) -> None:
    rows = res["rows"] + res["rows_real"]
    for r in rows:
        assert all(np.isfinite(r[k]) for k in ORACLE_KEYS)
        # (from the unrounded oracle: the 4-decimal rounding over a baseline of ~0.1)
        assert r["headroom"] == pytest.approx(1 - r["oracle_recorded_offset"] / r["loo_baseline"],
                                              abs=1e-3)
        assert all(len(v) == r["folds"] for v in r["oracle_per_fold"].values())
        assert 0 < r["oracle_true"] < 1 and 0 < r["oracle_recorded"] < 1
        # the photo's own shift leaves only noise and coding
        assert r["oracle_true_shifted"] < min(0.05, r["oracle_true"])
    assert any(r["oracle_recorded"] > r["oracle_true"] for r in res["rows_real"])
    sm = res["summary_all"]
    assert sm["target_gain"] == 0.30 and "mean_loo_gain" in sm
    assert sm["mean_headroom"] == pytest.approx(np.mean([r["headroom"] for r in rows]),
                                                abs=2e-4)


@pytest.mark.parametrize("name", ["few_photo.json", "few_photo_128.json"])
def test_the_notes_headroom_tables_are_the_committed_results(name):
    # the headroom tables of the reconstruction notes are `few_photo.py --table` of the
    # results committed beside them, to the last digit
    table = _bench_module("few_photo").headroom_table(
        json.loads((BENCH / "results" / name).read_text()))
    notes = (BENCH.parent / "docs" / "reconstruction_notes.md").read_text()
    assert table.count("\n") >= 3 and table in notes, table


def _few_photo(*args: str) -> subprocess.CompletedProcess:
    return subprocess.run([sys.executable, str(BENCH / "few_photo.py"), *args],
                          capture_output=True, text=True, cwd=BENCH.parent)


def test_few_photo_oracle_only_adds_the_columns_without_refitting(tmp_path):
    out = tmp_path / "few_photo.json"
    r = _few_photo("--quick", "--rows", "card/real", "lid/ideal", "--out", str(out))
    assert r.returncode == 0, r.stdout[-2000:] + r.stderr[-2000:]
    full = json.loads(out.read_text())
    _check_few_photo_oracle(full)
    # strip the oracle columns and add them back from the scenes alone: the same numbers
    bare = json.loads(out.read_text())
    for row in bare["rows"] + bare["rows_real"]:
        for k in (*ORACLE_KEYS, "oracle_per_fold", "seed"):
            del row[k]
    for key in ("summary_ideal", "summary_real", "summary_all"):
        bare[key] = {k: v for k, v in bare[key].items()
                     if not (k.startswith("mean_oracle") or k.startswith("mean_headroom")
                             or k.startswith("target"))}
    out.write_text(json.dumps(bare))
    # the same rows in two processes, the earlier file's rows kept beside them: the same rows
    par = tmp_path / "few_photo_jobs.json"
    par.write_text(json.dumps(full))
    r = _few_photo("--quick", "--rows", "card/real", "lid/ideal", "--jobs", "2", "--previous",
                   "--out", str(par))
    assert r.returncode == 0, r.stdout[-2000:] + r.stderr[-2000:]
    both = json.loads(par.read_text())

    def _rows(d: dict) -> list[dict]:
        return [{k: v for k, v in row.items() if not k.startswith("timing")}
                for row in d["rows"] + d["rows_real"]]

    assert _rows(both) == _rows(full) == _rows(both["previous_model"])
    assert both["run"]["jobs"] == 2 and "--jobs" in both["run"]["argv"]
    r = _few_photo("--table", "--out", str(par))
    assert r.returncode == 0 and "| card/real |" in r.stdout and "| **mean** |" in r.stdout
    r = _few_photo("--quick", "--rows", "card/real", "tile/nowhere", "--out", str(par))
    assert r.returncode == 2 and "unknown --rows tile/nowhere" in r.stderr
    assert len(r.stderr.splitlines()) == 1
    r = _few_photo("--quick", "--oracle-only", "--out", str(out))
    assert r.returncode == 0, r.stdout[-2000:] + r.stderr[-2000:]
    back = json.loads(out.read_text())
    for row in full["rows"] + full["rows_real"]:
        del row["seed"]
    assert back == full
    # a file of another resolution or seed is refused in one line, and left as it was
    text = out.read_text()
    for args, says in ((("--resolution", "24"), "was run at 16 px, not 24 px"),
                       (("--quick", "--seed", "3"), "does not match the scene at seed 3")):
        r = _few_photo("--oracle-only", *args, "--out", str(out))
        assert r.returncode == 2 and says in r.stderr and len(r.stderr.splitlines()) == 1
        assert out.read_text() == text
    assert "Traceback" not in r.stderr


@pytest.mark.parametrize("section", SCALE_SECTIONS)
def test_scale_quick_section(section, tmp_path):
    out = tmp_path / "scale.json"
    r = subprocess.run([sys.executable, str(BENCH / "scale.py"), "--quick", "--only", section,
                        "--out", str(out)], capture_output=True, text=True, cwd=BENCH.parent)
    assert r.returncode == 0, r.stdout[-2000:] + r.stderr[-2000:]
    scale = json.loads(out.read_text())
    assert scale["quick"] and scale["reference_s"] > 0
    assert sorted(k for k in SCALE_SECTIONS if k in scale) == [section]
    if section == "kernel":
        kern = scale["kernel"]
        assert kern["achieved_gflops_1t"] > 0 and kern["peak_matmul_gflops_1t"] > 0
    elif section == "large":
        assert scale["large"]["peak_rss_mib"] > 0
    elif section == "few":
        assert scale["few"]["cv"]["folds"] == 9
    elif section == "dask":
        assert scale["dask"]["dask_2_s"] > 0 and scale["dask"]["in_process_1_s"] > 0
    else:
        # end to end from simulated camera photos, each stage in its own interpreter
        e2e = scale["e2e"]
        assert sorted(e2e["stages"]) == ["align", "reconstruct", "surface"]
        assert all(st["seconds"] > 0 and st["peak_rss_mib"] > 0
                   for st in e2e["stages"].values())
        assert e2e["stages"]["align"]["photos_kept"] >= 3
        assert (e2e["stages"]["align"]["height"], e2e["stages"]["align"]["width"]) == (32, 32)
        assert e2e["normal_error_deg"]["pixels"] == 32 * 32
        assert e2e["normal_error_deg"]["median"] < 5.0
        assert "not_measured" not in scale
