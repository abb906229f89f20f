"""Helpers shared by the benchmark scripts: timing with peak memory, machine info, JSON output.

Not a benchmark itself: running it does nothing.  The scripts import it as ``_common`` after
putting this folder on ``sys.path`` (it is already there when they run as
``python benchmarks/<name>.py``, but not when they are imported or run with ``-m``).
"""

from __future__ import annotations

import json
import os
import platform
import resource
import time
import tracemalloc
from collections.abc import Callable
from pathlib import Path
from typing import Any

import numpy as np


def peak_rss_mib() -> float:
    """The process's peak resident size so far, MiB (``ru_maxrss`` is KiB on Linux)."""
    return round(resource.getrusage(resource.RUSAGE_SELF).ru_maxrss / 1024.0, 1)


def measure(fn: Callable[..., Any], *args: Any, **kwargs: Any) -> tuple[Any, dict[str, float]]:
    """Call ``fn(*args, **kwargs)``; return its result and ``seconds`` (wall), ``cpu_seconds``,
    ``peak_traced_mib`` (Python-heap peak by :mod:`tracemalloc`, numpy's buffers included) and
    ``peak_rss_mib`` (the process's peak resident size, since it started)."""
    tracemalloc.start()
    t0 = time.perf_counter()
    cpu0 = time.process_time()
    try:
        out = fn(*args, **kwargs)
        wall = time.perf_counter() - t0
        cpu = time.process_time() - cpu0
        _, peak = tracemalloc.get_traced_memory()
    finally:
        tracemalloc.stop()
    return out, {"seconds": round(wall, 2), "cpu_seconds": round(cpu, 2),
                 "peak_traced_mib": round(peak / 2**20, 1), "peak_rss_mib": peak_rss_mib()}


def timed(fn: Callable[..., Any], *args: Any, **kwargs: Any) -> tuple[Any, dict[str, float]]:
    """Call ``fn(*args, **kwargs)``; return its result and ``seconds`` (wall), ``cpu_seconds``
    and ``peak_rss_mib`` -- :func:`measure` without :mod:`tracemalloc`, whose bookkeeping of
    every allocation slows code of many small arrays (use it for times that are targets)."""
    t0 = time.perf_counter()
    cpu0 = time.process_time()
    out = fn(*args, **kwargs)
    wall = time.perf_counter() - t0
    cpu = time.process_time() - cpu0
    return out, {"seconds": round(wall, 2), "cpu_seconds": round(cpu, 2),
                 "peak_rss_mib": peak_rss_mib()}


def machine_info() -> dict[str, Any]:
    """``python`` and ``numpy`` versions, the number of ``cpus`` and the ``cpu_model``."""
    return {"python": platform.python_version(), "numpy": np.__version__,
            "cpus": os.cpu_count(), "cpu_model": cpu_model()}


def write_json(path: Path, data: dict[str, Any]) -> Path:
    """Write ``data`` as indented JSON to ``path`` (temporary name, then rename)."""
    path = Path(path)
    path.parent.mkdir(parents=True, exist_ok=True)
    tmp = path.with_name(path.name + ".tmp")
    tmp.write_text(json.dumps(data, indent=1) + "\n")
    tmp.replace(path)
    return path


def reference_seconds(repeat: int = 3) -> float:
    """The fixed reference every scale benchmark times in the same run: 400 seeded
    ``scipy.optimize.nnls`` problems of 60 x 32 (the per-problem loop of ``nnls.py``), the
    fastest of ``repeat`` runs, seconds.  Divide a benchmark's time by it to compare runs on a
    loaded or a different machine."""
    from scipy.optimize import nnls

    rng = np.random.default_rng(0)
    probs = [(rng.random((60, 32)), rng.random(60)) for _ in range(400)]
    best = float("inf")
    for _ in range(max(1, repeat)):
        t0 = time.perf_counter()
        for a, b in probs:
            nnls(a, b)
        best = min(best, time.perf_counter() - t0)
    return round(best, 4)


def load_average() -> list[float]:
    """The 1, 5 and 15 minute load averages (the machine is shared: quote them with times)."""
    return [round(x, 2) for x in os.getloadavg()]


def cpu_model() -> str:
    """The CPU's model name from /proc/cpuinfo ('' where there is none)."""
    try:
        for line in Path("/proc/cpuinfo").read_text().splitlines():
            if line.startswith("model name"):
                return line.split(":", 1)[1].strip()
    except OSError:
        pass
    return platform.processor()
