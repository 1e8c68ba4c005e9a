"""The visplan service end to end: a real server (uvicorn in a subprocess) driven over HTTP.

Whole flow on the Figure-9 scene and on a real part, GLB checked by the Khronos validator,
same-bytes dedup, idempotency, validation errors at submit time, pagination, problem+json
on 404/405/413/422, metrics, and the sync/async clients against the live server.
"""

from __future__ import annotations

import asyncio
import uuid
from typing import Iterator

import httpx
import numpy as np
import pytest

import planner.scenes
from service.client import ApiError, AsyncClient, Client
from service.testing import ServerProcess
from tests import MESH_DIR
from tests.service.helpers import assert_problem, assert_valid_glb, read_glb, wait_final

UPLOAD_LIMIT = 1_500_000  # bytes: the 2 MB ADIS16480.STL must be refused with 413


@pytest.fixture(scope="module")
def limited(tmp_path_factory: pytest.TempPathFactory) -> Iterator[httpx.Client]:
    """A server of its own for the 413 checks: an upload limit (VISPLAN_MAX_UPLOAD_BYTES)
    below a real part's size, which the shared server must not have. Everything else in
    this module runs on the shared ``server``."""
    data = tmp_path_factory.mktemp("svc-api-limited") / "data"
    with ServerProcess(data, workers=1, env={"VISPLAN_MAX_UPLOAD_BYTES": str(UPLOAD_LIMIT)}) as srv, \
            httpx.Client(base_url=srv.url, timeout=60) as c:
        yield c


@pytest.fixture(scope="module")
def figure9(fig9_stl: bytes) -> tuple[bytes, object, object]:
    _, target, workspace = planner.scenes.figure9()
    return fig9_stl, target, workspace


def glb_json(glb: bytes) -> dict:
    """The JSON chunk of a GLB."""
    return read_glb(glb)[0]


def test_figure9_whole_flow(http: httpx.Client, client: Client, fig9_part: dict,
                            figure9: tuple) -> None:
    _, target, workspace = figure9
    part = fig9_part
    assert part["id"].startswith("prt_") and len(part["sha256"]) == 64
    assert part["triangle_count"] > 0 and part["face_count"] > 0
    assert part["units"] == "mm"
    assert np.allclose(part["bounds"]["min"], [0, 0, 0]) and part["bounds"]["max"][2] > 0

    # the target face found through the paginated face list
    faces = list(client.faces(part["id"], page_size=7))
    assert len(faces) == part["face_count"] == len({f.id for f in faces})
    top = min(faces, key=lambda f: np.linalg.norm(np.array(f.centroid) - target.centroid)
              - 1e3 * (f.normal[2] > 0.99))
    assert np.allclose(top.normal, [0, 0, 1], atol=1e-6)

    ws = {"min": workspace.lo.tolist(), "max": workspace.hi.tolist()}
    r = http.post("/v1/plans", json={"part_id": part["id"], "target": {"face_id": top.id},
                                     "workspace": ws})
    assert r.status_code == 202, r.text
    assert r.headers["Location"] == f"/v1/plans/{r.json()['id']}"
    assert int(r.headers["Retry-After"]) >= 1
    plan_id = r.json()["id"]

    seen: list[tuple[float, str]] = []
    done = client.wait(plan_id, timeout=120, progress=lambda f, s: seen.append((f, s)))
    assert done.status.value == "succeeded" and done.error is None
    assert done.progress.fraction == 1.0
    assert seen and seen[-1][0] == 1.0
    fractions = [f for f, _ in seen]
    assert fractions == sorted(fractions)
    assert done.timings.run_seconds is not None and done.timings.planner.get("total", 0) > 0
    assert set(done.links.model_dump()) == {"self", "part", "cancel", "result", "regions_glb"}

    res = client.result(plan_id)
    # one viewing-region component through each hole of the enclosure's top
    assert len(res.visible_region.components) == 2
    assert res.visible_region.volume > 0 and res.occluded_region.volume > 0
    assert res.summary.regions is not None and res.summary.regions.visible.components
    assert res.stats.timings_s["total"] > 0 and res.stats.convex_regions

    glb = http.get(f"/v1/plans/{plan_id}/regions.glb")
    assert glb.status_code == 200 and glb.headers["content-type"] == "model/gltf-binary"
    report = assert_valid_glb(glb.content)
    assert report["info"]["drawCallCount"] >= 4  # part, target, visible, occluded
    doc = glb_json(glb.content)
    names = {n.get("name") for n in doc["nodes"]}
    assert {"part", "target", "visible_region", "occluded_region"} <= names, names
    extras = doc["scenes"][0]["extras"]
    assert "metres" in str(extras) and "Y up" in str(extras), extras
    blended = [m for m in doc["materials"] if m.get("alphaMode") == "BLEND"]
    assert len(blended) >= 2  # the regions are translucent

    mesh = http.get(f"/v1/parts/{part['id']}/mesh.glb")
    assert mesh.status_code == 200 and mesh.headers["content-type"] == "model/gltf-binary"
    assert_valid_glb(mesh.content)

    # the polygon form of the same target gives the same region
    poly = client.submit(part["id"], polygon=target.polygon.tolist(),
                         holes=[h.tolist() for h in target.holes], workspace=workspace)
    client.wait(poly.id, timeout=120)
    assert client.result(poly.id).visible_region.volume == pytest.approx(
        res.visible_region.volume, rel=1e-3)
    # prune_depth reaches the planner; a pruned plan is conservative (may even be empty)
    pruned = client.submit(part["id"], face_id=top.id, workspace=workspace, prune_depth=1)
    client.wait(pruned.id, timeout=120)
    pres = client.result(pruned.id)
    assert pres.summary.prune_depth == 1 and pres.prune_depth == 1
    assert res.decomposition and res.decomposition.trees
    assert res.decomposition.trees[0].loop_tree.kind == "material"
    assert 0 <= pres.visible_region.volume <= res.visible_region.volume * (1 + 1e-9)


def test_real_part_multipart(http: httpx.Client, client: Client) -> None:
    path = MESH_DIR / "angle_block.STL"
    r = http.post("/v1/parts", files={"file": (path.name, path.read_bytes(), "model/stl")},
                  data={"units": "mm"})
    assert r.status_code in (200, 201), r.text
    part = r.json()
    assert part["format"] == "stl" and part["filename"] == "angle_block.STL"
    faces = list(client.faces(part["id"]))
    biggest = max(faces, key=lambda f: f.area)
    plan = client.submit(part["id"], face_id=biggest.id)
    done = client.wait(plan.id, timeout=180)
    assert done.status.value == "succeeded"
    res = client.result(plan.id)
    assert res.visible_region.volume > 0 and res.visible_region.components
    assert_valid_glb(client.regions_glb(plan.id))


def test_same_bytes_same_part(http: httpx.Client, figure9: tuple, fig9_part: dict) -> None:
    stl = figure9[0]
    again = http.post("/v1/parts", files={"file": ("other-name.stl", stl)}, data={"units": "mm"})
    assert again.status_code == 200, again.text
    assert again.json()["id"] == fig9_part["id"]
    assert again.headers["Location"] == f"/v1/parts/{fig9_part['id']}"
    # the file name is not part of the identity; the units are
    assert http.post("/v1/parts?filename=x.stl&units=mm", content=stl).json()["id"] == fig9_part["id"]
    in_metres = http.post("/v1/parts?filename=x.stl&units=m", content=stl)
    assert in_metres.status_code == 201 and in_metres.json()["id"] != fig9_part["id"]
    # new bytes: a new part (201), then the same one again (200)
    other = (MESH_DIR / "round.stl").read_bytes()
    first = http.post("/v1/parts?filename=round.stl", content=other)
    second = http.post("/v1/parts?filename=round.stl", content=other)
    assert first.status_code in (200, 201)  # 200 if an earlier run of this module made it
    assert second.status_code == 200 and first.json()["id"] == second.json()["id"]
    assert http.get(f"/v1/parts/{first.json()['id']}").json()["sha256"] == first.json()["sha256"]


def test_idempotency_key(http: httpx.Client, fig9_part: dict) -> None:
    key = uuid.uuid4().hex
    body = {"part_id": fig9_part["id"], "target": {"face_id": 0}}
    a = http.post("/v1/plans", json=body, headers={"Idempotency-Key": key})
    b = http.post("/v1/plans", json=body, headers={"Idempotency-Key": key})
    assert a.status_code == b.status_code == 202
    assert a.json()["id"] == b.json()["id"]
    assert a.headers["Location"] == b.headers["Location"]
    c = http.post("/v1/plans", json={**body, "target": {"face_id": 1}},
                  headers={"Idempotency-Key": key})
    p = assert_problem(c, 422)
    assert p["kind"] == "idempotency_conflict" and key in p["detail"]
    # without a key every submission is a new job
    d = http.post("/v1/plans", json=body)
    assert d.status_code == 202 and d.json()["id"] != a.json()["id"]


@pytest.mark.parametrize("change, kind", [
    ({"target": {"face_id": 100000}}, "unknown_face"),
    ({"target": {"polygon": [[0, 0, 0], [10, 0, 0], [10, 10, 5], [0, 10, 0]]}}, "non_planar"),
    ({"target": {"polygon": [[0, 0, 0], [1, 1, 0], [2, 2, 0]]}}, None),  # collinear
    ({"target": {"polygon": [[0, 0, 0], [10, 10, 0], [10, 0, 0], [0, 10, 0]]}}, None),  # bowtie
    ({"workspace": {"min": [10, 10, 10], "max": [0, 0, 0]}}, None),  # inverted
    ({"part_id": "prt_doesnotexist"}, "unknown_part"),
    ({"occluder_part_ids": ["prt_doesnotexist"]}, "unknown_part"),
    ({"target": {"face_id": 1, "polygon": [[0, 0, 0]]}}, "invalid_request"),
    ({"prune_depth": 0}, "invalid_request"),
])
def test_invalid_plans_are_422_at_once(http: httpx.Client, fig9_part: dict, change: dict,
                                       kind: str | None) -> None:
    body = {"part_id": fig9_part["id"], "target": {"face_id": 0}, **change}
    before = http.get("/v1/plans", params={"limit": 200}).json()["items"]
    p = assert_problem(http.post("/v1/plans", json=body), 422)
    if kind:
        assert p["kind"] == kind, p
    after = http.get("/v1/plans", params={"limit": 200}).json()["items"]
    assert len(after) == len(before), "an invalid request must not create a job"


def test_a_target_facing_into_the_part_fails_its_job_with_the_reason(http: httpx.Client, fig9_part: dict) -> None:
    """A polygon target on a face but wound backwards (its front in the part's material)
    passes the request's checks, which do not read the mesh; its job fails with the
    planner's ``faces_into_part`` and a message that says what to do, and the same polygon
    the right way round plans."""
    faces = http.get(f"/v1/parts/{fig9_part['id']}/faces", params={"limit": 200}).json()["items"]
    face = max((f for f in faces if f["loop_count"] == 1), key=lambda f: f["area"])
    n, c = np.asarray(face["normal"]), np.asarray(face["centroid"])
    u = np.cross(n, [1.0, 0.0, 0.0] if abs(n[0]) < 0.9 else [0.0, 1.0, 0.0])
    u /= np.linalg.norm(u)
    v = np.cross(n, u)
    r = 0.1 * np.sqrt(face["area"])
    # a small triangle about the face's centroid, counter-clockwise seen from outside
    polygon = [(c + r * (np.cos(a) * u + np.sin(a) * v)).tolist() for a in (0.0, 2.1, 4.2)]
    body = {"part_id": fig9_part["id"], "target": {"polygon": polygon[::-1]}}
    r = http.post("/v1/plans", json=body)
    assert r.status_code == 202, r.text
    st = wait_final(http, r.json()["id"])
    assert st["status"] == "failed" and st["error"]["kind"] == "faces_into_part", st
    assert "counter-clockwise" in st["error"]["message"], st["error"]
    ok = http.post("/v1/plans", json={**body, "target": {"polygon": polygon}})
    assert wait_final(http, ok.json()["id"])["status"] == "succeeded"


def test_problem_json_errors(http: httpx.Client, limited: httpx.Client, fig9_part: dict) -> None:
    assert_problem(http.get("/v1/plans/pln_nope"), 404)
    assert_problem(http.get("/v1/parts/prt_nope"), 404)
    assert_problem(http.get("/v1/parts/prt_nope/faces"), 404)
    assert_problem(http.get("/no/such/route"), 404)
    p = assert_problem(http.put(f"/v1/parts/{fig9_part['id']}"), 405)
    assert "allow" in {k.lower() for k in http.delete("/v1/plans").headers}
    assert p["type"].startswith("urn:visplan:problem:")
    # 413: a file over the limit, refused from Content-Length and from a streamed body
    big = (MESH_DIR / "ADIS16480.STL").read_bytes()
    assert len(big) > UPLOAD_LIMIT
    assert assert_problem(limited.post("/v1/parts?filename=a.stl", content=big), 413)["kind"] == "too_large"

    def chunks() -> Iterator[bytes]:
        for i in range(0, len(big), 65536):
            yield big[i:i + 65536]

    assert_problem(limited.post("/v1/parts?filename=a.stl", content=chunks()), 413)
    assert_problem(limited.post("/v1/parts", files={"file": ("a.stl", big)}), 413)
    # 422: unreadable, empty, unknown format, unknown units, bad JSON, bad cursor
    p = assert_problem(http.post("/v1/parts?filename=junk.stl", content=b"\x00garbage" * 7), 422)
    assert p["kind"] in ("unreadable", "no_faces", "empty")
    assert_problem(http.post("/v1/parts?filename=junk.ply", content=b"ply\nformat nonsense\n"), 422)
    assert assert_problem(http.post("/v1/parts?filename=e.stl", content=b""), 422)["kind"] == "empty"
    p = assert_problem(http.post("/v1/parts", content=b"solid x\nendsolid x\n",
                                 headers={"Content-Type": "application/octet-stream"}), 422)
    assert p["kind"] == "unsupported_format" and "extension" in p["detail"]
    assert_problem(http.post("/v1/parts?filename=a.stl&units=furlong", content=b"solid"), 422)
    p = assert_problem(http.post("/v1/plans", content=b"{not json",
                                 headers={"Content-Type": "application/json"}), 422)
    assert p["errors"]
    assert_problem(http.get("/v1/plans", params={"cursor": "!!"}), 422)
    assert_problem(http.get("/v1/plans", params={"status": "bogus"}), 422)
    assert_problem(http.get(f"/v1/parts/{fig9_part['id']}/faces", params={"limit": 0}), 422)
    # 409: result of a plan that has none
    r = http.post("/v1/plans", json={"part_id": fig9_part["id"], "target": {"face_id": 0}})
    plan_id = r.json()["id"]
    http.post(f"/v1/plans/{plan_id}/cancel")
    st = http.get(f"/v1/plans/{plan_id}").json()["status"]
    if st == "canceled":
        assert_problem(http.get(f"/v1/plans/{plan_id}/result"), 409)
        assert_problem(http.get(f"/v1/plans/{plan_id}/regions.glb"), 409)


def test_pagination(http: httpx.Client, client: Client, fig9_part: dict) -> None:
    # faces: pages of 4 cover every face exactly once
    ids, cursor, pages = [], None, 0
    while True:
        params = {"limit": 4, **({"cursor": cursor} if cursor else {})}
        page = http.get(f"/v1/parts/{fig9_part['id']}/faces", params=params).json()
        assert len(page["items"]) <= 4 and page["total"] == fig9_part["face_count"]
        ids += [f["id"] for f in page["items"]]
        pages += 1
        cursor = page["next_cursor"]
        if not cursor:
            break
    assert sorted(ids) == list(range(fig9_part["face_count"])) and pages > 1
    # plans: newest first, cursor pages without overlap, status filter
    made = [client.submit(fig9_part["id"], face_id=i).id for i in range(3)]
    listed: list[str] = []
    cursor = None
    while True:
        params = {"limit": 2, **({"cursor": cursor} if cursor else {})}
        page = http.get("/v1/plans", params=params).json()
        assert len(page["items"]) <= 2
        listed += [p["id"] for p in page["items"]]
        cursor = page["next_cursor"]
        if not cursor:
            break
    assert len(listed) == len(set(listed))
    assert listed[:3] == made[::-1]
    for pid in made:
        client.wait(pid, timeout=120)
    ok = [p.id for p in client.plans(status="succeeded", page_size=3)]
    assert set(made) <= set(ok)
    assert all(p.status.value in ("failed", "canceled")
               for p in client.plans(status=["failed", "canceled"]))


def test_health_ready_metrics(http: httpx.Client) -> None:
    assert http.get("/healthz").json()["status"] == "ok"
    ready = http.get("/readyz").json()
    assert ready["status"] == "ok" and ready["checks"]["store"] == "ok"
    text = http.get("/metrics").text
    for name in ('visplan_jobs{state="succeeded"}', "visplan_queue_depth",
                 "visplan_job_duration_seconds_bucket", "visplan_workers_alive",
                 "visplan_http_request_duration_seconds_bucket"):
        assert name in text, name
    succeeded = [l for l in text.splitlines() if l.startswith('visplan_jobs{state="succeeded"}')]
    assert float(succeeded[0].split()[-1]) >= 1


def test_openapi_has_examples_for_every_body(http: httpx.Client) -> None:
    spec = http.get("/openapi.json").json()
    schemas = spec["components"]["schemas"]
    for path, item in spec["paths"].items():
        for method, op in item.items():
            body = op.get("requestBody")
            if body:
                for media, content in body["content"].items():
                    ref = content.get("schema", {}).get("$ref", "")
                    has = "example" in content or "examples" in content or (
                        ref and "examples" in schemas[ref.rsplit("/", 1)[1]])
                    assert has, f"{method} {path} {media} has no example"
            for code, resp in op["responses"].items():
                for media, content in resp.get("content", {}).items():
                    if code.startswith(("4", "5")):
                        assert media == "application/problem+json", (path, code)
                    ref = content.get("schema", {}).get("$ref")
                    if ref and media == "application/json":
                        name = ref.rsplit("/", 1)[1]
                        assert "examples" in schemas[name], name


def test_async_client(server: ServerProcess, fig9_part: dict) -> None:
    async def main() -> None:
        async with AsyncClient(server.url) as c:
            part = await c.get_part(fig9_part["id"])
            faces = [f async for f in c.faces(part.id, page_size=5)]
            assert len(faces) == part.face_count
            plans = await asyncio.gather(*(c.submit(part.id, face_id=f.id) for f in faces[:2]))
            done = await asyncio.gather(*(c.wait(p.id, timeout=120) for p in plans))
            assert all(d.status.value == "succeeded" for d in done)
            assert (await c.result(done[0].id)).plan_id == done[0].id
            assert (await c.regions_glb(done[0].id))[:4] == b"glTF"
            with pytest.raises(ApiError) as e:
                await c.get_plan("pln_missing")
            assert e.value.status == 404 and e.value.kind == "unknown_plan"

    asyncio.run(main())
