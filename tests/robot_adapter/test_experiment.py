"""The seed's experiment end to end in simulation (issue 6 item 6), run once through the CLI
(``visplan experiment --out DIR``): views A, B (comfortable) see the whole target in the image
rendered from the pose reached; C, D (critical) see at least 98 % with an occluding edge
touching the target's image; the report states the calibration and localization errors."""

from __future__ import annotations

import json
import math

import numpy as np
import pytest

from planner.camera import Camera
from planner.scenes import figure9
from robot_adapter.experiment import MIN_CRITICAL_SEEN, PLACEMENT_BUDGET, TOUCH_MIN, front_occluders, hole_of


@pytest.fixture(scope="module")
def run(tmp_path_factory):
    from service.cli import main

    out = tmp_path_factory.mktemp("experiment")
    rc = main(["experiment", "--out", str(out)])
    report = json.loads((out / "report.json").read_text())
    return rc, out, report


def test_cli_runs_and_writes_the_files(run):
    rc, out, report = run
    assert rc == 0
    assert sorted(p.name for p in out.iterdir()) == ["A.png", "B.png", "C.png", "D.png", "report.json"]
    assert not list(out.glob(".*"))  # no temporary files left behind


def test_images_decode_at_the_camera_resolution(run):
    import cv2

    _, out, report = run
    cam = Camera.javelin()
    for name in "ABCD":
        img = cv2.imdecode(np.frombuffer((out / f"{name}.png").read_bytes(), np.uint8), cv2.IMREAD_COLOR)
        assert img is not None and img.shape == (cam.height, cam.width, 3)
        assert img.std() > 5  # a scene, not a blank frame


def test_views_are_the_seeds_a_b_c_d(run):
    views = run[2]["views"]
    assert [v["name"] for v in views] == ["A", "B", "C", "D"]
    assert [v["kind"] for v in views] == ["comfortable", "comfortable", "critical", "critical"]
    assert [v["hole"] for v in views] == ["small", "large", "small", "large"]
    tc = figure9()[1].centroid
    for v, hole in zip(views, ["small", "large", "small", "large"]):
        assert hole_of(np.array(v["planned_position"]), tc) == hole
        assert len(v["planned_position"]) == 3 and len(v["reached_position"]) == 3
        assert len(v["program_final_positions"]) == 7 and len(v["final_joint_positions"]) == 7
        # placed from the estimated transforms: off by the calibration/localization error only
        assert 0 < v["position_error"] < 1.0 and v["axis_error_deg"] < 0.3


def test_comfortable_views_see_the_whole_target(run):
    for v in run[2]["views"][:2]:
        assert v["seen_fraction"] == 1.0, v["name"]
        assert v["seen_samples"] == v["target_samples"] > 100_000


def test_critical_views_see_98_percent_with_an_edge_touching(run):
    for v in run[2]["views"][2:]:
        assert v["seen_fraction"] >= MIN_CRITICAL_SEEN, (v["name"], v["seen_fraction"])
        c = v["critical"]
        # on the boundary: the planned point sees everything, a move of the placement budget
        # outwards brings the occluder's edge over the target's image, still >= 98 %
        assert c["seen_at"] == 1.0 and c["step_beyond"] == PLACEMENT_BUDGET
        assert c["accepted"] and MIN_CRITICAL_SEEN <= c["seen_beyond"] <= 1.0 - TOUCH_MIN
        assert v["edge_touch"]["touches"]
        assert v["edge_touch"]["seen_fraction_beyond_reached"] < 1.0


def test_report_states_the_calibration_and_localization_errors(run):
    rep = run[2]
    cal, loc = rep["calibration"], rep["localization"]
    for e in (cal, loc):
        assert math.isfinite(e["rotation_error_deg"]) and math.isfinite(e["translation_error"])
        assert 0 < e["rotation_error_deg"] < 0.2 and 0 < e["translation_error"] < 1e-3  # m
    assert loc["attempts"][-1]["rms_px"] == pytest.approx(loc["rms_px"]) and loc["rms_px"] <= loc["max_rms_px"]
    assert rep["timings"]["total"] > 0


def test_front_occluders_drop_only_faces_behind_the_target():
    part, target, _ = figure9()
    occ = front_occluders(part.mesh, target.normal, target.polygon[0])
    h = (np.asarray(part.mesh.triangles) - target.polygon[0]) @ target.normal
    dropped = ~np.any(h > 1e-9 * np.max(part.mesh.extents), axis=1)
    assert len(occ.faces) == int((~dropped).sum()) > 0
    assert np.all(h[dropped] <= 1e-6)  # every dropped triangle is on or behind the plane
