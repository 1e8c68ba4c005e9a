"""A fast path for the API's most frequent call, a plan's status poll
(``GET /v1/plans/{plan_id}``).

:class:`StatusFastPath` is an ASGI middleware in front of the router: it answers the poll by
calling the route's own dependencies and response function directly
(:func:`~service.api.deps.get_owner` with the :data:`~service.api.deps.bearer` credentials,
:func:`~service.api.deps.owned_plan`, :func:`~service.api.routes.plans.plan_status_response`,
problems by :func:`~service.problems.api_problem_response`), without FastAPI's routing and
dependency solving, which took 60 % of the request. The answer is the route's byte for byte
(body, status, headers, problem+json 401 and 404); the route stays what OpenAPI documents,
and the HTTP latency metric (:class:`~service.api.middleware.HttpMetrics`, outside this
middleware) labels the request with the same route.

The normal route answers whenever the fast path could differ from it: dependencies are
overridden (``app.dependency_overrides``, which only the router applies), the store is not a
SQLite one (the route reads other databases in the threadpool), the app is mounted under a
root path, or FastAPI's OpenTelemetry instrumentation follows the request.
"""

import re
from typing import Optional

from fastapi import FastAPI
from fastapi.routing import APIRoute
from starlette.requests import Request
from starlette.responses import Response
from starlette.types import ASGIApp, Receive, Scope, Send

from service.api.deps import AppState, bearer, get_owner, owned_plan
from service.api.routes import plans
from service.problems import ApiProblem, api_problem_response

#: the status route's path (its ``{plan_id}`` matches what Starlette's ``str`` parameter does)
_STATUS = re.compile(r"/v1/plans/([^/]+)")


def status_route() -> Optional[APIRoute]:
    """The route of ``GET /v1/plans/{plan_id}`` (what the router puts in ``scope["route"]``)."""
    for route in plans.router.routes:
        if isinstance(route, APIRoute) and route.endpoint is plans.get_plan:
            return route
    return None  # pragma: no cover - the route is defined in plans


class StatusFastPath:
    """Answers ``GET /v1/plans/{plan_id}`` without the router (see the module docstring);
    every other request goes on to ``app``."""

    def __init__(self, app: ASGIApp) -> None:
        self.app = app
        self.route = status_route()

    def _plan_id(self, scope: Scope) -> Optional[str]:
        """The plan id of a status poll the fast path can answer, else None."""
        if scope["type"] != "http" or scope["method"] != "GET" or self.route is None:
            return None
        match = _STATUS.fullmatch(scope["path"])
        if match is None or scope.get("root_path") or scope.get("fastapi.telemetry") is not None:
            return None
        app = scope.get("app")
        if not isinstance(app, FastAPI) or app.dependency_overrides:
            return None
        if not getattr(app.state.visplan.store, "is_sqlite", False):
            return None
        return match.group(1)

    async def __call__(self, scope: Scope, receive: Receive, send: Send) -> None:
        plan_id = self._plan_id(scope)
        if plan_id is None:
            await self.app(scope, receive, send)
            return
        scope["route"] = self.route  # as the router sets it: the metric's label
        state: AppState = scope["app"].state.visplan
        request = Request(scope, receive)
        response: Response
        try:
            # the route's dependencies, in the order FastAPI solves them (401 before 404)
            owner = await get_owner(state.settings, await bearer(request))
            response = plans.plan_status_response(owned_plan(plan_id, owner, state.store))
        except ApiProblem as exc:
            response = api_problem_response(exc, request.url.path)
        await response(scope, receive, send)
