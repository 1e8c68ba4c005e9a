"""Candidate viewpoints in a viewing region: comfortable and critical views, optical constraints.

For every component of ``plan.components`` (one window the target is seen through):

* a **comfortable** viewpoint: the point of the component, within the allowed standoff
  from the target centre, satisfying the optical constraints and with the camera's body
  clear of the part, with the largest *clearance* (see below);
* a **critical** viewpoint: a point on the occlusion boundary, where an occluder just clears
  the target (the seed's viewpoints C and D), found by bisection on ``plan.contains`` from a
  well-cleared point towards its nearest boundary point, and kept on the inner side (within
  about ``plan.tol`` = 1e-9 x the workspace diagonal).

Decisions (documented)
----------------------
* *Clearance* is the smaller of two distances (part units): from the camera centre to the
  component's boundary (its whole mesh, the faces on the workspace box included, so the
  comfortable viewpoint keeps away from the workspace's faces too), and, when the camera
  has a body (:attr:`planner.camera.Camera.body`), from the body posed at the view's
  ``camera2object`` to the part and occluders (``body_clearance``). The critical views'
  bisection and the bounding feature use the *occlusion boundary*: the component mesh's
  triangles that do not lie on a face of the workspace box (a workspace face is where the
  camera may go, not an occlusion).
* *Camera body*: a viewpoint whose body (box, lens and attached solids, metres, scaled to
  part units with ``constraints.unit_mm`` or the part's units) would meet the part or an
  occluder is not offered. The check is python-fcl's distance between the exact box and
  cylinder primitives and the part's triangle BVH, plus a winding-number test for a body
  wholly inside (:class:`BodyCheck`); it is not a sampled test. The comfortable search takes
  the best sample (and pattern-search step) whose body is clear; a critical candidate whose
  body would collide is passed over for the next start, and when none is left the critical
  view is reported in ``infeasible`` with ``"camera_body"`` in its conflict (likewise the
  comfortable one, with the constraints the body conflicts with). A camera without a body
  is not checked (the behaviour before the body existed).
* The search is sampling plus a local pattern search (deterministic for a given ``seed``):
  ``n_samples`` quasi-uniform points in the component's bounding box clipped to the
  standoff box, kept when ``plan.contains`` holds, when they are in that component (a
  float64 generalised winding number on its watertight mesh), within the standoff shell
  and satisfying every given constraint. Feasibility is therefore decided on samples: a
  constraint set whose feasible part of a component is much thinner than the sample
  spacing can be reported infeasible.
* The *bounding feature* of a viewpoint is the occluding part face that blocks the target
  just beyond the viewpoint's nearest occlusion boundary (the critical viewpoint's own
  boundary): float64 segments from a point a small step outside to dense target samples
  are cast against the part's triangles (and those of ``plan.occluders``); the face
  hit most often is reported.
* The camera pose comes from :func:`planner.camera.look_at` (OpenCV convention, z forward
  through the target centroid, x right, y down; ``roll`` about the optical axis).

Optical constraints (:class:`ViewConstraints`) are evaluated for the pose of a point
(look-at the target centroid with the given roll):

* ``fov_margin_px``: every target vertex projects inside the image, at least this far from
  its edge (pixels);
* ``min_px_per_unit``: the projection of the target plane has at least this many pixels per
  unit length in every direction at every target vertex and at the centroid (smallest
  singular value of the ideal pinhole's Jacobian restricted to the target plane; distortion
  ignored);
* ``depth_of_field``: every target vertex's depth along the optical axis is within the
  camera's thin-lens near/far limits (:meth:`Camera.depth_of_field`; scene units converted
  with ``unit_mm``, from the part's units when known);
* ``max_angle_deg``: the angle between the view direction (target centre to camera) and the
  target normal is at most this.
"""

from __future__ import annotations

import math
from dataclasses import dataclass
from typing import Any, Sequence

import fcl
import numpy as np
import trimesh

from planner.camera import Camera, CameraBody, look_at
from planner.errors import VisplanError
from planner.plan import Component, Plan
from planner.units import unit_mm_of
from planner.winding import winding_number

__all__ = [
    "ViewConstraints",
    "Viewpoint",
    "Infeasible",
    "ViewpointList",
    "ViewpointError",
    "plan_viewpoints",
    "evaluate_constraints",
    "unit_mm_of",
    "BodyCheck",
    "CONSTRAINT_NAMES",
]

CONSTRAINT_NAMES = ("fov", "resolution", "depth_of_field", "max_angle")

class ViewpointError(VisplanError):
    """No viewpoint satisfies the constraints (``kind="no_viewpoint"``), or bad constraint
    parameters (``kind="bad_constraints"``).

    Attributes
    ----------
    infeasible : list of Infeasible
        Per component (and kind), the constraints that conflict.
    """

    kind = "no_viewpoint"

    def __init__(self, message: str, *, kind: str | None = None,
                 infeasible: Sequence["Infeasible"] = ()) -> None:
        super().__init__(message, kind=kind)
        self.infeasible = list(infeasible)


@dataclass(frozen=True)
class ViewConstraints:
    """Optical constraints on a viewpoint; each ``None``/``False`` is off.

    Attributes
    ----------
    fov_margin_px : float or None
        Whole target inside the image with this margin (px).
    min_px_per_unit : float or None
        Resolution: at least this many pixels per scene unit over the target.
    depth_of_field : bool
        Target within the lens's near/far limits of acceptable focus.
    max_angle_deg : float or None
        Maximum angle (degrees) between the view direction and the target normal.
    unit_mm : float or None
        Length of one scene unit in mm for the depth of field; default from the part's units.
    """

    fov_margin_px: float | None = None
    min_px_per_unit: float | None = None
    depth_of_field: bool = False
    max_angle_deg: float | None = None
    unit_mm: float | None = None

    def __post_init__(self) -> None:
        for nm in ("fov_margin_px", "min_px_per_unit", "max_angle_deg", "unit_mm"):
            v = getattr(self, nm)
            if v is not None and not (math.isfinite(float(v)) and float(v) >= 0):
                raise ViewpointError(f"{nm} must be a non-negative number, got {v!r}", kind="bad_constraints")
        if self.max_angle_deg is not None and not 0 <= self.max_angle_deg <= 90:
            raise ViewpointError("max_angle_deg must be within [0, 90]", kind="bad_constraints")
        if self.unit_mm is not None and self.unit_mm <= 0:
            raise ViewpointError("unit_mm must be positive", kind="bad_constraints")

    @property
    def active(self) -> list[str]:
        """Names of the constraints that are on, in :data:`CONSTRAINT_NAMES` order."""
        on = {"fov": self.fov_margin_px is not None, "resolution": self.min_px_per_unit is not None,
              "depth_of_field": bool(self.depth_of_field), "max_angle": self.max_angle_deg is not None}
        return [n for n in CONSTRAINT_NAMES if on[n]]

    def to_dict(self) -> dict[str, Any]:
        """JSON-serialisable form; :meth:`from_dict` reads it back."""
        return {"fov_margin_px": self.fov_margin_px, "min_px_per_unit": self.min_px_per_unit,
                "depth_of_field": self.depth_of_field, "max_angle_deg": self.max_angle_deg,
                "unit_mm": self.unit_mm}

    @classmethod
    def from_dict(cls, d: dict[str, Any] | None) -> "ViewConstraints":
        """From a dict with the keys of :meth:`to_dict` (all optional)."""
        if d is None:
            return cls()
        if not isinstance(d, dict):
            raise ViewpointError("constraints must be a JSON object", kind="bad_constraints")
        unknown = set(d) - {"fov_margin_px", "min_px_per_unit", "depth_of_field", "max_angle_deg", "unit_mm"}
        if unknown:
            raise ViewpointError(f"unknown constraint keys: {sorted(unknown)}", kind="bad_constraints")
        return cls(**d)


@dataclass
class Viewpoint:
    """A candidate camera placement.

    Attributes
    ----------
    id : str
        ``"c{component}-{kind}"``.
    kind : str
        ``"comfortable"`` or ``"critical"``.
    component : int
        Index into ``plan.components``.
    position : (3,) float64
        Camera centre, part units.
    clearance : float
        Part units: the smaller of the distance to the component's boundary (the mesh of
        ``plan.components[component]``; about 0 for a critical viewpoint) and, with a camera
        body, ``body_clearance``.
    bounding_feature : dict or None
        ``{"part": "part" | "occluder<k>", "face_id": int}``: the occluding face that blocks
        the target just beyond the nearest boundary; ``None`` if none was found.
    camera2object : (4, 4) float64
        Pose (OpenCV camera frame), optical axis through the target centroid.
    bounded_by : list of str
        What limits the viewpoint: ``"occlusion"``, ``"standoff_min"``, ``"standoff_max"``
        and/or constraint names whose slack is (nearly) used up.
    constraints : dict
        Per active constraint: ``{"value", "limit", "slack", "satisfied"}``.
    distance : float
        Distance from the target centroid, part units.
    exit_direction : (3,) float64 or None
        Unit direction out of the region at the nearest boundary (for a critical viewpoint:
        the bisection direction; a point a small step along it is occluded).
    body_clearance : float or None
        Distance (part units) from the camera's body and lens, posed at ``camera2object``,
        to the part and occluders (:class:`BodyCheck`); None when the camera has no body.
    """

    id: str
    kind: str
    component: int
    position: np.ndarray
    clearance: float
    bounding_feature: dict[str, Any] | None
    camera2object: np.ndarray
    bounded_by: list[str]
    constraints: dict[str, dict[str, Any]]
    distance: float
    exit_direction: np.ndarray | None = None
    body_clearance: float | None = None

    def to_dict(self) -> dict[str, Any]:
        """JSON-serialisable description (lists of floats, the pose as a nested 4 x 4 list)."""
        return {
            "id": self.id,
            "kind": self.kind,
            "component": self.component,
            "position": [float(x) for x in self.position],
            "clearance": float(self.clearance),
            "distance": float(self.distance),
            "bounding_feature": self.bounding_feature,
            "bounded_by": list(self.bounded_by),
            "camera2object": np.asarray(self.camera2object, dtype=np.float64).tolist(),
            "constraints": self.constraints,
            "exit_direction": None if self.exit_direction is None else [float(x) for x in self.exit_direction],
            "body_clearance": None if self.body_clearance is None else float(self.body_clearance),
        }


@dataclass
class Infeasible:
    """A component (and kind) with no viewpoint satisfying every constraint.

    ``conflicts`` lists minimal conflicting sets found on the samples: each a list of names
    among ``"region"`` (the component within the standoff), the constraint names.
    ``satisfiable_alone`` says, per constraint, whether it alone has feasible samples.
    """

    component: int
    kind: str
    conflicts: list[list[str]]
    satisfiable_alone: dict[str, bool]
    message: str

    def to_dict(self) -> dict[str, Any]:
        """JSON-serialisable form."""
        return {"component": self.component, "kind": self.kind, "conflicts": self.conflicts,
                "satisfiable_alone": self.satisfiable_alone, "message": self.message}


class ViewpointList(list[Viewpoint]):
    """``list[Viewpoint]`` with ``.infeasible``: the components/kinds with no viewpoint."""

    infeasible: list[Infeasible]

    def __init__(self, items: Sequence[Viewpoint] = (), infeasible: Sequence[Infeasible] = ()) -> None:
        super().__init__(items)
        self.infeasible = list(infeasible)

    def by_id(self, vid: str) -> Viewpoint:
        """The viewpoint with id ``vid`` (KeyError if none)."""
        for v in self:
            if v.id == vid:
                return v
        raise KeyError(vid)


# ---------------------------------------------------------------------------- geometry
def off_workspace_faces(mesh: trimesh.Trimesh, workspace: Any) -> np.ndarray:
    """(n,) bool: the triangles of a region mesh that do not lie on a face of the workspace
    box (within 1e-7 x its diagonal): the occlusion boundary, as opposed to the box."""
    tri = np.asarray(mesh.triangles)
    lo, hi = workspace.lo, workspace.hi
    tol = 1e-7 * workspace.diagonal
    on_box = np.zeros(len(tri), dtype=bool)
    for ax in range(3):
        on_box |= np.all(np.abs(tri[:, :, ax] - lo[ax]) <= tol, axis=1)
        on_box |= np.all(np.abs(tri[:, :, ax] - hi[ax]) <= tol, axis=1)
    return ~on_box


def _occlusion_boundary(comp: Component, plan: Plan) -> trimesh.Trimesh:
    """The component mesh's triangles not lying on a workspace box face."""
    m = comp.mesh
    keep = off_workspace_faces(m, plan.workspace)
    if not keep.any():
        keep[:] = True
    return trimesh.Trimesh(np.asarray(m.vertices), np.asarray(m.faces)[keep], process=False)


def _closest(boundary: trimesh.Trimesh, points: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """Closest points (n, 3) on ``boundary`` and distances (n,), float64."""
    if len(points) == 0:
        return np.zeros((0, 3)), np.zeros(0)
    q, d, _ = trimesh.proximity.closest_point(boundary, points)
    return np.asarray(q, dtype=np.float64), np.asarray(d, dtype=np.float64)


def _segments_hit(origin: np.ndarray, ends: np.ndarray, tri: np.ndarray, end_eps: float) -> np.ndarray:
    """(k, t) bool: segment origin->ends[i] crosses triangle j (Möller–Trumbore, float64),
    ignoring hits within ``end_eps`` of the segment's end."""
    d = ends - origin  # (k, 3)
    L = np.linalg.norm(d, axis=1)
    e1 = tri[:, 1] - tri[:, 0]
    e2 = tri[:, 2] - tri[:, 0]
    s = origin - tri[:, 0]  # (t, 3)
    pvec = np.cross(d[:, None, :], e2[None])  # (k, t, 3)
    det = np.einsum("ktj,tj->kt", pvec, e1)
    with np.errstate(divide="ignore", invalid="ignore"):
        inv = 1.0 / det
        u = np.einsum("ktj,tj->kt", pvec, s) * inv
        qvec = np.cross(s, e1)  # (t, 3)
        v = (d @ qvec.T) * inv
        t = np.einsum("tj,tj->t", e2, qvec)[None, :] * inv
    eps = 1e-12
    ok = (np.abs(det) > 1e-300) & (u >= -eps) & (v >= -eps) & (u + v <= 1 + eps)
    ok &= (t > eps) & (t < 1.0 - end_eps / np.maximum(L, 1e-300)[:, None])
    return ok


def _target_samples(plan: Plan, per_edge: int = 48) -> np.ndarray:
    t = plan.target
    pts = [t.polygon]
    for L in [t.polygon, *t.holes]:
        Q = np.roll(L, -1, axis=0)
        w = np.linspace(0.0, 1.0, per_edge + 1)[1:-1]
        pts.append((L[:, None, :] * (1 - w)[None, :, None] + Q[:, None, :] * w[None, :, None]).reshape(-1, 3))
    pts.append(t.centroid[None])
    return np.vstack(pts)


def _occluding_triangles(plan: Plan) -> tuple[np.ndarray, list[tuple[str, int]]]:
    """Triangles (t, 3, 3) of the part and occluders in front of the target, and per
    triangle (part label, face id)."""
    tris: list[np.ndarray] = []
    owners: list[tuple[str, int]] = []
    eps = 1e-9 * plan.workspace.diagonal
    for k, p in enumerate([plan.part, *plan.occluders]):
        label = "part" if k == 0 else f"occluder{k - 1}"
        tri = np.asarray(p.mesh.triangles, dtype=np.float64)
        fid = np.full(len(tri), -1, dtype=np.int64)
        for f in p.faces:
            fid[np.asarray(f.triangles)] = f.id
        h = tri @ plan.target.normal - plan.target.offset
        keep = h.max(axis=1) > eps
        tris.append(tri[keep])
        owners.extend((label, int(i)) for i in fid[keep])
    return np.vstack(tris) if tris else np.zeros((0, 3, 3)), owners


def _bounding_feature(plan: Plan, point: np.ndarray, direction: np.ndarray,
                      tris: np.ndarray, owners: list[tuple[str, int]]) -> dict[str, Any] | None:
    """The occluding face blocking the target from just beyond ``point`` along ``direction``."""
    samples = _target_samples(plan)
    diag = plan.workspace.diagonal
    end_eps = 1e-9 * diag
    for step in (1e-4, 1e-3, 1e-2):
        out = point + direction * step * diag
        step_t = max(1, (1 << 20) // len(samples))  # bounded memory per chunk
        cnt = np.concatenate([_segments_hit(out, samples, tris[j : j + step_t], end_eps).sum(axis=0)
                              for j in range(0, len(tris), step_t)]) if len(tris) else np.zeros(0, int)
        if cnt.any():
            counts: dict[tuple[str, int], int] = {}
            for j in np.flatnonzero(cnt):
                counts[owners[j]] = counts.get(owners[j], 0) + int(cnt[j])
            (label, fid), _ = max(counts.items(), key=lambda kv: (kv[1], kv[0][0] == "part", -kv[0][1]))
            return {"part": label, "face_id": fid}
    return None


# ---------------------------------------------------------------------------- camera body
def _fcl_transform(M: np.ndarray) -> Any:
    return fcl.Transform(np.ascontiguousarray(M[:3, :3]), np.ascontiguousarray(M[:3, 3]))


class BodyCheck:
    """The camera's body (:class:`planner.camera.CameraBody`) against the part and occluders.

    The body's box, lens and attached solids are ``python-fcl`` primitives (``fcl.Box`` and
    ``fcl.Cylinder``, exact shapes, not tessellated), scaled from metres to part units by
    ``1 / metres_per_unit``; the part and every occluder are ``fcl.BVHModel`` triangle meshes
    in part units. The distance is fcl's (GJK on the triangles the BVH does not cull, double
    precision): exact up to the solver's tolerance, which stops about 1e-6 of the model's
    units short (on the Figure-9 part it matches hand-computed plate and wall gaps to 1e-9 mm;
    a lens-to-part distance computed in m by the robot side differed by 1.6e-7 m), not a
    sampled estimate; :func:`plan_viewpoints` asks for 1e-6 x the workspace diagonal plus
    2e-6 part units more than the margin, so a view within the tolerance is not called clear. An fcl mesh is a
    surface, so a body wholly inside a closed part touches no triangle: when a solid touches
    nothing, its centre is tested with the generalised winding number (a body disjoint from
    the surface lies wholly on the side of its centre), and a solid inside reads as meeting.

    Parameters
    ----------
    plan : Plan
        Its part and occluders are the obstacles (part units).
    body : CameraBody
        Sizes in metres, OpenCV camera frame.
    metres_per_unit : float
        Length of one part unit in metres.
    any_roll : bool
        Replace the box by the cylinder it sweeps about the optical axis (radius
        :attr:`CameraBody.roll_radius`), and every attached solid by the cylinder about the
        optical axis that contains its sweep (radius: the largest distance of its corners from
        the axis; its z extent), so that a clear verdict holds at every roll about the optical
        axis (a robot that searches the roll may turn the camera).
    """

    def __init__(self, plan: Plan, body: CameraBody, metres_per_unit: float, any_roll: bool = False) -> None:
        if not (math.isfinite(metres_per_unit) and metres_per_unit > 0):
            raise ViewpointError("metres_per_unit must be positive", kind="bad_constraints")
        s = 1.0 / float(metres_per_unit)
        self.body = body
        self.units_per_metre = s
        self.any_roll = bool(any_roll)
        sx, sy, sz = body.body_size
        box_geom = (fcl.Cylinder(body.roll_radius * s, sz * s) if any_roll
                    else fcl.Box(sx * s, sy * s, sz * s))
        self.solids: list[tuple[str, Any, np.ndarray]] = []
        parts: list[tuple[str, Any, np.ndarray]] = [
            ("camera_body", box_geom, body.box_origin()),
            ("lens", fcl.Cylinder(body.lens_radius * s, body.lens_length * s), body.lens_origin())]
        for a in body.attachments:
            if any_roll:
                pts = a.corners()
                z0, z1 = float(pts[:, 2].min()), float(pts[:, 2].max())
                rad = float(np.hypot(pts[:, 0], pts[:, 1]).max())
                o = np.eye(4)
                o[2, 3] = (z0 + z1) / 2.0
                parts.append((a.name, fcl.Cylinder(rad * s, (z1 - z0) * s), o))
            elif a.shape == "box":
                parts.append((a.name, fcl.Box(*(v * s for v in a.dims)), np.array(a.origin)))
            else:
                parts.append((a.name, fcl.Cylinder(a.dims[0] * s, a.dims[1] * s), np.array(a.origin)))
        for name, geom, origin in parts:
            o = origin.copy()
            o[:3, 3] *= s
            self.solids.append((name, geom, o))
        self._meshes: list[trimesh.Trimesh] = []
        self._objects: list[Any] = []
        self.labels: list[str] = []
        for k, p in enumerate([plan.part, *plan.occluders]):
            m = p.mesh
            v = np.ascontiguousarray(m.vertices, dtype=np.float64)
            f = np.ascontiguousarray(m.faces, dtype=np.int64)
            if len(f) == 0:
                continue
            bvh = fcl.BVHModel()
            bvh.beginModel(len(v), len(f))
            bvh.addSubModel(v, f)
            bvh.endModel()
            self._objects.append(fcl.CollisionObject(bvh, fcl.Transform()))
            self._meshes.append(m)
            self.labels.append("part" if k == 0 else f"occluder{k - 1}")

    def distance(self, camera2object: np.ndarray) -> tuple[float, str | None]:
        """Smallest distance (part units) from the body posed at ``camera2object`` ((4, 4),
        part units, OpenCV camera frame) to the part and occluders, and what meets or comes
        closest (``"camera_body@part"``, ``"lens@occluder0"``, ``"<attachment>@part"``, ...);
        0.0 when a solid touches, overlaps or is inside an obstacle."""
        T = np.asarray(camera2object, dtype=np.float64)
        best, what = math.inf, None
        for name, geom, origin in self.solids:
            M = T @ origin
            obj = fcl.CollisionObject(geom, _fcl_transform(M))
            for label, ob, mesh in zip(self.labels, self._objects, self._meshes):
                d = float(fcl.distance(obj, ob, fcl.DistanceRequest(), fcl.DistanceResult()))
                if d > 0 and winding_number(mesh, M[None, :3, 3])[0] > 0.5:
                    d = 0.0  # wholly inside a closed obstacle
                d = max(d, 0.0)
                if d < best:
                    best, what = d, f"{name}@{label}"
        return best, what

    def distances(self, camera2objects: np.ndarray) -> np.ndarray:
        """(n,) :meth:`distance` of (n, 4, 4) poses, part units."""
        P = np.asarray(camera2objects, dtype=np.float64).reshape(-1, 4, 4)
        return np.array([self.distance(T)[0] for T in P], dtype=np.float64)


# ---------------------------------------------------------------------------- constraints
def evaluate_constraints(
    plan: Plan,
    camera: Camera,
    constraints: ViewConstraints,
    positions: np.ndarray,
    roll: float = 0.0,
) -> dict[str, dict[str, np.ndarray]]:
    """Evaluate the active constraints at camera positions.

    Parameters
    ----------
    plan : Plan
    camera : Camera
    constraints : ViewConstraints
    positions : (n, 3) float64
        Camera centres, part units; the pose looks at the target centroid with ``roll`` (rad).
    roll : float

    Returns
    -------
    dict
        Per active constraint name: ``{"value": (n,), "limit": float, "slack": (n,),
        "satisfied": (n,) bool}``. Slack is in the constraint's units (px, px/unit, mm,
        degrees); satisfied means slack >= 0.
    """
    P = np.asarray(positions, dtype=np.float64).reshape(-1, 3)
    t = plan.target
    c = t.centroid
    verts = np.vstack([t.polygon, *t.holes]) if t.holes else t.polygon
    out: dict[str, dict[str, Any]] = {}
    act = constraints.active
    if not act:
        return out
    z = c[None] - P
    dist = np.linalg.norm(z, axis=1)
    zc = z / dist[:, None]
    if "max_angle" in act:
        cosang = np.clip((-zc) @ t.normal, -1.0, 1.0)
        ang = np.degrees(np.arccos(cosang))
        assert constraints.max_angle_deg is not None  # active
        lim = float(constraints.max_angle_deg)
        out["max_angle"] = {"value": ang, "limit": lim, "slack": lim - ang, "satisfied": ang <= lim}
    need_cam = [a for a in act if a != "max_angle"]
    if not need_cam:
        return out
    # camera frames per position (look_at is per point; vectorise its maths for speed)
    poses = np.array([look_at(p, c, roll) for p in P]).reshape(-1, 4, 4)  # (n, 4, 4), n may be 0
    R = poses[:, :3, :3]
    pc = np.einsum("nji,nkj->nki", R, verts[None] - P[:, None, :])  # (n, v, 3) camera coords
    if "fov" in act:
        uv = camera.project(pc.reshape(-1, 3)).reshape(len(P), len(verts), 2)
        assert constraints.fov_margin_px is not None  # active
        m = float(constraints.fov_margin_px)
        with np.errstate(invalid="ignore"):
            s = np.minimum.reduce([uv[..., 0] + 0.5, camera.width - 0.5 - uv[..., 0],
                                   uv[..., 1] + 0.5, camera.height - 0.5 - uv[..., 1]])
        s = np.where(np.isfinite(s) & (pc[..., 2] > 0), s, -np.inf).min(axis=1)
        out["fov"] = {"value": s, "limit": m, "slack": s - m, "satisfied": s >= m}
    if "resolution" in act:
        pts = np.vstack([verts, c[None]])
        pcr = np.einsum("nji,nkj->nki", R, pts[None] - P[:, None, :])
        E = np.column_stack([t.frame.u, t.frame.v]) if hasattr(t.frame, "u") else _plane_axes(t.normal)
        Ec = np.einsum("nji,jk->nik", R, E)  # (n, 3, 2) plane axes in camera coords
        X, Y, Z = pcr[..., 0], pcr[..., 1], pcr[..., 2]
        J = np.zeros(pcr.shape[:2] + (2, 3))
        J[..., 0, 0] = camera.fx / Z
        J[..., 0, 2] = -camera.fx * X / Z**2
        J[..., 1, 1] = camera.fy / Z
        J[..., 1, 2] = -camera.fy * Y / Z**2
        JE = np.einsum("npij,njk->npik", J, Ec)  # (n, p, 2, 2)
        sv = np.linalg.svd(JE, compute_uv=False)[..., -1]
        sv = np.where(Z > 0, sv, 0.0).min(axis=1)
        assert constraints.min_px_per_unit is not None  # active
        lim = float(constraints.min_px_per_unit)
        out["resolution"] = {"value": sv, "limit": lim, "slack": sv - lim, "satisfied": sv >= lim}
    if "depth_of_field" in act:
        unit = constraints.unit_mm if constraints.unit_mm is not None else unit_mm_of(plan.part.units)
        near, far = camera.depth_of_field()
        d = pc[..., 2] * unit
        s = np.minimum(d.min(axis=1) - near, far - d.max(axis=1))
        out["depth_of_field"] = {"value": np.column_stack([d.min(axis=1), d.max(axis=1)]),
                                 "limit": [near, far], "slack": s, "satisfied": s >= 0}
    return out


def _plane_axes(n: np.ndarray) -> np.ndarray:
    a = np.array([1.0, 0.0, 0.0]) if abs(n[0]) < 0.9 else np.array([0.0, 1.0, 0.0])
    u = np.cross(n, a)
    u /= np.linalg.norm(u)
    return np.column_stack([u, np.cross(n, u)])


def _constraint_report(ev: dict[str, dict[str, Any]], i: int) -> dict[str, dict[str, Any]]:
    rep = {}
    for k, e in ev.items():
        val = e["value"][i]
        rep[k] = {"value": np.asarray(val).tolist(), "limit": e["limit"], "slack": float(e["slack"][i]),
                  "satisfied": bool(e["satisfied"][i])}
    return rep


def _active_names(ev: dict[str, dict[str, Any]], i: int, scale: dict[str, float], rel: float = 0.02) -> list[str]:
    return [k for k, e in ev.items() if float(e["slack"][i]) <= rel * scale[k]]


def _scales(ev: dict[str, dict[str, Any]], camera: Camera) -> dict[str, float]:
    sc = {}
    for k, e in ev.items():
        if k == "fov":
            sc[k] = float(min(camera.width, camera.height))
        elif k == "depth_of_field":
            near, far = e["limit"]
            sc[k] = float(far - near) if math.isfinite(far) else float(near)
        elif k == "max_angle":
            sc[k] = 90.0
        else:
            sc[k] = max(float(e["limit"]), 1e-12)
    return sc


# ---------------------------------------------------------------------------- search
def _conflicts(region_ok: np.ndarray, sat: dict[str, np.ndarray]) -> tuple[list[list[str]], dict[str, bool]]:
    """Minimal conflicting sets (size 1 and 2, else all) on the samples."""
    names = list(sat)
    alone = {n: bool((region_ok & sat[n]).any()) for n in names}
    if not region_ok.any():
        return [["region"]], alone
    conf: list[list[str]] = [["region", n] for n in names if not alone[n]]
    ok = [n for n in names if alone[n]]
    for a in range(len(ok)):
        for b in range(a + 1, len(ok)):
            if not (region_ok & sat[ok[a]] & sat[ok[b]]).any():
                conf.append([ok[a], ok[b]])
    if not conf:
        conf = [["region", *names]]
    return conf, alone


def plan_viewpoints(
    plan: Plan,
    camera: Camera | None = None,
    constraints: ViewConstraints | dict[str, Any] | None = None,
    roll: float = 0.0,
    seed: int = 0,
    min_distance: float | None = None,
    max_distance: float | None = None,
    n_samples: int = 6000,
    raise_if_none: bool = False,
    body_margin: float = 0.0,
    body_any_roll: bool = False,
) -> ViewpointList:
    """Comfortable and critical viewpoints for every component of the viewing region.

    Parameters
    ----------
    plan : Plan
        From :func:`planner.plan_visibility`.
    camera : Camera, optional
        Default :meth:`Camera.javelin`; used for the optical constraints.
    constraints : ViewConstraints or dict, optional
        Optical constraints; none by default.
    roll : float
        Rotation (rad) about the optical axis of every pose (:func:`look_at`).
    seed : int
        Seed of the sampling; the result is deterministic for a given seed.
    min_distance, max_distance : float, optional
        Allowed standoff (part units) from the target centroid. Defaults: the target's
        diameter (``target.size``; closer than that a real camera body and lens collide
        with the part or see the target too obliquely at its edges) and the workspace
        diagonal (no limit beyond the workspace).
    n_samples : int
        Samples per component for the search.
    raise_if_none : bool
        Raise :class:`ViewpointError` (listing the conflicts) when no component has any
        viewpoint, instead of returning an empty list with ``.infeasible`` filled.
    body_margin : float
        With a camera that has a ``body``: the distance (**metres**) the body and lens must
        keep from the part and occluders (default 0: they must not touch; 1e-6 x the workspace
        diagonal plus 2e-6 part units are asked for on top, for fcl's tolerance). Ignored without a body. The body
        is converted to part units with ``constraints.unit_mm`` when given, else with the
        part's units (:func:`planner.units.unit_mm_of`: millimetres when unknown), as the
        depth of field is.
    body_any_roll : bool
        Check the body as the cylinder its box sweeps about the optical axis, so that the
        verdict holds at every roll (see :class:`BodyCheck`); default the posed box.

    Returns
    -------
    ViewpointList
        ``[c0-comfortable, c0-critical, c1-comfortable, ...]`` (components in plan order);
        ``.infeasible`` lists the components/kinds for which nothing satisfied every
        constraint, with the conflicting constraints.
    """
    cam = camera if camera is not None else Camera.javelin()
    if isinstance(constraints, dict) or constraints is None:
        cons = ViewConstraints.from_dict(constraints)
    else:
        cons = constraints
    t = plan.target
    c = t.centroid
    diag = plan.workspace.diagonal
    dmin = float(t.size if min_distance is None else min_distance)
    dmax = float(diag if max_distance is None else max_distance)
    if not (0 <= dmin < dmax):
        raise ViewpointError(f"need 0 <= min_distance < max_distance, got {dmin}, {dmax}", kind="bad_constraints")
    if not (math.isfinite(float(body_margin)) and body_margin >= 0):
        raise ViewpointError(f"body_margin must be a non-negative number of metres, got {body_margin!r}",
                             kind="bad_constraints")
    rng = np.random.default_rng(seed)
    tris, owners = _occluding_triangles(plan)
    body: BodyCheck | None = None
    margin_u = 0.0
    if cam.body is not None:
        unit_mm = cons.unit_mm if cons.unit_mm is not None else unit_mm_of(plan.part.units)
        body = BodyCheck(plan, cam.body, unit_mm * 1e-3, any_roll=body_any_roll)
        margin_u = float(body_margin) * body.units_per_metre
    body_what = "the camera body" + (" or a solid attached to it" if cam.body and cam.body.attachments else "")

    def body_at(Q: np.ndarray) -> np.ndarray:
        """(n,) body distances (part units; +inf without a body) at camera centres Q."""
        if body is None:
            return np.full(len(Q), np.inf)
        return body.distances(np.array([look_at(q, c, roll) for q in Q]).reshape(-1, 4, 4))

    body_slack = 1e-6 * diag + 2e-6  # beyond fcl's tolerance (see BodyCheck)

    def body_clear(d: np.ndarray) -> np.ndarray:
        return np.asarray(d >= margin_u + body_slack)

    result: list[Viewpoint] = []
    infeasible: list[Infeasible] = []
    for comp in plan.components:
        boundary = comp.mesh  # clearance: distance to the whole region boundary
        occ_boundary = _occlusion_boundary(comp, plan)  # where the critical views lie
        lo = np.maximum(np.asarray(comp.mesh.bounds[0]), c - dmax)
        hi = np.minimum(np.asarray(comp.mesh.bounds[1]), c + dmax)
        if np.any(hi <= lo):
            infeasible.append(Infeasible(comp.index, "comfortable", [["region"]], {},
                                         "the component lies beyond the maximum standoff"))
            continue
        # stratified samples (one jittered point per cell), deterministic per seed
        k = max(2, int(round(n_samples ** (1 / 3))))
        g = (np.stack(np.meshgrid(*[np.arange(k)] * 3, indexing="ij"), -1).reshape(-1, 3)
             + rng.random((k**3, 3))) / k
        P = lo + g * (hi - lo)

        def feasible_region(Q: np.ndarray) -> np.ndarray:
            dd = np.linalg.norm(Q - c, axis=1)
            ok = (dd >= dmin) & (dd <= dmax)
            idx = np.flatnonzero(ok)
            if len(idx):
                inside = plan.contains(Q[idx])
                idx2 = idx[inside]
                if len(plan.components) > 1 and len(idx2):
                    inside2 = winding_number(comp.mesh, Q[idx2]) > 0.5  # noqa: B023 - called in this iteration
                    idx2 = idx2[inside2]
                ok[:] = False
                ok[idx2] = True
            return ok

        region_ok = feasible_region(P)
        ev = evaluate_constraints(plan, cam, cons, P[region_ok], roll)
        sat_all = np.ones(int(region_ok.sum()), dtype=bool)
        for e in ev.values():
            sat_all &= e["satisfied"]
        if not sat_all.any():
            full = {k2: np.zeros(len(P), dtype=bool) for k2 in ev}
            for k2, e in ev.items():
                full[k2][region_ok] = e["satisfied"]
            conf, alone = _conflicts(region_ok, full)
            msg = (f"component {comp.index}: no sampled viewpoint satisfies "
                   + (", ".join(["region within standoff", *cons.active]))
                   + "; conflicting: " + "; ".join(" + ".join(s) for s in conf))
            infeasible.append(Infeasible(comp.index, "comfortable", conf, alone, msg))
            infeasible.append(Infeasible(comp.index, "critical", conf, alone, msg))
            continue
        good = P[region_ok][sat_all]
        _, clr = _closest(boundary, good)

        def all_ok(Q: np.ndarray) -> np.ndarray:
            okr = feasible_region(Q)
            if okr.any() and cons.active:
                e2 = evaluate_constraints(plan, cam, cons, Q[okr], roll)
                s2 = np.ones(int(okr.sum()), dtype=bool)
                for e in e2.values():
                    s2 &= e["satisfied"]
                okr[np.flatnonzero(okr)[~s2]] = False
            return okr

        # the best sample by clearance = min(region clearance, body distance), the body
        # clear; the body is evaluated in decreasing region clearance, stopping once no later
        # sample can beat the best (the minimum is at most the region clearance)
        order = np.argsort(-clr)
        body_d = np.full(len(good), np.nan)
        best_i, best_c = -1, -math.inf
        for i in order:
            if clr[i] <= best_c:
                break
            body_d[i] = body_at(good[i][None])[0]
            if body_clear(body_d[i : i + 1])[0] and min(clr[i], body_d[i]) > best_c:
                best_i, best_c = int(i), float(min(clr[i], body_d[i]))
        if best_i < 0:
            # no feasible sample keeps the body clear: report what conflicts with the body
            full = {k2: np.zeros(len(P), dtype=bool) for k2 in ev}
            for k2, e in ev.items():
                full[k2][region_ok] = e["satisfied"]
            bfull = np.zeros(len(P), dtype=bool)
            bfull[region_ok] = body_clear(body_at(P[region_ok]))
            full["camera_body"] = bfull
            conf, alone = _conflicts(region_ok, full)
            msg = (f"component {comp.index}: {body_what} would meet the part or an occluder at "
                   f"every sampled viewpoint satisfying {', '.join(['region within standoff', *cons.active])}"
                   + (f" (margin {body_margin * 1e3:g} mm)" if body_margin else "")
                   + "; conflicting: " + "; ".join(" + ".join(s) for s in conf))
            infeasible.append(Infeasible(comp.index, "comfortable", conf, alone, msg))
            infeasible.append(Infeasible(comp.index, "critical", conf, alone, msg))
            continue
        best_p = good[best_i].copy()
        best_body = float(body_d[best_i])

        # local pattern search from the best sample
        r = 0.25 * float(np.max(hi - lo)) / k
        for _ in range(14):
            cand = best_p + rng.normal(size=(48, 3)) * r
            okc = all_ok(cand)
            improved = False
            if okc.any():
                cq = cand[okc]
                _, cc = _closest(boundary, cq)
                for j in np.argsort(-cc):
                    if cc[j] <= best_c:
                        break
                    bj = body_at(cq[j][None])[0]
                    if body_clear(np.array([bj]))[0] and min(cc[j], bj) > best_c:
                        best_p, best_c, best_body = cq[j].copy(), float(min(cc[j], bj)), float(bj)
                        improved = True
                        break
            if not improved:
                r *= 0.6
        q, _ = _closest(occ_boundary, best_p[None])
        exit_dir = q[0] - best_p
        exit_dir = exit_dir / max(np.linalg.norm(exit_dir), 1e-300)
        ev1 = evaluate_constraints(plan, cam, cons, best_p[None], roll)
        scales = _scales(ev1, cam)
        region_c = float(_closest(boundary, best_p[None])[1][0])
        bounded = ["occlusion"] + _active_names(ev1, 0, scales)
        if body is not None and best_body <= region_c * (1 + 0.02):
            bounded.append("camera_body")
        dist = float(np.linalg.norm(best_p - c))
        if dist >= dmax * (1 - 0.02):
            bounded.append("standoff_max")
        if dist <= dmin * (1 + 0.02):
            bounded.append("standoff_min")
        result.append(Viewpoint(
            id=f"c{comp.index}-comfortable", kind="comfortable", component=comp.index,
            position=best_p, clearance=best_c,
            body_clearance=best_body if body is not None else None,
            bounding_feature=_bounding_feature(plan, q[0], exit_dir, tris, owners),
            camera2object=look_at(best_p, c, roll), bounded_by=bounded,
            constraints=_constraint_report(ev1, 0), distance=dist, exit_direction=exit_dir))

        # critical: bisect from well-cleared feasible points towards their nearest boundary
        # (with a body: the samples whose body is clear first, by clearance with the body)
        if body is not None:
            known = np.flatnonzero(np.isfinite(body_d) & (body_d >= margin_u + body_slack))
            known = known[np.argsort(-np.minimum(clr[known], body_d[known]))]
            rest = [i for i in order if i not in set(known.tolist())]
            start_idx = [*known.tolist(), *rest][:24]
        else:
            start_idx = list(order[: min(len(order), 24)])
        starts = [best_p] + [good[i] for i in start_idx]
        crit = None
        body_hits: list[str] = []
        for p0 in starts:
            q0, _ = _closest(occ_boundary, p0[None])
            d = q0[0] - p0
            n = float(np.linalg.norm(d))
            if n <= 0:
                continue
            d /= n
            if body is not None:
                # the bisection ends within ~1e-11 x diag of q0 (the segment p0 -> q0 is
                # inside the region: q0 is the nearest boundary point), so a body that meets
                # the part at q0 (short of a 1e-6 x diag slack) is not worth the bisection; the
                # end point is checked exactly below either way
                bq, what_q = body.distance(look_at(q0[0], c, roll))
                if bq + 1e-6 * diag < margin_u + body_slack:
                    body_hits.append(str(what_q))
                    continue
            p_in = p0.copy()
            p_out = q0[0] + d * 1e-6 * diag
            grow = 0
            while plan.contains(p_out[None])[0] and grow < 20:
                p_out = p_out + d * 1e-6 * diag * 2**grow
                grow += 1
            if plan.contains(p_out[None])[0]:
                continue
            for _ in range(200):
                if np.linalg.norm(p_out - p_in) <= 1e-11 * diag:
                    break
                mid = 0.5 * (p_in + p_out)
                if plan.contains(mid[None])[0]:
                    p_in = mid
                else:
                    p_out = mid
            okc = all_ok(p_in[None])[0]
            if okc:
                if body is not None:
                    bd, what = body.distance(look_at(p_in, c, roll))
                    if not body_clear(np.array([bd]))[0]:
                        body_hits.append(str(what))
                        continue
                crit = (p_in, d)
                break
        if crit is None:
            if body_hits:
                names = sorted(set(body_hits))
                infeasible.append(Infeasible(
                    comp.index, "critical", [["region", *cons.active, "camera_body"]],
                    {**{n: True for n in cons.active}, "camera_body": False},
                    f"component {comp.index}: {body_what} would meet the part or an occluder at "
                    f"every occlusion-boundary point reached from the feasible samples that satisfies "
                    f"the constraints ({len(body_hits)} tried; solid@obstacle: {', '.join(names)}"
                    + (f"; margin {body_margin * 1e3:g} mm" if body_margin else "") + ")"))
            else:
                infeasible.append(Infeasible(comp.index, "critical", [["region", *cons.active]],
                                             {n: True for n in cons.active},
                                             f"component {comp.index}: no occlusion-boundary point "
                                             "reached from the feasible samples satisfies the constraints"))
            continue
        pc_, dc = crit
        _, cl = _closest(boundary, pc_[None])
        crit_body = body.distance(look_at(pc_, c, roll))[0] if body is not None else None
        ev2 = evaluate_constraints(plan, cam, cons, pc_[None], roll)
        result.append(Viewpoint(
            id=f"c{comp.index}-critical", kind="critical", component=comp.index,
            position=pc_, clearance=float(cl[0]) if crit_body is None else min(float(cl[0]), crit_body),
            body_clearance=crit_body,
            bounding_feature=_bounding_feature(plan, pc_, dc, tris, owners),
            camera2object=look_at(pc_, c, roll),
            bounded_by=["occlusion"] + _active_names(ev2, 0, _scales(ev2, cam)),
            constraints=_constraint_report(ev2, 0), distance=float(np.linalg.norm(pc_ - c)),
            exit_direction=dc))
    out = ViewpointList(result, infeasible)
    if raise_if_none and not result:
        raise ViewpointError("no viewpoint satisfies the constraints: "
                             + " | ".join(i.message for i in infeasible if i.kind == "comfortable"),
                             infeasible=infeasible)
    return out
