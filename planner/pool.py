"""The worker processes a large plan runs on (its convex regions and its union), kept from one
plan to the next.

Four things make a process pool safe, and quick, to start from a library:

* *No re-run of the caller's script.* ``forkserver`` and ``spawn`` children import the main
  module again, so a script without an ``if __name__ == "__main__":`` guard would plan again
  in every worker (and fail there, starting a pool while bootstrapping). The workers only
  ever run functions of ``planner``, so they are started with the main module hidden.
* *A start in the background.* A worker imports ``planner`` (with trimesh and scipy) before
  it can run anything: about 1.3 s here. The fork server imports it once (:data:`PRELOAD`),
  on one core, and :func:`start_soon` has that done by a thread while the plan selects its
  faces; :func:`shared_map` makes the last chunks in this process until the workers are up.
* *No orphans.* A worker exits within :data:`WATCH_SECONDS` of the planning process's death
  (a ``kill -9``, a benchmark's time-out), even while that process is a zombie that its own
  parent has not reaped (a worker holds the planning process's stdout, so a parent reading
  it to its end would wait for the worker): otherwise it would finish every chunk already
  queued to it, taking the cores from whatever runs next.
* *An exit that does not wait for ever.* ``concurrent.futures`` stops its pools when the
  interpreter exits, *before* it joins the threads still running, a pool's start
  (:func:`start_soon`) among them; a worker spawned by that start after the stop had
  counted the workers got no word to exit, and the stop waited for it for ever (seen once
  in a benchmark's child, a plan that had ended before its pool was up). So the exit first
  waits for the start to end (:func:`_finish_start`).
"""

from __future__ import annotations

import multiprocessing as mp
import os
import sys
import threading
import time
from concurrent.futures import Future, ProcessPoolExecutor
from concurrent.futures import wait as wait_for
from contextlib import contextmanager
from typing import Any, Callable, Generator, Iterator, Sequence, TypeVar

R = TypeVar("R")

#: how often (s) a worker checks that the planning process is alive
WATCH_SECONDS = 0.5
#: how often (s) :func:`shared_map` calls its ``wait`` check while a chunk is awaited
WAIT_SECONDS = 0.25

_POOL: ProcessPoolExecutor | None = None
_POOL_SIZE = 0
_POOL_PID = 0
#: one start-up task per worker of the pool: all done once every worker has started
_STARTED: list[Future[int]] = []
#: held while a pool is made (by :func:`start_soon`'s thread or a caller)
_LOCK = threading.RLock()
_STARTER: threading.Thread | None = None
#: what the fork server imports before it forks the workers: what a worker runs (the convex
#: regions, the union's groups), imported once rather than once in every worker
PRELOAD = ["planner.region"]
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
            if not _alive(parent):
                os._exit(70)

    threading.Thread(target=watch, name="visplan-parent-watch", daemon=True).start()


def _alive(pid: int) -> bool:
    """Whether process ``pid`` runs: not gone (nor its pid taken by another user's process),
    and not a zombie, dead but not yet reaped by its parent (read from ``/proc`` where there
    is one)."""
    try:
        os.kill(pid, 0)
    except (ProcessLookupError, PermissionError):
        return False
    try:
        with open(f"/proc/{pid}/stat", "rb") as f:
            stat = f.read()
    except OSError:  # no /proc here, or the process just went: os.kill's answer stands
        return True
    return stat[stat.rfind(b")") + 2:][:1] not in (b"Z", b"X")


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
    global _POOL, _POOL_SIZE, _POOL_PID, _STARTED
    with _LOCK:
        if not _made(workers):
            old, mine = _forget()
            if old is not None and mine:
                old.shutdown(wait=False, cancel_futures=True)
            method = "forkserver" if "forkserver" in mp.get_all_start_methods() and sys.platform != "darwin" else "spawn"
            ctx = mp.get_context(method)
            if method == "forkserver":
                ctx.set_forkserver_preload(PRELOAD)
            pool = ProcessPoolExecutor(max_workers=workers, mp_context=ctx, initializer=_watch,
                                       initargs=(os.getpid(),))
            with main_hidden():
                # every worker starts here, not lazily at some later submit: a task each,
                # submitted together, makes the pool start them all
                _STARTED = [pool.submit(_ready) for _ in range(workers)]
            _POOL, _POOL_SIZE, _POOL_PID = pool, workers, os.getpid()
        started = _STARTED
    for fut in started:
        fut.result()
    assert _POOL is not None  # made above
    return _POOL


def _forget() -> tuple[ProcessPoolExecutor | None, bool]:
    """Forget the pool (the caller holds ``_LOCK``): the pool that was kept, or None, and
    whether this process made it (a forked child inherits its parent's, which it must not
    stop)."""
    global _POOL, _POOL_SIZE, _POOL_PID, _STARTED
    pool, mine = _POOL, _POOL_PID == os.getpid()
    _POOL, _POOL_SIZE, _POOL_PID, _STARTED = None, 0, 0, []
    return pool, mine


def _made(workers: int) -> bool:
    """Whether this process has made a pool of ``workers`` processes (started or not)."""
    return _POOL is not None and _POOL_SIZE == workers and _POOL_PID == os.getpid()


def ready(workers: int) -> bool:
    """Whether a pool of ``workers`` processes is up: every worker has started."""
    return _made(workers) and all(f.done() for f in _STARTED)


def start_soon(workers: int) -> None:
    """Start a pool of ``workers`` processes (:func:`worker_pool`) on a thread of its own,
    unless one is up or starting: this process goes on meanwhile."""
    global _STARTER
    if ready(workers) or (_STARTER is not None and _STARTER.is_alive()):
        return
    # not a daemon, and waited for at exit before the pools stop (_finish_start): an
    # interpreter that exits meanwhile waits for the start (about a second) rather than
    # leave the pool half made
    _STARTER = threading.Thread(target=_start_quietly, args=(workers,), name="visplan-pool-start")
    _STARTER.start()


def _finish_start() -> None:
    """At the interpreter's exit, before ``concurrent.futures`` stops its pools (see the
    module docstring): wait for a pool's start still running."""
    starter = _STARTER
    if starter is not None and starter.is_alive() and starter is not threading.current_thread():
        starter.join(FINISH_START_SECONDS)


#: longest wait (s) at exit for a pool's start (:func:`_finish_start`); a start takes about a
#: second here
FINISH_START_SECONDS = 60.0

# threading's exit hooks run in the reverse order of their registration, before the threads
# are joined; concurrent.futures.process registered its own when it was imported above
try:
    threading._register_atexit(_finish_start)  # type: ignore[attr-defined]
except RuntimeError:  # imported while the interpreter already shuts down: no pool will start
    pass


def _start_quietly(workers: int) -> None:
    try:
        worker_pool(workers)
    except Exception:  # noqa: BLE001 - the caller finds no pool ready and runs its work itself
        pass


def stop_workers() -> None:
    """Kill this process's pool, its busy workers too, and forget it (the next call that
    needs one starts a new pool): what a chunk already running would otherwise go on
    computing after its caller has stopped (a plan past its budget). Never raises: it runs
    while the caller's own exception passes."""
    with _LOCK:
        pool, mine = _forget()
    if pool is None or not mine:
        return
    try:
        # ProcessPoolExecutor has no public way to stop a running task: its processes are
        # killed
        procs = list((getattr(pool, "_processes", None) or {}).values())
        for proc in procs:
            proc.kill()
        # a task still being written to the dead workers' pipe would hold the pool's
        # threads, and so the interpreter's exit, for ever (CPython issue 94777, mended in
        # 3.11.7 and 3.12, not in 3.10): close the pipe's reading end, as the mend does
        queue = getattr(pool, "_call_queue", None)
        if queue is not None:
            queue._reader.close()
        # a worker killed while it wrote a result leaves the pool's thread waiting for the
        # rest of it for ever, and so the interpreter's exit (seen: a test run that had
        # passed did not end): with this process's end of that pipe closed too, no writer is
        # left, the thread reads the end of the pipe and gives the pool up as broken
        results = getattr(pool, "_result_queue", None)
        if results is not None:
            results._writer.close()
        pool.shutdown(wait=False, cancel_futures=True)
        for proc in procs:
            proc.join(5)
    except Exception:  # noqa: BLE001 - the pool is forgotten whatever happens here
        pass


def shared_map(fn: Callable[[Sequence[Any]], R], items: Sequence[Any], workers: int, size: int,
               step: int, here: Callable[[R], None] | None = None,
               wait: Callable[[], None] | None = None) -> Generator[tuple[Sequence[Any], R], None, None]:
    """``(chunk, fn(chunk))`` for consecutive chunks of ``items``, in order, made on a pool
    of ``workers`` processes in chunks of ``size``. Until that pool is up (it is started if
    need be, :func:`start_soon`), this process makes chunks of ``step`` itself, from the end,
    and calls ``here(result)`` after each (a budget check, say); the rest go to the pool
    once it is up, or are made here too if it never comes up; those not started are
    cancelled when a chunk fails or the caller stops reading, and when some are running
    then, the pool is stopped (:func:`stop_workers`: its workers would go on with them).
    While a chunk on the pool is awaited, ``wait()`` (a budget check, say) is called every
    :data:`WAIT_SECONDS`; what it raises stops the map so. ``fn`` must be a pure function of its (picklable)
    argument: the results are the same wherever it runs."""
    n = len(items)
    hi = n
    tail: list[tuple[Sequence[Any], R]] = []
    if not ready(workers):
        start_soon(workers)
        while hi > 0 and not ready(workers):
            if _STARTER is None or not _STARTER.is_alive():
                if not ready(workers):  # the start failed: everything is made here
                    step = hi
            lo = max(0, hi - step)
            chunk = items[lo:hi]
            result = fn(chunk)
            tail.append((chunk, result))
            if here is not None:
                here(result)
            hi = lo
    if hi > 0:
        runner = worker_pool(workers)
        chunks = [items[s:min(hi, s + size)] for s in range(0, hi, size)]
        futs = [runner.submit(fn, c) for c in chunks]
        try:
            for chunk, fut in zip(chunks, futs):
                while wait is not None and not fut.done():
                    wait_for([fut], timeout=WAIT_SECONDS)
                    if not fut.done():
                        wait()
                yield chunk, fut.result()
        except BaseException:  # a failed chunk, or the caller stopped (its budget): no more work
            for fut in futs:
                fut.cancel()
            if not all(f.done() for f in futs):
                stop_workers()  # the chunks running would go on for nothing
            raise
    yield from reversed(tail)
