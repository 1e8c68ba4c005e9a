"""The worker processes a large plan runs on (its convex regions and its union), kept from one
plan to the next.

Two things make a process pool safe to start from a library:

* *No re-run of the caller's script.* ``forkserver`` and ``spawn`` children import the main
  module again, so a script without an ``if __name__ == "__main__":`` guard would plan again
  in every worker (and fail there, starting a pool while bootstrapping). The workers only
  ever run functions of ``planner``, so they are started with the main module hidden.
* *No orphans.* A worker exits within :data:`WATCH_SECONDS` of the planning process's death
  (a ``kill -9``, a benchmark's time-out): otherwise it would finish every chunk already
  queued to it, taking the cores from whatever runs next.
"""

from __future__ import annotations

import multiprocessing as mp
import os
import sys
import threading
import time
from concurrent.futures import ProcessPoolExecutor
from contextlib import contextmanager
from typing import Iterator

#: how often (s) a worker checks that the planning process is alive
WATCH_SECONDS = 0.5

_POOL: ProcessPoolExecutor | None = None
_POOL_SIZE = 0
_POOL_PID = 0
#: True in a pool worker (set by its initializer): a worker never starts a pool of its own
_IN_WORKER = False


def available_cores() -> int:
    """How many cores this process may run on."""
    try:
        return max(1, len(os.sched_getaffinity(0)))
    except AttributeError:  # not Linux
        return max(1, os.cpu_count() or 1)


def can_start_workers() -> bool:
    """Whether this process may start worker processes: not when it is a daemonic process
    itself (a service worker: multiprocessing refuses it children, and its own server
    already runs one planning process per core), nor when it is one of these workers; then
    plans run in this process."""
    return not mp.current_process().daemon and not _IN_WORKER


def _watch(parent: int) -> None:
    """Worker initializer: mark the process as a worker, and exit it once ``parent`` (the
    planning process's pid) is gone."""
    global _IN_WORKER
    _IN_WORKER = True

    def watch() -> None:
        while True:
            time.sleep(WATCH_SECONDS)
            try:
                os.kill(parent, 0)
            except (ProcessLookupError, PermissionError):  # gone (or its pid reused by another user)
                os._exit(70)

    threading.Thread(target=watch, name="visplan-parent-watch", daemon=True).start()


def _ready() -> int:
    return os.getpid()


@contextmanager
def main_hidden() -> Iterator[None]:
    """While active, the main module looks like an interactive session's to multiprocessing
    (no ``__file__``, no ``__spec__``), so new children do not import it again."""
    main = sys.modules.get("__main__")
    if main is None:
        yield
        return
    names = vars(main)
    saved: dict[str, object] = {n: names.pop(n) for n in ("__file__", "__spec__") if n in names}
    main.__spec__ = None
    try:
        yield
    finally:
        names.pop("__spec__", None)
        names.update(saved)


def worker_pool(workers: int) -> ProcessPoolExecutor:
    """A pool of ``workers`` processes, started now and kept for the next calls
    (``forkserver`` where it exists, else ``spawn``: never ``fork``, which would copy this
    process's threads' locks)."""
    global _POOL, _POOL_SIZE, _POOL_PID
    if _POOL is None or _POOL_SIZE != workers or _POOL_PID != os.getpid():
        if _POOL is not None and _POOL_PID == os.getpid():
            _POOL.shutdown(wait=False, cancel_futures=True)
        method = "forkserver" if "forkserver" in mp.get_all_start_methods() and sys.platform != "darwin" else "spawn"
        ctx = mp.get_context(method)
        if method == "forkserver":
            ctx.set_forkserver_preload([])
        pool = ProcessPoolExecutor(max_workers=workers, mp_context=ctx, initializer=_watch,
                                   initargs=(os.getpid(),))
        with main_hidden():
            # every worker starts here, not lazily at some later submit: a task each,
            # submitted together, makes the pool start them all
            for fut in [pool.submit(_ready) for _ in range(workers)]:
                fut.result()
        _POOL, _POOL_SIZE, _POOL_PID = pool, workers, os.getpid()
    return _POOL
