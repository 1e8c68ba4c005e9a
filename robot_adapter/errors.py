"""Typed errors of the robot adapter (all :class:`planner.errors.VisplanError`, so the
service maps them to 422 problem responses)."""

from __future__ import annotations

from planner.errors import VisplanError


class RobotError(VisplanError):
    """Base class: a robot description, pose, program or calibration input that cannot be used."""

    kind = "robot"


class RobotDescriptionError(RobotError):
    """A robot description file that is malformed or not of the supported structure."""

    kind = "bad_robot_description"


class Unreachable(RobotError):
    """A pose the robot cannot reach within its joint limits.

    Attributes
    ----------
    joint : str
        Name of the joint that fails (the one furthest outside its limits on the closest
        candidate solution).
    value : float
        The value that joint would need (m or rad).
    lower, upper : float
        Its limits.
    """

    kind = "unreachable"

    def __init__(self, message: str, *, joint: str, value: float, lower: float, upper: float) -> None:
        super().__init__(message)
        self.joint = joint
        self.value = float(value)
        self.lower = float(lower)
        self.upper = float(upper)


class ProgramRejected(RobotError):
    """A joint program a back-end refuses (point outside limits, too fast, wrong joints).

    Attributes
    ----------
    point_index : int | None
        Index of the offending trajectory point, when one is to blame.
    joint : str | None
        Name of the offending joint, when one is to blame.
    """

    kind = "program_rejected"

    def __init__(self, message: str, *, point_index: int | None = None, joint: str | None = None) -> None:
        super().__init__(message)
        self.point_index = point_index
        self.joint = joint


class CalibrationError(RobotError):
    """Hand-eye calibration input that cannot give a transform (too few pairs, bad shapes)."""

    kind = "calibration"


class DegenerateMotion(CalibrationError):
    """Robot motions that do not determine the hand-eye transform.

    ``reason`` is ``"pure_translation"`` (no rotation between the poses) or
    ``"parallel_axes"`` (all relative rotations about parallel axes), or
    ``"too_few_poses"``.
    """

    kind = "degenerate_motion"

    def __init__(self, message: str, *, reason: str) -> None:
        super().__init__(message)
        self.reason = reason


class LocalizationError(RobotError):
    """Object localization that failed (too few features, PnP failure, no valid solution)."""

    kind = "localization"
