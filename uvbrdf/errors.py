"""The project's one exception type.

Every error raised on bad input is a :class:`UvbrdfError` whose message says what was wrong,
which file or argument it concerns, and what to do about it. The command line prints the message
(no traceback) and exits with status 2.
"""

from __future__ import annotations

__all__ = ["UvbrdfError"]


class UvbrdfError(ValueError):
    """Bad input or a missing resource, with a message that names the fix.

    Subclasses :class:`ValueError` so that generic callers catching ``ValueError`` still work.

    Examples
    --------
    >>> try:
    ...     raise UvbrdfError("foo.binary: truncated (got 12 bytes); re-download the file")
    ... except ValueError as e:
    ...     print(e)
    foo.binary: truncated (got 12 bytes); re-download the file
    """
