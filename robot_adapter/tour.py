"""The inspection tour: the order of camera views that minimises the robot's travel time, and
one joint program that visits them all (approach, view, retreat), issue 17 item 2.

The program is :func:`robot_adapter.trajectory.view_program` in the chosen order. What the
order changes is only the moves *between* views: from the start to the first view's
approach pose, and from each view's retreat pose (which is its approach pose) to the next
view's approach pose; the approach, the dwell and the retreat of a view take the same time
in any order. So the travel time of an order is a sum of pairwise move times
(:func:`robot_adapter.trajectory.move_time`, the synchronised trapezoid the program really
uses), symmetric in the two poses, and ordering the views is the open travelling-salesman
path from the fixed start:

* up to ``exact_max`` views (default 8): exact, by dynamic programming over subsets
  (Held-Karp, O(2^n n^2));
* beyond: nearest neighbour from the start, and the order given, each improved by 2-opt
  (reversing a stretch of the path while that shortens it) to a local optimum; the shorter
  is kept. 2-opt never lengthens a path, so the tour is never longer than the order given.

Lengths m, angles rad, times s.
"""

from __future__ import annotations

import itertools
from dataclasses import dataclass
from typing import Any, Sequence

import numpy as np

from robot_adapter.kinematics import Kinematics
from robot_adapter.trajectory import JointTrajectory, ViewTarget, approach_joints, move_time, view_program
from robot_adapter.transforms import check_transform

__all__ = ["Tour", "order_path", "order_views", "path_time", "travel_matrix", "tour_program", "EXACT_MAX"]

#: most views ordered exactly (Held-Karp); beyond, nearest neighbour + 2-opt
EXACT_MAX = 8


def path_time(cost: np.ndarray, order: Sequence[int]) -> float:
    """Travel time (s) of visiting nodes ``order`` (indices 1..n of ``cost``) from node 0."""
    prev, total = 0, 0.0
    for k in order:
        total += float(cost[prev, k])
        prev = k
    return total


def _held_karp(cost: np.ndarray) -> list[int]:
    """The exact shortest open path from node 0 through all others (nodes 1..n)."""
    n = len(cost) - 1
    if n == 0:
        return []
    full = (1 << n) - 1
    best: dict[tuple[int, int], tuple[float, int]] = {}
    for j in range(n):
        best[(1 << j, j)] = (float(cost[0, j + 1]), -1)
    for size in range(2, n + 1):
        for combo in itertools.combinations(range(n), size):
            mask = sum(1 << j for j in combo)
            for j in combo:
                prev_mask = mask & ~(1 << j)
                best[(mask, j)] = min(
                    (best[(prev_mask, i)][0] + float(cost[i + 1, j + 1]), i) for i in combo if i != j)
    j = min(range(n), key=lambda j: (best[(full, j)][0], j))
    order, mask = [], full
    while j >= 0:
        order.append(j + 1)
        _, i = best[(mask, j)]
        mask &= ~(1 << j)
        j = i
    return order[::-1]


def _two_opt(cost: np.ndarray, order: list[int]) -> list[int]:
    """2-opt on the open path 0 -> order: reverse order[i..k] while that shortens it."""
    path = [0, *order]
    improved = True
    while improved:
        improved = False
        for i in range(1, len(path) - 1):
            for k in range(i + 1, len(path)):
                a, b = path[i - 1], path[i]
                c = path[k]
                d = path[k + 1] if k + 1 < len(path) else None
                old = cost[a, b] + (cost[c, d] if d is not None else 0.0)
                new = cost[a, c] + (cost[b, d] if d is not None else 0.0)
                if new < old - 1e-12:
                    path[i : k + 1] = path[i : k + 1][::-1]
                    improved = True
    return path[1:]


def order_path(cost: np.ndarray, exact_max: int = EXACT_MAX) -> tuple[list[int], str]:
    """The visiting order of nodes 1..n from node 0 for a symmetric ``cost`` ((n+1, n+1), s):
    exact (Held-Karp) for n <= ``exact_max``, else the shorter of nearest neighbour + 2-opt
    and the given order + 2-opt. Returns the order and the method's name."""
    C = np.asarray(cost, dtype=np.float64)
    n = len(C) - 1
    if n <= exact_max:
        return _held_karp(C), "exact (Held-Karp dynamic programming)"
    left = set(range(1, n + 1))
    nn, prev = [], 0
    while left:
        k = min(left, key=lambda j: (C[prev, j], j))
        nn.append(k)
        left.remove(k)
        prev = k
    a = _two_opt(C, nn)
    b = _two_opt(C, list(range(1, n + 1)))
    return (a if path_time(C, a) <= path_time(C, b) else b), "nearest neighbour + 2-opt"


def travel_matrix(kin: Kinematics, start: np.ndarray, approaches: Sequence[np.ndarray],
                  speed_scale: float = 1.0) -> np.ndarray:
    """((n+1, n+1), s) move times between the start (node 0) and the views' approach poses
    (nodes 1..n; joints in ``robot.joint_names`` order)."""
    nodes = [np.asarray(start, dtype=np.float64), *[np.asarray(q, dtype=np.float64) for q in approaches]]
    C = np.zeros((len(nodes), len(nodes)))
    for i in range(len(nodes)):
        for j in range(i + 1, len(nodes)):
            C[i, j] = C[j, i] = move_time(kin.robot, nodes[i], nodes[j], speed_scale)
    return C


@dataclass
class Tour:
    """An ordered visit of camera views.

    Attributes
    ----------
    order : list of int
        Indices into the views as given, in visiting order.
    travel_time : float
        Time (s) of the moves between views (start to the first approach, each retreat to
        the next approach) in this order.
    given_order_time : float
        The same for the order given.
    method : str
        How the order was found (exact, or the heuristic).
    program : JointTrajectory
        The whole program (approach, view with dwell, retreat for every view).
    """

    order: list[int]
    travel_time: float
    given_order_time: float
    method: str
    program: JointTrajectory

    def to_dict(self) -> dict[str, Any]:
        """JSON-serialisable summary (without the program: ``program.to_dict()``)."""
        return {"order": list(self.order), "travel_time_s": self.travel_time,
                "given_order_travel_time_s": self.given_order_time, "method": self.method,
                "program_duration_s": float(self.program.duration)}


def order_views(
    kin: Kinematics,
    start: Sequence[float] | np.ndarray,
    views: Sequence[ViewTarget],
    camera2gripper: np.ndarray,
    approach_distance: float = 0.05,
    exact_max: int = EXACT_MAX,
    speed_scale: float = 1.0,
) -> tuple[list[int], float, float, str]:
    """The visiting order of ``views`` (joints from :meth:`Kinematics.solve_view`) from the
    joints ``start`` that minimises the travel time between their approach poses
    (``approach_distance`` m back along the line of sight; the gripper held as at
    ``start``). Returns ``(order, travel_time, given_order_time, method)``: indices into
    ``views`` in visiting order, the travel time (s) of that order and of the order given,
    and how the order was found."""
    c2g = check_transform(camera2gripper, "camera2gripper")
    q0 = np.asarray(start, dtype=np.float64).reshape(-1)
    grip = float(q0[-1])
    approaches = []
    for v in views:
        qv = np.asarray(v.joints, dtype=np.float64).reshape(-1).copy()
        qv[-1] = grip
        qa = approach_joints(kin, qv, c2g, approach_distance)
        approaches.append(qv if qa is None else qa)
    C = travel_matrix(kin, q0, approaches, speed_scale)
    nodes, method = order_path(C, exact_max)
    return ([k - 1 for k in nodes], path_time(C, nodes),
            path_time(C, list(range(1, len(views) + 1))), method)


def tour_program(
    kin: Kinematics,
    start: Sequence[float] | np.ndarray,
    views: Sequence[ViewTarget],
    camera2gripper: np.ndarray,
    approach_distance: float = 0.05,
    dwell: float = 0.5,
    return_home: bool = False,
    exact_max: int = EXACT_MAX,
    sample_period: float = 0.1,
    speed_scale: float = 1.0,
) -> Tour:
    """Order ``views`` for the least travel time (:func:`order_views`) and build the program
    visiting them.

    Parameters are those of :func:`robot_adapter.trajectory.view_program` (``views`` with
    joints from :meth:`Kinematics.solve_view`), and ``exact_max``: the most views ordered
    exactly. The program's duration is the tour's ``travel_time`` plus the same approach,
    dwell and retreat times as in any other order (plus the way home with ``return_home``;
    that last move is not part of the optimised path).
    """
    c2g = check_transform(camera2gripper, "camera2gripper")
    q0 = np.asarray(start, dtype=np.float64).reshape(-1)
    order, travel, given, method = order_views(kin, q0, views, c2g, approach_distance,
                                               exact_max, speed_scale)
    program = view_program(kin, q0, [views[k] for k in order], c2g, approach_distance=approach_distance,
                           dwell=dwell, return_home=return_home, sample_period=sample_period,
                           speed_scale=speed_scale)
    return Tour(order=order, travel_time=travel, given_order_time=given, method=method,
                program=program)
