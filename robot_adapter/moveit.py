"""MoveIt-friendly extras (issue 16): an SRDF for the robot description and the part as
``moveit_msgs/msg/CollisionObject`` dicts, so that an integrator can replay a plan in their
own ROS 2 / MoveIt 2 stack next to the URDF (``RobotDescription.to_urdf``) and the joint
program (``robot_adapter.trajectory.JointTrajectory.to_dict``).

The SRDF has the groups ``arm`` (the chain from the world link to the tool centre point
``tcp``) and ``tool`` (the gripper joint and the gripper and camera links), the end effector
``gripper`` (group ``tool`` on the flange), group states ``home`` (the description's home),
``open`` and ``closed``, and the link pairs whose collisions MoveIt should not check:
``Adjacent`` (joined by a joint, or the finger on the gripper body's rail) and ``Always`` (their solids overlap in every sampled
configuration, e.g. the ram and the carriage it slides through). Units: m, rad.
"""

from __future__ import annotations

from typing import Any, Sequence
from xml.sax.saxutils import escape

import fcl
import numpy as np
import trimesh
from scipy.spatial.transform import Rotation

from robot_adapter.description import RobotDescription
from robot_adapter.kinematics import Kinematics
from robot_adapter.solids import camera_solids, robot_solids
from robot_adapter.transforms import check_transform

__all__ = ["srdf", "self_collision_pairs", "pose_msg", "collision_object", "collision_objects",
           "COLLISION_OBJECT_TYPE"]

COLLISION_OBJECT_TYPE = "moveit_msgs/msg/CollisionObject"


def pose_msg(a2b: np.ndarray) -> dict[str, Any]:
    """``geometry_msgs/msg/Pose`` of a (4, 4) transform (position in m, unit quaternion)."""
    T = check_transform(a2b, "pose")
    x, y, z, w = Rotation.from_matrix(T[:3, :3]).as_quat()
    return {"position": {"x": float(T[0, 3]), "y": float(T[1, 3]), "z": float(T[2, 3])},
            "orientation": {"x": float(x), "y": float(y), "z": float(z), "w": float(w)}}


def collision_object(mesh: trimesh.Trimesh, object2world: np.ndarray, metres_per_unit: float = 1e-3,
                     object_id: str = "part", frame_id: str = "world") -> dict[str, Any]:
    """The part as a ``moveit_msgs/msg/CollisionObject`` (operation ADD): its mesh in the
    object frame scaled to metres (``shape_msgs/Mesh``), placed by ``pose`` =
    ``object2world`` in ``frame_id``."""
    if not (metres_per_unit > 0):
        raise ValueError("metres_per_unit must be positive")
    v = np.asarray(mesh.vertices, dtype=np.float64) * metres_per_unit
    f = np.asarray(mesh.faces, dtype=np.int64)
    identity = pose_msg(np.eye(4))
    return {
        "header": {"stamp": {"sec": 0, "nanosec": 0}, "frame_id": frame_id},
        "pose": pose_msg(object2world),
        "id": object_id,
        "type": {"key": "", "db": ""},
        "primitives": [], "primitive_poses": [],
        "meshes": [{"triangles": [{"vertex_indices": [int(a), int(b), int(c)]} for a, b, c in f],
                    "vertices": [{"x": float(p[0]), "y": float(p[1]), "z": float(p[2])} for p in v]}],
        "mesh_poses": [identity],
        "planes": [], "plane_poses": [],
        "subframe_names": [], "subframe_poses": [],
        "operation": 0,
    }


def self_collision_pairs(kin: Kinematics, q: np.ndarray, camera2gripper: np.ndarray | None = None) -> set[tuple[str, str]]:
    """Pairs of links (sorted names) whose solids overlap at joints ``q``."""
    robot = kin.robot
    solids = robot_solids(robot) + (camera_solids(robot) if camera2gripper is not None else [])
    L = kin.forward_chain(q)
    if camera2gripper is not None:
        L["camera"] = L[robot.tcp_link] @ camera2gripper
    objs = []
    for s in solids:
        g = fcl.Box(*s.dims) if s.shape == "box" else fcl.Cylinder(*s.dims)
        M = L[s.link] @ s.origin
        objs.append((s.link, fcl.CollisionObject(g, fcl.Transform(M[:3, :3].copy(), M[:3, 3].copy()))))
    out = set()
    for i in range(len(objs)):
        for j in range(i + 1, len(objs)):
            a, b = objs[i][0], objs[j][0]
            if a != b and fcl.collide(objs[i][1], objs[j][1], fcl.CollisionRequest(), fcl.CollisionResult()):
                out.add((min(a, b), max(a, b)))
    return out


def _adjacent(robot: RobotDescription, camera: bool) -> set[tuple[str, str]]:
    pairs = [(j.parent, j.child) for j in robot.joints]
    pairs += [(robot.arm[-1].child, robot.flange_link), (robot.flange_link, robot.tcp_link),
              (robot.flange_link, robot.gripper_body_link)]
    # the finger rides on the gripper body's guide rail: in contact by design
    pairs.append((robot.gripper_body_link, robot.gripper.child))
    if camera:
        pairs.append((robot.tcp_link, "camera"))
    return {(min(a, b), max(a, b)) for a, b in pairs}


def srdf(robot: RobotDescription, camera2gripper: np.ndarray | None = None, samples: int = 200,
         seed: int = 0) -> str:
    """SRDF XML for the robot (see the module docstring); the camera link is in the ``tool``
    group when ``camera2gripper`` is given (as in the URDF). ``samples`` random
    configurations decide the ``Always`` pairs."""
    kin = Kinematics(robot)
    c2g = None if camera2gripper is None else check_transform(camera2gripper, "camera2gripper")
    rng = np.random.default_rng(seed)
    always: set[tuple[str, str]] | None = None
    for q in rng.uniform(robot.lower, robot.upper, size=(samples, len(robot.joint_names))):
        hit = self_collision_pairs(kin, q, c2g)
        always = hit if always is None else always & hit
    adjacent = _adjacent(robot, c2g is not None)
    always = (always or set()) - adjacent
    tool_links = [robot.gripper_body_link, robot.gripper.child] + (["camera"] if c2g is not None else [])
    g = robot.gripper
    lines = ['<?xml version="1.0"?>',
             f'<robot name="{escape(robot.name)}">',
             f"  <!-- {escape(robot.title)}; generated by visplan robot_adapter.moveit; units m, rad -->",
             '  <group name="arm">',
             f'    <chain base_link="{escape(robot.world_link)}" tip_link="{escape(robot.tcp_link)}"/>',
             "  </group>",
             '  <group name="tool">',
             f'    <joint name="{escape(g.name)}"/>']
    lines += [f'    <link name="{escape(ln)}"/>' for ln in tool_links]
    lines += ["  </group>", '  <group_state name="home" group="arm">']
    lines += [f'    <joint name="{escape(j.name)}" value="{v:.17g}"/>' for j, v in zip(robot.arm, robot.home)]
    lines += ["  </group_state>",
              f'  <group_state name="open" group="tool"><joint name="{escape(g.name)}" value="{g.upper:.17g}"/></group_state>',
              f'  <group_state name="closed" group="tool"><joint name="{escape(g.name)}" value="{g.lower:.17g}"/></group_state>',
              f'  <end_effector name="gripper" parent_link="{escape(robot.flange_link)}" group="tool" parent_group="arm"/>']
    for reason, pairs in (("Adjacent", adjacent), ("Always", always)):
        lines += [f'  <disable_collisions link1="{escape(a)}" link2="{escape(b)}" reason="{reason}"/>'
                  for a, b in sorted(pairs)]
    lines.append("</robot>")
    return "\n".join(lines) + "\n"


def collision_objects(meshes: Sequence[tuple[str, trimesh.Trimesh]], object2world: np.ndarray,
                      metres_per_unit: float, frame_id: str = "world") -> list[dict[str, Any]]:
    """Several named meshes (part units, all at ``object2world``) as CollisionObjects."""
    return [collision_object(m, object2world, metres_per_unit, name, frame_id) for name, m in meshes]
