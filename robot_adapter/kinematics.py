"""Forward and closed-form inverse kinematics of gantry robots like the CRR, and the search
over the camera's free roll about its optical axis for a pose within the joint limits.

Supported structure (checked when a :class:`Kinematics` is made): six arm joints, three
prismatic joints with linearly independent axes, then a spherical wrist of three revolute
joints about z, y and x (``R_wrist = Rz(q4) Ry(q5) Rx(q6)``, URDF rpy order); joint origins
carry no rotation, and only the prismatic joints and the first wrist joint carry a
translation (so the three wrist axes meet in one point, the wrist centre). The flange and
the gripper frame are fixed transforms after the wrist. The gripper (finger) joint does not
move the gripper frame.

Units: m, rad. Poses are 4 x 4 ``a2b`` matrices (robot_adapter.transforms).
"""

from __future__ import annotations

import math
from dataclasses import dataclass
from typing import Sequence

import numpy as np

from robot_adapter.description import RobotDescription
from robot_adapter.errors import RobotDescriptionError, Unreachable
from robot_adapter.transforms import (
    check_transform,
    compose,
    invert,
    make_transform,
    rot_z,
    rotation_from_rpy,
    rpy_from_rotation,
)

__all__ = ["Kinematics", "ViewSolution", "forward", "inverse"]

_TWO_PI = 2.0 * math.pi


def _wrap(a: float) -> float:
    """Angle wrapped to [-pi, pi)."""
    return (a + math.pi) % _TWO_PI - math.pi


@dataclass
class ViewSolution:
    """A reachable gripper pose for a camera view, from :meth:`Kinematics.solve_view`.

    Attributes
    ----------
    joints : (n_joints,) ndarray
        Joint values in ``robot.joint_names`` order (m, rad; the gripper joint as given).
    camera_roll : float
        Rotation (rad) about the optical axis added to the requested ``camera2object``.
    camera2object : (4, 4)
        The camera pose actually used: ``camera2object_requested @ Rz(camera_roll)``.
    gripper2world : (4, 4)
        The gripper pose the joints reach (equation 3).
    margin : float
        Smallest distance of an arm joint to its limits, as a fraction of its range.
    feasible_rolls : int
        How many of the sampled rolls were reachable.
    """

    joints: np.ndarray
    camera_roll: float
    camera2object: np.ndarray
    gripper2world: np.ndarray
    margin: float
    feasible_rolls: int


class Kinematics:
    """FK/IK for a :class:`RobotDescription` of the supported gantry structure."""

    def __init__(self, robot: RobotDescription) -> None:
        self.robot = robot
        arm = robot.arm
        if len(arm) != 6:
            raise RobotDescriptionError(f"{robot.name}: closed-form IK needs 6 arm joints, got {len(arm)}")
        if [j.type for j in arm] != ["prismatic"] * 3 + ["revolute"] * 3:
            raise RobotDescriptionError(f"{robot.name}: closed-form IK needs 3 prismatic then 3 revolute joints")
        for j in arm:
            if np.abs(j.origin[:3, :3] - np.eye(3)).max() > 1e-12:
                raise RobotDescriptionError(f"{robot.name}: joint {j.name!r}: origins must carry no rotation")
        for j in arm[4:]:
            if np.abs(j.origin[:3, 3]).max() > 1e-12:
                raise RobotDescriptionError(f"{robot.name}: joint {j.name!r}: the wrist axes must intersect (no offset)")
        for j, ax in zip(arm[3:], ([0, 0, 1], [0, 1, 0], [1, 0, 0])):
            if np.abs(j.axis - ax).max() > 1e-12:
                raise RobotDescriptionError(f"{robot.name}: wrist joint {j.name!r} must turn about {ax} (z, y, x wrist)")
        self._A = np.column_stack([j.axis for j in arm[:3]])
        if abs(np.linalg.det(self._A)) < 1e-9:
            raise RobotDescriptionError(f"{robot.name}: prismatic axes must be linearly independent")
        self._Ainv = np.linalg.inv(self._A)
        self._offset = sum((j.origin[:3, 3] for j in arm[:4]), np.zeros(3))
        self._gripper2wrist = compose(robot.flange_origin, robot.gripper_origin)
        self._lo = np.array([j.lower for j in arm])
        self._hi = np.array([j.upper for j in arm])
        self.names = robot.joint_names

    # ------------------------------------------------------------------ forward
    def _split(self, joints: Sequence[float] | np.ndarray) -> tuple[np.ndarray, float]:
        q = np.asarray(joints, dtype=np.float64).reshape(-1)
        n = len(self.robot.arm)
        if q.size == n:
            return q, float(self.robot.home[-1])
        if q.size == n + 1:
            return q[:n], float(q[n])
        raise ValueError(f"expected {n} or {n + 1} joint values, got {q.size}")

    def forward_chain(self, joints: Sequence[float] | np.ndarray) -> dict[str, np.ndarray]:
        """Poses of every link in the world (generic chain product of the description).

        Parameters
        ----------
        joints : (6,) or (7,) array
            Arm joint values (m, rad), optionally followed by the gripper opening (m).

        Returns
        -------
        dict
            Link name -> ``link2world`` (4, 4) for every link of ``robot.links``: the chain,
            ``flange``, ``tcp`` (the gripper frame G, = :meth:`forward`), ``gripper_body`` and
            the finger.
        """
        q, g = self._split(joints)
        out: dict[str, np.ndarray] = {self.robot.world_link: np.eye(4)}
        T = np.eye(4)
        for j, v in zip(self.robot.arm, q):
            T = T @ j.origin @ j.motion(float(v))
            out[j.child] = T
        r = self.robot
        fl = out[r.flange_link] = T @ r.flange_origin
        out[r.tcp_link] = fl @ r.gripper_origin
        out[r.gripper_body_link] = fl.copy()
        out[r.gripper.child] = fl @ r.gripper.origin @ r.gripper.motion(g)
        return out

    def forward(self, joints: Sequence[float] | np.ndarray) -> np.ndarray:
        """``gripper2world`` (4, 4) for joint values (6 arm values, optionally + gripper)."""
        q, _ = self._split(joints)
        T = make_transform(rotation_from_rpy(q[5], q[4], q[3]), self._offset + self._A @ q[:3])
        return T @ self._gripper2wrist

    # ------------------------------------------------------------------ inverse
    def candidates(self, gripper2world: np.ndarray) -> list[np.ndarray]:
        """All arm solutions (6,) of a gripper pose, ignoring limits (both wrist branches,
        each wrist angle also shifted by +-2 pi where that stays within its limits)."""
        T = check_transform(gripper2world, "gripper2world")
        W = T @ invert(self._gripper2wrist)
        qxyz = self._Ainv @ (W[:3, 3] - self._offset)
        r, p, y = rpy_from_rotation(W[:3, :3])
        branches = [(y, p, r), (_wrap(y + math.pi), _wrap(math.pi - p), _wrap(r + math.pi))]
        out: list[np.ndarray] = []
        for yaw, pitch, roll in branches:
            opts = []
            for k, a in enumerate((yaw, pitch, roll)):
                j = self.robot.arm[3 + k]
                vals = [a + s for s in (-_TWO_PI, 0.0, _TWO_PI) if j.within(a + s)]
                opts.append(vals if vals else [a])
            for a4 in opts[0]:
                for a5 in opts[1]:
                    for a6 in opts[2]:
                        out.append(np.array([qxyz[0], qxyz[1], qxyz[2], a4, a5, a6]))
        return out

    def _violations(self, q: np.ndarray) -> np.ndarray:
        return np.maximum(0.0, np.maximum(self._lo - q, q - self._hi))

    def inverse(
        self,
        gripper2world: np.ndarray,
        seed: Sequence[float] | np.ndarray | None = None,
        gripper: float | None = None,
        tol: float = 1e-12,
    ) -> np.ndarray:
        """Joint values that put the gripper frame at ``gripper2world``.

        Closed form: the wrist centre gives the prismatic joints by a 3 x 3 solve; the wrist
        rotation gives yaw, pitch, roll (two branches, and +-2 pi shifts). Among the solutions
        within the limits, the one closest to ``seed`` (default: home) is returned.

        Parameters
        ----------
        gripper2world : (4, 4)
        seed : (6,) or (7,) array, optional
            Joint values to stay close to (e.g. the current state).
        gripper : float, optional
            Gripper opening to put in the result (default: the seed's, else home's).
        tol : float
            Limit tolerance (m or rad).

        Returns
        -------
        (7,) ndarray in ``joint_names`` order.

        Raises
        ------
        Unreachable
            Naming the joint that fails on the closest candidate.
        """
        cands = self.candidates(gripper2world)
        ref = self.robot.home[:6] if seed is None else self._split(seed)[0]
        g = float(self.robot.home[-1] if seed is None else self._split(seed)[1]) if gripper is None else float(gripper)
        ok = [q for q in cands if np.all(self._violations(q) <= tol)]
        if ok:
            d = [float(np.sum((q - ref) ** 2)) for q in ok]
            q = ok[int(np.argmin(d))]
            return np.append(np.clip(q, self._lo, self._hi), g)
        raise self._unreachable(cands)

    def _unreachable(self, cands: list[np.ndarray], what: str = "gripper pose") -> Unreachable:
        span = self._hi - self._lo
        best = min(cands, key=lambda q: float(np.sum(self._violations(q) / span)))
        v = self._violations(best) / span
        k = int(np.argmax(v))
        j = self.robot.arm[k]
        return Unreachable(
            f"{what} unreachable: joint {j.name!r} would be {best[k]:.6g} {j.unit}, outside its limits "
            f"[{j.lower:.6g}, {j.upper:.6g}] {j.unit}",
            joint=j.name, value=float(best[k]), lower=j.lower, upper=j.upper)

    def within_limits(self, joints: Sequence[float] | np.ndarray, tol: float = 1e-12) -> bool:
        q = np.asarray(joints, dtype=np.float64).reshape(-1)
        return bool(np.all(q >= self.robot.lower[: q.size] - tol) and np.all(q <= self.robot.upper[: q.size] + tol))

    def margin(self, joints: Sequence[float] | np.ndarray) -> float:
        """Smallest distance of an arm joint to its limits, as a fraction of its range."""
        q, _ = self._split(joints)
        return float(np.min(np.minimum(q - self._lo, self._hi - q) / (self._hi - self._lo)))

    # ------------------------------------------------------------------ camera views
    def solve_view(
        self,
        camera2object: np.ndarray,
        object2world: np.ndarray,
        camera2gripper: np.ndarray,
        roll_samples: int = 360,
        seed: Sequence[float] | np.ndarray | None = None,
        gripper: float | None = None,
    ) -> ViewSolution:
        """Joint values that put the camera at ``camera2object``, free roll searched.

        The optical axis (camera z) and the camera centre are kept; the image is turned about
        the axis by ``phi`` in ``roll_samples`` equal steps over a full turn
        (``camera2object @ Rz(phi)``, the seed's "extra degree of freedom ... utilized to
        obtain feasible manipulator positions"). For each ``phi`` the gripper pose is
        equation 3, ``object2world @ camera2object(phi) @ gripper2camera``, solved in closed
        form; the reachable ``phi`` with the largest joint-limit margin is chosen (ties: the
        smallest ``|phi|``).

        Parameters
        ----------
        camera2object : (4, 4)
            Requested camera pose (metres), e.g. from :func:`planner.camera.look_at`.
        object2world : (4, 4)
            Object pose in the robot world (metres).
        camera2gripper : (4, 4)
            Hand-eye transform.
        roll_samples : int
            Number of rolls tried (360: one-degree steps).
        seed : array, optional
            Current joints, to prefer nearby wrist branches.
        gripper : float, optional
            Gripper opening to keep.

        Raises
        ------
        Unreachable
            When no roll gives a pose within the limits; names the failing joint of the
            closest candidate over all rolls.
        """
        c2o = check_transform(camera2object, "camera2object")
        o2w = check_transform(object2world, "object2world")
        g2c = invert(check_transform(camera2gripper, "camera2gripper"))
        n = int(roll_samples)
        if n < 1:
            raise ValueError("roll_samples must be positive")
        phis = np.array([0.0] + [p for p in np.linspace(-math.pi, math.pi, n, endpoint=False) if p != 0.0])
        best: tuple[float, float, np.ndarray, np.ndarray, np.ndarray] | None = None
        all_cands: list[np.ndarray] = []
        feasible = 0
        ref = self.robot.home[:6] if seed is None else self._split(seed)[0]
        g = float(self.robot.home[-1] if seed is None else self._split(seed)[1]) if gripper is None else float(gripper)
        span = self._hi - self._lo
        for phi in phis:
            c2o_phi = c2o @ make_transform(rot_z(float(phi)))
            g2w = o2w @ c2o_phi @ g2c
            cands = self.candidates(g2w)
            ok = [q for q in cands if np.all(self._violations(q) <= 1e-12)]
            if not ok:
                all_cands.extend(cands)
                continue
            q = min(ok, key=lambda q: float(np.sum((q - ref) ** 2)))
            m = float(np.min(np.minimum(q - self._lo, self._hi - q) / span))
            feasible += 1
            key = (m, -abs(float(phi)))
            if best is None or key > (best[0], best[1]):
                best = (m, -abs(float(phi)), q, c2o_phi, g2w)
                best_phi = float(phi)
        if best is None:
            raise self._unreachable(all_cands, what="camera view (all rolls about the optical axis)")
        m, _, q, c2o_phi, g2w = best
        return ViewSolution(np.append(q, g), best_phi, c2o_phi, g2w, m, feasible)


def forward(robot: RobotDescription, joints: Sequence[float] | np.ndarray) -> np.ndarray:
    """``gripper2world`` for joint values; see :meth:`Kinematics.forward`."""
    return Kinematics(robot).forward(joints)


def inverse(robot: RobotDescription, gripper2world: np.ndarray, seed: Sequence[float] | np.ndarray | None = None) -> np.ndarray:
    """Joint values for a gripper pose; see :meth:`Kinematics.inverse`."""
    return Kinematics(robot).inverse(gripper2world, seed=seed)
