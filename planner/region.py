"""The viewing region of a target among polyhedral occluders.

``plan_visibility`` splits every occluding face in front of the target into convex pieces
and the target into convex pieces, computes the occluded region ``O(B_i, T_j)`` of each
pair as a convex polytope (``planner.convex``), unions them with manifold3d, and subtracts
the union from the workspace part in front of the target:

    viewing region = workspace ∩ front(T) − ∪_ij O(B_i, T_j)

which is exact (``docs/algorithm-notes.md``: a sight line is blocked by a face exactly when
it is blocked by one of the face's convex pieces; the target is seen whole exactly when
each of its convex pieces is).
"""

from __future__ import annotations

import time
from dataclasses import dataclass, field
from typing import Any, Callable, Iterable, Sequence

import manifold3d
import numpy as np
import shapely
import trimesh

from scipy.cluster.vq import kmeans2
from scipy.spatial import ConvexHull, QhullError

from planner import windows
from planner.convex import (
    box_halfspaces,
    hull_halfspaces,
    occluded_halfspaces,
    polytope_vertices,
    viewing_halfspaces,
)
from planner.errors import PlanError, WorkspaceError
from planner.part import Face, Part, face_convex_pieces
from planner.polygon import PlaneFrame, is_convex_2d, newell_normal, plane_frame
from planner.silhouette import applicable, face_classes, label_cells, silhouette_faces, split_cells
from planner.target import Target
from planner.trees import ConvexNode, LoopNode, face_loop_trees, plane_key, split_material, tree_face_ids

ProgressFn = Callable[[float, str], None]

#: relative size (× workspace diagonal) of the plane-side tolerance
PLANE_TOL = 1e-9
#: relative height (× workspace diagonal) above the target plane where occluders are clipped
CLIP_HEIGHT = 1e-7
#: relative thickness (× workspace diagonal) by which silhouette faces are grown (see
#: ``plan_visibility``)
SEAL = 1e-6
#: components with less volume than this fraction of the workspace are slivers
SLIVER_VOLUME = 1e-9
#: default limit on the number of convex occluded regions an exact plan may union; the
#: union's cost grows faster than linearly with it (about 3 s at 600 regions, 90 s at 6,400
#: on one core), so larger problems are refused with a clear error instead of running on
DEFAULT_MAX_REGIONS = 4000


@dataclass(frozen=True)
class Workspace:
    """An axis-aligned box of allowed viewpoints, part units: ``lo`` (3,) and ``hi`` (3,)."""

    lo: np.ndarray
    hi: np.ndarray

    def __post_init__(self) -> None:
        try:
            lo = np.asarray(self.lo, dtype=np.float64).reshape(3)
            hi = np.asarray(self.hi, dtype=np.float64).reshape(3)
        except (TypeError, ValueError) as exc:
            raise WorkspaceError(f"workspace corners must be 3 numbers each: {exc}") from exc
        if not (np.all(np.isfinite(lo)) and np.all(np.isfinite(hi))):
            raise WorkspaceError("workspace corners must be finite numbers")
        if not np.all(hi > lo):
            raise WorkspaceError(
                f"workspace max {hi.tolist()} must exceed min {lo.tolist()} on every axis"
            )
        object.__setattr__(self, "lo", lo)
        object.__setattr__(self, "hi", hi)

    @classmethod
    def around(cls, part: Part, factor: float = 3.0) -> "Workspace":
        """A cube centred on the part's bounding box, ``factor`` times its largest extent."""
        b = part.bounds
        centre = b.mean(axis=0)
        half = 0.5 * factor * float(np.ptp(b, axis=0).max())
        return cls(centre - half, centre + half)

    @property
    def diagonal(self) -> float:
        """Length of the box diagonal, part units."""
        return float(np.linalg.norm(self.hi - self.lo))

    @property
    def volume(self) -> float:
        """Box volume, cubic part units."""
        return float(np.prod(self.hi - self.lo))

    def to_dict(self) -> dict[str, list[float]]:
        """``{"min": [...], "max": [...]}``."""
        return {"min": self.lo.tolist(), "max": self.hi.tolist()}


@dataclass(frozen=True)
class Component:
    """A connected component of the viewing region: one window the target is seen through.

    ``mesh`` is watertight (part units), ``volume`` in cubic part units, ``centroid`` (3,).
    """

    index: int
    volume: float
    centroid: np.ndarray
    mesh: trimesh.Trimesh

    def to_dict(self) -> dict[str, Any]:
        """JSON-serialisable description."""
        return {
            "index": self.index,
            "volume": self.volume,
            "centroid": self.centroid.tolist(),
            "bounds": np.asarray(self.mesh.bounds).tolist(),
        }


@dataclass
class Plan:
    """The result of :func:`plan_visibility`.

    Attributes
    ----------
    visible_region, occluded_region : trimesh.Trimesh
        Watertight meshes in part coordinates (empty meshes when a region is empty).
        The occluded region is clipped to the workspace in front of the target.
    components : list of Component
        The viewing region's connected components, largest first.
    stats : dict
        Counts and timings (seconds) of the stages.
    warnings : list of str
        Notes on the input (e.g. a part that is not watertight).
    """

    part: Part
    target: Target
    workspace: Workspace
    occluders: list[Part]
    visible_region: trimesh.Trimesh
    occluded_region: trimesh.Trimesh
    components: list[Component]
    stats: dict[str, Any]
    warnings: list[str]
    regions: list[Node] = field(repr=False, default_factory=list)
    solids: list[trimesh.Trimesh] = field(repr=False, default_factory=list)
    front: np.ndarray = field(repr=False, default=None)  # type: ignore[assignment]
    tol: float = 0.0
    trees: list[dict[str, Any]] = field(repr=False, default_factory=list)
    prune_depth: int | None = None
    volume_given_up_bound: float = 0.0
    clip: float = 0.0
    _viewpoints: list[Any] | None = field(repr=False, default=None)

    @property
    def viewpoints(self) -> list[Any]:
        """The comfortable and critical viewpoints of every component, for the default camera
        (:func:`planner.viewpoints.plan_viewpoints` takes a camera, optical constraints and
        the roll about the optical axis). Computed on first use."""
        if self._viewpoints is None:
            from planner.viewpoints import plan_viewpoints  # it builds on this module

            self._viewpoints = plan_viewpoints(self)
        return self._viewpoints

    @property
    def visible_volume(self) -> float:
        """Volume of the viewing region, cubic part units."""
        return float(sum(c.volume for c in self.components))

    @property
    def occluded_volume(self) -> float:
        """Volume of the occluded region, cubic part units."""
        return float(self.occluded_region.volume) if len(self.occluded_region.faces) else 0.0

    def contains(self, points: np.ndarray) -> np.ndarray:
        """(n,) bool: which points (n, 3) lie in the viewing region.

        Evaluated on the exact description of the regions (the CSG of convex half-space
        sets, and a float64 winding number for solids removed whole), never by mesh ray
        tests, so points far from the boundary are always classified right. Within ``tol``
        (1e-9 × the workspace diagonal) of the boundary a point counts as outside: the
        answer errs on the conservative side.
        """
        p = np.asarray(points, dtype=np.float64).reshape(-1, 3)
        inside = (p @ self.front[:, :3].T - self.front[:, 3] <= -self.tol).all(axis=1)
        # occluders are clipped ``clip`` above the target plane, so a wall standing on the
        # target could be seen past from points lower than clip * (1 + D / W) (D: distance
        # to the target, W: its narrowest piece's width); those count as not visible
        height = p @ self.target.normal - self.target.offset
        dist = np.linalg.norm(p - self.target.centroid, axis=1) + self.target.size
        inside &= height > 2.0 * self.clip * (1.0 + dist / _min_width(self.target))
        idx = np.flatnonzero(inside)
        if len(idx) == 0:
            return inside
        q = p[idx]
        live = np.ones(len(q), dtype=bool)
        convex = [r for r in self.regions if r.op == "convex"]
        if convex:
            live &= ~_any_convex(convex, q, self.tol)
        for r in self.regions:
            if r.op != "convex" and live.any():
                sub = np.flatnonzero(live)
                live[sub[r.holds(q[sub], self.tol, True)]] = False
        for solid in self.solids:
            if live.any():
                sub = np.flatnonzero(live)
                live[sub[winding_number(solid, q[sub]) > 0.5]] = False
        inside[idx] = live
        return inside

    def summary(self) -> dict[str, Any]:
        """A JSON-serialisable summary: part, target, workspace, regions, stats, warnings."""
        return {
            "part": {
                "name": self.part.name,
                "sha256": self.part.sha256,
                "units": self.part.units,
                "triangles": int(len(self.part.mesh.faces)),
                "faces": len(self.part.faces),
                "watertight": self.part.watertight,
            },
            "target": self.target.to_dict(),
            "workspace": self.workspace.to_dict(),
            "regions": {
                "visible": {
                    "volume": self.visible_volume,
                    "watertight": bool(self.visible_region.is_watertight) if len(self.visible_region.faces) else True,
                    "components": [c.to_dict() for c in self.components],
                },
                "occluded": {"volume": self.occluded_volume},
            },
            "stats": self.stats,
            "warnings": list(self.warnings),
            "prune_depth": self.prune_depth,
            "volume_given_up_bound": self.volume_given_up_bound,
            "decomposition": {"method": self.stats.get("decomposition"), "trees": self.trees},
        }


@dataclass
class Node:
    """A region as a small CSG expression over convex half-space sets.

    ``op`` is ``"convex"`` (``rows`` (q, 4), ``verts`` (k, 3) its polytope's vertices),
    ``"union"`` or ``"inter"`` (intersection) of ``parts``, or ``"diff"``: ``parts[0]`` minus
    the union of ``parts[1:]``.
    ``lo``, ``hi`` (3,) bound the region.
    """

    op: str
    rows: np.ndarray | None = None
    verts: np.ndarray | None = None
    parts: list["Node"] = field(default_factory=list)
    lo: np.ndarray = field(default=None)  # type: ignore[assignment]
    hi: np.ndarray = field(default=None)  # type: ignore[assignment]

    def count(self) -> int:
        """Number of convex leaves."""
        return 1 if self.op == "convex" else sum(p.count() for p in self.parts)

    def manifold(self) -> manifold3d.Manifold:
        """The region as a manifold3d solid."""
        if self.op == "convex":
            return _manifold_hull(self.verts)
        if self.op == "union":
            return _union([p.manifold() for p in self.parts])
        if self.op == "inter":
            return manifold3d.Manifold.batch_boolean([p.manifold() for p in self.parts],
                                                     manifold3d.OpType.Intersect)
        rest = self.parts[1:]
        if len(rest) > 2 * UNION_GROUP:
            return self.parts[0].manifold() - _union_local(rest, 0.5 * (self.lo + self.hi))
        return self.parts[0].manifold() - _union([p.manifold() for p in rest])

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
    parts = list(nodes)
    if not parts or any(n is None for n in parts):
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


@dataclass
class _Ctx:
    """What every region of one plan shares: the target, the clipping box, tolerances."""

    target: Target
    front: np.ndarray
    tol: float
    clip: float
    prune_depth: int | None
    #: vertices (k, 3) of the workspace in front of the target (None when it is empty)
    front_vertices: np.ndarray | None = None
    #: half-spaces (q, 4) of the sight hull: the convex hull of the target and the workspace
    #: in front of it, which holds every sight line
    sight: np.ndarray | None = None

    @classmethod
    def of(cls, target: Target, front: np.ndarray, tol: float, clip: float,
           prune_depth: int | None) -> "_Ctx":
        """The context of one plan; ``front`` (q, 4) the workspace's half-spaces."""
        fv = polytope_vertices(front, tol)
        sight = None if fv is None else hull_halfspaces(np.vstack([fv, *target.pieces]))
        return cls(target=target, front=front, tol=tol, clip=clip, prune_depth=prune_depth,
                   front_vertices=fv, sight=sight)

    def outside_sight(self, points: np.ndarray) -> bool:
        """True when the points (n, 3) lie beyond one plane of the sight hull: nothing
        among them can block a sight line."""
        if self.sight is None:
            return False
        d = points @ self.sight[:, :3].T - self.sight[:, 3]
        return bool((d > self.tol).all(axis=0).any())

    def occluded(self, poly3d: np.ndarray, piece: np.ndarray) -> Node | None:
        if self.outside_sight(poly3d):
            return None
        rows = occluded_halfspaces(poly3d, piece, self.target.normal, tol=self.tol, clip=self.clip)
        return convex_node(rows, self.front, self.tol, self._hint(poly3d, piece))

    def slab(self, poly3d: np.ndarray, grow: float) -> Node | None:
        """The convex polygon grown by ``grow`` in every direction (its Minkowski sum with a
        cube of half-side ``grow``), clipped to the workspace in front of the target."""
        corners = np.array([[i, j, k] for i in (-1, 1) for j in (-1, 1) for k in (-1, 1)], dtype=np.float64)
        rows = hull_halfspaces((poly3d[:, None, :] + grow * corners[None, :, :]).reshape(-1, 3))
        return None if rows is None else convex_node(rows, self.front, self.tol, poly3d.mean(axis=0))

    def viewing(self, poly3d: np.ndarray, piece: np.ndarray) -> Node | None:
        rows = viewing_halfspaces(poly3d, piece, tol=self.tol)
        return convex_node(rows, self.front, self.tol, self._hint(poly3d, piece))

    def _hint(self, poly3d: np.ndarray, piece: np.ndarray) -> np.ndarray:
        # points c + s d beyond the polygon's centre c, away from the target's, lie inside
        # both O and V (for small s > 0); take the middle of the stretch of that ray that
        # lies inside the workspace box, or just beyond c when the ray misses the box
        c = poly3d.mean(axis=0)
        d = c - piece.mean(axis=0)
        d = d / max(float(np.linalg.norm(d)), 1e-300)
        lo, hi = -self.front[3:6, 3], self.front[0:3, 3]
        with np.errstate(divide="ignore", invalid="ignore"):
            t1, t2 = (lo - c) / d, (hi - c) / d
        s0 = np.nanmax(np.minimum(t1, t2))
        s1 = np.nanmin(np.maximum(t1, t2))
        s0 = max(s0, 0.0)
        if np.isfinite(s0) and np.isfinite(s1) and s1 > s0:
            return c + d * min(s0 + 1e4 * self.tol, 0.5 * (s0 + s1))
        return c + d * 1e4 * self.tol


def _material_region(ctx: _Ctx, frame: PlaneFrame, loop: LoopNode, piece: np.ndarray) -> Node | None:
    """O(material loop) = O(convex split of its kept polygon) − ∪ V(kept hole loops)."""
    kept = loop.convex.kept_polygon(ctx.prune_depth)
    mat = union_node(ctx.occluded(p, piece) for p in split_material(frame, kept))
    holes = [
        _hole_region(ctx, frame, h, piece)
        for h in loop.children
        if not (ctx.prune_depth is not None and h.level > ctx.prune_depth)
    ]
    return diff_node(mat, holes)


def _hole_region(ctx: _Ctx, frame: PlaneFrame, hole: LoopNode, piece: np.ndarray) -> Node | None:
    """V(hole loop) = V(hull) − ∪ O(gulfs, which are material) − ∪ O(island loops)."""
    view = ctx.viewing(frame.to_3d(hole.convex.hull), piece)
    if view is None:
        return None
    blockers: list[Node | None] = []
    for g in hole.convex.children:  # gulfs of a hole: material, never pruned
        blockers.extend(ctx.occluded(p, piece) for p in split_material(frame, g.kept_polygon(ctx.prune_depth)))
    blockers.extend(_material_region(ctx, frame, isl, piece) for isl in hole.children)
    return diff_node(view, blockers)


@dataclass
class _FaceJob:
    """One occluding face (or a nest of coplanar faces) and how to evaluate it."""

    face_ids: list[int]
    frame: PlaneFrame | None = None
    tree: LoopNode | None = None  # the loop tree, for faces wholly in front of the target
    pieces: list[np.ndarray] = field(default_factory=list)  # else: convex pieces
    grow: float = 0.0  # > 0: the slab that much around each piece counts as occluded too
    owner: int = 0  # index of the part it belongs to: 0 the part, 1... the extra occluders


def select_faces(part: Part, target: Target, tol: float, clip: float,
                 silhouette: bool = True) -> dict[str, list[Face]]:
    """The candidate sets of faces of ``part`` that can block the target.

    Only faces reaching more than ``clip`` in front of the target plane can block. For an
    open mesh every such face is kept (``{"all": ...}``). For a closed solid a blocked sight
    line both enters and leaves the solid, so either the faces whose outward normal points
    toward some target point (``"front-facing"``) suffice, or those pointing away from some
    target point (``"back-facing"``, exact once the solid itself is also removed from the
    viewing region); with ``silhouette`` also the far smaller set of
    ``planner.silhouette.silhouette_faces`` (``"silhouette"``: exact once the solid is
    removed and every component the faces leave open is labelled by an exact test). The
    caller picks the cheapest.
    """
    v = np.asarray(part.mesh.vertices)
    f = np.asarray(part.mesh.faces)
    heights = v @ target.normal - target.offset
    tv = np.vstack(target.pieces)
    front, back, every = [], [], []
    for face in part.faces:
        if heights[f[face.triangles]].max() <= clip:
            continue
        every.append(face)
        s = (tv - face.centroid) @ face.normal
        if s.max() > tol:
            front.append(face)
        if s.min() < -tol:
            back.append(face)
    if not part.watertight:
        return {"all": every}
    options = {"front-facing": front, "back-facing": back}
    if silhouette and applicable(part):
        options["silhouette"] = silhouette_faces(part, tv, target.normal, target.offset, tol, clip)
    return options


_RULE_RANK = {"all": 0, "front-facing": 0, "back-facing": 1, "silhouette": 2}


def _jobs_cost(jobs: list["_FaceJob"], prune_depth: int | None) -> int:
    """Rough number of convex regions the jobs will need."""
    cost = 0
    for job in jobs:
        if job.tree is None:
            cost += len(job.pieces) * (2 if job.grow > 0 else 1)
        else:
            c = job.tree.count()
            cost += c["convex_nodes"] if prune_depth is None else 1
    return cost


def _convex_simple(face: Face) -> bool:
    """A face without holes whose outline is convex: its tree is a single node, so it is
    one convex piece and needs no tree."""
    if len(face.loops) != 1:
        return False
    frame = plane_frame(face.normal, face.centroid)
    return is_convex_2d(frame.to_2d(face.loops[0]))


def face_jobs(part: Part, faces: list[Face], target: Target, clip: float,
              decomposition: str = "trees") -> list[_FaceJob]:
    """Group the selected faces into evaluation jobs: with ``decomposition="trees"`` a loop
    tree for faces wholly in front of the target (coplanar faces nested in one another's
    holes share one tree); convex pieces from the triangles for the rest (faces that reach
    the target plane or whose loops pinch), and for every face with ``"pieces"``."""
    v = np.asarray(part.mesh.vertices)
    f = np.asarray(part.mesh.faces)
    heights = v @ target.normal - target.offset
    treeable = []
    jobs: list[_FaceJob] = []
    # planes holding a face with holes: a convex face there may be an island in a hole
    holed = {plane_key(part, fc) for fc in faces if len(fc.loops) > 1}
    for face in faces:
        simple = len(face.triangles) > 1 and _convex_simple(face)
        if (decomposition == "trees" and len(face.triangles) > 1 and heights[f[face.triangles]].min() > clip
                and (not simple or plane_key(part, face) in holed)):
            treeable.append(face)
        else:
            # a convex face without holes is its own one piece
            pieces = [face.loops[0]] if simple else face_convex_pieces(part, face)
            jobs.append(_FaceJob(face_ids=[face.id], pieces=pieces))
    trees, rejected = face_loop_trees(part, treeable)
    for face in rejected:
        jobs.append(_FaceJob(face_ids=[face.id], pieces=face_convex_pieces(part, face)))
    for frame, top in trees:
        jobs.append(_FaceJob(face_ids=tree_face_ids(top), frame=frame, tree=top))
    return jobs


#: how many of the largest solid convex material pieces are tried as blockers
MAX_BLOCKERS = 24
#: faces with more holes than this offer no blockers (their convex pieces are narrow)
MAX_BLOCKER_HOLES = 8


def _job_vertices(job: _FaceJob) -> np.ndarray:
    if job.tree is not None:
        return job.frame.to_3d(np.asarray(job.tree.polygon.exterior.coords)[:-1])
    return np.vstack(job.pieces)


def cull_hidden(jobs: list[_FaceJob], target: Target, tol: float,
                prune_depth: int | None) -> tuple[list[_FaceJob], int]:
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
    cands: list[tuple[float, int, np.ndarray]] = []
    for k, job in enumerate(jobs):
        if job.tree is not None:
            if len(job.tree.children) > MAX_BLOCKER_HOLES:
                continue  # its material is strips between holes, and splitting it costs most
            kept = job.tree.convex.kept_polygon(prune_depth)
            for h in job.tree.children:
                if not (prune_depth is not None and h.level > prune_depth):
                    kept = kept.difference(h.polygon)
            for piece in split_material(job.frame, kept):
                cands.append((float(np.linalg.norm(newell_normal(piece))), k, piece))
        else:
            for piece in job.pieces:
                cands.append((float(np.linalg.norm(newell_normal(piece))), k, piece))
    cands.sort(key=lambda c: -c[0])
    blockers = []
    for _, k, piece in cands[:MAX_BLOCKERS]:
        rows = viewing_halfspaces(piece, t_conv, tol=tol)
        if rows is not None:
            blockers.append((k, rows))
    if not blockers:
        return jobs, 0
    verts = [_job_vertices(job) for job in jobs]
    starts = np.cumsum([0] + [len(v) for v in verts[:-1]])
    allv = np.vstack(verts)
    hidden = np.zeros(len(jobs), dtype=bool)
    for kb, rows in blockers:
        inside = ((allv @ rows[:, :3].T - rows[:, 3]) <= tol).all(axis=1)
        whole = np.logical_and.reduceat(inside, starts)
        whole[kb] = False  # a blocker does not hide itself
        hidden |= whole
    keep = [job for job, h in zip(jobs, hidden) if not h]
    return keep, len(jobs) - len(keep)


def _job_regions(ctx: _Ctx, job: _FaceJob, piece: np.ndarray) -> Node | None:
    """The occluded region of one job for one convex target piece."""
    if job.tree is not None:
        return _material_region(ctx, job.frame, job.tree, piece)
    return union_node(ctx.occluded(b, piece) for b in job.pieces)


@dataclass
class _WindowPlan:
    """The viewing region as the disjoint union of window regions (``planner.windows``):
    their CSG nodes and the union of their solids (before any solid is removed)."""

    regions: list[Node]
    seen: manifold3d.Manifold
    separator_face: int
    chimneys: int
    reached: int
    bound: float


def _flat_material(job: _FaceJob, sep: windows.Separator, tol: float) -> Any:
    """The job's material as a shapely polygon in the separator's plane coordinates when the
    job lies in a plane parallel to it (else None): its loop tree's material loops less
    their holes, or the union of its convex pieces."""
    v = _job_vertices(job)
    h = sep.heights(v)
    if h.max() - h.min() > tol:
        return None
    to2d = sep.frame.to_2d
    if job.tree is None:
        return shapely.union_all([shapely.Polygon(to2d(p)) for p in job.pieces])

    def ring(loop: LoopNode) -> np.ndarray:
        return to2d(job.frame.to_3d(np.asarray(loop.polygon.exterior.coords)))

    def material(loop: LoopNode) -> Any:
        # the loop less its holes; what stands on islands inside a hole is added back
        poly = shapely.Polygon(ring(loop), [ring(h) for h in loop.children])
        islands = [material(i) for h in loop.children for i in h.children]
        return shapely.union_all([poly, *islands]) if islands else poly

    return material(job.tree)


def _find_separator(ctx: _Ctx, parts: list[Part]) -> tuple[int, Face, windows.Separator] | None:
    """The face with holes whose plane separates the target from the workspace, the one
    nearest the target (the first plate a sight line crosses): its part's index, the face
    and the separator; None when no face does."""
    tv = np.vstack(ctx.target.pieces)
    fv = ctx.front_vertices
    if fv is None:
        return None
    best = None
    for owner, p in enumerate(parts):
        for f in p.faces:
            if len(f.loops) < 2:
                continue
            sep = windows.separator(plane_frame(f.normal, f.centroid), tv, fv, ctx.tol)
            if sep is not None:
                key = (float(sep.heights(tv).max()), f.area)
                if best is None or key > best[0]:
                    best = (key, owner, f, sep)
    return None if best is None else best[1:]


def _window_plan(ctx: _Ctx, parts: list[Part], jobs: list[_FaceJob],
                 found: tuple[int, Face, windows.Separator], check: Callable[[int], None],
                 report: ProgressFn) -> _WindowPlan | None:
    """The window regions of the separating face ``found`` (:func:`_find_separator`); None
    when its loops make no tree. The face need not be among the jobs: any face blocks.
    ``check(n)`` is called with the running count of convex regions before each window's
    booleans (it raises when there are too many); ``report`` gets the progress."""
    tv = np.vstack(ctx.target.pieces)
    owner, face, sep = found
    part = parts[owner]
    k = next((i for i, j in enumerate(jobs)
              if j.tree is not None and j.owner == owner and face.id in j.face_ids), None)
    if k is not None:  # its loop tree, with any coplanar islands, is a job already
        job = jobs[k]
        frame, root = job.frame, job.tree
        others = [j for i, j in enumerate(jobs) if i != k]
    else:
        trees, rejected = face_loop_trees(part, [face])
        if rejected or len(trees) != 1:
            return None
        frame, root = trees[0]
        others = list(jobs)
    if root.face_id is None:
        return None
    face = part.faces[root.face_id]
    occluders = windows.Occluders.of(sep, [_job_vertices(j) for j in others],
                                     [_flat_material(j, sep, ctx.tol) for j in others])
    max_height = float(sep.heights(ctx.front_vertices).min())
    index = None
    pieces = ctx.target.pieces
    out: list[Node] = []
    solids: list[manifold3d.Manifold] = []
    chimneys = reached = count = 0
    used: set[int] = set()  # indices into others of the occluders some window keeps

    def window(view: Node | None, polygon: Any, stages: list[windows.Stage], exterior: bool) -> None:
        nonlocal reached, count
        if view is None:
            return
        check(count + view.count())
        seen = view.manifold()
        if seen.is_empty():
            return
        # (the walls on a cavity's boundary drop out there; those of a non-convex hole that
        # stand inside its hull stay)
        hit = windows.reaches(sep, tv, occluders, polygon, stages, ctx.tol, exterior=exterior)
        if hit.any():
            # and only what lies in the hull of the target and the window's viewpoints
            rows = hull_halfspaces(np.vstack([tv, _to_trimesh(seen).vertices]))
            if rows is not None:
                hit &= ~occluders.outside(rows, ctx.tol)
        occ = [_job_regions(ctx, j, piece) for j, h in zip(others, hit) if h for piece in pieces]
        occ = [o for o in occ if o is not None]
        reached += int(hit.sum())
        used.update(np.flatnonzero(hit).tolist())
        node = diff_node(view, occ)
        if node is not None:
            count += node.count()
            check(count)
            out.append(node)
            solids.append(seen - _union_local(occ, ctx.target.centroid) if occ else seen)

    prune = ctx.prune_depth
    for i, hole in enumerate(root.children):
        if i % 20 == 0:
            report(0.05 + 0.6 * i / (len(root.children) + 1), "windows")
        if prune is not None and hole.level > prune:
            continue
        stages: list[windows.Stage] = []
        if not hole.children and hole.face_id == root.face_id:
            index = index or windows.MeshIndex.of(part)
            stages = windows.chimney(part, sep, face.loops[1 + i], {face.id}, max_height, ctx.tol, index).stages
        chimneys += bool(stages)
        views = [_hole_region(ctx, frame, hole, piece) for piece in pieces]
        # the stages' V(h_i): half-spaces, merged into the hole's own when that is convex
        rows = [r for s in stages for piece in pieces
                if (r := viewing_halfspaces(s.loop, piece, tol=ctx.tol)) is not None]
        hint = ctx._hint(stages[-1].loop, pieces[0]) if stages else None
        if rows and all(n is not None and n.op == "convex" for n in views):
            view = convex_node(np.vstack([n.rows for n in views] + rows), ctx.front, ctx.tol, hint)
        else:
            view = inter_node(views + ([convex_node(np.vstack(rows), ctx.front, ctx.tol, hint)] if rows else []))
        window(view, hole.polygon, stages, False)
    kept = root.convex.kept_polygon(prune)
    front_node = convex_node(np.zeros((0, 4)), ctx.front, ctx.tol)
    outer = [union_node(ctx.occluded(p, piece) for p in split_material(frame, kept)) for piece in pieces]
    window(diff_node(front_node, outer), kept, [], True)
    # volume given up by pruning: the separator's filled holes, and the filled holes of the
    # trees some window keeps (the others change nothing)
    trees = [(frame, root)] + [(others[i].frame, others[i].tree) for i in sorted(used) if others[i].tree is not None]
    bound = sum(_pruned_bound(ctx, fr, t, p) for fr, t in trees for p in pieces)
    return _WindowPlan(regions=out, seen=_union(solids), separator_face=face.id, chimneys=chimneys,
                       reached=reached, bound=bound)


def winding_number(mesh: trimesh.Trimesh, points: np.ndarray) -> np.ndarray:
    """Generalised winding number (n,) of a closed mesh at points (n, 3), float64
    (van Oosterom–Strackee solid angles / 4π): about 1 inside, 0 outside (exactly 0 outside
    the mesh's bounding box). Points go in chunks of about 2^20 / triangles, which bounds
    the temporary arrays."""
    tri = np.asarray(mesh.triangles, dtype=np.float64)
    pts = np.asarray(points, dtype=np.float64)
    out = np.zeros(len(pts))
    if len(tri) == 0:
        return out
    lo, hi = tri.reshape(-1, 3).min(axis=0), tri.reshape(-1, 3).max(axis=0)
    idx = np.flatnonzero(((pts >= lo) & (pts <= hi)).all(axis=1))
    chunk = max(1, (1 << 20) // len(tri))
    for s in range(0, len(idx), chunk):
        q = pts[idx[s : s + chunk]]
        a = tri[None, :, 0, :] - q[:, None, :]
        b = tri[None, :, 1, :] - q[:, None, :]
        c = tri[None, :, 2, :] - q[:, None, :]
        la, lb, lc = (np.linalg.norm(x, axis=2) for x in (a, b, c))
        det = np.einsum("ijk,ijk->ij", a, np.cross(b, c))
        den = (la * lb * lc + np.einsum("ijk,ijk->ij", a, b) * lc
               + np.einsum("ijk,ijk->ij", b, c) * la + np.einsum("ijk,ijk->ij", c, a) * lb)
        out[idx[s : s + chunk]] = (2.0 * np.arctan2(det, den)).sum(axis=1) / (4.0 * np.pi)
    return out


def _manifold_hull(vertices: np.ndarray) -> manifold3d.Manifold:
    return manifold3d.Manifold.hull_points(np.ascontiguousarray(vertices, dtype=np.float64))


def _to_trimesh(m: manifold3d.Manifold) -> trimesh.Trimesh:
    mesh = m.to_mesh64()
    v = np.asarray(mesh.vert_properties, dtype=np.float64)[:, :3]
    f = np.asarray(mesh.tri_verts, dtype=np.int64)
    if len(f) == 0:
        return trimesh.Trimesh(np.zeros((0, 3)), np.zeros((0, 3), dtype=np.int64), process=False)
    return trimesh.Trimesh(v, f, process=False)


#: average number of regions per group in :func:`_union_local`
UNION_GROUP = 7


def _union_local(nodes: list[Node], centre: np.ndarray) -> manifold3d.Manifold:
    """The union of the nodes' solids, neighbours first: regions are clustered (k-means, a
    fixed seed) by their point nearest ``centre`` (3,), where they leave their occluder, in
    groups of about :data:`UNION_GROUP`; each group is unioned, then groups of groups, then
    all. On the counter this takes 9-11 s against 23 s for one flat union, which pairs
    far-apart regions whose union is needlessly complex."""
    if len(nodes) <= 2 * UNION_GROUP:
        return _union([n.manifold() for n in nodes])
    anchor = np.array([_anchor(n, centre) for n in nodes])
    groups, centres = _clustered([n.manifold() for n in nodes], anchor, len(nodes) // UNION_GROUP)
    if len(groups) > 4 * UNION_GROUP:
        groups, _ = _clustered(groups, centres, len(groups) // (2 * UNION_GROUP))
    return _union(groups)


def _clustered(solids: list[manifold3d.Manifold], points: np.ndarray,
               k: int) -> tuple[list[manifold3d.Manifold], np.ndarray]:
    """Union the solids in ``k`` k-means clusters of their points (n, 3); returns the unions
    and the cluster centres."""
    centres, label = kmeans2(points, k, seed=1, minit="++")
    out, kept = [], []
    for j in range(k):
        members = np.flatnonzero(label == j)
        if len(members):
            out.append(_union([solids[i] for i in members]))
            kept.append(j)
    return out, centres[kept]


def _anchor(node: Node, centre: np.ndarray) -> np.ndarray:
    while node.op != "convex":
        node = node.parts[0]
    return node.verts[np.argmin(np.linalg.norm(node.verts - centre, axis=1))]


def _concatenate(meshes: list[trimesh.Trimesh]) -> trimesh.Trimesh:
    meshes = [m for m in meshes if len(m.faces)]
    if len(meshes) == 1:
        return meshes[0]
    if not meshes:
        return trimesh.Trimesh(np.zeros((0, 3)), np.zeros((0, 3), dtype=np.int64), process=False)
    return trimesh.util.concatenate(meshes)


def _union(parts: list[manifold3d.Manifold]) -> manifold3d.Manifold:
    if not parts:
        return manifold3d.Manifold()
    return manifold3d.Manifold.batch_boolean(parts, manifold3d.OpType.Add)


def _box_manifold(rows: np.ndarray, tol: float) -> manifold3d.Manifold:
    verts = polytope_vertices(rows, tol)
    if verts is None:
        return manifold3d.Manifold()
    return _manifold_hull(verts)


def _low_layer(target: Target, front: np.ndarray, tol: float, clip: float,
               directions: int = 8) -> list[manifold3d.Manifold]:
    """Convex solids whose union lies in the layer above the target plane that
    :meth:`Plan.contains` counts as not visible (height below ``2 clip (1 + D / W)``).

    The occluded regions of faces that cross the clip plane can leave the viewing region
    only a paper-thin floor (within a few ``tol`` of the clip height) between an occluded
    component and the visible ones; filling the layer keeps such components apart when the
    components are labelled. Each solid is ``height <= 2 clip (1 + u·(p − c) / W)`` for a unit
    direction ``u`` in the target plane (``c``: the target's centroid), which stays below
    the layer's top since ``u·(p − c) <= D``.
    """
    c = target.centroid
    w = _min_width(target)
    out = []
    for k in range(directions):
        a = 2.0 * np.pi * k / directions
        u = np.cos(a) * target.frame.u + np.sin(a) * target.frame.v
        # height = n·p − offset <= 2 clip + (2 clip / W) u·(p − c)
        row_n = target.normal - (2.0 * clip / w) * u
        row_d = target.offset + 2.0 * clip - (2.0 * clip / w) * (u @ c)
        rows = np.vstack([front, np.concatenate([row_n, [row_d]])])
        m = _box_manifold(rows, tol)
        if not m.is_empty():
            out.append(m)
    return out


def _min_width(target: Target) -> float:
    """Width (part units) of the target's narrowest convex piece: over its edges, the
    smallest of the largest distances of its vertices from the edge's line."""
    best = np.inf
    for piece in target.pieces:
        q = target.frame.to_2d(piece)
        e = np.roll(q, -1, axis=0) - q
        n = np.column_stack([-e[:, 1], e[:, 0]]) / np.maximum(np.linalg.norm(e, axis=1), 1e-300)[:, None]
        widths = np.abs(((q[None, :, :] - q[:, None, :]) * n[:, None, :]).sum(axis=2)).max(axis=1)
        best = min(best, float(widths.min()))
    return max(best, 1e-300)


def _any_convex(nodes: list[Node], q: np.ndarray, tol: float) -> np.ndarray:
    """(n,) bool: points (n, 3) inside (within ``tol``) any of the convex ``nodes``."""
    lo = np.array([n.lo for n in nodes])
    hi = np.array([n.hi for n in nodes])
    out = np.zeros(len(q), dtype=bool)
    for chunk in np.array_split(np.arange(len(q)), max(1, len(q) // 256)):
        if len(chunk) == 0:
            continue
        pts = q[chunk]
        near = ((pts[:, None, :] >= lo[None] - tol) & (pts[:, None, :] <= hi[None] + tol)).all(axis=2)
        cand = np.flatnonzero(near.any(axis=0))
        if len(cand) == 0:
            continue
        sub = [nodes[c].rows for c in cand]
        r = np.vstack(sub)
        s = np.cumsum([0] + [len(x) for x in sub[:-1]])
        worst = np.maximum.reduceat(pts @ r[:, :3].T - r[:, 3], s, axis=1)
        out[chunk] = ((worst <= tol) & near[:, cand]).any(axis=1)
    return out


def _solid_manifold(mesh: trimesh.Trimesh) -> manifold3d.Manifold | None:
    """The closed mesh as a manifold3d solid, or None when manifold3d refuses it."""
    try:
        m = manifold3d.Manifold(manifold3d.Mesh64(
            vert_properties=np.ascontiguousarray(mesh.vertices, dtype=np.float64),
            tri_verts=np.ascontiguousarray(mesh.faces, dtype=np.uint64)))
    except Exception:  # noqa: BLE001 - manifold3d raises plain RuntimeError variants
        return None
    if m.status() != manifold3d.Error.NoError or m.is_empty():
        return None
    return m


def _convex_volume(node: Node | None) -> float:
    if node is None:
        return 0.0
    try:
        return float(ConvexHull(node.verts).volume)
    except QhullError:
        return 0.0


def _pruned_bound(ctx: _Ctx, frame: PlaneFrame, loop: LoopNode, piece: np.ndarray) -> float:
    """An upper bound on the viewing-region volume that pruning gives up in this loop tree:
    a filled hole loses at most V(hull of the hole), a filled gulf of a material polygon at
    most O(hull of the gulf) (each clipped to the workspace in front of the target)."""
    k = ctx.prune_depth
    if k is None:
        return 0.0
    total = 0.0

    def gulfs(node: ConvexNode) -> None:
        nonlocal total
        for ch in node.children:
            if not ch.material and ch.depth > k:
                total += _convex_volume(ctx.occluded(frame.to_3d(ch.hull), piece))
            else:
                gulfs(ch)

    def walk(lp: LoopNode) -> None:
        nonlocal total
        gulfs(lp.convex)
        for ch in lp.children:
            if not ch.material and ch.level > k:
                total += _convex_volume(ctx.viewing(frame.to_3d(ch.convex.hull), piece))
            else:
                walk(ch)

    walk(loop)
    return total


def plan_visibility(
    part: Part,
    target: Target,
    workspace: Workspace | None = None,
    occluders: Sequence[Part] | Iterable[Part] = (),
    prune_depth: int | None = None,
    progress: ProgressFn | None = None,
    max_regions: int = DEFAULT_MAX_REGIONS,
    decomposition: str = "trees",
) -> Plan:
    """Compute the viewing region of ``target`` among the faces of ``part`` and of any extra
    ``occluders`` (fixtures), within ``workspace`` (default: :meth:`Workspace.around`).

    Exact when ``prune_depth`` is None. With ``prune_depth=K`` the decomposition trees lose
    their hole-type nodes deeper than ``K`` (holes filled, gulfs of material filled by the
    hull): the region is then conservative (every point in it sees the whole target) and
    ``plan.volume_given_up_bound`` bounds the volume given up.
    ``progress(fraction, stage)`` is called as the stages advance.
    ``decomposition`` is ``"trees"`` (the seed's loop and convex trees, one convex region
    per hole; and when a face with holes separates the target from the workspace, its
    windows, ``planner.windows``) or ``"pieces"`` (every occluding face split into convex
    pieces: the plain union; pruning needs the trees).

    For a closed solid the silhouette face set (``planner.silhouette``) leaves cells to be
    labelled; when a cell cannot be labelled with certainty the plan is made again with the
    face sets turned toward and away from the target (exact without labelling), unless that
    needs more than ``max_regions`` regions: then the cell counts as occluded and
    ``plan.warnings`` says so.

    Raises :class:`PlanError`: kind ``too_complex`` when more than ``max_regions`` convex
    regions would have to be combined, ``bad_prune_depth`` for a depth below 1.
    """
    args = (part, target, workspace, list(occluders), prune_depth, progress, max_regions, decomposition)
    plan = _plan(*args, silhouette=True)
    if plan.stats["cells_uncertain"] == 0:
        return plan
    try:
        again = _plan(*args, silhouette=False)
    except PlanError as exc:
        if exc.kind != "too_complex":
            raise
        return plan
    again.warnings.append(
        f"{plan.stats['cells_uncertain']} cell(s) left by the silhouette faces could not be labelled "
        "with certainty; the plan was made again with the front- and back-facing face sets")
    again.stats["silhouette_fallback"] = plan.stats["cells_uncertain"]
    return again


def _plan(
    part: Part,
    target: Target,
    workspace: Workspace | None,
    occluders: list[Part],
    prune_depth: int | None,
    progress: ProgressFn | None,
    max_regions: int,
    decomposition: str,
    silhouette: bool,
) -> Plan:
    """:func:`plan_visibility`, offering the silhouette face set only with ``silhouette``."""
    t_start = time.perf_counter()
    report = progress or (lambda frac, stage: None)
    ws = workspace if workspace is not None else Workspace.around(part)
    if prune_depth is not None and (not isinstance(prune_depth, (int, np.integer)) or prune_depth < 1):
        raise PlanError(f"prune_depth must be an integer >= 1 or None, got {prune_depth!r}",
                        kind="bad_prune_depth")
    if decomposition not in ("trees", "pieces"):
        raise PlanError(f"decomposition must be 'trees' or 'pieces', got {decomposition!r}",
                        kind="bad_decomposition")
    occluders = list(occluders)
    diag = ws.diagonal
    tol = PLANE_TOL * diag
    clip = CLIP_HEIGHT * diag
    warnings: list[str] = []
    front = np.vstack([box_halfspaces(ws.lo, ws.hi), np.concatenate([-target.normal, [-target.offset]])])
    ctx = _Ctx.of(target, front, tol, clip, prune_depth)

    report(0.0, "faces")
    t0 = time.perf_counter()
    jobs: list[_FaceJob] = []
    solids: list[tuple[Part, manifold3d.Manifold]] = []
    selection: dict[str, str] = {}
    labelled = False  # some part is represented by its silhouette faces only
    faces_kept = 0
    culled = 0
    all_parts = [part, *occluders]
    # with a separating face the windows do what the silhouette faces would (cut the faces
    # that matter), and they need every occluded region the silhouette plans leave to cell
    # labelling; "pieces" stays the plain union
    found = _find_separator(ctx, all_parts) if decomposition == "trees" else None
    for owner, p in enumerate(all_parts):
        if not p.watertight:
            warnings.append(
                f"{p.name}: the mesh is not watertight; its faces are used as open occluding "
                "polygons (no back-face culling)"
            )
        options = select_faces(p, target, tol, clip,
                               silhouette=silhouette and prune_depth is None and found is None)
        needs_solid = [r for r in ("back-facing", "silhouette") if r in options]
        solid = _solid_manifold(p.mesh) if needs_solid else None
        if solid is None:
            for r in needs_solid:
                del options[r]  # cannot remove the solid itself: front-facing only
        best = None
        # cheapest first; a set with several times more faces than the best cost so far is
        # not worth decomposing (hiding rarely removes more than a few of them)
        for rule, faces in sorted(options.items(), key=lambda kv: len(kv[1])):
            if best is not None and len(faces) > 3 * best[0][0]:
                continue
            if rule == "silhouette":
                # a thin slab around each face counts as occluded: the occluded and visible
                # cells that the face's region separates can meet along its edges, where the
                # region tapers to nothing, and rounding would join them there
                # (faces edge-on to the target need none: measured on the counter, slabs
                # around them as well cost 4 s more and changed no answer)
                cand = face_jobs(p, faces, target, clip, "pieces")
                cls = face_classes(p, np.vstack(target.pieces), tol)
                for job in cand:
                    if cls[job.face_ids[0]] != 0:
                        job.grow = SEAL * diag
                hidden = 0
            else:
                cand, hidden = cull_hidden(face_jobs(p, faces, target, clip, decomposition), target, tol,
                                           prune_depth)
            cost = _jobs_cost(cand, prune_depth)
            # on a tie, the rule with less to finish: no solid to remove, no cells to label
            key = (cost, _RULE_RANK[rule])
            if best is None or key < best[0]:
                best = (key, rule, cand, hidden, len(faces))
        _, rule, cand, hidden, n_faces = best
        if rule in ("back-facing", "silhouette"):
            solids.append((p, solid))
        if rule == "silhouette":
            labelled = True
        selection[p.name] = rule
        faces_kept += n_faces
        culled += hidden
        for job in cand:
            job.owner = owner
        jobs.extend(cand)
    t_faces = time.perf_counter() - t0

    report(0.05, "convex regions")
    t0 = time.perf_counter()
    regions: list[Node] = []
    by_piece: dict[int, list[Node]] = {}
    n_convex = 0
    bound = 0.0

    def check(count: int) -> None:
        if count > max_regions:
            raise PlanError(
                f"the plan needs more than {max_regions} convex regions "
                f"({len(jobs)} occluding faces x {len(target.pieces)} target pieces); "
                "choose a smaller or simpler target (fewer holes), a smaller workspace, "
                "a prune depth, or raise max_regions",
                kind="too_complex",
            )

    # a face whose plane separates the target from the workspace splits the problem into its
    # windows (planner.windows)
    wplan = None if labelled or found is None else _window_plan(ctx, all_parts, jobs, found, check, report)
    if wplan is not None:
        n_convex = sum(r.count() for r in wplan.regions)
        bound = wplan.bound
    else:
        for job in jobs:
            if job.tree is not None:
                bound += sum(_pruned_bound(ctx, job.frame, job.tree, piece) for piece in target.pieces)
        total = max(1, len(jobs) * len(target.pieces))
        done = 0
        for j, piece in enumerate(target.pieces):
            for job in jobs:
                done += 1
                nodes = [_job_regions(ctx, job, piece)]
                if job.tree is None and job.grow > 0 and j == 0:
                    nodes.extend(ctx.slab(b, job.grow) for b in job.pieces)
                for node in nodes:
                    if node is None:
                        continue
                    regions.append(node)
                    by_piece.setdefault(j, []).append(node)
                    n_convex += node.count()
                check(n_convex)
                if done % 200 == 0:
                    report(0.05 + 0.6 * done / total, "convex regions")
    t_convex = time.perf_counter() - t0

    report(0.65, "union")
    t0 = time.perf_counter()
    front_box = _box_manifold(front, tol)
    extra = [s for _, s in solids]
    if labelled:
        extra.extend(_low_layer(target, front, tol, clip))
    if wplan is not None:
        occluded = _union([front_box - wplan.seen, *extra]) ^ front_box
        front_node = convex_node(np.zeros((0, 4)), front, tol)
        regions = [Node("diff", parts=[front_node, *wplan.regions], lo=front_node.lo, hi=front_node.hi)]
    else:
        per_piece = [_union_local(nodes, target.centroid) for nodes in by_piece.values()]
        occluded = _union(per_piece + extra) ^ front_box
    occluded.volume()  # force evaluation for the timing
    t_union = time.perf_counter() - t0

    report(0.85, "difference")
    t0 = time.perf_counter()
    visible = front_box - occluded
    min_vol = SLIVER_VOLUME * ws.volume
    filled: list[trimesh.Trimesh] = []
    uncertain = 0
    if labelled:
        report(0.9, "labelling")
        # cells, not manifold3d's components: an occluded cell can touch a visible one
        # along the solid's silhouette curves, which joins them in one manifold component
        cells = split_cells(_to_trimesh(visible))
        n_parts = len(cells)
        with np.errstate(divide="ignore", invalid="ignore"):  # trimesh's mass properties of empty cells
            cells = [c for c in cells if c.volume > min_vol]
        tris = np.vstack([np.asarray(o.mesh.triangles, dtype=np.float64) for o in [part, *occluders]])
        kept, filled, notes = label_cells(cells, tris, target.pieces, target.normal, target.offset, clip,
                                          depth=2 * SEAL * diag)
        warnings.extend(notes)
        uncertain = len(notes)
        kept.sort(key=lambda c: -c.volume)
        components = [Component(index=i, volume=float(c.volume), centroid=np.asarray(c.center_mass), mesh=c)
                      for i, c in enumerate(kept)]
        # the cells' boundaries are meshes, not manifold3d solids: a cell may touch itself at a
        # vertex, which manifold3d refuses
        visible_mesh = _concatenate(kept)
    else:
        parts = visible.decompose()
        n_parts = len(parts)
        kept_parts = [m for m in parts if m.volume() > min_vol]
        kept_parts.sort(key=lambda m: -m.volume())
        components = []
        for i, m in enumerate(kept_parts):
            mesh = _to_trimesh(m)
            components.append(
                Component(index=i, volume=float(m.volume()), centroid=np.asarray(mesh.center_mass), mesh=mesh)
            )
        if len(kept_parts) != n_parts:
            visible = _union(kept_parts)
        visible_mesh = _to_trimesh(visible)
    # the occluded cells touch the occluded solid only on its boundary: concatenating them
    # gives the same closed surfaces as a union, without another boolean pass
    occluded_mesh = _concatenate([_to_trimesh(occluded), *filled])
    t_diff = time.perf_counter() - t0

    trees = [
        {"face_ids": job.face_ids, "loop_tree": job.tree.to_dict(), **job.tree.count()}
        for job in jobs if job.tree is not None
    ]
    stats = {
        "triangles": int(len(part.mesh.faces)) + sum(int(len(o.mesh.faces)) for o in occluders),
        "faces": len(part.faces) + sum(len(o.faces) for o in occluders),
        "occluding_faces": faces_kept,
        "face_selection": selection,
        "face_jobs": len(jobs),
        "faces_hidden": culled,
        "windows": None if wplan is None else {
            "separator_face": wplan.separator_face,
            "windows": len(wplan.regions),
            "chimneys": wplan.chimneys,
            "occluders_reached": wplan.reached,
        },
        "decomposition": decomposition,
        "tree_faces": len(trees),
        "target_pieces": len(target.pieces),
        "convex_regions": n_convex,
        "solids_removed": len(solids),
        "slivers_dropped": n_parts - len(components) - len(filled),
        "components_filled": len(filled),
        "cells_uncertain": uncertain,
        "silhouette_fallback": 0,  # > 0: cells could not be labelled, planned again without
        "prune_depth": prune_depth,
        "volume_given_up_bound": bound,
        "timings_s": {
            "faces": t_faces,
            "convex_regions": t_convex,
            "union": t_union,
            "difference": t_diff,
            "total": time.perf_counter() - t_start,
        },
    }
    report(1.0, "done")
    return Plan(
        part=part,
        target=target,
        workspace=ws,
        occluders=occluders,
        visible_region=visible_mesh,
        occluded_region=occluded_mesh,
        components=components,
        stats=stats,
        warnings=warnings,
        regions=regions,
        solids=[p.mesh for p, _ in solids] + filled,
        front=front,
        tol=tol,
        trees=trees,
        prune_depth=prune_depth,
        volume_given_up_bound=bound,
        clip=clip,
    )
