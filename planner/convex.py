"""Convex visibility: the occluded region of a convex occluder and the viewing region
through a convex hole, for a convex target, as intersections of half-spaces.

A half-space set is an ``(q, 4)`` float64 array of rows ``[nx, ny, nz, d]``; a point ``x``
is inside when ``n · x <= d`` for every row (unit normals, so ``n · x - d`` is a signed
distance in part units). The facts used are in ``docs/algorithm-notes.md``:

- ``O(B, T)`` is the intersection, over the limiting separating planes of ``B`` and ``T``,
  of the closed half-space on ``B``'s side (planes through an edge of one polygon and a
  vertex of the other, the plane of ``B`` and the plane of ``T``);
- ``V(H, T)`` is bounded by the planes through an edge of ``H`` and a vertex of ``T`` that
  leave ``T`` and ``H`` on the same side, and by the plane of ``H``.
"""

from __future__ import annotations

from functools import lru_cache
from itertools import combinations

import numpy as np
from scipy.optimize import linprog
from scipy.spatial import ConvexHull, HalfspaceIntersection, QhullError

from planner.polygon import newell_normal


def cross(a: np.ndarray, b: np.ndarray) -> np.ndarray:
    """Cross product of (..., 3) arrays (broadcasting), without ``np.cross``'s overhead."""
    return np.stack([
        a[..., 1] * b[..., 2] - a[..., 2] * b[..., 1],
        a[..., 2] * b[..., 0] - a[..., 0] * b[..., 2],
        a[..., 0] * b[..., 1] - a[..., 1] * b[..., 0],
    ], axis=-1)


def clip_polygon(poly: np.ndarray, normal: np.ndarray, offset: float) -> np.ndarray:
    """Keep the part of a convex polygon (k, 3) where ``normal · x >= offset``
    (Sutherland–Hodgman); returns (j, 3), possibly empty."""
    h = poly @ normal - offset
    if h.min() >= 0:
        return poly
    if h.max() < 0:
        return poly[:0]
    out: list[np.ndarray] = []
    k = len(poly)
    for i in range(k):
        a, b = poly[i], poly[(i + 1) % k]
        ha, hb = h[i], h[(i + 1) % k]
        if ha >= 0:
            out.append(a)
        if (ha >= 0) != (hb >= 0):
            t = ha / (ha - hb)
            out.append(a + t * (b - a))
    return np.array(out, dtype=np.float64).reshape(-1, 3)


def _unit_rows(normals: np.ndarray, points: np.ndarray) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """Normalise plane normals (q, 3) through points (q, 3); returns normals, offsets and a
    mask of the non-degenerate planes."""
    length = np.linalg.norm(normals, axis=1)
    ok = length > 0
    n = np.zeros_like(normals)
    n[ok] = normals[ok] / length[ok, None]
    d = np.einsum("ij,ij->i", n, points)
    return n, d, ok


def occluded_halfspaces(
    occluder: np.ndarray, target: np.ndarray, target_normal: np.ndarray, *, tol: float, clip: float
) -> np.ndarray | None:
    """Half-spaces (q, 4) of ``O(B, T)`` for a convex occluder ``B`` (k, 3) and a convex target
    ``T`` (m, 3) with outward unit normal ``target_normal``.

    ``B`` is first clipped to ``clip`` in front of the target plane (only that part can
    block a sight line to a viewpoint in front of ``T``). Returns None when nothing of ``B``
    is left. ``tol`` is the distance below which a vertex counts as on a plane.
    """
    t_off = float(target[0] @ target_normal)
    b = clip_polygon(np.asarray(occluder, dtype=np.float64), target_normal, t_off + clip)
    if len(b) < 3:
        return None
    t = np.asarray(target, dtype=np.float64)
    nt, nb = len(t), len(b)
    t_next = np.roll(t, -1, axis=0)
    b_next = np.roll(b, -1, axis=0)
    # type 1: edge of T (a -> a') with vertex v of B; type 2: edge of B with vertex of T
    e_t = (t_next - t)[:, None, :]
    n1 = cross(e_t, b[None, :, :] - t[:, None, :]).reshape(-1, 3)
    p1 = np.repeat(t, nb, axis=0)
    e_b = (b_next - b)[:, None, :]
    n2 = cross(e_b, t[None, :, :] - b[:, None, :]).reshape(-1, 3)
    p2 = np.repeat(b, nt, axis=0)
    # type 3: the plane of B; type 4: the plane of T
    n3 = newell_normal(b)[None, :]
    normals = np.vstack([n1, n2, n3, target_normal[None, :]])
    points = np.vstack([p1, p2, b[:1], t[:1]])
    # the plane of T itself: B lies in front, so the region is the front half-space
    front = np.concatenate([-target_normal, [-t_off]])[None, :]
    return np.vstack([_separating_rows(normals, points, t, b, tol), front])


def _separating_rows(normals: np.ndarray, points: np.ndarray, t: np.ndarray, b: np.ndarray,
                     tol: float) -> np.ndarray:
    """Of the candidate planes (normals (q, 3) through points (q, 3)), those that separate
    the target's vertices ``t`` (m, 3) from the occluder's ``b`` (k, 3), as half-space rows
    (r, 4) on the occluder's side."""
    n, d, ok = _unit_rows(normals, points)
    n, d = n[ok], d[ok]
    s_t = t @ n.T - d  # (m, q)
    s_b = b @ n.T - d  # (k, q)
    # separating: T on one closed side, B on the other, and not both lying in the plane
    # (the plane of B itself has every B vertex on it and T strictly on one side)
    b_pos = (s_t.max(axis=0) <= tol) & (s_b.min(axis=0) >= -tol) & (
        (s_b.max(axis=0) > tol) | (s_t.min(axis=0) < -tol)
    )
    b_neg = (s_t.min(axis=0) >= -tol) & (s_b.max(axis=0) <= tol) & (
        (s_b.min(axis=0) < -tol) | (s_t.max(axis=0) > tol)
    )
    # B's side: for b_pos that is n · x >= d, i.e. (-n) · x <= -d
    rows_pos = np.column_stack([-n[b_pos], -d[b_pos]])
    rows_neg = np.column_stack([n[b_neg & ~b_pos], d[b_neg & ~b_pos]])
    return np.vstack([rows_pos, rows_neg])


def clip_polytope(points: np.ndarray, normal: np.ndarray, offset: float) -> np.ndarray:
    """The vertices (j, 3) of the convex hull of ``points`` (k, 3) cut to
    ``normal · x >= offset``: the points on that side and the crossings of the plane by the
    segments from each of them to each point beyond (every vertex of the cut hull on the
    plane lies on an edge of the hull from a point inside to one outside), possibly with
    points inside the cut hull too; empty when nothing is left."""
    pts = np.asarray(points, dtype=np.float64)
    h = pts @ normal - offset
    if h.min() >= 0:
        return pts
    keep = h >= 0
    if not keep.any():
        return pts[:0]
    a, b = pts[keep & (h > 0)], pts[~keep]
    ha, hb = h[keep & (h > 0)], h[~keep]
    t = ha[:, None] / (ha[:, None] - hb[None, :])  # (i, o), in (0, 1)
    crossing = a[:, None, :] + t[:, :, None] * (b[None, :, :] - a[:, None, :])
    return np.vstack([pts[keep], crossing.reshape(-1, 3)])


def solid_occluded_halfspaces(
    solid: np.ndarray, target: np.ndarray, target_normal: np.ndarray, *, tol: float, clip: float
) -> np.ndarray | None:
    """Half-spaces (q, 4) of ``O(C, T)`` for a convex polytope ``C``, the convex hull of the
    points ``solid`` (k, 3), and a convex target ``T`` (m, 3) with outward unit normal
    ``target_normal``: the viewpoints ``p`` from which some sight line to ``T`` meets ``C``.

    It is convex: ``p`` sees all of ``T`` past ``C`` exactly when ``conv(T ∪ {p})`` and ``C``
    are disjoint, which for compact convex sets means that a plane separates them strictly;
    so the region is the intersection, over the planes separating ``T`` from ``C``, of the
    closed half-space on ``C``'s side. Those planes ``(a, b)`` (``a · x <= b`` on ``C``,
    ``>= b`` on ``T``) form a polyhedral cone, and the intersection is that over its extreme
    rays: planes through three affinely independent vertices of ``T`` and ``C``, i.e. through
    an edge of one and a vertex of the other, a face of ``C`` or the plane of ``T``, as for
    a polygon (:func:`occluded_halfspaces`, of which this is the solid case;
    ``docs/algorithm-notes.md``). ``C`` is first cut to ``clip`` in front of the target plane
    (:func:`clip_polytope`). Returns None when nothing of ``C`` with volume is left."""
    t_off = float(target[0] @ target_normal)
    c = clip_polytope(solid, target_normal, t_off + clip)
    if len(c) < 4:
        return None
    try:
        hull = ConvexHull(c)
    except QhullError:
        return None  # flat: no volume
    c = hull.points[hull.vertices]
    at = np.empty(len(hull.points), dtype=np.int64)
    at[hull.vertices] = np.arange(len(hull.vertices))
    tri = at[hull.simplices]
    # the hull's triangles give its edges (and diagonals of its facets, whose planes with a
    # target vertex either separate nothing or are the facet's own plane: harmless)
    ends = np.sort(np.vstack([tri[:, [0, 1]], tri[:, [1, 2]], tri[:, [0, 2]]]), axis=1)
    key = np.unique(ends[:, 0] * len(c) + ends[:, 1])
    pairs = np.column_stack([key // len(c), key % len(c)])
    t = np.asarray(target, dtype=np.float64)
    nt, nc = len(t), len(c)
    e_t = (np.roll(t, -1, axis=0) - t)[:, None, :]
    n1 = cross(e_t, c[None, :, :] - t[:, None, :]).reshape(-1, 3)
    p1 = np.repeat(t, nc, axis=0)
    start = c[pairs[:, 0]]
    e_c = (c[pairs[:, 1]] - start)[:, None, :]
    n2 = cross(e_c, t[None, :, :] - start[:, None, :]).reshape(-1, 3)
    p2 = np.repeat(start, nt, axis=0)
    normals = np.vstack([n1, n2, hull.equations[:, :3], target_normal[None, :]])
    points = np.vstack([p1, p2, c[tri[:, 0]], t[:1]])
    rows = _separating_rows(normals, points, t, c, tol)
    if len(rows):
        # a facet split into several triangles gives its plane several times (equal to the
        # last few bits)
        scale = max(1.0, float(np.abs(rows[:, 3]).max()))
        rounded = np.ascontiguousarray(np.column_stack([np.round(rows[:, :3], 12), np.round(rows[:, 3] / scale, 12)]))
        rounded += 0.0  # -0.0 and 0.0 alike
        first = np.unique(rounded.view(np.dtype((np.void, 32))).ravel(), return_index=True)[1]
        rows = rows[np.sort(first)]
    front = np.concatenate([-target_normal, [-t_off]])[None, :]
    return np.vstack([rows, front])


def viewing_halfspaces(hole: np.ndarray, target: np.ndarray, *, tol: float) -> np.ndarray | None:
    """Half-spaces (q, 4) of ``V(H, T)``: the viewpoints beyond the convex hole ``H`` (k, 3)
    from which every sight line to the convex target ``T`` (m, 3) crosses the hole's plane
    inside ``H``. Returns None when ``T`` is not wholly behind the hole's plane."""
    h = np.asarray(hole, dtype=np.float64)
    t = np.asarray(target, dtype=np.float64)
    hn = newell_normal(h)
    hn /= np.linalg.norm(hn)
    h_off = float(h[0] @ hn)
    st = t @ hn - h_off
    if st.max() <= tol and st.min() < -tol:
        beyond = hn  # T behind (negative side): viewpoints on the positive side
    elif st.min() >= -tol and st.max() > tol:
        beyond = -hn
        h_off = -h_off
    else:
        return None
    if (t @ beyond - h_off).max() > tol:
        return None  # T straddles the hole's plane
    centre = h.mean(axis=0)
    nt = len(t)
    e = (np.roll(h, -1, axis=0) - h)[:, None, :]
    normals = cross(e, t[None, :, :] - h[:, None, :]).reshape(-1, 3)
    points = np.repeat(h, nt, axis=0)
    n, d, ok = _unit_rows(normals, points)
    n, d = n[ok], d[ok]
    # orient each plane so that the hole's interior (its centre) is on the inside
    side = centre @ n.T - d
    flip = side > 0
    n[flip], d[flip] = -n[flip], -d[flip]
    rows = np.column_stack([n, d])
    # every (edge, vertex) plane is kept: for one edge the binding plane differs across
    # the region (keeping only those that leave all of T on the hole's side is not enough)
    beyond_row = np.concatenate([-beyond, [-h_off]])[None, :]  # beyond · x >= h_off
    return np.vstack([rows, beyond_row])


def inside_halfspaces(occluder: np.ndarray, hole: np.ndarray, target_normal: np.ndarray, *,
                      tol: float, clip: float, solid: bool = False) -> np.ndarray | None:
    """Half-spaces (q, 4) of ``S(B, H)``: the viewpoints from which the convex occluder ``B``
    (k, 3) is seen wholly against the convex hole ``H`` (m, 3) of the target, which lies in
    the target plane (outward unit normal ``target_normal``): every ray from the viewpoint
    through ``B`` meets the plane inside ``H``, so ``B`` hides nothing of the target there.

    ``B`` is first clipped to ``clip`` in front of the plane, as in
    :func:`occluded_halfspaces`. The rays through ``B`` meet the plane inside ``H`` exactly
    when those through ``B``'s vertices do (the central projection of a convex polygon is
    the hull of its vertices' projections) and the viewpoint lies beyond ``B`` (higher above
    the plane than its every vertex). The ray from ``p`` through a vertex ``v`` meets the
    plane on the inner side of an edge of ``H`` exactly when ``p`` lies on the far side from
    ``H``'s interior of the plane through ``v`` and that edge. With ``solid``, ``B`` is the
    convex hull of the points ``occluder`` (its projection is the hull of its vertices' too;
    cut by :func:`clip_polytope`). Returns None when nothing of ``B`` is left."""
    h = np.asarray(hole, dtype=np.float64)
    t_off = float(h[0] @ target_normal)
    if solid:
        b = clip_polytope(occluder, target_normal, t_off + clip)
    else:
        b = clip_polygon(np.asarray(occluder, dtype=np.float64), target_normal, t_off + clip)
    if len(b) < 3:
        return None
    e = (np.roll(h, -1, axis=0) - h)[:, None, :]
    normals = cross(e, b[None, :, :] - h[:, None, :]).reshape(-1, 3)
    n, d, ok = _unit_rows(normals, np.repeat(h, len(b), axis=0))
    n, d = n[ok], d[ok]
    # orient each plane so that the hole's interior (its centre) is on the outside
    flip = h.mean(axis=0) @ n.T - d < 0
    n[flip], d[flip] = -n[flip], -d[flip]
    top = float((b @ target_normal).max())
    beyond = np.concatenate([-target_normal, [-top]])[None, :]  # normal · x >= top
    return np.vstack([np.column_stack([n, d]), beyond])


def hull_halfspaces(points: np.ndarray) -> np.ndarray | None:
    """Half-spaces (q, 4) of the convex hull of points (n, 3), or None when the points span
    no volume."""
    try:
        eq = ConvexHull(np.asarray(points, dtype=np.float64)).equations
    except QhullError:
        return None
    return np.column_stack([eq[:, :3], -eq[:, 3]])


def box_halfspaces(lo: np.ndarray, hi: np.ndarray) -> np.ndarray:
    """The six half-spaces (6, 4) of an axis-aligned box."""
    eye = np.eye(3)
    return np.vstack([np.column_stack([eye, hi]), np.column_stack([-eye, -np.asarray(lo)])])


def inside_rows(points: np.ndarray, rows: np.ndarray, tol: float, block: int | None = None) -> np.ndarray:
    """(n,) bool: which points (n, 3) lie within ``tol`` inside every half-space of ``rows``
    (q, 4), ``n · x - d <= tol``; in blocks of at most ``block`` (point, row) pairs when
    given, all at once for None. A block of one point may round its products in the last
    bit unlike a larger one (another BLAS routine): only a point within about 1e-13 of
    ``tol`` from a plane can change side."""
    out = np.empty(len(points), dtype=bool)
    step = max(1, len(points) if block is None else block // max(1, len(rows)))
    for s in range(0, len(points), step):
        out[s:s + step] = ((points[s:s + step] @ rows[:, :3].T - rows[:, 3]) <= tol).all(axis=1)
    return out


def point_sets(sets: list[np.ndarray]) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """Point sets (each (k_i, 3)) in the layout :func:`sets_inside` reads: all their points
    (sum k_i, 3), each set's first index into them (n,) and its count (n,)."""
    count = np.array([len(p) for p in sets], dtype=np.int64)
    first = np.concatenate([[0], np.cumsum(count)[:-1]]).astype(np.int64)
    return np.vstack(sets), first, count


def sets_inside(points: np.ndarray, first: np.ndarray, count: np.ndarray, sets: np.ndarray,
                rows: np.ndarray, tol: float, block: int | None = None) -> np.ndarray:
    """(m,) bool: which of the point sets ``sets`` (m,) lie wholly within ``tol`` inside
    every half-space of ``rows`` (q, 4) (:func:`inside_rows`, with ``block``). Set ``i`` is
    ``points[first[i]:first[i] + count[i]]`` (points (p, 3); ``first``, ``count`` int
    arrays indexed by set: :func:`point_sets`). Each set's first point is tested first, and only the sets
    whose first point is inside are tested at all their points: most candidates of a
    containment or a hiding test fail at their first point already."""
    out = np.zeros(len(sets), dtype=bool)
    cand = np.flatnonzero(inside_rows(points[first[sets]], rows, tol, block))
    if not len(cand):
        return out
    k = count[sets[cand]]
    local = np.concatenate([[0], np.cumsum(k)[:-1]])
    idx = np.repeat(first[sets[cand]] - local, k) + np.arange(int(k.sum()))
    out[cand[np.logical_and.reduceat(inside_rows(points[idx], rows, tol, block), local)]] = True
    return out


#: least depth (× the plane tolerance) of a hint that Qhull starts from in
#: :func:`polytope_vertices`: nearer a plane, its dual point is far out and the intersection
#: loses digits
HINT_DEPTH = 1e3


def polytope_vertices(rows: np.ndarray, tol: float, hint: np.ndarray | None = None) -> np.ndarray | None:
    """Vertices (k, 3) of the bounded polytope ``{x : n · x <= d}`` given by ``rows`` (q, 4),
    or None when it is empty or has no volume. Rows must include a bounding box.

    ``hint`` is a point (3,) that is probably well inside, or candidates (h, 3) of which the
    deepest is taken; when it is inside by more than :data:`HINT_DEPTH` × ``tol`` Qhull
    intersects the half-spaces around it directly, else an interior point is found first
    (by enumerating plane triples for few rows, by a linear programme for many).
    """
    if hint is not None:
        cand = np.atleast_2d(np.asarray(hint, dtype=np.float64))
        depth = (cand @ rows[:, :3].T - rows[:, 3]).max(axis=1)
        best = int(np.argmin(depth))
        if depth[best] < -HINT_DEPTH * tol:
            try:
                hs = HalfspaceIntersection(np.column_stack([rows[:, :3], -rows[:, 3]]), cand[best])
                return np.asarray(hs.intersections)
            except QhullError:
                pass
    q = len(rows)
    if q <= 40:
        trip = _triples(q)
        if len(trip) == 0:
            return None
        a = rows[trip, :3]  # (N, 3, 3)
        rhs = rows[trip, 3]
        det = np.linalg.det(a)
        good = np.abs(det) > 1e-12
        if not np.any(good):
            return None
        x = np.linalg.solve(a[good], rhs[good][:, :, None])[:, :, 0]
        inside = (x @ rows[:, :3].T - rows[:, 3] <= tol).all(axis=1)
        pts = x[inside]
    else:
        pts = _scipy_vertices(rows, tol)
        if pts is None:
            return None
    if len(pts) < 4:
        return None
    try:
        hull = ConvexHull(pts)
    except QhullError:
        return None  # flat: no volume
    if hull.volume <= tol**3:
        return None
    return pts[hull.vertices]


@lru_cache(maxsize=64)
def _triples(q: int) -> np.ndarray:
    """All index triples i < j < k < q, as an (N, 3) array."""
    return np.array(list(combinations(range(q), 3)), dtype=np.int64).reshape(-1, 3)


def _scipy_vertices(rows: np.ndarray, tol: float) -> np.ndarray | None:
    # Chebyshev centre: the deepest interior point, by a small LP
    norm = np.linalg.norm(rows[:, :3], axis=1)
    res = linprog(
        c=[0, 0, 0, -1],
        A_ub=np.column_stack([rows[:, :3], norm]),
        b_ub=rows[:, 3],
        bounds=[(None, None)] * 3 + [(0, None)],
        method="highs",
    )
    if not res.success or res.x[3] <= tol:
        return None
    centre = res.x[:3]
    try:
        hs = HalfspaceIntersection(np.column_stack([rows[:, :3], -rows[:, 3]]), centre)
    except QhullError:
        return None
    return np.asarray(hs.intersections)
