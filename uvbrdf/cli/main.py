"""The ``uvbrdf`` command line: a thin layer that parses arguments and calls the package.

Sub-commands live in :mod:`uvbrdf.cli.commands`, one module each, imported only when used so that
``uvbrdf --help`` is fast.  Every sub-command runs through one guarded entry, :func:`guarded`:

* errors of the project (:class:`uvbrdf.errors.UvbrdfError`, and OS errors naming a file) print
  one line ``uvbrdf CMD: error: ...`` naming the file or argument and the fix, exit status 2;
* any other exception prints one line and "rerun with --debug for the traceback", exit status 1
  (``--debug`` prints the traceback too);
* ``KeyboardInterrupt`` prints ``interrupted``, exit status 130 (outputs go through
  :class:`uvbrdf.common.outputs.OutputTransaction`, so nothing is left behind); SIGTERM (what
  ``timeout``, ``docker stop``, systemd and batch schedulers send) and SIGHUP (a closed terminal)
  are turned into the same interrupt (:class:`Terminated`), exit status 143 and 129;
* a full disk (``ENOSPC``, ``EDQUOT``) is one line naming the output, exit status 2;
* each warning prints as one line ``uvbrdf CMD: warning: ...`` (no source path or code line),
  once however many places raise it;

A new command needs nothing for this: add it to :data:`COMMANDS` and it is guarded, and gets
``--force`` (replace an existing output) and ``--debug`` unless it defines them itself.
"""

from __future__ import annotations

import argparse
import errno
import importlib
import importlib.util
import signal
import sys
import threading
import traceback
import warnings
from collections.abc import Callable
from typing import Any, TextIO

from uvbrdf.errors import UvbrdfError

__all__ = ["COMMANDS", "Terminated", "build_parser", "guarded", "main"]

#: signals handled like Ctrl-C: the command stops, its outputs are rolled back
STOP_SIGNALS: tuple[signal.Signals, ...] = tuple(
    getattr(signal, n) for n in ("SIGTERM", "SIGHUP") if hasattr(signal, n))


class Terminated(KeyboardInterrupt):
    """A stop signal (SIGTERM, SIGHUP) raised as an interrupt, so that every ``except
    BaseException`` / ``finally`` clean-up path runs as for Ctrl-C; exit status 128 + signal."""

    def __init__(self, signum: int) -> None:
        super().__init__(signal.Signals(signum).name)
        self.signum = int(signum)


def _raise_terminated(signum: int, frame: object) -> None:
    for s in STOP_SIGNALS:          # one clean-up: a second signal while it runs is ignored
        signal.signal(s, signal.SIG_IGN)
    raise Terminated(signum)

#: name -> (module under uvbrdf.cli.commands, one-line help)
COMMANDS: dict[str, tuple[str, str]] = {
    "demo": ("demo", "run the main job on the embedded default data, writing figures to results/"),
    "library": ("library", "tabulate a material library and write its figure"),
    "fetch": ("fetch", "download a dataset named in data_manifest/ (with hash checks)"),
    "identify": ("identify", "fit an analytic BRDF model to univariate samples (Sec. 3.1)"),
    "recover": ("recover", "recover a whole BRDF from univariate samples with a dictionary "
                           "(Sec. 3.2, Eq. 3)"),
    "loo": ("loo", "leave-one-out BRDF recovery over a library (Sec. 3.2, Fig. 3)"),
    "target": ("target", "write the printable four-checkerboard target (PDF, PNG, JSON layout)"),
    "init": ("init", "write a capture folder (capture.json + photos) from photos or a video"),
    "calibrate": ("calibrate", "calibrate the camera once from board photos -> intrinsics.json"),
    "simulate": ("simulate", "render a synthetic flash capture with ground truth"),
    "import": ("import_", "import a public capture dataset (MaterialGAN layout) as a rectified "
                          "capture"),
    "align": ("align", "detect the boards, align the photos and write an aligned stack"),
    "reconstruct": ("reconstruct", "estimate per-pixel normals and SV-BRDFs (Sec. 4)"),
    "surface": ("surface", "integrate a reconstruction's normals into a 3-D surface (Sec. 5.1)"),
    "relight": ("relight", "re-render, edit materials and map material traits (Sec. 5.2)"),
    "export": ("export", "export the material as glTF 2.0 (.glb), OBJ + MTL and PNG textures"),
    "run": ("run", "align, reconstruct, integrate, relight and report a capture in one go"),
}


def _available() -> dict[str, tuple[str, str]]:
    out = {}
    for name, (mod, helptext) in COMMANDS.items():
        if importlib.util.find_spec(f"uvbrdf.cli.commands.{mod}") is not None:
            out[name] = (mod, helptext)
    return out


def build_parser() -> argparse.ArgumentParser:
    parser = argparse.ArgumentParser(
        prog="uvbrdf",
        description="Reflectance capture using univariate sampling of BRDFs (Hui et al. 2017).",
    )
    sub = parser.add_subparsers(dest="command", metavar="COMMAND")
    for name, (mod, helptext) in _available().items():
        p = sub.add_parser(name, help=helptext, description=helptext)
        p.set_defaults(_module=mod)
        module = importlib.import_module(f"uvbrdf.cli.commands.{mod}")
        module.add_arguments(p)
        if "--force" not in p._option_string_actions:
            p.add_argument("--force", action="store_true",
                           help="replace an existing output that is not a uvbrdf output")
        if "--debug" not in p._option_string_actions:
            p.add_argument("--debug", action="store_true",
                           help="print the traceback of an unexpected error")
    return parser


def _one_line(text: object) -> str:
    return " ".join(str(text).split())


_FULL = (errno.ENOSPC, getattr(errno, "EDQUOT", errno.ENOSPC))


def _full_disk(e: BaseException | None) -> OSError | None:
    """The out-of-space OSError behind ``e`` (itself, or what it was raised from or during),
    or None: some writers (matplotlib's PDF backend) raise an unrelated error while cleaning
    up after ENOSPC."""
    for _ in range(8):
        if e is None:
            return None
        if isinstance(e, OSError) and e.errno in _FULL:
            return e
        e = e.__cause__ or e.__context__
    return None


def _full_disk_line(prefix: str, e: BaseException) -> str:
    from uvbrdf.common.outputs import final_name

    full = _full_disk(e)
    name = getattr(full, "filename", None)
    where = f" writing {final_name(name)}" if name else ""
    return (f"{prefix} error: no space left on the device{where}; nothing was written: free "
            "some space or choose an --out on another disk")


def guarded(command: str, func: Callable[[], Any], debug: bool = False,
            stream: TextIO | None = None) -> int:
    """Run ``func()`` (a sub-command) and turn every way it can end into an exit status.

    Parameters
    ----------
    command : the sub-command's name, prefixed to every message line.
    func : the work; its return value (None = 0) is the exit status.
    debug : print the traceback of unexpected exceptions too.
    stream : where the one-line messages go (default ``sys.stderr``).

    Returns
    -------
    int
        ``func``'s status, 2 for a :class:`UvbrdfError` (or an OS error naming a file), 1 for
        any other exception, 130 for ``KeyboardInterrupt``, 128 + N for stop signal N
        (SIGTERM 143, SIGHUP 129).

    Examples
    --------
    >>> import io
    >>> def bad():
    ...     raise UvbrdfError("--size 0x0: must be positive; give WIDTHxHEIGHT")
    >>> err = io.StringIO()
    >>> guarded("simulate", bad, stream=err), err.getvalue()
    (2, 'uvbrdf simulate: error: --size 0x0: must be positive; give WIDTHxHEIGHT\\n')
    >>> err = io.StringIO()
    >>> guarded("simulate", lambda: {}["x"], stream=err)
    1
    >>> print(err.getvalue().strip())
    uvbrdf simulate: internal error: KeyError: 'x' (rerun with --debug for the traceback)
    """
    out = sys.stderr if stream is None else stream
    prefix = f"uvbrdf {command}:"

    shown: set[str] = set()

    def show(message: Warning | str, category: type[Warning], filename: str, lineno: int,
             file: TextIO | None = None, line: str | None = None) -> None:
        text = _one_line(message)
        if text not in shown:          # the same warning from two call sites: said once
            shown.add(text)
            print(f"{prefix} warning: {text}", file=out)

    previous = {}
    if threading.current_thread() is threading.main_thread():
        for s in STOP_SIGNALS:
            previous[s] = signal.signal(s, _raise_terminated)
    try:
        with warnings.catch_warnings():
            warnings.simplefilter("default")
            for cat in (DeprecationWarning, PendingDeprecationWarning):
                warnings.simplefilter("ignore", cat)
            warnings.showwarning = show
            return int(func() or 0)
    except UvbrdfError as e:
        if debug:
            traceback.print_exc(file=out)
        print(f"{prefix} error: {_one_line(e)}", file=out)
        return 2
    except Terminated as e:
        print(f"{prefix} stopped by {signal.Signals(e.signum).name}; nothing was written",
              file=out)
        return 128 + e.signum
    except KeyboardInterrupt:
        print(f"{prefix} interrupted; nothing was written", file=out)
        return 130
    except MemoryError:
        if debug:
            traceback.print_exc(file=out)
        print(f"{prefix} error: out of memory; use smaller sizes or counts (the up-front limit "
              "is $UVBRDF_MAX_BYTES)", file=out)
        return 2
    except OSError as e:
        if debug:
            traceback.print_exc(file=out)
        if _full_disk(e) is not None:
            print(_full_disk_line(prefix, e), file=out)
            return 2
        if e.filename:
            print(f"{prefix} error: {e.filename}: {e.strerror or _one_line(e)}; check the path, "
                  "its permissions and the free space", file=out)
            return 2
        print(f"{prefix} internal error: {type(e).__name__}: {_one_line(e)} (rerun with --debug "
              "for the traceback)", file=out)
        return 1
    except Exception as e:  # noqa: BLE001 - the one place that catches everything
        if debug:
            traceback.print_exc(file=out)
        if _full_disk(e) is not None:      # a writer that failed on ENOSPC raising another error
            print(_full_disk_line(prefix, e), file=out)
            return 2
        print(f"{prefix} internal error: {type(e).__name__}: {_one_line(e)}"
              + ("" if debug else " (rerun with --debug for the traceback)"), file=out)
        return 1
    finally:
        for s, h in previous.items():
            signal.signal(s, h)


def main(argv: list[str] | None = None) -> int:
    """The ``uvbrdf`` console script: parse ``argv`` and run the sub-command guarded."""
    parser = build_parser()
    args = parser.parse_args(argv)
    if not getattr(args, "command", None):
        parser.print_help()
        return 0
    module = importlib.import_module(f"uvbrdf.cli.commands.{args._module}")
    return guarded(args.command, lambda: module.run(args), debug=bool(getattr(args, "debug", 0)))


if __name__ == "__main__":  # pragma: no cover
    sys.exit(main())
