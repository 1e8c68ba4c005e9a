"""Inspection coverage in the service (issue 17 item 3): ``POST /v1/coverages`` against a real
server (uvicorn and its worker processes in a subprocess), and the Python clients.

Every view the service reports is checked here independently of the planner: the oracle
(``tests/oracle.py``, numpy only) confirms the view sees every target it claims whole, the
targets' vertices are projected with the camera matrix to confirm they are in the image,
and the robot program's joints at each view are run through the forward kinematics to
confirm the camera really stands at the view. The minimum is checked against a lower bound
proved from the geometry (two walls facing away from each other are never seen from one
point, so two views at least).
"""

from __future__ import annotations

import json
import time
import uuid
from typing import Any, Iterator

import httpx
import numpy as np
import pytest

import planner
import planner.scenes
from planner.camera import Camera
from service.testing import ServerProcess
from tests import oracle
from tests.service.helpers import assert_problem, assert_valid_glb, read_glb, wait_final

#: every job waits this long (VISPLAN_DEBUG_JOB_DELAY) before planning, so that a running
#: coverage can be canceled; the coverages themselves take a fraction of a second
DELAY = 1.5
#: live jobs (queued or running) per key: plans and coverages count together
QUOTA = 2
#: outer walls of the Figure-9 enclosure, facing +x, -x and -y (10 x 20 mm patches)
WALL_PLUS_X = [[100, 40, 20], [100, 60, 20], [100, 60, 40], [100, 40, 40]]
WALL_MINUS_X = [[0, 60, 20], [0, 40, 20], [0, 40, 40], [0, 60, 40]]
WALL_MINUS_Y = [[40, 0, 20], [60, 0, 20], [60, 0, 40], [40, 0, 40]]


@pytest.fixture(scope="module")
def server(tmp_path_factory: pytest.TempPathFactory) -> Iterator[ServerProcess]:
    """A server of this module's own: one worker and slowed jobs (a coverage is canceled
    while it runs, another while it waits) and a live-jobs quota (refused at the third)."""
    data = tmp_path_factory.mktemp("svc-coverage") / "data"
    with ServerProcess(data, workers=1, env={"VISPLAN_DEBUG_JOB_DELAY": str(DELAY),
                                             "VISPLAN_QUOTA_LIVE_JOBS": str(QUOTA)}) as srv:
        yield srv


@pytest.fixture(scope="module")
def http(server: ServerProcess) -> Iterator[httpx.Client]:
    with httpx.Client(base_url=server.url, timeout=120) as c:
        yield c


@pytest.fixture(scope="module")
def scene() -> dict[str, Any]:
    """Figure 9: the part, and five targets: the cube's top, three outer walls and the floor
    inside the enclosure (occluded from everywhere in the workspace)."""
    part, target, ws = planner.scenes.figure9()
    floor = min(part.faces, key=lambda f: np.linalg.norm(f.centroid - [50, 50.5, 5])
                + 1e3 * (f.normal[2] < 0.999)).id
    specs = [{"face_id": int(target.face_id)}, {"polygon": WALL_PLUS_X},
             {"polygon": WALL_MINUS_X}, {"polygon": WALL_MINUS_Y}, {"face_id": int(floor)}]
    return {"part": part, "workspace": ws, "specs": specs,
            "stl": bytes(part.mesh.export(file_type="stl"))}


@pytest.fixture(scope="module")
def part_id(http: httpx.Client, scene: dict[str, Any]) -> str:
    r = http.post("/v1/parts", params={"filename": "figure9.stl", "units": "mm"},
                  content=scene["stl"])
    assert r.status_code in (200, 201), r.text
    return str(r.json()["id"])


def _body(scene: dict[str, Any], part_id: str, **extra: Any) -> dict[str, Any]:
    ws = scene["workspace"]
    return {"part_id": part_id, "targets": scene["specs"],
            "workspace": {"min": ws.lo.tolist(), "max": ws.hi.tolist()}, **extra}


def _wait(http: httpx.Client, cid: str, timeout: float = 120.0) -> dict[str, Any]:
    return wait_final(http, cid, timeout, collection="coverages")


@pytest.fixture(scope="module")
def done(http: httpx.Client, scene: dict[str, Any], part_id: str) -> dict[str, Any]:
    r = http.post("/v1/coverages", json=_body(scene, part_id))
    assert r.status_code == 202, r.text
    assert r.headers["location"] == f"/v1/coverages/{r.json()['id']}"
    st = _wait(http, r.json()["id"])
    assert st["status"] == "succeeded", st
    res = http.get(f"/v1/coverages/{st['id']}/result")
    assert res.status_code == 200, res.text
    return {"status": st, "result": res.json()}


def _targets(scene: dict[str, Any]) -> list[tuple[np.ndarray, list[np.ndarray]]]:
    """(polygon, holes) of each target, built here from the request."""
    out = []
    for spec in scene["specs"]:
        if "face_id" in spec:
            t = planner.Target.from_face(scene["part"], spec["face_id"])
            out.append((np.asarray(t.polygon, float), [np.asarray(h, float) for h in t.holes]))
        else:
            out.append((np.asarray(spec["polygon"], float), []))
    return out


def _oracle_sees(part: planner.Part, position: np.ndarray, polygon: np.ndarray,
                 holes: list[np.ndarray]) -> bool:
    samples = oracle.target_samples(polygon, holes, density=24)
    normal = oracle.polygon_normal(polygon)
    return bool(oracle.sees_whole_target(position[None], samples, np.asarray(part.mesh.triangles),
                                         normal, polygon[0], target_loops=[polygon, *holes])[0])


def _in_image(camera: dict[str, Any], camera2object: np.ndarray, points: np.ndarray) -> bool:
    """The points project inside the image (pinhole, the result's camera matrix)."""
    R, p = camera2object[:3, :3], camera2object[:3, 3]
    pc = (points - p) @ R
    if np.any(pc[:, 2] <= 0):
        return False
    K = np.asarray(camera["camera_matrix"], float)
    u = K[0, 0] * pc[:, 0] / pc[:, 2] + K[0, 2]
    v = K[1, 1] * pc[:, 1] / pc[:, 2] + K[1, 2]
    return bool(np.all((u >= -0.5) & (u <= camera["width"] - 0.5)
                       & (v >= -0.5) & (v <= camera["height"] - 0.5)))


def test_every_reported_view_sees_its_targets(done: dict[str, Any], scene: dict[str, Any]) -> None:
    res = done["result"]
    targets = _targets(scene)
    assert res["status"] == "optimal" and res["solver"]["status"] == "optimal"
    assert res["coverage_id"] == done["status"]["id"] and res["units"] == "mm"
    # the targets as planned are the ones asked for, in the order given
    assert len(res["targets"]) == len(targets)
    for (poly, _), planned in zip(targets, res["targets"]):
        np.testing.assert_allclose(planned["polygon"], poly, atol=1e-9)
    ws = scene["workspace"]
    seen: set[int] = set()
    for k, v in enumerate(res["views"]):
        assert v["id"] == f"view_{k}"
        c2o = np.asarray(v["camera2object"], float)
        p = np.asarray(v["position"], float)
        np.testing.assert_allclose(c2o[:3, 3], p)
        np.testing.assert_allclose(c2o[:3, :3].T @ c2o[:3, :3], np.eye(3), atol=1e-9)
        assert np.all(p >= ws.lo) and np.all(p <= ws.hi)
        assert v["targets"], v
        for j in v["targets"]:
            poly, holes = targets[j]
            assert _oracle_sees(scene["part"], p, poly, holes), f"view {k} does not see target {j}"
            assert _in_image(res["camera"], c2o, np.vstack([poly, *holes])), (k, j)
        seen |= set(v["targets"])
    # the floor inside the enclosure is occluded from everywhere: unseen, with the reason
    assert seen == {0, 1, 2, 3}
    assert [(u["target"], u["reason"]) for u in res["unseen"]] == [(4, "occluded")]
    # +x and -x walls face away from each other: no point sees both, so two views at least
    assert not any({1, 2} <= set(v["targets"]) for v in res["views"])
    assert len(res["views"]) == 2


def test_glb_has_every_view_and_its_targets(http: httpx.Client, done: dict[str, Any]) -> None:
    cid = done["status"]["id"]
    r = http.get(f"/v1/coverages/{cid}/coverage.glb")
    assert r.status_code == 200 and r.headers["content-type"] == "model/gltf-binary"
    glb = r.content
    doc, _ = read_glb(glb)
    names = {n.get("name") for n in doc["nodes"]}
    views = done["result"]["views"]
    for k, v in enumerate(views):
        assert f"view_{k}:" + "+".join(f"t{j}" for j in v["targets"]) in names
    assert {"part", "target_0", "target_4"} <= names
    items = doc["scenes"][0]["extras"]["views"]["items"]
    assert [it["targets"] for it in items] == [v["targets"] for v in views]
    assert_valid_glb(glb)


def test_robot_program_visits_the_views_in_tour_order(http: httpx.Client,
                                                      done: dict[str, Any]) -> None:
    from robot_adapter import Kinematics, load_robot

    cid = done["status"]["id"]
    r = http.get(f"/v1/coverages/{cid}/robot-program", params={"robot": "crr"})
    assert r.status_code == 200, r.text
    prog = r.json()
    assert prog["coverage_id"] == cid and prog["plan_id"] is None
    views = done["result"]["views"]
    assert [v["id"] for v in prog["views"]] == [v["id"] for v in views]
    reachable = [v for v in prog["views"] if v["reachable"]]
    assert reachable, prog["views"]
    tour = prog["tour"]
    assert sorted(tour["order"]) == sorted(v["id"] for v in reachable)
    assert tour["travel_time_s"] <= tour["given_order_travel_time_s"] + 1e-9
    labels = [w["label"] for w in prog["waypoints"] if w["label"].startswith("view:")]
    assert labels == [f"view:{vid}" for vid in tour["order"]]
    assert prog["collision"]["checked"] and all(
        v["clearance"] >= prog["collision"]["margin"] for v in reachable)
    # at each view's waypoint the camera is at the view: forward kinematics of the
    # program's joints, the mount and the part placement, against the result's pose
    kin = Kinematics(load_robot("crr"))
    arm = next(c for c in prog["controllers"] if c["name"] == "arm_controller")["joint_trajectory"]
    o2w, c2g = np.asarray(prog["object2world"]), np.asarray(prog["camera2gripper"])
    scale = prog["metres_per_part_unit"]
    by_id = {v["id"]: v for v in views}
    for w in prog["waypoints"]:
        if not w["label"].startswith("view:"):
            continue
        q = arm["points"][w["indices"]["arm_controller"]]["positions"]
        cam = np.linalg.inv(o2w) @ kin.forward(list(q) + [0.0]) @ c2g  # camera2object, m
        want = np.asarray(by_id[w["label"][5:]]["camera2object"], float)
        np.testing.assert_allclose(cam[:3, 3], want[:3, 3] * scale, atol=1e-6)
        assert cam[:3, 2] @ want[:3, 2] == pytest.approx(1.0, abs=1e-6)  # optical axis
    # the plan's robot-program path answers the same problems
    assert_problem(http.get(f"/v1/coverages/{cid}/robot-program", params={"robot": "nope"}), 404)
    bad = assert_problem(http.get(f"/v1/coverages/{cid}/robot-program",
                                  params={"object2world": "1,2,3"}), 422)
    assert bad["kind"] == "bad_transform"


def test_bad_requests_are_problems(http: httpx.Client, scene: dict[str, Any], part_id: str) -> None:
    one = _body(scene, part_id)
    one["targets"] = one["targets"][:1]
    body = assert_problem(http.post("/v1/coverages", json=one), 422)
    assert body["errors"] and body["errors"][0]["loc"][-1] == "targets"
    bad_face = _body(scene, part_id)
    bad_face["targets"] = [bad_face["targets"][0], {"face_id": 99999}]
    body = assert_problem(http.post("/v1/coverages", json=bad_face), 422)
    assert body["kind"] == "unknown_face" and body["target"] == 1 and "target 1" in body["detail"]
    flat = _body(scene, part_id)
    flat["targets"] = [flat["targets"][0], {"polygon": [[0, 0, 0], [1, 1, 1], [2, 2, 2]]}]
    body = assert_problem(http.post("/v1/coverages", json=flat), 422)
    assert body["type"].endswith("invalid-target") and body["target"] == 1
    body = assert_problem(http.post("/v1/coverages", json=_body(scene, "prt_nope")), 422)
    assert body["kind"] == "unknown_part"
    box = _body(scene, part_id, workspace={"min": [0, 0, 0], "max": [-1, 1, 1]})
    assert assert_problem(http.post("/v1/coverages", json=box), 422)["type"].endswith(
        "invalid-workspace")
    assert_problem(http.get("/v1/coverages/cov_nope"), 404)
    assert_problem(http.get("/v1/coverages/cov_nope/result"), 404)


def test_coverages_and_plans_are_apart(http: httpx.Client, done: dict[str, Any]) -> None:
    cid = done["status"]["id"]
    st = http.get(f"/v1/coverages/{cid}").json()
    assert st["links"]["coverage_glb"] == f"/v1/coverages/{cid}/coverage.glb"
    assert "kind" not in st["request"] and len(st["request"]["targets"]) == 5
    assert cid in [c["id"] for c in http.get("/v1/coverages").json()["items"]]
    assert cid not in [p["id"] for p in http.get("/v1/plans").json()["items"]]
    for path in (f"/v1/plans/{cid}", f"/v1/plans/{cid}/result", f"/v1/plans/{cid}/events",
                 f"/v1/plans/{cid}/robot-program"):
        assert_problem(http.get(path), 404)
    assert_problem(http.delete(f"/v1/plans/{cid}"), 404)
    ev = http.get(f"/v1/coverages/{cid}/events")
    assert ev.status_code == 200 and '"status":"succeeded"' in ev.text and "id: final" in ev.text


def test_idempotency_key(http: httpx.Client, scene: dict[str, Any], part_id: str) -> None:
    key = uuid.uuid4().hex
    body = _body(scene, part_id, seed=7)
    a = http.post("/v1/coverages", json=body, headers={"Idempotency-Key": key})
    b = http.post("/v1/coverages", json=body, headers={"Idempotency-Key": key})
    assert a.status_code == b.status_code == 202 and a.json()["id"] == b.json()["id"]
    other = assert_problem(http.post("/v1/coverages", json=_body(scene, part_id, seed=8),
                                     headers={"Idempotency-Key": key}), 422)
    assert other["kind"] == "idempotency_conflict"
    assert _wait(http, a.json()["id"])["status"] == "succeeded"


def test_cancel_running_and_queued(http: httpx.Client, scene: dict[str, Any], part_id: str) -> None:
    first = http.post("/v1/coverages", json=_body(scene, part_id, seed=11)).json()["id"]
    second = http.post("/v1/coverages", json=_body(scene, part_id, seed=12)).json()["id"]
    deadline = time.monotonic() + 30
    while http.get(f"/v1/coverages/{first}").json()["status"] != "running":
        assert time.monotonic() < deadline
        time.sleep(0.05)
    # one worker: the second waits in the queue while the first is in its debug delay
    assert http.get(f"/v1/coverages/{second}").json()["status"] == "queued"
    # at the live-jobs quota, a third job of either kind is refused
    third = assert_problem(http.post("/v1/coverages", json=_body(scene, part_id, seed=13)), 429)
    assert third["kind"] == "quota_exceeded" and third["quota"] == "live_jobs"
    plan = assert_problem(http.post("/v1/plans", json={
        "part_id": part_id, "target": scene["specs"][0]}), 429)
    assert plan["kind"] == "quota_exceeded"
    for cid in (second, first):
        r = http.post(f"/v1/coverages/{cid}/cancel")
        assert r.status_code == 202 and r.json()["status"] == "canceled", r.text
        assert http.post(f"/v1/coverages/{cid}/cancel").json()["status"] == "canceled"
        assert _wait(http, cid)["status"] == "canceled"
        assert assert_problem(http.get(f"/v1/coverages/{cid}/result"), 409)["kind"] == \
            "coverage_canceled"
        assert assert_problem(http.get(f"/v1/coverages/{cid}/robot-program"), 409)
    # a canceled job is deleted with its files, then is gone
    assert http.delete(f"/v1/coverages/{first}").status_code == 204
    assert_problem(http.get(f"/v1/coverages/{first}"), 404)


def test_python_clients(server: ServerProcess, scene: dict[str, Any], part_id: str) -> None:
    import asyncio

    from service.client import ApiError, AsyncClient, Client, PlanFailed

    ws = scene["workspace"]
    targets: list[Any] = [scene["specs"][0]["face_id"], np.asarray(WALL_PLUS_X, float),
                          {"polygon": WALL_MINUS_Y}]
    with Client(server.url) as c:
        st = c.submit_coverage(part_id, targets, workspace=ws, camera=Camera.javelin())
        seen: list[str] = []
        done = c.wait_coverage(st.id, progress=lambda f, stage: seen.append(stage))
        assert done.status.value == "succeeded" and "debug delay" in seen
        res = c.coverage_result(st.id)
        assert res.status == "optimal" and not res.unseen
        assert {j for v in res.views for j in v.targets} == {0, 1, 2}
        for v in res.views:  # the oracle on what the client returned
            for j in v.targets:
                poly = (np.asarray(planner.Target.from_face(scene["part"], targets[0]).polygon)
                        if j == 0 else np.asarray(WALL_PLUS_X if j == 1 else WALL_MINUS_Y, float))
                assert _oracle_sees(scene["part"], np.asarray(v.position), poly, [])
        assert c.coverage_glb(st.id)[:4] == b"glTF"
        prog = c.coverage_robot_program(st.id)
        assert prog["tour"]["order"] and prog["coverage_id"] == st.id
        assert st.id in [x.id for x in c.coverages(status="succeeded")]
        with pytest.raises(ApiError) as e:
            c.submit_coverage(part_id, targets[:1])
        assert e.value.status == 422
        with pytest.raises(ApiError) as e:
            c.get_coverage("cov_nope")
        assert e.value.status == 404
        gone = c.submit_coverage(part_id, targets, workspace=ws, seed=3)
        c.cancel_coverage(gone.id)
        with pytest.raises(PlanFailed):
            c.wait_coverage(gone.id)
        c.delete_coverage(gone.id)

    async def go() -> None:
        async with AsyncClient(server.url) as ac:
            st = await ac.submit_coverage(part_id, targets, workspace=ws, seed=1)
            assert (await ac.wait_coverage(st.id)).status.value == "succeeded"
            assert (await ac.coverage_result(st.id)).views
            assert (await ac.coverage_glb(st.id))[:4] == b"glTF"
            assert (await ac.coverage_robot_program(st.id))["tour"] is not None
            assert st.id in [x.id async for x in ac.coverages()]

    asyncio.run(go())


# ------------------------------------------------------------------ without a server
def test_documented_examples_are_valid() -> None:
    """Every example the OpenAPI document shows for the coverage models validates."""
    from service import models
    from service.api.routes.coverages import COVERAGE_EXAMPLES

    for cls in (models.CoverageRequest, models.CoverageStatus, models.CoveragePage,
                models.CoverageResult, models.RobotProgram):
        examples = cls.model_json_schema().get("examples", [])
        assert examples, cls.__name__
        for ex in examples:
            cls.model_validate(ex)
    for ex in COVERAGE_EXAMPLES.values():
        models.CoverageRequest.model_validate(ex["value"])


def test_job_runner_runs_coverages_in_process(tmp_path: Any, scene: dict[str, Any]) -> None:
    """JobRunner.run, which every executor calls, runs a coverage by its stored kind (the
    local workers and any other executor alike), fails a kind it does not know, and the
    store lists each kind apart."""
    from service.config import Settings
    from service.store import (COVERAGE, FAILED, PLAN, SUCCEEDED, NewJob, PartRecord,
                               SqlJobStore, new_job_id)
    from service.worker import JobRunner

    settings = Settings(data_dir=tmp_path).resolved()
    store = SqlJobStore(settings.database_url)
    store.create_schema()
    runner = JobRunner(settings, store)
    runner.artifacts.put("prt_f9", "source", scene["stl"], "model/stl")
    store.add_part(PartRecord(id="prt_f9", owner="", sha256="x", filename="f.stl", format="stl",
                              units="mm", size_bytes=len(scene["stl"]), triangle_count=1,
                              vertex_count=1, face_count=1, bounds=[[0, 0, 0], [1, 1, 1]],
                              watertight=True, created_at=time.time()))
    request = {**_body(scene, "prt_f9"), "kind": COVERAGE}
    cov, _ = store.create_job(NewJob(owner="", part_id="prt_f9", request=request,
                                     request_hash="c", id=new_job_id(COVERAGE)))
    odd, _ = store.create_job(NewJob(owner="", part_id="prt_f9", request_hash="o",
                                     request={**request, "kind": "survey"}, id="job_odd"))
    plan, _ = store.create_job(NewJob(owner="", part_id="prt_f9", request_hash="p",
                                      request={"part_id": "prt_f9", "target": {"face_id": 0}}))
    assert cov.id.startswith("cov_") and plan.id.startswith("pln_") and cov.kind == COVERAGE
    assert [j.id for j in store.list_jobs("", kind=COVERAGE)] == [cov.id]
    assert [j.id for j in store.list_jobs("", kind=PLAN)] == [plan.id, odd.id]
    assert len(store.list_jobs("")) == 3
    assert store.claim_next("test", None).id == cov.id  # type: ignore[union-attr]
    assert runner.run(cov.id, 1) == SUCCEEDED
    doc = json.loads(runner.artifacts.read(cov.id, "result.json") or b"{}")
    assert doc["coverage_id"] == cov.id and [v["id"] for v in doc["views"]] == ["view_0", "view_1"]
    assert (runner.artifacts.read(cov.id, "coverage.glb") or b"")[:4] == b"glTF"
    done = store.get_job(cov.id)
    assert done is not None and done.fraction == 1.0 and "set_cover" in done.stats["planner"]
    assert store.claim_next("test", None).id == odd.id  # type: ignore[union-attr]
    assert runner.run(odd.id, 1) == FAILED
    failed = store.get_job(odd.id)
    assert failed is not None and failed.error_kind == "unknown_job_kind"
    store.dispose()
