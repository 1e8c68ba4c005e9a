"""The part API pieces the web viewer (issue 15) needs, on the shared server:
GET /v1/parts/{id}/mesh.glb carries the planar face id of every triangle (a picked triangle
names its face), checked against the part's face list (areas, normals) and the planner's own
triangle-to-face map; and a part states the default workspace its plans use."""

from __future__ import annotations

from typing import Any

import httpx
import numpy as np
import pytest

import planner
import planner.scenes
from service.planning import FACE_ID_ATTRIBUTE
from service.testing import ServerProcess
from tests.service.helpers import assert_valid_glb, read_glb, submit, wait_final

COMPONENT = {5126: np.float32, 5125: np.uint32, 5123: np.uint16, 5121: np.uint8}
WIDTH = {"SCALAR": 1, "VEC3": 3}


def accessor(doc: dict[str, Any], blob: bytes, index: int) -> np.ndarray:
    acc = doc["accessors"][index]
    view = doc["bufferViews"][acc["bufferView"]]
    dtype = COMPONENT[acc["componentType"]]
    width = WIDTH[acc["type"]]
    offset = view.get("byteOffset", 0) + acc.get("byteOffset", 0)
    data = np.frombuffer(blob, dtype=dtype, count=acc["count"] * width, offset=offset)
    return data.reshape(acc["count"], width) if width > 1 else data


def test_every_triangle_names_its_planar_face(server: ServerProcess) -> None:
    part, target, _ = planner.scenes.figure9()
    stl = bytes(part.mesh.export(file_type="stl"))
    with httpx.Client(base_url=server.url, timeout=60) as http:
        info = http.post("/v1/parts?filename=f9.stl&units=mm", content=stl).json()
        faces, cursor = [], None
        while True:
            page = http.get(f"/v1/parts/{info['id']}/faces",
                            params={"limit": 10, **({"cursor": cursor} if cursor else {})}).json()
            faces += page["items"]
            cursor = page["next_cursor"]
            if cursor is None:
                break
        r = http.get(f"/v1/parts/{info['id']}/mesh.glb")
        assert r.status_code == 200 and r.headers["content-type"] == "model/gltf-binary"
        again = http.get(f"/v1/parts/{info['id']}/mesh.glb").content
    assert again == r.content  # kept as an artifact
    assert_valid_glb(r.content)

    doc, blob = read_glb(r.content)
    extras = doc["scenes"][0]["extras"]
    assert extras["visplan"]["part"]["face_id_attribute"] == FACE_ID_ATTRIBUTE
    (prim,) = doc["meshes"][0]["primitives"]
    pos = accessor(doc, blob, prim["attributes"]["POSITION"]).astype(float)
    face_attr = accessor(doc, blob, prim["attributes"][FACE_ID_ATTRIBUTE])
    tri = accessor(doc, blob, prim["indices"]).reshape(-1, 3)
    assert len(tri) == info["triangle_count"]
    ids = face_attr[tri]  # (n, 3)
    assert np.all(ids == ids[:, :1]), "a triangle's vertices disagree on its face"
    tri_face = ids[:, 0].astype(int)
    assert np.array_equal(ids[:, 0], tri_face)  # whole numbers
    assert sorted(set(tri_face)) == sorted(f["id"] for f in faces)

    # the same order as the planner's own map for these bytes
    local = planner.load_part(stl, file_type="stl", units="mm")
    assert np.array_equal(tri_face, local.triangle_face)

    # and each face's triangles are that face: area and normal (in glTF metres, Y up)
    conv = np.asarray(extras["conversion"]["part_to_gltf"], float)
    scale = extras["conversion"]["metres_per_part_unit"]
    rot = conv[:3, :3] / scale
    a, b, c = (pos[tri[:, k]] for k in range(3))
    cross = np.cross(b - a, c - a)
    area = 0.5 * np.linalg.norm(cross, axis=1)
    for f in faces:
        mine = tri_face == f["id"]
        assert np.count_nonzero(mine) == f["triangle_count"], f
        assert area[mine].sum() == pytest.approx(f["area"] * scale ** 2, rel=1e-6), f
        normals = cross[mine] / np.linalg.norm(cross[mine], axis=1, keepdims=True)
        assert np.allclose(normals, rot @ np.asarray(f["normal"], float), atol=1e-6), f
    # the target face of the Figure-9 scene is one of them, with its triangles
    assert np.count_nonzero(tri_face == target.face_id) >= 2


def test_default_workspace_is_the_one_plans_use(server: ServerProcess) -> None:
    part, target, _ = planner.scenes.figure9()
    stl = bytes(part.mesh.export(file_type="stl"))
    local = planner.load_part(stl, file_type="stl", units="mm")
    with httpx.Client(base_url=server.url, timeout=60) as http:
        info = http.post("/v1/parts?filename=f9.stl&units=mm", content=stl).json()
        box = info["default_workspace"]
        assert http.get(f"/v1/parts/{info['id']}").json()["default_workspace"] == box
        expected = planner.Workspace.around(local).to_dict()
        assert np.allclose(box["min"], expected["min"]) and np.allclose(box["max"],
                                                                        expected["max"])
        lo, hi = np.asarray(info["bounds"]["min"]), np.asarray(info["bounds"]["max"])
        side = np.asarray(box["max"]) - np.asarray(box["min"])
        assert np.allclose(side, 3 * (hi - lo).max())  # a cube, 3 x the largest extent
        assert np.allclose((np.asarray(box["max"]) + box["min"]) / 2, (lo + hi) / 2)
        # a plan without a workspace and one with this box give the same region
        volumes = []
        for extra in ({}, {"workspace": box}):
            plan = submit(http, info["id"], target.face_id, **extra)
            status = wait_final(http, plan)["status"]
            assert status == "succeeded", status
            result = http.get(f"/v1/plans/{plan}/result").json()
            volumes.append(result["visible_region"]["volume"])
    assert volumes[0] > 0 and volumes[0] == pytest.approx(volumes[1], rel=1e-9)
