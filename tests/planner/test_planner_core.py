"""Unit tests of the planner core: intake formats, planar faces, targets, convex regions.

The convex regions are checked against a linear-programming test of the definition
(``conv({p} ∪ T) ∩ B ≠ ∅``), which shares no code with ``planner.convex``.
"""

from __future__ import annotations

import io
import json
import struct
from pathlib import Path

import manifold3d
import numpy as np
import pytest
import trimesh
from scipy.optimize import linprog

import planner
from planner import exchange, scenes
from planner.convex import occluded_halfspaces, viewing_halfspaces
from planner.errors import PartError, TargetError, WorkspaceError
from tests import MESH_DIR, assert_valid_gltf_file, oracle
from tests.planner.helpers import step_part


def _plate_with_hole() -> trimesh.Trimesh:
    plate = manifold3d.Manifold.cube([10.0, 10.0, 1.0])
    hole = manifold3d.Manifold.cube([2.0, 2.0, 3.0]).translate([4.0, 4.0, -1.0])
    m = (plate - hole).to_mesh64()
    return trimesh.Trimesh(np.asarray(m.vert_properties)[:, :3], np.asarray(m.tri_verts, dtype=np.int64))


# --- intake ---------------------------------------------------------------------------

@pytest.mark.parametrize("fmt", ["stl", "obj", "ply", "off", "glb", "3mf"])
def test_every_format_loads_the_same_faces(fmt: str) -> None:
    mesh = scenes.figure9_mesh()
    data = trimesh.Trimesh(mesh.vertices, mesh.faces).export(file_type=fmt)
    if isinstance(data, str):
        data = data.encode()
    part = planner.load_part(data, file_type=fmt)
    ref = planner.load_part(mesh)
    assert len(part.mesh.faces) == len(ref.mesh.faces)
    assert len(part.faces) == len(ref.faces)
    assert part.watertight
    # STL stores float32 coordinates: areas agree to float32 precision
    assert np.allclose(sorted(f.area for f in part.faces), sorted(f.area for f in ref.faces), rtol=1e-6)


def test_step_loads_through_cascadio_with_units() -> None:
    part = planner.load_part(MESH_DIR / "featuretype.STEP")
    assert len(part.mesh.faces) > 1000
    assert part.units in ("m", "meters", "meter")
    assert len(part.faces) > 10


def test_duplicate_vertices_are_merged() -> None:
    box = trimesh.creation.box()
    soup = trimesh.Trimesh(box.triangles.reshape(-1, 3), np.arange(36).reshape(-1, 3), process=False)
    assert not soup.is_watertight
    part = planner.load_part(soup)
    assert len(part.mesh.vertices) == 8
    assert part.watertight


def test_unknown_format_and_missing_file_are_typed_errors(tmp_path: Path) -> None:
    with pytest.raises(PartError) as e:
        planner.load_part(b"solid x\nendsolid x\n", file_type="dwg")
    assert e.value.kind == "unsupported_format"
    with pytest.raises(PartError) as e:
        planner.load_part(tmp_path / "nope.stl")
    assert e.value.kind == "unreadable"
    with pytest.raises(PartError) as e:
        planner.load_part(b"\x00\x01garbage", file_type=None)
    assert e.value.kind == "unsupported_format"


# --- faces ----------------------------------------------------------------------------

def test_cube_has_six_square_faces() -> None:
    part = planner.load_part(trimesh.creation.box(extents=(2.0, 2.0, 2.0)))
    assert len(part.faces) == 6
    for f in part.faces:
        assert f.area == pytest.approx(4.0)
        assert len(f.loops) == 1 and len(f.loops[0]) == 4
        assert np.isclose(np.abs(f.normal).max(), 1.0)
        # outer loop counter-clockwise seen from the front: Newell normal along the face normal
        assert planner.polygon.newell_normal(f.loops[0]) @ f.normal > 0


def test_face_with_hole_has_two_loops_and_stable_ids() -> None:
    mesh = _plate_with_hole()
    part = planner.load_part(mesh)
    top = [f for f in part.faces if f.normal[2] > 0.99]
    assert len(top) == 1
    f = top[0]
    assert len(f.loops) == 2
    assert f.area == pytest.approx(100.0 - 4.0)
    assert planner.polygon.newell_normal(f.loops[1]) @ f.normal < 0  # hole runs clockwise
    again = planner.load_part(mesh.copy())
    assert [g.id for g in again.faces] == [g.id for g in part.faces]
    assert all(np.allclose(a.centroid, b.centroid) for a, b in zip(part.faces, again.faces))


@pytest.mark.parametrize("name", ["fixed_top.ply", "featuretype.STEP", "ADIS16480.STL", "1002_tray_bottom.STL"])
def test_face_loops_are_the_edges_their_triangles_use_once(name: str) -> None:
    """Every face's loops run along exactly the edges that one of its triangles uses and no
    other of them does, each once and in the triangles' direction (counted face by face here,
    with a Counter: no code shared with ``planner.part``'s one sort of all edges)."""
    from collections import Counter

    part = planner.load_part(MESH_DIR / name)
    v = np.asarray(part.mesh.vertices)
    f = np.asarray(part.mesh.faces)
    index = {tuple(p): i for i, p in enumerate(v.tolist())}
    multi = 0
    for face in part.faces:
        tri = f[face.triangles]
        undirected = Counter(frozenset(e) for t in tri.tolist() for e in ((t[0], t[1]), (t[1], t[2]), (t[2], t[0])))
        want = sorted((a, b) for t in tri.tolist() for a, b in ((t[0], t[1]), (t[1], t[2]), (t[2], t[0]))
                      if undirected[frozenset((a, b))] == 1)
        got = []
        for loop in face.loops:
            ids = [index[tuple(p)] for p in loop.tolist()]
            got.extend(zip(ids, ids[1:] + ids[:1]))
        assert sorted(got) == want, face.id
        multi += len(tri) > 1
    assert multi > 100  # the meshes have many faces of several triangles


@pytest.mark.parametrize("name, rank", [("octagonal_pocket.stl", 0), ("ADIS16480.STL", 2), ("idler_riser.STL", 2)])
def test_culled_faces_are_hidden_from_every_target_point(name: str, rank: int, monkeypatch: pytest.MonkeyPatch) -> None:
    """``faces.cull_hidden`` drops only faces that no target point sees: from each vertex
    of a dropped face every segment to the oracle's target samples hits another triangle of
    the part (``tests/oracle.py``, its own ray test); and its blocked arithmetic (a few
    (vertex, row) pairs at a time, as a whole face's large blockers need) drops the same
    faces as one block."""
    from planner import faces as faces_mod
    from tests import oracle

    part = planner.load_part(MESH_DIR / name)
    v = np.asarray(part.mesh.vertices)
    f = np.asarray(part.mesh.faces)
    ext = float(np.ptp(part.bounds, axis=0).max())
    face = sorted((g for g in part.faces if ((v - g.centroid) @ g.normal > 1e-3 * ext).mean() >= 0.01),
                  key=lambda g: -g.area)[rank]  # a recessed face
    frame = planner.polygon.plane_frame(face.normal, face.centroid)
    c2 = frame.to_2d(face.centroid[None])[0]
    tri = c2 + 0.02 * ext * np.array([[np.cos(a), np.sin(a)] for a in (0.3, 2.4, 4.5)])
    target = planner.Target.from_polygon(frame.to_3d(tri))
    tol, clip = 1e-9 * part.scale, 1e-7 * part.scale
    jobs = faces_mod.face_jobs(part, faces_mod.select_faces(part, target, tol, clip)["front-facing"], target, clip)
    kept, dropped = faces_mod.cull_hidden(jobs, target, tol, None)
    assert dropped > 20
    monkeypatch.setattr(faces_mod, "CULL_BLOCK", 7)
    assert [id(j) for j in faces_mod.cull_hidden(jobs, target, tol, None)[0]] == [id(j) for j in kept]
    samples = oracle.target_samples(target.polygon, [])
    kept_ids = {id(k) for k in kept}
    gone = [j for j in jobs if id(j) not in kept_ids]
    for job in gone[:: max(1, len(gone) // 30)]:  # about 30 of them
        own = np.concatenate([part.faces[i].triangles for i in job.face_ids])
        for p in np.vstack([part.faces[i].loops[0] for i in job.face_ids]):
            vid = int(np.argmin(np.linalg.norm(v - p, axis=1)))
            others = ~np.isin(np.arange(len(f)), own) & ~(f == vid).any(axis=1)
            hit = oracle.segments_hit_triangles(p, samples, v[f[others]], end_eps=1e-9 * ext)
            assert hit.all(), (job.face_ids, p)


def test_the_largest_blockers_are_those_newell_names_in_their_order() -> None:
    """``faces._largest`` (the blockers ``cull_hidden`` tries) picks the pieces that sorting
    by Newell's area picks, in that order, equal areas in the pieces' order: on triangles
    and polygons of one size far from the origin (100,000 of their extents), with many
    equal areas (one triangle moved about), and fewer pieces than asked for."""
    from planner import faces as faces_mod
    from planner.polygon import newell_normal

    rng = np.random.default_rng(3)
    base = rng.normal(size=(3, 3))
    cands = []
    for k in range(3000):
        if k % 3 == 0:  # the same triangle in another place: equal areas but for rounding
            loop = base + rng.uniform(-1, 1, 3)
        elif k % 3 == 1:
            loop = rng.normal(size=(3, 3)) * rng.uniform(0.2, 1.2)
        else:  # a planar polygon
            a = np.sort(rng.uniform(0, 2 * np.pi, int(rng.integers(4, 9))))
            r = rng.uniform(0.2, 1.0)
            loop = np.column_stack([r * np.cos(a), r * np.sin(a), np.zeros(len(a))]) @ np.linalg.qr(rng.normal(size=(3, 3)))[0]
        cands.append((k, loop + 1e5 * np.array([1.0, -0.5, 0.25])))
    for n in (1, 24, 500, 4000):
        want = sorted(range(len(cands)), key=lambda i: -float(np.linalg.norm(newell_normal(cands[i][1]))))[:n]
        assert [k for k, _ in faces_mod._largest(cands, n)] == [cands[i][0] for i in want]


# --- targets --------------------------------------------------------------------------

def test_polygon_validation_errors() -> None:
    cases = {
        "too_few_vertices": [[0, 0, 0], [1, 0, 0]],
        "zero_area": [[0, 0, 0], [1, 0, 0], [2, 0, 0]],
        "non_planar": [[0, 0, 0], [1, 0, 0], [1, 1, 0.2], [0, 1, 0]],
        "self_intersecting": [[0, 0, 0], [1, 1, 0], [1, 0, 0], [0, 1, 0]],
        "bad_shape": [[0, 0], [1, 0], [1, 1]],
    }
    for kind, pts in cases.items():
        with pytest.raises(TargetError) as e:
            planner.Target.from_polygon(pts)
        assert e.value.kind == kind, (kind, str(e.value))
    with pytest.raises(TargetError) as e:
        planner.Target.from_polygon([[0, 0, 0], [4, 0, 0], [4, 4, 0], [0, 4, 0]],
                                    holes=[[[3, 3, 0], [5, 3, 0], [5, 5, 0]]])
    assert e.value.kind == "bad_hole"


def test_nonconvex_target_with_hole_is_split_into_convex_pieces() -> None:
    outer = [[0, 0, 0], [4, 0, 0], [4, 4, 0], [2, 4, 0], [2, 2, 0], [0, 2, 0]]  # an L
    hole = [[0.5, 0.5, 0], [1.5, 0.5, 0], [1.5, 1.5, 0], [0.5, 1.5, 0]]
    t = planner.Target.from_polygon(outer, holes=[hole])
    assert t.area == pytest.approx(12.0 - 1.0)
    assert np.allclose(t.normal, [0, 0, 1])
    total = 0.0
    for p in t.pieces:
        n = planner.polygon.newell_normal(p)
        assert n @ t.normal > 0
        frame = planner.polygon.plane_frame(t.normal, p[0])
        assert planner.polygon.is_convex_2d(frame.to_2d(p))
        total += 0.5 * np.linalg.norm(n)
    assert total == pytest.approx(11.0)


def test_unknown_face_is_refused() -> None:
    part = planner.load_part(trimesh.creation.box())
    with pytest.raises(TargetError) as e:
        planner.Target.from_face(part, 6)
    assert e.value.kind == "unknown_face"


def test_a_target_facing_into_the_part_is_refused() -> None:
    """A polygon wound backwards on a closed part's face (its front in the material, air
    behind it) has no viewpoint, and the front-facing faces would not block its sight
    lines, which never enter the solid: the planner refuses it and says to turn it. The
    same triangle the right way round plans, and on an open sheet it is not refused."""
    part = planner.load_part(trimesh.creation.box(extents=[4, 4, 2]))  # top face at z = 1
    tri = np.array([[-0.5, -0.5, 1.0], [0.5, -0.5, 1.0], [0.0, 0.5, 1.0]])  # counter-clockwise from above
    ws = planner.Workspace([-5, -5, -3], [5, 5, 5])
    plan = planner.plan_visibility(part, planner.Target.from_polygon(tri), ws)
    assert plan.contains(np.array([[0.0, 0.0, 4.0]])).all() and not plan.warnings
    # a rounding error below its face is on it
    low = planner.plan_visibility(part, planner.Target.from_polygon(tri - [0, 0, 1e-8]), ws)
    assert low.visible_volume == pytest.approx(plan.visible_volume, rel=1e-6)
    with pytest.raises(TargetError) as e:
        planner.plan_visibility(part, planner.Target.from_polygon(tri[::-1]), ws)
    assert e.value.kind == "faces_into_part"
    assert "counter-clockwise" in str(e.value) and "wound backwards" in str(e.value)
    sheet = trimesh.Trimesh([[-2, -2, 1], [2, -2, 1], [2, 2, 1], [-2, 2, 1]], [[0, 2, 1], [0, 3, 2]])
    assert not planner.load_part(sheet).watertight
    planner.plan_visibility(planner.load_part(sheet), planner.Target.from_polygon(tri[::-1]), ws)


@pytest.mark.parametrize("cover", ["inside the part", "a block on one corner", "a clamp part on one corner"])
def test_a_covered_target_plans_nothing_and_says_where(cover: str) -> None:
    """A target under or inside material (material both in front of it and behind it) is
    seen from nowhere: the plan is empty (the whole workspace in front of it occluded), its
    first warning names the part that covers it and a covered point, and no viewpoint above
    the target is counted. A block over one
    corner, none of the target's vertices or piece centroids under it, is found as well:
    before, the plan left a film over the target visible there."""
    box = trimesh.creation.box(extents=[4, 4, 2])
    tri = np.array([[-0.5, -0.5, 1.0], [0.5, -0.5, 1.0], [0.0, 0.5, 1.0]])
    corner = trimesh.creation.box(bounds=[[0.47, -0.6, 1.0], [0.6, -0.48, 1.3]])
    occluders: list[planner.Part] = []
    if cover == "inside the part":
        part, tri, who = planner.load_part(box), tri - [0, 0, 1], "part"
    elif cover == "a block on one corner":
        part, who = planner.load_part(trimesh.util.concatenate([box, corner])), "part"
    else:
        part, who = planner.load_part(box), "clamp"
        occluders = [planner.load_part(corner, name="clamp")]
    ws = planner.Workspace([-5, -5, -3], [5, 5, 5])
    plan = planner.plan_visibility(part, planner.Target.from_polygon(tri), ws, occluders=occluders)
    assert plan.visible_volume == 0.0
    # the whole workspace in front of the target is occluded
    assert plan.occluded_volume == pytest.approx(10 * 10 * (5 - tri[0, 2]), rel=1e-9)
    assert plan.warnings and f"under or inside the material of {who}" in plan.warnings[0], plan.warnings
    above = np.column_stack([np.random.default_rng(3).uniform(-4, 4, (200, 2)), np.full(200, 1.001)])
    assert not plan.contains(np.vstack([above, [[0.0, 0.0, 4.0]]])).any()


def test_a_workspace_behind_the_target_says_why_nothing_is_seen() -> None:
    """A workspace wholly behind the target's plane (or only a film of it in front) plans
    an empty region, and the plan's first warning says the workspace is the reason, not
    the part; a workspace in front of the target gets no such warning."""
    part = planner.load_part(trimesh.creation.box(extents=[4, 4, 2]))
    target = planner.Target.from_polygon([[-0.5, -0.5, 1.0], [0.5, -0.5, 1.0], [0.0, 0.5, 1.0]])
    for hi_z in (0.5, 1.0 + 1e-9):
        plan = planner.plan_visibility(part, target, planner.Workspace([-5, -5, -5], [5, 5, hi_z]))
        assert plan.visible_volume == 0.0
        assert plan.warnings and "workspace lies behind the target's plane" in plan.warnings[0], plan.warnings
    plan = planner.plan_visibility(part, target, planner.Workspace([-5, -5, 1.5], [5, 5, 5]))
    assert plan.visible_volume > 0 and not any("behind the target" in w for w in plan.warnings)


@pytest.mark.parametrize("width", [1e-5, 3e-5, 1e-4])
def test_a_narrow_target_beside_a_wall_is_seen_from_low_viewpoints(width: float) -> None:
    """A target ``width`` wide (1e-6 to 1e-5 of the workspace diagonal) on the floor of a
    step, beside the wall that rises at its edge, facing up: every viewpoint in front of the
    wall sees it, down to a few degrees above the floor, and every viewpoint behind the
    wall's top sees it through the wall's material, so not at all. The planner clips the
    wall just above the target's plane and counts the thin layer that the clip could open
    as occluded; that layer followed the workspace's size alone, so for a narrow target it
    rose at 15°, 5° and 1.5°, and hid all of these viewpoints for the narrowest target and
    some for the next (now 1.5°, 0.5° and 0.15°). The oracle
    (``tests/oracle.py``) must agree at every one of them."""
    part = step_part()
    w = width
    tri = np.array([[0.1 * w, -0.5 * w, 0.0], [1.1 * w, -0.5 * w, 0.0], [0.6 * w, 0.5 * w, 0.0]])
    ws = planner.Workspace([-3.0, -3.0, -2.0], [5.0, 3.0, 4.0])
    assert 0.5e-6 < w / ws.diagonal < 1e-5
    plan = planner.plan_visibility(part, planner.Target.from_polygon(tri), ws)
    rng = np.random.default_rng(7)
    # in front of the wall, 3.4° to 11° above the floor as seen from the target
    n = 200
    xy = np.column_stack([rng.uniform(1.0, 4.5, n), rng.uniform(-2.5, 2.5, n)])
    dist = np.linalg.norm(xy, axis=1)
    low = np.column_stack([xy, dist * np.tan(rng.uniform(0.06, 0.2, n))])
    # behind the wall's top: the sight lines pass through the wall
    behind = np.column_stack([rng.uniform(-2.5, -0.6, n), rng.uniform(-0.8, 0.8, n), rng.uniform(2.2, 3.0, n)])
    pts = np.vstack([low, behind])
    truth = oracle.sees_whole_target(pts, oracle.target_samples(tri), np.asarray(part.mesh.triangles),
                                     np.array([0.0, 0.0, 1.0]), tri[0], target_loops=[tri])
    assert truth[:n].all() and not truth[n:].any()
    got = plan.contains(pts)
    assert np.array_equal(got, truth), f"{np.count_nonzero(got != truth)} of {len(pts)} disagree"


@pytest.mark.parametrize("closed", [False, True])
def test_a_narrow_target_a_rounding_error_off_its_face_plans_as_on_it(closed: bool) -> None:
    """A target 1.4e-5 of the workspace diagonal wide, given 3e-8 and 7e-8 of the diagonal
    below the face it lies on (float32 coordinates round so), plans as on the face, on an
    open sheet and on a closed box: its clip height is lower than the old in-plane height
    (``planner.region.clip_height``), and its own face within that height is still no
    occluder (``planner.faces.own_faces``). Before, the sheet hid it from everywhere."""
    if closed:
        part = planner.load_part(trimesh.creation.box(bounds=[[0.0, -1.0, -1.0], [2.0, 1.0, 0.0]]))
    else:
        part = planner.load_part(trimesh.Trimesh([[0, -1, 0], [2, -1, 0], [2, 1, 0], [0, 1, 0]], [[0, 1, 2], [0, 2, 3]],
                                                 process=False))
    ws = planner.Workspace([-1.0, -2.0, -1.0], [3.0, 2.0, 3.0])
    w = 1e-4
    volumes = []
    for dz in (0.0, -2e-7, -5e-7):
        tri = np.array([[0.5, -0.5 * w, dz], [0.5 + w, -0.5 * w, dz], [0.5 + 0.5 * w, 0.5 * w, dz]])
        plan = planner.plan_visibility(part, planner.Target.from_polygon(tri), ws)
        assert plan.clip < 1e-7 * ws.diagonal
        volumes.append(plan.visible_volume)
    assert volumes[0] > 0.4 * ws.volume
    assert volumes[1:] == pytest.approx([volumes[0]] * 2, rel=1e-6)


def test_workspace_validation() -> None:
    with pytest.raises(WorkspaceError):
        planner.Workspace([0, 0, 0], [1, -1, 1])
    with pytest.raises(WorkspaceError):
        planner.Workspace([0, 0, float("nan")], [1, 1, 1])


# --- convex regions against the definition -------------------------------------------

def _hulls_intersect(a: np.ndarray, b: np.ndarray) -> bool:
    """Do conv(a) and conv(b) meet? LP: find λ, μ ≥ 0, Σλ = Σμ = 1, aᵀλ = bᵀμ."""
    na, nb = len(a), len(b)
    a_eq = np.zeros((5, na + nb))
    a_eq[:3, :na] = a.T
    a_eq[:3, na:] = -b.T
    a_eq[3, :na] = 1
    a_eq[4, na:] = 1
    res = linprog(np.zeros(na + nb), A_eq=a_eq, b_eq=[0, 0, 0, 1, 1], bounds=(0, None), method="highs")
    return res.status == 0


def _inside(rows: np.ndarray, p: np.ndarray, margin: float) -> np.ndarray:
    return (p @ rows[:, :3].T - rows[:, 3] <= -margin).all(axis=1)


def _outside(rows: np.ndarray, p: np.ndarray, margin: float) -> np.ndarray:
    return (p @ rows[:, :3].T - rows[:, 3] >= margin).any(axis=1)


@pytest.mark.parametrize("seed", range(6))
def test_occluded_halfspaces_match_the_definition(seed: int) -> None:
    rng = np.random.default_rng(seed)
    # convex target in z = 0, convex occluder tilted above it (sometimes dipping below)
    ang = np.sort(rng.uniform(0, 2 * np.pi, 5))
    target = np.column_stack([np.cos(ang), np.sin(ang), np.zeros(5)]) * rng.uniform(0.5, 1.5)
    ang_b = np.sort(rng.uniform(0, 2 * np.pi, 4))
    centre = rng.uniform([-1, -1, 0.3], [1, 1, 2.0])
    local = np.column_stack([np.cos(ang_b), np.sin(ang_b), np.zeros(4)]) * rng.uniform(0.3, 1.2)
    rot = trimesh.transformations.random_rotation_matrix(rng.random(3))[:3, :3]
    tilt = rot if seed % 2 else np.eye(3)
    occluder = centre + local @ tilt.T
    rows = occluded_halfspaces(occluder, target, np.array([0.0, 0.0, 1.0]), tol=1e-12, clip=1e-9)
    if rows is None:
        assert occluder[:, 2].max() <= 1e-9
        return
    pts = rng.uniform([-4, -4, 1e-3], [4, 4, 5], size=(400, 3))
    # and points between the target and the occluder, where a missing plane of B leaks
    pts = np.vstack([pts, rng.uniform([-1, -1, 1e-3], [1, 1, 0.3], size=(200, 3))])
    in_o = _inside(rows, pts, 1e-6)
    out_o = _outside(rows, pts, 1e-6)
    above = occluder[occluder[:, 2] > 0]
    for p, i, o in zip(pts, in_o, out_o):
        if not (i or o):
            continue
        # the occluder part in front of the target plane, as a convex set
        clipped = planner.convex.clip_polygon(occluder, np.array([0, 0, 1.0]), 1e-9)
        blocked = _hulls_intersect(np.vstack([p[None], target]), clipped) if len(clipped) >= 3 else False
        assert blocked == bool(i), (seed, p.tolist(), bool(i))
    assert len(above) > 0


@pytest.mark.parametrize("seed", range(4))
def test_viewing_halfspaces_match_the_definition(seed: int) -> None:
    rng = np.random.default_rng(100 + seed)
    ang = np.sort(rng.uniform(0, 2 * np.pi, 4))
    target = np.column_stack([np.cos(ang), np.sin(ang), np.zeros(4)]) * 0.8
    ang_h = np.sort(rng.uniform(0, 2 * np.pi, 6))
    hole = np.column_stack([np.cos(ang_h) * 1.2, np.sin(ang_h) * 1.2, np.full(6, 1.0)]) + [
        *rng.uniform(-0.5, 0.5, 2), 0.0]
    rows = viewing_halfspaces(hole, target, tol=1e-12)
    assert rows is not None
    pts = rng.uniform([-4, -4, 1.001], [4, 4, 6], size=(2000, 3))
    inside = _inside(rows, pts, 1e-6)
    outside = _outside(rows, pts, 1e-6)
    # definition: every sight line from p to a target vertex crosses z = 1 inside the hole
    hole_poly = trimesh.path.polygons.Polygon(hole[:, :2])
    from shapely.geometry import Point

    for p, i, o in zip(pts, inside, outside):
        if not (i or o):
            continue
        s = (1.0 - target[:, 2]) / (p[2] - target[:, 2])
        cross = target[:, :2] + s[:, None] * (p[:2] - target[:, :2])
        through = all(hole_poly.buffer(1e-9).contains(Point(c)) for c in cross)
        assert through == bool(i), (seed, p.tolist())
    assert inside.sum() > 0


# --- whole plans ----------------------------------------------------------------------

def test_figure9_has_one_component_per_hole() -> None:
    part, target, ws = scenes.figure9()
    plan = planner.plan_visibility(part, target, ws)
    assert len(plan.components) == 2
    assert plan.visible_region.is_watertight and plan.occluded_region.is_watertight
    # each component lies over its own hole: the small one over SH, the large one over LH
    (sx, sy), side = scenes.SMALL_HOLE
    lh = np.array(scenes.LARGE_HOLE)
    small = [c for c in plan.components if c.mesh.bounds[0][0] <= sx <= c.mesh.bounds[1][0]
             and c.mesh.bounds[0][1] <= sy <= c.mesh.bounds[1][1]]
    assert len(small) == 1
    big = [c for c in plan.components if c is not small[0]][0]
    assert big.mesh.bounds[0][0] <= lh[:, 0].mean() <= big.mesh.bounds[1][0]
    # volumes add up: visible + occluded = workspace box in front of the target
    box = np.prod(ws.hi - ws.lo)
    assert plan.visible_volume + plan.occluded_volume == pytest.approx(box, rel=1e-6)


def test_open_mesh_plans_with_a_warning() -> None:
    square = trimesh.Trimesh([[-1, -1, 1], [1, -1, 1], [1, 1, 1], [-1, 1, 1]], [[0, 1, 2], [0, 2, 3]])
    part = planner.load_part(square)
    assert not part.watertight
    target = planner.Target.from_polygon([[-0.2, -0.2, 0], [0.2, -0.2, 0], [0.2, 0.2, 0], [-0.2, 0.2, 0]])
    plan = planner.plan_visibility(part, target, planner.Workspace([-5, -5, -1], [5, 5, 5]))
    assert any("not watertight" in w for w in plan.warnings)
    above = plan.contains(np.array([[0.0, 0.0, 3.0], [0.0, 0.0, 0.5], [4.0, 0.0, 0.3]]))
    assert above.tolist() == [False, True, True]


def test_glb_export_is_valid_gltf_with_named_nodes(tmp_path: Path) -> None:
    part, target, ws = scenes.figure9()
    plan = planner.plan_visibility(part, target, ws)
    glb = exchange.plan_to_glb(plan)
    path = tmp_path / "plan.glb"
    path.write_bytes(glb)
    n = struct.unpack("<I", glb[12:16])[0]
    doc = json.loads(glb[20 : 20 + n])
    assert {x["name"] for x in doc["nodes"]} == {"part", "target", "visible_region", "occluded_region"}
    extras = doc["scenes"][0]["extras"]
    assert extras["conversion"]["metres_per_part_unit"] == pytest.approx(1e-3)
    assert len(extras["visplan"]["regions"]["visible"]["components"]) == 2
    # metres and Y-up: z from the part's base (0 mm) to the workspace top (260 mm) becomes y
    loaded = trimesh.load(io.BytesIO(glb), file_type="glb")
    assert np.ptp(loaded.bounds[:, 1]) == pytest.approx(0.26, rel=1e-6)
    assert_valid_gltf_file(path)
