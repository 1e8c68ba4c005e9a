"""Joint programs (ROS shape, speed limits, approach/retreat) and the simulated CRR back-end."""

from __future__ import annotations

import json
import math

import numpy as np
import pytest

from planner.camera import look_at
from robot_adapter.backend import Backend, SimulatedCRR
from robot_adapter.calibration import DEFAULT_CAMERA2GRIPPER as X
from robot_adapter.errors import ProgramRejected, Unreachable
from robot_adapter.trajectory import JointTrajectory, ViewTarget, time_parameterize, view_program
from robot_adapter.transforms import invert
from tests.robot_adapter.helpers import KIN, OBJECT2WORLD, ROBOT, TARGET


def _views() -> list[ViewTarget]:
    out = []
    for name, eye in (("A", [0.03, 0.07, 0.24]), ("B", [0.12, -0.1, 0.2]), ("C", [-0.08, 0.1, 0.18])):
        sol = KIN.solve_view(look_at(np.array(eye), TARGET), OBJECT2WORLD, X, roll_samples=120)
        out.append(ViewTarget(name, sol.joints))
    return out


def test_view_program_shape_limits_and_waypoints():
    start = ROBOT.home.copy()
    start[-1] = 0.031
    prog = view_program(KIN, start, _views(), X, approach_distance=0.05, dwell=0.5)
    labels = [lb for _, lb in prog.waypoints]
    assert labels == ["start", "approach:A", "view:A", "retreat:A", "approach:B", "view:B", "retreat:B",
                      "approach:C", "view:C", "retreat:C"]
    P, V, t = prog.positions, prog.velocities, prog.times
    assert prog.joint_names == ROBOT.joint_names
    assert np.all(np.diff(t) > 0) and t[0] == 0.0
    assert np.all(P >= ROBOT.lower - 1e-12) and np.all(P <= ROBOT.upper + 1e-12)
    assert np.all(np.abs(V) <= ROBOT.max_velocity * (1 + 1e-12))
    fd = np.abs(np.diff(P, axis=0)) / np.diff(t)[:, None]
    assert np.all(fd <= ROBOT.max_velocity * (1 + 1e-9))
    # some joint actually moves at its limit on a long segment (the profile is not timid)
    assert np.max(np.abs(V) / ROBOT.max_velocity) > 0.99
    # gripper state kept
    assert np.all(P[:, -1] == 0.031)
    # at rest at every waypoint; a dwell point follows each view
    for i, lb in prog.waypoints:
        assert np.all(prog.points[i].velocities == 0)
        if lb.startswith("view:"):  # the robot stays 0.5 s, then moves on
            k = i + 1
            while np.array_equal(prog.points[k + 1].positions, prog.points[i].positions):
                k += 1
            assert np.array_equal(prog.points[k].positions, prog.points[i].positions)
            assert prog.points[k].time_from_start == pytest.approx(prog.points[i].time_from_start + 0.5)


def test_approach_is_along_the_optical_axis():
    prog = view_program(KIN, ROBOT.home, _views()[:1], X, approach_distance=0.05)
    cam_view = KIN.forward(prog.waypoint("view:A").positions) @ X
    cam_app = KIN.forward(prog.waypoint("approach:A").positions) @ X
    d = cam_view[:3, 3] - cam_app[:3, 3]
    assert np.linalg.norm(d) == pytest.approx(0.05, abs=1e-12)
    assert np.abs(d / 0.05 - cam_view[:3, 2]).max() < 1e-9
    assert np.abs(cam_app[:3, :3] - cam_view[:3, :3]).max() < 1e-12
    # with a fixed wrist the synchronised profile moves the camera on the straight line
    i0 = dict((lb, i) for i, lb in prog.waypoints)["approach:A"]
    i1 = dict((lb, i) for i, lb in prog.waypoints)["view:A"]
    for p in prog.points[i0 : i1 + 1]:
        c = (KIN.forward(p.positions) @ X)[:3, 3] - cam_app[:3, 3]
        assert np.linalg.norm(np.cross(c, d)) < 1e-12
    assert np.array_equal(prog.waypoint("retreat:A").positions, prog.waypoint("approach:A").positions)


def test_ros_dict_round_trip():
    prog = view_program(KIN, ROBOT.home, _views()[:2], X, return_home=True)
    d = json.loads(json.dumps(prog.to_dict()))
    assert set(d) == {"format", "robot", "frame_id", "controllers", "waypoints", "duration", "units"}
    msg = d["controllers"][0]["joint_trajectory"]
    assert set(msg) == {"header", "joint_names", "points"}
    p = msg["points"][3]
    assert set(p) == {"positions", "velocities", "accelerations", "effort", "time_from_start"}
    assert set(p["time_from_start"]) == {"sec", "nanosec"} and 0 <= p["time_from_start"]["nanosec"] < 1e9
    back = JointTrajectory.from_dict(d)
    assert back.joint_names == prog.joint_names and back.waypoints == prog.waypoints
    assert np.abs(back.positions - prog.positions).max() == 0
    assert np.abs(back.times - prog.times).max() < 1e-9
    assert np.allclose(prog.final_positions[:6], ROBOT.home[:6])


def test_time_parameterize_trapezoid_is_time_optimal_for_the_slowest_joint():
    a = ROBOT.home.copy()
    b = a.copy()
    b[0] += 0.5  # x by 0.5 m: vmax 0.5 m/s, amax 1.5 m/s^2 -> 1 s + 1/3 s
    prog = time_parameterize(ROBOT, [a, b], ["a", "b"])
    assert prog.duration == pytest.approx(0.5 / 0.5 + 0.5 / 1.5, rel=1e-12)
    c = a.copy()
    c[0] += 0.01  # short: triangular profile, 2 sqrt(d / a)
    assert time_parameterize(ROBOT, [a, c]).duration == pytest.approx(2 * math.sqrt(0.01 / 1.5), rel=1e-12)


def test_simulated_crr_executes_and_reports_poses():
    sim = SimulatedCRR(ROBOT, camera2gripper=X)
    assert isinstance(sim, Backend)
    views = _views()
    prog = view_program(KIN, sim.joint_state(), views, X)
    rep = sim.execute(prog)
    assert [v.label for v in rep.views] == ["A", "B", "C"]
    for v, target in zip(rep.views, views):
        assert np.abs(v.joints - target.joints).max() < 1e-12
        assert np.abs(v.gripper2world - KIN.forward(target.joints)).max() < 1e-12
        assert np.abs(v.camera2world - v.gripper2world @ X).max() < 1e-15
    assert np.array_equal(sim.joint_state(), prog.final_positions)
    assert rep.duration == prog.duration and json.dumps(rep.to_dict())
    # camera reached the planned pose relative to the object (equation 3 closed the loop)
    c2o = invert(OBJECT2WORLD) @ rep.view("A").camera2world
    assert np.abs(c2o[:3, 3] - [0.03, 0.07, 0.24]).max() < 1e-9
    # the next program must start where the robot is
    with pytest.raises(ProgramRejected, match="starts"):
        sim.execute(view_program(KIN, ROBOT.home, views[:1], X))


def test_simulated_crr_refuses_out_of_limit_and_too_fast_programs():
    sim = SimulatedCRR(ROBOT, camera2gripper=X)
    q0 = sim.joint_state()
    prog = view_program(KIN, q0, _views()[:1], X)
    bad = JointTrajectory.from_dict(prog.to_dict())
    k = len(bad.points) // 2
    bad.points[k].positions[4] = 1.6  # pitch beyond 1.484 rad
    with pytest.raises(ProgramRejected) as ei:
        sim.execute(bad)
    assert ei.value.joint == "pitch" and ei.value.point_index == k
    assert np.array_equal(sim.joint_state(), q0)
    fast = JointTrajectory.from_dict(prog.to_dict())
    for p in fast.points:
        p.time_from_start *= 0.5
    with pytest.raises(ProgramRejected, match="limit"):
        sim.execute(fast)
    assert np.array_equal(sim.joint_state(), q0)
    wrong = JointTrajectory.from_dict(prog.to_dict())
    wrong.joint_names = list(reversed(wrong.joint_names))
    with pytest.raises(ProgramRejected):
        sim.execute(wrong)
    with pytest.raises(Unreachable):
        view_program(KIN, q0, [ViewTarget("bad", np.append(ROBOT.upper[:6] + 0.1, 0.0))], X)


def test_joint_noise_moves_the_reached_pose():
    sim = SimulatedCRR(ROBOT, camera2gripper=X, joint_noise=1e-3, rng=3)
    views = _views()[:1]
    rep = sim.execute(view_program(KIN, sim.joint_state(), views, X))
    d = np.abs(rep.view("A").joints - views[0].joints)
    assert 1e-6 < d[:6].max() < 5e-3
    assert np.abs(rep.view("A").gripper2world - KIN.forward(rep.view("A").joints)).max() < 1e-15
