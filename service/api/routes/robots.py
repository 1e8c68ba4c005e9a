"""Robots (issues 6 and 16): descriptions, URDF and SRDF, hand-eye calibration, object
localization, and the joint program that visits a plan's viewpoints.

The URDF is ``RobotDescription.to_urdf``: the kinematic chain with visual and collision
geometry (boxes and cylinders sized from the description, ``robot_adapter.solids``) and,
unless ``camera=false``, the camera link on ``camera2gripper``.
"""

from typing import Annotated, Any, Optional

from fastapi import APIRouter, Query, Response

from service import parsing
from service.api.common import plan_viewpoints_doc
from service.api.deps import (ArtifactsDep, Owner, PartFiles, PartFilesDep, StoreDep,
                              finished_plan, not_found, owned_plan)
from service.models import (HandEyeRequest, HandEyeResponse, LocalizationRequest,
                            LocalizationResponse, RobotList, RobotProgram)
from service.problems import ApiProblem, problem_responses
from service.store import JobRecord

router = APIRouter(prefix="/v1", responses=problem_responses(401, 422, 500))

URDF_MEDIA_TYPE = "application/xml"
#: the robot files' 200 content: XML, and octet-stream too so that client generators keep
#: the download
_XML_CONTENT = {URDF_MEDIA_TYPE: {"schema": {"type": "string"}},
                "application/octet-stream": {"schema": {"type": "string", "format": "binary"}}}
MATRIX_DOC = ("4 x 4 matrix as 16 comma-separated numbers, row by row (metres). "
              "Default: ")


def robot_problem(e: Exception) -> ApiProblem:
    """The 422 of a robot-adapter error (its kind, reason and joint kept)."""
    extra: dict[str, Any] = {}
    for attr in ("reason", "joint"):
        if getattr(e, attr, None) is not None:
            extra[attr] = getattr(e, attr)
    return ApiProblem(422, str(getattr(e, "kind", None) or "invalid").replace("_", "-"),
                      str(e), kind=getattr(e, "kind", None), **extra)


def parse_matrix(value: Optional[str], name: str, code: str = "bad-transform",
                 kind: str = "bad_transform") -> Optional[list[list[float]]]:
    """A 4 x 4 matrix from 16 comma-separated numbers (row by row), or None when empty;
    a 422 problem (``code``, ``kind``) otherwise."""
    if value is None or not value.strip():
        return None
    try:
        nums = [float(x) for x in value.replace(";", ",").split(",")]
        if len(nums) != 16 or not all(abs(x) < 1e9 for x in nums):
            raise ValueError
    except ValueError:
        raise ApiProblem(422, code, f"{name} must be 16 comma-separated finite "
                         f"numbers (a 4 x 4 matrix, row by row, metres).", kind=kind) from None
    return [nums[i:i + 4] for i in range(0, 16, 4)]


def parse_transform(value: Optional[str], name: str) -> Optional[list[list[float]]]:
    """:func:`parse_matrix` with the robot files' problem type (``invalid_transform``)."""
    return parse_matrix(value, name, "invalid-transform", "invalid_transform")


@router.get("/robots", response_model=RobotList, tags=["robots"], summary="Robot descriptions")
def list_robots(owner: Owner) -> RobotList:
    """The robots this server can program (joints, limits, speeds, flange and gripper
    frames, home), as their description files say. Metres, radians, seconds."""
    from service import robotics

    return RobotList.model_validate({"items": robotics.robots()})


@router.post("/calibrations/hand-eye", response_model=HandEyeResponse, tags=["robots"],
             summary="Hand-eye calibration", responses=problem_responses(400, 413))
def hand_eye(body: HandEyeRequest, owner: Owner) -> HandEyeResponse:
    """camera2gripper from pose pairs (OpenCV calibrateHandEye, Tsai-Lenz by default),
    with residuals. Degenerate motion (fewer than 3 poses, pure translations, parallel
    rotation axes) is a 422 problem whose ``reason`` says which."""
    from planner.errors import VisplanError
    from service import robotics

    try:
        out = robotics.hand_eye(body.model_dump(mode="json")["pairs"], body.method)
    except VisplanError as e:
        raise robot_problem(e) from None
    return HandEyeResponse.model_validate(out)


@router.post("/localizations", response_model=LocalizationResponse, tags=["robots"],
             summary="Object localization", responses=problem_responses(400, 413))
def localize(body: LocalizationRequest, owner: Owner) -> LocalizationResponse:
    """object2camera by PnP from feature correspondences (planar ambiguity handled); with
    gripper2world and camera2gripper also object2world = gripper2world . camera2gripper .
    object2camera (equation 4)."""
    from planner.errors import VisplanError
    from service import robotics

    try:
        out = robotics.localize(body.model_dump(mode="json"))
    except VisplanError as e:
        raise robot_problem(e) from None
    return LocalizationResponse.model_validate(out)


#: The robot-program endpoints' query parameters (a plan's and a coverage's)
RobotQuery = Annotated[str, Query(max_length=64, description="Robot name (GET /v1/robots).")]
Object2WorldQuery = Annotated[Optional[str], Query(max_length=1000, description=MATRIX_DOC +
    "the simulated cell's part placement, rotated 20 deg about z at (0.5, 0.35, 0) m.")]
Camera2GripperQuery = Annotated[Optional[str], Query(max_length=1000, description=MATRIX_DOC +
    "the simulated cell's camera mount (robot_adapter.calibration.DEFAULT_CAMERA2GRIPPER).")]
ApproachQuery = Annotated[float, Query(ge=0.0, le=0.5, description=
    "Approach and retreat stand-off along the line of sight (m).")]
PlanningSceneQuery = Annotated[bool, Query(description=
    "Add the part and occluders as moveit_msgs/msg/CollisionObject (planning_scene).")]


def job_robot_program(job: JobRecord, viewpoints: list[dict[str, Any]], units: Optional[str],
                      robot: str, o2w: Optional[list[list[float]]],
                      c2g: Optional[list[list[float]]], approach_distance: float,
                      planning_scene: bool, files: PartFiles, tour: bool) -> dict[str, Any]:
    """The robot program visiting a finished job's ``viewpoints`` (part units), its moves
    checked against the job's part and occluders (read in a child process, like every mesh
    read for a request); with ``tour`` in the order of least travel time. A refusal of the
    robot adapter is a 422 problem."""
    res = files.in_child(
        parsing.robot_program, files.stored_source(job.request["part_id"]),
        [files.stored_source(p) for p in job.request.get("occluder_part_ids") or ()],
        robot, viewpoints, units, o2w, c2g, approach_distance, planning_scene, tour)
    if "error" in res:
        err = res["error"]
        raise ApiProblem(422, str(err["kind"] or "invalid").replace("_", "-"), err["message"],
                         kind=err["kind"], **{k: err[k] for k in ("reason", "joint") if err[k] is not None})
    out: dict[str, Any] = res["program"]
    return out


def known_robot(robot: str) -> None:
    """404 unless ``robot`` is a shipped robot."""
    from robot_adapter import available_robots

    if robot not in available_robots():
        raise not_found("robot", robot, f"Known robots: {', '.join(available_robots())} "
                        f"(GET /v1/robots).")


@router.get("/plans/{plan_id}/robot-program", response_model=RobotProgram, tags=["robots"],
            summary="Joint program for a plan's viewpoints",
            responses=problem_responses(404, 409))
def get_robot_program(
    plan_id: str, owner: Owner, robot: RobotQuery = "crr", object2world: Object2WorldQuery = None,
    camera2gripper: Camera2GripperQuery = None, approach_distance: ApproachQuery = 0.05,
    planning_scene: PlanningSceneQuery = True,
    *, store: StoreDep, artifacts: ArtifactsDep, files: PartFilesDep,
) -> RobotProgram:
    """A joint program visiting every reachable viewpoint of the plan from the robot's
    home: approach, view (0.5 s dwell), retreat; the camera's free roll about its optical
    axis is searched. Per ros2_control controller (arm; gripper apart) the body is exactly
    a ROS 2 trajectory_msgs/msg/JointTrajectory (header, joint_names, points with
    positions, velocities, accelerations, effort, time_from_start), with the waypoints,
    views, frames and units beside it. Each viewpoint is reported reachable (joints, roll) or not (the failing
    joint, its needed value and limits). Viewpoint poses are scaled from part units to
    metres."""
    known_robot(robot)
    o2w = parse_matrix(object2world, "object2world")
    c2g = parse_matrix(camera2gripper, "camera2gripper")
    # the plan is looked up after the parameters are checked (not as a dependency, which
    # FastAPI would resolve first): a bad parameter is a 422 whatever the plan's state
    job = finished_plan(owned_plan(plan_id, owner, store))
    doc = plan_viewpoints_doc(job, artifacts)
    out = job_robot_program(job, doc["viewpoints"], doc.get("units"), robot, o2w, c2g,
                            approach_distance, planning_scene, files, tour=False)
    out["plan_id"] = plan_id
    return RobotProgram.model_validate(out)


@router.get("/robots/{name}/urdf", tags=["robots"], summary="Robot as URDF",
            response_class=Response,
            responses={200: {"description": "URDF XML (metres, radians).",
                        "content": _XML_CONTENT},
                  **problem_responses(404)})
def get_robot_urdf(
    name: str, owner: Owner,
    camera2gripper: Optional[str] = Query(None, max_length=1000, description=(
        "Camera mount, 16 comma-separated numbers row by row (metres). Default: the "
        "simulated cell's (robot_adapter.calibration.DEFAULT_CAMERA2GRIPPER), as in "
        "robot-program.")),
    camera: bool = Query(True, description="Include the camera link and its body."),
) -> Response:
    """The robot's URDF: links ``world``, the axes' carriages, ``z_column``, the wrist
    links, ``flange``, ``tcp`` (the tool centre point, the gripper frame G of
    robot-program), ``gripper_body``, ``gripper_finger`` and ``camera`` (OpenCV axes);
    every moving part with box/cylinder visual and collision geometry. Joint names are
    the program's (x, y, z, yaw, pitch, roll, gripper) plus fixed ``wrist_to_flange``,
    ``flange_to_tcp``, ``flange_to_gripper_body``, ``tcp_to_camera``."""
    return _robot_file(name, camera2gripper, camera, "urdf")

@router.get("/robots/{name}/srdf", tags=["robots"], summary="Robot as SRDF (MoveIt)",
            response_class=Response,
            responses={200: {"description": "SRDF XML: groups arm and tool, end effector, "
                                       "group states, disabled collision pairs.",
                        "content": _XML_CONTENT},
                  **problem_responses(404)})
def get_robot_srdf(
    name: str, owner: Owner,
    camera2gripper: Optional[str] = Query(None, max_length=1000, description=(
        "Camera mount as for the URDF (the camera link joins the tool group).")),
    camera: bool = Query(True, description="The URDF has the camera link."),
) -> Response:
    """The semantic description MoveIt reads beside the URDF of the same parameters:
    group ``arm`` (chain world -> tcp), group ``tool`` (the gripper joint, gripper body,
    finger, camera), end effector ``gripper``, group states ``home``, ``open``,
    ``closed``, and the link pairs not to check (Adjacent, Always)."""
    return _robot_file(name, camera2gripper, camera, "srdf")


def _robot_file(name: str, camera2gripper: Optional[str], camera: bool, kind: str) -> Response:
    """The robot's ``kind`` file (``urdf`` or ``srdf``) for the given camera mount: 404 for
    an unknown robot, 422 for a bad mount."""
    from planner.errors import VisplanError
    from robot_adapter import available_robots
    from service import robotics

    if name not in available_robots():
        raise ApiProblem(404, "not-found", f"No robot {name!r}. Known robots: "
                         f"{', '.join(available_robots())} (GET /v1/robots).",
                         kind="unknown_robot")
    c2g = parse_transform(camera2gripper, "camera2gripper")
    write = robotics.robot_urdf if kind == "urdf" else robotics.robot_srdf
    try:
        text = write(name, c2g, camera=camera)
    except VisplanError as e:
        raise ApiProblem(422, str(e.kind).replace("_", "-"), str(e), kind=e.kind) from None
    return Response(text, media_type=URDF_MEDIA_TYPE,
                    headers={"Content-Disposition": f'inline; filename="{name}.{kind}"'})

