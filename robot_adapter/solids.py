"""The robot's bodies as simple solids (boxes and cylinders), sized from its description.

These are the visual and collision geometry of the URDF (:meth:`RobotDescription.to_urdf`)
and the bodies the collision checks use (``robot_adapter.collision``). Every solid is fixed
in one link of the description; its pose in that link is ``solid2link`` and, as in URDF, a
box is centred on its frame and a cylinder is centred on its frame with its axis along z.
Units: m.

For the supported gantry (three prismatic joints, then a spherical wrist, see
``robot_adapter.kinematics``) the solids are:

* ``x_carriage``: the bridge beam, along the y joint's axis over the whole y travel (plus
  0.1 m each side), above the highest wrist position;
* ``y_carriage``: the carriage the ram slides through;
* ``z_column``: the ram, from 0.05 m above the wrist centre up through the carriage at every
  z value;
* ``yaw_link``, ``pitch_link``, ``wrist``: the wrist motors and the roll link reaching down to
  the flange (its length is the flange offset);
* ``flange``: a 10 mm disc;
* ``gripper_body``: the gripper housing on the flange, a guide rail along the finger stroke
  and the fixed jaw, whose inner face is the closed position of the finger;
* the finger link (the gripper joint's child): the moving jaw;
* ``camera`` (when a ``camera2gripper`` mount is given): the camera body behind the optical
  centre and the lens in front of it, sizes from the description's ``camera`` entry, by
  default the planner's built-in camera body (:data:`DEFAULT_CAMERA_BODY`).

The cross sections (0.06 m ram, 0.08 m beam, ...) are plausible values for a table-top gantry,
not manufacturer data, like the description's numbers (see its ``sources``).
"""

from __future__ import annotations

from dataclasses import dataclass
from typing import TYPE_CHECKING, Any

import numpy as np

import planner.camera
from robot_adapter.transforms import make_transform, rotation_from_rpy

if TYPE_CHECKING:  # pragma: no cover
    from robot_adapter.description import RobotDescription

__all__ = ["Solid", "robot_solids", "camera_solids", "tool_attachments", "camera_body_on", "DEFAULT_CAMERA_BODY"]

DEFAULT_CAMERA_BODY: dict[str, Any] = planner.camera.DEFAULT_CAMERA_BODY.to_dict()
"""Camera body (box, x y z in the OpenCV camera frame) and lens (cylinder along the optical
axis, ending at the optical centre), m: the planner's built-in camera body
(``planner.camera.DEFAULT_CAMERA_BODY``, that of ``Camera.javelin()``), so the viewpoints the
planner keeps clear of the part and the robot's collision checks use one size."""


@dataclass(frozen=True)
class Solid:
    """One simple solid fixed in a link.

    Attributes
    ----------
    link : str
        The link it belongs to.
    name : str
        What it is (``"beam"``, ``"ram"``, ``"lens"``, ...).
    shape : str
        ``"box"`` or ``"cylinder"``.
    dims : tuple of float
        Box: (size_x, size_y, size_z); cylinder: (radius, length). m.
    origin : (4, 4) ndarray
        ``solid2link``: the solid's centre frame in the link (a cylinder's axis is its z).
    """

    link: str
    name: str
    shape: str
    dims: tuple[float, ...]
    origin: np.ndarray

    def vertices(self) -> np.ndarray:
        """(k, 3) corner points of the solid (a cylinder as a 16-gon prism) in its link, m."""
        if self.shape == "box":
            h = np.asarray(self.dims) / 2.0
            pts = np.array([[sx, sy, sz] for sx in (-1, 1) for sy in (-1, 1) for sz in (-1, 1)]) * h
        else:
            r, length = self.dims
            a = np.linspace(0.0, 2 * np.pi, 16, endpoint=False)
            ring = np.column_stack([r * np.cos(a), r * np.sin(a)])
            pts = np.vstack([np.column_stack([ring, np.full(16, z)]) for z in (-length / 2, length / 2)])
        return pts @ self.origin[:3, :3].T + self.origin[:3, 3]

    def bound_points(self) -> np.ndarray:
        """(k, 3) points in the link whose convex hull contains the solid (a cylinder's
        16-gon circumscribed), for bounds on how far the solid's points are from a centre."""
        if self.shape == "box":
            return self.vertices()
        r, length = self.dims
        return Solid(self.link, self.name, self.shape, (r / float(np.cos(np.pi / 16)), length),
                     self.origin).vertices()


def _box(link: str, name: str, lo: Any, hi: Any) -> Solid:
    lo, hi = np.asarray(lo, dtype=np.float64), np.asarray(hi, dtype=np.float64)
    return Solid(link, name, "box", tuple(float(v) for v in hi - lo), make_transform(None, (lo + hi) / 2.0))


def _cylinder(link: str, name: str, radius: float, z0: float, z1: float, axis: str = "z",
              at: Any = (0.0, 0.0, 0.0)) -> Solid:
    """Cylinder of ``radius`` from ``z0`` to ``z1`` along the link's ``axis`` (x, y or z)."""
    rpy = {"z": (0.0, 0.0, 0.0), "y": (np.pi / 2, 0.0, 0.0), "x": (0.0, np.pi / 2, 0.0)}[axis]
    R = rotation_from_rpy(*rpy)
    centre = np.asarray(at, dtype=np.float64) + R[:, 2] * (z0 + z1) / 2.0
    return Solid(link, name, "cylinder", (float(radius), float(abs(z1 - z0))), make_transform(R, centre))


def robot_solids(robot: "RobotDescription") -> list[Solid]:
    """The robot's solids (without the camera), see the module docstring."""
    xj, yj, zj, yaw, pitch, roll = robot.arm
    z_travel = zj.upper - zj.lower
    h = zj.upper + 0.1  # carriage height above the wrist centre at z = 0, in the y_carriage frame
    out: list[Solid] = []
    # beam along the y axis over the y travel, above the carriage
    ya = yj.axis
    mid = ya * (yj.lower + yj.upper) / 2.0
    length = (yj.upper - yj.lower) + 0.2
    R = _frame_with_x(ya)
    beam_c = mid + zj.axis * (h + 0.07)
    out.append(Solid(xj.child, "beam", "box", (float(length), 0.08, 0.08), make_transform(R, beam_c)))
    out.append(_box(yj.child, "carriage", [-0.06, -0.06, h - 0.03], [0.06, 0.06, h + 0.03]))
    out.append(_box(zj.child, "ram", [-0.03, -0.03, 0.05], [0.03, 0.03, z_travel + 0.15]))
    out.append(_cylinder(yaw.child, "yaw_motor", 0.035, 0.012, 0.05, "z"))
    out.append(_cylinder(pitch.child, "pitch_motor", 0.03, -0.04, 0.04, "y"))
    # the roll link: from the wrist centre to the flange
    fl = robot.flange_origin[:3, 3]
    d = float(np.linalg.norm(fl))
    Rf = _frame_with_z(fl / d) if d > 0 else np.eye(3)
    out.append(Solid(roll.child, "roll_link", "cylinder", (0.025, d - 0.01),
                     make_transform(Rf, fl / 2.0 * (d - 0.01) / d)))
    out.append(_cylinder(robot.flange_link, "flange_disc", 0.04, 0.0, 0.01, "z"))
    g = robot.gripper
    stroke = g.upper
    fz = float(g.origin[2, 3])  # finger joint below the flange, along the tool axis
    # housing beside the flange axis, a guide rail along the stroke (off the centre line in y,
    # clear of a camera mounted over the stroke) and the jaws below it
    out.append(_box(robot.gripper_body_link, "housing", [-0.03, -0.025, 0.01], [0.025, 0.025, fz - 0.02]))
    out.append(_box(robot.gripper_body_link, "guide_rail", [-0.03, 0.004, fz - 0.02], [stroke + 0.015, 0.024, fz - 0.01]))
    out.append(_box(robot.gripper_body_link, "fixed_jaw", [-0.012, -0.01, fz - 0.01], [-0.002, 0.024, fz + 0.04]))
    out.append(_box(g.child, "moving_jaw", [0.002, -0.01, -0.01], [0.012, 0.024, 0.04]))
    return out


def camera_solids(robot: "RobotDescription", link: str = "camera") -> list[Solid]:
    """The camera body and lens in the camera link (OpenCV frame: z along the optical axis),
    sized by the description's ``camera`` entry (default :data:`DEFAULT_CAMERA_BODY`)."""
    c = {**DEFAULT_CAMERA_BODY, **(robot.raw.get("camera") or {})}
    sx, sy, sz = (float(v) for v in c["body_size"])
    r, ll = float(c["lens_radius"]), float(c["lens_length"])
    return [_box(link, "camera_body", [-sx / 2, -sy / 2, -ll - sz], [sx / 2, sy / 2, -ll]),
            _cylinder(link, "lens", r, -ll, 0.0, "z")]


def tool_attachments(robot: "RobotDescription", camera2gripper: np.ndarray) -> tuple[planner.camera.BodySolid, ...]:
    """The robot's solids that move rigidly with a camera mounted at ``camera2gripper``, as
    ``planner.camera.BodySolid`` in the camera frame (m), for the planner's viewpoint check
    (``planner.camera.CameraBody.attachments``).

    These are the solids of the links after the last wrist joint: the roll link, the flange,
    the gripper body and the moving jaw. The jaw is taken over its whole stroke (the box
    swept along the gripper axis from the lower to the upper opening), so the result holds at
    any opening. Links before the roll joint (the wrist motors, the gantry) turn or move
    relative to the camera and are left to the robot side's checks
    (``robot_adapter.collision``).
    """
    from robot_adapter.kinematics import Kinematics

    c2g = np.asarray(camera2gripper, dtype=np.float64)
    kin = Kinematics(robot)
    g = robot.gripper
    q = np.r_[robot.home[:6], g.lower]
    L = kin.forward_chain(q)
    camera2world = L[robot.tcp_link] @ c2g
    world2camera = np.linalg.inv(camera2world)
    rigid = {robot.arm[5].child, robot.flange_link, robot.gripper_body_link, g.child}
    out: list[planner.camera.BodySolid] = []
    stroke = float(g.upper - g.lower)
    for sol in robot_solids(robot):
        if sol.link not in rigid:
            continue
        origin = np.array(sol.origin, dtype=np.float64)
        dims = tuple(sol.dims)
        if sol.link == g.child:
            # the finger moves along g.axis (in the finger's parent frame = the finger frame
            # at the lower opening): sweep the jaw box along it, which stays a box when the
            # axis is one of the box's axes
            ax = origin[:3, :3].T @ (np.asarray(g.axis, dtype=np.float64) / np.linalg.norm(g.axis))
            k = int(np.argmax(np.abs(ax)))
            if sol.shape != "box" or abs(abs(ax[k]) - 1.0) > 1e-9:
                from robot_adapter.errors import RobotError

                raise RobotError("tool_attachments: the moving jaw must be a box with an axis along the "
                                 "stroke", kind="bad_robot_description")
            d = list(dims)
            d[k] += stroke
            dims = tuple(d)
            origin[:3, 3] += np.asarray(g.axis, dtype=np.float64) / np.linalg.norm(g.axis) * stroke / 2.0
        pose = world2camera @ L[sol.link] @ origin
        out.append(planner.camera.BodySolid(f"{sol.link}/{sol.name}", sol.shape, dims, pose))
    return tuple(out)


def camera_body_on(robot: "RobotDescription", camera2gripper: np.ndarray) -> planner.camera.CameraBody:
    """The camera body of the description's ``camera`` entry (default
    :data:`DEFAULT_CAMERA_BODY`) with :func:`tool_attachments` at ``camera2gripper``: what the
    planner should keep clear of the part for a camera carried by this robot (m)."""
    c = {**DEFAULT_CAMERA_BODY, **(robot.raw.get("camera") or {})}
    sx, sy, sz = (float(v) for v in c["body_size"])
    base = planner.camera.CameraBody((sx, sy, sz), float(c["lens_radius"]), float(c["lens_length"]))
    return base.with_attachments(tool_attachments(robot, camera2gripper))


def _frame_with_x(x: np.ndarray) -> np.ndarray:
    """A rotation whose x column is the unit vector ``x``."""
    x = x / np.linalg.norm(x)
    helper = np.array([0.0, 0.0, 1.0]) if abs(x[2]) < 0.9 else np.array([1.0, 0.0, 0.0])
    y = np.cross(helper, x)
    y /= np.linalg.norm(y)
    return np.column_stack([x, y, np.cross(x, y)])


def _frame_with_z(z: np.ndarray) -> np.ndarray:
    """A rotation whose z column is the unit vector ``z``."""
    R = _frame_with_x(z)
    return np.column_stack([R[:, 1], R[:, 2], R[:, 0]])
