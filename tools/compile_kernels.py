"""Compile the reconstructions' numba kernels once, into their on-disk cache.

``uvbrdf.svbrdf.kernel`` and ``few_photo_kernel`` are compiled by numba on their first call
(``cache=True``: the machine code is kept in ``uvbrdf/svbrdf/__pycache__`` and reused until
the source changes). On a fresh checkout that first call costs about two CPU minutes, and it
would otherwise land in whichever command or test runs first -- with two test workers, in both
at once. ``make venv`` runs this script right after installing, the way pip byte-compiles a
package: one tiny simulated capture is reconstructed in a temporary folder, by the dictionary
fit (the small settings the tests use) and by the few-photo model (``--model auto``), which
compiles the kernels for the types the package calls them with.

Usage: ``python tools/compile_kernels.py`` (prints the time it took; nothing is left behind).
"""
from __future__ import annotations

import contextlib
import io
import sys
import tempfile
import time
from pathlib import Path


def main() -> int:
    from uvbrdf.cli import main as uvbrdf

    t0, c0 = time.perf_counter(), time.process_time()
    with tempfile.TemporaryDirectory(prefix="uvbrdf-compile-") as tmp:
        root = Path(tmp)
        runs = (
            ["simulate", "--rectified", "--out", str(root / "sim"), "--photos", "5",
             "--scene-resolution", "8", "--library-resolution", "coarse", "--novel", "0",
             "--no-progress"],
            ["reconstruct", str(root / "sim" / "stack.npz"), "--out", str(root / "rec"),
             "--resolution", "coarse", "-k", "3", "--regularization", "0", "--no-progress"],
            ["reconstruct", str(root / "sim" / "stack.npz"), "--out", str(root / "few"),
             "--model", "auto", "--no-progress"],
        )
        for argv in runs:
            out = io.StringIO()
            with contextlib.redirect_stdout(out), contextlib.redirect_stderr(out):
                code = uvbrdf(argv)
            if code != 0:
                print(f"compile_kernels: `uvbrdf {argv[0]}` failed (exit {code}):\n"
                      f"{out.getvalue()}", file=sys.stderr)
                return code
    print(f"compiled the reconstruction kernels in {time.perf_counter() - t0:.0f} s "
          f"({time.process_time() - c0:.0f} CPU s); cached under uvbrdf/svbrdf/__pycache__")
    return 0


if __name__ == "__main__":
    sys.exit(main())
