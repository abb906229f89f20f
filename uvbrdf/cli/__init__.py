"""The ``uvbrdf`` command line: :mod:`~uvbrdf.cli.main` parses, :mod:`~uvbrdf.cli.commands` acts."""

from uvbrdf.cli.main import main

__all__ = ["main"]
