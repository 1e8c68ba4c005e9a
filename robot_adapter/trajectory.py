"""Joint programs: time-parameterised joint trajectories in the shape ROS users know.

A :class:`JointTrajectory` is ``trajectory_msgs/JointTrajectory``-shaped: ``joint_names``
and ``points``, each with ``positions`` (m, rad), ``velocities`` (m/s, rad/s) and
``time_from_start`` (s; ``{"sec", "nanosec"}`` in :meth:`JointTrajectory.to_dict`, as ROS 2's
``builtin_interfaces/Duration``). ``waypoints`` names the points where the robot stops
(``start``, ``approach:<view>``, ``view:<view>``, ``retreat:<view>``, ``home``).

Between consecutive waypoints every joint follows the same normalised trapezoidal velocity
profile (synchronised motion: the joints start and stop together, so a pure translation of
a gantry is a straight line in space), the fastest one for which no joint exceeds its
``max_velocity`` or ``max_acceleration``. The robot stops at every waypoint.
"""

from __future__ import annotations

import math
from dataclasses import dataclass, field
from typing import Any, Sequence

import numpy as np

from robot_adapter.description import RobotDescription
from robot_adapter.errors import RobotError, Unreachable
from robot_adapter.kinematics import Kinematics
from robot_adapter.transforms import check_transform, make_transform

__all__ = ["TrajectoryPoint", "JointTrajectory", "time_parameterize", "ViewTarget", "view_program"]


@dataclass
class TrajectoryPoint:
    """One point: ``positions``, ``velocities`` ((n,) arrays, SI) and ``time_from_start`` (s)."""

    positions: np.ndarray
    velocities: np.ndarray
    time_from_start: float

    def to_dict(self) -> dict[str, Any]:
        sec = int(math.floor(self.time_from_start))
        nsec = int(round((self.time_from_start - sec) * 1e9))
        if nsec >= 1_000_000_000:
            sec, nsec = sec + 1, nsec - 1_000_000_000
        return {
            "positions": [float(v) for v in self.positions],
            "velocities": [float(v) for v in self.velocities],
            "time_from_start": {"sec": sec, "nanosec": nsec},
        }


@dataclass
class JointTrajectory:
    """A joint program (ROS ``JointTrajectory`` shape), see the module docstring.

    Attributes
    ----------
    joint_names : list of str
    points : list of TrajectoryPoint
    waypoints : list of (index, label)
        Points where the robot is at rest, with their labels.
    robot : str
        Name of the robot description the program is for.
    """

    joint_names: list[str]
    points: list[TrajectoryPoint]
    waypoints: list[tuple[int, str]] = field(default_factory=list)
    robot: str = ""

    @property
    def duration(self) -> float:
        """Time of the last point (s)."""
        return self.points[-1].time_from_start if self.points else 0.0

    @property
    def positions(self) -> np.ndarray:
        """(m, n) positions of all points."""
        return np.array([p.positions for p in self.points])

    @property
    def velocities(self) -> np.ndarray:
        """(m, n) velocities of all points."""
        return np.array([p.velocities for p in self.points])

    @property
    def times(self) -> np.ndarray:
        """(m,) ``time_from_start`` of all points (s)."""
        return np.array([p.time_from_start for p in self.points])

    @property
    def final_positions(self) -> np.ndarray:
        return np.array(self.points[-1].positions)

    def waypoint(self, label: str) -> TrajectoryPoint:
        for i, lb in self.waypoints:
            if lb == label:
                return self.points[i]
        raise KeyError(label)

    def to_dict(self) -> dict[str, Any]:
        """JSON-serialisable ROS-shaped dict (``time_from_start`` as ``{sec, nanosec}``)."""
        return {
            "robot": self.robot,
            "joint_names": list(self.joint_names),
            "points": [p.to_dict() for p in self.points],
            "waypoints": [{"index": i, "label": lb} for i, lb in self.waypoints],
            "units": {"prismatic": "m, m/s", "revolute": "rad, rad/s", "time": "s"},
        }

    @classmethod
    def from_dict(cls, d: dict[str, Any]) -> "JointTrajectory":
        """Inverse of :meth:`to_dict` (``time_from_start`` may also be a number of seconds)."""
        try:
            names = [str(n) for n in d["joint_names"]]
            pts = []
            for p in d["points"]:
                tfs = p["time_from_start"]
                t = float(tfs["sec"]) + float(tfs["nanosec"]) * 1e-9 if isinstance(tfs, dict) else float(tfs)
                pos = np.asarray(p["positions"], dtype=np.float64)
                vel = np.asarray(p.get("velocities", np.zeros(len(pos))), dtype=np.float64)
                pts.append(TrajectoryPoint(pos, vel, t))
            wps = [(int(w["index"]), str(w["label"])) for w in d.get("waypoints", [])]
        except (KeyError, TypeError, ValueError) as e:
            raise RobotError(f"malformed joint trajectory: {e}", kind="bad_program") from e
        return cls(names, pts, wps, str(d.get("robot", "")))


def _segment_profile(delta: np.ndarray, vmax: np.ndarray, amax: np.ndarray) -> tuple[float, float, float]:
    """Normalised trapezoid for a move by ``delta``: (duration T, peak rate V, accel A) of
    s(t) from 0 to 1 such that ``|delta_i| V <= vmax_i`` and ``|delta_i| A <= amax_i``."""
    moving = np.abs(delta) > 0
    if not np.any(moving):
        return 0.0, 0.0, 0.0
    V = float(np.min(vmax[moving] / np.abs(delta[moving])))
    A = float(np.min(amax[moving] / np.abs(delta[moving])))
    if V * V / A <= 1.0:  # reaches the cruise rate
        T = 1.0 / V + V / A
    else:  # triangular
        V = math.sqrt(A)
        T = 2.0 / V
    return T, V, A


def _profile(t: np.ndarray, T: float, V: float, A: float) -> tuple[np.ndarray, np.ndarray]:
    """s(t), s'(t) of the normalised trapezoid (0 <= t <= T)."""
    ta = V / A
    s = np.empty_like(t)
    sd = np.empty_like(t)
    acc = t < ta
    dec = t > T - ta
    cru = ~acc & ~dec
    s[acc] = 0.5 * A * t[acc] ** 2
    sd[acc] = A * t[acc]
    s[cru] = 0.5 * A * ta * ta + V * (t[cru] - ta)
    sd[cru] = V
    td = T - t[dec]
    s[dec] = 1.0 - 0.5 * A * td**2
    sd[dec] = A * td
    return np.clip(s, 0.0, 1.0), sd


def time_parameterize(
    robot: RobotDescription,
    waypoints: Sequence[Sequence[float]] | np.ndarray,
    labels: Sequence[str] | None = None,
    dwell: dict[int, float] | None = None,
    sample_period: float = 0.1,
    speed_scale: float = 1.0,
) -> JointTrajectory:
    """Time-parameterise a list of joint waypoints (rest at each).

    Parameters
    ----------
    robot : RobotDescription
    waypoints : (k, n_joints) array
        Joint values in ``robot.joint_names`` order (m, rad).
    labels : sequence of k str, optional
    dwell : dict, optional
        Waypoint index -> time (s) to stay there (e.g. to take an image); adds a point.
    sample_period : float
        Spacing (s) of the intermediate points within a segment.
    speed_scale : float
        Fraction (0, 1] of the velocity and acceleration limits to use.

    Returns
    -------
    JointTrajectory
    """
    W = np.asarray(waypoints, dtype=np.float64)
    n = len(robot.joint_names)
    if W.ndim != 2 or W.shape[1] != n or len(W) == 0:
        raise RobotError(f"waypoints must be a (k, {n}) array", kind="bad_program")
    if not (0.0 < speed_scale <= 1.0):
        raise RobotError("speed_scale must be in (0, 1]", kind="bad_program")
    labels = list(labels) if labels is not None else [f"wp{i}" for i in range(len(W))]
    if len(labels) != len(W):
        raise RobotError("one label per waypoint", kind="bad_program")
    dwell = dict(dwell or {})
    vmax = robot.max_velocity * speed_scale
    amax = robot.max_acceleration * speed_scale
    pts = [TrajectoryPoint(W[0].copy(), np.zeros(n), 0.0)]
    wps: list[tuple[int, str]] = [(0, labels[0])]
    t0 = 0.0

    def add_dwell(i: int) -> None:
        nonlocal t0
        if dwell.get(i, 0.0) > 0:
            t0 += float(dwell[i])
            pts.append(TrajectoryPoint(W[i].copy(), np.zeros(n), t0))

    add_dwell(0)
    for i in range(1, len(W)):
        delta = W[i] - W[i - 1]
        T, V, A = _segment_profile(delta, vmax, amax)
        if T > 0:
            m = max(1, int(math.ceil(T / sample_period)))
            ts = np.linspace(0.0, T, m + 1)[1:]
            s, sd = _profile(ts, T, V, A)
            for tt, ss, vv in zip(ts[:-1], s[:-1], sd[:-1]):
                pts.append(TrajectoryPoint(W[i - 1] + delta * ss, delta * vv, t0 + float(tt)))
            t0 += T
            pts.append(TrajectoryPoint(W[i].copy(), np.zeros(n), t0))
        wps.append((len(pts) - 1, labels[i]))
        add_dwell(i)
    return JointTrajectory(list(robot.joint_names), pts, wps, robot.name)


@dataclass
class ViewTarget:
    """A camera view to visit: its name and the joints that reach it.

    Attributes
    ----------
    name : str
        E.g. ``"A"``.
    joints : (n_joints,) ndarray
        From :meth:`robot_adapter.kinematics.Kinematics.solve_view`.
    """

    name: str
    joints: np.ndarray


def view_program(
    kin: Kinematics,
    start: Sequence[float] | np.ndarray,
    views: Sequence[ViewTarget],
    camera2gripper: np.ndarray,
    approach_distance: float = 0.05,
    dwell: float = 0.5,
    return_home: bool = False,
    sample_period: float = 0.1,
    speed_scale: float = 1.0,
) -> JointTrajectory:
    """A program visiting camera views: for each, approach, view (dwell), retreat.

    The approach (and retreat) pose is the view's gripper pose moved back by
    ``approach_distance`` (m) along the camera's optical axis, same orientation; with the
    synchronised profile this makes the last stretch into the view a straight line along
    the line of sight. If the approach pose is out of reach the distance is halved (down to
    1 mm, then the approach is skipped). The gripper joint keeps its value from ``start``
    throughout.

    Parameters
    ----------
    kin : Kinematics
    start : (n_joints,) array
        Current joint state.
    views : sequence of ViewTarget
    camera2gripper : (4, 4)
        Hand-eye transform (to know the optical axis).
    approach_distance : float
        Stand-off of the approach pose (m).
    dwell : float
        Time at each view (s), for the image.
    return_home : bool
        End at the robot's home configuration (gripper unchanged).

    Returns
    -------
    JointTrajectory
        Waypoints ``start``, then per view ``approach:<name>``, ``view:<name>``,
        ``retreat:<name>``, and ``home`` if asked.
    """
    robot = kin.robot
    q0 = np.asarray(start, dtype=np.float64).reshape(-1)
    if q0.size != len(robot.joint_names):
        raise RobotError(f"start must have {len(robot.joint_names)} joint values", kind="bad_program")
    c2g = check_transform(camera2gripper, "camera2gripper")
    grip = float(q0[-1])
    W = [q0.copy()]
    labels = ["start"]
    dw: dict[int, float] = {}
    for v in views:
        qv = np.asarray(v.joints, dtype=np.float64).reshape(-1).copy()
        if not kin.within_limits(qv):
            bad = [n for n, x, lo, hi in zip(robot.joint_names, qv, robot.lower, robot.upper) if not lo <= x <= hi]
            j = robot.joint(bad[0])
            raise Unreachable(f"view {v.name!r}: joint {bad[0]!r} = {qv[robot.joint_names.index(bad[0])]:.6g} is outside its limits",
                              joint=bad[0], value=float(qv[robot.joint_names.index(bad[0])]), lower=j.lower, upper=j.upper)
        qv[-1] = grip
        g2w = kin.forward(qv)
        axis = (g2w @ c2g)[:3, 2]
        qa = None
        d = float(approach_distance)
        while d >= 1e-3:
            try:
                qa = kin.inverse(make_transform(None, -d * axis) @ g2w, seed=qv, gripper=grip)
                break
            except Unreachable:
                d /= 2.0
        if qa is not None:
            W.append(qa)
            labels.append(f"approach:{v.name}")
        W.append(qv)
        labels.append(f"view:{v.name}")
        dw[len(W) - 1] = dwell
        if qa is not None:
            W.append(qa)
            labels.append(f"retreat:{v.name}")
    if return_home:
        h = robot.home.copy()
        h[-1] = grip
        W.append(h)
        labels.append("home")
    return time_parameterize(robot, np.array(W), labels, dwell=dw, sample_period=sample_period, speed_scale=speed_scale)
