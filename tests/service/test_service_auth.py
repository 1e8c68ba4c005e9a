"""API keys (VISPLAN_API_KEYS) on a real server: Bearer auth on /v1, ownership per key (other
keys get 404), operations endpoints open; and the client against a mocked transport."""

from __future__ import annotations

import json
from typing import Iterator

import httpx
import pytest

import planner.scenes
from service.client import ApiError, Client, PlanFailed
from service.testing import ServerProcess

ALPHA, BETA = "alpha-key-0123", "beta-key-4567"


@pytest.fixture(scope="module")
def server(tmp_path_factory: pytest.TempPathFactory) -> Iterator[ServerProcess]:
    """A server of its own: API keys on (VISPLAN_API_KEYS), which the shared one has off."""
    data = tmp_path_factory.mktemp("svc-auth") / "data"
    with ServerProcess(data, workers=1, env={"VISPLAN_API_KEYS": f"{ALPHA}, {BETA}"}) as srv:
        yield srv


def test_bearer_auth_and_ownership(server: ServerProcess) -> None:
    part, _, _ = planner.scenes.figure9()
    stl = bytes(part.mesh.export(file_type="stl"))
    anon = httpx.Client(base_url=server.url, timeout=30)
    r = anon.get("/v1/plans")
    assert r.status_code == 401 and r.headers["content-type"].startswith("application/problem+json")
    assert r.headers["www-authenticate"].startswith("Bearer")
    assert r.json()["kind"] == "missing_api_key"
    bad = anon.get("/v1/plans", headers={"Authorization": "Bearer nope"})
    assert bad.status_code == 401 and bad.json()["kind"] == "invalid_api_key"
    assert anon.get("/v1/plans", headers={"Authorization": f"Basic {ALPHA}"}).status_code == 401
    assert anon.post("/v1/parts?filename=a.stl", content=stl).status_code == 401
    for open_path in ("/healthz", "/readyz", "/metrics", "/openapi.json"):
        assert anon.get(open_path).status_code == 200, open_path

    with Client(server.url, api_key=ALPHA) as alpha, Client(server.url, api_key=BETA) as beta:
        mine = alpha.upload_part(stl, filename="f9.stl", units="mm")
        plan = alpha.submit(mine.id, face_id=0)
        assert alpha.wait(plan.id, timeout=120).status.value == "succeeded"
        assert [p.id for p in alpha.plans()] == [plan.id]
        # beta sees none of it
        for call in (lambda: beta.get_part(mine.id), lambda: beta.get_plan(plan.id),
                     lambda: beta.result(plan.id), lambda: beta.regions_glb(plan.id),
                     lambda: beta.cancel(plan.id), lambda: list(beta.faces(mine.id))):
            with pytest.raises(ApiError) as e:
                call()
            assert e.value.status == 404
        assert list(beta.plans()) == []
        with pytest.raises(ApiError) as e:
            beta.submit(mine.id, face_id=0)
        assert e.value.status == 422 and e.value.kind == "unknown_part"
        # beta uploading the same bytes gets a part of its own
        theirs = beta.upload_part(stl, filename="f9.stl", units="mm")
        assert theirs.id != mine.id and theirs.sha256 == mine.sha256
    anon.close()


# -- the client against httpx.MockTransport --------------------------------------------------
def _status(plan_id: str, status: str, fraction: float, stage: str, error: dict | None = None) -> dict:
    return {"id": plan_id, "status": status, "part_id": "prt_1",
            "progress": {"fraction": fraction, "stage": stage}, "attempts": 1,
            "timings": {"created_at": "2024-01-01T00:00:00Z"}, "error": error, "notes": [],
            "request": {"part_id": "prt_1", "target": {"face_id": 0}},
            "links": {k: "/x" for k in ("self", "part", "cancel", "result", "regions_glb")}}


def test_coverages_are_owned_like_plans(server: ServerProcess) -> None:
    """A coverage (issue 17) is another key's 404 everywhere, and its listing is per key."""
    part, target, _ = planner.scenes.figure9()
    stl = bytes(part.mesh.export(file_type="stl"))
    wall = [[100, 40, 20], [100, 60, 20], [100, 60, 40], [100, 40, 40]]
    with Client(server.url, api_key=ALPHA) as alpha, Client(server.url, api_key=BETA) as beta:
        mine = alpha.upload_part(stl, filename="f9.stl", units="mm")
        cov = alpha.submit_coverage(mine.id, [int(target.face_id), wall])
        assert alpha.wait_coverage(cov.id, timeout=120).status.value == "succeeded"
        assert [c.id for c in alpha.coverages()] == [cov.id]
        for call in (lambda: beta.get_coverage(cov.id), lambda: beta.coverage_result(cov.id),
                     lambda: beta.coverage_glb(cov.id), lambda: beta.cancel_coverage(cov.id),
                     lambda: beta.coverage_robot_program(cov.id),
                     lambda: beta.delete_coverage(cov.id)):
            with pytest.raises(ApiError) as e:
                call()
            assert e.value.status == 404
        assert list(beta.coverages()) == []
        with pytest.raises(ApiError) as e:
            beta.submit_coverage(mine.id, [int(target.face_id), wall])
        assert e.value.status == 422 and e.value.kind == "unknown_part"
        assert httpx.get(f"{server.url}/v1/coverages/{cov.id}/events", timeout=30,
                         headers={"Authorization": f"Bearer {BETA}"}).status_code == 404


def test_client_with_mock_transport() -> None:
    polls = iter([("queued", 0.0, "queued"), ("running", 0.3, "convex regions"),
                  ("running", 0.3, "convex regions"), ("running", 0.8, "union"),
                  ("succeeded", 1.0, "done")])
    seen_keys: list[str] = []
    attempts = {"n": 0}

    def handler(request: httpx.Request) -> httpx.Response:
        assert request.headers["authorization"] == "Bearer k"
        if request.method == "POST" and request.url.path == "/v1/plans":
            attempts["n"] += 1
            seen_keys.append(request.headers["idempotency-key"])
            if attempts["n"] == 1:
                raise httpx.ConnectError("connection refused", request=request)
            return httpx.Response(202, json=_status("pln_1", "queued", 0, "queued"),
                                  headers={"Location": "/v1/plans/pln_1"})
        if request.url.path == "/v1/plans/pln_1":
            s, f, st = next(polls)
            return httpx.Response(200, json=_status("pln_1", s, f, st),
                                  headers={"Retry-After": "1"})
        if request.url.path == "/v1/plans/pln_bad":
            return httpx.Response(200, json=_status("pln_bad", "failed", 0.2, "faces",
                                                    {"kind": "internal", "message": "boom"}))
        return httpx.Response(404, json={"type": "urn:visplan:problem:not-found",
                                         "title": "Not Found", "status": 404,
                                         "detail": "No such thing", "kind": "unknown_plan"},
                              headers={"Content-Type": "application/problem+json"})

    with Client("http://test", api_key="k", transport=httpx.MockTransport(handler)) as c:
        st = c.submit("prt_1", face_id=0)  # the first try fails to connect: retried, same key
        assert st.id == "pln_1" and len(set(seen_keys)) == 1 and len(seen_keys) == 2
        progress: list[tuple[float, str]] = []
        done = c.wait("pln_1", poll_interval=0, progress=lambda f, s: progress.append((f, s)))
        assert done.status.value == "succeeded"
        assert progress == [(0.0, "queued"), (0.3, "convex regions"), (0.8, "union"),
                            (1.0, "done")]
        with pytest.raises(PlanFailed, match="boom"):
            c.wait("pln_bad", poll_interval=0)
        assert c.wait("pln_bad", raise_on_failure=False).status.value == "failed"
        with pytest.raises(ApiError) as e:
            c.get_plan("pln_missing")
        assert e.value.status == 404 and e.value.kind == "unknown_plan"
        with pytest.raises(ValueError):
            c.submit("prt_1")  # neither face_id nor polygon


def test_client_submit_sends_camera_constraints_and_roll() -> None:
    from planner.camera import Camera

    bodies: list[dict] = []

    def handler(request: httpx.Request) -> httpx.Response:
        bodies.append(json.loads(request.content))
        return httpx.Response(202, json=_status("pln_1", "queued", 0, "queued"))

    cam = Camera.javelin()
    with Client("http://test", transport=httpx.MockTransport(handler)) as c:
        c.submit("prt_1", face_id=3, camera=cam, constraints={"fov_margin_px": 5}, roll=0.5)
        c.submit("prt_1", face_id=3, viewpoints=True)
        c.submit("prt_1", face_id=3)
    assert bodies[0]["camera"] == cam.to_dict()
    assert bodies[0]["constraints"] == {"fov_margin_px": 5} and bodies[0]["roll"] == 0.5
    assert bodies[1]["viewpoints"] is True and "camera" not in bodies[1]
    assert not {"camera", "constraints", "roll", "viewpoints"} & set(bodies[2])
