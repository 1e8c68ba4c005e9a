"""Pydantic models of every request and response body of the visplan API (``/v1``).

These are shared by the server and :mod:`service.client`; they depend on pydantic only.
"""

from __future__ import annotations

from datetime import datetime
from enum import Enum
from typing import Annotated, Any, Literal, Optional, Union

from pydantic import BaseModel, ConfigDict, Discriminator, Field, Tag

#: A finite coordinate, bounded so that geometry cannot overflow float64.
Coord = Annotated[float, Field(allow_inf_nan=False, ge=-1e9, le=1e9)]
Point3 = Annotated[list[Coord], Field(min_length=3, max_length=3)]
Vector3 = Annotated[list[float], Field(min_length=3, max_length=3)]


class PlanState(str, Enum):
    """State of a plan job: ``queued`` → ``running`` → ``succeeded`` | ``failed`` | ``canceled``."""

    queued = "queued"
    running = "running"
    succeeded = "succeeded"
    failed = "failed"
    canceled = "canceled"


class Problem(BaseModel):
    """An error, as ``application/problem+json`` (RFC 9457)."""

    model_config = ConfigDict(extra="allow", json_schema_extra={"examples": [{
        "type": "urn:visplan:problem:not-found", "title": "Not Found", "status": 404,
        "detail": "No plan 'pln_0123456789abcdef0123' (or it belongs to another API key). "
                  "List your plans with GET /v1/plans.",
        "instance": "/v1/plans/pln_0123456789abcdef0123"}]})

    type: str = Field("about:blank", description="URI naming the kind of problem.")
    title: str = Field(..., description="Short summary of the kind of problem.")
    status: int = Field(..., description="The HTTP status code.")
    detail: str = Field(..., description="What went wrong here and what to do about it.")
    instance: Optional[str] = Field(None, description="The request path.")
    kind: Optional[str] = Field(None, description="Machine-readable error code, e.g. "
                                "'unknown_face' or 'too_large'.")
    errors: Optional[list[dict[str, Any]]] = Field(
        None, description="Per-field validation errors (location, message, type).")


# ---------------------------------------------------------------------------------- parts
class Bounds(BaseModel):
    """Axis-aligned bounding box, in part units."""

    min: Vector3
    max: Vector3


class PartLinks(BaseModel):
    """Related resources of a part."""

    self: str
    faces: str
    mesh_glb: str


class PartInfo(BaseModel):
    """An uploaded part: digest, size, bounds, number of planar faces."""

    model_config = ConfigDict(json_schema_extra={"examples": [{
        "id": "prt_5b0c2f7e1e8a4c1d9f3a2b10", "sha256": "5b0c2f7e" + "0" * 56,
        "filename": "bracket.stl", "format": "stl", "units": "mm", "size_bytes": 68484,
        "triangle_count": 1368, "vertex_count": 686, "face_count": 42,
        "bounds": {"min": [0.0, 0.0, 0.0], "max": [80.0, 40.0, 25.0]}, "watertight": True,
        "default_workspace": {"min": [-80.0, -100.0, -107.5], "max": [160.0, 140.0, 132.5]},
        "created_at": "2024-05-01T12:00:00Z",
        "links": {"self": "/v1/parts/prt_5b0c2f7e1e8a4c1d9f3a2b10",
                  "faces": "/v1/parts/prt_5b0c2f7e1e8a4c1d9f3a2b10/faces",
                  "mesh_glb": "/v1/parts/prt_5b0c2f7e1e8a4c1d9f3a2b10/mesh.glb"}}]})

    id: str = Field(..., description="Part id; the same bytes (and units) give the same id.")
    sha256: str = Field(..., description="SHA-256 of the uploaded bytes.")
    filename: Optional[str] = None
    format: str = Field(..., description="File format the part was read as, e.g. 'stl'.")
    units: Optional[str] = Field(None, description="Length unit of the coordinates, if known.")
    size_bytes: int
    triangle_count: int
    vertex_count: int
    face_count: int = Field(..., description="Number of planar faces (see /faces).")
    bounds: Bounds
    watertight: bool
    default_workspace: Bounds = Field(..., description="The workspace of a plan of this part "
                                      "whose request gives none: a cube centred on the "
                                      "bounds, 3 times their largest extent on a side.")
    created_at: datetime
    links: PartLinks


class FaceInfo(BaseModel):
    """A planar face of a part: coplanar edge-connected triangles."""

    id: int = Field(..., description="Stable face id (same file, same ids); use as target.")
    normal: Vector3
    area: float
    centroid: Vector3
    loop_count: int = Field(..., description="Boundary loops: 1 outer boundary + holes.")
    triangle_count: int


class FacePage(BaseModel):
    """One page of a part's planar faces."""

    model_config = ConfigDict(json_schema_extra={"examples": [{
        "items": [{"id": 0, "normal": [0.0, 0.0, 1.0], "area": 3200.0,
                   "centroid": [40.0, 20.0, 25.0], "loop_count": 2, "triangle_count": 12}],
        "total": 42, "next_cursor": "eyJvIjogMX0"}]})

    items: list[FaceInfo]
    total: int
    next_cursor: Optional[str] = Field(None, description="Pass as ?cursor= for the next page.")


# ---------------------------------------------------------------------------------- plans
class FaceTarget(BaseModel):
    """Target = a planar face of the part, by id (see GET /v1/parts/{id}/faces)."""

    model_config = ConfigDict(extra="forbid")
    face_id: int = Field(..., ge=0, le=2**31 - 1)


class PolygonTarget(BaseModel):
    """Target = an explicit planar polygon in part coordinates, counter-clockwise seen from
    the front (the side the camera looks from), with optional holes."""

    model_config = ConfigDict(extra="forbid")
    polygon: list[Point3] = Field(..., min_length=3, max_length=4096)
    holes: list[Annotated[list[Point3], Field(min_length=3, max_length=4096)]] = Field(
        default_factory=list, max_length=64)


def _target_kind(value: Any) -> str | None:
    """Which target model a request's ``target`` is: by the key it carries."""
    if isinstance(value, FaceTarget):
        return "face_target"
    if isinstance(value, PolygonTarget):
        return "polygon_target"
    if isinstance(value, dict):
        if "face_id" in value:
            return "face_target"
        if "polygon" in value:
            return "polygon_target"
    return None


#: Tags of the tagged unions; validation errors leave them out of the field path they name.
UNION_TAGS = frozenset({"face_target", "polygon_target"})

#: A target: a face by id or an explicit polygon, told apart by the key given, so that a
#: validation error names the wrong field of the kind meant rather than of both kinds.
TargetSpec = Annotated[
    Union[Annotated[FaceTarget, Tag("face_target")],
          Annotated[PolygonTarget, Tag("polygon_target")]],
    Discriminator(_target_kind, custom_error_type="target_kind",
                  custom_error_message="a target needs either 'face_id' (a planar face of "
                  "the part) or 'polygon' (with optional 'holes')")]


class WorkspaceBox(BaseModel):
    """Axis-aligned box the camera may occupy, in part coordinates (min < max)."""

    model_config = ConfigDict(extra="forbid", populate_by_name=True)
    min: Point3
    max: Point3



# ----------------------------------------------------------------------------- viewpoints
_CAMERA_EXAMPLE: dict[str, Any] = {
    "name": "javelin-480x384", "width": 480, "height": 384,
    "focal_length_mm": 16.0, "pixel_size_mm": [0.013333333333333334, 0.0125],
    "f_number": 5.6, "focus_distance_mm": 250.0, "coc_mm": 0.025}

PositiveFloat = Annotated[float, Field(gt=0, le=1e9, allow_inf_nan=False)]


class AttachedSolidSpec(BaseModel):
    """A solid rigidly fixed to the camera (``planner.camera.BodySolid``), camera frame, m."""

    model_config = ConfigDict(extra="forbid")
    name: str = Field(..., max_length=128)
    shape: Literal["box", "cylinder"]
    dims: Annotated[list[PositiveFloat], Field(min_length=2, max_length=3)] = Field(
        ..., description="Box: size x, y, z; cylinder: radius, length (axis z); m.")
    origin: Annotated[list[Annotated[list[Coord], Field(min_length=4, max_length=4)]],
                      Field(min_length=4, max_length=4)] = Field(
        ..., description="4 x 4 solid2camera (centre frame in the OpenCV camera frame), m.")


class CameraBodySpec(BaseModel):
    """The camera's physical body (``planner.camera.CameraBody``), m, OpenCV camera frame: a
    box behind the lens and a lens cylinder on the optical axis ending at the optical centre,
    and optional solids fixed to the camera. Viewpoints whose body would meet the part are
    not offered."""

    model_config = ConfigDict(extra="forbid")
    body_size: Annotated[list[PositiveFloat], Field(min_length=3, max_length=3)] = Field(
        ..., description="Box size along camera x, y, z, m.")
    lens_radius: PositiveFloat = Field(..., description="m.")
    lens_length: PositiveFloat = Field(..., description="m.")
    attachments: Optional[Annotated[list[AttachedSolidSpec], Field(max_length=64)]] = None


class CameraSpec(BaseModel):
    """A pinhole camera, as ``planner.camera.Camera.to_dict`` writes it: image size and either
    a 3 x 3 ``camera_matrix`` (px) or ``focal_length_mm`` + ``pixel_size_mm``; optional
    distortion (OpenCV coefficients) and lens settings for the depth of field. Default (when
    left out): the seed's Javelin CCD, 480 x 384 px, 16 mm lens at f/5.6 focused at 250 mm."""

    model_config = ConfigDict(extra="forbid", json_schema_extra={"examples": [_CAMERA_EXAMPLE]})

    name: Optional[str] = Field(None, max_length=128)
    width: int = Field(..., ge=1, le=2048, description="Image width, px (at most 2048).")
    height: int = Field(..., ge=1, le=2048, description="Image height, px (at most 2048).")
    camera_matrix: Optional[Annotated[list[Annotated[list[Coord], Field(
        min_length=3, max_length=3)]], Field(min_length=3, max_length=3)]] = Field(
        None, description="[[fx, 0, cx], [0, fy, cy], [0, 0, 1]] in px.")
    dist_coeffs: Optional[Annotated[list[Coord], Field(max_length=12)]] = Field(
        None, description="OpenCV distortion (k1, k2, p1, p2[, k3[, k4, k5, k6[, s1..s4]]]).")
    focal_length_mm: Optional[PositiveFloat] = None
    pixel_size_mm: Optional[Union[PositiveFloat, Annotated[list[PositiveFloat], Field(
        min_length=1, max_length=2)]]] = None
    principal_point: Optional[Annotated[list[Coord], Field(min_length=2, max_length=2)]] = None
    f_number: Optional[PositiveFloat] = None
    focus_distance_mm: Optional[PositiveFloat] = None
    coc_mm: Optional[PositiveFloat] = None
    body: Optional[CameraBodySpec] = Field(
        None, description="The camera's body (m); left out or null: none, not checked.")

    def to_planner(self) -> dict[str, Any]:
        """The dict for ``Camera.from_dict`` (unset fields left out)."""
        return self.model_dump(exclude_none=True)


class ConstraintsSpec(BaseModel):
    """Optical constraints on the viewpoints (``planner.viewpoints.ViewConstraints``); each
    left out (or null/false) is off."""

    model_config = ConfigDict(extra="forbid", json_schema_extra={"examples": [{
        "fov_margin_px": 10.0, "min_px_per_unit": 2.0, "depth_of_field": True,
        "max_angle_deg": 60.0}]})

    fov_margin_px: Optional[Annotated[float, Field(ge=0, le=1e6, allow_inf_nan=False)]] = Field(
        None, description="The whole target inside the image, this far (px) from its edge.")
    min_px_per_unit: Optional[Annotated[float, Field(ge=0, le=1e6, allow_inf_nan=False)]] = Field(
        None, description="Resolution: at least this many pixels per part unit over the target.")
    depth_of_field: bool = Field(False, description="The target within the lens's focus limits.")
    max_angle_deg: Optional[Annotated[float, Field(ge=0, le=90, allow_inf_nan=False)]] = Field(
        None, description="Largest angle between view direction and target normal.")
    unit_mm: Optional[Annotated[float, Field(gt=0, le=1e6, allow_inf_nan=False)]] = Field(
        None, description="One part unit in mm (default: from the part's units, else mm).")

_PLAN_EXAMPLE: dict[str, Any] = {
    "part_id": "prt_5b0c2f7e1e8a4c1d9f3a2b10",
    "target": {"face_id": 3},
    "workspace": {"min": [-200.0, -200.0, 0.0], "max": [200.0, 200.0, 300.0]},
    "prune_depth": None,
    "occluder_part_ids": [],
}


class PlanRequest(BaseModel):
    """A viewing-region computation: part, target, workspace and extra occluders."""

    model_config = ConfigDict(extra="forbid", json_schema_extra={"examples": [_PLAN_EXAMPLE]})

    part_id: str = Field(..., min_length=1, max_length=64)
    target: TargetSpec
    workspace: Optional[WorkspaceBox] = Field(
        None, description="Default: a box around the part several times its size.")
    prune_depth: Optional[int] = Field(
        None, ge=1, le=64, description="Prune the decomposition trees below this depth: a "
        "conservative region, computed faster (null: exact).")
    occluder_part_ids: list[Annotated[str, Field(min_length=1, max_length=64)]] = Field(
        default_factory=list, max_length=32,
        description="Extra occluders (fixtures), as ids of parts you uploaded.")
    camera: Optional[CameraSpec] = Field(
        None, description="Camera for the viewpoints (default: the Javelin 480 x 384 CCD).")
    constraints: Optional[ConstraintsSpec] = Field(
        None, description="Optical constraints on the viewpoints.")
    roll: Optional[Annotated[float, Field(ge=-7.0, le=7.0, allow_inf_nan=False)]] = Field(
        None, description="Roll (rad) of every viewpoint's camera about its optical axis "
        "(default 0).")
    viewpoints: Optional[bool] = Field(
        None, description="Compute comfortable and critical viewpoints. Default (null): yes "
        "when camera, constraints or roll is given; true: also with the default camera; "
        "false: never.")


class Progress(BaseModel):
    """How far a job got: fraction in [0, 1] and the current stage."""

    fraction: float = Field(..., ge=0.0, le=1.0)
    stage: str


class PlanError(BaseModel):
    """Why a job failed: a machine-readable kind and a message."""

    kind: str
    message: str


class Timings(BaseModel):
    """Timestamps and durations of a job, in seconds."""

    created_at: datetime
    started_at: Optional[datetime] = None
    finished_at: Optional[datetime] = None
    queued_seconds: Optional[float] = Field(None, description="From creation to the last start.")
    run_seconds: Optional[float] = Field(None, description="Of the last attempt.")
    planner: dict[str, float] = Field(default_factory=dict,
                                      description="The planner's own timings (s), once done.")


class PlanLinks(BaseModel):
    """Related resources of a plan."""

    self: str
    part: str
    cancel: str
    result: str
    regions_glb: str


_STATUS_EXAMPLE: dict[str, Any] = {
    "id": "pln_0123456789abcdef0123", "status": "running", "part_id": _PLAN_EXAMPLE["part_id"],
    "progress": {"fraction": 0.4, "stage": "occluded regions"}, "attempts": 1,
    "timings": {"created_at": "2024-05-01T12:00:00Z", "started_at": "2024-05-01T12:00:01Z",
                "finished_at": None, "queued_seconds": 1.0, "run_seconds": 2.5, "planner": {}},
    "error": None, "notes": [], "request": _PLAN_EXAMPLE,
    "links": {"self": "/v1/plans/pln_0123456789abcdef0123",
              "part": "/v1/parts/prt_5b0c2f7e1e8a4c1d9f3a2b10",
              "cancel": "/v1/plans/pln_0123456789abcdef0123/cancel",
              "result": "/v1/plans/pln_0123456789abcdef0123/result",
              "regions_glb": "/v1/plans/pln_0123456789abcdef0123/regions.glb"}}


class PlanStatus(BaseModel):
    """A plan job: state, progress, timings, error and links."""

    model_config = ConfigDict(json_schema_extra={"examples": [_STATUS_EXAMPLE]})

    id: str
    status: PlanState
    part_id: str
    progress: Progress
    attempts: int = Field(..., description="How many times a worker started the job.")
    timings: Timings
    error: Optional[PlanError] = None
    notes: list[str] = Field(default_factory=list,
                             description="History of lost attempts and retries.")
    request: PlanRequest
    links: PlanLinks


class PlanPage(BaseModel):
    """One page of plans, newest first."""

    model_config = ConfigDict(json_schema_extra={"examples": [{
        "items": [_STATUS_EXAMPLE], "next_cursor": "eyJzIjogNDJ9"}]})

    items: list[PlanStatus]
    next_cursor: Optional[str] = Field(None, description="Pass as ?cursor= for the next page.")


class ComponentInfo(BaseModel):
    """A connected component of the viewing region (one window onto the target)."""

    model_config = ConfigDict(extra="allow")
    index: int
    volume: float
    centroid: Optional[Vector3] = None


class RegionInfo(BaseModel):
    """A region (viewing or occluded) of a plan: volume and, for the viewing one, components."""

    model_config = ConfigDict(extra="allow")
    volume: float
    components: list[ComponentInfo] = Field(default_factory=list)


class BoundingFeature(BaseModel):
    """The feature nearest a viewpoint that bounds its clearance."""

    model_config = ConfigDict(extra="allow")
    part: Optional[str] = Field(None, description="'part' or the occluder it belongs to.")
    face_id: Optional[int] = None


class ViewpointInfo(BaseModel):
    """A candidate camera placement (``planner.viewpoints.Viewpoint.to_dict``): position and
    pose in part coordinates, OpenCV camera frame (z forward through the target centre,
    x right, y down)."""

    model_config = ConfigDict(extra="allow", json_schema_extra={"examples": [{
        "id": "c0-comfortable", "kind": "comfortable", "component": 0,
        "position": [69.9, -19.7, 221.5], "clearance": 16.7, "distance": 206.3,
        "bounding_feature": {"part": "part", "face_id": 19}, "bounded_by": ["occlusion"],
        "camera2object": [[0.95, 0.30, -0.10, 69.9], [0.32, -0.90, 0.29, -19.7],
                          [0.0, -0.30, -0.95, 221.5], [0.0, 0.0, 0.0, 1.0]],
        "constraints": {}, "exit_direction": [0.93, 0.37, 0.0]}]})

    id: str = Field(..., description="'c{component}-{kind}'; use in .../viewpoints/{vid}.")
    kind: str = Field(..., description="'comfortable' or 'critical'.")
    component: int
    position: Vector3
    clearance: float = Field(..., description="The smaller of the distance to the viewing "
                             "region's boundary and body_clearance, part units.")
    distance: Optional[float] = Field(None, description="From the target centre, part units.")
    bounding_feature: Optional[BoundingFeature] = None
    bounded_by: list[str] = Field(default_factory=list)
    camera2object: list[list[float]] = Field(..., description="4 x 4 pose, camera to part.")
    constraints: dict[str, Any] = Field(default_factory=dict)
    exit_direction: Optional[list[float]] = None
    body_clearance: Optional[float] = Field(
        None, description="Distance of the camera body to the part and occluders, part units.")


class WindowStats(BaseModel):
    """How a plan through windows went (``plan.stats["windows"]``)."""

    model_config = ConfigDict(extra="allow")
    separator_face: Optional[int] = Field(None, description="The face the windows lie in.")
    windows: int = Field(0, description="Window regions planned.")
    chimneys: int = Field(0, description="Windows that needed chimney stages.")
    occluders_reached: int = Field(0, description="Occluders reached through the windows.")


class SplitStats(BaseModel):
    """How a plan split by a partly separating face went (``plan.stats["split"]``;
    ``planner.window_regions.find_split``)."""

    model_config = ConfigDict(extra="allow")
    face: int = Field(..., description="The face whose plane split the workspace.")
    part: str = Field(..., description="The part that face belongs to.")
    far_fraction: float = Field(..., description="Fraction of the workspace in front of the "
                                "target that lies beyond the plane.")
    far_regions: int = Field(..., description="Convex regions of the far side (through the "
                             "face's windows).")
    near_regions: int = Field(..., description="Convex regions of the near side.")
    far_selection: dict[str, str] = Field(default_factory=dict, description="Per part: the "
                                          "face set used on the far side.")
    near_selection: dict[str, str] = Field(default_factory=dict, description="Per part: the "
                                           "face set used on the near side.")


class CellsRefined(BaseModel):
    """How the cells whose probes disagreed were resolved (``planner.cells``)."""

    model_config = ConfigDict(extra="allow")
    rounds: int = Field(..., description="Refinement rounds run.")
    faces_added: int = Field(..., description="Faces whose exact occluded regions were added.")


class PlanStats(BaseModel):
    """The planner's counters and timings (``plan.stats``). Planner versions may add keys;
    these are the ones this version writes."""

    model_config = ConfigDict(extra="allow")
    triangles: Optional[int] = Field(None, description="Triangles of the part and occluders.")
    faces: Optional[int] = Field(None, description="Planar faces of the part and occluders.")
    occluding_faces: Optional[int] = Field(None, description="Faces kept as occluders.")
    face_selection: dict[str, str] = Field(
        default_factory=dict, description="Per part: the face set used (all, front-facing, "
        "back-facing, silhouette, prisms: the convex prisms of a part that is a right prism, or "
        "covered: none, the target lies under or inside material and nothing sees it).")
    face_jobs: Optional[int] = None
    faces_hidden: Optional[int] = Field(None, description="Faces culled as hidden: behind a convex piece "
                                                          "of material, or (a plan whose cells are labelled) "
                                                          "inside a nearer face's occluded region.")
    faces_unreaching: Optional[int] = Field(
        None, description="Face jobs left out because their occluded regions cannot reach what "
                          "the largest faces' regions left visible.")
    windows: Optional[WindowStats] = Field(None, description="Null unless planned through "
                                           "windows.")
    split: Optional[SplitStats] = Field(None, description="Null unless the workspace was "
                                        "split by a partly separating face (off by default).")
    decomposition: Optional[str] = Field(None, description="How occluders were decomposed.")
    tree_faces: Optional[int] = None
    target_pieces: Optional[int] = Field(None, description="Convex pieces of the target.")
    target_whole: Optional[bool] = Field(
        None, description="The occluded regions were made for the whole target with holes, a "
                          "region per occluder, rather than for each convex piece of it.")
    convex_regions: Optional[int] = None
    chunks_here: Optional[int] = Field(
        None, description="Chunks of convex regions the planning process made itself while a "
                          "new worker pool was starting (0 when none was starting).")
    solids_removed: Optional[int] = None
    slivers_dropped: Optional[int] = None
    components_filled: Optional[int] = None
    cells_uncertain: Optional[int] = Field(None, description="Cells still unsure after "
                                           "refinement (counted occluded); 0 in every test sweep.")
    cells_refined: Optional[CellsRefined] = Field(None, description="Refinement of the cells "
                                                  "whose probes disagreed (planner.cells).")
    silhouette_fallback: Optional[int] = Field(
        None, description="> 0: cells could not be labelled and the plan started again.")
    regions_restored: Optional[int] = Field(
        None, description="Occluded regions that the union of regions had lost, found by probing "
                          "the exact regions inside the viewing region, and subtracted again "
                          "(planner.csg.lost); 0 when the union lost nothing.")
    prune_depth: Optional[int] = None
    volume_given_up_bound: Optional[float] = None
    timings_s: dict[str, float] = Field(default_factory=dict,
                                        description="Seconds per stage (faces, convex_regions, "
                                        "union, difference, total).")


class CameraInfo(BaseModel):
    """The camera of a plan's viewpoints (``planner.camera.Camera.to_dict``)."""

    model_config = ConfigDict(extra="allow")
    name: Optional[str] = None
    width: int
    height: int
    camera_matrix: list[list[float]] = Field(..., description="3 x 3, px.")
    dist_coeffs: list[float] = Field(default_factory=list)
    focal_length_mm: Optional[float] = None
    pixel_size_mm: Optional[list[float]] = None
    f_number: Optional[float] = None
    focus_distance_mm: Optional[float] = None
    coc_mm: Optional[float] = None
    body: Optional[CameraBodySpec] = Field(
        None, description="The body kept clear of the part (m); with the default camera, the "
        "Javelin's body and the default cell's gripper (crr at the default camera2gripper).")


class ViewpointInfeasible(BaseModel):
    """A component (and viewpoint kind) where no viewpoint met every constraint."""

    model_config = ConfigDict(extra="allow")
    component: int
    kind: str
    conflicts: list[list[str]] = Field(default_factory=list,
                                       description="Sets of constraints that cannot hold "
                                       "together.")
    satisfiable_alone: dict[str, Any] = Field(default_factory=dict)
    message: str = ""


class ConvexNode(BaseModel):
    """A node of a face loop's convex decomposition tree."""

    model_config = ConfigDict(extra="allow")
    kind: str = Field(..., description="'material' or 'hole'.")
    depth: int
    vertices: int
    area: float
    children: list["ConvexNode"] = Field(default_factory=list)


class LoopNode(BaseModel):
    """A node of a face's loop tree (outer boundary, holes, islands in holes)."""

    model_config = ConfigDict(extra="allow")
    kind: str = Field(..., description="'material' or 'hole'.")
    level: int
    face_id: Optional[int] = None
    vertices: int
    area: float
    convex_tree: Optional[ConvexNode] = None
    children: list["LoopNode"] = Field(default_factory=list)


class DecompositionTree(BaseModel):
    """The decomposition of one occluding face set."""

    model_config = ConfigDict(extra="allow")
    face_ids: list[int]
    loop_tree: LoopNode
    loops: int
    convex_nodes: int
    depth: int


class Decomposition(BaseModel):
    """The decomposition trees of the occluding faces."""

    model_config = ConfigDict(extra="allow")
    method: Optional[str] = None
    trees: list[DecompositionTree] = Field(default_factory=list)


class SummaryPart(BaseModel):
    """The part as the planner saw it."""

    model_config = ConfigDict(extra="allow")
    name: Optional[str] = None
    sha256: Optional[str] = None
    units: Optional[str] = None
    triangles: int
    faces: int
    watertight: bool


class SummaryTarget(BaseModel):
    """The target as planned: polygon, holes, normal, centroid, area (part units)."""

    model_config = ConfigDict(extra="allow")
    face_id: Optional[int] = None
    polygon: list[list[float]]
    holes: list[list[list[float]]] = Field(default_factory=list)
    normal: list[float]
    centroid: list[float]
    area: float
    convex_pieces: Optional[int] = None


class SummaryComponent(BaseModel):
    """A viewing-region component with its bounding box."""

    model_config = ConfigDict(extra="allow")
    index: int
    volume: float
    centroid: Optional[list[float]] = None
    bounds: Optional[list[list[float]]] = Field(None, description="[min, max].")


class SummaryRegion(BaseModel):
    """A region's volume (and, for the viewing one, watertightness and components)."""

    model_config = ConfigDict(extra="allow")
    volume: float
    watertight: Optional[bool] = None
    components: list[SummaryComponent] = Field(default_factory=list)


class SummaryRegions(BaseModel):
    """The viewing and occluded regions."""

    model_config = ConfigDict(extra="allow")
    visible: SummaryRegion
    occluded: SummaryRegion


class PlanSummary(BaseModel):
    """``planner.exchange.plan_summary`` without its decomposition (that is the result's
    top-level ``decomposition``)."""

    model_config = ConfigDict(extra="allow")
    part: Optional[SummaryPart] = None
    target: Optional[SummaryTarget] = None
    workspace: Optional[Bounds] = None
    regions: Optional[SummaryRegions] = None
    stats: Optional[PlanStats] = None
    warnings: list[str] = Field(default_factory=list)
    prune_depth: Optional[int] = None
    volume_given_up_bound: Optional[float] = None


class PlanResult(BaseModel):
    """The result of a succeeded plan: regions with volumes and components, stats, warnings,
    and the planner's full summary."""

    model_config = ConfigDict(json_schema_extra={"examples": [{
        "plan_id": "pln_0123456789abcdef0123", "part_id": _PLAN_EXAMPLE["part_id"],
        "units": "mm",
        "visible_region": {"volume": 123456.7, "components": [
            {"index": 0, "volume": 100000.0, "centroid": [0.0, 0.0, 150.0]},
            {"index": 1, "volume": 23456.7, "centroid": [50.0, 0.0, 150.0]}]},
        "occluded_region": {"volume": 654321.0, "components": []},
        "stats": {"total_s": 1.9}, "warnings": [], "summary": {}}]})

    plan_id: str
    part_id: str
    units: Optional[str] = None
    visible_region: RegionInfo
    occluded_region: RegionInfo
    stats: PlanStats = Field(default_factory=lambda: PlanStats.model_validate({}))
    warnings: list[str] = Field(default_factory=list)
    prune_depth: Optional[int] = None
    camera: Optional[CameraInfo] = Field(
        None, description="The camera of the viewpoints (Camera.to_dict), when computed.")
    viewpoints: Optional[list["ViewpointInfo"]] = Field(
        None, description="Comfortable and critical viewpoints per component (null when the "
        "request asked for none).")
    viewpoints_infeasible: list[ViewpointInfeasible] = Field(
        default_factory=list, description="Components (and kinds) where no viewpoint met "
        "every constraint, with the conflicting constraints.")
    volume_given_up_bound: Optional[float] = Field(
        None, description="With prune_depth: a bound on the viewing volume given up.")
    decomposition: Optional[Decomposition] = Field(
        None, description="The decomposition trees of the occluding faces (method, trees).")
    summary: PlanSummary = Field(default_factory=PlanSummary,
                                    description="planner.exchange.plan_summary (its decomposition "
                                    "trees are the top-level 'decomposition').")


class Health(BaseModel):
    """Liveness or readiness report."""

    model_config = ConfigDict(json_schema_extra={"examples": [{
        "status": "ok", "checks": {"store": "ok", "executor": "ok"}}]})

    status: str
    checks: dict[str, str] = Field(default_factory=dict)


# ----------------------------------------------------------------------------- robots
Row4 = Annotated[list[Coord], Field(min_length=4, max_length=4)]
Matrix4 = Annotated[list[Row4], Field(min_length=4, max_length=4,
                                      description="4 x 4 homogeneous transform, row-major "
                                      "nested list; a2b @ p_a = p_b; metres.")]
_EYE: Any = [[1.0, 0.0, 0.0, 0.0], [0.0, 1.0, 0.0, 0.0], [0.0, 0.0, 1.0, 0.0], [0.0, 0.0, 0.0, 1.0]]


class Origin(BaseModel):
    """A URDF origin: translation (m) and roll-pitch-yaw (rad)."""

    model_config = ConfigDict(extra="allow")
    xyz: list[float]
    rpy: list[float]


class JointInfo(BaseModel):
    """A URDF-like joint: frames, axis, limits (m or rad), speed and acceleration limits."""

    model_config = ConfigDict(extra="allow")
    name: str
    type: str = Field(..., description="'prismatic' or 'revolute'.")
    parent: Optional[str] = None
    child: Optional[str] = None
    origin: Optional[Origin] = None
    axis: Optional[list[float]] = None
    lower: Optional[float] = None
    upper: Optional[float] = None
    max_velocity: Optional[float] = None
    max_acceleration: Optional[float] = None
    effort: Optional[float] = None
    note: Optional[str] = None


class FixedFrame(BaseModel):
    """A fixed frame of the robot (flange, gripper centre point)."""

    model_config = ConfigDict(extra="allow")
    joint: Optional[str] = Field(None, description="The fixed joint that places the frame "
                                 "(as in the URDF).")
    parent: Optional[str] = None
    child: Optional[str] = None
    origin: Optional[Origin] = None
    note: Optional[str] = None


class ControllerInfo(BaseModel):
    """A ros2_control controller of the robot and the joints it commands."""

    model_config = ConfigDict(extra="allow")
    name: str
    joints: list[str]


class RobotCameraInfo(BaseModel):
    """The mounted camera's solids for collision checks: overrides of the planner's camera
    body (m, OpenCV camera frame), or only a note that the planner's body is used."""

    model_config = ConfigDict(extra="allow")
    body_size: Optional[list[float]] = None
    lens_radius: Optional[float] = None
    lens_length: Optional[float] = None
    note: Optional[str] = None


class RobotInfo(BaseModel):
    """A robot description (the shipped JSON file, plus ``joint_names`` in program order)."""

    model_config = ConfigDict(extra="allow")
    name: str
    title: Optional[str] = None
    joint_names: list[str]
    joints: list[JointInfo] = Field(default_factory=list)
    description: Optional[str] = None
    sources: list[str] = Field(default_factory=list)
    units: dict[str, str] = Field(default_factory=dict, description="e.g. length m, angle rad.")
    world_frame: Optional[str] = None
    flange: Optional[FixedFrame] = None
    gripper_frame: Optional[FixedFrame] = None
    gripper: Optional[JointInfo] = None
    gripper_body_link: Optional[str] = Field(None, description="The URDF link of the gripper "
                                             "housing.")
    controllers: list[ControllerInfo] = Field(default_factory=list)
    camera: Optional[RobotCameraInfo] = None
    home: dict[str, float] = Field(default_factory=dict, description="Joint values at home.")


class RobotList(BaseModel):
    """The robot descriptions this server can program."""

    model_config = ConfigDict(json_schema_extra={"examples": [{"items": [{
        "name": "crr", "title": "IBM Clean Room Robot (CRR), one manipulator",
        "joint_names": ["x", "y", "z", "yaw", "pitch", "roll", "gripper"], "joints": []}]}]})
    items: list[RobotInfo]


class PosePair(BaseModel):
    """One calibration station: the gripper pose the robot reports (world = robot base) and
    the calibration target's pose seen by the camera (e.g. from solvePnP)."""

    model_config = ConfigDict(extra="forbid")
    gripper2base: Matrix4 = Field(..., description="Gripper pose in the robot base (world).")
    target2camera: Matrix4 = Field(..., description="Calibration target in the camera frame.")


class HandEyeRequest(BaseModel):
    """Eye-in-hand calibration from at least three pose pairs with rotations about at least
    two non-parallel axes."""

    model_config = ConfigDict(extra="forbid", json_schema_extra={"examples": [{
        "pairs": [{"gripper2base": _EYE, "target2camera": _EYE}] * 3, "method": "tsai"}]})
    pairs: list[PosePair] = Field(..., min_length=1, max_length=500)
    method: Literal["tsai", "park", "horaud", "andreff", "daniilidis"] = Field(
        "tsai", description="OpenCV calibrateHandEye method (Tsai-Lenz by default).")


class HandEyeResponse(BaseModel):
    """The hand-eye transform and how well the pose pairs agree with it."""

    model_config = ConfigDict(extra="allow", json_schema_extra={"examples": [{
        "camera2gripper": _EYE, "target2world": _EYE, "method": "tsai", "n_poses": 12,
        "residuals": {"target_translation_rms": 1e-4, "target_rotation_rms_deg": 0.01},
        "per_pose": [], "warnings": []}]})
    camera2gripper: list[list[float]]
    target2world: list[list[float]] = Field(..., description="The target in the robot base.")
    method: str
    n_poses: int
    residuals: dict[str, Optional[float]]
    per_pose: list[dict[str, Optional[float]]] = Field(default_factory=list)
    warnings: list[str] = Field(default_factory=list)


class LocalizationRequest(BaseModel):
    """Object pose from one image: features in the object frame and their image positions;
    with ``gripper2world`` and ``camera2gripper`` also the object in the world (eq. 4)."""

    model_config = ConfigDict(extra="forbid", json_schema_extra={"examples": [{
        "camera": _CAMERA_EXAMPLE,
        "object_points": [[0, 0, 0], [0.04, 0, 0], [0.04, 0.03, 0], [0, 0.03, 0]],
        "image_points": [[200.5, 150.2], [300.1, 152.0], [298.7, 230.4], [201.9, 228.8]],
        "visible_normal": [0, 0, 1]}]})
    camera: Optional[CameraSpec] = Field(None, description="Default: the Javelin CCD.")
    object_points: list[Point3] = Field(..., min_length=4, max_length=10000)
    image_points: list[Annotated[list[Coord], Field(min_length=2, max_length=2)]] = Field(
        ..., min_length=4, max_length=10000, description="Pixels, same order.")
    visible_normal: Optional[Point3] = Field(
        None, description="Object-frame normal of the seen side (planar features).")
    gripper2world: Optional[Matrix4] = None
    camera2gripper: Optional[Matrix4] = None
    prior_object2world: Optional[Matrix4] = Field(
        None, description="Rough expected pose, to break a planar ambiguity.")


class LocalizationResponse(BaseModel):
    """The object pose in the camera (and in the world when the gripper pose was given)."""

    model_config = ConfigDict(extra="allow", json_schema_extra={"examples": [{
        "object2camera": _EYE, "object2world": None, "rms_px": 0.02, "planar": True,
        "chosen_by": "only_valid", "ambiguous": False, "alternatives": [], "n_points": 6}]})
    object2camera: list[list[float]]
    object2world: Optional[list[list[float]]] = None
    rms_px: Optional[float] = None
    planar: bool
    chosen_by: str
    ambiguous: bool
    alternatives: list[dict[str, Any]] = Field(default_factory=list)
    n_points: int


class RosDuration(BaseModel):
    """ROS 2 ``builtin_interfaces/Duration`` (and ``Time``): whole seconds and nanoseconds."""

    model_config = ConfigDict(extra="forbid")
    sec: int
    nanosec: int = Field(..., ge=0, lt=1_000_000_000)


class RosHeader(BaseModel):
    """ROS 2 ``std_msgs/Header``: ``stamp`` 0 means "start on receipt"."""

    model_config = ConfigDict(extra="forbid")
    stamp: RosDuration
    frame_id: str


class RosTrajectoryPoint(BaseModel):
    """``trajectory_msgs/JointTrajectoryPoint``: positions (m, rad), velocities (m/s, rad/s),
    accelerations (m/s^2, rad/s^2), effort (empty: not commanded), time_from_start."""

    model_config = ConfigDict(extra="forbid")
    positions: list[float]
    velocities: list[float]
    accelerations: list[float]
    effort: list[float]
    time_from_start: RosDuration


class RosJointTrajectory(BaseModel):
    """Exactly a ``trajectory_msgs/msg/JointTrajectory`` (ROS 2): no other field."""

    model_config = ConfigDict(extra="forbid")
    header: RosHeader
    joint_names: list[str]
    points: list[RosTrajectoryPoint]


class ControllerTrajectory(BaseModel):
    """One ros2_control controller's part of the program: send ``joint_trajectory`` as the
    goal of its ``/<name>/follow_joint_trajectory`` action (or publish it on
    ``/<name>/joint_trajectory``)."""

    model_config = ConfigDict(extra="forbid")
    name: str = Field(..., description="Controller name, e.g. arm_controller.")
    action_type: str = Field(..., description="control_msgs/action/FollowJointTrajectory")
    message_type: str = Field(..., description="trajectory_msgs/msg/JointTrajectory")
    joint_trajectory: RosJointTrajectory


class ProgramWaypoint(BaseModel):
    """A point where the robot is at rest: ``start``, ``approach:<view>``, ``view:<view>``,
    ``retreat:<view>``, ``home`` (and ``retreat_up:<view>``, ``travel:<view>`` on a detour);
    with per controller the index of its point (null where that controller holds still
    without one), and where the camera is there and on the way there."""

    model_config = ConfigDict(extra="forbid")
    label: str
    time_from_start: RosDuration
    indices: dict[str, Optional[int]]
    camera2object: Optional[list[list[float]]] = Field(
        None, description="The camera's pose (OpenCV axes) at this point in the part's frame, "
        "4 x 4, translation in part units: the frame of the plan's viewpoints.")
    camera_track: Optional[list[list[float]]] = Field(
        None, description="The camera's positions (part frame and units) at the program's "
        "samples on the move that ends here, from the previous waypoint's position (empty for "
        "the first); the moves are in joint space, so the track need not be straight.")


class ReachError(BaseModel):
    """Why a viewpoint is unreachable: the failing joint, the value it would need, its
    limits."""

    model_config = ConfigDict(extra="allow")
    kind: str
    message: str
    joint: Optional[str] = None
    value: Optional[float] = None
    lower: Optional[float] = None
    upper: Optional[float] = None


class ViewReach(BaseModel):
    """Whether the robot reaches a viewpoint: its joints, or the joint that fails."""

    model_config = ConfigDict(extra="allow")
    id: str
    kind: Optional[str] = None
    component: Optional[int] = None
    reachable: bool
    joints: Optional[list[float]] = None
    camera_roll: Optional[float] = Field(None, description="Roll (rad) added about the axis.")
    clearance: Optional[float] = Field(
        None, description="Smallest distance (m) of the robot's and camera's bodies to the part "
        "at the view (-1: a body inside it).")
    path: Optional[str] = Field(
        None, description="How the program gets there: straight, or detour (retreat, travel, "
        "approach).")
    error: Optional[ReachError] = Field(
        None, description="Unreachable: kind (unreachable: joint limits; collision: the bodies "
        "meet the part, message says where), message, joint, value, lower, upper.")
    camera2object: Optional[list[list[float]]] = Field(
        None, description="Reachable: the camera pose used, in the object frame (4 x 4, "
        "metres), the camera roll included.")
    gripper2world: Optional[list[list[float]]] = Field(
        None, description="Reachable: the gripper pose in the robot base (4 x 4, metres).")
    margin: Optional[float] = Field(
        None, description="Reachable: smallest distance of an arm joint from its limits, as a "
        "fraction of its range.")


class RobotProgram(BaseModel):
    """A joint program visiting the plan's reachable viewpoints (approach, view with dwell,
    retreat): per controller exactly one ROS 2 ``trajectory_msgs/msg/JointTrajectory``
    (``controllers``), and beside them the waypoints, the views (reachable or why not), the
    frames and the units."""

    model_config = ConfigDict(extra="forbid", json_schema_extra={"examples": [{
        "format": "visplan-robot-program/2", "robot": "crr", "plan_id": "pln_0123",
        "frame_id": "world",
        "controllers": [{
            "name": "arm_controller", "action_type": "control_msgs/action/FollowJointTrajectory",
            "message_type": "trajectory_msgs/msg/JointTrajectory",
            "joint_trajectory": {
                "header": {"stamp": {"sec": 0, "nanosec": 0}, "frame_id": "world"},
                "joint_names": ["x", "y", "z", "yaw", "pitch", "roll"],
                "points": [{"positions": [0.6, 0.4, 0.45, 0, 0, 0],
                            "velocities": [0, 0, 0, 0, 0, 0],
                            "accelerations": [0, 0, 0, 0, 0, 0], "effort": [],
                            "time_from_start": {"sec": 0, "nanosec": 0}}]}}],
        "waypoints": [{"label": "start", "time_from_start": {"sec": 0, "nanosec": 0},
                       "indices": {"arm_controller": 0}}],
        "views": [{"id": "c0-comfortable", "reachable": False, "error": {
            "kind": "unreachable", "joint": "z", "value": 0.71, "lower": 0.0, "upper": 0.6,
            "message": "..."}}],
        "object2world": _EYE, "camera2gripper": _EYE, "metres_per_part_unit": 0.001,
        "units_source": "part units 'mm'", "duration": 0.0,
        "units": {"prismatic": "m, m/s, m/s^2", "revolute": "rad, rad/s, rad/s^2", "time": "s"}}]})
    format: str = Field(..., description="visplan-robot-program/2")
    robot: str
    plan_id: Optional[str] = None
    coverage_id: Optional[str] = Field(None, description="A coverage's program: its id.")
    frame_id: str = Field(..., description="The robot's fixed frame (header.frame_id).")
    controllers: list[ControllerTrajectory]
    waypoints: list[ProgramWaypoint] = Field(default_factory=list)
    views: list[ViewReach]
    object2world: list[list[float]]
    camera2gripper: list[list[float]]
    metres_per_part_unit: float
    units_source: str
    duration: float = Field(..., description="s")
    units: dict[str, str]
    collision: Optional[dict[str, Any]] = Field(
        None, description="What the moves were checked against: checked, margin (m), obstacles, "
        "bodies (link/solid), method.")
    planning_scene: Optional[dict[str, Any]] = Field(
        None, description="message_type (moveit_msgs/msg/CollisionObject) and collision_objects: "
        "the part (id part) and occluders (occluder_<i>) as meshes in metres at object2world, "
        "operation ADD.")
    tour: Optional["TourInfo"] = Field(
        None, description="A coverage's program (issue 17): the order the reachable views are "
        "visited in, chosen for the least travel time; null for a plan's program (the "
        "viewpoints' order).")


class TourInfo(BaseModel):
    """The visiting order of a coverage's views (``robot_adapter.tour.order_views``): the
    open travelling-salesman path from the robot's home through the views' approach poses,
    with the synchronised trapezoid move times the program uses."""

    model_config = ConfigDict(extra="forbid")
    order: list[str] = Field(..., description="View ids (view_<k>) in visiting order.")
    travel_time_s: float = Field(..., description="Moves between the views in this order, s "
                                 "(approach, dwell and retreat are the same in any order).")
    given_order_travel_time_s: float = Field(..., description="The same for the views' order, s.")
    method: str = Field(..., description="Exact (Held-Karp) up to 8 views, else nearest "
                        "neighbour + 2-opt.")


# ----------------------------------------------------------------------------- coverages
_COVERAGE_EXAMPLE: dict[str, Any] = {
    "part_id": "prt_5b0c2f7e1e8a4c1d9f3a2b10",
    "targets": [{"face_id": 3},
                {"polygon": [[100, 40, 20], [100, 60, 20], [100, 60, 40], [100, 40, 40]]}],
    "workspace": {"min": [-100.0, -100.0, -100.0], "max": [200.0, 200.0, 260.0]},
    "occluder_part_ids": [],
}


class CoverageRequest(BaseModel):
    """An inspection coverage (issue 17): the fewest viewpoints that together see every
    target (2-30 faces or polygons), each target wholly seen under the optical constraints;
    the robot tour is ``.../robot-program``."""

    model_config = ConfigDict(extra="forbid", json_schema_extra={"examples": [_COVERAGE_EXAMPLE]})

    part_id: str = Field(..., min_length=1, max_length=64)
    targets: list[TargetSpec] = Field(
        ..., min_length=2, max_length=30, description="2 to 30 targets; every index in the "
        "result (a view's targets, an unseen target) is into this list.")
    workspace: Optional[WorkspaceBox] = Field(
        None, description="Default: a box around the part several times its size.")
    occluder_part_ids: list[Annotated[str, Field(min_length=1, max_length=64)]] = Field(
        default_factory=list, max_length=32,
        description="Extra occluders (fixtures), as ids of parts you uploaded.")
    camera: Optional[CameraSpec] = Field(
        None, description="Camera of the views (default: the Javelin 480 x 384 CCD). Its body "
        "is not checked at the views; the robot program checks the robot's and camera's bodies.")
    constraints: Optional[ConstraintsSpec] = Field(
        None, description="Optical constraints, for every target of a view; every target of a "
        "view is always inside its image (fov_margin_px 0 unless given).")
    roll: Optional[Annotated[float, Field(ge=-7.0, le=7.0, allow_inf_nan=False)]] = Field(
        None, description="Roll (rad) of every view's camera about its optical axis (default 0).")
    seed: int = Field(0, ge=0, le=2**31 - 1, description="Seed of the viewpoint search "
                      "(the same request gives the same views).")


class CoverageLinks(BaseModel):
    """Related resources of a coverage."""

    self: str
    part: str
    cancel: str
    result: str
    coverage_glb: str
    robot_program: str
    events: str


class CoverageStatus(BaseModel):
    """A coverage job: state, progress, timings, error and links (as a plan's)."""

    model_config = ConfigDict(json_schema_extra={"examples": [{
        **_STATUS_EXAMPLE, "id": "cov_0123456789abcdef0123",
        "progress": {"fraction": 0.5, "stage": "region 2/2"}, "request": _COVERAGE_EXAMPLE,
        "links": {"self": "/v1/coverages/cov_0123456789abcdef0123",
                  "part": "/v1/parts/prt_5b0c2f7e1e8a4c1d9f3a2b10",
                  "cancel": "/v1/coverages/cov_0123456789abcdef0123/cancel",
                  "result": "/v1/coverages/cov_0123456789abcdef0123/result",
                  "coverage_glb": "/v1/coverages/cov_0123456789abcdef0123/coverage.glb",
                  "robot_program": "/v1/coverages/cov_0123456789abcdef0123/robot-program",
                  "events": "/v1/coverages/cov_0123456789abcdef0123/events"}}]})

    id: str
    status: PlanState
    part_id: str
    progress: Progress
    attempts: int = Field(..., description="How many times a worker started the job.")
    timings: Timings
    error: Optional[PlanError] = None
    notes: list[str] = Field(default_factory=list,
                             description="History of lost attempts and retries.")
    request: CoverageRequest
    links: CoverageLinks


class CoveragePage(BaseModel):
    """One page of coverages, newest first."""

    model_config = ConfigDict(json_schema_extra={"examples": [{
        "items": [], "next_cursor": "eyJzIjogNDJ9"}]})

    items: list[CoverageStatus]
    next_cursor: Optional[str] = Field(None, description="Pass as ?cursor= for the next page.")


class CoverageView(BaseModel):
    """A chosen view (``planner.coverage.CoverageView``): OpenCV camera frame (z forward
    through ``aim``, x right, y down), part units."""

    model_config = ConfigDict(extra="allow")
    id: str = Field(..., description="'view_<k>', k its index in views; the program's view id.")
    index: int = Field(..., description="Index among the candidates.")
    position: Vector3
    aim: Vector3 = Field(..., description="The point the optical axis passes through.")
    camera2object: list[list[float]] = Field(..., description="4 x 4 pose, camera to part.")
    targets: list[int] = Field(..., description="Indices of every target this view sees whole.")
    searched: list[int] = Field(default_factory=list,
                                description="The target set the view was searched for.")
    clearance: float = Field(..., description="Distance to the boundary of the searched set's "
                             "region intersection (workspace faces excluded), part units.")
    constraints: dict[str, Any] = Field(
        default_factory=dict, description="Per seen target (index as a string), per active "
        "constraint: value, limit, slack, satisfied.")


class UnseenTargetInfo(BaseModel):
    """A target no view sees, and why: not_in_front, occluded, standoff or constraints."""

    model_config = ConfigDict(extra="allow")
    target: int
    reason: str
    message: str
    conflicts: list[list[str]] = Field(default_factory=list)
    satisfiable_alone: dict[str, bool] = Field(default_factory=dict)


class SetCoverSolver(BaseModel):
    """The exact set cover's solver report (scipy.optimize.milp, HiGHS)."""

    model_config = ConfigDict(extra="allow")
    name: str
    status: str = Field(..., description="optimal, feasible or none.")
    message: str = ""


class CoverageResult(BaseModel):
    """The result of a succeeded coverage (``planner.coverage.Coverage.summary``): the chosen
    views with the targets each sees, the set cover's optimality status, the unseen targets
    with their reasons, and the candidates and arrangement behind them."""

    model_config = ConfigDict(json_schema_extra={"examples": [{
        "coverage_id": "cov_0123456789abcdef0123", "part_id": _COVERAGE_EXAMPLE["part_id"],
        "units": "mm", "status": "optimal",
        "solver": {"name": "scipy.optimize.milp (HiGHS)", "status": "optimal", "message": ""},
        "views": [{"id": "view_0", "index": 0, "position": [50.0, 50.0, 180.0],
                   "aim": [50.0, 50.0, 25.0],
                   "camera2object": [[1, 0, 0, 50], [0, -1, 0, 50], [0, 0, -1, 180], [0, 0, 0, 1]],
                   "targets": [0], "searched": [0], "clearance": 12.5, "constraints": {}}],
        "unseen": [{"target": 1, "reason": "occluded", "message": "target 1: occluded "
                    "everywhere: its viewing region within the workspace is empty"}],
        "targets": [], "candidates": [], "labels": [[0]], "regions": [], "stats": {}}]})

    coverage_id: str
    part_id: str
    units: Optional[str] = None
    status: str = Field(..., description="The set cover's: optimal (proved fewest), feasible "
                        "(a cover, not proved fewest) or none (no target can be seen).")
    solver: SetCoverSolver
    views: list[CoverageView]
    unseen: list[UnseenTargetInfo] = Field(default_factory=list)
    targets: list[dict[str, Any]] = Field(default_factory=list,
                                          description="The targets as planned (polygon, holes, "
                                          "normal, centroid, area).")
    candidates: list[dict[str, Any]] = Field(
        default_factory=list, description="Every candidate view (one per maximal set of "
        "targets seen together), as views.")
    labels: list[list[int]] = Field(default_factory=list,
                                    description="The arrangement's cell labels (target sets).")
    regions: list[dict[str, Any]] = Field(default_factory=list,
                                          description="Per target: viewing-region volume and "
                                          "components.")
    workspace: Optional[Bounds] = None
    camera: Optional[CameraInfo] = None
    constraints: dict[str, Any] = Field(default_factory=dict,
                                        description="The constraints as applied.")
    roll: float = 0.0
    stats: dict[str, Any] = Field(default_factory=dict, description="Counts and timings_s.")
