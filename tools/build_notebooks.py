"""Convert jupytext percent scripts in notebooks/ to .ipynb and execute them, storing outputs.

Usage: ``python tools/build_notebooks.py [notebooks/NN_name.py ...]`` (default: all of them).
The executed notebook is written next to the script; nbval then re-runs it in the test suite
and compares its outputs (``make test``). The same run records the chapter's wall time, its
per-cell times (from the notebook's own execution timestamps) and the load average in
``benchmarks/results/chapters.json`` (``tools/time_chapters.py``), so the times and the
notebooks' outputs always come from one execution.
"""

from __future__ import annotations

import importlib.util
import os
import sys
import time
from pathlib import Path

import jupytext
import nbformat
from nbclient import NotebookClient

ROOT = Path(__file__).resolve().parents[1]
_spec = importlib.util.spec_from_file_location("time_chapters", ROOT / "tools" / "time_chapters.py")
time_chapters = importlib.util.module_from_spec(_spec)
_spec.loader.exec_module(time_chapters)


def build(script: Path, timeout: int = 1800, times: Path | None = time_chapters.OUT) -> Path:
    """Execute one chapter script, write its ``.ipynb`` (atomically) and, unless ``times`` is
    None, record the run's times there."""
    nb = jupytext.read(script)
    nb.metadata["kernelspec"] = {
        "name": "python3", "display_name": "Python 3", "language": "python"}
    nb.metadata["jupytext"] = {"formats": "ipynb,py:percent"}
    os.environ.setdefault("PYVISTA_OFF_SCREEN", "true")
    os.environ.setdefault("VTK_DEFAULT_OPENGL_WINDOW", "vtkEGLRenderWindow")
    os.environ.setdefault("MPLBACKEND", "module://matplotlib_inline.backend_inline")
    client = NotebookClient(nb, timeout=timeout, kernel_name="python3", record_timing=True,
                            resources={"metadata": {"path": str(script.parent)}})
    inputs = time_chapters.result_inputs(script)
    load0 = os.getloadavg()[0]
    t0 = time.perf_counter()
    client.execute()
    seconds = time.perf_counter() - t0
    out = script.with_suffix(".ipynb")
    tmp = out.with_suffix(".ipynb.partial")
    nbformat.write(nb, tmp)
    tmp.replace(out)
    if times is not None:
        time_chapters.record(out.stem, time_chapters.chapter_record(
            nb, seconds, load0, os.getloadavg()[0], inputs), times)
    print(f"{out.relative_to(ROOT)}: executed in {seconds:.1f} s "
          f"(load {load0:.1f} -> {os.getloadavg()[0]:.1f})")
    return out


def main(argv: list[str]) -> int:
    scripts = [Path(a).resolve() for a in argv] or sorted((ROOT / "notebooks").glob("[0-9]*.py"))
    for s in scripts:
        build(s)
    return 0


if __name__ == "__main__":
    sys.exit(main(sys.argv[1:]))
