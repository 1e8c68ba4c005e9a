"""The cells that silhouette faces leave open, labelled, with the unsure ones refined.

``planner.silhouette`` proves that each cell of ``workspace − Ω`` (``Ω``: the solid and the
occluded regions of its silhouette faces) is wholly visible or wholly occluded, so exact
probes inside a cell label it. That holds for the meshes only where the booleans keep apart
what the argument keeps apart:

* **The workspace's walls and the target plane.** A region clipped to the workspace would
  end on a wall a few ulps off it (its vertices there are intersections of other planes),
  and ``workspace − Ω`` would keep a film, 1e-8 part units thick, between the region's end
  and the wall; the film runs along the wall and joins every cell that reaches it. So the
  regions and the low layer over the target plane (``planner.occlusion.low_layer``) are
  clipped to a box a little larger than the workspace, its walls and the target plane
  moved out (``planner.occlusion.PlanContext.reach``): they cross the walls, and their
  union is cut there only by the difference itself (``planner.region``), never clipped to
  the workspace on the way (a union clipped after one round of faces and joined to the
  next left such films too). A cell then ends on a wall only where the workspace itself
  does. Before, on the counter (``benchmarks/bench_refine.py``, face 169), such a film
  joined a 3,200 mm³ occluded sheet 1–11 mm over the target plane to the visible cell: the
  default probes found it after 7 rounds, other seeds after 15 rounds or never (an unsure
  cell, or the sheet counted visible). Now each of the four seeds tried labels every cell
  at once (0 rounds, one visible volume).
* **Where regions meet only along a curve** (the shadow of a silhouette edge, where a
  region tapers to nothing), rounding can still leave a channel. ``planner.region`` grows
  the silhouette faces' regions by a slab; and a cell whose probes disagree is resolved
  here, not guessed:

  - every probe ``q`` found occluded is blocked by some triangles (found exactly by
    :func:`planner.silhouette.blocking_triangles`); ``q`` lies in ``O(F)`` for each face
    ``F`` holding one, and ``O(F)`` is occluded exactly (every point of it has a sight line
    through ``F``);
  - so removing ``∪ O(F)`` from the viewing region removes occluded points only, and ``Ω``
    only grows, which keeps the cell argument (every boundary point of the occluded region
    still lies in ``Ω``);
  - the cells are split again and the changed ones probed again with fresh probes, up to
    :data:`REFINE_ROUNDS` times. Only faces that block a probe are added, never the whole
    part.

A cell still unsure after that (none in the test sweeps) is counted occluded and reported.
"""

from __future__ import annotations

from collections.abc import Callable
from dataclasses import dataclass

import manifold3d
import numpy as np
import trimesh

from planner.booleans import to_trimesh, union
from planner.csg import Node
from planner.occlusion import PlanContext
from planner.part import Part, face_convex_pieces
from planner.silhouette import PROBES, CellGroups, Labels, TriangleBoxes, blocking_triangles, label_cells

#: rounds of refinement of the cells whose probes disagree
REFINE_ROUNDS = 8
#: probes per changed cell in a refinement round
REFINE_PROBES = 48


@dataclass
class Labelled:
    """The labelled cells (``labels``), the viewing and occluded solids after refinement,
    the convex regions the refinement removed (``regions``, for ``Plan.contains``), the
    number of cells before slivers were dropped, the rounds run and the faces added."""

    labels: Labels
    visible: manifold3d.Manifold
    occluded: manifold3d.Manifold
    regions: list[Node]
    n_cells: int
    rounds: int
    faces_added: int


def label_refined(ctx: PlanContext, parts: list[Part], visible: manifold3d.Manifold,
                  occluded: manifold3d.Manifold, min_vol: float, depth: float,
                  check: Callable[[str], None] | None = None) -> Labelled:
    """Label the cells of the viewing region ``visible`` (a manifold3d solid) by exact
    probes ``depth`` part units inside them, against every triangle of ``parts``; refine
    the unsure ones as the module docstring says. Cells below ``min_vol`` (cubic part
    units) are slivers and dropped. ``check(stage)`` is called before each round (a plan's
    budget, ``planner.budget.Meter.check``)."""
    tris = np.vstack([np.asarray(p.mesh.triangles, dtype=np.float64) for p in parts])
    owner = np.concatenate([np.full(len(p.mesh.faces), k) for k, p in enumerate(parts)])
    tri_face = np.concatenate([p.triangle_face for p in parts])
    boxes = TriangleBoxes.of(tris)
    target = ctx.target
    known: dict[tuple[float, ...], bool] = {}
    # the cells made so far (None: a sliver), by CellGroups.key
    made: dict[tuple[float, ...], trimesh.Trimesh | None] = {}
    added: set[tuple[int, int]] = set()
    regions: list[Node] = []
    rounds = 0
    while True:
        if check is not None:
            check(f"labelling the cells (round {rounds})")
        groups = CellGroups.of(to_trimesh(visible))
        n_cells = len(groups)
        cells: list[trimesh.Trimesh] = []
        keys: list[tuple[float, ...]] = []
        for i in range(n_cells):
            key = groups.key(i)
            if key not in made:  # a cell the last round's boolean left alone is made once
                new = groups.mesh(i)
                with np.errstate(divide="ignore", invalid="ignore"):  # trimesh's mass properties of empty cells
                    made[key] = new if new.volume > min_vol else None
            if (cell := made[key]) is not None:
                cells.append(cell)
                keys.append(key)
        labels = label_cells(cells, tris, target.pieces, target.normal, target.offset, ctx.clip, depth=depth,
                             probes=PROBES if rounds == 0 else REFINE_PROBES, seed=rounds, known=known,
                             keys=keys, boxes=boxes)
        if not labels.unsure or rounds == REFINE_ROUNDS:
            break
        faces: set[tuple[int, int]] = set()
        for _, bad in labels.unsure:
            for q in bad:
                hit = blocking_triangles(q, tris, target.pieces, target.normal, target.offset, ctx.clip,
                                         boxes=boxes)
                faces.update(zip(owner[hit].tolist(), tri_face[hit].tolist()))
        faces -= added
        if not faces:
            break  # nothing new blocks the probes: they lie in the layer over the target
        added |= faces
        nodes: list[Node] = []
        # a target with holes as a whole (planner.occlusion's HoledTarget): a region per face
        # piece rather than per face piece and target piece
        pieces: list[np.ndarray | None] = [None] if ctx.holed is not None else list(target.pieces)
        for k, fid in sorted(faces):
            for b in face_convex_pieces(parts[k], parts[k].faces[fid]):
                nodes.extend(n for n in (ctx.occluded(b, piece) for piece in pieces) if n is not None)
        if nodes:
            more = union([n.manifold() for n in nodes])
            visible = visible - more
            occluded = occluded + more
            regions.extend(nodes)
        rounds += 1
    return Labelled(labels=labels, visible=visible, occluded=occluded, regions=regions, n_cells=n_cells,
                    rounds=rounds, faces_added=len(added))
