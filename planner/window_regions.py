"""The viewing region through the windows of a separating face, as CSG nodes.

When the plane of a face with holes has the whole target on one side and the whole
workspace on the other, every sight line crosses it once, through a hole or around its
outline: :func:`window_plan` plans each window on its own (with the chimneys and reach
tests of :mod:`planner.windows`) and returns their disjoint union; :func:`find_separator`
finds the face.
"""

from __future__ import annotations

from dataclasses import dataclass
from typing import Any, Callable

import manifold3d
import numpy as np
import shapely

from planner import windows
from planner.booleans import to_trimesh, union
from planner.convex import hull_halfspaces, viewing_halfspaces
from planner.csg import Node, convex_node, convex_volume, diff_node, inter_node, union_node, union_nodes
from planner.faces import FaceJob, job_vertices
from planner.occlusion import PlanContext, hole_region, job_region, pruned_bound
from planner.part import Face, Part
from planner.polygon import plane_frame
from planner.trees import LoopNode, face_loop_trees, split_material

#: ``progress(fraction, stage)``: fraction in [0, 1], the stage's name
ProgressFn = Callable[[float, str], None]


@dataclass
class WindowPlan:
    """The viewing region as the disjoint union of window regions (``planner.windows``):
    their CSG nodes and the union of their solids (before any solid is removed)."""

    regions: list[Node]
    seen: manifold3d.Manifold
    separator_face: int
    chimneys: int
    reached: int
    bound: float


def flat_material(job: FaceJob, sep: windows.Separator, tol: float) -> Any:
    """The job's material as a shapely polygon in the separator's plane coordinates when the
    job lies in a plane parallel to it (else None): its loop tree's material loops less
    their holes, or the union of its convex pieces."""
    v = job_vertices(job)
    h = sep.heights(v)
    if h.max() - h.min() > tol:
        return None
    to2d = sep.frame.to_2d
    if job.tree is None:
        return shapely.union_all([shapely.Polygon(to2d(p)) for p in job.pieces])

    def ring(loop: LoopNode) -> np.ndarray:
        return to2d(job.plane.to_3d(np.asarray(loop.polygon.exterior.coords)))

    def material(loop: LoopNode) -> Any:
        # the loop less its holes; what stands on islands inside a hole is added back
        poly = shapely.Polygon(ring(loop), [ring(h) for h in loop.children])
        islands = [material(i) for h in loop.children for i in h.children]
        return shapely.union_all([poly, *islands]) if islands else poly

    return material(job.tree)


def find_separator(ctx: PlanContext, parts: list[Part]) -> tuple[int, Face, windows.Separator] | None:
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


@dataclass
class Split:
    """A face with holes whose plane has the whole target on one side and only part of the
    workspace on the other: ``far`` (4,) is the half-space ``n · x <= d`` beyond the plane
    (away from the target), ``near`` (4,) the one before it."""

    owner: int
    face: Face
    far: np.ndarray
    near: np.ndarray
    #: fraction of the workspace in front of the target that lies beyond the plane
    far_fraction: float


#: least fraction of the workspace in front of the target beyond a split's plane
#: (:func:`find_split`): a thinner far side saves nothing
MIN_FAR_FRACTION = 0.05


def find_split(ctx: PlanContext, parts: list[Part]) -> Split | None:
    """The face with holes whose plane has the whole target more than ``ctx.tol`` on one
    side and at least :data:`MIN_FAR_FRACTION` of the workspace in front of the target on
    the other (but not all of it: that is :func:`find_separator`'s), the largest, and of
    those of about its area the farthest from the target: beyond the last plate its
    windows' chimneys still reach through it. None when no face does."""
    tv = np.vstack(ctx.target.pieces)
    fv = ctx.front_vertices
    if fv is None:
        return None
    whole = convex_volume(convex_node(np.zeros((0, 4)), ctx.front, ctx.tol))
    if whole <= 0:
        return None
    found = []
    for owner, p in enumerate(parts):
        for f in p.faces:
            if len(f.loops) < 2:
                continue
            for up in (f.normal, -f.normal):
                ht = (tv - f.centroid) @ up
                hf = (fv - f.centroid) @ up
                if ht.max() >= -ctx.tol or hf.max() <= ctx.tol or hf.min() >= -ctx.tol:
                    continue
                far = np.concatenate([-up, [-(up @ f.centroid)]])
                near = np.concatenate([up, [up @ f.centroid]])
                frac = convex_volume(convex_node(far[None, :], ctx.front, ctx.tol)) / whole
                if MIN_FAR_FRACTION <= frac < 1.0:
                    found.append((f.area, float(-ht.max()), Split(owner, f, far, near, frac)))
    if not found:
        return None
    largest = max(a for a, _, _ in found)
    return max((c for c in found if c[0] >= 0.99 * largest), key=lambda c: c[1])[2]


def window_plan(ctx: PlanContext, parts: list[Part], jobs: list[FaceJob],
                 found: tuple[int, Face, windows.Separator], check: Callable[[int], None],
                 report: ProgressFn) -> WindowPlan | None:
    """The window regions of the separating face ``found`` (:func:`find_separator`); None
    when its loops make no tree. The face need not be among the jobs: any face blocks.
    ``check(n)`` is called with the running count of convex regions before each window's
    booleans (it raises when there are too many); ``report`` gets the progress."""
    tv = np.vstack(ctx.target.pieces)
    owner, face, sep = found
    part = parts[owner]
    # the occluders are read as polygons (flat_material, job_vertices' reach tests): a plan
    # with windows is never given a right prism's solids (region._select_jobs)
    assert not any(j.solids for j in jobs), "a window plan takes faces, not solids"
    k = next((i for i, j in enumerate(jobs)
              if j.tree is not None and j.owner == owner and face.id in j.face_ids), None)
    if k is not None:  # its loop tree, with any coplanar islands, is a job already
        job = jobs[k]
        assert job.tree is not None  # k picks a loop-tree job
        frame, root = job.plane, job.tree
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
    occluders = windows.Occluders.of(sep, [job_vertices(j) for j in others],
                                     [flat_material(j, sep, ctx.tol) for j in others])
    assert ctx.front_vertices is not None  # find_separator found a separator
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
            rows = hull_halfspaces(np.vstack([tv, to_trimesh(seen).vertices]))
            if rows is not None:
                hit &= ~occluders.outside(rows, ctx.tol)
        found_occ = [job_region(ctx, j, piece) for j, h in zip(others, hit) if h for piece in pieces]
        occ = [o for o in found_occ if o is not None]
        reached += int(hit.sum())
        used.update(np.flatnonzero(hit).tolist())
        node = diff_node(view, occ)
        if node is not None:
            count += node.count()
            check(count)
            out.append(node)
            solids.append(seen - union_nodes(occ, ctx.target.centroid) if occ else seen)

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
        views = [hole_region(ctx, frame, hole, piece) for piece in pieces]
        # the stages' V(h_i): half-spaces, merged into the hole's own when that is convex
        rows = [r for s in stages for piece in pieces
                if (r := viewing_halfspaces(s.loop, piece, tol=ctx.tol)) is not None]
        hint = ctx.hint(stages[-1].loop, pieces[0]) if stages else None
        if rows and all(n is not None and n.op == "convex" for n in views):
            own = [n.rows for n in views if n is not None and n.rows is not None]  # all of them here
            view = convex_node(np.vstack(own + rows), ctx.reach, ctx.tol, hint)
        else:
            view = inter_node(views + ([convex_node(np.vstack(rows), ctx.reach, ctx.tol, hint)] if rows else []))
        window(view, hole.polygon, stages, False)
    kept = root.convex.kept_polygon(prune)
    front_node = convex_node(np.zeros((0, 4)), ctx.reach, ctx.tol)
    outer = [union_node(ctx.occluded(p, piece) for p in split_material(frame, kept)) for piece in pieces]
    window(diff_node(front_node, outer), kept, [], True)
    # volume given up by pruning: the separator's filled holes, and the filled holes of the
    # trees some window keeps (the others change nothing)
    trees = [(frame, root)] + [(j.plane, j.tree) for j in (others[i] for i in sorted(used)) if j.tree is not None]
    bound = sum(pruned_bound(ctx, fr, t, p) for fr, t in trees for p in pieces)
    return WindowPlan(regions=out, seen=union(solids), separator_face=face.id, chimneys=chimneys,
                       reached=reached, bound=bound)
