"""The functions :class:`service.isolation.Isolator` runs in child processes: everything that
reads a part mesh on behalf of the API (upload parsing and face extraction, the part's GLB,
viewpoint images) and the validation of large plan requests. They take file paths and
plain data and return plain data, so that nothing large crosses the process boundary; files
they write go to temporary names the API moves into place.
"""

from __future__ import annotations

import hashlib
import os
from dataclasses import dataclass
from pathlib import Path
from typing import Any, Callable, Mapping

from planner.io.files import write_bytes_atomic
from service import planning
from service.archives import ZIP_FORMATS, ExpansionLimits, check_zip


@dataclass(frozen=True)
class Source:
    """A stored (or just uploaded) part file and how to read it."""

    path: str
    format: str
    units: str | None
    max_triangles: int | None
    name: str
    limits: ExpansionLimits = ExpansionLimits()


def _load(src: Source) -> Any:
    with open(src.path, "rb") as f:
        data = f.read()
    if src.format in ZIP_FORMATS:
        check_zip(data, src.limits)
    return planning.load_part(data, src.format, src.units, src.max_triangles, name=src.name)


def _write(path: str, data: bytes) -> dict[str, Any]:
    write_bytes_atomic(Path(path), data)
    return {"size": len(data), "sha256": hashlib.sha256(data).hexdigest()}


def parse_upload(src: Source, faces_path: str) -> dict[str, Any]:
    """Load an uploaded part, write its face list (JSON) to ``faces_path``; returns the
    part summary (``planning.part_summary``) and the face file's size and digest."""
    part = _load(src)
    summary = planning.part_summary(part)
    summary["faces_file"] = _write(faces_path, planning.dumps(planning.face_list(part)))
    return summary


def validate_request(doc: Mapping[str, Any]) -> dict[str, str] | None:
    """Check what of a plan request does not depend on the part: a polygon target (a face
    target is checked against the part's face count by the API), the workspace, camera and
    constraints. None when valid, else ``{"what", "kind", "message"}`` of the first that is
    not. Cheap for small requests; a large polygon is worth a child process."""
    from planner.errors import VisplanError

    def polygon_target() -> Any:
        if "polygon" in doc["target"]:
            return planning.build_target(None, doc["target"])
        return None

    builders: tuple[tuple[str, Callable[[], object]], ...] = (
                ("target", polygon_target),
                ("workspace", lambda: doc.get("workspace") and
                 planning.build_workspace(doc["workspace"], None)),
                # null: the defaults, which are valid (building the default camera took
                # half of a submit's validation)
                ("camera", lambda: doc.get("camera") is not None and
                 planning.build_camera(doc["camera"])),
                ("constraints", lambda: doc.get("constraints") is not None and
                 planning.build_constraints(doc["constraints"])))
    for what, build in builders:
        try:
            build()
        except VisplanError as e:
            return {"what": what, "kind": str(getattr(e, "kind", None) or "invalid"),
                    "message": str(e)}
        except Exception as e:  # the planner choked on odd input: still the input's fault
            return {"what": what, "kind": "invalid",
                    "message": f"the planner could not build it ({type(e).__name__}: {e})"}
    return None


def part_glb(src: Source, out_path: str) -> dict[str, Any]:
    """Write the part as GLB (metres, Y-up) to ``out_path``; returns size and digest."""
    return _write(out_path, planning.part_glb(_load(src)))


def render_view(src: Source, occluders: list[Source], target: Mapping[str, Any],
                camera: Mapping[str, Any] | None, camera2object: Any,
                out_path: str) -> dict[str, Any]:
    """Render a viewpoint's synthetic image (PNG) to ``out_path``; returns size and digest."""
    part = _load(src)
    png = planning.render_viewpoint(part, planning.build_target(part, target),
                                    [_load(o) for o in occluders],
                                    planning.build_camera(camera), camera2object)
    return _write(out_path, png)


def child_pid() -> int:
    """The pid of the process running this (tests check the work ran elsewhere)."""
    return os.getpid()


def robot_program(src: Source, occluders: list[Source], robot: str, viewpoints: list[Any],
                  units: str | None, object2world: Any, camera2gripper: Any,
                  approach_distance: float, planning_scene: bool,
                  tour: bool = False) -> dict[str, Any]:
    """The robot program of a plan's viewpoints or a coverage's views (``tour``: in the
    order of least travel time; ``service.robotics.robot_program``), its moves checked
    against the part and occluders read from ``src`` and ``occluders``.
    Returns ``{"program": ...}``, or ``{"error": {kind, message, reason, joint}}`` when the
    robot adapter refuses (a bad transform or robot: the caller's 422, not a parse failure)."""
    from planner.errors import VisplanError
    from service import robotics

    part = _load(src)
    occ = [_load(o) for o in occluders]
    try:
        return {"program": robotics.robot_program(
            robot, viewpoints, units, object2world, camera2gripper,
            approach_distance=approach_distance, part_mesh=part.mesh,
            occluder_meshes=[o.mesh for o in occ], planning_scene=planning_scene, tour=tour)}
    except VisplanError as e:
        return {"error": {"kind": getattr(e, "kind", None), "message": str(e),
                          "reason": getattr(e, "reason", None), "joint": getattr(e, "joint", None)}}
