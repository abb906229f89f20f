"""Sub-commands of the ``uvbrdf`` console script, one module each.

Each module defines ``HELP`` (one line), ``add_arguments(parser)`` and ``run(args) -> int``.
:func:`uvbrdf.cli.main.guarded` runs every ``run`` (one-line errors, warnings, interrupts; the
parser adds ``--force`` and ``--debug``); a command that writes declares its outputs first with
:class:`uvbrdf.common.outputs.OutputTransaction` (``--out`` checked before any work, written to a
temporary sibling, moved into place at the end) and checks large allocations with
:func:`uvbrdf.common.budget.check_bytes`.
"""
