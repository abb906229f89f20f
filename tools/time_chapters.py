"""The chapters' run times: per-chapter and per-cell wall times and the machine's 1-minute load
average at start and end, recorded by the run that writes the executed notebooks.

``tools/build_notebooks.py`` executes each chapter, saves the notebook and merges the chapter's
entry into ``benchmarks/results/chapters.json`` (:func:`chapter_record`, :func:`record`); the
per-cell times are read from the notebook's own ``execution`` timestamps, so the file and the
notebooks come from one run (:func:`stale` checks it). ``python tools/time_chapters.py`` prints
the recorded times and the slowest cells, and exits 1 if a notebook on disk is not the one its
entry was recorded with. The times depend on what else the machine runs: read them with the
load averages beside them.
"""

from __future__ import annotations

import argparse
import hashlib
import json
import os
import platform
import re
import sys
from datetime import UTC, datetime
from pathlib import Path
from typing import Any

import nbformat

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


_RESULT = re.compile(r"benchmarks/results/[A-Za-z0-9_.-]+\.json")


def result_inputs(script: Path, root: Path = ROOT) -> dict[str, str]:
    """The benchmark result files a chapter script reads (every ``benchmarks/results/*.json`` its
    text names) and the sha256 of each as it is on disk now; a chapter executed against other
    contents prints other numbers, which nbval would report only in the full suite.

    >>> import tempfile
    >>> d = Path(tempfile.mkdtemp())
    >>> (d / "benchmarks" / "results").mkdir(parents=True)
    >>> _ = (d / "benchmarks" / "results" / "x.json").write_text("{}")
    >>> _ = (d / "c.py").write_text('json.loads(Path("../benchmarks/results/x.json").read_text())')
    >>> {k: v[:8] for k, v in result_inputs(d / "c.py", d).items()}
    {'benchmarks/results/x.json': '44136fa3'}
    """
    names = sorted(set(_RESULT.findall(script.read_text())))
    return {n: hashlib.sha256((root / n).read_bytes()).hexdigest()
            for n in names if (root / n).is_file()}


def chapter_record(nb: Any, seconds: float, load_start: float, load_end: float,
                   inputs: dict[str, str] | None = None) -> dict[str, Any]:
    """The entry of one executed chapter in chapters.json: its wall time, the per-cell times read
    from the notebook's own ``execution`` timestamps, the 1-minute load averages at start
    and end of the run that wrote it, and the benchmark results it read (:func:`result_inputs`)."""
    cells = cell_times(nb)
    return {"seconds": round(seconds, 1), "inputs": dict(inputs or {}),
            "cells_seconds": round(sum(c["seconds"] or 0.0 for c in cells), 1),
            "load_average_start": round(load_start, 2),
            "load_average_end": round(load_end, 2),
            "finished_utc": datetime.now(UTC).strftime("%Y-%m-%dT%H:%M:%SZ"),
            "cells": cells}


def record(name: str, entry: dict[str, Any], out: Path = OUT) -> None:
    """Merge one chapter's entry into ``out`` (a chapter recorded again replaces its entry),
    written atomically."""
    data = json.loads(out.read_text()) if out.is_file() else {}
    data["machine"] = {"python": platform.python_version(), "cpus": os.cpu_count()}
    data.setdefault("chapters", {})[name] = entry
    out.parent.mkdir(parents=True, exist_ok=True)
    tmp = out.with_name(out.name + ".tmp")
    tmp.write_text(json.dumps(data, indent=1) + "\n")
    tmp.replace(out)


def stale(data: dict[str, Any], notebooks: list[Path]) -> list[str]:
    """The chapters whose entry in ``data`` does not hold the per-cell times of the executed
    notebook on disk, i.e. that were not written by the run that wrote the notebook."""
    out = []
    for p in notebooks:
        entry = data.get("chapters", {}).get(p.stem)
        if entry is None or entry["cells"] != cell_times(nbformat.read(p, as_version=4)):
            out.append(p.stem)
    return out


def changed_inputs(data: dict[str, Any], scripts: list[Path], root: Path = ROOT
                   ) -> list[str]:
    """The chapters whose benchmark result files (:func:`result_inputs`) changed after the run
    that wrote the notebook: ``"02_x: benchmarks/results/y.json"``, one per file."""
    out = []
    for s in scripts:
        entry = data.get("chapters", {}).get(s.stem, {})
        recorded = entry.get("inputs", {})
        out += [f"{s.stem}: {n}" for n, h in result_inputs(s, root).items()
                if recorded.get(n) != h]
    return out


def main(argv: list[str] | None = None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    ap.add_argument("--out", type=Path, default=OUT)
    ap.add_argument("--top", type=int, default=10, help="slowest cells printed (default 10)")
    args = ap.parse_args(argv)
    if not args.out.is_file():
        print(f"{args.out}: no chapter times yet; run tools/build_notebooks.py", file=sys.stderr)
        return 2
    data = json.loads(args.out.read_text())
    chapters = data.get("chapters", {})
    for name, r in chapters.items():
        print(f"{name}: {r['seconds']:.0f} s (load {r['load_average_start']:.1f} -> "
              f"{r['load_average_end']:.1f}, {r['finished_utc']})")
    old = stale(data, sorted((ROOT / "notebooks").glob("[0-9]*.ipynb")))
    if old:
        print(f"not from the run that wrote the notebook: {', '.join(old)}")
    moved = changed_inputs(data, sorted((ROOT / "notebooks").glob("[0-9]*.py")))
    if moved:
        print(f"benchmark results changed after the chapter ran: {'; '.join(moved)}")
    cells = sorted(((c["seconds"] or 0.0, name, c) for name, ch in chapters.items()
                    for c in ch["cells"]), key=lambda x: -x[0])
    print(f"slowest cells (of {len(chapters)} chapters in {args.out.name}):")
    for sec, name, c in cells[:args.top]:
        print(f"  {sec:7.1f} s  {name} cell {c['cell']:2d} ({c['lines']} lines): "
              f"{c['first_line']}")
    return 1 if old or moved else 0


if __name__ == "__main__":
    sys.exit(main())
