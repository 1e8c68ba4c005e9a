"""The service's bridge to the planner: load stored parts, build targets and workspaces from
request bodies, describe faces, and turn a plan into the result document.

Used both by the API process (to validate a plan request at once) and by the workers.
"""

from __future__ import annotations

import json
import math
import threading
from collections import OrderedDict
from typing import Any, Callable, Mapping, cast

import numpy as np

import planner.exchange

#: Length units understood in uploads (the planner's table), and their size in metres.
UNIT_METRES: dict[str, float] = dict(planner.exchange.METRES_PER_UNIT)


def to_jsonable(x: Any) -> Any:
    """``x`` with numpy scalars/arrays turned into Python numbers/lists and non-finite floats
    into None, so that it serialises as strict JSON."""
    if isinstance(x, Mapping):
        return {str(k): to_jsonable(v) for k, v in x.items()}
    if isinstance(x, (list, tuple, set, frozenset)):
        return [to_jsonable(v) for v in x]
    if isinstance(x, np.ndarray):
        return to_jsonable(x.tolist())
    if isinstance(x, (np.bool_, bool)):
        return bool(x)
    if isinstance(x, (np.integer,)):
        return int(x)
    if isinstance(x, (float, np.floating)):
        f = float(x)
        return f if math.isfinite(f) else None
    if x is None or isinstance(x, (int, str)):
        return x
    return str(x)


def dumps(doc: Any) -> bytes:
    """Strict JSON bytes of ``doc`` (see :func:`to_jsonable`)."""
    return json.dumps(to_jsonable(doc), allow_nan=False, separators=(",", ":")).encode()


def load_part(data: bytes, fmt: str, units: str | None, max_triangles: int | None,
              name: str | None = None) -> Any:
    """``planner.load_part`` on uploaded bytes (raises ``planner.errors.PartError``)."""
    kwargs: dict[str, Any] = {"file_type": fmt, "units": units, "name": name}
    if max_triangles is not None:
        kwargs["max_triangles"] = max_triangles
    return planner.load_part(data, **kwargs)


class PartCache:
    """A small thread-safe LRU of loaded parts, keyed by part id (loading a mesh is not free).
    A miss loads outside the lock, so one slow load does not hold up other parts."""

    def __init__(self, loader: Callable[[str], Any], size: int = 4) -> None:
        self._loader = loader
        self._size = size
        self._items: OrderedDict[str, Any] = OrderedDict()
        self._lock = threading.Lock()

    def get(self, part_id: str) -> Any:
        """The loaded part (loads it on a miss)."""
        with self._lock:
            if part_id in self._items:
                self._items.move_to_end(part_id)
                return self._items[part_id]
        part = self._loader(part_id)
        self.put(part_id, part)
        return part

    def put(self, part_id: str, part: Any) -> None:
        """Remember an already loaded part."""
        with self._lock:
            self._items[part_id] = part
            self._items.move_to_end(part_id)
            while len(self._items) > self._size:
                self._items.popitem(last=False)


def build_target(part: Any, spec: Mapping[str, Any]) -> Any:
    """A ``planner.Target`` from a request's target ``{"face_id": n}`` or
    ``{"polygon": [...], "holes": [...]}`` (raises ``planner.errors.TargetError``)."""
    if "face_id" in spec:
        return planner.Target.from_face(part, int(spec["face_id"]))
    pts = np.asarray(spec["polygon"], dtype=np.float64).reshape(-1, 3)
    holes = [np.asarray(h, dtype=np.float64).reshape(-1, 3) for h in spec.get("holes") or ()]
    return planner.Target.from_polygon(pts, holes=holes)


def build_workspace(spec: Mapping[str, Any] | None, part: Any) -> Any:
    """A ``planner.Workspace`` from ``{"min": [...], "max": [...]}``, or the default box
    around the part (raises ``planner.errors.WorkspaceError``)."""
    if spec is None:
        return planner.Workspace.around(part)
    return planner.Workspace(np.asarray(spec["min"], dtype=np.float64),
                             np.asarray(spec["max"], dtype=np.float64))


def default_workspace(bounds: Any) -> dict[str, list[float]]:
    """``{"min", "max"}`` of the workspace :func:`build_workspace` uses when a request gives
    none, from the part's bounds ((2, 3): min row, max row) alone."""
    from types import SimpleNamespace

    # around() reads only .bounds: a stand-in, not a Part read from the file
    stand_in = cast("planner.Part", SimpleNamespace(bounds=np.asarray(bounds, dtype=np.float64)))
    box = planner.Workspace.around(stand_in)
    return box.to_dict()


def part_summary(part: Any) -> dict[str, Any]:
    """Counts, bounds and watertightness of a loaded part."""
    mesh = part.mesh
    return {"triangle_count": int(len(mesh.faces)), "vertex_count": int(len(mesh.vertices)),
            "face_count": int(len(part.faces)),
            "bounds": np.asarray(mesh.bounds, dtype=np.float64).tolist(),
            "watertight": bool(part.watertight), "units": part.units}


def face_list(part: Any) -> list[dict[str, Any]]:
    """The planar faces of a part as JSON-ready dicts (id, normal, area, centroid, loops)."""
    out = []
    for f in part.faces:
        out.append({"id": int(f.id), "normal": np.asarray(f.normal, float).tolist(),
                    "area": float(f.area), "centroid": np.asarray(f.centroid, float).tolist(),
                    "loop_count": int(len(f.loops)), "triangle_count": int(len(f.triangles))})
    return to_jsonable(out)


#: The artifact name of a part's GLB (renamed when its content changes, so that GLBs cached
#: in a data folder by an older version are not served).
PART_GLB_ARTIFACT = "mesh-v2.glb"
#: The glTF vertex attribute of the part GLB that holds each vertex's planar face id.
FACE_ID_ATTRIBUTE = "_FACE_ID"


def face_split_mesh(part: Any) -> Any:
    """The part mesh with its vertices split where planar faces meet, so that the three
    vertices of every triangle carry that triangle's face id (vertex attribute
    :data:`FACE_ID_ATTRIBUTE`, float32, exact below 2**24); triangle order is kept."""
    import trimesh

    tri = np.asarray(part.mesh.faces, dtype=np.int64)
    face_of = np.asarray(part.triangle_face, dtype=np.int64)
    pairs = np.stack([tri.ravel(), np.repeat(face_of, 3)], axis=1)
    unique, inverse = np.unique(pairs, axis=0, return_inverse=True)
    mesh = trimesh.Trimesh(vertices=np.asarray(part.mesh.vertices)[unique[:, 0]],
                           faces=np.asarray(inverse).reshape(-1, 3), process=False)
    mesh.vertex_attributes[FACE_ID_ATTRIBUTE] = unique[:, 1].astype(np.float32)
    return mesh


def part_glb(part: Any) -> bytes:
    """The part as a binary glTF: metres and Y-up, as glTF requires (conversion in extras).

    Every vertex carries the planar face id of its triangles in the attribute ``_FACE_ID``
    (vertices are split where faces meet), and triangles keep the part mesh's order, so a
    viewer maps a picked triangle to its face (``GET /v1/parts/{id}/faces``)."""
    return bytes(planner.exchange.scene_to_glb(
        {"part": face_split_mesh(part)}, units=part.units,
        extras={"visplan": {"part": {"sha256": part.sha256, "units": part.units,
                                     "triangles": int(len(part.mesh.faces)),
                                     "faces": len(part.faces),
                                     "face_id_attribute": FACE_ID_ATTRIBUTE}}}))


def plan_result(plan_id: str, part_id: str, part: Any, plan: Any) -> dict[str, Any]:
    """The result document of a succeeded plan (see ``service.models.PlanResult``)."""
    summary = planner.exchange.plan_summary(plan)
    components = []
    for c in plan.components:
        components.append({"index": int(c.index), "volume": float(c.volume),
                           "centroid": np.asarray(c.centroid, float).tolist()})

    return to_jsonable({
        "plan_id": plan_id, "part_id": part_id, "units": part.units,
        "visible_region": {"volume": float(plan.visible_volume), "components": components},
        "occluded_region": {"volume": float(plan.occluded_volume), "components": []},
        "stats": dict(plan.stats), "warnings": list(plan.warnings),
        "prune_depth": summary.get("prune_depth"),
        "volume_given_up_bound": summary.get("volume_given_up_bound"),
        "decomposition": summary.get("decomposition"),
        "summary": {k: v for k, v in summary.items() if k != "decomposition"},
    })


# ----------------------------------------------------------------------------- viewpoints
def wants_viewpoints(request: Mapping[str, Any]) -> bool:
    """Whether a plan request asks for viewpoints: ``viewpoints`` true, or left null with a
    ``camera``, ``constraints`` or ``roll`` given."""
    flag = request.get("viewpoints")
    if flag is not None:
        return bool(flag)
    return any(request.get(k) is not None for k in ("camera", "constraints", "roll"))


def build_camera(spec: Mapping[str, Any] | None) -> Any:
    """A ``planner.camera.Camera`` from a request's ``camera`` (null: the Javelin default;
    raises ``planner.camera.CameraError``)."""
    from planner.camera import Camera

    if spec is None:
        return Camera.javelin()
    return Camera.from_dict({k: v for k, v in spec.items() if v is not None})


def build_constraints(spec: Mapping[str, Any] | None) -> Any:
    """``planner.viewpoints.ViewConstraints`` from a request's ``constraints`` (raises
    ``ViewpointError`` with kind ``bad_constraints``)."""
    from planner.viewpoints import ViewConstraints

    if spec is None:
        return ViewConstraints()
    d = dict(spec)
    if not d.get("depth_of_field"):
        d["depth_of_field"] = False
    return ViewConstraints.from_dict(d)


#: The robot whose gripper carries the default camera: the robot-program endpoint's default.
DEFAULT_CELL_ROBOT = "crr"


def default_viewpoint_camera() -> Any:
    """The camera of a plan request that names none: the Javelin
    (``planner.camera.Camera.javelin``) as mounted in the default cell, so its body is the
    Javelin's body and lens plus the gripper it rides on (``robot_adapter.solids.camera_body_on``
    for :data:`DEFAULT_CELL_ROBOT` at the robot-program endpoint's default ``camera2gripper``).
    Viewpoints whose camera or gripper would meet the part are then not offered, and the
    robot program's views of the default cell do not collide at the view."""
    from planner.camera import Camera
    from robot_adapter.description import load_robot
    from robot_adapter.solids import camera_body_on
    from service.robotics import defaults

    body = camera_body_on(load_robot(DEFAULT_CELL_ROBOT), np.asarray(defaults()["camera2gripper"], float))
    return Camera.javelin(body=body)


def compute_viewpoints(plan: Any, request: Mapping[str, Any], part: Any) -> tuple[Any, Any]:
    """``(camera, viewpoints)`` of a plan for a request (``plan_viewpoints``, seed 0); without
    a camera in the request, :func:`default_viewpoint_camera`."""
    from planner.viewpoints import plan_viewpoints, unit_mm_of

    spec = request.get("camera")
    camera = default_viewpoint_camera() if spec is None else build_camera(spec)
    cons = build_constraints(request.get("constraints"))
    if cons.unit_mm is None and part.units:
        import dataclasses

        cons = dataclasses.replace(cons, unit_mm=unit_mm_of(part.units))
    vps = plan_viewpoints(plan, camera, cons, roll=float(request.get("roll") or 0.0), seed=0)
    return camera, vps


def plan_glb(plan: Any, viewpoints: Any = None) -> bytes:
    """The plan as GLB, with a node per viewpoint when given (``planner.exchange.plan_to_glb``)."""
    return bytes(planner.exchange.plan_to_glb(plan, viewpoints))


def render_viewpoint(part: Any, target: Any, occluders: Any, camera: Any,
                     camera2object: Any) -> bytes:
    """PNG (camera resolution) of what the camera sees from ``camera2object``: the part and
    extra occluders shaded, the target in its own colour."""
    from planner import render

    meshes = [part.mesh] + [o.mesh for o in occluders]
    scene = render.scene_for(meshes, target.polygon, target.holes)
    return render.render_png(camera, np.asarray(camera2object, dtype=np.float64), scene)


def viewpoints_result(camera: Any, viewpoints: Any) -> dict[str, Any]:
    """The result-document fields of computed viewpoints."""
    return to_jsonable({"camera": camera.to_dict(),
                        "viewpoints": [v.to_dict() for v in viewpoints],
                        "viewpoints_infeasible": [i.to_dict() for i in viewpoints.infeasible]})


# ----------------------------------------------------------------------------- coverages
def compute_coverage(part: Any, request: Mapping[str, Any], occluders: Any,
                     progress: Callable[[float, str], None] | None = None,
                     time_limit: float = 60.0) -> Any:
    """``planner.plan_coverage`` of a coverage request (``service.models.CoverageRequest``)
    on the loaded ``part`` and ``occluders``: targets in the order given, the request's
    workspace (default around the part), camera (default the Javelin), constraints, roll and
    seed; ``time_limit`` (s) for the set cover. Raises the planner's errors (``TargetError``,
    ``WorkspaceError``, ``PlanError``...)."""
    from planner.coverage import plan_coverage

    targets = [build_target(part, spec) for spec in request["targets"]]
    workspace = build_workspace(request.get("workspace"), part)
    return plan_coverage(part, targets, workspace=workspace, occluders=tuple(occluders),
                         camera=build_camera(request.get("camera")),
                         constraints=build_constraints(request.get("constraints")),
                         roll=float(request.get("roll") or 0.0), seed=int(request.get("seed") or 0),
                         time_limit=time_limit, progress=progress)


def coverage_view_id(k: int) -> str:
    """The id of a coverage's ``k``-th chosen view (its GLB node starts with it too)."""
    return f"view_{k}"


def coverage_result(coverage_id: str, part_id: str, part: Any, cov: Any) -> dict[str, Any]:
    """The result document of a succeeded coverage (see ``service.models.CoverageResult``):
    ``Coverage.summary()`` with the ids, the part's units and an ``id`` per view."""
    summary = cov.summary()
    summary.pop("part", None)
    for k, view in enumerate(summary["views"]):
        view["id"] = coverage_view_id(k)
    return to_jsonable({"coverage_id": coverage_id, "part_id": part_id, "units": part.units,
                        **summary})


def coverage_glb(cov: Any) -> bytes:
    """The coverage as GLB (``planner.coverage.coverage_to_glb``): part, targets, viewing
    regions and a frustum node per view named by the targets it sees."""
    from planner.coverage import coverage_to_glb

    return bytes(coverage_to_glb(cov))


def coverage_viewpoints(doc: Mapping[str, Any]) -> list[dict[str, Any]]:
    """A coverage result's views as the viewpoints ``service.robotics.robot_program`` visits
    (id, kind ``coverage``, pose in part units)."""
    return [{"id": v["id"], "kind": "coverage", "component": None,
             "camera2object": v["camera2object"]} for v in doc.get("views") or ()]
