"""Sub-commands of the ``uvbrdf`` console script, one module each.

Each module defines ``HELP`` (one line), ``add_arguments(parser)`` and ``run(args) -> int``.
"""
