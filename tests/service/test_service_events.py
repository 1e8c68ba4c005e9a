"""GET /v1/plans/{id}/events (issue 15): server-sent events of a plan's state and progress
on a real server, read with httpx streaming; API keys on."""

from __future__ import annotations

import dataclasses
import json
import signal
import threading
import time
from pathlib import Path
from typing import Any, Iterator

import httpx
import pytest

import planner.scenes
from service.events import FINAL_EVENT_ID, format_event
from service.testing import ServerProcess
from tests.service.helpers import upload

ALPHA, BETA = "alpha-events-key", "beta-events-key"
AUTH = {"Authorization": f"Bearer {ALPHA}"}
DELAY = 1.5  # VISPLAN_DEBUG_JOB_DELAY: every job reports progress this long before planning


@pytest.fixture(scope="module")
def server(tmp_path_factory: pytest.TempPathFactory) -> Iterator[ServerProcess]:
    """A server of its own: API keys on (the stream's auth is tested) and every job slowed
    down (VISPLAN_DEBUG_JOB_DELAY) so that the stream has progress to report."""
    data = tmp_path_factory.mktemp("svc-events") / "data"
    with ServerProcess(data, workers=1, env={"VISPLAN_API_KEYS": f"{ALPHA},{BETA}",
                                             "VISPLAN_DEBUG_JOB_DELAY": str(DELAY)}) as srv:
        yield srv


@pytest.fixture(scope="module")
def http(server: ServerProcess) -> Iterator[httpx.Client]:
    """On this module's server, with alpha's key."""
    with httpx.Client(base_url=server.url, headers=AUTH, timeout=60) as c:
        yield c


@pytest.fixture(scope="module")
def part_id(http: httpx.Client) -> str:
    return upload(http)


def submit(http: httpx.Client, part_id: str) -> str:
    _, target, _ = planner.scenes.figure9()
    r = http.post("/v1/plans", json={"part_id": part_id, "target": {"face_id": target.face_id}})
    assert r.status_code == 202, r.text
    return str(r.json()["id"])


def parse_sse(lines: Iterator[str]) -> Iterator[dict[str, Any]]:
    """Events of a text/event-stream (the WHATWG rules this stream uses: fields, blank line
    ends an event, ':' starts a comment)."""
    event: dict[str, Any] = {}
    for line in lines:
        if line == "":
            if event:
                yield event
            event = {}
        elif line.startswith(":"):
            event.setdefault("comments", []).append(line[1:].strip())
        else:
            name, _, value = line.partition(":")
            event[name] = event.get(name, "") + value.removeprefix(" ")
    if event:
        yield event


def read_stream(http: httpx.Client, plan_id: str, timeout: float = 120,
                **headers: str) -> tuple[httpx.Response, list[dict[str, Any]], float]:
    """All events until the server ends the stream, and how long that took."""
    t0 = time.monotonic()
    with http.stream("GET", f"/v1/plans/{plan_id}/events", headers=headers,
                     timeout=httpx.Timeout(timeout)) as r:
        events = list(parse_sse(r.iter_lines())) if r.status_code == 200 else []
        if r.status_code != 200:
            r.read()
    return r, events, time.monotonic() - t0


def test_stream_follows_a_plan_to_success(http: httpx.Client, part_id: str) -> None:
    plan_id = submit(http, part_id)
    r, events, took = read_stream(http, plan_id)
    assert r.status_code == 200
    assert r.headers["content-type"].startswith("text/event-stream")
    assert r.headers["cache-control"] == "no-cache"
    assert events[0]["retry"] == "2000"
    assert all(e["event"] == "status" for e in events)
    data = [json.loads(e["data"]) for e in events]
    assert {d["id"] for d in data} == {plan_id}
    states = [d["status"] for d in data]
    assert states[-1] == "succeeded" and "running" in states, states
    assert states.count("succeeded") == 1 and set(states) <= {"queued", "running", "succeeded"}
    fractions = [d["progress"]["fraction"] for d in data]
    assert fractions == sorted(fractions) and fractions[-1] == 1.0
    assert len(data) >= 4, data  # the debug delay reports progress every 0.1 s
    assert any(d["progress"]["stage"] == "debug delay" for d in data)
    assert [d["final"] for d in data] == [False] * (len(data) - 1) + [True]
    assert [e["id"] for e in events] == [str(i) for i in range(1, len(events))] + [FINAL_EVENT_ID]
    # no two events in a row say the same
    keys = [(d["status"], d["progress"]["fraction"], d["progress"]["stage"], d["attempts"])
            for d in data]
    assert all(a != b for a, b in zip(keys, keys[1:]))
    assert took >= DELAY * 0.8
    # the stream agrees with the status resource
    status = http.get(f"/v1/plans/{plan_id}").json()
    assert status["status"] == "succeeded" and status["progress"] == data[-1]["progress"]


def test_final_plan_one_event_then_204_on_reconnect(http: httpx.Client, part_id: str) -> None:
    plan_id = submit(http, part_id)
    read_stream(http, plan_id)
    r, events, took = read_stream(http, plan_id)
    assert r.status_code == 200 and len(events) == 1 and took < 5
    assert events[0]["id"] == FINAL_EVENT_ID
    assert json.loads(events[0]["data"])["status"] == "succeeded"
    again, none, _ = read_stream(http, plan_id, **{"Last-Event-ID": FINAL_EVENT_ID})
    assert again.status_code == 204 and none == [] and again.content == b""
    # a reconnect with another id gets the current (final) state again
    r2, events2, _ = read_stream(http, plan_id, **{"Last-Event-ID": "3"})
    assert r2.status_code == 200 and [e["id"] for e in events2] == [FINAL_EVENT_ID]


def test_cancel_ends_the_stream(http: httpx.Client, part_id: str) -> None:
    plan_id = submit(http, part_id)
    got: list[dict[str, Any]] = []
    done = threading.Event()

    def listen() -> None:
        _, events, _ = read_stream(http, plan_id)
        got.extend(events)
        done.set()

    t = threading.Thread(target=listen, daemon=True)
    t.start()
    deadline = time.monotonic() + 60
    while http.get(f"/v1/plans/{plan_id}").json()["status"] != "running":
        assert time.monotonic() < deadline
        time.sleep(0.05)
    assert http.post(f"/v1/plans/{plan_id}/cancel").status_code == 202
    assert done.wait(30), "the stream did not end after the cancel"
    last = json.loads(got[-1]["data"])
    assert last["status"] == "canceled" and last["final"] and got[-1]["id"] == FINAL_EVENT_ID


def test_auth_and_ownership(server: ServerProcess, http: httpx.Client, part_id: str) -> None:
    plan_id = submit(http, part_id)
    with httpx.Client(base_url=server.url, timeout=30) as anon:
        r = anon.get(f"/v1/plans/{plan_id}/events")
        assert r.status_code == 401 and r.json()["kind"] == "missing_api_key"
        r = anon.get(f"/v1/plans/{plan_id}/events", headers={"Authorization": f"Bearer {BETA}"})
        assert r.status_code == 404 and r.json()["kind"] == "unknown_plan"
        assert r.headers["content-type"].startswith("application/problem+json")
    r = http.get("/v1/plans/pln_nope/events")
    assert r.status_code == 404 and "GET /v1/plans" in r.json()["detail"]


def test_documented_in_openapi(http: httpx.Client) -> None:
    op = http.get("/openapi.json").json()["paths"]["/v1/plans/{plan_id}/events"]["get"]
    ok = op["responses"]["200"]["content"]
    assert list(ok) == ["text/event-stream"]
    data_schema = ok["text/event-stream"]["schema"]["x-event-data"]
    assert set(data_schema["required"]) >= {"id", "status", "progress", "attempts", "final"}
    example = list(parse_sse(iter(ok["text/event-stream"]["example"].split("\n"))))
    assert [json.loads(e["data"])["status"] for e in example] == ["queued", "running",
                                                                   "succeeded"]
    assert {"204", "401", "404"} <= set(op["responses"])
    assert any("HTTPBearer" in s for s in op["security"])
    assert {p["name"] for p in op["parameters"]} == {"plan_id", "Last-Event-ID"}


def test_sigterm_does_not_wait_for_open_streams(tmp_path: Path) -> None:
    """uvicorn waits for running responses on a stop; the stream ends at once instead."""
    # a server of its own: it is stopped mid-stream
    with ServerProcess(tmp_path / "data", workers=1,
                       env={"VISPLAN_DEBUG_JOB_DELAY": "60"}) as srv:
        with httpx.Client(base_url=srv.url, timeout=60) as c:
            pid = submit(c, upload(c))
            with c.stream("GET", f"/v1/plans/{pid}/events") as r:
                lines = r.iter_lines()
                assert next(lines).startswith("retry:")
                t0 = time.monotonic()
                srv.proc.terminate()  # type: ignore[union-attr]
                rest = list(lines)  # ends when the server closes the stream
            assert time.monotonic() - t0 < 8, rest
        # uvicorn re-raises the signal once it has shut down cleanly
        assert srv.proc.wait(30) in (0, -signal.SIGTERM)  # type: ignore[union-attr]
        assert "timeout graceful shutdown exceeded" not in srv.log()


def test_format_event_rejects_multiline_data() -> None:
    assert format_event('{"a":1}', event_id="7") == 'id: 7\nevent: status\ndata: {"a":1}\n\n'
    with pytest.raises(ValueError):
        format_event("a\nb")


def _job(**changes: Any) -> Any:
    from service.store import JobRecord

    base = JobRecord(seq=1, id="pln_unit", owner="", part_id="prt_unit", request={},
                     request_hash="", idempotency_key=None, status="running", stage="planning",
                     fraction=0.5, attempts=1, lost_attempts=0, worker=None, worker_pid=None,
                     error_kind=None, error=None, notes=[], stats={}, created_at=0.0,
                     started_at=0.0, finished_at=None, updated_at=0.0)
    return dataclasses.replace(base, **changes)


class _Store:
    """get_job answers the given records in turn, then the last one forever."""

    def __init__(self, *jobs: Any) -> None:
        self.jobs = list(jobs)
        self.reads = 0

    def get_job(self, job_id: str, owner: str | None = None) -> Any:
        self.reads += 1
        return self.jobs.pop(0) if len(self.jobs) > 1 else self.jobs[0]


async def _collect(gen: Any, limit: int) -> list[str]:
    out = []
    async for chunk in gen:
        out.append(chunk)
        if len(out) >= limit:
            break
    return out


def test_heartbeat_on_a_quiet_stream_and_failed_error() -> None:
    import asyncio

    from service.events import plan_events

    store = _Store(_job(), _job(), _job(), _job(status="failed", error_kind="timeout",
                                            error="took too long"))
    chunks = asyncio.run(_collect(plan_events(store, _job(), "", poll_seconds=0.01,
                                              heartbeat_seconds=0.015), 10))
    assert chunks[0].startswith("retry: 2000\nid: 1\nevent: status\n")
    assert ": keep-alive\n\n" in chunks[1:-1]
    last = json.loads(chunks[-1].split("data: ", 1)[1])
    assert chunks[-1].startswith("id: final\n") and last["status"] == "failed"
    assert last["error"] == {"kind": "timeout", "message": "took too long"}


def test_request_shutdown_ends_open_streams() -> None:
    import asyncio

    from service import events

    store = _Store(_job())
    try:
        async def run() -> list[str]:
            gen = events.plan_events(store, _job(), "", poll_seconds=0.01)
            first = await gen.__anext__()
            events.request_shutdown()
            return [first] + await _collect(gen, 100)

        chunks = asyncio.run(asyncio.wait_for(run(), 5))
    finally:
        events._shutdown.clear()
    assert len(chunks) == 1 and store.reads <= 2


_EVENT_SOURCE_JS = """
(url) => new Promise((resolve) => {
  const got = [];
  let opens = 0;
  const es = new EventSource(url);
  es.onopen = () => { opens += 1; };
  es.addEventListener('status', (e) => got.push({id: e.lastEventId, data: JSON.parse(e.data)}));
  es.onerror = () => {
    if (es.readyState === EventSource.CLOSED) resolve({got, opens, state: es.readyState});
  };
  setTimeout(() => { es.close(); resolve({got, opens, state: -1}); }, 60000);
})
"""


@pytest.mark.browser
def test_browser_event_source_follows_and_stops(tmp_path: Path, browser: Any) -> None:
    """A real EventSource in Chromium (keys off: EventSource sends no headers) gets the
    events to the final one, reconnects once as browsers do, gets 204 and stops."""
    from tests.browser import watched_page

    # a server of its own: keys off (EventSource sends no headers) and jobs slowed down
    with ServerProcess(tmp_path / "data", workers=1,
                       env={"VISPLAN_DEBUG_JOB_DELAY": "2"}) as srv:
        with httpx.Client(base_url=srv.url, timeout=60) as c:
            page, watch = watched_page(browser)
            page.goto(srv.url + "/healthz")
            plan_id = submit(c, upload(c))
            out = page.evaluate(_EVENT_SOURCE_JS, f"/v1/plans/{plan_id}/events")
            page.context.close()
    assert out["state"] == 2 and out["opens"] == 1, out  # CLOSED, after one stream
    states = [e["data"]["status"] for e in out["got"]]
    assert states[-1] == "succeeded" and "running" in states, states
    assert out["got"][-1]["id"] == FINAL_EVENT_ID
    streams = [u for u in watch.requests if u.endswith("/events")]
    assert len(streams) == 2, watch.requests  # the stream, and the reconnect answered 204
    assert not watch.blocked and not watch.failed, watch.problems()
