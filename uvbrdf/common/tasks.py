"""Where independent tasks run: a plain loop in this process, or a dask.distributed cluster.

The per-photo work of the alignment (:mod:`uvbrdf.capture.alignment.chunked`) and the tiles of the
reconstruction (:mod:`uvbrdf.svbrdf.tiled`) are independent, deterministic tasks.  They run
through one helper, :func:`run_tasks`, which maps a function over items

* in a plain loop in this process (``client=None``, the default), or
* as tasks on a :class:`distributed.Client` (Rocklin 2015, *Dask: parallel computation with
  blocked algorithms and task scheduling*; https://distributed.dask.org): a ``LocalCluster``
  of ``N`` worker processes (:func:`connect` with ``workers=N``) or an existing cluster
  (:func:`connect` with ``scheduler="tcp://host:8786"``).

Results are yielded in the order of the items whatever order the workers finish in, and at most
``window`` tasks are in flight, so the caller holds one result at a time and memory does not
grow with the number of items.  Each task must be a module-level function of picklable
arguments that returns the same value wherever it runs (the callers pin numba to one thread per
task inside workers, so the result does not depend on the number of workers).
"""

from __future__ import annotations

import logging
import os
import warnings
from collections import deque
from collections.abc import Callable, Iterable, Iterator, Sequence
from contextlib import contextmanager
from pathlib import Path
from typing import Any, TypeVar

from uvbrdf.errors import UvbrdfError

__all__ = ["connect", "load_once", "run_tasks", "worker_count"]

#: seconds :func:`connect` waits for a scheduler given by address to answer
CONNECT_TIMEOUT_S = 10.0


@contextmanager
def connect(workers: int = 0, scheduler: str | None = None,
            timeout: float = CONNECT_TIMEOUT_S) -> Iterator[Any]:
    """A dask.distributed ``Client`` for the duration of a ``with`` block, or None (in-process).

    Parameters
    ----------
    workers : int
        0 (default): no cluster, tasks run in a loop in this process (yields None).  N >= 1:
        a ``LocalCluster`` of N worker processes with one thread each, on the loopback
        interface and without a dashboard, closed at the end of the block.
    scheduler : str, optional
        Address of a running scheduler (``tcp://HOST:8786``, from ``dask scheduler``); its
        workers must see the same files (see ``docs/cluster.md``).  Wins over ``workers``.
    timeout : float
        Seconds to wait for the scheduler to answer before :class:`UvbrdfError`.

    Examples
    --------
    >>> with connect() as client:
    ...     list(run_tasks(abs, [-1, 2, -3], client))
    [1, 2, 3]
    """
    if scheduler is None and workers <= 0:
        if workers < 0:
            raise UvbrdfError(f"--workers must be >= 0, got {workers}")
        yield None
        return
    from distributed import Client, LocalCluster

    if scheduler is not None:
        try:
            client = Client(scheduler, timeout=timeout)
        except (OSError, TimeoutError, ValueError) as e:
            raise UvbrdfError(
                f"--scheduler {scheduler}: no dask scheduler answered within {timeout:g} s "
                f"({type(e).__name__}); start one with `dask scheduler` and check the address "
                "(tcp://HOST:8786)") from None
        try:
            yield client
        finally:
            client.close()
        return
    with warnings.catch_warnings():
        # without a dashboard the scheduler still serves health checks over HTTP, and says so
        # when another cluster holds the default port; it then takes a free one
        warnings.filterwarnings("ignore", message="Port .* is already in use")
        cluster = LocalCluster(n_workers=int(workers), threads_per_worker=1, processes=True,
                               host="127.0.0.1", dashboard_address=None,
                               silence_logs=logging.ERROR)     # no nanny chatter on stderr
    client = Client(cluster)
    try:
        yield client
    finally:
        client.close()
        cluster.close()


def worker_count(client: Any) -> int:
    """Threads the tasks can use at once: 1 in-process, else the cluster's worker threads.

    Examples
    --------
    >>> worker_count(None)
    1
    """
    if client is None:
        return 1
    info = client.scheduler_info()
    return max(1, sum(int(w.get("nthreads", 1)) for w in info.get("workers", {}).values()))


def run_tasks(fn: Callable[..., Any], items: Iterable[Any] | Sequence[Any], client: Any = None,
              *, args: Sequence[Any] = (), window: int | None = None,
              progress: Any = None) -> Iterator[Any]:
    """``fn(item, *args)`` for every item, yielded in the items' order.

    Parameters
    ----------
    fn : callable
        A module-level function (it is pickled to the workers).
    items : iterable
        One task per item.
    client : distributed.Client, optional
        None: a plain loop here.  Else the tasks are submitted to the client, at most
        ``window`` at a time; ``args`` are scattered to the workers once (large read-only
        inputs such as a dictionary table).
    window : int, optional
        Tasks in flight (default twice the cluster's threads).
    progress : uvbrdf.common.progress.ProgressBar, optional
        ``progress.update(1)`` after each result.

    Examples
    --------
    >>> list(run_tasks(pow, [1, 2, 3], args=(2,)))
    [1, 4, 9]
    """
    if client is None:
        for item in items:
            out = fn(item, *args)
            if progress is not None:
                progress.update(1)
            yield out
        return
    shared = [client.scatter(a, broadcast=True) if _is_large(a) else a for a in args]
    limit = window or 2 * worker_count(client)
    pending: deque[Any] = deque()
    it = iter(items)
    key = f"{getattr(fn, '__name__', 'task')}-{os.getpid()}-{id(pending)}"
    n = 0
    while True:
        while len(pending) < limit:
            try:
                item = next(it)
            except StopIteration:
                break
            pending.append(client.submit(fn, item, *shared, key=f"{key}-{n}", pure=False))
            n += 1
        if not pending:
            break
        fut = pending.popleft()
        out = fut.result()
        fut.release()
        if progress is not None:
            progress.update(1)
        yield out


T = TypeVar("T")

#: per ``load`` function, the one value :func:`load_once` keeps in this process, with its key
_LOADED: dict[str, tuple[str, Any]] = {}


def load_once(path: str, stamp: str, load: Callable[[str], T], value: T | None = None) -> T:
    """``load(path)``, read once per process and kept until the file ``path/stamp`` changes.

    The tasks of :func:`run_tasks` name what they read by its path (a capture folder, a chunked
    stack); a long-lived worker process reads it at its first task and keeps it for the next
    ones, and reads it again when the folder was rewritten at the same path (the modification
    time of ``stamp``, e.g. ``capture.json``, is part of the key).  One value per ``load``
    function is kept.  ``value``, when given, is stored as what ``load(path)`` returns now (a
    caller that has just read it itself).

    Examples
    --------
    >>> import tempfile
    >>> d = Path(tempfile.mkdtemp())
    >>> _ = (d / "v.txt").write_text("1")
    >>> reads = []
    >>> def read(p):
    ...     reads.append(p)
    ...     return (Path(p) / "v.txt").read_text()
    >>> load_once(str(d), "v.txt", read), load_once(str(d), "v.txt", read), len(reads)
    ('1', '1', 1)
    """
    try:
        key = f"{path}@{(Path(path) / stamp).stat().st_mtime_ns}"
    except OSError:
        key = str(path)
    name = f"{load.__module__}.{load.__qualname__}"
    if value is not None:
        _LOADED[name] = (key, value)
    hit = _LOADED.get(name)
    if hit is None or hit[0] != key:
        hit = _LOADED[name] = (key, load(path))
    return hit[1]


def _is_large(obj: Any) -> bool:
    """Objects worth scattering once instead of sending with every task (over ~1 MB)."""
    import numpy as np

    if isinstance(obj, np.ndarray):
        return obj.nbytes > 1 << 20
    for attr in ("table", "intensities"):           # a dictionary, an in-memory stack
        arr = getattr(obj, attr, None)
        if isinstance(arr, np.ndarray) and arr.nbytes > 1 << 20:
            return True
    return False
