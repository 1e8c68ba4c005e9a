"""What the job collections (``/v1/plans``, ``/v1/coverages``) share: submission with
idempotency and quotas, listing, cancel and delete. The routes differ only in the request
they validate and the view they answer with; the job itself is one row of the job store,
run by whichever executor serves the store (``service.worker.JobRunner`` dispatches on the
stored request's kind)."""

import asyncio
import hashlib
import json
import time
from typing import Callable, Optional, Sequence

from fastapi.concurrency import run_in_threadpool

from service.api.common import decode_cursor, encode_cursor, over_quota
from service.api.deps import JOB_NOUNS, not_found
from service.artifacts import ArtifactStore
from service.config import Settings
from service.executor import Executor
from service.problems import ApiProblem
from service.store import (
    CANCELED,
    FAILED,
    PLAN,
    RUNNING,
    SUCCEEDED,
    IdempotencyConflict,
    JobRecord,
    JobStore,
    NewJob,
    new_job_id,
)

#: the waits (s) of submit_job_async between its attempts at an insert on the event loop
_INSERT_RETRY_DELAYS = (0.0, 0.0005, 0.001, 0.002) + (0.004,) * 25
#: how long (s) the first attempt polls SQLite's writer lock on the event loop before the
#: request yields. A yield costs the request a whole turn of the loop: with 50 requests in
#: flight, ~50 ms. A worker's or the supervisor's write holds the lock well under 1 ms.
_INSERT_SPIN = 0.002
#: after a spin that did not get the lock, how long (s) the next requests yield at once
#: instead of spinning, so that a lock held long (a writer descheduled while holding it)
#: costs the loop one spin, not one per request in flight
_SPIN_BACKOFF = 0.01


class _Spin:
    """When the last spin for the writer lock failed (``time.monotonic()``), shared by the
    event loop's submits."""

    failed_at = float("-inf")

    @classmethod
    def budget(cls) -> float:
        """Seconds the next first attempt may poll the lock."""
        return 0.0 if time.monotonic() - cls.failed_at < _SPIN_BACKOFF else _INSERT_SPIN


def idempotency_conflict(key: str) -> ApiProblem:
    """The 422 of an Idempotency-Key reused with another body."""
    return ApiProblem(422, "idempotency-key-reused", f"Idempotency-Key {key!r} was already "
                      f"used with a different request body. Use a new key for a new "
                      f"request, or resend the original body.", kind="idempotency_conflict")


def prepare_submission(request: dict[str, object], part_id: str, kind: str, owner: str,
                       idempotency_key: Optional[str], validate: Callable[[], None], *,
                       settings: Settings, store: JobStore) -> JobRecord | NewJob:
    """The reads and checks of :func:`submit_job`, before its one write: the job the same
    Idempotency-Key and body already made, or the :class:`NewJob` to store
    (:func:`create_submitted`). Raises the 422 of a key reused with another body, the 429
    of the live-jobs quota, and ``validate()``'s 422."""
    digest = hashlib.sha256(json.dumps(request, sort_keys=True).encode()).hexdigest()
    key = idempotency_key.strip() if idempotency_key and idempotency_key.strip() else None
    if key is not None:
        job = store.find_by_idempotency_key(owner, key)
        if job is not None:
            if job.request_hash != digest:
                raise idempotency_conflict(key)
            return job
    if settings.quota_live_jobs:
        live = store.usage(owner)["live_jobs"]
        if live >= settings.quota_live_jobs:
            raise over_quota(settings, "live_jobs", live + 1, settings.quota_live_jobs,
                             "wait until some of your queued or running plans and "
                             "coverages finish or cancel them" if kind != PLAN else
                             "wait until some of your queued or running plans finish "
                             "or cancel them", retry_after=5)
    validate()
    return NewJob(owner=owner, part_id=part_id, request=request, request_hash=digest,
                  idempotency_key=key, id=new_job_id(kind))


def create_submitted(new: NewJob, store: JobStore, executor: Executor) -> JobRecord:
    """Store the job :func:`prepare_submission` made (or, when a concurrent request with the
    same Idempotency-Key and body stored it first, return that one) and wake the executor."""
    try:
        job, created = store.create_job(new)
    except IdempotencyConflict:
        raise idempotency_conflict(new.idempotency_key or "") from None
    if created:
        executor.notify()
    return job


def submit_job(request: dict[str, object], part_id: str, kind: str, owner: str,
               idempotency_key: Optional[str], validate: Callable[[], None], *,
               settings: Settings, store: JobStore, executor: Executor) -> JobRecord:
    """Queue a job of ``kind`` for ``request`` (the stored request: for kinds other than a
    plan it carries ``"kind"``), or return the job the same Idempotency-Key and body made.
    ``validate()`` raises the request's 422 before anything is stored; the caller's live-jobs
    quota is checked first (429)."""
    prepared = prepare_submission(request, part_id, kind, owner, idempotency_key, validate,
                                  settings=settings, store=store)
    if isinstance(prepared, JobRecord):
        return prepared
    return create_submitted(prepared, store, executor)


async def submit_job_async(request: dict[str, object], part_id: str, kind: str, owner: str,
                           idempotency_key: Optional[str], validate: Callable[[], None], *,
                           inline: bool, settings: Settings, store: JobStore,
                           executor: Executor) -> JobRecord:
    """:func:`submit_job` for an ``async`` route. With ``inline`` (``validate`` is cheap,
    no I/O but reads) and a SQLite store, the reads and checks run here, on the event loop,
    and only the write goes to the threadpool: reads of a local SQLite file take tens of
    microseconds, and a whole submission per thread made the threads contend for the GIL
    (measured: 337 submits/s at 50 connections, the event loop mostly waiting). Otherwise
    everything runs in the threadpool, as a sync route would."""
    if not (inline and getattr(store, "is_sqlite", False)):
        return await run_in_threadpool(submit_job, request, part_id, kind, owner,
                                       idempotency_key, validate, settings=settings,
                                       store=store, executor=executor)
    prepared = prepare_submission(request, part_id, kind, owner, idempotency_key, validate,
                                  settings=settings, store=store)
    if isinstance(prepared, JobRecord):
        return prepared
    # the insert here, on the event loop, as soon as no other writer holds the database
    # (a worker's write takes a fraction of a millisecond: the first attempt polls for it,
    # up to _INSERT_SPIN); only after ~0.1 s of writers in the way does it go to the
    # threadpool, whose connection sleeps in SQLite's busy handler
    for delay in _INSERT_RETRY_DELAYS:
        spin = 0.0
        if delay:
            await asyncio.sleep(delay)
        else:
            spin = _Spin.budget()
        try:
            done = store.try_create_job(prepared, wait=spin)
        except IdempotencyConflict:
            raise idempotency_conflict(prepared.idempotency_key or "") from None
        if done is None and spin:
            _Spin.failed_at = time.monotonic()
        if done is not None:
            job, created = done
            if created:
                executor.notify()
            return job
    return await run_in_threadpool(create_submitted, prepared, store, executor)


def list_job_page(owner: str, kind: str, states: Sequence[str], limit: int,
                  cursor: Optional[str], store: JobStore) -> tuple[list[JobRecord], Optional[str]]:
    """One page of the caller's jobs of ``kind``, newest first, and the next page's cursor."""
    before = decode_cursor(cursor, "s") if cursor else None
    jobs = store.list_jobs(owner, list(states), before, limit + 1, kind=kind)
    nxt = encode_cursor({"s": jobs[limit - 1].seq}) if len(jobs) > limit else None
    return jobs[:limit], nxt


def cancel_job(before: JobRecord, owner: str, store: JobStore, executor: Executor) -> JobRecord:
    """Cancel a queued or running job (its worker process is stopped); a canceled one is a
    no-op, a finished one 409."""
    noun = JOB_NOUNS[before.kind][0].capitalize()
    job_id = before.id
    if before.status in (SUCCEEDED, FAILED):
        raise ApiProblem(409, "already-final", f"{noun} {job_id} already {before.status}; "
                         f"there is nothing to cancel.", kind="already_final")
    after = store.cancel(job_id, owner)
    assert after is not None
    if before.status == RUNNING or after.status == CANCELED:
        executor.cancel(job_id)
    if after.status in (SUCCEEDED, FAILED):  # finished in the meantime
        raise ApiProblem(409, "already-final", f"{noun} {job_id} {after.status} before it "
                         f"could be canceled.", kind="already_final")
    return after


def delete_job(job_id: str, kind: str, owner: str, store: JobStore,
               artifacts: ArtifactStore) -> None:
    """Delete a finished job of ``kind`` and its files; 404 for another kind's id or an
    unknown one, 409 while it is queued or running."""
    noun, path = JOB_NOUNS[kind]
    job = store.get_job(job_id, owner)
    if job is None or job.kind != kind:
        raise not_found(noun, job_id, f"List your {noun}s with GET /v1/{path}.")
    outcome, status = store.delete_job(job_id, owner)
    if outcome == "missing":
        raise not_found(noun, job_id, f"List your {noun}s with GET /v1/{path}.")
    if outcome == "in_use":
        raise ApiProblem(409, f"{noun}-active", f"{noun.capitalize()} {job_id} is {status}; "
                         f"cancel it (POST /v1/{path}/{job_id}/cancel) before deleting it.",
                         kind=f"{noun}_active")
    artifacts.remove_subject(job_id)
