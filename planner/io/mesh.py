"""Reading part meshes: every mesh file the planner accepts comes in here.

Reading goes through trimesh (STL, OBJ, PLY, OFF, GLB/glTF, 3MF) and, for STEP, through
trimesh's ``cascadio`` loader (install the ``step`` extra). Errors come out as one typed
:class:`~planner.errors.PartError` whose ``kind`` and message say what is wrong. The tables
of file types and media types here are the only ones in the project (the API reads them).
"""

from __future__ import annotations

import hashlib
import io
import os
from pathlib import Path
from typing import Any, BinaryIO

import numpy as np
import trimesh

from planner.errors import PartError

#: file types accepted by :func:`read_mesh`, by lower-case extension
MESH_TYPES: tuple[str, ...] = ("stl", "obj", "ply", "off", "glb", "gltf", "3mf", "step", "stp")

#: mesh file type of each media type an upload may carry
MEDIA_TYPES: dict[str, str] = {
    "model/stl": "stl", "application/sla": "stl", "application/vnd.ms-pki.stl": "stl",
    "model/x.stl-binary": "stl", "model/x.stl-ascii": "stl",
    "model/obj": "obj",
    "model/ply": "ply", "application/ply": "ply",
    "model/x-off": "off",
    "model/gltf-binary": "glb", "model/gltf+json": "gltf",
    "model/3mf": "3mf", "application/vnd.ms-package.3dmanufacturing-3dmodel+xml": "3mf",
    "model/step": "step", "application/step": "step",
}

#: the media type to serve a part file of each type with
FORMAT_MEDIA_TYPES: dict[str, str] = {
    "stl": "model/stl", "obj": "model/obj", "ply": "model/ply", "off": "application/octet-stream",
    "glb": "model/gltf-binary", "gltf": "model/gltf+json", "3mf": "model/3mf", "step": "model/step",
}


def file_type_from(name: str | None = None, media_type: str | None = None) -> str | None:
    """The mesh file type for a file name (by extension) or a media type, or None."""
    if name:
        ext = Path(name).suffix.lower().lstrip(".")
        if ext in MESH_TYPES:
            return "step" if ext == "stp" else ext
    if media_type:
        return MEDIA_TYPES.get(media_type.split(";")[0].strip().lower())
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
