"""Which faces can block the target, and how each is evaluated.

:func:`select_faces` gives the candidate face sets of a part (every face for an open mesh;
front-facing, back-facing and silhouette faces for a closed solid); :func:`face_jobs`
groups the chosen faces into :class:`FaceJob` s (a loop tree, or convex pieces);
:func:`cull_hidden` drops the faces hidden from the whole target behind a convex piece of
material. The regions the jobs occlude are built in :mod:`planner.occlusion`.
"""

from __future__ import annotations

from dataclasses import dataclass, field
from typing import Callable

import numpy as np
from scipy.spatial import ConvexHull
from shapely.geometry import Polygon

from planner.booleans import manifold_hull, solid_manifold, union
from planner.convex import point_sets, sets_inside, viewing_halfspaces
from planner.part import Face, Part, face_convex_pieces, face_heights, face_sides
from planner.polygon import PlaneFrame, is_convex_2d, newell_normal, pieces_bound_2d, plane_frame
from planner.silhouette import applicable, silhouette_faces
from planner.target import Target
from planner.trees import LoopNode, face_loop_trees, plane_key, split_material, tree_face_ids
from planner.winding import winding_number


@dataclass
class FaceJob:
    """One occluding face (or a nest of coplanar faces) and how to evaluate it."""

    face_ids: list[int]
    frame: PlaneFrame | None = None
    tree: LoopNode | None = None  # the loop tree, for faces wholly in front of the target
    pieces: list[np.ndarray] = field(default_factory=list)  # else: convex pieces
    #: convex solids, each the points (k, 3) whose hull it is (``planner.prisms``)
    solids: list[np.ndarray] = field(default_factory=list)
    grow: float = 0.0  # > 0: the slab that much around each piece counts as occluded too
    owner: int = 0  # index of the part it belongs to: 0 the part, 1... the extra occluders

    @property
    def plane(self) -> PlaneFrame:
        """The frame of a loop-tree job's plane (jobs of convex pieces have none)."""
        assert self.frame is not None, "only a loop-tree job has a plane frame"
        return self.frame


def own_faces(part: Part, target: Target, in_plane: float,
              heights: tuple[np.ndarray, np.ndarray] | None = None) -> np.ndarray:
    """(n_faces,) bool: the faces the target lies on: wholly within ``in_plane`` part units
    of its plane, on either side, and with a bounding box that meets the target's (grown by
    ``in_plane``). They never block it, whatever the clip height (a polygon given a rounding
    error below its face). ``heights``: the faces' :func:`planner.part.face_heights` over the
    target's plane, when the caller has them."""
    lo, hi = heights if heights is not None else face_heights(part, target.normal, target.offset)
    near = np.flatnonzero((hi <= in_plane) & (lo >= -in_plane))
    out = np.zeros(len(part.faces), dtype=bool)
    if len(near) == 0:
        return out
    t_lo = np.vstack(target.pieces).min(axis=0) - in_plane
    t_hi = np.vstack(target.pieces).max(axis=0) + in_plane
    v = np.asarray(part.mesh.vertices)
    f = np.asarray(part.mesh.faces)
    for i in near.tolist():
        pts = v[f[part.faces[i].triangles].ravel()]
        out[i] = bool(np.all(pts.min(axis=0) <= t_hi) and np.all(pts.max(axis=0) >= t_lo))
    return out


def select_faces(part: Part, target: Target, tol: float, clip: float,
                 silhouette: bool = True, in_plane: float | None = None) -> dict[str, list[Face]]:
    """The candidate sets of faces of ``part`` that can block the target.

    Only faces reaching more than ``clip`` in front of the target plane can block, and none
    that the target lies on within ``in_plane`` (:func:`own_faces`; default ``clip``). For an
    open mesh every such face is kept (``{"all": ...}``). For a closed solid a blocked sight
    line both enters and leaves the solid, so either the faces whose outward normal points
    toward some target point (``"front-facing"``) suffice, or those pointing away from some
    target point (``"back-facing"``, exact once the solid itself is also removed from the
    viewing region); with ``silhouette`` also the far smaller set of
    ``planner.silhouette.silhouette_faces`` (``"silhouette"``: exact once the solid is
    removed and every component the faces leave open is labelled by an exact test). The
    caller picks the cheapest.
    """
    faces = part.faces
    tv = np.vstack(target.pieces)
    heights = face_heights(part, target.normal, target.offset)
    reach = heights[1]
    s_min, s_max = face_sides(part, tv)
    own = own_faces(part, target, in_plane, heights) if in_plane is not None and in_plane > clip else None
    above = reach > clip if own is None else (reach > clip) & ~own
    every = [faces[i] for i in np.flatnonzero(above)]
    front = [faces[i] for i in np.flatnonzero(above & (s_max > tol))]
    back = [faces[i] for i in np.flatnonzero(above & (s_min < -tol))]
    if not part.watertight:
        return {"all": every}
    options = {"front-facing": front, "back-facing": back}
    if silhouette and applicable(part):
        options["silhouette"] = silhouette_faces(part, tv, target.normal, target.offset, tol, clip, skip=own)
    return options


#: most target points :func:`material_at` tests when the part makes no manifold3d
#: solid (the winding number costs points x triangles: 8 points against the counter's 84,000
#: triangles take about 0.15 s)
FRONT_SAMPLES = 8
#: share of a slab over the target that material must fill to count (rounding leaves less)
FRONT_SHARE = 1e-6


def material_at(part: Part, target: Target, lo: float, hi: float, margin: float) -> np.ndarray | None:
    """A target point (3,) over which the closed part's material lies between heights ``lo``
    and ``hi`` (part units along the target's normal; negative: behind it), or None when no
    material does, or for a part that is not closed. Tested exactly over the target's convex
    pieces each shrunk by ``margin`` part units: manifold3d's intersection of the part's
    solid with that slab fills more than :data:`FRONT_SHARE` of it. The margin leaves out a
    wall that leans over the target's edge (a dovetail: ``angle_block.STL``'s face 116 has
    one at 53°, whose material over the face is a strip ``hi`` × cot 53° wide), from which
    the target is seen at a slant. A part manifold3d refuses is tested at
    :data:`FRONT_SAMPLES` target points by the winding number instead.

    The face sets of :func:`select_faces` rest on every sight line starting outside the
    solid: it enters through a front-facing face. A target on a face but wound the other
    way (facing into the part), or covered by material, sends its sight lines out through
    back faces only, and the front-facing plan would call the far side of the part visible
    (``angle_block.STL``'s largest recessed face wound backwards: 13.9 cubic units where
    nothing sees it); ``planner.region`` asks this before it plans."""
    if not part.watertight:
        return None
    solid = solid_manifold(part.mesh)
    n = target.normal
    if solid is None:
        return _sampled_at(part, target, 0.5 * (lo + hi))
    frame = target.frame
    shrunk = []
    for piece in target.pieces:
        inner = Polygon(frame.to_2d(piece)).buffer(-margin, join_style="mitre")
        if not inner.is_empty and inner.geom_type == "Polygon":
            shrunk.append(frame.to_3d(np.asarray(inner.exterior.coords)[:-1]))
    if not shrunk:
        return None
    slab = union([manifold_hull(np.vstack([piece + lo * n, piece + hi * n])) for piece in shrunk])
    cut = solid ^ slab
    if cut.volume() <= FRONT_SHARE * slab.volume():
        return None
    # a point of the largest piece of material there (convex: its vertices' mean is inside)
    piece = max(cut.decompose(), key=lambda m: m.volume())
    c = np.asarray(piece.to_mesh64().vert_properties, dtype=np.float64)[:, :3].mean(axis=0)
    return np.asarray(c - (c @ n - target.offset) * n)


def _sampled_at(part: Part, target: Target, height: float) -> np.ndarray | None:
    """:func:`material_at` at ``height`` over each convex piece's centroid and its vertices
    drawn a tenth of the way in, at most :data:`FRONT_SAMPLES` of them, by the winding
    number."""
    pts = []
    for piece in target.pieces:
        c = piece.mean(axis=0)
        pts.append(c[None])
        pts.append(piece + 0.1 * (c - piece))
    samples = np.vstack(pts)
    if len(samples) > FRONT_SAMPLES:
        samples = samples[np.linspace(0, len(samples) - 1, FRONT_SAMPLES).round().astype(np.int64)]
    inside = winding_number(part.mesh, samples + height * target.normal) > 0.5
    return samples[int(np.argmax(inside))] if inside.any() else None


RULE_RANK = {"all": 0, "front-facing": 0, "prisms": 0, "back-facing": 1, "silhouette": 2}


def pieces_lower_bound(faces: list[Face], stop: float = np.inf) -> int:
    """A lower bound on how many convex pieces the faces' polygons split into (the count
    ``face_jobs(..., "pieces")`` makes, :func:`face_convex_pieces`), or a number past
    ``stop`` once the sum passes it.

    A convex partition of a polygon with ``h`` holes and ``r`` reflex vertices (the outer
    loop's vertices turning against it, and every vertex of a hole turning with the hole,
    since the polygon lies outside it) has at least ``ceil(r / 2) + 1 - h`` pieces: each
    reflex vertex ends a cut, a cut resolves at most its two ends, and every cut but the
    (at most ``h``) cuts that join a hole to the rest adds one piece (Chazelle's bound,
    Steiner points allowed). A face of one triangle is one piece."""
    total = 0
    for face in faces:
        total += _face_pieces_bound(face) if len(face.triangles) > 1 else 1
        if total > stop:
            break
    return total


def _face_pieces_bound(face: Face) -> int:
    frame = plane_frame(face.normal, face.centroid)
    return pieces_bound_2d([frame.to_2d(np.asarray(loop, dtype=np.float64)) for loop in face.loops])


def jobs_cost(jobs: list[FaceJob], prune_depth: int | None) -> int:
    """Rough number of convex regions the jobs will need."""
    cost = 0
    for job in jobs:
        if job.tree is None:
            cost += len(job.pieces) * (2 if job.grow > 0 else 1) + len(job.solids)
        else:
            c = job.tree.count()
            cost += c["convex_nodes"] if prune_depth is None else 1
    return cost


def convex_simple(face: Face) -> bool:
    """A face without holes whose outline is convex: its tree is a single node, so it is
    one convex piece and needs no tree."""
    if len(face.loops) != 1:
        return False
    frame = plane_frame(face.normal, face.centroid)
    return is_convex_2d(frame.to_2d(face.loops[0]))


#: faces between two calls of :func:`face_jobs`'s ``check``
CHECK_EVERY = 100


def face_jobs(part: Part, faces: list[Face], target: Target, clip: float,
              decomposition: str = "trees", check: Callable[[], None] | None = None) -> list[FaceJob]:
    """Group the selected faces into evaluation jobs: with ``decomposition="trees"`` a loop
    tree for faces wholly in front of the target (coplanar faces nested in one another's
    holes share one tree); convex pieces from the triangles for the rest (faces that reach
    the target plane or whose loops pinch), and for every face with ``"pieces"``.
    ``check`` (raising to stop, as a plan's budget does) is called every
    :data:`CHECK_EVERY` faces."""
    v = np.asarray(part.mesh.vertices)
    f = np.asarray(part.mesh.faces)
    heights = v @ target.normal - target.offset
    treeable = []
    jobs: list[FaceJob] = []
    # planes holding a face with holes: a convex face there may be an island in a hole
    holed = {plane_key(part, fc) for fc in faces if len(fc.loops) > 1}
    for i, face in enumerate(faces):
        if check is not None and i % CHECK_EVERY == CHECK_EVERY - 1:
            check()
        simple = len(face.triangles) > 1 and convex_simple(face)
        if (decomposition == "trees" and len(face.triangles) > 1 and heights[f[face.triangles]].min() > clip
                and (not simple or plane_key(part, face) in holed)):
            treeable.append(face)
        else:
            # a convex face without holes is its own one piece, and so is one triangle
            # (face_convex_pieces' answer, without its per-face overhead: the counter's
            # candidate sets hold 104,000 faces)
            pieces = [face.loops[0]] if simple else \
                [v[f[face.triangles[0]]]] if len(face.triangles) == 1 else face_convex_pieces(part, face)
            jobs.append(FaceJob(face_ids=[face.id], pieces=pieces))
    if check is not None:
        check()
    trees, rejected = face_loop_trees(part, treeable)
    for face in rejected:
        jobs.append(FaceJob(face_ids=[face.id], pieces=face_convex_pieces(part, face)))
    for frame, top in trees:
        jobs.append(FaceJob(face_ids=tree_face_ids(top), frame=frame, tree=top))
    return jobs


#: how many of the largest solid convex material pieces are tried as blockers
MAX_BLOCKERS = 24
#: faces with more holes than this offer no blockers (their convex pieces are narrow)
MAX_BLOCKER_HOLES = 8
#: most (vertex, row) pairs :func:`cull_hidden` tests at once (``planner.convex.inside_rows``;
#: the counter's face 169 as target made a 7 GiB array at once)
CULL_BLOCK = 2**22


def job_vertices(job: FaceJob) -> np.ndarray:
    """The job's vertices (k, 3), part units: its tree's outer loop, or all its pieces' and
    solids'."""
    if job.tree is not None:
        return job.plane.to_3d(np.asarray(job.tree.polygon.exterior.coords)[:-1])
    return np.vstack(job.pieces + job.solids)


def _largest(cands: list[tuple[int, np.ndarray]], n: int) -> list[tuple[int, np.ndarray]]:
    """The ``n`` pieces of ``cands`` (job index, loop (k, 3)) of largest area, largest first
    and in their order among equal areas, the areas by :func:`planner.polygon.newell_normal`:
    all areas at once in arrays first, and Newell's method (whose last bits may differ)
    only for the pieces within 1e-6 of the ``n``-th (the counter's candidate sets hold
    74,000 pieces, at 16 µs each)."""
    if len(cands) <= n:
        picked = list(range(len(cands)))
    else:
        flat, start, count = point_sets([np.asarray(p, dtype=np.float64) for _, p in cands])
        flat = flat - np.repeat(flat[start], count, axis=0)  # from each loop's first vertex
        nxt = np.arange(len(flat)) + 1
        nxt[start + count - 1] = start  # each loop's last vertex joins its first
        area = np.linalg.norm(np.add.reduceat(np.cross(flat, flat[nxt]), start, axis=0), axis=1)
        bar = np.partition(area, len(area) - n)[len(area) - n] * (1.0 - 1e-6)
        picked = [int(i) for i in np.flatnonzero(area >= bar)]
    exact = {i: float(np.linalg.norm(newell_normal(cands[i][1]))) for i in picked}
    return [cands[i] for i in sorted(picked, key=lambda i: -exact[i])[:n]]


def cull_hidden(jobs: list[FaceJob], target: Target, tol: float,
                prune_depth: int | None) -> tuple[list[FaceJob], int]:
    """Drop the faces hidden from the whole target behind a solid convex piece of material.

    If every point of a face lies in the umbra of a convex material polygon ``M`` (every
    sight line from it to every target point crosses ``M``, which is ``V(M, conv T)`` with
    ``M`` taken as a window), then any sight line blocked by the face is blocked by ``M``
    too, so the face adds nothing to the occluded region. Blockers are the largest convex
    pieces of the material (holes as kept after pruning) of the faces in front.
    Returns the kept jobs and the number dropped.
    """
    hull_t = np.vstack(target.pieces)
    frame = target.frame
    pts2d = frame.to_2d(hull_t)
    t_conv = frame.to_3d(pts2d[ConvexHull(pts2d).vertices])
    cands: list[tuple[int, np.ndarray]] = []
    for k, job in enumerate(jobs):
        if job.tree is not None:
            if len(job.tree.children) > MAX_BLOCKER_HOLES:
                continue  # its material is strips between holes, and splitting it costs most
            kept = job.tree.convex.kept_polygon(prune_depth)
            for h in job.tree.children:
                if not (prune_depth is not None and h.level > prune_depth):
                    kept = kept.difference(h.polygon)
            cands.extend((k, piece) for piece in split_material(job.plane, kept))
        else:
            cands.extend((k, piece) for piece in job.pieces)
    blockers = []
    for k, piece in _largest(cands, MAX_BLOCKERS):
        rows = viewing_halfspaces(piece, t_conv, tol=tol)
        if rows is not None:
            blockers.append((k, rows))
    if not blockers:
        return jobs, 0
    allv, starts, counts = point_sets([job_vertices(job) for job in jobs])
    hidden = np.zeros(len(jobs), dtype=bool)
    for kb, rows in blockers:
        # blocked (CULL_BLOCK): a whole face as target has blockers of thousands of rows
        cand = np.flatnonzero(~hidden)
        cand = cand[cand != kb]  # a blocker does not hide itself
        hidden[cand[sets_inside(allv, starts, counts, cand, rows, tol, CULL_BLOCK)]] = True
    keep = [job for job, h in zip(jobs, hidden) if not h]
    return keep, len(jobs) - len(keep)
