"""Progress bars: one helper for every long loop of the package (tqdm, only when asked for).

A loop that may take long takes a ``progress`` flag and wraps its iterable (or counts its steps)
with :func:`progress_bar`; without the flag the loop runs bare and tqdm is never imported.
"""

from __future__ import annotations

from collections.abc import Iterable
from typing import Any, Protocol

__all__ = ["ProgressBar", "progress_bar"]


class ProgressBar(Protocol):
    """What the package's loops use of a bar they advance by hand (a tqdm bar has it all):
    its count ``n`` out of ``total``, and ``update``, ``set_description`` and ``close``."""

    n: float
    total: float

    def update(self, n: float = 1) -> object: ...

    def set_description(self, desc: str | None = None, refresh: bool = True) -> None: ...

    def close(self) -> None: ...


def progress_bar(iterable: Iterable[Any] | None = None, total: int | None = None,
                 desc: str = "", show: bool = True, **tqdm_options: Any) -> Any:
    """A tqdm bar over ``iterable`` (or a bar to ``update`` by hand when it is None).

    Without ``show`` the iterable itself is returned (None when there is none), so that the
    caller's loop is unchanged and a bar it updates by hand can be tested with ``is None``.

    Parameters
    ----------
    iterable : iterable, optional
        What the loop walks.
    total : int, optional
        Its length (when it has no ``len``).
    desc : str
        The bar's label.
    show : bool
        Whether to show a bar.
    **tqdm_options
        Passed to :class:`tqdm.auto.tqdm` (``leave``, ``unit``, ``unit_scale``...).

    Examples
    --------
    >>> list(progress_bar(range(3), 3, "steps", show=False))
    [0, 1, 2]
    >>> progress_bar(total=3, show=False) is None
    True
    """
    if not show:
        return iterable
    from tqdm.auto import tqdm

    return tqdm(iterable, total=total, desc=desc, **tqdm_options)
