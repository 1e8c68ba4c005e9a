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
import trimesh

from planner.convex import box_halfspaces, occluded_halfspaces, polytope_vertices
from planner.errors import PlanError, WorkspaceError
from planner.part import Part
from planner.polygon import merge_convex, plane_frame
from planner.target import Target

ProgressFn = Callable[[float, str], None]

#: relative size (× workspace diagonal) of the plane-side tolerance
PLANE_TOL = 1e-9
#: relative height (× workspace diagonal) above the target plane where occluders are clipped
CLIP_HEIGHT = 1e-7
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
    pieces: list[np.ndarray] = field(repr=False, default_factory=list)
    piece_bounds: tuple[np.ndarray, np.ndarray] = field(repr=False, default=None)  # type: ignore[assignment]
    front: np.ndarray = field(repr=False, default=None)  # type: ignore[assignment]
    tol: float = 0.0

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

        Evaluated on the exact half-space description of the regions (no mesh ray tests),
        so points far from the boundary are always classified right. Within ``tol`` (1e-9
        × the workspace diagonal) of the boundary a point counts as outside, so the answer
        errs on the conservative side.
        """
        p = np.asarray(points, dtype=np.float64).reshape(-1, 3)
        inside = (p @ self.front[:, :3].T - self.front[:, 3] <= -self.tol).all(axis=1)
        if not self.pieces:
            return inside
        lo, hi = self.piece_bounds
        rows = np.vstack(self.pieces)
        starts = np.cumsum([0] + [len(r) for r in self.pieces[:-1]])
        idx = np.flatnonzero(inside)
        for chunk in np.array_split(idx, max(1, len(idx) // 256)):
            if len(chunk) == 0:
                continue
            q = p[chunk]
            # only pieces whose bounding box holds a point can hold it
            near = ((q[:, None, :] >= lo[None] - self.tol) & (q[:, None, :] <= hi[None] + self.tol)).all(axis=2)
            cand = np.flatnonzero(near.any(axis=0))
            if len(cand) == 0:
                continue
            sub = [rows[starts[c] : starts[c] + len(self.pieces[c])] for c in cand]
            r = np.vstack(sub)
            s = np.cumsum([0] + [len(x) for x in sub[:-1]])
            worst = np.maximum.reduceat(q @ r[:, :3].T - r[:, 3], s, axis=1)  # (k, pieces)
            blocked = ((worst <= self.tol) & near[:, cand]).any(axis=1)
            inside[chunk[blocked]] = False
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
        }


def occluder_pieces(part: Part, target: Target, tol: float, clip: float) -> tuple[list[np.ndarray], int]:
    """Convex pieces (each (k, 3)) of the faces of ``part`` that can block the target.

    A face is kept when part of it lies more than ``clip`` in front of the target plane
    and, for a closed solid, when its outward normal points toward some target vertex
    (a blocked sight line must enter the solid through such a face).
    Returns the pieces and the number of faces kept.
    """
    v = np.asarray(part.mesh.vertices)
    f = np.asarray(part.mesh.faces)
    tv = np.vstack(target.pieces)
    closed = part.watertight
    pieces: list[np.ndarray] = []
    kept = 0
    heights = v @ target.normal - target.offset
    for face in part.faces:
        tri = f[face.triangles]
        if heights[tri].max() <= clip:
            continue
        if closed and ((tv - face.centroid) @ face.normal).max() <= tol:
            continue
        kept += 1
        if len(tri) == 1:
            pieces.append(v[tri[0]])
            continue
        frame = plane_frame(face.normal, face.centroid)
        used, local = np.unique(tri, return_inverse=True)
        pts2d = frame.to_2d(v[used])
        local = local.reshape(-1, 3)
        p = pts2d[local]
        ccw = ((p[:, 1, 0] - p[:, 0, 0]) * (p[:, 2, 1] - p[:, 0, 1])
               - (p[:, 1, 1] - p[:, 0, 1]) * (p[:, 2, 0] - p[:, 0, 0])) > 0
        local[~ccw] = local[~ccw][:, ::-1]
        for cyc in merge_convex(pts2d, local):
            pieces.append(v[used[cyc]])
    return pieces, kept


def _manifold_hull(vertices: np.ndarray) -> manifold3d.Manifold:
    return manifold3d.Manifold.hull_points(np.ascontiguousarray(vertices, dtype=np.float64))


def _to_trimesh(m: manifold3d.Manifold) -> trimesh.Trimesh:
    mesh = m.to_mesh64()
    v = np.asarray(mesh.vert_properties, dtype=np.float64)[:, :3]
    f = np.asarray(mesh.tri_verts, dtype=np.int64)
    if len(f) == 0:
        return trimesh.Trimesh(np.zeros((0, 3)), np.zeros((0, 3), dtype=np.int64), process=False)
    return trimesh.Trimesh(v, f, process=False)


def _union(parts: list[manifold3d.Manifold]) -> manifold3d.Manifold:
    if not parts:
        return manifold3d.Manifold()
    return manifold3d.Manifold.batch_boolean(parts, manifold3d.OpType.Add)


def _box_manifold(rows: np.ndarray, tol: float) -> manifold3d.Manifold:
    verts = polytope_vertices(rows, tol)
    if verts is None:
        return manifold3d.Manifold()
    return _manifold_hull(verts)


def plan_visibility(
    part: Part,
    target: Target,
    workspace: Workspace | None = None,
    occluders: Sequence[Part] | Iterable[Part] = (),
    prune_depth: int | None = None,
    progress: ProgressFn | None = None,
    max_regions: int = DEFAULT_MAX_REGIONS,
) -> Plan:
    """Compute the exact viewing region of ``target`` among the faces of ``part`` and of any
    extra ``occluders`` (fixtures), within ``workspace`` (default: :meth:`Workspace.around`).

    ``prune_depth`` is accepted for API stability; pruning comes with the decomposition
    trees and is not applied yet (the plan is exact).
    ``progress(fraction, stage)`` is called as the stages advance.

    Raises :class:`PlanError` (kind ``too_complex``) when more than ``max_regions`` convex
    occluded regions would have to be unioned.
    """
    t_start = time.perf_counter()
    report = progress or (lambda frac, stage: None)
    ws = workspace if workspace is not None else Workspace.around(part)
    occluders = list(occluders)
    diag = ws.diagonal
    tol = PLANE_TOL * diag
    clip = CLIP_HEIGHT * diag
    warnings: list[str] = []
    for p in [part, *occluders]:
        if not p.watertight:
            warnings.append(
                f"{p.name}: the mesh is not watertight; its faces are used as open occluding "
                "polygons (no back-face culling)"
            )
    if prune_depth is not None:
        warnings.append("prune_depth is not applied yet: the plan is exact")

    report(0.0, "faces")
    t0 = time.perf_counter()
    pieces: list[np.ndarray] = []
    faces_kept = 0
    for p in [part, *occluders]:
        pc, kept = occluder_pieces(p, target, tol, clip)
        pieces.extend(pc)
        faces_kept += kept
    t_faces = time.perf_counter() - t0

    front = np.vstack([box_halfspaces(ws.lo, ws.hi), np.concatenate([-target.normal, [-target.offset]])])
    report(0.05, "convex regions")
    t0 = time.perf_counter()
    regions: list[np.ndarray] = []
    region_vertices: list[np.ndarray] = []
    hulls: dict[int, list[manifold3d.Manifold]] = {}
    total = max(1, len(pieces) * len(target.pieces))
    done = 0
    for b in pieces:
        for j, t in enumerate(target.pieces):
            done += 1
            rows = occluded_halfspaces(b, t, target.normal, tol=tol, clip=clip)
            if rows is None:
                continue
            rows = np.vstack([rows, front])
            verts = polytope_vertices(rows, tol)
            if verts is None:
                continue
            regions.append(rows)
            region_vertices.append(verts)
            if len(regions) > max_regions:
                raise PlanError(
                    f"the plan needs more than {max_regions} convex occluded regions "
                    f"({len(pieces)} occluder pieces x {len(target.pieces)} target pieces); "
                    "choose a smaller or simpler target (fewer holes), a smaller workspace, "
                    "or raise max_regions",
                    kind="too_complex",
                )
            hulls.setdefault(j, []).append(_manifold_hull(verts))
            if done % 200 == 0:
                report(0.05 + 0.6 * done / total, "convex regions")
    t_convex = time.perf_counter() - t0

    report(0.65, "union")
    t0 = time.perf_counter()
    # union per target piece first: those regions share their apex side and overlap in
    # simple ways, which halves the time of one flat union on real parts
    per_piece = [manifold3d.Manifold.batch_boolean(h, manifold3d.OpType.Add) for h in hulls.values()]
    occluded = _union(per_piece)
    front_box = _box_manifold(front, tol)
    occluded = occluded ^ front_box  # intersection, to keep it inside the workspace
    occluded.volume()  # force evaluation for the timing
    t_union = time.perf_counter() - t0

    report(0.85, "difference")
    t0 = time.perf_counter()
    visible = front_box - occluded
    parts = visible.decompose()
    min_vol = SLIVER_VOLUME * ws.volume
    kept_parts = [m for m in parts if m.volume() > min_vol]
    kept_parts.sort(key=lambda m: -m.volume())
    components = []
    for i, m in enumerate(kept_parts):
        mesh = _to_trimesh(m)
        components.append(
            Component(index=i, volume=float(m.volume()), centroid=np.asarray(mesh.center_mass), mesh=mesh)
        )
    if len(kept_parts) != len(parts):
        visible = manifold3d.Manifold.batch_boolean(kept_parts, manifold3d.OpType.Add) if kept_parts else manifold3d.Manifold()
    visible_mesh = _to_trimesh(visible)
    occluded_mesh = _to_trimesh(occluded)
    t_diff = time.perf_counter() - t0

    stats = {
        "triangles": int(len(part.mesh.faces)) + sum(int(len(o.mesh.faces)) for o in occluders),
        "faces": len(part.faces) + sum(len(o.faces) for o in occluders),
        "occluding_faces": faces_kept,
        "occluder_pieces": len(pieces),
        "target_pieces": len(target.pieces),
        "convex_regions": len(regions),
        "slivers_dropped": len(parts) - len(kept_parts),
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
        pieces=regions,
        front=front,
        piece_bounds=(
            np.array([v.min(axis=0) for v in region_vertices]).reshape(-1, 3),
            np.array([v.max(axis=0) for v in region_vertices]).reshape(-1, 3),
        ),
        tol=tol,
    )
