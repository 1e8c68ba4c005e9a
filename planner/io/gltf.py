"""Writing plans: the GLB scene of a plan (metres, Y-up, as glTF requires) and its summary.

The part's units are converted with :func:`planner.units.metres_per_unit`; the conversion
applied is stated in the scene's ``extras``.
"""

from __future__ import annotations

import json
from typing import Any, Sequence

import numpy as np
import trimesh

from planner.plan import Plan
from planner.units import metres_per_unit
from planner.viewpoints import Viewpoint

#: rotation taking the part's Z-up frame to glTF's Y-up frame: (x, y, z) -> (x, z, -y)
ZUP_TO_YUP = np.array(
    [[1.0, 0.0, 0.0, 0.0], [0.0, 0.0, 1.0, 0.0], [0.0, -1.0, 0.0, 0.0], [0.0, 0.0, 0.0, 1.0]]
)

_COLOURS = {
    "part": (0.62, 0.64, 0.68, 1.0),
    "target": (0.95, 0.55, 0.05, 1.0),
    "visible_region": (0.10, 0.75, 0.30, 0.35),
    "occluded_region": (0.85, 0.15, 0.15, 0.20),
    "occluder": (0.45, 0.45, 0.75, 1.0),
}


def _material(name: str) -> trimesh.visual.material.PBRMaterial:
    rgba = _COLOURS.get(name, (0.7, 0.7, 0.7, 1.0))
    return trimesh.visual.material.PBRMaterial(
        name=name,
        baseColorFactor=[int(round(c * 255)) for c in rgba],
        metallicFactor=0.0,
        roughnessFactor=0.8,
        alphaMode="BLEND" if rgba[3] < 1.0 else "OPAQUE",
        doubleSided=True,
    )


#: glTF cameras look along their local -z with +y up; OpenCV cameras along +z with y down.
GLTF_CAMERA_TO_OPENCV = np.diag([1.0, -1.0, -1.0, 1.0])


def viewpoint_node_matrix(camera2object: Any, units: str | None) -> np.ndarray:
    """The glTF node matrix (4, 4) of a viewpoint: its camera pose ``camera2object`` (OpenCV
    convention, part units) in the GLB's frame (metres, Y up), with glTF camera axes (-z
    along the optical axis, +y image up). Rigid, no scale."""
    scale, _ = metres_per_unit(units)
    c2o = np.asarray(camera2object, dtype=np.float64)
    rot = ZUP_TO_YUP[:3, :3]
    out = np.eye(4)
    out[:3, :3] = rot @ c2o[:3, :3] @ GLTF_CAMERA_TO_OPENCV[:3, :3]
    out[:3, 3] = scale * (rot @ c2o[:3, 3])
    return out


def _frustum_marker(size_m: float) -> trimesh.Trimesh:
    """A small camera-frustum pyramid in glTF camera axes: apex at the optical centre, base
    ``size_m`` metres ahead along -z."""
    s = float(size_m)
    v = np.array([[0, 0, 0], [-0.6 * s, -0.45 * s, -s], [0.6 * s, -0.45 * s, -s],
                  [0.6 * s, 0.45 * s, -s], [-0.6 * s, 0.45 * s, -s]], dtype=np.float64)
    f = np.array([[0, 2, 1], [0, 3, 2], [0, 4, 3], [0, 1, 4], [1, 2, 3], [1, 3, 4]])
    return trimesh.Trimesh(vertices=v, faces=f, process=False)


def scene_to_glb(
    meshes: dict[str, trimesh.Trimesh], *, units: str | None, extras: dict[str, Any] | None = None,
    markers: Sequence[tuple[str, trimesh.Trimesh, str, np.ndarray]] = (),
) -> bytes:
    """Write named meshes (part coordinates) as one GLB in metres, Y-up, one node each.

    Meshes with no faces are left out; a mesh's ``vertex_attributes`` are kept (written as
    application-specific glTF attributes, names starting with ``_``). ``markers`` are extra
    nodes ``(node name, mesh in glTF units, material name, node matrix (4, 4))``, placed as
    given. ``extras`` go into the glTF scene's ``extras`` together with the unit and axis
    conversion applied.
    """
    scale, how = metres_per_unit(units)
    to_gltf = ZUP_TO_YUP @ np.diag([scale, scale, scale, 1.0])
    scene = trimesh.Scene()
    for name, mesh in meshes.items():
        if mesh is None or len(mesh.faces) == 0:
            continue
        m = trimesh.Trimesh(vertices=np.asarray(mesh.vertices), faces=np.asarray(mesh.faces),
                            vertex_attributes=dict(getattr(mesh, "vertex_attributes", {})),
                            process=False)
        m.apply_transform(to_gltf)
        m.visual = trimesh.visual.TextureVisuals(material=_material(name))
        scene.add_geometry(m, geom_name=name, node_name=name)
    for name, mesh, material, matrix in markers:
        m = mesh.copy()
        m.visual = trimesh.visual.TextureVisuals(material=_material(material))
        scene.add_geometry(m, geom_name=f"{name}-marker", node_name=name, transform=matrix)
    meta = {
        "generator": "visplan",
        "conversion": {
            "from": "part coordinates, Z up",
            "to": "glTF: metres, Y up",
            "metres_per_part_unit": scale,
            "units_source": how,
            "part_to_gltf": to_gltf.tolist(),
        },
    }
    meta.update(extras or {})
    scene.metadata.update(json.loads(json.dumps(meta)))
    return scene.export(file_type="glb")


def plan_to_glb(plan: Plan, viewpoints: Sequence[Viewpoint] | None = None) -> bytes:
    """The plan as GLB: part, target, visible and occluded regions (and extra occluders) as
    separate named meshes in metres and Y-up (the part, target and occluders opaque, the two
    regions translucent); the summary in ``extras``.

    ``viewpoints`` (from :func:`planner.viewpoints.plan_viewpoints`) add one node per
    viewpoint, named by its id, holding a small frustum marker at the camera pose
    (:func:`viewpoint_node_matrix`); their OpenCV ``camera2object`` poses are listed in
    ``extras`` too.
    """
    meshes = {
        "part": plan.part.mesh,
        "target": plan.target.mesh(),
        "visible_region": plan.visible_region,
        "occluded_region": plan.occluded_region,
    }
    for k, occ in enumerate(plan.occluders):
        meshes[f"occluder_{k}"] = occ.mesh
    extras: dict[str, Any] = {"visplan": plan_summary(plan)}
    markers = []
    if viewpoints:
        scale, _ = metres_per_unit(plan.part.units)
        marker = _frustum_marker(0.03 * float(plan.workspace.diagonal) * scale)
        for vp in viewpoints:
            material = "target" if vp.kind == "comfortable" else "occluded_region"
            markers.append((vp.id, marker, material, viewpoint_node_matrix(vp.camera2object, plan.part.units)))
        extras["viewpoints"] = {
            "node_axes": "glTF camera: -z along the optical axis, +y image up",
            "items": [{"id": v.id, "kind": v.kind, "component": int(v.component),
                       "camera2object": np.asarray(v.camera2object).tolist()} for v in viewpoints],
        }
    return scene_to_glb(meshes, units=plan.part.units, extras=extras, markers=markers)


def plan_summary(plan: Plan) -> dict[str, Any]:
    """A JSON-serialisable summary of a plan: regions, volumes, components, stats."""
    return plan.summary()
