"""Run heavy input handling (mesh parsing, face extraction, target validation, mesh export)
in a short-lived child process with an address-space limit and a time limit, so that a
large or hostile upload cannot take the memory or the event loop of the API process.

Children are forked by a multiprocessing *forkserver* that has imported the planner once
(so a child starts in milliseconds, and the API process, which has threads, is never
forked). Each child arms ``PR_SET_PDEATHSIG`` (it dies with the fork server, which dies with
the API), sets ``RLIMIT_AS`` to its start-up size plus the budget, runs one function and
sends back its result. :func:`run` turns every way a child can fail into a
:class:`ChildFailure`: out of memory (a ``MemoryError`` or death by signal at the limit),
past the time limit (the child is killed), or an exception in the function.
"""

from __future__ import annotations

import ctypes
import logging
import multiprocessing
import os
import resource
import signal
import threading
import time
import traceback
from multiprocessing.connection import Connection
from typing import Any, Callable

log = logging.getLogger("visplan.isolation")

#: modules the fork server imports once, before it forks children
PRELOAD = ["service.parsing"]

_ctx = multiprocessing.get_context("forkserver")
_ctx.set_forkserver_preload(PRELOAD)


class ChildFailure(Exception):
    """A child process did not return a result.

    Attributes
    ----------
    reason : str
        ``memory`` (hit the memory limit), ``timeout`` (killed at the time limit),
        ``error`` (the function raised; ``kind`` and ``message`` say what), ``died``
        (killed by a signal, most likely at the memory limit) or ``crashed`` (exited without
        a result: a bug or a broken installation, not the input's fault).
    kind : str or None
        The ``kind`` of a ``planner.errors.VisplanError`` raised by the function.
    message : str
        What happened, in a sentence.
    """

    def __init__(self, reason: str, message: str, kind: str | None = None,
                 error_type: str | None = None) -> None:
        super().__init__(message)
        self.reason = reason
        self.kind = kind
        self.message = message
        self.error_type = error_type


def _die_with_parent() -> None:
    try:
        libc = ctypes.CDLL("libc.so.6", use_errno=True)
        libc.prctl(1, signal.SIGKILL, 0, 0, 0)  # PR_SET_PDEATHSIG
    except (OSError, AttributeError):  # pragma: no cover - not Linux
        pass


def _vm_size() -> int:
    try:
        with open("/proc/self/status") as f:
            for line in f:
                if line.startswith("VmSize:"):
                    return int(line.split()[1]) * 1024
    except OSError:  # pragma: no cover - no procfs
        pass
    return 0


def _child(conn: Connection, memory_bytes: int, func: Callable[..., Any],
           args: tuple[Any, ...]) -> None:
    _die_with_parent()
    signal.signal(signal.SIGINT, signal.SIG_IGN)  # the parent decides when we stop
    if memory_bytes > 0:
        limit = _vm_size() + memory_bytes
        resource.setrlimit(resource.RLIMIT_AS, (limit, limit))
    try:
        result: tuple[Any, ...] = ("ok", func(*args))
    except MemoryError:
        result = ("memory",)
    except BaseException as e:  # noqa: BLE001 - every failure goes back to the parent
        from planner.errors import VisplanError

        if isinstance(e, VisplanError):
            result = ("visplan", getattr(e, "kind", None), str(e), type(e).__name__)
        else:
            tb = traceback.format_exc(limit=8)
            result = ("exception", type(e).__name__, str(e)[:2000], tb[-4000:])
    try:
        conn.send(result)
    except MemoryError:
        conn.send(("memory",))
    finally:
        conn.close()


class Isolator:
    """Runs functions of :mod:`service.parsing` in child processes, at most ``concurrency``
    at a time, each with ``memory_bytes`` of address space beyond its start-up size (0: no
    limit) and ``timeout`` seconds. The children are daemonic unless ``daemon`` is False: a
    daemonic process may start no processes of its own, so a plan run in one uses one core
    (the command line's plan under a time budget is not daemonic: ``service.cli``). They are
    forked by the fork server, or with ``method="fork"`` from this process itself (only
    for a process without threads: the child then shares what this one has loaded, and
    ``func``'s arguments are not pickled)."""

    def __init__(self, memory_bytes: int, timeout: float, concurrency: int = 2, daemon: bool = True,
                 method: str = "forkserver") -> None:
        self.memory_bytes = int(memory_bytes)
        self.timeout = float(timeout)
        self.daemon = daemon
        self._ctx: Any = _ctx if method == "forkserver" else multiprocessing.get_context(method)
        self._slots = threading.BoundedSemaphore(max(1, concurrency))

    def warm(self) -> None:
        """Start the fork server now (it imports the planner once) rather than at the
        first upload."""
        self.run(os.getpid, timeout=max(self.timeout, 120.0))

    def run(self, func: Callable[..., Any], *args: Any, timeout: float | None = None) -> Any:
        """``func(*args)`` in a child process; returns its result or raises
        :class:`ChildFailure`. Blocks the calling thread (call it from a worker thread)."""
        limit = self.timeout if timeout is None else timeout
        with self._slots:
            return self._run(func, args, limit)

    def _run(self, func: Callable[..., Any], args: tuple[Any, ...], limit: float) -> Any:
        recv, send = self._ctx.Pipe(duplex=False)
        p = self._ctx.Process(target=_child, args=(send, self.memory_bytes, func, args),
                              name="visplan-parse", daemon=self.daemon)
        t0 = time.monotonic()
        try:
            p.start()
            send.close()
            if not recv.poll(limit):
                raise ChildFailure("timeout", f"the work took longer than the limit of "
                                              f"{limit:g} s and was stopped")
            try:
                msg = recv.recv()
            except (EOFError, OSError):
                p.join(5)
                code = p.exitcode
                if code is not None and code < 0:
                    try:
                        name = signal.Signals(-code).name
                    except ValueError:
                        name = f"signal {-code}"
                    raise ChildFailure("died", f"the parsing process was killed by {name}, "
                                               f"most likely at its memory limit") from None
                raise ChildFailure("crashed", f"the parsing process exited with code {code} "
                                              f"without a result") from None
        finally:
            recv.close()
            if p.pid is not None and p.is_alive():
                try:
                    os.kill(p.pid, signal.SIGKILL)
                except ProcessLookupError:
                    pass
            if p.pid is not None:
                p.join(10)
                try:
                    p.close()
                except ValueError:  # pragma: no cover - did not end after SIGKILL
                    log.error("parse child %s did not exit", p.pid)
            log.debug("child %s ran %.3f s", getattr(func, "__name__", func),
                      time.monotonic() - t0)
        if msg[0] == "ok":
            return msg[1]
        if msg[0] == "memory":
            raise ChildFailure("memory", f"the work needed more than the memory limit of "
                                         f"{self.memory_bytes // (1024 * 1024)} MiB")
        if msg[0] == "visplan":
            raise ChildFailure("error", msg[2], kind=msg[1], error_type=msg[3])
        log.warning("child %s raised %s: %s\n%s", getattr(func, "__name__", func), msg[1],
                    msg[2], msg[3])
        raise ChildFailure("error", f"{msg[1]}: {msg[2]}", error_type=msg[1])
