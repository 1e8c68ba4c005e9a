"""MoveIt-friendly extras (issue 16): the SRDF matches the URDF and disables only the link
pairs that are joined or always overlap, and the part as a ``moveit_msgs/msg/CollisionObject``
whose header, pose and mesh are the real ROS 2 Humble message types."""

from __future__ import annotations

import xml.etree.ElementTree as ET

import numpy as np
import pytest
import trimesh

from robot_adapter.calibration import DEFAULT_CAMERA2GRIPPER as X
from robot_adapter.moveit import collision_object, pose_msg, self_collision_pairs, srdf
from robot_adapter.transforms import make_transform, rotation_from_rpy
from tests.robot_adapter.helpers import KIN, ROBOT, TS, from_message, to_message

# moveit_msgs/msg/CollisionObject in ROS 2 Humble (moveit_msgs 2.2), field names
COLLISION_OBJECT_FIELDS = {"header", "pose", "id", "type", "primitives", "primitive_poses", "meshes",
                           "mesh_poses", "planes", "plane_poses", "subframe_names", "subframe_poses",
                           "operation"}


def test_srdf_groups_and_names_match_the_urdf() -> None:
    urdf = ET.fromstring(ROBOT.to_urdf(camera2gripper=X))
    links = {lk.get("name") for lk in urdf.findall("link")}
    joints = {j.get("name"): j for j in urdf.findall("joint")}
    root = ET.fromstring(srdf(ROBOT, camera2gripper=X))
    assert root.get("name") == urdf.get("name") == "crr"
    groups = {g.get("name"): g for g in root.findall("group")}
    assert set(groups) == {"arm", "tool"}
    chain = groups["arm"].find("chain")
    assert (chain.get("base_link"), chain.get("tip_link")) == ("world", "tcp")
    # the chain world -> tcp exists in the URDF, through every arm joint
    child_to_joint = {j.find("child").get("link"): j for j in joints.values()}
    link, passed = "tcp", []
    while link != "world":
        j = child_to_joint[link]
        passed.append(j.get("name"))
        link = j.find("parent").get("link")
    assert set(ROBOT.joint_names[:6]) <= set(passed) and "gripper" not in passed
    assert [j.get("name") for j in groups["tool"].findall("joint")] == ["gripper"]
    assert {lk.get("name") for lk in groups["tool"].findall("link")} <= links
    states = {s.get("name"): {j.get("name"): float(j.get("value")) for j in s.findall("joint")}
              for s in root.findall("group_state")}
    assert states["home"] == dict(zip(ROBOT.joint_names[:6], ROBOT.home[:6]))
    assert states["open"] == {"gripper": ROBOT.gripper.upper}
    ee = root.find("end_effector")
    assert ee.get("group") == "tool" and ee.get("parent_group") == "arm" and ee.get("parent_link") in links
    for d in root.findall("disable_collisions"):
        assert d.get("link1") in links and d.get("link2") in links and d.get("reason") in ("Adjacent", "Always")


def test_disabled_pairs_are_joined_or_always_overlap_and_home_is_collision_free() -> None:
    root = ET.fromstring(srdf(ROBOT, camera2gripper=X))
    disabled = {(d.get("link1"), d.get("link2")): d.get("reason") for d in root.findall("disable_collisions")}
    rng = np.random.default_rng(1)
    for q in rng.uniform(ROBOT.lower, ROBOT.upper, size=(40, 7)):
        hit = self_collision_pairs(KIN, q, X)
        for pair, reason in disabled.items():
            if reason == "Always":
                assert pair in hit, pair
    # at home nothing MoveIt checks is in collision
    assert self_collision_pairs(KIN, ROBOT.home, X) <= set(disabled)
    assert ("x_carriage", "z_column") in disabled  # the ram passes the bridge beam's carriage
    # pairs that can be apart stay checked: the moving jaw and the camera beside it
    assert ("camera", "gripper_finger") not in disabled


def test_part_as_a_collision_object() -> None:
    part = trimesh.creation.box([40.0, 30.0, 20.0])  # mm
    o2w = make_transform(rotation_from_rpy(0.0, 0.0, 0.35), [0.5, 0.35, 0.01])
    co = collision_object(part, o2w, 1e-3)
    assert set(co) == COLLISION_OBJECT_FIELDS and co["operation"] == 0 and co["id"] == "part"
    header = to_message("std_msgs/msg/Header", co["header"])
    assert header.frame_id == "world"
    pose = to_message("geometry_msgs/msg/Pose", co["pose"])
    mesh = to_message("shape_msgs/msg/Mesh", co["meshes"][0])
    raw = TS.serialize_cdr(mesh, "shape_msgs/msg/Mesh")
    assert from_message(TS.deserialize_cdr(raw, "shape_msgs/msg/Mesh")) == co["meshes"][0]
    assert len(mesh.triangles) == len(part.faces) and len(mesh.vertices) == len(part.vertices)
    # the pose's quaternion and position put the mesh (m) where the part is in the world
    from scipy.spatial.transform import Rotation

    q = pose.orientation
    R = Rotation.from_quat([q.x, q.y, q.z, q.w]).as_matrix()
    t = np.array([pose.position.x, pose.position.y, pose.position.z])
    v = np.array([[p.x, p.y, p.z] for p in mesh.vertices])
    world = v @ R.T + t
    expect = (part.copy().apply_scale(1e-3).apply_transform(o2w)).vertices
    assert np.abs(world - expect).max() < 1e-12
    assert co["mesh_poses"] == [pose_msg(np.eye(4))]
    with pytest.raises(ValueError):
        collision_object(part, o2w, 0.0)
