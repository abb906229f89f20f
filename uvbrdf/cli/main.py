"""The ``uvbrdf`` command line: a thin layer that parses arguments and calls the package.

Sub-commands live in :mod:`uvbrdf.cli.commands`, one module each, imported only when used so that
``uvbrdf --help`` is fast.  Errors of the project (:class:`uvbrdf.errors.UvbrdfError`) print one
line and exit with status 2, never a traceback.
"""

from __future__ import annotations

import argparse
import importlib
import sys

from uvbrdf.errors import UvbrdfError

#: name -> (module under uvbrdf.cli.commands, one-line help)
COMMANDS: dict[str, tuple[str, str]] = {
    "demo": ("demo", "run the main job on the embedded default data, writing figures to results/"),
    "library": ("library", "tabulate a material library and write its figure"),
    "fetch": ("fetch", "download a dataset named in data_manifest/ (with hash checks)"),
    "identify": ("identify", "fit an analytic BRDF model to univariate samples (Sec. 3.1)"),
    "loo": ("loo", "leave-one-out BRDF recovery over a library (Sec. 3.2, Fig. 3)"),
    "target": ("target", "write the printable four-checkerboard target (PDF, PNG, JSON layout)"),
    "simulate": ("simulate", "render a synthetic flash capture with ground truth"),
    "align": ("align", "detect the boards, align the photos and write an aligned stack"),
    "reconstruct": ("reconstruct", "estimate per-pixel normals and SV-BRDFs (Sec. 4)"),
    "surface": ("surface", "integrate a reconstruction's normals into a 3-D surface (Sec. 5.1)"),
    "relight": ("relight", "re-render, edit materials and map material traits (Sec. 5.2)"),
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
    return parser


def main(argv: list[str] | None = None) -> int:
    parser = build_parser()
    args = parser.parse_args(argv)
    if not getattr(args, "command", None):
        parser.print_help()
        return 0
    module = importlib.import_module(f"uvbrdf.cli.commands.{args._module}")
    try:
        return int(module.run(args) or 0)
    except UvbrdfError as e:
        print(f"uvbrdf {args.command}: error: {e}", file=sys.stderr)
        return 2
    except KeyboardInterrupt:
        print("interrupted", file=sys.stderr)
        return 130


if __name__ == "__main__":  # pragma: no cover
    sys.exit(main())
