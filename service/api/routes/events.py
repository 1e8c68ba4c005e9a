"""``GET /v1/plans/{plan_id}/events``: a plan's progress as server-sent events (issue 15; the
stream itself is :mod:`service.events`); :func:`job_events` serves a coverage's too."""

from typing import Annotated, Any, Optional

from fastapi import APIRouter, Header, Response
from fastapi.concurrency import run_in_threadpool
from fastapi.responses import StreamingResponse

from service.api.deps import JOB_NOUNS, Owner, StoreDep
from service.events import EVENT_STREAM, EXAMPLE_STREAM, FINAL_EVENT_ID, PlanEvent, plan_events
from service.problems import ApiProblem, problem_responses
from service.store import PLAN, JobStore

router = APIRouter(prefix="/v1", responses=problem_responses(401, 422, 500))


#: The 200 and 204 of an events endpoint (a plan's and a coverage's)
EVENT_RESPONSES: dict[int | str, dict[str, Any]] = {
    200: {"description": "A text/event-stream of `status` events whose `data` is a "
                         "PlanEvent (JSON, one line): at once, on every change of "
                         "state, progress or attempts, and last the final state "
                         "(event id `final`), after which the stream ends.",
          "content": {EVENT_STREAM: {
              "schema": {"type": "string",
                         "x-event-data": PlanEvent.model_json_schema()},
              "example": EXAMPLE_STREAM}}},
    204: {"description": "Last-Event-ID was `final` and the job is final: "
                         "nothing more will come (EventSource stops reconnecting)."}}
LastEventId = Annotated[Optional[str], Header(
    alias="Last-Event-ID", max_length=64, description="Sent by EventSource when it reconnects.")]


async def job_events(job_id: str, kind: str, owner: str, last_event_id: Optional[str],
                     store: JobStore) -> Response:
    """The event stream of the caller's job ``job_id`` of ``kind`` (404 for another kind's)."""
    job = await run_in_threadpool(store.get_job, job_id, owner)
    if job is None or job.kind != kind:
        noun, path = JOB_NOUNS[kind]
        raise ApiProblem(404, "not-found", f"No {noun} {job_id!r} (or it belongs to another "
                         f"API key). List your {noun}s with GET /v1/{path}.",
                         kind=f"unknown_{noun}")
    if last_event_id is not None and last_event_id.strip() == FINAL_EVENT_ID and job.final:
        return Response(status_code=204)
    return StreamingResponse(plan_events(store, job, owner), media_type=EVENT_STREAM,
                             headers={"Cache-Control": "no-cache",
                                      "X-Accel-Buffering": "no"})


@router.get(
    "/plans/{plan_id}/events", tags=["plans"], summary="Progress of a plan as events",
    response_class=StreamingResponse,
    responses={**EVENT_RESPONSES, **problem_responses(404)})
async def get_plan_events(plan_id: str, owner: Owner, last_event_id: LastEventId = None,
                          *, store: StoreDep) -> Response:
    """Watch a plan without polling: server-sent events of its state, progress
    (fraction and stage), attempts and error, ending after a final state. In a browser:
    `new EventSource(url)` (with API keys on, pass the key with a fetch-based client,
    since EventSource sends no headers)."""
    return await job_events(plan_id, PLAN, owner, last_event_id, store)
