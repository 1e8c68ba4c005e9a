"""A plan does not depend on the part's units, on where the part stands, or on which way
its file winds the triangles.

The same scene (a real part, a small triangle target inside one of its recessed faces, a
workspace box around the part) is scaled by ``s`` (the part in metres, in inches, in
thousandths of a millimetre), turned by a rotation of the cube's symmetry group (so the
workspace box stays an axis-aligned box) and moved by up to its extent. The moved plan
must have the visible volume ``s³`` × the first one's, to 1e-9 of the workspace's volume,
and give the same answer as the first plan at the moved viewpoints farther than 1e-3 × the
workspace diagonal from the first plan's region boundary; so must the same scene 100 and
10,000 extents from the origin. Every tolerance of the planner is
relative to the part or the workspace; one that is not shows here (the silhouette cells'
vertex merging once was 1e-8 part units: ``fandisk.obj`` at ``s = 1e-3`` planned a volume
5e-7 of itself off).

The same closed mesh wound inside out, or with every seventh triangle turned, is the same
part: same plan, and no viewpoint inside its material.
"""

from __future__ import annotations

import itertools

import manifold3d
import numpy as np
import pytest
import trimesh

import planner
from tests import MESH_DIR, oracle
from tests.planner.helpers import recessed_faces, triangle_in_face

#: (mesh, rank of the recessed face): plans by the silhouette faces (fandisk, idler_riser),
#: the back-facing faces (octagonal_pocket) and the front-facing ones (fixed_top)
CASES = [("fandisk.obj", 2), ("idler_riser.STL", 1), ("octagonal_pocket.stl", 0), ("fixed_top.ply", 0)]
SCALES = [1e-3, 25.4, 1e3]
#: the 24 proper rotations that map the axes onto the axes (signed permutation matrices)
ROTATIONS = [np.eye(3)[list(p)] * np.array(sg)[:, None]
             for p in itertools.permutations(range(3)) for sg in itertools.product((1, -1), repeat=3)
             if np.linalg.det(np.eye(3)[list(p)] * np.array(sg)[:, None]) > 0]
VOLUME_REL = 1e-9
FAR_REL = 1e-3

_BASE: dict[tuple[str, int], tuple] = {}


def _scene(mesh: trimesh.Trimesh, rank: int) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """The target triangle (3, 3) in the ``rank``-th largest recessed face
    (``tests.planner.helpers.recessed_faces``) and the workspace box."""
    part = planner.load_part(mesh.copy())
    ext = float(np.ptp(part.bounds, axis=0).max())
    tri = triangle_in_face(recessed_faces(part)[rank], ext, 0.3)
    b, e = part.bounds, np.ptp(part.bounds, axis=0)
    return tri, b[0] - 0.7 * e, b[1] + 0.9 * e


def _plan(mesh: trimesh.Trimesh, tri: np.ndarray, lo: np.ndarray, hi: np.ndarray) -> planner.Plan:
    return planner.plan_visibility(planner.load_part(mesh), planner.Target.from_polygon(tri),
                                   planner.Workspace(lo, hi), max_regions=10**7)


def _base(name: str, rank: int) -> tuple:
    """The scene as the file has it: its mesh, target, box, plan, viewpoints (300, 3) and
    the plan's answers there, and which of them lie far from its boundary."""
    if (name, rank) not in _BASE:
        mesh = trimesh.load(MESH_DIR / name, force="mesh", process=False)
        tri, lo, hi = _scene(mesh, rank)
        plan = _plan(mesh.copy(), tri, lo, hi)
        pts = np.random.default_rng(rank).uniform(lo, hi, size=(300, 3))
        dist = np.full(len(pts), np.inf)
        for region in (plan.visible_region, plan.occluded_region):
            if len(region.faces):
                dist = np.minimum(dist, np.abs(trimesh.proximity.signed_distance(region, pts)))
        _BASE[name, rank] = (mesh, tri, lo, hi, plan, pts, plan.contains(pts), dist > FAR_REL * plan.workspace.diagonal)
    return _BASE[name, rank]


@pytest.mark.parametrize("scale", SCALES)
@pytest.mark.parametrize("name,rank", CASES)
def test_a_scaled_turned_and_moved_scene_plans_the_same_region(name: str, rank: int, scale: float) -> None:
    mesh, tri, lo, hi, plan, pts, seen, far = _base(name, rank)
    rng = np.random.default_rng(int(scale * 1000) + rank)
    rot = ROTATIONS[int(rng.integers(len(ROTATIONS)))]
    # a shift of up to an extent: farther off, manifold3d's tolerance (relative to the
    # coordinates, not the part) moves the booleans' slivers by more (10 extents: 2e-8 of the
    # visible volume of the idler riser's silhouette plan)
    shift = rng.uniform(-1, 1, 3) * float(np.ptp(mesh.vertices, axis=0).max()) * scale

    def move(x: np.ndarray) -> np.ndarray:
        return (scale * np.asarray(x, dtype=np.float64)) @ rot.T + shift

    moved = mesh.copy()
    moved.vertices = move(mesh.vertices)
    corners = move(np.array(list(itertools.product(*zip(lo, hi)))))
    got = _plan(moved, move(tri), corners.min(axis=0), corners.max(axis=0))
    label = f"{name} face rank {rank}, scale {scale}, rotation {rot.tolist()}, shift {shift.tolist()}"
    assert got.stats["cells_uncertain"] == 0, label
    assert got.workspace.volume == pytest.approx(plan.workspace.volume * scale**3, rel=1e-12)
    assert abs(got.visible_volume - plan.visible_volume * scale**3) <= VOLUME_REL * got.workspace.volume, (
        f"{label}: visible volume {got.visible_volume / scale**3!r} / s³ against {plan.visible_volume!r}")
    assert 0 < seen.sum() < len(seen), f"{label}: the base plan sees all or none of its viewpoints"
    assert np.array_equal(got.contains(move(pts))[far], seen[far]), label


@pytest.mark.parametrize("extents", [100.0, 1e4])
@pytest.mark.parametrize("name,rank", CASES)
def test_a_scene_far_from_the_origin_plans_as_near_it(name: str, rank: int, extents: float) -> None:
    """The same scene turned and moved ``extents`` × the part's extent away from the origin
    (a part placed in a robot cell's or an assembly's frame) plans the same region by the
    same face set, within the same tolerances; its components and meshes come back where
    the part is. Before plans were made in a frame centred on the workspace, manifold3d's
    tolerance (relative to the coordinates) made the silhouette plans refine their cells at
    100 extents and fall back to the front-facing faces or fail at 1,000."""
    mesh, tri, lo, hi, plan, pts, seen, far = _base(name, rank)
    rng = np.random.default_rng(int(extents) + rank)
    rot = ROTATIONS[int(rng.integers(len(ROTATIONS)))]
    way = rng.normal(size=3)
    shift = extents * float(np.ptp(mesh.vertices, axis=0).max()) * way / np.linalg.norm(way)

    def move(x: np.ndarray) -> np.ndarray:
        return np.asarray(x, dtype=np.float64) @ rot.T + shift

    moved = mesh.copy()
    moved.vertices = move(mesh.vertices)
    corners = move(np.array(list(itertools.product(*zip(lo, hi)))))
    got = _plan(moved, move(tri), corners.min(axis=0), corners.max(axis=0))
    label = f"{name} face rank {rank}, {extents} extents away, rotation {rot.tolist()}"
    assert got.stats["cells_uncertain"] == 0 and got.stats["silhouette_fallback"] == 0, label
    assert got.stats["face_selection"] == plan.stats["face_selection"], label
    assert abs(got.visible_volume - plan.visible_volume) <= VOLUME_REL * got.workspace.volume, (
        f"{label}: visible volume {got.visible_volume!r} against {plan.visible_volume!r}")
    assert np.array_equal(got.contains(move(pts))[far], seen[far]), label
    # the outputs are in the part's coordinates, where the moved part is
    diag = got.workspace.diagonal
    assert np.allclose(got.workspace.lo, corners.min(axis=0), rtol=0, atol=1e-12 * diag)
    assert np.allclose(got.part.bounds, moved.bounds, rtol=0, atol=1e-12 * diag)
    assert np.allclose(got.target.polygon, move(tri), rtol=0, atol=1e-9 * diag)
    for c, c0 in zip(got.components, plan.components):
        assert np.linalg.norm(c.centroid - move(c0.centroid)) <= 1e-6 * diag, label
        assert np.all(c.mesh.bounds[0] >= got.workspace.lo - 1e-6 * diag), label
        assert np.all(c.mesh.bounds[1] <= got.workspace.hi + 1e-6 * diag), label


@pytest.mark.parametrize("winding", ["inside out", "every seventh turned"])
@pytest.mark.parametrize("name,rank", [("angle_block.STL", 0), ("idler_riser.STL", 0)])
def test_a_mesh_wound_inward_plans_as_the_part(name: str, rank: int, winding: str) -> None:
    mesh, tri, lo, hi, plan, pts, seen, far = _base(name, rank)
    faces = np.array(mesh.faces)
    if winding == "inside out":
        faces = faces[:, ::-1]
    else:
        faces[::7] = faces[::7, ::-1]
    turned = trimesh.Trimesh(np.array(mesh.vertices), faces, process=False)
    part = planner.load_part(turned)
    assert part.watertight and part.mesh.volume == pytest.approx(mesh.volume, rel=1e-12)
    got = _plan(turned, tri, lo, hi)
    assert abs(got.visible_volume - plan.visible_volume) <= VOLUME_REL * got.workspace.volume, (
        f"{name} {winding}: visible volume {got.visible_volume!r} against {plan.visible_volume!r}")
    # viewpoints inside the material: none is seen
    box = np.random.default_rng(7).uniform(mesh.bounds[0], mesh.bounds[1], size=(3000, 3))
    inside = box[oracle.inside_mesh(mesh, box, closed=True)]
    assert len(inside) > 300
    assert not got.contains(inside).any(), f"{name} {winding}: viewpoints inside the part counted seen"


def _body_volumes(mesh: trimesh.Trimesh) -> list[float]:
    """Signed volume of each body (connected triangles), in the order of their first triangle."""
    body = trimesh.graph.connected_component_labels(mesh.face_adjacency, node_count=len(mesh.faces))
    tri = np.asarray(mesh.vertices)[np.asarray(mesh.faces)]
    return np.round(np.bincount(body, weights=np.einsum("ij,ij->i", tri[:, 0], np.cross(tri[:, 1], tri[:, 2])) / 6),
                    9).tolist()


def _turned(m: trimesh.Trimesh) -> trimesh.Trimesh:
    return trimesh.Trimesh(np.array(m.vertices), np.array(m.faces)[:, ::-1], process=False)


def test_each_free_body_is_wound_outward_and_a_cavity_keeps_its_winding() -> None:
    """Bodies of one mesh: a box with a cavity (a box inside it wound inward) is kept; the
    same mesh inside out is turned whole (the cavity with its box); a box beside them wound
    inside out (a mirrored part of an assembly) is turned alone. And angle_block inside out
    beside a larger box (so that the whole mesh's volume is positive) plans as angle_block."""
    outer = trimesh.creation.box(extents=[4, 4, 4])
    cavity = _turned(trimesh.creation.box(extents=[2, 2, 2]))
    beside = trimesh.creation.box(extents=[1, 1, 3])
    beside.apply_translation([5, 0, 1.5])
    hollow = trimesh.util.concatenate([outer, cavity])
    assert _body_volumes(planner.load_part(hollow).mesh) == [64.0, -8.0]
    assert _body_volumes(planner.load_part(_turned(hollow)).mesh) == [64.0, -8.0]
    bad = trimesh.util.concatenate([hollow, _turned(beside)])
    assert _body_volumes(planner.load_part(bad).mesh) == [64.0, -8.0, 3.0]
    # a box standing free in the notch of a U (inside its bounding box, not inside it): each
    # is wound on its own, whichever of them is inside out
    arms = [([-3, -1, 0], [3, 1, 1]), ([-3, -1, 1], [-2, 1, 5]), ([2, -1, 1], [3, 1, 5])]
    solid = manifold3d.Manifold.batch_boolean(
        [manifold3d.Manifold.cube(list(np.subtract(hi, lo))).translate(list(lo)) for lo, hi in arms],
        manifold3d.OpType.Add).to_mesh()
    u = trimesh.Trimesh(np.asarray(solid.vert_properties)[:, :3], np.asarray(solid.tri_verts), process=False)
    notch = trimesh.creation.box(bounds=[[-0.5, -0.5, 1.5], [0.5, 0.5, 2.5]])
    assert _body_volumes(planner.load_part(trimesh.util.concatenate([_turned(u), notch])).mesh) == [28.0, 1.0]
    assert _body_volumes(planner.load_part(trimesh.util.concatenate([u, _turned(notch)])).mesh) == [28.0, 1.0]

    mesh, tri, lo, hi, plan, pts, seen, far = _base("angle_block.STL", 0)
    big = trimesh.creation.box(extents=[2.0, 2.0, 2.0])  # 8 cubic units against angle_block's 1.15
    big.apply_translation(np.asarray(hi) + 3.0)  # beyond the workspace: it blocks nothing
    assembly = trimesh.util.concatenate([_turned(mesh), big])
    assert assembly.volume > 0
    got = _plan(assembly, tri, lo, hi)
    assert abs(got.visible_volume - plan.visible_volume) <= VOLUME_REL * got.workspace.volume, (
        f"visible volume {got.visible_volume!r} against {plan.visible_volume!r}")
