"""The planner commands of the ``visplan`` CLI, run in-process through ``service.cli.main``."""

from __future__ import annotations

import json
from pathlib import Path

import pytest

from service.cli import main
from tests.planner.helpers import plate_with_island


def test_example_figure9_writes_glb_and_json(tmp_path: Path, capsys: pytest.CaptureFixture[str]) -> None:
    out, js = tmp_path / "f9.glb", tmp_path / "f9.json"
    assert main(["example", "figure9", "--out", str(out), "--json", str(js)]) == 0
    assert out.read_bytes()[:4] == b"glTF"
    summary = json.loads(js.read_text())
    assert len(summary["regions"]["visible"]["components"]) == 2
    assert summary["decomposition"]["method"] == "trees"
    assert "2 component(s)" in capsys.readouterr().out


def test_faces_tree_prints_three_levels(tmp_path: Path, capsys: pytest.CaptureFixture[str]) -> None:
    path = tmp_path / "island.stl"
    plate_with_island().export(path)
    assert main(["faces", str(path), "--tree"]) == 0
    text = capsys.readouterr().out
    assert "level 3 material loop" in text and "level 2 hole loop" in text


def test_plan_polygon_target_with_pruning(tmp_path: Path) -> None:
    path = tmp_path / "island.stl"
    plate_with_island().export(path)
    js = tmp_path / "plan.json"
    rc = main(["plan", str(path), "--target-polygon", "-1.3,1.6,10 1.7,1.6,10 1.7,-1.4,10 -1.3,-1.4,10",
               "--workspace=-12,-12,-1,12,12,14", "--prune-depth", "1", "--json", str(js), "--quiet"])
    assert rc == 0
    summary = json.loads(js.read_text())
    assert summary["prune_depth"] == 1
    assert summary["volume_given_up_bound"] > 0
    assert any(t["depth"] == 3 for t in summary["decomposition"]["trees"])


def test_bad_target_exits_2_with_the_reason(tmp_path: Path, capsys: pytest.CaptureFixture[str]) -> None:
    path = tmp_path / "island.stl"
    plate_with_island().export(path)
    rc = main(["plan", str(path), "--target-polygon", "0,0,0 1,0,0 2,0,0", "--quiet"])
    assert rc == 2
    assert "zero_area" in capsys.readouterr().err


def test_example_with_camera_puts_viewpoints_in_json_and_glb(tmp_path: Path) -> None:
    from planner.camera import Camera

    cam = tmp_path / "cam.json"
    cam.write_text(json.dumps(Camera.javelin().to_dict()))
    out, js = tmp_path / "f9.glb", tmp_path / "f9.json"
    assert main(["example", "figure9", "--camera", str(cam), "--out", str(out), "--json", str(js), "--quiet"]) == 0
    ids = {v["id"] for v in json.loads(js.read_text())["viewpoints"]}
    assert ids == {"c0-comfortable", "c0-critical", "c1-comfortable", "c1-critical"}
    glb = out.read_bytes()
    n = int.from_bytes(glb[12:16], "little")
    doc = json.loads(glb[20 : 20 + n])
    assert ids <= {x.get("name") for x in doc["nodes"]}


def test_robot_urdf_command_writes_the_urdf(tmp_path: Path, capsys: pytest.CaptureFixture[str]) -> None:
    import shutil
    import subprocess

    import numpy as np

    from robot_adapter.calibration import DEFAULT_CAMERA2GRIPPER
    from robot_adapter.description import load_robot

    out = tmp_path / "crr.urdf"
    assert main(["robot", "urdf", "crr", "--out", str(out)]) == 0
    text = out.read_text()
    assert text == load_robot("crr").to_urdf(camera2gripper=DEFAULT_CAMERA2GRIPPER)
    exe = shutil.which("check_urdf")
    assert exe, "check_urdf is missing: apt-get install liburdfdom-tools (.ci/run does)"
    assert subprocess.run([exe, str(out)], capture_output=True).returncode == 0
    # a given mount, and without the camera
    mount = np.eye(4)
    mount[:3, 3] = [0.01, 0.02, 0.03]
    assert main(["robot", "urdf", "crr", "--out", str(out), "--camera2gripper",
                 " ".join(str(v) for v in mount.reshape(-1))]) == 0
    assert out.read_text() == load_robot("crr").to_urdf(camera2gripper=mount)
    capsys.readouterr()
    assert main(["robot", "urdf", "crr", "--no-camera"]) == 0
    assert 'link name="camera"' not in capsys.readouterr().out
    assert main(["robot", "urdf", "nope", "--out", str(out)]) == 2
    assert "unknown_robot" in capsys.readouterr().err


def test_robot_srdf_command(tmp_path: Path) -> None:
    from robot_adapter.calibration import DEFAULT_CAMERA2GRIPPER
    from robot_adapter.description import load_robot
    from robot_adapter.moveit import srdf

    out = tmp_path / "crr.srdf"
    assert main(["robot", "srdf", "crr", "--out", str(out)]) == 0
    assert out.read_text() == srdf(load_robot("crr"), camera2gripper=DEFAULT_CAMERA2GRIPPER)
    assert main(["robot", "srdf", "crr", "--no-camera", "--out", str(out)]) == 0
    assert '<link name="camera"/>' not in out.read_text()
