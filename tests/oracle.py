"""Independent visibility oracle for checking the planner.

This module shares NO code with ``planner``: it is numpy only (trimesh is used only by
:func:`load_triangles` to read a mesh file).  Everything is float64.

Definition checked (``docs/algorithm-notes.md``): a viewpoint ``p`` sees the whole planar
target polygon ``T`` when ``p`` is strictly in front of the target plane and no occluding
triangle meets the viewing pyramid ``conv({p} ∪ T)`` anywhere but at ``T`` itself.

How the oracle decides
----------------------
1. *Sampled segments.*  Segments from ``p`` to dense target samples (vertices, points along
   every edge of every loop, interior grid points; :func:`target_samples`) are tested against
   every candidate triangle with a Möller–Trumbore test written as three matrix products
   (:func:`segments_hit_triangles`).  A hit found this way is a genuine occlusion.
2. *Exact witnesses* (when the target's loops are given).  Sampling alone can miss an
   occluder whose shadow enters ``T`` between samples, and the set of viewpoints affected is
   *not* confined to a thin band near the region boundary: for an occluder near the target
   plane the shadow moves slowly with ``p``, so a gap of one sample spacing maps to a large
   distance in viewpoint space.  So for every viewpoint still unblocked after step 1 the
   oracle computes, for each candidate triangle ``Δ``, the shadow ``S`` of ``Δ`` (clipped to
   the slab ``h_clip <= height <= (1 - 1e-6) * height(p)``) cast from ``p`` onto the target
   plane.  ``S`` is convex, and ``S ∩ T ≠ ∅`` iff a vertex of ``S`` lies in ``T``, a vertex of
   ``T`` lies in ``S`` (target vertices are always among the samples), or an edge of ``S``
   crosses an edge of ``T``.  Those *witness points* on ``T`` are then tested with the same
   segment test against their own triangle.  This makes the oracle exact up to float
   rounding, touching configurations (measure-zero sets of viewpoints) and occluder parts
   within ``h_clip`` of the target plane (still caught by step 1 on the samples) or within
   ``1e-6 * height(p)`` of the viewpoint's height.

Conventions (documented decisions)
----------------------------------
* A triangle is an occluder candidate only when some vertex is strictly in front of the
  target plane (height > ``eps``).  Triangles lying in the target plane (all vertex heights
  within ``eps``) are excluded: the target's own face and coplanar neighbours cannot block,
  since a sight line meets the target plane only at its target end.
* Intersections within ``eps`` (distance along the segment) of the segment's target end are
  not blocking.  So walls standing on the target's boundary, or triangles touching the
  target along its boundary, do not block the samples they touch.
* Barycentric bounds are inclusive with a tolerance of ``1e-9`` so that a segment through a
  shared edge of two triangles of a closed mesh hits at least one of them.  Touching the
  occluder therefore counts as occluded (the occluded region is closed).
* Segments lying in a triangle's plane (``|det|`` tiny) are ignored; such viewpoints form a
  set of measure zero.
"""

from __future__ import annotations

from collections.abc import Sequence

import numpy as np

__all__ = [
    "polygon_normal",
    "plane_basis",
    "points_in_polygon_2d",
    "target_samples",
    "convex_hull_2d",
    "segments_hit_triangles",
    "sees_whole_target",
    "winding_number",
    "inside_mesh",
    "load_triangles",
]

_BARY_TOL = 1e-9
_DET_TOL = 1e-300


def _as_points(a: np.ndarray, name: str) -> np.ndarray:
    arr = np.asarray(a, dtype=np.float64)
    if arr.ndim != 2 or arr.shape[1] != 3:
        raise ValueError(f"{name} must have shape (n, 3), got {arr.shape}")
    return arr


def polygon_normal(polygon: np.ndarray) -> np.ndarray:
    """Unit normal of a planar polygon by Newell's method.

    Parameters
    ----------
    polygon : (n, 3) float array, vertices in order (counter-clockwise seen from the front).

    Returns
    -------
    (3,) float64 unit vector pointing to the front (right-hand rule on the vertex order).
    """
    p = _as_points(polygon, "polygon")
    q = np.roll(p, -1, axis=0)
    n = np.array(
        [
            np.sum((p[:, 1] - q[:, 1]) * (p[:, 2] + q[:, 2])),
            np.sum((p[:, 2] - q[:, 2]) * (p[:, 0] + q[:, 0])),
            np.sum((p[:, 0] - q[:, 0]) * (p[:, 1] + q[:, 1])),
        ]
    )
    norm = np.linalg.norm(n)
    if norm == 0.0:
        raise ValueError("degenerate polygon (zero area)")
    return n / norm


def plane_basis(normal: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """Two orthonormal (3,) vectors ``u, v`` spanning the plane with the given normal.

    ``(u, v, normal)`` is right-handed, so a polygon counter-clockwise seen from the front is
    counter-clockwise in ``(u, v)`` coordinates.
    """
    n = np.asarray(normal, dtype=np.float64)
    n = n / np.linalg.norm(n)
    helper = np.eye(3)[int(np.argmin(np.abs(n)))]
    u = np.cross(helper, n)
    u /= np.linalg.norm(u)
    v = np.cross(n, u)
    return u, v


def points_in_polygon_2d(points: np.ndarray, loops: Sequence[np.ndarray]) -> np.ndarray:
    """Even-odd point-in-polygon test over all loops (outer boundary and holes).

    Parameters
    ----------
    points : (k, 2) float array.
    loops : sequence of (n_i, 2) float arrays (closed implicitly).

    Returns
    -------
    (k,) bool, True for points inside the region (outer minus holes).  Points exactly on an
    edge may go either way.
    """
    pts = np.asarray(points, dtype=np.float64).reshape(-1, 2)
    inside = np.zeros(len(pts), dtype=bool)
    x = pts[:, 0][:, None]
    y = pts[:, 1][:, None]
    for loop in loops:
        a = np.asarray(loop, dtype=np.float64)
        b = np.roll(a, -1, axis=0)
        ay, by = a[:, 1][None, :], b[:, 1][None, :]
        ax, bx = a[:, 0][None, :], b[:, 0][None, :]
        straddle = (ay > y) != (by > y)
        with np.errstate(divide="ignore", invalid="ignore"):
            xcross = ax + (y - ay) * (bx - ax) / (by - ay)
        crossings = np.sum(straddle & (x < xcross), axis=1)
        inside ^= (crossings % 2).astype(bool)
    return inside


def _loops_3d(polygon: np.ndarray, holes: Sequence[np.ndarray]) -> list[np.ndarray]:
    loops = [_as_points(polygon, "polygon")]
    loops += [_as_points(h, "hole") for h in holes]
    return loops


def target_samples(
    polygon: np.ndarray,
    holes: Sequence[np.ndarray] = (),
    density: int = 24,
) -> np.ndarray:
    """Dense samples of a planar target polygon with holes.

    Parameters
    ----------
    polygon : (n, 3) outer boundary, part units.
    holes : sequence of (m_i, 3) hole loops.
    density : the sample spacing is ``diameter / density`` where ``diameter`` is the longest
        side of the polygon's bounding rectangle in its own plane.

    Returns
    -------
    (k, 3) float64 samples: first every vertex of every loop (exactly as given), then points
    along every edge at about the sample spacing, then the interior grid points (a square
    grid in the polygon's plane, kept where strictly inside the outer loop and outside every
    hole).
    """
    loops = _loops_3d(polygon, holes)
    normal = polygon_normal(loops[0])
    origin = loops[0][0]
    u, v = plane_basis(normal)
    loops2 = [np.stack([(lp - origin) @ u, (lp - origin) @ v], axis=1) for lp in loops]
    lo = loops2[0].min(axis=0)
    hi = loops2[0].max(axis=0)
    diameter = float(np.max(hi - lo))
    spacing = diameter / max(int(density), 1)

    vertices = np.concatenate(loops, axis=0)
    edge_pts = []
    for lp in loops:
        nxt = np.roll(lp, -1, axis=0)
        for a, b in zip(lp, nxt):
            n_seg = max(2, int(np.ceil(np.linalg.norm(b - a) / spacing)))
            t = np.arange(1, n_seg)[:, None] / n_seg
            edge_pts.append(a + t * (b - a))
    edges = np.concatenate(edge_pts, axis=0) if edge_pts else np.zeros((0, 3))

    gx = np.arange(lo[0] + spacing / 2, hi[0], spacing)
    gy = np.arange(lo[1] + spacing / 2, hi[1], spacing)
    grid = np.stack(np.meshgrid(gx, gy, indexing="ij"), axis=-1).reshape(-1, 2)
    keep = points_in_polygon_2d(grid, loops2)
    grid = grid[keep]
    interior = origin + grid[:, :1] * u + grid[:, 1:] * v
    return np.concatenate([vertices, edges, interior], axis=0)


def convex_hull_2d(points: np.ndarray) -> np.ndarray:
    """Convex hull (Andrew's monotone chain), counter-clockwise, no collinear points.

    Parameters
    ----------
    points : (k, 2) float array, k >= 3 and not all collinear.

    Returns
    -------
    (h, 2) float64 hull vertices in counter-clockwise order.
    """
    pts = np.unique(np.asarray(points, dtype=np.float64), axis=0)
    pts = pts[np.lexsort((pts[:, 1], pts[:, 0]))]

    def cross(o, a, b):
        return (a[0] - o[0]) * (b[1] - o[1]) - (a[1] - o[1]) * (b[0] - o[0])

    lower: list[np.ndarray] = []
    for p in pts:
        while len(lower) >= 2 and cross(lower[-2], lower[-1], p) <= 0:
            lower.pop()
        lower.append(p)
    upper: list[np.ndarray] = []
    for p in pts[::-1]:
        while len(upper) >= 2 and cross(upper[-2], upper[-1], p) <= 0:
            upper.pop()
        upper.append(p)
    return np.array(lower[:-1] + upper[:-1])


def _mt_prepare(origin: np.ndarray, triangles: np.ndarray) -> tuple[np.ndarray, ...]:
    """Per-origin Möller–Trumbore quantities of (t, 3, 3) triangles (see below)."""
    v0 = triangles[:, 0]
    e1 = triangles[:, 1] - v0
    e2 = triangles[:, 2] - v0
    tvec = origin - v0  # (t, 3)
    a_vec = np.cross(e2, e1)  # det = d . (e2 x e1)
    b_vec = np.cross(e2, tvec)  # u * det = d . (e2 x tvec)
    qvec = np.cross(tvec, e1)  # v * det = d . qvec
    tnum = np.einsum("ij,ij->i", e2, qvec)  # t * det  (independent of d)
    mat = np.concatenate([a_vec, b_vec, qvec], axis=0).T  # (3, 3t)
    return mat, tnum, np.linalg.norm(a_vec, axis=1)


def _mt_hits(prep: tuple[np.ndarray, ...], d: np.ndarray, end_eps: float) -> np.ndarray:
    """(k, t) hit matrix of segments ``origin + s * d[i]``, ``s in [0, 1)``, vs triangles."""
    mat, tnum, a_norm = prep
    nt = len(tnum)
    prod = d @ mat  # (k, 3t)
    det = prod[:, :nt]
    unum = prod[:, nt : 2 * nt]
    vnum = prod[:, 2 * nt :]
    seg_len = np.sqrt(np.einsum("ij,ij->i", d, d))[:, None]
    sgn = np.where(det >= 0, 1.0, -1.0)
    adet = np.abs(det)
    unum = unum * sgn
    vnum = vnum * sgn
    tn = tnum[None, :] * sgn
    t_max = 1.0 - end_eps / seg_len
    tol = _BARY_TOL * adet
    return (
        (adet > np.maximum(1e-14 * seg_len * a_norm[None, :], _DET_TOL))
        & (unum >= -tol)
        & (vnum >= -tol)
        & (unum + vnum <= adet + tol)
        & (tn >= 0.0)
        & (tn < t_max * adet)
    )


def segments_hit_triangles(
    origin: np.ndarray,
    ends: np.ndarray,
    triangles: np.ndarray,
    end_eps: float,
    return_matrix: bool = False,
) -> np.ndarray:
    """Which segments ``origin -> ends[i]`` properly hit some triangle (Möller–Trumbore).

    All segments share the origin, so the determinant and the barycentric numerators are
    matrix products ``(k, 3) @ (3, t)``; comparisons are made without division (scaled by
    ``|det|``).

    Parameters
    ----------
    origin : (3,) segment start (the viewpoint).
    ends : (k, 3) segment ends (points on the target).
    triangles : (t, 3, 3) triangle vertices.
    end_eps : hits within this distance (part units, along the segment) of the end point
        are not counted.
    return_matrix : return the (k, t) hit matrix instead of its row-wise ``any``.

    Returns
    -------
    (k,) bool (or (k, t) bool when ``return_matrix``).
    """
    o = np.asarray(origin, dtype=np.float64)
    d = np.asarray(ends, dtype=np.float64).reshape(-1, 3) - o
    tri = np.asarray(triangles, dtype=np.float64).reshape(-1, 3, 3)
    if len(tri) == 0 or len(d) == 0:
        shape = (len(d), len(tri)) if return_matrix else (len(d),)
        return np.zeros(shape, dtype=bool)
    hit = _mt_hits(_mt_prepare(o, tri), d, float(end_eps))
    return hit if return_matrix else hit.any(axis=1)


def _clip_triangles_slab(
    tri_h: np.ndarray, pts: np.ndarray, lo: float, hi: float
) -> tuple[np.ndarray, np.ndarray]:
    """Clip triangles to the slab ``lo <= h <= hi``; fixed-slot cyclic output.

    Parameters
    ----------
    tri_h : (c, 3) vertex heights.  pts : (c, 3, 3) vertices.

    Returns
    -------
    (c, 9, 3) slot points and (c, 9) validity; valid slots are in cyclic polygon order.
    Each edge a->b contributes [a if a inside] then its crossings with the two slab planes
    sorted along the edge.
    """
    c = len(pts)
    out = np.zeros((c, 9, 3))
    valid = np.zeros((c, 9), dtype=bool)
    for i in range(3):
        j = (i + 1) % 3
        a, b = pts[:, i], pts[:, j]
        ha, hb = tri_h[:, i], tri_h[:, j]
        out[:, 3 * i] = a
        valid[:, 3 * i] = (ha >= lo) & (ha <= hi)
        dh = hb - ha
        with np.errstate(divide="ignore", invalid="ignore"):
            s_lo = (lo - ha) / dh
            s_hi = (hi - ha) / dh
        c_lo = ((ha - lo) * (hb - lo) < 0) & np.isfinite(s_lo)
        c_hi = ((ha - hi) * (hb - hi) < 0) & np.isfinite(s_hi)
        s1 = np.where(c_lo, s_lo, np.inf)
        s2 = np.where(c_hi, s_hi, np.inf)
        first = np.minimum(s1, s2)
        second = np.maximum(s1, s2)
        for slot, s in ((3 * i + 1, first), (3 * i + 2, second)):
            fin = np.isfinite(s)
            ss = np.where(fin, s, 0.0)[:, None]
            out[:, slot] = a + ss * (b - a)
            valid[:, slot] = fin
    return out, valid


def _witness_blocked(
    p: np.ndarray,
    hp: float,
    cand: np.ndarray,
    cand_h: np.ndarray,
    origin: np.ndarray,
    n: np.ndarray,
    u: np.ndarray,
    v: np.ndarray,
    loops2: list[np.ndarray],
    t_edges: tuple[np.ndarray, np.ndarray],
    t_lo: np.ndarray,
    t_hi: np.ndarray,
    h_clip: float,
    eps: float,
) -> bool:
    """Exact step: does the shadow of some candidate triangle meet the target?"""
    slot_pts, slot_ok = _clip_triangles_slab(cand_h, cand, h_clip, hp * (1.0 - 1e-6))
    keep = slot_ok.any(axis=1)
    if not keep.any():
        return False
    slot_pts, slot_ok, cand = slot_pts[keep], slot_ok[keep], cand[keep]
    # central projection from p onto the target plane
    h = (slot_pts - origin) @ n  # (c, 9)
    f = hp / (hp - h)
    proj = p + f[..., None] * (slot_pts - p)
    q2 = np.stack([(proj - origin) @ u, (proj - origin) @ v], axis=-1)  # (c, 9, 2)
    big = np.where(slot_ok[..., None], q2, np.nan)
    s_lo = np.nanmin(big, axis=1)
    s_hi = np.nanmax(big, axis=1)
    overlap = np.all(s_lo <= t_hi, axis=1) & np.all(s_hi >= t_lo, axis=1)
    if not overlap.any():
        return False
    q2, slot_ok, cand = q2[overlap], slot_ok[overlap], cand[overlap]
    c = len(cand)
    # compact the valid slots (cyclic order preserved)
    key = np.where(slot_ok, np.arange(9)[None, :], 99)
    order = np.argsort(key, axis=1, kind="stable")
    m = slot_ok.sum(axis=1)
    poly = np.take_along_axis(q2, order[..., None], axis=1)  # (c, 9, 2)

    witnesses = []
    owners = []
    # (a) shadow vertices inside T
    vert_idx = np.arange(9)[None, :] < m[:, None]
    pts_v = poly[vert_idx]
    own_v = np.repeat(np.arange(c), m)
    inside = points_in_polygon_2d(pts_v, loops2)
    witnesses.append(pts_v[inside])
    owners.append(own_v[inside])
    # (b) shadow edges crossing target edges
    qa, qb = t_edges
    for i in range(9):
        has = i < m
        if not has.any():
            continue
        nxt = np.where(i + 1 < m, i + 1, 0)
        rows = np.nonzero(has & (m >= 2))[0]
        if len(rows) == 0:
            continue
        pa = poly[rows, i]
        pb = poly[rows, nxt[rows]]
        r = pb - pa  # (e, 2)
        s = qb - qa  # (n_t, 2)
        denom = r[:, None, 0] * s[None, :, 1] - r[:, None, 1] * s[None, :, 0]
        w = qa[None, :, :] - pa[:, None, :]
        with np.errstate(divide="ignore", invalid="ignore"):
            tt = (w[..., 0] * s[None, :, 1] - w[..., 1] * s[None, :, 0]) / denom
            uu = (w[..., 0] * r[:, None, 1] - w[..., 1] * r[:, None, 0]) / denom
        good = (
            (np.abs(denom) > 0)
            & (tt >= -1e-12)
            & (tt <= 1 + 1e-12)
            & (uu >= -1e-12)
            & (uu <= 1 + 1e-12)
        )
        if good.any():
            ei, ti = np.nonzero(good)
            uc = np.clip(uu[ei, ti], 0.0, 1.0)[:, None]
            witnesses.append(qa[ti] + uc * s[ti])
            owners.append(rows[ei])
    w2 = np.concatenate(witnesses, axis=0)
    if len(w2) == 0:
        return False
    own = np.concatenate(owners)
    w3 = origin + w2[:, :1] * u + w2[:, 1:] * v
    # segment test of each witness against its own triangle
    hits = segments_hit_triangles(p, w3, cand[own], eps, return_matrix=True)
    return bool(hits[np.arange(len(own)), np.arange(len(own))].any())


def sees_whole_target(
    viewpoints: np.ndarray,
    target_samples: np.ndarray,
    triangles: np.ndarray,
    target_normal: np.ndarray,
    target_point: np.ndarray,
    eps: float | None = None,
    target_loops: Sequence[np.ndarray] | None = None,
    max_pairs: int = 1 << 18,
) -> np.ndarray:
    """Classify viewpoints: does each one see the whole target?

    Parameters
    ----------
    viewpoints : (m, 3) candidate camera positions, part units.
    target_samples : (k, 3) points on the target (:func:`target_samples`); must include the
        target's vertices.
    triangles : (t, 3, 3) occluding triangles (the part, fixtures, ...), part units.  The
        target's own face may be included: triangles in the target plane are ignored.
    target_normal : (3,) front normal of the target (need not be unit length).
    target_point : (3,) any point of the target plane.
    eps : length tolerance in part units: the target-plane thickness for the front test and
        for excluding coplanar triangles, and the distance from a segment's target end
        within which hits are ignored.  Default ``1e-9 *`` the diagonal of the bounding box
        of the samples and viewpoints.
    target_loops : optional ``[outer (n, 3), hole (m_i, 3), ...]``; when given, the exact
        shadow-witness step (module docstring) runs for every viewpoint the samples leave
        unblocked.
    max_pairs : segment/triangle pairs per vectorised chunk (memory bound).

    Returns
    -------
    (m,) bool: True iff the viewpoint is strictly in front of the target plane and sees the
    whole target.
    """
    vp = _as_points(viewpoints, "viewpoints")
    ts = _as_points(target_samples, "target_samples")
    tri = np.asarray(triangles, dtype=np.float64).reshape(-1, 3, 3)
    n = np.asarray(target_normal, dtype=np.float64)
    n = n / np.linalg.norm(n)
    origin = np.asarray(target_point, dtype=np.float64)
    if eps is None:
        allp = np.concatenate([ts, vp], axis=0)
        eps = 1e-9 * float(np.linalg.norm(allp.max(axis=0) - allp.min(axis=0)))
    eps = float(eps)
    h_clip = 100.0 * eps

    result = np.zeros(len(vp), dtype=bool)
    hp_all = (vp - origin) @ n
    front = hp_all > eps

    tri_h = (tri - origin) @ n  # (t, 3)
    keep = tri_h.max(axis=1) > eps
    tri, tri_h = tri[keep], tri_h[keep]
    tri_lo = tri.min(axis=1)
    tri_hi = tri.max(axis=1)
    t_lo3 = ts.min(axis=0)
    t_hi3 = ts.max(axis=0)

    u, v = plane_basis(n)
    ts2 = np.stack([(ts - origin) @ u, (ts - origin) @ v], axis=1)
    hull2 = convex_hull_2d(ts2)
    hull3 = origin + hull2[:, :1] * u + hull2[:, 1:] * v
    hull_c = hull3.mean(axis=0)
    hull_next = np.roll(hull3, -1, axis=0)

    # sample order: vertices first (they come first in target_samples), then interleaved
    order = np.arange(len(ts))
    if target_loops is not None:
        loops3 = [_as_points(lp, "loop") for lp in target_loops]
        loops2 = [np.stack([(lp - origin) @ u, (lp - origin) @ v], axis=1) for lp in loops3]
        qa = np.concatenate(loops2, axis=0)
        qb = np.concatenate([np.roll(lp, -1, axis=0) for lp in loops2], axis=0)
        t_lo2 = qa.min(axis=0)
        t_hi2 = qa.max(axis=0)
        n_vert = len(qa)
    else:
        n_vert = 0
    if len(ts) > n_vert + 1:
        rest = np.random.default_rng(0).permutation(np.arange(n_vert, len(ts)))
        order = np.concatenate([np.arange(n_vert), rest])
    ts_ordered = ts[order]

    cull_tol = eps
    for i in np.nonzero(front)[0]:
        p = vp[i]
        hp = hp_all[i]
        # 1. bounding box of conv({p} ∪ T)
        lo = np.minimum(p, t_lo3) - cull_tol
        hi = np.maximum(p, t_hi3) + cull_tol
        sel = np.all(tri_hi >= lo, axis=1) & np.all(tri_lo <= hi, axis=1)
        # 2. triangles wholly beyond the viewpoint's height
        sel &= tri_h.min(axis=1) < hp + cull_tol
        idx = np.nonzero(sel)[0]
        if len(idx):
            # 3. side planes of the pyramid over the target's convex hull
            en = np.cross(hull_next - hull3, p - hull3)  # (h, 3)
            en /= np.linalg.norm(en, axis=1, keepdims=True)
            sgn = np.sign(np.einsum("ij,ij->i", en, hull_c - hull3))
            offs = np.einsum("ij,ij->i", en, hull3)
            cv = tri[idx].reshape(-1, 3)
            dist = (cv @ en.T - offs[None, :]) * (-sgn[None, :])  # > 0 means outside
            outside = (dist.reshape(-1, 3, len(en)) > cull_tol).all(axis=1).any(axis=1)
            idx = idx[~outside]
        if len(idx) == 0:
            result[i] = True
            continue
        cand = tri[idx]
        prep = _mt_prepare(p, cand)
        d_all = ts_ordered - p
        # growing chunks: an occluded viewpoint is usually caught by the first few samples
        max_chunk = max(8, max_pairs // len(idx))
        chunk = min(8, max_chunk)
        blocked = False
        s0 = 0
        while s0 < len(d_all):
            if _mt_hits(prep, d_all[s0 : s0 + chunk], eps).any():
                blocked = True
                break
            s0 += chunk
            chunk = min(4 * chunk, max_chunk)
        if not blocked and target_loops is not None:
            blocked = _witness_blocked(
                p, hp, cand, tri_h[idx], origin, n, u, v, loops2, (qa, qb),
                t_lo2, t_hi2, h_clip, eps,
            )
        result[i] = not blocked
    return result


def winding_number(
    vertices: np.ndarray,
    faces: np.ndarray,
    points: np.ndarray,
    max_pairs: int = 1 << 20,
    closed: bool = False,
) -> np.ndarray:
    """Generalised winding number of a triangle mesh at query points (float64).

    Sum over faces of the signed solid angle (Van Oosterom–Strackee) divided by 4π.  For a
    closed, consistently outward-oriented mesh it is 1 inside and 0 outside, and it degrades
    gracefully for meshes with cracks or zero-volume sliver shells.

    Parameters
    ----------
    vertices : (v, 3) float array.  faces : (f, 3) int array.  points : (k, 3) float array.
    max_pairs : point/face pairs per vectorised chunk (memory bound).
    closed : the mesh is closed (watertight); points outside its bounding box then get 0
        without evaluation (they lie in the unbounded complement, where it is exactly 0).

    Returns
    -------
    (k,) float64 winding numbers.
    """
    pts = _as_points(points, "points")
    V = np.asarray(vertices, dtype=np.float64)
    F = np.asarray(faces, dtype=np.int64).reshape(-1, 3)
    out = np.zeros(len(pts))
    if len(F) == 0 or len(pts) == 0:
        return out
    todo = np.arange(len(pts))
    if closed:
        used = V[np.unique(F)]
        lo, hi = used.min(axis=0), used.max(axis=0)
        pad = 1e-9 * float(np.linalg.norm(hi - lo))
        todo = np.nonzero(np.all((pts >= lo - pad) & (pts <= hi + pad), axis=1))[0]
    A, B, C = V[F[:, 0]], V[F[:, 1]], V[F[:, 2]]
    chunk = max(1, max_pairs // len(F))
    for s0 in range(0, len(todo), chunk):
        sel = todo[s0 : s0 + chunk]
        q = pts[sel]
        ax, ay, az = (A[None, :, k] - q[:, None, k] for k in range(3))
        bx, by, bz = (B[None, :, k] - q[:, None, k] for k in range(3))
        cx, cy, cz = (C[None, :, k] - q[:, None, k] for k in range(3))
        la = np.sqrt(ax * ax + ay * ay + az * az)
        lb = np.sqrt(bx * bx + by * by + bz * bz)
        lc = np.sqrt(cx * cx + cy * cy + cz * cz)
        num = ax * (by * cz - bz * cy) + ay * (bz * cx - bx * cz) + az * (bx * cy - by * cx)
        den = (
            la * lb * lc
            + (ax * bx + ay * by + az * bz) * lc
            + (bx * cx + by * cy + bz * cz) * la
            + (cx * ax + cy * ay + cz * az) * lb
        )
        out[sel] = np.arctan2(num, den).sum(axis=1) / (2.0 * np.pi)
    return out


def inside_mesh(mesh, points: np.ndarray, closed: bool = False) -> np.ndarray:
    """(k,) bool: winding number of ``mesh`` (anything with ``.vertices``/``.faces``) > 0.5.

    ``closed``: see :func:`winding_number` (skip points outside the bounding box).
    """
    return winding_number(mesh.vertices, mesh.faces, points, closed=closed) > 0.5


def load_triangles(path: str) -> np.ndarray:
    """Load a mesh file with trimesh and return its (t, 3, 3) float64 triangles."""
    import trimesh

    mesh = trimesh.load(path, force="mesh")
    return np.asarray(mesh.vertices, dtype=np.float64)[np.asarray(mesh.faces)]
