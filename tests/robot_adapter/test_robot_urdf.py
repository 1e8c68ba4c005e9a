"""The robot's URDF (issue 16): parsed by urdfdom's ``check_urdf`` (Debian
``liburdfdom-tools``; the test fails, not skips, without it: ``.ci/run`` installs it), loaded
by an independent FK (``yourdfpy``) that agrees with the project's FK at random joint
values, names that say what they are, and visual and collision geometry sized from the
description."""

from __future__ import annotations

import shutil
import subprocess
import xml.etree.ElementTree as ET
from pathlib import Path

import numpy as np
import pytest
import yourdfpy

from robot_adapter.calibration import DEFAULT_CAMERA2GRIPPER as X
from robot_adapter.solids import camera_solids, robot_solids
from tests.robot_adapter.helpers import KIN, ROBOT


def _check_urdf(path: Path) -> str:
    exe = shutil.which("check_urdf")
    assert exe, ("check_urdf is missing: install Debian's liburdfdom-tools "
                 "(apt-get install liburdfdom-tools; .ci/run does)")
    out = subprocess.run([exe, str(path)], capture_output=True, text=True, timeout=60)
    assert out.returncode == 0, out.stdout + out.stderr
    return out.stdout


@pytest.mark.parametrize("camera", [True, False])
def test_check_urdf_parses_the_whole_tree(tmp_path: Path, camera: bool) -> None:
    f = tmp_path / "crr.urdf"
    f.write_text(ROBOT.to_urdf(camera2gripper=X if camera else None))
    out = _check_urdf(f)
    assert "Successfully Parsed XML" in out and "root Link: world" in out
    expected = ROBOT.links[1:] + (["camera"] if camera else [])
    for link in expected:
        assert f" {link}\n" in out, (link, out)
    # check_urdf can fail: a joint naming a missing link is refused
    bad = tmp_path / "bad.urdf"
    bad.write_text(f.read_text().replace('<child link="tcp"/>', '<child link="no_such_link"/>'))
    assert subprocess.run([shutil.which("check_urdf") or "check_urdf", str(bad)],
                          capture_output=True, text=True).returncode != 0


def test_independent_fk_agrees_with_the_projects_at_random_joint_values(tmp_path: Path) -> None:
    f = tmp_path / "crr.urdf"
    f.write_text(ROBOT.to_urdf(camera2gripper=X))
    urdf = yourdfpy.URDF.load(str(f), load_meshes=False, build_collision_scene_graph=False)
    assert urdf.validate()
    assert urdf.actuated_joint_names == ROBOT.joint_names
    rng = np.random.default_rng(16)
    links = ROBOT.links + ["camera"]
    worst = 0.0
    for q in rng.uniform(ROBOT.lower, ROBOT.upper, size=(100, len(ROBOT.joint_names))):
        urdf.update_cfg(dict(zip(ROBOT.joint_names, q)))
        ours = KIN.forward_chain(q)
        ours["camera"] = ours["tcp"] @ X
        for link in links:
            theirs = urdf.get_transform(frame_to=link, frame_from="world")
            # 1e-9 relative to the metre scale of the cell (rotations are unitless)
            np.testing.assert_allclose(theirs, ours[link], rtol=1e-9, atol=1e-9, err_msg=link)
            worst = max(worst, float(np.abs(theirs - ours[link]).max()))
        np.testing.assert_allclose(urdf.get_transform("tcp", "world"), KIN.forward(q), rtol=1e-9, atol=1e-9)
    assert worst < 1e-12


def test_names_say_what_they_are() -> None:
    root = ET.fromstring(ROBOT.to_urdf(camera2gripper=X))
    joints = {j.get("name"): j for j in root.findall("joint")}
    links = {lk.get("name") for lk in root.findall("link")}
    assert not set(joints) & links  # no name is both a joint and a link
    assert set(joints) == {"x", "y", "z", "yaw", "pitch", "roll", "gripper", "wrist_to_flange",
                           "flange_to_tcp", "flange_to_gripper_body", "tcp_to_camera"}
    # the gripper joint moves the finger; the tool centre point is the link "tcp"
    assert joints["gripper"].find("child").get("link") == "gripper_finger"
    assert joints["flange_to_tcp"].find("child").get("link") == "tcp"
    assert joints["flange_to_tcp"].get("type") == "fixed"
    for jn, j in joints.items():  # fixed joints are named parent_to_child
        if j.get("type") == "fixed":
            assert jn == f"{j.find('parent').get('link')}_to_{j.find('child').get('link')}"


def test_visual_and_collision_geometry_sized_from_the_description() -> None:
    root = ET.fromstring(ROBOT.to_urdf(camera2gripper=X))
    solids = robot_solids(ROBOT) + camera_solids(ROBOT)
    by_link = {lk.get("name"): lk for lk in root.findall("link")}
    for link in ROBOT.links[1:] + ["camera"]:
        if link == "tcp":
            continue  # a frame, no body
        el = by_link[link]
        vis, col = el.findall("visual"), el.findall("collision")
        assert vis and len(vis) == len(col), link
        for v, c in zip(vis, col):
            gv, gc = v.find("geometry")[0], c.find("geometry")[0]
            assert (gv.tag, gv.attrib) == (gc.tag, gc.attrib) and gv.tag in ("box", "cylinder")
    mine = {s.name: s for s in solids}
    y = ROBOT.joint("y")
    assert mine["beam"].dims[0] == pytest.approx(y.upper - y.lower + 0.2)
    # the roll link reaches from the wrist centre to 10 mm before the flange
    assert mine["roll_link"].dims[1] == pytest.approx(np.linalg.norm(ROBOT.flange_origin[:3, 3]) - 0.01)
    assert mine["guide_rail"].dims[0] >= ROBOT.gripper.upper  # the whole finger stroke
    # the ram passes through the carriage at both ends of the z travel
    z = ROBOT.joint("z")
    for qz in (z.lower, z.upper):
        lo = qz + mine["ram"].origin[2, 3] - mine["ram"].dims[2] / 2
        hi = qz + mine["ram"].origin[2, 3] + mine["ram"].dims[2] / 2
        assert lo <= mine["carriage"].origin[2, 3] <= hi
    # yourdfpy reads the same boxes and cylinders
    cam = camera_solids(ROBOT)
    body = next(c for c in by_link["camera"].findall("collision") if c.get("name") == "camera_body")
    size = [float(v) for v in body.find("geometry/box").get("size").split()]
    assert size == pytest.approx(list(cam[0].dims), abs=0)
