"""Right prisms: a part that is one planar polygon with holes swept straight along an axis
(a perforated plate, a laser-cut sheet, a board), and its convex pieces as solids.

A closed solid ``S = Q × [a, b]`` (``Q`` a planar polygon with holes, swept along a unit
axis) is the union of the prisms ``C_i = Q_i × [a, b]`` over the convex pieces ``Q_i`` of
``Q``. A sight line meets ``S`` exactly when it meets some ``C_i``, so

    O(S, T) = ∪_i O(C_i, T),

and each ``O(C_i, T)`` is convex (``planner.convex.solid_occluded_halfspaces``). The solid
lies inside that union (from a point of ``C_i`` every sight line meets ``C_i``), so, as with
the faces turned toward the target, nothing is removed afterwards. On the 121-hole plate
that is 368 regions, one per convex piece of its face, in place of the 576 of its
back-facing faces' loop trees and hole walls, and their union is the cheaper.

:func:`right_prism` recognises such a part from its planar faces: every face is a cap
(normal along the axis) or a wall (normal across it, tilted so little that its ends shift
by no more than the tolerance), and every vertex lies within the tolerance of one of the two
cap planes. Two walls that meet along an edge lie in different vertical planes, so that
edge is vertical, and every cross-section between the caps is the same polygon: the top
caps'. That holds for the walls that bound the caps; a closed sheet of walls alone (no
volume, no cap) would pass those tests and be left out, so the walls' area must be the
caps' perimeter times the height, and the bottom caps' area and the mesh's volume must
agree with the top caps' too.
"""

from __future__ import annotations

from dataclasses import dataclass
from functools import cached_property

import numpy as np

from planner.part import Face, Part
from planner.polygon import convex_pieces, plane_frame, signed_area_2d

#: a face whose normal is within this of the axis (|cos| >= 1 - CAP_COS) is a cap candidate,
#: one within it of the plane across the axis a wall candidate (both then checked to ``tol``)
CAP_COS = 1e-6
#: largest faces whose normals are tried as the axis
AXES_TRIED = 3
#: relative mismatch allowed between the caps' areas, and between the mesh's volume and the
#: prism's
AREA_RTOL = 1e-9


@dataclass(frozen=True)
class Prism:
    """A part recognised as a right prism (part units).

    ``axis`` (3,) the unit sweep direction, from the bottom cap (height ``low`` along it)
    to the top (``high``); ``caps`` the top caps (their face ids: :attr:`face_ids`);
    :attr:`pieces` the convex prisms, made when first read."""

    axis: np.ndarray
    low: float
    high: float
    caps: list[Face]

    @property
    def face_ids(self) -> list[int]:
        """The top caps' face ids."""
        return [f.id for f in self.caps]

    @cached_property
    def pieces(self) -> list[np.ndarray] | None:
        """The convex prisms, each (2k, 3): a convex piece of a top cap (its k vertices,
        counter-clockwise seen from above, ``planner.polygon.convex_pieces``) and its copy in
        the bottom cap's plane; None when a cap's pieces do not add up to its area (a
        partition that lost some of it would leave material out)."""
        height = self.high - self.low
        out: list[np.ndarray] = []
        for face in self.caps:
            frame = plane_frame(self.axis, face.centroid)
            loops = [frame.to_2d(loop) for loop in face.loops]
            pieces = convex_pieces(frame, loops[0], loops[1:])
            area = sum(abs(signed_area_2d(frame.to_2d(q))) for q in pieces)
            if abs(area - face.area) > AREA_RTOL * face.area:
                return None
            for q in pieces:
                q = q + (self.high - q @ self.axis)[:, None] * self.axis  # onto the top plane
                out.append(np.vstack([q, q - height * self.axis]))
        return out


def right_prism(part: Part, tol: float) -> Prism | None:
    """The part as a right prism (module docstring), or None when it is not one (an open
    mesh, a face neither a cap nor a wall, a vertex between the caps' planes, or caps,
    walls and volume that do not agree). ``tol``: part units. The axes tried are the
    normals of the :data:`AXES_TRIED` largest faces and the direction across the two largest
    faces that are not parallel (a long extrusion's largest faces are walls)."""
    if not part.watertight or not part.faces:
        return None
    normals = part.face_normals
    areas = np.array([f.area for f in part.faces])
    order = np.argsort(-areas)
    axes = [normals[k] for k in order[:AXES_TRIED]]
    across = next((np.cross(normals[order[0]], normals[k]) for k in order[1:]
                   if abs(normals[order[0]] @ normals[k]) < 1 - CAP_COS), None)
    if across is not None:
        axes.append(across / np.linalg.norm(across))
    tried: list[np.ndarray] = []
    for axis in axes:
        if any(abs(axis @ t) > 1 - CAP_COS for t in tried):
            continue
        tried.append(axis)
        prism = _as_prism(part, axis / np.linalg.norm(axis), areas, tol)
        if prism is not None:
            return prism
    return None


def _as_prism(part: Part, axis: np.ndarray, areas: np.ndarray, tol: float) -> Prism | None:
    """The part as a right prism along ``axis`` (3,), or None."""
    cos = part.face_normals @ axis
    cap = np.abs(cos) >= 1 - CAP_COS
    wall = np.abs(cos) <= CAP_COS
    if not (cap | wall).all() or not (cos > 0).any() or not (cos < 0).any():
        return None
    v = np.asarray(part.mesh.vertices, dtype=np.float64)
    h = v @ axis
    low, high = float(h.min()), float(h.max())
    height = high - low
    if height <= tol or not (np.minimum(h - low, high - h) <= tol).all():
        return None
    # a wall's ends may shift across the axis by at most tol
    if (np.abs(cos[wall]) * height > tol).any():
        return None
    top = np.flatnonzero(cap & (cos > 0))
    top_area, bottom_area = areas[top].sum(), areas[cap & (cos < 0)].sum()
    if abs(top_area - bottom_area) > AREA_RTOL * top_area:
        return None
    if abs(float(part.mesh.volume) - top_area * height) > AREA_RTOL * top_area * height:
        return None
    # the walls are the caps' outlines swept up: a wall that bounds no cap (a sheet of no
    # volume standing on its own, which no piece would hold) breaks this
    perimeter = sum(float(np.linalg.norm(np.roll(loop, -1, axis=0) - loop, axis=1).sum())
                    for i in top for loop in part.faces[int(i)].loops)
    if abs(areas[wall].sum() - perimeter * height) > AREA_RTOL * perimeter * height:
        return None
    return Prism(axis=axis, low=low, high=high, caps=[part.faces[int(i)] for i in top])
