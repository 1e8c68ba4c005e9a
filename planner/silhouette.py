"""Silhouette faces of a closed solid, and the exact test that labels what they leave open.

For a closed solid ``S`` (its part strictly in front of the target, ``S'``), only faces on a
potential silhouette seen from the target shape the boundary of the occluded region. Let
``Ω = S ∪ ∪ O(G)`` over the *silhouette faces* ``G``:

* faces whose plane meets the target (class ``M``: neither strictly in front of every target
  point, class ``F``, nor strictly behind every one, class ``B``);
* one of the two faces at every edge between an ``F`` face and a ``B`` face;
* faces that cross the clip plane and are not ``F`` (their edge with the clipped solid's cap,
  which is ``F``, is then a silhouette edge).

**Claim.** Every boundary point ``p`` of the occluded region ``O(S')`` in front of the target
lies in ``Ω``. *Proof.* The pyramid ``P_p = conv({p} ∪ T)`` meets ``S'`` but not inside (else
nearby viewpoints would be occluded too), so it touches ``S'`` at some ``x`` on an open
segment ``(t*, p)``, ``t* ∈ T``, with no interior point of ``S'`` on that segment (or
``p ∈ S' ⊆ Ω``). If every face at ``x`` were strictly in front of ``t*``, the surface there
would be a graph seen along ``u = t* − x`` with the solid behind it, and ``x − εu`` (on the
segment) would be inside ``S'``; strictly behind, ``x + εu`` would. So a face at ``x`` is
edge-on to ``t*`` (class ``M``), or an edge at ``x`` joins a face in front of ``t*`` to one
behind it: an ``M`` face, or an ``F``–``B`` edge, one face of which is kept (both contain
``x``). Either way ``x`` lies on a silhouette face ``G``, so ``p ∈ O(G)``.

So each connected component of ``workspace − Ω`` is wholly visible or wholly occluded, and
one exact test per component (:func:`occluded_points`, by separating axes against every
occluding triangle) labels it. On finely tessellated curved parts this keeps a few per cent
of the faces (the counter's threaded studs: 2,125 of 23,059 front-facing faces).
"""

from __future__ import annotations

from dataclasses import dataclass, field
from typing import cast

import numpy as np
import trimesh

from planner.part import Face, Part, face_heights, face_sides
from planner.sheets import close_holes, edge_groups, split_sheets

#: boundary triangles of each cell probed just inside by :func:`label_cells`
PROBES = 12
#: triangles tested at once in :func:`occluded_points` (bounds the temporary arrays)
_CHUNK = 4096


def face_classes(part: Part, target_vertices: np.ndarray, tol: float) -> np.ndarray:
    """(n_faces,) int8: 1 where the face's plane has every target vertex (k, 3) strictly in
    front (more than ``tol``), -1 where strictly behind, 0 otherwise."""
    s_min, s_max = face_sides(part, target_vertices)
    return np.where(s_min > tol, 1, np.where(s_max < -tol, -1, 0)).astype(np.int8)


def silhouette_faces(part: Part, target_vertices: np.ndarray, normal: np.ndarray, offset: float,
                     tol: float, clip: float, skip: np.ndarray | None = None) -> list[Face]:
    """The silhouette faces of the closed solid ``part`` seen from the target (see the module
    docstring), among the faces reaching more than ``clip`` in front of the target plane
    ``normal · x = offset`` and not marked in ``skip`` (n_faces,) bool (the faces the target
    lies on: they bound no sight line). ``target_vertices`` (k, 3): the target's vertices."""
    mesh = part.mesh
    tf = part.triangle_face
    n_faces = len(part.faces)
    lo, hi = face_heights(part, normal, offset)
    front = hi > clip if skip is None else (hi > clip) & ~skip
    crossing = front & (lo <= clip)
    cls = face_classes(part, target_vertices, tol)
    keep = front & ((cls == 0) | (crossing & (cls != 1)))
    adj = np.asarray(mesh.face_adjacency)
    fa, fb = tf[adj[:, 0]], tf[adj[:, 1]]
    fb_edge = (fa != fb) & front[fa] & front[fb] & (cls[fa].astype(np.int16) * cls[fb] == -1)
    ea, eb = fa[fb_edge], fb[fb_edge]
    # one face per F-B edge suffices (both contain the edge): cover the edges greedily with
    # the faces that have most of them
    degree = np.bincount(np.concatenate([ea, eb]), minlength=n_faces)
    for a, b in zip(ea.tolist(), eb.tolist()):
        if not (keep[a] or keep[b]):
            keep[a if degree[a] >= degree[b] else b] = True
    return [part.faces[i] for i in np.flatnonzero(keep)]


def applicable(part: Part) -> bool:
    """True when ``part`` is a closed, consistently wound solid of positive volume (the
    silhouette argument needs an inside and an outside)."""
    return bool(part.watertight and part.mesh.volume > 0)


def occluded_points(points: np.ndarray, triangles: np.ndarray, pieces: list[np.ndarray],
                    normal: np.ndarray, offset: float, clip: float,
                    boxes: TriangleBoxes | None = None) -> np.ndarray:
    """(n,) bool: which viewpoints (n, 3) do not see every convex target piece (j, 3) whole
    past the occluding triangles (m, 3, 3), counting only what lies more than ``clip`` in front
    of the target plane ``normal · x = offset``.

    Exact up to rounding: for each piece the viewing pyramid, cut at height ``clip``, is
    tested against every triangle by the separating-axis theorem (faces of both, and the cross
    products of their edges). Points within ``2 clip`` of the target plane count as occluded.
    ``boxes``: the triangles' :class:`TriangleBoxes`, when the caller has them.
    """
    tri = np.asarray(triangles, dtype=np.float64).reshape(-1, 3, 3)
    pts = np.asarray(points, dtype=np.float64).reshape(-1, 3)
    if boxes is None and len(pts) > 1:
        boxes = TriangleBoxes.of(tri)  # once for all the points
    return np.array([float(p @ normal - offset) <= 2.0 * clip
                     or bool(len(_blockers(p, tri, boxes, pieces, normal, offset, clip, first=True)))
                     for p in pts], dtype=bool)


def blocking_triangles(point: np.ndarray, triangles: np.ndarray, pieces: list[np.ndarray],
                       normal: np.ndarray, offset: float, clip: float,
                       boxes: TriangleBoxes | None = None) -> np.ndarray:
    """Indices (b,) of the occluding triangles (m, 3, 3) that meet the viewing pyramid of
    ``point`` (3,) and some convex target piece, cut ``clip`` above the target plane (the
    test of :func:`occluded_points`). Empty when ``point`` sees the whole target; a point
    within ``2 clip`` of the target plane is blocked by nothing here (it counts as occluded
    by its height alone). ``boxes``: the triangles' :class:`TriangleBoxes`, when the caller
    has them."""
    p = np.asarray(point, dtype=np.float64).reshape(3)
    if float(p @ normal - offset) <= 2.0 * clip:
        return np.zeros(0, dtype=np.int64)
    tri = np.asarray(triangles, dtype=np.float64).reshape(-1, 3, 3)
    return _blockers(p, tri, boxes, pieces, normal, offset, clip, first=False)


#: triangles per block of :class:`TriangleBoxes`
BOX_BLOCK = 32


@dataclass(frozen=True)
class TriangleBoxes:
    """The bounding boxes of triangles (m, 3, 3), in blocks of :data:`BOX_BLOCK` spatial
    neighbours (by the Morton order of their centroids), each block with the box of its
    triangles: a box query reads the blocks' boxes, then the triangles of the blocks it
    meets, not every triangle (the probes of a cell are tested against every triangle of
    the part, 84,000 on the counter)."""

    #: triangle indices in block order (m,)
    order: np.ndarray
    #: the triangles' boxes in block order (m, 3) each
    lo: np.ndarray
    hi: np.ndarray
    #: the blocks' boxes (b, 3) each
    block_lo: np.ndarray
    block_hi: np.ndarray

    @classmethod
    def of(cls, tri: np.ndarray) -> TriangleBoxes:
        """The boxes of the triangles ``tri`` (m, 3, 3)."""
        m = len(tri)
        if not m:
            none = np.zeros((0, 3))
            return cls(order=np.zeros(0, dtype=np.int64), lo=none, hi=none, block_lo=none, block_hi=none)
        lo, hi = tri.min(axis=1), tri.max(axis=1)
        c = 0.5 * (lo + hi)
        span = np.maximum(np.ptp(c, axis=0), 1e-300)
        q = np.minimum(((c - c.min(axis=0)) / span * 1023.0).astype(np.int64), 1023)
        code = np.zeros(m, dtype=np.int64)
        for bit in range(10):
            for axis in range(3):
                code |= ((q[:, axis] >> bit) & 1) << (3 * bit + axis)
        order = np.argsort(code, kind="stable")
        lo, hi = lo[order], hi[order]
        starts = np.arange(0, m, BOX_BLOCK)
        return cls(order=order, lo=lo, hi=hi, block_lo=np.minimum.reduceat(lo, starts, axis=0),
                   block_hi=np.maximum.reduceat(hi, starts, axis=0))

    def meeting(self, lo: np.ndarray, hi: np.ndarray, axes: np.ndarray | None = None,
                a_lo: np.ndarray | None = None, a_hi: np.ndarray | None = None) -> np.ndarray:
        """Indices (k,), ascending, of the triangles whose boxes meet the box ``lo``..``hi``
        (3,) each (touching counts) and, with ``axes`` (a, 3), the slabs ``a_lo <= axes · x
        <= a_hi`` (a,) each: a convex body's extent along its own face normals, so that a
        long thin body (a grazing viewing pyramid) leaves out the blocks that its box holds
        and it misses."""
        def keep(b_lo: np.ndarray, b_hi: np.ndarray) -> np.ndarray:
            inside = np.asarray(((b_hi >= lo) & (b_lo <= hi)).all(axis=1))
            if axes is not None and inside.any():
                at = np.flatnonzero(inside)
                c, h = 0.5 * (b_lo[at] + b_hi[at]), 0.5 * (b_hi[at] - b_lo[at])
                mid, reach = c @ axes.T, h @ np.abs(axes).T  # (n, a): each box's range on each axis
                inside[at] = ((mid + reach >= a_lo) & (mid - reach <= a_hi)).all(axis=1)
            return inside

        blocks = np.flatnonzero(keep(self.block_lo, self.block_hi))
        if not len(blocks):
            return np.zeros(0, dtype=np.int64)
        idx = (blocks[:, None] * BOX_BLOCK + np.arange(BOX_BLOCK)).ravel()
        idx = idx[idx < len(self.order)]
        return np.sort(self.order[idx[keep(self.lo[idx], self.hi[idx])]])


def _blockers(p: np.ndarray, tri: np.ndarray, boxes: TriangleBoxes | None, pieces: list[np.ndarray],
              normal: np.ndarray, offset: float, clip: float, first: bool) -> np.ndarray:
    """Indices of the triangles (m, 3, 3), with their ``boxes`` (None: their bounds read
    here), that meet the pyramid of ``p`` (more than ``2 clip`` above the target plane); with
    ``first`` only up to the first chunk holding a hit (the answer to "is ``p`` occluded"
    only)."""
    hp = float(p @ normal - offset)
    tri_lo, tri_hi = (tri.min(axis=1), tri.max(axis=1)) if boxes is None else (None, None)
    found: list[np.ndarray] = []
    for piece in pieces:
        base = piece + (clip / hp) * (p - piece)  # the pyramid's section at height clip
        verts = np.vstack([base, p])
        lo, hi = verts.min(axis=0), verts.max(axis=0)
        faces = _pyramid_faces(base, p)
        if boxes is not None:
            proj = verts @ faces.T
            near = boxes.meeting(lo, hi, faces, proj.min(axis=0), proj.max(axis=0))
        else:
            near = np.flatnonzero(((tri_hi >= lo) & (tri_lo <= hi)).all(axis=1))
        if not len(near):
            continue
        t = tri[near]
        t_e = np.roll(t, -1, axis=1) - t  # (m, 3, 3) edges
        hits = near[_pyramid_hits(base, p, t, t_e, np.cross(t_e[:, 0], t_e[:, 1]), first, faces)]
        if len(hits):
            found.append(hits)
            if first:
                break
    return np.unique(np.concatenate(found)) if found else np.zeros(0, dtype=np.int64)


def _pyramid_faces(base: np.ndarray, apex: np.ndarray) -> np.ndarray:
    """The face normals (k+1, 3) of the pyramid (apex (3,), convex base (k, 3)): its base's
    and its k sides' (not unit length)."""
    base_e = np.roll(base, -1, axis=0) - base
    return np.vstack([np.cross(base_e[0], base_e[1]), np.cross(base - apex, base_e)])


def _pyramid_hits(base: np.ndarray, apex: np.ndarray, tri: np.ndarray, tri_e: np.ndarray,
                  tri_n: np.ndarray, first: bool = False, faces: np.ndarray | None = None) -> np.ndarray:
    """Indices of the triangles (m, 3, 3) that meet the pyramid (apex (3,), convex base
    (k, 3)); with ``first``, only those of the first chunk of :data:`_CHUNK` that has any.
    ``faces``: the pyramid's :func:`_pyramid_faces`, when the caller has them."""
    k = len(base)
    verts = np.vstack([base, apex])  # (k+1, 3)
    base_e = np.roll(base, -1, axis=0) - base
    side_e = base - apex
    edges = np.vstack([base_e, side_e])  # (2k, 3)
    if faces is None:
        faces = _pyramid_faces(base, apex)
    # cheap first: the triangles wholly beyond one of the pyramid's face planes are separated
    # on that axis already (the same test as below, on k + 1 of its axes)
    fv = verts @ faces.T  # (k+1 vertices, k+1 faces)
    f_lo, f_hi = fv.min(axis=0), fv.max(axis=0)
    tf = np.einsum("mvk,fk->mfv", tri, faces)  # (m, k+1, 3)
    cut = ((tf.min(axis=2) > f_hi) | (tf.max(axis=2) < f_lo)).any(axis=1)
    keep = np.flatnonzero(~cut)
    tri, tri_e, tri_n = tri[keep], tri_e[keep], tri_n[keep]
    out: list[np.ndarray] = []
    for s in range(0, len(tri), _CHUNK):
        t = tri[s : s + _CHUNK]
        m = len(t)
        axes = np.concatenate([
            np.broadcast_to(faces, (m, k + 1, 3)),
            tri_n[s : s + _CHUNK, None, :],
            np.cross(edges[None, :, None, :], tri_e[s : s + _CHUNK, None, :, :]).reshape(m, 6 * k, 3),
        ], axis=1)  # (m, A, 3)
        pv = np.einsum("mak,vk->mav", axes, verts)
        tv = np.einsum("mak,mvk->mav", axes, t)
        sep = (pv.max(axis=2) < tv.min(axis=2)) | (tv.max(axis=2) < pv.min(axis=2))
        hit = np.flatnonzero(~sep.any(axis=1))
        if len(hit):
            out.append(keep[s + hit])
            if first:
                break
    return np.concatenate(out) if out else np.zeros(0, dtype=np.int64)


#: vertices of a boolean result closer than about this fraction of its bounding box's
#: diagonal are merged (:func:`merge_close_vertices`)
MERGE_REL = 1e-10
#: trimesh's own rounding (``trimesh.tol.merge``, 1e-8 part units): the grid is never coarser
MERGE_DIGITS = 8


def merge_close_vertices(mesh: trimesh.Trimesh) -> None:
    """Merge the vertices of ``mesh`` (in place, triangle order kept) that round to the same
    point on a grid of ``10**-d`` part units: ``d`` the digits of :data:`MERGE_REL` × the
    mesh's bounding-box diagonal, at least :data:`MERGE_DIGITS`. trimesh's fixed 1e-8 part
    units is a millionth of a 10 mm part given in metres, and merged vertices of the
    booleans' slivers there (``fandisk.obj`` scaled by 1e-3 planned a visible volume 5e-7 of
    itself off the same part in its own units); on a mesh of 100 part units across or more
    (a boolean result: about the workspace's size) the grid is trimesh's. The digits stop
    where the grid's integers would pass 2**62, and at 300."""
    v = np.asarray(mesh.vertices)
    digits = MERGE_DIGITS
    if len(v):
        diag = float(np.linalg.norm(np.ptp(v, axis=0)))
        if diag > 0:
            digits = max(digits, int(np.floor(-np.log10(MERGE_REL * diag))))
        digits = min(digits, 300, int(np.floor(np.log10(2.0**62 / max(float(np.abs(v).max()), 1e-300)))))
    mesh.merge_vertices(digits_vertex=digits)


def split_cells(mesh: trimesh.Trimesh) -> list[trimesh.Trimesh]:
    """The closed cells of a boolean result's boundary ``mesh``, each closed (every edge
    shared by two of its triangles).

    Coincident vertices are merged first (:func:`merge_close_vertices`), so a
    thin film the booleans leave between two cells collapses onto edges. Cells are the
    triangles joined across edges that exactly two triangles share, so cells that meet only
    along an edge, at a vertex or across a collapsed film come apart (the labels of the
    silhouette plans rest on this). A cell that is not closed then is made so: the hole
    its film's triangles leave is filled (:func:`planner.sheets.close_holes`), and an edge
    where it meets itself gets its vertices split sheet by sheet
    (:func:`planner.sheets.split_sheets`)."""
    groups = CellGroups.of(mesh)
    return [groups.mesh(i) for i in range(len(groups))]


@dataclass
class CellGroups:
    """The cells of :func:`split_cells` before they are made meshes: the ``merged`` mesh
    (coincident vertices merged), each cell's triangles of it (``groups``) and the cells
    not closed as they are (``open``). A refinement (``planner.cells``) makes meshes only
    of the cells it has not seen before (:meth:`key`)."""

    merged: trimesh.Trimesh
    groups: list[np.ndarray]
    open: set[int]

    @classmethod
    def of(cls, mesh: trimesh.Trimesh) -> CellGroups:
        """The cells of the boolean result's boundary ``mesh`` (see :func:`split_cells`)."""
        if len(mesh.faces) == 0:
            return cls(merged=mesh, groups=[], open=set())
        merged = trimesh.Trimesh(np.asarray(mesh.vertices), np.asarray(mesh.faces), process=False)
        merge_close_vertices(merged)  # keeps the triangle order
        groups = trimesh.graph.connected_components(merged.face_adjacency, nodes=np.arange(len(merged.faces)),
                                                    min_len=1)
        # the cells not closed: some edge holds other than two of their triangles (a hole where
        # their film went, or an edge they meet themselves on)
        group_of = np.empty(len(merged.faces), dtype=np.int64)
        for i, g in enumerate(groups):
            group_of[g] = i
        order, starts, counts = edge_groups(np.asarray(merged.faces))
        key = np.repeat(np.arange(len(counts)), counts) * len(groups) + group_of[order // 3]
        uniq, per = np.unique(key, return_counts=True)
        return cls(merged=merged, groups=list(groups), open=set((uniq[per != 2] % len(groups)).tolist()))

    def __len__(self) -> int:
        return len(self.groups)

    def key(self, i: int) -> tuple[float, ...]:
        """Cell ``i``'s identity across refinements: its triangle count and the bounds of its
        triangles (a cell that a refinement's boolean did not touch keeps its triangles)."""
        corners = np.asarray(self.merged.vertices)[np.asarray(self.merged.faces)[self.groups[i]].ravel()]
        return (float(len(self.groups[i])), *corners.min(axis=0).tolist(), *corners.max(axis=0).tolist())

    def mesh(self, i: int) -> trimesh.Trimesh:
        """Cell ``i`` as a closed mesh."""
        # one group, appended: every submesh is a single Trimesh
        c = cast(trimesh.Trimesh, self.merged.submesh([self.groups[i]], append=True))
        if i in self.open:
            return trimesh.Trimesh(*split_sheets(np.asarray(c.vertices), close_holes(np.asarray(c.faces))),
                                   process=False)
        return c


@dataclass
class Labels:
    """The cells of :func:`label_cells`: ``visible`` and ``occluded`` ones, and the
    ``unsure`` ones as (cell, (q, 3) its probe points found occluded; empty when the cell
    gave no interior point)."""

    visible: list[trimesh.Trimesh] = field(default_factory=list)
    occluded: list[trimesh.Trimesh] = field(default_factory=list)
    unsure: list[tuple[trimesh.Trimesh, np.ndarray]] = field(default_factory=list)


def label_cells(cells: list[trimesh.Trimesh], triangles: np.ndarray, pieces: list[np.ndarray],
                normal: np.ndarray, offset: float, clip: float, depth: float,
                probes: int = PROBES, seed: int = 0,
                known: dict[tuple[float, ...], bool] | None = None,
                keys: list[tuple[float, ...]] | None = None,
                boxes: TriangleBoxes | None = None) -> Labels:
    """Split the cells left open by silhouette faces into visible and occluded ones by the
    exact test (:func:`occluded_points`) of points inside each: three deep ones, and
    ``probes`` just (``depth``) inside randomly chosen boundary triangles (``seed``), which
    would catch an occluded pocket joined to a visible cell by rounding. A cell whose points
    disagree, or that yields no interior point, is ``unsure``. ``known`` maps a cell's key
    (``keys[i]`` for ``cells[i]``: :meth:`CellGroups.key`) to the label of cells labelled
    before (the cells a refinement left unchanged); it is updated with the new labels.
    ``boxes``: the triangles' :class:`TriangleBoxes`, when the caller has them."""
    if known is not None and (keys is None or len(keys) != len(cells)):
        raise ValueError("known labels need one key per cell")
    out = Labels()
    for i, cell in enumerate(cells):
        key = keys[i] if keys is not None else None
        if known is not None and key in known:
            (out.occluded if known[key] else out.visible).append(cell)
            continue
        pts = interior_points(cell, probes=probes, depth=depth, seed=seed)
        votes = occluded_points(pts, triangles, pieces, normal, offset, clip, boxes=boxes)
        if len(pts) and not votes.any():
            out.visible.append(cell)
        elif len(pts) and votes.all():
            out.occluded.append(cell)
        else:
            out.unsure.append((cell, pts[votes]))
            continue
        if known is not None and key is not None:
            known[key] = bool(votes.all())
    return out


def interior_points(mesh: trimesh.Trimesh, count: int = 3, probes: int = 0, depth: float = 0.0,
                    seed: int = 0) -> np.ndarray:
    """Points (c, 3) inside the closed ``mesh``, found along the inward normals of its
    triangles (float64 ray tests, :func:`nearest_hits`): from each of its ``count`` largest
    triangles, halfway to the next surface the ray meets; from ``probes`` randomly chosen
    ones, ``depth`` in (or halfway, when the next surface is nearer). Empty when the mesh has
    no faces."""
    if len(mesh.faces) == 0:
        return np.zeros((0, 3))
    rng = np.random.default_rng(seed)
    big = np.argsort(-mesh.area_faces)[:count]
    rand = rng.choice(len(mesh.faces), size=min(probes, len(mesh.faces)), replace=False)
    order = np.concatenate([big, rand])
    origins = mesh.triangles_center[order]
    dirs = -mesh.face_normals[order]
    dist = nearest_hits(origins, dirs, np.asarray(mesh.triangles, dtype=np.float64), order,
                        1e-9 * mesh.scale)
    out = []
    for r in range(len(order)):
        if np.isfinite(dist[r]):
            step = 0.5 * dist[r] if r < len(big) else min(depth, 0.5 * dist[r])
            out.append(origins[r] + dirs[r] * step)
    return np.array(out).reshape(-1, 3)


#: barycentric slack of :func:`nearest_hits`: a ray through a shared edge or vertex meets
#: the triangles on both sides
HIT_SLACK = 1e-9


def nearest_hits(origins: np.ndarray, dirs: np.ndarray, triangles: np.ndarray, skip: np.ndarray,
                 beyond: float) -> np.ndarray:
    """(r,) distance (part units) along each ray, from ``origins`` (r, 3) along the unit
    ``dirs`` (r, 3), to the nearest of the ``triangles`` (m, 3, 3) it crosses farther than
    ``beyond``, leaving out triangle ``skip[i]`` (the ray's own) for ray ``i``; ``inf`` where
    it crosses none. A cell's probes are a few rays, for which a spatial index costs more to
    build than it saves: every triangle is projected along each ray (one matrix product) and
    those whose projected bounds hold the ray's are tested exactly (Moller-Trumbore,
    float64)."""
    r = len(origins)
    out = np.full(r, np.inf)
    if r == 0 or len(triangles) == 0:
        return out
    # two unit vectors across each ray: a triangle the ray crosses holds the ray's point in
    # the bounds of its projection on them
    a = np.cross(dirs, np.where(np.abs(dirs[:, :1]) < 0.9, [[1.0, 0.0, 0.0]], [[0.0, 1.0, 0.0]]))
    with np.errstate(divide="ignore", invalid="ignore"):
        # a zero direction (the normal of a collapsed triangle) gives NaN: that ray holds
        # no triangle's bounds and crosses nothing
        a /= np.linalg.norm(a, axis=1, keepdims=True)
    b = np.cross(dirs, a)
    across = np.concatenate([a, b]).T  # (3, 2r)
    at = np.concatenate([(origins * a).sum(axis=1), (origins * b).sum(axis=1)])  # (2r,)
    pad = 1e-9 * (1.0 + float(np.abs(triangles).max()))
    pairs: list[tuple[np.ndarray, np.ndarray]] = []
    step = max(1, 2_000_000 // (6 * r))
    for s in range(0, len(triangles), step):
        proj = (triangles[s:s + step].reshape(-1, 3) @ across).reshape(-1, 3, 2 * r)
        held = (proj.min(axis=1) <= at + pad) & (proj.max(axis=1) >= at - pad)  # (k, 2r)
        tri, ray = np.nonzero(held[:, :r] & held[:, r:])
        pairs.append((tri + s, ray))
    tri = np.concatenate([p[0] for p in pairs])
    ray = np.concatenate([p[1] for p in pairs])
    keep = tri != skip[ray]
    tri, ray = tri[keep], ray[keep]
    if len(tri) == 0:
        return out
    t3 = triangles[tri]
    v0 = t3[:, 0]
    e1 = t3[:, 1] - v0
    e2 = t3[:, 2] - v0
    o, d = origins[ray], dirs[ray]
    with np.errstate(divide="ignore", invalid="ignore"):  # sliver triangles of boolean results
        pv = np.cross(d, e2)
        det = np.einsum("ij,ij->i", e1, pv)
        inv = 1.0 / det
        tv = o - v0
        u = np.einsum("ij,ij->i", tv, pv) * inv
        qv = np.cross(tv, e1)
        v = np.einsum("ij,ij->i", d, qv) * inv
        t = np.einsum("ij,ij->i", e2, qv) * inv
        hit = ((det != 0) & (u >= -HIT_SLACK) & (v >= -HIT_SLACK) & (u + v <= 1 + HIT_SLACK)
               & (t > beyond))
    np.minimum.at(out, ray[hit], t[hit])
    return out
