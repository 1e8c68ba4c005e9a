"""visplan planner: exact occlusion-free viewing regions of a planar target on a part.

Pure geometry (no HTTP, no database). The public API::

    import planner
    part = planner.load_part("part.stl")
    target = planner.Target.from_face(part, face_id)
    plan = planner.plan_visibility(part, target, workspace=planner.Workspace(lo, hi),
                                   budget=planner.Budget(seconds=60))  # optional limits
    plan.visible_region, plan.occluded_region, plan.components, plan.contains(points)

    from planner.viewpoints import plan_viewpoints
    plan_viewpoints(plan)      # comfortable and critical viewpoints with camera poses

    cov = planner.plan_coverage(part, [face_a, face_b, polygon], workspace=ws)
    cov.views, cov.status, cov.unseen   # fewest views seeing every target (exact set cover)

The modules form a one-way stack (``docs/architecture.md``): each imports only modules
below it, which ``tests/planner/test_planner_layers.py`` checks.
"""

from planner.budget import Budget
from planner.coverage import Coverage, CoverageView, UnseenTarget, plan_coverage
from planner.errors import PartError, PlanError, TargetError, VisplanError, WorkspaceError
from planner.part import DEFAULT_MAX_TRIANGLES, Face, Part, load_part
from planner.plan import Component, Plan
from planner.region import plan_visibility
from planner.target import Target
from planner.workspace import Workspace

__all__ = [
    "DEFAULT_MAX_TRIANGLES",
    "Budget",
    "Component",
    "Coverage",
    "CoverageView",
    "Face",
    "Part",
    "PartError",
    "Plan",
    "PlanError",
    "Target",
    "TargetError",
    "UnseenTarget",
    "VisplanError",
    "Workspace",
    "WorkspaceError",
    "load_part",
    "plan_coverage",
    "plan_visibility",
]
