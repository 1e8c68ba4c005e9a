"""The worker process of :class:`~service.executor.LocalProcessExecutor`.

A worker imports the planner once, then loops: receive ``("run", job_id, attempt)`` from the
supervisor, run the job (progress into the store, artifacts written atomically, final state
by compare-and-set), answer ``("done", job_id, status)``. Bad input never escapes: a
``planner.errors.VisplanError`` fails the job with its message, any other exception fails it
with the exception's type and message. A worker dies with its server (PR_SET_PDEATHSIG).
"""

from __future__ import annotations

import ctypes
import logging
import os
import signal
import sys
import threading
import time
import traceback
from multiprocessing.connection import Connection
from typing import Any

from service.config import Settings
from service.store import COVERAGE, FAILED, PLAN, RUNNING, SUCCEEDED, JobStore, SqlJobStore, job_kind

log = logging.getLogger("visplan.worker")

#: how much lower than the server's a worker process's CPU priority is (``os.nice``). At 5
#: (a CFS weight of 335 against the API's 1,024) two planning workers on two cores doubled
#: the API's submit p99 under 50 connections (130-160 ms); at 10 (weight 110) it was 70-80 ms
WORKER_NICENESS = 10


def _die_with_parent() -> None:
    """Make the kernel kill this process when its parent dies (Linux), else poll the parent."""
    parent = os.getppid()
    try:
        libc = ctypes.CDLL("libc.so.6", use_errno=True)
        if libc.prctl(1, signal.SIGKILL, 0, 0, 0) == 0:  # PR_SET_PDEATHSIG
            if os.getppid() != parent:  # the parent died before prctl
                os._exit(1)
            return
    except (OSError, AttributeError):
        pass

    def watch() -> None:
        while True:
            time.sleep(1.0)
            if os.getppid() != parent:
                os._exit(1)

    threading.Thread(target=watch, daemon=True).start()


#: the least time (s) between two progress writes of a job in a worker (StoreProgress's
#: ``min_gap``): every write takes SQLite's one writer lock, which the API's inserts need too;
#: a 35 ms job reported ten stages, now it writes none between its claim and its end
PROGRESS_GAP = 0.2


class StoreProgress:
    """The planner's progress callback: writes (fraction, stage) into the store, at most every
    ``min_interval`` seconds unless the stage changes; never raises, never goes backwards.

    With ``min_gap``, two writes are at least that far apart whatever the stage: a report
    that comes sooner is kept and written when the gap is over (by a timer thread), unless a
    newer one replaces it or :meth:`close` (the job's end) drops it. ``since`` is the
    monotonic time of the job's last write before this object (its claim).

    Planner fractions are mapped into [``lo``, ``hi``] of the job's overall progress.
    """

    def __init__(self, store: JobStore, job_id: str, attempt: int, *, lo: float = 0.05,
                 hi: float = 0.95, min_interval: float = 0.25, min_gap: float = 0.0,
                 since: float | None = None) -> None:
        self.store, self.job_id, self.attempt = store, job_id, attempt
        self.lo, self.hi, self.min_interval = lo, hi, min_interval
        self.min_gap = min_gap
        self._last_t = 0.0
        self._last_stage: str | None = None
        self._fraction = 0.0
        self._lock = threading.Lock()
        self._written = since if since is not None else -float("inf")  # the last write
        self._pending: tuple[float, str] | None = None
        self._timer: threading.Timer | None = None
        self._closed = False

    def report(self, fraction: float, stage: str, *, force: bool = False) -> None:
        """Record overall progress ``fraction`` in [0, 1] at ``stage``."""
        try:
            f = min(max(float(fraction), 0.0), 1.0)
        except (TypeError, ValueError):
            f = self._fraction
        with self._lock:
            self._fraction = max(self._fraction, f)
            now = time.monotonic()
            stage = str(stage)
            if not force and stage == self._last_stage and now - self._last_t < self.min_interval:
                return
            self._last_t, self._last_stage = now, stage
            wait = self._written + self.min_gap - now
            if self._closed or wait <= 0:
                self._pending = None
                self._written = now
                write: tuple[float, str] | None = (self._fraction, stage)
            else:
                self._pending, write = (self._fraction, stage), None
                if self._timer is None:
                    self._timer = threading.Timer(wait, self._flush)
                    self._timer.daemon = True
                    self._timer.start()
        if write is not None:
            self._write(*write)

    def _flush(self) -> None:
        """The timer's end: write the report kept back, if any."""
        with self._lock:
            self._timer = None
            pending, self._pending = self._pending, None
            if pending is None or self._closed:
                return
            self._written = time.monotonic()
        self._write(*pending)

    def _write(self, fraction: float, stage: str) -> None:
        try:
            self.store.set_progress(self.job_id, self.attempt, fraction, stage)
        except Exception as e:  # progress is best effort; the job goes on
            log.warning("progress write for %s failed: %s", self.job_id, e)

    def close(self) -> None:
        """The job ended: drop a report kept back (its final state is written next)."""
        with self._lock:
            self._closed, self._pending = True, None
            timer, self._timer = self._timer, None
        if timer is not None:
            timer.cancel()

    def __call__(self, fraction: float, stage: str) -> None:
        """The ``progress=`` callback of ``planner.plan_visibility``."""
        try:
            f = float(fraction)
        except (TypeError, ValueError):
            f = 0.0
        self.report(self.lo + (self.hi - self.lo) * min(max(f, 0.0), 1.0), stage)


class JobRunner:
    """Runs jobs inside one worker process (also usable in-process, for tests).

    ``union_executor`` (a ``concurrent.futures.Executor``) takes the union cells of plans
    with at least ``settings.fan_out_regions`` regions (``planner.plan_visibility``); the
    Celery worker passes one that spreads them over the cluster (:mod:`service.distributed`).
    An exception of a type in ``timeouts`` fails the job as ``timeout`` (Celery's soft time
    limit)."""

    def __init__(self, settings: Settings, store: JobStore | None = None, *,
                 union_executor: Any = None,
                 timeouts: tuple[type[BaseException], ...] = ()) -> None:
        from service import planning
        from service.artifacts import ArtifactStore

        self.settings = settings
        self.store = store or SqlJobStore(settings.database_url, settings.database_schema,
                                          pool_size=1)
        self.artifacts = ArtifactStore(settings.data_dir, self.store,
                                       in_database=settings.artifact_store == "database")
        self.union_executor = union_executor
        self.timeouts = timeouts
        self.planning = planning
        self.parts = planning.PartCache(self._load_part, size=4)

    def _load_part(self, part_id: str) -> Any:
        from planner.errors import PartError

        rec = self.store.get_part(part_id)
        data = self.artifacts.read(part_id, "source")
        if rec is None or data is None:
            raise PartError(f"part {part_id} is missing from the store; upload it again",
                            kind="missing")
        return self.planning.load_part(data, rec.format, rec.units, self.settings.max_triangles,
                                       name=rec.filename or part_id)

    def run(self, job_id: str, attempt: int) -> str:
        """Run attempt ``attempt`` of job ``job_id``; returns the job's status afterwards."""
        from planner.errors import VisplanError

        job = self.store.get_job(job_id)
        if job is None or job.status != RUNNING or job.attempts != attempt:
            return job.status if job is not None else "missing"
        # the claim was the job's last write: the first progress write comes PROGRESS_GAP
        # after it (a short job writes none before its end)
        claimed = time.monotonic() - max(0.0, time.time() - (job.started_at or time.time()))
        progress = StoreProgress(self.store, job_id, attempt, min_gap=PROGRESS_GAP,
                                 since=claimed)
        t0 = time.perf_counter()
        try:
            try:
                progress.report(0.01, "loading part", force=True)
                stats = self._execute(job.id, job.request, progress, job.started_at)
            finally:
                progress.close()
        except VisplanError as e:
            kind = getattr(e, "kind", "invalid")
            self.store.finish(job_id, attempt, FAILED, error_kind=str(kind), error=str(e))
            return FAILED
        except self.timeouts:
            limit = self.settings.job_timeout
            self.store.finish(
                job_id, attempt, FAILED, error_kind="timeout",
                error=f"The job ran longer than the time limit of {limit:g} s and was "
                      f"stopped. Use a smaller workspace, a prune_depth, or ask the "
                      f"operator to raise VISPLAN_JOB_TIMEOUT.")
            return FAILED
        except Exception as e:
            traceback.print_exc(file=sys.stderr)
            msg = f"{type(e).__name__}: {e}".strip()
            self.store.finish(job_id, attempt, FAILED, error_kind="internal",
                              error=f"The planner failed unexpectedly: {msg}"[:4000])
            return FAILED
        stats["worker_seconds"] = time.perf_counter() - t0
        ok = self.store.finish(job_id, attempt, SUCCEEDED, stats=self.planning.to_jsonable(stats))
        if not ok:
            after = self.store.get_job(job_id)
            return after.status if after is not None else "missing"
        return SUCCEEDED

    def _execute(self, job_id: str, request: dict[str, Any], progress: StoreProgress,
                 started_at: float | None = None) -> dict[str, Any]:
        """Run the job's request, by its kind (``service.store.job_kind``): write its
        artifacts, return its stats. ``started_at``: the attempt's start (s since the epoch),
        from which the job's time limit counts."""
        kind = job_kind(request)
        if kind == COVERAGE:
            return self._execute_coverage(job_id, request, progress, started_at)
        if kind != PLAN:
            from planner.errors import VisplanError

            raise VisplanError(f"this worker does not know jobs of kind {kind!r}",
                               kind="unknown_job_kind")
        return self._execute_plan(job_id, request, progress, started_at)

    def _debug_delay(self, progress: StoreProgress) -> None:
        """Fault injection (``VISPLAN_DEBUG_JOB_DELAY``): a job slow enough to be killed or
        canceled mid-way."""
        delay = self.settings.debug_job_delay
        if delay > 0:
            end = time.monotonic() + delay
            while (left := end - time.monotonic()) > 0:
                progress.report(0.05 * (1 - left / delay), "debug delay")
                time.sleep(min(0.1, left))

    @staticmethod
    def _started(started_at: float | None) -> float:
        """The attempt's start on the monotonic clock (now when not given)."""
        return time.monotonic() - max(0.0, time.time() - (started_at or time.time()))

    def _execute_coverage(self, job_id: str, request: dict[str, Any], progress: StoreProgress,
                          started_at: float | None = None) -> dict[str, Any]:
        """A coverage job (issue 17): ``planning.compute_coverage``, then result.json and
        coverage.glb."""
        started = self._started(started_at)
        pl = self.planning
        part = self.parts.get(request["part_id"])
        occluders = tuple(self.parts.get(pid) for pid in request.get("occluder_part_ids") or ())
        self._debug_delay(progress)
        progress.report(0.05, "planning", force=True)
        # the set cover's time limit inside the job's (the regions come first)
        left = 0.5 * self.settings.job_timeout - (time.monotonic() - started)
        cov = pl.compute_coverage(part, request, occluders, progress=progress,
                                  time_limit=max(min(left, 60.0), 1.0))
        progress.report(0.96, "writing results", force=True)
        result = pl.coverage_result(job_id, request["part_id"], part, cov)
        self.artifacts.put(job_id, "result.json", pl.dumps(result), "application/json")
        self.artifacts.put(job_id, "coverage.glb", pl.coverage_glb(cov), "model/gltf-binary")
        raw = (cov.stats or {}).get("timings_s", {})
        return {"planner": {str(k): float(v) for k, v in raw.items()
                            if isinstance(v, (int, float)) and not isinstance(v, bool)}}

    def _execute_plan(self, job_id: str, request: dict[str, Any], progress: StoreProgress,
                      started_at: float | None = None) -> dict[str, Any]:
        """A plan job: the viewing region (and viewpoints), then result.json and regions.glb."""
        import planner

        # the attempt's start, not this call's: a fanned-out plan's merge step runs its
        # planner again, within the same time limit
        started = self._started(started_at)
        pl = self.planning
        part = self.parts.get(request["part_id"])
        progress.report(0.03, "building target", force=True)
        target = pl.build_target(part, request["target"])
        workspace = pl.build_workspace(request.get("workspace"), part)
        occluders = tuple(self.parts.get(pid) for pid in request.get("occluder_part_ids") or ())
        self._debug_delay(progress)
        progress.report(0.05, "planning", force=True)
        # the planner stops with a too_complex error at the job's time limit (a little
        # before the supervisor would kill the worker), so the job fails with the reason
        left = 0.95 * self.settings.job_timeout - (time.monotonic() - started)
        fan_out: dict[str, Any] = {}
        if self.union_executor is not None and self.settings.fan_out_regions > 0:
            fan_out = dict(union_executor=self.union_executor,
                           fan_out_regions=self.settings.fan_out_regions)
        plan = planner.plan_visibility(part, target, workspace=workspace, occluders=occluders,
                                       prune_depth=request.get("prune_depth"), progress=progress,
                                       budget=planner.Budget(seconds=max(left, 1e-3)),
                                       **fan_out)
        progress.report(0.96, "writing results", force=True)
        result = pl.plan_result(job_id, request["part_id"], part, plan)
        viewpoints = None
        if pl.wants_viewpoints(request):
            progress.report(0.96, "viewpoints", force=True)
            camera, viewpoints = pl.compute_viewpoints(plan, request, part)
            result.update(pl.viewpoints_result(camera, viewpoints))
        glb = pl.plan_glb(plan, viewpoints)
        self.artifacts.put(job_id, "result.json", pl.dumps(result), "application/json")
        self.artifacts.put(job_id, "regions.glb", bytes(glb), "model/gltf-binary")
        raw = (plan.stats or {}).get("timings_s", {})
        timings = {str(k): float(v) for k, v in raw.items()
                   if isinstance(v, (int, float)) and not isinstance(v, bool)}
        return {"planner": timings}


def worker_main(conn: Connection, settings: Settings) -> None:
    """Entry point of a spawned worker process (see the module docstring)."""
    _die_with_parent()
    # The supervisor decides when workers stop (it SIGKILLs them): a Ctrl-C or a SIGTERM sent to
    # the whole process group must not kill jobs behind its back. PR_SET_PDEATHSIG still
    # takes the worker down with its server.
    signal.signal(signal.SIGINT, signal.SIG_IGN)
    signal.signal(signal.SIGTERM, signal.SIG_IGN)
    # planning is batch work, the API is interactive: on a busy machine the scheduler serves
    # the API's requests first
    try:
        os.nice(WORKER_NICENESS)
    except OSError:  # pragma: no cover - not allowed here: run at the server's priority
        pass
    logging.basicConfig(level=logging.INFO, format="%(asctime)s worker %(process)d %(message)s")
    try:
        import planner  # noqa: F401  (pay the import once, before the first job)
    except Exception:  # jobs will fail with the import error as their reason
        traceback.print_exc(file=sys.stderr)
    runner = JobRunner(settings)
    conn.send(("ready", os.getpid()))
    while True:
        try:
            msg = conn.recv()
        except (EOFError, OSError):
            return
        if msg is None:
            return
        _, job_id, attempt = msg
        try:
            status = runner.run(job_id, attempt)
        except Exception:  # the store itself failed; the supervisor retries the job
            traceback.print_exc(file=sys.stderr)
            os._exit(3)
        try:
            conn.send(("done", job_id, status))
        except OSError:
            return
