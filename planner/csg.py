"""Regions as small CSG expressions over convex half-space sets, and their evaluation.

A :class:`Node` is exact: :meth:`Node.holds` tests points on the half-spaces themselves;
:meth:`Node.manifold` turns it into a manifold3d solid (:mod:`planner.booleans`) for the
meshes of a plan.
"""

from __future__ import annotations

from concurrent.futures import Executor
from dataclasses import dataclass, field
from typing import Any, Callable, Iterable, Sequence

import manifold3d
import numpy as np
import trimesh
from scipy.spatial import ConvexHull, QhullError

from planner.booleans import UNION_GROUP, manifold_hull, union, union_local
from planner.convex import clip_polytope, polytope_vertices
from planner.subdivide import clip_solid, serialise
from planner.winding import winding_number


@dataclass
class Node:
    """A region as a small CSG expression over convex half-space sets.

    ``op`` is ``"convex"`` (``rows`` (q, 4), ``verts`` (k, 3) its polytope's vertices),
    ``"union"`` or ``"inter"`` (intersection) of ``parts``, or ``"diff"``: ``parts[0]`` minus
    the union of ``parts[1:]``.
    ``lo``, ``hi`` (3,) bound the region. ``seal``: the region is a silhouette face's slab
    (``planner.occlusion.PlanContext.slab``), which lies along the part's surface.
    """

    op: str
    lo: np.ndarray
    hi: np.ndarray
    rows: np.ndarray | None = None
    verts: np.ndarray | None = None
    parts: list[Node] = field(default_factory=list)
    seal: bool = False

    def count(self) -> int:
        """Number of convex leaves."""
        return 1 if self.op == "convex" else sum(p.count() for p in self.parts)

    def manifold(self, check: Callable[[], None] | None = None) -> manifold3d.Manifold:
        """The region as a manifold3d solid; ``check()`` (a plan's budget) is called between
        the unions of a large difference's subtracted parts."""
        if self.op == "convex":
            assert self.verts is not None  # a convex node always has its vertices
            return manifold_hull(self.verts)
        if self.op == "union":
            return union([p.manifold(check) for p in self.parts])
        if self.op == "inter":
            return manifold3d.Manifold.batch_boolean([p.manifold(check) for p in self.parts],
                                                     manifold3d.OpType.Intersect)
        rest = self.parts[1:]
        if len(rest) > 2 * UNION_GROUP:
            return self.parts[0].manifold(check) - union_nodes(rest, 0.5 * (self.lo + self.hi), check=check)
        return self.parts[0].manifold(check) - union([p.manifold(check) for p in rest])

    def holds(self, pts: np.ndarray, tol: float, inclusive: bool = True) -> np.ndarray:
        """(n,) bool: points (n, 3) in the region; on its boundary (within ``tol``) they count
        as inside when ``inclusive``, outside otherwise (subtracted parts flip this, so a
        boundary point is always counted occluded)."""
        out = np.zeros(len(pts), dtype=bool)
        near = ((pts >= self.lo - tol) & (pts <= self.hi + tol)).all(axis=1)
        if not near.any():
            return out
        q = pts[near]
        if self.op == "convex":
            assert self.rows is not None  # a convex node always has its half-spaces
            d = (q @ self.rows[:, :3].T - self.rows[:, 3]).max(axis=1)
            res = d <= tol if inclusive else d <= -tol
        elif self.op == "union":
            res = np.zeros(len(q), dtype=bool)
            for p in self.parts:
                res |= p.holds(q, tol, inclusive)
        elif self.op == "inter":
            res = np.ones(len(q), dtype=bool)
            for p in self.parts:
                if res.any():
                    res[res] = p.holds(q[res], tol, inclusive)
        else:
            res = self.parts[0].holds(q, tol, inclusive)
            for p in self.parts[1:]:
                if res.any():
                    res &= ~p.holds(q, tol, not inclusive)
        out[near] = res
        return out

    def to_summary(self) -> dict[str, Any]:
        """Operation counts, for the JSON result."""
        if self.op == "convex":
            assert self.rows is not None
            return {"op": "convex", "planes": int(len(self.rows))}
        return {"op": self.op, "parts": [p.to_summary() for p in self.parts]}


def convex_node(rows: np.ndarray | None, front: np.ndarray, tol: float,
                hint: np.ndarray | None = None) -> Node | None:
    """A convex node from half-spaces (q, 4), clipped to ``front`` (the workspace in front of
    the target); None when the region is empty or flat. ``hint``: a likely interior point."""
    if rows is None:
        return None
    rows = np.vstack([rows, front])
    verts = polytope_vertices(rows, tol, hint)
    if verts is None:
        return None
    # snap vertices onto the workspace box and target plane they lie on, so that regions
    # that share those planes meet them exactly (else the booleans leave paper-thin slivers
    # along the box faces)
    dist = verts @ front[:, :3].T - front[:, 3]
    for k in range(len(front)):
        on = np.abs(dist[:, k]) <= tol
        if on.any():
            verts[on] -= dist[on, k][:, None] * front[k, :3]
    return Node("convex", rows=rows, verts=verts, lo=verts.min(axis=0), hi=verts.max(axis=0))


def hull_node(points: np.ndarray, front: np.ndarray, tol: float) -> Node | None:
    """The convex hull of points (n, 3) as a convex node, clipped to ``front`` (the workspace
    in front of the target); None when nothing with volume is left.

    The clipped hull's vertices are found from the points, not by intersecting half-spaces
    as :func:`convex_node` does (for a thin hull, a silhouette face's slab
    ``planner.occlusion.PlanContext.slab``, that search would enumerate every triple of its
    planes): for each plane of ``front`` that the points cross, the points inside and the
    plane's crossings of the segments from each of them to each point outside. The hull of
    those is the hull clipped to the plane: each of its vertices on the plane lies on an
    edge of the hull from a vertex inside to one outside. Points within ``tol`` of a plane
    of ``front`` are moved onto it, as :func:`convex_node` moves its vertices."""
    try:
        hull = ConvexHull(np.asarray(points, dtype=np.float64))
    except QhullError:
        return None
    rows = np.column_stack([hull.equations[:, :3], -hull.equations[:, 3]])
    for n, d in zip(front[:, :3], front[:, 3]):
        pts = hull.points[hull.vertices]
        if (pts @ n - d).max() < -tol:
            continue
        pts = clip_polytope(pts, -n, -d)  # n · x <= d
        if not len(pts):
            return None
        r = pts @ n - d
        on = np.abs(r) <= tol
        pts[on] -= r[on, None] * n
        try:
            # the next plane cuts this hull's vertices only (the crossings of every pair
            # would multiply plane by plane)
            hull = ConvexHull(pts)
        except QhullError:
            return None  # flat: no volume
    if hull.volume <= tol**3:
        return None
    verts = hull.points[hull.vertices]
    return Node("convex", rows=np.vstack([rows, front]), verts=verts, lo=verts.min(axis=0), hi=verts.max(axis=0))


def union_node(nodes: Iterable[Node | None]) -> Node | None:
    """The union of the non-empty nodes, or None."""
    parts = [n for n in nodes if n is not None]
    if not parts:
        return None
    if len(parts) == 1:
        return parts[0]
    return Node("union", parts=parts, lo=np.min([p.lo for p in parts], axis=0),
                hi=np.max([p.hi for p in parts], axis=0))


def inter_node(nodes: Iterable[Node | None]) -> Node | None:
    """The intersection of the nodes; None when one of them is empty (None) or their bounds
    do not meet."""
    given = list(nodes)
    parts = [n for n in given if n is not None]
    if not parts or len(parts) < len(given):
        return None
    if len(parts) == 1:
        return parts[0]
    lo = np.max([p.lo for p in parts], axis=0)
    hi = np.min([p.hi for p in parts], axis=0)
    if np.any(lo > hi):
        return None
    return Node("inter", parts=parts, lo=lo, hi=hi)


def diff_node(a: Node | None, subtract: Iterable[Node | None]) -> Node | None:
    """``a`` minus the union of the non-empty ``subtract`` nodes that meet its bounds."""
    if a is None:
        return None
    bs = [b for b in subtract if b is not None and np.all(b.lo <= a.hi) and np.all(b.hi >= a.lo)]
    if not bs:
        return a
    return Node("diff", parts=[a, *bs], lo=a.lo, hi=a.hi)


def union_nodes(nodes: list[Node], centre: np.ndarray, runner: Executor | None = None,
                check: Callable[[], None] | None = None) -> manifold3d.Manifold:
    """The union of the nodes' solids, neighbours first (:func:`planner.booleans.union_local`,
    its groups on the processes of ``runner`` when given, ``check()`` between them), each
    anchored at its point nearest ``centre`` (3,): where a region leaves its occluder."""
    if len(nodes) <= 2 * UNION_GROUP:
        return union([n.manifold(check) for n in nodes])
    anchors = np.array([anchor(n, centre) for n in nodes])
    return union_local(nodes, anchors, runner, check)


def anchor(node: Node, centre: np.ndarray) -> np.ndarray:
    """The vertex (3,) nearest ``centre`` (3,) of the node's first convex leaf."""
    while node.op != "convex":
        node = node.parts[0]
    verts = node.verts
    assert verts is not None
    return np.asarray(verts[np.argmin(np.linalg.norm(verts - centre, axis=1))])


def any_convex(nodes: list[Node], q: np.ndarray, tol: float) -> np.ndarray:
    """(n,) bool: points (n, 3) inside (within ``tol``) any of the convex ``nodes``."""
    lo = np.array([n.lo for n in nodes])
    hi = np.array([n.hi for n in nodes])
    out = np.zeros(len(q), dtype=bool)
    for chunk in np.array_split(np.arange(len(q)), max(1, len(q) // 256)):
        if len(chunk) == 0:
            continue
        pts = q[chunk]
        near = np.asarray(((pts[:, None, :] >= lo[None] - tol) & (pts[:, None, :] <= hi[None] + tol)).all(axis=2))
        cand = np.flatnonzero(near.any(axis=0))
        if len(cand) == 0:
            continue
        sub = [_rows(nodes[c]) for c in cand]
        r = np.vstack(sub)
        s = np.cumsum(np.array([0] + [len(x) for x in sub[:-1]]))
        worst = np.maximum.reduceat(pts @ r[:, :3].T - r[:, 3], s, axis=1)
        out[chunk] = ((worst <= tol) & near[:, cand]).any(axis=1)
    return out


#: most boundary triangles of a union's complement probed by :func:`lost` (beyond the
#: largest of each component), drawn evenly with a fixed seed
LOST_PROBES = 128
#: how far (× ``tol``) inside the complement a probe lies
LOST_DEPTH = 1000.0


def lost(free: manifold3d.Manifold, nodes: list[Node], tol: float,
         solids: Sequence[trimesh.Trimesh] = (), min_volume: float = 0.0) -> tuple[list[Node], list[int]]:
    """What a union of ``nodes`` (and of the closed meshes ``solids``) lost, found from
    ``free``, the solid the union should have left out (a workspace less that union): the
    nodes, and the indices of the solids, that hold a point probed inside ``free``.

    The probes lie :data:`LOST_DEPTH` × ``tol`` inside ``free`` from the centroids of its
    boundary triangles: the largest of each component (of more than ``min_volume`` cubic
    part units: a sliver is dropped from the plan anyway) and :data:`LOST_PROBES` more drawn
    evenly. A probe counts when it lies more than ``tol`` inside a node (or inside a solid,
    by the winding number) and inside ``free`` (by the winding number of its component): a
    film of ``free`` thinner than the probe's depth, which the booleans' rounding leaves
    between regions, does not. So a piece lost whole (a component of ``free`` of its own,
    thicker than that depth) is always found, and a piece lost beside the regions kept (its
    space bounded by theirs) where a probe falls in it; a lost piece that touches no kept
    region nor free boundary is not.

    Why: manifold3d's union of many convex solids once left out most of one. Ten occluded
    regions of ``fixed_top.ply`` united in one batch came out 3,300 cubic units short of the
    same regions united one by one (the part 10,000 extents from the origin, turned), and
    the plan's meshes called that piece visible. Empty when nothing is lost."""
    rng = np.random.default_rng(0)
    meshes: list[trimesh.Trimesh] = []
    for piece in free.decompose():
        if piece.volume() <= min_volume:
            continue
        m = piece.to_mesh64()
        if len(m.tri_verts):
            meshes.append(trimesh.Trimesh(np.asarray(m.vert_properties, dtype=np.float64)[:, :3],
                                          np.asarray(m.tri_verts, dtype=np.int64), process=False))
    if not meshes:
        return [], []
    owner = np.concatenate([np.full(len(m.faces), k) for k, m in enumerate(meshes)])
    t_all = np.concatenate([np.asarray(m.triangles) for m in meshes])
    cross = np.cross(t_all[:, 1] - t_all[:, 0], t_all[:, 2] - t_all[:, 0])
    area = np.linalg.norm(cross, axis=1)
    starts = np.cumsum([0] + [len(m.faces) for m in meshes[:-1]])
    largest = [int(s + np.argmax(area[s:s + len(m.faces)])) for s, m in zip(starts, meshes)]
    pick = np.arange(len(t_all)) if len(t_all) <= LOST_PROBES else \
        np.union1d(largest, rng.choice(len(t_all), LOST_PROBES, replace=False))
    pick = pick[area[pick] > 0]
    q = t_all[pick].mean(axis=1) - cross[pick] / area[pick, None] * (LOST_DEPTH * tol)
    convex = [n for n in nodes if n.op == "convex"]
    hit = any_convex(convex, q, -tol) if convex else np.zeros(len(q), dtype=bool)
    for n in nodes:
        if n.op != "convex":
            hit |= n.holds(q, tol, inclusive=False)
    inside_solid = [winding_number(m, q) > 0.5 for m in solids]
    for w in inside_solid:
        hit |= w
    for k in np.unique(owner[pick[hit]]):  # and inside free: not a film thinner than the depth
        sub = np.flatnonzero(hit & (owner[pick] == k))
        hit[sub] = winding_number(meshes[k], q[sub]) > 0.5
    if not hit.any():
        return [], []
    q = q[hit]
    return ([n for n in nodes if n.holds(q, tol, inclusive=False).any()],
            [i for i, w in enumerate(inside_solid) if w[hit].any()])


def _rows(node: Node) -> np.ndarray:
    assert node.rows is not None, "a convex node has half-spaces"
    return node.rows


def convex_volume(node: Node | None) -> float:
    """Volume of a convex node (cubic part units; 0 for None or a flat one)."""
    if node is None:
        return 0.0
    try:
        return float(ConvexHull(node.verts).volume)
    except QhullError:
        return 0.0


def union_leaves(nodes: Iterable[Node]) -> list[Node]:
    """The nodes with every union node replaced by its parts, recursively: the same union,
    as the convex leaves and the differences and intersections it holds."""
    out: list[Node] = []
    stack = list(nodes)[::-1]
    while stack:
        n = stack.pop()
        if n.op == "union":
            stack.extend(n.parts[::-1])
        else:
            out.append(n)
    return out


#: convex regions in the first batch that :func:`union_shrinking` joins whole; each later
#: batch holds twice as many as the last
SHRINK_FIRST = 256
#: most viewing-region components whose boxes clip a batch one by one (past it: one box of
#: all of them)
SHRINK_BOXES = 32
#: margin (× the front box's diagonal) by which a component's box is grown before it clips
SHRINK_MARGIN = 1e-6
#: boxes holding more than this share of the front box's volume do not clip (the regions
#: that meet one are joined whole)
SHRINK_CLIP_SHARE = 0.5


def union_shrinking(nodes: list[Node], start: manifold3d.Manifold | None, front_box: manifold3d.Manifold,
                    centre: np.ndarray, check: Callable[[], None] | None = None) -> manifold3d.Manifold:
    """``(start ∪ nodes) ∩ front_box``, at a cost that follows what is left visible rather
    than the regions' arrangement.

    What is left visible, ``front_box`` less the union so far, is kept, not the union: the
    union's leaves (:func:`union_leaves`) are taken in batches, largest bounding box first,
    each batch as many leaves as hold its count of convex regions (a leaf that is a
    difference holds many: a target with holes as a whole); the first
    (:data:`SHRINK_FIRST` regions, unless ``start`` is given) is joined whole
    (:func:`union_nodes`), and each later one, twice the last, is clipped to the boxes of
    the visible components (a box per component, grown by :data:`SHRINK_MARGIN`; a region is
    clipped exactly, ``planner.subdivide.clip_solid``) and subtracted; a region that meets
    no box is left out. Outside those boxes nothing is visible, so the clipped regions remove
    exactly what the whole ones would. Once nothing is left visible the other regions are
    not looked at. A large face behind a target that it hides (``box_sides.STEP``, its third
    face whole: 11,089 regions of 20 faces that leave nothing visible) costs about its first
    batches. ``check()`` is called between batches (a plan's budget)."""
    leaves = union_leaves(nodes)
    size = np.array([float(np.prod(n.hi - n.lo)) for n in leaves])
    order = sorted(range(len(leaves)), key=lambda i: (-size[i], i))
    leaves = [leaves[i] for i in order]
    # the convex regions held by the leaves so far, in that order
    held = np.cumsum([n.count() for n in leaves])

    def upto(done: int, regions: int) -> int:
        """The end of the batch from leaf ``done`` that holds ``regions`` convex regions (at
        least one leaf)."""
        before = int(held[done - 1]) if done else 0
        return min(len(leaves), max(done + 1, int(np.searchsorted(held, before + regions, side="right"))))

    box = np.asarray(front_box.bounding_box(), dtype=np.float64)
    margin = SHRINK_MARGIN * float(np.linalg.norm(box[3:] - box[:3]))
    front_volume = float(np.prod(box[3:] - box[:3]))
    done, batch = 0, SHRINK_FIRST
    if start is None:
        done = upto(0, batch)
        vis = front_box - union_nodes(leaves[:done], centre, check=check)
        batch *= 2
    else:
        vis = front_box - start
    while done < len(leaves):
        if check is not None:
            check()
        part = leaves[done:upto(done, batch)]
        done += len(part)
        batch *= 2
        comps = vis.decompose()
        if not comps:
            break
        bounds = np.array([c.bounding_box() for c in comps], dtype=np.float64)
        if len(bounds) > SHRINK_BOXES:
            bounds = np.concatenate([bounds[:, :3].min(axis=0), bounds[:, 3:].max(axis=0)])[None]
        boxes = [(b[:3] - margin, b[3:] + margin) for b in bounds]
        # boxes that fill most of the front box would cut the regions for nothing
        whole = sum(float(np.prod(hi - lo)) for lo, hi in boxes) > SHRINK_CLIP_SHARE * front_volume
        pieces: list[Node] = []
        clipped: list[manifold3d.Manifold] = []
        for n in part:
            meets = [(lo, hi) for lo, hi in boxes if np.all(n.lo < hi) and np.all(n.hi > lo)]
            if meets and whole:
                pieces.append(n)
                continue
            s = serialise(n) if meets else None
            for lo, hi in meets:
                if s is not None and not (m := clip_solid(s, lo, hi)).is_empty():
                    clipped.append(m)
        if pieces or clipped:
            cut = union_nodes(pieces, centre, check=check) if pieces else manifold3d.Manifold()
            vis = vis - union([cut, *clipped])
            vis.volume()  # evaluated now: the next batch's boxes are read from it
    return front_box - vis
