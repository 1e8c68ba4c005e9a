"""The inspection tour (issue 17 item 2): the order of the views, checked against brute force
over permutations, and the one program that visits them on the simulated CRR."""

from __future__ import annotations

import itertools

import numpy as np
import pytest

from planner.camera import look_at
from robot_adapter.backend import SimulatedCRR
from robot_adapter.calibration import DEFAULT_CAMERA2GRIPPER as X
from robot_adapter.tour import order_path, path_time, tour_program, travel_matrix
from robot_adapter.trajectory import ViewTarget, move_time, time_parameterize, view_program
from tests.robot_adapter.helpers import KIN, OBJECT2WORLD, ROBOT, TARGET


def _random_cost(n: int, seed: int) -> np.ndarray:
    """Times between random points (a metric, like the robot's move times)."""
    P = np.random.default_rng(seed).random((n + 1, 3))
    return np.linalg.norm(P[:, None] - P[None], axis=2)


@pytest.mark.parametrize("n", [1, 2, 3, 5, 7, 8])
def test_exact_order_is_the_best_permutation(n: int) -> None:
    for seed in range(3):
        C = _random_cost(n, seed)
        order, method = order_path(C)
        assert method.startswith("exact")
        assert sorted(order) == list(range(1, n + 1))
        best = min(path_time(C, p) for p in itertools.permutations(range(1, n + 1)))
        assert path_time(C, order) == pytest.approx(best, abs=1e-12)


def test_heuristic_order_beyond_eight_views() -> None:
    for seed in range(4):
        C = _random_cost(14, seed)
        order, method = order_path(C)
        assert method == "nearest neighbour + 2-opt"
        assert sorted(order) == list(range(1, 15))
        assert path_time(C, order) <= path_time(C, list(range(1, 15))) + 1e-12
        # a 2-opt local optimum: no reversal of a stretch shortens it
        path = [0, *order]
        for i in range(1, len(path) - 1):
            for k in range(i + 1, len(path)):
                alt = path[:i] + path[i : k + 1][::-1] + path[k + 1 :]
                assert path_time(C, alt[1:]) >= path_time(C, order) - 1e-9
    # and the exact solver on the first 8 agrees with the heuristic never beating it
    C = _random_cost(8, 0)
    assert path_time(C, order_path(C)[0]) <= path_time(C, order_path(C, exact_max=0)[0]) + 1e-12


def test_move_time_is_the_programs_move() -> None:
    q0 = ROBOT.home.copy()
    q1 = q0.copy()
    q1[:3] += [0.3, -0.2, 0.1]
    q1[3] += 0.7
    prog = time_parameterize(ROBOT, np.array([q0, q1]), ["a", "b"])
    assert move_time(ROBOT, q0, q1) == pytest.approx(prog.duration, abs=1e-12)
    assert move_time(ROBOT, q0, q0) == 0.0


def _views() -> list[ViewTarget]:
    eyes = [[0.03, 0.07, 0.24], [0.12, -0.1, 0.2], [-0.08, 0.1, 0.18], [0.15, 0.12, 0.22],
            [-0.1, -0.09, 0.21], [0.0, 0.16, 0.19]]
    return [ViewTarget(f"v{k}", KIN.solve_view(look_at(np.array(e), TARGET), OBJECT2WORLD, X, roll_samples=120).joints)
            for k, e in enumerate(eyes)]


def test_tour_program_visits_every_view_in_the_best_order() -> None:
    views = _views()
    tour = tour_program(KIN, ROBOT.home, views, X)
    assert sorted(tour.order) == list(range(len(views)))
    assert tour.travel_time <= tour.given_order_time + 1e-12
    labels = [lb for _, lb in tour.program.waypoints]
    assert [lb for lb in labels if lb.startswith("view:")] == [f"view:v{k}" for k in tour.order]
    for k in tour.order:  # approach, view, retreat for every view
        i = labels.index(f"view:v{k}")
        assert labels[i - 1] == f"approach:v{k}" and labels[i + 1] == f"retreat:v{k}"
    # the travel times are the program's: only the moves between views change with the order
    given = view_program(KIN, ROBOT.home, views, X)
    assert tour.program.duration - given.duration == pytest.approx(tour.travel_time - tour.given_order_time,
                                                                   abs=1e-9)
    # brute force over every order of the six views
    qa = [tour.program.waypoint(f"approach:v{k}").positions for k in range(len(views))]
    C = travel_matrix(KIN, ROBOT.home, qa)
    best = min(path_time(C, [k + 1 for k in p]) for p in itertools.permutations(range(len(views))))
    assert tour.travel_time == pytest.approx(best, abs=1e-12)
    # the simulated CRR accepts it and the camera reaches each view's pose
    sim = SimulatedCRR(ROBOT, camera2gripper=X)
    report = sim.execute(tour.program)
    for k in tour.order:
        c2w = report.view(f"v{k}").camera2world
        want = KIN.forward(views[k].joints) @ X
        np.testing.assert_allclose(c2w, want, atol=1e-12)
