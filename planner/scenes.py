"""Built-in scenes: the seed paper's Figure-9 experiment, rebuilt from its description.

An enclosure (a closed box with walls) whose top plate has a small square hole ``SH`` and
a large non-convex (L-shaped) hole ``LH``; inside it a cube stands on the floor, and the
target is the cube's top face. The viewing region has one component through each hole.
Units are millimetres.
"""

from __future__ import annotations

from collections.abc import Sequence

import manifold3d
import numpy as np
import trimesh

from planner.part import Part, load_part
from planner.polygon import plane_frame
from planner.target import Target
from planner.workspace import Workspace

#: enclosure outer size (x, y, z) and wall thickness, mm
ENCLOSURE = (100.0, 100.0, 60.0)
WALL = 5.0
#: small square hole: centre (x, y) and side, mm
SMALL_HOLE = ((25.0, 72.0), 14.0)
#: large L-shaped hole, counter-clockwise (x, y) vertices, mm: a 40 x 40 square less its
#: upper-right 18 x 18 corner
LARGE_HOLE = ((42.0, 18.0), (82.0, 18.0), (82.0, 40.0), (64.0, 40.0), (64.0, 58.0), (42.0, 58.0))
#: inner cube: min corner and side, mm; its top face is the target
CUBE = ((40.0, 30.0, WALL), 20.0)


def _prism(xy: np.ndarray | Sequence[tuple[float, float]], z0: float, z1: float) -> manifold3d.Manifold:
    cs = manifold3d.CrossSection([np.asarray(xy, dtype=np.float64)])
    return manifold3d.Manifold.extrude(cs, z1 - z0).translate([0.0, 0.0, z0])


def figure9_mesh() -> trimesh.Trimesh:
    """The Figure-9 object as one watertight mesh (enclosure with holes, and the cube)."""
    sx, sy, sz = ENCLOSURE
    outer = manifold3d.Manifold.cube([sx, sy, sz])
    inner = manifold3d.Manifold.cube([sx - 2 * WALL, sy - 2 * WALL, sz - 2 * WALL]).translate([WALL] * 3)
    shell = outer - inner
    (cx, cy), side = SMALL_HOLE
    h = side / 2
    small = _prism([(cx - h, cy - h), (cx + h, cy - h), (cx + h, cy + h), (cx - h, cy + h)], sz - 2 * WALL, sz + 1)
    large = _prism(LARGE_HOLE, sz - 2 * WALL, sz + 1)
    shell = shell - small - large
    (x0, y0, z0), c = CUBE
    cube = manifold3d.Manifold.cube([c, c, c]).translate([x0, y0, z0 - 1e-3])  # overlap the floor
    solid = shell + cube
    m = solid.to_mesh64()
    return trimesh.Trimesh(np.asarray(m.vert_properties)[:, :3], np.asarray(m.tri_verts, dtype=np.int64), process=False)


def figure9_target_face(part: Part) -> int:
    """Id of the cube's top face in the Figure-9 part."""
    (x0, y0, z0), c = CUBE
    want = np.array([x0 + c / 2, y0 + c / 2, z0 - 1e-3 + c])
    best = min(part.faces, key=lambda f: np.linalg.norm(f.centroid - want) - 1e3 * (f.normal[2] > 0.99))
    return best.id


#: the camera's workspace: the space above the enclosure, as in the seed's experiment
#: (the camera cannot enter the enclosure), mm
FIGURE9_WORKSPACE = ((-100.0, -100.0, ENCLOSURE[2]), (200.0, 200.0, 260.0))


def figure9() -> tuple[Part, Target, Workspace]:
    """The Figure-9 scene: the part, the target (the cube's top face) and the workspace
    above the enclosure."""
    part = load_part(figure9_mesh(), units="mm", name="figure9")
    target = Target.from_face(part, figure9_target_face(part))
    return part, target, Workspace(*map(np.array, FIGURE9_WORKSPACE))


def perforated_plate(n: int, radius: float = 0.35, pitch: float = 1.0, sides: int = 8,
                     counterbore: float = 0.0) -> trimesh.Trimesh:
    """A plate (z 2..2.2, part units) with an ``n`` x ``n`` grid of ``sides``-gon through-holes
    of circumradius ``radius`` at ``pitch``: the many-holes case for pruning and speed. With
    ``counterbore`` > 0 each hole is counterbored from the top, ``counterbore`` x the plate's
    thickness deep, to 1.3 x its radius (a 2.5-D part: a stack of two prisms)."""
    half = pitch * n / 2 + 1.0
    sq = [(-half, -half), (half, -half), (half, half), (-half, half)]
    plate = _prism(sq, 2.0, 2.2)
    ang = np.arange(sides) * 2 * np.pi / sides + np.pi / sides
    holes = []
    for i in range(n):
        for j in range(n):
            cx, cy = (i - (n - 1) / 2) * pitch, (j - (n - 1) / 2) * pitch
            holes.append(_prism([(cx + radius * np.cos(a), cy + radius * np.sin(a)) for a in ang], 1.0, 3.0))
            if counterbore > 0:
                wide = 1.3 * radius
                holes.append(_prism([(cx + wide * np.cos(a), cy + wide * np.sin(a)) for a in ang],
                                    2.2 - 0.2 * counterbore, 3.0))
    m = (plate - manifold3d.Manifold.batch_boolean(holes, manifold3d.OpType.Add)).to_mesh64()
    return trimesh.Trimesh(np.asarray(m.vert_properties)[:, :3], np.asarray(m.tri_verts, dtype=np.int64), process=False)


def held_over_target(part: Part, drop: float = 10.0, reach: float = 0.0) -> tuple[Target, Workspace]:
    """A plate held flat over a target: a square target ``drop`` part units below the
    plate, under its top face's first hole and facing the plate (side 0.8 x the hole's
    inradius), and the workspace above the plate (its footprint, half its largest extent
    high). The target is seen only through the holes: the benchmark's plate scene.

    With ``reach`` > 0 the workspace also reaches ``reach`` x the plate's largest extent
    beyond its footprint on every side, and down to ``reach`` x ``drop`` above the target
    (below the plate's plane): the plate then separates the target from part of it only."""
    b = part.bounds
    ax = int(np.argmin(np.ptp(b, axis=0)))
    up = np.eye(3)[ax]
    top = max((f for f in part.faces if f.normal @ up > 0.999), key=lambda f: f.area)
    hole = top.loops[1]
    c = hole.mean(axis=0)
    r = np.linalg.norm(hole - c, axis=1).min()
    sq = np.array([[-1, -1], [1, -1], [1, 1], [-1, 1]], float) * 0.4 * r
    target = Target.from_polygon(plane_frame(up, c).to_3d(sq) - up * (c @ up - b[0] @ up + drop))
    lo, hi = b[0].copy(), b[1].copy()
    lo[ax], hi[ax] = b[1][ax], b[1][ax] + 0.5 * np.ptp(b, axis=0).max()
    if reach > 0:
        grow = reach * np.ptp(b, axis=0).max()
        for k in range(3):
            if k != ax:
                lo[k], hi[k] = b[0][k] - grow, b[1][k] + grow
        lo[ax] = b[0][ax] - (1.0 - reach) * drop
    return target, Workspace(lo, hi)
