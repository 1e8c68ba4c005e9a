"""Robot descriptions: loaded from files in ``robot_adapter/robots/`` (JSON), exported as URDF.

A description is a serial chain in URDF terms (joints with a parent link, a child link, an
``origin`` (xyz, rpy) of the joint frame in the parent link at zero, an ``axis`` and limits),
plus the fixed ``flange`` (link ``flange`` on the wrist, joint ``wrist_to_flange``) and
``gripper_frame`` (link ``tcp``: the seed's gripper frame G, the tool centre point; joint
``flange_to_tcp``), the ``gripper`` joint (the seed's gripper joint: it moves the finger link
``gripper_finger``; the gripper housing is link ``gripper_body``), the ros2_control
``controllers`` and a ``home`` configuration. Units are SI: m, rad, s.

Joint order everywhere (``joint_names``): the arm joints in chain order, then the gripper.
"""

from __future__ import annotations

import json
import math
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any
from xml.sax.saxutils import escape

import numpy as np

from robot_adapter.errors import RobotDescriptionError
from robot_adapter.transforms import (
    make_transform,
    rotation_from_axis_angle,
    rpy_from_rotation,
    transform_from_rpy,
)

__all__ = ["JointSpec", "ControllerSpec", "RobotDescription", "ROBOTS_DIR", "load_robot", "available_robots"]

ROBOTS_DIR = Path(__file__).resolve().parent / "robots"


@dataclass(frozen=True)
class JointSpec:
    """One joint.

    Attributes
    ----------
    name : str
    type : str
        ``"prismatic"`` (m) or ``"revolute"`` (rad).
    parent, child : str
        Link names.
    origin : (4, 4) ndarray
        Joint frame in the parent link at zero joint value (``joint2parent``).
    axis : (3,) ndarray
        Unit motion axis in the joint frame.
    lower, upper : float
        Position limits (m or rad).
    max_velocity : float
        Speed limit (m/s or rad/s).
    max_acceleration : float
        Acceleration used for time parameterisation (m/s^2 or rad/s^2).
    effort : float
        URDF effort limit (N or N m); informational.
    """

    name: str
    type: str
    parent: str
    child: str
    origin: np.ndarray
    axis: np.ndarray
    lower: float
    upper: float
    max_velocity: float
    max_acceleration: float
    effort: float = 0.0

    def motion(self, q: float) -> np.ndarray:
        """(4, 4) child2joint-frame motion for joint value ``q``."""
        if self.type == "prismatic":
            return make_transform(None, self.axis * q)
        return make_transform(rotation_from_axis_angle(self.axis, q), None)

    def within(self, q: float, tol: float = 1e-12) -> bool:
        """Whether ``q`` is within the limits (with an absolute tolerance)."""
        return self.lower - tol <= q <= self.upper + tol

    @property
    def unit(self) -> str:
        return "m" if self.type == "prismatic" else "rad"


@dataclass(frozen=True)
class ControllerSpec:
    """One ros2_control trajectory controller of the robot and the joints it commands.

    Attributes
    ----------
    name : str
        Controller name, e.g. ``"arm_controller"`` (its action is
        ``/<name>/follow_joint_trajectory``).
    joints : tuple of str
        The joints it commands, in ``joint_names`` order.
    """

    name: str
    joints: tuple[str, ...]


def _origin(d: Any, where: str) -> np.ndarray:
    if not isinstance(d, dict):
        raise RobotDescriptionError(f"{where}: origin must be an object with xyz and rpy")
    try:
        xyz = [float(v) for v in d.get("xyz", [0, 0, 0])]
        rpy = [float(v) for v in d.get("rpy", [0, 0, 0])]
    except (TypeError, ValueError) as e:
        raise RobotDescriptionError(f"{where}: origin xyz/rpy must be numbers") from e
    if len(xyz) != 3 or len(rpy) != 3 or not all(map(math.isfinite, xyz + rpy)):
        raise RobotDescriptionError(f"{where}: origin xyz and rpy must be 3 finite numbers each")
    return transform_from_rpy(xyz, rpy)


def _joint(d: Any, where: str) -> JointSpec:
    if not isinstance(d, dict):
        raise RobotDescriptionError(f"{where} must be an object")
    try:
        name = str(d["name"])
        typ = str(d["type"])
        axis = np.asarray(d["axis"], dtype=np.float64)
        lower, upper = float(d["lower"]), float(d["upper"])
        vmax = float(d["max_velocity"])
        amax = float(d.get("max_acceleration", 4.0 * vmax))
        effort = float(d.get("effort", 0.0))
        parent, child = str(d["parent"]), str(d["child"])
    except KeyError as e:
        raise RobotDescriptionError(f"{where}: missing key {e.args[0]!r}") from e
    except (TypeError, ValueError) as e:
        raise RobotDescriptionError(f"{where}: {e}") from e
    if typ not in ("prismatic", "revolute"):
        raise RobotDescriptionError(f"{where} ({name}): type must be 'prismatic' or 'revolute', got {typ!r}")
    if axis.shape != (3,) or not np.all(np.isfinite(axis)) or np.linalg.norm(axis) == 0:
        raise RobotDescriptionError(f"{where} ({name}): axis must be a non-zero 3-vector")
    if not (math.isfinite(lower) and math.isfinite(upper) and lower < upper):
        raise RobotDescriptionError(f"{where} ({name}): need finite limits with lower < upper")
    if not (vmax > 0 and amax > 0 and math.isfinite(vmax) and math.isfinite(amax)):
        raise RobotDescriptionError(f"{where} ({name}): max_velocity and max_acceleration must be positive")
    return JointSpec(name, typ, parent, child, _origin(d.get("origin", {}), f"{where} ({name})"),
                     axis / np.linalg.norm(axis), lower, upper, vmax, amax, effort)


@dataclass(frozen=True)
class RobotDescription:
    """A robot as loaded from its description file.

    Attributes
    ----------
    name, title, description : str
    sources : list of str
        Where the numbers come from.
    arm : list of JointSpec
        Arm joints in chain order (for the CRR: x, y, z, yaw, pitch, roll).
    gripper : JointSpec
        The finger joint (does not move the gripper frame).
    flange_origin : (4, 4)
        ``flange2wrist`` (wrist = child link of the last arm joint).
    gripper_origin : (4, 4)
        ``gripper2flange``: the gripper frame G (tool centre point) on the flange.
    home : (n_joints,) ndarray
        Home configuration in ``joint_names`` order.
    raw : dict
        The file's content.
    world_link : str
        The fixed frame the chain hangs from (``header.frame_id`` of the programs).
    controllers : tuple of ControllerSpec
        The trajectory controllers, each joint in exactly one (the file's ``controllers``;
        default ``arm_controller`` for the arm joints and ``gripper_controller`` for the
        gripper joint).
    flange_link, flange_joint : str
        The flange link and the fixed joint that holds it on the wrist.
    tcp_link, tcp_joint : str
        The tool centre point link (the seed's gripper frame G: what ``Kinematics.forward``
        gives) and its fixed joint on the flange.
    gripper_body_link : str
        The gripper housing (fixed on the flange; the gripper joint's parent is the flange).
    """

    name: str
    title: str
    description: str
    sources: list[str]
    arm: list[JointSpec]
    gripper: JointSpec
    flange_origin: np.ndarray
    gripper_origin: np.ndarray
    home: np.ndarray
    raw: dict = field(repr=False, default_factory=dict)
    world_link: str = "world"
    controllers: tuple[ControllerSpec, ...] = ()
    flange_link: str = "flange"
    flange_joint: str = "wrist_to_flange"
    tcp_link: str = "tcp"
    tcp_joint: str = "flange_to_tcp"
    gripper_body_link: str = "gripper_body"

    @property
    def joints(self) -> list[JointSpec]:
        """All joints in ``joint_names`` order (arm, then gripper)."""
        return list(self.arm) + [self.gripper]

    @property
    def joint_names(self) -> list[str]:
        return [j.name for j in self.joints]

    @property
    def lower(self) -> np.ndarray:
        return np.array([j.lower for j in self.joints])

    @property
    def upper(self) -> np.ndarray:
        return np.array([j.upper for j in self.joints])

    @property
    def max_velocity(self) -> np.ndarray:
        return np.array([j.max_velocity for j in self.joints])

    @property
    def max_acceleration(self) -> np.ndarray:
        return np.array([j.max_acceleration for j in self.joints])

    def joint(self, name: str) -> JointSpec:
        for j in self.joints:
            if j.name == name:
                return j
        raise KeyError(name)

    def to_dict(self) -> dict[str, Any]:
        """JSON-serialisable description (the file's content, plus the derived joint order)."""
        d = dict(self.raw)
        d["joint_names"] = self.joint_names
        return d

    @property
    def links(self) -> list[str]:
        """All link names of the robot (without a camera), base first."""
        return ([self.world_link] + [j.child for j in self.arm]
                + [self.flange_link, self.tcp_link, self.gripper_body_link, self.gripper.child])

    # ------------------------------------------------------------------ URDF
    def to_urdf(self, camera2gripper: np.ndarray | None = None, camera_name: str = "camera") -> str:
        """URDF XML of the robot, with visual and collision geometry.

        Links: ``world``, every joint's child, ``flange`` (fixed joint ``wrist_to_flange``),
        ``tcp`` (``flange_to_tcp``: the seed's gripper frame G), ``gripper_body``
        (``flange_to_gripper_body``) and, when ``camera2gripper`` is given, ``<camera_name>``
        (fixed joint ``tcp_to_<camera_name>``; OpenCV axes: z along the optical axis). Every
        solid of ``robot_adapter.solids`` is a ``<visual>`` and a ``<collision>`` of its link.
        Limits carry ``velocity`` (m/s or rad/s) and ``effort``.
        """
        from robot_adapter.solids import camera_solids, robot_solids

        def origin_xml(T: np.ndarray) -> str:
            r, p, y = rpy_from_rotation(T[:3, :3])
            x = T[:3, 3]
            return (f'<origin xyz="{x[0]:.17g} {x[1]:.17g} {x[2]:.17g}" '
                    f'rpy="{r:.17g} {p:.17g} {y:.17g}"/>')

        solids = robot_solids(self)
        links = list(self.links)
        fixed = [(self.flange_joint, self.arm[-1].child, self.flange_link, self.flange_origin),
                 (self.tcp_joint, self.flange_link, self.tcp_link, self.gripper_origin),
                 (f"{self.flange_link}_to_{self.gripper_body_link}", self.flange_link,
                  self.gripper_body_link, np.eye(4))]
        if camera2gripper is not None:
            fixed.append((f"{self.tcp_link}_to_{camera_name}", self.tcp_link, camera_name,
                          np.asarray(camera2gripper, dtype=np.float64)))
            links.append(camera_name)
            solids += camera_solids(self, camera_name)
        colours = {"beam": "frame", "carriage": "frame", "ram": "frame", "camera_body": "camera",
                   "lens": "camera"}
        lines = ['<?xml version="1.0"?>', f'<robot name="{escape(self.name)}">',
                 f"  <!-- {escape(self.title)}; generated by visplan robot_adapter; units m, rad, s -->",
                 '  <material name="frame"><color rgba="0.75 0.75 0.78 1"/></material>',
                 '  <material name="wrist"><color rgba="0.25 0.35 0.6 1"/></material>',
                 '  <material name="camera"><color rgba="0.1 0.1 0.1 1"/></material>']
        for ln in links:
            mine = [s_ for s_ in solids if s_.link == ln]
            if not mine:
                lines.append(f'  <link name="{escape(ln)}"/>')
                continue
            lines.append(f'  <link name="{escape(ln)}">')
            for sol in mine:
                geo = (f'<box size="{sol.dims[0]:.17g} {sol.dims[1]:.17g} {sol.dims[2]:.17g}"/>'
                       if sol.shape == "box" else
                       f'<cylinder radius="{sol.dims[0]:.17g}" length="{sol.dims[1]:.17g}"/>')
                mat = colours.get(sol.name, "wrist")
                lines += [f'    <visual name="{escape(sol.name)}">', f"      {origin_xml(sol.origin)}",
                          f"      <geometry>{geo}</geometry>", f'      <material name="{mat}"/>',
                          "    </visual>",
                          f'    <collision name="{escape(sol.name)}">', f"      {origin_xml(sol.origin)}",
                          f"      <geometry>{geo}</geometry>", "    </collision>"]
            lines.append("  </link>")
        for j in self.joints:
            a = j.axis
            lines += [
                f'  <joint name="{escape(j.name)}" type="{j.type}">',
                f'    <parent link="{escape(j.parent)}"/>',
                f'    <child link="{escape(j.child)}"/>',
                f"    {origin_xml(j.origin)}",
                f'    <axis xyz="{a[0]:.17g} {a[1]:.17g} {a[2]:.17g}"/>',
                f'    <limit lower="{j.lower:.17g}" upper="{j.upper:.17g}" velocity="{j.max_velocity:.17g}" effort="{j.effort:.17g}"/>',
                "  </joint>",
            ]
        for name, parent, child, T in fixed:
            lines += [
                f'  <joint name="{escape(name)}" type="fixed">',
                f'    <parent link="{escape(parent)}"/>',
                f'    <child link="{escape(child)}"/>',
                f"    {origin_xml(T)}",
                "  </joint>",
            ]
        lines.append("</robot>")
        return "\n".join(lines) + "\n"


def _parse(d: Any, source: str) -> RobotDescription:
    if not isinstance(d, dict):
        raise RobotDescriptionError(f"{source}: a robot description must be a JSON object")
    for key in ("name", "joints", "flange", "gripper_frame", "gripper"):
        if key not in d:
            raise RobotDescriptionError(f"{source}: missing key {key!r}")
    if not isinstance(d["joints"], list) or not d["joints"]:
        raise RobotDescriptionError(f"{source}: joints must be a non-empty list")
    arm = [_joint(j, f"{source}: joints[{i}]") for i, j in enumerate(d["joints"])]
    gripper = _joint(d["gripper"], f"{source}: gripper")
    names = [j.name for j in arm] + [gripper.name]
    if len(set(names)) != len(names):
        raise RobotDescriptionError(f"{source}: joint names must be unique, got {names}")
    world = arm[0].parent
    for prev, j in zip(arm, arm[1:]):
        if j.parent != prev.child:
            raise RobotDescriptionError(f"{source}: joint {j.name!r} must hang from link {prev.child!r}")
    fl, gf = d["flange"], d["gripper_frame"]
    if not isinstance(fl, dict) or not isinstance(gf, dict):
        raise RobotDescriptionError(f"{source}: flange and gripper_frame must be objects")
    frames = {"flange_link": str(fl.get("child", "flange")), "flange_joint": str(fl.get("joint", "wrist_to_flange")),
              "tcp_link": str(gf.get("child", "tcp")), "tcp_joint": str(gf.get("joint", "flange_to_tcp")),
              "gripper_body_link": str(d.get("gripper_body_link", "gripper_body"))}
    if gripper.parent != frames["flange_link"]:
        raise RobotDescriptionError(f"{source}: the gripper joint must hang from the flange link "
                                    f"{frames['flange_link']!r}, not {gripper.parent!r}")
    all_links = [world] + [j.child for j in arm] + [frames["flange_link"], frames["tcp_link"],
                                                   frames["gripper_body_link"], gripper.child]
    if len(set(all_links)) != len(all_links):
        raise RobotDescriptionError(f"{source}: link names must be unique, got {all_links}")
    all_joints = names + [frames["flange_joint"], frames["tcp_joint"],
                          f"{frames['flange_link']}_to_{frames['gripper_body_link']}"]
    if len(set(all_joints)) != len(all_joints) or set(all_joints) & set(all_links):
        raise RobotDescriptionError(f"{source}: joint names must be unique and differ from the "
                                    f"link names; joints {all_joints}, links {all_links}")
    flange_origin = _origin(fl.get("origin", {}), f"{source}: flange")
    gripper_origin = _origin(gf.get("origin", {}), f"{source}: gripper_frame")
    home_d = d.get("home", {})
    if not isinstance(home_d, dict):
        raise RobotDescriptionError(f"{source}: home must map joint names to values")
    controllers = _controllers(d.get("controllers"), names, [j.name for j in arm], gripper.name, source)
    home = []
    for j in arm + [gripper]:
        v = float(home_d.get(j.name, min(max(0.0, j.lower), j.upper)))
        if not j.within(v):
            raise RobotDescriptionError(f"{source}: home value of {j.name!r} ({v}) is outside its limits")
        home.append(v)
    return RobotDescription(
        name=str(d["name"]),
        title=str(d.get("title", d["name"])),
        description=str(d.get("description", "")),
        sources=[str(s) for s in d.get("sources", [])],
        arm=arm,
        gripper=gripper,
        flange_origin=flange_origin,
        gripper_origin=gripper_origin,
        home=np.array(home),
        raw=d,
        world_link=world,
        controllers=controllers,
        **frames,
    )


def _controllers(d: Any, names: list[str], arm: list[str], gripper: str,
                 source: str) -> tuple[ControllerSpec, ...]:
    """The ``controllers`` list of a description file (or the arm/gripper default), checked
    so that every joint is commanded by exactly one controller."""
    if d is None:
        return (ControllerSpec("arm_controller", tuple(arm)), ControllerSpec("gripper_controller", (gripper,)))
    if not isinstance(d, list) or not d:
        raise RobotDescriptionError(f"{source}: controllers must be a non-empty list of "
                                    f"{{name, joints}} objects")
    out, seen = [], []
    for i, c in enumerate(d):
        if not isinstance(c, dict) or not isinstance(c.get("name"), str) or not isinstance(c.get("joints"), list):
            raise RobotDescriptionError(f"{source}: controllers[{i}] must be an object with a "
                                        f"name and a list of joints")
        unknown = [j for j in c["joints"] if j not in names]
        if unknown or not c["joints"]:
            raise RobotDescriptionError(f"{source}: controllers[{i}] ({c['name']}) names unknown "
                                        f"joints {unknown} (joints: {names})" if unknown else
                                        f"{source}: controllers[{i}] ({c['name']}) has no joints")
        seen += list(c["joints"])
        out.append(ControllerSpec(c["name"], tuple(n for n in names if n in c["joints"])))
    if sorted(seen) != sorted(names):
        raise RobotDescriptionError(f"{source}: every joint must be in exactly one controller; "
                                    f"got {seen} for joints {names}")
    if len({c.name for c in out}) != len(out):
        raise RobotDescriptionError(f"{source}: controller names must be unique")
    return tuple(out)


def available_robots() -> list[str]:
    """Names of the descriptions shipped in ``robot_adapter/robots/``."""
    return sorted(p.stem for p in ROBOTS_DIR.glob("*.json"))


def load_robot(name_or_path: str | Path = "crr") -> RobotDescription:
    """Load a robot description: a shipped name (``"crr"``) or a path to a JSON file."""
    p = Path(name_or_path)
    if p.suffix.lower() != ".json":
        p = ROBOTS_DIR / f"{name_or_path}.json"
        if not p.exists():
            raise RobotDescriptionError(f"unknown robot {name_or_path!r}; available: {available_robots()}",
                                        kind="unknown_robot")
    try:
        d = json.loads(p.read_text())
    except (OSError, json.JSONDecodeError) as e:
        raise RobotDescriptionError(f"cannot read robot description {p}: {e}") from e
    return _parse(d, p.name)


def robot_from_dict(d: dict[str, Any], source: str = "description") -> RobotDescription:
    """A robot description from an already-parsed JSON object."""
    return _parse(d, source)
