"""The ablation runner (uvbrdf.svbrdf.ablation): its rows, one run in and out of the dictionary,
the summary over captures."""

from __future__ import annotations

import dataclasses

import numpy as np
import pytest

from uvbrdf.errors import UvbrdfError
from uvbrdf.library.core import load_library
from uvbrdf.svbrdf.ablation import (
    ADDITIONS,
    ALL,
    PAPER,
    SCORES,
    ablation_capture,
    configurations,
    run_configuration,
    summarise,
)
from uvbrdf.svbrdf.options import ReconstructOptions, paper_options


@pytest.fixture(scope="module")
def lib():
    return load_library("synthetic", "coarse", progress=False)


@pytest.fixture(scope="module")
def capture(lib):
    return ablation_capture(lib, "default", seed=1, resolution=8, n_photos=16, n_heldout=2)


def test_rows_are_the_paper_each_addition_alone_and_the_defaults():
    rows = configurations()
    assert list(rows) == [PAPER, *ADDITIONS, ALL]
    assert rows[PAPER] == paper_options() and rows[ALL] == ReconstructOptions()
    paper = dataclasses.asdict(rows[PAPER])
    for name, change in ADDITIONS.items():
        diff = {k for k, v in dataclasses.asdict(rows[name]).items() if paper[k] != v}
        assert diff == set(change), (name, diff)          # exactly that addition, nothing else


def test_capture_holds_the_heldout_photos_last(capture):
    assert capture.stack.n_photos == 16 and capture.stack_all.n_photos == 18
    np.testing.assert_array_equal(capture.heldout, [16, 17])
    np.testing.assert_array_equal(capture.stack.intensities, capture.stack_all.intensities[:16])
    with pytest.raises(UvbrdfError, match="n_heldout"):
        ablation_capture(load_library("synthetic", "coarse", progress=False), n_heldout=0)


def test_out_of_dictionary_leaves_the_true_materials_out(capture, lib):
    opts = paper_options(k=3)
    s_in = run_configuration(capture, lib, opts)
    s_out = run_configuration(capture, lib, opts, out_of_dictionary=True)
    truth = set(capture.truth.material_names)
    assert not truth & set(s_out["exemplars"])
    assert truth & set(s_in["exemplars"])                 # in the dictionary some are found
    for s in (s_in, s_out):
        assert all(np.isfinite(s[k]) and s[k] >= 0 for k in SCORES)
        assert s["novel_linear_max"] == max(s["novel_linear"])
        assert s["normals_p95"] >= s["normals_mean"] * 0.5 and s["seconds"] > 0


def test_summary_is_mean_and_median_over_the_captures_that_have_a_row():
    def scores(v):
        return {s: float(v) for s in SCORES}

    caps = [{PAPER: {"in": scores(1), "out": scores(2)}, ALL: {"in": scores(0.5)}},
            {PAPER: {"in": scores(2), "out": scores(4)}},
            {PAPER: {"in": scores(6), "out": scores(9)}, ALL: {"in": scores(1.5)}}]
    summ = summarise(caps)
    assert summ[PAPER]["in"]["normals_mean"] == {"mean": 3.0, "median": 2.0, "n": 3}
    assert summ[PAPER]["out"]["heldout"] == {"mean": 5.0, "median": 4.0, "n": 3}
    assert summ[ALL]["in"]["heldout"] == {"mean": 1.0, "median": 1.0, "n": 2}
    assert "out" not in summ[ALL]
