"""The simulated cell end to end on the Figure-9 scene: calibrate, localize the part from its
top-face marks, place the camera at planned views and measure what it sees."""

from __future__ import annotations

import json

import numpy as np
import pytest

from planner.camera import look_at, optical_axis_error
from planner.render import seen_fraction
from planner.scenes import figure9
from robot_adapter.simulation import SimulatedCell, top_face_features


@pytest.fixture(scope="module")
def cell():
    part, target, _ = figure9()
    c = SimulatedCell(part.mesh, target.polygon, target.holes, rng=0)
    c.calibrate(n_poses=10)
    c.localize()
    c.target = target
    return c


def test_feature_marks_lie_on_the_top_plate_material(cell):
    f = top_face_features(cell.mesh)
    assert f.shape == (6, 3) and np.all(f[:, 2] == 60.0)
    # none over the holes: a ray straight down at each mark hits the top plate first
    from planner.render import Scene

    t, _ = Scene([cell.mesh]).cast_meshes(f + [0, 0, 10.0], np.tile([0, 0, -1.0], (len(f), 1)))
    assert np.allclose(t, 10.0)


def test_calibration_and_localization_errors(cell):
    e = cell.errors()
    assert e["calibration"]["rotation_error_deg"] < 0.2 and e["calibration"]["translation_error"] < 1e-3
    assert e["localization"]["rotation_error_deg"] < 0.2 and e["localization"]["translation_error"] < 1e-3
    assert json.dumps(e)


def test_planned_views_are_reached_and_seen(cell):
    tc = cell.target.centroid
    planned = look_at(np.array([55.0, 35.0, 220.0]), tc)  # through the large hole
    out = cell.run_view("B", planned, kind="comfortable")
    assert out.seen_fraction == 1.0
    assert out.position_error < 1.0  # mm, from the calibration and localization errors
    assert out.axis_error_deg < 0.3
    assert optical_axis_error(out.reached_camera2object, tc) < 5e-3
    assert out.image.shape == (384, 480, 3)
    d = out.to_dict()
    assert json.dumps(d) and len(d["final_joint_positions"]) == 7
    # a view partly hidden by the top plate: the measured fraction is that of the pose reached
    out2 = cell.run_view("X", look_at(np.array([25.0, 72.0, 200.0]), tc), kind="other")
    assert 0.3 < out2.seen_fraction < 0.99
    assert out2.seen_fraction == pytest.approx(
        seen_fraction(cell.camera, out2.reached_camera2object, cell.mesh, cell.target.polygon), abs=1e-12)
    # the robot kept its state between programs
    assert np.array_equal(cell.sim.joint_state(), out2.final_joints)
