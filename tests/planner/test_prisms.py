"""Right prisms (``planner.prisms``) and the occluded region of a convex solid
(``planner.convex.solid_occluded_halfspaces``): recognised where a part is one, cut into
convex prisms that make up the solid, each region checked against a linear programme that
shares no code with the planner, and whole plans by prisms checked against the plans by
faces and the independent oracle (``tests/oracle.py``)."""

from __future__ import annotations

import zlib
from collections.abc import Iterator
from contextlib import contextmanager

import manifold3d
import numpy as np
import pytest
import trimesh
from hypothesis import HealthCheck, given, settings
from hypothesis import strategies as st
from scipy.optimize import linprog

import planner
from planner import region, scenes
from planner.convex import solid_occluded_halfspaces
from planner.prisms import right_prism
from tests import random_scenes as rs
from tests.planner.helpers import manifold_mesh, prism, real_part, square
from tests.planner.test_planner_vs_oracle import (
    assert_same_plan,
    check_meshes_and_volumes,
    check_plan_against_oracle,
)


@contextmanager
def prisms(mode: str) -> Iterator[None]:
    """``region.PRISMS`` set to ``mode`` for the block."""
    saved = region.PRISMS
    region.PRISMS = mode  # type: ignore[assignment]
    try:
        yield
    finally:
        region.PRISMS = saved


def mesh_part(m: manifold3d.Manifold, name: str = "solid") -> planner.Part:
    return planner.load_part(manifold_mesh(m), name=name)


# ------------------------------------------------------------------ recognising prisms

def test_a_perforated_plate_is_cut_into_convex_prisms_that_make_up_the_solid():
    part = planner.load_part(scenes.perforated_plate(4), name="plate16")
    found = right_prism(part, 1e-9 * part.scale)
    assert found is not None
    assert abs(abs(found.axis[2]) - 1) < 1e-12 and {round(found.low, 9), round(found.high, 9)} <= {-2.2, -2.0, 2.0, 2.2}
    solid = manifold3d.Manifold.batch_boolean([manifold3d.Manifold.hull_points(c) for c in found.pieces],
                                              manifold3d.OpType.Add)
    mesh_solid = manifold3d.Manifold(manifold3d.Mesh(np.asarray(part.mesh.vertices, np.float32),
                                                     np.asarray(part.mesh.faces, np.uint32)))
    vol = float(part.mesh.volume)
    # the pieces fill the solid and stay inside it, and they do not overlap
    assert abs(sum(manifold3d.Manifold.hull_points(c).volume() for c in found.pieces) - vol) < 1e-9 * vol
    assert abs(solid.volume() - vol) < 1e-6 * vol
    assert (solid - mesh_solid).volume() < 1e-6 * vol and (mesh_solid - solid).volume() < 1e-6 * vol
    for c in found.pieces:
        k = len(c) // 2
        assert np.allclose(c[:k] - c[k:], (found.high - found.low) * found.axis)


def test_the_real_parts_that_are_prisms_are_recognised_and_the_others_not():
    assert right_prism(real_part("1002_tray_bottom.STL"), 1e-9 * 300) is not None
    # chamfered and drafted walls, countersunk holes, a curved part
    for name in ("fixed_top.ply", "plate_holes.STL", "fandisk.obj", "angle_block.STL"):
        part = real_part(name)
        assert right_prism(part, 1e-9 * part.scale) is None, name


def test_a_tapered_sheared_or_open_solid_is_not_a_prism():
    tol = 1e-9 * 10
    base = square(0.0, 0.0, 1.0)
    assert right_prism(mesh_part(prism(base, 0.0, 0.5)), tol) is not None
    # walls tilted: a top scaled by 1 + 2e-7 leans them by 4e-7 (walls, to CAP_COS) and
    # shifts their ends by 2e-7 > tol; by 1 + 1e-5 they are not walls at all
    assert right_prism(mesh_part(prism(base, 0.0, 0.5, scale_top=1 + 2e-7)), tol) is None
    assert right_prism(mesh_part(prism(base, 0.0, 0.5, scale_top=1 + 1e-5)), tol) is None
    # sheared in x: a right prism along y, not along z
    sheared = prism(base, 0.0, 0.5).transform(np.array([[1, 0, 0.3, 0], [0, 1, 0, 0], [0, 0, 1, 0.0]]))
    along = right_prism(mesh_part(sheared), tol)
    assert along is not None and abs(abs(along.axis[1]) - 1) < 1e-12
    # sheared in x and y: every wall leans whichever pair of faces is taken as caps
    sheared = prism(base, 0.0, 0.5).transform(np.array([[1, 0, 0.3, 0], [0, 1, 0.2, 0], [0, 0, 1, 0.0]]))
    assert right_prism(mesh_part(sheared), tol) is None
    # a step is a stack of two prisms, whose pieces fill it
    step = prism(base, 0.0, 0.5) + prism(square(0.5, 0.0, 0.5), 0.0, 0.8)
    stack = right_prism(mesh_part(step), tol)
    assert stack is not None and len(stack.layers) == 2 and stack.pieces is not None
    assert abs(sum(manifold3d.Manifold.hull_points(c).volume() for c in stack.pieces) - step.volume()) < 1e-12
    # and with its top tilted it is none
    assert right_prism(mesh_part(prism(base, 0.0, 0.5) + prism(square(0.5, 0.0, 0.5), 0.0, 0.8, scale_top=0.9,
                                                                   centre=(0.5, 0.0))), tol) is None
    # a closed sheet of no volume beside the box: walls alone, two faces back to back
    # (triangulated across different diagonals), which no cap's piece would hold
    assert right_prism(sheet_beside_box(), tol) is None
    # and lying on the box's top: caps alone, which the volume gives away
    flat = trimesh.Trimesh([[2, -1, 0.5], [3, -1, 0.5], [3, 1, 0.5], [2, 1, 0.5]],
                           [[0, 1, 2], [0, 2, 3], [0, 2, 1], [0, 3, 2]], process=False)
    box = manifold_mesh(prism(base, 0.0, 0.5))
    assert right_prism(planner.load_part(trimesh.util.concatenate([box, flat]), name="flat sheet"), tol) is None
    # an open mesh: the box less its top
    box = trimesh.creation.box((2, 2, 0.5))
    top = np.flatnonzero(box.face_normals[:, 2] > 0.5)
    box.update_faces(np.setdiff1d(np.arange(len(box.faces)), top))
    assert right_prism(planner.load_part(box), tol) is None


def sheet_beside_box() -> planner.Part:
    """A 2 x 2 x 1 box (x, y in -1..1, z in -0.5..0.5) and a closed sheet at x = 3 of no
    volume standing beside it: two walls back to back."""
    box = trimesh.creation.box((2, 2, 1))
    v = [[3, -1, -0.5], [3, 1, -0.5], [3, 1, 0.5], [3, -1, 0.5]]
    sheet = trimesh.Trimesh(v, [[0, 1, 2], [0, 2, 3], [1, 0, 3], [1, 3, 2]], process=False)
    return planner.load_part(trimesh.util.concatenate([box, sheet]), name="box and sheet")


def test_a_box_and_a_sheet_beside_it_are_planned_with_the_sheet():
    """The case a review found: the sheet passed every test but the walls' area, was left
    out, and the plan called visible what the sheet hides. Now the plan agrees with the plan
    by faces and with the oracle."""
    part = sheet_beside_box()
    assert part.watertight
    target = planner.Target.from_polygon(np.array([[2, -0.5, -1], [4, -0.5, -1], [4, 0.5, -1], [2, 0.5, -1.0]]))
    ws = planner.Workspace(np.array([-3.0, -3.0, -0.9]), np.array([6.0, 3.0, 3.0]))
    plan = planner.plan_visibility(part, target, ws)
    with prisms("never"):
        ref = planner.plan_visibility(part, target, ws)
    assert plan.stats["face_selection"] != {"box and sheet": "prisms"}
    assert abs(plan.visible_volume - ref.visible_volume) <= 1e-9 * ws.volume
    hidden = np.array([[3.5, 0.0, 0.8], [2.5, 0.0, 2.5]])
    assert not plan.contains(hidden).any()
    rng = np.random.default_rng(3)
    check_plan_against_oracle(plan, [target.polygon], target.normal, np.asarray(part.mesh.triangles),
                              [], "box and sheet", rng)


def test_a_long_extrusion_is_found_along_its_walls():
    """A hexagonal bar ten times longer than wide: its largest faces are walls, and the axis
    is found across the two largest."""
    hexagon = [(np.cos(a), np.sin(a)) for a in np.arange(6) * np.pi / 3]
    bar = prism(hexagon, 0.0, 10.0).rotate([90.0, 0.0, 0.0])
    found = right_prism(mesh_part(bar, "bar"), 1e-9 * 10)
    assert found is not None and len(found.pieces or []) == 1
    assert abs(abs(found.axis[1]) - 1) < 1e-9 and abs(found.high - found.low - 10.0) < 1e-9


# ------------------------------------------------------------------ a convex solid's region

def sees_past(p: np.ndarray, target: np.ndarray, normal: np.ndarray, solid: np.ndarray, clip: float) -> bool:
    """True when no sight line from ``p`` to the convex target (m, 3), of unit normal
    ``normal``, meets the hull of ``solid`` (k, 3) cut to ``clip`` or more in front of the
    target's plane: no convex combination of the target's vertices and ``p`` equals one of
    the solid's points there (a feasibility LP)."""
    m, k = len(target), len(solid)
    a_eq = np.zeros((5, m + 1 + k))
    a_eq[:3, :m] = target.T
    a_eq[:3, m] = p
    a_eq[:3, m + 1:] = -solid.T
    a_eq[3, :m + 1] = 1
    a_eq[4, m + 1:] = 1
    a_ub = np.zeros((1, m + 1 + k))
    a_ub[0, m + 1:] = -(solid @ normal)  # the solid's point at clip or more above the plane
    res = linprog(np.zeros(m + 1 + k), A_ub=a_ub, b_ub=[-(target[0] @ normal + clip)], A_eq=a_eq,
                  b_eq=[0, 0, 0, 1, 1], bounds=[(0, None)] * (m + 1 + k), method="highs")
    return res.status == 2  # infeasible


@settings(max_examples=50, derandomize=True, deadline=None, database=None)
@given(target2=rs.convex_polygon_2d(0.3, 1.0), seed=st.integers(0, 2**31 - 1),
       low=st.floats(-0.5, 1.0), height=st.floats(0.1, 1.5), kind=st.sampled_from(["hull", "prism", "box"]))
def test_the_occluded_region_of_a_convex_solid_is_what_a_linear_programme_says(target2, seed, low, height, kind):
    """Random convex solids over a random convex target, the whole turned and moved at
    random: the hulls of 4-12 points, convex prisms (faces of many coplanar triangles, edges
    parallel to one another) and boxes with a face parallel to the target and an edge
    parallel to one of its edges; some reach below the target plane and are cut at ``clip``.
    At 300 random viewpoints farther than 1e-6 from the region's planes, a viewpoint lies in
    the half-spaces exactly when some sight line from it to the target meets the solid."""
    rng = np.random.default_rng(seed)
    target = np.column_stack([target2, np.zeros(len(target2))])
    centre = rng.uniform(-1.0, 1.0, size=2)
    if kind == "hull":
        n = int(rng.integers(4, 13))
        solid = np.column_stack([centre + rng.uniform(-0.6, 0.6, size=(n, 2)), rng.uniform(low, low + height, size=n)])
    elif kind == "prism":
        ang = np.sort(rng.uniform(0, 2 * np.pi, size=int(rng.integers(3, 9))))
        ring = centre + 0.6 * np.column_stack([np.cos(ang), np.sin(ang)])
        tilt = trimesh.transformations.rotation_matrix(rng.uniform(0, 0.6), [1, 0, 0])[:3, :3]
        solid = np.vstack([np.column_stack([ring, np.full(len(ring), z)]) for z in (0.0, height)]) @ tilt.T
        solid[:, 2] += low
    else:  # a box whose edge runs along the target's first edge
        e = (target2[1] - target2[0]) / np.linalg.norm(target2[1] - target2[0])
        f = np.array([-e[1], e[0]])
        corners = [centre + a * e + b * f for a in (-0.5, 0.5) for b in (-0.3, 0.3)]
        solid = np.array([[*c, z] for c in corners for z in (low, low + height)])
    turn = trimesh.transformations.random_rotation_matrix(rng.uniform(size=3))[:3, :3]
    move = rng.uniform(-3, 3, size=3)
    target, solid = target @ turn.T + move, solid @ turn.T + move
    normal = turn @ np.array([0.0, 0.0, 1.0])
    clip = 1e-3
    rows = solid_occluded_halfspaces(solid, target, normal, tol=1e-12, clip=clip)
    if ((solid - target[0]) @ normal).max() <= clip + 0.05:
        return  # (next to nothing above the plane)
    assert rows is not None
    local = rng.uniform([-4, -4, 0.01], [4, 4, 4], size=(300, 3))
    pts = local @ turn.T + move
    dist = pts @ rows[:, :3].T - rows[:, 3]
    clear = np.abs(dist).min(axis=1) > 1e-6
    inside = (dist <= 0).all(axis=1)
    checked = 0
    for p, occ in zip(pts[clear], inside[clear]):
        assert occ != sees_past(p, target, normal, solid, clip), (kind, p, occ)
        checked += 1
    assert checked > 200


# ------------------------------------------------------------------ whole plans

@st.composite
def plate_scenes(draw):
    """A random plate over a random target: a polygon with 0-4 holes (convex or star-shaped,
    radius 1.5-3) extruded 0.05-0.5 thick from 0.3-1.5 above a convex or star-shaped target
    (circumradius 0.3-1, with a hole now and then) in z = 0, now and then with a step (a boss
    on its top, a pocket in it, or a counterbore around a hole: a stack of two or three
    prisms), the workspace a random box around both that reaches below the plate, the
    whole turned and moved at random."""
    if draw(st.booleans()):
        outer, holes = draw(rs.polygon_with_holes(1.5, 3.0))
    else:
        outer, holes = draw(rs.polygon_with_optional_hole(1.5, 3.0, hole_p=0.0))
    shift = np.array([draw(st.floats(-0.8, 0.8)) for _ in range(2)])
    z0 = draw(st.floats(0.3, 1.5))
    z1 = z0 + draw(st.floats(0.05, 0.5))
    cs = manifold3d.CrossSection([outer + shift, *[h + shift for h in holes]])
    plate = manifold3d.Manifold.extrude(cs, z1 - z0).translate([0, 0, z0])
    step = draw(st.sampled_from(["none", "boss", "pocket", "counterbore"]))
    if step != "none":
        shape = draw(rs.convex_polygon_2d(0.3, 0.8)) if step != "counterbore" or not holes else \
            1.6 * (holes[0] - holes[0].mean(axis=0))[::-1] + holes[0].mean(axis=0)
        at = shift + (0 if step == "counterbore" and holes else np.array([draw(st.floats(-0.5, 0.5)) for _ in range(2)]))
        tool = manifold3d.Manifold.extrude(manifold3d.CrossSection([shape + at]), 1.0)
        depth = draw(st.floats(0.2, 0.8)) * (z1 - z0)
        if step == "boss":
            plate = plate + tool.scale([1, 1, depth]).translate([0, 0, z1])
        else:
            plate = plate - tool.translate([0, 0, z1 - depth])
    t_outer, t_holes = draw(rs.polygon_with_optional_hole(0.3, 1.0, hole_p=0.3))
    q = np.array([draw(st.floats(-1, 1)) for _ in range(4)])
    rot = trimesh.transformations.quaternion_matrix(q / np.linalg.norm(q))[:3, :3] \
        if np.linalg.norm(q) > 0.1 else np.eye(3)
    move = np.array([draw(st.floats(-5, 5)) for _ in range(3)])
    # below the plate's bottom plane, else that plane separates the target from the whole
    # workspace and the plan goes through its windows (planner.windows), not by prisms
    below = draw(st.floats(0.0, 0.95)) * z0
    grow = draw(st.floats(0.3, 2.0))
    return plate, t_outer, t_holes, rot, move, below, grow


def build(scene) -> tuple[planner.Part, planner.Target, planner.Workspace, np.ndarray]:
    """The part, target and workspace of a :func:`plate_scenes` draw, and its rotation."""
    plate, t_outer, t_holes, rot, move, below, grow = scene
    mesh = manifold_mesh(plate)
    mesh.vertices = mesh.vertices @ rot.T + move
    part = planner.load_part(mesh, name="plate")
    lift = lambda p: np.column_stack([p, np.zeros(len(p))]) @ rot.T + move  # noqa: E731
    target = planner.Target.from_polygon(lift(t_outer), holes=[lift(h) for h in t_holes])
    # the workspace, in the plate's frame: around it, from ``below`` up
    lo, hi = plate.bounding_box()[:3], plate.bounding_box()[3:]
    box = np.array([[x, y, z] for x in (lo[0] - grow, hi[0] + grow) for y in (lo[1] - grow, hi[1] + grow)
                    for z in (below, hi[2] + 2 * grow)]) @ rot.T + move
    return part, target, planner.Workspace(box.min(axis=0), box.max(axis=0)), rot


@settings(max_examples=14, derandomize=True, deadline=None, database=None,
          suppress_health_check=[HealthCheck.too_slow, HealthCheck.data_too_large])
@given(scene=plate_scenes())
def test_plans_by_prisms_equal_plans_by_faces_and_the_oracle(scene):
    """Random plates over random targets, turned at random: the plan by the plate's convex
    prisms (``region.PRISMS = "always"``) agrees with the oracle and with the plan by its
    faces (``"never"``), point by point away from the boundaries and in volume."""
    part, target, ws, _ = build(scene)
    label = f"plate of {len(part.faces)} faces, {len(target.holes)} target holes"
    with prisms("always"):
        plan = planner.plan_visibility(part, target, ws)
    assert plan.stats["face_selection"] == {"plate": "prisms"}, plan.stats["face_selection"]
    with prisms("never"):
        ref = planner.plan_visibility(part, target, ws)
    assert ref.stats["face_selection"] != {"plate": "prisms"}
    rng = np.random.default_rng(zlib.crc32(label.encode()) + len(part.mesh.vertices))
    loops = [target.polygon, *target.holes]
    check_plan_against_oracle(plan, loops, target.normal, np.asarray(part.mesh.triangles), [part.mesh],
                              label, rng)
    check_meshes_and_volumes(plan, target.normal, target.polygon[0], [part.mesh], label, rng)
    assert_same_plan(plan, ref, label, rng)


@pytest.mark.parametrize("axis", [0, 1])
def test_a_target_on_a_wall_of_an_extrusion_clips_the_prisms_at_its_plane(axis):
    """An L-shaped extrusion with the target on one of its two inner walls (x = 1 or y = 1):
    one of its two convex prisms crosses that wall's plane and touches the target along an
    edge, whichever way the L is cut, and the other lies behind the plane. The plans by
    prisms and by faces agree, and the oracle agrees with both. (The cut at ``clip`` above
    the plane is checked by the linear programme above.)"""
    ell = [(0.0, 0.0), (4.0, 0.0), (4.0, 1.0), (1.0, 1.0), (1.0, 3.0), (0.0, 3.0)]
    part = mesh_part(prism(ell, 0.0, 2.0), "ell")
    found = right_prism(part, 1e-9)
    assert found is not None and len(found.pieces) == 2
    wall = next(f for f in part.faces if f.normal[axis] > 0.99 and abs(f.offset - 1.0) < 1e-12)
    target = planner.Target.from_face(part, wall.id)
    ws = planner.Workspace(np.array([-2.0, -2.0, -2.0]), np.array([6.0, 6.0, 4.0]))
    with prisms("always"):
        plan = planner.plan_visibility(part, target, ws)
    with prisms("never"):
        ref = planner.plan_visibility(part, target, ws)
    assert plan.stats["face_selection"] == {"ell": "prisms"}
    label = f"L extrusion, target on the wall facing {'xy'[axis]}"
    rng = np.random.default_rng(7 + axis)
    check_plan_against_oracle(plan, [target.polygon], target.normal, np.asarray(part.mesh.triangles),
                              [part.mesh], label, rng)
    assert_same_plan(plan, ref, label, rng)
    assert 0.01 * ws.volume < plan.visible_volume < 0.9 * ws.volume


@pytest.mark.parametrize("holes", [0, 1])
def test_the_121_hole_plate_held_over_a_target_is_planned_by_prisms(holes):
    """The benchmark's plate (``benchmarks/bench_plates.py``), the workspace reaching beside
    and below it: the prisms are the cheaper set by default and give the volume of the plan
    by faces; with a hole in the target (planned as a whole) too."""
    part = planner.load_part(scenes.perforated_plate(11), name="plate121")
    target, ws = scenes.held_over_target(part, reach=0.3)
    if holes:
        c = target.centroid
        hole = c + 0.4 * (target.polygon - c)
        target = planner.Target.from_polygon(target.polygon, holes=[hole[::-1]])
    plan = planner.plan_visibility(part, target, ws)
    assert plan.stats["face_selection"] == {"plate121": "prisms"}
    assert plan.stats["target_whole"] == bool(holes)
    with prisms("never"):
        ref = planner.plan_visibility(part, target, ws)
    assert plan.stats["convex_regions"] < ref.stats["convex_regions"]
    rng = np.random.default_rng(11 + holes)
    assert_same_plan(plan, ref, "plate121", rng)
    check_plan_against_oracle(plan, [target.polygon, *target.holes], target.normal,
                              np.asarray(part.mesh.triangles), [part.mesh], "plate121", rng)
