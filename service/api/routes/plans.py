"""``/v1/plans``: submit, list, status, cancel, delete, result, regions as glTF."""

from typing import Annotated, Any, Optional

from fastapi import APIRouter, Body, Header, Query, Response
from fastapi.responses import FileResponse, JSONResponse

from service import parsing
from service.api.common import GLB_MEDIA_TYPE, GLB_RESPONSE, INLINE_POLYGON_VERTICES, plan_status
from service.api.deps import (
    ArtifactsDep,
    ExecutorDep,
    FinishedPlan,
    IsolatorDep,
    OwnedPlan,
    Owner,
    SettingsDep,
    StoreDep,
    in_child,
)
from service.api.jobs import cancel_job, delete_job, list_job_page, submit_job_async
from service.config import Settings
from service.executor import Executor
from service.isolation import Isolator
from service.models import PlanPage, PlanRequest, PlanResult, PlanState, PlanStatus
from service.problems import ApiProblem, problem_responses
from service.store import PLAN, JobRecord, JobStore, PartRecord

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


def check_parts(part_id: str, occluder_part_ids: list[str], owner: str,
                store: JobStore) -> PartRecord:
    """The caller's part ``part_id``; 422 unless it and every occluder are the caller's."""
    owned = store.get_part(part_id, owner)
    if owned is None:
        raise ApiProblem(422, "unknown-part", f"part_id {part_id!r} names no part of "
                         f"yours; upload the mesh with POST /v1/parts and use the id it "
                         f"returns.", kind="unknown_part")
    for pid in occluder_part_ids:
        if store.get_part(pid, owner) is None:
            raise ApiProblem(422, "unknown-part", f"occluder_part_ids contains {pid!r}, "
                             f"which names no part of yours; upload it first.",
                             kind="unknown_part")
    return owned


def inline_target(target: dict[str, Any]) -> bool:
    """Whether :func:`check_target` checks ``target`` in this process (a face, or a polygon
    of at most INLINE_POLYGON_VERTICES vertices) rather than in a child process."""
    # a polygon of a few hundred vertices builds in well under a millisecond; larger ones
    # (a 3.3 MB polygon with holes took 10 s) go to a child process like mesh parsing
    size = sum(len(ring) for ring in [target.get("polygon") or []] + list(
        target.get("holes") or []))
    return size <= INLINE_POLYGON_VERTICES


def check_target(doc: dict[str, Any], owned: PartRecord, isolator: Isolator,
                 index: Optional[int] = None) -> None:
    """422 unless ``doc["target"]`` (a face of ``owned``, or a polygon) and the request's
    workspace, camera and constraints can be valid, checked the way the worker will build
    them. ``index``: the target's position in a coverage's list (named in the problem)."""
    target = doc["target"]
    name = "target" if index is None else f"target {index}"
    extra: dict[str, Any] = {} if index is None else {"target": index}
    if "face_id" in target:
        if target["face_id"] >= owned.face_count:
            raise ApiProblem(422, "invalid-target", f"Invalid {name}: face "
                             f"{target['face_id']} does not exist: the part has faces "
                             f"0..{owned.face_count - 1} (GET /v1/parts/{owned.id}/"
                             f"faces).", kind="unknown_face", **extra)
    if inline_target(target):
        bad = parsing.validate_request(doc)
    else:
        bad = in_child(isolator, parsing.validate_request, doc)
    if bad is not None:
        what = name if bad["what"] == "target" else bad["what"]
        raise ApiProblem(422, f"invalid-{bad['what']}", f"Invalid {what}: {bad['message']}",
                         kind=bad["kind"], **(extra if bad["what"] == "target" else {}))


def validate_plan(body: PlanRequest, owner: str, store: JobStore, isolator: Isolator) -> None:
    """422 unless the request's parts are the caller's and its target and workspace can be
    valid (checked the way the worker will build them)."""
    owned = check_parts(body.part_id, body.occluder_part_ids, owner, store)
    check_target(body.model_dump(mode="json"), owned, isolator)


@router.post("/plans", status_code=202, response_model=PlanStatus, tags=["plans"],
             summary="Submit a plan job",
             responses={202: {"description": "Queued (or the job this Idempotency-Key made). "
                                             "Poll the Location.",
                              "headers": {"Location": {"schema": {"type": "string"}},
                                          "Retry-After": {"schema": {"type": "integer"}}}},
                        **problem_responses(400, 413, 429)})
async def submit_plan(
    body: Annotated[PlanRequest, Body(openapi_examples=PLAN_EXAMPLES)], owner: Owner,
    idempotency_key: Annotated[Optional[str], Header(
        alias="Idempotency-Key", max_length=255,
        description="Retry-safe submission: the same key and body give the same job.")] = None,
    *, settings: SettingsDep, store: StoreDep, executor: ExecutorDep, isolator: IsolatorDep,
) -> JSONResponse:
    """Queue the computation of the viewing region. The target and workspace are checked
    now (422 if they cannot be valid); the job then runs in a worker process."""
    # service.api.fastpath answers it without the router, unless dependencies are overridden
    return await submit_plan_response(body, owner, idempotency_key, settings=settings,
                                      store=store, executor=executor, isolator=isolator)


async def submit_plan_response(body: PlanRequest, owner: str, idempotency_key: Optional[str],
                               *, settings: Settings, store: JobStore, executor: Executor,
                               isolator: Isolator) -> JSONResponse:
    """The response of ``POST /v1/plans`` (the route's and the fast path's,
    :mod:`service.api.fastpath`): 202 with the new (or idempotent) job's status."""
    # async: on SQLite the reads and the (small) target's check run on the event loop, only
    # the insert in the threadpool (submit_job_async); a large polygon's check, which runs in
    # a child process, and other databases take the threadpool for all of it
    request = body.model_dump(mode="json")
    job = await submit_job_async(request, body.part_id, PLAN, owner, idempotency_key,
                                 lambda: validate_plan(body, owner, store, isolator),
                                 inline=inline_target(request["target"]),
                                 settings=settings, store=store, executor=executor)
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
    jobs, nxt = list_job_page(owner, PLAN, [s.value for s in status] if status else [], limit,
                              cursor, store)
    return PlanPage(items=[plan_status(j) for j in jobs], next_cursor=nxt)


@router.get("/plans/{plan_id}", response_model=PlanStatus, tags=["plans"],
            summary="Status of a plan", responses=problem_responses(404))
async def get_plan(job: OwnedPlan) -> Response:
    """State, progress (fraction and stage), timings, error and links."""
    # async and serialised here: the most frequent call, so no threadpool round trip and no
    # second validation of the model against response_model (which still documents it).
    # service.api.fastpath answers it without the router, unless dependencies are overridden
    return plan_status_response(job)


def plan_status_response(job: JobRecord) -> Response:
    """The response of ``GET /v1/plans/{plan_id}`` for ``job`` (the route's and the fast
    path's, :mod:`service.api.fastpath`): the status JSON, Retry-After while it is live."""
    headers = {} if job.final else {"Retry-After": "1"}
    return Response(plan_status(job).model_dump_json(), media_type="application/json",
                    headers=headers)


@router.post("/plans/{plan_id}/cancel", status_code=202, response_model=PlanStatus,
             tags=["plans"], summary="Cancel a plan", responses=problem_responses(404, 409))
def cancel_plan(before: OwnedPlan, owner: Owner, store: StoreDep,
                executor: ExecutorDep) -> PlanStatus:
    """Cancel a queued or running plan (a running job's worker process is stopped).
    Canceling a canceled plan is a no-op; a finished one answers 409."""
    return plan_status(cancel_job(before, owner, store, executor))


@router.delete("/plans/{plan_id}", status_code=204, response_class=Response, tags=["plans"],
               summary="Delete a plan", responses=problem_responses(404, 409))
def delete_plan(plan_id: str, owner: Owner, store: StoreDep, artifacts: ArtifactsDep) -> Response:
    """Delete a finished (succeeded, failed or canceled) plan and its files (result, GLB,
    images). 409 while it is queued or running: cancel it first."""
    delete_job(plan_id, PLAN, owner, store, artifacts)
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
