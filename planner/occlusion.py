"""The occluded region of each face job, as CSG over the seed's loop and convex trees.

For one convex target piece ``T``: a material loop occludes ``O(its convex split) − ∪ V(its
hole loops)``, a hole loop lets through ``V(its hull) − ∪ O(its gulfs) − ∪ O(its islands)``
(:func:`material_region`, :func:`hole_region`), and a face split into convex pieces occludes
the union of their ``O(B, T)`` (``planner.convex``). :class:`PlanContext` holds what every
region of a plan shares; :func:`pruned_bound` bounds what pruning gives up;
:func:`low_layer` is the thin layer above the target plane that counts as not visible.

**The whole of a target with holes at once** (``piece=None``; :class:`HoledTarget`). A
target ``T = P − ∪ H_k`` (outer polygon ``P``, holes ``H_k``) splits into hundreds of convex
pieces when its holes are many (a face with 20 round holes: 678), and a plan by pieces
needs a region per occluder *and piece*. Instead, for a convex occluder ``B``:

    O(B, T) = ∪_j O(B, P_j) − ∪_k S(B, H_k),   S(B, H) = {p : B seen from p lies inside H}

with ``P_j`` the convex pieces of ``P`` alone. Proof: let ``π`` be the set of points of the
target plane that ``B`` hides from ``p``, a convex set. If ``π`` meets ``P`` but not ``T``,
then ``π ∩ P`` lies in the holes; ``π`` cannot reach beyond ``P`` (it would cross the
boundary of ``P``, which no hole touches), so ``π`` lies in the holes, and being connected,
in one of them. The converse is plain. ``S(B, H)`` is convex for a convex ``H``
(``planner.convex.inside_halfspaces``); for another hole, ``S(B, H) = S(B, hull H) − ∪_m
O(B, G_m)`` with ``G_m`` the convex pieces of ``hull(H) − H`` (``B`` seen inside the hull
and meeting none of its pockets). A face with holes of its own keeps its loop tree: the
tree's identity ``O(M − W, T) = O(M, T) − V(W, T)`` holds for any connected ``T`` (a sight
line that meets ``M`` outside ``W`` exists whenever one meets ``M`` and one misses ``W``),
and ``V(W, T) = V(W, hull T)`` (``W``'s shadow from ``p`` is convex). Holes must lie inside
``P`` and apart from one another (:func:`holed_target` checks; otherwise the pieces).
"""

from __future__ import annotations

from dataclasses import dataclass, field, replace

import manifold3d
import numpy as np
from shapely.geometry import Polygon as ShapelyPolygon

from planner.booleans import box_manifold
from planner.convex import (
    hull_halfspaces,
    inside_halfspaces,
    occluded_halfspaces,
    polytope_vertices,
    solid_occluded_halfspaces,
    viewing_halfspaces,
)
from planner.csg import Node, convex_node, convex_volume, diff_node, hull_node, union_node
from planner.faces import FaceJob
from planner.polygon import PlaneFrame, convex_pieces, signed_area_2d
from planner.target import Target
from planner.trees import ConvexNode, LoopNode, split_material


@dataclass(frozen=True)
class HoledTarget:
    """A target with holes as the module docstring's identity uses it (part units, 3-D
    points on the target plane): ``outer`` the convex pieces (k, 3) of its outer polygon
    alone, ``holes`` each hole's convex hull (k, 3) with the convex pieces of what the hull
    adds to the hole (none for a convex hole), ``outline`` the target's convex hull (k, 3)."""

    outer: list[np.ndarray]
    holes: list[tuple[np.ndarray, list[np.ndarray]]]
    outline: np.ndarray


def _ccw(loop2d: np.ndarray) -> np.ndarray:
    """The 2-D loop (n, 2), counter-clockwise."""
    return loop2d[::-1] if signed_area_2d(loop2d) < 0 else loop2d


def holed_target(target: Target, tol: float) -> HoledTarget | None:
    """The target as a :class:`HoledTarget`, or None when it has no holes or a hole that
    comes within ``tol`` of the outer boundary or of another hole."""
    if not target.holes:
        return None
    frame = target.frame
    outer2d = _ccw(frame.to_2d(target.polygon))
    shell = ShapelyPolygon(outer2d)
    holes2d = [frame.to_2d(h) for h in target.holes]
    shapes = [ShapelyPolygon(h) for h in holes2d]
    if not shell.is_valid or not all(h.is_valid for h in shapes):
        return None
    inner = shell.buffer(-tol)
    if not all(inner.contains(h) for h in shapes):
        return None
    for i in range(len(shapes)):
        for k in range(i + 1, len(shapes)):
            if shapes[i].distance(shapes[k]) <= tol:
                return None
    holes: list[tuple[np.ndarray, list[np.ndarray]]] = []
    for shape in shapes:
        hull = shape.convex_hull
        hull2d = _ccw(np.asarray(hull.exterior.coords)[:-1])
        pockets: list[np.ndarray] = []
        extra = hull.difference(shape)
        for g in getattr(extra, "geoms", [extra]):
            if g.is_empty or g.area <= tol * tol or g.geom_type != "Polygon":
                continue
            pockets.extend(convex_pieces(frame, np.asarray(g.exterior.coords)[:-1],
                                         [np.asarray(r.coords)[:-1] for r in g.interiors]))
        holes.append((frame.to_3d(hull2d), pockets))
    outline2d = _ccw(np.asarray(shell.convex_hull.exterior.coords)[:-1])
    return HoledTarget(outer=convex_pieces(frame, outer2d, []), holes=holes,
                       outline=frame.to_3d(outline2d))


#: how far (× the workspace box's diagonal) :attr:`PlanContext.reach` moves the walls and
#: the target plane out
REACH = 1e-5


def grown_box(front: np.ndarray) -> np.ndarray:
    """``front`` (q, 4), whose first six rows are a box (``planner.convex.box_halfspaces``)
    and whose seventh is the target plane's front half-space, with those seven planes moved
    out by :data:`REACH` × the box's diagonal; any other rows (a split's plane) as they
    are."""
    out = np.array(front, dtype=np.float64)
    diag = float(np.linalg.norm(front[0:3, 3] + front[3:6, 3]))
    out[0:7, 3] += REACH * diag * np.linalg.norm(out[0:7, :3], axis=1)
    return out


@dataclass
class PlanContext:
    """What every region of one plan shares: the target, the clipping box, tolerances."""

    target: Target
    front: np.ndarray
    tol: float
    clip: float
    prune_depth: int | None
    #: half-spaces (q, 4) that the regions are clipped to: :func:`grown_box` of ``front``,
    #: its walls and the target plane moved out by :data:`REACH` × the box's diagonal. A
    #: region clipped to the workspace ends on its walls, a few ulps off them (its vertices
    #: are intersections of other planes), and the difference ``workspace − regions`` then
    #: leaves films 1e-8 part units thick along the walls; a film joins an occluded cell to
    #: a visible one, so no exact probe of the cell can tell them apart (the counter, face
    #: 169: a 3,200 mm³ sheet counted visible). Regions that cross the walls leave none.
    reach: np.ndarray = field(repr=False)
    #: vertices (k, 3) of the workspace in front of the target (None when it is empty)
    front_vertices: np.ndarray | None = None
    #: half-spaces (q, 4) of the sight hull: the convex hull of the target and the workspace
    #: in front of it, which holds every sight line
    sight: np.ndarray | None = None
    #: the target with holes as a whole (the module docstring), None without holes: the
    #: regions of ``piece=None``
    holed: HoledTarget | None = field(default=None, repr=False)

    @classmethod
    def of(cls, target: Target, front: np.ndarray, tol: float, clip: float,
           prune_depth: int | None) -> PlanContext:
        """The context of one plan; ``front`` (q, 4) the workspace's half-spaces."""
        fv = polytope_vertices(front, tol)
        sight = None if fv is None else hull_halfspaces(np.vstack([fv, *target.pieces]))
        return cls(target=target, front=front, tol=tol, clip=clip, prune_depth=prune_depth,
                   reach=grown_box(front), front_vertices=fv, sight=sight, holed=holed_target(target, tol))

    def outside_sight(self, points: np.ndarray) -> bool:
        """True when the points (n, 3) lie beyond one plane of the sight hull: nothing
        among them can block a sight line."""
        if self.sight is None:
            return False
        d = points @ self.sight[:, :3].T - self.sight[:, 3]
        return bool((d > self.tol).all(axis=0).any())

    def occluded(self, poly3d: np.ndarray, piece: np.ndarray | None, solid: bool = False) -> Node | None:
        """``O(B, T)`` of the convex polygon ``B`` = ``poly3d`` (k, 3) and the convex target
        piece ``T`` = ``piece`` (j, 3), clipped to the workspace in front of the target
        (grown a little beyond its walls, :attr:`reach`); None when it is empty or ``B``
        lies outside the sight hull. ``piece=None``: the whole target with holes
        (:attr:`holed`; the module docstring). With ``solid``, ``B`` is the convex hull of
        the points ``poly3d`` (a convex solid, ``planner.prisms``)."""
        if self.outside_sight(poly3d):
            return None
        if piece is None:
            return self._occluded_holed(poly3d, solid)
        halfspaces = solid_occluded_halfspaces if solid else occluded_halfspaces
        rows = halfspaces(poly3d, piece, self.target.normal, tol=self.tol, clip=self.clip)
        return convex_node(rows, self.reach, self.tol, self.hint(poly3d, piece))

    def _occluded_holed(self, poly3d: np.ndarray, solid: bool) -> Node | None:
        """``O(B, T) = ∪_j O(B, P_j) − ∪_k S(B, H_k)`` for the target with holes (the proof
        holds for a convex solid ``B`` too: what it hides of the plane is convex)."""
        holed = self.holed
        assert holed is not None, "piece=None needs a target with holes"
        seen = union_node(self.occluded(poly3d, p, solid) for p in holed.outer)
        if seen is None:
            return None
        inside = []
        for hull, pockets in holed.holes:
            rows = inside_halfspaces(poly3d, hull, self.target.normal, tol=self.tol, clip=self.clip, solid=solid)
            s = convex_node(rows, self.reach, self.tol)
            if s is not None:
                inside.append(diff_node(s, [self.occluded(poly3d, g, solid) for g in pockets]))
        return diff_node(seen, inside)

    def slab(self, poly3d: np.ndarray, grow: float) -> Node | None:
        """The convex polygon grown by ``grow`` in every direction (its Minkowski sum with a
        cube of half-side ``grow``), clipped to the workspace in front of the target
        (:attr:`reach`), marked ``seal``."""
        corners = np.array([[i, j, k] for i in (-1, 1) for j in (-1, 1) for k in (-1, 1)], dtype=np.float64)
        node = hull_node((poly3d[:, None, :] + grow * corners[None, :, :]).reshape(-1, 3), self.reach, self.tol)
        if node is not None:
            node.seal = True
        return node

    def viewing(self, poly3d: np.ndarray, piece: np.ndarray | None) -> Node | None:
        """``V(H, T)`` of the convex window ``H`` = ``poly3d`` (k, 3) and the convex target
        piece ``T`` = ``piece`` (j, 3), clipped to the workspace in front of the target
        (grown a little beyond its walls, :attr:`reach`); ``piece=None``: the whole target
        with holes, seen through ``H`` exactly when its convex hull is."""
        piece = self._hull_of(piece)
        rows = viewing_halfspaces(poly3d, piece, tol=self.tol)
        return convex_node(rows, self.reach, self.tol, self.hint(poly3d, piece))

    def _hull_of(self, piece: np.ndarray | None) -> np.ndarray:
        """The convex target piece (j, 3) itself, or for ``None`` (the whole target with
        holes) the target's convex hull."""
        if piece is not None:
            return piece
        assert self.holed is not None, "piece=None needs a target with holes"
        return self.holed.outline

    def hint(self, poly3d: np.ndarray, piece: np.ndarray | None) -> np.ndarray:
        """Points (h, 3) likely inside ``O`` or ``V`` of ``poly3d`` and ``piece``, from which
        the polytope's vertex search starts at the deepest
        (``planner.convex.polytope_vertices``)."""
        # points c + s d beyond the polygon's centre c, away from the target's, lie inside
        # both O and V (for small s > 0): V is deepest near c, O (a cone from the target
        # through the polygon) far from it, and for a polygon nearly edge-on to the target
        # (a silhouette face) only far from it; so points at distances growing tenfold from
        # 1e4 tol up to the middle of the stretch of the ray inside the workspace box (or
        # one just beyond c when the ray misses the box). c is the centre of the polygon's
        # part in front of the target plane, the only part that occludes
        top = self.target.offset + self.clip
        ahead = poly3d[poly3d @ self.target.normal >= top]
        c = (ahead if len(ahead) else poly3d).mean(axis=0)
        d = c - self._hull_of(piece).mean(axis=0)
        d = d / max(float(np.linalg.norm(d)), 1e-300)
        lo, hi = -self.front[3:6, 3], self.front[0:3, 3]
        with np.errstate(divide="ignore", invalid="ignore"):
            t1, t2 = (lo - c) / d, (hi - c) / d
        s0 = np.nanmax(np.minimum(t1, t2))
        s1 = np.nanmin(np.maximum(t1, t2))
        s0 = max(s0, 0.0)
        first = 1e4 * self.tol
        if np.isfinite(s0) and np.isfinite(s1) and s1 > s0:
            mid = 0.5 * (s0 + s1)
            steps = s0 + first * 10.0 ** np.arange(12)
            return c + d * np.append(steps[steps < mid], mid)[:, None]
        return (c + d * first)[None, :]


def material_region(ctx: PlanContext, frame: PlaneFrame, loop: LoopNode, piece: np.ndarray | None) -> Node | None:
    """O(material loop) = O(convex split of its kept polygon) − ∪ V(kept hole loops)."""
    kept = loop.convex.kept_polygon(ctx.prune_depth)
    mat = union_node(ctx.occluded(p, piece) for p in split_material(frame, kept))
    holes = [
        hole_region(ctx, frame, h, piece)
        for h in loop.children
        if not (ctx.prune_depth is not None and h.level > ctx.prune_depth)
    ]
    return diff_node(mat, holes)


def hole_region(ctx: PlanContext, frame: PlaneFrame, hole: LoopNode, piece: np.ndarray | None) -> Node | None:
    """V(hole loop) = V(hull) − ∪ O(gulfs, which are material) − ∪ O(island loops)."""
    view = ctx.viewing(frame.to_3d(hole.convex.hull), piece)
    if view is None:
        return None
    blockers: list[Node | None] = []
    for g in hole.convex.children:  # gulfs of a hole: material, never pruned
        blockers.extend(ctx.occluded(p, piece) for p in split_material(frame, g.kept_polygon(ctx.prune_depth)))
    blockers.extend(material_region(ctx, frame, isl, piece) for isl in hole.children)
    return diff_node(view, blockers)


def job_region(ctx: PlanContext, job: FaceJob, piece: np.ndarray | None) -> Node | None:
    """The occluded region of one job for one convex target piece (None: the whole target
    with holes)."""
    if job.tree is not None:
        return material_region(ctx, job.plane, job.tree, piece)
    return union_node([*(ctx.occluded(b, piece) for b in job.pieces),
                       *(ctx.occluded(c, piece, solid=True) for c in job.solids)])


def pruned_bound(ctx: PlanContext, frame: PlaneFrame, loop: LoopNode, piece: np.ndarray) -> float:
    """An upper bound on the viewing-region volume that pruning gives up in this loop tree:
    a filled hole loses at most V(hull of the hole), a filled gulf of a material polygon at
    most O(hull of the gulf) (each clipped to the workspace in front of the target)."""
    k = ctx.prune_depth
    if k is None:
        return 0.0
    ctx = replace(ctx, reach=ctx.front)  # volumes inside the workspace only
    total = 0.0

    def gulfs(node: ConvexNode) -> None:
        nonlocal total
        for ch in node.children:
            if not ch.material and ch.depth > k:
                total += convex_volume(ctx.occluded(frame.to_3d(ch.hull), piece))
            else:
                gulfs(ch)

    def walk(lp: LoopNode) -> None:
        nonlocal total
        gulfs(lp.convex)
        for ch in lp.children:
            if not ch.material and ch.level > k:
                total += convex_volume(ctx.viewing(frame.to_3d(ch.convex.hull), piece))
            else:
                walk(ch)

    walk(loop)
    return total


def low_layer(target: Target, front: np.ndarray, tol: float, clip: float,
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
    w = target.min_width
    out = []
    for k in range(directions):
        a = 2.0 * np.pi * k / directions
        u = np.cos(a) * target.frame.u + np.sin(a) * target.frame.v
        # height = n·p − offset <= 2 clip + (2 clip / W) u·(p − c)
        row_n = target.normal - (2.0 * clip / w) * u
        row_d = target.offset + 2.0 * clip - (2.0 * clip / w) * (u @ c)
        rows = np.vstack([front, np.concatenate([row_n, [row_d]])])
        m = box_manifold(rows, tol)
        if not m.is_empty():
            out.append(m)
    return out
