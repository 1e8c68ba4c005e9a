"""A plan's progress as server-sent events (issue 15), served by ``GET
/v1/plans/{plan_id}/events`` (:mod:`service.api.routes.events`).

The stream sends one ``status`` event (state, progress fraction and stage, attempts, error)
at once and another whenever any of these changes, read from the job store (the only truth
for job state, whichever process runs the job); it ends after the event of a final state
(``succeeded``, ``failed``, ``canceled``), whose ``id`` is ``final``. A browser's
``EventSource`` reconnects by itself when a stream ends; reconnecting with
``Last-Event-ID: final`` to a final plan answers 204, which tells it to stop. A comment line
every :data:`HEARTBEAT_SECONDS` keeps proxies from closing a quiet stream, and the stream
ends early when the server shuts down (:func:`request_shutdown`), so a stop never waits for
open streams.
"""

import asyncio
import threading
import time
from typing import Any, AsyncIterator, Optional

from fastapi.concurrency import run_in_threadpool
from pydantic import BaseModel, ConfigDict, Field

from service.models import PlanError, PlanState, Progress
from service.store import FINAL_STATUSES, JobRecord, JobStore

EVENT_STREAM = "text/event-stream"
#: How often the store is read for changes while a stream is open.
POLL_SECONDS = 0.2
#: A comment line after this long without an event.
HEARTBEAT_SECONDS = 15.0
#: The reconnection delay the stream asks clients for.
RETRY_MS = 2000
#: The ``id`` of the event of a final state.
FINAL_EVENT_ID = "final"

_shutdown = threading.Event()


def request_shutdown() -> None:
    """End every open event stream of this process (the server is stopping)."""
    _shutdown.set()


class PlanEvent(BaseModel):
    """The ``data`` of a ``status`` event: where a plan job is."""

    model_config = ConfigDict(json_schema_extra={"examples": [{
        "id": "pln_0123456789abcdef0123", "status": "running",
        "progress": {"fraction": 0.42, "stage": "occluding faces"}, "attempts": 1,
        "error": None, "final": False}]})

    id: str = Field(..., description="The plan id.")
    status: PlanState
    progress: Progress
    attempts: int = Field(..., ge=0, description="Worker attempts so far.")
    error: Optional[PlanError] = Field(None, description="Why it failed (failed plans).")
    final: bool = Field(..., description="True for the last event of the stream.")


def plan_event(job: JobRecord) -> PlanEvent:
    """The event data of a job as the store holds it."""
    error = PlanError(kind=job.error_kind or "error", message=job.error) if job.error else None
    return PlanEvent(id=job.id, status=PlanState(job.status),
                     progress=Progress(fraction=min(max(job.fraction, 0.0), 1.0),
                                       stage=job.stage),
                     attempts=job.attempts, error=error, final=job.status in FINAL_STATUSES)


def format_event(data: str, *, event: str = "status", event_id: str | None = None,
                 retry_ms: int | None = None) -> str:
    """One server-sent event (``data`` must be a single line, e.g. compact JSON)."""
    if "\n" in data or "\r" in data:
        raise ValueError("event data must be one line")
    lines = []
    if retry_ms is not None:
        lines.append(f"retry: {int(retry_ms)}")
    if event_id is not None:
        lines.append(f"id: {event_id}")
    lines += [f"event: {event}", f"data: {data}"]
    return "\n".join(lines) + "\n\n"


async def plan_events(store: JobStore, job: JobRecord, owner: str, *,
                      poll_seconds: float = POLL_SECONDS,
                      heartbeat_seconds: float = HEARTBEAT_SECONDS) -> AsyncIterator[str]:
    """The stream of ``job``'s events, starting from its current state."""
    sent: tuple[Any, ...] | None = None
    count = 0
    quiet_since = time.monotonic()
    current: JobRecord | None = job
    while current is not None:
        ev = plan_event(current)
        key = (ev.status, ev.progress.fraction, ev.progress.stage, ev.attempts, ev.error)
        if key != sent:
            count += 1
            yield format_event(ev.model_dump_json(),
                               event_id=FINAL_EVENT_ID if ev.final else str(count),
                               retry_ms=RETRY_MS if count == 1 else None)
            if ev.final:
                return
            sent = key
            quiet_since = time.monotonic()
        elif time.monotonic() - quiet_since >= heartbeat_seconds:
            yield ": keep-alive\n\n"
            quiet_since = time.monotonic()
        if _shutdown.is_set():
            return
        await asyncio.sleep(poll_seconds)
        current = await run_in_threadpool(store.get_job, job.id, owner)


#: An example stream (the OpenAPI document shows it).
EXAMPLE_STREAM = (
    'retry: 2000\nid: 1\nevent: status\ndata: {"id":"pln_0123456789abcdef0123","status":'
    '"queued","progress":{"fraction":0.0,"stage":"queued"},"attempts":0,"error":null,'
    '"final":false}\n\n'
    'id: 2\nevent: status\ndata: {"id":"pln_0123456789abcdef0123","status":"running",'
    '"progress":{"fraction":0.42,"stage":"occluding faces"},"attempts":1,"error":null,'
    '"final":false}\n\n'
    'id: final\nevent: status\ndata: {"id":"pln_0123456789abcdef0123","status":"succeeded",'
    '"progress":{"fraction":1.0,"stage":"done"},"attempts":1,"error":null,"final":true}\n\n')
