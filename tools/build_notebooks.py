"""Convert jupytext percent scripts in notebooks/ to .ipynb and execute them, storing outputs.

Usage: ``python tools/build_notebooks.py [notebooks/NN_name.py ...]`` (default: all of them).
The executed notebook is written next to the script; nbval then re-runs it in the test suite.
"""

from __future__ import annotations

import os
import sys
import time
from pathlib import Path

import jupytext
import nbformat
from nbclient import NotebookClient

ROOT = Path(__file__).resolve().parents[1]


def build(script: Path, timeout: int = 1200) -> Path:
    nb = jupytext.read(script)
    nb.metadata["kernelspec"] = {
        "name": "python3", "display_name": "Python 3", "language": "python"}
    nb.metadata["jupytext"] = {"formats": "ipynb,py:percent"}
    os.environ.setdefault("PYVISTA_OFF_SCREEN", "true")
    os.environ.setdefault("VTK_DEFAULT_OPENGL_WINDOW", "vtkEGLRenderWindow")
    os.environ.setdefault("MPLBACKEND", "module://matplotlib_inline.backend_inline")
    client = NotebookClient(nb, timeout=timeout, kernel_name="python3",
                            resources={"metadata": {"path": str(script.parent)}})
    t0 = time.time()
    client.execute()
    out = script.with_suffix(".ipynb")
    tmp = out.with_suffix(".ipynb.partial")
    nbformat.write(nb, tmp)
    tmp.replace(out)
    print(f"{out.relative_to(ROOT)}: executed in {time.time() - t0:.1f} s")
    return out


def main(argv: list[str]) -> int:
    scripts = [Path(a).resolve() for a in argv] or sorted((ROOT / "notebooks").glob("[0-9]*.py"))
    for s in scripts:
        build(s)
    return 0


if __name__ == "__main__":
    sys.exit(main(sys.argv[1:]))
