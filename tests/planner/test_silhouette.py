"""Silhouette faces of closed solids (``planner.silhouette``) and the plans built on them.

The planner keeps only the silhouette faces of a closed solid and labels the cells they
leave open with an exact point test; these tests check the face rule, the point test and
the cells against the independent oracle (``tests/oracle.py``), on a synthetic toothed stud
and on a threaded stud cut from the real ``counter.unitsmm.STL``.
"""

from __future__ import annotations

import manifold3d as mf
import numpy as np
import pytest
import trimesh
from hypothesis import given, settings
from hypothesis import strategies as st

import planner
from planner import region as region_mod
from planner.faces import select_faces
from planner.region import CLIP_HEIGHT, PLANE_TOL
from planner.silhouette import face_classes, occluded_points, silhouette_faces, split_cells
from tests import MESH_DIR, oracle
from tests.planner.helpers import manifold_mesh, oracle_sees, real_part


@pytest.fixture(scope="module")
def ribbed():
    """A plate with a stud of sawtooth profile (ten frustums) hanging below it, the target
    on the plate's underside (facing down), the workspace below: the teeth cast shadows with
    umbra pockets."""
    plate = mf.Manifold.cube([80, 80, 5]).translate([-40, -40, 0])
    stud = mf.Manifold()
    for k in range(5):
        stud = (stud + mf.Manifold.cylinder(1.0, 3.0, 3.8, 64).translate([25, 0, -2.0 * k - 1.0])
                + mf.Manifold.cylinder(1.0, 3.8, 3.0, 64).translate([25, 0, -2.0 * k - 2.0]))
    part = planner.load_part(manifold_mesh(plate + stud, single=True))
    target = planner.Target.from_polygon([[-3, -3, 0], [-3, 3, 0], [3, 3, 0], [3, -3, 0]])
    ws = planner.Workspace([-60, -60, -40], [60, 60, 0])
    return part, target, ws


def _shadow_points(part, target, ws, n, seed):
    """Points aimed past the part's vertices below the target plane, plus uniform ones."""
    rng = np.random.default_rng(seed)
    v = np.asarray(part.mesh.vertices)
    v = v[(v - target.polygon[0]) @ target.normal > 1e-6]
    tc = target.centroid
    pick = v[rng.integers(0, len(v), n)]
    pts = tc + (pick - tc) * rng.uniform(1.0, 3.0, n)[:, None] + rng.normal(0, 0.5, (n, 3))
    pts = np.vstack([pts, rng.uniform(ws.lo, ws.hi, size=(n // 2, 3))])
    inside = ((pts > ws.lo) & (pts < ws.hi)).all(axis=1) & ((pts - tc) @ target.normal > 1e-3)
    return pts[inside]


def _assert_agrees(plan, part, target, ws, pts, margin):
    """No false-visible point at all, no disagreement farther than 1e-3 x the diagonal from
    the region's boundary, and a sample that straddles shadow and light (its visible
    fraction between ``margin`` and 1 - ``margin``)."""
    truth = oracle_sees(part, target, pts)
    got = plan.contains(pts)
    assert margin < truth.mean() < 1 - margin
    assert not np.any(got & ~truth), "false-visible points"
    far = np.abs(trimesh.proximity.signed_distance(plan.visible_region, pts)) > 1e-3 * ws.diagonal
    assert np.count_nonzero((got != truth) & far) == 0


def test_silhouette_faces_are_few_and_among_the_faces_in_front(ribbed):
    part, target, ws = ribbed
    tol, clip = PLANE_TOL * ws.diagonal, CLIP_HEIGHT * ws.diagonal
    options = select_faces(part, target, tol, clip)
    sil = {f.id for f in options["silhouette"]}
    front = {f.id for f in options["front-facing"]} | {f.id for f in options["back-facing"]}
    assert sil <= front
    # the stud's faces seen face-on or from behind from the whole target drop out
    assert len(sil) < 0.4 * len(options["front-facing"])
    direct = silhouette_faces(part, np.vstack(target.pieces), target.normal, target.offset, tol, clip)
    assert {f.id for f in direct} == sil


def test_silhouette_plan_agrees_with_the_oracle(ribbed):
    part, target, ws = ribbed
    plan = planner.plan_visibility(part, target, ws)
    assert plan.stats["face_selection"][part.name] == "silhouette"
    assert plan.stats["components_filled"] >= 1  # the umbra pockets behind the teeth
    assert plan.stats["cells_uncertain"] == 0
    _assert_agrees(plan, part, target, ws, _shadow_points(part, target, ws, 1500, seed=3), 0.05)
    assert plan.visible_region.is_watertight


def test_slabs_joined_with_the_solid_give_the_same_plan(ribbed, monkeypatch):
    """``SEAL_WITH_SOLID`` joins the silhouette faces' slabs with the part's solid before the
    regions' union instead of among the regions: the same occluded region, so the same
    visible volume to 1e-12 of itself (measured 2e-16; the slabs alone are 1e-9 of it, so
    a join that lost them fails), no unsure cell, and the oracle's answer; the branch is
    taken (slabs reach the union)."""
    part, target, ws = ribbed
    seen: list[int] = []
    inner = region_mod.subdivide.without_contained

    def spy(groups, tol, check=None):
        out = inner(groups, tol, check)
        seen.append(sum(n.seal for g in out for n in g))
        return out

    monkeypatch.setattr(region_mod.subdivide, "without_contained", spy)
    plans = {}
    for joined in (True, False):
        monkeypatch.setattr(region_mod, "SEAL_WITH_SOLID", joined)
        plans[joined] = planner.plan_visibility(part, target, ws)
        assert plans[joined].stats["face_selection"][part.name] == "silhouette"
        assert plans[joined].stats["cells_uncertain"] == 0
    assert seen and all(k > 0 for k in seen), seen
    a, b = plans[True].visible_volume, plans[False].visible_volume
    assert abs(a - b) <= 1e-12 * b, (a, b)
    _assert_agrees(plans[True], part, target, ws, _shadow_points(part, target, ws, 1500, seed=3), 0.05)


def test_occluded_points_matches_the_oracle(ribbed):
    part, target, ws = ribbed
    pts = _shadow_points(part, target, ws, 600, seed=5)
    clip = CLIP_HEIGHT * ws.diagonal
    got = occluded_points(pts, np.asarray(part.mesh.triangles), target.pieces, target.normal,
                          target.offset, clip)
    assert np.array_equal(got, ~oracle_sees(part, target, pts))


def test_split_cells_separates_solids_touching_along_an_edge():
    a = mf.Manifold.cube([1, 1, 1])
    b = mf.Manifold.cube([1, 1, 1]).translate([1, 1, 0])  # shares the edge x=y=1
    mesh = trimesh.util.concatenate([manifold_mesh(a, single=True), manifold_mesh(b, single=True)])
    cells = split_cells(mesh)
    assert len(cells) == 2
    assert sorted(round(c.volume, 9) for c in cells) == [1.0, 1.0]
    assert all(c.is_watertight for c in cells)


def _voxel_surface(occupied: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """The boundary of a set of unit voxels (nx, ny, nz) bool as outward-facing triangles
    on the grid's vertices, one vertex per grid point: where voxels touch only along an
    edge, four triangles share it."""
    nx, ny, nz = occupied.shape
    grid = np.indices((nx + 1, ny + 1, nz + 1)).reshape(3, -1).T.astype(np.float64)
    vid = np.arange(len(grid)).reshape(nx + 1, ny + 1, nz + 1)
    pad = np.pad(occupied, 1)
    faces = []
    for axis in range(3):
        for side in (0, 1):
            step = np.zeros(3, dtype=int)
            step[axis] = 1 if side else -1
            for i, j, k in zip(*np.nonzero(occupied)):
                if pad[i + 1 + step[0], j + 1 + step[1], k + 1 + step[2]]:
                    continue
                c = np.array([i, j, k])
                c[axis] += side
                u, w = np.eye(3, dtype=int)[(axis + 1) % 3], np.eye(3, dtype=int)[(axis + 2) % 3]
                quad = [vid[tuple(c)], vid[tuple(c + u)], vid[tuple(c + u + w)], vid[tuple(c + w)]]
                if not side:
                    quad = quad[::-1]
                faces += [[quad[0], quad[1], quad[2]], [quad[0], quad[2], quad[3]]]
    return grid, np.array(faces, dtype=np.int64)


#: non-empty sets of voxels in a 4 x 4 x 2 grid (two layers: no closed cavity)
VOXEL_SETS = st.lists(st.booleans(), min_size=32, max_size=32).filter(any).map(
    lambda bits: np.array(bits).reshape(4, 4, 2))


def _cluster_volumes(occupied: np.ndarray) -> list[int]:
    """The sizes of the face-connected clusters of ``occupied`` voxels (``scipy.ndimage``),
    sorted: the volumes the closed cells of its surface must have."""
    from scipy import ndimage

    labels, n = ndimage.label(occupied)
    return sorted(int((labels == i).sum()) for i in range(1, n + 1))


@settings(max_examples=40, derandomize=True, deadline=None, database=None)
@given(occupied=VOXEL_SETS)
def test_split_sheets_separates_voxels_that_touch_only_along_edges_or_corners(occupied):
    """Random voxel sets (4 x 4 x 2, so no closed cavity) meshed on shared grid vertices:
    after ``split_sheets`` every edge has exactly two triangles, and the pieces joined by
    shared vertices are the face-connected voxel clusters (``scipy.ndimage.label``), with
    their volumes; a wrong pairing around an edge joins two clusters."""
    from planner.sheets import split_sheets

    v, f = _voxel_surface(occupied)
    v2, f2 = split_sheets(v, f)
    assert np.array_equal(v2[f2], v[f])  # the same triangles, in order
    mesh = trimesh.Trimesh(v2, f2, process=False)
    assert mesh.is_watertight and mesh.is_winding_consistent
    pieces = mesh.split(only_watertight=False)
    assert sorted(round(float(p.volume), 9) for p in pieces) == _cluster_volumes(occupied)


@settings(max_examples=30, derandomize=True, deadline=None, database=None)
@given(occupied=VOXEL_SETS, seed=st.integers(0, 2**16))
def test_split_cells_gives_closed_cells_from_coincident_copies(occupied, seed):
    """The same voxel surfaces with every triangle on its own vertex copies, moved by 1e-11
    (less than the merge's rounding): ``split_cells`` merges them back, pairs the triangles
    where voxels meet along an edge, and gives closed cells, the face-connected clusters."""
    v, f = _voxel_surface(occupied)
    rng = np.random.default_rng(seed)
    soup = v[f].reshape(-1, 3) + rng.uniform(-1e-11, 1e-11, size=(3 * len(f), 3))
    cells = split_cells(trimesh.Trimesh(soup, np.arange(len(soup)).reshape(-1, 3), process=False))
    assert all(c.is_watertight and c.is_winding_consistent for c in cells)
    assert sorted(round(float(c.volume), 6) for c in cells) == _cluster_volumes(occupied)


@settings(max_examples=30, derandomize=True, deadline=None, database=None)
@given(occupied=VOXEL_SETS, seed=st.integers(0, 2**16))
def test_close_holes_fills_removed_triangles_the_same_way_round(occupied, seed):
    """Voxel surfaces less a few triangles that share no vertex: ``close_holes`` puts each
    back the way it ran (the surface closed and consistently oriented, its volume kept)."""
    from planner.sheets import close_holes

    v, f = _voxel_surface(occupied)
    rng = np.random.default_rng(seed)
    used: set[int] = set()
    gone = []
    for t in rng.permutation(len(f))[:8]:
        if used.isdisjoint(f[t].tolist()):
            gone.append(t)
            used.update(f[t].tolist())
    kept = np.delete(f, gone, axis=0)
    closed = close_holes(kept)
    assert np.array_equal(closed[:len(kept)], kept)
    assert len(closed) == len(f)
    # closed and consistently oriented: each directed edge is matched by one running back
    # (where voxels meet along an edge, four triangles share it)
    run = np.stack([closed.ravel(), closed[:, [1, 2, 0]].ravel()], axis=1)
    assert sorted(map(tuple, run.tolist())) == sorted(map(tuple, run[:, ::-1].tolist()))
    assert abs(trimesh.Trimesh(v, closed, process=False).volume - occupied.sum()) <= 1e-9


@pytest.fixture(scope="module")
def counter_stud():
    """One threaded stud of the real counter (with 1 mm of its plate), the 10 mm target on
    the underside floor that the benchmark uses, the default workspace of the whole part."""
    from shapely.geometry import Polygon

    from planner.polygon import plane_frame

    part = planner.load_part(MESH_DIR / "counter.unitsmm.STL")
    floor = max((f for f in part.faces if f.normal[2] < -0.999), key=lambda f: f.area)
    fr = plane_frame(floor.normal, floor.centroid)
    poly = Polygon(fr.to_2d(floor.loops[0]), [fr.to_2d(h) for h in floor.loops[1:]])
    c = np.array(poly.centroid.coords[0])
    target = planner.Target.from_polygon(fr.to_3d(np.array([[-5, -5], [5, -5], [5, 5], [-5, 5]], float) + c))
    m = part.mesh
    solid = mf.Manifold(mf.Mesh64(vert_properties=np.array(m.vertices, dtype=np.float64),
                                  tri_verts=np.array(m.faces, dtype=np.uint64)))
    z0 = float(floor.centroid[2])
    box = mf.Manifold.cube([40, 40, 20]).translate([40.9 - 20, 297.6 - 20, z0 - 17.0])
    stud = planner.load_part(manifold_mesh(solid ^ box, single=True))
    return stud, target, planner.Workspace.around(part)


def _stud_points(stud, target, ws):
    pts = _shadow_points(stud, target, ws, 900, seed=11)
    return pts[np.linalg.norm(pts - target.centroid, axis=1) < 400]


def test_counter_stud_plan_has_no_false_visible_point(counter_stud):
    stud, target, ws = counter_stud
    plan = planner.plan_visibility(stud, target, ws)
    assert plan.stats["face_selection"][stud.name] == "silhouette"
    assert plan.stats["occluding_faces"] < 0.5 * len(stud.faces)
    assert plan.stats["cells_uncertain"] == 0
    _assert_agrees(plan, stud, target, ws, _stud_points(stud, target, ws), 0.02)


def test_cells_joined_by_rounding_are_caught_and_counted_occluded(counter_stud, monkeypatch):
    """Without the slabs around silhouette faces this stud's umbra pocket is joined to the
    visible cell by rounding; the probes just inside the cell's boundary find occluded
    points, so the cell counts as occluded (conservative) and a warning says so."""
    stud, target, ws = counter_stud
    monkeypatch.setattr(region_mod, "SEAL", 0.0)
    plan = planner.plan_visibility(stud, target, ws)
    pts = _stud_points(stud, target, ws)
    got = plan.contains(pts)
    assert not np.any(got & ~oracle_sees(stud, target, pts))
    assert any("could not be labelled" in w for w in plan.warnings)
    assert plan.stats["cells_uncertain"] >= 1 and plan.stats["components_filled"] >= 1


def test_a_lone_box_over_a_wider_target_is_labelled_not_replanned(monkeypatch: pytest.MonkeyPatch) -> None:
    """A lone box over a wider target (a case the random scenes found; planned by its
    silhouette faces, not as the one convex prism it is, ``region.PRISMS``): its silhouette
    faces once left the umbra pocket joined to the visible cell along the slabs' corners
    (their vertices were found by intersecting the slabs' planes), and the refinement
    split it off (``planner.cells``; that path is forced in
    ``tests/planner/test_cell_refinement.py``). Now the slabs keep their hulls' own vertices
    (``planner.csg.hull_node``); either way: no re-planning with the front/back-facing
    faces, no unsure cell, and the oracle agrees."""
    xy = np.array([[0.01330604439758689, -0.15989208862618362], [-0.15334316995143724, -0.047205964157069666],
                   [0.15334316995143724, 0.047205964157069666], [-0.01330604439758689, 0.15989208862618362]])
    verts = np.array([[x, y, z] for x, y in xy for z in (0.3994140625, 0.6005859375)])
    box = trimesh.Trimesh(verts, trimesh.creation.box().faces, process=False)
    assert box.is_watertight and box.volume > 0
    hexagon = [[0.7505403420752221, 0, 0], [0.3241716359186455, 0.5614817437838139, 0],
               [-0.19491155013722342, 0.3375967078196797, 0], [-0.6297657783299941, 7.712406446443689e-17, 0],
               [-0.19491155013722367, -0.3375967078196796, 0], [0.31625701648734283, -0.5477732208062258, 0]]
    target = planner.Target.from_polygon(hexagon)
    ws = planner.Workspace([-1.6297657783299941, -1.5477732208062258, -1.0], [1.7505403420752221, 1.5614817437838138, 1.6005859375])
    part = planner.load_part(box)
    monkeypatch.setattr(region_mod, "PRISMS", "never")
    plan = planner.plan_visibility(part, target, ws)
    assert plan.stats["face_selection"][part.name] == "silhouette"
    assert plan.stats["silhouette_fallback"] == 0 and plan.stats["cells_uncertain"] == 0
    assert not any("made again" in w or "could not be labelled" in w for w in plan.warnings)
    rng = np.random.default_rng(2)
    pts = rng.uniform(ws.lo, ws.hi, size=(3000, 3))
    pts = pts[(pts[:, 2] > 1e-3) & (oracle.winding_number(verts, np.asarray(box.faces), pts) < 0.5)]
    _assert_agrees(plan, part, target, ws, pts, 1e-3)


@settings(max_examples=12, derandomize=True, deadline=None, database=None)
@given(name=st.sampled_from(["angle_block.STL", "fixed_top.ply", "octagonal_pocket.stl", "idler_riser.STL"]),
       seed=st.integers(0, 2**16))
def test_nearest_hits_matches_trimesh_ray_casting(name: str, seed: int) -> None:
    """``nearest_hits`` (every triangle projected along the ray, then tested exactly) against
    trimesh's ray casting through its spatial index (other code): from the centres of random
    triangles of a real part inward, as the cells' probes go, and from random points in
    random directions; the nearest crossing farther than a hair, the ray's own triangle left
    out, agrees to 1e-9 of the part's size, and rays that cross nothing agree too."""
    from planner.silhouette import nearest_hits

    mesh = trimesh.load(MESH_DIR / name, force="mesh", process=False)
    rng = np.random.default_rng(seed)
    own = rng.choice(len(mesh.faces), size=8, replace=False)
    origins = np.vstack([mesh.triangles_center[own],
                         rng.uniform(*mesh.bounds, size=(8, 3))])
    free = rng.normal(size=(8, 3))
    dirs = np.vstack([-mesh.face_normals[own], free / np.linalg.norm(free, axis=1, keepdims=True)])
    skip = np.concatenate([own, np.full(8, -1)])
    beyond = 1e-9 * mesh.scale
    got = nearest_hits(origins, dirs, np.asarray(mesh.triangles, dtype=np.float64), skip, beyond)
    caster = trimesh.ray.ray_triangle.RayMeshIntersector(mesh)
    with np.errstate(divide="ignore", invalid="ignore"):
        locs, rays, tris = caster.intersects_location(origins, dirs, multiple_hits=True)
    for r in range(len(origins)):
        sel = (rays == r) & (tris != skip[r])
        t = ((locs[sel] - origins[r]) @ dirs[r])
        t = t[t > beyond]
        want = t.min() if len(t) else np.inf
        assert got[r] == pytest.approx(want, abs=1e-9 * mesh.scale), (r, got[r], want)


def test_interior_points_lie_inside_their_cell() -> None:
    """The cells' probe points (``interior_points``) of real parts are inside the part by the
    oracle's winding number: three deep ones and twelve just inside boundary triangles."""
    from planner.silhouette import interior_points

    for name in ("angle_block.STL", "octagonal_pocket.stl", "idler_riser.STL"):
        mesh = trimesh.load(MESH_DIR / name, force="mesh")
        pts = interior_points(mesh, probes=12, depth=1e-3 * mesh.scale, seed=1)
        assert len(pts) == 15, name
        assert oracle.inside_mesh(mesh, pts).all(), name


def test_nearest_hits_of_a_zero_direction_is_none() -> None:
    """The inward normal of a collapsed triangle is zero: its ray meets nothing (no point is
    made from it), without a warning; the other rays are unaffected."""
    import warnings

    from planner.silhouette import nearest_hits

    box = trimesh.creation.box(extents=(2.0, 2.0, 2.0))
    with warnings.catch_warnings():
        warnings.simplefilter("error")
        got = nearest_hits(np.zeros((2, 3)), np.array([[0.0, 0.0, 0.0], [0.0, 0.0, 1.0]]),
                           np.asarray(box.triangles, dtype=np.float64), np.array([-1, -1]), 1e-9)
    assert got[0] == np.inf and got[1] == pytest.approx(1.0)


def _triangle_on_face(part: planner.Part, rank: int, size: float, up: bool) -> tuple[planner.part.Face, np.ndarray]:
    """The ``rank``-th largest face of ``part`` and a triangle (3, 3) on it, ``size`` × the
    face's root area across, counter-clockwise seen along the face's normal (``up``) or
    against it."""
    face = sorted(part.faces, key=lambda f: (-f.area, f.id))[rank]
    frame = planner.polygon.plane_frame(face.normal if up else -face.normal, face.centroid)
    r = size * np.sqrt(face.area)
    return face, frame.to_3d(r * np.array([[1.0, 0.0], [-0.5, 0.8], [-0.5, -0.8]]))


@settings(max_examples=16, derandomize=True, deadline=None, database=None)
@given(name=st.sampled_from(["ADIS16480.STL", "fandisk.obj", "idler_riser.STL", "busted.STL", "round.stl",
                             "featuretype.STL"]),
       rank=st.integers(0, 5), size=st.floats(0.01, 0.3), up=st.booleans())
def test_selected_faces_are_those_the_rule_names(name: str, rank: int, size: float, up: bool) -> None:
    """``select_faces``' front- and back-facing sets (worked out for every face at once) are
    the faces its docstring names, tested here face by face: those reaching more than
    ``clip`` in front of the target plane, with some target vertex more than ``tol`` in
    front of (behind) the face's plane. A triangle target on one of a real part's largest
    faces, ``size`` × the face's root area across, facing out of the face or (``up``
    False) into it."""
    part = real_part(name)
    _, corners = _triangle_on_face(part, rank, size, up)
    target = planner.Target.from_polygon(corners)
    diag = float(np.linalg.norm(np.ptp(part.bounds, axis=0)))
    tol, clip = PLANE_TOL * diag, CLIP_HEIGHT * diag
    got = select_faces(part, target, tol, clip, silhouette=False)
    v, f = np.asarray(part.mesh.vertices), np.asarray(part.mesh.faces)
    tv = np.vstack(target.pieces)
    front, back, every = [], [], []
    for fc in part.faces:
        if (v[f[fc.triangles]] @ target.normal - target.offset).max() <= clip:
            continue
        every.append(fc.id)
        s = (tv - fc.centroid) @ fc.normal
        if s.max() > tol:
            front.append(fc.id)
        if s.min() < -tol:
            back.append(fc.id)
    want = {"front-facing": front, "back-facing": back} if part.watertight else {"all": every}
    assert {k: [fc.id for fc in fs] for k, fs in got.items()} == want


@settings(max_examples=12, derandomize=True, deadline=None, database=None)
@given(name=st.sampled_from(["ADIS16480.STL", "fandisk.obj", "round.stl", "featuretype.STL"]),
       rank=st.integers(0, 5), size=st.floats(0.01, 0.3), up=st.booleans())
def test_face_classes_are_those_of_each_face(name: str, rank: int, size: float, up: bool) -> None:
    """``face_classes`` (every face at once, from the part's cached normal and offset
    arrays) gives each face the class its docstring names, tested face by face from the
    face's own normal and centroid: 1 with every target vertex more than ``tol`` in front of
    the face's plane, -1 with every one more than ``tol`` behind it, 0 otherwise. Targets as
    in the test above; the face they lie on is class 0; the same classes when the faces are
    taken two at a time."""
    part = real_part(name)
    face, tv = _triangle_on_face(part, rank, size, up)
    tol = PLANE_TOL * float(np.linalg.norm(np.ptp(part.bounds, axis=0)))
    got = face_classes(part, tv, tol)
    with pytest.MonkeyPatch.context() as m:  # blocks of two faces: every seam of the blocks
        m.setattr(planner.part, "SIDES_BLOCK", 7)
        assert face_classes(part, tv, tol).tolist() == got.tolist()
    want = []
    for fc in part.faces:
        s = (tv - fc.centroid) @ fc.normal
        want.append(1 if s.min() > tol else -1 if s.max() < -tol else 0)
    assert got.tolist() == want
    assert got[face.id] == 0


def test_a_silhouette_set_whose_pieces_cost_more_is_not_decomposed(monkeypatch) -> None:
    """The 121-hole plate held over its target: its silhouette set (the two holed faces and
    the holes' walls, 242 faces) needs at least 968 convex pieces by ``pieces_lower_bound``
    (it gets 976), more than the back-facing trees' 576 regions, so ``_select_jobs`` does not decompose it (no
    ``"pieces"`` face jobs); the choice and the jobs are those made when every set is
    decomposed (the bound taken as 0)."""
    from planner import faces as faces_mod
    from planner import scenes
    from planner.occlusion import PlanContext

    part = planner.load_part(scenes.perforated_plate(11), name="plate121")
    target, ws = scenes.held_over_target(part, reach=0.3)
    diag = ws.diagonal
    front = np.vstack([region_mod.box_halfspaces(ws.lo, ws.hi),
                       np.concatenate([-target.normal, [-target.offset]])])
    ctx = PlanContext.of(target, front, PLANE_TOL * diag, CLIP_HEIGHT * diag, None)
    made: list[str] = []
    real_jobs = region_mod.face_jobs

    def spy(p, fs, tg, clip, decomposition="trees", check=None):
        made.append(decomposition)
        return real_jobs(p, fs, tg, clip, decomposition, check=check)

    monkeypatch.setattr(region_mod, "face_jobs", spy)

    def select() -> tuple[dict[str, str], list[list[int]]]:
        sel = region_mod._select_jobs(ctx, [part], silhouette=True, decomposition="trees",
                                      seal=region_mod.SEAL * diag)
        return sel.selection, [j.face_ids for j in sel.jobs]

    bounded = select()
    assert "pieces" not in made and bounded[0] == {"plate121": "back-facing"}, made
    assert faces_mod.pieces_lower_bound(silhouette_faces(
        part, np.vstack(target.pieces), target.normal, target.offset, ctx.tol, ctx.clip)) == 968
    made.clear()
    monkeypatch.setattr(region_mod, "pieces_lower_bound", lambda fs, stop=None: 0)
    assert select() == bounded and "pieces" in made
