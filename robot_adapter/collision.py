"""Collision checks of the robot's bodies against the part, and view programs whose moves
are checked continuously (issue 16).

The bodies are the solids of ``robot_adapter.solids`` (the gantry, the wrist, the gripper
and the camera on its ``camera2gripper`` mount) as ``python-fcl`` boxes and cylinders; the
obstacles (the part and any occluders) are ``fcl.BVHModel`` triangle meshes in the world
(m). A pose is free when every solid keeps at least ``margin`` (m) from every obstacle and no
solid's centre is inside a closed obstacle (an fcl mesh is a surface: a body wholly inside a
part touches no triangle).

Moves are the joint-space straight lines ``q(s) = qa + s (qb - qa)``, ``0 <= s <= 1``, that
``robot_adapter.trajectory.time_parameterize`` follows (all joints share one normalised
profile, so the path does not depend on the timing). :meth:`CollisionChecker.check_move`
certifies a move by conservative advancement: at ``q(s)`` it asks fcl for each solid's
distance ``d`` to the obstacles, bounds how far any point of the solid can travel per unit
``s`` (``L``: the prismatic translation plus, for each wrist joint, its angle change times
the solid's largest distance from the wrist centre, plus the finger stroke), and steps by
``(d - margin) / L``, so no point can reach the obstacles between the checked poses. This is
a continuous check, not sampling: a 1 mm plate between two samples is found.

:func:`collision_free_view_program` builds the view program of
``robot_adapter.trajectory.view_program`` with every move checked: a colliding straight move
is replaced by retreat (the z axis up to its upper limit), travel (at that height), approach
(down), each checked too; a view whose bodies meet the part, or that no checked path reaches,
is reported unreachable with the reason and left out.
"""

from __future__ import annotations

from dataclasses import dataclass
from typing import Any, Sequence

import fcl
import numpy as np
import trimesh

from robot_adapter.errors import RobotError
from robot_adapter.kinematics import Kinematics
from robot_adapter.solids import Solid, camera_solids, robot_solids
from robot_adapter.trajectory import JointTrajectory, ViewTarget, append_visit, time_parameterize
from robot_adapter.transforms import check_transform, make_transform

__all__ = ["CollisionChecker", "MoveCheck", "ViewReachability", "collision_free_view_program"]


@dataclass
class MoveCheck:
    """Outcome of :meth:`CollisionChecker.check_move`.

    Attributes
    ----------
    free : bool
        The whole move keeps ``margin`` from the obstacles.
    min_distance : float
        Smallest solid-obstacle distance at the checked poses (m; <= 0 when touching).
    solid : str or None
        ``link/solid`` that came closest (the one that hits, when not free).
    s : float
        Path parameter of the closest (or first colliding) checked pose, 0..1.
    checks : int
        Number of poses queried.
    """

    free: bool
    min_distance: float
    solid: str | None
    s: float
    checks: int


@dataclass
class ViewReachability:
    """Whether a view made it into a collision-free program, and why not.

    Attributes
    ----------
    name : str
    reachable : bool
    reason : str or None
        Why not (the move or pose that collides, and the solid).
    path : str
        ``"straight"`` (direct move from the previous rest), ``"detour"`` (retreat, travel,
        approach), or ``""`` when not reachable.
    clearance : float
        Smallest distance (m) of the robot's solids to the obstacles at the view pose.
    """

    name: str
    reachable: bool
    reason: str | None = None
    path: str = ""
    clearance: float = float("nan")

    def to_dict(self) -> dict[str, Any]:
        return {"name": self.name, "reachable": self.reachable, "reason": self.reason,
                "path": self.path, "clearance": self.clearance}


def _geometry(s: Solid) -> Any:
    return fcl.Box(*s.dims) if s.shape == "box" else fcl.Cylinder(*s.dims)


def _fcl_transform(M: np.ndarray) -> fcl.Transform:
    return fcl.Transform(np.ascontiguousarray(M[:3, :3]), np.ascontiguousarray(M[:3, 3]))


class CollisionChecker:
    """The robot's solids against obstacle meshes (see the module docstring).

    Parameters
    ----------
    kin : Kinematics
    obstacles : sequence of trimesh.Trimesh
        In the world frame, metres.
    camera2gripper : (4, 4), optional
        The camera mount; with it the camera body and lens are checked too.
    margin : float
        Clearance (m) every solid must keep from the obstacles.
    links : sequence of str, optional
        Only the solids of these links (default all).
    resolution : float
        Distance (m) closer than ``margin + resolution`` counts as a contact during
        advancement (bounds the number of steps near grazing contact).
    """

    def __init__(self, kin: Kinematics, obstacles: Sequence[trimesh.Trimesh],
                 camera2gripper: np.ndarray | None = None, margin: float = 0.002,
                 links: Sequence[str] | None = None, resolution: float = 1e-4) -> None:
        if not obstacles:
            raise RobotError("collision checking needs at least one obstacle mesh", kind="bad_scene")
        if not (margin >= 0 and resolution > 0):
            raise RobotError("margin must be >= 0 and resolution > 0", kind="bad_scene")
        self.kin = kin
        robot = kin.robot
        self.camera2gripper = None if camera2gripper is None else check_transform(camera2gripper, "camera2gripper")
        solids = robot_solids(robot) + (camera_solids(robot, "camera") if self.camera2gripper is not None else [])
        if links is not None:
            solids = [s for s in solids if s.link in set(links)]
        self.solids = solids
        self.margin = float(margin)
        self.resolution = float(resolution)
        self._geoms = [_geometry(s) for s in solids]
        self._obstacles = []
        self._closed = []
        for m in obstacles:
            v = np.asarray(m.vertices, dtype=np.float64)
            f = np.asarray(m.faces, dtype=np.int64)
            if len(f) == 0:
                raise RobotError("an obstacle mesh has no triangles", kind="bad_scene")
            bvh = fcl.BVHModel()
            bvh.beginModel(len(v), len(f))
            bvh.addSubModel(v, f)
            bvh.endModel()
            self._obstacles.append(fcl.CollisionObject(bvh, fcl.Transform()))
            self._closed.append(m if m.is_watertight else None)
        self._lever = self._levers()

    @classmethod
    def for_part(cls, kin: Kinematics, part_mesh: trimesh.Trimesh, object2world: np.ndarray,
                 metres_per_unit: float = 1e-3, camera2gripper: np.ndarray | None = None,
                 occluders: Sequence[trimesh.Trimesh] = (), **kw: Any) -> "CollisionChecker":
        """A checker for a part (and occluders) given in part units at ``object2world``."""
        o2w = check_transform(object2world, "object2world")
        S = o2w @ np.diag([metres_per_unit] * 3 + [1.0])
        meshes = [m.copy().apply_transform(S) for m in [part_mesh, *occluders]]
        return cls(kin, meshes, camera2gripper=camera2gripper, **kw)

    # ------------------------------------------------------------------ poses
    def _links(self, q: np.ndarray) -> dict[str, np.ndarray]:
        L = self.kin.forward_chain(q)
        if self.camera2gripper is not None:
            L["camera"] = L[self.kin.robot.tcp_link] @ self.camera2gripper
        return L

    def _levers(self) -> list[tuple[float, float, float]]:
        """Per solid: (translation factor, wrist lever (m per rad), finger factor): how far
        its points can move per unit of the prismatic, wrist and gripper joint changes."""
        r = self.kin.robot
        names = [j.child for j in r.arm]
        wrist_links = set(names[3:]) | {r.flange_link, r.tcp_link, r.gripper_body_link, r.gripper.child, "camera"}
        out = []
        for s in self.solids:
            if s.link not in wrist_links:
                out.append((1.0, 0.0, 0.0))
                continue
            lever = 0.0
            for g in (r.gripper.lower, r.gripper.upper):
                q = np.r_[r.home[:6], g]
                L = self._links(q)
                centre = L[r.arm[3].child][:3, 3]  # the wrist centre: all three wrist axes meet here
                T = L[s.link]
                pts = s.bound_points() @ T[:3, :3].T + T[:3, 3]
                lever = max(lever, float(np.linalg.norm(pts - centre, axis=1).max()))
            out.append((1.0, lever, 1.0 if s.link == r.gripper.child else 0.0))
        return out

    def distances(self, q: Sequence[float] | np.ndarray, inside: bool = True) -> np.ndarray:
        """(n_solids,) distance (m) of each solid to the nearest obstacle at joints ``q``;
        0 when it touches or overlaps one, -1 when its centre is inside a closed one (tested
        only with ``inside``: a body cannot get inside during a move without touching)."""
        q = np.asarray(q, dtype=np.float64)
        L = self._links(q)
        out = np.empty(len(self.solids))
        for i, (s, g) in enumerate(zip(self.solids, self._geoms)):
            M = L[s.link] @ s.origin
            obj = fcl.CollisionObject(g, _fcl_transform(M))
            best = np.inf
            for k, ob in enumerate(self._obstacles):
                d = max(0.0, float(fcl.distance(obj, ob, fcl.DistanceRequest(), fcl.DistanceResult())))
                if d > 0 and inside and self._closed[k] is not None \
                        and bool(self._closed[k].contains(M[None, :3, 3])[0]):
                    d = -1.0
                best = min(best, d)
            out[i] = best
        return out

    def clearance(self, q: Sequence[float] | np.ndarray) -> tuple[float, str]:
        """Smallest solid-obstacle distance (m) at ``q`` and which solid (``link/name``)."""
        d = self.distances(q)
        i = int(np.argmin(d))
        return float(d[i]), f"{self.solids[i].link}/{self.solids[i].name}"

    def pose_free(self, q: Sequence[float] | np.ndarray) -> bool:
        """Every solid at least ``margin`` from every obstacle at ``q``."""
        return self.clearance(q)[0] >= self.margin

    # ------------------------------------------------------------------ moves
    def check_move(self, qa: Sequence[float] | np.ndarray, qb: Sequence[float] | np.ndarray,
                   max_checks: int = 20000) -> MoveCheck:
        """Certify the joint-space straight move from ``qa`` to ``qb`` (conservative
        advancement; see the module docstring). A move that needs more than ``max_checks``
        poses is reported not free."""
        qa = np.asarray(qa, dtype=np.float64)
        qb = np.asarray(qb, dtype=np.float64)
        delta = qb - qa
        trans = float(np.linalg.norm(self.kin._A @ delta[:3]))
        wrist = float(np.abs(delta[3:6]).sum())
        finger = float(abs(delta[6])) if delta.size > 6 else 0.0
        speed = np.array([t * trans + w * wrist + f * finger for t, w, f in self._lever])
        s, checks = 0.0, 0
        best = (np.inf, None, 0.0)
        while True:
            d = self.distances(qa + s * delta, inside=s == 0.0 or s >= 1.0)
            checks += 1
            i = int(np.argmin(d))
            name = f"{self.solids[i].link}/{self.solids[i].name}"
            if d[i] < best[0]:
                best = (float(d[i]), name, s)
            if d[i] < self.margin + (self.resolution if s < 1.0 else 0.0):
                return MoveCheck(False, float(d[i]), name, s, checks)
            if s >= 1.0:
                return MoveCheck(True, best[0], best[1], best[2], checks)
            if checks >= max_checks:
                return MoveCheck(False, best[0], best[1], s, checks)
            with np.errstate(divide="ignore"):
                steps = np.where(speed > 0, (d - self.margin) / speed, np.inf)
            s = min(1.0, s + float(steps.min()))


def _reason_move(what: str, mc: MoveCheck, margin: float) -> str:
    where = ("touches" if mc.min_distance <= 0 else
             f"comes inside the {margin * 1e3:.1f} mm margin ({mc.min_distance * 1e3:.2f} mm) of")
    return f"{what}: {mc.solid} {where} the part at {mc.s:.0%} of the move"


def collision_free_view_program(
    kin: Kinematics,
    start: Sequence[float] | np.ndarray,
    views: Sequence[ViewTarget],
    camera2gripper: np.ndarray,
    checker: CollisionChecker,
    approach_distance: float = 0.05,
    dwell: float = 0.5,
    return_home: bool = False,
    sample_period: float = 0.1,
    speed_scale: float = 1.0,
) -> tuple[JointTrajectory, list[ViewReachability]]:
    """A view program (approach, view with dwell, retreat per view, as
    ``robot_adapter.trajectory.view_program``) whose every move is checked by ``checker``.

    Per view: the view pose must be free (the camera body, lens, gripper and arm keep the
    margin from the part); the approach pose is moved back along the line of sight by
    ``approach_distance`` (halved down to 1 mm while it, or the move from it into the view,
    collides or is out of reach; without one the view is entered directly). The move from the
    previous rest to the approach pose is straight when free, else retreat (z up to its upper
    limit), travel and approach (down), each checked. A view that fails any of these is left
    out and reported with the reason; so is the return home.

    Returns
    -------
    program : JointTrajectory
        Waypoints ``start``, per view ``[retreat_up:<v>, travel:<v>,] approach:<v>, view:<v>,
        retreat:<v>``, and ``home`` if asked and reachable.
    reach : list of ViewReachability
        One per view, in order.
    """
    robot = kin.robot
    q0 = np.asarray(start, dtype=np.float64).reshape(-1).copy()
    if q0.size != len(robot.joint_names):
        raise RobotError(f"start must have {len(robot.joint_names)} joint values", kind="bad_program")
    c2g = check_transform(camera2gripper, "camera2gripper")
    d0, solid0 = checker.clearance(q0)
    if d0 < checker.margin:
        raise RobotError(f"the start pose already collides: {solid0} is {d0 * 1e3:.1f} mm from the part",
                         kind="start_in_collision")
    grip = float(q0[-1])
    zi = 2  # the z joint: the third prismatic joint (checked vertical below)
    if abs(abs(robot.arm[zi].axis @ np.array([0.0, 0.0, 1.0])) - 1.0) > 1e-9:
        raise RobotError("the retreat needs a vertical third axis", kind="bad_robot_description")
    z_up = robot.arm[zi].upper if robot.arm[zi].axis[2] > 0 else robot.arm[zi].lower

    def lifted(q: np.ndarray) -> np.ndarray:
        u = q.copy()
        u[zi] = z_up
        return u

    def connect(a: np.ndarray, b: np.ndarray) -> tuple[list[np.ndarray] | None, str, str | None]:
        """Intermediate waypoints from rest ``a`` to rest ``b`` (``[]``: straight), the path
        kind, or None and the reason."""
        mc = checker.check_move(a, b)
        if mc.free:
            return [], "straight", None
        ua, ub = lifted(a), lifted(b)
        for what, (x, y) in (("retreat (up)", (a, ua)), ("travel", (ua, ub)), ("approach (down)", (ub, b))):
            leg = checker.check_move(x, y)
            if not leg.free:
                return None, "", (_reason_move("the straight move", mc, checker.margin) + "; the detour's "
                                  + _reason_move(what, leg, checker.margin))
        return [ua, ub], "detour", None

    W = [q0.copy()]
    labels = ["start"]
    dw: dict[int, float] = {}
    reach: list[ViewReachability] = []
    cur = q0.copy()
    for v in views:
        qv = np.asarray(v.joints, dtype=np.float64).reshape(-1).copy()
        qv[-1] = grip
        if not kin.within_limits(qv):
            bad = [n for n, x, lo, hi in zip(robot.joint_names, qv, robot.lower, robot.upper) if not lo <= x <= hi]
            reach.append(ViewReachability(v.name, False, f"joint {bad[0]!r} outside its limits"))
            continue
        dv, sv = checker.clearance(qv)
        if dv < checker.margin:
            how = "is inside" if dv < 0 else ("touches" if dv == 0 else f"is {dv * 1e3:.1f} mm from")
            reach.append(ViewReachability(v.name, False, f"at the view {sv} {how} the part "
                                          f"(margin {checker.margin * 1e3:.1f} mm)", clearance=dv))
            continue
        g2w = kin.forward(qv)
        axis = (g2w @ c2g)[:3, 2]
        qa = None
        d = float(approach_distance)
        while d >= 1e-3:
            try:
                cand = kin.inverse(make_transform(None, -d * axis) @ g2w, seed=qv, gripper=grip)
            except RobotError:
                cand = None
            if cand is not None and checker.pose_free(cand) and checker.check_move(cand, qv).free:
                qa = cand
                break
            d /= 2.0
        entry = qa if qa is not None else qv
        legs, path, why = connect(cur, entry)
        if legs is None:
            reach.append(ViewReachability(v.name, False, why, clearance=dv))
            continue
        for q, lb in zip(legs, (f"retreat_up:{v.name}", f"travel:{v.name}")):
            W.append(q)
            labels.append(lb)
        append_visit(W, labels, dw, v.name, qa, qv, dwell)
        cur = entry.copy()
        reach.append(ViewReachability(v.name, True, None, path, dv))
    if return_home:
        h = robot.home.copy()
        h[-1] = grip
        legs, _, why = connect(cur, h)
        if legs is None:
            raise RobotError(f"no collision-free way home: {why}", kind="collision")
        for q, lb in zip(legs, ("retreat_up:home", "travel:home")):
            W.append(q)
            labels.append(lb)
        W.append(h)
        labels.append("home")
    prog = time_parameterize(robot, np.array(W), labels, dwell=dw, sample_period=sample_period,
                             speed_scale=speed_scale)
    return prog, reach
