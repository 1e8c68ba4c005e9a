"""planner/subdivide.py: exact clipping to cells, the regions dropped as contained, the
kd-tree union against the plain union, and whole plans made with each union against one
another and against the independent oracle (tests/oracle.py)."""

from __future__ import annotations

import zlib
from dataclasses import dataclass, field

import manifold3d
import numpy as np
import pytest
from hypothesis import HealthCheck, Phase, given, settings
from hypothesis import strategies as st
from scipy.spatial import ConvexHull

import planner
from planner import subdivide
from tests import oracle
from tests import random_scenes as rs
from tests.planner.test_planner_vs_oracle import check_plan_against_oracle, plan_random_scene

# no shrinking: a failing example is printed as drawn (shrinking geometry takes minutes)
SETTINGS = dict(deadline=None, database=None, derandomize=True, phases=[Phase.explicit, Phase.generate],
                suppress_health_check=[HealthCheck.too_slow, HealthCheck.data_too_large])


@dataclass
class N:
    """A region node as planner.subdivide reads them (duck-typed: op, verts, parts, lo, hi)."""

    op: str
    verts: np.ndarray | None = None
    parts: list["N"] = field(default_factory=list)
    lo: np.ndarray = None  # type: ignore[assignment]
    hi: np.ndarray = None  # type: ignore[assignment]

    @classmethod
    def convex(cls, pts: np.ndarray) -> "N":
        v = pts[ConvexHull(pts).vertices]
        return cls("convex", verts=v, lo=v.min(axis=0), hi=v.max(axis=0))

    @classmethod
    def of(cls, op: str, parts: list["N"]) -> "N":
        lo = np.min([p.lo for p in parts], axis=0)
        hi = np.max([p.hi for p in parts], axis=0)
        if op == "diff":
            lo, hi = parts[0].lo, parts[0].hi
        return cls(op, parts=parts, lo=lo, hi=hi)

    def solid(self) -> manifold3d.Manifold:
        """Our own manifold3d evaluation of the node (no planner code)."""
        if self.op == "convex":
            return exact_hull(self.verts)
        ms = [p.solid() for p in self.parts]
        if self.op == "union":
            return manifold3d.Manifold.batch_boolean(ms, manifold3d.OpType.Add)
        if self.op == "inter":
            return manifold3d.Manifold.batch_boolean(ms, manifold3d.OpType.Intersect)
        return ms[0] - manifold3d.Manifold.batch_boolean(ms[1:], manifold3d.OpType.Add)


def exact_hull(pts: np.ndarray) -> manifold3d.Manifold:
    """The convex hull as a solid from Qhull's facets (manifold3d's hull_points moves thin
    hulls by about 1e-7 of their volume)."""
    hull = ConvexHull(pts)
    tri = hull.simplices.copy()
    a, b, c = (pts[tri[:, k]] for k in range(3))
    flip = np.einsum("ij,ij->i", np.cross(b - a, c - a), hull.equations[:, :3]) < 0
    tri[flip] = tri[flip][:, ::-1]
    used, inv = np.unique(tri, return_inverse=True)
    return manifold3d.Manifold(manifold3d.Mesh64(vert_properties=np.array(pts[used], order="C"),
                                                 tri_verts=np.array(inv.reshape(-1, 3), dtype=np.uint64, order="C")))


def _floats(lo: float, hi: float):
    return st.floats(lo, hi, allow_nan=False, allow_infinity=False)


@st.composite
def polytope_points(draw, scale: float = 1.0) -> np.ndarray:
    """(k, 3) points in general position spanning a volume, about the unit box."""
    k = draw(st.integers(4, 14))
    c = np.array([draw(_floats(-2, 2)) for _ in range(3)])
    r = draw(_floats(0.3, 1.5)) * scale
    pts = c + r * np.array(draw(st.lists(_floats(-1, 1), min_size=3 * k, max_size=3 * k))).reshape(k, 3)
    try:
        if ConvexHull(pts).volume < 1e-3 * r**3:
            pts = np.vstack([pts, c + r * np.eye(3), c - r * np.eye(3)])
    except Exception:  # noqa: BLE001 - flat input: make it solid
        pts = np.vstack([pts, c + r * np.eye(3), c - r * np.eye(3)])
    return pts


@st.composite
def kd_cells(draw, lo: np.ndarray, hi: np.ndarray, depth: int = 3) -> list[tuple[np.ndarray, np.ndarray]]:
    """A random kd partition of the box ``lo``–``hi`` into cells."""
    cells = [(lo, hi)]
    for _ in range(depth):
        nxt = []
        for a, b in cells:
            ax = draw(st.integers(0, 2))
            s = a[ax] + draw(_floats(0.1, 0.9)) * (b[ax] - a[ax])
            b1, a2 = b.copy(), a.copy()
            b1[ax], a2[ax] = s, s
            nxt += [(a, b1), (a2, b)]
        cells = nxt
    return cells


@settings(max_examples=40, **SETTINGS)
@given(data=st.data())
def test_clipping_partitions_the_polytope(data):
    pts = data.draw(polytope_points())
    piece = subdivide.convex_piece(pts)
    assert piece is not None
    whole = ConvexHull(pts).volume
    lo, hi = piece[1] - 0.3, piece[2] + 0.3
    # cells that cut through the polytope: shrink the root box inside its bounds sometimes
    cells = data.draw(kd_cells(lo, hi, depth=data.draw(st.integers(1, 4))))
    total = 0.0
    eqs = piece[4]
    for a, b in cells:
        q = subdivide.clip_convex(piece, a, b)
        if q is None:
            continue
        assert ((q >= a) & (q <= b)).all(), "a clipped point lies outside its cell"
        assert (q @ eqs[:, :3].T - eqs[:, 3]).max() <= 1e-9, "a clipped point lies outside the polytope"
        try:
            total += ConvexHull(q).volume
        except Exception:  # noqa: BLE001 - flat: no volume
            pass
    assert abs(total - whole) <= 1e-9 * whole, (total, whole)


@settings(max_examples=25, **SETTINGS)
@given(data=st.data())
def test_contained_regions_go_and_the_union_stays(data):
    n = data.draw(st.integers(2, 8))
    nodes = [N.convex(data.draw(polytope_points())) for _ in range(n)]
    planted = []
    for k in data.draw(st.lists(st.integers(0, n - 1), min_size=1, max_size=4)):
        # a copy shrunk toward a point inside: lies inside node k
        src = nodes[k].verts
        c = src.mean(axis=0)
        f = data.draw(_floats(0.2, 0.9))
        planted.append(len(nodes))
        nodes.append(N.convex(c + f * (src - c)))
    # a difference node inside node 0 (its first part is a shrunk copy of it)
    c = nodes[0].verts.mean(axis=0)
    inner = N.convex(c + 0.5 * (nodes[0].verts - c))
    planted.append(len(nodes))
    nodes.append(N.of("diff", [inner, N.convex(c + 0.1 * (nodes[0].verts - c))]))
    split = data.draw(st.integers(0, len(nodes)))
    groups = [nodes[:split], nodes[split:]]
    kept = subdivide.without_contained(groups, 1e-9)
    kept_ids = {id(x) for g in kept for x in g}
    for i in planted:
        assert id(nodes[i]) not in kept_ids, f"node {i} lies inside another and was kept"
    before = manifold3d.Manifold.batch_boolean([x.solid() for x in nodes], manifold3d.OpType.Add).volume()
    after = manifold3d.Manifold.batch_boolean([x.solid() for g in kept for x in g], manifold3d.OpType.Add).volume()
    assert abs(before - after) <= 1e-9 * before, (before, after)
    assert [len(g) for g in kept] == [sum(id(x) in kept_ids for x in g) for g in groups]


def _hull_rows(q: np.ndarray) -> np.ndarray:
    """The facets (f, 4) of the hull of ``q`` as ``contained`` reads them: unit normal and
    offset, inside where ``normal · x - offset <= 0``."""
    h = ConvexHull(q).equations  # unit normals: n · x + d <= 0 inside
    return np.column_stack([h[:, :3], -h[:, 3]])


def _by_the_rule(points: list[np.ndarray], eqs: list[np.ndarray],
                 tol: float) -> tuple[list[np.ndarray], list[np.ndarray], np.ndarray]:
    """The sets ordered largest box first (as ``contained``'s caller orders them), and which
    of them the rule drops, pair by pair: ``a`` when all its points lie within ``tol`` inside
    the facets of some ``b < a``."""
    order = sorted(range(len(points)), key=lambda i: -float(np.prod(np.ptp(points[i], axis=0))))
    points = [points[i] for i in order]
    eqs = [eqs[i] for i in order]
    want = np.array([any(((points[a] @ eqs[b][:, :3].T - eqs[b][:, 3]) <= tol).all() for b in range(a))
                     for a in range(len(points))])
    return points, eqs, want


@settings(max_examples=20, **SETTINGS)
@given(seed=st.integers(0, 2**32 - 1), n=st.integers(2, 300))
def test_contained_is_the_pairwise_rule(seed, n):
    """``contained`` drops exactly the sets that the rule names, checked pair by pair: ``a``
    goes when all its points lie within ``tol`` inside the facets of some ``b < a``. The sets
    are random hulls of a few sizes, many of them nested and many with nested boxes only (the
    first point decides most of those, as in a plan), equal sets (one goes only by
    ``tol``), and some holders that hold no point (a CSG node's)."""
    rng = np.random.default_rng(seed)
    tol = 1e-9
    centres = rng.uniform(0, 10, (n, 3))
    sizes = rng.choice([0.3, 1.0, 4.0, 12.0], n)
    points = []
    for c, r in zip(centres, sizes):
        q = c + r * rng.normal(size=(int(rng.integers(4, 14)), 3))
        points.append(q[ConvexHull(q).vertices])
    for i in range(3, n, 11):  # equal sets (their points in another order): one of each goes
        j = int(rng.integers(0, i))
        points[i] = rng.permutation(points[j])
    eqs = []
    for i, q in enumerate(points):
        if i % 17 == 5:
            eqs.append(np.array([[0.0, 0.0, 0.0, -1.0]]))  # holds nothing (a CSG node)
        else:
            eqs.append(_hull_rows(q))
    points, eqs, want = _by_the_rule(points, eqs, tol)
    got = subdivide.contained(points, eqs, tol)
    assert want.any() or n < 50, "the draw nests no set: the test would not test the dropping"
    assert np.array_equal(got, want), (np.flatnonzero(got != want), int(want.sum()))


@settings(max_examples=12, **SETTINGS)
@given(seed=st.integers(0, 2**32 - 1), n=st.integers(50, 400), block=st.sampled_from([8, 64, 4096]))
def test_contained_is_the_pairwise_rule_for_regions_from_one_target(seed: int, n: int, block: int) -> None:
    """The same rule on sets shaped as a plan's regions: each reaches from the target (a
    small patch near the origin, its first points) out to far points, so most pairs share
    their first points and nest by bounding box, and those that nest are cones inside
    wider cones. ``contained`` filters them by their supports and extreme points before
    the full test (a set's first point decided almost nothing here, and on the counter the
    test ran past 300 s); the answer must be the rule's, in blocks of any size."""
    rng = np.random.default_rng(seed)
    tol = 1e-9
    points = []
    for _ in range(n):
        axis = rng.normal(size=3)
        axis /= np.linalg.norm(axis)
        width = rng.choice([0.05, 0.2, 0.6])
        near = rng.uniform(-0.1, 0.1, (3, 3))  # on the target
        far = axis * rng.uniform(5, 20) + width * rng.normal(size=(int(rng.integers(3, 9)), 3)) * 10
        q = np.vstack([near, far])
        points.append(q[ConvexHull(q).vertices])
    for i in range(5, n, 9):  # a set grown from another: it holds it
        j = int(rng.integers(0, n))
        c = points[j].mean(axis=0)
        points[i] = c + (points[j] - c) * rng.uniform(1.01, 1.5)
    eqs = [_hull_rows(q) for q in points]
    points, eqs, want = _by_the_rule(points, eqs, tol)
    saved = subdivide.CONTAIN_BLOCK
    subdivide.CONTAIN_BLOCK = block
    try:
        got = subdivide.contained(points, eqs, tol)
    finally:
        subdivide.CONTAIN_BLOCK = saved
    assert want.sum() >= n // 20, "the draw nests too few sets to test the dropping"
    assert np.array_equal(got, want), (np.flatnonzero(got != want), int(want.sum()))


@st.composite
def region_sets(draw) -> list[N]:
    """Random convex regions, and CSG nodes over them (unions, intersections, differences)."""
    nodes = [N.convex(draw(polytope_points())) for _ in range(draw(st.integers(3, 30)))]
    for _ in range(draw(st.integers(0, 4))):
        op = draw(st.sampled_from(["union", "inter", "diff"]))
        base = N.convex(draw(polytope_points()))
        c = base.verts.mean(axis=0)
        other = N.convex(c + draw(polytope_points(scale=0.6)) - draw(polytope_points(scale=0.6)).mean(axis=0))
        node = N.of(op, [base, other])
        if op == "inter" and np.any(node.lo > node.hi):
            continue
        if op == "inter":
            node.lo = np.maximum(base.lo, other.lo)
            node.hi = np.minimum(base.hi, other.hi)
            if np.any(node.lo >= node.hi):
                continue
        nodes.append(node)
    return nodes


@settings(max_examples=12, **SETTINGS)
@given(nodes=region_sets(), leaf=st.integers(1, 6))
def test_subdivided_union_equals_the_plain_union(nodes, leaf):
    """The kd-tree union has the plain union's volume and shape. The shape is compared by
    point membership (the oracle's winding number on both meshes), not by boolean
    differences: manifold3d's difference of two solids whose surfaces coincide can leave a
    spurious sliver (on one generated set, want - got had 5.8e-4 while the two volumes were
    equal to 16 digits)."""
    info: dict = {}
    with pytest.MonkeyPatch.context() as m:
        m.setattr(subdivide, "SPLIT_GAIN", 1e9)  # split while more than ``leaf`` regions reach
        m.setattr(subdivide, "MAX_LEAVES", 48)
        got = subdivide.subdivided_union([nodes], workers=1, leaf_regions=leaf, stats=info)
    want = manifold3d.Manifold.batch_boolean([x.solid() for x in nodes], manifold3d.OpType.Add)
    assert got.status() == manifold3d.Error.NoError
    lo = np.min([x.lo for x in nodes], axis=0)
    hi = np.max([x.hi for x in nodes], axis=0)
    box = float(np.prod(hi - lo))
    assert abs(got.volume() - want.volume()) <= 1e-9 * box, (got.volume(), want.volume(), info)
    pts = np.random.default_rng(len(nodes)).uniform(lo, hi, size=(3000, 3))
    inside = []
    for m in (got, want):
        mesh = m.to_mesh64()
        w = oracle.winding_number(np.asarray(mesh.vert_properties)[:, :3], np.asarray(mesh.tri_verts), pts)
        inside.append(w)
    clear = (np.abs(inside[0] - 0.5) > 0.25) & (np.abs(inside[1] - 0.5) > 0.25)
    assert clear.mean() > 0.99  # points on the surfaces are few
    differ = clear & ((inside[0] > 0.5) != (inside[1] > 0.5))
    assert not differ.any(), (pts[differ][:3].tolist(), info)
    if len(nodes) > leaf:
        assert info["cells"] > 1, info  # the tree did split: the test is not of one cell


def _mesh_from(v: np.ndarray, f: np.ndarray) -> manifold3d.Manifold:
    return manifold3d.Manifold(manifold3d.Mesh64(vert_properties=np.array(v, order="C"),
                                                 tri_verts=np.array(f, dtype=np.uint64, order="C")))


def test_full_and_empty_cells():
    # two unit cubes far apart: a cell inside the first is full; the gap between them holds
    # no cell; the second is split where a third, small box pokes into it
    a = N.convex(np.array([[i, j, k] for i in (0, 4) for j in (0, 4) for k in (0, 4)], float))
    b = N.convex(np.array([[i, j, k] for i in (10, 11) for j in (0, 1) for k in (0, 1)], float))
    c = N.convex(np.array([[i, j, k] for i in (10.5, 12) for j in (0.5, 2) for k in (0.5, 2)], float))
    pieces = [subdivide.serialise(x) for x in (a, b, c)]
    with pytest.MonkeyPatch.context() as m:
        m.setattr(subdivide, "SPLIT_GAIN", 1e9)
        cells = subdivide.build_cells(pieces, np.zeros(3), np.array([12.0, 4, 4]), leaf_regions=1, max_leaves=64)
    full = [x for x in cells if x[2]]
    assert full, "no cell was found inside the big box"
    for lo, hi, _, idx in full:
        corners = subdivide.box_corners(lo, hi)
        assert any((corners @ p[4][:, :3].T - p[4][:, 3] <= 1e-12).all() for p in pieces), (lo, hi)
    # no cell lies wholly in the gap 4 < x < 10
    assert not any(lo[0] >= 4 and hi[0] <= 10 for lo, hi, _, _ in cells)
    got = subdivide.union_cells([(lo, hi, f, [pieces[i] for i in idx]) for lo, hi, f, idx in cells])
    total = manifold3d.Manifold.batch_boolean([_mesh_from(v, f) for v, f, _ in got if len(f)], manifold3d.OpType.Add)
    want = manifold3d.Manifold.batch_boolean([x.solid() for x in (a, b, c)], manifold3d.OpType.Add)
    assert abs(total.volume() - want.volume()) <= 1e-12 * want.volume()


def test_worker_processes_give_the_serial_answer(monkeypatch):
    rng = np.random.default_rng(5)
    nodes = [N.convex(rng.uniform(-1, 1, (8, 3)) * rng.uniform(0.2, 1.0) + rng.uniform(-3, 3, 3)) for _ in range(60)]
    serial = subdivide.subdivided_union([nodes], workers=1, leaf_regions=4)
    monkeypatch.setattr(subdivide, "PARALLEL_MIN_REGIONS", 0)
    seen: list[tuple[float, str]] = []
    parallel = subdivide.subdivided_union([nodes], workers=2, leaf_regions=4,
                                          progress=lambda f, s: seen.append((f, s)))
    assert abs(parallel.volume() - serial.volume()) <= 1e-12 * serial.volume()
    assert seen and seen[-1][0] == 1.0 and all(s == "union cells" for _, s in seen)
    assert [f for f, _ in seen] == sorted(f for f, _ in seen)


# ------------------------------------------------------------------ whole plans

def _plans(make):
    """The plan with the union as it was (every region, k-means clustered), as it is by
    default (contained regions dropped first), and with the kd-tree cells (small leaves
    split whatever the cost, so that the small scenes split too)."""
    with pytest.MonkeyPatch.context() as m:
        m.setattr(subdivide, "without_contained", lambda groups, tol, check=None: [list(g) for g in groups])
        old = make("clustered")
    default = make("clustered")
    with pytest.MonkeyPatch.context() as m:
        m.setattr(subdivide, "LEAF_REGIONS", 3)
        m.setattr(subdivide, "SPLIT_GAIN", 1e9)
        m.setattr(subdivide, "MAX_LEAVES", 32)
        cells = make("subdivided")
    return old, default, cells


def _same_volumes(plans, label):
    ws = plans[0].workspace
    tol = 1e-6 * ws.volume
    ref = plans[0]
    for name, p in zip(("culled", "cells"), plans[1:]):
        assert abs(p.visible_volume - ref.visible_volume) <= tol, (name, label, p.visible_volume, ref.visible_volume)
        assert abs(p.occluded_volume - ref.occluded_volume) <= tol, (name, label, p.occluded_volume, ref.occluded_volume)
        assert len(p.visible_region.faces) == 0 or p.visible_region.is_watertight, label


@pytest.mark.slow
@settings(max_examples=8, **SETTINGS)
@given(scene=rs.scenes())
def test_random_scene_plans_agree(scene):
    orig = planner.plan_visibility

    def make(union):
        with pytest.MonkeyPatch.context() as m:
            # plan_random_scene calls planner.plan_visibility: give it the union to use
            m.setattr(planner, "plan_visibility", lambda *a, **k: orig(*a, **{**k, "union": union, "workers": 1}))
            return plan_random_scene(scene)

    plans = _plans(make)
    label = "random scene " + scene.describe()
    _same_volumes(plans, label)
    rng = np.random.default_rng(zlib.crc32(scene.describe().encode()))
    check_plan_against_oracle(plans[2], [scene.target, *scene.target_holes], scene.normal,
                              scene.all_triangles(), scene.fixtures, label + " (cells)", rng)


SMALL_MESHES = ["angle_block.STL", "idler_riser.STL", "octagonal_pocket.stl", "round.stl"]


@pytest.mark.slow
@settings(max_examples=4, **SETTINGS)
@given(data=st.data())
def test_real_part_plans_agree(data, mesh_dir):
    name = data.draw(st.sampled_from(SMALL_MESHES), label="mesh")
    part = planner.load_part(mesh_dir / name)
    v = np.asarray(part.mesh.vertices)
    ext = np.ptp(part.bounds, axis=0)
    # faces of one loop of at most 16 corners with part of the mesh in front of them
    faces = [f for f in part.faces if len(f.loops) == 1 and len(f.loops[0]) <= 16
             and ((v - f.centroid) @ f.normal > 1e-3 * ext.max()).mean() >= 0.01]
    face = data.draw(st.sampled_from(sorted(faces, key=lambda f: f.id)), label="face")
    target = planner.Target.from_face(part, face.id)
    margin_lo = np.array([data.draw(_floats(0.2, 1.5)) for _ in range(3)]) * ext
    margin_hi = np.array([data.draw(_floats(0.2, 1.5)) for _ in range(3)]) * ext
    ws = planner.Workspace(part.bounds[0] - margin_lo, part.bounds[1] + margin_hi)

    def make(union):
        return planner.plan_visibility(part, target, workspace=ws, union=union, workers=1)

    plans = _plans(make)
    label = f"{name} face {face.id} ws {ws.to_dict()}"
    _same_volumes(plans, label)
    tris = np.asarray(part.mesh.triangles)
    rng = np.random.default_rng(face.id)
    check_plan_against_oracle(plans[2], [target.polygon, *target.holes], target.normal, tris, [part.mesh],
                              label + " (cells)", rng, min_checked=500)


# ------------------------------------------------------------------ convex regions on workers

@settings(max_examples=8, **SETTINGS)
@given(scene=rs.scenes(max_occluders=3))
def test_convex_regions_on_worker_processes_equal_the_plan_made_here(scene, monkeypatch_module):
    """planner.region makes a large plan's convex regions in chunks of jobs on worker
    processes (region.job_regions); forced onto two workers for any size, the plan has the
    same regions in the same order, bit for bit, hence the same volume, and passes the
    oracle."""
    from planner import region

    here = plan_random_scene(scene, workers=1)
    monkeypatch_module.setattr(region, "PARALLEL_MIN_JOBS", 0)
    try:
        there = plan_random_scene(scene, workers=2)
    finally:
        monkeypatch_module.undo()
    assert there.stats["convex_regions"] == here.stats["convex_regions"]
    assert len(there.regions) == len(here.regions)
    for a, b in zip(here.regions, there.regions):
        assert a.op == b.op and np.array_equal(a.lo, b.lo) and np.array_equal(a.hi, b.hi)
    assert there.visible_volume == here.visible_volume
    label = "workers scene " + scene.describe()
    rng = np.random.default_rng(zlib.crc32(scene.describe().encode()))
    check_plan_against_oracle(there, [scene.target, *scene.target_holes], scene.normal, scene.all_triangles(),
                              scene.fixtures, label, rng)


@pytest.fixture(scope="module")
def monkeypatch_module():
    mp = pytest.MonkeyPatch()
    yield mp
    mp.undo()



def test_clustered_union_on_worker_processes_gives_the_serial_solid(monkeypatch):
    """``booleans.union_local`` with a process pool unions the same k-means groups on the
    workers, level by level, and hands meshes back: the solid has the serial one's volume
    (to the 1e-9 that ``booleans.from_arrays`` allows a mesh read back) and genus."""
    from planner import booleans, pool
    from planner.csg import Node

    rng = np.random.default_rng(7)
    nodes = []
    for _ in range(320):  # past 4 x 7 groups of 7: at least two levels of groups
        v = rng.normal(size=(10, 3)) * rng.uniform(0.1, 0.5) + rng.uniform(-4, 4, 3)
        nodes.append(Node("convex", lo=v.min(axis=0), hi=v.max(axis=0), verts=v))
    anchors = np.array([n.verts.mean(axis=0) for n in nodes])
    assert len(booleans.union_levels(anchors)) >= 2
    serial = booleans.union_local(nodes, anchors)
    done = []
    on_pool = booleans._union_on
    monkeypatch.setattr(booleans, "_union_on", lambda *a: done.append(on_pool(*a)) or done[-1])
    parallel = booleans.union_local(nodes, anchors, pool.worker_pool(2))
    assert len(done) == 1  # made on the pool, not made again here after a TidiedMesh
    assert abs(parallel.volume() - serial.volume()) <= 1e-9 * serial.volume()
    assert parallel.genus() == serial.genus() and parallel.status() == manifold3d.Error.NoError
