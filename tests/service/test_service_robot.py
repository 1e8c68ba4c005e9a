"""Issue 6 in the service: robot descriptions, hand-eye calibration, object localization and
joint programs for a plan's viewpoints, against the shared server (uvicorn in a subprocess)."""

from __future__ import annotations

import math

import httpx
import numpy as np
import pytest

import planner.scenes
from planner.camera import Camera
from robot_adapter.transforms import (
    compose,
    invert,
    make_transform,
    rotation_distance,
    rotation_from_rpy,
    transform_distance,
)
from service.testing import ServerProcess
from tests.service.helpers import assert_problem, submit, wait_final

X_TRUE = make_transform(rotation_from_rpy(0.05, -0.08, 1.2), [0.055, -0.02, -0.04])
TARGET2WORLD = make_transform(rotation_from_rpy(0.0, 0.0, 0.3), [0.6, 0.4, 0.0])


def test_robots_list(http: httpx.Client) -> None:
    r = http.get("/v1/robots")
    assert r.status_code == 200, r.text
    crr = next(x for x in r.json()["items"] if x["name"] == "crr")
    assert crr["joint_names"] == ["x", "y", "z", "yaw", "pitch", "roll", "gripper"]
    assert all("lower" in j and "upper" in j for j in crr["joints"])


def test_robot_urdf(http: httpx.Client, tmp_path) -> None:
    import shutil
    import subprocess

    from robot_adapter.calibration import DEFAULT_CAMERA2GRIPPER
    from robot_adapter.description import load_robot

    r = http.get("/v1/robots/crr/urdf")
    assert r.status_code == 200, r.text
    assert r.headers["content-type"].startswith("application/xml")
    assert r.text == load_robot("crr").to_urdf(camera2gripper=DEFAULT_CAMERA2GRIPPER)
    f = tmp_path / "crr.urdf"
    f.write_bytes(r.content)
    exe = shutil.which("check_urdf")
    assert exe, "check_urdf is missing: apt-get install liburdfdom-tools (.ci/run does)"
    assert subprocess.run([exe, str(f)], capture_output=True).returncode == 0
    mount = make_transform(np.eye(3), [0.0, 0.05, -0.02])
    r = http.get("/v1/robots/crr/urdf",
                 params={"camera2gripper": ",".join(str(v) for v in mount.reshape(-1))})
    assert r.text == load_robot("crr").to_urdf(camera2gripper=mount)
    r = http.get("/v1/robots/crr/urdf", params={"camera": "false"})
    assert r.status_code == 200 and 'link name="camera"' not in r.text
    body = assert_problem(http.get("/v1/robots/nope/urdf"), 404)
    assert body["kind"] == "unknown_robot"
    from robot_adapter.moveit import srdf

    r = http.get("/v1/robots/crr/srdf")
    assert r.status_code == 200 and r.headers["content-type"].startswith("application/xml")
    assert r.text == srdf(load_robot("crr"), camera2gripper=DEFAULT_CAMERA2GRIPPER)
    assert assert_problem(http.get("/v1/robots/nope/srdf"), 404)["kind"] == "unknown_robot"
    assert_problem(http.get("/v1/robots/crr/urdf", params={"camera2gripper": "1,2"}), 422)
    assert_problem(http.get("/v1/robots/crr/urdf",
                            params={"camera2gripper": ",".join(["2"] * 16)}), 422)


def _pairs(gripper_poses: list[np.ndarray]) -> list[dict]:
    # the target is fixed in the world: target2camera = inv(X) inv(G) target2world
    return [{"gripper2base": G.tolist(),
             "target2camera": compose(invert(X_TRUE), invert(G), TARGET2WORLD).tolist()}
            for G in gripper_poses]


def test_hand_eye_recovers_known_transform(http: httpx.Client) -> None:
    rng = np.random.default_rng(7)
    poses = [make_transform(rotation_from_rpy(*rng.uniform(-0.4, 0.4, 3)),
                            [0.6, 0.4, 0.4] + rng.uniform(-0.1, 0.1, 3)) for _ in range(8)]
    r = http.post("/v1/calibrations/hand-eye", json={"pairs": _pairs(poses)})
    assert r.status_code == 200, r.text
    out = r.json()
    dt, dr = transform_distance(np.array(out["camera2gripper"]), X_TRUE)
    assert dt < 1e-6 and math.degrees(dr) < 1e-4, (dt, dr)
    assert np.allclose(out["target2world"], TARGET2WORLD, atol=1e-6)
    assert out["n_poses"] == 8 and out["method"] == "tsai"
    assert out["residuals"]["target_translation_rms"] < 1e-6


def test_hand_eye_refuses_pure_translations(http: httpx.Client) -> None:
    poses = [make_transform(np.eye(3), [0.5 + 0.05 * i, 0.4, 0.3 + 0.02 * i]) for i in range(5)]
    body = assert_problem(http.post("/v1/calibrations/hand-eye", json={"pairs": _pairs(poses)}),
                          422)
    assert body["kind"] == "degenerate_motion" and body["reason"] == "pure_translation"
    assert "pure translation" in body["detail"]
    # not a rigid transform: 422 too, never a 500
    bad = _pairs(poses[:3])
    bad[0]["gripper2base"] = [[2, 0, 0, 0], [0, 1, 0, 0], [0, 0, 1, 0], [0, 0, 0, 1]]
    assert_problem(http.post("/v1/calibrations/hand-eye", json={"pairs": bad}), 422)


def test_localization_recovers_known_pose(http: httpx.Client) -> None:
    cam = Camera.javelin()
    o2c = make_transform(rotation_from_rpy(math.pi + 0.15, -0.1, 0.4), [0.01, -0.005, 0.3])
    feats = np.array([[0, 0, 0], [0.04, 0, 0], [0.04, 0.03, 0], [0, 0.03, 0], [0.02, 0.015, 0],
                      [0.03, 0.005, 0]], float)
    px = cam.project_from(invert(o2c), feats)
    body = {"camera": cam.to_dict(), "object_points": feats.tolist(),
            "image_points": px.tolist(), "visible_normal": [0, 0, 1]}
    r = http.post("/v1/localizations", json=body)
    assert r.status_code == 200, r.text
    out = r.json()
    dt, dr = transform_distance(np.array(out["object2camera"]), o2c)
    assert dt < 1e-6 and dr < 1e-6, (dt, dr)
    assert out["object2world"] is None and out["planar"] is True and out["rms_px"] < 1e-3

    G = make_transform(rotation_from_rpy(math.pi, 0.0, 0.2), [0.6, 0.4, 0.5])
    r = http.post("/v1/localizations", json={**body, "gripper2world": G.tolist(),
                                             "camera2gripper": X_TRUE.tolist()})
    assert r.status_code == 200, r.text
    dt, dr = transform_distance(np.array(r.json()["object2world"]), compose(G, X_TRUE, o2c))
    assert dt < 1e-6 and dr < 1e-6  # equation 4
    assert_problem(http.post("/v1/localizations", json={**body, "gripper2world": G.tolist()}),
                   422)
    assert_problem(http.post("/v1/localizations", json={**body, "object_points": [[0, 0, 0]] * 4}),
                   422)


@pytest.fixture(scope="module")
def vplan(http: httpx.Client, fig9_part: dict) -> dict:
    _, target, ws = planner.scenes.figure9()
    pid = submit(http, fig9_part["id"], int(target.face_id),
                 workspace={"min": ws.lo.tolist(), "max": ws.hi.tolist()}, viewpoints=True)
    st = wait_final(http, pid)
    assert st["status"] == "succeeded", st
    return {"id": pid, "result": http.get(f"/v1/plans/{pid}/result").json()}


def test_robot_program_for_plan_viewpoints(http: httpx.Client, vplan: dict) -> None:
    r = http.get(f"/v1/plans/{vplan['id']}/robot-program", params={"robot": "crr"})
    assert r.status_code == 200, r.text
    prog = r.json()
    assert prog["format"] == "visplan-robot-program/2" and prog["frame_id"] == "world"
    ctrls = {c["name"]: c["joint_trajectory"] for c in prog["controllers"]}
    assert ctrls["arm_controller"]["joint_names"] == ["x", "y", "z", "yaw", "pitch", "roll"]
    assert ctrls["gripper_controller"]["joint_names"] == ["gripper"]
    arm = ctrls["arm_controller"]
    assert set(arm) == {"header", "joint_names", "points"}
    ids = [v["id"] for v in vplan["result"]["viewpoints"]]
    assert [v["id"] for v in prog["views"]] == ids
    reachable = [v for v in prog["views"] if v["reachable"]]
    assert reachable, prog["views"]
    times = [p["time_from_start"]["sec"] + 1e-9 * p["time_from_start"]["nanosec"]
             for p in arm["points"]]
    assert len(times) > 2 and times == sorted(times) and times[0] == 0.0
    assert all(len(p["positions"]) == len(p["velocities"]) == len(p["accelerations"]) == 6
               and p["effort"] == [] for p in arm["points"])
    labels = [w["label"] for w in prog["waypoints"]]
    for v in reachable:
        assert f"view:{v['id']}" in labels and len(v["joints"]) == 7
        # the program stops at the view's joints
        idx = next(w["indices"]["arm_controller"] for w in prog["waypoints"]
                   if w["label"] == f"view:{v['id']}")
        assert np.allclose(arm["points"][idx]["positions"], v["joints"][:6], atol=1e-9)
    # where the camera is at each waypoint and on the way there, in the part's frame and
    # units: at a view, the plan's viewpoint (the roll about the axis aside)
    by_id = {v["id"]: v for v in vplan["result"]["viewpoints"]}
    for k, w in enumerate(prog["waypoints"]):
        c2o = np.array(w["camera2object"])
        assert c2o.shape == (4, 4) and np.allclose(c2o[:3, :3] @ c2o[:3, :3].T, np.eye(3))
        track = np.array(w["camera_track"])
        if k == 0:
            assert len(track) == 0
            continue
        assert np.allclose(track[0], np.array(prog["waypoints"][k - 1]["camera2object"])[:3, 3])
        assert np.allclose(track[-1], c2o[:3, 3])
        kind, _, vid = w["label"].partition(":")
        if kind == "view":
            vp = np.array(by_id[vid]["camera2object"])
            assert np.allclose(c2o[:3, 3], vp[:3, 3], atol=1e-6)
            assert np.allclose(c2o[:3, 2], vp[:3, 2], atol=1e-9)
    # the planning scene: the part as a MoveIt collision object at object2world, metres
    scene = prog["planning_scene"]
    assert scene["message_type"] == "moveit_msgs/msg/CollisionObject"
    co = scene["collision_objects"][0]
    assert co["id"] == "part" and co["header"]["frame_id"] == "world" and co["operation"] == 0
    part, _, _ = planner.scenes.figure9()
    assert len(co["meshes"][0]["triangles"]) == len(part.mesh.faces)
    v = np.array([[p["x"], p["y"], p["z"]] for p in co["meshes"][0]["vertices"]])
    assert np.allclose(v, part.mesh.vertices * 1e-3)
    assert http.get(f"/v1/plans/{vplan['id']}/robot-program",
                    params={"planning_scene": "false"}).json()["planning_scene"] is None
    # the moves were checked against the part: the bodies keep the margin at every view
    assert prog["collision"]["checked"] and "camera/camera_body" in prog["collision"]["bodies"]
    assert all(v["clearance"] >= prog["collision"]["margin"] for v in reachable)
    # the body round-trips into the robot adapter's program and the simulated robot runs it
    from robot_adapter import SimulatedCRR
    from robot_adapter.trajectory import JointTrajectory
    rep = SimulatedCRR().execute(JointTrajectory.from_dict(prog))
    assert [f"view:{v.label}" for v in rep.views] == [f"view:{v['id']}" for v in reachable]

    # the part far beyond the gantry's travel: every view unreachable, named joint, no 500
    far = make_transform(np.eye(3), [5.0, 0.35, 0.0])
    r = http.get(f"/v1/plans/{vplan['id']}/robot-program",
                 params={"object2world": ",".join(str(x) for x in far.reshape(-1))})
    assert r.status_code == 200, r.text
    views = r.json()["views"]
    assert all(not v["reachable"] and v["error"]["joint"] in ("x", "y", "z", "yaw", "pitch", "roll")
               for v in views), views
    assert any(v["error"]["joint"] == "x" for v in views)

    # a camera mount that puts the gripper's tool centre point on the target when the camera
    # is at the view: the jaws would go into the part, so those views are reported
    _, target, _ = planner.scenes.figure9()
    c2o = np.array(vplan["result"]["viewpoints"][0]["camera2object"])
    reach_m = np.linalg.norm(c2o[:3, 3] - np.asarray(target.centroid)) * 1e-3  # mm -> m
    mount = make_transform(np.eye(3), [0.0, 0.0, -reach_m])  # camera2gripper: TCP ahead
    r = http.get(f"/v1/plans/{vplan['id']}/robot-program",
                 params={"camera2gripper": ",".join(str(x) for x in mount.reshape(-1))})
    assert r.status_code == 200, r.text
    first = r.json()["views"][0]
    assert not first["reachable"] and first["error"]["kind"] == "collision", first
    assert "the part" in first["error"]["message"] and first["clearance"] < 0.003

    # one problem type for a bad matrix, malformed or not rigid
    short = assert_problem(http.get(f"/v1/plans/{vplan['id']}/robot-program",
                                    params={"object2world": "1,2,3"}), 422)
    scaled = assert_problem(http.get(f"/v1/plans/{vplan['id']}/robot-program", params={
        "camera2gripper": "2,0,0,0,0,2,0,0,0,0,2,0,0,0,0,1"}), 422)
    assert short["type"] == scaled["type"] == "urn:visplan:problem:bad-transform", (short, scaled)
    assert short["kind"] == scaled["kind"] == "bad_transform"
    assert_problem(http.get(f"/v1/plans/{vplan['id']}/robot-program",
                            params={"robot": "nope"}), 404)
    assert_problem(http.get("/v1/plans/pln_nope/robot-program"), 404)


def test_python_clients(server: ServerProcess, vplan: dict) -> None:
    import asyncio

    from service.client import ApiError, AsyncClient, Client

    rng = np.random.default_rng(3)
    poses = [make_transform(rotation_from_rpy(*rng.uniform(-0.4, 0.4, 3)),
                            [0.6, 0.4, 0.4] + rng.uniform(-0.1, 0.1, 3)) for _ in range(4)]
    with Client(server.url) as c:
        assert "crr" in [r["name"] for r in c.robots()]
        out = c.hand_eye(_pairs(poses))
        assert rotation_distance(np.array(out["camera2gripper"])[:3, :3], X_TRUE[:3, :3]) < 1e-6
        with pytest.raises(ApiError) as e:
            c.hand_eye(_pairs([make_transform(np.eye(3), [0.1 * i, 0, 0]) for i in range(3)]))
        assert e.value.status == 422 and e.value.kind == "degenerate_motion"
        prog = c.robot_program(vplan["id"], camera2gripper=X_TRUE)
        assert np.allclose(prog["camera2gripper"], X_TRUE)
        from robot_adapter.description import load_robot
        urdf = c.robot_file("crr", "urdf", camera2gripper=X_TRUE)
        assert urdf == load_robot("crr").to_urdf(camera2gripper=X_TRUE)
        assert 'link name="camera"' not in c.robot_file("crr", "srdf", camera=False)
        with pytest.raises(ApiError) as e:
            c.robot_file("nope")
        assert e.value.status == 404
        png = c.viewpoint_image(vplan["id"], vplan["result"]["viewpoints"][0]["id"])
        assert png[:8] == b"\x89PNG\r\n\x1a\n"

    async def go() -> None:
        async with AsyncClient(server.url) as ac:
            assert (await ac.robots())[0]["joint_names"]
            prog = await ac.robot_program(vplan["id"])
            assert prog["controllers"][0]["joint_trajectory"]["joint_names"][0] == "x"
            assert (await ac.robot_file("crr", "urdf")).startswith("<?xml")

    asyncio.run(go())
