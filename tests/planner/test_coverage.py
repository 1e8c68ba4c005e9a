"""Inspection coverage (issue 17 items 1 and 3): the fewest views seeing a set of targets.

Every chosen view is checked independently: the oracle (``tests/oracle.py``, no planner
code) confirms it sees each target it claims whole, and the target's vertices are projected
here with the camera matrix to confirm they lie in the image. Minimality is checked by brute
force over the candidates, and against lower bounds proved here from the geometry (targets
on opposite faces of a box cannot be seen from one point).
"""

from __future__ import annotations

import itertools
import json
import struct
from pathlib import Path

import numpy as np
import pytest
import trimesh

import planner
from planner import scenes
from planner.camera import Camera
from planner.coverage import coverage_to_glb, plan_coverage, set_aim, set_constraints, set_cover
from planner.errors import PlanError
from planner.viewpoints import ViewConstraints, evaluate_constraints
from service.cli import main
from tests import MESH_DIR, assert_valid_gltf_file, oracle
from tests.planner.helpers import oracle_sees

#: a 10 x 10 mm patch on the cube's top (one quadrant) and on the enclosure's outer walls
QUADRANT = [[40, 30, 24.999], [50, 30, 24.999], [50, 40, 24.999], [40, 40, 24.999]]
WALL_PLUS_X = [[100, 40, 20], [100, 60, 20], [100, 60, 40], [100, 40, 40]]
WALL_MINUS_X = [[0, 60, 20], [0, 40, 20], [0, 40, 40], [0, 60, 40]]
WALL_MINUS_Y = [[40, 0, 20], [60, 0, 20], [60, 0, 40], [40, 0, 40]]


def _face(part: planner.Part, normal: tuple[float, float, float], centroid: tuple[float, float, float]) -> int:
    n, c = np.array(normal, float), np.array(centroid, float)
    return min(part.faces, key=lambda f: np.linalg.norm(f.centroid - c) + 1e3 * (f.normal @ n < 0.999)).id


def _figure9_targets(part: planner.Part) -> list:
    return [
        scenes.figure9_target_face(part),          # 0: the cube's top
        np.array(QUADRANT, float),                 # 1: one quadrant of it
        np.array(WALL_PLUS_X, float),              # 2: outer wall, +x
        np.array(WALL_MINUS_X, float),             # 3: outer wall, -x (opposite 2)
        np.array(WALL_MINUS_Y, float),             # 4: outer wall, -y
        _face(part, (0, 0, 1), (50, 50.5, 5)),     # 5: the floor inside: occluded everywhere
        _face(part, (0, 0, -1), (50, 50, 0)),      # 6: the bottom: nothing in front in the workspace
    ]


@pytest.fixture(scope="module")
def figure9_cover():
    part, _, ws = scenes.figure9()
    return plan_coverage(part, _figure9_targets(part), ws)


def _oracle_sees(cov, view, j: int) -> bool:
    return bool(oracle_sees([cov.part, *cov.plans[j].occluders], cov.targets[j], view.position[None])[0])


def _in_image(camera: Camera, camera2object: np.ndarray, points: np.ndarray) -> bool:
    """The points project inside the image: pinhole from the camera matrix, written here."""
    R, p = camera2object[:3, :3], camera2object[:3, 3]
    pc = (points - p) @ R  # camera coordinates: R^T (x - p)
    if np.any(pc[:, 2] <= 0):
        return False
    K = camera.camera_matrix
    u = K[0, 0] * pc[:, 0] / pc[:, 2] + K[0, 2]
    v = K[1, 1] * pc[:, 1] / pc[:, 2] + K[1, 2]
    return bool(np.all((u >= -0.5) & (u <= camera.width - 0.5) & (v >= -0.5) & (v <= camera.height - 0.5)))


def _check_views(cov) -> None:
    """Each view truly sees each target it claims (oracle), all of them in its image, aimed
    at the set, inside the workspace."""
    assert cov.views
    for v in cov.views:
        assert np.all(v.position >= cov.workspace.lo) and np.all(v.position <= cov.workspace.hi)
        axis = v.camera2object[:3, 2]
        to_aim = (v.aim - v.position) / np.linalg.norm(v.aim - v.position)
        assert axis @ to_aim == pytest.approx(1.0, abs=1e-12)
        np.testing.assert_allclose(v.camera2object[:3, 3], v.position)
        for j in v.targets:
            t = cov.targets[j]
            assert _oracle_sees(cov, v, j), f"view {v.index} does not see target {j}"
            assert _in_image(cov.camera, v.camera2object, np.vstack([t.polygon, *t.holes]))
            assert np.linalg.norm(v.position - t.centroid) >= t.size
            assert all(c["satisfied"] for c in v.constraints[str(j)].values())
            cons = cov.constraints
            if cons.max_angle_deg is not None:
                d = (v.position - t.centroid) / np.linalg.norm(v.position - t.centroid)
                assert np.degrees(np.arccos(np.clip(d @ t.normal, -1, 1))) <= cons.max_angle_deg
            if cons.depth_of_field:
                near, far = cov.camera.depth_of_field()
                depth = (np.vstack([t.polygon, *t.holes]) - v.position) @ axis  # mm: the scenes are in mm
                assert np.all(depth >= near) and np.all(depth <= far)


def _brute_force_minimum(sets: list[list[int]], items: set[int]) -> int:
    for k in range(1, len(sets) + 1):
        for combo in itertools.combinations(range(len(sets)), k):
            if set().union(*(sets[c] for c in combo)) >= items:
                return k
    raise AssertionError("no cover")


def test_figure9_views_see_their_targets(figure9_cover) -> None:
    cov = figure9_cover
    _check_views(cov)
    assert cov.status == "optimal" and cov.solver["code"] == 0
    seen = {j for v in cov.views for j in v.targets}
    assert seen == {0, 1, 2, 3, 4}


def test_figure9_cover_is_minimal(figure9_cover) -> None:
    cov = figure9_cover
    items = {j for c in cov.candidates for j in c.targets}
    assert len(cov.views) == _brute_force_minimum([c.targets for c in cov.candidates], items)
    # and no cover exists with fewer: the walls at x = 0 and x = 100 face away from each
    # other, so no point is in front of both (a lower bound of 2 from the geometry alone)
    assert len(cov.views) == 2
    assert not any({2, 3} <= set(v.targets) for v in cov.candidates)


def test_figure9_unseen_targets_have_their_reason(figure9_cover) -> None:
    cov = figure9_cover
    why = {u.target: u for u in cov.unseen}
    assert set(why) == {5, 6}
    assert why[5].reason == "occluded" and why[6].reason == "not_in_front"
    # the oracle agrees that the floor is seen from nowhere in the workspace
    rng = np.random.default_rng(3)
    ws = cov.workspace
    pts = ws.lo + rng.random((300, 3)) * (ws.hi - ws.lo)
    t = cov.targets[5]
    samples = oracle.target_samples(t.polygon, t.holes, density=12)
    assert not oracle.sees_whole_target(pts, samples, np.asarray(cov.part.mesh.triangles), t.normal,
                                        t.polygon[0], target_loops=[t.polygon, *t.holes]).any()
    assert cov.summary()["unseen"][0]["message"]


def test_a_constraint_conflict_is_named() -> None:
    """With the view angle limited to 10 degrees, the outer wall patch cannot be seen: from
    the workspace (z >= 60) its centre (z = 30) is seen at least atan(30 / 100) = 16.7
    degrees off its normal; the cube top still is."""
    part, _, ws = scenes.figure9()
    cov = plan_coverage(part, [scenes.figure9_target_face(part), np.array(WALL_PLUS_X, float)], ws,
                        constraints={"max_angle_deg": 10.0})
    assert [u.target for u in cov.unseen] == [1]
    u = cov.unseen[0]
    assert u.reason == "constraints" and ["region", "max_angle"] in u.conflicts
    assert u.satisfiable_alone == {"fov": True, "max_angle": False}
    assert [v.targets for v in cov.views] == [[0]]
    _check_views(cov)
    # the bound the message relies on, checked on a grid of the workspace in front of the wall
    g = np.stack(np.meshgrid(*[np.linspace(a, b, 25) for a, b in zip(ws.lo, ws.hi)], indexing="ij"), -1).reshape(-1, 3)
    g = g[g[:, 0] > 100]
    c = cov.targets[1].centroid
    ang = np.degrees(np.arccos((g - c)[:, 0] / np.linalg.norm(g - c, axis=1)))
    assert ang.min() > 16.0


def test_box_faces_need_two_views() -> None:
    """A target on each face of a box: opposite faces are never seen together (their fronts
    are disjoint half-spaces), so at least two views; three faces meeting at a corner are
    seen together, so two suffice."""
    box = trimesh.creation.box(extents=(40.0, 40.0, 40.0))
    part = planner.load_part(box, units="mm", name="box")
    ids = [_face(part, n, 20 * np.array(n, float)) for n in
           [(1, 0, 0), (-1, 0, 0), (0, 1, 0), (0, -1, 0), (0, 0, 1), (0, 0, -1)]]
    ws = planner.Workspace([-300, -300, -300], [300, 300, 300])
    cov = plan_coverage(part, ids, ws)
    _check_views(cov)
    assert cov.status == "optimal" and not cov.unseen
    assert len(cov.views) == 2
    for v in cov.views:
        assert len(v.targets) == 3
        normals = np.array([cov.targets[j].normal for j in v.targets])
        assert np.all(normals @ normals.T > -0.5)  # no two opposite
    assert len(cov.views) == _brute_force_minimum([c.targets for c in cov.candidates], set(range(6)))


def test_real_part_five_faces() -> None:
    """angle_block.STL, its five largest faces (two of them opposite, +x and -x)."""
    part = planner.load_part(MESH_DIR / "angle_block.STL")
    ids = [f.id for f in sorted(part.faces, key=lambda f: (-f.area, f.id))[:5]]
    cov = plan_coverage(part, ids, planner.Workspace.around(part, factor=12))
    _check_views(cov)
    assert cov.status == "optimal" and not cov.unseen
    assert {j for v in cov.views for j in v.targets} == set(range(5))
    assert len(cov.views) == _brute_force_minimum([c.targets for c in cov.candidates], set(range(5)))
    nx = [j for j, t in enumerate(cov.targets) if abs(t.normal[0]) > 0.999]
    assert len(nx) == 2 and cov.targets[nx[0]].normal @ cov.targets[nx[1]].normal < -0.999
    assert len(cov.views) == 2  # the lower bound from the opposite faces, reached


def test_set_constraints_of_one_target_are_the_viewpoint_constraints() -> None:
    part, target, ws = scenes.figure9()
    plan = planner.plan_visibility(part, target, ws)
    cons = ViewConstraints(fov_margin_px=5.0, min_px_per_unit=2.0, depth_of_field=True, max_angle_deg=40.0)
    cam = Camera.javelin()
    P = np.random.default_rng(0).uniform([0, 0, 100], [100, 100, 260], (40, 3))
    ref = evaluate_constraints(plan, cam, cons, P, 0.3)
    got = set_constraints([target], cam, cons, P, set_aim([target]), 0.3, unit_mm=1.0)
    assert set(got) == set(ref)
    for name in ref:
        np.testing.assert_allclose(got[name]["slack"][:, 0], ref[name]["slack"], rtol=1e-12, atol=1e-9)
        assert np.array_equal(got[name]["satisfied"][:, 0], ref[name]["satisfied"])


def test_set_cover_is_exact_on_a_known_instance() -> None:
    """Greedy picks the big set first and needs 3; the optimum is the two halves."""
    sets = [[0, 2, 4], [1, 3, 5], [0, 1, 2, 3]]  # greedy: {0,1,2,3} then {4}, {5}
    chosen, info = set_cover(sets, 6)
    assert sorted(chosen) == [0, 1] and info["status"] == "optimal"


def test_target_count_is_checked() -> None:
    part, _, ws = scenes.figure9()
    with pytest.raises(PlanError) as e:
        plan_coverage(part, [scenes.figure9_target_face(part)], ws)
    assert e.value.kind == "bad_targets"


def test_cli_cover_writes_json_glb_and_program(tmp_path: Path, capsys: pytest.CaptureFixture[str]) -> None:
    part, _, _ = scenes.figure9()
    stl = tmp_path / "figure9.stl"
    part.mesh.export(stl)
    top = scenes.figure9_target_face(part)
    quad = " ".join(",".join(str(c) for c in p) for p in QUADRANT)
    wall = " ".join(",".join(str(c) for c in p) for p in WALL_PLUS_X)
    floor = _face(part, (0, 0, 1), (50, 50.5, 5))
    js, glb, prog = tmp_path / "cover.json", tmp_path / "cover.glb", tmp_path / "program.json"
    rc = main(["cover", str(stl), "--units", "mm", "--target-polygon", wall, "--target-face", str(top),
               "--target-face", str(floor), "--target-polygon", quad, "--workspace=-100,-100,60,200,200,260",
               "--json", str(js), "--out", str(glb), "--program", str(prog), "--quiet"])
    assert rc == 0
    out = json.loads(js.read_text())
    # targets in the order given: wall, top, floor, quadrant
    assert [t.get("face_id") for t in out["targets"]] == [None, top, floor, None]
    np.testing.assert_allclose(out["targets"][0]["polygon"], WALL_PLUS_X)
    assert out["status"] == "optimal"
    assert [u["target"] for u in out["unseen"]] == [2] and out["unseen"][0]["reason"] == "occluded"
    seen = set()
    for v in out["views"]:
        assert len(v["position"]) == 3 and np.asarray(v["camera2object"]).shape == (4, 4)
        assert all(isinstance(j, int) and 0 <= j < 4 for j in v["targets"])
        seen |= set(v["targets"])
    assert seen == {0, 1, 3}
    tour = out["tour"]
    assert sorted(tour["order"]) == list(range(len(out["views"]))) and not tour["unreachable"]
    assert tour["travel_time_s"] <= tour["given_order_travel_time_s"] + 1e-12
    program = json.loads(prog.read_text())
    labels = [w["label"] for w in program["waypoints"]]
    assert [lb for lb in labels if lb.startswith("view:")] == [f"view:view_{k}" for k in tour["order"]]
    assert program["duration"] == pytest.approx(tour["program_duration_s"])
    # the GLB: one node per view, named by the targets it sees; valid glTF
    data = glb.read_bytes()
    n = struct.unpack("<I", data[12:16])[0]
    doc = json.loads(data[20 : 20 + n])
    names = {x["name"] for x in doc["nodes"]}
    for k, v in enumerate(out["views"]):
        assert f"view_{k}:" + "+".join(f"t{j}" for j in v["targets"]) in names
    assert {"part", "target_0", "target_3", "region_0"} <= names
    items = doc["scenes"][0]["extras"]["views"]["items"]
    assert [it["targets"] for it in items] == [v["targets"] for v in out["views"]]
    assert_valid_gltf_file(glb)
    assert "set cover optimal" in capsys.readouterr().out


def test_cli_cover_needs_targets(tmp_path: Path, capsys: pytest.CaptureFixture[str]) -> None:
    part, _, _ = scenes.figure9()
    stl = tmp_path / "figure9.stl"
    part.mesh.export(stl)
    assert main(["cover", str(stl), "--quiet"]) == 2
    assert "bad_targets" in capsys.readouterr().err


def test_glb_without_regions_is_smaller(figure9_cover) -> None:
    assert len(coverage_to_glb(figure9_cover, regions=False)) < len(coverage_to_glb(figure9_cover))


def test_vectorised_poses_are_look_at() -> None:
    from planner.camera import look_at
    from planner.coverage import _look_at_rotations

    rng = np.random.default_rng(1)
    P = rng.uniform(-50, 50, (30, 3))
    P[:3, :2] = 1e-3 * rng.random((3, 2))  # nearly straight above the aim: the other up hint
    aim = np.array([0.0, 0.0, -80.0])
    for roll in (0.0, 0.7):
        R = _look_at_rotations(P, aim, roll)
        for p, r in zip(P, R):
            np.testing.assert_allclose(r, look_at(p, aim, roll)[:3, :3], atol=1e-14)


def test_arrangement_of_boxes() -> None:
    """Cells of three boxes, two overlapping by half: labels and volumes by hand."""
    import manifold3d

    from planner.coverage import arrangement, maximal_labels

    def box(lo, hi):
        return manifold3d.Manifold.cube(list(np.subtract(hi, lo))).translate(list(lo))

    regions = [box((0, 0, 0), (2, 2, 2)), box((1, 0, 0), (3, 2, 2)), box((5, 5, 5), (6, 6, 6)),
               manifold3d.Manifold()]
    cells = arrangement(regions, 1e-9, 1e-6)
    got = {tuple(sorted(lb)): c.volume() for lb, c in cells}
    assert got.keys() == {(0,), (0, 1), (1,), (2,)}
    for lb, vol in {(0,): 4.0, (0, 1): 4.0, (1,): 4.0, (2,): 1.0}.items():
        assert got[lb] == pytest.approx(vol, rel=1e-12)
    assert maximal_labels([lb for lb, _ in cells]) == [frozenset({0, 1}), frozenset({2})]


def test_nothing_seeable_gives_no_views() -> None:
    part, _, ws = scenes.figure9()
    targets = [_face(part, (0, 0, 1), (50, 50.5, 5)), _face(part, (0, 0, -1), (50, 50, 0))]
    cov = plan_coverage(part, targets, ws)
    assert cov.views == [] and cov.status == "none"
    assert [(u.target, u.reason) for u in cov.unseen] == [(0, "occluded"), (1, "not_in_front")]


def test_depth_of_field_and_angle_hold_for_every_target_of_a_view() -> None:
    part, _, ws = scenes.figure9()
    cons = {"depth_of_field": True, "max_angle_deg": 60.0}
    cov = plan_coverage(part, _figure9_targets(part)[:5], ws, constraints=cons)
    assert cov.constraints.depth_of_field and cov.constraints.fov_margin_px == 0.0
    _check_views(cov)
    items = {j for c in cov.candidates for j in c.targets}
    assert len(cov.views) == _brute_force_minimum([c.targets for c in cov.candidates], items)
    # the wall patches need a depth of 222 mm or more, but the workspace ends 100 mm beyond
    # the walls, so the camera must rise at least sqrt(222^2 - 100^2) = 198 mm above their
    # centre: 63 degrees off the normal, over the 60 allowed; each constraint alone is met
    assert [u.target for u in cov.unseen] == [2, 3, 4]
    for u in cov.unseen:
        assert u.reason == "constraints" and ["depth_of_field", "max_angle"] in u.conflicts
        assert u.satisfiable_alone == {"fov": True, "depth_of_field": True, "max_angle": True}


def test_regions_manifold3d_refuses_enter_as_hulls(monkeypatch: pytest.MonkeyPatch) -> None:
    """If no component converts, the hulls stand in: the views are still exact (oracle)."""
    import manifold3d

    import planner.coverage as coverage

    monkeypatch.setattr(coverage, "_mesh_manifold", lambda mesh: manifold3d.Manifold())
    part, _, ws = scenes.figure9()
    cov = plan_coverage(part, _figure9_targets(part)[:3], ws)
    _check_views(cov)
    assert {j for v in cov.views for j in v.targets} == {0, 1, 2}


def _tapered_pockets_block(centres: list[tuple[float, float]]) -> trimesh.Trimesh:
    """A 1000 x 200 x 100 mm block with a tapered pocket at each centre: a 40 x 40 mm floor
    60 mm deep (z = 40), opening to 80 x 80 mm at the top. A floor is seen through its
    opening from a region that widens upward: half-width 20 + H / 3 mm at H mm above the
    floor (the line from a floor edge past the opposite rim)."""
    import manifold3d

    block = manifold3d.Manifold.cube((1000.0, 200.0, 100.0))
    cuts = []
    for cx, cy in centres:
        floor = [(cx + sx * 20.0, cy + sy * 20.0, 40.0) for sx in (-1, 1) for sy in (-1, 1)]
        top = [(cx + sx * 40.0, cy + sy * 40.0, 100.5) for sx in (-1, 1) for sy in (-1, 1)]
        cuts.append(manifold3d.Manifold.hull_points(np.array(floor + top)))
    m = (block - manifold3d.Manifold.batch_boolean(cuts, manifold3d.OpType.Add)).to_mesh64()
    return trimesh.Trimesh(np.asarray(m.vert_properties)[:, :3], np.asarray(m.tri_verts, dtype=np.int64))


def test_four_pockets_meeting_pairwise_need_two_views() -> None:
    """Four pocket floors whose viewing regions meet pairwise only: two pockets 100 mm apart
    at each end of the block, the pairs 600 mm apart, and the workspace at most 650 mm above
    the floors, where a region is 2 x (20 + 650 / 3) = 473 mm wide, so the pairs' regions
    never meet and no point sees three floors. The default camera (21 x 17 degrees, in
    focus from 418 to 621 mm) sees a pair from about 500 mm. The optimum is two views, one
    per pair."""
    centres = [(100.0, 100.0), (200.0, 100.0), (800.0, 100.0), (900.0, 100.0)]
    part = planner.load_part(_tapered_pockets_block(centres), units="mm", name="four pockets")
    ids = [_face(part, (0, 0, 1), (cx, cy, 40.0)) for cx, cy in centres]
    assert len(set(ids)) == 4
    ws = planner.Workspace([-400.0, -500.0, 100.5], [1400.0, 700.0, 690.0])
    cov = plan_coverage(part, ids, ws)
    _check_views(cov)
    assert cov.status == "optimal" and not cov.unseen
    # the regions meet pairwise only: no candidate sees more than one pair
    assert max(len(c.targets) for c in cov.candidates) == 2
    assert {tuple(sorted(c.targets)) for c in cov.candidates if len(c.targets) == 2} == {(0, 1), (2, 3)}
    assert len(cov.views) == 2
    assert sorted(tuple(sorted(v.targets)) for v in cov.views) == [(0, 1), (2, 3)]
    assert len(cov.views) == _brute_force_minimum([c.targets for c in cov.candidates], set(range(4)))
