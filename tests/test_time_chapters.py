"""tools/time_chapters.py: per-cell wall times from nbclient's execution timestamps."""

from __future__ import annotations

import importlib.util
import json
from pathlib import Path

import nbformat

TOOL = Path(__file__).resolve().parents[1] / "tools" / "time_chapters.py"
spec = importlib.util.spec_from_file_location("time_chapters", TOOL)
time_chapters = importlib.util.module_from_spec(spec)
spec.loader.exec_module(time_chapters)


def _cell(src, t0=None, t1=None):
    c = nbformat.v4.new_code_cell(src)
    if t0:
        c.metadata["execution"] = {"iopub.execute_input": t0, "shell.execute_reply": t1}
    return c


def test_cell_times_reads_the_timestamps_of_code_cells_only():
    nb = nbformat.v4.new_notebook(cells=[
        _cell("# a comment\nimport numpy", "2026-12-18T01:00:00.000Z", "2026-12-18T01:00:01.250Z"),
        nbformat.v4.new_markdown_cell("text"),
        _cell("x = 1", "2026-12-18T01:59:59.500Z", "2026-12-18T02:01:00.000Z"),
        _cell("never run")])
    times = time_chapters.cell_times(nb)
    assert [t["cell"] for t in times] == [1, 2, 3]
    assert times[0] == {"cell": 1, "first_line": "import numpy", "lines": 2, "seconds": 1.25}
    assert times[1]["seconds"] == 60.5 and times[2]["seconds"] is None


def test_record_merges_one_chapter_and_stale_finds_a_notebook_from_another_run(tmp_path):
    nb = nbformat.v4.new_notebook(cells=[
        _cell("x = 1", "2026-12-18T01:00:00.000Z", "2026-12-18T01:00:02.000Z")])
    path = tmp_path / "01_x.ipynb"
    nbformat.write(nb, path)
    out = tmp_path / "chapters.json"
    time_chapters.record("00_y", time_chapters.chapter_record(nb, 1.0, 0.5, 0.5), out)
    time_chapters.record("01_x", time_chapters.chapter_record(nb, 3.04, 0.5, 0.7), out)
    data = json.loads(out.read_text())
    assert set(data["chapters"]) == {"00_y", "01_x"}
    assert data["chapters"]["01_x"]["seconds"] == 3.0
    assert data["chapters"]["01_x"]["cells_seconds"] == 2.0
    assert time_chapters.stale(data, [path]) == []
    nb.cells[0].metadata["execution"]["shell.execute_reply"] = "2026-12-18T01:00:05.000Z"
    nbformat.write(nb, path)                                     # re-run, times not recorded
    assert time_chapters.stale(data, [path]) == ["01_x"]


CHAPTERS = sorted((Path(__file__).resolve().parents[1] / "notebooks").glob("[0-9]*.ipynb"))


def test_chapters_json_comes_from_the_run_that_wrote_the_notebooks():
    data = json.loads(time_chapters.OUT.read_text())
    assert time_chapters.stale(data, CHAPTERS) == []


def test_a_chapter_is_stale_when_a_benchmark_result_it_reads_changes(tmp_path):
    res = tmp_path / "benchmarks" / "results"
    res.mkdir(parents=True)
    (res / "a.json").write_text('{"load": 1.0}')
    script = tmp_path / "02_x.py"
    script.write_text('p = Path("../benchmarks/results/a.json")  # and no other file\n')
    inputs = time_chapters.result_inputs(script, tmp_path)
    assert list(inputs) == ["benchmarks/results/a.json"]
    data = {"chapters": {"02_x": {"inputs": inputs}}}
    assert time_chapters.changed_inputs(data, [script], tmp_path) == []
    (res / "a.json").write_text('{"load": 4.2}')                 # benchmark re-run afterwards
    assert time_chapters.changed_inputs(data, [script], tmp_path) == [
        "02_x: benchmarks/results/a.json"]


SCRIPTS = sorted((Path(__file__).resolve().parents[1] / "notebooks").glob("[0-9]*.py"))


def test_chapters_ran_on_the_benchmark_results_now_on_disk():
    """A chapter that prints a benchmark's numbers must be re-executed after the benchmark is
    re-run (tools/build_notebooks.py notebooks/NN_name.py), else strict nbval fails."""
    data = json.loads(time_chapters.OUT.read_text())
    assert time_chapters.changed_inputs(data, SCRIPTS) == []
