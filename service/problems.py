"""RFC 9457 problem details: every error the API returns is ``application/problem+json``.

:class:`ApiProblem` is raised by the endpoints; :func:`install` registers handlers that turn
it, Starlette's HTTP errors (404 of unknown routes, 405), request validation errors (422)
and unexpected exceptions (500) into problem responses.
"""

from __future__ import annotations

import logging
import uuid
from http import HTTPStatus
from typing import Any, Mapping, Sequence

from fastapi import FastAPI, HTTPException, Request
from fastapi.encoders import jsonable_encoder
from fastapi.exceptions import RequestValidationError
from fastapi.responses import JSONResponse
from starlette.exceptions import HTTPException as StarletteHTTPException

from service.models import UNION_TAGS

log = logging.getLogger("visplan.service")

PROBLEM_MEDIA_TYPE = "application/problem+json"


def problem_type(code: str) -> str:
    """The ``type`` URI of a problem code."""
    return f"urn:visplan:problem:{code}"


class ProblemResponse(JSONResponse):
    """A JSON response with the problem media type."""

    media_type = PROBLEM_MEDIA_TYPE


class ApiProblem(HTTPException):
    """An error response: status, a problem code, and a detail that says what to do."""

    def __init__(self, status: int, code: str, detail: str, *, kind: str | None = None,
                 headers: Mapping[str, str] | None = None, **extra: Any) -> None:
        super().__init__(status_code=status, detail=detail, headers=dict(headers or {}))
        self.code = code
        self.kind = kind
        self.extra = extra


class PayloadTooLarge(ApiProblem):
    """A request body over the limit (raised while the body is being read)."""

    def __init__(self, limit: int) -> None:
        super().__init__(413, "too-large",
                         f"The request body is larger than the limit of {limit} bytes. Send a "
                         f"smaller file (decimate the mesh) or ask the operator to raise "
                         f"VISPLAN_MAX_UPLOAD_BYTES.", kind="too_large")


def problem(status: int, code: str, detail: str, instance: str | None = None, *,
            headers: Mapping[str, str] | None = None, **extra: Any) -> ProblemResponse:
    """Build a problem response."""
    try:
        title = HTTPStatus(status).phrase
    except ValueError:  # pragma: no cover - non-standard status
        title = "Error"
    body: dict[str, Any] = {"type": problem_type(code), "title": title, "status": status,
                            "detail": detail}
    if instance:
        body["instance"] = instance
    body.update({k: v for k, v in extra.items() if v is not None})
    return ProblemResponse(jsonable_encoder(body), status_code=status, headers=dict(headers or {}))


def api_problem_response(exc: ApiProblem, path: str) -> ProblemResponse:
    """The response of an :class:`ApiProblem` raised on a request for ``path`` (the handler
    :func:`install` registers, also used by ``service.api.fastpath``)."""
    return problem(exc.status_code, exc.code, str(exc.detail), path, headers=exc.headers,
                   kind=exc.kind, **exc.extra)


def field_path(loc: "Sequence[str | int]") -> str:
    """The field a validation error is about, as a user writes it: ``target.polygon[2][1]``
    for the loc ``("body", "target", "polygon", 2, 1)`` (the ``body``/``query`` prefix left
    out, list indices in brackets)."""
    parts = list(loc)
    if parts and parts[0] in ("body", "query", "path", "header"):
        parts = parts[1:]
    out = ""
    for p in parts:
        if isinstance(p, int) or (isinstance(p, str) and p.isdigit()):
            out += f"[{p}]"
        else:
            out += f".{p}" if out else str(p)
    return out


_DEFAULT_DETAILS = {
    404: "There is no such resource. The API lives under /v1; see /docs or /openapi.json.",
    405: "This method is not allowed on this resource; the Allow header lists the ones that are.",
}


def http_problem_response(exc: StarletteHTTPException, path: str) -> ProblemResponse:
    """The response of an HTTP error raised on a request for ``path``: an
    :class:`ApiProblem`'s own, or Starlette's 404/405/400 with a detail that says what to do
    (the handler :func:`install` registers, also used by ``service.api.fastpath``)."""
    if isinstance(exc, ApiProblem):
        return api_problem_response(exc, path)
    status = exc.status_code
    detail = exc.detail if isinstance(exc.detail, str) else str(exc.detail)
    generic = HTTPStatus(status).phrase if status in HTTPStatus._value2member_map_ else ""
    if not detail or detail == generic:
        detail = _DEFAULT_DETAILS.get(status, detail or "Request failed.")
    elif status == 400 and detail == "There was an error parsing the body":
        detail = ("The request body could not be parsed: send UTF-8 JSON with "
                  "Content-Type: application/json (or, for uploads, a well-formed "
                  "multipart/form-data body).")
    code = {404: "not-found", 405: "method-not-allowed", 400: "bad-request"}.get(
        status, f"http-{status}")
    return problem(status, code, detail, path, headers=exc.headers)


def install(app: FastAPI) -> None:
    """Register the problem+json exception handlers on ``app``."""

    async def http_error(request: Request, exc: Exception) -> ProblemResponse:
        assert isinstance(exc, StarletteHTTPException)
        return http_problem_response(exc, request.url.path)

    async def validation_error(request: Request, exc: Exception) -> ProblemResponse:
        assert isinstance(exc, RequestValidationError)
        errors = []
        for e in exc.errors():
            loc = [p for p in e.get("loc", ()) if not (isinstance(p, str) and p in UNION_TAGS)]
            errors.append({"loc": [str(p) for p in loc], "field": field_path(loc),
                           "msg": str(e.get("msg", "")), "type": str(e.get("type", ""))})
        first = errors[0] if errors else {"field": "", "msg": "invalid request"}
        where = first["field"] or "request"
        more = f" (and {len(errors) - 1} more, see 'errors')" if len(errors) > 1 else ""
        msg = str(first["msg"])
        if msg.startswith("Input should be "):
            msg = "must be " + msg[len("Input should be "):]
        detail = f"Invalid {where}: {msg}{more}. Fix the request and send it again."
        return problem(422, "invalid-request", detail, request.url.path, errors=errors,
                       kind="invalid_request")

    async def unexpected(request: Request, exc: Exception) -> ProblemResponse:
        error_id = uuid.uuid4().hex[:12]
        log.exception("unhandled error %s on %s %s", error_id, request.method, request.url.path)
        return problem(500, "internal",
                       f"The server failed unexpectedly ({type(exc).__name__}); this is a bug, "
                       f"not your request. Retry later; if it persists report error id "
                       f"{error_id} to the operator.", request.url.path, error_id=error_id)

    app.add_exception_handler(StarletteHTTPException, http_error)
    app.add_exception_handler(RequestValidationError, validation_error)
    app.add_exception_handler(Exception, unexpected)


def problem_responses(*statuses: int) -> dict[int | str, dict[str, Any]]:
    """OpenAPI ``responses`` entries for the given error statuses (problem+json)."""
    out: dict[int | str, dict[str, Any]] = {}
    for s in statuses:
        out[s] = {"description": HTTPStatus(s).phrase,
                  "content": {PROBLEM_MEDIA_TYPE: {
                      "schema": {"$ref": "#/components/schemas/Problem"}}}}
    return out
