"""What several route modules share: format tables, response views, cursors, quotas."""

import base64
import json
import time
from datetime import datetime, timezone
from typing import Any, Literal

from planner.io.mesh import FORMAT_MEDIA_TYPES, MESH_TYPES
from planner.io.mesh import MEDIA_TYPES as MESH_MEDIA_TYPES
from service import planning
from service.artifacts import ArtifactStore
from service.config import Settings
from service.models import (Bounds, CoverageLinks, CoverageRequest, CoverageStatus, PartInfo,
                            PartLinks, PlanError, PlanLinks, PlanRequest, PlanState, PlanStatus,
                            Progress, Timings)
from service.problems import ApiProblem
from service.store import JobRecord, PartRecord

API_VERSION = "1.0.0"

#: Part formats accepted by the upload, by file extension (the planner's table).
EXTENSIONS: dict[str, str] = {ext: "step" if ext == "stp" else ext for ext in MESH_TYPES}
#: Part formats by media type (the planner's table).
MEDIA_TYPES: dict[str, str] = MESH_MEDIA_TYPES
#: The media type each part format is served with (the planner's table).
FORMAT_MEDIA: dict[str, str] = FORMAT_MEDIA_TYPES
PartFormat = Literal["stl", "obj", "ply", "off", "glb", "gltf", "3mf", "step"]
GLB_MEDIA_TYPE = "model/gltf-binary"
JSON_BODY_LIMIT = 4 * 1024 * 1024
#: plan requests whose polygon target has at most this many vertices are checked in the API
#: process; larger ones in a child process (service.isolation)
INLINE_POLYGON_VERTICES = 256

# application/octet-stream as well: client generators that know no model/* or image/*
# type keep the download as bytes instead of dropping the response
BINARY: dict[str, Any] = {"schema": {"type": "string", "format": "binary"}}
GLB_RESPONSE: dict[int | str, dict[str, Any]] = {
    200: {"description": "Binary glTF 2.0 (metres, Y-up); served as model/gltf-binary.",
          "content": {GLB_MEDIA_TYPE: BINARY, "application/octet-stream": BINARY}}}
PNG_RESPONSE: dict[int | str, dict[str, Any]] = {
    200: {"description": "PNG at the camera's resolution; served as image/png.",
          "content": {"image/png": BINARY, "application/octet-stream": BINARY}}}


def iso(t: float | None) -> datetime | None:
    """A store timestamp (seconds since the epoch) as an aware datetime (None stays None)."""
    return None if t is None else utc(t)


def utc(t: float) -> datetime:
    """Seconds since the epoch as an aware datetime."""
    return datetime.fromtimestamp(t, tz=timezone.utc)


def part_info(rec: PartRecord) -> PartInfo:
    """The API view of a part."""
    base = f"/v1/parts/{rec.id}"
    return PartInfo(id=rec.id, sha256=rec.sha256, filename=rec.filename, format=rec.format,
                    units=rec.units, size_bytes=rec.size_bytes, triangle_count=rec.triangle_count,
                    vertex_count=rec.vertex_count, face_count=rec.face_count,
                    bounds=Bounds.model_validate({"min": rec.bounds[0], "max": rec.bounds[1]}),
                    watertight=rec.watertight,
                    default_workspace=Bounds.model_validate(
                        planning.default_workspace(rec.bounds)),
                    created_at=utc(rec.created_at),
                    links=PartLinks(self=base, faces=f"{base}/faces",
                                    mesh_glb=f"{base}/mesh.glb"))


def job_timings(job: JobRecord) -> Timings:
    """The timings of a job (plan or coverage)."""
    now = time.time()
    started = job.started_at
    if job.status == "queued" or started is None:
        queued_s = (job.finished_at or now) - job.created_at
        run_s = None
    else:
        queued_s = started - job.created_at
        run_s = ((job.finished_at or now) if job.status != "queued" else now) - started
    planner_t = job.stats.get("planner", {}) if isinstance(job.stats, dict) else {}
    return Timings(created_at=utc(job.created_at), started_at=iso(job.started_at),
                   finished_at=iso(job.finished_at), queued_seconds=max(queued_s, 0.0),
                   run_seconds=None if run_s is None else max(run_s, 0.0),
                   planner={k: float(v) for k, v in planner_t.items()
                            if isinstance(v, (int, float))})


def job_error(job: JobRecord) -> PlanError | None:
    """Why a job failed (None unless it did)."""
    return PlanError(kind=job.error_kind or "error", message=job.error) if job.error else None


def job_request(job: JobRecord) -> dict[str, Any]:
    """The request a job was submitted with (the stored kind left out)."""
    return {k: v for k, v in job.request.items() if k != "kind"}


def plan_status(job: JobRecord) -> PlanStatus:
    """The API view of a plan job."""
    base = f"/v1/plans/{job.id}"
    return PlanStatus(
        id=job.id, status=PlanState(job.status), part_id=job.part_id,
        progress=Progress(fraction=min(max(job.fraction, 0.0), 1.0), stage=job.stage),
        attempts=job.attempts, timings=job_timings(job), error=job_error(job),
        notes=list(job.notes), request=PlanRequest.model_validate(job_request(job)),
        links=PlanLinks(self=base, part=f"/v1/parts/{job.part_id}", cancel=f"{base}/cancel",
                        result=f"{base}/result", regions_glb=f"{base}/regions.glb"))


def coverage_status(job: JobRecord) -> CoverageStatus:
    """The API view of a coverage job."""
    base = f"/v1/coverages/{job.id}"
    return CoverageStatus(
        id=job.id, status=PlanState(job.status), part_id=job.part_id,
        progress=Progress(fraction=min(max(job.fraction, 0.0), 1.0), stage=job.stage),
        attempts=job.attempts, timings=job_timings(job), error=job_error(job),
        notes=list(job.notes), request=CoverageRequest.model_validate(job_request(job)),
        links=CoverageLinks(self=base, part=f"/v1/parts/{job.part_id}", cancel=f"{base}/cancel",
                            result=f"{base}/result", coverage_glb=f"{base}/coverage.glb",
                            robot_program=f"{base}/robot-program", events=f"{base}/events"))


def encode_cursor(doc: dict[str, int]) -> str:
    """An opaque page cursor."""
    return base64.urlsafe_b64encode(json.dumps(doc).encode()).decode().rstrip("=")


def decode_cursor(cursor: str, key: str) -> int:
    """The value ``key`` of a cursor :func:`encode_cursor` made (422 for any other string)."""
    try:
        doc = json.loads(base64.urlsafe_b64decode(cursor + "=" * (-len(cursor) % 4)))
        value = doc[key]
        if not isinstance(value, int) or isinstance(value, bool) or value < 0:
            raise ValueError
        return value
    except Exception:
        raise ApiProblem(422, "invalid-cursor", "The cursor is not one this server issued; "
                         "pass the next_cursor value of the previous page unchanged, or omit "
                         "it to start from the first page.", kind="invalid_cursor") from None


def over_quota(settings: Settings, what: str, used: int, limit: int, hint: str,
               retry_after: int | None = None) -> ApiProblem:
    """The 429 of a request that would take the caller past one of its quotas."""
    if retry_after is None:  # frees up only by deletes, or at the next retention sweep
        retry_after = int(min(settings.retention_sweep_seconds, 3600)) \
            if settings.retention_days else 3600
    return ApiProblem(429, "quota-exceeded", f"Your API key is at its quota of {limit} "
                      f"{what.replace('_', ' ')} (this request would make it {used}); "
                      f"{hint}, or ask the operator to raise VISPLAN_QUOTA_{what.upper()}.",
                      kind="quota_exceeded", quota=what, limit=limit,
                      headers={"Retry-After": str(max(1, retry_after))})


def job_result_doc(job: JobRecord, artifacts: ArtifactStore) -> dict[str, Any]:
    """The result document of a succeeded job (404 if its file is missing)."""
    raw = artifacts.read(job.id, "result.json")
    if raw is None:
        noun = "coverage" if job.kind == "coverage" else "plan"
        raise ApiProblem(404, "not-found", f"The result file of {noun} {job.id} is missing "
                         f"from the data folder; submit the {noun} again.",
                         kind="missing_artifact")
    doc: dict[str, Any] = json.loads(raw)
    return doc


def plan_viewpoints_doc(job: JobRecord, artifacts: ArtifactStore) -> dict[str, Any]:
    """The result document of a succeeded job, which must have viewpoints (409 if the
    request asked for none)."""
    doc = job_result_doc(job, artifacts)
    if doc.get("viewpoints") is None:
        raise ApiProblem(409, "no-viewpoints", f"Plan {job.id} was submitted without "
                         f"viewpoints; submit it again with a 'camera' (or "
                         f"\"viewpoints\": true) in the request.", kind="no_viewpoints")
    return doc
