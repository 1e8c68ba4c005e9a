"""Operations: ``/healthz`` (liveness), ``/readyz`` (readiness), ``/metrics`` (Prometheus)."""

import hmac
from typing import Annotated, Optional

from fastapi import APIRouter, Depends, Response
from fastapi.security import HTTPAuthorizationCredentials
from prometheus_client import CONTENT_TYPE_LATEST, generate_latest

from service.api.deps import ExecutorDep, MetricsDep, SettingsDep, StoreDep, metrics_bearer
from service.models import Health
from service.problems import ApiProblem, problem_responses

router = APIRouter()


@router.get("/healthz", response_model=Health, tags=["operations"], summary="Liveness")
def healthz() -> Health:
    """The process answers."""
    return Health(status="ok")


@router.get("/readyz", response_model=Health, tags=["operations"], summary="Readiness",
            responses=problem_responses(503))
def readyz(store: StoreDep, executor: ExecutorDep) -> Health:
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


@router.get("/metrics", tags=["operations"], summary="Prometheus metrics",
            response_class=Response,
            responses={200: {"description": "Prometheus text format.",
                             "content": {"text/plain": {"schema": {"type": "string"}}}},
                       **problem_responses(401)})
def metrics_endpoint(
        creds: Annotated[Optional[HTTPAuthorizationCredentials], Depends(metrics_bearer)],
        settings: SettingsDep, metrics: MetricsDep,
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
