"""Run every benchmark in this folder (one command: ``make benchmarks``).

Each ``benchmarks/<name>.py`` writes ``benchmarks/results/<name>.json``; this script runs them one
after the other (they are timed, so never in parallel) and prints a one-line summary of each.
"""

from __future__ import annotations

import json
import platform
import subprocess
import sys
import time
from pathlib import Path

HERE = Path(__file__).resolve().parent


def main(argv: list[str]) -> int:
    names = argv or sorted(p.stem for p in HERE.glob("*.py")
                           if p.stem != "run_all" and not p.stem.startswith("_"))
    failed = []
    for name in names:
        t0 = time.time()
        print(f"== {name}", flush=True)
        r = subprocess.run([sys.executable, str(HERE / f"{name}.py")], cwd=HERE.parent)
        print(f"== {name}: exit {r.returncode} in {time.time() - t0:.0f} s", flush=True)
        if r.returncode:
            failed.append(name)
    machine = {"python": platform.python_version(), "machine": platform.machine(),
               "processor": platform.processor(), "cpus": __import__("os").cpu_count()}
    (HERE / "results").mkdir(exist_ok=True)
    (HERE / "results" / "machine.json").write_text(json.dumps(machine, indent=2))
    if failed:
        print(f"failed: {', '.join(failed)}", file=sys.stderr)
        return 1
    return 0


if __name__ == "__main__":
    sys.exit(main(sys.argv[1:]))
