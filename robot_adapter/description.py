"""Robot descriptions: loaded from files in ``robot_adapter/robots/`` (JSON), exported as URDF.

A description is a serial chain in URDF terms (joints with a parent link, a child link, an
``origin`` (xyz, rpy) of the joint frame in the parent link at zero, an ``axis`` and limits),
plus the fixed ``flange`` and ``gripper_frame`` (the seed's gripper frame G, the tool centre
point), a ``gripper`` finger joint and a ``home`` configuration. Units are SI: m, rad, s.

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

    # ------------------------------------------------------------------ URDF
    def to_urdf(self, camera2gripper: np.ndarray | None = None, camera_name: str = "camera") -> str:
        """URDF XML of the robot.

        Links: ``world`` and every joint's child; fixed joints ``flange`` and ``gripper_frame``
        (link ``gripper``: the seed's gripper frame G) and, when ``camera2gripper`` is given,
        ``<camera_name>_mount`` (link ``<camera_name>``, OpenCV axes: z along the optical
        axis). Limits carry ``velocity`` (m/s or rad/s) and ``effort``.
        """

        def origin_xml(T: np.ndarray) -> str:
            r, p, y = rpy_from_rotation(T[:3, :3])
            x = T[:3, 3]
            return (f'<origin xyz="{x[0]:.17g} {x[1]:.17g} {x[2]:.17g}" '
                    f'rpy="{r:.17g} {p:.17g} {y:.17g}"/>')

        links = [self.world_link] + [j.child for j in self.arm]
        lines = ['<?xml version="1.0"?>', f'<robot name="{escape(self.name)}">',
                 f"  <!-- {escape(self.title)}; generated by visplan robot_adapter; units m, rad, s -->"]
        fixed = [("flange", self.arm[-1].child, "flange", self.flange_origin),
                 ("gripper_frame", "flange", "gripper", self.gripper_origin)]
        if camera2gripper is not None:
            fixed.append((f"{camera_name}_mount", "gripper", camera_name, np.asarray(camera2gripper, dtype=np.float64)))
        links += ["flange", "gripper", self.gripper.child] + ([camera_name] if camera2gripper is not None else [])
        for ln in links:
            lines.append(f'  <link name="{escape(ln)}"/>')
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
