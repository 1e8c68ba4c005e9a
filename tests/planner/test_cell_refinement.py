"""Cells that the silhouette faces leave open, when their probes disagree (issue 12).

A cell whose exact probes disagree holds an occluded pocket joined to visible space. The
planner then removes the occluded regions of the faces that block the probes found occluded
(``planner.silhouette.blocking_triangles``) and labels the cells again. These tests check
the blocker test against the plain point test, force cells that must be refined (the
silhouette face set emptied, so only the solid bounds the cells), and sweep random target
faces and workspaces on real parts, each against the independent oracle
(``tests/oracle.py``).
"""

from __future__ import annotations

import os

import manifold3d as mf
import numpy as np
import pytest
import trimesh
from hypothesis import HealthCheck, given, settings
from hypothesis import strategies as st

import planner
from planner.silhouette import blocking_triangles, occluded_points
from tests import oracle
from tests.planner.helpers import manifold_mesh, oracle_sees, real_part, triangle_in_face


@pytest.fixture(scope="module")
def studs():
    """A plate with two boxes hanging below it, the target on the plate's underside (facing
    down) between them, the workspace below: each box casts a large shadow."""
    plate = mf.Manifold.cube([80, 80, 5]).translate([-40, -40, 0])
    a = mf.Manifold.cube([10, 30, 12]).translate([8, -15, -12])
    b = mf.Manifold.cube([6, 6, 20]).translate([-20, 5, -20])
    part = planner.load_part(manifold_mesh(plate + a + b, single=True))
    target = planner.Target.from_polygon([[-3, -3, 0], [-3, 3, 0], [3, 3, 0], [3, -3, 0]])
    ws = planner.Workspace([-60, -60, -40], [60, 60, 0])
    return part, target, ws


def _viewpoints(part, target, ws, n, seed):
    """Uniform viewpoints in the workspace in front of the target, outside the part."""
    rng = np.random.default_rng(seed)
    pts = rng.uniform(ws.lo, ws.hi, size=(4 * n, 3))
    pts = pts[(pts - target.polygon[0]) @ target.normal > 1e-3 * ws.diagonal]
    pts = pts[~oracle.inside_mesh(part.mesh, pts, closed=True)]
    return pts[:n]


def _far_disagreements(plan, truth, pts, ws):
    got = plan.contains(pts)
    d = np.minimum(np.abs(trimesh.proximity.signed_distance(plan.visible_region, pts))
                   if len(plan.visible_region.faces) else np.inf,
                   np.abs(trimesh.proximity.signed_distance(plan.occluded_region, pts))
                   if len(plan.occluded_region.faces) else np.inf)
    far = d > 1e-3 * ws.diagonal
    return int(np.count_nonzero((got != truth) & far)), int(np.count_nonzero(got & ~truth)), got


def test_blocking_triangles_are_exactly_the_triangles_that_block(studs):
    part, target, ws = studs
    tris = np.asarray(part.mesh.triangles, dtype=np.float64)
    clip = 1e-7 * ws.diagonal
    pts = _viewpoints(part, target, ws, 60, seed=1)
    occluded = occluded_points(pts, tris, target.pieces, target.normal, target.offset, clip)
    assert 5 < occluded.sum() < len(pts) - 5  # both kinds in the sample
    rng = np.random.default_rng(2)
    for p, occ in zip(pts, occluded):
        hit = blocking_triangles(p, tris, target.pieces, target.normal, target.offset, clip)
        assert bool(len(hit)) == bool(occ)
        if not len(hit):
            continue
        # each one blocks on its own; without all of them the point sees the target
        for i in rng.choice(hit, size=min(4, len(hit)), replace=False):
            assert occluded_points(p[None], tris[[i]], target.pieces, target.normal, target.offset, clip)[0]
        rest = np.delete(tris, hit, axis=0)
        assert not occluded_points(p[None], rest, target.pieces, target.normal, target.offset, clip)[0]


def test_cells_without_silhouette_faces_are_refined_to_the_exact_answer(studs, monkeypatch):
    """With no silhouette face at all, the solid alone bounds the cells: the one cell around
    the studs holds their shadows, its probes disagree, and refinement must carve the shadows
    out until every cell is labelled, giving the exact answer."""
    part, target, ws = studs
    exact = planner.plan_visibility(part, target, ws, decomposition="pieces")
    assert exact.stats["face_selection"][part.name] != "silhouette" or exact.stats["cells_uncertain"] == 0

    _patch_users(monkeypatch, "silhouette_faces", lambda *a, **k: [])
    budget = planner.Budget(seconds=600)  # no region cap (5,367 regions)
    plan = planner.plan_visibility(part, target, ws, budget=budget)
    assert plan.stats["face_selection"][part.name] == "silhouette"
    assert plan.stats["occluding_faces"] == 0
    assert plan.stats["cells_refined"]["rounds"] >= 1
    assert plan.stats["cells_refined"]["faces_added"] >= 1
    assert plan.stats["cells_uncertain"] == 0
    assert plan.stats["silhouette_fallback"] == 0
    # the silhouette plans count the thin layer over the target plane, where clipped
    # occluders could be seen past, as occluded (planner.region's low layer): at most its
    # volume, the workspace's cross-section times the layer's greatest height, is given up
    clip = 1e-7 * ws.diagonal
    layer = 2.0 * clip * (1.0 + (ws.diagonal + target.size) / 6.0) * 120.0 * 120.0
    assert exact.visible_volume - layer <= plan.visible_volume <= exact.visible_volume * (1 + 1e-9)

    pts = _viewpoints(part, target, ws, 1500, seed=4)
    truth = oracle_sees(part, target, pts)
    assert 0.05 < truth.mean() < 0.95
    far_bad, false_visible, _ = _far_disagreements(plan, truth, pts, ws)
    assert far_bad == 0
    assert false_visible == 0


def test_refinement_makes_each_unchanged_cell_once_and_labels_it_as_afresh(studs, monkeypatch):
    """A refinement round makes meshes only of the cells its boolean changed (keyed by
    ``CellGroups.key``); with every cell made afresh each round the plan's cells, labels and
    volumes are the same. A hollow box counted occluded below the target (added to the
    region's low layer) makes a second cell, visible, that the rounds leave alone."""
    from planner import region, silhouette

    part, target, ws = studs
    _patch_users(monkeypatch, "silhouette_faces", lambda *a, **k: [])
    shell = mf.Manifold.cube([6, 6, 6]).translate([-3, -3, -31]) - mf.Manifold.cube([4, 4, 4]).translate([-2, -2, -30])
    real_layer = region.low_layer
    monkeypatch.setattr(region, "low_layer", lambda *a, **k: [*real_layer(*a, **k), shell])
    made, per_round = [], []
    real_mesh, real_of = silhouette.CellGroups.mesh, silhouette.CellGroups.of.__func__

    def counting(self, i):
        made.append(i)
        return real_mesh(self, i)

    def grouping(cls, mesh):
        groups = real_of(cls, mesh)
        per_round.append(len(groups))
        return groups

    monkeypatch.setattr(silhouette.CellGroups, "mesh", counting)
    monkeypatch.setattr(silhouette.CellGroups, "of", classmethod(grouping))
    cached = planner.plan_visibility(part, target, ws)
    rounds = cached.stats["cells_refined"]["rounds"]
    assert rounds >= 1 and len(per_round) == rounds + 1
    assert [round(c.volume, 6) for c in cached.components[1:]] == [64.0]  # the hollow box's inside
    # after the first round only the one cell the refinement carves is made again
    assert len(made) == per_round[0] + rounds
    made.clear()
    fresh_key = iter(range(10**9))
    monkeypatch.setattr(silhouette.CellGroups, "key", lambda self, i: (float(next(fresh_key)),))
    fresh = planner.plan_visibility(part, target, ws)
    assert fresh.stats["cells_refined"] == cached.stats["cells_refined"]
    assert len(made) == sum(per_round[rounds + 1:]) > per_round[0] + rounds
    assert [c.volume for c in fresh.components] == [c.volume for c in cached.components]
    assert fresh.visible_volume == cached.visible_volume
    assert len(fresh.occluded_region.faces) == len(cached.occluded_region.faces)


def _patch_users(monkeypatch, name, value):
    """Replace ``name`` in every loaded planner module that imported it by name."""
    import sys

    for mod_name, mod in list(sys.modules.items()):
        if mod_name.startswith("planner") and hasattr(mod, name):
            monkeypatch.setattr(mod, name, value)


def _assert_labelled_and_exact(plan, part, target, ws, seed, label):
    """No unsure cell, no oracle disagreement farther than 1e-3 x the diagonal from the
    boundary, and no false-visible point above the documented clipped layer over the
    target plane."""
    assert plan.stats["cells_uncertain"] == 0, label
    pts = _viewpoints(part, target, ws, 800, seed=seed)
    truth = oracle_sees(part, target, pts)
    far_bad, _, got = _far_disagreements(plan, truth, pts, ws)
    assert far_bad == 0, label
    heights = (pts - target.polygon[0]) @ target.normal
    layer = 2e-7 * ws.diagonal * (1.0 + ws.diagonal / (0.5 * target.size))
    assert not np.any(got & ~truth & (heights > layer)), label


# -- property sweep on real parts: random target face, random workspace around the part ----

SWEEP_MESHES = ["angle_block.STL", "idler_riser.STL", "round.stl", "plate_holes.STL", "busted.STL",
                "fandisk.obj", "octagonal_pocket.stl", "featuretype.STL"]
@st.composite
def arrangements(draw):
    """A mesh, a small triangle target inside one of its planar faces (the face drawn among
    those that some of the part stands in front of) and a workspace box around the part,
    each side drawn between 0.2 and 1.5 extents away."""
    name = draw(st.sampled_from(SWEEP_MESHES))
    part = real_part(name)
    v = np.asarray(part.mesh.vertices)
    ext = float(np.ptp(part.bounds, axis=0).max())
    faces = [f for f in sorted(part.faces, key=lambda f: -f.area)[:40]
             if ((v - f.centroid) @ f.normal > 1e-3 * ext).mean() >= 0.01]
    face = draw(st.sampled_from(faces))
    angle = draw(st.floats(0, 2 * np.pi))
    target = planner.Target.from_polygon(triangle_in_face(face, ext, angle))
    margins = np.array(draw(st.lists(st.floats(0.2, 1.5), min_size=6, max_size=6))) * ext
    b = part.bounds
    ws = planner.Workspace(b[0] - margins[:3], b[1] + margins[3:])
    return name, part, face.id, target, ws


@pytest.mark.slow
@settings(max_examples=int(os.environ.get("VISPLAN_SWEEP_EXAMPLES", "8")), derandomize=True, deadline=None,
          database=None,
          suppress_health_check=[HealthCheck.too_slow, HealthCheck.filter_too_much])
@given(case=arrangements())
def test_random_faces_and_workspaces_leave_no_cell_unlabelled(case):
    name, part, face_id, target, ws = case
    plan = planner.plan_visibility(part, target, ws)
    label = f"{name} face {face_id} target {np.round(target.polygon, 6).tolist()} ws {ws.to_dict()}"
    _assert_labelled_and_exact(plan, part, target, ws, face_id, label)


@pytest.mark.slow
@settings(max_examples=int(os.environ.get("VISPLAN_SWEEP_EXAMPLES", "8")), derandomize=True, deadline=None,
          database=None,
          suppress_health_check=[HealthCheck.too_slow, HealthCheck.filter_too_much])
@given(case=arrangements(), turn=st.lists(st.floats(-np.pi, np.pi), min_size=3, max_size=3),
       way=st.lists(st.floats(-1, 1), min_size=3, max_size=3).filter(lambda w: np.linalg.norm(w) > 0.1),
       far=st.floats(0.0, 4.0))
def test_turned_parts_far_from_the_origin_against_the_oracle(case, turn, way, far):
    """The same arrangements with the part turned by any rotation (its faces no longer on
    the axes, the workspace box still axis-aligned around it) and moved up to 10,000 of its
    extents from the origin, as a part placed in a robot cell's frame: exact by the oracle."""
    from scipy.spatial.transform import Rotation

    name, part, face_id, target, ws = case
    ext = float(np.ptp(part.bounds, axis=0).max())
    rot = Rotation.from_rotvec(turn).as_matrix()
    shift = (10.0 ** far) * ext * np.asarray(way) / np.linalg.norm(way)

    def move(x: np.ndarray) -> np.ndarray:
        return np.asarray(x, dtype=np.float64) @ rot.T + shift

    moved = planner.load_part(trimesh.Trimesh(move(part.mesh.vertices), np.asarray(part.mesh.faces), process=False),
                              name=name)
    tgt = planner.Target.from_polygon(move(target.polygon))
    b, old = moved.bounds, part.bounds
    box = planner.Workspace(b[0] - (old[0] - ws.lo), b[1] + (ws.hi - old[1]))
    plan = planner.plan_visibility(moved, tgt, box)
    label = f"{name} face {face_id} turned {np.round(turn, 6).tolist()} moved {np.round(shift, 3).tolist()}"
    _assert_labelled_and_exact(plan, moved, tgt, box, face_id, label)


def stud_plate(studs, angle, radius, lo, hi):
    """A plate 80 x 80 x 5 on z = 0 with studs hanging below it, each ``(x, y, r0, r1, h,
    sides)`` (a frustum from radius ``r0`` at the plate to ``r1`` at ``z = -h``), a triangle
    target of circumradius ``radius`` at ``angle`` on the underside (facing down), and the
    workspace ``lo``..``hi`` below."""
    solid = mf.Manifold.cube([80, 80, 5]).translate([-40, -40, 0])
    for x, y, r0, r1, h, n in studs:
        solid = solid + mf.Manifold.cylinder(h, r1, r0, n).translate([x, y, -h])
    part = planner.load_part(manifold_mesh(solid, single=True))
    tri = np.array([[radius * np.cos(angle + k), radius * np.sin(angle + k), 0.0] for k in (0.0, -2.1, -4.2)])
    target = planner.Target.from_polygon(tri)  # clockwise seen from above: facing down
    return part, target, planner.Workspace(lo, hi)


@st.composite
def stud_plates(draw):
    """A plate with 1-4 finely tessellated studs (cylinders or frustums, 48-96 sides) hanging
    below it at random places, a small triangle target on the underside and a random
    workspace below: the silhouette face set wins on such parts, so their cells get labelled."""
    studs = []
    for _ in range(draw(st.integers(1, 4))):
        x, y = draw(st.floats(-30, 30)), draw(st.floats(-30, 30))
        if np.hypot(x, y) < 8:
            x += 12.0
        r0, r1 = draw(st.floats(1.5, 5.0)), draw(st.floats(1.0, 5.0))
        h = draw(st.floats(3.0, 25.0))
        n = draw(st.sampled_from([48, 64, 96]))
        studs.append((x, y, r0, r1, h, n))
    a = draw(st.floats(0, 2 * np.pi))
    r = draw(st.floats(1.0, 4.0))
    lo = [-draw(st.floats(30, 70)), -draw(st.floats(30, 70)), -draw(st.floats(15, 50))]
    hi = [draw(st.floats(30, 70)), draw(st.floats(30, 70)), 0.0]
    return stud_plate(studs, a, r, lo, hi)


@pytest.mark.slow
@settings(max_examples=int(os.environ.get("VISPLAN_SWEEP_EXAMPLES", "6")), derandomize=True, deadline=None,
          database=None, suppress_health_check=[HealthCheck.too_slow])
@given(case=stud_plates())
def test_random_stud_plates_leave_no_cell_unlabelled(case):
    part, target, ws = case
    plan = planner.plan_visibility(part, target, ws)
    label = f"target {np.round(target.polygon, 6).tolist()} ws {ws.to_dict()} stats {plan.stats['cells_refined']}"
    assert target.normal[2] < -0.99
    _assert_labelled_and_exact(plan, part, target, ws, 7, label)


# -- the workspace's walls ---------------------------------------------------------------

def _wall_films(plan) -> int:
    """Triangles of the plan's viewing region that lie on a wall of its workspace box (the
    target plane's included) and face into the box: the inner sheet of a film the booleans
    left along the wall (the region's own boundary there faces out). Triangles of area below
    1e-12 x the diagonal squared are not counted: slivers whose normal rounding decides."""
    mesh, ws = plan.visible_region, plan.workspace
    if not len(mesh.faces):
        return 0
    tri, normals = np.asarray(mesh.triangles), np.asarray(mesh.face_normals)
    big = np.asarray(mesh.area_faces) > 1e-12 * ws.diagonal**2
    count = 0
    for axis in range(3):
        for wall, out in ((ws.lo[axis], -1.0), (ws.hi[axis], 1.0)):
            on = np.abs(tri[:, :, axis] - wall).max(axis=1) <= 1e-9 * ws.diagonal
            count += int(np.count_nonzero(on & big & (normals[:, axis] * out < -0.99)))
    return count


def test_occluded_regions_cross_the_workspace_walls(studs):
    """A face's occluded region that reaches a wall of the workspace ends beyond it, by
    ``planner.occlusion.REACH`` x the diagonal, not on it (where it would end a few ulps
    off the wall and leave a film), and so does the low layer at the target plane; the
    viewing region stays inside the workspace."""
    from planner import occlusion
    from planner.convex import box_halfspaces

    part, target, ws = studs
    front = np.vstack([box_halfspaces(ws.lo, ws.hi), np.concatenate([-target.normal, [-target.offset]])])
    ctx = occlusion.PlanContext.of(target, front, 1e-9 * ws.diagonal, 1e-7 * ws.diagonal, None)
    # the underside of the larger box, 12 below the target: its shadow reaches the floor
    face = np.array([[8.0, -15.0, -12.0], [8.0, 15.0, -12.0], [18.0, 15.0, -12.0], [18.0, -15.0, -12.0]])
    node = ctx.occluded(face, target.pieces[0])
    assert node is not None
    margin = occlusion.REACH * ws.diagonal
    assert node.lo[2] == pytest.approx(ws.lo[2] - margin, rel=0, abs=1e-6 * margin)
    # the low layer over the target plane (z = 0 here, the workspace's top) reaches behind it
    layer = occlusion.low_layer(target, ctx.reach, ctx.tol, ctx.clip)
    top = max(float(np.asarray(m.bounding_box())[5]) for m in layer)
    assert top == pytest.approx(margin, rel=0, abs=1e-6 * margin)
    plan = planner.plan_visibility(part, target, ws)
    assert np.all(plan.visible_region.bounds[0] >= ws.lo) and np.all(plan.visible_region.bounds[1] <= ws.hi)


def test_occluded_solid_is_cut_at_the_walls_only_by_the_difference():
    """A front-facing plan on a stud plate whose occluded regions run through the x-max wall,
    joined in rounds (``planner.region._first_jobs``: the largest faces first, then the
    rest on top): no film on any wall. With the occluded solid clipped to the workspace
    after each round, the next round's union ended a few ulps off the walls, and this plan
    kept 2 film triangles of 17 mm^2 on that wall (none with the rounds off)."""
    studs = [(28.29, 0.0, 2.25, 4.11, 6.95, 96), (-19.84, 0.0, 3.46, 3.63, 6.4, 64),
             (0.0, 24.4, 1.9, 1.82, 24.37, 64), (15.37, 4.58, 1.95, 1.14, 3.0, 96)]
    part, target, ws = stud_plate(studs, 0.01, 4.0, [-31.89, -60.0, -16.0], [32.94, 70.0, 0.0])
    plan = planner.plan_visibility(part, target, ws)
    assert plan.stats["face_selection"][part.name] == "front-facing"
    assert _wall_films(plan) == 0
    occluded = np.asarray(plan.occluded_region.bounds)
    assert np.all(occluded[0] >= ws.lo) and np.all(occluded[1] <= ws.hi)


@pytest.mark.slow
@settings(max_examples=int(os.environ.get("VISPLAN_SWEEP_EXAMPLES", "6")), derandomize=True, deadline=None,
          database=None, suppress_health_check=[HealthCheck.too_slow])
@given(case=stud_plates())
def test_viewing_regions_leave_no_film_on_the_workspace_walls(case):
    """Random stud plates and workspaces: no triangle of the viewing region lies on a wall
    facing in, the workspace's top (in the target plane) included. Regions clipped to the
    workspace itself left such films on every stud plate tried; on the counter such films
    joined an occluded sheet to a visible cell."""
    part, target, ws = case
    plan = planner.plan_visibility(part, target, ws)
    assert _wall_films(plan) == 0, f"target {np.round(target.polygon, 6).tolist()} ws {ws.to_dict()}"


@pytest.mark.slow
def test_counter_cells_are_labelled_without_refinement():
    """The counter (84,000 triangles) with a small target on its second largest recessed face
    (``benchmarks/bench_counter.py`` rank 1): every cell the silhouette faces leave is
    labelled by its first probes, whatever their seed (the films along the workspace walls
    once joined an occluded sheet to a visible cell: 7 refinement rounds with the default
    seed, an unsure cell or a 3,200 mm^3 false-visible sheet with others), and the plan
    agrees with the oracle."""
    from planner import cells

    part = real_part("counter.unitsmm.STL")
    b = np.asarray(part.bounds)
    e = np.ptp(b, axis=0)
    ws = planner.Workspace(b[0] - 1.5 * e, b[1] + 1.5 * e)
    target = planner.Target.from_polygon(triangle_in_face(part.faces[169], float(e.max()), 0.3))
    budget = planner.Budget(seconds=600)  # no region cap (5,367 regions)
    plan = planner.plan_visibility(part, target, ws, budget=budget)
    assert plan.stats["face_selection"][part.name] == "silhouette"
    assert plan.stats["cells_refined"] == {"rounds": 0, "faces_added": 0}
    assert _wall_films(plan) == 0
    _assert_labelled_and_exact(plan, part, target, ws, 169, "counter face 169")
    real = cells.label_cells
    for offset in (100,):  # the probes of another seed
        with pytest.MonkeyPatch.context() as mp:
            mp.setattr(cells, "label_cells", lambda *a, seed=0, _o=offset, **k: real(*a, seed=seed + _o, **k))
            other = planner.plan_visibility(part, target, ws, budget=budget)
        assert other.stats["cells_refined"] == {"rounds": 0, "faces_added": 0}
        assert other.visible_volume == pytest.approx(plan.visible_volume, rel=1e-12)
