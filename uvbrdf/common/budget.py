"""Size estimates before large allocations: refuse up front instead of a MemoryError later.

A command that is about to allocate arrays whose size follows from its arguments (photo sizes,
resolutions, counts) calls :func:`check_bytes` with an estimate first.  Over the limit it raises
:class:`~uvbrdf.errors.UvbrdfError` with the estimate, the limit and the fix, before any work.
The limit is ``$UVBRDF_MAX_BYTES`` (bytes, or with a ``K``/``M``/``G``/``T`` suffix, powers of
1024), else half of the machine's physical memory.

How a command uses it::

    from uvbrdf.common.budget import check_bytes

    check_bytes(n_photos * height * width * 3 * 4, "--photos x --size", "use fewer or smaller "
                "photos")
"""

from __future__ import annotations

import os
import re

from uvbrdf.errors import UvbrdfError

__all__ = ["max_bytes", "check_bytes", "format_bytes", "ENV_VAR"]

#: the environment variable holding the limit
ENV_VAR = "UVBRDF_MAX_BYTES"

_UNITS = {"": 1, "K": 1024, "M": 1024**2, "G": 1024**3, "T": 1024**4}


def format_bytes(n: float) -> str:
    """Human-readable size, powers of 1024.

    Examples
    --------
    >>> format_bytes(512), format_bytes(3 * 1024**3), format_bytes(28.4 * 1024**4)
    ('512 B', '3.0 GiB', '28.4 TiB')
    """
    n = float(n)
    for unit in ("B", "KiB", "MiB", "GiB", "TiB", "PiB"):
        if abs(n) < 1024 or unit == "PiB":
            return f"{n:.0f} {unit}" if unit == "B" else f"{n:.1f} {unit}"
        n /= 1024
    return f"{n:.1f} PiB"  # pragma: no cover


def _physical_memory() -> int:
    try:
        return int(os.sysconf("SC_PAGE_SIZE") * os.sysconf("SC_PHYS_PAGES"))
    except (ValueError, OSError, AttributeError):  # pragma: no cover - non-POSIX
        return 8 * 1024**3


def max_bytes() -> int:
    """The allocation limit: ``$UVBRDF_MAX_BYTES`` or half the physical memory.

    Examples
    --------
    >>> import os
    >>> saved = os.environ.get("UVBRDF_MAX_BYTES")
    >>> os.environ["UVBRDF_MAX_BYTES"] = "2G"
    >>> max_bytes()
    2147483648
    >>> os.environ["UVBRDF_MAX_BYTES"] = "500M"
    >>> format_bytes(max_bytes())
    '500.0 MiB'
    >>> _ = os.environ.pop("UVBRDF_MAX_BYTES") if saved is None else os.environ.update(
    ...     UVBRDF_MAX_BYTES=saved)
    """
    raw = os.environ.get(ENV_VAR, "").strip()
    if not raw:
        return _physical_memory() // 2
    m = re.fullmatch(r"(\d+(?:\.\d+)?)\s*([KMGT]?)(?:i?B)?", raw, flags=re.IGNORECASE)
    if not m:
        raise UvbrdfError(f"${ENV_VAR}={raw!r}: give a size in bytes, e.g. 8G or 500M")
    return int(float(m.group(1)) * _UNITS[m.group(2).upper()])


def check_bytes(nbytes: float, what: str, fix: str) -> None:
    """Refuse an allocation of about ``nbytes`` over :func:`max_bytes`.

    Parameters
    ----------
    nbytes : estimated size of the largest allocation(s) the work will make.
    what : the argument(s) it follows from, e.g. ``"--size 200000x200000"``.
    fix : what to do instead, e.g. ``"use a smaller --size"``.

    Raises
    ------
    UvbrdfError
        ``"<what>: needs about <estimate>, over the memory limit <limit> ($UVBRDF_MAX_BYTES);
        <fix> or raise the limit"``.

    Examples
    --------
    >>> check_bytes(1024, "--size 16x16", "use a smaller --size")
    >>> try:
    ...     check_bytes(2**60, "--size 200000x200000", "use a smaller --size")
    ... except UvbrdfError as e:
    ...     print(str(e)[:50])
    --size 200000x200000: needs about 1024.0 PiB, over
    """
    limit = max_bytes()
    if not nbytes <= limit:    # also catches NaN
        raise UvbrdfError(f"{what}: needs about {format_bytes(nbytes)}, over the memory limit "
                          f"{format_bytes(limit)} (${ENV_VAR}); {fix}, or raise the limit")
