"""``/v1/plans``: submit, list, status, cancel, delete, result, regions as glTF."""

import hashlib
import json
from typing import Annotated, Any, Optional

from fastapi import APIRouter, Body, Header, Query, Response
from fastapi.responses import FileResponse, JSONResponse

from service import parsing
from service.api.common import (GLB_MEDIA_TYPE, GLB_RESPONSE, INLINE_POLYGON_VERTICES,
                                decode_cursor, encode_cursor, over_quota, plan_status)
from service.api.deps import (ArtifactsDep, ExecutorDep, FinishedPlan, IsolatorDep, OwnedPlan,
                              Owner, SettingsDep, StoreDep, in_child, not_found)
from service.isolation import Isolator
from service.models import PlanPage, PlanRequest, PlanResult, PlanState, PlanStatus
from service.problems import ApiProblem, problem_responses
from service.store import CANCELED, RUNNING, SUCCEEDED, IdempotencyConflict, JobStore, NewJob

router = APIRouter(prefix="/v1", responses=problem_responses(401, 422, 500))

PLAN_EXAMPLES: dict[str, Any] = {
    "face": {"summary": "Target a planar face by id", "value": {
        "part_id": "prt_5b0c2f7e1e8a4c1d9f3a2b10", "target": {"face_id": 3}}},
    "polygon": {"summary": "Target a polygon with a hole, in a given workspace", "value": {
        "part_id": "prt_5b0c2f7e1e8a4c1d9f3a2b10",
        "target": {"polygon": [[0, 0, 10], [20, 0, 10], [20, 20, 10], [0, 20, 10]],
                   "holes": [[[5, 5, 10], [5, 15, 10], [15, 15, 10], [15, 5, 10]]]},
        "workspace": {"min": [-100, -100, 10], "max": [120, 120, 200]},
        "prune_depth": None, "occluder_part_ids": []}},
}


def validate_plan(body: PlanRequest, owner: str, store: JobStore, isolator: Isolator) -> None:
    """422 unless the request's parts are the caller's and its target and workspace can be
    valid (checked the way the worker will build them)."""
    doc = body.model_dump(mode="json")
    owned = store.get_part(body.part_id, owner)
    if owned is None:
        raise ApiProblem(422, "unknown-part", f"part_id {body.part_id!r} names no part of "
                         f"yours; upload the mesh with POST /v1/parts and use the id it "
                         f"returns.", kind="unknown_part")
    for pid in body.occluder_part_ids:
        if store.get_part(pid, owner) is None:
            raise ApiProblem(422, "unknown-part", f"occluder_part_ids contains {pid!r}, "
                             f"which names no part of yours; upload it first.",
                             kind="unknown_part")
    target = doc["target"]
    if "face_id" in target:
        if target["face_id"] >= owned.face_count:
            raise ApiProblem(422, "invalid-target", f"Invalid target: face "
                             f"{target['face_id']} does not exist: the part has faces "
                             f"0..{owned.face_count - 1} (GET /v1/parts/{body.part_id}/"
                             f"faces).", kind="unknown_face")
    # a polygon of a few hundred vertices builds in well under a millisecond; larger ones
    # (a 3.3 MB polygon with holes took 10 s) go to a child process like mesh parsing
    size = sum(len(ring) for ring in [target.get("polygon") or []] + list(
        target.get("holes") or []))
    if size <= INLINE_POLYGON_VERTICES:
        bad = parsing.validate_request(doc)
    else:
        bad = in_child(isolator, parsing.validate_request, doc)
    if bad is not None:
        raise ApiProblem(422, f"invalid-{bad['what']}",
                         f"Invalid {bad['what']}: {bad['message']}", kind=bad["kind"])


def idempotency_conflict(key: str) -> ApiProblem:
    """The 422 of an Idempotency-Key reused with another body."""
    return ApiProblem(422, "idempotency-key-reused", f"Idempotency-Key {key!r} was already "
                      f"used with a different request body. Use a new key for a new "
                      f"request, or resend the original body.", kind="idempotency_conflict")


@router.post("/plans", status_code=202, response_model=PlanStatus, tags=["plans"],
             summary="Submit a plan job",
             responses={202: {"description": "Queued (or the job this Idempotency-Key made). "
                                             "Poll the Location.",
                              "headers": {"Location": {"schema": {"type": "string"}},
                                          "Retry-After": {"schema": {"type": "integer"}}}},
                        **problem_responses(400, 413, 429)})
def submit_plan(
    body: Annotated[PlanRequest, Body(openapi_examples=PLAN_EXAMPLES)], owner: Owner,
    idempotency_key: Annotated[Optional[str], Header(
        alias="Idempotency-Key", max_length=255,
        description="Retry-safe submission: the same key and body give the same job.")] = None,
    *, settings: SettingsDep, store: StoreDep, executor: ExecutorDep, isolator: IsolatorDep,
) -> JSONResponse:
    """Queue the computation of the viewing region. The target and workspace are checked
    now (422 if they cannot be valid); the job then runs in a worker process."""
    doc = body.model_dump(mode="json")
    digest = hashlib.sha256(json.dumps(doc, sort_keys=True).encode()).hexdigest()
    key = idempotency_key.strip() if idempotency_key and idempotency_key.strip() else None
    job = None
    if key is not None:
        job = store.find_by_idempotency_key(owner, key)
        if job is not None and job.request_hash != digest:
            raise idempotency_conflict(key)
    if job is None:
        if settings.quota_live_jobs:
            live = store.usage(owner)["live_jobs"]
            if live >= settings.quota_live_jobs:
                raise over_quota(settings, "live_jobs", live + 1, settings.quota_live_jobs,
                                 "wait until some of your queued or running plans finish "
                                 "or cancel them", retry_after=5)
        validate_plan(body, owner, store, isolator)
        try:
            job, created = store.create_job(NewJob(owner=owner, part_id=body.part_id,
                                                   request=doc, request_hash=digest,
                                                   idempotency_key=key))
        except IdempotencyConflict:
            raise idempotency_conflict(key or "") from None
        if created:
            executor.notify()
    content = plan_status(job).model_dump(mode="json")
    return JSONResponse(content, status_code=202,
                        headers={"Location": f"/v1/plans/{job.id}", "Retry-After": "1"})


@router.get("/plans", response_model=PlanPage, tags=["plans"], summary="List plans")
def list_plans(owner: Owner,
               status: Annotated[Optional[list[PlanState]], Query(
                   description="Only these states (repeat the parameter for several).")] = None,
               limit: Annotated[int, Query(ge=1, le=200)] = 50,
               cursor: Annotated[Optional[str], Query(max_length=200)] = None,
               *, store: StoreDep) -> PlanPage:
    """Your plans, newest first, one page at a time."""
    before = decode_cursor(cursor, "s") if cursor else None
    states = [s.value for s in status] if status else []
    jobs = store.list_jobs(owner, states, before, limit + 1)
    nxt = encode_cursor({"s": jobs[limit - 1].seq}) if len(jobs) > limit else None
    return PlanPage(items=[plan_status(j) for j in jobs[:limit]], next_cursor=nxt)


@router.get("/plans/{plan_id}", response_model=PlanStatus, tags=["plans"],
            summary="Status of a plan", responses=problem_responses(404))
async def get_plan(job: OwnedPlan) -> Response:
    """State, progress (fraction and stage), timings, error and links."""
    # async and serialised here: the most frequent call, so no threadpool round trip and no
    # second validation of the model against response_model (which still documents it)
    headers = {} if job.final else {"Retry-After": "1"}
    return Response(plan_status(job).model_dump_json(), media_type="application/json",
                    headers=headers)


@router.post("/plans/{plan_id}/cancel", status_code=202, response_model=PlanStatus,
             tags=["plans"], summary="Cancel a plan", responses=problem_responses(404, 409))
def cancel_plan(before: OwnedPlan, owner: Owner, store: StoreDep,
                executor: ExecutorDep) -> PlanStatus:
    """Cancel a queued or running plan (a running job's worker process is stopped).
    Canceling a canceled plan is a no-op; a finished one answers 409."""
    plan_id = before.id
    if before.status in (SUCCEEDED, "failed"):
        raise ApiProblem(409, "already-final", f"Plan {plan_id} already {before.status}; "
                         f"there is nothing to cancel.", kind="already_final")
    after = store.cancel(plan_id, owner)
    assert after is not None
    if before.status == RUNNING or after.status == CANCELED:
        executor.cancel(plan_id)
    if after.status in (SUCCEEDED, "failed"):  # finished in the meantime
        raise ApiProblem(409, "already-final", f"Plan {plan_id} {after.status} before it "
                         f"could be canceled.", kind="already_final")
    return plan_status(after)


@router.delete("/plans/{plan_id}", status_code=204, response_class=Response, tags=["plans"],
               summary="Delete a plan", responses=problem_responses(404, 409))
def delete_plan(plan_id: str, owner: Owner, store: StoreDep, artifacts: ArtifactsDep) -> Response:
    """Delete a finished (succeeded, failed or canceled) plan and its files (result, GLB,
    images). 409 while it is queued or running: cancel it first."""
    outcome, status = store.delete_job(plan_id, owner)
    if outcome == "missing":
        raise not_found("plan", plan_id, "List your plans with GET /v1/plans.")
    if outcome == "in_use":
        raise ApiProblem(409, "plan-active", f"Plan {plan_id} is {status}; cancel it "
                         f"(POST /v1/plans/{plan_id}/cancel) before deleting it.",
                         kind="plan_active")
    artifacts.remove_subject(plan_id)
    return Response(status_code=204)


@router.get("/plans/{plan_id}/result", response_model=PlanResult, tags=["plans"],
            summary="Result of a plan", responses=problem_responses(404, 409))
def get_result(job: FinishedPlan, artifacts: ArtifactsDep) -> PlanResult:
    """Regions with volumes and components, stats, warnings and the planner summary."""
    raw = artifacts.read(job.id, "result.json")
    if raw is None:
        raise ApiProblem(404, "not-found", f"The result file of plan {job.id} is missing "
                         f"from the data folder; submit the plan again.",
                         kind="missing_artifact")
    return PlanResult.model_validate_json(raw)


@router.get("/plans/{plan_id}/regions.glb", tags=["plans"], summary="Regions as glTF",
            response_class=Response, responses={**GLB_RESPONSE, **problem_responses(404, 409)})
def get_regions_glb(job: FinishedPlan, artifacts: ArtifactsDep) -> Response:
    """Part, target, viewing and occluded regions as separate translucent meshes (named
    nodes, metadata in extras), in metres and Y-up."""
    found = artifacts.get(job.id, "regions.glb")
    if found is None:
        raise ApiProblem(404, "not-found", f"The GLB of plan {job.id} is missing from the "
                         f"data folder; submit the plan again.", kind="missing_artifact")
    return FileResponse(found[1], media_type=GLB_MEDIA_TYPE, filename=f"{job.id}.glb")
