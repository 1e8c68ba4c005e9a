"""Viewpoints (issue 5 items 2, 3): comfortable and critical views through each hole of the
Figure-9 scene, checked with the renderer and the independent oracle; optical constraints;
poses."""

from __future__ import annotations

import numpy as np
import pytest
from shapely.geometry import Point, Polygon

import planner
from planner import scenes
from planner.camera import Camera, look_at, optical_axis_error
from planner.render import seen_fraction
from planner.viewpoints import ViewConstraints, ViewpointError, plan_viewpoints
from tests.planner.helpers import oracle_sees

#: step beyond a critical viewpoint, mm (the workspace diagonal is about 390 mm)
BEYOND_MM = 1.0


@pytest.fixture(scope="module")
def scene():
    part, target, ws = scenes.figure9()
    plan = planner.plan_visibility(part, target, workspace=ws)
    return part, target, plan


@pytest.fixture(scope="module")
def vps(scene):
    return plan_viewpoints(scene[2], seed=0)


def _hole_of(position: np.ndarray, centroid: np.ndarray) -> str:
    """Which hole the sight line position -> target centroid passes (at the plate's top)."""
    z = scenes.ENCLOSURE[2]
    s = (position[2] - z) / (position[2] - centroid[2])
    xy = position[:2] + s * (centroid[:2] - position[:2])
    (cx, cy), side = scenes.SMALL_HOLE
    h = side / 2
    if Polygon([(cx - h, cy - h), (cx + h, cy - h), (cx + h, cy + h), (cx - h, cy + h)]).contains(Point(*xy)):
        return "small"
    if Polygon(scenes.LARGE_HOLE).contains(Point(*xy)):
        return "large"
    return "none"


def test_a_comfortable_and_a_critical_viewpoint_through_each_hole(scene, vps):
    part, target, plan = scene
    assert len(plan.components) == 2
    ids = [v.id for v in vps]
    assert ids == ["c0-comfortable", "c0-critical", "c1-comfortable", "c1-critical"]
    assert not vps.infeasible
    holes = {}
    for v in vps:
        holes.setdefault(v.component, set()).add(_hole_of(v.position, target.centroid))
    assert sorted(h for s in holes.values() for h in s) == ["large", "small"]
    assert all(len(s) == 1 for s in holes.values())
    for v in vps:
        assert plan.contains(v.position[None])[0]
        assert v.distance >= target.size
        if v.kind == "comfortable":
            assert v.clearance > 1.0  # mm: well inside
        else:
            assert 0 <= v.clearance < 1e-5 * plan.workspace.diagonal
        assert v.bounding_feature is not None and v.bounding_feature["part"] == "part"
        d = v.to_dict()
        assert set(d) >= {"id", "kind", "component", "position", "clearance", "bounding_feature",
                          "camera2object", "constraints"}
        assert np.asarray(d["camera2object"]).shape == (4, 4)


def test_comfortable_views_see_the_whole_target(scene, vps):
    part, target, plan = scene
    cam = Camera.javelin()
    comf = [v for v in vps if v.kind == "comfortable"]
    for v in comf:
        assert seen_fraction(cam, v.camera2object, part.mesh, target.polygon, target.holes) == 1.0
    assert oracle_sees(part, target, np.array([v.position for v in comf])).all()


def test_a_step_beyond_each_critical_view_hides_part_of_the_target(scene, vps):
    part, target, plan = scene
    cam = Camera.javelin()
    crit = [v for v in vps if v.kind == "critical"]
    assert len(crit) == 2
    beyond = []
    for v in crit:
        assert v.exit_direction is not None
        p = v.position + BEYOND_MM * v.exit_direction
        beyond.append(p)
        assert not plan.contains(p[None])[0]
        f = seen_fraction(cam, look_at(p, target.centroid), part.mesh, target.polygon, target.holes)
        assert f < 1.0, (v.id, f)
    assert not oracle_sees(part, target, np.array(beyond)).any()
    # and the critical points themselves are (just) inside: the oracle sees the target
    assert oracle_sees(part, target, np.array([v.position for v in crit])).all()


def test_poses_look_through_the_target_centre(scene):
    part, target, plan = scene
    for roll in (0.0, 0.7):
        for v in plan_viewpoints(plan, roll=roll):
            T = v.camera2object
            R = T[:3, :3]
            assert np.allclose(R.T @ R, np.eye(3), atol=1e-12)
            assert np.linalg.det(R) == pytest.approx(1.0, abs=1e-12)
            assert np.array_equal(T[:3, 3], v.position)
            assert optical_axis_error(T, target.centroid) < 1e-9
            assert np.allclose(T, look_at(v.position, target.centroid, roll), atol=0)


def test_deterministic_for_a_seed(scene):
    plan = scene[2]
    a = plan_viewpoints(plan, seed=3)
    b = plan_viewpoints(plan, seed=3)
    assert [v.to_dict() for v in a] == [v.to_dict() for v in b]


# ------------------------------------------------------------------ optical constraints
def _depths(v, target) -> np.ndarray:
    T = v.camera2object
    return (target.polygon - T[:3, 3]) @ T[:3, 2]


def test_depth_of_field_constraint(scene):
    part, target, plan = scene
    cam = Camera.javelin(focus_distance_mm=150.0)
    near, far = cam.depth_of_field()
    free = plan_viewpoints(plan, camera=cam)
    # the test means something: without the constraint a view is out of focus
    assert any(not ((_depths(v, target) >= near) & (_depths(v, target) <= far)).all() for v in free)
    got = plan_viewpoints(plan, camera=cam, constraints=ViewConstraints(depth_of_field=True))
    assert got, "the large hole has in-focus viewpoints"
    for v in got:
        d = _depths(v, target)
        assert (d >= near).all() and (d <= far).all(), (v.id, d, near, far)
        assert v.constraints["depth_of_field"]["satisfied"]
        assert plan.contains(v.position[None])[0]
    # no comfortable view that is out of focus is returned: those components are reported
    comps = {v.component for v in got}
    for inf in got.infeasible:
        assert inf.component not in comps or inf.kind == "critical"
        assert any("depth_of_field" in c for c in inf.conflicts)


def test_field_of_view_constraint(scene):
    part, target, plan = scene
    cam = Camera.javelin(focal_length_mm=50.0, focus_distance_mm=400.0)
    margin = 10.0

    def fits(v) -> bool:
        uv = cam.project_from(v.camera2object, target.polygon)
        return bool(cam.in_image(uv, margin_px=margin).all())

    free = plan_viewpoints(plan, camera=cam)
    assert not all(fits(v) for v in free)
    got = plan_viewpoints(plan, camera=cam, constraints=ViewConstraints(fov_margin_px=margin), roll=0.3)
    assert got
    for v in got:
        assert fits(v), v.id
        assert v.constraints["fov"]["slack"] >= 0


def test_max_angle_constraint(scene):
    part, target, plan = scene
    lim = 10.0

    def angle(v) -> float:
        d = v.position - target.centroid
        return float(np.degrees(np.arccos(d @ target.normal / np.linalg.norm(d))))

    free = plan_viewpoints(plan)
    assert max(angle(v) for v in free) > lim
    got = plan_viewpoints(plan, constraints=ViewConstraints(max_angle_deg=lim))
    assert got
    for v in got:
        assert angle(v) <= lim + 1e-9, v.id


def test_resolution_constraint(scene):
    part, target, plan = scene
    cam = Camera.javelin()
    need = 8.0  # px per mm; ~5.8 px/mm at the far views

    def px_per_mm(v) -> float:
        # finite differences of the projection along the target plane, at its vertices
        worst = np.inf
        u, w = target.frame.u, target.frame.v
        for p in target.polygon:
            h = 1e-4
            J = np.column_stack([(cam.project_from(v.camera2object, (p + h * a)[None])
                                  - cam.project_from(v.camera2object, (p - h * a)[None]))[0] / (2 * h)
                                 for a in (u, w)])
            worst = min(worst, np.linalg.svd(J, compute_uv=False)[-1])
        return worst

    free = plan_viewpoints(plan, camera=cam)
    assert min(px_per_mm(v) for v in free) < need
    got = plan_viewpoints(plan, camera=cam, constraints=ViewConstraints(min_px_per_unit=need))
    assert got
    for v in got:
        assert px_per_mm(v) >= need * (1 - 1e-6), v.id


def test_conflicting_constraints_are_reported(scene):
    part, target, plan = scene
    cam = Camera.javelin()  # in focus 222..287 mm only; 8 px/mm needs < ~150 mm
    cons = ViewConstraints(depth_of_field=True, min_px_per_unit=8.0)
    got = plan_viewpoints(plan, camera=cam, constraints=cons)
    assert len(got) == 0
    assert {i.component for i in got.infeasible} == {0, 1}
    big = [i for i in got.infeasible if i.component == 0][0]
    assert ["resolution", "depth_of_field"] in big.conflicts
    assert big.satisfiable_alone == {"resolution": True, "depth_of_field": True}
    with pytest.raises(ViewpointError) as ei:
        plan_viewpoints(plan, camera=cam, constraints=cons, raise_if_none=True)
    assert ei.value.kind == "no_viewpoint" and ei.value.infeasible
    assert "depth_of_field" in str(ei.value) and "resolution" in str(ei.value)


def test_constraints_of_no_positions_are_empty(scene):
    """A component with no sample in the stand-off range hands evaluate_constraints no
    positions: every active constraint answers with no rows (it raised IndexError once,
    failing the plan instead of reporting the component infeasible)."""
    from planner.viewpoints import evaluate_constraints

    cons = ViewConstraints(fov_margin_px=5.0, min_px_per_unit=1.0, depth_of_field=True,
                           max_angle_deg=70.0, unit_mm=1.0)
    none = evaluate_constraints(scene[2], Camera.javelin(), cons, np.zeros((0, 3)), 0.0)
    one = evaluate_constraints(scene[2], Camera.javelin(), cons, np.array([[0.0, 0.0, 300.0]]), 0.0)
    assert set(none) == set(one) == {"fov", "resolution", "depth_of_field", "max_angle"}
    for k, e in none.items():
        assert len(e["satisfied"]) == len(e["slack"]) == len(e["value"]) == 0, k
        assert np.shape(e["value"])[1:] == np.shape(one[k]["value"])[1:], k


def test_bad_constraints_are_typed_errors():
    with pytest.raises(ViewpointError):
        ViewConstraints(max_angle_deg=120)
    with pytest.raises(ViewpointError):
        ViewConstraints.from_dict({"fov": 3})


# ------------------------------------------------------------------ CLI
def test_cli_plan_with_camera_and_view(tmp_path, capsys):
    import json

    import cv2

    from service.cli import main

    part, target, _ = scenes.figure9()
    stl = tmp_path / "figure9.stl"
    part.mesh.export(stl)
    cam = tmp_path / "cam.json"
    cam.write_text(json.dumps(Camera.javelin().to_dict()))
    cons = tmp_path / "cons.json"
    cons.write_text(json.dumps({"max_angle_deg": 30.0}))
    out = tmp_path / "plan.json"
    ws = ",".join(str(x) for x in (*scenes.FIGURE9_WORKSPACE[0], *scenes.FIGURE9_WORKSPACE[1]))
    rc = main(["plan", str(stl), "--units", "mm", "--target-face", str(target.face_id), f"--workspace={ws}",
               "--camera", str(cam), "--constraints", str(cons), "--json", str(out), "--quiet"])
    assert rc == 0
    summary = json.loads(out.read_text())
    vps = summary["viewpoints"]
    assert vps and {v["kind"] for v in vps} <= {"comfortable", "critical"}
    for v in vps:
        assert set(v) >= {"id", "kind", "component", "position", "clearance", "camera2object"}
        T = np.asarray(v["camera2object"])
        assert T.shape == (4, 4)
        assert optical_axis_error(T, np.asarray(summary["target"]["centroid"])) < 1e-9
        assert v["constraints"]["max_angle"]["satisfied"]
    png = tmp_path / "view.png"
    assert main(["view", str(out), vps[0]["id"], "--out", str(png)]) == 0
    img = cv2.imread(str(png))
    assert img.shape == (384, 480, 3)
    assert "seen fraction of the target 1.000000" in capsys.readouterr().out
    assert main(["view", str(out), "no-such-view", "--out", str(png)]) == 2
    # without --camera the output has no viewpoints (unchanged behaviour)
    rc = main(["example", "figure9", "--json", str(out), "--quiet"])
    assert rc == 0 and "viewpoints" not in json.loads(out.read_text())


@pytest.mark.parametrize("seed", [1, 2, 3])
def test_other_seeds_agree_with_the_oracle(scene, seed):
    part, target, plan = scene
    vps = plan_viewpoints(plan, seed=seed)
    assert [v.id for v in vps] == ["c0-comfortable", "c0-critical", "c1-comfortable", "c1-critical"]
    assert oracle_sees(part, target, np.array([v.position for v in vps])).all()
    beyond = np.array([v.position + BEYOND_MM * v.exit_direction for v in vps if v.kind == "critical"])
    assert not oracle_sees(part, target, beyond).any()
