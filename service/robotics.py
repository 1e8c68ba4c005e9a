"""The service's bridge to the robot adapter (issue 6): robot descriptions, hand-eye
calibration, object localization and joint programs for a plan's viewpoints.

Every function takes and returns plain JSON-ready values; input errors are raised as
``planner.errors.VisplanError`` subclasses (the API answers 422), anything else the library
chokes on is wrapped into :class:`BadRobotInput`.
"""

from __future__ import annotations

import math
from typing import Any, Mapping, Sequence

import numpy as np

from planner.errors import VisplanError
from service.planning import to_jsonable


class BadRobotInput(VisplanError):
    """Input the robot adapter could not use (a numerical failure on odd matrices)."""

    kind = "invalid"


def _default_object2world() -> np.ndarray:
    from robot_adapter.transforms import make_transform, rot_z

    # the simulated cell's part placement (robot_adapter.simulation.SimulatedCell)
    return make_transform(rot_z(math.radians(20.0)), [0.5, 0.35, 0.0])


def defaults() -> dict[str, Any]:
    """The documented defaults of the robot-program endpoint."""
    from robot_adapter.calibration import DEFAULT_CAMERA2GRIPPER

    return {"object2world": _default_object2world().tolist(),
            "camera2gripper": np.asarray(DEFAULT_CAMERA2GRIPPER).tolist()}


def robots() -> list[dict[str, Any]]:
    """All shipped robot descriptions (``description.to_dict()``)."""
    from robot_adapter import available_robots, load_robot

    return [to_jsonable(load_robot(n).to_dict()) for n in available_robots()]


def robot_urdf(robot_name: str, camera2gripper: Any | None = None, camera: bool = True) -> str:
    """URDF of a shipped robot (``RobotDescription.to_urdf``), with the camera link on
    ``camera2gripper`` (default the simulated cell's mount) unless ``camera`` is False."""
    from robot_adapter import load_robot
    from robot_adapter.transforms import check_transform

    robot = load_robot(robot_name)
    if not camera:
        return robot.to_urdf()
    c2g = check_transform(np.asarray(camera2gripper if camera2gripper is not None
                                     else defaults()["camera2gripper"], float), "camera2gripper")
    return robot.to_urdf(camera2gripper=c2g)


def robot_srdf(robot_name: str, camera2gripper: Any | None = None, camera: bool = True) -> str:
    """SRDF of a shipped robot (``robot_adapter.moveit.srdf``), matching :func:`robot_urdf`
    with the same arguments."""
    from robot_adapter import load_robot
    from robot_adapter.moveit import srdf
    from robot_adapter.transforms import check_transform

    robot = load_robot(robot_name)
    if not camera:
        return srdf(robot)
    c2g = check_transform(np.asarray(camera2gripper if camera2gripper is not None
                                     else defaults()["camera2gripper"], float), "camera2gripper")
    return srdf(robot, camera2gripper=c2g)


def _guard(fn: Any, *args: Any, **kw: Any) -> Any:
    try:
        return fn(*args, **kw)
    except VisplanError:
        raise
    except Exception as e:  # cv2.error, LinAlgError, ValueError on odd numbers
        raise BadRobotInput(f"the robot adapter could not use the input "
                            f"({type(e).__name__}: {e})") from None


def hand_eye(pairs: Sequence[Mapping[str, Any]], method: str) -> dict[str, Any]:
    """``robot_adapter.calibration.calibrate_hand_eye`` on pose pairs (metres)."""
    from robot_adapter.calibration import calibrate_hand_eye

    G = [np.asarray(p["gripper2base"], dtype=np.float64) for p in pairs]
    C = [np.asarray(p["target2camera"], dtype=np.float64) for p in pairs]
    res = _guard(calibrate_hand_eye, G, C, method=method)
    return to_jsonable(res.to_dict())


def localize(body: Mapping[str, Any]) -> dict[str, Any]:
    """PnP object pose (and equation 4 with a gripper pose and camera2gripper)."""
    from robot_adapter.localization import localize_object, object_pose_pnp
    from service.planning import build_camera

    camera = build_camera(body.get("camera"))
    obj = np.asarray(body["object_points"], dtype=np.float64)
    img = np.asarray(body["image_points"], dtype=np.float64)
    normal = None if body.get("visible_normal") is None else np.asarray(body["visible_normal"], float)
    if body.get("gripper2world") is not None:
        if body.get("camera2gripper") is None:
            raise BadRobotInput("gripper2world needs camera2gripper (the hand-eye transform) "
                                "to give object2world; send both, or neither",
                                kind="missing_camera2gripper")
        prior = body.get("prior_object2world")
        res = _guard(localize_object, camera, obj, img, np.asarray(body["gripper2world"], float),
                     np.asarray(body["camera2gripper"], float), visible_normal=normal,
                     prior_object2world=None if prior is None else np.asarray(prior, float))
    else:
        res = _guard(object_pose_pnp, camera, obj, img, visible_normal=normal)
    out = res.to_dict()
    out["camera"] = camera.to_dict()
    return to_jsonable(out)


def _add_camera_path(waypoints: list[dict[str, Any]], program: Any, kin: Any, object2world: np.ndarray,
                     camera2gripper: np.ndarray, metres_per_unit: float) -> None:
    """Add to each of ``program.to_dict()``'s ``waypoints`` where the camera is, in the part's
    frame and units (the frame of the plan's viewpoints): ``camera2object`` at the rest point
    and ``camera_track``, the camera's positions at the program's samples on the move that
    ends there (from the previous waypoint's position; empty for the first). The joints are
    the program's; the poses are the robot's forward kinematics with the program's frames."""
    from robot_adapter.transforms import invert, scale_translation

    world2object = invert(object2world)

    def camera2object(k: int) -> np.ndarray:
        c2o = world2object @ kin.forward(program.points[k].positions) @ camera2gripper
        return scale_translation(c2o, 1.0 / metres_per_unit)

    prev: int | None = None
    for entry, (k, _label) in zip(waypoints, program.waypoints):
        entry["camera2object"] = camera2object(k).tolist()
        track: list[list[float]] = []
        for j in range(k + 1 if prev is None else prev, k + 1):
            p = camera2object(j)[:3, 3].tolist()
            if not track or max(abs(a - b) for a, b in zip(p, track[-1])) > 1e-9:
                track.append(p)  # the samples of a dwell repeat the position
        entry["camera_track"] = track
        prev = k


def robot_program(robot_name: str, viewpoints: Sequence[Mapping[str, Any]], units: str | None,
                  object2world: Any | None, camera2gripper: Any | None,
                  approach_distance: float = 0.05, dwell: float = 0.5,
                  part_mesh: Any | None = None, occluder_meshes: Sequence[Any] = (),
                  collision_margin: float = 0.003, planning_scene: bool = False,
                  tour: bool = False) -> dict[str, Any]:
    """A joint program visiting every reachable viewpoint (free roll searched), and per
    viewpoint whether it is reachable (else the failing joint): the envelope of
    ``robot_adapter.trajectory.JointTrajectory.to_dict`` (one ROS 2 JointTrajectory per
    controller) with ``views``, the frames and the part's scale added. Viewpoint poses are in part
    units and are scaled to metres with the part's units (millimetres when unknown).

    With ``part_mesh`` (part units; and ``occluder_meshes``) every view pose and move is
    checked against them (``robot_adapter.collision``, margin ``collision_margin`` m): a
    view whose bodies meet the part, or that no checked path reaches, is reported with
    ``error.kind`` ``"collision"`` and the reason; ``collision`` in the answer says what was
    checked. With ``planning_scene`` (and ``part_mesh``) the answer has ``planning_scene``:
    the part and occluders as ``moveit_msgs/msg/CollisionObject`` at ``object2world``.

    With ``tour`` (a coverage's views, issue 17) the reachable views are visited in the
    order of least travel time (``robot_adapter.tour.order_views``: exact up to 8 views,
    nearest neighbour + 2-opt beyond) instead of the order given, and ``tour`` in the answer
    says which order (view ids), its travel time and the given order's (s), and how it was
    found; without, ``tour`` is None."""
    import planner.exchange
    from robot_adapter import Kinematics, Unreachable, ViewTarget, load_robot, view_program
    from robot_adapter.transforms import check_transform, scale_translation

    d = defaults()
    robot = load_robot(robot_name)
    kin = Kinematics(robot)
    o2w = check_transform(np.asarray(object2world if object2world is not None
                                     else d["object2world"], float), "object2world")
    c2g = check_transform(np.asarray(camera2gripper if camera2gripper is not None
                                     else d["camera2gripper"], float), "camera2gripper")
    scale, how = planner.exchange.metres_per_unit(units)
    views, targets = [], []
    seed = robot.home.copy()
    for vp in viewpoints:
        c2o = scale_translation(np.asarray(vp["camera2object"], float), scale)
        entry: dict[str, Any] = {"id": vp["id"], "kind": vp.get("kind"),
                                 "component": vp.get("component")}
        try:
            sol = _guard(kin.solve_view, c2o, o2w, c2g, seed=seed)
        except Unreachable as e:
            entry.update(reachable=False, error={
                "kind": "unreachable", "message": str(e), "joint": e.joint, "value": e.value,
                "lower": e.lower, "upper": e.upper})
            views.append(entry)
            continue
        entry.update(reachable=True, joints=sol.joints.tolist(), camera_roll=sol.camera_roll,
                     camera2object=scale_translation(sol.camera2object, 1.0 / scale).tolist(),
                     gripper2world=sol.gripper2world.tolist(), margin=sol.margin, error=None)
        views.append(entry)
        targets.append(ViewTarget(vp["id"], sol.joints))
        seed = sol.joints
    tour_info = None
    if tour:
        from robot_adapter.tour import order_views

        order, travel, given, method = _guard(order_views, kin, robot.home, targets, c2g,
                                              approach_distance)
        targets = [targets[k] for k in order]
        tour_info = {"order": [t.name for t in targets], "travel_time_s": travel,
                     "given_order_travel_time_s": given, "method": method}
    collision = None
    if part_mesh is None:
        program = _guard(view_program, kin, robot.home, targets, c2g,
                         approach_distance=approach_distance, dwell=dwell)
    else:
        from robot_adapter.collision import CollisionChecker, collision_free_view_program

        checker = _guard(CollisionChecker.for_part, kin, part_mesh, o2w, scale, c2g,
                         occluders=list(occluder_meshes), margin=collision_margin)
        program, reach = _guard(collision_free_view_program, kin, robot.home, targets, c2g, checker,
                                approach_distance=approach_distance, dwell=dwell)
        by_id = {r.name: r for r in reach}
        for entry in views:
            r = by_id.get(entry["id"])
            if r is None:
                continue
            entry.update(clearance=r.clearance, path=r.path or None)
            if not r.reachable:
                entry.update(reachable=False, error={"kind": "collision", "message": r.reason,
                                                     "joint": None, "value": None,
                                                     "lower": None, "upper": None})
        collision = {"checked": True, "margin": collision_margin,
                     "obstacles": 1 + len(occluder_meshes),
                     "bodies": [f"{b.link}/{b.name}" for b in checker.solids],
                     "method": "python-fcl distances, moves certified by conservative advancement"}
    out = program.to_dict()
    _add_camera_path(out["waypoints"], program, kin, o2w, c2g, scale)
    out.update(robot=robot.name, views=views, object2world=o2w.tolist(),
               camera2gripper=c2g.tolist(), metres_per_part_unit=scale, units_source=how,
               duration=float(program.duration), collision=collision, tour=tour_info)
    if planning_scene and part_mesh is not None:
        from robot_adapter.moveit import COLLISION_OBJECT_TYPE, collision_objects

        named = [("part", part_mesh)] + [(f"occluder_{i}", m) for i, m in enumerate(occluder_meshes)]
        out["planning_scene"] = {"message_type": COLLISION_OBJECT_TYPE,
                                 "collision_objects": collision_objects(named, o2w, scale, robot.world_link)}
    return to_jsonable(out)
