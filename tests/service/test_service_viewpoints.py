"""Issue 5 in the service: camera, constraints and roll in the plan request; viewpoints in the
result, as named nodes in the GLB, and synthetic camera images per viewpoint. Against the shared
server (uvicorn in a subprocess)."""

from __future__ import annotations

import cv2
import httpx
import numpy as np
import pytest

import planner.scenes
from planner.camera import Camera
from planner.exchange import GLTF_CAMERA_TO_OPENCV, viewpoint_node_matrix
from tests.service.helpers import assert_problem, assert_valid_glb, read_glb, wait_final

CAMERA = Camera.javelin(width=240, height=192, pixel_size_mm=(6.4 / 240, 4.8 / 192),
                        name="half-javelin").to_dict()


@pytest.fixture(scope="module")
def fig9(fig9_part: dict) -> dict:
    _, target, ws = planner.scenes.figure9()
    body = {"part_id": fig9_part["id"], "target": {"face_id": int(target.face_id)},
            "workspace": {"min": ws.lo.tolist(), "max": ws.hi.tolist()}}
    return {"body": body, "target": target}


@pytest.fixture(scope="module")
def vplan(http: httpx.Client, fig9: dict) -> dict:
    r = http.post("/v1/plans", json={**fig9["body"], "camera": CAMERA, "roll": 0.0})
    assert r.status_code == 202, r.text
    st = wait_final(http, r.json()["id"])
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
    assert_valid_glb(r.content)
    doc, _ = read_glb(r.content)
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
    plain = wait_final(http, r.json()["id"])
    res = http.get(f"/v1/plans/{plain['id']}/result").json()
    assert res["viewpoints"] is None
    body = assert_problem(http.get(f"/v1/plans/{plain['id']}/viewpoints/c0-critical/image.png"),
                          409)
    assert body["kind"] == "no_viewpoints"

    r = http.post("/v1/plans", json={**fig9["body"], "viewpoints": True,
                                     "constraints": {"max_angle_deg": 60.0}})
    st = wait_final(http, r.json()["id"])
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
