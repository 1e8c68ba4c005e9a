"""Windows of a separating face: the viewing region split by the openings of one plate.

If the plane ``P`` of an occluding face ``F`` has the whole target strictly on one side and
the whole workspace (in front of the target) on the other, every sight line from a target
point to a viewpoint ``v`` crosses ``P`` exactly once. The crossing points of the sight lines
of one viewpoint form ``X_v``, the target's central projection from ``v`` onto ``P``, which is
connected (convex for a convex target piece). If ``X_v`` meets ``F`` the viewpoint is
occluded; otherwise ``X_v`` lies in one connected component of ``P − F``: one *window*, a
hole of ``F`` or the region around its outer boundary. So the viewing region is the disjoint
union, over the windows ``W``, of

    V(W) − ∪ O(g)   over the occluders g that a sight line through W can reach,

and an occluder ``g`` wholly beyond ``P`` can be reached through ``W`` only if the central
projection of ``g`` from the target onto ``P`` (contained in the convex hull of the
projections of every target vertex through every vertex of ``g``) meets ``W``
(:func:`reaches`): the sight line ``t → v`` that ``g`` blocks at ``p`` crosses ``P`` where the
segment ``t → p`` does.

*Chimneys.* A hole ``h_0`` of ``F`` is often the mouth of a straight or chamfered hole: its
walls join ``h_0`` to a loop on a parallel plane ``P_1`` further on, and close up into a band
around the hole; a chamfer may continue it to ``P_2``, and so on (:func:`chimney` checks each
stage: every wall is a planar face with its vertices on the two planes, across an edge of
the previous loop or across a side edge of another wall, and nothing but walls lies across
their side edges). A sight line that
crosses no face cannot leave the band, so it crosses ``P_i`` inside the polygon of the walls'
far edges, whose convex hull is ``h_i``; so the window's region lies in
``V(h_0) ∩ V(h_1) ∩ … ∩ V(h_k)``. Conversely a sight line through every ``h_i`` runs, between
``P`` and the last plane ``P_k``, inside the convex cavities ``conv(h_{i-1} ∪ h_i)``, where
only what meets a cavity's inside can block it (a wall on a cavity's boundary cannot). So
the window's region is

    V(h_0) ∩ V(h_1) ∩ … ∩ V(h_k) − ∪ O(g)

over the occluders ``g`` that meet a cavity, reach ``h_k`` by projection onto ``P_k``, or lie
partly before ``P`` or across ``P_k``: walls on the cavities' boundaries drop out (walls of a
slightly non-convex hole that stand inside its hull stay), and so does everything else
between ``P`` and ``P_k`` (the other holes' walls, the plate's rim). For an extruded plate
with ``n`` holes this is about ``n`` convex regions in place of one per wall face.

The chimney needs the workspace wholly beyond ``P_k`` (a viewpoint inside a hole could see
the target without crossing ``h_k``); stages that the workspace reaches into are not taken.
"""

from __future__ import annotations

from dataclasses import dataclass, field

import numpy as np
import shapely
from scipy.spatial import ConvexHull, QhullError, cKDTree
from shapely.geometry import Polygon

from planner.convex import hull_halfspaces
from planner.part import Part
from planner.polygon import PlaneFrame

#: an occluder's projection must overlap a window by more than this fraction of the window's
#: area to count as reaching it (projections touching along an edge, e.g. the walls of the
#: window's own hole, overlap it by rounding noise only)
OVERLAP = 1e-12


@dataclass
class Stage:
    """One stage of a chimney: the cavity ``conv(previous loop ∪ loop)`` between two
    parallel planes. ``loop`` (k, 3) is the convex hull of the walls' far edges, on the
    plane at ``height`` (part units along the separator's ``up`` from ``P``); ``cavity``
    (q, 4) are the cavity's half-spaces ``n · x <= d`` (outward unit normals); ``walls``
    the ids of the wall faces."""

    loop: np.ndarray
    height: float
    cavity: np.ndarray
    walls: frozenset[int]


@dataclass
class Separator:
    """An occluding face whose plane ``P`` separates the target from the workspace.

    ``frame`` is ``P``'s frame, ``up`` (3,) the unit normal of ``P`` that points from the
    target toward the workspace; heights are ``(x − frame.origin) · up``.
    """

    frame: PlaneFrame
    up: np.ndarray

    def heights(self, points: np.ndarray) -> np.ndarray:
        """(n,) heights of points (n, 3) above ``P``, part units."""
        return (np.asarray(points, dtype=np.float64) - self.frame.origin) @ self.up


def separator(frame: PlaneFrame, target_vertices: np.ndarray, front_vertices: np.ndarray,
              tol: float) -> Separator | None:
    """The separator on ``frame``'s plane when the target vertices (m, 3) lie more than
    ``tol`` on one side and the vertices (k, 3) of the workspace in front of the target lie
    on the other side or on the plane (within ``tol``); else None."""
    for up in (frame.normal, -frame.normal):
        sep = Separator(frame=frame, up=np.asarray(up, dtype=np.float64))
        if sep.heights(target_vertices).max() < -tol and sep.heights(front_vertices).min() >= -tol:
            return sep
    return None


@dataclass
class MeshIndex:
    """Triangles of a mesh by their (sorted) vertex-index edge, and its vertices' k-d tree."""

    keys: np.ndarray
    tris: np.ndarray
    n: int
    vertices: cKDTree

    @classmethod
    def of(cls, part: Part) -> "MeshIndex":
        """The index of ``part.mesh``."""
        f = np.asarray(part.mesh.faces, dtype=np.int64)
        e = np.sort(np.concatenate([f[:, [0, 1]], f[:, [1, 2]], f[:, [2, 0]]]), axis=1)
        n = len(part.mesh.vertices)
        keys = e[:, 0] * n + e[:, 1]
        order = np.argsort(keys, kind="stable")
        tris = np.tile(np.arange(len(f)), 3)[order]
        return cls(keys=keys[order], tris=tris, n=n, vertices=cKDTree(np.asarray(part.mesh.vertices)))

    def triangles(self, a: np.ndarray, b: np.ndarray) -> list[np.ndarray]:
        """For each edge (a[i], b[i]), the triangles that contain it."""
        lo, hi = np.minimum(a, b), np.maximum(a, b)
        k = lo * self.n + hi
        start = np.searchsorted(self.keys, k, side="left")
        stop = np.searchsorted(self.keys, k, side="right")
        return [self.tris[s:e] for s, e in zip(start, stop)]


@dataclass
class Chimney:
    """The stages found beyond a hole of the separator (possibly none)."""

    stages: list[Stage] = field(default_factory=list)


def chimney(part: Part, sep: Separator, hole: np.ndarray, own_faces: set[int], max_height: float,
            tol: float, index: MeshIndex | None = None) -> Chimney:
    """The chimney of the hole loop ``hole`` (k, 3; vertices of ``part.mesh``) of the
    separator's face (whose face ids are ``own_faces``).

    A stage is added while the faces beyond the current loop (one across each of its edges,
    and the faces across their side edges, and so on) are walls: planar faces whose vertices
    lie on the current plane or on one parallel plane further on, no higher than
    ``max_height`` (the workspace's lowest height). They close up into a band around the
    cavity, so a sight line that crosses no face leaves it through the polygon of the walls'
    far edges, inside the stage's ``loop`` (their convex hull). ``index`` is the part's
    :class:`MeshIndex`, built when not given."""
    out = Chimney()
    v = np.asarray(part.mesh.vertices, dtype=np.float64)
    tri = np.asarray(part.mesh.faces, dtype=np.int64)
    tface = part.triangle_face
    faces = part.faces
    index = index or MeshIndex.of(part)
    d, idx = index.vertices.query(hole)
    if np.any(d > 0):  # not the mesh's own vertices
        return out
    idx = np.asarray(idx, dtype=np.int64)
    a, b = idx, np.roll(idx, -1)
    below = set(own_faces)
    height = 0.0
    near = hole
    while True:
        walls: set[int] = set()
        for ts in index.triangles(a, b):
            other = {int(tface[t]) for t in ts} - below
            if len(ts) != 2 or len(other) != 1:
                return out  # an open or non-manifold edge, or an edge inside a face
            walls |= other
        z = None
        while True:  # grow the band across the walls' side edges until it closes
            wall_t = np.concatenate([faces[w].triangles for w in sorted(walls)])
            wall_v = np.unique(tri[wall_t].ravel())
            h = sep.heights(v[wall_v])
            top = h > height + tol
            if not top.any() or np.any(np.abs(h[~top] - height) > tol):
                return out
            z = float(h[top].max()) if z is None else z
            if np.any(np.abs(h[top] - z) > tol) or z > max_height + tol:
                return out
            t = tri[wall_t]
            e = np.vstack([t[:, [0, 1]], t[:, [1, 2]], t[:, [2, 0]]])
            owner = np.tile(tface[wall_t], 3)
            at_top = top[np.searchsorted(wall_v, e)]
            ring, grown = [], set()
            for k, ts in enumerate(index.triangles(e[:, 0], e[:, 1])):
                nb = {int(tface[x]) for x in ts} - {int(owner[k])}
                if len(ts) != 2:
                    return out
                if not nb or nb <= walls:
                    continue  # inside one wall, or between two
                if at_top[k].all():
                    ring.append(e[k])
                elif not at_top[k].any():
                    if not nb <= below:
                        return out  # the near edge of a wall borders something else
                else:
                    grown |= nb  # a side edge: the face across it belongs to the band
            if not grown:
                break
            walls |= grown
        if not ring:
            return out
        far_v = v[np.unique(np.array(ring))]
        rows = hull_halfspaces(np.vstack([near, far_v]))
        try:
            far = far_v[ConvexHull(sep.frame.to_2d(far_v)).vertices]
        except QhullError:
            return out
        if rows is None:
            return out
        out.stages.append(Stage(loop=far, height=z, cavity=rows, walls=frozenset(walls)))
        ring_e = np.array(ring)
        a, b = ring_e[:, 0], ring_e[:, 1]
        below = walls
        height = z
        near = far


def _stacked(vertices: list[np.ndarray]) -> tuple[np.ndarray, np.ndarray]:
    """The point sets (n_i, 3) stacked (N, 3), and where each starts (n,), for reduceat."""
    if not vertices:
        return np.zeros((0, 3)), np.zeros(0, dtype=np.int64)
    return np.vstack(vertices), np.cumsum([0] + [len(x) for x in vertices[:-1]]).astype(np.int64)


def _project(sep: Separator, target_vertices: np.ndarray, points: np.ndarray, height: float) -> np.ndarray:
    """(m, n, 2): the central projections of the points (n, 3) from every target vertex
    (m, 3) onto the plane ``height`` above ``P``, in ``P``'s frame."""
    ht = sep.heights(target_vertices)
    hp = sep.heights(points)
    s = (height - ht[:, None]) / (hp[None, :] - ht[:, None])
    x = target_vertices[:, None, :] + (points[None, :, :] - target_vertices[:, None, :]) * s[:, :, None]
    return sep.frame.to_2d(x.reshape(-1, 3)).reshape(len(target_vertices), len(points), 2)


@dataclass
class Occluders:
    """The occluders a window may have to keep, measured once against the separator:
    ``vertices`` (n_i, 3) each, and their lowest and highest heights above ``P`` (n,).
    ``flat[i]``, when not None, is occluder ``i``'s material (2-D, ``P``'s frame) for an
    occluder in a plane parallel to ``P``."""

    vertices: list[np.ndarray]
    lo: np.ndarray
    hi: np.ndarray
    flat: list[shapely.Geometry | None]
    stacked: np.ndarray
    starts: np.ndarray

    @classmethod
    def of(cls, sep: Separator, vertices: list[np.ndarray],
           flat: list[shapely.Geometry | None] | None = None) -> "Occluders":
        """Measure the occluders' vertices (n_i, 3) each against ``sep``."""
        n = len(vertices)
        stacked, starts = _stacked(vertices)
        h = sep.heights(stacked)
        lo = np.minimum.reduceat(h, starts) if n else np.zeros(0)
        hi = np.maximum.reduceat(h, starts) if n else np.zeros(0)
        return cls(vertices=vertices, lo=lo, hi=hi, flat=list(flat) if flat is not None else [None] * n,
                   stacked=stacked, starts=starts)

    def outside(self, rows: np.ndarray, tol: float) -> np.ndarray:
        """(n,) bool: occluders wholly beyond (by more than ``tol``) one of the planes
        ``rows`` (q, 4), ``n · x <= d`` inside."""
        if len(self.vertices) == 0:
            return np.zeros(0, dtype=bool)
        d = self.stacked @ rows[:, :3].T - rows[:, 3]
        return np.asarray((np.minimum.reduceat(d, self.starts, axis=0) > tol).any(axis=1))


def reaches(sep: Separator, target_vertices: np.ndarray, occ: Occluders, window: Polygon,
            stages: list[Stage], tol: float, exterior: bool = False) -> np.ndarray:
    """(n,) bool: which occluders a sight line through the window can reach.

    ``window`` is the hole polygon (2-D, ``P``'s frame), or with ``exterior`` the separator's
    outer polygon, the window being everything around it; ``stages`` its chimney. An
    occluder is kept when it has a vertex before ``P``, when it lies across the last stage's
    plane, when it meets a cavity (not separated from it by one of the cavity's planes), or
    when it lies at or beyond the last plane and its projection there overlaps the window
    (the last stage's loop). Everything else lies between ``P`` and the last plane outside
    the cavities, where no sight line through the window passes. An occluder lying in the
    last plane with a ``flat`` material is its own projection, holes included (the plate's
    other face, whose hole the chimney ends in).
    """
    n = len(occ.vertices)
    keep = np.zeros(n, dtype=bool)
    if n == 0:
        return keep
    top = stages[-1].height if stages else 0.0
    lo, hi = occ.lo, occ.hi
    keep |= lo < -tol
    beyond = ~keep & (lo >= top - tol)
    between = ~keep & ~beyond & (hi <= top + tol)
    keep |= ~keep & ~beyond & ~between  # across the last plane
    if between.any() and stages:
        sub = np.flatnonzero(between)
        allv, starts = _stacked([occ.vertices[i] for i in sub])
        for st in stages:
            d = allv @ st.cavity[:, :3].T - st.cavity[:, 3]  # (N, q), > 0 outside
            separated = (np.minimum.reduceat(d, starts, axis=0) >= -tol).any(axis=1)
            keep[sub[~separated]] = True
    if beyond.any():
        sub = np.flatnonzero(beyond)
        win = Polygon(sep.frame.to_2d(stages[-1].loop)) if stages else window
        # the projections of every target vertex through every occluder vertex, (m, N, 2):
        # their hull per occluder holds its projection from the whole target
        pts, starts = _stacked([occ.vertices[i] for i in sub])
        x = _project(sep, target_vertices, pts, top)
        ends = np.append(starts[1:], len(pts))
        cand = np.arange(len(sub))
        if not exterior:
            # cheap first: the projections' bounding boxes against the window's
            bmin = np.minimum.reduceat(x.min(axis=0), starts, axis=0)
            bmax = np.maximum.reduceat(x.max(axis=0), starts, axis=0)
            wlo, whi = np.array(win.bounds[:2]), np.array(win.bounds[2:])
            cand = np.flatnonzero(((bmin < whi) & (bmax > wlo)).all(axis=1))
        sub = sub[cand]
        if len(sub):
            shapes = np.array([shapely.MultiPoint(x[:, starts[k]:ends[k]].reshape(-1, 2)).convex_hull
                               for k in cand], dtype=object)
            for k, i in enumerate(sub):
                if occ.flat[i] is not None and hi[i] <= top + tol:
                    shapes[k] = occ.flat[i]
            if exterior and not stages:
                over = shapely.area(shapely.difference(shapes, win))
            else:
                over = shapely.area(shapely.intersection(shapes, win))
            keep[sub[over > OVERLAP * win.area]] = True
    return keep
