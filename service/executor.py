"""Executors run queued plan jobs. :class:`Executor` is the interface the API talks to;
:class:`LocalProcessExecutor` runs jobs in local worker processes.

The local executor keeps ``workers`` spawned worker processes (each imports the planner once
and then runs one job at a time, see :mod:`service.worker`) and a supervisor thread that

- claims queued jobs from the store for idle workers,
- notices a worker that died mid-job (SIGKILL, the OOM killer, a crash) at once through its
  process sentinel, re-queues the job (up to ``max_attempts`` lost attempts, then fails it
  with the reason) and starts a new worker,
- enforces the per-job time limit, and
- kills the worker of a job that was canceled (or otherwise taken away from it).

On start, jobs that a previous server left ``running`` are re-queued; on a clean stop, the
running jobs go back to the queue without counting as lost. The job store stays the only
truth: every transition is a compare-and-set on the job's attempt number.

:class:`service.distributed.CeleryExecutor` (Celery on Redis or RabbitMQ, with a PostgreSQL
store) implements the same :class:`Executor` methods; the API does not change.
"""

from __future__ import annotations

import abc
import fcntl
import logging
import multiprocessing
import os
import signal
import socket
import threading
import time
from dataclasses import dataclass, field
from multiprocessing.connection import Connection, wait
from multiprocessing.process import BaseProcess
from pathlib import Path
from typing import Any

from service.config import Settings
from service.metrics import Metrics
from service.store import FAILED, RUNNING, JobStore

log = logging.getLogger("visplan.executor")


class Executor(abc.ABC):
    """Runs the jobs of a :class:`~service.store.JobStore`. The store holds all state; an
    executor only moves queued jobs through running to a final state."""

    def acquire(self) -> None:
        """Claim exclusive use of the data folder before anything cleans it up (raises
        RuntimeError if another server holds it). A no-op for executors that own none."""

    @abc.abstractmethod
    def start(self) -> None:
        """Start running jobs (and recover jobs a previous instance left running)."""

    @abc.abstractmethod
    def stop(self) -> None:
        """Stop; jobs still running go back to the queue."""

    @abc.abstractmethod
    def notify(self) -> None:
        """A job was queued: look for work now rather than at the next poll."""

    @abc.abstractmethod
    def cancel(self, job_id: str) -> None:
        """The job was canceled in the store: stop its process if it runs here."""

    @abc.abstractmethod
    def health(self) -> tuple[bool, str]:
        """(ready, explanation) for /readyz."""

    def worker_counts(self) -> tuple[int, int]:
        """(alive, busy) worker processes, for metrics."""
        return (0, 0)

    def gauges(self) -> list[tuple[str, str, dict[str, str], float]]:
        """The executor's own metrics: (name, help, labels, value) each."""
        return []


def describe_exit(pid: int | None, exitcode: int | None) -> tuple[str, str]:
    """(sentence, short reason) for a worker process that ended with ``exitcode``."""
    if exitcode is None:
        return f"the worker process (pid {pid}) vanished", "unknown"
    if exitcode < 0:
        try:
            name = signal.Signals(-exitcode).name
        except ValueError:
            name = f"signal {-exitcode}"
        hint = " (the out-of-memory killer or an operator)" if name == "SIGKILL" else ""
        return f"the worker process (pid {pid}) was killed by {name}{hint}", name
    return f"the worker process (pid {pid}) exited with code {exitcode}", f"exit_{exitcode}"


@dataclass
class _Slot:
    index: int
    process: BaseProcess | None = None
    conn: Connection | None = None
    ready: bool = False
    job_id: str | None = None
    attempt: int = 0
    started: float = 0.0
    respawn_at: float = 0.0
    crash_streak: int = 0
    messages: list[Any] = field(default_factory=list)

    @property
    def pid(self) -> int | None:
        return None if self.process is None else self.process.pid


class LocalProcessExecutor(Executor):
    """Runs jobs in ``settings.workers`` local worker processes (spawn start method).

    Parameters
    ----------
    store : JobStore
        The store the API writes to; workers open their own connection to the same database.
    settings : Settings
        Worker count, time limit, attempt limit, data folder, database URL.
    metrics : Metrics, optional
        Where to count durations and worker losses.
    poll_interval : float
        Seconds between store polls when nothing wakes the supervisor.
    """

    def __init__(self, store: JobStore, settings: Settings, metrics: Metrics | None = None,
                 poll_interval: float = 0.5) -> None:
        self.store = store
        self.settings = settings
        self.metrics = metrics
        self.poll_interval = poll_interval
        self._ctx = multiprocessing.get_context("spawn")
        self._slots = [_Slot(i) for i in range(settings.workers)]
        self._stopping = threading.Event()
        self._wake_r, self._wake_w = socket.socketpair()
        self._wake_r.setblocking(False)
        self._wake_w.setblocking(False)
        self._cancels: set[str] = set()
        self._lock = threading.Lock()
        self._thread: threading.Thread | None = None
        self._lockfile: Any = None
        self._last_check = 0.0
        self._warmed = False
        self._ident = f"{socket.gethostname()}:{os.getpid()}"

    # -- interface -------------------------------------------------------------------------
    def acquire(self) -> None:
        """Take the data folder's lock (idempotent); raises RuntimeError naming the server
        that holds it. Called before any cleanup of the folder."""
        if self._lockfile is None:
            self._take_lock()

    def start(self) -> None:
        self.acquire()
        for job_id, status in self.store.recover_interrupted(self.settings.max_attempts):
            log.warning("job %s was left running by a previous server: now %s", job_id, status)
        # The supervisor thread spawns, respawns and stops every worker: a worker's
        # PR_SET_PDEATHSIG fires when the *thread* that forked it ends, so they must all come
        # from one thread that lives exactly as long as the executor (not, say, a threadpool
        # thread that is retired after a few idle seconds).
        self._thread = threading.Thread(target=self._run, name="visplan-supervisor", daemon=True)
        self._thread.start()

    def stop(self) -> None:
        self._stopping.set()
        self._wake()
        if self._thread is not None:
            self._thread.join(timeout=30)
            if self._thread.is_alive():
                log.error("the job supervisor did not stop within 30 s")
        else:
            self._release_lock()

    def _shutdown_workers(self) -> None:
        """Stop every worker (in the supervisor thread, their parent); running jobs go back to
        the queue without counting as lost. Then release the data folder."""
        for slot in self._slots:
            p = slot.process
            if p is None:
                continue
            if slot.job_id is not None:
                self._kill(slot)
                if self.store.release(slot.job_id, slot.attempt,
                                      f"attempt {slot.attempt}: the server stopped; re-queued"):
                    log.info("job %s re-queued at shutdown", slot.job_id)
                slot.job_id = None
            else:
                try:
                    if slot.conn is not None:
                        slot.conn.send(None)
                except OSError:
                    pass
                p.join(timeout=3)
                if p.is_alive():
                    self._kill(slot)
            self._close(slot)
        self._release_lock()

    def notify(self) -> None:
        # Only a worker without a job can take the new one now; a busy worker claims the next
        # queued job itself when it reports done (each tick ends in _dispatch). Waking the
        # supervisor on every submit made it compete with the event loop for the GIL:
        # measured by benchmarks/bench_service.py, the submit p99 at 50 connections was
        # 61-63 ms with a wake per submit and 52-54 ms without. A slot is free before its
        # claim, so a job committed after a claim found the queue empty still wakes it.
        if any(s.job_id is None for s in self._slots):
            self._wake()

    def _wake(self) -> None:
        try:
            self._wake_w.send(b"x")
        except (BlockingIOError, OSError):
            pass  # already woken

    def cancel(self, job_id: str) -> None:
        with self._lock:
            self._cancels.add(job_id)
        self._wake()

    def health(self) -> tuple[bool, str]:
        if self._thread is None or not self._thread.is_alive():
            return False, "the job supervisor is not running"
        ready = sum(1 for s in self._slots
                    if s.ready and s.process is not None and s.process.is_alive())
        if not self._warmed:
            return False, "the worker processes are still starting"
        if ready == 0 and all(s.crash_streak > 0 for s in self._slots):
            return False, ("every worker process dies while starting; the server log has "
                           "the error")
        # a worker being replaced (after a cancel, a time-out or a crash) is routine: the
        # API still queues jobs and the new worker takes them in a second or two
        return True, f"{ready} of {len(self._slots)} workers ready"

    def worker_counts(self) -> tuple[int, int]:
        alive = sum(1 for s in self._slots if s.process is not None and s.process.is_alive())
        busy = sum(1 for s in self._slots if s.job_id is not None)
        return alive, busy

    def worker_pids(self) -> dict[str, int]:
        """Job id -> pid of the worker process running it (for operators and tests)."""
        return {s.job_id: s.pid for s in self._slots if s.job_id and s.pid}

    # -- single instance per data folder -------------------------------------------------------
    def _take_lock(self) -> None:
        path = Path(self.settings.data_dir) / "executor.lock"
        path.parent.mkdir(parents=True, exist_ok=True)
        f = open(path, "a+")
        try:
            fcntl.flock(f.fileno(), fcntl.LOCK_EX | fcntl.LOCK_NB)
        except OSError:
            f.seek(0)
            other = f.read().strip()
            f.close()
            raise RuntimeError(
                f"another visplan server (pid {other or '?'}) runs jobs from {path.parent}; "
                f"stop it or use another --data-dir") from None
        f.seek(0)
        f.truncate()
        f.write(str(os.getpid()))
        f.flush()
        self._lockfile = f

    def _release_lock(self) -> None:
        if self._lockfile is not None:
            try:
                fcntl.flock(self._lockfile.fileno(), fcntl.LOCK_UN)
            finally:
                self._lockfile.close()
                self._lockfile = None

    # -- worker processes ----------------------------------------------------------------------
    def _spawn(self, slot: _Slot) -> None:
        from service.worker import worker_main

        parent, child = self._ctx.Pipe(duplex=True)
        p = self._ctx.Process(target=worker_main, args=(child, self.settings),
                              name=f"visplan-worker-{slot.index}", daemon=True)
        p.start()
        child.close()
        slot.process, slot.conn, slot.ready = p, parent, False
        slot.job_id = None
        log.info("worker %d started (pid %s)", slot.index, p.pid)

    def _kill(self, slot: _Slot) -> None:
        p = slot.process
        if p is None:
            return
        if p.is_alive():
            try:
                os.kill(p.pid, signal.SIGKILL)  # type: ignore[arg-type]
            except ProcessLookupError:
                pass
        p.join(timeout=10)

    def _close(self, slot: _Slot) -> None:
        if slot.conn is not None:
            slot.conn.close()
        if slot.process is not None:
            try:
                slot.process.close()
            except ValueError:  # still running (join timed out)
                pass
        slot.process, slot.conn, slot.ready = None, None, False

    # -- supervisor ----------------------------------------------------------------------------
    def _run(self) -> None:
        try:
            for slot in self._slots:
                self._spawn(slot)
            self._loop()
        finally:
            try:
                self._shutdown_workers()
            except Exception:
                log.exception("stopping the workers failed")

    def _loop(self) -> None:
        while not self._stopping.is_set():
            try:
                self._tick()
            except Exception:
                log.exception("supervisor tick failed; retrying")
                time.sleep(self.poll_interval)
            waitables: list[Any] = [self._wake_r]
            for s in self._slots:
                if s.process is not None and s.conn is not None:
                    waitables += [s.conn, s.process.sentinel]
            timeout = self.poll_interval
            if any(s.job_id for s in self._slots):
                timeout = min(timeout, 0.25)
            try:
                wait(waitables, timeout=timeout)
            except OSError:  # a connection closed under us
                pass
            try:
                while self._wake_r.recv(4096):
                    pass
            except (BlockingIOError, OSError):
                pass

    def _drain(self, slot: _Slot) -> None:
        conn = slot.conn
        if conn is None:
            return
        try:
            while conn.poll():
                msg = conn.recv()
                if msg[0] == "ready":
                    slot.ready = True
                    slot.crash_streak = 0
                    self._warmed = True
                elif msg[0] == "done" and msg[1] == slot.job_id:
                    self._record_done(slot, msg[2])
                    slot.job_id = None
        except (EOFError, OSError):
            pass

    def _record_done(self, slot: _Slot, status: str) -> None:
        if self.metrics is None:
            return
        elapsed = time.monotonic() - slot.started
        self.metrics.job_duration.labels(state=status).observe(elapsed)
        self.metrics.jobs_finished.labels(state=status).inc()

    def _tick(self) -> None:
        now = time.monotonic()
        with self._lock:
            cancels, self._cancels = self._cancels, set()
        check_store = now - self._last_check > 1.0
        running = [s.job_id for s in self._slots if s.job_id]
        states = self.store.get_statuses(running) if (running and check_store) else {}
        if check_store:
            self._last_check = now
        for slot in self._slots:
            self._drain(slot)
            p = slot.process
            if p is not None and not p.is_alive():
                p.join(0)
                self._drain(slot)  # a "done" sent just before exiting
                if slot.job_id is not None:
                    self._lost(slot, p.pid, p.exitcode)
                elif not slot.ready:
                    slot.crash_streak += 1
                    log.error("worker %d (pid %s) died while starting, exit code %s",
                              slot.index, p.pid, p.exitcode)
                    slot.respawn_at = now + min(30.0, 0.5 * 2 ** slot.crash_streak)
                self._close(slot)
            if slot.process is None:
                if not self._stopping.is_set() and now >= slot.respawn_at:
                    self._spawn(slot)
                continue
            if slot.job_id is None:
                continue
            job_id = slot.job_id
            if job_id in cancels or (job_id in states and states[job_id] != (RUNNING, slot.attempt)):
                log.info("job %s canceled or taken over: stopping worker pid %s", job_id, slot.pid)
                slot.job_id = None
                self._kill(slot)
                self._close(slot)
                self._spawn(slot)
            elif now - slot.started > self.settings.kill_after:
                limit = self.settings.job_timeout
                self.store.finish(
                    job_id, slot.attempt, FAILED, error_kind="timeout",
                    error=f"The job ran longer than the time limit of {limit:g} s and was "
                          f"stopped. Use a smaller workspace, a prune_depth, or ask the "
                          f"operator to raise VISPLAN_JOB_TIMEOUT.")
                log.warning("job %s exceeded %g s: killing worker pid %s", job_id, limit, slot.pid)
                slot.job_id = None
                if self.metrics is not None:
                    self.metrics.jobs_finished.labels(state=FAILED).inc()
                self._kill(slot)
                self._close(slot)
                self._spawn(slot)
        if not self._stopping.is_set():
            self._dispatch()

    def _lost(self, slot: _Slot, pid: int | None, exitcode: int | None) -> None:
        assert slot.job_id is not None
        sentence, reason = describe_exit(pid, exitcode)
        new = self.store.lose(slot.job_id, slot.attempt, sentence, self.settings.max_attempts)
        log.error("job %s attempt %d: %s -> %s", slot.job_id, slot.attempt, sentence, new)
        if self.metrics is not None:
            self.metrics.workers_lost.labels(reason=reason).inc()
            if new == FAILED:
                self.metrics.jobs_finished.labels(state=FAILED).inc()
        slot.job_id = None

    def _dispatch(self) -> None:
        for slot in self._slots:
            if slot.job_id is not None or not slot.ready or slot.conn is None:
                continue
            job = self.store.claim_next(f"{self._ident}/{slot.index}", slot.pid)
            if job is None:
                return
            slot.job_id, slot.attempt, slot.started = job.id, job.attempts, time.monotonic()
            try:
                slot.conn.send(("run", job.id, job.attempts))
            except OSError:
                pass  # the worker just died: the next tick counts the lost attempt
            log.info("job %s attempt %d -> worker %d (pid %s)", job.id, job.attempts,
                     slot.index, slot.pid)
