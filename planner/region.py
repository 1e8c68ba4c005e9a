"""The viewing region of a target among polyhedral occluders: :func:`plan_visibility`.

``plan_visibility`` splits every occluding face in front of the target into convex pieces
(or the seed's loop and convex trees) and the target into convex pieces, computes the
occluded region ``O(B_i, T_j)`` of each pair as a convex polytope (``planner.convex``),
unions them with manifold3d, and subtracts the union from the workspace part in front of
the target:

    viewing region = workspace ∩ front(T) − ∪_ij O(B_i, T_j)

which is exact (``docs/algorithm-notes.md``: a sight line is blocked by a face exactly when
it is blocked by one of the face's convex pieces; the target is seen whole exactly when
each of its convex pieces is).

The stages, each a function here: :func:`_select_jobs` (which faces of each part, and how:
``planner.faces``), :func:`_convex_regions` (their occluded regions: ``planner.occlusion``,
on worker processes in chunks of jobs for a large plan, :func:`job_regions`; or the windows
of a separating face: ``planner.window_regions``), :func:`_occluded_solid`
(the union, its groups on the worker processes for a large plan), :func:`_components` (the
difference, split into components, and the cells of a silhouette plan labelled:
``planner.silhouette``), :func:`_stats`. A target with holes gets a region per occluder
rather than per occluder and convex target piece (``planner.occlusion.HoledTarget``). A
large plan that labels no cells joins its largest faces' regions first, then in rounds only
the faces that can reach what is still visible (:func:`_first_jobs`, :func:`_reaching`):
a face left out has its whole region inside the occluded part already. The first three
run per *side*
(:func:`_plan_side`): the whole workspace, or with :data:`SPLIT` the two sides of the plane
of a face with holes that has the target on one side and part of the workspace beyond it
(``planner.window_regions.find_split``): the far side through that face's windows, the near
side as usual. Each side's regions are clipped to it, so the sides' occluded solids meet
on the plane only and their union is the plan's.
"""

from __future__ import annotations

import contextlib
import functools
import time
from concurrent.futures import Executor
from dataclasses import dataclass, field, replace
from typing import Any, Callable, Generator, Iterable, Literal, Sequence

import manifold3d
import numpy as np
import trimesh

from planner import csg, pool, subdivide
from planner.booleans import box_manifold, concatenate, solid_manifold, to_trimesh, union
from planner.budget import Budget, Meter
from planner.cells import label_refined
from planner.convex import box_halfspaces, hull_halfspaces, point_sets, sets_inside
from planner.csg import Node, convex_node, union_nodes, union_shrinking
from planner.errors import PlanError, TargetError
from planner.faces import (
    RULE_RANK,
    FaceJob,
    cull_hidden,
    face_jobs,
    job_vertices,
    jobs_cost,
    material_at,
    pieces_lower_bound,
    select_faces,
)
from planner.occlusion import PlanContext, job_region, low_layer, pruned_bound
from planner.part import Face, Part
from planner.plan import Component, Plan
from planner.prisms import right_prism
from planner.silhouette import face_classes
from planner.target import Target
from planner.window_regions import ProgressFn, WindowPlan, find_separator, find_split, window_plan
from planner.windows import Separator
from planner.workspace import Workspace

#: relative size (× workspace diagonal) of the plane-side tolerance
PLANE_TOL = 1e-9
#: relative height (× workspace diagonal) above the target plane where occluders are clipped
#: (and below which a face lies in the target's plane), for a target at least
#: ``CLIP_HEIGHT / CLIP_WIDTH`` (1e-3) × the diagonal wide; see :func:`clip_height`
CLIP_HEIGHT = 1e-7
#: for a narrower target the clip height is this fraction of the width of its outline's
#: convex hull (:attr:`planner.target.Target.hull_width`; a whole face's convex pieces can be
#: slivers, and its clip stays as it was): the layer :meth:`planner.plan.Plan.contains` counts
#: as not visible, ``2 clip (1 + D / W)`` high (``W`` the narrowest piece's width), then rises
#: at ``2e-4 · hull width / W`` rad, for a convex target 2e-4 rad, down to the floor
CLIP_WIDTH = 1e-4
#: ... but never lower than this (× workspace diagonal): ten times the plane-side tolerance.
#: Below it a convex target narrower than 1e-4 of the diagonal has its layer rise at
#: ``2e-8 · diagonal / W`` rad (1.5° at 1e-6 of the diagonal, against 15° before)
CLIP_FLOOR = 1e-8
#: depth (× the workspace diagonal) from which, up to twice it, a closed part's material in
#: front of the target covers it (``planner.faces.material_at``, :func:`_covered`): ten times
#: the height within which the target's own face counts as in its plane (:data:`CLIP_HEIGHT`)
FRONT_DEPTH = 1e-6
#: margin (× that depth) by which the target is shrunk for that test: a wall leaning over its
#: edge at more than 1.2° from the target's plane leaves nothing (``planner.faces.material_at``)
FRONT_MARGIN_DEPTHS = 100.0
#: relative thickness (× workspace diagonal) by which silhouette faces are grown (see
#: :func:`_select_jobs`)
SEAL = 1e-6
#: split the workspace by the plane of a face with holes that separates the target from part
#: of it (``planner.window_regions.find_split``): the far side through the face's windows, the
#: near side as usual. Exact (the tests compare it with the whole plan and the oracle), but
#: off: on the plates held over a target with the workspace reaching beside and below them it
#: was no faster (fixed_top.ply 3.4-3.6 s against 2.9-5.1 s, the 121-hole plate 1.8-2.0 s
#: against 1.4-1.6 s, plate_holes.STL 0.33 s against 0.25 s, one loaded run): the far
#: side's windows reach most occluders when the workspace reaches into the plate's level
SPLIT = False
#: large plans join the regions of their largest faces first and then only the other faces
#: whose regions can reach what those leave visible (:func:`_first_jobs`, :func:`_reaching`).
#: Not a plan whose cells are labelled: there the regions are walls between cells, and
#: culled on counter face 169 they left a 70,000 mm³ occluded pocket open to the visible cell
#: (22 of 20,000 sampled viewpoints of it occluded by the oracle, up to 2 mm inside)
CULL = True
#: the share of the jobs' convex regions joined first, and their least number (a job's
#: regions estimated as its convex pieces times the target's: :func:`_first_jobs`)
CULL_FIRST = 0.1
CULL_MIN = 100
#: a round that leaves out less than this share of the remaining jobs ends the rounds: the
#: rest is joined at once
CULL_GAIN = 0.2
#: most components of the visible part whose boxes are tested one by one (:func:`_reaching`)
CULL_COMPONENTS = 16
#: a plan whose cells are not labelled joins its regions in batches clipped to what the
#: batches before leave visible (``planner.csg.union_shrinking``). Not a labelled plan: what
#: is left is every cell, occluded ones too, and counter face 2825's union took 74.8 s so
#: against 6.3 s neighbours first (same volume to 6e-11)
SHRINK = True
#: join the silhouette faces' slabs with the part's solid, not with the occluded regions: a
#: slab lies along the part's surface, so the slabs and the solid make one union of thin
#: pieces near that surface, and each region then meets one solid rather than the slabs of
#: its neighbours. Counter face 169: of 2,764 regions left to join 1,126 are slabs; the
#: union took 7.7 s against 13.3 s, the same visible volume to 1e-15 of itself
SEAL_WITH_SOLID = True
#: a part that is a right prism or a stack of them (a perforated plate) may be planned by the
#: convex prisms of its cross-sections' convex pieces (``planner.prisms``): ``"cheaper"`` when
#: they are fewer than the regions of the other face sets (the 121-hole plate held over a
#: target: 368 regions against 576 of its back-facing trees; plan 0.53-0.61 s against
#: 0.89 s), ``"always"`` whenever a part is one (the tests' comparisons), ``"never"``
PRISMS: Literal["cheaper", "always", "never"] = "cheaper"
#: plan a target with holes as a whole, a region per occluder (``planner.occlusion``'s
#: HoledTarget), rather than a region per occluder and convex target piece
HOLED = True
#: components with less volume than this fraction of the workspace are slivers
SLIVER_VOLUME = 1e-9
#: a workspace whose centre lies farther than this (× its diagonal) from the origin is planned
#: in a frame centred on it (:func:`planning_origin`)
FRAME_SHIFT = 1.0
#: limit on the number of convex occluded regions of a plan given neither a budget nor
#: ``max_regions``, and of the front/back-facing attempt made when a silhouette cell stays
#: unsure (``plan_visibility``): past it a plan can take many minutes
DEFAULT_MAX_REGIONS = 4000
#: fewest job-target piece pairs whose convex regions are made on worker processes
PARALLEL_MIN_JOBS = 1500
#: fewest regions (once the contained ones are dropped) whose clustered union runs its groups
#: on the worker processes (``planner.booleans.union_local``); None: never. Off: on this
#: 2-core machine, measured alternately under load, it was no faster (ADIS16480 face 1,
#: 2,898 regions: 7.3 and 10.7 s against 9.0 and 8.7 s; fixed_top.ply, 1,032 regions: 4.5 and
#: 3.7 s against 2.9 and 3.6 s): the groups' meshes go out and come back at every level
PARALLEL_MIN_UNION: int | None = None
#: chunks of jobs per worker process
CHUNKS_PER_WORKER = 4
#: a plan whose cells are labelled and that has at least this many job-target piece pairs
#: makes its regions front to back (:func:`_regions_front_first`): nearest the target first,
#: in rounds, each round less the jobs that lie inside the regions made so far
BEHIND_MIN_JOBS = 4000
#: the first round's share of the jobs (and its least number); each later round is twice
#: the one before
BEHIND_FIRST = 0.05
BEHIND_FIRST_MIN = 500
#: depth (× the plane tolerance) by which a job must lie inside a region to be left out; a
#: grown silhouette face's by four times its slab's half-side (its slab then lies inside too)
BEHIND_DEPTH = 100.0
#: holders per block of that test (its arrays are (holders, sets, 3))
INSIDE_BLOCK = 64


def plan_visibility(
    part: Part,
    target: Target,
    workspace: Workspace | None = None,
    occluders: Sequence[Part] | Iterable[Part] = (),
    prune_depth: int | None = None,
    progress: ProgressFn | None = None,
    max_regions: int | None = None,
    decomposition: str = "trees",
    budget: Budget | None = None,
    union: str = "clustered",
    workers: int | None = None,
    union_executor: Executor | None = None,
    fan_out_regions: int = 0,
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
    ``union`` is how the occluded regions are joined, once those inside another convex
    region are dropped: ``"clustered"`` (k-means groups in this process) or
    ``"subdivided"`` (a kd-tree of cells unioned apart, on ``workers`` processes, default
    all cores: ``planner.subdivide``; slower on the parts measured so far).
    ``union_executor`` (any ``concurrent.futures.Executor``, e.g. one whose tasks run on
    other machines) takes the subdivided union's cells of a plan with at least
    ``fan_out_regions`` regions (once the contained ones are dropped), whatever ``union``
    says; smaller plans join as ``union`` says, here.
    ``budget`` (``planner.budget.Budget``) limits the plan's wall time and memory; it is
    checked at every stage and between a stage's pieces. ``max_regions`` caps the number of
    convex regions; left None it is no cap when a budget is given, and
    :data:`DEFAULT_MAX_REGIONS` when neither is (the service always gives a budget).

    For a closed solid the silhouette face set (``planner.silhouette``) leaves cells to be
    labelled, and the cells whose probes disagree are refined (``planner.cells``); a cell
    still unsure after that makes the plan start again with the face sets turned toward and
    away from the target (exact without labelling; that attempt is capped at
    :data:`DEFAULT_MAX_REGIONS` regions unless ``max_regions`` is given); if it is refused,
    the cell counts as occluded and ``plan.warnings`` says so.

    Raises :class:`PlanError`: kind ``too_complex`` past the budget or ``max_regions``,
    ``bad_prune_depth`` for a depth below 1.
    """
    if union not in ("subdivided", "clustered"):
        raise PlanError(f"union must be 'subdivided' or 'clustered', got {union!r}", kind="bad_union")
    if max_regions is None and budget is None:
        # no limit given at all: the old region cap stands in for one, so that a plan
        # that would run for many minutes is refused at once
        max_regions = DEFAULT_MAX_REGIONS
    if prune_depth is not None and (not isinstance(prune_depth, (int, np.integer)) or prune_depth < 1):
        raise PlanError(f"prune_depth must be an integer >= 1 or None, got {prune_depth!r}",
                        kind="bad_prune_depth")
    if decomposition not in ("trees", "pieces"):
        raise PlanError(f"decomposition must be 'trees' or 'pieces', got {decomposition!r}",
                        kind="bad_decomposition")
    meter = (budget or Budget()).meter()
    ws = workspace if workspace is not None else Workspace.around(part)
    fixtures = list(occluders)
    origin = planning_origin(ws)
    scene = (part, target, ws, fixtures) if origin is None else (  # moved into the frame centred on the workspace
        part.moved(-origin), target.moved(-origin), ws.moved(-origin), [o.moved(-origin) for o in fixtures])
    joins = _Joins(union, workers, union_executor, fan_out_regions)

    def attempt(limit: int | None, silhouette: bool) -> Plan:
        return _plan(*scene, prune_depth, progress, limit, decomposition, meter, joins, silhouette=silhouette,
                     origin=origin)

    plan = attempt(max_regions, True)
    if plan.stats["cells_uncertain"] > 0:
        try:
            again = attempt(DEFAULT_MAX_REGIONS if max_regions is None else max_regions, False)
        except PlanError as exc:
            if exc.kind != "too_complex":
                raise
        else:
            again.warnings.append(
                f"{plan.stats['cells_uncertain']} cell(s) left by the silhouette faces could not be labelled "
                "with certainty; the plan was made again with the front- and back-facing face sets")
            again.stats["silhouette_fallback"] = plan.stats["cells_uncertain"]
            plan = again
    return plan if origin is None else _moved_back(plan, origin, part, target, ws, fixtures)


def planning_origin(workspace: Workspace) -> np.ndarray | None:
    """The origin (3,) of the frame a plan in ``workspace`` is made in, part coordinates: the
    workspace's centre when it lies farther than :data:`FRAME_SHIFT` × its diagonal from the
    part's origin, else None (the part's own frame).

    Why: manifold3d's tolerance, and the rounding of every boolean, follow the size of the
    coordinates, not of the part. A part 1,000 of its extents from the origin (a part placed
    in a cell's or an assembly's frame) had its covered-target test fail inside manifold3d,
    and at 100 extents its silhouette cells needed refinement."""
    centre = 0.5 * (workspace.lo + workspace.hi)
    if float(np.linalg.norm(centre)) <= FRAME_SHIFT * workspace.diagonal:
        return None
    return np.asarray(centre, dtype=np.float64)


def _moved_back(plan: Plan, origin: np.ndarray, part: Part, target: Target, workspace: Workspace,
                occluders: list[Part]) -> Plan:
    """``plan``, made in the frame whose origin is ``origin`` (3,), in part coordinates: its
    meshes and centroids moved back, the scene as the caller gave it; the exact description
    stays in the planning frame (``Plan.origin`` says where it is)."""

    def back(mesh: trimesh.Trimesh) -> trimesh.Trimesh:
        out = mesh.copy()
        if len(out.vertices):
            out.apply_translation(origin)
        return out

    components = [replace(c, centroid=np.asarray(c.centroid) + origin, mesh=back(c.mesh)) for c in plan.components]
    return replace(plan, part=part, target=target, workspace=workspace, occluders=occluders,
                   visible_region=back(plan.visible_region), occluded_region=back(plan.occluded_region),
                   components=components, origin=origin)


def clip_height(target: Target, diagonal: float) -> float:
    """The height (part units) above the target's plane at which a plan clips its occluders:
    :data:`CLIP_HEIGHT` × the workspace ``diagonal``, lowered for a narrow target to
    :data:`CLIP_WIDTH` × the width of its outline's convex hull, never below
    :data:`CLIP_FLOOR` × ``diagonal``. Faces reaching no higher lie in the target's plane, and
    so does the face the target lies on as long as it stays within :data:`CLIP_HEIGHT` ×
    ``diagonal`` of that plane (``planner.faces.own_faces``: a polygon a rounding error off
    its face, float32 coordinates say, is not hidden by its own face).

    Why it follows the target: a wall standing on the target's plane beside the target is
    cut at this height, so sight lines lower than it near the target pass under the cut
    wall; the plan counts as not visible every point lower than ``2 clip (1 + D / W)`` (``D``
    its distance from the target, ``W`` the narrowest piece's width). With the clip a fixed
    share of the diagonal that layer's slope grew as ``1 / W``: for a target 1e-6 of the
    diagonal wide it was 0.2 rad, and viewpoints that see the target fell in it."""
    return max(min(CLIP_HEIGHT * diagonal, CLIP_WIDTH * target.hull_width), CLIP_FLOOR * diagonal)


def _covered(parts: list[Part], target: Target, depth: float,
             origin: np.ndarray | None = None) -> tuple[Part, np.ndarray] | None:
    """The first closed part whose material lies right in front of the target (between
    ``depth`` and ``2 depth`` along its normal: ``planner.faces.material_at``) and a target
    point it covers, when some part's material lies right behind the target too (the target
    under or inside material: no viewpoint sees it); raises :class:`TargetError`
    (``faces_into_part``) when nothing is behind it: a polygon wound backwards on the part's
    surface. Material nearer the target's plane than ``depth`` does not count (a polygon a
    rounding error below its own face), nor does a strip along the target's edges
    (``FRONT_MARGIN_DEPTHS`` × ``depth`` wide). ``parts`` and ``target`` are in a frame whose
    origin is ``origin`` (3,) in part coordinates (None: the part's own); the point returned,
    and the one the error names, are in part coordinates."""
    margin = FRONT_MARGIN_DEPTHS * depth
    for p in parts:
        at = material_at(p, target, depth, 2.0 * depth, margin)
        if at is None:
            continue
        if origin is not None:
            at = at + origin
        if any(material_at(q, target, -2.0 * depth, -depth, margin) is not None for q in parts):
            return p, at
        raise TargetError(
            f"the target faces into {p.name}: at its point {np.round(at, 6).tolist()} the part's "
            f"material lies right in front of it (along its normal {np.round(target.normal, 6).tolist()}) "
            "and nothing behind it, so it is wound backwards: give the polygon's points counter-clockwise "
            "as seen from where the camera is to be (or target a face by its id)", kind="faces_into_part")
    return None


def _plan(
    part: Part,
    target: Target,
    workspace: Workspace | None,
    occluders: list[Part],
    prune_depth: int | None,
    progress: ProgressFn | None,
    max_regions: int | None,
    decomposition: str,
    meter: Meter,
    joins: _Joins,
    silhouette: bool,
    origin: np.ndarray | None = None,
) -> Plan:
    """:func:`plan_visibility`, offering the silhouette face set only with ``silhouette``, on
    a scene given in the frame whose origin is ``origin`` (3,) in part coordinates (None: the
    part's own); the warnings name points in part coordinates."""
    t_start = time.perf_counter()
    report = progress or (lambda frac, stage: None)
    ws = workspace if workspace is not None else Workspace.around(part)
    occluders = list(occluders)
    diag = ws.diagonal
    tol = PLANE_TOL * diag
    clip = clip_height(target, diag)
    all_parts = [part, *occluders]
    # a target under material has no viewpoint: nothing is planned, the whole front occluded
    covered = _covered(all_parts, target, FRONT_DEPTH * diag, origin)
    front = np.vstack([box_halfspaces(ws.lo, ws.hi), np.concatenate([-target.normal, [-target.offset]])])
    ctx = PlanContext.of(target, front, tol, clip, prune_depth)
    timings: dict[str, float] = {}

    found = split = None
    sides: list[_Side] = []
    if covered is None:
        if (joins.cores > 1 and pool.can_start_workers()
                and sum(len(p.faces) for p in all_parts) * len(target.pieces) >= PARALLEL_MIN_JOBS):
            # a plan of this many faces is likely to make its convex regions on the pool: its
            # workers start while the faces are selected
            pool.start_soon(joins.cores)
        # with a separating face the windows do what the silhouette faces would (cut the faces
        # that matter), and they need every occluded region the silhouette plans leave to cell
        # labelling; "pieces" stays the plain union
        found = find_separator(ctx, all_parts) if decomposition == "trees" else None
        split = find_split(ctx, all_parts) if decomposition == "trees" and found is None and SPLIT else None
        if split is None:
            sides = [_plan_side(ctx, all_parts, found, silhouette, decomposition, max_regions, meter, joins,
                                report, 0, 1, SEAL * diag)]
        else:
            # the far side through the windows of the split's face, the near side as usual
            # (planner.window_regions.find_split): the two meet on the plane only
            for k, row in enumerate((split.far, split.near)):
                side_ctx = PlanContext.of(target, np.vstack([front, row]), tol, clip, prune_depth)
                side_found = find_separator(side_ctx, all_parts) if k == 0 else None
                left = None if max_regions is None else max_regions - sum(sd.n_convex for sd in sides)
                sides.append(_plan_side(side_ctx, all_parts, side_found, silhouette, decomposition, left,
                                        meter, joins, report, k, 2, SEAL * diag))
    for name in ("faces", "convex_regions", "union"):
        timings[name] = sum(sd.timings[name] for sd in sides)
    front_box = sides[0].front_box if len(sides) == 1 else box_manifold(front, tol)
    # (it reaches a little beyond the workspace: the difference cuts it at the walls)
    occluded = sides[0].occluded if len(sides) == 1 else union([sd.occluded for sd in sides])
    sel = _Selection.merged([sd.sel for sd in sides])
    wplan = next((sd.wplan for sd in sides if sd.wplan is not None), None)
    regions = [r for sd in sides for r in sd.regions]
    n_convex = sum(sd.n_convex for sd in sides)
    bound = sum(sd.bound for sd in sides)
    if covered is not None:
        sel.selection = {p.name: "covered" for p in all_parts}  # no face set: nothing to plan
        occluded = box_manifold(ctx.reach, tol)
        everything = convex_node(np.zeros((0, 4)), front, tol)
        regions = [] if everything is None else [everything]

    report(0.85, "difference")
    t0 = time.perf_counter()
    visible = front_box - occluded
    restored = 0
    if not sel.labelled and covered is None:
        # (a plan whose cells are labelled tests each cell exactly: nothing lost stays visible)
        visible, occluded, restored = _restore_lost(visible, occluded, regions, [p.mesh for p, _ in sel.solids],
                                                    tol, SLIVER_VOLUME * ws.volume,
                                                    lambda: meter.check("restoring lost regions"))
    out = _components(visible, occluded, front_box, sel.labelled, ctx, [part, *occluders],
                      SLIVER_VOLUME * ws.volume, 2 * SEAL * diag, report, meter)
    sel.warnings.extend(out.notes)
    timings["difference"] = time.perf_counter() - t0
    if covered is not None:
        owner, at = covered
        sel.warnings.insert(0, (
            f"the target lies under or inside the material of {owner.name}: at its point "
            f"{np.round(at, 6).tolist()} the part is right in front of it (along its normal "
            f"{np.round(target.normal, 6).tolist()}), so no viewpoint sees the whole target; put the "
            "target on the part's surface, clear of what covers it"))
    elif ctx.front_vertices is None or float(np.ptp(ctx.front_vertices @ target.normal)) <= clip:
        # no room in front of the target: "nowhere" is then the workspace's doing, not the part's
        sel.warnings.insert(0, (
            f"the workspace lies behind the target's plane (the target faces "
            f"{np.round(target.normal, 6).tolist()}; the workspace reaches at most "
            f"{float(np.maximum(target.normal * ws.lo, target.normal * ws.hi).sum() - target.offset):.6g} "
            "part units in front of it): "
            "no viewpoint in it can see the target; move the workspace to the side the target faces, "
            "or give the target's points counter-clockwise as seen from the workspace"))

    trees = [
        {"face_ids": job.face_ids, "loop_tree": job.tree.to_dict(), **job.tree.count()}
        for job in sel.jobs if job.tree is not None
    ]
    timings["total"] = time.perf_counter() - t_start
    stats = _stats(part, occluders, target, sel, wplan, out, trees, decomposition, n_convex, prune_depth,
                   bound, timings)
    stats["target_whole"] = any(sd.whole for sd in sides)
    stats["regions_restored"] = restored
    stats["chunks_here"] = sum(sd.chunks_here for sd in sides)
    stats["split"] = None if split is None else {
        "face": int(split.face.id), "part": all_parts[split.owner].name, "far_fraction": split.far_fraction,
        "far_regions": sides[0].n_convex, "near_regions": sides[1].n_convex,
        "far_selection": sides[0].sel.selection, "near_selection": sides[1].sel.selection}
    report(1.0, "done")
    return Plan(
        part=part,
        target=target,
        workspace=ws,
        occluders=occluders,
        visible_region=out.visible_mesh,
        occluded_region=out.occluded_mesh,
        components=out.components,
        stats=stats,
        warnings=sel.warnings,
        regions=regions + out.regions,
        solids=[p.mesh for p, _ in sel.solids] + out.filled,
        front=front,
        tol=tol,
        trees=trees,
        prune_depth=prune_depth,
        volume_given_up_bound=bound,
        clip=clip,
    )


@dataclass
class _Side:
    """One side of a plan (the whole workspace, or one side of a split's plane): its faces,
    its convex regions (CSG nodes for ``Plan.contains``) and its occluded solid, all inside
    the side's own ``ctx.reach`` (``ctx.front`` grown a little)."""

    sel: _Selection
    wplan: WindowPlan | None
    regions: list[Node]
    n_convex: int
    bound: float
    occluded: manifold3d.Manifold
    #: the side's workspace part (``ctx.front``) as a solid
    front_box: manifold3d.Manifold
    timings: dict[str, float]
    #: the regions were made for the whole target with holes, not per convex piece
    whole: bool = False
    #: chunks of convex regions made in this process while a new pool's workers started
    chunks_here: int = 0


def _plan_side(ctx: PlanContext, parts: list[Part], found: tuple[int, Face, Separator] | None,
               silhouette: bool, decomposition: str, max_regions: int | None, meter: Meter,
               joins: _Joins, progress: ProgressFn, k: int, n: int, seal: float) -> _Side:
    """The faces, convex regions and union of the workspace part ``ctx.front``: through the
    windows of ``found`` when given (``planner.window_regions``), else of every job.
    Progress goes to ``progress`` as side ``k`` of ``n``; ``seal``: the silhouette faces'
    slab (part units, :func:`_select_jobs`)."""
    target, tol, clip, prune_depth = ctx.target, ctx.tol, ctx.clip, ctx.prune_depth

    def report(frac: float, stage: str) -> None:
        # this side's share of the stages before the difference (0.05 .. 0.85 of the plan)
        progress(0.05 + (k + (frac - 0.05) / 0.8) * 0.8 / n if frac >= 0.05 else frac, stage)

    timings: dict[str, float] = {}
    pooled: dict[str, int] = {}
    report(0.0 if k == 0 else 0.05, "faces")
    t0 = time.perf_counter()
    sel = _select_jobs(ctx, parts, silhouette=silhouette and prune_depth is None and found is None,
                       decomposition=decomposition, seal=seal, prisms=prune_depth is None and found is None,
                       check=functools.partial(meter.check, "the face selection"))
    timings["faces"] = time.perf_counter() - t0

    report(0.05, "convex regions")
    t0 = time.perf_counter()
    # a target with holes as a whole (planner.occlusion's HoledTarget): a region per
    # occluder rather than per occluder and target piece
    whole = ctx.holed is not None and prune_depth is None and HOLED
    check = _region_limit(max_regions, len(sel.jobs), 1 if whole else len(target.pieces), meter,
                          "the convex regions")
    # a face whose plane separates the target from the workspace splits the problem into its
    # windows (planner.windows)
    wplan = None if sel.labelled or found is None else window_plan(ctx, parts, sel.jobs, found, check, report)
    if wplan is not None:
        regions: list[Node] = []
        by_piece: dict[int, list[Node]] = {}
        n_convex = sum(r.count() for r in wplan.regions)
        bound = wplan.bound
    else:
        # (not a plate's prisms alone: pieces of one face, of like size, so the first tenth
        # hides no more than the rest; on the 121-hole plate the rounds culled nothing and
        # cost 0.08-0.10 s of 0.58 s)
        prisms_only = all(j.solids for j in sel.jobs)
        first, rest = _first_jobs(sel.jobs, _target_regions(ctx, whole)) \
            if not sel.labelled and CULL and not prisms_only else (sel.jobs, [])
        if sel.labelled and not whole and len(first) * len(target.pieces) >= BEHIND_MIN_JOBS:
            regions, by_piece, n_convex, bound, behind = _regions_front_first(
                ctx, first, check, report, joins.cores, stats=pooled)
            sel.culled += behind
        else:
            regions, by_piece, n_convex, bound = _convex_regions(
                ctx, first, check, report, joins.cores, whole=whole, stats=pooled)
    timings["convex_regions"] = time.perf_counter() - t0

    report(0.65, "union")
    t0 = time.perf_counter()
    union_check = functools.partial(meter.check, "the union")
    front_box = box_manifold(ctx.front, tol)
    # the occluded solid is made in the box the regions are clipped to (PlanContext.reach),
    # a little beyond the workspace's walls and the target plane, and only the difference
    # with the workspace (in _plan) cuts it there: a solid clipped to the workspace itself
    # ends a few ulps off its walls, and the workspace less it keeps films along them
    reach_box = box_manifold(ctx.reach, tol)
    # the solids cut to that box first: cheap (a box), and on the counter it leaves 48,000 of
    # 84,000 triangles to the union
    extra = [s ^ reach_box for _, s in sel.solids]
    # the layer above the target plane that Plan.contains counts as not visible: in every
    # plan's meshes, not only a labelled one's (where it also keeps cells apart), so that
    # plans of one scene by different face sets have the same volumes (a silhouette plan and
    # its front-facing fallback differed by 1.6e-5 of the workspace, the layer, on a narrow
    # target in a wide workspace)
    extra.extend(low_layer(target, ctx.reach, tol, clip))
    later = 0.0  # the later rounds' convex regions: timed as such, not as the union
    if wplan is not None:
        occluded = union([reach_box - wplan.seen, *extra])
        front_node = convex_node(np.zeros((0, 4)), ctx.front, tol)
        assert front_node is not None  # a window plan has viewpoints in front of the target
        regions = [Node("diff", parts=[front_node, *wplan.regions], lo=front_node.lo, hi=front_node.hi)]
    else:
        occluded = _occluded_solid(by_piece, extra, reach_box, target, tol, joins,
                                   lambda f, st: report(0.65 + 0.2 * f, st), on_pool=not sel.labelled,
                                   check=union_check)
        # the other jobs in rounds, each less the jobs whose regions cannot reach what the
        # regions so far leave visible (they lie in the occluded region already); a round
        # twice the last one, and the rest at once when a round culled little
        size = len(first)
        while rest:
            union_check()
            kept = _reaching(ctx, rest, front_box - occluded)
            sel.culled_unreaching += len(rest) - len(kept)
            little = len(kept) > (1 - CULL_GAIN) * len(rest)
            size *= 2
            batch, rest = (kept, []) if little else (kept[:size], kept[size:])
            if not batch:
                break
            t1 = time.perf_counter()
            more, more_by_piece, more_convex, more_bound = _convex_regions(
                ctx, batch, functools.partial(_offset_check, check, n_convex), report, joins.cores,
                whole=whole, stats=pooled)
            later += time.perf_counter() - t1
            regions, n_convex, bound = regions + more, n_convex + more_convex, bound + more_bound
            occluded = _occluded_solid(more_by_piece, [], reach_box, target, tol, joins,
                                       lambda f, st: report(0.65 + 0.2 * f, st), on_pool=True,
                                       start=occluded, check=union_check)
    occluded.volume()  # force evaluation for the timing
    timings["union"] = time.perf_counter() - t0 - later
    timings["convex_regions"] += later
    union_check()
    return _Side(sel=sel, wplan=wplan, regions=regions, n_convex=n_convex, bound=bound, occluded=occluded,
                 front_box=front_box, timings=timings, whole=whole and wplan is None,
                 chunks_here=pooled.get("here", 0))


def _target_regions(ctx: PlanContext, whole: bool) -> int:
    """Convex regions one convex occluding polygon gives: one per convex target piece, or
    with ``whole`` (the target with holes at once, ``planner.occlusion.HoledTarget``) one
    per piece of its outer polygon, hole hull and pocket."""
    if whole and ctx.holed is not None:
        return len(ctx.holed.outer) + sum(1 + len(pockets) for _, pockets in ctx.holed.holes)
    return len(ctx.target.pieces)


def _first_jobs(jobs: list[FaceJob], per_piece: int) -> tuple[list[FaceJob], list[FaceJob]]:
    """The jobs of a large plan split in two: the largest faces (by the diagonal of their
    vertices' bounding box), in their order, whose union is made first, and the rest,
    largest first. The first hold :data:`CULL_FIRST` of the plan's convex regions, at least
    :data:`CULL_MIN`, a job's regions estimated as its convex pieces (one for a loop tree)
    times ``per_piece`` (:func:`_target_regions`). A small plan: all first.

    Counted in regions, not jobs: on ``featuretype.STEP``'s largest recessed face, whole
    (ten holes, 84 regions per occluding polygon), 124 jobs made 10,412 regions, all built
    (11 s) for a viewing region that the largest of them leave empty."""
    weight = np.array([max(1, len(j.pieces) + len(j.solids)) * per_piece for j in jobs])
    total = int(weight.sum())
    if total < 2 * CULL_MIN:
        return jobs, []
    size = [float(np.linalg.norm(np.ptp(job_vertices(j), axis=0))) for j in jobs]
    order = sorted(range(len(jobs)), key=lambda i: (-size[i], i))
    held = np.cumsum(weight[order])
    n_first = min(len(jobs), int(np.searchsorted(held, max(CULL_MIN, int(CULL_FIRST * total)))) + 1)
    first = set(order[:n_first])
    return [j for i, j in enumerate(jobs) if i in first], [jobs[i] for i in order[n_first:]]


def _offset_check(check: Callable[[int], None], offset: int, count: int) -> None:
    """``check(offset + count)``: a later round's count of regions on top of the earlier."""
    check(offset + count)


def _reaching(ctx: PlanContext, jobs: list[FaceJob], visible: manifold3d.Manifold) -> list[FaceJob]:
    """The jobs whose occluded regions may meet ``visible`` (what the regions so far leave
    visible): none when it is empty, else those with a vertex inside the hull ``K`` of a
    component's bounding box (of the whole, past :data:`CULL_COMPONENTS` components) and
    the target's outer polygon. A sight line from a viewpoint in the box to the target lies
    in ``K``, so a face that blocks one meets ``K``; a face with all its vertices beyond one
    plane of ``K`` does not."""
    if visible.is_empty():
        return []
    parts = visible.decompose()
    if len(parts) > CULL_COMPONENTS:
        parts = [visible]
    hulls = []
    for m in parts:
        b = np.asarray(m.bounding_box(), dtype=np.float64)
        corners = np.array([[x, y, z] for x in b[0::3] for y in b[1::3] for z in b[2::3]])
        rows = hull_halfspaces(np.vstack([corners, ctx.target.polygon]))
        if rows is None:
            return jobs
        hulls.append(rows)
    out = []
    for job in jobs:
        v = job_vertices(job)
        if any(not ((v @ rows[:, :3].T - rows[:, 3]) > ctx.tol).all(axis=0).any() for rows in hulls):
            out.append(job)
    return out


@dataclass
class _Selection:
    """The faces a plan evaluates: its jobs, the solids removed whole, and what was chosen."""

    jobs: list[FaceJob] = field(default_factory=list)
    #: parts planned with back-facing or silhouette faces, whose solid is removed whole
    solids: list[tuple[Part, manifold3d.Manifold]] = field(default_factory=list)
    #: part name -> the face set chosen (``select_faces``' keys)
    selection: dict[str, str] = field(default_factory=dict)
    #: some part is represented by its silhouette faces only: the cells must be labelled
    labelled: bool = False
    faces_kept: int = 0
    culled: int = 0
    #: jobs left out because their regions could not reach what the first jobs left visible
    culled_unreaching: int = 0
    warnings: list[str] = field(default_factory=list)

    @classmethod
    def merged(cls, sels: list[_Selection]) -> _Selection:
        """The selections of a plan's sides as one (each part's solid once; a part's rule is
        its last side's)."""
        if len(sels) == 1:
            return sels[0]
        out = cls(labelled=any(s.labelled for s in sels))
        for s in sels:
            out.jobs.extend(s.jobs)
            out.solids.extend(ps for ps in s.solids if all(ps[0] is not q for q, _ in out.solids))
            out.selection.update(s.selection)
            out.faces_kept += s.faces_kept
            out.culled += s.culled
            out.culled_unreaching += s.culled_unreaching
            out.warnings.extend(w for w in s.warnings if w not in out.warnings)
        return out


def _select_jobs(ctx: PlanContext, parts: list[Part], *, silhouette: bool, decomposition: str,
                 seal: float, prisms: bool = False, check: Callable[[], None] | None = None) -> _Selection:
    """For each part, the cheapest of its candidate face sets (``planner.faces.select_faces``;
    the silhouette set only with ``silhouette``) as face jobs, and with ``prisms`` (as
    :data:`PRISMS` says, and with ``decomposition="trees"``) a right prism's convex solids
    (``planner.prisms``, the set ``"prisms"``: a job per solid). Silhouette faces not
    edge-on to the target get a slab ``seal`` (part units) thick around them. ``check``
    (the plan's budget) is called between the sets and every few faces within one."""
    target, tol, clip, prune_depth = ctx.target, ctx.tol, ctx.clip, ctx.prune_depth
    sel = _Selection()
    for owner, p in enumerate(parts):
        if not p.watertight:
            sel.warnings.append(
                f"{p.name}: the mesh is not watertight; its faces are used as open occluding "
                "polygons (no back-face culling)"
            )
        options = select_faces(p, target, tol, clip, silhouette=silhouette, in_plane=CLIP_HEIGHT / PLANE_TOL * tol)
        prism = right_prism(p, tol) if prisms and PRISMS != "never" and decomposition == "trees" else None
        if prism is not None:
            options["prisms"] = list(prism.caps)
            if PRISMS == "always" and prism.pieces is not None:
                options = {"prisms": options["prisms"]}
        needs_solid = [r for r in ("back-facing", "silhouette") if r in options]
        solid = solid_manifold(p.mesh) if needs_solid else None
        if solid is None:
            for r in needs_solid:
                del options[r]  # cannot remove the solid itself: front-facing only
        best = None
        # the silhouette set costs at least its faces' convex pieces (pieces_lower_bound):
        # it goes after a set with fewer faces than that, and is not decomposed when the
        # best cost so far is no more (the 121-hole plate: at least 968 pieces of its 242
        # faces against 576 regions of the back-facing trees)
        order = {rule: len(faces) for rule, faces in options.items()}
        if prism is not None:
            # a prism per convex piece of its cross-sections: at least their bound
            order["prisms"] = prism.pieces_bound()
        if "silhouette" in order:
            others = [n for r, n in order.items() if r != "silhouette"]
            order["silhouette"] = max(order["silhouette"], pieces_lower_bound(
                options["silhouette"], stop=3 * max(others, default=0)))
        # cheapest first; a set with several times more faces than the best cost so far is
        # not worth decomposing (hiding rarely removes more than a few of them)
        for rule, faces in sorted(options.items(), key=lambda kv: order[kv[0]]):
            if best is not None and len(faces) > 3 * best[0][0]:
                continue
            if best is not None and rule in ("silhouette", "prisms") and order[rule] >= best[0][0]:
                continue
            if check is not None:
                check()
            if rule == "silhouette":
                # a thin slab around each face counts as occluded: the occluded and visible
                # cells that the face's region separates can meet along its edges, where the
                # region tapers to nothing, and rounding would join them there
                # (faces edge-on to the target need none: measured on the counter, slabs
                # around them as well cost 4 s more and changed no answer)
                cand = face_jobs(p, faces, target, clip, "pieces", check=check)
                cls = face_classes(p, np.vstack(target.pieces), tol)
                for job in cand:
                    if cls[job.face_ids[0]] != 0:
                        job.grow = seal
                hidden = 0
            elif rule == "prisms":
                assert prism is not None  # the set is offered only with a prism
                if prism.pieces is None:
                    continue  # the caps' partition lost area
                cand = [FaceJob(face_ids=list(prism.face_ids), solids=[c]) for c in prism.pieces]
                hidden = 0
            else:
                cand, hidden = cull_hidden(face_jobs(p, faces, target, clip, decomposition, check=check),
                                           target, tol, prune_depth)
            cost = jobs_cost(cand, prune_depth)
            # on a tie, the rule with less to finish: no solid to remove, no cells to label
            key = (cost, RULE_RANK[rule])
            if best is None or key < best[0]:
                best = (key, rule, cand, hidden, len(faces))
        assert best is not None  # "all" or "front-facing" is always an option
        _, rule, cand, hidden, n_faces = best
        if rule in ("back-facing", "silhouette"):
            sel.solids.append((p, solid))
        if rule == "silhouette":
            sel.labelled = True
        sel.selection[p.name] = rule
        sel.faces_kept += n_faces
        sel.culled += hidden
        for job in cand:
            job.owner = owner
        sel.jobs.extend(cand)
    return sel


def _region_limit(max_regions: int | None, n_jobs: int, n_pieces: int, meter: Meter,
                  stage: str) -> Callable[[int], None]:
    """``check(count)``: raises :class:`PlanError` (``too_complex``) once a plan's running
    count of convex regions exceeds ``max_regions`` (None: no limit), or the plan is past
    its budget (``meter``)."""

    def check(count: int) -> None:
        if max_regions is not None and count > max_regions:
            raise PlanError(
                f"the plan needs more than {max_regions} convex regions "
                f"({n_jobs} occluding faces x {n_pieces} target pieces); "
                "choose a smaller or simpler target (fewer holes), a smaller workspace, "
                "a prune depth, or raise max_regions",
                kind="too_complex",
            )
        meter.check(f"{stage} ({count} convex regions)")

    return check


#: jobs between two budget checks of :func:`_convex_regions` in this process (about 0.1 s
#: on the 400-hole plate)
SEQUENTIAL_CHUNK = 50


def _convex_regions(ctx: PlanContext, jobs: list[FaceJob], check: Callable[[int], None],
                    report: ProgressFn, workers: int = 1, whole: bool = False,
                    stats: dict[str, int] | None = None, owners: dict[int, list[int]] | None = None,
                    only: int | None = None) -> tuple[list[Node], dict[int, list[Node]], int, float]:
    """The occluded region of every job for every convex target piece (and the slabs of
    grown silhouette faces): the regions, the same grouped by target piece index, their
    count of convex leaves, and the pruning bound (cubic part units). With ``whole``, for
    the whole target with holes at once (``planner.occlusion.HoledTarget``), as piece 0.
    With ``workers`` > 1
    and at least :data:`PARALLEL_MIN_JOBS` job-piece pairs the jobs go in chunks to that
    many worker processes (``planner.pool.worker_pool``; :func:`job_regions` is a pure
    function of picklable input), and the regions come back in the same order; while a new
    pool's workers start, this process makes the last chunks (``planner.pool.shared_map``,
    counted in ``stats["here"]``). ``owners``, when given, gets for each piece the index
    into ``jobs`` of each of its regions, in ``by_piece``'s order; ``only``: for that target
    piece alone."""
    target = ctx.target
    regions: list[Node] = []
    by_piece: dict[int, list[Node]] = {}
    n_convex = 0
    bound = 0.0
    pieces: list[int | None] = [None] if whole else list(range(len(target.pieces))) if only is None else [only]
    bounded = target.pieces if only is None else [target.pieces[only]]
    for job in jobs:
        if job.tree is not None:
            bound += sum(pruned_bound(ctx, job.plane, job.tree, piece) for piece in bounded)
    total = max(1, len(jobs) * len(pieces))
    done = 0
    pooled = workers > 1 and total >= PARALLEL_MIN_JOBS and pool.can_start_workers()
    made_here = 0  # convex leaves of this piece made here and not yet counted in n_convex

    def here(per_job: list[list[Node]]) -> None:
        nonlocal made_here
        made_here += sum(node.count() for nodes in per_job for node in nodes)
        check(n_convex + made_here)
        if stats is not None:
            stats["here"] = stats.get("here", 0) + 1

    def waiting() -> None:
        # while a chunk is awaited on the pool: the budget, with the count so far
        check(n_convex + made_here)

    for j in pieces:
        make = functools.partial(job_regions, ctx, j=j)
        made_here = 0
        if not pooled:
            chunks = [jobs[s:s + SEQUENTIAL_CHUNK] for s in range(0, len(jobs), SEQUENTIAL_CHUNK)]
            results: Generator[tuple[Sequence[FaceJob], list[list[Node]]], None, None] = (
                (c, make(c)) for c in chunks)
        else:
            size = max(1, -(-len(jobs) // (CHUNKS_PER_WORKER * workers)))
            # in order: the regions come out as the sequential loop makes them
            results = pool.shared_map(make, jobs, workers, size, SEQUENTIAL_CHUNK, here,
                                      wait=waiting)
        # closed at once when a check raises: the pool's chunks still running are stopped
        with contextlib.closing(results) as chunks_made:
            at = 0  # index into jobs of the chunk's first job
            for chunk, per_job in chunks_made:
                for k, nodes in enumerate(per_job):
                    for node in nodes:
                        regions.append(node)
                        by_piece.setdefault(j or 0, []).append(node)
                        if owners is not None:
                            owners.setdefault(j or 0, []).append(at + k)
                        n_convex += node.count()
                at += len(chunk)
                done += len(chunk)
                check(n_convex)
                report(0.05 + 0.6 * done / total, "convex regions")
    return regions, by_piece, n_convex, bound


def _regions_front_first(ctx: PlanContext, jobs: list[FaceJob], check: Callable[[int], None],
                         report: ProgressFn, workers: int, stats: dict[str, int] | None = None
                         ) -> tuple[list[Node], dict[int, list[Node]], int, float, int]:
    """:func:`_convex_regions` of ``jobs`` (each convex target piece apart), front to back:
    the jobs nearest the target first (by their nearest vertex to its centroid), in rounds
    (:data:`BEHIND_FIRST` of them, then twice the round before), each round less the jobs
    that lie inside a convex region made so far for that target piece, by
    :data:`BEHIND_DEPTH` × the plane tolerance (a grown silhouette face by four times its
    slab's half-side; its slabs, made with the first piece's regions, then lie inside
    too). Returns what :func:`_convex_regions` returns, the regions in the jobs' order, and
    how many jobs were left out for every target piece.

    Exact: the region ``O(B, T) = {b + λ (b − t) : b ∈ B, t ∈ T, λ ≥ 0}`` of a convex
    occluder ``B`` and a convex target piece ``T`` is closed under moving away from any
    target point (for ``p = b + d`` with ``d`` in the cone of ``b − T``, ``p − t = d + (b − t)``
    is in that convex cone too), so an occluder ``A`` inside it has ``O(A, T) ⊂ O(B, T)``:
    the union, the cells and every point test are unchanged. On the counter's whole face
    2825, nine in ten of the 30,423 regions lie inside another, and the containment test of
    the union (``planner.subdivide.without_contained``) found them only after all were made."""
    verts = [job_vertices(j) for j in jobs]
    centre = ctx.target.centroid
    near = np.array([float(np.min(np.linalg.norm(v - centre, axis=1))) for v in verts])
    order = np.argsort(near, kind="stable")
    depth = np.array([max(BEHIND_DEPTH * ctx.tol, 4.0 * j.grow) for j in jobs])
    n_pieces = len(ctx.target.pieces)
    holders: list[list[np.ndarray]] = [[] for _ in range(n_pieces)]  # unit rows per piece
    boxes: list[list[tuple[np.ndarray, np.ndarray]]] = [[] for _ in range(n_pieces)]
    made: dict[int, list[tuple[int, Node]]] = {}
    n_convex, bound, done = 0, 0.0, 0
    held_for = np.zeros(len(jobs), dtype=np.int64)  # the target pieces each job was left out for
    size = max(BEHIND_FIRST_MIN, int(BEHIND_FIRST * len(jobs)))
    while done < len(jobs):
        batch_all = order[done:done + size]
        frac0, share = done / len(jobs), len(batch_all) / len(jobs) / n_pieces
        done += size
        size *= 2
        for j in range(n_pieces):
            batch = batch_all
            if holders[j]:
                held = _inside_any([verts[i] for i in batch], depth[batch], holders[j], boxes[j],
                                   functools.partial(check, n_convex))
                held_for[batch[held]] += 1
                batch = batch[~held]
            if not len(batch):
                continue

            def round_report(f: float, st: str, a: float = frac0 + j * share, w: float = share) -> None:
                report(0.05 + 0.6 * (a + w * (f - 0.05) / 0.6), st)

            owners: dict[int, list[int]] = {}
            _, by_piece, count, b = _convex_regions(
                ctx, [jobs[i] for i in batch], functools.partial(_offset_check, check, n_convex),
                round_report, workers, stats=stats, owners=owners, only=j)
            n_convex, bound = n_convex + count, bound + b
            for node, k in zip(by_piece.get(j, []), owners.get(j, [])):
                made.setdefault(j, []).append((int(batch[k]), node))
                if node.op == "convex" and node.rows is not None and not node.seal:
                    rows = np.asarray(node.rows, dtype=np.float64)
                    holders[j].append(rows / np.linalg.norm(rows[:, :3], axis=1)[:, None])
                    boxes[j].append((np.asarray(node.lo), np.asarray(node.hi)))
    by_piece_all: dict[int, list[Node]] = {}
    regions: list[Node] = []
    for j in sorted(made):
        # in the jobs' order (as without the rounds), each job's nodes in their order
        nodes = [n for _, n in sorted(made[j], key=lambda kn: kn[0])]
        by_piece_all[j] = nodes
        regions.extend(nodes)
    return regions, by_piece_all, n_convex, bound, int(np.count_nonzero(held_for == n_pieces))


def _inside_any(points: list[np.ndarray], depth: np.ndarray, rows: list[np.ndarray],
                boxes: list[tuple[np.ndarray, np.ndarray]], tick: Callable[[], None] | None = None) -> np.ndarray:
    """(n,) bool: which point sets (each (k, 3)) lie inside one of the convex sets given by
    their unit half-spaces ``rows`` (each (q, 4)) and boxes, by at least ``depth`` (n,)
    part units from every plane. ``tick()`` (a plan's budget) is called before each block
    of :data:`INSIDE_BLOCK` holders."""
    n = len(points)
    out = np.zeros(n, dtype=bool)
    if not n or not rows:
        return out
    lo = np.array([p.min(axis=0) for p in points])
    hi = np.array([p.max(axis=0) for p in points])
    every, first, count = point_sets(points)
    h_lo = np.array([b[0] for b in boxes])
    h_hi = np.array([b[1] for b in boxes])
    # the newest holders first (made in the round before: the nearest to these sets), in
    # blocks, each against the sets not yet found inside (a set inside a holder lies inside
    # its box): most sets are found by the first blocks
    for depth_value in np.unique(depth):
        group = np.flatnonzero(depth == depth_value)
        for e in range(len(rows), 0, -INSIDE_BLOCK):
            group = group[~out[group]]
            if not len(group):
                break
            if tick is not None:
                tick()
            hs = np.arange(max(0, e - INSIDE_BLOCK), e)[::-1]
            inbox: np.ndarray = np.asarray(
                ((lo[group][None] >= h_lo[hs, None]) & (hi[group][None] <= h_hi[hs, None])).all(axis=2))
            for k in np.flatnonzero(inbox.any(axis=1)):
                cand = group[inbox[k] & ~out[group]]
                if len(cand):
                    out[cand[sets_inside(every, first, count, cand, rows[hs[k]], -float(depth_value))]] = True
    return out


def job_regions(ctx: PlanContext, jobs: Sequence[FaceJob], j: int | None) -> list[list[Node]]:
    """For each job, its occluded region for the target piece ``ctx.target.pieces[j]``
    (``j=None``: for the whole target with holes) and, for the first piece, the slabs of a
    grown silhouette face (``FaceJob.grow``): the non-empty ones, in that order. A pure
    function of its (picklable) arguments, a unit of work for a worker process."""
    piece = None if j is None else ctx.target.pieces[j]
    out = []
    for job in jobs:
        nodes = [job_region(ctx, job, piece)]
        if job.tree is None and job.grow > 0 and not j:
            nodes.extend(ctx.slab(b, job.grow) for b in job.pieces)
        out.append([n for n in nodes if n is not None])
    return out


@dataclass(frozen=True)
class _Joins:
    """How a plan joins its occluded regions: ``union`` ``"clustered"`` or ``"subdivided"``
    (``planner.subdivide``) and the ``workers`` processes of the latter."""

    union: str = "clustered"
    workers: int | None = None
    #: where the cells of a large union run (``planner.subdivide.subdivided_union``)
    executor: Executor | None = None
    #: fewest regions that go to ``executor``
    fan_out: int = 0

    @property
    def cores(self) -> int:
        """The worker processes a plan's pooled stages use: ``workers``, or every core."""
        return pool.available_cores() if self.workers is None else self.workers


def _occluded_solid(by_piece: dict[int, list[Node]], extra: list[manifold3d.Manifold],
                    box: manifold3d.Manifold, target: Target, tol: float, joins: _Joins,
                    report: ProgressFn, on_pool: bool = True, start: manifold3d.Manifold | None = None,
                    check: Callable[[], None] | None = None) -> manifold3d.Manifold:
    """The occluded region as one solid: the union of every target piece's regions and of
    the ``extra`` solids, all of which lie in ``box`` (``PlanContext.reach``; not clipped to
    the workspace here: ``_plan``'s difference cuts it). Regions inside another convex
    region go first (``planner.subdivide.without_contained``); the silhouette faces' slabs
    left (``Node.seal``) are joined with the ``extra`` solids (with :data:`SEAL_WITH_SOLID`);
    the rest are joined neighbours first (k-means clusters; with at least :data:`PARALLEL_MIN_UNION` of them and
    ``on_pool``, on the worker processes) or cell by cell (``joins``). A plan whose cells
    are not labelled (``on_pool``) joins them in batches clipped to what is left visible
    (:func:`planner.csg.union_shrinking`, with :data:`SHRINK`), on top of ``start`` (the
    occluded region of the rounds before).

    Not on the pool for a plan whose cells are labelled: the groups come back as meshes,
    which manifold3d cleans of degenerate triangles as it reads them
    (``planner.booleans.from_arrays``). That moves the surface by rounding only, but the
    cells are split along the silhouette curves of that surface, and on the counter (face
    2825) it left one cell unsure, so the plan fell back to its front- and back-facing faces
    (22,000 regions, 500 s)."""
    groups = subdivide.without_contained(list(by_piece.values()), tol, check)
    if SEAL_WITH_SOLID and extra and any(n.seal for g in groups for n in g):
        slabs = [n for g in groups for n in g if n.seal]
        groups = [[n for n in g if not n.seal] for g in groups]
        sealed = union([*extra, union_nodes(slabs, target.centroid, check=check)])
        sealed.num_tri()  # evaluated on its own (as measured), not folded into the last batch
        extra = [sealed]
    nodes = [n for g in groups for n in g]
    if joins.executor is not None and len(nodes) >= max(1, joins.fan_out):
        per_piece = [subdivide.subdivided_union(groups, executor=joins.executor, progress=report)]
    elif joins.union == "subdivided":
        per_piece = [subdivide.subdivided_union(groups, workers=joins.workers, progress=report)]
    elif SHRINK and on_pool and (start is not None or sum(n.count() for n in nodes) > csg.SHRINK_FIRST):
        # (a union of one batch is made as before, per target piece); the result holds ``start``
        per_piece, start = [union_shrinking(nodes, start, box, target.centroid, check)], None
    else:
        runner = None
        if (on_pool and PARALLEL_MIN_UNION is not None and joins.cores > 1
                and len(nodes) >= PARALLEL_MIN_UNION and pool.can_start_workers()):
            runner = pool.worker_pool(joins.cores)
        per_piece = [union_nodes(g, target.centroid, runner, check) for g in groups if g]
    occluded = union(per_piece + extra + ([] if start is None else [start]))
    # evaluated while ``per_piece`` still holds the per-piece unions: manifold3d folds a
    # lazy operand that nothing else holds into its parent's batch, which changes the
    # result in the last bits (and the meshes' triangles) against evaluating it on its own
    occluded.volume()
    return occluded


#: most rounds of :func:`_restore_lost`
LOST_ROUNDS = 3


def _restore_lost(visible: manifold3d.Manifold, occluded: manifold3d.Manifold, regions: list[Node],
                  solids: list[trimesh.Trimesh], tol: float, min_vol: float,
                  check: Callable[[], None] | None = None) -> tuple[manifold3d.Manifold, manifold3d.Manifold, int]:
    """``visible`` (the workspace less the union ``occluded`` of ``regions`` and of the
    ``solids`` removed whole) with what the union lost taken out again, and ``occluded``
    with it put in, and how many regions and solids that was: the exact description is
    probed inside every component of ``visible`` larger than ``min_vol`` cubic part units
    (``planner.csg.lost``), and those holding a probe are subtracted again, for at most
    :data:`LOST_ROUNDS` rounds (a round that finds what the one before did, or whose
    subtraction takes out no more than ``min_vol``, ends them, and the latter is undone). A
    region subtracted again takes out nothing that is visible: a union that lost nothing
    comes back as it was. ``check()`` (the plan's budget) is called before each round."""
    restored = 0
    seen: set[int] = set()
    for _ in range(LOST_ROUNDS):
        if check is not None:
            check()
        nodes, which = csg.lost(visible, regions, tol, solids, min_vol)
        found = {id(n) for n in nodes} | {-1 - i for i in which}
        if not found or found <= seen:
            break
        seen |= found
        back = union([n.manifold() for n in nodes]
                     + [m for i in which if (m := solid_manifold(solids[i])) is not None])
        back.num_tri()  # on its own: the batch with the rest is what lost them
        less = visible - back
        if visible.volume() - less.volume() <= min_vol:
            # the regions' meshes meet the viewing region in rounding only: a probe inside a
            # region's half-spaces but outside the hull of its computed vertices (up to 1e-6
            # of the diagonal off where its planes meet at a grazing angle); nothing was lost
            break
        visible, occluded = less, occluded + back
        restored += len(nodes) + len(which)
    return visible, occluded, restored


@dataclass
class _Components:
    """The meshes of a plan: the viewing region and its components, the occluded region,
    the cells labelled occluded (``filled``), and counts for the stats."""

    visible_mesh: trimesh.Trimesh
    occluded_mesh: trimesh.Trimesh
    components: list[Component]
    filled: list[trimesh.Trimesh]
    n_parts: int
    notes: list[str]
    #: convex regions the refinement of unsure cells removed (``planner.cells``)
    regions: list[Node] = field(default_factory=list)
    #: refinement rounds run and faces added
    refinement: dict[str, int] = field(default_factory=dict)


def _components(visible: manifold3d.Manifold, occluded: manifold3d.Manifold,
                front_box: manifold3d.Manifold, labelled: bool, ctx: PlanContext, parts: list[Part],
                min_vol: float, depth: float, report: ProgressFn, meter: Meter) -> _Components:
    """Split the viewing region ``visible`` into components, dropping slivers below
    ``min_vol`` (cubic part units). With ``labelled`` the cells the silhouette faces leave
    are labelled by an exact test against the triangles of ``parts`` (probes ``depth`` part
    units inside each cell) and the occluded ones join the occluded region. ``occluded``
    may reach beyond the workspace ``front_box``; its mesh is clipped to it."""
    filled: list[trimesh.Trimesh] = []
    notes: list[str] = []
    added: list[Node] = []
    refinement = {"rounds": 0, "faces_added": 0}
    if labelled:
        report(0.9, "labelling")
        # cells, not manifold3d's components: an occluded cell can touch a visible one
        # along the solid's silhouette curves, which joins them in one manifold component
        lab = label_refined(ctx, parts, visible, occluded, min_vol, depth, check=meter.check)
        visible, occluded, n_parts = lab.visible, lab.occluded, lab.n_cells
        added, refinement = lab.regions, {"rounds": lab.rounds, "faces_added": lab.faces_added}
        kept, filled = lab.labels.visible, lab.labels.occluded
        for cell, _ in lab.labels.unsure:  # still unsure after refinement: counted occluded
            filled.append(cell)
            notes.append(f"a viewing-region cell of {cell.volume:.4g} cubic units could not be "
                         "labelled with certainty and is counted as occluded")
        kept.sort(key=lambda c: -c.volume)
        components = [Component(index=i, volume=float(c.volume), centroid=np.asarray(c.center_mass), mesh=c)
                      for i, c in enumerate(kept)]
        # the cells' boundaries are meshes, not manifold3d solids: a cell may touch itself at a
        # vertex, which manifold3d refuses
        visible_mesh = concatenate(kept)
    else:
        pieces = visible.decompose()
        n_parts = len(pieces)
        kept_parts = [m for m in pieces if m.volume() > min_vol]
        kept_parts.sort(key=lambda m: -m.volume())
        components = []
        for i, m in enumerate(kept_parts):
            mesh = to_trimesh(m)
            components.append(
                Component(index=i, volume=float(m.volume()), centroid=np.asarray(mesh.center_mass), mesh=mesh)
            )
        if len(kept_parts) != n_parts:
            visible = union(kept_parts)
        visible_mesh = to_trimesh(visible)
    # the occluded cells touch the occluded solid only on its boundary: concatenating them
    # gives the same closed surfaces as a union, without another boolean pass
    occluded_mesh = concatenate([to_trimesh(occluded ^ front_box), *filled])
    return _Components(visible_mesh=visible_mesh, occluded_mesh=occluded_mesh, components=components,
                       filled=filled, n_parts=n_parts, notes=list(notes), regions=added,
                       refinement=refinement)


def _stats(part: Part, occluders: list[Part], target: Target, sel: _Selection, wplan: WindowPlan | None,
           out: _Components, trees: list[dict[str, Any]], decomposition: str, n_convex: int,
           prune_depth: int | None, bound: float, timings: dict[str, float]) -> dict[str, Any]:
    """``plan.stats``: counts, the choices made, and the stages' ``timings`` (s)."""
    return {
        "triangles": int(len(part.mesh.faces)) + sum(int(len(o.mesh.faces)) for o in occluders),
        "faces": len(part.faces) + sum(len(o.faces) for o in occluders),
        "occluding_faces": sel.faces_kept,
        "face_selection": sel.selection,
        "face_jobs": len(sel.jobs),
        "faces_hidden": sel.culled,
        "faces_unreaching": sel.culled_unreaching,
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
        "solids_removed": len(sel.solids),
        "slivers_dropped": out.n_parts - len(out.components) - len(out.filled),
        "components_filled": len(out.filled),
        "cells_uncertain": len(out.notes),
        "cells_refined": dict(out.refinement),
        "silhouette_fallback": 0,  # > 0: cells could not be labelled, planned again without
        "prune_depth": prune_depth,
        "volume_given_up_bound": bound,
        "timings_s": dict(timings),
    }
