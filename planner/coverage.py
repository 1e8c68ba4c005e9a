"""Inspection coverage: the fewest viewpoints that together see every target of a set.

:func:`plan_coverage` takes 2-30 targets (faces or polygons) on one part and:

1. plans each target's viewing region exactly (:func:`planner.region.plan_visibility`);
2. builds the *arrangement* of the regions: the workspace is split, region by region, into
   cells labelled by the set of targets whose regions hold them (each step intersects every
   cell with the new region and subtracts it, manifold3d booleans, and adds what of the new
   region lies in no earlier one). A label that no other label contains is a *maximal set of
   targets seen together* (geometrically);
3. for every maximal label ``S``, searches ``I_S`` (the intersection of the regions of ``S``,
   each connected component) for its most comfortable viewpoint: the point deepest inside
   (largest distance to the component's boundary, workspace faces excluded, as
   :mod:`planner.viewpoints` does), with the camera aimed at the set (:func:`set_aim`) and
   the optical constraints holding for every target of the set (:func:`set_constraints`).
   Every sample is tested exactly (``Plan.contains`` of each target: the CSG of convex
   half-space sets), never by the meshes. When no point of ``I_S`` qualifies, the sets
   ``S - {j}`` are searched in turn (down to single targets), so a target that can be seen
   at all gets a candidate;
4. chooses the fewest candidates covering every target that has one, by an exact set
   cover: a 0/1 integer programme solved with ``scipy.optimize.milp`` (HiGHS), whose status
   is reported; ties go to the more comfortable views (a cost of ``1 + delta`` per view,
   ``delta`` < ``1 / (targets + 1)``, so the count is minimal first);
5. lists the targets no candidate sees, with the reason: nothing of the workspace lies in
   front of them, occluded everywhere, or the constraints that conflict (as
   :class:`planner.viewpoints.Infeasible` names them).

Seeing a set (documented decisions)
-----------------------------------
* A viewpoint ``p`` with pose ``look_at(p, aim, roll)`` *sees* target ``t`` when ``p`` is
  in ``t``'s viewing region and the active optical constraints hold for ``t`` under that
  pose. The constraints are those of :mod:`planner.viewpoints`, with the camera aimed at
  the set instead of at the one target: every vertex inside the image (``fov``; always
  on for a coverage, margin 0 px unless given), resolution, depth of field, and the angle
  between the view direction (target centroid to camera) and each target's normal.
* The aim of a set (:func:`set_aim`) is a single target's centroid (so a one-target view
  is exactly :func:`planner.viewpoints.plan_viewpoints`' pose), and for several targets the
  centre of their vertices' bounding box.
* Standoff: at least each target's diameter from its centroid (``plan_viewpoints``'
  default) and at most the workspace diagonal.
* The search inside a component is sampling (stratified, ``n_samples``) plus a local
  pattern search, deterministic for a ``seed``; feasibility under the optical constraints is
  therefore decided on samples, as in :mod:`planner.viewpoints`. Region membership is
  exact.
* A candidate covers the set it was searched for and every other target that its point
  and pose also see (tested the same way).
"""

from __future__ import annotations

import dataclasses
import math
import time
from dataclasses import dataclass, field
from typing import Any, Callable, Sequence

import manifold3d
import numpy as np
import trimesh
from scipy.optimize import Bounds, LinearConstraint, milp

from planner.camera import Camera, look_at
from planner.errors import PlanError
from planner.io.gltf import ZUP_TO_YUP, _frustum_marker, scene_to_glb, viewpoint_node_matrix
from planner.part import Part
from planner.plan import Plan
from planner.region import plan_visibility
from planner.silhouette import merge_close_vertices
from planner.target import Target
from planner.units import metres_per_unit, unit_mm_of
from planner.viewpoints import ViewConstraints, off_workspace_faces
from planner.winding import winding_number
from planner.workspace import Workspace

__all__ = [
    "Coverage",
    "CoverageView",
    "UnseenTarget",
    "coverage_to_glb",
    "plan_coverage",
    "set_aim",
    "set_constraints",
    "MAX_TARGETS",
]

#: the number of targets a coverage accepts
MIN_TARGETS, MAX_TARGETS = 2, 30
#: cells below this fraction of the workspace volume are slivers of the booleans
CELL_VOLUME = 1e-9
#: cells thinner than this fraction of the workspace diagonal (3 volume / area) are slivers
CELL_THICKNESS = 1e-4
#: most cells the arrangement may have before the plan is refused (``too_complex``)
MAX_CELLS = 5000
#: most target sets searched for a viewpoint
MAX_SEARCHES = 2000

ProgressFn = Callable[[float, str], None]


# ---------------------------------------------------------------------------- results
@dataclass
class CoverageView:
    """A viewpoint of a coverage (a candidate, or one chosen by the set cover).

    Attributes
    ----------
    index : int
        Index among the candidates (``Coverage.candidates``).
    position : (3,) float64
        Camera centre, part units.
    aim : (3,) float64
        Point the optical axis passes through (:func:`set_aim` of ``searched``).
    camera2object : (4, 4) float64
        Pose (OpenCV camera frame: z forward, x right, y down), part units.
    targets : list of int
        Indices (into the targets as given) of every target this view sees.
    searched : list of int
        The set the view was searched for (a subset of ``targets``).
    clearance : float
        Distance (part units) to the boundary of the searched set's region intersection
        (workspace faces excluded).
    constraints : dict
        Per seen target index (as a string), per active constraint:
        ``{"value", "limit", "slack", "satisfied"}`` (units as in :mod:`planner.viewpoints`).
    """

    index: int
    position: np.ndarray
    aim: np.ndarray
    camera2object: np.ndarray
    targets: list[int]
    searched: list[int]
    clearance: float
    constraints: dict[str, dict[str, dict[str, Any]]] = field(default_factory=dict)

    def to_dict(self) -> dict[str, Any]:
        """JSON-serialisable form."""
        return {
            "index": self.index,
            "position": [float(x) for x in self.position],
            "aim": [float(x) for x in self.aim],
            "camera2object": np.asarray(self.camera2object, dtype=np.float64).tolist(),
            "targets": list(self.targets),
            "searched": list(self.searched),
            "clearance": float(self.clearance),
            "constraints": self.constraints,
        }


@dataclass
class UnseenTarget:
    """A target no viewpoint of the coverage sees.

    ``reason`` is ``"not_in_front"`` (no point of the workspace lies in front of the target),
    ``"occluded"`` (its viewing region within the workspace is empty: occluded everywhere),
    ``"standoff"`` (its region lies wholly closer than its diameter, or beyond the workspace
    diagonal) or ``"constraints"`` (the optical constraints conflict with the region);
    ``conflicts`` then lists minimal conflicting sets of names among ``"region"`` and the
    constraint names (size 1 and 2, as :class:`planner.viewpoints.Infeasible`), and
    ``satisfiable_alone`` says per constraint whether some region sample meets it alone.
    """

    target: int
    reason: str
    message: str
    conflicts: list[list[str]] = field(default_factory=list)
    satisfiable_alone: dict[str, bool] = field(default_factory=dict)

    def to_dict(self) -> dict[str, Any]:
        """JSON-serialisable form."""
        return {"target": self.target, "reason": self.reason, "message": self.message,
                "conflicts": self.conflicts, "satisfiable_alone": self.satisfiable_alone}


@dataclass
class Coverage:
    """The result of :func:`plan_coverage`.

    Attributes
    ----------
    targets : list of Target
        As given (indices everywhere refer to this order).
    plans : list of Plan
        One exact viewing region per target.
    candidates : list of CoverageView
        One per maximal set of targets seen together (and per smaller set searched when a
        larger one had no viewpoint).
    views : list of CoverageView
        The chosen views: the fewest candidates covering every coverable target.
    status : str
        The set cover's: ``"optimal"`` (proved by HiGHS), ``"feasible"`` (a cover, not proved
        fewest, e.g. at the time limit), ``"none"`` (no target can be seen).
    solver : dict
        ``name``, ``status`` (scipy's code), ``message``, ``objective``, ``dual_bound``,
        ``mip_gap``, ``time_s``.
    unseen : list of UnseenTarget
    labels : list of list of int
        The arrangement's cell labels (sets of target indices), largest first.
    camera : Camera
    constraints : ViewConstraints
        As applied (``fov`` always on).
    stats : dict
        Counts and timings (s).
    """

    part: Part
    workspace: Workspace
    targets: list[Target]
    plans: list[Plan]
    candidates: list[CoverageView]
    views: list[CoverageView]
    status: str
    solver: dict[str, Any]
    unseen: list[UnseenTarget]
    labels: list[list[int]]
    camera: Camera
    constraints: ViewConstraints
    roll: float
    stats: dict[str, Any]

    def summary(self) -> dict[str, Any]:
        """JSON-serialisable summary (``views`` each with ``position``, ``camera2object`` and
        ``targets``; the status; unseen targets with reasons; candidates; stats)."""
        return {
            "part": {"name": self.part.name, "sha256": self.part.sha256, "units": self.part.units},
            "workspace": self.workspace.to_dict(),
            "targets": [t.to_dict() for t in self.targets],
            "views": [v.to_dict() for v in self.views],
            "status": self.status,
            "solver": dict(self.solver),
            "unseen": [u.to_dict() for u in self.unseen],
            "candidates": [v.to_dict() for v in self.candidates],
            "labels": [list(lb) for lb in self.labels],
            "camera": self.camera.to_dict(),
            "constraints": self.constraints.to_dict(),
            "roll": self.roll,
            "regions": [{"target": i, "volume": p.visible_volume, "components": len(p.components)}
                        for i, p in enumerate(self.plans)],
            "stats": dict(self.stats),
        }


# ---------------------------------------------------------------------------- constraints
def set_aim(targets: Sequence[Target]) -> np.ndarray:
    """(3,) the point a view of ``targets`` aims at: one target's centroid, else the centre
    of the bounding box of all their vertices (part units)."""
    if len(targets) == 1:
        return np.asarray(targets[0].centroid, dtype=np.float64)
    v = np.vstack([np.vstack([t.polygon, *t.holes]) for t in targets])
    return 0.5 * (v.min(axis=0) + v.max(axis=0))


def _plane_axes(t: Target) -> np.ndarray:
    """(3, 2) two unit axes spanning the target's plane."""
    return np.column_stack([t.frame.u, t.frame.v])


def set_constraints(
    targets: Sequence[Target],
    camera: Camera,
    constraints: ViewConstraints,
    positions: np.ndarray,
    aim: np.ndarray,
    roll: float = 0.0,
    unit_mm: float = 1.0,
) -> dict[str, dict[str, Any]]:
    """The optical constraints of :mod:`planner.viewpoints` for several targets under one pose.

    Parameters
    ----------
    targets : sequence of k Target
    camera : Camera
    constraints : ViewConstraints
        The active ones are evaluated.
    positions : (n, 3)
        Camera centres, part units; each pose is ``look_at(position, aim, roll)``.
    aim : (3,)
        Point the optical axis passes through, part units.
    roll : float
        Rotation about the optical axis (rad).
    unit_mm : float
        Length of one part unit in mm (depth of field).

    Returns
    -------
    dict
        Per active constraint name: ``{"value": (n, k) or (n, k, 2), "limit", "slack": (n, k),
        "satisfied": (n, k) bool}``, column ``j`` for ``targets[j]``; the definitions are
        :func:`planner.viewpoints.evaluate_constraints`' (fov: least margin of the
        vertices inside the image, px; resolution: least singular value of the projection
        restricted to the target plane at the vertices and centroid, px per unit; depth of
        field: vertex depths within the lens's near/far limits, mm; max_angle: view
        direction to target normal, degrees).
    """
    P = np.asarray(positions, dtype=np.float64).reshape(-1, 3)
    act = constraints.active
    out: dict[str, dict[str, Any]] = {}
    if not act or len(P) == 0:
        return out
    k = len(targets)
    n = len(P)
    if "max_angle" in act:
        ang = np.zeros((n, k))
        for j, t in enumerate(targets):
            z = P - t.centroid[None]
            cosang = np.clip((z / np.linalg.norm(z, axis=1)[:, None]) @ t.normal, -1.0, 1.0)
            ang[:, j] = np.degrees(np.arccos(cosang))
        assert constraints.max_angle_deg is not None  # active
        lim = float(constraints.max_angle_deg)
        out["max_angle"] = {"value": ang, "limit": lim, "slack": lim - ang, "satisfied": ang <= lim}
    if all(a == "max_angle" for a in act):
        return out
    R = _look_at_rotations(P, aim, roll)  # (n, 3, 3)
    fov = np.zeros((n, k))
    res = np.zeros((n, k))
    dmin = np.zeros((n, k))
    dmax = np.zeros((n, k))
    for j, t in enumerate(targets):
        verts = np.vstack([t.polygon, *t.holes]) if t.holes else t.polygon
        pc = np.einsum("nji,nkj->nki", R, verts[None] - P[:, None, :])  # (n, v, 3) camera coords
        if "fov" in act:
            uv = camera.project(pc.reshape(-1, 3)).reshape(n, -1, 2)
            with np.errstate(invalid="ignore"):
                s = np.minimum.reduce([uv[..., 0] + 0.5, camera.width - 0.5 - uv[..., 0],
                                       uv[..., 1] + 0.5, camera.height - 0.5 - uv[..., 1]])
            fov[:, j] = np.where(np.isfinite(s) & (pc[..., 2] > 0), s, -np.inf).min(axis=1)
        if "resolution" in act:
            pts = np.vstack([verts, t.centroid[None]])
            pcr = np.einsum("nji,nkj->nki", R, pts[None] - P[:, None, :])
            Ec = np.einsum("nji,jk->nik", R, _plane_axes(t))  # (n, 3, 2)
            X, Y, Z = pcr[..., 0], pcr[..., 1], pcr[..., 2]
            J = np.zeros(pcr.shape[:2] + (2, 3))
            with np.errstate(divide="ignore", invalid="ignore"):
                J[..., 0, 0] = camera.fx / Z
                J[..., 0, 2] = -camera.fx * X / Z**2
                J[..., 1, 1] = camera.fy / Z
                J[..., 1, 2] = -camera.fy * Y / Z**2
            J = np.where(np.isfinite(J), J, 0.0)
            sv = np.linalg.svd(np.einsum("npij,njk->npik", J, Ec), compute_uv=False)[..., -1]
            res[:, j] = np.where(Z > 0, sv, 0.0).min(axis=1)
        if "depth_of_field" in act:
            d = pc[..., 2] * unit_mm
            dmin[:, j], dmax[:, j] = d.min(axis=1), d.max(axis=1)
    if "fov" in act:
        assert constraints.fov_margin_px is not None  # active
        m = float(constraints.fov_margin_px)
        out["fov"] = {"value": fov, "limit": m, "slack": fov - m, "satisfied": fov >= m}
    if "resolution" in act:
        assert constraints.min_px_per_unit is not None  # active
        lim = float(constraints.min_px_per_unit)
        out["resolution"] = {"value": res, "limit": lim, "slack": res - lim, "satisfied": res >= lim}
    if "depth_of_field" in act:
        near, far = camera.depth_of_field()
        s = np.minimum(dmin - near, far - dmax)
        out["depth_of_field"] = {"value": np.stack([dmin, dmax], axis=-1), "limit": [near, far],
                                 "slack": s, "satisfied": s >= 0}
    return {name: out[name] for name in act if name in out}


def _look_at_rotations(P: np.ndarray, aim: np.ndarray, roll: float) -> np.ndarray:
    """(n, 3, 3) the rotations of :func:`planner.camera.look_at` (default up hint) from the
    camera centres ``P`` (n, 3) towards ``aim`` (3,), vectorised."""
    z = aim[None] - P
    z /= np.linalg.norm(z, axis=1)[:, None]
    up = np.where((np.abs(z[:, 2]) > 0.999)[:, None], [0.0, 1.0, 0.0], [0.0, 0.0, 1.0])
    up_perp = up - np.einsum("ij,ij->i", up, z)[:, None] * z
    y0 = -up_perp / np.linalg.norm(up_perp, axis=1)[:, None]
    x0 = np.cross(y0, z)
    x0 /= np.linalg.norm(x0, axis=1)[:, None]
    y0 = np.cross(z, x0)
    c, s = math.cos(roll), math.sin(roll)
    return np.stack([c * x0 + s * y0, -s * x0 + c * y0, z], axis=2)


def _all_satisfied(ev: dict[str, dict[str, Any]], n: int) -> np.ndarray:
    """(n,) bool: every constraint holds for every target."""
    ok = np.ones(n, dtype=bool)
    for e in ev.values():
        ok &= np.asarray(e["satisfied"]).all(axis=1)
    return ok


def _report(ev: dict[str, dict[str, Any]], row: int, col: int) -> dict[str, dict[str, Any]]:
    """One target's constraint values at one position (JSON-ready)."""
    out = {}
    for name, e in ev.items():
        out[name] = {"value": np.asarray(e["value"][row, col]).tolist(), "limit": e["limit"],
                     "slack": float(e["slack"][row, col]), "satisfied": bool(e["satisfied"][row, col])}
    return out


# ---------------------------------------------------------------------------- solids
def _mesh_manifold(mesh: trimesh.Trimesh) -> manifold3d.Manifold:
    """A closed mesh (part units) as a manifold3d solid (empty when it has no faces or
    manifold3d refuses it even after merging its vertices)."""
    if len(mesh.faces) == 0:
        return manifold3d.Manifold()
    for m in (mesh, _merged(mesh)):
        solid = manifold3d.Manifold(manifold3d.Mesh64(
            vert_properties=np.array(m.vertices, dtype=np.float64, order="C"),
            tri_verts=np.array(m.faces, dtype=np.uint64, order="C")))
        if solid.status() == manifold3d.Error.NoError and not solid.is_empty():
            return solid
    return manifold3d.Manifold()


def _merged(mesh: trimesh.Trimesh) -> trimesh.Trimesh:
    m = trimesh.Trimesh(np.array(mesh.vertices), np.array(mesh.faces), process=False)
    merge_close_vertices(m)
    return m


def _region_solid(plan: Plan) -> manifold3d.Manifold:
    """The viewing region of a plan as one manifold3d solid (its components' union). A
    component manifold3d refuses (a labelled cell touching itself at a vertex) enters as its
    convex hull: the solids only say where to search, every viewpoint is tested exactly."""
    parts = []
    for c in plan.components:
        m = _mesh_manifold(c.mesh)
        if m.is_empty() and len(c.mesh.vertices) >= 4:
            m = manifold3d.Manifold.hull_points(np.array(c.mesh.vertices, dtype=np.float64, order="C"))
        parts.append(m)
    parts = [p for p in parts if not p.is_empty()]
    if not parts:
        return manifold3d.Manifold()
    return manifold3d.Manifold.batch_boolean(parts, manifold3d.OpType.Add)


def _to_mesh(m: manifold3d.Manifold) -> trimesh.Trimesh:
    mesh = m.to_mesh64()
    v = np.array(mesh.vert_properties, dtype=np.float64)[:, :3]
    f = np.array(mesh.tri_verts, dtype=np.int64)
    return trimesh.Trimesh(v, f, process=False)


def _solid_enough(m: manifold3d.Manifold, min_volume: float, min_thickness: float) -> bool:
    """More than ``min_volume`` and thicker (3 volume / area) than ``min_thickness``."""
    v = m.volume()
    return v > min_volume and 3.0 * v > min_thickness * m.surface_area()


def arrangement(regions: Sequence[manifold3d.Manifold], min_volume: float, min_thickness: float = 0.0,
                max_cells: int = MAX_CELLS) -> list[tuple[frozenset[int], manifold3d.Manifold]]:
    """The cells of the regions' arrangement: ``(label, solid)`` for every non-empty set of
    points lying in exactly the regions ``label`` (indices into ``regions``). Cells below
    ``min_volume`` (cubic part units) or thinner than ``min_thickness`` (part units; 3 x
    volume / surface area, the thickness of a slab) are dropped as slivers: where two regions'
    boundaries coincide (a shared plane, a shared occluder edge) the booleans leave such
    films. Raises :class:`PlanError` (``too_complex``) beyond ``max_cells`` cells."""
    cells: list[tuple[frozenset[int], manifold3d.Manifold]] = []
    seen_union = manifold3d.Manifold()
    for j, R in enumerate(regions):
        if R.is_empty():
            continue
        new: list[tuple[frozenset[int], manifold3d.Manifold]] = []
        rb = np.array(R.bounding_box())
        for label, C in cells:
            cb = np.array(C.bounding_box())
            if np.any(cb[:3] > rb[3:]) or np.any(rb[:3] > cb[3:]):
                new.append((label, C))  # boxes apart: the cell lies outside the region
                continue
            inter = C ^ R
            if not _solid_enough(inter, min_volume, min_thickness):
                new.append((label, C))  # at most a film of the region: the cell stays whole
                continue
            new.append((label | {j}, inter))
            rest = C - R
            if _solid_enough(rest, min_volume, min_thickness):
                new.append((label, rest))
        alone = R - seen_union
        if _solid_enough(alone, min_volume, min_thickness):
            new.append((frozenset({j}), alone))
        seen_union = seen_union + R
        cells = new
        if len(cells) > max_cells:
            raise PlanError(f"the regions' arrangement has more than {max_cells} cells; "
                            "plan fewer targets at once or a smaller workspace", kind="too_complex")
    return cells


def maximal_labels(labels: Sequence[frozenset[int]]) -> list[frozenset[int]]:
    """The labels no other label strictly contains, largest first (then by smallest indices)."""
    uniq = sorted(set(labels), key=lambda s: (-len(s), sorted(s)))
    out: list[frozenset[int]] = []
    for s in uniq:
        if not any(s < t for t in out):
            out.append(s)
    return out


# ---------------------------------------------------------------------------- search
@dataclass
class _Found:
    position: np.ndarray
    clearance: float


@dataclass
class _Miss:
    """Why a set has no viewpoint: no exact region sample (``region_ok`` all False), or the
    per-target constraint results on the region samples."""

    region_samples: int = 0
    standoff_samples: int = 0
    sat: dict[str, np.ndarray] = field(default_factory=dict)  # name -> (m, k) on region samples
    #: proper subsets of the set seen together at some sample (regions), or whose constraints
    #: held together at some sample of all the set's regions
    subsets: set[frozenset[int]] = field(default_factory=set)


class _Searcher:
    """Searches the region intersection of a target set for its most comfortable viewpoint."""

    def __init__(self, plans: Sequence[Plan], camera: Camera, cons: ViewConstraints, roll: float,
                 unit_mm: float, n_samples: int, seed: int, min_volume: float) -> None:
        self.plans = list(plans)
        self.targets = [p.target for p in plans]
        self.camera, self.cons, self.roll, self.unit_mm = camera, cons, roll, unit_mm
        self.n_samples, self.seed, self.min_volume = n_samples, seed, min_volume
        ws = plans[0].workspace
        self.workspace = ws
        self.diag = ws.diagonal

    def standoff(self, S: Sequence[int], Q: np.ndarray) -> np.ndarray:
        """(n, k) bool: point ``Q[i]`` within the standoff of target ``S[c]``."""
        out = np.zeros((len(Q), len(S)), dtype=bool)
        for c, j in enumerate(S):
            t = self.targets[j]
            d = np.linalg.norm(Q - t.centroid, axis=1)
            out[:, c] = (d >= t.size) & (d <= self.diag)
        return out

    def inside(self, S: Sequence[int], Q: np.ndarray) -> np.ndarray:
        """(n,) bool: exactly in every region of ``S`` and within every target's standoff."""
        ok = np.asarray(self.standoff(S, Q).all(axis=1))
        for j in S:
            idx = np.flatnonzero(ok)
            if len(idx) == 0:
                break
            ok[idx] = self.plans[j].contains(Q[idx])
        return ok

    def feasible(self, S: Sequence[int], Q: np.ndarray, aim: np.ndarray) -> np.ndarray:
        """(n,) bool: exactly in the regions of ``S`` and the constraints hold for all of ``S``."""
        ok = self.inside(S, Q)
        idx = np.flatnonzero(ok)
        if len(idx):
            ev = set_constraints([self.targets[j] for j in S], self.camera, self.cons, Q[idx], aim,
                                 self.roll, self.unit_mm)
            ok[idx] = _all_satisfied(ev, len(idx))
        return ok

    def search(self, S: Sequence[int], solid: manifold3d.Manifold) -> _Found | _Miss:
        """The deepest feasible point of ``solid`` (the regions of ``S`` intersected) over its
        components, or what failed."""
        aim = set_aim([self.targets[j] for j in S])
        rng = np.random.default_rng(self.seed)
        best: _Found | None = None
        miss = _Miss()
        comps = [c for c in solid.decompose() if c.volume() > self.min_volume]
        for comp in comps:
            mesh = _to_mesh(comp)
            keep = off_workspace_faces(mesh, self.workspace)
            if not keep.any():
                keep[:] = True
            boundary = trimesh.Trimesh(np.asarray(mesh.vertices), np.asarray(mesh.faces)[keep], process=False)
            lo, hi = np.asarray(mesh.bounds[0]), np.asarray(mesh.bounds[1])
            k = max(2, int(round(self.n_samples ** (1 / 3))))
            g = (np.stack(np.meshgrid(*[np.arange(k)] * 3, indexing="ij"), -1).reshape(-1, 3)
                 + rng.random((k**3, 3))) / k
            P = lo + g * (hi - lo)
            if len(comps) > 1:
                P = P[winding_number(mesh, P) > 0.5]
            member = np.column_stack([self.plans[j].contains(P) for j in S])
            miss.region_samples += int(member.all(axis=1).sum())
            member &= self.standoff(S, P)
            region = member.all(axis=1)
            miss.standoff_samples += int(region.sum())
            Pw = P[region]
            ev = set_constraints([self.targets[j] for j in S], self.camera, self.cons, Pw, aim,
                                 self.roll, self.unit_mm)
            sat = np.ones((len(Pw), len(S)), dtype=bool)
            for name, e in ev.items():
                prev = miss.sat.get(name)
                miss.sat[name] = e["satisfied"] if prev is None else np.vstack([prev, e["satisfied"]])
                sat &= e["satisfied"]
            # the subsets of S seen (exactly) at the samples, and those whose constraints hold
            # at the samples in all of S's regions: where to look when S itself has no view
            for rows in (member, sat):
                for row in np.unique(rows, axis=0) if len(rows) else []:
                    if row.any() and not row.all():
                        miss.subsets.add(frozenset(S[int(c)] for c in np.flatnonzero(row)))
            good = Pw[_all_satisfied(ev, len(Pw))]
            if len(good) == 0:
                continue
            _, clr, _ = trimesh.proximity.closest_point(boundary, good)
            clr = np.asarray(clr, dtype=np.float64)
            j0 = int(np.argmax(clr))
            p, c = good[j0].copy(), float(clr[j0])
            r = 0.25 * float(np.max(hi - lo)) / k
            for _ in range(12):
                cand = p + rng.normal(size=(32, 3)) * r
                okc = self.feasible(S, cand, aim)
                if okc.any():
                    _, cc, _ = trimesh.proximity.closest_point(boundary, cand[okc])
                    cc = np.asarray(cc, dtype=np.float64)
                    i = int(np.argmax(cc))
                    if cc[i] > c:
                        p, c = cand[okc][i].copy(), float(cc[i])
                        continue
                r *= 0.6
            if best is None or c > best.clearance:
                best = _Found(p, c)
        return best if best is not None else miss


def _conflicts(miss: _Miss, col: int) -> tuple[list[list[str]], dict[str, bool]]:
    """Minimal conflicting sets (size 1 and 2) for one target of a one-target search."""
    names = list(miss.sat)
    sat = {n: np.asarray(miss.sat[n])[:, col] for n in names}
    alone = {n: bool(sat[n].any()) for n in names}
    conf: list[list[str]] = [["region", n] for n in names if not alone[n]]
    ok = [n for n in names if alone[n]]
    for a in range(len(ok)):
        for b in range(a + 1, len(ok)):
            if not (sat[ok[a]] & sat[ok[b]]).any():
                conf.append([ok[a], ok[b]])
    if not conf:
        conf = [["region", *names]]
    return conf, alone


def _in_front(target: Target, ws: Workspace) -> bool:
    """Whether some point of the workspace box lies strictly in front of the target plane."""
    corners = np.array([[(ws.hi if (i >> ax) & 1 else ws.lo)[ax] for ax in range(3)] for i in range(8)])
    return bool((corners @ target.normal - target.offset > 1e-9 * ws.diagonal).any())


# ---------------------------------------------------------------------------- set cover
def set_cover(sets: Sequence[Sequence[int]], n_items: int, weights: Sequence[float] | np.ndarray | None = None,
              time_limit: float = 60.0) -> tuple[list[int], dict[str, Any]]:
    """The fewest ``sets`` (each a list of item indices < ``n_items``) covering every item
    some set holds, by 0/1 integer programming (``scipy.optimize.milp``, HiGHS).

    ``weights`` (default all 1) are the columns' costs. Returns the chosen set indices and
    the solver's report (``status`` as in :class:`Coverage`, ``code``, ``message``,
    ``objective``, ``dual_bound``, ``mip_gap``, ``time_s``)."""
    t0 = time.perf_counter()
    coverable = sorted({i for s in sets for i in s})
    info: dict[str, Any] = {"name": "scipy.optimize.milp (HiGHS)", "code": None, "message": "",
                            "objective": 0.0, "dual_bound": 0.0, "mip_gap": 0.0, "time_s": 0.0}
    if not coverable:
        info.update(status="none", message="no target can be seen")
        return [], info
    row = {item: r for r, item in enumerate(coverable)}
    A = np.zeros((len(coverable), len(sets)))
    for c, s in enumerate(sets):
        for i in s:
            A[row[i], c] = 1.0
    w = np.ones(len(sets)) if weights is None else np.asarray(weights, dtype=np.float64)
    res = milp(c=w, constraints=LinearConstraint(A, lb=np.ones(len(coverable)), ub=np.inf),
               integrality=np.ones(len(sets)), bounds=Bounds(0, 1),
               options={"time_limit": float(time_limit), "presolve": True})
    info.update(code=int(res.status), message=str(res.message), time_s=time.perf_counter() - t0)
    if res.x is None:
        raise PlanError(f"the set cover found no solution: {res.message}", kind="cover_failed")
    chosen = [c for c in range(len(sets)) if res.x[c] > 0.5]
    info.update(status="optimal" if res.status == 0 else "feasible", objective=float(res.fun),
                dual_bound=float(getattr(res, "mip_dual_bound", res.fun) or res.fun),
                mip_gap=float(getattr(res, "mip_gap", 0.0) or 0.0))
    return chosen, info


# ---------------------------------------------------------------------------- the plan
def _as_target(part: Part, t: Target | int | np.ndarray | Sequence[Sequence[float]]) -> Target:
    if isinstance(t, Target):
        return t
    if isinstance(t, (int, np.integer)):
        return Target.from_face(part, int(t))
    return Target.from_polygon(np.asarray(t, dtype=np.float64))


def plan_coverage(
    part: Part,
    targets: Sequence[Target | int | np.ndarray],
    workspace: Workspace | None = None,
    occluders: Sequence[Part] = (),
    camera: Camera | None = None,
    constraints: ViewConstraints | dict[str, Any] | None = None,
    roll: float = 0.0,
    seed: int = 0,
    n_samples: int = 1500,
    time_limit: float = 60.0,
    progress: ProgressFn | None = None,
) -> Coverage:
    """The fewest viewpoints that together see every target that can be seen.

    Parameters
    ----------
    part : Part
    targets : sequence of 2-30 Target, face ids (int) or polygons ((n, 3), CCW from the front)
        Indices in the result refer to this order.
    workspace : Workspace, optional
        Default :meth:`Workspace.around`.
    occluders : sequence of Part
        Extra occluders (fixtures).
    camera : Camera, optional
        Default :meth:`Camera.javelin`.
    constraints : ViewConstraints or dict, optional
        Optical constraints; ``fov`` (every target of a view inside its image) is always on,
        with margin 0 px unless given.
    roll : float
        Rotation (rad) about the optical axis of every pose.
    seed, n_samples : int
        The viewpoint search's seed and samples per region component.
    time_limit : float
        Seconds HiGHS may take on the set cover (then the status is ``"feasible"``).
    progress : callable(fraction, stage), optional

    Raises
    ------
    PlanError
        ``bad_targets`` for fewer than 2 or more than 30 targets; ``too_complex`` when the
        arrangement has too many cells; and any error of :func:`plan_visibility`.
    """
    t_start = time.perf_counter()
    report = progress or (lambda frac, stage: None)
    if not MIN_TARGETS <= len(targets) <= MAX_TARGETS:
        raise PlanError(f"a coverage takes {MIN_TARGETS} to {MAX_TARGETS} targets, got {len(targets)}",
                        kind="bad_targets")
    tgts = [_as_target(part, t) for t in targets]
    ws = workspace if workspace is not None else Workspace.around(part)
    cam = camera if camera is not None else Camera.javelin()
    cons = constraints if isinstance(constraints, ViewConstraints) else ViewConstraints.from_dict(constraints)
    if cons.fov_margin_px is None:
        cons = dataclasses.replace(cons, fov_margin_px=0.0)
    unit_mm = cons.unit_mm if cons.unit_mm is not None else unit_mm_of(part.units)
    timings: dict[str, float] = {}

    t0 = time.perf_counter()
    plans = []
    for i, t in enumerate(tgts):
        report(0.6 * i / len(tgts), f"region {i + 1}/{len(tgts)}")
        plans.append(plan_visibility(part, t, workspace=ws, occluders=occluders))
    timings["regions"] = time.perf_counter() - t0

    report(0.6, "arrangement")
    t0 = time.perf_counter()
    min_volume = CELL_VOLUME * ws.volume
    solids = [_region_solid(p) for p in plans]
    cells = arrangement(solids, min_volume, CELL_THICKNESS * ws.diagonal)
    labels = maximal_labels([lb for lb, _ in cells])
    timings["arrangement"] = time.perf_counter() - t0

    report(0.75, "viewpoints")
    t0 = time.perf_counter()
    searcher = _Searcher(plans, cam, cons, roll, unit_mm, n_samples, seed, min_volume)
    candidates: list[CoverageView] = []
    misses: dict[int, _Miss] = {}
    tried: set[frozenset[int]] = set()
    # every target with a region is searched on its own unless a larger set's view sees it
    queue: list[frozenset[int]] = list(labels) + [frozenset({j}) for j, r in enumerate(solids) if not r.is_empty()]
    searches = 0
    while queue:
        queue.sort(key=lambda s: (-len(s), sorted(s)))
        S = queue.pop(0)
        if S in tried or any(S <= frozenset(c.targets) for c in candidates):
            continue
        tried.add(S)
        searches += 1
        if searches > MAX_SEARCHES:
            raise PlanError(f"more than {MAX_SEARCHES} target sets to search; plan fewer targets at once",
                            kind="too_complex")
        order = sorted(S)
        solid = manifold3d.Manifold.batch_boolean([solids[j] for j in order], manifold3d.OpType.Intersect) \
            if len(order) > 1 else solids[order[0]]
        found = searcher.search(order, solid)
        if isinstance(found, _Found):
            candidates.append(_candidate(len(candidates), found, order, searcher))
        else:
            if len(order) == 1:
                misses[order[0]] = found
            sub = maximal_labels([u for u in found.subsets if u < S])
            queue.extend(sub if sub else [S - {j} for j in order if len(S) > 1])
    timings["viewpoints"] = time.perf_counter() - t0

    report(0.9, "set cover")
    t0 = time.perf_counter()
    clr = np.array([c.clearance for c in candidates]) if candidates else np.zeros(0)
    top = float(clr.max()) if len(clr) and clr.max() > 0 else 1.0
    delta = 1.0 / (len(tgts) + 2)
    weights = 1.0 + delta * (1.0 - np.clip(clr / top, 0.0, 1.0))
    chosen, solver = set_cover([c.targets for c in candidates], len(tgts), weights, time_limit)
    solver["views"] = len(chosen)
    timings["set_cover"] = time.perf_counter() - t0

    covered = {i for c in chosen for i in candidates[c].targets}
    unseen = [_unseen(i, plans[i], ws, misses.get(i)) for i in range(len(tgts)) if i not in covered]
    timings["total"] = time.perf_counter() - t_start
    stats = {"targets": len(tgts), "cells": len(cells), "maximal_labels": len(labels),
             "sets_searched": searches, "candidates": len(candidates), "views": len(chosen),
             "timings_s": timings}
    report(1.0, "done")
    return Coverage(part=part, workspace=ws, targets=tgts, plans=plans, candidates=candidates,
                    views=[candidates[c] for c in chosen], status=solver["status"], solver=solver,
                    unseen=unseen, labels=[sorted(lb) for lb, _ in sorted(cells, key=lambda c: (-len(c[0]), sorted(c[0])))],
                    camera=cam, constraints=cons, roll=roll, stats=stats)


def _candidate(index: int, found: _Found, S: list[int], searcher: _Searcher) -> CoverageView:
    """The view at a found point: every target it sees (the set searched, and any other)."""
    aim = set_aim([searcher.targets[j] for j in S])
    p = found.position
    seen = [j for j in range(len(searcher.targets)) if j in S or searcher.feasible([j], p[None], aim)[0]]
    ev = set_constraints([searcher.targets[j] for j in seen], searcher.camera, searcher.cons, p[None], aim,
                         searcher.roll, searcher.unit_mm)
    return CoverageView(index=index, position=p.copy(), aim=aim, camera2object=look_at(p, aim, searcher.roll),
                        targets=seen, searched=list(S), clearance=found.clearance,
                        constraints={str(j): _report(ev, 0, c) for c, j in enumerate(seen)})


def _unseen(i: int, plan: Plan, ws: Workspace, miss: _Miss | None) -> UnseenTarget:
    """Why target ``i`` has no view."""
    if not _in_front(plan.target, ws):
        return UnseenTarget(i, "not_in_front", f"target {i}: no point of the workspace lies in front of it")
    if not plan.components:
        return UnseenTarget(i, "occluded", f"target {i}: occluded everywhere: its viewing region within "
                            "the workspace is empty")
    if miss is None or miss.region_samples == 0:
        return UnseenTarget(i, "occluded", f"target {i}: its viewing region is thinner than the search "
                            "can sample (no exact region sample)", [["region"]])
    if miss.standoff_samples == 0:
        return UnseenTarget(i, "standoff", f"target {i}: its viewing region lies closer than the target's "
                            "diameter or beyond the workspace diagonal", [["region", "standoff"]])
    conf, alone = _conflicts(miss, 0)
    return UnseenTarget(i, "constraints", f"target {i}: no sampled viewpoint of its region satisfies the "
                        "constraints; conflicting: " + "; ".join(" + ".join(c) for c in conf), conf, alone)


# ---------------------------------------------------------------------------- GLB
def coverage_to_glb(cov: Coverage, regions: bool = True) -> bytes:
    """The coverage as GLB (metres, Y up): the part, each target (``target_<i>``), each
    target's viewing region (``region_<i>``, translucent, with ``regions``) and each chosen
    view as a frustum marker node named ``view_<k>:t<i>+t<j>...`` (the targets it sees);
    the scene's ``extras`` hold the summary and, under ``views``, each view's pose and
    targets."""
    meshes: dict[str, trimesh.Trimesh] = {"part": cov.part.mesh}
    scale, _ = metres_per_unit(cov.part.units)
    to_gltf = ZUP_TO_YUP @ np.diag([scale, scale, scale, 1.0])
    markers: list[tuple[str, trimesh.Trimesh, str, np.ndarray]] = []
    # targets and regions as nodes of their own, in glTF units, with the plan's materials
    named = [(f"target_{i}", t.mesh(), "target") for i, t in enumerate(cov.targets)]
    if regions:
        named += [(f"region_{i}", p.visible_region, "visible_region") for i, p in enumerate(cov.plans)]
    for name, mesh, material in named:
        if len(mesh.faces):
            m = trimesh.Trimesh(np.asarray(mesh.vertices), np.asarray(mesh.faces), process=False)
            m.apply_transform(to_gltf)
            markers.append((name, m, material, np.eye(4)))
    marker = _frustum_marker(0.03 * float(cov.workspace.diagonal) * scale)
    items = []
    for k, v in enumerate(cov.views):
        name = f"view_{k}:" + "+".join(f"t{j}" for j in v.targets)
        markers.append((name, marker, "target", viewpoint_node_matrix(v.camera2object, cov.part.units)))
        items.append({"node": name, "view": k, "targets": list(v.targets),
                      "camera2object": np.asarray(v.camera2object).tolist()})
    extras = {"visplan_coverage": cov.summary(),
              "views": {"node_axes": "glTF camera: -z along the optical axis, +y image up", "items": items}}
    return scene_to_glb(meshes, units=cov.part.units, extras=extras, markers=markers)
