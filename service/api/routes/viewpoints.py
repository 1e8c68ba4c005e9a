"""``/v1/plans/{plan_id}/viewpoints/{viewpoint_id}/image.png``: what the camera sees."""

from fastapi import APIRouter, Response
from fastapi.responses import FileResponse

from service import parsing
from service.api.common import PNG_RESPONSE, plan_viewpoints_doc
from service.api.deps import ArtifactsDep, FinishedPlan, PartFilesDep
from service.problems import ApiProblem, problem_responses

router = APIRouter(prefix="/v1", responses=problem_responses(401, 422, 500))


@router.get("/plans/{plan_id}/viewpoints/{viewpoint_id}/image.png", tags=["viewpoints"],
            summary="Synthetic camera image from a viewpoint", response_class=Response,
            responses={**PNG_RESPONSE, **problem_responses(404, 409)})
def get_viewpoint_image(plan_id: str, viewpoint_id: str, job: FinishedPlan, artifacts: ArtifactsDep,
                        files: PartFilesDep) -> Response:
    """What the plan's camera sees from the viewpoint (part shaded, target in its own
    colour), rendered on first request and kept."""
    doc = plan_viewpoints_doc(job, artifacts)
    vp = next((v for v in doc["viewpoints"] if v.get("id") == viewpoint_id), None)
    if vp is None:
        ids = ", ".join(v["id"] for v in doc["viewpoints"]) or "none"
        raise ApiProblem(404, "not-found", f"Plan {plan_id} has no viewpoint "
                         f"{viewpoint_id!r}; its viewpoints are: {ids}.",
                         kind="unknown_viewpoint")
    name = f"view-{viewpoint_id}.png"
    found = artifacts.get(plan_id, name)
    if found is None:
        req = job.request
        try:
            files.produce(plan_id, name, "image/png", parsing.render_view,
                          files.stored_source(req["part_id"]),
                          [files.stored_source(p) for p in req.get("occluder_part_ids") or ()],
                          req["target"], doc.get("camera") or req.get("camera"),
                          vp["camera2object"])
        except ApiProblem as e:
            if e.status_code != 422:
                raise
            raise ApiProblem(409, "cannot-render", f"The view cannot be rendered: "
                             f"{e.detail}", kind=e.kind) from None
        found = artifacts.get(plan_id, name)
        if found is None:  # pragma: no cover - deleted in between
            raise ApiProblem(404, "not-found", f"The image of viewpoint {viewpoint_id} "
                             f"vanished; retry.", kind="missing_artifact")
    return FileResponse(found[1], media_type="image/png",
                        filename=f"{plan_id}-{viewpoint_id}.png")
