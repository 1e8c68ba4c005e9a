"""Joint programs as ROS 2 messages (issue 16): each controller's trajectory is exactly a
``trajectory_msgs/msg/JointTrajectory`` of ROS 2 Humble (the ``rosbags`` type store's real
message definitions), a rosbag2 bag of them reads back identically, and cubic Hermite
interpolation between the samples follows the trapezoidal profile."""

from __future__ import annotations

import json
import math
from pathlib import Path
from typing import Any

import numpy as np
import pytest
from rosbags.rosbag2 import Reader, Writer
from scipy.interpolate import BPoly, CubicHermiteSpline

from planner.camera import look_at
from robot_adapter.backend import SimulatedCRR
from robot_adapter.calibration import DEFAULT_CAMERA2GRIPPER as X
from robot_adapter.errors import RobotError
from robot_adapter.trajectory import (
    PROGRAM_FORMAT,
    TRAJECTORY_MSG_TYPE,
    JointTrajectory,
    ViewTarget,
    time_parameterize,
    view_program,
)
from tests.robot_adapter.helpers import KIN, OBJECT2WORLD, ROBOT, TARGET, TS, from_message, to_message


def _program(**kw: Any) -> JointTrajectory:
    views = []
    for name, eye in (("A", [0.03, 0.07, 0.24]), ("B", [0.12, -0.1, 0.2]), ("C", [-0.08, 0.1, 0.18])):
        sol = KIN.solve_view(look_at(np.array(eye), TARGET), OBJECT2WORLD, X, roll_samples=120)
        views.append(ViewTarget(name, sol.joints))
    return view_program(KIN, ROBOT.home, views, X, return_home=True, **kw)


# ---------------------------------------------------------------- tests
def test_each_controller_trajectory_is_exactly_a_humble_joint_trajectory() -> None:
    prog = _program()
    d = json.loads(json.dumps(prog.to_dict(stamp=12.25)))
    assert d["format"] == PROGRAM_FORMAT and d["frame_id"] == "world" and d["robot"] == "crr"
    ctrls = {c["name"]: c for c in d["controllers"]}
    assert set(ctrls) == {"arm_controller", "gripper_controller"}
    arm = ctrls["arm_controller"]["joint_trajectory"]
    grip = ctrls["gripper_controller"]["joint_trajectory"]
    assert arm["joint_names"] == ["x", "y", "z", "yaw", "pitch", "roll"]
    assert grip["joint_names"] == ["gripper"]
    for c in d["controllers"]:
        assert c["message_type"] == TRAJECTORY_MSG_TYPE == "trajectory_msgs/msg/JointTrajectory"
        assert c["action_type"] == "control_msgs/action/FollowJointTrajectory"
        msg = to_message(TRAJECTORY_MSG_TYPE, c["joint_trajectory"])
        assert msg.header.stamp.sec == 12 and msg.header.stamp.nanosec == 250_000_000
        assert msg.header.frame_id == "world"
        n = len(msg.joint_names)
        for p in msg.points:
            assert len(p.positions) == len(p.velocities) == len(p.accelerations) == n
            assert len(p.effort) == 0
        # the CDR round trip of the real message definition gives the dict back
        raw = TS.serialize_cdr(msg, TRAJECTORY_MSG_TYPE)
        assert from_message(TS.deserialize_cdr(raw, TRAJECTORY_MSG_TYPE)) == c["joint_trajectory"]
    # the arm moves through all samples; the gripper holds still: its start and end only
    assert len(arm["points"]) == len(prog.points)
    assert len(grip["points"]) == 2 and grip["points"][-1]["time_from_start"] == arm["points"][-1]["time_from_start"]
    # a message with an extra key (the old format's "waypoints") is refused by the checker
    bad = dict(arm, waypoints=[])
    with pytest.raises(AssertionError):
        to_message(TRAJECTORY_MSG_TYPE, bad)


def test_rosbag2_bag_of_the_program_reads_back_identically(tmp_path: Path) -> None:
    prog = _program()
    d = prog.to_dict()
    bag = tmp_path / "program_bag"
    sent = {}
    with Writer(bag, version=8) as w:
        for c in d["controllers"]:
            topic = f"/{c['name']}/joint_trajectory"
            conn = w.add_connection(topic, TRAJECTORY_MSG_TYPE, typestore=TS)
            msg = to_message(TRAJECTORY_MSG_TYPE, c["joint_trajectory"])
            w.write(conn, 1_000_000_000, TS.serialize_cdr(msg, TRAJECTORY_MSG_TYPE))
            sent[topic] = c["joint_trajectory"]
    got = {}
    with Reader(bag) as r:
        assert {c.msgtype for c in r.connections} == {TRAJECTORY_MSG_TYPE}
        for conn, stamp, raw in r.messages():
            assert stamp == 1_000_000_000
            got[conn.topic] = from_message(TS.deserialize_cdr(raw, conn.msgtype))
    assert got == sent and len(got) == 2


def _analytic_velocity(prog: JointTrajectory, t: np.ndarray) -> np.ndarray:
    """(len(t), n) joint velocities of the synchronised time-optimal trapezoid between the
    program's rest waypoints, derived here from the robot's limits (independently of the
    trajectory module)."""
    vmax, amax = ROBOT.max_velocity, ROBOT.max_acceleration
    rests = sorted({i for i, _ in prog.waypoints} | {i for i, p in enumerate(prog.points)
                                                     if np.all(p.velocities == 0)})
    out = np.zeros((len(t), len(ROBOT.joint_names)))
    for a, b in zip(rests, rests[1:]):
        qa, qb = prog.points[a].positions, prog.points[b].positions
        ta_, tb_ = prog.points[a].time_from_start, prog.points[b].time_from_start
        delta = qb - qa
        if not np.any(delta):
            continue
        mv = delta != 0
        # normalised s(t) in [0, 1]: rate <= vmax/|delta|, acceleration <= amax/|delta|
        V = np.min(vmax[mv] / np.abs(delta[mv]))
        A = np.min(amax[mv] / np.abs(delta[mv]))
        if V * V / A > 1:
            V = math.sqrt(A)
        T = 1 / V + V / A
        assert tb_ - ta_ == pytest.approx(T, rel=1e-12)
        sel = (t >= ta_) & (t <= tb_)
        tt = t[sel] - ta_
        sd = np.minimum.reduce([A * tt, np.full_like(tt, V), A * (T - tt)])
        out[sel] = sd[:, None] * delta[None, :]
    return out


def _max_cubic_error(times: np.ndarray, P: np.ndarray, Vel: np.ndarray, prog: JointTrajectory) -> float:
    dense = np.linspace(0.0, prog.duration, 200_001)
    spline = CubicHermiteSpline(times, P, Vel, axis=0)
    return float(np.abs(spline(dense, 1) - _analytic_velocity(prog, dense)).max())


def test_cubic_interpolation_of_the_samples_follows_the_profile() -> None:
    prog = _program()
    d = prog.to_dict()
    arm = next(c for c in d["controllers"] if c["name"] == "arm_controller")["joint_trajectory"]
    t = np.array([p["time_from_start"]["sec"] + 1e-9 * p["time_from_start"]["nanosec"] for p in arm["points"]])
    P = np.array([p["positions"] for p in arm["points"]])
    V = np.array([p["velocities"] for p in arm["points"]])
    err = _max_cubic_error(t, np.column_stack([P, np.zeros(len(t))]),
                           np.column_stack([V, np.zeros(len(t))]), prog)
    assert err < 1e-3, err
    # with the accelerations too a controller interpolates quintic: close to the profile too
    Acc = np.array([p["accelerations"] for p in arm["points"]])
    dense = np.linspace(0.0, prog.duration, 200_001)
    truth = _analytic_velocity(prog, dense)
    for j in range(6):
        quintic = BPoly.from_derivatives(t, np.stack([P[:, j], V[:, j], Acc[:, j]], axis=1))
        assert np.abs(quintic(dense, 1) - truth[:, j]).max() < 1e-3
    # the check can fail: without the switch points the same interpolation strays far.
    # One move of x and yaw by 0.3 (m, rad): its samples on the uniform grid alone miss the
    # ends of the acceleration and deceleration phases.
    q0 = ROBOT.home.copy()
    one = time_parameterize(ROBOT, [q0, q0 + 0.3 * np.r_[1, 0, 0, 1, 0, 0, 0]], sample_period=0.1)
    T = one.duration
    m = math.ceil(T / 0.1)
    on_grid = [k for k, x in enumerate(one.times) if abs(x * m / T - round(x * m / T)) < 1e-9]
    assert 0 < len(on_grid) < len(one.points)
    assert _max_cubic_error(one.times[on_grid], one.positions[on_grid], one.velocities[on_grid], one) > 5e-3
    assert _max_cubic_error(one.times, one.positions, one.velocities, one) < 1e-9


def test_program_round_trip_and_execution_from_the_messages() -> None:
    prog = _program()
    back = JointTrajectory.from_dict(json.loads(json.dumps(prog.to_dict())))
    assert back.joint_names == prog.joint_names and back.waypoints == prog.waypoints
    assert np.abs(back.positions - prog.positions).max() == 0
    assert np.abs(back.velocities - prog.velocities).max() == 0
    assert np.abs(back.accelerations - prog.accelerations).max() == 0
    assert np.abs(back.times - prog.times).max() < 1e-9
    sim = SimulatedCRR(ROBOT, camera2gripper=X)
    rep = sim.execute(back)
    assert [v.label for v in rep.views] == ["A", "B", "C"]
    # waypoint indices point into each controller's own points
    d = prog.to_dict()
    arm = d["controllers"][0]["joint_trajectory"]
    for w in d["waypoints"]:
        k = w["indices"]["arm_controller"]
        assert arm["points"][k]["time_from_start"] == w["time_from_start"]
        assert arm["points"][k]["velocities"] == [0.0] * 6
    with pytest.raises(RobotError, match="controllers"):
        JointTrajectory.from_dict({"joint_names": prog.joint_names, "points": []})
    broken = prog.to_dict()
    broken["controllers"][0]["joint_trajectory"]["points"][3]["time_from_start"] = {"sec": 0}
    with pytest.raises(RobotError, match="sec, nanosec"):
        JointTrajectory.from_dict(broken)


def test_accelerations_are_the_profiles() -> None:
    a = ROBOT.home.copy()
    b = a.copy()
    b[0] += 0.5  # x: 0.5 m at 0.5 m/s, 1.5 m/s^2: accelerate 1/3 s, cruise 2/3 s, decelerate 1/3 s
    prog = time_parameterize(ROBOT, [a, b], ["a", "b"])
    t, acc = prog.times, prog.accelerations[:, 0]
    assert 1 / 3 in [pytest.approx(x, abs=1e-15) for x in t] and any(abs(x - 1.0) < 1e-15 for x in t)
    inner = (t > 0) & (t < prog.duration)
    expect = np.where(t < 1 / 3 - 1e-12, 1.5, np.where(t > 1 + 1e-12, -1.5, 0.0))
    switch = np.isclose(t, 1 / 3, atol=1e-12) | np.isclose(t, 1.0, atol=1e-12)
    expect[switch] = np.where(t[switch] < 0.5, 0.75, -0.75)
    assert np.allclose(acc[inner], expect[inner], atol=1e-12)
    assert acc[0] == pytest.approx(0.75) and acc[-1] == pytest.approx(-0.75)
    assert np.all(prog.accelerations[:, 1:] == 0)


def test_tiny_moves_keep_the_times_increasing_in_nanoseconds() -> None:
    a = ROBOT.home.copy()
    b = a.copy()
    b[3] += 1e-14  # rounding-size move between two "equal" poses
    prog = time_parameterize(ROBOT, [a, b, b + 0.1], ["a", "b", "c"], dwell={1: 0.5})
    assert prog.points[[i for i, lb in prog.waypoints if lb == "b"][0]].time_from_start == pytest.approx(1e-3)
    for c in prog.to_dict()["controllers"]:
        ns = [p["time_from_start"]["sec"] * 10**9 + p["time_from_start"]["nanosec"]
              for p in c["joint_trajectory"]["points"]]
        assert all(y > x for x, y in zip(ns, ns[1:]))
    assert np.all(np.abs(prog.velocities) <= ROBOT.max_velocity)
    with pytest.raises(RobotError, match="dwell"):
        time_parameterize(ROBOT, [a, b], dwell={0: 1e-6})
