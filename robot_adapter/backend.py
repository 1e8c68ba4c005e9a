"""Robot back-ends: the interface a joint program is executed through, and the simulated CRR.

Any back-end (the simulated CRR here; a real controller or a ROS ``FollowJointTrajectory``
client later) implements :class:`Backend`: ``execute(program) -> ExecutionReport`` and
``joint_state()``. The report gives the joint state reached and the gripper and camera poses
achieved at each ``view:*`` waypoint and at the end.
"""

from __future__ import annotations

from dataclasses import dataclass, field
from typing import Any, Protocol, runtime_checkable

import numpy as np

from robot_adapter.description import RobotDescription, load_robot
from robot_adapter.errors import ProgramRejected
from robot_adapter.kinematics import Kinematics
from robot_adapter.trajectory import JointTrajectory, time_parameterize
from robot_adapter.transforms import check_transform

__all__ = ["AchievedPose", "ExecutionReport", "Backend", "SimulatedCRR"]


@dataclass
class AchievedPose:
    """Where the robot actually was at a waypoint.

    Attributes
    ----------
    label : str
    joints : (n_joints,) ndarray
        Joint state reached (m, rad), as the encoders report it.
    gripper2world : (4, 4)
    camera2world : (4, 4) or None
        ``gripper2world @ camera2gripper`` with the back-end's camera mount, if it has one.
    """

    label: str
    joints: np.ndarray
    gripper2world: np.ndarray
    camera2world: np.ndarray | None

    def to_dict(self) -> dict[str, Any]:
        return {
            "label": self.label,
            "joints": [float(v) for v in self.joints],
            "gripper2world": self.gripper2world.tolist(),
            "camera2world": None if self.camera2world is None else self.camera2world.tolist(),
        }


@dataclass
class ExecutionReport:
    """Result of executing a program.

    Attributes
    ----------
    joint_names : list of str
    final_joints : (n_joints,) ndarray
    final : AchievedPose
        Pose at the end of the program.
    views : list of AchievedPose
        One per ``view:<name>`` waypoint, labelled ``<name>``.
    duration : float
        Program duration (s).
    points : int
        Number of trajectory points executed.
    """

    joint_names: list[str]
    final_joints: np.ndarray
    final: AchievedPose
    views: list[AchievedPose] = field(default_factory=list)
    duration: float = 0.0
    points: int = 0

    def view(self, name: str) -> AchievedPose:
        for v in self.views:
            if v.label == name:
                return v
        raise KeyError(name)

    def to_dict(self) -> dict[str, Any]:
        return {
            "joint_names": list(self.joint_names),
            "final_joints": [float(v) for v in self.final_joints],
            "final": self.final.to_dict(),
            "views": [v.to_dict() for v in self.views],
            "duration": self.duration,
            "points": self.points,
        }


@runtime_checkable
class Backend(Protocol):
    """What a robot back-end provides."""

    robot: RobotDescription

    def joint_state(self) -> np.ndarray:
        """Current joint values (n_joints,) in ``robot.joint_names`` order."""
        ...

    def execute(self, program: JointTrajectory) -> ExecutionReport:
        """Run a joint program; raise :class:`ProgramRejected` (and do not move) if it is invalid."""
        ...


class SimulatedCRR:
    """A simulated CRR (or any supported gantry description) that executes joint programs.

    Validation before moving (the whole program is refused, the state unchanged):
    joint names and order, finite values, strictly increasing ``time_from_start``, the first
    point at the current state, every point within the position limits, every stated
    velocity and every point-to-point average speed within the speed limits.

    Parameters
    ----------
    robot : RobotDescription, optional
        Default: the shipped ``crr`` description.
    camera2gripper : (4, 4), optional
        The camera mount (the simulation's *true* hand-eye transform), for camera poses.
    start : (n_joints,), optional
        Initial state (default home).
    joint_noise : (n_joints,) or float
        Standard deviation (m, rad) of the positioning error at each waypoint: the state
        reached is the commanded one plus Gaussian noise (clipped to the limits), and the
        report states the reached values (as encoders would). 0 = perfect.
    rng : numpy Generator or seed
    start_tolerance : float
        How far (m, rad) the first point may be from the current state.
    """

    def __init__(
        self,
        robot: RobotDescription | None = None,
        camera2gripper: np.ndarray | None = None,
        start: np.ndarray | None = None,
        joint_noise: float | np.ndarray = 0.0,
        rng: np.random.Generator | int | None = None,
        start_tolerance: float = 1e-6,
    ) -> None:
        self.robot = robot if robot is not None else load_robot("crr")
        self.kin = Kinematics(self.robot)
        self.camera2gripper = None if camera2gripper is None else check_transform(camera2gripper, "camera2gripper")
        n = len(self.robot.joint_names)
        self._q = np.array(self.robot.home if start is None else start, dtype=np.float64).reshape(-1)
        if self._q.size != n or not self.kin.within_limits(self._q):
            raise ProgramRejected("start state must have one value per joint, within the limits")
        self.joint_noise = np.broadcast_to(np.asarray(joint_noise, dtype=np.float64), (n,)).copy()
        self.rng = np.random.default_rng(rng)
        self.start_tolerance = float(start_tolerance)
        self.history: list[ExecutionReport] = []

    name = "simulated-crr"

    def joint_state(self) -> np.ndarray:
        return self._q.copy()

    def gripper_pose(self) -> np.ndarray:
        """Current ``gripper2world``."""
        return self.kin.forward(self._q)

    def _pose(self, label: str, q: np.ndarray) -> AchievedPose:
        g2w = self.kin.forward(q)
        c2w = None if self.camera2gripper is None else g2w @ self.camera2gripper
        return AchievedPose(label, q.copy(), g2w, c2w)

    def validate(self, program: JointTrajectory) -> None:
        """Raise :class:`ProgramRejected` if the program cannot be executed from the current state."""
        r = self.robot
        names = r.joint_names
        if list(program.joint_names) != names:
            raise ProgramRejected(f"program joints {list(program.joint_names)} do not match the robot's {names}")
        if not program.points:
            raise ProgramRejected("program has no points")
        lo, hi, vmax = r.lower, r.upper, r.max_velocity
        prev_t = -np.inf
        prev_q = None
        for i, p in enumerate(program.points):
            q = np.asarray(p.positions, dtype=np.float64)
            v = np.asarray(p.velocities, dtype=np.float64)
            if q.shape != (len(names),) or v.shape not in ((len(names),), (0,)):
                raise ProgramRejected(f"point {i}: positions/velocities must have {len(names)} values", point_index=i)
            if not (np.all(np.isfinite(q)) and np.all(np.isfinite(v)) and np.isfinite(p.time_from_start)):
                raise ProgramRejected(f"point {i}: non-finite values", point_index=i)
            if i == 0:
                if p.time_from_start < 0:
                    raise ProgramRejected("time_from_start must not be negative", point_index=0)
                far = np.abs(q - self._q) > self.start_tolerance
                if np.any(far):
                    k = int(np.argmax(far))
                    raise ProgramRejected(
                        f"program starts with {names[k]!r} = {q[k]:.6g} but the robot is at {self._q[k]:.6g}",
                        point_index=0, joint=names[k])
            elif not p.time_from_start > prev_t:
                raise ProgramRejected(f"point {i}: time_from_start must increase", point_index=i)
            for k, name in enumerate(names):
                j = r.joints[k]
                if not (lo[k] - 1e-9 <= q[k] <= hi[k] + 1e-9):
                    raise ProgramRejected(
                        f"point {i}: joint {name!r} = {q[k]:.6g} {j.unit} is outside its limits "
                        f"[{lo[k]:.6g}, {hi[k]:.6g}] {j.unit}", point_index=i, joint=name)
                if v.size and abs(v[k]) > vmax[k] * (1 + 1e-9):
                    raise ProgramRejected(
                        f"point {i}: joint {name!r} velocity {v[k]:.6g} {j.unit}/s exceeds its limit {vmax[k]:.6g}",
                        point_index=i, joint=name)
                if prev_q is not None:
                    speed = abs(q[k] - prev_q[k]) / (p.time_from_start - prev_t)
                    if speed > vmax[k] * (1 + 1e-6):
                        raise ProgramRejected(
                            f"point {i}: joint {name!r} moves at {speed:.6g} {j.unit}/s since the previous point, "
                            f"over its limit {vmax[k]:.6g}", point_index=i, joint=name)
            prev_t = p.time_from_start
            prev_q = q

    def execute(self, program: JointTrajectory) -> ExecutionReport:
        """Validate, then run the program: the state becomes the last point (plus noise)."""
        self.validate(program)
        views: list[AchievedPose] = []
        rest = {i: lb for i, lb in program.waypoints}
        q = self._q
        for i, p in enumerate(program.points):
            q = np.asarray(p.positions, dtype=np.float64).copy()
            if i in rest and np.any(self.joint_noise > 0):
                q = np.clip(q + self.rng.normal(0.0, 1.0, q.shape) * self.joint_noise, self.robot.lower, self.robot.upper)
            if i in rest and rest[i].startswith("view:"):
                views.append(self._pose(rest[i][5:], q))
        self._q = q
        rep = ExecutionReport(list(self.robot.joint_names), q.copy(), self._pose("final", q), views,
                              program.duration, len(program.points))
        self.history.append(rep)
        return rep

    def move_to(self, joints: np.ndarray, label: str = "target") -> ExecutionReport:
        """Execute a one-segment program from the current state to ``joints``."""
        prog = time_parameterize(self.robot, np.array([self._q, np.asarray(joints, dtype=np.float64)]), ["start", label])
        return self.execute(prog)
