"""``/v1/coverages`` (issue 17): the fewest viewpoints that together see a set of targets, as a
job like a plan (same job table, executor and workers, compare-and-set, progress, cancel,
idempotency, owner isolation and quotas): submit, list, status, events, cancel, delete,
result, GLB, and the robot program of the tour.

The stored request carries ``"kind": "coverage"``, which ``service.worker.JobRunner``
dispatches on, so every executor runs coverage jobs unchanged."""

from typing import Annotated, Any, Optional

from fastapi import APIRouter, Body, Header, Query, Response
from fastapi.responses import FileResponse, JSONResponse, StreamingResponse

from service.api.common import GLB_MEDIA_TYPE, GLB_RESPONSE, coverage_status, job_result_doc
from service.api.deps import (ArtifactsDep, ExecutorDep, FinishedCoverage, IsolatorDep,
                              OwnedCoverage, Owner, PartFilesDep, SettingsDep, StoreDep,
                              finished_coverage, owned_coverage)
from service.api.jobs import cancel_job, delete_job, list_job_page, submit_job
from service.api.routes.events import EVENT_RESPONSES, LastEventId, job_events
from service.api.routes.plans import check_parts, check_target
from service.api.routes.robots import (ApproachQuery, Camera2GripperQuery, Object2WorldQuery,
                                       PlanningSceneQuery, RobotQuery, job_robot_program,
                                       known_robot, parse_matrix)
from service.isolation import Isolator
from service.models import (CoveragePage, CoverageRequest, CoverageResult, CoverageStatus,
                            PlanState, RobotProgram)
from service.planning import coverage_viewpoints
from service.problems import ApiProblem, problem_responses
from service.store import COVERAGE, JobStore

router = APIRouter(prefix="/v1", responses=problem_responses(401, 422, 500))

COVERAGE_EXAMPLES: dict[str, Any] = {
    "faces": {"summary": "Three planar faces by id", "value": {
        "part_id": "prt_5b0c2f7e1e8a4c1d9f3a2b10",
        "targets": [{"face_id": 3}, {"face_id": 7}, {"face_id": 12}]}},
    "mixed": {"summary": "A face and a polygon, in a workspace, with constraints", "value": {
        "part_id": "prt_5b0c2f7e1e8a4c1d9f3a2b10",
        "targets": [{"face_id": 3},
                    {"polygon": [[100, 40, 20], [100, 60, 20], [100, 60, 40], [100, 40, 40]]}],
        "workspace": {"min": [-100, -100, 10], "max": [200, 200, 260]},
        "constraints": {"max_angle_deg": 60.0}, "occluder_part_ids": []}},
}


def validate_coverage(body: CoverageRequest, owner: str, store: JobStore,
                      isolator: Isolator) -> None:
    """422 unless the request's parts are the caller's and each of its targets, its
    workspace, camera and constraints can be valid (checked the way the worker will build
    them; a bad target's problem names its index, ``target``)."""
    owned = check_parts(body.part_id, body.occluder_part_ids, owner, store)
    doc = body.model_dump(mode="json")
    for i, target in enumerate(doc["targets"]):
        # the workspace, camera and constraints once, with the first target
        one = {"target": target} if i else {**doc, "target": target}
        check_target(one, owned, isolator, index=i)


@router.post("/coverages", status_code=202, response_model=CoverageStatus, tags=["coverages"],
             summary="Submit a coverage job",
             responses={202: {"description": "Queued (or the job this Idempotency-Key made). "
                                             "Poll the Location.",
                              "headers": {"Location": {"schema": {"type": "string"}},
                                          "Retry-After": {"schema": {"type": "integer"}}}},
                        **problem_responses(400, 413, 429)})
def submit_coverage(
    body: Annotated[CoverageRequest, Body(openapi_examples=COVERAGE_EXAMPLES)], owner: Owner,
    idempotency_key: Annotated[Optional[str], Header(
        alias="Idempotency-Key", max_length=255,
        description="Retry-safe submission: the same key and body give the same job.")] = None,
    *, settings: SettingsDep, store: StoreDep, executor: ExecutorDep, isolator: IsolatorDep,
) -> JSONResponse:
    """Queue an inspection coverage: each target's exact viewing region, the arrangement of
    the regions, one candidate view per maximal set of targets seen together, and the fewest
    views by an exact set cover (HiGHS). The parts, targets, workspace, camera and
    constraints are checked now (422 if they cannot be valid); the job then runs in a worker
    process like a plan."""
    request = {**body.model_dump(mode="json"), "kind": COVERAGE}
    job = submit_job(request, body.part_id, COVERAGE, owner, idempotency_key,
                     lambda: validate_coverage(body, owner, store, isolator),
                     settings=settings, store=store, executor=executor)
    content = coverage_status(job).model_dump(mode="json")
    return JSONResponse(content, status_code=202,
                        headers={"Location": f"/v1/coverages/{job.id}", "Retry-After": "1"})


@router.get("/coverages", response_model=CoveragePage, tags=["coverages"],
            summary="List coverages")
def list_coverages(owner: Owner,
                   status: Annotated[Optional[list[PlanState]], Query(
                       description="Only these states (repeat the parameter for several).")
                   ] = None,
                   limit: Annotated[int, Query(ge=1, le=200)] = 50,
                   cursor: Annotated[Optional[str], Query(max_length=200)] = None,
                   *, store: StoreDep) -> CoveragePage:
    """Your coverages, newest first, one page at a time."""
    jobs, nxt = list_job_page(owner, COVERAGE, [s.value for s in status] if status else [],
                              limit, cursor, store)
    return CoveragePage(items=[coverage_status(j) for j in jobs], next_cursor=nxt)


@router.get("/coverages/{coverage_id}", response_model=CoverageStatus, tags=["coverages"],
            summary="Status of a coverage", responses=problem_responses(404))
async def get_coverage(job: OwnedCoverage) -> Response:
    """State, progress (fraction and stage), timings, error and links."""
    # as a plan's status (the most frequent call): async and serialised once here
    headers = {} if job.final else {"Retry-After": "1"}
    return Response(coverage_status(job).model_dump_json(), media_type="application/json",
                    headers=headers)


@router.get("/coverages/{coverage_id}/events", tags=["coverages"],
            summary="Progress of a coverage as events", response_class=StreamingResponse,
            responses={**EVENT_RESPONSES, **problem_responses(404)})
async def get_coverage_events(coverage_id: str, owner: Owner, last_event_id: LastEventId = None,
                              *, store: StoreDep) -> Response:
    """Server-sent events of the coverage's state and progress, as for a plan
    (GET /v1/plans/{plan_id}/events)."""
    return await job_events(coverage_id, COVERAGE, owner, last_event_id, store)


@router.post("/coverages/{coverage_id}/cancel", status_code=202, response_model=CoverageStatus,
             tags=["coverages"], summary="Cancel a coverage",
             responses=problem_responses(404, 409))
def cancel_coverage(before: OwnedCoverage, owner: Owner, store: StoreDep,
                    executor: ExecutorDep) -> CoverageStatus:
    """Cancel a queued or running coverage (a running job's worker process is stopped).
    Canceling a canceled coverage is a no-op; a finished one answers 409."""
    return coverage_status(cancel_job(before, owner, store, executor))


@router.delete("/coverages/{coverage_id}", status_code=204, response_class=Response,
               tags=["coverages"], summary="Delete a coverage",
               responses=problem_responses(404, 409))
def delete_coverage(coverage_id: str, owner: Owner, store: StoreDep,
                    artifacts: ArtifactsDep) -> Response:
    """Delete a finished (succeeded, failed or canceled) coverage and its files. 409 while it
    is queued or running: cancel it first."""
    delete_job(coverage_id, COVERAGE, owner, store, artifacts)
    return Response(status_code=204)


@router.get("/coverages/{coverage_id}/result", response_model=CoverageResult,
            tags=["coverages"], summary="Result of a coverage",
            responses=problem_responses(404, 409))
def get_coverage_result(job: FinishedCoverage, artifacts: ArtifactsDep) -> CoverageResult:
    """The chosen views (position, camera2object, the indices of the targets each sees
    whole), the set cover's optimality status, the targets no view sees with the reason,
    and the candidates, arrangement labels and per-target regions behind them."""
    return CoverageResult.model_validate(job_result_doc(job, artifacts))


@router.get("/coverages/{coverage_id}/coverage.glb", tags=["coverages"],
            summary="Coverage as glTF", response_class=Response,
            responses={**GLB_RESPONSE, **problem_responses(404, 409)})
def get_coverage_glb(job: FinishedCoverage, artifacts: ArtifactsDep) -> Response:
    """The part, each target (``target_<i>``), each target's viewing region (``region_<i>``,
    translucent) and each chosen view as a frustum node named ``view_<k>:t<i>+t<j>...`` (the
    targets it sees); the scene's extras hold the summary and each view's pose and targets.
    Metres, Y-up."""
    found = artifacts.get(job.id, "coverage.glb")
    if found is None:
        raise ApiProblem(404, "not-found", f"The GLB of coverage {job.id} is missing from the "
                         f"data folder; submit the coverage again.", kind="missing_artifact")
    return FileResponse(found[1], media_type=GLB_MEDIA_TYPE, filename=f"{job.id}.glb")


@router.get("/coverages/{coverage_id}/robot-program", response_model=RobotProgram,
            tags=["coverages"], summary="Joint program of the coverage's tour",
            responses=problem_responses(404, 409))
def get_coverage_robot_program(
    coverage_id: str, owner: Owner, robot: RobotQuery = "crr",
    object2world: Object2WorldQuery = None, camera2gripper: Camera2GripperQuery = None,
    approach_distance: ApproachQuery = 0.05, planning_scene: PlanningSceneQuery = True,
    *, store: StoreDep, artifacts: ArtifactsDep, files: PartFilesDep,
) -> RobotProgram:
    """One joint program visiting every reachable view of the coverage (approach, view with
    0.5 s dwell, retreat) in the order of least travel time between them (``tour``: exact up
    to 8 views, nearest neighbour + 2-opt beyond), every move checked against the part and
    occluders. Otherwise as a plan's robot program (GET /v1/plans/{plan_id}/robot-program):
    per controller a ROS 2 trajectory_msgs/msg/JointTrajectory; each view (id ``view_<k>``)
    reachable or why not."""
    known_robot(robot)
    o2w = parse_matrix(object2world, "object2world")
    c2g = parse_matrix(camera2gripper, "camera2gripper")
    # the job after the parameters, as for a plan: a bad parameter is a 422 in any state
    job = finished_coverage(owned_coverage(coverage_id, owner, store))
    doc = job_result_doc(job, artifacts)
    out = job_robot_program(job, coverage_viewpoints(doc), doc.get("units"), robot, o2w, c2g,
                            approach_distance, planning_scene, files, tour=True)
    out["coverage_id"] = coverage_id
    return RobotProgram.model_validate(out)
