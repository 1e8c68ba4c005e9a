"""Issue 5 in the service: camera, constraints and roll in the plan request; viewpoints in the
result, as named nodes in the GLB, and synthetic camera images per viewpoint. Against a real
server (uvicorn in a subprocess)."""

from __future__ import annotations

import struct
from typing import Iterator

import cv2
import httpx
import numpy as np
import pytest

import planner.scenes
from planner.camera import Camera
from planner.exchange import GLTF_CAMERA_TO_OPENCV, viewpoint_node_matrix
from service.testing import ServerProcess, gltf_validator_report

CAMERA = Camera.javelin(width=240, height=192, pixel_size_mm=(6.4 / 240, 4.8 / 192),
                        name="half-javelin").to_dict()


@pytest.fixture(scope="module")
def server(tmp_path_factory: pytest.TempPathFactory) -> Iterator[ServerProcess]:
    with ServerProcess(tmp_path_factory.mktemp("svc-vp") / "data", workers=1) as srv:
        yield srv


@pytest.fixture(scope="module")
def http(server: ServerProcess) -> Iterator[httpx.Client]:
    with httpx.Client(base_url=server.url, timeout=120) as c:
        yield c


def wait(http: httpx.Client, plan_id: str, timeout: float = 120) -> dict:
    import time

    deadline = time.monotonic() + timeout
    while True:
        st = http.get(f"/v1/plans/{plan_id}").json()
        if st["status"] in ("succeeded", "failed", "canceled"):
            return st
        assert time.monotonic() < deadline, st
        time.sleep(0.1)


def assert_problem(r: httpx.Response, status: int) -> dict:
    assert r.status_code == status, r.text
    assert r.headers["content-type"].startswith("application/problem+json"), r.headers
    body = r.json()
    assert body["status"] == status and body["title"] and body["type"]
    return body


@pytest.fixture(scope="module")
def fig9(http: httpx.Client) -> dict:
    part, target, ws = planner.scenes.figure9()
    r = http.post("/v1/parts", params={"filename": "figure9.stl", "units": "mm"},
                  content=bytes(part.mesh.export(file_type="stl")))
    assert r.status_code in (200, 201), r.text
    body = {"part_id": r.json()["id"], "target": {"face_id": int(target.face_id)},
            "workspace": {"min": ws.lo.tolist(), "max": ws.hi.tolist()}}
    return {"body": body, "target": target}


@pytest.fixture(scope="module")
def vplan(http: httpx.Client, fig9: dict) -> dict:
    r = http.post("/v1/plans", json={**fig9["body"], "camera": CAMERA, "roll": 0.0})
    assert r.status_code == 202, r.text
    st = wait(http, r.json()["id"])
    assert st["status"] == "succeeded", st
    return st


def test_figure9_viewpoints_in_result(http: httpx.Client, vplan: dict, fig9: dict) -> None:
    res = http.get(f"/v1/plans/{vplan['id']}/result").json()
    vps = res["viewpoints"]
    comps = res["visible_region"]["components"]
    assert len(comps) == 2
    for c in comps:  # a comfortable and a critical viewpoint through each hole
        kinds = sorted(v["kind"] for v in vps if v["component"] == c["index"])
        assert kinds == ["comfortable", "critical"], vps
    assert res["camera"]["width"] == 240 and res["camera"]["name"] == "half-javelin"
    assert res["viewpoints_infeasible"] == []
    centre = fig9["target"].centroid
    for v in vps:
        T = np.array(v["camera2object"])
        assert T.shape == (4, 4) and np.allclose(T[:3, 3], v["position"])
        assert v["id"] == f"c{v['component']}-{v['kind']}"
        # the optical axis (camera z) passes through the target centre
        d = centre - T[:3, 3]
        assert np.linalg.norm(np.cross(T[:3, 2], d)) < 1e-6 * np.linalg.norm(d)
    crit = [v for v in vps if v["kind"] == "critical"]
    comf = [v for v in vps if v["kind"] == "comfortable"]
    assert all(v["clearance"] < 1e-3 for v in crit)
    assert all(v["clearance"] > 1.0 for v in comf)


def test_viewpoints_named_nodes_in_glb(http: httpx.Client, vplan: dict) -> None:
    res = http.get(f"/v1/plans/{vplan['id']}/result").json()
    r = http.get(f"/v1/plans/{vplan['id']}/regions.glb")
    assert r.status_code == 200 and r.headers["content-type"] == "model/gltf-binary"
    report = gltf_validator_report(r.content)
    assert report["issues"]["numErrors"] == 0, report["issues"]["messages"]
    length, _ = struct.unpack_from("<II", r.content, 12)
    import json

    doc = json.loads(r.content[20:20 + length])
    nodes = {n.get("name"): n for n in doc["nodes"]}
    assert {"part", "target", "visible_region", "occluded_region"} <= set(nodes)
    for v in res["viewpoints"]:
        node = nodes[v["id"]]
        M = np.array(node["matrix"], dtype=float).reshape(4, 4).T  # glTF: column-major
        want = viewpoint_node_matrix(v["camera2object"], "mm")
        assert np.allclose(M, want, atol=1e-9)
        # position in metres, Y up: part (x, y, z) mm -> glTF (x, z, -y) m
        x, y, z = np.array(v["position"]) / 1000.0
        assert np.allclose(M[:3, 3], [x, z, -y], atol=1e-12)
        # the node's -z (glTF camera forward) is the OpenCV optical axis, turned to Y up
        opt = np.array(v["camera2object"])[:3, 2]
        assert np.allclose(-M[:3, 2], [opt[0], opt[2], -opt[1]], atol=1e-9)
    extras = doc["scenes"][0]["extras"]
    assert {i["id"] for i in extras["viewpoints"]["items"]} == {v["id"] for v in res["viewpoints"]}
    assert np.allclose(np.diag(GLTF_CAMERA_TO_OPENCV), [1, -1, -1, 1])


def test_viewpoint_image_png(http: httpx.Client, vplan: dict) -> None:
    res = http.get(f"/v1/plans/{vplan['id']}/result").json()
    vid = next(v["id"] for v in res["viewpoints"] if v["kind"] == "comfortable")
    r = http.get(f"/v1/plans/{vplan['id']}/viewpoints/{vid}/image.png")
    assert r.status_code == 200, r.text
    assert r.headers["content-type"] == "image/png"
    img = cv2.imdecode(np.frombuffer(r.content, np.uint8), cv2.IMREAD_COLOR)
    assert img is not None and img.shape == (192, 240, 3)
    assert img.std() > 5  # a scene, not a blank image
    again = http.get(f"/v1/plans/{vplan['id']}/viewpoints/{vid}/image.png")
    assert again.status_code == 200 and again.content == r.content  # kept, not re-rendered

    body = assert_problem(http.get(f"/v1/plans/{vplan['id']}/viewpoints/c9-nowhere/image.png"),
                          404)
    assert body["kind"] == "unknown_viewpoint" and vid in body["detail"]
    assert_problem(http.get("/v1/plans/pln_nope/viewpoints/c0-critical/image.png"), 404)


def test_plan_without_viewpoints_and_default_camera(http: httpx.Client, fig9: dict) -> None:
    r = http.post("/v1/plans", json=fig9["body"])
    plain = wait(http, r.json()["id"])
    res = http.get(f"/v1/plans/{plain['id']}/result").json()
    assert res["viewpoints"] is None
    body = assert_problem(http.get(f"/v1/plans/{plain['id']}/viewpoints/c0-critical/image.png"),
                          409)
    assert body["kind"] == "no_viewpoints"

    r = http.post("/v1/plans", json={**fig9["body"], "viewpoints": True,
                                     "constraints": {"max_angle_deg": 60.0}})
    st = wait(http, r.json()["id"])
    assert st["status"] == "succeeded", st
    res = http.get(f"/v1/plans/{st['id']}/result").json()
    assert res["camera"]["width"] == 480 and res["camera"]["height"] == 384  # the default
    for v in res["viewpoints"]:
        assert v["constraints"]["max_angle"]["satisfied"] is True


def test_bad_camera_and_constraints_are_422(http: httpx.Client, fig9: dict) -> None:
    bad = dict(CAMERA)
    bad["camera_matrix"] = [[100.0, 1.0, 50.0], [0.0, 100.0, 50.0], [0.0, 0.0, 1.0]]  # skew
    body = assert_problem(http.post("/v1/plans", json={**fig9["body"], "camera": bad}), 422)
    assert "camera" in body["detail"].lower()
    assert_problem(http.post("/v1/plans", json={**fig9["body"], "camera": {"width": 10}}), 422)
    assert_problem(http.post("/v1/plans", json={**fig9["body"],
                                                "constraints": {"max_angle_deg": 120}}), 422)
