"""visplan robot adapter: frames, robot descriptions, kinematics, joint programs, back-ends,
hand-eye calibration and object localization (issue 6).

Lengths are metres, angles radians, times seconds. Transforms are 4 x 4 matrices named
``a2b`` (``a2b @ p_a = p_b``); the camera frame is OpenCV's (z forward, x right, y down).

    from robot_adapter import load_robot, Kinematics, SimulatedCRR, view_program
    robot = load_robot("crr")                      # robot_adapter/robots/crr.json
    kin = Kinematics(robot)
    sol = kin.solve_view(camera2object, object2world, camera2gripper)   # free roll searched
    program = view_program(kin, sim.joint_state(), [ViewTarget("A", sol.joints)], camera2gripper)
    report = SimulatedCRR(robot, camera2gripper=camera2gripper).execute(program)

Hand-eye calibration: ``robot_adapter.calibration`` (``calibrate_hand_eye``,
``simulate_calibration``); localization: ``robot_adapter.localization``; the seed's
procedure in a simulated cell (calibrate, localize, place the camera, render, seen
fraction): ``robot_adapter.simulation.SimulatedCell``.

For a ROS 2 cell (issue 16): ``program.to_dict()`` is one ``trajectory_msgs/msg/JointTrajectory``
per controller; ``robot.to_urdf(camera2gripper)`` has box/cylinder geometry
(``robot_adapter.solids``); ``robot_adapter.moveit`` gives the SRDF and the part as a
MoveIt collision object; ``robot_adapter.collision.collision_free_view_program`` checks every
pose and move against the part (python-fcl) and detours or reports what it cannot reach.
"""

from robot_adapter.backend import AchievedPose, Backend, ExecutionReport, SimulatedCRR
from robot_adapter.description import JointSpec, RobotDescription, available_robots, load_robot
from robot_adapter.errors import (
    CalibrationError,
    DegenerateMotion,
    LocalizationError,
    ProgramRejected,
    RobotDescriptionError,
    RobotError,
    Unreachable,
)
from robot_adapter.kinematics import Kinematics, ViewSolution
from robot_adapter.trajectory import JointTrajectory, TrajectoryPoint, ViewTarget, time_parameterize, view_program

__all__ = [
    "AchievedPose",
    "Backend",
    "CalibrationError",
    "DegenerateMotion",
    "ExecutionReport",
    "JointSpec",
    "JointTrajectory",
    "Kinematics",
    "LocalizationError",
    "ProgramRejected",
    "RobotDescription",
    "RobotDescriptionError",
    "RobotError",
    "SimulatedCRR",
    "TrajectoryPoint",
    "Unreachable",
    "ViewSolution",
    "ViewTarget",
    "available_robots",
    "load_robot",
    "time_parameterize",
    "view_program",
]
