"""Robot files over HTTP (issue 16): ``GET /v1/robots/{name}/urdf`` and ``.../srdf``.

A small router of its own, which :func:`service.api.create_app` includes, so that the robot
files stay apart from the plan endpoints. The URDF is ``RobotDescription.to_urdf``: the
kinematic chain with visual and collision geometry (boxes and cylinders sized from the
description, ``robot_adapter.solids``) and, unless ``camera=false``, the camera link on
``camera2gripper``.
"""

from typing import Any, Optional

from fastapi import APIRouter, Query, Response

from service.problems import ApiProblem, problem_responses

URDF_MEDIA_TYPE = "application/xml"


def parse_transform(value: Optional[str], name: str) -> Optional[list[list[float]]]:
    """A 4 x 4 matrix from 16 comma-separated numbers (row by row), or None when empty;
    a 422 ``invalid_transform`` problem otherwise."""
    if value is None or not value.strip():
        return None
    try:
        nums = [float(x) for x in value.replace(";", ",").split(",")]
        if len(nums) != 16 or not all(abs(x) < 1e9 for x in nums):
            raise ValueError
    except ValueError:
        raise ApiProblem(422, "invalid-transform", f"{name} must be 16 comma-separated finite "
                         f"numbers (a 4 x 4 matrix, row by row, metres).",
                         kind="invalid_transform") from None
    return [nums[i:i + 4] for i in range(0, 16, 4)]


def router(owner: Any) -> APIRouter:
    """The router; ``owner`` is the API's authentication dependency (``service.api.Owner``)."""
    r = APIRouter(prefix="/v1", responses=problem_responses(401, 422, 500))

    @r.get("/robots/{name}/urdf", tags=["robots"], summary="Robot as URDF",
           response_class=Response,
           responses={200: {"description": "URDF XML (metres, radians).",
                            "content": {URDF_MEDIA_TYPE: {"schema": {"type": "string"}}}},
                      **problem_responses(404)})
    def get_robot_urdf(
        name: str, owner_: owner,  # type: ignore[valid-type]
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
        from planner.errors import VisplanError
        from robot_adapter import available_robots
        from service import robotics

        if name not in available_robots():
            raise ApiProblem(404, "not-found", f"No robot {name!r}. Known robots: "
                             f"{', '.join(available_robots())} (GET /v1/robots).",
                             kind="unknown_robot")
        c2g = parse_transform(camera2gripper, "camera2gripper")
        try:
            text = robotics.robot_urdf(name, c2g, camera=camera)
        except VisplanError as e:
            raise ApiProblem(422, str(e.kind).replace("_", "-"), str(e), kind=e.kind) from None
        return Response(text, media_type=URDF_MEDIA_TYPE,
                        headers={"Content-Disposition": f'inline; filename="{name}.urdf"'})

    @r.get("/robots/{name}/srdf", tags=["robots"], summary="Robot as SRDF (MoveIt)",
           response_class=Response,
           responses={200: {"description": "SRDF XML: groups arm and tool, end effector, "
                                           "group states, disabled collision pairs.",
                            "content": {URDF_MEDIA_TYPE: {"schema": {"type": "string"}}}},
                      **problem_responses(404)})
    def get_robot_srdf(
        name: str, owner_: owner,  # type: ignore[valid-type]
        camera2gripper: Optional[str] = Query(None, max_length=1000, description=(
            "Camera mount as for the URDF (the camera link joins the tool group).")),
        camera: bool = Query(True, description="The URDF has the camera link."),
    ) -> Response:
        """The semantic description MoveIt reads beside the URDF of the same parameters:
        group ``arm`` (chain world -> tcp), group ``tool`` (the gripper joint, gripper body,
        finger, camera), end effector ``gripper``, group states ``home``, ``open``,
        ``closed``, and the link pairs not to check (Adjacent, Always)."""
        from planner.errors import VisplanError
        from robot_adapter import available_robots
        from service import robotics

        if name not in available_robots():
            raise ApiProblem(404, "not-found", f"No robot {name!r}. Known robots: "
                             f"{', '.join(available_robots())} (GET /v1/robots).",
                             kind="unknown_robot")
        c2g = parse_transform(camera2gripper, "camera2gripper")
        try:
            text = robotics.robot_srdf(name, c2g, camera=camera)
        except VisplanError as e:
            raise ApiProblem(422, str(e.kind).replace("_", "-"), str(e), kind=e.kind) from None
        return Response(text, media_type=URDF_MEDIA_TYPE,
                        headers={"Content-Disposition": f'inline; filename="{name}.srdf"'})

    return r
