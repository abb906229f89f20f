"""The ``uvbrdf`` command line: :mod:`~uvbrdf.cli.main` parses, :mod:`~uvbrdf.cli.commands` acts."""

# the console script's entry point (pyproject.toml: uvbrdf = "uvbrdf.cli:main"), named by every
# installed script: the one name a sub-package shows again (docs/architecture.md)
from uvbrdf.cli.main import main

__all__ = ["main"]
