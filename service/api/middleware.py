"""ASGI middleware of the API: the request body limit and the HTTP latency metrics (which also
answer an unhandled error with a 500 problem)."""

import logging
import time
import uuid

from starlette.types import ASGIApp, Message, Receive, Scope, Send

from service.api.common import JSON_BODY_LIMIT
from service.metrics import Metrics
from service.problems import PayloadTooLarge, problem

log = logging.getLogger("visplan.api")
class BodyLimit:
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

        async def limited() -> Message:
            nonlocal seen
            message = await receive()
            if message["type"] == "http.request":
                seen += len(message.get("body", b""))
                if seen > limit:
                    raise PayloadTooLarge(limit)
            return message

        await self.app(scope, limited, send)


class HttpMetrics:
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

        async def send_(message: Message) -> None:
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
