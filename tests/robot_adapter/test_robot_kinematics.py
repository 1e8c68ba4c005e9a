"""CRR description, forward/inverse kinematics, camera-roll search, URDF export."""

from __future__ import annotations

import json
import math
import xml.etree.ElementTree as ET

import numpy as np
import pytest

from planner.camera import look_at, optical_axis_error
from robot_adapter.calibration import DEFAULT_CAMERA2GRIPPER
from robot_adapter.description import ROBOTS_DIR, available_robots, load_robot, robot_from_dict
from robot_adapter.errors import RobotDescriptionError, Unreachable
from robot_adapter.kinematics import Kinematics
from robot_adapter.transforms import (
    invert,
    make_transform,
    rot_y,
    rot_z,
    rotation_from_axis_angle,
    rotation_from_rpy,
    transform_distance,
    transform_from_rpy,
)
from tests.robot_adapter.helpers import KIN, ROBOT


def test_description_is_a_file_with_documented_sources():
    assert "crr" in available_robots()
    raw = json.loads((ROBOTS_DIR / "crr.json").read_text())
    assert ROBOT.joint_names == ["x", "y", "z", "yaw", "pitch", "roll", "gripper"]
    assert [j.type for j in ROBOT.joints] == ["prismatic"] * 3 + ["revolute"] * 3 + ["prismatic"]
    assert ROBOT.sources and "NOT manufacturer data" in " ".join(ROBOT.sources)
    assert raw["joints"][0]["upper"] == ROBOT.upper[0]
    assert np.all(ROBOT.max_velocity > 0) and np.all(ROBOT.lower < ROBOT.upper)
    assert KIN.within_limits(ROBOT.home)
    # home: tool straight down
    g = KIN.forward(ROBOT.home)
    assert np.allclose(g[:3, 2], [0, 0, -1])


def test_bad_descriptions_are_rejected():
    raw = json.loads((ROBOTS_DIR / "crr.json").read_text())
    bad = json.loads(json.dumps(raw))
    bad["joints"][1]["lower"] = 2.0
    with pytest.raises(RobotDescriptionError):
        robot_from_dict(bad)
    bad = json.loads(json.dumps(raw))
    bad["joints"][4]["origin"]["xyz"] = [0.0, 0.0, 0.05]  # wrist axes no longer intersect
    with pytest.raises(RobotDescriptionError, match="intersect"):
        Kinematics(robot_from_dict(bad))
    with pytest.raises(RobotDescriptionError):
        load_robot("no-such-robot")


def _random_joints(rng: np.random.Generator, n: int) -> np.ndarray:
    return rng.uniform(ROBOT.lower, ROBOT.upper, size=(n, len(ROBOT.joint_names)))


def test_fk_matches_the_generic_chain():
    rng = np.random.default_rng(0)
    for q in _random_joints(rng, 200):
        assert np.abs(KIN.forward(q) - KIN.forward_chain(q)["tcp"]).max() < 1e-14


def test_ik_then_fk_returns_the_requested_pose():
    rng = np.random.default_rng(1)
    worst_t = worst_r = 0.0
    for q in _random_joints(rng, 3000):
        T = KIN.forward(q)
        sol = KIN.inverse(T)
        assert KIN.within_limits(sol)
        dt, dr = transform_distance(KIN.forward(sol), T)
        worst_t, worst_r = max(worst_t, dt), max(worst_r, dr)
    assert worst_t < 1e-9 and worst_r < 1e-9


def test_ik_prefers_the_seed_branch():
    q = np.array([0.5, 0.3, 0.2, 0.4, 0.3, -0.2, 0.02])
    T = KIN.forward(q)
    assert np.abs(KIN.inverse(T, seed=q) - q).max() < 1e-12
    # the other wrist branch reaches the same pose
    others = [c for c in KIN.candidates(T) if np.abs(c - q[:6]).max() > 1e-6]
    assert others
    for c in others:
        assert transform_distance(KIN.forward(c), T)[0] < 1e-12


@pytest.mark.parametrize(
    "joint, wrist, position",
    [
        ("x", np.eye(3), [1.5, 0.4, 0.3]),  # beyond the gantry beam
        ("y", np.eye(3), [0.6, -0.2, 0.3]),
        ("z", np.eye(3), [0.6, 0.4, 1.2]),
        ("pitch", rot_y(1.55), [0.6, 0.4, 0.4]),  # wrist would need 89 deg of pitch
        ("roll", rotation_from_rpy(2.5, 0.0, 0.0), [0.6, 0.4, 0.4]),
    ],
)
def test_unreachable_names_the_failing_joint(joint, wrist, position):
    # build the gripper pose from a wrist-centre pose, so the failing joint is known
    wrist2world = make_transform(wrist, position)
    T = wrist2world @ ROBOT.flange_origin @ ROBOT.gripper_origin
    with pytest.raises(Unreachable) as ei:
        KIN.inverse(T)
    assert ei.value.joint == joint
    assert joint in str(ei.value)
    j = ROBOT.joint(joint)
    assert (ei.value.lower, ei.value.upper) == (j.lower, j.upper)
    assert not (j.lower <= ei.value.value <= j.upper)


def test_view_roll_search_finds_a_reachable_roll():
    object2world = make_transform(rot_z(0.3), [0.5, 0.4, 0.05])
    target = np.array([0.05, 0.04, 0.025])
    eye = np.array([0.12, -0.15, 0.22])
    X = DEFAULT_CAMERA2GRIPPER
    # find a requested roll whose direct IK fails (wrist yaw past its limit)
    failing = None
    for roll in np.linspace(-math.pi, math.pi, 72, endpoint=False):
        c2o = look_at(eye, target, roll)
        try:
            KIN.inverse(object2world @ c2o @ invert(X))
        except Unreachable as e:
            failing = (c2o, e)
            break
    assert failing is not None
    c2o, err = failing
    sol = KIN.solve_view(c2o, object2world, X)
    assert sol.camera_roll != 0.0 and 0 < sol.feasible_rolls < 360
    assert KIN.within_limits(sol.joints) and sol.margin > 0
    # the camera the joints give is the requested view turned about its optical axis
    camera2world = KIN.forward(sol.joints) @ X
    reached = invert(object2world) @ camera2world
    assert np.abs(reached - sol.camera2object).max() < 1e-9
    assert np.abs(reached[:3, 3] - eye).max() < 1e-9
    assert optical_axis_error(reached, target) < 1e-9
    assert np.abs(reached[:3, 2] - c2o[:3, 2]).max() < 1e-9


def test_view_out_of_the_work_envelope_is_unreachable():
    object2world = make_transform(None, [1.9, 0.4, 0.05])  # beyond the x travel
    c2o = look_at(np.array([0.0, -0.1, 0.3]), np.zeros(3))
    with pytest.raises(Unreachable) as ei:
        KIN.solve_view(c2o, object2world, DEFAULT_CAMERA2GRIPPER, roll_samples=36)
    assert ei.value.joint == "x"


def _urdf_fk(urdf: str, q: dict[str, float], tip: str) -> np.ndarray:
    """Forward kinematics computed from the URDF text alone."""
    root = ET.fromstring(urdf)
    joints = {}
    for j in root.findall("joint"):
        o = j.find("origin")
        T = transform_from_rpy([float(v) for v in o.get("xyz").split()], [float(v) for v in o.get("rpy").split()])
        ax = j.find("axis")
        axis = np.array([float(v) for v in ax.get("xyz").split()]) if ax is not None else None
        joints[j.find("child").get("link")] = (j.get("name"), j.get("type"), j.find("parent").get("link"), T, axis)
    chain = []
    link = tip
    while link in joints:
        chain.append(joints[link])
        link = joints[link][2]
    T = np.eye(4)
    for name, typ, _, origin, axis in reversed(chain):
        M = np.eye(4)
        if typ == "prismatic":
            M[:3, 3] = axis * q[name]
        elif typ == "revolute":
            M[:3, :3] = rotation_from_axis_angle(axis, q[name])
        T = T @ origin @ M
    return T


def test_urdf_export_has_the_same_kinematics():
    urdf = ROBOT.to_urdf(camera2gripper=DEFAULT_CAMERA2GRIPPER)
    root = ET.fromstring(urdf)
    names = {j.get("name"): j for j in root.findall("joint")}
    for jn in ROBOT.joint_names:
        lim = names[jn].find("limit")
        spec = ROBOT.joint(jn)
        assert float(lim.get("lower")) == spec.lower and float(lim.get("upper")) == spec.upper
        assert float(lim.get("velocity")) == spec.max_velocity
    assert names["x"].get("type") == "prismatic" and names["yaw"].get("type") == "revolute"
    rng = np.random.default_rng(5)
    for q in _random_joints(rng, 50):
        qd = dict(zip(ROBOT.joint_names, q))
        assert np.abs(_urdf_fk(urdf, qd, "tcp") - KIN.forward(q)).max() < 1e-12
        assert np.abs(_urdf_fk(urdf, qd, "camera") - KIN.forward(q) @ DEFAULT_CAMERA2GRIPPER).max() < 1e-12
