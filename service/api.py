"""The visplan HTTP API (FastAPI), versioned under ``/v1``.

:func:`create_app` builds the application around a :class:`~service.store.JobStore` and an
:class:`~service.executor.Executor` (by default SQLite in the data folder and local worker
processes); the executor is started and stopped by the app's lifespan.
"""


import hashlib
import hmac
import json
import logging
import os
import time
import uuid
from contextlib import asynccontextmanager
from dataclasses import dataclass
from datetime import datetime, timezone
from email.message import Message
from typing import Annotated, Any, AsyncIterator, Literal, Optional

from fastapi import APIRouter, Body, Depends, FastAPI, Header, Query, Request, Response
from fastapi.concurrency import run_in_threadpool
from fastapi.openapi.utils import get_openapi
from fastapi.responses import FileResponse, JSONResponse
from fastapi.security import HTTPAuthorizationCredentials, HTTPBearer
from prometheus_client import CONTENT_TYPE_LATEST, generate_latest
from starlette.datastructures import UploadFile
from starlette.types import ASGIApp, Message as AsgiMessage, Receive, Scope, Send

from planner.io.mesh import FORMAT_MEDIA_TYPES, MESH_TYPES
from planner.io.mesh import MEDIA_TYPES as MESH_MEDIA_TYPES
from service import parsing, planning, robot_files
from service.archives import ExpansionLimits
from service.artifacts import ArtifactStore
from service.config import Settings
from service.docs import install_docs
from service.viewer import install_viewer
from service.events import events_router
from service.executor import Executor, LocalProcessExecutor
from service.isolation import ChildFailure, Isolator
from service.metrics import Metrics
from service.models import (FacePage, FaceInfo, HandEyeRequest, HandEyeResponse, Health,
                            LocalizationRequest, LocalizationResponse, PartInfo, PartLinks,
                            PlanError, PlanLinks, PlanPage, PlanRequest, PlanResult, PlanState,
                            PlanStatus, Problem, Progress, RobotList, RobotProgram, Timings)
from service.retention import Retention
from service.problems import (PROBLEM_MEDIA_TYPE, ApiProblem, PayloadTooLarge, install,
                              problem, problem_responses)
from service.store import (CANCELED, FINAL_STATUSES, RUNNING, SUCCEEDED, IdempotencyConflict,
                           JobRecord, JobStore, NewJob, PartRecord, SqlJobStore)

log = logging.getLogger("visplan.api")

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


def _iso(t: float | None) -> datetime | None:
    return None if t is None else datetime.fromtimestamp(t, tz=timezone.utc)


@dataclass
class AppState:
    """Everything the endpoints share."""

    settings: Settings
    store: JobStore
    artifacts: ArtifactStore
    executor: Executor
    metrics: Metrics
    isolator: Isolator


# ----------------------------------------------------------------------------- middleware
class _BodyLimit:
    """413 for request bodies over the limit: at once from Content-Length, else while reading."""

    def __init__(self, app: ASGIApp, upload_limit: int) -> None:
        self.app = app
        self.upload_limit = upload_limit

    async def __call__(self, scope: Scope, receive: Receive, send: Send) -> None:
        if scope["type"] != "http":
            await self.app(scope, receive, send)
            return
        limit = self.upload_limit if scope["path"].rstrip("/") == "/v1/parts" else JSON_BODY_LIMIT
        for name, value in scope.get("headers", ()):
            if name == b"content-length":
                try:
                    too_big = int(value) > limit
                except ValueError:
                    too_big = False
                if too_big:
                    exc = PayloadTooLarge(limit)
                    await problem(413, exc.code, str(exc.detail), scope["path"],
                                  kind=exc.kind)(scope, receive, send)
                    return
        seen = 0

        async def limited() -> AsgiMessage:
            nonlocal seen
            message = await receive()
            if message["type"] == "http.request":
                seen += len(message.get("body", b""))
                if seen > limit:
                    raise PayloadTooLarge(limit)
            return message

        await self.app(scope, limited, send)


class _HttpMetrics:
    """Latency histogram of every request, labelled by route template and status."""

    def __init__(self, app: ASGIApp, metrics: Metrics) -> None:
        self.app = app
        self.metrics = metrics

    async def __call__(self, scope: Scope, receive: Receive, send: Send) -> None:
        if scope["type"] != "http":
            await self.app(scope, receive, send)
            return
        t0 = time.perf_counter()
        status = [0]

        async def send_(message: AsgiMessage) -> None:
            if message["type"] == "http.response.start":
                status[0] = int(message["status"])
            await send(message)

        try:
            await self.app(scope, receive, send_)
        except Exception as exc:
            # Answer the 500 here rather than in Starlette's ServerErrorMiddleware, which
            # re-raises and makes the server drop the keep-alive connection.
            if status[0]:
                raise
            error_id = uuid.uuid4().hex[:12]
            log.error("unhandled error %s on %s %s", error_id, scope["method"], scope["path"],
                      exc_info=exc)
            await problem(500, "internal",
                          f"The server failed unexpectedly ({type(exc).__name__}); this is a "
                          f"bug, not your request. Retry later; if it persists report error id "
                          f"{error_id} to the operator.", scope["path"],
                          error_id=error_id)(scope, receive, send_)
        finally:
            route = scope.get("route")
            path = getattr(route, "path", None) or "unmatched"
            self.metrics.http_latency.labels(scope["method"], path, str(status[0])).observe(
                time.perf_counter() - t0)


# ----------------------------------------------------------------------------- helpers
def _state(request: Request) -> AppState:
    return request.app.state.visplan  # type: ignore[no-any-return]


_bearer = HTTPBearer(auto_error=False, description="API key, when the server has "
                     "VISPLAN_API_KEYS set.")


async def _owner(request: Request,
                 creds: Annotated[Optional[HTTPAuthorizationCredentials], Depends(_bearer)]) -> str:
    """The owner id of the caller's API key ("" when authentication is off). Async because
    it does no I/O: a sync dependency would cost every request a threadpool round trip."""
    owners = _state(request).settings.owners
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


Owner = Annotated[str, Depends(_owner)]

_metrics_bearer = HTTPBearer(auto_error=False, scheme_name="MetricsKey",
                             description="The operator's metrics key, when the server has "
                             "VISPLAN_METRICS_KEY set.")


def _not_found(kind: str, ident: str, hint: str) -> ApiProblem:
    return ApiProblem(404, "not-found", f"No {kind} {ident!r} (or it belongs to another API "
                      f"key). {hint}", kind=f"unknown_{kind}")


def _part_info(rec: PartRecord) -> PartInfo:
    base = f"/v1/parts/{rec.id}"
    return PartInfo(id=rec.id, sha256=rec.sha256, filename=rec.filename, format=rec.format,
                    units=rec.units, size_bytes=rec.size_bytes, triangle_count=rec.triangle_count,
                    vertex_count=rec.vertex_count, face_count=rec.face_count,
                    bounds={"min": rec.bounds[0], "max": rec.bounds[1]},
                    watertight=rec.watertight,
                    default_workspace=planning.default_workspace(rec.bounds),
                    created_at=_iso(rec.created_at),
                    links=PartLinks(self=base, faces=f"{base}/faces",
                                    mesh_glb=f"{base}/mesh.glb"))


def plan_status(job: JobRecord) -> PlanStatus:
    """The API view of a job."""
    now = time.time()
    base = f"/v1/plans/{job.id}"
    started = job.started_at
    if job.status == "queued" or started is None:
        queued_s = (job.finished_at or now) - job.created_at
        run_s = None
    else:
        queued_s = started - job.created_at
        run_s = ((job.finished_at or now) if job.status != "queued" else now) - started
    planner_t = job.stats.get("planner", {}) if isinstance(job.stats, dict) else {}
    error = None
    if job.error:
        error = PlanError(kind=job.error_kind or "error", message=job.error)
    return PlanStatus(
        id=job.id, status=PlanState(job.status), part_id=job.part_id,
        progress=Progress(fraction=min(max(job.fraction, 0.0), 1.0), stage=job.stage),
        attempts=job.attempts,
        timings=Timings(created_at=_iso(job.created_at), started_at=_iso(job.started_at),
                        finished_at=_iso(job.finished_at), queued_seconds=max(queued_s, 0.0),
                        run_seconds=None if run_s is None else max(run_s, 0.0),
                        planner={k: float(v) for k, v in planner_t.items()
                                 if isinstance(v, (int, float))}),
        error=error, notes=list(job.notes), request=PlanRequest.model_validate(job.request),
        links=PlanLinks(self=base, part=f"/v1/parts/{job.part_id}", cancel=f"{base}/cancel",
                        result=f"{base}/result", regions_glb=f"{base}/regions.glb"))


def _encode_cursor(doc: dict[str, int]) -> str:
    import base64

    return base64.urlsafe_b64encode(json.dumps(doc).encode()).decode().rstrip("=")


def _decode_cursor(cursor: str, key: str) -> int:
    import base64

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


def _filename_from_disposition(value: str | None) -> str | None:
    if not value:
        return None
    m = Message()
    m["content-disposition"] = value
    name = m.get_filename()
    return os.path.basename(name) if name else None


def _resolve_format(explicit: str | None, filename: str | None, media_type: str | None) -> str:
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


def _normalise_units(units: str | None) -> str | None:
    if units is None or not units.strip():
        return None
    u = units.strip().lower()
    if u not in planning.UNIT_METRES:
        raise ApiProblem(422, "unknown-units", f"Unknown units {units!r}; use one of mm, cm, m, "
                         f"in, ft, um (or leave units out).", kind="unknown_units")
    return u


# ----------------------------------------------------------------------------- the app
def create_app(settings: Settings | None = None, *, store: JobStore | None = None,
               executor: Executor | None = None) -> FastAPI:
    """Build the visplan API.

    Parameters
    ----------
    settings : Settings, optional
        Default: :meth:`Settings.from_env`.
    store : JobStore, optional
        Default: :class:`SqlJobStore` on ``settings.database_url``.
    executor : Executor, optional
        Default: :class:`LocalProcessExecutor` with ``settings.workers`` workers.
    """
    settings = (settings or Settings.from_env()).resolved()
    settings.data_dir.mkdir(parents=True, exist_ok=True)
    store = store or SqlJobStore(settings.database_url, settings.database_schema)
    metrics = Metrics()
    executor = executor or LocalProcessExecutor(store, settings, metrics)
    metrics.watch_store(store, executor.worker_counts)
    artifacts = ArtifactStore(settings.data_dir, store)
    # every mesh read on behalf of a request happens in a child process (service.isolation)
    isolator = Isolator(settings.parse_memory_mb * 1024 * 1024, settings.parse_timeout,
                        settings.parse_concurrency)
    limits = ExpansionLimits(total_bytes=settings.max_expanded_bytes,
                             member_bytes=settings.max_expanded_bytes,
                             ratio=settings.max_compression_ratio)

    state = AppState(settings=settings, store=store, artifacts=artifacts, executor=executor,
                     metrics=metrics, isolator=isolator)

    def source_of(path: str, fmt: str, units: str | None, name: str) -> parsing.Source:
        return parsing.Source(path=path, format=fmt, units=units,
                              max_triangles=settings.max_triangles, name=name, limits=limits)

    def stored_source(part_id: str) -> parsing.Source:
        rec = store.get_part(part_id)
        found = artifacts.get(part_id, "source")
        if rec is None or found is None:
            raise ApiProblem(404, "not-found", f"Part {part_id!r} has no stored file; upload "
                             f"it again.", kind="unknown_part")
        return source_of(str(found[1]), rec.format, rec.units, rec.filename or part_id)

    def in_child(func: Any, *args: Any, fmt: str = "") -> Any:
        """``func(*args)`` in a parsing child process; its failures become problems."""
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

    @asynccontextmanager
    async def lifespan(app: FastAPI) -> AsyncIterator[None]:
        # the data folder's lock first: a second server must not clean up a live one's files
        await run_in_threadpool(executor.acquire)
        await run_in_threadpool(store.create_schema)
        removed = artifacts.sweep_temporary()
        if removed:
            log.warning("removed %d partial artifact file(s) left by a crash", removed)
        await run_in_threadpool(executor.start)
        try:
            await run_in_threadpool(isolator.warm)
        except ChildFailure as e:  # uploads will report it; the rest of the API works
            log.error("the parsing process does not start: %s", e)
        # orphan folders younger than this may be uploads still being parsed
        retention = Retention(store, artifacts, settings.retention_days,
                              settings.retention_sweep_seconds,
                              orphan_age=max(3600.0, 2 * settings.parse_timeout))
        retention.start()
        try:
            yield
        finally:
            await run_in_threadpool(retention.stop)
            await run_in_threadpool(executor.stop)
            store.dispose()

    app = FastAPI(
        title="visplan",
        version=API_VERSION,
        description="Exact occlusion-free camera viewing regions of CAD parts. Upload a part, "
                    "submit a plan job for a target face or polygon, poll it, download the "
                    "regions as JSON or glTF. Every error is application/problem+json.",
        lifespan=lifespan,
        generate_unique_id_function=lambda route: route.name,
        docs_url=None, redoc_url=None,  # served from the package by install_docs (issue 18)
    )
    install_docs(app)
    install_viewer(app)  # /viewer/ (issue 15)
    app.state.visplan = state
    install(app)
    app.add_middleware(_BodyLimit, upload_limit=settings.max_upload_bytes)
    app.add_middleware(_HttpMetrics, metrics=metrics)

    v1 = APIRouter(prefix="/v1", responses=problem_responses(401, 422, 500))

    # -- parts -----------------------------------------------------------------------------
    upload_body = {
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

    @v1.post("/parts", status_code=201, response_model=PartInfo, tags=["parts"],
             summary="Upload a part mesh",
             responses={200: {"model": PartInfo,
                              "description": "These bytes were uploaded before: that part."},
                        **problem_responses(400, 413, 429)},
             openapi_extra={"requestBody": upload_body})
    async def upload_part(
        request: Request, response: Response, owner: Owner,
        filename: Annotated[Optional[str], Query(max_length=255, description=
                                                 "File name, for the format of a raw body.")] = None,
        format: Annotated[Optional[PartFormat], Query(description="Force the file format.")] = None,
        units: Annotated[Optional[str], Query(max_length=32, description=
                                              "Length unit of the coordinates, e.g. mm.")] = None,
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
            filename = filename or _filename_from_disposition(
                request.headers.get("content-disposition"))
        if not data:
            raise ApiProblem(422, "empty", "The upload is empty: send the bytes of a mesh file.",
                             kind="empty")
        fmt = _resolve_format(format, filename, media_type)
        unit = _normalise_units(units)
        rec, created = await run_in_threadpool(_ingest, owner, data, fmt, unit, filename)
        response.headers["Location"] = f"/v1/parts/{rec.id}"
        if not created:
            response.status_code = 200
        return _part_info(rec)

    def _ingest(owner: str, data: bytes, fmt: str, units: str | None,
                filename: str | None) -> tuple[PartRecord, bool]:
        sha = hashlib.sha256(data).hexdigest()
        pid = "prt_" + hashlib.sha256(f"{owner}|{sha}|{fmt}|{units or ''}".encode()).hexdigest()[:24]
        existing = store.get_part(pid, owner)
        if existing is not None and artifacts.get(pid, "source") is not None:
            return existing, False
        if settings.quota_parts or settings.quota_bytes:
            use = store.usage(owner)
            hint = "delete parts you no longer need (DELETE /v1/parts/{id})"
            if settings.quota_parts and use["parts"] >= settings.quota_parts:
                raise over_quota("parts", use["parts"], settings.quota_parts, hint)
            if settings.quota_bytes and use["bytes"] + len(data) > settings.quota_bytes:
                raise over_quota("bytes", use["bytes"] + len(data), settings.quota_bytes, hint)
        src_tmp = artifacts.temporary_path(pid, "source")
        faces_tmp = artifacts.temporary_path(pid, "faces.json")
        try:
            with open(src_tmp, "wb") as f:
                f.write(data)
            summary = in_child(parsing.parse_upload,
                               source_of(str(src_tmp), fmt, units, filename or pid),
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

    def over_quota(what: str, used: int, limit: int, hint: str,
                   retry_after: int | None = None) -> ApiProblem:
        if retry_after is None:  # frees up only by deletes, or at the next retention sweep
            retry_after = int(min(settings.retention_sweep_seconds, 3600)) \
                if settings.retention_days else 3600
        return ApiProblem(429, "quota-exceeded", f"Your API key is at its quota of {limit} "
                          f"{what.replace('_', ' ')} (this request would make it {used}); "
                          f"{hint}, or ask the operator to raise VISPLAN_QUOTA_{what.upper()}.",
                          kind="quota_exceeded", quota=what, limit=limit,
                          headers={"Retry-After": str(max(1, retry_after))})

    @v1.delete("/parts/{part_id}", status_code=204, response_class=Response, tags=["parts"],
               summary="Delete a part", responses=problem_responses(404, 409))
    def delete_part(part_id: str, owner: Owner) -> Response:
        """Delete the part and its files. 409 while a queued or running plan uses it (as its
        part or an occluder); finished plans of the part keep their results."""
        outcome, users = store.delete_part(part_id, owner)
        if outcome == "missing":
            raise _not_found("part", part_id, "Upload it with POST /v1/parts.")
        if outcome == "in_use":
            raise ApiProblem(409, "part-in-use", f"Part {part_id} is used by plan(s) "
                             f"{', '.join(users)}, which are queued or running; cancel them "
                             f"(POST /v1/plans/{{id}}/cancel) or wait until they finish.",
                             kind="part_in_use", plans=users)
        artifacts.remove_subject(part_id)
        return Response(status_code=204)

    def owned_part(part_id: str, owner: str) -> PartRecord:
        rec = store.get_part(part_id, owner)
        if rec is None:
            raise _not_found("part", part_id, "Upload it with POST /v1/parts.")
        return rec

    @v1.get("/parts/{part_id}", response_model=PartInfo, tags=["parts"],
            summary="Describe a part", responses=problem_responses(404))
    def get_part(part_id: str, owner: Owner) -> PartInfo:
        """Digest, counts, bounds and links of an uploaded part."""
        return _part_info(owned_part(part_id, owner))

    @v1.get("/parts/{part_id}/faces", response_model=FacePage, tags=["parts"],
            summary="List a part's planar faces", responses=problem_responses(404))
    def get_faces(part_id: str, owner: Owner,
                  limit: Annotated[int, Query(ge=1, le=1000)] = 100,
                  cursor: Annotated[Optional[str], Query(max_length=200)] = None) -> FacePage:
        """The planar faces (id, normal, area, centroid, loop count), one page at a time."""
        owned_part(part_id, owner)
        offset = _decode_cursor(cursor, "o") if cursor else 0
        raw = artifacts.read(part_id, "faces.json")
        if raw is None:
            raise ApiProblem(404, "not-found", f"The face list of part {part_id!r} is missing; "
                             f"upload the part again.", kind="missing_artifact")
        faces = json.loads(raw)
        page = faces[offset:offset + limit]
        nxt = _encode_cursor({"o": offset + limit}) if offset + limit < len(faces) else None
        return FacePage(items=[FaceInfo(**f) for f in page], total=len(faces), next_cursor=nxt)

    def produce(subject: str, name: str, media_type: str, func: Any, *args: Any) -> None:
        """Have ``func(*args, out_path)`` write artifact (subject, name) in a child process."""
        tmp = artifacts.temporary_path(subject, name)
        try:
            info = in_child(func, *args, str(tmp))
            artifacts.adopt(subject, name, tmp, media_type, info["size"], info["sha256"])
        finally:
            artifacts.discard(tmp)

    # application/octet-stream as well: client generators that know no model/* or image/*
    # type keep the download as bytes instead of dropping the response
    binary = {"schema": {"type": "string", "format": "binary"}}
    glb_response = {200: {"description": "Binary glTF 2.0 (metres, Y-up); served as "
                                         "model/gltf-binary.",
                          "content": {GLB_MEDIA_TYPE: binary,
                                      "application/octet-stream": binary}}}

    @v1.get("/parts/{part_id}/mesh.glb", tags=["parts"], summary="The part as glTF",
            response_class=Response, responses={**glb_response, **problem_responses(404)})
    def get_part_glb(part_id: str, owner: Owner) -> Response:
        """The part mesh as binary glTF, converted to metres and Y-up; every vertex carries
        the planar face id of its triangles (attribute ``_FACE_ID``), so a picked triangle
        names its face."""
        owned_part(part_id, owner)
        found = artifacts.get(part_id, planning.PART_GLB_ARTIFACT)
        if found is None:
            produce(part_id, planning.PART_GLB_ARTIFACT, GLB_MEDIA_TYPE, parsing.part_glb,
                    stored_source(part_id))
            found = artifacts.get(part_id, planning.PART_GLB_ARTIFACT)
            if found is None:  # pragma: no cover - deleted in between
                raise ApiProblem(404, "not-found", f"The GLB of part {part_id} vanished; "
                                 f"retry.", kind="missing_artifact")
        return FileResponse(found[1], media_type=GLB_MEDIA_TYPE, filename=f"{part_id}.glb")

    # -- plans -----------------------------------------------------------------------------
    plan_examples = {
        "face": {"summary": "Target a planar face by id", "value": {
            "part_id": "prt_5b0c2f7e1e8a4c1d9f3a2b10", "target": {"face_id": 3}}},
        "polygon": {"summary": "Target a polygon with a hole, in a given workspace", "value": {
            "part_id": "prt_5b0c2f7e1e8a4c1d9f3a2b10",
            "target": {"polygon": [[0, 0, 10], [20, 0, 10], [20, 20, 10], [0, 20, 10]],
                       "holes": [[[5, 5, 10], [5, 15, 10], [15, 15, 10], [15, 5, 10]]]},
            "workspace": {"min": [-100, -100, 10], "max": [120, 120, 200]},
            "prune_depth": None, "occluder_part_ids": []}},
    }

    def validate_plan(body: PlanRequest, owner: str) -> None:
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
            bad = in_child(parsing.validate_request, doc)
        if bad is not None:
            raise ApiProblem(422, f"invalid-{bad['what']}",
                             f"Invalid {bad['what']}: {bad['message']}", kind=bad["kind"])

    @v1.post("/plans", status_code=202, response_model=PlanStatus, tags=["plans"],
             summary="Submit a plan job",
             responses={202: {"description": "Queued (or the job this Idempotency-Key made). "
                                             "Poll the Location.",
                              "headers": {"Location": {"schema": {"type": "string"}},
                                          "Retry-After": {"schema": {"type": "integer"}}}},
                        **problem_responses(400, 413, 429)})
    def submit_plan(
        body: Annotated[PlanRequest, Body(openapi_examples=plan_examples)], owner: Owner,
        idempotency_key: Annotated[Optional[str], Header(
            alias="Idempotency-Key", max_length=255,
            description="Retry-safe submission: the same key and body give the same job.")] = None,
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
                raise _idem_conflict(key)
        if job is None:
            if settings.quota_live_jobs:
                live = store.usage(owner)["live_jobs"]
                if live >= settings.quota_live_jobs:
                    raise over_quota("live_jobs", live + 1, settings.quota_live_jobs,
                                     "wait until some of your queued or running plans finish "
                                     "or cancel them", retry_after=5)
            validate_plan(body, owner)
            try:
                job, created = store.create_job(NewJob(owner=owner, part_id=body.part_id,
                                                       request=doc, request_hash=digest,
                                                       idempotency_key=key))
            except IdempotencyConflict:
                raise _idem_conflict(key or "") from None
            if created:
                executor.notify()
        content = plan_status(job).model_dump(mode="json")
        return JSONResponse(content, status_code=202,
                            headers={"Location": f"/v1/plans/{job.id}", "Retry-After": "1"})

    def _idem_conflict(key: str) -> ApiProblem:
        return ApiProblem(422, "idempotency-key-reused", f"Idempotency-Key {key!r} was already "
                          f"used with a different request body. Use a new key for a new "
                          f"request, or resend the original body.", kind="idempotency_conflict")

    def owned_job(plan_id: str, owner: str) -> JobRecord:
        job = store.get_job(plan_id, owner)
        if job is None:
            raise _not_found("plan", plan_id, "List your plans with GET /v1/plans.")
        return job

    @v1.get("/plans", response_model=PlanPage, tags=["plans"], summary="List plans")
    def list_plans(owner: Owner,
                   status: Annotated[Optional[list[PlanState]], Query(
                       description="Only these states (repeat the parameter for several).")] = None,
                   limit: Annotated[int, Query(ge=1, le=200)] = 50,
                   cursor: Annotated[Optional[str], Query(max_length=200)] = None) -> PlanPage:
        """Your plans, newest first, one page at a time."""
        before = _decode_cursor(cursor, "s") if cursor else None
        states = [s.value for s in status] if status else []
        jobs = store.list_jobs(owner, states, before, limit + 1)
        nxt = _encode_cursor({"s": jobs[limit - 1].seq}) if len(jobs) > limit else None
        return PlanPage(items=[plan_status(j) for j in jobs[:limit]], next_cursor=nxt)

    @v1.get("/plans/{plan_id}", response_model=PlanStatus, tags=["plans"],
            summary="Status of a plan", responses=problem_responses(404))
    def get_plan(plan_id: str, owner: Owner, response: Response) -> PlanStatus:
        """State, progress (fraction and stage), timings, error and links."""
        job = owned_job(plan_id, owner)
        if not job.final:
            response.headers["Retry-After"] = "1"
        return plan_status(job)

    @v1.post("/plans/{plan_id}/cancel", status_code=202, response_model=PlanStatus,
             tags=["plans"], summary="Cancel a plan", responses=problem_responses(404, 409))
    def cancel_plan(plan_id: str, owner: Owner) -> PlanStatus:
        """Cancel a queued or running plan (a running job's worker process is stopped).
        Canceling a canceled plan is a no-op; a finished one answers 409."""
        before = owned_job(plan_id, owner)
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

    @v1.delete("/plans/{plan_id}", status_code=204, response_class=Response, tags=["plans"],
               summary="Delete a plan", responses=problem_responses(404, 409))
    def delete_plan(plan_id: str, owner: Owner) -> Response:
        """Delete a finished (succeeded, failed or canceled) plan and its files (result, GLB,
        images). 409 while it is queued or running: cancel it first."""
        outcome, status = store.delete_job(plan_id, owner)
        if outcome == "missing":
            raise _not_found("plan", plan_id, "List your plans with GET /v1/plans.")
        if outcome == "in_use":
            raise ApiProblem(409, "plan-active", f"Plan {plan_id} is {status}; cancel it "
                             f"(POST /v1/plans/{plan_id}/cancel) before deleting it.",
                             kind="plan_active")
        artifacts.remove_subject(plan_id)
        return Response(status_code=204)

    def succeeded_job(plan_id: str, owner: str) -> JobRecord:
        job = owned_job(plan_id, owner)
        if job.status == SUCCEEDED:
            return job
        if job.status in FINAL_STATUSES:
            why = f": {job.error}" if job.error else ""
            raise ApiProblem(409, "no-result", f"Plan {plan_id} {job.status}{why}; it has no "
                             f"result.", kind=f"plan_{job.status}")
        raise ApiProblem(409, "not-ready", f"Plan {plan_id} is {job.status} "
                         f"({job.fraction:.0%}, {job.stage}); poll GET /v1/plans/{plan_id} "
                         f"until it succeeded.", kind="not_ready", headers={"Retry-After": "1"})

    @v1.get("/plans/{plan_id}/result", response_model=PlanResult, tags=["plans"],
            summary="Result of a plan", responses=problem_responses(404, 409))
    def get_result(plan_id: str, owner: Owner) -> PlanResult:
        """Regions with volumes and components, stats, warnings and the planner summary."""
        succeeded_job(plan_id, owner)
        raw = artifacts.read(plan_id, "result.json")
        if raw is None:
            raise ApiProblem(404, "not-found", f"The result file of plan {plan_id} is missing "
                             f"from the data folder; submit the plan again.",
                             kind="missing_artifact")
        return PlanResult.model_validate_json(raw)

    @v1.get("/plans/{plan_id}/regions.glb", tags=["plans"], summary="Regions as glTF",
            response_class=Response, responses={**glb_response, **problem_responses(404, 409)})
    def get_regions_glb(plan_id: str, owner: Owner) -> Response:
        """Part, target, viewing and occluded regions as separate translucent meshes (named
        nodes, metadata in extras), in metres and Y-up."""
        succeeded_job(plan_id, owner)
        found = artifacts.get(plan_id, "regions.glb")
        if found is None:
            raise ApiProblem(404, "not-found", f"The GLB of plan {plan_id} is missing from the "
                             f"data folder; submit the plan again.", kind="missing_artifact")
        return FileResponse(found[1], media_type=GLB_MEDIA_TYPE, filename=f"{plan_id}.glb")

    # -- viewpoints ---------------------------------------------------------------------------
    png_response = {200: {"description": "PNG at the camera's resolution; served as "
                                         "image/png.",
                          "content": {"image/png": binary, "application/octet-stream": binary}}}

    def plan_viewpoints_doc(plan_id: str, owner: str) -> tuple[JobRecord, dict[str, Any]]:
        """The succeeded job and its result document, which must have viewpoints (409 if
        the request asked for none)."""
        job = succeeded_job(plan_id, owner)
        raw = artifacts.read(plan_id, "result.json")
        if raw is None:
            raise ApiProblem(404, "not-found", f"The result file of plan {plan_id} is missing "
                             f"from the data folder; submit the plan again.",
                             kind="missing_artifact")
        doc = json.loads(raw)
        if doc.get("viewpoints") is None:
            raise ApiProblem(409, "no-viewpoints", f"Plan {plan_id} was submitted without "
                             f"viewpoints; submit it again with a 'camera' (or "
                             f"\"viewpoints\": true) in the request.", kind="no_viewpoints")
        return job, doc

    @v1.get("/plans/{plan_id}/viewpoints/{viewpoint_id}/image.png", tags=["viewpoints"],
            summary="Synthetic camera image from a viewpoint", response_class=Response,
            responses={**png_response, **problem_responses(404, 409)})
    def get_viewpoint_image(plan_id: str, viewpoint_id: str, owner: Owner) -> Response:
        """What the plan's camera sees from the viewpoint (part shaded, target in its own
        colour), rendered on first request and kept."""
        job, doc = plan_viewpoints_doc(plan_id, owner)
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
                produce(plan_id, name, "image/png", parsing.render_view,
                        stored_source(req["part_id"]),
                        [stored_source(p) for p in req.get("occluder_part_ids") or ()],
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

    # -- robots (issue 6) ----------------------------------------------------------------------
    def robot_problem(e: Exception) -> ApiProblem:
        extra: dict[str, Any] = {}
        for attr in ("reason", "joint"):
            if getattr(e, attr, None) is not None:
                extra[attr] = getattr(e, attr)
        return ApiProblem(422, str(getattr(e, "kind", None) or "invalid").replace("_", "-"),
                          str(e), kind=getattr(e, "kind", None), **extra)

    @v1.get("/robots", response_model=RobotList, tags=["robots"], summary="Robot descriptions")
    def list_robots(owner: Owner) -> RobotList:
        """The robots this server can program (joints, limits, speeds, flange and gripper
        frames, home), as their description files say. Metres, radians, seconds."""
        from service import robotics

        return RobotList.model_validate({"items": robotics.robots()})

    @v1.post("/calibrations/hand-eye", response_model=HandEyeResponse, tags=["robots"],
             summary="Hand-eye calibration", responses=problem_responses(400, 413))
    def hand_eye(body: HandEyeRequest, owner: Owner) -> HandEyeResponse:
        """camera2gripper from pose pairs (OpenCV calibrateHandEye, Tsai-Lenz by default),
        with residuals. Degenerate motion (fewer than 3 poses, pure translations, parallel
        rotation axes) is a 422 problem whose ``reason`` says which."""
        from planner.errors import VisplanError
        from service import robotics

        try:
            out = robotics.hand_eye(body.model_dump(mode="json")["pairs"], body.method)
        except VisplanError as e:
            raise robot_problem(e) from None
        return HandEyeResponse.model_validate(out)

    @v1.post("/localizations", response_model=LocalizationResponse, tags=["robots"],
             summary="Object localization", responses=problem_responses(400, 413))
    def localize(body: LocalizationRequest, owner: Owner) -> LocalizationResponse:
        """object2camera by PnP from feature correspondences (planar ambiguity handled); with
        gripper2world and camera2gripper also object2world = gripper2world . camera2gripper .
        object2camera (equation 4)."""
        from planner.errors import VisplanError
        from service import robotics

        try:
            out = robotics.localize(body.model_dump(mode="json"))
        except VisplanError as e:
            raise robot_problem(e) from None
        return LocalizationResponse.model_validate(out)

    def parse_matrix(value: Optional[str], name: str) -> Optional[list[list[float]]]:
        if value is None or not value.strip():
            return None
        try:
            nums = [float(x) for x in value.replace(";", ",").split(",")]
            if len(nums) != 16 or not all(abs(x) < 1e9 for x in nums):
                raise ValueError
        except ValueError:
            # the same problem type as a matrix the robot adapter refuses (TransformError)
            raise ApiProblem(422, "bad-transform", f"{name} must be 16 comma-separated "
                             f"finite numbers (a 4 x 4 matrix, row by row, metres).",
                             kind="bad_transform") from None
        return [nums[i:i + 4] for i in range(0, 16, 4)]

    matrix_doc = ("4 x 4 matrix as 16 comma-separated numbers, row by row (metres). "
                  "Default: ")

    @v1.get("/plans/{plan_id}/robot-program", response_model=RobotProgram, tags=["robots"],
            summary="Joint program for a plan's viewpoints", responses=problem_responses(404, 409))
    def get_robot_program(
        plan_id: str, owner: Owner,
        robot: Annotated[str, Query(max_length=64, description="Robot name (GET /v1/robots).")] = "crr",
        object2world: Annotated[Optional[str], Query(max_length=1000, description=matrix_doc +
            "the simulated cell's part placement, rotated 20 deg about z at (0.5, 0.35, 0) m.")] = None,
        camera2gripper: Annotated[Optional[str], Query(max_length=1000, description=matrix_doc +
            "the simulated cell's camera mount (robot_adapter.calibration.DEFAULT_CAMERA2GRIPPER)."
            )] = None,
        approach_distance: Annotated[float, Query(ge=0.0, le=0.5, description=
            "Approach and retreat stand-off along the line of sight (m).")] = 0.05,
        planning_scene: Annotated[bool, Query(description=
            "Add the part and occluders as moveit_msgs/msg/CollisionObject (planning_scene).")
            ] = True,
    ) -> RobotProgram:
        """A joint program visiting every reachable viewpoint of the plan from the robot's
        home: approach, view (0.5 s dwell), retreat; the camera's free roll about its optical
        axis is searched. Per ros2_control controller (arm; gripper apart) the body is exactly
        a ROS 2 trajectory_msgs/msg/JointTrajectory (header, joint_names, points with
        positions, velocities, accelerations, effort, time_from_start), with the waypoints,
        views, frames and units beside it. Each viewpoint is reported reachable (joints, roll) or not (the failing
        joint, its needed value and limits). Viewpoint poses are scaled from part units to
        metres."""
        from robot_adapter import available_robots

        if robot not in available_robots():
            raise _not_found("robot", robot, f"Known robots: {', '.join(available_robots())} "
                             f"(GET /v1/robots).")
        o2w = parse_matrix(object2world, "object2world")
        c2g = parse_matrix(camera2gripper, "camera2gripper")
        job, doc = plan_viewpoints_doc(plan_id, owner)
        # the moves are checked against the part's mesh, which is read in a child process
        # (service.isolation) like every mesh read for a request
        res = in_child(parsing.robot_program, stored_source(job.request["part_id"]),
                       [stored_source(p) for p in job.request.get("occluder_part_ids") or ()],
                       robot, doc["viewpoints"], doc.get("units"), o2w, c2g, approach_distance,
                       planning_scene)
        if "error" in res:
            err = res["error"]
            raise ApiProblem(422, str(err["kind"] or "invalid").replace("_", "-"), err["message"],
                             kind=err["kind"], **{k: err[k] for k in ("reason", "joint") if err[k] is not None})
        out = res["program"]
        out["plan_id"] = plan_id
        return RobotProgram.model_validate(out)

    app.include_router(v1)
    app.include_router(robot_files.router(Owner))  # GET /v1/robots/{name}/urdf and /srdf
    app.include_router(events_router(_owner))  # GET /v1/plans/{id}/events (issue 15)

    # -- operations --------------------------------------------------------------------------
    @app.get("/healthz", response_model=Health, tags=["operations"], summary="Liveness")
    def healthz() -> Health:
        """The process answers."""
        return Health(status="ok")

    @app.get("/readyz", response_model=Health, tags=["operations"], summary="Readiness",
             responses=problem_responses(503))
    def readyz() -> Health:
        """The store answers and the job supervisor runs with live workers."""
        checks: dict[str, str] = {}
        try:
            store.ping()
            checks["store"] = "ok"
        except Exception as e:
            raise ApiProblem(503, "not-ready", f"The job store is unreachable: "
                             f"{type(e).__name__}: {e}", kind="store_down") from None
        ok, why = executor.health()
        if not ok:
            raise ApiProblem(503, "not-ready", f"Not ready: {why}.", kind="executor_down",
                             headers={"Retry-After": "2"})
        checks["executor"] = why
        return Health(status="ok", checks=checks)

    @app.get("/metrics", tags=["operations"], summary="Prometheus metrics",
             response_class=Response,
             responses={200: {"description": "Prometheus text format.",
                              "content": {"text/plain": {"schema": {"type": "string"}}}},
                        **problem_responses(401)})
    def metrics_endpoint(
            creds: Annotated[Optional[HTTPAuthorizationCredentials], Depends(_metrics_bearer)],
    ) -> Response:
        """Jobs by state, queue depth, job durations, worker losses, HTTP latency. When the
        server has VISPLAN_METRICS_KEY set, send it as 'Authorization: Bearer <key>'."""
        if settings.metrics_key:
            given = creds.credentials.encode() if creds is not None else b""
            if not hmac.compare_digest(settings.metrics_key.encode(), given):
                raise ApiProblem(401, "unauthorized", "The metrics need the operator's metrics "
                                 "key (VISPLAN_METRICS_KEY) as 'Authorization: Bearer <key>'; "
                                 "API keys do not open them.",
                                 headers={"WWW-Authenticate": 'Bearer realm="visplan-metrics"'},
                                 kind="missing_api_key" if creds is None else "invalid_api_key")
        return Response(generate_latest(metrics.registry), media_type=CONTENT_TYPE_LATEST)

    def openapi() -> dict[str, Any]:
        if app.openapi_schema:
            return app.openapi_schema
        schema = get_openapi(title=app.title, version=app.version, description=app.description,
                             routes=app.routes)
        comps = schema.setdefault("components", {}).setdefault("schemas", {})
        comps["Problem"] = Problem.model_json_schema(ref_template="#/components/schemas/{model}")
        comps.pop("HTTPValidationError", None)
        comps.pop("ValidationError", None)
        for path_item in schema.get("paths", {}).values():
            for op in path_item.values():
                for code, resp in op.get("responses", {}).items():
                    if str(code)[0] in "45":
                        resp["content"] = {PROBLEM_MEDIA_TYPE: {
                            "schema": {"$ref": "#/components/schemas/Problem"}}}
        part_links = {name: {"operationId": op, "parameters": {"part_id": "$response.body#/id"}}
                      for name, op in (("GetPart", "get_part"), ("ListFaces", "get_faces"),
                                       ("GetPartMesh", "get_part_glb"))}
        plan_links = {name: {"operationId": op, "parameters": {"plan_id": "$response.body#/id"}}
                      for name, op in (("GetPlan", "get_plan"), ("CancelPlan", "cancel_plan"),
                                       ("GetResult", "get_result"),
                                       ("GetRegionsGlb", "get_regions_glb"))}
        paths = schema.get("paths", {})
        for code in ("200", "201"):
            paths["/v1/parts"]["post"]["responses"][code]["links"] = part_links
        paths["/v1/plans"]["post"]["responses"]["202"]["links"] = plan_links
        for path, op in (("/v1/plans/{plan_id}", "get"), ("/v1/plans/{plan_id}/cancel", "post")):
            paths[path][op]["responses"]["200" if op == "get" else "202"]["links"] = {
                k: v for k, v in plan_links.items() if k != "GetPlan" or op == "post"}
        # the document describes this server: with no API keys (or no metrics key) nothing
        # needs credentials, so no operation declares a security requirement
        comps_root = schema.get("components", {})
        schemes = comps_root.get("securitySchemes", {})
        drop = set()
        if not settings.api_keys:
            drop.add("HTTPBearer")
        if not settings.metrics_key:
            drop.add("MetricsKey")
        for path_item in schema.get("paths", {}).values():
            for op in path_item.values():
                if "security" in op:
                    op["security"] = [req for req in op["security"]
                                      if not (set(req) & drop)]
                    if not op["security"]:
                        del op["security"]
        for name in drop:
            schemes.pop(name, None)
        if not schemes:
            comps_root.pop("securitySchemes", None)
        app.openapi_schema = schema
        return schema

    app.openapi = openapi  # type: ignore[method-assign]
    return app
