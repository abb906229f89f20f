"""Time the chapters: execute each notebook with nbclient, record per-chapter and per-cell wall
times and the machine's 1-minute load average at start and end.

Usage: ``python tools/time_chapters.py [notebooks/NN_name.ipynb ...]`` (default: every chapter).
Each chapter's executed notebook (``.ipynb``, as nbval runs it) is executed in ``notebooks/``
(so it writes its ``outputs/`` as usual) and *not* saved. The results are merged into
``benchmarks/results/chapters.json`` (a chapter timed again replaces its entry; the others are
kept), and the slowest cells are printed. The times depend on what else the machine runs: read
them with the load averages beside them.
"""

from __future__ import annotations

import argparse
import json
import os
import platform
import sys
import time
from datetime import UTC, datetime
from pathlib import Path
from typing import Any

import nbformat
from nbclient import NotebookClient

ROOT = Path(__file__).resolve().parents[1]
OUT = ROOT / "benchmarks" / "results" / "chapters.json"


def _stamp(value: str) -> float:
    """Seconds since the epoch of one of nbclient's ISO timestamps (``...Z``)."""
    return datetime.fromisoformat(value.replace("Z", "+00:00")).timestamp()


def cell_times(nb: Any) -> list[dict[str, Any]]:
    """Per code cell of an executed notebook: its index (1-based among code cells), first source
    line and wall time in seconds, from the ``execution`` timestamps nbclient records
    (``iopub.execute_input`` to ``shell.execute_reply``).

    >>> nb = nbformat.v4.new_notebook(cells=[nbformat.v4.new_code_cell("x = 1\\ny = 2")])
    >>> nb.cells[0].metadata["execution"] = {
    ...     "iopub.execute_input": "2026-12-18T01:00:00.000000Z",
    ...     "shell.execute_reply": "2026-12-18T01:00:02.500000Z"}
    >>> cell_times(nb)
    [{'cell': 1, 'first_line': 'x = 1', 'lines': 2, 'seconds': 2.5}]
    """
    out = []
    code = [c for c in nb.cells if c.cell_type == "code"]
    for i, c in enumerate(code, start=1):
        ex = c.metadata.get("execution", {})
        t0, t1 = ex.get("iopub.execute_input"), ex.get("shell.execute_reply")
        src = c.source.strip("\n")
        first = next((ln for ln in src.splitlines() if ln.strip() and not ln.startswith("#")),
                     src.splitlines()[0] if src else "")
        out.append({"cell": i, "first_line": first[:80], "lines": len(src.splitlines()),
                    "seconds": round(_stamp(t1) - _stamp(t0), 2) if t0 and t1 else None})
    return out


def time_chapter(path: Path, timeout: int = 1800) -> dict[str, Any]:
    """Execute one notebook (not saved) and return its wall time, cell times and load averages."""
    nb = nbformat.read(path, as_version=4)
    os.environ.setdefault("PYVISTA_OFF_SCREEN", "true")
    os.environ.setdefault("VTK_DEFAULT_OPENGL_WINDOW", "vtkEGLRenderWindow")
    client = NotebookClient(nb, timeout=timeout, kernel_name="python3", record_timing=True,
                            resources={"metadata": {"path": str(path.parent)}})
    load0 = os.getloadavg()[0]
    t0 = time.perf_counter()
    client.execute()
    seconds = time.perf_counter() - t0
    cells = cell_times(nb)
    return {"seconds": round(seconds, 1),
            "cells_seconds": round(sum(c["seconds"] or 0.0 for c in cells), 1),
            "load_average_start": round(load0, 2),
            "load_average_end": round(os.getloadavg()[0], 2),
            "finished_utc": datetime.now(UTC).strftime("%Y-%m-%dT%H:%M:%SZ"),
            "cells": cells}


def main(argv: list[str] | None = None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    ap.add_argument("notebooks", nargs="*", type=Path,
                    help="chapters to time (default: notebooks/[0-9]*.ipynb)")
    ap.add_argument("--out", type=Path, default=OUT)
    ap.add_argument("--top", type=int, default=10, help="slowest cells printed (default 10)")
    args = ap.parse_args(argv)
    paths = [p.resolve() for p in args.notebooks] or sorted(
        (ROOT / "notebooks").glob("[0-9]*.ipynb"))
    data = json.loads(args.out.read_text()) if args.out.is_file() else {}
    data["machine"] = {"python": platform.python_version(), "cpus": os.cpu_count()}
    chapters = data.setdefault("chapters", {})
    for p in paths:
        if p.suffix != ".ipynb" or not p.is_file():
            print(f"{p}: not an executed notebook (.ipynb); give notebooks/NN_name.ipynb",
                  file=sys.stderr)
            return 2
        print(f"== {p.stem}", flush=True)
        chapters[p.stem] = r = time_chapter(p)
        print(f"   {r['seconds']:.0f} s (load {r['load_average_start']:.1f} -> "
              f"{r['load_average_end']:.1f})", flush=True)
        args.out.parent.mkdir(parents=True, exist_ok=True)
        tmp = args.out.with_name(args.out.name + ".tmp")
        tmp.write_text(json.dumps(data, indent=1) + "\n")
        tmp.replace(args.out)
    cells = sorted(((c["seconds"] or 0.0, name, c) for name, ch in chapters.items()
                    for c in ch["cells"]), key=lambda x: -x[0])
    print(f"slowest cells (of {len(chapters)} chapters in {args.out.name}):")
    for sec, name, c in cells[:args.top]:
        print(f"  {sec:7.1f} s  {name} cell {c['cell']:2d} ({c['lines']} lines): "
              f"{c['first_line']}")
    return 0


if __name__ == "__main__":
    sys.exit(main())
