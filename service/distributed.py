"""The Celery executor: plan jobs go through a broker to ``visplan worker`` processes on any
number of hosts, all sharing one PostgreSQL job store (issue 14).

Topology::

    clients ─HTTP─> visplan serve --executor celery (×N, any host) ──┐ dispatch (job id)
                        │  store (jobs, parts, artifact bytes)        v
                        └──────────────> PostgreSQL <──── visplan worker (×M, any host)
                                                              ^  Redis or RabbitMQ broker

The job store stays the one truth; the broker only says "job X wants running":

- **Dispatch.** An API server creates the job (``queued``) and its supervisor thread sends
  one ``visplan.run_job(job_id)`` message per job it marks dispatched (a compare-and-set, so
  each job is sent by one server). A worker *claims* the job (queued -> running, attempt + 1,
  compare-and-set); a message for a job that is not queued (running elsewhere, finished,
  canceled, deleted) is acknowledged and dropped. So a duplicate or re-delivered message
  never runs a job twice, and a job never succeeds twice: every later write is a
  compare-and-set on the attempt number.
- **Lost workers.** Messages are acknowledged late (after the task) and re-delivered when a
  worker process dies (``task_reject_on_worker_lost``); the running worker writes a heartbeat
  every ``VISPLAN_HEARTBEAT_SECONDS``. A running job silent for ``VISPLAN_LEASE_HEARTBEATS``
  heartbeats lost its worker (a killed process, a dead host, a network partition): any API
  server re-queues it (or fails it ``worker_lost`` after ``VISPLAN_MAX_ATTEMPTS``) and
  dispatches it again.
- **Lost messages.** A broker that lost its queue (Redis without persistence, restarted)
  holds fewer messages than there are queued jobs: the supervisors send the missing ones
  again (oldest first; a duplicate is dropped at claim).
- **Time limit.** The planner stops itself at 95 % of ``VISPLAN_JOB_TIMEOUT`` (a
  ``too_complex`` failure with the reason); Celery's soft limit at the time limit and its
  grace (``Settings.kill_after``) fails the job ``timeout``; its hard limit 30 s later kills
  the process, and the job is failed ``timeout`` by the lease check.
- **Cancel.** The API marks the job canceled; its worker sees it at its next heartbeat and
  ends its own process (Celery starts a new one); the re-delivered message is dropped.
- **Fan-out.** A plan with at least ``VISPLAN_FAN_OUT_REGIONS`` convex regions has its
  union (``planner.subdivide``) cut into cells: the first run stops when the cells are known
  (:class:`PieceExecutor` collects them), stores each batch of cells in the database and
  sends a Celery chord: a group of ``visplan.piece`` tasks (any worker) and a
  ``visplan.merge`` step, which runs the planner again with the pieces' results in place of
  the union's cells (the planner is deterministic: each batch is found by the digest of its
  input) and finishes the job. While its pieces run, the job's stage is ``pieces k/n``.

A worker needs no shared disk: parts come from the database (``VISPLAN_ARTIFACT_STORE=
database``), results go to it, and the data folder is a per-host cache.
"""

from __future__ import annotations

import hashlib
import logging
import os
import pickle
import signal
import socket
import sys
import threading
import time
from concurrent.futures import Executor as FuturesExecutor
from concurrent.futures import Future
from dataclasses import dataclass
from typing import Any, Callable

from celery import Celery, chord
from celery.exceptions import SoftTimeLimitExceeded
from celery.signals import worker_process_init
from kombu import Exchange, Queue  # type: ignore[attr-defined]

from service.config import Settings
from service.executor import Executor
from service.metrics import Metrics
from service.store import FAILED, QUEUED, RUNNING, JobStore, SqlJobStore

log = logging.getLogger("visplan.distributed")

#: the queue of whole jobs and the queue of fanned-out pieces (every worker takes both, in
#: turn, so the pieces of a big plan do not wait behind every queued job)
JOB_QUEUE, PIECE_QUEUE = "visplan.jobs", "visplan.pieces"
RUN_TASK, PIECE_TASK, MERGE_TASK = "visplan.run_job", "visplan.piece", "visplan.merge"
#: seconds a queued job's message may be missing from the broker before it is sent again
REDISPATCH_AFTER = 20.0
#: the hard time limit is this many seconds past the soft one (VISPLAN_JOB_TIMEOUT)
HARD_LIMIT_GRACE = 30.0


class PiecesNeeded(BaseException):
    """Raised through the planner by :class:`PieceExecutor` once a plan's union cells are
    known and not yet computed. A ``BaseException``: no ``except Exception`` on the way (the
    job runner's) may take it for a failure."""

    def __init__(self, batches: list[tuple[str, bytes]]) -> None:
        super().__init__(f"{len(batches)} union pieces to compute")
        self.batches = batches


def piece_key(payload: bytes) -> str:
    """The name part of a piece: a digest of its pickled input (cells and tolerance)."""
    return hashlib.sha256(payload).hexdigest()[:24]


class PieceExecutor(FuturesExecutor):
    """The ``union_executor`` of a Celery worker's plan (``planner.plan_visibility``).

    ``submit(fn, cells, tol)`` returns a finished future: with the stored result of that
    input when ``results`` (digest -> pickled result) has it, else with a
    :class:`PiecesNeeded` exception that lists every input submitted without a result (the
    planner submits all its cells before it waits for the first)."""

    def __init__(self, results: dict[str, bytes] | None = None) -> None:
        self.results = dict(results or {})
        self.missing: list[tuple[str, bytes]] = []

    def submit(self, fn: Callable[..., Any], /, *args: Any, **kwargs: Any) -> Future[Any]:
        from planner.subdivide import union_cells

        if fn is not union_cells or kwargs:
            raise TypeError("PieceExecutor runs planner.subdivide.union_cells(cells, tol) only")
        payload = pickle.dumps(args, protocol=pickle.HIGHEST_PROTOCOL)
        key = piece_key(payload)
        fut: Future[Any] = Future()
        if key in self.results:
            fut.set_result(pickle.loads(self.results[key]))
        else:
            self.missing.append((key, payload))
            fut.set_exception(PiecesNeeded(self.missing))
        return fut


def _piece_name(attempt: int, key: str, kind: str) -> str:
    return f"a{attempt}.{key}.{kind}"


def celery_app(settings: Settings) -> Celery:
    """The Celery application of ``settings`` (broker, backend, queues, limits) with the
    visplan tasks registered; the same on API servers (which send) and workers (which run)."""
    app = Celery("visplan", broker=settings.broker_url, backend=settings.result_backend or None,
                 set_as_current=False)
    limit = float(settings.kill_after)  # the time limit and its grace (Settings.kill_after)
    app.conf.update(
        task_acks_late=True,
        task_reject_on_worker_lost=True,
        worker_prefetch_multiplier=1,
        task_default_queue=JOB_QUEUE,
        # an exchange and routing key each: two queues bound alike would each get every message
        task_queues=tuple(Queue(q, Exchange(q, type="direct"), routing_key=q)
                          for q in (JOB_QUEUE, PIECE_QUEUE)),
        task_default_exchange=JOB_QUEUE, task_default_routing_key=JOB_QUEUE,
        task_routes={PIECE_TASK: {"queue": PIECE_QUEUE}, MERGE_TASK: {"queue": PIECE_QUEUE}},
        task_soft_time_limit=limit,
        task_time_limit=limit + HARD_LIMIT_GRACE,
        task_serializer="json", result_serializer="json", accept_content=["json"],
        result_expires=max(3600, int(2 * limit)),
        # Redis re-delivers an unacknowledged message after this: longer than any task runs
        broker_transport_options={"visibility_timeout": int(limit + 2 * HARD_LIMIT_GRACE + 60)},
        broker_connection_retry_on_startup=True,
        broker_connection_timeout=4,
        worker_hijack_root_logger=False,
        worker_cancel_long_running_tasks_on_connection_loss=False,
        task_track_started=False,
    )
    if settings.result_backend.startswith("db+"):
        app.conf.database_table_schemas = {"task": settings.database_schema,
                                           "group": settings.database_schema}
    _register_tasks(app, settings)
    return app


# -- the worker side --------------------------------------------------------------------------
@dataclass
class _WorkerContext:
    """What one worker (pool) process keeps between tasks."""

    settings: Settings
    store: SqlJobStore
    runner: Any  # service.worker.JobRunner
    ident: str


_CONTEXT: dict[int, _WorkerContext] = {}


def _context(settings: Settings) -> _WorkerContext:
    """This process's context (made on first use, after the pool's fork)."""
    ctx = _CONTEXT.get(os.getpid())
    if ctx is None:
        from service.worker import JobRunner

        store = SqlJobStore(settings.database_url, settings.database_schema, pool_size=2)
        runner = JobRunner(settings, store, timeouts=(SoftTimeLimitExceeded,))
        ctx = _WorkerContext(settings, store, runner, f"{socket.gethostname()}:{os.getpid()}")
        _CONTEXT.clear()  # a forked child drops its parent's (its connections are not its own)
        _CONTEXT[os.getpid()] = ctx
    return ctx


@worker_process_init.connect
def _fresh_process(**_: Any) -> None:
    _CONTEXT.clear()


class Heartbeat:
    """While in the ``with`` block, writes attempt ``attempt`` of ``job_id`` alive every
    ``interval`` seconds; when the store says the attempt no longer runs (canceled, timed
    out, re-queued after a lost lease) it ends this process, as the local executor kills
    the worker of a canceled job (the Celery pool starts another one)."""

    def __init__(self, store: JobStore, job_id: str, attempt: int, interval: float) -> None:
        self.store, self.job_id, self.attempt, self.interval = store, job_id, attempt, interval
        self._stop = threading.Event()
        self._thread = threading.Thread(target=self._run, daemon=True,
                                        name=f"heartbeat-{job_id}")

    def _run(self) -> None:
        while not self._stop.wait(self.interval):
            try:
                alive = self.store.heartbeat(self.job_id, self.attempt)
            except Exception as e:  # the store is down: keep working, try again
                log.warning("heartbeat of %s failed: %s", self.job_id, e)
                continue
            if not alive and not self._stop.is_set():
                log.warning("job %s attempt %d no longer runs here (canceled or taken over): "
                            "stopping this worker process", self.job_id, self.attempt)
                os.kill(os.getpid(), signal.SIGKILL)

    def __enter__(self) -> Heartbeat:
        self._thread.start()
        return self

    def __exit__(self, *exc: object) -> None:
        self._stop.set()
        self._thread.join(timeout=5)


def _register_tasks(app: Celery, settings: Settings) -> None:
    """Register the three visplan tasks on ``app``."""

    def fan_out(ctx: _WorkerContext, job_id: str, attempt: int, need: PiecesNeeded) -> None:
        for key, payload in need.batches:
            ctx.store.put_blob(job_id, _piece_name(attempt, key, "in"), payload)
        n = len(need.batches)
        ctx.store.set_progress(job_id, attempt, 0.7, f"pieces 0/{n}")
        header = [app.signature(PIECE_TASK, args=(job_id, attempt, key, n), queue=PIECE_QUEUE)
                  for key, _ in need.batches]
        chord(header)(app.signature(MERGE_TASK, args=(job_id, attempt), queue=PIECE_QUEUE,
                                    immutable=True))
        log.info("job %s attempt %d: %d union pieces sent to the workers", job_id, attempt, n)

    def run_attempt(ctx: _WorkerContext, job_id: str, attempt: int) -> str:
        prefix = f"a{attempt}."
        outs = {name.split(".")[1]: ctx.store.get_blob(job_id, name) or b""
                for name in ctx.store.blob_names(job_id, prefix) if name.endswith(".out")}
        ctx.runner.union_executor = PieceExecutor(outs)
        with Heartbeat(ctx.store, job_id, attempt, settings.heartbeat_seconds):
            try:
                status = str(ctx.runner.run(job_id, attempt))
            except PiecesNeeded as need:
                fan_out(ctx, job_id, attempt, need)
                return "fanned out"
        ctx.store.delete_blobs(job_id, prefix)
        return status

    @app.task(name=RUN_TASK, ignore_result=True)
    def run_job(job_id: str) -> str:
        """Claim queued job ``job_id`` and run it (dropped if it is not queued)."""
        ctx = _context(settings)
        job = ctx.store.claim(job_id, ctx.ident, os.getpid())
        if job is None:
            return "not queued"
        log.info("job %s attempt %d started", job_id, job.attempts)
        return run_attempt(ctx, job_id, job.attempts)

    @app.task(name=PIECE_TASK, ignore_result=False)
    def piece(job_id: str, attempt: int, key: str, total: int) -> str:
        """Compute one batch of a fanned-out plan's union cells and store the result."""
        from planner.subdivide import union_cells

        ctx = _context(settings)
        if not ctx.store.heartbeat(job_id, attempt):
            return "dropped"  # canceled, or a newer attempt: nothing to do
        payload = ctx.store.get_blob(job_id, _piece_name(attempt, key, "in"))
        if payload is None:
            return "dropped"
        try:
            cells, tol = pickle.loads(payload)
            with Heartbeat(ctx.store, job_id, attempt, settings.heartbeat_seconds):
                result = union_cells(cells, tol)
        except SoftTimeLimitExceeded:
            ctx.store.finish(job_id, attempt, FAILED, error_kind="timeout",
                             error=f"A piece of the plan ran longer than the time limit of "
                                   f"{settings.job_timeout:g} s and was stopped.")
            return "timeout"
        except Exception as e:  # a pure function of stored data: not worth another try
            ctx.store.finish(job_id, attempt, FAILED, error_kind="internal",
                             error=f"The planner failed unexpectedly in a piece of the "
                                   f"union: {type(e).__name__}: {e}"[:4000])
            return "failed"
        ctx.store.put_blob(job_id, _piece_name(attempt, key, "out"),
                           pickle.dumps(result, protocol=pickle.HIGHEST_PROTOCOL))
        done = sum(1 for n in ctx.store.blob_names(job_id, f"a{attempt}.") if n.endswith(".out"))
        ctx.store.set_progress(job_id, attempt, 0.7 + 0.15 * done / max(total, 1),
                               f"pieces {done}/{total}")
        return key

    @app.task(name=MERGE_TASK, ignore_result=True)
    def merge(job_id: str, attempt: int) -> str:
        """Finish a fanned-out plan: the planner again, with its pieces' results."""
        ctx = _context(settings)
        if not ctx.store.set_progress(job_id, attempt, 0.85, "merging pieces"):
            return "dropped"
        return run_attempt(ctx, job_id, attempt)


def run_worker(settings: Settings, *, concurrency: int, queues: list[str] | None = None,
               loglevel: str = "INFO", hostname: str | None = None) -> None:
    """Run a Celery worker of ``settings`` in this process until it is stopped (SIGTERM:
    warm shutdown, the running tasks finish; a second SIGTERM or SIGQUIT: at once, and their
    messages are re-delivered)."""
    settings.check_distributed()
    import planner  # noqa: F401  (once, in the parent: the pool's children inherit it)

    store = SqlJobStore(settings.database_url, settings.database_schema, pool_size=1)
    store.create_schema()
    store.dispose()
    from celery.utils.nodenames import default_nodename, host_format

    app = celery_app(settings)
    # %h, %n, %d as on celery's own command line (compose.yaml names workers visplan@%h)
    name = host_format(default_nodename(hostname or f"visplan@{socket.gethostname()}.{os.getpid()}"))
    worker = app.Worker(
        concurrency=concurrency, pool="prefork", loglevel=loglevel,
        queues=queues or [JOB_QUEUE, PIECE_QUEUE], prefetch_multiplier=1,
        hostname=name, optimization="fair", without_gossip=True, without_mingle=True,
    )
    from celery.signals import worker_ready

    def announce(**_: Any) -> None:
        # whatever the log level: scripts and tests wait for this line
        taken = ", ".join(queues or [JOB_QUEUE, PIECE_QUEUE])
        print(f"visplan worker {name}: ready, taking {taken}", file=sys.stderr, flush=True)

    worker_ready.connect(announce, weak=False)
    worker.start()
    code = getattr(worker, "exitcode", 0) or 0
    if code:
        raise SystemExit(code)


# -- the API side ------------------------------------------------------------------------------
class CeleryExecutor(Executor):
    """The API server's half of the Celery executor (see the module docstring): a supervisor
    thread that dispatches queued jobs, re-queues jobs whose worker went silent, and sends
    again the messages a broker lost.

    Parameters
    ----------
    store : JobStore
        The job store every host shares (PostgreSQL).
    settings : Settings
        Broker, time limit, attempt limit, heartbeat and lease.
    metrics : Metrics, optional
        Where to count lost workers, re-dispatches and finished jobs.
    poll_interval : float
        Seconds between supervisor rounds when nothing wakes it.
    """

    def __init__(self, store: JobStore, settings: Settings, metrics: Metrics | None = None,
                 poll_interval: float = 1.0) -> None:
        settings.check_distributed()
        self.store, self.settings, self.metrics = store, settings, metrics
        self.poll_interval = poll_interval
        self.app = celery_app(settings)
        self._wake = threading.Event()
        self._stopping = threading.Event()
        self._thread: threading.Thread | None = None
        self._last_scan = 0.0
        self._broker_ok: tuple[float, bool, str] = (0.0, False, "not checked yet")
        self._workers: tuple[float, int] = (0.0, 0)
        self._depth: dict[str, int] = {}
        self._lock = threading.Lock()

    @property
    def lease(self) -> float:
        """Seconds a running job may go without a heartbeat before it counts as lost."""
        return self.settings.heartbeat_seconds * self.settings.lease_heartbeats

    # -- interface -------------------------------------------------------------------------
    def start(self) -> None:
        self._thread = threading.Thread(target=self._run, name="visplan-dispatcher",
                                        daemon=True)
        self._thread.start()

    def stop(self) -> None:
        self._stopping.set()
        self._wake.set()
        if self._thread is not None:
            self._thread.join(timeout=15)
        try:
            self.app.pool.force_close_all()
        except Exception:  # pragma: no cover - closing a broken connection
            pass

    def notify(self) -> None:
        self._wake.set()

    def cancel(self, job_id: str) -> None:
        """Nothing to send: the job's worker reads the cancel at its next heartbeat."""

    def health(self) -> tuple[bool, str]:
        if self._thread is None or not self._thread.is_alive():
            return False, "the job dispatcher is not running"
        ok, why = self.broker_health()
        if not ok:
            return False, why
        n = self.worker_count()
        return True, (f"broker ok, {n} worker(s) answer" if n else
                      "broker ok, but no worker answers yet: jobs wait in the queue")

    def worker_counts(self) -> tuple[int, int]:
        alive = self.worker_count()
        try:
            running = self.store.count_by_status().get(RUNNING, 0)
        except Exception:  # no store yet (the metrics are described before it starts)
            running = 0
        return alive, running

    def gauges(self) -> list[tuple[str, str, dict[str, str], float]]:
        out: list[tuple[str, str, dict[str, str], float]] = []
        for queue, n in self.queue_depths().items():
            out.append(("visplan_broker_queue_depth", "Messages waiting in the broker, by queue.",
                        {"queue": queue}, float(n)))
        in_flight = 0
        for job in self.store.list_jobs(None, (RUNNING,), limit=1000):
            done, _, total = job.stage.removeprefix("pieces ").partition("/")
            if job.stage.startswith("pieces ") and done.isdigit() and total.isdigit():
                in_flight += int(total) - int(done)
        out.append(("visplan_pieces_in_flight", "Union pieces of fanned-out plans not yet "
                    "computed.", {}, float(in_flight)))
        return out

    # -- broker --------------------------------------------------------------------------------
    def broker_health(self, max_age: float = 2.0) -> tuple[bool, str]:
        """(reachable, why) for the broker, checked at most every ``max_age`` seconds."""
        t, ok, why = self._broker_ok
        if time.monotonic() - t < max_age:
            return ok, why
        try:
            with self.app.connection_for_write() as conn:
                conn.ensure_connection(max_retries=1, timeout=2)
            ok, why = True, "broker ok"
        except Exception as e:
            ok, why = False, f"the broker is unreachable: {type(e).__name__}: {e}"
        self._broker_ok = (time.monotonic(), ok, why)
        return ok, why

    def worker_count(self, max_age: float = 5.0) -> int:
        """Workers that answered a ping (at most every ``max_age`` seconds)."""
        t, n = self._workers
        if time.monotonic() - t < max_age:
            return n
        try:
            replies = self.app.control.ping(timeout=0.5) or []
            n = len(replies)
        except Exception:
            n = 0
        self._workers = (time.monotonic(), n)
        return n

    def queue_depths(self) -> dict[str, int]:
        """Messages waiting in each visplan queue (the last figures read)."""
        with self._lock:
            return dict(self._depth)

    def _read_depths(self) -> dict[str, int]:
        out = {}
        with self.app.connection_for_read() as conn:
            for q in (JOB_QUEUE, PIECE_QUEUE):
                # a channel each: a failed passive declare closes its channel (AMQP)
                ch = conn.channel()
                try:
                    out[q] = int(ch.queue_declare(queue=q, passive=True).message_count)
                except conn.channel_errors:  # no such queue yet: no worker declared it
                    out[q] = 0
                finally:
                    try:
                        ch.close()
                    except Exception:  # pragma: no cover - already closed by the broker
                        pass
        with self._lock:
            self._depth = out
        return out

    # -- supervisor ----------------------------------------------------------------------------
    def _run(self) -> None:
        while not self._stopping.is_set():
            try:
                self._tick()
            except Exception as e:
                log.warning("dispatcher round failed (%s: %s); retrying", type(e).__name__, e)
                self._broker_ok = (0.0, False, f"{type(e).__name__}: {e}")
            self._wake.wait(self.poll_interval)
            self._wake.clear()

    def _send(self, job_ids: list[str]) -> None:
        for job_id in job_ids:
            self.app.send_task(RUN_TASK, args=(job_id,), queue=JOB_QUEUE)
            log.info("job %s dispatched", job_id)

    def _tick(self) -> None:
        ids = self.store.take_undispatched()
        try:
            self._send(ids)
        except Exception:
            self.store.clear_dispatch(ids)  # the broker is down: the next round tries again
            raise
        now = time.monotonic()
        if now - self._last_scan < max(1.0, self.settings.heartbeat_seconds):
            return
        self._last_scan = now
        self._expire_leases()
        self._resend_lost_messages()

    def _expire_leases(self) -> None:
        now = time.time()
        limit = self.settings.kill_after + HARD_LIMIT_GRACE
        for job in self.store.stale_running(now - self.lease):
            ran = now - (job.started_at or now)
            if ran > limit:
                if self.store.finish(
                        job.id, job.attempts, FAILED, error_kind="timeout",
                        error=f"The job ran longer than the time limit of "
                              f"{self.settings.job_timeout:g} s and was stopped. Use a smaller "
                              f"workspace, a prune_depth, or ask the operator to raise "
                              f"VISPLAN_JOB_TIMEOUT."):
                    log.warning("job %s exceeded its time limit", job.id)
                    if self.metrics is not None:
                        self.metrics.jobs_finished.labels(state=FAILED).inc()
                continue
            if job.stage.startswith("pieces"):
                continue  # its pieces wait for a worker; the time limit above still holds
            reason = (f"its worker ({job.worker or '?'}) stopped sending heartbeats for "
                      f"{self.lease:g} s (killed, out of memory, its host down or cut off)")
            new = self.store.lose(job.id, job.attempts, reason, self.settings.max_attempts)
            if new is None:
                continue
            log.error("job %s attempt %d: %s -> %s", job.id, job.attempts, reason, new)
            if self.metrics is not None:
                self.metrics.workers_lost.labels(reason="heartbeat").inc()
                if new == FAILED:
                    self.metrics.jobs_finished.labels(state=FAILED).inc()
                else:
                    self.metrics.task_retries.labels(reason="worker_lost").inc()
            self._wake.set()

    def _resend_lost_messages(self) -> None:
        queued = self.store.count_by_status().get(QUEUED, 0)
        if queued == 0:
            self._read_depths()
            return
        depth = self._read_depths().get(JOB_QUEUE, 0)
        missing = queued - depth
        if missing <= 0:
            return
        ids = self.store.redispatch(time.time() - REDISPATCH_AFTER, missing)
        if ids:
            log.warning("the broker holds %d message(s) for %d queued job(s): sending %d "
                        "again", depth, queued, len(ids))
            self._send(ids)
            if self.metrics is not None:
                self.metrics.task_retries.labels(reason="message_lost").inc(len(ids))
