"""The baseline apps of ``bench_service.py``: FastAPI with nothing behind it, one route per
call the benchmark loads (a status read and a submit), served by the same uvicorn settings as
``visplan serve``. ``python benchmarks/bare_app.py PORT async|sync``."""

from __future__ import annotations

import sys
from typing import Any

from fastapi import FastAPI


def make_app(kind: str) -> FastAPI:
    """A bare app whose handlers are ``async def`` (``kind="async"``) or plain ``def``."""
    app = FastAPI()
    doc = {"id": "pln_0", "status": "queued", "progress": {"fraction": 0.0, "stage": "queued"}}
    if kind == "async":
        @app.get("/v1/plans/{plan_id}")
        async def status_async(plan_id: str) -> dict[str, Any]:
            return {**doc, "id": plan_id}

        @app.post("/v1/plans", status_code=202)
        async def submit_async(body: dict[str, Any]) -> dict[str, Any]:
            return {**doc, "request": body}
    else:
        @app.get("/v1/plans/{plan_id}")
        def status_sync(plan_id: str) -> dict[str, Any]:
            return {**doc, "id": plan_id}

        @app.post("/v1/plans", status_code=202)
        def submit_sync(body: dict[str, Any]) -> dict[str, Any]:
            return {**doc, "request": body}
    return app


if __name__ == "__main__":
    import uvicorn

    port, kind = int(sys.argv[1]), sys.argv[2]
    uvicorn.run(make_app(kind), host="127.0.0.1", port=port, log_level="warning",
                access_log=False)
