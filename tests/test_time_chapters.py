"""tools/time_chapters.py: per-cell wall times from nbclient's execution timestamps."""

from __future__ import annotations

import importlib.util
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
