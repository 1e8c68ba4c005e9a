"""The status poll's fast path (service.api.fastpath): ``GET /v1/plans/{plan_id}`` answered
in front of the router gives the route's response byte for byte (status, headers, body) for
queued, running, succeeded and failed plans, an unknown id, a coverage's id, another owner's
plan, and a missing or invalid API key; it records the same HTTP latency metric; and the
route answers instead whenever dependencies are overridden."""

from __future__ import annotations

import asyncio
import time
from pathlib import Path
from types import SimpleNamespace
from typing import Any, Awaitable, Callable

import httpx
import pytest

from service.api import common as api_common
from service.api import create_app, fastpath
from service.api.deps import get_owner, get_store
from service.config import Settings, key_owner
from service.store import COVERAGE, FAILED, SUCCEEDED, NewJob, SqlJobStore, new_job_id
from tests.service.helpers import part_record
from tests.service.test_service_deps import IdleExecutor

ALPHA, BETA = "key-alpha-0123456789", "key-beta-0123456789"


def _job(store: SqlJobStore, owner: str, part_id: str, kind: str = "plan") -> str:
    request: dict[str, Any] = {"part_id": part_id, "target": {"face_id": 1},
                               "workspace": {"min": [-5, -5, -5], "max": [5, 5, 5]}}
    if kind == COVERAGE:
        request = {"kind": COVERAGE, "part_id": part_id, "targets": [{"face_id": 1}]}
    job, _ = store.create_job(NewJob(owner=owner, part_id=part_id, request=request,
                                     request_hash="h", id=new_job_id(kind)))
    return job.id


def _fast_and_route(app: Any, store: SqlJobStore, calls: list[Any],
                    send: Callable[[httpx.AsyncClient, Any], Awaitable[httpx.Response]],
                    monkeypatch: pytest.MonkeyPatch) -> list[tuple[httpx.Response, httpx.Response, int]]:
    """Each call's response as the app gives it (the fast path, or the route it hands over
    to), then by the route (overrides set, so the fast path steps aside), and how many times
    the fast path answered the first (0 or 1); the fast path must not answer the second."""
    taken: list[int] = []
    real_owner = fastpath.get_owner

    async def counting_owner(*args: Any) -> str:
        taken.append(1)
        return await real_owner(*args)

    monkeypatch.setattr(fastpath, "get_owner", counting_owner)
    # the same clock for both answers: a live job's timings count up to now
    now = time.time()
    monkeypatch.setattr(api_common, "time", SimpleNamespace(time=lambda: now))
    out: list[tuple[httpx.Response, httpx.Response, int]] = []

    async def main() -> None:
        transport = httpx.ASGITransport(app=app)
        async with httpx.AsyncClient(transport=transport, base_url="http://t") as c:
            for call in calls:
                app.dependency_overrides.clear()
                before = len(taken)
                fast = await send(c, call)
                answered = len(taken) - before
                app.dependency_overrides[get_store] = lambda: store  # the same store
                normal = await send(c, call)
                assert len(taken) == before + answered, f"{call}: the fast path answered with overrides"
                out.append((fast, normal, answered))
            app.dependency_overrides.clear()

    asyncio.run(main())
    return out


def _responses(app: Any, store: SqlJobStore, requests: list[tuple[str, dict[str, str]]],
               monkeypatch: pytest.MonkeyPatch) -> list[tuple[httpx.Response, httpx.Response]]:
    """Each status request's response by the fast path, then by the route (overrides set)."""
    def send(c: httpx.AsyncClient, req: tuple[str, dict[str, str]]) -> Awaitable[httpx.Response]:
        return c.get(req[0], headers=req[1])

    out = []
    for (path, _), (fast, normal, answered) in zip(requests, _fast_and_route(app, store, requests, send,
                                                                              monkeypatch)):
        assert answered == 1, f"{path}: the fast path did not answer"
        out.append((fast, normal))
    return out


def _assert_same(fast: httpx.Response, normal: httpx.Response) -> None:
    assert fast.status_code == normal.status_code, (fast.text, normal.text)
    assert fast.headers.raw == normal.headers.raw
    assert fast.content == normal.content


def test_fast_path_answers_as_the_route_without_keys(tmp_path: Path,
                                                     monkeypatch: pytest.MonkeyPatch) -> None:
    settings = Settings(data_dir=tmp_path).resolved()
    store = SqlJobStore(settings.database_url)
    store.create_schema()
    part = part_record("")
    store.add_part(part)
    queued = _job(store, "", part.id)
    running = _job(store, "", part.id)
    succeeded = _job(store, "", part.id)
    failed = _job(store, "", part.id)
    for job_id in (running, succeeded, failed):
        assert store.claim(job_id, "w", 1) is not None
    store.set_progress(running, 1, 0.4, "planning")
    store.finish(succeeded, 1, SUCCEEDED, stats={"planner": {"regions": 0.25}})
    store.finish(failed, 1, FAILED, error_kind="invalid_target", error="no such face")
    coverage = _job(store, "", part.id, COVERAGE)
    other = _job(store, "someone-else", part.id)
    app = create_app(settings, store=store, executor=IdleExecutor())
    paths = [f"/v1/plans/{j}" for j in (queued, running, succeeded, failed, coverage, other)]
    paths += ["/v1/plans/pln_unknown", "/v1/plans/pln%20odd?x=1", f"/v1/plans/{queued}?a=b"]
    pairs = _responses(app, store, [(p, {}) for p in paths], monkeypatch)
    for fast, normal in pairs:
        _assert_same(fast, normal)
    by_path = dict(zip(paths, (f for f, _ in pairs)))
    assert {by_path[f"/v1/plans/{j}"].json()["status"] for j in (queued, running, succeeded,
                                                                   failed)} == {
        "queued", "running", "succeeded", "failed"}
    assert by_path[f"/v1/plans/{queued}"].headers["Retry-After"] == "1"
    assert "retry-after" not in by_path[f"/v1/plans/{succeeded}"].headers
    for p in (f"/v1/plans/{coverage}", f"/v1/plans/{other}", "/v1/plans/pln_unknown"):
        assert by_path[p].status_code == 404
        assert by_path[p].headers["content-type"] == "application/problem+json"
        assert by_path[p].json()["kind"] == "unknown_plan"
    # the HTTP latency metric counts both answers under the route's template
    metrics = app.state.visplan.metrics
    for status, n in (("200", 5 * 2), ("404", 4 * 2)):
        assert metrics.registry.get_sample_value(
            "visplan_http_request_duration_seconds_count",
            {"method": "GET", "route": "/v1/plans/{plan_id}", "status": status}) == n
    store.dispose()


def test_fast_path_answers_as_the_route_with_keys(tmp_path: Path,
                                                  monkeypatch: pytest.MonkeyPatch) -> None:
    settings = Settings(data_dir=tmp_path, api_keys=(ALPHA, BETA)).resolved()
    store = SqlJobStore(settings.database_url)
    store.create_schema()
    alpha = key_owner(ALPHA)
    part = part_record(alpha)
    store.add_part(part)
    mine = _job(store, alpha, part.id)
    assert store.claim(mine, "w", 1) is not None
    store.finish(mine, 1, SUCCEEDED, stats={})
    live = _job(store, alpha, part.id)
    app = create_app(settings, store=store, executor=IdleExecutor())
    requests = [
        (f"/v1/plans/{mine}", {"Authorization": f"Bearer {ALPHA}"}),
        (f"/v1/plans/{live}", {"Authorization": f"bearer {ALPHA}"}),
        (f"/v1/plans/{mine}", {"Authorization": f"Bearer {BETA}"}),  # another owner's: 404
        (f"/v1/plans/{mine}", {}),  # missing key: 401
        (f"/v1/plans/{mine}", {"Authorization": "Bearer not-a-key"}),  # invalid key: 401
        (f"/v1/plans/{mine}", {"Authorization": f"Basic {ALPHA}"}),  # not a bearer: 401
        ("/v1/plans/pln_unknown", {}),  # 401 before 404
    ]
    pairs = _responses(app, store, requests, monkeypatch)
    for fast, normal in pairs:
        _assert_same(fast, normal)
    statuses = [f.status_code for f, _ in pairs]
    assert statuses == [200, 200, 404, 401, 401, 401, 401]
    assert [f.json()["kind"] for f, _ in pairs[3:]] == [
        "missing_api_key", "invalid_api_key", "missing_api_key", "missing_api_key"]
    assert pairs[3][0].headers["WWW-Authenticate"] == 'Bearer realm="visplan"'
    store.dispose()


def test_overrides_reach_the_status_route(tmp_path: Path) -> None:
    """With get_owner overridden, the status poll sees the override (the route answers)."""
    settings = Settings(data_dir=tmp_path).resolved()
    store = SqlJobStore(settings.database_url)
    store.create_schema()
    part = part_record("key_someone_else")
    store.add_part(part)
    theirs = _job(store, "key_someone_else", part.id)
    app = create_app(settings, store=store, executor=IdleExecutor())

    async def main() -> None:
        transport = httpx.ASGITransport(app=app)
        async with httpx.AsyncClient(transport=transport, base_url="http://t") as c:
            assert (await c.get(f"/v1/plans/{theirs}")).status_code == 404
            app.dependency_overrides[get_owner] = lambda: "key_someone_else"
            r = await c.get(f"/v1/plans/{theirs}")
            assert r.status_code == 200 and r.json()["id"] == theirs
            app.dependency_overrides.clear()
            assert (await c.get(f"/v1/plans/{theirs}")).status_code == 404

    asyncio.run(main())
    store.dispose()


def _submit_pairs(app: Any, store: SqlJobStore, cases: list[dict[str, Any]],
                  monkeypatch: pytest.MonkeyPatch) -> list[tuple[httpx.Response, httpx.Response,
                                                               bool]]:
    """Each submission by the fast path (or the route it hands over to), then by the route
    (overrides set); and whether the fast path answered the first."""
    def send(c: httpx.AsyncClient, case: dict[str, Any]) -> Awaitable[httpx.Response]:
        return c.post("/v1/plans", **case)

    return [(fast, normal, answered == 1)
            for fast, normal, answered in _fast_and_route(app, store, cases, send, monkeypatch)]


def _body(part_id: str, **extra: Any) -> dict[str, Any]:
    return {"part_id": part_id, "target": {"face_id": 1},
            "workspace": {"min": [-5, -5, -5], "max": [5, 5, 5]}, **extra}


def test_submit_fast_path_answers_as_the_route(tmp_path: Path,
                                               monkeypatch: pytest.MonkeyPatch) -> None:
    """POST /v1/plans: an idempotent resubmission, the 422s of the service's own checks
    (unknown part, face, workspace, a key reused with another body) and the 429 of
    the live-jobs quota come from the fast path; bodies FastAPI itself refuses go to the
    route; every answer is the route's byte for byte."""
    settings = Settings(data_dir=tmp_path, quota_live_jobs=20).resolved()
    store = SqlJobStore(settings.database_url)
    store.create_schema()
    part = part_record("")
    store.add_part(part)
    app = create_app(settings, store=store, executor=IdleExecutor())
    js = {"Content-Type": "application/json"}
    cases: list[dict[str, Any]] = [
        {"json": _body(part.id), "headers": {"Idempotency-Key": "k1"}},
        {"json": _body(part.id), "headers": {"Idempotency-Key": "k1"}},  # the same job
        {"json": _body(part.id, prune_depth=3), "headers": {"Idempotency-Key": "k1"}},  # 422
        {"json": _body("prt_nope")},  # unknown part: 422
        {"json": {**_body(part.id), "target": {"face_id": 99}}},  # no such face: 422
        {"json": _body(part.id, workspace={"min": [1, 1, 1], "max": [0, 0, 0]})},
        # what FastAPI refuses: the route answers
        {"json": _body(part.id, camera={"focal_length": -1.0})},
        {"content": b"{not json", "headers": js},
        {"json": {"part_id": part.id}},
        {"json": _body(part.id, color="red")},
        {"json": [1, 2]},
        {"content": b"", "headers": js},
        {"content": b'{"part_id": "x"}', "headers": {"Content-Type": "text/plain"}},
        {"json": _body(part.id), "headers": {"Idempotency-Key": "k" * 256}},
        {"json": _body(part.id), "headers": [("Idempotency-Key", "a"), ("Idempotency-Key", "b")]},
        {"content": b'{"part_id": "x"}', "headers": {"Content-Type": "application/json; x=1"}},
    ]
    pairs = _submit_pairs(app, store, cases, monkeypatch)
    for fast, normal, _ in pairs:
        _assert_same(fast, normal)
    assert [a for _, _, a in pairs] == [True] * 6 + [False] * 10
    assert [f.status_code for f, _, _ in pairs[:6]] == [202, 202, 422, 422, 422, 422]
    assert pairs[0][0].headers["Location"] == f"/v1/plans/{pairs[0][0].json()['id']}"
    assert [f.json()["kind"] for f, _, _ in pairs[2:4]] == ["idempotency_conflict",
                                                           "unknown_part"]
    # FastAPI takes one of repeated keys: the route's answer, whichever it is
    assert [f.status_code for f, _, _ in pairs[6:]] == [422] * 8 + [202, 422]
    # a new job each time without a key: the same answer but for the id and the clock
    for _ in range(2):
        pairs = _submit_pairs(app, store, [{"json": _body(part.id)}], monkeypatch)
        fast, normal, answered = pairs[0]
        assert answered and fast.status_code == normal.status_code == 202
        a, b = fast.json(), normal.json()
        assert a["id"] != b["id"]
        for doc in (a, b):
            doc.pop("id"), doc.pop("links"), doc["timings"].pop("created_at")
        assert a == b
        assert [k for k, _ in fast.headers.raw] == [k for k, _ in normal.headers.raw]
    # at the live-jobs quota: 429
    while store.usage("")["live_jobs"] < 20:
        _job(store, "", part.id)
    pairs = _submit_pairs(app, store, [{"json": _body(part.id)}], monkeypatch)
    fast, normal, answered = pairs[0]
    assert answered and fast.status_code == 429 and fast.json()["kind"] == "quota_exceeded"
    _assert_same(fast, normal)
    # the latency metric counts both answers under the route's template
    assert app.state.visplan.metrics.registry.get_sample_value(
        "visplan_http_request_duration_seconds_count",
        {"method": "POST", "route": "/v1/plans", "status": "202"}) == 2 * 2 + 2 + 2 * 2
    store.dispose()


def test_submit_fast_path_with_keys_and_body_limit(tmp_path: Path,
                                                   monkeypatch: pytest.MonkeyPatch) -> None:
    """401s (missing, invalid key; before the body's 422 too) and a streamed body over the
    JSON limit (413, found while reading) are the route's."""
    settings = Settings(data_dir=tmp_path, api_keys=(ALPHA,)).resolved()
    store = SqlJobStore(settings.database_url)
    store.create_schema()
    part = part_record(key_owner(ALPHA))
    store.add_part(part)
    app = create_app(settings, store=store, executor=IdleExecutor())
    big = b'{"part_id": "' + b"x" * (api_common.JSON_BODY_LIMIT + 10) + b'"}'

    async def chunks() -> Any:
        for i in range(0, len(big), 1 << 20):
            yield big[i:i + 1 << 20]

    cases: list[dict[str, Any]] = [
        {"json": _body(part.id), "headers": {"Authorization": f"Bearer {ALPHA}",
                                             "Idempotency-Key": "a1"}},
        {"json": _body(part.id), "headers": {"Idempotency-Key": "a1"}},
        {"json": _body(part.id), "headers": {"Authorization": "Bearer wrong"}},
        {"json": {"part_id": part.id}, "headers": {}},  # 401 before the body's 422
        {"content": big, "headers": {"Content-Type": "application/json"}},  # Content-Length
    ]
    pairs = _submit_pairs(app, store, cases, monkeypatch)
    for fast, normal, _ in pairs:
        _assert_same(fast, normal)
    assert [f.status_code for f, _, _ in pairs] == [202, 401, 401, 401, 413]
    assert [a for _, _, a in pairs] == [True, True, True, False, False]
    # a chunked body over the limit: 413 while the fast path reads it
    streamed: list[httpx.Response] = []

    async def main() -> None:
        transport = httpx.ASGITransport(app=app)
        async with httpx.AsyncClient(transport=transport, base_url="http://t") as c:
            for overrides in (False, True):
                if overrides:
                    app.dependency_overrides[get_store] = lambda: store
                streamed.append(await c.post("/v1/plans", content=chunks(), headers={
                    "Content-Type": "application/json", "Authorization": f"Bearer {ALPHA}"}))
            app.dependency_overrides.clear()

    asyncio.run(main())
    assert streamed[0].status_code == 413
    _assert_same(streamed[0], streamed[1])
    store.dispose()
