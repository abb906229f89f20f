"""Run every benchmark in this folder (one command: ``make benchmarks``).

Each ``benchmarks/<name>.py`` writes ``benchmarks/results/<name>.json``; this script runs them one
after the other (they are timed, so never in parallel) and prints a one-line summary of each.

``--quick`` runs every script at a small size and writes its JSON into ``--quick-dir`` (a
temporary folder by default) instead of ``benchmarks/results/``: a check that the scripts still
run (``tests/test_benchmarks.py``), not a measurement.

Usage: ``python benchmarks/run_all.py [--quick [--quick-dir DIR]] [NAME ...]``
"""

from __future__ import annotations

import argparse
import json
import platform
import subprocess
import sys
import tempfile
import time
from pathlib import Path

HERE = Path(__file__).resolve().parent

#: the arguments that make each script small (``--out`` is added)
QUICK_ARGS: dict[str, list[str]] = {
    # every configuration row, in and out of the dictionary, on the first capture of four
    "ablation": ["--quick", "--captures", "1"],
    "align": ["--quick"],
    "few_photo": ["--quick"],
    "run_fewphoto": ["--quick"],
    "loo": ["--quick"],
    "nnls": ["--problems", "20", "--repeat", "1"],
    "reconstruct": ["--size", "24", "--photos", "12", "--crop", "4", "--repeat", "1"],
    "scale": ["--quick"],
    "simulate": ["--quick"],
    "surface": ["--size", "64", "--repeats", "1"],
    "transfer": ["--quick"],
}

#: scripts --quick leaves out, and why
QUICK_SKIP: dict[str, str] = {
    "streaming_memory": "no --out: it would overwrite benchmarks/results/streaming_memory.json",
}


def names_in_folder() -> list[str]:
    """The benchmark scripts of this folder (every ``*.py`` but this one and ``_*``)."""
    return sorted(p.stem for p in HERE.glob("*.py")
                  if p.stem != "run_all" and not p.stem.startswith("_"))


def main(argv: list[str] | None = None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    ap.add_argument("names", nargs="*", help="benchmarks to run (default: all)")
    ap.add_argument("--quick", action="store_true", help="small sizes, results not kept")
    ap.add_argument("--quick-dir", type=Path, default=None,
                    help="where --quick writes its JSON (default: a temporary folder)")
    args = ap.parse_args(argv)
    names = args.names or names_in_folder()
    unknown = [n for n in names if not (HERE / f"{n}.py").exists()]
    if unknown:
        print(f"run_all: no benchmark {', '.join(unknown)} in {HERE}; choose from "
              f"{', '.join(names_in_folder())}", file=sys.stderr)
        return 2
    tmp = None
    if args.quick:
        if args.quick_dir is None:
            tmp = tempfile.TemporaryDirectory(prefix="uvbrdf-bench-")
            args.quick_dir = Path(tmp.name)
        args.quick_dir.mkdir(parents=True, exist_ok=True)
    failed = []
    for name in names:
        extra: list[str] = []
        if args.quick and name in QUICK_SKIP:
            print(f"== {name}: left out of --quick ({QUICK_SKIP[name]})", flush=True)
            continue
        if args.quick:
            extra = QUICK_ARGS.get(name, ["--quick"]) + ["--out",
                                                           str(args.quick_dir / f"{name}.json")]
        t0 = time.time()
        print(f"== {name}", flush=True)
        r = subprocess.run([sys.executable, str(HERE / f"{name}.py"), *extra], cwd=HERE.parent)
        print(f"== {name}: exit {r.returncode} in {time.time() - t0:.0f} s", flush=True)
        if r.returncode:
            failed.append(name)
    if not args.quick:
        machine = {"python": platform.python_version(), "machine": platform.machine(),
                   "processor": platform.processor(), "cpus": __import__("os").cpu_count()}
        (HERE / "results").mkdir(exist_ok=True)
        (HERE / "results" / "machine.json").write_text(json.dumps(machine, indent=2))
    if tmp is not None:
        tmp.cleanup()
    if failed:
        print(f"failed: {', '.join(failed)}", file=sys.stderr)
        return 1
    return 0


if __name__ == "__main__":
    sys.exit(main(sys.argv[1:]))
