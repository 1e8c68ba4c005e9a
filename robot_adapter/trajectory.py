"""Joint programs: time-parameterised joint trajectories, exported as ROS 2 messages.

Inside visplan a :class:`JointTrajectory` holds every joint of the robot (``joint_names``
order: arm, then gripper) at every sample: ``positions`` (m, rad), ``velocities`` (m/s,
rad/s), ``accelerations`` (m/s^2, rad/s^2) and ``time_from_start`` (s). ``waypoints`` names
the samples where the robot is at rest (``start``, ``approach:<view>``, ``view:<view>``,
``retreat:<view>``, ``home``).

:meth:`JointTrajectory.to_dict` is the program a ROS 2 cell loads: an envelope whose
``controllers`` each carry exactly one ``trajectory_msgs/msg/JointTrajectory`` (``header``
with ``stamp`` and ``frame_id``; ``joint_names``; ``points`` with ``positions``,
``velocities``, ``accelerations``, ``effort`` and ``time_from_start`` as
``builtin_interfaces/Duration`` ``{sec, nanosec}``) for one ros2_control controller of the
robot description (:attr:`RobotDescription.controllers`: the arm joints in one, the gripper
apart), and beside them the waypoints, the duration and the units. A controller's
trajectory leaves out the samples at which its joints rest between two equal rests (it would
hold still there anyway). ``effort`` is empty (not commanded), as ROS allows.

Between consecutive waypoints every joint follows the same normalised trapezoidal velocity
profile (synchronised motion: the joints start and stop together, so a pure translation of
a gantry is a straight line in space), the fastest one for which no joint exceeds its
``max_velocity`` or ``max_acceleration``. The robot stops at every waypoint. The samples
include the profile's switch points (end of acceleration, start of deceleration), so within
each interval between samples the motion is one quadratic in time and cubic Hermite
interpolation from the samples' positions and velocities (what a ros2_control
``joint_trajectory_controller`` does with positions and velocities) reproduces it. At a
switch point the acceleration is discontinuous; ``accelerations`` there is the mean of the
two one-sided values, and a sample 1 ms to either side (inside the phase) keeps quintic
interpolation from positions, velocities and accelerations (what the controller does when
accelerations are given) close to the profile too.
"""

from __future__ import annotations

import math
from dataclasses import dataclass, field
from typing import Any, Sequence

import numpy as np

from robot_adapter.description import ControllerSpec, RobotDescription
from robot_adapter.errors import RobotError, Unreachable
from robot_adapter.kinematics import Kinematics
from robot_adapter.transforms import check_transform, make_transform

__all__ = ["TrajectoryPoint", "JointTrajectory", "time_parameterize", "ViewTarget", "view_program",
           "move_time", "approach_joints",
           "duration_msg", "PROGRAM_FORMAT", "TRAJECTORY_MSG_TYPE", "FOLLOW_ACTION_TYPE"]

PROGRAM_FORMAT = "visplan-robot-program/2"
"""``format`` of :meth:`JointTrajectory.to_dict` (version 2: one ROS message per controller)."""
TRAJECTORY_MSG_TYPE = "trajectory_msgs/msg/JointTrajectory"
FOLLOW_ACTION_TYPE = "control_msgs/action/FollowJointTrajectory"


def duration_msg(t: float) -> dict[str, int]:
    """``builtin_interfaces/Duration`` (or ``Time``) of ``t`` seconds (>= 0), to the nearest ns."""
    ns = int(round(float(t) * 1e9))
    if ns < 0:
        raise RobotError(f"a time_from_start must not be negative, got {t}", kind="bad_program")
    return {"sec": ns // 1_000_000_000, "nanosec": ns % 1_000_000_000}


def _seconds(d: Any, where: str) -> float:
    if isinstance(d, dict):
        if set(d) != {"sec", "nanosec"}:
            raise RobotError(f"{where} must be {{sec, nanosec}}, got keys {sorted(d)}", kind="bad_program")
        sec, nsec = d["sec"], d["nanosec"]
        if not (isinstance(sec, int) and isinstance(nsec, int) and 0 <= nsec < 1_000_000_000):
            raise RobotError(f"{where}: sec and nanosec must be integers, 0 <= nanosec < 1e9",
                             kind="bad_program")
        return sec + nsec * 1e-9
    if isinstance(d, (int, float)) and not isinstance(d, bool) and math.isfinite(d):
        return float(d)
    raise RobotError(f"{where} must be {{sec, nanosec}} or seconds", kind="bad_program")


@dataclass
class TrajectoryPoint:
    """One sample of all joints.

    Attributes
    ----------
    positions, velocities : (n,) ndarray
        m, rad and m/s, rad/s in ``joint_names`` order.
    time_from_start : float
        s.
    accelerations : (n,) ndarray or None
        m/s^2, rad/s^2 (the profile's; zeros when None).
    """

    positions: np.ndarray
    velocities: np.ndarray
    time_from_start: float
    accelerations: np.ndarray | None = None

    def accel(self) -> np.ndarray:
        """(n,) accelerations (zeros when not set)."""
        return np.zeros(len(self.positions)) if self.accelerations is None else np.asarray(self.accelerations)

    def to_msg(self, columns: Sequence[int] | None = None) -> dict[str, Any]:
        """``trajectory_msgs/msg/JointTrajectoryPoint`` of the joints at ``columns`` (all)."""
        cols = list(range(len(self.positions))) if columns is None else list(columns)
        acc = self.accel()
        return {
            "positions": [float(self.positions[k]) for k in cols],
            "velocities": [float(self.velocities[k]) for k in cols],
            "accelerations": [float(acc[k]) for k in cols],
            "effort": [],
            "time_from_start": duration_msg(self.time_from_start),
        }


def _hermite(t: np.ndarray, p: np.ndarray, v: np.ndarray, tq: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """Cubic Hermite interpolation: positions and velocities at ``tq`` ((q,)) from samples at
    ``t`` ((m,), increasing) with positions ``p`` and velocities ``v`` ((m, n))."""
    if len(t) == 1:
        return np.repeat(p[:1], len(tq), axis=0), np.zeros((len(tq), p.shape[1]))
    k = np.clip(np.searchsorted(t, tq, side="right") - 1, 0, len(t) - 2)
    h = (t[k + 1] - t[k])[:, None]
    s = ((tq - t[k])[:, None] / h).clip(0.0, 1.0)
    p0, p1, v0, v1 = p[k], p[k + 1], v[k] * h, v[k + 1] * h
    # difference form: exactly p0 where the joint rests (p1 == p0, v0 == v1 == 0)
    pos = p0 + (-2 * s**3 + 3 * s**2) * (p1 - p0) + (s**3 - 2 * s**2 + s) * v0 + (s**3 - s**2) * v1
    vel = ((-6 * s**2 + 6 * s) * (p1 - p0) + (3 * s**2 - 4 * s + 1) * v0 + (3 * s**2 - 2 * s) * v1) / h
    return pos, vel


@dataclass
class JointTrajectory:
    """A joint program (see the module docstring).

    Attributes
    ----------
    joint_names : list of str
    points : list of TrajectoryPoint
    waypoints : list of (index, label)
        Points where the robot is at rest, with their labels.
    robot : str
        Name of the robot description the program is for.
    frame_id : str
        ``header.frame_id`` of the messages: the robot's fixed world link.
    controllers : list of ControllerSpec
        How :meth:`to_dict` splits the joints into messages (default: one for all).
    """

    joint_names: list[str]
    points: list[TrajectoryPoint]
    waypoints: list[tuple[int, str]] = field(default_factory=list)
    robot: str = ""
    frame_id: str = "world"
    controllers: list[ControllerSpec] = field(default_factory=list)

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
    def accelerations(self) -> np.ndarray:
        """(m, n) accelerations of all points."""
        return np.array([p.accel() for p in self.points])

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

    def _controllers(self) -> list[ControllerSpec]:
        return list(self.controllers) or [ControllerSpec("joint_trajectory_controller", tuple(self.joint_names))]

    def _kept(self, cols: list[int]) -> list[int]:
        """Indices of the points a controller of joints ``cols`` needs: all but those where
        its joints rest (zero velocity and acceleration) at the same positions as at both
        neighbours (a rest inside a rest: any interpolation holds still there)."""
        P = self.positions[:, cols] if self.points else np.zeros((0, len(cols)))
        V = self.velocities[:, cols] if self.points else np.zeros((0, len(cols)))
        Acc = self.accelerations[:, cols] if self.points else np.zeros((0, len(cols)))
        m = len(P)
        keep = []
        for i in range(m):
            if 0 < i < m - 1 and np.all(V[i - 1 : i + 2] == 0) and np.all(Acc[i - 1 : i + 2] == 0) \
                    and np.array_equal(P[i - 1], P[i]) and np.array_equal(P[i], P[i + 1]):
                continue
            keep.append(i)
        return keep

    def to_messages(self, stamp: float = 0.0) -> list[dict[str, Any]]:
        """One ``trajectory_msgs/msg/JointTrajectory`` per controller, as dicts with exactly
        the message's fields. ``stamp`` (s) is ``header.stamp``; 0 means "start on receipt",
        as ROS 2 controllers read it."""
        out = []
        for c in self._controllers():
            cols = [self.joint_names.index(n) for n in c.joints]
            out.append({
                "header": {"stamp": duration_msg(stamp), "frame_id": self.frame_id},
                "joint_names": [self.joint_names[k] for k in cols],
                "points": [self.points[i].to_msg(cols) for i in self._kept(cols)],
            })
        return out

    def to_dict(self, stamp: float = 0.0) -> dict[str, Any]:
        """The program a ROS 2 cell loads (JSON-serialisable envelope).

        Keys: ``format`` (:data:`PROGRAM_FORMAT`), ``robot``, ``frame_id``,
        ``controllers`` (per controller ``name``, ``action_type``, ``message_type`` and
        ``joint_trajectory``: exactly a ``trajectory_msgs/msg/JointTrajectory``),
        ``waypoints`` (``label``, ``time_from_start`` ``{sec, nanosec}`` and per controller
        the index of the waypoint's point in its trajectory, or null when that trajectory
        holds still there without a point), ``duration`` (s) and ``units``.
        """
        ctrls = self._controllers()
        msgs = self.to_messages(stamp)
        index_maps = []
        for c in ctrls:
            cols = [self.joint_names.index(n) for n in c.joints]
            index_maps.append({i: k for k, i in enumerate(self._kept(cols))})
        return {
            "format": PROGRAM_FORMAT,
            "robot": self.robot,
            "frame_id": self.frame_id,
            "controllers": [{"name": c.name, "action_type": FOLLOW_ACTION_TYPE,
                             "message_type": TRAJECTORY_MSG_TYPE, "joint_trajectory": m}
                            for c, m in zip(ctrls, msgs)],
            "waypoints": [{"label": lb, "time_from_start": duration_msg(self.points[i].time_from_start),
                           "indices": {c.name: im.get(i) for c, im in zip(ctrls, index_maps)}}
                          for i, lb in self.waypoints],
            "duration": float(self.duration),
            "units": {"prismatic": "m, m/s, m/s^2", "revolute": "rad, rad/s, rad/s^2", "time": "s"},
        }

    @classmethod
    def from_dict(cls, d: dict[str, Any]) -> "JointTrajectory":
        """Inverse of :meth:`to_dict`: the controllers' trajectories merged into one over all
        their sample times (a controller's joints between its own samples by cubic Hermite
        interpolation, which is exact where it left out points at rest). Raises
        :class:`RobotError` (``bad_program``) on a malformed program."""
        if not isinstance(d, dict) or not isinstance(d.get("controllers"), list) or not d["controllers"]:
            raise RobotError("malformed robot program: need a non-empty 'controllers' list "
                             f"(format {PROGRAM_FORMAT})", kind="bad_program")
        names: list[str] = []
        ctrls: list[ControllerSpec] = []
        parts = []
        frame_id = "world"
        for ci, c in enumerate(d["controllers"]):
            where = f"controllers[{ci}]"
            try:
                msg = c["joint_trajectory"]
                jn = [str(n) for n in msg["joint_names"]]
                frame_id = str(msg["header"]["frame_id"])
                t = np.array([_seconds(p["time_from_start"], f"{where}.points[{k}].time_from_start")
                              for k, p in enumerate(msg["points"])])
                P = np.array([p["positions"] for p in msg["points"]], dtype=np.float64).reshape(len(t), -1)
                V = np.array([p["velocities"] if len(p["velocities"]) else [0.0] * len(jn)
                              for p in msg["points"]], dtype=np.float64).reshape(len(t), -1)
                Acc = np.array([p["accelerations"] if len(p.get("accelerations", [])) else [0.0] * len(jn)
                                for p in msg["points"]], dtype=np.float64).reshape(len(t), -1)
                name = str(c.get("name", f"controller_{ci}"))
            except (KeyError, TypeError, ValueError) as e:
                raise RobotError(f"malformed robot program, {where}: {type(e).__name__}: {e}",
                                 kind="bad_program") from None
            if not len(t) or P.shape[1] != len(jn) or V.shape != P.shape or Acc.shape != P.shape:
                raise RobotError(f"{where}: every point needs one position, velocity and "
                                 f"acceleration per joint ({len(jn)})", kind="bad_program")
            if np.any(np.diff(t) <= 0):
                raise RobotError(f"{where}: time_from_start must increase", kind="bad_program")
            dup = set(jn) & set(names)
            if dup:
                raise RobotError(f"{where}: joints {sorted(dup)} are in two controllers", kind="bad_program")
            names += jn
            ctrls.append(ControllerSpec(name, tuple(jn)))
            parts.append((t, P, V, Acc))
        tq = np.unique(np.concatenate([p[0] for p in parts]))
        Pm, Vm, Am = (np.zeros((len(tq), len(names))) for _ in range(3))
        col = 0
        for t, P, V, Acc in parts:
            n = P.shape[1]
            pos, vel = _hermite(t, P, V, tq)
            own = np.searchsorted(t, tq)
            hit = (own < len(t)) & (t[np.minimum(own, len(t) - 1)] == tq)
            pos[hit], vel[hit] = P[own[hit]], V[own[hit]]
            acc = np.zeros_like(pos)
            acc[hit] = Acc[own[hit]]
            Pm[:, col : col + n], Vm[:, col : col + n], Am[:, col : col + n] = pos, vel, acc
            col += n
        pts = [TrajectoryPoint(Pm[i].copy(), Vm[i].copy(), float(tq[i]), Am[i].copy()) for i in range(len(tq))]
        wps = []
        for wi, w in enumerate(d.get("waypoints", [])):
            try:
                tw = _seconds(w["time_from_start"], f"waypoints[{wi}].time_from_start")
                label = str(w["label"])
            except (KeyError, TypeError) as e:
                raise RobotError(f"malformed robot program, waypoints[{wi}]: {e}", kind="bad_program") from None
            k = int(np.argmin(np.abs(tq - tw)))
            if abs(tq[k] - tw) > 1e-9:
                raise RobotError(f"waypoint {label!r} at {tw} s is not at a point of the program",
                                 kind="bad_program")
            wps.append((k, label))
        return cls(names, pts, wps, str(d.get("robot", "")), frame_id, ctrls)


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


def _sample_times(T: float, V: float, A: float, sample_period: float) -> tuple[np.ndarray, np.ndarray]:
    """Sample times in (0, T] of one segment and s''(t) at each.

    The times are a grid of spacing <= ``sample_period``, the switch points (end of the
    acceleration, start of the deceleration), and one sample ``eps`` (<= 1 ms) to either side
    of every switch point and of both ends, inside the neighbouring phase; grid points within
    1 us of these are dropped. s'' is the phase's value, and at a switch point (and at T)
    the mean of the one-sided values. The close neighbours bound the error of quintic
    interpolation (positions, velocities and accelerations, as ``joint_trajectory_controller``
    does when accelerations are given) to intervals of length ``eps``.
    """
    ta = V / A
    cruise = T - 2.0 * ta
    switches = [ta] if cruise <= 1e-6 else [ta, T - ta]
    eps = min(1e-3, 0.1 * sample_period, ta / 3.0)
    eps_c = eps if len(switches) == 1 else min(eps, cruise / 3.0)
    near = [eps, ta - eps, T - eps]
    if len(switches) == 1:
        near += [ta + eps]
    else:
        near += [ta + eps_c, T - ta - eps_c, T - ta + eps]
    special = sorted(switches + near)
    m = max(1, int(math.ceil(T / sample_period)))
    grid = [float(x) for x in np.linspace(0.0, T, m + 1)[1:-1] if min(abs(x - w) for w in special) > 1e-6]
    ts = np.array(sorted(set(grid + special + [T])))
    acc = np.where(ts < ta, A, np.where(ts > T - ta, -A, 0.0))
    for w in switches:
        k = int(np.argmin(np.abs(ts - w)))
        left = A if w <= ta + 1e-12 else 0.0
        right = -A if w >= T - ta - 1e-12 else 0.0
        acc[k] = 0.5 * (left + right)
    acc[-1] = -0.5 * A  # the end: -A before, the robot at rest after (the next move adds its half)
    return ts, acc


_MIN_SEGMENT = 1e-3
"""Shortest move (s): keeps the samples of a tiny move more than 1 ns apart after rounding."""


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
        Largest spacing (s) of the samples within a segment (the switch points are added).
    speed_scale : float
        Fraction (0, 1] of the velocity and acceleration limits to use.

    Returns
    -------
    JointTrajectory
        With the robot's ``world_link`` as ``frame_id`` and its controllers.
    """
    W = np.asarray(waypoints, dtype=np.float64)
    n = len(robot.joint_names)
    if W.ndim != 2 or W.shape[1] != n or len(W) == 0:
        raise RobotError(f"waypoints must be a (k, {n}) array", kind="bad_program")
    if not (0.0 < speed_scale <= 1.0):
        raise RobotError("speed_scale must be in (0, 1]", kind="bad_program")
    if not (sample_period > 1e-3 and math.isfinite(sample_period)):
        raise RobotError("sample_period must be more than 1 ms", kind="bad_program")
    labels = list(labels) if labels is not None else [f"wp{i}" for i in range(len(W))]
    if len(labels) != len(W):
        raise RobotError("one label per waypoint", kind="bad_program")
    dwell = dict(dwell or {})
    for k, d in dwell.items():
        if not (d == 0 or (math.isfinite(d) and d >= 1e-3)):
            raise RobotError(f"dwell at waypoint {k} must be 0 or at least 1 ms, got {d}", kind="bad_program")
    vmax = robot.max_velocity * speed_scale
    amax = robot.max_acceleration * speed_scale
    pts = [TrajectoryPoint(W[0].copy(), np.zeros(n), 0.0, np.zeros(n))]
    wps: list[tuple[int, str]] = [(0, labels[0])]
    t0 = 0.0

    def add_dwell(i: int) -> None:
        # the rest, with a sample 1 ms after its start and before its end (for quintic
        # interpolation: the accelerations at the rest's ends are the moves' halves)
        nonlocal t0
        d = float(dwell.get(i, 0.0))
        if d > 0:
            eps = min(1e-3, d / 3.0)
            for dt in (eps, d - eps, d):
                pts.append(TrajectoryPoint(W[i].copy(), np.zeros(n), t0 + dt, np.zeros(n)))
            t0 += d

    add_dwell(0)
    for i in range(1, len(W)):
        delta = W[i] - W[i - 1]
        T, V, A = _segment_profile(delta, vmax, amax)
        if 0 < T < _MIN_SEGMENT:  # a tiny move (rounding between equal poses): the same profile, slower
            f = T / _MIN_SEGMENT
            T, V, A = _MIN_SEGMENT, V * f, A * f * f
        if T > 0:
            ts, sdd = _sample_times(T, V, A, sample_period)
            s, sd = _profile(ts, T, V, A)
            # the segment starts from the last point at rest: half its acceleration is this move's
            pts[-1].accelerations = pts[-1].accel() + 0.5 * A * delta
            for tt, ss, vv, aa in zip(ts[:-1], s[:-1], sd[:-1], sdd[:-1]):
                pts.append(TrajectoryPoint(W[i - 1] + delta * ss, delta * vv, t0 + float(tt), delta * aa))
            t0 += T
            pts.append(TrajectoryPoint(W[i].copy(), np.zeros(n), t0, delta * sdd[-1]))
        wps.append((len(pts) - 1, labels[i]))
        add_dwell(i)
    return JointTrajectory(list(robot.joint_names), pts, wps, robot.name, robot.world_link,
                           list(robot.controllers))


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


def move_time(robot: RobotDescription, qa: Sequence[float] | np.ndarray, qb: Sequence[float] | np.ndarray,
              speed_scale: float = 1.0) -> float:
    """Duration (s) of the synchronised move from joints ``qa`` to ``qb`` (``robot.joint_names``
    order, m and rad) that :func:`time_parameterize` makes: the trapezoid of the slowest joint
    under the velocity and acceleration limits (times ``speed_scale``); 0 for no move."""
    delta = np.asarray(qb, dtype=np.float64) - np.asarray(qa, dtype=np.float64)
    T, _, _ = _segment_profile(delta, robot.max_velocity * speed_scale, robot.max_acceleration * speed_scale)
    return max(T, _MIN_SEGMENT) if T > 0 else 0.0


def approach_joints(kin: Kinematics, view_joints: np.ndarray, camera2gripper: np.ndarray,
                    approach_distance: float = 0.05) -> np.ndarray | None:
    """Joints (n_joints,) of a view's approach (and retreat) pose: the view's gripper pose
    moved back ``approach_distance`` (m) along the camera's optical axis, same orientation,
    same gripper opening; the distance is halved while out of reach (down to 1 mm), then
    None (no approach)."""
    qv = np.asarray(view_joints, dtype=np.float64)
    g2w = kin.forward(qv)
    axis = (g2w @ camera2gripper)[:3, 2]
    d = float(approach_distance)
    while d >= 1e-3:
        try:
            return kin.inverse(make_transform(None, -d * axis) @ g2w, seed=qv, gripper=float(qv[-1]))
        except Unreachable:
            d /= 2.0
    return None


def append_visit(waypoints: list[np.ndarray], labels: list[str], dwells: dict[int, float], name: str,
                 approach: np.ndarray | None, view: np.ndarray, dwell: float) -> None:
    """Append one view's waypoints (joint vectors): ``approach`` (when there is one), the
    ``view`` itself with its ``dwell`` (s), and back out to ``approach`` as the retreat."""
    if approach is not None:
        waypoints.append(approach)
        labels.append(f"approach:{name}")
    waypoints.append(view)
    labels.append(f"view:{name}")
    dwells[len(waypoints) - 1] = dwell
    if approach is not None:
        waypoints.append(approach)
        labels.append(f"retreat:{name}")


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
        qa = approach_joints(kin, qv, c2g, approach_distance)
        append_visit(W, labels, dw, v.name, qa, qv, dwell)
    if return_home:
        h = robot.home.copy()
        h[-1] = grip
        W.append(h)
        labels.append("home")
    return time_parameterize(robot, np.array(W), labels, dwell=dw, sample_period=sample_period, speed_scale=speed_scale)
