"""``/v1/parts``: upload, describe, list faces, download as glTF, delete."""

import hashlib
import json
import os
import time
from email.message import Message
from typing import Annotated, Any, Optional

from fastapi import APIRouter, Query, Request, Response
from fastapi.concurrency import run_in_threadpool
from fastapi.responses import FileResponse
from starlette.datastructures import UploadFile

from service import parsing, planning
from service.api.common import (EXTENSIONS, FORMAT_MEDIA, GLB_MEDIA_TYPE, GLB_RESPONSE,
                                MEDIA_TYPES, PartFormat, decode_cursor, encode_cursor,
                                over_quota, part_info)
from service.api.deps import (ArtifactsDep, OwnedPart, Owner, PartFiles, PartFilesDep,
                              SettingsDep, StoreDep, not_found, owned_part)
from service.models import FaceInfo, FacePage, PartInfo
from service.problems import ApiProblem, problem_responses
from service.store import PartRecord

router = APIRouter(prefix="/v1", responses=problem_responses(401, 422, 500))

UPLOAD_BODY: dict[str, Any] = {
    "required": True,
    "description": "The mesh file: multipart/form-data with a 'file' field (and optional "
                   "'units', 'format' fields), or the raw bytes as application/octet-stream "
                   "with ?filename=part.stl (model/stl, model/obj, model/gltf-binary, "
                   "model/3mf, model/step and the like are accepted too and name the "
                   "format).",
    "content": {
        "multipart/form-data": {
            "schema": {"type": "object", "required": ["file"], "properties": {
                "file": {"type": "string", "format": "binary"},
                "units": {"type": "string", "example": "mm"},
                "format": {"type": "string", "enum": sorted(set(EXTENSIONS.values()))}}},
            "example": {"file": "solid part ... endsolid", "units": "mm"}},
        "application/octet-stream": {"schema": {"type": "string", "format": "binary"},
                                     "example": "solid part\nendsolid part\n"},
    },
}


def filename_from_disposition(value: str | None) -> str | None:
    """The file name a Content-Disposition header gives (base name only), if any."""
    if not value:
        return None
    m = Message()
    m["content-disposition"] = value
    name = m.get_filename()
    return os.path.basename(name) if name else None


def resolve_format(explicit: str | None, filename: str | None, media_type: str | None) -> str:
    """The part format: as given, else from the file extension, else from the media type."""
    if explicit:
        return explicit
    if filename and "." in filename:
        ext = filename.rsplit(".", 1)[1].lower()
        if ext in EXTENSIONS:
            return EXTENSIONS[ext]
    mt = (media_type or "").split(";")[0].strip().lower()
    if mt in MEDIA_TYPES:
        return MEDIA_TYPES[mt]
    raise ApiProblem(
        422, "unknown-format",
        f"Cannot tell the file format (file name {filename!r}, media type {mt or 'none'!r}). "
        f"Give a file name with one of the extensions {', '.join(sorted(EXTENSIONS))}, a media "
        f"type such as model/stl, or ?format=stl.", kind="unsupported_format")


def normalise_units(units: str | None) -> str | None:
    """Lower-case unit name, None when absent (422 for an unknown one)."""
    if units is None or not units.strip():
        return None
    u = units.strip().lower()
    if u not in planning.UNIT_METRES:
        raise ApiProblem(422, "unknown-units", f"Unknown units {units!r}; use one of mm, cm, m, "
                         f"in, ft, um (or leave units out).", kind="unknown_units")
    return u


def ingest(files: PartFiles, owner: str, data: bytes, fmt: str, units: str | None,
           filename: str | None) -> tuple[PartRecord, bool]:
    """Parse (in a child process) and store an upload; the stored part if the same owner
    uploaded the same bytes before. Returns (record, created)."""
    store, artifacts, settings = files.store, files.artifacts, files.settings
    sha = hashlib.sha256(data).hexdigest()
    pid = "prt_" + hashlib.sha256(f"{owner}|{sha}|{fmt}|{units or ''}".encode()).hexdigest()[:24]
    existing = store.get_part(pid, owner)
    if existing is not None and artifacts.get(pid, "source") is not None:
        return existing, False
    if settings.quota_parts or settings.quota_bytes:
        use = store.usage(owner)
        hint = "delete parts you no longer need (DELETE /v1/parts/{id})"
        if settings.quota_parts and use["parts"] >= settings.quota_parts:
            raise over_quota(settings, "parts", use["parts"], settings.quota_parts, hint)
        if settings.quota_bytes and use["bytes"] + len(data) > settings.quota_bytes:
            raise over_quota(settings, "bytes", use["bytes"] + len(data), settings.quota_bytes,
                             hint)
    src_tmp = artifacts.temporary_path(pid, "source")
    faces_tmp = artifacts.temporary_path(pid, "faces.json")
    try:
        with open(src_tmp, "wb") as f:
            f.write(data)
        summary = files.in_child(parsing.parse_upload,
                                 files.source_of(str(src_tmp), fmt, units, filename or pid),
                                 str(faces_tmp), fmt=fmt)
        artifacts.adopt(pid, "source", src_tmp,
                        FORMAT_MEDIA.get(fmt, "application/octet-stream"), len(data), sha)
        ff = summary["faces_file"]
        artifacts.adopt(pid, "faces.json", faces_tmp, "application/json", ff["size"],
                        ff["sha256"])
    finally:
        artifacts.discard(src_tmp, faces_tmp)
    rec = PartRecord(id=pid, owner=owner, sha256=sha, filename=filename, format=fmt,
                     units=summary["units"] if summary["units"] else units,
                     size_bytes=len(data), triangle_count=summary["triangle_count"],
                     vertex_count=summary["vertex_count"], face_count=summary["face_count"],
                     bounds=summary["bounds"], watertight=summary["watertight"],
                     created_at=time.time())
    return store.add_part(rec)


@router.post("/parts", status_code=201, response_model=PartInfo, tags=["parts"],
             summary="Upload a part mesh",
             responses={200: {"model": PartInfo,
                              "description": "These bytes were uploaded before: that part."},
                        **problem_responses(400, 413, 429)},
             openapi_extra={"requestBody": UPLOAD_BODY})
async def upload_part(
    request: Request, response: Response, owner: Owner,
    filename: Annotated[Optional[str], Query(max_length=255, description=
                                             "File name, for the format of a raw body.")] = None,
    format: Annotated[Optional[PartFormat], Query(description="Force the file format.")] = None,
    units: Annotated[Optional[str], Query(max_length=32, description=
                                          "Length unit of the coordinates, e.g. mm.")] = None,
    *, settings: SettingsDep, files: PartFilesDep,
) -> PartInfo:
    """Store a mesh (STL, OBJ, PLY, OFF, GLB/glTF, 3MF, STEP) and list its planar faces.
    Answers 201 for a new part, 200 when the same bytes were uploaded before."""
    ctype = request.headers.get("content-type", "")
    media_type = ctype
    if ctype.split(";")[0].strip().lower() == "multipart/form-data":
        form = await request.form(max_files=1, max_fields=8,
                                  max_part_size=settings.max_upload_bytes)
        upload = form.get("file")
        if not isinstance(upload, UploadFile):
            raise ApiProblem(422, "missing-file", "A multipart upload needs the mesh in a "
                             "form field named 'file'.", kind="missing_file")
        data = await upload.read()
        filename = filename or (os.path.basename(upload.filename) if upload.filename else None)
        media_type = upload.content_type or ""
        for field_name in ("units", "format"):
            v = form.get(field_name)
            if isinstance(v, str) and v.strip():
                if field_name == "units" and units is None:
                    units = v
                elif field_name == "format" and format is None:
                    if v.strip().lower() not in FORMAT_MEDIA:
                        raise ApiProblem(422, "unknown-format", f"Unknown format {v!r}; use "
                                         f"one of {', '.join(sorted(FORMAT_MEDIA))}.",
                                         kind="unsupported_format")
                    format = v.strip().lower()  # type: ignore[assignment]
    else:
        data = await request.body()
        filename = filename or filename_from_disposition(
            request.headers.get("content-disposition"))
    if not data:
        raise ApiProblem(422, "empty", "The upload is empty: send the bytes of a mesh file.",
                         kind="empty")
    fmt = resolve_format(format, filename, media_type)
    unit = normalise_units(units)
    rec, created = await run_in_threadpool(ingest, files, owner, data, fmt, unit, filename)
    response.headers["Location"] = f"/v1/parts/{rec.id}"
    if not created:
        response.status_code = 200
    return part_info(rec)


@router.delete("/parts/{part_id}", status_code=204, response_class=Response, tags=["parts"],
               summary="Delete a part", responses=problem_responses(404, 409))
def delete_part(part_id: str, owner: Owner, store: StoreDep, artifacts: ArtifactsDep) -> Response:
    """Delete the part and its files. 409 while a queued or running plan uses it (as its
    part or an occluder); finished plans of the part keep their results."""
    outcome, users = store.delete_part(part_id, owner)
    if outcome == "missing":
        raise not_found("part", part_id, "Upload it with POST /v1/parts.")
    if outcome == "in_use":
        raise ApiProblem(409, "part-in-use", f"Part {part_id} is used by plan(s) "
                         f"{', '.join(users)}, which are queued or running; cancel them "
                         f"(POST /v1/plans/{{id}}/cancel) or wait until they finish.",
                         kind="part_in_use", plans=users)
    artifacts.remove_subject(part_id)
    return Response(status_code=204)


@router.get("/parts/{part_id}", response_model=PartInfo, tags=["parts"],
            summary="Describe a part", responses=problem_responses(404))
def get_part(part: OwnedPart) -> PartInfo:
    """Digest, counts, bounds and links of an uploaded part."""
    return part_info(part)


@router.get("/parts/{part_id}/faces", response_model=FacePage, tags=["parts"],
            summary="List a part's planar faces", responses=problem_responses(404))
def get_faces(part_id: str, owner: Owner,
              limit: Annotated[int, Query(ge=1, le=1000)] = 100,
              cursor: Annotated[Optional[str], Query(max_length=200)] = None,
              *, store: StoreDep, artifacts: ArtifactsDep) -> FacePage:
    """The planar faces (id, normal, area, centroid, loop count), one page at a time."""
    # looked up here, not as a dependency (which FastAPI resolves before checking limit)
    part = owned_part(part_id, owner, store)
    offset = decode_cursor(cursor, "o") if cursor else 0
    raw = artifacts.read(part.id, "faces.json")
    if raw is None:
        raise ApiProblem(404, "not-found", f"The face list of part {part.id!r} is missing; "
                         f"upload the part again.", kind="missing_artifact")
    faces = json.loads(raw)
    page = faces[offset:offset + limit]
    nxt = encode_cursor({"o": offset + limit}) if offset + limit < len(faces) else None
    return FacePage(items=[FaceInfo(**f) for f in page], total=len(faces), next_cursor=nxt)


@router.get("/parts/{part_id}/mesh.glb", tags=["parts"], summary="The part as glTF",
            response_class=Response, responses={**GLB_RESPONSE, **problem_responses(404)})
def get_part_glb(part: OwnedPart, artifacts: ArtifactsDep, files: PartFilesDep) -> Response:
    """The part mesh as binary glTF, converted to metres and Y-up; every vertex carries
    the planar face id of its triangles (attribute ``_FACE_ID``), so a picked triangle
    names its face."""
    found = artifacts.get(part.id, planning.PART_GLB_ARTIFACT)
    if found is None:
        files.produce(part.id, planning.PART_GLB_ARTIFACT, GLB_MEDIA_TYPE, parsing.part_glb,
                      files.stored_source(part.id))
        found = artifacts.get(part.id, planning.PART_GLB_ARTIFACT)
        if found is None:  # pragma: no cover - deleted in between
            raise ApiProblem(404, "not-found", f"The GLB of part {part.id} vanished; "
                             f"retry.", kind="missing_artifact")
    return FileResponse(found[1], media_type=GLB_MEDIA_TYPE, filename=f"{part.id}.glb")
