"""An output-sensitive union of occluded regions: a kd-tree over the workspace, one small
union per leaf cell, the cells run in parallel worker processes.

The union of thousands of convex regions with one manifold3d ``batch_boolean`` (or in
k-means groups, ``planner.region._union_local``) costs more than the answer: every
intermediate union carries the whole arrangement of the regions it has met. Here the box
the regions occupy is cut into axis-aligned cells (a kd-tree: a cell is split while more
than :data:`LEAF_REGIONS` regions reach it, at the plane among the regions' bounding-box
faces and the middle that leaves the fewest regions per unit of surface on its two sides),
and each leaf unions only the regions that reach it, clipped to the cell:

- a convex region ``P`` (its polytope's vertices and hull facets) is clipped exactly: the
  vertices of ``P ∩ cell`` are among ``P``'s vertices inside the cell, the crossings of
  ``P``'s hull edges with the cell's six planes, and the stretches of the cell's twelve
  edges inside ``P`` (a vertex of ``P ∩ cell`` lies on three planes, each one of ``P``'s
  or the cell's); their convex hull is ``P ∩ cell``. A crossing with a cell plane is
  computed from the edge with its endpoints in a fixed order and then put exactly on the
  plane, so the two cells on either side of the plane get the same bits and their pieces
  meet without slivers;
- a CSG node (union, intersection, difference of convex leaves) is clipped leaf by leaf:
  ``cell ∩ (A ∪ B) = (cell ∩ A) ∪ (cell ∩ B)``, ``cell ∩ (A ∩ B)`` likewise, and
  ``cell ∩ (A − B) = (cell ∩ A) − (cell ∩ B)``;
- a cell whose eight corners all lie inside one convex region is occluded whole (the cell
  box), a cell that no region reaches is empty; both are decided without a boolean.

The leaf cells are interior-disjoint and their pieces meet on the cell planes, so the
union of the regions is the union of the cells' results, which manifold3d joins.

Every piece of work is a pure function of plain data (numpy arrays and tuples in, mesh
vertex and triangle arrays out: :func:`union_cells`), so it can run in a worker process
here (:func:`subdivided_union`, a ``ProcessPoolExecutor`` as wide as the cores this
process may use) or be sent to another machine. Small problems and ``workers=1`` run in
this process.
"""

from __future__ import annotations

from concurrent.futures import Executor, as_completed
from typing import Any, Callable, Iterable, Sequence

import manifold3d
import numpy as np
from scipy.spatial import ConvexHull, QhullError

from planner import pool
from planner.convex import point_sets, sets_inside

#: a cell reached by more regions than this is split further
LEAF_REGIONS = 24
#: a cell is split only when that brings the surface-area cost below this fraction of
#: the cost of leaving it whole
SPLIT_GAIN = 0.9
#: deepest kd-tree level
MAX_DEPTH = 18
#: most leaf cells (the kd-tree stops splitting, largest count first, beyond this)
MAX_LEAVES = 8192
#: a cell narrower than this fraction of the root box's diagonal on its widest side is not
#: split
MIN_CELL = 1e-4
#: sets per block of :func:`contained` (its arrays are (sets so far, block)): at most this,
#: and so many that such an array holds at most :data:`CONTAIN_CELLS` entries (a holder
#: costs a few array calls per block: on the counter's whole face 2825, 30,333 regions, 512
#: took 18.5 s against 8.5 s)
CONTAIN_BLOCK = 4096
CONTAIN_CELLS = 2**27
#: holders between two of :func:`contained`'s budget checks within a block
CONTAIN_CHECK = 512
#: fewer regions than this are unioned in this process (worker start-up costs more)
PARALLEL_MIN_REGIONS = 600
#: a convex region inside another one but for this fraction of the regions' box diagonal
#: is left out of the union (the planner's own plane tolerance, ``planner.region.PLANE_TOL``)
CONTAIN_TOL = 1e-9
#: tasks per worker: enough to balance uneven cells and to report progress often
TASKS_PER_WORKER = 6

ProgressFn = Callable[[float, str], None]

# A serialised region is a tuple:
#   ("c", lo (3,), hi (3,), verts (k, 3), eqs (f, 4), edges (e, 2))   convex polytope
#   ("u" | "i" | "d", lo (3,), hi (3,), [children])   union / intersection / difference
#                                                     (the first child less the rest)
# eqs rows [n, d] with n · x <= d inside (the hull facets of verts); edges index verts.
Serial = tuple[Any, ...]


def serialise(node: Any) -> Serial | None:
    """The plain-data form of a region node (duck-typed: ``op`` in ``"convex"``,
    ``"union"``, ``"inter"``, ``"diff"``; ``verts`` (k, 3) for a convex node, ``parts`` for
    the others; ``lo``, ``hi`` (3,) its bounds, part units); None for a flat polytope."""
    if node.op == "convex":
        return convex_piece(np.asarray(node.verts, dtype=np.float64))
    kids = [serialise(p) for p in node.parts]
    tag = {"union": "u", "inter": "i", "diff": "d"}[node.op]
    if tag == "u":
        kids = [k for k in kids if k is not None]
        if not kids:
            return None
    elif tag == "i":
        if any(k is None for k in kids):
            return None
    else:
        if kids[0] is None:
            return None
        kids = [kids[0], *(k for k in kids[1:] if k is not None)]
    lo = np.asarray(node.lo, dtype=np.float64)
    hi = np.asarray(node.hi, dtype=np.float64)
    return (tag, lo, hi, kids)


def convex_piece(verts: np.ndarray) -> Serial | None:
    """The serialised convex hull of points (k, 3): its vertices, facets and edges; None
    when the points span no volume."""
    try:
        hull = ConvexHull(verts)
    except QhullError:
        return None
    keep = hull.vertices
    remap = np.full(len(verts), -1, dtype=np.int64)
    remap[keep] = np.arange(len(keep))
    v = np.ascontiguousarray(verts[keep])
    s = remap[hull.simplices]
    edges = np.unique(np.sort(np.vstack([s[:, [0, 1]], s[:, [1, 2]], s[:, [2, 0]]]), axis=1), axis=0)
    eqs = np.column_stack([hull.equations[:, :3], -hull.equations[:, 3]])
    return ("c", v.min(axis=0), v.max(axis=0), v, eqs, edges)


# ------------------------------------------------------------------ clipping to a cell

_CORNERS = np.array([[i, j, k] for i in (0, 1) for j in (0, 1) for k in (0, 1)], dtype=np.float64)
# the cell's twelve edges: the corner each starts at (12,), the axis it runs along (12,),
# and that axis as a mask (12, 3)
_EDGE_CORNER, _EDGE_AXIS = np.array([(c, ax) for ax in range(3) for c in range(8) if _CORNERS[c, ax] == 0]).T
_EDGE_MASK = np.eye(3, dtype=bool)[_EDGE_AXIS]


def box_corners(lo: np.ndarray, hi: np.ndarray) -> np.ndarray:
    """The eight corners (8, 3) of the box ``lo``–``hi``, each coordinate exactly one of
    the two bounds."""
    return np.where(_CORNERS > 0, hi, lo)


def clip_convex(piece: Serial, lo: np.ndarray, hi: np.ndarray) -> np.ndarray | None:
    """Points (m, 3) whose convex hull is the convex piece (:func:`convex_piece`) clipped
    to the box ``lo``–``hi``; None when nothing with volume can be left.

    Points on a box plane have that coordinate exactly equal to the plane's."""
    _, plo, phi, v, eqs, edges = piece
    if np.any(plo >= hi) or np.any(phi <= lo):
        return None
    if np.all(plo >= lo) and np.all(phi <= hi):
        return v
    out = [v[((v >= lo) & (v <= hi)).all(axis=1)]]
    a, b = v[edges[:, 0]], v[edges[:, 1]]
    for ax in range(3):
        planes = [s for s in (lo[ax], hi[ax]) if plo[ax] < s < phi[ax]]
        if not planes:
            continue
        # endpoints in a fixed order (low to high along the axis): the same crossing point
        # whichever side of the plane it is computed from
        swap = a[:, ax] > b[:, ax]
        p = np.where(swap[:, None], b, a)
        q = np.where(swap[:, None], a, b)
        others = [k for k in range(3) if k != ax]
        for s in planes:
            cross = (p[:, ax] < s) & (q[:, ax] > s)
            if not cross.any():
                continue
            pa, qa = p[cross], q[cross]
            t = (s - pa[:, ax]) / (qa[:, ax] - pa[:, ax])
            x = pa + t[:, None] * (qa - pa)
            x[:, ax] = s
            ok = ((x[:, others] >= lo[others]) & (x[:, others] <= hi[others])).all(axis=1)
            out.append(x[ok])
    # the cell's edges that pass through the piece's bounding box: their stretch inside it
    base = np.where(_CORNERS[_EDGE_CORNER] > 0, hi, lo)  # (12, 3) edge start points
    fixed = ~_EDGE_MASK
    near = (((base >= plo) & (base <= phi)) | ~fixed).all(axis=1)
    if near.any():
        a0, axes = base[near], _EDGE_AXIS[near]
        n, d = eqs[:, :3], eqs[:, 3]
        length = (hi - lo)[axes]
        rate = n[:, axes].T * length[:, None]  # (e, f)
        room = d[None, :] - a0 @ n.T  # (e, f)
        with np.errstate(divide="ignore", invalid="ignore"):
            ratio = room / rate
        t1 = np.minimum(np.where(rate > 0, ratio, np.inf).min(axis=1), 1.0)
        t0 = np.maximum(np.where(rate < 0, ratio, -np.inf).max(axis=1), 0.0)
        ok = (t0 <= t1) & ~((rate == 0) & (room < 0)).any(axis=1)
        if ok.any():
            a0, axes, length, t0, t1 = a0[ok], axes[ok], length[ok], t0[ok], t1[ok]
            rows = np.arange(len(a0))
            for t in (t0, t1):
                x = a0.copy()
                # the ends of the edge are the cell's corners, exactly
                x[rows, axes] = np.where(t == 1.0, hi[axes], np.where(t == 0.0, lo[axes], lo[axes] + t * length))
                out.append(x)
    pts = np.vstack(out)
    if len(pts) < 4:
        return None
    return pts


def _hull(points: np.ndarray) -> manifold3d.Manifold:
    """The convex hull of points (k, 3) as a solid: Qhull's triangles, turned outward.
    (manifold3d's own ``hull_points`` moves the hull by up to about 1e-7 of its volume on
    these thin regions, which would show as slivers between the pieces of two cells.)"""
    pts = np.ascontiguousarray(points, dtype=np.float64)
    try:
        hull = ConvexHull(pts)
    except QhullError:
        return manifold3d.Manifold()
    tri = hull.simplices.copy()
    a, b, c = pts[tri[:, 0]], pts[tri[:, 1]], pts[tri[:, 2]]
    inward = np.einsum("ij,ij->i", np.cross(b - a, c - a), hull.equations[:, :3]) < 0
    tri[inward] = tri[inward][:, ::-1]
    used = np.unique(tri)
    remap = np.full(len(pts), -1, dtype=np.int64)
    remap[used] = np.arange(len(used))
    try:
        m = manifold3d.Manifold(manifold3d.Mesh64(vert_properties=np.ascontiguousarray(pts[used]),
                                                  tri_verts=np.ascontiguousarray(remap[tri], dtype=np.uint64)))
    except Exception:  # noqa: BLE001 - manifold3d raises plain RuntimeError variants
        m = None
    if m is None or m.status() != manifold3d.Error.NoError:
        return manifold3d.Manifold.hull_points(pts)
    return m


def _add(parts: list[manifold3d.Manifold]) -> manifold3d.Manifold:
    if not parts:
        return manifold3d.Manifold()
    return manifold3d.Manifold.batch_boolean(parts, manifold3d.OpType.Add)


def clip_solid(piece: Serial, lo: np.ndarray, hi: np.ndarray) -> manifold3d.Manifold:
    """The serialised region clipped to the box ``lo``–``hi``, as a manifold3d solid."""
    tag = piece[0]
    plo, phi = piece[1], piece[2]
    if np.any(plo >= hi) or np.any(phi <= lo):
        return manifold3d.Manifold()
    if tag == "c":
        pts = clip_convex(piece, lo, hi)
        return manifold3d.Manifold() if pts is None else _hull(pts)
    kids = piece[3]
    if tag == "u":
        return _add([m for k in kids if not (m := clip_solid(k, lo, hi)).is_empty()])
    if tag == "i":
        parts = []
        for k in kids:
            m = clip_solid(k, lo, hi)
            if m.is_empty():
                return m
            parts.append(m)
        return manifold3d.Manifold.batch_boolean(parts, manifold3d.OpType.Intersect)
    head = clip_solid(kids[0], lo, hi)
    if head.is_empty():
        return head
    rest = [m for k in kids[1:] if not (m := clip_solid(k, lo, hi)).is_empty()]
    return head - _add(rest) if rest else head


#: the 13 directions along which :func:`contained` compares supports (a DOP26: the axes, the
#: cube's diagonals and its faces' diagonals)
_DOP_DIRECTIONS = np.array([[1, 0, 0], [0, 1, 0], [0, 0, 1], [1, 1, 1], [1, 1, -1], [1, -1, 1], [-1, 1, 1],
                            [1, 1, 0], [1, -1, 0], [1, 0, 1], [1, 0, -1], [0, 1, 1], [0, 1, -1]], dtype=np.float64)
_DOP_DIRECTIONS /= np.linalg.norm(_DOP_DIRECTIONS, axis=1)[:, None]


def contained(points: list[np.ndarray], eqs: list[np.ndarray], tol: float,
              check: Callable[[], None] | None = None) -> np.ndarray:
    """(n,) bool: which convex sets can be dropped from a union because another one holds
    them: set ``a`` (the hull of ``points[a]`` (k, 3)) is dropped when all its points lie
    within ``tol`` inside the facets ``eqs[b]`` (f, 4: unit normal and offset, inside where
    ``normal · x - offset <= tol``) of a set ``b`` that comes before it (the caller orders
    them, largest first, so that of two equal sets one stays; every dropped set then lies
    in a kept one).

    A set counts as held only when its bounding box, and its supports along 13 directions
    (:data:`_DOP_DIRECTIONS`, a DOP26 of which the box is three), lie within ``tol`` inside
    the holder's: a point within ``tol`` of a facet can pass a sharp vertex's support by
    more, so near-equal sets may stay that the rule alone would drop (the union is the same).
    Each holder ``b`` tests those sets first at their *probes*, the points extreme along an
    axis (at most six), and only the sets whose probes are all inside at all their points.
    Regions of one target reach from it to the workspace's walls and overlap at their first
    points: on the counter's whole face 2825 in the box 1.5 extents around it (30,333
    regions, 38 million pairs of nested boxes, 7 million of nested DOPs), 72 % of 484,582
    sampled pairs passed at a set's first point, 7 % at its probes (87 % of those nest), and
    the test that filtered by boxes and first points ran past 300 s (now 8.5 s).
    ``check()`` (a plan's budget, raising to stop) is called before each block of
    :data:`CONTAIN_BLOCK` sets and every :data:`CONTAIN_CHECK` holders within one: on the
    counter's whole face 2825 (30,000 regions) the test ran 80 s past a 40 s budget."""
    n = len(points)
    out = np.zeros(n, dtype=bool)
    if n < 2:
        return out
    lo = np.array([p.min(axis=0) for p in points])
    hi = np.array([p.max(axis=0) for p in points])
    every, first, count = point_sets(points)
    support = np.array([np.concatenate([(q := p @ _DOP_DIRECTIONS.T).max(axis=0), -q.min(axis=0)]) for p in points])
    probes = [p[np.unique(np.concatenate([p.argmin(axis=0), p.argmax(axis=0)]))] for p in points]
    p_every, p_first, p_count = point_sets(probes)
    block = max(1, min(CONTAIN_BLOCK, CONTAIN_CELLS // n))
    for s in range(1, n, block):  # blocks of a, to bound the (n, block) arrays
        if check is not None:
            check()
        a_idx = np.arange(s, min(n, s + block))
        m = int(a_idx[-1])  # the holders b < a: rows 0 .. m - 1
        # candidate pairs by bounding boxes: b's box holds a's, and b comes before a
        holds = np.ones((m, len(a_idx)), dtype=bool)
        for ax in range(3):
            holds &= lo[None, a_idx, ax] >= lo[:m, None, ax] - tol
            holds &= hi[None, a_idx, ax] <= hi[:m, None, ax] + tol
        holds &= np.arange(m)[:, None] < a_idx[None, :]
        # one holder b at a time, against all its candidates' points at once
        for j, b in enumerate(np.flatnonzero(holds.any(axis=1))):
            if check is not None and j % CONTAIN_CHECK == CONTAIN_CHECK - 1:
                check()
            cand = a_idx[holds[b] & ~out[a_idx]]
            cand = cand[(support[cand] <= support[b] + tol).all(axis=1)]
            if not len(cand):
                continue
            cand = cand[sets_inside(p_every, p_first, p_count, cand, eqs[b], tol)]
            if len(cand):
                out[cand[sets_inside(every, first, count, cand, eqs[b], tol)]] = True
    return out


def _volume_order(pieces: list[Serial]) -> list[int]:
    """Indices of the pieces, largest bounding box first (ties by index)."""
    size = [float(np.prod(p[2] - p[1])) for p in pieces]
    return sorted(range(len(pieces)), key=lambda i: (-size[i], i))


def _outer_points(node: Any) -> np.ndarray | None:
    """Points (k, 3) whose convex hull holds the region node (duck-typed as in
    :func:`serialise`), or None."""
    if node.op == "convex":
        return np.asarray(node.verts, dtype=np.float64)
    if node.op == "union":
        pts = [_outer_points(p) for p in node.parts]
        have = [p for p in pts if p is not None]
        return None if len(have) < len(pts) else np.vstack(have)
    return _outer_points(node.parts[0])  # a difference, or an intersection, lies in its first part


def without_contained(groups: Sequence[Sequence[Any]], tol: float,
                      check: Callable[[], None] | None = None) -> list[list[Any]]:
    """The groups of region nodes (duck-typed as in :func:`serialise`; e.g. one group per
    target piece) less every node that lies inside a convex node of any group (all of
    its hull's points within ``tol``, part units, inside the convex node's hull facets).
    The union of all the nodes is unchanged (but for ``tol``): of two equal nodes one
    stays. On the ADIS16480 sweep case 1,253 of 1,980 regions go. ``check()``: as in
    :func:`contained`."""
    flat = [(g, n) for g, nodes in enumerate(groups) for n in nodes]
    out: list[list[Any]] = [[] for _ in groups]
    if len(flat) < 2:
        for g, n in flat:
            out[g].append(n)
        return out
    pts = [_outer_points(n) for _, n in flat]
    size = [float(np.prod(np.asarray(n.hi) - np.asarray(n.lo))) for _, n in flat]
    # convex nodes first (they can hold others), largest first; then the rest
    order = sorted(range(len(flat)), key=lambda i: (flat[i][1].op != "convex", -size[i], i))
    usable = [i for i in order if pts[i] is not None]
    never = np.array([[0.0, 0.0, 0.0, -1.0]])  # a facet no point is inside (0 <= -1)
    eqs = []
    known = [p for i in usable if (p := pts[i]) is not None]
    for i, p in zip(usable, known):
        node = flat[i][1]
        if node.op != "convex":
            eqs.append(never)
        elif (rows := getattr(node, "rows", None)) is not None:
            # the node's own half-spaces, made unit (``tol`` is a distance): the same set
            # as its hull's facets, without a hull per node (about 0.3 ms each)
            rows = np.asarray(rows, dtype=np.float64)
            eqs.append(rows / np.linalg.norm(rows[:, :3], axis=1)[:, None])
        else:
            piece = convex_piece(p)
            eqs.append(never if piece is None else piece[4])
    gone = contained(known, eqs, tol, check)
    drop = {usable[k] for k in np.flatnonzero(gone)}
    for i, (g, n) in enumerate(flat):
        if i not in drop:
            out[g].append(n)
    return out


def _mesh_arrays(m: manifold3d.Manifold) -> tuple[np.ndarray, np.ndarray]:
    mesh = m.to_mesh64()
    # copies: the views share manifold3d's buffers (read-only, not accepted back by Mesh64)
    v = np.array(np.asarray(mesh.vert_properties)[:, :3], dtype=np.float64, order="C")
    f = np.array(np.asarray(mesh.tri_verts).reshape(-1, 3), dtype=np.int64, order="C")
    return v, f


def cell_solid(lo: np.ndarray, hi: np.ndarray, full: bool, pieces: list[Serial], tol: float = 0.0
               ) -> manifold3d.Manifold:
    """The union of the serialised regions ``pieces`` clipped to the cell ``lo``–``hi``
    (3,), part units; the cell box itself when ``full`` (the cell lies inside one of them).
    A convex piece whose part in the cell lies inside another convex piece (within ``tol``)
    is left out."""
    if full:
        return _hull(box_corners(lo, hi))
    order = _volume_order(pieces)
    conv = [i for i in order if pieces[i][0] == "c"]
    clipped = {i: clip_convex(pieces[i], lo, hi) for i in conv}
    kept = [(i, c) for i in conv if (c := clipped[i]) is not None]
    gone = contained([c for _, c in kept], [pieces[i][4] for i, _ in kept], tol)
    solids = [_hull(c) for (_, c), g in zip(kept, gone) if not g]
    solids += [clip_solid(p, lo, hi) for p in pieces if p[0] != "c"]
    return _add([x for x in solids if not x.is_empty()])


def union_cells(cells: Sequence[tuple[np.ndarray, np.ndarray, bool, list[Serial]]], tol: float = 0.0
                ) -> list[tuple[np.ndarray, np.ndarray, float]]:
    """:func:`cell_solid` of each cell ``(lo (3,), hi (3,), full, pieces)``, as a mesh:
    vertices (v, 3) float64, triangles (t, 3) int64 (both empty when the cell holds
    nothing), and the solid's volume (cubic part units), by which the receiver checks its
    copy. A pure function of its arguments (a unit of work for any executor)."""
    out = []
    for lo, hi, full, pieces in cells:
        m = cell_solid(lo, hi, full, pieces, tol)
        v, f = _mesh_arrays(m)
        out.append((v, f, float(m.volume())))
    return out


# ------------------------------------------------------------------ the kd-tree

def _facet_index(pieces: list[Serial]) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """Facets of the convex pieces stacked: rows (F, 4), the start of each convex piece's
    rows (c,), and the indices (c,) of the convex pieces in ``pieces``."""
    which = [i for i, p in enumerate(pieces) if p[0] == "c"]
    if not which:
        return np.zeros((0, 4)), np.zeros(0, dtype=np.int64), np.zeros(0, dtype=np.int64)
    rows = [pieces[i][4] for i in which]
    starts = np.cumsum([0] + [len(r) for r in rows[:-1]])
    return np.vstack(rows), starts, np.asarray(which, dtype=np.int64)


def _split_plane(lo: np.ndarray, hi: np.ndarray, rlo: np.ndarray, rhi: np.ndarray
                 ) -> tuple[int, float, float] | None:
    """The axis, coordinate and cost of the split of the cell ``lo``–``hi`` among the
    bounding-box faces ``rlo``, ``rhi`` (n, 3) of the regions reaching it and the cell's
    middle with the least surface-area cost: the regions on each side, each weighted by
    half that side's surface (not splitting costs n × half the cell's surface)."""
    ext = hi - lo
    best = None
    for ax in range(3):
        if ext[ax] <= 0:
            continue
        cand = np.concatenate([rlo[:, ax], rhi[:, ax], [0.5 * (lo[ax] + hi[ax])]])
        cand = cand[(cand > lo[ax] + 1e-3 * ext[ax]) & (cand < hi[ax] - 1e-3 * ext[ax])]
        if len(cand) == 0:
            continue
        cand = np.unique(cand)
        if len(cand) > 64:
            cand = cand[np.linspace(0, len(cand) - 1, 64).astype(np.int64)]
        slo, shi = np.sort(rlo[:, ax]), np.sort(rhi[:, ax])
        n_left = np.searchsorted(slo, cand, side="left")  # regions starting below s
        n_right = len(shi) - np.searchsorted(shi, cand, side="right")  # ending above s
        o1, o2 = [k for k in range(3) if k != ax]
        face = ext[o1] * ext[o2]
        side_l = (cand - lo[ax]) * (ext[o1] + ext[o2])
        side_r = (hi[ax] - cand) * (ext[o1] + ext[o2])
        cost = n_left * (face + side_l) + n_right * (face + side_r)
        k = int(np.argmin(cost))
        if best is None or cost[k] < best[0]:
            best = (float(cost[k]), ax, float(cand[k]))
    return None if best is None else (best[1], best[2], best[0])


def build_cells(pieces: list[Serial], lo: np.ndarray, hi: np.ndarray,
                leaf_regions: int | None = None, max_depth: int | None = None,
                max_leaves: int | None = None) -> list[tuple[np.ndarray, np.ndarray, bool, list[int]]]:
    """The kd-tree's leaf cells over the box ``lo``–``hi`` (3,), part units: ``(cell lo,
    cell hi, full, indices of the pieces that reach it)``; cells no piece reaches are
    left out. A convex piece reaches a cell unless its bounding box misses it or one of its
    facets has all eight corners outside; ``full`` when all eight corners lie inside one
    convex piece."""
    blo = np.array([p[1] for p in pieces]).reshape(-1, 3)
    bhi = np.array([p[2] for p in pieces]).reshape(-1, 3)
    frows, fstarts, fwhich = _facet_index(pieces)
    facet_owner = np.repeat(np.arange(len(fwhich)), np.diff(np.append(fstarts, len(frows))))
    convex_slot = np.full(len(pieces), -1, dtype=np.int64)
    convex_slot[fwhich] = np.arange(len(fwhich))
    min_size = MIN_CELL * float(np.linalg.norm(hi - lo))
    leaf_regions = LEAF_REGIONS if leaf_regions is None else leaf_regions
    max_depth = MAX_DEPTH if max_depth is None else max_depth
    max_leaves = MAX_LEAVES if max_leaves is None else max_leaves

    def reach(clo: np.ndarray, chi: np.ndarray, idx: np.ndarray) -> tuple[np.ndarray, bool]:
        idx = idx[((blo[idx] < chi) & (bhi[idx] > clo)).all(axis=1)]
        slots = convex_slot[idx]
        conv = slots >= 0
        if not conv.any():
            return idx, False
        corners = box_corners(clo, chi)
        sel = np.isin(facet_owner, slots[conv])
        rows = frows[sel]
        owner = facet_owner[sel]
        d = corners @ rows[:, :3].T - rows[:, 3]  # (8, f)
        out_all = (d > 0).all(axis=0)
        in_all = (d <= 0).all(axis=0)
        # per convex piece: some facet with every corner outside (misses), or every facet
        # with every corner inside (holds the cell)
        uniq, first = np.unique(owner, return_index=True)
        miss = np.logical_or.reduceat(out_all, first)
        full = np.logical_and.reduceat(in_all, first)
        missing = np.zeros(len(fwhich), dtype=bool)
        missing[uniq[miss]] = True
        if full.any():
            return idx, True
        keep = ~(conv & missing[np.maximum(slots, 0)])
        return idx[keep], False

    leaves: list[tuple[np.ndarray, np.ndarray, bool, list[int]]] = []
    idx0, full0 = reach(lo, hi, np.arange(len(pieces)))
    pending = [(lo, hi, idx0, full0, 0)]
    while pending:
        # split the most crowded cell first, so that the leaf budget goes where it counts
        pending.sort(key=lambda c: len(c[2]))
        clo, chi, idx, full, depth = pending.pop()
        if len(idx) == 0:
            continue
        if (full or len(idx) <= leaf_regions or depth >= max_depth
                or len(leaves) + len(pending) + 2 > max_leaves
                or float(np.max(chi - clo)) < min_size):
            leaves.append((clo, chi, full, idx.tolist()))
            continue
        plane = _split_plane(clo, chi, blo[idx], bhi[idx])
        ext = chi - clo
        keep = len(idx) * float(ext[0] * ext[1] + ext[1] * ext[2] + ext[0] * ext[2])
        if plane is None or plane[2] >= SPLIT_GAIN * keep:
            # the regions overlap across the cell: splitting would only repeat them
            leaves.append((clo, chi, full, idx.tolist()))
            continue
        ax, s, _ = plane
        left_hi = chi.copy()
        left_hi[ax] = s
        right_lo = clo.copy()
        right_lo[ax] = s
        for a, b in ((clo, left_hi), (right_lo, chi)):
            sub, f = reach(a, b, idx)
            if len(sub):
                pending.append((a, b, sub, f, depth + 1))
    return leaves


# ------------------------------------------------------------------ running the pieces

def _batches(leaves: list[tuple[np.ndarray, np.ndarray, bool, list[Serial]]], n: int
             ) -> list[list[tuple[np.ndarray, np.ndarray, bool, list[Serial]]]]:
    """The leaves in ``n`` batches of about equal work (pieces per cell), heaviest first."""
    order = sorted(range(len(leaves)), key=lambda i: -len(leaves[i][3]))
    load = [0] * n
    out: list[list[Any]] = [[] for _ in range(n)]
    for i in order:
        k = int(np.argmin(load))
        out[k].append(leaves[i])
        load[k] += 1 + len(leaves[i][3])
    return [b for b in out if b]


def subdivided_union(groups: Iterable[Iterable[Any]], workers: int | None = None,
                     executor: Executor | None = None, progress: ProgressFn | None = None,
                     leaf_regions: int | None = None,
                     stats: dict[str, Any] | None = None) -> manifold3d.Manifold:
    """The union of the region nodes (see :func:`serialise`) in all ``groups`` (e.g. one
    group per target piece) as one manifold3d solid, part units: per leaf cell of
    :func:`build_cells`, then joined.

    ``workers``: processes to use (default: the cores this process may run on); 1, or
    fewer than :data:`PARALLEL_MIN_REGIONS` regions, runs here. ``executor``: any
    ``concurrent.futures.Executor`` to run :func:`union_cells` on instead of the local
    pool. ``progress(fraction, stage)`` is called as the batches finish. ``stats``, when
    given, receives the counts (regions, leaf cells, full cells, region-cell pairs)."""
    report = progress or (lambda frac, stage: None)
    pieces = [s for nodes in groups for n in nodes if (s := serialise(n)) is not None]
    if not pieces:
        return manifold3d.Manifold()
    lo = np.min([p[1] for p in pieces], axis=0)
    hi = np.max([p[2] for p in pieces], axis=0)
    tol = CONTAIN_TOL * float(np.linalg.norm(hi - lo))
    n_regions = len(pieces)
    cells = build_cells(pieces, lo, hi, leaf_regions=LEAF_REGIONS if leaf_regions is None else leaf_regions)
    leaves = [(a, b, full, [] if full else [pieces[i] for i in idx]) for a, b, full, idx in cells]
    if stats is not None:
        stats.update(regions=n_regions, cells=len(leaves), cells_full=sum(c[2] for c in cells),
                     cell_regions=sum(len(c[3]) for c in leaves))
    workers = pool.available_cores() if workers is None else max(1, int(workers))
    solids: list[manifold3d.Manifold] = []
    if executor is None and (workers == 1 or len(pieces) < PARALLEL_MIN_REGIONS or not pool.can_start_workers()):
        batches = _batches(leaves, max(1, min(len(leaves), 4 * TASKS_PER_WORKER)))
        for k, batch in enumerate(batches):
            solids.extend(m for c in batch if not (m := cell_solid(*c, tol)).is_empty())
            report((k + 1) / len(batches), "union cells")
    else:
        runner = executor or pool.worker_pool(workers)
        batches = _batches(leaves, max(1, min(len(leaves), TASKS_PER_WORKER * workers)))
        futures = {runner.submit(union_cells, b, tol): b for b in batches}
        redone = 0
        for k, fut in enumerate(as_completed(futures)):
            for cell, (v, f, vol) in zip(futures[fut], fut.result()):
                if not len(f):
                    continue
                m = manifold3d.Manifold(manifold3d.Mesh64(vert_properties=np.array(v, dtype=np.float64, order="C"),
                                                          tri_verts=np.array(f, dtype=np.uint64, order="C")))
                # manifold3d tidies a mesh it is given (it may collapse a needle triangle and
                # move the solid): a copy that lost volume is made again here, whole
                if abs(m.volume() - vol) > 1e-12 * float(np.prod(cell[1] - cell[0])):
                    m = cell_solid(*cell, tol)
                    redone += 1
                solids.append(m)
            report((k + 1) / len(futures), "union cells")
        if stats is not None:
            stats["cells_redone"] = redone
    return _add(solids)
