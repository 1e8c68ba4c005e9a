"""Fast paths for the API's most frequent calls: a plan's status poll
(``GET /v1/plans/{plan_id}``) and a plan's submission (``POST /v1/plans``).

:class:`FastPath` is an ASGI middleware in front of the router. It answers these two calls
by calling the routes' own dependencies and response functions directly
(:func:`~service.api.deps.get_owner` with the :data:`~service.api.deps.bearer` credentials,
:func:`~service.api.deps.owned_plan`, :func:`~service.api.routes.plans.plan_status_response`,
:func:`~service.api.routes.plans.submit_plan_response`; problems by
:func:`~service.problems.http_problem_response`), without FastAPI's routing and dependency
solving, which took 60 % of a status request and a third of a submission. The answer is the
route's byte for byte (body, status, headers, problem+json 401, 404, 413, 422, 429); the
routes stay what OpenAPI documents, and the HTTP latency metric
(:class:`~service.api.middleware.HttpMetrics`, outside this middleware) labels the requests
with the same routes.

The routes answer whenever the fast path could differ from them: dependencies are
overridden (``app.dependency_overrides``, which only the router applies), the store is not a
SQLite one (the routes read other databases in the threadpool), the app is mounted under a
root path, a body size limit of Starlette's or FastAPI's OpenTelemetry instrumentation is in
play. A submission whose body FastAPI would not accept as it stands (no
``Content-Type: application/json``, not JSON, not a valid plan request, a repeated or
over-long Idempotency-Key) goes to the route with the body read so far, which answers its
400 or 422.
"""

import json
import re
from typing import Any, Optional

from fastapi import FastAPI
from fastapi.routing import APIRoute
from pydantic import ValidationError
from starlette.exceptions import HTTPException
from starlette.middleware.body_limit import MAX_BODY_SIZE_SCOPE_KEY
from starlette.requests import Request
from starlette.responses import Response
from starlette.types import ASGIApp, Message, Receive, Scope, Send

from service.api.deps import AppState, bearer, get_owner, owned_plan
from service.api.routes import plans
from service.models import PlanRequest
from service.problems import http_problem_response

#: the status route's path (its ``{plan_id}`` matches what Starlette's ``str`` parameter does)
_STATUS = re.compile(r"/v1/plans/([^/]+)")
_SUBMIT = "/v1/plans"
#: the Idempotency-Key header's ``max_length`` in the submit route
_MAX_KEY = 255


def plan_route(endpoint: Any) -> Optional[APIRoute]:
    """The route of ``endpoint`` in the plans router (what the router puts in
    ``scope["route"]``)."""
    for route in plans.router.routes:
        if isinstance(route, APIRoute) and route.endpoint is endpoint:
            return route
    return None  # pragma: no cover - the routes are defined in plans


class FastPath:
    """Answers ``GET /v1/plans/{plan_id}`` and ``POST /v1/plans`` without the router (see
    the module docstring); every other request goes on to ``app``."""

    def __init__(self, app: ASGIApp) -> None:
        self.app = app
        self.status_route = plan_route(plans.get_plan)
        self.submit_route = plan_route(plans.submit_plan)

    @staticmethod
    def _state(scope: Scope) -> Optional[AppState]:
        """The app's state when a fast path may answer ``scope``'s request, else None."""
        if scope.get("root_path") or scope.get("fastapi.telemetry") is not None \
                or MAX_BODY_SIZE_SCOPE_KEY in scope:
            return None
        app = scope.get("app")
        if not isinstance(app, FastAPI) or app.dependency_overrides:
            return None
        state: AppState = app.state.visplan
        if not getattr(state.store, "is_sqlite", False):
            return None
        return state

    async def __call__(self, scope: Scope, receive: Receive, send: Send) -> None:
        if scope["type"] == "http":
            method = scope["method"]
            if method == "GET" and self.status_route is not None:
                match = _STATUS.fullmatch(scope["path"])
                state = self._state(scope) if match else None
                if match and state is not None:
                    await self._status(match.group(1), state, scope, receive, send)
                    return
            elif method == "POST" and scope["path"] == _SUBMIT and self.submit_route:
                state = self._state(scope)
                if state is not None:
                    await self._submit(state, scope, receive, send)
                    return
        await self.app(scope, receive, send)

    async def _status(self, plan_id: str, state: AppState, scope: Scope, receive: Receive,
                      send: Send) -> None:
        """``GET /v1/plans/{plan_id}``, as :func:`service.api.routes.plans.get_plan`."""
        scope["route"] = self.status_route  # as the router sets it: the metric's label
        request = Request(scope, receive)
        response: Response
        try:
            # the route's dependencies, in the order FastAPI solves them (401 before 404)
            owner = await get_owner(state.settings, await bearer(request))
            response = plans.plan_status_response(owned_plan(plan_id, owner, state.store))
        except HTTPException as exc:
            response = http_problem_response(exc, request.url.path)
        await response(scope, receive, send)

    async def _submit(self, state: AppState, scope: Scope, receive: Receive,
                      send: Send) -> None:
        """``POST /v1/plans``, as :func:`service.api.routes.plans.submit_plan`."""
        request = Request(scope, receive)
        headers = request.headers
        keys = headers.getlist("idempotency-key")
        if headers.get("content-type") != "application/json" or len(keys) > 1 or (
                keys and len(keys[0]) > _MAX_KEY):
            await self.app(scope, receive, send)
            return
        scope["route"] = self.submit_route
        response: Response
        # FastAPI reads the body before it solves the dependencies: a body over the limit
        # is a 413 (BodyLimit raises it while reading) whatever the key
        try:
            raw = await request.body()
        except HTTPException as exc:
            await http_problem_response(exc, request.url.path)(scope, receive, send)
            return
        except Exception:  # as FastAPI answers it
            bad = HTTPException(status_code=400, detail="There was an error parsing the body")
            await http_problem_response(bad, request.url.path)(scope, receive, send)
            return
        try:
            body = PlanRequest.model_validate(json.loads(raw)) if raw else None
        except (ValueError, ValidationError):  # the route's 422 (JSONDecodeError: ValueError)
            body = None
        if body is None:
            scope.pop("route", None)
            await self.app(scope, _replay(raw, receive), send)
            return
        try:
            owner = await get_owner(state.settings, await bearer(request))
            response = await plans.submit_plan_response(
                body, owner, keys[0] if keys else None, settings=state.settings,
                store=state.store, executor=state.executor, isolator=state.isolator)
        except HTTPException as exc:
            response = http_problem_response(exc, request.url.path)
        await response(scope, receive, send)


def _replay(body: bytes, receive: Receive) -> Receive:
    """``receive`` with the request body already read given again first."""
    sent = False

    async def replay() -> Message:
        nonlocal sent
        if not sent:
            sent = True
            return {"type": "http.request", "body": body, "more_body": False}
        return await receive()

    return replay
