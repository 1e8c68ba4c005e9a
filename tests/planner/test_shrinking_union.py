"""The union joined in batches clipped to what is left visible (``planner.csg.union_shrinking``,
``planner.region.SHRINK``), checked against the plain union and the independent oracle
(``tests/oracle.py``): on random convex regions, on random scenes and on random
arrangements of real parts (a target face, whole or a small triangle in it, and a random
workspace box around the part). The tests force every batch after the first region to be
clipped (``SHRINK_FIRST`` 1, ``SHRINK_CLIP_SHARE`` above 1), which the plans of the suite's
small scenes would not reach by themselves."""

from __future__ import annotations

import os
import zlib

import manifold3d
import numpy as np
import pytest
from hypothesis import HealthCheck, assume, given, settings
from hypothesis import strategies as st

import planner
from planner import csg, region
from planner.booleans import box_manifold, union
from planner.convex import box_halfspaces, hull_halfspaces
from tests import oracle
from tests import random_scenes as rs
from tests.planner.helpers import real_part, triangle_in_face
from tests.planner.test_planner_vs_oracle import (
    assert_same_plan,
    check_meshes_and_volumes,
    check_plan_against_oracle,
    plan_random_scene,
)

SETTINGS = dict(deadline=None, database=None, derandomize=True,
                suppress_health_check=[HealthCheck.too_slow, HealthCheck.data_too_large,
                                       HealthCheck.filter_too_much])


def _both(make):
    """(shrinking plan, plain plan): ``make()`` with clipping forced, then with SHRINK off."""
    with pytest.MonkeyPatch.context() as m:
        m.setattr(region, "SHRINK", True)
        m.setattr(csg, "SHRINK_FIRST", 1)
        m.setattr(csg, "SHRINK_CLIP_SHARE", 2.0)
        plan = make()
    with pytest.MonkeyPatch.context() as m:
        m.setattr(region, "SHRINK", False)
        ref = make()
    return plan, ref


# ------------------------------------------------------------------ the union itself

FRONT = np.array([[-1.0, -1.0, 0.0], [1.0, 1.0, 1.0]])
TOL = 1e-9


@st.composite
def convex_sets(draw):
    """2-40 convex nodes: hulls of 4-9 random points, some reaching past the front box."""
    rng = np.random.default_rng(draw(st.integers(0, 2**31)))
    nodes = []
    for _ in range(draw(st.integers(2, 40))):
        c = rng.uniform([-1.2, -1.2, -0.2], [1.2, 1.2, 1.2])
        pts = c + rng.normal(scale=rng.uniform(0.05, 0.6), size=(rng.integers(4, 10), 3))
        node = csg.convex_node(hull_halfspaces(pts), box_halfspaces(*FRONT), TOL)
        if node is not None:
            nodes.append(node)
    return nodes


def _front_box():
    return box_manifold(box_halfspaces(*FRONT), TOL)


@settings(max_examples=60, **SETTINGS)
@given(nodes=convex_sets(), first=st.sampled_from([1, 2, 5]), share=st.sampled_from([0.0, 0.5, 2.0]))
def test_shrinking_union_is_the_union_within_the_front_box(nodes, first, share):
    """Batches of 1, 2 or 5 first regions, clipped or joined whole: the same solid in the
    front box as one batch of all (volume to 1e-9, membership at 3,000 points farther than
    1e-6 from either surface by the oracle's winding number)."""
    front = _front_box()
    want = union([n.manifold() for n in nodes]) ^ front
    with pytest.MonkeyPatch.context() as m:
        m.setattr(csg, "SHRINK_FIRST", first)
        m.setattr(csg, "SHRINK_CLIP_SHARE", share)
        got = csg.union_shrinking(nodes, None, front, np.zeros(3)) ^ front
    assert got.volume() == pytest.approx(want.volume(), abs=1e-9)
    pts = np.random.default_rng(len(nodes)).uniform(FRONT[0], FRONT[1], size=(3000, 3))
    inside = {}
    for name, solid in (("want", want), ("got", got)):
        mesh = solid.to_mesh64()
        v = np.asarray(mesh.vert_properties)[:, :3]
        f = np.asarray(mesh.tri_verts).reshape(-1, 3)
        inside[name] = oracle.winding_number(v, f, pts) > 0.5 if len(f) else np.zeros(len(pts), dtype=bool)
    assert np.array_equal(inside["got"], inside["want"]) or _only_near(want, pts[inside["got"] != inside["want"]])


def _only_near(solid: manifold3d.Manifold, pts: np.ndarray) -> bool:
    import trimesh

    mesh = solid.to_mesh64()
    tm = trimesh.Trimesh(np.asarray(mesh.vert_properties)[:, :3], np.asarray(mesh.tri_verts).reshape(-1, 3),
                         process=False)
    return bool((np.abs(trimesh.proximity.signed_distance(tm, pts)) <= 1e-6).all())


def test_nothing_left_visible_stops_the_batches(monkeypatch):
    """A first region holding the whole front box leaves nothing visible: no later region
    is clipped or even looked at, and the answer is the front box."""
    front = _front_box()
    cover = csg.convex_node(box_halfspaces(FRONT[0] - 1, FRONT[1] + 1), box_halfspaces(*FRONT), TOL)
    rng = np.random.default_rng(3)
    small = [csg.convex_node(hull_halfspaces(rng.uniform(-0.5, 0.5, size=(6, 3)) + [0, 0, 0.5]),
                             box_halfspaces(*FRONT), TOL) for _ in range(20)]
    calls = []
    monkeypatch.setattr(csg, "clip_solid", lambda *a: calls.append(a) or manifold3d.Manifold())
    monkeypatch.setattr(csg, "SHRINK_FIRST", 1)
    got = csg.union_shrinking([cover, *[n for n in small if n is not None]], None, front, np.zeros(3))
    assert calls == []
    assert (got ^ front).volume() == pytest.approx(front.volume(), rel=1e-12)


def test_batches_count_convex_regions_not_leaves(monkeypatch):
    """A batch holds ``SHRINK_FIRST`` convex regions, however they are grouped: a leaf that
    is a difference of five (a target with holes as a whole gives such leaves, each of
    dozens) fills a first batch of four by itself, and when it leaves nothing visible the
    small leaves after it are never joined (before, the first batch was four leaves: on
    ``featuretype.STEP``'s largest recessed face, whole, 124 leaves of 10,412 regions were
    all joined at once, 35 s, for an empty viewing region)."""
    front = _front_box()
    fr = box_halfspaces(*FRONT)
    cover = csg.convex_node(box_halfspaces(FRONT[0] - 1, FRONT[1] + 1), fr, TOL)
    # four small boxes taken out of the cover, and a patch (with the cover's bounds) that fills them again
    holes = [csg.convex_node(box_halfspaces([x, -0.9, 0.1], [x + 0.1, -0.8, 0.2]), fr, TOL)
             for x in (-0.9, -0.5, 0.1, 0.5)]
    patch = csg.convex_node(box_halfspaces([-0.95, -0.95, 0.05], [0.65, -0.75, 0.25]), fr, TOL)
    holed = csg.diff_node(cover, holes)
    assert holed is not None and holed.count() == 5
    rng = np.random.default_rng(5)
    small = [n for n in (csg.convex_node(hull_halfspaces(rng.uniform(-0.3, 0.3, size=(6, 3)) + [0, 0, 0.5]), fr,
                                         TOL) for _ in range(6)) if n is not None]
    batches = []
    real = csg.union_nodes
    monkeypatch.setattr(csg, "union_nodes", lambda nodes, *a, **k: batches.append(len(nodes)) or real(nodes, *a, **k))
    monkeypatch.setattr(csg, "SHRINK_FIRST", 4)
    monkeypatch.setattr(csg, "SHRINK_CLIP_SHARE", 2.0)
    got = csg.union_shrinking([holed, patch, *small], None, front, np.zeros(3)) ^ front
    # the holed cover alone; then the patch (and the small leaves, which meet no visible box)
    assert batches[0] == 1
    assert got.volume() == pytest.approx(front.volume(), rel=1e-12)


def test_later_batches_are_clipped_to_the_visible_boxes(monkeypatch):
    """Two slabs leave a gap visible; every later region is clipped to the gap's box, and
    one that misses the box is never clipped."""
    front = _front_box()
    fr = box_halfspaces(*FRONT)
    left = csg.convex_node(box_halfspaces([-2, -2, -1], [-0.1, 2, 2]), fr, TOL)
    right = csg.convex_node(box_halfspaces([0.1, -2, -1], [2, 2, 2]), fr, TOL)
    across = csg.convex_node(box_halfspaces([-0.5, -0.2, 0.2], [0.5, 0.2, 0.4]), fr, TOL)
    beside = csg.convex_node(box_halfspaces([0.3, -0.2, 0.2], [0.9, 0.2, 0.4]), fr, TOL)  # in the slab
    seen = []
    clip = csg.clip_solid
    monkeypatch.setattr(csg, "clip_solid", lambda s, lo, hi: seen.append((s[1].copy(), lo, hi)) or clip(s, lo, hi))
    monkeypatch.setattr(csg, "SHRINK_FIRST", 2)
    # bounding-box volume orders the batches: the slabs first, then across and beside
    got = csg.union_shrinking([left, right, across, beside], None, front, np.zeros(3)) ^ front
    assert len(seen) == 1 and seen[0][0][0] == pytest.approx(-0.5)
    lo, hi = seen[0][1], seen[0][2]
    assert lo[0] == pytest.approx(-0.1, abs=1e-5) and hi[0] == pytest.approx(0.1, abs=1e-5)
    gap = 0.2 * 2 * 1
    assert got.volume() == pytest.approx(front.volume() - gap + 0.2 * 0.4 * 0.2, rel=1e-9)


# ------------------------------------------------------------------ whole plans

@settings(max_examples=int(os.environ.get("VISPLAN_SHRINK_EXAMPLES", "12")), **SETTINGS)
@given(scene=rs.scenes())
def test_random_scenes_shrinking_against_plain_union_and_oracle(scene):
    plan, ref = _both(lambda: plan_random_scene(scene))
    label = "shrinking scene " + scene.describe()
    rng = np.random.default_rng(zlib.crc32(scene.describe().encode()))
    check_plan_against_oracle(plan, [scene.target, *scene.target_holes], scene.normal, scene.all_triangles(),
                              scene.fixtures, label, rng)
    check_meshes_and_volumes(plan, scene.normal, scene.target[0], scene.fixtures, label, rng)
    assert_same_plan(plan, ref, label, rng)


REAL_MESHES = ["angle_block.STL", "idler_riser.STL", "octagonal_pocket.stl", "1002_tray_bottom.STL",
               "featuretype.STL"]


@st.composite
def real_arrangements(draw):
    """A real part, a target on one of its largest faces with part of the mesh in front of
    it (the whole face, or a small triangle inside it), and a workspace box around the part,
    each side 0.2-1.5 extents away."""
    name = draw(st.sampled_from(REAL_MESHES))
    part = real_part(name)
    v = np.asarray(part.mesh.vertices)
    ext = float(np.ptp(part.bounds, axis=0).max())
    faces = [f for f in sorted(part.faces, key=lambda f: (-f.area, f.id))[:30]
             if ((v - f.centroid) @ f.normal > 1e-3 * ext).mean() >= 0.01 and len(f.loops) <= 3]
    assume(faces)
    face = draw(st.sampled_from(faces))
    if draw(st.booleans()):
        target = planner.Target.from_face(part, face.id)
    else:
        target = planner.Target.from_polygon(triangle_in_face(face, ext, draw(st.floats(0, 2 * np.pi))))
    margins = np.array(draw(st.lists(st.floats(0.2, 1.5), min_size=6, max_size=6))) * ext
    ws = planner.Workspace(part.bounds[0] - margins[:3], part.bounds[1] + margins[3:])
    return name, part, face.id, target, ws


@pytest.mark.slow
@settings(max_examples=int(os.environ.get("VISPLAN_SHRINK_EXAMPLES", "6")), **SETTINGS)
@given(data=st.data())
def test_real_arrangements_shrinking_against_plain_union_and_oracle(data):
    name, part, face_id, target, ws = data.draw(real_arrangements())

    def make():
        return planner.plan_visibility(part, target, ws, max_regions=10**6)

    plan, ref = _both(make)
    label = f"{name} face {face_id} target {np.round(target.polygon, 6).tolist()} ws {ws.to_dict()}"
    rng = np.random.default_rng(face_id)
    tris = np.asarray(part.mesh.triangles)
    check_plan_against_oracle(plan, [target.polygon, *target.holes], target.normal, tris, [part.mesh], label, rng,
                              min_checked=300)
    assert plan.stats["cells_uncertain"] == 0, label
    assert_same_plan(plan, ref, label, rng)


def test_a_later_round_without_regions_keeps_the_occluded_region_so_far(monkeypatch):
    """A culling round whose faces give no region (all empty in the front box) returns the
    occluded region of the rounds before, not less."""
    monkeypatch.setattr(region, "SHRINK", True)
    front = _front_box()
    start = box_manifold(box_halfspaces([-1.0, -1.0, 0.0], [0.0, 1.0, 1.0]), TOL)
    target = planner.Target.from_polygon([[0.0, 0.0, 0.0], [0.1, 0.0, 0.0], [0.0, 0.1, 0.0]])
    got = region._occluded_solid({}, [], front, target, TOL, region._Joins(), lambda f, s: None,
                                 on_pool=True, start=start)
    assert got.volume() == pytest.approx(start.volume(), rel=1e-12)


@pytest.mark.slow
def test_a_hidden_target_with_holes_costs_its_largest_faces_only():
    """``featuretype.STEP``, its largest recessed face whole (ten holes), ``Workspace.around``:
    no viewpoint sees all of it. The regions of the largest faces, counted in convex regions
    (``region._first_jobs``), already leave nothing visible, so the other faces are left out
    as unreaching and their regions never made: under a fifth of the regions of the plan
    that makes every face's (10,412 of them once, and 47 s). The same empty viewing region,
    and the oracle agrees."""
    part = real_part("featuretype.STEP")
    v = np.asarray(part.mesh.vertices)
    ext = float(np.ptp(part.bounds, axis=0).max())
    face = next(f for f in sorted(part.faces, key=lambda f: (-f.area, f.id))
                if ((v - f.centroid) @ f.normal > 1e-3 * ext).mean() >= 0.01)
    assert len(face.loops) == 11
    target = planner.Target.from_face(part, face.id)
    ws = planner.Workspace.around(part)
    plan = planner.plan_visibility(part, target, ws, max_regions=10**6)
    with pytest.MonkeyPatch.context() as m:
        m.setattr(region, "CULL", False)
        ref = planner.plan_visibility(part, target, ws, max_regions=10**6)
    assert plan.stats["target_whole"] and plan.stats["faces_unreaching"] > 0
    assert plan.stats["convex_regions"] < 0.2 * ref.stats["convex_regions"]
    assert plan.visible_volume == ref.visible_volume == 0.0
    label = f"featuretype.STEP face {face.id} whole"
    check_plan_against_oracle(plan, [target.polygon, *target.holes], target.normal, np.asarray(part.mesh.triangles),
                              [part.mesh], label, np.random.default_rng(face.id), min_checked=300)
