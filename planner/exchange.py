"""The planner's file formats under their earlier names: one import for callers that read
parts and write plans.

The code lives in the one-way stack: mesh reading in :mod:`planner.io.mesh` (below
:class:`~planner.part.Part`), GLB writing in :mod:`planner.io.gltf` (above
:class:`~planner.plan.Plan`), atomic writes in :mod:`planner.io.files` and the unit table
in :mod:`planner.units`. This module sits on top of them and adds nothing; nothing in the
planner imports it.
"""

from __future__ import annotations

from planner.io.files import write_bytes_atomic
from planner.io.gltf import (
    GLTF_CAMERA_TO_OPENCV,
    ZUP_TO_YUP,
    plan_summary,
    plan_to_glb,
    scene_to_glb,
    viewpoint_node_matrix,
)
from planner.io.mesh import FORMAT_MEDIA_TYPES, MEDIA_TYPES, MESH_TYPES, file_type_from, read_mesh
from planner.units import METRES_PER_UNIT, metres_per_unit

__all__ = [
    "FORMAT_MEDIA_TYPES",
    "GLTF_CAMERA_TO_OPENCV",
    "MEDIA_TYPES",
    "MESH_TYPES",
    "METRES_PER_UNIT",
    "ZUP_TO_YUP",
    "file_type_from",
    "metres_per_unit",
    "plan_summary",
    "plan_to_glb",
    "read_mesh",
    "scene_to_glb",
    "viewpoint_node_matrix",
    "write_bytes_atomic",
]
