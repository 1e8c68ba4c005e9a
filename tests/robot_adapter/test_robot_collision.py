"""Collision-aware moves (issue 16): the robot's solids (gantry, wrist, gripper, camera body
and lens) against the part with python-fcl, moves certified continuously (conservative
advancement), colliding straight moves replaced by retreat-travel-approach, and views whose
bodies meet the part, or that no checked path reaches, reported with the reason."""

from __future__ import annotations

import json

import numpy as np
import pytest
import trimesh

from robot_adapter.backend import SimulatedCRR
from robot_adapter.calibration import DEFAULT_CAMERA2GRIPPER as X
from robot_adapter.collision import CollisionChecker, collision_free_view_program
from robot_adapter.errors import RobotError
from robot_adapter.trajectory import JointTrajectory, ViewTarget
from robot_adapter.transforms import make_transform
from tests.robot_adapter.helpers import KIN, ROBOT

# the CRR with the wrist at zero: TCP = (0.1 + x, 0.1 + y, z - 0.01) m, the tool pointing down


def _q(tcp: tuple[float, float, float], yaw: float = 0.0, grip: float = 0.04) -> np.ndarray:
    x, y, z = tcp
    return np.array([x - 0.1, y - 0.1, z + 0.01, yaw, 0.0, 0.0, grip])


def _block() -> trimesh.Trimesh:
    """A 0.1 x 0.1 x 0.2 m block standing on the table at (0.6, 0.4)."""
    b = trimesh.creation.box([0.1, 0.1, 0.2])
    b.apply_translation([0.6, 0.4, 0.1])
    return b


def _dense_min_distance(chk: CollisionChecker, qa: np.ndarray, qb: np.ndarray, n: int) -> float:
    return min(float(chk.distances(qa + s * (qb - qa), inside=False).min()) for s in np.linspace(0, 1, n))


def test_a_thin_plate_between_samples_is_found() -> None:
    qa, qb = _q((0.3, 0.4, 0.3)), _q((0.9, 0.4, 0.3))
    samples = np.linspace(0, 1, 5)  # a sampled check: five poses, 0.15 m apart
    # a 1 mm plate across the x travel, placed where all five sampled poses clear it
    for px in np.arange(0.35, 0.85, 0.002):
        plate = trimesh.creation.box([0.001, 0.4, 0.4])
        plate.apply_translation([px, 0.4, 0.3])
        chk = CollisionChecker(KIN, [plate], camera2gripper=X, margin=0.0)
        if all(chk.distances(qa + s * (qb - qa)).min() > 0 for s in samples):
            break
    else:  # pragma: no cover - the bodies span less than the sample spacing
        raise AssertionError("no gap between the samples")
    # the continuous check does not pass through it, and a dense scan agrees
    mc = chk.check_move(qa, qb)
    assert not mc.free and mc.min_distance < 1e-3 and 0 < mc.s < 1
    assert _dense_min_distance(chk, qa, qb, 4001) == 0.0
    assert chk.check_move(qa, _q((0.3, 0.4, 0.45))).free


def test_continuous_check_is_sound_against_a_dense_scan() -> None:
    chk = CollisionChecker(KIN, [_block()], camera2gripper=X, margin=0.002)
    rng = np.random.default_rng(16)
    free = hit = 0
    for _ in range(16):
        qa = _q((rng.uniform(0.35, 0.85), rng.uniform(0.2, 0.6), rng.uniform(0.05, 0.3)), rng.uniform(-1, 1))
        qb = _q((rng.uniform(0.35, 0.85), rng.uniform(0.2, 0.6), rng.uniform(0.05, 0.3)), rng.uniform(-1, 1))
        qa[4], qb[4] = rng.uniform(-0.5, 0.5, 2)
        if not (chk.pose_free(qa) and chk.pose_free(qb)):
            continue
        mc = chk.check_move(qa, qb)
        dense = _dense_min_distance(chk, qa, qb, 300)
        if mc.free:
            free += 1
            assert dense >= chk.margin, (qa, qb, dense)  # certified free: no sample within the margin
        else:
            hit += 1  # the pose it stopped at really is that close
            assert mc.min_distance < chk.margin + chk.resolution
            assert chk.distances(qa + mc.s * (qb - qa)).min() == pytest.approx(mc.min_distance, abs=1e-12)
    assert free >= 2 and hit >= 2, (free, hit)


def test_camera_body_inside_the_part_is_not_free() -> None:
    big = trimesh.creation.box([0.4, 0.4, 0.3])
    big.apply_translation([0.7, 0.5, 0.15])
    chk = CollisionChecker(KIN, [big], camera2gripper=X)
    q = _q((0.7, 0.5, 0.12))  # gripper and camera wholly inside the block: no triangle touched
    d = chk.distances(q)
    names = [f"{s.link}/{s.name}" for s in chk.solids]
    assert d[names.index("camera/camera_body")] == -1.0 and not chk.pose_free(q)
    assert chk.pose_free(_q((0.7, 0.5, 0.45)))
    with pytest.raises(RobotError):
        CollisionChecker(KIN, [], camera2gripper=X)


def test_view_program_detours_around_the_part_and_reports_what_it_cannot_reach() -> None:
    block = _block()
    # a wall along x, 0.8 m high: higher than the lowest bodies with z at its top, lower
    # than the bridge; a view beyond it cannot be reached by a gantry coming over it
    wall = trimesh.creation.box([0.8, 0.01, 0.8])
    wall.apply_translation([0.6, 0.605, 0.4])
    chk = CollisionChecker(KIN, [block, wall], camera2gripper=X, margin=0.003)
    views = [ViewTarget("A", _q((0.42, 0.4, 0.12))), ViewTarget("B", _q((0.78, 0.4, 0.12))),
             ViewTarget("inside", _q((0.6, 0.4, 0.15))), ViewTarget("beyond_wall", _q((0.42, 0.8, 0.12)))]
    start = ROBOT.home.copy()
    prog, reach = collision_free_view_program(KIN, start, views, X, chk, return_home=True)
    r = {v.name: v for v in reach}
    assert r["A"].reachable and r["A"].path == "straight" and r["A"].clearance > chk.margin
    assert r["B"].reachable and r["B"].path == "detour"  # the straight move from A runs through the block
    assert not r["inside"].reachable and "inside" in r["inside"].reason and "the view" in r["inside"].reason
    why = r["beyond_wall"].reason
    assert not r["beyond_wall"].reachable and r["beyond_wall"].clearance > chk.margin, why
    assert why.startswith("the straight move") and "the detour's travel" in why, why
    labels = [lb for _, lb in prog.waypoints]
    assert labels == ["start", "approach:A", "view:A", "retreat:A", "retreat_up:B", "travel:B",
                      "approach:B", "view:B", "retreat:B", "home"]
    # the straight move from A's retreat to B's approach does hit the block
    wp = {lb: prog.points[i].positions for i, lb in prog.waypoints}
    straight = chk.check_move(wp["retreat:A"], wp["approach:B"])
    assert not straight.free and straight.solid is not None
    # every move of the program is certified free, and a dense scan agrees
    rests = [prog.points[i].positions for i, _ in prog.waypoints]
    for a, b in zip(rests, rests[1:]):
        assert chk.check_move(a, b).free
        assert _dense_min_distance(chk, a, b, 200) >= chk.margin
    # the program is a valid ROS program that the simulated robot executes
    sim = SimulatedCRR(ROBOT, camera2gripper=X)
    rep = sim.execute(JointTrajectory.from_dict(json.loads(json.dumps(prog.to_dict()))))
    assert [v.label for v in rep.views] == ["A", "B"]
    for v in rep.views:
        assert np.abs(v.joints - next(t.joints for t in views if t.name == v.label)).max() < 1e-12


def test_start_in_collision_is_refused() -> None:
    chk = CollisionChecker(KIN, [_block()], camera2gripper=X)
    with pytest.raises(RobotError, match="start pose"):
        collision_free_view_program(KIN, _q((0.6, 0.4, 0.15)), [], X, chk)
    part = _block()
    part.apply_transform(make_transform(None, [-0.6, -0.4, 0.0]))  # in its own frame, mm below
    mm = part.copy().apply_scale(1000.0)
    from_part = CollisionChecker.for_part(KIN, mm, make_transform(None, [0.6, 0.4, 0.0]), 1e-3, X)
    q = _q((0.42, 0.4, 0.12))
    assert from_part.clearance(q)[0] == pytest.approx(chk.clearance(q)[0], abs=1e-9)
