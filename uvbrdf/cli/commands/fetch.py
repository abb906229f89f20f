"""``uvbrdf fetch NAME [--dest DIR]``: download a dataset listed in ``data_manifest/``.

Files already present with the right size/sha256 are not downloaded again; see
:func:`uvbrdf.library.data.fetch`.
"""

from __future__ import annotations

import argparse

HELP = "download a dataset named in data_manifest/ (with hash checks)"


def add_arguments(parser: argparse.ArgumentParser) -> None:
    parser.add_argument("name", nargs="?", help="dataset name (see --list), e.g. merl-nbrdf")
    parser.add_argument("--dest", default=None,
                        help="destination folder (default: <cache>/data/NAME; cache: "
                             "$UVBRDF_CACHE_DIR or the OS cache folder)")
    parser.add_argument("--list", action="store_true", help="list the known datasets and exit")
    parser.add_argument("--no-progress", action="store_true", help="no progress bars")


def run(args: argparse.Namespace) -> int:
    from uvbrdf.errors import UvbrdfError
    from uvbrdf.library.data import fetch, list_manifests, read_manifest

    if args.list or not args.name:
        for n in list_manifests():
            m = read_manifest(n)
            print(f"{n:12s} {m['title']} [{m['licence']['spdx']}], {len(m['files'])} file(s)")
        if not args.name and not args.list:
            raise UvbrdfError("give a dataset NAME (one of the above)")
        return 0
    paths = fetch(args.name, dest=args.dest, progress=not args.no_progress)
    folders = sorted({str(p.parent) for p in paths})
    print(f"{args.name}: {len(paths)} file(s) ready in {', '.join(folders)}")
    return 0
