"""Helpers the planner tests share (plain functions). Import them as
``from tests.planner.helpers import oracle_sees``."""

from __future__ import annotations

import os
import time
from collections.abc import Sequence

import manifold3d
import numpy as np
import trimesh
from shapely.geometry import Polygon

import planner
from planner.polygon import plane_frame
from tests import MESH_DIR, oracle

_PARTS: dict[str, planner.Part] = {}


def real_part(name: str) -> planner.Part:
    """The part of ``tests/data/meshes/<name>``, loaded once per test run."""
    if name not in _PARTS:
        _PARTS[name] = planner.load_part(MESH_DIR / name)
    return _PARTS[name]


def recessed_faces(part: planner.Part) -> list[planner.Face]:
    """The part's *recessed* faces, largest first (ties by id): those with at least 1 % of
    the part's vertices more than 1e-3 × its largest extent in front of them (some of the
    part stands in front, so it can hide a target on them). The sweeps' face ranks count
    these."""
    v = np.asarray(part.mesh.vertices)
    ext = float(np.ptp(part.bounds, axis=0).max())
    return [f for f in sorted(part.faces, key=lambda f: (-f.area, f.id))
            if ((v - f.centroid) @ f.normal > 1e-3 * ext).mean() >= 0.01]


def triangle_in_face(face: planner.Face, ext: float, angle: float) -> np.ndarray:
    """A small triangle (3, 3) inside the planar ``face``: about the face's representative
    point, turned by ``angle`` (radians), at most 0.05 × ``ext`` (the part's extent, part
    units) across, shrunk until the face holds it."""
    fr = plane_frame(face.normal, face.centroid)
    poly = Polygon(fr.to_2d(face.loops[0]), [fr.to_2d(h) for h in face.loops[1:]])
    c = np.array(poly.representative_point().coords[0])
    r = min(0.05 * ext, 0.5 * float(np.sqrt(poly.area)))

    def tri(r: float) -> np.ndarray:
        return c + r * np.array([[np.cos(angle + a), np.sin(angle + a)] for a in (0, 2.1, 4.2)])

    while not poly.contains(Polygon(tri(r))):  # shrink toward the point inside the face
        r *= 0.6
    return fr.to_3d(tri(r))


def oracle_sees(parts: planner.Part | Sequence[planner.Part], target: planner.Target,
                points: np.ndarray) -> np.ndarray:
    """The independent oracle's answer (``tests/oracle.py``): (n,) bool, True where a point
    sees the whole of ``target`` past the triangles of ``parts`` (one part or several)."""
    parts = [parts] if isinstance(parts, planner.Part) else list(parts)
    triangles = np.vstack([np.asarray(p.mesh.triangles) for p in parts])
    samples = oracle.target_samples(target.polygon, target.holes)
    return oracle.sees_whole_target(points, samples, triangles, target.normal, target.polygon[0],
                                    target_loops=[target.polygon, *target.holes])


def manifold_mesh(m: manifold3d.Manifold, single: bool = False) -> trimesh.Trimesh:
    """A manifold3d solid as a trimesh mesh: double precision, or with ``single`` the
    float32 vertices of ``to_mesh`` (which the silhouette and cell tests were tuned on)."""
    if single:
        out = m.to_mesh()
        return trimesh.Trimesh(np.asarray(out.vert_properties)[:, :3], np.asarray(out.tri_verts))
    g = m.to_mesh64()
    return trimesh.Trimesh(np.asarray(g.vert_properties)[:, :3], np.asarray(g.tri_verts, dtype=np.int64))


def step_part() -> planner.Part:
    """A step: a floor whose top is z = 0 for x in [0, 2] (y in [-1, 1]), and beside it a
    wall over x in [-2, 0] rising to z = 2, its face at x = 0 facing +x (float32 vertices)."""
    wall = manifold3d.Manifold.cube([2.0, 2.0, 3.0]).translate([-2.0, -1.0, -1.0])
    floor = manifold3d.Manifold.cube([4.0, 2.0, 1.0]).translate([-2.0, -1.0, -1.0])
    return planner.load_part(manifold_mesh(wall + floor, single=True))


def prism(xy: Sequence[tuple[float, float]] | np.ndarray, z0: float, z1: float,
          scale_top: float = 1.0, centre: tuple[float, float] = (0.0, 0.0)) -> manifold3d.Manifold:
    """The polygon ``xy`` extruded from z0 to z1, its top scaled by ``scale_top`` about
    ``centre``."""
    cs = manifold3d.CrossSection([np.asarray(xy, dtype=np.float64) - centre])
    m = manifold3d.Manifold.extrude(cs, z1 - z0, scale_top=(scale_top, scale_top))
    return m.translate([centre[0], centre[1], z0])


def square(cx: float, cy: float, h: float) -> list[tuple[float, float]]:
    """The square of half-side ``h`` centred on (cx, cy), counter-clockwise."""
    return [(cx - h, cy - h), (cx + h, cy - h), (cx + h, cy + h), (cx - h, cy + h)]


def plate_with_island() -> trimesh.Trimesh:
    """A 20 x 20 plate (z 4..5) with a 10 x 10 hole holding a 4 x 4 pin flush with its top
    (z 4.5..5, not touching the plate): the top plane has three nested loops."""
    plate = prism(square(0, 0, 10), 4.0, 5.0) - prism(square(0, 0, 5), 3.0, 6.0)
    pin = prism(square(0, 0, 2), 4.5, 5.0)
    return manifold_mesh(plate + pin)


def pid_and_sum(chunk: Sequence[int]) -> tuple[int, int]:
    """A pool task for ``planner.pool.shared_map``'s tests: (the pid of the process that ran
    it, the sum of ``chunk``), after 20 ms per item."""
    time.sleep(0.02 * len(chunk))
    return os.getpid(), int(sum(chunk))


def pid_after(chunk: Sequence[float]) -> int:
    """A pool task for ``planner.pool.shared_map``'s tests: the pid of the process that ran
    it, after sleeping the sum of ``chunk`` seconds."""
    time.sleep(float(sum(chunk)))
    return os.getpid()


def half_written(chunk: Sequence[float]) -> int:
    """A pool task for ``planner.pool.stop_workers``' tests: it writes the first bytes of a
    1 MiB result to its pool's result pipe, as a worker busy sending a large result has, and
    then waits ``sum(chunk)`` seconds, where it is to be killed."""
    import gc
    import struct
    from multiprocessing.queues import SimpleQueue

    results = next(o for o in gc.get_objects() if isinstance(o, SimpleQueue))
    os.write(results._writer.fileno(), struct.pack("!i", 1 << 20) + bytes(100))
    time.sleep(float(sum(chunk)))
    return os.getpid()
