"""visplan planner: exact occlusion-free viewing regions of a planar target on a part.

Pure geometry (no HTTP, no database). The public API::

    import planner
    part = planner.load_part("part.stl")
    target = planner.Target.from_face(part, face_id)
    plan = planner.plan_visibility(part, target, workspace=planner.Workspace(lo, hi))
    plan.visible_region, plan.occluded_region, plan.components, plan.contains(points)
    plan.viewpoints            # comfortable and critical viewpoints with camera poses
"""

from planner.errors import PartError, PlanError, TargetError, VisplanError, WorkspaceError
from planner.part import DEFAULT_MAX_TRIANGLES, Face, Part, load_part
from planner.region import Component, Plan, Workspace, plan_visibility
from planner.target import Target

__all__ = [
    "DEFAULT_MAX_TRIANGLES",
    "Component",
    "Face",
    "Part",
    "PartError",
    "Plan",
    "PlanError",
    "Target",
    "TargetError",
    "VisplanError",
    "Workspace",
    "WorkspaceError",
    "load_part",
    "plan_visibility",
]
