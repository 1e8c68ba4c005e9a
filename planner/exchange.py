"""All file I/O of the planner: reading part meshes, writing plans as GLB and JSON.

Reading goes through trimesh (STL, OBJ, PLY, OFF, GLB/glTF, 3MF) and, for STEP, through
trimesh's ``cascadio`` loader (install the ``step`` extra). Errors come out as one typed
:class:`~planner.errors.PartError` whose ``kind`` and message say what is wrong.
"""

from __future__ import annotations

import hashlib
import io
import json
import os
from pathlib import Path
from typing import TYPE_CHECKING, Any, BinaryIO

import numpy as np
import trimesh

from planner.errors import PartError

if TYPE_CHECKING:  # pragma: no cover
    from planner.region import Plan

#: file types accepted by :func:`read_mesh`, by lower-case extension
MESH_TYPES = ("stl", "obj", "ply", "off", "glb", "gltf", "3mf", "step", "stp")

_MEDIA_TYPES = {
    "model/stl": "stl",
    "application/sla": "stl",
    "model/obj": "obj",
    "application/ply": "ply",
    "model/gltf-binary": "glb",
    "model/gltf+json": "gltf",
    "model/3mf": "3mf",
    "model/step": "step",
    "application/step": "step",
}


def file_type_from(name: str | None = None, media_type: str | None = None) -> str | None:
    """The mesh file type for a file name (by extension) or a media type, or None."""
    if name:
        ext = Path(name).suffix.lower().lstrip(".")
        if ext in MESH_TYPES:
            return "step" if ext == "stp" else ext
    if media_type:
        return _MEDIA_TYPES.get(media_type.split(";")[0].strip().lower())
    return None


def read_mesh(
    source: str | os.PathLike[str] | bytes | BinaryIO | trimesh.Trimesh | trimesh.Scene,
    *,
    file_type: str | None = None,
) -> tuple[trimesh.Trimesh, str | None, str]:
    """Read a mesh from a path, bytes, a binary file object or a trimesh object.

    Returns ``(mesh, units, sha256)``: one float64 triangle mesh with the file's scene graph
    applied (not yet cleaned), the units the file declares (or None), and the SHA-256 of the
    source bytes (of the vertex and face arrays for an in-memory mesh).
    Raises :class:`PartError` (``empty``, ``unreadable``, ``unsupported_format``).
    """
    if isinstance(source, (trimesh.Trimesh, trimesh.Scene)):
        mesh = _as_mesh(source)
        digest = hashlib.sha256(
            np.ascontiguousarray(mesh.vertices, dtype=np.float64).tobytes()
            + np.ascontiguousarray(mesh.faces, dtype=np.int64).tobytes()
        ).hexdigest()
        return mesh, _units_of(source), digest
    if isinstance(source, (str, os.PathLike)):
        path = Path(source)
        file_type = file_type or file_type_from(path.name)
        try:
            data = path.read_bytes()
        except OSError as exc:
            raise PartError(f"cannot read {path}: {exc.strerror or exc}", kind="unreadable") from exc
    elif isinstance(source, (bytes, bytearray, memoryview)):
        data = bytes(source)
    else:
        data = source.read()
    if not data:
        raise PartError("the mesh file is empty (0 bytes)", kind="empty")
    if file_type is None:
        raise PartError(
            "cannot tell the mesh format: give a file name with one of the extensions "
            f"{', '.join(MESH_TYPES)} or a file_type",
            kind="unsupported_format",
        )
    file_type = file_type.lower().lstrip(".")
    if file_type == "stp":
        file_type = "step"
    if file_type not in MESH_TYPES:
        raise PartError(
            f"unsupported mesh format {file_type!r}; supported: {', '.join(MESH_TYPES)}",
            kind="unsupported_format",
        )
    if file_type == "step":
        try:
            import cascadio  # noqa: F401
        except ImportError as exc:
            raise PartError(
                "reading STEP needs the cascadio package: pip install 'visplan[step]'",
                kind="unsupported_format",
            ) from exc
    digest = hashlib.sha256(data).hexdigest()
    if file_type == "stl" and not _looks_like_stl(data):
        raise PartError(
            "the STL file could not be read: it is neither ASCII STL (starting 'solid') nor "
            "binary STL (84-byte header plus 50 bytes per triangle as its header counts)",
            kind="unreadable",
        )
    try:
        loaded = trimesh.load(io.BytesIO(data), file_type=file_type, process=False)
    except Exception as exc:  # trimesh raises many types on corrupt input
        raise PartError(
            f"the {file_type.upper()} file could not be read: {type(exc).__name__}: {exc}",
            kind="unreadable",
        ) from exc
    mesh = _as_mesh(loaded)
    return mesh, _units_of(loaded), digest


def _looks_like_stl(data: bytes) -> bool:
    """True for bytes shaped like binary STL (size matches the triangle count in the
    header) or ASCII STL (text starting with ``solid``)."""
    if len(data) >= 84:
        count = int.from_bytes(data[80:84], "little")
        if len(data) == 84 + 50 * count:
            return True
    return data.lstrip()[:5].lower() == b"solid"


def _as_mesh(obj: Any) -> trimesh.Trimesh:
    if isinstance(obj, trimesh.Scene):
        meshes = [g for g in obj.dump() if isinstance(g, trimesh.Trimesh)] if obj.geometry else []
        if not meshes:
            raise PartError("the file holds no triangle mesh (no faces)", kind="no_faces")
        obj = trimesh.util.concatenate(meshes) if len(meshes) > 1 else meshes[0]
    if not isinstance(obj, trimesh.Trimesh):
        raise PartError(
            f"the file holds a {type(obj).__name__}, not a triangle mesh (no faces)", kind="no_faces"
        )
    return trimesh.Trimesh(
        vertices=np.asarray(obj.vertices, dtype=np.float64),
        faces=np.asarray(obj.faces, dtype=np.int64),
        process=False,
    )


def _units_of(obj: Any) -> str | None:
    units = getattr(obj, "units", None)
    return str(units) if units else None


# --------------------------------------------------------------------------------------
# export

#: metres per unit, for the units a part may declare
METRES_PER_UNIT = {
    "m": 1.0, "meter": 1.0, "meters": 1.0, "metre": 1.0, "metres": 1.0,
    "mm": 1e-3, "millimeter": 1e-3, "millimeters": 1e-3, "millimetre": 1e-3, "millimetres": 1e-3,
    "cm": 1e-2, "centimeter": 1e-2, "centimeters": 1e-2,
    "in": 0.0254, "inch": 0.0254, "inches": 0.0254,
    "ft": 0.3048, "foot": 0.3048, "feet": 0.3048,
    "um": 1e-6, "micron": 1e-6, "microns": 1e-6,
}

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


def metres_per_unit(units: str | None) -> tuple[float, str]:
    """Scale from the part's units to metres, and a note on how it was decided."""
    if units and units.lower() in METRES_PER_UNIT:
        return METRES_PER_UNIT[units.lower()], f"part units {units!r}"
    return 1e-3, f"part units {'unknown' if not units else repr(units)}: assumed millimetres"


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
    markers: list[tuple[str, trimesh.Trimesh, str, np.ndarray]] = (),  # type: ignore[assignment]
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


def plan_to_glb(plan: "Plan", viewpoints: Any = None) -> bytes:
    """The plan as GLB: part, target, visible and occluded regions (and extra occluders) as
    separate named, translucent meshes in metres and Y-up; the summary in ``extras``.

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


def plan_summary(plan: "Plan") -> dict[str, Any]:
    """A JSON-serialisable summary of a plan: regions, volumes, components, stats."""
    return plan.summary()


def write_bytes_atomic(path: str | os.PathLike[str], data: bytes) -> None:
    """Write ``data`` to ``path`` through a temporary file and a rename, so that a crash never
    leaves a partial file behind."""
    path = Path(path)
    path.parent.mkdir(parents=True, exist_ok=True)
    tmp = path.with_name(f".{path.name}.{os.getpid()}.tmp")
    try:
        with open(tmp, "wb") as fh:
            fh.write(data)
            fh.flush()
            os.fsync(fh.fileno())
        os.replace(tmp, path)
    finally:
        if tmp.exists():
            tmp.unlink()
