"""The planner's viewing regions checked against the independent oracle (tests/oracle.py).

For each scene: run ``planner.plan_visibility``, sample viewpoints in the workspace (in
front of the target, outside any solid), classify them with the oracle, and require ZERO
disagreements with ``plan.contains`` -- and with a float64 winding number of the returned
``plan.visible_region`` -- for every viewpoint farther than ``DELTA_REL`` x the workspace
diagonal from the boundary of the regions.  The boundary distance is measured by us: the
minimum over ``plan.visible_region`` and ``plan.occluded_region`` of the float64 distance to
the mesh surface (``trimesh.proximity.closest_point``).  Also: both meshes are watertight,
and the volumes partition the workspace's front half-space box.
"""

from __future__ import annotations

import json
import zlib
from collections import defaultdict
from typing import Any

import manifold3d
import numpy as np
import pytest
import trimesh
from hypothesis import HealthCheck, given, settings

import planner
import planner.region
from tests import ROOT, oracle
from tests import random_scenes as rs

#: viewpoints this close to the region boundary (x workspace diagonal) may disagree
DELTA_REL = 1e-3
#: an oracle-occluded viewpoint farther than this (x diagonal) from the boundary must not be
#: inside the region (contains() is documented to err on the conservative side)
CONSERVATIVE_REL = 1e-6
#: the planner ignores occluder parts within a height above the target plane of this
#: (x diagonal), lowered to PLANNER_CLIP_WIDTH x the target's width for a narrow target but
#: never below PLANNER_CLIP_FLOOR x diagonal (planner/region.py clip_height, documented there)
PLANNER_CLIP_REL = planner.region.CLIP_HEIGHT
PLANNER_CLIP_WIDTH = planner.region.CLIP_WIDTH
PLANNER_CLIP_FLOOR = planner.region.CLIP_FLOOR
#: viewpoints per scene: uniform in the workspace front box, plus near the target and the
#: viewing region, plus close to the viewing region's surface
N_UNIFORM = 2000
N_NEAR = 1000
N_BOUNDARY = 500
#: target sample spacing = target diameter / SAMPLE_DENSITY (the exact witness step makes
#: the oracle's answer independent of it; it only speeds up finding occlusions)
SAMPLE_DENSITY = 12


# ------------------------------------------------------------------ helpers

def to_manifold(mesh: trimesh.Trimesh) -> manifold3d.Manifold:
    """A manifold3d solid from a watertight trimesh (float64)."""
    if len(mesh.faces) == 0:
        return manifold3d.Manifold()
    m = manifold3d.Mesh64(
        vert_properties=np.array(mesh.vertices, dtype=np.float64, order="C"),
        tri_verts=np.array(mesh.faces, dtype=np.uint64, order="C"),
    )
    return manifold3d.Manifold(m)


def front_box(lo, hi, normal, point) -> manifold3d.Manifold:
    """The workspace box intersected with the closed half-space in front of the target."""
    box = manifold3d.Manifold.cube(list(np.asarray(hi) - np.asarray(lo))).translate(list(lo))
    n = np.asarray(normal, dtype=np.float64)
    return box.trim_by_plane(list(n), float(n @ np.asarray(point)))


def surface_distance(mesh: trimesh.Trimesh, points: np.ndarray) -> np.ndarray:
    """(k,) float64 distance from points to the mesh surface (inf for an empty mesh)."""
    if len(mesh.faces) == 0:
        return np.full(len(points), np.inf)
    _, dist, _ = trimesh.proximity.closest_point(mesh, points)
    return np.asarray(dist, dtype=np.float64)


def min_width(polygon: np.ndarray, normal: np.ndarray) -> float:
    """Minimum width of the convex hull of a planar (n, 3) polygon, part units."""
    u, v = oracle.plane_basis(normal)
    p2 = np.stack([polygon @ u, polygon @ v], axis=1)
    hull = oracle.convex_hull_2d(p2)
    e = np.roll(hull, -1, axis=0) - hull
    nrm = np.stack([-e[:, 1], e[:, 0]], axis=1) / np.linalg.norm(e, axis=1, keepdims=True)
    # spans[e, k]: distance of hull vertex k from the line of hull edge e
    spans = np.abs(np.einsum("ekd,ed->ek", hull[None, :, :] - hull[:, None, :], nrm))
    return float(spans.max(axis=1).min())


def clip_layer(diag: float, width: float) -> float:
    """Height (part units) below which a viewpoint at distance ``diag`` may see past an
    occluder standing at the edge of a target ``width`` wide, through the part of it the
    planner clips away: the clip height x (1 + diag / width)."""
    clip = max(min(PLANNER_CLIP_REL * diag, PLANNER_CLIP_WIDTH * width), PLANNER_CLIP_FLOOR * diag)
    return clip * (1.0 + diag / width)


def sample_viewpoints(rng, lo, hi, normal, point, solids, n_uniform=N_UNIFORM, n_near=N_NEAR,
                      near_boxes=()):
    """(k, 3) viewpoints: uniform in the box, plus ``n_near`` split over ``near_boxes`` (each
    (lo, hi), clipped to the box), all strictly in front of the target plane and outside
    every solid (winding number)."""
    lo, hi = np.asarray(lo, float), np.asarray(hi, float)
    n = np.asarray(normal, float) / np.linalg.norm(normal)
    diag = float(np.linalg.norm(hi - lo))

    def draw(count, a, b):
        out = []
        need = count
        for _ in range(50):
            p = rng.uniform(a, b, size=(max(need * 3, 64), 3))
            p = p[(p - point) @ n > 1e-6 * diag]
            for s in solids:
                if len(p):
                    p = p[~oracle.inside_mesh(s, p, closed=True)]
            out.append(p[:need])
            need -= len(out[-1])
            if need <= 0:
                break
        return np.concatenate(out, axis=0)

    pts = [draw(n_uniform, lo, hi)]
    boxes = []
    for a, b in near_boxes:
        a, b = np.maximum(a, lo), np.minimum(b, hi)
        if np.all(b > a + 1e-6 * diag):
            boxes.append((a, b))
    for a, b in boxes:
        pts.append(draw(n_near // len(boxes), a, b))
    return np.concatenate(pts, axis=0)


def check_plan_against_oracle(plan, loops, normal, triangles, solids, label, rng,
                              lo=None, hi=None, min_checked=2000):
    """Sample, classify with the oracle and compare; returns the statistics dict."""
    ws = plan.workspace
    lo = ws.lo if lo is None else lo
    hi = ws.hi if hi is None else hi
    outer, holes = loops[0], list(loops[1:])
    diag = ws.diagonal
    delta = DELTA_REL * diag
    point = outer[0]
    ext = np.ptp(np.concatenate(loops), axis=0).max()
    t_lo = np.concatenate(loops).min(axis=0) - 1.5 * ext
    t_hi = np.concatenate(loops).max(axis=0) + 1.5 * ext
    near = [(t_lo, t_hi)]
    if len(plan.visible_region.faces):
        # also focus on where the answer changes: around the viewing region
        v_lo, v_hi = plan.visible_region.bounds
        pad = 0.1 * (v_hi - v_lo)
        near.append((v_lo - pad, v_hi + pad))
    pts = sample_viewpoints(rng, lo, hi, normal, point, solids, near_boxes=near)
    if len(plan.visible_region.faces) and N_BOUNDARY:
        # viewpoints close to the viewing region's surface, for the conservative check
        surf, _ = trimesh.sample.sample_surface(plan.visible_region, N_BOUNDARY,
                                                seed=int(rng.integers(2**31)))
        dirs = rng.normal(size=surf.shape)
        dirs /= np.linalg.norm(dirs, axis=1, keepdims=True)
        q = surf + dirs * (diag * 10 ** rng.uniform(-5.5, -3, size=(len(surf), 1)))
        n_unit = np.asarray(normal, float) / np.linalg.norm(normal)
        ok = np.all((q >= lo) & (q <= hi), axis=1) & ((q - point) @ n_unit > 1e-6 * diag)
        for s in solids:
            ok[ok] &= ~oracle.inside_mesh(s, q[ok], closed=True)
        pts = np.concatenate([pts, q[ok]])

    samples = oracle.target_samples(outer, holes, SAMPLE_DENSITY)
    truth = oracle.sees_whole_target(pts, samples, triangles, normal, point, target_loops=loops)
    got = np.asarray(plan.contains(pts), dtype=bool)
    assert got.shape == (len(pts),)

    d = np.minimum(surface_distance(plan.visible_region, pts),
                   surface_distance(plan.occluded_region, pts))
    far = d > delta
    assert far.sum() >= min_checked, f"{label}: only {far.sum()} viewpoints far from the boundary"

    def report(bad, what):
        idx = np.nonzero(bad)[0]
        lines = [
            f"  p={np.round(pts[i], 9).tolist()} oracle_sees={bool(truth[i])} "
            f"{what}={not truth[i]} dist_to_boundary={d[i]:.3g}"
            for i in idx[:12]
        ]
        return (f"{label}: {len(idx)} of {far.sum()} viewpoints farther than "
                f"{delta:.3g} from the boundary disagree ({what}):\n" + "\n".join(lines))

    bad = far & (got != truth)
    assert not bad.any(), report(bad, "plan.contains")

    wn = oracle.winding_number(plan.visible_region.vertices, plan.visible_region.faces, pts) > 0.5
    bad = far & (wn != truth)
    assert not bad.any(), report(bad, "winding_number(visible_region)>0.5")

    # conservative near the boundary: an occlusion the oracle finds is a real one, so no
    # such viewpoint may be in the region unless it is within CONSERVATIVE_REL x diag of
    # the boundary (float noise of both sides) or in the layer above the target plane
    # where the planner's documented clipping of occluders (parts within the clip height of
    # the plane are ignored: clip_layer) shows: a sight line from height h at distance D
    # crosses an occluder standing at the target's edge below the clip height for every
    # target point when h < clip x (1 + D / W), W the target's width.
    heights = (pts - point) @ (np.asarray(normal, float) / np.linalg.norm(normal))
    layer = clip_layer(diag, min_width(outer, normal))
    bad = (d > CONSERVATIVE_REL * diag) & (heights > layer) & got & ~truth
    assert not bad.any(), report(bad, "plan.contains (near the boundary)")
    near_band = (d > CONSERVATIVE_REL * diag) & ~far
    return {"points": len(pts), "checked": int(far.sum()), "visible": int((truth & far).sum()),
            "occluded": int((~truth & far).sum()),
            "near_boundary_occluded": int((near_band & ~truth).sum())}


def signed_volume(mesh: trimesh.Trimesh) -> float:
    """Volume by the divergence theorem (= the integral of the winding number), float64."""
    if len(mesh.faces) == 0:
        return 0.0
    t = np.asarray(mesh.vertices, dtype=np.float64)[np.asarray(mesh.faces)]
    return float(np.einsum("ij,ij->i", t[:, 0], np.cross(t[:, 1], t[:, 2])).sum() / 6.0)


def check_meshes_and_volumes(plan, normal, point, solids, label, rng, n_mc=2000):
    """Watertight regions whose volumes partition the workspace front box.

    Checked: ``vol(V) + vol(O) + vol(P_front - O) = vol(B_front)`` where ``B_front`` is the
    workspace box in front of the target plane and ``P_front`` the solids' part of it.
    ``vol(P_front - O)`` is estimated by Monte Carlo (points inside ``P_front``, our winding
    number on ``O``); it is 0 when the occluded region contains the solid.  Points of
    ``P_front`` farther than delta from the viewing region's surface must not be inside it.
    Volumes of V and O are divergence-theorem sums over the returned meshes (re-importing
    them into manifold3d is avoided: it may merge coplanar folds and change the volume).

    Tolerance: the regions are float64 polyhedra from manifold3d booleans (relative error
    ~1e-12); the planner drops sliver components (< 1e-9 x the workspace volume each,
    ``stats['slivers_dropped']`` of them) and ignores occluder parts within 1e-7 x diag of
    the target plane, which can change the regions only within a slab of that height: at
    most 1e-7 x diag x diag^2 ~ 5e-7 x the volume of a cube-like box.  We allow 1e-6 x the
    front-box volume, 1e-9 x the workspace volume per sliver, and 4 sigma of the Monte
    Carlo estimate.
    """
    V, O = plan.visible_region, plan.occluded_region
    for name, m in (("visible_region", V), ("occluded_region", O)):
        assert len(m.faces) == 0 or m.is_watertight, f"{label}: {name} is not watertight"
    vV, vO = signed_volume(V), signed_volume(O)
    assert vV >= 0 and vO >= 0, f"{label}: negative volume (inside-out mesh) {vV} {vO}"
    ws = plan.workspace
    B = front_box(ws.lo, ws.hi, normal, point)
    vb = B.volume()
    tol = 1e-6 * vb + 1e-9 * ws.volume * (1 + plan.stats.get("slivers_dropped", 0))
    assert abs(vV - plan.visible_volume) <= tol, (label, vV, plan.visible_volume)

    est, sigma = 0.0, 0.0
    P = manifold3d.Manifold()
    for s in solids:
        P = P + (to_manifold(s) ^ B)
    vP = P.volume()
    if vP > 0:
        # uniform points in P_front: rejection sampling in its bounding box
        bb = P.bounding_box()
        lo_p, hi_p = np.array(bb[:3]), np.array(bb[3:])
        n = np.asarray(normal, float)
        got_q = []
        for _ in range(40):
            q = rng.uniform(lo_p, hi_p, size=(2 * n_mc, 3))
            q = q[(q - point) @ n > 0]
            keep = np.zeros(len(q), dtype=bool)
            for s in solids:
                keep |= oracle.inside_mesh(s, q, closed=True)
            got_q.append(q[keep])
            if sum(map(len, got_q)) >= n_mc:
                break
        q = np.concatenate(got_q)[:n_mc]
        assert len(q) >= 50, f"{label}: could not sample the solid"
        out_O = ~oracle.inside_mesh(O, q, closed=True)
        f = out_O.mean()
        est, sigma = f * vP, np.sqrt(max(f * (1 - f), 1.0 / len(q)) / len(q)) * vP
        in_V = oracle.inside_mesh(V, q, closed=True)
        far = surface_distance(V, q) > DELTA_REL * ws.diagonal
        bad = in_V & far
        assert not bad.any(), (
            f"{label}: {bad.sum()} points inside the solid lie in the viewing region, e.g. "
            f"{np.round(q[bad][:5], 9).tolist()}"
        )
    total = vV + vO + est
    assert abs(total - vb) <= tol + 4 * sigma, (
        f"{label}: vol(V)={vV:.9g} + vol(O)={vO:.9g} + vol(P_front - O)~{est:.6g} "
        f"= {total:.9g} != vol(front box)={vb:.9g} (tol {tol + 4 * sigma:.3g})"
    )


# ------------------------------------------------------------------ target faces of real parts

def face_loops_from_triangles(vertices: np.ndarray, faces: np.ndarray) -> list[np.ndarray]:
    """Boundary loops of a planar triangle patch (our own, not the planner's loops).

    Returns ``[outer, hole, ...]`` as (k, 3) arrays, the outer loop (largest area) first.
    """
    edges = np.concatenate([faces[:, [0, 1]], faces[:, [1, 2]], faces[:, [2, 0]]])
    key = np.sort(edges, axis=1)
    _, inv, cnt = np.unique(key, axis=0, return_inverse=True, return_counts=True)
    boundary = edges[cnt[inv.reshape(-1)] == 1]
    nxt = defaultdict(list)
    for a, b in boundary:
        nxt[int(a)].append(int(b))
    loops, used = [], set()
    for a, b in boundary:
        if (int(a), int(b)) in used:
            continue
        loop = [int(a)]
        cur = int(b)
        used.add((int(a), int(b)))
        while cur != loop[0]:
            loop.append(cur)
            nb = [x for x in nxt[cur] if (cur, x) not in used]
            assert nb, "open boundary chain"
            used.add((cur, nb[0]))
            cur = nb[0]
        loops.append(vertices[loop])
    # drop collinear vertices (the target's vertices are the loop corners)
    cleaned = []
    for lp in loops:
        prv, nx = np.roll(lp, 1, axis=0), np.roll(lp, -1, axis=0)
        cr = np.linalg.norm(np.cross(lp - prv, nx - lp), axis=1)
        scale = np.linalg.norm(lp - prv, axis=1) * np.linalg.norm(nx - lp, axis=1)
        cleaned.append(lp[cr > 1e-10 * scale])
    areas = [abs(np.linalg.norm(0.5 * np.cross(lp, np.roll(lp, -1, axis=0)).sum(axis=0)))
             for lp in cleaned]
    order = np.argsort(areas)[::-1]
    return [cleaned[i] for i in order]


def coplanar_patch(mesh: trimesh.Trimesh, seed: int, tol: float) -> np.ndarray:
    """Indices of the triangles edge-connected to ``seed`` in its plane (our flood fill)."""
    n0 = mesh.face_normals[seed]
    p0 = mesh.vertices[mesh.faces[seed][0]]
    adj = defaultdict(list)
    for a, b in mesh.face_adjacency:
        adj[int(a)].append(int(b))
        adj[int(b)].append(int(a))
    seen, stack = {seed}, [seed]
    while stack:
        f = stack.pop()
        for g in adj[f]:
            if g in seen:
                continue
            if np.dot(mesh.face_normals[g], n0) < 1 - 1e-9:
                continue
            if np.abs((mesh.vertices[mesh.faces[g]] - p0) @ n0).max() > tol:
                continue
            seen.add(g)
            stack.append(g)
    return np.array(sorted(seen))


# ------------------------------------------------------------------ (a) Figure 9

def test_figure9_against_oracle():
    from planner import scenes

    part, target, ws = scenes.figure9()
    plan = planner.plan_visibility(part, target, workspace=ws)
    mesh = trimesh.Trimesh(np.asarray(part.mesh.vertices), np.asarray(part.mesh.faces),
                           process=False)
    face = next(f for f in part.faces if f.id == scenes.figure9_target_face(part))
    tri = np.asarray(face.triangles)
    patch = coplanar_patch(mesh, int(tri[0]), 1e-9 * ws.diagonal)
    assert set(patch.tolist()) == set(tri.tolist()), "face triangles differ from flood fill"
    loops = face_loops_from_triangles(mesh.vertices, mesh.faces[patch])
    normal = mesh.face_normals[patch[0]]
    # the target is the cube's top: a 20 x 20 square facing +z
    assert np.allclose(normal, [0, 0, 1]) and len(loops) == 1
    assert abs(target.area - 400.0) < 1e-6 and abs(oracle.polygon_normal(loops[0]) @ normal - 1) < 1e-12

    tris = mesh.vertices[mesh.faces]
    stats = check_plan_against_oracle(plan, loops, normal, tris, [mesh], "figure9",
                                      np.random.default_rng(90))
    assert stats["visible"] >= 20 and stats["occluded"] >= 20, stats
    check_meshes_and_volumes(plan, normal, loops[0][0], [mesh], "figure9", np.random.default_rng(92))

    # two components with non-negligible volume, one through each hole
    min_vol = 1e-6 * ws.volume
    big = [c for c in plan.components if c.volume > min_vol]
    assert len(big) == 2, [c.volume for c in plan.components]
    (sx, sy, sz), wall = scenes.ENCLOSURE, scenes.WALL
    (hx, hy), side = scenes.SMALL_HOLE
    large = np.asarray(scenes.LARGE_HOLE, dtype=float)
    centre = loops[0].mean(axis=0)
    rng = np.random.default_rng(91)
    through = []
    for c in big:
        # points inside the component (by our winding number), sight line to target centre
        lo_c, hi_c = c.mesh.bounds
        p = rng.uniform(lo_c, hi_c, size=(4000, 3))
        p = p[oracle.inside_mesh(c.mesh, p)][:50]
        assert len(p) >= 10
        z_top = sz - wall / 2  # the middle of the top plate
        lam = (z_top - centre[2]) / (p[:, 2] - centre[2])
        hit = centre[None, :2] + lam[:, None] * (p[:, :2] - centre[None, :2])
        in_small = (np.abs(hit[:, 0] - hx) < side / 2) & (np.abs(hit[:, 1] - hy) < side / 2)
        in_large = oracle.points_in_polygon_2d(hit, [large])
        assert in_small.all() or in_large.all(), f"component {c.index} mixes windows"
        through.append("small" if in_small.all() else "large")
    assert sorted(through) == ["large", "small"]


# ------------------------------------------------------------------ hand-made scenes

def _square(x0, y0, x1, y1, z):
    return np.array([[x0, y0, z], [x1, y0, z], [x1, y1, z], [x0, y1, z]], dtype=float)


HAND_SCENES = {
    # the notes' warning: a large occluder held above a small target; the space between
    # them sees the target (leaving out the occluder's own plane leaks the region there)
    "large_occluder_above": (
        _square(0, 0, 1, 1, 0.0), [],
        [_square(-1.5, -1.5, 2.5, 2.5, 1.0)],
    ),
    # a window: opaque frame over the target with a hole smaller than the target
    "window_smaller_than_target": (
        _square(0, 0, 1, 1, 0.0), [],
        [("frame", (-2.0, -2.0, 3.0, 3.0), (0.25, 0.25, 0.75, 0.75), 1.0)],
    ),
    # a pocket: walls standing on the target's edges, from below the plane to z = 1
    "pocket_walls_on_target_edges": (
        _square(0, 0, 1, 1, 0.0), [],
        [np.array([[a[0], a[1], -0.5], [b[0], b[1], -0.5], [b[0], b[1], 1.0], [a[0], a[1], 1.0]])
         for a, b in [((0, 0), (1, 0)), ((1, 0), (1, 1)), ((1, 1), (0, 1)), ((0, 1), (0, 0))]],
    ),
    # a target with a hole, a small occluder right above the hole
    "target_hole_under_occluder": (
        _square(0, 0, 2, 2, 0.0), [_square(0.5, 0.5, 1.5, 1.5, 0.0)[::-1]],
        [_square(0.8, 0.8, 1.2, 1.2, 0.5)],
    ),
}


def _hand_triangles(items):
    tris = []
    for it in items:
        if isinstance(it, tuple) and it[0] == "frame":
            _, (X0, Y0, X1, Y1), (x0, y0, x1, y1), z = it
            outer = np.array([[X0, Y0], [X1, Y0], [X1, Y1], [X0, Y1]], float)
            hole = np.array([[x0, y0], [x0, y1], [x1, y1], [x1, y0]], float)
            idx = rs.triangulate_2d(outer, [hole])
            v = np.column_stack([np.concatenate([outer, hole]), np.full(8, z)])
            tris.append(v[idx])
        else:
            q = np.asarray(it, float)
            tris.append(np.array([[q[0], q[1], q[2]], [q[0], q[2], q[3]]]))
    return np.concatenate(tris)


@pytest.mark.parametrize("name", sorted(HAND_SCENES))
def test_hand_scene_against_oracle(name):
    target, holes, items = HAND_SCENES[name]
    tris = _hand_triangles(items)
    allp = np.concatenate([target, tris.reshape(-1, 3)])
    scene = rs.Scene(target, holes, np.array([0.0, 0.0, 1.0]), tris, [],
                     allp.min(axis=0) - 1.5, allp.max(axis=0) + 1.5, [name])
    plan = plan_random_scene(scene)
    rng = np.random.default_rng(sum(map(ord, name)))
    stats = check_plan_against_oracle(plan, [target, *holes], scene.normal, tris, [], name, rng)
    assert stats["visible"] >= 20 and stats["occluded"] >= 20, stats
    check_meshes_and_volumes(plan, scene.normal, target[0], [], name, rng)


# ------------------------------------------------------------------ (b) random scenes

def plan_random_scene(scene: rs.Scene, prune_depth: int | None = None, **options: Any):
    """Plan ``scene`` (its soup as the part, its fixtures as occluders); ``options`` go to
    ``planner.plan_visibility`` (e.g. ``workers``)."""
    tri = scene.soup.reshape(-1, 3, 3)
    verts = tri.reshape(-1, 3)
    faces = np.arange(len(verts)).reshape(-1, 3)
    fixtures = [planner.load_part(f.copy()) for f in scene.fixtures]
    if len(faces):
        part = planner.load_part(trimesh.Trimesh(verts, faces, process=False))
    else:  # only fixtures: the first one is the part
        part, fixtures = fixtures[0], fixtures[1:]
    target = planner.Target.from_polygon(scene.target, holes=scene.target_holes)
    ws = planner.Workspace(scene.lo, scene.hi)
    return planner.plan_visibility(part, target, workspace=ws, occluders=fixtures,
                                   prune_depth=prune_depth, **options)


@settings(max_examples=60, derandomize=True, deadline=None, database=None,
          suppress_health_check=[HealthCheck.too_slow, HealthCheck.data_too_large])
@given(scene=rs.scenes())
def test_random_scenes_against_oracle(scene):
    plan = plan_random_scene(scene)
    loops = [scene.target, *scene.target_holes]
    label = "random scene " + scene.describe()
    rng = np.random.default_rng(zlib.crc32(scene.describe().encode()))
    check_plan_against_oracle(plan, loops, scene.normal, scene.all_triangles(), scene.fixtures,
                              label, rng)
    check_meshes_and_volumes(plan, scene.normal, scene.target[0], scene.fixtures, label, rng)


CLOSED_MESH_SCENES = json.loads((ROOT / "tests" / "data" / "scenes" / "closed_meshes.json").read_text())


@pytest.mark.parametrize("name", sorted(CLOSED_MESH_SCENES))
def test_found_scenes_give_closed_meshes(name):
    """Scenes the random search found (exact floats, tests/data/scenes/closed_meshes.json,
    with why each failed), checked as ``test_random_scenes_against_oracle`` checks: the
    viewing region touches itself along an edge, or cells meet in a film that the merge of
    coincident vertices collapses, and every mesh must still be closed."""
    d = CLOSED_MESH_SCENES[name]
    scene = rs.Scene(target=np.array(d["target"]), target_holes=[np.array(h) for h in d["holes"]],
                     normal=np.array(d["normal"]), soup=np.array(d["soup"]).reshape(-1, 3, 3),
                     fixtures=[trimesh.Trimesh(f["vertices"], f["faces"], process=False) for f in d["fixtures"]],
                     lo=np.array(d["lo"]), hi=np.array(d["hi"]), kinds=d["kinds"])
    plan = plan_random_scene(scene)
    label = f"{name} ({d['why']})"
    rng = np.random.default_rng(zlib.crc32(name.encode()))
    check_plan_against_oracle(plan, [scene.target, *scene.target_holes], scene.normal, scene.all_triangles(),
                              scene.fixtures, label, rng)
    check_meshes_and_volumes(plan, scene.normal, scene.target[0], scene.fixtures, label, rng)


def assert_same_plan(plan, ref, label, rng):
    """``plan`` and ``ref`` (the same scene by another method) agree at 4,000 random
    workspace points farther than 1e-3 x the diagonal from ``ref``'s boundary, and in
    visible volume to 1e-7 of the workspace's."""
    ws = plan.workspace
    q = rng.uniform(ws.lo, ws.hi, size=(4000, 3))
    differ = plan.contains(q) != ref.contains(q)
    if differ.any():
        near = np.abs(trimesh.proximity.signed_distance(ref.visible_region, q[differ]))
        assert (near <= 1e-3 * ws.diagonal).all(), \
            f"{label}: the plans differ at {q[differ][near > 1e-3 * ws.diagonal][:3]}"
    assert abs(plan.visible_volume - ref.visible_volume) <= 1e-7 * ws.volume, label


@settings(max_examples=15, derandomize=True, deadline=None, database=None,
          suppress_health_check=[HealthCheck.too_slow, HealthCheck.data_too_large])
@given(scene=rs.scenes(holes="several"))
def test_targets_with_holes_as_a_whole_against_pieces_and_oracle(scene):
    """A target with 1 to 4 holes (convex or not, in a convex or star-shaped outline) is
    planned as a whole, a region per occluder (``planner.occlusion.HoledTarget``): the
    oracle agrees, and so does the plan by convex target pieces (``region.HOLED`` off),
    point by point away from the boundaries and in volume."""
    from planner import region

    plan = plan_random_scene(scene)
    assert plan.stats["target_whole"], "the plan did not take the target as a whole"
    loops = [scene.target, *scene.target_holes]
    label = "holed-target scene " + scene.describe()
    rng = np.random.default_rng(zlib.crc32(scene.describe().encode()))
    check_plan_against_oracle(plan, loops, scene.normal, scene.all_triangles(), scene.fixtures,
                              label, rng)
    check_meshes_and_volumes(plan, scene.normal, scene.target[0], scene.fixtures, label, rng)
    region.HOLED = False
    try:
        ref = plan_random_scene(scene)
    finally:
        region.HOLED = True
    assert not ref.stats["target_whole"]
    assert_same_plan(plan, ref, label, rng)


@settings(max_examples=30, derandomize=True, deadline=None, database=None,
          suppress_health_check=[HealthCheck.too_slow, HealthCheck.data_too_large])
@given(scene=rs.scenes(max_occluders=6))
def test_faces_left_out_as_unreaching_change_nothing(scene):
    """The regions of the largest faces first, then only the faces whose regions can reach
    what those leave visible (``region.CULL``, here from two faces on): the oracle agrees,
    and so does the plan of every face, point by point away from the boundaries and in
    volume."""
    from planner import region

    saved = region.CULL_MIN
    region.CULL_MIN = 1
    try:
        plan = plan_random_scene(scene)
    finally:
        region.CULL_MIN = saved
    label = "culled scene " + scene.describe()
    rng = np.random.default_rng(zlib.crc32(scene.describe().encode()))
    check_plan_against_oracle(plan, [scene.target, *scene.target_holes], scene.normal,
                              scene.all_triangles(), scene.fixtures, label, rng)
    region.CULL = False
    try:
        ref = plan_random_scene(scene)
    finally:
        region.CULL = True
    assert_same_plan(plan, ref, label, rng)


# ------------------------------------------------------------------ (c) real parts

def _has_geometry_in_front(mesh, patch, frac=0.01):
    n = mesh.face_normals[patch[0]]
    p0 = mesh.vertices[mesh.faces[patch[0]][0]]
    ext = np.ptp(mesh.bounds, axis=0).max()
    return ((mesh.vertices - p0) @ n > 1e-3 * ext).mean() >= frac


def pick_target_face(part, rule: str):
    """A stable target face chosen by rule from ``part.faces`` (ties broken by id).

    Only faces with a single loop are considered (a face with many holes splits into
    hundreds of convex pieces, beyond the planner's ``max_regions``), and only faces with
    at least 1% of the part's vertices more than 1e-3 x the part size in front of them (so
    the part does occlude them).
    ``pocket``: the largest face facing +z whose plane is below the part's top (a pocket
    floor, seen only through the opening), at most 64 vertices.
    ``occluded``: the largest such face with at most 16 vertices.
    """
    ext = float(np.ptp(part.bounds, axis=0).max())
    top = float(part.bounds[1][2])
    v = np.asarray(part.mesh.vertices)
    faces = sorted(part.faces, key=lambda f: (-f.area, f.id))

    def occluded(f):
        return ((v - f.centroid) @ f.normal > 1e-3 * ext).mean() >= 0.01

    if rule == "pocket":
        cands = [f for f in faces if f.normal[2] > 1 - 1e-9 and f.centroid[2] < top - 1e-3 * ext
                 and len(f.loops) == 1 and len(f.loops[0]) <= 64 and occluded(f)]
    else:
        cands = [f for f in faces if len(f.loops) == 1 and len(f.loops[0]) <= 16 and occluded(f)]
    assert cands, f"no face for rule {rule}"
    return cands[0]


REAL_PARTS = [
    ("octagonal_pocket.stl", "pocket"),
    ("featuretype.STL", "pocket"),
    ("angle_block.STL", "occluded"),
    ("idler_riser.STL", "occluded"),
    ("fandisk.obj", "occluded"),
]


@pytest.mark.slow
@pytest.mark.parametrize("name,rule", REAL_PARTS)
def test_real_part_against_oracle(mesh_dir, name, rule):
    path = mesh_dir / name
    part = planner.load_part(str(path))
    face = pick_target_face(part, rule)
    target = planner.Target.from_face(part, face.id)
    plan = planner.plan_visibility(part, target)

    # our own copy of the geometry and of the target polygon
    raw = trimesh.load(str(path), force="mesh")
    mesh = trimesh.Trimesh(raw.vertices, raw.faces, process=True)  # merge duplicate vertices
    assert mesh.is_watertight
    ext = float(np.ptp(mesh.bounds, axis=0).max())
    # the seed triangle: the triangle of our mesh containing a point of the planner's face
    tri_p = np.asarray(part.mesh.vertices)[np.asarray(part.mesh.faces)[face.triangles[0]]]
    probe = tri_p.mean(axis=0)
    _, dist, seed = trimesh.proximity.closest_point(mesh, probe[None])
    assert dist[0] < 1e-9 * ext
    patch = coplanar_patch(mesh, int(seed[0]), 1e-7 * ext)
    loops = face_loops_from_triangles(mesh.vertices, mesh.faces[patch])
    normal = mesh.face_normals[patch[0]]
    assert np.allclose(normal, face.normal, atol=1e-6)
    area = mesh.area_faces[patch].sum()
    assert abs(area - target.area) <= 1e-6 * area, (area, target.area)
    assert oracle.polygon_normal(loops[0]) @ normal > 1 - 1e-9

    tris = mesh.vertices[mesh.faces]
    label = f"{name} face {face.id} ({rule})"
    rng = np.random.default_rng(sum(map(ord, name)))
    stats = check_plan_against_oracle(plan, loops, normal, tris, [mesh], label, rng)
    assert stats["visible"] >= 20 and stats["occluded"] >= 20, (label, stats)
    check_meshes_and_volumes(plan, normal, loops[0][0], [mesh], label, rng)


# ------------------------------------------------------------------ conservative pruning

def check_pruned_plan(exact, pruned, loops, normal, triangles, solids, label, rng):
    """A pruned plan is conservative: every viewpoint in it sees the whole target (by the
    oracle), however close to the boundary (up to float noise and the clipping layer), it
    lies inside the exact region, and the volume given up is within the stated bound."""
    ws = exact.workspace
    diag = ws.diagonal
    outer = loops[0]
    point = outer[0]
    n_unit = np.asarray(normal, float) / np.linalg.norm(normal)
    near = []
    for m in (exact.visible_region, pruned.visible_region):
        if len(m.faces):
            lo_m, hi_m = m.bounds
            near.append((lo_m - 0.1 * (hi_m - lo_m), hi_m + 0.1 * (hi_m - lo_m)))
    pts = [sample_viewpoints(rng, ws.lo, ws.hi, normal, point, solids, n_uniform=1500,
                             n_near=1000, near_boxes=near)]
    for m in (exact.visible_region, pruned.visible_region):
        if len(m.faces):
            surf, _ = trimesh.sample.sample_surface(m, 400, seed=int(rng.integers(2**31)))
            dirs = rng.normal(size=surf.shape)
            dirs /= np.linalg.norm(dirs, axis=1, keepdims=True)
            q = surf + dirs * (diag * 10 ** rng.uniform(-5.5, -3, size=(len(surf), 1)))
            ok = np.all((q >= ws.lo) & (q <= ws.hi), axis=1) & ((q - point) @ n_unit > 1e-6 * diag)
            for s in solids:
                ok[ok] &= ~oracle.inside_mesh(s, q[ok], closed=True)
            pts.append(q[ok])
    pts = np.concatenate(pts)
    samples = oracle.target_samples(outer, list(loops[1:]), SAMPLE_DENSITY)
    truth = oracle.sees_whole_target(pts, samples, triangles, normal, point, target_loops=loops)
    got_p = np.asarray(pruned.contains(pts), dtype=bool)
    got_e = np.asarray(exact.contains(pts), dtype=bool)
    d_p = np.minimum(surface_distance(pruned.visible_region, pts),
                     surface_distance(pruned.occluded_region, pts))
    d_e = np.minimum(surface_distance(exact.visible_region, pts),
                     surface_distance(exact.occluded_region, pts))
    heights = (pts - point) @ n_unit
    layer = clip_layer(diag, min_width(outer, normal))
    eps = CONSERVATIVE_REL * diag

    bad = got_p & ~truth & (d_p > eps) & (heights > layer)
    assert not bad.any(), (
        f"{label}: the pruned region holds {bad.sum()} viewpoints that do not see the whole "
        f"target: {np.round(pts[bad][:10], 9).tolist()} (distances {d_p[bad][:10]})"
    )
    bad = got_p & ~got_e & (np.minimum(d_p, d_e) > eps)
    assert not bad.any(), (
        f"{label}: the pruned region is not inside the exact one at "
        f"{np.round(pts[bad][:10], 9).tolist()}"
    )
    vol_e, vol_p = signed_volume(exact.visible_region), signed_volume(pruned.visible_region)
    tol = 1e-6 * ws.volume
    assert vol_p <= vol_e + tol, (label, vol_p, vol_e)
    assert vol_e - vol_p <= pruned.volume_given_up_bound + tol, (
        f"{label}: gave up {vol_e - vol_p:.6g}, more than the bound "
        f"{pruned.volume_given_up_bound:.6g}"
    )
    return {"points": len(pts), "pruned_visible": int(got_p.sum()),
            "exact_visible": int(got_e.sum())}


@pytest.mark.parametrize("depth", [1, 2])
def test_pruned_figure9_is_conservative(depth):
    from planner import scenes

    part, target, ws = scenes.figure9()
    exact = planner.plan_visibility(part, target, workspace=ws)
    pruned = planner.plan_visibility(part, target, workspace=ws, prune_depth=depth)
    mesh = trimesh.Trimesh(np.asarray(part.mesh.vertices), np.asarray(part.mesh.faces),
                           process=False)
    face = next(f for f in part.faces if f.id == scenes.figure9_target_face(part))
    patch = coplanar_patch(mesh, int(face.triangles[0]), 1e-9 * ws.diagonal)
    loops = face_loops_from_triangles(mesh.vertices, mesh.faces[patch])
    normal = mesh.face_normals[patch[0]]
    check_pruned_plan(exact, pruned, loops, normal, mesh.vertices[mesh.faces], [mesh],
                      f"figure9 prune_depth={depth}", np.random.default_rng(100 + depth))


@settings(max_examples=20, derandomize=True, deadline=None, database=None,
          suppress_health_check=[HealthCheck.too_slow, HealthCheck.data_too_large])
@given(scene=rs.scenes(kinds=("nonconvex", "holed", "convex", "touching")))
def test_pruned_random_scenes_are_conservative(scene):
    exact = plan_random_scene(scene)
    pruned = plan_random_scene(scene, prune_depth=1)
    label = "pruned random scene " + scene.describe()
    rng = np.random.default_rng(zlib.crc32(label.encode()))
    check_pruned_plan(exact, pruned, [scene.target, *scene.target_holes], scene.normal,
                      scene.all_triangles(), scene.fixtures, label, rng)


def test_contains_is_conservative_just_above_the_target_plane():
    """A 0.01-wide target, a wall standing on its edge x = 0.01, a viewpoint 3 units beyond
    the wall at height 1e-4 (~1e-5 x diag): every sight line crosses the wall below
    z = 1e-4 / 3 -- occluded, 1e-4 away from the boundary (the target plane)."""
    target = _square(0, 0, 0.01, 0.01, 0.0)
    wall = np.array([[0.01, -1, 0.0], [0.01, 1, 0.0], [0.01, 1, 1.0], [0.01, -1, 1.0]])
    tris = _hand_triangles([wall])
    scene = rs.Scene(target, [], np.array([0.0, 0.0, 1.0]), tris, [],
                     np.array([-2.0, -2.0, -2.0]), np.array([4.0, 2.0, 2.0]), ["clip"])
    plan = plan_random_scene(scene)
    p = np.array([[3.01, 0.005, 1e-4]])
    samples = oracle.target_samples(target, (), SAMPLE_DENSITY)
    assert not oracle.sees_whole_target(p, samples, tris, scene.normal, target[0],
                                        target_loops=[target])[0]
    d = min(surface_distance(plan.visible_region, p)[0],
            surface_distance(plan.occluded_region, p)[0])
    assert d > 1e-6 * plan.workspace.diagonal
    assert not plan.contains(p)[0], f"occluded viewpoint {p[0].tolist()} is in the region"
