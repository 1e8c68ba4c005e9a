"""The API's dependencies, as ``Annotated`` types the routes declare.

Everything shared lives on ``app.state.visplan`` (an :class:`AppState`, built by
:func:`service.api.app.create_app`); the functions here read it from the request, so a test can
replace any of them with ``app.dependency_overrides[get_store] = ...`` and every route (and
every dependency built on it, such as :data:`OwnedPart`) sees the replacement.
"""

import hmac
import logging
from dataclasses import dataclass
from typing import Annotated, Any, Callable, Optional

from fastapi import Depends, Request
from fastapi.concurrency import run_in_threadpool
from fastapi.security import HTTPAuthorizationCredentials, HTTPBearer

from service import parsing
from service.archives import ExpansionLimits
from service.artifacts import ArtifactStore
from service.config import Settings
from service.executor import Executor
from service.isolation import ChildFailure, Isolator
from service.metrics import Metrics
from service.problems import ApiProblem
from service.store import (COVERAGE, FINAL_STATUSES, PLAN, SUCCEEDED, JobRecord, JobStore,
                           PartRecord)

log = logging.getLogger("visplan.api")

#: Per job kind: the noun of its messages and its collection's path under /v1.
JOB_NOUNS: dict[str, tuple[str, str]] = {PLAN: ("plan", "plans"),
                                         COVERAGE: ("coverage", "coverages")}

# No ``from __future__ import annotations``: FastAPI reads the Annotated[..., Depends(...)]
# parameters of these functions as objects.


@dataclass
class AppState:
    """Everything the endpoints share (``app.state.visplan``)."""

    settings: Settings
    store: JobStore
    artifacts: ArtifactStore
    executor: Executor
    metrics: Metrics
    isolator: Isolator


def get_state(request: Request) -> AppState:
    """The app's shared state."""
    state: AppState = request.app.state.visplan
    return state


# These are async because they do no I/O: a sync dependency would cost every request a
# threadpool round trip.
async def get_settings(request: Request) -> Settings:
    """The server's settings."""
    return get_state(request).settings


async def get_store(request: Request) -> JobStore:
    """The job store."""
    return get_state(request).store


async def get_artifacts(request: Request) -> ArtifactStore:
    """The artifact files of the data folder."""
    return get_state(request).artifacts


async def get_executor(request: Request) -> Executor:
    """The job executor."""
    return get_state(request).executor


async def get_isolator(request: Request) -> Isolator:
    """The parsing child processes."""
    return get_state(request).isolator


async def get_metrics(request: Request) -> Metrics:
    """The Prometheus metrics."""
    return get_state(request).metrics


SettingsDep = Annotated[Settings, Depends(get_settings)]
StoreDep = Annotated[JobStore, Depends(get_store)]
ArtifactsDep = Annotated[ArtifactStore, Depends(get_artifacts)]
ExecutorDep = Annotated[Executor, Depends(get_executor)]
IsolatorDep = Annotated[Isolator, Depends(get_isolator)]
MetricsDep = Annotated[Metrics, Depends(get_metrics)]

bearer = HTTPBearer(auto_error=False, description="API key, when the server has "
                    "VISPLAN_API_KEYS set.")
metrics_bearer = HTTPBearer(auto_error=False, scheme_name="MetricsKey",
                            description="The operator's metrics key, when the server has "
                            "VISPLAN_METRICS_KEY set.")


async def get_owner(settings: SettingsDep,
                    creds: Annotated[Optional[HTTPAuthorizationCredentials], Depends(bearer)]) -> str:
    """The owner id of the caller's API key ("" when authentication is off)."""
    owners = settings.owners
    if not owners:
        return ""
    challenge = {"WWW-Authenticate": 'Bearer realm="visplan"'}
    if creds is None:
        raise ApiProblem(401, "unauthorized", "This server requires an API key: send the "
                         "header 'Authorization: Bearer <key>'.", headers=challenge,
                         kind="missing_api_key")
    given = creds.credentials.encode()
    for key, owner in owners.items():
        if hmac.compare_digest(key.encode(), given):
            return owner
    raise ApiProblem(401, "unauthorized", "The API key is not valid on this server; check "
                     "the key or ask the operator for one.", headers=challenge,
                     kind="invalid_api_key")


Owner = Annotated[str, Depends(get_owner)]


def not_found(kind: str, ident: str, hint: str) -> ApiProblem:
    """The 404 of an id the caller does not own (or that does not exist)."""
    return ApiProblem(404, "not-found", f"No {kind} {ident!r} (or it belongs to another API "
                      f"key). {hint}", kind=f"unknown_{kind}")


def owned_part(part_id: str, owner: Owner, store: StoreDep) -> PartRecord:
    """The caller's part ``part_id`` (404 otherwise)."""
    rec = store.get_part(part_id, owner)
    if rec is None:
        raise not_found("part", part_id, "Upload it with POST /v1/parts.")
    return rec


def owned_job(job_id: str, owner: str, store: JobStore, kind: str = PLAN) -> JobRecord:
    """The caller's job ``job_id`` of ``kind`` (404 otherwise: a coverage's id is no plan's)."""
    job = store.get_job(job_id, owner)
    if job is None or job.kind != kind:
        noun, path = JOB_NOUNS[kind]
        raise not_found(noun, job_id, f"List your {noun}s with GET /v1/{path}.")
    return job


def owned_plan(plan_id: str, owner: Owner, store: StoreDep) -> JobRecord:
    """The caller's plan job ``plan_id`` (404 otherwise)."""
    return owned_job(plan_id, owner, store, PLAN)


def owned_coverage(coverage_id: str, owner: Owner, store: StoreDep) -> JobRecord:
    """The caller's coverage job ``coverage_id`` (404 otherwise)."""
    return owned_job(coverage_id, owner, store, COVERAGE)


async def _owned_plan(plan_id: str, owner: Owner, store: StoreDep) -> JobRecord:
    # A status poll is the API's most frequent call. A read from a local SQLite file takes a
    # fraction of a millisecond of CPU under the GIL, which a thread would not overlap with
    # anything: it runs here, without the threadpool round trip (measured: the round trip
    # cost more than the read). A database across the network is read in the threadpool.
    if getattr(store, "is_sqlite", False):
        return owned_plan(plan_id, owner, store)
    return await run_in_threadpool(owned_plan, plan_id, owner, store)


async def _owned_coverage(coverage_id: str, owner: Owner, store: StoreDep) -> JobRecord:
    # as _owned_plan: a coverage's status poll is as frequent
    if getattr(store, "is_sqlite", False):
        return owned_coverage(coverage_id, owner, store)
    return await run_in_threadpool(owned_coverage, coverage_id, owner, store)


OwnedPart = Annotated[PartRecord, Depends(owned_part)]
OwnedPlan = Annotated[JobRecord, Depends(_owned_plan)]
OwnedCoverage = Annotated[JobRecord, Depends(_owned_coverage)]


def finished_job(job: JobRecord) -> JobRecord:
    """``job``, which must have succeeded (409 while it runs or if it failed)."""
    noun, path = JOB_NOUNS[job.kind]
    if job.status == SUCCEEDED:
        return job
    if job.status in FINAL_STATUSES:
        why = f": {job.error}" if job.error else ""
        raise ApiProblem(409, "no-result", f"{noun.capitalize()} {job.id} {job.status}{why}; "
                         f"it has no result.", kind=f"{noun}_{job.status}")
    raise ApiProblem(409, "not-ready", f"{noun.capitalize()} {job.id} is {job.status} "
                     f"({job.fraction:.0%}, {job.stage}); poll GET /v1/{path}/{job.id} "
                     f"until it succeeded.", kind="not_ready", headers={"Retry-After": "1"})


def finished_plan(job: OwnedPlan) -> JobRecord:
    """The caller's plan, which must have succeeded (409 while it runs or if it failed)."""
    return finished_job(job)


def finished_coverage(job: OwnedCoverage) -> JobRecord:
    """The caller's coverage, which must have succeeded (409 while it runs or if it failed)."""
    return finished_job(job)


async def _finished_plan(job: OwnedPlan) -> JobRecord:
    return finished_plan(job)  # no I/O: async, so no threadpool round trip


async def _finished_coverage(job: OwnedCoverage) -> JobRecord:
    return finished_coverage(job)  # no I/O: async, so no threadpool round trip


FinishedPlan = Annotated[JobRecord, Depends(_finished_plan)]
FinishedCoverage = Annotated[JobRecord, Depends(_finished_coverage)]


class PartFiles:
    """Reading stored part files on behalf of a request: every mesh read happens in a
    parsing child process (:mod:`service.isolation`), whose failures become problems."""

    def __init__(self, settings: Settings, store: JobStore, artifacts: ArtifactStore,
                 isolator: Isolator) -> None:
        self.settings = settings
        self.store = store
        self.artifacts = artifacts
        self.isolator = isolator
        self.limits = ExpansionLimits(total_bytes=settings.max_expanded_bytes,
                                      member_bytes=settings.max_expanded_bytes,
                                      ratio=settings.max_compression_ratio)

    def source_of(self, path: str, fmt: str, units: str | None, name: str) -> parsing.Source:
        """The parsing job of the mesh file at ``path``."""
        return parsing.Source(path=path, format=fmt, units=units,
                              max_triangles=self.settings.max_triangles, name=name,
                              limits=self.limits)

    def stored_source(self, part_id: str) -> parsing.Source:
        """The parsing job of a stored part's file (404 if it has none)."""
        rec = self.store.get_part(part_id)
        found = self.artifacts.get(part_id, "source")
        if rec is None or found is None:
            raise ApiProblem(404, "not-found", f"Part {part_id!r} has no stored file; upload "
                             f"it again.", kind="unknown_part")
        return self.source_of(str(found[1]), rec.format, rec.units, rec.filename or part_id)

    def in_child(self, func: Callable[..., Any], *args: Any, fmt: str = "") -> Any:
        """``func(*args)`` in a parsing child process; its failures become problems."""
        return in_child(self.isolator, func, *args, fmt=fmt)

    def produce(self, subject: str, name: str, media_type: str, func: Callable[..., Any],
                *args: Any) -> None:
        """Have ``func(*args, out_path)`` write artifact (subject, name) in a child process."""
        tmp = self.artifacts.temporary_path(subject, name)
        try:
            info = self.in_child(func, *args, str(tmp))
            self.artifacts.adopt(subject, name, tmp, media_type, info["size"], info["sha256"])
        finally:
            self.artifacts.discard(tmp)


def in_child(isolator: Isolator, func: Callable[..., Any], *args: Any, fmt: str = "") -> Any:
    """``func(*args)`` in one of ``isolator``'s child processes; its failures become problems."""
    try:
        return isolator.run(func, *args)
    except ChildFailure as e:
        if e.reason == "crashed":
            log.error("parsing child failed: %s", e.message)
            raise ApiProblem(500, "internal", f"The server failed to process the part "
                             f"({e.message}); this is not your request's fault. Retry "
                             f"later; if it persists tell the operator (see the server "
                             f"log).", kind="parser_crashed") from None
        if e.reason in ("memory", "died", "timeout") or e.kind == "too_large":
            limit = {"memory": "VISPLAN_PARSE_MEMORY_MB", "died": "VISPLAN_PARSE_MEMORY_MB",
                     "timeout": "VISPLAN_PARSE_TIMEOUT"}.get(e.reason)
            hint = (f" Send a smaller mesh (decimate it) or ask the operator to raise "
                    f"{limit}." if limit else "")
            raise ApiProblem(413, "too-large", f"The part is too large to process: "
                             f"{e.message}.{hint}", kind="too_large",
                             reason=e.reason if limit else None) from None
        if e.kind is not None:
            raise ApiProblem(422, "unreadable-part", e.message, kind=e.kind) from None
        what = f" as {fmt.upper()}" if fmt else ""
        raise ApiProblem(422, "unreadable-part",
                         f"The file could not be read{what} ({e.message}). Check the file "
                         f"and its format.", kind="unreadable") from None


async def get_part_files(settings: SettingsDep, store: StoreDep, artifacts: ArtifactsDep,
                   isolator: IsolatorDep) -> PartFiles:
    """The part-file reader of this request (built from the other dependencies)."""
    return PartFiles(settings, store, artifacts, isolator)


PartFilesDep = Annotated[PartFiles, Depends(get_part_files)]
